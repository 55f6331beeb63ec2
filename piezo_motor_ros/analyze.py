"""
Analyse a recorded run: plots in the paper's style and a summary of the stepping.

``analyze BAG --output DIR`` reads a rosbag2 bag (MCAP or sqlite3; written by the built-in
recorder or by ``ros2 bag record`` of the same topics) with ``rosbags``, and writes:

* ``rotor_angle.png``: rotor angle [deg] vs time, as the paper's Figs. 8-11;
* ``vibrometer_velocity.png``: the LDV's tangential velocity, whole run and a zoom;
* ``step_sizes.png``: the net advance of every drive cycle, with the model's prediction;
* ``summary.json`` and ``summary.txt``: per drive segment, the mean step per cycle and its
  spread, the average speed, the regime, the model's unloaded (and loaded) prediction for the
  same drive and the steps lost under load.

A "step" is the net advance per drive cycle measured between the same phase points of
consecutive cycles (as :func:`piezo_motor_ros.experiments.measure_step` does), on the joint
states' exact rotor angle, after the command has taken effect and the start-up cycles passed.
"""

import argparse
import dataclasses
import json
import math
import os
import re
import sys
import time

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
import numpy as np

from piezo_motor_ros.drive import DriveCommand, DriveError
from piezo_motor_ros.model import checked_load_torque, DEFAULT_SLEW_RATE
from piezo_motor_ros.node_params import load_sim_node_params
from piezo_motor_ros.params import default_params, MotorParams, ParameterError

#: Resolution of the PNGs [dots per inch]: small files, readable at 100 %.
DPI = 90
#: Cycles after a drive change left out of the step statistics (start-up from rest).
SKIP_CYCLES = 2
#: Cycles simulated for the model's prediction of a segment's step.
PREDICTION_CYCLES = 10
#: Shortest interval between two progress reports while reading a bag [s].
PROGRESS_PERIOD = 2.0
#: Most points drawn per line; longer series are decimated by min/max pairs.
MAX_PLOT_POINTS = 20000

DEFAULT_JOINT = 'piezo_rotor'
#: Suffix of the stator joint's name (sim_node publishes ``<joint>_stator`` beside the rotor).
STATOR_SUFFIX = '_stator'
#: Base names of the topics read (any namespace).
TOPICS = ('joint_states', 'vibrometer', 'drive', 'load_torque', 'diagnostics')

_NS = 1_000_000_000


class AnalysisError(RuntimeError):
    """The bag cannot be analysed (missing topic, unreadable bag ...)."""


# ---------------------------------------------------------------------- plotting helpers
def new_figure(rows, cols, size):
    """
    Create a figure in the paper's style, drawn by the Agg backend (no display, no pyplot).

    Parameters
    ----------
    rows, cols : int
        Grid of axes.
    size : tuple of float
        Width and height [inch].

    Returns
    -------
    tuple
        ``(figure, axes)`` with ``axes`` a flat list.

    """
    fig = Figure(figsize=size, dpi=DPI, layout='constrained')
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False).ravel().tolist()
    for ax in axes:
        ax.grid(True, color='0.85', lw=0.6)
        ax.tick_params(direction='in', top=True, right=True)
    return fig, axes


def save_figure(fig, path):
    """
    Write a figure as PNG and return the path.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    path : str
        Output file.

    Returns
    -------
    str
        ``path``.

    """
    fig.savefig(path, format='png', dpi=DPI)
    return path


def decimate(t, y, max_points=MAX_PLOT_POINTS):
    """
    Thin a series for plotting, keeping each bucket's minimum and maximum (no lost spikes).

    Parameters
    ----------
    t, y : numpy.ndarray
        The series.
    max_points : int
        Most points returned.

    Returns
    -------
    tuple of numpy.ndarray
        ``(t, y)`` thinned.

    """
    n = t.size
    if n <= max_points:
        return t, y
    buckets = max_points // 2
    edges = np.linspace(0, n, buckets + 1).astype(np.int64)
    keep = []
    for a, b in zip(edges[:-1], edges[1:]):
        if b > a:
            seg = y[a:b]
            i, j = a + int(np.argmin(seg)), a + int(np.argmax(seg))
            keep.extend(sorted((i, j)))
    keep = np.array(keep)
    return t[keep], y[keep]


# ---------------------------------------------------------------------- reading the bag
@dataclasses.dataclass
class BagData:
    """
    The topics of one run, decoded.

    Attributes
    ----------
    path : str
        The bag.
    storage : str
        Storage id (``mcap`` or ``sqlite3``).
    topics : dict
        ``topic -> {'type': str, 'count': int}`` for every topic in the bag.
    joint_t, joint_position, joint_velocity, joint_effort : numpy.ndarray
        Rotor joint samples: header stamp [ns, int64], angle [rad], velocity [rad/s], friction
        torque [N·m].
    joint_log : numpy.ndarray
        Bag timestamps of the joint states [ns] (to place unstamped commands in sim time).
    stator_position : numpy.ndarray or None
        Stator angle [rad] when the joint states carry it.
    vibrometer : object or None
        :class:`piezo_motor_ros.vibrometer.VibrometerSeries`, or None without the topic.
    drive : list of tuple
        ``(bag timestamp [ns], data list)`` of every drive message.
    load_torque : list of tuple
        ``(bag timestamp [ns], value [N·m])``.
    diagnostics : list of tuple
        ``(header stamp [ns], {status name: {key: value}})``.
    custom_data : dict
        The bag's ``custom_data``.
    namespace : str or None
        Namespace of the joint states read (``'/axis1'``, ``'/'``): the motor whose stored
        parameters and diagnostics belong to this run (None: any).

    """

    path: str
    storage: str
    topics: dict
    joint_t: np.ndarray
    joint_position: np.ndarray
    joint_velocity: np.ndarray
    joint_effort: np.ndarray
    joint_log: np.ndarray
    stator_position: object
    vibrometer: object
    drive: list
    load_torque: list
    diagnostics: list
    custom_data: dict
    namespace: object = None

    @property
    def t0_ns(self):
        """Time origin of the plots and the summary: the first stamped sample [ns]."""
        first = int(self.joint_t[0])
        if self.vibrometer is not None and self.vibrometer.index.size:
            first = min(first, int(self.vibrometer.stamp_ns[0]))
        return first


def _stamp_ns(header):
    return int(header.stamp.sec) * _NS + int(header.stamp.nanosec)


def _namespace_of(node):
    """Namespace of a node's fully qualified name: ``'/axis1/sim_node'`` -> ``'/axis1'``."""
    return node.rsplit('/', 1)[0] or '/'


def _pick_topic(connections, base, namespace):
    names = sorted({c.topic for c in connections if c.topic.rsplit('/', 1)[-1] == base})
    if namespace is not None:
        ns = '/' + namespace.strip('/')
        want = '/' + base if base == 'diagnostics' or ns == '/' else f'{ns}/{base}'
        names = [n for n in names if n == want]
    if len(names) > 1:
        raise AnalysisError(f'the bag holds several {base!r} topics ({", ".join(names)}): '
                            'choose one with --namespace')
    return names[0] if names else None


def read_bag(path, namespace=None, joint=None, progress=None):
    """
    Read and decode a run's topics from a bag.

    Parameters
    ----------
    path : str
        The bag folder (with ``metadata.yaml``) or a single ``.mcap``/``.db3`` file.
    namespace : str, optional
        Namespace of the motor, when the bag holds several.
    joint : str, optional
        Rotor joint name (default: ``piezo_rotor`` if present, else the first joint).
    progress : callable, optional
        Called as ``progress(done, total)`` with message counts, at most every
        :data:`PROGRESS_PERIOD` seconds.

    Returns
    -------
    BagData
        The decoded run.

    Raises
    ------
    AnalysisError
        If the bag cannot be read or has no joint states.

    """
    from pathlib import Path

    from piezo_motor_ros.recording import import_rosbags, RecordingError
    from piezo_motor_ros.vibrometer import decode_chunks

    try:
        rb = import_rosbags()
    except RecordingError as exc:
        raise AnalysisError(str(exc)) from exc
    from rosbags.highlevel import AnyReaderError

    try:
        reader = rb.AnyReader([Path(path)], default_typestore=rb.typestore)
        reader.open()
    except (AnyReaderError, OSError) as exc:
        raise AnalysisError(f'cannot read bag {path!r}: {exc}') from exc
    try:
        conns = reader.connections
        topics = {}
        for c in conns:
            entry = topics.setdefault(c.topic, {'type': c.msgtype, 'count': 0})
            entry['count'] += c.msgcount
        chosen = {base: _pick_topic(conns, base, namespace) for base in TOPICS}
        if chosen['joint_states'] is None:
            everywhere = _pick_topic(conns, 'joint_states', None) if namespace else None
            if everywhere is not None:
                # the motor is there, in another namespace than the one asked for
                raise AnalysisError(f'namespace {namespace!r} has no joint_states topic in bag '
                                    f'{path!r}: must be the namespace of {everywhere}')
            raise AnalysisError(f'bag {path!r} has no joint_states topic (topics: '
                                f'{", ".join(sorted(topics)) or "none"})')
        by_topic = {base: [c for c in conns if c.topic == name]
                    for base, name in chosen.items() if name is not None}
        messages = {base: [] for base in by_topic}
        wanted = [c for cs in by_topic.values() for c in cs]
        base_of = {c.id: base for base, cs in by_topic.items() for c in cs}
        total = sum(c.msgcount for c in wanted)
        last = time.monotonic()
        for k, (conn, log_time, raw) in enumerate(reader.messages(connections=wanted)):
            messages[base_of[conn.id]].append((log_time, reader.deserialize(raw, conn.msgtype)))
            if progress is not None and time.monotonic() - last >= PROGRESS_PERIOD:
                last = time.monotonic()
                progress(k + 1, total)
    finally:
        reader.close()
    storage, custom = _bag_info(path)

    js = messages['joint_states']
    joint = _choose_joint(js, joint)
    rows = []
    for log_time, msg in js:
        names = list(msg.name)
        if joint not in names:
            continue
        k = names.index(joint)
        stator_name = joint + STATOR_SUFFIX
        stator = (_at(msg.position, names.index(stator_name)) if stator_name in names
                  else math.nan)
        rows.append((_stamp_ns(msg.header), log_time, _at(msg.position, k),
                     _at(msg.velocity, k), _at(msg.effort, k), stator))
    if not rows:
        names = sorted({n for _, msg in js for n in msg.name})
        raise AnalysisError(f'no joint state of joint {joint!r} in {path!r}: must be one of '
                            f'{", ".join(names) or "(no joint names)"}')
    rows.sort(key=lambda r: r[0])
    stamps = np.array([r[0] for r in rows], dtype=np.int64)
    logs = np.array([r[1] for r in rows], dtype=np.int64)
    arr = np.array([r[2:] for r in rows], dtype=np.float64)
    stator = arr[:, 3]
    vib = None
    if messages.get('vibrometer'):
        try:
            vib = decode_chunks(m for _, m in messages['vibrometer'])
        except ValueError as exc:
            raise AnalysisError(f'vibrometer in {path!r}: {exc}') from exc
    drive = [(t, [float(x) for x in m.data]) for t, m in messages.get('drive', [])]
    load = [(t, float(m.data)) for t, m in messages.get('load_torque', [])]
    diags = []
    for _, m in messages.get('diagnostics', []):
        diags.append((_stamp_ns(m.header), {s.name: {kv.key: kv.value for kv in s.values}
                                            for s in m.status}))
    return BagData(str(path), storage, topics, stamps, arr[:, 0], arr[:, 1], arr[:, 2], logs,
                   None if np.all(np.isnan(stator)) else stator, vib, drive, load, diags, custom,
                   _namespace_of(chosen['joint_states']))


def _at(values, k):
    values = list(values)
    return float(values[k]) if k < len(values) else math.nan


def _choose_joint(messages, joint):
    if joint is not None:
        return joint
    for _, msg in messages:
        names = list(msg.name)
        if names:
            return DEFAULT_JOINT if DEFAULT_JOINT in names else names[0]
    return DEFAULT_JOINT


def _bag_info(path):
    """Storage id and custom_data of a bag, from its metadata.yaml."""
    import yaml

    storage = {'.mcap': 'mcap', '.db3': 'sqlite3'}.get(os.path.splitext(str(path))[1], '')
    custom = {}
    meta_path = os.path.join(str(path), 'metadata.yaml')
    if os.path.isfile(str(path)):
        # a storage file of a bag given by itself: the bag's metadata sits beside it
        meta_path = os.path.join(os.path.dirname(str(path)), 'metadata.yaml')
    if os.path.isfile(meta_path):
        with open(meta_path, encoding='utf-8') as fh:
            info = (yaml.safe_load(fh) or {}).get('rosbag2_bagfile_information', {})
        files = [os.path.basename(f.get('path', '')) for f in info.get('files') or []]
        if os.path.isfile(str(path)) and os.path.basename(str(path)) not in files:
            return storage, custom
        storage = info.get('storage_identifier', storage)
        custom = info.get('custom_data') or {}
    return storage, custom


# ---------------------------------------------------------------------- the run's timeline
@dataclasses.dataclass
class Segment:
    """
    A span of the run with one drive command and one load.

    Attributes
    ----------
    t_start, t_end : float
        Span [s] from the first joint sample.
    command : DriveCommand or None
        The drive in force (None: not known).
    load_torque : float
        [N·m].

    """

    t_start: float
    t_end: float
    command: object
    load_torque: float


#: Prefix of the custom_data keys under which the built-in recorder stores a node's parameters.
PARAMETERS_KEY = 'piezo_motor_ros.parameters.'


def _startup_settings(custom, namespace=None):
    """
    Start-up drive and load from the parameters the built-in recorder stored.

    With several motors in the bag, only the sim_node in ``namespace`` (that of the joint
    states read) describes this run: another motor's drive and model are not this one's.
    """
    for key, value in custom.items():
        if key.startswith(PARAMETERS_KEY):
            if namespace is not None and _namespace_of(key[len(PARAMETERS_KEY):]) != namespace:
                continue
            try:
                params = json.loads(value)
            except (TypeError, ValueError):
                continue
            if 'drive.amplitude' in params:
                drive = [params.get(f'drive.{k}', d) for k, d in
                         (('amplitude', 0.0), ('frequency', 0.0), ('duty', 0.0),
                          ('direction', 1), ('cycles', 0))]
                return drive, float(params.get('load_torque', 0.0) or 0.0), params
    return None, 0.0, {}


def model_params_of(data, params_file=None):
    """
    Return the model parameters of the run.

    Parameters
    ----------
    data : BagData or None
        The run (not read when ``params_file`` is given).
    params_file : str, optional
        A ROS params YAML overriding what the bag says.

    Returns
    -------
    tuple
        ``(MotorParams, source)`` where source names where they came from.

    """
    if params_file:
        return load_sim_node_params(params_file), params_file
    _, _, node_params = _startup_settings(data.custom_data, data.namespace)
    picked = {k: v for k, v in node_params.items()
              if k in MotorParams.__dataclass_fields__}
    if picked:
        return MotorParams.from_mapping(picked, base=default_params()), 'bag custom_data'
    return default_params(), 'defaults (config/motor.yaml)'


def _to_command(values, params, max_frequency):
    if len(values) not in (4, 5):
        return None
    cmd = DriveCommand(*values[:4], *(values[4:5] or [0]))
    try:
        return cmd.validate(params.max_voltage, max_frequency)
    except DriveError:
        return None


def timeline(data, params, max_frequency=20000.0, override=None):
    """
    Split the run into segments of constant drive and load.

    Unstamped commands (``drive``, ``load_torque``) are placed in simulated time through the
    joint states' bag timestamps (the recorder's clock) and header stamps (simulated time).
    Invalid drive commands and load torques, which the node rejects, are left out.

    Parameters
    ----------
    data : BagData
        The run.
    params : MotorParams
        Model parameters (for validating commands).
    max_frequency : float
        Largest valid drive frequency [Hz].
    override : DriveCommand, optional
        Drive of the whole run, replacing the recorded commands.

    Returns
    -------
    tuple
        ``(segments, rejected)``: list of :class:`Segment` and ``{'drive': n, 'load_torque':
        m}``, the numbers of invalid messages on each topic.

    """
    t0 = data.t0_ns
    t_end = (data.joint_t[-1] - t0) * 1e-9
    # np.interp needs non-decreasing x: the bag clock is, up to a wall-clock step back
    logs = np.maximum.accumulate(data.joint_log).astype(np.float64)
    stamps = (data.joint_t - t0).astype(np.float64) * 1e-9

    def sim_time(log_ns):
        return float(np.interp(float(log_ns), logs, stamps))

    start_drive, start_load, node_params = _startup_settings(data.custom_data, data.namespace)
    events = []
    rejected = {'drive': 0, 'load_torque': 0}
    first_cmd = _to_command(start_drive, params, max_frequency) if start_drive else None
    if not node_params:
        # a bag of `ros2 bag record` has no start-up parameters: the node's diagnostics tell
        # the drive and load in force, if they were reported before the first command
        first_cmd, start_load = _reported_startup(data, sim_time, t0, first_cmd, start_load)
    if override is not None:
        first_cmd = override
    else:
        for log_ns, values in data.drive:
            cmd = _to_command(values, params, max_frequency)
            if cmd is None:
                rejected['drive'] += 1
                continue
            events.append((sim_time(log_ns), 'drive', cmd))
    for log_ns, value in data.load_torque:
        try:
            events.append((sim_time(log_ns), 'load', checked_load_torque(value)))
        except ParameterError:
            rejected['load_torque'] += 1
    events.sort(key=lambda e: e[0])
    segments = []
    cmd, load, t = first_cmd, start_load, float(stamps[0])
    for when, kind, value in events:
        if when > t:
            segments.append(Segment(t, when, cmd, load))
            t = when
        if kind == 'drive':
            cmd = value
        else:
            load = value
    segments.append(Segment(t, max(t, t_end), cmd, load))
    return [s for s in segments if s.t_end > s.t_start or len(segments) == 1], rejected


_DRIVE_TEXT = re.compile(r'^([-+.\deE]+) V, ([-+.\deE]+) Hz, duty ([-+.\deE]+), direction '
                         r'([-+]\d+), (?:continuous|burst of (\d+) cycles)$')


def parse_drive_text(text):
    """
    Parse sim_node's description of a drive (its diagnostics ``active_drive`` value).

    Parameters
    ----------
    text : str
        ``'480 V, 100 Hz, duty 0, direction +1, continuous'``, ``'DC hold at 10 V'``,
        ``'stop (0 V)'`` or ``'none'``.

    Returns
    -------
    DriveCommand or None
        The command, None for ``'none'`` or an unknown text.

    """
    text = (text or '').strip()
    if text == 'stop (0 V)':
        return DriveCommand(0.0, 0.0, 0.0, 1, 0)
    m = re.match(r'^DC hold at ([-+.\deE]+) V$', text)
    if m:
        return DriveCommand(float(m.group(1)), 0.0, 0.0, 1, 0)
    m = _DRIVE_TEXT.match(text)
    if m:
        return DriveCommand(float(m.group(1)), float(m.group(2)), float(m.group(3)),
                            int(m.group(4)), int(m.group(5) or 0))
    return None


def _motor_reports(data):
    """
    Return the diagnostics statuses of this run's sim_node, in bag order.

    ``/diagnostics`` is shared: controller_node reports there too, and so does every other
    motor of the bag. Only statuses with sim_node's keys, from a node in the namespace of the
    joint states read, describe this motor.

    Returns
    -------
    list of tuple
        ``(header stamp [ns], status name, {key: value})``.

    """
    namespace = getattr(data, 'namespace', None)
    reports = []
    for stamp, statuses in data.diagnostics:
        for name, values in statuses.items():
            if 'regime' not in values and 'active_drive' not in values:
                continue
            # sim_node names its status '<fully qualified node name>: motor'
            if namespace is not None and _namespace_of(name.split(': ', 1)[0]) != namespace:
                continue
            reports.append((stamp, name, values))
    return reports


def _reported_startup(data, sim_time, t0, first_cmd, start_load):
    first_drive = min((sim_time(t) for t, _ in data.drive), default=math.inf)
    first_load = min((sim_time(t) for t, _ in data.load_torque), default=math.inf)
    for stamp, _, values in _motor_reports(data):
        t = (stamp - t0) * 1e-9
        if 'active_drive' in values:
            if first_cmd is None and t < first_drive:
                first_cmd = parse_drive_text(values['active_drive'])
            if t < first_load:
                try:
                    start_load = float(values.get('load_torque_Nm', start_load))
                except ValueError:
                    pass
            return first_cmd, start_load
    return first_cmd, start_load


# ---------------------------------------------------------------------- stepping statistics
def cycle_steps(t, theta, t_first, t_last, frequency):
    """
    Net advance of each whole cycle between ``t_first`` and ``t_last``.

    The phase points are ``t_a + k / f`` with ``t_a`` the first sample at or after
    ``t_first``; the angle there is interpolated linearly (exact when the sample period
    divides 1/f, as at the default 500 Hz joint states and drives of 500/n Hz).

    Parameters
    ----------
    t, theta : numpy.ndarray
        Samples [s] and rotor angle [rad].
    t_first, t_last : float
        Span measured [s].
    frequency : float
        Drive frequency [Hz], > 0.

    Returns
    -------
    tuple of numpy.ndarray
        ``(phase_times, steps)``: ``n + 1`` phase points and ``n`` steps [rad].

    """
    k = int(np.searchsorted(t, t_first - 1e-12))
    if k >= t.size:
        return np.empty(0), np.empty(0)
    t_a = t[k]
    period = 1.0 / frequency
    n = int(math.floor((t_last - t_a) / period + 1e-9))
    if n < 1:
        return np.empty(0), np.empty(0)
    times = t_a + period * np.arange(n + 1)
    return times, np.diff(np.interp(times, t, theta))


def predict(command, params, load_torque=0.0, slew_rate=None):
    """
    Return the model's mean step and regime for a continuous drive (or None without one).

    Parameters
    ----------
    command : DriveCommand
        The drive (its ``cycles`` is ignored: a continuous run is simulated).
    params : MotorParams
        Model parameters.
    load_torque : float
        [N·m].
    slew_rate : float, optional
        DC slew rate of the node [V/s].

    Returns
    -------
    object
        :class:`piezo_motor_ros.experiments.StepMeasurement` or None.

    """
    from piezo_motor_ros.experiments import measure_step

    if command is None or command.frequency <= 0.0 or command.amplitude <= 0.0:
        return None
    options = {'slew_rate': slew_rate} if slew_rate else None
    return measure_step(command.amplitude, command.frequency, command.duty, command.direction,
                        PREDICTION_CYCLES, SKIP_CYCLES, params, load_torque=load_torque,
                        model_options=options)


#: Slack [s] allowed at either end of a segment for a diagnostics window that lies inside it:
#: the node stamps in batches, and a command takes effect at the end of a batch.
REPORT_SLACK = 0.05
#: Diagnostics period of the node [s], the window of the first report of a bag.
REPORT_PERIOD = 1.0


def _regime_reported(data, t0_ns, t_start, t_end):
    """
    Most frequent regime the node reported in diagnostics for a span, or None.

    A report describes the time since the report before it, so it votes only for a span that
    holds its whole window: a report whose window straddles a change of drive would give one
    segment the regime of its neighbour.
    """
    votes = {}
    # the window of a report starts at the previous report of the same node
    previous = {}
    for stamp, name, values in _motor_reports(data):
        t = (stamp - t0_ns) * 1e-9
        since = previous.get(name, t - REPORT_PERIOD)
        previous[name] = t
        if not (since >= t_start - REPORT_SLACK and t <= t_end + REPORT_SLACK):
            continue
        regime = values.get('regime')
        # a window that saw no ramp says 'idle', one without counters 'unknown': no vote
        if regime and regime not in ('idle', 'unknown'):
            votes[regime] = votes.get(regime, 0) + 1
    return max(votes, key=votes.get) if votes else None


def analyse(data, params, slew_rate=None, override=None, max_frequency=20000.0):
    """
    Compute the summary of a run.

    Parameters
    ----------
    data : BagData
        The run.
    params : MotorParams
        Model parameters (for the prediction).
    slew_rate : float, optional
        The node's DC slew rate [V/s].
    override : DriveCommand, optional
        Drive of the whole run, replacing the recorded commands.
    max_frequency : float
        Largest valid drive frequency [Hz].

    Returns
    -------
    tuple
        ``(summary dict, per-segment step series for the plots)``.

    """
    t0 = data.t0_ns
    t = (data.joint_t - t0) * 1e-9
    theta = data.joint_position
    segments, rejected = timeline(data, params, max_frequency, override)
    sample_dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    out, series = [], []
    for seg in segments:
        entry = {'t_start_s': seg.t_start, 't_end_s': seg.t_end,
                 'load_torque_nm': seg.load_torque,
                 'drive': None if seg.command is None else dataclasses.asdict(seg.command)}
        a, b = np.interp([seg.t_start, seg.t_end], t, theta)
        span = seg.t_end - seg.t_start
        entry['advance_rad'] = float(b - a)
        entry['average_speed_rad_s'] = float((b - a) / span) if span > 0 else math.nan
        cmd = seg.command
        mode = _mode(cmd)
        entry['mode'] = mode
        reported = _regime_reported(data, t0, seg.t_start, seg.t_end)
        if mode == 'sawtooth':
            delay = _start_delay(out, seg.t_start, slew_rate or DEFAULT_SLEW_RATE)
            first = seg.t_start + delay + SKIP_CYCLES / cmd.frequency
            last = seg.t_end
            if cmd.cycles:
                # a burst: whole cycles only while it surely runs. It may start as early as
                # the command's arrival (placed up to one joint sample late), so it may end
                # that early too: idle cycles after it are no steps of the drive
                last = min(last, seg.t_start - sample_dt + cmd.cycles / cmd.frequency)
            times, steps = cycle_steps(t, theta, first, last, cmd.frequency)
            entry['cycles_measured'] = int(steps.size)
            entry['mean_step_rad'] = float(np.mean(steps)) if steps.size else math.nan
            entry['step_spread_rad'] = float(np.std(steps)) if steps.size else math.nan
            unloaded = predict(cmd, params, 0.0, slew_rate)
            entry['predicted_step_rad'] = unloaded.mean_step
            entry['predicted_regime'] = unloaded.regime
            loaded = unloaded if seg.load_torque == 0.0 else predict(cmd, params,
                                                                     seg.load_torque, slew_rate)
            entry['predicted_loaded_step_rad'] = loaded.mean_step
            entry['regime'] = reported or loaded.regime
            entry['regime_source'] = 'diagnostics' if reported else 'model'
            if steps.size:
                measured = float(np.sum(steps))
                entry['step_error_vs_prediction'] = (
                    entry['mean_step_rad'] / loaded.mean_step - 1.0
                    if loaded.mean_step else math.nan)
                # steps lost: unloaded steps' worth of travel the measured cycles fell short by
                entry['steps_lost'] = (float(steps.size - measured / unloaded.mean_step)
                                       if unloaded.mean_step else math.nan)
                entry['steps_lost_fraction'] = (entry['steps_lost'] / steps.size)
            series.append((times, steps, unloaded.mean_step, loaded.mean_step))
        else:
            # without a known drive nothing says the motor was idle
            entry['regime'] = reported or ('unknown' if mode == 'unknown' else 'idle')
            entry['regime_source'] = 'diagnostics' if reported else 'drive'
        out.append(entry)
    driven = [e for e in out if e.get('cycles_measured')]
    main = max(driven, key=lambda e: e['cycles_measured']) if driven else None
    duration = float(t[-1] - t[0])
    summary = {
        'bag': data.path, 'storage': data.storage,
        'topics': data.topics,
        'duration_s': duration,
        'joint_states': {'count': int(t.size),
                         'rate_hz': float((t.size - 1) / duration) if duration > 0 else None},
        'vibrometer': _vibrometer_summary(data.vibrometer),
        'rejected_drive_commands': rejected['drive'],
        'rejected_load_torques': rejected['load_torque'],
        'average_speed_rad_s': float((theta[-1] - theta[0]) / duration) if duration > 0
        else math.nan,
        'final_angle_rad': float(theta[-1]),
        'segments': out,
    }
    for key in ('mean_step_rad', 'step_spread_rad', 'predicted_step_rad', 'regime',
                'steps_lost', 'step_error_vs_prediction'):
        summary[key] = main.get(key) if main else None
    return summary, series


def _mode(cmd):
    if cmd is None or cmd.amplitude == 0.0:
        return 'stopped' if cmd is not None else 'unknown'
    return 'dc' if cmd.frequency == 0.0 else 'sawtooth'


def _start_delay(entries, t_start, slew_rate):
    """
    Longest time [s] from a command's arrival at ``t_start`` until its sawtooth runs.

    sim_node finishes the running sawtooth period first, and from a DC level it ramps to 0 V
    at the slew rate first (480 V at 1e4 V/s: 48 ms, cycles of a backward creep). After a
    stop, the ramp or period it ended may still be under way.

    Parameters
    ----------
    entries : list of dict
        The segments before, as :func:`analyse` builds them.
    t_start : float
        Arrival of the command [s].
    slew_rate : float
        The node's DC slew rate [V/s].

    Returns
    -------
    float
        The delay, >= 0.

    """
    since = t_start
    for entry in reversed(entries):
        drive = entry['drive']
        if drive is None:
            return 0.0
        if drive['amplitude'] == 0.0:
            since = entry['t_start_s']
            continue
        if drive['frequency'] > 0.0:
            wait = 1.0 / drive['frequency']
        else:
            wait = drive['amplitude'] / slew_rate
        return max(0.0, wait - (t_start - since))
    return 0.0


def _vibrometer_summary(vib):
    if vib is None:
        return None
    # gaps lie between received samples; samples before the first received one (a lost first
    # chunk, or a recording started mid-run) show only in the first index
    return {'samples': int(vib.index.size), 'sample_rate_hz': vib.sample_rate,
            'radius_m': vib.radius, 'gaps': int(vib.gaps.shape[0]),
            'missing_samples': int(vib.gaps[:, 1].sum()) if vib.gaps.size else 0,
            'duplicates': int(vib.duplicates),
            'first_index': int(vib.index[0]) if vib.index.size else None}


# ---------------------------------------------------------------------- output
def _deg(x):
    return math.degrees(x) if x is not None and math.isfinite(x) else x


def text_table(summary):
    """
    Format the summary as a short fixed-width text table.

    Parameters
    ----------
    summary : dict
        From :func:`analyse`.

    Returns
    -------
    str
        The table.

    """
    lines = [f"bag {summary['bag']} ({summary['storage']}), {summary['duration_s']:.3f} s, "
             f"{summary['joint_states']['count']} joint states"]
    vib = summary['vibrometer']
    if vib:
        lines.append(f"vibrometer {vib['samples']} samples at {vib['sample_rate_hz']:g} Hz, "
                     f"{vib['gaps']} gaps, {vib['duplicates']} duplicates"
                     + (f"; the stream's first {vib['first_index']} samples are not in the bag"
                        if vib['first_index'] else ''))
    if summary['rejected_drive_commands'] or summary['rejected_load_torques']:
        # sim_node ignored them, so the segments leave them out too
        lines.append(f"left out as sim_node rejects them: {summary['rejected_drive_commands']} "
                     f"drive commands, {summary['rejected_load_torques']} load torques")
    head = (f"{'span [s]':>15} {'drive':>24} {'load [N·m]':>10} {'cycles':>6} "
            f"{'step [deg]':>11} {'spread':>9} {'model':>11} {'err':>7} {'lost':>6} "
            f"{'speed [rad/s]':>13} regime")
    lines += [head, '-' * len(head)]
    for s in summary['segments']:
        d = s['drive']
        drive = (f"{d['amplitude']:g} V {d['frequency']:g} Hz d{d['duty']:g} "
                 f"{d['direction']:+d}" if d else 'unknown')
        if s.get('cycles_measured'):
            err = s.get('step_error_vs_prediction')
            nums = (f"{s['cycles_measured']:>6d} {_deg(s['mean_step_rad']):>11.6f} "
                    f"{_deg(s['step_spread_rad']):>9.2e} "
                    f"{_deg(s['predicted_loaded_step_rad']):>11.6f} "
                    f"{100 * err:>6.2f}% {s['steps_lost']:>6.2f}")
        else:
            nums = f"{0:>6d} {'—':>11} {'—':>9} {'—':>11} {'—':>7} {'—':>6}"
        lines.append(f"{s['t_start_s']:>7.3f}-{s['t_end_s']:<7.3f} {drive:>24} "
                     f"{s['load_torque_nm']:>10.3g} {nums} {s['average_speed_rad_s']:>13.4g} "
                     f"{s['regime']}")
    return '\n'.join(lines) + '\n'


def plot_run(data, summary, series, output):
    """
    Write the three PNGs of a run.

    Parameters
    ----------
    data : BagData
        The run.
    summary : dict
        From :func:`analyse`.
    series : list
        Per-segment ``(phase_times, steps, unloaded_step, loaded_step)``.
    output : str
        Folder.

    Returns
    -------
    list of str
        The files written.

    """
    written = []
    t0 = data.t0_ns
    t = (data.joint_t - t0) * 1e-9
    fig, axes = new_figure(2, 1, (7.0, 6.5))
    vib = data.vibrometer
    has_vib = vib is not None and vib.index.size > 0
    tv = (vib.stamp_ns - t0) * 1e-9 if has_vib else None
    z0, z1 = _zoom_window(summary, t)
    for k, ax in enumerate(axes):
        in_zoom = (t >= z0) & (t <= z1) if k else slice(None)
        if has_vib:
            sel = (tv >= z0) & (tv <= z1) if k else slice(None)
            ax.plot(*decimate(tv[sel], np.degrees(vib.displacement[sel] / vib.radius)),
                    lw=0.6, color='0.55', label='vibrometer displacement / radius')
        ax.plot(t[in_zoom], np.degrees(data.joint_position[in_zoom]), '.-' if k else '-',
                ms=3, lw=1.0, label='rotor (joint states)')
        if k and data.stator_position is not None:
            ax.plot(t[in_zoom], np.degrees(data.stator_position[in_zoom]), lw=0.8,
                    label='stator (joint states)')
        ax.set_xlabel('Time (s)')
        ax.set_ylabel('Rotational angle (°)')
        ax.legend(fontsize=8)
    for seg in summary['segments'][1:]:
        axes[0].axvline(seg['t_start_s'], color='k', lw=0.6, ls=':')
    axes[0].set_title('(a) Rotor angle, whole run (dotted: command changes)')
    axes[1].set_title(f'(b) Zoom: {z0:.3f}-{z1:.3f} s')
    written.append(save_figure(fig, os.path.join(output, 'rotor_angle.png')))

    fig, axes = new_figure(2, 1, (7.0, 6.0))
    vib = data.vibrometer
    if vib is not None and vib.index.size:
        tv = (vib.stamp_ns - t0) * 1e-9
        axes[0].plot(*decimate(tv, vib.velocity * 1e3), lw=0.6)
        axes[0].set_title(f'Vibrometer, {vib.sample_rate / 1e3:g} kHz, r = '
                          f'{vib.radius * 1e3:g} mm')
        zoom = tv <= tv[0] + _zoom_span(summary)
        axes[1].plot(tv[zoom], vib.velocity[zoom] * 1e3, lw=0.8)
        axes[1].set_title('Zoom: start of the run')
    else:
        for ax in axes:
            ax.text(0.5, 0.5, 'no vibrometer topic in the bag', ha='center',
                    transform=ax.transAxes)
    for ax in axes:
        ax.set_xlabel('Time (s)')
        ax.set_ylabel('Tangential velocity (mm/s)')
    written.append(save_figure(fig, os.path.join(output, 'vibrometer_velocity.png')))

    fig, axes = new_figure(1, 1, (7.0, 4.0))
    ax = axes[0]
    offset = 0
    for times, steps, unloaded, loaded in series:
        cycles = offset + np.arange(1, steps.size + 1)
        ax.plot(cycles, np.degrees(steps), 'o', ms=3)
        ax.plot([cycles[0] - 0.5, cycles[-1] + 0.5] if steps.size else [], [math.degrees(loaded)]
                * (2 if steps.size else 0), 'k--', lw=1)
        if loaded != unloaded and steps.size:
            ax.plot([cycles[0] - 0.5, cycles[-1] + 0.5], [math.degrees(unloaded)] * 2, 'k:',
                    lw=1)
        offset += steps.size
    ax.set_xlabel('Cycle')
    ax.set_ylabel('Step (°/cycle)')
    ax.set_title('Net advance per cycle (dashed: model prediction; dotted: unloaded)')
    if not series:
        ax.text(0.5, 0.5, 'no sawtooth drive in the run', ha='center', transform=ax.transAxes)
    written.append(save_figure(fig, os.path.join(output, 'step_sizes.png')))
    return written


def _zoom_window(summary, t):
    """Return a window of five drive cycles after the first driven segment's start-up."""
    for s in summary['segments']:
        if s.get('cycles_measured'):
            f = s['drive']['frequency']
            start = s['t_start_s'] + SKIP_CYCLES / f
            return start, min(start + 5.0 / f, float(t[-1]))
    return float(t[0]), float(min(t[-1], t[0] + 0.05))


def _zoom_span(summary):
    for s in summary['segments']:
        if s['drive'] and s['drive']['frequency'] > 0:
            return 3.0 / s['drive']['frequency']
    return 0.03


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f'not JSON serialisable: {type(value).__name__}')


def _clean(value):
    # NaN is not JSON: write null
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_clean(v) for v in value]
    return value


def _prepare_output(output):
    """Create the output folder if missing; OSError if it is not a writable folder."""
    os.makedirs(output, exist_ok=True)
    if not os.access(output, os.W_OK | os.X_OK):
        raise PermissionError(f'output folder {output!r} is not writable')


def analyze_bag(bag, output, namespace=None, joint=None, params_file=None, override=None,
                plots=True, progress=None):
    """
    Analyse a bag and write the plots and the summary into ``output``.

    Parameters
    ----------
    bag : str
        The bag.
    output : str
        Folder (created if missing).
    namespace, joint : str, optional
        As for :func:`read_bag`.
    params_file : str, optional
        Model parameters for the prediction (default: those stored in the bag, else
        ``config/motor.yaml``).
    override : DriveCommand, optional
        The drive of the whole run, when the bag does not record it.
    plots : bool
        Write the PNGs.
    progress : callable, optional
        As for :func:`read_bag`.

    Returns
    -------
    dict
        The summary (also in ``summary.json``), with ``files`` listing what was written.

    """
    # the arguments first: a long bag takes minutes to read
    _prepare_output(output)
    given = model_params_of(None, params_file) if params_file else None
    data = read_bag(bag, namespace, joint, progress)
    params, source = given or model_params_of(data)
    _, _, node_params = _startup_settings(data.custom_data, data.namespace)
    summary, series = analyse(data, params, node_params.get('dc_slew_rate'), override,
                              float(node_params.get('max_frequency', 20000.0) or 20000.0))
    summary['params_source'] = source
    files = plot_run(data, summary, series, output) if plots else []
    table = text_table(summary)
    with open(os.path.join(output, 'summary.txt'), 'w', encoding='utf-8') as fh:
        fh.write(table)
    files.append(os.path.join(output, 'summary.txt'))
    files.append(os.path.join(output, 'summary.json'))
    summary['files'] = files
    with open(os.path.join(output, 'summary.json'), 'w', encoding='utf-8') as fh:
        json.dump(_clean(summary), fh, indent=1, default=_json_default)
    return summary


def _report_progress(done, total):
    sys.stderr.write(f'analyze: read {done}/{total} messages\n')
    sys.stderr.flush()


def main(argv=None):
    """
    Entry point of the ``analyze`` executable.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``); ROS arguments are ignored.

    Returns
    -------
    int
        Exit status (2 on a bad argument or an unreadable bag).

    """
    argv = sys.argv[1:] if argv is None else list(argv)
    if '--ros-args' in argv:
        argv = argv[:argv.index('--ros-args')]
    parser = argparse.ArgumentParser(
        prog='analyze', description="Plot a recorded run in the paper's style and summarise "
        'its stepping (mean step per cycle, spread, speed, regime, steps lost under load).')
    parser.add_argument('bag', help='rosbag2 bag folder (MCAP or sqlite3)')
    parser.add_argument('--output', '-o', required=True, help='output folder')
    parser.add_argument('--namespace', help='namespace of the motor, if the bag has several')
    parser.add_argument('--joint', help=f'rotor joint name (default {DEFAULT_JOINT})')
    parser.add_argument('--params-file', help='ROS params YAML with the model parameters '
                        '(overrides those the bag stores)')
    parser.add_argument('--drive', type=float, nargs='+', metavar='X',
                        help='the drive of the whole run, as on the drive topic: AMPLITUDE '
                        'FREQUENCY DUTY DIRECTION [CYCLES] (when the bag does not record it)')
    parser.add_argument('--no-plots', action='store_true', help='write only the summary')
    args = parser.parse_args(argv)
    # the arguments before the bag: reading a long one takes minutes
    given = None
    if args.params_file:
        try:
            given, _ = model_params_of(None, args.params_file)
        except ParameterError as exc:
            parser.exit(2, f'analyze: error: --params-file {args.params_file}: {exc}\n')
    override = None
    if args.drive is not None:
        params = given or default_params()
        shape = (f'AMPLITUDE [0, {params.max_voltage:g}] V, FREQUENCY [0, 20000] Hz, DUTY '
                 '[0, 1], DIRECTION +1/-1 [, CYCLES integer >= 0]')
        if len(args.drive) not in (4, 5):
            parser.error(f'--drive {args.drive}: {len(args.drive)} numbers, must be {shape}')
        cycles = args.drive[4] if len(args.drive) == 5 else 0
        try:
            command = DriveCommand(*args.drive[:4], cycles)
            override = command.validate(params.max_voltage, 20000.0)
        except DriveError as err:
            # the field, its value and its range, as the drive topic's rejection says them
            parser.error(f'--drive {args.drive}: {err} (--drive is {shape})')
    try:
        _prepare_output(args.output)
    except OSError as exc:
        parser.exit(2, f'analyze: error: --output {args.output}: {exc} (must be a writable '
                    'folder, created if missing)\n')
    try:
        summary = analyze_bag(args.bag, args.output, args.namespace, args.joint,
                              args.params_file, override, not args.no_plots,
                              progress=_report_progress)
    except (AnalysisError, ParameterError, OSError) as exc:
        parser.exit(2, f'analyze: error: {exc}\n')
    sys.stdout.write(text_table(summary))
    return 0


if __name__ == '__main__':
    sys.exit(main())
