/*
 * The controller's QP behind one interface, the same problem for either solver
 * (flatmpc.control.mpc.qp.LinearMPC): min 1/2 z'Pz + q'z s.t. l <= Az <= u, in OSQP's form,
 * P's upper triangle and A in CSC with the structure generated in flatmpc_data.c.
 *
 *   flatmpc_qp_daqp.c  DAQP on the QP condensed to its inputs
 *                      (flatmpc.control.mpc.condensed.CondensedQP)
 *   flatmpc_qp_osqp.c  OSQP's generated solver (embedded mode 2)
 *
 * The project is generated with one of the two (manifest.json, "qp_solver").
 */
#ifndef FLATMPC_QP_H
#define FLATMPC_QP_H

/* Sets the solver up on the data as generated; 0, or -1 if it cannot be set up. */
int fmpc_qp_init(const double *Px, const double *Ax, const double *q, const double *l,
                 const double *u);

/* The start of a flight: the next solve starts as the first one did. */
void fmpc_qp_reset(void);

/* After a failed solve: its warm start is not trusted (the next solve starts cold). */
void fmpc_qp_forget(void);

/* Solves with the current data (P_changed / A_changed: the matrices' values changed since
 * the last call). Returns FMPC_OK, FMPC_INACCURATE or FMPC_MAX_ITER with *w the solution's
 * inputs, the QP's variables after the predicted states (z[FMPC_N * FMPC_NX:]), or -1 with
 * no usable solution; *iterations the solver's count. */
int fmpc_qp_solve(const double *Px, const double *Ax, int P_changed, int A_changed,
                  const double *q, const double *l, const double *u, const double **w,
                  int *iterations);

/* Bytes of the solver's static arena taken by its set-up (DAQP; 0 for OSQP, whose
 * generated workspace is static): the same after any number of steps. */
long fmpc_qp_memory(void);

/* The solver's name ("osqp" or "daqp"). */
const char *fmpc_qp_solver(void);

#endif /* FLATMPC_QP_H */
