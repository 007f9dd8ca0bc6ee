"""The output directory of a study, resumable.

* ``study.json``     the study's definition (``Study.identity()``) and its digest; a rerun with
                     another definition in the same directory is refused (unless ``force``);
* ``rows.jsonl``     one JSON line per finished point, appended and flushed as each arrives,
                     so an interrupted study loses only the points that were running; a rerun
                     skips the point ids found here (a line cut by a crash is ignored);
* ``results.csv``, ``results.parquet``   every row, ordered by point id, one column per
                     parameter then per summary figure, then ``error`` (empty when the point ran);
* ``plots/<parameter>.png``   each numeric figure against that parameter (failed points left out).
"""
from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path
from typing import Any, Iterable

from dct_sim.study.definition import Study, StudyError
from dct_sim.study.point import ERROR, POINT_ID, RUN_WALL

STUDY_FILE, ROWS_FILE = "study.json", "rows.jsonl"
CSV_FILE, PARQUET_FILE, PLOTS_DIR = "results.csv", "results.parquet", "plots"
OURS = {STUDY_FILE, ROWS_FILE, CSV_FILE, PARQUET_FILE, PLOTS_DIR}
NOT_FIGURES = {"engine", "exchange_step_s"}      # summary keys that are settings, not results


def check(out: Path, study: Study, force: bool) -> None:
    """Refuse an ``out`` that :func:`prepare` would refuse, changing nothing."""
    prepare(out, study, force, dry_run=True)


def prepare(out: Path, study: Study, force: bool, dry_run: bool = False) -> None:
    """Create ``out`` for ``study``, or check that it holds the same study (resume)."""
    if out.exists() and not out.is_dir():
        raise StudyError(f"--out {out}: exists and is not a directory")
    record = {"digest": study.digest(), "config": study.config_path, **study.identity()}
    if out.is_dir() and any(out.iterdir()):
        others = sorted(p.name for p in out.iterdir() if p.name not in OURS)
        if others:
            raise StudyError(f"--out {out}: exists and is not a sweep output (holds "
                             f"{', '.join(others[:3])}); choose another directory")
        try:
            old = json.loads((out / STUDY_FILE).read_text())
        except (OSError, ValueError):
            old = None
        if old is None or old.get("digest") != study.digest():
            if not force:
                what = _changed(old, record)
                raise StudyError(f"--out {out}: holds a different study ({what}); rerun with "
                                 "--force to replace its results, or choose another --out")
            if dry_run:
                return
            for name in OURS:
                p = out / name
                if p.is_dir():
                    shutil.rmtree(p)
                elif p.exists():
                    p.unlink()
    if dry_run:
        return
    out.mkdir(parents=True, exist_ok=True)
    if not (out / STUDY_FILE).exists():
        (out / STUDY_FILE).write_text(json.dumps(record, indent=2) + "\n")


def _changed(old: dict | None, new: dict) -> str:
    if old is None:
        return f"no readable {STUDY_FILE}"
    names = [k for k in ("parameters", "config_sha256", "engine", "exchange_step_s", "seed",
                         "samples") if old.get(k) != new.get(k)]
    label = {"config_sha256": "configuration values"}
    return "changed: " + ", ".join(label.get(n, n) for n in names) if names else "changed"


def read_rows(out: Path) -> dict[int, dict]:
    """Finished rows by point id (a line cut short by a crash is skipped)."""
    rows: dict[int, dict] = {}
    try:
        text = (out / ROWS_FILE).read_text()
    except FileNotFoundError:
        return rows
    for line in text.splitlines():
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if isinstance(row, dict) and isinstance(row.get(POINT_ID), int):
            rows[row[POINT_ID]] = row
    return rows


class RowLog:
    """Appends finished rows to rows.jsonl, one flushed line each."""

    def __init__(self, out: Path):
        path = out / ROWS_FILE
        self._fh = open(path, "a", encoding="utf-8")
        if path.stat().st_size and not path.read_bytes().endswith(b"\n"):
            self._fh.write("\n")               # a line cut by a crash ends here
        self.count = 0

    def append(self, row: dict) -> None:
        self._fh.write(json.dumps(row, allow_nan=True) + "\n")
        self._fh.flush()
        self.count += 1

    def close(self) -> None:
        self._fh.close()


def columns(study: Study, rows: Iterable[dict]) -> list[str]:
    """point_id, the parameters, the summary figures (first seen order), point wall, error."""
    head = [POINT_ID, *study.keys]
    figures: dict[str, None] = {}
    for row in rows:
        for k in row:
            if k not in figures and k not in head and k not in (ERROR, RUN_WALL):
                figures[k] = None
    return head + list(figures) + [RUN_WALL, ERROR]


def write_tables(out: Path, study: Study, rows: list[dict]) -> list[str]:
    """results.csv and results.parquet; returns the columns."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    rows = sorted(rows, key=lambda r: r[POINT_ID])
    cols = columns(study, rows)
    with open(out / CSV_FILE, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow(["" if r.get(c) is None else r[c] for c in cols])
    arrays = {c: _column([r.get(c) for r in rows]) for c in cols}
    pq.write_table(pa.table(arrays), out / PARQUET_FILE)
    return cols


def _column(values: list):
    """One typed Arrow column (ints, floats, bools, strings; None is null)."""
    import pyarrow as pa
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pa.array(values, type=pa.bool_())
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.array(values, type=pa.int64())
    if present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.array([None if v is None else float(v) for v in values], type=pa.float64())
    if not present:
        return pa.array(values, type=pa.float64())       # a figure no point produced
    return pa.array([None if v is None else str(v) for v in values], type=pa.string())


def _numeric(values: list) -> bool:
    present = [v for v in values if v is not None]
    return bool(present) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                 and math.isfinite(v) for v in present)


def write_plots(out: Path, study: Study, rows: list[dict], cols: list[str]) -> list[Path]:
    """plots/<parameter>.png: one panel per numeric figure against that parameter."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ok = sorted((r for r in rows if not r.get(ERROR)), key=lambda r: r[POINT_ID])
    n_failed = len(rows) - len(ok)
    figures = [c for c in cols if c not in (POINT_ID, ERROR, *study.keys) and c not in NOT_FIGURES
               and _numeric([r.get(c) for r in ok])]
    (out / PLOTS_DIR).mkdir(exist_ok=True)
    written = []
    for key in study.keys:
        xs = [r.get(key) for r in ok]
        if _numeric(xs):
            x_of, ticks = (lambda v: v), None
        else:
            labels = list(dict.fromkeys(str(v) for v in xs))
            x_of, ticks = (lambda v: labels.index(str(v))), labels
        ncol = min(4, max(1, len(figures)))
        nrow = max(1, math.ceil(len(figures) / ncol))
        fig, axes = plt.subplots(nrow, ncol, figsize=(3.4 * ncol, 2.6 * nrow), squeeze=False)
        for ax, name in zip(axes.flat, figures):
            pts = [(x_of(r[key]), r[name]) for r in ok if r.get(name) is not None]
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], ".", markersize=4)
            ax.set_title(name, fontsize=8)
            ax.tick_params(labelsize=7)
            if ticks is not None:
                ax.set_xticks(range(len(ticks)), ticks)
            ax.set_xlabel(key, fontsize=7)
        for ax in list(axes.flat)[len(figures):]:
            ax.set_visible(False)
        fig.suptitle(f"{len(ok)} points" + (f" ({n_failed} failed, not shown)" if n_failed else ""),
                     fontsize=9)
        fig.subplots_adjust(left=0.06, right=0.98, bottom=0.08, top=0.92, hspace=0.7,
                            wspace=0.3)                  # (tight_layout: seconds per figure)
        path = out / PLOTS_DIR / f"{key}.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        written.append(path)
    return written


def write_results(out: Path, study: Study, rows: list[dict], plots: bool = True) -> dict[str, Any]:
    cols = write_tables(out, study, rows)
    written = write_plots(out, study, rows, cols) if plots and rows else []
    return {"columns": cols, "plots": written}
