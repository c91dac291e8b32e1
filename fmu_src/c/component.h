/* Component FMUs of the controlled arm: reference, controller, model and the closed loop.
 *
 * One set of model hooks for every non-plant FMU built by rvm1.component_build. What a
 * component holds is fixed at build time by the generated fmu_variables.h (sizes and
 * CMP_* switches) and component_config.h (tables):
 *   CMP_REFERENCE   the scenario's joint reference, a table sampled on the grid t_k = k h
 *   CMP_CONTROLLER  a controller of control.h (-1: none; 0 LTI, 1 PID/PD + G, 2 computed
 *                   torque); CMP_G_FROM_MODEL: the closed loop's G input from the
 *                   controller's model set instead of the arm's
 *   CMP_PLANT       the arm (model.c), the plant FMU's equations
 *   CMP_DYNAMICS    G(q) and inverse dynamics of a parameter set (the "model" FMU)
 * Sample-and-hold at the sample period CMP_STEP: the outputs at t_k are those of sample
 * k; a doStep over h = m CMP_STEP takes m samples, each with its torque held.
 */
#ifndef RVM1_COMPONENT_H
#define RVM1_COMPONENT_H

#include <stddef.h>

#include "control.h"
#include "model.h"

/* Everything an instance owns; plain data (an FMU state is a copy). The controller's
 * pointers are set afresh before each use, so a copied state never points elsewhere. */
typedef struct {
    long k;                          /* samples taken since the start */
    ModelData plant;                 /* CMP_PLANT: state and parameters of the arm */
    double pv[CMP_PLANT_N];          /* values in the plant table's layout (parameters, tau) */
    Rvm1Controller ctrl;             /* CMP_CONTROLLER: gains, state of PID/PD */
    Rvm1Params model;                /* the controller's or the model FMU's parameter set */
    double A[CMP_LTI_NX * CMP_LTI_NX + 1], B[CMP_LTI_NX * CMP_LTI_NV + 1];
    double C[CMP_LTI_NY * CMP_LTI_NX + 1], D[CMP_LTI_NY * CMP_LTI_NV + 1];
    double x[CMP_LTI_NX + 1], work[CMP_LTI_NX + 1];
} ComponentData;

RVM1_INTERNAL int component_setup(ComponentData *d, const double *values, char *msg, size_t len);
RVM1_INTERNAL int component_outputs(const ComponentData *d, double *values, char *msg, size_t len);
/* The closed loop's qdd, computed only when read (the table's RVM1_LAZY, fmu_core.h). */
RVM1_INTERNAL int component_lazy_outputs(const ComponentData *d, double *values, char *msg, size_t len);
/* One communication step h [s] from the host's time t [s]: whole samples only, and the
 * sample counter must be the one of t (a restored FMU state carries both). */
RVM1_INTERNAL int component_step(ComponentData *d, const double *values, double t, double h, char *msg,
                                 size_t len);

#endif
