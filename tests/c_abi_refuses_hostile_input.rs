//! The C ABI's entry points on hostile blobs (the fuzz cases of `hostile_inputs_never_crash`,
//! and its blob corpus), in a C program linked against the no_std library
//! (`crates/runtime/capi/examples/hostile.c`): on this host, and as 32-bit x86 code (i686,
//! which runs natively on an x86-64 Linux host: `usize` is 32 bits there, as on the
//! Cortex-M4F and the ESP32). Every blob gets the code `dt_check` promises (0 exactly when
//! dt-runtime accepts it), no abort, no NaN action, NaN targets and overlapping buffers
//! refused. Needs a C compiler (and for i686 rustup's target and a 32-bit C library, Debian's
//! `gcc-multilib`); without them the tests say SKIPPED and why (.ci/run installs them).

mod fuzz_cases;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use dt_fuzz::Rng;

const CAPI: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/crates/runtime/capi");
const I686: &str = "i686-unknown-linux-gnu";

fn runs(program: &str, args: &[&str]) -> bool {
    Command::new(program)
        .args(args)
        .output()
        .is_ok_and(|o| o.status.success())
}

fn std_installed(target: &str) -> bool {
    let sysroot = Command::new("rustc")
        .args(["--print", "sysroot"])
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    Path::new(&sysroot)
        .join("lib/rustlib")
        .join(target)
        .join("lib")
        .is_dir()
        || runs("rustup", &["target", "add", target])
}

/// Builds the library (for `target`, or the host) and `hostile.c` against it with `cc` and
/// `flags`; returns the program.
fn build(target: Option<&str>, flags: &[&str]) -> PathBuf {
    let target_dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("capi-hostile");
    let mut cargo = Command::new(env!("CARGO"));
    cargo
        .args(["build", "--release", "--locked", "--manifest-path"])
        .arg(format!("{CAPI}/Cargo.toml"))
        .arg("--target-dir")
        .arg(&target_dir)
        .env_remove("RUSTFLAGS");
    if let Some(t) = target {
        cargo.args(["--target", t]);
    }
    let out = cargo.output().expect("run cargo");
    assert!(
        out.status.success(),
        "the C library does not build: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lib = match target {
        Some(t) => target_dir.join(t).join("release/libdt_runtime_capi.a"),
        None => target_dir.join("release/libdt_runtime_capi.a"),
    };
    let program = target_dir.join(format!("hostile-{}", target.unwrap_or("host")));
    let out = Command::new("cc")
        .args(flags)
        .args(["-O2", "-Wall", "-Wextra", "-Werror"])
        .arg(format!("-I{CAPI}/include"))
        .arg(format!("{CAPI}/examples/hostile.c"))
        .arg(&lib)
        .args(["-lm", "-o"])
        .arg(&program)
        .output()
        .expect("run cc");
    assert!(
        out.status.success(),
        "hostile.c does not build: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    program
}

/// The blobs: the corpus, then `cases` generated ones.
fn blobs(cases: u64) -> Vec<Vec<u8>> {
    blobs_from(0..cases)
}

/// The corpus, then the generated blobs of `seeds`.
fn blobs_from(seeds: std::ops::Range<u64>) -> Vec<Vec<u8>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz-corpus/blob");
    let mut paths: Vec<_> = std::fs::read_dir(&dir)
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    paths.sort();
    let mut out: Vec<Vec<u8>> = paths.iter().map(|p| std::fs::read(p).unwrap()).collect();
    out.extend(seeds.map(|seed| fuzz_cases::blob_case(&mut Rng::new(seed))));
    out.retain(|b| b.len() < 1 << 20);
    out
}

/// Runs `program` on `blobs`; checks each line against dt-runtime's own verdict. `bits32`:
/// a blob too large for a 32-bit address space may be refused there (DT_ERR_TOO_LARGE).
fn run(program: &Path, blobs: &[Vec<u8>], bits32: bool) {
    let mut child = Command::new(program)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the C program");
    let mut stdin = child.stdin.take().unwrap();
    let input: Vec<u8> = blobs
        .iter()
        .flat_map(|b| {
            (b.len() as u32)
                .to_le_bytes()
                .into_iter()
                .chain(b.iter().copied())
        })
        .collect();
    let writer = std::thread::spawn(move || {
        let _ = stdin.write_all(&input);
    });
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap();
    let lines: Vec<&str> = std::str::from_utf8(&out.stdout).unwrap().lines().collect();
    if !out.status.success() {
        let at = lines.len();
        let saved = Path::new(env!("CARGO_TARGET_TMPDIR")).join("capi-hostile-failure.tdt");
        if let Some(b) = blobs.get(at) {
            std::fs::write(&saved, b).unwrap();
        }
        panic!(
            "{} failed ({:?}) at blob {at} (saved as {}): {}",
            program.display(),
            out.status,
            saved.display(),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    assert_eq!(lines.len(), blobs.len());
    let (mut accepted, mut ran) = (0, 0);
    for (i, (line, b)) in lines.iter().zip(blobs).enumerate() {
        let fields: Vec<i32> = line.split(' ').map(|f| f.parse().unwrap()).collect();
        let rust = dt_runtime::Model::parse(b);
        let agrees = match (&rust, fields[0]) {
            (Ok(_), 0) => true,
            (Ok(_), -23) => bits32,
            (Err(_), code) => code < 0,
            _ => false,
        };
        assert!(
            agrees,
            "blob {i}: dt-runtime says {rust:?}, dt_check {}",
            fields[0]
        );
        accepted += usize::from(fields[0] == 0);
        ran += usize::from(fields[2] > 0);
    }
    eprintln!(
        "{}: {} blobs, {accepted} accepted, {ran} ran a policy",
        program.display(),
        blobs.len()
    );
    assert!(
        accepted > blobs.len() / 20 && ran > 0,
        "{accepted} accepted, {ran} ran"
    );
}

#[test]
fn the_c_abi_refuses_hostile_blobs_on_this_host() {
    if !runs("cc", &["--version"]) {
        eprintln!("SKIPPED the_c_abi_refuses_hostile_blobs_on_this_host: no C compiler `cc`");
        return;
    }
    run(&build(None, &[]), &blobs(3_000), false);
}

#[test]
fn the_c_abi_refuses_hostile_blobs_as_32_bit_code() {
    let test = "the_c_abi_refuses_hostile_blobs_as_32_bit_code";
    if !cfg!(all(target_arch = "x86_64", target_os = "linux")) {
        eprintln!("{test}: runs from an x86-64 Linux host only");
        return;
    }
    let probe = Path::new(env!("CARGO_TARGET_TMPDIR")).join("m32-probe");
    let source = probe.with_extension("c");
    std::fs::write(
        &source,
        "int main(void) { return sizeof(void *) == 4 ? 0 : 1; }\n",
    )
    .unwrap();
    let m32 = runs(
        "cc",
        &[
            "-m32",
            source.to_str().unwrap(),
            "-o",
            probe.to_str().unwrap(),
        ],
    ) && runs(probe.to_str().unwrap(), &[]);
    if !m32 || !std_installed(I686) {
        eprintln!(
            "SKIPPED {test}: needs `cc -m32` with a 32-bit C library (Debian: apt-get install \
             gcc-multilib), a kernel that runs 32-bit programs, and rustup's {I686} target \
             (rustup target add {I686}); .ci/run installs them"
        );
        return;
    }
    run(&build(Some(I686), &["-m32"]), &blobs(3_000), true);
}

#[test]
#[ignore = "the local million-case run: cargo test --release -p tinydt-tests --test c_abi_refuses_hostile_input -- --ignored"]
fn the_c_abi_refuses_a_million_hostile_blobs() {
    let program = build(None, &[]);
    let start = std::time::Instant::now();
    let batch = 20_000u64;
    for b in 0..50 {
        let first = (1 << 40) + b * batch;
        run(&program, &blobs_from(first..first + batch), false);
    }
    let rate = 1e6 / start.elapsed().as_secs_f64();
    eprintln!("c-abi: 1000000 cases ({rate:.0} cases/s, generation and the Rust verdict included)");
}
