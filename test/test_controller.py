"""
Tests of the step-count controller class, in closed loop with the real physics (no ROS).

The plant is :class:`~piezo_motor_ros.model.MotorModel` (fast backend, Table 2), sampled every
2 ms like the sim node's 500 Hz joint states, with commands reaching it 1 ms after the sample
that caused them. All times below are simulated time.

Time bound of a move (the derivation the settle-time assertions use)
--------------------------------------------------------------------
A move of distance D with a mean step s per cycle at frequency f needs about D / s cycles, so
the drive runs ``D / (s f)`` seconds. Each burst is followed by a wait of at most
``command_latency + rest_time + 2 sample periods`` before it is evaluated. The burst limit
starts at ``first_burst_cycles`` (50) and grows four-fold, so ``n`` cycles take at most
``ceil(log4(3 n / 50 + 1))`` capped bursts, plus 3 for the short approach (3 % margin), one
fine cycle and a spare. The DC finish ramps at most ``max_amplitude / dc_slew_rate`` (64 ms)
twice (first level and one correction), each with the same wait, and then the error must stay
in the window for ``settle_time``. The bound is that sum with 50 % margin on the drive time.
"""

import dataclasses
import math
import re

import numpy as np
from piezo_motor_ros import controller as ctl
from piezo_motor_ros.drive import DriveCommand
from piezo_motor_ros.experiments import find_stall_torque, measure_step
from piezo_motor_ros.model import MotorModel
from piezo_motor_ros.params import default_params, ParameterError
import pytest

SAMPLE = 0.002
LATENCY = 0.001
TOL = 2e-6
CONFIG = ctl.ControllerConfig(command_latency=0.004)
DONE = (ctl.SETTLED, ctl.STALLED, ctl.ERROR)


@pytest.fixture(scope='module')
def table():
    """Model-based step table for the default coarse drive (480 V, 1 kHz, duty 0)."""
    return ctl.StepTable.from_model(frequency=CONFIG.coarse_frequency, duty=CONFIG.coarse_duty)


@pytest.fixture(scope='module')
def stall_torque():
    """Load [N·m] at which the coarse drive's forward step falls to zero."""
    return find_stall_torque(CONFIG.coarse_amplitude, CONFIG.coarse_frequency,
                             tolerance=1e-7).stall_torque


def mean_step(direction, load=0.0):
    """Mean per-cycle step of the coarse drive [rad], magnitude along ``direction``."""
    m = measure_step(CONFIG.coarse_amplitude, CONFIG.coarse_frequency, CONFIG.coarse_duty,
                     direction, cycles=20, load_torque=load)
    return direction * m.mean_step


def time_bound(distance, step, config=CONFIG):
    """Upper bound of the simulated time to settle a move (module docstring)."""
    n = max(distance / step, 1.0)
    capped = math.ceil(math.log(3.0 * n / config.first_burst_cycles + 1.0, 4.0))
    bursts = capped + 3
    wait = config.command_latency + config.rest_time + 2 * SAMPLE
    drive = 1.5 * n / config.coarse_frequency
    dc = 2 * (config.max_amplitude / config.dc_slew_rate + wait)
    return drive + bursts * wait + dc + config.settle_time + 2 * SAMPLE


def make(table, load=0.0, config=CONFIG):
    controller = ctl.StepController(config, table)
    model = MotorModel()
    model.load_torque = load
    # the load settles the bristles before the move starts
    model.advance(0.01)
    return controller, model


def move(controller, model, target, duration=10.0):
    start = float(model.state[2])
    assert controller.set_target(start + target) is None
    result = ctl.run_closed_loop(controller, model, duration, SAMPLE, LATENCY,
                                 stop_when=lambda c: c.state in DONE)
    return start, result


# ------------------------------------------------------------------------------ settings
def test_config_defaults_match_the_issue():
    c = ctl.ControllerConfig()
    assert c.tolerance == 2e-6
    assert c.coarse_amplitude == 480.0 and c.coarse_duty == 0.0
    assert set(ctl.CONFIG_SPECS) == set(c.to_dict())


@pytest.mark.parametrize('name, value', [
    ('tolerance', 0.0), ('tolerance', math.nan), ('settle_time', -1.0),
    ('coarse_duty', 1.5), ('stall_bursts', 2.5), ('stall_bursts', True),
    ('max_frequency', 'fast'), ('stall_bursts', math.inf), ('first_burst_cycles', math.nan),
])
def test_config_rejects_bad_values_naming_field_value_and_range(name, value):
    with pytest.raises(ParameterError) as err:
        ctl.ControllerConfig(**{name: value})
    assert err.value.name == name
    assert name in str(err.value)
    assert ctl.CONFIG_SPECS[name].allowed() in str(err.value)


@pytest.mark.parametrize('changes', [
    {'min_amplitude': 500.0}, {'coarse_amplitude': 700.0},
    {'coarse_frequency': 3000.0}, {'first_burst_cycles': 5000},
    {'soft_limit_lower': 1.0, 'soft_limit_upper': 0.5},
])
def test_config_rejects_inconsistent_settings(changes):
    with pytest.raises(ParameterError) as err:
        ctl.ControllerConfig(**changes)
    for name in changes:
        assert name in err.value.name


# ------------------------------------------------------------------------------ step model
def test_step_table_agrees_with_the_measured_mean_step(table):
    for direction in (1, -1):
        measured = mean_step(direction)
        assert table.per_cycle(direction, 480.0) == pytest.approx(measured, rel=0.01)
    p = default_params()
    assert table.dc_gain == pytest.approx(p.delta / p.k_theta, rel=1e-12)
    # the forward burst's first cycle goes farther, the backward one's less far, by the same
    assert table.start_offset(1, 480.0) > 0.0
    assert table.start_offset(-1, 480.0) == pytest.approx(-table.start_offset(1, 480.0),
                                                          rel=0.05)


def test_step_table_predicts_a_burst_of_the_model(table):
    model = MotorModel()
    model.command(DriveCommand(300.0, 1000.0, 0.0, -1, 7))
    model.advance(0.015)
    predicted = table.displacement(-1, 300.0, 7)
    assert -model.state[2] == pytest.approx(predicted, rel=0.02)


def test_estimator_starts_at_the_model_and_fits_the_scale(table):
    est = ctl.StepEstimator(table, 480.0)
    assert est.scale(1) == pytest.approx(1.0)
    assert est.dc_gain == pytest.approx(table.dc_gain)
    # bursts that move 0.6 of the model's per-cycle step (exact offset): least squares with
    # forgetting converges to 0.6, weighted by the cycles
    for n in (50, 200, 1):
        observed = table.displacement(1, 480.0, n, scale=0.6)
        est.update(1, 480.0, n, observed)
    assert est.scale(1) == pytest.approx(0.6, abs=1e-3)
    assert est.scale(-1) == pytest.approx(1.0)
    s = table.per_cycle(1, 480.0)
    w0 = s * s
    sxx = 0.3 * (0.3 * (0.3 * w0 + (50 * s) ** 2) + (200 * s) ** 2) + s * s
    sxy = 0.3 * (0.3 * (0.3 * w0 + 0.6 * (50 * s) ** 2) + 0.6 * (200 * s) ** 2) + 0.6 * s * s
    assert est.scale(1) == pytest.approx(sxy / sxx, rel=1e-9)
    est.update(-1, 480.0, 10, -1.0)
    assert est.scale(-1) == ctl._SCALE_LIMITS[0]


# ------------------------------------------------------------------------------ moves
@pytest.mark.parametrize('distance', [0.1, -0.05, 1e-4])
def test_moves_settle_inside_tolerance_in_time(table, distance):
    controller, model = make(table)
    start, result = move(controller, model, distance)
    status = controller.status()
    assert status.state == ctl.SETTLED, status.message
    assert abs(status.error) <= TOL
    assert abs(model.state[2] - (start + distance)) <= TOL
    direction = 1 if distance > 0 else -1
    step = mean_step(direction)
    assert status.elapsed <= time_bound(abs(distance), step)
    ideal = abs(distance) / step
    # steps commanded vs the ideal count: whole cycles to reach the DC window, never more
    # than a handful beyond distance / step
    assert status.steps_commanded <= ideal + 5
    assert status.steps_commanded >= ideal - 3


def test_a_move_inside_the_dc_window_uses_no_step(table):
    controller, model = make(table)
    start, _ = move(controller, model, 1e-4)
    status = controller.status()
    assert status.steps_commanded == 0
    # a DC hold settles it: 1e-4 rad is 92 V at 1.0855e-6 rad/V
    assert status.dc_level == pytest.approx(1e-4 / table.dc_gain, rel=1e-3)
    assert model.drive.mode == 'dc'


def test_settles_finer_than_one_step(table):
    # a target a third of a step past a grid of whole steps: only the DC finish reaches it
    controller, model = make(table)
    step = table.per_cycle(1, 480.0)
    start, _ = move(controller, model, 20.33 * step)
    assert controller.state == ctl.SETTLED
    assert abs(controller.status().error) <= TOL
    assert 0.0 < controller.dc_level <= CONFIG.max_amplitude


@pytest.mark.parametrize('distance', [0.1, -0.05, 1e-4])
def test_moves_settle_at_half_the_stall_torque(table, stall_torque, distance):
    load = 0.5 * stall_torque
    controller, model = make(table, load)
    start, _ = move(controller, model, distance)
    status = controller.status()
    assert status.state == ctl.SETTLED, status.message
    assert abs(model.state[2] - (start + distance)) <= TOL
    direction = 1 if distance > 0 else -1
    assert status.elapsed <= time_bound(abs(distance), mean_step(direction, load))


@pytest.mark.parametrize('fraction', [0.5, 0.8])
@pytest.mark.parametrize('distance', [-1e-4, -3e-4])
def test_short_backward_moves_settle_against_a_load_that_spoils_the_first_cycle(
        table, stall_torque, fraction, distance):
    # A load opposing backward motion (negative) leaves a backward burst from rest with a
    # first cycle that nets ~0 (half the stall torque) or goes the wrong way (0.8 of it),
    # while every further cycle steps 50 % or 20 % of the unloaded step: three 1-cycle
    # bursts were taken for a stall.
    controller, model = make(table, -fraction * stall_torque)
    start, _ = move(controller, model, distance)
    status = controller.status()
    assert status.state == ctl.SETTLED, status.message
    assert abs(model.state[2] - (start + distance)) <= TOL


def test_estimator_learns_the_loaded_steps(table, stall_torque):
    load = 0.5 * stall_torque
    controller, model = make(table, load)
    move(controller, model, 0.1)
    fwd = controller.status().step_forward
    assert fwd == pytest.approx(mean_step(1, load), rel=0.05)
    move(controller, model, -0.1)
    bwd = controller.status().step_backward
    assert bwd == pytest.approx(mean_step(-1, load), rel=0.05)
    # a load opposing forward motion shrinks the forward step and grows the backward one
    assert fwd < table.per_cycle(1, 480.0) < bwd


@pytest.mark.parametrize('factor', [1.3, 5.0])
def test_above_the_stall_torque_it_stalls_and_stops(table, stall_torque, factor):
    controller, model = make(table, factor * stall_torque)
    start, result = move(controller, model, 0.1, duration=5.0)
    status = controller.status()
    assert status.state == ctl.STALLED, status.message
    assert status.bursts == CONFIG.stall_bursts
    assert 'progress' in status.message
    assert result.commands[-1][1] == ctl.STOP
    assert status.elapsed < 5.0
    # the drive is off: after the last period and the ramp the model idles and nothing moves
    tail = ctl.run_closed_loop(controller, model, 0.1, SAMPLE)
    assert model.drive.mode == 'idle'
    assert not tail.commands
    assert status.progress < 0.0
    # (the loaded bristles still creep by picoradians)
    assert tail.position.max() - tail.position.min() <= 1e-9


def test_a_stall_is_latched_against_the_same_target(table, stall_torque):
    controller, model = make(table, 1.3 * stall_torque)
    start, _ = move(controller, model, 0.01, duration=5.0)
    assert controller.state == ctl.STALLED
    # a streamed goal repeats the target: each retry would drive against the overload again
    for _ in range(3):
        with pytest.raises(ctl.StallLatchedError, match='stalled: ignored'):
            controller.set_target(start + 0.01)
    assert controller.state == ctl.STALLED
    held = ctl.run_closed_loop(controller, model, 0.2, SAMPLE)
    assert not held.commands
    # a stop clears it, and the same target is a new attempt
    controller.stop()
    assert controller.set_target(start + 0.01) is None
    assert controller.state == ctl.MOVING
    # so is another target without a stop
    controller, model = make(table, 1.3 * stall_torque)
    start, _ = move(controller, model, 0.01, duration=5.0)
    assert controller.state == ctl.STALLED
    controller.set_target(start - 0.01)
    assert controller.state == ctl.MOVING


def test_a_dc_hold_the_driver_does_not_apply_stops_the_move(table):
    controller, model = make(table)
    start, _ = move(controller, model, 3e-4)
    assert controller.state == ctl.SETTLED and controller.dc_level > 100.0
    # the output stage goes off: the driver ramps to 0 V and refuses commands (as sim_node
    # does); the hold the controller planned with is gone
    model.enabled = False
    refused = 0
    t = float(model.time)
    while model.time < t + 3.0 and controller.state != ctl.ERROR:
        model.advance(model.time + SAMPLE)
        cmd = controller.update(model.time, float(model.state[2]))
        if cmd is not None:
            with pytest.raises(RuntimeError):
                model.command(cmd)
            refused += 1
    status = controller.status()
    assert status.state == ctl.ERROR, status.message
    assert 'moved nothing' in status.message and 'output disabled' in status.message
    # It stopped before any burst, within a few DC corrections: those sent while the ramp to
    # 0 V still moves the rotor see that motion as theirs (measured: the third stops it).
    assert status.bursts == 0 and refused <= 3
    assert model.time - t < 3.0


def test_a_slow_dc_ramp_is_not_taken_for_an_unapplied_hold(table):
    # At 10 V/s the rotor moves by rest_band only 46 ms into the ramp: with start_timeout
    # 0.05 s and 10 ms of latency the hold was faulted as not applied (a reviewer's repro)
    config = dataclasses.replace(CONFIG, dc_slew_rate=10.0, start_timeout=0.05)
    controller = ctl.StepController(config, table)
    model = MotorModel(slew_rate=10.0)
    model.advance(0.01)
    start = float(model.state[2])
    controller.set_target(start + 2e-5)
    ctl.run_closed_loop(controller, model, 20.0, SAMPLE, 0.01,
                        stop_when=lambda c: c.state in DONE)
    status = controller.status()
    assert status.state == ctl.SETTLED, status.message
    assert abs(model.state[2] - (start + 2e-5)) <= TOL


def test_a_huge_finite_sample_plans_the_longest_burst_not_a_crash(table):
    controller, _ = make(table)
    controller.set_target(0.0)
    controller.update(0.01, 0.0)
    cmd = controller.update(0.012, -1e306)
    assert cmd.cycles == CONFIG.first_burst_cycles and cmd.direction == 1


@pytest.mark.parametrize('how', ['stop', 'fault'])
def test_a_target_after_a_stop_or_fault_plans_from_rest(table, how):
    # From a 550 V hold the ramp to 0 V takes 55 ms; a target inside the DC window planned
    # while the rotor is still on its way down took a needless backward step.
    controller, model = make(table)
    start, _ = move(controller, model, 6e-4)
    model.command(controller.stop() if how == 'stop' else controller.fault('test fault'))
    target = start + 3e-4
    controller.set_target(target)
    result = ctl.run_closed_loop(controller, model, 3.0, SAMPLE, LATENCY,
                                 stop_when=lambda c: c.state in DONE)
    status = controller.status()
    assert status.state == ctl.SETTLED, status.message
    assert status.bursts == 0
    assert result.position.min() >= target - 3.01e-4


def test_lowering_max_amplitude_below_the_hold_brings_it_down(table):
    controller, model = make(table)
    start, _ = move(controller, model, 6.5e-4)
    assert controller.dc_level > 550.0
    assert controller.configure(dataclasses.replace(CONFIG, max_amplitude=480.0)) is None
    assert controller.state == ctl.SETTLING and 're-planning' in controller.status().message
    ctl.run_closed_loop(controller, model, 3.0, SAMPLE, LATENCY,
                        stop_when=lambda c: c.state in DONE)
    status = controller.status()
    assert status.state == ctl.SETTLED, status.message
    assert status.dc_level <= 480.0
    assert abs(model.state[2] - (start + 6.5e-4)) <= TOL


def test_retarget_mid_move_cuts_the_burst_at_once(table):
    controller, model = make(table)
    controller.set_target(0.1)
    ctl.run_closed_loop(controller, model, 0.03, SAMPLE, LATENCY)
    assert controller.state == ctl.MOVING
    here = float(model.state[2])
    cmd = controller.set_target(0.01)
    assert cmd == ctl.STOP
    model.command(cmd)
    result = ctl.run_closed_loop(controller, model, 5.0, SAMPLE, LATENCY,
                                 stop_when=lambda c: c.state in DONE)
    assert controller.state == ctl.SETTLED
    assert abs(model.state[2] - 0.01) <= TOL
    # the cut burst ran at most its running period on: less than the stator swing plus 2 steps
    assert result.position.max() - here <= table.dc_gain * 640.0 + 2 * table.per_cycle(1, 480)
    assert controller.status().steps_commanded <= (here - 0.01) / mean_step(-1) + 5


def test_repeated_target_does_not_restart_the_move(table):
    controller, model = make(table)
    controller.set_target(0.01)
    ctl.run_closed_loop(controller, model, 0.03, SAMPLE)
    bursts = controller.status().bursts
    assert controller.set_target(0.01 + 0.4 * TOL) is None
    assert controller.status().bursts == bursts
    assert controller.target == 0.01


def test_stop_request_stops_and_reports_where(table):
    controller, model = make(table)
    controller.set_target(0.1)
    ctl.run_closed_loop(controller, model, 0.03, SAMPLE, LATENCY)
    cmd = controller.stop()
    assert cmd == ctl.STOP
    assert controller.state == ctl.IDLE
    assert controller.stopping
    model.command(cmd)
    result = ctl.run_closed_loop(controller, model, 0.05, SAMPLE, LATENCY)
    assert not result.commands
    assert not controller.stopping
    assert model.drive.mode == 'idle'
    # within one period (1 ms) and the rest time the rotor is where it stays, and the report
    # names that place
    assert result.position[4:].max() - result.position[4:].min() <= 1e-12
    where = float(re.search(r'stopped by request at (\S+) rad', controller.status().message)[1])
    assert where == pytest.approx(model.state[2], abs=1e-9)  # printed to 9 digits


def test_a_new_target_while_stopping_starts_from_rest(table):
    controller, model = make(table)
    controller.set_target(0.1)
    ctl.run_closed_loop(controller, model, 0.03, SAMPLE, LATENCY)
    model.command(controller.stop())
    assert controller.set_target(0.02) is None
    ctl.run_closed_loop(controller, model, 5.0, SAMPLE, LATENCY,
                        stop_when=lambda c: c.state in DONE)
    assert controller.state == ctl.SETTLED
    assert abs(model.state[2] - 0.02) <= TOL


@pytest.mark.parametrize('latency', [0.03, 0.3])
def test_moves_settle_when_commands_arrive_late(table, latency):
    # far later than command_latency (4 ms): every command is timed from the motion it causes
    controller, model = make(table)
    for target in (0.05, 0.0501, -0.01):
        controller.set_target(target)
        ctl.run_closed_loop(controller, model, 10.0, SAMPLE, latency,
                            stop_when=lambda c: c.state in DONE)
        assert controller.state == ctl.SETTLED, controller.status().message
        assert abs(model.state[2] - target) <= TOL
        assert controller.status().bursts <= 4


def test_target_outside_the_soft_limits_is_rejected_and_the_move_goes_on(table):
    config = dataclasses.replace(CONFIG, soft_limit_lower=-0.2, soft_limit_upper=0.2)
    controller, model = make(table, config=config)
    controller.set_target(0.05)
    ctl.run_closed_loop(controller, model, 0.03, SAMPLE)
    for bad in (0.25, -1.0, math.inf, math.nan):
        with pytest.raises(ctl.TargetError) as err:
            controller.set_target(bad)
        assert 'target' in str(err.value)
        if math.isfinite(bad):
            assert 'soft limits' in str(err.value) and '[-0.2, 0.2]' in str(err.value)
    assert controller.target == 0.05
    ctl.run_closed_loop(controller, model, 2.0, SAMPLE, stop_when=lambda c: c.state in DONE)
    assert controller.state == ctl.SETTLED
    assert abs(model.state[2] - 0.05) <= TOL


@pytest.mark.parametrize('bad', [True, False, np.bool_(True), '0.01', None, [0.01]])
def test_a_target_that_is_not_a_number_is_refused_naming_it(table, bad):
    # set_target(True) used to start a move to 1 rad; a string was parsed as a number
    controller = ctl.StepController(CONFIG, table)
    with pytest.raises(ctl.TargetError) as err:
        controller.set_target(bad)
    assert err.value.name == 'target' and err.value.value is bad
    assert str(err.value) == (f'target {bad!r} has the wrong type {type(bad).__name__}: must '
                              'be a number >= -6.28319 and <= 6.28319 rad (soft limits)')
    assert controller.state == ctl.IDLE and math.isnan(controller.target)
    # a number of any real type is still a target
    assert controller.check_target(np.float64(0.01)) == 0.01 and controller.check_target(0) == 0.0


def test_an_int_target_beyond_the_float_range_is_outside_the_soft_limits(table):
    # float(10 ** 400) raised a bare OverflowError; the message must not print 401 digits
    controller = ctl.StepController(CONFIG, table)
    with pytest.raises(ctl.TargetError) as err:
        controller.set_target(10 ** 400)
    text = str(err.value)
    assert text.startswith('target 1.000000e+400 (an int too large for a float) rad is '
                           'outside the soft limits [-6.28319, 6.28319] rad')
    assert err.value.allowed == '>= -6.28319 and <= 6.28319 rad (soft limits)'


def test_fault_stops_the_drive_and_reports_error(table):
    controller, model = make(table)
    controller.set_target(0.05)
    ctl.run_closed_loop(controller, model, 0.03, SAMPLE)
    assert controller.fault('joint_states stale for 0.5 s') == ctl.STOP
    assert controller.state == ctl.ERROR
    assert 'stale' in controller.status().message
    # no more commands until a new target
    result = ctl.run_closed_loop(controller, model, 0.05, SAMPLE)
    assert not result.commands


def test_non_finite_feedback_is_a_fault(table):
    controller, model = make(table)
    controller.set_target(0.05)
    controller.update(0.01, 0.0)
    assert controller.update(0.012, math.nan) == ctl.STOP
    assert controller.state == ctl.ERROR


def test_move_timeout_reports_error(table, stall_torque):
    # the load just below stall leaves a forward step too small to arrive within 0.2 s
    config = dataclasses.replace(CONFIG, move_timeout=0.2)
    controller, model = make(table, 0.9 * stall_torque, config=config)
    move(controller, model, 0.1, duration=1.0)
    assert controller.state == ctl.ERROR
    assert 'timed out' in controller.status().message


def test_settled_hold_corrects_a_disturbance(table):
    controller, model = make(table)
    start, result = move(controller, model, 0.003)
    assert controller.state == ctl.SETTLED
    level = controller.dc_level
    # the reading jumps 5e-6 rad forward (a knock, a sensor re-zero): the held move corrects
    # the DC level by the error over the DC gain
    t = result.t[-1] + SAMPLE
    x = float(model.state[2]) + 5e-6
    cmd = controller.update(t, x)
    assert controller.state == ctl.SETTLING
    assert cmd.frequency == 0.0
    # (the error includes the settled residue, ~1e-11 rad, which moves with the integrator's
    # rounding: 5e-6 rad alone is not the error to within rel 1e-9)
    error = controller.target - x
    assert error == pytest.approx(-5e-6, abs=1e-10)
    assert cmd.amplitude == pytest.approx(level + error / controller.estimator.dc_gain, rel=1e-9)


# ------------------------------------------------------------------------------ review fixes
def test_a_disturbed_hold_after_move_timeout_is_corrected(table):
    # the settled hold lasts longer than move_timeout; a disturbance then starts a correction
    # with a move_timeout of its own, and the hold is not dropped as a timed-out move
    config = dataclasses.replace(CONFIG, move_timeout=0.5)
    controller, model = make(table, config=config)
    start, _ = move(controller, model, 0.003)
    assert controller.state == ctl.SETTLED
    held = ctl.run_closed_loop(controller, model, 1.0, SAMPLE, LATENCY)
    assert controller.state == ctl.SETTLED and not held.commands
    t = held.t[-1] + SAMPLE
    model.command(controller.update(t, float(model.state[2]) + 5e-6))
    assert controller.state == ctl.SETTLING
    ctl.run_closed_loop(controller, model, 0.5, SAMPLE, LATENCY,
                        stop_when=lambda c: c.state in DONE)
    assert controller.state == ctl.SETTLED, controller.status().message
    assert abs(model.state[2] - (start + 0.003)) <= TOL
    assert controller.dc_level > 0.0


def test_a_correction_of_the_hold_times_out_on_its_own_clock(table):
    config = dataclasses.replace(CONFIG, move_timeout=0.5)
    controller, model = make(table, config=config)
    move(controller, model, 0.003)
    held = ctl.run_closed_loop(controller, model, 1.0, SAMPLE, LATENCY)
    # a sensor stuck 5e-6 rad off: the correction can never finish
    t0 = held.t[-1] + SAMPLE
    x = float(model.state[2]) + 5e-6
    k = 0
    while controller.state != ctl.ERROR and k < 1000:
        controller.update(t0 + k * SAMPLE, x)
        k += 1
    assert controller.state == ctl.ERROR
    assert 'correction of the settled hold timed out' in controller.status().message
    # it ran for move_timeout from the disturbance, not from the start of the move
    assert 0.5 < (k - 1) * SAMPLE <= 0.5 + SAMPLE


def test_after_a_stall_the_next_move_does_not_overshoot(table, stall_torque):
    controller, model = make(table, 2.0 * stall_torque)
    move(controller, model, 0.01, duration=5.0)
    assert controller.state == ctl.STALLED
    # the bursts without progress taught the estimator nothing
    assert controller.estimator.observed(1) == 0
    assert controller.estimator.scale(1) == pytest.approx(1.0)
    model.load_torque = 0.0  # the load is gone
    ctl.run_closed_loop(controller, model, 0.05, SAMPLE)
    start, result = move(controller, model, 0.003)
    status = controller.status()
    assert status.state == ctl.SETTLED, status.message
    assert abs(model.state[2] - (start + 0.003)) <= TOL
    assert status.steps_commanded <= 0.003 / mean_step(1) + 5
    # never beyond the target by more than a DC window (the swing of a healthy approach)
    assert (result.position - (start + 0.003)).max() <= table.dc_gain * CONFIG.max_amplitude


def test_after_a_stall_a_new_target_starts_from_the_model_step(table, stall_torque):
    # a half-stall load teaches a small forward step; a heavier one then stalls the motor
    controller, model = make(table, 0.5 * stall_torque)
    move(controller, model, 0.01)
    assert controller.estimator.scale(1) < 0.8
    model.load_torque = 2.0 * stall_torque
    move(controller, model, 0.01, duration=5.0)
    assert controller.state == ctl.STALLED
    model.load_torque = 0.0
    controller.set_target(controller.position + 0.003)
    # the fit of the load that stalled is forgotten: the first burst trusts the model again
    assert controller.estimator.scale(1) == pytest.approx(1.0)
    assert controller.estimator.observed(1) == 0
    dc_gain = controller.estimator.dc_gain
    ctl.run_closed_loop(controller, model, 5.0, SAMPLE, LATENCY,
                        stop_when=lambda c: c.state in DONE)
    assert controller.state == ctl.SETTLED
    assert controller.estimator.dc_gain == pytest.approx(dc_gain, rel=0.1)


@pytest.mark.parametrize('distance, load', [(-0.1, 0.5), (0.1, -0.5)])
def test_a_load_change_mid_burst_cuts_the_burst_past_the_target(table, stall_torque, distance,
                                                                load):
    # a load that helps the motion engages during a long burst: its steps grow ~1.5-fold, and
    # the burst is cut once the feedback shows the base past the target
    controller, model = make(table)
    start = float(model.state[2])
    target = start + distance
    controller.set_target(target)
    first = ctl.run_closed_loop(controller, model, 0.06, SAMPLE, LATENCY)
    assert first.commands[-1][1].cycles > 100  # the long burst is running
    model.load_torque = load * stall_torque
    result = ctl.run_closed_loop(controller, model, 10.0, SAMPLE, LATENCY,
                                 stop_when=lambda c: c.state in DONE, oversample=10)
    assert controller.state == ctl.SETTLED, controller.status().message
    assert abs(model.state[2] - target) <= TOL
    direction = 1 if distance > 0 else -1
    past = (direction * (result.fine_position - target)).max()
    # cut when past by a DC window and a model step; until the stop ends the running period
    # (one sample period, the latency, one drive period) the loaded steps go on
    window = table.dc_gain * CONFIG.max_amplitude
    loaded = mean_step(direction, load * stall_torque)
    on = (SAMPLE + LATENCY + 1.0 / CONFIG.coarse_frequency) * CONFIG.coarse_frequency
    assert past <= window + table.per_cycle(direction, 480.0) + on * loaded
    assert past <= 0.05 * abs(distance)


def test_feedback_time_going_back_restarts_the_time_base(table):
    controller, model = make(table)
    move(controller, model, 0.002)
    ctl.run_closed_loop(controller, model, 0.2, SAMPLE)
    assert controller.state == ctl.SETTLED
    old = controller.status().stamp
    here = controller.position
    # a late sample (within 0.1 s) is ignored as before
    assert controller.update(old - 0.01, here + 1e-3) is None
    assert controller.position == here and controller.state == ctl.SETTLED
    # the simulator restarted: time from 0, rotor at 0, drive idle
    fresh = MotorModel()
    fresh.advance(0.01)
    assert controller.update(fresh.time, float(fresh.state[2])) == ctl.STOP
    status = controller.status()
    assert status.state == ctl.ERROR
    assert f'time went back from {old:.6g} s to {fresh.time:.6g} s' in status.message
    assert status.stamp == fresh.time and status.dc_level == 0.0
    # the new samples are taken, and a new target works in the new time base
    start, _ = move(controller, fresh, 0.001)
    assert controller.state == ctl.SETTLED, controller.status().message
    assert abs(fresh.state[2] - (start + 0.001)) <= TOL


def test_a_soft_limit_tightened_mid_move_stops_it(table):
    controller, model = make(table)
    controller.set_target(0.1)
    ctl.run_closed_loop(controller, model, 0.03, SAMPLE, LATENCY)
    assert controller.state == ctl.MOVING
    # a change that keeps the target inside lets the move go on
    assert controller.configure(dataclasses.replace(CONFIG, soft_limit_upper=1.0)) is None
    assert controller.state == ctl.MOVING
    cmd = controller.configure(dataclasses.replace(CONFIG, soft_limit_upper=0.05))
    assert cmd == ctl.STOP
    status = controller.status()
    assert status.state == ctl.ERROR
    assert 'soft_limit_upper = 0.05 rad' in status.message and '0.1 rad' in status.message
    model.command(cmd)
    result = ctl.run_closed_loop(controller, model, 0.2, SAMPLE, LATENCY)
    assert not result.commands
    assert model.state[2] < 0.05
    # the property setter applies the same check (a lower limit above the target this time)
    controller.set_target(0.01)
    ctl.run_closed_loop(controller, model, 0.01, SAMPLE, LATENCY)
    controller.config = dataclasses.replace(CONFIG, soft_limit_lower=0.02)
    assert controller.state == ctl.ERROR
    assert 'soft_limit_lower = 0.02 rad' in controller.status().message


@pytest.mark.parametrize('frequency, duty', [
    (5000.0, 0.0), (20000.0, 0.0), (1000.0, 0.3), (1000.0, 0.5), (1000.0, 1.0)])
def test_a_coarse_drive_its_step_table_says_cannot_work_is_rejected(frequency, duty):
    # backward bursts that go forward (5-20 kHz), no or a wrong-signed step (duty 0.3-1)
    config = dataclasses.replace(CONFIG, coarse_frequency=frequency, max_frequency=20000.0,
                                 coarse_duty=duty)
    bad = ctl.StepTable.from_model(frequency=frequency, duty=duty)
    with pytest.raises(ParameterError) as err:
        ctl.check_drive(config, bad)
    text = str(err.value)
    for name in ('coarse_frequency', 'coarse_duty', 'coarse_amplitude'):
        assert name in err.value.name and name in text
    assert f'coarse_frequency = {frequency:g} Hz' in text and f'coarse_duty = {duty:g}' in text
    assert f'{bad.per_cycle(1, 480.0):+.3g} rad forward' in text
    assert f'{-bad.per_cycle(-1, 480.0):+.3g} rad backward' in text
    with pytest.raises(ParameterError):
        ctl.StepController(config, bad)


def test_working_coarse_drives_pass_the_step_table_check(table):
    ctl.check_drive(CONFIG, table)
    config = dataclasses.replace(CONFIG, coarse_frequency=2000.0)
    ctl.check_drive(config, ctl.StepTable.from_model(frequency=2000.0))


def test_amplitudes_above_max_voltage_are_rejected(table):
    config = dataclasses.replace(CONFIG, max_amplitude=1000.0)
    with pytest.raises(ParameterError) as err:
        ctl.StepController(config, table)  # the table ends at the model's 640 V
    assert 'max_amplitude = 1000 V' in str(err.value) and 'max_voltage = 640 V' in str(err.value)
    with pytest.raises(ParameterError) as err:
        ctl.check_drive(CONFIG, table, max_voltage=400.0)
    assert err.value.name == 'coarse_amplitude, max_amplitude, max_voltage'
    assert 'coarse_amplitude = 480 V, max_amplitude = 640 V' in str(err.value)
    assert 'max_voltage = 400 V' in str(err.value)


def test_a_step_table_of_another_coarse_drive_is_refused(table):
    # The 1 kHz duty-0 table steps well, so the positioning check passed it for any drive:
    # configure(coarse_duty=0.5) was accepted and the controller then stalled.
    controller = ctl.StepController(CONFIG, table)
    for changes in ({'coarse_duty': 0.5}, {'coarse_frequency': 2000.0}):
        config = dataclasses.replace(CONFIG, **changes)
        attempts = (lambda: ctl.StepController(config, table),
                    lambda: controller.configure(config),
                    lambda: setattr(controller, 'config', config),
                    lambda: ctl.check_drive(config, table))
        for attempt in attempts:
            with pytest.raises(ParameterError) as err:
                attempt()
            text = str(err.value)
            assert err.value.name == 'coarse_frequency, coarse_duty'
            assert err.value.value == (config.coarse_frequency, config.coarse_duty)
            assert (f'coarse_frequency = {config.coarse_frequency:g} Hz, coarse_duty = '
                    f'{config.coarse_duty:g} does not match the step table') in text
            assert 'simulated for coarse_frequency = 1000 Hz, coarse_duty = 0:' in text
            assert err.value.allowed in text
            assert err.value.allowed.startswith('coarse_frequency = 1000 Hz and coarse_duty = 0 ')
        # nothing changed
        assert controller.config is CONFIG and controller.estimator.table is table
    # set_table refuses a table of another drive the same way
    other = ctl.StepTable.from_model(frequency=2000.0)
    with pytest.raises(ParameterError, match='coarse_frequency = 1000 Hz, coarse_duty = 0 does '
                       'not match the step table, simulated for coarse_frequency = 2000 Hz'):
        controller.set_table(other)
    assert controller.estimator.table is table
    # with the table of the new drive (what controller_node passes) the change applies
    config = dataclasses.replace(CONFIG, coarse_frequency=2000.0)
    assert controller.configure(config, other) is None
    assert controller.config is config and controller.estimator.table is other
    # a change that keeps the coarse drive needs no new table
    controller.config = dataclasses.replace(config, tolerance=3e-6)
    assert controller.estimator.table is other


@pytest.mark.parametrize('name, value, shown, allowed', [
    ('duration', math.nan, 'nan s is not finite', 'finite and >= 0 s'),
    ('duration', math.inf, 'inf s is not finite', 'finite and >= 0 s'),
    ('duration', -0.01, '-0.01 s is out of range', 'finite and >= 0 s'),
    ('duration', True, 'True has the wrong type bool', 'finite and >= 0 s'),
    ('duration', '0.1', "'0.1' has the wrong type str", 'finite and >= 0 s'),
    ('sample_period', 0.0, '0.0 s is out of range', 'finite and > 0 s'),
    ('sample_period', -0.002, '-0.002 s is out of range', 'finite and > 0 s'),
    ('sample_period', math.nan, 'nan s is not finite', 'finite and > 0 s'),
    ('sample_period', math.inf, 'inf s is not finite', 'finite and > 0 s'),
    ('sample_period', None, 'None has the wrong type NoneType', 'finite and > 0 s'),
    ('latency', -1e-3, '-0.001 s is out of range', 'finite and >= 0 s'),
    ('latency', math.nan, 'nan s is not finite', 'finite and >= 0 s'),
    ('latency', True, 'True has the wrong type bool', 'finite and >= 0 s'),
    ('oversample', 0, '0 is out of range', 'a whole number >= 1'),
    ('oversample', 2.5, '2.5 is out of range', 'a whole number >= 1'),
    ('oversample', math.nan, 'nan is not finite', 'a whole number >= 1'),
    ('oversample', True, 'True has the wrong type bool', 'a whole number >= 1'),
])
def test_run_closed_loop_refuses_bad_arguments_naming_them(table, name, value, shown,
                                                           allowed):
    # sample_period=0 raised ZeroDivisionError, duration=nan "cannot convert float NaN to
    # integer", and a negative period ran nothing without a word
    controller, model = make(table)
    controller.set_target(1e-3)
    args = {'duration': 0.01, 'sample_period': SAMPLE, 'latency': LATENCY, 'oversample': 1}
    args[name] = value
    t = model.time
    with pytest.raises(ValueError) as err:
        ctl.run_closed_loop(controller, model, **args)
    kind = 'a number, ' if 'wrong type' in shown else ''
    assert str(err.value) == f"run_closed_loop '{name}' = {shown}: must be {kind}{allowed}"
    # refused before anything ran
    assert model.time == t and math.isnan(controller.position)


def test_run_closed_loop_refuses_a_sample_count_that_overflows(table):
    controller, model = make(table)
    with pytest.raises(ValueError) as err:
        ctl.run_closed_loop(controller, model, 1e300, 1e-10)
    text = str(err.value)
    assert "'duration' = 1e+300 s and 'sample_period' = 1e-10 s give inf samples" in text
    assert 'must give a finite number of samples' in text
    # the edge values themselves run: no time, and one sample per period
    assert ctl.run_closed_loop(controller, model, 0, SAMPLE).t.size == 0
    assert ctl.run_closed_loop(controller, model, SAMPLE, SAMPLE, 0, oversample=2.0).t.size == 1
