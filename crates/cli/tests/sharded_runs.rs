//! `--shard I/N|auto`: shards of `collect`, `eval` and the pipeline give exactly the unsharded
//! run, and the deploy/ job files run them.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use common::{fails_with, ok_text, tinydt, workdir};

const BIN: &str = env!("CARGO_BIN_EXE_tinydt");

fn run_with_env(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(BIN);
    c.args(args);
    for var in [
        "SLURM_ARRAY_TASK_ID",
        "SLURM_ARRAY_TASK_COUNT",
        "SLURM_ARRAY_TASK_MIN",
        "JOB_COMPLETION_INDEX",
    ] {
        c.env_remove(var);
    }
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().unwrap()
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_file())
        .map(|e| {
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn sharded_collect_writes_the_unsharded_files_byte_for_byte() {
    let root = workdir("shard-collect");
    let (whole, shards) = (root.join("whole"), root.join("shards"));
    let base = ["collect", "--episodes", "5", "--seed", "3"];
    let out = |d: &PathBuf| d.to_str().unwrap().to_string();
    ok_text(&tinydt(&[&base[..], &["--out", &out(&whole)]].concat()));
    // Out of order, into one directory; the last one writes dataset.json.
    for shard in ["2/3", "0/3"] {
        let o = tinydt(&[&base[..], &["--out", &out(&shards), "--shard", shard]].concat());
        ok_text(&o);
        assert!(
            !shards.join("dataset.json").exists(),
            "written before every shard is in"
        );
    }
    let last = tinydt(&[&base[..], &["--out", &out(&shards), "--shard", "1/3"]].concat());
    ok_text(&last);
    assert!(String::from_utf8_lossy(&last.stderr).contains("shard 1/3: episodes 2–3"));
    assert_eq!(files(&whole), files(&shards));
    // --index rebuilds it from the shards' records.
    std::fs::remove_file(shards.join("dataset.json")).unwrap();
    ok_text(&tinydt(&["collect", "--out", &out(&shards), "--index"]));
    assert_eq!(files(&whole), files(&shards));
    // A missing shard: --index says so and writes nothing.
    let part = shards.join(".shards").join("collect-1-of-3.json");
    std::fs::remove_file(&part).unwrap();
    std::fs::remove_file(shards.join("dataset.json")).unwrap();
    fails_with(
        &tinydt(&["collect", "--out", &out(&shards), "--index"]),
        "2 of 5 episodes",
    );
    assert!(!shards.join("dataset.json").exists());
}

/// Runs `base` as shards 0..n of n, each writing `dir/STEM{i}.json`; returns the parts' paths.
/// `dir/{stem}{i}.json`, as an argument.
fn part_path(dir: &Path, stem: &str, i: usize) -> String {
    dir.join(format!("{stem}{i}.json"))
        .to_str()
        .unwrap()
        .to_string()
}

fn shard_parts(base: &[&str], n: usize, dir: &Path, stem: &str) -> Vec<String> {
    (0..n)
        .map(|i| {
            let part = part_path(dir, stem, i);
            let shard = format!("{i}/{n}");
            ok_text(&tinydt(
                &[base, &["--shard", &shard, "--out", &part]].concat(),
            ));
            part
        })
        .collect()
}

#[test]
fn merged_eval_shards_print_what_the_unsharded_eval_prints() {
    let root = workdir("shard-eval");
    let base = ["eval", "--policy", "trot", "--episodes", "7", "--seed", "5"];
    let whole = ok_text(&tinydt(&[&base[..], &["--json"]].concat()));
    let part = |i: usize| part_path(&root, "p", i);
    shard_parts(&base, 3, &root, "p");
    let merged = ok_text(&tinydt(&[
        "eval",
        "--merge",
        &part(2),
        &part(0),
        &part(1),
        "--json",
    ]));
    assert_eq!(whole, merged);
    // Missing, repeated and foreign parts are refused.
    fails_with(
        &tinydt(&["eval", "--merge", &part(0), &part(2)]),
        "episodes 3–4 before its own are in no part",
    );
    fails_with(
        &tinydt(&["eval", "--merge", &part(0), &part(0), &part(1), &part(2)]),
        "both have episode 0",
    );
    let other = root.join("other.json").to_str().unwrap().to_string();
    ok_text(&tinydt(&[
        "eval",
        "--policy",
        "trot",
        "--episodes",
        "7",
        "--seed",
        "6",
        "--shard",
        "1/3",
        "--out",
        &other,
    ]));
    fails_with(
        &tinydt(&["eval", "--merge", &part(0), &other, &part(2)]),
        "parts of different runs",
    );
    // Bad shard specifications: one line, nothing written.
    fails_with(
        &tinydt(&[&base[..], &["--shard", "3/3", "--out", &part(9)]].concat()),
        "must be below 3",
    );
    fails_with(
        &run_with_env(
            &[&base[..], &["--shard", "auto", "--out", &part(9)]].concat(),
            &[],
        ),
        "no job array here",
    );
    fails_with(
        &tinydt(&[&base[..], &["--shard", "1/3"]].concat()),
        "--shard and --out",
    );
    assert!(!Path::new(&part(9)).exists());
}

#[test]
fn shard_auto_reads_slurm_and_kubernetes_indices() {
    let root = workdir("shard-auto");
    let base = ["eval", "--policy", "stand", "--episodes", "6", "--json"];
    let slurm = root.join("slurm.json");
    ok_text(&run_with_env(
        &[
            &base[..],
            &["--shard", "auto", "--out", slurm.to_str().unwrap()],
        ]
        .concat(),
        &[
            ("SLURM_ARRAY_TASK_ID", "3"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
        ],
    ));
    let part: serde_json::Value = serde_json::from_slice(&std::fs::read(&slurm).unwrap()).unwrap();
    assert_eq!(part["shard"], serde_json::json!([2, 3]));
    assert_eq!(part["range"], serde_json::json!([4, 6]));
    let k8s = root.join("k8s.json");
    ok_text(&run_with_env(
        &[
            &base[..],
            &[
                "--shard",
                "auto",
                "--shard-count",
                "4",
                "--out",
                k8s.to_str().unwrap(),
            ],
        ]
        .concat(),
        &[("JOB_COMPLETION_INDEX", "0")],
    ));
    let part: serde_json::Value = serde_json::from_slice(&std::fs::read(&k8s).unwrap()).unwrap();
    assert_eq!(part["shard"], serde_json::json!([0, 4]));
    fails_with(
        &run_with_env(
            &[&base[..], &["--shard", "auto", "--out", "x.json"]].concat(),
            &[("JOB_COMPLETION_INDEX", "0")],
        ),
        "--shard-count",
    );
}

#[test]
fn the_slurm_script_runs_an_array_and_its_merge() {
    let root = workdir("shard-slurm-script");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/slurm/eval-array.sh");
    let out = root.join("parts");
    let whole = ok_text(&tinydt(&[
        "eval",
        "--policy",
        "trot",
        "--episodes",
        "5",
        "--seed",
        "2",
        "--json",
    ]));
    // The array's tasks as Slurm starts them (`--array=1-2`), then the merge job.
    for task in ["1", "2"] {
        let o = Command::new("bash")
            .arg(&script)
            .args(["trot", out.to_str().unwrap(), "5", "2"])
            .env("TINYDT", BIN)
            .env("SLURM_ARRAY_TASK_ID", task)
            .env("SLURM_ARRAY_TASK_COUNT", "2")
            .env("SLURM_ARRAY_TASK_MIN", "1")
            .output()
            .unwrap();
        ok_text(&o);
    }
    let merged = Command::new("bash")
        .arg(&script)
        .args(["--merge", out.to_str().unwrap()])
        .env("TINYDT", BIN)
        .output()
        .unwrap();
    assert_eq!(ok_text(&merged), whole);
    assert_eq!(
        std::fs::read_to_string(out.join("eval.json")).unwrap(),
        whole
    );
    // The Kubernetes Job's shard count is its completions.
    let job = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/kubernetes/eval-indexed-job.yaml"),
    )
    .unwrap();
    let completions = job
        .lines()
        .find_map(|l| l.trim().strip_prefix("completions: "))
        .unwrap();
    assert!(
        job.contains(&format!("--shard-count {completions}")),
        "{completions}"
    );
}

const MINI: &str = "gait_episodes = 1\ndemos = 3\ntrain_steps = 8\neval_episodes = 3\nbits = [4]\n\
                    heldout_episodes = 1\nsweep_targets = 2\nsweep_episodes = 1\n";

fn eval_summaries(run: &Path) -> Vec<(String, serde_json::Value)> {
    let mut v: Vec<_> = std::fs::read_dir(run.join("eval"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
        .map(|e| {
            let j: serde_json::Value =
                serde_json::from_slice(&std::fs::read(e.path()).unwrap()).unwrap();
            let key = e.file_name().to_string_lossy().into_owned();
            (key, j.get("summary").cloned().unwrap_or(j))
        })
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

#[test]
fn pipeline_shards_of_collect_and_evaluate_give_the_unsharded_run() {
    let root = workdir("shard-pipeline");
    let config = root.join("mini.toml");
    std::fs::write(&config, MINI).unwrap();
    let cfg = config.to_str().unwrap();
    let (whole, sharded) = (root.join("whole"), root.join("sharded"));
    let (w, s) = (whole.to_str().unwrap(), sharded.to_str().unwrap());
    ok_text(&tinydt(&["pipeline", "--config", cfg, "--out", w]));
    // A shard needs the stages before it done.
    fails_with(
        &tinydt(&[
            "pipeline", "--config", cfg, "--out", s, "--stage", "collect", "--shard", "0/2",
        ]),
        "run `tinydt pipeline --stage gaits`",
    );
    ok_text(&tinydt(&[
        "pipeline", "--config", cfg, "--out", s, "--stage", "gaits",
    ]));
    for shard in ["1/2", "0/2"] {
        ok_text(&tinydt(&[
            "pipeline", "--config", cfg, "--out", s, "--stage", "collect", "--shard", shard,
        ]));
    }
    // The collect stage takes the shards' demonstrations instead of collecting again.
    let compress = tinydt(&[
        "pipeline", "--config", cfg, "--out", s, "--stage", "compress",
    ]);
    ok_text(&compress);
    let err = String::from_utf8_lossy(&compress.stderr);
    assert!(
        err.contains("demonstrations collected by shards: picked up"),
        "{err}"
    );
    for shard in ["0/2", "1/2"] {
        ok_text(&tinydt(&[
            "pipeline", "--config", cfg, "--out", s, "--stage", "evaluate", "--shard", shard,
        ]));
    }
    let last = tinydt(&["pipeline", "--config", cfg, "--out", s]);
    ok_text(&last);
    let err = String::from_utf8_lossy(&last.stderr);
    assert!(err.contains("collect: up to date"), "{err}");
    assert!(
        err.contains("fp32: evaluated by shards, picked up"),
        "{err}"
    );
    for f in ["demos/dataset.json", "heldout/dataset.json"] {
        assert_eq!(
            std::fs::read(whole.join(f)).unwrap(),
            std::fs::read(sharded.join(f)).unwrap(),
            "{f}"
        );
    }
    assert_eq!(eval_summaries(&whole), eval_summaries(&sharded));
    fails_with(
        &tinydt(&["pipeline", "--config", cfg, "--out", s, "--shard", "0/2"]),
        "add --stage collect or --stage evaluate",
    );
}

#[test]
fn merged_gaits_shards_print_what_the_unsharded_gaits_prints() {
    let root = workdir("shard-gaits");
    let base = ["gaits", "--episodes", "3", "--seed", "1"];
    let whole = ok_text(&tinydt(&[&base[..], &["--json"]].concat()));
    let part = |i: usize| part_path(&root, "g", i);
    shard_parts(&base, 2, &root, "g");
    assert_eq!(
        ok_text(&tinydt(&["gaits", "--merge", &part(1), &part(0), "--json"])),
        whole
    );
    fails_with(
        &tinydt(&["gaits", "--merge", &part(1)]),
        "episodes 0–1 before its own are in no part",
    );
    // A part holding one gait's episode twice and another's not at all (the same count) is
    // refused (a count alone let it through: checked against the old merge).
    let mut doctored: serde_json::Value =
        serde_json::from_slice(&std::fs::read(part(0)).unwrap()).unwrap();
    let outcomes = doctored["outcomes"].as_array_mut().unwrap();
    let gait = outcomes[0]["gait"].clone();
    let other = outcomes.iter().position(|o| o["gait"] != gait).unwrap();
    let mut twin = outcomes[0].clone();
    twin["index"] = outcomes[other]["index"].clone();
    if outcomes
        .iter()
        .any(|o| o["gait"] == gait && o["index"] == twin["index"])
    {
        twin["index"] = outcomes[0]["index"].clone();
    }
    outcomes[other] = twin;
    std::fs::write(part(0), serde_json::to_vec(&doctored).unwrap()).unwrap();
    fails_with(
        &tinydt(&["gaits", "--merge", &part(0), &part(1)]),
        "each once",
    );
}

#[test]
fn collect_shards_of_another_robot_or_a_doctored_record_are_refused() {
    let root = workdir("shard-collect-hostile");
    let dir = root.join("demos");
    let out = dir.to_str().unwrap();
    let base = ["collect", "--episodes", "4", "--seed", "3", "--out", out];
    ok_text(&tinydt(&[&base[..], &["--shard", "0/2"]].concat()));
    // The other half on another robot: not part of this run, and nothing is indexed (the old
    // pickup compared only the collect options and wrote a dataset of two robots).
    let o = tinydt(&[&base[..], &["--shard", "1/2", "--servo", "realistic"]].concat());
    fails_with(&o, "robots differ");
    assert!(!dir.join("dataset.json").exists());
    std::fs::remove_file(dir.join(".shards").join("collect-1-of-2.json")).unwrap();
    // A record claiming 10^15 episodes: refused by what it holds, not sized by the claim
    // (the old index allocated a slot per claimed episode, and died).
    let part = dir.join(".shards").join("collect-0-of-2.json");
    let mut doctored: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&part).unwrap()).unwrap();
    doctored["config"]["episodes"] = serde_json::json!(1_000_000_000_000_000u64);
    std::fs::write(&part, serde_json::to_vec(&doctored).unwrap()).unwrap();
    fails_with(
        &tinydt(&["collect", "--out", out, "--index"]),
        "not its shard's share",
    );
    assert!(!dir.join("dataset.json").exists());
}

/// Starts `tinydt ARGS` in the background.
fn spawn(args: &[String]) -> std::process::Child {
    Command::new(BIN)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// SIGKILLs `child` after `after`, unless it finished; whether it was killed.
fn kill_after(child: &mut std::process::Child, after: Duration) -> bool {
    let start = std::time::Instant::now();
    while start.elapsed() < after {
        if child.try_wait().unwrap().is_some() {
            return false;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let _ = child.kill();
    let _ = child.wait();
    true
}

/// The files of `dir` that are results (not a killed writer's `.partial`).
fn results_in(dir: &Path) -> Vec<(String, Vec<u8>)> {
    files(dir)
        .into_iter()
        .filter(|(name, _)| !name.ends_with(".partial"))
        .collect()
}

#[test]
fn shards_running_at_once_and_killed_mid_run_leave_exact_results_or_a_refusal() {
    let root = workdir("shard-kill");
    let (whole, shards) = (root.join("whole"), root.join("shards"));
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let base: Vec<String> = [
        "collect",
        "--episodes",
        "8",
        "--seed",
        "4",
        "--threads",
        "1",
    ]
    .map(String::from)
    .to_vec();
    ok_text(&tinydt(
        &[base.clone(), vec!["--out".into(), s(&whole)]]
            .concat()
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    ));
    let expected: std::collections::BTreeMap<_, _> = files(&whole).into_iter().collect();
    let shard_args = |i: usize| {
        [
            base.clone(),
            vec![
                "--out".into(),
                s(&shards),
                "--shard".into(),
                format!("{i}/4"),
            ],
        ]
        .concat()
    };
    // Four shards at once into one folder; two are killed part way (SIGKILL), at times that
    // land inside episodes and inside their writes on different runs.
    let mut children: Vec<_> = (0..4).map(|i| spawn(&shard_args(i))).collect();
    let mut killed = Vec::new();
    for (i, child) in children.iter_mut().enumerate() {
        if i % 2 == 1 && kill_after(child, Duration::from_millis(150 + 170 * i as u64)) {
            killed.push(i);
        }
    }
    for child in &mut children {
        let _ = child.wait();
    }
    // Each shard takes about 0.7 s alone, so the kills land inside their work.
    assert!(!killed.is_empty(), "every shard finished before its kill");
    // What survived is exact: every result file is the unsharded run's, byte for byte.
    for (name, bytes) in results_in(&shards) {
        assert_eq!(
            Some(&bytes),
            expected.get(&name),
            "{name} differs from the unsharded run's"
        );
    }
    if !killed.is_empty() {
        assert!(
            !shards.join("dataset.json").exists(),
            "indexed without every shard"
        );
        fails_with(
            &tinydt(&["collect", "--out", &s(&shards), "--index"]),
            "are in no shard's record yet",
        );
    }
    // The killed shards run again: the folder is the unsharded run's (their leftovers are only
    // `.partial` files).
    for i in &killed {
        let args = shard_args(*i);
        ok_text(&tinydt(
            &args.iter().map(String::as_str).collect::<Vec<_>>(),
        ));
    }
    assert_eq!(results_in(&shards), files(&whole));

    // Evaluation shards at once, writing their parts into one folder; one killed.
    let parts = root.join("parts");
    std::fs::create_dir_all(&parts).unwrap();
    let eval = [
        "eval",
        "--policy",
        "trot",
        "--episodes",
        "6",
        "--seed",
        "2",
        "--threads",
        "1",
    ];
    let whole_eval = ok_text(&tinydt(&[&eval[..], &["--json"]].concat()));
    let part = |i: usize| s(&parts.join(format!("p{i}.json")));
    let eval_args = |i: usize| {
        [
            &eval[..],
            &["--shard", &format!("{i}/3"), "--out", &part(i)],
        ]
        .concat()
        .iter()
        .map(|a| a.to_string())
        .collect::<Vec<_>>()
    };
    let mut children: Vec<_> = (0..3).map(|i| spawn(&eval_args(i))).collect();
    let was_killed = kill_after(&mut children[1], Duration::from_millis(200));
    for child in &mut children {
        let _ = child.wait();
    }
    let merge = |ps: &[String]| {
        let mut args = vec!["eval".to_string(), "--merge".into()];
        args.extend(ps.iter().cloned());
        args.push("--json".into());
        tinydt(&args.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let all = [part(0), part(1), part(2)];
    if was_killed {
        assert!(
            !Path::new(&part(1)).exists(),
            "a killed shard's part is in place"
        );
        fails_with(&merge(&all), "p1.json");
        let args = eval_args(1);
        ok_text(&tinydt(
            &args.iter().map(String::as_str).collect::<Vec<_>>(),
        ));
    }
    assert_eq!(ok_text(&merge(&all)), whole_eval);
}

/// A single-node Slurm of our own (slurmctld and slurmd in the foreground on their own ports
/// and folders), killed when dropped.
struct Slurm {
    daemons: Vec<std::process::Child>,
    conf: PathBuf,
}

impl Drop for Slurm {
    fn drop(&mut self) {
        for d in &mut self.daemons {
            let _ = d.kill();
            let _ = d.wait();
        }
    }
}

fn on_path(program: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {program}")])
        .output()
        .is_ok_and(|o| o.status.success())
}

fn munge_works() -> bool {
    Command::new("sh")
        .args(["-c", "munge -n | unmunge"])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Starts Slurm in `dir`, or says why it cannot.
fn start_slurm(dir: &Path) -> Result<Slurm, String> {
    for p in ["slurmctld", "slurmd", "sbatch", "sinfo", "munged", "munge"] {
        if !on_path(p) {
            return Err(format!(
                "{p} is not installed (Debian: slurm-wlm, munge; .ci/run installs them)"
            ));
        }
    }
    if !munge_works() {
        // munged refuses to run as root without --force; its key comes with the package, its
        // socket and log folders may not exist in a container without an init system.
        for d in ["/run/munge", "/var/log/munge", "/var/lib/munge"] {
            let _ = std::fs::create_dir_all(d);
        }
        let _ = Command::new("munged").arg("--force").output();
        std::thread::sleep(Duration::from_millis(500));
        if !munge_works() {
            return Err("munged does not start (Slurm authenticates through it)".into());
        }
    }
    let host = String::from_utf8(
        Command::new("hostname")
            .output()
            .map_err(|e| e.to_string())?
            .stdout,
    )
    .map_err(|e| e.to_string())?
    .trim()
    .to_string();
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let d = dir.display();
    let conf = dir.join("slurm.conf");
    std::fs::create_dir_all(dir.join("spool")).unwrap();
    std::fs::create_dir_all(dir.join("state")).unwrap();
    std::fs::write(
        &conf,
        format!(
            "ClusterName=tinydt\nSlurmctldHost={host}\nSlurmUser=root\nAuthType=auth/munge\n\
             SlurmctldPort=16917\nSlurmdPort=16918\nProctrackType=proctrack/linuxproc\n\
             TaskPlugin=task/none\nSelectType=select/cons_tres\nSelectTypeParameters=CR_Core\n\
             MpiDefault=none\nReturnToService=2\nJobCompType=jobcomp/none\n\
             SlurmctldPidFile={d}/ctld.pid\nSlurmdPidFile={d}/d.pid\nSlurmdSpoolDir={d}/spool\n\
             StateSaveLocation={d}/state\nSlurmctldLogFile={d}/ctld.log\nSlurmdLogFile={d}/d.log\n\
             NodeName={host} CPUs={cpus} State=UNKNOWN\n\
             PartitionName=test Nodes=ALL Default=YES MaxTime=INFINITE State=UP\n"
        ),
    )
    .unwrap();
    let mut slurm = Slurm {
        daemons: Vec::new(),
        conf: conf.clone(),
    };
    for daemon in ["slurmctld", "slurmd"] {
        let child = Command::new(daemon)
            .args(["-D", "-f"])
            .arg(&conf)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| format!("{daemon}: {e}"))?;
        slurm.daemons.push(child);
        std::thread::sleep(Duration::from_millis(700));
    }
    for _ in 0..60 {
        let state = Command::new("sinfo")
            .args(["-h", "-o", "%t"])
            .env("SLURM_CONF", &conf)
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
            .unwrap_or_default();
        if state == "idle" {
            return Ok(slurm);
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    Err(format!(
        "the node did not come up idle (see {d}/ctld.log and {d}/d.log)"
    ))
}

#[test]
fn a_real_slurm_job_array_and_its_merge_give_the_unsharded_eval() {
    let root = workdir("slurm-real");
    let slurm = match start_slurm(&root.join("slurm")) {
        Ok(s) => s,
        Err(why) => {
            eprintln!(
                "SKIPPED a_real_slurm_job_array_and_its_merge_give_the_unsharded_eval: {why}"
            );
            return;
        }
    };
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/slurm/eval-array.sh");
    let out = root.join("out");
    let sbatch = |args: &[&str]| {
        let o = Command::new("sbatch")
            .arg("--parsable")
            .args(args)
            .env("SLURM_CONF", &slurm.conf)
            .env("TINYDT", BIN)
            .current_dir(&root)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "sbatch: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8(o.stdout).unwrap().trim().to_string()
    };
    let array = sbatch(&[
        "--array=1-3",
        "--cpus-per-task=1",
        script.to_str().unwrap(),
        "trot",
        out.to_str().unwrap(),
        "7",
        "2",
    ]);
    sbatch(&[
        &format!("--dependency=afterok:{array}"),
        script.to_str().unwrap(),
        "--merge",
        out.to_str().unwrap(),
    ]);
    let merged = out.join("eval.json");
    let t = std::time::Instant::now();
    while !merged.exists() {
        assert!(
            t.elapsed() < Duration::from_secs(180),
            "the jobs did not finish (logs in {})",
            root.display()
        );
        std::thread::sleep(Duration::from_millis(250));
    }
    let whole = ok_text(&tinydt(&[
        "eval",
        "--policy",
        "trot",
        "--episodes",
        "7",
        "--seed",
        "2",
        "--json",
    ]));
    assert_eq!(std::fs::read_to_string(&merged).unwrap(), whole);
    for task in 1..=3 {
        assert!(out.join(format!("part-{task}.json")).is_file());
    }
}
