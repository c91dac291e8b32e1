/* FMU states of the native FMU's core (fmu_core.h): get, set, free, serialize and
 * deserialize. A state is a copy of the instance's FmuData, plain bytes, linked into the
 * instance's list so that freeing the instance frees those the host did not. */
#include "fmu_core.h"

#include <stdlib.h>
#include <string.h>

/* An FMU state: the link first (fmu_free frees a state's block through it, knowing no
 * more of it), then the data (the host's pointer is a pointer to it). */
typedef struct {
    FmuStateLink link;
    FmuData d;
} FmuState;

/* A new FMU state of inst, linked into its list; NULL when out of memory. */
static FmuData *new_state(FmuInstance *inst)
{
    FmuState *s = (FmuState *)malloc(sizeof *s);
    if (s == NULL) return NULL;
    s->link.next = inst->states.next;
    s->link.prev = &inst->states;
    inst->states.next->prev = &s->link;
    inst->states.next = &s->link;
    return &s->d;
}

static void free_state(FmuData *d)
{
    FmuState *s = (FmuState *)(void *)((char *)d - offsetof(FmuState, d));
    s->link.prev->next = s->link.next;
    s->link.next->prev = s->link.prev;
    free(s);
}

/* ---------------------------------------------------------------------- FMU states */

static int valid_data(const FmuData *d)
{
    return d->magic == FMU_STATE_MAGIC && d->n_variables == RVM1_N_VARIABLES
           && memchr(d->token, '\0', sizeof d->token) != NULL && strcmp(d->token, RVM1_TOKEN) == 0
           && (d->mode == ST_INSTANTIATED || d->mode == ST_INIT || d->mode == ST_STEP
               || d->mode == ST_TERMINATED || d->mode == ST_ERROR || d->mode == ST_EVENT
               || d->mode == ST_CONT);
}

FmuStatus fmu_get_state(FmuInstance *inst, const char *fn, void **state)
{
    FmuData *copy;
    if (fmu_check(inst, fn, CALL_FMU_STATE)) return FMU_ERROR;
    if (state == NULL) return fmu_fail(inst, fn, "FMUState pointer is NULL");
    copy = (FmuData *)*state;
    if (copy != NULL && !valid_data(copy))
        return fmu_fail(inst, fn, "*FMUState is not NULL and not an FMU state of this FMU");
    if (copy == NULL && (copy = new_state(inst)) == NULL)
        return fmu_fail(inst, fn, "out of memory");
    *copy = inst->d;
    *state = copy;
    return FMU_OK;
}

FmuStatus fmu_set_state(FmuInstance *inst, const char *fn, const void *state)
{
    if (fmu_check(inst, fn, CALL_FMU_STATE)) return FMU_ERROR;
    if (state == NULL || !valid_data((const FmuData *)state))
        return fmu_fail(inst, fn, "not an FMU state of this FMU");
    inst->d = *(const FmuData *)state;
    return FMU_OK;
}

FmuStatus fmu_free_state(FmuInstance *inst, const char *fn, void **state)
{
    if (fmu_check(inst, fn, CALL_FMU_STATE)) return FMU_ERROR;
    if (state == NULL) return fmu_fail(inst, fn, "FMUState pointer is NULL");
    if (*state != NULL && !valid_data((const FmuData *)*state))
        return fmu_fail(inst, fn, "not an FMU state of this FMU");
    if (*state != NULL) free_state((FmuData *)*state);
    *state = NULL;
    return FMU_OK;
}

FmuStatus fmu_serialized_size(FmuInstance *inst, const char *fn, const void *state, size_t *size)
{
    if (fmu_check(inst, fn, CALL_FMU_STATE)) return FMU_ERROR;
    if (state == NULL || size == NULL) return fmu_fail(inst, fn, "FMUState or size is NULL");
    *size = sizeof(FmuData);
    return FMU_OK;
}

FmuStatus fmu_serialize(FmuInstance *inst, const char *fn, const void *state, unsigned char *bytes,
                        size_t size)
{
    if (fmu_check(inst, fn, CALL_FMU_STATE)) return FMU_ERROR;
    if (state == NULL || bytes == NULL || !valid_data((const FmuData *)state))
        return fmu_fail(inst, fn, "not an FMU state of this FMU, or no buffer");
    if (size < sizeof(FmuData)) {
        fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: buffer of %lu bytes is too small (need %lu)", fn,
                (unsigned long)size, (unsigned long)sizeof(FmuData));
        return FMU_ERROR;
    }
    memcpy(bytes, state, sizeof(FmuData));
    return FMU_OK;
}

FmuStatus fmu_deserialize(FmuInstance *inst, const char *fn, const unsigned char *bytes, size_t size,
                          void **state)
{
    FmuData data;
    if (fmu_check(inst, fn, CALL_FMU_STATE)) return FMU_ERROR;
    if (bytes == NULL || state == NULL) return fmu_fail(inst, fn, "serializedState or FMUState is NULL");
    if (size != sizeof(FmuData)) {
        fmu_log(inst, FMU_ERROR, LOG_ERROR,
                "%s: serialized state has %lu bytes, expected %lu (not a state of this FMU build)", fn,
                (unsigned long)size, (unsigned long)sizeof(FmuData));
        return FMU_ERROR;
    }
    memcpy(&data, bytes, sizeof data);
    if (!valid_data(&data))
        return fmu_fail(inst, fn, "serialized state is corrupt or from another FMU (magic, size or token differ)");
    /* always a new state (FMI 2.0 and 3.0): *state is an output here */
    if ((*state = new_state(inst)) == NULL) return fmu_fail(inst, fn, "out of memory");
    memcpy(*state, &data, sizeof data);
    return FMU_OK;
}
