/*
 * flatmpc exported controller: benchmark. Flies the generated scenario's reference with
 * the 3-DOF coordinated-turn model (8.35) in C (its turn rate times the turn-rate gain
 * the controller was generated with; RK4, 4 substeps per period, inputs
 * saturated at the plant, the scenario's steady wind), from the start on the reference,
 * and prints the wall time of fmpc_step: median and p99 over the flight.
 *
 *   flatmpc_bench [REPEATS]     (default 3 flights; the statistics pool every step)
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "flatmpc_controller.h"
#include "flatmpc_data.h"

#define MAX_STEPS 200000

static double times_us[3 * MAX_STEPS];

static void plant_f(const double x[3], const double u[2], double f[3]) {
    f[0] = u[0] * cos(x[2]) + fmpc_sim_wind[0];
    f[1] = u[0] * sin(x[2]) + fmpc_sim_wind[1];
    f[2] = fmpc_turn_k * fmpc_g * tan(u[1]) / u[0];     /* the turn-rate gain of the generated plant */
}

static void plant_step(double x[3], const double u[2], double dt) {
    int s, i;
    double h = dt / 4.0;
    for (s = 0; s < 4; ++s) {
        double k1[3], k2[3], k3[3], k4[3], xt[3];
        plant_f(x, u, k1);
        for (i = 0; i < 3; ++i) xt[i] = x[i] + 0.5 * h * k1[i];
        plant_f(xt, u, k2);
        for (i = 0; i < 3; ++i) xt[i] = x[i] + 0.5 * h * k2[i];
        plant_f(xt, u, k3);
        for (i = 0; i < 3; ++i) xt[i] = x[i] + h * k3[i];
        plant_f(xt, u, k4);
        for (i = 0; i < 3; ++i) x[i] += (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}

static int cmp(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double now_us(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e6 + (double)ts.tv_nsec * 1e-3;
}

int main(int argc, char **argv) {
    int repeats = argc > 1 ? atoi(argv[1]) : 3, r, n = 0, fails = 0;
    double dist_max = 0.0, dist_sq = 0.0;
    long steps_flown = 0;
    if (repeats < 1 || repeats > 3) repeats = 3;
    fmpc_init();
    for (r = 0; r < repeats; ++r) {
        double x[3] = {fmpc_sim_start[0], fmpc_sim_start[1], fmpc_sim_start[2]};
        double u[2] = {fmpc_sim_start[4], 0.0}, y[6], t = fmpc_t0;
        long k, steps = (long)ceil((fmpc_sim_t_end - fmpc_t0) / fmpc_Te);
        if (steps > MAX_STEPS) steps = MAX_STEPS;
        y[0] = x[0]; y[1] = x[1]; y[2] = x[2]; y[3] = fmpc_sim_start[3]; y[4] = u[0]; y[5] = u[1];
        fmpc_reset(t, y, u);
        for (k = 0; k < steps; ++k) {
            double t0, t1;
            const fmpc_info *info;
            int st;
            t = fmpc_t0 + (double)k * fmpc_Te;
            y[0] = x[0]; y[1] = x[1]; y[2] = x[2]; y[4] = u[0]; y[5] = u[1];
            t0 = now_us();
            st = fmpc_step(t, y, u);
            t1 = now_us();
            times_us[n++] = t1 - t0;
            if (st == FMPC_FALLBACK_SHIFT || st == FMPC_FALLBACK_REF) ++fails;
            info = fmpc_last_info();
            if (r == 0 && isfinite(info->path_distance)) {
                if (info->path_distance > dist_max) dist_max = info->path_distance;
                dist_sq += info->path_distance * info->path_distance;
                ++steps_flown;
            }
            u[0] = fmin(fmax(u[0], fmpc_v_min), fmpc_v_max);
            u[1] = fmin(fmax(u[1], -fmpc_bank), fmpc_bank);
            plant_step(x, u, fmpc_Te);
            if (info->tau >= fmpc_tf) break;
        }
    }
    qsort(times_us, (size_t)n, sizeof(double), cmp);
    printf("flatmpc %s controller, %d steps of the 3-DOF flight in C, %d failed solves\n",
           fmpc_mode(), n, fails);
    if (steps_flown > 0)
        printf("distance to the reference point: rms %.4f m, max %.4f m\n",
               sqrt(dist_sq / (double)steps_flown), dist_max);
    printf("median %.2f us\n", times_us[n / 2]);
    printf("p99 %.2f us\n", times_us[(int)(0.99 * (n - 1))]);
    printf("max %.2f us\n", times_us[n - 1]);
    return 0;
}
