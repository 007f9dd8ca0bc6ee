"""`engine` node: engine torque from the plant state (mean map or harmonic model).

Subscribes /dct/plant/state, publishes /dct/engine/output once per lockstep step k, computed by
``dct_sim.physics.engine`` from the engine speed and crank angle of PlantState(k) and the
scenario's throttle. Parameters: ``config_file``, ``engine.*``, ``scenario.*`` (the model is
``scenario.engine_model``: mean | harmonic). See docs/NODES.md.

    ros2 run dct_sim engine --ros-args -p scenario.engine_model:=harmonic
"""
from __future__ import annotations

from dct_sim.nodes.common import LockstepNode, run_main, set_stamp
from dct_sim.ros_params import NODE_SECTIONS


class EngineNode(LockstepNode):
    role = "engine"

    def __init__(self):
        super().__init__("engine", NODE_SECTIONS["engine"])
        from dct_interfaces.msg import EngineOutput, PlantState
        from dct_sim.physics.engine import EngineInputs, make_engine
        from dct_sim.topics import ENGINE_OUTPUT, PLANT_STATE, qos_for
        sc = self.config.scenario
        self.model = make_engine(self.config.engine, sc.engine_model)
        self.throttle = sc.throttle
        self._inputs = EngineInputs
        self._plant_topic = PLANT_STATE
        self.add_input(PLANT_STATE, PlantState)
        self._pub = self.create_publisher(EngineOutput, ENGINE_OUTPUT, qos_for(ENGINE_OUTPUT))
        self._publish = self._pub.handle.publish
        self._msg = EngineOutput()
        self.add_output(self._publish, self._msg)
        self._msg.model = self.model.model
        self.reset()

    def reset(self) -> None:
        self.state = self.model.initial()
        self._out = None

    def compute(self, k: int, inputs: dict) -> None:
        ps = inputs[self._plant_topic]
        if self.physics or self._out is None:
            u = self._inputs(ps.engine_speed_rad_s, ps.engine_crank_angle_rad, self.throttle)
            self.state, self._out = self.model.step(self.state, u, self.h)
            self.check_outputs("engine output", self._out, self.t_k, ps.phase, u)
        out, m = self._out, self._msg
        m.run_id, m.step = self.run_id, k
        set_stamp(m.header, self.t_k)
        m.torque_nm = out.torque_nm
        m.crank_angle_rad = out.crank_angle_rad
        m.speed_rad_s = out.speed_rad_s
        m.throttle = out.throttle
        self._publish(m)


def main(argv=None) -> None:
    run_main(EngineNode, argv)


if __name__ == "__main__":
    main()
