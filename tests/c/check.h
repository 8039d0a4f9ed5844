/* Minimal assertion helpers shared by the C test programs. */
#ifndef GM_TEST_CHECK_H
#define GM_TEST_CHECK_H
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "grainmat.h"

#define CHECK(cond)                                                                  \
    do {                                                                             \
        if (!(cond)) {                                                               \
            char msg_[512];                                                          \
            gm_last_error(msg_, sizeof msg_);                                        \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n  last error: %s\n", __FILE__, \
                    __LINE__, #cond, msg_);                                          \
            exit(1);                                                                 \
        }                                                                            \
    } while (0)

#define CHECK_STATUS(call, expected)                                                     \
    do {                                                                                 \
        gm_status st_ = (call);                                                          \
        if (st_ != (expected)) {                                                         \
            char msg_[512];                                                              \
            gm_last_error(msg_, sizeof msg_);                                            \
            fprintf(stderr, "%s:%d: %s returned %u, expected %u\n  last error: %s\n",    \
                    __FILE__, __LINE__, #call, (unsigned)st_, (unsigned)(expected), msg_); \
            exit(1);                                                                     \
        }                                                                                \
    } while (0)

#define CHECK_OK(call) CHECK_STATUS(call, GM_OK)

/* The last error message of this thread contains `needle`. */
static inline int last_error_contains(const char *needle) {
    char msg[1024];
    gm_last_error(msg, sizeof msg);
    return strstr(msg, needle) != NULL;
}

static inline int close_rel(double a, double b, double tol) {
    double s = fabs(a) > fabs(b) ? fabs(a) : fabs(b);
    return fabs(a - b) <= tol * (s > 1.0 ? s : 1.0);
}
#endif
