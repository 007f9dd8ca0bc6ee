"""Run a command to its end like subprocess.run, in its own process group, and kill that whole
group if it overruns (its worker processes or nodes too), so a hung command leaves nothing."""
from __future__ import annotations

import os
import signal
import subprocess


def run_cli(argv, timeout: float, **kwargs) -> subprocess.CompletedProcess:
    p = subprocess.Popen([os.fspath(a) for a in argv], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
                         start_new_session=True, **kwargs)
    try:
        out, err = p.communicate(timeout=timeout)
    except BaseException:
        # not reaped yet, so the group id is still this child's: end it and all of its group
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        raise
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)
