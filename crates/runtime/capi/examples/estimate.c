/* The on-board velocity estimator over the C ABI, as firmware would drive it.
 *
 *   cc -O2 -I crates/runtime/capi/include estimate.c libdt_runtime_capi.a -lm -o estimate
 *   ./estimate < inputs.txt
 *
 * Each input line holds 14 numbers: the gyro (3, rad/s) and the accelerometer (3, m/s²) averaged
 * over the 20 ms period, and the 8 commanded joint angles (rad). The first line resets the
 * estimator (its gyro is ignored); each later line is one update, and prints the velocity
 * estimate as a JSON array. Exits 1 with dt_error_message() on stderr if a call fails. */
#include <stdio.h>
#include <stdlib.h>

#include "dt_runtime.h"

static uint8_t memory[256] __attribute__((aligned(16)));

static int check(int32_t rc, const char *what) {
    if (rc < 0) fprintf(stderr, "%s: %s\n", what, dt_error_message(rc));
    return rc < 0;
}

int main(void) {
    if (dt_estimator_memory_bytes() > sizeof memory) {
        fprintf(stderr, "the estimator needs %zu bytes\n", dt_estimator_memory_bytes());
        return 1;
    }
    struct dt_estimator *e = NULL;
    /* Bad calls are codes, not crashes. */
    if (dt_estimator_init(memory, sizeof memory, NULL, 0.0f, 9.81f, &e) != DT_ERR_BAD_SETTINGS ||
        dt_estimator_init(memory + 4, sizeof memory - 4, NULL, 0.02f, 9.81f, &e) !=
            DT_ERR_MISALIGNED ||
        dt_estimator_init(memory, 8, NULL, 0.02f, 9.81f, &e) != DT_ERR_MEMORY_TOO_SMALL ||
        dt_estimator_update(NULL, NULL, NULL, NULL, NULL) != DT_ERR_NULL) {
        fprintf(stderr, "a bad call was not refused\n");
        return 1;
    }
    if (check(dt_estimator_init(memory, sizeof memory, NULL, 0.02f, 9.81f, &e), "init")) return 1;
    float in[14], v[3];
    int line = 0;
    for (;;) {
        int n = 0;
        for (int i = 0; i < 14; i++) n += scanf("%f", &in[i]);
        if (n != 14) break;
        if (line++ == 0) {
            if (check(dt_estimator_reset(e, in + 3, in + 6), "reset")) return 1;
            continue;
        }
        if (check(dt_estimator_update(e, in, in + 3, in + 6, v), "update")) return 1;
        printf("[%.9g,%.9g,%.9g]\n", (double)v[0], (double)v[1], (double)v[2]);
    }
    return 0;
}
