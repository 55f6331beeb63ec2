"""The settings of :class:`MotorModel`: load torque and step bounds, refused by name."""

import math

import numpy as np
from piezo_motor_ros import fast
from piezo_motor_ros.model import MAX_LOAD_TORQUE, MotorModel
from piezo_motor_ros.params import ParameterError
import pytest

ALLOWED = {
    'load_torque': f'>= {-MAX_LOAD_TORQUE:g} and <= {MAX_LOAD_TORQUE:g} N·m',
    'max_step': f'>= {fast.DEFAULT_MIN_STEP:g} s and <= {fast.DEFAULT_STICK_STEP:g} s',
    'torque_step': f'> 0 N·m and <= {fast.MAX_TORQUE_STEP:g} N·m',
}
SETTINGS = list(ALLOWED)


def refuse(model, name, value):
    """Set a refused value; check it is named and that the setting is unchanged."""
    before = getattr(model, name)
    with pytest.raises(ParameterError) as info:
        setattr(model, name, value)
    assert getattr(model, name) == before
    error = info.value
    assert error.name == name and error.allowed == ALLOWED[name]
    assert str(error).startswith(f'parameter {name!r} = ') and error.allowed in str(error)
    return error


@pytest.mark.parametrize('name', SETTINGS)
@pytest.mark.parametrize('value', [True, False, np.bool_(True)])
def test_a_bool_is_refused_not_taken_as_a_number(name, value):
    # True is 1.0 to float(): a load of 1 N·m, or the largest torque_step, by mistake
    error = refuse(MotorModel(), name, value)
    assert error.value is value
    assert f'has the wrong type {type(value).__name__}: must be a number' in str(error)


@pytest.mark.parametrize('name', SETTINGS)
@pytest.mark.parametrize('sign', [1, -1])
def test_an_int_beyond_the_float_range_is_out_of_range(name, sign):
    value = sign * 10 ** 400
    error = refuse(MotorModel(), name, value)
    assert error.value == value
    shown = f'{"-" if sign < 0 else ""}1.000000e+400 (an int too large for a float)'
    assert str(error) == f'parameter {name!r} = {shown} is out of range: must be {error.allowed}'


@pytest.mark.parametrize('name', SETTINGS)
@pytest.mark.parametrize('value', ['abc', None, [1e-6]])
def test_a_value_that_is_not_a_number_is_named(name, value):
    error = refuse(MotorModel(), name, value)
    assert 'is not a number: must be a number' in str(error)


@pytest.mark.parametrize('name, value', [('load_torque', 2.0), ('load_torque', math.nan),
                                         ('max_step', 1e-3), ('torque_step', 0.0),
                                         ('torque_step', math.inf)])
def test_out_of_range_values_are_named(name, value):
    error = refuse(MotorModel(), name, value)
    assert str(error) == (f'parameter {name!r} = {value!r} is invalid: must be '
                          f'{ALLOWED[name]}')


def test_ints_and_numpy_floats_are_taken_as_floats():
    model = MotorModel()
    model.load_torque = 0
    assert type(model.load_torque) is float and model.load_torque == 0.0
    model.load_torque = np.float64(-1e-5)
    assert type(model.load_torque) is float and model.load_torque == -1e-5
    model.torque_step = 1
    assert type(model.torque_step) is float and model.torque_step == 1.0


@pytest.mark.parametrize('name', ['max_step', 'torque_step'])
def test_the_constructor_checks_the_step_bounds_alike(name):
    with pytest.raises(ParameterError, match=f"{name}' = True has the wrong type bool"):
        MotorModel(**{name: True})
    with pytest.raises(ParameterError, match=rf"{name}' = 1\.000000e\+400 .* out of range"):
        MotorModel(**{name: 10 ** 400})
