"""`plant` node: powertrain (15/14 DOF), synchroniser and sleeve (``dct_sim.physics.plant``).

When a run starts it publishes PlantState(0); once it holds EngineOutput(k) and ActuatorOutput(k)
(and the recorder's PROGRESS is at most ``protocol.FLOW_WINDOW`` steps behind) it integrates
[t_k, t_k+1] in its own internal sub-steps (the torque table and force table of the inputs,
``docs/NODES.md``) and publishes PlantState(k+1), marked ``final`` when the run's end condition
(``dct_sim.cosim.RunClock``, from the START tick) is met. At lockup it switches from 15 to 14 DOF.

Real-time mode (START ``realtime``): PlantState(k) goes out at wall time t_0 + k H, never before;
a step whose computation ends after that deadline is a late period (lateness = how much after),
reported in every heartbeat and in the run status.

A TCU written the ordinary ROS 2 way (``tcu_node`` set, ``dct-sim run --tcu-style ros``,
docs/TCU_CONTRACT.md "The ordinary ROS 2 way"): the plant publishes /clock = t_k after
PlantState(k) at every multiple of ``clock_period_s`` (default: ``tcu_period_s``, where the
TCU's timer fires) and after the run's last state, from this thread: the state of t_k is in
every reader's queue before sim time reaches t_k (each reader's one transport queue keeps the
order). At each multiple of ``tcu_period_s`` PlantState(k) goes out ``tcu_queue_depth`` times
before /clock: the TCU's keep-last queue of that depth then holds nothing older, so whichever
message its executor takes with the /clock that fires its timer, its latest state is t_k's even
when it has fallen behind (the copies are byte-equal: the other nodes ignore them as repeats,
the recorder records one). sim_clock publishes the run's /clock of t = 0 before START. It
waits, before a run's first message, until the named node reads /dct/plant/state and /clock.

``clock_rate_hz`` > 0 (``dct-sim run --clock-rate HZ``, without a ROS-style TCU): the plant
publishes /clock = t_k after PlantState(k) whenever 1/HZ of wall time has passed since the last
one, and after the run's last state, so a use_sim_time node sees sim time advance smoothly;
sim_clock then publishes only the run's first /clock (t = 0, at START).

Parameters: ``config_file``, ``powertrain.*``, ``synchroniser.*``, ``vehicle.*``, ``scenario.*``;
``tcu_node`` (empty: no ROS-style TCU), ``tcu_period_s``, ``tcu_queue_depth``,
``clock_period_s``; ``clock_rate_hz``.
"""
from __future__ import annotations

import time

import numpy as np

from dct_sim.nodes.common import (MATCH_TIMEOUT_S, LockstepNode, NumericalFailure, clock_cdr,
                                   ros_tcu_parameters, run_main)
from dct_sim.ros_params import NODE_SECTIONS


def plant_state_fields(out, final: bool) -> tuple:
    """PlantOutputs -> the fixed fields of PlantState (``wire`` order)."""
    return (final, out.phase, out.cone_stuck, out.locked, len(out.dof_names),
            out.sleeve_position_m, out.sleeve_velocity_m_s, out.sleeve_force_n,
            out.cone_torque_nm, out.chamfer_torque_nm, out.sync_torque_nm, out.slip_speed_rad_s,
            out.engine_speed_rad_s, out.engine_crank_angle_rad, out.vehicle_resistance_torque_nm,
            out.lockup_impulse_nm, out.step_peak_sync_torque_nm, out.step_peak_sleeve_force_n,
            out.step_peak_indexing_torque_nm, out.step_peak_engagement_torque_nm,
            out.step_peak_ring_contact_force_n, out.step_peak_hub_contact_force_n,
            out.step_peak_piston_force_n)


_NO_EVENTS = np.zeros(0)
_NO_KINDS = np.zeros(0, dtype=np.uint8)


def plant_state_tail(out) -> tuple:
    times = getattr(out, "event_times_s", ())
    kinds = getattr(out, "event_kinds", ())
    return (out.dof_names, out.angle_rad, out.speed_rad_s,
            np.asarray(times, dtype=float) if len(times) else _NO_EVENTS,
            np.asarray(kinds, dtype=np.uint8) if len(kinds) else _NO_KINDS)


class PlantNode(LockstepNode):
    role = "plant"

    def __init__(self):
        super().__init__("plant", NODE_SECTIONS["plant"],
                         extra_params=("tcu_node", "tcu_period_s", "tcu_queue_depth",
                                       "clock_period_s", "clock_rate_hz"))
        from dct_interfaces.msg import ActuatorOutput, EngineOutput, LockstepAck, PlantState
        from dct_sim import topics as T
        from dct_sim.nodes.wire import codec
        self.tcu_node, self.tcu_period_s = ros_tcu_parameters(self)
        from dct_sim.ros_params import node_parameter
        self.tcu_queue_depth = node_parameter(
            self, "tcu_queue_depth", 10, "an integer 1..100", lambda v: 1 <= v <= 100,
            "depth of the ROS-style TCU's PlantState subscription: the state of each of its "
            "periods goes out that many times (module doc)")
        self.clock_period_s = node_parameter(
            self, "clock_period_s", 0.0, "a number of seconds >= 0 (0: tcu_period_s)",
            lambda v: v >= 0, "/clock period with a ROS-style TCU, a divisor of tcu_period_s "
            "(finer: smoother sim time, but a TCU that falls behind may read an older state)")
        self.clock_rate_hz = node_parameter(
            self, "clock_rate_hz", 0.0, "a rate in [0, 10000] Hz (0: sim_clock's /clock)",
            lambda v: 0 <= v <= 10_000, "/clock at this rate of wall time, after the state "
            "(sim time: the last step); 0: sim_clock publishes it every status period")
        self._clock_every_s = 1.0 / self.clock_rate_hz if self.clock_rate_hz and \
            not self.tcu_node else None
        self._clock_due = 0.0                 # wall time (monotonic) of the next rated /clock
        self.gate_m = self.clock_m = 0
        self._clock_pub = None
        if self.tcu_node or self._clock_every_s:   # /clock after PlantState (module doc)
            from rosgraph_msgs.msg import Clock
            self._clock_pub = self.create_publisher(Clock, T.CLOCK, T.qos_for(T.CLOCK))
            self._clock_raw = self._clock_pub.handle.publish_raw
        self._e_codec, self._a_codec = codec(EngineOutput), codec(ActuatorOutput)
        e, a = self._e_codec.index, self._a_codec.index
        self._e_torque = e("torque_nm")
        self._e_table = (e("table_crank_angle_start_rad"), e("table_crank_angle_step_rad"))
        self._a_force = (a("piston_force_n"), a("force_velocity_gradient_n_s_m"),
                         a("sleeve_velocity_m_s"), a("force_table_step_s"))
        self._plants: dict[float, object] = {}
        self._e_topic, self._a_topic = T.ENGINE_OUTPUT, T.ACTUATOR_OUTPUT
        # EngineOutput(k) usually comes before ActuatorOutput(k) (the actuator waits for the
        # TCU): it is taken when ActuatorOutput wakes the plant
        self.add_input(T.ENGINE_OUTPUT, EngineOutput, hot=False)
        self.add_input(T.ACTUATOR_OUTPUT, ActuatorOutput)
        self._ack_sub = self.create_subscription(LockstepAck, T.LOCKSTEP_ACK, self._on_ack,
                                                 T.qos_for(T.LOCKSTEP_ACK))
        self._send = self.add_output(PlantState, T.PLANT_STATE)
        self._state_raw, self._state_kept = self._outputs[-1][:2]   # copies: not kept
        self._codec = codec(PlantState)
        self.model = self._plant(self.config.scenario.exchange_step_s)   # built now, not at start
        self.reset()
        from dct_sim.physics import warm    # the kernels now, not in the run's first step
        warm.load_plant(self.model, self.config.scenario.exchange_step_s)

    def _plant(self, h: float):
        """The plant for exchange step h (cached), built as the monolith builds it."""
        plant = self._plants.get(h)
        if plant is None:
            from dct_sim.cosim import plant_config
            from dct_sim.physics.plant import Plant
            plant = self._plants[h] = Plant(plant_config(self.config, h))
        return plant

    def reset(self) -> None:
        self.state = self.out = None
        self.clock = None
        self.recorder_progress = -1
        self.lateness: list[float] = []           # per period (a list: the heartbeat thread copies it)
        self.late_periods = 0
        self._t0_wall = 0.0
        self._stepping_wall_s = 0.0

    def _on_ack(self, msg) -> None:
        """The recorder's progress: from PROGRESS, and from every heartbeat of it (steps held
        completely), so a PROGRESS lost on the way (published before this reader matched)
        holds the plant up one heartbeat period, not for ever."""
        if msg.participant != "recorder" or msg.run_id != self.run_id or not self.running:
            return
        if msg.kind == self.P.PROGRESS:
            progress = msg.step
        elif msg.kind == self.P.HEARTBEAT:
            progress = msg.step - 1
        else:
            return
        if progress > self.recorder_progress:
            self.recorder_progress = progress
            self._maybe_compute()

    def step_subscriptions(self) -> list:
        return super().step_subscriptions() + [self._ack_sub]     # the recorder's PROGRESS

    def ready(self) -> bool:
        return "recorder" not in self.spec.roster or \
            self.recorder_progress >= self.k - self.P.FLOW_WINDOW

    def phase(self) -> int:
        return self.out.phase if self.out is not None else 0

    def begin_run(self) -> None:
        from dct_sim.cosim import RunClock
        spec = self.spec
        self.model = self._plant(self.h)
        if self.tcu_node:
            self.gate_m = self.P.gate_every(self.tcu_period_s, self.h) or \
                max(1, round(self.tcu_period_s / self.h))
            c = self.P.gate_every(self.clock_period_s, self.h) if self.clock_period_s else None
            self.clock_m = c if c and self.gate_m % c == 0 else self.gate_m
        self.clock = RunClock.from_times(self.h, spec.end_time_s, spec.end_after_lockup_s)
        self.state, self.out = self.model.initial()
        self._t0_wall = time.monotonic()
        if self._publish(0, self.out):
            self._ack(0)
            self._end_run("done (final step computed)")

    def _publish(self, step: int, out) -> bool:
        final = self.clock.finished(step, out.locked)
        self.completed = step
        stamp_ns = int(round(step * self.h * 1e9))
        data = self._codec.encode(stamp_ns, self.run_id, step, plant_state_fields(out, final),
                                  plant_state_tail(out))
        self._send(data, step)
        if self._clock_every_s is not None:           # --clock-rate: at a wall rate
            now = time.monotonic()
            if step > 0 and (now >= self._clock_due or final):
                self._clock_due = max(self._clock_due + self._clock_every_s, now)
                self._clock_raw(clock_cdr(stamp_ns))
            elif step == 0:
                self._clock_due = now + self._clock_every_s   # t = 0: sim_clock's, at START
        elif self._clock_pub is not None and step > 0:  # t = 0: sim_clock's, before START
            if step % self.gate_m == 0:
                for _ in range(self.tcu_queue_depth - 1):    # flush the TCU's queue (module doc)
                    self._state_raw(data)
            if step % self.clock_m == 0 or final:
                self._clock_raw(clock_cdr(stamp_ns))  # after the state: sim time reaches t_k
        if final:
            self._stepping_wall_s = time.monotonic() - self._t0_wall
        return final

    def _inputs(self, inputs: dict):
        """EngineOutput(k) and ActuatorOutput(k) -> PlantInputs (tables decoded only if sent)."""
        from dct_sim.physics.plant import PlantInputs
        ef, edata = inputs[self._e_topic]
        af, adata = inputs[self._a_topic]
        f, g, v, dt_table = (af[i] for i in self._a_force)
        extra = {}
        if "engine_table_torque_nm" in PlantInputs._fields:
            (e_table,) = self._e_codec.decode_tail(edata)
            (f_table,) = self._a_codec.decode_tail(adata)
            extra = dict(engine_table_crank_angle_start_rad=ef[self._e_table[0]],
                         engine_table_crank_angle_step_rad=ef[self._e_table[1]],
                         engine_table_torque_nm=tuple(e_table.tolist()),
                         force_table_step_s=dt_table, force_table_n=tuple(f_table.tolist()))
            for name, arr in (("engine table", e_table), ("force table", f_table)):
                if len(arr) and not np.isfinite(arr).all():
                    raise NumericalFailure(f"non-finite {name} entry in the inputs of step {self.k}")
        return PlantInputs(ef[self._e_torque], f, g, v, **extra)

    def compute(self, k: int, inputs: dict) -> bool:
        if self.physics:
            u = self._inputs(inputs)
            state, out = self.model.step(self.state, u, self.h)
            # the state at t_k+1 is published now: never a non-finite one
            self.check_outputs("plant state", out, (k + 1) * self.h, out.phase, u)
            self.state, self.out = state, out
        if self.spec.realtime:
            deadline = self._t0_wall + (k + 1) * self.h
            late = time.monotonic() - deadline
            if late > 0.0:
                self.late_periods += 1
                self.lateness.append(late)
            else:
                self.lateness.append(0.0)
                time.sleep(-late)
        return self._publish(k + 1, self.out)

    def _await_readers(self, spec, timeout_s: float = MATCH_TIMEOUT_S) -> None:
        super()._await_readers(spec, timeout_s)
        if self._clock_pub is None:
            return
        # the ROS-style TCU reads PlantState and /clock: matched before the first state
        from dct_sim import topics as T
        deadline = time.monotonic() + timeout_s
        state_pub = next(pub for _, _, pub, topic in self._outputs if topic == T.PLANT_STATE)
        want = self.P.consumers(T.PLANT_STATE, spec.roster) + 1
        clocks = 1 + ("recorder" in spec.roster)          # the TCU's, the recorder's
        while not (self.P.endpoints_of(self, T.PLANT_STATE, self.tcu_node, False)
                   and self.P.endpoints_of(self, T.CLOCK, self.tcu_node, False)
                   and state_pub.get_subscription_count() >= want
                   and self._clock_pub.get_subscription_count() >= clocks):
            if time.monotonic() > deadline:
                self.get_logger().warning(
                    f"TCU node {self.tcu_node}: its /dct/plant/state and /clock readers not "
                    f"matched after {timeout_s:g} s; starting anyway")
                return
            time.sleep(0.005)

    def end_note(self) -> str:
        c = self.clock
        if c is None:
            return ""
        t = self.completed * self.h
        if c.lockup_step is not None and self.completed < c.n_max:
            return (f"{c.after_lockup:g} s after the DOF merge (15 to 14 DOF at "
                    f"{c.lockup_step * self.h:.6g} s), step {self.completed}, t = {t:.6g} s")
        return f"end time reached: step {self.completed}, t = {t:.6g} s"

    def fill_ack(self, msg) -> None:
        lat = self.lateness
        msg.late_periods = self.late_periods
        if len(lat):
            a = np.array(list(lat), dtype=float)   # a copy (list() is one step under the GIL)
            msg.lateness_p50_s, msg.lateness_p99_s = (float(x) for x in np.percentile(a, (50, 99)))
            msg.lateness_max_s = float(a.max())
        else:
            msg.lateness_p50_s = msg.lateness_p99_s = msg.lateness_max_s = 0.0
        msg.stepping_wall_s = self._stepping_wall_s


def main(argv=None) -> None:
    run_main(PlantNode, argv)


if __name__ == "__main__":
    main()
