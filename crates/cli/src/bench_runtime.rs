//! `tinydt bench runtime`: how fast and how small the deployable path is
//! ([`dt_study::bench::runtime`]).

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Args;
use dt_runtime::Kernel;
use dt_study::bench::runtime::{measure, Board, RuntimeBench, RuntimeOptions};

/// Options of `tinydt bench runtime`.
#[derive(Debug, Args)]
pub struct RuntimeBenchArgs {
    /// The blob [default: the paper-size model (K 20, hidden 128, 3 blocks, 1 head, MLP 512),
    /// randomly initialised, int4 with per-group scales (32)].
    #[arg(long, value_name = "FILE.tdt")]
    pub model: Option<PathBuf>,
    /// Actions timed per kernel (split into 7 runs; the median run is reported, and for one
    /// context the fastest too).
    #[arg(long, default_value_t = 350, value_parser = crate::at_least::<7>)]
    pub iterations: u64,
    /// Also time PyTorch's forward of a model of the same shape on one thread: the Python
    /// interpreter to run `benches/infer_pytorch.py` with (it needs torch and transformers).
    #[arg(long, value_name = "PYTHON")]
    pub pytorch: Option<PathBuf>,
    /// Do not run the blob on the emulated board (by default its ESP32 time is measured: the
    /// Cortex-M4F instructions of one action counted in QEMU, when qemu-system-arm and the
    /// thumbv7em-none-eabihf target are installed).
    #[arg(long)]
    pub no_board: bool,
    /// The kernel to measure [default: the fastest this CPU runs]; another one shows what a
    /// CPU with fewer instructions gets (e.g. `avx2` on an AVX-512 machine), with that
    /// kernel's own peak probes.
    #[arg(long, value_name = "NAME", value_parser = Kernel::NAMES)]
    pub kernel: Option<String>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// The kernel `--kernel` names, or the fastest; an error when this CPU cannot run it.
fn chosen_kernel(name: Option<&str>) -> anyhow::Result<Kernel> {
    let Some(name) = name else {
        return Ok(Kernel::best());
    };
    Kernel::named(name).with_context(|| {
        let here: Vec<_> = Kernel::available().map(|k| k.name()).collect();
        format!(
            "--kernel {name}: this CPU does not run that kernel; it runs {}",
            here.join(", ")
        )
    })
}

/// Runs `tinydt bench runtime`.
pub fn run(args: &RuntimeBenchArgs) -> anyhow::Result<()> {
    let board = if args.no_board {
        Board::Skip("--no-board".into())
    } else {
        Board::With(std::env::current_exe().context("cannot find the tinydt binary")?)
    };
    let report = measure(&RuntimeOptions {
        model: args.model.clone(),
        iterations: args.iterations,
        pytorch: args.pytorch.clone(),
        board,
        kernel: chosen_kernel(args.kernel.as_deref())?,
    })?;
    if args.json {
        println!("{}", dt_study::records::to_json_line(&report)?);
    } else {
        print_human(&report);
    }
    Ok(())
}

fn print_human(r: &RuntimeBench) {
    let kernel = r.kernel;
    println!("model: {}", r.model);
    println!(
        "blob {} bytes, scratch {} bytes with {kernel} ({} on a microcontroller), {} MACs per action",
        r.blob_bytes, r.scratch_bytes, r.board_scratch_bytes, r.macs_per_action
    );
    println!(
        "runtime ({kernel}, {} bytes of packed weights): {:.0} µs per action (fastest run {:.0}); \
         decoding the weights per product: {:.0} µs; portable kernel: {:.0} µs",
        r.packed_bytes,
        r.us_per_action,
        r.best_us_per_action,
        r.decoded_us_per_action,
        r.portable_us_per_action
    );
    println!(
        "batches of {} contexts ({kernel}): {:.0} µs per action ({:.0}% of the f32 peak), {:.0} \
         with int8 activations",
        r.batch,
        r.batched_us_per_action,
        100.0 * r.batched_fraction_of_peak,
        r.batched_q8_us_per_action
    );
    println!(
        "a policy's step on a full window, block 0 carried ({} MACs): {:.0} µs per action; in a \
         batch of {}: {:.0} µs; with int8 activations: {:.0} µs",
        r.policy_macs_per_action,
        r.policy_us_per_action,
        r.batch,
        r.batched_policy_us_per_action,
        r.q8_policy_us_per_action
    );
    println!(
        "int8 activations ({kernel}): {:.0} µs per action, {} bytes of scratch, actions within {:.1e} of f32",
        r.q8_us_per_action, r.q8_scratch_bytes, r.q8_max_abs_diff_vs_f32
    );
    if let (Some(p), Some(f), Some(b)) = (
        r.q8_peak_gmacs_per_sec,
        r.q8_fraction_of_peak,
        r.q8_best_fraction_of_peak,
    ) {
        println!(
            "this core's int8 dot-product peak ({kernel}): {p:.1} GMAC/s ({:.0}% of it reached; \
             {:.0}% in the fastest run)",
            100.0 * f,
            100.0 * b
        );
    }
    println!(
        "this core's f32 FMA peak ({kernel}): {:.1} GMAC/s, so {} MACs take at least {:.0} µs \
         ({:.0}% of peak reached; {:.0}% in the fastest run)",
        r.peak_gmacs_per_sec,
        r.macs_per_action,
        r.peak_bound_us_per_action,
        100.0 * r.fraction_of_peak,
        100.0 * r.best_fraction_of_peak
    );
    print_baselines(r);
}

/// The lines of `print_human` about the other implementations and the board.
fn print_baselines(r: &RuntimeBench) {
    match r.candle_us_per_action {
        Some(cu) => println!(
            "candle f32 forward of the same model: {cu:.0} µs per action ({:.2}x slower)",
            cu / r.us_per_action
        ),
        None => println!("candle: not comparable (blocks of different sizes)"),
    }
    if let Some(p) = r.pytorch_us_per_action {
        println!(
            "PyTorch (transformers' DT of the same shape, one thread): {p:.0} µs per action; the \
             int8 path is {:.1}x faster",
            p / r.q8_us_per_action
        );
    }
    match (&r.esp32, &r.esp32_not_measured) {
        (Some(b), _) => {
            println!(
                "ESP32: {:.2} M Cortex-M4F instructions per action (counted in QEMU), {:.1} ms \
                 at 240 MHz and {} cycle per instruction ({:.0} Hz; 50 Hz needs 20 ms)",
                b.instructions_per_action as f64 / 1e6,
                b.esp32_ms,
                dt_study::board::LX6_CYCLES_PER_INSTRUCTION,
                b.esp32_hz
            );
            if let (Some(i), Some(ms), Some(bytes)) = (
                b.policy_instructions_per_action,
                b.policy_esp32_ms,
                b.policy_memory_bytes,
            ) {
                println!(
                    "ESP32, a policy's step carrying block 0 ({bytes} bytes of memory): {:.2} M \
                     instructions, {ms:.1} ms",
                    i as f64 / 1e6
                );
            }
        }
        (None, Some(why)) => println!("ESP32: not measured: {why}"),
        (None, None) => {}
    }
}
