"""
Drive voltage of the stick-slip motor: a sawtooth between 0 V and the amplitude, DC holds, ramps.

The voltage is piecewise linear and handed to the integrators as ``segments``: a float64 array
of shape (n, 4) with rows ``[t_start, t_end, v_start, v_end]``, contiguous in time; a row with
``t_start == t_end`` is a voltage jump.

One sawtooth period of length T = 1/f starts and ends at 0 V. With the duty d (the fraction of
the period taken by the falling edge) the voltage rises over (1 - d) T and falls over d T;
d = 0 rises over T and jumps to 0 V at the period end, d = 1 jumps up at the period start and
falls over T. ``direction = -1`` mirrors each period in time, which is exactly the waveform of
duty 1 - d with direction +1 (it is generated from that effective duty, so the two agree bit
for bit).

Events at a period boundary: the jump that ends a period (d = 0) is emitted by the call that
reaches the boundary, the jump that starts a period (d = 1) by the first call that goes past
it. A command set exactly at a boundary therefore takes effect at once.

A sawtooth frequency is 0 (DC hold) or at least :data:`MIN_FREQUENCY`: the period 1/f must be
a finite time the clock can step through (1/f of a subnormal frequency is inf, and the period
grid would be NaN).
"""

import dataclasses
import math
import numbers

import numpy as np
from piezo_motor_ros.params import format_value

_EMPTY = np.empty((0, 4), dtype=np.float64)

#: Lowest non-zero drive frequency [Hz]: a period of 1000 s, longer than any run of the tools,
#: and far from the frequencies whose period overflows to inf.
MIN_FREQUENCY = 1e-3

#: Largest burst length [periods]: the range of the node's int32 ``drive.cycles`` parameter,
#: so the topic and the parameter accept the same bursts.
MAX_CYCLES = 2 ** 31 - 1


class DriveError(ValueError):
    """
    An invalid drive command or drive setting.

    Attributes
    ----------
    field : str
        The offending field (also available as ``name``).
    value : object
        Its value.
    allowed : str
        Description of the allowed values.

    """

    def __init__(self, field, value, allowed, message=None):
        self.field = field
        self.name = field
        self.value = value
        self.allowed = allowed
        if message is None:
            message = (f'drive {field!r} = {format_value(value)} is out of range: must be '
                       f'{allowed}')
        super().__init__(message)


def _number(field, value, allowed):
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise DriveError(field, value, allowed,
                         f'drive {field!r} = {format_value(value)} has the wrong type '
                         f'{type(value).__name__}: must be a number {allowed}')
    try:
        value = float(value)
    except OverflowError:
        # an int beyond the float range (e.g. ``simulate --cycles 1000...0``): outside every
        # range of a drive field
        raise DriveError(field, value, allowed,
                         f'drive {field!r} = {format_value(value)} is out of range: must be '
                         f'{allowed}') from None
    if not math.isfinite(value):
        raise DriveError(field, value, allowed,
                         f'drive {field!r} = {value!r} is not finite: must be {allowed}')
    return value


@dataclasses.dataclass(frozen=True)
class DriveCommand:
    """
    A drive setting.

    Attributes
    ----------
    amplitude : float
        Sawtooth peak (or DC level) [V], in [0, max_voltage]; 0 stops the drive (0 V).
    frequency : float
        Sawtooth frequency [Hz]: 0 = DC hold at the amplitude, else in
        [:data:`MIN_FREQUENCY`, max_frequency].
    duty : float
        Fraction of the period taken by the falling edge, in [0, 1] (0 = forward).
    direction : int
        +1, or -1 to mirror each period in time ((d, -1) equals (1 - d, +1)).
    cycles : int
        Number of periods of the burst, then 0 V, in [0, :data:`MAX_CYCLES`]; 0 = continuous.
        A DC hold (frequency 0, amplitude > 0) has no period: it must be 0 there.

    Notes
    -----
    ``duty`` and ``direction`` shape a sawtooth; a DC hold or a stop has none, so there they
    have no effect (:attr:`ignored_fields` lists them, for a warning).

    """

    amplitude: float = 0.0
    frequency: float = 0.0
    duty: float = 0.0
    direction: int = 1
    cycles: int = 0

    def validate(self, max_voltage, max_frequency):
        """
        Check the command and return it normalised (floats, ints).

        Parameters
        ----------
        max_voltage : float
            Largest allowed amplitude [V].
        max_frequency : float
            Largest allowed frequency [Hz].

        Returns
        -------
        DriveCommand
            Equal command with float amplitude/frequency/duty and int direction/cycles
            (e.g. cycles 3.0 becomes 3).

        Raises
        ------
        DriveError
            Naming the field, its value and the allowed range.

        """
        amp_allowed = f'>= 0 and <= {max_voltage:g} V'
        amplitude = _number('amplitude', self.amplitude, amp_allowed)
        if not 0.0 <= amplitude <= max_voltage:
            raise DriveError('amplitude', amplitude, amp_allowed)
        freq_allowed = f'0 (DC hold) or >= {MIN_FREQUENCY:g} Hz and <= {max_frequency:g} Hz'
        frequency = _number('frequency', self.frequency, freq_allowed)
        if frequency != 0.0 and not MIN_FREQUENCY <= frequency <= max_frequency:
            raise DriveError('frequency', frequency, freq_allowed)
        duty_allowed = '>= 0 and <= 1 (fraction of the period taken by the fall)'
        duty = _number('duty', self.duty, duty_allowed)
        if not 0.0 <= duty <= 1.0:
            raise DriveError('duty', duty, duty_allowed)
        dir_allowed = '+1 or -1'
        direction = _number('direction', self.direction, dir_allowed)
        if direction not in (1.0, -1.0):
            raise DriveError('direction', self.direction, dir_allowed)
        cyc_allowed = f'an integer >= 0 and <= {MAX_CYCLES} (0 = continuous)'
        cycles = _number('cycles', self.cycles, cyc_allowed)
        if not 0.0 <= cycles <= MAX_CYCLES or cycles != int(cycles):
            raise DriveError('cycles', self.cycles, cyc_allowed)
        if frequency == 0.0 and amplitude > 0.0 and cycles != 0.0:
            # a burst of N periods of a DC level cannot be done; holding it for ever instead
            # would do something else than asked (a stop, amplitude 0, is never refused)
            raise DriveError('cycles', self.cycles, '0 for a DC hold (frequency 0)',
                             f"drive 'cycles' = {format_value(self.cycles)} with frequency 0: "
                             'a DC hold has no period to count, so it must be 0 (a burst '
                             'needs a frequency > 0)')
        return DriveCommand(amplitude, frequency, duty, int(direction), int(cycles))

    @property
    def ignored_fields(self):
        """
        Fields set to something other than their default that have no effect here.

        Returns
        -------
        tuple of (str, object)
            For a DC hold or a stop at frequency 0: ``duty`` if not 0, ``direction`` if not
            +1 and ``cycles`` if not 0 (a stop's); empty for a sawtooth.

        """
        if self.frequency != 0.0:
            return ()
        return tuple((name, value) for name, value, default in (
            ('duty', self.duty, 0.0), ('direction', self.direction, 1),
            ('cycles', self.cycles, 0)) if value != default)

    @property
    def effective_duty(self):
        """Duty of the equivalent direction +1 waveform (1 - duty for direction -1)."""
        return self.duty if self.direction == 1 else 1.0 - self.duty


class Drive:
    """
    Stateful generator of the drive voltage as piecewise-linear segments.

    Parameters
    ----------
    slew_rate : float
        Rate of the ramps between DC levels, into a sawtooth and to 0 V [V/s], > 0.
    max_voltage : float
        Largest allowed amplitude [V].
    max_frequency : float
        Largest allowed frequency [Hz], >= :data:`MIN_FREQUENCY`.
    t0 : float
        Initial drive clock [s].

    Notes
    -----
    Modes: ``'idle'`` (0 V, nothing commanded), ``'ramp'`` (slewing to a DC level, to 0 V
    before a sawtooth, or to 0 V to stop), ``'dc'`` (holding the amplitude), ``'sawtooth'``.
    The voltage never jumps except inside the sawtooth itself.

    """

    def __init__(self, slew_rate=1e4, max_voltage=640.0, max_frequency=20000.0, t0=0.0):
        # set directly: the property would re-plan a ramp, and there is no state yet
        self._slew_rate = self._positive('slew_rate', slew_rate, 'V/s')
        self._active = self._pending = None
        self.max_voltage = max_voltage
        self.max_frequency = max_frequency
        self.reset(t0)

    @staticmethod
    def _positive(field, value, unit):
        allowed = f'> 0 {unit} (finite)'
        value = _number(field, value, allowed)
        if value <= 0.0:
            raise DriveError(field, value, allowed)
        return value

    # ----------------------------------------------------------------- properties
    @property
    def slew_rate(self):
        """Ramp rate [V/s]; a change also re-plans a ramp in progress from its present voltage."""
        return self._slew_rate

    @slew_rate.setter
    def slew_rate(self, value):
        self._slew_rate = self._positive('slew_rate', value, 'V/s')
        if self._mode == 'ramp':
            # the ramp's end time was fixed at the old rate: plan the rest anew from the
            # voltage at the clock, so the voltage stays continuous (a jump is a slip event)
            self._ramp_to(self._ramp[3], self._after)

    @property
    def max_voltage(self):
        """Largest allowed amplitude [V]; cannot go below an active or pending amplitude."""
        return self._max_voltage

    @max_voltage.setter
    def max_voltage(self, value):
        value = self._positive('max_voltage', value, 'V')
        for cmd in (self._active, self._pending):
            if cmd is not None and cmd.amplitude > value:
                raise DriveError('max_voltage', value,
                                 f'>= the commanded amplitude {cmd.amplitude:g} V')
        self._max_voltage = value

    @property
    def max_frequency(self):
        """Largest allowed frequency [Hz]; cannot go below an active or pending frequency."""
        return self._max_frequency

    @max_frequency.setter
    def max_frequency(self, value):
        allowed = f'>= {MIN_FREQUENCY:g} Hz (the lowest sawtooth frequency), finite'
        value = _number('max_frequency', value, allowed)
        if value < MIN_FREQUENCY:
            raise DriveError('max_frequency', value, allowed)
        for cmd in (self._active, self._pending):
            if cmd is not None and cmd.frequency > value:
                raise DriveError('max_frequency', value,
                                 f'>= the commanded frequency {cmd.frequency:g} Hz')
        self._max_frequency = value

    @property
    def time(self):
        """Drive clock [s]: segments have been produced up to here."""
        return self._t

    @property
    def voltage_at_clock(self):
        """Voltage at the clock [V] (after any jump already emitted)."""
        return self._v

    @property
    def mode(self):
        """One of 'idle', 'ramp', 'dc', 'sawtooth'."""
        return self._mode

    @property
    def active(self):
        """Get the command shaping the voltage now, or None when idle or aborting."""
        return self._active

    @property
    def pending(self):
        """Get the command waiting for the end of the running period, or None."""
        return self._pending

    @property
    def cycles_completed(self):
        """Periods finished in the current (or last) burst."""
        return self._completed

    @property
    def busy(self):
        """Tell whether a sawtooth runs (burst or continuous) or a ramp is in progress."""
        return self._mode in ('ramp', 'sawtooth')

    @property
    def period_start(self):
        """Start time of the running (or next, at a boundary) sawtooth period, else None."""
        if self._mode != 'sawtooth':
            return None
        return self._burst_start + self._k * self._period

    @property
    def next_period_start(self):
        """End of the running sawtooth period (where a pending command applies), else None."""
        if self._mode != 'sawtooth':
            return None
        return self._burst_start + (self._k + 1) * self._period

    # ----------------------------------------------------------------- commands
    def reset(self, t0=0.0):
        """
        Forget every command and restart idle at 0 V.

        Parameters
        ----------
        t0 : float
            New drive clock [s].

        """
        self._t = _number('t0', t0, 'a finite time in s')
        self._v = 0.0
        self._mode = 'idle'
        self._active = None
        self._pending = None
        self._completed = 0
        self._ramp = None
        self._after = None
        self._burst_start = 0.0
        self._k = 0
        self._period = 0.0

    def snapshot(self):
        """
        Capture the whole drive state (clock, voltage, mode, commands, settings).

        Returns
        -------
        object
            An opaque value for :meth:`restore`.

        """
        # every attribute is an immutable value (floats, str, tuples, frozen commands), so a
        # shallow copy of the attributes is a full copy of the state
        return dict(vars(self))

    def restore(self, snapshot):
        """
        Return to a state captured by :meth:`snapshot` (e.g. after a failed advance).

        Parameters
        ----------
        snapshot : object
            A value returned by :meth:`snapshot` of this drive.

        """
        vars(self).clear()
        vars(self).update(snapshot)

    def set_command(self, cmd):
        """
        Validate and apply a command.

        During a started sawtooth period the command waits for the end of that period (a
        later command replaces a waiting one); otherwise it applies at once from the present
        voltage.

        Parameters
        ----------
        cmd : DriveCommand
            The new setting.

        Returns
        -------
        DriveCommand
            The normalised command.

        Raises
        ------
        DriveError
            If the command is invalid (the drive is unchanged).

        """
        if not isinstance(cmd, DriveCommand):
            raise DriveError('command', cmd, 'a DriveCommand')
        cmd = cmd.validate(self._max_voltage, self._max_frequency)
        if self._mode == 'sawtooth' and self._t > self.period_start:
            self._pending = cmd
        else:
            self._start(cmd)
        return cmd

    def abort(self):
        """Drop the active and pending commands and ramp to 0 V from the present voltage now."""
        self._active = None
        self._pending = None
        self._ramp_to(0.0, 'idle')

    def _start(self, cmd):
        self._active = cmd
        self._pending = None
        self._completed = 0
        if cmd.amplitude == 0.0:
            self._ramp_to(0.0, 'idle')
        elif cmd.frequency == 0.0:
            self._ramp_to(cmd.amplitude, 'dc')
        else:
            self._ramp_to(0.0, 'sawtooth')

    def _ramp_to(self, target, after):
        if self._v == target:
            self._enter(after)
            return
        duration = abs(target - self._v) / self._slew_rate
        self._ramp = (self._t, self._v, self._t + duration, target)
        self._after = after
        self._mode = 'ramp'

    def _enter(self, mode):
        self._ramp = None
        self._after = None
        self._mode = mode
        if mode == 'idle':
            self._active = None
            self._v = 0.0
        elif mode == 'sawtooth':
            cmd = self._active
            self._burst_start = self._t
            self._k = 0
            self._period = 1.0 / cmd.frequency
            self._v = 0.0

    # ----------------------------------------------------------------- segments
    def segments_until(self, t_end):
        """
        Produce the voltage from the drive clock to ``t_end`` and advance the clock.

        Parameters
        ----------
        t_end : float
            End of the window [s], >= :attr:`time`.

        Returns
        -------
        numpy.ndarray
            Segments, shape (n, 4), rows ``[t_start, t_end, v_start, v_end]``, split at every
            breakpoint (period starts, rise/fall boundary, ramp ends, burst end) and at
            ``t_end``; shape (0, 4) when ``t_end`` equals the clock.

        Raises
        ------
        ValueError
            If ``t_end`` is not finite or earlier than the clock.

        """
        t_end = float(t_end)
        if not math.isfinite(t_end):
            raise ValueError(f't_end = {t_end!r} is not finite')
        if t_end < self._t:
            raise ValueError(f't_end = {t_end!r} s is earlier than the drive clock '
                             f'{self._t!r} s: the drive only moves forward')
        pieces = []
        while self._t < t_end:
            if self._mode == 'sawtooth':
                pieces.append(self._sawtooth_until(t_end))
            elif self._mode == 'ramp':
                pieces.append(self._ramp_until(t_end))
            else:
                v = self._v
                pieces.append(np.array([[self._t, t_end, v, v]]))
                self._t = t_end
        if not pieces:
            return _EMPTY.copy()
        if len(pieces) == 1:
            return pieces[0]
        return np.concatenate(pieces)

    def _ramp_until(self, t_end):
        t0, v0, t1, v1 = self._ramp
        if t_end >= t1:
            row = np.array([[self._t, t1, self._v, v1]])
            self._t = t1
            self._v = v1
            self._enter(self._after)
        else:
            v = v0 + (v1 - v0) * (t_end - t0) / (t1 - t0)
            row = np.array([[self._t, t_end, self._v, v]])
            self._t = t_end
            self._v = v
        return row

    def _sawtooth_until(self, t_end):
        cmd = self._active
        period = self._period
        start = self._burst_start
        j0 = self._k
        if self._pending is not None:
            j1 = j0
        else:
            # last period that starts before t_end; exact comparisons fix the float estimate
            j1 = max(j0, int(math.ceil((t_end - start) / period)) - 1)
            while start + (j1 + 1) * period < t_end:
                j1 += 1
            while j1 > j0 and start + j1 * period >= t_end:
                j1 -= 1
            if cmd.cycles > 0:
                j1 = min(j1, cmd.cycles - 1)
        j = np.arange(j0, j1 + 1, dtype=np.float64)
        ps = start + j * period
        pe = start + (j + 1.0) * period
        duty = cmd.effective_duty
        if duty == 0.0:
            peak = pe
        elif duty == 1.0:
            peak = ps
        else:
            peak = np.minimum(ps + (1.0 - duty) * period, pe)
        amp = cmd.amplitude
        n = j.size
        rows = np.empty((2 * n, 4), dtype=np.float64)
        rows[0::2, 0] = ps
        rows[0::2, 1] = peak
        rows[0::2, 2] = 0.0
        rows[0::2, 3] = amp
        rows[1::2, 0] = peak
        rows[1::2, 1] = pe
        rows[1::2, 2] = amp
        rows[1::2, 3] = 0.0

        t = self._t
        first = 0
        if t > ps[0]:
            # the running period has started: its rows up to the clock were emitted already
            while rows[first, 1] <= t:
                first += 1
            rows[first, 0] = t
            rows[first, 2] = self._v
        # rows starting at t_end are left for the next call, except a jump ending a period
        keep = (rows[:, 0] < t_end) | ((rows[:, 0] == t_end) & (rows[:, 1] == t_end))
        last = first + int(np.count_nonzero(keep[first:]))
        rows = rows[first:last]
        if pe[-1] > t_end:
            # the window ends inside the last generated period
            tail = rows[-1]
            if tail[1] > t_end:
                tail[3] = tail[2] + (tail[3] - tail[2]) * (t_end - tail[0]) / (tail[1] - tail[0])
                tail[1] = t_end
            self._t = t_end
            self._v = float(tail[3])
            self._k = j1
            self._completed = j1
            return rows
        # the last generated period is complete
        self._t = float(pe[-1])
        self._v = 0.0
        self._k = j1 + 1
        self._completed = j1 + 1
        # a command that arrived during the burst's last period applies at its end, as any other
        if self._pending is not None:
            self._start(self._pending)
        elif cmd.cycles > 0 and self._completed >= cmd.cycles:
            self._enter('idle')
        return rows
