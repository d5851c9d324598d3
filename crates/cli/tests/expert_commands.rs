//! `collect`, `inspect EPISODE.mcap`, `eval --policy expert` and `gaits` as a user runs them.

use std::path::Path;
mod common;

use common::{ok, tinydt};

#[test]
fn collect_then_inspect_an_episode() {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("cli_collect");
    let _ = std::fs::remove_dir_all(&d);
    let v = ok(&tinydt(&[
        "collect",
        "--episodes",
        "2",
        "--out",
        d.to_str().unwrap(),
        "--segments",
        "none",
        "--velocity",
        "0.1..0.2",
        "--json",
    ]));
    assert_eq!(v["episodes"], 2);
    let index: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(index["count"], 2);
    let ep = d.join("episode-000001.mcap");
    let info = ok(&tinydt(&["inspect", ep.to_str().unwrap(), "--json"]));
    assert_eq!(info["gait"], index["episodes"][1]["gait"]);
    assert_eq!(info["return"], index["episodes"][1]["return"]);
    assert!(info["topics"]
        .as_array()
        .unwrap()
        .iter()
        .any(|t| t["topic"] == "/tf" && t["schema"] == "foxglove.FrameTransforms"));

    let collect = |flag, value| {
        let out = d.to_str().unwrap();
        tinydt(&["collect", "--episodes", "1", "--out", out, flag, value])
    };
    common::fails(&collect("--gaits", "moonwalk"), "moonwalk");
    common::fails(&collect("--velocity", "0.1..0.2"), "--segments none");
    common::fails(&collect("--segments", "0..1"), "0..1");
    common::fails(&collect("--segments", "fast"), "fast");
    let cut = d.join("cut.mcap");
    let bytes = std::fs::read(&ep).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let bad = tinydt(&["inspect", cut.to_str().unwrap()]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("cut.mcap"));
}

#[test]
fn the_expert_is_a_builtin_policy() {
    let v = ok(&tinydt(&[
        "eval",
        "--policy",
        "expert",
        "--gait",
        "walk",
        "--episodes",
        "2",
        "--json",
    ]));
    assert_eq!(v["reward"]["n"], 2);
}
