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

/// Parses `blob` and computes one action into `action`; returns 0 on success, 1 on error.
///
/// Exported with the C ABI so that a firmware's C code could call it.
#[no_mangle]
pub extern "C" fn tinydt_canary_act(
    blob: *const u8,
    blob_len: usize,
    observation: *const f32,
    action: *mut f32,
) -> i32 {
    if blob.is_null() || observation.is_null() || action.is_null() {
        return 1;
    }
    // A canary only has to link, but keep it honest: the pointers are the caller's contract.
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
