//! `tinydt compress` (quantize, prune, fine-tune a checkpoint into a blob) and
//! `tinydt inspect FILE.tdt`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use dt_compress::{ExportOptions, Order, PruneSpec, Targets, Variant};
use dt_model::{Dataset, TrainConfig};
use dt_runtime::{Granularity, Kernel, Model, Plan, Policy, Scheme};
use serde_json::{json, Value};

use dt_eval::load::{parse_blob, read_blob, read_checkpoint};
use dt_study::records::write_atomic;

/// Which values share a scale.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum GranularityArg {
    /// One scale per tensor.
    Tensor,
    /// One scale per output channel (row).
    Channel,
    /// One scale per `--group-size` values of a row.
    Group,
}

/// Symmetric or asymmetric quantization.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SchemeArg {
    /// Codes centred on zero (1 bit: sign times mean magnitude).
    Symmetric,
    /// A zero point per group; the range always contains 0.
    Asymmetric,
}

/// Storage of the tensors that are not quantized.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FloatArg {
    /// IEEE single precision.
    F32,
    /// IEEE half precision.
    F16,
}

/// Tensor kinds `--quantize` can name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TargetArg {
    /// Weights of every linear layer.
    Linear,
    /// The timestep embedding.
    Embedding,
    /// Biases and LayerNorm parameters.
    Vectors,
}

/// Compress a checkpoint into a `.tdt` blob for dt-runtime.
#[derive(Debug, Args)]
pub struct CompressArgs {
    /// The checkpoint (`config.json` beside it is read when present).
    #[arg(long, value_name = "M.safetensors")]
    pub model: PathBuf,
    /// Where to write the blob.
    #[arg(long, value_name = "M.tdt")]
    pub out: PathBuf,
    /// Bits of the quantized tensors (1–8). Without it, every tensor is stored as f32.
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=8))]
    pub bits: Option<u8>,
    /// Which values share a scale.
    #[arg(long, value_enum, default_value_t = GranularityArg::Group)]
    pub granularity: GranularityArg,
    /// Values per scale with `--granularity group`.
    #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u16).range(1..))]
    pub group_size: u16,
    /// Symmetric or asymmetric codes.
    #[arg(long, value_enum, default_value_t = SchemeArg::Symmetric)]
    pub scheme: SchemeArg,
    /// Which tensors to quantize (comma-separated).
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "linear,embedding"
    )]
    pub quantize: Vec<TargetArg>,
    /// Storage of the other tensors [default: f16 with --bits, f32 without].
    #[arg(long, value_enum)]
    pub float: Option<FloatArg>,
    /// Never store tensors sparse (by default a tensor with exact zeros is stored as a
    /// bitmask plus its non-zeros when that is smaller).
    #[arg(long)]
    pub dense: bool,
    /// Fraction of the linear layers' connections to prune by L1 magnitude (PyTorch's
    /// `l1_unstructured`), among those structured pruning leaves.
    #[arg(long, default_value_t = 0.0, value_name = "F")]
    pub prune_unstructured: f32,
    /// Fraction of each block's MLP neurons to remove by the L2 norm of their connections
    /// (`ln_structured(n=2)`); removed neurons are physically gone from the blob.
    #[arg(long, default_value_t = 0.0, value_name = "F")]
    pub prune_structured: f32,
    /// Fraction of each block's attention heads to remove by L2 norm (one always stays).
    #[arg(long, default_value_t = 0.0, value_name = "F")]
    pub prune_heads: f32,
    /// Unstructured pruning with one threshold over all linear layers (`global_unstructured`)
    /// instead of per layer.
    #[arg(long)]
    pub prune_global: bool,
    /// `pq`: prune, then quantize (P+Q); `qp`: quantize, prune the quantized weights, then
    /// quantize again on export (Q+P).
    #[arg(long, value_enum, default_value_t = OrderArg::Pq)]
    pub order: OrderArg,
    /// Fine-tune after pruning for N steps, pruned weights held at zero (P+FT+Q). Default with
    /// --data: 20% of the steps the model was trained for (read from its
    /// `NAME.state.safetensors`, else 20% of the quick preset's 1500).
    #[arg(long, value_name = "N")]
    pub finetune_steps: Option<usize>,
    /// The demonstrations to fine-tune on (`tinydt collect --out DIR`).
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// Quantization-aware fine-tuning: the fine-tuning's forward pass sees the quantized
    /// weights, the gradient updates the float ones (straight-through estimator). Needs
    /// --bits and --data.
    #[arg(long)]
    pub qat: bool,
    /// Fine-tuning learning rate.
    #[arg(long, default_value_t = 3e-4)]
    pub lr: f64,
    /// Fine-tuning seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Which of pruning and quantization comes first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum OrderArg {
    /// Prune, then quantize.
    Pq,
    /// Quantize, then prune.
    Qp,
}

impl CompressArgs {
    /// The export options these flags describe.
    pub fn options(&self) -> ExportOptions {
        let has = |t| self.quantize.contains(&t);
        ExportOptions {
            bits: self.bits,
            scheme: match self.scheme {
                SchemeArg::Symmetric => Scheme::Symmetric,
                SchemeArg::Asymmetric => Scheme::Asymmetric,
            },
            granularity: match self.granularity {
                GranularityArg::Tensor => Granularity::Tensor,
                GranularityArg::Channel => Granularity::Channel,
                GranularityArg::Group => Granularity::Group(self.group_size),
            },
            targets: Targets {
                linear: has(TargetArg::Linear),
                embedding: has(TargetArg::Embedding),
                vectors: has(TargetArg::Vectors),
            },
            float16: match self.float {
                Some(f) => f == FloatArg::F16,
                None => self.bits.is_some(),
            },
            sparse: !self.dense,
        }
    }
}

/// The fine-tuning steps `args` ask for: `--finetune-steps`, or with `--data` 20% of the
/// model's own training.
fn finetune_steps(args: &CompressArgs) -> usize {
    match (args.finetune_steps, &args.data) {
        (Some(n), _) => n,
        (None, None) => 0,
        (None, Some(_)) => {
            let state = dt_model::sibling(&args.model, "state.safetensors");
            let trained = dt_model::saved_steps(&state).unwrap_or(1500);
            (trained / 5).max(1)
        }
    }
}

/// dt-compress's option errors in `tinydt compress`'s flags.
fn flag_error(e: &dt_compress::CompressError) -> anyhow::Error {
    use dt_compress::{BadOption as B, CompressError};
    let CompressError::Options(o) = e else {
        return anyhow::anyhow!("{e}");
    };
    match *o {
        B::PruneFraction { which, value } => {
            let flag = match which {
                "unstructured" => "--prune-unstructured",
                "structured" => "--prune-structured",
                _ => "--prune-heads",
            };
            anyhow::anyhow!("{flag} {value}: must be a fraction in [0, 1]")
        }
        B::Bits(b) => anyhow::anyhow!("--bits {b}: must be 1 to 8"),
        B::GroupSize => anyhow::anyhow!("--group-size must be at least 1"),
        B::QatNeedsBits => anyhow::anyhow!("--qat needs --bits"),
        B::QatNeedsSteps => anyhow::anyhow!("--qat needs --finetune-steps N (and --data DIR)"),
        B::OrderNeedsBits => {
            anyhow::anyhow!("--order qp needs --bits (there is nothing to quantize first)")
        }
        B::FinetuneNeedsData => anyhow::anyhow!("--finetune-steps needs --data DIR"),
        _ => anyhow::anyhow!("{e}"),
    }
}

impl CompressArgs {
    /// The variant these flags describe, fine-tuning for `steps`.
    fn variant(&self, steps: usize) -> Variant {
        Variant {
            export: self.options(),
            prune: PruneSpec {
                unstructured: self.prune_unstructured,
                structured: self.prune_structured,
                heads: self.prune_heads,
                global: self.prune_global,
            },
            order: match self.order {
                OrderArg::Pq => Order::PruneThenQuantize,
                OrderArg::Qp => Order::QuantizeThenPrune,
            },
            finetune_steps: steps,
            qat: self.qat,
            train: TrainConfig {
                lr: self.lr,
                warmup_steps: steps / 10,
                seed: self.seed,
                ..TrainConfig::default()
            },
        }
    }

    /// The demonstrations to fine-tune on, when there are steps to do.
    fn finetune_data(&self, steps: usize) -> anyhow::Result<Option<Dataset>> {
        match (&self.data, steps) {
            (_, 0) => Ok(None),
            (None, _) => bail!("--finetune-steps needs --data DIR (the demonstrations)"),
            (Some(dir), _) => {
                let name = dir.display().to_string();
                let trajectories = dt_eval::load::load_trajectories(dir)?;
                Dataset::new(trajectories, dt_sim::STATE_DIM, dt_sim::ACTION_DIM)
                    .map(Some)
                    .map_err(|e| anyhow::anyhow!("{name}: {e}"))
            }
        }
    }
}

/// Runs `tinydt compress`.
pub fn compress(args: &CompressArgs) -> anyhow::Result<()> {
    if args.out.extension().and_then(|e| e.to_str()) != Some("tdt") {
        bail!(
            "--out {}: the blob's name must end in .tdt",
            args.out.display()
        );
    }
    let ck = read_checkpoint(&args.model)?;
    let fp32_bytes = std::fs::metadata(&args.model)
        .with_context(|| format!("{}: cannot read", args.model.display()))?
        .len();
    let steps = finetune_steps(args);
    let variant = args.variant(steps);
    variant.validate().map_err(|e| flag_error(&e))?;
    let data = args.finetune_data(steps)?;
    let bar = crate::progress::progress(steps as u64, "fine-tuning steps");
    if steps == 0 {
        bar.finish_and_clear();
    }
    let made = dt_compress::compress(&ck, &variant, data.as_ref(), |p| {
        bar.set_position(p.step as u64);
        bar.set_message(format!("loss {:.5}", p.loss));
    })
    .map_err(|e| match e {
        dt_compress::CompressError::Options(_) => flag_error(&e),
        e => anyhow::anyhow!("{}: {e}", args.model.display()),
    });
    bar.finish_and_clear();
    let made = made?;
    write_atomic(&args.out, &made.blob)?;
    let model = Model::parse(&made.blob).map_err(|e| anyhow::anyhow!("written blob: {e}"))?;
    let written = Written {
        model: &model,
        fp32_bytes,
        steps,
        final_loss: made.log.last().map(|p| p.loss),
    };
    if args.json {
        println!("{}", written.json(args));
    } else {
        written.print(args);
    }
    Ok(())
}

/// A blob `tinydt compress` wrote, for its summary.
struct Written<'a> {
    model: &'a Model<'a>,
    fp32_bytes: u64,
    steps: usize,
    final_loss: Option<f32>,
}

impl Written<'_> {
    fn bytes(&self) -> usize {
        self.model.blob_bytes()
    }

    fn json(&self, args: &CompressArgs) -> Value {
        let model = self.model;
        let stats = dt_compress::BlobStats::of(model);
        let ratio = self.bytes() as f64 / self.fp32_bytes as f64;
        json!({
            "out": args.out.display().to_string(),
            "file_bytes": self.bytes(),
            "fp32_safetensors_bytes": self.fp32_bytes,
            "size_reduction": 1.0 - ratio,
            "size_ratio": ratio,
            "params": stats.params,
            "sparsity": stats.sparsity(),
            "scratch_bytes": model.scratch_bytes(),
            "bits": args.bits,
            "prune": {
                "unstructured": args.prune_unstructured,
                "structured": args.prune_structured,
                "heads": args.prune_heads,
                "global": args.prune_global,
                "order": match args.order { OrderArg::Pq => "pq", OrderArg::Qp => "qp" },
            },
            "finetune_steps": self.steps,
            "qat": args.qat,
            "finetune_final_loss": self.final_loss,
            "layers": layers_json(model),
        })
    }

    fn print(&self, args: &CompressArgs) {
        let stats = dt_compress::BlobStats::of(self.model);
        let ratio = self.bytes() as f64 / self.fp32_bytes as f64;
        println!(
            "wrote {}: {} bytes, {:.1}% of the fp32 checkpoint ({} bytes), {:.1}% smaller",
            args.out.display(),
            self.bytes(),
            100.0 * ratio,
            self.fp32_bytes,
            100.0 * (1.0 - ratio)
        );
        println!(
            "{} parameters, {:.1}% zero; inference needs {} bytes of scratch here, {} on a \
             microcontroller",
            stats.params,
            100.0 * stats.sparsity(),
            self.model.scratch_bytes(),
            4 * self.model.scratch_len_for(&Plan::new(Kernel::portable()))
        );
        if let Some(l) = self.final_loss {
            println!("fine-tuned {} steps, final loss {l:.5}", self.steps);
        }
    }
}

/// Every block's heads and MLP width.
fn layers_json(model: &Model<'_>) -> Vec<Value> {
    (0..model.config().n_layer)
        .map(|l| {
            let s = model.layer(l);
            json!({"n_head": s.n_head, "mlp": s.mlp})
        })
        .collect()
}

/// The JSON description `tinydt inspect FILE.tdt --json` prints.
pub fn inspect_json(path: &Path, model: &Model<'_>) -> Value {
    let c = model.config();
    let tensors: Vec<Value> = model
        .tensors()
        .map(|(slot, t)| {
            json!({
                "name": slot.to_string(),
                "shape": [t.rows(), t.cols()],
                "encoding": t.encoding().to_string(),
                "bits": t.encoding().bits(),
                "sparse": t.encoding().sparse,
                "stored": t.stored(),
                "bytes": t.data_bytes(),
            })
        })
        .collect();
    let layers = layers_json(model);
    let stats = dt_compress::BlobStats::of(model);
    json!({
        "file": path.display().to_string(),
        "format_version": dt_runtime::format::version_for(c.return_horizon),
        "config": {
            "state_dim": c.state_dim, "act_dim": c.act_dim, "context": c.context,
            "hidden": c.hidden, "n_layer": c.n_layer, "head_dim": c.head_dim,
            "max_ep_len": c.max_ep_len, "activation": format!("{:?}", c.activation).to_lowercase(),
            "action_tanh": c.action_tanh, "ln_eps": c.ln_eps, "return_scale": c.return_scale,
            "return_horizon": c.return_horizon,
        },
        "layers": layers,
        "tensors": tensors,
        "blob_bytes": model.blob_bytes(),
        "tensor_bytes": model.tensors().map(|(_, t)| t.data_bytes()).sum::<usize>(),
        "params": stats.params,
        "sparsity": stats.sparsity(),
        "scratch_bytes": model.scratch_bytes(),
        "kernel": Kernel::best().name(),
        "board_scratch_bytes": 4 * model.scratch_len_for(&Plan::new(Kernel::portable())),
        "policy_memory_bytes": 4 * Policy::memory_len(model),
        "carrying_policy_memory_bytes": 4 * Policy::carrying_memory_len(model),
        "carried_macs_per_action": model.carried_macs_per_action(),
        "macs_per_action": model.macs_per_action(),
    })
}

/// Inspect a file: a `.tdt` blob (config, every tensor's encoding and size, totals).
#[derive(Debug, Args)]
pub struct InspectArgs {
    /// The file to describe.
    #[arg(value_name = "FILE.tdt")]
    pub file: PathBuf,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Runs `tinydt inspect`.
pub fn inspect(args: &InspectArgs) -> anyhow::Result<()> {
    match args.file.extension().and_then(|e| e.to_str()) {
        Some("tdt") => {}
        Some("mcap") => return inspect_mcap(args),
        _ => bail!(
            "{}: inspect reads .tdt blobs and .mcap episodes",
            args.file.display()
        ),
    }
    let bytes = read_blob(&args.file)?;
    let model = parse_blob(&args.file, &bytes)?;
    let v = inspect_json(&args.file, &model);
    if args.json {
        println!("{v}");
        return Ok(());
    }
    let c = model.config();
    println!(
        "{}: tinydt blob v{}, {} bytes",
        args.file.display(),
        dt_runtime::format::version_for(model.config().return_horizon),
        model.blob_bytes()
    );
    println!(
        "config: state {} action {} K {} hidden {} blocks {} head_dim {} max_ep_len {} {:?}{} ln_eps {} return_scale {} return_horizon {}",
        c.state_dim, c.act_dim, c.context, c.hidden, c.n_layer, c.head_dim, c.max_ep_len,
        c.activation, if c.action_tanh { " tanh" } else { "" }, c.ln_eps, c.return_scale,
        c.return_horizon
    );
    for l in 0..c.n_layer {
        let s = model.layer(l);
        println!("block {l}: {} heads, MLP {}", s.n_head, s.mlp);
    }
    println!(
        "{:<34} {:>12} {:>20} {:>10}",
        "tensor", "shape", "encoding", "bytes"
    );
    for t in v["tensors"].as_array().into_iter().flatten() {
        println!(
            "{:<34} {:>12} {:>20} {:>10}",
            t["name"].as_str().unwrap_or(""),
            format!("{}x{}", t["shape"][0], t["shape"][1]),
            t["encoding"].as_str().unwrap_or(""),
            t["bytes"]
        );
    }
    println!(
        "total: {} parameters ({:.1}% zero), {} bytes of tensors in a {} byte blob",
        v["params"],
        100.0 * v["sparsity"].as_f64().unwrap_or(0.0),
        v["tensor_bytes"],
        v["blob_bytes"]
    );
    println!(
        "inference scratch: {} bytes with this CPU's {} kernel, {} bytes on a microcontroller \
         (the portable kernel, as the Cortex-M4F runs); a Policy here (scratch and its K-step \
         window): {} bytes",
        v["scratch_bytes"],
        v["kernel"].as_str().unwrap_or(""),
        v["board_scratch_bytes"],
        v["policy_memory_bytes"]
    );
    println!(
        "a Policy given {} bytes carries block 0's projections from step to step: {} MACs a \
         step instead of {} (the same actions)",
        v["carrying_policy_memory_bytes"], v["carried_macs_per_action"], v["macs_per_action"]
    );
    Ok(())
}

/// `tinydt inspect EPISODE.mcap`: topics, message counts, duration, and the episode's facts.
fn inspect_mcap(args: &InspectArgs) -> anyhow::Result<()> {
    let name = args.file.display().to_string();
    let bytes = std::fs::read(&args.file).with_context(|| format!("{name}: cannot read"))?;
    let file = dt_expert::inspect_episode(&bytes, &name)?;
    let topics: Vec<Value> = file
        .topics
        .iter()
        .map(|t| json!({"topic": t.topic, "schema": t.schema, "messages": t.messages}))
        .collect();
    let duration = file.duration_s;
    let t = &file.episode;
    let m = &t.meta;
    let v = json!({
        "file": name, "topics": topics, "messages": file.messages, "duration_s": duration,
        "attachments": file.attachments, "gait": m.gait, "velocity": m.velocity,
        "action_noise": m.action_noise, "return": m.episode_return, "length": m.length,
        "fell": m.fell, "forward_speed": m.forward_speed, "seed": m.seed,
    });
    if args.json {
        println!("{v}");
        return Ok(());
    }
    println!(
        "{name}: episode {} (seed {}), {} steps over {duration:.2} s, {} messages",
        m.index, m.seed, m.length, file.messages
    );
    println!(
        "gait {} at {:.3} m/s commanded, action noise {:.3} rad: return {:.2}, forward speed {:.3} m/s{}",
        m.gait, m.velocity, m.action_noise, m.episode_return, m.forward_speed, if m.fell { ", fell" } else { "" }
    );
    for topic in &topics {
        println!(
            "  {:<20} {:<26} {:>6}",
            topic["topic"].as_str().unwrap_or(""),
            topic["schema"].as_str().unwrap_or(""),
            topic["messages"]
        );
    }
    Ok(())
}
