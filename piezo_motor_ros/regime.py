"""
Operating regime of the motor: stick-slip or slip-slip.

In stick-slip the rotor sticks to the stator for most of the slow edge of the sawtooth and
slips only after the fast edge; in slip-slip (high frequency, or a stator that rings through
the whole period) it slides during the slow edge as well (paper, section 2 and Fig. 11).
"""

import numpy as np

STICK_SLIP = 'stick-slip'
SLIP_SLIP = 'slip-slip'
IDLE = 'idle'

#: The rotor counts as stuck while the relative velocity is below this fraction of the Stribeck
#: velocity: far below any slip, far above the creep of a loaded bristle.
STUCK_VELOCITY_FRACTION = 0.5

#: Stick-slip when the rotor is stuck for at least this fraction of the drive's ramps.
STICK_SLIP_MIN_STUCK_FRACTION = 0.5


def classify(stuck_ramp_time, ramp_time):
    """
    Name the regime from the time spent stuck during the drive's ramps.

    Parameters
    ----------
    stuck_ramp_time : float
        Time [s] during voltage ramps with the rotor stuck to the stator.
    ramp_time : float
        Total time [s] of voltage ramps (edges of non-zero duration).

    Returns
    -------
    str
        ``'stick-slip'``, ``'slip-slip'``, or ``'idle'`` when there was no ramp.

    """
    if ramp_time <= 0.0:
        return IDLE
    if stuck_ramp_time / ramp_time >= STICK_SLIP_MIN_STUCK_FRACTION:
        return STICK_SLIP
    return SLIP_SLIP


def stuck_fraction_from_samples(voltage, omega_stator, omega_rotor, stribeck_velocity):
    """
    Estimate the stuck time and ramp time from densely sampled trajectories.

    Used for backends without counters (the reference); samples must be equally spaced.

    Parameters
    ----------
    voltage, omega_stator, omega_rotor : numpy.ndarray
        Sampled drive voltage [V] and stator and rotor velocities [rad/s].
    stribeck_velocity : float
        The model's Stribeck velocity [rad/s].

    Returns
    -------
    tuple of float
        ``(stuck_samples, ramp_samples)``: counts of samples, to be passed to
        :func:`classify` as a ratio.

    """
    ramp = np.zeros(voltage.shape, dtype=bool)
    ramp[1:] = voltage[1:] != voltage[:-1]
    stuck = np.abs(omega_stator - omega_rotor) < STUCK_VELOCITY_FRACTION * stribeck_velocity
    return float(np.count_nonzero(stuck & ramp)), float(np.count_nonzero(ramp))
