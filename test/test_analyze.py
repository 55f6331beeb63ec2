"""
Tests of ``analyze``: plots and stepping summary of recorded sim_node runs.

The bags come from real sim_node runs (real rclpy, Fast DDS on loopback): the built-in
recorder's in-process taps, and the ``record`` node's DDS subscriptions (what ``ros2 bag
record`` of the same topics gives: no parameters stored in the bag).
"""

import contextlib
import io
import json
import math
import struct
import time
import types

from matplotlib import image
from piezo_motor_ros import analyze
from piezo_motor_ros.drive import DriveCommand
from piezo_motor_ros.experiments import measure_step
from piezo_motor_ros.params import MotorParams
from piezo_motor_ros.recording import BagRecorder, RecordNode
from piezo_motor_ros.sim_node import SimNode
from piezo_motor_ros.vibrometer import encode_chunk, Vibrometer
import pytest
from rclpy.node import Node
from ros_helpers import Graph, overrides
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from test_recording import record_one_second, record_sim_run

PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'
PLOTS = ('rotor_angle.png', 'vibrometer_velocity.png', 'step_sizes.png')
#: Load for the loaded run [N·m]: about half the stall torque at 480 Vpp / 100 Hz.
LOAD = 8e-6


def run_analyze(bag, out):
    """Run ``analyze BAG --output OUT``; return (exit status, stdout, summary dict)."""
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        status = analyze.main([str(bag), '--output', str(out)])
    summary = json.loads((out / 'summary.json').read_text(encoding='utf-8'))
    return status, stdout.getvalue(), summary


def check_png(path):
    """Assert that a file is a decodable PNG of sane size; return (width, height)."""
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE and data[12:16] == b'IHDR', f'{path.name}: not a PNG'
    width, height = struct.unpack('>II', data[16:24])
    assert 300 <= width <= 2000 and 200 <= height <= 2000, (path.name, width, height)
    assert 5_000 < len(data) < 2_000_000, (path.name, len(data))
    pixels = image.imread(str(path))
    assert pixels.shape[:2] == (height, width)
    # a plot, not a blank canvas
    assert pixels.reshape(-1, pixels.shape[-1]).std(axis=0).max() > 0.05
    return width, height


@pytest.fixture(scope='module')
def built_in_bag(tmp_path_factory):
    """Record the ~1 s run of the recording tests (480 Vpp, 100 Hz, 100 kHz vibrometer)."""
    result = record_one_second(tmp_path_factory, 'an')
    return result['bag'], result['end_ns']


@pytest.fixture(scope='module')
def analysed(built_in_bag, tmp_path_factory):
    """Analyse the built-in recorder's bag once; also give the run's end [s of sim time]."""
    bag, end_ns = built_in_bag
    out = tmp_path_factory.mktemp('an_out')
    status, text, summary = run_analyze(bag, out)
    return out, status, text, summary, end_ns * 1e-9


def test_plots_exist_and_are_valid_pngs(analysed):
    out, status, _, summary, _ = analysed
    assert status == 0
    for name in PLOTS:
        check_png(out / name)
    assert sorted(p.rsplit('/', 1)[-1] for p in summary['files']) == sorted(
        PLOTS + ('summary.txt', 'summary.json'))


def test_mean_step_matches_the_physics_core(analysed):
    _, _, _, summary, end = analysed
    predicted = measure_step(480.0, 100.0, 0.0, 1).mean_step
    assert summary['mean_step_rad'] == pytest.approx(predicted, rel=0.02)
    assert summary['predicted_step_rad'] == pytest.approx(predicted, rel=1e-9)
    assert summary['step_spread_rad'] < 0.01 * predicted
    assert summary['regime'] == 'stick-slip'
    assert abs(summary['steps_lost']) < 0.5
    # 100 cycles a second from rest: speed is about 100 steps per second
    assert summary['average_speed_rad_s'] == pytest.approx(100.0 * predicted, rel=0.03)
    assert summary['duration_s'] == pytest.approx(end)


def test_summary_reports_the_stream_and_the_commands(analysed):
    _, _, text, summary, end = analysed
    assert summary['storage'] == 'mcap'
    # first principles for the run's length (1 s, or a few batches more: see record_sim_run)
    assert summary['vibrometer'] == {'samples': round(end * 1e5) + 1,
                                     'sample_rate_hz': 100000.0, 'radius_m': 0.001, 'gaps': 0,
                                     'missing_samples': 0, 'duplicates': 0, 'first_index': 0}
    assert summary['joint_states']['count'] == round(end * 500) + 1
    assert summary['joint_states']['rate_hz'] == pytest.approx(500.0)
    assert summary['rejected_drive_commands'] == 1
    # the valid mid-run command (the same drive again) starts a second segment
    segments = summary['segments']
    assert len(segments) == 2
    for seg in segments:
        assert seg['drive'] == {'amplitude': 480.0, 'frequency': 100.0, 'duty': 0.0,
                                'direction': 1, 'cycles': 0}
        assert seg['regime'] == 'stick-slip'
    assert segments[0]['t_start_s'] == 0.0 and segments[1]['t_end_s'] == pytest.approx(end)
    assert segments[0]['t_end_s'] == pytest.approx(0.5, abs=0.03)
    assert sum(s['cycles_measured'] for s in segments) >= 90
    # the text table carries the same numbers
    assert f"{math.degrees(segments[0]['mean_step_rad']):.6f}" in text
    assert 'stick-slip' in text and '100000 Hz' in text


def test_steps_lost_under_load(rclpy_context, tmp_path):
    bag = tmp_path / 'loaded'
    record_sim_run(rclpy_context, bag, duration=0.3, storage='sqlite3', send_drives=False,
                   real_time_factor=0.0, load_torque=LOAD)
    status, _, summary = run_analyze(bag, tmp_path / 'out')
    assert status == 0 and summary['storage'] == 'sqlite3'
    seg = summary['segments'][0]
    assert seg['load_torque_nm'] == LOAD
    unloaded = measure_step(480.0, 100.0).mean_step
    loaded = measure_step(480.0, 100.0, load_torque=LOAD).mean_step
    assert 0.3 * unloaded < loaded < 0.8 * unloaded
    assert seg['mean_step_rad'] == pytest.approx(loaded, rel=0.02)
    assert seg['predicted_step_rad'] == pytest.approx(unloaded, rel=1e-9)
    n = seg['cycles_measured']
    assert n >= 25
    assert seg['steps_lost'] == pytest.approx(n * (1.0 - loaded / unloaded), rel=0.03)
    for name in PLOTS:
        check_png(tmp_path / 'out' / name)


def test_bag_of_dds_subscriptions_without_stored_parameters(rclpy_context, tmp_path):
    """A bag like ``ros2 bag record``'s: topics over DDS, the drive sent on its topic."""
    bag = tmp_path / 'dds'
    graph = Graph(rclpy_context)
    recorder = BagRecorder(str(bag))
    try:
        sim = SimNode(context=rclpy_context, parameter_overrides=overrides(
            time_mode='sim', real_time_factor=1.0, vibrometer__sample_rate=20000.0,
            vibrometer__bandwidth=5000.0))
        rec = RecordNode(recorder, '/', context=rclpy_context)
        probe = Node('probe', context=rclpy_context)
        drive = probe.create_publisher(Float64MultiArray, 'drive', 10)
        deadline = time.monotonic() + 10.0
        while not {'/joint_states', '/vibrometer', '/drive'} <= set(rec.topics) \
                or sim._js_pub.get_subscription_count() < 1 \
                or drive.get_subscription_count() < 2:
            assert time.monotonic() < deadline, f'discovered only {rec.topics}'
            time.sleep(0.02)
            rec.discover()
        for node in (sim, rec.node, probe):
            graph.add(node)
        drive.publish(Float64MultiArray(data=[480.0, 100.0, 0.0, 1.0]))
        assert graph.spin_until(lambda: sim.model.time >= 0.6, 30.0)
        graph.remove(sim)
        graph.spin_for(0.2)
    finally:
        graph.close()
        recorder.close()
    status, _, summary = run_analyze(bag, tmp_path / 'out')
    assert status == 0
    assert summary['params_source'].startswith('defaults')
    driven = [s for s in summary['segments'] if s.get('cycles_measured')]
    assert len(driven) == 1 and driven[0]['cycles_measured'] >= 40
    predicted = measure_step(480.0, 100.0).mean_step
    assert summary['mean_step_rad'] == pytest.approx(predicted, rel=0.02)


def test_drive_text_of_diagnostics_parses():
    assert analyze.parse_drive_text('480 V, 100 Hz, duty 0, direction +1, continuous') == \
        DriveCommand(480.0, 100.0, 0.0, 1, 0)
    assert analyze.parse_drive_text('320 V, 2000 Hz, duty 0.98, direction -1, burst of 7 '
                                    'cycles') == DriveCommand(320.0, 2000.0, 0.98, -1, 7)
    assert analyze.parse_drive_text('DC hold at 12.5 V') == DriveCommand(12.5, 0.0)
    assert analyze.parse_drive_text('stop (0 V)').amplitude == 0.0
    assert analyze.parse_drive_text('none') is None


def test_cycle_steps_at_exact_phase_points():
    import numpy as np

    t = np.arange(0, 1.0001, 0.002)
    theta = 0.5 * t + 0.01 * np.sin(2 * np.pi * 100 * t)  # periodic wiggle, 100 Hz
    times, steps = analyze.cycle_steps(t, theta, 0.05, 1.0, 100.0)
    assert steps.size == 95
    np.testing.assert_allclose(steps, 0.005, atol=1e-12)
    assert times[0] == pytest.approx(0.05)


def test_bad_bag_exits_2_with_a_clear_message(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        analyze.main([str(tmp_path / 'missing'), '--output', str(tmp_path / 'o')])
    assert info.value.code == 2
    assert 'missing' in capsys.readouterr().err
    empty = tmp_path / 'empty'
    with BagRecorder(str(empty)) as rec:
        rec.write('/load_torque', b'\x00\x01\x00\x00' + bytes(8), 1, 'std_msgs/msg/Float64')
    with pytest.raises(SystemExit) as info:
        analyze.main([str(empty), '--output', str(tmp_path / 'o')])
    assert info.value.code == 2
    assert 'no joint_states topic' in capsys.readouterr().err


def test_a_bag_with_two_runs_of_the_vibrometer_exits_2_naming_it(tmp_path, capsys):
    # sim_node restarted while recording: its vibrometer index starts at 0 again
    bag = tmp_path / 'two_runs'
    with BagRecorder(str(bag)) as rec:
        for k in range(3):
            js = JointState(name=['piezo_rotor'], position=[1e-4 * k], velocity=[0.0],
                            effort=[0.0])
            js.header.stamp.nanosec = 1_000_000 * k
            rec.write('/joint_states', js, 1 + k)
        for run, scale in enumerate((1.0, 2.0)):
            vib = Vibrometer(1e5, 1e-3, 0.0, 2e4)
            theta = scale * 1e-3 * vib.sample_times(0.01) ** 2
            rec.write('/vibrometer', encode_chunk(vib.process(theta)), 10 + run)
    with pytest.raises(SystemExit) as info:
        analyze.main([str(bag), '--output', str(tmp_path / 'o')])
    assert info.value.code == 2
    assert 'more than one run' in capsys.readouterr().err


def test_samples_of_the_stream_before_the_bag_s_first_are_reported(tmp_path):
    # gaps lie between received chunks: a lost first chunk showed nowhere in the summary
    bag = tmp_path / 'late'
    with BagRecorder(str(bag)) as rec:
        for k in range(30):
            js = JointState(name=['piezo_rotor'], position=[1e-4 * k], velocity=[0.0],
                            effort=[0.0])
            js.header.stamp.nanosec = 1_000_000 * k
            rec.write('/joint_states', js, 1 + k)
        vib = Vibrometer(1e5, 1e-3, 0.0, 2e4)
        for k in range(3):
            theta = 1e-3 * vib.sample_times(0.01 * (k + 1)) ** 2
            chunk = encode_chunk(vib.process(theta))
            if k:  # the first chunk (samples 0 to 1000, t = 0 to 10 ms) is lost
                rec.write('/vibrometer', chunk, 100 + k)
    out = tmp_path / 'o'
    assert analyze.main([str(bag), '--output', str(out), '--no-plots']) == 0
    summary = json.loads((out / 'summary.json').read_text(encoding='utf-8'))
    assert summary['vibrometer']['first_index'] == 1001
    assert summary['vibrometer']['samples'] == 2000 and summary['vibrometer']['gaps'] == 0
    assert "the stream's first 1001 samples are not in the bag" in (
        out / 'summary.txt').read_text(encoding='utf-8')


@pytest.mark.parametrize('drive, words', [
    (['480', '100', '0', '3'], ['--drive', "'direction' = 3.0", '+1']),
    (['480', '100', '1.5', '1'], ["'duty' = 1.5", '[0, 1]']),
    (['700', '100', '0', '1'], ["'amplitude' = 700.0", '640']),
    (['480', '100', '0', '1', '2.5'], ["'cycles' = 2.5"]),
    (['480', '100', '0'], ['3 numbers', 'AMPLITUDE']),
])
def test_drive_override_is_validated_naming_the_field(tmp_path, capsys, drive, words):
    with pytest.raises(SystemExit) as info:
        analyze.main([str(tmp_path), '--output', str(tmp_path / 'o'), '--drive', *drive])
    assert info.value.code == 2
    err = capsys.readouterr().err
    for word in words:
        assert word in err, err


def test_a_report_votes_only_for_a_segment_that_holds_its_window():
    # sim_node reports the regime of the time since its last report (1 Hz): a report whose
    # window straddles a change of drive must not give one segment its neighbour's regime
    def report(t, regime):
        return (int(t * 1e9), {'sim_node': {'regime': regime}})

    data = types.SimpleNamespace(diagnostics=[report(0.97, 'stick-slip'),
                                              report(1.97, 'stick-slip'),
                                              report(2.97, 'slip-slip')])
    # 0 V until 0.446 s, then the drive: the first report also covers the idle start
    assert analyze._regime_reported(data, 0, 0.0, 0.446) is None
    assert analyze._regime_reported(data, 0, 0.446, 3.0) == 'stick-slip'
    assert analyze._regime_reported(data, 0, 1.97, 3.0) == 'slip-slip'
    assert analyze._regime_reported(data, 0, 0.0, 3.0) == 'stick-slip'


def test_the_storage_file_alone_is_analysed_with_its_bag_metadata(built_in_bag, analysed,
                                                                  tmp_path):
    bag, _ = built_in_bag
    (storage_file,) = sorted(bag.glob('*.mcap'))
    status, _, summary = run_analyze(storage_file, tmp_path / 'out')
    assert status == 0
    whole = analysed[3]
    assert summary['segments'] == whole['segments']
    assert summary['segments'][0]['drive']['amplitude'] == 480.0


def record_commanded_run(context, bag, commands, duration, nodes=None, **params):
    """
    Record sim_node runs (one per namespace) in process, sending drives over DDS.

    ``nodes`` maps each node's namespace to its own parameters (default: one node, no
    namespace); ``params`` are those of every node.

    ``commands`` are ``(sim time [s], drive data)``, or ``(sim time [s], load torque [N·m])``
    for the ``load_torque`` topic: each is published by a probe node once the first node's
    simulated time has reached it, and the run goes on once the node has taken it (accepted
    or rejected). Vibrometers at 10 kHz keep the bags small.
    """
    graph = Graph(context)
    recorder = BagRecorder(str(bag))
    try:
        nodes = nodes or {'': {}}
        sims = []
        for ns, own in nodes.items():
            node = SimNode(context=context, namespace=ns or None, parameter_overrides=overrides(
                **{'time_mode': 'sim', 'real_time_factor': 1.0,
                   'vibrometer__sample_rate': 10000.0, 'vibrometer__bandwidth': 2000.0,
                   **params, **own}))
            recorder.attach(node)
            sims.append(graph.add(node))
        node = sims[0]
        if commands:
            probe = graph.add(Node('probe', context=context))
            pubs = {'drive': probe.create_publisher(Float64MultiArray, 'drive', 10),
                    'load_torque': probe.create_publisher(Float64, 'load_torque', 10)}
            for pub in pubs.values():
                assert graph.wait_for_subscribers(pub)
        taken = {'drive': 0, 'load_torque': 0}
        for when, data in commands:
            topic = 'drive' if isinstance(data, (list, tuple)) else 'load_torque'
            assert graph.spin_until(lambda: node.model.time >= when, 60.0)
            if topic == 'drive':
                pubs[topic].publish(Float64MultiArray(data=[float(x) for x in data]))
            else:
                pubs[topic].publish(Float64(data=float(data)))
            taken[topic] += 1
            assert graph.spin_until(
                lambda: node.counts[f'{topic}_accepted'] + node.counts[f'{topic}_rejected']
                >= taken[topic], 30.0)
        assert graph.spin_until(lambda: min(n.model.time for n in sims) >= duration, 60.0)
    finally:
        graph.close()
        recorder.close()


def test_each_motor_of_a_bag_is_analysed_with_its_own_drive_and_model(rclpy_context, tmp_path):
    # two sim_nodes in one bag: the recorder stores both nodes' parameters
    bag = tmp_path / 'two'
    record_commanded_run(rclpy_context, bag, [], 0.3, {
        '/axis1': {'drive__amplitude': 480.0},
        '/axis2': {'drive__amplitude': 320.0, 'drive__direction': -1, 'k_theta': 300.0}},
        drive__frequency=100.0)
    for ns, volts, direction, params in (('/axis1', 480.0, 1, None),
                                         ('/axis2', 320.0, -1,
                                          analyze.default_params().replace(k_theta=300.0))):
        summary = analyze.analyze_bag(str(bag), str(tmp_path / ns.strip('/')), namespace=ns,
                                      plots=False)
        (seg,) = summary['segments']
        assert seg['drive'] == {'amplitude': volts, 'frequency': 100.0, 'duty': 0.0,
                                'direction': direction, 'cycles': 0}
        assert summary['params_source'] == 'bag custom_data'
        predicted = measure_step(volts, 100.0, 0.0, direction, params=params).mean_step
        assert summary['predicted_step_rad'] == pytest.approx(predicted, rel=1e-9)
        assert summary['mean_step_rad'] == pytest.approx(predicted, rel=0.02)
        assert abs(summary['steps_lost']) < 0.5


def test_only_the_motors_own_reports_vote_for_its_regime():
    # /diagnostics is shared: controller_node and the other motors report there too
    def report(t, name, **values):
        return (int(t * 1e9), {name: values})

    own, other = '/axis1/sim_node: motor', '/axis2/sim_node: motor'
    data = types.SimpleNamespace(namespace='/axis1', diagnostics=[
        report(0.5, other, regime='slip-slip'), report(0.9, other, regime='slip-slip'),
        report(0.97, own, regime='stick-slip'),
        report(1.5, '/axis1/controller_node: piezo_rotor', state='moving'),
        report(1.97, own, regime='stick-slip'), report(2.97, own, regime='slip-slip')])
    assert analyze._regime_reported(data, 0, 0.0, 1.0) == 'stick-slip'
    # the report at 1.97 covers 0.97-1.97, not 1.5-1.97: it straddles the change at 1.5
    assert analyze._regime_reported(data, 0, 1.5, 3.0) == 'slip-slip'


def test_a_sawtooth_after_a_dc_hold_is_measured_once_the_ramp_down_is_over(rclpy_context,
                                                                           tmp_path):
    # from a 480 V hold the node ramps to 0 V at dc_slew_rate (48 ms) before the sawtooth
    bag = tmp_path / 'dc'
    record_commanded_run(rclpy_context, bag, [(0.2, [480.0, 100.0, 0.0, 1.0])], 0.6,
                         drive__amplitude=480.0, drive__frequency=0.0)
    status, _, summary = run_analyze(bag, tmp_path / 'out')
    assert status == 0
    hold, seg = summary['segments']
    assert hold['drive']['frequency'] == 0.0 and seg['drive']['frequency'] == 100.0
    predicted = measure_step(480.0, 100.0).mean_step
    assert seg['cycles_measured'] >= 25
    assert seg['mean_step_rad'] == pytest.approx(predicted, rel=0.02)
    assert seg['step_spread_rad'] < 0.01 * predicted
    assert abs(seg['steps_lost']) < 0.5


def test_a_burst_is_measured_only_while_it_runs(rclpy_context, tmp_path):
    # at 100 Hz every 10 ms batch boundary is a period start: the burst starts on arrival
    bag = tmp_path / 'burst'
    record_commanded_run(rclpy_context, bag, [(0.2, [480.0, 250.0, 0.0, 1.0, 20.0])], 0.4,
                         drive__amplitude=480.0, drive__frequency=100.0)
    status, _, summary = run_analyze(bag, tmp_path / 'out')
    assert status == 0
    seg = summary['segments'][1]
    assert seg['drive']['cycles'] == 20
    assert 10 <= seg['cycles_measured'] <= 20 - analyze.SKIP_CYCLES
    predicted = measure_step(480.0, 250.0).mean_step
    assert seg['mean_step_rad'] == pytest.approx(predicted, rel=0.02)
    assert abs(seg['steps_lost']) < 0.5


def test_a_load_torque_that_sim_node_rejects_is_left_out_and_counted(rclpy_context, tmp_path):
    # 2 N·m is outside the node's [-1, 1] N·m: the node keeps the unloaded run, so must analyze
    bag = tmp_path / 'badload'
    record_commanded_run(rclpy_context, bag, [(0.1, 2.0), (0.2, LOAD)], 0.4,
                         drive__amplitude=480.0, drive__frequency=100.0)
    status, text, summary = run_analyze(bag, tmp_path / 'out')
    assert status == 0
    assert summary['rejected_load_torques'] == 1 and summary['rejected_drive_commands'] == 0
    assert [s['load_torque_nm'] for s in summary['segments']] == [0.0, LOAD]
    assert 'left out as sim_node rejects them: 0 drive commands, 1 load torques' in (
        tmp_path / 'out' / 'summary.txt').read_text(encoding='utf-8')
    loaded = measure_step(480.0, 100.0, load_torque=LOAD).mean_step
    assert summary['segments'][1]['mean_step_rad'] == pytest.approx(loaded, rel=0.02)


def moving_bag(path, n=200):
    """Write a bag of ``n`` joint states at 500 Hz, the rotor turning at 0.5 rad/s."""
    with BagRecorder(str(path)) as rec:
        for k in range(n):
            js = JointState(name=['piezo_rotor', 'piezo_rotor_stator'],
                            position=[1e-3 * k, 0.0], velocity=[0.5, 0.0], effort=[0.0, 0.0])
            js.header.stamp.nanosec = 2_000_000 * k
            rec.write('/joint_states', js, 1 + k)
    return path


def test_bad_arguments_are_named_before_the_bag_is_read(tmp_path, capsys):
    missing = str(tmp_path / 'no_such_bag')
    occupied = tmp_path / 'afile'
    occupied.write_text('')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    k_theta: -1.0\n', encoding='utf-8')
    bag = moving_bag(tmp_path / 'moving')
    for args, words in (
            ([missing, '--output', str(occupied)], ['--output', str(occupied)]),
            ([missing, '--output', str(tmp_path / 'o'), '--params-file', str(bad)],
             ['--params-file', str(bad), 'k_theta']),
            ([str(bag), '--output', str(tmp_path / 'o'), '--namespace', '/axis9'],
             ["namespace '/axis9'", '/joint_states']),
            ([str(bag), '--output', str(tmp_path / 'o'), '--joint', 'wrist'],
             ["'wrist'", 'piezo_rotor, piezo_rotor_stator'])):
        with pytest.raises(SystemExit) as info:
            analyze.main(args)
        assert info.value.code == 2
        err = capsys.readouterr().err
        assert all(w in err for w in words), (args, err)


def test_a_run_without_a_known_drive_has_an_unknown_regime(tmp_path):
    summary = analyze.analyze_bag(str(moving_bag(tmp_path / 'moving')), str(tmp_path / 'o'),
                                  plots=False)
    (seg,) = summary['segments']
    assert seg['drive'] is None and seg['average_speed_rad_s'] == pytest.approx(0.5)
    # the rotor turns: nothing says it was idle
    assert seg['regime'] == 'unknown'


def test_a_params_file_shared_with_the_controller_gives_the_model_sim_node_runs(tmp_path):
    # controller_node's keys in /** used to be refused as typos
    path = tmp_path / 'shared.yaml'
    path.write_text('/**:\n  ros__parameters:\n    sigma0: 300.0\n    tolerance: 1.0e-5\n'
                    '    status_rate: 5.0\n', encoding='utf-8')
    params, source = analyze.model_params_of(None, params_file=str(path))
    assert params == MotorParams(sigma0=300.0) and source == str(path)
