"""`tcu` node: the reference shift controller (``dct_sim.physics.tcu``).

Subscribes /dct/plant/state, publishes /dct/tcu/command (ActuatorCommand) once per lockstep
step k from PlantState(k): energise the engage solenoid from ``scenario.shift_command_time_s``,
de-energise ``scenario.release_after_lockup_s`` after lockup. It uses only the topics of
docs/TCU_CONTRACT.md, so any controller that follows the contract can replace it.
"""
from __future__ import annotations

from dct_sim.nodes.common import LockstepNode, run_main, set_stamp
from dct_sim.ros_params import NODE_SECTIONS


class TcuNode(LockstepNode):
    role = "tcu"

    def __init__(self):
        super().__init__("tcu", NODE_SECTIONS["tcu"])
        from dct_interfaces.msg import ActuatorCommand, PlantState
        from dct_sim.cosim import tcu_params
        from dct_sim.physics.tcu import ReferenceTcu, TcuInputs
        from dct_sim.topics import PLANT_STATE, TCU_COMMAND, qos_for
        self.model = ReferenceTcu(tcu_params(self.config))
        self._inputs = TcuInputs
        self._plant_topic = PLANT_STATE
        self.add_input(PLANT_STATE, PlantState)
        self._pub = self.create_publisher(ActuatorCommand, TCU_COMMAND, qos_for(TCU_COMMAND))
        self._publish = self._pub.handle.publish
        self._msg = ActuatorCommand()
        self.add_output(self._publish, self._msg)
        self.reset()

    def reset(self) -> None:
        self.state = self.model.initial()
        self._cmd = None

    def compute(self, k: int, inputs: dict) -> None:
        ps = inputs[self._plant_topic]
        if self.physics or self._cmd is None:
            self.state, self._cmd = self.model.step(self.state, self._inputs(self.t_k, ps.locked),
                                                    self.h)
        cmd, m = self._cmd, self._msg
        m.run_id, m.step = self.run_id, k
        set_stamp(m.header, self.t_k)
        m.shift_direction = cmd.shift_direction
        m.target_gear = cmd.target_gear
        m.engage_solenoid_on = cmd.engage_solenoid_on
        m.release_solenoid_on = cmd.release_solenoid_on
        m.supply_pressure_pa = cmd.supply_pressure_pa
        self._publish(m)


def main(argv=None) -> None:
    run_main(TcuNode, argv)


if __name__ == "__main__":
    main()
