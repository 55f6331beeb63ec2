"""
What both nodes share about parameter types: ints for double parameters become doubles.

Both nodes declare their floating-point parameters with dynamic typing, so that values may be
ints (``ros2 run ... -p publish_rate:=1000``, YAML ``1000``, ``ros2 param set ... 1000``).
rclpy would then store the int and retype the descriptor INTEGER (at run time even when the
node's checks then refuse the value), and ``ros2 param describe`` and ``get`` would say integer
for a double parameter. :func:`declare` makes an int start-up value a double before it is
declared, and :func:`ints_as_doubles`, in the pre-set hooks, an int change.
"""

from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter


def _as_double(parameter):
    try:
        return Parameter(parameter.name, Parameter.Type.DOUBLE, float(parameter.value))
    except OverflowError:
        # beyond the float range: left as it is, for the node's checks to name
        return parameter


def declare(node, name, default, descriptor):
    """
    Declare a parameter; an int start-up value of a double parameter is declared as a double.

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
    if (descriptor.type == ParameterType.PARAMETER_DOUBLE and given is not None
            and given.type_ == Parameter.Type.INTEGER and _in_range(given.value, descriptor)):
        # (an int out of range stays one: rclpy then leaves it to the node's own check, whose
        # message names the value and the range in the node's words)
        node._parameter_overrides[name] = _as_double(given)
    return node.declare_parameter(name, default, descriptor)


def _in_range(value, descriptor):
    ranges = descriptor.floating_point_range
    return not ranges or ranges[0].from_value <= value <= ranges[0].to_value


def ints_as_doubles(node, parameters):
    """
    Turn int values of double parameters into doubles.

    Parameters
    ----------
    node : rclpy.node.Node
        The node whose parameters change.
    parameters : list of rclpy.parameter.Parameter
        The proposed changes.

    Returns
    -------
    list of rclpy.parameter.Parameter
        The changes, an int for a parameter that holds a double now as that double (an int
        beyond the float range unchanged, for the node's checks to name).

    """
    out = []
    for p in parameters:
        if (p.type_ == Parameter.Type.INTEGER and node.has_parameter(p.name)
                and node.get_parameter(p.name).type_ == Parameter.Type.DOUBLE):
            p = _as_double(p)
        out.append(p)
    return out
