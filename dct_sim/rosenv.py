"""The environment of every process dct_sim starts, and where its node executables are.

Every part of the project that starts a process (the ``run`` command, tests, benchmarks) builds
the child's environment with :func:`ros_child_env` and finds a node with
:func:`node_executable`, so that

* DDS stays on this machine: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the user chose
  otherwise;
* the ament index (``AMENT_PREFIX_PATH``) includes the installation this Python belongs to, so
  ``dct_sim`` and ``dct_interfaces`` resolve as they do for ``ros2 run``;
* a test session can use a private ``ROS_DOMAIN_ID`` (:func:`pick_free_domain_id`).

Imports nothing from ROS at module level except where a function needs it.
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import random
import sys
import tempfile
from pathlib import Path
from typing import Iterator, Mapping

PACKAGE = "dct_sim"
DISCOVERY_RANGE_VAR = "ROS_AUTOMATIC_DISCOVERY_RANGE"
DEFAULT_DISCOVERY_RANGE = "LOCALHOST"
#: Domain ids handed out by :func:`pick_free_domain_id`. 0 (everybody's default) is left alone;
#: 1..101 are valid on Linux with the default port mapping whatever the participant count.
DOMAIN_ID_RANGE = range(1, 102)
LOCK_DIR = Path(tempfile.gettempdir()) / "dct_sim_domain_locks"

_held_domain_locks: dict[int, int] = {}   # domain id -> open, flock'ed file descriptor


def ament_prefix(prefix: str | os.PathLike | None = None) -> str | None:
    """``prefix`` (default ``sys.prefix``) if it holds an ament index, else ``None``."""
    p = Path(sys.prefix if prefix is None else prefix)
    return str(p) if (p / "share" / "ament_index" / "resource_index").is_dir() else None


#: The user's own DDS transport settings: any of these set, the project sets no transport.
TRANSPORT_VARS_PREFIXES = ("FASTDDS_", "FASTRTPS_", "RMW_FASTRTPS_")
#: the project's Fast DDS profile for LOCALHOST discovery (shared memory for data, UDP on
#: 127.0.0.1 with 4 MiB socket buffers for discovery: the file says why)
DDS_PROFILE = ("FASTDDS_DEFAULT_PROFILES_FILE",
               str(Path(__file__).resolve().with_name("fastdds_localhost.xml")))


def ros_child_env(base: Mapping[str, str] | None = None,
                  domain_id: int | None = None) -> dict[str, str]:
    """A copy of ``base`` (default ``os.environ``) fit for a ROS child process of dct_sim.

    * ``ROS_AUTOMATIC_DISCOVERY_RANGE`` is set to ``LOCALHOST`` unless already set (non-empty);
    * with discovery on this machine, Fast DDS takes the project's profile
      (``FASTDDS_DEFAULT_PROFILES_FILE``, :data:`DDS_PROFILE`): shared memory for the data (about
      1.3x cheaper per message than UDP on loopback), UDP on 127.0.0.1 with 4 MiB socket
      buffers for discovery (the operating system's 208 KiB lost discovery datagrams under load);
      nodes with the default transports still talk to these; unless the user set any
      ``FASTDDS_*``, ``FASTRTPS_*`` or ``RMW_FASTRTPS_*`` variable -- theirs win;
    * ``AMENT_PREFIX_PATH`` gets ``sys.prefix`` in front, when that prefix has an ament index and
      is not listed yet (the venv of a ``./setup.sh`` install; a colcon install is already listed
      by its ``setup.bash``);
    * ``ROS_DOMAIN_ID`` is set when ``domain_id`` is given.
    """
    env = dict(os.environ if base is None else base)
    apply_dds_defaults(env)
    own = ament_prefix()
    if own is not None:
        paths = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
        if not any(_same_path(p, own) for p in paths):
            env["AMENT_PREFIX_PATH"] = os.pathsep.join([own, *paths])
    if domain_id is not None:
        check_domain_id(domain_id)
        env["ROS_DOMAIN_ID"] = str(int(domain_id))
    return env


def apply_dds_defaults(env) -> None:
    """The project's DDS defaults, in place (a child's environment, or a node's own
    ``os.environ`` before ``rclpy.init``): localhost discovery and, on this machine only, the
    project's Fast DDS profile -- each unless the user chose otherwise."""
    if not env.get(DISCOVERY_RANGE_VAR):
        env[DISCOVERY_RANGE_VAR] = DEFAULT_DISCOVERY_RANGE
    if env[DISCOVERY_RANGE_VAR] == "LOCALHOST" and not env.get("ROS_STATIC_PEERS") and not any(
            k.startswith(TRANSPORT_VARS_PREFIXES) for k in env):
        env[DDS_PROFILE[0]] = DDS_PROFILE[1]


def _same_path(a: str, b: str) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.normpath(a) == os.path.normpath(b)


def check_domain_id(domain_id: int) -> int:
    """``domain_id`` as an int, or ``ValueError`` if it is not a valid ROS 2 domain id."""
    if isinstance(domain_id, bool) or int(domain_id) != domain_id or not 0 <= domain_id <= 232:
        raise ValueError(f"ROS_DOMAIN_ID {domain_id!r}: expected an integer 0..232")
    return int(domain_id)


def pick_free_domain_id(candidates: range | list[int] = DOMAIN_ID_RANGE) -> int:
    """A ``ROS_DOMAIN_ID`` that no other dct_sim session on this machine holds.

    Each id is claimed with an exclusive ``fcntl.flock`` on ``<tmp>/dct_sim_domain_locks/<id>.lock``;
    the lock is held, by this process, until :func:`release_domain_id` or the process ends (the
    kernel drops it then, even after ``kill -9``). Two test suites started at the same time get
    different ids. The search starts at a random id so that sessions rarely contend.
    """
    LOCK_DIR.mkdir(mode=0o777, parents=True, exist_ok=True)
    with contextlib.suppress(OSError):
        os.chmod(LOCK_DIR, 0o1777)   # shared by every user, like /tmp
    ids = list(candidates)
    start = random.randrange(len(ids))
    for domain_id in ids[start:] + ids[:start]:
        if domain_id in _held_domain_locks:
            continue
        fd = os.open(LOCK_DIR / f"{domain_id}.lock", os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            os.close(fd)
            if err.errno in (errno.EWOULDBLOCK, errno.EACCES):
                continue
            raise
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        _held_domain_locks[domain_id] = fd
        return domain_id
    raise RuntimeError(f"no free ROS_DOMAIN_ID in {ids[0]}..{ids[-1]}: every one is held by "
                       f"another dct_sim session (locks in {LOCK_DIR})")


def release_domain_id(domain_id: int) -> None:
    """Give back an id taken with :func:`pick_free_domain_id` (no error if not held)."""
    fd = _held_domain_locks.pop(domain_id, None)
    if fd is not None:
        os.close(fd)


@contextlib.contextmanager
def _ament_environ(env: Mapping[str, str] | None = None) -> Iterator[None]:
    """``os.environ['AMENT_PREFIX_PATH']`` as :func:`ros_child_env` would set it, meanwhile."""
    wanted = ros_child_env(env).get("AMENT_PREFIX_PATH")
    old = os.environ.get("AMENT_PREFIX_PATH")
    if wanted is None or wanted == old:
        yield
        return
    os.environ["AMENT_PREFIX_PATH"] = wanted
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("AMENT_PREFIX_PATH", None)
        else:
            os.environ["AMENT_PREFIX_PATH"] = old


def package_prefix(package: str = PACKAGE, env: Mapping[str, str] | None = None) -> Path:
    """``ament_index_python.get_package_prefix(package)`` over the child environment's index."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    with _ament_environ(env):
        try:
            return Path(get_package_prefix(package))
        except (PackageNotFoundError, LookupError, ValueError) as err:
            raise NodeNotFoundError(
                f"package {package!r} is not in the ament index "
                f"(AMENT_PREFIX_PATH={os.environ.get('AMENT_PREFIX_PATH', '')!r}): "
                f"run ./setup.sh, or source the workspace's install/setup.bash") from err


def node_executable(name: str, env: Mapping[str, str] | None = None) -> Path:
    """The file ``ros2 run dct_sim <name>`` runs: ``<prefix of dct_sim>/lib/dct_sim/<name>``.

    Raises :class:`NodeNotFoundError` (one line, shown by ``dct-sim`` without a traceback) when
    the package is not in the ament index or the executable is missing.
    """
    path = package_prefix(PACKAGE, env) / "lib" / PACKAGE / name
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise NodeNotFoundError(f"no executable {name!r} for package {PACKAGE!r} "
                                f"({path} missing or not executable): run ./setup.sh")
    return path


def _user_error_base() -> type[Exception]:
    try:
        from dct_sim.errors import UserError
        return UserError
    except ImportError:   # pragma: no cover - cli is part of the package
        return RuntimeError


class NodeNotFoundError(_user_error_base(), LookupError):  # type: ignore[misc]
    """A package or node executable is not installed. ``str(err)`` is one line."""

    def __init__(self, message: str):
        super().__init__(message)
        self.code = 2


# --------------------------------------------------------------------------- domain probe
#
# A lock file says which domains other dct_sim sessions hold, not whether someone else (nodes
# started by hand, another tool) is on a domain. Two looks at the machine do:
#
# * the UDP ports (:func:`domain_ports_in_use`): every DDS participant on domain D binds its
#   unicast discovery/user ports in D's block of the RTPS port mapping (7400 + 250 D + 10 +
#   2 i, +11, for participant index i; Fast DDS, the rmw here, always does). Read from
#   /proc/net/udp{,6}: no DDS participant of our own, under 1 ms, and reliable, where a
#   graph probe is not: measured, a node started by hand on the domain showed up in a fresh
#   process's graph after 0.09 to 2.1 s (it answers at its own announcement period);
# * the graph (:func:`domain_nodes`), only to *name* what is there, when the ports say a
#   participant is (a temporary rclpy context; returns as soon as a node is seen).

RTPS_PORT_BASE, RTPS_DOMAIN_GAIN = 7400, 250
#: how long :func:`domain_nodes` listens (it returns earlier when it sees a node)
DOMAIN_PROBE_S = 0.5


def domain_ports_in_use(domain_id: int, proc_net: str = "/proc/net") -> list[int]:
    """UDP ports of ``domain_id``'s RTPS port block bound by any process on this machine
    (network namespace); [] where /proc/net is not readable (not Linux)."""
    lo = RTPS_PORT_BASE + RTPS_DOMAIN_GAIN * check_domain_id(domain_id)
    hi = lo + RTPS_DOMAIN_GAIN - 1
    found = set()
    for name in ("udp", "udp6"):
        try:
            with open(os.path.join(proc_net, name)) as fh:
                lines = fh.read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if len(fields) < 2 or ":" not in fields[1]:
                continue
            try:
                port = int(fields[1].rsplit(":", 1)[1], 16)
            except ValueError:
                continue
            if lo <= port <= hi:
                found.add(port)
    return sorted(found)


def domain_nodes(domain_id: int, wait_s: float = DOMAIN_PROBE_S) -> list[str]:
    """Fully qualified names of the ROS nodes other processes have on ``domain_id``, as seen
    within ``wait_s`` by a temporary rclpy context and node (discovery scope as set in
    ``os.environ``, i.e. localhost for dct_sim). Returns as soon as one is seen; may miss a
    node that is slow to answer (see above)."""
    import time

    import rclpy
    from rclpy.signals import SignalHandlerOptions
    check_domain_id(domain_id)
    from dct_sim.node_fork import mark_dds_used
    mark_dds_used()                     # no node may be forked from this process any more
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(domain_id),
               signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = rclpy.create_node(f"dct_sim_domain_probe_{os.getpid()}", context=ctx,
                                 start_parameter_services=False, enable_rosout=False)
        me = node.get_fully_qualified_name()
        deadline = time.monotonic() + wait_s
        while True:
            found = sorted({(ns.rstrip("/") + "/" + n)
                            for n, ns in node.get_node_names_and_namespaces()} - {me})
            if found or time.monotonic() >= deadline:
                return found
            time.sleep(0.02)
    finally:
        if node is not None:
            node.destroy_node()
        if ctx.ok():
            rclpy.shutdown(context=ctx)


def describe_domain_users(domain_id: int, ports: list[int], wait_s: float = DOMAIN_PROBE_S
                          ) -> str:
    """"nodes /a, /b (UDP ports ...)" for a domain whose ports are in use."""
    try:
        names = domain_nodes(domain_id, wait_s)
    except Exception:                   # noqa: BLE001 - naming is best effort
        names = []
    shown = ", ".join(str(p) for p in ports[:4]) + (", ..." if len(ports) > 4 else "")
    who = (f"nodes {', '.join(names[:5])}{', ...' if len(names) > 5 else ''}" if names else
           f"DDS participants not (yet) seen as nodes after {wait_s:g} s")
    return f"{who} (UDP ports {shown} in use)"


def pick_quiet_domain_id(candidates: range | list[int] = DOMAIN_ID_RANGE,
                         on_busy=None) -> int:
    """:func:`pick_free_domain_id`, skipping every domain some process already has DDS
    participants on (:func:`domain_ports_in_use`); ``on_busy(domain_id, ports)`` is called
    for each one skipped. The lock of a skipped domain is given back at once."""
    skipped: list[int] = []
    while True:
        pool = [d for d in candidates if d not in skipped]
        if not pool:
            raise RuntimeError(f"no free ROS_DOMAIN_ID in {candidates[0]}..{candidates[-1]}: "
                               "each is held by a dct_sim session or has DDS participants")
        domain_id = pick_free_domain_id(pool)
        ports = domain_ports_in_use(domain_id)
        if not ports:
            return domain_id
        release_domain_id(domain_id)
        skipped.append(domain_id)
        if on_busy is not None:
            on_busy(domain_id, ports)


def busy_domain_warning(domain_id: int) -> str | None:
    """For a user-given ROS_DOMAIN_ID: a warning if other DDS participants are on it (their
    nodes named when the graph shows them within :data:`DOMAIN_PROBE_S`), else None."""
    try:
        domain_id = check_domain_id(int(domain_id))
    except ValueError:
        return None
    ports = domain_ports_in_use(domain_id)
    if not ports:
        return None
    return (f"ROS_DOMAIN_ID={domain_id} already has other ROS/DDS participants: "
            f"{describe_domain_users(domain_id, ports)}; they see this run and can disturb "
            "it (unset ROS_DOMAIN_ID to get a private domain)")


def skipped_domain_note(domain_id: int, ports: list[int]) -> str:
    shown = ", ".join(str(p) for p in ports[:4]) + (", ..." if len(ports) > 4 else "")
    return (f"ROS_DOMAIN_ID={domain_id} skipped: other DDS participants on it "
            f"(UDP ports {shown} in use; no dct_sim lock)")


def default_ros_environment(env: dict | None = None) -> dict:
    """DDS stays on this machine unless the user chose otherwise (:func:`apply_dds_defaults`)."""
    env = os.environ if env is None else env
    apply_dds_defaults(env)
    return env
