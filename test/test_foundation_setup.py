"""./setup.sh run a second time is quick and changes nothing in .venv/.

Skipped when DCT_SIM_SKIP_SETUP_TEST=1 (it re-runs ./setup.sh, normally in about 2 s).
"""
from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import REPO

VENV = Path(sys.prefix)
SECOND_RUN_LIMIT_S = 30.0

pytestmark = pytest.mark.skipif(os.environ.get("DCT_SIM_SKIP_SETUP_TEST") == "1",
                                reason="DCT_SIM_SKIP_SETUP_TEST=1")


def snapshot(root: Path) -> dict[str, tuple]:
    """Every file, link and folder under root: kind, mode, size, mtime and content hash.

    Bytecode caches (__pycache__) are left out: Python writes them whenever it first imports a
    module, whoever runs it."""
    entries: dict[str, tuple] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = [d for d in dirnames if d != "__pycache__"]
        for name in dirnames + filenames:
            path = Path(dirpath, name)
            st = path.lstat()
            rel = str(path.relative_to(root))
            if path.is_symlink():
                entries[rel] = ("link", os.readlink(path))
            elif path.is_dir():
                entries[rel] = ("dir", st.st_mode)
            else:
                digest = hashlib.sha256(path.read_bytes()).hexdigest()
                entries[rel] = ("file", st.st_mode, st.st_size, st.st_mtime_ns, digest)
    return entries


def test_setup_second_run_changes_nothing():
    if VENV.resolve() != (REPO / ".venv").resolve():
        pytest.skip(f"tests run from {VENV}, not this repository's .venv")
    before = snapshot(VENV)
    t0 = time.monotonic()
    result = subprocess.run(["./setup.sh"], cwd=REPO, capture_output=True, text=True,
                            stdin=subprocess.DEVNULL, timeout=600)
    took = time.monotonic() - t0
    assert result.returncode == 0, result.stdout + result.stderr
    after = snapshot(VENV)
    changed = sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))
    assert not changed, f"./setup.sh changed {len(changed)} entries of .venv: {changed[:20]}"
    for step in ("wheels: up to date", "dct_interfaces: up to date", "dct_sim: up to date",
                 "files up to date", "no check failed"):
        assert step in result.stdout, result.stdout
    assert took < SECOND_RUN_LIMIT_S, f"second ./setup.sh took {took:.1f} s\n{result.stdout}"
