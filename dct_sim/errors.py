"""The error every layer may raise for the user: one line, an exit code, no traceback
(``dct_sim.cli.main`` prints it). Here, below everything, so that no lower module imports the
command dispatcher for it."""
from __future__ import annotations


class UserError(Exception):
    """An error to report as one line with exit code ``code`` (default 2)."""

    def __init__(self, message: str, code: int = 2):
        super().__init__(message)
        self.code = code
