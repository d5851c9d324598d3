//! Every malformed blob is an `Err` with a precise variant, never a panic: every truncation,
//! every flipped byte, targeted edits of each field (with the CRC fixed so validation past the
//! checksum is reached), and a deterministic corpus of random mutations and random blobs, each
//! of which must either be refused or parse into a model that runs without panicking.

mod common;

use common::mixed::mixed_blob;
use common::*;
use dt_runtime::format::{CONFIG_BYTES, ENTRY_BYTES, HEADER_BYTES};
use dt_runtime::{tensor_count, Global, Part};
use dt_runtime::{Encoding, Error, Model, Slot};

/// Rewrites the header's length and CRC so the payload's own validation is what answers.
fn fix_header(blob: &mut [u8]) {
    let len = (blob.len() - HEADER_BYTES) as u32;
    blob[8..12].copy_from_slice(&len.to_le_bytes());
    let crc = dt_runtime::crc32::crc32(&blob[HEADER_BYTES..]);
    blob[12..16].copy_from_slice(&crc.to_le_bytes());
}

/// Parses, and when that succeeds, runs the model on a context (must not panic either way).
fn exercise(blob: &[u8]) -> Result<(), Error> {
    let model = Model::parse(blob)?;
    let c = *model.config();
    let mut scratch = vec![0.0; model.scratch_len()];
    let mut action = vec![0.0; c.act_dim];
    let n = c.context.min(3);
    let ctx = Ctx {
        states: vec![0.5; n * c.state_dim],
        actions: vec![0.1; n * c.act_dim],
        returns_to_go: vec![10.0; n],
        timesteps: (0..n as u32)
            .map(|t| t.min(c.max_ep_len as u32 - 1))
            .collect(),
    };
    model.infer(&ctx.view(), &mut scratch, &mut action)
}

fn payload_offset_of_table(model: &Model<'_>) -> usize {
    let c = model.config();
    HEADER_BYTES + CONFIG_BYTES + 4 * c.n_layer + 4 * (2 * c.state_dim + 2 * c.act_dim)
}

/// Where `slot`'s table entry starts in a blob of [`wrapping_blob`]'s config (no parse).
fn payload_table_entry(blob: &[u8], slot: Slot) -> usize {
    let p = HEADER_BYTES;
    let u16_at = |at: usize| u16::from_le_bytes([blob[p + at], blob[p + at + 1]]) as usize;
    let (state_dim, act_dim, n_layer) = (u16_at(0), u16_at(2), u16_at(8));
    p + CONFIG_BYTES
        + 4 * n_layer
        + 4 * (2 * state_dim + 2 * act_dim)
        + slot.index(n_layer) * ENTRY_BYTES
}

fn entry_field(blob: &[u8], slot: Slot, field: usize) -> usize {
    let model = Model::parse(blob).unwrap();
    let n_layer = model.config().n_layer;
    payload_offset_of_table(&model) + slot.index(n_layer) * ENTRY_BYTES + field
}

#[test]
fn the_seed_blob_is_valid() {
    exercise(&mixed_blob()).unwrap();
}

#[test]
fn every_truncation_is_an_error() {
    let blob = mixed_blob();
    for len in 0..blob.len() {
        let err = Model::parse(&blob[..len]).unwrap_err();
        if len >= HEADER_BYTES {
            assert!(
                matches!(err, Error::LengthMismatch { .. }),
                "len {len}: {err}"
            );
        }
    }
    let mut longer = blob.clone();
    longer.push(0);
    assert!(matches!(
        Model::parse(&longer),
        Err(Error::LengthMismatch { .. })
    ));
}

#[test]
fn every_flipped_byte_is_an_error() {
    let blob = mixed_blob();
    for i in 0..blob.len() {
        for flip in [0x01u8, 0x80, 0xff] {
            let mut b = blob.clone();
            b[i] ^= flip;
            let err = Model::parse(&b).unwrap_err();
            let expected = match i {
                0..=5 => matches!(err, Error::BadMagic),
                6..=7 => matches!(err, Error::UnsupportedVersion(_)),
                8..=11 => matches!(err, Error::LengthMismatch { .. }),
                _ => matches!(err, Error::CrcMismatch { .. }),
            };
            assert!(expected, "byte {i} ^ {flip:#x}: {err}");
        }
    }
}

#[test]
fn each_field_edit_gets_its_own_error() {
    let blob = mixed_blob();
    let n_layer = tiny_config().n_layer;
    let edit = |at: usize, bytes: &[u8]| {
        let mut b = blob.clone();
        b[at..at + bytes.len()].copy_from_slice(bytes);
        fix_header(&mut b);
        Model::parse(&b).unwrap_err()
    };
    let p = HEADER_BYTES;
    assert_eq!(
        edit(p + 6, &0u16.to_le_bytes()),
        Error::BadConfig("hidden must be 1 to 4096")
    );
    assert_eq!(
        edit(p + 6, &9999u16.to_le_bytes()),
        Error::BadConfig("hidden must be 1 to 4096")
    );
    assert_eq!(
        edit(p + 16, &[7]),
        Error::BadConfig("unknown activation code")
    );
    assert_eq!(edit(p + 17, &[2]), Error::BadConfig("unknown flag bits"));
    // A return horizon needs format version 2, and must fit in an episode.
    assert_eq!(
        edit(p + 18, &7u16.to_le_bytes()),
        Error::BadConfig(
            "the return horizon does not match the format version (0 in version 1, above 0 in 2)"
        )
    );
    let mut v2 = blob.clone();
    v2[6..8].copy_from_slice(&2u16.to_le_bytes());
    v2[HEADER_BYTES + 18..HEADER_BYTES + 20].copy_from_slice(&7u16.to_le_bytes());
    fix_header(&mut v2);
    assert_eq!(Model::parse(&v2).unwrap().config().return_horizon, 7);
    v2[HEADER_BYTES + 18..HEADER_BYTES + 20].copy_from_slice(&51u16.to_le_bytes());
    fix_header(&mut v2);
    assert_eq!(
        Model::parse(&v2).unwrap_err(),
        Error::BadConfig("the return horizon is longer than max_ep_len")
    );
    v2[6..8].copy_from_slice(&3u16.to_le_bytes());
    assert_eq!(Model::parse(&v2).unwrap_err(), Error::UnsupportedVersion(3));
    assert!(matches!(
        edit(p + 24, &f32::NAN.to_le_bytes()),
        Error::BadNumber(_)
    ));
    assert!(matches!(
        edit(p + 24, &(-1.0f32).to_le_bytes()),
        Error::BadNumber(_)
    ));
    assert!(
        matches!(edit(p + 28, &99u32.to_le_bytes()), Error::TensorCount { expected, found: 99 } if expected == tensor_count(n_layer))
    );
    // The state std must be positive.
    assert!(matches!(
        edit(p + CONFIG_BYTES + 8 + 4 * 5, &0.0f32.to_le_bytes()),
        Error::BadNumber(_)
    ));
    // A layer record with more heads than fit.
    assert!(matches!(
        edit(p + CONFIG_BYTES, &9u16.to_le_bytes()),
        Error::BadConfig(_)
    ));

    let slot = Slot::Layer(0, Part::FcWeight);
    assert!(matches!(edit(entry_field(&blob, slot, 0), b"x"), Error::TensorName(s) if s == slot));
    assert!(
        matches!(edit(entry_field(&blob, slot, 48), &[5]), Error::UnknownEncoding { tensor, code: 5 } if tensor == slot)
    );
    assert!(matches!(
        edit(entry_field(&blob, slot, 49), &[9]),
        Error::BadQuantization { .. }
    ));
    assert!(matches!(
        edit(entry_field(&blob, slot, 52), &[0, 0]),
        Error::BadQuantization { .. }
    ));
    assert!(
        matches!(edit(entry_field(&blob, slot, 56), &25u32.to_le_bytes()), Error::BadShape { tensor, .. } if tensor == slot)
    );
    assert!(
        matches!(edit(entry_field(&blob, slot, 68), &u32::MAX.to_le_bytes()), Error::DataOutOfBounds(s) if s == slot)
    );
    assert!(
        matches!(edit(entry_field(&blob, slot, 72), &1u32.to_le_bytes()), Error::DataLength { tensor, .. } if tensor == slot)
    );
    let sparse = Slot::Global(Global::ActionWeight);
    assert!(matches!(
        edit(entry_field(&blob, sparse, 64), &1u32.to_le_bytes()),
        Error::BadQuantization { .. }
    ));
}

#[test]
fn non_finite_weights_are_refused() {
    let mut w = common::mixed::mixed_weights();
    let i = Slot::Global(Global::EmbedLnBias).index(tiny_config().n_layer);
    let b = blob(&w, common::mixed::mixed_encoding);
    let model = Model::parse(&b).unwrap();
    let t = model.tensor(Slot::Global(Global::EmbedLnBias)).unwrap();
    assert_eq!(t.rows() * t.cols(), w.tensors[i].2.len());
    // Write a NaN straight into the stored f32 bytes of embed_ln.bias.
    let at = entry_field(&b, Slot::Global(Global::EmbedLnBias), 68);
    let offset = u32::from_le_bytes(b[at..at + 4].try_into().unwrap()) as usize;
    let data_start = payload_offset_of_table(&model) + tensor_count(2) * ENTRY_BYTES;
    let mut bad = b.clone();
    bad[data_start + offset..data_start + offset + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    fix_header(&mut bad);
    assert_eq!(
        Model::parse(&bad).unwrap_err(),
        Error::NonFinite(Slot::Global(Global::EmbedLnBias))
    );
    w.tensors[i].2[0] = f32::INFINITY;
    let n_layer = tiny_config().n_layer;
    let err = dt_runtime::writer::encode_tensor(&w.tensors[i].2, 1, 16, dt_runtime::Encoding::F32);
    assert!(err.is_err(), "the writer refuses it too ({n_layer} blocks)");
}

#[test]
fn mutation_corpus_never_panics() {
    let seed_blob = mixed_blob();
    let mut rng = Rng::new(2026);
    let (mut refused, mut accepted) = (0, 0);
    for round in 0..4000 {
        let mut b = seed_blob.clone();
        let edits = 1 + (rng.next_u64() % 4) as usize;
        for _ in 0..edits {
            // Mostly the config, layer records and table, where the parser's logic is.
            let span = if round % 4 == 0 {
                b.len()
            } else {
                (HEADER_BYTES + 1200).min(b.len())
            };
            let at = HEADER_BYTES + (rng.next_u64() as usize) % (span - HEADER_BYTES);
            b[at] = match rng.next_u64() % 4 {
                0 => 0,
                1 => 0xff,
                2 => b[at].wrapping_add(1),
                _ => rng.next_u64() as u8,
            };
        }
        if round % 7 == 0 {
            let keep = HEADER_BYTES + (rng.next_u64() as usize) % (b.len() - HEADER_BYTES);
            b.truncate(keep);
        }
        fix_header(&mut b);
        match exercise(&b) {
            Ok(()) => accepted += 1,
            Err(_) => refused += 1,
        }
    }
    assert!(
        refused > 1000 && accepted > 100,
        "refused {refused}, accepted {accepted}"
    );
}

#[test]
fn random_blobs_never_panic() {
    let mut rng = Rng::new(7);
    for len in 0..600 {
        let mut b: Vec<u8> = (0..len + HEADER_BYTES)
            .map(|_| rng.next_u64() as u8)
            .collect();
        b[..6].copy_from_slice(b"TINYDT");
        b[6..8].copy_from_slice(&1u16.to_le_bytes());
        // Plausible small config values so parsing goes deeper than the first check.
        if len >= CONFIG_BYTES {
            for k in 0..6 {
                let v = 1 + (rng.next_u64() % 6) as u16;
                b[HEADER_BYTES + 2 * k..HEADER_BYTES + 2 * k + 2].copy_from_slice(&v.to_le_bytes());
            }
        }
        fix_header(&mut b);
        assert!(exercise(&b).is_err());
    }
}

/// A valid blob (hidden 4096, max_ep_len 1) whose timestep embedding is then made to claim
/// `[2^20, 4096]` stored as `encoding`, with a stored count and data length of 0: 2^32
/// elements, which wrap to 0 in a 32-bit `usize`. The CRC is fixed, so only the parser's
/// arithmetic stands between it and an out-of-bounds read on the first act.
fn wrapping_blob(encoding: [u8; 4]) -> Vec<u8> {
    let mut config = tiny_config();
    config.hidden = 4096;
    config.n_layer = 1;
    config.max_ep_len = 1;
    let weights = random_weights(config, uniform_layers(&config, 1, 8), 1);
    let int1 = Encoding::quant(
        1,
        dt_runtime::Scheme::Symmetric,
        dt_runtime::Granularity::Tensor,
    );
    let mut b = blob(&weights, |slot| {
        if slot.is_linear_weight() {
            int1
        } else {
            Encoding::F32
        }
    });
    let slot = Slot::Global(Global::TimestepEmbedding);
    let at = |field| entry_field(&b, slot, field);
    let (enc, rows, stored, len) = (at(48), at(56), at(64), at(72));
    let p = HEADER_BYTES;
    b[p + 12..p + 16].copy_from_slice(&(1u32 << 20).to_le_bytes());
    b[enc..enc + 4].copy_from_slice(&encoding);
    b[rows..rows + 4].copy_from_slice(&(1u32 << 20).to_le_bytes());
    b[stored..stored + 4].copy_from_slice(&0u32.to_le_bytes());
    b[len..len + 4].copy_from_slice(&0u32.to_le_bytes());
    fix_header(&mut b);
    b
}

#[test]
fn a_shape_that_wraps_a_32_bit_usize_is_refused() {
    // f32, sparse f32 (a 2^29-byte mask that wraps too), int4 per group of 32.
    // (The group size, at 52, is 32 in the last.)
    for encoding in [[0, 0, 0, 0], [0x80, 0, 0, 0], [2, 4, 0, 2]] {
        let mut b = wrapping_blob(encoding);
        if encoding[3] == 2 {
            let at = payload_table_entry(&b, Slot::Global(Global::TimestepEmbedding)) + 52;
            b[at..at + 2].copy_from_slice(&32u16.to_le_bytes());
            fix_header(&mut b);
        }
        let err = exercise(&b).unwrap_err();
        if usize::BITS == 32 {
            assert!(matches!(err, Error::TooLarge(_)), "{encoding:?}: {err}");
        }
    }
}
