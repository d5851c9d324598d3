//! Fuzzing under `cargo test` (dt-fuzz): every parser that reads what comes from outside gets
//! structure-aware hostile inputs — valid containers whose lengths, counts, dimensions,
//! offsets and encodings are then made hostile, as well as flipped, inserted and cut bytes —
//! and must refuse them or read them, never panic, and never allocate more at once than its
//! stated factor of the input's size.
//!
//! Targets: the `.tdt` blob parser and `Policy` (dt-runtime), the MCAP episode reader
//! (dt-expert), OpenCat's line parser and the firmware's command framing (dt-bittle), the URDF
//! loader (dt-sim); the C ABI's entry points run the blob cases in a C program
//! (`c_abi_refuses_hostile_input.rs`) and the shard, eval and gaits part records in dt-cli's
//! own tests. `cargo test` runs each at [`Budget::CI`] after replaying its corpus
//! (`tests/fuzz-corpus/NAME/`); the documented local run is
//! `cargo test --release -p tinydt-tests --test hostile_inputs_never_crash -- --ignored`
//! (a million cases a target; BENCHMARKS.md has its rates).

use std::path::Path;
use std::sync::OnceLock;

mod fuzz_cases;

use dt_fuzz::{mutate_bytes, run, Budget, Counting, FnTarget, Rng, Target};
use dt_runtime::{Model, Policy};

#[global_allocator]
static ALLOCATOR: Counting = Counting;

const CORPUS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fuzz-corpus");

/// A target's two tests: CI's, `cases` cases after its corpus, and the ignored local run of a
/// million.
macro_rules! fuzz_tests {
    ($ci:ident, $local:ident, $target:expr, $cases:expr) => {
        #[test]
        fn $ci() {
            let budget = Budget {
                cases: $cases,
                seed: 0,
            };
            run(&$target, corpus(), budget, 2);
        }

        #[test]
        #[ignore = "the local million-case run: cargo test --release -- --ignored"]
        fn $local() {
            run(&$target, corpus(), Budget::LOCAL, 2);
        }
    };
}

fn corpus() -> &'static Path {
    Path::new(CORPUS)
}

// ---------------------------------------------------------------------------------------
// Blobs (the cases are `fuzz_cases`', shared with the C ABI's run)

use fuzz_cases::blob_case;

/// Parses, and if the blob is accepted, runs a policy on it through NaN and a reset.
fn blob_check(bytes: &[u8]) -> Result<(), String> {
    let ((), parse_alloc) = dt_fuzz::largest_allocation(|| {
        let _ = Model::parse(bytes);
    });
    if parse_alloc > 0 {
        return Err(format!(
            "the parser allocated {parse_alloc} bytes; it allocates nothing"
        ));
    }
    let Ok(model) = Model::parse(bytes) else {
        return Ok(());
    };
    let c = *model.config();
    // The caller's memory (a firmware's static block): sized by the model, not the input.
    let len = Policy::carrying_memory_len(&model);
    if len > 1 << 24 {
        return Ok(());
    }
    let mut memory = vec![0.0f32; len];
    let mut steps = vec![0u32; c.context];
    let mut policy =
        Policy::new(model, &mut memory, &mut steps, 30.0).map_err(|e| e.to_string())?;
    let mut action = vec![0.0f32; c.act_dim];
    for t in 0..c.max_ep_len.min(6) + 1 {
        let mut obs: Vec<f32> = (0..c.state_dim)
            .map(|i| (i + t) as f32 * 0.3 - 1.0)
            .collect();
        if t == 2 {
            obs[0] = f32::NAN;
        }
        let acted = policy.act(&obs, 1.0, &mut action);
        if acted.is_ok() && action.iter().any(|a| !a.is_finite()) {
            return Err(format!("a non-finite action {action:?}"));
        }
    }
    if policy.reset(f32::NAN).is_ok() {
        return Err("a NaN target was accepted".into());
    }
    Ok(())
}

fn blob_target() -> FnTarget {
    Target {
        name: "blob",
        factor: 0,
        slack: 1 << 26,
        generate: blob_case,
        check: blob_check,
    }
}

fuzz_tests!(
    blobs_are_refused_or_run_never_a_panic,
    blobs_a_million_cases,
    blob_target(),
    20_000
);

// ---------------------------------------------------------------------------------------
// MCAP episode files

/// Two short real episode files (collected once per test binary).
fn episodes() -> &'static [Vec<u8>] {
    static FILES: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    FILES.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz-episodes");
        let _ = std::fs::remove_dir_all(&dir);
        let model = std::sync::Arc::new(dt_sim::RobotModel::bittle());
        let cfg = dt_expert::CollectConfig {
            episodes: 2,
            seed: 1,
            threads: 1,
            ..dt_expert::CollectConfig::default()
        };
        let env = dt_sim::EnvConfig::default().with_max_steps(4);
        dt_expert::collect(&model, &env, dt_sim::BITTLE_URDF, &cfg, &dir, &|_| {})
            .expect("collect");
        (0..2)
            .map(|i| std::fs::read(dir.join(dt_expert::episode_file_name(i))).expect("written"))
            .collect()
    })
}

/// The top-level records of an MCAP file: (start of the record, opcode, body range).
fn records(bytes: &[u8], from: usize) -> Vec<(usize, u8, std::ops::Range<usize>)> {
    let mut out = Vec::new();
    let mut at = from;
    while at + 9 <= bytes.len() {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().expect("8 bytes"));
        let Some(end) = (at + 9)
            .checked_add(len as usize)
            .filter(|&e| e <= bytes.len())
        else {
            break;
        };
        out.push((at, bytes[at], at + 9..end));
        at = end;
    }
    out
}

/// A chunk's records, decompressed, mutated and put back (sizes and CRC fixed), so the
/// reader's checks inside chunks are reached.
fn mutate_inside_a_chunk(
    rng: &mut Rng,
    file: &mut Vec<u8>,
    record: usize,
    body: std::ops::Range<usize>,
) {
    let b = &file[body.clone()];
    if b.len() < 32 {
        return;
    }
    let comp_len = u32::from_le_bytes(b[28..32].try_into().expect("4 bytes")) as usize;
    let records_at = 32 + comp_len + 8;
    if records_at > b.len() || &b[32..32 + comp_len] != b"zstd" {
        return;
    }
    let Ok(mut plain) = zstd::bulk::decompress(&b[records_at..], 1 << 24) else {
        return;
    };
    let inner = records(&plain, 0);
    if !inner.is_empty() && rng.chance(0.6) {
        let (start, _, range) = inner[rng.below(inner.len())].clone();
        match rng.below(3) {
            0 => plain[start + 1..start + 9]
                .copy_from_slice(&(rng.hostile_u32() as u64).to_le_bytes()),
            1 if range.len() >= 4 => {
                let at = range.start + rng.below(range.len() - 3);
                plain[at..at + 4].copy_from_slice(&rng.hostile_u32().to_le_bytes());
            }
            _ => {
                let mut body = plain[range.clone()].to_vec();
                mutate_bytes(rng, &mut body);
                let mut rebuilt = plain[..start].to_vec();
                rebuilt.push(plain[start]);
                rebuilt.extend((body.len() as u64).to_le_bytes());
                rebuilt.extend(body);
                rebuilt.extend(&plain[range.end..]);
                plain = rebuilt;
            }
        }
    } else {
        mutate_bytes(rng, &mut plain);
    }
    let Ok(packed) = zstd::bulk::compress(&plain, 1) else {
        return;
    };
    let mut new_body = b[..32 + comp_len].to_vec();
    new_body[16..24].copy_from_slice(&(plain.len() as u64).to_le_bytes());
    new_body[24..28].copy_from_slice(&crc32fast::hash(&plain).to_le_bytes());
    new_body.extend((packed.len() as u64).to_le_bytes());
    new_body.extend(packed);
    let mut out = file[..record].to_vec();
    out.push(file[record]);
    out.extend((new_body.len() as u64).to_le_bytes());
    out.extend(new_body);
    out.extend(&file[body.end..]);
    *file = out;
}

fn mcap_case(rng: &mut Rng) -> Vec<u8> {
    let files = episodes();
    let mut f = files[rng.below(files.len())].clone();
    for _ in 0..1 + rng.below(3) {
        let recs = records(&f, 8);
        if recs.is_empty() {
            mutate_bytes(rng, &mut f);
            continue;
        }
        let (start, opcode, body) = recs[rng.below(recs.len())].clone();
        match rng.below(6) {
            0 if opcode == 0x06 => mutate_inside_a_chunk(rng, &mut f, start, body),
            0 | 1 => {
                f[start + 1..start + 9].copy_from_slice(&(rng.hostile_u32() as u64).to_le_bytes())
            }
            2 if body.len() >= 4 => {
                // A length, count or size inside the record.
                let at = body.start + rng.below(body.len() - 3);
                f[at..at + 4].copy_from_slice(&rng.hostile_u32().to_le_bytes());
            }
            3 => {
                // A record inserted: an attachment, schema, metadata or unknown one of any size.
                let op = *rng.pick(&[0x09, 0x03, 0x0c, 0x05, 0x06, 0x42]);
                let len = rng.below(64);
                let mut r = vec![op];
                r.extend((len as u64).to_le_bytes());
                r.extend((0..len).map(|_| if rng.chance(0.5) { 0 } else { rng.u64() as u8 }));
                f.splice(start..start, r);
            }
            4 => {
                // A record dropped.
                f.drain(start..body.end);
            }
            _ => mutate_bytes(rng, &mut f),
        }
    }
    f
}

fn mcap_check(bytes: &[u8]) -> Result<(), String> {
    match dt_expert::read_episode(bytes, "case.mcap") {
        Ok(e) if e.trajectory.len() != e.meta.length => Err("records and metadata disagree".into()),
        Ok(_) => Ok(()),
        Err(e) if !e.to_string().starts_with("case.mcap: ") => {
            Err(format!("an error not naming the file: {e}"))
        }
        Err(_) => Ok(()),
    }
}

fn mcap_target() -> FnTarget {
    // A chunk is decompressed within 64 times its compressed size (plus 4 KiB).
    Target {
        name: "mcap",
        factor: 64,
        slack: 64 << 10,
        generate: mcap_case,
        check: mcap_check,
    }
}

fuzz_tests!(
    episode_files_are_refused_or_read_never_a_panic,
    episode_files_a_million_cases,
    mcap_target(),
    20_000
);

// ---------------------------------------------------------------------------------------
// OpenCat: the lines the firmware prints, and the commands it reads

fn line_case(rng: &mut Rng) -> Vec<u8> {
    use dt_bittle::{ImuLine, Sensor};
    let value = |rng: &mut Rng, scale: f32| ((rng.u64() >> 40) as f32 / 16_777_216.0 - 0.5) * scale;
    let mut bytes = match rng.below(5) {
        0 => ImuLine {
            sensor: *rng.pick(&[Sensor::Icm, Sensor::Mpu]),
            acceleration: rng
                .chance(0.8)
                .then(|| [value(rng, 40.0), value(rng, 40.0), value(rng, 40.0)]),
            ypr: [value(rng, 360.0), value(rng, 180.0), value(rng, 180.0)],
        }
        .to_firmware_line()
        .into_bytes(),
        1 => vec![*rng.pick(b"IikdgGj?p="), b'\r', b'\n'],
        2 => dt_bittle::protocol::joint_table_lines(&std::array::from_fn(|_| {
            rng.hostile_u32() as i16
        }))
        .into_bytes(),
        3 => b"Ready!\r\nBittle X\r\nB01_250623\r\n".to_vec(),
        _ => (0..rng.below(700)).map(|_| rng.u64() as u8).collect(),
    };
    mutate_bytes(rng, &mut bytes);
    bytes
}

fn line_check(bytes: &[u8]) -> Result<(), String> {
    use dt_bittle::Line;
    let mut reader = dt_bittle::LineReader::new();
    let mut lines: Vec<_> = bytes.iter().filter_map(|&b| reader.push(b)).collect();
    lines.push(dt_bittle::parse_line(bytes));
    for line in lines {
        if let Ok(Line::Imu(imu)) = line {
            let all = imu
                .acceleration
                .unwrap_or_default()
                .into_iter()
                .chain(imu.ypr);
            if all.into_iter().any(|v| !v.is_finite() || v.abs() > 360.0) {
                return Err(format!("read an impossible IMU line {imu:?}"));
            }
        }
    }
    Ok(())
}

fn lines_target() -> FnTarget {
    // The reader keeps at most 512 bytes; a line's text is copied once or twice.
    Target {
        name: "opencat-lines",
        factor: 4,
        slack: 4096,
        generate: line_case,
        check: line_check,
    }
}

fuzz_tests!(
    opencat_lines_are_refused_or_read_never_a_panic,
    opencat_lines_a_million_cases,
    lines_target(),
    50_000
);

fn command_case(rng: &mut Rng) -> Vec<u8> {
    use dt_bittle::Command;
    let mut bytes = Vec::new();
    for _ in 0..1 + rng.below(4) {
        let pairs: Vec<(u8, i8)> = (0..rng.below(10))
            .map(|_| (rng.below(16) as u8, rng.u64() as i8 / 2))
            .collect();
        let cmd = match rng.below(6) {
            0 => Command::Indexed(pairs),
            1 => Command::IndexedAscii(pairs),
            2 => Command::List(std::array::from_fn(|_| rng.u64() as i8 / 2)),
            3 => Command::Skill(["balance", "rest", "up", "wkF", "zero"][rng.below(5)].into()),
            4 => Command::Gyro(["b", "B", "p", "P", "F", ""][rng.below(6)].into()),
            _ => [Command::Rest, Command::Joints, Command::Query][rng.below(3)].clone(),
        };
        if let Ok(b) = cmd.encode() {
            bytes.extend(b);
        }
    }
    mutate_bytes(rng, &mut bytes);
    if rng.chance(0.05) {
        bytes.extend(std::iter::repeat_n(b'I', 3000));
    }
    bytes
}

/// The emulated firmware reads the bytes in slices, on a clock, as a real UART delivers them.
fn command_check(bytes: &[u8]) -> Result<(), String> {
    let mut f = dt_bittle::Firmware::boot(dt_bittle::FirmwareConfig::default());
    let imu = || dt_bittle::ImuLine {
        sensor: dt_bittle::Sensor::Icm,
        acceleration: Some([0.0, 0.0, 9.8]),
        ypr: [0.0; 3],
    };
    let mut now = 0;
    for chunk in bytes.chunks(1 + bytes.len() % 23) {
        f.receive(chunk);
        now += 1 + chunk.len() as u64 % 13;
        f.tick(now, imu);
    }
    for _ in 0..50 {
        now += 20;
        f.tick(now, imu);
    }
    let _ = f.take_output();
    Ok(())
}

fn commands_target() -> FnTarget {
    // The firmware's command buffer is 2507 bytes; its output is a few lines per command.
    Target {
        name: "opencat-commands",
        factor: 8,
        slack: 64 << 10,
        generate: command_case,
        check: command_check,
    }
}

fuzz_tests!(
    opencat_commands_are_read_as_the_firmware_does_never_a_panic,
    opencat_commands_a_million_cases,
    commands_target(),
    30_000
);

// ---------------------------------------------------------------------------------------
// URDF

/// The spans of `name="value"` values in `text`.
fn attribute_values(text: &str) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let b = text.as_bytes();
    let mut i = 0;
    while let Some(eq) = text[i..].find("=\"") {
        let start = i + eq + 2;
        let Some(len) = text[start..].find('"') else {
            break;
        };
        out.push(start..start + len);
        i = start + len + 1;
        if i >= b.len() {
            break;
        }
    }
    out
}

fn urdf_case(rng: &mut Rng) -> Vec<u8> {
    let mut text = dt_sim::BITTLE_URDF.to_string();
    for _ in 0..1 + rng.below(3) {
        let spans = attribute_values(&text);
        match rng.below(4) {
            0 | 1 if !spans.is_empty() => {
                let span = spans[rng.below(spans.len())].clone();
                let hostile = *rng.pick(&[
                    "NaN",
                    "inf",
                    "-inf",
                    "1e39",
                    "-1",
                    "0",
                    "1e-45",
                    "",
                    "x",
                    "1 2",
                    "0 0 0 0 0 0 0",
                    "-0",
                    "1e308",
                    "99999999999999999999",
                ]);
                text.replace_range(span, hostile);
            }
            2 => {
                // An element removed or duplicated.
                let tags = [
                    "<joint",
                    "<link",
                    "<inertial",
                    "<collision",
                    "<limit",
                    "<origin",
                    "<mass",
                ];
                let tag = *rng.pick(&tags);
                let starts: Vec<usize> = text.match_indices(tag).map(|(i, _)| i).collect();
                if let Some(&start) = starts.get(rng.below(starts.len().max(1))) {
                    let name = &tag[1..];
                    let close = format!("</{name}>");
                    let end = text[start..]
                        .find(&close)
                        .map(|e| start + e + close.len())
                        .or_else(|| text[start..].find("/>").map(|e| start + e + 2));
                    if let Some(end) = end {
                        if rng.chance(0.5) {
                            text.replace_range(start..end, "");
                        } else {
                            let copy = text[start..end].to_string();
                            text.insert_str(end, &copy);
                        }
                    }
                }
            }
            _ => {
                let mut bytes = text.into_bytes();
                mutate_bytes(rng, &mut bytes);
                text = String::from_utf8_lossy(&bytes).into_owned();
            }
        }
    }
    text.into_bytes()
}

fn urdf_check(bytes: &[u8]) -> Result<(), String> {
    let Ok(text) = std::str::from_utf8(bytes) else {
        return Ok(());
    };
    if let Ok(model) = dt_sim::RobotModel::from_urdf_str(text) {
        // A model that loads must also build an environment or refuse it, not panic.
        let env = dt_sim::EnvConfig::default().with_max_steps(3);
        if let Ok(mut env) = dt_sim::Env::new(std::sync::Arc::new(model), env) {
            env.reset(0);
            let _ = env.step(&dt_sim::BALANCE_POSE);
        }
    }
    Ok(())
}

fn urdf_target() -> FnTarget {
    // XML parsing and the physics model are proportional to the description.
    Target {
        name: "urdf",
        factor: 64,
        slack: 1 << 20,
        generate: urdf_case,
        check: urdf_check,
    }
}

fuzz_tests!(
    robot_descriptions_are_refused_or_loaded_never_a_panic,
    robot_descriptions_a_million_cases,
    urdf_target(),
    1_500
);
