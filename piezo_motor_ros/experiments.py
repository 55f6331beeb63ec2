"""
The standard experiments on the motor model: runs, step per cycle, stall torque.

Used by the validation tests, ``simulate``, the benchmarks and ``reproduce_paper``, so that
each of them measures a "step" or a "stall" the same way.
"""

import dataclasses
import math
import numbers
import time

import numpy as np

from piezo_motor_ros import regime as regime_mod
from piezo_motor_ros.drive import DriveCommand
from piezo_motor_ros.model import MAX_LOAD_TORQUE, MotorModel
from piezo_motor_ros.params import default_params, ParameterError

#: Simulated time advanced per call into the model in long runs [s]: bounds memory and lets
#: progress be reported.
CHUNK = 0.02
#: The same for the reference integrator, which runs at ~0.005x real time: 0.02 s of it would
#: be several seconds without a word of progress.
REFERENCE_CHUNK = 1e-3
#: Most cycles (measured plus skipped) of one step measurement: one sample a cycle is kept, so
#: this bounds the arrays to tens of MB; it is already hours of simulation at 100 Hz.
MAX_MEASURED_CYCLES = 10 ** 6


class ExperimentError(ParameterError):
    """
    An invalid argument of an experiment.

    The attributes are those of :class:`~piezo_motor_ros.params.ParameterError` (``name``,
    ``value``, ``allowed``); only the default message names an argument, not a parameter.
    """

    def __init__(self, name, value, allowed, message=None):
        super().__init__(name, value, allowed, message if message is not None
                         else f'{name} = {value!r} is invalid: must be {allowed}')


def _real(name, value, allowed):
    """Return ``value`` as a finite float, or raise ExperimentError naming it."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ExperimentError(name, value, allowed,
                              f'{name} = {value!r} has the wrong type {type(value).__name__}: '
                              f'must be a number {allowed}')
    try:
        result = float(value)
    except OverflowError:
        # an int too large for a float: not finite for any purpose here
        result = math.inf
    if not math.isfinite(result):
        raise ExperimentError(name, value, allowed)
    return result


def _count(name, value, minimum, maximum, why=''):
    """Return ``value`` as an int in [minimum, maximum], or raise ExperimentError naming it."""
    allowed = f'an integer >= {minimum} and <= {maximum}{why}'
    # integral floats (10.0, e.g. from YAML) are whole counts, as DriveCommand.cycles accepts
    # them; anything else would be cut to an integer without a word
    number = _real(name, value, allowed)
    if number != int(number) or not minimum <= number <= maximum:
        raise ExperimentError(name, value, allowed)
    return int(number)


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
        ``'stick-slip'``, ``'slip-slip'``, ``'idle'`` or ``'unknown'`` (see :func:`run`).
    stuck_fraction : float
        Fraction of the drive's ramp time with the rotor stuck (NaN if not known).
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


def _model(command, params, integrator, load_torque, model_options):
    """Build the model of a run with the drive applied: every argument checked, nothing run."""
    model = MotorModel(params, integrator=integrator, **(model_options or {}))
    model.load_torque = load_torque
    return model, model.command(command)


def _check_sample_times(sample_times, duration):
    """Return the sample times as float64, or raise ExperimentError naming the bad one."""
    allowed = f'a non-empty, non-decreasing sequence of times >= 0 and <= {duration!r} s'
    try:
        times = np.asarray(sample_times, dtype=np.float64)
    except (TypeError, ValueError):
        raise ExperimentError('sample_times', sample_times, allowed,
                              f'sample_times = {sample_times!r} are not numbers: must be '
                              f'{allowed}') from None
    if times.ndim != 1 or times.size == 0:
        raise ExperimentError('sample_times', sample_times, allowed,
                              f'sample_times of shape {times.shape} are invalid: must be '
                              f'{allowed}')
    # NaN fails both tests, so it is reported as out of range
    bad = np.flatnonzero(~((times >= 0.0) & (times <= duration)))
    if bad.size:
        i = int(bad[0])
        raise ExperimentError('sample_times', sample_times, allowed,
                              f'sample_times[{i}] = {times[i]!r} s is out of range: must be '
                              f'{allowed} (the run ends at duration)')
    falls = np.flatnonzero(np.diff(times) < 0.0)
    if falls.size:
        i = int(falls[0]) + 1
        raise ExperimentError('sample_times', sample_times, allowed,
                              f'sample_times[{i}] = {times[i]!r} s is before sample_times'
                              f'[{i - 1}] = {times[i - 1]!r} s: must be {allowed}')
    return times


def _drive_time_scale(command, slew_rate):
    """Return the time scale [s] to resolve a drive's stick phases against (inf: no ramp)."""
    if command.amplitude == 0.0:
        return math.inf
    if command.frequency > 0.0:
        return 1.0 / command.frequency
    # a DC move: its one ramp, from 0 V at the slew rate
    return command.amplitude / slew_rate


def run(command, duration, sample_times=None, params=None, integrator='fast', load_torque=0.0,
        progress=None, model_options=None, regime_from=0.0):
    """
    Simulate the motor from rest under one drive command.

    Parameters
    ----------
    command : DriveCommand
        The drive, applied at t = 0 (0 V at the start of a period).
    duration : float
        Simulated time [s], finite and > 0.
    sample_times : array_like, optional
        Non-empty, non-decreasing sample times in [0, duration] [s]; default: 2001 equally
        spaced samples.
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
    regime_from : float
        Simulated time [s], >= 0 and < ``duration``, from which on the regime and the stuck
        fraction are counted (e.g. after start-up cycles: the first cycle from rest sticks
        throughout only because the rotor starts at rest).

    Returns
    -------
    Run
        The sampled run. With the fast integrator the regime and stuck fraction come from its
        exact counters over ``[regime_from, duration]``. The reference has none: they are
        estimated from the samples in that span when these resolve the stick phases
        (:func:`regime.resolves_stick_phases`, at least
        :data:`regime.MIN_SAMPLES_PER_PERIOD` samples per drive period over the span), else
        the regime is ``'unknown'`` and the stuck fraction NaN.

    Raises
    ------
    ExperimentError
        If ``duration`` or ``sample_times`` is invalid.
    DriveError, ParameterError, ValueError, TypeError
        If the command, the load, the integrator or a model option is invalid; all checked
        before anything is simulated.

    """
    duration = _real('duration', duration, 'finite and > 0 [s]')
    if not duration > 0.0:
        raise ExperimentError('duration', duration, 'finite and > 0 [s]')
    allowed = f'>= 0 and < the duration {duration!r} s'
    regime_from = _real('regime_from', regime_from, allowed)
    if not 0.0 <= regime_from < duration:
        raise ExperimentError('regime_from', regime_from, allowed)
    params = default_params() if params is None else params
    model, applied = _model(command, params, integrator, load_torque, model_options)
    if sample_times is None:
        sample_times = np.linspace(0.0, duration, 2001)
    # every sample checked here: the chunks below take the samples up to each chunk's end,
    # so any past `duration` would be dropped without a word
    sample_times = _check_sample_times(sample_times, duration)
    pieces = []
    stuck = ramp = 0.0
    totals = {}
    wall = 0.0
    chunk = REFERENCE_CHUNK if integrator == 'reference' else CHUNK
    n_chunks = max(1, int(math.ceil(duration / chunk - 1e-9)))
    ends = [duration if k == n_chunks - 1 else (k + 1) * chunk for k in range(n_chunks)]
    if regime_from > 0.0 and regime_from not in ends:
        # a chunk ends where the regime starts to count: the counters are per advance
        ends = sorted(ends + [regime_from])
    lo = 0
    for t_end in ends:
        hi = int(np.searchsorted(sample_times, t_end, side='right'))
        start = time.perf_counter()
        counted = model.time >= regime_from
        traj = model.advance(t_end, sample_times[lo:hi])
        wall += time.perf_counter() - start
        lo = hi
        pieces.append(traj)
        if counted:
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
        scale = _drive_time_scale(applied, model.drive.slew_rate)
        t = cat('t')
        kept = t >= regime_from
        if regime_mod.resolves_stick_phases(t[kept], regime_from, duration, scale):
            s, r = regime_mod.stuck_fraction_from_samples(
                cat('voltage')[kept], cat('omega_stator')[kept], cat('omega_rotor')[kept],
                params.stribeck_velocity, t[kept])
        else:
            # too sparse (period starts only, say): any fraction would be an artefact of
            # where the samples fall, e.g. 1.0 for measure_step where the truth is 0.63
            s = r = math.nan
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
        Regime of the measured cycles, the skipped ones left out (``'unknown'`` with the
        reference integrator, see :func:`run`).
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
    start-up from rest) are left out of the mean. One sample a period cannot resolve the
    stick phases, so with the reference integrator (no counters) the regime is
    ``'unknown'``; :func:`run` with dense samples estimates it.

    Parameters
    ----------
    amplitude : float
        [V], in [0, max_voltage].
    frequency : float
        [Hz], a sawtooth frequency: >= :data:`drive.MIN_FREQUENCY` and <= the model's
        ``max_frequency`` (0, a DC hold, has no cycles).
    duty : float
        Fraction of the period taken by the fall, in [0, 1].
    direction : int
        +1 or -1.
    cycles : int
        Cycles measured after the skipped ones, >= 1.
    skip : int
        Cycles left out at the start, >= 0; ``cycles + skip`` <= :data:`MAX_MEASURED_CYCLES`.
    params, integrator, load_torque, model_options
        As for :func:`run`.

    Returns
    -------
    StepMeasurement
        The mean step and the per-cycle steps.

    Raises
    ------
    ExperimentError
        If ``cycles``, ``skip`` or ``frequency`` is invalid.
    DriveError, ParameterError, ValueError, TypeError
        As for :func:`run`. Everything is checked before anything is simulated.

    """
    cycles = _count('cycles', cycles, 1, MAX_MEASURED_CYCLES)
    skip = _count('skip', skip, 0, MAX_MEASURED_CYCLES - cycles,
                  f' (cycles + skip <= {MAX_MEASURED_CYCLES})')
    # a positive, finite frequency first: the drive would take 0 for a DC hold, and 1/f of
    # inf or NaN is not a period
    allowed = 'finite and > 0 Hz (a sawtooth: 0, a DC hold, has no cycles)'
    frequency = _real('frequency', frequency, allowed)
    if not frequency > 0.0:
        raise ExperimentError('frequency', frequency, allowed)
    params = default_params() if params is None else params
    command = DriveCommand(amplitude, frequency, duty, direction, 0)
    # the drive's own limits (amplitude, frequency range, duty, direction) and the model's
    # options, before the times below are built from them
    _model(command, params, integrator, load_torque, model_options)
    total = cycles + skip
    times = np.arange(total + 1) / frequency
    # the regime of the measured cycles: the first from rest sticks only because it starts
    # at rest, and the skipped ones are left out of the step for the same reason
    result = run(command, total / frequency, times, params, integrator, load_torque,
                 model_options=model_options, regime_from=skip / frequency)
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
        Width of the final bracket [N·m], finite and > 0. A tolerance finer than the float
        spacing at the stall ends the search at two adjacent floats, the narrowest bracket
        there is.
    upper : float, optional
        A load that surely stops the motor [N·m], > 0 and <= :data:`model.MAX_LOAD_TORQUE`;
        default 2 T_s, or :data:`model.MAX_LOAD_TORQUE` where that is less.
    model_options : dict, optional
        As for :func:`run`.

    Returns
    -------
    StallSearch
        The stall torque and the evaluated points.

    Raises
    ------
    ExperimentError
        If ``tolerance`` or ``upper`` is invalid (before any simulation).
    ValueError
        If the motor still advances at ``upper``; otherwise as for :func:`measure_step`.

    """
    # checked before the first simulation: each bisection pass is a whole run, and a tolerance
    # of 0 or below (or NaN, which ended the search at once) never ended it properly
    tolerance = _real('tolerance', tolerance, 'finite and > 0 [N·m]')
    if not tolerance > 0.0:
        raise ExperimentError('tolerance', tolerance, 'finite and > 0 [N·m]')
    if upper is not None:
        # the model takes no larger load: found out only after the unloaded run otherwise
        allowed = f'> 0 and <= {MAX_LOAD_TORQUE:g} N·m (the largest load of the model)'
        upper = _real('upper', upper, allowed)
        if not 0.0 < upper <= MAX_LOAD_TORQUE:
            raise ExperimentError('upper', upper, allowed)
    params = default_params() if params is None else params

    def step(load):
        return measure_step(amplitude, frequency, duty, 1, cycles, skip, params,
                            load_torque=load, model_options=model_options).mean_step

    samples = []
    unloaded = step(0.0)
    samples.append((0.0, unloaded))
    # 2 T_s stops any motor whose drive the friction carries; the model takes no larger load
    # than MAX_LOAD_TORQUE (T_s may be up to 1 N·m)
    lo, hi = 0.0, min(2.0 * params.t_static, MAX_LOAD_TORQUE) if upper is None else upper
    if unloaded <= 0.0:
        return StallSearch(0.0, (0.0, 0.0), unloaded, samples)
    s_hi = step(hi)
    samples.append((hi, s_hi))
    if s_hi > 0.0:
        raise ValueError(f'the motor still advances at load {hi!r} N·m: raise `upper`')
    while hi - lo > tolerance:
        mid = 0.5 * (lo + hi)
        if not lo < mid < hi:
            # lo and hi are adjacent floats: the bracket cannot shrink any further
            break
        s_mid = step(mid)
        samples.append((mid, s_mid))
        if s_mid > 0.0:
            lo = mid
        else:
            hi = mid
    return StallSearch(0.5 * (lo + hi), (lo, hi), unloaded, samples)
