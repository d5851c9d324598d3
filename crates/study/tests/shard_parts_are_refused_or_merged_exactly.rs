//! Fuzzing the shard part records (dt-fuzz, as the workspace's own fuzz tests do): `collect`'s
//! `.shards/collect-I-of-N.json`, `eval --shard`'s and `gaits --shard`'s parts, each valid and
//! then made hostile (counts of 10^15, negative and fractional numbers, wrong types, missing
//! and repeated fields and elements), read and merged as `--index` and `--merge` read them.
//! They must be refused with an error naming the file, or merged into a whole, exact run;
//! never a panic, never an allocation sized by a count the file claims.
//! `cargo test -p dt-study --test shard_parts_are_refused_or_merged_exactly` runs the CI budget;
//! the local million-case run adds `--release` and `-- --ignored`.

use std::path::{Path, PathBuf};

use dt_fuzz::{mutate_bytes, run, Budget, Counting, FnTarget, Rng, Target};
use serde_json::{json, Value};

#[global_allocator]
static ALLOCATOR: Counting = Counting;

const CORPUS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/fuzz-corpus");

fn meta(index: usize) -> dt_expert::EpisodeMeta {
    dt_expert::EpisodeMeta {
        index,
        seed: index as u64 * 7,
        gait: "trot".into(),
        velocity: 0.1,
        action_noise: 0.01,
        static_friction: 0.9,
        dynamic_friction: 0.8,
        episode_return: 12.5,
        length: 20,
        fell: false,
        forward_speed: 0.05,
        dt: 0.02,
    }
}

fn result(index: usize) -> dt_sim::EpisodeResult {
    dt_sim::EpisodeResult {
        index,
        seed: index as u64 * 3,
        episode_return: 40.0 + index as f64,
        length: 50,
        fell: index.is_multiple_of(3),
        distance: 0.2,
        forward_speed: 0.1,
        lateral_drift: 0.01,
        heading_change: 0.02,
        terms: Default::default(),
        gait: Default::default(),
        velocity_error: 0.0,
    }
}

/// Valid parts of one run (`kind` 0 collect, 1 eval, 2 gaits), split into `count` shards.
fn valid_parts(kind: usize, total: usize, count: usize) -> Vec<Value> {
    (0..count)
        .map(|index| {
            let shard = dt_eval::shard::Shard { index, count };
            let r = shard.range(total);
            let v = match kind {
                0 => serde_json::to_value(dt_eval::collect_parts::CollectPart {
                    config: dt_expert::CollectConfig {
                        episodes: total,
                        threads: 0,
                        ..Default::default()
                    },
                    robot: "0123456789abcdef".into(),
                    shard: [index, count],
                    range: [r.start, r.end],
                    episodes: r.map(meta).collect(),
                }),
                1 => serde_json::to_value(dt_eval::shard::EvalPart {
                    format: "tinydt eval part 1".into(),
                    policy: "trot".into(),
                    policy_digest: "builtin".into(),
                    run: json!({"gait": "trot", "env": {"max_steps": 50}}),
                    seed: 5,
                    episodes: total,
                    shard: [index, count],
                    range: [r.start, r.end],
                    results: r.map(result).collect(),
                }),
                _ => serde_json::to_value(dt_study::shards::GaitsPart {
                    run: json!({"robot_crc32": "00000000"}),
                    velocity: 0.1,
                    episodes: total,
                    seed: 1,
                    keep: 2,
                    range: [r.start, r.end],
                    outcomes: dt_expert::GaitKind::ALL
                        .iter()
                        .flat_map(|&gait| {
                            r.clone().map(move |index| dt_expert::GaitOutcome {
                                gait,
                                index,
                                fell: false,
                                roll_pitch_variance: 0.01,
                                episode_return: 30.0,
                                forward_speed: 0.05,
                                stride: 0.5,
                            })
                        })
                        .collect(),
                }),
            };
            v.expect("plain data serializes")
        })
        .collect()
}

/// A hostile JSON value.
fn hostile(rng: &mut Rng) -> Value {
    match rng.below(10) {
        0 => json!(1_000_000_000_000_000u64),
        1 => json!(u64::MAX),
        2 => json!(-1),
        3 => json!(0.5),
        4 => json!(null),
        5 => json!("7"),
        6 => json!([]),
        7 => json!({}),
        8 => json!(0),
        _ => json!(rng.hostile_u32()),
    }
}

/// Every path to a leaf (or container) of `v`.
fn paths(v: &Value, at: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    out.push(at.clone());
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                at.push(k.clone());
                paths(x, at, out);
                at.pop();
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate().take(8) {
                at.push(i.to_string());
                paths(x, at, out);
                at.pop();
            }
        }
        _ => {}
    }
}

fn at_path<'a>(v: &'a mut Value, path: &[String]) -> Option<&'a mut Value> {
    path.iter().try_fold(v, |v, k| match v {
        Value::Object(m) => m.get_mut(k),
        Value::Array(a) => k.parse::<usize>().ok().and_then(|i| a.get_mut(i)),
        _ => None,
    })
}

fn mutate_json(rng: &mut Rng, v: &mut Value) {
    let mut all = Vec::new();
    paths(v, &mut Vec::new(), &mut all);
    let path = all[rng.below(all.len())].clone();
    let (parent, key) = match path.split_last() {
        Some((k, p)) => (p.to_vec(), Some(k.clone())),
        None => (Vec::new(), None),
    };
    match rng.below(4) {
        0 | 1 => {
            if let Some(x) = at_path(v, &path) {
                *x = hostile(rng);
            }
        }
        2 => {
            // A field or an element removed.
            if let (Some(p), Some(k)) = (at_path(v, &parent), key) {
                match p {
                    Value::Object(m) => {
                        m.remove(&k);
                    }
                    Value::Array(a) => {
                        if let Ok(i) = k.parse::<usize>() {
                            if i < a.len() {
                                a.remove(i);
                            }
                        }
                    }
                    _ => {}
                }
            }
        }
        _ => {
            // An element repeated.
            if let (Some(Value::Array(a)), Some(k)) = (at_path(v, &parent), key) {
                if let Some(x) = k.parse::<usize>().ok().and_then(|i| a.get(i).cloned()) {
                    a.push(x);
                }
            }
        }
    }
}

/// A case: the kind, then each part's bytes, `\0`-separated.
fn part_case(rng: &mut Rng) -> Vec<u8> {
    let kind = rng.below(3);
    let total = 1 + rng.below(6);
    let count = 1 + rng.below(3);
    let mut parts = valid_parts(kind, total, count);
    for _ in 0..rng.below(3) {
        let i = rng.below(parts.len());
        mutate_json(rng, &mut parts[i]);
    }
    let mut out = vec![kind as u8];
    for (i, p) in parts.iter().enumerate() {
        let mut bytes = serde_json::to_vec(p).expect("a value serializes");
        if rng.chance(0.1) {
            mutate_bytes(rng, &mut bytes);
        }
        if i > 0 {
            out.push(0);
        }
        out.extend(bytes.into_iter().filter(|&b| b != 0));
    }
    out
}

/// A folder of this thread's own for the case's files.
fn scratch() -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "tinydt-fuzz-parts-{}-{:?}",
        std::process::id(),
        std::thread::current().id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(d.join(".shards")).expect("a scratch folder");
    d
}

fn named(e: &dyn std::error::Error, dir: &Path) -> Result<(), String> {
    let text = dt_study::error_line(e);
    if text.contains(&dir.display().to_string()) {
        Ok(())
    } else {
        Err(format!("an error that names no file: {text}"))
    }
}

fn part_check(bytes: &[u8]) -> Result<(), String> {
    let Some((&kind, rest)) = bytes.split_first() else {
        return Ok(());
    };
    let dir = scratch();
    let files: Vec<PathBuf> = rest
        .split(|&b| b == 0)
        .enumerate()
        .map(|(i, part)| {
            let path = match kind % 3 {
                0 => dir.join(".shards").join(format!("collect-{i}.json")),
                _ => dir.join(format!("part{i}.json")),
            };
            std::fs::write(&path, part).expect("scratch is writable");
            path
        })
        .collect();
    let outcome = match kind % 3 {
        0 => {
            // Episode files for every index a record may name, so a whole run indexes.
            for i in 0..8 {
                std::fs::write(dir.join(dt_expert::episode_file_name(i)), b"").expect("scratch");
            }
            match dt_eval::collect_parts::index_from_parts(&dir) {
                Ok(status) if status.missing == 0 => {
                    let index = dt_expert::DatasetIndex::read(&dir).map_err(|e| e.to_string())?;
                    if index.episodes.len() != status.config.episodes {
                        return Err("an index that is not the whole run".into());
                    }
                    Ok(())
                }
                Ok(_) => Ok(()),
                Err(e) => named(&e, &dir),
            }
        }
        1 => match dt_study::shards::merge_eval(&files) {
            Ok((_, results)) => {
                let exact = results.iter().enumerate().all(|(i, r)| r.index == i);
                exact
                    .then_some(())
                    .ok_or_else(|| "a merge out of order or with gaps".into())
            }
            Err(e) => named(&e, &dir),
        },
        _ => match dt_study::shards::merge_gaits(&files) {
            Ok((cfg, outcomes)) => {
                let whole = outcomes.len() == dt_expert::GaitKind::ALL.len() * cfg.episodes;
                whole
                    .then_some(())
                    .ok_or_else(|| "a merge that is not every gait's every episode".into())
            }
            Err(e) if files.is_empty() => named(&e, &dir),
            Err(_) => Ok(()),
        },
    };
    let _ = std::fs::remove_dir_all(&dir);
    outcome
}

fn parts_target() -> FnTarget {
    // serde_json reads a record into values about its own size; a count it claims sizes
    // nothing.
    Target {
        name: "shard-parts",
        factor: 16,
        slack: 1 << 16,
        generate: part_case,
        check: part_check,
    }
}

#[test]
fn fuzz_shard_part_records_are_refused_or_merged_exactly() {
    run(
        &parts_target(),
        Path::new(CORPUS),
        Budget {
            cases: 4_000,
            seed: 0,
        },
        2,
    );
}

#[test]
#[ignore = "the local million-case run: cargo test --release -p dt-study --test shard_parts_are_refused_or_merged_exactly -- --ignored"]
fn fuzz_shard_part_records_a_million_cases() {
    run(&parts_target(), Path::new(CORPUS), Budget::LOCAL, 2);
}
