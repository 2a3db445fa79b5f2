//! KDR: gradient, monotone descent, central-subspace recovery, baselines, dimension choice,
//! bad input.

use cb_kdr::dimension::choose_dimension;
use cb_kdr::*;
use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// N samples of x ~ N(0, I_M), the true basis (random orthonormal, M×d), and y = f(Bᵀx) + noise.
fn synthetic(
    n: usize,
    m: usize,
    d: usize,
    seed: u64,
    f: impl Fn(&[f64]) -> f64,
) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x = DMatrix::from_fn(n, m, |_, _| StandardNormal.sample(&mut rng));
    let b = random_projection(m, d, seed + 100);
    let z = &x * &b;
    let y = DMatrix::from_fn(n, 1, |r, _| {
        let zr: Vec<f64> = (0..d).map(|c| z[(r, c)]).collect();
        let e: f64 = StandardNormal.sample(&mut rng);
        f(&zr) + 0.1 * e
    });
    (x, y, b)
}

fn li_example(z: &[f64]) -> f64 {
    // Li (1991): a nonlinear function of two directions.
    z[0] / (0.5 + (z[1] + 1.5).powi(2))
}

#[test]
fn the_analytic_gradient_matches_finite_differences() {
    let (x, y, _) = synthetic(60, 6, 2, 1, li_example);
    let xs = Standardizer::fit(&x, "X", true).unwrap().apply(&x);
    let ys = Standardizer::fit(&y, "Y", true).unwrap().apply(&y);
    let obj = Objective::new(xs, None, &ys, 1.0, 1.0, 1e-3);
    let b = random_projection(6, 2, 5);
    let g = gradient(&obj, &b);
    let h = 1e-6;
    for r in 0..6 {
        for c in 0..2 {
            let mut bp = b.clone();
            bp[(r, c)] += h;
            let mut bm = b.clone();
            bm[(r, c)] -= h;
            let fd = (obj.value(&bp) - obj.value(&bm)) / (2.0 * h);
            let tol = 1e-5 * (1.0 + fd.abs());
            assert!(
                (g[(r, c)] - fd).abs() < tol * 10.0,
                "({r},{c}): analytic {} vs fd {fd}",
                g[(r, c)]
            );
        }
    }
}

#[test]
fn the_low_rank_gradient_matches_the_exact_one_where_the_factor_is_accurate() {
    // At N = 60 the incomplete Cholesky reaches its 1e-5 tolerance well below its rank cap,
    // so the low-rank value and gradient (batched products, block-greedy factor) must agree
    // with the exact ones.
    let (x, y, _) = synthetic(60, 6, 2, 1, li_example);
    let xs = Standardizer::fit(&x, "X", true).unwrap().apply(&x);
    let ys = Standardizer::fit(&y, "Y", true).unwrap().apply(&y);
    let exact = Objective::new(xs.clone(), None, &ys, 1.0, 1.0, 1e-3);
    let low = lowrank::LowRankObjective::new(xs, None, &ys, 1.0, 1.0, 1e-3);
    let b = random_projection(6, 2, 5);
    let (je, ge) = ObjectiveFn::value_and_gradient(&exact, &b);
    let (jl, gl) = ObjectiveFn::value_and_gradient(&low, &b);
    assert!(
        (je - jl).abs() < 1e-3 * je.abs(),
        "value: exact {je} low-rank {jl}"
    );
    let scale = ge.abs().max();
    let diff = (&ge - &gl).abs().max();
    assert!(
        diff < 0.02 * scale,
        "gradient differs by {diff} (largest entry {scale})"
    );
}

#[test]
fn the_objective_never_increases_across_accepted_steps() {
    let (x, y, _) = synthetic(120, 8, 2, 2, li_example);
    let xs = Standardizer::fit(&x, "X", true).unwrap().apply(&x);
    let ys = Standardizer::fit(&y, "Y", true).unwrap().apply(&y);
    let obj = Objective::new(xs, None, &ys, 1.0, 1.0, 1e-3);
    let (_, j, trace, _) = descend(&obj, random_projection(8, 2, 3), 50, 1e-9);
    assert!(trace.len() > 3, "no progress");
    for w in trace.windows(2) {
        assert!(w[1] <= w[0], "J rose from {} to {}", w[0], w[1]);
    }
    assert!(j < trace[0]);
}

#[test]
fn kdr_and_gkdr_recover_a_known_central_subspace() {
    // Both are held to 0.1 (chosen here: a subspace within 0.1 is the central one for
    // every later use). gKDR (closed form, its width and ε chosen by
    // cross-validation) makes it with little room on these data (docs/KDR.md has its spread
    // over seeds).
    let (x, y, truth) = synthetic(200, 10, 2, 3, |z| 2.0 * z[0].sin() + 0.5 * z[1] * z[1]);
    for (method, bound) in [(Method::Kdr, 0.1), (Method::Gkdr, 0.1)] {
        let fit = fit(
            &x,
            &y,
            None,
            &KdrOptions {
                dim: 2,
                method,
                ..Default::default()
            },
        )
        .unwrap();
        // B lives in standardised coordinates; map it back to x's.
        let back = DMatrix::from_fn(10, 2, |r, c| fit.b[(r, c)] / fit.x_map.scale[r]);
        let err = subspace_distance(&back, &truth);
        eprintln!(
            "{method:?}: subspace error {err:.4}, J = {:.4}",
            fit.objective
        );
        assert!(err < bound, "{method:?}: subspace error {err}");
        let btb = fit.b.transpose() * &fit.b;
        assert!((btb - DMatrix::identity(2, 2)).norm() < 1e-10);
    }
}

#[test]
fn a_symmetric_problem_sir_cannot_solve_is_solved() {
    // y = (b₁ᵀx)² + noise: E[x | y] = 0, so sliced inverse regression sees nothing.
    let (x, y, truth) = synthetic(200, 10, 1, 4, |z| z[0] * z[0]);
    let fit = fit(
        &x,
        &y,
        None,
        &KdrOptions {
            dim: 1,
            ..Default::default()
        },
    )
    .unwrap();
    let back = DMatrix::from_fn(10, 1, |r, c| fit.b[(r, c)] / fit.x_map.scale[r]);
    let err = subspace_distance(&back, &truth);
    eprintln!("symmetric: subspace error {err:.4}");
    assert!(err < 0.1, "subspace error {err}");
}

#[test]
fn the_random_projection_is_orthonormal_and_seeded() {
    for (m, d) in [(26, 1), (26, 3), (10, 10)] {
        let b = random_projection(m, d, 42);
        let e = (b.transpose() * &b - DMatrix::identity(d, d)).abs().max();
        assert!(e < 1e-12, "BᵀB − I = {e}");
    }
    assert_eq!(random_projection(26, 3, 1), random_projection(26, 3, 1));
    assert_ne!(random_projection(26, 3, 1), random_projection(26, 3, 2));
}

#[test]
fn auto_dimension_picks_the_true_d() {
    let (x, y, _) = synthetic(200, 10, 2, 5, li_example);
    let opts = KdrOptions {
        method: Method::Gkdr,
        ..Default::default()
    };
    let c = choose_dimension(&x, &y, 4, &opts).unwrap();
    eprintln!("{:?}", c.scores);
    assert_eq!(c.dim, 2, "{:?}", c.scores);
    let (x, y, _) = synthetic(200, 10, 1, 6, |z| z[0].sin() * 2.0);
    let c = choose_dimension(&x, &y, 4, &opts).unwrap();
    eprintln!("{:?}", c.scores);
    assert_eq!(c.dim, 1, "{:?}", c.scores);
}

#[test]
fn bad_input_gives_a_clear_error() {
    let (x, y, _) = synthetic(50, 6, 1, 7, |z| z[0]);
    let o = KdrOptions::default();
    let mut xn = x.clone();
    xn[(3, 2)] = f64::NAN;
    assert_eq!(
        fit(&xn, &y, None, &o).unwrap_err(),
        KdrError::NonFinite {
            what: "X",
            row: 3,
            col: 2
        }
    );
    let mut yi = y.clone();
    yi[(0, 0)] = f64::INFINITY;
    assert!(matches!(
        fit(&x, &yi, None, &o),
        Err(KdrError::NonFinite { what: "Y", .. })
    ));
    let short = x.rows(0, 3).into_owned();
    assert!(matches!(
        fit(&short, &y.rows(0, 3).into_owned(), None, &o),
        Err(KdrError::TooFewSamples { .. })
    ));
    assert!(matches!(
        fit(&x, &y.rows(0, 40).into_owned(), None, &o),
        Err(KdrError::RowMismatch { .. })
    ));
    let mut xc = x.clone();
    xc.column_mut(4).fill(1.5);
    assert_eq!(
        fit(&xc, &y, None, &o).unwrap_err(),
        KdrError::ConstantColumn { what: "X", col: 4 }
    );
    assert!(matches!(
        fit(
            &x,
            &y,
            None,
            &KdrOptions {
                dim: 7,
                ..o.clone()
            }
        ),
        Err(KdrError::BadDimension { d: 7, m: 6 })
    ));
    assert!(matches!(
        fit(&DMatrix::zeros(0, 0), &y, None, &o),
        Err(KdrError::Empty("X"))
    ));
}

#[test]
fn the_low_rank_route_agrees_with_the_exact_one() {
    let (x, y, truth) = synthetic(400, 10, 2, 8, li_example);
    let exact = fit(
        &x,
        &y,
        None,
        &KdrOptions {
            dim: 2,
            lowrank_from: 0,
            ..Default::default()
        },
    )
    .unwrap();
    let low = fit(
        &x,
        &y,
        None,
        &KdrOptions {
            dim: 2,
            lowrank_from: 1,
            ..Default::default()
        },
    )
    .unwrap();
    let e1 = subspace_distance(&exact.b, &truth);
    let e2 = subspace_distance(&low.b, &truth);
    eprintln!(
        "exact {e1:.4} low-rank {e2:.4} between {:.4}",
        subspace_distance(&exact.b, &low.b)
    );
    assert!((e1 - e2).abs() < 0.05, "exact {e1} vs low-rank {e2}");
}

#[test]
fn more_finalists_never_end_at_a_worse_objective() {
    // d = 1 on a two-direction response: several local minima, so the starts end apart.
    for seed in 0..4 {
        let (x, y, _) = synthetic(100, 8, 2, 20 + seed, li_example);
        let fit_with = |finalists: usize| {
            let opts = KdrOptions {
                dim: 1,
                sigma_x: Some(0.75),
                sigma_y: Some(0.75),
                restarts: 3,
                finalists,
                seed,
                ..Default::default()
            };
            fit(&x, &y, None, &opts).unwrap()
        };
        let (one, all) = (fit_with(1), fit_with(4));
        assert!(
            all.objective <= one.objective + 1e-9,
            "seed {seed}: J {} with every start finishing, {} with the best one",
            all.objective,
            one.objective
        );
        assert!(
            all.iterations > one.iterations,
            "seed {seed}: the finalists did not run"
        );
        // Zero finalists mean one.
        assert_eq!(fit_with(0).objective, one.objective);
    }
}
