"""
``sim_node`` over real rclpy and Fast DDS on loopback, in this run's own ROS domain.

The reference for the motion is the physics core itself (:class:`MotorModel` run directly for
the same drive). Simulated-time runs use ``time_mode: sim`` with ``real_time_factor: 0`` (fast
and reproducible); the stream and fuzz tests run in wall mode, which is what they are about.
Listeners spin in a background thread (see ros_helpers), the nodes under test in this thread.
"""

import math
from pathlib import Path
import signal
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from piezo_motor_ros.drive import DriveCommand
from piezo_motor_ros.model import MotorModel
from piezo_motor_ros.params import load_params, MotorParams, ParameterError, read_ros_parameters
from piezo_motor_ros.sim_node import MAX_BATCHES_PER_CALLBACK, MAX_PUBLISH_RATE, SimNode
from piezo_motor_ros.vibrometer import decode_chunks, parse_chunk
import pytest
from rcl_interfaces.msg import Log
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.exceptions import InvalidHandle, ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import best_effort_qos, Graph, overrides, Recorder, reliable_qos
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import SetBool, Trigger

FORWARD = {'drive__amplitude': 480.0, 'drive__frequency': 100.0, 'drive__duty': 0.0}
# a light vibrometer where the test is not about it
LIGHT_VIB = {'vibrometer__sample_rate': 10000.0, 'vibrometer__bandwidth': 2000.0}
SIM = {'time_mode': 'sim', 'real_time_factor': 0.0}


@pytest.fixture
def graph(rclpy_context):
    g = Graph(rclpy_context)
    yield g
    g.close()


def _ns(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _latest_ns(states):
    """Stamp of the latest joint state received, -1 before the first."""
    last = states.last
    return -1 if last is None else _ns(last)


def _sim_node(graph, namespace='', **params):
    return graph.add(SimNode(context=graph.context, namespace=namespace,
                             parameter_overrides=overrides(**params)))


def _probe(graph, name='probe'):
    return graph.add_background(Node(name, context=graph.context))


def _wait_matched(publisher, count=1, timeout=10.0):
    """Wait for discovery without spinning the node under test (its timer must not run)."""
    deadline = time.monotonic() + timeout
    while publisher.get_subscription_count() < count:
        assert time.monotonic() < deadline, f'{publisher.topic_name} found no subscriber'
        time.sleep(0.01)


def _joint_at(states, t_ns):
    for msg in states.msgs:
        if _ns(msg) == t_ns:
            return msg
    raise AssertionError(f'no joint state stamped {t_ns} ns')


def _reference_angle(direction=1, load=0.0, t_end=1.0):
    model = MotorModel(MotorParams())
    model.load_torque = load
    model.command(DriveCommand(480.0, 100.0, 0.0, direction, 0))
    return float(model.advance(t_end).theta_rotor[-1])


def _diagnostics(recorder, node_name):
    """Key-value dict of the latest status of a node."""
    for msg in reversed(recorder.msgs):
        for status in msg.status:
            if status.name == f'{node_name}: motor':
                return {kv.key: kv.value for kv in status.values}
    return None


# ------------------------------------------------------------------ motion
@pytest.mark.parametrize('direction,load', [(1, 0.0), (-1, 0.0), (1, 1e-5)],
                         ids=['forward', 'reverse', 'loaded'])
def test_joint_advances_as_the_physics_core_predicts(graph, direction, load):
    probe = _probe(graph)
    states = Recorder(probe, JointState, '/joint_states')
    node = _sim_node(graph, **SIM, **FORWARD, **LIGHT_VIB, drive__direction=direction,
                     load_torque=load)
    _wait_matched(node._js_pub)
    assert graph.spin_until(lambda: _latest_ns(states) >= 1_000_000_000, 60.0)
    msg = _joint_at(states, 1_000_000_000)
    assert msg.name == ['piezo_rotor', 'piezo_rotor_stator']
    angle = msg.position[0]
    expected = _reference_angle(direction, load)
    forward = _reference_angle()
    assert angle == pytest.approx(expected, rel=0.02)
    assert forward > 0.02  # 0.044 rad in 1 s: a real motion, not noise
    if direction == -1:
        assert angle == pytest.approx(-forward, rel=0.02)
    if load:
        assert 0.0 < angle < 0.9 * forward  # stall is near 1.8e-5 N·m


def _mean_velocity(states, t0_ns, t1_ns):
    a, b = _joint_at(states, t0_ns), _joint_at(states, t1_ns)
    return (b.position[0] - a.position[0]) / ((t1_ns - t0_ns) * 1e-9)


def test_drive_and_load_topics_move_reverse_and_slow_the_joint(graph):
    probe = _probe(graph)
    states = Recorder(probe, JointState, '/joint_states')
    drive = probe.create_publisher(Float64MultiArray, '/drive', best_effort_qos())
    load = probe.create_publisher(Float64, '/load_torque', reliable_qos(10))
    node = _sim_node(graph, **SIM, **LIGHT_VIB)
    _wait_matched(node._js_pub)
    assert graph.wait_for_subscribers(drive) and graph.wait_for_subscribers(load)

    def measure(publish, key):
        before = node.counts[key]
        publish()
        assert graph.spin_until(lambda: node.counts[key] > before, 10.0)
        # the change applies at the end of the running 10 ms period: skip 0.1 s, then measure
        start = (int(node.model.time * 500) + 50) * 2_000_000
        end = start + 200_000_000
        assert graph.spin_until(lambda: _latest_ns(states) >= end, 60.0)
        return _mean_velocity(states, start, end)

    forward = measure(lambda: drive.publish(Float64MultiArray(data=[480.0, 100.0, 0.0, 1.0])),
                      'drive_accepted')
    # the physics core's mean speed: its advance over whole periods
    step = _reference_angle(t_end=0.3) - _reference_angle(t_end=0.1)
    assert forward == pytest.approx(step / 0.2, rel=0.05)
    slowed = measure(lambda: load.publish(Float64(data=1e-5)), 'load_torque_accepted')
    assert 0.0 < slowed < 0.9 * forward
    reverse = measure(lambda: drive.publish(Float64MultiArray(data=[480.0, 100.0, 0.0, -1.0])),
                      'drive_accepted')
    assert reverse < -0.5 * forward


def test_in_wall_mode_a_drive_takes_effect_only_after_it_was_sent(graph):
    # The model runs up to a batch (10 ms) behind wall time; a command applied at the model's
    # time started its sawtooth in a period that ended before the command was published
    # (measured before the fix: the first sample with voltage stamped 2-8 ms before it).
    probe = _probe(graph)
    states = Recorder(probe, JointState, '/joint_states')
    drive = probe.create_publisher(Float64MultiArray, '/drive', reliable_qos(10))
    # 2 kHz: a Python subscriber keeps up with it (not always with 10 kHz)
    node = _sim_node(graph, publish_rate=2000.0, **LIGHT_VIB)
    assert graph.wait_for_subscribers(drive)
    leads = []
    for trial in range(6):
        # different phases of the publish time inside the node's 10 ms batches
        graph.spin_for(0.1 + 0.0037 * trial)
        # the probe has taken the samples up to now (the last burst's included)
        now = time.time_ns()
        assert graph.spin_until(lambda: _latest_ns(states) >= now, 10.0)
        n0 = len(states.msgs)
        accepted = node.counts['drive_accepted']
        sent = time.time_ns()
        # one 10 ms period: the voltage rises from the period's start
        drive.publish(Float64MultiArray(data=[480.0, 100.0, 0.0, 1.0, 1.0]))
        assert graph.spin_until(lambda: node.counts['drive_accepted'] > accepted, 10.0)
        assert graph.spin_until(
            lambda: any(m.effort[1] > 0.0 for m in states.msgs[n0:]), 10.0)
        first = next(_ns(m) for m in states.msgs[n0:] if m.effort[1] > 0.0)
        leads.append((first - sent) * 1e-6)
        graph.spin_for(0.02)  # the burst ends, back at 0 V
    # 0.1 ms of slack for the two clocks behind the stamps (system time at start-up plus
    # the steady clock since) and the system time read here
    assert min(leads) > -0.1, f'effect before the command [ms after sending]: {leads}'


def test_enable_and_reset_services(graph):
    probe = _probe(graph)
    enable = probe.create_client(SetBool, '/sim_node/enable')
    reset = probe.create_client(Trigger, '/sim_node/reset')
    drive = probe.create_publisher(Float64MultiArray, '/drive', reliable_qos(10))
    node = _sim_node(graph, **SIM, **FORWARD, **LIGHT_VIB)
    assert graph.spin_until(lambda: node.model.time >= 0.2)
    assert graph.call(enable, SetBool.Request(data=False)).success
    assert graph.spin_until(lambda: node.model.drive.mode == 'idle', 10.0)
    assert node.model.drive.voltage_at_clock == 0.0
    graph.wait_for_subscribers(drive)
    drive.publish(Float64MultiArray(data=[480.0, 100.0, 0.0, 1.0]))
    assert graph.spin_until(lambda: node.counts['drive_rejected_disabled'] == 1, 10.0)
    assert node.model.drive.active is None
    assert graph.call(enable, SetBool.Request(data=True)).success
    drive.publish(Float64MultiArray(data=[480.0, 100.0, 0.0, 1.0]))
    assert graph.spin_until(lambda: node.counts['drive_accepted'] == 1, 10.0)
    assert graph.spin_until(lambda: node.model.state[2] > 0.02, 30.0)
    response = graph.call(reset, Trigger.Request())
    assert response.success
    # at rest at 0 (the model ran on for a few batches while the response came back)
    assert abs(node.model.state[2]) < 1e-12 and node.model.drive.mode == 'idle'


def _warnings(logs, start):
    """Texts of the sim node's /rosout messages that start with ``start``."""
    return [m.msg for m in list(logs.msgs) if m.name == 'sim_node' and m.msg.startswith(start)]


def _stamps(states):
    return np.array([_ns(m) for m in list(states.msgs)])


def _inject_infinite_period(model):
    """
    Put the drive in a state that validation no longer lets in: 480 V at 1e-310 Hz.

    From a DC hold the drive first ramps to 0 V, then its period 1/f is inf and the period grid
    NaN, so it raises part-way through the next window, after moving its clock over the ramp.
    """
    model.drive._start(DriveCommand(480.0, 1e-310, 0.0, 1, 0))


@pytest.mark.filterwarnings('ignore:invalid value:RuntimeWarning')
def test_model_advance_is_all_or_nothing_and_reset_realigns_the_drive():
    model = MotorModel(MotorParams())
    model.command(DriveCommand(50.0, 0.0))
    model.advance(0.1)
    _inject_infinite_period(model)
    drive = model.drive

    def snapshot():
        return (model.time, model.state.tolist(), drive.time, drive.mode,
                drive.voltage_at_clock, drive.active)

    before = snapshot()
    with pytest.raises(Exception):  # noqa: B017 -- whatever the drive raises, nothing changes
        model.advance(0.11, np.linspace(0.1, 0.11, 11))
    assert snapshot() == before and drive.time == 0.1
    model.stop()  # what the node does on a failure: from the restored 50 V, ramp to 0 V
    traj = model.advance(0.2, np.linspace(0.1, 0.2, 101))
    assert np.all(np.isfinite(traj.voltage)) and traj.voltage[0] == 50.0
    assert (model.time, drive.time, drive.mode) == (0.2, 0.2, 'idle')
    # a drive advanced outside the model: refused, and reset() brings it back to the model time
    drive.segments_until(0.25)
    with pytest.raises(RuntimeError, match='not at the model time'):
        model.advance(0.3)
    assert model.time == 0.2
    model.reset()
    assert drive.time == 0.2 and drive.mode == 'idle'
    traj = model.advance(0.3, [0.2, 0.3])
    assert model.time == 0.3 and np.all(np.abs(traj.theta_rotor) < 1e-12)  # at rest


def test_drive_without_a_finite_period_or_an_int32_burst_is_rejected(graph):
    probe = _probe(graph)
    logs = Recorder(probe, Log, '/rosout')
    states = Recorder(probe, JointState, '/joint_states')
    drive = probe.create_publisher(Float64MultiArray, '/drive', reliable_qos(10))
    node = _sim_node(graph, **SIM, **LIGHT_VIB, drive__amplitude=50.0)  # DC hold at 50 V
    _wait_matched(node._js_pub)
    assert graph.wait_for_subscribers(drive)
    assert graph.spin_until(lambda: node.model.time >= 0.1)
    frequency = ', allowed: 0 (DC hold) or >= 0.001 Hz and <= 20000 Hz; '
    cycles = ', allowed: an integer >= 0 and <= 2147483647 (0 = continuous); '
    for data, expected in (([480.0, 1e-310, 0.0, 1.0], 'frequency = 1e-310' + frequency),
                           ([480.0, 5e-324, 0.0, 1.0], 'frequency = 5e-324' + frequency),
                           ([480.0, 100.0, 0.0, 1.0, 2.0 ** 31],
                            'cycles = 2147483648.0' + cycles)):
        count = node.counts['drive_rejected']
        drive.publish(Float64MultiArray(data=data))
        assert graph.spin_until(lambda: node.counts['drive_rejected'] == count + 1, 10.0), data
        assert graph.spin_until(lambda: len(_warnings(logs, 'rejected drive')) == count + 1)
        assert _warnings(logs, 'rejected drive')[-1] == (
            f'rejected drive command: {expected}the drive keeps holding 50 V (DC)')
    assert node.counts['drive_accepted'] == 0
    t = node.model.time
    assert graph.spin_until(lambda: _latest_ns(states) >= (t + 0.2) * 1e9, 30.0)
    assert node.counts['integrator_errors'] == 0
    assert (node.model.drive.mode, node.model.drive.voltage_at_clock) == ('dc', 50.0)
    np.testing.assert_array_equal(np.diff(_stamps(states)), 2_000_000)
    # the longest burst the drive.cycles parameter allows is fine on the topic too
    drive.publish(Float64MultiArray(data=[480.0, 100.0, 0.0, 1.0, 2.0 ** 31 - 1]))
    assert graph.spin_until(lambda: node.counts['drive_accepted'] == 1, 10.0)
    assert node.last_command.cycles == 2 ** 31 - 1


@pytest.mark.filterwarnings('ignore:invalid value:RuntimeWarning')
def test_a_drive_failing_mid_batch_leaves_the_model_consistent_and_reset_recovers(graph):
    probe = _probe(graph)
    logs = Recorder(probe, Log, '/rosout')
    states = Recorder(probe, JointState, '/joint_states')
    chunks = Recorder(probe, Float64MultiArray, '/vibrometer')
    drive = probe.create_publisher(Float64MultiArray, '/drive', reliable_qos(10))
    reset = probe.create_client(Trigger, '/sim_node/reset')
    node = _sim_node(graph, **SIM, **LIGHT_VIB, drive__amplitude=50.0)
    model = node.model
    _wait_matched(node._js_pub)
    assert graph.wait_for_subscribers(drive)
    assert graph.spin_until(lambda: model.time >= 0.1)
    _inject_infinite_period(model)
    t_fail = model.time
    # one failure: the drive is restored, stopped from 50 V, and the next batches run
    assert graph.spin_until(lambda: model.time >= t_fail + 0.2, 30.0)
    assert node.counts['integrator_errors'] == 1
    assert model.drive.time == model.time and model.drive.mode == 'idle'
    assert graph.spin_until(lambda: _warnings(logs, 'integrator failed'))
    assert 'the model is unchanged, drive stopped' in _warnings(logs, 'integrator failed')[0]
    drive.publish(Float64MultiArray(data=[480.0, 100.0, 0.0, 1.0]))
    assert graph.spin_until(lambda: node.counts['drive_accepted'] == 1, 10.0)
    assert graph.spin_until(lambda: model.state[2] > 0.005, 30.0)
    # the drive clock moved away from the physics outside the model: ~/reset realigns them
    model.drive.segments_until(model.time + 0.05)
    errors = node.counts['integrator_errors']
    assert graph.spin_until(lambda: node.counts['integrator_errors'] > errors, 10.0)
    assert graph.call(reset, Trigger.Request()).success
    t_reset, errors = model.time, node.counts['integrator_errors']
    assert graph.spin_until(lambda: _latest_ns(states) >= (t_reset + 0.1) * 1e9, 30.0)
    assert node.counts['integrator_errors'] == errors
    assert model.drive.time == model.time and abs(model.state[2]) < 1e-9
    # not one sample lost or stamped for a time that was not simulated
    stamps = _stamps(states)
    assert stamps[0] == 0
    np.testing.assert_array_equal(np.diff(stamps), 2_000_000)
    graph.spin_for(0.1)
    series = decode_chunks(list(chunks.msgs))
    assert series.gaps.shape == (0, 2) and series.duplicates == 0
    assert series.index[0] == 0


def test_load_torque_topic_takes_only_the_parameter_range(graph):
    probe = _probe(graph)
    logs = Recorder(probe, Log, '/rosout')
    load = probe.create_publisher(Float64, '/load_torque', reliable_qos(10))
    node = _sim_node(graph, **SIM, **FORWARD, **LIGHT_VIB)
    assert graph.wait_for_subscribers(load)
    load.publish(Float64(data=1e-5))
    assert graph.spin_until(lambda: node.counts['load_torque_accepted'] == 1, 10.0)
    for n, value in enumerate((2.0, -1.5, 1e300, 1e308, -math.inf, math.nan), start=1):
        load.publish(Float64(data=value))
        assert graph.spin_until(lambda: node.counts['load_torque_rejected'] == n, 10.0), value
        assert graph.spin_until(lambda: len(_warnings(logs, 'rejected load')) == n)
        assert _warnings(logs, 'rejected load')[-1] == (
            f'rejected load torque: load_torque = {value!r}, allowed: >= -1 and <= 1 N·m; '
            'the load torque stays 1e-05 N·m')
        assert node.model.load_torque == 1e-5
    assert node.counts['load_torque_accepted'] == 1
    t = node.model.time
    assert graph.spin_until(lambda: node.model.time >= t + 0.5, 30.0)
    assert node.counts['integrator_errors'] == 0
    # the last valid load slows the joint, no more (the rejected ones would run it away)
    assert 0.0 < node.model.state[2] < _reference_angle(t_end=node.model.time)


def test_new_dc_slew_rate_applies_to_the_ramp_in_progress(graph):
    probe = _probe(graph)
    states = Recorder(probe, JointState, '/joint_states')
    drive = probe.create_publisher(Float64MultiArray, '/drive', reliable_qos(10))
    node = _sim_node(graph, **SIM, **LIGHT_VIB, publish_rate=1000.0, dc_slew_rate=1000.0)
    _wait_matched(node._js_pub)
    assert graph.wait_for_subscribers(drive)
    drive.publish(Float64MultiArray(data=[600.0, 0.0, 0.0, 1.0]))  # 0.6 s at 1000 V/s
    assert graph.spin_until(lambda: node.counts['drive_accepted'] == 1, 10.0)
    t_command = node.model.time
    assert graph.spin_until(lambda: node.model.time >= t_command + 0.1)
    t_change, v_change = node.model.time, node.model.drive.voltage_at_clock
    assert node.model.drive.mode == 'ramp' and 50.0 < v_change < 550.0
    assert node.set_parameters([Parameter('dc_slew_rate', value=1e6)])[0].successful
    assert node.model.drive.voltage_at_clock == v_change
    k = round(t_change * 1000)  # the 1 ms joint-state grid meets the 10 ms batch grid here
    assert graph.spin_until(lambda: _latest_ns(states) >= (k + 2) * 1_000_000, 30.0)
    delta = node.model.params.delta

    def volts(j):
        return _joint_at(states, j * 1_000_000).effort[1] / delta

    # continuous at the change, at 600 V (500 V / 1e6 V/s < 1 ms) one sample later
    assert volts(k) == pytest.approx(v_change, rel=1e-9)
    assert volts(k + 1) == pytest.approx(600.0, rel=1e-12)
    assert node.model.drive.mode == 'dc'


def test_rejection_warnings_and_diagnostics_tell_what_the_drive_does_now(graph):
    probe = _probe(graph)
    logs = Recorder(probe, Log, '/rosout')
    diagnostics = Recorder(probe, DiagnosticArray, '/diagnostics')
    drive = probe.create_publisher(Float64MultiArray, '/drive', reliable_qos(10))
    reset = probe.create_client(Trigger, '/sim_node/reset')
    enable = probe.create_client(SetBool, '/sim_node/enable')
    node = _sim_node(graph, **SIM, **FORWARD, **LIGHT_VIB)
    assert graph.wait_for_subscribers(drive)

    def command(data, key='drive_accepted'):
        count = node.counts[key]
        drive.publish(Float64MultiArray(data=data))
        assert graph.spin_until(lambda: node.counts[key] == count + 1, 10.0), data

    def rejection(data=(480.0, 100.0, 2.0, 1.0), key='drive_rejected'):  # duty 2
        count = len(_warnings(logs, 'rejected drive'))
        command(list(data), key)
        assert graph.spin_until(lambda: len(_warnings(logs, 'rejected drive')) > count)
        return _warnings(logs, 'rejected drive')[-1]

    def diagnosed():
        count = len(diagnostics.msgs)
        assert graph.spin_until(lambda: len(diagnostics.msgs) > count, 5.0)
        values = _diagnostics(diagnostics, '/sim_node')
        return values['last_valid_drive'], values['drive_state']

    forward = '480 V, 100 Hz, duty 0, direction +1, continuous'
    idle = 'the drive stays idle (0 V)'
    assert rejection().endswith('; the drive keeps running ' + forward)
    assert diagnosed() == (forward, 'the drive keeps running ' + forward)
    assert graph.call(reset, Trigger.Request()).success
    assert rejection().endswith('; ' + idle)
    assert node.last_command is None and diagnosed() == ('none', idle)
    # the end of a burst
    command([480.0, 100.0, 0.0, -1.0, 3.0])
    assert graph.spin_until(lambda: node.model.drive.mode == 'idle', 10.0)
    assert node.model.drive.cycles_completed == 3
    assert rejection().endswith('; ' + idle) and node.last_command is None
    # a DC hold, then the output switched off
    command([100.0, 0.0, 0.0, 1.0])
    assert graph.spin_until(lambda: node.model.drive.mode == 'dc', 10.0)
    assert rejection().endswith('; the drive keeps holding 100 V (DC)')
    # a DC hold has no period: a burst of one is refused, and what it cannot use is said
    assert rejection([300.0, 0.0, 0.0, -1.0, 50.0]) == (
        'rejected drive command: cycles = 50.0, allowed: 0 for a DC hold (frequency 0); the '
        'drive keeps holding 100 V (DC)')
    command([100.0, 0.0, 0.25, -1.0])
    assert graph.spin_until(lambda: _warnings(logs, 'drive [100.0, 0.0, 0.25, -1.0]'))
    assert _warnings(logs, 'drive [100.0')[-1] == (
        'drive [100.0, 0.0, 0.25, -1.0]: duty = 0.25, direction = -1 ignored, they have no '
        'effect at frequency 0; accepted as DC hold at 100 V')
    assert graph.call(enable, SetBool.Request(data=False)).success
    assert graph.spin_until(lambda: node.model.drive.mode == 'idle', 10.0)
    assert rejection([480.0, 100.0, 0.0, 1.0], 'drive_rejected_disabled').endswith('; ' + idle)
    assert node.last_command is None and diagnosed() == ('none', idle)


def test_drive_direction_descriptor_admits_only_plus_and_minus_one(rclpy_context):
    node = SimNode(context=rclpy_context, parameter_overrides=overrides(drive__direction=-1))
    try:
        descriptor = node.describe_parameter('drive.direction')
        assert descriptor.additional_constraints == '+1 or -1'
        rng = descriptor.integer_range[0]
        assert (rng.from_value, rng.to_value, rng.step) == (-1, 1, 2)
        assert node.model.drive.active is None  # amplitude 0: idle, direction kept for later
    finally:
        node.destroy_node()
    with pytest.raises(ParameterException, match='drive.direction'):
        SimNode(context=rclpy_context, parameter_overrides=overrides(drive__direction=0))


# ------------------------------------------------------------------ vibrometer
def test_vibrometer_stream_has_no_gap_and_integrates_to_the_joint_motion(graph):
    probe = _probe(graph)
    chunks = Recorder(probe, Float64MultiArray, '/vibrometer')
    states = Recorder(probe, JointState, '/joint_states')
    node = _sim_node(graph, **FORWARD)  # wall mode, 100 kHz
    _wait_matched(node._vib_pub)
    _wait_matched(node._js_pub)
    two_s = 200_000
    assert graph.spin_until(
        lambda: chunks.msgs and decode_chunks(chunks.msgs[-1:]).index[-1] >= two_s, 30.0)
    graph.spin_for(0.1)
    series = decode_chunks(list(chunks.msgs))
    assert series.sample_rate == 100000.0 and series.radius == 0.001
    assert series.gaps.shape == (0, 2), f'gaps: {series.gaps}'
    assert series.duplicates == 0
    assert series.index[0] == 0
    np.testing.assert_array_equal(series.index, np.arange(series.index.size))
    np.testing.assert_array_equal(np.diff(series.stamp_ns), 10_000)
    assert np.all(np.isfinite(series.velocity)) and np.all(np.isfinite(series.displacement))
    # stamps are true simulated times: no sample arrives stamped in the future
    for msg, arrival in zip(list(chunks.msgs), list(chunks.arrivals)):
        last = decode_chunks([msg]).stamp_ns[-1]
        assert last <= arrival
    # the joint and the vibrometer share the time axis: sample 0 is the first joint state
    first = states.msgs[0]
    assert _ns(first) == series.t0_ns and first.position[0] == 0.0
    end_ns = series.t0_ns + 2_000_000_000
    end = _joint_at(states, end_ns)
    k = int(np.searchsorted(series.stamp_ns, end_ns))
    assert series.stamp_ns[k] == end_ns
    travelled = 0.001 * (end.position[0] - first.position[0])
    integral = np.sum(series.velocity[1:k + 1]) / series.sample_rate
    assert travelled > 5e-5  # 0.09 rad at 1 mm
    assert integral == pytest.approx(travelled, rel=0.01)


def test_vibrometer_oversampling_is_a_start_up_setting_and_no_empty_chunk_is_sent(graph):
    probe = _probe(graph)
    chunks = Recorder(probe, Float64MultiArray, '/vibrometer')
    plain = SimNode(context=graph.context,
                    parameter_overrides=overrides(vibrometer__oversampling=1))
    try:
        assert plain._vib.oversampling == 1
        descriptor = plain.describe_parameter('vibrometer.oversampling')
        assert descriptor.read_only
        assert (descriptor.integer_range[0].from_value,
                descriptor.integer_range[0].to_value) == (1, 64)
    finally:
        plain.destroy_node()
    # 10 Hz, 8 angles per sample: nine batches of ten take angles but complete no sample,
    # and must send nothing
    node = _sim_node(graph, **SIM, **FORWARD, vibrometer__sample_rate=10.0,
                     vibrometer__bandwidth=2.0)
    assert node._vib.oversampling == 8
    _wait_matched(node._vib_pub)
    assert graph.spin_until(lambda: node.model.time >= 1.0, 30.0)
    graph.spin_for(0.1)
    assert all(len(parse_chunk(m)) > 0 for m in chunks.msgs)
    series = decode_chunks(list(chunks.msgs))
    assert series.gaps.shape == (0, 2) and series.index[0] == 0
    assert series.index.size >= 10
    with pytest.raises(ParameterException, match='vibrometer.oversampling'):
        SimNode(context=graph.context,
                parameter_overrides=overrides(vibrometer__oversampling=0))


# ------------------------------------------------------------------ bad input
def _fuzz_drive(rng):
    """Return (data, valid) for one drive message."""
    # valid frequencies up to 1 kHz keep the model well ahead of real time on a busy machine
    amp, freq = rng.uniform(0.0, 640.0), rng.choice([0.0, rng.uniform(1.0, 1000.0)])
    duty, direction = rng.uniform(0.0, 1.0), float(rng.choice([-1.0, 1.0]))
    data = [amp, freq, duty, direction]
    if rng.uniform() < 0.5:
        data.append(float(rng.integers(0, 10)))
    if rng.uniform() < 0.5:
        # a DC hold has no period to count: a burst of one is refused (a stop is not)
        return data, not (freq == 0.0 and amp > 0.0 and len(data) == 5 and data[4] != 0.0)
    kind = rng.integers(0, 9)
    if kind == 0:
        return data[:int(rng.choice([0, 1, 2, 3]))] + [], False
    if kind == 1:
        return data[:4] + [1.0, 2.0], False
    field = int(rng.integers(0, len(data)))
    bad = {0: [-1.0, 641.0, 1e9, math.nan, math.inf],
           1: [-1.0, 20001.0, math.nan, -math.inf],
           2: [-0.1, 1.5, math.nan],
           3: [0.0, 2.0, 0.5, math.nan],
           4: [-1.0, 2.5, math.inf]}[field]
    data[field] = float(rng.choice(bad))
    return data, False


def _fuzz_parameters(rng):
    """Return (parameters, valid) for one atomic parameter set."""
    base = MotorParams()
    scale = rng.uniform(0.8, 1.2)
    valid = [
        [Parameter('k_theta', value=base.k_theta * scale)],
        [Parameter('sigma1', value=base.sigma1 * scale),
         Parameter('sigma0', value=base.sigma0 * scale)],
        [Parameter('t_static', value=2.6e-4 * scale),
         Parameter('t_coulomb', value=2.2e-4 * scale)],
        [Parameter('publish_rate', value=int(rng.integers(200, 1000)))],  # int for a double
        [Parameter('vibrometer.noise_density', value=1e-6 * scale)],
        [Parameter('integrator.torque_step', value=4e-4 * scale)],
        [Parameter('sigma1_velocity_dependent', value=bool(rng.integers(0, 2)))],
    ]
    invalid = [
        [Parameter('k_theta', value=-1.0)],
        [Parameter('k_theta', value=math.nan)],
        [Parameter('sigma0', value=1e9)],
        [Parameter('k_theta', value=base.k_theta * scale), Parameter('i_rotor', value=0.0)],
        [Parameter('t_coulomb', value=1e-3)],  # > t_static (at most 3.1e-4 here)
        [Parameter('time_mode', value='sim')],
        [Parameter('joint_name', value='other')],
        [Parameter('publish_rate', value=0.0)],
        [Parameter('publish_rate', value='fast')],
        [Parameter('sigma1_velocity_dependent', value=1)],
        [Parameter('no_such_parameter', value=1.0)],
        [Parameter('integrator.max_step', value=1.0)],
        [Parameter('integrator.torque_step', value=0.0)],
        [Parameter('integrator.torque_step', value=2.0)],
    ]
    if rng.uniform() < 0.5:
        return valid[rng.integers(len(valid))], True
    return invalid[rng.integers(len(invalid))], False


def test_fuzzed_commands_and_parameters(graph):
    rng = np.random.default_rng(20240613)
    probe = _probe(graph)
    states = Recorder(probe, JointState, '/joint_states')
    chunks = Recorder(probe, Float64MultiArray, '/vibrometer')
    diagnostics = Recorder(probe, DiagnosticArray, '/diagnostics')
    drive = probe.create_publisher(Float64MultiArray, '/drive', reliable_qos(10))
    load = probe.create_publisher(Float64, '/load_torque', best_effort_qos())
    set_params = probe.create_client(SetParametersAtomically,
                                     '/sim_node/set_parameters_atomically')
    node = _sim_node(graph, **LIGHT_VIB)  # wall mode
    assert graph.wait_for_subscribers(drive) and graph.wait_for_subscribers(load)
    expected = dict.fromkeys(('drive_accepted', 'drive_rejected', 'load_torque_accepted',
                              'load_torque_rejected', 'parameters_accepted',
                              'parameters_rejected'), 0)
    last_valid = None
    valid_params = {}

    def send_drive(data, valid):
        nonlocal last_valid
        key = 'drive_accepted' if valid else 'drive_rejected'
        expected[key] += 1
        drive.publish(Float64MultiArray(data=data))
        assert graph.spin_until(lambda: node.counts[key] == expected[key], 10.0), (data, key)
        if valid:
            last_valid = DriveCommand(*data).validate(640.0, 20000.0)

    for _ in range(1000):
        kind = rng.uniform()
        if kind < 0.6:
            send_drive(*_fuzz_drive(rng))
        elif kind < 0.8:
            valid = rng.uniform() < 0.5
            value = rng.uniform(-1e-4, 1e-4) if valid else rng.choice(
                [math.nan, math.inf, -math.inf])
            key = 'load_torque_accepted' if valid else 'load_torque_rejected'
            expected[key] += 1
            load.publish(Float64(data=float(value)))
            assert graph.spin_until(lambda: node.counts[key] == expected[key], 10.0)
        else:
            parameters, valid = _fuzz_parameters(rng)
            request = SetParametersAtomically.Request(
                parameters=[p.to_parameter_msg() for p in parameters])
            result = graph.call(set_params, request).result
            assert result.successful == valid, ([(p.name, p.value) for p in parameters],
                                                result.reason)
            if not valid:
                assert result.reason
            else:
                valid_params.update({p.name: p.value for p in parameters})
            expected['parameters_accepted' if valid else 'parameters_rejected'] += 1
            assert node.counts['parameters_rejected'] == expected['parameters_rejected']
    # end on a known continuous command, then more garbage
    send_drive([480.0, 100.0, 0.0, 1.0], True)
    for data in ([480.0, math.nan, 0.0, 1.0], [700.0, 100.0, 0.0, 1.0], [1.0, 2.0]):
        send_drive(data, False)

    counts = node.counts
    assert {k: counts[k] for k in expected} == expected
    assert counts['integrator_errors'] == 0
    # diagnostics count the same
    published = len(diagnostics.msgs)
    assert graph.spin_until(lambda: len(diagnostics.msgs) > published + 1, 5.0)
    values = _diagnostics(diagnostics, '/sim_node')
    assert int(values['rejected_drive']) == expected['drive_rejected']
    assert int(values['rejected_load_torque']) == expected['load_torque_rejected']
    assert int(values['rejected_parameters']) == expected['parameters_rejected']
    # the last valid command and parameters rule
    assert node.last_command == last_valid
    assert last_valid in (node.model.drive.active, node.model.drive.pending)
    for name, value in valid_params.items():
        if hasattr(node.model.params, name):
            assert getattr(node.model.params, name) == value
        else:
            assert node.get_parameter(name).value == value
    if 'integrator.torque_step' in valid_params:
        assert node.model.torque_step == valid_params['integrator.torque_step']
    assert values['last_valid_drive'] == '480 V, 100 Hz, duty 0, direction +1, continuous'
    start = node.model.state[2]
    assert graph.spin_until(lambda: node.model.state[2] > start + 0.005, 30.0)
    # nothing non-finite ever went out
    for msg in list(states.msgs):
        assert np.all(np.isfinite(msg.position)) and np.all(np.isfinite(msg.velocity))
        assert np.all(np.isfinite(msg.effort))
    series = decode_chunks(list(chunks.msgs))
    assert np.all(np.isfinite(series.velocity)) and np.all(np.isfinite(series.displacement))
    assert series.gaps.shape == (0, 2)


def test_parameter_sets_are_applied_atomically(graph):
    probe = _probe(graph)
    states = Recorder(probe, JointState, '/joint_states')
    node = _sim_node(graph, **SIM, **LIGHT_VIB)
    _wait_matched(node._js_pub)
    graph.spin_until(lambda: node.model.time > 0.05)
    before = node.model.params
    result = node.set_parameters_atomically([Parameter('sigma0', value=300.0),
                                             Parameter('t_coulomb', value=3e-4)])
    assert not result.successful
    assert 't_coulomb' in result.reason and 't_static' in result.reason
    assert node.model.params == before
    result = node.set_parameters_atomically([Parameter('t_static', value=3.5e-4),
                                             Parameter('t_coulomb', value=3e-4)])
    assert result.successful
    assert (node.model.params.t_static, node.model.params.t_coulomb) == (3.5e-4, 3e-4)
    result = node.set_parameters([Parameter('k_theta', value=2e6)])[0]
    assert not result.successful and '342' not in result.reason and 'k_theta' in result.reason
    # a rotor too light for the fast integrator's steps is refused up front, not per batch
    result = node.set_parameters([Parameter('i_rotor', value=1e-12)])[0]
    assert not result.successful and 'damper time' in result.reason
    assert node.model.params == MotorParams(t_static=3.5e-4, t_coulomb=3e-4)
    assert node.counts['parameters_rejected'] == 3
    assert node.counts['parameters_accepted'] == 1
    # the joint-state rate changes on the fly (an int is fine for a double parameter)
    assert node.set_parameters([Parameter('publish_rate', value=250)])[0].successful
    changed = node.model.time
    assert graph.spin_until(lambda: _latest_ns(states) > (changed + 0.1) * 1e9, 30.0)
    stamps = np.array([_ns(m) for m in list(states.msgs)])
    after = np.diff(stamps[stamps > changed * 1e9])
    np.testing.assert_array_equal(after, 4_000_000)
    assert np.all(np.diff(stamps) > 0)
    assert node.counts['integrator_errors'] == 0


def test_shipped_params_file_is_valid_and_fully_used(graph):
    path = Path(__file__).resolve().parents[1] / 'config' / 'motor.yaml'
    node = graph.add(SimNode(context=graph.context,
                             cli_args=['--ros-args', '--params-file', str(path)]))
    flat = read_ros_parameters(path)
    for name, value in flat.items():
        assert node.has_parameter(name), f'{name} in motor.yaml is not a sim_node parameter'
        assert node.get_parameter(name).value == value, name
    assert node.model.params == load_params(path)
    read_only = {n for n in flat if node.describe_parameter(n).read_only}
    assert read_only == {'joint_name', 'time_mode', 'max_frequency', 'load_torque',
                         'drive.amplitude', 'drive.frequency', 'drive.duty', 'drive.direction',
                         'drive.cycles', 'vibrometer.sample_rate', 'vibrometer.radius',
                         'vibrometer.bandwidth', 'vibrometer.seed', 'vibrometer.oversampling',
                         'integrator.batch_rate'}


def test_start_up_parameters_no_node_declares_are_named_as_ignored(graph):
    # typos, next to a controller key the shared file may hold for controller_node
    # and QoS overrides of a topic or a policy that has none, next to one that applies
    node = _sim_node(graph, **{'k_thetaa': 1.0, 'publish_rat': 2.0, 'drive__amplitud': 1.0,
                               'coarse_frequency': 500.0, 'k_theta': 300.0,
                               'start_type_description_service': True,
                               'qos_overrides./vibrometr.publisher.depth': 1000,
                               'qos_overrides./joint_states.publisher.dept': 10,
                               'qos_overrides./vibrometer.publisher.depth': 1000})
    typos = ('drive.amplitud', 'k_thetaa', 'publish_rat',
             'qos_overrides./joint_states.publisher.dept',
             'qos_overrides./vibrometr.publisher.depth')
    assert node.ignored_parameters == typos
    assert node.model.params.k_theta == 300.0
    assert node._vib_pub.qos_profile.depth == 1000
    probe = _probe(graph)
    diagnostics = Recorder(probe, DiagnosticArray, '/diagnostics')
    assert graph.spin_until(lambda: _diagnostics(diagnostics, '/sim_node') is not None, 10.0)
    assert (_diagnostics(diagnostics, '/sim_node')['ignored_start_up_parameters']
            == ', '.join(typos))


@pytest.mark.parametrize('name, value, allowed', [
    ('qos_overrides./vibrometer.publisher.depth', -5, 'an integer >= 1 and <= 2147483647'),
    ('qos_overrides./vibrometer.publisher.depth', 'deep', 'an integer >= 1'),
    ('qos_overrides./joint_states.publisher.reliability', 'bogus',
     'one of system_default, reliable, best_effort'),
    ('qos_overrides./joint_states.publisher.history', 7, 'one of system_default, keep_last'),
])
def test_a_qos_override_rclpy_cannot_use_is_named_at_start_up(rclpy_context, name, value,
                                                              allowed):
    # rclpy alone raises a bare RuntimeError (reliability) or an RCLError naming neither
    with pytest.raises(ParameterError) as info:
        SimNode(context=rclpy_context, parameter_overrides=overrides(**{name: value}))
    assert (info.value.name, info.value.value) == (name, value)
    assert f'{name!r} = {value!r} is invalid: must be {allowed}' in str(info.value)
    # and the half-built node was destroyed at once, not left to the garbage collector
    tb = info.tb
    while not isinstance(tb.tb_frame.f_locals.get('self'), SimNode):
        tb = tb.tb_next
    with pytest.raises(InvalidHandle):
        with tb.tb_frame.f_locals['self'].handle:
            pass


def test_a_refused_change_of_the_wrong_type_names_it_and_keeps_the_type(graph):
    # with dynamic typing rclpy retyped the stored descriptor before the node refused the value
    node = _sim_node(graph, **LIGHT_VIB)
    for name, held, value, words in (
            ('publish_rate', Parameter.Type.DOUBLE, 'fast', "'publish_rate' = 'fast' has the "
             'wrong type str: must be > 0 and <= 10000 Hz'),
            ('publish_rate', Parameter.Type.DOUBLE, True, 'wrong type bool'),
            ('publish_rate', Parameter.Type.DOUBLE, None, "'publish_rate'"),
            ('sigma1_velocity_dependent', Parameter.Type.BOOL, 1,
             "'sigma1_velocity_dependent' = 1 has the wrong type int: must be a bool")):
        before = node.get_parameter(name).value
        result, = node.set_parameters([Parameter(name, value=value)])
        assert not result.successful and words in result.reason, (name, value, result.reason)
        assert node.describe_parameter(name).type == held.value, (name, value)
        assert node.get_parameter(name).type_ == held and node.get_parameter(name).value \
            == before
    # and the node still takes a good change
    result, = node.set_parameters([Parameter('sigma1_velocity_dependent', value=True)])
    assert result.successful and node.model.params.sigma1_velocity_dependent is True


def test_a_use_sim_time_of_the_wrong_type_is_counted_as_rejected(graph):
    # rclpy's own parameter: rclpy refuses a wrong type after the node's hooks, which used to
    # leave the rejection uncounted and unlogged
    node = _sim_node(graph, **LIGHT_VIB)
    result, = node.set_parameters([Parameter('use_sim_time', Parameter.Type.STRING, 'yes')])
    assert not result.successful
    assert node.counts['parameters_rejected'] == 1
    assert node.get_parameter('use_sim_time').value is False
    result, = node.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, True)])
    assert result.successful and node.counts['parameters_rejected'] == 1


def test_an_int_for_a_float_parameter_keeps_it_a_double_even_when_refused(graph):
    # with dynamic typing rclpy retyped the descriptor INTEGER before the node refused the value
    node = _sim_node(graph, **LIGHT_VIB)
    result, = node.set_parameters([Parameter('publish_rate', value=20000)])
    assert not result.successful
    assert node.describe_parameter('publish_rate').type == Parameter.Type.DOUBLE.value
    assert node.get_parameter('publish_rate').value == 500.0
    result, = node.set_parameters([Parameter('publish_rate', value=1000)])
    assert result.successful
    assert node.get_parameter('publish_rate').type_ == Parameter.Type.DOUBLE
    assert node.describe_parameter('publish_rate').type == Parameter.Type.DOUBLE.value
    # an int start-up value too (-p publish_rate:=1000, YAML 1000), read-only ones included
    started = _sim_node(graph, 'ints', publish_rate=1000, vibrometer__sample_rate=20000,
                        vibrometer__bandwidth=2000.0)
    for name in ('publish_rate', 'vibrometer.sample_rate'):
        assert started.get_parameter(name).type_ == Parameter.Type.DOUBLE, name
        assert started.describe_parameter(name).type == Parameter.Type.DOUBLE.value, name
    assert started.get_parameter('publish_rate').value == 1000.0


# ------------------------------------------------------------------ graph
def test_two_nodes_in_two_namespaces_stay_independent(graph):
    probe = _probe(graph)
    drive1 = probe.create_publisher(Float64MultiArray, '/axis1/drive', reliable_qos(10))
    load2 = probe.create_publisher(Float64, '/axis2/load_torque', reliable_qos(10))
    reset2 = probe.create_client(Trigger, '/axis2/sim_node/reset')
    states1 = Recorder(probe, JointState, '/axis1/joint_states')
    states2 = Recorder(probe, JointState, '/axis2/joint_states')
    diagnostics = Recorder(probe, DiagnosticArray, '/diagnostics')
    axis1 = _sim_node(graph, 'axis1', joint_name='a1', **LIGHT_VIB)
    axis2 = _sim_node(graph, 'axis2', joint_name='a2', **LIGHT_VIB)
    assert graph.wait_for_subscribers(drive1) and graph.wait_for_subscribers(load2)
    drive1.publish(Float64MultiArray(data=[480.0, 100.0, 0.0, 1.0]))
    load2.publish(Float64(data=1e-4))
    assert graph.spin_until(lambda: axis1.counts['drive_accepted'] == 1, 10.0)
    assert graph.spin_until(lambda: axis2.counts['load_torque_accepted'] == 1, 10.0)
    assert graph.spin_until(lambda: axis1.model.state[2] > 0.01, 30.0)
    assert graph.call(reset2, Trigger.Request()).success
    assert axis2.counts['drive_accepted'] == 0 and axis1.counts['load_torque_accepted'] == 0
    assert axis1.model.load_torque == 0.0 and axis2.model.load_torque == 1e-4
    presliding = 3 * 1e-4 / 260.0  # axis2's own load twists its bristle ~ load / sigma0
    assert axis1.model.state[2] > 0.01 and abs(axis2.model.state[2]) < presliding
    assert graph.spin_until(lambda: len(diagnostics.msgs) >= 4, 5.0)
    names = {s.name for m in list(diagnostics.msgs) for s in m.status}
    assert names == {'/axis1/sim_node: motor', '/axis2/sim_node: motor'}
    topics = dict(probe.get_topic_names_and_types())
    for name in ('/axis1/joint_states', '/axis2/joint_states', '/axis1/vibrometer',
                 '/axis2/vibrometer', '/axis1/drive', '/axis2/load_torque'):
        assert name in topics
    assert '/clock' not in topics  # wall mode publishes no clock
    assert {m.name[0] for m in list(states1.msgs)} == {'a1'}
    assert {m.name[0] for m in list(states2.msgs)} == {'a2'}
    assert max(abs(m.position[0]) for m in list(states2.msgs)) < presliding
    assert axis1.set_parameters([Parameter('publish_rate', value=250.0)])[0].successful
    assert axis2.get_parameter('publish_rate').value == 500.0


# ------------------------------------------------------------------ simulated time
def _sim_run(graph, name, t_end_ns):
    probe = _probe(graph, name)
    states = Recorder(probe, JointState, '/joint_states')
    chunks = Recorder(probe, Float64MultiArray, '/vibrometer')
    node = _sim_node(graph, **SIM, **FORWARD, **LIGHT_VIB, vibrometer__noise_density=1e-5)
    _wait_matched(node._js_pub)
    assert graph.spin_until(lambda: _latest_ns(states) >= t_end_ns, 60.0)
    graph.remove(node)
    return ([(_ns(m), m.position[0], m.velocity[0], m.effort[0]) for m in list(states.msgs)
             if _ns(m) <= t_end_ns], decode_chunks(list(chunks.msgs)))


def test_sim_time_drives_clock_followers_and_runs_are_reproducible(graph):
    probe = _probe(graph)
    clock = Recorder(probe, Clock, '/clock', best_effort_qos(1000))
    follower = graph.add_background(Node('follower', context=graph.context,
                                         parameter_overrides=overrides(use_sim_time=True)))
    first, vib_first = _sim_run(graph, 'probe_a', 500_000_000)
    # the node is gone, but its last /clock messages may still be on their way to the
    # recorder and the follower: let both drain before comparing them
    graph.spin_for(0.2)
    assert len(clock.msgs) > 10
    ticks = [m.clock.sec * 1_000_000_000 + m.clock.nanosec for m in list(clock.msgs)]
    assert np.all(np.diff(ticks) > 0) and ticks[-1] >= 500_000_000
    # batches of 10 ms of simulated time
    assert all(t % 10_000_000 == 0 for t in ticks)
    assert follower.get_clock().ros_time_is_active
    assert follower.get_clock().now().nanoseconds == ticks[-1]
    assert first[-1][0] <= ticks[-1]
    second, vib_second = _sim_run(graph, 'probe_b', 500_000_000)
    assert len(first) == 251
    assert first == second
    np.testing.assert_array_equal(vib_first.velocity[:5001], vib_second.velocity[:5001])


# ------------------------------------------------------------------ installed executable
def test_installed_executable_publishes_and_exits_cleanly_on_sigint(colcon_install, graph):
    params = colcon_install.prefix / 'share' / 'piezo_motor_ros' / 'config' / 'motor.yaml'
    probe = _probe(graph)
    states = Recorder(probe, JointState, '/joint_states')
    diagnostics = Recorder(probe, DiagnosticArray, '/diagnostics')
    proc = colcon_install.popen('sim_node', '--ros-args', '--params-file', str(params))
    try:
        assert graph.spin_until(lambda: len(states.msgs) >= 100 and diagnostics.msgs, 30.0), \
            'the installed sim_node published nothing'
        proc.send_signal(signal.SIGINT)
        start = time.monotonic()
        proc.wait(timeout=10.0)
        elapsed = time.monotonic() - start
    finally:
        if proc.poll() is None:
            proc.kill()
        out, err = proc.communicate(timeout=10.0)
    assert proc.returncode == 0, f'exit status {proc.returncode}\nstderr:\n{err}'
    assert elapsed < 2.0, f'took {elapsed:.2f} s to exit after SIGINT'
    assert 'Traceback' not in err
    assert _diagnostics(diagnostics, '/sim_node')['time_mode'] == 'wall'
    assert states.msgs[0].name == ['piezo_rotor', 'piezo_rotor_stator']


@pytest.mark.parametrize('batch_rate, depth', [(100.0, 500), (10.0, 5000), (1000.0, 200)])
def test_joint_states_history_holds_a_whole_catch_up_burst(rclpy_context, batch_rate, depth):
    # a callback that catches up publishes up to MAX_BATCHES_PER_CALLBACK batches at once: at
    # the highest publish_rate a keep-last history shallower than that overwrites samples a
    # reliable subscriber has not yet taken
    node = SimNode(context=rclpy_context,
                   parameter_overrides=overrides(integrator__batch_rate=batch_rate))
    try:
        assert node._js_pub.qos_profile.depth == depth
        assert depth >= MAX_PUBLISH_RATE / batch_rate * MAX_BATCHES_PER_CALLBACK
    finally:
        node.destroy_node()


def test_only_a_lasting_lag_is_warned_with_the_rate_achieved(graph):
    probe = _probe(graph)
    logs = Recorder(probe, Log, '/rosout')
    # wall time, idle: the start-up callbacks catch up at once, no warning
    idle = _sim_node(graph, 'idle', **LIGHT_VIB)

    def lag_warnings(node_namespace):
        return [m.msg for m in list(logs.msgs) if m.name == f'{node_namespace}.sim_node'
                and m.msg.startswith('the simulation is')]

    assert graph.spin_until(lambda: idle.model.time > 1.5, 30.0)
    assert not lag_warnings('idle')
    # 1000x real time at 4 kHz is out of reach: a lasting lag, warned with the rate achieved
    fast_sim = _sim_node(graph, 'fast', time_mode='sim', real_time_factor=1000.0,
                         drive__amplitude=640.0, drive__frequency=4000.0, **LIGHT_VIB)
    assert graph.spin_until(lambda: lag_warnings('fast'), 30.0)
    text = lag_warnings('fast')[0]
    rate = float(text.split('achieved real-time factor ')[1].split()[0])
    assert 0.1 < rate < 100.0, text
    assert 'over the last 0.' in text, text
    assert fast_sim.model.time > 0.0 and not lag_warnings('idle')
