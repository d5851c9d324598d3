/* Every C ABI entry point on hostile input: blobs arrive on stdin, each as a little-endian u32
 * length and its bytes; for each the program checks, sizes, builds and runs a policy, feeds
 * it NaN, a NaN target and overlapping buffers, and runs the velocity estimator on floats made
 * from the blob's bytes. One line per blob on stdout:
 *
 *   CHECK INIT ACTS
 *
 * CHECK is dt_check's code, INIT dt_policy_init's (1 when the blob is invalid or its memory is
 * larger than this program's block), ACTS how many acts succeeded. It exits 3 on a broken
 * promise of the header (an action that is not finite, a NaN target accepted, overlapping
 * buffers taken) and dies on a crash; the Rust test (tests/c_abi_refuses_hostile_input.rs)
 * tells those apart from a clean run.
 *
 *   cc -O2 -I crates/runtime/capi/include hostile.c libdt_runtime_capi.a -lm -o hostile */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dt_runtime.h"

static uint8_t memory[1 << 20] __attribute__((aligned(16)));
static uint8_t blob[1 << 20];
static uint8_t estimator_memory[1024] __attribute__((aligned(16)));

static float float_at(const uint8_t *bytes, size_t len, size_t i) {
    float f = 0.0f;
    if (len >= 4) memcpy(&f, bytes + (i * 4) % (len - 3), 4);
    return f;
}

static int all_finite(const float *v, size_t n) {
    for (size_t i = 0; i < n; i++)
        if (!isfinite(v[i])) return 0;
    return 1;
}

/* The estimator on hostile floats: whatever it is given, what it reports stays finite. */
static int estimator_survives(const uint8_t *bytes, size_t len) {
    struct dt_estimator *e = NULL;
    float legs[28], force[3], joints[8], gyro[3], velocity[3] = {0, 0, 0};
    for (int i = 0; i < 28; i++) legs[i] = float_at(bytes, len, (size_t)i);
    const float *geometry = (len % 2) ? legs : NULL;
    if (dt_estimator_init(estimator_memory, sizeof estimator_memory, geometry, 0.02f, 9.81f, &e) != 0) {
        if (dt_estimator_init(estimator_memory, sizeof estimator_memory, NULL, 0.02f, 9.81f, &e) != 0) return 0;
    }
    for (int t = 0; t < 8; t++) {
        for (int i = 0; i < 3; i++) force[i] = float_at(bytes, len, (size_t)(30 + 11 * t + i));
        for (int i = 0; i < 8; i++) joints[i] = float_at(bytes, len, (size_t)(33 + 11 * t + i));
        for (int i = 0; i < 3; i++) gyro[i] = float_at(bytes, len, (size_t)(41 + 11 * t + i));
        if (t == 0) (void)dt_estimator_reset(e, force, joints);
        (void)dt_estimator_update(e, gyro, force, joints, velocity);
        if (!all_finite(velocity, 3)) return 0;
    }
    return 1;
}

int main(void) {
    uint8_t head[4];
    while (fread(head, 1, 4, stdin) == 4) {
        size_t len = (size_t)head[0] | (size_t)head[1] << 8 | (size_t)head[2] << 16 | (size_t)head[3] << 24;
        if (len > sizeof blob || fread(blob, 1, len, stdin) != len) {
            fprintf(stderr, "a blob of %zu bytes does not fit or is cut short\n", len);
            return 2;
        }
        int32_t check = dt_check(blob, len);
        size_t need = dt_policy_memory_bytes(blob, len);
        size_t carrying = dt_policy_carrying_memory_bytes(blob, len);
        if ((check == 0) != (need > 0) || (need > 0 && carrying < need)) {
            fprintf(stderr, "check %d but memory %zu / %zu\n", check, need, carrying);
            return 3;
        }
        if (!estimator_survives(blob, len)) {
            fprintf(stderr, "the estimator reported a non-finite velocity\n");
            return 3;
        }
        int32_t init = 1;
        int acts = 0;
        struct dt_policy *p = NULL;
        if (check == 0 && need <= sizeof memory) {
            size_t bytes = carrying <= sizeof memory ? carrying : need;
            init = dt_policy_init(memory, bytes, blob, len, 30.0f, &p);
        }
        if (init == 0) {
            size_t sd = dt_policy_state_dim(p), ad = dt_policy_act_dim(p);
            static float io[2048];
            float *obs = io, *act = io + 1024;
            if (sd > 1024 || ad > 1024) return 3;
            for (int t = 0; t < 6; t++) {
                for (size_t i = 0; i < sd; i++) obs[i] = sinf(0.3f * (float)(t + (int)i));
                if (t == 3) obs[0] = NAN;
                int32_t rc = dt_policy_act(p, obs, 1.0f, act);
                if (rc == 0) acts++;
                if ((rc == 0 || rc == DT_ERR_OVERFLOW) && !all_finite(act, ad)) return 3;
                if (t == 3 && rc != DT_ERR_NON_FINITE_INPUT) return 3;
            }
            if (dt_policy_reset(p, NAN) != DT_ERR_NON_FINITE_INPUT) return 3;
            if (dt_policy_act(p, io, 0.0f, io + (sd > 1 ? 1 : 0)) != DT_ERR_OVERLAP) return 3;
            /* The blob inside the memory block it is to be built in. */
            if (len <= sizeof memory / 2 && need <= sizeof memory) {
                memcpy(memory, blob, len);
                if (dt_policy_init(memory, sizeof memory, memory, len, 30.0f, &p) != DT_ERR_OVERLAP) return 3;
            }
        }
        printf("%d %d %d\n", (int)check, (int)init, acts);
    }
    return 0;
}
