"""dct_sim.rosenv: child environments and private domain ids."""
from __future__ import annotations

import os
import subprocess
import sys

from dct_sim import rosenv


def test_session_environment(ros_domain_id):
    assert 1 <= ros_domain_id <= 101
    assert os.environ["ROS_DOMAIN_ID"] == str(ros_domain_id)
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


def test_child_env_defaults_to_localhost_and_this_prefix():
    env = rosenv.ros_child_env({"PATH": "/usr/bin"})
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert env["AMENT_PREFIX_PATH"].split(os.pathsep)[0] == sys.prefix
    assert "ROS_DOMAIN_ID" not in env
    assert env["PATH"] == "/usr/bin"


def test_the_dds_profile_keeps_discovery_on_loopback_with_big_socket_buffers():
    """LOCALHOST: the project's Fast DDS profile (rosenv.DDS_PROFILE): shared memory and UDP on
    127.0.0.1 only, 4 MiB socket buffers; any FASTDDS_* variable of the user's, or another
    discovery range, and the profile is not set."""
    import xml.etree.ElementTree as ET
    env = rosenv.ros_child_env({"PATH": "/usr/bin"})
    path = env[rosenv.DDS_PROFILE[0]]
    ns = {"d": "http://www.eprosima.com"}
    root = ET.parse(path).getroot()
    udp = [t for t in root.iterfind(".//d:transport_descriptor", ns)
           if t.findtext("d:type", namespaces=ns) == "UDPv4"]
    assert len(udp) == 1 and [a.text for a in udp[0].iterfind(".//d:address", ns)] == ["127.0.0.1"]
    assert int(udp[0].findtext("d:receiveBufferSize", namespaces=ns)) == 4 * 1024 * 1024
    kinds = [t.findtext("d:type", namespaces=ns) for t in root.iterfind(".//d:transport_descriptor", ns)]
    assert kinds == ["SHM", "UDPv4"]
    assert root.findtext(".//d:useBuiltinTransports", namespaces=ns) == "false"
    assert rosenv.DDS_PROFILE[0] not in rosenv.ros_child_env({"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"})
    assert rosenv.DDS_PROFILE[0] not in rosenv.ros_child_env(
        {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"})


def test_child_env_keeps_the_users_choices():
    base = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_DOMAIN_ID": "7",
            "AMENT_PREFIX_PATH": os.pathsep.join(["/opt/other", sys.prefix])}
    env = rosenv.ros_child_env(base)
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    assert env["ROS_DOMAIN_ID"] == "7"
    assert env["AMENT_PREFIX_PATH"] == base["AMENT_PREFIX_PATH"]   # already listed: unchanged
    assert base["ROS_DOMAIN_ID"] == "7"   # the base mapping itself is not modified
    assert rosenv.ros_child_env(base, domain_id=42)["ROS_DOMAIN_ID"] == "42"


def test_child_env_treats_empty_range_as_unset():
    assert rosenv.ros_child_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": ""})[
        "ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


def test_bad_domain_id_is_refused():
    for bad in (-1, 233, 1.5, True):
        try:
            rosenv.ros_child_env({}, domain_id=bad)
        except ValueError:
            continue
        raise AssertionError(f"domain id {bad!r} accepted")


def test_domain_ids_are_exclusive_across_processes(ros_domain_id):
    """Another session (a child process) cannot take the id this session holds."""
    other = rosenv.pick_free_domain_id()
    try:
        assert other != ros_domain_id
        code = ("from dct_sim import rosenv; "
                f"print(rosenv.pick_free_domain_id([{ros_domain_id}, {other}, 0]))")
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True, timeout=60).stdout.split()
        assert out == ["0"], out   # both held by us: the child gets the only free one
    finally:
        rosenv.release_domain_id(other)
    # released: now free for others
    code = f"from dct_sim import rosenv; print(rosenv.pick_free_domain_id([{other}]))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60).stdout.split()
    assert out == [str(other)]


def test_no_free_domain_id_is_one_line_error(ros_domain_id):
    try:
        rosenv.pick_free_domain_id([ros_domain_id])
    except RuntimeError as err:
        assert "\n" not in str(err)
    else:
        raise AssertionError("held id handed out twice")


def test_procs_cleanup_stops_the_whole_group_even_if_it_ignores_signals(tmp_path):
    """The procs fixture's teardown: SIGINT, SIGTERM, then SIGKILL to each group it started."""
    import signal
    import time

    from conftest import ChildProcesses

    manager = ChildProcesses(tmp_path)
    manager.stop_sequence = ((signal.SIGINT, 0.5), (signal.SIGTERM, 0.5), (signal.SIGKILL, 2.0))
    child = manager.start(["sh", "-c", 'trap "" INT TERM; sleep 600 & echo $! ; wait'],
                          name="stubborn")
    deadline = time.monotonic() + 10
    while not child.stdout().strip() and time.monotonic() < deadline:
        time.sleep(0.02)
    grandchild = int(child.stdout().split()[0])
    assert os.getpgid(grandchild) == child.pid != os.getpgid(0)
    assert child.stop(signal.SIGINT, timeout=0.3) is None   # ignored, as meant
    notes = manager.cleanup()
    assert any("SIGTERM" in n for n in notes), notes
    assert child.popen.returncode == -signal.SIGKILL
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        try:
            os.kill(grandchild, 0)
        except ProcessLookupError:
            break
        time.sleep(0.02)
    else:
        raise AssertionError(f"grandchild {grandchild} survived the cleanup")
