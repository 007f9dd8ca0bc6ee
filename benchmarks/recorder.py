"""Recorder throughput: messages/s ingested with no loss, and bag size per simulated second.

    .venv/bin/python benchmarks/recorder.py            # ~1 minute
    .venv/bin/python benchmarks/recorder.py --json

Two measurements, each with the recorder node (``ros2 run dct_sim recorder``) and the synthetic
publisher (``python -m dct_sim.bags.synthetic publish --pregenerate``: messages serialized
before the clock starts) as separate processes over real DDS (private domain, localhost):

1. lockstep: the publisher is the lockstep master; for every step it publishes /clock, the
   tick and the four data messages and waits for the recorder's ACK. Lossless by construction;
   the rate is the protocol's (one round trip per step), not the recorder's ingest limit.
2. free run (lockstep:=false): the publisher sends at a paced rate R; the bag's count is
   compared with what was published. The highest R with zero loss is the ingest capacity
   (the subscriber queues are keep_last 100, so a recorder that falls behind loses messages).

Bag size per simulated second is from the lockstep bag at the scenario's macro step (1e-4 s:
10,000 steps and 50,000 messages per simulated second).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from dct_sim import rosenv  # noqa: E402
from dct_sim.bags.reader import BagReader  # noqa: E402


class Proc:
    def __init__(self, argv, env, log: Path):
        self.log = log
        self.fh = open(log, "wb")
        self.p = subprocess.Popen([str(a) for a in argv], env=env, stdout=self.fh,
                                  stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                  start_new_session=True)

    def wait(self, timeout):
        try:
            return self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, sig=signal.SIGINT, timeout=5.0):
        if self.p.poll() is None:
            try:
                os.killpg(self.p.pid, sig)
            except ProcessLookupError:
                pass
        rc = self.wait(timeout)
        if rc is None:
            try:
                os.killpg(self.p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            rc = self.p.wait()
        self.fh.close()
        return rc


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process (all its threads), from /proc."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def recorder(env, bag: Path, log: Path, *params):
    argv = [rosenv.node_executable("recorder", env), "--ros-args", "-p", f"bag_path:={bag}"]
    for p in params:
        argv += ["-p", p]
    return Proc(argv, env, log)


def publisher(env, report: Path, log: Path, *args, sync: bool = False):
    if sync:
        env = {**env, "RMW_FASTRTPS_PUBLICATION_MODE": "SYNCHRONOUS"}
    return Proc([sys.executable, "-m", "dct_sim.bags.synthetic", "publish", "--pregenerate",
                 "--report", report, *args], env, log)


def bag_bytes(bag: Path) -> int:
    return sum(f.stat().st_size for f in bag.iterdir() if f.is_file())


def lockstep_run(env, tmp: Path, steps: int, dt: float, compression: str) -> dict:
    bag = tmp / f"lockstep_{compression}"
    rec = recorder(env, bag, tmp / f"rec_lockstep_{compression}.log", f"compression:={compression}")
    pub = publisher(env, tmp / "pub_lockstep.json", tmp / "pub_lockstep.log", "--steps", str(steps),
                    "--dt", str(dt), "--lockstep", "--participant", "recorder")
    prc = pub.wait(600)
    rrc = rec.wait(30)
    pub.stop()
    rec.stop()
    report = json.loads((tmp / "pub_lockstep.json").read_text())
    counts = BagReader(bag).count()
    published = report["published"]
    lost = sum(max(0, n - counts.get(t, 0)) for t, n in published.items())
    data_bytes = bag_bytes(bag)
    sim_s = steps * dt
    return {
        "mode": "lockstep", "compression": compression, "steps": steps, "exit": [prc, rrc],
        "published": sum(published.values()), "recorded": sum(counts.get(t, 0) for t in published),
        "lost": lost, "steps_per_s": round(report.get("steps_per_s", 0), 1),
        "msgs_per_s": round(report.get("msgs_per_s", 0), 1),
        "bag_bytes": data_bytes, "sim_s": sim_s,
        "bag_mb_per_sim_s": round(data_bytes / sim_s / 1e6, 3),
        "bytes_per_msg": round(data_bytes / max(1, sum(counts.values())), 1),
    }


def free_run(env, tmp: Path, steps: int, rate: float, sync: bool) -> dict:
    tag = (f"{int(rate)}" if rate else "max") + ("_sync" if sync else "_async")
    bag = tmp / f"free_{tag}"
    rec = recorder(env, bag, tmp / f"rec_free_{tag}.log", "lockstep:=false")
    rep = tmp / f"pub_free_{tag}.json"
    pub = publisher(env, rep, tmp / f"pub_free_{tag}.log", "--steps", str(steps),
                    "--rate", str(rate), "--no-status", "--hold", "1.0", sync=sync)
    t0 = time.monotonic()
    c0 = cpu_seconds(rec.p.pid)
    prc = pub.wait(600)
    wall = time.monotonic() - t0
    c1 = cpu_seconds(rec.p.pid)
    time.sleep(0.5)
    rrc = rec.stop(signal.SIGINT, timeout=10)
    report = json.loads(rep.read_text())
    counts = BagReader(bag).count()
    published = report["published"]
    recorded = sum(counts.get(t, 0) for t in published)
    return {"mode": "free", "publisher_mode": "synchronous" if sync else "asynchronous",
            "rate_target": rate or "flat out",
            "rate_achieved": round(report.get("msgs_per_s", 0), 1), "exit": [prc, rrc],
            "published": sum(published.values()), "recorded": recorded,
            "lost": sum(published.values()) - recorded,
            "recorder_cpu_share": round((c1 - c0) / wall, 2) if wall > 0 else None}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=4000, help="lockstep steps")
    ap.add_argument("--free-steps", type=int, default=20000,
                    help="free-run steps (5 messages each)")
    ap.add_argument("--rates", default="20000,40000,60000,80000,0",
                    help="free-run target rates, msgs/s (0 = flat out)")
    ap.add_argument("--dt", type=float, default=1e-4)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--keep", metavar="DIR", help="keep bags and logs in DIR")
    ap.add_argument("--no-lockstep", action="store_true", help="skip the lockstep runs")
    args = ap.parse_args(argv)
    domain = rosenv.pick_free_domain_id()
    env = rosenv.ros_child_env(domain_id=domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    results = []
    try:
        with tempfile.TemporaryDirectory(prefix="dct_bench_rec_") as d:
            tmp = Path(args.keep or d)
            tmp.mkdir(parents=True, exist_ok=True)
            for comp in (() if args.no_lockstep else ("zstd", "lz4")):
                results.append(lockstep_run(env, tmp, args.steps, args.dt, comp))
                if not args.json:
                    print(json.dumps(results[-1]), flush=True)
            for sync in (True, False):
                for r in [float(x) for x in args.rates.split(",") if x.strip()]:
                    results.append(free_run(env, tmp, args.free_steps, r, sync))
                    if not args.json:
                        print(json.dumps(results[-1]), flush=True)
    finally:
        rosenv.release_domain_id(domain)
    if not any(r["mode"] == "lockstep" for r in results):
        results.append({"mode": "lockstep", "msgs_per_s": None})
    lossless = [r["rate_achieved"] for r in results if r["mode"] == "free" and r["lost"] == 0]
    summary = {"results": results,
               "max_lossless_free_run_msgs_per_s": max(lossless) if lossless else None,
               "lockstep_msgs_per_s": max((r["msgs_per_s"] or 0) for r in results
                                          if r["mode"] == "lockstep"),
               "target_msgs_per_s": 50000}
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print(f"max lossless free-run ingest: {summary['max_lossless_free_run_msgs_per_s']} msgs/s;"
              f" lockstep: {summary['lockstep_msgs_per_s']} msgs/s (target 50000)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
