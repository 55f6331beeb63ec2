"""
Validation of the motor model against the paper's own simulation results (issue 3).

The runs use the fast integrator, whose agreement with the reference on these drives is
tested in test_fast.py. Where our figure and the paper's differ, the tolerance is stated here
and README ("Validation against the paper") says why.
"""

import math

import numpy as np
from numpy.testing import assert_allclose
from piezo_motor_ros import experiments, paper, regime
from piezo_motor_ros.drive import DriveCommand
from piezo_motor_ros.params import MotorParams
import pytest


def deg(rad):
    return math.degrees(rad)


@pytest.mark.parametrize('frequency', sorted(paper.FIG11_SIMULATION_DEG))
def test_fig11_five_cycle_angle_within_2_percent(frequency):
    # the angle at t = 5/f, the end of the fifth period as the fifth fall begins; ours is
    # 1.3-1.6 % above the paper's Simulink result (README: why)
    t_end = 5.0 / frequency
    run = experiments.run(DriveCommand(480.0, frequency, 0.0, 1, 5), t_end, [t_end])
    assert_allclose(deg(run.final_angle), paper.FIG11_SIMULATION_DEG[frequency], rtol=0.02)
    assert run.regime == regime.STICK_SLIP


def test_stator_quasi_static_angle_at_480v():
    # a DC hold at 480 V, reached along the default slew-rate ramp, then left to settle
    t_end = 0.1
    run = experiments.run(DriveCommand(480.0, 0.0), t_end, [t_end])
    assert_allclose(deg(run.theta_stator[-1]), 0.0299, rtol=0.01)
    # the rotor sticks and follows the slow ramp
    assert_allclose(run.theta_rotor[-1], run.theta_stator[-1], rtol=1e-3)


def test_step_grows_in_proportion_to_voltage():
    # Figs. 8-9 at 100 Hz, forward (duty 0) and backward (duty 1)
    forward = {v: experiments.measure_step(v, 100.0, 0.0).mean_step for v in (320, 480, 640)}
    backward = {v: experiments.measure_step(v, 100.0, 1.0).mean_step for v in (320, 480, 640)}
    per_volt = np.array([forward[v] / v for v in (320, 480, 640)])
    assert np.all(per_volt > 0)
    # proportional: the step per volt is the same within 10 % (it is 4.9-5.4e-8 rad/V)
    assert_allclose(per_volt, per_volt.mean(), rtol=0.10)
    assert forward[320] < forward[480] < forward[640]
    for v in (320, 480, 640):
        assert_allclose(-backward[v], forward[v], rtol=0.02)


def test_duty_cycle_dependence_fig10():
    step = {d: experiments.measure_step(480.0, 100.0, d).mean_step
            for d in (0.0, 0.01, 0.02, 0.98, 0.99, 1.0)}
    s0 = step[0.0]
    assert s0 > 0
    # 2 % and 98 %: nearly no motion
    assert abs(step[0.02]) < 0.15 * s0
    assert abs(step[0.98]) < 0.15 * s0
    # 1 % and 99 % lie between
    assert abs(step[0.02]) < step[0.01] < s0
    assert abs(step[0.98]) < -step[0.99] < s0
    # 100 % mirrors 0 %
    assert_allclose(-step[1.0], s0, rtol=0.02)


@pytest.mark.parametrize('duty', [0.0, 0.01, 0.3, 1.0])
def test_reversed_direction_is_the_mirrored_duty(duty):
    mirrored = experiments.measure_step(480.0, 100.0, duty, -1, cycles=3)
    plain = experiments.measure_step(480.0, 100.0, 1.0 - duty, 1, cycles=3)
    # the same waveform, so exactly the same motion
    np.testing.assert_array_equal(mirrored.run.theta_rotor, plain.run.theta_rotor)


def test_load_shrinks_the_step_until_the_motor_stops(capsys):
    # Fig. 14 at 480 Vpp, 100 Hz
    search = experiments.find_stall_torque(480.0, 100.0)
    stall = search.stall_torque
    with capsys.disabled():
        print(f'\n[fig14] stall torque at 480 Vpp, 100 Hz: {stall:.3e} N·m '
              f'(bracket {search.bracket[0]:.3e}..{search.bracket[1]:.3e})')
    assert 0.0 < stall < MotorParams().t_coulomb
    loads = [0.0, 0.25 * stall, 0.5 * stall, 0.75 * stall]
    steps = [experiments.measure_step(480.0, 100.0, load_torque=load).mean_step
             for load in loads]
    assert all(a > b for a, b in zip(steps, steps[1:])), steps
    assert steps[-1] > 0
    # past the stall the load wins: the rotor loses ground (lost steps)
    assert experiments.measure_step(480.0, 100.0, load_torque=1.2 * stall).mean_step < 0


def test_regime_stick_slip_at_100hz():
    m = experiments.measure_step(480.0, 100.0)
    assert m.regime == regime.STICK_SLIP
    assert m.run.stuck_fraction > 0.8


@pytest.mark.parametrize('friction_factor', [1.0, paper.HIGH_PRELOAD_FRICTION_FACTOR])
def test_regime_slip_slip_at_8khz(friction_factor):
    base = MotorParams()
    params = base.replace(t_static=base.t_static * friction_factor,
                          t_coulomb=base.t_coulomb * friction_factor)
    run = experiments.run(DriveCommand(640.0, 8000.0), 0.005, [0.005], params=params)
    assert run.regime == regime.SLIP_SLIP
    assert run.stuck_fraction < 0.1
