/* dt_runtime.h: the C ABI of dt-runtime (tinydt), a decision-transformer policy for firmware.
 *
 * Link libdt_runtime_capi.a (built with `cargo build --release --manifest-path
 * crates/runtime/capi/Cargo.toml`, or for your target with `--target`). It allocates nothing,
 * needs no operating system and calls one C library function, abort(), only on an internal bug.
 *
 * Use:
 *   size_t n = dt_policy_memory_bytes(blob, blob_len);        // 0: not a valid blob
 *   static uint8_t memory[N] __attribute__((aligned(16)));    // N >= n
 *   struct dt_policy *p;
 *   int32_t rc = dt_policy_init(memory, sizeof memory, blob, blob_len, 300.0f, &p);
 *   if (rc < 0) { puts(dt_error_message(rc)); }
 *   for (;;) { rc = dt_policy_act(p, observation, last_reward, action); ... }
 *
 * The blob (a `.tdt` file from `tinydt compress`, e.g. in flash) and the memory must stay valid,
 * and unchanged, while the policy is used. Every function checks its pointers: NULL or a
 * misaligned memory block is an error code, never a crash. Errors are negative; 0 is success. */
#ifndef DT_RUNTIME_H
#define DT_RUNTIME_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* A policy: the model, its scratch and its context window, inside caller memory. */
struct dt_policy;

/* Errors of the blob or of an inference (one per dt_runtime::Error variant). */
#define DT_ERR_TRUNCATED            (-1)
#define DT_ERR_BAD_MAGIC            (-2)
#define DT_ERR_UNSUPPORTED_VERSION  (-3)
#define DT_ERR_LENGTH_MISMATCH      (-4)
#define DT_ERR_CRC_MISMATCH         (-5)
#define DT_ERR_BAD_CONFIG           (-6)
#define DT_ERR_BAD_NUMBER           (-7)
#define DT_ERR_TENSOR_COUNT         (-8)
#define DT_ERR_TENSOR_NAME          (-9)
#define DT_ERR_BAD_SHAPE            (-10)
#define DT_ERR_UNKNOWN_ENCODING     (-11)
#define DT_ERR_BAD_QUANTIZATION     (-12)
#define DT_ERR_DATA_OUT_OF_BOUNDS   (-13)
#define DT_ERR_DATA_LENGTH          (-14)
#define DT_ERR_NON_FINITE_TENSOR    (-15)
#define DT_ERR_MASK_PADDING         (-16)
#define DT_ERR_SCRATCH_TOO_SMALL    (-17)
#define DT_ERR_BAD_INPUT            (-18)
#define DT_ERR_NON_FINITE_INPUT     (-19)
#define DT_ERR_TIMESTEP_OUT_OF_RANGE (-20)
#define DT_ERR_UNENCODABLE          (-21)
#define DT_ERR_OTHER                (-22)
#define DT_ERR_TOO_LARGE            (-23) /* more memory than this target can address */
#define DT_ERR_INPUT_OUT_OF_RANGE   (-24) /* a reading no sensor can report (3e38) */
#define DT_ERR_OVERFLOW             (-25) /* past f32's range: the action is the neutral one */
/* Errors of the call itself. */
#define DT_ERR_NULL                 (-100) /* a pointer argument is NULL */
#define DT_ERR_MISALIGNED           (-101) /* memory is not 16-byte aligned */
#define DT_ERR_MEMORY_TOO_SMALL     (-102) /* memory_bytes < dt_policy_memory_bytes(...) */
#define DT_ERR_BAD_SETTINGS         (-103) /* an estimator setting or leg value is unusable */
#define DT_ERR_OVERLAP              (-104) /* observation and action, or blob and memory, overlap */

/* 0 if `blob` is a valid model, else a negative error code. */
int32_t dt_check(const uint8_t *blob, size_t blob_len);

/* Bytes of memory dt_policy_init needs for this model; 0 if the blob is invalid. */
size_t dt_policy_memory_bytes(const uint8_t *blob, size_t blob_len);

/* Bytes of memory with which dt_policy_init makes a policy that keeps block 0's queries, keys
 * and values of its window from step to step: the same actions, fewer multiply-adds a step
 * (about 17% fewer for the board's tiny model); 0 if the blob is invalid. */
size_t dt_policy_carrying_memory_bytes(const uint8_t *blob, size_t blob_len);

/* Builds a policy in `memory` (16-byte aligned, dt_policy_memory_bytes(...) bytes or more;
 * with dt_policy_carrying_memory_bytes(...) or more it carries) conditioned on
 * `target_return`, and stores it in *out. The blob must not lie inside `memory`
 * (DT_ERR_OVERLAP). Calling it again on memory that holds a policy replaces that policy: the
 * old pointer (the same address as the new one) then means the new policy; nothing to free. */
int32_t dt_policy_init(void *memory, size_t memory_bytes, const uint8_t *blob, size_t blob_len,
                       float target_return, struct dt_policy **out);

/* The next action (act_dim floats) for `observation` (state_dim floats); `last_reward` is what
 * the previous action earned (ignored on an episode's first step). `observation` and `action`
 * must not overlap (DT_ERR_OVERLAP). A NaN or infinite input returns DT_ERR_NON_FINITE_INPUT
 * and leaves the window as it was. Inputs that drive the model past f32's range (a target of
 * 1e38) return DT_ERR_OVERFLOW with every action at its neutral value (never NaN). */
int32_t dt_policy_act(struct dt_policy *policy, const float *observation, float last_reward,
                      float *action);

/* Starts a new episode conditioned on `target_return`; a NaN or infinite target returns
 * DT_ERR_NON_FINITE_INPUT and keeps the current episode. */
int32_t dt_policy_reset(struct dt_policy *policy, float target_return);

/* The model's observation and action sizes (0 for a NULL policy). */
size_t dt_policy_state_dim(const struct dt_policy *policy);
size_t dt_policy_act_dim(const struct dt_policy *policy);

/* 1 if the policy carries block 0's projections (dt_policy_init was given
 * dt_policy_carrying_memory_bytes(...) or more), 0 if not or NULL. */
int32_t dt_policy_carries(const struct dt_policy *policy);

/* The on-board velocity estimator: the observation's velocity (values 8..10 of Bittle's 17),
 * from the IMU and the commanded joints, the same code the simulator's `--imu estimated` runs.
 * Tilt from the gyro pulled toward the accelerometer, gravity-compensated acceleration
 * integrated with a leak, fused with leg odometry of the lowest toes.
 *
 *   static uint8_t est_memory[256] __attribute__((aligned(16)));  // >= dt_estimator_memory_bytes()
 *   struct dt_estimator *e;
 *   dt_estimator_init(est_memory, sizeof est_memory, NULL, 0.02f, 9.81f, &e);  // NULL: Bittle
 *   dt_estimator_reset(e, accel, balance_joints);                  // standing still
 *   // every 20 ms, after the action has been held for the period:
 *   dt_estimator_update(e, gyro_mean, accel_mean, action, &observation[8]); */
struct dt_estimator;

/* Bytes of memory dt_estimator_init needs (a multiple of 16). */
size_t dt_estimator_memory_bytes(void);

/* Builds an estimator in `memory` (16-byte aligned) for `legs` (28 floats: per leg LF, RF, RB,
 * LB, shoulder x, y, z in the body frame, knee x, z in the thigh frame, toe x, z in the shank
 * frame, metres; NULL for Bittle's), updated every `period_s` seconds under `gravity` m/s². */
int32_t dt_estimator_init(void *memory, size_t memory_bytes, const float *legs, float period_s,
                          float gravity, struct dt_estimator **out);

/* Starts over from rest: up from `specific_force` (3 floats), toes from `joints` (8 floats,
 * rad: shoulders LF, RF, RB, LB, then knees). A NaN or infinity (DT_ERR_NON_FINITE_INPUT) or a
 * value past 10000 m/s² or 100 rad (DT_ERR_INPUT_OUT_OF_RANGE) leaves the estimator as it was. */
int32_t dt_estimator_reset(struct dt_estimator *estimator, const float *specific_force,
                           const float *joints);

/* One period: gyro (rad/s) and accelerometer (m/s², +g up at rest), 3 floats each, AVERAGED over
 * the period (integrate the IMU at its own rate: one sample aliases the footfalls), and the 8
 * joint angles commanded over it. Writes the velocity estimate (3 floats, m/s, x forward, y left,
 * z up). Non-finite inputs (DT_ERR_NON_FINITE_INPUT) and readings past 1000 rad/s, 10000 m/s² or
 * 100 rad (DT_ERR_INPUT_OUT_OF_RANGE) leave the estimate unchanged; the estimate is held within
 * ±50 m/s, so no run of readings drives it to infinity. */
int32_t dt_estimator_update(struct dt_estimator *estimator, const float *gyro,
                            const float *specific_force, const float *joints, float *velocity);

/* A static, NUL-terminated English description of `code` (also for 0 and unknown codes). */
const char *dt_error_message(int32_t code);

#ifdef __cplusplus
}
#endif

#endif /* DT_RUNTIME_H */
