/*
 * The controller's QP on OSQP's generated solver (embedded mode 2: vector and matrix
 * updates), set up in Python exactly as the Python controller sets it up (osqp/).
 */
#include "flatmpc_qp.h"
#include "flatmpc_controller.h"
#include "flatmpc_data.h"

#include <math.h>
#include <string.h>

#include "osqp.h"
#include "fmpc_workspace.h"

static OSQPFloat zx[FMPC_NVAR], zy[FMPC_NCON];
static OSQPFloat rho0;             /* OSQP's step size as generated (its adaptive rho moves it) */

int fmpc_qp_init(const double *Px, const double *Ax, const double *q, const double *l,
                 const double *u) {
    (void)Px; (void)Ax; (void)q; (void)l; (void)u;   /* the generated workspace holds them */
    rho0 = fmpc_solver.settings->rho;
    return 0;
}

void fmpc_qp_forget(void) {
    memset(zx, 0, sizeof zx);
    memset(zy, 0, sizeof zy);
    osqp_warm_start(&fmpc_solver, zx, zy);
}

void fmpc_qp_reset(void) {
    fmpc_qp_forget();
    /* a flight after a reset solves as the first one did, whatever rho the last reached */
    if (fmpc_solver.settings->rho != rho0) osqp_update_rho(&fmpc_solver, rho0);
}

int fmpc_qp_solve(const double *Px, const double *Ax, int P_changed, int A_changed,
                  const double *q, const double *l, const double *u, const double **w,
                  int *iterations) {
    int st, i;
    osqp_update_data_vec(&fmpc_solver, q, l, u);
    if (P_changed || A_changed)
        osqp_update_data_mat(&fmpc_solver, P_changed ? Px : OSQP_NULL, OSQP_NULL, FMPC_NPX,
                             A_changed ? Ax : OSQP_NULL, OSQP_NULL, FMPC_NAX);
    osqp_solve(&fmpc_solver);
    st = (int)fmpc_solver.info->status_val;
    *iterations = (int)fmpc_solver.info->iter;
    *w = fmpc_solver.solution->x + FMPC_N * FMPC_NX;
    if (st != OSQP_SOLVED && st != OSQP_SOLVED_INACCURATE && st != OSQP_MAX_ITER_REACHED)
        return -1;
    for (i = 0; i < FMPC_NVAR; ++i)
        if (!isfinite(fmpc_solver.solution->x[i])) return -1;
    return st == OSQP_SOLVED ? FMPC_OK : st == OSQP_MAX_ITER_REACHED ? FMPC_MAX_ITER
                                                                    : FMPC_INACCURATE;
}

long fmpc_qp_memory(void) { return 0; }

const char *fmpc_qp_solver(void) { return "osqp"; }
