"""
Tests of the ``demo`` executable: bad arguments refused up front, rejected targets reported.

The command-line checks run ``python -m piezo_motor_ros.demo`` as a user would (its exit
status and stderr are what is tested); the rejection while running spins a real
controller_node and the demo node with rclpy over Fast DDS in the isolated domain of
conftest.py.
"""

import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import piezo_motor_ros
from piezo_motor_ros.controller_node import ControllerNode
from piezo_motor_ros.demo import DemoNode
import pytest
from rclpy.parameter import Parameter
from ros_helpers import Graph

#: Wall-clock limit of one demo process [s]: a refused argument ends it in ~2 s (imports); a
#: demo that wrongly starts would move the motor or wait out its --timeout instead.
PROCESS_TIMEOUT = 60.0


def _run_demo(*args):
    """Run ``python -m piezo_motor_ros.demo ARGS`` from this checkout; return the result."""
    env = dict(os.environ)
    root = str(Path(piezo_motor_ros.__file__).resolve().parent.parent)
    env['PYTHONPATH'] = root + os.pathsep + env.get('PYTHONPATH', '')
    return subprocess.run([sys.executable, '-m', 'piezo_motor_ros.demo', *args], env=env,
                          capture_output=True, text=True, timeout=PROCESS_TIMEOUT)


def _assert_refused_before_moving(proc, *fragments):
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert 'demo: error:' in proc.stderr, proc.stderr
    for fragment in fragments:
        assert fragment in proc.stderr, (fragment, proc.stderr)
    # nothing was started, let alone sent
    assert '-> target' not in proc.stdout and 'are up' not in proc.stdout, proc.stdout
    assert 'Traceback' not in proc.stderr


@pytest.mark.parametrize('timeout', ['-1', '0', 'nan', 'inf'])
def test_a_timeout_that_is_not_finite_and_positive_is_refused(timeout):
    # before the fix: -1 and 0 gave up on every move at once, nan and inf never gave up
    proc = _run_demo('--targets', '0.001', '--timeout', timeout)
    _assert_refused_before_moving(proc, '--timeout', repr(float(timeout)),
                                  'must be finite and > 0')


@pytest.mark.parametrize('target', ['nan', 'inf'])
def test_a_target_that_is_not_finite_is_refused(target):
    proc = _run_demo('--targets', '0.001', target, '--timeout', '5')
    _assert_refused_before_moving(proc, '--targets', f'target {float(target)!r} rad',
                                  'not finite')


def test_a_target_outside_the_default_soft_limits_is_refused():
    # before the fix: the first target moved, then the demo waited out --timeout on 10 rad
    proc = _run_demo('--targets', '0.001', '10', '--timeout', '5')
    _assert_refused_before_moving(proc, '--targets', 'target 10.0 rad',
                                  'soft limits [-6.28319, 6.28319] rad', 'soft_limit_upper')


def test_the_soft_limits_are_those_the_controller_is_given():
    # 0.1 rad is within the default limits (+-2 pi): refusing it proves the check reads the
    # limits controller_node was started with from --ros-args
    proc = _run_demo('--targets', '0.1', '--timeout', '5',
                     '--ros-args', '-p', 'soft_limit_upper:=0.05')
    _assert_refused_before_moving(proc, '--targets', 'target 0.1 rad',
                                  'soft limits [-6.28319, 0.05] rad')


def test_demo_node_refuses_a_bad_timeout():
    for timeout in (math.nan, math.inf, 0.0, -1.0):
        with pytest.raises(ValueError, match='--timeout .* must be finite and > 0'):
            DemoNode([0.0], timeout)


def test_a_target_the_controller_rejects_while_running_fails_at_once(rclpy_context):
    """
    Soft limits narrowed after start-up (as ``ros2 param set`` does) reject the targets.

    The demo must report each rejection with the controller's reason and go on, instead of
    showing "waiting" until its timeout (30 s here; the test allows 15 s for both).
    """
    graph = Graph(rclpy_context)
    try:
        controller = graph.add(ControllerNode(context=rclpy_context))
        result = controller.set_parameters([Parameter('soft_limit_upper', value=0.05)])
        assert result[0].successful, result[0].reason
        demo = graph.add(DemoNode([0.1, 0.2], 30.0, context=rclpy_context))
        assert graph.spin_until(lambda: demo.done, timeout=15.0), demo.results
    finally:
        graph.close()
    assert [(r.target, r.state) for r in demo.results] == [(0.1, 'rejected'), (0.2, 'rejected')]
    for r in demo.results:
        assert f'target {r.target!r} rad is outside the soft limits' in r.reason, r.reason
        assert '0.05' in r.reason
        assert r.elapsed < 15.0


@pytest.mark.parametrize('delay', [0.0, 1.0])
@pytest.mark.parametrize('started_by', ['terminal', 'background job'])
def test_sigint_stops_the_demo_cleanly(delay, started_by):
    # README: "Ctrl-C stops it cleanly". SIGINT while the motor moves. A background job of a
    # non-interactive shell (`demo &`, a supervisor) starts with SIGINT ignored, so Python
    # raises no KeyboardInterrupt: rclpy's own handler shuts the context down under the nodes'
    # timers, whose next publish failed with an RCLError traceback and exit status 1
    env = dict(os.environ)
    root = str(Path(piezo_motor_ros.__file__).resolve().parent.parent)
    env['PYTHONPATH'] = root + os.pathsep + env.get('PYTHONPATH', '')
    command = [sys.executable, '-u', '-m', 'piezo_motor_ros.demo', '--targets', '5.0',
               '--timeout', '60']
    if started_by == 'background job':
        # the shell's trap, not a preexec_fn: no Python may run in a fork of this process,
        # whose rclpy threads the child would not have
        command = ['bash', '-c', 'trap "" INT; exec "$@"', 'demo', *command]
    proc = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        started = ''
        while '-> target' not in started:
            line = proc.stdout.readline()
            assert line, 'the demo ended before sending its target'
            started += line
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=PROCESS_TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, (started + out, err)
    assert 'demo: interrupted' in out
    assert 'Traceback' not in err, err
