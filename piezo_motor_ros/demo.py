"""
Short demo of the package: the simulated motor and the position controller, moving to targets.

    scripts/run                        # sets up what is missing, then runs this
    ros2 run piezo_motor_ros demo [--targets 0.02 -0.01 1e-4] [--timeout 30]

It starts ``sim_node`` (the motor, real time) and ``controller_node`` in one process, sends
each target on ``target`` once the controller has settled (or given up on) the previous one,
and prints what the controller reports on ``/controller_node/status``. Ctrl-C stops it.
"""

import argparse
import sys
import time

from diagnostic_msgs.msg import DiagnosticStatus
from piezo_motor_ros.controller_node import ControllerNode
from piezo_motor_ros.sim_node import SimNode
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from std_msgs.msg import Float64

DEFAULT_TARGETS = (0.1, -0.05, 1e-4, 0.0)
FINAL_STATES = ('settled', 'stalled', 'error')


class DemoNode(Node):
    """
    Sends the targets one after another and prints the controller's reports.

    Parameters
    ----------
    targets : sequence of float
        Joint angles [rad].
    timeout : float
        Wall-clock limit per move [s].
    **kwargs
        Forwarded to :class:`rclpy.node.Node`.

    """

    def __init__(self, targets, timeout, **kwargs):
        super().__init__('demo', **kwargs)
        self._targets = list(targets)
        self._timeout = timeout
        self._pub = self.create_publisher(Float64, 'target', 10)
        self.create_subscription(DiagnosticStatus, 'controller_node/status', self._on_status, 10)
        self._status = {}
        self._current = None
        self._sent_at = None
        self._last_print = 0.0
        self.done = False
        self.results = []
        self.create_timer(0.05, self._tick)

    def _on_status(self, msg):
        self._status = {kv.key: kv.value for kv in msg.values}

    def _send_next(self):
        if not self._targets:
            self.done = True
            return
        self._current = self._targets.pop(0)
        self._status = {}
        self._sent_at = time.monotonic()
        self._pub.publish(Float64(data=float(self._current)))
        print(f'-> target {self._current:+.6f} rad', flush=True)

    def _tick(self):
        if self.done:
            return
        if self._current is None:
            # wait until the controller listens before the first target
            if self._pub.get_subscription_count() > 0 and self._status:
                self._send_next()
            return
        s = self._status
        elapsed = time.monotonic() - self._sent_at
        try:
            same_target = abs(float(s.get('target', 'nan')) - self._current) < 1e-12
        except ValueError:
            same_target = False
        state = s.get('state', '?') if same_target else 'waiting'
        if time.monotonic() - self._last_print > 1.0 and same_target:
            self._last_print = time.monotonic()
            print(f'   {state:9s} position {float(s.get("position", "nan")):+.6f} rad, '
                  f'error {float(s.get("error", "nan")):+.2e} rad, '
                  f'steps {s.get("steps_commanded", "?")}', flush=True)
        if same_target and state in FINAL_STATES:
            result = (self._current, state, float(s.get('position', 'nan')),
                      float(s.get('error', 'nan')), s.get('steps_commanded', '?'), elapsed)
            self.results.append(result)
            print(f'   {state} at {result[2]:+.7f} rad (error {result[3]:+.2e} rad) after '
                  f'{elapsed:.1f} s wall, {result[4]} steps', flush=True)
            self._send_next()
        elif elapsed > self._timeout:
            print(f'   gave up after {elapsed:.0f} s in state {state}', flush=True)
            self.results.append((self._current, 'timeout', float('nan'), float('nan'), '?',
                                 elapsed))
            self._send_next()


def main(args=None):
    """
    Run the demo until the targets are done or Ctrl-C.

    Parameters
    ----------
    args : list of str, optional
        Command line (default ``sys.argv``).

    Returns
    -------
    int
        0 when every move settled, 1 otherwise, 130 when interrupted.

    """
    argv = list(sys.argv if args is None else args)
    parser = argparse.ArgumentParser(prog='demo', description=__doc__.split('\n\n')[0])
    parser.add_argument('--targets', type=float, nargs='+', default=list(DEFAULT_TARGETS),
                        help='joint angles to move to, in order [rad]')
    parser.add_argument('--timeout', type=float, default=30.0,
                        help='wall-clock limit per move [s]')
    opts = parser.parse_args(remove_ros_args(args=argv)[1:])
    rclpy.init(args=argv)
    nodes = []
    ok = False
    status = 1
    try:
        nodes = [SimNode(), ControllerNode(), DemoNode(opts.targets, opts.timeout)]
        print('demo: sim_node (the motor, real time) and controller_node are up; moving to '
              + ', '.join(f'{t:+g}' for t in opts.targets) + ' rad', flush=True)
        executor = SingleThreadedExecutor()
        for node in nodes:
            executor.add_node(node)
        demo = nodes[-1]
        while rclpy.ok() and not demo.done:
            executor.spin_once(timeout_sec=0.1)
        ok = bool(demo.results) and all(r[1] == 'settled' for r in demo.results)
        print('demo: done: ' + ('every move settled' if ok else 'not every move settled'))
        status = 0 if ok else 1
    except (KeyboardInterrupt, ExternalShutdownException):
        print('\ndemo: interrupted')
        # the shell's convention for a program stopped by SIGINT
        status = 130
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
