r"""
ROS 2 node that positions the stick-slip motor by counting steps.

Usage (relative names, so ``--ros-args -r __ns:=/axis1`` moves everything)::

    ros2 run piezo_motor_ros controller_node --ros-args --params-file config/motor.yaml
    ros2 topic pub --once target std_msgs/msg/Float64 "{data: 0.1}"
    ros2 topic pub --once joint_command sensor_msgs/msg/JointState \
        "{name: [piezo_rotor], position: [-0.05]}"
    ros2 topic echo /controller_node/status
    ros2 service call /controller_node/stop std_srvs/srv/Trigger
    ros2 param set /controller_node tolerance 1.0e-6

Interfaces
----------
Subscribes ``target`` (std_msgs/Float64, joint angle [rad]), ``joint_command``
(sensor_msgs/JointState, the position of ``joint_name``) and ``joint_states``
(sensor_msgs/JointState, sensor-data QoS; the header stamp is the plant's time).
Publishes ``drive`` (std_msgs/Float64MultiArray ``[amplitude_V, frequency_Hz, duty, direction,
cycles]``, the sim node's command), ``~/status`` (diagnostic_msgs/DiagnosticStatus, on every
change of state and at ``status_rate``) and ``/diagnostics`` (diagnostic_msgs/DiagnosticArray,
1 Hz and on every change of state). Service ``~/stop`` (std_srvs/Trigger): 0 V at once (at the
end of the running sawtooth period), answered when the rotor is at rest with where it stopped
(or after ``feedback_timeout`` with the last position; ``success: false`` when a new target
arrived meanwhile). After a stall the same target is refused (logged at most every 5 s) until
``~/stop`` or another target: a streamed goal does not re-arm a stalled move. Changing
``coarse_frequency`` or ``coarse_duty`` re-simulates the model-based step guess and forgets
the learned steps; that takes ~0.1 s at 1 kHz and ~0.4 s at 1 Hz (~0.7 s for the first table
in a process), during which the node reads no feedback (the watchdog does not count that time).

Every parameter is validated at start-up as ``ros2 param set`` validates it: a bad value ends
the node with exit status 1 and ``bad start-up parameters: ...`` naming it, its value and the
allowed range; a bad ``ros2 param set`` (wrong type included) fails with that reason, also
logged as a warning. A start-up parameter that neither this node nor ``sim_node`` declares (a
typo such as ``tolerence``) is named in a warning with the closest valid name, and in the
status (``ignored_start_up_parameters``); rclpy alone would ignore it. Besides the ranges, the
amplitudes must not exceed the model's ``max_voltage``, and the step table of the coarse drive
must say it steps both ways (:func:`piezo_motor_ros.controller.check_drive`). Soft limits set
during a move that exclude its target stop it (state error). joint_states whose stamps jump
back by more than 0.1 s (sim_node restarted in sim time) stop a running move or hold (state
error) and start a new time base; the next target works as usual.

The status is a DiagnosticStatus because it is the standard key-value status message:
``level`` says OK (idle, moving, settling, settled), WARN (stalled) or ERROR (error); the keys
are ``state``, ``target``, ``position``, ``error``, ``progress`` [rad], ``steps_commanded``,
``bursts``, ``dc_level`` [V], ``step_forward``, ``step_backward`` [rad/cycle], ``elapsed``,
``stamp`` [s], ``tolerance`` [rad], ``ignored_start_up_parameters`` (see above); the same
message goes into ``/diagnostics`` so
rqt_runtime_monitor and diagnostic aggregators show it without a custom type.

The algorithm is :class:`piezo_motor_ros.controller.StepController`; this node only moves
messages and parameters in and out, and watches that feedback keeps coming (steady clock:
a driver that stops publishing, or stops advancing its stamps, for ``feedback_timeout`` stops
the drive and reports error).
"""

import argparse
import math
import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from piezo_motor_ros import controller as ctl
from piezo_motor_ros.node_params import CONTROLLER_NODE_FLOATS, NODE_PARAMETERS
from piezo_motor_ros.params import MotorParams, PARAMETER_SPECS, ParameterError
from piezo_motor_ros.ros_parameters import (declare, restore_types, to_declared_types,
                                            unknown_overrides)
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
import rclpy
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

_LEVELS = {
    ctl.IDLE: DiagnosticStatus.OK, ctl.MOVING: DiagnosticStatus.OK,
    ctl.SETTLING: DiagnosticStatus.OK, ctl.SETTLED: DiagnosticStatus.OK,
    ctl.STALLED: DiagnosticStatus.WARN, ctl.ERROR: DiagnosticStatus.ERROR,
}

# Node settings that are not controller settings: name -> (default, unit, description, min, max).
_NODE_FLOATS = CONTROLLER_NODE_FLOATS
NODE_PARAMETER_NAMES = (*_NODE_FLOATS, 'joint_name')
_WATCHDOG_PERIOD = 0.05
_DIAGNOSTICS_PERIOD = 1.0
# Joint samples arrive in batches from drivers that step their model in a timer: deep enough to
# take a whole batch, best effort to match any publisher (REP 2003 sensor data).
_FEEDBACK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                           reliability=ReliabilityPolicy.BEST_EFFORT)


def _check_node_parameter(name, value):
    """
    Validate one node-only parameter (start-up and ``ros2 param set`` alike).

    The descriptors take integers for the floating-point ones (dynamic typing), and then rclpy
    checks neither their type nor their range: this does, for every value.

    Parameters
    ----------
    name : str
        ``joint_name`` or a key of ``_NODE_FLOATS``.
    value : object
        The proposed value.

    Raises
    ------
    ParameterError
        Naming the parameter, the value and the allowed range.

    """
    if name == 'joint_name':
        if not (isinstance(value, str) and value):
            raise ParameterError(name, value, 'a non-empty string',
                                 f'parameter {name!r} = {value!r}: must be a non-empty string')
        return
    _, unit, _, lo, hi = _NODE_FLOATS[name]
    allowed = f'>= {lo:g} and <= {hi:g} {unit}'
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, value, allowed, f'parameter {name!r} = {value!r} is not a '
                             f'number: must be {allowed}')
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ParameterError(name, value, allowed, f'parameter {name!r} = {value!r} is out of '
                             f'range: must be {allowed}')


def _descriptor(name, unit, description, minimum=None, maximum=None, kind=float,
                read_only=False):
    text = f'{description} [{unit}]' if unit else description
    # dynamic typing: the node's own type check names the value and the range, rclpy's would
    # not (see ros_parameters)
    d = ParameterDescriptor(name=name, description=text, read_only=read_only,
                            dynamic_typing=True)
    if kind is int:
        d.type = ParameterType.PARAMETER_INTEGER
        d.integer_range = [IntegerRange(from_value=int(minimum), to_value=int(maximum), step=1)]
    elif kind is float:
        # integers are accepted too (`ros2 param set ... settle_time 1`, YAML `1000`), as
        # sim_node does; the values are validated as numbers with their ranges below
        d.type = ParameterType.PARAMETER_DOUBLE
        d.floating_point_range = [FloatingPointRange(from_value=float(minimum),
                                                     to_value=float(maximum), step=0.0)]
    elif kind is bool:
        d.type = ParameterType.PARAMETER_BOOL
    else:
        d.type = ParameterType.PARAMETER_STRING
    return d


class ControllerNode(Node):
    """
    The step-count position controller as a ROS 2 node.

    Parameters
    ----------
    **kwargs
        Forwarded to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ...).

    """

    def __init__(self, **kwargs):
        super().__init__('controller_node', **kwargs)
        try:
            self._set_up()
        except BaseException:
            # a refused start-up (bad parameters) must not leave a half-built node holding
            # its rcl handles until some garbage collection, maybe in a forked process
            self.destroy_node()
            raise

    def _set_up(self):
        defaults = ctl.ControllerConfig()
        for name, spec in ctl.CONFIG_SPECS.items():
            declare(self, name, getattr(defaults, name), _descriptor(
                name, spec.unit, spec.description, spec.minimum, spec.maximum, spec.type))
        for name, (default, unit, text, lo, hi) in _NODE_FLOATS.items():
            declare(self, name, default, _descriptor(name, unit, text, lo, hi))
        self.declare_parameter('joint_name', 'piezo_rotor', _descriptor(
            'joint_name', '', 'joint controlled: read from joint_states and joint_command',
            kind=str))
        # The motor model gives the first step guess; the same params file as sim_node's
        # (config/motor.yaml) makes the guess match the simulated motor.
        model_defaults = MotorParams()
        for name, spec in PARAMETER_SPECS.items():
            kind = bool if spec.type is bool else float
            declare(self, name, getattr(model_defaults, name), _descriptor(
                name, spec.unit, f'motor model for the initial step guess: {spec.description}',
                spec.minimum, spec.maximum, kind, read_only=True))

        # a params file shared with sim_node holds its keys (QoS overrides included: sim_node
        # names the misspelt ones) besides this node's
        sim_keys = set(NODE_PARAMETERS) | {n for n in self._parameter_overrides
                                           if n.startswith('qos_overrides.')}
        self._ignored = unknown_overrides(self, sim_keys, 'controller_node or sim_node')
        # every start-up value passes the checks a `ros2 param set` passes (ParameterError)
        config = ctl.ControllerConfig(**{n: self.get_parameter(n).value
                                         for n in ctl.CONFIG_SPECS})
        self._model = MotorParams.from_mapping({n: self.get_parameter(n).value
                                                for n in PARAMETER_SPECS})
        for name in (*_NODE_FLOATS, 'joint_name'):
            _check_node_parameter(name, self.get_parameter(name).value)
        self._joint = self.get_parameter('joint_name').value
        self._feedback_timeout = float(self.get_parameter('feedback_timeout').value)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        # steady time the node last came back from simulating a step table (it reads no
        # feedback meanwhile, so the watchdog counts feedback age from here at the earliest)
        self._deaf_until = None
        table = self._table(config)
        ctl.check_drive(config, table, self._model.max_voltage)
        self._validated_table = table  # the table of the last validated coarse drive
        self._controller = ctl.StepController(config, table)

        self._last_fresh = None  # steady time of the last sample with a new stamp
        self._last_rx = None  # steady time of the last sample of the joint
        self._watch_since = None  # steady time the present move started waiting for feedback
        self._published_state = None
        self._stop_waiters = []  # futures of ~/stop calls waiting for the rotor to rest

        self._drive_pub = self.create_publisher(Float64MultiArray, 'drive', 10)
        self._status_pub = self.create_publisher(DiagnosticStatus, '~/status', 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(Float64, 'target', self._on_target, 10)
        self.create_subscription(JointState, 'joint_command', self._on_joint_command, 10)
        self.create_subscription(JointState, 'joint_states', self._on_joint_states,
                                 _FEEDBACK_QOS)
        # its own group: while a stop waits for rest, the default group delivers joint_states
        self.create_service(Trigger, '~/stop', self._on_stop,
                            callback_group=ReentrantCallbackGroup())
        self.create_timer(_WATCHDOG_PERIOD, self._watchdog, clock=self._steady)
        self.create_timer(_DIAGNOSTICS_PERIOD, self._publish_diagnostics, clock=self._steady)
        self._status_timer = self.create_timer(
            1.0 / float(self.get_parameter('status_rate').value), self._publish_status,
            clock=self._steady)
        # an int for a float parameter becomes a float first (see ros_parameters)
        self.add_pre_set_parameters_callback(lambda params: to_declared_types(self, params))
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.get_logger().info(
            f"controlling joint '{self._joint}': coarse {config.coarse_amplitude:g} V, "
            f'{config.coarse_frequency:g} Hz, duty {config.coarse_duty:g}, model step '
            f'{self._controller.estimator.per_cycle(1, config.coarse_amplitude):.4g} rad/cycle '
            f'forward, {self._controller.estimator.per_cycle(-1, config.coarse_amplitude):.4g} '
            f'backward; tolerance {config.tolerance:g} rad')

    # ------------------------------------------------------------------ accessors
    @property
    def controller(self):
        """Return the :class:`~piezo_motor_ros.controller.StepController` inside."""
        return self._controller

    @property
    def ignored_parameters(self):
        """Return the start-up parameter names that were ignored as unknown (sorted)."""
        return self._ignored

    def _table(self, config):
        # ~0.1 s at 1 kHz but ~0.4 s at 1 Hz (128 simulated cycles), all of it inside a
        # callback: no feedback is read meanwhile, and that must not look like stale feedback
        start = self._steady.now()
        table = ctl.StepTable.from_model(self._model, config.coarse_frequency,
                                         config.coarse_duty)
        self._deaf_until = self._steady.now()
        took = (self._deaf_until - start).nanoseconds * 1e-9
        if took > self._feedback_timeout:
            self.get_logger().warn(
                f'simulating the step table of the coarse drive {config.coarse_frequency:g} Hz, '
                f'duty {config.coarse_duty:g} took {took:.3g} s, longer than feedback_timeout '
                f'{self._feedback_timeout:g} s: the node read no joint_states meanwhile')
        return table

    # ------------------------------------------------------------------ inputs
    def _on_target(self, msg):
        self._retarget(msg.data, 'target')

    def _on_joint_command(self, msg):
        try:
            i = list(msg.name).index(self._joint)
            value = msg.position[i]
        except (ValueError, IndexError):
            self.get_logger().warn(
                f"joint_command without a position for joint '{self._joint}' (names "
                f'{list(msg.name)}, {len(msg.position)} positions): ignored',
                throttle_duration_sec=5.0)
            return
        self._retarget(value, 'joint_command')

    def _retarget(self, value, source):
        was = self._controller.state
        try:
            cmd = self._controller.set_target(value)
        except ctl.StallLatchedError as err:
            # a streamed goal repeats this at its own rate: say it, but not every time
            self.get_logger().warn(f'{source}: {err}', throttle_duration_sec=5.0)
            self._publish_status(note=f'rejected {source}: {err}')
            return
        except ctl.TargetError as err:
            self.get_logger().warn(f'{source}: {err}')
            self._publish_status(note=f'rejected {source}: {err}')
            return
        if was not in (ctl.MOVING, ctl.SETTLING, ctl.SETTLED):
            # a new move waits for feedback from now on
            self._watch_since = self._steady.now()
        self._send(cmd)
        self._after_step()

    def _on_joint_states(self, msg):
        try:
            i = list(msg.name).index(self._joint)
            x = msg.position[i]
        except (ValueError, IndexError):
            self.get_logger().warn(
                f"joint_states without a position for joint '{self._joint}' (names "
                f'{list(msg.name)}): ignored', throttle_duration_sec=5.0)
            return
        # the stamp is the plant's time of the sample (simulated time in sim mode)
        stamp = msg.header.stamp
        t = stamp.sec + 1e-9 * stamp.nanosec
        before = self._controller.status().stamp
        was = self._controller.state
        self._last_rx = self._steady.now()
        cmd = self._controller.update(t, x)
        after = self._controller.status().stamp
        # fresh: the controller took the sample (a new stamp, or a new time base after a
        # restart of the feedback source)
        if math.isfinite(after) and after != before:
            self._last_fresh = self._last_rx
        if self._controller.state == ctl.ERROR and was != ctl.ERROR:
            # (a time jump, a timeout, a non-finite sample; the watchdog logs its own)
            self.get_logger().error(f'joint_states: {self._controller.status().message}')
        elif math.isfinite(before) and after < before:
            self.get_logger().warn(
                f'joint_states time went back from {before:.6g} s to {after:.6g} s: taken as a '
                f'restart of the feedback source')
        self._send(cmd)
        if self._stop_waiters and not self._controller.stopping:
            for done in self._stop_waiters:
                if not done.done():
                    done.set_result(True)
            self._stop_waiters.clear()
        self._after_step()

    async def _on_stop(self, request, response):
        # A coroutine: the executor goes on delivering joint_states while it waits for the
        # rotor to come to rest, so the answer says where it actually stopped.
        self._send(self._controller.stop())
        self._after_step()
        if self._controller.stopping:
            done = Future(executor=self.executor)
            self._stop_waiters.append(done)
            timer = self.create_timer(
                self._feedback_timeout, lambda: done.done() or done.set_result(False),
                clock=self._steady)
            at_rest = await done
            self.destroy_timer(timer)
            if not at_rest:
                self._controller.stop_wait_expired()
        status = self._controller.status()
        if status.state != ctl.IDLE:
            # a target arrived while the stop waited for rest: the rotor did not come to rest
            # idle, and the answer must not pass the new move's status off as the stop's
            response.success = False
            response.message = (f'stop superseded by a new target before the rotor came to '
                                f'rest (at {status.position:.9g} rad then); now: '
                                f'{status.message}')
            self.get_logger().warn(response.message)
            self._publish_status()
            return response
        response.success = True
        response.message = status.message
        self.get_logger().info(response.message)
        self._publish_status()
        return response

    def _watchdog(self):
        if self._controller.state not in (ctl.MOVING, ctl.SETTLING, ctl.SETTLED):
            return
        now = self._steady.now()
        last = self._last_fresh
        if self._watch_since is not None and (last is None or last < self._watch_since):
            last = self._watch_since
        if last is None:
            return
        if self._deaf_until is not None and last < self._deaf_until:
            last = self._deaf_until
        age = (now - last).nanoseconds * 1e-9
        if age <= self._feedback_timeout:
            return
        if self._last_rx is not None and (now - self._last_rx).nanoseconds * 1e-9 < age:
            what = (f'joint_states arrive but their stamps have not advanced for {age:.3g} s '
                    f'(they must carry the time of each sample)')
        elif self._last_fresh is None:
            what = f'no joint_states for {age:.3g} s'
        else:
            what = f'joint_states stale for {age:.3g} s'
        msg = (f"{what} for joint '{self._joint}' (feedback_timeout "
               f'{self._feedback_timeout:g} s): drive stopped')
        self.get_logger().error(msg)
        self._send(self._controller.fault(msg))
        self._after_step()

    # ------------------------------------------------------------------ outputs
    def _send(self, cmd):
        if cmd is None:
            return
        msg = Float64MultiArray()
        msg.data = [float(cmd.amplitude), float(cmd.frequency), float(cmd.duty),
                    float(cmd.direction), float(cmd.cycles)]
        self._drive_pub.publish(msg)

    def _after_step(self):
        state = self._controller.state
        if state != self._published_state:
            status = self._controller.status()
            log = self.get_logger()
            if state == ctl.ERROR:
                pass  # logged where it happened
            elif state == ctl.STALLED:
                log.warn(status.message)
            elif state in (ctl.SETTLED, ctl.IDLE):
                log.info(status.message)
            self._publish_status()
            self._publish_diagnostics()

    def _diagnostic_status(self, note=None):
        s = self._controller.status()
        c = self._controller.config
        d = DiagnosticStatus()
        d.level = _LEVELS[s.state]
        d.name = f'{self.get_fully_qualified_name()}: {self._joint}'
        d.hardware_id = self._joint
        d.message = f'{s.state}: {note or s.message}'
        values = [
            ('state', s.state), ('target', s.target), ('position', s.position),
            ('error', s.error), ('progress', s.progress), ('steps_commanded', s.steps_commanded),
            ('bursts', s.bursts), ('dc_level', s.dc_level), ('step_forward', s.step_forward),
            ('step_backward', s.step_backward), ('elapsed', s.elapsed), ('stamp', s.stamp),
            ('tolerance', c.tolerance),
            ('ignored_start_up_parameters', ', '.join(self._ignored) or 'none'),
        ]
        d.values = [KeyValue(key=k, value=v if isinstance(v, str) else
                             (str(v) if isinstance(v, int) else f'{v:.12g}'))
                    for k, v in values]
        return d

    def _publish_status(self, note=None):
        self._status_pub.publish(self._diagnostic_status(note))
        self._published_state = self._controller.state

    def _publish_diagnostics(self):
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [self._diagnostic_status()]
        self._diag_pub.publish(msg)

    # ------------------------------------------------------------------ parameters
    def _proposed(self, params):
        values = {n: self.get_parameter(n).value for n in ctl.CONFIG_SPECS}
        node = {n: self.get_parameter(n).value for n in (*_NODE_FLOATS, 'joint_name')}
        for p in params:
            if p.name in values:
                values[p.name] = p.value
            elif p.name in node:
                node[p.name] = p.value
        return values, node

    def _table_for(self, config):
        # the table of the coarse drive of `config`: the one in use, or a new simulation
        table = self._validated_table
        if (table.frequency, table.duty) != (config.coarse_frequency, config.coarse_duty):
            table = self._table(config)
        return table

    def _validate_parameters(self, params):
        values, node = self._proposed(params)
        try:
            config = ctl.ControllerConfig(**values)
            for name, value in node.items():
                _check_node_parameter(name, value)
            # the step table of the proposed drive must say it can position (simulated when
            # the coarse drive changes, see _table; kept for _apply_parameters)
            table = self._table_for(config)
            ctl.check_drive(config, table, self._model.max_voltage)
        except ParameterError as err:
            restore_types(self, params)
            self.get_logger().warn(f'rejected parameter change '
                                   f'{[(p.name, p.value) for p in params]}: {err}')
            return SetParametersResult(successful=False, reason=str(err))
        self._validated_table = table
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params):
        names = {p.name for p in params}
        if names & set(ctl.CONFIG_SPECS):
            values, _ = self._proposed(params)
            old = self._controller.config
            new = ctl.ControllerConfig(**values)
            table = None
            if (new.coarse_frequency, new.coarse_duty) != (old.coarse_frequency,
                                                           old.coarse_duty):
                # the guess belongs to one drive: a new coarse drive starts from a new guess
                table = self._table_for(new)
            # new soft limits that exclude the running move's target stop it
            cmd = self._controller.configure(new, table)
            if cmd is not None:
                self.get_logger().error(self._controller.status().message)
                self._send(cmd)
                self._after_step()
        if 'feedback_timeout' in names:
            self._feedback_timeout = float(self.get_parameter('feedback_timeout').value)
        if 'joint_name' in names:
            self._joint = self.get_parameter('joint_name').value
        if 'status_rate' in names:
            self.destroy_timer(self._status_timer)
            self._status_timer = self.create_timer(
                1.0 / float(self.get_parameter('status_rate').value), self._publish_status,
                clock=self._steady)


def main(args=None):
    """
    Run the node until SIGINT or shutdown.

    The exit status is 0 then, 1 on bad start-up parameters, and 2 on ROS arguments that rcl
    refuses (e.g. a ``--params-file`` it cannot read).

    Parameters
    ----------
    args : list of str, optional
        Command line (default ``sys.argv``), ROS arguments after ``--ros-args``.

    Returns
    -------
    int
        Exit status.

    """
    argv = list(sys.argv if args is None else args)
    parser = argparse.ArgumentParser(
        prog='controller_node', formatter_class=argparse.RawDescriptionHelpFormatter,
        description='Step-count position controller of the piezo stick-slip motor: subscribes '
                    'target, joint_command and joint_states, publishes drive, ~/status and '
                    '/diagnostics; service ~/stop.',
        epilog=__doc__.split('Interfaces')[0].split('\n', 2)[2])
    try:
        # rcl parses the ROS arguments (and a --params-file) in both calls, and refuses them
        # with a RuntimeError, e.g. for a file it cannot open
        parser.parse_args(remove_ros_args(args=argv)[1:])
        rclpy.init(args=argv)
    except RuntimeError as error:
        sys.stderr.write(f'controller_node: error: bad ROS arguments: {error}\n')
        return 2
    try:
        node = ControllerNode()
    except (ParameterError, ParameterException) as error:
        rclpy.logging.get_logger('controller_node').fatal(f'bad start-up parameters: {error}')
        rclpy.try_shutdown()
        return 1
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
