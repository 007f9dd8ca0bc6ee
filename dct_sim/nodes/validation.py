"""Input validation of the lockstep data messages: the one place every consumer takes it from.

ROS-free (no rclpy import): the nodes call it on the messages rclpy gives them, and
``dct_sim.bags.series`` on the messages ``mcap_ros2`` decodes from a bag, so a recorded run is
read with the same rule the nodes applied while it ran (docs/RELIABILITY.md).

A message is rejected when

* a float field is NaN or infinite (``ActuatorCommand.supply_pressure_pa`` may be NaN: "the
  configured supply", docs/TCU_CONTRACT.md), or a command's ``shift_direction`` is outside
  -1..1 or its supply pressure is negative;
* ``PlantState``'s ``dof_count`` is neither 15 (open) nor 14 (locked), or ``dof_names``,
  ``angle_rad`` and ``speed_rad_s`` do not all have ``dof_count`` entries;
* (lockstep inputs, :func:`stamp_problem`) its ``header.stamp`` is not t_k = k h of the step k it
  claims, within half a macro step -- a stamp from the past or the future;

and, by the node's lockstep logic (``dct_sim.nodes.common``), when its ``run_id`` is not the
current run's or its ``step`` is neither the current one nor the next one.

:class:`RejectLog` throttles the warnings: the first rejection of each (topic, kind) is logged
at once, then at most one line per ``period_s`` with the count since.
"""
from __future__ import annotations

import math
import time

PLANT_STATE = "/dct/plant/state"
ENGINE_OUTPUT = "/dct/engine/output"
ACTUATOR_OUTPUT = "/dct/actuator/output"
TCU_COMMAND = "/dct/tcu/command"

#: float64 fields that must be finite, per topic (test_reliability checks these cover every
#: float64 field of the message definitions)
FINITE_FIELDS: dict[str, tuple[str, ...]] = {
    PLANT_STATE: ("sleeve_position_m", "sleeve_velocity_m_s", "sleeve_force_n", "cone_torque_nm",
                  "chamfer_torque_nm", "sync_torque_nm", "slip_speed_rad_s",
                  "engine_speed_rad_s", "engine_crank_angle_rad",
                  "vehicle_resistance_torque_nm", "lockup_impulse_nm", "step_peak_sync_torque_nm",
                  "step_peak_sleeve_force_n", "step_peak_indexing_torque_nm",
                  "step_peak_engagement_torque_nm", "step_peak_ring_contact_force_n",
                  "step_peak_hub_contact_force_n", "step_peak_piston_force_n"),
    ENGINE_OUTPUT: ("torque_nm", "crank_angle_rad", "speed_rad_s", "throttle",
                    "table_crank_angle_start_rad", "table_crank_angle_step_rad"),
    ACTUATOR_OUTPUT: ("chamber1_pressure_pa", "chamber2_pressure_pa", "supply_pressure_pa",
                      "exhaust_pressure_pa", "piston_force_n", "force_velocity_gradient_n_s_m",
                      "sleeve_position_m", "sleeve_velocity_m_s", "force_table_step_s"),
    TCU_COMMAND: (),
}
#: float64[] fields of PlantState (one entry per DOF)
PLANT_ARRAYS = ("angle_rad", "speed_rad_s")
#: float64[] fields of any length whose entries must be finite (in-step events, exchange tables)
TABLE_ARRAYS: dict[str, tuple[str, ...]] = {
    PLANT_STATE: ("event_times_s",), ENGINE_OUTPUT: ("table_torque_nm",),
    ACTUATOR_OUTPUT: ("force_table_n",), TCU_COMMAND: (),
}
DOF_COUNTS = (15, 14)           # dct_sim.physics.powertrain.N_OPEN, N_CLOSED

_isfinite = math.isfinite


def stamp_ns(msg) -> int:
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def value_problem(topic: str, msg) -> str | None:
    """Why ``msg`` (a message of ``topic``) must be rejected for its values, or None."""
    for name in FINITE_FIELDS.get(topic, ()):
        v = getattr(msg, name, 0.0)
        if not _isfinite(v):
            return f"non-finite {name} ({v})"
    for name in TABLE_ARRAYS.get(topic, ()):
        for v in getattr(msg, name, ()):
            if not _isfinite(v):
                return f"non-finite {name} entry ({v})"
    if topic == PLANT_STATE:
        n = msg.dof_count
        if n not in DOF_COUNTS:
            return f"dof_count {n} (expected 15 or 14)"
        if len(msg.dof_names) != n:
            return f"wrong array length: {len(msg.dof_names)} dof_names for dof_count {n}"
        for name in PLANT_ARRAYS:
            values = getattr(msg, name)
            if len(values) != n:
                return f"wrong array length: {len(values)} {name} for dof_count {n}"
            for v in values:
                if not _isfinite(v):
                    return f"non-finite {name} entry ({v})"
    elif topic == TCU_COMMAND:
        p = msg.supply_pressure_pa
        if msg.shift_direction not in (-1, 0, 1):
            return f"shift_direction {msg.shift_direction} (expected -1, 0 or 1)"
        if not (math.isnan(p) or (_isfinite(p) and p >= 0.0)):
            return f"supply_pressure_pa {p} (expected NaN, 0 or a positive finite pressure)"
    return None


def stamp_problem(msg, step: int, exchange_step_s: float) -> str | None:
    """Why the stamp of a lockstep message of ``step`` is wrong (it must be t_k = k h, within
    h/2; at step 0 exactly 0 while h is unknown), or None."""
    return stamp_ns_problem(stamp_ns(msg), step, exchange_step_s)


def stamp_ns_problem(got: int, step: int, exchange_step_s: float) -> str | None:
    """:func:`stamp_problem` for a stamp in integer nanoseconds."""
    want = int(round(step * exchange_step_s * 1e9))
    tol = exchange_step_s * 0.5e9
    if abs(got - want) > tol:
        when = "in the past" if got < want else "in the future"
        return f"stamp {got * 1e-9:.9g} s {when} of step {step} (t = {want * 1e-9:.9g} s)"
    return None


# The output checks are part of the ROS-free core (the monolith makes them too); re-exported
# here for the nodes.
from dct_sim.physics.numerics import (PHASES, describe_record, nonfinite_fields,  # noqa: E402,F401
                                      numerical_failure_text)


class RejectLog:
    """Throttled warnings about rejected messages: ``note(topic, why)``."""

    def __init__(self, warn, period_s: float = 2.0):
        self.warn, self.period_s = warn, period_s
        self._last: dict[tuple[str, str], float] = {}
        self._since: dict[tuple[str, str], int] = {}
        self._why: dict[tuple[str, str], str] = {}

    def note(self, topic: str, why: str) -> None:
        kind = why.split(" (")[0].split(":")[0]
        for ch in "0123456789.-":
            kind = kind.replace(ch, "")
        key = (topic, kind)
        now = time.monotonic()
        n = self._since.get(key, 0) + 1
        last = self._last.get(key)
        if last is None or now - last >= self.period_s:
            more = f" ({n - 1} more of this kind since the last warning)" if n > 1 else ""
            self.warn(f"rejected a {topic} message: {why}{more}")
            self._last[key] = now
            self._since[key] = 0
        else:
            self._since[key] = n
            self._why[key] = why

    def flush(self) -> None:
        """Report what was held back since each kind's last warning (called when a run ends),
        so that no rejection goes unreported."""
        for key, n in sorted(self._since.items()):
            if n:
                self.warn(f"rejected a {key[0]} message: {self._why[key]} ({n} more of this "
                          "kind since the last warning; the run is over)")
        self._since.clear()
        self._last.clear()
