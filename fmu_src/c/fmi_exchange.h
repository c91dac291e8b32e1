/* The FMI calls of one co-simulation instance, made through the FMU's own function
 * pointers (filled by rvm1.scenarios.fmi_rows from the functions an importer loaded from
 * the FMU's binary). Nothing here knows the rvm1 plant: any FMI 2.0 or 3.0 co-simulation
 * FMU. Part of the native library (rvm1.native), not of the FMUs.
 */
#ifndef RVM1_FMI_EXCHANGE_H
#define RVM1_FMI_EXCHANGE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "loop.h"

typedef int (*Fmi2SetReal)(void *, const unsigned int *, size_t, const double *);
typedef int (*Fmi2GetReal)(void *, const unsigned int *, size_t, double *);
typedef int (*Fmi2DoStep)(void *, double, double, int);
typedef int (*Fmi3SetFloat64)(void *, const uint32_t *, size_t, const double *, size_t);
typedef int (*Fmi3GetFloat64)(void *, const uint32_t *, size_t, double *, size_t);
typedef int (*Fmi3DoStep)(void *, double, double, bool, bool *, bool *, bool *, double *);

/* The FMI 2.0 calls of one instance: set the inputs vr_in, doStep, get the outputs vr_out.
 * status: the FMI status of the last failed call. */
typedef struct {
    void *instance;
    Fmi2SetReal set;
    Fmi2DoStep step;
    Fmi2GetReal get;
    const unsigned int *vr_in;
    size_t n_in;
    const unsigned int *vr_out;
    size_t n_out;
    int status;
} Rvm1Fmi2Exchange;

typedef struct {
    void *instance;
    Fmi3SetFloat64 set;
    Fmi3DoStep step;
    Fmi3GetFloat64 get;
    const uint32_t *vr_in;
    size_t n_in;
    const uint32_t *vr_out;
    size_t n_out;
    int status;
    bool flags[3];             /* eventHandlingNeeded, terminateSimulation, earlyReturn */
    double last_successful_time;
} Rvm1Fmi3Exchange;

/* Which call failed (the codes a loop plant's read and step return). */
enum { RVM1_FMI_SET = 1, RVM1_FMI_DO_STEP = 2, RVM1_FMI_GET = 3 };

#define rvm1_fmi2_plant RVM1_NAME(rvm1_fmi2_plant)
#define rvm1_fmi3_plant RVM1_NAME(rvm1_fmi3_plant)

/* A loop plant (loop.h) stepping the instance of x: read = get of vr_out, step = set of
 * vr_in (the torques) and doStep. */
RVM1_INTERNAL void rvm1_fmi2_plant(Rvm1LoopPlant *plant, Rvm1Fmi2Exchange *x);
RVM1_INTERNAL void rvm1_fmi3_plant(Rvm1LoopPlant *plant, Rvm1Fmi3Exchange *x);

#endif
