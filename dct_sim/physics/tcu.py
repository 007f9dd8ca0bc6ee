"""Reference shift controller (ROS-free): pre-selects the target gear by energising the
engage solenoid at the configured time and de-energises it a configured time after lockup."""
from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

SHIFT_NONE, SHIFT_ENGAGE, SHIFT_DISENGAGE = 0, 1, -1


@dataclasses.dataclass(frozen=True)
class TcuParams:
    shift_command_time_s: float
    release_after_lockup_s: float
    target_gear: int


def tcu_params(config) -> TcuParams:
    """The reference TCU's parameters from a validated configuration (``scenario.*``)."""
    sc = config.scenario
    return TcuParams(sc.shift_command_time_s, sc.release_after_lockup_s, sc.target_gear)


class TcuInputs(NamedTuple):
    time_s: float
    locked: bool


class TcuState(NamedTuple):
    lockup_time_s: float | None = None


class TcuCommand(NamedTuple):
    time_s: float
    shift_direction: int
    target_gear: int
    engage_solenoid_on: bool
    release_solenoid_on: bool
    supply_pressure_pa: float = math.nan   # NaN: the actuator's configured supply pressure


class ReferenceTcu:
    def __init__(self, params: TcuParams):
        self.p = params

    def initial(self) -> TcuState:
        return TcuState()

    def step(self, state: TcuState, inputs: TcuInputs, dt: float):
        lockup = state.lockup_time_s
        if lockup is None and inputs.locked:
            lockup = inputs.time_s
        released = lockup is not None and inputs.time_s >= lockup + self.p.release_after_lockup_s
        engage = inputs.time_s >= self.p.shift_command_time_s and not released
        direction = SHIFT_ENGAGE if engage else SHIFT_NONE
        cmd = TcuCommand(inputs.time_s, direction, self.p.target_gear, engage, False)
        return TcuState(lockup), cmd
