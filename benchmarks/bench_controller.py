"""
Figures of the step-count controller: settle time, final error, steps and overshoot per move.

    python benchmarks/bench_controller.py [--loads 0 0.5 2] [--distances 1e-4 1e-3 1e-2 0.1 1]

Each move runs the plain :class:`~piezo_motor_ros.controller.StepController` in closed loop
with :class:`~piezo_motor_ros.model.MotorModel` (fast backend, Table 2) in simulated time: the
controller sees the joint every 2 ms, like sim_node's 500 Hz joint states, and its commands
reach the model 5 ms later (half a sim_node batch); the ROS transport is left out, which is
the honest fast way to get these numbers (the node tests show that the nodes add only that
latency). Every move starts from rest at 0 rad with a fresh controller, so its step estimate
starts from the model-based guess.

Columns: distance and direction; load as a fraction of the stall torque of the coarse drive
(480 V, 1 kHz, duty 0; found by bisection with ``experiments.find_stall_torque``); simulated
time from the target to ``settled``; final error |target - rotor|; sawtooth cycles commanded
and the ideal count ``distance / mean step`` (the mean step of the coarse drive in that
direction under that load, ``experiments.measure_step``); bursts; overshoot, the farthest the
rotor went past the target in the direction of the move (sampled at 50 kHz, so the swing
inside a sawtooth cycle counts); and the CPU time of the simulation.
"""

import argparse
import time

import numpy as np
from piezo_motor_ros import controller as ctl
from piezo_motor_ros.experiments import find_stall_torque, measure_step
from piezo_motor_ros.model import MotorModel

SAMPLE = 0.002
LATENCY = 0.005
OVERSAMPLE = 100


def run_move(table, config, distance, load):
    """Run one move from rest; return the figures as a dict."""
    controller = ctl.StepController(config, table)
    model = MotorModel()
    model.load_torque = load
    model.advance(0.01)
    start = float(model.state[2])
    target = start + distance
    controller.set_target(target)
    cpu = time.process_time()
    horizon = 5.0 + 20.0 * abs(distance) / 1e-1
    result = ctl.run_closed_loop(controller, model, horizon, SAMPLE, LATENCY,
                                 stop_when=lambda c: c.state in (ctl.SETTLED, ctl.STALLED,
                                                                 ctl.ERROR),
                                 oversample=OVERSAMPLE)
    cpu = time.process_time() - cpu
    status = controller.status()
    direction = 1.0 if distance > 0 else -1.0
    past = direction * (result.fine_position - target)
    return {'state': status.state, 'time': status.elapsed,
            'error': abs(target - float(model.state[2])), 'steps': status.steps_commanded,
            'bursts': status.bursts, 'overshoot': max(0.0, float(np.max(past))), 'cpu': cpu}


def main():
    """Print the table of figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--loads', type=float, nargs='+', default=[0.0, 0.5, 2.0],
                        help='loads as fractions of the stall torque (default: 0 0.5 2; above '
                             '1 the moves that need forward steps stall: the time column is '
                             'then the time to report stalled with the drive stopped)')
    parser.add_argument('--distances', type=float, nargs='+',
                        default=[1e-4, 1e-3, 1e-2, 1e-1, 1.0],
                        help='move distances [rad], each run both ways')
    args = parser.parse_args()

    config = ctl.ControllerConfig(soft_limit_lower=-10.0, soft_limit_upper=10.0)
    table = ctl.StepTable.from_model(frequency=config.coarse_frequency, duty=config.coarse_duty)
    stall = find_stall_torque(config.coarse_amplitude, config.coarse_frequency,
                              tolerance=1e-7).stall_torque
    print(f'coarse drive {config.coarse_amplitude:g} V, {config.coarse_frequency:g} Hz, duty '
          f'{config.coarse_duty:g}; tolerance {config.tolerance:g} rad; stall torque '
          f'{stall:.4g} N·m; samples every {SAMPLE * 1e3:g} ms, command latency '
          f'{LATENCY * 1e3:g} ms; simulated time\n')
    header = ('| move [rad] | load | state | time to settle [s] | final error [rad] | '
              'steps / ideal | bursts | overshoot [rad] | CPU [s] |')
    print(header)
    print('|---:|---:|---|---:|---:|---:|---:|---:|---:|')
    for fraction in args.loads:
        load = fraction * stall
        steps = {d: d * measure_step(config.coarse_amplitude, config.coarse_frequency,
                                     config.coarse_duty, d, cycles=20,
                                     load_torque=load).mean_step for d in (1, -1)}
        for distance in args.distances:
            for sign in (1, -1):
                d = sign * distance
                r = run_move(table, config, d, load)
                # no ideal count when the coarse drive cannot move that way at all
                ideal = f'{distance / steps[sign]:.1f}' if steps[sign] > 0 else 'n/a'
                print(f'| {d:+.0e} | {fraction:g} T_stall | {r["state"]} | {r["time"]:.3f} | '
                      f'{r["error"]:.1e} | {r["steps"]} / {ideal} | {r["bursts"]} | '
                      f'{r["overshoot"]:.2e} | {r["cpu"]:.2f} |', flush=True)
        print(f'\nmean step at {fraction:g} T_stall: forward {steps[1]:.4e} rad, backward '
              f'{steps[-1]:.4e} rad per cycle\n')


if __name__ == '__main__':
    main()
