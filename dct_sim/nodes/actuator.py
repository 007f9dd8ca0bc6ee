"""`actuator` node: solenoid valves and the double-acting cylinder (``dct_sim.physics.hydraulics``).

For every PlantState(k) (and, with a lockstep TCU, ActuatorCommand(k)) it integrates the two
chamber pressures over [t_k-1, t_k] along the sleeve motion, applies the command, and publishes
ActuatorOutput(k): pressures, piston force, d(force)/d(velocity), the force predicted over the
exchange step (``force_table_*``) and which command it applied (``command_*``).

Which command is used at step k (docs/TCU_CONTRACT.md):

* ``tcu`` is in the run's roster (START tick): the actuator waits for ActuatorCommand(k) (run_id
  and step of the run), which makes the run deterministic;
* ``tcu_node`` set (a TCU written the ordinary ROS 2 way, ``dct-sim run --tcu-style ros``): at
  every multiple of ``tcu_period_s`` from one period on (exchange step k = n m, m the period in
  steps, n >= 1) it waits for that node's command stamped t_k, then holds it until the next one;
  before the first, both solenoids are off. Commands of any other node (another gid on the
  topic, named through the ROS graph) are counted and ignored, with a warning naming it; so are
  the named node's commands stamped off the period's grid;
* otherwise (a free-running TCU, or none): the latest valid command received with ``run_id`` 0
  and stamps that never go back; with none ever received both solenoids stay off.
"""
from __future__ import annotations

import math
import time

from dct_sim.nodes.common import MATCH_TIMEOUT_S, LockstepNode, run_main
from dct_sim.ros_params import NODE_SECTIONS

_NO_COMMAND = (0, 0, False, False, math.nan)


class ActuatorNode(LockstepNode):
    role = "actuator"

    def __init__(self):
        super().__init__("actuator", NODE_SECTIONS["actuator"],
                         extra_params=("tcu_node", "tcu_period_s"))
        from dct_sim.nodes.common import ros_tcu_parameters
        self.tcu_node, self.tcu_period_s = ros_tcu_parameters(self)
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
        self._cmd_sub = self.add_input(TCU_COMMAND, ActuatorCommand)
        self._cmd_nodes = self.P.PublisherNodes(self, TCU_COMMAND) if self.tcu_node else None
        self.gate_m = 0                          # ROS-style TCU: the period in steps (run)
        self._gated: dict[int, tuple] = {}       # gate step -> the named node's command for it
        self._unknown: list = []                 # (gid, fields) whose node the graph hides yet
        self._wait_since: float | None = None
        self._off_grid = ""                      # the named node's last command off the grid
        self._looked_up = 0.0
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
        if self.tcu_node:                       # a ROS-style TCU: nothing held across runs
            self._gated, self._unknown, self._wait_since, self._off_grid = {}, [], None, ""

    # -- a TCU written the ordinary ROS 2 way (module doc) ----------------------------------
    def begin_run(self) -> None:
        if self.tcu_node:
            self.gate_m = self.P.gate_every(self.tcu_period_s, self.h) or 0
            if not self.gate_m:
                self.gate_m = max(1, round(self.tcu_period_s / self.h))
                self.get_logger().error(
                    f"tcu_period_s {self.tcu_period_s:g} is not a multiple of the run's exchange "
                    f"step {self.h:g} s: waiting for {self.tcu_node} every {self.gate_m} steps")

    def _await_readers(self, spec, timeout_s: float = MATCH_TIMEOUT_S) -> None:
        super()._await_readers(spec, timeout_s)
        if not self.tcu_node:
            return
        deadline = time.monotonic() + timeout_s       # its first command must not be lost
        while not (self.P.endpoints_of(self, self._cmd_topic, self.tcu_node, True)
                   and self._cmd_sub.get_publisher_count() >= 1):
            if time.monotonic() > deadline:
                self.get_logger().warning(
                    f"TCU node {self.tcu_node}: no publisher of {self._cmd_topic} matched after "
                    f"{timeout_s:g} s; starting anyway")
                return
            time.sleep(0.005)

    def inputs_for(self, spec) -> tuple[str, ...]:
        if self.tcu_node:
            return (self._plant_topic,)          # the command: only at gates (``ready``)
        return super().inputs_for(spec)

    def _on_raw(self, topic: str, data, info=None) -> None:
        if self._cmd_nodes is not None and topic == self._cmd_topic:
            fields = self._decoded(topic, data)
            if fields is not None:
                self._ros_command(self.P.endpoint_gid(info), fields, self.P.guid_prefix(info))
            return
        super()._on_raw(topic, data, info)

    def _ros_command(self, gid: bytes, fields: tuple, prefix: bytes = b"",
                     compute: bool = True) -> None:
        who = self._cmd_nodes.node_of(gid)
        if who is None:                          # the graph does not show it yet: look again
            if len(self._unknown) < 64:
                self._unknown.append((gid, fields, prefix))
            return
        if who != self.tcu_node:
            self.foreign_message(self._cmd_topic, prefix, f"node {who}")
            return
        if not self.running or not self.gate_m:
            return                               # between runs (its timer may still fire)
        stamp = fields[0]
        step = round(stamp * 1e-9 / self.h)
        if abs(stamp - step * self.h * 1e9) > self.h * 0.5e9 or step % self.gate_m or step <= 0:
            self._off_grid = (f"its command stamped {stamp * 1e-9:.9g} s is not on the "
                              f"{self.tcu_period_s:g} s grid of sim time")
            self.reject(self._cmd_topic, self._off_grid)
            return
        if step < self.k:
            return                               # a gate already passed (a repeat)
        held = self._gated.get(step)
        if held is not None:
            if not all(a == b or (a != a and b != b) for a, b in zip(held[3:], fields[3:])):
                self.reject(self._cmd_topic, f"a second, different command for t = "
                            f"{stamp * 1e-9:.9g} s")
            return
        if len(self._gated) < 64:
            self._gated[step] = fields
        if step == self.k and compute:
            self._maybe_compute()

    def _is_gate(self, k: int) -> bool:
        return self.gate_m > 0 and k > 0 and k % self.gate_m == 0

    def ready(self) -> bool:
        if not self.tcu_node or not self._is_gate(self.k):
            return True
        cmd = self._gated.pop(self.k, None)
        if cmd is None:
            if self._wait_since is None:
                self._wait_since = time.monotonic()
            self._look_again(compute=False)
            cmd = self._gated.pop(self.k, None)
            if cmd is None:
                return False
        self.latest_command, self._wait_since = cmd, None
        return True

    def _look_again(self, compute: bool = True) -> None:
        """Commands whose node the graph did not show yet: look them up again (throttled)."""
        now = time.monotonic()
        if self._unknown and now - self._looked_up > 0.05:
            self._looked_up = now
            pending, self._unknown = self._unknown, []
            for gid, fields, prefix in pending:
                self._ros_command(gid, fields, prefix, compute)

    def _hot_ok(self) -> bool:
        if self._unknown and self.running:       # every turn of the spin loop (<= 0.2 s)
            self._look_again()
        return super()._hot_ok()

    def waiting_for_tcu(self) -> str:
        """What the heartbeat says while the run waits here for the ROS-style TCU."""
        if not (self.running and self.tcu_node and self._is_gate(self.k)
                and self.completed == self.k - 1 and self._plant_topic in self.flow.have):
            return ""
        return (f"waiting for {self.tcu_node}'s command stamped {self.k * self.h:.9g} s"
                + (f" ({self._off_grid})" if self._off_grid else ""))

    def fill_ack(self, msg) -> None:
        if msg.kind == self.P.HEARTBEAT:
            msg.note = "; ".join(n for n in (self.waiting_for_tcu(), msg.note) if n)

    def reader_renewed(self, old, new) -> None:
        if old is self._cmd_sub:
            self._cmd_sub = new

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
