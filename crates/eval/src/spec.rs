//! What to evaluate: a typed policy and the target it is conditioned on.

use std::path::PathBuf;

use dt_expert::GaitKind;

use crate::error::{EvalError, Result};

/// The policy names [`PolicySpec::parse`] takes, for a command's help.
pub const POLICY_NAMES: &str = "The policy: `stand` (hold the balance pose), `trot` (open-loop trot, period 0.5 s), `expert` (the inverse-kinematics expert, see --gait and --velocity), a `.tdt` blob (run by dt-runtime, the deployable path) or a `.safetensors` checkpoint (a decision transformer or the BC baseline, run by candle).";

/// A policy to run.
#[derive(Debug, Clone, PartialEq)]
pub enum PolicySpec {
    /// Hold the balance pose.
    Stand,
    /// The open-loop trot (period 0.5 s).
    Trot,
    /// The inverse-kinematics expert, without action noise, paced for the servos.
    Expert {
        /// Its gait.
        gait: GaitKind,
        /// Its commanded forward speed (m/s).
        velocity: f32,
    },
    /// A `.tdt` blob run by dt-runtime (the deployable path) on its fastest kernel.
    Blob {
        /// The file.
        path: PathBuf,
        /// Activations quantized to int8 before the products with quantized weights.
        int8: bool,
    },
    /// A `.safetensors` checkpoint run by candle: a decision transformer or the BC baseline.
    Checkpoint {
        /// The file.
        path: PathBuf,
    },
}

impl PolicySpec {
    /// `stand`, `trot`, `expert` (of `gait` at `velocity`), `FILE.tdt` (with `int8`) or
    /// `FILE.safetensors`: the names `tinydt eval` and `drive` take. The gait is read only
    /// for the expert.
    pub fn parse(name: &str, gait: &str, velocity: f32, int8: bool) -> Result<PolicySpec> {
        match name {
            "stand" => return Ok(PolicySpec::Stand),
            "trot" => return Ok(PolicySpec::Trot),
            "expert" => {
                return Ok(PolicySpec::Expert {
                    gait: GaitKind::parse(gait)?,
                    velocity,
                })
            }
            _ => {}
        }
        let path = PathBuf::from(name);
        match path.extension().and_then(|e| e.to_str()) {
            Some("tdt") => Ok(PolicySpec::Blob { path, int8 }),
            Some("safetensors") => Ok(PolicySpec::Checkpoint { path }),
            _ => Err(EvalError::invalid(format!(
                "--policy {name}: expected stand, trot, expert, a .tdt blob or a .safetensors checkpoint"
            ))),
        }
    }

    /// A blob at `path` on its fastest kernel, f32 activations.
    pub fn blob(path: impl Into<PathBuf>) -> PolicySpec {
        PolicySpec::Blob {
            path: path.into(),
            int8: false,
        }
    }

    /// Its name as `--policy` gives it: `stand`, `trot`, `expert` or the file.
    pub fn name(&self) -> String {
        match self {
            PolicySpec::Stand => "stand".into(),
            PolicySpec::Trot => "trot".into(),
            PolicySpec::Expert { .. } => "expert".into(),
            PolicySpec::Blob { path, .. } | PolicySpec::Checkpoint { path } => {
                path.display().to_string()
            }
        }
    }

    /// Its file, for a blob or a checkpoint.
    pub fn file(&self) -> Option<&std::path::Path> {
        match self {
            PolicySpec::Blob { path, .. } | PolicySpec::Checkpoint { path } => Some(path),
            _ => None,
        }
    }

    /// Whether it is conditioned on a target return (a blob or a checkpoint may be; a BC
    /// checkpoint ignores it).
    pub fn is_model(&self) -> bool {
        self.file().is_some()
    }

    /// This policy at the model's own default target return.
    pub fn run(self) -> PolicyRun {
        PolicyRun {
            spec: self,
            target_return: None,
        }
    }
}

/// A policy and the return a decision transformer is conditioned on.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyRun {
    /// The policy.
    pub spec: PolicySpec,
    /// The target return (None: the model's default, the best demonstration return or with
    /// a return horizon the best reward rate held throughout).
    pub target_return: Option<f32>,
}

impl PolicyRun {
    /// The same policy at `target`.
    pub fn at(&self, target: f32) -> PolicyRun {
        PolicyRun {
            spec: self.spec.clone(),
            target_return: Some(target),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn policy_names_parse() {
        let p = |s| PolicySpec::parse(s, "trot", 0.2, false);
        assert_eq!(p("trot").unwrap(), PolicySpec::Trot);
        assert!(matches!(p("m.tdt"), Ok(PolicySpec::Blob { .. })));
        assert!(matches!(
            p("m.safetensors"),
            Ok(PolicySpec::Checkpoint { .. })
        ));
        assert!(matches!(
            p("expert"),
            Ok(PolicySpec::Expert {
                gait: GaitKind::Trot,
                ..
            })
        ));
        assert!(p("walk")
            .unwrap_err()
            .to_string()
            .contains("expected stand"));
        assert!(PolicySpec::parse("expert", "hop", 0.2, false).is_err());
        assert!(PolicySpec::parse("stand", "hop", 0.2, false).is_ok());
        assert_eq!(p("dir/m.tdt").unwrap().name(), "dir/m.tdt");
    }
}
