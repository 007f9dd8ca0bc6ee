"""The engagement summary of a recorded run: one function for ``dct-sim summary`` and
``dct-sim run``, so the two cannot drift.

:func:`bag_summary` reads the run (``dct_sim.bags.series.series_from_bag``: lockstep, or with a
free-running TCU whose commands carry run_id 0) and returns ``dct_sim.cosim.summarise`` of it,
the schema of ``dct-sim run --summary-json`` and ``dct-sim reference``'s summary.json. A bag
that is not whole adds three keys: ``"complete": false``, ``"steps_read"`` (steps 0..n-1 were
read whole) and ``"incomplete"``, the list of what is missing, e.g. the recorder was killed (metadata.yaml still says the recording is in
progress; the file ends without its summary section, only its complete chunks are read), the
run did not end (its last RunStatus is not DONE), or a step lacks a message (the series stops
there). A whole bag has neither key.

``wall_time_s``: given by the caller (``dct-sim run`` measures it), else an estimate from the
run's RunStatus messages: the last wall-clock send time recorded (MCAP publish_time, when the
middleware gave the recorder one) minus that of the first RUNNING status. sim_clock sends a
status at least every 0.5 s while running, so the estimate can be short by up to 0.5 s; None
when the bag has no such times (another recorder).
ROS-free.
"""
from __future__ import annotations

import dataclasses
import os

from dct_sim.bags.reader import BagReadError
from dct_sim.bags.series import SeriesError, series_from_bag

STATE_NAMES = {0: "WAITING", 1: "RUNNING", 2: "DONE", 3: "FAILED"}
STATE_DONE = 2


class SummaryError(Exception):
    """No summary can be had from this path (one line for the user)."""


@dataclasses.dataclass(frozen=True)
class BagSummary:
    summary: dict            # summarise(...) [+ complete: false, incomplete: [...]]
    run_id: int
    tcu: str                 # "lockstep", "free-running" or "none"
    steps: int               # steps in the series
    problems: tuple[str, ...]

    @property
    def complete(self) -> bool:
        return not self.problems


def bag_summary(path: str | os.PathLike, exchange_step_s: float | None = None,
                run_id: int | None = None, engine: str | None = None,
                wall_time_s: float | None = None) -> BagSummary:
    """The summary of run ``run_id`` (default: the last complete one) of the bag at ``path``."""
    from dct_sim.cosim import summarise
    try:
        if exchange_step_s is None:
            # the step from the stamps, then a second read that applies the same stamp checks
            # as a reader that knows it (dct-sim run)
            _s, first = series_from_bag(path, run_id=run_id, with_info=True)
            exchange_step_s, run_id = first["exchange_step_s"], first["run_id"]
        series, info = series_from_bag(path, exchange_step_s=exchange_step_s, run_id=run_id,
                                       with_info=True)
    except (SeriesError, BagReadError) as err:
        raise SummaryError(str(err)) from None
    except OSError as err:
        raise SummaryError(f"{path}: {err.strerror or err}") from None
    except Exception as err:   # noqa: BLE001  (a foreign or damaged file: one line, no traceback)
        raise SummaryError(f"{path}: not a readable rosbag2 MCAP bag of dct_sim "
                           f"({type(err).__name__}: {err})") from None
    read = info["read"]
    problems = _problems(read, info["steps"])
    if wall_time_s is None:
        wall_time_s = read["wall_time_s"]
    summary = summarise(series, engine or info["engine"], exchange_step_s, wall_time_s)
    summary["tcu"] = "none" if info["tcu"] == "none" else f"tcu ({info['tcu']})"   # who drove it
    if problems:
        summary["complete"] = False
        summary["incomplete"] = list(problems)
        summary["steps_read"] = info["steps"]          # steps 0..steps_read-1, each whole
    return BagSummary(summary, info["run_id"], info["tcu"], info["steps"], tuple(problems))


def _problems(read: dict, steps: int) -> list[str]:
    out = []
    meta = read["metadata"]
    custom = meta.custom_data if meta is not None else {}
    recording = custom.get("recording", "")
    if recording:
        state = recording.split(";")[0]
        state = state.split(":")[0] if state.startswith("in progress") else state
        out.append(f"metadata.yaml says the recording was {state} "
                   "(the recorder did not close the bag)")
    if custom.get("run"):
        out.append(f"metadata.yaml says the run was {custom['run']}")
    if read["truncated"]:
        out.append(f"the file is cut short ({read['truncation_reason']}): only its complete "
                   "chunks were read")
    status = read["status"]
    if status is not None and int(status.state) != STATE_DONE:
        state = STATE_NAMES.get(int(status.state), str(status.state))
        out.append(f"the run did not end: its last recorded status is {state} at step "
                   f"{status.step}" + (f" ({status.reason})" if status.reason else ""))
    last_plant = max(read["steps"][_plant_topic()], default=-1)
    if last_plant >= steps:
        out.append(f"steps {steps}..{last_plant} lack a message: the series ends at step "
                   f"{steps - 1}")
    return out                        # (no RunStatus at all: another recorder; not a problem)


def _plant_topic() -> str:
    from dct_sim import topics as T
    return T.PLANT_STATE


def recorded_context(path, summary: dict) -> dict:
    """``dct_sim.reference.run_context`` of the bag's run: its configuration is the scenario
    file the bag's metadata names (``config_file``), if that file still loads to the recorded
    ``config_sha256``; else the landing offset is not known (None)."""
    from dct_sim.reference import run_context
    config = None
    try:
        from dct_sim.bags.metadata import BagMetadata
        from dct_sim.config import load_config
        from dct_sim.study.definition import config_digest
        p = os.fspath(path)
        custom = BagMetadata.load(os.path.dirname(p) if p.endswith(".mcap") else p).custom_data or {}
        if custom.get("config_file"):
            loaded = load_config(custom["config_file"])
            if config_digest(loaded) == custom.get("config_sha256"):
                config = loaded
    except Exception:   # noqa: BLE001  (no metadata, file gone or changed: landing not known)
        config = None
    return run_context(config, summary)


def format_text(result: BagSummary, path) -> str:
    """The lines ``dct-sim run`` prints, then the bag's run, TCU and completeness."""
    from dct_sim.reference import format_summary
    s = dict(result.summary)
    unknown_wall = s.get("wall_time_s") is None
    if unknown_wall:
        s["wall_time_s"] = float("nan")
    text = format_summary(s, recorded_context(path, result.summary))
    if unknown_wall:
        text = text.replace("in nan s wall", "(wall time not recorded)")
    text += (f"\n  bag                    {path}, run {result.run_id}, {result.steps} steps, "
             f"TCU {result.tcu}")
    if result.problems:
        text += "\n  INCOMPLETE             " + "; ".join(result.problems)
    return text
