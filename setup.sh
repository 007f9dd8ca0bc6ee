#!/usr/bin/env bash
# ./setup.sh: everything dct_sim needs, in .venv/, from the configured package index.
#
#   1 python          find Python 3.11 ($PYTHON, else python3.11, else python3 if it is 3.11)
#   2 tools           cmake >= 3.16, a C and a C++ compiler, Python headers
#   3 venv            create .venv/ (kept if it exists)
#   4 wheels          pip install -r requirements.txt (the one place versions are pinned)
#   5 dct_interfaces  CMake build of dct_interfaces/ into build/dct_interfaces, installed into .venv
#   6 dct_sim         pip install -e . (editable: new modules under dct_sim/ need no re-install),
#                     byte-compile, and compile the physics core (numba, ahead of time)
#   7 data files      share/ament_index marker, share/dct_sim/{package.xml,config/*.yaml} and the
#                     lib/dct_sim/<node> wrappers that `ros2 run` looks for (pip's editable
#                     install does not install setup.py's data_files, so this step does)
#   8 browser         Debian's chromium for the test that opens `dct-sim report`'s page in a
#                     headless browser: apt-get install when it is missing and we are root;
#                     optional (skipped with a note otherwise, or with --no-browser)
#   9 check           .venv/bin/dct-sim doctor
#
# Idempotent: steps 4-6 run only when their inputs changed (hashes in .venv/.dct_setup/), step 7
# touches only files that differ. A second run changes nothing in .venv/.
# Options: --force (redo steps 4-7), --quiet (only errors), --no-browser (skip step 8).
# Logs: build/setup-logs/.
set -euo pipefail

ROOT=$(CDPATH= cd -- "$(dirname -- "${BASH_SOURCE[0]}")" && pwd)
cd "$ROOT"
VENV="$ROOT/.venv"
VPY="$VENV/bin/python"
STAMPS="$VENV/.dct_setup"
LOGS="$ROOT/build/setup-logs"
IFACE_BUILD="$ROOT/build/dct_interfaces"
FORCE=0
QUIET=0
BROWSER=1
for arg in "$@"; do
    case "$arg" in
        --force) FORCE=1 ;;
        --quiet) QUIET=1 ;;
        --no-browser) BROWSER=0 ;;
        -h|--help) sed -n '2,20p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "setup.sh: unknown option '$arg' (try --help)" >&2; exit 2 ;;
    esac
done

# A sourced ROS 2 or another Python must not leak into the venv's builds.
unset PYTHONPATH PYTHONHOME _ROS_WHEELS_BOOTSTRAP_COMPLETE
export PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_INPUT=1

NSTEPS=9
STEP=0
STEP_NAME=""
STEP_T0=0

say() { [ "$QUIET" = 1 ] || printf '%s\n' "$*"; }
now() { date +%s.%N; }
elapsed() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1f s", b - a }'; }

begin() { STEP=$((STEP + 1)); STEP_NAME=$1; STEP_T0=$(now); }
done_step() { say "[$STEP/$NSTEPS] $STEP_NAME: $* ($(elapsed "$STEP_T0"))"; }

# fail WHY [LOG]: one line naming the step and why, then the tail of the step's log.
fail() {
    local why=$1 log=${2:-}
    echo "setup.sh: step $STEP/$NSTEPS '$STEP_NAME' failed: $why" >&2
    if [ -n "$log" ] && [ -s "$log" ]; then
        echo "---- last lines of $log ----" >&2
        grep -v "is ignored: it is neither a file nor a directory" "$log" | tail -n 25 >&2 || true
        echo "---- end of log ----" >&2
    fi
    exit 1
}

# run LOGNAME WHAT CMD...: run CMD (described as WHAT) with its output in
# build/setup-logs/LOGNAME.log; on error fail with the most telling line of that log.
run() {
    local log="$LOGS/$1.log" what=$2; shift 2
    mkdir -p "$LOGS"
    local rc=0
    "$@" >"$log" 2>&1 || rc=$?
    if [ "$rc" != 0 ]; then
        local hint
        hint=$(grep -v "is ignored: it is neither a file nor a directory" "$log" \
               | grep -E '([A-Za-z]+(Error|Exception)\b|error:|ERROR|CMake Error)' | tail -n 1 \
               | sed 's/^[[:space:]]*//' | cut -c1-200 || true)
        [ -n "$hint" ] || hint=$(grep -v '^[[:space:]]*$' "$log" | tail -n 1 | cut -c1-200 || true)
        fail "$what exited with $rc${hint:+: $hint}" "$log"
    fi
}

# inputs_hash FILE...: one hash over the names and contents of the files (sorted), plus tags.
inputs_hash() {
    { for f in "$@"; do printf '%s\n' "$f"; cat -- "$f"; done; } | sha256sum | cut -d' ' -f1
}
stamp_ok() { [ "$FORCE" = 0 ] && [ -f "$STAMPS/$1" ] && [ "$(cat "$STAMPS/$1")" = "$2" ]; }
stamp_set() {
    mkdir -p "$STAMPS"
    if [ ! -f "$STAMPS/$1" ] || [ "$(cat "$STAMPS/$1")" != "$2" ]; then
        printf '%s\n' "$2" >"$STAMPS/$1"
    fi
}

# Two set-ups at once (say a test re-running this while someone else does) take turns.
mkdir -p "$ROOT/build"
exec 9>>"$ROOT/build/.setup.lock"
if command -v flock >/dev/null 2>&1; then flock 9; fi

# ---------------------------------------------------------------------------------------------
begin python
PY=""
for cand in "${PYTHON:-}" python3.11 python3; do
    [ -n "$cand" ] || continue
    if command -v "$cand" >/dev/null 2>&1 \
        && "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
        PY=$("$cand" -c 'import os, sys; print(os.path.realpath(sys.executable))'); break
    fi
done
[ -n "$PY" ] || fail "Python 3.11 not found (the ROS 2 wheels are cp311): install python3.11 or set PYTHON=/path/to/python3.11"
PYVER=$("$PY" -c 'import platform; print(platform.python_version())')
done_step "$PY ($PYVER)"

# ---------------------------------------------------------------------------------------------
begin tools
command -v cmake >/dev/null 2>&1 || fail "cmake not found: install it (Debian: apt-get install cmake)"
CMAKE_VER=$(cmake --version | head -n 1 | awk '{print $3}')
[ "$(printf '3.16\n%s\n' "$CMAKE_VER" | sort -V | head -n 1)" = 3.16 ] \
    || fail "cmake $CMAKE_VER is older than 3.16: install a newer one"
CC_FOUND=$(command -v cc || command -v gcc || command -v clang || true)
CXX_FOUND=$(command -v c++ || command -v g++ || command -v clang++ || true)
[ -n "$CC_FOUND" ] || fail "no C compiler (cc/gcc/clang): install one (Debian: apt-get install gcc)"
[ -n "$CXX_FOUND" ] || fail "no C++ compiler (c++/g++/clang++): install one (Debian: apt-get install g++)"
PYINC=$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
[ -f "$PYINC/Python.h" ] || fail "Python headers missing ($PYINC/Python.h): install the python3.11 development files"
GENERATOR="Unix Makefiles"
command -v ninja >/dev/null 2>&1 && GENERATOR="Ninja"
done_step "cmake $CMAKE_VER, $(basename "$CC_FOUND")/$(basename "$CXX_FOUND"), $GENERATOR"

# ---------------------------------------------------------------------------------------------
begin venv
if [ -e "$VENV" ]; then
    [ -x "$VPY" ] || fail "$VENV exists but has no bin/python: remove it (rm -rf .venv) and re-run"
    VENV_VER=$("$VPY" -c 'import platform; print(platform.python_version())' 2>/dev/null) \
        || fail "$VPY does not run: remove .venv and re-run"
    case "$VENV_VER" in
        3.11.*) ;;
        *) fail "$VENV has Python $VENV_VER, not 3.11: remove .venv and re-run" ;;
    esac
    done_step "kept .venv (Python $VENV_VER)"
else
    run venv "python -m venv" "$PY" -m venv "$VENV"
    done_step "created .venv"
fi

# ---------------------------------------------------------------------------------------------
begin wheels
WHEELS_HASH=$( { inputs_hash requirements.txt; "$VPY" -c 'import sys; print(sys.version)'; } | sha256sum | cut -d' ' -f1)
if stamp_ok wheels "$WHEELS_HASH"; then
    done_step "up to date"
else
    run wheels "pip install -r requirements.txt" "$VPY" -m pip install -r requirements.txt
    stamp_set wheels "$WHEELS_HASH"
    done_step "installed requirements.txt"
fi

# ---------------------------------------------------------------------------------------------
begin dct_interfaces
mapfile -t IFACE_INPUTS < <(find dct_interfaces -type f ! -name '.*' ! -name '*~' | LC_ALL=C sort)
IFACE_HASH=$( { inputs_hash "${IFACE_INPUTS[@]}"; echo "$WHEELS_HASH $GENERATOR"; } | sha256sum | cut -d' ' -f1)
IFACE_MARK="$VENV/lib/python3.11/site-packages/dct_interfaces/msg/__init__.py"
if stamp_ok dct_interfaces "$IFACE_HASH" && [ -f "$IFACE_MARK" ] \
    && [ -f "$VENV/share/ament_index/resource_index/packages/dct_interfaces" ]; then
    done_step "up to date"
else
    CMAKE_ENV=(env "CMAKE_PREFIX_PATH=$VENV" "AMENT_PREFIX_PATH=$VENV" "PATH=$VENV/bin:$PATH")
    CONFIGURE=("${CMAKE_ENV[@]}" cmake -S dct_interfaces -B "$IFACE_BUILD"
               "-DCMAKE_INSTALL_PREFIX=$VENV" "-DPython3_EXECUTABLE=$VPY"
               -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release)
    # the generator is fixed by the first configure; naming another one later is an error
    [ -f "$IFACE_BUILD/CMakeCache.txt" ] || CONFIGURE+=(-G "$GENERATOR")
    run dct_interfaces-configure "cmake configure" "${CONFIGURE[@]}"
    run dct_interfaces-build "cmake --build" "${CMAKE_ENV[@]}" cmake --build "$IFACE_BUILD" -j "$(nproc 2>/dev/null || echo 2)"
    run dct_interfaces-install "cmake --install" "${CMAKE_ENV[@]}" cmake --install "$IFACE_BUILD"
    run dct_interfaces-import "import dct_interfaces.msg" env -u AMENT_PREFIX_PATH "$VPY" -c 'import dct_interfaces.msg'
    stamp_set dct_interfaces "$IFACE_HASH"
    done_step "built and installed into .venv ($(ls dct_interfaces/msg/*.msg | wc -l) messages)"
fi

# ---------------------------------------------------------------------------------------------
begin dct_sim
SIM_HASH=$( { inputs_hash setup.py setup.cfg package.xml resource/dct_sim dct_sim/__init__.py; echo "$WHEELS_HASH"; } | sha256sum | cut -d' ' -f1)
if stamp_ok dct_sim "$SIM_HASH" && [ -x "$VENV/bin/dct-sim" ] \
    && "$VPY" -c 'import importlib.metadata as m, sys; m.distribution("dct_sim")' >/dev/null 2>&1; then
    done_step "up to date (editable)"
else
    # --use-pep517: without it pip falls back to `setup.py develop`, which follows setup.cfg
    # (meant for colcon) and puts the console scripts in lib/dct_sim instead of .venv/bin.
    # --no-build-isolation: build with the pinned setuptools/wheel, no index access.
    run dct_sim "pip install -e ." "$VPY" -m pip install --use-pep517 --no-build-isolation --no-deps -e .
    [ -x "$VENV/bin/dct-sim" ] || fail "pip install -e . did not create .venv/bin/dct-sim" "$LOGS/dct_sim.log"
    stamp_set dct_sim "$SIM_HASH"
    done_step "installed (editable)"
fi

# Byte-compile dct_sim in place (its __pycache__ is git-ignored; only stale files are redone):
# the editable install has no .pyc, and where PYTHONDONTWRITEBYTECODE is set (as on this
# machine) every node process would compile its ~30 modules from source at each start.
"$VPY" -m compileall -q -j 0 dct_sim || fail "python -m compileall dct_sim failed (a syntax error above?)" ""
# The compiled physics core (numba): ahead of time into dct_sim/physics/_compiled (redone only
# when the kernels' sources change), then checked by a run of both engines.
run kernels "compiling the physics core (python -m dct_sim.physics.aot)" "$VPY" -m dct_sim.physics.aot
say "      $(tail -n 1 "$LOGS/kernels.log")"
run kernels-check "checking the physics core (python -m dct_sim.physics.warm)" "$VPY" -m dct_sim.physics.warm
say "      $(tail -n 1 "$LOGS/kernels-check.log")"

# ---------------------------------------------------------------------------------------------
begin "data files"
mkdir -p "$LOGS"
# Installs setup.py's data_files into the venv prefix: files of the source tree as symlinks
# (edits show at once, as with `colcon build --symlink-install`), generated files (the
# lib/dct_sim/<node> wrappers under build/) as copies. Only what differs is touched; files this
# step installed before and setup.py no longer lists are removed.
DATA_SCRIPT='
import os, shutil, sys
from pathlib import Path
import setuptools  # noqa: F401  (makes distutils the setuptools copy)
from distutils.core import run_setup
root, prefix, manifest = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
dist = run_setup(str(root / "setup.py"), script_args=["--name"], stop_after="config")
wanted, changed = {}, 0
for dest, files in dist.data_files or []:
    for f in files:
        wanted[str(prefix / dest / Path(f).name)] = root / f
for target, src in sorted(wanted.items()):
    t = Path(target)
    generated = src.resolve().is_relative_to((root / "build").resolve())
    if not generated:
        if t.is_symlink() and os.readlink(t) == str(src):
            continue
        if t.exists() or t.is_symlink():
            t.unlink()
        t.parent.mkdir(parents=True, exist_ok=True)
        os.symlink(src, t)
    else:
        data = src.read_bytes()
        mode = src.stat().st_mode & 0o777
        if (t.is_file() and not t.is_symlink() and t.read_bytes() == data
                and t.stat().st_mode & 0o777 == mode):
            continue
        if t.exists() or t.is_symlink():
            t.unlink()
        t.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, t)
        os.chmod(t, mode)
    changed += 1
old = manifest.read_text().split("\n") if manifest.exists() else []
for target in old:
    if target and target not in wanted and (os.path.isfile(target) or os.path.islink(target)):
        os.unlink(target)
        changed += 1
text = "".join(t + "\n" for t in sorted(wanted))
if not manifest.exists() or manifest.read_text() != text:
    manifest.parent.mkdir(parents=True, exist_ok=True)
    manifest.write_text(text)
print(f"{len(wanted)} {changed}")
'
run data-files "installing data files" "$VPY" -c "$DATA_SCRIPT" "$ROOT" "$VENV" "$STAMPS/data_files.txt"
read -r DATA_TOTAL DATA_CHANGED < <(tail -n 1 "$LOGS/data-files.log")

# .venv/dct_sim_env.sh: `source` it to use ros2cli (ros2 run/topic/param/bag) with this venv,
# with no ROS install to source: without AMENT_PREFIX_PATH every `ros2` command fails
# ("Environment variable 'AMENT_PREFIX_PATH' is not set or empty"). Rewritten only when it differs.
ENV_FILE="$VENV/dct_sim_env.sh"
ENV_TEXT=$(cat <<EOF
# written by ./setup.sh: source it (bash, zsh, sh) to use ros2cli with $VENV (docs/INSTALL.md)
case ":\${AMENT_PREFIX_PATH:-}:" in
    *":$VENV:"*) ;;
    *) export AMENT_PREFIX_PATH="$VENV\${AMENT_PREFIX_PATH:+:\$AMENT_PREFIX_PATH}" ;;
esac
case ":\$PATH:" in
    *":$VENV/bin:"*) ;;
    *) export PATH="$VENV/bin:\$PATH" ;;
esac
export ROS_AUTOMATIC_DISCOVERY_RANGE="\${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
EOF
)
if [ ! -f "$ENV_FILE" ] || [ "$(cat "$ENV_FILE")" != "$ENV_TEXT" ]; then
    printf '%s\n' "$ENV_TEXT" >"$ENV_FILE"
    DATA_CHANGED=$((DATA_CHANGED + 1))
fi
DATA_TOTAL=$((DATA_TOTAL + 1))
if [ "$DATA_CHANGED" = 0 ]; then
    done_step "$DATA_TOTAL files up to date"
else
    done_step "$DATA_CHANGED of $DATA_TOTAL files installed or updated"
fi

# ---------------------------------------------------------------------------------------------
# Optional: nothing of dct_sim needs it; test/test_report.py's browser test does, and fails
# saying how to install it when it is missing.
begin browser
if [ "$BROWSER" = 0 ]; then
    done_step "skipped (--no-browser)"
elif command -v chromium >/dev/null 2>&1; then
    done_step "$(chromium --version 2>/dev/null | head -n 1 || echo chromium) present"
elif [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null 2>&1; then
    done_step "chromium missing, not installed (needs root and apt-get: apt-get install chromium); the browser test of dct-sim report will fail"
else
    mkdir -p "$LOGS"
    # the package lists first when apt does not know chromium yet (a fresh machine has none);
    # a failure is a note, not the end of the set-up: only that one test needs the browser
    APT_LOG="$LOGS/chromium.log"
    if { apt-cache show chromium >/dev/null 2>&1 || apt-get update; } >"$APT_LOG" 2>&1 \
        && DEBIAN_FRONTEND=noninteractive apt-get install -y chromium >>"$APT_LOG" 2>&1; then
        done_step "$(chromium --version 2>/dev/null | head -n 1) installed with apt-get"
    else
        done_step "apt-get install chromium failed (see $APT_LOG); the browser test of dct-sim report will fail"
    fi
fi

# ---------------------------------------------------------------------------------------------
begin check
run doctor "dct-sim doctor" "$VENV/bin/dct-sim" doctor
done_step "dct-sim doctor: no check failed"

say "setup.sh: done. Next: .venv/bin/dct-sim --help, or .venv/bin/python -m pytest"
