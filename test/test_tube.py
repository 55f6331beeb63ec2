"""Tests of the stator parameters derived from the piezoelectric tube (eqs. 1, 3-5)."""

import dataclasses
import math

import numpy as np
from numpy.testing import assert_allclose
from piezo_motor_ros.params import MotorParams
from piezo_motor_ros.tube import derive, paper_tube, TubeError
import pytest


def test_paper_tube_gives_table_2_within_2_percent():
    d = derive(paper_tube())
    assert_allclose([d.i_stator, d.k_theta, d.c_theta, d.delta],
                    [2.5e-9, 342.7, 2.3e-5, 3.72e-4], rtol=0.02)


def test_quasi_static_angle_at_480_volts_is_0_0299_degrees():
    d = derive(paper_tube())
    assert_allclose(math.degrees(d.quasi_static_angle(480.0)), 0.0299, rtol=0.01)
    assert d.quasi_static_angle(480.0) == pytest.approx(d.delta / d.k_theta * 480.0,
                                                        rel=1e-14)


def test_hand_computed_values():
    # eq. 4 with the tube length: rho pi l (r_o^4 - r_i^4) / 6
    i_p = 7600.0 * math.pi * 0.015 * (0.003 ** 4 - 0.0025 ** 4) / 6.0
    omega = 2.0 * math.pi * 59289.0
    # eq. 1: 2 k (d31 - d33) l0 n cos(alpha) / (pi r_o^2), magnitude
    per_volt = 2 * 0.75 * 645e-12 * 0.009 * 5 * math.sqrt(0.5) / (math.pi * 9e-6)
    d = derive(paper_tube())
    assert_allclose(d.i_stator, i_p, rtol=1e-14)
    assert_allclose(d.i_stator, 2.5033e-9, rtol=1e-4)
    assert_allclose(d.k_theta, omega ** 2 * i_p, rtol=1e-14)
    assert_allclose(d.c_theta, math.sqrt(d.k_theta * i_p) / 40.0, rtol=1e-14)
    assert_allclose(d.angle_per_volt, per_volt, rtol=1e-14)
    assert_allclose(d.delta, d.k_theta * per_volt, rtol=1e-14)
    # eq. 5: damping ratio from C_theta is 1/(2Q), and eq. 3 returns f_r
    assert_allclose(d.c_theta / (2 * math.sqrt(d.k_theta * d.i_stator)), 1 / 80.0, rtol=1e-14)
    assert_allclose(d.damping_ratio, 1 / 80.0, rtol=1e-15)
    assert_allclose(math.sqrt(d.k_theta / d.i_stator) / (2 * math.pi), 59289.0, rtol=1e-14)


def test_sign_convention_and_scaling():
    d = derive(paper_tube())
    # d31 < d33: eq. 1 as printed is negative (the paper's negative delta); magnitudes here
    assert d.angle_sign == -1 and d.delta > 0 and d.angle_per_volt > 0
    swapped = derive(dataclasses.replace(paper_tube(), d31=450e-12, d33=-195e-12))
    assert swapped.angle_sign == 1
    assert_allclose(swapped.delta, d.delta, rtol=1e-15)
    # the inertia is proportional to the length (what eq. 4 as printed leaves out)
    longer = derive(dataclasses.replace(paper_tube(), length=0.030))
    assert_allclose(longer.i_stator, 2 * d.i_stator, rtol=1e-14)
    more = derive(dataclasses.replace(paper_tube(), electrode_pairs=10))
    assert_allclose(more.angle_per_volt, 2 * d.angle_per_volt, rtol=1e-14)


def test_to_params_replaces_the_stator_fields():
    d = derive(paper_tube())
    p = d.to_params()
    derived = (d.i_stator, d.k_theta, d.c_theta, d.delta)
    assert (p.i_stator, p.k_theta, p.c_theta, p.delta) == derived
    assert p.replace(i_stator=2.5e-9, k_theta=342.7, c_theta=2.3e-5,
                     delta=3.72e-4) == MotorParams()
    base = MotorParams(sigma0=100.0)
    assert d.to_params(base).sigma0 == 100.0


@pytest.mark.parametrize('field, value', [
    ('length', 0.0), ('outer_radius', -1e-3), ('inner_radius', 3e-3),
    ('inner_radius', -1e-4), ('density', math.nan), ('electrode_length', 0.02),
    ('electrode_pairs', 0), ('electrode_pairs', 2.5), ('helix_angle', math.pi / 2),
    ('d33', -195e-12), ('resonance_frequency', 0.0), ('quality_factor', -40.0),
    ('compensation', 1.5), ('compensation', 0.0), ('length', '15 mm'),
    ('electrode_pairs', np.int64(0)), ('electrode_pairs', True),
    pytest.param('electrode_pairs', 10 ** 400, id='electrode_pairs-10**400'),
    ('density', np.bool_(True)), ('quality_factor', np.float64(math.inf)),
])
def test_invalid_designs_are_rejected(field, value):
    with pytest.raises(TubeError) as info:
        dataclasses.replace(paper_tube(), **{field: value})
    assert info.value.name in (field, 'd31')
    assert repr(info.value.name) in str(info.value)


def test_numpy_numbers_are_accepted():
    # before: np.int64(5) electrode pairs were rejected as "not a finite number" while numpy
    # floats passed
    design = dataclasses.replace(paper_tube(), electrode_pairs=np.int64(5),
                                 density=np.float64(7600.0), quality_factor=np.float32(40.0),
                                 length=np.int32(1) * 15e-3)
    assert design.electrode_pairs == 5 and type(design.electrode_pairs) is int
    assert derive(design) == derive(paper_tube())
    # an integral float is a whole count too, stored as an int
    assert type(dataclasses.replace(paper_tube(), electrode_pairs=5.0).electrode_pairs) is int


@pytest.mark.parametrize('changes, name', [
    # r_o^2 underflows to 0: before, a raw ZeroDivisionError from eq. 1
    ({'outer_radius': 1e-200, 'inner_radius': 0.0}, 'outer_radius'),
    ({'outer_radius': 1e-100, 'inner_radius': 0.0}, 'outer_radius'),
    # r_o^4 overflows (before: OverflowError)
    ({'outer_radius': 1e100, 'inner_radius': 0.0}, 'outer_radius'),
    # a wall thinner than the rounding of r_o^4 - r_i^4 (r_o^4 = 1e-320, subnormal)
    ({'outer_radius': 1e-80, 'inner_radius': 1e-80 * (1 - 1e-9)}, 'inner_radius'),
])
def test_degenerate_geometry_names_the_radius(changes, name):
    design = dataclasses.replace(paper_tube(), **changes)
    with pytest.raises(TubeError) as info:
        derive(design)
    assert info.value.name == name
    assert repr(getattr(design, name)) in str(info.value)
    assert 'must be' in str(info.value)


@pytest.mark.parametrize('changes, quantity, field', [
    ({'density': 1e-300}, 'c_theta', 'density'),
    ({'resonance_frequency': 1e200}, 'k_theta', 'resonance_frequency'),
    ({'outer_radius': 1e-70, 'inner_radius': 0.0}, 'c_theta', 'outer_radius'),
])
def test_under_and_overflowing_designs_name_the_quantity_and_fields(changes, quantity, field):
    design = dataclasses.replace(paper_tube(), **changes)
    with pytest.raises(TubeError) as info:
        derive(design)
    text = str(info.value)
    assert info.value.name == quantity and quantity in text
    assert f'{field} = {getattr(design, field)!r}' in text, text
