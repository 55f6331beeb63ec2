"""
Helpers for tests that run real rclpy nodes over real DDS (no mocks).

The nodes under test spin in the test's own thread through one `Graph` (a
``SingleThreadedExecutor`` on the test's private ``rclpy.Context``), so a test reads their
state between spins without races. Probe nodes that only listen can spin in a background
thread instead (:meth:`Graph.add_background`): an rclpy executor takes one message per
subscription per wake-up, so a listener sharing the thread with a node whose timer is always
ready (a simulation running as fast as it can) would fall behind and lose messages from its
keep-last history; in a thread of its own it drains its queue, as a separate process would.
Waits take a deadline and return False on time-out; they never assert on speed.

Use with the ``rclpy_context`` fixture of conftest.py::

    graph = Graph(rclpy_context)
    node = graph.add(SimNode(context=rclpy_context, parameter_overrides=[...]))
    probe = graph.add_background(rclpy.node.Node('probe', context=rclpy_context))
    states = Recorder(probe, JointState, '/joint_states')
    assert graph.spin_until(lambda: len(states.msgs) >= 10, timeout=10.0)
    graph.close()
"""

import threading
import time

from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def reliable_qos(depth=1000):
    """
    Return a reliable, volatile, keep-last QoS profile (what a lossless recorder would use).

    Parameters
    ----------
    depth : int
        History depth [messages].

    Returns
    -------
    rclpy.qos.QoSProfile
        The profile.

    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def best_effort_qos(depth=10):
    """
    Return a best-effort, volatile, keep-last QoS profile (a sensor-data style peer).

    Parameters
    ----------
    depth : int
        History depth [messages].

    Returns
    -------
    rclpy.qos.QoSProfile
        The profile.

    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def overrides(**values):
    """
    Turn keyword values into ``parameter_overrides`` for a node constructor.

    Parameters
    ----------
    **values
        Parameter name -> value; ``__`` in a keyword stands for a dot
        (``vibrometer__sample_rate=1e4`` is ``vibrometer.sample_rate``).

    Returns
    -------
    list of rclpy.parameter.Parameter
        The overrides.

    """
    return [Parameter(name.replace('__', '.'), value=value) for name, value in values.items()]


class Graph:
    """
    Nodes of one test, spun together in the test's thread.

    Parameters
    ----------
    context : rclpy.Context
        The test's private, initialised context.

    """

    def __init__(self, context):
        self.context = context
        self.executor = SingleThreadedExecutor(context=context)
        self._nodes = []
        self._background = None
        self._background_nodes = []
        self._stop = threading.Event()
        self._thread = None

    def add(self, node):
        """
        Add a node to the executor; it is destroyed by :meth:`close` (or :meth:`remove`).

        Parameters
        ----------
        node : rclpy.node.Node
            A node created on this graph's context.

        Returns
        -------
        rclpy.node.Node
            The same node, for chaining.

        """
        self.executor.add_node(node)
        self._nodes.append(node)
        return node

    def add_background(self, node):
        """
        Add a node that spins in a background thread (for listeners; see the module notes).

        Parameters
        ----------
        node : rclpy.node.Node
            A node created on this graph's context.

        Returns
        -------
        rclpy.node.Node
            The same node, for chaining.

        """
        if self._background is None:
            self._background = SingleThreadedExecutor(context=self.context)
            self._thread = threading.Thread(target=self._spin_background, daemon=True)
            self._thread.start()
        self._background.add_node(node)
        self._background_nodes.append(node)
        return node

    def _spin_background(self):
        while not self._stop.is_set() and self.context.ok():
            self._background.spin_once(timeout_sec=0.01)

    def remove(self, node):
        """
        Take a node out of the executor and destroy it.

        Parameters
        ----------
        node : rclpy.node.Node
            A node added with :meth:`add`.

        """
        self.executor.remove_node(node)
        self._nodes.remove(node)
        node.destroy_node()

    def spin_once(self, timeout=0.01):
        """
        Run at most one ready callback.

        Parameters
        ----------
        timeout : float
            Longest wait for work [s].

        """
        self.executor.spin_once(timeout_sec=timeout)

    def spin_until(self, predicate, timeout=10.0):
        """
        Spin until ``predicate()`` is true or the deadline passes.

        Parameters
        ----------
        predicate : callable
            No-argument function; checked before every spin.
        timeout : float
            Deadline [s] of wall time.

        Returns
        -------
        bool
            True when the predicate became true, False on time-out.

        """
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                return bool(predicate())
            self.executor.spin_once(timeout_sec=0.005)
        return True

    def spin_for(self, duration):
        """
        Spin for a span of wall time.

        Parameters
        ----------
        duration : float
            Span [s].

        """
        deadline = time.monotonic() + duration
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)

    def call(self, client, request, timeout=10.0):
        """
        Call a service and spin until its response arrives.

        Parameters
        ----------
        client : rclpy.client.Client
            The client (its service must exist in this graph).
        request : object
            The request message.
        timeout : float
            Deadline [s] for the service to appear and for the response.

        Returns
        -------
        object
            The response.

        Raises
        ------
        TimeoutError
            If the service does not appear or answer in time.

        """
        if not self.spin_until(client.service_is_ready, timeout):
            raise TimeoutError(f'service {client.srv_name} did not appear within {timeout} s')
        future = client.call_async(request)
        if not self.spin_until(future.done, timeout):
            raise TimeoutError(f'service {client.srv_name} did not answer within {timeout} s')
        return future.result()

    def wait_for_subscribers(self, publisher, count=1, timeout=10.0):
        """
        Spin until a publisher is matched by ``count`` subscriptions.

        Parameters
        ----------
        publisher : rclpy.publisher.Publisher
            The publisher.
        count : int
            Subscriptions needed.
        timeout : float
            Deadline [s].

        Returns
        -------
        bool
            True when matched in time.

        """
        return self.spin_until(lambda: publisher.get_subscription_count() >= count, timeout)

    def close(self):
        """Destroy every node still in the graph and shut the executors down."""
        if self._thread is not None:
            self._stop.set()
            self._thread.join(timeout=5.0)
            for node in self._background_nodes:
                self._background.remove_node(node)
                node.destroy_node()
            self._background.shutdown(timeout_sec=1.0)
            self._background_nodes.clear()
        for node in list(self._nodes):
            self.executor.remove_node(node)
            node.destroy_node()
        self._nodes.clear()
        self.executor.shutdown(timeout_sec=1.0)


class Recorder:
    """
    Subscription that keeps every message it receives.

    Parameters
    ----------
    node : rclpy.node.Node
        Node that owns the subscription.
    msg_type : type
        Message class.
    topic : str
        Topic name.
    qos : rclpy.qos.QoSProfile, optional
        Default: reliable, depth 1000 (nothing dropped while the test is spinning).

    Attributes
    ----------
    msgs : list
        Messages in order of arrival.
    arrivals : list
        System time [ns] at which each message was taken (``time.time_ns()``).

    """

    def __init__(self, node, msg_type, topic, qos=None):
        self.msgs = []
        self.arrivals = []
        self.subscription = node.create_subscription(
            msg_type, topic, self._take, reliable_qos() if qos is None else qos)

    def _take(self, msg):
        self.arrivals.append(time.time_ns())
        self.msgs.append(msg)

    def clear(self):
        """Forget the messages received so far."""
        self.msgs.clear()
        self.arrivals.clear()

    @property
    def last(self):
        """Return the latest message, or None."""
        return self.msgs[-1] if self.msgs else None
