"""`dct-sim doctor`: check the installation and the ROS environment, one line per check.

Each line is ``PASS``, ``WARN``, ``FAIL`` or ``INFO``, the check's name and what was found. The
exit code is 1 if any check failed, else 0. ``--json`` prints the same as one JSON object.

The ament index is looked up as every child process of dct_sim sees it
(:func:`dct_sim.rosenv.ros_child_env`: ``AMENT_PREFIX_PATH`` plus this installation's prefix).
The rclpy context check creates one node, only while DDS discovery is limited to this machine.
"""
from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import importlib.util
import json
import os
import sys
import time
from dataclasses import asdict, dataclass

from dct_sim import rosenv

PASS, WARN, FAIL, INFO = "PASS", "WARN", "FAIL", "INFO"
NODE_SCRIPT_PREFIX = "dct-sim-"   # console script of node N is dct-sim-N (see setup.py)
INTERFACE_PACKAGE = "dct_interfaces"


@dataclass
class Check:
    status: str
    name: str
    detail: str


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print the checks as one JSON object")
    parser.add_argument("--no-context", action="store_true",
                        help="skip the check that starts an rclpy context and creates a node")


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split()) or type(err).__name__
    return f"{type(err).__name__}: {text}"[:300]


def node_entry_points() -> dict[str, str]:
    """Node name -> entry point, from the installed dct_sim's console scripts."""
    try:
        dist = importlib.metadata.distribution(rosenv.PACKAGE)
    except importlib.metadata.PackageNotFoundError:
        return {}
    return {ep.name[len(NODE_SCRIPT_PREFIX):]: ep.value for ep in dist.entry_points
            if ep.group == "console_scripts" and ep.name.startswith(NODE_SCRIPT_PREFIX)}


def _check_python() -> Check:
    ok = sys.version_info[:2] == (3, 11)
    return Check(PASS if ok else WARN, "python",
                 f"{sys.version.split()[0]} at {sys.executable}"
                 + ("" if ok else " (the ROS 2 wheels of requirements.txt are built for 3.11)"))


def _check_physics_core() -> Check:
    """The physics core compiled ahead of time and current (else numba compiles at run time:
    correct, but every node's start pays it)."""
    from dct_sim.physics import aot, jit
    exported = [k for k in aot.kernels() if k.signature]
    module = jit.aot_module()
    missing = [k.export_name for k in exported if not hasattr(module, k.export_name)] \
        if module is not None else []
    if module is None or missing:
        import os
        why = f"without {', '.join(missing[:3])}" if module is not None else \
            "not used (DCT_SIM_KERNELS=jit)" if os.environ.get("DCT_SIM_KERNELS") == "jit" \
            else "missing or older than the sources"
        return Check(WARN, "physics core", f"dct_sim/physics/{jit.AOT_MODULE} {why}: numba "
                     "compiles the kernels at run time (slower starts); run ./setup.sh")
    return Check(PASS, "physics core", f"{len(exported)} kernels compiled ahead of time "
                 f"({module.__file__})")


def _check_rclpy() -> Check:
    try:
        import rclpy  # noqa: F401
    except Exception as err:  # any import failure is the finding
        return Check(FAIL, "rclpy import", _one_line(err) + " (run ./setup.sh)")
    version = "?"
    for dist in ("ros-rclpy", "rclpy"):
        try:
            version = importlib.metadata.version(dist)
            break
        except importlib.metadata.PackageNotFoundError:
            continue
    return Check(PASS, "rclpy import", f"rclpy {version} from {os.path.dirname(rclpy.__file__)}")


def _check_rmw() -> Check:
    try:
        from rclpy.utilities import get_rmw_implementation_identifier
        rmw = get_rmw_implementation_identifier()
    except Exception as err:
        return Check(FAIL, "rmw", _one_line(err))
    chosen = os.environ.get("RMW_IMPLEMENTATION")
    return Check(PASS, "rmw", f"{rmw} loaded" + (f" (RMW_IMPLEMENTATION={chosen})" if chosen
                                                  else " (default; RMW_IMPLEMENTATION unset)"))


def interface_message_names() -> list[str]:
    """Message names of dct_interfaces as registered in the ament index."""
    from ament_index_python.resources import get_resource
    with rosenv._ament_environ():
        content, _path = get_resource("rosidl_interfaces", INTERFACE_PACKAGE)
    names = set()
    for line in content.splitlines():
        line = line.strip()
        if line.startswith("msg/") and line.endswith((".msg", ".idl")):
            names.add(line[len("msg/"):].rsplit(".", 1)[0])
    return sorted(names)


def _check_messages() -> Check:
    try:
        module = importlib.import_module(f"{INTERFACE_PACKAGE}.msg")
    except Exception as err:
        return Check(FAIL, "dct_interfaces messages", _one_line(err) + " (run ./setup.sh)")
    try:
        names = interface_message_names()
    except Exception as err:
        return Check(FAIL, "dct_interfaces messages",
                     f"imports, but not in the ament index: {_one_line(err)}")
    missing = [n for n in names if not hasattr(module, n)]
    if missing or not names:
        return Check(FAIL, "dct_interfaces messages",
                     f"missing from {module.__name__}: {', '.join(missing) or 'all'}")
    for name in names:   # the type support must load too, not only the Python class
        try:
            getattr(module, name)()
        except Exception as err:
            return Check(FAIL, "dct_interfaces messages", f"{name}: {_one_line(err)}")
    return Check(PASS, "dct_interfaces messages", f"{len(names)} import: {', '.join(names)}")


def _check_discovery_range() -> Check:
    value = os.environ.get(rosenv.DISCOVERY_RANGE_VAR, "")
    if value == "LOCALHOST":
        return Check(PASS, rosenv.DISCOVERY_RANGE_VAR, "LOCALHOST: DDS discovery stays on this machine")
    if not value:
        return Check(FAIL, rosenv.DISCOVERY_RANGE_VAR,
                     "unset: DDS would discover across the subnet (dct-sim sets LOCALHOST itself; "
                     "use dct_sim.rosenv.ros_child_env for processes you start)")
    if value == "OFF":
        return Check(WARN, rosenv.DISCOVERY_RANGE_VAR, "OFF: nodes of different processes will not "
                                                       "find each other")
    return Check(WARN, rosenv.DISCOVERY_RANGE_VAR,
                 f"{value}: set by you; DDS traffic may leave this machine "
                 f"(dct_sim's default is LOCALHOST)")


def _check_domain_id() -> Check:
    raw = os.environ.get("ROS_DOMAIN_ID", "")
    if raw == "":
        return Check(PASS, "ROS_DOMAIN_ID", "unset (domain 0); tests pick a private one")
    try:
        value = int(raw)
        rosenv.check_domain_id(value)
    except ValueError:
        return Check(FAIL, "ROS_DOMAIN_ID", f"{raw!r}: expected an integer 0..232")
    if value > 101:
        return Check(WARN, "ROS_DOMAIN_ID",
                     f"{value}: above 101 only few participants per process fit the port range")
    return Check(PASS, "ROS_DOMAIN_ID", str(value))


def _check_ament(package: str) -> tuple[Check, str | None]:
    try:
        prefix = rosenv.package_prefix(package)
    except Exception as err:
        return Check(FAIL, f"ament index: {package}", str(err)), None
    return Check(PASS, f"ament index: {package}", f"prefix {prefix}"), str(prefix)


def _check_ament_path() -> Check:
    own = rosenv.ament_prefix()
    paths = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if own is None:
        return Check(INFO, "AMENT_PREFIX_PATH", os.environ.get("AMENT_PREFIX_PATH", "(unset)"))
    if any(rosenv._same_path(p, own) for p in paths):
        return Check(INFO, "AMENT_PREFIX_PATH", f"lists {own}")
    return Check(INFO, "AMENT_PREFIX_PATH",
                 f"does not list {own}: dct-sim adds it for its own processes; for ros2 run "
                 f"export AMENT_PREFIX_PATH={own}")


def _check_node_executables(prefix: str | None) -> list[Check]:
    nodes = node_entry_points()
    if not nodes:
        return [Check(FAIL, "node executables",
                      "the installed dct_sim declares no node console scripts (run ./setup.sh)")]
    if prefix is None:
        return [Check(FAIL, "node executables", "dct_sim not in the ament index")]
    missing, found = [], []
    for name in sorted(nodes):
        try:
            rosenv.node_executable(name)
            found.append(name)
        except Exception:
            missing.append(name)
    checks = []
    lib = os.path.join(prefix, "lib", rosenv.PACKAGE)
    if missing:
        checks.append(Check(FAIL, "node executables",
                            f"missing in {lib}: {', '.join(missing)} (run ./setup.sh)"))
    else:
        checks.append(Check(PASS, "node executables", f"{len(found)} in {lib}: {', '.join(found)}"))
    try:                                   # `ros2 run dct_sim dct-sim ...` (setup.py wrapper)
        cli = rosenv.node_executable("dct-sim")
        checks.append(Check(PASS, "command line for ros2 run", str(cli)))
    except Exception:   # noqa: BLE001
        checks.append(Check(FAIL, "command line for ros2 run",
                            f"missing in {lib}: dct-sim (run ./setup.sh)"))
    unwritten = [name for name, ep in sorted(nodes.items())
                 if not _module_exists(ep.split(":", 1)[0].strip())]
    if unwritten:
        checks.append(Check(WARN, "node modules", f"not written yet: {', '.join(unwritten)}"))
    return checks


def _module_exists(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def _check_dds_profile() -> Check:
    """The project's Fast DDS profile (rosenv.DDS_PROFILE), or the user's own settings."""
    var, path = rosenv.DDS_PROFILE
    name = "Fast DDS profile"
    if os.environ.get(var) == path:
        import xml.etree.ElementTree as ET
        try:
            ET.parse(path)
        except (OSError, ET.ParseError) as err:
            return Check(FAIL, name, f"{path}: {_one_line(err)}")
        return Check(PASS, name, f"{path}: data over shared memory, discovery over UDP on "
                                 "127.0.0.1 with 4 MiB socket buffers")
    own = sorted(k for k in os.environ if k.startswith(rosenv.TRANSPORT_VARS_PREFIXES))
    if own:
        return Check(INFO, name, "yours: " + ", ".join(f"{k}={os.environ[k]}" for k in own[:3]))
    return Check(INFO, name, "none (discovery range not LOCALHOST): Fast DDS defaults")


def _check_context() -> Check:
    if os.environ.get(rosenv.DISCOVERY_RANGE_VAR) != "LOCALHOST":
        return Check(INFO, "rclpy context", "skipped: ROS_AUTOMATIC_DISCOVERY_RANGE is not LOCALHOST")
    try:
        import rclpy
        t0 = time.monotonic()
        context = rclpy.Context()
        rclpy.init(context=context)
        try:
            node = rclpy.create_node("dct_sim_doctor", context=context,
                                     start_parameter_services=False, enable_rosout=False)
            node.destroy_node()
        finally:
            rclpy.shutdown(context=context)
    except Exception as err:
        return Check(FAIL, "rclpy context", _one_line(err))
    return Check(PASS, "rclpy context",
                 f"init, node, shutdown in {1000 * (time.monotonic() - t0):.0f} ms "
                 f"(domain {os.environ.get('ROS_DOMAIN_ID', '0')})")


def collect(context_check: bool = True) -> list[Check]:
    checks = [_check_python(), _check_physics_core(), _check_rclpy()]
    rclpy_ok = checks[-1].status == PASS
    checks.append(_check_rmw() if rclpy_ok else Check(FAIL, "rmw", "rclpy does not import"))
    checks.append(_check_messages() if rclpy_ok
                  else Check(FAIL, "dct_interfaces messages", "rclpy does not import"))
    checks += [_check_discovery_range(), _check_dds_profile(), _check_domain_id(),
               _check_ament_path()]
    sim, prefix = _check_ament(rosenv.PACKAGE)
    iface, _ = _check_ament(INTERFACE_PACKAGE)
    checks += [sim, iface]
    checks += _check_node_executables(prefix)
    if context_check and rclpy_ok:
        checks.append(_check_context())
    return checks


def run(args: argparse.Namespace) -> int:
    checks = collect(context_check=not args.no_context)
    failed = [c for c in checks if c.status == FAIL]
    if args.json:
        print(json.dumps({"ok": not failed, "checks": [asdict(c) for c in checks]}, indent=2))
    else:
        width = max(len(c.name) for c in checks)
        for c in checks:
            print(f"{c.status}  {c.name:<{width}}  {c.detail}")
        print(f"doctor: {len(failed)} check(s) failed" if failed else "doctor: no check failed")
    return 1 if failed else 0
