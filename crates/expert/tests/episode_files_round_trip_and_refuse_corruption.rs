//! Demonstration files: collect → read back is exact; the same seed gives the same bytes on
//! any thread count; truncated, corrupted and foreign files are refused by name.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use dt_expert::{collect, episodes_in, read_episode, read_episode_file, CollectConfig, OnBadFile};
use dt_sim::{run_episode, Env, EnvConfig, RobotModel, BITTLE_URDF};

fn dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn short_env() -> EnvConfig {
    EnvConfig::default().with_max_steps(60)
}

fn config(episodes: usize, threads: usize) -> CollectConfig {
    CollectConfig {
        episodes,
        seed: 5,
        threads,
        ..CollectConfig::default()
    }
}

fn run(name: &str, episodes: usize, threads: usize) -> PathBuf {
    let d = dir(name);
    let model = Arc::new(RobotModel::bittle());
    collect(
        &model,
        &short_env(),
        BITTLE_URDF,
        &config(episodes, threads),
        &d,
        &|_| {},
    )
    .unwrap();
    d
}

#[test]
fn read_back_is_exactly_what_the_episode_produced() {
    let d = run("round_trip", 2, 1);
    let model = Arc::new(RobotModel::bittle());
    let cfg = config(2, 1);
    for index in 0..2 {
        let t = read_episode_file(&d.join(dt_expert::episode_file_name(index))).unwrap();
        // The same episode again, recorded in memory.
        let mut env = Env::new(model.clone(), short_env()).unwrap();
        let command = cfg.command(index);
        let mut expert = dt_expert::episode_expert(&model, &short_env(), &cfg, index).unwrap();
        let mut states = Vec::new();
        let mut actions = Vec::new();
        let mut rewards = Vec::new();
        let r = run_episode(&mut env, &mut expert, index, command.seed, &mut |_, tr| {
            states.push(*tr.state);
            actions.push(*tr.action);
            rewards.push(tr.step.reward);
        })
        .unwrap();
        assert_eq!(t.trajectory.states, states.concat());
        assert_eq!(t.trajectory.actions, actions.concat());
        assert_eq!(t.trajectory.rewards, rewards);
        assert_eq!(t.meta.length, r.length);
        assert_eq!(t.meta.episode_return, r.episode_return);
        assert_eq!(t.meta.gait, command.gait.kind.name());
    }
    let index = dt_expert::DatasetIndex::read(&d).unwrap();
    assert_eq!(index.count, 2);
    assert_eq!(index.episodes.len(), 2);
    assert_eq!(index.episodes[1].file, dt_expert::episode_file_name(1));
    assert!(std::fs::read_dir(&d).unwrap().all(|e| !e
        .unwrap()
        .path()
        .to_string_lossy()
        .ends_with(".partial")));
}

#[test]
fn same_seed_same_bytes_on_any_thread_count() {
    let (a, b) = (run("det_one", 3, 1), run("det_two", 3, 2));
    for name in [
        "episode-000000.mcap",
        "episode-000001.mcap",
        "episode-000002.mcap",
        "dataset.json",
    ] {
        let (x, y) = (
            std::fs::read(a.join(name)).unwrap(),
            std::fs::read(b.join(name)).unwrap(),
        );
        assert!(x == y, "{name} differs between 1 and 2 threads");
    }
}

#[test]
fn truncated_corrupted_and_foreign_files_are_refused_by_name() {
    let d = run("corrupt", 1, 1);
    let path = d.join("episode-000000.mcap");
    let bytes = std::fs::read(&path).unwrap();
    assert!(read_episode(&bytes, "good.mcap").is_ok());
    for cut in [
        0,
        7,
        100,
        bytes.len() / 3,
        bytes.len() / 2,
        bytes.len() - 9,
        bytes.len() - 1,
    ] {
        let err = read_episode(&bytes[..cut], "cut.mcap")
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("cut.mcap: "), "{err}");
    }
    // Flip bytes inside the data section (message payloads live in CRC-checked chunks).
    let mut refused = 0;
    for at in (200..bytes.len() / 2).step_by(bytes.len() / 40) {
        let mut b = bytes.clone();
        b[at] ^= 0x20;
        match read_episode(&b, "flip.mcap") {
            Err(e) => {
                assert!(e.to_string().starts_with("flip.mcap: "));
                refused += 1;
            }
            Ok(t) => panic!(
                "a flipped byte at {at} was read as {} steps",
                t.trajectory.len()
            ),
        }
    }
    assert!(refused > 10);
    // Anywhere in the file: a flipped byte is refused, or (outside what the reader uses, the
    // summary's statistics say) the episode reads back unchanged; never wrong data, never a crash.
    let original = read_episode(&bytes, "good.mcap").unwrap();
    for at in (8..bytes.len()).step_by(97) {
        let mut b = bytes.clone();
        b[at] ^= 0x01;
        if let Ok(t) = read_episode(&b, "any.mcap") {
            assert_eq!(t, original, "byte {at}");
        }
    }
    assert!(read_episode(b"PK\x03\x04 not mcap at all", "foreign.mcap")
        .unwrap_err()
        .to_string()
        .contains("not an MCAP file"));

    // A directory with a bad file: skipped and reported, or refused.
    let mixed = dir("mixed");
    std::fs::create_dir_all(&mixed).unwrap();
    std::fs::copy(&path, mixed.join("episode-000000.mcap")).unwrap();
    std::fs::write(mixed.join("episode-000001.mcap"), &bytes[..bytes.len() / 2]).unwrap();
    let mut skipped = Vec::new();
    let ok: Vec<_> = episodes_in(&mixed, OnBadFile::Skip, |e| skipped.push(e.to_string()))
        .unwrap()
        .collect();
    assert_eq!(ok.len(), 1);
    assert!(ok[0].is_ok());
    assert_eq!(skipped.len(), 1);
    assert!(skipped[0].contains("episode-000001.mcap"), "{skipped:?}");
    let refused: Vec<_> = episodes_in(&mixed, OnBadFile::Refuse, |_| {})
        .unwrap()
        .collect();
    assert_eq!(refused.len(), 2);
    assert!(refused[1].is_err());
}

/// `bytes` with one top-level record inserted right after the header record.
fn with_record_after_header(bytes: &[u8], opcode: u8, body: &[u8]) -> Vec<u8> {
    let header_len = u64::from_le_bytes(bytes[9..17].try_into().unwrap()) as usize;
    let at = 8 + 1 + 8 + header_len;
    let mut out = bytes[..at].to_vec();
    out.push(opcode);
    out.extend((body.len() as u64).to_le_bytes());
    out.extend(body);
    out.extend(&bytes[at..]);
    out
}

#[test]
fn hostile_top_level_records_are_refused_and_skipped_never_a_panic() {
    let d = run("hostile-records", 1, 1);
    let path = d.join("episode-000000.mcap");
    let bytes = std::fs::read(&path).unwrap();
    // A top-level attachment of 32–35 bytes (no CRC covers it): mcap 0.26's reader panics
    // slicing its body (checked against the reader before this one).
    for len in 32..36 {
        let b = with_record_after_header(&bytes, 0x09, &vec![0; len]);
        let err = read_episode(&b, "short.mcap").unwrap_err().to_string();
        assert!(
            err.starts_with("short.mcap: ") && err.contains("attachment"),
            "{err}"
        );
    }
    // A schema whose name claims 4 GiB: refused before anything is reserved for it.
    let mut schema = vec![9, 0];
    schema.extend(u32::MAX.to_le_bytes());
    let b = with_record_after_header(&bytes, 0x03, &schema);
    let err = read_episode(&b, "huge.mcap").unwrap_err().to_string();
    assert!(err.contains("claims 4294967295 bytes"), "{err}");
    // In a directory, the bad file is skipped and the good one read.
    let mixed = dir("hostile-mixed");
    std::fs::create_dir_all(&mixed).unwrap();
    std::fs::copy(&path, mixed.join("episode-000000.mcap")).unwrap();
    std::fs::write(
        mixed.join("episode-000001.mcap"),
        with_record_after_header(&bytes, 0x09, &[0; 33]),
    )
    .unwrap();
    let mut skipped = Vec::new();
    let ok: Vec<_> = episodes_in(&mixed, OnBadFile::Skip, |e| skipped.push(e.to_string()))
        .unwrap()
        .collect();
    assert_eq!((ok.len(), skipped.len()), (1, 1), "{skipped:?}");
}
