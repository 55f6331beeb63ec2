"""
Benchmark of the fast integrator against the reference, measured in the same run.

    python benchmarks/bench_integrator.py [--repeat 5] [--ref-repeat 3] [--sweep]

For each case (issue 3; "sigma1(v)" rows use the velocity-dependent sigma1): simulated time,
wall time and real-time factor of the fast integrator
(best of ``--repeat`` runs), its error in the final rotor angle against the reference (scipy
LSODA, rtol 1e-10), the reference's own real-time factor (best of ``--ref-repeat`` runs: a
single run, caught by a slow moment of the machine, would flatter the ratio), and the speed
ratio of the two best wall times. Targets: real-time
factor >= 10 from 100 Hz to 1 kHz and >= 1 at 10 kHz, every error <= 0.5 %, >= 300x the
reference. Not a test: the numbers depend on the machine and its load. ``--sweep`` adds the
error of the high-preload case against the fast integrator's ``torque_step`` control, the
fast integrator's real-time factor from 100 Hz to 1 kHz at 480 Vpp (no reference there), and the
"ceiling": the constant-sigma1 cases rerun with the loosest step controls, which bounds what
tuning the controls can reach, and the "spread": the errors of the same cases with
``bristle_step`` 10 % off its default either way, because the error of a 100-cycle run is not
smooth in the step controls (a changed step pattern moves it by up to a few tenths of a percent).
"""

import argparse
import os
import platform
import time

# One BLAS thread: scipy's reference gains nothing from more with 5 states, and idle BLAS
# worker threads spinning on the second core would slow the fast runs measured after it.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import numpy as np  # noqa: E402 (after the BLAS thread setting, which numpy reads on import)
from piezo_motor_ros import fast, paper, reference  # noqa: E402
from piezo_motor_ros.drive import Drive, DriveCommand  # noqa: E402
from piezo_motor_ros.integration import COL_THETA_S  # noqa: E402
from piezo_motor_ros.params import MotorParams  # noqa: E402

BASE = MotorParams()
PRELOAD = BASE.replace(t_static=BASE.t_static * paper.HIGH_PRELOAD_FRICTION_FACTOR,
                       t_coulomb=BASE.t_coulomb * paper.HIGH_PRELOAD_FRICTION_FACTOR)

# (label, params, amplitude V, frequency Hz, cycles, real-time-factor target)
CASES = [
    ('480 V, 100 Hz', BASE, 480.0, 100.0, 10, 10.0),
    ('480 V, 1 kHz', BASE, 480.0, 1000.0, 20, 10.0),
    ('640 V, 4 kHz', BASE, 640.0, 4000.0, 100, None),
    ('640 V, 10 kHz', BASE, 640.0, 10000.0, 100, 1.0),
    ('640 V, 8 kHz, friction x36', PRELOAD, 640.0, 8000.0, 100, None),
    ('  same, sigma1(v)', PRELOAD.replace(sigma1_velocity_dependent=True),
     640.0, 8000.0, 100, None),
    ('640 V, 4 kHz, sigma1(v)', BASE.replace(sigma1_velocity_dependent=True),
     640.0, 4000.0, 100, None),
    ('640 V, 10 kHz, sigma1(v)', BASE.replace(sigma1_velocity_dependent=True),
     640.0, 10000.0, 100, None),
]


def machine():
    cpu = platform.processor() or platform.machine()
    try:
        with open('/proc/cpuinfo') as f:
            for line in f:
                if line.startswith('model name'):
                    cpu = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    return f'{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}'


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--repeat', type=int, default=5, help='fast runs per case (best kept)')
    parser.add_argument('--ref-repeat', type=int, default=3,
                        help='reference runs per case (best kept)')
    parser.add_argument('--sweep', action='store_true',
                        help='also sweep torque_step on the high-preload case')
    args = parser.parse_args()
    print(f'machine: {machine()}')
    print(f'fast integrator: max_step {fast.DEFAULT_MAX_STEP:g} s, eta {fast.DEFAULT_ETA:g}, '
          f'bristle_step {fast.DEFAULT_BRISTLE_STEP:g} s, stick_step '
          f'{fast.DEFAULT_STICK_STEP:g} s, torque_step {fast.DEFAULT_TORQUE_STEP:g} N·m; '
          'reference: LSODA rtol 1e-10\n')
    header = (f'{"case":34s} {"sim s":>8s} {"fast wall s":>11s} {"RTF":>7s} {"target":>7s} '
              f'{"error %":>9s} {"ref RTF":>8s} {"ratio":>7s}')
    print(header)
    print('-' * len(header))
    worst = 0.0
    references = {}
    for label, params, amplitude, frequency, cycles, target in CASES:
        drive = Drive()
        drive.set_command(DriveCommand(amplitude, frequency, 0.0, 1, cycles))
        segments = drive.segments_until(cycles / frequency)
        t_end = segments[-1, 1]
        ref_walls = []
        for _ in range(max(1, args.ref_repeat)):
            start = time.perf_counter()
            ref = reference.integrate(params, np.zeros(5), segments, [t_end])
            ref_walls.append(time.perf_counter() - start)
        ref_wall = min(ref_walls)
        walls = []
        for _ in range(args.repeat):
            start = time.perf_counter()
            res = fast.integrate(params, np.zeros(5), segments, [t_end])
            walls.append(time.perf_counter() - start)
        wall = min(walls)
        a_ref = ref.samples[0, COL_THETA_S]
        references[label] = (segments, a_ref)
        error = 100.0 * (res.samples[0, COL_THETA_S] - a_ref) / abs(a_ref)
        if params.sigma1_velocity_dependent is False:
            worst = max(worst, abs(error))
        rtf = t_end / wall
        print(f'{label:34s} {t_end:8.4f} {wall:11.5f} {rtf:7.2f} '
              f'{(">=%g" % target) if target else "":>7s} {error:+9.4f} {t_end / ref_wall:8.4f} '
              f'{ref_wall / wall:7.0f}')
    print(f"\nworst error of the issue's cases (constant sigma1): {worst:.3f} % "
          '(target <= 0.5 %)')
    if args.sweep:
        sweep(args.repeat)
        ceiling(args.repeat, references)
        spread(references)


#: The loosest step controls worth trying: the bristle may move a whole T_c / sigma0 per step, no
#: step is cut below 1 us for it, and the torque-change bound is off (1 N·m).
LOOSEST = {'eta': 1.0, 'bristle_step': 1e-6, 'torque_step': 1.0}


def ceiling(repeat, references):
    """
    Print what the scheme gives with its accuracy controls at their loosest.

    The cases of the main table (constant sigma1) rerun with :data:`LOOSEST` instead of the
    defaults, against the same references: steps per drive period, real-time factor and error.
    What is left is the cost of what the scheme cannot skip (landing on each reversal of the
    relative velocity, the transitions after it, and ``max_step`` elsewhere), so the real-time
    factor here bounds what tuning the controls can reach.
    """
    print('\nceiling: the same cases with the loosest step controls '
          + ', '.join(f'{k} {v:g}' for k, v in LOOSEST.items()) + f' (best of {repeat})')
    print(f'{"case":34s} {"controls":>9s} {"steps/period":>13s} {"RTF":>7s} {"error %":>9s}')
    for label, params, amplitude, frequency, cycles, target in CASES:
        if params.sigma1_velocity_dependent:
            continue
        segments, a_ref = references[label]
        t_end = segments[-1, 1]
        for name, controls in (('default', {}), ('loosest', LOOSEST)):
            walls = []
            for _ in range(repeat):
                start = time.perf_counter()
                res = fast.integrate(params, np.zeros(5), segments, [t_end], **controls)
                walls.append(time.perf_counter() - start)
            error = 100.0 * (res.samples[0, COL_THETA_S] - a_ref) / abs(a_ref)
            print(f'{label:34s} {name:>9s} {res.stats["steps"] / cycles:13.0f} '
                  f'{t_end / min(walls):7.2f} {error:+9.3f}')


#: Relative changes of ``bristle_step`` for :func:`spread`.
SPREAD_FACTORS = (0.9, 0.95, 1.0, 1.05, 1.1)


def spread(references):
    """
    Print the errors of the constant-sigma1 cases with ``bristle_step`` a little off default.

    The step pattern decides how local errors add up over 100 cycles, so a 5 % change of one
    control can move the final-angle error by tenths of a percent either way: the worst error
    over these neighbours, not the one at the default, is the accuracy to quote.
    """
    print('\nspread: error % with bristle_step x ' + ', '.join(f'{f:g}' for f in SPREAD_FACTORS)
          + f' (default {fast.DEFAULT_BRISTLE_STEP:g} s)')
    worst = 0.0
    for label, params, amplitude, frequency, cycles, target in CASES:
        if params.sigma1_velocity_dependent:
            continue
        segments, a_ref = references[label]
        t_end = segments[-1, 1]
        errors = []
        for factor in SPREAD_FACTORS:
            res = fast.integrate(params, np.zeros(5), segments, [t_end],
                                 bristle_step=factor * fast.DEFAULT_BRISTLE_STEP)
            errors.append(100.0 * (res.samples[0, COL_THETA_S] - a_ref) / abs(a_ref))
        worst = max(worst, max(abs(e) for e in errors))
        print(f'{label:34s} ' + ' '.join(f'{e:+8.3f}' for e in errors))
    print(f'worst over the spread: {worst:.3f} % (target <= 0.5 %)')


def sweep(repeat):
    """Print the high-preload case against ``torque_step``, and RTF against frequency."""
    drive = Drive()
    drive.set_command(DriveCommand(640.0, 8000.0, 0.0, 1, 100))
    segments = drive.segments_until(100 / 8000.0)
    t_end = segments[-1, 1]
    ref = reference.integrate(PRELOAD, np.zeros(5), segments, [t_end]).samples[0, COL_THETA_S]
    print('\n640 V, 8 kHz, friction x36, 100 cycles: error against torque_step '
          f'(RTF: best of {repeat})')
    print(f'{"torque_step N·m":>16s} {"error %":>9s} {"steps":>8s} {"RTF":>6s}')
    for torque_step in (1.0, 1.6e-3, 8e-4, 4e-4, 2e-4, 1e-4):
        walls = []
        for _ in range(repeat):
            start = time.perf_counter()
            res = fast.integrate(PRELOAD, np.zeros(5), segments, [t_end],
                                 torque_step=torque_step)
            walls.append(time.perf_counter() - start)
        wall = min(walls)
        error = 100.0 * (res.samples[0, COL_THETA_S] - ref) / abs(ref)
        print(f'{torque_step:16.1e} {error:+9.3f} {res.stats["steps"]:8.0f} {t_end / wall:6.2f}')
    print('\n480 V, duty 0, fast integrator only: real-time factor against frequency '
          f'(best of {repeat})')
    for frequency in (100.0, 200.0, 300.0, 500.0, 1000.0):
        cycles = max(10, int(0.02 * frequency))
        drive = Drive()
        drive.set_command(DriveCommand(480.0, frequency, 0.0, 1, cycles))
        segments = drive.segments_until(cycles / frequency)
        walls = []
        for _ in range(repeat):
            start = time.perf_counter()
            fast.integrate(BASE, np.zeros(5), segments, [segments[-1, 1]])
            walls.append(time.perf_counter() - start)
        print(f'{frequency:6.0f} Hz, {cycles:3d} cycles: RTF {segments[-1, 1] / min(walls):6.2f}')


if __name__ == '__main__':
    main()
