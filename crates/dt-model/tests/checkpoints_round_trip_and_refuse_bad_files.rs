//! Checkpoints: save → load is exact and byte-deterministic; bad files are refused with the
//! tensor or field named; transformers-style files (no tinydt metadata) load with identity
//! normalisation.

use dt_model::config_path;
use dt_model::{Checkpoint, DtConfig, ModelError, Normalization};

fn tiny() -> DtConfig {
    DtConfig {
        context: 3,
        hidden: 16,
        n_layer: 1,
        n_head: 2,
        mlp: 32,
        max_ep_len: 50,
        ..DtConfig::quick()
    }
}

fn norm(cfg: &DtConfig) -> Normalization {
    Normalization {
        state_mean: vec![0.1; cfg.state_dim],
        state_std: vec![2.0; cfg.state_dim],
        action_offset: vec![0.2; cfg.act_dim],
        action_scale: vec![1.5; cfg.act_dim],
        return_scale: 30.0,
        return_horizon: 25,
    }
}

fn dir(name: &str) -> std::path::PathBuf {
    let d = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn save_then_load_is_exact_and_deterministic() {
    let cfg = tiny();
    let ck = Checkpoint::init(&cfg, norm(&cfg), 7).unwrap();
    assert_eq!(
        ck.weights,
        Checkpoint::init(&cfg, norm(&cfg), 7).unwrap().weights,
        "seeded init"
    );
    let d = dir("round_trip");
    let path = d.join("model.safetensors");
    ck.save(&path).unwrap();
    assert!(config_path(&path).exists());
    let back = Checkpoint::load(&path).unwrap();
    assert_eq!(back.config, cfg);
    assert_eq!(back.normalization, ck.normalization);
    assert_eq!(back.weights, ck.weights);
    assert_eq!(
        back.to_safetensors().unwrap(),
        std::fs::read(&path).unwrap()
    );
    let ctx = dt_runtime::Context {
        states: &[0.3; 17],
        actions: &[],
        returns_to_go: &[10.0],
        timesteps: &[0],
    };
    let a = ck.model().unwrap().act(&ck.normalization, &ctx).unwrap();
    assert_eq!(
        a,
        back.model()
            .unwrap()
            .act(&back.normalization, &ctx)
            .unwrap()
    );
    let partials = dt_files::partials_in(&d).unwrap();
    assert!(partials.is_empty(), "{partials:?}");
}

#[test]
fn missing_and_misshaped_tensors_are_named() {
    let cfg = tiny();
    let mut ck = Checkpoint::init(&cfg, norm(&cfg), 1).unwrap();
    ck.weights.remove("encoder.h.0.mlp.c_fc.bias");
    let err = Checkpoint::from_safetensors(&ck.to_safetensors().unwrap(), None).unwrap_err();
    assert!(
        matches!(&err, ModelError::MissingTensor(n) if n == "encoder.h.0.mlp.c_fc.bias"),
        "{err}"
    );

    let mut ck = Checkpoint::init(&cfg, norm(&cfg), 1).unwrap();
    let p = ck.weights.get_mut("embed_state.weight").unwrap();
    p.shape = vec![17, 16];
    let err = Checkpoint::from_safetensors(&ck.to_safetensors().unwrap(), None).unwrap_err();
    assert!(err.to_string().contains("embed_state.weight"), "{err}");

    let mut ck = Checkpoint::init(&cfg, norm(&cfg), 1).unwrap();
    ck.weights.get_mut("embed_ln.bias").unwrap().data[3] = f32::NAN;
    let err = Checkpoint::from_safetensors(&ck.to_safetensors().unwrap(), None).unwrap_err();
    assert!(
        matches!(&err, ModelError::NonFinite(n) if n == "embed_ln.bias"),
        "{err}"
    );
}

#[test]
fn truncated_and_foreign_files_are_refused() {
    let cfg = tiny();
    let bytes = Checkpoint::init(&cfg, norm(&cfg), 2)
        .unwrap()
        .to_safetensors()
        .unwrap();
    for cut in [0, 7, 8, 100, bytes.len() / 2, bytes.len() - 1] {
        let err = Checkpoint::from_safetensors(&bytes[..cut], None).unwrap_err();
        assert!(
            matches!(err, ModelError::Safetensors(_)),
            "cut {cut}: {err}"
        );
    }
    assert!(Checkpoint::from_safetensors(b"TINYDT\x01\x00 not safetensors", None).is_err());
}

#[test]
fn a_config_json_that_disagrees_is_refused() {
    let cfg = tiny();
    let ck = Checkpoint::init(&cfg, norm(&cfg), 3).unwrap();
    let mut json = cfg.to_hf_json();
    json["n_inner"] = 64.into();
    let err = Checkpoint::from_safetensors(&ck.to_safetensors().unwrap(), Some(&json)).unwrap_err();
    assert!(err.to_string().contains("disagrees"), "{err}");
}

#[test]
fn a_transformers_checkpoint_loads_with_identity_normalisation() {
    let cfg = tiny();
    let ck = Checkpoint::init(&cfg, norm(&cfg), 4).unwrap();
    // What transformers writes: the same tensors, metadata {"format": "pt"} only.
    let mut header = serde_json::Map::new();
    header.insert("__metadata__".into(), serde_json::json!({"format": "pt"}));
    let mut data = Vec::new();
    for (name, p) in &ck.weights {
        let start = data.len();
        for v in &p.data {
            data.extend_from_slice(&v.to_le_bytes());
        }
        header.insert(name.clone(), serde_json::json!({"dtype": "F32", "shape": p.shape, "data_offsets": [start, data.len()]}));
    }
    let header = serde_json::to_vec(&serde_json::Value::Object(header)).unwrap();
    let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
    bytes.extend(header);
    bytes.extend(data);
    let err = Checkpoint::from_safetensors(&bytes, None).unwrap_err();
    assert!(err.to_string().contains("config.json"), "{err}");
    let back = Checkpoint::from_safetensors(&bytes, Some(&cfg.to_hf_json())).unwrap();
    assert_eq!(
        back.normalization,
        Normalization::identity(cfg.state_dim, cfg.act_dim)
    );
    assert_eq!(back.weights, ck.weights);
}

#[test]
fn bad_contexts_are_errors_not_panics() {
    let cfg = tiny();
    let ck = Checkpoint::init(&cfg, norm(&cfg), 5).unwrap();
    let m = ck.model().unwrap();
    let n = &ck.normalization;
    let ok = dt_runtime::Context {
        states: &[0.0; 17],
        actions: &[],
        returns_to_go: &[1.0],
        timesteps: &[0],
    };
    assert!(m.act(n, &ok).is_ok());
    assert!(m
        .act(
            n,
            &dt_runtime::Context {
                states: &[0.0; 16],
                ..ok
            }
        )
        .is_err());
    assert!(m
        .act(
            n,
            &dt_runtime::Context {
                timesteps: &[50],
                ..ok
            }
        )
        .is_err());
    assert!(m
        .act(
            n,
            &dt_runtime::Context {
                returns_to_go: &[f32::NAN],
                ..ok
            }
        )
        .is_err());
    assert!(m
        .act(
            n,
            &dt_runtime::Context {
                returns_to_go: &[],
                states: &[],
                timesteps: &[],
                ..ok
            }
        )
        .is_err());
}

#[test]
fn writers_of_the_same_file_at_once_all_succeed() {
    // As the board's two students, training side by side, both write their folder's
    // config.json: each writer renames a whole file of its own into place.
    let path = dir("same_file").join("config.json");
    std::thread::scope(|s| {
        for t in 0..8u8 {
            let path = &path;
            s.spawn(move || {
                for _ in 0..50 {
                    dt_model::write_atomic(path, &[t; 64]).unwrap();
                }
            });
        }
    });
    let bytes = std::fs::read(&path).unwrap();
    assert!(bytes.len() == 64 && bytes.iter().all(|b| *b == bytes[0]));
}
