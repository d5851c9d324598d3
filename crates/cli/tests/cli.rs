//! The `tinydt` binary as a user runs it.

mod common;

use common::tinydt;

#[test]
fn eval_json_prints_the_statistics_object() {
    let out = tinydt(&["eval", "--policy", "stand", "--episodes", "2", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in ["reward", "length", "forward_speed"] {
        for stat in ["n", "mean", "std", "median", "p25", "p75", "min", "max"] {
            assert!(v[key][stat].is_number(), "{key}.{stat} missing in {v}");
        }
    }
    assert_eq!(v["reward"]["n"], 2);
    assert!(v["fall_rate"].is_number());
}

#[test]
fn eval_gives_the_same_numbers_on_one_thread_and_two() {
    let run = |threads| common::eval_json("trot", &["--episodes", "3", "--threads", threads]);
    assert_eq!(run("1"), run("2"));
}

/// Runs `tinydt eval --policy stand` on a URDF with the given text, in a scratch folder.
fn eval_with_urdf(name: &str, text: &str) -> std::process::Output {
    let dir = std::env::temp_dir().join(format!("tinydt-cli-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    let out = tinydt(&[
        "eval",
        "--policy",
        "stand",
        "--urdf",
        path.to_str().unwrap(),
    ]);
    std::fs::remove_dir_all(&dir).ok();
    out
}

#[test]
fn a_bad_urdf_gives_one_line_naming_the_file_and_a_non_zero_exit() {
    let out = eval_with_urdf(
        "broken.urdf",
        "<robot name='x'><link name='a'/><joint name='j' type='revolute'><parent link='a'/><child link='b'/></joint></robot>",
    );
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("broken.urdf") && err.contains("'b'"), "{err}");
    assert!(out.stdout.is_empty());
}

#[test]
fn a_urdf_without_the_bittle_joints_is_refused_by_name() {
    let out = eval_with_urdf(
        "arm.urdf",
        include_str!("../../sim/tests/fixtures/rrbot.urdf"),
    );
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("lf_shoulder_joint"), "{err}");
}

#[test]
fn nonsense_arguments_are_refused() {
    assert!(!tinydt(&["eval", "--policy", "dance"]).status.success());
    assert!(!tinydt(&["eval", "--policy", "stand", "--episodes", "0"])
        .status
        .success());
    assert!(!tinydt(&["eval", "--policy", "stand", "--servo", "soft"])
        .status
        .success());
    let out = tinydt(&["bench", "sim", "--seconds", "0"]);
    assert_eq!(out.status.code(), Some(1));
}

#[test]
fn bench_sim_json_reports_steps_per_second() {
    let out = tinydt(&["bench", "sim", "--seconds", "0.2", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["physics_steps_per_sec"].as_f64().unwrap() > 0.0);
    assert!(v["control_steps_per_sec"].as_f64().unwrap() > 0.0);
    assert_eq!(v["threads"], 1);
}
