//! Choosing a model among its training snapshots by how they walk: every candidate (and its
//! 4-bit variant) run on selection episodes, judged by the worse of the two against the
//! expert on the same episodes ([`Selection::choose`]). What the pipeline records in
//! `models/train.json`.

use serde::{Deserialize, Serialize};

/// How a model's snapshot was chosen: every candidate run on selection episodes (seeds apart
/// from the evaluation's), those that go forward at the floor or faster kept, the best return
/// among them chosen (the fastest, when none reaches the floor).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Selection {
    /// Index of the chosen one in `candidates`.
    pub chosen: usize,
    /// Episodes each candidate ran.
    pub episodes: usize,
    /// The expert's mean forward speed on the same episodes (m/s).
    pub expert_speed: f64,
    /// The expert's mean |lateral drift| there (m); 0 in runs from before the drift cap.
    #[serde(default)]
    pub expert_drift: f64,
    /// The floor: this fraction of the expert's speed.
    pub floor_fraction: f64,
    /// Whether the chosen one reached the floor.
    pub floor_met: bool,
    /// Whether it also kept within the drift cap (the expert's + [`Selection::DRIFT_MARGIN`]);
    /// false in runs from before the cap.
    #[serde(default)]
    pub drift_met: bool,
    /// Every snapshot considered.
    pub candidates: Vec<Candidate>,
}

/// One snapshot a selection considered.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Candidate {
    /// Which student (0 for the decision transformer itself).
    pub student: usize,
    /// Its training seed.
    pub seed: u64,
    /// The optimizer step of the snapshot.
    pub step: usize,
    /// Its mean return on the selection episodes.
    pub selection_return: f64,
    /// Its mean forward speed there (m/s).
    pub forward_speed: f64,
    /// Its mean lateral drift there (m).
    pub lateral_drift: f64,
    /// The same snapshot quantized as the run's Q4 (where it makes one): scored too, so the
    /// choice is a model whose shipped variant also walks.
    #[serde(default)]
    pub q4: Option<Score>,
    /// The snapshot's checkpoint.
    pub file: std::path::PathBuf,
}

/// A snapshot variant's mean return, forward speed and lateral drift on the selection
/// episodes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Score {
    /// Mean return.
    pub selection_return: f64,
    /// Mean forward speed (m/s).
    pub forward_speed: f64,
    /// Mean lateral drift (m).
    pub lateral_drift: f64,
}

impl Score {
    /// The means of `summary`.
    pub fn of(summary: &dt_sim::EvalSummary) -> Score {
        Score {
            selection_return: summary.reward.mean,
            forward_speed: summary.forward_speed.mean,
            lateral_drift: summary.lateral_drift.mean,
        }
    }
}

impl Candidate {
    /// The worse of its scores (fp32's and Q4's, where there is one): return, speed and
    /// |drift|.
    fn worst(&self) -> (f64, f64, f64) {
        let mut w = (
            self.selection_return,
            self.forward_speed,
            self.lateral_drift.abs(),
        );
        if let Some(q) = self.q4 {
            w = (
                w.0.min(q.selection_return),
                w.1.min(q.forward_speed),
                w.2.max(q.lateral_drift.abs()),
            );
        }
        w
    }
}

/// What a selection compares a candidate with: the expert on the same episodes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Yardstick {
    /// Selection episodes.
    pub episodes: usize,
    /// The expert's mean forward speed (m/s).
    pub expert_speed: f64,
    /// The expert's mean |lateral drift| (m).
    pub expert_drift: f64,
    /// The floor: this fraction of the expert's speed.
    pub floor_fraction: f64,
}

impl Selection {
    /// How far a candidate's mean |drift| may exceed the expert's (m).
    pub const DRIFT_MARGIN: f64 = 0.3;

    /// The choice among `candidates`, each judged by its worse score (fp32's or Q4's): the
    /// best return among those at the floor or faster and within the drift cap; else among
    /// those at the floor; else the fastest.
    pub fn choose(candidates: Vec<Candidate>, by: Yardstick) -> Option<Selection> {
        let floor = by.floor_fraction * by.expert_speed;
        let cap = by.expert_drift + Self::DRIFT_MARGIN;
        type Worst = (f64, f64, f64);
        let best = |keep: &dyn Fn(Worst) -> bool, key: &dyn Fn(Worst) -> f64| {
            candidates
                .iter()
                .enumerate()
                .filter(|(_, c)| keep(c.worst()))
                .max_by(|a, b| key(a.1.worst()).total_cmp(&key(b.1.worst())))
                .map(|(i, _)| i)
        };
        let straight = best(&|(_, v, d)| v >= floor && d <= cap, &|(r, _, _)| r);
        let walking = straight.or_else(|| best(&|(_, v, _)| v >= floor, &|(r, _, _)| r));
        let chosen = walking.or_else(|| best(&|_| true, &|(_, v, _)| v))?;
        Some(Selection {
            chosen,
            episodes: by.episodes,
            expert_speed: by.expert_speed,
            expert_drift: by.expert_drift,
            floor_fraction: by.floor_fraction,
            floor_met: walking.is_some(),
            drift_met: straight.is_some(),
            candidates,
        })
    }

    /// The chosen candidate.
    pub fn winner(&self) -> &Candidate {
        &self.candidates[self.chosen]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cand(step: usize, ret: f64, speed: f64, drift: f64) -> Candidate {
        Candidate {
            student: 0,
            seed: 0,
            step,
            selection_return: ret,
            forward_speed: speed,
            lateral_drift: drift,
            q4: None,
            file: format!("s{step}").into(),
        }
    }

    const BY: Yardstick = Yardstick {
        episodes: 16,
        expert_speed: 0.1,
        expert_drift: 0.1,
        floor_fraction: 0.5,
    };

    #[test]
    fn selection_takes_the_best_straight_walker_else_a_walker_else_the_fastest() {
        // The highest return turns on the spot (0.02 m/s): the floor (half of 0.1) leaves it;
        // the next drifts 1 m sideways, past the cap (0.1 + 0.3 m).
        let c = vec![
            cand(1, 400.0, 0.02, 0.0),
            cand(2, 350.0, 0.09, -1.0),
            cand(3, 300.0, 0.08, 0.2),
            cand(4, 250.0, 0.09, 0.0),
        ];
        let s = Selection::choose(c, BY).unwrap();
        assert_eq!((s.winner().step, s.floor_met, s.drift_met), (3, true, true));
        // Every walker drifts: the best walker.
        let c = vec![cand(1, 400.0, 0.02, 0.0), cand(2, 350.0, 0.09, -1.0)];
        let s = Selection::choose(c, BY).unwrap();
        assert_eq!(
            (s.winner().step, s.floor_met, s.drift_met),
            (2, true, false)
        );
        // None walks: the fastest.
        let c = vec![cand(1, 400.0, 0.02, 0.0), cand(2, 300.0, 0.03, 0.0)];
        let s = Selection::choose(c, BY).unwrap();
        assert_eq!((s.winner().step, s.floor_met), (2, false));
        assert!(Selection::choose(Vec::new(), BY).is_none());
        // A snapshot whose Q4 stands still is judged by it.
        let mut standing_q4 = cand(5, 500.0, 0.1, 0.0);
        standing_q4.q4 = Some(Score {
            selection_return: 450.0,
            forward_speed: 0.01,
            lateral_drift: 0.0,
        });
        let c = vec![standing_q4, cand(6, 300.0, 0.08, 0.0)];
        assert_eq!(Selection::choose(c, BY).unwrap().winner().step, 6);
    }
}
