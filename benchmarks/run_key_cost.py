"""What an HMAC on every lockstep message would cost (issue 18 item 5, the design's figure).

    .venv/bin/python benchmarks/run_key_cost.py [--exchange-steps 1e-4,5e-5] [--repeat 5]

Runs ``dct-sim run --quiet --force --exchange-step S`` once per step, takes the CPU seconds of
the command and every node (``os.wait4``: the command waits for its nodes), then reads the bag and
times, on the recorded bytes of every message of the run's lockstep topics, what a run key
would add: one HMAC-SHA256 (``hmac.digest``) to sign it at its publisher, and one copy plus one
HMAC plus ``hmac.compare_digest`` to check it at each roster reader (``protocol.consumers``,
the recorder included). The LockstepAck heartbeats and the ticks are a few per second and are
left out. Prints both CPU totals and their ratio, per step size, and the same for the
difference between the two runs (start-up, imports and discovery, the same in both, drop out):
the share of the lockstep's own CPU a run key would cost (the brief's bound: 5 %).
"""
from __future__ import annotations

import argparse
import hashlib
import hmac
import os
import secrets
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="CPU an HMAC per lockstep message would add, "
                                             "against the run's own CPU")
    ap.add_argument("--exchange-steps", default="1e-4,5e-5", metavar="S1,S2",
                    help="two exchange steps (default 1e-4,5e-5)")
    ap.add_argument("--repeat", type=int, default=5, help="timing repeats (the best is taken)")
    ap.add_argument("--dct-sim", default=str(Path(sys.executable).with_name("dct-sim")))
    args = ap.parse_args(argv)
    try:
        steps = [float(x) for x in args.exchange_steps.split(",")]
    except ValueError:
        ap.error(f"--exchange-steps {args.exchange_steps!r}: expected two numbers")
    if len(steps) != 2 or not all(x > 0 for x in steps) or args.repeat < 1:
        ap.error("--exchange-steps: two steps > 0; --repeat >= 1")
    got = [measure(args.dct_sim, h, args.repeat) for h in steps]
    (c1, k1), (c2, k2) = got
    if c2 != c1:
        print(f"the difference ({steps[1]:g} s against {steps[0]:g} s): run CPU "
              f"{c2 - c1:+.2f} s, run key {k2 - k1:+.3f} s: {100 * (k2 - k1) / (c2 - c1):.1f} % "
              "of the lockstep's own CPU")
    return 0


def measure(dct_sim: str, exchange_step: float, repeat: int) -> tuple[float, float]:
    """(CPU of the run, CPU of signing and checking its data messages)."""
    from dct_sim import topics as T
    from dct_sim.bags.reader import BagReader
    from dct_sim.nodes import protocol as P
    with tempfile.TemporaryDirectory(prefix="run_key_cost-") as tmp:
        bag = Path(tmp) / "bag"
        proc = subprocess.Popen([dct_sim, "run", "--quiet", "--force", "--out", str(bag),
                                 "--exchange-step", repr(exchange_step)],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE)
        _, status, usage = os.wait4(proc.pid, 0)
        if os.waitstatus_to_exitcode(status) != 0:
            raise SystemExit(f"run_key_cost.py: dct-sim run failed: "
                             f"{proc.stderr.read().decode(errors='replace').strip()[-300:]}")
        run_cpu = usage.ru_utime + usage.ru_stime
        msgs = [(m.topic, bytes(m.data)) for m in BagReader(bag).messages(list(P.DATA_TOPICS))]
    key = secrets.token_bytes(32)
    roster = P.ROLES
    readers = {t: P.consumers(t, roster) for t in P.DATA_TOPICS}

    def sign_and_check() -> None:
        for topic, data in msgs:
            mac = hmac.digest(key, data, hashlib.sha256)
            for _ in range(readers[topic]):
                copy = bytearray(data)          # the MAC's place zeroed again, as a check would
                hmac.compare_digest(hmac.digest(key, bytes(copy), hashlib.sha256), mac)

    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        sign_and_check()
        best = min(best, time.process_time() - t0)
    sizes = sorted(len(d) for _, d in msgs)
    print(f"dct-sim run --exchange-step {exchange_step:g}: {len(msgs)} data messages "
          f"({sizes[0]}-{sizes[-1]} bytes), readers per topic "
          + ", ".join(f"{t} {n}" for t, n in readers.items()))
    print(f"CPU of the run (command and nodes): {run_cpu:.2f} s")
    print(f"CPU to sign each message once and check it at each reader: {best:.3f} s "
          f"(best of {repeat})")
    print(f"a run key would cost {100 * best / run_cpu:.1f} % of the run's CPU")
    return run_cpu, best


if __name__ == "__main__":
    sys.exit(main())
