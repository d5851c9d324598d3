//! Training works end to end on small fixed data: the loss of a tiny decision transformer
//! (and of the BC baseline) goes to near zero, the same seed gives the same weights, and a
//! run stopped, saved and resumed ends bit for bit where the uninterrupted run does.

use dt_model::{
    BcCheckpoint, BcConfig, Checkpoint, Dataset, DtConfig, TrainConfig, Trainer, Trajectory,
};

fn tiny() -> DtConfig {
    DtConfig {
        state_dim: 3,
        act_dim: 2,
        context: 4,
        hidden: 16,
        n_layer: 1,
        n_head: 2,
        mlp: 32,
        max_ep_len: 64,
        dropout: 0.0,
        ..DtConfig::quick()
    }
}

/// Two short episodes whose actions are a fixed function of the state and time.
fn data() -> Dataset {
    let traj = |phase: f32| {
        let n = 12;
        let mut states = Vec::new();
        let mut actions = Vec::new();
        for t in 0..n {
            let x = (t as f32 * 0.5 + phase).sin();
            states.extend([x, (t as f32 * 0.3).cos(), phase]);
            actions.extend([0.6 * x, -0.4 * x + 0.2 * phase]);
        }
        Trajectory {
            states,
            actions,
            rewards: (0..n).map(|t| 1.0 + 0.1 * t as f32 + phase).collect(),
        }
    };
    Dataset::new(vec![traj(0.0), traj(1.0)], 3, 2).unwrap()
}

/// The data and its normalisation.
fn normalized_data() -> (Dataset, dt_model::Normalization) {
    let d = data();
    let norm = d.normalization(0, 1000);
    (d, norm)
}

/// The data, its normalisation and a fresh decision transformer from `seed`.
fn start(seed: u64) -> (Dataset, dt_model::Normalization, Checkpoint) {
    let (d, norm) = normalized_data();
    let init = Checkpoint::init(&tiny(), norm.clone(), seed).unwrap();
    (d, norm, init)
}

fn schedule(steps: usize) -> TrainConfig {
    TrainConfig {
        steps,
        batch_size: 16,
        lr: 3e-3,
        warmup_steps: 10,
        grad_clip: 1.0,
        weight_decay: 0.0,
        seed: 5,
        final_lr_fraction: 1.0,
    }
}

#[test]
fn a_tiny_decision_transformer_overfits_a_fixed_dataset() {
    let (d, norm, init) = start(1);
    let mut t = Trainer::new(init, norm, schedule(400)).unwrap();
    while !t.is_done() {
        t.step(&d).unwrap();
    }
    let log = t.log();
    let first = log[..10].iter().map(|p| p.loss).sum::<f32>() / 10.0;
    let last = log[log.len() - 10..].iter().map(|p| p.loss).sum::<f32>() / 10.0;
    assert!(last < 2e-3, "final loss {last} (first {first})");
    assert!(last < first / 50.0, "final loss {last} vs first {first}");
}

#[test]
fn the_bc_baseline_overfits_a_fixed_dataset() {
    let (d, norm) = normalized_data();
    let cfg = BcConfig {
        state_dim: 3,
        act_dim: 2,
        history: 3,
        hidden: 32,
        n_layer: 2,
        dropout: 0.0,
    };
    let init = BcCheckpoint::init(&cfg, norm.clone(), 1).unwrap();
    let mut t = Trainer::new(init, norm, schedule(400)).unwrap();
    while !t.is_done() {
        t.step(&d).unwrap();
    }
    let last = t.log().last().unwrap().loss;
    assert!(last < 2e-3, "final BC loss {last}");
}

#[test]
fn a_resumed_run_ends_where_the_uninterrupted_one_does() {
    let (d, norm) = normalized_data();
    let cfg = DtConfig {
        dropout: 0.1,
        ..tiny()
    };
    let init = Checkpoint::init(&cfg, norm.clone(), 2).unwrap();
    let run = |steps: usize| {
        let mut t = Trainer::new(init.clone(), norm.clone(), schedule(steps)).unwrap();
        while !t.is_done() {
            t.step(&d).unwrap();
        }
        t
    };
    let straight = run(30);
    assert_eq!(
        straight.weights().unwrap(),
        run(30).weights().unwrap(),
        "same seed, same weights"
    );

    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("resume");
    std::fs::create_dir_all(&dir).unwrap();
    let state = dir.join("state.safetensors");
    run(12).save_state(&state).unwrap();
    let mut resumed = Trainer::resume(init.clone(), norm.clone(), schedule(30), &state).unwrap();
    assert_eq!(resumed.step_count(), 12);
    while !resumed.is_done() {
        resumed.step(&d).unwrap();
    }
    assert_eq!(resumed.weights().unwrap(), straight.weights().unwrap());
    assert_eq!(resumed.log(), straight.log());

    // With a decaying rate (a cosine to a tenth over the 30 steps), a run stopped at step 12
    // and resumed lands where the straight run does.
    let decaying = TrainConfig {
        final_lr_fraction: 0.1,
        ..schedule(30)
    };
    let mut t = Trainer::new(init.clone(), norm.clone(), decaying.clone()).unwrap();
    let mut straight_decay = Trainer::new(init.clone(), norm.clone(), decaying.clone()).unwrap();
    while !straight_decay.is_done() {
        straight_decay.step(&d).unwrap();
    }
    for _ in 0..12 {
        t.step(&d).unwrap();
    }
    t.save_state(&state).unwrap();
    let mut resumed = Trainer::resume(init.clone(), norm.clone(), decaying, &state).unwrap();
    while !resumed.is_done() {
        resumed.step(&d).unwrap();
    }
    assert_eq!(
        resumed.weights().unwrap(),
        straight_decay.weights().unwrap()
    );
    assert_ne!(
        straight_decay.weights().unwrap(),
        straight.weights().unwrap()
    );

    // Another learning rate is another run: refused, naming what was saved.
    let other = TrainConfig {
        lr: 1e-2,
        ..schedule(30)
    };
    let e = Trainer::resume(init, norm, other, &state).unwrap_err();
    assert!(
        e.to_string().contains("only the step count may change"),
        "{e}"
    );
}

#[test]
fn the_thread_count_does_not_change_the_weights() {
    // One thread runs the batch's shards one after the other, two side by side (where the
    // machine has two cores); with dropout on, each shard draws its own mask either way.
    let (d, norm) = normalized_data();
    let cfg = DtConfig {
        dropout: 0.1,
        ..tiny()
    };
    let init = Checkpoint::init(&cfg, norm.clone(), 4).unwrap();
    let run = |threads: usize| {
        let mut t = Trainer::new(init.clone(), norm.clone(), schedule(20)).unwrap();
        t.set_threads(threads);
        while !t.is_done() {
            t.step(&d).unwrap();
        }
        (t.weights().unwrap(), t.log().to_vec())
    };
    let one = run(1);
    assert_eq!(one, run(2));
    assert_eq!(one, run(0));
}

#[test]
fn a_diverging_run_stops_with_an_error() {
    let (d, norm, init) = start(1);
    let cfg = TrainConfig {
        lr: 1e30,
        warmup_steps: 0,
        ..schedule(50)
    };
    let mut t = Trainer::new(init, norm, cfg).unwrap();
    let e = (0..50).find_map(|_| t.step(&d).err());
    assert!(
        matches!(e, Some(dt_model::ModelError::Diverged { .. })),
        "{e:?}"
    );
}

#[test]
fn masks_hold_pruned_weights_at_zero_and_a_transform_is_seen_by_the_forward_pass() {
    let (d, norm, init) = start(4);
    let name = "encoder.h.0.mlp.c_fc.weight".to_string();
    let n = init.weights[&name].data.len();
    let mask: Vec<f32> = (0..n).map(|i| (i % 3 != 0) as u8 as f32).collect();
    let mut masks = std::collections::BTreeMap::new();
    masks.insert(name.clone(), mask.clone());
    let mut t = Trainer::new(init.clone(), norm.clone(), schedule(20)).unwrap();
    t.hold_masks(&masks).unwrap();
    while !t.is_done() {
        t.step(&d).unwrap();
    }
    let w = t.weights().unwrap();
    for (v, m) in w[&name].data.iter().zip(&mask) {
        if *m == 0.0 {
            assert_eq!(*v, 0.0);
        }
    }
    assert!(w[&name]
        .data
        .iter()
        .zip(&mask)
        .any(|(v, m)| *m == 1.0 && *v != init.weights[&name].data[0]));

    // An identity transform changes nothing; a transform the forward pass sees changes the
    // loss, while the update still lands on the untransformed weights.
    let run = |f: Option<dt_model::WeightTransform>| {
        let mut t = Trainer::new(init.clone(), norm.clone(), schedule(5)).unwrap();
        if let Some(f) = f {
            t.train_through(f);
        }
        while !t.is_done() {
            t.step(&d).unwrap();
        }
        (t.weights().unwrap(), t.log()[0].loss)
    };
    let (plain, loss) = run(None);
    let (same, same_loss) = run(Some(Box::new(|w| Ok(w.clone()))));
    assert_eq!(plain, same);
    assert_eq!(loss, same_loss);
    let (_, halved_loss) = run(Some(Box::new(|w| {
        let mut w = w.clone();
        for p in w.values_mut() {
            p.data.iter_mut().for_each(|v| *v *= 0.5);
        }
        Ok(w)
    })));
    assert_ne!(loss, halved_loss);
}
