"""A node's start: from its process start to its first JOIN (LockstepAck) on the domain, for
each participant, wall time and the node's CPU seconds at that moment; ``--vs`` another
installation's nodes, in turns.

    .venv/bin/python benchmarks/node_start.py [--runs 5] [--nodes engine,actuator,plant]
                                              [--vs OTHER/.venv]

Each node is started as `ros2 run dct_sim <node>` starts it (``<venv>/lib/dct_sim/<node>``) on
a private ROS_DOMAIN_ID, with an observer in this process waiting for its JOIN; it is then
stopped (SIGINT, SIGKILL after 5 s, by PID). The physics nodes load their compiled kernels
while they are built, so the figure includes what their first step would otherwise pay.
Medians per node and installation, and the ratio this / other.
"""
from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.append(str(ROOT))
CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


class Observer:
    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from dct_interfaces.msg import LockstepAck
        from dct_sim import topics
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("node_start_bench", context=self.context,
                                      start_parameter_services=False)
        self.joined: dict[str, float] = {}
        self.node.create_subscription(LockstepAck, topics.LOCKSTEP_ACK, self._on_ack,
                                      topics.qos_for(topics.LOCKSTEP_ACK))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _on_ack(self, msg) -> None:
        if msg.kind == 0:                    # JOIN
            self.joined.setdefault(msg.participant, time.monotonic())

    def close(self) -> None:
        import rclpy
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def one(venv: Path, node: str, observer: Observer, env: dict) -> tuple[float, float]:
    exe = venv / "lib" / "dct_sim" / node
    observer.joined.pop(node, None)
    t0 = time.monotonic()
    proc = subprocess.Popen([str(exe)], env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        while node not in observer.joined:
            if proc.poll() is not None:
                err = proc.stderr.read().decode(errors="replace").strip().splitlines()
                raise SystemExit(f"node_start.py: {exe} exited with {proc.returncode} before it "
                                 f"joined: {err[-1] if err else 'no output'}")
            if time.monotonic() - t0 > 60:
                raise SystemExit(f"node_start.py: {exe} did not join within 60 s")
            observer.executor.spin_once(timeout_sec=0.005)
        wall = observer.joined[node] - t0
        cpu = cpu_seconds(proc.pid)
        return wall, cpu
    finally:
        try:
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(5)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)
        except ProcessLookupError:
            pass
        proc.stderr.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--nodes", default="engine,actuator,plant")
    ap.add_argument("--vs", metavar="VENV", help="another installation's .venv, in turns")
    args = ap.parse_args(argv)
    from dct_sim import rosenv
    nodes = [n.strip() for n in args.nodes.split(",") if n.strip()]
    venvs = {"this": Path(sys.executable).parent.parent}
    if args.vs:
        venvs["other"] = Path(args.vs).resolve()
    for label, venv in venvs.items():
        for n in nodes:
            if not (venv / "lib" / "dct_sim" / n).is_file():
                print(f"node_start.py: {label}: no node {n} in {venv} (run its ./setup.sh)",
                      file=sys.stderr)
                return 2
    domain = rosenv.pick_quiet_domain_id()
    try:
        env = rosenv.ros_child_env(domain_id=domain)
        os.environ.update({"ROS_DOMAIN_ID": env["ROS_DOMAIN_ID"],
                           "ROS_AUTOMATIC_DISCOVERY_RANGE": env["ROS_AUTOMATIC_DISCOVERY_RANGE"]})
        observer = Observer()
        got = {(lab, n): [] for lab in venvs for n in nodes}
        try:
            for r in range(args.runs):
                for n in nodes:
                    for lab, venv in venvs.items():
                        child_env = env if lab == "this" else \
                            {k: v for k, v in env.items() if k not in (
                                "LD_LIBRARY_PATH", "AMENT_PREFIX_PATH", "PYTHONPATH",
                                "_ROS_WHEELS_BOOTSTRAP_COMPLETE", "VIRTUAL_ENV")}
                        got[(lab, n)].append(one(venv, n, observer, child_env))
                print(f"round {r + 1}/{args.runs} done", file=sys.stderr, flush=True)
        finally:
            observer.close()
    finally:
        rosenv.release_domain_id(domain)
    med = statistics.median
    print(f"node start to its first JOIN, median of {args.runs} (load average "
          f"{os.getloadavg()[0]:.2f}); this: {venvs['this']}" +
          (f", other: {venvs['other']}" if args.vs else ""))
    for n in nodes:
        w, c = med(x[0] for x in got[("this", n)]), med(x[1] for x in got[("this", n)])
        line = f"{n:9s} this: {w:.2f} s wall, {c:.2f} s CPU"
        if args.vs:
            ow, oc = med(x[0] for x in got[("other", n)]), med(x[1] for x in got[("other", n)])
            line += f"; other: {ow:.2f} s wall, {oc:.2f} s CPU; this/other wall {w / ow:.2f}, " \
                    f"CPU {c / oc:.2f}"
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
