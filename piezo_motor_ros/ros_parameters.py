"""
What the nodes' pre-set parameter hooks share: ints for double parameters become doubles.

Both nodes declare their floating-point parameters with dynamic typing, so that start-up
values may be ints (``ros2 run ... -p publish_rate:=1000``, YAML ``1000``). For a change at run
time rclpy then rewrites the descriptor's type to INTEGER before the node's checks, even when
they refuse the value, and ``ros2 param describe`` contradicts ``ros2 param get``. Made a double
in the pre-set hook, an int never reaches that point.
"""

from rclpy.parameter import Parameter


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
            try:
                p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
            except OverflowError:
                pass
        out.append(p)
    return out
