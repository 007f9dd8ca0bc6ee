"""`plant` node: powertrain (15/14 DOF), synchroniser and sleeve (``dct_sim.physics.plant``).

On tick k it publishes /dct/plant/state, PlantState(k) (its state at t_k); once it holds
EngineOutput(k) and ActuatorOutput(k) it integrates [t_k, t_k+1] with the engine torque and the
piston force held (the force linearised in the sleeve velocity with the published gradient)
and acknowledges step k. At lockup it switches from 15 to 14 DOF (``dof_count``,
``dof_names``). Parameters: ``config_file``, ``powertrain.*``, ``synchroniser.*``,
``vehicle.*``, ``scenario.*``. The macro step is the tick's ``macro_step_s``; the plant's
internal step is ``min(scenario.plant_max_sub_step_s, macro step)``, as in ``dct_sim.cosim``.
"""
from __future__ import annotations

from dct_sim.nodes.common import LockstepNode, run_main, set_stamp
from dct_sim.ros_params import NODE_SECTIONS


class PlantNode(LockstepNode):
    role = "plant"

    def __init__(self):
        super().__init__("plant", NODE_SECTIONS["plant"])
        self.tick_starts_step = True
        from dct_interfaces.msg import ActuatorOutput, EngineOutput, PlantState
        from dct_sim.physics.plant import Plant, PlantInputs
        from dct_sim.topics import ACTUATOR_OUTPUT, ENGINE_OUTPUT, PLANT_STATE, qos_for
        self._plant_cls, self._inputs = Plant, PlantInputs
        self._plants: dict[float, object] = {}
        self._e_topic, self._a_topic = ENGINE_OUTPUT, ACTUATOR_OUTPUT
        # EngineOutput(k) comes before ActuatorOutput(k) (the actuator waits for the TCU): it
        # is taken when ActuatorOutput wakes the plant (no wake-up of its own)
        self.add_input(ENGINE_OUTPUT, EngineOutput, hot=False)
        self.add_input(ACTUATOR_OUTPUT, ActuatorOutput)
        self._pub = self.create_publisher(PlantState, PLANT_STATE, qos_for(PLANT_STATE))
        self._publish = self._pub.handle.publish
        self._msg = PlantState()
        self.add_output(self._publish, self._msg)
        self._has_impulse = hasattr(self._msg, "lockup_impulse_nm")
        self._names: dict[tuple, list] = {}
        self.model = self._plant(self.config.scenario.macro_step_s)   # built now, not at tick 0
        self.reset()

    def _plant(self, h: float):
        """The plant for macro step h (cached): internal step min(plant_max_sub_step_s, h)."""
        plant = self._plants.get(h)
        if plant is None:
            sub = min(self.config.scenario.plant_max_sub_step_s, h)
            plant = self._plants[h] = self._plant_cls(self.config, max_sub_step_s=sub)
        return plant

    def reset(self) -> None:
        self.state = self.out = None

    def begin_step(self, k: int) -> None:
        if self.state is None:
            self.model = self._plant(self.h)
            self.state, self.out = self.model.initial()
        out, m = self.out, self._msg
        m.run_id, m.step = self.run_id, k
        set_stamp(m.header, self.t_k)
        names = self._names.get(out.dof_names)
        if names is None:
            names = self._names[out.dof_names] = list(out.dof_names)
        m.dof_count = len(names)
        m.dof_names = names
        m.angle_rad = out.angle_rad.tobytes()
        m.speed_rad_s = out.speed_rad_s.tobytes()
        m.sleeve_position_m = out.sleeve_position_m
        m.sleeve_velocity_m_s = out.sleeve_velocity_m_s
        m.sleeve_force_n = out.sleeve_force_n
        m.phase = out.phase
        m.cone_torque_nm = out.cone_torque_nm
        m.chamfer_torque_nm = out.chamfer_torque_nm
        m.sync_torque_nm = out.sync_torque_nm
        m.slip_speed_rad_s = out.slip_speed_rad_s
        m.cone_stuck = out.cone_stuck
        m.locked = out.locked
        m.engine_speed_rad_s = out.engine_speed_rad_s
        m.engine_crank_angle_rad = out.engine_crank_angle_rad
        m.vehicle_resistance_torque_nm = out.vehicle_resistance_torque_nm
        if self._has_impulse:
            m.lockup_impulse_nm = out.lockup_impulse_nm
        self._publish(m)

    def compute(self, k: int, inputs: dict) -> None:
        if self.final or not self.physics:
            return                      # the run ends after this step: nothing to integrate
        e, a = inputs[self._e_topic], inputs[self._a_topic]
        u = self._inputs(e.torque_nm, a.piston_force_n, a.force_velocity_gradient_n_s_m,
                         a.sleeve_velocity_m_s)
        state, out = self.model.step(self.state, u, self.h)
        # the state at t_k+1 is published on the next tick: never a non-finite one
        self.check_outputs("plant state", out, (k + 1) * self.h, out.phase, u)
        self.state, self.out = state, out


def main(argv=None) -> None:
    run_main(PlantNode, argv)


if __name__ == "__main__":
    main()
