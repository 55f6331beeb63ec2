"""
Parameter schemas of ``sim_node`` and ``controller_node``, free of ROS.

:data:`NODE_PARAMETERS` holds the sim node's own parameters (the model's are
:data:`piezo_motor_ros.params.PARAMETER_SPECS`): name, default (which fixes the type), unit,
description and range. ``sim_node`` builds its descriptors and checks from it, and ``simulate``
checks the node keys of a params file that shape the model with the same entries, so the two
refuse the same files. :data:`CONTROLLER_NODE_KEYS` names what ``controller_node`` declares, so
that a params file shared by both nodes is read alike by ``sim_node``, ``simulate`` and
``analyze``.
"""

import dataclasses
import math

from piezo_motor_ros import controller, fast
from piezo_motor_ros.drive import MAX_CYCLES, MIN_FREQUENCY
from piezo_motor_ros.model import DEFAULT_MAX_FREQUENCY, DEFAULT_SLEW_RATE, MAX_LOAD_TORQUE
from piezo_motor_ros.params import as_float, default_params, load_params, ParameterError
from piezo_motor_ros.vibrometer import DEFAULT_OVERSAMPLING

_INT32_MAX = 2 ** 31 - 1

#: Highest ``publish_rate`` [Hz] (the parameter's range).
MAX_PUBLISH_RATE = 10000.0


@dataclasses.dataclass(frozen=True)
class NodeParameter:
    """
    Schema of one node parameter.

    ``default`` fixes the type (str, float, int); floats accept ints. ``minimum`` and
    ``maximum`` are inclusive unless ``min_exclusive``; ``choices`` restricts strings, or
    integers to the two ends of their range (the ROS descriptor then steps from one to the
    other, so it admits exactly the choices).
    """

    name: str
    default: object
    unit: str
    description: str
    minimum: float = None
    maximum: float = None
    read_only: bool = False
    min_exclusive: bool = False
    choices: tuple = None

    def __post_init__(self):
        """Check that integer choices are the ends of the range (see the class notes)."""
        if (self.choices and isinstance(self.default, int)
                and set(self.choices) != {self.minimum, self.maximum}):
            raise ValueError(f'{self.name}: integer choices must be the range ends')

    def allowed(self):
        """
        Describe the allowed values.

        Returns
        -------
        str
            For example ``'> 0 and <= 10000 Hz'``.

        """
        if self.choices and isinstance(self.default, int):
            return ' or '.join(f'{c:+d}' for c in self.choices)
        if self.choices:
            return 'one of ' + ', '.join(repr(c) for c in self.choices)
        if isinstance(self.default, str):
            return 'a non-empty string'
        low = '>' if self.min_exclusive else '>='
        kind = 'an integer ' if isinstance(self.default, int) else ''
        # integers in full: 2147483647, not 2.14748e+09
        fmt = 'd' if kind else 'g'
        unit = f' {self.unit}' if self.unit and self.unit != '1' else ''
        return f'{kind}{low} {self.minimum:{fmt}} and <= {self.maximum:{fmt}}{unit}'

    def check(self, value):
        """
        Validate a value.

        Parameters
        ----------
        value : object
            The candidate value.

        Returns
        -------
        object
            The normalised value (floats for float parameters).

        Raises
        ------
        ParameterError
            Naming the parameter, the value and the allowed range.

        """
        if isinstance(self.default, str):
            ok = isinstance(value, str) and value != '' and (
                not self.choices or value in self.choices)
            if not ok:
                raise ParameterError(self.name, value, self.allowed())
            return value
        wanted = float if isinstance(self.default, float) else int
        numeric = isinstance(value, (int, float)) and not isinstance(value, bool)
        if not numeric or (wanted is int and not isinstance(value, int)):
            raise ParameterError(self.name, value, self.allowed(),
                                 f'parameter {self.name!r} = {value!r} has the wrong type '
                                 f'{type(value).__name__}: must be {self.allowed()}')
        value = as_float(self.name, value, self.allowed()) if wanted is float else value
        low_ok = value > self.minimum if self.min_exclusive else value >= self.minimum
        if not (math.isfinite(value) and low_ok and value <= self.maximum):
            raise ParameterError(self.name, value, self.allowed())
        if self.choices and value not in self.choices:
            raise ParameterError(self.name, value, self.allowed())
        return value


def _p(*args, **kwargs):
    return NodeParameter(*args, **kwargs)


#: Node parameters (the model's are :data:`piezo_motor_ros.params.PARAMETER_SPECS`).
NODE_PARAMETERS = {p.name: p for p in (
    _p('joint_name', 'piezo_rotor', '', 'rotor joint name in joint_states; the stator is '
       '<joint_name>_stator', read_only=True),
    _p('publish_rate', 500.0, 'Hz', 'joint_states rate (one message per sample)', 0.0,
       MAX_PUBLISH_RATE, min_exclusive=True),
    _p('time_mode', 'wall', '', 'wall: simulated time tracks the wall clock; sim: publish '
       '/clock and run at real_time_factor', read_only=True, choices=('wall', 'sim')),
    _p('real_time_factor', 1.0, '1', 'simulated seconds per wall second in time_mode sim '
       '(0 = as fast as possible); ignored in wall mode', 0.0, 1000.0),
    _p('max_frequency', DEFAULT_MAX_FREQUENCY, 'Hz', 'largest accepted drive frequency',
       MIN_FREQUENCY, 1e5, read_only=True),
    _p('dc_slew_rate', DEFAULT_SLEW_RATE, 'V/s', 'voltage ramp rate for DC moves and stops',
       0.0, 1e9, min_exclusive=True),
    _p('load_torque', 0.0, 'N·m', 'load on the rotor at start-up, + opposes forward motion '
       '(change it at run time on the load_torque topic)', -MAX_LOAD_TORQUE, MAX_LOAD_TORQUE,
       read_only=True),
    _p('drive.amplitude', 0.0, 'V', 'start-up drive amplitude (<= max_voltage; 0 = idle)',
       0.0, 1e4, read_only=True),
    _p('drive.frequency', 0.0, 'Hz', 'start-up drive frequency: 0 = DC hold, else >= '
       f'{MIN_FREQUENCY:g} Hz and <= max_frequency', 0.0, 1e5, read_only=True),
    _p('drive.duty', 0.0, '1', 'start-up fraction of the period taken by the fall', 0.0, 1.0,
       read_only=True),
    _p('drive.direction', 1, '', 'start-up direction, +1 or -1', -1, 1, read_only=True,
       choices=(1, -1)),
    _p('drive.cycles', 0, 'count', 'start-up burst length, 0 = continuous', 0, MAX_CYCLES,
       read_only=True),
    _p('vibrometer.sample_rate', 100000.0, 'Hz', 'vibrometer sample rate', 0.0, 1e7,
       read_only=True, min_exclusive=True),
    _p('vibrometer.radius', 0.001, 'm', 'radius of the measured spot on the rotor', 0.0, 1.0,
       read_only=True, min_exclusive=True),
    _p('vibrometer.noise_density', 0.0, '(m/s)/sqrt(Hz)', 'white velocity noise density',
       0.0, 1.0),
    _p('vibrometer.bandwidth', 20000.0, 'Hz', 'vibrometer low-pass bandwidth (>= '
       'sample_rate / 1000 and < sample_rate / 2)', 0.0, 5e6, read_only=True,
       min_exclusive=True),
    _p('vibrometer.oversampling', DEFAULT_OVERSAMPLING, 'count', 'rotor-angle samples per '
       'vibrometer sample, the anti-aliasing grid (1 = interval means only: cheaper, but '
       'slip transients near multiples of sample_rate fold into the band)', 1, 64,
       read_only=True),
    _p('vibrometer.seed', 0, '', 'seed of the vibrometer noise', 0, _INT32_MAX,
       read_only=True),
    _p('integrator.max_step', fast.DEFAULT_MAX_STEP, 's', 'largest step of the fast '
       'integrator', fast.DEFAULT_MIN_STEP, fast.DEFAULT_STICK_STEP),
    _p('integrator.torque_step', fast.DEFAULT_TORQUE_STEP, 'N·m', 'largest change of the '
       'friction torque between fast-integrator steps (raise it for speed at high friction, '
       'at the cost of accuracy; 1 = no bound)', 0.0, fast.MAX_TORQUE_STEP,
       min_exclusive=True),
    _p('integrator.batch_rate', 100.0, 'Hz', 'simulation batches per second (wall timer rate; '
       'in sim mode batches of 1/batch_rate s)', 1.0, 1000.0, read_only=True),
)}


#: controller_node's own floats (beside :data:`controller.CONFIG_SPECS` and the model's): name ->
#: (default, unit, description, minimum, maximum), ranges inclusive.
CONTROLLER_NODE_FLOATS = {
    'feedback_timeout': (0.5, 's', 'joint_states older than this (steady clock) stop the drive '
                         'and report error', 0.01, 60.0),
    'status_rate': (10.0, 'Hz', 'rate of ~/status (it is also sent on every change of state)',
                    0.1, 1000.0),
}

#: Every name controller_node declares that is not a model parameter.
CONTROLLER_NODE_KEYS = frozenset((*controller.CONFIG_SPECS, *CONTROLLER_NODE_FLOATS,
                                  'joint_name'))

#: Node name whose section of a params file applies on top of ``/**`` (sim_node's default name).
SIM_NODE_NAME = 'sim_node'


def load_sim_node_params(path):
    """
    Read the model parameters of a ROS params file as ``sim_node`` reads them.

    The ``/**`` section, then a ``sim_node`` section on top (or else the file's only section);
    a model key the file lacks keeps its default (Table 2), and controller_node's keys
    (:data:`CONTROLLER_NODE_KEYS`, a file both nodes share) are no typos. ``simulate``,
    ``analyze`` and ``reproduce_paper`` read ``--params-file`` with this.

    Parameters
    ----------
    path : str or os.PathLike
        The YAML file.

    Returns
    -------
    MotorParams
        The validated parameters.

    Raises
    ------
    ParameterError
        Naming a bad value, or an unknown key (with the closest known name).

    """
    return load_params(path, node_name=SIM_NODE_NAME, base=default_params(),
                       also_known=CONTROLLER_NODE_KEYS)
