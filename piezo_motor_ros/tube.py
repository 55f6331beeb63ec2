"""
Stator parameters derived from the piezoelectric tube (paper eqs. 1, 3, 4 and 5).

Eq. 4 as printed, I_p = rho pi (r_o^4 - r_i^4) / 6, has lost the tube length: it is not an
inertia (units kg/m). With the length, I_p = rho pi l (r_o^4 - r_i^4) / 6 (one third of the
tube's polar moment m (r_o^2 + r_i^2) / 2, m = rho pi l (r_o^2 - r_i^2)), which gives the
Table 2 value 2.50e-9 kg·m² for the paper's tube; that is the formula used here.
"""

import dataclasses
import math
import numbers

from piezo_motor_ros.params import MotorParams


class TubeError(ValueError):
    """
    An invalid tube design value; carries ``name``, ``value`` and ``allowed``.

    ``name`` is a :class:`TubeDesign` field, or for a design whose values under- or overflow
    in :func:`derive`, the derived quantity that did (the message lists the fields behind it).
    """

    def __init__(self, name, value, allowed, message=None):
        self.name = name
        self.value = value
        self.allowed = allowed
        if message is None:
            message = f'tube design {name!r} = {value!r} is invalid: must be {allowed}'
        super().__init__(message)


@dataclasses.dataclass(frozen=True)
class TubeDesign:
    """
    Geometry, material and measured dynamics of the piezoelectric tube (SI units).

    Every field is a finite real number (Python or numpy); a :class:`TubeError` names the
    first invalid one.

    Attributes
    ----------
    length : float
        Tube length l [m].
    outer_radius, inner_radius : float
        r_o and r_i [m], 0 <= r_i < r_o.
    density : float
        rho [kg/m³].
    electrode_length : float
        Effective electrode length l_0 [m], <= length.
    electrode_pairs : int
        Number of helical interdigitated electrode pairs n, >= 1; any integral value (a numpy
        integer, 5.0) is stored as an int.
    helix_angle : float
        Electrode helix angle alpha [rad], in [0, pi/2).
    d31, d33 : float
        Piezoelectric coefficients [m/V] (= C/N; 1 pC/N = 1e-12 m/V).
    resonance_frequency : float
        First torsional resonance f_r [Hz].
    quality_factor : float
        Q of the torsional resonance [1].
    compensation : float
        Compensation coefficient k of eq. 1, in (0, 1].

    """

    length: float
    outer_radius: float
    inner_radius: float
    density: float
    electrode_length: float
    electrode_pairs: int
    helix_angle: float
    d31: float
    d33: float
    resonance_frequency: float
    quality_factor: float
    compensation: float

    def __post_init__(self):
        """Validate the design."""
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            # numbers.Real, not (int, float): numpy integers are not ints, and numpy floats
            # passed only because float64 happens to subclass float
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise TubeError(field.name, value, 'a finite number')
            try:
                finite = math.isfinite(value)
            except OverflowError:
                # an int beyond the float range: no formula here could use it
                finite = False
            if not finite:
                raise TubeError(field.name, value, 'a finite number')
        for name in ('length', 'outer_radius', 'density', 'electrode_length',
                     'resonance_frequency', 'quality_factor'):
            if getattr(self, name) <= 0.0:
                raise TubeError(name, getattr(self, name), '> 0')
        if not 0.0 <= self.inner_radius < self.outer_radius:
            raise TubeError('inner_radius', self.inner_radius,
                            f'>= 0 and < outer_radius ({self.outer_radius!r} m)')
        if self.electrode_length > self.length:
            raise TubeError('electrode_length', self.electrode_length,
                            f'<= length ({self.length!r} m)')
        if int(self.electrode_pairs) != self.electrode_pairs or self.electrode_pairs < 1:
            raise TubeError('electrode_pairs', self.electrode_pairs, 'an integer >= 1')
        # a count: kept as a plain int whatever integral type (numpy, 5.0) it was given as
        object.__setattr__(self, 'electrode_pairs', int(self.electrode_pairs))
        if not 0.0 <= self.helix_angle < math.pi / 2.0:
            raise TubeError('helix_angle', self.helix_angle, '>= 0 and < pi/2 rad')
        if self.d31 == self.d33:
            raise TubeError('d31', self.d31, f'different from d33 ({self.d33!r} m/V)')
        if not 0.0 < self.compensation <= 1.0:
            raise TubeError('compensation', self.compensation, '> 0 and <= 1')


def paper_tube():
    """
    Return the paper's tube (Section 2, Table 1 and Section 4.1).

    Returns
    -------
    TubeDesign
        l = 15 mm, r_o = 3 mm, r_i = 2.5 mm, rho = 7600 kg/m³, l_0 = 9 mm, n = 5,
        alpha = 45°, d31 = -195 pC/N, d33 = 450 pC/N, f_r = 59.289 kHz, Q = 40, k = 0.75.

    """
    return TubeDesign(
        length=15e-3, outer_radius=3e-3, inner_radius=2.5e-3, density=7600.0,
        electrode_length=9e-3, electrode_pairs=5, helix_angle=math.radians(45.0),
        d31=-195e-12, d33=450e-12, resonance_frequency=59.289e3, quality_factor=40.0,
        compensation=0.75)


@dataclasses.dataclass(frozen=True)
class TubeDerivation:
    """
    Stator parameters derived from a :class:`TubeDesign`.

    Attributes
    ----------
    i_stator : float
        I_p = rho pi l (r_o^4 - r_i^4) / 6 [kg·m²] (eq. 4 with the length restored).
    k_theta : float
        (2 pi f_r)^2 I_p [N·m/rad] (eq. 3).
    c_theta : float
        sqrt(k_theta I_p) / Q [N·m·s/rad] (eq. 5).
    angle_per_volt : float
        Magnitude of eq. 1 per volt [rad/V].
    angle_sign : int
        Sign of eq. 1 as printed (-1 for d31 < d33): the paper's sign convention, which is
        why it prints delta negative. The model uses positive magnitudes.
    delta : float
        k_theta * angle_per_volt [N·m/V], positive.
    damping_ratio : float
        1 / (2 Q) [1].

    """

    i_stator: float
    k_theta: float
    c_theta: float
    angle_per_volt: float
    angle_sign: int
    delta: float
    damping_ratio: float

    def quasi_static_angle(self, voltage):
        """
        Return the quasi-static stator angle magnitude at a voltage.

        Parameters
        ----------
        voltage : float
            Drive voltage [V].

        Returns
        -------
        float
            angle_per_volt * voltage [rad].

        """
        return self.angle_per_volt * voltage

    def to_params(self, base=None):
        """
        Return motor parameters with the stator fields replaced by the derived ones.

        Parameters
        ----------
        base : MotorParams, optional
            Source of the other fields (default: Table 2 defaults).

        Returns
        -------
        MotorParams
            With i_stator, k_theta, c_theta and delta from this derivation.

        """
        base = MotorParams() if base is None else base
        return base.replace(i_stator=self.i_stator, k_theta=self.k_theta,
                            c_theta=self.c_theta, delta=self.delta)


def derive(design):
    """
    Derive the stator parameters from a tube design.

    Parameters
    ----------
    design : TubeDesign
        The tube.

    Returns
    -------
    TubeDerivation
        I_p, k_theta, C_theta, angle per volt and delta.

    Raises
    ------
    TubeError
        If the design's values, valid one by one, give a stator parameter that under- or
        overflows (0 or inf) in floating point; e.g. ``outer_radius`` 1e-200 m.

    """
    t = design
    # the design's checks hold in real numbers; in floats a radius of extreme scale does not:
    # r_o = 1e-200 m underflows r_o^2 to 0 (a ZeroDivisionError in eq. 1). Products, not
    # powers, so that an overflow gives inf to be reported here rather than an OverflowError.
    ro2 = t.outer_radius * t.outer_radius
    ro4 = ro2 * ro2
    ri2 = t.inner_radius * t.inner_radius
    wall4 = ro4 - ri2 * ri2
    if not ro4 > 0.0:
        raise TubeError('outer_radius', t.outer_radius,
                        'large enough that r_o^4 does not underflow to 0 (about 1e-77 m and up)')
    if not math.isfinite(ro4):
        raise TubeError('outer_radius', t.outer_radius,
                        'small enough that r_o^4 does not overflow (below about 1e77 m)')
    if not wall4 > 0.0:
        raise TubeError('inner_radius', t.inner_radius,
                        f'far enough below outer_radius ({t.outer_radius!r} m) that '
                        'r_o^4 - r_i^4 is not rounded to 0')
    omega = 2.0 * math.pi * t.resonance_frequency
    i_p = t.density * math.pi * t.length * wall4 / 6.0
    k_theta = omega * omega * i_p
    c_theta = math.sqrt(k_theta * i_p) / t.quality_factor
    # eq. 1 per volt: theta / V = 2 k (d31 - d33) l0 n cos(alpha) / (pi r_o^2)
    signed = (2.0 * t.compensation * (t.d31 - t.d33) * t.electrode_length
              * t.electrode_pairs * math.cos(t.helix_angle) / (math.pi * ro2))
    angle_per_volt = abs(signed)
    delta = k_theta * angle_per_volt
    # other values of extreme scale (a density of 1e-300, say) can still under- or overflow
    # a product: a stator parameter of 0 or inf is never handed out
    inertia = ('density', 'length', 'outer_radius', 'inner_radius')
    stiffness = inertia + ('resonance_frequency',)
    angle = ('compensation', 'd31', 'd33', 'electrode_length', 'electrode_pairs',
             'helix_angle', 'outer_radius')
    for name, value, sources in (
            ('i_stator', i_p, inertia), ('k_theta', k_theta, stiffness),
            ('c_theta', c_theta, stiffness + ('quality_factor',)),
            ('angle_per_volt', angle_per_volt, angle),
            ('delta', delta, stiffness + angle[:-1])):
        if not (math.isfinite(value) and value > 0.0):
            fields = ', '.join(f'{f} = {getattr(t, f)!r}' for f in sources)
            raise TubeError(name, value, 'a finite number > 0', (
                f'tube design gives {name} = {value!r}: must be a finite number > 0; the '
                f'design values it comes from ({fields}) under- or overflow in floating '
                'point'))
    return TubeDerivation(
        i_stator=i_p, k_theta=k_theta, c_theta=c_theta, angle_per_volt=angle_per_volt,
        angle_sign=1 if signed > 0 else -1, delta=delta,
        damping_ratio=1.0 / (2.0 * t.quality_factor))
