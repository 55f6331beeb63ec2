"""
What both nodes share about parameters: their types, and start-up names nobody declares.

Both nodes declare every parameter with dynamic typing, so that rclpy's own type check (whose
message names neither the parameter, nor the value, nor the range) gives way to the nodes'
checks, which name all three, and so that floating-point values may be given as ints
(``ros2 run ... -p publish_rate:=1000``, YAML ``1000``, ``ros2 param set ... 1000``). rclpy
then stores the value's own type and retypes the descriptor to it, even when the node's
checks refuse the value, so ``ros2 param describe`` and ``get`` could say integer (or string,
or not set) for a double parameter. Hence :func:`declare` gives a start-up value the declared
type where it has that meaning (an int for a double, a whole double for an int),
:func:`to_declared_types` does the same for a change in the pre-set hooks, and
:func:`restore_types` puts the descriptor types back when a node refuses a change.
:func:`unknown_overrides` names the start-up parameters that neither node declares.
"""

import difflib
import math

from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter


def _as_double(parameter):
    try:
        return Parameter(parameter.name, Parameter.Type.DOUBLE, float(parameter.value))
    except OverflowError:
        # beyond the float range: left as it is, for the node's checks to name
        return parameter


def _as_declared(parameter, declared_type):
    """Give a value the declared type where it means the same, else leave it as it is."""
    if declared_type == ParameterType.PARAMETER_DOUBLE and \
            parameter.type_ == Parameter.Type.INTEGER:
        return _as_double(parameter)
    if (declared_type == ParameterType.PARAMETER_INTEGER
            and parameter.type_ == Parameter.Type.DOUBLE
            and math.isfinite(parameter.value) and parameter.value == int(parameter.value)):
        return Parameter(parameter.name, Parameter.Type.INTEGER, int(parameter.value))
    return parameter


def declare(node, name, default, descriptor):
    """
    Declare a parameter; a start-up value is declared with the parameter's type where it can.

    An int start-up value of a double parameter is declared as a double, a whole double of an
    int parameter as an int; any other value as it is, for the node's checks to name.

    Parameters
    ----------
    node : rclpy.node.Node
        The node.
    name : str
        Parameter name.
    default : object
        Default value.
    descriptor : rcl_interfaces.msg.ParameterDescriptor
        Its descriptor.

    Returns
    -------
    rclpy.parameter.Parameter
        What ``declare_parameter`` returns.

    """
    # rclpy keeps the start-up values in this (private) mapping until they are declared
    given = node._parameter_overrides.get(name)
    if given is not None:
        typed = _as_declared(given, descriptor.type)
        if _in_range(typed, descriptor):
            # (a value out of range keeps its type, which rclpy's range check skips: the
            # node's own check then names the value and the range in the node's words)
            node._parameter_overrides[name] = typed
    return node.declare_parameter(name, default, descriptor)


def _in_range(parameter, descriptor):
    if parameter.type_ == Parameter.Type.DOUBLE and descriptor.floating_point_range:
        r = descriptor.floating_point_range[0]
    elif parameter.type_ == Parameter.Type.INTEGER and descriptor.integer_range:
        r = descriptor.integer_range[0]
        if r.step and (parameter.value - r.from_value) % r.step:
            return False
    else:
        return True
    return r.from_value <= parameter.value <= r.to_value


def to_declared_types(node, parameters):
    """
    Give proposed values the types of the parameters they change, where they mean the same.

    Parameters
    ----------
    node : rclpy.node.Node
        The node whose parameters change.
    parameters : list of rclpy.parameter.Parameter
        The proposed changes.

    Returns
    -------
    list of rclpy.parameter.Parameter
        The changes: an int for a parameter that holds a double as that double (an int beyond
        the float range unchanged), a whole double for one that holds an int as that int;
        anything else unchanged, for the node's checks to name.

    """
    return [_as_declared(p, node.get_parameter(p.name).type_.value)
            if node.has_parameter(p.name) else p for p in parameters]


def restore_types(node, parameters):
    """
    Give the descriptors of refused changes back the types of the values the parameters hold.

    rclpy retypes a dynamically typed parameter's stored descriptor to the proposed value's
    type before the node's on-set callback runs, and leaves it so when the callback refuses.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that refuses the changes.
    parameters : list of rclpy.parameter.Parameter
        The refused changes.

    """
    for p in parameters:
        if node.has_parameter(p.name):
            node.describe_parameter(p.name).type = node.get_parameter(p.name).type_.value


def unknown_overrides(node, known, what):
    """
    Warn about the start-up parameters of ``node`` that are not in ``known``; return them.

    rclpy ignores start-up values of undeclared names without a word, as a node sharing a
    params file with another must (the other node's keys reach it too); a name that neither
    node declares is a typo, and a typo ignored in silence is a lost setting.

    Parameters
    ----------
    node : rclpy.node.Node
        The node, once it has declared everything it will (its QoS overrides included).
    known : set of str
        The names the other node declares.
    what : str
        The nodes named in the warning (``'sim_node or controller_node'``).

    Returns
    -------
    tuple of str
        The unknown names, sorted.

    """
    # the names declared by now: the node's own, and rclpy's (use_sim_time, qos_overrides...)
    known = set(node.list_parameters([], 0).names) | set(known)
    unknown = tuple(sorted(n for n in node._parameter_overrides if n not in known))
    for name in unknown:
        close = difflib.get_close_matches(name, sorted(known), n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ''
        node.get_logger().warn(f"start-up parameter '{name}' is not a parameter of {what}: "
                               f'ignored{hint}')
    return unknown
