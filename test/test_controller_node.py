"""
Tests of controller_node with sim_node as the plant: real rclpy, real Fast DDS on loopback.

conftest.py isolates the run (own ROS_DOMAIN_ID, LOCALHOST discovery); each test has its own
rclpy Context. Both nodes spin in the test's thread (``ros_helpers.Graph``), a probe node that
only listens and publishes spins in the background. sim_node runs in ``time_mode: sim`` at
real-time factor 1 (batches of 10 ms, joint states at 500 Hz, the vibrometer at a low rate to
spare the CPU), so all times below are simulated time read from the stamps.

Time bound of a move (what the settle-time assertions use)
----------------------------------------------------------
A move of distance D with a mean step s per cycle at f = 1 kHz drives for ``D / (s f)``; with
50 % margin that is ``1.5 D / (s f)``. The burst limit starts at 50 cycles and grows four-fold,
so ``n = D / s`` cycles take ``ceil(log4(3 n / 50 + 1))`` capped bursts plus 3 (short
approach, one fine cycle, a spare). Every command waits for its effect: sim_node applies a
command at its next batch boundary (<= 10 ms of simulated time at real-time factor 1), bounded
here by L = 50 ms, then the rotor must rest for ``rest_time`` (4 ms) seen at 2 ms samples. The
DC finish ramps at most 640 V at 1e4 V/s (64 ms) twice, each with the same wait, and the error
must then stay inside the window for ``settle_time`` (50 ms). The bound is the sum, counted
from the simulated time at which the target was published.
"""

import math
from pathlib import Path
import re
import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from piezo_motor_ros import controller as ctl
from piezo_motor_ros.controller_node import ControllerNode
from piezo_motor_ros.experiments import find_stall_torque, measure_step
from piezo_motor_ros.params import load_params, ParameterError
from piezo_motor_ros.sim_node import SimNode
import pytest
from rcl_interfaces.srv import DescribeParameters, SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import Graph, overrides, Recorder
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

TOL = 2e-6
LATENCY = 0.05
SIM_PARAMS = {'time_mode': 'sim', 'real_time_factor': 1.0, 'vibrometer__sample_rate': 2000.0,
              'vibrometer__bandwidth': 500.0}
CONFIG = ctl.ControllerConfig()
DONE = (ctl.SETTLED, ctl.STALLED, ctl.ERROR)
STOP = [0.0, 0.0, 0.0, 1.0, 0.0]


@pytest.fixture(scope='module')
def stall_torque():
    """Load [N·m] at which the coarse drive (480 V, 1 kHz, duty 0) stops advancing."""
    return find_stall_torque(CONFIG.coarse_amplitude, CONFIG.coarse_frequency,
                             tolerance=1e-7).stall_torque


def mean_step(direction, load=0.0):
    """Mean per-cycle step of the coarse drive along ``direction`` [rad]."""
    m = measure_step(CONFIG.coarse_amplitude, CONFIG.coarse_frequency, 0.0, direction,
                     cycles=20, load_torque=load)
    return direction * m.mean_step


def time_bound(distance, step):
    """Upper bound [s] of the simulated time from publishing a target to settled."""
    n = max(distance / step, 1.0)
    bursts = math.ceil(math.log(3.0 * n / CONFIG.first_burst_cycles + 1.0, 4.0)) + 3
    wait = LATENCY + CONFIG.rest_time + 2 * 0.002
    dc = 2 * (CONFIG.max_amplitude / CONFIG.dc_slew_rate + wait)
    return 1.5 * n / CONFIG.coarse_frequency + bursts * wait + dc + CONFIG.settle_time


def values(status):
    """Key-value pairs of a DiagnosticStatus as a dict."""
    return {kv.key: kv.value for kv in status.values}


class Rig:
    """sim_node + controller_node + a probe that commands and records."""

    def __init__(self, context, sim=None, controller=None):
        self.graph = Graph(context)
        self.sim = self.graph.add(SimNode(
            context=context, parameter_overrides=overrides(**{**SIM_PARAMS, **(sim or {})})))
        self.node = self.graph.add(ControllerNode(
            context=context, parameter_overrides=overrides(**(controller or {}))))
        self.ctl = self.node.controller
        probe = self.graph.add_background(Node('probe', context=context))
        self.probe = probe
        self.status = Recorder(probe, DiagnosticStatus, '/controller_node/status')
        self.drive = Recorder(probe, Float64MultiArray, '/drive')
        self.diagnostics = Recorder(probe, DiagnosticArray, '/diagnostics')
        self.target = probe.create_publisher(Float64, '/target', 10)
        self.load = probe.create_publisher(Float64, '/load_torque', 10)
        self.command = probe.create_publisher(JointState, '/joint_command', 10)
        self.stop = probe.create_client(Trigger, '/controller_node/stop')
        self.set_params = probe.create_client(SetParameters, '/controller_node/set_parameters')
        self.describe = probe.create_client(DescribeParameters,
                                            '/controller_node/describe_parameters')
        for pub in (self.target, self.load, self.command):
            assert self.graph.wait_for_subscribers(pub, timeout=10.0)
        # feedback flows: the controller has seen samples
        assert self.graph.spin_until(lambda: math.isfinite(self.ctl.position), timeout=10.0)

    def close(self):
        self.graph.close()

    def apply_load(self, torque):
        self.load.publish(Float64(data=float(torque)))
        assert self.graph.spin_until(lambda: self.sim.model.load_torque == torque, 10.0)
        # let the bristles take the load before the move starts
        t = self.sim.model.time
        assert self.graph.spin_until(lambda: self.sim.model.time > t + 0.02, 10.0)

    def go(self, target, timeout=30.0):
        """Publish a target and spin until the move ends; return the simulated time it took."""
        t0 = self.sim.model.time
        self.target.publish(Float64(data=float(target)))
        assert self.graph.spin_until(
            lambda: self.ctl.target == target and self.ctl.state in DONE, timeout), \
            self.ctl.status().message
        return self.ctl.status().stamp - t0

    def reported(self, state):
        """Spin until ~/status reports ``state``; return that message (or None)."""
        found = []

        def seen():
            found[:] = [m for m in self.status.msgs if values(m)['state'] == state]
            return bool(found)

        self.graph.spin_until(seen, 5.0)
        return found[-1] if found else None


@pytest.fixture
def rig(rclpy_context):
    made = []

    def make(**kwargs):
        made.append(Rig(rclpy_context, **kwargs))
        return made[-1]

    yield make
    for r in made:
        r.close()


# ------------------------------------------------------------------------------ moves
@pytest.mark.parametrize('distance', [0.1, -0.05, 1e-4])
def test_moves_settle_within_the_derived_time(rig, distance):
    r = rig()
    elapsed = r.go(distance)
    assert r.ctl.state == ctl.SETTLED, r.ctl.status().message
    assert abs(r.sim.model.state[2] - distance) <= TOL
    direction = 1 if distance > 0 else -1
    assert elapsed <= time_bound(abs(distance), mean_step(direction))
    msg = r.reported(ctl.SETTLED)
    assert msg is not None and msg.level == DiagnosticStatus.OK
    v = values(msg)
    assert abs(float(v['error'])) <= TOL
    assert float(v['target']) == pytest.approx(distance, abs=1e-12)
    assert int(v['steps_commanded']) <= abs(distance) / mean_step(direction) + 5


@pytest.mark.parametrize('distance', [0.1, -0.05, 1e-4])
def test_moves_settle_at_half_the_stall_torque(rig, stall_torque, distance):
    load = 0.5 * stall_torque
    r = rig()
    r.apply_load(load)
    start = float(r.sim.model.state[2])
    target = start + distance
    elapsed = r.go(target)
    assert r.ctl.state == ctl.SETTLED, r.ctl.status().message
    assert abs(r.sim.model.state[2] - target) <= TOL
    direction = 1 if distance > 0 else -1
    assert elapsed <= time_bound(abs(distance), mean_step(direction, load))
    assert r.reported(ctl.SETTLED) is not None


def test_above_the_stall_torque_it_reports_stalled_and_stops_within_5_s(rig, stall_torque):
    r = rig()
    r.apply_load(2.0 * stall_torque)
    elapsed = r.go(0.1, timeout=10.0)
    assert r.ctl.state == ctl.STALLED
    assert elapsed < 5.0
    msg = r.reported(ctl.STALLED)
    assert msg is not None and msg.level == DiagnosticStatus.WARN
    assert 'progress' in msg.message
    # the drive is stopped: the last command is a stop and the plant idles at 0 V
    assert r.graph.spin_until(lambda: r.drive.msgs and list(r.drive.last.data) == STOP, 5.0)
    assert r.graph.spin_until(lambda: r.sim.model.drive.mode == 'idle', 5.0)
    assert r.sim.model.time - (r.ctl.status().stamp - elapsed) < 5.0
    n = len(r.drive.msgs)
    r.graph.spin_for(0.3)
    assert len(r.drive.msgs) == n  # and it does not try again on its own


# ------------------------------------------------------------------------------ commands
def test_retarget_mid_move_goes_to_the_new_target(rig):
    r = rig()
    r.target.publish(Float64(data=0.1))
    assert r.graph.spin_until(lambda: r.sim.model.state[2] > 0.01, 10.0)
    here = float(r.sim.model.state[2])
    sent = len(r.drive.msgs)
    elapsed = r.go(-0.02)
    assert r.ctl.state == ctl.SETTLED
    assert abs(r.sim.model.state[2] + 0.02) <= TOL
    # the running burst was cut at once: the next command after the retarget is a stop
    assert list(r.drive.msgs[sent].data) == STOP
    assert elapsed <= time_bound(here + 0.02, mean_step(-1)) + LATENCY + 0.05


def test_stop_request_stops_driving_and_reports_where(rig):
    r = rig()
    r.target.publish(Float64(data=0.1))
    assert r.graph.spin_until(lambda: r.sim.model.state[2] > 0.01, 10.0)
    # the service answers once the rotor is at rest after the stop
    response = r.graph.call(r.stop, Trigger.Request())
    assert response.success
    assert r.ctl.state == ctl.IDLE
    assert list(r.drive.last.data) == STOP
    assert r.graph.spin_until(lambda: r.sim.model.drive.mode == 'idle', 5.0)
    r.graph.spin_for(0.2)
    final = float(r.sim.model.state[2])
    assert final < 0.1 - 0.01
    where = float(re.search(r'stopped by request at (\S+) rad', response.message)[1])
    assert where == pytest.approx(final, abs=1e-9)  # printed to 9 digits
    msg = r.reported(ctl.IDLE)
    assert msg is not None and 'stopped by request at' in msg.message


def test_a_stop_superseded_by_a_new_target_says_so(rig):
    r = rig()
    r.target.publish(Float64(data=0.1))
    assert r.graph.spin_until(lambda: r.sim.model.state[2] > 0.01, 10.0)
    assert r.graph.spin_until(r.stop.service_is_ready, 5.0)
    future = r.stop.call_async(Trigger.Request())
    # the stop is under way (idle, waiting for rest) when a new target comes
    assert r.graph.spin_until(lambda: r.ctl.state == ctl.IDLE, 5.0)
    r.target.publish(Float64(data=0.05))
    assert r.graph.spin_until(future.done, 10.0)
    response = future.result()
    # not "success, moving to 0.05 rad": the rotor never came to rest idle
    assert not response.success
    assert response.message.startswith('stop superseded by a new target')
    assert 'moving to 0.05 rad' in response.message
    assert r.graph.spin_until(lambda: r.ctl.state in DONE, 30.0)
    assert r.ctl.state == ctl.SETTLED


def test_target_outside_the_soft_limits_is_rejected(rig):
    r = rig(controller={'soft_limit_lower': -0.2, 'soft_limit_upper': 0.2})
    r.target.publish(Float64(data=0.5))

    def rejected():
        return any('rejected target' in m.message for m in r.status.msgs)

    assert r.graph.spin_until(rejected, 5.0)
    msg = [m for m in r.status.msgs if 'rejected target' in m.message][-1]
    assert 'soft limits' in msg.message and '0.5' in msg.message
    assert r.ctl.state == ctl.IDLE
    assert not r.drive.msgs
    # a valid target still works afterwards
    r.go(0.01)
    assert r.ctl.state == ctl.SETTLED


def test_joint_command_positions_the_configured_joint(rig):
    r = rig()
    t0 = r.sim.model.time
    r.command.publish(JointState(name=['other', 'piezo_rotor'], position=[5.0, -0.01]))
    assert r.graph.spin_until(lambda: r.ctl.state == ctl.SETTLED, 10.0)
    assert abs(r.sim.model.state[2] + 0.01) <= TOL
    assert r.ctl.status().stamp - t0 <= time_bound(0.01, mean_step(-1))


def test_stale_joint_states_stop_the_drive_and_report_error(rig):
    r = rig()
    r.target.publish(Float64(data=0.1))
    assert r.graph.spin_until(lambda: r.ctl.state == ctl.MOVING and r.drive.msgs, 10.0)
    r.graph.remove(r.sim)
    assert r.graph.spin_until(lambda: r.ctl.state == ctl.ERROR, 5.0)
    msg = r.reported(ctl.ERROR)
    assert msg is not None and msg.level == DiagnosticStatus.ERROR
    assert 'joint_states' in msg.message and 'feedback_timeout' in msg.message
    assert r.graph.spin_until(lambda: list(r.drive.last.data) == STOP, 5.0)


def test_a_slow_step_table_simulation_is_not_taken_for_stale_feedback(rig):
    # at 1 Hz the new step table takes seconds to simulate inside the parameter callback,
    # while no joint_states can be read: the settled hold must survive it
    r = rig()
    r.go(0.01)
    assert r.ctl.state == ctl.SETTLED
    result = r.node.set_parameters_atomically([Parameter('coarse_frequency', value=1.0)])
    assert result.successful, result.reason
    assert r.ctl.estimator.table.frequency == 1.0
    r.graph.spin_for(1.0)
    assert r.ctl.state == ctl.SETTLED, r.ctl.status().message
    # and the watchdog still watches
    r.graph.remove(r.sim)
    assert r.graph.spin_until(lambda: r.ctl.state == ctl.ERROR, 5.0)
    assert 'feedback_timeout' in r.ctl.status().message


# ------------------------------------------------------------------------------ interfaces
def test_an_int_for_a_float_parameter_keeps_it_a_double_even_when_refused(rclpy_context):
    # with dynamic typing rclpy retyped the descriptor INTEGER before the node refused the value
    node = ControllerNode(context=rclpy_context)
    try:
        result, = node.set_parameters([Parameter('status_rate', value=100000)])
        assert not result.successful
        assert node.describe_parameter('status_rate').type == Parameter.Type.DOUBLE.value
        result, = node.set_parameters([Parameter('status_rate', value=5)])
        assert result.successful
        assert node.get_parameter('status_rate').value == 5.0
        assert node.get_parameter('status_rate').type_ == Parameter.Type.DOUBLE
    finally:
        node.destroy_node()
    # an int start-up value too (-p status_rate:=20), read-only model ones included
    node = ControllerNode(context=rclpy_context, parameter_overrides=[
        Parameter('status_rate', value=20), Parameter('k_theta', value=300)])
    try:
        for name in ('status_rate', 'k_theta'):
            assert node.get_parameter(name).type_ == Parameter.Type.DOUBLE, name
            assert node.describe_parameter(name).type == Parameter.Type.DOUBLE.value, name
    finally:
        node.destroy_node()


def test_a_refused_change_of_the_wrong_type_names_it_and_keeps_the_type(rclpy_context):
    # rclpy's own type check named neither the value nor the range, and with dynamic typing
    # it retyped the stored descriptor before the node refused the value
    node = ControllerNode(context=rclpy_context)
    try:
        for name, held, value, words in (
                ('stall_bursts', Parameter.Type.INTEGER, 3.5,
                 "'stall_bursts' = 3.5 is not a whole number: must be an integer >= 1 and <= "
                 '100'),
                ('max_burst_cycles', Parameter.Type.INTEGER, 'lots',
                 "'max_burst_cycles' = 'lots' has the wrong type str: must be an integer"),
                ('joint_name', Parameter.Type.STRING, 7,
                 "'joint_name' = 7: must be a non-empty string"),
                ('tolerance', Parameter.Type.DOUBLE, 'fine', "'tolerance' = 'fine' has the "
                 'wrong type str: must be >= 1e-09 and <= 0.1 rad'),
                ('tolerance', Parameter.Type.DOUBLE, None, "'tolerance' = None")):
            before = node.get_parameter(name).value
            result, = node.set_parameters([Parameter(name, value=value)])
            assert not result.successful and words in result.reason, (name, result.reason)
            assert node.describe_parameter(name).type == held.value, (name, value)
            assert node.get_parameter(name).value == before
        # a whole number for an integer setting is that integer
        result, = node.set_parameters([Parameter('stall_bursts', value=4.0)])
        assert result.successful, result.reason
        assert node.get_parameter('stall_bursts').type_ == Parameter.Type.INTEGER
        assert node.get_parameter('stall_bursts').value == 4
        assert node.controller.config.stall_bursts == 4
    finally:
        node.destroy_node()


def test_start_up_parameters_neither_node_declares_are_named_as_ignored(rclpy_context):
    # typos, next to sim_node keys (and a QoS override) a shared params file holds for it
    node = ControllerNode(context=rclpy_context, parameter_overrides=overrides(**{
        'tolerence': 1e-6, 'coarse_frequncy': 500.0, 'publish_rate': 1000.0,
        'vibrometer__sample_rate': 1e4, 'qos_overrides./joint_states.publisher.depth': 600,
        'tolerance': 3e-6}))
    try:
        assert node.ignored_parameters == ('coarse_frequncy', 'tolerence')
        assert node.controller.config.tolerance == 3e-6
        values = {kv.key: kv.value for kv in node._diagnostic_status().values}
        assert values['ignored_start_up_parameters'] == 'coarse_frequncy, tolerence'
    finally:
        node.destroy_node()


def test_parameters_have_ranges_and_are_validated(rig):
    r = rig()
    req = DescribeParameters.Request(names=['tolerance', 'stall_bursts', 'k_theta'])
    tol, bursts, k = r.graph.call(r.describe, req).descriptors
    assert tol.floating_point_range[0].from_value == ctl.CONFIG_SPECS['tolerance'].minimum
    assert '[rad]' in tol.description
    assert bursts.integer_range[0].to_value == 100
    assert k.read_only

    def set_params(**kw):
        req = SetParameters.Request(
            parameters=[Parameter(n, value=v).to_parameter_msg() for n, v in kw.items()])
        return r.graph.call(r.set_params, req).results[0]

    bad = set_params(coarse_amplitude=700.0)
    assert not bad.successful
    assert 'coarse_amplitude' in bad.reason and 'max_amplitude' in bad.reason
    assert r.ctl.config.coarse_amplitude == 480.0
    good = set_params(tolerance=1e-6)
    assert good.successful, good.reason
    assert r.ctl.config.tolerance == 1e-6
    # integers are taken for floating-point settings, other types are not
    assert set_params(settle_time=1).successful
    assert r.ctl.config.settle_time == 1.0
    text = set_params(tolerance='tight')
    assert not text.successful and 'tolerance' in text.reason
    assert not set_params(feedback_timeout=100.0).successful


def test_status_goes_to_diagnostics(rig):
    r = rig()
    r.go(0.001)
    name = '/controller_node: piezo_rotor'

    def seen():
        return any(s.name == name and values(s)['state'] == ctl.SETTLED
                   for a in r.diagnostics.msgs for s in a.status)

    assert r.graph.spin_until(seen, 5.0)


def test_starts_with_the_shared_params_file(rclpy_context):
    # config/motor.yaml (/** wildcard) is sim_node's file: the controller takes the model,
    # joint_name, max_frequency and dc_slew_rate from it and ignores the sim-only keys
    path = Path(__file__).resolve().parent.parent / 'config' / 'motor.yaml'
    node = ControllerNode(context=rclpy_context, cli_args=['--ros-args', '--params-file',
                                                           str(path)])
    try:
        expected = load_params(path)
        assert node.get_parameter('k_theta').value == expected.k_theta
        assert node.get_parameter('joint_name').value == 'piezo_rotor'
        c = node.controller.config
        assert c.dc_slew_rate == 1e4 and c.max_frequency == 20000.0
        assert node.controller.estimator.dc_gain == pytest.approx(
            expected.delta / expected.k_theta)
    finally:
        node.destroy_node()


# ------------------------------------------------------------------------------ review fixes
@pytest.mark.parametrize('name, value, needle', [
    ('status_rate', 0, "'status_rate' = 0 is out of range: must be >= 0.1 and <= 1000 Hz"),
    ('status_rate', -5, "'status_rate' = -5 is out of range"),
    ('feedback_timeout', 1000, "'feedback_timeout' = 1000 is out of range: must be >= 0.01 and"
                               ' <= 60 s'),
    ('feedback_timeout', 0, "'feedback_timeout' = 0 is out of range"),
    ('feedback_timeout', 'abc', "'feedback_timeout' = 'abc' is not a number"),
    ('joint_name', '', "'joint_name' = '': must be a non-empty string"),
    ('max_amplitude', 1000.0, "max_amplitude = 1000 V is above the motor's max_voltage = 640 V"),
    ('coarse_duty', 0.5, 'coarse_duty = 0.5'),
])
def test_bad_start_up_parameters_are_refused_naming_them(rclpy_context, name, value, needle):
    # the same checks as `ros2 param set` (integers for floating-point parameters included)
    with pytest.raises(ParameterError) as err:
        ControllerNode(context=rclpy_context, parameter_overrides=[Parameter(name, value=value)])
    assert name in err.value.name
    assert needle in str(err.value)


@pytest.mark.parametrize('arg, needle', [
    ('status_rate:=0', "parameter 'status_rate' = 0 is out of range: must be >= 0.1 and <= 1000 "
                       'Hz'),
    ('feedback_timeout:=abc', "parameter 'feedback_timeout' = 'abc' is not a number"),
])
def test_bad_start_up_parameters_end_the_process_with_a_fatal_message(arg, needle):
    proc = subprocess.run(
        [sys.executable, '-m', 'piezo_motor_ros.controller_node', '--ros-args', '-p', arg],
        stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=60)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 1, out
    assert '[FATAL]' in out and f'bad start-up parameters: {needle}' in out
    assert 'Traceback' not in out


def test_coarse_drive_and_amplitude_changes_are_checked_against_the_model(rclpy_context):
    node = ControllerNode(context=rclpy_context)
    try:
        def reason(**kw):
            result = node.set_parameters_atomically([Parameter(n, value=v)
                                                     for n, v in kw.items()])
            return None if result.successful else result.reason

        # a duty whose step table has no step, a frequency at which backward bursts go forward
        text = reason(coarse_duty=0.5)
        assert 'coarse_duty = 0.5' in text and 'cannot position' in text
        assert 'rad forward' in text and 'rad backward' in text
        text = reason(max_frequency=20000.0, coarse_frequency=5000.0)
        assert 'coarse_frequency = 5000 Hz' in text
        # amplitudes the driver would refuse
        text = reason(max_amplitude=1000.0)
        assert 'max_amplitude = 1000 V' in text and 'max_voltage = 640 V' in text
        c = node.controller.config
        assert (c.coarse_duty, c.coarse_frequency, c.max_amplitude) == (0.0, 1000.0, 640.0)
        assert node.controller.estimator.table.duty == 0.0
        # a working drive is taken, with its own step table
        assert reason(coarse_frequency=2000.0) is None
        assert node.controller.config.coarse_frequency == 2000.0
        assert node.controller.estimator.table.frequency == 2000.0
    finally:
        node.destroy_node()


def test_a_soft_limit_tightened_mid_move_stops_it(rig):
    r = rig()
    r.target.publish(Float64(data=0.3))
    assert r.graph.spin_until(lambda: r.sim.model.state[2] > 0.02, 10.0)
    req = SetParameters.Request(
        parameters=[Parameter('soft_limit_upper', value=0.05).to_parameter_msg()])
    assert r.graph.call(r.set_params, req).results[0].successful
    assert r.graph.spin_until(lambda: r.ctl.state == ctl.ERROR, 5.0)
    msg = r.reported(ctl.ERROR)
    assert msg is not None and msg.level == DiagnosticStatus.ERROR
    assert 'soft_limit_upper = 0.05 rad' in msg.message and '0.3 rad' in msg.message
    assert r.graph.spin_until(lambda: list(r.drive.last.data) == STOP, 5.0)
    assert r.graph.spin_until(lambda: r.sim.model.drive.mode == 'idle', 5.0)
    assert r.sim.model.state[2] < 0.05


def test_a_restarted_sim_node_is_a_new_time_base(rig):
    r = rig()
    r.go(0.005)
    assert r.ctl.state == ctl.SETTLED
    t_old = r.ctl.status().stamp
    # sim_node restarts in sim time: its stamps start again from 0
    r.graph.remove(r.sim)
    r.sim = r.graph.add(SimNode(context=r.probe.context,
                                parameter_overrides=overrides(**SIM_PARAMS)))
    assert r.graph.spin_until(lambda: r.ctl.state == ctl.ERROR, 10.0)
    msg = r.reported(ctl.ERROR)
    assert msg is not None and 'time went back from' in msg.message
    assert r.ctl.status().stamp < t_old
    # the new samples are taken, and a new target works
    r.go(0.002)
    assert r.ctl.state == ctl.SETTLED, r.ctl.status().message
    assert abs(r.sim.model.state[2] - 0.002) <= TOL


@pytest.mark.parametrize('module', ['piezo_motor_ros.controller_node', 'piezo_motor_ros.sim_node'])
def test_a_params_file_rcl_cannot_open_exits_2_with_a_message(module, tmp_path):
    missing = tmp_path / 'missing.yaml'
    proc = subprocess.run(
        [sys.executable, '-m', module, '--ros-args', '--params-file', str(missing)],
        stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=60, cwd=tmp_path)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2, out
    assert 'error: bad ROS arguments' in out and str(missing) in out
    assert 'Traceback' not in out
