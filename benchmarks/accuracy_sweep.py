"""
Accuracy of the fast integrator on random parameter sets around Table 2, against the reference.

    python benchmarks/accuracy_sweep.py [--cases 140] [--first-seed 0] [--cache refs.json]
                                        [--ring-step 3e-7] [--quiet]

Each case draws, from its own seed, model parameters around Table 2 (k_theta x0.5-2, i_rotor
x0.3-3, t_coulomb x0.3-5, t_static / t_coulomb 1-3, stribeck_velocity 0.05-2 rad/s, sigma0 and
sigma1 x0.3-3, viscous 0 or 1e-6-1e-4 N·m·s/rad, all log-uniform), a drive (100-640 Vpp,
50 Hz-5 kHz log-uniform, duty 0, 0.3, 0.7, 1 or uniform; 2-40 cycles, about 10 ms) and a load
(0 or up to half of t_coulomb either way), and compares the rotor angle at 20 instants with
the reference (scipy LSODA, rtol 1e-10). The error is given against the run's largest rotor
angle, because a near-symmetric drive's net motion can be a small difference of large
slips. Not a test: it takes minutes (the reference), and it is how the README's figures of
such sets were measured. ``--cache`` keeps the reference angles, so that builds can be
compared on the same cases; ``--ring-step`` overrides that step control.
"""

import argparse
import json
import os
import time

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import numpy as np  # noqa: E402 (after the BLAS thread setting, which numpy reads on import)
from piezo_motor_ros import fast, reference  # noqa: E402
from piezo_motor_ros.drive import Drive, DriveCommand  # noqa: E402
from piezo_motor_ros.integration import COL_THETA_S  # noqa: E402
from piezo_motor_ros.params import MotorParams  # noqa: E402

TABLE2 = MotorParams()


def draw_case(seed):
    """
    Draw one case from its seed.

    Parameters
    ----------
    seed : int
        Seed of the case's random generator.

    Returns
    -------
    dict
        ``params`` (keyword arguments of MotorParams), ``amplitude`` [V], ``frequency`` [Hz],
        ``duty``, ``cycles`` and ``load`` [N·m].

    """
    rng = np.random.default_rng(seed)

    def log_uniform(low, high):
        return float(np.exp(rng.uniform(np.log(low), np.log(high))))

    t_coulomb = TABLE2.t_coulomb * log_uniform(0.3, 5.0)
    params = {'k_theta': TABLE2.k_theta * log_uniform(0.5, 2.0),
              'i_rotor': TABLE2.i_rotor * log_uniform(0.3, 3.0),
              't_coulomb': t_coulomb,
              't_static': t_coulomb * log_uniform(1.0, 3.0),
              'stribeck_velocity': log_uniform(0.05, 2.0),
              'sigma0': TABLE2.sigma0 * log_uniform(0.3, 3.0),
              'sigma1': TABLE2.sigma1 * log_uniform(0.3, 3.0),
              'viscous': 0.0 if rng.uniform() < 0.5 else log_uniform(1e-6, 1e-4)}
    amplitude = float(rng.uniform(100.0, 640.0))
    frequency = log_uniform(50.0, 5000.0)
    duty = float(rng.choice([0.0, 0.0, 0.3, 0.7, 1.0, float(rng.uniform())]))
    load = float(rng.choice([0.0, rng.uniform(-0.5, 0.5) * t_coulomb]))
    cycles = int(max(2, min(40, round(frequency * 0.01))))
    return {'params': params, 'amplitude': amplitude, 'frequency': frequency, 'duty': duty,
            'cycles': cycles, 'load': load}


def run_case(case, cache, controls):
    """
    Integrate one case with both integrators.

    Parameters
    ----------
    case : dict
        As :func:`draw_case` returns it, plus ``seed``.
    cache : dict
        Reference angles by seed (read and filled in).
    controls : dict
        Step controls of the fast integrator.

    Returns
    -------
    dict
        ``error`` (largest difference over the run's largest reference angle), ``steps`` of
        the fast integrator, ``reference_s`` and ``fast_s`` (wall times; 0 for a cached
        reference).

    """
    params = MotorParams(**case['params'])
    drive = Drive()
    drive.set_command(DriveCommand(case['amplitude'], case['frequency'], case['duty'], 1,
                                   case['cycles']))
    end = case['cycles'] / case['frequency']
    segments = drive.segments_until(end)
    # the segments end at the last breakpoint, which rounding may put an ulp before end
    times = np.minimum(np.linspace(1, 20, 20) * end / 20, segments[-1, 1])
    key = str(case['seed'])
    start = time.perf_counter()
    if key not in cache:
        cache[key] = reference.integrate(params, np.zeros(5), segments, times,
                                         case['load']).samples[:, COL_THETA_S].tolist()
    reference_s = time.perf_counter() - start
    ref = np.array(cache[key])
    start = time.perf_counter()
    res = fast.integrate(params, np.zeros(5), segments, times, case['load'], **controls)
    fast_s = time.perf_counter() - start
    error = np.abs(res.samples[:, COL_THETA_S] - ref).max() / np.abs(ref).max()
    return {'error': float(error), 'steps': res.stats['steps'], 'reference_s': reference_s,
            'fast_s': fast_s}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--cases', type=int, default=140, help='number of cases')
    parser.add_argument('--first-seed', type=int, default=0, help='seed of the first case')
    parser.add_argument('--cache', help='JSON file of reference angles (read and updated)')
    parser.add_argument('--ring-step', type=float, help='ring_step of the fast integrator [s]')
    parser.add_argument('--quiet', action='store_true', help='print the summary only')
    args = parser.parse_args()
    cache = {}
    if args.cache and os.path.exists(args.cache):
        with open(args.cache) as f:
            cache = json.load(f)
    controls = {} if args.ring_step is None else {'ring_step': args.ring_step}
    rows = []
    for seed in range(args.first_seed, args.first_seed + args.cases):
        case = dict(draw_case(seed), seed=seed)
        out = run_case(case, cache, controls)
        p = case['params']
        drop = (p['t_static'] - p['t_coulomb']) / p['t_coulomb']
        rows.append((out['error'], seed, drop, out['steps']))
        if not args.quiet:
            print(f"seed {seed:4d}: {case['amplitude']:5.0f} Vpp {case['frequency']:7.1f} Hz "
                  f"duty {case['duty']:.2f} load {case['load']:+.1e} N·m, Stribeck drop "
                  f'{drop:.2f} T_c: error {out["error"]:.3%} of the largest angle, '
                  f'{out["steps"]:.0f} steps', flush=True)
        if args.cache:
            with open(args.cache, 'w') as f:
                json.dump(cache, f)
    rows.sort(reverse=True)
    errors = np.array([r[0] for r in rows])
    print(f'{len(rows)} cases (seeds {args.first_seed}-{args.first_seed + args.cases - 1}), '
          f'controls {controls or "default"}: above 0.5 %: {int(np.sum(errors > 0.005))}, '
          f'above 0.1 %: {int(np.sum(errors > 0.001))}, median {np.median(errors):.4%}; '
          f'fast steps in all {sum(r[3] for r in rows):.0f}')
    print('worst: ' + ', '.join(f'seed {s} (drop {d:.2f} T_c) {e:.2%}' for e, s, d, _ in rows[:5]))


if __name__ == '__main__':
    main()
