"""
Short demo of the package: the simulated motor and the position controller, moving to targets.

    scripts/run                        # sets up what is missing, then runs this
    ros2 run piezo_motor_ros demo [--targets 0.02 -0.01 1e-4] [--timeout 30]

It starts ``sim_node`` (the motor, real time) and ``controller_node`` in one process, sends
each target on ``target`` once the controller has settled (or given up on) the previous one,
and prints what the controller reports on ``/controller_node/status``. Ctrl-C stops it.

Bad input ends it with exit status 2 before anything moves, naming the argument, its value
and the allowed range: a ``--timeout`` that is not finite and > 0, and a target that is not
finite or lies outside the soft limits of ``controller_node`` (``soft_limit_lower``,
``soft_limit_upper``: ±2π rad unless ``--ros-args`` set them). A target the controller
rejects while running (its soft limits changed with ``ros2 param set``, say) counts as a
failed move at once, with the controller's reason. The exit status is 0 when every move
settled, 1 otherwise, 130 when interrupted.
"""

import argparse
import collections
import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticStatus
from piezo_motor_ros.controller import TargetError
from piezo_motor_ros.controller_node import ControllerNode
from piezo_motor_ros.sim_node import SimNode
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from std_msgs.msg import Float64

DEFAULT_TARGETS = (0.1, -0.05, 1e-4, 0.0)
FINAL_STATES = ('settled', 'stalled', 'error')
#: What controller_node's status message says after ``<state>: `` when it refuses a target
#: from the ``target`` topic (``rejected joint_command: ...`` comes from another source).
REJECTED_NOTE = 'rejected target: '

#: Outcome of one move: ``state`` is a final state, ``'rejected'`` or ``'timeout'``;
#: ``reason`` is the controller's reason for a rejection ('' otherwise).
MoveResult = collections.namedtuple(
    'MoveResult', 'target state position error steps elapsed reason', defaults=('',))


def check_timeout(value):
    """
    Validate the wall-clock limit per move.

    Parameters
    ----------
    value : float
        The limit [s].

    Returns
    -------
    float
        The limit.

    Raises
    ------
    ValueError
        If it is not finite and > 0, naming the value and the allowed range.

    """
    value = float(value)
    # nan would never time out and a limit <= 0 would give up before the first report
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f'--timeout = {value!r} s: must be finite and > 0')
    return value


class DemoNode(Node):
    """
    Sends the targets one after another and prints the controller's reports.

    Parameters
    ----------
    targets : sequence of float
        Joint angles [rad].
    timeout : float
        Wall-clock limit per move [s], finite and > 0.
    **kwargs
        Forwarded to :class:`rclpy.node.Node`.

    Attributes
    ----------
    done : bool
        True once every target has an outcome.
    results : list of MoveResult
        One per target sent, in order.

    Raises
    ------
    ValueError
        If ``timeout`` is not finite and > 0.

    """

    def __init__(self, targets, timeout, **kwargs):
        timeout = check_timeout(timeout)
        super().__init__('demo', **kwargs)
        self._targets = list(targets)
        self._timeout = timeout
        self._pub = self.create_publisher(Float64, 'target', 10)
        self.create_subscription(DiagnosticStatus, 'controller_node/status', self._on_status, 10)
        self._status = {}
        self._rejection = None  # the controller's reason, once it refused the current target
        self._current = None
        self._sent_at = None
        self._last_print = 0.0
        self.done = False
        self.results = []
        self.create_timer(0.05, self._tick)

    def _on_status(self, msg):
        self._status = {kv.key: kv.value for kv in msg.values}
        # A refused target leaves the controller on its previous target, so the status never
        # names ours: only the note in the message says it was refused. Only the current
        # target is pending (each is sent once, after the previous one's outcome), so a
        # rejection that arrives now is its rejection.
        note = msg.message.partition(': ')[2]
        if self._current is not None and note.startswith(REJECTED_NOTE):
            self._rejection = note[len(REJECTED_NOTE):]

    def _send_next(self):
        if not self._targets:
            self.done = True
            return
        self._current = self._targets.pop(0)
        self._status = {}
        self._rejection = None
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
        if self._rejection is not None:
            # the controller will never move to it: waiting for the timeout would only delay
            # the failure
            print(f'   rejected by controller_node: {self._rejection}', flush=True)
            self.results.append(MoveResult(self._current, 'rejected', float('nan'),
                                           float('nan'), '?', elapsed, self._rejection))
            self._send_next()
        elif same_target and state in FINAL_STATES:
            result = MoveResult(self._current, state, float(s.get('position', 'nan')),
                                float(s.get('error', 'nan')), s.get('steps_commanded', '?'),
                                elapsed)
            self.results.append(result)
            print(f'   {state} at {result.position:+.7f} rad (error {result.error:+.2e} rad) '
                  f'after {elapsed:.1f} s wall, {result.steps} steps', flush=True)
            self._send_next()
        elif elapsed > self._timeout:
            print(f'   gave up after {elapsed:.0f} s in state {state}', flush=True)
            self.results.append(MoveResult(self._current, 'timeout', float('nan'),
                                           float('nan'), '?', elapsed))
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
        0 when every move settled, 1 otherwise (a move timed out, stalled, ended in error or
        was rejected), 130 when interrupted.

    Raises
    ------
    SystemExit
        Status 2 (from the parser) on a bad argument: a ``--timeout`` that is not finite and
        > 0, or a target that is not finite or outside controller_node's soft limits.

    """
    argv = list(sys.argv if args is None else args)
    parser = argparse.ArgumentParser(prog='demo', description=__doc__.split('\n\n')[0])
    parser.add_argument('--targets', type=float, nargs='+', default=list(DEFAULT_TARGETS),
                        help='joint angles to move to, in order [rad]; each finite and within '
                        "controller_node's soft limits (soft_limit_lower, soft_limit_upper: "
                        '+-2 pi rad unless --ros-args set them)')
    parser.add_argument('--timeout', type=float, default=30.0,
                        help='wall-clock limit per move [s], finite and > 0 (default 30)')
    opts = parser.parse_args(remove_ros_args(args=argv)[1:])
    try:
        check_timeout(opts.timeout)
    except ValueError as err:
        parser.error(str(err))
    for target in opts.targets:
        if not math.isfinite(target):
            parser.error(f'--targets: target {target!r} rad is not finite: must be a finite '
                         'joint angle within the soft limits of controller_node')
    rclpy.init(args=argv)
    nodes = []
    ok = False
    status = 1
    try:
        controller = ControllerNode()
        nodes.append(controller)
        # The soft limits are controller_node's parameters, so --ros-args (a params file,
        # -p soft_limit_upper:=...) may change them: ask the node's own check before anything
        # moves, instead of waiting out --timeout for a rejection (exit 2 from the parser,
        # the nodes are destroyed on the way out).
        for target in opts.targets:
            try:
                controller.controller.check_target(target)
            except TargetError as err:
                parser.error(f'--targets: {err}')
        nodes.append(SimNode())
        nodes.append(DemoNode(opts.targets, opts.timeout))
        print('demo: sim_node (the motor, real time) and controller_node are up; moving to '
              + ', '.join(f'{t:+g}' for t in opts.targets) + ' rad', flush=True)
        executor = SingleThreadedExecutor()
        for node in nodes:
            executor.add_node(node)
        demo = nodes[-1]
        while rclpy.ok() and not demo.done:
            executor.spin_once(timeout_sec=0.1)
        if not demo.done:
            # rclpy's SIGINT handler shut the context down: the loop ended on rclpy.ok()
            raise ExternalShutdownException()
        ok = bool(demo.results) and all(r.state == 'settled' for r in demo.results)
        print('demo: done: ' + ('every move settled' if ok else 'not every move settled'))
        status = 0 if ok else 1
    except (KeyboardInterrupt, ExternalShutdownException):
        print('\ndemo: interrupted')
        # the shell's convention for a program stopped by SIGINT
        status = 130
    except Exception:
        # Ctrl-C shuts the context down under a callback or a node's start-up, which then
        # fails on it (RCLError: the publisher's context is invalid): that is the interruption
        if rclpy.ok():
            raise
        print('\ndemo: interrupted')
        status = 130
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
