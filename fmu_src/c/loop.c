/* The sampled loop's step and divergence rule (see loop.h). */
#include "loop.h"

#include <math.h>
#include <stdio.h>

int rvm1_loop_sample(Rvm1Controller *c, const Rvm1LoopPlant *plant, const double *ref_row,
                     double t, double h, int last, double *y, double *tau, int *plant_rc,
                     char *msg, size_t len)
{
    double u[RVM1_CTRL_NU];
    int i;
    if ((*plant_rc = plant->read(plant->ctx, y, msg, len)) != 0) return RVM1_LOOP_READ_FAILED;
    for (i = 0; i < RVM1_NJ; i++) {
        u[RVM1_IN_Q_REF + i] = ref_row[i];
        u[RVM1_IN_QD_REF + i] = ref_row[RVM1_NJ + i];
        u[RVM1_IN_Q + i] = y[plant->q_col + i];
        u[RVM1_IN_QD + i] = y[plant->qd_col + i];
        u[RVM1_IN_QDD_REF + i] = ref_row[2 * RVM1_NJ + i];
        u[RVM1_IN_G + i] = plant->g_col >= 0 ? y[plant->g_col + i] : 0.0;
    }
    if (rvm1_ctrl_output(c, u, tau) != 0) {
        snprintf(msg, len, "controller kind %d has no C form", (int)c->kind);
        return RVM1_LOOP_BAD_CONTROLLER;
    }
    if (last) return RVM1_LOOP_OK;
    if ((*plant_rc = plant->step(plant->ctx, tau, t, h, msg, len)) != 0) return RVM1_LOOP_STEP_FAILED;
    rvm1_ctrl_update(c, u);
    return RVM1_LOOP_OK;
}

int rvm1_loop_divergence(const double *ref, const double *Y, const double *TAU, int n_out, int q_col,
                         int qd_col, long lo, long hi, double limit, long stop[2], double *err)
{
    long k;
    int j;
    for (k = lo; k < hi; k++)
        for (j = 0; j < RVM1_NJ; j++) {
            double e = fabs(ref[k * RVM1_REF_COLS + j] - Y[k * n_out + q_col + j]);
            if (!(e <= limit) || !isfinite(TAU[k * RVM1_NJ + j]) || !isfinite(Y[k * n_out + qd_col + j])) {
                stop[0] = k;
                stop[1] = j;
                *err = e;
                return 1;
            }
        }
    return 0;
}
