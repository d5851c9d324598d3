//! Training data: plain trajectories, the normalisation they imply, and batches of
//! windows sampled from them.

use candle_core::{Device, Tensor};
use rand::Rng;

use crate::error::{ModelError, Result};
use crate::model::Batch;
use crate::norm::Normalization;

use dt_runtime::Trajectory;

/// Trajectories checked for sizes and finiteness, with their returns-to-go.
#[derive(Debug, Clone)]
pub struct Dataset {
    state_dim: usize,
    act_dim: usize,
    trajectories: Vec<Trajectory>,
    returns_to_go: Vec<Vec<f32>>,
    /// `ends[i]`: steps in trajectories `0..=i` (for sampling steps uniformly).
    ends: Vec<usize>,
}

/// A sampled batch and the actions it should predict (`[b, k, act_dim]`, normalised).
#[derive(Debug, Clone)]
pub struct Sample {
    /// Inputs.
    pub batch: Batch,
    /// Targets: the window's own actions.
    pub targets: Tensor,
}

impl Dataset {
    /// Checks every trajectory (`i` in the message is its index) and computes returns-to-go.
    pub fn new(trajectories: Vec<Trajectory>, state_dim: usize, act_dim: usize) -> Result<Dataset> {
        if trajectories.is_empty() {
            return Err(ModelError::BadInput("the dataset has no trajectory".into()));
        }
        let mut ends = Vec::with_capacity(trajectories.len());
        let mut total = 0;
        let mut returns_to_go = Vec::with_capacity(trajectories.len());
        for (i, t) in trajectories.iter().enumerate() {
            let n = t.len();
            if n == 0 || t.states.len() != n * state_dim || t.actions.len() != n * act_dim {
                return Err(ModelError::BadInput(format!(
                    "trajectory {i}: {} rewards need {} states and {} actions values, found {} and {}",
                    n,
                    n * state_dim,
                    n * act_dim,
                    t.states.len(),
                    t.actions.len()
                )));
            }
            let all = t.states.iter().chain(&t.actions).chain(&t.rewards);
            if all.into_iter().any(|v| !v.is_finite()) {
                return Err(ModelError::BadInput(format!(
                    "trajectory {i}: NaN or infinity"
                )));
            }
            returns_to_go.push(returns_to_go_of(&t.rewards));
            total += n;
            ends.push(total);
        }
        Ok(Dataset {
            state_dim,
            act_dim,
            trajectories,
            returns_to_go,
            ends,
        })
    }

    /// The trajectories.
    pub fn trajectories(&self) -> &[Trajectory] {
        &self.trajectories
    }

    /// Total number of steps.
    pub fn steps(&self) -> usize {
        self.ends.last().copied().unwrap_or(0)
    }

    /// The best total return of any trajectory.
    pub fn best_return(&self) -> f32 {
        self.trajectories
            .iter()
            .map(Trajectory::total_return)
            .fold(f32::MIN, f32::max)
    }

    /// The best `fraction` of trajectories by return (at least one), ties by index: the data
    /// of filtered behaviour cloning.
    pub fn best_fraction(&self, fraction: f32) -> Result<Dataset> {
        if !(fraction > 0.0 && fraction <= 1.0) {
            return Err(ModelError::BadInput(format!(
                "the fraction of trajectories to keep must be in (0, 1], not {fraction}"
            )));
        }
        let mut order: Vec<usize> = (0..self.trajectories.len()).collect();
        let ret: Vec<f32> = self.trajectories.iter().map(|t| t.total_return()).collect();
        order.sort_by(|a, b| ret[*b].total_cmp(&ret[*a]).then(a.cmp(b)));
        let keep = ((fraction * order.len() as f32).round() as usize).clamp(1, order.len());
        let mut kept: Vec<usize> = order[..keep].to_vec();
        kept.sort_unstable();
        let trajs = kept
            .into_iter()
            .map(|i| self.trajectories[i].clone())
            .collect();
        Dataset::new(trajs, self.state_dim, self.act_dim)
    }

    /// The return token of step `t` of trajectory `i`, for episodes of `max_ep_len` steps:
    /// its return-to-go (`horizon` 0), or the mean reward per step over the next `horizon`
    /// steps, the steps after a fall counting as zero and the episode's time limit cutting
    /// the horizon short (what [`dt_runtime::return_token`] asks for at run time).
    pub fn return_token(&self, i: usize, t: usize, horizon: usize, max_ep_len: usize) -> f32 {
        horizon_token(&self.returns_to_go[i], t, horizon, max_ep_len)
    }

    /// The normalisation the data implies, for a return token over `horizon` steps (0: to
    /// the episode's end) in episodes of `max_ep_len` steps: per-component state mean and
    /// standard deviation over every step (the deviation floored at 1e-3, so a constant input
    /// cannot blow up), actions centred on the middle of their range and scaled so the range
    /// spans ±1/1.1 of the tanh output, and returns divided by the best return (at least 1),
    /// or with a horizon by the 99th percentile of the reward rates (at least 1e-3).
    pub fn normalization(&self, horizon: usize, max_ep_len: usize) -> Normalization {
        let (sd, ad) = (self.state_dim, self.act_dim);
        let n = self.steps() as f64;
        let mut sum = vec![0.0f64; sd];
        let mut sq = vec![0.0f64; sd];
        let mut lo = vec![f32::MAX; ad];
        let mut hi = vec![f32::MIN; ad];
        for t in &self.trajectories {
            for row in t.states.chunks_exact(sd) {
                for (j, v) in row.iter().enumerate() {
                    sum[j] += *v as f64;
                }
            }
            for row in t.actions.chunks_exact(ad) {
                for (j, v) in row.iter().enumerate() {
                    lo[j] = lo[j].min(*v);
                    hi[j] = hi[j].max(*v);
                }
            }
        }
        let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
        for t in &self.trajectories {
            for row in t.states.chunks_exact(sd) {
                for (j, v) in row.iter().enumerate() {
                    sq[j] += (*v as f64 - mean[j]).powi(2);
                }
            }
        }
        Normalization {
            state_mean: mean.iter().map(|m| *m as f32).collect(),
            state_std: sq
                .iter()
                .map(|s| ((s / n).sqrt() as f32).max(1e-3))
                .collect(),
            action_offset: (0..ad).map(|j| 0.5 * (lo[j] + hi[j])).collect(),
            action_scale: (0..ad)
                .map(|j| (0.55 * (hi[j] - lo[j])).max(1e-3))
                .collect(),
            return_scale: self.return_scale(horizon, max_ep_len),
            return_horizon: horizon,
        }
    }

    fn return_scale(&self, horizon: usize, max_ep_len: usize) -> f32 {
        if horizon == 0 {
            return self.best_return().max(1.0);
        }
        let mut rates: Vec<f32> = (0..self.trajectories.len())
            .flat_map(|i| {
                (0..self.trajectories[i].len())
                    .map(move |t| self.return_token(i, t, horizon, max_ep_len))
            })
            .collect();
        rates.sort_by(f32::total_cmp);
        let at = ((rates.len() - 1) as f64 * 0.99).round() as usize;
        rates[at].max(1e-3)
    }

    /// `batch` windows of `k` steps, each ending at a step drawn uniformly from all steps (so
    /// episodes are drawn in proportion to their length). A window near the start of its
    /// episode is left-padded: zeros with mask 0. Timesteps past `max_ep_len − 1` are clamped.
    pub fn sample(
        &self,
        norm: &Normalization,
        k: usize,
        batch: usize,
        max_ep_len: usize,
        rng: &mut impl Rng,
    ) -> Result<Sample> {
        let (sd, ad) = (self.state_dim, self.act_dim);
        let mut states = vec![0.0f32; batch * k * sd];
        let mut actions = vec![0.0f32; batch * k * ad];
        let mut rtg = vec![0.0f32; batch * k];
        let mut timesteps = vec![0u32; batch * k];
        let mut mask = vec![0.0f32; batch * k];
        for b in 0..batch {
            let step = rng.random_range(0..self.steps());
            let ti = self.ends.partition_point(|e| *e <= step);
            let start = if ti == 0 { 0 } else { self.ends[ti - 1] };
            let end = step - start;
            let traj = &self.trajectories[ti];
            let n = (end + 1).min(k);
            let first = end + 1 - n;
            for i in 0..n {
                let (t, row) = (first + i, b * k + (k - n) + i);
                for j in 0..sd {
                    states[row * sd + j] =
                        (traj.states[t * sd + j] - norm.state_mean[j]) / norm.state_std[j];
                }
                for j in 0..ad {
                    actions[row * ad + j] =
                        (traj.actions[t * ad + j] - norm.action_offset[j]) / norm.action_scale[j];
                }
                rtg[row] =
                    self.return_token(ti, t, norm.return_horizon, max_ep_len) / norm.return_scale;
                timesteps[row] = t.min(max_ep_len - 1) as u32;
                mask[row] = 1.0;
            }
        }
        let dev = Device::Cpu;
        let actions = Tensor::from_vec(actions, (batch, k, ad), &dev)?;
        Ok(Sample {
            batch: Batch {
                states: Tensor::from_vec(states, (batch, k, sd), &dev)?,
                actions: actions.clone(),
                returns_to_go: Tensor::from_vec(rtg, (batch, k, 1), &dev)?,
                timesteps: Tensor::from_vec(timesteps, (batch, k), &dev)?,
                mask: Tensor::from_vec(mask, (batch, k), &dev)?,
            },
            targets: actions,
        })
    }
}

/// [`Dataset::return_token`] from a trajectory's returns-to-go.
fn horizon_token(rtg: &[f32], t: usize, horizon: usize, max_ep_len: usize) -> f32 {
    if horizon == 0 {
        return rtg[t];
    }
    let end = (t + horizon).min(rtg.len());
    let after = rtg.get(end).copied().unwrap_or(0.0);
    let steps = horizon.min(max_ep_len.saturating_sub(t)).max(1);
    (rtg[t] - after) / steps as f32
}

/// `rtg[t] = r[t] + r[t+1] + …`, summed in f64 from the end.
pub fn returns_to_go_of(rewards: &[f32]) -> Vec<f32> {
    let mut out = vec![0.0; rewards.len()];
    let mut acc = 0.0f64;
    for (t, r) in rewards.iter().enumerate().rev() {
        acc += *r as f64;
        out[t] = acc as f32;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn traj(len: usize, base: f32) -> Trajectory {
        Trajectory {
            states: (0..len * 2).map(|i| base + i as f32).collect(),
            actions: (0..len).map(|i| base + 0.5 * i as f32).collect(),
            rewards: vec![1.0; len],
        }
    }

    #[test]
    fn horizon_tokens_are_reward_rates_with_falls_as_zero() {
        let rtg = returns_to_go_of(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(horizon_token(&rtg, 1, 0, 10), 9.0);
        // Steps 1 and 2 of a 10-step episode: (2 + 3) / 2.
        assert_eq!(horizon_token(&rtg, 1, 2, 10), 2.5);
        // The episode ended (fell) after step 3: the missing steps count as zero.
        assert_eq!(horizon_token(&rtg, 2, 4, 10), 7.0 / 4.0);
        // The time limit cuts the horizon: step 3 of a 4-step episode has one step left.
        assert_eq!(horizon_token(&rtg, 3, 4, 4), 4.0);
        // And it agrees with what a policy asks for at the same point of a steady episode.
        let steady = returns_to_go_of(&[2.0; 8]);
        let asked = dt_runtime::return_token(steady[3], 3, 4, 8, 10.0);
        assert_eq!(horizon_token(&steady, 3, 4, 8), asked);
    }

    #[test]
    fn returns_to_go_count_down() {
        assert_eq!(returns_to_go_of(&[1.0, 2.0, 3.0]), vec![6.0, 5.0, 3.0]);
    }

    #[test]
    fn bad_trajectories_are_refused_by_index() {
        let mut bad = traj(3, 0.0);
        bad.states.pop();
        let e = Dataset::new(vec![traj(2, 0.0), bad], 2, 1).unwrap_err();
        assert!(e.to_string().contains("trajectory 1"), "{e}");
        let mut nan = traj(3, 0.0);
        nan.rewards[1] = f32::NAN;
        assert!(Dataset::new(vec![nan], 2, 1).is_err());
        assert!(Dataset::new(vec![], 2, 1).is_err());
    }

    #[test]
    fn windows_are_left_padded_and_steps_drawn_by_length() {
        let d = Dataset::new(vec![traj(2, 0.0), traj(8, 100.0)], 2, 1).unwrap();
        let norm = Normalization::identity(2, 1);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let s = d.sample(&norm, 4, 500, 1000, &mut rng).unwrap();
        let mask: Vec<Vec<f32>> = s.batch.mask.to_vec2().unwrap();
        let ts: Vec<Vec<u32>> = s.batch.timesteps.to_vec2().unwrap();
        let first: Vec<Vec<f32>> = s
            .batch
            .states
            .narrow(2, 0, 1)
            .unwrap()
            .squeeze(2)
            .unwrap()
            .to_vec2()
            .unwrap();
        let mut long = 0;
        for b in 0..500 {
            let pad = mask[b].iter().filter(|m| **m == 0.0).count();
            // Padding first, then consecutive timesteps ending at the drawn step.
            assert!(mask[b][..pad].iter().all(|m| *m == 0.0));
            assert!(mask[b][pad..].iter().all(|m| *m == 1.0));
            for i in pad + 1..4 {
                assert_eq!(ts[b][i], ts[b][i - 1] + 1);
            }
            assert_eq!(pad, 3usize.saturating_sub(ts[b][3] as usize));
            if first[b][3] >= 100.0 {
                long += 1;
            }
        }
        // 8 of the 10 steps are in the long episode.
        assert!((350..450).contains(&long), "{long}");
    }

    #[test]
    fn normalization_centres_states_and_spans_actions() {
        let d = Dataset::new(vec![traj(4, 0.0)], 2, 1).unwrap();
        let n = d.normalization(0, 1000);
        assert_eq!(n.state_mean, vec![3.0, 4.0]);
        assert!((n.state_std[0] - 5.0f32.sqrt()).abs() < 1e-6);
        assert_eq!(n.action_offset, vec![0.75]);
        assert!((n.action_scale[0] - 0.825).abs() < 1e-6);
        assert_eq!(n.return_scale, 4.0);
        // With a horizon: the rate of reward per step (1 here, everywhere).
        let h = d.normalization(2, 4);
        assert_eq!((h.return_scale, h.return_horizon), (1.0, 2));
    }

    #[test]
    fn the_best_fraction_keeps_the_highest_returns() {
        let mut a = traj(3, 0.0);
        a.rewards = vec![5.0; 3];
        let d = Dataset::new(vec![traj(3, 0.0), a.clone(), traj(2, 0.0)], 2, 1).unwrap();
        let best = d.best_fraction(0.34).unwrap();
        assert_eq!(best.trajectories(), &[a]);
        assert!(d.best_fraction(0.0).is_err());
    }
}
