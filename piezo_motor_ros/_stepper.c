/*
 * Fast integrator of the piezo stick-slip motor (paper eqs. 2 and 6).
 *
 * One call advances the model over a batch of piecewise-linear drive segments and records the state
 * at the requested sample times.  Only the Python C API and the buffer protocol are used, so the
 * module builds with nothing but a C compiler and the Python headers (pip here, colcon on Jazzy).
 *
 * The scheme (see ../../shared/notes/numerics.md and README "Fast integrator"):
 *   - the stator is propagated exactly as a damped linear oscillator under a drive torque that is
 *     linear in time over the step and a friction torque M held constant over the step;
 *   - the rotor is propagated exactly under the same constant M and the load torque;
 *   - the LuGre bristle is advanced over space (exact for a monotone relative displacement x at
 *     constant g), and M = sigma0 (z0 + z1)/2 + sigma1 (z1 - z0)/h + B x/h is solved implicitly:
 *     x depends affinely on M, so one monotone scalar equation (Newton inside a bisection bracket,
 *     started from the torque extrapolated from the last three steps);
 *   - step sizes adapt: fine steps where the bristle moves (velocity reversals) or the friction
 *     torque changes fast (torque_step), steps of at most h_ring while stator and rotor ring
 *     (stuck or in partial slip), coarse steps (h_max) in deep slip, long steps while stuck
 *     and the stator is quiet; where the Stribeck drop is large against g_min, the change of
 *     g(v) per step is bounded too (STRIBECK_STEP);
 *   - where the bristle is well below g (stuck and ringing, or a quiet stick) the model is nearly
 *     linear and is propagated by exponential collocation steps (exact for the linear part, the
 *     bristle's nonlinear term |v| z / g quadratic in time): LIN_RING_FACTOR h_ring while
 *     ringing, LIN_QUIET_FACTOR h_stick while quiet (see lin_step);
 *   - a step across which the relative velocity reverses is shortened to end near the reversal;
 *   - the step grid hits every segment boundary and every sample time exactly, except that a
 *     quiet step (stuck, quiet stator, plain or exponential) records the samples inside it
 *     from its Hermite paths.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define NPARAM 13
/* Shorter intervals [s] are not integrated: at most ~1e-3 of the fastest rate (3e8 1/s) */
#define TINY_STEP 1e-12
/*
 * Newton is accepted when its last correction is below this many tolerances (the tolerance is
 * 1e-9 of the torques at stake, so 1e-3 of them): convergence is quadratic, so what is left
 * after applying the correction is ~1e-6 of the torque, far below anything that moves an angle.
 * Measured on the five benchmark cases and Fig. 10's duty 2 %/98 %: against 1e5 (1e-8 left),
 * every error is the same to within 0.0003 points and a step takes 0.02 (4 kHz) to 0.23 (1 kHz)
 * fewer iterations, 2-5 % less time; 1e3 costs 0.4-0.5 more iterations than 1e5.
 */
#define NEWTON_ACCEPT 1e6
#define NCONTROL 8

typedef struct {
    double h, e11, e12, e21, e22;
} Prop;

/*
 * Exponential collocation step of length h (lin_step): the mid-step and end states are affine
 * in the bristle's nonlinear term N = |v| z / g(v) at mid-step and end,
 *   y(tau) = E y0 + uv vt + wv dv + ul load + c0 N0 + cm Nm + c1 N1   (tau = h),
 * and of the mid-step state only v = wp - ws and z are needed (Ev, Ez, ...v, ...z).
 */
typedef struct {
    double h;
    double E[25], uv[5], wv[5], ul[5], c0[5], cm[5], c1[5];
    double Ev[5], Ez[5], uvv, uvz, wvv, wvz, ulv, ulz, c0v, c0z, cmv, cmz, c1v, c1z;
} LinProp;

typedef struct {
    /* physical parameters */
    double k, c, ip, is, ts, tc, s0, s1, b, vs, alpha, delta;
    int s1_vel;
    /* derived; reciprocals because divisions dominate the cost of a Newton iteration */
    double zw, wd, w0sq, gmax, gmin, gc, inv_gc, gdelta, inv_k, inv_ip, inv_is, inv_mu, inv_vs,
        inv_gmin;
    /* stepping controls */
    double h_max, h_min, h_stick, eta, h_bristle, torque_step, mu, h_ring;
    /* largest change of g(v) per step, and whether that bound is on (see STRIBECK_STEP) */
    double g_allow;
    int g_bound;
    int order2;
    /* propagators of the step lengths that recur: h_max, h_stick, h_ring, the bristle floor */
    Prop pmax, stick, ring, floor;
} Model;

typedef struct {
    double steps, newton, rejected, reversals, stuck_ramp_time, ramp_time;
} Stats;

static void prop_make(Prop *p, double h, const Model *m)
{
    double e = exp(-m->zw * h), cs = cos(m->wd * h), sn = sin(m->wd * h);
    p->h = h;
    p->e11 = e * (cs + m->zw / m->wd * sn);
    p->e12 = e * sn / m->wd;
    p->e21 = -e * (m->w0sq / m->wd) * sn;
    p->e22 = e * (cs - m->zw / m->wd * sn);
}

static inline double stribeck_g(const Model *m, double v, double *dgdv)
{
    double r = fabs(v) * m->inv_vs;
    double s = m->alpha == 2.0 ? r * r : pow(r, m->alpha);
    /* exp(-40) is below double resolution relative to tc */
    if (s > 40.0) {
        *dgdv = 0.0;
        return m->gc;
    }
    double e = exp(-s);
    double dsdv;
    if (m->alpha == 2.0) {
        dsdv = 2.0 * v * m->inv_vs * m->inv_vs;
    } else {
        dsdv = r > 0.0 ? m->alpha * s / v : 0.0;
    }
    *dgdv = -m->gdelta * e * dsdv;
    return m->gc + m->gdelta * e;
}

static inline double g_of(const Model *m, double v)
{
    double d;
    return stribeck_g(m, v, &d);
}

static inline double sigma1_eff(const Model *m, double v)
{
    if (!m->s1_vel) {
        return m->s1;
    }
    double r = v * m->inv_vs;
    double s = r * r;
    return s > 40.0 ? 0.0 : m->s1 * exp(-s);
}

/*
 * exp(-a) for a >= 0.  Most steps move the bristle by a small fraction of g, where a short
 * Taylor series (Estrin's scheme: short dependency chains) is cheaper than the library call:
 * below a = 1/16 the first omitted term, a^10/10!, is < 3e-19, and the result is within 2 ulp
 * of exp() (test_fast.py checks it).  Measured 1.06x per step at high preload, where almost
 * every exponential is of this kind.
 */
static inline double exp_neg(double a)
{
    if (!(a < 0.0625)) {
        return exp(-a);
    }
    double a2 = a * a, a4 = a2 * a2, a8 = a4 * a4;
    double p01 = 1.0 - a, p23 = 0.5 - a * (1.0 / 6.0);
    double p45 = (1.0 / 24.0) - a * (1.0 / 120.0), p67 = (1.0 / 720.0) - a * (1.0 / 5040.0);
    double p89 = (1.0 / 40320.0) - a * (1.0 / 362880.0);
    return (p01 + a2 * p23) + a4 * (p45 + a2 * p67) + a8 * p89;
}

/*
 * Bristle advanced over the relative displacement x at constant g; returns z1 and its partial
 * derivatives with respect to x and g.
 */
static inline double bristle_z1(double z0, double x, double g, double *dzdx, double *dzdg)
{
    if (x == 0.0) {
        *dzdx = 1.0;
        *dzdg = 0.0;
        return z0;
    }
    double sg = x > 0.0 ? 1.0 : -1.0;
    double ax = fabs(x);
    double ig = 1.0 / g;
    double e = exp_neg(ax * ig);
    *dzdx = (1.0 - sg * z0 * ig) * e;
    *dzdg = sg * (1.0 - e) + (z0 - sg * g) * e * ax * ig * ig;
    return sg * g + (z0 - sg * g) * e;
}

typedef struct {
    double thp, wp, ths, ws, z, m, x;
    /* the bristle's nonlinear term |v| z / g at the step's ends (exponential steps only) */
    double n0, n1;
    int iters;
} StepOut;

/*
 * Solve M = sigma0 zbar(x) + sigma1 (z1(x) - z0)/h + B x/h + dm, x = x0 - cc M, for the mean
 * friction torque M of the step.  Returns M and sets *xo, *z1o; counts iterations in *iters.
 */
static double solve_torque(const Model *m, double h, double x0, double cc, double z0, double dm,
                           double m_guess, double load, double *xo, double *z1o, double *dzo,
                           int *iters)
{
    /* 1e-9 of the torques at stake: far below what moves any angle measurably */
    const double tol_rel = 1e-9;
    double ih = 1.0 / h;
    double lin = 1.0 + m->b * cc * ih;
    double zmax = fabs(z0) > m->gmax ? fabs(z0) : m->gmax;
    double zb = m->s0 * zmax + 2.0 * m->s1 * zmax * ih + fabs(dm);
    double rhs0 = m->b * x0 * ih + dm;
    double lo = (rhs0 - zb) / lin, hi = (rhs0 + zb) / lin;
    /*
     * z1(x) has a kink at x = 0, where Newton would oscillate: decide the sign of x at the root
     * first (F is increasing in M and x = 0 at M = x0/cc), then iterate on the smooth side only.
     */
    double m_at0 = x0 / cc;
    if (m_at0 > lo && m_at0 < hi) {
        double f0 = m_at0 * lin - rhs0 - m->s0 * z0;
        if (f0 > 0.0) {
            hi = m_at0;
        } else {
            lo = m_at0;
        }
    }
    /* start from the last step's torque, moved just inside the bracket when it lies outside */
    double mm = m_guess;
    if (!(mm > lo)) {
        mm = lo + 1e-9 * (hi - lo);
    } else if (!(mm < hi)) {
        mm = hi - 1e-9 * (hi - lo);
    }
    double tol = tol_rel * (m->ts + fabs(load) + fabs(mm));
    double dz = 0.0;
    int it;
    double x = 0.0, z1 = z0, dzdx, dzdg;
    for (it = 0; it < 100; it++) {
        x = x0 - cc * mm;
        double v = x * ih;
        double dgdv;
        double g = stribeck_g(m, v, &dgdv);
        double s1 = sigma1_eff(m, v);
        z1 = bristle_z1(z0, x, g, &dzdx, &dzdg);
        double zz = m->s0 * 0.5 * (z0 + z1) + s1 * (z1 - z0) * ih;
        double f = mm * lin - rhs0 - zz;
        if (f > 0.0) {
            hi = mm;
        } else {
            lo = mm;
        }
        dz = dzdx + dzdg * dgdv * ih;
        double za = 0.5 * m->s0 + s1 * ih;
        double fp = lin + cc * za * dz;
        if (m->s1_vel) {
            /* d sigma1(v)/dv = -2 v / vs^2 sigma1(v): keeps Newton quadratic */
            fp += cc * (-2.0 * v * m->inv_vs * m->inv_vs) * s1 * (z1 - z0) * ih * ih;
        }
        double mn = fp > 0.0 ? mm - f / fp : 0.5 * (lo + hi);
        /*
         * Converged when the Newton correction is below ACCEPT * tol: convergence is
         * quadratic, so what is left after applying it is ~(ACCEPT tol)^2, far below tol.
         * Checked first: the last correction may land a hair outside the bracket.
         */
        int done = (fp > 0.0 && fabs(mn - mm) <= NEWTON_ACCEPT * tol) || hi - lo <= tol;
        if (!done && fp > 0.0 && dgdv == 0.0 && !m->s1_vel) {
            /*
             * Beyond the Stribeck range g is constant and the curvature of F is exact:
             * F'' = cc^2 za (dz1/dx) / g.  What is left after this correction is then
             * F'' dM^2 / (2 F'), and the correction is accepted once that is below tol (at
             * high preload this ends most solves after one iteration instead of two).
             */
            double dmn = mn - mm;
            done = 0.5 * cc * cc * za * fabs(dzdx) * m->inv_gc * dmn * dmn <= tol * fp;
        }
        if (!done && !(mn > lo && mn < hi)) {
            mn = 0.5 * (lo + hi);
        }
        if (done) {
            /* z1 to first order in the (tiny) last correction: no new exponential */
            double xn = x0 - cc * mn;
            z1 += dz * (xn - x);
            x = xn;
            mm = mn;
            *dzo = dz;
            break;
        }
        mm = mn;
    }
    if (it == 100) {
        *dzo = 0.0;
    }
    *iters += it + 1;
    *xo = x;
    *z1o = z1;
    return mm;
}

/* below this many g the Simpson correction changes nothing that matters: it is skipped */
#define SIMPSON_NEGLIGIBLE 1e-3

/*
 * Whether the Simpson correction is negligible, decided without evaluating the bristle at
 * mid-step (an exponential), where that is certain: beyond the Stribeck range, g is the same
 * constant at x/h and at the mid-step velocity, and on the exact bristle path
 * z(s) = zss + (z0 - zss) exp(-|s|/g) the deviation of z(xm) from the mean of the end values is
 * at most |z0 - zss| ((|x|/g)^2 / 8 + |xm - x/2| / g) (z1 here is the solved end value, the
 * path's to Newton's tolerance).  At high preload this skips the evaluation on ~99 % of the
 * steps; on every benchmark case the results are bit for bit those without it (measured).
 */
static inline int simpson_negligible(const Model *m, double z0, double x, double xm, double ih)
{
    double r1 = fabs(x) * ih * m->inv_vs, r2 = 2.0 * fabs(xm) * ih * m->inv_vs;
    /* exp(-s) below double resolution, as in stribeck_g, at both velocities */
    if (m->alpha != 2.0 || r1 * r1 <= 40.0 || r2 * r2 <= 40.0) {
        return 0;
    }
    double a = fabs(x) * m->inv_gc;
    double zss = x > 0.0 ? m->gc : -m->gc;
    double bound = fabs(z0 - zss) * (0.125 * a * a + fabs(xm - 0.5 * x) * m->inv_gc);
    return bound <= SIMPSON_NEGLIGIBLE * m->gmin;
}

/*
 * One step of length h from state y, drive voltage vt at the step start with slope dv [V/s].
 *
 * The first pass holds the friction torque constant over the step (trapezoidal bristle
 * average).  Where the bristle moves inside the step, a second pass uses Simpson's rule for
 * the time integrals of z: the bristle at mid-step comes from the cubic Hermite path of the
 * relative displacement.  That corrects the mean torque (sigma0 term) and the torque's first
 * moment, which shifts rotor and stator positions (the sigma1 impulse itself is exact:
 * sigma1 (z1 - z0)).  Returns 0 on success, -1 on a non-finite result.
 */
static int take_step(const Model *m, const Prop *p, const double *y, double vt, double dv,
                     double load, double m_guess, StepOut *o)
{
    double h = p->h;
    double thp0 = y[0], wp0 = y[1], ths0 = y[2], ws0 = y[3], z0 = y[4];
    double ih = 1.0 / h;
    double q = m->delta * dv * m->inv_k;
    double pf = (m->delta * vt - m->c * q) * m->inv_k;
    double thp_free = pf * (1.0 - p->e11) + q * h + p->e11 * thp0 + p->e12 * (wp0 - q);
    double wp_free = q + p->e21 * (thp0 - pf) + p->e22 * (wp0 - q);
    double h2i = h * h * 0.5 * m->inv_is;
    double x0 = thp_free - thp0 - ws0 * h + load * h2i;
    double cc = (1.0 - p->e11) * m->inv_k + h2i;
    int iters = 0;
    double x, z1;
    double dz1;
    double mm = solve_torque(m, h, x0, cc, z0, 0.0, m_guess, load, &x, &z1, &dz1, &iters);
    double dj1 = 0.0;
    if (m->order2) {
        double va = wp0 - ws0;
        double vb = wp_free + mm * p->e21 * m->inv_k - (ws0 + (mm - load) * h * m->inv_is);
        double xm = 0.5 * x + 0.125 * h * (va - vb);
        /*
         * only on a monotone path (a reversal inside is resolved by the step control), or one
         * that starts on a reversal: what is left of the old direction, under |va| h, is
         * below a tenth of the step's displacement
         */
        if (x != 0.0 && xm * x > 0.0 && fabs(xm) < fabs(x) &&
            (va * x >= 0.0 || fabs(va) * h < 0.1 * fabs(x)) && vb * x >= 0.0 &&
            !simpson_negligible(m, z0, x, xm, ih)) {
            double d1, d2;
            double zm = bristle_z1(z0, xm, g_of(m, 2.0 * xm * ih), &d1, &d2);
            double dev = zm - 0.5 * (z0 + z1);
            if (fabs(dev) > SIMPSON_NEGLIGIBLE * m->gmin) {
                double dm = m->s0 * (2.0 / 3.0) * dev;
                dj1 = m->s0 * h * h * (z0 - z1) / 12.0 +
                      sigma1_eff(m, x * ih) * (2.0 * h / 3.0) * dev;
                /*
                 * The corrected torque is the first root moved by one Newton step on the
                 * linearisation of the first solve (its slope dz1): the correction is small, so
                 * what a full second solve would add is of its square (measured: no validation
                 * figure changes, and a step costs 0.7-1.0 fewer Newton iterations).
                 */
                double s1 = sigma1_eff(m, x * ih);
                double zp = (0.5 * m->s0 + s1 * ih) * dz1;
                double lin = 1.0 + m->b * cc * ih;
                double f2 = m->b * dj1 * m->inv_mu * ih - dm + zp * dj1 * m->inv_mu;
                double mn = mm - f2 / (lin + cc * zp);
                double xn = x0 - dj1 * m->inv_mu - cc * mn;
                z1 += dz1 * (xn - x);
                x = xn;
                mm = mn;
            }
        }
    }
    o->iters = iters;
    o->m = mm;
    o->x = x;
    o->z = z1;
    o->thp = thp_free - mm * (1.0 - p->e11) * m->inv_k - dj1 * m->inv_ip;
    o->wp = wp_free + mm * p->e21 * m->inv_k;
    o->ths = ths0 + ws0 * h + (mm - load) * h2i + dj1 * m->inv_is;
    o->ws = ws0 + (mm - load) * h * m->inv_is;
    if (!(isfinite(o->thp) && isfinite(o->wp) && isfinite(o->ths) && isfinite(o->ws) &&
          isfinite(o->z) && isfinite(mm))) {
        return -1;
    }
    return 0;
}

/*
 * Largest bristle change allowed in one step.  The nonlinearity of the bristle (the |v| z / g
 * term) scales with |z| / g: near z = 0 the bristle is a linear spring-damper that the
 * implicit step follows well, so the bound widens there (up to ZLIN_WIDEN times).
 */
#define ZLIN_WIDEN 4.0
/* largest growth of the step from one step to the next */
#define GROWTH 2.0
/* relative velocity, in Stribeck velocities, beyond which exp(-(v/vs)^2) < 1e-43: no Stribeck */
#define DEEP_SLIP 10.0
/* bristle within this fraction of its steady state counts as saturated */
#define SATURATED 1e-3
/*
 * Largest change of g(v) across one step, in g_min: each step holds g at one velocity, which
 * misplaces the friction's fall with velocity where the Stribeck drop (T_s - T_c) / sigma0 is
 * large against g_min.  The bound is STRIBECK_STEP g_min, and STRIBECK_SCALE g_min^2 / drop
 * where that is smaller; it is off where the drop is below STRIBECK_OFF g_min (Table 2: 0.18,
 * so no change there).  Unlike the bristle and torque bounds it is not floored at h_bristle: a
 * strong drop is crossed in less than the floor.  Measured: (a) 480 Vpp, 100 Hz, 2 cycles,
 * t_static 6e-4, t_coulomb 1e-4, stribeck_velocity 2, where the drop keeps the stator ringing
 * through the rise after a fall and the rotor drifts back by 6.27e-4 rad in cycle 2 of the
 * reference: without the bound 1.04e-3 rad off at 20 ms (166 % of that drift), with 0.1 g_min
 * 6.25e-5 (10 %), with these constants 2.10e-5 (3.3 %) in 284903 steps instead of 48300;
 * (b) benchmarks/accuracy_sweep.py, 140 random parameter sets around Table 2 (seeds 0-139):
 * runs more than 0.5 % of their largest rotor angle off the reference: 17 (worst 43 %) without
 * the bound, 11 (worst 77 %) with 0.2 g_min, 5 (worst 1.4 %) with these constants and the
 * ring_step default of fast.py scaled by the damper time; 1.67e6, 1.95e6 and 2.72e6 steps in
 * all (those of Table 2 unchanged).  Tuned on 140 other seeds (20, 15 and 7 such runs).
 */
#define STRIBECK_STEP 0.05
#define STRIBECK_SCALE 0.25
#define STRIBECK_OFF 0.2

static inline double dz_allowed(const Model *m, double z0, double z1)
{
    double r = (fabs(z0) > fabs(z1) ? fabs(z0) : fabs(z1)) * m->inv_gmin;
    double w = r < 1.0 / ZLIN_WIDEN ? ZLIN_WIDEN : 1.0 / r;
    return m->eta * m->gmin * (w > 1.0 ? w : 1.0);
}

/* Stator oscillation velocity amplitude about its quasi-static path. */
static inline double stator_ringing(const Model *m, const double *y, double vt, double dv,
                                    double mf)
{
    double q = m->delta * dv / m->k;
    double eq = (m->delta * vt - m->c * q - mf) / m->k;
    double u = y[0] - eq, du = y[1] - q;
    return sqrt(du * du + m->w0sq * u * u);
}

/*
 * Record the pending samples strictly inside a quiet step from t_a to t_b = t_a + h, from its
 * end states (y0 at t_a, y1 at t_b): angles on the cubic Hermite path of each body, velocities
 * its derivative, the bristle linear, the friction torque the step's (constant) one.  A quiet
 * step is one of a stuck rotor under a stator whose ringing moves less than 0.01 T_c / sigma0
 * over it, so these paths are the step's own to far below that; ending the step at every
 * sample instead (the vibrometer's 8e5 a second) cost 8 steps per stick step.
 */
static void record_inside(double *out, const double *st, Py_ssize_t ns, Py_ssize_t *j,
                          double t_a, double h, const double *y0, const double *y1, double v_a,
                          double dv, double mf, const double *zd)
{
    double t_b = t_a + h, ih = 1.0 / h;
    while (*j < ns && st[*j] < t_b) {
        double tau = st[*j] - t_a;
        double u = tau < 0.0 ? 0.0 : tau * ih, u2 = u * u, u3 = u2 * u;
        double h00 = 2.0 * u3 - 3.0 * u2 + 1.0, h10 = (u3 - 2.0 * u2 + u) * h;
        double h01 = 3.0 * u2 - 2.0 * u3, h11 = (u3 - u2) * h;
        double d00 = (6.0 * u2 - 6.0 * u) * ih, d10 = 3.0 * u2 - 4.0 * u + 1.0;
        double d11 = 3.0 * u2 - 2.0 * u;
        double *r = out + 7 * *j;
        r[0] = v_a + dv * tau;
        r[1] = h00 * y0[0] + h10 * y0[1] + h01 * y1[0] + h11 * y1[1];
        r[2] = d00 * (y0[0] - y1[0]) + d10 * y0[1] + d11 * y1[1];
        r[3] = h00 * y0[2] + h10 * y0[3] + h01 * y1[2] + h11 * y1[3];
        r[4] = d00 * (y0[2] - y1[2]) + d10 * y0[3] + d11 * y1[3];
        if (zd) {
            /*
             * an exponential step: the bristle on its Hermite path too (z' = v - N at both
             * ends), the friction torque sigma0 z + sigma1 z' + B v from it
             */
            r[5] = h00 * y0[4] + h10 * zd[0] + h01 * y1[4] + h11 * zd[1];
            double zdu = d00 * (y0[4] - y1[4]) + d10 * zd[0] + d11 * zd[1];
            r[6] = zd[2] * r[5] + zd[3] * zdu + zd[4] * (r[2] - r[4]);
        } else {
            r[5] = y0[4] + (y1[4] - y0[4]) * u;
            r[6] = mf;
        }
        (*j)++;
    }
}

/* Record every pending sample at or before t (to rounding) with the present state. */
static inline void record_samples(double *out, const double *st, Py_ssize_t ns, Py_ssize_t *j,
                                  double t, double v, const double *y, double mf)
{
    while (*j < ns && st[*j] <= t + 1e-15 * fabs(t)) {
        double *r = out + 7 * *j;
        r[0] = v;
        r[1] = y[0];
        r[2] = y[1];
        r[3] = y[2];
        r[4] = y[3];
        r[5] = y[4];
        r[6] = mf;
        (*j)++;
    }
}

/* ---------------------------------------------------------------------------------------- */
/* Exponential steps of the near-linear bristle regime                                       */
/* ---------------------------------------------------------------------------------------- */

/*
 * Where the bristle deflection is well below g (stuck, stator and rotor ringing together on
 * k_theta, or a quiet stick), the LuGre model is nearly linear: with N = |v| z / g(v) the
 * bristle's nonlinear term, z' = v - N and M = sigma0 z + (sigma1 + B) v - sigma1 N, so
 * y' = A y + f(t) + N(t) en with A constant, f the drive (linear in t over a segment) and the
 * load, en = (0, sigma1/Ip, 0, -sigma1/Is, -1).  An exponential collocation step propagates
 * the linear part exactly (E = exp(A h), phi functions) and takes N quadratic in time through
 * its values at 0, h/2 and h, solved for (Nm, N1) by a 2 x 2 Newton (the mid-step and end
 * states are affine in them).  Measured on stuck states of the 1 kHz run: per 3 us step of stuck
 * ringing, the slip error is 1e-5-1e-3 of the trapezoid-in-N version's; where v reverses inside
 * the step N has a kink that the quadratic misses (error ~ h^2), so those steps are redone in
 * LIN_NSUB substeps (unless the slip of the step is negligible against g).
 *
 * Measured on the five benchmark cases and Fig. 10's duty 2 %/98 % (12 cycles at 100 Hz, the
 * sensitive case), against the scheme without these steps: with LIN_Z 0.45 and 10 h_stick,
 * 100 Hz takes 49 % fewer steps, 1 kHz 21 %, friction x36 30 %, 4 and 10 kHz the same, every
 * benchmark error within 0.12 %; duty 2 % final -0.10 %, duty 98 % +0.97 % (+1.03 % and 100 Hz
 * 49 % -> 48 % with the quiet bound over 10 h_stick that a review asked for).  That case swings
 * with the step grid (ring_step 0.8-1.25 us: the step per cycle of the plain scheme spreads by
 * 13 % rms, of this one by 5 %).  The trapezoid in N instead of the quadratic made the step per
 * cycle 10-23 % too small at 2-3 us; LIN_Z 0.25 cuts fewer steps (1 kHz 18 %, x36 5 %) at a
 * similar spread; 5 us ring steps are biased (-10 %).  Samples inside a quiet one come from the
 * Hermite paths of the ends, the bristle's too (z' = v - N); a ring step is not taken over a
 * sample (inside it the cubic paths were 250 times less accurate than its ends).
 */
/* ring steps of this many h_ring, where |z| < LIN_Z g at both ends */
#define LIN_RING_FACTOR 3.0
#define LIN_Z 0.45
/* quiet-stick steps of this many h_stick, where |z| < LIN_QUIET_Z g at both ends */
#define LIN_QUIET_FACTOR 10.0
#define LIN_QUIET_Z 0.5
/* substeps of a step with a reversal of v inside (ring, quiet) */
#define LIN_NSUB 4
#define LIN_QNSUB 8
/* Newton on (Nm, N1) stops at a correction below this fraction of the velocities at stake */
#define LIN_TOL 1e-4
/* a reversal inside a step is resolved only if max|N| h exceeds this many g */
#define LIN_KINK_TOL 1e-4
#define LIN_NMAX 20

/*
 * What the exponential steps need of the model, copied out of it: the address of the Model
 * of integrate() then never leaves its inlined code (passing &m to a function that is not
 * inlined slowed every step by 5-8 %, measured).
 */
typedef struct {
    double k, c, ip, is, inv_ip, inv_is, s0, s1, b, delta, gmin, gc, gdelta, inv_vs, alpha;
} LinPar;

static inline void lin_par(LinPar *p, const Model *m)
{
    p->k = m->k;
    p->c = m->c;
    p->ip = m->ip;
    p->is = m->is;
    p->inv_ip = m->inv_ip;
    p->inv_is = m->inv_is;
    p->s0 = m->s0;
    p->s1 = m->s1;
    p->b = m->b;
    p->delta = m->delta;
    p->gmin = m->gmin;
    p->gc = m->gc;
    p->gdelta = m->gdelta;
    p->inv_vs = m->inv_vs;
    p->alpha = m->alpha;
}

/* the exponential steps' propagators: ringing, its substeps, quiet stick, its substeps */
typedef struct {
    int on;
    LinProp lr, lr_sub, lq, lq_sub;
} LinSet;

/* R = exp(X) for an n x n matrix (n <= LIN_NMAX): scaling and squaring, Taylor of degree 18 */
static void expm_n(int n, const double *X, double *R)
{
    double nrm = 0.0;
    for (int i = 0; i < n; i++) {
        double r = 0.0;
        for (int j = 0; j < n; j++) {
            r += fabs(X[i * n + j]);
        }
        if (r > nrm) {
            nrm = r;
        }
    }
    int s = 0;
    while (nrm > 0.25 && s < 60) {
        nrm *= 0.5;
        s++;
    }
    double sc = ldexp(1.0, -s);
    double Y[LIN_NMAX * LIN_NMAX], T[LIN_NMAX * LIN_NMAX];
    for (int i = 0; i < n * n; i++) {
        Y[i] = X[i] * sc;
        R[i] = 0.0;
    }
    for (int i = 0; i < n; i++) {
        R[i * n + i] = 1.0;
    }
    /* Horner: R = I + Y (I + Y/2 (I + Y/3 (...))) */
    for (int kk = 18; kk >= 1; kk--) {
        for (int i = 0; i < n; i++) {
            for (int j = 0; j < n; j++) {
                double acc = 0.0;
                for (int l = 0; l < n; l++) {
                    acc += Y[i * n + l] * R[l * n + j];
                }
                T[i * n + j] = acc / kk + (i == j ? 1.0 : 0.0);
            }
        }
        memcpy(R, T, sizeof(double) * n * n);
    }
    for (int q = 0; q < s; q++) {
        for (int i = 0; i < n; i++) {
            for (int j = 0; j < n; j++) {
                double acc = 0.0;
                for (int l = 0; l < n; l++) {
                    acc += R[i * n + l] * R[l * n + j];
                }
                T[i * n + j] = acc;
            }
        }
        memcpy(R, T, sizeof(double) * n * n);
    }
}

/* the linear part A of the model (N = 0), row-major 5 x 5 */
static void lin_matrix(const LinPar *m, double *A)
{
    double d = m->s1 + m->b;
    for (int i = 0; i < 25; i++) {
        A[i] = 0.0;
    }
    A[0 * 5 + 1] = 1.0;
    A[1 * 5 + 0] = -m->k * m->inv_ip;
    A[1 * 5 + 1] = -(m->c + d) * m->inv_ip;
    A[1 * 5 + 3] = d * m->inv_ip;
    A[1 * 5 + 4] = -m->s0 * m->inv_ip;
    A[2 * 5 + 3] = 1.0;
    A[3 * 5 + 1] = d * m->inv_is;
    A[3 * 5 + 3] = -d * m->inv_is;
    A[3 * 5 + 4] = m->s0 * m->inv_is;
    A[4 * 5 + 1] = 1.0;
    A[4 * 5 + 3] = -1.0;
}

/*
 * E = exp(A tau), P_k = tau^k phi_k(A tau) (k = 1..3) from the exponential of the augmented
 * matrix [[X, I, 0, 0], [0, 0, I, 0], [0, 0, 0, I], 0], X = A tau, in a state scaled to time
 * units of tau (velocities times tau) so that X is balanced.
 */
static void lin_phis(const LinPar *m, double tau, double *E, double *P1, double *P2, double *P3)
{
    double A[25], D[5] = {1.0, 1.0 / tau, 1.0, 1.0 / tau, 1.0};
    lin_matrix(m, A);
    double X[400], R[400];
    for (int i = 0; i < 400; i++) {
        X[i] = 0.0;
    }
    for (int i = 0; i < 5; i++) {
        for (int j = 0; j < 5; j++) {
            X[i * 20 + j] = A[i * 5 + j] * tau * D[j] / D[i];
        }
        X[i * 20 + 5 + i] = 1.0;
        X[(5 + i) * 20 + 10 + i] = 1.0;
        X[(10 + i) * 20 + 15 + i] = 1.0;
    }
    expm_n(20, X, R);
    for (int i = 0; i < 5; i++) {
        for (int j = 0; j < 5; j++) {
            double f = D[i] / D[j];
            E[i * 5 + j] = R[i * 20 + j] * f;
            P1[i * 5 + j] = tau * R[i * 20 + 5 + j] * f;
            P2[i * 5 + j] = tau * tau * R[i * 20 + 10 + j] * f;
            P3[i * 5 + j] = tau * tau * tau * R[i * 20 + 15 + j] * f;
        }
    }
}

/*
 * The state at tau (h/2 or h) of a step of length h:
 *   y(tau) = E y0 + uv vt + wv dv + ul load + c0 N0 + cm Nm + c1 N1.
 */
static void lin_at(const LinPar *m, double h, double tau, double *E, double *uv, double *wv,
                   double *ul, double *c0, double *cm, double *c1)
{
    double P1[25], P2[25], P3[25];
    lin_phis(m, tau, E, P1, P2, P3);
    double en[5] = {0.0, m->s1 * m->inv_ip, 0.0, -m->s1 * m->inv_is, -1.0};
    double ih = 1.0 / h, ih2 = ih * ih;
    for (int i = 0; i < 5; i++) {
        uv[i] = P1[i * 5 + 1] * m->delta * m->inv_ip;
        wv[i] = P2[i * 5 + 1] * m->delta * m->inv_ip;
        ul[i] = -P1[i * 5 + 3] * m->inv_is;
        /* Q_k = int_0^tau e^{A (tau - s)} s^k ds en = k! tau^{k+1} phi_{k+1}(A tau) en */
        double q0 = 0.0, q1 = 0.0, q2 = 0.0;
        for (int j = 0; j < 5; j++) {
            q0 += P1[i * 5 + j] * en[j];
            q1 += P2[i * 5 + j] * en[j];
            q2 += 2.0 * P3[i * 5 + j] * en[j];
        }
        /* N(s) = N0 L0 + Nm Lm + N1 L1, the Lagrange basis on 0, h/2, h in powers of s */
        c0[i] = q0 - 3.0 * q1 * ih + 2.0 * q2 * ih2;
        cm[i] = 4.0 * q1 * ih - 4.0 * q2 * ih2;
        c1[i] = -q1 * ih + 2.0 * q2 * ih2;
    }
}

static void lin_make(LinProp *L, double h, const LinPar *m)
{
    lin_at(m, h, h, L->E, L->uv, L->wv, L->ul, L->c0, L->cm, L->c1);
    double E[25], uv[5], wv[5], ul[5], c0[5], cm[5], c1[5];
    lin_at(m, h, 0.5 * h, E, uv, wv, ul, c0, cm, c1);
    for (int j = 0; j < 5; j++) {
        L->Ev[j] = E[5 + j] - E[15 + j];
        L->Ez[j] = E[20 + j];
    }
    L->uvv = uv[1] - uv[3];
    L->uvz = uv[4];
    L->wvv = wv[1] - wv[3];
    L->wvz = wv[4];
    L->ulv = ul[1] - ul[3];
    L->ulz = ul[4];
    L->c0v = c0[1] - c0[3];
    L->c0z = c0[4];
    L->cmv = cm[1] - cm[3];
    L->cmz = cm[4];
    L->c1v = c1[1] - c1[3];
    L->c1z = c1[4];
    L->h = h;
}

/*
 * The propagators made last, keyed on everything they depend on: model_init runs on every
 * call of integrate (with the GIL held) and one propagator is two 20 x 20 exponentials.
 */
#define LIN_CACHE 8
static struct {
    double key[9];
    LinProp L;
} lin_cache[LIN_CACHE];
static int lin_cache_n = 0, lin_cache_next = 0;

static void lin_make_cached(LinProp *L, double h, const LinPar *m)
{
    double key[9] = {h, m->k, m->c, m->ip, m->is, m->s0, m->s1, m->b, m->delta};
    for (int i = 0; i < lin_cache_n; i++) {
        if (memcmp(lin_cache[i].key, key, sizeof(key)) == 0) {
            *L = lin_cache[i].L;
            return;
        }
    }
    lin_make(L, h, m);
    memcpy(lin_cache[lin_cache_next].key, key, sizeof(key));
    lin_cache[lin_cache_next].L = *L;
    lin_cache_next = (lin_cache_next + 1) % LIN_CACHE;
    if (lin_cache_n < LIN_CACHE) {
        lin_cache_n++;
    }
}

/*
 * g(v) for the exponential steps: exp(-s) of the Stribeck curve from exp_neg (within 2 ulp
 * below s = 1/16, its 8th power up to s = 1/2, within ~20 ulp), the library beyond
 */
static inline double stribeck_g_lin(const LinPar *m, double v, double *dgdv)
{
    if (m->alpha != 2.0) {
        double r = fabs(v) * m->inv_vs, s = pow(r, m->alpha);
        if (s > 40.0) {
            *dgdv = 0.0;
            return m->gc;
        }
        double e = exp(-s);
        *dgdv = r > 0.0 ? -m->gdelta * e * m->alpha * s / v : 0.0;
        return m->gc + m->gdelta * e;
    }
    double r = v * m->inv_vs, s = r * r, e;
    if (s < 0.0625) {
        e = exp_neg(s);
    } else if (s < 0.5) {
        e = exp_neg(0.125 * s);
        e *= e;
        e *= e;
        e *= e;
    } else if (s > 40.0) {
        *dgdv = 0.0;
        return m->gc;
    } else {
        e = exp(-s);
    }
    *dgdv = -m->gdelta * e * 2.0 * v * m->inv_vs * m->inv_vs;
    return m->gc + m->gdelta * e;
}

/* N = |v| z / g(v) and its partial derivatives */
static inline double bristle_nd(const LinPar *m, double v, double z, double *dndv, double *dndz)
{
    double dg;
    double g = stribeck_g_lin(m, v, &dg);
    double ig = 1.0 / g;
    double av = fabs(v), sv = v > 0.0 ? 1.0 : (v < 0.0 ? -1.0 : 0.0);
    *dndz = av * ig;
    *dndv = (sv - av * dg * ig) * z * ig;
    return av * z * ig;
}

/*
 * One collocation step of L->h.  Returns 1 with *o filled if Newton converged and
 * |z1| < zthr g; *kinked is set where v reverses inside (at the nodes) and the step's slip
 * matters.
 */
static int lin_step1(const LinPar *m, const LinProp *L, const double *y, double vt, double dv,
                     double load, double zthr, StepOut *o, int *kinked)
{
    *kinked = 0;
    double v0 = y[1] - y[3];
    double dd1, dd2;
    double n0 = bristle_nd(m, v0, y[4], &dd1, &dd2);
    double yl[5];
    for (int i = 0; i < 5; i++) {
        const double *e = L->E + 5 * i;
        yl[i] = e[0] * y[0] + e[1] * y[1] + e[2] * y[2] + e[3] * y[3] + e[4] * y[4] +
                L->uv[i] * vt + L->wv[i] * dv + L->ul[i] * load + L->c0[i] * n0;
    }
    double vl1 = yl[1] - yl[3], zl1 = yl[4];
    double c1mv = L->cm[1] - L->cm[3], c1mz = L->cm[4], c11v = L->c1[1] - L->c1[3];
    double c11z = L->c1[4];
    const double *ev = L->Ev, *ez = L->Ez;
    double vlm = ev[0] * y[0] + ev[1] * y[1] + ev[2] * y[2] + ev[3] * y[3] + ev[4] * y[4] +
                 L->uvv * vt + L->wvv * dv + L->ulv * load + L->c0v * n0;
    double zlm = ez[0] * y[0] + ez[1] * y[1] + ez[2] * y[2] + ez[3] * y[3] + ez[4] * y[4] +
                 L->uvz * vt + L->wvz * dv + L->ulz * load + L->c0z * n0;
    double nm = n0, n1 = n0, vm = 0.0, v1 = 0.0;
    int it, ok = 0;
    for (it = 0; it < 8; it++) {
        vm = vlm + L->cmv * nm + L->c1v * n1;
        v1 = vl1 + c1mv * nm + c11v * n1;
        double zm = zlm + L->cmz * nm + L->c1z * n1, z1 = zl1 + c1mz * nm + c11z * n1;
        double amv, amz, a1v, a1z;
        double fm = nm - bristle_nd(m, vm, zm, &amv, &amz);
        double f1 = n1 - bristle_nd(m, v1, z1, &a1v, &a1z);
        /* Jacobian of (fm, f1) in (nm, n1) */
        double j11 = 1.0 - (amv * L->cmv + amz * L->cmz), j12 = -(amv * L->c1v + amz * L->c1z);
        double j21 = -(a1v * c1mv + a1z * c1mz), j22 = 1.0 - (a1v * c11v + a1z * c11z);
        double det = j11 * j22 - j12 * j21;
        double dm = (fm * j22 - f1 * j12) / det, d1 = (j11 * f1 - j21 * fm) / det;
        nm -= dm;
        n1 -= d1;
        /* quadratic convergence: what is left after a correction of 1e-4 is ~1e-8 */
        double sc = LIN_TOL * (fabs(vl1) + fabs(vlm) + fabs(n1) + fabs(nm)) + 1e-30;
        if (fabs(dm) <= sc && fabs(d1) <= sc) {
            ok = 1;
            break;
        }
    }
    o->iters = it + 1;
    if (!ok) {
        return 0;
    }
    /* a reversal of v inside matters only where the step's slip, under max|N| h, does */
    double nmax = fmax(fabs(n0), fmax(fabs(nm), fabs(n1)));
    if (!(v0 * vm > 0.0 && vm * v1 > 0.0) && nmax * L->h > LIN_KINK_TOL * m->gmin) {
        *kinked = 1;
    }
    double y1[5];
    for (int i = 0; i < 5; i++) {
        y1[i] = yl[i] + L->cm[i] * nm + L->c1[i] * n1;
    }
    if (!(fabs(y1[4]) < zthr * m->gmin)) {
        return 0;
    }
    o->thp = y1[0];
    o->wp = y1[1];
    o->ths = y1[2];
    o->ws = y1[3];
    o->z = y1[4];
    /* the step's mean friction torque from the rotor's momentum balance */
    o->m = m->is * (y1[3] - y[3]) / L->h + load;
    o->x = (y1[0] - y[0]) - (y1[2] - y[2]);
    o->n0 = n0;
    o->n1 = n1;
    return isfinite(o->thp) && isfinite(o->wp) && isfinite(o->ths) && isfinite(o->ws) &&
           isfinite(o->z);
}

/* one collocation step of F->h; where v reverses inside (and it matters), nsub of S->h */
static int lin_step(const LinPar *m, const LinProp *F, const LinProp *S, int nsub,
                    const double *y, double vt, double dv, double load, double zthr,
                    StepOut *o)
{
    int kinked;
    if (!lin_step1(m, F, y, vt, dv, load, zthr, o, &kinked)) {
        return 0;
    }
    if (!kinked) {
        return 1;
    }
    double yy[5];
    memcpy(yy, y, sizeof(yy));
    int iters = o->iters;
    double n_start = o->n0;
    for (int q = 0; q < nsub; q++) {
        int k2;
        if (!lin_step1(m, S, yy, vt + dv * q * S->h, dv, load, zthr, o, &k2)) {
            return 0;
        }
        iters += o->iters;
        yy[0] = o->thp;
        yy[1] = o->wp;
        yy[2] = o->ths;
        yy[3] = o->ws;
        yy[4] = o->z;
    }
    o->iters = iters;
    o->n0 = n_start;
    o->m = m->is * (yy[3] - y[3]) / F->h + load;
    o->x = (yy[0] - y[0]) - (yy[2] - y[2]);
    return 1;
}

static void lin_init(LinSet *ls, const LinPar *p, double h_ring, double h_stick, int s1_vel)
{
    ls->on = !s1_vel;
    if (ls->on) {
        lin_make_cached(&ls->lr, LIN_RING_FACTOR * h_ring, p);
        lin_make_cached(&ls->lr_sub, LIN_RING_FACTOR * h_ring / LIN_NSUB, p);
        lin_make_cached(&ls->lq, LIN_QUIET_FACTOR * h_stick, p);
        lin_make_cached(&ls->lq_sub, LIN_QUIET_FACTOR * h_stick / LIN_QNSUB, p);
    }
}

typedef struct {
    int linstep, hits_end;
    double h, tend;
} LinTry;

/*
 * The exponential step of a loop iteration, if one applies (outlined: the stepping loop stays
 * as small as without it).  quiet: the quiet-stick step of LIN_QUIET_FACTOR h_stick, else the
 * plain quiet step's h; not quiet: the ring step (the caller checked |z|, |v| and the room).
 */
__attribute__((noinline)) static LinTry lin_try(const LinPar *lp, const LinSet *ls, int quiet,
                                                const double *y, double vt, double dv,
                                                double load, double t, double t1, double tend,
                                                double h, int hits_end, double h_stick,
                                                StepOut *o)
{
    LinTry r = {0, hits_end, h, tend};
    double yc[5] = {y[0], y[1], y[2], y[3], y[4]};
    if (quiet) {
        if (!hits_end &&
            lin_step(lp, &ls->lq, &ls->lq_sub, LIN_QNSUB, yc, vt, dv, load, LIN_QUIET_Z, o)) {
            r.linstep = 2;
        } else {
            /* the plain quiet step */
            r.h = h_stick;
            r.hits_end = 0;
            if (tend - t <= r.h * (1.0 + 1e-9)) {
                r.h = tend - t;
                r.hits_end = 1;
            }
        }
    } else if (lin_step(lp, &ls->lr, &ls->lr_sub, LIN_NSUB, yc, vt, dv, load, LIN_Z, o)) {
        /*
         * stuck and ringing with the bristle well below g: one exponential step, not cut at
         * sample times (it records them from inside)
         */
        r.linstep = 1;
        r.h = ls->lr.h;
        r.tend = t1;
        r.hits_end = t1 - t <= r.h * (1.0 + 1e-9);
    }
    return r;
}

static int get_buf(PyObject *obj, Py_buffer *b, int writable, const char *name, Py_ssize_t n)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, b, flags) < 0) {
        return -1;
    }
    if (b->itemsize != 8 || (b->format && strcmp(b->format, "d") != 0)) {
        PyErr_Format(PyExc_TypeError, "%s must be a contiguous float64 buffer", name);
        PyBuffer_Release(b);
        return -1;
    }
    if (n >= 0 && b->len / 8 != n) {
        PyErr_Format(PyExc_ValueError, "%s must hold %zd values, got %zd", name, n, b->len / 8);
        PyBuffer_Release(b);
        return -1;
    }
    return 0;
}

__attribute__((always_inline)) static inline int model_init(Model *m, const double *pr,
                                                         const double *ctl)
{
    double h_max = ctl[0], h_min = ctl[1], h_stick = ctl[2], eta = ctl[3];
    m->k = pr[0];
    m->c = pr[1];
    m->ip = pr[2];
    m->is = pr[3];
    m->ts = pr[4];
    m->tc = pr[5];
    m->s0 = pr[6];
    m->s1 = pr[7];
    m->b = pr[8];
    m->vs = pr[9];
    m->alpha = pr[10];
    m->delta = pr[11];
    m->s1_vel = pr[12] != 0.0;
    m->w0sq = m->k / m->ip;
    m->zw = m->c / (2.0 * m->ip);
    if (m->zw * m->zw >= m->w0sq) {
        PyErr_SetString(PyExc_ValueError,
                        "stator must be underdamped: c_theta < 2*sqrt(k_theta*i_stator)");
        return -1;
    }
    m->wd = sqrt(m->w0sq - m->zw * m->zw);
    m->gmax = (m->ts > m->tc ? m->ts : m->tc) / m->s0;
    m->gmin = (m->ts < m->tc ? m->ts : m->tc) / m->s0;
    m->gc = m->tc / m->s0;
    m->inv_gc = m->s0 / m->tc;
    m->gdelta = (m->ts - m->tc) / m->s0;
    m->inv_k = 1.0 / m->k;
    m->inv_ip = 1.0 / m->ip;
    m->inv_is = 1.0 / m->is;
    m->inv_vs = 1.0 / m->vs;
    m->inv_gmin = 1.0 / m->gmin;
    if (!(h_max > 0.0 && h_min > 0.0 && h_min <= h_max && h_stick >= h_max && eta > 0.0)) {
        PyErr_SetString(PyExc_ValueError,
                        "step controls must satisfy 0 < h_min <= h_max <= h_stick, eta > 0");
        return -1;
    }
    m->h_max = h_max;
    m->h_min = h_min;
    m->h_stick = h_stick;
    m->eta = eta;
    m->order2 = ctl[4] != 0.0;
    m->h_bristle = ctl[5];
    m->torque_step = ctl[6];
    if (!(m->torque_step > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "step controls must satisfy torque_step > 0");
        return -1;
    }
    if (!(m->h_bristle >= h_min && m->h_bristle <= h_max)) {
        PyErr_SetString(PyExc_ValueError,
                        "step controls must satisfy h_min <= h_bristle <= h_max");
        return -1;
    }
    m->h_ring = ctl[7];
    if (!(m->h_ring >= h_min && m->h_ring <= h_max)) {
        PyErr_SetString(PyExc_ValueError, "step controls must satisfy h_min <= h_ring <= h_max");
        return -1;
    }
    m->mu = m->ip * m->is / (m->ip + m->is);
    m->inv_mu = 1.0 / m->mu;
    {
        double drop = fabs(m->gdelta);
        m->g_allow = STRIBECK_STEP * m->gmin;
        if (drop > 0.0 && STRIBECK_SCALE * m->gmin / drop < STRIBECK_STEP) {
            m->g_allow = STRIBECK_SCALE * m->gmin * m->gmin / drop;
        }
        m->g_bound = drop > STRIBECK_OFF * m->gmin;
    }
    prop_make(&m->pmax, h_max, m);
    prop_make(&m->stick, h_stick, m);
    prop_make(&m->ring, m->h_ring, m);
    prop_make(&m->floor, m->h_bristle, m);
    return 0;
}

/*
 * integrate(params, controls, state, segments, sample_times, out, load_torque, m_prev, h_prev)
 *   params: 13 floats, controls: 8 floats (h_max, h_min, h_stick, eta, second_order,
 *   h_bristle, torque_step, h_ring; see fast.py), state: writable float64[5] (updated on
 *   success),
 *   segments: float64[n*4] rows (t0, t1, v0, v1), sample_times: float64[m] ascending within
 *   (segments[0].t0, segments[-1].t1], out: writable float64[m*7].
 * Returns (steps, newton_iterations, rejected_steps, reversals, stuck_ramp_time, ramp_time,
 *          last_friction_torque).
 */
static PyObject *integrate(PyObject *self, PyObject *args)
{
    PyObject *po, *co, *so, *sego, *sto, *outo;
    double load, m_prev, h_prev;
    if (!PyArg_ParseTuple(args, "OOOOOOddd", &po, &co, &so, &sego, &sto, &outo, &load, &m_prev,
                          &h_prev)) {
        return NULL;
    }
    Py_buffer pb, cb, sb, gb, tb, ob;
    if (get_buf(po, &pb, 0, "params", NPARAM) < 0) {
        return NULL;
    }
    if (get_buf(co, &cb, 0, "controls", NCONTROL) < 0) {
        PyBuffer_Release(&pb);
        return NULL;
    }
    Model m;
    int bad = model_init(&m, (const double *)pb.buf, (const double *)cb.buf);
    PyBuffer_Release(&pb);
    PyBuffer_Release(&cb);
    if (bad) {
        return NULL;
    }
    if (get_buf(so, &sb, 1, "state", 5) < 0) {
        return NULL;
    }
    if (get_buf(sego, &gb, 0, "segments", -1) < 0) {
        PyBuffer_Release(&sb);
        return NULL;
    }
    if (get_buf(sto, &tb, 0, "sample_times", -1) < 0) {
        PyBuffer_Release(&sb);
        PyBuffer_Release(&gb);
        return NULL;
    }
    Py_ssize_t nseg = gb.len / 32, ns = tb.len / 8;
    if (get_buf(outo, &ob, 1, "out", ns * 7) < 0) {
        PyBuffer_Release(&sb);
        PyBuffer_Release(&gb);
        PyBuffer_Release(&tb);
        return NULL;
    }
    const double *seg = (const double *)gb.buf, *st = (const double *)tb.buf;
    double *out = (double *)ob.buf;
    double y[5];
    memcpy(y, sb.buf, sizeof(y));
    Stats s = {0, 0, 0, 0, 0, 0};
    int err = 0;
    Py_ssize_t j = 0;
    double mf = m_prev;
    /*
     * divided differences of the step-mean friction torque at the last steps' midpoints: the
     * slope over the last gap [N·m/s] and the second difference [N·m/s^2]; gap_prev is the
     * time between the last two midpoints [s]
     */
    double mf_rate = 0.0, h_last = 0.0, mf_curv = 0.0, rate_prev = 0.0, gap_prev = 0.0;
    double h_next = h_prev > 0.0 ? h_prev : m.h_min;
    /* a hint is a step of an earlier call: keep it within this call's bounds */
    if (h_next < m.h_min) {
        h_next = m.h_min;
    }
    if (h_next > m.h_max) {
        h_next = m.h_max;
    }
    Prop pcur;
    pcur.h = -1.0;
    /* the exponential steps (not with the velocity-dependent sigma1) */
    LinPar lp;
    lin_par(&lp, &m);
    LinSet ls;
    lin_init(&ls, &lp, m.h_ring, m.h_stick, m.s1_vel);
    /* displacement allowed to run backwards inside one step, relative to g */
    const double eps_rev = 0.05 * m.eta;

    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < nseg && !err; i++) {
        double t0 = seg[4 * i], t1 = seg[4 * i + 1], v0 = seg[4 * i + 2], v1 = seg[4 * i + 3];
        double dur = t1 - t0;
        double dv = dur > 0.0 ? (v1 - v0) / dur : 0.0;
        double t = t0;
        int ramp = dur > 0.0 && v1 != v0;
        while (t1 - t > 1e-15 * fabs(t1) && !err) {
            double vt = v0 + dv * (t - t0);
            double va = y[1] - y[3];
            /*
             * long steps only while stuck with a quiet stator: nothing there needs resolving.
             * The ringing bound is 0.01 g per h_stick, not 0.05: stator and rotor ringing
             * together on k_theta by a few mrad/s passed 0.05, and the samples recorded inside
             * such steps had velocities 7 % of the stick velocity off (0.01: 1.7 %, 6 % more
             * steps at 100 Hz, every benchmark error the same; measured).
             */
            double ringing = fabs(y[4]) < 0.5 * m.gmin ? stator_ringing(&m, y, vt, dv, mf)
                                                        : INFINITY;
            int quiet = ringing * m.h_stick < 0.01 * m.gmin &&
                        fabs(va) * m.h_stick < 0.05 * m.gmin;
            /*
             * The exponential quiet step (10 h_stick) records the samples inside it from the
             * same Hermite paths, so it takes the same bound over its own length: a stator
             * that rings 0.01 g per h_stick moves 0.1 g over it, in three periods of the 33 kHz
             * ringing, which no cubic follows.
             */
            int lin_quiet = quiet && ls.on && ringing * ls.lq.h < 0.01 * m.gmin &&
                            fabs(va) * ls.lq.h < 0.05 * m.gmin;
            double h = quiet ? (lin_quiet ? ls.lq.h : m.h_stick) : h_next;
            double tend = t1;
            /* a quiet step is not cut at sample times: it records them from inside */
            if (j < ns && st[j] < tend && !quiet) {
                tend = st[j];
            }
            int hits_end = 0;
            if (tend - t <= h * (1.0 + 1e-9)) {
                h = tend - t;
                hits_end = 1;
            }
            if (h < TINY_STEP) {
                /* a sliver between two grid points: drift the angles, nothing else moves */
                y[0] += y[1] * h;
                y[2] += y[3] * h;
                t = tend;
                record_samples(out, st, ns, &j, t, dur > 0.0 && t < t1 ? v0 + dv * (t - t0) : v1,
                               y, mf);
                continue;
            }
            StepOut o;
            /* dgs: the change of g(v) over the step (only where the Stribeck bound is on) */
            double dzs = 0.0, ab = 0.0, vb = 0.0, dgs = 0.0;
            int crossed = 0;
            /* 1: an exponential step while ringing, 2: one while quiet */
            int linstep = 0;
            /*
             * A ring step is cut at a sample inside it (a review measured the cubic Hermite
             * paths of a 3 us ring step 250 times less accurate inside than at its ends, 1.5e-6
             * rad on a light rotor's stator angle): where samples come closer than its length,
             * the ringing is stepped as before.
             */
            if (lin_quiet || (ls.on && !quiet && fabs(y[4]) < LIN_Z * m.gmin &&
                              fabs(va) * ls.lr.h < 2.0 * LIN_Z * m.gmin &&
                              t1 - t >= ls.lr.h * (1.0 - 1e-9) &&
                              (j >= ns || st[j] >= t + ls.lr.h * (1.0 - 1e-9)))) {
                StepOut lo;
                LinTry r = lin_try(&lp, &ls, lin_quiet, y, vt, dv, load, t, t1, tend, h,
                                   hits_end, m.h_stick, &lo);
                linstep = r.linstep;
                h = r.h;
                tend = r.tend;
                hits_end = r.hits_end;
                if (linstep) {
                    o = lo;
                    s.newton += o.iters;
                    vb = o.wp - o.ws;
                    dzs = fabs(o.z - y[4]);
                    dgs = m.g_bound ? fabs(g_of(&m, va) - g_of(&m, vb)) : 0.0;
                }
            }
            for (int tries = 0; !linstep; tries++) {
                /* the floor first: at high preload nearly every step is at it */
                const Prop *pp;
                if (h == m.floor.h) {
                    pp = &m.floor;
                } else if (h == m.pmax.h) {
                    pp = &m.pmax;
                } else if (h == m.ring.h) {
                    pp = &m.ring;
                } else if (h == m.stick.h) {
                    pp = &m.stick;
                } else {
                    if (h != pcur.h) {
                        prop_make(&pcur, h, &m);
                    }
                    pp = &pcur;
                }
                /*
                 * Newton starts from the torque extrapolated to this step's middle, on the
                 * parabola through the last three steps' mean torques (at high preload 1.27 ->
                 * 1.16 iterations per step against a straight line through the last two)
                 */
                double d1 = 0.5 * (h_last + h);
                double guess = mf + d1 * (mf_rate + mf_curv * (d1 + gap_prev));
                if (take_step(&m, pp, y, vt, dv, load, guess, &o) < 0) {
                    err = 1;
                    break;
                }
                s.newton += o.iters;
                double mm = o.m;
                double aa = (m.delta * vt - m.c * y[1] - m.k * y[0] - mm) * m.inv_ip -
                            (mm - load) * m.inv_is;
                vb = o.wp - o.ws;
                ab = (m.delta * (vt + dv * h) - m.c * o.wp - m.k * o.thp - mm) * m.inv_ip -
                     (mm - load) * m.inv_is;
                /* relative velocity inside the step: cubic Hermite through both ends */
                double sref = va != 0.0 ? va : vb;
                double fc = 1.0, vopp = 0.0;
                crossed = 0;
                /*
                 * The Hermite path is the chord's weights (positive, summing to 1) times the end
                 * velocities plus h times the end accelerations weighted by at most 4/27: where
                 * both ends have the same sign and a margin larger than that, it cannot cross.
                 */
                int may_cross = !(va * vb > 0.0 &&
                                  fmin(fabs(va), fabs(vb)) >
                                      (4.0 / 27.0) * h * (fabs(aa) + fabs(ab)));
                for (int q = 1; may_cross && q <= 4; q++) {
                    double u = 0.25 * q;
                    double u2 = u * u, u3 = u2 * u;
                    double vq = (2 * u3 - 3 * u2 + 1) * va + (u3 - 2 * u2 + u) * h * aa +
                                (-2 * u3 + 3 * u2) * vb + (u3 - u2) * h * ab;
                    if (q == 4) {
                        vq = vb;
                    }
                    if (vq * sref < 0.0) {
                        if (!crossed) {
                            crossed = 1;
                            /* bisect the first crossing inside (u - 1/4, u] */
                            double lo = u - 0.25, hi = u;
                            for (int it = 0; it < 12; it++) {
                                double c = 0.5 * (lo + hi), c2 = c * c, c3 = c2 * c;
                                double vc = (2 * c3 - 3 * c2 + 1) * va +
                                            (c3 - 2 * c2 + c) * h * aa +
                                            (-2 * c3 + 3 * c2) * vb + (c3 - c2) * h * ab;
                                if (vc * sref < 0.0) {
                                    hi = c;
                                } else {
                                    lo = c;
                                }
                            }
                            fc = hi;
                        }
                        if (fabs(vq) > vopp) {
                            vopp = fabs(vq);
                        }
                    }
                }
                int relevant = fabs(y[4]) > 0.5 * m.gmin || fabs(o.z) > 0.5 * m.gmin;
                dzs = fabs(o.z - y[4]);
                dgs = m.g_bound ? fabs(g_of(&m, va) - g_of(&m, vb)) : 0.0;
                if (tries > 60 || h <= m.h_min * (1.0 + 1e-9)) {
                    break;
                }
                /*
                 * Displacement on each side of the reversal (triangles under the velocity).
                 * A step that starts just before a reversal, where hardly any displacement is
                 * left in the old direction, counts as starting on it: the bristle then moves
                 * over a path that is monotone to within that sliver.
                 */
                double x_new = 0.5 * vopp * (1.0 - fc) * h, x_old = 0.5 * fabs(va) * fc * h;
                if (crossed && relevant && x_new > eps_rev * m.gmin && x_old > eps_rev * m.gmin) {
                    /* land on the reversal instead of stepping over it */
                    h = fc * h;
                } else if (dgs > m.g_allow) {
                    /* g(v) changes too much across the step (a strong Stribeck drop) */
                    double f = 0.8 * m.g_allow / dgs;
                    h *= f < 0.1 ? 0.1 : f;
                } else if (dzs > dz_allowed(&m, y[4], o.z) && h > m.h_bristle * (1.0 + 1e-9)) {
                    double f = 0.8 * sqrt(dz_allowed(&m, y[4], o.z) / dzs);
                    h *= f < 0.1 ? 0.1 : f;
                    if (h < m.h_bristle) {
                        h = m.h_bristle;
                    }
                } else {
                    break;
                }
                if (h < m.h_min) {
                    h = m.h_min;
                }
                hits_end = 0;
                s.rejected += 1;
            }
            if (err) {
                break;
            }
            if (quiet || linstep) {
                /* y still holds the step's start */
                double y1[5] = {o.thp, o.wp, o.ths, o.ws, o.z};
                double zd[5] = {y[1] - y[3] - o.n0, o.wp - o.ws - o.n1, m.s0, m.s1, m.b};
                record_inside(out, st, ns, &j, t, (hits_end ? tend : t + h) - t, y, y1, vt, dv,
                              o.m, linstep ? zd : NULL);
            }
            double m_before = mf;
            {
                double gap = 0.5 * (h + h_last);
                double rate = h_last > 0.0 ? (o.m - mf) / gap : 0.0;
                mf_curv = gap_prev > 0.0 ? (rate - rate_prev) / (gap + gap_prev) : 0.0;
                rate_prev = rate;
                gap_prev = h_last > 0.0 ? gap : 0.0;
                mf_rate = rate;
            }
            h_last = h;
            y[0] = o.thp;
            y[1] = o.wp;
            y[2] = o.ths;
            y[3] = o.ws;
            y[4] = o.z;
            mf = o.m;
            s.steps += 1;
            if (crossed) {
                s.reversals += 1;
            }
            if (ramp) {
                s.ramp_time += h;
                if (fabs(o.x) < 0.5 * m.vs * h) {
                    s.stuck_ramp_time += h;
                }
            }
            if (!quiet) {
                /*
                 * next step: keep the bristle change near eta*g and the change of the friction
                 * torque from step to step within torque_step, and land on a coming reversal
                 */
                double f = dzs > 0.0 ? 0.8 * sqrt(dz_allowed(&m, o.z, o.z) / dzs) : GROWTH;
                double dmf = fabs(o.m - m_before);
                if (dmf * f > 0.8 * m.torque_step) {
                    f = 0.8 * m.torque_step / dmf;
                }
                if (f * h < m.h_bristle) {
                    f = m.h_bristle / h;
                }
                if (dgs * f > 0.8 * m.g_allow) {
                    /* not floored: see STRIBECK_STEP */
                    f = 0.8 * m.g_allow / dgs;
                }
                if (f > GROWTH) {
                    f = GROWTH;
                }
                /*
                 * Deep slip with a saturated bristle: the friction torque is exactly constant
                 * (B = 0) and the step exact at any length, so go straight to h_max; the
                 * reversal landing below still ends the step before the next reversal.
                 */
                int deep = m.b == 0.0 && fabs(vb) > DEEP_SLIP * m.vs && o.z * vb > 0.0 &&
                           fabs(o.z) >= (1.0 - SATURATED) * g_of(&m, vb);
                if (deep) {
                    f = m.h_max / h;
                }
                double base = hits_end && h < h_next ? h_next : h;
                double hn = base * f;
                /*
                 * Anywhere else stator and rotor ring (stuck together on k_theta, or in partial
                 * slip) with a friction torque that swings within the step; held constant over
                 * h_max it misplaces the micro-slips that decide the tiny net step of a
                 * near-symmetric drive (Fig. 10's duty 2 %: the wrong sign). So h_ring caps it.
                 */
                double hcap = deep ? m.h_max : m.h_ring;
                if (fabs(o.z) > 0.5 * m.gmin && vb * ab < 0.0) {
                    /*
                     * land on a coming reversal; one closer than h_bristle is stepped over
                     * from here (the next step starts on it, see above), not approached in
                     * ever shorter steps
                     */
                    double tz = fabs(vb / ab);
                    double cap = tz > m.h_bristle ? tz : m.h_bristle;
                    if (hn > cap) {
                        hn = cap;
                    }
                }
                h_next = hn < m.h_min ? m.h_min : (hn > hcap ? hcap : hn);
            }
            t = hits_end ? tend : t + h;
            record_samples(out, st, ns, &j, t, t >= t1 ? v1 : v0 + dv * (t - t0), y, mf);
        }
        /* samples on the segment end (a jump shows the voltage before it) */
        record_samples(out, st, ns, &j, t1, dur > 0.0 ? v1 : v0, y, mf);
    }
    Py_END_ALLOW_THREADS

    PyBuffer_Release(&gb);
    PyBuffer_Release(&tb);
    if (err) {
        PyBuffer_Release(&sb);
        PyBuffer_Release(&ob);
        PyErr_SetString(PyExc_FloatingPointError,
                        "fast integrator produced a non-finite state; state left unchanged");
        return NULL;
    }
    if (j != ns) {
        PyBuffer_Release(&sb);
        PyBuffer_Release(&ob);
        PyErr_Format(PyExc_ValueError,
                     "sample_times must be ascending and inside the segments' span "
                     "(%zd of %zd recorded)", j, ns);
        return NULL;
    }
    memcpy(sb.buf, y, sizeof(y));
    PyBuffer_Release(&sb);
    PyBuffer_Release(&ob);
    return Py_BuildValue("(dddddddd)", s.steps, s.newton, s.rejected, s.reversals,
                         s.stuck_ramp_time, s.ramp_time, mf, h_next);
}

/* exp_neg(a), exposed so that a test can hold it against math.exp */
static PyObject *py_exp_neg(PyObject *self, PyObject *arg)
{
    double a = PyFloat_AsDouble(arg);
    if (a == -1.0 && PyErr_Occurred()) {
        return NULL;
    }
    if (!(a >= 0.0)) {
        PyErr_SetString(PyExc_ValueError, "exp_neg needs a >= 0");
        return NULL;
    }
    return PyFloat_FromDouble(exp_neg(a));
}

/*
 * lin_propagator(params, h) -> (E, uv, wv, ul, c0, cm, c1) of the exponential step of length h
 * (row-major E), for a test against scipy.linalg.expm
 */
static PyObject *py_lin_propagator(PyObject *self, PyObject *args)
{
    PyObject *po;
    double h;
    if (!PyArg_ParseTuple(args, "Od", &po, &h)) {
        return NULL;
    }
    if (!(h > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "lin_propagator needs h > 0");
        return NULL;
    }
    Py_buffer pb;
    if (get_buf(po, &pb, 0, "params", NPARAM) < 0) {
        return NULL;
    }
    double ctl[NCONTROL] = {3e-6, 1e-9, 1e-5, 0.1, 1.0, 1e-7, 4e-4, 1e-6};
    Model m;
    int bad = model_init(&m, (const double *)pb.buf, ctl);
    PyBuffer_Release(&pb);
    if (bad) {
        return NULL;
    }
    LinPar lp;
    lin_par(&lp, &m);
    LinProp L;
    lin_make(&L, h, &lp);
    const double *vs[7] = {L.E, L.uv, L.wv, L.ul, L.c0, L.cm, L.c1};
    PyObject *r = PyTuple_New(7);
    if (!r) {
        return NULL;
    }
    for (int q = 0; q < 7; q++) {
        int n = q == 0 ? 25 : 5;
        PyObject *l = PyList_New(n);
        if (!l) {
            Py_DECREF(r);
            return NULL;
        }
        for (int i = 0; i < n; i++) {
            PyList_SET_ITEM(l, i, PyFloat_FromDouble(vs[q][i]));
        }
        PyTuple_SET_ITEM(r, q, l);
    }
    return r;
}

static PyMethodDef methods[] = {
    {"lin_propagator", py_lin_propagator, METH_VARARGS,
     "Matrices of the exponential step (E, uv, wv, ul, c0, cm, c1); for tests."},
    {"integrate", integrate, METH_VARARGS,
     "Advance the motor model over drive segments; see piezo_motor_ros.fast."},
    {"exp_neg", py_exp_neg, METH_O, "exp(-a) as the core computes it (a >= 0); for tests."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef moddef = {
    PyModuleDef_HEAD_INIT, "_stepper", "Compiled core of the fast motor integrator.", -1, methods,
};

PyMODINIT_FUNC PyInit__stepper(void)
{
    return PyModule_Create(&moddef);
}
