//! Size accounting: what a blob holds, counted by decoding it.

use dt_runtime::Model;

/// Parameter counts of a blob.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BlobStats {
    /// Every element of every tensor (structurally pruned tensors are smaller).
    pub params: usize,
    /// Elements that are exactly zero.
    pub zeros: usize,
}

impl BlobStats {
    /// Counts parameters and exact zeros, decoding every tensor.
    pub fn of(model: &Model<'_>) -> BlobStats {
        let mut s = BlobStats::default();
        for (_, t) in model.tensors() {
            let mut v = vec![0.0; t.rows() * t.cols()];
            if t.decode_into(&mut v).is_ok() {
                s.params += v.len();
                s.zeros += v.iter().filter(|x| **x == 0.0).count();
            }
        }
        s
    }

    /// Fraction of parameters that are zero (0 for an empty blob).
    pub fn sparsity(&self) -> f64 {
        self.zeros as f64 / self.params.max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sparsity_is_the_zero_fraction() {
        let s = BlobStats {
            params: 8,
            zeros: 2,
        };
        assert_eq!(s.sparsity(), 0.25);
        assert_eq!(BlobStats::default().sparsity(), 0.0);
    }
}
