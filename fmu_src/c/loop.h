/* The sampled loop (docs/scenario.md, the sampled loop): one implementation of a
 * communication step, used by the fast loop of `rvm1 run` / `rvm1 sweep` (native_api.c,
 * the plant stepped through its FMU's own FMI functions) and by the closed-loop FMU
 * (component.c, the plant linked in). A run in Python (rvm1.scenarios.loop) takes the
 * same steps in the same order for controllers that have no C form.
 *
 * Sample k at t_k: read the plant outputs y_k (q, qd and, where the controller reads it,
 * G at t_k), build the controller input u_k (control.h layout) from them and the
 * reference row k, tau_k = output(u_k); unless k is the last sample, step the plant over
 * [t_k, t_k + h] with tau_k held and update the controller state with u_k. A torque that
 * is not finite is the plant's to refuse (the rvm1 plant does: its step fails and leaves
 * the state as it was); the divergence rule then names it.
 */
#ifndef RVM1_LOOP_H
#define RVM1_LOOP_H

#include <stddef.h>

#include "control.h"

#define rvm1_loop_sample RVM1_NAME(rvm1_loop_sample)
#define rvm1_loop_divergence RVM1_NAME(rvm1_loop_divergence)

/* Columns of a reference row: q_ref, qd_ref, qdd_ref. */
#define RVM1_REF_COLS (3 * RVM1_NJ)

/* What rvm1_loop_sample returns. */
enum {
    RVM1_LOOP_OK = 0,
    RVM1_LOOP_READ_FAILED = 1,   /* the plant's read failed: msg; nothing else done */
    RVM1_LOOP_STEP_FAILED = 2,   /* the plant's step failed: msg; the controller not updated */
    RVM1_LOOP_BAD_CONTROLLER = 3 /* the controller's kind is unknown: msg */
};

/* A plant as the loop sees it. read writes the plant's outputs at the current time into
 * y (q at y[q_col..], qd at y[qd_col..], G at y[g_col..] unless g_col < 0); step holds
 * tau over [t, t + h]. Both return 0 on success, else a nonzero code of their own (kept
 * in *plant_rc by rvm1_loop_sample) with a message in msg. */
typedef struct {
    void *ctx;
    int (*read)(void *ctx, double *y, char *msg, size_t len);
    int (*step)(void *ctx, const double *tau, double t, double h, char *msg, size_t len);
    int q_col, qd_col, g_col;
} Rvm1LoopPlant;

/* One closed loop's state between calls of rvm1_loop_run (native_api.c; caller-allocated;
 * the controller's arrays and the plant's context stay caller-owned). Here, not in
 * native_api.c, because the page's loop (web_api.c) gives it another plant. */
typedef struct {
    Rvm1LoopPlant plant;
    Rvm1Controller ctrl;
} Rvm1Loop;

/* One sample: y (the plant's output row) and tau (RVM1_NJ) are written; ref_row has
 * RVM1_REF_COLS entries; last: record only, no step. */
RVM1_INTERNAL int rvm1_loop_sample(Rvm1Controller *c, const Rvm1LoopPlant *plant, const double *ref_row,
                                   double t, double h, int last, double *y, double *tau, int *plant_rc,
                                   char *msg, size_t len);

/* The divergence rule (rvm1.scenarios.loop._divergence): the first (sample, joint) in
 * samples [lo, hi) whose |q_ref - q| is not <= limit, or whose tau or qd is not finite.
 * ref: rows of RVM1_REF_COLS; Y: rows of n_out with q, qd at q_col, qd_col; TAU: rows of
 * RVM1_NJ. Returns 1 with stop = (sample, joint) and the error in *err, else 0. */
RVM1_INTERNAL int rvm1_loop_divergence(const double *ref, const double *Y, const double *TAU, int n_out,
                                       int q_col, int qd_col, long lo, long hi, double limit,
                                       long stop[2], double *err);

#endif
