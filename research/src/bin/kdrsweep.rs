//! The KDR fit's ε and bandwidth multiplier against subspace error and time, N = 200, M = 10,
//! a 2-D central subspace with a rational link, five seeds: the choice of KDR's defaults.
//!
//! Regenerates the settings sweep of docs/KDR.md:
//! `cargo run --release --manifest-path research/Cargo.toml --bin kdrsweep`.
use cb_kdr::*;
use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
fn main() {
    for eps in [1e-4, 1e-3, 1e-2] {
        for mult in [0.5, 1.0, 2.0] {
            let mut errs = vec![];
            let t0 = std::time::Instant::now();
            for seed in 0..5u64 {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let x = DMatrix::from_fn(200, 10, |_, _| StandardNormal.sample(&mut rng));
                let b = random_projection(10, 2, seed + 100);
                let z = &x * &b;
                let y = DMatrix::from_fn(200, 1, |r, _| {
                    let e: f64 = StandardNormal.sample(&mut rng);
                    z[(r, 0)] / (0.5 + (z[(r, 1)] + 1.5).powi(2)) + 0.1 * e
                });
                let sx = median_distance(&Standardizer::fit(&x, "X", true).unwrap().apply(&x))
                    * (0.2f64).sqrt()
                    * mult
                    * 2.0;
                let f = fit(
                    &x,
                    &y,
                    None,
                    &KdrOptions {
                        dim: 2,
                        eps,
                        sigma_x: Some(sx),
                        ..Default::default()
                    },
                )
                .unwrap();
                let back = DMatrix::from_fn(10, 2, |r, c| f.b[(r, c)] / f.x_map.scale[r]);
                errs.push(subspace_distance(&back, &b));
            }
            println!(
                "eps {eps} mult {mult}: {:.3?} mean {:.3} ({:?})",
                errs,
                errs.iter().sum::<f64>() / 5.0,
                t0.elapsed() / 5
            );
        }
    }
}
