//! Choosing a model among its training snapshots by how they walk: every candidate (and its
//! 4-bit variant) run on selection episodes, judged by the worse of the two against the
//! expert on the same episodes ([`Selection::choose`]). What the pipeline records in
//! `models/train.json`.

use serde::{Deserialize, Serialize};

/// How a model's snapshot was chosen: every candidate run on selection episodes (seeds apart
/// from the evaluation's), those that go forward at the floor or faster kept, then those within
/// the drift cap, then those with the expert's gait; the best return among what is left chosen
/// (the fastest, when none reaches the floor).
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
    /// The expert's stride frequency on the same episodes (Hz); 0 in runs from before the gait
    /// test.
    #[serde(default)]
    pub expert_stride: f64,
    /// Whether the chosen one strides like the expert ([`Yardstick::gait_met`], its worse
    /// variant's stride and rear duty); false in runs from before the gait test.
    #[serde(default)]
    pub gait_met: bool,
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
    /// Its stride frequency there (Hz; 0 in runs from before the gait test).
    #[serde(default)]
    pub stride_frequency: f64,
    /// The fraction of the time its rear toes are down there (0 in runs from before the gait
    /// test).
    #[serde(default)]
    pub rear_duty: f64,
    /// The same snapshot quantized as the run's Q4 (where it makes one): scored too, so the
    /// choice is a model whose shipped variant also walks.
    #[serde(default)]
    pub q4: Option<Score>,
    /// The snapshot's checkpoint.
    pub file: std::path::PathBuf,
}

/// A snapshot variant's mean return, forward speed, lateral drift and gait on the selection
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
    /// Stride frequency (Hz; 0 in runs from before the gait test).
    #[serde(default)]
    pub stride_frequency: f64,
    /// The fraction of the time the rear toes are down (0 in runs from before the gait test).
    #[serde(default)]
    pub rear_duty: f64,
}

impl Score {
    /// The means of `summary`.
    pub fn of(summary: &dt_sim::EvalSummary) -> Score {
        Score {
            selection_return: summary.reward.mean,
            forward_speed: summary.forward_speed.mean,
            lateral_drift: summary.lateral_drift.mean,
            stride_frequency: summary.gait.stride_frequency,
            rear_duty: summary.gait.rear_duty(),
        }
    }
}

/// The worse of a candidate's scores, each term on its own.
#[derive(Debug, Clone, Copy)]
struct Worst {
    /// The lower return.
    ret: f64,
    /// The lower forward speed.
    speed: f64,
    /// The larger |drift|.
    drift: f64,
    /// The stride further from the expert's.
    stride: f64,
    /// The larger rear-toe duty.
    rear_duty: f64,
}

impl Candidate {
    /// Its fp32 scores.
    pub fn score(&self) -> Score {
        Score {
            selection_return: self.selection_return,
            forward_speed: self.forward_speed,
            lateral_drift: self.lateral_drift,
            stride_frequency: self.stride_frequency,
            rear_duty: self.rear_duty,
        }
    }

    /// The worse of its scores (fp32's and Q4's, where there is one), term by term: for the
    /// stride, the one further from `expert_stride`.
    fn worst(&self, expert_stride: f64) -> Worst {
        let scores = [Some(self.score()), self.q4];
        let each = || scores.iter().flatten();
        let off = |stride: f64| (stride - expert_stride).abs();
        let stride = each()
            .map(|s| s.stride_frequency)
            .fold(
                self.stride_frequency,
                |w, x| if off(x) > off(w) { x } else { w },
            );
        Worst {
            ret: each()
                .map(|s| s.selection_return)
                .fold(f64::INFINITY, f64::min),
            speed: each()
                .map(|s| s.forward_speed)
                .fold(f64::INFINITY, f64::min),
            drift: each().map(|s| s.lateral_drift.abs()).fold(0.0, f64::max),
            stride,
            rear_duty: each().map(|s| s.rear_duty).fold(0.0, f64::max),
        }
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
    /// The expert's stride frequency (Hz).
    pub expert_stride: f64,
    /// The floor: this fraction of the expert's speed.
    pub floor_fraction: f64,
}

impl Yardstick {
    /// Whether a stride of `stride` Hz with the rear toes down `rear_duty` of the time is the
    /// expert's gait: within [`Selection::STRIDE_TOLERANCE`] of its frequency with the rear
    /// feet lifted at least 1 − [`Selection::MAX_REAR_DUTY`] of the time (not the shuffle the
    /// paper's reward pays: half the stride, the rear feet down 95% of the time).
    pub fn gait_met(&self, stride: f64, rear_duty: f64) -> bool {
        (stride - self.expert_stride).abs() <= Selection::STRIDE_TOLERANCE * self.expert_stride
            && rear_duty <= Selection::MAX_REAR_DUTY
    }
}

impl Selection {
    /// How far a candidate's mean |drift| may exceed the expert's (m).
    pub const DRIFT_MARGIN: f64 = 0.3;
    /// How far a candidate's stride may be from the expert's (a fraction of it).
    pub const STRIDE_TOLERANCE: f64 = 0.25;
    /// The most of the time a candidate's rear toes may be down.
    pub const MAX_REAR_DUTY: f64 = 0.9;

    /// The choice among `candidates`, each judged by its worse score (fp32's or Q4's): the
    /// best return among those at the floor or faster, within the drift cap and with the
    /// expert's gait; else among those at the floor and within the cap; else among those at
    /// the floor with the gait; else among those at the floor; else the fastest. The issue's
    /// own order: forward, straight, the expert's gait, then return (which alone picks the
    /// shuffle the paper's reward pays more).
    pub fn choose(candidates: Vec<Candidate>, by: Yardstick) -> Option<Selection> {
        let floor = by.floor_fraction * by.expert_speed;
        let cap = by.expert_drift + Self::DRIFT_MARGIN;
        let worst: Vec<Worst> = candidates
            .iter()
            .map(|c| c.worst(by.expert_stride))
            .collect();
        let best = |keep: &dyn Fn(Worst) -> bool, key: &dyn Fn(Worst) -> f64| {
            (0..worst.len())
                .filter(|&i| keep(worst[i]))
                .max_by(|&a, &b| key(worst[a]).total_cmp(&key(worst[b])))
        };
        let ret = |w: Worst| w.ret;
        let walks = |w: Worst| w.speed >= floor;
        let straight = |w: Worst| walks(w) && w.drift <= cap;
        let gait = |w: Worst| by.gait_met(w.stride, w.rear_duty);
        let all_three = best(&|w| straight(w) && gait(w), &ret);
        let straight = all_three.or_else(|| best(&straight, &ret));
        let walking_with_gait = straight.or_else(|| best(&|w| walks(w) && gait(w), &ret));
        let walking = walking_with_gait.or_else(|| best(&walks, &ret));
        let chosen = walking.or_else(|| best(&|_| true, &|w| w.speed))?;
        Some(Selection {
            chosen,
            episodes: by.episodes,
            expert_speed: by.expert_speed,
            expert_drift: by.expert_drift,
            floor_fraction: by.floor_fraction,
            floor_met: walking.is_some(),
            drift_met: straight.is_some(),
            expert_stride: by.expert_stride,
            gait_met: gait(worst[chosen]),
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
            stride_frequency: 2.0,
            rear_duty: 0.85,
            q4: None,
            file: format!("s{step}").into(),
        }
    }

    const BY: Yardstick = Yardstick {
        episodes: 16,
        expert_speed: 0.1,
        expert_drift: 0.1,
        expert_stride: 2.0,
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
            forward_speed: 0.01,
            ..standing_q4.score()
        });
        let c = vec![standing_q4, cand(6, 300.0, 0.08, 0.0)];
        assert_eq!(Selection::choose(c, BY).unwrap().winner().step, 6);
    }

    #[test]
    fn among_straight_walkers_the_expert_s_gait_comes_before_the_return() {
        // The best return shuffles (half the stride, rear feet down 95% of the time); the
        // next strides like the expert but its Q4 shuffles; the third walks like it in both.
        let mut shuffle = cand(1, 400.0, 0.09, 0.0);
        (shuffle.stride_frequency, shuffle.rear_duty) = (1.2, 0.95);
        let mut q4_shuffles = cand(2, 350.0, 0.09, 0.0);
        q4_shuffles.q4 = Some(Score {
            stride_frequency: 1.4,
            ..q4_shuffles.score()
        });
        let c = vec![shuffle.clone(), q4_shuffles, cand(3, 280.0, 0.08, 0.1)];
        let s = Selection::choose(c, BY).unwrap();
        assert_eq!((s.winner().step, s.gait_met, s.drift_met), (3, true, true));
        // No walker with the gait: the best straight walker, said so.
        let s = Selection::choose(vec![shuffle.clone(), cand(4, 200.0, 0.02, 0.0)], BY).unwrap();
        assert_eq!((s.winner().step, s.gait_met, s.drift_met), (1, false, true));
        // No straight walker: one with the gait before the shuffle.
        shuffle.lateral_drift = 0.6;
        let c = vec![
            shuffle,
            cand(5, 230.0, 0.08, 0.5),
            cand(6, 500.0, 0.01, 0.0),
        ];
        let s = Selection::choose(c, BY).unwrap();
        assert_eq!((s.winner().step, s.gait_met, s.drift_met), (5, true, false));
        assert!(BY.gait_met(2.5, 0.9) && !BY.gait_met(2.6, 0.8) && !BY.gait_met(2.0, 0.91));
    }
}
