"""Contact parameters as ranges: the engagement peaks' p95 and worst case over landing x crank
phase with each contact parameter at a low and a high value (a tornado table).

    .venv/bin/python tools/contact_ranges.py                 # 24 x 12 grid, harmonic engine
    .venv/bin/python tools/contact_ranges.py --landings 12 --crank-phases 6 --out out/cr

Each variant is one `dct-sim study engagement ... --set KEY=VALUE` run (the command line is
recorded); the table compares each variant's p95 and worst case with the baseline's (the same
grid, the shipped values). Writes OUT/<variant>/ (the study outputs) and
docs/engagement_study/contact_ranges.json (``--publish``), which tools/validate.py renders in
docs/VALIDATION.md. Prints the table as markdown.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dct_sim.study import engagement as es  # noqa: E402

#: (name, key, factor or value, what it stands for)
VARIANTS = (
    ("hub stiffness x0.3", "synchroniser.contact.hub_stiffness_n_m", 0.3, "gear-chamfer contact stiffness"),
    ("hub stiffness x3", "synchroniser.contact.hub_stiffness_n_m", 3.0, "gear-chamfer contact stiffness"),
    ("dog stiffness x0.3", "synchroniser.contact.dog_stiffness_nm_rad", 0.3, "dog-flank contact stiffness"),
    ("dog stiffness x3", "synchroniser.contact.dog_stiffness_nm_rad", 3.0, "dog-flank contact stiffness"),
    ("ring stiffness x0.3", "synchroniser.contact.ring_stiffness_n_m", 0.3, "ring seat stiffness"),
    ("ring stiffness x3", "synchroniser.contact.ring_stiffness_n_m", 3.0, "ring seat stiffness"),
    ("hub damping x0.3", "synchroniser.contact.hub_damping_n_s_m", 0.3, "gear-chamfer restitution (higher)"),
    ("hub damping x3", "synchroniser.contact.hub_damping_n_s_m", 3.0, "gear-chamfer restitution (lower)"),
    ("dog damping x0.3", "synchroniser.contact.dog_damping_nm_s_rad", 0.3, "dog-flank restitution (higher)"),
    ("dog damping x3", "synchroniser.contact.dog_damping_nm_s_rad", 3.0, "dog-flank restitution (lower)"),
    ("sleeve alone (0.35 kg)", "synchroniser.sleeve.mass_kg", 0.35 / 0.8,
     "fork, rod and piston fully decoupled by a compliant fork (rigid: 0.8 kg)"),
)
STATS = ("p95", "worst")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--landings", type=int, default=24)
    ap.add_argument("--crank-phases", type=int, default=12)
    ap.add_argument("--engine", default="harmonic", choices=("harmonic", "mean"))
    ap.add_argument("--out", default="out/contact_ranges")
    ap.add_argument("--publish", action="store_true",
                    help="write docs/engagement_study/contact_ranges.json")
    args = ap.parse_args(argv)
    from dct_sim.config import load_config
    from dct_sim.study.definition import sweepable_keys
    keys = sweepable_keys(load_config())
    out = Path(args.out)
    dct = str(ROOT / ".venv" / "bin" / "dct-sim")
    grid = ["--landings", str(args.landings), "--crank-phases", str(args.crank_phases),
            "--engine", args.engine]
    rows = []
    t_all = time.perf_counter()
    for name, key, factor, what in (("baseline", None, None, "shipped values"), *VARIANTS):
        sets = [] if key is None else ["--set", f"{key}={keys[key] * factor:.6g}"]
        d = out / name.replace(" ", "_").replace("(", "").replace(")", "").replace(".", "")
        cmd = ["study", "engagement", *grid, *sets, "--out", str(d), "--quiet", "--no-plot"]
        t0 = time.perf_counter()
        p = subprocess.run([dct, *cmd], capture_output=True, text=True)
        if p.returncode not in (0, 1):
            print(f"contact_ranges: {name}: {p.stderr.strip().splitlines()[-1]}", file=sys.stderr)
            return 1
        s = es.read_summary(d)
        print(f"{name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        rows.append({"name": name, "key": key, "value": None if key is None else keys[key] * factor,
                     "base_value": None if key is None else keys[key], "what": what,
                     "command": s["command"], "runs_failed": s["runs_failed"],
                     "runs_without_lockup": s["runs_without_lockup"],
                     **{q: {k: s[q][k] for k in ("median", "p95", "p99", "worst", "p95_ci95",
                                                 "worst_ci95")} for q in es.QUANTITIES}})
    result = {"grid": f"{args.landings} x {args.crank_phases}", "engine": args.engine,
              "command": "tools/contact_ranges.py " + " ".join(
                  a for a in (argv if argv is not None else sys.argv[1:])),
              "wall_time_s": round(time.perf_counter() - t_all, 1), "variants": rows}
    print(markdown(result))
    if args.publish:
        path = es.SHIPPED_DIR / "contact_ranges.json"
        path.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {path}", file=sys.stderr)
    return 0


def markdown(result: dict) -> str:
    """The tornado table: each variant's p95 and worst case per quantity, and the change
    against the baseline."""
    base = result["variants"][0]
    head = "| variant | value | " + " | ".join(f"{q} {s}" for q in es.QUANTITIES for s in STATS) + " |"
    lines = [head, "|---|---|" + "---|" * (len(es.QUANTITIES) * len(STATS))]
    for v in result["variants"]:
        cells = []
        for q in es.QUANTITIES:
            for s in STATS:
                x, b = v[q][s], base[q][s]
                cells.append(f"{x:.0f}" if v is base else
                             f"{x:.0f} ({(x - b) / b * 100:+.0f} %)" if b else f"{x:.0f}")
        value = "shipped" if v["key"] is None else f"`{v['key'].split('.')[-1]}` = {v['value']:.3g}"
        lines.append(f"| {v['name']} | {value} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
