"""
Reference integrator of the motor model: scipy ``solve_ivp`` at tight tolerance.

The solver is restarted at every drive segment boundary (the voltage is linear inside a
segment, so the right-hand side is smooth there) and, by default, at every sample time, so
samples are solver end points rather than dense-output interpolants. It is the yardstick for
tests and benchmarks (tens to hundreds of times slower than real time), never a node's engine.

Model (paper eqs. 2, 6)::

    I_p θp'' = δ V(t) − C θp' − k θp − M_f        I_s θs'' = M_f − M_load
    M_f = σ0 z + σ1(v) ż + B v,   ż = v − |v| z / g(v),   v = θp' − θs'
"""

import math
import time
import warnings

import numpy as np
from piezo_motor_ros import friction
from piezo_motor_ros.integration import check_inputs, IntegrationResult
from scipy.integrate import solve_ivp

# absolute tolerances per state: angles [rad], velocities [rad/s], bristle [rad]
DEFAULT_ATOL = np.array([1e-12, 1e-9, 1e-12, 1e-9, 1e-13])
METHODS = ('LSODA', 'Radau', 'BDF')
_EPS = np.finfo(np.float64).eps
_TINY_STEP = 1e-13  # s


def make_rhs(params, load_torque=0.0):
    """
    Build scalar-math right-hand side and Jacobian functions of the model.

    Parameters
    ----------
    params : MotorParams
        Model parameters.
    load_torque : float
        Load on the rotor [N·m], positive opposes forward motion.

    Returns
    -------
    tuple of callable
        ``rhs(t, y, v0, slope, t0)`` and ``jac(t, y, v0, slope, t0)`` for a drive voltage
        ``V(t) = v0 + slope (t - t0)``.

    """
    p = params
    i_p, i_s = p.i_stator, p.i_rotor
    k, c, delta = p.k_theta, p.c_theta, p.delta
    s0, s1, visc = p.sigma0, p.sigma1, p.viscous
    t_c, dt_s = p.t_coulomb, p.t_static - p.t_coulomb
    v_s, alpha = p.stribeck_velocity, p.stribeck_exponent
    vdep = p.sigma1_velocity_dependent
    load = float(load_torque)
    exp = math.exp

    def rhs(t, y, v0, slope, t0):
        v = y[1] - y[3]
        av = abs(v)
        r = av / v_s
        g = (t_c + dt_s * exp(-(r * r if alpha == 2.0 else r ** alpha))) / s0
        zdot = v - av * y[4] / g
        sig1 = s1 * exp(-r * r) if vdep else s1
        m_f = s0 * y[4] + sig1 * zdot + visc * v
        volt = v0 + slope * (t - t0)
        return np.array([y[1], (delta * volt - c * y[1] - k * y[0] - m_f) / i_p,
                         y[3], (m_f - load) / i_s, zdot])

    def jac(t, y, v0, slope, t0):
        v = y[1] - y[3]
        z = y[4]
        av = abs(v)
        sgn = math.copysign(1.0, v) if v != 0.0 else 0.0
        r = av / v_s
        e = exp(-(r * r if alpha == 2.0 else r ** alpha))
        g = (t_c + dt_s * e) / s0
        if av > 0.0:
            dg = -dt_s / s0 * e * alpha * r ** (alpha - 1.0) * sgn / v_s
        else:
            dg = 0.0
        h = av / g
        dh = sgn / g - av * dg / (g * g)
        zdot = v - h * z
        dzd_v = 1.0 - z * dh
        if vdep:
            sig1 = s1 * exp(-r * r)
            dsig1 = -2.0 * v / (v_s * v_s) * sig1
        else:
            sig1, dsig1 = s1, 0.0
        dmf_v = dsig1 * zdot + sig1 * dzd_v + visc
        dmf_z = s0 - sig1 * h
        return np.array([
            [0.0, 1.0, 0.0, 0.0, 0.0],
            [-k / i_p, (-c - dmf_v) / i_p, 0.0, dmf_v / i_p, -dmf_z / i_p],
            [0.0, 0.0, 0.0, 1.0, 0.0],
            [0.0, dmf_v / i_s, 0.0, -dmf_v / i_s, dmf_z / i_s],
            [0.0, dzd_v, 0.0, -dzd_v, -h],
        ])

    return rhs, jac


def friction_of_states(params, states):
    """
    Return the friction torque M_f for an array of states.

    Parameters
    ----------
    params : MotorParams
        Model parameters.
    states : numpy.ndarray
        Shape (m, 5).

    Returns
    -------
    numpy.ndarray
        Shape (m,), N·m.

    """
    v = states[:, 1] - states[:, 3]
    z = states[:, 4]
    return friction.friction_torque(v, z, friction.bristle_rate(v, z, params), params)


def integrate(params, state, segments, sample_times, load_torque=0.0, rtol=1e-10, atol=None,
              method='LSODA', exact_samples=True, use_jacobian=True):
    """
    Integrate the motor over drive segments with scipy ``solve_ivp``.

    Parameters
    ----------
    params : MotorParams
        Model parameters.
    state : array_like
        Initial state ``[theta_p, omega_p, theta_s, omega_s, z]`` at segments[0, 0].
    segments : array_like
        Drive voltage, shape (n, 4), rows ``[t_start, t_end, v_start, v_end]``, contiguous;
        zero-length rows are jumps (nothing to integrate).
    sample_times : array_like
        Non-decreasing times in [segments[0, 0], segments[-1, 1]] [s].
    load_torque : float
        Load on the rotor [N·m], positive opposes forward motion.
    rtol : float
        Relative tolerance.
    atol : float or array_like, optional
        Absolute tolerance, scalar or per state; default :data:`DEFAULT_ATOL`.
    method : str
        'LSODA' (default), 'Radau' or 'BDF'.
    exact_samples : bool
        If True, the solver also restarts at every sample time so each sample is a solver
        end point; if False, samples come from the solver's dense output (faster).
    use_jacobian : bool
        Pass the analytic Jacobian to the solver.

    Returns
    -------
    IntegrationResult
        Final state, samples (m, 7) and stats (nfev, njev, nlu, solves, wall_time, ...;
        ``fallbacks`` and ``fallback_spans`` [(t_a, t_b, LSODA message)] for segments that
        LSODA gave up on and Radau solved).
        A sample at a voltage jump reports the voltage before the jump.

    """
    if method not in METHODS:
        raise ValueError(f'method = {method!r}: must be one of {METHODS}')
    y, segments, sample_times, load_torque = check_inputs(state, segments, sample_times,
                                                          load_torque)
    atol = DEFAULT_ATOL if atol is None else np.broadcast_to(
        np.asarray(atol, dtype=np.float64), (5,))
    rhs, jac = make_rhs(params, load_torque)
    start = time.perf_counter()
    m = sample_times.size
    samples = np.empty((m, 7))
    stats = {'backend': 'reference', 'method': method, 'rtol': rtol, 'nfev': 0, 'njev': 0,
             'nlu': 0, 'solves': 0, 'steps': 0}
    first_step = None
    # samples at the very first instant are the initial state
    i = int(np.searchsorted(sample_times, segments[0, 0], side='right')) if m else 0
    if i:
        samples[:i, 0] = segments[0, 2]
        samples[:i, 1:6] = y
    for t_a, t_b, v_a, v_b in segments:
        if t_b == t_a:
            continue
        slope = (v_b - v_a) / (t_b - t_a)
        args = (v_a, slope, t_a)
        j = int(np.searchsorted(sample_times, t_b, side='right')) if m else 0
        if exact_samples:
            stops = np.append(sample_times[i:j], t_b)
            t_prev = t_a
            for n, t_stop in enumerate(stops):
                if t_stop > t_prev:
                    y, first_step = _solve(rhs, jac if use_jacobian else None, method, t_prev,
                                           t_stop, y, args, rtol, atol, first_step, stats)
                    t_prev = t_stop
                if i + n < j:
                    samples[i + n, 1:6] = y
        else:
            t_eval = sample_times[i:j]
            if t_eval.size == 0 or t_eval[-1] != t_b:
                t_eval = np.append(t_eval, t_b)
            ys, first_step = _solve(rhs, jac if use_jacobian else None, method, t_a, t_b, y,
                                    args, rtol, atol, first_step, stats, t_eval=t_eval)
            samples[i:j, 1:6] = ys[:j - i]
            y = ys[-1].copy()
        samples[i:j, 0] = v_a + slope * (sample_times[i:j] - t_a)
        i = j
    samples[:, 6] = friction_of_states(params, samples[:, 1:6])
    stats['wall_time'] = time.perf_counter() - start
    return IntegrationResult(state=np.array(y), samples=samples, stats=stats)


def _rk4(rhs, t_a, t_b, y, args):
    h = t_b - t_a
    k1 = rhs(t_a, y, *args)
    k2 = rhs(t_a + h / 2.0, y + h / 2.0 * k1, *args)
    k3 = rhs(t_a + h / 2.0, y + h / 2.0 * k2, *args)
    k4 = rhs(t_b, y + h * k3, *args)
    return y + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _solve(rhs, jac, method, t_a, t_b, y, args, rtol, atol, first_step, stats, t_eval=None):
    if t_b - t_a < max(_TINY_STEP, 1e3 * _EPS * abs(t_b)):
        # intervals of a few ulps (a sample next to a breakpoint) are below what the
        # solvers accept; one RK4 step over them is exact to rounding (h * rate << 1)
        stats['nfev'] += 4
        stats['tiny_steps'] = stats.get('tiny_steps', 0) + 1
        y1 = _rk4(rhs, t_a, t_b, np.asarray(y, dtype=np.float64), args)
        return (y1, first_step) if t_eval is None else (np.vstack([y1] * len(t_eval)), None)
    kwargs = {'rtol': rtol, 'atol': atol, 'args': args}
    if jac is not None:
        kwargs['jac'] = jac
    if first_step is not None and first_step < t_b - t_a:
        kwargs['first_step'] = first_step
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        sol = solve_ivp(rhs, (t_a, t_b), y, method=method, t_eval=t_eval, **kwargs)
    if not sol.success and method == 'LSODA':
        # LSODA's stiffness switching occasionally gives up in long stuck phases (repeated
        # convergence failures); Radau at the same tolerance is slower but does not. The
        # warning LSODA printed about it is handled here, so it is kept in the stats instead
        # of reaching the user as "perhaps bad Jacobian or tolerances".
        kwargs.pop('first_step', None)
        stats['fallbacks'] = stats.get('fallbacks', 0) + 1
        said = '; '.join(dict.fromkeys(str(w.message) for w in caught)) or sol.message
        stats.setdefault('fallback_spans', []).append((float(t_a), float(t_b), said))
        sol = solve_ivp(rhs, (t_a, t_b), y, method='Radau', t_eval=t_eval, **kwargs)
    else:
        for w in caught:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if not sol.success:
        raise RuntimeError(f'reference integrator ({method}) failed on [{t_a!r}, {t_b!r}] s: '
                           f'{sol.message}')
    stats['nfev'] += int(sol.nfev)
    stats['njev'] += int(sol.njev)
    stats['nlu'] += int(sol.nlu)
    stats['solves'] += 1
    if t_eval is None:
        stats['steps'] += sol.t.size - 1
        steps = np.diff(sol.t)
        return sol.y[:, -1].copy(), (float(steps[-1]) if steps.size else None)
    return sol.y.T, None
