"""Tests of the scipy reference integrator against closed forms, invariants and Radau."""

import math

import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
from piezo_motor_ros import friction, reference
from piezo_motor_ros.drive import Drive, DriveCommand
from piezo_motor_ros.integration import IntegrationResult, SAMPLE_COLUMNS
from piezo_motor_ros.params import MotorParams
import pytest

P = MotorParams()
# friction of 1e-12 N·m against ~0.2 N·m of drive torque, and a rotor 2e5 times the stator
# inertia: the stator is a free driven damped oscillator to ~1e-11 relative
NO_FRICTION = P.replace(t_static=1e-12, t_coulomb=1e-12, sigma0=1e-6, sigma1=0.0,
                        i_rotor=1e-3)


def close(actual, desired, rtol=1e-7, scale=None):
    """Assert column-wise closeness, with an absolute floor of rtol times the column's peak."""
    scale = np.abs(desired).max(axis=0) if scale is None else scale
    for col in range(desired.shape[1]):
        assert_allclose(actual[:, col], desired[:, col], rtol=rtol, atol=rtol * scale[col],
                        err_msg=f'column {col}')


def sawtooth(amplitude, frequency, duty, cycles, t_end=None):
    drive = Drive()
    drive.set_command(DriveCommand(amplitude, frequency, duty, 1, cycles))
    return drive.segments_until(cycles / frequency if t_end is None else t_end)


def oscillator(p, theta0, omega0, v0, slope, tau):
    """Return the closed form of I th'' + C th' + k th = delta (v0 + slope tau), underdamped."""
    b = p.delta * slope / p.k_theta
    a = (p.delta * v0 - p.c_theta * b) / p.k_theta
    sigma = p.c_theta / (2.0 * p.i_stator)
    omega_d = math.sqrt(p.k_theta / p.i_stator - sigma ** 2)
    big_a = theta0 - a
    big_b = (omega0 - b + sigma * big_a) / omega_d
    decay = np.exp(-sigma * tau)
    cos, sin = np.cos(omega_d * tau), np.sin(omega_d * tau)
    theta = a + b * tau + decay * (big_a * cos + big_b * sin)
    omega = b + decay * ((-sigma * big_a + omega_d * big_b) * cos
                         + (-sigma * big_b - omega_d * big_a) * sin)
    return theta, omega


def test_stator_matches_closed_form_driven_oscillator():
    segments = np.array([[0.0, 4e-4, 0.0, 480.0], [4e-4, 4e-4, 480.0, 0.0],
                         [4e-4, 6e-4, 0.0, 0.0], [6e-4, 7e-4, 0.0, 200.0]])
    times = np.linspace(0.0, 7e-4, 141)[1:]
    result = reference.integrate(NO_FRICTION, np.zeros(5), segments, times)
    expected = np.empty((times.size, 2))
    theta, omega = 0.0, 0.0
    for t_a, t_b, v_a, v_b in segments:
        if t_b == t_a:
            continue
        slope = (v_b - v_a) / (t_b - t_a)
        inside = (times > t_a) & (times <= t_b)
        expected[inside] = np.column_stack(oscillator(NO_FRICTION, theta, omega, v_a, slope,
                                                      times[inside] - t_a))
        theta, omega = oscillator(NO_FRICTION, theta, omega, v_a, slope, t_b - t_a)
    s = result.samples
    scale = np.abs(expected).max(axis=0)
    assert_allclose(s[:, 1], expected[:, 0], rtol=1e-7, atol=1e-7 * scale[0])
    assert_allclose(s[:, 2], expected[:, 1], rtol=1e-7, atol=1e-7 * scale[1])
    assert_allclose(result.state[0], theta, rtol=1e-7, atol=1e-7 * scale[0])
    assert_allclose(result.state[1], omega, rtol=1e-7, atol=1e-7 * scale[1])
    assert np.abs(s[:, 3]).max() < 1e-12 and abs(result.state[2]) < 1e-12


@pytest.mark.parametrize('load', [0.0, 1e-5])
def test_momentum_balance_and_inelastic_sticking(load):
    # a negligible spring and no damping: only the load changes the total angular momentum
    p = P.replace(k_theta=1e-12, c_theta=0.0)
    y0 = np.array([0.0, 1.0, 0.0, 0.0, 0.0])
    times = np.linspace(0.0, 2e-3, 201)[1:]
    result = reference.integrate(p, y0, [[0.0, 2e-3, 0.0, 0.0]], times, load_torque=load)
    s = result.samples
    momentum = p.i_stator * s[:, 2] + p.i_rotor * s[:, 4]
    assert_allclose(momentum, p.i_stator * 1.0 - load * times, rtol=1e-8,
                    atol=1e-8 * p.i_stator)
    if load == 0.0:
        # the contact sticks within ~10 µs and the bristle mode decays (sigma0/sigma1 =
        # 2.6e4 1/s): both turn at L / (I_p + I_s), kinetic energy lost
        common = p.i_stator / (p.i_stator + p.i_rotor)
        late = times > 1.5e-3
        assert_allclose(s[late, 2], common, rtol=1e-8)
        assert_allclose(s[late, 4], common, rtol=1e-8)
        assert_allclose(s[late, 6], 0.0, atol=1e-5 * p.t_coulomb)
        energy = 0.5 * (p.i_stator * s[:, 2] ** 2 + p.i_rotor * s[:, 4] ** 2)
        assert_allclose(energy[-1], 0.5 * p.i_stator * common, rtol=1e-7)
        assert energy[-1] < 0.5 * p.i_stator


def test_paper_fig_11_200_hz_five_cycles():
    # five periods at 480 Vpp, duty 0: the paper's simulation gives 0.128184 degrees; the
    # straightforward model gives 0.1298 degrees (numerics note), 1.3 % more
    segments = sawtooth(480.0, 200.0, 0.0, 5)
    result = reference.integrate(P, np.zeros(5), segments, [0.0125, 0.025])
    angle = math.degrees(result.state[2])
    assert angle == pytest.approx(0.128184, rel=0.02)
    assert angle == pytest.approx(0.1298, rel=1e-3)
    assert_array_equal(result.samples[-1, 1:6], result.state)


def test_agrees_with_independent_radau_run():
    segments = sawtooth(480.0, 1000.0, 0.0, 2)
    lsoda = reference.integrate(P, np.zeros(5), segments, [1e-3, 2e-3])
    radau = reference.integrate(P, np.zeros(5), segments, [1e-3, 2e-3], method='Radau',
                                exact_samples=False)
    assert radau.stats['method'] == 'Radau'
    assert abs(lsoda.state[2] / radau.state[2] - 1.0) < 1e-6
    # physical scales: peak angles and velocities, and g(0) = T_s / sigma0 for the bristle
    scale = np.abs(radau.samples).max(axis=0)
    scale[5] = P.t_static / P.sigma0
    for col in range(1, 6):
        assert_allclose(lsoda.samples[:, col], radau.samples[:, col], rtol=1e-6,
                        atol=1e-6 * scale[col])


def test_exact_and_interpolated_samples_and_split_calls_agree():
    segments = sawtooth(480.0, 2000.0, 0.5, 1)
    times = np.linspace(0.0, 5e-4, 51)[1:]
    exact = reference.integrate(P, np.zeros(5), segments, times)
    dense = reference.integrate(P, np.zeros(5), segments, times, exact_samples=False)
    close(dense.samples, exact.samples)
    # the same run in two calls split inside a segment
    drive = Drive()
    drive.set_command(DriveCommand(480.0, 2000.0, 0.5, 1, 1))
    first = reference.integrate(P, np.zeros(5), drive.segments_until(1.7e-4), times[:17])
    second = reference.integrate(P, first.state, drive.segments_until(5e-4), times[17:])
    close(np.vstack([first.samples, second.samples]), exact.samples)
    close(second.state[None, :], exact.state[None, :],
          scale=np.abs(exact.samples[:, 1:6]).max(axis=0))


def test_sample_columns():
    segments = np.array([[0.0, 1e-4, 0.0, 300.0], [1e-4, 1e-4, 300.0, 0.0],
                         [1e-4, 2e-4, 0.0, 0.0]])
    y0 = np.array([1e-6, 0.0, 0.0, 0.0, 1e-7])
    times = np.array([0.0, 5e-5, 1e-4, 1e-4 + 1e-13, 1.5e-4, 2e-4])
    result = reference.integrate(P, y0, segments, times, load_torque=1e-5)
    assert isinstance(result, IntegrationResult)
    s = result.samples
    assert s.shape == (6, len(SAMPLE_COLUMNS)) == (6, 7)
    # voltage before a jump at the jump instant, then after it
    assert_allclose(s[:, 0], [0.0, 150.0, 300.0, 0.0, 0.0, 0.0], rtol=1e-14)
    assert_array_equal(s[0, 1:6], y0)
    assert_array_equal(s[-1, 1:6], result.state)
    v = s[:, 2] - s[:, 4]
    expected = friction.friction_torque(v, s[:, 5], friction.bristle_rate(v, s[:, 5], P), P)
    assert_allclose(s[:, 6], expected, rtol=1e-15)
    assert result.stats['backend'] == 'reference' and result.stats['nfev'] > 0
    assert result.stats['wall_time'] > 0.0
    empty = reference.integrate(P, y0, np.empty((0, 4)), [])
    assert_array_equal(empty.state, y0)
    assert empty.samples.shape == (0, 7)


def test_rhs_matches_friction_module_and_jacobian_matches_finite_differences():
    for p in (P, P.replace(sigma1_velocity_dependent=True, viscous=1e-6,
                           stribeck_exponent=1.5)):
        rhs, jac = reference.make_rhs(p, load_torque=2e-5)
        y = np.array([3e-4, 0.15, 1e-4, 0.05, 4e-7])
        v = y[1] - y[3]
        zdot = friction.bristle_rate(v, y[4], p)
        m_f = friction.friction_torque(v, y[4], zdot, p)
        volt = 100.0 + 2e5 * 1e-4
        expected = [y[1], (p.delta * volt - p.c_theta * y[1] - p.k_theta * y[0] - m_f)
                    / p.i_stator, y[3], (m_f - 2e-5) / p.i_rotor, zdot]
        assert_allclose(rhs(2e-4, y, 100.0, 2e5, 1e-4), expected, rtol=1e-13)
        numeric = np.empty((5, 5))
        for i in range(5):
            h = 1e-7 * max(abs(y[i]), 1e-3)
            up, down = y.copy(), y.copy()
            up[i] += h
            down[i] -= h
            numeric[:, i] = (rhs(0.0, up, 0.0, 0.0, 0.0) - rhs(0.0, down, 0.0, 0.0, 0.0)) / (2 * h)
        analytic = jac(0.0, y, 0.0, 0.0, 0.0)
        assert_allclose(analytic, numeric, rtol=1e-5, atol=1e-6 * np.abs(numeric).max())


@pytest.mark.parametrize('segments, times, match', [
    ([[0.0, 1e-4, 0.0, 1.0], [2e-4, 3e-4, 1.0, 1.0]], [], 'not contiguous'),
    ([[0.0, 1e-4, 0.0]], [], 'shape'),
    ([[1e-4, 0.0, 0.0, 1.0]], [], 'ends before it starts'),
    ([[0.0, 1e-4, 0.0, math.nan]], [], 'finite'),
    ([[0.0, 1e-4, 0.0, 1.0]], [2e-4], 'must lie in'),
    ([[0.0, 1e-4, 0.0, 1.0]], [5e-5, 4e-5], 'non-decreasing'),
])
def test_bad_inputs_are_rejected(segments, times, match):
    with pytest.raises(ValueError, match=match):
        reference.integrate(P, np.zeros(5), segments, times)


def test_bad_state_method_and_load():
    with pytest.raises(ValueError, match='state'):
        reference.integrate(P, [0.0, math.nan, 0.0, 0.0, 0.0], [[0.0, 1e-5, 0.0, 0.0]], [])
    with pytest.raises(ValueError, match='method'):
        reference.integrate(P, np.zeros(5), [[0.0, 1e-5, 0.0, 0.0]], [], method='RK45')
    with pytest.raises(ValueError, match='load_torque'):
        reference.integrate(P, np.zeros(5), [[0.0, 1e-5, 0.0, 0.0]], [],
                            load_torque=math.inf)


@pytest.mark.filterwarnings('error')
def test_lsoda_giving_up_falls_back_to_radau_without_a_stray_warning():
    # The 10 ms rises at 100 Hz are long stuck phases where LSODA gives up on some of them;
    # the fallback handles them, so its "perhaps bad Jacobian" warning must not reach the
    # user. Which rises fail depends on rounding, so on the machine: measured, the second
    # to tenth of ten on one machine (a Xeon), the fifth to tenth on another (an EPYC).
    run = reference.integrate(P, np.zeros(5), sawtooth(480.0, 100.0, 0.0, 5), [0.05])
    spans = run.stats.get('fallback_spans', [])
    assert spans, 'LSODA gave up on no rise: the fallback was not exercised'
    assert run.stats['fallbacks'] == len(spans)
    for t_a, t_b, said in spans:
        # whole rises of the sawtooth (its segments), each said why
        assert t_b - t_a == pytest.approx(0.01) and round(t_a * 100) == pytest.approx(t_a * 100)
        assert 'convergence failures' in said
    assert np.all(np.isfinite(run.state))
