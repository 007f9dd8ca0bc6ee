"""Two `dct-sim run` commands at once, N times: does a start mode hold up?

    .venv/bin/python benchmarks/start_pairs.py [--pairs N] [--node-start fork|exec] [--burners B]

Issue 17 item 5: fork becomes the default only after 100 clean pairs of two runs at once. Each
pair starts two ``dct-sim run --quiet --force --node-start MODE`` side by side (twelve nodes
starting on two cores), each on its own private ``ROS_DOMAIN_ID`` (``dct-sim run`` picks a free
one) with localhost discovery, optionally beside ``--burners`` busy loops. A pair is clean when
both runs exit 0 with a summary equal to the monolith's (``under_load.comparable``). For each
pair it prints one line (both commands' wall times, or the failure line of a bad run); a node
that crashed at start-up and was restarted (the run's "crashed while starting" warning) is
counted apart.
Last lines: the count of clean pairs, and the median whole-command time.
Exit 0 when every pair was clean.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from under_load import comparable, failure_line, reference_summary, run_once, start_burners, \
    stop  # noqa: E402


def one_pair(dct_sim: str, out_dir: Path, i: int, extra: list[str], timeout_s: float):
    results: list = [None, None]

    def go(k: int) -> None:
        t0 = time.monotonic()
        code, err, got = run_once(dct_sim, out_dir / f"pair_{i}_{k}", extra, timeout_s)
        results[k] = (code, err, got, time.monotonic() - t0)

    threads = [threading.Thread(target=go, args=(k,)) for k in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return results


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description="N pairs of two dct-sim run commands at once: clean pairs, start-up "
                    "restarts, whole-command times")
    ap.add_argument("--pairs", type=int, default=100, help="pairs, one after another (default 100)")
    ap.add_argument("--node-start", choices=("fork", "exec"), default="fork",
                    help="how dct-sim run starts its nodes (default fork)")
    ap.add_argument("--burners", type=int, default=0,
                    help="busy-loop processes beside the pairs (default 0)")
    ap.add_argument("--timeout", type=float, default=120.0, metavar="S",
                    help="a run still going after this long is interrupted (default 120 s)")
    ap.add_argument("--dct-sim", default=str(Path(sys.executable).with_name("dct-sim")),
                    help="the dct-sim command (default: the one beside this Python)")
    args = ap.parse_args(argv)
    if args.pairs < 1 or args.burners < 0:
        ap.error("--pairs must be at least 1 and --burners at least 0")
    extra = ["--node-start", args.node_start]
    ref = reference_summary(None, None, None)
    print(f"{args.pairs} pairs of two `dct-sim run {' '.join(extra)}` at once beside "
          f"{args.burners} busy loops; load average before: {os.getloadavg()[0]:.1f}", flush=True)
    burners = start_burners(args.burners)
    clean = restarted = 0
    times: list[float] = []
    try:
        with tempfile.TemporaryDirectory(prefix="start_pairs-") as tmp:
            for i in range(1, args.pairs + 1):
                pair = one_pair(args.dct_sim, Path(tmp), i, extra, args.timeout)
                good = [got is not None and comparable(got) == ref for _, _, got, _ in pair]
                restarts = sum("crashed while starting" in err for _, err, _, _ in pair)
                restarted += restarts
                times += [took for *_, took in pair]
                if all(good):
                    clean += 1
                    print(f"pair {i}: clean ({pair[0][3]:.1f} s, {pair[1][3]:.1f} s)"
                          + (f", {restarts} with a node restarted" if restarts else ""),
                          flush=True)
                    continue
                bad = [f"run {k + 1} exit {code} ({took:.1f} s): {failure_line(err)}"
                       for k, ((code, err, _, took), ok) in enumerate(zip(pair, good)) if not ok]
                print(f"pair {i}: BAD: " + "; ".join(bad), flush=True)
    finally:
        stop(burners)
    print(f"{clean} of {args.pairs} pairs clean; {restarted} runs restarted a node at start-up",
          flush=True)
    print(f"whole command: median {statistics.median(times):.2f} s, "
          f"max {max(times):.2f} s ({len(times)} runs, two at a time)", flush=True)
    return 0 if clean == args.pairs else 1


if __name__ == "__main__":
    sys.exit(main())
