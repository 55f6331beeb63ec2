"""
Laser Doppler vibrometer (LDV) signal model and its chunked encoding (numpy and scipy, no ROS).

Signal model
------------
An LDV aimed tangentially at a spot at radius r on the rotor measures the tangential velocity
v = r * omega_rotor [m/s] and, through its displacement decoder, d = r * theta_rotor [m].
Sample k of the stream lies at t_k = k / fs of simulated time (k = 0 at the start of the run,
fs the sample rate). The instrument is modelled as:

1. **Anti-aliasing by oversampling.** The rotor angle is taken on a grid M = ``oversampling``
   (:data:`DEFAULT_OVERSAMPLING` = 8) times finer than the output, ``t_j = j / (M fs)``, and
   each fine sample carries the exact mean velocity over its fine interval,
   ``r (theta(t_j) - theta(t_{j-1})) M fs``. The output low-pass (3.) runs on the fine grid, and
   output sample k is the mean of the filtered velocity over its sample interval
   ``(t_{k-1}, t_k]`` (a boxcar with zeros at every multiple of fs) together with the filtered
   displacement at t_k. The velocity response is ``sinc(f / fs) |H(f)|`` exactly (H the
   Butterworth at the fine rate). Why the finer grid: an angle taken only at the t_k (the
   interval mean alone) folds whatever the rotor does near multiples of fs into the band with
   the boxcar's sidelobes alone (0.23 at fs - bw for bw = fs / 5), and the slip transients of a
   4 kHz drive have as much velocity at 80-120 kHz as in the band: a third of the 0-20 kHz
   signal at 100 kHz was aliasing. On the fine grid the Butterworth cuts that content before
   the output grid takes it ((bw / (fs - bw))^4, 0.4 % at 80 kHz), and what lies near
   multiples of M fs folds with at most ``bw / (M fs)``. Delay: 1/(2 fs) of the boxcar plus the
   filter's; stamps are the sample times t_k.
2. **Noise.** White velocity noise of one-sided density ``noise_density`` [(m/s)/sqrt(Hz)],
   i.e. a standard deviation ``noise_density * sqrt(M fs / 2)`` per fine sample, from a seeded
   ``numpy.random.Generator`` (reproducible); the filter and the boxcar pass it at that density
   (times ``sinc(f / fs) |H(f)|``). The displacement carries its integral (a random walk), as a
   displacement obtained from the velocity decoder would.
3. **Bandwidth.** A 4th-order Butterworth low-pass at ``bandwidth`` (-3 dB) [Hz], as the LDV's
   output filter, applied to velocity and displacement alike, each section scaled to a DC gain
   of exactly 1 (with the coefficients as rounded, so a constant or a ramp passes without a
   bias even when ``bandwidth`` is far below fs). Since the same linear filter acts on both,
   ``v_k = (d_k - d_{k-1}) fs`` holds for the outputs exactly as for the inputs: the
   integrated velocity is the displacement.
4. **Stream continuity.** Filter states, the previous angle, the noise integral and the fine
   samples of a sample interval that a batch ends in carry over from batch to batch, so any
   split of a run into batches gives bit for bit the same samples.

A reset of the motor ("position to 0") re-zeroes the LDV too (:meth:`Vibrometer.rebase`): no
velocity spike, and the displacement restarts at r * theta.

Chunk encoding (topic ``vibrometer``, ``std_msgs/msg/Float64MultiArray``)
---------------------------------------------------------------------------
Why this type: it is a standard, recordable type that ``ros2 bag record``, ``ros2 topic echo``,
PlotJuggler and ``rosbags`` all read without custom messages, and it carries a contiguous block
of float64 samples cheaply (one chunk per simulation batch, ~1000 samples at 100 kHz, instead
of one message per sample that no executor could keep up with). Its ``layout`` makes a chunk
self-describing: ``layout.data_offset`` leaves room for a header block in front of the samples
(readers that follow the layout skip it), and the dimension labels name the quantities and
their units. Stamped standard alternatives (``sensor_msgs/PointCloud2``, ``LaserScan``) would
misuse geometric types. The first-sample time is carried as exact integer seconds and
nanoseconds (a float64 of seconds would lose sub-microsecond resolution at ROS wall-clock
times), so sample stamps stay exact; the running sample index makes a lost chunk visible (one lost
before the first received chunk shows as a first index above 0).

Layout of one chunk with n samples (see :data:`HEADER_FIELDS`)::

    layout.data_offset = HEADER_SIZE (= 9)
    layout.dim[0] = {label: 'tangential_velocity[m/s],tangential_displacement[m]',
                     size: 2, stride: 2 n}
    layout.dim[1] = {label: 'sample', size: n, stride: n}
    data[0:9]         = [format_version (1), first_stamp_sec, first_stamp_nanosec,
                         sample_rate [Hz], first_index, n, radius [m], bandwidth [Hz],
                         noise_density [(m/s)/sqrt(Hz)]]
    data[9:9+n]       = velocity [m/s] of samples first_index .. first_index + n - 1
    data[9+n:9+2n]    = displacement [m] of the same samples

Sample i of a chunk (0-based) has index ``first_index + i`` and the ROS time
``first_stamp + i / sample_rate``. :func:`decode_chunks` turns chunks (live messages or
messages read back from a bag) into numpy arrays and reports gaps and duplicates.
"""

import array
import dataclasses
import math
import numbers
import sys

import numpy as np
from piezo_motor_ros.params import format_value
from scipy import signal

FORMAT_VERSION = 1
#: Names of the header block, in order (``data[0:HEADER_SIZE]``).
HEADER_FIELDS = ('format_version', 'first_stamp_sec', 'first_stamp_nanosec', 'sample_rate',
                 'first_index', 'sample_count', 'radius', 'bandwidth', 'noise_density')
HEADER_SIZE = len(HEADER_FIELDS)
#: Label of the quantity dimension: the rows of the sample block, each with its unit.
QUANTITY_LABEL = 'tangential_velocity[m/s],tangential_displacement[m]'
SAMPLE_LABEL = 'sample'
QUANTITIES = (('tangential_velocity', 'm/s'), ('tangential_displacement', 'm'))
#: Order of the Butterworth output low-pass.
FILTER_ORDER = 4
#: Fine samples of the rotor angle per output sample (anti-aliasing; see the module notes).
DEFAULT_OVERSAMPLING = 8
#: Smallest bandwidth / sample_rate. Below it the filter's poles crowd z = 1 and the rounding
#: in its recursion grows as (sample_rate / bandwidth)^2: 1e-7 relative at 1e-4 (a resting
#: rotor read 1e-7 off, a constant velocity 1e-7 low), below 1e-9 at this limit; at 1e-7
#: scipy's design itself had a DC gain 6e-5 off, and at 1e-10 it fails (singular matrix).
MIN_RELATIVE_BANDWIDTH = 1e-3
#: Largest sample rate [Hz]: stamps are whole nanoseconds, and must differ from sample to
#: sample.
MAX_SAMPLE_RATE = 1e9

_NS_PER_S = 1_000_000_000


def _offset_ns(index, sample_rate):
    """Return the time of sample(s) ``index`` after the origin [ns], rounded (int64)."""
    # the one rounding of every stamp: the encoder and decode_chunks agree on each sample's
    # stamp whatever the chunk boundaries (rounding first_stamp and i / fs apart would not)
    return np.rint(np.asarray(index, dtype=np.float64) / sample_rate * _NS_PER_S).astype(
        np.int64)


def _unit_dc_filter(bandwidth, fs):
    """
    Return the Butterworth low-pass as sections of DC gain 1, and its unit steady state.

    Returns
    -------
    sos, zi_unit : numpy.ndarray
        Second-order sections (as :func:`scipy.signal.butter`) and the filter state of a
        unit input held forever (as :func:`scipy.signal.sosfilt_zi`).

    """
    sos = signal.butter(FILTER_ORDER, bandwidth, btype='low', fs=fs, output='sos')
    # Far below fs the poles sit near z = 1 and sum(a) = 1 + a1 + a2 is a small difference of
    # rounded coefficients: butter's gain is then off (3 % at bandwidth / fs = 1e-8). Scaling
    # b to the rounded a makes the DC gain 1 for the filter actually run.
    sos[:, :3] /= (np.sum(sos[:, :3], axis=1) / np.sum(sos[:, 3:], axis=1))[:, None]
    # steady state of the transposed direct form II for x = y = 1, in closed form (sosfilt_zi
    # solves an ill-conditioned system there): z0 = y - b0 x, z1 = b2 x - a2 y
    zi_unit = np.column_stack((1.0 - sos[:, 0], sos[:, 2] - sos[:, 5]))
    return sos, zi_unit


def _number(field, value, allowed, ok):
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f'vibrometer {field!r} = {value!r} has the wrong type '
                         f'{type(value).__name__}: must be a number {allowed}')
    try:
        number = float(value)
    except OverflowError:
        # an int beyond the float range: outside every range here (its repr may be huge)
        raise ValueError(f'vibrometer {field!r} = {format_value(value)} is out of range: '
                         f'must be {allowed}') from None
    if not math.isfinite(number):
        raise ValueError(f'vibrometer {field!r} = {number!r} is not finite: must be {allowed}')
    if not ok(number):
        raise ValueError(f'vibrometer {field!r} = {number!r} is out of range: must be '
                         f'{allowed}')
    return number


def _integer(field, value, allowed):
    """Return ``value`` as an int; refuse a bool, a float (even a whole one) or a string."""
    # bool is an int subclass, but True as a time or seed is a mistake, not 1
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f'vibrometer {field!r} = {value!r} has the wrong type '
                         f'{type(value).__name__}: must be {allowed}')
    return int(value)


@dataclasses.dataclass(frozen=True)
class Chunk:
    """
    Consecutive vibrometer samples.

    Attributes
    ----------
    stamp_ns : int
        ROS time of the first sample [ns].
    sample_rate : float
        Sample rate [Hz].
    first_index : int
        Running index of the first sample (0 = the first sample of the run).
    velocity : numpy.ndarray
        Tangential velocity [m/s].
    displacement : numpy.ndarray
        Tangential displacement [m].
    radius : float
        Radius of the measured spot [m].
    bandwidth : float
        Output low-pass bandwidth [Hz].
    noise_density : float
        Velocity noise density [(m/s)/sqrt(Hz)].

    """

    stamp_ns: int
    sample_rate: float
    first_index: int
    velocity: np.ndarray
    displacement: np.ndarray
    radius: float
    bandwidth: float
    noise_density: float

    def __len__(self):
        """Return the number of samples."""
        return int(self.velocity.size)


class Vibrometer:
    """
    Stream-continuous LDV signal generator (see the module notes for the model).

    Parameters
    ----------
    sample_rate : float
        Sample rate fs [Hz], > 0 and <= :data:`MAX_SAMPLE_RATE` (1 GHz).
    radius : float
        Radius of the measured spot on the rotor [m], > 0 and <= 1.
    noise_density : float
        One-sided white velocity noise density [(m/s)/sqrt(Hz)], >= 0.
    bandwidth : float
        -3 dB frequency of the output low-pass [Hz], >= fs * :data:`MIN_RELATIVE_BANDWIDTH`
        (fs / 1000) and < fs / 2.
    seed : int
        Seed of the noise generator, >= 0.
    theta0 : float
        Rotor angle at t = 0 [rad] (the motor is taken to be at rest before).
    origin_ns : int
        ROS time of simulated time 0 [ns]; chunk stamps are ``origin_ns + k / fs``. An
        integer (``numbers.Integral``, not a bool): a float would already have lost the
        nanoseconds at a wall-clock time.
    oversampling : int
        Fine samples of the rotor angle per output sample (M of the module notes), >= 1.

    Raises
    ------
    ValueError
        Naming the setting, its value and the allowed range.

    """

    def __init__(self, sample_rate=100e3, radius=1e-3, noise_density=0.0, bandwidth=20e3,
                 seed=0, theta0=0.0, origin_ns=0, oversampling=DEFAULT_OVERSAMPLING):
        self._fs = _number('sample_rate', sample_rate, f'> 0 and <= {MAX_SAMPLE_RATE:g} Hz',
                           lambda v: 0.0 < v <= MAX_SAMPLE_RATE)
        self._radius = _number('radius', radius, '> 0 and <= 1 m', lambda v: 0.0 < v <= 1.0)
        self.noise_density = noise_density
        nyquist = self._fs / 2.0
        lowest = self._fs * MIN_RELATIVE_BANDWIDTH
        self._bandwidth = _number('bandwidth', bandwidth,
                                  f'>= sample_rate / {1 / MIN_RELATIVE_BANDWIDTH:g} = '
                                  f'{lowest:g} Hz and < sample_rate / 2 = {nyquist:g} Hz',
                                  lambda v: lowest <= v < nyquist)
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
            raise ValueError(f"vibrometer 'seed' = {seed!r} is invalid: must be an integer "
                             '>= 0')
        self._seed = int(seed)
        if (isinstance(oversampling, bool) or not isinstance(oversampling, numbers.Integral)
                or oversampling < 1):
            raise ValueError(f"vibrometer 'oversampling' = {oversampling!r} is invalid: must "
                             'be an integer >= 1')
        self._m = int(oversampling)
        self._fs_fine = self._m * self._fs
        self.origin_ns = origin_ns
        self._rng = np.random.default_rng(self._seed)
        self._sos, self._zi_unit = _unit_dc_filter(self._bandwidth, self._fs_fine)
        self._next = 0
        # fine samples: the next index j to hand out, and the filtered velocity and
        # displacement of the sample interval a batch ended in (fewer than M), completed next
        self._fine_next = 0
        self._open_v = np.empty(0)
        self._open_d = np.empty(0)
        self._zi_v = np.zeros_like(self._zi_unit)
        self.rebase(theta0)

    # ---------------------------------------------------------------- settings
    @property
    def sample_rate(self):
        """Sample rate [Hz]."""
        return self._fs

    @property
    def radius(self):
        """Radius of the measured spot [m]."""
        return self._radius

    @property
    def bandwidth(self):
        """Output low-pass bandwidth [Hz]."""
        return self._bandwidth

    @property
    def seed(self):
        """Seed of the noise generator."""
        return self._seed

    @property
    def noise_density(self):
        """Velocity noise density [(m/s)/sqrt(Hz)]; may change while streaming."""
        return self._noise_density

    @noise_density.setter
    def noise_density(self, value):
        self._noise_density = _number('noise_density', value, '>= 0 (m/s)/sqrt(Hz)',
                                      lambda v: v >= 0.0)

    @property
    def origin_ns(self):
        """
        Get or set the ROS time of simulated time 0 [ns] (an int; may change while streaming).

        Raises
        ------
        ValueError
            On setting anything but an integer (a bool, a float or a string), naming
            ``origin_ns``.

        """
        return self._origin_ns

    @origin_ns.setter
    def origin_ns(self, value):
        # A float is refused, not truncated: at a wall-clock time (1.7e18 ns) a float64 is
        # 256 ns coarse, so int(float) would shift every stamp silently.
        self._origin_ns = _integer('origin_ns', value,
                                   'an integer number of nanoseconds (int)')

    @property
    def oversampling(self):
        """Fine samples of the rotor angle per output sample."""
        return self._m

    @property
    def next_index(self):
        """Index of the next sample to be produced."""
        return self._next

    # ---------------------------------------------------------------- grid
    def time_of(self, index):
        """
        Return the simulated time of sample(s) ``index``.

        Parameters
        ----------
        index : int or numpy.ndarray
            Sample index (indices).

        Returns
        -------
        float or numpy.ndarray
            ``index / sample_rate`` [s].

        """
        return np.asarray(index, dtype=np.float64) / self._fs

    def sample_times(self, t_end):
        """
        Return the times at which :meth:`process` needs the rotor angle next, up to ``t_end``.

        Parameters
        ----------
        t_end : float
            End of the simulated span [s].

        Returns
        -------
        numpy.ndarray
            Times [s] on the fine grid ``j / (oversampling * sample_rate)`` not handed out
            yet, at or before ``t_end`` (possibly empty). A span that ends inside a sample
            interval hands out the interval's first fine times now (the model cannot go back
            for them): that sample comes with the next span. Feed the rotor angle at these
            times to :meth:`process`.

        Raises
        ------
        ValueError
            Naming ``t_end``, its value and the range, if it is not a finite number whose
            fine-sample index ``t_end * oversampling * sample_rate`` is finite (the stream is
            unchanged).

        """
        # the largest |t_end| whose fine-sample index is a finite float (int() of inf/nan
        # raised a bare OverflowError/ValueError from inside)
        limit = sys.float_info.max / self._fs_fine
        t_end = _number('t_end', t_end, f'>= {-limit:.6g} and <= {limit:.6g} s',
                        lambda v: math.isfinite(v * self._fs_fine))
        last = int(math.floor(t_end * self._fs_fine))
        # the float estimate can be off by one: decide with the times handed out
        while (last + 1) / self._fs_fine <= t_end:
            last += 1
        while last >= self._fine_next and last / self._fs_fine > t_end:
            last -= 1
        if last < self._fine_next:
            return np.empty(0)
        return np.arange(self._fine_next, last + 1, dtype=np.float64) / self._fs_fine

    # ---------------------------------------------------------------- signal
    def process(self, theta):
        """
        Turn the rotor angle at the next fine times into a chunk of LDV output.

        Parameters
        ----------
        theta : array_like
            Rotor angle [rad] at the times :meth:`sample_times` returned (finite).

        Returns
        -------
        Chunk
            The samples whose interval is complete, with indices from :attr:`next_index` on
            (empty when the angles do not complete one).

        Raises
        ------
        ValueError
            If an angle is not finite (the stream state is unchanged).

        """
        theta = np.asarray(theta, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(theta)):
            raise ValueError('vibrometer input rotor angle is not finite')
        first = self._next
        m = self._m
        stamp = self.origin_ns + int(_offset_ns(first, self._fs))
        if theta.size == 0:
            return Chunk(stamp, self._fs, first, np.empty(0), np.empty(0), self._radius,
                         self._bandwidth, self._noise_density)
        fine = theta.size
        if self._fine_next == 0:
            # sample 0 (t = 0) needs only theta(0): the motor rests at theta0 over its interval
            theta = np.concatenate((np.full(m - 1, self._theta_prev), theta))
        d_raw = self._radius * theta
        v_raw = np.empty(theta.size)
        v_raw[0] = d_raw[0] - self._radius * self._theta_prev
        v_raw[1:] = np.diff(d_raw)
        v_raw *= self._fs_fine
        if self._noise_density > 0.0:
            noise = self._rng.normal(0.0, self._noise_density * math.sqrt(self._fs_fine / 2.0),
                                     theta.size)
            v_raw += noise
            # cumsum from the carried sum (a running sum, not one restarted per batch plus an
            # offset): the same additions in the same order, whatever the batch boundaries
            total = np.cumsum(np.concatenate(([self._noise_sum], noise)))[1:]
            d_raw += total / self._fs_fine
            self._noise_sum = float(total[-1])
        velocity, self._zi_v = signal.sosfilt(self._sos, v_raw, zi=self._zi_v)
        displacement, self._zi_d = signal.sosfilt(self._sos, d_raw, zi=self._zi_d)
        self._theta_prev = float(theta[-1])
        self._fine_next += fine
        velocity = np.concatenate((self._open_v, velocity))
        displacement = np.concatenate((self._open_d, displacement))
        n = velocity.size // m
        self._open_v, self._open_d = velocity[n * m:], displacement[n * m:]
        self._next = first + n
        # sample k: mean filtered velocity over its interval, filtered displacement at t_k
        return Chunk(stamp, self._fs, first, velocity[:n * m].reshape(n, m).mean(axis=1),
                     displacement[m - 1:n * m:m].copy(), self._radius, self._bandwidth,
                     self._noise_density)

    def rebase(self, theta):
        """
        Re-zero the displacement at a new rotor angle (after a motor reset), without a spike.

        Parameters
        ----------
        theta : float
            Rotor angle [rad] from which the stream continues.

        Raises
        ------
        ValueError
            If the angle is not a finite number: it would make every later sample NaN.

        """
        self._theta_prev = _number('theta', theta, '(finite, rad)', lambda v: True)
        self._noise_sum = 0.0
        # the displacement filter restarts settled at the new value: no ringing
        self._zi_d = self._zi_unit * (self._radius * self._theta_prev)


# -------------------------------------------------------------------- encoding
def encode_chunk(chunk, msg=None):
    """
    Encode a chunk as a ``std_msgs/msg/Float64MultiArray`` (layout: module notes).

    Parameters
    ----------
    chunk : Chunk
        The samples.
    msg : std_msgs.msg.Float64MultiArray, optional
        Message to fill (a new one by default).

    Returns
    -------
    std_msgs.msg.Float64MultiArray
        The message.

    """
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    if msg is None:
        msg = Float64MultiArray()
    n = len(chunk)
    sec, nanosec = divmod(int(chunk.stamp_ns), _NS_PER_S)
    header = (float(FORMAT_VERSION), float(sec), float(nanosec), chunk.sample_rate,
              float(chunk.first_index), float(n), chunk.radius, chunk.bandwidth,
              chunk.noise_density)
    data = np.empty(HEADER_SIZE + 2 * n)
    data[:HEADER_SIZE] = header
    data[HEADER_SIZE:HEADER_SIZE + n] = chunk.velocity
    data[HEADER_SIZE + n:] = chunk.displacement
    msg.layout.dim = [MultiArrayDimension(label=QUANTITY_LABEL, size=2, stride=2 * n),
                      MultiArrayDimension(label=SAMPLE_LABEL, size=n, stride=n)]
    msg.layout.data_offset = HEADER_SIZE
    # array.array from bytes: the generated setter then skips its per-element type check
    msg.data = array.array('d', data.tobytes())
    return msg


def parse_chunk(msg):
    """
    Decode one chunk message (a live message or one read back from a bag).

    Parameters
    ----------
    msg : object
        A ``std_msgs/msg/Float64MultiArray`` as published on ``vibrometer`` (anything with
        ``layout.dim[i].label/size``, ``layout.data_offset`` and ``data``).

    Returns
    -------
    Chunk
        The samples.

    Raises
    ------
    ValueError
        If the message does not follow the chunk layout.

    """
    dims = list(msg.layout.dim)
    data = np.asarray(msg.data, dtype=np.float64)
    offset = int(msg.layout.data_offset)
    if len(dims) != 2 or dims[0].label != QUANTITY_LABEL or int(dims[0].size) != 2:
        raise ValueError(f'not a vibrometer chunk: layout.dim must be [{QUANTITY_LABEL!r} '
                         f'(size 2), {SAMPLE_LABEL!r}], got '
                         f'{[(d.label, int(d.size)) for d in dims]}')
    n = int(dims[1].size)
    if offset < HEADER_SIZE or data.size != offset + 2 * n:
        raise ValueError(f'malformed vibrometer chunk: data_offset = {offset} (must be >= '
                         f'{HEADER_SIZE}) and len(data) = {data.size} (must be data_offset + '
                         f'2 * {n})')
    head = dict(zip(HEADER_FIELDS, data[:HEADER_SIZE]))
    if int(head['format_version']) != FORMAT_VERSION or int(head['sample_count']) != n:
        raise ValueError(f'unsupported vibrometer chunk: format_version = '
                         f'{head["format_version"]!r} (supported: {FORMAT_VERSION}), '
                         f'sample_count = {head["sample_count"]!r} (layout says {n})')
    stamp = int(head['first_stamp_sec']) * _NS_PER_S + int(head['first_stamp_nanosec'])
    return Chunk(stamp, float(head['sample_rate']), int(head['first_index']),
                 data[offset:offset + n].copy(), data[offset + n:offset + 2 * n].copy(),
                 float(head['radius']), float(head['bandwidth']),
                 float(head['noise_density']))


@dataclasses.dataclass
class VibrometerSeries:
    """
    A decoded vibrometer stream.

    Attributes
    ----------
    t : numpy.ndarray
        Time of each sample [s] since the first decoded sample (``t0_ns``).
    velocity : numpy.ndarray
        Tangential velocity [m/s].
    displacement : numpy.ndarray
        Tangential displacement [m].
    index : numpy.ndarray
        Running sample index (int64).
    gaps : numpy.ndarray
        Missing samples, shape (g, 2) int64: rows ``[first missing index, count]``.
    stamp_ns : numpy.ndarray
        ROS time of each sample [ns] (int64), to align with other stamped topics.
    t0_ns : int
        ROS time of the first decoded sample [ns] (0 when empty).
    sample_rate : float
        Sample rate [Hz] (NaN when empty).
    radius : float
        Radius of the measured spot [m] (NaN when empty).
    duplicates : int
        Samples received more than once (dropped from the arrays).

    """

    t: np.ndarray
    velocity: np.ndarray
    displacement: np.ndarray
    index: np.ndarray
    gaps: np.ndarray
    stamp_ns: np.ndarray
    t0_ns: int
    sample_rate: float
    radius: float
    duplicates: int


def decode_chunks(msgs):
    """
    Turn vibrometer chunks into numpy arrays of time and signal.

    Chunks may come in any order (they are sorted by index); samples seen twice are kept once
    and counted; missing index ranges are reported in ``gaps``. A sample index seen twice with
    different values or stamps means the chunks hold more than one run (a restarted sim_node
    counts from index 0 again): that is an error, not a duplicate.

    Parameters
    ----------
    msgs : iterable
        Chunk messages (see :func:`parse_chunk`) or :class:`Chunk` objects.

    Returns
    -------
    VibrometerSeries
        The stream.

    Raises
    ------
    ValueError
        If a message is not a chunk, the chunks disagree on the sample rate or the radius, or
        one sample index comes with two different samples.

    """
    chunks = [m if isinstance(m, Chunk) else parse_chunk(m) for m in msgs]
    chunks = [c for c in chunks if len(c)]
    empty_i = np.empty(0, dtype=np.int64)
    if not chunks:
        return VibrometerSeries(np.empty(0), np.empty(0), np.empty(0), empty_i,
                                np.empty((0, 2), dtype=np.int64), empty_i, 0, math.nan,
                                math.nan, 0)
    for what, unit, values in (('sample rate', 'Hz', {c.sample_rate for c in chunks}),
                               ('radius', 'm', {c.radius for c in chunks})):
        if len(values) != 1:
            raise ValueError(f'vibrometer chunks disagree on the {what}: {sorted(values)} {unit} '
                             f'(decode each stream separately)')
    fs = chunks[0].sample_rate
    chunks.sort(key=lambda c: c.first_index)
    step_ns = _NS_PER_S / fs
    indices = [c.first_index + np.arange(len(c), dtype=np.int64) for c in chunks]
    index = np.concatenate(indices)
    # the stamp of sample k is origin + the rounded k / fs (as the encoder rounds the first
    # one), not first_stamp + a rounded i / fs: two roundings would move a sample's stamp by
    # 1 ns with the chunk boundaries at rates that do not divide 1 s into whole nanoseconds
    stamp = np.concatenate([c.stamp_ns - _offset_ns(c.first_index, fs) + _offset_ns(k, fs)
                            for c, k in zip(chunks, indices)])
    velocity = np.concatenate([c.velocity for c in chunks])
    displacement = np.concatenate([c.displacement for c in chunks])
    starts = np.array([c.first_index for c in chunks], dtype=np.int64)
    ends = starts + np.array([len(c) for c in chunks], dtype=np.int64)
    duplicates = 0
    if np.any(starts[1:] < ends[:-1]):
        # overlapping chunks (rare): sort the samples, the earlier chunk's copy first; a
        # duplicate is the same sample received again (same stamp, bit for bit the same)
        order = np.argsort(index, kind='stable')
        index, stamp = index[order], stamp[order]
        velocity, displacement = velocity[order], displacement[order]
        first = np.ones(index.size, dtype=bool)
        first[1:] = index[1:] != index[:-1]
        duplicates = int(index.size - np.count_nonzero(first))
        ref = np.flatnonzero(first)[np.cumsum(first) - 1]

        def differs(a):
            return ~((a == a[ref]) | (np.isnan(a) & np.isnan(a[ref])))

        bad = (differs(velocity) | differs(displacement)
               | (np.abs(stamp - stamp[ref]) > 0.5 * step_ns))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            j = int(ref[k])
            raise ValueError(
                f'vibrometer sample index {int(index[k])} comes twice with different samples '
                f'(stamps {int(stamp[j])} ns and {int(stamp[k])} ns, velocities '
                f'{velocity[j]!r} and {velocity[k]!r} m/s): the chunks hold more than one run '
                f'(a restarted sim_node counts from index 0 again); decode each run separately')
        index, stamp = index[first], stamp[first]
        velocity, displacement = velocity[first], displacement[first]
        jumps = np.flatnonzero(np.diff(index) > 1)
        gaps = np.column_stack((index[jumps] + 1, index[jumps + 1] - index[jumps] - 1))
    else:
        # the chunks follow each other: gaps can only lie between two of them
        jumps = np.flatnonzero(starts[1:] > ends[:-1])
        gaps = np.column_stack((ends[jumps], starts[jumps + 1] - ends[jumps]))
    t0 = int(stamp[0])
    return VibrometerSeries(
        t=(stamp - t0) * 1e-9, velocity=velocity, displacement=displacement,
        index=index.astype(np.int64), gaps=gaps.astype(np.int64).reshape(-1, 2),
        stamp_ns=stamp, t0_ns=t0, sample_rate=fs, radius=chunks[0].radius,
        duplicates=duplicates)
