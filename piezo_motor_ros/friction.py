"""
LuGre friction of the stator-rotor contact (paper eq. 6), vectorised over numpy arrays.

``v`` is the relative velocity theta_p' - theta_s' [rad/s] and ``z`` the mean bristle
deflection [rad]. Every function accepts scalars or broadcastable arrays and returns float64.
"""

import numpy as np


def stribeck_g(v, p):
    """
    Return g(v) = (T_c + (T_s - T_c) exp(-|v / v_s|^alpha)) / sigma0.

    Parameters
    ----------
    v : array_like
        Relative velocity [rad/s].
    p : MotorParams
        Model parameters.

    Returns
    -------
    numpy.ndarray
        Steady-state bristle deflection magnitude [rad]; g(0) = T_s/sigma0,
        g(inf) = T_c/sigma0.

    """
    ratio = np.abs(np.asarray(v, dtype=np.float64)) / p.stribeck_velocity
    return (p.t_coulomb + (p.t_static - p.t_coulomb)
            * np.exp(-ratio ** p.stribeck_exponent)) / p.sigma0


def damping_sigma1(v, p):
    """
    Return the bristle damping sigma1(v).

    Parameters
    ----------
    v : array_like
        Relative velocity [rad/s].
    p : MotorParams
        Model parameters.

    Returns
    -------
    numpy.ndarray
        sigma1 (constant, the paper's default) or sigma1 exp(-(v / v_s)^2) when
        ``p.sigma1_velocity_dependent`` [N·m·s/rad].

    """
    v = np.asarray(v, dtype=np.float64)
    if p.sigma1_velocity_dependent:
        return p.sigma1 * np.exp(-(v / p.stribeck_velocity) ** 2)
    return np.full(v.shape, p.sigma1)


def bristle_rate(v, z, p):
    """
    Return dz/dt = v - |v| z / g(v).

    Parameters
    ----------
    v : array_like
        Relative velocity [rad/s].
    z : array_like
        Bristle deflection [rad].
    p : MotorParams
        Model parameters.

    Returns
    -------
    numpy.ndarray
        Bristle rate [rad/s].

    """
    v = np.asarray(v, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    return v - np.abs(v) * z / stribeck_g(v, p)


def friction_torque(v, z, zdot, p):
    """
    Return M_f = sigma0 z + sigma1(v) dz/dt + B v, the torque on the rotor.

    The stator feels -M_f (positive M_f drags the rotor forward).

    Parameters
    ----------
    v : array_like
        Relative velocity [rad/s].
    z : array_like
        Bristle deflection [rad].
    zdot : array_like
        Bristle rate [rad/s] (from :func:`bristle_rate` in the continuous model).
    p : MotorParams
        Model parameters.

    Returns
    -------
    numpy.ndarray
        Friction torque [N·m].

    """
    v = np.asarray(v, dtype=np.float64)
    return (p.sigma0 * np.asarray(z, dtype=np.float64)
            + damping_sigma1(v, p) * np.asarray(zdot, dtype=np.float64) + p.viscous * v)


def steady_state_bristle(v, p):
    """
    Return the steady-state bristle deflection z_ss = sgn(v) g(v).

    Parameters
    ----------
    v : array_like
        Relative velocity [rad/s].
    p : MotorParams
        Model parameters.

    Returns
    -------
    numpy.ndarray
        z_ss [rad] (0 at v = 0).

    """
    v = np.asarray(v, dtype=np.float64)
    return np.sign(v) * stribeck_g(v, p)


def steady_state_friction(v, p):
    """
    Return the steady-sliding friction torque sgn(v) (T_c + (T_s - T_c) e^{-|v/v_s|^alpha}) + B v.

    Parameters
    ----------
    v : array_like
        Relative velocity [rad/s].
    p : MotorParams
        Model parameters.

    Returns
    -------
    numpy.ndarray
        Friction torque at constant v (dz/dt = 0) [N·m]; tends to T_s as v -> 0+ and to
        T_c + B v at large v; 0 at v = 0.

    """
    v = np.asarray(v, dtype=np.float64)
    return p.sigma0 * steady_state_bristle(v, p) + p.viscous * v
