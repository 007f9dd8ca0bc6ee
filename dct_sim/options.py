"""Command-line options that several `dct-sim` commands share."""
from __future__ import annotations

import argparse
import sys


class _DeprecatedAlias(argparse.Action):
    """``--macro-step S``: stores S as ``--exchange-step`` would, with one warning line."""

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog}: warning: {option_string} is deprecated (one more release): "
              "use --exchange-step", file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_exchange_step_argument(parser, help_text: str) -> None:
    """``--exchange-step S`` (``args.exchange_step``, None when not given) and its deprecated
    alias ``--macro-step``."""
    parser.add_argument("--exchange-step", dest="exchange_step", type=float, default=None,
                        metavar="S", help=help_text)
    parser.add_argument("--macro-step", dest="exchange_step", type=float, default=None,
                        metavar="S", action=_DeprecatedAlias,
                        help="deprecated alias of --exchange-step")
