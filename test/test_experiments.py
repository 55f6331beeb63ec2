"""
Argument checks of the standard experiments, and the regime when it cannot be counted.

Real, short simulations throughout (a 5 kHz drive of a few cycles takes milliseconds with the
fast integrator); where a wrong argument used to loop, the real measurement is wrapped in a
counter that stops the test after a bounded number of simulations instead of hanging.
"""

import math

import numpy as np
from piezo_motor_ros import experiments, regime
from piezo_motor_ros.drive import DriveCommand, DriveError
from piezo_motor_ros.experiments import ExperimentError
from piezo_motor_ros.model import MAX_LOAD_TORQUE, MotorModel
import pytest

#: A cheap drive that advances: 2 cycles at 5 kHz are 0.4 ms of simulated time.
FAST_DRIVE = {'amplitude': 480.0, 'frequency': 5000.0, 'cycles': 1, 'skip': 1}


def assert_names(info, name, value):
    """Check that the error names the argument, shows the value and says what is allowed."""
    text = str(info.value)
    assert info.value.name == name
    assert name in text and 'must be' in text
    assert repr(value) in text or str(value) in text, text


@pytest.fixture
def counted(monkeypatch):
    """Count the real step measurements of find_stall_torque, and stop a runaway loop."""
    calls = []
    real = experiments.measure_step

    def measure(*args, **kwargs):
        calls.append(kwargs.get('load_torque'))
        if len(calls) > 150:
            raise AssertionError(f'{len(calls)} simulations: the bisection does not end')
        return real(*args, **kwargs)

    monkeypatch.setattr(experiments, 'measure_step', measure)
    return calls


# ------------------------------------------------------------------------ measure_step
@pytest.mark.parametrize('name, value', [
    ('cycles', 0), ('cycles', -1), ('cycles', -2), ('cycles', 2.5), ('cycles', None),
    ('cycles', True), ('cycles', math.nan), ('cycles', 10 ** 30),
    ('skip', -1), ('skip', 0.5), ('skip', '2'),
    ('frequency', 0.0), ('frequency', -1.0), ('frequency', math.nan), ('frequency', math.inf),
    ('frequency', None), ('frequency', '1000'),
])
def test_measure_step_rejects_bad_counts_and_frequencies(name, value):
    # before: cycles 0/-1 gave a NaN mean with a RuntimeWarning, -2 an error about
    # `duration`, 2.5 was cut to 2, skip -1 measured only the last cycle, inf named
    # `duration` and None raised a raw TypeError
    args = dict(FAST_DRIVE, **{name: value})
    with pytest.raises(ExperimentError) as info:
        experiments.measure_step(**args)
    assert_names(info, name, value)


def test_measure_step_checks_the_drive_limits_before_simulating():
    with pytest.raises(DriveError) as info:
        experiments.measure_step(480.0, 1e6, cycles=2)
    assert info.value.name == 'frequency' and '20000' in str(info.value)
    # the model's own limit, when it is changed
    with pytest.raises(DriveError) as info:
        experiments.measure_step(480.0, 5000.0, cycles=2, model_options={'max_frequency': 1e3})
    assert info.value.name == 'frequency' and '1000' in str(info.value)
    with pytest.raises(DriveError) as info:
        experiments.measure_step(700.0, 5000.0, cycles=2)
    assert info.value.name == 'amplitude' and '640' in str(info.value)


def test_whole_counts_are_accepted_in_any_integral_type():
    plain = experiments.measure_step(**FAST_DRIVE)
    for cycles, skip in ((1.0, 1.0), (np.int64(1), np.int32(1))):
        other = experiments.measure_step(480.0, 5000.0, cycles=cycles, skip=skip)
        np.testing.assert_array_equal(other.steps, plain.steps)
    # more skipped than measured cycles is fine: nothing needs skip < cycles
    m = experiments.measure_step(480.0, 5000.0, cycles=1, skip=3)
    assert m.steps.size == 1 and m.mean_step > 0


# ------------------------------------------------------------------------ run
@pytest.mark.parametrize('times, bad', [
    ([0.0, 2e-3], '0.002'), ([-1e-4, 1e-3], '-0.0001'), ([0.0, math.nan], 'nan'),
    ([5e-4, 1e-4], '0.0001'), ([], 'shape (0,)'), ([[0.0, 1e-3]], 'shape (1, 2)'),
    (['a'], "'a'"),
])
def test_run_rejects_sample_times_outside_the_run(times, bad):
    # before: samples past `duration` were dropped without a word
    with pytest.raises(ExperimentError) as info:
        experiments.run(DriveCommand(480.0, 1000.0), 1e-3, times)
    assert info.value.name == 'sample_times'
    assert bad in str(info.value) and '0.001' in str(info.value), str(info.value)


def test_run_samples_up_to_the_end_of_the_run():
    run = experiments.run(DriveCommand(480.0, 1000.0), 1e-3, [0.0, 5e-4, 1e-3, 1e-3])
    np.testing.assert_array_equal(run.t, [0.0, 5e-4, 1e-3, 1e-3])


@pytest.mark.parametrize('duration', [0.0, -1.0, math.inf, math.nan, None, '1'])
def test_run_rejects_bad_durations(duration):
    with pytest.raises(ExperimentError) as info:
        experiments.run(DriveCommand(480.0, 1000.0), duration)
    assert_names(info, 'duration', duration)


# ------------------------------------------------------------------------ find_stall_torque
@pytest.mark.parametrize('tolerance', [0.0, -1.0, math.nan, math.inf, -math.inf, None])
def test_stall_search_rejects_bad_tolerances_before_simulating(counted, tolerance):
    # before: 0 and below looped for ever (a simulation a pass), NaN returned the unrefined
    # bracket
    with pytest.raises(ExperimentError) as info:
        experiments.find_stall_torque(480.0, 5000.0, cycles=1, skip=1, tolerance=tolerance)
    assert_names(info, 'tolerance', tolerance)
    assert counted == []


@pytest.mark.parametrize('upper', [0.0, -1e-4, 2.0, math.nan])
def test_stall_search_rejects_bad_upper_loads_before_simulating(counted, upper):
    with pytest.raises(ExperimentError) as info:
        experiments.find_stall_torque(480.0, 5000.0, cycles=1, skip=1, upper=upper)
    assert_names(info, 'upper', upper)
    assert counted == []


def test_stall_search_ends_when_the_bracket_cannot_shrink(counted):
    # a tolerance below the float spacing at the stall (before: an endless loop): the
    # search stops at two adjacent floats, after about 60 simulations
    search = experiments.find_stall_torque(480.0, 5000.0, cycles=1, skip=1, tolerance=1e-300)
    lo, hi = search.bracket
    assert 0.0 < lo < hi == np.nextafter(lo, math.inf)
    assert lo <= search.stall_torque <= hi
    assert len(counted) == len(search.samples) < 100
    # and it agrees with a search at an ordinary tolerance
    coarse = experiments.find_stall_torque(480.0, 5000.0, cycles=1, skip=1, tolerance=1e-7)
    assert coarse.bracket[0] <= lo and hi <= coarse.bracket[1]


# ------------------------------------------------------------------------ regime
def test_classify_says_unknown_without_counts():
    assert regime.classify(math.nan, math.nan) == regime.UNKNOWN
    assert regime.classify(math.nan, 1e-3) == regime.UNKNOWN
    assert regime.classify(0.0, math.nan) == regime.UNKNOWN
    # no ramp at all is idle whether or not the stuck time was counted
    assert regime.classify(math.nan, 0.0) == regime.IDLE
    assert regime.classify(0.0, 0.0) == regime.IDLE
    assert regime.classify(0.6, 1.0) == regime.STICK_SLIP
    assert regime.classify(0.4, 1.0) == regime.SLIP_SLIP
    assert set(regime.REGIMES) == {regime.STICK_SLIP, regime.SLIP_SLIP, regime.IDLE,
                                   regime.UNKNOWN}


def test_reference_trajectories_do_not_claim_slip_slip():
    # the reference has no stuck/ramp counters; before, even an idle model said slip-slip
    idle = MotorModel(integrator='reference')
    assert idle.advance(1e-4).regime == regime.UNKNOWN
    driven = MotorModel(integrator='reference')
    driven.command(DriveCommand(480.0, 5000.0))
    assert driven.advance(4e-4).regime == regime.UNKNOWN


def test_period_start_samples_give_no_reference_stuck_fraction():
    # measure_step samples once a period: the reference reported 1.0 where the fast
    # integrator counts 0.45 (480 V, 1 kHz, the skipped first cycle left out)
    fast = experiments.measure_step(480.0, 1000.0, cycles=2, skip=1)
    ref = experiments.measure_step(480.0, 1000.0, cycles=2, skip=1, integrator='reference')
    assert fast.regime == regime.SLIP_SLIP
    assert fast.run.stuck_fraction == pytest.approx(0.454, abs=0.01)
    assert ref.regime == regime.UNKNOWN
    assert math.isnan(ref.run.stuck_fraction)
    assert ref.mean_step == pytest.approx(fast.mean_step, rel=1e-3)


def test_the_regime_of_a_step_measurement_leaves_the_skipped_cycles_out():
    # the first cycle from rest sticks throughout only because the rotor starts at rest: at
    # 480 V, 1 kHz it took the count of 3 cycles to 0.64 ("stick-slip") where every steady
    # cycle is stuck for 0.45 of its ramps (slip-slip)
    steady = experiments.measure_step(480.0, 1000.0, cycles=100, skip=2)
    short = experiments.measure_step(480.0, 1000.0, cycles=10, skip=2)
    from_rest = experiments.measure_step(480.0, 1000.0, cycles=2, skip=0)
    assert steady.regime == short.regime == regime.SLIP_SLIP
    assert short.run.stuck_fraction == pytest.approx(steady.run.stuck_fraction, abs=1e-3)
    assert steady.run.stuck_fraction == pytest.approx(0.454, abs=0.01)
    assert from_rest.run.stuck_fraction > 0.7 and from_rest.regime == regime.STICK_SLIP
    # the counted span is run's regime_from, checked like its other arguments
    with pytest.raises(ExperimentError, match='regime_from'):
        experiments.run(DriveCommand(480.0, 1000.0), 2e-3, regime_from=2e-3)


def test_dense_reference_samples_estimate_the_stuck_fraction():
    # MIN_SAMPLES_PER_PERIOD a period over the whole run: the estimate is within the 2 / N
    # the criterion is chosen for of the fast integrator's exact count
    duration = 3e-3
    times = np.linspace(0.0, duration, 3 * regime.MIN_SAMPLES_PER_PERIOD + 1)
    command = DriveCommand(480.0, 1000.0)
    fast = experiments.run(command, duration, times)
    ref = experiments.run(command, duration, times, integrator='reference')
    assert ref.regime == fast.regime == regime.STICK_SLIP
    assert ref.stuck_fraction == pytest.approx(fast.stuck_fraction,
                                               abs=2.0 / regime.MIN_SAMPLES_PER_PERIOD)
    # an idle drive needs no density to be known idle
    idle = experiments.run(DriveCommand(0.0, 1000.0), duration, [duration],
                           integrator='reference')
    assert idle.regime == regime.IDLE and math.isnan(idle.stuck_fraction)


def test_resolution_criterion_counts_every_gap():
    period = 1e-3
    n = regime.MIN_SAMPLES_PER_PERIOD
    grid = np.linspace(0.0, 2 * period, 2 * n + 1)
    assert regime.resolves_stick_phases(grid, 0.0, 2 * period, period)
    # one gap twice too long, at the start, in the middle or at the end
    assert not regime.resolves_stick_phases(grid[2:], 0.0, 2 * period, period)
    assert not regime.resolves_stick_phases(np.delete(grid, n), 0.0, 2 * period, period)
    assert not regime.resolves_stick_phases(grid[:-2], 0.0, 2 * period, period)
    # period starts only
    assert not regime.resolves_stick_phases([0.0, period, 2 * period], 0.0, 2 * period,
                                            period)
    # no ramp to resolve
    assert regime.resolves_stick_phases([2 * period], 0.0, 2 * period, math.inf)


def test_unequal_spacing_is_weighted_by_time():
    # a ramp over 0..3 with the rotor stuck at the end of the first, long interval only
    voltage = np.array([0.0, 1.0, 2.0, 3.0])
    omega_stator = np.array([0.0, 0.0, 1.0, 1.0])
    omega_rotor = np.zeros(4)
    t = np.array([0.0, 2.0, 2.5, 3.0])
    counts = regime.stuck_fraction_from_samples(voltage, omega_stator, omega_rotor, 1.0)
    assert counts == (1.0, 3.0)
    seconds = regime.stuck_fraction_from_samples(voltage, omega_stator, omega_rotor, 1.0, t)
    assert seconds == (2.0, 3.0)


def test_the_default_upper_load_of_a_stall_search_stays_within_the_model_s_loads():
    # T_s = 0.65 N·m, in its range (<= 1 N·m): 2 T_s would be past the model's largest load
    s = 2500.0
    p = MotorModel().params.replace(t_static=2.6e-4 * s, t_coulomb=2.2e-4 * s,
                                    sigma0=260.0 * s, delta=3.72e-4 * s / 10,
                                    k_theta=342.7 * s / 10, i_stator=2.5e-9 * s / 10,
                                    i_rotor=5.3e-9 * s, sigma1=0.01 * s, c_theta=2.3e-5 * s / 10)
    stall = experiments.find_stall_torque(480.0, 1000.0, params=p, cycles=1, skip=0,
                                          tolerance=1e-3)
    assert max(load for load, _ in stall.samples) == MAX_LOAD_TORQUE
    assert 0.0 < stall.stall_torque < MAX_LOAD_TORQUE
