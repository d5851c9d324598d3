//! The no_std canary: a firmware-shaped library around dt-runtime with its own panic handler.
#![no_std]

use core::panic::PanicInfo;

use dt_runtime::{Context, Model};

/// Scratch for a model up to the paper's size (K 20, hidden 128, MLP 512), in static memory.
const SCRATCH: usize = 32 * 1024;

#[panic_handler]
fn panic(_: &PanicInfo<'_>) -> ! {
    loop {}
}

/// Parses `blob` and computes one action into `action`; returns 0 on success, 1 on error
/// (a null pointer among them).
///
/// Exported with the C ABI so that a firmware's C code could call it.
///
/// # Safety
/// Unless null, `blob` must point to `blob_len` readable bytes, `observation` to 17 readable
/// `f32`s and `action` to 8 writable `f32`s that no other reference aliases, all valid for
/// the duration of the call.
#[no_mangle]
pub unsafe extern "C" fn tinydt_canary_act(
    blob: *const u8,
    blob_len: usize,
    observation: *const f32,
    action: *mut f32,
) -> i32 {
    if blob.is_null() || observation.is_null() || action.is_null() {
        return 1;
    }
    // SAFETY: non-null, and the sizes and lifetimes are the caller's contract (# Safety).
    #[allow(unsafe_code)]
    let (blob, observation, action) = unsafe {
        (
            core::slice::from_raw_parts(blob, blob_len),
            core::slice::from_raw_parts(observation, 17),
            core::slice::from_raw_parts_mut(action, 8),
        )
    };
    match act(blob, observation, action) {
        Ok(()) => 0,
        Err(_) => 1,
    }
}

fn act(blob: &[u8], observation: &[f32], action: &mut [f32]) -> Result<(), dt_runtime::Error> {
    let model = Model::parse(blob)?;
    let mut scratch = [0.0f32; SCRATCH];
    let ctx = Context {
        states: observation,
        actions: &[],
        returns_to_go: &[100.0],
        timesteps: &[0],
    };
    model.infer(&ctx, &mut scratch, action)
}
