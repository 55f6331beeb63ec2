"""Tests of the drive command validation and the piecewise-linear segment generator."""

import math

import numpy as np
from numpy.testing import assert_array_equal
from piezo_motor_ros.drive import Drive, DriveCommand, DriveError, MAX_CYCLES, MIN_FREQUENCY
import pytest

A = 480.0
F = 1000.0
T = 1.0 / F


def run(cmd, t_end, **kw):
    drive = Drive(**kw)
    drive.set_command(cmd)
    return drive.segments_until(t_end), drive


def expected_sawtooth(n, rise, t0=0.0, period=T, amp=A):
    """Rows of n periods with the rise/fall boundary at ps + rise (the module's formula)."""
    rows = []
    for k in range(n):
        ps, pe = t0 + k * period, t0 + (k + 1) * period
        peak = pe if rise == period else ps + rise
        rows += [[ps, peak, 0.0, amp], [peak, pe, amp, 0.0]]
    return np.array(rows)


def check_contiguous(seg):
    assert seg.shape[1] == 4
    assert_array_equal(seg[1:, 0], seg[:-1, 1])
    assert np.all(seg[:, 1] >= seg[:, 0])
    # no hidden jumps: a voltage change at an instant is always an explicit zero-length row
    assert_array_equal(seg[1:, 2], seg[:-1, 3])


def voltage_at(seg, times):
    """Evaluate segments at times that are not jump instants."""
    out = np.empty(len(times))
    for n, t in enumerate(times):
        i = np.nonzero((seg[:, 0] <= t) & (seg[:, 1] >= t) & (seg[:, 1] > seg[:, 0]))[0][0]
        t0, t1, v0, v1 = seg[i]
        out[n] = v0 + (v1 - v0) * (t - t0) / (t1 - t0)
    return out


@pytest.mark.parametrize('duty', [0.0, 0.02, 0.5, 1.0])
def test_sawtooth_breakpoints_and_values(duty):
    seg, drive = run(DriveCommand(A, F, duty), 3 * T)
    rise = (1.0 - duty) * T
    assert_array_equal(seg, expected_sawtooth(3, rise))
    check_contiguous(seg)
    assert drive.mode == 'sawtooth' and drive.busy
    assert drive.cycles_completed == 3 and drive.voltage_at_clock == 0.0
    assert drive.period_start == 3 * T and drive.next_period_start == 4 * T


def test_duty_zero_and_one_jump_rows():
    seg0, _ = run(DriveCommand(A, F, 0.0), T)
    assert_array_equal(seg0, [[0.0, T, 0.0, A], [T, T, A, 0.0]])
    seg1, _ = run(DriveCommand(A, F, 1.0), T)
    assert_array_equal(seg1, [[0.0, 0.0, 0.0, A], [0.0, T, A, 0.0]])


@pytest.mark.parametrize('duty', [0.0, 0.02, 0.3, 0.5, 0.98, 1.0])
def test_reverse_direction_equals_complementary_duty(duty):
    windows = [0.37e-3, 1e-3, 2.5e-3, 2.98e-3, 4e-3, 7.1e-3]
    outputs = []
    for cmd in (DriveCommand(A, F, duty, -1), DriveCommand(A, F, 1.0 - duty, 1)):
        drive = Drive()
        drive.set_command(cmd)
        outputs.append(np.concatenate([drive.segments_until(t) for t in windows]))
    assert_array_equal(outputs[0], outputs[1])
    # and it is the time mirror of each period of the forward waveform
    fwd, _ = run(DriveCommand(A, F, duty, 1), T)
    rev, _ = run(DriveCommand(A, F, duty, -1), T)
    mirrored = np.column_stack([T - fwd[::-1, 1], T - fwd[::-1, 0], fwd[::-1, 3],
                                fwd[::-1, 2]])
    np.testing.assert_allclose(rev, mirrored, rtol=0, atol=1e-18)


def test_burst_of_n_cycles_then_holds_zero():
    drive = Drive()
    drive.set_command(DriveCommand(A, F, 0.02, 1, 3.0))
    assert drive.active.cycles == 3
    first = drive.segments_until(1.5 * T)
    assert drive.cycles_completed == 1 and drive.busy
    assert drive.period_start == T and drive.next_period_start == 2 * T
    rest = drive.segments_until(5 * T)
    check_contiguous(np.concatenate([first, rest]))
    saw = expected_sawtooth(3, 0.98 * T)
    assert_array_equal(first, [saw[0], saw[1], [T, 1.5 * T, 0.0, A * 0.5 / 0.98]])
    assert_array_equal(rest[0], [1.5 * T, 0.98 * T + T, A * 0.5 / 0.98, A])
    assert_array_equal(rest[1:4], saw[3:])
    assert_array_equal(rest[4:], [[3 * T, 5 * T, 0.0, 0.0]])
    assert drive.cycles_completed == 3
    state = (drive.mode, drive.busy, drive.active, drive.voltage_at_clock)
    assert state == ('idle', False, None, 0.0)
    assert drive.period_start is None and drive.next_period_start is None


def test_burst_ending_exactly_at_window_end():
    drive = Drive()
    drive.set_command(DriveCommand(A, F, 0.0, 1, 2))
    seg = drive.segments_until(2 * T)
    assert_array_equal(seg, expected_sawtooth(2, T))
    assert drive.mode == 'idle' and not drive.busy and drive.cycles_completed == 2


def test_change_in_the_last_period_of_a_burst_applies_at_its_end():
    # the burst's last period is running when the new command comes: it must start when that
    # period ends, not be left pending while the drive goes idle (it was, once: a lost command)
    drive = Drive()
    drive.set_command(DriveCommand(A, F, 0.0, 1, 2))
    first = drive.segments_until(1.5 * T)
    new = DriveCommand(320.0, F, 0.0, 1, 0)
    drive.set_command(new)
    assert drive.pending == new
    seg = np.concatenate([first, drive.segments_until(4 * T)])
    check_contiguous(seg)
    saw = expected_sawtooth(2, T)
    # the second rise is split where the first window ended
    split = [[T, 1.5 * T, 0.0, A / 2], [1.5 * T, 2 * T, A / 2, A]]
    assert_array_equal(seg[:5], [saw[0], saw[1], *split, saw[3]])
    assert_array_equal(seg[5:], expected_sawtooth(2, T, t0=2 * T, amp=320.0))
    assert drive.active == new and drive.pending is None and drive.busy


def test_change_mid_period_takes_effect_at_period_end():
    drive = Drive()
    drive.set_command(DriveCommand(A, F, 0.5))
    first = drive.segments_until(1.5 * T)
    # the window ended exactly on the rise/fall boundary: the period is still running
    assert (drive.voltage_at_clock, drive.cycles_completed, drive.period_start) == (A, 1, T)
    new = DriveCommand(320.0, 500.0, 0.0, 1, 2)
    drive.set_command(new)
    assert drive.pending == new and drive.active.amplitude == A
    seg = np.concatenate([first, drive.segments_until(10 * T)])
    check_contiguous(seg)
    assert_array_equal(seg[:4], expected_sawtooth(2, 0.5 * T))
    assert_array_equal(seg[4:8], expected_sawtooth(2, 2e-3, t0=2 * T, period=2e-3, amp=320.0))
    assert_array_equal(seg[8:], [[6 * T, 10 * T, 0.0, 0.0]])
    assert drive.pending is None and drive.cycles_completed == 2


def test_latest_pending_command_wins_and_boundary_change_is_immediate():
    drive = Drive()
    drive.set_command(DriveCommand(A, F, 0.0))
    drive.segments_until(0.2 * T)
    drive.set_command(DriveCommand(100.0, F))
    drive.set_command(DriveCommand(200.0, F))
    assert drive.pending.amplitude == 200.0
    drive.segments_until(T)
    # the period ended exactly at the window end: the pending command is active now
    assert drive.pending is None and drive.active.amplitude == 200.0
    drive.set_command(DriveCommand(300.0, 2 * F))
    assert drive.pending is None and drive.active.amplitude == 300.0
    assert drive.period_start == T and drive.next_period_start == T + 0.5 * T
    seg = drive.segments_until(2 * T)
    assert_array_equal(seg, expected_sawtooth(2, 0.5 * T, t0=T, period=0.5 * T, amp=300.0))


def test_duty_one_start_jump_is_emitted_by_the_call_going_past_the_boundary():
    drive = Drive()
    drive.set_command(DriveCommand(A, F, 1.0))
    seg = drive.segments_until(T)
    assert_array_equal(seg[-1], [0.0, T, A, 0.0])
    assert drive.voltage_at_clock == 0.0 and drive.period_start == T
    # a command at the boundary applies at once, before the next period's jump
    drive.set_command(DriveCommand(A, F, 0.0))
    seg = drive.segments_until(1.5 * T)
    assert_array_equal(seg, [[T, 1.5 * T, 0.0, A / 2]])


def test_dc_ramps_at_slew_rate_and_holds():
    drive = Drive(slew_rate=1e4)
    drive.set_command(DriveCommand(100.0, 0.0))
    assert drive.mode == 'ramp' and drive.busy
    seg = drive.segments_until(0.015)
    assert_array_equal(seg, [[0.0, 0.01, 0.0, 100.0], [0.01, 0.015, 100.0, 100.0]])
    assert drive.mode == 'dc' and not drive.busy and drive.voltage_at_clock == 100.0
    drive.set_command(DriveCommand(50.0, 0.0))
    seg = drive.segments_until(0.0175)
    np.testing.assert_allclose(seg, [[0.015, 0.0175, 100.0, 75.0]], rtol=1e-14)
    # a new level mid-ramp starts from the present voltage
    drive.set_command(DriveCommand(85.0, 0.0))
    seg = drive.segments_until(0.02)
    np.testing.assert_allclose(seg, [[0.0175, 0.0185, 75.0, 85.0], [0.0185, 0.02, 85.0, 85.0]],
                               rtol=1e-13)
    check_contiguous(seg)


def test_dc_to_sawtooth_ramps_to_zero_first():
    drive = Drive(slew_rate=2e4)
    drive.set_command(DriveCommand(100.0, 0.0))
    drive.segments_until(0.01)
    drive.set_command(DriveCommand(A, F, 0.0, 1, 1))
    seg = drive.segments_until(0.02)
    check_contiguous(seg)
    ramp_end = 0.01 + 100.0 / 2e4
    assert_array_equal(seg, [[0.01, ramp_end, 100.0, 0.0], [ramp_end, ramp_end + T, 0.0, A],
                             [ramp_end + T, ramp_end + T, A, 0.0],
                             [ramp_end + T, 0.02, 0.0, 0.0]])


def test_abort_ramps_to_zero_from_present_voltage():
    drive = Drive(slew_rate=1e5)
    drive.set_command(DriveCommand(A, F, 0.0, 1, 5))
    drive.segments_until(0.5 * T)
    drive.set_command(DriveCommand(100.0, F))
    drive.abort()
    assert drive.active is None and drive.pending is None
    assert drive.mode == 'ramp' and drive.busy
    seg = drive.segments_until(0.01)
    down = 0.5 * T + 240.0 / 1e5
    assert_array_equal(seg, [[0.5 * T, down, 240.0, 0.0], [down, 0.01, 0.0, 0.0]])
    assert drive.mode == 'idle' and not drive.busy
    drive.abort()
    assert drive.mode == 'idle'


def test_stop_command_finishes_the_period():
    drive = Drive()
    drive.set_command(DriveCommand(A, F, 0.0))
    drive.segments_until(0.5 * T)
    drive.set_command(DriveCommand(0.0, F))
    seg = drive.segments_until(3 * T)
    assert_array_equal(seg, [[0.5 * T, T, 240.0, A], [T, T, A, 0.0], [T, 3 * T, 0.0, 0.0]])
    assert drive.mode == 'idle'


@pytest.mark.parametrize('duty', [0.0, 0.02, 0.5, 1.0])
def test_many_small_calls_equal_one_big_call(duty):
    rng = np.random.default_rng(3)
    cmd = DriveCommand(A, 20000.0, duty, 1, 150)
    big, _ = run(cmd, 0.01)
    drive = Drive()
    drive.set_command(cmd)
    ends = np.cumsum(rng.uniform(1e-6, 3e-4, 80))
    # windows also ending exactly on breakpoints
    ends = np.unique(np.concatenate([ends[ends < 0.01], 5e-5 * np.arange(1, 40), [0.01]]))
    small = [drive.segments_until(t) for t in ends]
    small = np.concatenate(small)
    check_contiguous(small)
    check_contiguous(big)
    jumps_big = big[big[:, 0] == big[:, 1]]
    jumps_small = small[small[:, 0] == small[:, 1]]
    assert_array_equal(jumps_small, jumps_big)
    assert set(big[:, 0]) <= set(small[:, 0])
    probe = np.setdiff1d(np.linspace(1e-7, 0.01 - 1e-7, 2001), jumps_big[:, 0])
    np.testing.assert_allclose(voltage_at(small, probe), voltage_at(big, probe), rtol=0,
                               atol=1e-9)
    assert drive.cycles_completed == 150 and drive.mode == 'idle'


def test_long_window_is_two_rows_per_period():
    seg, drive = run(DriveCommand(A, 20000.0, 0.1), 1.0)
    assert seg.shape == (40000, 4)
    check_contiguous(seg)
    assert drive.cycles_completed == 20000
    starts = seg[0::2, 0]
    np.testing.assert_allclose(starts, np.arange(20000) / 20000.0, rtol=0, atol=1e-15)


def test_clock_rules():
    drive = Drive(t0=5.0)
    assert drive.time == 5.0
    assert drive.segments_until(5.0).shape == (0, 4)
    drive.set_command(DriveCommand(A, F, 0.5))
    assert drive.segments_until(5.0).shape == (0, 4)
    seg = drive.segments_until(5.0 + T)
    assert_array_equal(seg[:, 0], [5.0, 5.0 + 0.5 * T])
    with pytest.raises(ValueError, match='earlier than the drive clock'):
        drive.segments_until(5.0)
    with pytest.raises(ValueError, match='not finite'):
        drive.segments_until(math.nan)
    drive.reset(1.0)
    state = (drive.time, drive.mode, drive.active, drive.cycles_completed)
    assert state == (1.0, 'idle', None, 0)
    assert_array_equal(drive.segments_until(2.0), [[1.0, 2.0, 0.0, 0.0]])


@pytest.mark.parametrize('field, value', [
    ('amplitude', -1.0), ('amplitude', 641.0), ('amplitude', math.nan),
    ('frequency', -1.0), ('frequency', 20001.0), ('frequency', math.inf),
    ('duty', -0.01), ('duty', 1.01), ('duty', math.nan),
    ('direction', 0), ('direction', 2), ('direction', math.nan),
    ('cycles', -1), ('cycles', 2.5), ('cycles', math.inf), ('amplitude', '480'),
    ('cycles', True), ('frequency', 5e-324), ('frequency', 1e-310), ('frequency', 1e-4),
    ('cycles', MAX_CYCLES + 1), ('cycles', 1e300),
])
def test_bad_commands_raise_naming_field_value_and_range(field, value):
    drive = Drive()
    drive.set_command(DriveCommand(A, F))
    before = (drive.active, drive.pending, drive.mode)
    with pytest.raises(DriveError) as info:
        drive.set_command(DriveCommand(**{field: value}))
    error = info.value
    assert isinstance(error, ValueError)
    assert error.field == field and error.allowed
    assert repr(field) in str(error) and error.allowed in str(error)
    if isinstance(value, float) and not math.isnan(value):
        assert error.value == value
    assert (drive.active, drive.pending, drive.mode) == before


@pytest.mark.parametrize('field', ['amplitude', 'frequency', 'duty', 'direction', 'cycles'])
@pytest.mark.parametrize('sign', [1, -1])
def test_an_int_beyond_the_float_range_is_out_of_range(field, sign):
    # e.g. simulate --cycles 1000...0: float() of it raises OverflowError
    value = sign * 10 ** 400
    fields = {'amplitude': A, 'frequency': F, 'duty': 0.0, 'direction': 1, 'cycles': 0}
    fields[field] = value
    with pytest.raises(DriveError) as info:
        DriveCommand(**fields).validate(640.0, 20000.0)
    error = info.value
    assert (error.field, error.value) == (field, value)
    shown = f'{"-" if sign < 0 else ""}1.000000e+400 (an int too large for a float)'
    assert str(error) == f'drive {field!r} = {shown} is out of range: must be {error.allowed}'


@pytest.mark.parametrize('setting', ['slew_rate', 'max_voltage', 'max_frequency'])
def test_a_drive_setting_beyond_the_float_range_is_named(setting):
    with pytest.raises(DriveError, match=rf"'{setting}' = 1\.000000e\+400 .* out of range"):
        Drive(**{setting: 10 ** 400})
    drive = Drive()
    with pytest.raises(DriveError) as info:
        setattr(drive, setting, 10 ** 400)
    assert info.value.field == setting


def test_validate_normalises():
    cmd = DriveCommand(480, 100, 0, -1.0, 3.0).validate(640.0, 20000.0)
    assert cmd == DriveCommand(480.0, 100.0, 0.0, -1, 3)
    assert type(cmd.cycles) is int and type(cmd.direction) is int
    assert type(cmd.amplitude) is float
    with pytest.raises(DriveError):
        DriveCommand(500.0).validate(400.0, 20000.0)
    with pytest.raises(DriveError, match='a DriveCommand'):
        Drive().set_command({'amplitude': 1.0})


def test_a_dc_hold_has_no_burst_and_no_shape():
    with pytest.raises(DriveError) as info:
        DriveCommand(300.0, 0.0, 0.0, -1, 50).validate(640.0, 1e4)
    assert (info.value.field, info.value.value) == ('cycles', 50)
    assert "drive 'cycles' = 50 with frequency 0: a DC hold has no period" in str(info.value)
    hold = DriveCommand(300.0, 0.0, 0.3, -1, 0).validate(640.0, 1e4)
    assert hold.ignored_fields == (('duty', 0.3), ('direction', -1))
    # a stop is never refused: what it cannot use is only reported
    stop = DriveCommand(0.0, 0.0, 0.0, 1, 5).validate(640.0, 1e4)
    assert stop.ignored_fields == (('cycles', 5),)
    assert DriveCommand(300.0, 0.0).validate(640.0, 1e4).ignored_fields == ()
    assert DriveCommand(300.0, 100.0, 0.3, -1, 5).validate(640.0, 1e4).ignored_fields == ()


def test_drive_settings_are_validated():
    with pytest.raises(DriveError) as info:
        Drive(slew_rate=0.0)
    assert info.value.field == 'slew_rate'
    with pytest.raises(DriveError):
        Drive(max_voltage=-1.0)
    drive = Drive()
    drive.set_command(DriveCommand(480.0, 100.0))
    with pytest.raises(DriveError) as info:
        drive.max_voltage = 400.0
    assert info.value.field == 'max_voltage'
    drive.max_voltage = 500.0
    assert drive.max_voltage == 500.0
    drive.slew_rate = 5e3
    assert drive.slew_rate == 5e3


@pytest.mark.parametrize('frequency', [5e-324, 1e-310, 1e-300, 0.999 * MIN_FREQUENCY])
def test_frequency_between_dc_and_the_minimum_is_rejected(frequency):
    # 1/f of these is inf or huge: the period grid would be NaN and the drive would fail
    # part-way through a window
    drive = Drive()
    with pytest.raises(DriveError) as info:
        drive.set_command(DriveCommand(A, frequency))
    error = info.value
    assert (error.field, error.value) == ('frequency', frequency)
    assert error.allowed == '0 (DC hold) or >= 0.001 Hz and <= 20000 Hz'
    assert error.allowed in str(error) and repr(frequency) in str(error)
    assert drive.mode == 'idle' and drive.active is None


def test_lowest_frequency_and_longest_burst_run():
    drive = Drive()
    drive.set_command(DriveCommand(A, MIN_FREQUENCY, 0.0, 1, MAX_CYCLES))
    seg = drive.segments_until(1.0)
    check_contiguous(seg)
    assert np.all(np.isfinite(seg))
    # the first second of the 1000 s rise
    assert_array_equal(seg, [[0.0, 1.0, 0.0, A * 1e-3]])
    assert drive.next_period_start == 1.0 / MIN_FREQUENCY
    # 0 is still the DC hold
    drive.set_command(DriveCommand(A, 0.0))
    assert drive.pending == DriveCommand(A, 0.0)


def test_max_frequency_below_the_lowest_frequency_is_rejected():
    with pytest.raises(DriveError) as info:
        Drive(max_frequency=1e-4)
    assert info.value.field == 'max_frequency' and '0.001' in info.value.allowed
    assert Drive(max_frequency=MIN_FREQUENCY).max_frequency == MIN_FREQUENCY


def test_new_slew_rate_replans_the_ramp_in_progress():
    drive = Drive(slew_rate=1000.0)
    drive.set_command(DriveCommand(600.0, 0.0))
    seg = drive.segments_until(0.1)
    np.testing.assert_allclose(seg, [[0.0, 0.1, 0.0, 100.0]], rtol=1e-14)
    drive.slew_rate = 1e6
    # from the present voltage (no jump) to the target at the new rate
    assert drive.voltage_at_clock == pytest.approx(100.0, rel=1e-14)
    seg = drive.segments_until(0.2)
    end = 0.1 + 500.0 / 1e6
    np.testing.assert_allclose(seg, [[0.1, end, 100.0, 600.0], [end, 0.2, 600.0, 600.0]],
                               rtol=1e-13)
    check_contiguous(seg)
    assert drive.mode == 'dc' and drive.voltage_at_clock == 600.0
    # a slower rate during the ramp to 0 V before a sawtooth stretches that ramp as well
    drive.set_command(DriveCommand(A, F, 0.0))
    drive.segments_until(0.2001)
    v = drive.voltage_at_clock
    assert v == pytest.approx(500.0)
    drive.slew_rate = 1e4
    seg = drive.segments_until(0.3)
    down = 0.2001 + v / 1e4
    assert seg[0, 1] == pytest.approx(down, rel=1e-12) and seg[0, 2:].tolist() == [v, 0.0]
    check_contiguous(seg)
    assert drive.mode == 'sawtooth' and drive.period_start > down


def test_slew_rate_change_at_ramp_start_and_outside_a_ramp():
    drive = Drive(slew_rate=1000.0)
    drive.set_command(DriveCommand(100.0, 0.0))
    assert drive.mode == 'ramp'
    drive.slew_rate = 2000.0  # still at 0 V: the whole ramp at the new rate
    assert_array_equal(drive.segments_until(0.05), [[0.0, 0.05, 0.0, 100.0]])
    assert drive.mode == 'dc'
    drive.slew_rate = 1.0  # not ramping: nothing to re-plan
    assert drive.mode == 'dc' and drive.voltage_at_clock == 100.0


def test_snapshot_and_restore_return_to_the_captured_state():
    drive = Drive()
    drive.set_command(DriveCommand(A, F, 0.3, 1, 5))
    drive.segments_until(1.5 * T)
    drive.set_command(DriveCommand(100.0, 0.0))
    snap = drive.snapshot()
    before = (drive.time, drive.voltage_at_clock, drive.mode, drive.active, drive.pending,
              drive.cycles_completed, drive.period_start)
    first = drive.segments_until(9 * T)
    drive.restore(snap)
    assert (drive.time, drive.voltage_at_clock, drive.mode, drive.active, drive.pending,
            drive.cycles_completed, drive.period_start) == before
    assert_array_equal(drive.segments_until(9 * T), first)
