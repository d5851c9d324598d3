//! The format and the numbers must not drift: the writer reproduces the committed golden blob
//! byte for byte, and the portable kernel (same on every target) gives its recorded actions
//! bit for bit. Regenerate with `TINYDT_BLESS=1 cargo test -p dt-runtime --features alloc
//! --test golden_blob` only when the format version changes.

mod common;

use common::mixed::mixed_blob;
use common::*;
use dt_runtime::{Kernel, Model};

const GOLDEN: &[u8] = include_bytes!("golden/tiny.tdt");
const GOLDEN_PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden/tiny.tdt");
/// Actions of the golden model (portable kernel) on `golden_context()`, as f32 bits.
const GOLDEN_ACTION: [u32; 3] = [1072239608, 3215284246, 1068636155];

fn golden_context() -> Ctx {
    random_context(&tiny_config(), 3, 17, 99)
}

fn action_bits(model: &Model<'_>) -> [u32; 3] {
    let mut scratch = vec![0.0; model.scratch_len()];
    let mut action = [0.0f32; 3];
    model
        .infer_with(
            Kernel::portable(),
            &golden_context().view(),
            &mut scratch,
            &mut action,
        )
        .unwrap();
    action.map(f32::to_bits)
}

#[test]
fn writer_reproduces_the_golden_blob() {
    let bytes = mixed_blob();
    if std::env::var_os("TINYDT_BLESS").is_some() {
        std::fs::write(GOLDEN_PATH, &bytes).unwrap();
        let model = Model::parse(&bytes).unwrap();
        eprintln!("GOLDEN_ACTION = {:?}", action_bits(&model));
        return;
    }
    assert_eq!(bytes.len(), GOLDEN.len(), "blob size drifted");
    assert!(
        bytes == GOLDEN,
        "blob bytes drifted from tests/golden/tiny.tdt"
    );
}

#[test]
fn golden_blob_gives_its_recorded_actions() {
    let model = Model::parse(GOLDEN).unwrap();
    assert_eq!(model.config(), &tiny_config());
    assert_eq!(action_bits(&model), GOLDEN_ACTION);
}

#[test]
fn golden_blob_header_is_as_documented() {
    assert_eq!(&GOLDEN[..6], b"TINYDT");
    assert_eq!(u16::from_le_bytes([GOLDEN[6], GOLDEN[7]]), 1);
    let len = u32::from_le_bytes(GOLDEN[8..12].try_into().unwrap()) as usize;
    assert_eq!(len + 16, GOLDEN.len());
    let crc = u32::from_le_bytes(GOLDEN[12..16].try_into().unwrap());
    assert_eq!(crc, dt_runtime::crc32::crc32(&GOLDEN[16..]));
}
