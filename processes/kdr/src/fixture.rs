//! A benchmark fixture, not part of the KDR API: synthetic data with a known central subspace,
//! for `cb bench kdr` and the research probes. Behind the `fixture` feature.

use crate::random_projection;
use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// The benchmark problem with a known central subspace (`cb bench kdr`, the examples):
/// x ~ N(0, I_m) (n×m), B = [`random_projection`]`(m, truth, seed + 1)`, z = Bᵀx,
/// y = 2 sin z₁ + 0.5 z₂² (+ 0.8 z₃ when `truth` ≥ 3) + 0.1 ε, ε ~ N(0, 1); `truth` ≥ 2.
/// Returns (x, y, B).
pub fn benchmark_problem(
    n: usize,
    m: usize,
    seed: u64,
    truth: usize,
) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x = DMatrix::from_fn(n, m, |_, _| StandardNormal.sample(&mut rng));
    let b = random_projection(m, truth, seed + 1);
    let z = &x * &b;
    let y = DMatrix::from_fn(n, 1, |r, _| {
        let e: f64 = StandardNormal.sample(&mut rng);
        let third = if truth >= 3 { 0.8 * z[(r, 2)] } else { 0.0 };
        2.0 * z[(r, 0)].sin() + 0.5 * z[(r, 1)].powi(2) + third + 0.1 * e
    });
    (x, y, b)
}
