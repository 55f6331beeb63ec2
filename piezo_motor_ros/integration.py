"""
Types and input checks shared by every integrator backend (reference and fast).

Every backend implements ``integrate(params, state, segments, sample_times, load_torque)``
and returns an :class:`IntegrationResult`.
"""

import dataclasses
import math

import numpy as np

STATE_NAMES = ('theta_p', 'omega_p', 'theta_s', 'omega_s', 'z')
SAMPLE_COLUMNS = ('voltage', 'theta_p', 'omega_p', 'theta_s', 'omega_s', 'z', 'friction_torque')
(COL_VOLTAGE, COL_THETA_P, COL_OMEGA_P, COL_THETA_S, COL_OMEGA_S, COL_Z,
 COL_FRICTION) = range(len(SAMPLE_COLUMNS))


@dataclasses.dataclass
class IntegrationResult:
    """
    Outcome of integrating the motor over a batch of drive segments.

    Attributes
    ----------
    state : numpy.ndarray
        Final state, shape (5,), ``[theta_p, omega_p, theta_s, omega_s, z]``, at the end of
        the last segment.
    samples : numpy.ndarray
        Shape (m, 7), one row per sample time, columns :data:`SAMPLE_COLUMNS`:
        ``[voltage, theta_p, omega_p, theta_s, omega_s, z, friction_torque]`` (V, rad, rad/s,
        rad, rad/s, rad, N·m). At a voltage jump the sample shows the voltage before it.
    stats : dict
        Backend counters (e.g. ``nfev``, ``steps``, ``wall_time`` [s], ``backend``).

    """

    state: np.ndarray
    samples: np.ndarray
    stats: dict = dataclasses.field(default_factory=dict)


def check_inputs(state, segments, sample_times, load_torque=0.0):
    """
    Validate and normalise the arguments of an ``integrate`` call.

    Parameters
    ----------
    state : array_like
        Initial state, 5 finite values.
    segments : array_like
        Shape (n, 4) rows ``[t_start, t_end, v_start, v_end]``, finite, t_end >= t_start,
        contiguous (row i t_end == row i+1 t_start exactly).
    sample_times : array_like
        Non-decreasing times in [segments[0, 0], segments[-1, 1]] (empty if n == 0).
    load_torque : float
        Finite load torque [N·m].

    Returns
    -------
    tuple
        ``(state, segments, sample_times, load_torque)`` as float64 arrays / float.

    Raises
    ------
    ValueError
        Naming the offending argument.

    """
    state = np.array(state, dtype=np.float64).reshape(-1)
    if state.shape != (5,) or not np.all(np.isfinite(state)):
        raise ValueError(f'state must be 5 finite values {STATE_NAMES}, got {state!r}')
    segments = np.array(segments, dtype=np.float64)
    if segments.size == 0:
        segments = segments.reshape(0, 4)
    if segments.ndim != 2 or segments.shape[1] != 4:
        raise ValueError(f'segments must have shape (n, 4), got {segments.shape}')
    if not np.all(np.isfinite(segments)):
        raise ValueError('segments must be finite')
    bad = np.nonzero(segments[:, 1] < segments[:, 0])[0]
    if bad.size:
        raise ValueError(f'segment {bad[0]} ends before it starts: {segments[bad[0]]!r}')
    gaps = np.nonzero(segments[1:, 0] != segments[:-1, 1])[0]
    if gaps.size:
        i = gaps[0]
        raise ValueError(f'segments are not contiguous: row {i} ends at {segments[i, 1]!r} '
                         f'but row {i + 1} starts at {segments[i + 1, 0]!r}')
    sample_times = np.array(sample_times, dtype=np.float64).reshape(-1)
    if sample_times.size:
        if segments.shape[0] == 0:
            raise ValueError('sample_times given but there are no segments')
        if not np.all(np.isfinite(sample_times)):
            raise ValueError('sample_times must be finite')
        if np.any(np.diff(sample_times) < 0.0):
            raise ValueError('sample_times must be non-decreasing')
        t0, t1 = segments[0, 0], segments[-1, 1]
        if sample_times[0] < t0 or sample_times[-1] > t1:
            raise ValueError(f'sample_times must lie in [{t0!r}, {t1!r}] s, got '
                             f'[{sample_times[0]!r}, {sample_times[-1]!r}]')
    load_torque = float(load_torque)
    if not math.isfinite(load_torque):
        raise ValueError(f'load_torque = {load_torque!r} N·m is not finite')
    return state, segments, sample_times, load_torque
