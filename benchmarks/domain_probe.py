"""Cost of choosing a ROS_DOMAIN_ID: lock file only vs lock file + port look (issue 10.2).

    .venv/bin/python benchmarks/domain_probe.py [--n 200]
"""
from __future__ import annotations

import argparse
import statistics
import time

from dct_sim import rosenv


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=200)
    n = ap.parse_args().n
    for name, pick in (("pick_free_domain_id", rosenv.pick_free_domain_id),
                       ("pick_quiet_domain_id", rosenv.pick_quiet_domain_id)):
        ts = []
        for _ in range(n):
            t0 = time.perf_counter()
            d = pick()
            ts.append(time.perf_counter() - t0)
            rosenv.release_domain_id(d)
        print(f"{name:22s} median {statistics.median(ts) * 1e3:.3f} ms, "
              f"max {max(ts) * 1e3:.2f} ms ({n} picks)")
    t0 = time.perf_counter()
    rosenv.domain_ports_in_use(d)
    print(f"domain_ports_in_use    {(time.perf_counter() - t0) * 1e3:.3f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
