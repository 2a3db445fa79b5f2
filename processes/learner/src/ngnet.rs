//! Normalized Gaussian network (Moody & Darken 1989; the paper's ref. \[13\]).
//!
//! f(x) = Σ_i w_i b_i(x), b_i(x) = a_i(x) / Σ_j a_j(x), a_i(x) = exp(−½ Σ_k ((x_k − c_ik)/s_k)²),
//! with centres on a regular grid over the (standardised) feature range. The basis is a
//! partition of unity (Σ b_i = 1), so a constant weight vector gives a constant function and
//! far from every centre the nearest unit dominates instead of everything decaying to zero.

use serde::{Deserialize, Serialize};

/// An NGnet over `dim` inputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NgNet {
    dim: usize,
    /// Centres, `units × dim`, row-major.
    centres: Vec<f64>,
    /// Widths per input dimension.
    widths: Vec<f64>,
    /// Output weights.
    pub weights: Vec<f64>,
}

impl NgNet {
    /// A grid of `per_dim` centres per dimension spanning [lo, hi] in each, widths equal to the
    /// grid spacing, weights `init`.
    pub fn grid(dim: usize, per_dim: usize, lo: f64, hi: f64, init: f64) -> Self {
        let per_dim = per_dim.max(1);
        let step = if per_dim > 1 {
            (hi - lo) / (per_dim - 1) as f64
        } else {
            hi - lo
        };
        let units = per_dim.pow(dim as u32);
        let mut centres = Vec::with_capacity(units * dim);
        for u in 0..units {
            let mut k = u;
            for _ in 0..dim {
                let idx = k % per_dim;
                k /= per_dim;
                centres.push(if per_dim > 1 {
                    lo + idx as f64 * step
                } else {
                    0.5 * (lo + hi)
                });
            }
        }
        Self {
            dim,
            centres,
            widths: vec![step.max(1e-6); dim],
            weights: vec![init; units],
        }
    }

    /// Number of units.
    pub fn units(&self) -> usize {
        self.weights.len()
    }

    /// Input dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The normalised basis b(x) into `out` (length [`units`](Self::units)).
    pub fn basis(&self, x: &[f64], out: &mut [f64]) {
        let mut sum = 0.0;
        let mut max_log = f64::NEG_INFINITY;
        // log-sum-exp for robustness far from the grid.
        for (i, o) in out.iter_mut().enumerate() {
            let mut e = 0.0;
            for k in 0..self.dim {
                let t = (x[k] - self.centres[i * self.dim + k]) / self.widths[k];
                e += t * t;
            }
            *o = -0.5 * e;
            max_log = max_log.max(*o);
        }
        for o in out.iter_mut() {
            *o = (*o - max_log).exp();
            sum += *o;
        }
        for o in out.iter_mut() {
            *o /= sum;
        }
    }

    /// f(x) for a precomputed basis.
    pub fn eval_basis(&self, b: &[f64]) -> f64 {
        self.weights.iter().zip(b).map(|(w, b)| w * b).sum()
    }

    /// f(x).
    pub fn eval(&self, x: &[f64]) -> f64 {
        let mut b = vec![0.0; self.units()];
        self.basis(x, &mut b);
        self.eval_basis(&b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_basis_is_a_partition_of_unity_and_the_gradient_is_the_basis() {
        let net = NgNet::grid(2, 5, -2.0, 2.0, 0.0);
        assert_eq!(net.units(), 25);
        let mut b = vec![0.0; 25];
        for x in [[0.0, 0.0], [1.3, -0.7], [10.0, -30.0]] {
            net.basis(&x, &mut b);
            let s: f64 = b.iter().sum();
            assert!((s - 1.0).abs() < 1e-12, "sum {s} at {x:?}");
            assert!(b.iter().all(|v| *v >= 0.0 && v.is_finite()));
        }
        // ∂f/∂w_i = b_i: finite differences on a weight.
        let mut net = NgNet::grid(1, 7, -2.0, 2.0, 0.0);
        for (i, w) in net.weights.iter_mut().enumerate() {
            *w = (i as f64).sin();
        }
        let x = [0.37];
        let mut b = vec![0.0; 7];
        net.basis(&x, &mut b);
        let f0 = net.eval(&x);
        net.weights[3] += 1e-6;
        let f1 = net.eval(&x);
        assert!(((f1 - f0) / 1e-6 - b[3]).abs() < 1e-6);
        // A constant weight vector is a constant function.
        let c = NgNet::grid(3, 3, -1.0, 1.0, 0.42);
        assert!((c.eval(&[0.3, -5.0, 0.9]) - 0.42).abs() < 1e-12);
    }
}
