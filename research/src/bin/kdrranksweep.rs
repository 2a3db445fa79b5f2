//! Landmark cap against time and subspace error on the benchmark's large-N problem
//! (`cb_kdr::fixture::benchmark_problem`; seed 0 is `cb bench kdr`'s data), both routes run
//! to convergence as in the benchmark.
//!
//! Regenerates docs/KDR.md's landmark-cap table:
//! `cargo run --release --manifest-path research/Cargo.toml --bin kdrranksweep -- [N] [seeds] [iterations] [--caps 100,150]`
//! (caps default 60..200).
use cb_kdr::fixture::benchmark_problem;
use cb_kdr::*;
use nalgebra::DMatrix;
use std::time::Instant;

fn main() {
    let raw: Vec<String> = std::env::args().skip(1).collect();
    let caps_flag = raw
        .iter()
        .position(|a| a == "--caps")
        .and_then(|i| raw.get(i + 1).cloned());
    let args: Vec<usize> = raw
        .iter()
        .filter(|a| Some(*a) != caps_flag.as_ref())
        .filter_map(|a| a.parse().ok())
        .collect();
    let n = args.first().copied().unwrap_or(1000);
    let seeds = args.get(1).copied().unwrap_or(1);
    let iters = args.get(2).copied().unwrap_or(60);
    let caps: Vec<usize> = caps_flag
        .map(|s| s.split(',').filter_map(|c| c.parse().ok()).collect())
        .unwrap_or(vec![60, 80, 100, 120, 150, 200]);
    for seed in 0..seeds as u64 {
        let (x, y, truth) = benchmark_problem(n, 26, 2 + 7 * seed, 3);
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
