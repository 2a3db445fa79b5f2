//! Where a fit's time goes. Regenerates the profile of docs/KDR.md ("Where the time goes"):
//! `cargo run --release --manifest-path research/Cargo.toml --bin kdrprofile -- [N] [d]`.
//! Times the gKDR start, one objective value, one value-and-gradient, and the whole fit, with
//! the iteration count, on the benchmark's synthetic data (M = 26).

use cb_kdr::fixture::benchmark_problem;
use cb_kdr::*;
use nalgebra::DMatrix;
use std::time::Instant;

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let n = args.first().copied().unwrap_or(200);
    let d = args.get(1).copied().unwrap_or(3);
    let m = 26;
    let (x, y, b) = benchmark_problem(n, m, 1, 3);
    let xs = Standardizer::fit(&x, "X", true).unwrap().apply(&x);
    let ys = Standardizer::fit(&y, "Y", true).unwrap().apply(&y);
    let t = Instant::now();
    let g0 = gkdr_iterative(
        &xs,
        &ys,
        d,
        GKDR_SIGMA_FACTOR,
        median_distance(&ys),
        GKDR_EPS,
    );
    println!("gKDR-i start: {:.3} s", t.elapsed().as_secs_f64());
    let s = SIGMA_X_FACTOR * median_distance(&xs) * (d as f64 / m as f64).sqrt();
    let obj = Objective::new(xs.clone(), None, &ys, s, median_distance(&ys), 1e-3);
    let reps = 20;
    {
        // The two N×N kernels of an objective evaluation on their own.
        let nn = xs.nrows();
        let mut k = DMatrix::from_fn(nn, nn, |i, j| ((i as f64 - j as f64) / nn as f64).powi(2));
        let t = Instant::now();
        for _ in 0..reps {
            k = std::hint::black_box(k.map(|v| (-0.5 * v).exp()));
        }
        let exp_ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;
        for i in 0..nn {
            k[(i, i)] += 1.0;
        }
        let t = Instant::now();
        for _ in 0..reps {
            std::hint::black_box(k.clone().cholesky());
        }
        let ch_ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;
        let t = Instant::now();
        for _ in 0..reps {
            let mut a = k.clone();
            std::hint::black_box(dense::cholesky_in_place(a.as_mut_slice(), nn));
        }
        let blocked_ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;
        println!(
            "N×N exp map: {exp_ms:.3} ms, Cholesky: nalgebra {ch_ms:.3} ms, blocked (used) {blocked_ms:.3} ms"
        );
    }
    let t = Instant::now();
    for _ in 0..reps {
        std::hint::black_box(obj.value(&g0));
    }
    println!(
        "value: {:.3} ms",
        t.elapsed().as_secs_f64() * 1e3 / reps as f64
    );
    let t = Instant::now();
    for _ in 0..reps {
        std::hint::black_box(obj.value_and_gradient(&g0));
    }
    println!(
        "value+gradient: {:.3} ms",
        t.elapsed().as_secs_f64() * 1e3 / reps as f64
    );
    if n >= 500 {
        let lr =
            lowrank::LowRankObjective::new(xs.clone(), None, &ys, s, median_distance(&ys), 1e-3);
        let t = Instant::now();
        for _ in 0..reps {
            std::hint::black_box(ObjectiveFn::value(&lr, &g0));
        }
        println!(
            "low-rank value: {:.3} ms",
            t.elapsed().as_secs_f64() * 1e3 / reps as f64
        );
        let t = Instant::now();
        for _ in 0..reps {
            std::hint::black_box(ObjectiveFn::value_and_gradient(&lr, &g0));
        }
        println!(
            "low-rank value+gradient: {:.3} ms",
            t.elapsed().as_secs_f64() * 1e3 / reps as f64
        );
    }
    let t = Instant::now();
    let f = fit(
        &x,
        &y,
        None,
        &KdrOptions {
            dim: d,
            lowrank_from: 0,
            ..Default::default()
        },
    )
    .unwrap();
    println!(
        "fit: {:.3} s, {} iterations, J = {:.6}",
        t.elapsed().as_secs_f64(),
        f.iterations,
        f.objective
    );
    if n >= 500 {
        let t = Instant::now();
        let l = fit(
            &x,
            &y,
            None,
            &KdrOptions {
                dim: d,
                lowrank_from: 1,
                ..Default::default()
            },
        )
        .unwrap();
        let back = |fb: &DMatrix<f64>, map: &Standardizer| {
            DMatrix::from_fn(m, d, |r, c| fb[(r, c)] / map.scale[r])
        };
        println!(
            "low-rank fit: {:.3} s, {} iterations, between the two {:.4}; error vs truth: exact {:.4}, low-rank {:.4}",
            t.elapsed().as_secs_f64(),
            l.iterations,
            subspace_distance(&l.b, &f.b),
            subspace_distance(&back(&f.b, &f.x_map), &b),
            subspace_distance(&back(&l.b, &l.x_map), &b),
        );
    }
    let tr: Vec<String> = f
        .trace
        .iter()
        .step_by(5)
        .map(|v| format!("{v:.4}"))
        .collect();
    println!("final stage trace (every 5th): {}", tr.join(" "));
}
