//! gKDR's regularisation ε and bandwidth multiplier against subspace error, N = 200, M = 10,
//! a 2-D central subspace, six seeds: the choice of `GKDR_EPS` and `GKDR_SIGMA_FACTOR`.
//!
//! Regenerates the gKDR settings table of docs/KDR.md ("The start"):
//! `cargo run --release --manifest-path research/Cargo.toml --bin kdrgsweep`.
use cb_kdr::*;
use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
fn main() {
    for eps in [1e-6, 1e-5, 1e-4, 1e-3] {
        for mult in [0.5, 1.0, 1.5, 2.0] {
            let mut errs = vec![];
            for seed in 0..6u64 {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let x = DMatrix::from_fn(200, 10, |_, _| StandardNormal.sample(&mut rng));
                let b = random_projection(10, 2, seed + 100);
                let z = &x * &b;
                let y = DMatrix::from_fn(200, 1, |r, _| {
                    let e: f64 = StandardNormal.sample(&mut rng);
                    2.0 * z[(r, 0)].sin() + 0.5 * z[(r, 1)].powi(2) + 0.1 * e
                });
                let xs = Standardizer::fit(&x, "X", true).unwrap().apply(&x);
                let ys = Standardizer::fit(&y, "Y", true).unwrap().apply(&y);
                let g = gkdr_iterative(&xs, &ys, 2, mult, median_distance(&ys), eps);
                errs.push(subspace_distance(&g, &b));
            }
            println!(
                "eps {eps} mult {mult}: mean {:.3} max {:.3}",
                errs.iter().sum::<f64>() / 6.0,
                errs.iter().cloned().fold(f64::NAN, f64::max)
            );
        }
    }
}
