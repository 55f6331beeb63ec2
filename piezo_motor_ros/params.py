"""
Validated physical parameters of the stick-slip motor model (paper eqs. 2 and 6, Table 2).

The field names of :class:`MotorParams` are the public schema shared by ``config/motor.yaml``,
``simulate --param NAME=VALUE`` and the sim node's ROS parameters. All values are SI.
"""

from collections import OrderedDict
import dataclasses
import difflib
import math
import numbers
import os
from pathlib import Path
import re
import sys

import numpy as np
import yaml

PACKAGE_NAME = 'piezo_motor_ros'


class ParameterError(ValueError):
    """
    A model parameter is missing, of the wrong type, non-finite or out of range.

    Attributes
    ----------
    name : str
        Parameter name (for a cross-field check: both names joined by ``', '``).
    value : object
        The offending value (for a cross-field check: a tuple of both values).
    allowed : str
        Human-readable description of the allowed values.

    """

    def __init__(self, name, value, allowed, message=None):
        self.name = name
        self.value = value
        self.allowed = allowed
        if message is None:
            message = (f'parameter {name!r} = {format_value(value)} is invalid: must be '
                       f'{allowed}')
        super().__init__(message)


def format_value(value):
    """
    Show a value in an error message: its repr, unless it is an int too large for a float.

    Such an int is outside every range of a float parameter, and its repr runs to hundreds of
    digits (past 4300 digits ``repr`` itself raises), so it is shown in scientific notation.

    Parameters
    ----------
    value : object
        The offending value.

    Returns
    -------
    str
        ``repr(value)``, or for example ``'1.000000e+400 (an int too large for a float)'``.

    """
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        magnitude = abs(int(value))
        try:
            float(magnitude)
        except OverflowError:
            # log10 of an int locates its leading seven or eight digits (shown cut, not
            # rounded) without str() of the whole, which refuses ints beyond
            # sys.get_int_max_str_digits()
            shift = max(int(math.log10(magnitude)) - 7, 0)
            lead = str(magnitude // 10 ** shift)
            exponent = shift + len(lead) - 1
            sign = '-' if value < 0 else ''
            return (f'{sign}{lead[0]}.{lead[1:7]}e+{exponent} '
                    '(an int too large for a float)')
    return repr(value)


def as_float(name, value, allowed):
    """
    Convert a number to float, naming it when it is an int beyond the float range.

    Such an int (``10**400``) is outside every range of a float setting, and ``float()``
    raises a bare OverflowError for it.

    Parameters
    ----------
    name : str
        The setting, for the message.
    value : numbers.Real
        The number.
    allowed : str
        Its allowed range, for the message.

    Returns
    -------
    float
        ``float(value)``.

    Raises
    ------
    ParameterError
        For an int beyond the float range (other errors of ``float()`` pass through).

    """
    try:
        return float(value)
    except OverflowError:
        raise ParameterError(name, value, allowed,
                             f'parameter {name!r} = {format_value(value)} is out of range: '
                             f'must be {allowed}') from None


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """
    Schema entry of one parameter (used for validation, ROS descriptors and CLI messages).

    ``type`` is the Python type of the value (``float`` or ``bool``); ints are accepted for
    ``float`` parameters. ``minimum``/``maximum`` are None for bool parameters.
    """

    name: str
    unit: str
    description: str
    minimum: float = None
    maximum: float = None
    min_inclusive: bool = True
    max_inclusive: bool = True
    type: type = float  # noqa: A003 (the schema's field name)

    def allowed(self):
        """
        Describe the allowed values.

        Returns
        -------
        str
            For example ``'> 0 and <= 1e+08 N·m/rad'`` or ``'a bool (true/false)'``.

        """
        if self.type is bool:
            return 'a bool (true/false)'
        low = '>=' if self.min_inclusive else '>'
        high = '<=' if self.max_inclusive else '<'
        unit = f' {self.unit}' if self.unit else ''
        return f'{low} {self.minimum:g} and {high} {self.maximum:g}{unit}'

    def in_range(self, value):
        """
        Tell whether a float value lies inside the allowed interval.

        Parameters
        ----------
        value : float
            Finite value to test.

        Returns
        -------
        bool
            True when inside.

        """
        if self.min_inclusive:
            ok_low = value >= self.minimum
        else:
            ok_low = value > self.minimum
        if self.max_inclusive:
            ok_high = value <= self.maximum
        else:
            ok_high = value < self.maximum
        return ok_low and ok_high

    def check(self, value):
        """
        Validate and normalise one value.

        Parameters
        ----------
        value : object
            Raw value (e.g. from YAML).

        Returns
        -------
        float or bool
            The value converted to the parameter's type.

        Raises
        ------
        ParameterError
            If the value is missing, of the wrong type, non-finite or out of range.

        """
        if value is None:
            raise ParameterError(self.name, value, self.allowed(),
                                 f'parameter {self.name!r} is missing (None): must be '
                                 f'{self.allowed()}')
        if self.type is bool:
            # numpy.bool_ is not a bool subclass but is an unambiguous boolean
            if isinstance(value, (bool, np.bool_)):
                return bool(value)
            raise ParameterError(self.name, value, self.allowed(),
                                 f'parameter {self.name!r} = {format_value(value)} has the '
                                 f'wrong type {type(value).__name__}: must be '
                                 f'{self.allowed()}')
        # bool is an int subclass: True for a torque is a mistake, not 1.0
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ParameterError(self.name, value, self.allowed(),
                                 f'parameter {self.name!r} = {format_value(value)} has the '
                                 f'wrong type {type(value).__name__}: must be a number '
                                 f'{self.allowed()}')
        value = as_float(self.name, value, self.allowed())
        if not math.isfinite(value):
            raise ParameterError(self.name, value, self.allowed(),
                                 f'parameter {self.name!r} = {value!r} is not finite: must be '
                                 f'{self.allowed()}')
        if not self.in_range(value):
            raise ParameterError(self.name, value, self.allowed(),
                                 f'parameter {self.name!r} = {value!r} is out of range: must be '
                                 f'{self.allowed()}')
        return value


def _spec(name, unit, description, minimum, maximum, min_inclusive=True, max_inclusive=True):
    return ParamSpec(name, unit, description, float(minimum), float(maximum),
                     min_inclusive, max_inclusive, float)


# Upper bounds are generous physical limits for a small piezo motor; they catch unit slips
# (e.g. 342.7e6 from mixing mN and N) rather than constrain designs.
PARAMETER_SPECS = OrderedDict((s.name, s) for s in (
    _spec('k_theta', 'N·m/rad', 'torsional stiffness of the stator', 0.0, 1e6,
          min_inclusive=False),
    _spec('c_theta', 'N·m·s/rad', 'torsional damping of the stator', 0.0, 1.0),
    _spec('i_stator', 'kg·m²', 'equivalent moment of inertia of the stator (I_p)', 0.0, 1.0,
          min_inclusive=False),
    _spec('i_rotor', 'kg·m²', 'moment of inertia of the rotor (I_s)', 0.0, 1.0,
          min_inclusive=False),
    _spec('t_static', 'N·m', 'maximum static friction torque T_s', 0.0, 1.0,
          min_inclusive=False),
    _spec('t_coulomb', 'N·m', 'Coulomb friction torque T_c (<= t_static)', 0.0, 1.0,
          min_inclusive=False),
    _spec('sigma0', 'N·m/rad', 'LuGre bristle stiffness', 0.0, 1e8, min_inclusive=False),
    _spec('sigma1', 'N·m·s/rad', 'LuGre bristle damping', 0.0, 1e3),
    _spec('viscous', 'N·m·s/rad', 'viscous friction coefficient B', 0.0, 1e3),
    _spec('stribeck_velocity', 'rad/s', 'Stribeck angular velocity', 0.0, 1e4,
          min_inclusive=False),
    _spec('stribeck_exponent', '1', 'Stribeck exponent alpha of g(v)', 0.0, 10.0,
          min_inclusive=False),
    _spec('delta', 'N·m/V', 'voltage-to-torque conversion coefficient (positive: a rising '
          'voltage twists the stator to +theta)', 0.0, 1.0, min_inclusive=False),
    _spec('max_voltage', 'V', 'largest allowed drive amplitude', 0.0, 1e4, min_inclusive=False),
    ParamSpec('sigma1_velocity_dependent', '', 'use sigma1*exp(-(v/stribeck_velocity)^2) '
              'instead of a constant sigma1 (passivity fix, Astrom & Canudas-de-Wit 2008)',
              type=bool),
))

MODEL_KEYS = tuple(PARAMETER_SPECS)

#: Largest bristle deflection at breakaway, t_static / sigma0 [rad]. Table 2 gives 1e-6 rad; a
#: radian is no bristle at all, so this only catches a sigma0 far off the physical range (and
#: in units slips). Far beyond it the fast core's bristle update loses every digit (with
#: sigma0 = 1e-20 N·m/rad the rotor never moved; measured), while up to it the fast
#: integrator stays within 0.1 % of the reference (test_params.py).
MAX_BREAKAWAY_DEFLECTION = 1.0

# Keys of config/motor.yaml that belong to the sim node, not to the model: load_params skips
# them. Dotted names are nested YAML mappings; every key under a listed namespace is skipped.
NODE_KEYS = ('joint_name', 'publish_rate', 'time_mode', 'real_time_factor', 'max_frequency',
             'dc_slew_rate', 'load_torque', 'use_sim_time')
NODE_NAMESPACES = ('drive', 'vibrometer', 'integrator', 'qos_overrides')


def _reject_unknown(mapping):
    unknown = sorted(k for k in mapping if k not in PARAMETER_SPECS)
    if unknown:
        names = ', '.join(repr(k) for k in unknown)
        raise ParameterError(', '.join(unknown), [mapping[k] for k in unknown],
                             'one of: ' + ', '.join(MODEL_KEYS),
                             f'unknown parameter(s) {names}: known parameters are '
                             + ', '.join(MODEL_KEYS))


@dataclasses.dataclass(frozen=True)
class MotorParams:
    """
    Physical parameters of the motor model, validated on construction.

    Defaults are the paper's Table 2 with delta = +3.72e-4 N·m/V (the paper prints it
    negative as a sign convention), max_voltage = 640 V, stribeck_exponent = 2 and the
    paper's constant sigma1. Units: see :data:`PARAMETER_SPECS`.

    Raises
    ------
    ParameterError
        On construction, if any value is missing, of the wrong type, non-finite or out of
        range, if t_coulomb > t_static, if t_static / sigma0 exceeds
        :data:`MAX_BREAKAWAY_DEFLECTION`, or if the stator is not underdamped
        (c_theta >= 2 sqrt(k_theta i_stator)).

    """

    k_theta: float = 342.7
    c_theta: float = 2.3e-5
    i_stator: float = 2.5e-9
    i_rotor: float = 5.3e-9
    t_static: float = 2.6e-4
    t_coulomb: float = 2.2e-4
    sigma0: float = 260.0
    sigma1: float = 0.01
    viscous: float = 0.0
    stribeck_velocity: float = 0.2
    stribeck_exponent: float = 2.0
    delta: float = 3.72e-4
    max_voltage: float = 640.0
    sigma1_velocity_dependent: bool = False

    def __post_init__(self):
        """Validate every field and the cross-field constraints."""
        for name, spec in PARAMETER_SPECS.items():
            object.__setattr__(self, name, spec.check(getattr(self, name)))
        if self.t_coulomb > self.t_static:
            raise ParameterError(
                't_coulomb, t_static', (self.t_coulomb, self.t_static),
                't_coulomb <= t_static',
                f"parameters 't_coulomb' = {self.t_coulomb!r} and 't_static' = "
                f'{self.t_static!r} are inconsistent: must be t_coulomb <= t_static (N·m)')
        breakaway = self.t_static / self.sigma0
        if not breakaway <= MAX_BREAKAWAY_DEFLECTION:
            raise ParameterError(
                't_static, sigma0', (self.t_static, self.sigma0),
                f't_static / sigma0 <= {MAX_BREAKAWAY_DEFLECTION:g} rad',
                f"parameters 't_static' = {self.t_static!r} and 'sigma0' = {self.sigma0!r} "
                f'give a bristle deflection at breakaway t_static / sigma0 = {breakaway:.4g} '
                f'rad: must be <= {MAX_BREAKAWAY_DEFLECTION:g} rad (LuGre bristles are '
                'microscopic; Table 2 gives 1e-6 rad), so sigma0 >= '
                f'{self.t_static / MAX_BREAKAWAY_DEFLECTION:.4g} N·m/rad here')
        critical = 2.0 * math.sqrt(self.k_theta * self.i_stator)
        if not self.c_theta < critical:
            # an overdamped tube does not ring, and the fast core's closed-form stator (a
            # damped oscillator) does not exist for it
            raise ParameterError(
                'c_theta, k_theta, i_stator', (self.c_theta, self.k_theta, self.i_stator),
                'c_theta < 2 sqrt(k_theta i_stator)',
                f"parameter 'c_theta' = {self.c_theta!r} is too large for 'k_theta' = "
                f"{self.k_theta!r} and 'i_stator' = {self.i_stator!r}: the stator must be "
                f'underdamped, c_theta < 2 sqrt(k_theta i_stator) = {critical:.4g} N·m·s/rad')

    @classmethod
    def from_mapping(cls, mapping, base=None):
        """
        Build parameters from a mapping of schema names to values.

        Parameters
        ----------
        mapping : Mapping
            Parameter name -> value. Unknown names are an error.
        base : MotorParams, optional
            If given, names missing from ``mapping`` take their values from ``base``;
            otherwise every parameter must be present.

        Returns
        -------
        MotorParams
            The validated parameters.

        Raises
        ------
        ParameterError
            Naming the unknown or missing keys, or the invalid value.

        """
        _reject_unknown(mapping)
        if base is None:
            missing = [k for k in MODEL_KEYS if k not in mapping]
            if missing:
                raise ParameterError(
                    ', '.join(missing), None, 'present',
                    f'missing parameter(s) {", ".join(repr(k) for k in missing)}: every '
                    f'model parameter must be given ({", ".join(MODEL_KEYS)})')
            return cls(**{k: mapping[k] for k in MODEL_KEYS})
        return base.replace(**dict(mapping))

    def replace(self, **changes):
        """
        Return a copy with some fields changed (validated).

        Parameters
        ----------
        **changes
            Field name -> new value.

        Returns
        -------
        MotorParams
            The new parameters.

        Raises
        ------
        ParameterError
            For an unknown name or an invalid value.

        """
        _reject_unknown(changes)
        return dataclasses.replace(self, **changes)

    def to_dict(self):
        """
        Return the parameters as an ordered plain dict (schema order).

        Returns
        -------
        dict
            Name -> float or bool.

        """
        return {k: getattr(self, k) for k in MODEL_KEYS}


def _flatten(mapping, prefix=''):
    flat = {}
    for key, value in mapping.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            flat.update(_flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def _is_node_key(name):
    return name in NODE_KEYS or name.split('.', 1)[0] in NODE_NAMESPACES


class RosParamsLoader(yaml.SafeLoader):
    """
    YAML loader that types plain scalars as the ROS 2 parameter parser does.

    PyYAML follows YAML 1.1, where ``1e3``, ``3e-6`` or ``1.0e3`` (no dot, or no sign in the
    exponent) are strings. ``rcl_yaml_param_parser`` reads every plain scalar that ``strtod``
    accepts as a double, so a file that ``ros2 run ... --params-file`` takes must load here
    too. Quoted scalars stay strings, as there.
    """


RosParamsLoader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?'
               r'|[iI][nN][fF](?:[iI][nN][iI][tT][yY])?|[nN][aA][nN])$'),
    list('-+.0123456789iInN'))


def read_ros_parameters(path, node_name=None):
    """
    Read the ``ros__parameters`` of a ROS 2 parameters YAML file as a flat dict.

    Parameters
    ----------
    path : str or os.PathLike
        The YAML file (``/**: ros__parameters: {...}`` or ``<node>: ros__parameters: {...}``).
    node_name : str, optional
        Node whose section is used on top of ``/**`` (with or without a leading ``/``), as
        ROS applies a file to a node. Without it, or without a section for it, ``/**`` is
        used, or else the only section of the file.

    Returns
    -------
    dict
        Dotted parameter name -> value, for every key (model and node keys).

    Raises
    ------
    ParameterError
        If the file cannot be parsed or has no matching ``ros__parameters`` section.

    """
    path = Path(path)
    try:
        with open(path, encoding='utf-8') as stream:
            document = yaml.load(stream, Loader=RosParamsLoader)
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise ParameterError('params_file', str(path), 'a readable ROS 2 parameters YAML file',
                             f'cannot read parameters file {str(path)!r}: {error}') from None
    if not isinstance(document, dict):
        raise ParameterError('params_file', str(path), 'a mapping of node names',
                             f'parameters file {str(path)!r} is not a ROS 2 parameters file: '
                             f'expected a top-level mapping like "/**: ros__parameters: ..."')
    sections = []
    if '/**' in document:
        sections.append('/**')
    if node_name is not None:
        for candidate in (node_name, node_name.lstrip('/'), '/' + node_name.lstrip('/')):
            if candidate in document and candidate not in sections:
                sections.append(candidate)
                break
    if not sections and len(document) == 1:
        sections.append(next(iter(document)))
    flat = {}
    for section in sections:
        body = document[section]
        if not isinstance(body, dict) or not isinstance(body.get('ros__parameters'), dict):
            raise ParameterError('params_file', str(path), 'a "ros__parameters" mapping',
                                 f'section {section!r} of {str(path)!r} has no '
                                 f'"ros__parameters" mapping')
        flat.update(_flatten(body['ros__parameters']))
    if not sections:
        raise ParameterError('params_file', str(path), 'a "/**" or node section',
                             f'parameters file {str(path)!r} has no "/**" section'
                             + (f' and no section for node {node_name!r}' if node_name else
                                ' (several sections: give node_name)'))
    return flat


def load_params(path, node_name=None, base=None, strict=True, also_known=()):
    """
    Load model parameters from a ROS 2 parameters YAML file.

    Model keys (:data:`MODEL_KEYS`) are picked; the sim node's own keys (:data:`NODE_KEYS`
    and every key under :data:`NODE_NAMESPACES`: drive.*, vibrometer.*, integrator.*,
    qos_overrides.*) are ignored. Ints are accepted for float parameters (YAML ``1000``).

    Parameters
    ----------
    path : str or os.PathLike
        The YAML file.
    node_name : str, optional
        Node section used on top of ``/**`` (see :func:`read_ros_parameters`).
    base : MotorParams, optional
        Source of model parameters absent from the file; without it all must be present.
    strict : bool
        If True, keys that are neither model nor node keys nor in ``also_known`` (typos) are
        an error.
    also_known : collection of str
        Other keys that are not typos: another node's, in a file both nodes read
        (:data:`piezo_motor_ros.node_params.CONTROLLER_NODE_KEYS`).

    Returns
    -------
    MotorParams
        The validated parameters.

    Raises
    ------
    ParameterError
        Naming the offending key, value and allowed range.

    """
    flat = read_ros_parameters(path, node_name)
    model = {k: v for k, v in flat.items() if k in PARAMETER_SPECS}
    if strict:
        stray = sorted(k for k in flat if k not in PARAMETER_SPECS and not _is_node_key(k)
                       and k not in also_known)
        if stray:
            others = (f'; other nodes\' keys are {", ".join(sorted(also_known))}'
                      if also_known else '')
            known = sorted({*PARAMETER_SPECS, *NODE_KEYS, *also_known})
            hints = [(k, difflib.get_close_matches(k, known, n=1)) for k in stray]
            hint = ''.join(f' ({k!r}: did you mean {c[0]!r}?)' for k, c in hints if c)
            raise ParameterError(
                ', '.join(stray), [flat[k] for k in stray], 'a model or node parameter',
                f'unknown key(s) {", ".join(repr(k) for k in stray)} in {str(path)!r}{hint}: '
                f'model parameters are {", ".join(MODEL_KEYS)}; node keys are '
                f'{", ".join(NODE_KEYS)} and {", ".join(n + ".*" for n in NODE_NAMESPACES)}'
                f'{others}')
    return MotorParams.from_mapping(model, base=base)


def default_params_file():
    """
    Locate the shipped ``config/motor.yaml``.

    Searched: the source tree next to this package, the install prefix derived from this
    file (``<prefix>/lib/pythonX.Y/site-packages/...``), ``sys.prefix`` and every entry of
    ``AMENT_PREFIX_PATH`` (each under ``share/piezo_motor_ros/config``).

    Returns
    -------
    pathlib.Path or None
        The first existing file, or None.

    """
    here = Path(__file__).resolve().parent
    candidates = [here.parent / 'config' / 'motor.yaml']
    share = Path('share') / PACKAGE_NAME / 'config' / 'motor.yaml'
    if len(here.parents) > 3:
        candidates.append(here.parents[3] / share)
    candidates.append(Path(sys.prefix) / share)
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / share)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    return None


def default_params():
    """
    Return the default parameters: ``config/motor.yaml`` if shipped, else Table 2 defaults.

    The two are kept identical (tested).

    Returns
    -------
    MotorParams
        The default parameters.

    """
    path = default_params_file()
    if path is None:
        return MotorParams()
    return load_params(path)


@dataclasses.dataclass(frozen=True)
class DerivedQuantities:
    """
    Characteristic quantities of a parameter set (SI units).

    Attributes
    ----------
    natural_angular_frequency : float
        Stator omega_n = sqrt(k_theta / i_stator) [rad/s].
    natural_frequency : float
        omega_n / 2 pi [Hz].
    damping_ratio : float
        c_theta / (2 sqrt(k_theta i_stator)) [1].
    quality_factor : float
        1 / (2 damping_ratio) [1] (inf when c_theta = 0).
    angle_per_volt : float
        Quasi-static stator angle per volt, delta / k_theta [rad/V].
    max_static_angle : float
        angle_per_volt * max_voltage [rad].
    g_zero : float
        g(0) = t_static / sigma0 [rad] (bristle deflection at break-away).
    g_inf : float
        g(inf) = t_coulomb / sigma0 [rad].
    reduced_inertia : float
        i_stator i_rotor / (i_stator + i_rotor) [kg·m²].
    bristle_angular_frequency : float
        sqrt(sigma0 / reduced_inertia) [rad/s] (stuck contact).
    ring_down_time : float
        2 Q / omega_n [s] (stator amplitude decay time constant).

    """

    natural_angular_frequency: float
    natural_frequency: float
    damping_ratio: float
    quality_factor: float
    angle_per_volt: float
    max_static_angle: float
    g_zero: float
    g_inf: float
    reduced_inertia: float
    bristle_angular_frequency: float
    ring_down_time: float


def derived_quantities(params):
    """
    Compute the characteristic quantities of a parameter set.

    Parameters
    ----------
    params : MotorParams
        The parameters.

    Returns
    -------
    DerivedQuantities
        See the class for the fields and units.

    """
    p = params
    omega_n = math.sqrt(p.k_theta / p.i_stator)
    zeta = p.c_theta / (2.0 * math.sqrt(p.k_theta * p.i_stator))
    mu = p.i_stator * p.i_rotor / (p.i_stator + p.i_rotor)
    quality = math.inf if zeta == 0.0 else 1.0 / (2.0 * zeta)
    return DerivedQuantities(
        natural_angular_frequency=omega_n,
        natural_frequency=omega_n / (2.0 * math.pi),
        damping_ratio=zeta,
        quality_factor=quality,
        angle_per_volt=p.delta / p.k_theta,
        max_static_angle=p.delta / p.k_theta * p.max_voltage,
        g_zero=p.t_static / p.sigma0,
        g_inf=p.t_coulomb / p.sigma0,
        reduced_inertia=mu,
        bristle_angular_frequency=math.sqrt(p.sigma0 / mu),
        ring_down_time=2.0 * quality / omega_n,
    )
