//! dt-sim and MuJoCo agree on the experts' own gaits: `tinydt collect` writes a trot and a walk
//! with the realistic servos (no randomisation, no noise, 0.2 m/s), and
//! `tests/mujoco/crosscheck.py` replays their joint targets open loop in MuJoCo on the same
//! URDF and settings. Both engines must move the same way at a speed within 0.8–1.25x of each
//! other, and neither may fall. Without python3's `mujoco`, `mcap` and `numpy` the test says so
//! and skips (.ci/run installs them).

mod common;

use std::process::Command;

use common::{ok, tinydt, workdir};

fn python_has_mujoco() -> bool {
    Command::new("python3")
        .args(["-c", "import mujoco, mcap, numpy"])
        .output()
        .is_ok_and(|o| o.status.success())
}

#[test]
fn the_experts_gaits_move_alike_in_dt_sim_and_mujoco() {
    if !python_has_mujoco() {
        eprintln!(
            "SKIPPED the_experts_gaits_move_alike_in_dt_sim_and_mujoco: python3 lacks mujoco, \
             mcap or numpy (pip install mujoco mcap numpy)"
        );
        return;
    }
    let d = workdir("mujoco_agreement");
    let mut files = Vec::new();
    for gait in ["trot", "walk"] {
        let out = d.join(gait);
        ok(&tinydt(&[
            "collect",
            "--episodes",
            "1",
            "--gaits",
            gait,
            "--servo",
            "realistic",
            "--no-randomization",
            "--noise",
            "0",
            "--segments",
            "none",
            "--velocity",
            "0.2..0.2",
            "--out",
            out.to_str().unwrap(),
            "--json",
        ]));
        files.push(out.join("episode-000000.mcap"));
    }
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/mujoco/crosscheck.py"
    );
    let out = Command::new("python3")
        .arg(script)
        .arg("replay")
        .args(&files)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "crosscheck failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let reports: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(reports.len(), 2, "{text}");
    for r in &reports {
        let gait = r["gait"].as_str().unwrap();
        let ratio = r["speed_ratio_dt_sim_to_mujoco"]
            .as_f64()
            .unwrap_or(f64::NAN);
        assert_eq!(r["same_direction"], true, "{gait}: {r}");
        assert!(
            (0.8..=1.25).contains(&ratio),
            "{gait}: speed ratio {ratio}: {r}"
        );
        for engine in ["dt_sim", "mujoco"] {
            assert_eq!(r[engine]["fell"], false, "{gait}: {engine} fell: {r}");
            let v = r[engine]["forward_speed_m_s"].as_f64().unwrap();
            assert!(v > 0.03, "{gait}: {engine} barely moves ({v} m/s): {r}");
        }
    }
}
