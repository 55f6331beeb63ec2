"""
Fast integrator of the motor model, for real-time use.

The stepping runs in the compiled core :mod:`piezo_motor_ros._stepper`, called once per batch
of drive segments (thousands of steps), never once per step. The scheme:

* the stator is propagated exactly as a damped linear oscillator under a drive torque that is
  linear over the step and a friction torque held constant over the step; the rotor is
  propagated exactly under the same torque and the load;
* the LuGre bristle is advanced over the step's relative displacement x ("integration over
  space", exact for monotone x), and the friction torque
  ``M = sigma0 (z0 + z1) / 2 + sigma1 (z1 - z0) / h + B x / h`` is solved implicitly: x is
  affine in M, which leaves one monotone scalar equation (Newton inside a bisection bracket,
  split at the kink x = 0, started from the torque extrapolated from the last three steps, and
  stopped once the error left is about 1e-6 of the torque: a last correction below 1e-3 of
  it, or below 1e-9 where the curvature of the equation is known exactly);
* where the bristle moves inside a step, a second pass replaces the trapezoidal time average
  of z by Simpson's rule, with the bristle at mid-step taken from the cubic Hermite path of
  the relative displacement; this corrects the mean torque and its first moment, which shifts
  the rotor and stator positions (``second_order``; the sigma1 impulse sigma1 (z1 - z0) is
  exact either way);
* where the bristle is well below its saturation g (stuck with stator and rotor ringing
  together, ``|z| < 0.45 g``, or a quiet stick), the step is an exponential one instead: the
  model is linear there but for the bristle's term ``|v| z / g(v)``, so the linear part is
  propagated exactly (``exp(A h)`` and its phi functions, built once per parameter set) and
  that term is taken quadratic in time through its values at the start, middle and end of
  the step (a 2 x 2 Newton), with four (quiet: eight) substeps where the relative velocity
  reverses inside; these steps are 3 ``ring_step`` long while ringing (so longer than
  ``max_step`` where that is below 3 µs: they are exact but for that term) and 10
  ``stick_step`` while quiet, where the quiet bound then holds over their whole length (not
  with the velocity-dependent sigma1);
* step sizes adapt: the bristle may change by at most ``eta`` times T_c / sigma0 per step and
  the step-mean friction torque by at most ``torque_step`` from one step to the next (but
  these bounds never cut a step below ``bristle_step``), a step over which the relative
  velocity reverses (tested on a cubic Hermite interpolant of it) is shortened to land on the
  reversal (unless it starts within a sliver of the reversal, which it then steps over), deep
  slip with a saturated bristle runs at ``max_step``, a stuck rotor under a quiet stator at
  ``stick_step``, and everything else (stator and rotor ringing, stuck or in partial slip) at
  most at ``ring_step``; where the Stribeck drop (T_s - T_c) / sigma0 exceeds 0.2 T_c / sigma0
  (not with Table 2's 0.18), the change of g(v) across a step is bounded as well, below
  ``bristle_step`` if need be: a strong drop can keep the stator ringing after a fall, and
  the rotor's drift then depends on how each crossing of the Stribeck range is resolved;
* the step grid hits every drive breakpoint and every sample time exactly, except that a step
  of a stuck rotor under a quiet stator records the samples inside it from the cubic Hermite
  paths of its end states (the vibrometer's 8e5 samples a second would cut each such step in
  eight or more); an exponential ring step is not taken where a sample lies inside it.

Accuracy against :mod:`piezo_motor_ros.reference` is tested in ``test/test_fast.py`` and
measured in ``benchmarks/bench_integrator.py``; see README "Fast integrator" for the figures,
including the high-preload case that the ``torque_step`` bound is for.
"""

import math
import numbers
import time

import numpy as np

from piezo_motor_ros import _stepper
from piezo_motor_ros.integration import check_inputs, IntegrationResult
from piezo_motor_ros.params import ParameterError

#: Largest step in slip or ringing [s]. A quarter of the stator's 16.9 µs period is the bound
#: beyond which two reversals could hide inside one step; below it, what decides is measured
#: (README "Fast integrator"): against 2e-6 s, 3e-6 s takes 9 % fewer steps at 1 kHz and 14 %
#: at 10 kHz with errors as small, while 4e-6 s, 5 % fewer again, makes Fig. 10's duty-2 %
#: step 7x as wrong (0.68 % of the duty-0 step instead of 0.09-0.10 %).
DEFAULT_MAX_STEP = 3e-6
#: Largest step outside deep slip [s]: while stator and rotor ring stuck together (or in partial
#: slip) the friction torque swings within a step, and the micro-slips there decide the net
#: step of a near-symmetric drive. Measured on Fig. 10's 12-cycle runs at 100 Hz, 480 V (final
#: rotor angle against the reference; README "Fast integrator"): with 3 µs (max_step) there, duty
#: 2 % is +8.9 % off and its step per cycle has the wrong sign, duty 98 % -99 %; 2 µs is as bad,
#: 1 µs gives -0.27 % and +1.1 % (the right step), 0.5 µs +0.14 % and -1.3 %, 0.25 µs -0.05 %
#: and -0.002 %. 1 µs costs 23 % more steps at 1 kHz and 16 % at 100 Hz; on the duty-2 % run
#: 1 µs takes 20676 steps, 0.5 µs 28790 and 0.25 µs 45536.
DEFAULT_RING_STEP = 1e-6
#: The default ``ring_step`` is at most this many :func:`damper_time` (Table 2: 5.9, so 1 µs),
#: as the bristle floor is at most 0.6 of them: a light rotor or a stiff damper rings faster.
#: Measured on random parameter sets around Table 2 against the reference: a light rotor with
#: viscous friction (i_rotor 1.893e-9 kg·m², viscous 2.544e-5 N·m·s/rad, damper time 1.16e-7 s;
#: 316 Vpp, 2.8 kHz, duty 1, 28 cycles; test_fast.py) ended 1.71 % of its largest angle off with
#: 1 µs, 0.93 % with this default (7.0e-7 s).
RING_STEP_PER_DAMPER_TIME = 6.0
#: Smallest step [s], reached only inside velocity reversals.
DEFAULT_MIN_STEP = 1e-9
#: Step while stuck with a quiet stator [s] (the exponential quiet step is 10 of these).
DEFAULT_STICK_STEP = 1e-5
#: Largest change of the bristle deflection per step, as a fraction of T_c / sigma0.
DEFAULT_ETA = 0.1
#: The bristle and torque bounds never cut a step below this [s]: a reversal transition lasts
#: ~0.3 µs and is damper-dominated (the damper relaxes the relative velocity in 0.17 µs).
#: Measured with this core (README "Benchmarks"): 2e-7 s takes 27 % fewer steps at 1 kHz but
#: is 0.57 % off at friction x36 and 0.38 % at 10 kHz; within 10 % of 1e-7 s the benchmark
#: errors stay below 0.17 %. Reversal landing still cuts steps shorter.
DEFAULT_BRISTLE_STEP = 1e-7
#: The default ``bristle_step`` is at most this many damper times mu / (sigma1 + B) (mu the
#: reduced inertia of stator and rotor): 1e-7 s is 0.59 of Table 2's 0.17 µs, and a lighter
#: rotor or a stiffer damper needs a floor that shrinks with it (with i_rotor = 1e-11 kg·m²,
#: a damper time of 1 ns, the fixed 1e-7 s floor gave a rotor angle of the wrong sign).
BRISTLE_STEP_PER_DAMPER_TIME = 0.6
#: The default ``min_step`` is at most this fraction of the bristle floor (1e-9 s of 1e-7 s).
MIN_STEP_PER_BRISTLE_STEP = 0.01
#: Smallest ``min_step`` [s]: the core does not integrate shorter intervals (it drifts the
#: angles across them), so a shorter step would skip the run.
SHORTEST_STEP = 1e-12
#: Largest change of the step-mean friction torque from one step to the next [N·m], an
#: absolute tolerance (like an ODE solver's atol): where the bristle damper dominates the
#: friction torque and the bristle is not saturated, the torque swings by many T_c within a
#: stator period, and a step that holds it constant over ~1 µs is biased. The bound only bites
#: when the friction is strong against this value (0.17 % of the full-scale drive torque
#: delta * 640 V): at Table 2's friction it costs ~5-10 % more steps, at the paper's 3.6 N
#: preload (friction x36) it takes the 8 kHz, 100-cycle error from 2.1 % to 0.08 % (7.6 % to
#: 0.13 % before ``ring_step`` and the exponential steps; measured, README "Fast integrator").
DEFAULT_TORQUE_STEP = 4e-4
#: Largest ``torque_step`` the model and the node accept [N·m]: four times the full-scale
#: drive torque, so at this value the bound never bites (the scheme without it).
MAX_TORQUE_STEP = 1.0


def pack_params(params):
    """
    Pack model parameters in the order the compiled core expects.

    Parameters
    ----------
    params : MotorParams
        Validated model parameters.

    Returns
    -------
    numpy.ndarray
        13 float64 values.

    """
    p = params
    return np.array([
        p.k_theta, p.c_theta, p.i_stator, p.i_rotor, p.t_static, p.t_coulomb, p.sigma0,
        p.sigma1, p.viscous, p.stribeck_velocity, p.stribeck_exponent, p.delta,
        1.0 if p.sigma1_velocity_dependent else 0.0], dtype=np.float64)


def damper_time(params):
    """
    Relaxation time of the relative velocity under the bristle damper [s].

    Parameters
    ----------
    params : MotorParams
        Model parameters.

    Returns
    -------
    float
        mu / (sigma1 + B), mu = I_p I_s / (I_p + I_s); inf without damping.

    """
    mu = params.i_stator * params.i_rotor / (params.i_stator + params.i_rotor)
    damping = params.sigma1 + params.viscous
    return mu / damping if damping > 0.0 else math.inf


#: Shortest :func:`damper_time` the fast integrator takes [s]: its bristle floor is then
#: 1e-10 s and its smallest step 1e-12 s (:data:`SHORTEST_STEP`). Table 2 has 1.7e-7 s.
MIN_DAMPER_TIME = 1e-10 / BRISTLE_STEP_PER_DAMPER_TIME


def check_params(params):
    """
    Refuse model parameters the fast integrator cannot step accurately.

    Parameters
    ----------
    params : MotorParams
        Model parameters.

    Raises
    ------
    ParameterError
        If :func:`damper_time` is below :data:`MIN_DAMPER_TIME` (a very light rotor or stator,
        or a very stiff damper); the reference integrator still takes them.

    """
    tau = damper_time(params)
    if tau < MIN_DAMPER_TIME:
        names = 'i_stator, i_rotor, sigma1, viscous'
        values = (params.i_stator, params.i_rotor, params.sigma1, params.viscous)
        allowed = (f'a damper time mu / (sigma1 + viscous) >= {MIN_DAMPER_TIME:.3g} s for the '
                   'fast integrator (use the reference integrator below it)')
        raise ParameterError(names, values, allowed,
                             f'parameters {names} = {values} give a damper time of {tau:.3g} s, '
                             f'below what the fast integrator steps: must give {allowed}')


def _positive(name, value, unit):
    if isinstance(value, bool) or not isinstance(value, numbers.Real) \
            or not (math.isfinite(value) and value > 0.0):
        raise ValueError(f'step control {name} = {value!r} is invalid: must be a finite '
                         f'number > 0{unit}')
    return float(value)


def _step_between(name, value, default, min_step, max_step):
    if value is None:
        value = min(max(default, min_step), max_step)
    value = _positive(name, value, ' s')
    if not min_step <= value <= max_step:
        raise ValueError(f'step control {name} = {value!r} s is invalid: must be >= min_step = '
                         f'{min_step!r} s and <= max_step = {max_step!r} s')
    return value


def step_controls(params, max_step=DEFAULT_MAX_STEP, min_step=None,
                  stick_step=DEFAULT_STICK_STEP, eta=DEFAULT_ETA, bristle_step=None,
                  torque_step=DEFAULT_TORQUE_STEP, ring_step=None):
    """
    Validate the step controls of :func:`integrate` and fill in the defaults that depend on them.

    Parameters
    ----------
    params : MotorParams
        Model parameters (the defaults of ``bristle_step``, ``ring_step`` and ``min_step``
        scale with :func:`damper_time`).
    max_step, min_step, stick_step, eta, bristle_step, torque_step, ring_step
        As in :func:`integrate`; None takes the default.

    Returns
    -------
    dict
        The seven controls, validated.

    Raises
    ------
    ValueError
        Naming the control, its value and the allowed range.

    """
    check_params(params)
    max_step = _positive('max_step', max_step, ' s')
    stick_step = _positive('stick_step', stick_step, ' s')
    eta = _positive('eta', eta, ' (a fraction of T_c / sigma0)')
    torque_step = _positive('torque_step', torque_step, ' N·m')
    if stick_step < max_step:
        raise ValueError(f'step control stick_step = {stick_step!r} s is invalid: must be >= '
                         f'max_step = {max_step!r} s')
    floor = min(DEFAULT_BRISTLE_STEP, BRISTLE_STEP_PER_DAMPER_TIME * damper_time(params))
    if min_step is None:
        min_step = min(DEFAULT_MIN_STEP, max(SHORTEST_STEP, MIN_STEP_PER_BRISTLE_STEP * floor),
                       max_step)
    min_step = _positive('min_step', min_step, ' s')
    if not SHORTEST_STEP <= min_step <= max_step:
        raise ValueError(f'step control min_step = {min_step!r} s is invalid: must be >= '
                         f'{SHORTEST_STEP:g} s and <= max_step = {max_step!r} s')
    # the defaults follow the other bounds (a max_step below them caps them)
    bristle_step = _step_between('bristle_step', bristle_step, floor, min_step, max_step)
    ring_default = min(DEFAULT_RING_STEP, RING_STEP_PER_DAMPER_TIME * damper_time(params))
    ring_step = _step_between('ring_step', ring_step, ring_default, min_step, max_step)
    return {'max_step': max_step, 'min_step': min_step, 'stick_step': stick_step, 'eta': eta,
            'bristle_step': bristle_step, 'torque_step': torque_step, 'ring_step': ring_step}


def integrate(params, state, segments, sample_times, load_torque=0.0, *,
              max_step=DEFAULT_MAX_STEP, min_step=None,
              stick_step=DEFAULT_STICK_STEP, eta=DEFAULT_ETA, second_order=True,
              bristle_step=None, torque_step=DEFAULT_TORQUE_STEP, ring_step=None, hint=None):
    """
    Integrate the motor over drive segments with the compiled fast scheme.

    Parameters
    ----------
    params : MotorParams
        Model parameters.
    state : array_like
        Initial state ``[theta_p, omega_p, theta_s, omega_s, z]`` (rad, rad/s, rad, rad/s,
        rad).
    segments : array_like
        Drive voltage, shape (n, 4), rows ``[t_start, t_end, v_start, v_end]`` [s, s, V, V].
    sample_times : array_like
        Non-decreasing times [s] within the segments' span at which to record the state.
    load_torque : float
        Load on the rotor [N·m], positive opposes forward motion.
    max_step, min_step, stick_step : float
        Step-size bounds [s], see the module notes;
        ``1e-12 <= min_step <= max_step <= stick_step``. The default ``min_step`` is
        :data:`DEFAULT_MIN_STEP`, or less for a short :func:`damper_time`.
    eta : float
        Largest bristle change per step relative to T_c / sigma0 (> 0).
    second_order : bool
        Apply the Simpson correction of the bristle's time integrals (default; False gives the
        plain first-order scheme, for comparison).
    bristle_step : float, optional
        Shortest step the bristle and torque bounds may ask for [s], in
        [min_step, max_step]. Default: :data:`DEFAULT_BRISTLE_STEP`, or
        :data:`BRISTLE_STEP_PER_DAMPER_TIME` damper times where that is shorter, limited to
        [min_step, max_step].
    torque_step : float
        Largest change of the step-mean friction torque from one step to the next [N·m]
        (> 0).
    ring_step : float, optional
        Largest step outside deep slip [s], in [min_step, max_step]. Default:
        :data:`DEFAULT_RING_STEP`, or :data:`RING_STEP_PER_DAMPER_TIME` damper times where that
        is shorter, limited to [min_step, max_step].
    hint : dict, optional
        ``stats`` of the previous batch of the same run; carries the friction torque and the
        step size across batch boundaries so that a run split into batches steps alike.

    Returns
    -------
    IntegrationResult
        Final state, samples (columns of :data:`integration.SAMPLE_COLUMNS`) and ``stats``
        (``steps``, ``newton_iterations``, ``rejected_steps``, ``reversals``,
        ``stuck_ramp_time`` and ``ramp_time`` [s], ``friction_torque`` [N·m] and ``next_step``
        [s] at the end, ``wall_time`` [s], ``backend``). ``reversals`` counts the plain steps
        across which the relative velocity reverses, not the reversals inside exponential
        steps.

    Raises
    ------
    ValueError
        For malformed inputs or step controls (naming them).
    FloatingPointError
        If the state became non-finite (the input state is left untouched).

    """
    state, segments, sample_times, load_torque = check_inputs(
        state, segments, sample_times, load_torque)
    c = step_controls(params, max_step, min_step, stick_step, eta, bristle_step, torque_step,
                      ring_step)
    start = time.perf_counter()
    samples = np.empty((sample_times.size, 7), dtype=np.float64)
    y = state.copy()
    if segments.shape[0] == 0:
        return IntegrationResult(y, samples, {'backend': 'fast', 'steps': 0.0,
                                              'wall_time': 0.0})
    # samples at the very start carry the initial state; the core records the rest
    n0 = int(np.searchsorted(sample_times, segments[0, 0], side='right'))
    if n0:
        samples[:n0, 0] = segments[0, 2]
        samples[:n0, 1:6] = y
        samples[:n0, 6] = hint.get('friction_torque', 0.0) if hint else 0.0
    rest = np.ascontiguousarray(sample_times[n0:])
    out = np.empty((rest.size, 7), dtype=np.float64)
    m_prev = float(hint.get('friction_torque', 0.0)) if hint else 0.0
    h_prev = float(hint.get('next_step', 0.0)) if hint else 0.0
    controls = np.array([c['max_step'], c['min_step'], c['stick_step'], c['eta'],
                         1.0 if second_order else 0.0, c['bristle_step'], c['torque_step'],
                         c['ring_step']],
                        dtype=np.float64)
    counters = _stepper.integrate(
        pack_params(params), controls, y, np.ascontiguousarray(segments).reshape(-1), rest,
        out, load_torque, m_prev, h_prev)
    samples[n0:] = out
    names = ('steps', 'newton_iterations', 'rejected_steps', 'reversals', 'stuck_ramp_time',
             'ramp_time', 'friction_torque', 'next_step')
    stats = dict(zip(names, counters))
    stats['wall_time'] = time.perf_counter() - start
    stats['backend'] = 'fast'
    return IntegrationResult(y, samples, stats)
