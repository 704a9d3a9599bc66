/*
 * flatmpc exported controller (C99): one step of flatmpc.control.mpc.MPCController in the
 * `tracking`, `path` or `speed-linear` mode, with DAQP or OSQP for the QP (flatmpc_qp.h)
 * (speed-linear: alpha as the QP's third input, flatmpc.control.mpc.plans.SpeedInput).
 *
 * The numbers of the scenario (spline, limits, weights, the QP's structure) are in the
 * generated flatmpc_data.c; this file is the same for every scenario. Every buffer is
 * static and sized at generation time: nothing is allocated, at init or after.
 *
 * The parts, each the C form of the Python module named:
 *   spline     flatmpc.planning.trajectory        B-spline z(t) and its derivatives (de Boor)
 *   sampler    flatmpc.control.mpc.reference      flags on a uniform grid, the wind-aware
 *                                                 flat maps (8.36)-(8.37) with z' - w
 *   timing     flatmpc.control.mpc.reference      the wind-feasible timing sigma(tau)
 *   tables     flatmpc.control.mpc.linearization  linearization points (8.7)-(8.14), RK4
 *                                                 Jacobians, Voronoi features (8.15)-(8.16),
 *                                                 Riccati terminal cost
 *   estimator  flatmpc.control.wind_estimator     mean wind and current wind (alpha-beta)
 *   clock      flatmpc.control.closest_point      closest-point re-timing (8.20) and capture
 *   qp         flatmpc.control.mpc.qp             the vectors, the model and terminal blocks
 *                                                 of the QP, its solve, the fallback
 */
#include "flatmpc_controller.h"
#include "flatmpc_data.h"

#include <math.h>
#include <string.h>

#include "flatmpc_qp.h"

#define NX FMPC_NX
#define NU FMPC_NU
#define N FMPC_N
#define NQ FMPC_NQ     /* the QP's inputs of a stage: (v_a, Phi), and alpha in speed-linear */
#define NF 6
#define TWO_PI 6.283185307179586
#define PI 3.141592653589793

static double dmin(double a, double b) { return a < b ? a : b; }
static double dmax(double a, double b) { return a > b ? a : b; }
static double clampd(double v, double lo, double hi) { return dmin(dmax(v, lo), hi); }

/* round half to even, as numpy's round */
static double round_even(double v) {
    double r = floor(v + 0.5);
    if (r - v == 0.5 && fmod(r, 2.0) != 0.0) r -= 1.0;
    return r;
}

/* heading error wrapped to (-pi, pi], as np.pi - (np.pi - e) % 2pi */
static double wrap_pi(double e) {
    double m = fmod(PI - e, TWO_PI);
    if (m < 0.0) m += TWO_PI;
    return PI - m;
}

/* ===================================================================== spline */
static double s_t[3][FMPC_SPL_NT];
static double s_c[3][FMPC_SPL_NC][2];
static int s_nt[3], s_nc[3], s_k[3];

static void spline_init(void) {
    int m, i;
    s_nt[0] = FMPC_SPL_NT;
    s_nc[0] = FMPC_SPL_NC;
    s_k[0] = FMPC_SPL_K;
    for (i = 0; i < FMPC_SPL_NT; ++i) s_t[0][i] = fmpc_knots[i];
    for (i = 0; i < FMPC_SPL_NC; ++i) {
        s_c[0][i][0] = fmpc_coef[2 * i];
        s_c[0][i][1] = fmpc_coef[2 * i + 1];
    }
    for (m = 1; m < 3; ++m) {          /* derivative splines, as scipy's BSpline.derivative */
        int k = s_k[m - 1];
        s_k[m] = k - 1;
        s_nt[m] = s_nt[m - 1] - 2;
        s_nc[m] = s_nc[m - 1] - 1;
        for (i = 0; i < s_nt[m]; ++i) s_t[m][i] = s_t[m - 1][i + 1];
        for (i = 0; i < s_nc[m]; ++i) {
            double dt = s_t[m - 1][i + k + 1] - s_t[m - 1][i + 1];
            double f = dt > 0.0 ? k / dt : 0.0;
            s_c[m][i][0] = f * (s_c[m - 1][i + 1][0] - s_c[m - 1][i][0]);
            s_c[m][i][1] = f * (s_c[m - 1][i + 1][1] - s_c[m - 1][i][1]);
        }
    }
}

/* z^(m)(t), t clipped to [t0, tf] */
static void spline_eval(int m, double t, double out[2]) {
    const double *tk = s_t[m];
    int k = s_k[m], nc = s_nc[m];
    int lo = k, hi = nc, l, j, r;
    double d[2][16];
    t = clampd(t, fmpc_t0, fmpc_tf);
    if (k < 0) { out[0] = out[1] = 0.0; return; }
    /* the interval l in [k, nc - 1] with tk[l] <= t < tk[l + 1] (the last one at tf) */
    while (hi - lo > 1) {
        int mid = (lo + hi) / 2;
        if (tk[mid] <= t) lo = mid; else hi = mid;
    }
    l = lo;
    for (j = 0; j <= k; ++j) {
        d[0][j] = s_c[m][j + l - k][0];
        d[1][j] = s_c[m][j + l - k][1];
    }
    for (r = 1; r <= k; ++r)
        for (j = k; j >= r; --j) {
            double den = tk[j + 1 + l - r] - tk[j + l - k];
            double a = den > 0.0 ? (t - tk[j + l - k]) / den : 0.0;
            d[0][j] = (1.0 - a) * d[0][j - 1] + a * d[0][j];
            d[1][j] = (1.0 - a) * d[1][j - 1] + a * d[1][j];
        }
    out[0] = d[0][k];
    out[1] = d[1][k];
}

/* ===================================================================== interp */
/* np.interp on an increasing grid xp (clamped at the ends) */
static double interp(double x, const double *xp, const double *fp, int n) {
    int lo = 0, hi = n - 1;
    if (!(x > xp[0])) return fp[0];
    if (!(x < xp[n - 1])) return fp[n - 1];
    while (hi - lo > 1) {
        int mid = (lo + hi) / 2;
        if (xp[mid] <= x) lo = mid; else hi = mid;
    }
    if (x == xp[lo]) return fp[lo];
    return (fp[lo + 1] - fp[lo]) / (xp[lo + 1] - xp[lo]) * (x - xp[lo]) + fp[lo];
}

/* np.gradient(f, h) */
static void gradient(const double *f, int n, double h, double *out) {
    int i;
    out[0] = (f[1] - f[0]) / h;
    for (i = 1; i < n - 1; ++i) out[i] = (f[i + 1] - f[i - 1]) / (2.0 * h);
    out[n - 1] = (f[n - 1] - f[n - 2]) / h;
}

/* ===================================================================== sampler */
#define GN FMPC_GRID_N
static double g_F[GN][6];          /* z, z', z'' on the grid                         */
static double g_psi[GN];           /* heading branch of the no-wind reference        */
static double g_tau[GN];           /* grid times                                     */

static void sampler_init(void) {
    int i;
    double prev = 0.0;
    for (i = 0; i < GN; ++i) {
        double tg = fmpc_t0 + fmpc_grid_h * i, tin = dmin(tg, fmpc_tf), v[2];
        double raw;
        g_tau[i] = tg;
        spline_eval(0, tin, v); g_F[i][0] = v[0]; g_F[i][1] = v[1];
        spline_eval(1, tin, v); g_F[i][2] = v[0]; g_F[i][3] = v[1];
        spline_eval(2, tin, v); g_F[i][4] = v[0]; g_F[i][5] = v[1];
        raw = atan2(g_F[i][3], g_F[i][2]);
        g_psi[i] = i == 0 ? raw : raw + TWO_PI * round_even((prev - raw) / TWO_PI);
        prev = g_psi[i];
        if (tg > fmpc_tf) {
            double dt = tg - fmpc_tf;
            g_F[i][0] += dt * g_F[i][2];
            g_F[i][1] += dt * g_F[i][3];
            g_F[i][4] = g_F[i][5] = 0.0;
        }
    }
}

/* interp(x, g_tau, fp, GN) on the uniform grid: the interval from the grid step, then the
 * same interval and formula as the bisection (to rounding of the grid's times) */
static double interp_grid(double x, const double *fp) {
    int lo;
    if (!(x > g_tau[0])) return fp[0];
    if (!(x < g_tau[GN - 1])) return fp[GN - 1];
    lo = (int)((x - g_tau[0]) / fmpc_grid_h);
    if (lo > GN - 2) lo = GN - 2;
    if (lo < 0) lo = 0;
    while (lo > 0 && g_tau[lo] > x) --lo;
    while (lo < GN - 2 && g_tau[lo + 1] <= x) ++lo;
    if (x == g_tau[lo]) return fp[lo];
    return (fp[lo + 1] - fp[lo]) / (g_tau[lo + 1] - g_tau[lo]) * (x - g_tau[lo]) + fp[lo];
}

/* the wind-aware flat maps (8.36)-(8.37) of the 3-DOF UAV with v = z' - w */
static void flat_maps(double px, double py, double vx, double vy, double ax, double ay,
                      double branch, double x[3], double u[2]) {
    double psi = atan2(vy, vx), v = hypot(vx, vy);
    x[0] = px;
    x[1] = py;
    x[2] = psi + TWO_PI * round_even((branch - psi) * (1.0 / TWO_PI));
    u[0] = v;
    u[1] = atan((ay * vx - vy * ax) / (fmpc_g * v));
}

/* the reference at virtual time t, flown at rate sg (slope sl), under the wind w */
static void sample(double t, double sg, double sl, const double w[2], double x[3], double u[2]) {
    double s = (t - fmpc_t0) * (1.0 / fmpc_grid_h), a[6], wt, vx, vy, ax, ay, k;
    int i, j, ib;
    s = dmax(s, 0.0);
    i = (int)s;
    if (i > GN - 2) i = GN - 2;
    wt = dmin(s - i, 1.0);
    for (j = 0; j < 6; ++j) a[j] = g_F[i][j] + (g_F[i + 1][j] - g_F[i][j]) * wt;
    vx = a[2]; vy = a[3]; ax = a[4]; ay = a[5];
    ax = ax * (sg * sg);
    ay = ay * (sg * sg);
    k = sg * sl;
    ax += vx * k;
    ay += vy * k;
    vx = vx * sg;
    vy = vy * sg;
    vx = vx - w[0];
    vy = vy - w[1];
    ib = i + (wt >= 0.5);
    if (ib > GN - 1) ib = GN - 1;
    flat_maps(a[0], a[1], vx, vy, ax, ay, g_psi[ib], x, u);
}

/* ===================================================================== timing */
static double tm_speed[GN], tm_dir[GN][2], tm_sigma[GN], tm_slope[GN], tm_t[GN];
static double tm_target[GN], tm_tmp[GN];
static double tm_wind[2], tm_vcap, tm_accel;

static void timing_update(const double w[2]) {
    int i;
    double ww = w[0] * w[0] + w[1] * w[1], sig_max = -INFINITY, step, run, h = fmpc_grid_h;
    tm_wind[0] = w[0];
    tm_wind[1] = w[1];
    for (i = 0; i < GN; ++i) {
        double tw = tm_dir[i][0] * w[0] + tm_dir[i][1] * w[1];
        double va = hypot(tm_dir[i][0] * tm_speed[i] - w[0], tm_dir[i][1] * tm_speed[i] - w[1]);
        double tg = clampd(va, fmpc_v_min, tm_vcap), sm;
        tm_target[i] = tg;
        sm = (tw + sqrt(dmax(tw * tw - ww + tg * tg, 0.0))) / tm_speed[i];
        if (sm > sig_max) sig_max = sm;
    }
    step = tm_accel * h / dmax(1.0, sig_max);
    run = INFINITY;                   /* forward envelope */
    for (i = 0; i < GN; ++i) {
        double ii = (double)i * step;
        run = dmin(run, tm_target[i] - ii);
        tm_tmp[i] = ii + run;
    }
    run = INFINITY;                   /* backward envelope, and sigma */
    for (i = GN - 1; i >= 0; --i) {
        double ii = (double)i * step, V, tw, g;
        run = dmin(run, tm_target[i] + ii);
        V = dmin(tm_tmp[i], -ii + run);
        tw = tm_dir[i][0] * w[0] + tm_dir[i][1] * w[1];
        g = tw + sqrt(dmax(tw * tw - ww + V * V, 0.0));
        tm_sigma[i] = dmax(g / tm_speed[i], 1e-3);
    }
    gradient(tm_sigma, GN, h, tm_slope);
    tm_t[0] = 0.0;
    for (i = 1; i < GN; ++i) tm_t[i] = tm_t[i - 1] + h * 0.5 * (1.0 / tm_sigma[i] + 1.0 / tm_sigma[i - 1]);
}

static void timing_init(void) {
    int i;
    double spmax = 0.0, accmax = 0.0, zero[2] = {0.0, 0.0};
    for (i = 0; i < GN; ++i) {
        double sp = hypot(g_F[i][2], g_F[i][3]);
        tm_tmp[i] = sp;
        tm_speed[i] = dmax(sp, 1e-6);
        tm_dir[i][0] = g_F[i][2] / tm_speed[i];
        tm_dir[i][1] = g_F[i][3] / tm_speed[i];
        if (g_tau[i] <= fmpc_tf && sp > spmax) spmax = sp;
    }
    gradient(tm_tmp, GN, fmpc_grid_h, tm_target);
    for (i = 0; i < GN; ++i)
        if (g_tau[i] <= fmpc_tf && fabs(tm_target[i]) > accmax) accmax = fabs(tm_target[i]);
    tm_vcap = dmax(fmpc_v_max * (1.0 - fmpc_margin), spmax);
    tm_accel = dmax(fmpc_share * fmpc_a_max, accmax);
    timing_update(zero);
}

static double timing_rate(double tau) { return interp_grid(tau, tm_sigma); }
static double timing_slope(double tau) { return interp_grid(tau, tm_slope); }
static double timing_advance(double tau, double dt) {
    return interp(interp_grid(tau, tm_t) + dt, tm_t, g_tau, GN);
}

/* ===================================================================== model */
/* f of (8.35) with the wind d */
static void dyn(const double x[3], const double u[2], const double d[2], double f[3]) {
    f[0] = u[0] * cos(x[2]) + d[0];
    f[1] = u[0] * sin(x[2]) + d[1];
    f[2] = fmpc_g * tan(u[1]) / u[0];
}

static void jac(const double x[3], const double u[2], double fx[3][3], double fu[3][2]) {
    double c = cos(x[2]), s = sin(x[2]), va = u[0], phi = u[1], cp = cos(phi);
    memset(fx, 0, 9 * sizeof(double));
    fx[0][2] = -va * s;
    fx[1][2] = va * c;
    fu[0][0] = c; fu[0][1] = 0.0;
    fu[1][0] = s; fu[1][1] = 0.0;
    fu[2][0] = -fmpc_g * tan(phi) / (va * va);
    fu[2][1] = fmpc_g / (va * (cp * cp));
}

/* A = fx (I + a J), B = fx (a Ju) + fu (one RK4 stage of the chain rule) */
static void chain(double fx[3][3], double fu[3][2], double a, double Jx[3][3], double Ju[3][2],
                  double Ox[3][3], double Ou[3][2]) {
    int i, j, m;
    for (i = 0; i < 3; ++i) {
        for (j = 0; j < 3; ++j) {
            double s = 0.0;
            for (m = 0; m < 3; ++m) s += fx[i][m] * ((m == j ? 1.0 : 0.0) + a * Jx[m][j]);
            Ox[i][j] = s;
        }
        for (j = 0; j < 2; ++j) {
            double s = 0.0;
            for (m = 0; m < 3; ++m) s += fx[i][m] * (a * Ju[m][j]);
            Ou[i][j] = s + fu[i][j];
        }
    }
}

/* the RK4 Jacobians of f^d (flatmpc.control.mpc.discretize.discrete_jacobians) */
static void rk4_jacobians(const double x[3], const double u[2], const double d[2], double h,
                          double A[3][3], double B[3][2]) {
    double k1[3], k2[3], k3[3], x2[3], x3[3], x4[3];
    double j1x[3][3], j1u[3][2], fx[3][3], fu[3][2];
    double j2x[3][3], j2u[3][2], j3x[3][3], j3u[3][2], j4x[3][3], j4u[3][2];
    int i, j;
    dyn(x, u, d, k1);
    jac(x, u, j1x, j1u);
    for (i = 0; i < 3; ++i) x2[i] = x[i] + 0.5 * h * k1[i];
    jac(x2, u, fx, fu);
    dyn(x2, u, d, k2);
    chain(fx, fu, 0.5 * h, j1x, j1u, j2x, j2u);
    for (i = 0; i < 3; ++i) x3[i] = x[i] + 0.5 * h * k2[i];
    jac(x3, u, fx, fu);
    dyn(x3, u, d, k3);
    chain(fx, fu, 0.5 * h, j2x, j2u, j3x, j3u);
    for (i = 0; i < 3; ++i) x4[i] = x[i] + h * k3[i];
    jac(x4, u, fx, fu);
    chain(fx, fu, h, j3x, j3u, j4x, j4u);
    for (i = 0; i < 3; ++i) {
        for (j = 0; j < 3; ++j)
            A[i][j] = (i == j ? 1.0 : 0.0) + (h / 6.0) * (j1x[i][j] + 2.0 * j2x[i][j] + 2.0 * j3x[i][j] + j4x[i][j]);
        for (j = 0; j < 2; ++j)
            B[i][j] = (h / 6.0) * (j1u[i][j] + 2.0 * j2u[i][j] + 2.0 * j3u[i][j] + j4u[i][j]);
    }
}

/* f^d of one stage in closed form, the input ramped from u to u1 (RK4; closed_form_step) */
static void step_model(const double x[3], const double u[2], const double u1[2], double dt,
                       const double d[2], double out[3]) {
    double va = u[0], psi = x[2], r = fmpc_g * tan(u[1]) / va;
    double vm = 0.5 * (va + u1[0]), rm = fmpc_g * tan(0.5 * (u[1] + u1[1])) / vm;
    double v1 = u1[0], r1 = fmpc_g * tan(u1[1]) / v1;
    double p2 = psi + 0.5 * dt * r, p3 = psi + 0.5 * dt * rm, p4 = psi + dt * rm, k = dt / 6.0;
    out[0] = x[0] + k * (va * cos(psi) + 2.0 * vm * (cos(p2) + cos(p3)) + v1 * cos(p4));
    out[1] = x[1] + k * (va * sin(psi) + 2.0 * vm * (sin(p2) + sin(p3)) + v1 * sin(p4));
    out[2] = psi + k * (r + 4.0 * rm + r1);
    out[0] += dt * d[0];
    out[1] += dt * d[1];
}

/* ===================================================================== DARE */
/* X = W^-1 Y for 3x3 W (Gaussian elimination with partial pivoting) */
static void solve3(double W[3][3], double Y[3][3], double X[3][3]) {
    double M[3][6];
    int i, j, c, p;
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j) { M[i][j] = W[i][j]; M[i][j + 3] = Y[i][j]; }
    for (c = 0; c < 3; ++c) {
        p = c;
        for (i = c + 1; i < 3; ++i) if (fabs(M[i][c]) > fabs(M[p][c])) p = i;
        if (p != c) for (j = 0; j < 6; ++j) { double t = M[c][j]; M[c][j] = M[p][j]; M[p][j] = t; }
        for (i = c + 1; i < 3; ++i) {
            double f = M[i][c] / M[c][c];
            for (j = c; j < 6; ++j) M[i][j] -= f * M[c][j];
        }
    }
    for (j = 0; j < 3; ++j)
        for (i = 2; i >= 0; --i) {
            double s = M[i][j + 3];
            for (c = i + 1; c < 3; ++c) s -= M[i][c] * X[c][j];
            X[i][j] = s / M[i][i];
        }
}

static void mm3(double A[3][3], double B[3][3], double C[3][3]) {
    int i, j, m;
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j) {
            double s = 0.0;
            for (m = 0; m < 3; ++m) s += A[i][m] * B[m][j];
            C[i][j] = s;
        }
}

/* the stabilising DARE solution by the doubling algorithm (flatmpc.control.mpc.discretize.dare_batch);
 * returns 0, or -1 without convergence */
static int dare(double A[3][3], double B[3][2], double Q[3][3], double X[3][3]) {
    double Ak[3][3], Gk[3][3], Hk[3][3], W[3][3], WA[3][3], WG[3][3], At[3][3], T[3][3], T2[3][3];
    int i, j, it;
    memcpy(Ak, A, sizeof Ak);
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j) {
            Gk[i][j] = B[i][0] * B[j][0] / fmpc_R[0] + B[i][1] * B[j][1] / fmpc_R[1];
            Hk[i][j] = Q[i][j];
        }
    for (it = 0; it < 100; ++it) {
        double dH = 0.0, Hmax = 0.0;
        mm3(Gk, Hk, W);
        for (i = 0; i < 3; ++i) W[i][i] += 1.0;
        solve3(W, Ak, WA);
        solve3(W, Gk, WG);
        for (i = 0; i < 3; ++i) for (j = 0; j < 3; ++j) At[i][j] = Ak[j][i];
        mm3(At, Hk, T);
        mm3(T, WA, T2);                  /* Ak' Hk W^-1 Ak */
        for (i = 0; i < 3; ++i)
            for (j = 0; j < 3; ++j) {
                double hn = Hk[i][j] + T2[i][j];
                if (fabs(hn - Hk[i][j]) > dH) dH = fabs(hn - Hk[i][j]);
                if (fabs(hn) > Hmax) Hmax = fabs(hn);
                Hk[i][j] = hn;
            }
        mm3(Ak, WG, T);
        mm3(T, At, T2);
        for (i = 0; i < 3; ++i) for (j = 0; j < 3; ++j) Gk[i][j] += T2[i][j];
        mm3(Ak, WA, T);
        memcpy(Ak, T, sizeof Ak);
        if (dH / dmax(1.0, Hmax) < 1e-12) {
            for (i = 0; i < 3; ++i)
                for (j = 0; j < 3; ++j) X[i][j] = 0.5 * (Hk[i][j] + Hk[j][i]);
            return 0;
        }
    }
    return -1;
}

/* ===================================================================== tables */
#define NL FMPC_NLIN
typedef struct {
    double x[NL][3], u[NL][2], A[NL][3][3], B[NL][3][2];
    double P[NL][3][3];
    int P_ok[NL];
} table_t;
static table_t tabs[FMPC_NTAB];
static double tl_flags[NL][6];     /* nominal flags at the points */
static double tl_branch[NL];
static double tl_feat[NL][NF];
static double tab_wind[2];         /* the wind the tables were built for */
static int rebuilds;

/* the Voronoi feature space (8.16): positions, the heading on the unit circle, inputs */
static void features(const double x[3], const double u[2], double f[NF]) {
    f[0] = fmpc_feat_scale[0] * x[0];
    f[1] = fmpc_feat_scale[1] * x[1];
    f[2] = fmpc_feat_scale[2] * cos(x[2]);
    f[3] = fmpc_feat_scale[2] * sin(x[2]);
    f[4] = fmpc_feat_scale[3] * u[0];
    f[5] = fmpc_feat_scale[4] * u[1];
}

static void tables_build(const double w[2], int retimed) {
    int j, b;
    tab_wind[0] = w[0];
    tab_wind[1] = w[1];
    for (j = 0; j < NL; ++j) {
        double t = fmpc_lin_times[j], zd[2] = {tl_flags[j][2], tl_flags[j][3]};
        double zdd[2] = {tl_flags[j][4], tl_flags[j][5]}, x[3], u[2];
        if (retimed) {
            double sg = timing_rate(t), sl = timing_slope(t);
            zdd[0] = zdd[0] * sg * sg + zd[0] * sg * sl;
            zdd[1] = zdd[1] * sg * sg + zd[1] * sg * sl;
            zd[0] *= sg;
            zd[1] *= sg;
        }
        flat_maps(tl_flags[j][0], tl_flags[j][1], zd[0] - w[0], zd[1] - w[1], zdd[0], zdd[1],
                  tl_branch[j], x, u);
        for (b = 0; b < FMPC_NTAB; ++b) {
            table_t *T = &tabs[b];
            memcpy(T->x[j], x, sizeof x);
            memcpy(T->u[j], u, sizeof u);
            rk4_jacobians(x, u, w, fmpc_tab_dt[b], T->A[j], T->B[j]);
            T->P_ok[j] = 0;
        }
        features(x, u, tl_feat[j]);
    }
}

static void tables_init(void) {
    int j;
    double zero[2] = {0.0, 0.0};
    for (j = 0; j < NL; ++j) {
        double t = fmpc_lin_times[j], v[2], raw, ref;
        spline_eval(0, t, v); tl_flags[j][0] = v[0]; tl_flags[j][1] = v[1];
        spline_eval(1, t, v); tl_flags[j][2] = v[0]; tl_flags[j][3] = v[1];
        spline_eval(2, t, v); tl_flags[j][4] = v[0]; tl_flags[j][5] = v[1];
        raw = atan2(tl_flags[j][3], tl_flags[j][2]);
        ref = interp_grid(dmin(dmax(t, fmpc_t0), fmpc_tf), g_psi);
        tl_branch[j] = raw + TWO_PI * round_even((ref - raw) / TWO_PI);
    }
    tables_build(zero, 0);
}

/* the Voronoi cell (8.16) of (x, u): the nearest point in the feature space */
static int select_cell(const double x[3], const double u[2]) {
    double f[NF], best = INFINITY;
    int j, jb = 0, i;
    features(x, u, f);
    for (j = 0; j < NL; ++j) {
        double d2 = 0.0;
        for (i = 0; i < NF; ++i) { double e = tl_feat[j][i] - f[i]; d2 += e * e; }
        if (d2 < best) { best = d2; jb = j; }
    }
    return jb;
}

/* ===================================================================== estimator */
static struct {
    double y[6], yl[6];
    int have_y, have_yl, started, n, have_p;
    double p[2], est[2], cur[2];
} we;

static void estimator_reset(const double y0[6]) {
    memcpy(we.y, y0, sizeof we.y);
    we.have_y = 1;
    we.have_yl = 0;
    we.est[0] = we.est[1] = 0.0;
    we.cur[0] = we.cur[1] = 0.0;
    we.started = 0;
    we.n = 0;
    we.have_p = isfinite(y0[0]) && isfinite(y0[1]);
    we.p[0] = y0[0];
    we.p[1] = y0[1];
}

static void estimator_observe(const double *yl, double vx, double vy, double dt) {
    double om, ka, kb, px, py, ex, ey;
    if (!we.have_p) { we.p[0] = yl[0]; we.p[1] = yl[1]; we.have_p = 1; return; }
    om = dt / fmpc_gust_tau;
    ka = dmin(1.0, 1.4 * om);
    kb = om * om / dt;
    px = we.p[0] + dt * (we.cur[0] + vx);
    py = we.p[1] + dt * (we.cur[1] + vy);
    ex = yl[0] - px;
    ey = yl[1] - py;
    we.p[0] = px + ka * ex;
    we.p[1] = py + ka * ey;
    we.cur[0] = we.cur[0] + kb * ex;
    we.cur[1] = we.cur[1] + kb * ey;
}

static void estimator_update(const double y[6], double dt) {
    const double *yp;
    double psi, va, vx, vy, rx, ry, a;
    if (!we.have_y || dt < 1e-6) {
        memcpy(we.y, y, sizeof we.y);
        we.have_y = 1;
        we.have_yl = 0;
        return;
    }
    yp = we.have_yl ? we.yl : we.y;
    psi = 0.5 * (y[2] + yp[2]);
    va = 0.5 * (y[4] + yp[4]);
    vx = va * cos(psi);
    vy = va * sin(psi);
    rx = (y[0] - yp[0]) / dt - vx;
    ry = (y[1] - yp[1]) / dt - vy;
    memcpy(we.yl, y, sizeof we.yl);
    we.have_yl = 1;
    if (!(isfinite(rx) && isfinite(ry))) return;
    if (fmpc_gust_tau > 0.0) estimator_observe(y, vx, vy, dt);
    if (!we.started) {
        we.est[0] = we.cur[0] = rx;
        we.est[1] = we.cur[1] = ry;
        we.p[0] = y[0];
        we.p[1] = y[1];
        we.have_p = 1;
        we.started = 1;
        we.n = 1;
        return;
    }
    a = dmin(1.0, dt / fmpc_wind_tau);
    if (we.n) {
        we.n += 1;
        if (1.0 / we.n > a) a = 1.0 / we.n; else we.n = 0;
    }
    we.est[0] = we.est[0] + a * (rx - we.est[0]);
    we.est[1] = we.est[1] + a * (ry - we.est[1]);
    if (!(fmpc_gust_tau > 0.0)) { we.cur[0] = we.est[0]; we.cur[1] = we.est[1]; }
}

/* ===================================================================== clock */
#define CN FMPC_CP_N
static double cp_t[CN], cp_zx[CN], cp_zy[CN], cp_dt;
static struct { double tau, tau_c, distance; } ck;

static void jet(double t, double J[3][2]) {
    spline_eval(0, t, J[0]);
    spline_eval(1, t, J[1]);
    spline_eval(2, t, J[2]);
}

static double cp_finish(double t, double px, double py) {
    double z[2];
    spline_eval(0, t, z);
    ck.distance = hypot(z[0] - px, z[1] - py);
    return t;
}

/* safeguarded Newton on g = (z - p).z' in [a, b] (flatmpc.control.closest_point.ClosestPoint._refine) */
static double cp_refine(double t, double a, double b, double px, double py) {
    int it, a_tried = 0, b_tried = 0;
    for (it = 0; it < fmpc_cp_max_iter; ++it) {
        double J[3][2], ex, ey, g, h, tn;
        jet(t, J);
        ex = J[0][0] - px;
        ey = J[0][1] - py;
        g = ex * J[1][0] + ey * J[1][1];
        h = J[1][0] * J[1][0] + J[1][1] * J[1][1] + ex * J[2][0] + ey * J[2][1];
        if ((g > 0.0 && t <= a) || (g < 0.0 && t >= b)) { ck.distance = hypot(ex, ey); return t; }
        if (h > 0.0 && fabs(g) <= fmpc_cp_tol * h) {
            ck.distance = hypot(ex, ey);
            return dmin(dmax(t - g / h, a), b);
        }
        if (g > 0.0) { b = t; b_tried = 1; }
        else if (g < 0.0) { a = t; a_tried = 1; }
        else { ck.distance = hypot(ex, ey); return t; }
        tn = h > 0.0 ? t - g / h : NAN;
        if (!(a < tn && tn < b)) {
            if (g > 0.0 && !a_tried) tn = a;
            else if (g < 0.0 && !b_tried) tn = b;
            else tn = 0.5 * (a + b);
        }
        if (fabs(tn - t) <= fmpc_cp_tol) { ck.distance = hypot(ex, ey); return tn; }
        t = tn;
    }
    return cp_finish(t, px, py);
}

static double cp_search(double px, double py, double lo, double hi, int earliest) {
    int i0, i1, i, ib;
    double best = INFINITY, ti, a, b, t;
    if (!(isfinite(px) && isfinite(py))) { ck.distance = NAN; return lo; }
    i0 = (int)((lo - fmpc_t0) / cp_dt);
    if (i0 > CN - 1) i0 = CN - 1;
    i1 = (int)ceil((hi - fmpc_t0) / cp_dt - 1e-12);
    if (i1 > CN - 1) i1 = CN - 1;
    ib = i0;
    for (i = i0; i <= i1; ++i) {
        double dx = cp_zx[i] - px, dy = cp_zy[i] - py, d2 = dx * dx + dy * dy;
        if (d2 < best) { best = d2; ib = i; }
    }
    if (earliest) {            /* a near-tie goes to the earliest pass (a closed mission) */
        double dm = sqrt(best), lim = dm + dmax(1.0, 0.25 * dm);
        lim *= lim;
        for (i = i0; i <= i1; ++i) {
            double dx = cp_zx[i] - px, dy = cp_zy[i] - py;
            if (dx * dx + dy * dy <= lim) break;
        }
        ib = i;
        while (ib < i1) {
            double dx0 = cp_zx[ib] - px, dy0 = cp_zy[ib] - py;
            double dx1 = cp_zx[ib + 1] - px, dy1 = cp_zy[ib + 1] - py;
            if (!(dx1 * dx1 + dy1 * dy1 < dx0 * dx0 + dy0 * dy0)) break;
            ++ib;
        }
    }
    ti = cp_t[ib];
    a = dmax(ib > 0 ? cp_t[ib - 1] : ti, lo);
    b = dmin(ib < CN - 1 ? cp_t[ib + 1] : ti, hi);
    t = dmin(dmax(ti, lo), hi);
    if (b <= a) return cp_finish(t, px, py);
    return cp_refine(t, a, b, px, py);
}

static void clock_init(void) {
    int i;
    double step = (fmpc_tf - fmpc_t0) / (CN - 1);
    for (i = 0; i < CN; ++i) {
        double z[2];
        cp_t[i] = i == CN - 1 ? fmpc_tf : (double)i * step + fmpc_t0;
        spline_eval(0, cp_t[i], z);
        cp_zx[i] = z[0];
        cp_zy[i] = z[1];
    }
    cp_dt = step;
}

static double clock_reset(double t0, const double y0[6]) {
    if (fmpc_clock_retimed) {
        ck.tau = cp_search(y0[0], y0[1], fmpc_t0, fmpc_tf, 1);
        ck.tau_c = ck.tau;
    } else {
        ck.tau = t0;
        ck.tau_c = NAN;
        ck.distance = NAN;
    }
    return ck.tau;
}

static double clamp_tau(double tau) { return dmin(dmax(tau, fmpc_t0), fmpc_tf); }

static double clock_advance(const double y[6], double dt, double alpha) {
    if (!(dt > 0.0)) return ck.tau;
    if (!fmpc_clock_retimed) {
        ck.tau = timing_advance(ck.tau, dt);
        return ck.tau;
    } else {
        double prev = ck.tau, thr = fmpc_retime_threshold;
        double rate = thr > 0.0 ? alpha * timing_rate(prev) : alpha;   /* (8.34) */
        double pred = dmin(prev + rate * fmpc_Te, fmpc_tf), lo;
        if (thr > 0.0) {
            double z[2], d;
            spline_eval(0, pred, z);
            d = hypot(y[0] - z[0], y[1] - z[1]);
            if (!(d > thr)) { ck.tau = pred; ck.tau_c = NAN; ck.distance = d; return pred; }
        }
        lo = clamp_tau(prev);
        ck.tau = cp_search(y[0], y[1], lo, dmin(lo + fmpc_cp_window, fmpc_tf), 0);
        ck.tau_c = ck.tau;
        return ck.tau;
    }
}

/* the state shown to the QP: moved toward the path when farther than the capture distance */
static void clock_shown(const double y[6], double x[3]) {
    double d = ck.distance;
    x[0] = y[0]; x[1] = y[1]; x[2] = y[2];
    if (fmpc_clock_retimed && d > fmpc_capture_distance) {
        double cap = dmin(dmax(fmpc_capture_gain * pow(d, 2.0 / 3.0), fmpc_capture_distance),
                          fmpc_capture_max);
        double z[2], k = 1.0 - cap / d;
        spline_eval(0, ck.tau, z);
        x[0] -= k * (x[0] - z[0]);
        x[1] -= k * (x[1] - z[1]);
    }
}

/* ===================================================================== qp */
static double q_l[FMPC_NCON], q_u[FMPC_NCON], q_q[FMPC_NVAR], q_Px[FMPC_NPX], q_Ax[FMPC_NAX];
static double m_A[N][3][3], m_B[N][3][2], m_P[3][3], m_Q[3][3], m_c[N][3];
static double m_B2[N][3];          /* alpha's column (speed-linear): dt f(x^j, u^j, w)      */
static double plan_u[N][2], plan_alpha[N];
static int have_plan, since, cell = -1, cell_key = -1, fail_next = 0;
static long failures;

static void qp_reset(void) {
    have_plan = 0;
    since = 0;
    cell = -1;
    cell_key = -1;
    fmpc_qp_reset();
}

/* the stage weight of cell j (flatmpc.control.mpc.Models.stage_weights): diag(Q), or with
 * Q_frame = "path" the position block R' diag(Q[0], Q[1]) R in the frame of the cell's
 * reference ground track, v_a (cos psi, sin psi) + w at the tables' wind */
static void stage_weight(int j, double Qs[3][3]) {
    const table_t *T = &tabs[0];
    int i, c;
    for (i = 0; i < 3; ++i)
        for (c = 0; c < 3; ++c) Qs[i][c] = i == c ? fmpc_Q[i] : 0.0;
    if (fmpc_path_frame) {
        double va = T->u[j][0], psi = T->x[j][2];
        double g0 = va * cos(psi) + tab_wind[0], g1 = va * sin(psi) + tab_wind[1];
        double nrm = sqrt(g0 * g0 + g1 * g1), t0 = g0 / nrm, t1 = g1 / nrm;
        double qa = fmpc_Q[0], qc = fmpc_Q[1];
        Qs[0][0] = qa * (t0 * t0) + qc * (t1 * t1);
        Qs[1][1] = qa * (t1 * t1) + qc * (t0 * t0);
        Qs[0][1] = Qs[1][0] = (qa - qc) * t0 * t1;
    }
}

/* the stages' models of a cell, their weight and the terminal weight; returns whether the
 * models changed (*P_changed: whether a weight did) */
static int select_models(const double x[3], const double up[2], int *P_changed) {
    int j = select_cell(x, up), k, i;
    double Qs[3][3];
    *P_changed = 0;
    if (cell >= 0 && cell_key == rebuilds && cell == j) return 0;
    cell = j;
    cell_key = rebuilds;
    for (k = 0; k < N; ++k) {
        const table_t *T = &tabs[fmpc_stage_tab[k]];
        memcpy(m_A[k], T->A[j], sizeof m_A[k]);
        memcpy(m_B[k], T->B[j], sizeof m_B[k]);
    }
    if (FMPC_ALPHA) {   /* B2 = dt f(x^j, u^j, w) at the cell's point and the tables' wind
                           (the Taylor form of (8.29), flatmpc.control.mpc.varsampling.alpha_linearization) */
        double f[3];
        dyn(tabs[0].x[j], tabs[0].u[j], tab_wind, f);
        for (k = 0; k < N; ++k)
            for (i = 0; i < 3; ++i) m_B2[k][i] = f[i] * fmpc_stage_h[k];
    }
    stage_weight(j, Qs);
    if (fmpc_path_frame && memcmp(Qs, m_Q, sizeof m_Q) != 0) {
        memcpy(m_Q, Qs, sizeof m_Q);
        *P_changed = 1;
    }
    if (fmpc_riccati) {
        table_t *T = &tabs[fmpc_last_tab];
        if (!T->P_ok[j]) {
            if (dare(T->A[j], T->B[j], Qs, T->P[j]) != 0)
                memcpy(T->P[j], m_P, sizeof m_P);   /* keep the previous weight */
            T->P_ok[j] = 1;
        }
        if (memcmp(T->P[j], m_P, sizeof m_P) != 0) {
            memcpy(m_P, T->P[j], sizeof m_P);
            *P_changed = 1;
        }
    }
    return 1;
}

/* ===================================================================== controller */
static struct {
    int ready;
    double u_prev[2], t_prev;
    double alpha;          /* the speed factor of the last step (1 unless speed-linear) */
    fmpc_info info;
} st;
static double xr[N + 1][3], ur[N + 1][2], wmod[N][2];

static double to_plan(double phi) { return fmpc_turn_k == 1.0 ? phi : atan(fmpc_turn_k * tan(phi)); }
static double to_command(double p) { return fmpc_turn_k == 1.0 ? p : atan(tan(p) / fmpc_turn_k); }

int fmpc_init(void) {
    int i;
    spline_init();
    sampler_init();
    timing_init();
    tables_init();
    clock_init();
    rebuilds = 0;
    for (i = 0; i < 9; ++i) m_P[i / 3][i % 3] = fmpc_P0[i];
    for (i = 0; i < 9; ++i) m_Q[i / 3][i % 3] = i % 4 == 0 ? fmpc_Q[i / 3] : 0.0;
    /* the QP's data as set up: the steps overwrite the model, terminal and vector
     * entries in place */
    memcpy(q_Px, fmpc_Px0, sizeof q_Px);
    memcpy(q_Ax, fmpc_Ax0, sizeof q_Ax);
    memcpy(q_l, fmpc_l0, sizeof q_l);
    memcpy(q_u, fmpc_u0, sizeof q_u);
    memcpy(q_q, fmpc_q0, sizeof q_q);
    if (fmpc_qp_init(q_Px, q_Ax, q_q, q_l, q_u) != 0) return -1;
    st.ready = 1;
    st.info.status = FMPC_NOT_INITIALISED;
    return 0;
}

const char *fmpc_mode(void) { return FMPC_MODE; }

void fmpc_test_fail_solves(int n) { fail_next = n > 0 ? n : 0; }

const fmpc_info *fmpc_last_info(void) { return &st.info; }

int fmpc_reset(double t0, const double y0[6], const double u0[2]) {
    int i;
    if (!st.ready) fmpc_init();
    for (i = 0; i < 2; ++i) st.u_prev[i] = clampd(u0[i], fmpc_lim_u_min[i], fmpc_lim_u_max[i]);
    estimator_reset(y0);
    qp_reset();
    failures = 0;
    clock_reset(t0, y0);
    st.t_prev = t0;
    st.alpha = 1.0;
    memset(&st.info, 0, sizeof st.info);
    st.info.alpha = 1.0;
    st.info.tau = ck.tau;
    st.info.tau_c = ck.tau_c;
    st.info.cell = -1;
    st.info.status = FMPC_OK;
    return 0;
}

static int moved(const double a[2], const double b[2], double tol) {
    return fabs(a[0] - b[0]) > tol || fabs(a[1] - b[1]) > tol;
}

/* the state fmpc_lead ahead of x (the turn's delay plus the drift's lag behind a side gust):
   the measured airspeed and bank held, turning at
   k g tan(phi) / v_a, in the current wind wc (MPCController._lead) */
static void lead(double x[3], const double y[6], const double wc[2]) {
    double d = fmpc_lead, va = y[4], psi = x[2];
    double r = fmpc_turn_k * fmpc_g * tan(y[5]) / va;
    if (fabs(r * d) > 1e-9) {
        double p1 = psi + r * d;
        x[0] += va / r * (sin(p1) - sin(psi));
        x[1] -= va / r * (cos(p1) - cos(psi));
        x[2] = p1;
    } else {
        x[0] += va * d * cos(psi);
        x[1] += va * d * sin(psi);
    }
    x[0] += d * wc[0];
    x[1] += d * wc[1];
}

int fmpc_step(double t, const double y[6], double u[2]) {
    double dt, w[2], gust[2], wm[2], up[NQ], tau, tau_plan, t_tau, x[3], dx0[3], lo0[NQ],
        hi0[NQ], upc[NQ], alpha = 1.0;
    int i, k, changed, P_changed, status, qp_st, iters;
    const double *s;
    const int r_dyn = fmpc_r_dyn, r_box = fmpc_r_box, r_rate = fmpc_r_rate;
    if (!st.ready) return FMPC_NOT_INITIALISED;
    for (i = 0; i < 6; ++i)
        if (!isfinite(y[i])) {
            u[0] = st.u_prev[0];
            u[1] = st.u_prev[1];
            st.info.status = FMPC_BAD_MEASUREMENT;
            return FMPC_BAD_MEASUREMENT;
        }
    /* 1. wind: the mean drives the reference and the models, the gust the prediction */
    dt = t - st.t_prev;
    st.t_prev = t;
    estimator_update(y, dt);
    w[0] = we.est[0]; w[1] = we.est[1];
    if (fmpc_wind_model) { gust[0] = we.cur[0] - w[0]; gust[1] = we.cur[1] - w[1]; }
    else { gust[0] = gust[1] = 0.0; }
    wm[0] = fmpc_wind_model ? w[0] : 0.0;
    wm[1] = fmpc_wind_model ? w[1] : 0.0;
    if (moved(w, tm_wind, fmpc_wind_tol)) {
        timing_update(w);
        tables_build(w, 1);
        ++rebuilds;
    }
    up[0] = st.u_prev[0];
    up[1] = to_plan(st.u_prev[1]);
    if (NQ > 2) up[NQ - 1] = st.alpha;
    /* 2. clock and the state shown to the QP */
    tau = clock_advance(y, dt, st.alpha);
    clock_shown(y, x);
    tau_plan = tau;
    if (fmpc_lead > 0.0) {   /* plan from the state as far ahead as the vehicle answers */
        double wc[2];
        wc[0] = w[0] + gust[0];
        wc[1] = w[1] + gust[1];
        lead(x, y, wc);
        tau_plan = tau + fmpc_lead * timing_rate(tau);   /* the exported modes' lead_alpha is 1 */
    }
    /* 3. the reference of the stages, at the wind-feasible rate */
    t_tau = interp_grid(tau_plan, tm_t);
    for (k = 0; k <= N; ++k) {
        double tk = k == 0 ? tau_plan : interp(t_tau + fmpc_offsets[k], tm_t, g_tau, GN);
        sample(tk, timing_rate(tk), timing_slope(tk), w, xr[k], ur[k]);
    }
    for (k = 0; k < N; ++k) {
        if (fmpc_use_gust_decay && (gust[0] != 0.0 || gust[1] != 0.0)) {
            wmod[k][0] = fmpc_gust_decay[k] * gust[0] + wm[0];
            wmod[k][1] = fmpc_gust_decay[k] * gust[1] + wm[1];
        } else {
            wmod[k][0] = wm[0];
            wmod[k][1] = wm[1];
        }
    }
    /* 4. the cell's models and terminal weight, the residuals along the reference */
    changed = select_models(x, up, &P_changed);
    for (k = 0; k < N; ++k) {
        double nx_[3];
        step_model(xr[k], ur[k], ur[k + 1], fmpc_stage_h[k], wmod[k], nx_);
        for (i = 0; i < 3; ++i) m_c[k][i] = nx_[i] - xr[k + 1][i];
    }
    /* 5. the QP's vectors (and matrices when the model changed) */
    if (changed) {
        int a;
        for (k = 0; k < N - 1; ++k)
            for (a = 0; a < 9; ++a) q_Ax[fmpc_posA[k * 9 + a]] = -m_A[k + 1][a / 3][a % 3];
        for (k = 0; k < N; ++k)
            for (a = 0; a < 3 * NQ; ++a) {
                int r = a / NQ, c = a % NQ;
                q_Ax[fmpc_posB[k * 3 * NQ + a]] = c < 2 ? -m_B[k][r][c] : -m_B2[k][r];
            }
    }
    if (P_changed) {
        for (i = 0; i < 6; ++i)
            q_Px[fmpc_pterm_pos[i]] = (2.0 * fmpc_scale) * m_P[fmpc_pterm_iu[i]][fmpc_pterm_ju[i]];
        if (fmpc_path_frame)
            for (k = 0; k < N - 1; ++k)
                for (i = 0; i < FMPC_NQS; ++i)
                    q_Px[fmpc_qstage_pos[k * FMPC_NQS + i]] =
                        (2.0 * fmpc_scale) * m_Q[fmpc_qstage_i[i]][fmpc_qstage_j[i]];
    }
    for (i = 0; i < 3; ++i) dx0[i] = x[i] - xr[0][i];
    if (!(-PI < dx0[2] && dx0[2] <= PI)) dx0[2] = wrap_pi(dx0[2]);
    for (k = 0; k < N; ++k)
        for (i = 0; i < 3; ++i) {
            double v = m_c[k][i];
            if (k == 0) v += m_A[0][i][0] * dx0[0] + m_A[0][i][1] * dx0[1] + m_A[0][i][2] * dx0[2];
            q_l[r_dyn + 3 * k + i] = q_u[r_dyn + 3 * k + i] = v;
        }
    for (k = 0; k < N; ++k)
        for (i = 0; i < NQ; ++i) {          /* alpha's reference is 1 */
            double ref = i < 2 ? ur[k][i] : 1.0;
            q_l[r_box + NQ * k + i] = fmpc_u_min[i] - ref;
            q_u[r_box + NQ * k + i] = fmpc_u_max[i] - ref;
        }
    for (i = 0; i < NQ; ++i) {
        double ref = i < 2 ? ur[0][i] : 1.0;
        upc[i] = dmin(dmax(up[i], fmpc_u_min[i]), fmpc_u_max[i]);
        lo0[i] = dmax(fmpc_u_min[i], upc[i] - fmpc_du_first[i]);
        hi0[i] = dmin(fmpc_u_max[i], upc[i] + fmpc_du_first[i]);
        q_l[r_box + i] = lo0[i] - ref;
        q_u[r_box + i] = hi0[i] - ref;
    }
    for (k = 0; k < N - 1; ++k)
        for (i = 0; i < 2; ++i) {
            double dur = ur[k + 1][i] - ur[k][i];
            q_l[r_rate + 2 * k + i] = -fmpc_du_stage[2 * k + i] - dur;
            q_u[r_rate + 2 * k + i] = fmpc_du_stage[2 * k + i] - dur;
        }
    for (i = 0; i < 2; ++i) {
        double first = ur[0][i] - upc[i];
        if (N > 1) first -= (ur[1][i] - ur[0][i]) / fmpc_sps0;
        q_q[N * 3 + i] = fmpc_s1[i] * first;
    }
    /* 6. solve, or the fallback */
    qp_st = fmpc_qp_solve(q_Px, q_Ax, P_changed, changed, q_q, q_l, q_u, &s, &iters);
    status = -1;
    if (fail_next > 0) {
        --fail_next;
        qp_st = -1;
    }
    if (qp_st >= 0) {
        for (k = 0; k < N; ++k) {
            for (i = 0; i < 2; ++i) plan_u[k][i] = ur[k][i] + s[NQ * k + i];
            plan_alpha[k] = NQ > 2 ? 1.0 + s[NQ * k + NQ - 1] : 1.0;
        }
        for (i = 0; i < 2; ++i) plan_u[0][i] = dmin(dmax(plan_u[0][i], lo0[i]), hi0[i]);
        if (NQ > 2) plan_alpha[0] = dmin(dmax(plan_alpha[0], lo0[NQ - 1]), hi0[NQ - 1]);
        alpha = plan_alpha[0];
        have_plan = 1;
        since = 0;
        status = qp_st;
        u[0] = plan_u[0][0];
        u[1] = plan_u[0][1];
    }
    if (status < 0) {          /* the last plan shifted by the steps since, or the reference */
        int s_idx = 0;
        ++failures;
        ++since;
        while (s_idx < N && fmpc_stage_ends[s_idx] <= since + 1e-9) ++s_idx;
        if (have_plan && s_idx < N) {
            u[0] = plan_u[s_idx][0];
            u[1] = plan_u[s_idx][1];
            alpha = plan_alpha[s_idx];
            status = FMPC_FALLBACK_SHIFT;
        } else {
            u[0] = ur[0][0];
            u[1] = ur[0][1];
            alpha = 1.0;
            status = FMPC_FALLBACK_REF;
        }
        for (i = 0; i < 2; ++i) u[i] = dmin(dmax(dmin(dmax(u[i], fmpc_u_min[i]), fmpc_u_max[i]), lo0[i]), hi0[i]);
        if (NQ > 2)
            alpha = dmin(dmax(dmin(dmax(alpha, fmpc_u_min[NQ - 1]), fmpc_u_max[NQ - 1]),
                              lo0[NQ - 1]), hi0[NQ - 1]);
        fmpc_qp_forget();
    }
    /* 7. the QP's bank to the command, within the real limits */
    if (fmpc_turn_k != 1.0) {
        double stp = fmpc_bank_rate * fmpc_Te, prev = st.u_prev[1];
        double phi = to_command(u[1]);
        phi = dmax(dmax(phi, prev - stp), -fmpc_bank);
        u[1] = dmin(dmin(phi, prev + stp), fmpc_bank);
    }
    st.u_prev[0] = u[0];
    st.u_prev[1] = u[1];
    st.alpha = alpha;
    st.info.alpha = alpha;
    st.info.tau = tau;
    st.info.tau_c = ck.tau_c;
    st.info.path_distance = ck.distance;
    st.info.wind[0] = w[0];
    st.info.wind[1] = w[1];
    for (i = 0; i < 3; ++i) st.info.x_ref[i] = xr[0][i];
    for (i = 0; i < 2; ++i) st.info.u_ref[i] = ur[0][i];
    st.info.cell = cell;
    st.info.status = status;
    st.info.iterations = iters;
    st.info.rebuilds = rebuilds;
    st.info.failures = failures;
    return status;
}
