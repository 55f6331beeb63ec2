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
from piezo_motor_ros.recording import BagRecorder, RecordNode
from piezo_motor_ros.sim_node import SimNode
from piezo_motor_ros.vibrometer import encode_chunk, Vibrometer
import pytest
from rclpy.node import Node
from ros_helpers import Graph, overrides
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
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
                                     'missing_samples': 0, 'duplicates': 0}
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


def test_drive_override_is_validated(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        analyze.main([str(tmp_path), '--output', str(tmp_path / 'o'), '--drive', '480', '100',
                      '0', '3'])
    assert info.value.code == 2
    assert '--drive' in capsys.readouterr().err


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
