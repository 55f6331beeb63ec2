"""The ``simulate`` command: arguments, JSON summary, CSV output and bad input (exit 2)."""

import csv
import json
import math
from pathlib import Path
import subprocess
import sys

import numpy as np
from numpy.testing import assert_allclose
from piezo_motor_ros import experiments, paper
from piezo_motor_ros.drive import DriveCommand
from piezo_motor_ros.params import MotorParams
from piezo_motor_ros.simulate import _sample_times, main, MAX_OUTPUT_ROWS, NODE_MODEL_OPTIONS
import pytest

JSON_KEYS = {'final_angle_rad', 'final_angle_deg', 'mean_velocity_rad_s', 'stator_peak_rad',
             'regime', 'sim_time_s', 'wall_time_s', 'real_time_factor'}
CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'motor.yaml'
#: An int too large for a float (``float()`` of it raises OverflowError).
HUGE = '1' + '0' * 400
CSV_COLUMNS = ['t_s', 'voltage_V', 'stator_angle_rad', 'rotor_angle_rad',
               'rotor_velocity_rad_s', 'friction_torque_Nm']


def run_json(capsys, *argv):
    assert main(list(argv) + ['--json']) == 0
    return json.loads(capsys.readouterr().out)


def test_json_summary_of_fig11_case(capsys):
    out = run_json(capsys, '--amplitude', '480', '--frequency', '200', '--cycles', '5')
    assert JSON_KEYS <= set(out)
    assert out['sim_time_s'] == pytest.approx(0.025)
    assert_allclose(out['final_angle_deg'], paper.FIG11_SIMULATION_DEG[200.0], rtol=0.02)
    assert_allclose(out['final_angle_rad'], math.radians(out['final_angle_deg']), rtol=1e-12)
    # the stator peak is the quasi-static twist at 480 V
    assert_allclose(out['stator_peak_rad'], 480 * 3.72e-4 / 342.7, rtol=0.01)
    assert out['regime'] == 'stick-slip'
    assert out['real_time_factor'] > 0


def test_same_result_as_the_library(capsys):
    out = run_json(capsys, '--amplitude', '320', '--frequency', '100', '--duration', '0.05',
                   '--load-torque', '5e-6')
    lib = experiments.run(DriveCommand(320.0, 100.0), 0.05, [0.05], load_torque=5e-6)
    assert_allclose(out['final_angle_rad'], lib.final_angle, rtol=1e-3)


def test_duration_beyond_the_burst_holds_still(capsys):
    # a 2-cycle burst, then 0 V: once the last fall has rung down the rotor only creeps by
    # the bristle relaxing (a fraction of g = 1e-6 rad)
    at_50ms = run_json(capsys, '--amplitude', '480', '--frequency', '100', '--cycles', '2',
                       '--duration', '0.05')
    at_60ms = run_json(capsys, '--amplitude', '480', '--frequency', '100', '--cycles', '2',
                       '--duration', '0.06')
    assert at_60ms['sim_time_s'] == pytest.approx(0.06)
    assert_allclose(at_60ms['final_angle_rad'], at_50ms['final_angle_rad'], rtol=0, atol=1e-7)
    assert abs(at_60ms['mean_velocity_rad_s']) < 1e-5


def test_param_override_and_reference_integrator(capsys):
    fast = run_json(capsys, '--amplitude', '480', '--frequency', '1000', '--cycles', '2',
                    '--param', 'sigma1_velocity_dependent=true', '--param', 't_coulomb=2.0e-4')
    ref = run_json(capsys, '--amplitude', '480', '--frequency', '1000', '--cycles', '2',
                   '--param', 'sigma1_velocity_dependent=true', '--param', 't_coulomb=2.0e-4',
                   '--integrator', 'reference')
    # This case is sensitive to every step error (README "Known limits"): fixed steps of 2e-8,
    # 1e-8 and 5e-9 s end -0.40 %, +0.38 % and -0.002 % off, and the end of the same run
    # sampled on eight other grids spreads over -0.33..+0.36 % (over -0.59..+0.58 % before the
    # Stribeck bound, and -1.41..+0.56 % with its first version); on this command's grid it is
    # -0.76 % off (the 0.5 % this test asked before held by the luck of the grid: -0.09 %).
    assert_allclose(fast['final_angle_rad'], ref['final_angle_rad'], rtol=0.01)
    # the overrides reached the reference, and it is the reference that ran: the library's
    # reference on the same parameters and grid gives the same number, its fast integrator not
    params = MotorParams(sigma1_velocity_dependent=True, t_coulomb=2.0e-4)
    command = DriveCommand(480.0, 1000.0, 0.0, 1, 2)
    times = _sample_times(0.002, command)
    lib_ref = experiments.run(command, 0.002, times, params, 'reference')
    lib_fast = experiments.run(command, 0.002, times, params, 'fast')
    assert ref['final_angle_rad'] == lib_ref.final_angle
    assert fast['final_angle_rad'] == lib_fast.final_angle
    assert abs(lib_fast.final_angle - lib_ref.final_angle) > 1e-3 * abs(lib_ref.final_angle)


def read_csv(path):
    with open(path) as f:
        rows = list(csv.reader(f))
    assert rows[0] == CSV_COLUMNS
    return np.array([[float(v) for v in r] for r in rows[1:]])


def test_csv_output(tmp_path, capsys):
    path = tmp_path / 'run.csv'
    assert main(['--amplitude', '480', '--frequency', '500', '--cycles', '3', '--output',
                 str(path)]) == 0
    assert 'written to' in capsys.readouterr().out
    data = read_csv(path)
    t, voltage, stator, rotor, velocity, friction = data.T
    assert 1000 < len(data) <= 20001 + 4
    assert t[0] == 0.0 and t[-1] == pytest.approx(0.006)
    assert np.all(np.diff(t) > 0)
    assert voltage.max() == pytest.approx(480.0, rel=1e-3)
    # every column is the library's run of the same drive at the same samples (12 digits)
    command = DriveCommand(480.0, 500.0, 0.0, 1, 3)
    lib = experiments.run(command, 0.006, _sample_times(0.006, command))
    assert_allclose(t, lib.t, rtol=1e-11)
    for column, name in zip(data.T[1:], ('voltage', 'theta_stator', 'theta_rotor',
                                         'omega_rotor', 'friction_torque')):
        assert_allclose(column, getattr(lib, name), rtol=1e-10, atol=0, err_msg=name)
    # and physics that does not need the library: at each voltage peak (the end of a 2 ms
    # rise, slow against the 17 us stator period) the stator sits at its quasi-static twist
    peaks = voltage > 479.9
    assert np.count_nonzero(peaks) >= 3
    assert_allclose(stator[peaks], 3.72e-4 * voltage[peaks] / 342.7, rtol=1e-3)
    # in gross slip (relative velocity 25x the Stribeck velocity) the friction on the rotor
    # opposes the sliding, at the Coulomb level T_c = 2.2e-4 N·m
    relative = velocity - np.gradient(stator, t)
    slip = np.abs(relative) > 5.0
    assert np.count_nonzero(slip) > 1000
    assert np.all(friction[slip] * relative[slip] < 0)
    assert_allclose(np.median(np.abs(friction[slip])), 2.2e-4, rtol=0.01)
    # the rotor angle integrates the rotor velocity (trapezoid over the samples)
    travelled = np.sum(0.5 * (velocity[1:] + velocity[:-1]) * np.diff(t))
    assert_allclose(travelled, rotor[-1] - rotor[0], rtol=0.01)


def test_json_mean_velocity_and_real_time_factor_are_what_they_say(tmp_path, capsys):
    path = tmp_path / 'run.csv'
    out = run_json(capsys, '--amplitude', '480', '--frequency', '100', '--duration', '0.05',
                   '--output', str(path))
    t, _, _, rotor, _, _ = read_csv(path).T
    assert out['final_angle_rad'] == pytest.approx(rotor[-1], rel=1e-11)
    # mean velocity over the last half of the window: angle difference over its duration
    half = t >= 0.5 * out['sim_time_s']
    expected = (rotor[half][-1] - rotor[half][0]) / (t[half][-1] - t[half][0])
    assert expected > 0.01
    assert out['mean_velocity_rad_s'] == pytest.approx(expected, rel=1e-9)
    assert out['real_time_factor'] == pytest.approx(out['sim_time_s'] / out['wall_time_s'],
                                                    rel=1e-12)


@pytest.mark.parametrize('text, value', [('true', True), ('TRUE', True), ('1', True),
                                         ('false', False), ('0', False)])
def test_boolean_param_override(text, value, capsys):
    # at 2 kHz the velocity-dependent sigma1 changes the 4-cycle advance by 11 %
    args = ('--amplitude', '480', '--frequency', '2000', '--cycles', '4')
    out = run_json(capsys, *args, '--param', f'sigma1_velocity_dependent={text}')
    default = run_json(capsys, *args)
    command = DriveCommand(480.0, 2000.0, 0.0, 1, 4)
    lib = experiments.run(command, 0.002, _sample_times(0.002, command),
                          MotorParams(sigma1_velocity_dependent=value))
    assert out['final_angle_rad'] == lib.final_angle
    assert (out['final_angle_rad'] != default['final_angle_rad']) == value


@pytest.mark.parametrize('argv, names', [
    (['--amplitude', '700', '--frequency', '100', '--cycles', '1'], ['amplitude', '640']),
    (['--amplitude', '480', '--frequency', '-5', '--cycles', '1'], ['frequency']),
    (['--amplitude', '480', '--frequency', '100', '--duty', '1.5', '--cycles', '1'],
     ['duty', '1']),
    (['--amplitude', '480', '--frequency', '100', '--direction', '0', '--cycles', '1'],
     ['direction']),
    (['--amplitude', '480', '--frequency', '100'], ['--duration', '--cycles']),
    (['--amplitude', '480', '--frequency', '0', '--cycles', '3'], ['--cycles', '--duration']),
    (['--amplitude', '480', '--frequency', '100', '--duration', '-1'], ['--duration']),
    (['--amplitude', '480', '--frequency', '100', '--cycles', '1', '--param', 'sigma0=-1'],
     ['sigma0', '-1']),
    (['--amplitude', '480', '--frequency', '100', '--cycles', '1', '--param', 'bogus=1'],
     ['bogus']),
    (['--amplitude', '480', '--frequency', '100', '--cycles', '1', '--load-torque', 'nan'],
     ['--load-torque']),
    (['--amplitude', '480', '--frequency', '100', '--cycles', '1', '--load-torque', '1e300'],
     ['--load-torque', '1e+300', '<= 1 N·m']),
    (['--amplitude', '480', '--frequency', '100', '--cycles', '1', '--params-file',
      '/nonexistent.yaml'], ['nonexistent']),
    (['--amplitude', '480', '--frequency', '0', '--cycles', '3', '--duration', '0.01'],
     ['--cycles', '--frequency']),
    (['--amplitude', '480', '--frequency', '100', '--cycles', '1', '--output',
      '/nonexistent/dir/run.csv'], ['--output', '/nonexistent/dir/run.csv', 'cannot write']),
    (['--amplitude', '480', '--frequency', '100', '--cycles', HUGE],
     ["'cycles'", '1.000000e+400', '<= 2147483647']),
    (['--amplitude', '480', '--frequency', '100', '--duration', '0.01', '--direction', HUGE],
     ["'direction'", '1.000000e+400', '+1 or -1']),
    (['--amplitude', '480', '--frequency', '100', '--cycles', '1', '--param',
      f'sigma0={HUGE}'], ["'sigma0'", 'inf', '<= 1e+08']),
])
def test_bad_arguments_exit_2_naming_them(argv, names, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    for name in names:
        assert name in err, err


@pytest.mark.parametrize('param', ['sigma1=100', 'i_rotor=1e-12', 'viscous=1e3'])
def test_params_the_fast_integrator_refuses_exit_2_before_the_run(param, capsys):
    # valid model parameters, but a damper time below what the fast core steps
    with pytest.raises(SystemExit) as exc:
        main(['--amplitude', '480', '--frequency', '100', '--cycles', '1', '--param', param])
    assert exc.value.code == 2
    captured = capsys.readouterr()
    assert captured.err.startswith('simulate: error: parameters i_stator, i_rotor, sigma1, '
                                   'viscous = ')
    assert 'damper time' in captured.err and 'reference integrator' in captured.err
    assert '%' not in captured.err and captured.out == ''


def test_unwritable_output_fails_before_the_run(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(['--amplitude', '480', '--frequency', '100', '--cycles', '1', '--output',
              str(tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f'--output {tmp_path}: cannot write' in err
    # refused before simulating: no progress line, no summary
    assert '%' not in err and capsys.readouterr().out == ''
    # the check leaves no file behind
    target = tmp_path / 'new.csv'
    run_json(capsys, '--amplitude', '480', '--frequency', '100', '--cycles', '1', '--output',
             str(target))
    assert target.stat().st_size > 0


def test_params_file_node_section_applies_as_for_sim_node(tmp_path, capsys):
    config = Path(__file__).resolve().parents[1] / 'config' / 'motor.yaml'
    path = tmp_path / 'params.yaml'
    path.write_text(config.read_text()
                    + '\nsim_node:\n  ros__parameters:\n    k_theta: 1000.0\n')
    args = ('--amplitude', '480', '--frequency', '200', '--cycles', '2')
    from_file = run_json(capsys, *args, '--params-file', str(path))
    from_flag = run_json(capsys, *args, '--param', 'k_theta=1000')
    default = run_json(capsys, *args)
    assert from_file['final_angle_rad'] == from_flag['final_angle_rad']
    assert from_file['final_angle_rad'] != default['final_angle_rad']


def params_file(tmp_path, **changes):
    """Write config/motor.yaml with some keys of its /** section changed."""
    text = CONFIG.read_text()
    for key, value in changes.items():
        lines = [line for line in text.splitlines() if line.split(':')[0].strip() == key]
        assert len(lines) == 1, key
        indent = lines[0][:len(lines[0]) - len(lines[0].lstrip())]
        text = text.replace(lines[0], f'{indent}{key}: {value}')
    path = tmp_path / 'params.yaml'
    path.write_text(text)
    return str(path)


def test_params_file_node_keys_shape_the_model_as_in_sim_node(tmp_path, capsys):
    # a DC move to 480 V at the file's 100 V/s reaches 5 V in 50 ms, not 480 V (1e4 V/s)
    dc = ('--amplitude', '480', '--frequency', '0', '--duration', '0.05')
    slow = run_json(capsys, *dc, '--params-file', params_file(tmp_path, dc_slew_rate=100.0))
    assert_allclose(slow['stator_peak_rad'], 3.72e-4 * 5.0 / 342.7, rtol=1e-3)
    assert run_json(capsys, *dc)['stator_peak_rad'] > 50 * slow['stator_peak_rad']
    # the file's frequency limit: sim_node would refuse a 1 kHz drive with max_frequency 50
    with pytest.raises(SystemExit) as exc:
        main(['--amplitude', '480', '--frequency', '1000', '--cycles', '1', '--params-file',
              params_file(tmp_path, max_frequency=50.0)])
    assert exc.value.code == 2
    assert "'frequency' = 1000.0" in capsys.readouterr().err
    # the start-up load, which --load-torque overrides; and the integrator's step bounds
    burst = ('--amplitude', '480', '--frequency', '200', '--cycles', '2')
    path = params_file(tmp_path, load_torque=5e-5, max_step=1.0e-6, torque_step=1.0)
    from_file = run_json(capsys, *burst, '--params-file', path)
    command = DriveCommand(480.0, 200.0, 0.0, 1, 2)
    lib = experiments.run(command, 0.01, _sample_times(0.01, command), load_torque=5e-5,
                          model_options={'max_step': 1e-6, 'torque_step': 1.0})
    assert from_file['final_angle_rad'] == lib.final_angle
    assert from_file['steps'] == lib.stats['steps']
    overridden = run_json(capsys, *burst, '--params-file', path, '--load-torque', '0')
    lib = experiments.run(command, 0.01, _sample_times(0.01, command),
                          model_options={'max_step': 1e-6, 'torque_step': 1.0})
    assert overridden['final_angle_rad'] == lib.final_angle > from_file['final_angle_rad']


@pytest.mark.parametrize('key, value, words', [
    ('dc_slew_rate', '0.0', ["'dc_slew_rate' = 0.0", '> 0 and <= 1e+09 V/s']),
    ('max_frequency', HUGE, ["'max_frequency' = 1.000000e+400", '<= 100000 Hz']),
    ('max_step', 'true', ["'integrator.max_step' = True", 'wrong type bool']),
    ('torque_step', '"1e-4"', ["'integrator.torque_step' = '1e-4'", 'wrong type str']),
    ('load_torque', '2.0', ["'load_torque' = 2.0", '>= -1 and <= 1 N·m']),
    ('sigma0', HUGE, ["'sigma0' = 1.000000e+400", 'out of range', '<= 1e+08 N·m/rad']),
])
def test_params_file_bad_values_exit_2_naming_them(key, value, words, tmp_path, capsys):
    path = params_file(tmp_path, **{key: value})
    with pytest.raises(SystemExit) as exc:
        main(['--amplitude', '480', '--frequency', '100', '--cycles', '1', '--params-file',
              path])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith('simulate: error: ') and 'Traceback' not in err
    for word in words:
        assert word in err, err


def test_node_model_options_default_to_the_model_s_own_values():
    # the node's default is the model's own, so a file without the key changes nothing
    from piezo_motor_ros.model import MotorModel
    from piezo_motor_ros.node_params import NODE_PARAMETERS
    model = MotorModel()
    for key, keyword in NODE_MODEL_OPTIONS.items():
        node = NODE_PARAMETERS[key]
        attribute = {'slew_rate': 'drive.slew_rate', 'max_frequency': 'drive.max_frequency',
                     None: 'load_torque'}.get(keyword, keyword)
        current = model
        for part in attribute.split('.'):
            current = getattr(current, part)
        assert current == node.default, key


def test_sample_times_of_a_very_long_run_skip_the_period_starts():
    command = DriveCommand(480.0, 20000.0, 0.0, 1, 0)
    times = _sample_times(1e6, command)
    assert times.size == MAX_OUTPUT_ROWS and times[-1] == 1e6
    short = _sample_times(0.01, command)
    # every period start (k * 50 us) is a point of the 0.5 us grid: none is added twice
    assert short.size == MAX_OUTPUT_ROWS
    starts = np.arange(200) / 20000.0
    gaps = np.abs(short[np.searchsorted(short, starts - 1e-15)] - starts)
    assert np.all(gaps <= 1e-15)


@pytest.mark.parametrize('frequency, cycles', [(200.0, 5), (500.0, 3), (1000.0, 7),
                                               (3000.0, 11)])
def test_sample_times_hold_each_period_start_once(frequency, cycles):
    # 5 cycles at 200 Hz: the grid's 0.015 s and the period start 3/200 differ by 1.7e-18 s
    command = DriveCommand(480.0, frequency, 0.0, 1, cycles)
    duration = cycles / frequency
    times = _sample_times(duration, command)
    assert times[0] == 0.0 and times[-1] == duration
    assert np.min(np.diff(times)) > 1e-6 * duration / MAX_OUTPUT_ROWS
    starts = np.arange(cycles) / frequency
    assert np.all(np.isin(starts, times))
    # as the CSV writes them (12 significant digits), no two times are the same
    assert len({f'{t:.12g}' for t in times}) == times.size


def test_a_dc_hold_says_that_duty_and_direction_have_no_effect(capsys):
    assert main(['--amplitude', '300', '--frequency', '0', '--duty', '0.25', '--direction',
                 '-1', '--duration', '0.04', '--json']) == 0
    out, err = capsys.readouterr()
    assert ('simulate: note: --duty 0.25, --direction -1: no effect at --frequency 0' in err)
    # the ramp (1e4 V/s) is over after 30 ms: the stator holds delta V / k_theta, forward
    assert json.loads(out)['stator_peak_rad'] == pytest.approx(3.72e-4 * 300 / 342.7, rel=0.02)
    main(['--amplitude', '300', '--frequency', '0', '--duration', '0.002', '--json'])
    assert 'note' not in capsys.readouterr().err


def test_runs_as_a_module():
    res = subprocess.run([sys.executable, '-m', 'piezo_motor_ros.simulate', '--amplitude',
                          '480', '--frequency', '200', '--cycles', '1', '--json'],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)['final_angle_rad'] > 0


def test_reference_runs_report_progress_in_small_chunks():
    # at ~0.005x real time, one 0.02 s chunk of the reference is seconds without a word
    calls = []
    experiments.run(DriveCommand(480.0, 1000.0, 0.0, 1, 0), 0.003, integrator='reference',
                    progress=calls.append)
    assert_allclose(calls, [1 / 3, 2 / 3, 1.0], rtol=1e-12)


SHARED = """/**:
  ros__parameters:
    sigma0: 300.0
    publish_rate: 200.0
    tolerance: 1.0e-5
    status_rate: 5.0
controller_node:
  ros__parameters:
    settle_time: 0.2
"""


def test_a_params_file_shared_with_the_controller_reads_as_sim_node_reads_it(tmp_path, capsys):
    # controller_node's keys in /** and model keys left out (defaults) used to exit 2; the
    # file now gives what sim_node would run: Table 2 with sigma0 = 300
    path = tmp_path / 'shared.yaml'
    path.write_text(SHARED)
    args = ('--amplitude', '480', '--frequency', '200', '--cycles', '2')
    from_file = run_json(capsys, *args, '--params-file', str(path))
    from_flag = run_json(capsys, *args, '--param', 'sigma0=300')
    assert from_file['final_angle_rad'] == from_flag['final_angle_rad']
    path.write_text(SHARED.replace('tolerance:', 'tolerence:'))
    with pytest.raises(SystemExit) as exc:
        main(list(args) + ['--params-file', str(path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "'tolerence'" in err and "did you mean 'tolerance'?" in err
