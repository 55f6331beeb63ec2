"""
The standard experiments on the motor model: runs, step per cycle, stall torque.

Used by the validation tests, ``simulate``, the benchmarks and ``reproduce_paper``, so that
each of them measures a "step" or a "stall" the same way.
"""

import dataclasses
import math
import time

import numpy as np

from piezo_motor_ros import regime as regime_mod
from piezo_motor_ros.drive import DriveCommand
from piezo_motor_ros.model import MotorModel
from piezo_motor_ros.params import default_params

#: Simulated time advanced per call into the model in long runs [s]: bounds memory and lets
#: progress be reported.
CHUNK = 0.02
#: The same for the reference integrator, which runs at ~0.005x real time: 0.02 s of it would
#: be several seconds without a word of progress.
REFERENCE_CHUNK = 1e-3


@dataclasses.dataclass
class Run:
    """
    A simulated run from rest.

    Attributes
    ----------
    t, voltage, theta_stator, omega_stator, theta_rotor, omega_rotor, friction_torque : ndarray
        Samples [s, V, rad, rad/s, rad, rad/s, N·m].
    duration : float
        Simulated time [s].
    wall_time : float
        Wall-clock time of the integration [s].
    regime : str
        ``'stick-slip'``, ``'slip-slip'`` or ``'idle'``.
    stuck_fraction : float
        Fraction of the drive's ramp time with the rotor stuck (NaN if not counted).
    stats : dict
        Summed backend counters.

    """

    t: np.ndarray
    voltage: np.ndarray
    theta_stator: np.ndarray
    omega_stator: np.ndarray
    theta_rotor: np.ndarray
    omega_rotor: np.ndarray
    friction_torque: np.ndarray
    duration: float
    wall_time: float
    regime: str
    stuck_fraction: float
    stats: dict

    @property
    def final_angle(self):
        """Rotor angle at the last sample [rad]."""
        return float(self.theta_rotor[-1])

    @property
    def real_time_factor(self):
        """Ratio of simulated to wall-clock time."""
        return self.duration / self.wall_time if self.wall_time > 0 else math.inf


def run(command, duration, sample_times=None, params=None, integrator='fast', load_torque=0.0,
        progress=None, model_options=None):
    """
    Simulate the motor from rest under one drive command.

    Parameters
    ----------
    command : DriveCommand
        The drive, applied at t = 0 (0 V at the start of a period).
    duration : float
        Simulated time [s], > 0.
    sample_times : array_like, optional
        Sample times in [0, duration] [s]; default: 2001 equally spaced samples.
    params : MotorParams, optional
        Model parameters (default Table 2).
    integrator : str
        ``'fast'`` or ``'reference'``.
    load_torque : float
        Constant load [N·m], positive opposes forward motion.
    progress : callable, optional
        Called with the completed fraction (0..1] after each chunk of simulated time.
    model_options : dict, optional
        Extra keyword arguments of :class:`MotorModel` (``slew_rate``, ``max_step`` ...).

    Returns
    -------
    Run
        The sampled run.

    """
    duration = float(duration)
    if not (math.isfinite(duration) and duration > 0.0):
        raise ValueError(f'duration = {duration!r} s must be finite and > 0')
    params = default_params() if params is None else params
    model = MotorModel(params, integrator=integrator, **(model_options or {}))
    model.load_torque = load_torque
    model.command(command)
    if sample_times is None:
        sample_times = np.linspace(0.0, duration, 2001)
    sample_times = np.asarray(sample_times, dtype=np.float64)
    pieces = []
    stuck = ramp = 0.0
    totals = {}
    wall = 0.0
    chunk = REFERENCE_CHUNK if integrator == 'reference' else CHUNK
    n_chunks = max(1, int(math.ceil(duration / chunk - 1e-9)))
    lo = 0
    for k in range(n_chunks):
        t_end = duration if k == n_chunks - 1 else (k + 1) * chunk
        hi = int(np.searchsorted(sample_times, t_end, side='right'))
        start = time.perf_counter()
        traj = model.advance(t_end, sample_times[lo:hi])
        wall += time.perf_counter() - start
        lo = hi
        pieces.append(traj)
        stuck += traj.stuck_ramp_time
        ramp += traj.ramp_time
        for key, value in traj.stats.items():
            if isinstance(value, (int, float)) and key not in ('friction_torque', 'next_step'):
                totals[key] = totals.get(key, 0.0) + value
        if progress is not None:
            progress(t_end / duration)

    def cat(name):
        return np.concatenate([getattr(p, name) for p in pieces])

    if integrator == 'fast':
        name = regime_mod.classify(stuck, ramp)
        fraction = stuck / ramp if ramp > 0 else math.nan
    else:
        voltage, wp, ws = cat('voltage'), cat('omega_stator'), cat('omega_rotor')
        s, r = regime_mod.stuck_fraction_from_samples(voltage, wp, ws,
                                                      params.stribeck_velocity)
        name = regime_mod.classify(s, r)
        fraction = s / r if r > 0 else math.nan
    return Run(cat('t'), cat('voltage'), cat('theta_stator'), cat('omega_stator'),
               cat('theta_rotor'), cat('omega_rotor'), cat('friction_torque'), duration, wall,
               name, fraction, totals)


@dataclasses.dataclass
class StepMeasurement:
    """
    Net advance per drive cycle.

    Attributes
    ----------
    mean_step : float
        Mean net advance per cycle over the measured cycles [rad] (signed).
    steps : numpy.ndarray
        Advance of each measured cycle [rad], between the same phase points (period starts).
    spread : float
        Standard deviation of ``steps`` [rad].
    regime : str
        Regime of the run.
    run : Run
        The underlying run (period-start samples only).

    """

    mean_step: float
    steps: np.ndarray
    spread: float
    regime: str
    run: Run


def measure_step(amplitude, frequency, duty=0.0, direction=1, cycles=10, skip=2, params=None,
                 integrator='fast', load_torque=0.0, model_options=None):
    """
    Measure the mean net advance per cycle of a continuous sawtooth drive.

    The rotor angle is sampled at every period start k/f; the first ``skip`` cycles (the
    start-up from rest) are left out of the mean.

    Parameters
    ----------
    amplitude : float
        [V].
    frequency : float
        [Hz], > 0.
    duty : float
        Fraction of the period taken by the fall.
    direction : int
        +1 or -1.
    cycles : int
        Cycles measured after the skipped ones.
    skip : int
        Cycles left out at the start.
    params, integrator, load_torque, model_options
        As for :func:`run`.

    Returns
    -------
    StepMeasurement
        The mean step and the per-cycle steps.

    """
    if not frequency > 0:
        raise ValueError(f'frequency = {frequency!r} Hz must be > 0 to measure a step')
    total = cycles + skip
    times = np.arange(total + 1) / frequency
    result = run(DriveCommand(amplitude, frequency, duty, direction, 0), total / frequency,
                 times, params, integrator, load_torque, model_options=model_options)
    steps = np.diff(result.theta_rotor)[skip:]
    return StepMeasurement(float(np.mean(steps)), steps, float(np.std(steps)), result.regime,
                           result)


@dataclasses.dataclass
class StallSearch:
    """
    Load torque at which the motor stops advancing.

    Attributes
    ----------
    stall_torque : float
        Load torque [N·m] above which the mean step is no longer forward (bisection midpoint).
    bracket : tuple of float
        ``(moving, stopped)`` loads [N·m] that bracket it.
    unloaded_step : float
        Mean step without load [rad].
    samples : list of tuple
        Every ``(load_torque, mean_step)`` evaluated, in order.

    """

    stall_torque: float
    bracket: tuple
    unloaded_step: float
    samples: list


def find_stall_torque(amplitude, frequency, duty=0.0, params=None, cycles=8, skip=2,
                      tolerance=2e-6, upper=None, model_options=None):
    """
    Bisect the load torque at which the net forward step falls to zero.

    Parameters
    ----------
    amplitude, frequency, duty
        The drive ([V], [Hz], [1]); forward (direction +1).
    params : MotorParams, optional
        Model parameters.
    cycles, skip : int
        As for :func:`measure_step`.
    tolerance : float
        Width of the final bracket [N·m].
    upper : float, optional
        A load that surely stops the motor [N·m]; default 2 T_s.
    model_options : dict, optional
        As for :func:`run`.

    Returns
    -------
    StallSearch
        The stall torque and the evaluated points.

    """
    params = default_params() if params is None else params

    def step(load):
        return measure_step(amplitude, frequency, duty, 1, cycles, skip, params,
                            load_torque=load, model_options=model_options).mean_step

    samples = []
    unloaded = step(0.0)
    samples.append((0.0, unloaded))
    lo, hi = 0.0, 2.0 * params.t_static if upper is None else float(upper)
    if unloaded <= 0.0:
        return StallSearch(0.0, (0.0, 0.0), unloaded, samples)
    s_hi = step(hi)
    samples.append((hi, s_hi))
    if s_hi > 0.0:
        raise ValueError(f'the motor still advances at load {hi!r} N·m: raise `upper`')
    while hi - lo > tolerance:
        mid = 0.5 * (lo + hi)
        s_mid = step(mid)
        samples.append((mid, s_mid))
        if s_mid > 0.0:
            lo = mid
        else:
            hi = mid
    return StallSearch(0.5 * (lo + hi), (lo, hi), unloaded, samples)
