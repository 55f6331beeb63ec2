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
from piezo_motor_ros.simulate import _sample_times, main, MAX_OUTPUT_ROWS
import pytest

JSON_KEYS = {'final_angle_rad', 'final_angle_deg', 'mean_velocity_rad_s', 'stator_peak_rad',
             'regime', 'sim_time_s', 'wall_time_s', 'real_time_factor'}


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
    assert_allclose(fast['final_angle_rad'], ref['final_angle_rad'], rtol=0.005)


def test_csv_output(tmp_path, capsys):
    path = tmp_path / 'run.csv'
    assert main(['--amplitude', '480', '--frequency', '500', '--cycles', '3', '--output',
                 str(path)]) == 0
    with open(path) as f:
        rows = list(csv.reader(f))
    assert rows[0] == ['t_s', 'voltage_V', 'stator_angle_rad', 'rotor_angle_rad',
                       'rotor_velocity_rad_s', 'friction_torque_Nm']
    data = [[float(v) for v in r] for r in rows[1:]]
    assert 1000 < len(data) <= 20001 + 4
    assert data[0][0] == 0.0 and data[-1][0] == pytest.approx(0.006)
    assert all(b[0] > a[0] for a, b in zip(data, data[1:]))
    assert max(r[1] for r in data) == pytest.approx(480.0, rel=1e-3)
    assert 'written to' in capsys.readouterr().out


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
])
def test_bad_arguments_exit_2_naming_them(argv, names, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    for name in names:
        assert name in err, err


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


def test_sample_times_of_a_very_long_run_skip_the_period_starts():
    command = DriveCommand(480.0, 20000.0, 0.0, 1, 0)
    times = _sample_times(1e6, command)
    assert times.size == MAX_OUTPUT_ROWS and times[-1] == 1e6
    short = _sample_times(0.01, command)
    assert MAX_OUTPUT_ROWS < short.size <= MAX_OUTPUT_ROWS + 200
    starts = np.arange(200) / 20000.0
    gaps = np.abs(short[np.searchsorted(short, starts - 1e-15)] - starts)
    assert np.all(gaps <= 1e-15)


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
