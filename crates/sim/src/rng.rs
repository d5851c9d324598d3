//! Seeded randomness: every random number of an episode comes from its seed.

use rand::{Rng as _, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The seed of episode `index` of a run seeded with `run_seed` (SplitMix64 of the pair), so
/// episodes are independent of each other and of the order or thread they run in.
pub fn episode_seed(run_seed: u64, index: u64) -> u64 {
    splitmix64(splitmix64(run_seed) ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

/// One round of SplitMix64.
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seeded generator (ChaCha8) with the few distributions the simulator needs.
#[derive(Debug, Clone)]
pub struct Rng(ChaCha8Rng);

impl Rng {
    /// A generator seeded with `seed`; `stream` separates independent uses of one seed.
    pub fn new(seed: u64, stream: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        Self(rng)
    }

    /// Uniform in `[lo, hi)` (returns `lo` when the range is empty).
    pub fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        if hi <= lo {
            return lo;
        }
        lo + (hi - lo) * self.0.random::<f32>()
    }

    /// Uniform in `[-half, half)`.
    pub fn symmetric(&mut self, half: f32) -> f32 {
        self.uniform(-half, half)
    }

    /// Normal with mean 0 and standard deviation `std` (Box–Muller).
    pub fn normal(&mut self, std: f32) -> f32 {
        if std == 0.0 {
            return 0.0;
        }
        let u1 = 1.0 - self.0.random::<f64>();
        let u2 = self.0.random::<f64>();
        let z = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
        (z * std as f64) as f32
    }

    /// Exponential with the given mean.
    pub fn exponential(&mut self, mean: f32) -> f32 {
        let u = 1.0 - self.0.random::<f64>();
        (-(u.ln()) * mean as f64) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episode_seeds_differ_and_repeat() {
        assert_eq!(episode_seed(7, 3), episode_seed(7, 3));
        assert_ne!(episode_seed(7, 3), episode_seed(7, 4));
        assert_ne!(episode_seed(7, 3), episode_seed(8, 3));
    }

    #[test]
    fn normal_has_the_requested_spread() {
        let mut rng = Rng::new(1, 0);
        let xs: Vec<f32> = (0..20_000).map(|_| rng.normal(2.0)).collect();
        let mean = xs.iter().sum::<f32>() / xs.len() as f32;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / xs.len() as f32;
        assert!(mean.abs() < 0.05, "{mean}");
        assert!((var.sqrt() - 2.0).abs() < 0.05, "{}", var.sqrt());
    }
}
