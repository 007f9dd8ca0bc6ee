"""Flip random single bits of a bag's .mcap and count how many the verifier detects.

    .venv/bin/python tools/fuzz_bag_verify.py BAG [--flips 400] [--seed 7]

Each flip is applied to a copy (in a temporary directory) and checked with
``dct_sim.bags.verify.verify_bag``; undetected flips are listed by the MCAP record they hit.
"""
from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from mcap.stream_reader import StreamReader

from dct_sim.bags.verify import verify_bag


def record_spans(mcap: Path) -> list[tuple[int, int, str]]:
    spans = []
    with open(mcap, "rb") as fh:
        it = iter(StreamReader(fh, emit_chunks=True).records)
        while True:
            start = fh.tell()
            try:
                rec = next(it)
            except StopIteration:
                return spans
            spans.append((start, fh.tell(), type(rec).__name__))


def main() -> int:
    import random
    ap = argparse.ArgumentParser()
    ap.add_argument("bag", type=Path)
    ap.add_argument("--flips", type=int, default=400)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    src = next(args.bag.glob("*.mcap")) if args.bag.is_dir() else args.bag
    data = src.read_bytes()
    spans = record_spans(src)
    rng = random.Random(args.seed)
    missed: dict[str, int] = {}
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        shutil.copytree(args.bag, bag) if args.bag.is_dir() else bag.mkdir()
        target = bag / src.name
        for _ in range(args.flips):
            off = rng.randrange(len(data))
            b = bytearray(data)
            b[off] ^= 1 << rng.randrange(8)
            target.write_bytes(bytes(b))
            if verify_bag(bag).ok:
                kind = next((n for s, e, n in spans if s <= off < e), "magic")
                missed[kind] = missed.get(kind, 0) + 1
    print(f"{args.flips - sum(missed.values())} of {args.flips} flips detected"
          + (f"; missed by record: {missed}" if missed else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
