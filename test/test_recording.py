"""
Tests of the built-in recorder: sim_node runs recorded as rosbag2 bags, nothing dropped.

Real rclpy and Fast DDS on loopback in the isolated domain of conftest.py; the bags are read
back with ``rosbags`` and with the independent ``mcap`` reader (``mcap-ros2-support``).
"""

import collections
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import piezo_motor_ros
from piezo_motor_ros.recording import BagRecorder, RecordingError, RecordNode
from piezo_motor_ros.sim_node import MAX_BATCHES_PER_CALLBACK, SimNode
from piezo_motor_ros.vibrometer import decode_chunks
import pytest
from rclpy.node import Node
from ros_helpers import Graph, overrides
from std_msgs.msg import Float64MultiArray
import yaml

#: A 1 s run in simulated time, forward at 480 Vpp / 100 Hz, with the default 100 kHz
#: vibrometer and 500 Hz joint states. At 0.8 x real time it lasts over 1 s of wall time, so
#: the 1 Hz diagnostics are part of it.
SIM_RUN = {'time_mode': 'sim', 'real_time_factor': 0.8, 'drive__amplitude': 480.0,
           'drive__frequency': 100.0, 'drive__duty': 0.0}
DRIVE = [480.0, 100.0, 0.0, 1.0]
BAD_DRIVE = [480.0, 100.0, 0.0, 2.0]  # direction must be +1 or -1: sim_node rejects it
NS = 1_000_000_000
#: sim_node's batch in these runs [ns]: 1 / integrator.batch_rate (100 Hz)
BATCH_NS = 10_000_000


def count_publishes(node):
    """
    Count every message a node publishes, by topic (installed before any recorder tap).

    Returns
    -------
    collections.Counter
        Filled as the node publishes.

    """
    published = collections.Counter()
    for pub in list(node.publishers):
        def counting(msg, _publish=pub.publish, _topic=pub.topic_name):
            _publish(msg)
            published[_topic] += 1
        pub.publish = counting
    return published


def record_sim_run(context, bag, duration=1.0, storage='mcap', send_drives=True, **params):
    """
    Run sim_node in simulated time for ``duration`` s, recorded in process by BagRecorder.

    Halfway through, a probe node sends a valid drive (the start-up one again) and an invalid
    one over DDS, so the bag must hold the commands the node received as well.

    The run ends with the first batch that reaches ``duration``: when the machine stalls the
    node, one timer callback catches up with several batches, so the run may end a few batches
    later (it is checked to end within one callback's catch-up). Counts expected from first
    principles must use the returned ``end_ns``.

    Returns
    -------
    dict
        ``published`` (Counter by topic), ``counts`` (sim_node's event counters), ``recorder``,
        ``end_ns`` (simulated time at the end of the run [ns]).

    """
    graph = Graph(context)
    try:
        node = SimNode(context=context, parameter_overrides=overrides(**{**SIM_RUN, **params}))
        published = count_publishes(node)
        recorder = BagRecorder(str(bag), storage).attach(node)
        graph.add(node)
        if send_drives:
            probe = graph.add(Node('probe', context=context))
            pub = probe.create_publisher(Float64MultiArray, 'drive', 10)
            assert graph.spin_until(lambda: node.model.time >= duration / 2, 120.0)
            assert graph.wait_for_subscribers(pub)
            for data in (DRIVE, BAD_DRIVE):
                pub.publish(Float64MultiArray(data=data))
            assert graph.spin_until(lambda: sum(v for k, v in node.counts.items()
                                                if k.startswith('drive_')) >= 2, 30.0)
        assert graph.spin_until(lambda: node.model.time >= duration - 1e-12, 120.0)
        counts = node.counts
        end_ns = round(node.model.time * NS)
    finally:
        graph.close()
    recorder.close()
    assert end_ns % BATCH_NS == 0
    assert 0 <= end_ns - round(duration * NS) < MAX_BATCHES_PER_CALLBACK * BATCH_NS
    return {'published': published, 'counts': counts, 'recorder': recorder, 'end_ns': end_ns}


def read_with_rosbags(bag):
    """Return ``{topic: [(bag timestamp, message), ...]}`` read and decoded by rosbags."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import get_typestore, Stores

    out = collections.defaultdict(list)
    with AnyReader([Path(bag)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, stamp, raw in reader.messages():
            out[conn.topic].append((stamp, reader.deserialize(raw, conn.msgtype)))
    return out


def stamp_ns(msg):
    """Header stamp of a message [ns]."""
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


def record_one_second(tmp_path_factory, prefix):
    """
    Record the ~1 s run of record_sim_run in a context of its own (for module fixtures).

    Returns record_sim_run's dict plus ``bag``, the bag's path.
    """
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        bag = tmp_path_factory.mktemp(prefix) / 'run'
        result = record_sim_run(context, bag)
    finally:
        rclpy.try_shutdown(context=context)
    result['bag'] = bag
    return result


@pytest.fixture(scope='module')
def one_second_bag(tmp_path_factory):
    """Record the 1 s run of the issue with the built-in recorder (MCAP)."""
    return record_one_second(tmp_path_factory, 'rec')


def test_bag_has_metadata_and_mcap_storage(one_second_bag):
    bag = one_second_bag['bag']
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['storage_identifier'] == 'mcap'
    assert meta['version'] == 9
    assert meta['relative_file_paths'] == ['run.mcap'] and (bag / 'run.mcap').is_file()
    by_topic = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    assert by_topic['/joint_states']['topic_metadata']['type'] == 'sensor_msgs/msg/JointState'
    assert by_topic['/vibrometer']['topic_metadata']['type'] == 'std_msgs/msg/Float64MultiArray'
    assert by_topic['/joint_states']['topic_metadata']['type_description_hash'].startswith(
        'RIHS01_')
    assert by_topic['/vibrometer']['topic_metadata']['offered_qos_profiles'][0][
        'reliability'] == 'reliable'
    assert meta['message_count'] == sum(t['message_count'] for t in by_topic.values())
    # the node's parameters travel with the run
    params = meta['custom_data']['piezo_motor_ros.parameters./sim_node']
    assert '"drive.amplitude": 480.0' in params


def test_message_counts_equal_what_was_published(one_second_bag):
    published, counts = one_second_bag['published'], one_second_bag['counts']
    msgs = read_with_rosbags(one_second_bag['bag'])
    recorded = {topic: len(v) for topic, v in msgs.items()}
    expected = {t: n for t, n in published.items() if t != '/parameter_events'}
    expected['/drive'] = counts['drive_accepted'] + counts['drive_rejected']
    assert recorded == expected
    # first principles: ~1 s at 500 Hz from t = 0, one /clock per 10 ms batch plus t = 0
    end_ns = one_second_bag['end_ns']
    assert recorded['/joint_states'] == end_ns // 2_000_000 + 1
    assert recorded['/clock'] == end_ns // BATCH_NS + 1
    assert recorded['/drive'] == 2 and counts['drive_rejected'] == 1
    assert recorded['/diagnostics'] >= 1
    assert one_second_bag['recorder'].counts == recorded
    assert [list(m.data) for _, m in msgs['/drive']] == [DRIVE, BAD_DRIVE]


def test_vibrometer_stream_has_no_gap(one_second_bag):
    msgs = read_with_rosbags(one_second_bag['bag'])
    series = decode_chunks(m for _, m in msgs['/vibrometer'])
    assert series.gaps.shape == (0, 2) and series.duplicates == 0
    end_ns = one_second_bag['end_ns']
    np.testing.assert_array_equal(series.index, np.arange(end_ns // 10_000 + 1))
    np.testing.assert_array_equal(np.diff(series.stamp_ns), 10_000)
    assert series.stamp_ns[0] == 0 and series.stamp_ns[-1] == end_ns
    assert np.all(np.isfinite(series.velocity)) and np.all(np.isfinite(series.displacement))


def test_stamps_are_monotonic(one_second_bag):
    msgs = read_with_rosbags(one_second_bag['bag'])
    js = [stamp_ns(m) for _, m in msgs['/joint_states']]
    np.testing.assert_array_equal(np.diff(js), 2_000_000)  # simulated time, 500 Hz
    assert js[0] == 0 and js[-1] == one_second_bag['end_ns']
    firsts = [decode_chunks([m]).stamp_ns[0] for _, m in msgs['/vibrometer']]
    assert np.all(np.diff(firsts) > 0)
    clock = [m.clock.sec * NS + m.clock.nanosec for _, m in msgs['/clock']]
    assert np.all(np.diff(clock) > 0)
    for topic, items in msgs.items():
        log = [t for t, _ in items]
        assert np.all(np.diff(log) >= 0), f'bag timestamps of {topic} go back'


def test_bag_opens_with_the_independent_mcap_reader(one_second_bag):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag = one_second_bag['bag']
    counts = collections.Counter()
    chunks, joints = [], []
    with open(bag / 'run.mcap', 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
            counts[channel.topic] += 1
            if channel.topic == '/vibrometer':
                chunks.append(decoded)
            elif channel.topic == '/joint_states':
                joints.append(decoded)
    expected = {t: len(v) for t, v in read_with_rosbags(bag).items()}
    assert dict(counts) == expected
    series = decode_chunks(chunks)
    end_ns = one_second_bag['end_ns']
    assert series.gaps.shape == (0, 2) and series.index.size == end_ns // 10_000 + 1
    assert list(joints[-1].name) == ['piezo_rotor', 'piezo_rotor_stator']
    assert stamp_ns(joints[-1]) == end_ns


def test_sqlite3_storage(rclpy_context, tmp_path):
    bag = tmp_path / 'run_db'
    result = record_sim_run(rclpy_context, bag, duration=0.2, storage='sqlite3',
                            send_drives=False, real_time_factor=0.0)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['storage_identifier'] == 'sqlite3' and (bag / 'run_db.db3').is_file()
    msgs = read_with_rosbags(bag)
    assert len(msgs['/joint_states']) == result['published']['/joint_states'] == 101
    series = decode_chunks(m for _, m in msgs['/vibrometer'])
    assert series.gaps.shape == (0, 2) and series.index.size == 20_001


def test_record_node_subscribes_with_keep_all_and_misses_nothing(rclpy_context, tmp_path):
    """The ``record`` executable's node over DDS, against sim_node at real time."""
    from rclpy.qos import HistoryPolicy, ReliabilityPolicy

    import time

    graph = Graph(rclpy_context)
    recorder = BagRecorder(str(tmp_path / 'dds'))
    try:
        sim = SimNode(context=rclpy_context, namespace='/axis1', parameter_overrides=overrides(
            **{**SIM_RUN, 'real_time_factor': 1.0}, vibrometer__sample_rate=20000.0,
            vibrometer__bandwidth=5000.0))
        published = count_publishes(sim)
        rec = RecordNode(recorder, '/axis1', context=rclpy_context)
        # discovery without spinning sim_node, so that nothing is published before the match
        deadline = time.monotonic() + 10.0
        while not {'/axis1/joint_states', '/axis1/vibrometer', '/clock'} <= set(rec.topics):
            assert time.monotonic() < deadline, f'discovered only {rec.topics}'
            time.sleep(0.02)
            rec.discover()
        for pub in (sim._js_pub, sim._vib_pub):
            while pub.get_subscription_count() < 1:
                assert time.monotonic() < deadline
                time.sleep(0.01)
        sub = rec._subs['/axis1/vibrometer']
        assert sub.qos_profile.history == HistoryPolicy.KEEP_ALL
        assert sub.qos_profile.reliability == ReliabilityPolicy.RELIABLE
        graph.add(sim)
        graph.add(rec.node)
        assert graph.spin_until(lambda: sim.model.time >= 0.3, 30.0)
        graph.remove(sim)
        want = {t: published[t] for t in ('/axis1/joint_states', '/axis1/vibrometer', '/clock')}
        assert graph.spin_until(lambda: all(recorder.counts.get(t) == n
                                            for t, n in want.items()), 10.0), recorder.counts
    finally:
        graph.close()
        recorder.close()
    msgs = read_with_rosbags(tmp_path / 'dds')
    series = decode_chunks(m for _, m in msgs['/axis1/vibrometer'])
    assert series.gaps.shape == (0, 2) and series.index[0] == 0
    # topics of other namespaces and the graph's chatter are not recorded
    assert '/rosout' not in msgs and '/parameter_events' not in msgs


def _module_env():
    """Environment in which a child Python imports this checkout of the package."""
    env = dict(os.environ)
    root = str(Path(piezo_motor_ros.__file__).resolve().parent.parent)
    env['PYTHONPATH'] = root + os.pathsep + env.get('PYTHONPATH', '')
    return env


def _start_record(args, tmp_path):
    """Start ``python -u -m piezo_motor_ros.recording ARGS``; stderr is a text pipe."""
    return subprocess.Popen([sys.executable, '-u', '-m', 'piezo_motor_ros.recording', *args],
                            cwd=tmp_path, env=_module_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)


def _run_module(args, tmp_path, hide_rosbags=False):
    env = _module_env()
    prelude = "import sys; sys.modules['rosbags'] = None; " if hide_rosbags else ''
    code = prelude + ('import sys; from piezo_motor_ros.recording import main; '
                      'sys.exit(main(sys.argv[1:]))')
    return subprocess.run([sys.executable, '-c', code, *args], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)


def test_record_executable_with_sim_node(tmp_path):
    bag = tmp_path / 'cli'
    proc = _run_module(['--output', str(bag), '--with-sim-node', '--sim-duration', '0.2',
                        '--ros-args', '-p', 'time_mode:=sim', '-p', 'real_time_factor:=0.0',
                        '-p', 'drive.amplitude:=480.0', '-p', 'drive.frequency:=100.0'],
                       tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert 'record: wrote' in proc.stderr
    msgs = read_with_rosbags(bag)
    stamps = [stamp_ns(m) for _, m in msgs['/joint_states']]
    # exactly the 0.2 s asked for: nothing lost, nothing simulated after the stop
    assert stamps == [k * 2_000_000 for k in range(101)]
    series = decode_chunks(m for _, m in msgs['/vibrometer'])
    assert series.gaps.shape == (0, 2)
    np.testing.assert_array_equal(series.index, np.arange(20_001))


def test_record_sim_duration_between_batches_ends_the_bag_there(tmp_path):
    """0.015 s is 1.5 batches of 10 ms: the bag ends at 0.015 s, not with the batch at 0.02 s."""
    bag = tmp_path / 'cut'
    proc = _run_module(['--output', str(bag), '--with-sim-node', '--sim-duration', '0.015',
                        '--ros-args', '-p', 'time_mode:=sim', '-p', 'real_time_factor:=0.0',
                        '-p', 'drive.amplitude:=480.0', '-p', 'drive.frequency:=100.0'],
                       tmp_path)
    assert proc.returncode == 0, proc.stderr
    msgs = read_with_rosbags(bag)
    # joint states at 500 Hz up to 0.014 s; those of 0.016 ... 0.020 s are left out
    assert [stamp_ns(m) for _, m in msgs['/joint_states']] == [k * 2_000_000 for k in range(8)]
    # /clock after the batches that end at or before 0.015 s: 0 and 0.01 s
    assert [m.clock.sec * NS + m.clock.nanosec for _, m in msgs['/clock']] == [0, BATCH_NS]
    # the second batch's chunk is cut after the sample at 0.015 s (index 1500 at 100 kHz)
    series = decode_chunks(m for _, m in msgs['/vibrometer'])
    assert series.gaps.shape == (0, 2)
    np.testing.assert_array_equal(series.index, np.arange(1501))
    assert series.stamp_ns[-1] == 15_000_000
    # and the user is told
    assert ('the last batch ran to 0.02 s; the bag ends at 0.015 s (left out: /clock 1, '
            '/joint_states 3, /vibrometer 1 cut short)') in proc.stderr, proc.stderr


def test_record_sim_duration_in_wall_time_ends_the_bag_there(tmp_path):
    """In time_mode wall a batch ends at "now": nothing stamped after the duration is kept."""
    bag = tmp_path / 'wallcut'
    duration_ns = 300_000_000
    proc = _run_module(['--output', str(bag), '--with-sim-node', '--sim-duration', '0.3',
                        '--ros-args', '-p', 'drive.amplitude:=480.0', '-p',
                        'drive.frequency:=100.0', '-p', 'vibrometer.sample_rate:=20000.0',
                        '-p', 'vibrometer.bandwidth:=5000.0'], tmp_path)
    assert proc.returncode == 0, proc.stderr
    msgs = read_with_rosbags(bag)
    stamps = [stamp_ns(m) for _, m in msgs['/joint_states']]
    # simulated time 0 is the stamp of the first sample (the wall time of the first batch)
    origin = stamps[0]
    assert stamps == [origin + k * 2_000_000 for k in range(151)]
    series = decode_chunks(m for _, m in msgs['/vibrometer'])
    assert series.gaps.shape == (0, 2)
    # 20 kHz: the sample at 0.3 s is index 6000, the last one kept
    np.testing.assert_array_equal(series.index, np.arange(6001))
    assert series.stamp_ns[-1] == origin + duration_ns


def test_record_finishes_the_bag_on_sigint(tmp_path):
    """A wall-time run stopped with Ctrl-C leaves a complete, readable bag."""
    import signal
    import threading
    import time

    bag = tmp_path / 'wall'
    proc = _start_record(['--output', str(bag), '--with-sim-node', '--ros-args', '-p',
                          'drive.amplitude:=480.0', '-p', 'drive.frequency:=100.0', '-p',
                          'vibrometer.sample_rate:=20000.0', '-p',
                          'vibrometer.bandwidth:=5000.0'], tmp_path)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 60.0
        # the recorder says so once sim_node is up and tapped; then let it run a while
        while not any(ln.startswith('record: writing') for ln in list(lines)):
            assert proc.poll() is None and time.monotonic() < deadline, ''.join(lines)
            time.sleep(0.05)
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
        reader.join(timeout=10)
        err = ''.join(lines)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert (bag / 'metadata.yaml').is_file()
    msgs = read_with_rosbags(bag)
    stamps = [stamp_ns(m) for _, m in msgs['/joint_states']]
    assert len(stamps) > 10
    np.testing.assert_array_equal(np.diff(stamps), 2_000_000)
    series = decode_chunks(m for _, m in msgs['/vibrometer'])
    assert series.gaps.shape == (0, 2) and series.index[0] == 0


def test_record_says_what_to_install_without_rosbags(tmp_path):
    proc = _run_module(['--output', str(tmp_path / 'x'), '--duration', '1'], tmp_path,
                       hide_rosbags=True)
    assert proc.returncode == 1
    assert 'pip install rosbags' in proc.stderr
    assert not (tmp_path / 'x').exists()


def test_record_rejects_bad_arguments(tmp_path):
    proc = _run_module(['--output', str(tmp_path / 'y'), '--duration', '-3'], tmp_path)
    assert proc.returncode == 2 and '--duration' in proc.stderr
    proc = _run_module(['--output', str(tmp_path / 'y'), '--storage', 'rosbag1'], tmp_path)
    assert proc.returncode == 2 and 'storage' in proc.stderr


def test_recorder_refuses_an_existing_path(tmp_path):
    occupied = tmp_path / 'run1'
    occupied.mkdir()
    with pytest.raises(RecordingError, match='cannot create bag'):
        BagRecorder(str(occupied))
    proc = _run_module(['--output', str(occupied), '--duration', '0.1'], tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert f'--output {occupied}: exists already' in proc.stderr
    assert 'Traceback' not in proc.stderr


def test_record_with_bad_sim_node_parameters_leaves_no_bag(tmp_path):
    bag = tmp_path / 'bad'
    proc = _run_module(['--output', str(bag), '--with-sim-node', '--sim-duration', '0.1',
                        '--ros-args', '-p', 'sigma0:=-1.0'],
                       tmp_path)
    # a bad --ros-args value is a bad argument (exit 2), as a --ros-args file rcl cannot read
    assert proc.returncode == 2, proc.stderr
    assert 'bad sim_node parameters' in proc.stderr and 'sigma0' in proc.stderr
    assert 'writing' not in proc.stderr
    assert not bag.exists()


def test_record_with_a_params_file_rcl_cannot_open_leaves_no_bag(tmp_path):
    bag = tmp_path / 'nofile'
    proc = _run_module(['--output', str(bag), '--with-sim-node', '--sim-duration', '0.1',
                        '--ros-args', '--params-file', str(tmp_path / 'missing.yaml')], tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert 'record: error: bad ROS arguments' in proc.stderr
    assert 'Traceback' not in proc.stderr
    assert not bag.exists()


def test_sqlite3_bag_is_written_from_any_thread(tmp_path):
    """Write from any thread: an executor's thread is not the recorder constructor's."""
    import threading

    from std_msgs.msg import Float64

    bag = tmp_path / 'threads'
    recorder = BagRecorder(str(bag), 'sqlite3')
    errors = []

    def write(value):
        try:
            recorder.write('/value', Float64(data=value), timestamp=int(value))
        except Exception as exc:  # noqa: B902 - the failure is reported by the assert below
            errors.append(repr(exc))

    threads = [threading.Thread(target=write, args=(float(k),)) for k in range(1, 4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    recorder.write('/value', Float64(data=4.0), timestamp=4)
    recorder.close()
    assert errors == []
    msgs = read_with_rosbags(bag)
    assert sorted(m.data for _, m in msgs['/value']) == [1.0, 2.0, 3.0, 4.0]


def test_record_reports_an_output_it_cannot_create(tmp_path):
    blocker = tmp_path / 'a_file'
    blocker.write_text('not a folder')
    with pytest.raises(RecordingError, match='cannot create bag'):
        BagRecorder(str(blocker / 'bag'))
    proc = _run_module(['--output', str(blocker / 'bag'), '--duration', '0.1'], tmp_path)
    assert proc.returncode == 1, proc.stderr
    assert f"record: error: cannot create bag '{blocker / 'bag'}'" in proc.stderr
    assert 'Traceback' not in proc.stderr


@pytest.mark.parametrize('signum', ['SIGINT', 'SIGTERM'])
def test_record_closes_the_bag_on_a_signal_during_start_up(tmp_path, signum):
    """A stop requested while rclpy is still starting leaves a complete bag, not a torn one."""
    import signal
    import time

    bag = tmp_path / 'early'
    proc = _start_record(['--output', str(bag), '--duration', '30'], tmp_path)
    try:
        deadline = time.monotonic() + 60.0
        # the bag folder exists from the recorder's constructor on, before rclpy is imported
        while not bag.exists():
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.001)
        proc.send_signal(getattr(signal, signum))
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert 'Traceback' not in err
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['message_count'] == 0
    from mcap.reader import make_reader

    with open(bag / 'early.mcap', 'rb') as fh:
        assert make_reader(fh).get_summary() is not None  # the file was finished


def test_record_use_sim_time_stamps_the_tapped_topics_with_clock_time(tmp_path):
    bag = tmp_path / 'simtime'
    proc = _run_module(['--output', str(bag), '--with-sim-node', '--sim-duration', '0.2',
                        '--use-sim-time', '--ros-args', '-p', 'time_mode:=sim', '-p',
                        'real_time_factor:=0.0', '-p', 'drive.amplitude:=480.0', '-p',
                        'drive.frequency:=100.0'], tmp_path)
    assert proc.returncode == 0, proc.stderr
    msgs = read_with_rosbags(bag)
    assert len(msgs['/joint_states']) == 101
    end_ns = 200_000_000
    for topic, items in msgs.items():
        log = [t for t, _ in items]
        # /clock time of the run, not the system time (~1.7e18 ns) of sim_node's clock
        assert 0 <= min(log) and max(log) <= end_ns, (topic, log[0], log[-1])
        assert np.all(np.diff(log) >= 0), topic
    assert msgs['/joint_states'][-1][0] > 0  # the stamps follow /clock


def test_record_rejects_bad_namespace_and_topic_names(tmp_path):
    bag = tmp_path / 'names'
    proc = _run_module(['--output', str(bag), '--duration', '0.1', '--namespace', 'bad ns'],
                       tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "--namespace 'bad ns'" in proc.stderr and 'alphanumerics' in proc.stderr
    assert 'Traceback' not in proc.stderr and not bag.exists()
    proc = _run_module(['--output', str(bag), '--duration', '0.1', '--topics', 'joint_states',
                        'bad topic'], tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "--topics 'bad topic'" in proc.stderr and 'alphanumerics' in proc.stderr
    assert not bag.exists()


def test_record_writes_every_message_received_before_the_stop(rclpy_context, tmp_path):
    """A burst the recorder has received (acknowledged) when Ctrl-C comes is all in the bag."""
    import signal
    import threading
    import time

    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64

    bag = tmp_path / 'burst'
    proc = _start_record(['--output', str(bag), '--topics', '/burst'], tmp_path)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    reader.start()
    node = Node('burster', context=rclpy_context)
    try:
        pub = node.create_publisher(Float64, '/burst', QoSProfile(
            history=HistoryPolicy.KEEP_ALL, depth=1, reliability=ReliabilityPolicy.RELIABLE))
        deadline = time.monotonic() + 60.0
        while not any('recording /burst' in ln for ln in list(lines)):
            assert proc.poll() is None and time.monotonic() < deadline, ''.join(lines)
            time.sleep(0.01)
        while pub.get_subscription_count() < 1:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        count = 5000
        for k in range(count):
            pub.publish(Float64(data=float(k)))
        # acknowledged: every message is in the recorder's KEEP_ALL queue
        assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=30))
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
        reader.join(timeout=10)
    finally:
        node.destroy_node()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, ''.join(lines)
    msgs = read_with_rosbags(bag)
    assert [m.data for _, m in msgs['/burst']] == [float(k) for k in range(count)]


def test_attach_keeps_callbacks_that_take_the_message_info(rclpy_context, tmp_path):
    """A subscription callback taking (msg, info) still gets its info once tapped."""
    graph = Graph(rclpy_context)
    infos = []
    try:
        node = graph.add(Node('listener', context=rclpy_context))
        node.create_subscription(Float64MultiArray, '/info_topic',
                                 lambda msg, info: infos.append((list(msg.data), info)), 10)
        recorder = BagRecorder(str(tmp_path / 'info')).attach(node, parameters=False)
        probe = graph.add(Node('probe', context=rclpy_context))
        pub = probe.create_publisher(Float64MultiArray, '/info_topic', 10)
        assert graph.wait_for_subscribers(pub)
        pub.publish(Float64MultiArray(data=[1.0, 2.0]))
        assert graph.spin_until(lambda: infos, 10.0)
    finally:
        graph.close()
    recorder.close()
    assert infos[0][0] == [1.0, 2.0] and infos[0][1]['received_timestamp'] > 0
    assert [list(m.data) for _, m in read_with_rosbags(tmp_path / 'info')['/info_topic']] \
        == [[1.0, 2.0]]
