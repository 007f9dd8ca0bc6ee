"""Replay a rosbag2 MCAP bag: the `replay` node and `dct-sim replay BAG`.

    dct-sim replay bags/run1 [--rate R] [--clock-rate HZ] [--loop] [--topics T ...]
    ros2 run dct_sim replay --ros-args -p bag_path:=bags/run1 -p rate:=0.1 [-p clock_rate_hz:=50.0]

Every recorded message is published serialized (no decode/re-encode) on its original topic with
its original type and the QoS it was recorded with (``offered_qos_profiles``; the project's
profile if the bag has none). ``/clock`` is published from the recorded log times (the stamps,
for bags from our recorder; the receive times for other rosbag2 bags): whenever the log time
advances, before the messages of that time, so a node with ``use_sim_time`` sees each message
at its recorded time. A ``/clock`` topic in the bag is then not replayed (it would repeat);
with ``--no-clock`` (``publish_clock:=false``) the recorded one is replayed as it is.
``--clock-rate HZ`` (``clock_rate_hz``; needs a rate > 0) publishes /clock instead at HZ of wall
time, each one the recorded time of that instant (start + elapsed wall x rate, never going
back), and the last recorded time at the end: a ``use_sim_time`` node's timers then fire
smoothly, at most 1/HZ of wall time late, whatever the bag's message times
(``benchmarks/replay_clock.py`` measures the cost).

Pacing: message i is published at wall time start + (log_i - log_0) / rate. ``--rate 0`` means
as fast as possible; subscribers with keep_last 100 queues may then drop messages. Bags from
other tools work when their types are importable here (same message packages installed).

It logs (ROS logger) one line at the start, progress at most every ``PROGRESS_PERIOD_S`` (2 s)
and one at the end. ``config_file`` (optional, the parameter every dct_sim node has) must load;
a bag recorded with other values (its ``config_sha256``) gets a warning.
"""
from __future__ import annotations

import signal
import sys
import time

from dct_sim import topics as T
from dct_sim.nodes.common import shutdown_node

PROGRESS_PERIOD_S = 2.0     # a progress line at most this often (none per message)


class ReplayError(Exception):
    pass


def _profile(rec) -> object:
    if rec.offered_qos_profiles:
        spec = rec.offered_qos_profiles[0]
        if spec.history == "keep_last" and spec.depth <= 0:
            spec = T.QosSpec(spec.reliability, spec.durability, "keep_last", T.DATA_DEPTH)
        return spec.to_profile()
    return T.qos_for(rec.name)


class Replayer:
    def __init__(self, node, bag_path: str, rate: float = 1.0, loop: bool = False,
                 topics: list[str] | None = None, publish_clock: bool = True,
                 allow_partial: bool = False, clock_rate_hz: float = 0.0):
        from dct_sim.bags.reader import BagReadError
        from dct_sim.bags.verify import open_bag
        self.node = node
        self.log = node.get_logger()
        if rate < 0:
            raise ReplayError("rate must be >= 0 (0 = as fast as possible)")
        if not (clock_rate_hz >= 0 and clock_rate_hz <= 10_000):
            raise ReplayError(f"clock rate {clock_rate_hz:g} Hz: expected 0 (at every recorded "
                              "time) up to 10000 Hz")
        if clock_rate_hz > 0 and (rate == 0 or not publish_clock):
            raise ReplayError("a clock rate needs a playback rate > 0 and /clock published")
        self.clock_rate_hz = clock_rate_hz
        try:
            # verified before anything is published (a damaged bag: one line, unless
            # allow_partial: then only its verified part, with a warning)
            self.reader = open_bag(bag_path, allow_partial=allow_partial)
            recs = self.reader.topics()
        except BagReadError as err:
            raise ReplayError(str(err)) from None
        if topics:
            unknown = [t for t in topics if t not in recs]
            if unknown:
                raise ReplayError(f"not in the bag: {', '.join(unknown)} "
                                  f"(bag has {', '.join(sorted(recs))})")
            recs = {t: recs[t] for t in topics}
        self.rate = rate
        self.loop = loop
        self.publish_clock = publish_clock
        self.pubs = {}
        skipped = []
        for name, rec in recs.items():
            if publish_clock and name == T.CLOCK:
                continue
            if rec.message_encoding != "cdr":
                skipped.append(f"{name} (encoding {rec.message_encoding})")
                continue
            try:
                cls = T.message_class(rec.type)
            except (ImportError, AttributeError, ValueError):
                skipped.append(f"{name} (type {rec.type} not installed)")
                continue
            self.pubs[name] = node.create_publisher(cls, name, _profile(rec))
        for s in skipped:
            self.log.warning(f"not replayed: {s}")
        if not self.pubs:
            raise ReplayError("nothing to replay" + (f": {'; '.join(skipped)}" if skipped else ""))
        self.clock_pub = None
        if publish_clock:
            from rosgraph_msgs.msg import Clock
            self._clock_cls = Clock
            self.clock_pub = node.create_publisher(Clock, T.CLOCK, T.qos_for(T.CLOCK))
        self.published = {t: 0 for t in self.pubs}
        self.clock_published = 0
        self._clock_ns = -1
        self.bag_path = bag_path
        meta = self.reader.metadata or _metadata(bag_path)
        self.planned = sum(t.message_count for t in meta.topics if t.name in self.pubs) \
            if meta is not None else None         # messages of one pass (metadata.yaml says)
        self.custom_data = dict(meta.custom_data or {}) if meta is not None else {}

    def wait_for_subscribers(self, timeout_s: float, stop) -> bool:
        """Wait until every publisher has a subscriber (or timeout); True if they all have."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not stop():
            if all(p.get_subscription_count() > 0 for p in self.pubs.values()):
                time.sleep(0.2)   # let the matching settle on both sides
                return True
            time.sleep(0.02)
        return False

    def _clock(self, ns: int) -> None:
        if ns < self._clock_ns:
            return                            # sim time never goes back
        self._clock_ns = ns
        msg = self._clock_cls()
        msg.clock.sec, msg.clock.nanosec = divmod(ns, 1_000_000_000)
        self.clock_pub.publish(msg)
        self.clock_published += 1

    def play_once(self, stop) -> bool:
        """Publish the bag once; False if stopped. Logs progress at most every
        :data:`PROGRESS_PERIOD_S` (a clock read per message, no line)."""
        start_wall = time.monotonic()
        first = None
        last_clock = None
        report_at = start_wall + PROGRESS_PERIOD_S
        self._clock_ns = -1                   # a new pass (loop) starts its time again
        period = 1.0 / self.clock_rate_hz if self.clock_rate_hz > 0 else None
        next_tick = start_wall
        for m in self.reader.messages(list(self.pubs)):
            if stop():
                return False
            if first is None:
                first = m.log_time_ns
            if time.monotonic() >= report_at:
                report_at = time.monotonic() + PROGRESS_PERIOD_S
                self._log_progress((m.log_time_ns - first) * 1e-9)
            if self.rate > 0:
                due = start_wall + (m.log_time_ns - first) * 1e-9 / self.rate
                while True:
                    now = time.monotonic()
                    if period is not None and now >= next_tick:
                        next_tick = self._tick(next_tick, period, now, start_wall, first,
                                               m.log_time_ns)
                    wait = due - now
                    if wait <= 0 or stop():
                        break
                    time.sleep(min(wait, 0.05, next_tick - now if period else 0.05))
                if stop():
                    return False
            if period is None and self.clock_pub is not None and \
                    (last_clock is None or m.log_time_ns > last_clock):
                self._clock(m.log_time_ns)
                last_clock = m.log_time_ns
            self.pubs[m.topic].publish(m.data)
            self.published[m.topic] += 1
            last_clock = m.log_time_ns
        if period is not None and last_clock is not None:
            self._clock(last_clock)           # the bag's last time, reached
        if self.reader.truncated:
            self.log.warning(f"bag was cut short ({self.reader.truncation_reason}); "
                             "replayed every complete chunk")
        return True

    def _tick(self, next_tick: float, period: float, now: float, start_wall: float,
              first_ns: int, due_ns: int) -> float:
        """One /clock of the wall grid: the recorded time of this instant (not past the next
        message's); the next grid instant (after a stall: from now, no burst)."""
        ns = first_ns + int(round((now - start_wall) * self.rate * 1e9))
        self._clock(min(ns, due_ns))
        next_tick += period
        return next_tick if next_tick > now else now + period

    def _log_progress(self, played_s: float) -> None:
        done = sum(self.published.values())
        of = f" of {self.planned}" if self.planned and not self.loop else ""
        self.log.info(f"played {played_s:.3f} s of recorded time, {done}{of} messages")

    def run(self, stop) -> None:
        """Play the bag (again and again with ``loop``) until done or ``stop()``; logs a start
        line, progress (:meth:`play_once`) and an end line."""
        what = f"{self.planned} messages" if self.planned is not None else "its messages"
        self.log.info(f"replay of {self.bag_path} started: {what} on {len(self.pubs)} topics, "
                      f"rate {self.rate:g}" + (" (as fast as possible)" if self.rate == 0 else "")
                      + (", looping" if self.loop else "")
                      + ((f", /clock at {self.clock_rate_hz:g} Hz" if self.clock_rate_hz else
                          ", /clock from the stamps") if self.clock_pub is not None else ""))
        t0 = time.monotonic()
        passes = 0
        while not stop():
            finished = self.play_once(stop)
            passes += finished
            if not finished or not self.loop:
                break
        self.log.info(f"replay of {self.bag_path} ended: {'stopped' if stop() else 'done'}, "
                      f"{sum(self.published.values())} messages, {self.clock_published} /clock"
                      f" in {time.monotonic() - t0:.3f} s wall"
                      + (f", {passes} passes" if self.loop else ""))

    def check_config(self, config_file: str) -> None:
        """``config_file`` (the parameter every dct_sim node takes) must load; warn if the bag's
        metadata names another configuration (its ``config_sha256``, written by the recorder)."""
        from dct_sim.nodes.recorder import config_metadata
        mine = config_metadata(config_file)
        theirs = self.custom_data.get("config_sha256")
        if theirs and theirs != mine["config_sha256"]:
            self.log.warning(f"{self.bag_path} was recorded with "
                             f"{self.custom_data.get('config_file', 'another configuration')}, "
                             f"not with the values of {mine['config_file']}")


def _metadata(bag_path: str):
    """The bag directory's metadata.yaml, or None (a bare .mcap file, or none readable)."""
    from pathlib import Path
    from dct_sim.bags.metadata import BagMetadata, MetadataError
    p = Path(bag_path)
    if not (p / "metadata.yaml").is_file():
        return None
    try:
        return BagMetadata.load(p)
    except (MetadataError, OSError):
        return None


def _install_signals(stop: dict):
    def handler(signum, _frame):
        stop["sig"] = signum
    return {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}


def replay(bag: str, rate: float = 1.0, loop: bool = False, topics: list[str] | None = None,
           publish_clock: bool = True, wait_subscribers_s: float = 0.0, args=None,
           node_name: str = "replay", allow_partial: bool = False,
           clock_rate_hz: float = 0.0) -> dict:
    """Run a replay in this process (initialises and shuts down rclpy). Returns counts."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    stop = {"sig": None}
    old = _install_signals(stop)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = rclpy.create_node(node_name)
        rp = Replayer(node, bag, rate, loop, topics, publish_clock, allow_partial, clock_rate_hz)
        is_stopped = lambda: stop["sig"] is not None  # noqa: E731
        if wait_subscribers_s > 0 and not rp.wait_for_subscribers(wait_subscribers_s, is_stopped):
            node.get_logger().warning("not every topic has a subscriber; replaying anyway")
        rp.run(is_stopped)
        time.sleep(0.2 if not is_stopped() else 0.0)   # let the last samples go out
        return {"published": rp.published, "clock": rp.clock_published,
                "stopped": is_stopped()}
    finally:
        shutdown_node(node, old)


# -- dct-sim replay ---------------------------------------------------------------------------
def add_arguments(parser) -> None:
    parser.add_argument("bag", help="bag directory (or .mcap file)")
    parser.add_argument("--rate", type=float, default=1.0,
                        help="playback rate relative to recorded time (default 1; 0 = flat out)")
    parser.add_argument("--loop", action="store_true", help="start again at the end")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC", help="replay only these topics")
    parser.add_argument("--no-clock", action="store_true",
                        help="do not publish /clock from the stamps (replay a recorded /clock)")
    parser.add_argument("--clock-rate", type=float, default=0.0, metavar="HZ",
                        help="publish /clock at HZ of wall time (the recorded time of each "
                             "instant) instead of at every recorded time (default 0: at every "
                             "recorded time); needs --rate > 0")
    parser.add_argument("--wait-subscribers", type=float, default=0.0, metavar="S",
                        help="wait up to S seconds for a subscriber on every topic first")
    from dct_sim.bags.verify import add_allow_partial_argument
    add_allow_partial_argument(parser)


def run(args) -> int:
    from dct_sim.errors import UserError
    try:
        res = replay(args.bag, rate=args.rate, loop=args.loop, topics=args.topics,
                     publish_clock=not args.no_clock, wait_subscribers_s=args.wait_subscribers,
                     allow_partial=args.allow_partial, clock_rate_hz=args.clock_rate)
    except ReplayError as err:
        raise UserError(str(err)) from None
    total = sum(res["published"].values())
    print(f"replayed {total} messages on {len(res['published'])} topics"
          + (f", {res['clock']} /clock" if res["clock"] else "")
          + (" (stopped)" if res["stopped"] else ""))
    return 130 if res["stopped"] else 0


# -- ros2 run dct_sim replay --------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from dct_sim.rosenv import default_ros_environment
    default_ros_environment()
    argv = list(sys.argv if argv is None else argv)
    stop = {"sig": None}
    old = _install_signals(stop)
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = rclpy.create_node("replay")
        from rcl_interfaces.msg import ParameterDescriptor
        from dct_sim.ros_params import START_ONLY_NOTE

        def p(name, default):          # read at start only: a later set is refused
            return node.declare_parameter(
                name, default, ParameterDescriptor(read_only=True, description=START_ONLY_NOTE))
        bag = str(p("bag_path", "").value)
        if not bag:
            print("replay: error: parameter bag_path is required", file=sys.stderr)
            return 2
        topics = [str(t) for t in p("topics", [""]).value if str(t)]
        config_file = str(p("config_file", "").value)
        try:
            rp = Replayer(node, bag, float(p("rate", 1.0).value), bool(p("loop", False).value),
                          topics or None, bool(p("publish_clock", True).value),
                          bool(p("allow_partial", False).value),
                          float(p("clock_rate_hz", 0.0).value))
            if config_file:
                rp.check_config(config_file)
        except (ReplayError, ValueError) as err:   # ValueError: a bad config_file (ConfigError)
            print(f"replay: error: {err}", file=sys.stderr)
            return 2
        is_stopped = lambda: stop["sig"] is not None  # noqa: E731
        wait = float(p("wait_subscribers_s", 0.0).value)
        if wait > 0:
            rp.wait_for_subscribers(wait, is_stopped)
        rp.run(is_stopped)
        return 0
    except KeyboardInterrupt:
        return 0
    finally:
        shutdown_node(node, old)


if __name__ == "__main__":
    sys.exit(main())
