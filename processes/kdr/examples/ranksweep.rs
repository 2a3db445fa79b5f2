//! Rank cap against time and subspace error on the benchmark's large-N problem:
//! `cargo run --release -p cb-kdr --example ranksweep [N] [seeds]`.
use cb_kdr::*;
use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use std::time::Instant;

fn synthetic(n: usize, m: usize, seed: u64) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let x = DMatrix::from_fn(n, m, |_, _| StandardNormal.sample(&mut rng));
    let b = random_projection(m, 3, seed + 1);
    let z = &x * &b;
    let y = DMatrix::from_fn(n, 1, |r, _| {
        let e: f64 = StandardNormal.sample(&mut rng);
        2.0 * z[(r, 0)].sin() + 0.5 * z[(r, 1)].powi(2) + 0.8 * z[(r, 2)] + 0.1 * e
    });
    (x, y, b)
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let n = args.first().copied().unwrap_or(1000);
    let seeds = args.get(1).copied().unwrap_or(1);
    let iters = args.get(2).copied().unwrap_or(15);
    let caps: Vec<usize> = std::env::var("CAPS")
        .map(|s| s.split(",").filter_map(|c| c.parse().ok()).collect())
        .unwrap_or(vec![60, 80, 100, 120, 150, 200]);
    for seed in 0..seeds as u64 {
        let (x, y, truth) = synthetic(n, 26, 2 + 7 * seed);
        let budget = KdrOptions {
            dim: 3,
            restarts: 0,
            anneal_stages: 1,
            max_iter: iters,
            ..Default::default()
        };
        let err = |f: &KdrFit| {
            let b = DMatrix::from_fn(f.b.nrows(), f.b.ncols(), |r, c| {
                f.b[(r, c)] / f.x_map.scale[r]
            });
            subspace_distance(&b, &truth)
        };
        let t = Instant::now();
        let e = fit(
            &x,
            &y,
            None,
            &KdrOptions {
                lowrank_from: 0,
                ..budget.clone()
            },
        )
        .unwrap();
        let te = t.elapsed().as_secs_f64();
        let ee = err(&e);
        println!("N {n} seed {seed}: exact {te:.3} s, error {ee:.4}");
        for &cap in &caps {
            let t = Instant::now();
            let l = fit(
                &x,
                &y,
                None,
                &KdrOptions {
                    lowrank_from: 1,
                    lowrank_max_rank: Some(cap),
                    ..budget.clone()
                },
            )
            .unwrap();
            let tl = t.elapsed().as_secs_f64();
            let el = err(&l);
            println!(
                "  cap {cap:3}: {tl:.3} s ({:.1}x), error {el:.4}, gap {:.4}",
                te / tl,
                (el - ee).abs()
            );
        }
    }
}
