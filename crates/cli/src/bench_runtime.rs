//! `tinydt bench runtime`: how fast and how small the deployable path is.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::bail;
use clap::Args;
use dt_compress::{import_blob, to_blob, ExportOptions};
use dt_model::{Checkpoint, DtConfig, Normalization};
use dt_runtime::{Context, Granularity, Kernel, Model};
use serde_json::json;

use crate::model_policy::{blob_normalization, read_blob};

/// ESP32 (Xtensa LX6 at 240 MHz, single-precision FPU): cycles per multiply-accumulate
/// assumed for the estimate: an activation load, a weight load (already decoded), `madd.s`
/// and the loop's share, with the FPU's load-use stalls.
const ESP32_CYCLES_PER_MAC: f64 = 4.0;
const ESP32_HZ: f64 = 240e6;

/// Options of `tinydt bench runtime`.
#[derive(Debug, Args)]
pub struct RuntimeBenchArgs {
    /// The blob [default: the paper-size model (K 20, hidden 128, 3 blocks, 1 head, MLP 512),
    /// randomly initialised, int4 with per-group scales (32)].
    #[arg(long, value_name = "FILE.tdt")]
    pub model: Option<PathBuf>,
    /// Actions timed per kernel (split into 7 runs; the median run is reported).
    #[arg(long, default_value_t = 350, value_parser = clap::value_parser!(u64).range(7..))]
    pub iterations: u64,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Median microseconds per call of `f` over 7 runs of `n / 7` calls, after a warm-up.
fn time_per_call(n: u64, mut f: impl FnMut() -> anyhow::Result<()>) -> anyhow::Result<f64> {
    let per_run = (n / 7).max(1);
    for _ in 0..per_run.min(20) {
        f()?;
    }
    let mut runs = Vec::with_capacity(7);
    for _ in 0..7 {
        let start = Instant::now();
        for _ in 0..per_run {
            f()?;
        }
        runs.push(start.elapsed().as_secs_f64() * 1e6 / per_run as f64);
    }
    runs.sort_by(f64::total_cmp);
    Ok(runs[3])
}

/// The checkpoint config a blob's model corresponds to, when candle can represent it
/// (every block the same size).
fn dt_config(model: &Model<'_>) -> Option<DtConfig> {
    let c = model.config();
    let first = model.layer(0);
    let uniform = (0..c.n_layer).all(|l| model.layer(l) == first);
    if !uniform || first.n_head * c.head_dim != c.hidden {
        return None;
    }
    Some(DtConfig {
        state_dim: c.state_dim,
        act_dim: c.act_dim,
        context: c.context,
        hidden: c.hidden,
        n_layer: c.n_layer,
        n_head: first.n_head,
        mlp: first.mlp,
        dropout: 0.0,
        activation: match c.activation {
            dt_runtime::Activation::Relu => dt_model::Activation::Relu,
            dt_runtime::Activation::GeluNew => dt_model::Activation::GeluNew,
            dt_runtime::Activation::Gelu => dt_model::Activation::Gelu,
        },
        max_ep_len: c.max_ep_len,
        action_tanh: c.action_tanh,
        ln_eps: c.ln_eps,
        positions: None,
    })
}

/// Runs `tinydt bench runtime`.
/// Contexts per pass in the batched measurement (the evaluation's default batch).
const BENCH_BATCH: usize = crate::eval::DEFAULT_BATCH;

pub fn run(args: &RuntimeBenchArgs) -> anyhow::Result<()> {
    let (bytes, source) = match &args.model {
        Some(path) => (read_blob(path)?, path.display().to_string()),
        None => {
            let cfg = DtConfig::paper();
            let ck =
                Checkpoint::init(&cfg, Normalization::identity(cfg.state_dim, cfg.act_dim), 0)?;
            let blob = to_blob(&ck, &ExportOptions::quantized(4, Granularity::Group(32)))?;
            (
                blob,
                "paper-size model, int4 per-group 32 (random weights)".to_string(),
            )
        }
    };
    let model = Model::parse(&bytes).map_err(|e| anyhow::anyhow!("{source}: {e}"))?;
    let c = *model.config();
    let k = c.context;
    // A full context (the worst case: every step of an episode after the first K).
    let states: Vec<f32> = (0..k * c.state_dim)
        .map(|i| ((i * 7919) % 200) as f32 / 100.0 - 1.0)
        .collect();
    let actions: Vec<f32> = (0..(k - 1) * c.act_dim)
        .map(|i| ((i * 104_729) % 200) as f32 / 200.0 - 0.5)
        .collect();
    let returns: Vec<f32> = (0..k).map(|i| 200.0 - i as f32).collect();
    let first = c.max_ep_len.saturating_sub(k).min(500) as u32;
    let timesteps: Vec<u32> = (0..k as u32)
        .map(|i| (first + i).min(c.max_ep_len as u32 - 1))
        .collect();
    let ctx = Context {
        states: &states,
        actions: &actions,
        returns_to_go: &returns,
        timesteps: &timesteps,
    };
    let mut scratch = vec![0.0; model.scratch_len()];
    let mut out = vec![0.0; c.act_dim];
    let mut time_kernel = |kernel: Kernel, out: &mut Vec<f32>| {
        time_per_call(args.iterations, || {
            model
                .infer_with(kernel, &ctx, &mut scratch, out)
                .map_err(anyhow::Error::from)
        })
    };
    let fast = Kernel::best();
    let fast_us = time_kernel(fast, &mut out)?;
    let runtime_action = out.clone();
    let portable_us = time_kernel(Kernel::portable(), &mut out)?;
    // The AVX2 row kernel too when the fastest is another (the same-run baseline of AVX-512).
    let avx2_us = match Kernel::avx2() {
        Some(k) if k != fast => Some(time_kernel(k, &mut out)?),
        _ => None,
    };
    let mut q8_scratch = vec![0.0; model.scratch_len_q8()];
    let mut qscratch = vec![0i8; model.qscratch_len()];
    let q8_us = time_per_call(args.iterations, || {
        model
            .infer_q8(fast, &ctx, &mut q8_scratch, &mut qscratch, &mut out)
            .map_err(anyhow::Error::from)
    })?;
    // Lockstep evaluation's path: BATCH full contexts in one pass, time per action.
    let plan = dt_runtime::Plan::new(fast).with_batch(BENCH_BATCH);
    let mut batch_scratch = vec![0.0; model.scratch_len_for(&plan)];
    let contexts = vec![ctx; BENCH_BATCH];
    let mut batch_out = vec![0.0; BENCH_BATCH * c.act_dim];
    let batched_us = time_per_call(args.iterations.div_ceil(BENCH_BATCH as u64).max(5), || {
        model
            .infer_batch(
                &plan,
                &contexts,
                &mut batch_scratch,
                &mut [],
                &mut batch_out,
            )
            .map_err(anyhow::Error::from)
    })? / BENCH_BATCH as f64;
    if batch_out[..c.act_dim] != runtime_action[..] {
        bail!("a batched action differs from the single one: a bug, please report it");
    }
    let q8_plan = plan.with_int8(true);
    let mut q8_batch_scratch = vec![0.0; model.scratch_len_for(&q8_plan)];
    let mut q8_batch_codes = vec![0i8; model.qscratch_len_for(&q8_plan)];
    let batched_q8_us = time_per_call(args.iterations.div_ceil(BENCH_BATCH as u64).max(5), || {
        model
            .infer_batch(
                &q8_plan,
                &contexts,
                &mut q8_batch_scratch,
                &mut q8_batch_codes,
                &mut batch_out,
            )
            .map_err(anyhow::Error::from)
    })? / BENCH_BATCH as f64;
    let q8_diff = out
        .iter()
        .zip(&runtime_action)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);

    let (candle_us, parity) = match dt_config(&model) {
        Some(cfg) => {
            let norm = blob_normalization(&model);
            let base = Checkpoint::init(&cfg, norm.clone(), 0)?;
            let ck = import_blob(&bytes, &base)?;
            let candle = ck.model()?;
            let raw = dt_runtime::Context {
                states: &states,
                actions: &actions,
                returns_to_go: &returns,
                timesteps: &timesteps,
            };
            let mut candle_action = Vec::new();
            let us = time_per_call(args.iterations.min(140), || {
                candle_action = candle.act(&norm, &raw)?;
                Ok(())
            })?;
            let diff = candle_action
                .iter()
                .zip(&runtime_action)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            (Some(us), Some(diff))
        }
        None => (None, None),
    };
    if parity.is_some_and(|d| d.is_nan() || d > 1e-4) {
        bail!(
            "the runtime and candle disagree by {parity:?} on this model: a bug, please report it"
        );
    }
    let macs = model.macs_per_action();
    // What this core's FMA units do at best, measured now: the floor for `macs` in f32.
    let peak_rounds = 20_000_000u64;
    let start = Instant::now();
    let (probe_macs, checksum) = fast.peak_probe(peak_rounds);
    let peak_macs_per_sec = probe_macs as f64 / start.elapsed().as_secs_f64();
    let peak_bound_us = macs as f64 / peak_macs_per_sec * 1e6;
    let esp32_cycles = macs as f64 * ESP32_CYCLES_PER_MAC;
    if !checksum.is_finite() {
        bail!("the peak probe overflowed");
    }
    let report = json!({
        "model": source,
        "kernel": fast.name(),
        "us_per_action": fast_us,
        "batch": BENCH_BATCH,
        "batched_us_per_action": batched_us,
        "batched_fraction_of_peak": peak_bound_us / batched_us,
        "batched_q8_us_per_action": batched_q8_us,
        "portable_us_per_action": portable_us,
        "avx2_us_per_action": avx2_us,
        "q8_us_per_action": q8_us,
        "q8_scratch_bytes": 4 * model.scratch_len_q8() + model.qscratch_len(),
        "q8_max_abs_diff_vs_f32": q8_diff,
        "candle_us_per_action": candle_us,
        "speedup_vs_candle": candle_us.map(|c| c / fast_us),
        "blob_bytes": bytes.len(),
        "scratch_bytes": model.scratch_bytes(),
        "macs_per_action": macs,
        "peak_gmacs_per_sec": peak_macs_per_sec / 1e9,
        "peak_bound_us_per_action": peak_bound_us,
        "fraction_of_peak": peak_bound_us / fast_us,
        "esp32_cycles_estimate": esp32_cycles,
        "esp32_ms_estimate": esp32_cycles / ESP32_HZ * 1e3,
        "max_abs_diff_vs_candle": parity,
    });
    if args.json {
        println!("{report}");
    } else {
        println!("model: {source}");
        println!(
            "blob {} bytes, scratch {} bytes, {} MACs per action",
            bytes.len(),
            model.scratch_bytes(),
            macs
        );
        println!(
            "runtime ({}): {fast_us:.0} µs per action; portable kernel: {portable_us:.0} µs",
            fast.name()
        );
        println!(
            "batches of {BENCH_BATCH} contexts ({}): {batched_us:.0} µs per action, {batched_q8_us:.0} with int8 activations",
            fast.name()
        );
        println!(
            "int8 activations ({}): {q8_us:.0} µs per action, {} bytes of scratch, actions within {q8_diff:.1e} of f32",
            fast.name(),
            4 * model.scratch_len_q8() + model.qscratch_len()
        );
        println!(
            "this core's f32 FMA peak ({}): {:.1} GMAC/s, so {macs} MACs take at least {peak_bound_us:.0} µs ({:.0}% of peak reached)",
            fast.name(),
            peak_macs_per_sec / 1e9,
            100.0 * peak_bound_us / fast_us
        );
        match candle_us {
            Some(cu) => println!(
                "candle f32 forward of the same model: {cu:.0} µs per action ({:.2}x slower)",
                cu / fast_us
            ),
            None => println!("candle: not comparable (blocks of different sizes)"),
        }
        println!(
            "ESP32 estimate: {:.0} Mcycles, {:.0} ms per action at 240 MHz ({ESP32_CYCLES_PER_MAC} cycles per MAC)",
            esp32_cycles / 1e6,
            esp32_cycles / ESP32_HZ * 1e3
        );
    }
    Ok(())
}
