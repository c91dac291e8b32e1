/* Plain C importer of the native RV-M1 FMU (FMI 2.0 co-simulation), no Python involved.
 *
 *   fmi2_host BINARY GUID run T_END H TAU1..TAU5   simulate, print the final q and qd
 *   fmi2_host BINARY GUID loop T_END H             the same without inputs (a closed-loop
 *                                                  FMU of rvm1 export: tau is its output)
 *   fmi2_host BINARY GUID cycles N                 N instantiate/initialize/step/free cycles,
 *                                                  print the resident set size before and after
 *   fmi2_host BINARY GUID faults VR_MASS           exercise refused calls, print each status
 *                                                  (VR_MASS: value reference of a link mass)
 *
 * Log messages go to stderr as "LOG <status> <category>: <message>". Exit status 0 when
 * every FMI call returned what the mode expects, 1 otherwise, 2 on usage errors.
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"
#include "host_logger.h"

typedef struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2TerminateTYPE *terminate;
    fmi2ResetTYPE *reset;
    fmi2GetRealTYPE *get_real;
    fmi2SetRealTYPE *set_real;
    fmi2DoStepTYPE *do_step;
    fmi2GetFMUstateTYPE *get_state;
    fmi2SetFMUstateTYPE *set_state;
    fmi2FreeFMUstateTYPE *free_state;
    fmi2SerializedFMUstateSizeTYPE *state_size;
    fmi2SerializeFMUstateTYPE *serialize;
    fmi2DeSerializeFMUstateTYPE *deserialize;
} Api;


static int load(void *lib, const char *name, void **slot)
{
    *slot = dlsym(lib, name);
    if (*slot == NULL) fprintf(stderr, "missing symbol %s\n", name);
    return *slot != NULL;
}

#define LOAD(field, sym) ok &= load(lib, sym, (void **)&api->field)

static int load_api(void *lib, Api *api)
{
    int ok = 1;
    LOAD(instantiate, "fmi2Instantiate");
    LOAD(free_instance, "fmi2FreeInstance");
    LOAD(setup, "fmi2SetupExperiment");
    LOAD(enter_init, "fmi2EnterInitializationMode");
    LOAD(exit_init, "fmi2ExitInitializationMode");
    LOAD(terminate, "fmi2Terminate");
    LOAD(reset, "fmi2Reset");
    LOAD(get_real, "fmi2GetReal");
    LOAD(set_real, "fmi2SetReal");
    LOAD(do_step, "fmi2DoStep");
    LOAD(get_state, "fmi2GetFMUstate");
    LOAD(set_state, "fmi2SetFMUstate");
    LOAD(free_state, "fmi2FreeFMUstate");
    LOAD(state_size, "fmi2SerializedFMUstateSize");
    LOAD(serialize, "fmi2SerializeFMUstate");
    LOAD(deserialize, "fmi2DeSerializeFMUstate");
    return ok;
}

/* Value references of the table (tests/test_fmu_native.py checks them against
 * rvm1.fmu_interface): tau[1..5] = 0..4, q[1..5] = 5..9, qd[1..5] = 10..14. */
static const fmi2ValueReference VR_TAU[5] = {0, 1, 2, 3, 4};
static const fmi2ValueReference VR_STATE[10] = {5, 6, 7, 8, 9, 10, 11, 12, 13, 14};

static fmi2Component start(const Api *api, const char *guid)
{
    fmi2Component c = api->instantiate("plant", fmi2CoSimulation, guid, "", &CALLBACKS, fmi2False, fmi2False);
    if (c == NULL) return NULL;
    if (api->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK || api->enter_init(c) != fmi2OK
        || api->exit_init(c) != fmi2OK) {
        api->free_instance(c);
        return NULL;
    }
    return c;
}

static int run(const Api *api, const char *guid, double t_end, double h, const double tau[5])
{
    double x[10], t = 0.0;
    long k, n = (long)floor(t_end / h + 0.5);
    fmi2Component c = start(api, guid);
    if (c == NULL) return 1;
    for (k = 0; k < n; k++) {
        t = k * h;
        if ((tau != NULL && api->set_real(c, VR_TAU, 5, tau) != fmi2OK)
            || api->do_step(c, t, h, fmi2True) != fmi2OK
            || api->get_real(c, VR_STATE, 10, x) != fmi2OK) {
            fprintf(stderr, "step %ld failed\n", k);
            api->free_instance(c);
            return 1;
        }
    }
    printf("t %.17g\n", n * h);
    for (k = 0; k < 10; k++) printf("%s %.17g\n", k < 5 ? "q" : "qd", x[k]);
    api->terminate(c);
    api->free_instance(c);
    return 0;
}

static long rss_kb(void)
{
    long pages = 0, resident = 0;
    FILE *f = fopen("/proc/self/statm", "r");
    if (f == NULL) return -1;
    if (fscanf(f, "%ld %ld", &pages, &resident) != 2) resident = -1;
    fclose(f);
    return resident < 0 ? -1 : resident * (sysconf(_SC_PAGESIZE) / 1024);
}

static int cycles(const Api *api, const char *guid, long n)
{
    const double tau[5] = {0.1, -0.2, 0.3, 0.0, 0.05};
    double x[10];
    long i, k, before = 0;
    for (i = 0; i < n; i++) {
        fmi2Component c = start(api, guid);
        fmi2FMUstate s = NULL;
        if (c == NULL) return 1;
        for (k = 0; k < 10; k++)
            if (api->set_real(c, VR_TAU, 5, tau) != fmi2OK || api->do_step(c, k * 1e-4, 1e-4, fmi2True) != fmi2OK)
                return 1;
        if (api->get_state(c, &s) != fmi2OK || api->free_state(c, &s) != fmi2OK
            || api->get_real(c, VR_STATE, 10, x) != fmi2OK)
            return 1;
        api->terminate(c);
        api->free_instance(c);
        if (i == 9 || (n < 10 && i == 0)) before = rss_kb();
    }
    printf("rss_kb_after_10 %ld\nrss_kb_after_%ld %ld\n", before, n, rss_kb());
    return 0;
}

static int expect(const char *what, fmi2Status got, fmi2Status want)
{
    printf("%s %d\n", what, (int)got);
    if (got != want) fprintf(stderr, "%s: expected status %d, got %d\n", what, (int)want, (int)got);
    return got == want;
}

/* Refused and recovering calls; every buffer the FMU hands out is released. */
static int faults(const Api *api, const char *guid, fmi2ValueReference vr_mass5)
{
    const double nan_tau[5] = {0.0, NAN, 0.0, 0.0, 0.0}, huge_tau[5] = {1e300, 1e300, 1e300, 1e300, 1e300};
    const double zero[5] = {0}, bad_mass = -1.0;
    const fmi2ValueReference vr_bad = 100000u;
    double x[10], y[10];
    fmi2FMUstate s = NULL, s2 = NULL;
    fmi2Byte *bytes;
    size_t size = 0;
    int ok = 1;
    fmi2Component c = api->instantiate("plant", fmi2CoSimulation, "{not-the-guid}", "", &CALLBACKS, fmi2False,
                                       fmi2False);
    ok &= expect("instantiate_wrong_guid_is_null", c == NULL ? fmi2OK : fmi2Error, fmi2OK);
    c = api->instantiate("plant", fmi2CoSimulation, guid, "", &CALLBACKS, fmi2False, fmi2False);
    if (c == NULL) return 0;
    ok &= expect("do_step_before_init", api->do_step(c, 0.0, 1e-4, fmi2True), fmi2Error);
    ok &= expect("get_before_init", api->get_real(c, VR_STATE, 10, x), fmi2Error);
    ok &= expect("set_unknown_vr", api->set_real(c, &vr_bad, 1, zero), fmi2Error);
    ok &= expect("set_output", api->set_real(c, VR_STATE, 1, zero), fmi2Error);
    ok &= expect("enter_init", api->enter_init(c), fmi2OK);
    ok &= expect("set_bad_mass", api->set_real(c, &vr_mass5, 1, &bad_mass), fmi2OK);
    ok &= expect("exit_init_bad_mass", api->exit_init(c), fmi2Error);
    ok &= expect("reset", api->reset(c), fmi2OK);
    ok &= expect("setup_after_reset", api->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), fmi2OK);
    ok &= expect("enter_init_after_reset", api->enter_init(c), fmi2OK);
    ok &= expect("exit_init", api->exit_init(c), fmi2OK);
    ok &= expect("set_parameter_after_init", api->set_real(c, &vr_mass5, 1, &bad_mass), fmi2Error);
    ok &= expect("zero_step", api->do_step(c, 0.0, 0.0, fmi2True), fmi2Error);
    ok &= expect("negative_step", api->do_step(c, 0.0, -1e-4, fmi2True), fmi2Error);
    ok &= expect("wrong_time", api->do_step(c, 1.0, 1e-4, fmi2True), fmi2Error);
    ok &= expect("set_nan_tau", api->set_real(c, VR_TAU, 5, nan_tau), fmi2OK);
    ok &= expect("step_nan_tau", api->do_step(c, 0.0, 1e-4, fmi2True), fmi2Error);
    ok &= expect("set_zero_tau", api->set_real(c, VR_TAU, 5, zero), fmi2OK);
    ok &= expect("step", api->do_step(c, 0.0, 1e-4, fmi2True), fmi2OK);
    ok &= expect("get_state", api->get_state(c, &s), fmi2OK);
    ok &= expect("get_real", api->get_real(c, VR_STATE, 10, x), fmi2OK);
    ok &= expect("state_size", api->state_size(c, s, &size), fmi2OK);
    bytes = (fmi2Byte *)malloc(size);
    ok &= expect("serialize", api->serialize(c, s, bytes, size), fmi2OK);
    ok &= expect("deserialize_short", api->deserialize(c, bytes, size - 1, &s2), fmi2Error);
    ok &= expect("set_huge_tau", api->set_real(c, VR_TAU, 5, huge_tau), fmi2OK);
    ok &= expect("step_diverges", api->do_step(c, 1e-4, 1e-4, fmi2True), fmi2Error);
    ok &= expect("step_in_error_state", api->do_step(c, 1e-4, 1e-4, fmi2True), fmi2Error);
    ok &= expect("deserialize", api->deserialize(c, bytes, size, &s2), fmi2OK);
    ok &= expect("set_state_recovers", api->set_state(c, s2), fmi2OK);
    ok &= expect("get_real_restored", api->get_real(c, VR_STATE, 10, y), fmi2OK);
    ok &= expect("restored_equal", memcmp(x, y, sizeof x) == 0 ? fmi2OK : fmi2Error, fmi2OK);
    ok &= expect("set_zero_tau_again", api->set_real(c, VR_TAU, 5, zero), fmi2OK);
    ok &= expect("step_after_restore", api->do_step(c, 1e-4, 1e-4, fmi2True), fmi2OK);
    free(bytes);
    ok &= expect("free_state", api->free_state(c, &s), fmi2OK);
    ok &= expect("free_state2", api->free_state(c, &s2), fmi2OK);
    ok &= expect("terminate", api->terminate(c), fmi2OK);
    ok &= expect("step_after_terminate", api->do_step(c, 2e-4, 1e-4, fmi2True), fmi2Error);
    api->free_instance(c);
    return ok ? 0 : 1;
}

int main(int argc, char **argv)
{
    void *lib;
    Api api;
    int rc = 2;
    if (argc < 4) {
        fprintf(stderr, "usage: %s BINARY GUID run T_END H TAU1..TAU5 | loop T_END H | cycles N | faults VR_MASS\n", argv[0]);
        return 2;
    }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "dlopen %s: %s\n", argv[1], dlerror());
        return 1;
    }
    if (!load_api(lib, &api)) {
        dlclose(lib);
        return 1;
    }
    if (strcmp(argv[3], "run") == 0 && argc == 11) {
        double tau[5];
        int i;
        for (i = 0; i < 5; i++) tau[i] = atof(argv[6 + i]);
        rc = run(&api, argv[2], atof(argv[4]), atof(argv[5]), tau);
    } else if (strcmp(argv[3], "loop") == 0 && argc == 6) {
        rc = run(&api, argv[2], atof(argv[4]), atof(argv[5]), NULL);
    } else if (strcmp(argv[3], "cycles") == 0 && argc == 5) {
        rc = cycles(&api, argv[2], atol(argv[4]));
    } else if (strcmp(argv[3], "faults") == 0 && argc == 5) {
        rc = faults(&api, argv[2], (fmi2ValueReference)atol(argv[4]));
    } else {
        fprintf(stderr, "bad arguments\n");
    }
    dlclose(lib);
    return rc;
}
