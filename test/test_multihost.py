"""The nodes on two "hosts": two Linux network namespaces joined by one veth pair, made here
(docs/MULTI_HOST.md is the recipe this follows).

``plant``, ``actuator`` and ``engine`` run in namespace A (the rig PC); ``tcu``, ``recorder`` and
``sim_clock`` in namespace B (the controller), each started as ``ip netns exec <ns> <node>`` with
the recipe's environment, once per discovery set-up (``SUBNET``; ``LOCALHOST`` +
``ROS_STATIC_PEERS``). Each namespace has only ``lo`` and its end of the veth pair, with a
private /30 address that exists nowhere else, and the nodes use UDPv4 only (no shared memory: the
namespaces share /dev/shm, two real machines do not). The test proves that the traffic went over
that pair (only those interfaces exist; the veth counters agree end to end and moved by at least
the messages the lockstep must exchange; a capture on B's end saw exactly those frames, all RTPS
between the two addresses) and that the distributed run is bit for bit the monolithic reference,
like the single-host run (test_lockstep.py). A second test runs ``dct-sim run --tcu external`` in
A with our ``tcu`` node in B.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from conftest import ChildProcesses, no_traceback
from dct_sim import rosenv
from dct_sim.bags.series import series_from_bag
from dct_sim.config import load_config
from dct_sim.cosim import simulate, summarise
from test_nodes_support import node_argv

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")

SIDE_A = ("engine", "actuator", "plant")        # the rig PC
SIDE_B = ("tcu", "recorder", "sim_clock")       # the controller
STATS = ("rx_packets", "tx_packets", "rx_bytes", "tx_bytes")


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=20)


def _skip_reason() -> str | None:
    if shutil.which("ip") is None:
        return "no `ip` (iproute2): cannot create network namespaces"
    if os.geteuid() != 0:
        return "not root: cannot create network namespaces"
    return None


@dataclass
class Host:
    """One side: a network namespace with ``lo`` and one veth end."""
    ns: str
    veth: str
    addr: str
    peer_addr: str

    def env(self, base: dict[str, str], discovery: str) -> dict[str, str]:
        """The recipe's environment for the nodes on this side (docs/MULTI_HOST.md):
        ``discovery`` "SUBNET" (multicast on the link) or "LOCALHOST+peer" (unicast to the
        other side's address only); UDPv4 only, so that nothing goes through /dev/shm."""
        env = dict(base)
        env.pop("ROS_STATIC_PEERS", None)
        if discovery == "defaults":                  # the project's: LOCALHOST, shared memory
            env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
            return env
        if discovery == "SUBNET":
            env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
        else:
            env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
            env["ROS_STATIC_PEERS"] = self.peer_addr
        env["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
        return env

    def operstate(self) -> str:
        return _in_ns(self.ns, "cat", f"/sys/class/net/{self.veth}/operstate").strip()

    def links(self) -> list[str]:
        out = _ip("-n", self.ns, "-j", "link", "show").stdout
        return sorted(link["ifname"] for link in json.loads(out))

    def stats(self) -> dict[str, int]:
        """The veth end's counters, read in its namespace (/sys/class/net/<if>/statistics)."""
        d = f"/sys/class/net/{self.veth}/statistics"
        return dict(zip(STATS, map(int, _in_ns(self.ns, "cat", *(f"{d}/{s}" for s in STATS))
                                   .split())))


def _in_ns(ns: str, *argv: str) -> str:
    return subprocess.run(["ip", "netns", "exec", ns, *argv], capture_output=True, text=True,
                          check=True, timeout=20).stdout


@dataclass
class TwoHosts:
    a: Host
    b: Host
    procs: ChildProcesses
    base_env: dict[str, str]
    discovery: str = "SUBNET"

    def start(self, host: Host, argv: list, name: str):
        """``ip netns exec <ns> <argv>`` in its own process group. The pid is the node's own:
        ``ip netns exec`` and the node's wrapper script exec, they do not fork."""
        return self.procs.start(["ip", "netns", "exec", host.ns, *map(str, argv)],
                                env=host.env(self.base_env, self.discovery), name=name)

    def node(self, host: Host, name: str, *params: str):
        return self.start(host, node_argv(name, *params), name)

    def counters(self) -> dict[str, dict[str, int]]:
        return {"a": self.a.stats(), "b": self.b.stats()}

    def capture(self, host: Host, out: Path):
        """Capture every frame on ``host``'s veth end (multihost_capture.py) until stopped."""
        child = self.procs.start(["ip", "netns", "exec", host.ns, sys.executable,
                                  Path(__file__).with_name("multihost_capture.py"), host.veth,
                                  out], name=f"capture-{host.veth}")
        deadline = time.monotonic() + 10
        while "capturing" not in child.stdout():
            assert child.running() and time.monotonic() < deadline, child.describe()
            time.sleep(0.02)
        return child

    def stop_all(self, capture) -> dict:
        """Stop every node (their last DDS messages sent), then the capture: the counters stand
        still and the capture holds every frame. The capture's summary."""
        for child in reversed(self.procs.children):
            if child is not capture:
                assert child.stop(signal.SIGINT, 5.0) is not None, child.describe()
        # the kernel still sends the IGMP leave reports of the closed multicast sockets, the
        # last ones after a random delay of up to 1 s: wait until the counters stand still
        deadline, last, still_since = time.monotonic() + 10, None, time.monotonic()
        while time.monotonic() < deadline:
            now = self.counters()
            if now != last:
                last, still_since = now, time.monotonic()
            elif time.monotonic() - still_since >= 2.0:
                break
            time.sleep(0.1)
        assert capture.stop(signal.SIGINT, 5.0) == 0, capture.describe()
        out = Path(capture.argv[-1])
        notes = self.procs.cleanup()
        assert not notes, notes
        return json.loads(out.read_text())


@pytest.fixture
def two_hosts(tmp_path: Path):
    """Namespaces dctA<pid> and dctB<pid>, veth dva<pid> <-> dvb<pid>, 10.213.<pid % 256>.1/30
    and .2/30; deleted at teardown after every process started through it has been stopped."""
    reason = _skip_reason()
    if reason:
        pytest.skip(reason)
    pid = os.getpid()
    net = f"10.213.{pid % 256}"
    a = Host(f"dctA{pid}", f"dva{pid}", f"{net}.1", f"{net}.2")
    b = Host(f"dctB{pid}", f"dvb{pid}", f"{net}.2", f"{net}.1")
    made: list[str] = []
    procs = ChildProcesses(tmp_path / "procs")
    try:
        for host in (a, b):
            r = _ip("netns", "add", host.ns, check=False)
            if r.returncode != 0:
                pytest.skip(f"cannot create a network namespace: {r.stderr.strip()}")
            made.append(host.ns)
            # no IPv6: the kernel's own packets (DAD, MLD) would be the only non-DDS traffic
            _in_ns(host.ns, "sh", "-c", "echo 1 > /proc/sys/net/ipv6/conf/default/disable_ipv6")
        r = _ip("link", "add", a.veth, "netns", a.ns, "type", "veth",
                "peer", "name", b.veth, "netns", b.ns, check=False)
        if r.returncode != 0:
            pytest.skip(f"cannot create a veth pair: {r.stderr.strip()}")
        for host in (a, b):
            _ip("-n", host.ns, "addr", "add", f"{host.addr}/30", "dev", host.veth)
            _ip("-n", host.ns, "link", "set", "lo", "up")
            _ip("-n", host.ns, "link", "set", host.veth, "up")
        # static neighbours: no ARP, so that every frame on the link is the nodes' own
        for host, peer in ((a, b), (b, a)):
            mac = json.loads(_ip("-n", peer.ns, "-j", "link", "show", peer.veth).stdout)[0]
            _ip("-n", host.ns, "neigh", "replace", peer.addr, "lladdr", mac["address"], "dev",
                host.veth, "nud", "permanent")
        # Fast DDS takes the list of interfaces when a participant is created: a node started
        # before its link is up (here ~1 s after `ip link set up`) never talks over it
        deadline = time.monotonic() + 10
        while {a.operstate(), b.operstate()} != {"up"}:
            assert time.monotonic() < deadline, f"veth not up: {a.operstate()}, {b.operstate()}"
            time.sleep(0.05)
        base = rosenv.ros_child_env()                # the session's private ROS_DOMAIN_ID
        for k in [k for k in base if k.startswith(rosenv.TRANSPORT_VARS_PREFIXES)]:
            del base[k]                              # the project's one-host profile
        yield TwoHosts(a, b, procs, base)
    finally:
        notes = procs.cleanup()
        for ns in made:
            _ip("netns", "del", ns, check=False)
        if notes:
            print("cleanup:", *notes, sep="\n  ")


def assert_confined(hosts: TwoHosts, before: dict, after: dict, cap: dict, steps: int,
                    a_to_b: int = 4, b_to_a: int = 1) -> dict:
    """Only lo and the veth end in each namespace; what one end sent the other received; at
    least the lockstep's own messages crossed, per step ``a_to_b`` and ``b_to_a`` (recorder in
    B: PlantState(k) A -> B twice (tcu, recorder), EngineOutput(k) and ActuatorOutput(k) A -> B
    (recorder), ActuatorCommand(k) B -> A (actuator)). The capture on B's end (``cap``) saw
    exactly the frames the counters counted, IPv4 only, every UDP datagram RTPS (the domain's
    discovery ports among them), between the two addresses or to the discovery group. IPv6
    is off and the neighbours are static (no ARP): no frame but the nodes' own."""
    for host in (hosts.a, hosts.b):
        assert host.links() == sorted(["lo", host.veth]), host.links()
    assert after["a"]["tx_packets"] == after["b"]["rx_packets"] and \
        after["b"]["tx_packets"] == after["a"]["rx_packets"], after
    d = {side: {s: after[side][s] - before[side][s] for s in STATS} for side in before}
    assert d["b"]["rx_packets"] >= a_to_b * steps and d["a"]["rx_packets"] >= b_to_a * steps, d
    assert cap["dropped"] == 0, cap
    assert (cap["in"]["frames"], cap["out"]["frames"]) == \
        (d["b"]["rx_packets"], d["b"]["tx_packets"]), (cap, d)
    port0 = 7400 + 250 * int(os.environ["ROS_DOMAIN_ID"])     # RTPS default port mapping
    for direction, src, dst, n in (("in", hosts.a, hosts.b, a_to_b), ("out", hosts.b, hosts.a,
                                                                      b_to_a)):
        c = cap[direction]
        assert set(c["ethertypes"]) == {"0x0800"}, c          # IPv4 only: no ARP, no IPv6
        assert c["other_udp"] == 0 and c["rtps"] == c["udp"] >= n * steps, c
        # every frame: an RTPS datagram, a later fragment of one, or the kernel's own answer to
        # the nodes' sockets: IGMP membership reports, ICMP destination unreachable (type 3)
        assert set(c["not_udp"]) <= {"igmp", "icmp3"}, c
        assert c["frames"] == c["udp"] + c["fragments"] + sum(c["not_udp"].values()), c
        # the domain's well-known ports carry the discovery (the Fast DDS of our wheels also
        # sends RTPS to ports 7000, 7001, ..., one per participant, outside the port mapping)
        assert str(port0) in c["rtps_ports"] or str(port0 + 10) in c["rtps_ports"], \
            (port0, c["rtps_ports"])
        assert set(c["ip_pairs"]) <= {f"{src.addr}>{dst.addr}", f"{src.addr}>239.255.0.1"}, c
    return d


def equal_to_reference(series, info):
    """The bag's series and summary are the monolithic run's; the monolithic result."""
    ref = simulate(load_config())
    assert len(series) == len(ref.series)
    differ = [n for n in ref.series.dtype.names if not np.array_equal(
        series[n], ref.series[n], equal_nan=series[n].dtype.kind == "f")]
    assert not differ, f"fields differing from the monolithic run: {differ}"
    got = summarise(series, info["engine"], info["exchange_step_s"], 0.0)
    assert got == dict(ref.summary(), wall_time_s=0.0)
    assert got["events"]["lockup_s"] is not None
    return ref


def report(what: str, steps: int, d: dict, cap: dict, t0: float) -> None:
    ports = sorted(set(cap["in"]["rtps_ports"]) | set(cap["out"]["rtps_ports"]), key=int)
    print(f"{what}: {steps} steps; captured RTPS A->B {cap['in']['rtps']}, B->A "
          f"{cap['out']['rtps']} on ports {', '.join(ports)}; "
          f"veth A->B {d['b']['rx_packets']} packets "
          f"{d['b']['rx_bytes']} B, B->A {d['a']['rx_packets']} packets {d['a']['rx_bytes']} B; "
          f"{time.monotonic() - t0:.1f} s")


@pytest.mark.parametrize("discovery", ["SUBNET", "LOCALHOST+peer"])
def test_two_namespaces_equal_the_single_host_run(two_hosts: TwoHosts, tmp_path: Path,
                                                   discovery: str):
    t0 = time.monotonic()
    hosts = two_hosts
    hosts.discovery = discovery
    before = hosts.counters()
    capture = hosts.capture(hosts.b, tmp_path / "capture.json")
    children = [hosts.node(hosts.a, n) for n in SIDE_A]
    bag = tmp_path / "bag"
    children.append(hosts.node(hosts.b, "tcu"))
    rec = hosts.node(hosts.b, "recorder", f"bag_path:={bag}")
    clock = hosts.node(hosts.b, "sim_clock")
    children += [rec, clock]
    code = clock.wait(60)
    assert code == 0, "\n".join(c.describe() for c in children)
    assert rec.wait(20) == 0, rec.describe()
    assert "done" in clock.stdout(), clock.describe()
    stderr = [c.stderr() for c in children]
    cap = hosts.stop_all(capture)
    after = hosts.counters()
    assert no_traceback(stderr)
    series, info = series_from_bag(bag, with_info=True)
    d = assert_confined(hosts, before, after, cap, len(series))
    equal_to_reference(series, info)
    report(f"two namespaces, {discovery}", len(series), d, cap, t0)


def test_dct_sim_run_tcu_external_across_namespaces(two_hosts: TwoHosts, tmp_path: Path):
    """``dct-sim run --tcu external`` on the rig side, our tcu node on the controller side."""
    t0 = time.monotonic()
    hosts = two_hosts
    before = hosts.counters()
    capture = hosts.capture(hosts.b, tmp_path / "capture.json")
    bag, summary_json = tmp_path / "bag", tmp_path / "summary.json"
    run = hosts.start(hosts.a, [Path(sys.executable).parent / "dct-sim", "run", "--tcu",
                                "external", "--out", bag, "--summary-json", summary_json,
                                "--quiet"], "dct-sim-run")
    tcu = hosts.node(hosts.b, "tcu")
    code = run.wait(90)
    assert code == 0, run.describe() + tcu.describe()
    assert f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} (from the environment)" in run.stderr()
    stderr = [run.stderr(), tcu.stderr()]
    cap = hosts.stop_all(capture)
    after = hosts.counters()
    assert no_traceback(stderr)
    series, info = series_from_bag(bag, with_info=True)
    # recorder in A: PlantState(k) A -> B (tcu); ActuatorCommand(k) B -> A (actuator, recorder)
    d = assert_confined(hosts, before, after, cap, len(series), a_to_b=1, b_to_a=2)
    ref = equal_to_reference(series, info)
    summary = json.loads(summary_json.read_text())
    assert summary.pop("tcu") == "tcu (lockstep)", summary
    assert dict(summary, wall_time_s=0.0) == json.loads(json.dumps(
        dict(ref.summary(), wall_time_s=0.0)))
    report("dct-sim run --tcu external in A, tcu in B", len(series), d, cap, t0)


def test_project_defaults_stay_in_their_namespace(two_hosts: TwoHosts):
    """Control: with the project's defaults (LOCALHOST, shared memory) the two sides never meet
    -- each namespace is a host of its own, and nothing at all goes over the veth."""
    hosts = two_hosts
    hosts.discovery = "defaults"
    before = hosts.counters()
    side_a = [hosts.node(hosts.a, n) for n in SIDE_A]
    clock = hosts.node(hosts.b, "sim_clock", "participants:=[engine,actuator,plant]",
                       "participant_timeout_s:=4.0")
    assert clock.wait(30) == 1, clock.describe()
    assert "participants missing after 4 s: engine, actuator, plant" in clock.stderr(), \
        clock.describe()
    assert all(c.running() for c in side_a), "\n".join(c.describe() for c in side_a)
    after = hosts.counters()
    assert after == before, (before, after)
