"""`actuator` node: solenoid valves and the double-acting cylinder (``dct_sim.physics.hydraulics``).

Subscribes /dct/plant/state and /dct/tcu/command, publishes /dct/actuator/output once per
lockstep step k: it integrates the two chamber pressures over [t_k-1, t_k] along the sleeve
motion of PlantState(k), applies the TCU command of step k, and publishes pressures, piston
force and d(force)/d(velocity) at t_k.

Which command is used at step k (docs/TCU_CONTRACT.md):

* the run's lockstep participants (``RunStatus.participants`` of the run) include ``tcu``: the
  actuator waits for ActuatorCommand(k) (run_id and step of the run), which makes the run
  deterministic;
* otherwise (no TCU, or a TCU that joined with ``lockstep`` false): the latest valid command
  received, whatever its run_id and step; with none ever received both solenoids stay off.
"""
from __future__ import annotations

import math

from dct_sim.nodes.common import LockstepNode, run_main, set_stamp
from dct_sim.nodes.validation import stamp_ns
from dct_sim.ros_params import NODE_SECTIONS


def command_is_valid(msg) -> bool:
    """Values a command may have (the contract): booleans, a supply pressure that is NaN, 0 or
    a positive finite number, a direction in {-1, 0, 1} (``validation.value_problem``)."""
    from dct_sim.nodes.validation import TCU_COMMAND, value_problem
    return value_problem(TCU_COMMAND, msg) is None


class ActuatorNode(LockstepNode):
    role = "actuator"

    def __init__(self):
        super().__init__("actuator", NODE_SECTIONS["actuator"])
        from dct_interfaces.msg import ActuatorCommand, ActuatorOutput, PlantState
        from dct_sim.physics.hydraulics import Actuator, ActuatorInputs
        from dct_sim.topics import ACTUATOR_OUTPUT, PLANT_STATE, TCU_COMMAND, qos_for
        self.model = Actuator(self.config.hydraulics)
        self._inputs = ActuatorInputs
        self._plant_topic, self._cmd_topic = PLANT_STATE, TCU_COMMAND
        # PlantState(k) comes before ActuatorCommand(k) (the TCU computes from it): taken when
        # the command wakes the actuator
        self.add_input(PLANT_STATE, PlantState, hot=False)
        self.add_input(TCU_COMMAND, ActuatorCommand, required=False, callback=self._on_command)
        self._pub = self.create_publisher(ActuatorOutput, ACTUATOR_OUTPUT, qos_for(ACTUATOR_OUTPUT))
        self._publish = self._pub.handle.publish
        self._msg = ActuatorOutput()
        self.add_output(self._publish, self._msg)
        self.latest_command = None
        self._free_stamp: int | None = None    # stamp of the latest run_id-0 command
        self.reset()

    def reset(self) -> None:
        self.state = None
        self._out = None
        self.tcu_lockstep: bool | None = None

    def _on_command(self, msg) -> None:
        why = self._value_problem(self._cmd_topic, msg)
        if why is not None:
            self.reject(self._cmd_topic, why)
            return
        if msg.run_id == 0:
            # outside the lockstep: the latest command counts; its stamps must not go back
            stamp = stamp_ns(msg)
            if self._free_stamp is not None and stamp < self._free_stamp:
                self.reject(self._cmd_topic, f"stamp {stamp * 1e-9:.9g} s goes backwards "
                            f"(latest command {self._free_stamp * 1e-9:.9g} s)")
                return
            self._free_stamp = stamp
            self.latest_command = msg
            return
        self.latest_command = msg
        self._on_input(self._cmd_topic, msg)

    def accept(self, topic: str, msg) -> bool:
        return True

    def ready(self) -> bool:
        if self.tcu_lockstep is None:
            participants = self.run_participants.get(self.run_id)
            if participants is None:
                return False                   # RunStatus of this run not here yet
            self.tcu_lockstep = "tcu" in participants
        return not self.tcu_lockstep or self._cmd_topic in self.have

    def hot_inputs_complete(self) -> bool:
        # the command wakes the actuator only when it comes from a lockstep TCU
        return not self.tcu_lockstep or self._cmd_topic in self.have

    def compute(self, k: int, inputs: dict) -> None:
        ps = inputs[self._plant_topic]
        x = ps.sleeve_position_m
        if self.tcu_lockstep:
            cmd = inputs[self._cmd_topic]
        else:
            cmd = self.latest_command
        if cmd is None:
            engage = release = False
            supply = math.nan
        else:
            engage, release, supply = cmd.engage_solenoid_on, cmd.release_solenoid_on, \
                cmd.supply_pressure_pa
        if self.state is None:
            self.state = self.model.initial(x)
        if self.physics or self._out is None:
            u = self._inputs(self.t_k, x, engage, release, supply)
            self.state, self._out = self.model.step(self.state, u, self.h)
            self.check_outputs("actuator output", self._out, self.t_k, ps.phase, u)
        out, m = self._out, self._msg
        m.run_id, m.step = self.run_id, k
        set_stamp(m.header, self.t_k)
        m.chamber1_pressure_pa = out.chamber1_pressure_pa
        m.chamber2_pressure_pa = out.chamber2_pressure_pa
        m.supply_pressure_pa = out.supply_pressure_pa
        m.exhaust_pressure_pa = out.exhaust_pressure_pa
        m.piston_force_n = out.piston_force_n
        m.force_velocity_gradient_n_s_m = out.force_velocity_gradient_n_s_m
        m.sleeve_position_m = out.sleeve_position_m
        m.sleeve_velocity_m_s = out.sleeve_velocity_m_s
        m.engage_solenoid_on = out.engage_solenoid_on
        m.release_solenoid_on = out.release_solenoid_on
        self._publish(m)


def main(argv=None) -> None:
    run_main(ActuatorNode, argv)


if __name__ == "__main__":
    main()
