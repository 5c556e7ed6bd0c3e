"""A deliberately faulty governor for the conformance check tests (plain rclpy)."""

import signal
import sys

import rclpy
from rclpy.node import Node
from std_msgs.msg import Float64


class Faulty(Node):
    def __init__(self, fault):
        super().__init__('faulty_governor')
        self.fault = fault
        self.k = 0
        self.pub = self.create_publisher(Float64, 'governor/gv_setpoint', 1000)
        self.create_subscription(Float64, 'fcr/frequency', self.on_frequency, 1000)

    def on_frequency(self, msg):
        self.k += 1
        value = 0.6 - (msg.data - 50.0)  # right sign
        if self.fault == 'nan' and self.k == 50:
            value = float('nan')
        if self.fault == 'range':
            value = 1.5
        if self.fault == 'sign':
            value = 0.6 + (msg.data - 50.0)
        if self.fault == 'offset':
            value += 0.05  # 0.05 pu above the operating point (Y0 0.6) all along
        if self.fault == 'local':
            value = 0.6  # local mode: the load setpoint, whatever the frequency
        if self.fault == 'saturate':
            value = min(value, 0.75)  # a limit of its own: reached at 49.85 Hz
        self.pub.publish(Float64(data=value))
        if self.fault == 'double':
            self.pub.publish(Float64(data=value))
        if self.fault == 'extra_nan' and self.k == 501:
            self.pub.publish(Float64(data=float('nan')))  # one more, at tick 500


def main():
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    node = Faulty(sys.argv[1])
    from rclpy.experimental import EventsExecutor
    ex = EventsExecutor()
    ex.add_node(node)
    while rclpy.ok() and not stop:
        ex.spin_once(timeout_sec=0.1)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
