//! Seeded dropout. candle's `ops::dropout` draws from the device's generator, which cannot be
//! seeded on the CPU, so training would not be reproducible; this one draws its masks from a
//! ChaCha8 stream that the trainer seeds per step.

use candle_core::Tensor;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::Result;

/// Dropout with probability `p` from a seeded stream, or none at all (evaluation).
#[derive(Debug, Clone)]
pub struct Dropout {
    p: f32,
    rng: Option<ChaCha8Rng>,
}

impl Dropout {
    /// No dropout: what inference uses.
    pub fn off() -> Dropout {
        Dropout { p: 0.0, rng: None }
    }

    /// Dropout with probability `p` (0 ≤ p < 1), its masks drawn from `seed`.
    pub fn seeded(p: f32, seed: u64) -> Dropout {
        Dropout {
            p,
            rng: (p > 0.0).then(|| ChaCha8Rng::seed_from_u64(seed)),
        }
    }

    /// Whether masks are drawn.
    pub fn is_on(&self) -> bool {
        self.rng.is_some()
    }

    /// Zeroes each element with probability `p` and scales the rest by `1/(1−p)`.
    pub fn apply(&mut self, x: &Tensor) -> Result<Tensor> {
        let Some(rng) = self.rng.as_mut() else {
            return Ok(x.clone());
        };
        let n = x.elem_count();
        let mut bits = vec![0u32; n];
        rng.fill(bits.as_mut_slice());
        // Keep an element when its 32 random bits are at or past p·2³².
        let threshold = (self.p as f64 * 4_294_967_296.0) as u64;
        let keep = 1.0 / (1.0 - self.p);
        let mask: Vec<f32> = bits
            .iter()
            .map(|&b| if (b as u64) >= threshold { keep } else { 0.0 })
            .collect();
        let mask = Tensor::from_vec(mask, x.shape(), x.device())?;
        Ok(x.mul(&mask)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn same_seed_same_mask_and_the_rate_is_right() {
        let x = Tensor::ones(10_000, candle_core::DType::F32, &Device::Cpu).unwrap();
        let a: Vec<f32> = Dropout::seeded(0.1, 7)
            .apply(&x)
            .unwrap()
            .to_vec1()
            .unwrap();
        let b: Vec<f32> = Dropout::seeded(0.1, 7)
            .apply(&x)
            .unwrap()
            .to_vec1()
            .unwrap();
        assert_eq!(a, b);
        let dropped = a.iter().filter(|v| **v == 0.0).count();
        assert!((800..1200).contains(&dropped), "{dropped} of 10000 dropped");
        let kept = a.iter().find(|v| **v != 0.0).unwrap();
        assert!((kept - 1.0 / 0.9).abs() < 1e-6);
        let off: Vec<f32> = Dropout::off().apply(&x).unwrap().to_vec1().unwrap();
        assert!(off.iter().all(|v| *v == 1.0));
    }
}
