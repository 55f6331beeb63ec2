"""
Lossless recording of runs as rosbag2 bags (MCAP by default, sqlite3 optional).

Two ways in:

* :class:`BagRecorder`, in process: :meth:`BagRecorder.attach` taps every publisher (and every
  subscription) of a node, so each message the node publishes is written to the bag as it is
  published; nothing goes through DDS, so nothing can be dropped. Messages can also be fed
  directly with :meth:`BagRecorder.write`.
* the ``record`` executable: a node that subscribes to every topic of a namespace (and
  ``/diagnostics``, ``/clock``) with KEEP_ALL history and the reliability the publishers offer,
  as ``ros2 bag record`` would, and writes what it receives. With ``--with-sim-node`` it
  runs sim_node in the recorder's process and taps it; ``--sim-duration T`` then ends the
  bag exactly at simulated time T: sim_node advances in whole batches
  (1 / ``integrator.batch_rate``, 10 ms by default), and what the batch that reaches T
  simulated after it (joint states, ``/clock``, the end of a vibrometer chunk) is left out
  (:class:`SimTimeCut`), as stderr says. Exit status 0 after a recording, 1 when the bag
  cannot be created, 2 on a bad argument (``--ros-args`` values included).

The bags are written by the ``rosbags`` library's rosbag2 writer (format version 9, as Jazzy's
rosbag2 writes it), with ``metadata.yaml``, CDR-serialised messages (``rclpy.serialization``,
byte for byte what DDS carries) and the message definitions and type hashes of ROS 2 Jazzy, so
``ros2 bag info/play``, ``rosbags`` and the ``mcap`` tools read them. The bag's timestamps are
the recorder's clock when each message was published or received (the node's clock when
attached: simulated time in ``time_mode: sim`` with ``use_sim_time``; with ``record
--use-sim-time`` the recorder node's ``/clock`` time for every topic, tapped or not, 0 until the
first ``/clock`` arrives); the samples' own simulated times are in the messages' headers.
"""

import argparse
import collections
import dataclasses
import datetime
import json
import math
import os
import shutil
import signal
import sqlite3
import sys
import threading
import time

from piezo_motor_ros import __version__

#: Storage plugins: rosbag2 storage id -> rosbags' StoragePlugin member name.
STORAGE_IDS = {'mcap': 'MCAP', 'sqlite3': 'SQLITE3'}
DEFAULT_STORAGE = 'mcap'
#: rosbag2 metadata version written (the one ROS 2 Jazzy writes).
BAG_VERSION = 9

INSTALL_HINT = ('recording and analysis need the `rosbags` library, a pure-Python rosbag2 '
                'reader/writer: pip install rosbags (on the ROS route, Ubuntu 24.04: '
                '`pip install --user --break-system-packages rosbags`, for the interpreter '
                'that runs ros2 run: /usr/bin/python3)')

#: Topics never recorded: the ROS graph's own chatter.
EXCLUDED_TOPICS = ('/rosout', '/parameter_events')
DIAGNOSTICS = '/diagnostics'
#: Absolute topics recorded besides those of the namespace.
GLOBAL_TOPICS = (DIAGNOSTICS, '/clock')

#: Prefix of the keys this package puts in the bag's ``custom_data``.
CUSTOM_PREFIX = 'piezo_motor_ros.'


class RecordingError(RuntimeError):
    """A bag cannot be written (missing library, bad storage, existing folder ...)."""


def import_rosbags():
    """
    Import the parts of ``rosbags`` the recorder and the analysis use.

    Returns
    -------
    types.SimpleNamespace
        ``Writer``, ``StoragePlugin``, ``AnyReader``, ``typestore`` (ROS 2 Jazzy) and the QoS
        enums.

    Raises
    ------
    RecordingError
        When ``rosbags`` is not installed, saying how to install it.

    """
    import types

    try:
        from rosbags import interfaces
        from rosbags.highlevel import AnyReader
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import get_typestore, Stores
    except ImportError as exc:
        raise RecordingError(f'{INSTALL_HINT} (import failed: {exc})') from exc
    return types.SimpleNamespace(Writer=Writer, StoragePlugin=StoragePlugin, AnyReader=AnyReader,
                                 typestore=get_typestore(Stores.ROS2_JAZZY),
                                 interfaces=interfaces)


def message_type_name(msg_class):
    """
    Return the ROS type name of a generated message class, e.g. ``'std_msgs/msg/Float64'``.

    Parameters
    ----------
    msg_class : type
        A rosidl-generated Python message class.

    Returns
    -------
    str
        ``package/msg/Name``.

    """
    parts = msg_class.__module__.split('.')
    return f'{parts[0]}/{parts[1]}/{msg_class.__name__}'


def _qos_to_rosbags(qos, rb):
    """Convert an rclpy QoSProfile to the rosbags Qos tuple stored in the metadata."""
    i = rb.interfaces

    def duration(d):
        ns = d.nanoseconds if hasattr(d, 'nanoseconds') else 0
        if ns >= 2 ** 63 - 1 or ns < 0:
            # rclpy's "infinite" duration: rosbag2 writes the RMW default for it
            return i.QosTime(2147483647, 4294967295)
        return i.QosTime(ns // 1_000_000_000, ns % 1_000_000_000)

    def enum(cls, policy):
        try:
            return cls[policy.name.upper()]
        except KeyError:
            return cls.UNKNOWN

    return i.Qos(enum(i.QosHistory, qos.history), int(qos.depth),
                 enum(i.QosReliability, qos.reliability),
                 enum(i.QosDurability, qos.durability), duration(qos.deadline),
                 duration(qos.lifespan), enum(i.QosLiveliness, qos.liveliness),
                 duration(qos.liveliness_lease_duration),
                 bool(qos.avoid_ros_namespace_conventions))


def _jsonable(value):
    if isinstance(value, (bool, int, str)) or value is None:
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else repr(value)
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    try:
        return [_jsonable(v) for v in value]
    except TypeError:
        return repr(value)


class BagRecorder:
    """
    Write ROS messages into a new rosbag2 bag, from any thread, dropping nothing.

    Parameters
    ----------
    path : str
        Bag folder to create (must not exist).
    storage : str
        ``'mcap'`` (default) or ``'sqlite3'``.
    clock : callable, optional
        Returns the bag timestamp [ns] of a message written without one (default: wall clock).
    custom_data : dict, optional
        String key/values stored in ``metadata.yaml``'s ``custom_data``.

    Raises
    ------
    RecordingError
        If ``rosbags`` is missing, the storage is unknown or the folder exists.

    Notes
    -----
    Use as a context manager or call :meth:`close`, which writes the index and
    ``metadata.yaml``; a bag that is never closed is incomplete.

    """

    def __init__(self, path, storage=DEFAULT_STORAGE, clock=None, custom_data=None):
        if storage not in STORAGE_IDS:
            raise RecordingError(f'storage = {storage!r}: must be one of '
                                 f'{", ".join(STORAGE_IDS)}')
        self._rb = import_rosbags()
        from rosbags.rosbag2.errors import WriterError

        self.path = os.fspath(path)
        self.storage = storage
        self._clock = clock if clock is not None else time.time_ns
        self._lock = threading.Lock()
        self._connections = {}
        self._counts = {}
        self._tapped_publishers = set()
        self._claimed = set()
        self._tapped_nodes = set()
        try:
            # rosbags refuses an existing path already in the constructor
            self._writer = self._rb.Writer(
                self.path, version=BAG_VERSION,
                storage_plugin=getattr(self._rb.StoragePlugin, STORAGE_IDS[storage]))
            self._writer.open()
            if storage == 'sqlite3':
                self._share_sqlite_connection()
        except (WriterError, OSError, sqlite3.Error) as exc:
            # OSError: a folder that cannot be made (no permission, a file in the path, a
            # read-only file system) is as much a bad output as an existing one
            raise RecordingError(f'cannot create bag {self.path!r}: {exc}') from exc
        self.set_custom_data('recorder', f'piezo_motor_ros {__version__} BagRecorder')
        for key, value in (custom_data or {}).items():
            self.set_custom_data(key, value)
        self._closed = False

    def _share_sqlite_connection(self):
        # rosbags opens the .db3 with sqlite3's default check_same_thread=True, so writing
        # from any thread but the constructor's (an executor's thread, a MultiThreadedExecutor's
        # callbacks) would raise ProgrammingError. Every access goes through self._lock, so the
        # same database reopened for use from any thread is safe; its schema is committed.
        db = getattr(self._writer, 'storage', None)
        if not all(hasattr(db, name) for name in ('conn', 'cursor', 'path')):
            return  # another rosbags than requirements.txt pins: its own connection stays
        db.conn.close()
        db.conn = sqlite3.connect(f'file:{db.path}', uri=True, check_same_thread=False)
        db.cursor = db.conn.cursor()

    # ------------------------------------------------------------------ writing
    @property
    def counts(self):
        """Messages written so far, by topic (a copy)."""
        with self._lock:
            return dict(self._counts)

    @property
    def claimed_topics(self):
        """Topics fed by in-process taps (a subscriber must not record them again)."""
        with self._lock:
            return set(self._claimed)

    @property
    def tapped_nodes(self):
        """Fully qualified names of the nodes attached with :meth:`attach`."""
        with self._lock:
            return set(self._tapped_nodes)

    @property
    def closed(self):
        """Return True once :meth:`close` has run."""
        return self._closed

    def set_custom_data(self, key, value):
        """
        Store a key/value in the bag's ``custom_data`` (prefixed ``piezo_motor_ros.``).

        Parameters
        ----------
        key : str
            Key without prefix.
        value : str or object
            A string, or anything JSON-serialisable (stored as JSON).

        """
        if not isinstance(value, str):
            value = json.dumps(_jsonable(value))
        with self._lock:
            self._writer.set_custom_data(CUSTOM_PREFIX + key, value)

    def add_topic(self, topic, msgtype, qos=None):
        """
        Declare a topic (done implicitly by :meth:`write`).

        Parameters
        ----------
        topic : str
            Fully qualified topic name.
        msgtype : str
            ROS type name, e.g. ``'sensor_msgs/msg/JointState'``.
        qos : rclpy.qos.QoSProfile, optional
            The publisher's QoS, stored as the topic's offered QoS.

        Raises
        ------
        RecordingError
            If the type is not a ROS 2 Jazzy type known to ``rosbags`` or the topic was
            declared with another type.

        """
        with self._lock:
            self._add_topic(topic, msgtype, qos)

    def _add_topic(self, topic, msgtype, qos):
        known = self._connections.get(topic)
        if known is not None:
            if known.msgtype != msgtype:
                raise RecordingError(f'topic {topic!r} is recorded as {known.msgtype}, not '
                                     f'{msgtype}')
            return known
        store = self._rb.typestore
        if msgtype not in store.fielddefs:
            raise RecordingError(f'type {msgtype!r} of topic {topic!r} is not a ROS 2 Jazzy '
                                 'standard type known to rosbags')
        offered = [] if qos is None else [_qos_to_rosbags(qos, self._rb)]
        conn = self._writer.add_connection(topic, msgtype, typestore=store,
                                           offered_qos_profiles=offered)
        self._connections[topic] = conn
        self._counts[topic] = 0
        return conn

    def write(self, topic, msg, timestamp=None, msgtype=None, qos=None):
        """
        Write one message.

        Parameters
        ----------
        topic : str
            Fully qualified topic name.
        msg : object or bytes
            An rclpy message, or its CDR serialisation (then ``msgtype`` is required unless
            the topic is declared).
        timestamp : int, optional
            Bag timestamp [ns]; default: the recorder's clock.
        msgtype : str, optional
            ROS type name (default: from the message's class).
        qos : rclpy.qos.QoSProfile, optional
            Offered QoS, used when the topic is new.

        """
        if isinstance(msg, (bytes, bytearray, memoryview)):
            data = bytes(msg)
        else:
            from rclpy.serialization import serialize_message

            msgtype = msgtype or message_type_name(type(msg))
            data = serialize_message(msg)
        stamp = int(self._clock() if timestamp is None else timestamp)
        with self._lock:
            if self._closed:
                return
            conn = self._connections.get(topic)
            if conn is None:
                if msgtype is None:
                    raise RecordingError(f'topic {topic!r}: give msgtype for raw bytes')
                conn = self._add_topic(topic, msgtype, qos)
            self._writer.write(conn, stamp, data)
            self._counts[topic] += 1

    # ------------------------------------------------------------------ in-process taps
    def attach(self, node, publishers=True, subscriptions=True, parameters=True, exclude=(),
               clock=None, keep=None):
        """
        Record everything ``node`` publishes (and receives) from now on, in process.

        Each publisher's ``publish`` is wrapped to write the message after publishing it; each
        subscription's callback is wrapped to write what arrives, except on topics that a
        tapped publisher already records (so one process holding publisher and subscriber is
        not recorded twice). Bag timestamps come from the node's clock unless ``clock`` is
        given. Publishers and subscriptions created after the call are not tapped.

        Parameters
        ----------
        node : rclpy.node.Node
            The node.
        publishers, subscriptions : bool
            What to tap.
        parameters : bool
            Store the node's parameters in ``custom_data`` (key ``parameters.<node name>``).
        exclude : iterable of str
            Fully qualified topics not to tap (e.g. ``/diagnostics`` when other processes
            publish it too and a subscriber records it).
        clock : callable, optional
            Returns the bag timestamp [ns] of each tapped message (default: the node's clock),
            e.g. the ``/clock`` time of the recorder's node for ``record --use-sim-time``.
        keep : callable, optional
            ``keep(topic, msg)`` for each message a tapped publisher publishes: returns the
            message to write (``msg`` or a shortened copy) or None to leave it out of the bag,
            e.g. :class:`SimTimeCut`. What the node publishes is not changed.

        Returns
        -------
        BagRecorder
            ``self``.

        """
        with self._lock:
            self._tapped_nodes.add(node.get_fully_qualified_name())
        if clock is not None:
            stamp = clock
        else:
            node_clock = node.get_clock()

            def stamp():
                return node_clock.now().nanoseconds

        if publishers:
            for pub in list(node.publishers):
                topic = pub.topic_name
                if topic in EXCLUDED_TOPICS or topic in exclude:
                    continue
                self.add_topic(topic, message_type_name(pub.msg_type), pub.qos_profile)
                with self._lock:
                    self._tapped_publishers.add(topic)
                    self._claimed.add(topic)
                pub.publish = self._tap_publish(pub.publish, topic, stamp, keep)
        if subscriptions:
            for sub in list(node.subscriptions):
                topic = sub.topic_name
                if topic in EXCLUDED_TOPICS or topic in exclude or sub.raw:
                    continue
                with self._lock:
                    self._claimed.add(topic)
                sub.callback = self._tap_callback(sub.callback, topic,
                                                  message_type_name(sub.msg_type), stamp)
        if parameters:
            self.set_custom_data(f'parameters.{node.get_fully_qualified_name()}',
                                 node_parameters(node))
        return self

    def _tap_publish(self, publish, topic, stamp, keep):
        def tapped(msg):
            publish(msg)
            kept = msg if keep is None else keep(topic, msg)
            if kept is not None:
                self.write(topic, kept, stamp())
        return tapped

    def _tap_callback(self, callback, topic, msgtype, stamp):
        import inspect

        def record(msg):
            if topic not in self._tapped_publishers:
                self.write(topic, msg, stamp(), msgtype)

        try:
            inspect.signature(callback).bind(object())
        except TypeError:
            # rclpy passes the MessageInfo only to a callback that cannot take the message
            # alone, and decides from the callback it holds: the tap must take exactly what the
            # node's own callback takes, or rclpy would stop passing the info it needs
            def tapped(msg, info):
                record(msg)
                return callback(msg, info)
        else:
            def tapped(msg):
                record(msg)
                return callback(msg)
        return tapped

    # ------------------------------------------------------------------ closing
    def close(self):
        """Finish the bag: write the storage index and ``metadata.yaml``. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._writer.close()

    def __enter__(self):
        """Return the recorder."""
        return self

    def __exit__(self, *exc):
        """Close the bag."""
        self.close()


def node_parameters(node):
    """
    Return a node's parameters as a JSON-friendly dict.

    Parameters
    ----------
    node : rclpy.node.Node
        The node.

    Returns
    -------
    dict
        ``name -> value``.

    """
    names = node.list_parameters([], 0).names
    return {p.name: _jsonable(p.value) for p in node.get_parameters(names)}


class SimTimeCut:
    """
    Leave out of a bag what a sim_node simulated after a given simulated time.

    sim_node advances in whole batches (1 / ``integrator.batch_rate``, 10 ms by default; in
    ``time_mode: wall`` up to "now"), so the batch that reaches the end usually runs past it.
    Given to :meth:`BagRecorder.attach` as ``keep``, this writes nothing stamped after the end:
    joint states and ``/clock`` messages after it are left out, and a vibrometer chunk that
    runs past it is cut after its last sample at or before it. Other messages (diagnostics,
    whose stamps are the node's clock, not simulated time) are kept.

    Parameters
    ----------
    sim : piezo_motor_ros.sim_node.SimNode
        The node (not spun yet, or spun from the start with this cut in place).
    end : float
        Simulated time [s] of the last thing to keep, > 0.

    Attributes
    ----------
    left_out : collections.Counter
        Messages left out, by topic.
    shortened : collections.Counter
        Vibrometer chunks cut short, by topic.

    """

    def __init__(self, sim, end):
        self._sim = sim
        self.end = float(end)
        self._vibrometer = sim.resolve_topic_name('vibrometer')
        self.left_out = collections.Counter()
        self.shortened = collections.Counter()

    def end_ns(self):
        """Return the stamp [ns] of simulated time ``end``, as sim_node stamps its samples."""
        # sim_node's own model-time -> stamp mapping: 0 in time_mode sim, the wall time of
        # its first batch in time_mode wall (known only once it ran), one rounding like its
        # stamps, so that a sample at exactly `end` is kept
        return self._sim.stamp_ns(self.end)

    def __call__(self, topic, msg):
        """
        Return ``msg``, a copy cut at the end, or None when all of it is after the end.

        Parameters
        ----------
        topic : str
            Fully qualified topic the node published on.
        msg : object
            The message.

        Returns
        -------
        object or None
            What to write.

        """
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState

        if isinstance(msg, JointState):
            stamp = msg.header.stamp
        elif isinstance(msg, Clock):
            stamp = msg.clock
        elif topic == self._vibrometer:
            return self._cut_chunk(topic, msg)
        else:
            return msg
        if stamp.sec * 1_000_000_000 + stamp.nanosec <= self.end_ns():
            return msg
        self.left_out[topic] += 1
        return None

    def _cut_chunk(self, topic, msg):
        import numpy as np
        from piezo_motor_ros.vibrometer import encode_chunk, parse_chunk

        chunk = parse_chunk(msg)
        # sample k is at simulated time k / fs; rounded to ns as the chunk stamps are, and
        # compared with `end` rounded the same way, a sample stamped at the end is kept
        index = np.arange(chunk.first_index, chunk.first_index + len(chunk))
        kept = int(np.count_nonzero(
            np.rint(index / chunk.sample_rate * 1e9) <= round(self.end * 1e9)))
        if kept == len(chunk):
            return msg
        if kept == 0:
            self.left_out[topic] += 1
            return None
        self.shortened[topic] += 1
        return encode_chunk(dataclasses.replace(chunk, velocity=chunk.velocity[:kept],
                                                displacement=chunk.displacement[:kept]))


# ---------------------------------------------------------------------- the `record` node
def _subscription_qos(publisher_infos):
    """KEEP_ALL with the reliability and durability every publisher can serve."""
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

    reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                   for i in publisher_infos)
    latched = publisher_infos and all(
        i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in publisher_infos)
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000,
                      reliability=(ReliabilityPolicy.RELIABLE if reliable
                                   else ReliabilityPolicy.BEST_EFFORT),
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                  else DurabilityPolicy.VOLATILE))


def _import_message(msgtype):
    import importlib

    package, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def in_namespace(topic, namespace):
    """
    Tell whether a topic is recorded for a namespace.

    Parameters
    ----------
    topic : str
        Fully qualified topic name.
    namespace : str
        ``'/'`` or ``'/axis1'``.

    Returns
    -------
    bool
        True for topics under the namespace and the global ones (``/diagnostics``,
        ``/clock``), never for ``/rosout`` or ``/parameter_events``.

    """
    if topic in EXCLUDED_TOPICS:
        return False
    if topic in GLOBAL_TOPICS:
        return True
    ns = '/' + namespace.strip('/')
    return ns == '/' or topic.startswith(ns + '/')


class RecordNode:
    """
    Subscribe to every topic of a namespace as it appears and write what arrives.

    Parameters
    ----------
    recorder : BagRecorder
        Where to write.
    namespace : str
        ``'/'`` for everything, or a node namespace such as ``'/axis1'``.
    topics : list of str, optional
        Record only these (relative names resolve against ``namespace``).
    context : rclpy.Context, optional
        Private context (tests).
    use_sim_time : bool
        Stamp the bag with ``/clock`` time, as ``ros2 bag record --use-sim-time``.

    """

    #: Period of the look-up for new topics [s].
    DISCOVERY_PERIOD = 0.1

    def __init__(self, recorder, namespace='/', topics=None, context=None, use_sim_time=False):
        from rclpy.node import Node
        from rclpy.parameter import Parameter

        self.recorder = recorder
        self.namespace = '/' + namespace.strip('/')
        overrides = [Parameter('use_sim_time', Parameter.Type.BOOL, True)] if use_sim_time \
            else []
        self.node = Node('piezo_recorder', namespace=self.namespace, context=context,
                         parameter_overrides=overrides, start_parameter_services=False)
        self._wanted = None
        if topics:
            self._wanted = {self._resolve(t) for t in topics}
        self._subs = {}
        #: System time [ns] after which received messages are no longer written (see drain)
        self._stop_ns = None
        self.discover()
        self._timer = self.node.create_timer(self.DISCOVERY_PERIOD, self.discover)

    def _resolve(self, topic):
        if topic.startswith('/'):
            return topic
        return (self.namespace.rstrip('/') + '/' + topic) if self.namespace != '/' \
            else '/' + topic

    def discover(self):
        """Subscribe to recordable topics that have appeared since the last look."""
        claimed = self.recorder.claimed_topics
        for topic, types in self.node.get_topic_names_and_types():
            shared = topic == DIAGNOSTICS and topic in claimed
            if topic in self._subs or (topic in claimed and not shared) or not types:
                continue
            if self._wanted is not None and topic not in self._wanted:
                continue
            if self._wanted is None and not in_namespace(topic, self.namespace):
                continue
            infos = self.node.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            msgtype = types[0]
            try:
                msg_class = _import_message(msgtype)
                self.recorder.add_topic(topic, msgtype, infos[0].qos_profile)
            except (ImportError, AttributeError, ValueError, RecordingError) as exc:
                self.node.get_logger().warning(f'not recording {topic} ({msgtype}): {exc}')
                self._subs[topic] = None
                continue
            clock = self.node.get_clock()

            def callback(data, info, _topic=topic, _shared=shared):
                if self._stop_ns is not None and info['received_timestamp'] > self._stop_ns:
                    return
                if _shared and self._from_tapped_node(data):
                    return
                self.recorder.write(_topic, data, clock.now().nanoseconds)

            self._subs[topic] = self.node.create_subscription(
                msg_class, topic, callback, _subscription_qos(infos), raw=True)
            self.node.get_logger().info(f'recording {topic} ({msgtype})')

    def _from_tapped_node(self, data):
        # /diagnostics is shared by every node: an attached node's own statuses are already
        # recorded by its tap (status names follow diagnostic_updater's "<node>: <task>")
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.serialization import deserialize_message

        msg = deserialize_message(data, DiagnosticArray)
        prefixes = tuple(n + ':' for n in self.recorder.tapped_nodes)
        return bool(msg.status) and all(st.name.startswith(prefixes) for st in msg.status)

    def drain(self, executor, timeout=5.0):
        """
        Write every message received until now that still waits in a subscription's queue.

        Stopping the executor leaves the KEEP_ALL queues holding what DDS has delivered but no
        callback has taken yet (a burst, a recorder behind its publishers); that was received
        while recording and belongs in the bag. Messages received from now on do not, so that
        publishers which go on publishing neither extend the recording nor keep this going.

        Parameters
        ----------
        executor : rclpy.executors.Executor
            The executor this node is in.
        timeout : float
            Longest time spent [s].

        """
        self._stop_ns = time.time_ns()
        deadline = time.monotonic() + timeout
        # an executor takes one message per ready subscription per wait: once as many spins in
        # a row as there are entities (subscriptions, the discovery timer, the /clock
        # subscription of use_sim_time) plus one have written nothing, no queue holds a
        # message received before the stop
        quiet_needed = len(self._subs) + 3
        quiet = 0
        while quiet < quiet_needed and time.monotonic() < deadline:
            before = sum(self.recorder.counts.values())
            executor.spin_once(timeout_sec=0.02)
            quiet = quiet + 1 if sum(self.recorder.counts.values()) == before else 0

    @property
    def topics(self):
        """Topics subscribed to."""
        return sorted(t for t, s in self._subs.items() if s is not None)

    def destroy(self):
        """Destroy the node (the recorder stays open)."""
        self.node.destroy_node()


def default_bag_name(now=None):
    """Return ``piezo_YYYYmmdd-HHMMSS``, a new bag folder name like rosbag2's."""
    now = datetime.datetime.now() if now is None else now
    return now.strftime('piezo_%Y%m%d-%H%M%S')


def main(argv=None):
    """
    Entry point of the ``record`` executable.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``); ``--ros-args ...`` go to rclpy (and to
        ``sim_node`` with ``--with-sim-node``).

    Returns
    -------
    int
        Exit status: 0 after a recording; 1 when the bag cannot be created; 2 on a bad
        argument (also a bad ``--ros-args`` parameter of ``--with-sim-node``, or a
        ``--ros-args`` file rcl cannot read), and then no bag is left behind.

    """
    argv = sys.argv[1:] if argv is None else list(argv)
    ros_args = []
    if '--ros-args' in argv:
        k = argv.index('--ros-args')
        argv, ros_args = argv[:k], argv[k:]
    parser = argparse.ArgumentParser(
        prog='record', description='Record every topic of the simulated motor (and '
        '/diagnostics) into a rosbag2 bag (MCAP by default) with KEEP_ALL QoS, until '
        '--duration, --sim-duration or Ctrl-C. With --with-sim-node the motor runs in this '
        'process and is recorded losslessly.',
        epilog='examples:\n  record -o run1 --duration 10\n'
        '  record -o run2 --with-sim-node --sim-duration 1.0 --ros-args --params-file '
        'config/motor.yaml -p time_mode:=sim -p real_time_factor:=0.0 '
        '-p drive.amplitude:=480.0 -p drive.frequency:=100.0',
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--output', '-o', help='bag folder to create (default: '
                        'piezo_<date>-<time>)')
    parser.add_argument('--duration', type=float, help='stop after this many seconds of '
                        'wall time (default: until SIGINT/SIGTERM)')
    parser.add_argument('--namespace', help='record the topics under this namespace, e.g. '
                        "/axis1 (default: all; with --with-sim-node: the node's namespace)")
    parser.add_argument('--topics', nargs='+', help='record only these topics over DDS '
                        '(relative names resolve against --namespace)')
    parser.add_argument('--storage', '-s', default=DEFAULT_STORAGE, choices=list(STORAGE_IDS),
                        help='storage plugin (default: mcap)')
    parser.add_argument('--use-sim-time', action='store_true', help='stamp the bag with /clock '
                        'time')
    parser.add_argument('--with-sim-node', action='store_true', help='start sim_node in this '
                        'process (settings from --ros-args) and record everything it publishes '
                        'and receives through in-process taps: nothing can be dropped')
    parser.add_argument('--sim-duration', type=float, help='with --with-sim-node: stop when '
                        'the simulated time reaches this many seconds; the bag ends exactly '
                        'there (sim_node runs in whole batches, 1 / integrator.batch_rate: '
                        'what the last batch simulated past it is left out)')
    args = parser.parse_args(argv)
    for name in ('duration', 'sim_duration'):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value > 0):
            parser.error(f'--{name.replace("_", "-")} = {value!r} s: must be finite and > 0')
    if args.sim_duration is not None and not args.with_sim_node:
        parser.error('--sim-duration needs --with-sim-node')
    _check_names(parser, args)
    output = args.output or default_bag_name()
    if os.path.lexists(output):
        # as ros2 bag record: an existing bag or file is never overwritten
        parser.error(f'--output {output}: exists already; give a new path')
    # from the moment the bag exists, SIGINT/SIGTERM only ask to stop, so that the bag is
    # always closed (index and metadata.yaml), even when they come during the start-up
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        recorder = BagRecorder(output, args.storage, custom_data={
            'command': ' '.join(['record'] + argv + ros_args)})
    except RecordingError as exc:
        parser.exit(1, f'record: error: {exc}\n')
    return _spin_record(recorder, args, ros_args, output, stop)


def _check_names(parser, args):
    # rcl would refuse these only once the bag exists (a namespace with a traceback, a topic
    # name by never matching anything): say so now, as for any other bad argument
    from rclpy.exceptions import InvalidNamespaceException, InvalidTopicNameException
    from rclpy.validate_full_topic_name import validate_full_topic_name
    from rclpy.validate_namespace import validate_namespace

    namespace = '/' + (args.namespace or '').strip('/')
    try:
        validate_namespace(namespace)
    except InvalidNamespaceException as exc:
        parser.error(f'--namespace {args.namespace!r}: {str(exc).splitlines()[0].rstrip(":")}')
    for topic in args.topics or ():
        full = topic if topic.startswith('/') else namespace.rstrip('/') + '/' + topic
        try:
            validate_full_topic_name(full)
        except InvalidTopicNameException as exc:
            parser.error(f'--topics {topic!r}: {str(exc).splitlines()[0].rstrip(":")}')


def _spin_record(recorder, args, ros_args, output, stop):
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    try:
        rclpy.init(args=['record'] + ros_args,
                   signal_handler_options=rclpy.SignalHandlerOptions.NO)
    except RuntimeError as error:
        # rcl refuses the ROS arguments (e.g. a --params-file it cannot open or parse): the bag
        # made for this run holds nothing
        recorder.close()
        shutil.rmtree(output, ignore_errors=True)
        sys.stderr.write(f'record: error: bad ROS arguments: {error}\n')
        return 2
    executor = SingleThreadedExecutor()
    sim = rec = cut = None
    status = 0

    def recorder_time():
        # --use-sim-time: the taps stamp with the recorder node's clock (/clock time) like the
        # DDS subscriptions, not with sim_node's own clock, which is the system time unless
        # sim_node has use_sim_time itself; nothing is tapped before the node exists
        return rec.node.get_clock().now().nanoseconds if rec is not None else 0

    try:
        namespace = args.namespace
        if args.with_sim_node:
            from piezo_motor_ros.params import ParameterError
            from piezo_motor_ros.sim_node import SimNode
            from rclpy.exceptions import ParameterException

            try:
                sim = SimNode()
            except (ParameterError, ParameterException) as exc:
                # a bad --ros-args value is a bad argument of this run, as a --ros-args file
                # rcl cannot read is (exit 2 above); sim_node alone exits 1 for it
                sys.stderr.write(f'record: error: bad sim_node parameters: {exc}\n')
                status = 2
            else:
                if args.sim_duration is not None:
                    cut = SimTimeCut(sim, args.sim_duration)
                recorder.attach(sim, clock=recorder_time if args.use_sim_time else None,
                                keep=cut)
                executor.add_node(sim)
                namespace = namespace or sim.get_namespace()
        if status == 0:
            namespace = namespace or '/'
            recorder.set_custom_data('namespace', namespace)
            rec = RecordNode(recorder, namespace, args.topics, use_sim_time=args.use_sim_time)
            executor.add_node(rec.node)
            sys.stderr.write(f'record: writing {output} ({args.storage}); Ctrl-C to stop\n')
            _loop(executor, recorder, rec, sim, args, stop)
    except ExternalShutdownException:
        pass
    finally:
        # stop the simulation first, so that the drain below does not advance it
        if sim is not None and sim in executor.get_nodes():
            executor.remove_node(sim)
        # write what has already arrived, then finish the bag
        if rec is not None:
            rec.drain(executor)
        recorder.close()
        executor.shutdown()
        if rec is not None:
            rec.destroy()
        if sim is not None:
            sim.destroy_node()
        rclpy.try_shutdown()
    if status != 0:
        # nothing was recorded: leave no empty bag behind to be mistaken for a run
        shutil.rmtree(output, ignore_errors=True)
        return status
    if cut is not None and (cut.left_out or cut.shortened):
        sys.stderr.write(
            f'record: --sim-duration {args.sim_duration:g} s: the last batch ran to '
            f'{sim.model.time:.6g} s; the bag ends at {args.sim_duration:g} s (left out: '
            + ', '.join([f'{t} {n}' for t, n in sorted(cut.left_out.items())]
                        + [f'{t} {n} cut short' for t, n in sorted(cut.shortened.items())])
            + ')\n')
    counts = recorder.counts
    sys.stderr.write(f'record: wrote {output}: ' + (', '.join(
        f'{t} {n}' for t, n in sorted(counts.items())) or 'no messages') + '\n')
    return status


def _loop(executor, recorder, rec, sim, args, stop):
    start = time.monotonic()
    deadline = None if args.duration is None else start + args.duration
    last_report = start
    while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
        if sim is not None and args.sim_duration is not None \
                and sim.model.time >= args.sim_duration - 1e-12:
            break
        executor.spin_once(timeout_sec=0.05)
        now = time.monotonic()
        if now - last_report >= 5.0:
            last_report = now
            sim_time = f', simulated {sim.model.time:.3f} s' if sim is not None else ''
            sys.stderr.write(f'record: {sum(recorder.counts.values())} messages on '
                             f'{len(recorder.counts)} topics after {now - start:.0f} s'
                             f'{sim_time}\n')


if __name__ == '__main__':
    sys.exit(main())
