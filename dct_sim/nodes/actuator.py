"""`actuator` node: solenoid valves and the double-acting cylinder (``dct_sim.physics.hydraulics``).

For every PlantState(k) (and, with a lockstep TCU, ActuatorCommand(k)) it integrates the two
chamber pressures over [t_k-1, t_k] along the sleeve motion, applies the command, and publishes
ActuatorOutput(k): pressures, piston force, d(force)/d(velocity), the force predicted over the
exchange step (``force_table_*``) and which command it applied (``command_*``).

Which command is used at step k (docs/TCU_CONTRACT.md):

* ``tcu`` is in the run's roster (START tick): the actuator waits for ActuatorCommand(k) (run_id
  and step of the run), which makes the run deterministic;
* otherwise (a free-running TCU, or none): the latest valid command received with ``run_id`` 0
  and stamps that never go back; with none ever received both solenoids stay off.
"""
from __future__ import annotations

import math

from dct_sim.nodes.common import LockstepNode, run_main
from dct_sim.ros_params import NODE_SECTIONS

_NO_COMMAND = (0, 0, False, False, math.nan)


class ActuatorNode(LockstepNode):
    role = "actuator"

    def __init__(self):
        super().__init__("actuator", NODE_SECTIONS["actuator"])
        from dct_interfaces.msg import ActuatorCommand, ActuatorOutput, PlantState
        from dct_sim.physics.hydraulics import Actuator, ActuatorInputs
        from dct_sim.topics import ACTUATOR_OUTPUT, PLANT_STATE, TCU_COMMAND
        from dct_sim.nodes.wire import codec
        self.model = Actuator(self.config.hydraulics)
        self._actuator_inputs = ActuatorInputs
        self._plant_topic, self._cmd_topic = PLANT_STATE, TCU_COMMAND
        # PlantState(k) comes before ActuatorCommand(k) (the TCU computes from it): taken when
        # the command wakes the actuator (a free-running TCU: the full wait set takes it)
        self.add_input(PLANT_STATE, PlantState, hot=False)
        self.add_input(TCU_COMMAND, ActuatorCommand)
        ps = codec(PlantState)
        self._ps = (ps.index("sleeve_position_m"), ps.index("final"))
        self._send = self.add_output(ActuatorOutput, ACTUATOR_OUTPUT)
        self._codec = codec(ActuatorOutput)
        self.latest_command = None               # (stamp_ns, run_id, step, *fields), run_id 0
        self.reset()
        from dct_sim.physics import warm    # the kernels now, not in the run's first step
        warm.load_actuator(self.model, self.config.scenario.exchange_step_s)

    def reset(self) -> None:
        self.state = None
        self._out = None
        self.latest_command = None    # a new run: no command yet (none of an earlier run's)

    def value_problem(self, topic: str, fields: tuple) -> str | None:
        if topic == self._cmd_topic:            # dct_sim.nodes.validation's rule for commands
            direction, supply = fields[3], fields[7]
            if direction not in (-1, 0, 1):
                return f"shift_direction {direction} (expected -1, 0 or 1)"
            if not (math.isnan(supply) or (math.isfinite(supply) and supply >= 0.0)):
                return f"supply_pressure_pa {supply} (expected NaN, 0 or a positive finite pressure)"
            return None
        return super().value_problem(topic, fields)

    def free_input(self, topic: str, fields: tuple) -> bool:
        """A free-running TCU's command (``run_id`` 0): the latest counts; stamps never go back."""
        if topic != self._cmd_topic:
            return False
        if self.latest_command is not None and fields[0] < self.latest_command[0]:
            self.reject(topic, f"stamp {fields[0] * 1e-9:.9g} s goes backwards "
                        f"(latest command {self.latest_command[0] * 1e-9:.9g} s)")
            return True
        self.latest_command = fields
        return True

    def compute(self, k: int, inputs: dict) -> bool:
        ps = inputs[self._plant_topic][0]
        i_x, i_final = self._ps
        x = ps[i_x]
        held = inputs.get(self._cmd_topic)
        cmd = held[0] if held is not None else self.latest_command
        stamp, run, step, direction, gear, engage, release, supply = cmd or (0, 0, 0) + _NO_COMMAND
        if self.state is None:
            self.state = self.model.initial(x)
        if self.physics or self._out is None:
            u = self._actuator_inputs(self.t_k, x, engage, release, supply)
            self.state, self._out = self.model.step(self.state, u, self.h)
            self.check_outputs("actuator output", self._out, self.t_k, self.phase(), u)
        out = self._out
        sec, nsec = divmod(stamp, 1_000_000_000)
        self._send(self._codec.encode(
            int(round(k * self.h * 1e9)), self.run_id, k,
            (out.chamber1_pressure_pa, out.chamber2_pressure_pa, out.supply_pressure_pa,
             out.exhaust_pressure_pa, out.piston_force_n, out.force_velocity_gradient_n_s_m,
             out.sleeve_position_m, out.sleeve_velocity_m_s, out.engage_solenoid_on,
             out.release_solenoid_on, cmd is not None, run, step, sec, nsec,
             getattr(out, "force_table_step_s", 0.0)), (getattr(out, "force_table_n", ()),)))
        self.completed = k
        return ps[i_final]


def main(argv=None) -> None:
    run_main(ActuatorNode, argv)


if __name__ == "__main__":
    main()
