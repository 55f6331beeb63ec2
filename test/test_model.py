"""The settings of :class:`MotorModel`: load torque and step bounds, refused by name."""

import math

import numpy as np
from piezo_motor_ros import fast
from piezo_motor_ros.drive import DriveCommand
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


def test_a_refused_max_voltage_leaves_the_model_and_its_drive_unchanged():
    # the waiting command will run: a limit below it is refused, and nothing is changed
    model = MotorModel()
    model.command(DriveCommand(600.0, 100.0))
    model.advance(0.005)
    model.command(DriveCommand(630.0, 100.0))  # pending until the period ends
    with pytest.raises(ParameterError) as info:
        model.params = model.params.replace(max_voltage=610.0)
    assert (info.value.name, info.value.value) == ('max_voltage', 610.0)
    assert 'the pending drive amplitude 630 V' in str(info.value)
    assert model.params.max_voltage == 640.0 and model.drive.max_voltage == 640.0
    model.params = model.params.replace(max_voltage=630.0)
    assert model.params.max_voltage == 630.0 and model.drive.max_voltage == 630.0


@pytest.mark.parametrize('integrator', ['fast', 'reference'])
def test_a_zero_length_advance_gives_the_sample_of_the_advance_that_reached_its_instant(
        integrator):
    # a rotor held against a load: at rest the bristle carries it, M_f = load (statics)
    model = MotorModel(integrator=integrator)
    model.load_torque = 1e-4
    reached = model.advance(5e-3)
    again = model.advance(5e-3)
    assert reached.friction_torque[-1] == pytest.approx(1e-4, rel=1e-6)
    assert again.friction_torque[-1] == reached.friction_torque[-1]
    # at the end of a duty-0 period the voltage falls 400 V -> 0 V: a sample at that instant
    # shows the voltage before the jump, the zero-length advance too
    model = MotorModel(integrator=integrator)
    model.command(DriveCommand(400.0, 1000.0, 0.0))
    assert model.advance(1e-3).voltage[-1] == 400.0
    assert model.advance(1e-3).voltage[-1] == 400.0
    assert model.advance(1.5e-3).voltage[-1] == pytest.approx(200.0)


@pytest.mark.parametrize('value', [True, None, '0.1', [0.1]])
def test_advance_refuses_a_t_end_that_is_not_a_time(value):
    model = MotorModel()
    with pytest.raises(ValueError, match=r't_end = .* has the wrong type .*: must be a time '
                                         r'\[s\], finite and >= the model time 0.0 s'):
        model.advance(value)
    assert model.time == 0.0
    model.advance(np.float64(1e-3))
    assert model.time == 1e-3


@pytest.mark.parametrize('value', ['false', 0, 1, None])
def test_enabled_takes_only_a_bool(value):
    model = MotorModel()
    with pytest.raises(ParameterError, match="setting 'enabled' = .* has the wrong type .*: "
                                             'must be True or False'):
        model.enabled = value
    assert model.enabled is True
    model.enabled = np.bool_(False)
    assert model.enabled is False
