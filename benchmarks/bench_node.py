"""
CPU use and achieved real-time factor of ``sim_node`` in wall mode (a benchmark, not a test).

For each case the node runs in a process of its own (``python -m piezo_motor_ros.sim_node``)
with a 100 kHz vibrometer and 500 Hz joint states; this process subscribes to its
``joint_states``, ``vibrometer`` and ``/diagnostics`` (as a recorder would, so the node really
serialises and sends everything) and measures, over a window after a warm-up:

* CPU of the node process (user + system time from /proc, 100 % = one core);
* the achieved real-time factor: simulated time advanced (latest joint-state stamp) over wall
  time, and the median of the node's own 1 s figures from /diagnostics;
* the largest lag behind wall time and the overruns the node reported;
* what arrived: joint states per second and vibrometer samples per second, and stream gaps.

Run::

    python benchmarks/bench_node.py [--duration 10] [--warmup 2]

The ROS domain is ROS_DOMAIN_ID if set, else one that no test run holds (the lock files of
test/conftest.py); discovery stays on localhost.
Targets (issue 4): real time held at both drives, at most 50 % of one core at 100 Hz.
"""

import argparse
import fcntl
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

CASES = (
    ('100 Hz', 480.0, 100.0),
    ('4 kHz', 640.0, 4000.0),
)


def _claim_domain():
    """Hold a ROS domain no test run holds (same lock files as test/conftest.py)."""
    if os.environ.get('ROS_DOMAIN_ID'):
        return None
    for k in range(100):
        domain = 1 + (os.getpid() + k) % 100
        lock = open(os.path.join(tempfile.gettempdir(),
                                 f'piezo_motor_ros-ros-domain-{domain}.lock'), 'w')
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        os.environ['ROS_DOMAIN_ID'] = str(domain)
        return lock
    raise RuntimeError('every ROS domain 1..100 is held by a test run')


def _cpu_seconds(pid):
    with open(f'/proc/{pid}/stat', encoding='ascii') as stream:
        fields = stream.read().rsplit(')', 1)[1].split()
    # fields[11], fields[12] are utime and stime (stat fields 14 and 15) in clock ticks
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _stamp_ns(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def run_case(label, amplitude, frequency, duration, warmup):
    """
    Run the node for one drive and measure it.

    Returns
    -------
    dict
        The row of the table.

    """
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from piezo_motor_ros.vibrometer import decode_chunks
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    cmd = [sys.executable, '-m', 'piezo_motor_ros.sim_node', '--ros-args',
           '-p', f'drive.amplitude:={amplitude}', '-p', f'drive.frequency:={frequency}',
           '-p', 'vibrometer.sample_rate:=100000.0', '-p', 'publish_rate:=500.0',
           '--log-level', 'error']
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bench_listener', context=context)
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    got = {'js': [], 'vib': [], 'diag': []}
    node.create_subscription(JointState, 'joint_states', got['js'].append, qos)
    node.create_subscription(Float64MultiArray, 'vibrometer', got['vib'].append, qos)
    node.create_subscription(DiagnosticArray, '/diagnostics', got['diag'].append, qos)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30.0
        while not got['js']:
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError(f'{label}: the node published nothing')
            executor.spin_once(timeout_sec=0.05)
        end_warmup = time.monotonic() + warmup
        while time.monotonic() < end_warmup:
            executor.spin_once(timeout_sec=0.05)
        for key in got:
            got[key].clear()
        cpu0, wall0 = _cpu_seconds(proc.pid), time.monotonic()
        while time.monotonic() < wall0 + duration:
            executor.spin_once(timeout_sec=0.05)
        cpu1, wall1 = _cpu_seconds(proc.pid), time.monotonic()
        js = list(got['js'])
        vib = decode_chunks(list(got['vib']))
        diag = [{kv.key: kv.value for kv in m.status[0].values} for m in got['diag']]
    finally:
        proc.send_signal(2)
        proc.wait(timeout=10.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    if len(js) < 2 or proc.returncode not in (0, None):
        raise RuntimeError(f'{label}: the node stopped publishing (exit status {proc.returncode})')
    wall = wall1 - wall0
    sim = (_stamp_ns(js[-1]) - _stamp_ns(js[0])) * 1e-9
    return {
        'case': label, 'drive': f'{amplitude:g} V, {frequency:g} Hz',
        'cpu': 100.0 * (cpu1 - cpu0) / wall,
        'rtf': sim / wall,
        'rtf_node': (statistics.median(float(d['real_time_factor']) for d in diag)
                     if diag else float('nan')),
        'lag_ms': 1e3 * max(float(d['lag_s']) for d in diag) if diag else float('nan'),
        'overruns': int(diag[-1]['overruns']) if diag else -1,
        'js_rate': len(js) / wall,
        'vib_rate': vib.index.size / wall,
        'gaps': int(vib.gaps.shape[0]),
    }


def main(argv=None):
    """Run every case and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration', type=float, default=10.0,
                        help='measured window per case [s] (default 10)')
    parser.add_argument('--warmup', type=float, default=2.0,
                        help='warm-up before measuring [s] (default 2)')
    args = parser.parse_args(argv)
    lock = _claim_domain()  # noqa: F841 -- held open for the life of the run
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    rows = [run_case(label, amp, freq, args.duration, args.warmup)
            for label, amp, freq in CASES]
    print(f'sim_node, wall mode, 100 kHz vibrometer, 500 Hz joint states, '
          f'{args.duration:g} s windows; {platform.processor() or platform.machine()}, '
          f'{os.cpu_count()} cores, Python {platform.python_version()}')
    print('| drive | CPU [% of one core] | real-time factor (stamps / node median) | '
          'max lag [ms] | overruns | joint states [1/s] | vibrometer samples [1/s] | gaps |')
    print('|---|---|---|---|---|---|---|---|')
    for r in rows:
        print(f'| {r["drive"]} | {r["cpu"]:.0f} | {r["rtf"]:.3f} / {r["rtf_node"]:.3f} | '
              f'{r["lag_ms"]:.1f} | {r["overruns"]} | {r["js_rate"]:.0f} | '
              f'{r["vib_rate"]:.0f} | {r["gaps"]} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
