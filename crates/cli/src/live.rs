//! `--live [ADDR]`: the run served to the Foxglove app while it runs (Foxglove's WebSocket
//! protocol, the `foxglove` crate's server), with the topics and schemas of the episode files.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::Context as _;
use clap::Args;
use dt_expert::{StepMessages, StepRecord, SCHEMAS};
use dt_sim::{RobotModel, StepInfo, Transition};
use foxglove::{PartialMetadata, RawChannel, Schema, WebSocketServerHandle};

/// The default address of `--live`.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// `--live` and `--realtime`.
#[derive(Debug, Clone, Default, Args)]
pub struct LiveArgs {
    /// Serve the run live to Foxglove (Open connection → Foxglove WebSocket → ws://ADDR) with
    /// the episode files' topics; one episode is shown at a time [default address:
    /// 127.0.0.1:8765; port 0 picks a free one].
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = DEFAULT_ADDR)]
    pub live: Option<String>,
    /// Run the episodes one at a time at wall-clock speed, for watching with --live.
    #[arg(long)]
    pub realtime: bool,
    /// Allow a --live address other than loopback (0.0.0.0, a LAN address): anyone who can
    /// reach it then watches the run, with no password.
    #[arg(long)]
    pub live_public: bool,
    /// A web page (its origin, `https://host[:port]`) allowed to connect from a browser besides
    /// the Foxglove web app; every other page is refused (clients that are not browsers send no
    /// origin and connect).
    #[arg(long, value_name = "ORIGIN")]
    pub live_origin: Vec<String>,
}

impl LiveArgs {
    /// Threads and batch to use: one episode at a time when paced.
    pub fn workers(&self, threads: usize) -> usize {
        if self.realtime {
            1
        } else {
            threads
        }
    }
}

struct Followed {
    /// The episode being shown.
    index: Option<usize>,
    /// Its return so far.
    total: f64,
    /// When it started (for --realtime).
    started: Instant,
    /// When the robot description was last sent.
    described: Option<Instant>,
    messages: StepMessages,
}

/// A live Foxglove server for one run.
pub struct Live {
    /// Drops (stops listening) before the server.
    _guard: crate::origin_guard::OriginGuard,
    server: Option<WebSocketServerHandle>,
    /// The server keeps only a weak reference to its context.
    _context: Arc<foxglove::Context>,
    channels: Vec<(&'static str, Arc<RawChannel>)>,
    followed: Mutex<Followed>,
    description: Vec<u8>,
    realtime: bool,
    dt: f32,
}

impl std::fmt::Debug for Live {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Live")
            .field("realtime", &self.realtime)
            .finish_non_exhaustive()
    }
}

fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// `HOST:PORT` (an IPv6 host in brackets) of `--live`.
fn host_port(addr: &str) -> anyhow::Result<(&str, u16)> {
    addr.rsplit_once(':')
        .and_then(|(h, p)| {
            p.parse::<u16>()
                .ok()
                .map(|p| (h.trim_matches(['[', ']']), p))
        })
        .ok_or_else(|| anyhow::anyhow!("--live {addr}: give HOST:PORT, e.g. {DEFAULT_ADDR}"))
}

/// One channel of `ctx` per topic of an episode file, with its JSON schema.
fn channels(ctx: &Arc<foxglove::Context>) -> anyhow::Result<Vec<(&'static str, Arc<RawChannel>)>> {
    let mut channels = Vec::new();
    for (topic, name) in SCHEMAS {
        let schema = serde_json::to_vec(&dt_expert::topic_schema(name))?;
        let channel = ctx
            .channel_builder(topic)
            .message_encoding("json")
            .schema(Schema::new(name, "jsonschema", schema))
            .build_raw()
            .with_context(|| format!("--live: channel {topic}"))?;
        channels.push((topic, channel));
    }
    Ok(channels)
}

impl Live {
    /// Starts the server `args` ask for (`None` without `--live`). `dt` is the control period.
    pub fn start(
        args: &LiveArgs,
        model: Arc<RobotModel>,
        urdf: &str,
        dt: f32,
    ) -> anyhow::Result<Option<Live>> {
        let Some(addr) = &args.live else {
            if args.realtime {
                anyhow::bail!("--realtime paces a run for watching it: add --live [ADDR]");
            }
            return Ok(None);
        };
        let (host, port) = host_port(addr)?;
        let ctx = foxglove::Context::new();
        let channels = channels(&ctx)?;
        let loopback = host == "localhost"
            || host
                .parse::<std::net::IpAddr>()
                .is_ok_and(|ip| ip.is_loopback());
        if !loopback && !args.live_public {
            anyhow::bail!(
                "--live {addr}: that serves the run (the robot's pose, IMU, actions and rewards) \
                 to anyone who can reach it, with no password; add --live-public to mean it, or \
                 use {DEFAULT_ADDR}"
            );
        }
        // The user's address is ours (the origin guard's); the Foxglove server sits behind it
        // on a loopback port of its own.
        let listener = std::net::TcpListener::bind((host, port)).map_err(|e| {
            anyhow::anyhow!("--live {addr}: cannot listen there ({e}); is another server on that port? pick another with --live HOST:PORT")
        })?;
        let server = foxglove::WebSocketServer::new()
            .name("tinydt")
            .context(&ctx)
            .bind("127.0.0.1", 0)
            .start_blocking()
            .map_err(|e| anyhow::anyhow!("--live: cannot start the Foxglove server ({e})"))?;
        let mut origins: Vec<String> = crate::origin_guard::DEFAULT_ORIGINS
            .iter()
            .map(|s| s.to_string())
            .collect();
        origins.extend(args.live_origin.iter().cloned());
        let guard =
            crate::origin_guard::OriginGuard::start(listener, server.port(), origins, |o| {
                eprintln!(
                "live: refused a browser connection from the page {o:?}; if it is yours, allow \
                 it with --live-origin {o}"
            )
            })
            .context("--live: cannot start the listener")?;
        eprintln!(
            "live: serving Foxglove at ws://{host}:{} (Foxglove: Open connection → Foxglove WebSocket)",
            guard.port()
        );
        if !loopback {
            eprintln!(
                "live: WARNING: --live-public: anyone who can reach {host}:{} watches this run \
                 (topics {}), with no password",
                guard.port(),
                SCHEMAS.map(|(t, _)| t).join(", ")
            );
        }
        Ok(Some(Live {
            _guard: guard,
            server: Some(server),
            _context: ctx,
            channels,
            followed: Mutex::new(Followed {
                index: None,
                total: 0.0,
                started: Instant::now(),
                described: None,
                messages: StepMessages::new(model),
            }),
            description: serde_json::to_vec(&serde_json::json!({ "data": urdf }))?,
            realtime: args.realtime,
            dt,
        }))
    }

    fn watched(&self) -> bool {
        self.channels.iter().any(|(_, c)| c.has_sinks())
    }

    /// A step of episode `index` (from any worker): shown if it is the episode being followed
    /// (the first to step after the last one ended) and someone is watching.
    pub fn step(&self, index: usize, t: &Transition<'_>) {
        let record = StepRecord {
            step: t.before.step,
            state: *t.state,
            action: *t.action,
            reward: t.step.reward,
        };
        self.show(index, &record, t.before, t.step.done);
    }

    /// A step with its record and ground truth (`drive`'s, say); `done` ends the episode.
    pub fn show(&self, index: usize, record: &StepRecord, info: &StepInfo, done: bool) {
        let watched = self.watched();
        if !watched && !self.realtime {
            return;
        }
        let Ok(mut f) = self.followed.lock() else {
            return;
        };
        match f.index {
            None => {
                f.index = Some(index);
                f.total = 0.0;
                f.started = Instant::now();
                f.described = None;
            }
            Some(i) if i != index => return,
            Some(_) => {}
        }
        f.total += record.reward as f64;
        if watched {
            let now = wall_ns();
            if f.described
                .is_none_or(|d| d.elapsed() > Duration::from_secs(2))
            {
                self.publish("/robot_description", &self.description, now);
                f.described = Some(Instant::now());
            }
            let total = f.total;
            let _ = f
                .messages
                .each(record, info, now, total, &mut |topic, data| {
                    self.publish(topic, data.as_bytes(), now);
                    Ok::<(), ()>(())
                });
        }
        if done {
            f.index = None;
        }
        if self.realtime {
            let due =
                f.started + Duration::from_secs_f64((record.step + 1) as f64 * self.dt as f64);
            drop(f);
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
    }

    fn publish(&self, topic: &str, data: &[u8], t_ns: u64) {
        if let Some((_, c)) = self.channels.iter().find(|(t, _)| *t == topic) {
            c.log_with_meta(
                data,
                PartialMetadata {
                    log_time: Some(t_ns),
                },
            );
        }
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        if let Some(server) = self.server.take() {
            let _ = server.stop();
        }
    }
}
