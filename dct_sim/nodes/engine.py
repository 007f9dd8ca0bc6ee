"""`engine` node: engine torque from the plant state (mean map or harmonic model).

For every PlantState(k) it publishes EngineOutput(k), computed by ``dct_sim.physics.engine`` from
the engine speed and crank angle at t_k and the scenario's throttle: the torque at t_k and, for the
multi-rate exchange, the torque as a function of crank angle over the exchange step
(``table_*``). Parameters: ``config_file``, ``engine.*``, ``scenario.*`` (the model is
``scenario.engine_model``: mean | harmonic). See docs/NODES.md.

    ros2 run dct_sim engine --ros-args -p scenario.engine_model:=harmonic
"""
from __future__ import annotations

from dct_sim.nodes.common import LockstepNode, run_main
from dct_sim.ros_params import NODE_SECTIONS


class EngineNode(LockstepNode):
    role = "engine"

    def __init__(self):
        super().__init__("engine", NODE_SECTIONS["engine"])
        from dct_interfaces.msg import EngineOutput, PlantState
        from dct_sim.physics.engine import EngineInputs, make_engine
        from dct_sim.topics import ENGINE_OUTPUT, PLANT_STATE
        from dct_sim.nodes.wire import codec
        sc = self.config.scenario
        self.model = make_engine(self.config.engine, sc.engine_model)
        self.throttle = sc.throttle
        self._engine_inputs = EngineInputs
        self._plant_topic = PLANT_STATE
        self.add_input(PLANT_STATE, PlantState)
        ps = codec(PlantState)
        self._ps = (ps.index("engine_speed_rad_s"), ps.index("engine_crank_angle_rad"),
                    ps.index("final"))
        self._send = self.add_output(EngineOutput, ENGINE_OUTPUT)
        self._codec = codec(EngineOutput)
        self.reset()
        from dct_sim.physics import warm    # the kernels now, not in the run's first step
        warm.load_engine(self.model, 200.0, self.throttle, sc.exchange_step_s)

    def reset(self) -> None:
        self.state = self.model.initial()
        self._out = None

    def compute(self, k: int, inputs: dict) -> bool:
        ps = inputs[self._plant_topic][0]
        i_speed, i_angle, i_final = self._ps
        if self.physics or self._out is None:
            u = self._engine_inputs(ps[i_speed], ps[i_angle], self.throttle)
            self.state, self._out = self.model.step(self.state, u, self.h)
            self.check_outputs("engine output", self._out, self.t_k, self.phase(), u)
        out = self._out
        table = getattr(out, "table_torque_nm", ())
        self._send(self._codec.encode(
            int(round(k * self.h * 1e9)), self.run_id, k,
            (out.model, out.torque_nm, out.crank_angle_rad, out.speed_rad_s, out.throttle,
             getattr(out, "table_crank_angle_start_rad", 0.0),
             getattr(out, "table_crank_angle_step_rad", 0.0)), (table,)))
        self.completed = k
        return ps[i_final]


def main(argv=None) -> None:
    run_main(EngineNode, argv)


if __name__ == "__main__":
    main()
