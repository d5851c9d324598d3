//! How fast and how small the deployable path is (`tinydt bench runtime`): a blob's µs per
//! action on every kernel path this CPU runs, one context and batched, as a policy steps, with
//! int8 activations; its bytes and scratch; the peaks it is measured against; candle's and
//! PyTorch's forward of the same model; and its cost on Bittle's board.

use std::path::{Path, PathBuf};
use std::time::Instant;

use dt_compress::{checkpoint_config, import_blob, to_blob, ExportOptions};
use dt_model::{Checkpoint, DtConfig, Normalization};
use dt_runtime::{
    BatchPolicy, Context, Granularity, Kernel, Model, OwnedContext, OwnedPolicy, PackedModel, Plan,
};
use serde::Serialize;

use dt_eval::load::{blob_normalization, read_blob};

use crate::board::BoardRecord;
use crate::error::{bail, Context as _};
use crate::StudyError;

/// Whether the board run is measured.
#[derive(Debug, Clone)]
pub enum Board {
    /// Measured, with this `tinydt` binary checking the board's action (`predict`).
    With(PathBuf),
    /// Not measured, and why.
    Skip(String),
}

/// What [`measure`] times.
#[derive(Debug, Clone)]
pub struct RuntimeOptions {
    /// The blob (None: the paper-size model, randomly initialised, int4 with per-group
    /// scales of 32).
    pub model: Option<PathBuf>,
    /// Actions timed per path (split into 7 runs; the median run is reported, and for one
    /// context the fastest too). At least 7.
    pub iterations: u64,
    /// The Python interpreter to time PyTorch's forward with (`benches/infer_pytorch.py`).
    pub pytorch: Option<PathBuf>,
    /// The board run.
    pub board: Board,
    /// The kernel measured.
    pub kernel: Kernel,
}

/// Microseconds per call of one path: the median of its 7 runs (what every `*_us_per_action`
/// reports) and the fastest (on a shared machine noise only adds time, so the fastest run is
/// the cleanest figure, and the one to set against the best peak probe).
#[derive(Debug, Clone, Copy)]
struct Timing {
    median: f64,
    best: f64,
}

/// [`Timing`] of `f` over 7 runs of `n / 7` calls, after a warm-up.
fn time_runs(n: u64, mut f: impl FnMut() -> crate::Result<()>) -> crate::Result<Timing> {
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
    let summary = dt_sim::Summary::of(&runs);
    Ok(Timing {
        median: summary.median,
        best: runs.iter().copied().fold(f64::INFINITY, f64::min),
    })
}

/// Median microseconds per call of `f` over 7 runs of `n / 7` calls, after a warm-up.
fn time_per_call(n: u64, f: impl FnMut() -> crate::Result<()>) -> crate::Result<f64> {
    Ok(time_runs(n, f)?.median)
}

/// Contexts per pass in the batched measurement (the evaluation's default batch).
const BENCH_BATCH: usize = dt_eval::DEFAULT_BATCH;

/// What `tinydt bench runtime --json` prints.
#[derive(Debug, Serialize)]
#[allow(missing_docs)]
pub struct RuntimeBench {
    pub model: String,
    pub kernel: &'static str,
    pub us_per_action: f64,
    pub decoded_us_per_action: f64,
    pub packed_bytes: usize,
    pub batch: usize,
    pub batched_us_per_action: f64,
    pub batched_fraction_of_peak: f64,
    pub batched_q8_us_per_action: f64,
    pub batched_q8_fraction_of_peak: Option<f64>,
    /// A policy's step on a full, sliding window (what a robot and the evaluation run): one
    /// episode, and a batch of episodes in lockstep, per action. Block 0's projections of the
    /// window's older tokens are carried from the step before, so a step does fewer MACs than
    /// `macs_per_action`.
    pub policy_us_per_action: f64,
    pub batched_policy_us_per_action: f64,
    pub policy_macs_per_action: u64,
    /// The same step of one episode with int8 activations (the latency a robot's host sees on
    /// the int8 path).
    pub q8_policy_us_per_action: f64,
    pub portable_us_per_action: f64,
    pub avx2_us_per_action: Option<f64>,
    pub avx2_q8_us_per_action: Option<f64>,
    pub avx_vnni_q8_us_per_action: Option<f64>,
    pub q8_us_per_action: f64,
    pub q8_best_us_per_action: f64,
    pub q8_peak_gmacs_per_sec: Option<f64>,
    pub q8_fraction_of_peak: Option<f64>,
    pub q8_best_fraction_of_peak: Option<f64>,
    pub q8_packed_bytes: usize,
    pub q8_scratch_bytes: usize,
    pub q8_max_abs_diff_vs_f32: f32,
    pub candle_us_per_action: Option<f64>,
    pub speedup_vs_candle: Option<f64>,
    pub pytorch_us_per_action: Option<f64>,
    pub q8_speedup_vs_pytorch: Option<f64>,
    pub blob_bytes: usize,
    /// Scratch of one context with the kernel measured.
    pub scratch_bytes: usize,
    /// Scratch of one context on a microcontroller (the portable kernel, what the
    /// Cortex-M4F runs).
    pub board_scratch_bytes: usize,
    pub macs_per_action: u64,
    pub peak_gmacs_per_sec: f64,
    pub peak_bound_us_per_action: f64,
    pub fraction_of_peak: f64,
    /// The fastest of the 7 runs of one context, and its fraction of the best peak probe.
    pub best_us_per_action: f64,
    pub best_fraction_of_peak: f64,
    /// The board run: instructions per action counted on a Cortex-M4F, and the ESP32 time.
    pub esp32: Option<crate::board::BoardRecord>,
    /// Why there is no board run.
    pub esp32_not_measured: Option<String>,
    pub max_abs_diff_vs_candle: Option<f32>,
}

/// The blob to measure and how to name it.
fn load(model: Option<&Path>) -> crate::Result<(Vec<u8>, String)> {
    Ok(match model {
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
    })
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max)
}

/// One context at a time: the fastest kernel with its weights packed (what a host policy
/// runs; its action returned), the same decoding weights per product (a microcontroller's
/// way), portable, AVX2 (when the fastest is another) and int8 activations (packed).
struct SingleTimes {
    fast: Timing,
    action: Vec<f32>,
    decoded_us: f64,
    portable_us: f64,
    /// AVX2, weights packed: f32 and int8 µs per action.
    avx2: Option<(f64, f64)>,
    /// AVX-VNNI, weights packed, int8 µs per action.
    avx_vnni_q8: Option<f64>,
    q8: Timing,
    q8_diff: f32,
}

/// µs per action of `packed` on one context, its action into `out`.
fn time_packed(
    packed: &PackedModel<'_>,
    ctx: &Context<'_>,
    n: u64,
    out: &mut [f32],
) -> crate::Result<Timing> {
    let mut scratch = vec![0.0; packed.scratch_len()];
    let mut qscratch = vec![0i8; packed.qscratch_len()];
    time_runs(n, || {
        Ok(packed.infer_batch(std::slice::from_ref(ctx), &mut scratch, &mut qscratch, out)?)
    })
}

fn time_single(
    model: &Model<'_>,
    ctx: &Context<'_>,
    n: u64,
    fast: Kernel,
) -> crate::Result<SingleTimes> {
    let mut out = vec![0.0; model.config().act_dim];
    let packed = PackedModel::new(*model, Plan::new(fast))?;
    let fast_time = time_packed(&packed, ctx, n, &mut out)?;
    let action = out.clone();
    let mut scratch = vec![0.0; model.scratch_len()];
    let mut time_kernel = |kernel: Kernel, out: &mut Vec<f32>| {
        time_per_call(n, || {
            Ok(model.infer_with(kernel, ctx, &mut scratch, out)?)
        })
    };
    let decoded_us = time_kernel(fast, &mut out)?;
    if out != action {
        bail!("packed and decoded weights gave different actions: a bug, please report it");
    }
    // The portable kernel decodes per product: with `--kernel portable` that was the run
    // just timed.
    let portable_us = if fast == Kernel::portable() {
        decoded_us
    } else {
        time_kernel(Kernel::portable(), &mut out)?
    };
    // The AVX2 kernel too when the measured one is another (what a CPU without AVX-512
    // runs, in the same run): packed, f32 and int8.
    let avx2 = match Kernel::avx2() {
        Some(k) if k != fast => {
            let f32 = PackedModel::new(*model, Plan::new(k))?;
            let q8 = PackedModel::new(*model, Plan::new(k).with_int8(true))?;
            Some((
                time_packed(&f32, ctx, n, &mut out)?.median,
                time_packed(&q8, ctx, n, &mut out)?.median,
            ))
        }
        _ => None,
    };
    // And the AVX-VNNI kernel's int8 path (AVX2 panels with 256-bit `vpdpbusd`).
    let avx_vnni_q8 = match Kernel::avx_vnni() {
        Some(k) if k != fast => {
            let q8 = PackedModel::new(*model, Plan::new(k).with_int8(true))?;
            Some(time_packed(&q8, ctx, n, &mut out)?.median)
        }
        _ => None,
    };
    let q8 = PackedModel::new(*model, Plan::new(fast).with_int8(true))?;
    let q8_time = time_packed(&q8, ctx, n, &mut out)?;
    Ok(SingleTimes {
        fast: fast_time,
        q8_diff: max_abs_diff(&out, &action),
        action,
        decoded_us,
        portable_us,
        avx2,
        avx_vnni_q8,
        q8: q8_time,
    })
}

/// Lockstep evaluation's path: [`BENCH_BATCH`] full contexts in one pass of the packed
/// model, µs per action. Checks the batch's first action is `single` (bit for bit).
fn time_batched(
    model: &Model<'_>,
    plan: &Plan,
    ctx: &Context<'_>,
    n: u64,
    single: Option<&[f32]>,
) -> crate::Result<f64> {
    let act_dim = model.config().act_dim;
    let packed = PackedModel::new(*model, *plan)?;
    let mut scratch = vec![0.0; packed.scratch_len()];
    let mut codes = vec![0i8; packed.qscratch_len()];
    let contexts = vec![*ctx; plan.batch];
    let mut out = vec![0.0; plan.batch * act_dim];
    let us = time_per_call(n.div_ceil(plan.batch as u64).max(5), || {
        Ok(packed.infer_batch(&contexts, &mut scratch, &mut codes, &mut out)?)
    })? / plan.batch as f64;
    if single.is_some_and(|a| out[..act_dim] != *a) {
        bail!("a batched action differs from the single one: a bug, please report it");
    }
    Ok(us)
}

/// A policy's steady state: `plan.batch` episodes (an [`OwnedPolicy`] for one, else a
/// [`BatchPolicy`]) whose windows are full and slide each step, µs per action.
fn time_policy(model: &Model<'_>, plan: &Plan, n: u64) -> crate::Result<f64> {
    let c = model.config();
    let full = OwnedContext::full(c);
    let obs = &full.states[..c.state_dim];
    let batch = plan.batch;
    let target = 100.0;
    let mut actions = vec![0.0; batch * c.act_dim];
    let mut step: Box<dyn FnMut() -> crate::Result<()>> = if batch == 1 {
        let mut policy = OwnedPolicy::with_plan(*model, *plan, target)?;
        Box::new(move || Ok(policy.act(obs, 1.0, &mut actions)?))
    } else {
        let mut policy = BatchPolicy::new(*model, *plan, target)?;
        let slots: Vec<usize> = (0..batch).collect();
        let (views, rewards) = (vec![obs; batch], vec![1.0; batch]);
        Box::new(move || Ok(policy.act(&slots, &views, &rewards, &mut actions)?))
    };
    for _ in 0..c.context {
        step()?;
    }
    let calls = n.div_ceil(batch as u64).max(7);
    Ok(time_per_call(calls, step)? / batch as f64)
}

/// candle's f32 forward of the same model: µs per action and the largest difference from
/// the runtime's `action` (`None` when candle cannot represent the model).
fn candle_parity(
    bytes: &[u8],
    model: &Model<'_>,
    ctx: &Context<'_>,
    action: &[f32],
    n: u64,
) -> crate::Result<Option<(f64, f32)>> {
    let Some(cfg) = checkpoint_config(model) else {
        return Ok(None);
    };
    let norm = blob_normalization(model);
    let base = Checkpoint::init(&cfg, norm.clone(), 0)?;
    let candle = import_blob(bytes, &base)?.model()?;
    let mut candle_action = Vec::new();
    let us = time_per_call(n.min(140), || {
        candle_action = candle.act(&norm, ctx)?;
        Ok(())
    })?;
    let diff = max_abs_diff(&candle_action, action);
    if diff.is_nan() || diff > 1e-4 {
        bail!("the runtime and candle disagree by {diff} on this model: a bug, please report it");
    }
    Ok(Some((us, diff)))
}

/// PyTorch's forward of the same model shape (transformers' decision transformer, random
/// weights, one thread), µs per action; `None` when transformers cannot represent the blob
/// (blocks of different sizes).
fn pytorch_us(python: &std::path::Path, model: &Model<'_>, n: u64) -> crate::Result<Option<f64>> {
    let Some(c) = checkpoint_config(model) else {
        eprintln!("note: --pytorch skipped: the blob's blocks differ in size, which transformers' model cannot hold");
        return Ok(None);
    };
    let arg = |v: usize| v.to_string();
    let args = [
        ("--iterations", n.min(350).to_string()),
        ("--state-dim", arg(c.state_dim)),
        ("--act-dim", arg(c.act_dim)),
        ("--context", arg(c.context)),
        ("--hidden", arg(c.hidden)),
        ("--layers", arg(c.n_layer)),
        ("--heads", arg(c.n_head)),
        ("--mlp", arg(c.mlp)),
        ("--activation", c.activation.hf_name().to_string()),
        ("--max-ep-len", arg(c.max_ep_len)),
        ("--threads", "1".to_string()),
    ];
    let flat: Vec<&str> = args.iter().flat_map(|(k, v)| [*k, v.as_str()]).collect();
    let out = super::python::python_bench("--pytorch", python, "infer_pytorch.py", &flat)?;
    let us = out["us_per_action"].as_f64();
    Ok(Some(us.context(
        "--pytorch: benches/infer_pytorch.py printed no us_per_action",
    )?))
}

/// Probes of each peak, after all the timings (a probe before a timed run would slow it: the
/// clock drops after sustained AVX-512 work), of 20 M rounds each (about 70 ms).
const PEAK_PROBES: usize = 3;

/// The best rate (MAC/s) of [`PEAK_PROBES`] runs of `probe` (which returns the MACs it did,
/// `None` where the kernel has no such units), so that one taken while this shared machine is
/// slow does not lower the peak and raise the fractions of it.
fn best_rate(mut probe: impl FnMut() -> crate::Result<Option<u64>>) -> crate::Result<Option<f64>> {
    let mut best = None::<f64>;
    for _ in 0..PEAK_PROBES {
        let start = Instant::now();
        let Some(macs) = probe()? else {
            return Ok(None);
        };
        let rate = macs as f64 / start.elapsed().as_secs_f64();
        best = Some(best.map_or(rate, |b| b.max(rate)));
    }
    Ok(best)
}

/// What this core's FMA units do at best (MAC/s).
fn peak_macs_per_sec(kernel: Kernel) -> crate::Result<f64> {
    let best = best_rate(|| {
        let (macs, checksum) = kernel.peak_probe(std::hint::black_box(20_000_000));
        if !checksum.is_finite() {
            bail!("the peak probe overflowed");
        }
        Ok(Some(macs))
    })?;
    best.context("the f32 peak probe gave no rate: a bug, please report it")
}

/// What this core's int8 dot-product units do at best (MAC/s), on a kernel with int8 panels.
fn int8_peak_macs_per_sec(kernel: Kernel) -> crate::Result<Option<f64>> {
    best_rate(|| {
        Ok(kernel
            .int8_peak_probe(std::hint::black_box(20_000_000))
            .map(|(macs, checksum)| {
                std::hint::black_box(checksum);
                macs
            }))
    })
}

/// Measures `options.model` (or the paper-size model, random int4 weights): every path's
/// µs per action, bytes, peaks and baselines, in one run.
pub fn measure(options: &RuntimeOptions) -> crate::Result<RuntimeBench> {
    let (bytes, source) = load(options.model.as_deref())?;
    let model = Model::parse(&bytes).map_err(|e| StudyError::invalid(format!("{source}: {e}")))?;
    let full = OwnedContext::full(model.config());
    let ctx = full.view();
    let n = options.iterations;
    let fast = options.kernel;
    // First, so that a wrong `--pytorch` fails before minutes of timing.
    let pytorch = match &options.pytorch {
        Some(python) => pytorch_us(python, &model, n)?,
        None => None,
    };
    let single = time_single(&model, &ctx, n, fast)?;
    let plan = Plan::new(fast).with_batch(BENCH_BATCH);
    let batched_us = time_batched(&model, &plan, &ctx, n, Some(&single.action))?;
    let batched_q8_us = time_batched(&model, &plan.with_int8(true), &ctx, n, None)?;
    let policy_us = time_policy(&model, &plan.with_batch(1), n)?;
    let batched_policy_us = time_policy(&model, &plan, n)?;
    let q8_policy_us = time_policy(&model, &plan.with_batch(1).with_int8(true), n)?;
    let candle = candle_parity(&bytes, &model, &ctx, &single.action, n)?;
    let macs = model.macs_per_action();
    let peak = peak_macs_per_sec(fast)?;
    let peak_bound_us = macs as f64 / peak * 1e6;
    let q8_peak = int8_peak_macs_per_sec(fast)?;
    let fraction = |peak: f64, us: f64| macs as f64 / peak * 1e6 / us;
    let packed_bytes = |int8| -> crate::Result<usize> {
        Ok(PackedModel::new(model, Plan::new(fast).with_int8(int8))?.packed_bytes())
    };
    let (esp32, esp32_not_measured) = board_run(options, &bytes)?;
    Ok(RuntimeBench {
        model: source,
        kernel: fast.name(),
        us_per_action: single.fast.median,
        decoded_us_per_action: single.decoded_us,
        packed_bytes: packed_bytes(false)?,
        batch: BENCH_BATCH,
        batched_us_per_action: batched_us,
        batched_fraction_of_peak: fraction(peak, batched_us),
        batched_q8_us_per_action: batched_q8_us,
        batched_q8_fraction_of_peak: q8_peak.map(|p| fraction(p, batched_q8_us)),
        policy_us_per_action: policy_us,
        batched_policy_us_per_action: batched_policy_us,
        policy_macs_per_action: model.carried_macs_per_action(),
        q8_policy_us_per_action: q8_policy_us,
        portable_us_per_action: single.portable_us,
        avx2_us_per_action: single.avx2.map(|a| a.0),
        avx2_q8_us_per_action: single.avx2.map(|a| a.1),
        avx_vnni_q8_us_per_action: single.avx_vnni_q8,
        q8_us_per_action: single.q8.median,
        q8_best_us_per_action: single.q8.best,
        q8_peak_gmacs_per_sec: q8_peak.map(|p| p / 1e9),
        q8_fraction_of_peak: q8_peak.map(|p| fraction(p, single.q8.median)),
        q8_best_fraction_of_peak: q8_peak.map(|p| fraction(p, single.q8.best)),
        q8_packed_bytes: packed_bytes(true)?,
        q8_scratch_bytes: 4 * model.scratch_len_q8() + model.qscratch_len(),
        q8_max_abs_diff_vs_f32: single.q8_diff,
        candle_us_per_action: candle.map(|c| c.0),
        speedup_vs_candle: candle.map(|c| c.0 / single.fast.median),
        pytorch_us_per_action: pytorch,
        q8_speedup_vs_pytorch: pytorch.map(|p| p / single.q8.median),
        blob_bytes: bytes.len(),
        scratch_bytes: 4 * model.scratch_len_for(&Plan::new(fast)),
        board_scratch_bytes: 4 * model.scratch_len_for(&Plan::new(Kernel::portable())),
        macs_per_action: macs,
        peak_gmacs_per_sec: peak / 1e9,
        peak_bound_us_per_action: peak_bound_us,
        fraction_of_peak: fraction(peak, single.fast.median),
        best_us_per_action: single.fast.best,
        best_fraction_of_peak: fraction(peak, single.fast.best),
        esp32,
        esp32_not_measured,
        max_abs_diff_vs_candle: candle.map(|c| c.1),
    })
}

/// The blob on the emulated board, unless the options say not to or the board run is
/// unavailable (then why).
fn board_run(
    options: &RuntimeOptions,
    bytes: &[u8],
) -> crate::Result<(Option<BoardRecord>, Option<String>)> {
    let tinydt = match &options.board {
        Board::Skip(why) => return Ok((None, Some(why.clone()))),
        Board::With(tinydt) => tinydt,
    };
    if let Some(why) = crate::board::unavailable() {
        return Ok((None, Some(why)));
    }
    let file = match &options.model {
        Some(path) => path.clone(),
        None => {
            let path =
                std::env::temp_dir().join(format!("tinydt-bench-{}.tdt", std::process::id()));
            std::fs::write(&path, bytes)
                .with_context(|| format!("{}: cannot write", path.display()))?;
            path
        }
    };
    let measured = crate::board::measure(&file, tinydt);
    if options.model.is_none() {
        let _ = std::fs::remove_file(&file);
    }
    Ok((Some(measured?), None))
}
