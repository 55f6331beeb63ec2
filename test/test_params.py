"""Tests of the validated motor parameters and the ROS parameters-file loader."""

import math
from pathlib import Path

import numpy as np
from piezo_motor_ros.params import (
    default_params, default_params_file, derived_quantities, format_value, load_params,
    MODEL_KEYS, MotorParams, PARAMETER_SPECS, ParameterError, read_ros_parameters)
import pytest
import yaml

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'motor.yaml'

TABLE_2 = {
    'k_theta': 342.7, 'c_theta': 2.3e-5, 'i_stator': 2.5e-9, 'i_rotor': 5.3e-9,
    't_static': 2.6e-4, 't_coulomb': 2.2e-4, 'sigma0': 260.0, 'sigma1': 0.01, 'viscous': 0.0,
    'stribeck_velocity': 0.2, 'stribeck_exponent': 2.0, 'delta': 3.72e-4, 'max_voltage': 640.0,
    'sigma1_velocity_dependent': False,
}


def write_params(tmp_path, document):
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump(document))
    return path


def test_defaults_are_table_2():
    assert MotorParams().to_dict() == TABLE_2


def test_specs_cover_every_field_in_order():
    assert tuple(PARAMETER_SPECS) == MODEL_KEYS == tuple(TABLE_2)
    for name, spec in PARAMETER_SPECS.items():
        assert spec.name == name
        assert spec.description
        if spec.type is float:
            assert spec.unit and spec.minimum < spec.maximum
            assert spec.in_range(TABLE_2[name])


def test_shipped_yaml_equals_dataclass_defaults():
    assert default_params_file() == CONFIG
    assert load_params(CONFIG) == MotorParams()
    assert default_params() == MotorParams()


def test_shipped_yaml_writes_floats_as_floats_and_has_node_keys():
    flat = read_ros_parameters(CONFIG)
    for name, spec in PARAMETER_SPECS.items():
        assert type(flat[name]) is spec.type, name
    assert {k: flat[k] for k in (
        'joint_name', 'publish_rate', 'time_mode', 'real_time_factor', 'max_frequency',
        'dc_slew_rate', 'load_torque', 'drive.amplitude', 'drive.frequency', 'drive.duty',
        'drive.direction', 'drive.cycles', 'vibrometer.sample_rate', 'vibrometer.radius',
        'vibrometer.noise_density', 'vibrometer.bandwidth', 'integrator.max_step',
        'integrator.torque_step')} == {
        'joint_name': 'piezo_rotor', 'publish_rate': 500.0, 'time_mode': 'wall',
        'real_time_factor': 1.0, 'max_frequency': 20000.0, 'dc_slew_rate': 10000.0,
        'load_torque': 0.0, 'drive.amplitude': 0.0, 'drive.frequency': 0.0,
        'drive.duty': 0.0, 'drive.direction': 1, 'drive.cycles': 0,
        'vibrometer.sample_rate': 100000.0, 'vibrometer.radius': 0.001,
        'vibrometer.noise_density': 0.0, 'vibrometer.bandwidth': 20000.0,
        'integrator.max_step': 3.0e-6, 'integrator.torque_step': 4.0e-4}
    text = CONFIG.read_text()
    assert text.startswith('#') and '/**:\n  ros__parameters:\n' in text
    for line in text.splitlines():
        if ':' in line and not line.lstrip().startswith('#') and not line.endswith(':'):
            assert '#' in line, f'key without a unit comment: {line!r}'


def test_out_of_range_message_names_parameter_value_and_range():
    with pytest.raises(ParameterError) as info:
        MotorParams(sigma0=-1.0)
    error = info.value
    assert isinstance(error, ValueError)
    assert (error.name, error.value) == ('sigma0', -1.0)
    assert error.allowed == '> 0 and <= 1e+08 N·m/rad'
    assert str(error) == ("parameter 'sigma0' = -1.0 is out of range: "
                          'must be > 0 and <= 1e+08 N·m/rad')


@pytest.mark.parametrize('name, value, words', [
    ('k_theta', 0.0, 'out of range'),
    ('k_theta', math.nan, 'not finite'),
    ('i_rotor', math.inf, 'not finite'),
    ('sigma1', -1e-9, 'out of range'),
    ('stribeck_exponent', 10.5, 'out of range'),
    ('stribeck_exponent', 0.0, 'out of range'),
    ('delta', -3.72e-4, 'out of range'),
    ('max_voltage', '640', 'wrong type'),
    ('t_static', True, 'wrong type'),
    ('viscous', None, 'missing'),
    ('sigma1_velocity_dependent', 1, 'wrong type'),
    ('sigma1_velocity_dependent', 'false', 'wrong type'),
])
def test_bad_values_are_rejected(name, value, words):
    with pytest.raises(ParameterError) as info:
        MotorParams(**{name: value})
    assert info.value.name == name
    assert repr(name) in str(info.value) and words in str(info.value)
    assert info.value.allowed in str(info.value)


@pytest.mark.parametrize('name, value, shown', [
    ('sigma0', 10 ** 400, '1.000000e+400 (an int too large for a float)'),
    ('delta', -10 ** 400, '-1.000000e+400 (an int too large for a float)'),
    ('k_theta', 10 ** 400 - 1, '9.999999e+399 (an int too large for a float)'),
    # beyond 4300 digits repr() of an int raises: the message must not call it
    ('i_rotor', 7 * 10 ** 5000, '7.000000e+5000 (an int too large for a float)'),
], ids=['1e400', '-1e400', '1e400-1', '7e5000'])
def test_an_int_beyond_the_float_range_is_out_of_range(name, value, shown):
    with pytest.raises(ParameterError) as info:
        MotorParams(**{name: value})
    error = info.value
    assert (error.name, error.value, error.allowed) == (name, value,
                                                        PARAMETER_SPECS[name].allowed())
    assert str(error) == (f'parameter {name!r} = {shown} is out of range: must be '
                          f'{error.allowed}')


def test_format_value_shows_huge_ints_in_scientific_notation_and_the_rest_as_repr():
    assert format_value(2 ** 1024) == '1.797693e+308 (an int too large for a float)'
    assert format_value(12345678 * 10 ** 400) == '1.234567e+407 (an int too large for a float)'
    for value in (10 ** 308, 1.5, 'a', None, True, np.int64(3)):
        assert format_value(value) == repr(value)
    # the wrong-type message of a bool parameter shows a huge int alike
    with pytest.raises(ParameterError, match=r'= 1\.000000e\+5000 .* has the wrong type int'):
        MotorParams(sigma1_velocity_dependent=10 ** 5000)


def test_load_params_with_a_huge_int_names_it(tmp_path):
    path = tmp_path / 'params.yaml'
    path.write_text(CONFIG.read_text().replace('sigma0: 260.0', 'sigma0: 1' + '0' * 400))
    with pytest.raises(ParameterError, match=r"'sigma0' = 1\.000000e\+400 .* out of range"):
        load_params(path)


def test_inclusive_bounds_and_int_coercion():
    p = MotorParams(c_theta=0, sigma1=0.0, viscous=0, stribeck_exponent=10, sigma0=1000)
    assert p.c_theta == 0.0 and p.stribeck_exponent == 10.0
    assert type(p.sigma0) is float and p.sigma0 == 1000.0
    assert MotorParams(sigma0=np.float64(300.0)).sigma0 == 300.0
    assert MotorParams(sigma1_velocity_dependent=np.bool_(True)).sigma1_velocity_dependent


def test_cross_field_check_names_both_fields():
    with pytest.raises(ParameterError) as info:
        MotorParams(t_coulomb=3e-4)
    assert info.value.name == 't_coulomb, t_static'
    assert info.value.value == (3e-4, 2.6e-4)
    assert "'t_coulomb'" in str(info.value) and "'t_static'" in str(info.value)
    assert MotorParams(t_coulomb=2.6e-4).t_coulomb == 2.6e-4


def test_a_bristle_softer_than_a_radian_at_breakaway_is_refused_naming_both_fields():
    # sigma0 = 1e-20 N·m/rad used to pass, and the fast core then never moved the rotor
    with pytest.raises(ParameterError, match=r't_static / sigma0 = 2\.6e\+16 rad: must be <= 1 '
                       r'rad') as info:
        MotorParams(sigma0=1e-20)
    assert info.value.name == 't_static, sigma0'
    assert info.value.value == (2.6e-4, 1e-20)
    assert 'sigma0 >= 0.00026 N·m/rad' in str(info.value)
    assert MotorParams(sigma0=2.6e-4).sigma0 == 2.6e-4
    with pytest.raises(ParameterError, match="'t_static' = 0.5 and 'sigma0' = 0.25"):
        MotorParams(t_static=0.5, sigma0=0.25)


def test_from_mapping_round_trip_unknown_and_missing_keys():
    p = MotorParams(sigma0=300.0)
    assert MotorParams.from_mapping(p.to_dict()) == p
    with pytest.raises(ParameterError) as info:
        MotorParams.from_mapping({**TABLE_2, 'sigma_0': 1.0, 'bogus': 2})
    assert info.value.name == 'bogus, sigma_0'
    assert "'sigma_0'" in str(info.value) and 'known parameters' in str(info.value)
    partial = dict(TABLE_2)
    del partial['delta'], partial['viscous']
    with pytest.raises(ParameterError) as info:
        MotorParams.from_mapping(partial)
    assert info.value.name == 'viscous, delta'
    assert "'delta'" in str(info.value)
    assert MotorParams.from_mapping({'delta': 4e-4}, base=p) == p.replace(delta=4e-4)


def test_replace_validates_and_rejects_unknown_names():
    p = MotorParams()
    q = p.replace(sigma1=0.02, sigma1_velocity_dependent=True)
    assert (q.sigma1, q.sigma1_velocity_dependent) == (0.02, True)
    assert p.sigma1 == 0.01
    with pytest.raises(ParameterError):
        p.replace(sigma1=-0.02)
    with pytest.raises(ParameterError) as info:
        p.replace(sgima1=0.02)
    assert info.value.name == 'sgima1'
    with pytest.raises(AttributeError):
        p.sigma1 = 0.5


def test_an_overdamped_stator_is_refused_naming_the_three_fields():
    critical = 2.0 * math.sqrt(342.7 * 2.5e-9)
    assert MotorParams(c_theta=0.999 * critical).c_theta == 0.999 * critical
    with pytest.raises(ParameterError, match="'c_theta' = 0.1 is too large") as info:
        MotorParams(c_theta=0.1)
    assert info.value.name == 'c_theta, k_theta, i_stator'
    assert f'{critical:.4g}' in str(info.value)


def test_load_params_picks_model_keys_ignores_node_keys_and_accepts_ints(tmp_path):
    body = {**TABLE_2, 'sigma0': 1000, 'max_voltage': 600, 'joint_name': 'j',
            'publish_rate': 100, 'use_sim_time': True, 'drive': {'amplitude': 1.0},
            'vibrometer': {'anything': 1}, 'qos_overrides': {'/x': {'depth': 1}}}
    path = write_params(tmp_path, {'/**': {'ros__parameters': body}})
    p = load_params(path)
    assert p == MotorParams(sigma0=1000.0, max_voltage=600.0)
    assert type(p.sigma0) is float


def test_load_params_node_sections(tmp_path):
    document = {'/**': {'ros__parameters': dict(TABLE_2)},
                'piezo_sim': {'ros__parameters': {'sigma0': 500.0}}}
    path = write_params(tmp_path, document)
    assert load_params(path) == MotorParams()
    assert load_params(path, node_name='piezo_sim').sigma0 == 500.0
    assert load_params(path, node_name='/piezo_sim').sigma0 == 500.0
    single = write_params(tmp_path, {'sim': {'ros__parameters': dict(TABLE_2, sigma1=0.5)}})
    assert load_params(single).sigma1 == 0.5


def test_load_params_errors(tmp_path):
    partial = write_params(tmp_path, {'/**': {'ros__parameters': {'sigma0': 1.0}}})
    with pytest.raises(ParameterError) as info:
        load_params(partial)
    assert 'k_theta' in info.value.name
    assert load_params(partial, base=MotorParams()).sigma0 == 1.0
    typo = write_params(tmp_path, {'/**': {'ros__parameters': {**TABLE_2, 'sigma_1': 0.1}}})
    with pytest.raises(ParameterError) as info:
        load_params(typo)
    assert info.value.name == 'sigma_1'
    assert load_params(typo, strict=False) == MotorParams()
    bad = write_params(tmp_path, {'/**': {'ros__parameters': {**TABLE_2, 'sigma0': -5}}})
    with pytest.raises(ParameterError, match="'sigma0' = -5.0 is out of range"):
        load_params(bad)
    for document in ([1, 2], {'/**': {'sigma0': 1.0}}, {'a': {}, 'b': {}}):
        with pytest.raises(ParameterError):
            load_params(write_params(tmp_path, document))
    with pytest.raises(ParameterError, match='cannot read'):
        load_params(tmp_path / 'missing.yaml')


def test_load_params_types_floats_as_the_ros_parser_does(tmp_path):
    # YAML 1.1 (PyYAML) reads 1e3 and 3e-6 as strings; rcl_yaml_param_parser reads every
    # plain scalar that strtod takes as a double, and ros2 run accepts such a file
    lines = [f'    {k}: {v!r}' for k, v in TABLE_2.items()
             if k not in ('sigma0', 'c_theta', 'k_theta')]
    text = ('/**:\n  ros__parameters:\n' + '\n'.join(lines)
            + '\n    sigma0: 1e3\n    c_theta: 2.3e-5\n    k_theta: 3.427E2\n')
    path = tmp_path / 'floats.yaml'
    path.write_text(text)
    p = load_params(path)
    assert (p.sigma0, p.c_theta, p.k_theta) == (1000.0, 2.3e-5, 342.7)
    # quoted, it is a string there too
    path.write_text(text.replace('sigma0: 1e3', 'sigma0: "1e3"'))
    with pytest.raises(ParameterError, match="'sigma0' = '1e3' has the wrong type str"):
        load_params(path)
    path.write_text(text.replace('sigma0: 1e3', 'sigma0: .inf'))
    with pytest.raises(ParameterError, match="'sigma0' = inf"):
        load_params(path)


def test_load_params_file_that_is_not_text(tmp_path):
    path = tmp_path / 'binary.yaml'
    path.write_bytes(b'\xff\xfe\x00')
    with pytest.raises(ParameterError, match='cannot read parameters file'):
        load_params(path)


def test_node_section_falls_back_to_the_only_section(tmp_path):
    single = write_params(tmp_path, {'sim': {'ros__parameters': dict(TABLE_2, sigma1=0.5)}})
    assert load_params(single, node_name='sim_node').sigma1 == 0.5


def test_derived_quantities_of_table_2():
    q = derived_quantities(MotorParams())
    assert q.natural_angular_frequency == pytest.approx(math.sqrt(342.7 / 2.5e-9), rel=1e-15)
    assert q.natural_frequency == pytest.approx(58926.03, rel=1e-6)
    assert q.damping_ratio == pytest.approx(2.3e-5 / (2 * math.sqrt(342.7 * 2.5e-9)),
                                            rel=1e-15)
    assert q.quality_factor == pytest.approx(40.24, rel=1e-3)
    assert q.angle_per_volt == pytest.approx(3.72e-4 / 342.7, rel=1e-15)
    # the paper's quasi-static stator angle at 480 V: 0.0299 degrees
    assert math.degrees(q.angle_per_volt * 480.0) == pytest.approx(0.0299, rel=0.01)
    assert q.max_static_angle == pytest.approx(q.angle_per_volt * 640.0, rel=1e-15)
    assert q.g_zero == pytest.approx(1e-6, rel=1e-12)
    assert q.g_inf == pytest.approx(2.2e-4 / 260.0, rel=1e-15)
    assert q.reduced_inertia == pytest.approx(2.5e-9 * 5.3e-9 / 7.8e-9, rel=1e-12)
    assert q.ring_down_time == pytest.approx(2 * q.quality_factor / q.natural_angular_frequency)
    assert derived_quantities(MotorParams(c_theta=0.0)).quality_factor == math.inf


def test_load_params_takes_the_keys_it_is_told_are_another_nodes(tmp_path):
    path = write_params(tmp_path, {'/**': {'ros__parameters': {'sigma0': 300.0,
                                                               'tolerance': 1e-5}}})
    with pytest.raises(ParameterError, match="unknown key.*'tolerance'"):
        load_params(path, base=MotorParams())
    assert load_params(path, base=MotorParams(),
                       also_known={'tolerance'}) == MotorParams(sigma0=300.0)
    typo = write_params(tmp_path, {'/**': {'ros__parameters': {'sigma0': 300.0,
                                                               'tolerence': 1e-5}}})
    with pytest.raises(ParameterError, match="'tolerence': did you mean 'tolerance'") as info:
        load_params(typo, base=MotorParams(), also_known={'tolerance'})
    assert info.value.name == 'tolerence'
