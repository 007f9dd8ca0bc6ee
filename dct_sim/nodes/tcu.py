"""`tcu` node: the reference shift controller (``dct_sim.physics.tcu``).

Lockstep (default): for every PlantState(k) it publishes ActuatorCommand(k): energise the engage
solenoid from ``scenario.shift_command_time_s``, de-energise ``scenario.release_after_lockup_s``
after lockup. ``-p lockstep:=false``: free-running, as a real controller: it joins with
``lockstep`` false (the run never waits for it) and publishes a command every ``1/rate_hz`` s of
wall time from the latest PlantState it holds, with ``run_id`` 0, its own ``step`` counter and
the stamp of that PlantState (docs/TCU_CONTRACT.md). It uses only the topics of the contract, so
any controller that follows it can replace this node.
"""
from __future__ import annotations

import time

from dct_sim.nodes import announce
from dct_sim.nodes.common import LockstepNode, run_main
from dct_sim.ros_params import NODE_SECTIONS


class TcuNode(LockstepNode):
    role = "tcu"

    def __init__(self):
        super().__init__("tcu", NODE_SECTIONS["tcu"], extra_params=("lockstep", "rate_hz"))
        from dct_interfaces.msg import ActuatorCommand, PlantState
        from dct_sim.physics.tcu import ReferenceTcu, TcuInputs, tcu_params
        from dct_sim.ros_params import node_parameter
        from dct_sim.topics import PLANT_STATE, TCU_COMMAND, qos_for
        from dct_sim.nodes.wire import codec
        self.lockstep = node_parameter(self, "lockstep", True, "true or false",
                                       description="false: free-running at rate_hz (HIL)")
        self.rate_hz = node_parameter(self, "rate_hz", 1000.0, "a rate in Hz in (0, 100000]",
                                      lambda v: 0 < v <= 1e5,
                                      description="command rate when free-running")
        self._ack_msg.lockstep = self.lockstep
        self.model = ReferenceTcu(tcu_params(self.config))
        self._tcu_inputs = TcuInputs
        self._plant_topic = PLANT_STATE
        ps = codec(PlantState)
        self._ps_codec = ps
        self._ps = (ps.index("locked"), ps.index("final"))
        self._send = self.add_output(ActuatorCommand, TCU_COMMAND)
        self._codec = codec(ActuatorCommand)
        if self.lockstep:
            self.add_input(PLANT_STATE, PlantState)
        else:
            self.create_subscription(PlantState, PLANT_STATE, self._on_latest,
                                     qos_for(PLANT_STATE), raw=True)
        self._latest = None
        self._plant_from: bytes | None = None     # free-running: the run's plant (its START)
        self.reset()

    def reset(self) -> None:
        self.state = self.model.initial()
        self._cmd = None

    def _command(self, t_s: float, locked: bool):
        if self.physics or self._cmd is None:
            self.state, self._cmd = self.model.step(self.state, self._tcu_inputs(t_s, locked),
                                                    self.h)
        c = self._cmd
        return (c.shift_direction, c.target_gear, c.engage_solenoid_on, c.release_solenoid_on,
                c.supply_pressure_pa)

    def compute(self, k: int, inputs: dict) -> bool:
        ps = inputs[self._plant_topic][0]
        i_locked, i_final = self._ps
        self._send(self._codec.encode(int(round(k * self.h * 1e9)), self.run_id, k,
                                      self._command(self.t_k, ps[i_locked])))
        self.completed = k
        return ps[i_final]

    # -- free-running ------------------------------------------------------------------------
    def free_run_started(self, run_id: int, ids: dict) -> None:
        """START names us free-running: PlantState is taken from the roster's plant only."""
        if "plant" in ids:
            self._plant_from = ids["plant"][0]

    def _on_latest(self, data, info=None) -> None:
        prefix = self.P.guid_prefix(info)
        if self._plant_from is not None and prefix != self._plant_from:
            self.foreign_message(self._plant_topic, prefix)   # not the run's plant
            return
        try:
            fields = self._ps_codec.decode_fixed(data)
        except ValueError as err:
            self.reject(self._plant_topic, f"malformed message ({err})")
            return
        old = self._latest
        if old is not None and fields[1] == old[1] and fields[0] < old[0]:
            return                                      # an older state of the same run
        self._latest = fields

    def spin(self) -> int:
        if self.lockstep:
            return super().spin()
        from dct_sim.nodes.common import Spinner
        spinner = Spinner(self)
        period = 1.0 / self.rate_hz
        step, run, next_t = 0, None, time.monotonic()
        self._beat()
        self._heartbeat.start()
        announce.ready(self, "tcu", f"PlantState (free-running at {self.rate_hz:g} Hz)")
        try:
            while True:
                now = time.monotonic()
                spinner.spin_once(max(0.0, next_t - now))
                if time.monotonic() < next_t:
                    continue
                next_t += period
                if next_t < time.monotonic():           # fell behind: skip, do not burst
                    next_t = time.monotonic() + period
                ps = self._latest
                if ps is None:
                    continue
                stamp, r = ps[0], ps[1]
                if r != run:                             # a new run: a fresh controller
                    run, step = r, 0
                    self.reset()
                    self.get_logger().info(f"run {r} started: a command every {period:g} s of "
                                           "wall time from its latest PlantState")
                self.h = period
                i_locked, _ = self._ps
                self._send(self._codec.encode(stamp, 0, step,
                                              self._command(stamp * 1e-9, ps[i_locked])))
                step += 1
        finally:
            self._heartbeat.stop()
            self.leave()
            spinner.destroy()


def main(argv=None) -> None:
    run_main(TcuNode, argv)


if __name__ == "__main__":
    main()
