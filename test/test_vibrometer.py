"""
The LDV signal model and its chunk encoding, against closed-form results.

Reference results: the interval-averaged velocity of a sampled sine is the sine times
sinc(f / fs) (the difference operator's gain), a bilinear Butterworth of order N at the fine
rate M fs has |H|^2 = 1 / (1 + (tan(pi f / (M fs)) / tan(pi fc / (M fs)))^(2N)), a tone at f
shows at its alias with the gain sinc(f / fs) |H(f)| of the true f, and a unit-DC-gain filter
lags a ramp by its DC group delay.
"""

from fractions import Fraction
import math

import numpy as np
from piezo_motor_ros import vibrometer
from piezo_motor_ros.vibrometer import Chunk, decode_chunks, encode_chunk, parse_chunk
from piezo_motor_ros.vibrometer import Vibrometer
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from scipy import signal
from std_msgs.msg import Float64MultiArray

FS = 100e3
BW = 20e3
R = 1e-3
_NS = 1_000_000_000
FINE = FS * vibrometer.DEFAULT_OVERSAMPLING


def _butter_gain(f, fc=BW, fs=FINE, order=vibrometer.FILTER_ORDER):
    ratio = math.tan(math.pi * f / fs) / math.tan(math.pi * fc / fs)
    return 1.0 / math.sqrt(1.0 + ratio ** (2 * order))


def _run(vib, theta_of_t, t_end, batch=0.01):
    """Stream theta(t) through the vibrometer in batches; return the decoded series."""
    chunks = []
    t = 0.0
    while t < t_end - 1e-12:
        t = min(t + batch, t_end)
        times = vib.sample_times(t)
        chunks.append(vib.process(theta_of_t(times)))
    return decode_chunks(chunks)


def _amplitude(x, f, fs=FS):
    """Amplitude of the f component of x by projection (x spans whole periods)."""
    t = np.arange(x.size) / fs
    c = 2.0 * np.mean(x * np.cos(2 * np.pi * f * t))
    s = 2.0 * np.mean(x * np.sin(2 * np.pi * f * t))
    return math.hypot(c, s)


def test_constant_velocity_and_ramp_lag():
    omega = 0.37  # rad/s
    vib = Vibrometer(FS, R, 0.0, BW)
    series = _run(vib, lambda t: omega * t, 0.02)
    settled = series.t > 2e-3
    np.testing.assert_allclose(series.velocity[settled], R * omega, rtol=1e-12)
    # a ramp through a unit-DC-gain filter lags by the DC group delay
    _, delay = signal.group_delay(signal.sos2tf(vib._sos), w=[1e-6], fs=FINE)
    lag = delay[0] / FINE
    np.testing.assert_allclose(series.displacement[settled],
                               R * omega * (series.t[settled] - lag), rtol=1e-9)


@pytest.mark.parametrize('f', [1000.0, 15000.0])
def test_passband_gain_is_sinc_times_butterworth(f):
    amp = 0.2  # rad/s velocity amplitude
    w = 2 * np.pi * f
    vib = Vibrometer(FS, R, 0.0, BW)
    series = _run(vib, lambda t: amp / w * np.sin(w * t), 0.05)
    tail = series.velocity[series.t >= 0.01][:int(0.04 * FS)]
    expected = R * amp * np.sinc(f / FS) * _butter_gain(f)
    assert _amplitude(tail, f) == pytest.approx(expected, rel=2e-3)


# 80 and 90 kHz fold onto 20 and 10 kHz, where the interval mean alone (the angle taken only
# at the output samples) let 0.234 and 0.109 of them through, the Butterworth after it nothing
# of that: the slip transients of a 4 kHz drive have as much velocity there as in the band
@pytest.mark.parametrize('f_in', [99e3, 90e3, 80e3, 60e3])
def test_tones_above_nyquist_are_suppressed_not_aliased(f_in):
    amp = 0.2
    w = 2 * np.pi * f_in
    vib = Vibrometer(FS, R, 0.0, BW)
    series = _run(vib, lambda t: amp / w * np.sin(w * t), 0.05)
    alias = abs(f_in - FS * round(f_in / FS))
    tail = series.velocity[series.t >= 0.01][:int(0.04 * FS)]
    got = _amplitude(tail, alias)
    # point sampling would show the full amplitude R * amp at the alias frequency; the
    # Butterworth on the fine grid cuts the tone at its true frequency before it folds
    expected = R * amp * abs(np.sinc(f_in / FS)) * _butter_gain(f_in)
    assert got == pytest.approx(expected, rel=0.05)
    assert got < 0.006 * R * amp


def _steps(t):
    """Return a stick-slip-like rotor angle: 1e-3 rad up in 9 ms, 5.5e-4 rad back in 1 ms."""
    phase = (t * 100.0) % 1.0
    return 4.5e-4 * np.floor(t * 100.0) + np.where(phase < 0.9, 1e-3 * phase / 0.9,
                                                   1e-3 - 5.5e-3 * (phase - 0.9))


@pytest.mark.parametrize('noise', [1e-6, 1e-5])
def test_any_batch_split_gives_the_same_stream(noise):
    # bit for bit, the noisy displacement too: its integral is one running sum (a cumsum
    # restarted in every batch plus the carried walk rounds differently)
    rng = np.random.default_rng(3)
    whole = _run(Vibrometer(FS, R, noise, BW, seed=7), _steps, 0.1, batch=0.1)
    vib = Vibrometer(FS, R, noise, BW, seed=7)
    chunks, t = [], 0.0
    while t < 0.1:
        t = min(t + rng.uniform(1e-6, 7e-3), 0.1)
        chunks.append(vib.process(_steps(vib.sample_times(t))))
    split = decode_chunks(chunks)
    np.testing.assert_array_equal(split.index, whole.index)
    np.testing.assert_array_equal(split.index, np.arange(int(0.1 * FS) + 1))
    np.testing.assert_array_equal(split.velocity, whole.velocity)
    np.testing.assert_array_equal(split.displacement, whole.displacement)


@pytest.mark.parametrize('noise', [0.0, 1e-5])
def test_integrated_velocity_is_the_displacement(noise):
    series = _run(Vibrometer(FS, R, noise, BW, seed=1), _steps, 0.2)
    integral = np.cumsum(series.velocity[1:]) / FS
    np.testing.assert_allclose(integral, series.displacement[1:] - series.displacement[0],
                               rtol=0, atol=1e-15 + 1e-12 * np.max(np.abs(integral)))
    if noise == 0.0:
        # and the displacement is r * theta up to the filter's lag (18 µs: 1e-5 rad at the
        # end of a 0.55 rad/s slip, 0.1 % of the 9e-3 rad travelled)
        final = series.displacement[-1] - series.displacement[0]
        assert final == pytest.approx(R * (_steps(0.2) - _steps(0.0)), rel=2e-3)


def test_noise_density_and_seed():
    density = 2e-6
    t_end = (1 << 17) / FS
    vib = Vibrometer(FS, R, density, BW, seed=11)
    n = vib.sample_times(t_end).size
    chunk = vib.process(np.zeros(n))
    f, psd = signal.welch(chunk.velocity[1000:], fs=FS, nperseg=4096)
    band = (f > 200.0) & (f < 5000.0)
    # white at the density, through the boxcar and the filter
    shape = np.array([(np.sinc(x / FS) * _butter_gain(x)) ** 2 for x in f[band]])
    np.testing.assert_allclose(np.mean(psd[band] / shape), density ** 2, rtol=0.05)
    again = Vibrometer(FS, R, density, BW, seed=11).process(np.zeros(n))
    other = Vibrometer(FS, R, density, BW, seed=12).process(np.zeros(n))
    np.testing.assert_array_equal(again.velocity, chunk.velocity)
    assert not np.allclose(other.velocity, chunk.velocity)


def test_rebase_after_reset_has_no_spike():
    vib = Vibrometer(FS, R, 0.0, BW)
    before = _run(vib, lambda t: 2.0 + 0.3 * t, 0.01)
    vib.rebase(0.0)
    times = vib.sample_times(0.02)
    after = vib.process(np.zeros(times.size))
    assert np.max(np.abs(after.velocity)) <= np.max(np.abs(before.velocity)) * 1.01
    np.testing.assert_allclose(after.displacement, 0.0, atol=1e-15)


def test_sample_grid_is_exact_and_contiguous():
    vib = Vibrometer(3e4 + 1.0 / 3.0, R, 0.0, 1e4)
    m = vib.oversampling
    got, fine = [], 0
    for t_end in np.sort(np.random.default_rng(5).uniform(0.0, 0.05, 40)):
        times = vib.sample_times(t_end)
        got.append(times)
        assert times.size == 0 or times[-1] <= t_end
        vib.process(np.zeros(times.size))
        fine += times.size
        # sample k is out once its interval is, up to fine time j = k m, and no sooner
        assert vib.next_index == (fine - 1) // m + 1
    times = np.concatenate(got)
    j = np.arange(times.size)
    np.testing.assert_array_equal(times, j / (m * vib.sample_rate))


def test_a_batch_ending_inside_a_sample_interval_never_asks_for_a_past_time():
    # the fine times of the interval a batch ends in are handed out with that batch (the
    # model has passed them when the next batch starts); the sample follows with the next
    vib = Vibrometer(FS, R, 0.0, BW)
    t_model, chunks = -math.inf, []
    for t_end in np.concatenate(([0.0], np.cumsum(np.random.default_rng(8).uniform(
            1e-6, 3e-4, 200)))):
        times = vib.sample_times(t_end)
        assert times.size == 0 or times[0] > t_model
        chunks.append(vib.process(0.37 * times))
        t_model = t_end
    series = decode_chunks(chunks)
    np.testing.assert_array_equal(series.index, np.arange(vib.next_index))
    np.testing.assert_allclose(series.velocity[series.t > 2e-3], R * 0.37, rtol=1e-12)


def test_decoded_stamps_do_not_depend_on_the_chunk_boundaries():
    # 1e9 / fs = 33332.96... ns: sample k is stamped origin + round(k / fs), exactly, however
    # the run was split into chunks (not first_stamp + round(i / fs): 1 ns off at times)
    fs = 3e4 + 1.0 / 3.0
    origin = 1_734_000_000_123_456_789
    decoded = []
    for batch in (0.1, 0.0037):
        vib = Vibrometer(fs, R, 0.0, 1e4, origin_ns=origin)
        chunks, t = [], 0.0
        while t < 0.1:
            t = min(t + batch, 0.1)
            chunks.append(encode_chunk(vib.process(np.zeros(vib.sample_times(t).size))))
        decoded.append(decode_chunks(chunks))
    exact = [origin + round(k * _NS / Fraction(fs)) for k in decoded[0].index.tolist()]
    assert decoded[0].index.size == 3001
    np.testing.assert_array_equal(decoded[0].stamp_ns, exact)
    np.testing.assert_array_equal(decoded[1].stamp_ns, exact)


def _chunks(n_chunks=6, size=1000, origin_ns=1_734_000_000_123_456_789):
    vib = Vibrometer(FS, R, 0.0, BW, origin_ns=origin_ns)
    out = []
    for j in range(n_chunks):
        times = vib.sample_times((j + 1) * size / FS - 0.5 / FS)
        out.append(vib.process(_steps(times)))
    return out


def test_encode_decode_round_trip_through_serialization():
    chunks = _chunks()
    msgs = [deserialize_message(serialize_message(encode_chunk(c)), Float64MultiArray)
            for c in chunks]
    assert msgs[0].layout.dim[0].label == 'tangential_velocity[m/s],tangential_displacement[m]'
    assert msgs[0].layout.data_offset == vibrometer.HEADER_SIZE
    back = parse_chunk(msgs[1])
    assert back.stamp_ns == chunks[1].stamp_ns
    assert (back.first_index, back.sample_rate, back.radius) == (1000, FS, R)
    np.testing.assert_array_equal(back.velocity, chunks[1].velocity)
    series = decode_chunks(msgs)
    assert series.gaps.shape == (0, 2) and series.duplicates == 0
    np.testing.assert_array_equal(series.index, np.arange(6000))
    # stamps: exact integer nanoseconds on the 10 µs grid, at a wall-clock origin
    np.testing.assert_array_equal(np.diff(series.stamp_ns), 10_000)
    assert series.t0_ns == 1_734_000_000_123_456_789
    np.testing.assert_allclose(series.t, np.arange(6000) / FS, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(series.velocity,
                                  np.concatenate([c.velocity for c in chunks]))


def test_decode_reports_gaps_and_duplicates_in_any_order():
    chunks = _chunks()
    received = [chunks[3], chunks[0], chunks[1], chunks[1], chunks[4], chunks[5]]
    series = decode_chunks(encode_chunk(c) for c in received)
    np.testing.assert_array_equal(series.gaps, [[2000, 1000]])
    assert series.duplicates == 1000
    assert series.index.size == 5000
    assert np.all(np.diff(series.index) > 0)
    assert np.all(np.diff(series.stamp_ns) > 0)


def test_decode_rejects_foreign_arrays_and_mixed_rates():
    plain = Float64MultiArray(data=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match='not a vibrometer chunk'):
        decode_chunks([plain])
    bad = encode_chunk(_chunks(1)[0])
    bad.data = bad.data[:-1]
    with pytest.raises(ValueError, match='malformed'):
        parse_chunk(bad)
    other = Chunk(0, 5e4, 0, np.zeros(3), np.zeros(3), R, BW, 0.0)
    with pytest.raises(ValueError, match='sample rate'):
        decode_chunks([_chunks(1)[0], other])
    wide = Chunk(0, FS, 0, np.zeros(3), np.zeros(3), 2 * R, BW, 0.0)
    with pytest.raises(ValueError, match='radius'):
        decode_chunks([_chunks(1)[0], wide])
    empty = decode_chunks([])
    assert empty.t.size == 0 and empty.gaps.shape == (0, 2)


@pytest.mark.parametrize('second_origin_ns', [0, 5_000_000_000])
def test_a_restarted_stream_in_the_same_messages_is_an_error_not_duplicates(second_origin_ns):
    # a restarted sim_node counts from index 0 again: in sim time with the same stamps
    # (origin 0 both times) but another signal, in wall time with new stamps
    first = _chunks(3, origin_ns=0)
    vib = Vibrometer(FS, R, 0.0, BW, origin_ns=second_origin_ns)
    second = [vib.process(2.0 * _steps(vib.sample_times(999.5 / FS)))]
    if second_origin_ns:
        second = _chunks(1, origin_ns=second_origin_ns)
    with pytest.raises(ValueError, match='index [0-9]+ comes twice.*more than one run'):
        decode_chunks(first + second)
    # each run alone decodes
    assert decode_chunks(second).index.size == 1000
    assert decode_chunks(first + first[:1]).duplicates == 1000


@pytest.mark.parametrize('kwargs,field', [
    ({'sample_rate': 0.0}, 'sample_rate'),
    ({'sample_rate': math.inf}, 'sample_rate'),
    ({'radius': 0.0}, 'radius'),
    ({'noise_density': -1e-6}, 'noise_density'),
    ({'bandwidth': 50e3}, 'bandwidth'),
    ({'sample_rate': 1e7, 'bandwidth': 1.0}, 'bandwidth'),  # below sample_rate / 1000
    ({'sample_rate': 1e7, 'bandwidth': 1e-3}, 'bandwidth'),  # was "Singular matrix"
    ({'sample_rate': 2e9, 'bandwidth': 1e8}, 'sample_rate'),  # stamps 0.5 ns apart
    ({'oversampling': 0}, 'oversampling'),
    ({'bandwidth': 'fast'}, 'bandwidth'),
    ({'seed': -1}, 'seed'),
    ({'theta0': math.nan}, 'theta'),
    ({'theta0': 'zero'}, 'theta'),
])
def test_bad_settings_name_field_and_range(kwargs, field):
    with pytest.raises(ValueError, match=field) as info:
        Vibrometer(**kwargs)
    assert 'must be' in str(info.value)


def test_non_finite_angle_is_rejected_and_stream_unchanged():
    vib = Vibrometer(FS, R, 0.0, BW)
    times = vib.sample_times(1e-3)
    with pytest.raises(ValueError, match='not finite'):
        vib.process(np.full(times.size, np.nan))
    assert vib.next_index == 0
    assert np.all(np.isfinite(vib.process(np.zeros(times.size)).velocity))


def test_rebase_to_a_non_finite_angle_is_refused_and_the_stream_stays_valid():
    vib = Vibrometer(FS, R, 0.0, BW)
    with pytest.raises(ValueError, match="'theta' = nan"):
        vib.rebase(math.nan)
    times = vib.sample_times(1e-3)
    assert np.all(np.isfinite(vib.process(np.zeros(times.size)).displacement))


def test_lowest_bandwidth_reads_rest_and_constant_velocity_exactly():
    # bandwidth = sample_rate / 1000: the filter still has DC gain 1 and settles on the input
    fs, theta0, omega = 1e4, 100.0, 0.5
    vib = Vibrometer(fs, R, 0.0, fs * vibrometer.MIN_RELATIVE_BANDWIDTH, theta0=theta0)
    sos = vib._sos
    np.testing.assert_allclose(np.sum(sos[:, :3], axis=1) / np.sum(sos[:, 3:], axis=1), 1.0,
                               rtol=1e-15)
    rest = vib.process(np.full(vib.sample_times(1.0).size, theta0))
    np.testing.assert_allclose(rest.displacement, R * theta0, rtol=1e-9)
    np.testing.assert_allclose(rest.velocity, 0.0, rtol=0, atol=1e-15)
    vib = Vibrometer(fs, R, 0.0, fs * vibrometer.MIN_RELATIVE_BANDWIDTH, theta0=theta0)
    moving = vib.process(theta0 + omega * vib.sample_times(4.0))  # 40 / bandwidth
    np.testing.assert_allclose(moving.velocity[-100:], R * omega, rtol=1e-8)


@pytest.mark.parametrize('t_end, shown', [
    (math.nan, "'t_end' = nan is not finite: must be"),
    (math.inf, "'t_end' = inf is not finite: must be"),
    (-math.inf, "'t_end' = -inf is not finite: must be"),
    (1e308, "'t_end' = 1e+308 is out of range: must be"),  # its fine-sample index is not finite
    (10 ** 400,
     "'t_end' = 1.000000e+400 (an int too large for a float) is out of range: must be"),
    (True, "'t_end' = True has the wrong type bool: must be a number"),
    ('1e-3', "'t_end' = '1e-3' has the wrong type str: must be a number"),
], ids=['nan', 'inf', '-inf', '1e308', 'int1e400', 'bool', 'str'])
def test_sample_times_refuses_a_bad_end_naming_it_and_the_stream_goes_on(t_end, shown):
    # nan and inf raised "cannot convert float NaN to integer" / a bare OverflowError
    vib = Vibrometer(FS, R, 0.0, BW)
    first = vib.sample_times(1e-3)
    vib.process(np.zeros(first.size))
    with pytest.raises(ValueError) as info:
        vib.sample_times(t_end)
    limit = 1.7976931348623157e308 / FINE
    assert str(info.value) == f'vibrometer {shown} >= {-limit:.6g} and <= {limit:.6g} s'
    assert f'{limit:.6g}' == '2.24712e+302'  # the float range over the 800 kHz fine rate
    # the stream is unchanged: the next span continues where the last one ended
    np.testing.assert_array_equal(vib.sample_times(2e-3), np.arange(first.size, 1601) / FINE)


@pytest.mark.parametrize('origin_ns', [2.9, 1.734e18, '1734000000123456789', True, None])
def test_origin_ns_must_be_an_integer_and_is_named(origin_ns):
    # a float was truncated silently (2.9 -> 2), and 'abc' raised int()'s bare ValueError
    expected = (f"vibrometer 'origin_ns' = {origin_ns!r} has the wrong type "
                f'{type(origin_ns).__name__}: must be an integer number of nanoseconds (int)')
    with pytest.raises(ValueError) as info:
        Vibrometer(origin_ns=origin_ns)
    assert str(info.value) == expected
    # the attribute sim_node sets when it starts in wall time is checked the same way
    vib = Vibrometer(origin_ns=5)
    with pytest.raises(ValueError) as info:
        vib.origin_ns = origin_ns
    assert str(info.value) == expected
    assert vib.origin_ns == 5


def test_origin_ns_takes_any_integer_type_exactly():
    origin = 1_734_000_000_123_456_789  # beyond float64's integer precision
    assert Vibrometer(origin_ns=origin).origin_ns == origin
    vib = Vibrometer(origin_ns=np.int64(origin))
    assert vib.origin_ns == origin and type(vib.origin_ns) is int
    vib.origin_ns = 7
    assert vib.process(np.zeros(vib.sample_times(0.0).size)).stamp_ns == 7
