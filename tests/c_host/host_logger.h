/* The FMI 2.0 callbacks of the test C hosts: every FMU message goes to stderr as
 * "LOG <status> <category> [<instance>]: <message>" (the tests read these lines). */
#ifndef RVM1_TEST_HOST_LOGGER_H
#define RVM1_TEST_HOST_LOGGER_H

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    va_list args;
    (void)env;
    fprintf(stderr, "LOG %d %s [%s]: ", (int)status, category, name);
    va_start(args, message);
    vfprintf(stderr, message, args);
    va_end(args);
    fputc('\n', stderr);
}

static const fmi2CallbackFunctions CALLBACKS = {logger, calloc, free, NULL, NULL};

#endif
