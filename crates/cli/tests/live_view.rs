//! `--live`: a real Foxglove WebSocket client (Foxglove's `@foxglove/ws-protocol` from npm,
//! `tests/foxglove/live_client.mjs`) subscribes to a running `tinydt eval` and receives the
//! episode files' topics.

mod common;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use common::{drive_command, fails_with, tinydt, workdir, Emulated};

const BIN: &str = env!("CARGO_BIN_EXE_tinydt");

fn have(program: &str) -> bool {
    Command::new(program)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

/// The client's folder for `test` with its npm packages installed; `None` (the skip said on
/// stderr, with why) where they cannot be.
fn client_for(test: &str, name: &str) -> Option<std::path::PathBuf> {
    client(name)
        .map_err(|why| eprintln!("SKIPPED {test}: {why}"))
        .ok()
}

/// The client's folder with its npm packages installed, or why not.
fn client(name: &str) -> Result<std::path::PathBuf, String> {
    if !have("node") || !have("npm") {
        return Err("node and npm are not on PATH (.ci/run installs them)".into());
    }
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/foxglove");
    let dir = workdir(name);
    for f in ["package.json", "package-lock.json", "live_client.mjs"] {
        std::fs::copy(src.join(f), dir.join(f)).map_err(|e| format!("{f}: {e}"))?;
    }
    let out = Command::new("npm")
        .args(["ci", "--no-audit", "--no-fund", "--loglevel=error"])
        .current_dir(&dir)
        .output()
        .map_err(|e| e.to_string())?;
    if !out.status.success() {
        return Err(format!(
            "npm ci failed (no access to the npm registry?): {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    Ok(dir)
}

#[test]
fn a_foxglove_client_receives_tf_and_steps_while_eval_runs() {
    let Some(dir) = client_for(
        "a_foxglove_client_receives_tf_and_steps_while_eval_runs",
        "live-client-eval",
    ) else {
        return;
    };
    let mut eval = Command::new(BIN);
    eval.args([
        "eval",
        "--policy",
        "trot",
        "--episodes",
        "1",
        "--live",
        "127.0.0.1:0",
        "--realtime",
        "--json",
    ]);
    let got = watch(eval, "/tf,/dt/step,/bittle/joints", &dir);
    // Every topic of an episode file, with its schema.
    let advertised = got["advertised"].as_array().unwrap();
    for (topic, schema) in dt_expert::SCHEMAS {
        assert!(
            advertised.iter().any(|c| c["topic"] == topic
                && c["schemaName"] == schema
                && c["encoding"] == "json"
                && c["schemaEncoding"] == "jsonschema"),
            "{topic} not advertised: {advertised:?}"
        );
    }
    assert!(got["counts"]["/tf"].as_u64().unwrap() >= 10);
    let step = &got["first"]["/dt/step"];
    assert_eq!(step["state"].as_array().unwrap().len(), 17, "{step}");
    assert_eq!(step["action"].as_array().unwrap().len(), 8, "{step}");
    let tf = &got["first"]["/tf"]["transforms"];
    assert_eq!(tf[0]["parent_frame_id"], "world", "{tf}");
}

/// Starts `command` (stdout dropped) with its stderr's lines sent, as they come, to the
/// receiver.
fn spawn_reading_stderr(
    mut command: Command,
) -> (std::process::Child, std::sync::mpsc::Receiver<String>) {
    let mut child = command
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    (child, rx)
}

/// The `host:port` of the first `ws://` address among `lines` (waiting up to 30 s a line).
fn live_address(lines: &std::sync::mpsc::Receiver<String>) -> String {
    loop {
        let line = lines
            .recv_timeout(Duration::from_secs(30))
            .expect("the command prints its live address");
        if let Some(url) = line.split_whitespace().find(|w| w.starts_with("ws://")) {
            return url.trim_start_matches("ws://").to_string();
        }
    }
}

/// Runs `command` (which must print its `ws://` address on stderr), points the client at it
/// for `topics`, then kills it; returns the client's JSON.
fn watch(command: Command, topics: &str, dir: &Path) -> serde_json::Value {
    let (mut run, lines) = spawn_reading_stderr(command);
    let url = format!("ws://{}", live_address(&lines));
    let out = Command::new("node")
        .arg(dir.join("live_client.mjs"))
        .args([url.as_str(), topics, "10", "30"])
        .output()
        .unwrap();
    let _ = run.kill();
    let _ = run.wait();
    assert!(
        out.status.success(),
        "client: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_foxglove_client_watches_drive_on_the_emulated_robot() {
    let Some(dir) = client_for(
        "a_foxglove_client_watches_drive_on_the_emulated_robot",
        "live-client-drive",
    ) else {
        return;
    };
    let scratch = workdir("live-drive");
    let robot = Emulated::start(&scratch, &["--imu-rate", "50"]);
    let mut drive = drive_command(robot.port());
    drive.args([
        "--policy",
        "trot",
        "--seconds",
        "20",
        "--live",
        "127.0.0.1:0",
    ]);
    let got = watch(drive, "/tf,/dt/step,/bittle/imu", &dir);
    let imu = &got["first"]["/bittle/imu"];
    assert!(
        imu["linear_acceleration"]["z"].as_f64().unwrap() > 5.0,
        "{imu}"
    );
    assert_eq!(
        got["first"]["/dt/step"]["action"].as_array().unwrap().len(),
        8
    );
}

#[test]
fn a_busy_live_port_and_realtime_without_live_are_one_clear_error() {
    let busy = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = busy.local_addr().unwrap().to_string();
    let eval_stand = |extra: &[&str]| {
        tinydt(&[&["eval", "--policy", "stand", "--episodes", "1"][..], extra].concat())
    };
    fails_with(&eval_stand(&["--live", &addr]), "cannot listen there");
    fails_with(&eval_stand(&["--realtime"]), "add --live");
    fails_with(&eval_stand(&["--live", "nonsense"]), "give HOST:PORT");
}

/// Sends a WebSocket upgrade to `addr` (with `origin`, if any) and returns the status line.
fn upgrade(addr: &str, origin: Option<&str>) -> String {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let origin = origin.map_or(String::new(), |o| format!("Origin: {o}\r\n"));
    write!(
        s,
        "GET / HTTP/1.1\r\nHost: {addr}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\
         Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n{origin}\r\n"
    )
    .unwrap();
    // Up to the end of the status line (a refusal is then closed; an upgrade stays open).
    let mut got = Vec::new();
    let mut buf = [0u8; 512];
    while !got.windows(2).any(|w| w == b"\r\n") {
        match s.read(&mut buf) {
            Ok(n) if n > 0 => got.extend_from_slice(&buf[..n]),
            other => panic!("no status line from {addr}: {other:?} after {got:?}"),
        }
    }
    String::from_utf8_lossy(&got)
        .lines()
        .next()
        .unwrap_or_default()
        .to_string()
}

#[test]
fn a_web_page_cannot_read_the_live_view_and_a_public_address_needs_a_flag() {
    // Foxglove's server checks no Origin: any page open in the user's browser could read a
    // loopback server (checked: the old --live answered this page's upgrade with 101).
    // One episode of `stand` with a live view; its address last.
    const LIVE_EVAL: [&str; 6] = ["eval", "--policy", "stand", "--episodes", "1", "--live"];
    let mut eval = Command::new(BIN);
    eval.args(LIVE_EVAL).args(["127.0.0.1:0"]).args([
        "--realtime",
        "--live-origin",
        "http://localhost:3000",
    ]);
    let (mut eval, rx) = spawn_reading_stderr(eval);
    let addr = live_address(&rx);
    assert!(upgrade(&addr, Some("https://evil.example")).contains(" 403 "));
    // The refusal is reported, once, with how to allow the page.
    let told = rx
        .recv_timeout(Duration::from_secs(10))
        .expect("a refusal line");
    assert!(
        told.contains("https://evil.example") && told.contains("--live-origin"),
        "{told}"
    );
    assert!(upgrade(&addr, Some("https://app.foxglove.dev")).contains(" 101 "));
    assert!(upgrade(&addr, Some("http://localhost:3000")).contains(" 101 "));
    assert!(upgrade(&addr, None).contains(" 101 "));
    let _ = eval.kill();
    let _ = eval.wait();
    // Every address but loopback needs --live-public, and then says what it exposes.
    let free = std::net::TcpListener::bind("0.0.0.0:0").unwrap();
    let port = free.local_addr().unwrap().port();
    drop(free);
    let public = format!("0.0.0.0:{port}");
    let on_public = [&LIVE_EVAL[..], &[public.as_str()]].concat();
    fails_with(&tinydt(&on_public), "add --live-public");
    let out = tinydt(&[&on_public[..], &["--live-public"]].concat());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("WARNING") && err.contains("/dt/step") && err.contains("no password"),
        "{err}"
    );
}
