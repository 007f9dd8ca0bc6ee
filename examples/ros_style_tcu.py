"""A TCU written the ordinary ROS 2 way (docs/TCU_CONTRACT.md, "the ordinary ROS 2 way"): a 10 ms
timer on simulated time, a subscription that keeps the latest PlantState and a publisher of
commands stamped with the current sim time. No JOIN, no heartbeat, no run ids. Start it, then
`dct-sim run --tcu external --tcu-style ros` (same ROS_DOMAIN_ID): the run waits for its
command at every 10 ms of sim time. Engages at once, releases 20 ms after lockup."""
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from dct_interfaces.msg import ActuatorCommand, PlantState

PERIOD_S = 0.01
RELEASE_AFTER_LOCKUP_S = 0.02


class RosStyleTcu(Node):
    def __init__(self):
        super().__init__("tcu", parameter_overrides=[Parameter("use_sim_time", value=True)])
        self.cmd_pub = self.create_publisher(ActuatorCommand, "/dct/tcu/command", 10)
        self.create_subscription(PlantState, "/dct/plant/state", self.on_state, 10)
        self.create_timer(PERIOD_S, self.control)         # on sim time (use_sim_time)
        self.latest, self.lockup_s, self.last_s = None, None, -1.0

    def on_state(self, msg):
        self.latest = msg

    def control(self):
        now = self.get_clock().now()
        t = now.nanoseconds * 1e-9
        if t < self.last_s:                               # sim time went back: a new run
            self.lockup_s = None
        self.last_s = t
        ps = self.latest
        if ps is None:
            return
        if ps.locked and self.lockup_s is None:
            self.lockup_s = t
        engage = self.lockup_s is None or t < self.lockup_s + RELEASE_AFTER_LOCKUP_S
        cmd = ActuatorCommand(step=ps.step, target_gear=4,  # step: of the state it used
                              engage_solenoid_on=engage, release_solenoid_on=False,
                              supply_pressure_pa=float("nan"))
        cmd.shift_direction = ActuatorCommand.SHIFT_ENGAGE if engage else ActuatorCommand.SHIFT_NONE
        cmd.header.stamp = now.to_msg()                   # the sim time it is for
        self.cmd_pub.publish(cmd)


def main():
    rclpy.init()
    node = RosStyleTcu()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
