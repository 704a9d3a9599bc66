/*
 * The controller's QP condensed to its free variables and solved by DAQP, a dual
 * active-set solver: the C form of flatmpc.control.mpc.condensed.CondensedQP.
 *
 * The QP's first rows (from fmpc_qp_eq0, FMPC_QP_NE of them) are the dynamics,
 * E_x dx + E_w w = e with E_x lower triangular, so dx = T e + S w, T = E_x^-1, S = -T E_w:
 *
 *   min 1/2 w'Hw + f'w,  H = Z'PZ, f = G e + S'q_x + q_w,  Z = [S; I],  G = (S'P_xx + P_xw') T
 *   s.t. l_C - K e <= (C_x S + C_w) w <= u_C - K e,  K = C_x T   (the general rows C)
 *
 * and the rows that bound one free variable alone are DAQP's simple bounds. H, G, K and
 * the condensed rows change with the matrices only (a new Voronoi cell, a new terminal
 * weight); a step forms f and the bounds and solves from the previous working set.
 *
 * No heap: DAQP's set-up takes its workspace from a static arena (fmpc_daqp_heap.h,
 * sized at generation), once, in fmpc_qp_init; nothing is taken after it.
 */
#include "flatmpc_qp.h"
#include "flatmpc_controller.h"
#include "flatmpc_data.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#include "api.h"
#include "utils.h"

#define NV FMPC_NVAR
#define NC FMPC_NCON
#define NE FMPC_QP_NE           /* eliminated variables: the predicted states   */
#define NW (NV - NE)            /* free variables: the inputs (and slacks)      */
#define NG FMPC_QP_NG           /* general rows after the condensation          */
#define NB FMPC_QP_NB           /* rows that are simple bounds                  */
#define NG1 (NG > 0 ? NG : 1)
#define BIG 1e30

/* ----------------------------------------------------------------- the static arena */
static double arena[FMPC_DAQP_ARENA / sizeof(double) + 1];
static size_t arena_used;
static int arena_short;

void *fmpc_daqp_alloc(size_t n);
void *fmpc_daqp_calloc(size_t k, size_t n);
void fmpc_daqp_free(void *p);

void *fmpc_daqp_alloc(size_t n) {
    size_t k = (n + 15u) / 16u * 16u;
    void *p;
    if (arena_used + k > sizeof arena) {
        arena_short = 1;
        return NULL;
    }
    p = (char *)arena + arena_used;
    arena_used += k;
    return p;
}

void *fmpc_daqp_calloc(size_t k, size_t n) {
    void *p = fmpc_daqp_alloc(k * n);
    if (p != NULL) memset(p, 0, k * n);
    return p;
}

void fmpc_daqp_free(void *p) { (void)p; }   /* the arena is the solver's for the program */

/* ----------------------------------------------------------------- the condensation */
static double Pd[NV * NV], Ad[NC * NV];        /* the dense P (full) and A */
static double T[NE * NE], S[NE * NW], K[NG1 * NE], GT[NE * NW];
static double H[NW * NW], Cg[NG1 * NW];
static double f[NW], bu[NW + NG], bl[NW + NG], w[NW], lam[NW + NG];
static int sense0[NW + NG];
/* the nonzero columns [lo, hi) of each row of T, S, G and K (they are block triangular,
 * and K's rows are zero where a general row bounds inputs only) */
static int S_lo[NE], S_hi[NE], K_lo[NG1], K_hi[NG1];
static DAQPWorkspace work;
static DAQPSettings settings;
static DAQPProblem qp;
static DAQPResult res;
static int set_up, new_matrices;

/* the nonzero columns [lo, hi) of each of the r rows of M (c columns, row stride ld) */
static void ranges(const double *M, int r, int c, int ld, int *lo, int *hi) {
    int i, j;
    for (i = 0; i < r; ++i) {
        const double *row = M + i * ld;
        for (j = 0; j < c && row[j] == 0.0; ++j) {}
        lo[i] = j;
        for (j = c; j > lo[i] && row[j - 1] == 0.0; --j) {}
        hi[i] = j;
    }
}

/* out (r rows, stride ldo) += a b over the rows' nonzero ranges of a and b */
static void mul_add(const double *a, int lda, const int *alo, const int *ahi,
                    const double *b, int ldb, const int *blo, const int *bhi,
                    double *out, int ldo, int r) {
    int i, j, l;
    for (i = 0; i < r; ++i) {
        double *o = out + i * ldo;
        for (l = alo[i]; l < ahi[i]; ++l) {
            double v = a[i * lda + l];
            const double *br = b + l * ldb;
            if (v == 0.0) continue;
            for (j = blo[l]; j < bhi[l]; ++j) o[j] += v * br[j];
        }
    }
}

static double dot_range(const double *a, const double *b, int lo, int hi) {
    double v = 0.0;
    int j;
    for (j = lo; j < hi; ++j) v += a[j] * b[j];
    return v;
}

/* the condensed matrices from the dense P and A; the blocks are banded or block
 * triangular (E_x bidiagonal in blocks, T and S lower triangular in blocks, P_xx block
 * diagonal), so each product runs over the rows' nonzero ranges */
static void condense(const double *Px, const double *Ax, int P_changed, int A_changed) {
    static double PS[NE * NW];
    static int E_lo[NE], E_hi[NE], Ew_lo[NE], Ew_hi[NE], T_lo[NE], T_hi[NE], P_lo[NE],
        P_hi[NE], c_lo[1], c_hi[1];
    int i, j, l;
    if (P_changed) {
        for (i = 0; i < FMPC_NPX; ++i) Pd[fmpc_qp_P_lin[i]] = Px[i];   /* upper triangle */
        for (i = 0; i < NV; ++i)
            for (j = 0; j < i; ++j) Pd[i * NV + j] = Pd[j * NV + i];
        ranges(Pd, NE, NE, NV, P_lo, P_hi);
    }
    if (A_changed) {
        const double *E = Ad + fmpc_qp_eq0 * NV;
        for (i = 0; i < FMPC_NAX; ++i) Ad[fmpc_qp_A_lin[i]] = Ax[i];
        ranges(E, NE, NE, NV, E_lo, E_hi);
        ranges(E + NE, NE, NW, NV, Ew_lo, Ew_hi);
        /* T = E_x^-1 by forward substitution, column by column (E_x lower triangular) */
        for (j = 0; j < NE; ++j)
            for (i = 0; i < NE; ++i) {
                double v;
                if (i < j) {
                    T[i * NE + j] = 0.0;
                    continue;
                }
                v = i == j ? 1.0 : 0.0;
                for (l = E_lo[i] > j ? E_lo[i] : j; l < i; ++l) v -= E[i * NV + l] * T[l * NE + j];
                T[i * NE + j] = v / E[i * NV + i];
            }
        ranges(T, NE, NE, NE, T_lo, T_hi);
        /* S = -T E_w */
        memset(S, 0, sizeof S);
        mul_add(T, NE, T_lo, T_hi, E + NE, NV, Ew_lo, Ew_hi, S, NW, NE);
        for (i = 0; i < NE * NW; ++i) S[i] = -S[i];
        ranges(S, NE, NW, NW, S_lo, S_hi);
        /* the general rows: C_g = C_x S + C_w, K = C_x T */
        for (i = 0; i < NG; ++i) {
            const double *c = Ad + fmpc_qp_gen_rows[i] * NV;
            ranges(c, 1, NE, NV, c_lo, c_hi);
            for (j = 0; j < NW; ++j) Cg[i * NW + j] = c[NE + j];
            for (j = 0; j < NE; ++j) K[i * NE + j] = 0.0;
            mul_add(c, NV, c_lo, c_hi, S, NW, S_lo, S_hi, Cg + i * NW, NW, 1);
            mul_add(c, NV, c_lo, c_hi, T, NE, T_lo, T_hi, K + i * NE, NE, 1);
        }
        ranges(K, NG, NE, NE, K_lo, K_hi);
    }
    /* PS = P_xx S + P_xw */
    for (l = 0; l < NE; ++l)
        for (j = 0; j < NW; ++j) PS[l * NW + j] = Pd[l * NV + NE + j];
    mul_add(Pd, NV, P_lo, P_hi, S, NW, S_lo, S_hi, PS, NW, NE);
    /* H = S'PS + P_xw'S + P_ww, symmetric to rounding */
    for (i = 0; i < NW; ++i)
        for (j = 0; j < NW; ++j) H[i * NW + j] = Pd[(NE + i) * NV + NE + j];
    for (l = 0; l < NE; ++l)
        for (i = 0; i < NW; ++i) {
            double sv = S[l * NW + i], pv = Pd[l * NV + NE + i];
            if (sv != 0.0)
                for (j = 0; j < NW; ++j) H[i * NW + j] += sv * PS[l * NW + j];
            if (pv != 0.0)
                for (j = S_lo[l]; j < S_hi[l]; ++j) H[i * NW + j] += pv * S[l * NW + j];
        }
    for (i = 0; i < NW; ++i)
        for (j = 0; j < i; ++j) H[i * NW + j] = H[j * NW + i] = 0.5 * (H[i * NW + j] + H[j * NW + i]);
    /* G' = T' PS (f = G e + ...): row j of G' gathers T's column j */
    memset(GT, 0, sizeof GT);
    for (l = 0; l < NE; ++l)
        for (j = T_lo[l]; j < T_hi[l]; ++j) {
            double tv = T[l * NE + j];
            if (tv == 0.0) continue;
            for (i = 0; i < NW; ++i) GT[j * NW + i] += tv * PS[l * NW + i];
        }
    new_matrices = 1;
}

/* f, the simple bounds and the general rows' bounds of the step */
static void vectors(const double *q, const double *l, const double *u) {
    const double *e = l + fmpc_qp_eq0;
    int i, j, qx = 0;
    for (j = 0; j < NE && !qx; ++j) qx = q[j] != 0.0;
    for (i = 0; i < NW; ++i) f[i] = q[NE + i];
    for (j = 0; j < NE; ++j) {                          /* f += G e */
        const double ej = e[j], *g = GT + j * NW;
        if (ej != 0.0)
            for (i = 0; i < NW; ++i) f[i] += g[i] * ej;
    }
    if (qx)                                             /* f += S'q_x */
        for (j = 0; j < NE; ++j)
            if (q[j] != 0.0)
                for (i = S_lo[j]; i < S_hi[j]; ++i) f[i] += S[j * NW + i] * q[j];
    for (i = 0; i < NG; ++i) {
        double sh = dot_range(K + i * NE, e, K_lo[i], K_hi[i]);
        int r = fmpc_qp_gen_rows[i];
        bl[NW + i] = l[r] - sh > -BIG ? l[r] - sh : -BIG;
        bu[NW + i] = u[r] - sh < BIG ? u[r] - sh : BIG;
    }
    for (i = 0; i < NB; ++i) {
        int r = fmpc_qp_bound_rows[i], v = fmpc_qp_bound_vars[i];
        bl[v] = l[r] > -BIG ? l[r] : -BIG;
        bu[v] = u[r] < BIG ? u[r] : BIG;
    }
}

/* ----------------------------------------------------------------- the interface */
int fmpc_qp_init(const double *Px, const double *Ax, const double *q, const double *l,
                 const double *u) {
    int i, flag;
    if (set_up) return 0;
    for (i = 0; i < NW + NG; ++i) {
        bu[i] = BIG;
        bl[i] = -BIG;
    }
    condense(Px, Ax, 1, 1);
    vectors(q, l, u);
    daqp_default_settings(&settings);
    settings.iter_limit = fmpc_daqp_iter_limit;
    settings.primal_tol = fmpc_daqp_primal_tol;
    settings.dual_tol = fmpc_daqp_dual_tol;
    settings.eq_reduction = DAQP_EQ_REDUCTION_OFF;
    work.settings = &settings;
    qp.n = NW;
    qp.m = NW + NG;
    qp.ms = NW;
    qp.H = H;
    qp.f = f;
    qp.A = Cg;
    qp.bupper = bu;
    qp.blower = bl;
    qp.sense = sense0;
    qp.break_points = NULL;
    qp.nh = 0;
    qp.problem_type = 0;
    flag = setup_daqp(&qp, &work, NULL);
    if (flag < 0 || arena_short) return -1;
    res.x = w;
    res.lam = lam;
    set_up = 1;
    new_matrices = 0;
    return 0;
}

void fmpc_qp_forget(void) {
    /* no constraint active: the next solve starts as a fresh set-up would */
    memset(sense0, 0, sizeof sense0);
    qp.sense = sense0;
    daqp_update_ldp(DAQP_UPDATE_sense, &work, &qp);
}

void fmpc_qp_reset(void) { fmpc_qp_forget(); }

int fmpc_qp_solve(const double *Px, const double *Ax, int P_changed, int A_changed,
                  const double *q, const double *l, const double *u, const double **wout,
                  int *iterations) {
    int i, mask = DAQP_UPDATE_v | DAQP_UPDATE_d;
    *wout = w;
    *iterations = 0;
    if (P_changed || A_changed) condense(Px, Ax, P_changed, A_changed);
    vectors(q, l, u);
    if (new_matrices) {           /* keep the working set through the new matrices */
        qp.sense = work.sense;
        mask |= DAQP_UPDATE_Rinv | DAQP_UPDATE_M | DAQP_UPDATE_sense;
        new_matrices = 0;
    }
    if (daqp_update_ldp(mask, &work, &qp) < 0) {
        fmpc_qp_forget();
        return -1;
    }
    daqp_solve(&res, &work);
    *iterations = res.iter;
    if (res.exitflag <= 0) {
        fmpc_qp_forget();          /* the working set of a failed solve is not trusted */
        return -1;
    }
    for (i = 0; i < NW; ++i)
        if (!isfinite(w[i])) {
            fmpc_qp_forget();
            return -1;
        }
    return FMPC_OK;     /* the predicted states, T e + S w, are not needed by the controller */
}

long fmpc_qp_memory(void) { return (long)arena_used; }

const char *fmpc_qp_solver(void) { return "daqp"; }
