//! What a blob costs on Bittle's own board, measured: its forward pass run on a Cortex-M4F under
//! QEMU by `crates/runtime/mcu/run-qemu.sh` (instructions counted with `-icount`), turned into
//! milliseconds on the ESP32's 240 MHz Xtensa LX6.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::error::{bail, Context};
use serde::{Deserialize, Serialize};

/// Bittle's ESP32 (BiBoard): Xtensa LX6 at 240 MHz.
pub const ESP32_HZ: f64 = 240e6;

/// LX6 cycles per counted Cortex-M4F instruction: 1, a floor. Both are in-order, single-issue
/// 32-bit cores with a single-precision FPU, whose integer instructions, SRAM loads and
/// multiply-adds issue at most one per cycle, and a forward pass is mostly loads and
/// multiply-adds over SRAM with few branches. What the LX6 adds (load-use and FPU-latency stalls,
/// flash-cache misses when the blob is read from flash) only raises the factor; a measurement
/// on a real BiBoard would pin it. The board's `tiny` model leaves room for 1.6 cycles per
/// instruction within the 20 ms of 50 Hz.
pub const LX6_CYCLES_PER_INSTRUCTION: f64 = 1.0;

/// The control period of the paper's task (50 Hz).
pub const CONTROL_MS: f64 = 20.0;

/// One blob on the board.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BoardRecord {
    /// Cortex-M4F instructions for one action on a full context (counted by QEMU).
    pub instructions_per_action: u64,
    /// What that takes on the ESP32: instructions × [`LX6_CYCLES_PER_INSTRUCTION`] / 240 MHz.
    pub esp32_ms: f64,
    /// Actions per second that allows.
    pub esp32_hz: f64,
    /// Scratch the board's (portable) kernel needs (bytes).
    pub scratch_bytes: u64,
    /// Largest difference between the board's action and the host's (`predict --portable`).
    pub max_abs_diff: f64,
    /// Instructions of one step of a `Policy` given the memory to carry block 0's
    /// projections (its window full and sliding): what a robot's loop runs.
    pub policy_instructions_per_action: Option<u64>,
    /// Its ESP32 time.
    pub policy_esp32_ms: Option<f64>,
    /// The memory that policy takes (bytes).
    pub policy_memory_bytes: Option<u64>,
}

impl BoardRecord {
    /// The ESP32 time of `instructions`.
    pub fn of(instructions: u64, scratch_bytes: u64, max_abs_diff: f64) -> BoardRecord {
        let ms = esp32_ms(instructions);
        BoardRecord {
            instructions_per_action: instructions,
            esp32_ms: ms,
            esp32_hz: 1e3 / ms,
            scratch_bytes,
            max_abs_diff,
            policy_instructions_per_action: None,
            policy_esp32_ms: None,
            policy_memory_bytes: None,
        }
    }

    /// The same record with a carrying policy's step of `instructions` in `memory_bytes`.
    pub fn with_policy(self, instructions: u64, memory_bytes: u64) -> BoardRecord {
        BoardRecord {
            policy_instructions_per_action: Some(instructions),
            policy_esp32_ms: Some(esp32_ms(instructions)),
            policy_memory_bytes: Some(memory_bytes),
            ..self
        }
    }
}

/// What `instructions` take on the ESP32, ms.
fn esp32_ms(instructions: u64) -> f64 {
    instructions as f64 * LX6_CYCLES_PER_INSTRUCTION / ESP32_HZ * 1e3
}

/// The QEMU script of this source tree.
fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../runtime/mcu/run-qemu.sh")
}

/// Whether the board can be run here; if not, why not (one line, what to install).
pub fn unavailable() -> Option<String> {
    let script = script();
    if !script.exists() {
        return Some(format!(
            "{} is missing (the board run needs tinydt's source tree)",
            script.display()
        ));
    }
    let runs = |cmd: &str, arg: &str| {
        Command::new(cmd)
            .arg(arg)
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if !runs("qemu-system-arm", "--version") {
        return Some(
            "qemu-system-arm is not installed (Debian: apt-get install qemu-system-arm)".into(),
        );
    }
    if !runs("python3", "--version") {
        return Some("python3 is not installed".into());
    }
    let has_target = Command::new("rustc")
        .args(["--print", "sysroot"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| PathBuf::from(String::from_utf8_lossy(&o.stdout).trim()))
        .is_some_and(|root| root.join("lib/rustlib/thumbv7em-none-eabihf").is_dir());
    if !has_target {
        return Some(
            "the thumbv7em-none-eabihf target is not installed (rustup target add thumbv7em-none-eabihf)"
                .into(),
        );
    }
    None
}

/// Runs `blob` on the emulated board (a full context, as `bench runtime` times) and returns its
/// measured cost. `tinydt` is the binary that checks the board's action (`predict`).
pub fn measure(blob: &Path, tinydt: &Path) -> crate::Result<BoardRecord> {
    let out = Command::new("bash")
        .arg(script())
        .arg(blob)
        .env("TINYDT", tinydt)
        .output()
        .with_context(|| format!("{}: cannot start the board run", script().display()))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let last = err.lines().last().unwrap_or("no message");
        bail!("{}: the board run failed: {last}", blob.display());
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().last().unwrap_or("");
    let v: serde_json::Value = serde_json::from_str(line)
        .with_context(|| format!("{}: the board run printed no JSON: {line}", blob.display()))?;
    let number = |k: &str| {
        v[k].as_f64()
            .with_context(|| format!("{}: the board run gave no `{k}`", blob.display()))
    };
    let record = BoardRecord::of(
        number("instructions_per_action")? as u64,
        number("scratch_bytes")? as u64,
        number("max_abs_diff")?,
    );
    Ok(record.with_policy(
        number("policy_instructions_per_action")? as u64,
        number("policy_memory_bytes")? as u64,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instructions_become_esp32_milliseconds() {
        // 4.8 M instructions at one cycle each on 240 MHz: 20 ms, the 50 Hz budget.
        let r = BoardRecord::of(4_800_000, 1000, 0.0);
        assert!((r.esp32_ms - CONTROL_MS).abs() < 1e-9);
        assert!((r.esp32_hz - 50.0).abs() < 1e-9);
    }
}
