"""
The motor as one object: parameters, drive, load, state and an integrator backend.

:class:`MotorModel` is what the ROS node, the ``simulate`` command and the analysis tools
drive. It owns a :class:`~piezo_motor_ros.drive.Drive` and advances the physics in batches,
each batch one call into the backend, returning a :class:`Trajectory` of samples.
"""

import dataclasses
import math
import numbers

import numpy as np

from piezo_motor_ros import fast, reference, regime
from piezo_motor_ros.drive import Drive
from piezo_motor_ros.integration import (COL_FRICTION, COL_OMEGA_P, COL_OMEGA_S, COL_THETA_P,
                                         COL_THETA_S, COL_VOLTAGE, COL_Z, IntegrationResult)
from piezo_motor_ros.params import (as_float, default_params, format_value, MotorParams,
                                    ParameterError)

INTEGRATORS = ('fast', 'reference')

#: Default slew rate of DC moves [V/s]: at 1e4 V/s the stator moves at ~0.011 rad/s, far below
#: the Stribeck velocity, so the rotor sticks and follows (a jump would be a slip event).
DEFAULT_SLEW_RATE = 1e4

#: Default upper bound of the drive frequency [Hz], a third of the stator resonance (59 kHz).
DEFAULT_MAX_FREQUENCY = 20000.0
#: Largest load torque magnitude [N·m]: ~4000 times the static friction of Table 2, far past
#: any stall; larger values are unit slips (mN·m for N·m), not loads.
MAX_LOAD_TORQUE = 1.0


def checked_load_torque(value):
    """
    Check a load torque against the model's range.

    Parameters
    ----------
    value : object
        The candidate load [N·m], positive opposes forward motion.

    Returns
    -------
    float
        The load [N·m].

    Raises
    ------
    ParameterError
        Naming ``load_torque``, the value and the range [-MAX_LOAD_TORQUE, MAX_LOAD_TORQUE]
        when it is not a finite number in that range.

    """
    allowed = f'>= {-MAX_LOAD_TORQUE:g} and <= {MAX_LOAD_TORQUE:g} N·m'
    value = _real('load_torque', value, allowed)
    if not (math.isfinite(value) and abs(value) <= MAX_LOAD_TORQUE):
        raise ParameterError('load_torque', value, allowed)
    return value


def _real(name, value, allowed):
    """
    Convert a setting to a float, or raise ParameterError naming it, its value and ``allowed``.

    Parameters
    ----------
    name : str
        The setting (``'load_torque'``, ``'max_step'``, ``'torque_step'``).
    value : object
        The candidate value.
    allowed : str
        The allowed range, for the message.

    Returns
    -------
    float
        The value as a float, finite or not (the caller checks its range).

    Raises
    ------
    ParameterError
        For a bool, a value that is not a number, or an int beyond the float range.

    """
    # bool is an int subclass: True for a torque is a mistake, not 1.0 N·m (params.py
    # refuses it for the model's torques alike)
    if isinstance(value, (bool, np.bool_)):
        raise ParameterError(name, value, allowed,
                             f'parameter {name!r} = {value!r} has the wrong type '
                             f'{type(value).__name__}: must be a number {allowed}')
    try:
        return as_float(name, value, allowed)
    except (TypeError, ValueError) as error:
        if isinstance(error, ParameterError):
            raise
        # float() takes what it can read as a number (numpy scalars, '1e-5'), as it did
        raise ParameterError(name, value, allowed,
                             f'parameter {name!r} = {format_value(value)} is not a number: '
                             f'must be a number {allowed}') from None


@dataclasses.dataclass
class Trajectory:
    """
    Samples of one advance of the model.

    Attributes
    ----------
    t : numpy.ndarray
        Sample times [s].
    voltage : numpy.ndarray
        Drive voltage [V] (before a jump that happens exactly at the sample).
    theta_stator, omega_stator : numpy.ndarray
        Stator angle [rad] and velocity [rad/s].
    theta_rotor, omega_rotor : numpy.ndarray
        Rotor (joint) angle [rad] and velocity [rad/s].
    z : numpy.ndarray
        Bristle deflection [rad].
    friction_torque : numpy.ndarray
        Friction torque on the rotor [N·m] (mean over the integrator step ending there).
    t_start, t_end : float
        The span advanced [s].
    stuck_ramp_time, ramp_time : float
        Time [s] with the rotor stuck during voltage ramps, and total ramp time (fast backend;
        NaN when the backend does not count them).
    stats : dict
        Backend counters.

    """

    t: np.ndarray
    voltage: np.ndarray
    theta_stator: np.ndarray
    omega_stator: np.ndarray
    theta_rotor: np.ndarray
    omega_rotor: np.ndarray
    z: np.ndarray
    friction_torque: np.ndarray
    t_start: float
    t_end: float
    stuck_ramp_time: float
    ramp_time: float
    stats: dict

    @property
    def regime(self):
        """
        ``'stick-slip'``, ``'slip-slip'`` or ``'idle'`` over this span.

        ``'unknown'`` for the reference backend, which keeps no stuck/ramp counters.
        """
        return regime.classify(self.stuck_ramp_time, self.ramp_time)


class MotorModel:
    """
    The piezo stick-slip rotary motor, advanced in batches.

    Parameters
    ----------
    params : MotorParams, optional
        Model parameters (default: ``config/motor.yaml``, the paper's Table 2).
    integrator : str
        ``'fast'`` (compiled, real time) or ``'reference'`` (scipy, for validation).
    slew_rate : float
        Ramp rate of DC moves and of returns to 0 V [V/s].
    max_frequency : float
        Largest accepted drive frequency [Hz].
    max_step : float
        Largest step of the fast integrator in slip [s].
    torque_step : float
        Largest change of the friction torque between fast-integrator steps [N·m]
        (:data:`fast.DEFAULT_TORQUE_STEP`; larger is faster and less accurate at high
        friction).

    """

    def __init__(self, params=None, integrator='fast', slew_rate=DEFAULT_SLEW_RATE,
                 max_frequency=DEFAULT_MAX_FREQUENCY, max_step=fast.DEFAULT_MAX_STEP,
                 torque_step=fast.DEFAULT_TORQUE_STEP):
        if integrator not in INTEGRATORS:
            raise ValueError(f'integrator = {integrator!r}: must be one of {INTEGRATORS}')
        self._params = default_params() if params is None else params
        if not isinstance(self._params, MotorParams):
            raise TypeError('params must be a MotorParams')
        self._integrator = integrator
        if integrator == 'fast':
            fast.check_params(self._params)
        self.max_step = max_step
        self.torque_step = torque_step
        self._drive = Drive(slew_rate=slew_rate, max_voltage=self._params.max_voltage,
                            max_frequency=max_frequency)
        self._state = np.zeros(5)
        # the physics time, kept apart from the drive clock: the two agree after every
        # advance, and reset() re-aligns the drive to it if they ever do not
        self._time = self._drive.time
        self._load = 0.0
        self._enabled = True
        self._hint = None
        # voltage of the last sample time an advance reached (None: nothing simulated yet)
        self._voltage_end = None

    # ---------------------------------------------------------------- properties
    @property
    def params(self):
        """Model parameters (:class:`MotorParams`)."""
        return self._params

    @params.setter
    def params(self, params):
        if not isinstance(params, MotorParams):
            raise TypeError('params must be a MotorParams')
        if self._integrator == 'fast':
            fast.check_params(params)
        # the waiting command too: it will run, so it must fit the new limit as well
        for label, cmd in (('active', self._drive.active), ('pending', self._drive.pending)):
            if cmd is not None and cmd.amplitude > params.max_voltage:
                raise ParameterError('max_voltage', params.max_voltage,
                                     f'>= the {label} drive amplitude {cmd.amplitude:g} V')
        self._drive.max_voltage = params.max_voltage
        self._params = params

    @property
    def integrator(self):
        """Backend name, ``'fast'`` or ``'reference'``."""
        return self._integrator

    @property
    def max_step(self):
        """Largest fast-integrator step [s]."""
        return self._max_step

    @max_step.setter
    def max_step(self, value):
        allowed = f'>= {fast.DEFAULT_MIN_STEP:g} s and <= {fast.DEFAULT_STICK_STEP:g} s'
        value = _real('max_step', value, allowed)
        if not (math.isfinite(value) and fast.DEFAULT_MIN_STEP <= value
                <= fast.DEFAULT_STICK_STEP):
            raise ParameterError('max_step', value, allowed)
        self._max_step = value

    @property
    def torque_step(self):
        """Largest change of the friction torque between fast-integrator steps [N·m]."""
        return self._torque_step

    @torque_step.setter
    def torque_step(self, value):
        allowed = f'> 0 N·m and <= {fast.MAX_TORQUE_STEP:g} N·m'
        value = _real('torque_step', value, allowed)
        if not (math.isfinite(value) and 0.0 < value <= fast.MAX_TORQUE_STEP):
            raise ParameterError('torque_step', value, allowed)
        self._torque_step = value

    @property
    def drive(self):
        """Drive (:class:`~piezo_motor_ros.drive.Drive`) generating the voltage."""
        return self._drive

    @property
    def time(self):
        """Time [s] the physics (state) has been advanced to."""
        return self._time

    @property
    def state(self):
        """Copy of the state ``[theta_p, omega_p, theta_s, omega_s, z]``."""
        return self._state.copy()

    @property
    def load_torque(self):
        """Load torque on the rotor [N·m], positive opposes forward motion."""
        return self._load

    @load_torque.setter
    def load_torque(self, value):
        self._load = checked_load_torque(value)

    @property
    def enabled(self):
        """Output stage on; when switched off the voltage ramps to 0 V and stays there."""
        return self._enabled

    @enabled.setter
    def enabled(self, on):
        # bool() of any object is a bool: 'false' would switch the output on
        if not isinstance(on, (bool, np.bool_)):
            raise ParameterError('enabled', on, 'True or False',
                                 f"setting 'enabled' = {on!r} has the wrong type "
                                 f'{type(on).__name__}: must be True or False')
        on = bool(on)
        if self._enabled and not on:
            self._drive.abort()
        self._enabled = on

    # ---------------------------------------------------------------- commands
    def command(self, cmd):
        """
        Validate and apply a drive command, at the end of a running sawtooth period.

        Parameters
        ----------
        cmd : DriveCommand
            The new drive setting.

        Returns
        -------
        DriveCommand
            The normalised command.

        Raises
        ------
        DriveError
            If the command is invalid (the drive is unchanged).
        RuntimeError
            If the output is disabled.

        """
        if not self._enabled:
            raise RuntimeError('drive output is disabled: enable it before commanding')
        return self._drive.set_command(cmd)

    def stop(self):
        """Stop at once: ramp to 0 V from the present voltage, forgetting the commands."""
        self._drive.abort()

    def reset(self):
        """
        Bring the motor to rest at angle 0 and the drive to idle; time goes on.

        The drive restarts at the model's own time, so a drive clock that has moved away from
        the physics (e.g. advanced directly through :attr:`drive`) is brought back in line.
        """
        self._state[:] = 0.0
        self._drive.reset(self._time)
        self._hint = None
        self._voltage_end = None

    # ---------------------------------------------------------------- stepping
    def advance(self, t_end, sample_times=None):
        """
        Advance the model to ``t_end`` and sample it.

        Parameters
        ----------
        t_end : float
            Simulated time to reach [s], >= :attr:`time`.
        sample_times : array_like, optional
            Non-decreasing sample times in [time, t_end] [s]; default: only ``t_end``.

        Returns
        -------
        Trajectory
            The samples.

        Raises
        ------
        ValueError
            If ``t_end`` or the sample times are invalid.
        RuntimeError
            If the drive clock is not at the model time (the drive was advanced outside the
            model; :meth:`reset` realigns it).
        FloatingPointError
            If the integration produced a non-finite state or sample.
        Exception
            Whatever the drive or the backend raises. On any error the model, its drive
            included, is left exactly as it was.

        """
        t_start = self._time
        allowed = f'finite and >= the model time {t_start!r} s'
        if isinstance(t_end, (bool, np.bool_)) or not isinstance(t_end, numbers.Real):
            raise ValueError(f't_end = {t_end!r} has the wrong type {type(t_end).__name__}: '
                             f'must be a time [s], {allowed}')
        t_end = float(t_end)
        if not math.isfinite(t_end) or t_end < t_start:
            raise ValueError(f't_end = {t_end!r} s must be {allowed}')
        if self._drive.time != t_start:
            raise RuntimeError(f'the drive clock {self._drive.time!r} s is not at the model '
                               f'time {t_start!r} s (the drive was advanced outside the '
                               'model): reset the model')
        times = np.array([t_end] if sample_times is None else sample_times, dtype=np.float64)
        if times.ndim != 1:
            raise ValueError(f'sample_times must be a 1-D array, got shape {times.shape}')
        # the drive clock moves with the segments, and the drive can fail part-way through
        # the window: snapshot it first, so that any failure below leaves the whole model as
        # it was and the next advance starts from a consistent drive and physics
        drive_before = self._drive.snapshot()
        try:
            segments = self._drive.segments_until(t_end)
            result, hint = self._integrate(segments, times)
            s = result.samples
            # the fast core refuses a non-finite step itself; the reference is checked here,
            # so that no backend hands out (or leaves) a non-finite state
            if self._integrator == 'reference' and not (np.all(np.isfinite(result.state))
                                                        and np.all(np.isfinite(s))):
                raise FloatingPointError(f'the integration from {t_start!r} s to {t_end!r} s '
                                         'produced a non-finite state or sample')
        except Exception:
            self._drive.restore(drive_before)
            raise
        self._state = result.state
        self._time = t_end
        self._hint = hint
        if segments.shape[0]:
            # at a jump (a zero-length segment at the end) a sample shows the voltage before
            # it: so must a later zero-length advance at the same instant
            timed = segments[segments[:, 1] > segments[:, 0]]
            self._voltage_end = float(timed[-1, 3] if timed.shape[0] else segments[0, 2])
        stuck = result.stats.get('stuck_ramp_time', math.nan)
        ramp = result.stats.get('ramp_time', math.nan)
        return Trajectory(times, s[:, COL_VOLTAGE], s[:, COL_THETA_P], s[:, COL_OMEGA_P],
                          s[:, COL_THETA_S], s[:, COL_OMEGA_S], s[:, COL_Z],
                          s[:, COL_FRICTION], t_start, t_end, stuck, ramp, result.stats)

    def _integrate(self, segments, times):
        """Integrate; return the result and the fast backend's next hint (kept on success)."""
        if segments.shape[0] == 0:
            # nothing to advance: every sample is the present instant. The backends check
            # sample times against their segments, so with none the check is made here
            if not np.all(np.isfinite(times)) or np.any(times != self._time):
                raise ValueError(f'sample_times must all be the model time {self._time!r} s '
                                 'in an advance of zero length')
            samples = np.empty((times.size, 7))
            samples[:, COL_VOLTAGE] = (self._drive.voltage_at_clock if self._voltage_end is None
                                       else self._voltage_end)
            samples[:, 1:6] = self._state
            # the friction each backend's own sample at this instant gives
            if self._integrator == 'fast':
                samples[:, COL_FRICTION] = self._hint.get('friction_torque', 0.0) \
                    if self._hint else 0.0
            else:
                samples[:, COL_FRICTION] = reference.friction_of_states(
                    self._params, self._state[np.newaxis, :])[0]
            return IntegrationResult(self._state.copy(), samples,
                                     {'stuck_ramp_time': 0.0, 'ramp_time': 0.0}), self._hint
        if self._integrator == 'fast':
            result = fast.integrate(self._params, self._state, segments, times, self._load,
                                    max_step=self._max_step, torque_step=self._torque_step,
                                    hint=self._hint)
            return result, result.stats
        return reference.integrate(self._params, self._state, segments, times,
                                   self._load), self._hint
