r"""
``sim_node``: the simulated stick-slip motor as a real-time ROS 2 device.

What a user types::

    ros2 run piezo_motor_ros sim_node --ros-args --params-file config/motor.yaml
    ros2 run piezo_motor_ros sim_node --ros-args -r __ns:=/axis1 -p time_mode:=sim \\
        -p real_time_factor:=0.0
    ros2 topic pub --once drive std_msgs/msg/Float64MultiArray "{data: [480.0, 100.0, 0.0, 1.0]}"
    ros2 topic pub --once drive std_msgs/msg/Float64MultiArray \\
        "{data: [480.0, 100.0, 0.0, -1.0, 50.0]}"            # a burst of 50 steps backwards
    ros2 topic pub --once drive std_msgs/msg/Float64MultiArray "{data: [0.0, 0.0, 0.0, 1.0]}"
    ros2 topic pub --once load_torque std_msgs/msg/Float64 "{data: 1.0e-4}"
    ros2 param set /sim_node sigma1_velocity_dependent true
    ros2 param set /sim_node publish_rate 2000.0
    ros2 param set /sim_node integrator.torque_step 1.0    # speed over accuracy at high friction
    ros2 service call /sim_node/enable std_srvs/srv/SetBool "{data: false}"
    ros2 service call /sim_node/reset std_srvs/srv/Trigger
    ros2 topic echo /diagnostics

Interfaces (relative names, so ``-r __ns:=/axis1`` and remaps work)
---------------------------------------------------------------------
Subscribed (QoS: best effort, keep last 100, volatile; this matches reliable and best-effort
publishers alike, per REP 2003 for sensor-style inputs):

* ``drive`` (``std_msgs/msg/Float64MultiArray``): ``[amplitude_V, frequency_Hz, duty,
  direction(, cycles)]``, the physics core's :class:`~piezo_motor_ros.drive.DriveCommand`:
  amplitude 0 stops (0 V), frequency 0 holds a DC level, else it is >= 1e-3 Hz
  (:data:`~piezo_motor_ros.drive.MIN_FREQUENCY`) and <= ``max_frequency``; direction +1 or -1;
  cycles 0 runs continuously, at most 2147483647 (the range of ``drive.cycles``). A DC hold
  has no period, so its cycles must be 0; at frequency 0, duty and direction have no effect
  (accepted with a warning that names them). A new command takes effect at the end of the
  sawtooth period running when it arrives.
* ``load_torque`` (``std_msgs/msg/Float64``) [N·m], positive opposes forward motion; in
  [-1, 1] N·m, the range of the ``load_torque`` parameter.

Published (QoS: reliable, volatile, keep last; depths 500 for ``joint_states`` (one catch-up
burst at the highest ``publish_rate``, 10 kHz; more with a lower ``integrator.batch_rate``),
100 for ``vibrometer``, 10 for ``/diagnostics`` and ``/clock``; the depth and reliability of
``joint_states`` and ``vibrometer`` can be overridden with the standard ``qos_overrides.``
parameters, e.g. ``-p "qos_overrides./vibrometer.publisher.depth:=1000"``). To record
everything, ``ros2 bag record`` (reliable by default when the publisher is) captures these at
full rate:

* ``joint_states`` (``sensor_msgs/msg/JointState``) at ``publish_rate``, one message per sample,
  stamped with the simulated time of that sample. Two joints: ``<joint_name>`` (the rotor:
  position [rad], velocity [rad/s], effort = friction torque on the rotor [N·m]) and
  ``<joint_name>_stator`` (the stator's twist: angle [rad], velocity [rad/s], effort = the
  piezo drive torque delta * V [N·m], which also tells the drive voltage).
* ``vibrometer`` (``std_msgs/msg/Float64MultiArray``): the LDV signal in chunks, one per
  simulation batch; layout, model and reasons in :mod:`piezo_motor_ros.vibrometer`, decode
  with :func:`piezo_motor_ros.vibrometer.decode_chunks`.
* ``/diagnostics`` (``diagnostic_msgs/msg/DiagnosticArray``) at 1 Hz of wall time: one status
  named ``<node fully qualified name>: motor`` with achieved real-time factor, lag behind wall
  time, overruns, rejected commands per kind, integrator errors, the active, pending and last
  valid drive (``none`` once the drive has dropped it: reset, disable, end of a burst), what
  the drive is doing now (``drive_state``, e.g. ``the drive stays idle (0 V)``), drive mode,
  regime, enabled, load and simulated time.
* ``/clock`` (``rosgraph_msgs/msg/Clock``) only in ``time_mode: sim``, once per batch.

Services: ``~/reset`` (``std_srvs/srv/Trigger``: motor at rest at angle 0, drive idle, time goes
on; the vibrometer re-zeroes without a spike) and ``~/enable`` (``std_srvs/srv/SetBool``: output
stage on/off; off ramps to 0 V and holds it, and drive commands are rejected until on again;
switching on does not resume the old command).

Parameters
----------
Every model parameter of :data:`piezo_motor_ros.params.PARAMETER_SPECS` under its schema name
(descriptor with unit and range; may change while running, validated as a whole with
:meth:`MotorParams.replace`, e.g. t_coulomb <= t_static, and max_voltage may not drop below
the amplitude of the active or pending drive). Node parameters: :data:`NODE_PARAMETERS`; the
read-only ones (set at start-up only) are ``joint_name``, ``time_mode``, ``max_frequency``,
``load_torque`` (the start-up load; change it on the ``load_torque`` topic), ``drive.*`` (the
start-up drive; change it on the ``drive`` topic), ``vibrometer.sample_rate``, ``.radius``,
``.bandwidth``, ``.seed``, ``.oversampling`` and ``integrator.batch_rate``.
Changeable: ``publish_rate``,
``real_time_factor``, ``dc_slew_rate``, ``vibrometer.noise_density``, ``integrator.max_step``,
``integrator.torque_step`` and the model. Floating-point parameters also accept integer values
(``ros2 param set ... publish_rate 1000`` works). A new ``dc_slew_rate`` also applies to a
ramp in progress: the rest of it is re-planned from the present voltage (no jump). A set of
changes is checked in the pre-set hook (counted and logged on rejection), checked again in
``add_on_set_parameters_callback`` and applied in ``add_post_set_parameters_callback`` between
two simulation batches, so it is atomic.

Time
----
``time_mode: wall``: simulated time 0 is the wall time (system clock) of the first batch; a
steady-clock timer at ``integrator.batch_rate`` advances the model to "now" in one batch (at
most five batch periods per callback, so the node stays responsive). Each sample is stamped
with its own simulated time; when the model cannot keep up, simulated time falls behind wall
time and the stamps say so (never a stamp for a time that was not simulated): diagnostics show
the lag and the overruns (callbacks that took longer than their period), and a throttled
warning is logged. ``real_time_factor`` is ignored in wall mode. An input (drive, load torque,
``~/reset``, ``~/enable``) first brings the simulation up to its arrival time, so it takes effect
then and never in a batch that ended before it arrived (a node that lags by more than what one
timer callback simulates, five batches, applies it at its own simulated time, which is late).

``time_mode: sim``: simulated time starts at 0 and advances in fixed batches of
1 / ``integrator.batch_rate``, paced at ``real_time_factor`` (0 = as fast as possible);
``/clock`` is published after every batch, so nodes with ``use_sim_time`` follow. The batch grid
is fixed, so a run with the same parameters and start-up drive is reproducible bit for bit;
commands from topics apply at the next batch boundary.

Bad input
---------
A start-up parameter that neither ``sim_node`` nor ``controller_node`` declares (a typo such as
``publish_rat``, or a ``qos_overrides.`` name of a topic or policy that has none, such as
``qos_overrides./vibrometr.publisher.depth``) is named in a warning, with the closest valid
name, and in diagnostics (``ignored_start_up_parameters``); rclpy itself would ignore it in
silence. A ``qos_overrides.`` value that rclpy cannot use (a depth below 1, an unknown policy
value) ends the node at start-up with ``bad start-up parameters: ...`` naming it, its value
and the allowed values. A parameter change of the wrong type is refused with the node's own
reason (name, value, range), and the parameter keeps its type in ``ros2 param describe``.
A malformed drive (wrong length, non-finite, out of range), a load torque that is non-finite or
outside [-1, 1] N·m, or a rejected parameter set is logged as a warning naming the field, the
value and the allowed range, counted in diagnostics, and ignored: the drive carries on as it
was, and the warning says what it is doing (e.g. ``keeps running 480 V, 100 Hz, ...`` or
``stays idle (0 V)`` after a reset, a disable or the end of a burst); the load stays the last
valid one. If the integrator (or the drive) raises, the model, its drive included, is left
unchanged; the error is logged and counted, the drive is stopped (ramp to 0 V), and after three
failures in a row the motor is reset to rest. ``~/reset`` also realigns the drive with the
physics time, so it recovers from any such state. No non-finite value is ever published.

"""

import argparse
import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from piezo_motor_ros import fast, regime
from piezo_motor_ros.drive import DriveCommand, DriveError
from piezo_motor_ros.model import MotorModel
from piezo_motor_ros.node_params import CONTROLLER_NODE_KEYS, MAX_PUBLISH_RATE, NODE_PARAMETERS
from piezo_motor_ros.params import MotorParams, PARAMETER_SPECS, ParameterError
from piezo_motor_ros.ros_parameters import (declare, restore_types, to_declared_types,
                                            unknown_overrides)
from piezo_motor_ros.vibrometer import encode_chunk, Vibrometer
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import SetBool, Trigger

_NS_PER_S = 1_000_000_000
#: Longest advance of one wall-mode timer callback, in batch periods.
MAX_BATCHES_PER_CALLBACK = 5
#: How long the lag must stay over its limit before a warning is logged [s of wall time].
LAG_WARN_AFTER = 0.5
#: Integrator failures in a row after which the motor is reset to rest.
RESET_AFTER_FAILURES = 3


def joint_states_depth(batch_period):
    """
    Keep-last depth of ``joint_states`` that holds one callback's worst burst.

    A callback that catches up publishes up to :data:`MAX_BATCHES_PER_CALLBACK` batches of
    samples at once; a shallower history overwrites samples before a reliable subscriber has
    them (seen at 10 kHz: 505 of 26321 messages lost with depth 200 on a loaded machine).

    Parameters
    ----------
    batch_period : float
        Simulated time per batch [s] (1 / ``integrator.batch_rate``).

    Returns
    -------
    int
        At least 200, and at least the samples of one burst at :data:`MAX_PUBLISH_RATE`.

    """
    return max(200, math.ceil(MAX_PUBLISH_RATE * batch_period * MAX_BATCHES_PER_CALLBACK))


COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)


def _reliable(depth):
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def _descriptor(name):
    """Build the ROS descriptor of a model or node parameter."""
    if name in PARAMETER_SPECS:
        spec = PARAMETER_SPECS[name]
        if spec.type is bool:
            # dynamic typing: the node's type check names value and range (ros_parameters)
            return ParameterDescriptor(name=name, type=ParameterType.PARAMETER_BOOL,
                                       dynamic_typing=True, description=spec.description,
                                       additional_constraints=spec.allowed())
        return ParameterDescriptor(
            name=name, type=ParameterType.PARAMETER_DOUBLE, dynamic_typing=True,
            description=f'{spec.description} [{spec.unit}]',
            additional_constraints=spec.allowed(),
            floating_point_range=[FloatingPointRange(from_value=spec.minimum,
                                                     to_value=spec.maximum)])
    spec = NODE_PARAMETERS[name]
    unit = f' [{spec.unit}]' if spec.unit else ''
    # dynamic typing: the node's type check names value and range (ros_parameters)
    descriptor = ParameterDescriptor(name=name, description=spec.description + unit,
                                     additional_constraints=spec.allowed(),
                                     read_only=spec.read_only, dynamic_typing=True)
    if isinstance(spec.default, str):
        descriptor.type = ParameterType.PARAMETER_STRING
    elif isinstance(spec.default, int):
        descriptor.type = ParameterType.PARAMETER_INTEGER
        # integer choices are the two ends of the range: a step from one to the other makes
        # ROS admit exactly them (a direction of 0 fails the descriptor, as it fails the drive)
        step = int(spec.maximum - spec.minimum) if spec.choices else 1
        descriptor.integer_range = [IntegerRange(from_value=int(spec.minimum),
                                                 to_value=int(spec.maximum), step=step)]
    else:
        # float parameters also take integer values (`ros2 param set ... 1000`)
        descriptor.type = ParameterType.PARAMETER_DOUBLE
        descriptor.floating_point_range = [FloatingPointRange(from_value=float(spec.minimum),
                                                              to_value=float(spec.maximum))]
    return descriptor


#: Values of the ``qos_overrides.<topic>.publisher.<policy>`` start-up parameters that rclpy
#: declares for ``joint_states`` and ``vibrometer`` (any letter case, as rclpy reads them).
QOS_OVERRIDE_CHOICES = {'history': tuple(p.name.lower() for p in HistoryPolicy
                                         if p.name != 'UNKNOWN'),
                        'reliability': tuple(p.name.lower() for p in ReliabilityPolicy
                                             if p.name != 'UNKNOWN')}
#: Largest keep-last depth of a QoS override (DDS keeps it as a 32-bit int).
MAX_QOS_DEPTH = 2 ** 31 - 1


def _check_qos_overrides(overrides):
    """
    Check the start-up values of QoS overrides before rclpy applies them.

    Parameters
    ----------
    overrides : dict
        The node's start-up parameters, name -> :class:`rclpy.parameter.Parameter`.

    Raises
    ------
    ParameterError
        Naming the override, its value and the allowed values. (Names of other topics or
        policies are not checked here: :func:`ros_parameters.unknown_overrides` names them.)

    """
    for name, parameter in overrides.items():
        if not name.startswith('qos_overrides.'):
            continue
        policy, value = name.rsplit('.', 1)[-1], parameter.value
        if policy == 'depth':
            allowed = f'an integer >= 1 and <= {MAX_QOS_DEPTH}'
            if isinstance(value, bool) or not isinstance(value, int) or \
                    not 1 <= value <= MAX_QOS_DEPTH:
                raise ParameterError(name, value, allowed)
        elif policy in QOS_OVERRIDE_CHOICES:
            choices = QOS_OVERRIDE_CHOICES[policy]
            if not (isinstance(value, str) and value.lower() in choices):
                raise ParameterError(name, value, 'one of ' + ', '.join(choices))


def describe_command(cmd):
    """
    Describe a drive command for logs and diagnostics.

    Parameters
    ----------
    cmd : DriveCommand or None
        The command.

    Returns
    -------
    str
        For example ``'480 V, 100 Hz, duty 0, direction +1, continuous'``.

    """
    if cmd is None:
        return 'none'
    if cmd.amplitude == 0.0:
        return 'stop (0 V)'
    if cmd.frequency == 0.0:
        return f'DC hold at {cmd.amplitude:g} V'
    length = 'continuous' if cmd.cycles == 0 else f'burst of {cmd.cycles} cycles'
    return (f'{cmd.amplitude:g} V, {cmd.frequency:g} Hz, duty {cmd.duty:g}, '
            f'direction {cmd.direction:+d}, {length}')


def describe_drive(drive):
    """
    Say what the drive is doing now, for logs and diagnostics.

    Parameters
    ----------
    drive : piezo_motor_ros.drive.Drive
        The drive.

    Returns
    -------
    str
        For example ``'the drive stays idle (0 V)'`` or ``'the drive keeps running 480 V,
        100 Hz, duty 0, direction +1, continuous'``.

    """
    active, mode = drive.active, drive.mode
    if mode == 'idle':
        text = 'the drive stays idle (0 V)'
    elif mode == 'dc':
        text = f'the drive keeps holding {drive.voltage_at_clock:g} V (DC)'
    elif mode == 'sawtooth':
        text = f'the drive keeps running {describe_command(active)}'
    elif active is None or active.amplitude == 0.0:
        text = 'the drive keeps ramping to 0 V, then stays idle'
    elif active.frequency == 0.0:
        text = f'the drive keeps ramping to a DC hold at {active.amplitude:g} V'
    else:
        text = f'the drive keeps ramping to 0 V, then runs {describe_command(active)}'
    if drive.pending is not None:
        text += f', then {describe_command(drive.pending)} from the end of the running period'
    return text


def _grid_until(t0, rate, first, t_end):
    """Return the times ``t0 + j / rate`` for j >= first up to t_end, and the next j."""
    last = int(math.floor((t_end - t0) * rate))
    # the float estimate can be off by one: decide with the exact grid times
    while t0 + (last + 1) / rate <= t_end:
        last += 1
    while last >= first and t0 + last / rate > t_end:
        last -= 1
    if last < first:
        return np.empty(0), first
    return t0 + np.arange(first, last + 1, dtype=np.float64) / rate, last + 1


class SimNode(Node):
    """
    The simulated motor as a ROS 2 device (interfaces: see the module notes).

    Parameters
    ----------
    node_name : str
        Node name.
    **kwargs
        Forwarded to :class:`rclpy.node.Node` (``context``, ``namespace``,
        ``parameter_overrides``, ...).

    Raises
    ------
    ParameterError
        If the start-up parameters are invalid as a whole (names the parameter, value, range).
    rclpy.exceptions.ParameterException
        If a start-up value fails its descriptor (type or range).

    """

    def __init__(self, node_name='sim_node', **kwargs):
        super().__init__(node_name, **kwargs)
        try:
            self._set_up()
        except BaseException:
            # a refused start-up (bad parameters) must not leave a half-built node holding
            # its rcl handles until some garbage collection, maybe in a forked process
            self.destroy_node()
            raise

    def _set_up(self):
        names = list(PARAMETER_SPECS) + list(NODE_PARAMETERS)
        for name in names:
            default = (getattr(MotorParams(), name) if name in PARAMETER_SPECS
                       else NODE_PARAMETERS[name].default)
            declare(self, name, default, _descriptor(name))
        values = {name: self.get_parameter(name).value for name in names}
        cfg = {name: spec.check(values[name]) for name, spec in NODE_PARAMETERS.items()}
        params = MotorParams.from_mapping({k: values[k] for k in PARAMETER_SPECS})
        self._cfg = cfg
        self._sim_mode = cfg['time_mode'] == 'sim'
        self._joint = cfg['joint_name']
        self._batch = 1.0 / cfg['integrator.batch_rate']

        self._model = MotorModel(params, slew_rate=cfg['dc_slew_rate'],
                                 max_frequency=cfg['max_frequency'],
                                 max_step=cfg['integrator.max_step'],
                                 torque_step=cfg['integrator.torque_step'])
        self._model.load_torque = cfg['load_torque']
        self._last_command = None
        startup = DriveCommand(cfg['drive.amplitude'], cfg['drive.frequency'],
                               cfg['drive.duty'], cfg['drive.direction'], cfg['drive.cycles'])
        try:
            startup = self._model.command(startup)
        except DriveError as error:
            raise ParameterError(f'drive.{error.field}', error.value, error.allowed,
                                 f"start-up drive parameter 'drive.{error.field}' = "
                                 f'{error.value!r} is invalid: must be {error.allowed}') from None
        if startup.amplitude > 0.0:
            self._last_command = startup
        try:
            self._vib = Vibrometer(cfg['vibrometer.sample_rate'], cfg['vibrometer.radius'],
                                   cfg['vibrometer.noise_density'],
                                   cfg['vibrometer.bandwidth'], cfg['vibrometer.seed'],
                                   oversampling=cfg['vibrometer.oversampling'])
        except ValueError as error:
            raise ParameterError('vibrometer.*', None, 'consistent vibrometer settings',
                                 str(error)) from None

        # time bookkeeping: model time t <-> ROS time origin_ns + t
        self._origin_ns = 0
        self._mono0 = None
        self._js_t0 = 0.0
        self._js_next = 0
        self._k = 0
        self._pace_mono = None
        self._pace_sim = 0.0
        self._lag = 0.0
        # (wall, simulated) time when the lag last went over its limit, None while in time
        self._behind_since = None
        self._failures_in_row = 0

        self._counts = dict.fromkeys(
            ('drive_accepted', 'drive_rejected', 'drive_rejected_disabled',
             'load_torque_accepted', 'load_torque_rejected', 'parameters_accepted',
             'parameters_rejected', 'integrator_errors', 'overruns', 'batches'), 0)
        self._period_counts = dict(self._counts)
        self._period_mono = time.monotonic()
        self._period_sim = 0.0
        self._stuck = 0.0
        self._ramp = 0.0
        self._regime = regime.IDLE
        self._rtf = 0.0
        self._last_error = ''

        # rclpy would raise a bare RuntimeError or RCLError on a bad value, naming neither
        _check_qos_overrides(self._parameter_overrides)
        qos_opts = QoSOverridingOptions.with_default_policies()
        self._js_pub = self.create_publisher(JointState, 'joint_states',
                                             _reliable(joint_states_depth(self._batch)),
                                             qos_overriding_options=qos_opts)
        self._vib_pub = self.create_publisher(Float64MultiArray, 'vibrometer', _reliable(100),
                                              qos_overriding_options=qos_opts)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', _reliable(10))
        self._clock_pub = (self.create_publisher(ClockMsg, '/clock', _reliable(10))
                           if self._sim_mode else None)
        self.create_subscription(Float64MultiArray, 'drive', self._on_drive, COMMAND_QOS)
        self.create_subscription(Float64, 'load_torque', self._on_load_torque, COMMAND_QOS)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(SetBool, '~/enable', self._on_enable)

        # after the publishers: their qos_overrides parameters are declared by now
        self._ignored = unknown_overrides(self, CONTROLLER_NODE_KEYS,
                                          'sim_node or controller_node')
        self._js_msg = JointState()
        self._js_msg.name = [self._joint, self._joint + '_stator']

        self.add_pre_set_parameters_callback(self._pre_set_parameters)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)

        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = None
        self._make_timer()
        self.create_timer(1.0, self._publish_diagnostics, clock=self._steady)
        self.get_logger().info(
            f'simulating joint {self._joint!r} in time_mode {cfg["time_mode"]!r}, '
            f'batches of {self._batch * 1e3:g} ms, joint_states at {cfg["publish_rate"]:g} Hz, '
            f'vibrometer at {self._vib.sample_rate:g} Hz; start-up drive: '
            f'{describe_command(self.last_command)}')

    # ================================================================ public state
    @property
    def model(self):
        """Return the :class:`~piezo_motor_ros.model.MotorModel` being simulated."""
        return self._model

    @property
    def ignored_parameters(self):
        """Return the start-up parameter names that were ignored as unknown (sorted)."""
        return self._ignored

    @property
    def counts(self):
        """Return a copy of the event counters (accepted/rejected commands, errors, overruns)."""
        return dict(self._counts)

    @property
    def last_command(self):
        """
        Return the last valid drive command while it is in effect, else None.

        The command (received or given at start-up) is in effect while it is the drive's
        active or pending one; once the drive has dropped it (``~/reset``, ``~/enable`` false,
        the end of a burst, the end of a stop, a stop after an integrator error) this is None.
        """
        cmd, drive = self._last_command, self._model.drive
        if cmd is not None and cmd in (drive.active, drive.pending):
            return cmd
        return None

    # ================================================================ pacing
    def _make_timer(self):
        if self._timer is not None:
            self.destroy_timer(self._timer)
        if self._sim_mode and self._cfg['real_time_factor'] == 0.0:
            period = 0.0
        elif self._sim_mode:
            period = min(self._batch, self._batch / self._cfg['real_time_factor'])
        else:
            period = self._batch
        self._tick_period = period
        self._timer = self.create_timer(period, self._on_tick, clock=self._steady)
        self._pace_mono = None

    def _lag_limit(self):
        """Lag [s of wall time] beyond which the node is behind: two batches' worth, plus 10 ms."""
        rate = 1.0 if not self._sim_mode else self._cfg['real_time_factor']
        if rate == 0.0:
            return math.inf
        return 2.0 * self._batch / rate + 0.01

    def stamp_ns(self, t):
        """
        Return the stamp [ns] the node gives a sample at simulated time ``t``.

        Parameters
        ----------
        t : float
            Simulated time [s] from the start of the run.

        Returns
        -------
        int
            ``t`` itself in ``time_mode: sim``; in ``time_mode: wall`` ``t`` after the wall
            time of the first batch (known once a batch ran).

        """
        return self._origin_ns + int(round(t * _NS_PER_S))

    def _on_tick(self):
        start = time.monotonic()
        if self._sim_mode:
            self._tick_sim(start)
        else:
            self._tick_wall(start)
        cost = time.monotonic() - start
        if self._tick_period > 0.0 and cost > self._tick_period:
            self._counts['overruns'] += 1
        self._warn_if_behind(start)

    def _warn_if_behind(self, now):
        # Only a lag that lasts is worth a warning: the first callbacks of a run pay one-time
        # costs (38 ms here) and catch up at once, and a warning at every start would teach
        # users to ignore it. The rate quoted is the one achieved while behind.
        if self._lag <= self._lag_limit():
            self._behind_since = None
            return
        if self._behind_since is None:
            self._behind_since = (now, self._model.time)
            return
        wall, sim = now - self._behind_since[0], self._model.time - self._behind_since[1]
        if wall >= LAG_WARN_AFTER:
            self.get_logger().warn(
                f'the simulation is {self._lag:.3f} s behind wall time (achieved real-time '
                f'factor {sim / wall:.2f} over the last {wall:.1f} s); samples keep their true '
                'simulated stamps', throttle_duration_sec=5.0)

    def _tick_wall(self, start):
        if self._mono0 is None:
            self._mono0 = start
            self._origin_ns = time.time_ns()
            self._vib.origin_ns = self._origin_ns
            self._advance(0.0)
        target = start - self._mono0
        t_end = min(target, self._model.time + MAX_BATCHES_PER_CALLBACK * self._batch)
        if t_end > self._model.time:
            self._advance(t_end)
        self._lag = max(0.0, (time.monotonic() - self._mono0) - self._model.time)

    def _tick_sim(self, start):
        if self._mono0 is None:
            self._mono0 = start
            self._advance(0.0)
            self._publish_clock()
        rate = self._cfg['real_time_factor']
        rate_hz = self._cfg['integrator.batch_rate']
        if rate == 0.0:
            batches = 1
            self._lag = 0.0
        else:
            if self._pace_mono is None:
                self._pace_mono, self._pace_sim = start, self._model.time
            target = self._pace_sim + rate * (start - self._pace_mono)
            batches = min(MAX_BATCHES_PER_CALLBACK, int(math.floor(target * rate_hz)) - self._k)
        for _ in range(max(0, batches)):
            if not self._advance((self._k + 1) / rate_hz):
                break
            self._k += 1
            self._publish_clock()
        if rate > 0.0:
            behind = self._pace_sim + rate * (time.monotonic() - self._pace_mono)
            self._lag = max(0.0, (behind - self._model.time) / rate)

    def _publish_clock(self):
        sec, nanosec = divmod(self.stamp_ns(self._model.time), _NS_PER_S)
        msg = ClockMsg()
        msg.clock.sec = sec
        msg.clock.nanosec = nanosec
        self._clock_pub.publish(msg)

    # ================================================================ simulation
    def _advance(self, t_end):
        """Advance the model to t_end and publish its samples; False on integrator error."""
        model = self._model
        vib_t = self._vib.sample_times(t_end)
        js_t, js_next = _grid_until(self._js_t0, self._cfg['publish_rate'], self._js_next,
                                    t_end)
        times = np.concatenate((vib_t, js_t))
        order = np.argsort(times, kind='stable')
        try:
            # MotorModel.advance leaves the model (drive included) as it was on any error, and
            # raises rather than return a non-finite sample: nothing non-finite is published
            traj = model.advance(t_end, times[order])
        except Exception as error:  # noqa: B902 -- any integrator failure leaves the model as is
            self._integrator_failed(error)
            return False
        # where each requested time sits in the sorted samples: the vibrometer's (8 per
        # output sample) need only the rotor angle, the few joint states every column
        where = np.empty_like(order)
        where[order] = np.arange(order.size)
        n_vib = vib_t.size
        js_at = where[n_vib:]
        columns = np.array((traj.theta_rotor[js_at], traj.omega_rotor[js_at],
                            traj.friction_torque[js_at], traj.theta_stator[js_at],
                            traj.omega_stator[js_at], traj.voltage[js_at]))
        self._failures_in_row = 0
        self._counts['batches'] += 1
        if math.isfinite(traj.ramp_time):
            self._stuck += traj.stuck_ramp_time
            self._ramp += traj.ramp_time
        if n_vib:
            chunk = self._vib.process(traj.theta_rotor[where[:n_vib]])
            # a batch shorter than a sample interval completes no sample: nothing to send
            if len(chunk):
                self._vib_pub.publish(encode_chunk(chunk))
        self._publish_joint_states(js_t, columns)
        self._js_next = js_next
        return True

    def _publish_joint_states(self, times, columns):
        msg = self._js_msg
        delta = self._model.params.delta
        stamps = self._origin_ns + np.rint(times * _NS_PER_S).astype(np.int64)
        for i in range(times.size):
            sec, nanosec = divmod(int(stamps[i]), _NS_PER_S)
            msg.header.stamp.sec = sec
            msg.header.stamp.nanosec = nanosec
            c = columns[:, i]
            msg.position = [float(c[0]), float(c[3])]
            msg.velocity = [float(c[1]), float(c[4])]
            msg.effort = [float(c[2]), float(delta * c[5])]
            self._js_pub.publish(msg)

    def _integrator_failed(self, error):
        self._counts['integrator_errors'] += 1
        self._failures_in_row += 1
        self._last_error = f'{type(error).__name__}: {error}'
        self._model.stop()
        action = 'drive stopped (ramp to 0 V)'
        if self._failures_in_row >= RESET_AFTER_FAILURES:
            self._reset_motor()
            self._failures_in_row = 0
            action = f'{RESET_AFTER_FAILURES} failures in a row: motor reset to rest'
        self.get_logger().error(
            f'integrator failed at t = {self._model.time:.6f} s ({self._last_error}); the '
            f'model is unchanged, {action}', throttle_duration_sec=1.0)

    def _reset_motor(self):
        self._model.reset()
        self._vib.rebase(0.0)

    # ================================================================ commands
    def _reject(self, kind, field, value, allowed):
        self._counts[kind] += 1
        if kind.startswith('load_torque'):
            what = 'load torque'
            keeping = f'the load torque stays {self._model.load_torque:g} N·m'
        else:
            what = 'drive command'
            # what the drive does now, not the last command: that may have been dropped since
            # (reset, disable, end of a burst)
            keeping = describe_drive(self._model.drive)
        self.get_logger().warn(f'rejected {what}: {field} = {value!r}, allowed: {allowed}; '
                               f'{keeping}')

    def _catch_up(self):
        """
        In wall mode, simulate up to the present before an input is applied.

        The model runs up to one batch (more when it lags) behind wall time, and an input
        applied at the model's time would take effect in a period that ended before the input
        arrived: recorded data would show the motion before its cause. Catching up first makes
        it take effect at its arrival (a drive change at the end of the period running then).
        """
        if self._sim_mode or self._mono0 is None:
            return
        # at most what one timer callback advances (the joint_states history holds that
        # burst): a node that lags more applies the input at its own, late, simulated time
        now = min(time.monotonic() - self._mono0,
                  self._model.time + MAX_BATCHES_PER_CALLBACK * self._batch)
        if now > self._model.time:
            self._advance(now)

    def _on_drive(self, msg):
        data = list(msg.data)
        if len(data) not in (4, 5):
            shown = data if len(data) <= 8 else f'{len(data)} values {data[:5]}...'
            self._reject('drive_rejected', 'data', shown,
                         '4 or 5 values [amplitude_V, frequency_Hz, duty, direction(, cycles)]')
            return
        self._catch_up()
        try:
            cmd = self._model.command(DriveCommand(*data))
        except DriveError as error:
            self._reject('drive_rejected', error.field, error.value, error.allowed)
            return
        except RuntimeError:
            self._reject('drive_rejected_disabled', 'enabled', False,
                         'the output enabled (call ~/enable with data: true)')
            return
        self._counts['drive_accepted'] += 1
        self._last_command = cmd
        if cmd.ignored_fields:
            fields = ', '.join(f'{name} = {value:g}' for name, value in cmd.ignored_fields)
            self.get_logger().warn(f'drive {data}: {fields} ignored, they have no effect at '
                                   f'frequency 0; accepted as {describe_command(cmd)}')

    def _on_load_torque(self, msg):
        self._catch_up()
        try:
            # the model holds the load to the start-up parameter's range (MAX_LOAD_TORQUE):
            # outside it the rotor runs away, and near the float limit every batch fails
            self._model.load_torque = msg.data
        except ParameterError as error:
            self._reject('load_torque_rejected', error.name, error.value, error.allowed)
            return
        self._counts['load_torque_accepted'] += 1

    def _on_reset(self, request, response):
        self._catch_up()
        self._reset_motor()
        # a fresh start: the next failure is the first of a new series
        self._failures_in_row = 0
        response.success = True
        response.message = (f'motor at rest at 0 rad, drive idle, at t = '
                            f'{self._model.time:.6f} s')
        self.get_logger().info(response.message)
        return response

    def _on_enable(self, request, response):
        self._catch_up()
        self._model.enabled = request.data
        response.success = True
        response.message = ('output enabled' if request.data
                            else 'output disabled: ramping to 0 V and holding it')
        self.get_logger().info(response.message)
        return response

    # ================================================================ parameters
    def _check_parameters(self, parameters):
        """
        Validate a set of parameter changes as a whole.

        Returns
        -------
        tuple
            ``(reason, model_params, node_changes)``: reason is None when valid.

        """
        model_changes, node_changes = {}, {}
        for p in parameters:
            name = p.name
            if not self.has_parameter(name):
                return f'parameter {name!r} is not declared', None, None
            if self.describe_parameter(name).read_only:
                return (f'parameter {name!r} is read-only: set it at start-up '
                        f'(--ros-args -p {name}:=... or a params file)'), None, None
            if p.type_ == Parameter.Type.NOT_SET:
                return f'parameter {name!r} cannot be undeclared', None, None
            try:
                if name in PARAMETER_SPECS:
                    value = p.value
                    if (PARAMETER_SPECS[name].type is float and isinstance(value, int)
                            and not isinstance(value, bool)):
                        value = float(value)
                    model_changes[name] = PARAMETER_SPECS[name].check(value)
                elif name in NODE_PARAMETERS:
                    node_changes[name] = NODE_PARAMETERS[name].check(p.value)
                elif p.type_ != self.get_parameter(name).type_:
                    # rclpy's own (use_sim_time) keeps its type; rclpy would refuse this after
                    # the pre-set hook, uncounted: refuse it here, where rejections are counted
                    declared = self.get_parameter(name).type_.name
                    return (f'parameter {name!r} = {p.value!r} has the wrong type '
                            f'{p.type_.name}: must be {declared}'), None, None
            except ParameterError as error:
                return str(error), None, None
        params = None
        if model_changes:
            try:
                params = self._model.params.replace(**model_changes)
                fast.check_params(params)
            except ParameterError as error:
                return str(error), None, None
            drive = self._model.drive
            for label, cmd in (('active', drive.active), ('pending', drive.pending)):
                if cmd is not None and cmd.amplitude > params.max_voltage:
                    reason = (f"parameter 'max_voltage' = {params.max_voltage!r} is invalid: "
                              f'must be >= the {label} drive amplitude {cmd.amplitude:g} V')
                    return reason, None, None
        return None, params, node_changes

    def _pre_set_parameters(self, parameters):
        # an int for a float parameter becomes a float first (see ros_parameters)
        parameters = to_declared_types(self, parameters)
        # runs before rclpy's own descriptor checks, so every rejection is counted and named
        reason, _, _ = self._check_parameters(parameters)
        if reason is not None:
            self._counts['parameters_rejected'] += 1
            self.get_logger().warn(f'rejected parameter change '
                                   f'{[(p.name, p.value) for p in parameters]}: {reason}')
        return parameters

    def _on_set_parameters(self, parameters):
        reason, _, _ = self._check_parameters(parameters)
        if reason is not None:
            restore_types(self, parameters)
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _post_set_parameters(self, parameters):
        reason, params, changes = self._check_parameters(parameters)
        if reason is not None:
            # validated a moment ago in this same thread: unreachable
            self.get_logger().error(f'parameter change not applied: {reason}')
            return
        self._counts['parameters_accepted'] += 1
        if params is not None:
            self._model.params = params
        for name, value in changes.items():
            if name == 'publish_rate':
                self._regrid_joint_states(value)
            self._cfg[name] = value
            if name == 'real_time_factor' and self._sim_mode:
                self._make_timer()
            elif name == 'dc_slew_rate':
                self._model.drive.slew_rate = value
            elif name == 'vibrometer.noise_density':
                self._vib.noise_density = value
            elif name == 'integrator.max_step':
                self._model.max_step = value
            elif name == 'integrator.torque_step':
                self._model.torque_step = value

    def _regrid_joint_states(self, rate):
        if self._js_next == 0:
            return
        # the new grid starts at the last published sample; samples go only where the model
        # has not been yet
        t_last = self._js_t0 + (self._js_next - 1) / self._cfg['publish_rate']
        j = max(1, int(math.floor((self._model.time - t_last) * rate)))
        while t_last + j / rate <= self._model.time:
            j += 1
        self._js_t0, self._js_next = t_last, j

    # ================================================================ diagnostics
    def _publish_diagnostics(self):
        now = time.monotonic()
        wall = now - self._period_mono
        sim = self._model.time - self._period_sim
        self._rtf = sim / wall if wall > 0.0 else 0.0
        self._regime = regime.classify(self._stuck, self._ramp)
        fresh = {k: self._counts[k] - self._period_counts[k] for k in self._counts}
        self._period_counts = dict(self._counts)
        self._period_mono, self._period_sim = now, self._model.time
        self._stuck = self._ramp = 0.0

        level, problems = DiagnosticStatus.OK, []
        if fresh['integrator_errors']:
            level = DiagnosticStatus.ERROR
            problems.append(f'integrator errors ({self._last_error})')
        if self._lag > self._lag_limit():
            level = max(level, DiagnosticStatus.WARN)
            problems.append(f'{self._lag:.3f} s behind wall time')
        if fresh['overruns']:
            level = max(level, DiagnosticStatus.WARN)
            problems.append(f'{fresh["overruns"]} overruns')
        rejected = sum(fresh[k] for k in fresh if 'rejected' in k)
        if rejected:
            level = max(level, DiagnosticStatus.WARN)
            problems.append(f'{rejected} rejected inputs')
        drive = self._model.drive
        state = self._model.state
        values = {
            'time_mode': self._cfg['time_mode'],
            'sim_time_s': f'{self._model.time:.9f}',
            'real_time_factor': f'{self._rtf:.4f}',
            'target_real_time_factor': (f'{self._cfg["real_time_factor"]:g}'
                                        if self._sim_mode else '1'),
            'lag_s': f'{self._lag:.6f}',
            'overruns': self._counts['overruns'],
            'integrator_errors': self._counts['integrator_errors'],
            'rejected_drive': self._counts['drive_rejected'],
            'rejected_drive_disabled': self._counts['drive_rejected_disabled'],
            'rejected_load_torque': self._counts['load_torque_rejected'],
            'rejected_parameters': self._counts['parameters_rejected'],
            'ignored_start_up_parameters': ', '.join(self._ignored) or 'none',
            'accepted_drive': self._counts['drive_accepted'],
            'accepted_load_torque': self._counts['load_torque_accepted'],
            'accepted_parameters': self._counts['parameters_accepted'],
            'active_drive': describe_command(drive.active),
            'pending_drive': describe_command(drive.pending),
            'last_valid_drive': describe_command(self.last_command),
            'drive_state': describe_drive(drive),
            'drive_mode': drive.mode,
            'cycles_completed': drive.cycles_completed,
            'voltage_V': f'{drive.voltage_at_clock:.6g}',
            'regime': self._regime,
            'enabled': str(self._model.enabled).lower(),
            'load_torque_Nm': f'{self._model.load_torque:.6g}',
            'rotor_angle_rad': f'{state[2]:.9g}',
            'rotor_velocity_rad_s': f'{state[3]:.9g}',
        }
        status = DiagnosticStatus(
            level=level, name=f'{self.get_fully_qualified_name()}: motor',
            hardware_id=self._joint,
            message='; '.join(problems) if problems else 'running',
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        stamp = time.time_ns() if not self._sim_mode else self.stamp_ns(self._model.time)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, _NS_PER_S)
        self._diag_pub.publish(msg)


def _parser():
    parser = argparse.ArgumentParser(
        prog='sim_node', formatter_class=argparse.RawDescriptionHelpFormatter,
        description='Simulated piezoelectric stick-slip rotary motor as a ROS 2 device: '
                    'subscribes drive and load_torque, publishes joint_states, vibrometer, '
                    '/diagnostics (and /clock in time_mode sim); services ~/reset, ~/enable.',
        epilog='Settings are ROS parameters, e.g.\n'
               '  sim_node --ros-args --params-file config/motor.yaml\n'
               '  sim_node --ros-args -r __ns:=/axis1 -p time_mode:=sim '
               '-p real_time_factor:=0.0\n'
               'Model parameters: ' + ', '.join(PARAMETER_SPECS) + '.\n'
               'Node parameters: ' + ', '.join(NODE_PARAMETERS) + '.')
    return parser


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
    argv = sys.argv if args is None else list(args)
    try:
        # rcl parses the ROS arguments (and a --params-file) in both calls, and refuses them
        # with a RuntimeError, e.g. for a file it cannot open
        _parser().parse_args(remove_ros_args(args=argv)[1:])
        rclpy.init(args=argv)
    except RuntimeError as error:
        sys.stderr.write(f'sim_node: error: bad ROS arguments: {error}\n')
        return 2
    try:
        node = SimNode()
    except (ParameterError, ParameterException) as error:
        rclpy.logging.get_logger('sim_node').fatal(f'bad start-up parameters: {error}')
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
