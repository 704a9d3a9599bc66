/*
 * flatmpc exported controller: unit test (CTest). Each check prints a line and the
 * program exits non-zero if any fails.
 */
#include <math.h>
#include <stdio.h>

#include "flatmpc_controller.h"
#include "flatmpc_data.h"
#include "flatmpc_qp.h"

static int failed = 0;

static void check(int ok, const char *what, double value) {
    printf("%s %s (%.6g)\n", ok ? "ok  " : "FAIL", what, value);
    if (!ok) failed = 1;
}

static void plant_step(double x[3], const double u[2], double dt) {
    int s;
    double h = dt / 4.0;
    for (s = 0; s < 4; ++s) {       /* RK4 of (8.35) with the scenario's wind */
        double k[4][3], xt[3];
        int j, i;
        for (j = 0; j < 4; ++j) {
            double a = j == 0 ? 0.0 : j == 3 ? h : 0.5 * h;
            for (i = 0; i < 3; ++i) xt[i] = x[i] + (j == 0 ? 0.0 : a * k[j - 1][i]);
            k[j][0] = u[0] * cos(xt[2]) + fmpc_sim_wind[0];
            k[j][1] = u[0] * sin(xt[2]) + fmpc_sim_wind[1];
            k[j][2] = fmpc_turn_k * fmpc_g * tan(u[1]) / u[0];   /* the gain the controller was made for */
        }
        for (i = 0; i < 3; ++i) x[i] += (h / 6.0) * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
    }
}

/* the plant's response delay: the bank applied is the one commanded fmpc_lead seconds
 * before (the delay of the turn the controller was made for, its lead; none for the
 * 3-DOF plant); the airspeed is applied at once */
#define MAX_DELAY 512
static double dl_u[MAX_DELAY][2];
static int dl_n, dl_i;

static void delay_reset(const double u[2]) {
    int i;
    dl_n = (int)(fmpc_lead / fmpc_Te + 0.5);
    if (dl_n > MAX_DELAY) dl_n = MAX_DELAY;
    for (i = 0; i < dl_n; ++i) { dl_u[i][0] = u[0]; dl_u[i][1] = u[1]; }
    dl_i = 0;
}

/* gives the command u to the plant; ua: the command the plant applies now */
static void delay_push(const double u[2], double ua[2]) {
    ua[0] = u[0];
    if (dl_n == 0) { ua[1] = u[1]; return; }
    ua[1] = dl_u[dl_i][1];
    dl_u[dl_i][0] = u[0]; dl_u[dl_i][1] = u[1];
    dl_i = (dl_i + 1) % dl_n;
}

/* the distance from the vehicle at x to the path: to the reference point at the virtual
 * time (the clock's path_distance; info->x_ref is the reference the QP plans from, which
 * leads it by the lead time of a delayed plant), or to x_ref for the literal tracking */
static double path_error(const double x[3], const fmpc_info *info) {
    if (isfinite(info->path_distance)) return info->path_distance;
    return hypot(x[0] - info->x_ref[0], x[1] - info->x_ref[1]);
}

/* flies `seconds` from (dx, dy) off the start; returns the largest distance to the
 * path over the last `tail` seconds; checks the limits at every step */
static double fly(double seconds, double dx, double dy, double tail, int *limits_ok,
                  double *first_u) {
    double x[3] = {fmpc_sim_start[0] + dx, fmpc_sim_start[1] + dy, fmpc_sim_start[2]};
    double u[2] = {fmpc_sim_start[4], 0.0}, ua[2], prev[2], y[6], worst = 0.0;
    long k, steps = (long)(seconds / fmpc_Te);
    y[0] = x[0]; y[1] = x[1]; y[2] = x[2]; y[3] = fmpc_sim_start[3]; y[4] = u[0]; y[5] = u[1];
    fmpc_reset(fmpc_t0, y, u);
    delay_reset(u);
    ua[0] = u[0]; ua[1] = u[1];
    *limits_ok = 1;
    for (k = 0; k < steps; ++k) {
        const fmpc_info *info;
        int st;
        prev[0] = u[0];
        prev[1] = u[1];
        y[0] = x[0]; y[1] = x[1]; y[2] = x[2]; y[4] = ua[0]; y[5] = ua[1];
        st = fmpc_step(fmpc_t0 + (double)k * fmpc_Te, y, u);
        info = fmpc_last_info();
        if (k == 0 && first_u) { first_u[0] = u[0]; first_u[1] = u[1]; }
        if (st != FMPC_OK && st != FMPC_INACCURATE && st != FMPC_MAX_ITER) *limits_ok = 0;
        if (u[0] < fmpc_v_min - 1e-9 || u[0] > fmpc_v_max + 1e-9) *limits_ok = 0;
        if (fabs(u[1]) > fmpc_bank + 1e-9) *limits_ok = 0;
        if (k > 0 && fabs(u[1] - prev[1]) > fmpc_bank_rate * fmpc_Te * (1.0 + 1e-6) + 1e-12) *limits_ok = 0;
        if (k > 0 && fabs(u[0] - prev[0]) > fmpc_du_first[0] * (1.0 + 1e-6) + 1e-12) *limits_ok = 0;
        if ((double)k * fmpc_Te >= seconds - tail) {
            double d = path_error(x, info);
            if (d > worst) worst = d;
        }
        delay_push(u, ua);
        plant_step(x, ua, fmpc_Te);
    }
    return worst;
}

int main(void) {
    double y[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0}, u[2] = {0.0, 0.0}, u_first[2], u_again[2], d;
    int ok, st;
    long memory;
    check(fmpc_step(0.0, y, u) == FMPC_NOT_INITIALISED, "a step before init is refused", 0.0);
    check(fmpc_init() == 0, "init", 0.0);
    memory = fmpc_qp_memory();
    /* on the reference: follows it within 0.5 m, inside every limit */
    d = fly(20.0, 0.0, 0.0, 15.0, &ok, u_first);
    check(ok, "20 s on the reference: every step solved, inside the box and rate limits", 0.0);
    check(d < 0.5, "20 s on the reference: within 0.5 m of the reference point", d);
    /* a reset starts the same flight again: the same first command, to rounding (the reset
     * restores the solver's first state: OSQP's step size rho, DAQP's empty working set) */
    fly(0.02, 0.0, 0.0, 0.0, &ok, u_again);
    check(fabs(u_again[0] - u_first[0]) <= 1e-12 && fabs(u_again[1] - u_first[1]) <= 1e-12,
          "reset repeats the first command (to 1e-12)", u_again[1] - u_first[1]);
    /* a non-finite measurement holds the last command */
    y[0] = fmpc_sim_start[0]; y[1] = fmpc_sim_start[1]; y[2] = NAN; y[3] = 0.0;
    y[4] = fmpc_sim_start[4]; y[5] = 0.0;
    u[0] = u_again[0]; u[1] = u_again[1];
    st = fmpc_step(fmpc_t0 + 0.02, y, u);
    check(st == FMPC_BAD_MEASUREMENT && fmpc_last_info()->status == FMPC_BAD_MEASUREMENT,
          "a NaN heading is a bad measurement", (double)st);
    /* failed solves: the last plan, shifted, within the limits; then the flight goes on */
    {
        double x[3] = {fmpc_sim_start[0], fmpc_sim_start[1], fmpc_sim_start[2]};
        double uu[2] = {fmpc_sim_start[4], 0.0}, ua[2], prev[2], worst = 0.0;
        int k, shifted = 0, refs = 0, lim_ok = 1, after_ok = 1;
        y[0] = x[0]; y[1] = x[1]; y[2] = x[2]; y[3] = fmpc_sim_start[3]; y[4] = uu[0]; y[5] = 0.0;
        fmpc_reset(fmpc_t0, y, uu);
        delay_reset(uu);
        ua[0] = uu[0]; ua[1] = uu[1];
        for (k = 0; k < 2000; ++k) {
            prev[0] = uu[0];
            prev[1] = uu[1];
            if (k == 500) fmpc_test_fail_solves(5);
            if (k == 1000) fmpc_test_fail_solves(fmpc_stage_ends[FMPC_N - 1] > 0 ? (int)fmpc_stage_ends[FMPC_N - 1] + 2 : 1);
            y[0] = x[0]; y[1] = x[1]; y[2] = x[2]; y[4] = ua[0]; y[5] = ua[1];
            st = fmpc_step(fmpc_t0 + k * fmpc_Te, y, uu);
            if (st == FMPC_FALLBACK_SHIFT) ++shifted;
            if (st == FMPC_FALLBACK_REF) ++refs;
            if (k > 0 && fabs(uu[1] - prev[1]) > fmpc_bank_rate * fmpc_Te * (1.0 + 1e-6) + 1e-12) lim_ok = 0;
            if (k >= 500 && k < 505 && st != FMPC_FALLBACK_SHIFT) after_ok = 0;
            if (k >= 505 && k < 1000 && st == FMPC_FALLBACK_SHIFT) after_ok = 0;
            if (k < 1000) {
                d = path_error(x, fmpc_last_info());
                if (d > worst) worst = d;
            }
            delay_push(uu, ua);
            plant_step(x, ua, fmpc_Te);
        }
        check(shifted > 5 && after_ok, "5 failed solves fly the last plan, shifted; solved again after", (double)shifted);
        check(refs >= 1, "past the end of the last plan: the reference input", (double)refs);
        check(lim_ok, "the fallback's commands are within the rate limit", 0.0);
        check(worst < 0.5, "5 failed solves: within 0.5 m of the reference point", worst);
        check(fmpc_last_info()->failures >= 5, "the failures are counted", (double)fmpc_last_info()->failures);
    }
    /* 15 m to the side of the start: back within 1 m within 40 s */
    d = fly(40.0, 0.0, 15.0, 5.0, &ok, NULL);
    check(ok, "15 m off: every step solved, inside the limits", 0.0);
    check(d < 1.0, "15 m off: within 1 m after 35 s", d);
    /* the solver took its memory at init and nothing after, failures and resets included */
    check(fmpc_qp_memory() == memory, "no memory taken after init", (double)fmpc_qp_memory());
    return failed;
}
