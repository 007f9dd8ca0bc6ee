"""Sleeve relative vibration (the quantity of the paper's Fig. 12) and the analysis windows.

Definition (docs/ANALYSIS.md gives the reasoning):

    theta_rel(t) = angle_rad[gear2](t) - angle_rad[sync2](t)            [rad]

the relative angular displacement between the target gear (gear2 DOF, which carries the cone,
the ring and the hub chamfers) and the synchroniser sleeve/hub body on the shaft (sync2 DOF).
Its sign follows ``PlantState.slip_speed_rad_s`` (gear2 - sync2).  Over an analysis window
[t0, t1] the slow part (the slip being synchronised away) is a polynomial trend p(t) of order
``detrend_order`` fitted by least squares (default 3: a constant cone torque would give a
linearly falling slip and a parabolic angle; the cone torque varies with the sleeve force and
the slip, and a cubic takes that up as well, while anything above about 1.5 / (t1 - t0) is
left in); the relative vibration is what is left,

    v(t) = R_I * (theta_rel(t) - p(t))                                   [m]

expressed as tangential displacement at the chamfer pitch radius R_I (``synchroniser.chamfer.
pitch_radius_m``), because the chamfer flanks are where this motion acts (blocking release,
indexing wear). Reported in micrometres; ``units="rad"`` gives the angle instead.

Windows come from the recorded ``PlantState.phase``: ``sync`` is the PHASE_BLOCKING span (cone
synchronising the speeds), ``indexing`` the PHASE_INDEXING span. A span shorter than
``min_duration_s`` is extended backwards (into the preceding phases, never before the first
non-neutral sample) and, for ``sync``, forwards up to the first locked sample; never across
lockup, because after lockup gear2 and sync2 are one DOF and theta_rel does not exist.
"""
from __future__ import annotations

import dataclasses
import os
from typing import Any

PHASE_NAMES = ("neutral", "detent", "free_fly_ring", "blocking", "unblocking",
               "free_fly_hub", "indexing", "locked")
PHASE_BLOCKING = 3
PHASE_INDEXING = 6
PHASE_LOCKED = 7
WINDOW_PHASES = {"sync": PHASE_BLOCKING, "indexing": PHASE_INDEXING}
DEFAULT_PITCH_RADIUS_M = 0.045
GEAR2 = "gear2"
SYNC2 = "sync2"
OPEN_INDEX = {GEAR2: 5, SYNC2: 6}


class AnalysisError(Exception):
    """The bag does not hold what the analysis needs (one line for the user)."""


@dataclasses.dataclass
class PlantSeries:
    """Arrays (numpy) of the recorded PlantState of one run, ordered by step."""
    run_id: int
    step: Any
    t_s: Any
    phase: Any
    gear2_angle_rad: Any
    sync2_angle_rad: Any
    gear2_speed_rad_s: Any
    sync2_speed_rad_s: Any
    slip_speed_rad_s: Any
    sleeve_position_m: Any
    sleeve_velocity_m_s: Any
    sleeve_force_n: Any
    sync_torque_nm: Any
    cone_torque_nm: Any
    chamfer_torque_nm: Any
    cone_stuck: Any
    locked: Any
    engine_speed_rad_s: Any
    engine_model: str | None = None     # "mean" | "harmonic" | None (no EngineOutput recorded)
    source: str = ""

    @property
    def dt_s(self) -> float:
        import numpy as np
        d = np.diff(self.t_s)
        return float(np.median(d)) if d.size else 0.0

    def phase_changes(self) -> list[tuple[float, int]]:
        """(time, new phase) at every phase change, the first sample included."""
        out = []
        prev = None
        for t, p in zip(self.t_s, self.phase):
            if p != prev:
                out.append((float(t), int(p)))
                prev = p
        return out


def load_plant_series(bag_path: str | os.PathLike, run_id: int | None = None,
                      allow_partial: bool = False) -> PlantSeries:
    """Read /dct/plant/state (and the engine model from /dct/engine/output) from a bag,
    verified first (``dct_sim.bags.verify.open_bag``: a damaged bag is refused in one line
    unless ``allow_partial``)."""
    from dct_sim.bags.reader import BagReadError
    from dct_sim.bags.verify import open_bag

    try:
        reader = open_bag(bag_path, allow_partial=allow_partial)
        return _plant_series(reader, bag_path, run_id)
    except BagReadError as err:
        raise AnalysisError(str(err)) from None
    except AttributeError as err:       # a message definition that lacks a field we read
        raise AnalysisError(f"{bag_path}: a recorded message lacks a field this dct_sim "
                            f"reads ({err})") from None


def _plant_series(reader, bag_path, run_id: int | None) -> PlantSeries:
    import numpy as np

    from dct_sim.topics import ENGINE_OUTPUT, PLANT_STATE

    topics = reader.topics()
    if PLANT_STATE not in topics:
        raise AnalysisError(f"{bag_path}: no {PLANT_STATE} topic in the bag")
    rows: dict[int, list] = {}
    engine_models: dict[int, int] = {}
    for m, msg in reader.decoded([PLANT_STATE, ENGINE_OUTPUT]):
        if m.topic == ENGINE_OUTPUT:
            engine_models.setdefault(int(msg.run_id), int(msg.model))
            continue
        names = list(msg.dof_names)
        ang = list(msg.angle_rad)
        spd = list(msg.speed_rad_s)
        if GEAR2 in names and SYNC2 in names:
            ig, is_ = names.index(GEAR2), names.index(SYNC2)
        elif not names and int(msg.dof_count) == 15 and len(ang) >= 7:
            ig, is_ = OPEN_INDEX[GEAR2], OPEN_INDEX[SYNC2]
        else:
            ig = is_ = None
        stamp = msg.header.stamp
        rows.setdefault(int(msg.run_id), []).append((
            int(msg.step), stamp.sec + stamp.nanosec * 1e-9, int(msg.phase),
            ang[ig] if ig is not None else np.nan, ang[is_] if is_ is not None else np.nan,
            spd[ig] if ig is not None else np.nan, spd[is_] if is_ is not None else np.nan,
            msg.slip_speed_rad_s, msg.sleeve_position_m, msg.sleeve_velocity_m_s,
            msg.sleeve_force_n, msg.sync_torque_nm, msg.cone_torque_nm, msg.chamfer_torque_nm,
            bool(msg.cone_stuck), bool(msg.locked) or ig is None, msg.engine_speed_rad_s))
    if not rows:
        raise AnalysisError(f"{bag_path}: {PLANT_STATE} has no messages")
    if run_id is None:
        run_id = max(rows, key=lambda r: len(rows[r]))
    elif run_id not in rows:
        raise AnalysisError(f"{bag_path}: no run {run_id} (runs: {sorted(rows)})")
    data = sorted(rows[run_id], key=lambda r: r[0])
    cols = list(zip(*data))
    a = [np.asarray(c) for c in cols]
    model = engine_models.get(run_id)
    return PlantSeries(
        run_id=run_id, step=a[0].astype(np.int64), t_s=a[1].astype(float), phase=a[2].astype(int),
        gear2_angle_rad=a[3].astype(float), sync2_angle_rad=a[4].astype(float),
        gear2_speed_rad_s=a[5].astype(float), sync2_speed_rad_s=a[6].astype(float),
        slip_speed_rad_s=a[7].astype(float), sleeve_position_m=a[8].astype(float),
        sleeve_velocity_m_s=a[9].astype(float), sleeve_force_n=a[10].astype(float),
        sync_torque_nm=a[11].astype(float), cone_torque_nm=a[12].astype(float),
        chamfer_torque_nm=a[13].astype(float), cone_stuck=a[14].astype(bool),
        locked=a[15].astype(bool), engine_speed_rad_s=a[16].astype(float),
        engine_model=None if model is None else ("harmonic" if model == 1 else "mean"),
        source=str(bag_path))


@dataclasses.dataclass
class Window:
    name: str
    start_s: float
    end_s: float
    phase_start_s: float | None     # the phase span itself (None if the phase never occurred)
    phase_end_s: float | None
    extended: bool
    note: str = ""

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


def phase_span(series: PlantSeries, phase: int) -> tuple[float, float] | None:
    """First to last sample time of ``phase`` (the whole extent, interruptions included)."""
    import numpy as np
    idx = np.flatnonzero(series.phase == phase)
    if idx.size == 0:
        return None
    dt = series.dt_s
    return float(series.t_s[idx[0]]), float(series.t_s[idx[-1]] + dt)


def analysis_window(series: PlantSeries, name: str, min_duration_s: float = 0.02) -> Window:
    """The ``sync`` or ``indexing`` window, extended to ``min_duration_s`` if needed."""
    import numpy as np
    if name not in WINDOW_PHASES:
        raise AnalysisError(f"unknown window {name!r} (sync, indexing)")
    span = phase_span(series, WINDOW_PHASES[name])
    if span is None:
        raise AnalysisError(
            f"{series.source}: the recorded phases never reach "
            f"{PHASE_NAMES[WINDOW_PHASES[name]]} (no {name} window)")
    start, end = span
    t = series.t_s
    open_mask = ~series.locked
    if not open_mask.any():
        raise AnalysisError(f"{series.source}: synchroniser locked throughout")
    first_active = t[np.flatnonzero(series.phase > 0)[0]] if (series.phase > 0).any() else t[0]
    lock_idx = np.flatnonzero(series.locked & (t >= start))
    latest = float(t[lock_idx[0]]) if lock_idx.size else float(t[-1] + series.dt_s)
    end = min(end, latest)
    extended = False
    note = ""
    if end - start < min_duration_s:
        extended = True
        need = min_duration_s - (end - start)
        if name == "sync":
            grow_end = min(latest, end + need / 2)
            need -= grow_end - end
            end = grow_end
        new_start = max(float(first_active), start - need)
        note = (f"{PHASE_NAMES[WINDOW_PHASES[name]]} lasts {1e3 * (span[1] - span[0]):.2f} ms; "
                f"window extended to {1e3 * (end - new_start):.2f} ms (minimum "
                f"{1e3 * min_duration_s:.1f} ms) into the preceding phases, not past lockup")
        start = new_start
    return Window(name, float(start), float(end), span[0], span[1], extended, note)


def pitch_radius_m(config_path: str | os.PathLike | None = None) -> tuple[float, str]:
    """R_I from the configuration, or the documented default; (value, where it came from)."""
    try:
        from dct_sim.config import load_config
        cfg = load_config(config_path)
        syn = cfg.synchroniser
        for path in (("chamfer", "pitch_radius_m"), ("pitch_radius_m",), ("chamfer_pitch_radius_m",)):
            obj: Any = syn
            for key in path:
                obj = getattr(obj, key, None)
                if obj is None:
                    break
            if isinstance(obj, (int, float)):
                return float(obj), f"{cfg.source}: synchroniser.{'.'.join(path)}"
    except Exception as err:  # noqa: BLE001 - the config may be absent or not loadable yet
        if config_path is not None:
            raise AnalysisError(f"cannot read R_I from {config_path}: {err}") from None
    return DEFAULT_PITCH_RADIUS_M, f"default {DEFAULT_PITCH_RADIUS_M} m (config not available)"


def relative_angle(series: PlantSeries):
    """theta_gear2 - theta_sync2 [rad]; NaN where the synchroniser is locked."""
    import numpy as np
    rel = series.gear2_angle_rad - series.sync2_angle_rad
    return np.where(series.locked, np.nan, rel)


def relative_vibration(series: PlantSeries, window: Window, radius_m: float | None,
                       detrend_order: int = 3):
    """(t [s], v, trend-removed relative angle [rad]) over ``window``.

    ``v`` is in metres at ``radius_m`` (R_I), or in rad when ``radius_m`` is None.
    """
    import numpy as np
    t = series.t_s
    mask = (t >= window.start_s) & (t < window.end_s)
    tw = t[mask]
    rel = relative_angle(series)[mask]
    good = np.isfinite(rel)
    tw, rel = tw[good], rel[good]
    if tw.size < 8:
        raise AnalysisError(
            f"{window.name} window {window.start_s:.4f}-{window.end_s:.4f} s has only "
            f"{tw.size} open-synchroniser samples")
    x = tw - tw.mean()
    order = min(detrend_order, tw.size - 1)
    if order >= 0:
        coef = np.polynomial.polynomial.polyfit(x, rel, order)
        resid = rel - np.polynomial.polynomial.polyval(x, coef)
    else:
        resid = rel
    scale = radius_m if radius_m is not None else 1.0
    return tw, resid * scale, resid
