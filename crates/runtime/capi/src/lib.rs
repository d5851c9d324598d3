//! The C ABI of dt-runtime (`include/dt_runtime.h`): check a blob, size and build a policy in
//! caller memory, act, reset. `#![no_std]`, no allocation; a panic (a bug: every input is
//! checked) calls the C library's `abort()`, it never unwinds into C.
//!
//! Memory layout of a policy, from the caller's 16-byte aligned block: the [`Handle`] (the
//! `dt_runtime::Policy` and the model's sizes), then the policy's f32 memory, then its K u32
//! timesteps.
#![no_std]
#![allow(non_camel_case_types)]

use core::ffi::c_char;
use core::mem::{align_of, size_of};
use core::panic::PanicInfo;

use dt_runtime::codes::code_of;
use dt_runtime::{EstimatorConfig, Error, LegGeometry, Model, Policy, VelocityEstimator};

extern "C" {
    fn abort() -> !;
}

#[panic_handler]
fn panic(_: &PanicInfo<'_>) -> ! {
    // SAFETY: abort() takes nothing and never returns; every C library has it.
    unsafe { abort() }
}

/// The precompiled `core` of hosted targets (an operating system's, unlike bare metal's) refers
/// to the unwinder's personality routine even though this library aborts on panic and never
/// unwinds: give the linker the symbol. It is never called.
#[cfg(not(target_os = "none"))]
#[no_mangle]
pub extern "C" fn rust_eh_personality() {}

/// What `struct dt_policy *` points at.
pub struct Handle {
    policy: Policy<'static, 'static>,
    state_dim: usize,
    act_dim: usize,
}

/// The opaque C type.
pub type dt_policy = Handle;

const ERR_NULL: i32 = code_of("DT_ERR_NULL");
const ERR_MISALIGNED: i32 = code_of("DT_ERR_MISALIGNED");
const ERR_MEMORY_TOO_SMALL: i32 = code_of("DT_ERR_MEMORY_TOO_SMALL");
const ERR_BAD_SETTINGS: i32 = code_of("DT_ERR_BAD_SETTINGS");
const ERR_OVERLAP: i32 = code_of("DT_ERR_OVERLAP");
const ALIGN: usize = 16;

/// Each `dt_runtime::Error` variant's code (`DT_ERR_*` in the header, dt-runtime's table).
fn code(e: &Error) -> i32 {
    e.code()
}

/// The message of each code, NUL-terminated.
fn message(code: i32) -> &'static [u8] {
    dt_runtime::codes::message(code).as_bytes()
}

/// `blob` as a slice, or `None` when NULL.
///
/// # Safety
/// Unless NULL, `blob` points to `len` readable bytes that stay valid and unchanged for `'a`.
unsafe fn bytes<'a>(blob: *const u8, len: usize) -> Option<&'a [u8]> {
    // SAFETY: the caller's contract.
    (!blob.is_null()).then(|| unsafe { core::slice::from_raw_parts(blob, len) })
}

/// Whether `a_len` bytes at `a` and `b_len` bytes at `b` share any byte.
fn overlap(a: *const u8, a_len: usize, b: *const u8, b_len: usize) -> bool {
    let (a, b) = (a as usize, b as usize);
    a < b.saturating_add(b_len) && b < a.saturating_add(a_len)
}

/// Bytes a [`Handle`] takes, rounded up so the f32 memory after it stays aligned.
const fn handle_bytes() -> usize {
    size_of::<Handle>().div_ceil(ALIGN) * ALIGN
}

/// (bytes in all, f32 values of policy memory, timesteps) for `model`, with the memory to
/// carry block 0's projections from step to step when `carrying`.
fn layout(model: &Model<'_>, carrying: bool) -> (usize, usize, usize) {
    let floats = if carrying {
        Policy::carrying_memory_len(model)
    } else {
        Policy::memory_len(model)
    };
    let k = model.config().context;
    (handle_bytes() + 4 * floats + 4 * k, floats, k)
}

/// The checks every `*_init` makes of its memory block and out pointer: not NULL, 16-byte
/// aligned, at least `needed` bytes (`None` skips the size, for a size known only later).
fn check_block(
    memory: *mut core::ffi::c_void,
    memory_bytes: usize,
    needed: Option<usize>,
    out_is_null: bool,
) -> Result<(), i32> {
    if memory.is_null() || out_is_null {
        return Err(ERR_NULL);
    }
    if !(memory as usize).is_multiple_of(ALIGN) {
        return Err(ERR_MISALIGNED);
    }
    if needed.is_some_and(|n| memory_bytes < n) {
        return Err(ERR_MEMORY_TOO_SMALL);
    }
    Ok(())
}

/// 0 if `blob` is a valid model, else a negative error code.
///
/// # Safety
/// Unless NULL, `blob` points to `blob_len` readable bytes.
#[no_mangle]
pub unsafe extern "C" fn dt_check(blob: *const u8, blob_len: usize) -> i32 {
    // SAFETY: the caller's contract.
    match unsafe { bytes(blob, blob_len) } {
        None => ERR_NULL,
        Some(b) => Model::parse(b).map_or_else(|e| code(&e), |_| 0),
    }
}

/// Bytes of memory `dt_policy_init` needs for this model; 0 if the blob is invalid.
///
/// # Safety
/// Unless NULL, `blob` points to `blob_len` readable bytes.
#[no_mangle]
pub unsafe extern "C" fn dt_policy_memory_bytes(blob: *const u8, blob_len: usize) -> usize {
    // SAFETY: the caller's contract.
    match unsafe { bytes(blob, blob_len) }.map(Model::parse) {
        Some(Ok(model)) => layout(&model, false).0,
        _ => 0,
    }
}

/// Bytes of memory with which `dt_policy_init` makes a policy that keeps block 0's queries,
/// keys and values of its window from step to step (the same actions, fewer multiply-adds a
/// step); 0 if the blob is invalid.
///
/// # Safety
/// Unless NULL, `blob` points to `blob_len` readable bytes.
#[no_mangle]
pub unsafe extern "C" fn dt_policy_carrying_memory_bytes(
    blob: *const u8,
    blob_len: usize,
) -> usize {
    // SAFETY: the caller's contract.
    match unsafe { bytes(blob, blob_len) }.map(Model::parse) {
        Some(Ok(model)) => layout(&model, true).0,
        _ => 0,
    }
}

/// Builds a policy in `memory` conditioned on `target_return` and stores it in `*out`.
///
/// # Safety
/// Unless NULL: `memory` points to `memory_bytes` writable bytes, `blob` to `blob_len`
/// readable ones, `out` to a writable pointer; the memory and the blob stay valid, and the
/// blob unchanged, for as long as the policy is used, and nothing else uses the memory then.
#[no_mangle]
pub unsafe extern "C" fn dt_policy_init(
    memory: *mut core::ffi::c_void,
    memory_bytes: usize,
    blob: *const u8,
    blob_len: usize,
    target_return: f32,
    out: *mut *mut dt_policy,
) -> i32 {
    if let Err(code) = check_block(memory, memory_bytes, None, out.is_null()) {
        return code;
    }
    if overlap(memory as *const u8, memory_bytes, blob, blob_len) {
        return ERR_OVERLAP;
    }
    // SAFETY: the caller's contract; the blob outlives the policy ('static to Rust).
    let Some(blob) = (unsafe { bytes::<'static>(blob, blob_len) }) else {
        return ERR_NULL;
    };
    let model = match Model::parse(blob) {
        Ok(m) => m,
        Err(e) => return code(&e),
    };
    let carrying = layout(&model, true);
    let (needed, floats, k) = if memory_bytes >= carrying.0 {
        carrying
    } else {
        layout(&model, false)
    };
    if memory_bytes < needed {
        return ERR_MEMORY_TOO_SMALL;
    }
    let base = memory as *mut u8;
    const _: () = assert!(align_of::<Handle>() <= ALIGN);
    // SAFETY: `needed` bytes from `base` are the caller's, 16-byte aligned: the handle at the
    // start, the f32 block at a multiple of 16 after it, the u32 block after that (4-aligned).
    let (scratch, timesteps) = unsafe {
        let floats_at = base.add(handle_bytes()) as *mut f32;
        let steps_at = floats_at.add(floats) as *mut u32;
        floats_at.write_bytes(0, floats);
        steps_at.write_bytes(0, k);
        (
            core::slice::from_raw_parts_mut(floats_at, floats),
            core::slice::from_raw_parts_mut(steps_at, k),
        )
    };
    let c = *model.config();
    let policy = match Policy::new(model, scratch, timesteps, target_return) {
        Ok(p) => p,
        Err(e) => return code(&e),
    };
    let handle = base as *mut Handle;
    // SAFETY: aligned, writable, large enough (checked above), not aliased.
    unsafe {
        handle.write(Handle {
            policy,
            state_dim: c.state_dim,
            act_dim: c.act_dim,
        });
        *out = handle;
    }
    0
}

/// The next action for `observation`; `last_reward` is what the previous action earned.
///
/// # Safety
/// Unless NULL: `policy` comes from `dt_policy_init` and is used by one caller at a time,
/// `observation` points to `dt_policy_state_dim(policy)` readable floats and `action` to
/// `dt_policy_act_dim(policy)` writable ones.
#[no_mangle]
pub unsafe extern "C" fn dt_policy_act(
    policy: *mut dt_policy,
    observation: *const f32,
    last_reward: f32,
    action: *mut f32,
) -> i32 {
    if policy.is_null() || observation.is_null() || action.is_null() {
        return ERR_NULL;
    }
    // SAFETY: the caller's contract.
    let (state_dim, act_dim) = unsafe { ((*policy).state_dim, (*policy).act_dim) };
    let float = size_of::<f32>();
    if overlap(
        observation as *const u8,
        state_dim * float,
        action as *const u8,
        act_dim * float,
    ) {
        return ERR_OVERLAP;
    }
    // SAFETY: the caller's contract; the two slices do not overlap (checked above).
    let (h, observation, action) = unsafe {
        let h = &mut *policy;
        let obs = core::slice::from_raw_parts(observation, h.state_dim);
        let act = core::slice::from_raw_parts_mut(action, h.act_dim);
        (h, obs, act)
    };
    h.policy
        .act(observation, last_reward, action)
        .map_or_else(|e| code(&e), |()| 0)
}

/// Starts a new episode conditioned on `target_return`.
///
/// # Safety
/// Unless NULL, `policy` comes from `dt_policy_init` and is used by one caller at a time.
#[no_mangle]
pub unsafe extern "C" fn dt_policy_reset(policy: *mut dt_policy, target_return: f32) -> i32 {
    // SAFETY: the caller's contract.
    match unsafe { policy.as_mut() } {
        None => ERR_NULL,
        Some(h) => h.policy.reset(target_return).map_or_else(|e| code(&e), |()| 0),
    }
}

/// The model's observation size (0 for NULL).
///
/// # Safety
/// Unless NULL, `policy` comes from `dt_policy_init`.
#[no_mangle]
pub unsafe extern "C" fn dt_policy_state_dim(policy: *const dt_policy) -> usize {
    // SAFETY: the caller's contract.
    unsafe { policy.as_ref() }.map_or(0, |h| h.state_dim)
}

/// The model's action size (0 for NULL).
///
/// # Safety
/// Unless NULL, `policy` comes from `dt_policy_init`.
#[no_mangle]
pub unsafe extern "C" fn dt_policy_act_dim(policy: *const dt_policy) -> usize {
    // SAFETY: the caller's contract.
    unsafe { policy.as_ref() }.map_or(0, |h| h.act_dim)
}

/// 1 if the policy carries block 0's projections from step to step (it was given
/// `dt_policy_carrying_memory_bytes` or more), 0 if not or NULL.
///
/// # Safety
/// Unless NULL, `policy` comes from `dt_policy_init`.
#[no_mangle]
pub unsafe extern "C" fn dt_policy_carries(policy: *const dt_policy) -> i32 {
    // SAFETY: the caller's contract.
    unsafe { policy.as_ref() }.map_or(0, |h| i32::from(h.policy.carries()))
}

/// A static description of `code`.
#[no_mangle]
pub extern "C" fn dt_error_message(code: i32) -> *const c_char {
    message(code).as_ptr() as *const c_char
}

/// What `struct dt_estimator *` points at: dt-runtime's on-board velocity estimator.
pub type dt_estimator = VelocityEstimator;

/// Bytes of memory `dt_estimator_init` needs (a multiple of 16).
#[no_mangle]
pub extern "C" fn dt_estimator_memory_bytes() -> usize {
    size_of::<VelocityEstimator>().div_ceil(ALIGN) * ALIGN
}

/// Builds a velocity estimator in `memory` for legs `legs` (28 floats: per leg LF, RF, RB, LB,
/// the shoulder's x, y, z in the body frame, the knee's x, z in the thigh frame and the toe's
/// x, z in the shank frame, m; NULL for Bittle's), updated every `period_s` seconds under
/// `gravity` m/s², the other settings dt-runtime's defaults.
///
/// # Safety
/// Unless NULL: `memory` points to `memory_bytes` writable bytes used by nothing else while the
/// estimator is, `legs` to 28 readable floats, `out` to a writable pointer.
#[no_mangle]
pub unsafe extern "C" fn dt_estimator_init(
    memory: *mut core::ffi::c_void,
    memory_bytes: usize,
    legs: *const f32,
    period_s: f32,
    gravity: f32,
    out: *mut *mut dt_estimator,
) -> i32 {
    let needed = Some(dt_estimator_memory_bytes());
    if let Err(code) = check_block(memory, memory_bytes, needed, out.is_null()) {
        return code;
    }
    let geometry = if legs.is_null() {
        LegGeometry::BITTLE
    } else {
        // SAFETY: the caller's contract.
        let v = unsafe { core::slice::from_raw_parts(legs, 28) };
        if v.iter().any(|x| !x.is_finite()) {
            return ERR_BAD_SETTINGS;
        }
        core::array::from_fn(|l| {
            let g = &v[7 * l..7 * l + 7];
            LegGeometry {
                shoulder: [g[0], g[1], g[2]],
                knee: [g[3], g[4]],
                toe: [g[5], g[6]],
            }
        })
    };
    let settings = EstimatorConfig {
        dt: period_s,
        gravity,
        ..EstimatorConfig::default()
    };
    let Some(estimator) = VelocityEstimator::new(geometry, settings) else {
        return ERR_BAD_SETTINGS;
    };
    const _: () = assert!(align_of::<VelocityEstimator>() <= ALIGN);
    let at = memory as *mut VelocityEstimator;
    // SAFETY: aligned, writable, large enough (checked above), not aliased.
    unsafe {
        at.write(estimator);
        *out = at;
    }
    0
}

/// Three, or eight, floats from `p`.
///
/// # Safety
/// `p` points to `N` readable floats.
unsafe fn floats<const N: usize>(p: *const f32) -> [f32; N] {
    // SAFETY: the caller's contract.
    core::array::from_fn(|i| unsafe { *p.add(i) })
}

/// Starts over from rest: "up" from the accelerometer's `specific_force` (3 floats, m/s²; the
/// robot still) and the toes from the commanded `joints` (8 floats, rad: shoulders LF, RF, RB,
/// LB, then knees).
///
/// # Safety
/// Unless NULL: `estimator` comes from `dt_estimator_init`, `specific_force` points to 3
/// readable floats, `joints` to 8.
#[no_mangle]
pub unsafe extern "C" fn dt_estimator_reset(
    estimator: *mut dt_estimator,
    specific_force: *const f32,
    joints: *const f32,
) -> i32 {
    if estimator.is_null() || specific_force.is_null() || joints.is_null() {
        return ERR_NULL;
    }
    // SAFETY: the caller's contract.
    let result = unsafe { (*estimator).reset(floats(specific_force), &floats(joints)) };
    result.map_or_else(|e| code(&e), |()| 0)
}

/// One update, every period: the gyro (3 floats, rad/s) and the accelerometer (3 floats, m/s²,
/// +g up at rest) **averaged over the period**, and the joint angles commanded over it (8
/// floats). Writes the body velocity estimate (3 floats, m/s: x forward, y left, z up), the
/// values the policy's observation carries after the previous action. Non-finite inputs leave
/// the estimate as it was (and return DT_ERR_NON_FINITE_INPUT).
///
/// # Safety
/// Unless NULL: `estimator` comes from `dt_estimator_init`, `gyro` and `specific_force` point
/// to 3 readable floats, `joints` to 8, `velocity` to 3 writable ones.
#[no_mangle]
pub unsafe extern "C" fn dt_estimator_update(
    estimator: *mut dt_estimator,
    gyro: *const f32,
    specific_force: *const f32,
    joints: *const f32,
    velocity: *mut f32,
) -> i32 {
    if estimator.is_null()
        || gyro.is_null()
        || specific_force.is_null()
        || joints.is_null()
        || velocity.is_null()
    {
        return ERR_NULL;
    }
    // SAFETY: the caller's contract.
    let (e, g, f, q) = unsafe {
        (
            &mut *estimator,
            floats::<3>(gyro),
            floats::<3>(specific_force),
            floats::<8>(joints),
        )
    };
    let result = e.try_update(g, f, &q);
    let v = e.velocity();
    // SAFETY: the caller's contract.
    unsafe { core::ptr::copy_nonoverlapping(v.as_ptr(), velocity, 3) };
    result.map_or_else(|e| code(&e), |_| 0)
}
