"""Tests of the vectorised LuGre friction functions against hand-derived values."""

import math

import numpy as np
from numpy.testing import assert_allclose

from piezo_motor_ros import friction
from piezo_motor_ros.params import MotorParams

P = MotorParams()
TS, TC, S0, VS = 2.6e-4, 2.2e-4, 260.0, 0.2


def test_stribeck_g_limits_and_midpoint():
    g = friction.stribeck_g(np.array([0.0, VS, -VS, 1e3]), P)
    assert_allclose(g, [TS / S0, (TC + (TS - TC) * math.exp(-1.0)) / S0,
                        (TC + (TS - TC) * math.exp(-1.0)) / S0, TC / S0], rtol=1e-15)


def test_stribeck_exponent_is_configurable():
    p = P.replace(stribeck_exponent=1.0)
    g = friction.stribeck_g(2 * VS, p)
    assert_allclose(g, (TC + (TS - TC) * math.exp(-2.0)) / S0, rtol=1e-15)
    p = P.replace(stribeck_exponent=0.5)
    assert_allclose(friction.stribeck_g(4 * VS, p), (TC + (TS - TC) * math.exp(-2.0)) / S0,
                    rtol=1e-15)


def test_sigma1_constant_and_velocity_dependent():
    v = np.array([0.0, VS, -2 * VS])
    assert_allclose(friction.damping_sigma1(v, P), [0.01, 0.01, 0.01], rtol=0)
    q = P.replace(sigma1_velocity_dependent=True)
    assert_allclose(friction.damping_sigma1(v, q),
                    [0.01, 0.01 * math.exp(-1), 0.01 * math.exp(-4)], rtol=1e-15)


def test_bristle_rate():
    v = np.array([0.5, -0.5, 0.5, 0.0])
    z = np.array([0.0, 0.0, friction.stribeck_g(0.5, P), 1e-7])
    assert_allclose(friction.bristle_rate(v, z, P), [0.5, -0.5, 0.0, 0.0], atol=1e-16)
    # z beyond steady state relaxes back: |v| z / g exceeds v
    assert friction.bristle_rate(0.5, 2 * friction.stribeck_g(0.5, P), P) == -0.5


def test_friction_torque_hand_value():
    p = P.replace(viscous=1e-5)
    v, z, zdot = 0.3, 5e-7, 0.1
    assert_allclose(friction.friction_torque(v, z, zdot, p), 260 * 5e-7 + 0.01 * 0.1 + 3e-6,
                    rtol=1e-15)
    q = p.replace(sigma1_velocity_dependent=True)
    assert_allclose(friction.friction_torque(v, z, zdot, q),
                    260 * 5e-7 + 0.01 * math.exp(-(0.3 / 0.2) ** 2) * 0.1 + 3e-6, rtol=1e-15)


def test_steady_state_friction():
    v = np.array([1e-9, -1e-9, 0.0, 1e3, -1e3])
    assert_allclose(friction.steady_state_friction(v, P), [TS, -TS, 0.0, TC, -TC], rtol=1e-12)
    p = P.replace(viscous=1e-6)
    assert_allclose(friction.steady_state_friction(1e3, p), TC + 1e-3, rtol=1e-12)
    # at steady state z = z_ss: dz/dt = 0 and M_f = sigma0 z_ss + B v
    vs = np.linspace(-3, 3, 13)
    zss = friction.steady_state_bristle(vs, p)
    assert_allclose(friction.bristle_rate(vs, zss, p), 0.0, atol=1e-16)
    assert_allclose(friction.friction_torque(vs, zss, 0.0, p),
                    friction.steady_state_friction(vs, p), rtol=1e-14)
    assert_allclose(np.abs(zss[vs != 0]), friction.stribeck_g(vs[vs != 0], p), rtol=1e-15)


def test_broadcasting_and_dtype():
    v = np.linspace(-1, 1, 6).reshape(2, 3)
    z = np.full((2, 1), 1e-7)
    out = friction.friction_torque(v, z, friction.bristle_rate(v, z, P), P)
    assert out.shape == (2, 3) and out.dtype == np.float64
    assert friction.damping_sigma1(v, P).shape == (2, 3)
    assert np.ndim(friction.stribeck_g(0.1, P)) == 0
