"""
Step-count position controller of the stick-slip motor, free of ROS.

:class:`StepController` turns a target angle and sampled joint angles into drive commands
(:class:`~piezo_motor_ros.drive.DriveCommand`): it counts steps, it does not servo a voltage.
The ROS wrapper (:mod:`piezo_motor_ros.controller_node`) only moves messages in and out.

How a move goes
---------------
The rotor rests at 0 V at a *base* angle. A DC level V twists the stuck stator, and the rotor
with it, by ``dc_gain * V`` (``delta / k_theta`` = 1.0855e-6 rad/V with Table 2), so every
target ``x*`` with ``0 <= x* - base <= dc_gain * max_amplitude`` is reached without another
step: this is the *DC window*. The controller therefore

1. steps (state ``moving``) until the base lands in the DC window, aiming at its middle:
   bursts of N sawtooth cycles at the coarse amplitude far away (N from the error and the
   estimated step, capped by a burst limit that starts at ``first_burst_cycles`` each move
   and grows four-fold after each burst that went as predicted), and near the window a single
   cycle at the amplitude whose predicted step covers the remaining distance;
2. finishes (state ``settling``) with a DC hold ``V = (x* - base) / dc_gain`` and corrects V
   from the measured error until inside ``tolerance``;
3. reports ``settled`` once the error stayed inside ``tolerance`` for ``settle_time``, and keeps
   holding (a disturbance out of the window starts a new correction, which has a
   ``move_timeout`` of its own).

A burst whose feedback shows the rotor past the target by more than the DC window and a step
(the base beyond the window on the far side: a load changed the step) is cut at the end of its
running period, and the move corrects back from rest. A move whose target new soft limits
exclude stops with state ``error``.

The controller never assumes when the driver applied a command: a command that must move the
rotor visibly (every burst, every DC move larger than a few ``rest_band``) is timed from the
first sample that moved (waiting at most ``start_timeout``), and evaluated once its duration
has passed from there and the rotor is at rest (all samples of the last ``rest_time`` within
``rest_band``); other commands wait their duration plus ``command_latency`` and rest.
A sample stamped more than 0.1 s before the previous one starts a new time base (the feedback
source restarted): a running move or hold stops with state ``error``, and later samples and
targets are taken in the new time base.

Step model and estimator
------------------------
A burst of N cycles from rest moves the rotor by ``s(V) N + o(V)`` in its direction: a per-
cycle step s and a start/stop offset o (the first cycle of a forward burst goes farther, of a
backward one less far; measured with the model, o is history- and load-independent while s is
what a load changes). The model-based guess is :class:`StepTable`, simulated with
:class:`~piezo_motor_ros.model.MotorModel` for the coarse frequency and duty at a grid of
amplitudes (N = 1 and N = 3 bursts, both directions, ~30 ms of CPU). Online,
:class:`StepEstimator` fits one scale r per direction, ``d = r s(V) N + o(V)``, by least
squares with exponential forgetting after every complete burst.

Stall
-----
A burst whose displacement in the commanded direction is below ``stall_progress`` times the
unloaded model prediction is a *no-progress* burst; after each one the burst limit shrinks
four-fold (so an overload does not drag the rotor far back), and ``stall_bursts`` of them in a
row stop the move with state ``stalled``. No-progress bursts do not enter the step fit, and the
first target after a stall starts again from the model's step (the load may be gone).

Settings that cannot work are refused (:func:`check_drive`): a step table simulated for
another coarse drive (frequency or duty), amplitudes above the motor's ``max_voltage``, and a
coarse drive whose model step at ``coarse_amplitude`` is not at least 1 % of the stator twist
``dc_gain * coarse_amplitude`` the commanded way in both directions.
"""

import collections
import dataclasses
import math
import numbers

import numpy as np

from piezo_motor_ros.drive import DriveCommand
from piezo_motor_ros.params import default_params, format_value, ParameterError

IDLE = 'idle'
MOVING = 'moving'
SETTLING = 'settling'
SETTLED = 'settled'
STALLED = 'stalled'
ERROR = 'error'
STATES = (IDLE, MOVING, SETTLING, SETTLED, STALLED, ERROR)

#: The command that stops the drive: amplitude 0 ramps to 0 V and idles.
STOP = DriveCommand(0.0, 0.0, 0.0, 1, 0)

# Where the base is aimed inside the DC window, as a fraction of the window, by direction of the
# step. Forward, the middle leaves the largest margin both ways for a step that lands off its
# prediction; backward, the base must pass the target (DC only twists forward), and a quarter
# keeps that overshoot small while a short step costs just one more cycle.
_WINDOW_AIM = {1: 0.5, -1: 0.25}
# Bursts longer than this many cycles aim this much short, so an estimate that is a few percent
# off leaves a little way to go instead of an overshoot.
_LONG_BURST = 10
_APPROACH_MARGIN = 0.03
# A burst without progress that went back by more than this many unloaded steps per cycle was
# dragged by an overload (it is not retried longer).
_DRAGGED = 0.5
# A burst "went as predicted" (its limit may grow) when observed / predicted is in this range.
_CONSISTENT = (0.5, 2.0)
_BURST_GROWTH = 4
# Clip of the estimated step scale: it never plans with a reversed or absurd step.
_SCALE_LIMITS = (0.05, 4.0)
# Forgetting factor of the step estimator per burst, and of the DC gain per DC move.
_FORGET_STEP = 0.3
_FORGET_DC = 0.5
# DC moves smaller than this do not refine the DC gain (their response is too small to weigh).
_DC_LEARN_MIN_V = 20.0
# A rotor that is still moving this long after a command was due is evaluated anyway.
_REST_TIMEOUT = 0.1
# Shortest advance of the model in the offline loop [s]: a few-ulp step of the sample grid
# is no step (and the integrator does not take zero-length windows).
_MIN_ADVANCE = 1e-9
# A DC move counts as visible (timed from its first motion) above this many rest bands.
_VISIBLE = 4.0
# A DC move of more than this many rest bands that shows no motion at all was not applied
# (small ones are left to move_timeout: a DC gain learned too high could hide them).
_DC_UNSEEN = 20.0
# A sample stamped earlier than the previous one by at most this much [s] is a late or repeated
# sample and is ignored; one stamped earlier by more means the feedback source started a new
# time base (a simulator restarted in sim time, /clock reset), and the controller re-bases.
# Larger than any reordering of one publisher's samples (sim_node publishes 10 ms batches),
# small enough that a restart right after the old one started is caught too.
_TIME_BACK_TOLERANCE = 0.1
# A coarse drive can position when its model per-cycle step along the commanded direction is at
# least this fraction of the stator twist per cycle (dc_gain * coarse_amplitude), both ways.
# With Table 2 a symmetric waveform (duty 0.5) gives numerical zero (3e-5 of the twist, either
# sign), the controller already stalls at 0.1 % (duty 0.6, 480 V) and crawls below 1 % (duty
# 0.3 at 640 V, 0.4 %: 3.7 s for 0.01 rad), while duty 0 at 1 kHz steps 44-86 % of the twist.
# 1 % is ten times the stalling level.
_MIN_STEP_FRACTION = 0.01


@dataclasses.dataclass(frozen=True)
class Spec:
    """
    Schema of one controller setting (validation, ROS descriptors, messages).

    Attributes
    ----------
    unit : str
        SI unit ('' for a pure number).
    description : str
        What it does.
    minimum, maximum : float
        Inclusive range.
    type : type
        ``float`` or ``int``.

    """

    unit: str
    description: str
    minimum: float
    maximum: float
    type: type = float  # noqa: A003 (schema field)

    def allowed(self):
        """Describe the allowed range, e.g. ``'>= 0 and <= 10 s'``."""
        unit = f' {self.unit}' if self.unit else ''
        kind = 'an integer ' if self.type is int else ''
        return f'{kind}>= {self.minimum:g} and <= {self.maximum:g}{unit}'


_TWO_PI = 2.0 * math.pi

#: Settings of :class:`ControllerConfig`, by name (the ROS parameter names of the node).
CONFIG_SPECS = collections.OrderedDict((
    ('tolerance', Spec('rad', 'half-width of the target window', 1e-9, 0.1)),
    ('settle_time', Spec('s', 'time inside the window before the move counts as settled',
                         0.0, 10.0)),
    ('coarse_amplitude', Spec('V', 'sawtooth amplitude of the coarse bursts', 1.0, 1e4)),
    ('coarse_frequency', Spec('Hz', 'sawtooth frequency of all bursts', 1.0, 1e5)),
    ('coarse_duty', Spec('1', 'fraction of the period taken by the fall in the forward '
                         'direction (backward bursts use the mirrored waveform)', 0.0, 1.0)),
    ('min_amplitude', Spec('V', 'smallest amplitude of a fine (single-cycle) step', 1.0, 1e4)),
    ('max_amplitude', Spec('V', 'largest amplitude the controller commands (sawtooth or DC '
                           'hold); sets the DC window dc_gain * max_amplitude', 1.0, 1e4)),
    ('max_frequency', Spec('Hz', 'largest drive frequency the controller may command',
                           1.0, 1e5)),
    ('dc_slew_rate', Spec('V/s', 'ramp rate of the driver for DC levels and returns to 0 V '
                          '(must match the driver)', 1.0, 1e9)),
    ('soft_limit_lower', Spec('rad', 'targets below are rejected', -1e6, 1e6)),
    ('soft_limit_upper', Spec('rad', 'targets above are rejected', -1e6, 1e6)),
    ('move_timeout', Spec('s', 'a move (or the correction of a disturbed settled hold) not '
                          'settled after this long stops with error', 0.01, 1e5)),
    ('stall_bursts', Spec('', 'consecutive no-progress bursts that declare a stall', 1, 100,
                          int)),
    ('stall_progress', Spec('1', 'a burst moving less than this fraction of the unloaded '
                            'model prediction made no progress', 0.0, 1.0)),
    ('first_burst_cycles', Spec('', 'burst limit at the start of each move [cycles]', 1,
                                1000000, int)),
    ('max_burst_cycles', Spec('', 'largest burst [cycles]', 1, 1000000, int)),
    ('command_latency', Spec('s', 'usual time for a drive command to take effect (plant time):'
                             ' commands without visible motion are evaluated this long after '
                             'their end', 0.0, 10.0)),
    ('start_timeout', Spec('s', 'longest wait (plant time) for a commanded motion to show '
                           'before the command counts as without effect', 0.001, 100.0)),
    ('rest_time', Spec('s', 'the rotor is at rest when all samples of this long agree within '
                       'rest_band', 0.0, 1.0)),
    ('rest_band', Spec('rad', 'spread of positions that still counts as rest', 0.0, 1e-2)),
))


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    """
    Settings of :class:`StepController` (SI units; see :data:`CONFIG_SPECS`).

    Defaults suit Table 2 of the paper: 480 V coarse bursts at 1 kHz, duty 0 (stick-slip, about
    4.4e-4 rad per cycle), DC window up to 640 V (6.9e-4 rad).
    """

    tolerance: float = 2e-6
    settle_time: float = 0.05
    coarse_amplitude: float = 480.0
    coarse_frequency: float = 1000.0
    coarse_duty: float = 0.0
    min_amplitude: float = 80.0
    max_amplitude: float = 640.0
    max_frequency: float = 2000.0
    dc_slew_rate: float = 1e4
    soft_limit_lower: float = -_TWO_PI
    soft_limit_upper: float = _TWO_PI
    move_timeout: float = 60.0
    stall_bursts: int = 3
    stall_progress: float = 0.1
    first_burst_cycles: int = 50
    max_burst_cycles: int = 2000
    command_latency: float = 0.02
    start_timeout: float = 0.5
    rest_time: float = 0.004
    rest_band: float = 5e-7

    def __post_init__(self):
        """Validate every field and the relations between fields."""
        for name, spec in CONFIG_SPECS.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(name, value, spec.allowed(),
                                     f'controller setting {name!r} = {value!r} has the wrong '
                                     f'type {type(value).__name__}: must be {spec.allowed()}')
            if spec.type is int:
                if not math.isfinite(value) or float(value) != int(value):
                    raise ParameterError(name, value, spec.allowed(),
                                         f'controller setting {name!r} = {value!r} is not a '
                                         f'whole number: must be {spec.allowed()}')
                value = int(value)
            else:
                value = float(value)
            if not (math.isfinite(value) and spec.minimum <= value <= spec.maximum):
                raise ParameterError(name, value, spec.allowed(),
                                     f'controller setting {name!r} = {value!r} is out of '
                                     f'range: must be {spec.allowed()}')
            object.__setattr__(self, name, value)
        self._relation('min_amplitude', 'coarse_amplitude', 'min_amplitude <= coarse_amplitude')
        self._relation('coarse_amplitude', 'max_amplitude',
                       'coarse_amplitude <= max_amplitude')
        self._relation('coarse_frequency', 'max_frequency', 'coarse_frequency <= max_frequency')
        self._relation('first_burst_cycles', 'max_burst_cycles',
                       'first_burst_cycles <= max_burst_cycles')
        if not self.soft_limit_lower < self.soft_limit_upper:
            raise ParameterError('soft_limit_lower, soft_limit_upper',
                                 (self.soft_limit_lower, self.soft_limit_upper),
                                 'soft_limit_lower < soft_limit_upper')

    def _relation(self, low, high, allowed):
        if not getattr(self, low) <= getattr(self, high):
            raise ParameterError(f'{low}, {high}', (getattr(self, low), getattr(self, high)),
                                 allowed, f'controller settings {low} = {getattr(self, low)!r}'
                                 f' and {high} = {getattr(self, high)!r}: must be {allowed}')

    def replace(self, **changes):
        """Return a validated copy with some settings changed."""
        return dataclasses.replace(self, **changes)

    def to_dict(self):
        """Return the settings as a plain dict."""
        return dataclasses.asdict(self)


class TargetError(ValueError):
    """
    A target the controller refuses (not finite, or outside the soft limits).

    Attributes
    ----------
    value : float
        The target [rad].
    allowed : str
        The accepted range.

    """

    def __init__(self, value, allowed, message):
        self.name = 'target'
        self.value = value
        self.allowed = allowed
        super().__init__(message)


class StallLatchedError(TargetError):
    """
    The target of a stalled move, sent again: refused until a stop or another target.

    A stall is latched like a driver fault: a streamed, unchanged goal must not re-arm the
    move, because each new attempt drives against the load again (and an overload drags the
    rotor back a little each time).
    """


# ------------------------------------------------------------------------------ step table
@dataclasses.dataclass(frozen=True)
class StepTable:
    """
    Model-based burst displacements: ``d(N, V) = step(V) N + offset(V)`` per direction.

    Magnitudes are along the direction of the burst (a positive value moves the way the burst
    drives); values between grid amplitudes are interpolated linearly, and 0 V moves nothing.

    Attributes
    ----------
    amplitudes : numpy.ndarray
        Increasing amplitudes [V], starting at 0.
    step : dict
        ``{+1: array, -1: array}`` per-cycle step [rad/cycle].
    offset : dict
        ``{+1: array, -1: array}`` start/stop offset of a burst [rad].
    dc_gain : float
        Rotor angle per DC volt while stuck, ``delta / k_theta`` [rad/V].
    frequency, duty : float
        The drive the table was simulated for [Hz], [1].

    """

    amplitudes: np.ndarray
    step: dict
    offset: dict
    dc_gain: float
    frequency: float
    duty: float

    def per_cycle(self, direction, amplitude):
        """Return the per-cycle step [rad] at ``amplitude`` [V] in ``direction`` (+1/-1)."""
        return float(np.interp(amplitude, self.amplitudes, self.step[direction]))

    def start_offset(self, direction, amplitude):
        """Return the burst offset [rad] at ``amplitude`` [V] in ``direction``."""
        return float(np.interp(amplitude, self.amplitudes, self.offset[direction]))

    def displacement(self, direction, amplitude, cycles, scale=1.0):
        """
        Predict the displacement of a burst along its direction.

        Parameters
        ----------
        direction : int
            +1 or -1.
        amplitude : float
            [V].
        cycles : int
            N >= 1.
        scale : float
            Factor on the per-cycle step (the estimator's correction).

        Returns
        -------
        float
            Displacement magnitude along ``direction`` [rad].

        """
        return (scale * self.per_cycle(direction, amplitude) * cycles
                + self.start_offset(direction, amplitude))

    @classmethod
    def from_model(cls, params=None, frequency=1000.0, duty=0.0, amplitudes=None,
                   load_torque=0.0, settle=0.002):
        """
        Simulate the table with :class:`~piezo_motor_ros.model.MotorModel`.

        For each amplitude and direction, bursts of 1 and 3 cycles from rest give
        ``step = (d3 - d1) / 2`` and ``offset = d1 - step``.

        Parameters
        ----------
        params : MotorParams, optional
            Model parameters (default: Table 2).
        frequency : float
            Sawtooth frequency [Hz].
        duty : float
            Forward duty [1] (backward uses direction -1, the mirrored waveform).
        amplitudes : array_like, optional
            Grid [V]; default 16 points up to ``params.max_voltage``.
        load_torque : float
            Load during the simulation [N·m] (0: the unloaded guess).
        settle : float
            Rest after each burst before the rotor angle is read [s].

        Returns
        -------
        StepTable
            The table.

        """
        from piezo_motor_ros.model import MotorModel  # the compiled core, only when simulating

        params = default_params() if params is None else params
        if amplitudes is None:
            amplitudes = np.linspace(0.0, params.max_voltage, 17)[1:]
        amplitudes = np.asarray(amplitudes, dtype=np.float64)
        model = MotorModel(params, max_frequency=max(frequency, 1.0))
        model.load_torque = load_torque

        def burst(amplitude, direction, cycles):
            model.reset()
            model.advance(model.time + settle)
            start = model.state[2]
            model.command(DriveCommand(float(amplitude), frequency, duty, direction, cycles))
            model.advance(model.time + cycles / frequency + settle)
            return direction * (model.state[2] - start)

        step, offset = {}, {}
        for direction in (1, -1):
            d1 = np.array([burst(a, direction, 1) for a in amplitudes])
            d3 = np.array([burst(a, direction, 3) for a in amplitudes])
            s = 0.5 * (d3 - d1)
            step[direction] = np.concatenate(([0.0], s))
            offset[direction] = np.concatenate(([0.0], d1 - s))
        grid = np.concatenate(([0.0], amplitudes))
        return cls(grid, step, offset, params.delta / params.k_theta, float(frequency),
                   float(duty))


def check_drive(config, table, max_voltage=None):
    """
    Check that the settings can position with the drive their step table describes.

    The table must have been simulated for the settings' coarse drive (``table.frequency ==
    coarse_frequency`` and ``table.duty == coarse_duty``: the steps of another drive say
    nothing about this one), the amplitudes must not exceed the motor's largest voltage (the
    driver refuses such commands), and the table's per-cycle step at ``coarse_amplitude`` must
    go the commanded way in both directions by at least 1 % of the stator twist
    ``dc_gain * coarse_amplitude`` (a waveform that does not stick-slip, e.g. duty 0.5, or a
    frequency at which backward bursts go forward, cannot position).

    Parameters
    ----------
    config : ControllerConfig
        The settings.
    table : StepTable
        The model-based step table of the settings' coarse drive.
    max_voltage : float, optional
        Largest drive amplitude of the motor [V] (default: the table's top amplitude, which
        :meth:`StepTable.from_model` puts at the model's ``max_voltage``).

    Raises
    ------
    ParameterError
        Naming the settings, their values and what the table computed; for a table of
        another drive, ``coarse_frequency, coarse_duty`` with the settings' and the table's
        values.

    """
    # First: every later check reads the table's steps, which are only those of this drive if
    # the table was simulated for it (a table kept from the previous coarse drive is not).
    if (table.frequency, table.duty) != (config.coarse_frequency, config.coarse_duty):
        allowed = (f'coarse_frequency = {table.frequency:g} Hz and coarse_duty = '
                   f'{table.duty:g} (the drive the step table was simulated for)')
        raise ParameterError(
            'coarse_frequency, coarse_duty', (config.coarse_frequency, config.coarse_duty),
            allowed,
            f'coarse drive coarse_frequency = {config.coarse_frequency:g} Hz, coarse_duty = '
            f'{config.coarse_duty:g} does not match the step table, simulated for '
            f'coarse_frequency = {table.frequency:g} Hz, coarse_duty = {table.duty:g}: must '
            f'be {allowed}, or pass the table of this drive (StepTable.from_model(frequency='
            f'{config.coarse_frequency:g}, duty={config.coarse_duty:g}))')
    top = float(table.amplitudes[-1]) if max_voltage is None else float(max_voltage)
    # min <= coarse <= max_amplitude already holds: the names of all that are too high
    high = [n for n in ('min_amplitude', 'coarse_amplitude', 'max_amplitude')
            if getattr(config, n) > top]
    if high:
        values = ', '.join(f'{n} = {getattr(config, n):g} V' for n in high)
        raise ParameterError(', '.join(high + ['max_voltage']),
                             tuple(getattr(config, n) for n in high) + (top,),
                             f'<= max_voltage = {top:g} V',
                             f'{values} {"is" if len(high) == 1 else "are"} above the motor\'s '
                             f'max_voltage = {top:g} V (the driver refuses larger amplitudes): '
                             f'must be <= {top:g} V')
    a = config.coarse_amplitude
    twist = table.dc_gain * a
    need = _MIN_STEP_FRACTION * twist
    forward = table.per_cycle(1, a)
    backward = -table.per_cycle(-1, a)  # signed: a working backward step is negative
    if not (forward >= need and backward <= -need):
        allowed = (f'per-cycle steps >= {need:.3g} rad forward and <= {-need:.3g} rad '
                   f'backward ({100 * _MIN_STEP_FRACTION:g} % of the stator twist {twist:.3g} '
                   f'rad at {a:g} V)')
        raise ParameterError(
            'coarse_frequency, coarse_duty, coarse_amplitude',
            (config.coarse_frequency, config.coarse_duty, a), allowed,
            f'coarse drive coarse_frequency = {config.coarse_frequency:g} Hz, coarse_duty = '
            f'{config.coarse_duty:g}, coarse_amplitude = {a:g} V cannot position: its model '
            f'per-cycle step is {forward:+.3g} rad forward and {backward:+.3g} rad backward; '
            f'allowed: {allowed}')


# ------------------------------------------------------------------------------ estimator
class StepEstimator:
    """
    Online correction of a :class:`StepTable`: one step scale per direction, and the DC gain.

    The scale r of direction s is the least-squares fit of ``d - o(V) = r s(V) N`` over the
    observed bursts, each older burst weighted down by the forgetting factor; a prior of one
    coarse cycle at r = 1 makes the first move start from the model's guess.

    Parameters
    ----------
    table : StepTable
        The model-based guess.
    reference_amplitude : float
        Amplitude whose per-cycle step sets the prior's weight [V].

    """

    def __init__(self, table, reference_amplitude):
        self._table = table
        self._reference = float(reference_amplitude)
        self.reset()

    @property
    def table(self):
        """Return the model-based :class:`StepTable`."""
        return self._table

    def reset(self):
        """Forget every observation: back to the model-based guess."""
        self.reset_steps()
        g = self._table.dc_gain
        self._dc_sxx = 100.0 ** 2
        self._dc_sxy = self._dc_sxx * g

    def reset_steps(self):
        """Forget the observed bursts (not the DC gain): back to the model's step guess."""
        self._sxy = {}
        self._sxx = {}
        self._count = {1: 0, -1: 0}
        for direction in (1, -1):
            w = self._table.per_cycle(direction, self._reference) ** 2
            self._sxx[direction] = w
            self._sxy[direction] = w

    def observed(self, direction):
        """Return the number of bursts observed in ``direction``."""
        return self._count[direction]

    def scale(self, direction):
        """Return the fitted step scale of ``direction`` (clipped to a sane range)."""
        r = self._sxy[direction] / self._sxx[direction]
        return min(max(r, _SCALE_LIMITS[0]), _SCALE_LIMITS[1])

    def predict(self, direction, amplitude, cycles):
        """Return the expected displacement of a burst along ``direction`` [rad]."""
        return self._table.displacement(direction, amplitude, cycles, self.scale(direction))

    def per_cycle(self, direction, amplitude):
        """Return the expected per-cycle step at ``amplitude`` in ``direction`` [rad]."""
        return self.scale(direction) * self._table.per_cycle(direction, amplitude)

    def update(self, direction, amplitude, cycles, observed):
        """
        Add one complete burst.

        Parameters
        ----------
        direction : int
            +1 or -1.
        amplitude : float
            [V].
        cycles : int
            N.
        observed : float
            Measured displacement along ``direction`` [rad].

        """
        x = self._table.per_cycle(direction, amplitude) * cycles
        y = observed - self._table.start_offset(direction, amplitude)
        self._sxx[direction] = _FORGET_STEP * self._sxx[direction] + x * x
        self._sxy[direction] = _FORGET_STEP * self._sxy[direction] + x * y
        self._count[direction] += 1

    @property
    def dc_gain(self):
        """Return the rotor angle per DC volt [rad/V] (model value refined by DC moves)."""
        g = self._dc_sxy / self._dc_sxx
        g0 = self._table.dc_gain
        return min(max(g, 0.5 * g0), 2.0 * g0)

    def update_dc(self, dv, dx):
        """Add one DC move of ``dv`` [V] that moved the rotor by ``dx`` [rad]."""
        self._dc_sxx = _FORGET_DC * self._dc_sxx + dv * dv
        self._dc_sxy = _FORGET_DC * self._dc_sxy + dv * dx


# ------------------------------------------------------------------------------ controller
@dataclasses.dataclass(frozen=True)
class ControllerStatus:
    """
    What the controller reports.

    Attributes
    ----------
    state : str
        One of :data:`STATES`.
    target : float
        Target [rad] (NaN when none).
    position : float
        Last measured joint angle [rad] (NaN before any).
    error : float
        ``target - position`` [rad] (NaN when either is missing).
    steps_commanded : int
        Sawtooth cycles commanded for the current move.
    bursts : int
        Bursts commanded for the current move.
    progress : float
        Distance covered towards the target since the move started [rad].
    dc_level : float
        DC hold commanded now [V] (0 when none).
    step_forward, step_backward : float
        Estimated per-cycle step at the coarse amplitude [rad].
    elapsed : float
        Plant time since the move started [s] (NaN when none).
    message : str
        Human-readable explanation of the state.
    stamp : float
        Plant time of the last sample [s] (NaN before any).

    """

    state: str
    target: float
    position: float
    error: float
    steps_commanded: int
    bursts: int
    progress: float
    dc_level: float
    step_forward: float
    step_backward: float
    elapsed: float
    message: str
    stamp: float


@dataclasses.dataclass
class _Pending:
    """A command whose effect is awaited."""

    kind: str  # 'burst', 'dc' or 'stop'
    t_cmd: float
    duration: float  # from the start of its effect to its end [s]
    expect_motion: bool
    x_cmd: float
    base: float = 0.0
    direction: int = 1
    amplitude: float = 0.0
    cycles: int = 0
    v_from: float = 0.0
    v_to: float = 0.0
    t_motion: float = None  # sample time just before the first motion was seen


class StepController:
    """
    Step-count position controller (see the module documentation for the strategy).

    Feed it every joint sample with :meth:`update`; it returns the drive command to send, or
    None. Time is the plant's (the sample stamps), so it runs the same in real and simulated
    time.

    Parameters
    ----------
    config : ControllerConfig, optional
        Settings (default: :class:`ControllerConfig`).
    table : StepTable, optional
        Model-based step guess; default simulated from Table 2 for the coarse drive.

    Raises
    ------
    ParameterError
        If the table is not that of the coarse drive of the settings, or says the settings
        cannot position (:func:`check_drive`).

    """

    def __init__(self, config=None, table=None):
        self._config = ControllerConfig() if config is None else config
        if not isinstance(self._config, ControllerConfig):
            raise TypeError('config must be a ControllerConfig')
        if table is None:
            table = StepTable.from_model(frequency=self._config.coarse_frequency,
                                         duty=self._config.coarse_duty)
        check_drive(self._config, table)
        self._estimator = StepEstimator(table, self._config.coarse_amplitude)
        self._state = IDLE
        self._message = 'no target yet'
        self._target = math.nan
        self._t = math.nan
        self._t_prev = math.nan
        self._x = math.nan
        self._window = collections.deque()
        self._pending = None
        self._phase = None
        self._v_hold = 0.0
        self._new_move = False
        self._stopping = False
        self._stop_target = math.nan
        self._begin_move_counters()

    # ------------------------------------------------------------------ settings
    @property
    def config(self):
        """
        Get or set the :class:`ControllerConfig` (a new one applies at once).

        Setting it is :meth:`configure` without the returned command: use that to learn the
        stop to send when the new soft limits exclude the running move's target.
        """
        return self._config

    @config.setter
    def config(self, config):
        self.configure(config)

    def configure(self, config, table=None):
        """
        Apply new settings, and a new step table with them if given, at once.

        Parameters
        ----------
        config : ControllerConfig
            The settings.
        table : StepTable, optional
            New model-based guess; it forgets the learned steps. Required when
            ``coarse_frequency`` or ``coarse_duty`` changes: the table in use belongs to the
            old coarse drive.

        Returns
        -------
        DriveCommand or None
            The stop to send when the new soft limits exclude the target of the running move
            (which then ends with state ``error``).

        Raises
        ------
        TypeError
            If ``config`` is not a :class:`ControllerConfig`.
        ParameterError
            If the step table (the new one, else the one in use) is not that of the new
            coarse drive, or says the settings cannot position (:func:`check_drive`); nothing
            changes then.

        """
        if not isinstance(config, ControllerConfig):
            raise TypeError('config must be a ControllerConfig')
        # Without a new table the one in use must fit the new settings: check_drive refuses it
        # when the coarse drive changed (its steps are those of the old drive).
        check_drive(config, self._estimator.table if table is None else table)
        self._config = config
        if table is not None:
            self._estimator = StepEstimator(table, config.coarse_amplitude)
        # a move must not go on to a target the new limits forbid (nor hold it)
        if self._state in (MOVING, SETTLING, SETTLED):
            lower, upper = config.soft_limit_lower, config.soft_limit_upper
            if not lower <= self._target <= upper:
                name, limit = (('soft_limit_upper', upper) if self._target > upper
                               else ('soft_limit_lower', lower))
                return self.fault(f'move to {self._target:.9g} rad stopped: the target is '
                                  f'outside the new soft limit {name} = {limit:g} rad')
            if self._v_hold > config.max_amplitude:
                # the hold must come down to the new limit: plan again (at once, or after the
                # running command), which finishes inside the new, narrower DC window
                if self._state == SETTLED:
                    self._t_clock = self._t
                self._state = SETTLING if self._state == SETTLED else self._state
                if self._pending is None:
                    self._phase = 'plan'
                self._message = (f'max_amplitude lowered to {config.max_amplitude:g} V, below '
                                 f'the DC hold at {self._v_hold:.4g} V: re-planning')
        return None

    @property
    def estimator(self):
        """Return the :class:`StepEstimator` (step scales and DC gain learned so far)."""
        return self._estimator

    def set_table(self, table):
        """
        Replace the model-based guess (e.g. after a change of the coarse drive).

        Raises
        ------
        ParameterError
            If the table is not that of the settings' coarse drive, or says the settings
            cannot position (:func:`check_drive`).

        """
        check_drive(self._config, table)
        self._estimator = StepEstimator(table, self._config.coarse_amplitude)

    @property
    def state(self):
        """Return the state, one of :data:`STATES`."""
        return self._state

    @property
    def target(self):
        """Return the target [rad] (NaN when none)."""
        return self._target

    @property
    def position(self):
        """Return the last measured joint angle [rad] (NaN before any sample)."""
        return self._x

    @property
    def dc_level(self):
        """Return the DC level commanded now [V]."""
        return self._v_hold

    @property
    def dc_window(self):
        """Return the largest distance above the base that a DC hold reaches [rad]."""
        return self._estimator.dc_gain * self._config.max_amplitude

    def status(self):
        """Return a :class:`ControllerStatus` snapshot."""
        c = self._config
        err = self._target - self._x
        elapsed = (self._t - self._t_start) if math.isfinite(self._t_start) else math.nan
        return ControllerStatus(
            self._state, self._target, self._x, err, self._steps, self._bursts,
            self._progress(), self._v_hold,
            self._estimator.per_cycle(1, c.coarse_amplitude),
            self._estimator.per_cycle(-1, c.coarse_amplitude), elapsed, self._message,
            self._t)

    # ------------------------------------------------------------------ commands
    def check_target(self, target):
        """
        Validate a target.

        Parameters
        ----------
        target : float
            Joint angle [rad].

        Returns
        -------
        float
            The target.

        Raises
        ------
        TargetError
            If it is not a real number (a bool or a string is refused), not finite or outside
            ``[soft_limit_lower, soft_limit_upper]``.

        """
        c = self._config
        allowed = f'>= {c.soft_limit_lower:g} and <= {c.soft_limit_upper:g} rad (soft limits)'
        # bool is an int subclass: True for a target is a mistake, not a move to 1 rad; and a
        # string is not parsed (a typo must not become a move)
        if isinstance(target, bool) or not isinstance(target, numbers.Real):
            raise TargetError(target, allowed,
                              f'target {format_value(target)} has the wrong type '
                              f'{type(target).__name__}: must be a number {allowed}')
        try:
            value = float(target)
        except OverflowError:
            # an int beyond the float range lies outside any soft limit
            raise TargetError(target, allowed,
                              f'target {format_value(target)} rad is outside the soft limits'
                              f' [{c.soft_limit_lower:g}, {c.soft_limit_upper:g}] rad '
                              f'(parameters soft_limit_lower, soft_limit_upper): rejected'
                              ) from None
        if not math.isfinite(value):
            raise TargetError(value, allowed, f'target {value!r} rad is not finite: must be '
                              f'{allowed}')
        if not c.soft_limit_lower <= value <= c.soft_limit_upper:
            raise TargetError(value, allowed, f'target {value!r} rad is outside the soft limits'
                              f' [{c.soft_limit_lower:g}, {c.soft_limit_upper:g}] rad '
                              f'(parameters soft_limit_lower, soft_limit_upper): rejected')
        return value

    def set_target(self, target):
        """
        Start a move to ``target``, or retarget the running one at once.

        A target within ``tolerance / 2`` of the present one during a move is ignored (a
        streamed ``joint_command`` must not restart the move); after an error or a stop the
        same target starts a new attempt. After a stall the same target is refused
        (:class:`StallLatchedError`) until :meth:`stop` or a different target: the stall is
        latched.

        Parameters
        ----------
        target : float
            Joint angle [rad].

        Returns
        -------
        DriveCommand or None
            A stop to send now when a burst is running (the new plan follows at rest).

        Raises
        ------
        TargetError
            If the target is refused (the running move goes on unchanged); a
            :class:`StallLatchedError` for the target of a stalled move.

        """
        value = self.check_target(target)
        active = self._state in (MOVING, SETTLING, SETTLED)
        same = abs(value - self._target) <= 0.5 * self._config.tolerance
        if active and same:
            return None
        if self._state == STALLED and same:
            raise StallLatchedError(
                value, 'a target other than the stalled one, or the same after a stop',
                f'target {value:.9g} rad is the one that stalled: ignored (the stall is latched; '
                f'stop, or send another target, to try again)')
        if self._state == STALLED:
            # The fit describes the load that stalled (or one it outgrew); the load may be gone
            # now, and planning the new move with the stalled step would overshoot it.
            self._estimator.reset_steps()
        self._target = value
        self._state = MOVING
        self._stopping = False  # a stop still settling becomes this move's first wait
        self._message = f'moving to {value:.9g} rad'
        self._begin_move_counters()
        self._new_move = True
        cmd = None
        p = self._pending
        if p is not None and p.kind == 'burst':
            # cut the running burst at the end of its period, then plan from rest
            cmd = STOP
            self._pending = _Pending('stop', self._t, 1.0 / self._config.coarse_frequency,
                                     False, self._x)
        elif p is None:
            self._phase = 'plan'
        return cmd

    def stop(self):
        """
        Stop driving now (0 V) and forget the target.

        The state becomes ``idle`` at once; :attr:`stopping` stays true until the rotor is at
        rest after the stop (the running period and the ramp to 0 V), when the message tells
        where it stopped.

        Returns
        -------
        DriveCommand
            The stop command to send.

        """
        target = self._target
        self._halt(IDLE, f'stopping by request at {self._x:.9g} rad', wait=True)
        self._stop_target = target
        self._target = math.nan
        if self._pending is not None:
            self._stopping = True
        else:
            self._stop_done()
        return STOP

    @property
    def stopping(self):
        """Return True from a stop request until the rotor is at rest."""
        return self._stopping

    def stop_wait_expired(self):
        """Give up waiting for rest after a stop: report the last position, still moving."""
        if self._stopping:
            self._stopping = False
            self._pending = None
            self._message = (f'stopped by request; not at rest yet, last at {self._x:.9g} rad '
                             f'(stamp {self._t:.6f} s)')

    def _stop_done(self):
        self._stopping = False
        self._pending = None
        if not math.isfinite(self._x):
            self._message = 'stopped by request (no position known)'
            return
        self._message = f'stopped by request at {self._x:.9g} rad'
        if math.isfinite(self._stop_target):
            self._message += (f' (target {self._stop_target:.9g} rad, error '
                              f'{self._stop_target - self._x:.3g} rad)')

    def fault(self, message):
        """
        Stop driving because of a fault outside the controller (e.g. stale feedback).

        Parameters
        ----------
        message : str
            What went wrong.

        Returns
        -------
        DriveCommand
            The stop command to send.

        """
        self._halt(ERROR, message)
        return STOP

    def _halt(self, state, message, wait=False):
        # The stop sent with it lets the running period finish and ramps the hold to 0 V:
        # that is awaited like a command (a 'stop'), so that a new target plans from a rotor
        # at rest, not from one still on its way down (wait=True waits for rest even when
        # nothing runs, as a stop request reports where the rotor came to rest).
        c = self._config
        running = self._pending is not None and self._pending.kind in ('burst', 'stop')
        duration = (1.0 / c.coarse_frequency if running else 0.0) + self._v_hold / c.dc_slew_rate
        self._stopping = False
        self._state = state
        self._message = message
        self._pending = None
        if math.isfinite(self._t) and (wait or duration > 0.0):
            self._pending = _Pending('stop', self._t, duration, False, self._x)
        self._phase = None
        self._v_hold = 0.0

    # ------------------------------------------------------------------ feedback
    def update(self, t, position):
        """
        Take one joint sample and decide.

        Parameters
        ----------
        t : float
            Plant time of the sample [s]. Samples not later than the previous one are ignored,
            unless more than 0.1 s earlier: that is a new time base of the feedback source
            (e.g. a simulator restarted), which stops a move with state ``error`` and is
            taken from then on.
        position : float
            Joint angle [rad].

        Returns
        -------
        DriveCommand or None
            The command to send now, if any.

        """
        t = float(t)
        x = float(position)
        if not (math.isfinite(t) and math.isfinite(x)):
            if self._state in (MOVING, SETTLING, SETTLED):
                return self.fault(f'non-finite joint sample (t={t!r} s, position={x!r} rad)')
            return None
        back = math.isfinite(self._t) and t < self._t - _TIME_BACK_TOLERANCE
        if math.isfinite(self._t) and t <= self._t and not back:
            return None
        if back:
            return self._time_went_back(t, x)
        self._t_prev = self._t
        self._t, self._x = t, x
        self._remember(t, x)
        if self._stopping and self._ready():
            self._stop_done()
        if self._state not in (MOVING, SETTLING, SETTLED):
            return None
        if self._new_move:
            self._new_move = False
            self._t_start = t
            self._t_clock = t
            self._x_start = x
        c = self._config
        if self._state != SETTLED and t - self._t_clock > c.move_timeout:
            what = 'move' if self._t_clock == self._t_start else 'correction of the settled hold'
            self._halt(ERROR, f'{what} timed out after {t - self._t_clock:.3g} s (move_timeout '
                       f'{c.move_timeout:g} s), error {self._target - x:.3g} rad')
            return STOP
        cmd = None
        if self._pending is not None:
            if self._regressing():
                return self._abort_burst()
            if self._passed_target():
                return self._cut_burst()
            if not self._ready():
                return None
            cmd = self._evaluate()
            if cmd is not None:
                return cmd
        if self._phase == 'hold':
            cmd = self._hold()
            if self._phase != 'plan':
                return cmd
        if self._phase == 'plan':
            cmd = self._plan()
        return cmd

    def _time_went_back(self, t, x):
        # A new time base: what was timed in the old one (the rest window, the running move)
        # means nothing in the new one, and neither does the drive state the controller
        # assumed (a restarted simulator idles at 0 V).
        old = self._t
        self._t_prev = math.nan
        self._t, self._x = t, x
        self._window.clear()
        self._remember(t, x)
        jump = (f'joint sample time went back from {old:.6g} s to {t:.6g} s (feedback source '
                f'restarted?)')
        if self._state in (MOVING, SETTLING, SETTLED):
            target = self._target
            self._t_start = self._t_clock = math.nan
            self._x_start = math.nan
            self._halt(ERROR, f'{jump}: move to {target:.9g} rad stopped, drive off; send the '
                       f'target again')
            return STOP
        if self._pending is not None:
            # a stop still settling waits for rest in the new time base
            self._pending.t_cmd = t
            self._pending.t_motion = None
        return None

    def _remember(self, t, x):
        w = self._window
        w.append((t, x))
        horizon = t - self._config.rest_time
        while len(w) > 2 and w[1][0] <= horizon:
            w.popleft()

    def _at_rest(self):
        w = self._window
        if len(w) < 2 or w[-1][0] - w[0][0] < self._config.rest_time:
            return False
        xs = [x for _, x in w]
        return max(xs) - min(xs) <= self._config.rest_band

    def _ready(self):
        p = self._pending
        c = self._config
        t = self._t
        if p.expect_motion:
            if p.t_motion is None:
                if abs(self._x - p.x_cmd) > c.rest_band:
                    # it began after the previous sample
                    p.t_motion = self._t_prev if math.isfinite(self._t_prev) else p.t_cmd
                elif t - p.t_cmd >= c.start_timeout + self._unseen_ramp(p):
                    return True  # no effect: evaluated as such
                else:
                    return False
            t_end = max(p.t_motion, p.t_cmd) + p.duration
        else:
            t_end = p.t_cmd + p.duration + c.command_latency
        if t < t_end:
            return False
        return self._at_rest() or t >= t_end + _REST_TIMEOUT

    def _unseen_ramp(self, p):
        # A DC level is reached along a ramp, and the rotor moves by rest_band (visibly) only
        # after rest_band / (dc_gain * dc_slew_rate) of it (0.46 s at 1 V/s): that long is
        # added to start_timeout before a DC move counts as without effect.
        if p.kind != 'dc':
            return 0.0
        c = self._config
        return min(p.duration, c.rest_band / (self._estimator.dc_gain * c.dc_slew_rate))

    def _regressing(self):
        p = self._pending
        if p.kind != 'burst':
            return False
        # Inside a cycle the rotor swings by up to the stator twist around its path; a rotor
        # farther back than that plus two steps is being dragged backwards by an overload.
        c = self._config
        limit = (self._estimator.dc_gain * c.max_amplitude
                 + 2.0 * self._estimator.table.per_cycle(p.direction, c.coarse_amplitude))
        return p.direction * (self._x - p.base) < -limit

    def _passed_target(self):
        p = self._pending
        # only a burst still running by its timing is cut: a finished one is evaluated (and
        # teaches the estimator its larger step) as usual
        if p.kind != 'burst' or p.t_motion is None:
            return False
        if self._t >= max(p.t_motion, p.t_cmd) + p.duration:
            return False
        # The base (where the rotor rests at 0 V) lies between the rotor and the rotor less the
        # stator twist (at most dc_gain * max_amplitude = the DC window), and a burst ends well
        # when it lands between the target and one window below. A rotor past the target by
        # more than a window and a step (margin for the swing of the slip) has put the base
        # beyond that on the far side, either way of burst: it overshoots (a load changed the
        # step, or the estimate was wrong).
        c = self._config
        limit = (self._estimator.dc_gain * c.max_amplitude
                 + self._estimator.table.per_cycle(p.direction, c.coarse_amplitude))
        return p.direction * (self._x - self._target) > limit

    def _cut_burst(self):
        p = self._pending
        c = self._config
        # Stop at the end of the running period, as a retarget does; the plan from rest then
        # corrects back. An incomplete burst teaches the estimator nothing.
        self._pending = _Pending('stop', self._t, 1.0 / c.coarse_frequency, False, self._x)
        self._message = (f'burst {self._bursts} cut: the rotor passed the target by '
                         f'{p.direction * (self._x - self._target):.3g} rad (load changed?)')
        return STOP

    def _abort_burst(self):
        p = self._pending
        c = self._config
        self._no_progress += 1
        self._cap = max(1, self._cap // _BURST_GROWTH)
        self._retry_cycles = 1  # dragged back: a longer burst would drag it farther
        moved = p.direction * (self._x - p.base)
        if self._no_progress >= c.stall_bursts:
            self._halt(STALLED, self._stall_message(
                f'burst of {p.cycles} cycles cut after moving {moved:.3g} rad backwards'))
            return STOP
        self._pending = _Pending('stop', self._t, 1.0 / c.coarse_frequency, False, self._x)
        self._message = (f'burst {self._bursts} cut: the rotor went {moved:.3g} rad the wrong '
                         f'way (overload?)')
        return STOP

    def _stall_message(self, last):
        return (f'stalled: {self._no_progress} bursts in a row without progress ({last}); '
                f'progress {self._progress():.6g} rad, error {self._target - self._x:.3g} rad')

    def _evaluate(self):
        p = self._pending
        self._pending = None
        self._phase = 'plan'
        c = self._config
        if p.kind == 'dc':
            expected = self._estimator.dc_gain * abs(p.v_to - p.v_from)
            if p.t_motion is None and expected > _DC_UNSEEN * c.rest_band:
                # A DC level twists the stuck stator, and the rotor with it: no motion at all
                # means the driver did not apply it (output disabled, commands not arriving)
                # or the feedback is stuck. Going on would plan from a hold that is not there
                # (and teach the step fit nonsense): stop.
                return self.fault(
                    f'DC hold {p.v_from:.4g} -> {p.v_to:.4g} V ({expected:.3g} rad expected) '
                    f'moved nothing within start_timeout {c.start_timeout:g} s: the driver did '
                    f'not apply it (output disabled?) or the feedback is stuck; move to '
                    f'{self._target:.9g} rad stopped')
            dv = p.v_to - p.v_from
            if abs(dv) >= _DC_LEARN_MIN_V:
                self._estimator.update_dc(dv, self._x - p.x_cmd)
            return None
        if p.kind != 'burst':
            return None
        observed = p.direction * (self._x - p.base)
        predicted = self._estimator.predict(p.direction, p.amplitude, p.cycles)
        nominal = self._estimator.table.displacement(p.direction, p.amplitude, p.cycles)
        if observed < c.stall_progress * nominal:
            # Not learned: a burst that made no progress (an overload, the rotor dragged back)
            # says nothing about the step scale of a move that can progress, and fitting it
            # would leave the clipped scale 0.05 for the next move (20 times too many cycles
            # once the load is gone). The burst limit shrinks, and a stall ends the move.
            self._no_progress += 1
            self._cap = max(1, self._cap // _BURST_GROWTH)
            # A burst from rest starts with a cycle that a load shortens far more than the
            # cycles after it (Table 2, 480 V backward: at half the stall torque one cycle
            # from rest nets 1.3e-5 rad, 6 % of its unloaded 2.05e-4 rad, and each further
            # cycle 2.19e-4 rad; at 0.8 of it the first cycle goes 9.8e-5 rad, 0.22 of an
            # unloaded step, the wrong way and each further one 8.8e-5 rad the right way): a
            # short burst without progress proves no stall, so the retry is four times as
            # long (a retry that overshoots is cut, _passed_target). Not after a burst that
            # went back by more than half a step per cycle: that is an overload dragging the
            # rotor (at twice the stall torque a step per cycle), and a longer retry would
            # only drag it farther (measured: 4.7 times farther by the stall).
            dragged = observed < -_DRAGGED * p.cycles * self._estimator.table.per_cycle(
                p.direction, p.amplitude)
            self._retry_cycles = (1 if dragged
                                  else min(c.max_burst_cycles, _BURST_GROWTH * p.cycles))
            if self._no_progress >= c.stall_bursts:
                still = (f', no motion at all within start_timeout {c.start_timeout:g} s: '
                         'driver output disabled?' if p.t_motion is None else '')
                self._halt(STALLED, self._stall_message(
                    f'last burst of {p.cycles} cycles moved {observed:.3g} rad, '
                    f'{nominal:.3g} rad expected unloaded{still}'))
                return STOP
        else:
            self._estimator.update(p.direction, p.amplitude, p.cycles, observed)
            self._no_progress = 0
            self._retry_cycles = 1
            if predicted > 0 and _CONSISTENT[0] <= observed / predicted <= _CONSISTENT[1]:
                self._cap = min(c.max_burst_cycles, self._cap * _BURST_GROWTH)
        return None

    def _hold(self):
        c = self._config
        err = self._target - self._x
        if abs(err) <= c.tolerance:
            if self._state == SETTLING and self._t - self._t_in >= c.settle_time:
                self._state = SETTLED
                self._message = (f'settled at {self._x:.9g} rad, error {err:.3g} rad, after '
                                 f'{self._t - self._t_start:.4g} s')
            return None
        if self._state == SETTLED:
            # a disturbance of the settled hold: its correction gets a move_timeout of its own
            # (the hold may have lasted longer than move_timeout)
            self._t_clock = self._t
        self._state = SETTLING
        self._message = f'left the window (error {err:.3g} rad): correcting'
        self._phase = 'plan'
        return None

    # ------------------------------------------------------------------ planning
    def _plan(self):
        c = self._config
        x = self._x
        err = self._target - x
        # (a hold above max_amplitude, which was lowered under it, must come down first)
        if abs(err) <= c.tolerance and self._v_hold <= c.max_amplitude:
            self._phase = 'hold'
            self._t_in = self._t
            if self._state == MOVING:
                self._state = SETTLING
                self._message = f'inside the window (error {err:.3g} rad): settling'
            return None
        gain = self._estimator.dc_gain
        if self._v_hold > 0.0:
            v_new = self._v_hold + err / gain
            if 0.0 <= v_new <= c.max_amplitude:
                return self._send_dc(v_new)
        base = x - gain * self._v_hold
        gap = self._target - base
        window = gain * c.max_amplitude
        if 0.0 < gap <= window:
            return self._send_dc(gap / gain)
        direction = 1 if gap > window else -1
        distance = gap - _WINDOW_AIM[direction] * window
        cycles, amplitude = self._choose_burst(direction, abs(distance))
        return self._send_burst(direction, amplitude, cycles, base)

    def _choose_burst(self, direction, distance):
        c = self._config
        est = self._estimator
        v_c = c.coarse_amplitude
        if distance <= est.predict(direction, v_c, 1):
            if self._no_progress:
                # the retry of a burst without progress: longer, at the coarse amplitude (see
                # _evaluate); the DC finish takes up what it overshoots
                return self._retry_cycles, v_c
            # near: one cycle at the amplitude whose predicted step covers the distance
            grid = np.linspace(c.min_amplitude, v_c, 97)
            pred = np.array([est.predict(direction, v, 1) for v in grid])
            return 1, float(grid[int(np.argmin(np.abs(pred - distance)))])
        step = est.per_cycle(direction, v_c)
        # clipped well above any burst limit: an absurd distance (a finite but huge sample)
        # must give the longest burst, not an infinite cycle count
        exact = min((distance - est.table.start_offset(direction, v_c)) / step,
                    4.0 * c.max_burst_cycles + _LONG_BURST)
        if exact > _LONG_BURST:
            cycles = int(math.floor(exact * (1.0 - _APPROACH_MARGIN)))
        else:
            cycles = int(round(exact))
        if not est.observed(direction):
            # the very first burst this way trusts the model guess only half-way (a load
            # would make it go too far, or not far enough)
            cycles = int(math.ceil(cycles / 2))
        cycles = max(1, min(cycles, self._cap))
        if self._no_progress:
            cycles = max(cycles, self._retry_cycles)
        return cycles, v_c

    def _send_dc(self, level):
        c = self._config
        level = min(max(level, 0.0), c.max_amplitude)
        ramp = abs(level - self._v_hold) / c.dc_slew_rate
        visible = self._estimator.dc_gain * abs(level - self._v_hold) > _VISIBLE * c.rest_band
        self._pending = _Pending('dc', self._t, ramp, visible, self._x, v_from=self._v_hold,
                                 v_to=level)
        self._v_hold = level
        self._phase = None
        self._state = SETTLING
        self._message = (f'finishing with a DC hold at {level:.4g} V (error '
                         f'{self._target - self._x:.3g} rad)')
        return DriveCommand(level, 0.0, 0.0, 1, 0)

    def _send_burst(self, direction, amplitude, cycles, base):
        c = self._config
        f = c.coarse_frequency
        duration = self._v_hold / c.dc_slew_rate + cycles / f
        self._pending = _Pending('burst', self._t, duration, True, self._x, base, direction,
                                 amplitude, cycles)
        self._v_hold = 0.0
        self._phase = None
        self._state = MOVING
        self._steps += cycles
        self._bursts += 1
        self._message = (f'burst {self._bursts}: {cycles} cycles at {amplitude:.4g} V '
                         f'{"forward" if direction > 0 else "backward"} (error '
                         f'{self._target - self._x:.3g} rad)')
        return DriveCommand(amplitude, f, c.coarse_duty, direction, cycles)

    # ------------------------------------------------------------------ bookkeeping
    def _begin_move_counters(self):
        self._steps = 0
        self._bursts = 0
        self._no_progress = 0
        self._retry_cycles = 1
        self._cap = self._config.first_burst_cycles
        self._t_start = math.nan
        self._t_clock = math.nan  # start of the move_timeout clock: the move, or a correction
        self._x_start = math.nan
        self._t_in = math.nan

    def _progress(self):
        if not (math.isfinite(self._x_start) and math.isfinite(self._target)):
            return 0.0
        sign = 1.0 if self._target >= self._x_start else -1.0
        return sign * (self._x - self._x_start)


# ------------------------------------------------------------------------------ offline loop
@dataclasses.dataclass
class LoopResult:
    """
    Samples of :func:`run_closed_loop`.

    Attributes
    ----------
    t, position : numpy.ndarray
        Times [s] and joint angles [rad] of the samples the controller saw.
    states : list of str
        Controller state after each of them.
    commands : list of tuple
        ``(t, DriveCommand)`` in the order sent.
    fine_t, fine_position : numpy.ndarray
        The plant at ``oversample`` times the sample rate (what happens between samples).

    """

    t: np.ndarray
    position: np.ndarray
    states: list
    commands: list
    fine_t: np.ndarray
    fine_position: np.ndarray


def _loop_number(name, value, unit, allowed, ok):
    """
    Validate one numeric argument of :func:`run_closed_loop`.

    Parameters
    ----------
    name : str
        The argument's name.
    value : object
        Its value.
    unit : str
        Unit shown after the value in the message (``' s'``, or ``''``).
    allowed : str
        Description of the allowed values.
    ok : callable
        ``ok(float) -> bool`` for a finite value.

    Returns
    -------
    float
        The value.

    Raises
    ------
    ValueError
        Naming the argument, its value and ``allowed``.

    """
    # bool is an int subclass: duration=True is a mistake, not 1 s
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f'run_closed_loop {name!r} = {format_value(value)} has the wrong type '
                         f'{type(value).__name__}: must be a number, {allowed}')
    try:
        number = float(value)
    except OverflowError:
        number = math.inf  # an int beyond the float range is outside every range here
    if not math.isfinite(number):
        raise ValueError(f'run_closed_loop {name!r} = {format_value(value)}{unit} is not '
                         f'finite: must be {allowed}')
    if not ok(number):
        raise ValueError(f'run_closed_loop {name!r} = {format_value(value)}{unit} is out of '
                         f'range: must be {allowed}')
    return number


def run_closed_loop(controller, model, duration, sample_period=0.002, latency=0.0,
                    stop_when=None, oversample=1):
    """
    Close the loop between a :class:`StepController` and a :class:`MotorModel` offline.

    The model is sampled every ``sample_period`` like a driver publishing joint states; a
    command decided on a sample reaches the model ``latency`` later (commands keep their order).

    Parameters
    ----------
    controller : StepController
        The controller (give it a target first).
    model : MotorModel
        The plant.
    duration : float
        Simulated time to run [s], finite and >= 0.
    sample_period : float
        Joint sample period [s], finite and > 0.
    latency : float
        Command transport delay [s], finite and >= 0.
    stop_when : callable, optional
        ``stop_when(controller) -> bool``, checked after each sample.
    oversample : int
        Plant samples recorded per sample period (a whole number >= 1) in ``fine_*``; the
        controller still sees one.

    Returns
    -------
    LoopResult
        The samples.

    Raises
    ------
    ValueError
        Naming the argument, its value and the allowed range, before anything runs (a bool
        or a string is refused too).

    """
    duration = _loop_number('duration', duration, ' s', 'finite and >= 0 s',
                            lambda v: v >= 0.0)
    sample_period = _loop_number('sample_period', sample_period, ' s', 'finite and > 0 s',
                                 lambda v: v > 0.0)
    latency = _loop_number('latency', latency, ' s', 'finite and >= 0 s', lambda v: v >= 0.0)
    oversample = int(_loop_number('oversample', oversample, '', 'a whole number >= 1',
                                  lambda v: v >= 1.0 and v == int(v)))
    count = duration / sample_period
    if not math.isfinite(count):
        # both finite, but a period tiny against the duration overflows the sample count
        raise ValueError(f"run_closed_loop 'duration' = {duration!r} s and 'sample_period' = "
                         f'{sample_period!r} s give {count!r} samples: must give a finite '
                         f'number of samples (a longer sample_period or a shorter duration)')
    t0 = model.time
    n = int(math.ceil(count))
    ts, xs, states, commands, fine_t, fine_x = [], [], [], [], [], []
    in_flight = collections.deque()

    def advance(t_end):
        if t_end <= model.time + _MIN_ADVANCE:
            return
        times = np.linspace(t_end - sample_period, t_end, int(oversample) + 1)[1:]
        times = times[times > model.time + _MIN_ADVANCE]
        if times.size == 0 or times[-1] != t_end:
            times = np.append(times, t_end)
        traj = model.advance(t_end, times)
        fine_t.append(traj.t)
        fine_x.append(traj.theta_rotor)

    for k in range(1, n + 1):
        t = t0 + k * sample_period
        while in_flight and in_flight[0][0] <= t:
            t_apply, cmd = in_flight.popleft()
            advance(t_apply)
            model.command(cmd)
        advance(t)
        x = float(model.state[2])
        cmd = controller.update(t, x)
        if cmd is not None:
            commands.append((t, cmd))
            in_flight.append((t + latency, cmd))
        ts.append(t)
        xs.append(x)
        states.append(controller.state)
        if stop_when is not None and stop_when(controller):
            break
    for t_apply, cmd in in_flight:
        advance(t_apply)
        model.command(cmd)
    cat = (lambda parts: np.concatenate(parts) if parts else np.empty(0))
    return LoopResult(np.array(ts), np.array(xs), states, commands, cat(fine_t), cat(fine_x))
