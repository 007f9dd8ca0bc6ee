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


def test_env_file_names_the_venv_for_ros2cli():
    """`source .venv/dct_sim_env.sh` in a clean environment (no ROS sourced): the ament index
    names the venv (what `ros2 run` needs, else "AMENT_PREFIX_PATH is not set or empty"), DDS
    stays on this machine, and sourcing it twice adds nothing twice."""
    if VENV.resolve() != (REPO / ".venv").resolve():
        pytest.skip(f"tests run from {VENV}, not this repository's .venv")
    env_file = VENV / "dct_sim_env.sh"
    assert env_file.is_file(), "./setup.sh did not write .venv/dct_sim_env.sh"
    script = (f'. "{env_file}"; . "{env_file}"; '
              'printf "%s\\n" "$AMENT_PREFIX_PATH" "$ROS_AUTOMATIC_DISCOVERY_RANGE" "$PATH"; '
              'python -c "from ament_index_python.packages import get_package_prefix as g; '
              'print(g(\'dct_sim\')); print(g(\'dct_interfaces\'))"')
    clean = {"HOME": os.environ.get("HOME", "/tmp"), "PATH": "/usr/bin:/bin",
             "ROS_DOMAIN_ID": os.environ["ROS_DOMAIN_ID"]}
    out = subprocess.run(["sh", "-c", script], env=clean, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr
    ament, discovery, path, dct_sim_prefix, iface_prefix = out.stdout.splitlines()
    venv = str(VENV.resolve())
    assert ament == venv and discovery == "LOCALHOST"
    assert path.split(":") == [f"{venv}/bin", "/usr/bin", "/bin"]
    assert Path(dct_sim_prefix).resolve() == Path(iface_prefix).resolve() == VENV.resolve()
    kept = subprocess.run(["sh", "-c", f'. "{env_file}"; echo "$AMENT_PREFIX_PATH|'
                                       '$ROS_AUTOMATIC_DISCOVERY_RANGE"'],
                          env={**clean, "AMENT_PREFIX_PATH": "/opt/ros/kilted",
                               "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"},
                          capture_output=True, text=True, timeout=30)
    assert kept.stdout.strip() == f"{venv}:/opt/ros/kilted|SUBNET"    # the user's own stay
