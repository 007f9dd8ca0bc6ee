"""Discovery datagrams the kernel drops, with the project's Fast DDS profile and without it.

    .venv/bin/python benchmarks/discovery_drops.py [--rounds 2] [--runs-at-once 4] [--burners 2]

Beside ``--burners`` busy loops, ``--runs-at-once`` ``dct-sim run --quiet --force`` start
together (each on its own private ``ROS_DOMAIN_ID``), ``--rounds`` times per setting, the
settings in turns: the project's default (``dct_sim/fastdds_localhost.xml``: shared memory for
the data, UDP on 127.0.0.1 with 4 MiB socket buffers for discovery) and the former default
(``FASTDDS_BUILTIN_TRANSPORTS=SHM``: the system's socket buffers). Prints per round the
kernel's count of UDP datagrams dropped because a receive buffer was full (``RcvbufErrors``
in ``/proc/net/snmp``, machine-wide: run it on an otherwise quiet machine) and the runs' exit
codes. Exit 0 when every run exited 0.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from under_load import start_burners, stop  # noqa: E402

SETTINGS = (("profile (default)", {}), ("FASTDDS_BUILTIN_TRANSPORTS=SHM (former default)",
                                        {"FASTDDS_BUILTIN_TRANSPORTS": "SHM"}))


def rcvbuf_errors() -> int:
    lines = [x.split() for x in Path("/proc/net/snmp").read_text().splitlines()
             if x.startswith("Udp:")]
    return int(lines[1][lines[0].index("RcvbufErrors")])


def one_round(dct_sim: str, out: Path, k: int, extra_env: dict) -> tuple[int, list[int]]:
    env = {**os.environ, **extra_env}
    env.pop("ROS_DOMAIN_ID", None)                  # each run takes its own
    before = rcvbuf_errors()
    procs = [subprocess.Popen([dct_sim, "run", "--quiet", "--force", "--out", str(out / f"r{i}")],
                              env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL) for i in range(k)]
    codes = [p.wait() for p in procs]
    return rcvbuf_errors() - before, codes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="UDP discovery datagrams dropped by the kernel, "
                                             "with and without the project's Fast DDS profile")
    ap.add_argument("--rounds", type=int, default=2, help="rounds per setting (default 2)")
    ap.add_argument("--runs-at-once", type=int, default=4, help="runs started together (4)")
    ap.add_argument("--burners", type=int, default=2, help="busy-loop processes (default 2)")
    ap.add_argument("--dct-sim", default=str(Path(sys.executable).with_name("dct-sim")))
    args = ap.parse_args(argv)
    if args.rounds < 1 or args.runs_at_once < 1 or args.burners < 0:
        ap.error("--rounds >= 1, --runs-at-once >= 1, --burners >= 0")
    if any(k.startswith(("FASTDDS_", "FASTRTPS_", "RMW_FASTRTPS_")) for k in os.environ):
        ap.error("unset your FASTDDS_*/FASTRTPS_*/RMW_FASTRTPS_* variables first: they would "
                 "replace both settings")
    print(f"{args.runs_at_once} dct-sim run at once beside {args.burners} busy loops, "
          f"{args.rounds} rounds per setting in turns; load average {os.getloadavg()[0]:.1f}",
          flush=True)
    burners = start_burners(args.burners)
    drops: dict[str, list[int]] = {name: [] for name, _ in SETTINGS}
    bad = 0
    try:
        with tempfile.TemporaryDirectory(prefix="discovery_drops-") as tmp:
            for r in range(args.rounds):
                for name, extra in SETTINGS:
                    n, codes = one_round(args.dct_sim, Path(tmp), args.runs_at_once, extra)
                    drops[name].append(n)
                    bad += sum(c != 0 for c in codes)
                    print(f"round {r + 1}, {name}: {n} datagrams dropped, exit codes {codes}",
                          flush=True)
    finally:
        stop(burners)
    for name, got in drops.items():
        print(f"{name}: {sum(got)} dropped in {len(got)} rounds ({', '.join(map(str, got))})")
    print(f"load average at the end {os.getloadavg()[0]:.1f}")
    return 0 if bad == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
