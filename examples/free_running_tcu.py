"""A free-running TCU in plain rclpy (docs/TCU_CONTRACT.md): it runs on its own wall clock at
1 kHz, as a real controller, from the latest PlantState it holds. Run it, then
`dct-sim run --tcu external --realtime` (same ROS_DOMAIN_ID)."""
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy, HistoryPolicy
from dct_interfaces.msg import ActuatorCommand, LockstepAck, PlantState

QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
PERIOD_S = 0.001
RELEASE_AFTER_LOCKUP_NS = 20_000_000


class FreeRunningTcu(Node):
    def __init__(self):
        super().__init__("my_free_tcu")
        self.cmd_pub = self.create_publisher(ActuatorCommand, "/dct/tcu/command", QOS)
        self.ack_pub = self.create_publisher(LockstepAck, "/dct/lockstep/ack", QOS)
        self.create_subscription(PlantState, "/dct/plant/state", self.on_state, QOS)
        wall = Clock(clock_type=ClockType.STEADY_TIME)    # never sim time: it must tick on its own
        self.create_timer(0.2, self.join, clock=wall)
        self.create_timer(PERIOD_S, self.control, clock=wall)
        self.latest, self.run_id, self.lockup_ns, self.count = None, 0, None, 0

    def join(self):                                       # lockstep false: never waited for
        self.ack_pub.publish(LockstepAck(participant="tcu", kind=LockstepAck.KIND_JOIN,
                                         lockstep=False))

    def on_state(self, ps):
        self.latest = ps

    def control(self):
        ps = self.latest
        if ps is None:
            return
        if ps.run_id != self.run_id:                      # a new run: a fresh controller
            self.run_id, self.lockup_ns = ps.run_id, None
        t_ns = ps.header.stamp.sec * 1_000_000_000 + ps.header.stamp.nanosec
        if ps.locked and self.lockup_ns is None:
            self.lockup_ns = t_ns
        engage = self.lockup_ns is None or t_ns < self.lockup_ns + RELEASE_AFTER_LOCKUP_NS
        cmd = ActuatorCommand(run_id=0, step=self.count, target_gear=4,   # run_id 0: free-running
                              engage_solenoid_on=engage, release_solenoid_on=False,
                              supply_pressure_pa=float("nan"))
        cmd.header.stamp = ps.header.stamp                # sim time it was computed from
        cmd.shift_direction = ActuatorCommand.SHIFT_ENGAGE if engage else ActuatorCommand.SHIFT_NONE
        self.cmd_pub.publish(cmd)
        self.count += 1


def main():
    rclpy.init()
    node = FreeRunningTcu()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
