/* A firmware-shaped loop over the C ABI: the blob read from a file (on a robot: a const array
 * in flash), memory in a static aligned block, observations from a fake IMU.
 *
 *   cc -O2 -I crates/runtime/capi/include act.c libdt_runtime_capi.a -lm -o act
 *   ./act model.tdt STEPS TARGET_RETURN
 *
 * Prints one line per step: the step, the reward passed with it, the observation and the action,
 * as JSON. Exits 1 with dt_error_message() on stderr if anything fails. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dt_runtime.h"

static uint8_t memory[512 * 1024] __attribute__((aligned(16)));

static void print_floats(const float *v, size_t n) {
    printf("[");
    for (size_t i = 0; i < n; i++) printf("%s%.9g", i ? "," : "", (double)v[i]);
    printf("]");
}

int main(int argc, char **argv) {
    if (argc != 4) {
        fprintf(stderr, "usage: %s MODEL.tdt STEPS TARGET_RETURN\n", argv[0]);
        return 2;
    }
    FILE *f = fopen(argv[1], "rb");
    if (!f) { perror(argv[1]); return 1; }
    static uint8_t blob[4 * 1024 * 1024];
    size_t blob_len = fread(blob, 1, sizeof blob, f);
    fclose(f);
    int steps = atoi(argv[2]);
    float target = (float)atof(argv[3]);

    int32_t rc = dt_check(blob, blob_len);
    if (rc < 0) { fprintf(stderr, "%s: %s\n", argv[1], dt_error_message(rc)); return 1; }
    size_t need = dt_policy_memory_bytes(blob, blob_len);
    /* With this much the policy also carries block 0's projections: the same actions, faster. */
    size_t carrying = dt_policy_carrying_memory_bytes(blob, blob_len);
    if (carrying <= need) { fprintf(stderr, "carrying needs no more memory?\n"); return 1; }
    struct dt_policy *policy = NULL;
    rc = dt_policy_init(memory, sizeof memory, blob, blob_len, target, &policy);
    if (rc < 0) {
        fprintf(stderr, "init (%zu bytes needed): %s\n", need, dt_error_message(rc));
        return 1;
    }
    size_t sd = dt_policy_state_dim(policy), ad = dt_policy_act_dim(policy);
    float observation[64], action[64];
    if (sd > 64 || ad > 64) { fprintf(stderr, "model too wide for this example\n"); return 1; }
    float reward = 0.0f;
    for (int t = 0; t < steps; t++) {
        for (size_t i = 0; i < sd; i++) observation[i] = sinf(0.37f * (float)(t * (int)sd + (int)i));
        rc = dt_policy_act(policy, observation, reward, action);
        if (rc < 0) { fprintf(stderr, "act: %s\n", dt_error_message(rc)); return 1; }
        printf("{\"step\":%d,\"reward\":%.9g,\"observation\":", t, (double)reward);
        print_floats(observation, sd);
        printf(",\"action\":");
        print_floats(action, ad);
        printf(",\"memory_bytes\":%zu,\"carrying\":%s}\n", need, dt_policy_carries(policy) ? "true" : "false");
        reward = 1.0f + 0.1f * (float)t;
    }
    /* Bad input is an error code, not a crash. */
    if (dt_policy_act(NULL, observation, 0.0f, action) != DT_ERR_NULL) return 3;
    if (dt_check(blob, 10) >= 0) return 3;
    if (dt_policy_init(memory + 1, sizeof memory - 1, blob, blob_len, target, &policy) != DT_ERR_MISALIGNED) return 3;
    if (dt_policy_init(memory, 16, blob, blob_len, target, &policy) != DT_ERR_MEMORY_TOO_SMALL) return 3;
    /* In the least memory the policy runs, without carrying. */
    if (dt_policy_init(memory, need, blob, blob_len, target, &policy) != 0 || dt_policy_carries(policy)) return 3;
    return 0;
}
