"""A lockstep TCU in plain rclpy (docs/TCU_CONTRACT.md): engage from t = 0, release 20 ms after
lockup. Run it, then `dct-sim run --tcu external` (same ROS_DOMAIN_ID)."""
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy, HistoryPolicy
from dct_interfaces.msg import ActuatorCommand, LockstepAck, PlantState

QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
RELEASE_AFTER_LOCKUP_NS = 20_000_000


class LockstepTcu(Node):
    def __init__(self):
        super().__init__("my_tcu")
        self.cmd_pub = self.create_publisher(ActuatorCommand, "/dct/tcu/command", QOS)
        self.ack_pub = self.create_publisher(LockstepAck, "/dct/lockstep/ack", QOS)
        self.create_subscription(PlantState, "/dct/plant/state", self.on_state, QOS)
        # the heartbeat runs on wall time: a sim-time timer never fires while nothing runs
        self.create_timer(0.2, self.heartbeat, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.run_id, self.steps_done, self.lockup_ns = 0, 0, None

    def heartbeat(self):
        kind = LockstepAck.KIND_HEARTBEAT if self.run_id else LockstepAck.KIND_JOIN
        self.ack_pub.publish(LockstepAck(participant="tcu", kind=kind, lockstep=True,
                                         run_id=self.run_id, step=self.steps_done))

    def on_state(self, ps):
        if ps.run_id != self.run_id:                      # a new run: a fresh controller
            self.run_id, self.steps_done, self.lockup_ns = ps.run_id, 0, None
        t_ns = ps.header.stamp.sec * 1_000_000_000 + ps.header.stamp.nanosec
        if ps.locked and self.lockup_ns is None:
            self.lockup_ns = t_ns
        engage = self.lockup_ns is None or t_ns < self.lockup_ns + RELEASE_AFTER_LOCKUP_NS
        cmd = ActuatorCommand(run_id=ps.run_id, step=ps.step, target_gear=4,
                              engage_solenoid_on=engage, release_solenoid_on=False,
                              supply_pressure_pa=float("nan"))
        cmd.header.stamp = ps.header.stamp                # t_k of the step answered
        cmd.shift_direction = ActuatorCommand.SHIFT_ENGAGE if engage else ActuatorCommand.SHIFT_NONE
        self.cmd_pub.publish(cmd)                         # a re-sent PlantState: answer again
        self.steps_done = max(self.steps_done, ps.step + 1)
        if ps.final:                                      # the last step: acknowledge it
            self.ack_pub.publish(LockstepAck(participant="tcu", kind=LockstepAck.KIND_ACK,
                                             lockstep=True, run_id=ps.run_id, step=ps.step))
            self.run_id = 0


def main():
    rclpy.init()
    node = LockstepTcu()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
