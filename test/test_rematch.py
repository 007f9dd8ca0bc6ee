"""A reader that matched no writer although the ROS graph names one is made anew
(dct_sim.nodes.rematch, issue 17 item 4), with real rclpy and DDS in this process.

The one-sided discovery itself cannot be provoked at will; a writer whose QoS the reader cannot
match (best effort against a reliable reader) gives the same view from the reader's side: the
graph names a writer, the reader matched none."""
from __future__ import annotations

from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64

from dct_sim.nodes import rematch

TOPIC = "/dct_test/rematch"


def _reliable():
    return QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)


def _best_effort():
    return QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)


def test_an_unmatched_reader_with_a_known_writer_is_renewed_and_keeps_its_callback(ros_observer):
    node = ros_observer.node
    got: list[float] = []
    sub = node.create_subscription(Float64, TOPIC, lambda m: got.append(m.data), _reliable())
    sub.hot = False
    warnings: list[str] = []
    renewal = rematch.ReaderRenewal(node, warnings.append)
    assert renewal.due([sub], now=100.0) == []            # no writer in the graph: left alone
    incompatible = node.create_publisher(Float64, TOPIC, _best_effort())
    assert ros_observer.spin_until(lambda: node.count_publishers(TOPIC) >= 1, 10.0)
    assert sub.get_publisher_count() == 0                  # the graph names it, never matched
    assert "readers that matched no writer: " + TOPIC in rematch.unmatched_note(node, [sub])

    assert renewal.due([sub], now=101.0) == []            # unmatched since 101 s
    assert renewal.due([sub], now=101.0 + rematch.RENEW_AFTER_S / 2) == []
    assert renewal.due([sub], now=101.0 + rematch.RENEW_AFTER_S) == [sub]
    new = renewal.renew(sub, now=103.5)
    assert new is not sub and new.hot is False and new.topic_name == TOPIC
    assert sub not in list(node.subscriptions) and new in list(node.subscriptions)
    assert len(warnings) == 1 and TOPIC in warnings[0] and "made anew (1 of at most 3" in \
        warnings[0]

    # at most RENEW_MAX times: a writer with incompatible QoS never matches
    t = 103.5
    for _ in range(rematch.RENEW_MAX - 1):
        t += rematch.RENEW_AFTER_S + rematch.CHECK_PERIOD_S
        (due,) = renewal.due([new], now=t)
        new = renewal.renew(due, now=t)
    t += rematch.RENEW_AFTER_S + rematch.CHECK_PERIOD_S
    assert renewal.due([new], now=t) == []
    assert len(warnings) == rematch.RENEW_MAX

    # the renewed reader is a working one: a compatible writer matches it, its callback runs
    node.destroy_publisher(incompatible)
    good = node.create_publisher(Float64, TOPIC, _reliable())
    assert ros_observer.spin_until(lambda: new.get_publisher_count() >= 1, 10.0)
    assert rematch.unmatched_note(node, [new]) == ""
    good.publish(Float64(data=2.5))
    assert ros_observer.spin_until(lambda: got == [2.5], 10.0)
    assert renewal.due([new], now=t + 10.0) == []
    node.destroy_publisher(good)
    node.destroy_subscription(new)


def test_a_node_renews_its_unmatched_tick_reader_and_lives_on(procs, ros_observer):
    """A real engine node: a best-effort writer of the tick topic (the graph names it, the
    engine's reliable reader cannot match it) makes the engine renew that reader, say so in one
    line, and go on sending JOINs that count the reader as unmatched."""
    from dct_interfaces.msg import LockstepAck, LockstepTick

    from dct_sim import topics as T
    from test_nodes_support import start_node, wait_until

    engine = start_node(procs, "engine")
    tick_writer = ros_observer.node.create_publisher(LockstepTick, T.LOCKSTEP_TICK,
                                                     _best_effort())
    joins: list[int] = []
    acks = ros_observer.node.create_subscription(
        LockstepAck, T.LOCKSTEP_ACK,
        lambda m: joins.append(m.step) if m.participant == "engine" and m.kind == 0 else None,
        T.qos_for(T.LOCKSTEP_ACK))
    try:
        line = f"the reader of {T.LOCKSTEP_TICK} matched no writer for"
        assert ros_observer.spin_until(lambda: line in engine.stderr(), 60.0), engine.describe()
        assert "made anew (1 of at most 3" in engine.stderr()
        assert "Traceback" not in engine.stderr()
        n = len(joins)
        assert ros_observer.spin_until(lambda: len(joins) > n + 1, 10.0), engine.describe()
        assert engine.returncode() is None           # alive after the renewal
        assert joins[-1] >= 1                        # its JOIN counts the tick reader unmatched
    finally:
        ros_observer.node.destroy_subscription(acks)
        ros_observer.node.destroy_publisher(tick_writer)


def test_a_writer_no_reader_ever_discovers_is_started_again(procs, tmp_path):
    """The other half (issue 17 item 4, seen in benchmarks/under_load.py): the recorder's
    reader of /dct/tcu/command matched no writer and the recorder's graph named none, although
    the TCU had joined and its writer had matched the recorder. A renewed reader cannot help;
    a new writer process can. Fault injection (DCT_SIM_FAULT_HIDE_WRITER) makes the TCU's
    first start write its commands under another name; sim_clock names the reader and asks,
    dct-sim run starts the TCU (and sim_clock) again once, and the run is the monolith's."""
    import json

    from conftest import VENV_BIN, no_traceback
    from dct_sim.config import load_config
    from dct_sim.cosim import simulate

    marker, summary = tmp_path / "hidden-once", tmp_path / "summary.json"
    run = procs.start([str(VENV_BIN / "dct-sim"), "run", "--out", str(tmp_path / "bag"),
                       "--summary-json", str(summary)],
                      extra_env={rematch.FAULT_HIDE_WRITER: f"/dct/tcu/command:{marker}"},
                      name="dct-sim-run")
    assert run.wait(180) == 0, run.describe()
    assert marker.exists()                          # the fault was injected, once
    said = [x for x in run.stderr().splitlines() if "starting tcu again, once" in x]
    assert len(said) == 1 and "reader of /dct/tcu/command has discovered no writer" in said[0] \
        and "one-sided DDS discovery" in said[0], run.stderr()
    # the new sim_clock's progress only: the old one's FAILED (on its SIGINT) is forgotten
    progress = [x for x in run.stderr().splitlines() if x.lstrip().startswith("t =")]
    assert any("steps/s" in x for x in progress), run.stderr()
    assert "done: t =" in run.stderr() and "(100.0 %)" in run.stderr(), run.stderr()
    got = json.loads(summary.read_text())
    ref = json.loads(json.dumps(simulate(load_config()).summary()))
    assert {k: v for k, v in got.items() if k not in ("wall_time_s", "tcu")} == \
        {k: v for k, v in ref.items() if k != "wall_time_s"}
    assert no_traceback([run.stdout(), run.stderr()])


def test_join_notes_and_rediscovery_requests_read_back():
    from dct_sim.nodes import protocol as P
    assert P.parse_join_note(P.join_note("ab12")) == ("ab12", ())
    note = P.join_note("ab12", ["/dct/tcu/command", "/dct/lockstep/tick"])
    assert P.parse_join_note(note) == ("ab12", ("/dct/tcu/command", "/dct/lockstep/tick"))
    assert P.producer_of("/dct/tcu/command") == "tcu"
    assert P.producer_of("/dct/lockstep/tick") == "sim_clock" and P.producer_of("/x") is None
    reason = P.rediscover_reason(["tcu"], "recorder", ["/dct/tcu/command"], 3.04)
    roles, why = P.parse_rediscover(reason)
    assert roles == ["tcu"] and why.startswith("recorder's reader of /dct/tcu/command has "
                                               "discovered no writer for 3.0 s")
    assert P.parse_rediscover("participants missing") is None
