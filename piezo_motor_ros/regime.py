"""
Operating regime of the motor: stick-slip or slip-slip.

In stick-slip the rotor sticks to the stator for most of the slow edge of the sawtooth and
slips only after the fast edge; in slip-slip (high frequency, or a stator that rings through
the whole period) it slides during the slow edge as well (paper, section 2 and Fig. 11).
"""

import math

import numpy as np

STICK_SLIP = 'stick-slip'
SLIP_SLIP = 'slip-slip'
IDLE = 'idle'
#: No counts to decide from: a backend without stuck/ramp counters (the reference), or
#: samples too sparse to resolve the stick phases. Never a guess at one of the others.
UNKNOWN = 'unknown'

#: Every name :func:`classify` returns.
REGIMES = (STICK_SLIP, SLIP_SLIP, IDLE, UNKNOWN)

#: The rotor counts as stuck while the relative velocity is below this fraction of the Stribeck
#: velocity: far below any slip, far above the creep of a loaded bristle.
STUCK_VELOCITY_FRACTION = 0.5

#: Stick-slip when the rotor is stuck for at least this fraction of the drive's ramps.
STICK_SLIP_MIN_STUCK_FRACTION = 0.5

#: Fewest samples per drive period (per DC ramp for a DC move) for a stuck fraction estimated
#: from samples. The estimate is a Riemann sum of the stuck indicator, so each stick/slip
#: transition costs at most one sample spacing: with about two transitions a period the error
#: is below 2 / 50 = 0.04, well inside the 0.5 that separates the regimes (at 1 kHz, 480 V the
#: reference gives 0.64 at 50 samples a period against the fast counters' 0.633). Period-start
#: samples alone (one a period) see the rise only as one jump and always report 1.0.
MIN_SAMPLES_PER_PERIOD = 50


def classify(stuck_ramp_time, ramp_time):
    """
    Name the regime from the time spent stuck during the drive's ramps.

    Parameters
    ----------
    stuck_ramp_time : float
        Time [s] during voltage ramps with the rotor stuck to the stator; NaN if not counted.
    ramp_time : float
        Total time [s] of voltage ramps (edges of non-zero duration); NaN if not counted.

    Returns
    -------
    str
        :data:`STICK_SLIP`, :data:`SLIP_SLIP`, :data:`IDLE` when there was no ramp, or
        :data:`UNKNOWN` when a count needed for the decision is NaN (not counted).

    """
    # NaN compares false with everything: without these tests an uncounted run fell through
    # to slip-slip, so every reference-backend trajectory, even an idle one, said slip-slip
    if math.isnan(ramp_time):
        return UNKNOWN
    if ramp_time <= 0.0:
        return IDLE
    if math.isnan(stuck_ramp_time):
        return UNKNOWN
    if stuck_ramp_time / ramp_time >= STICK_SLIP_MIN_STUCK_FRACTION:
        return STICK_SLIP
    return SLIP_SLIP


def resolves_stick_phases(sample_times, t_start, t_end, period):
    """
    Tell whether samples are dense enough to estimate the stuck fraction from them.

    Parameters
    ----------
    sample_times : array_like
        Non-decreasing sample times [s] in [t_start, t_end].
    t_start, t_end : float
        The span the estimate is to describe [s].
    period : float
        The drive's time scale [s]: the sawtooth period, or the duration of a DC ramp;
        ``inf`` when the drive has no ramp at all.

    Returns
    -------
    bool
        True when no gap between consecutive samples, nor between the span's ends and the
        first and last sample, is longer than ``period / MIN_SAMPLES_PER_PERIOD`` (up to
        rounding).

    """
    if math.isinf(period):
        # no ramp to resolve: any samples tell that the drive was idle
        return True
    t = np.concatenate(([t_start], np.asarray(sample_times, dtype=np.float64), [t_end]))
    # a relative slack of 1e-9: a grid of exactly MIN_SAMPLES_PER_PERIOD a period
    # (np.linspace) has gaps a rounding error above period / MIN_SAMPLES_PER_PERIOD
    return bool(np.max(np.diff(t)) <= period / MIN_SAMPLES_PER_PERIOD * (1.0 + 1e-9))


def stuck_fraction_from_samples(voltage, omega_stator, omega_rotor, stribeck_velocity,
                                t=None):
    """
    Estimate the stuck time and ramp time from densely sampled trajectories.

    Used for backends without counters (the reference). The estimate means something only
    when the samples resolve the stick phases (:func:`resolves_stick_phases`).

    Parameters
    ----------
    voltage, omega_stator, omega_rotor : numpy.ndarray
        Sampled drive voltage [V] and stator and rotor velocities [rad/s].
    stribeck_velocity : float
        The model's Stribeck velocity [rad/s].
    t : numpy.ndarray, optional
        Sample times [s], non-decreasing: each interval between samples is then weighted by
        its length, so unequal spacing is allowed. Without it the samples must be equally
        spaced.

    Returns
    -------
    tuple of float
        ``(stuck, ramp)``: seconds with ``t``, counts of samples without, to be passed to
        :func:`classify` (which uses only their ratio). An interval is a ramp when the
        voltage differs at its two ends, and stuck when the rotor is stuck at its end.

    """
    ramp = np.zeros(voltage.shape, dtype=bool)
    ramp[1:] = voltage[1:] != voltage[:-1]
    stuck = np.abs(omega_stator - omega_rotor) < STUCK_VELOCITY_FRACTION * stribeck_velocity
    if t is None:
        return float(np.count_nonzero(stuck & ramp)), float(np.count_nonzero(ramp))
    weight = np.zeros(voltage.shape)
    weight[1:] = np.diff(np.asarray(t, dtype=np.float64))
    return float(np.sum(weight[stuck & ramp])), float(np.sum(weight[ramp]))
