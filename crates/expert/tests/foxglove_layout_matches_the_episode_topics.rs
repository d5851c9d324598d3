//! The shipped Foxglove layout plots fields our episode files have, by name, and follows a
//! frame the `/tf` topic publishes; the messages use Foxglove's exact field layout.

use std::path::Path;
use std::sync::Arc;

use dt_expert::{collect, CollectConfig};
use dt_sim::{EnvConfig, RobotModel, BITTLE_URDF};
use serde_json::Value;

fn episode(name: &str) -> Vec<u8> {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    let model = Arc::new(RobotModel::bittle());
    let env = EnvConfig::default().with_max_steps(20);
    let cfg = CollectConfig {
        episodes: 1,
        ..CollectConfig::default()
    };
    collect(&model, &env, BITTLE_URDF, &cfg, &d, &|_| {}).unwrap();
    std::fs::read(d.join("episode-000000.mcap")).unwrap()
}

fn first_message(bytes: &[u8], topic: &str) -> Value {
    for m in mcap::MessageStream::new(bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == topic {
            return serde_json::from_slice(&m.data).unwrap();
        }
    }
    panic!("no message on {topic}");
}

#[test]
fn every_plot_path_resolves_to_a_number() {
    let layout: Value =
        serde_json::from_str(include_str!("../../../assets/foxglove-layout.json")).unwrap();
    let bytes = episode("layout_plots");
    let mut n = 0;
    for (id, panel) in layout["configById"].as_object().unwrap() {
        for path in panel["paths"].as_array().into_iter().flatten() {
            let p = path["value"].as_str().unwrap();
            let (topic, fields) = p.split_once('.').unwrap();
            let mut v = first_message(&bytes, topic);
            for f in fields.split('.') {
                v = v[f].clone();
            }
            assert!(v.is_number(), "{id}: {p} is not a number in the episode");
            n += 1;
        }
    }
    assert!(n >= 16, "{n} plotted fields");
}

#[test]
fn tf_has_foxglove_fields_and_the_followed_frame() {
    let layout: Value =
        serde_json::from_str(include_str!("../../../assets/foxglove-layout.json")).unwrap();
    let follow = layout["configById"]["3D!bittle"]["followTf"]
        .as_str()
        .unwrap();
    let bytes = episode("layout_tf");
    let tf = first_message(&bytes, "/tf");
    let transforms = tf["transforms"].as_array().unwrap();
    assert_eq!(transforms.len(), 9, "the base and 8 joints");
    for t in transforms {
        for k in [
            "timestamp",
            "parent_frame_id",
            "child_frame_id",
            "translation",
            "rotation",
        ] {
            assert!(!t[k].is_null(), "{k} missing in {t}");
        }
        assert!(t["timestamp"]["sec"].is_u64() && t["timestamp"]["nsec"].is_u64());
        for k in ["x", "y", "z", "w"] {
            assert!(t["rotation"][k].is_number());
        }
    }
    assert!(transforms.iter().any(|t| t["child_frame_id"] == follow));
    let urdf = first_message(&bytes, "/robot_description");
    assert!(urdf["data"].as_str().unwrap().contains("<robot"));
}
