//! A whole fit: the inputs checked, the starts, the annealed descent from each, the best
//! kept ([`fit`], [`KdrFit`]).

use crate::*;
use nalgebra::DMatrix;

/// The result of a fit.
#[derive(Debug, Clone)]
pub struct KdrFit {
    /// The projection, M×d, BᵀB = I, in standardised coordinates.
    pub b: DMatrix<f64>,
    /// J(B) at the final width.
    pub objective: f64,
    /// Kernel width on Z used at the end.
    pub sigma_x: f64,
    /// Kernel width on Y.
    pub sigma_y: f64,
    /// The input map (apply it to raw x before projecting).
    pub x_map: Standardizer,
    /// Objective after every accepted step of the best run, at the final width's stage only.
    pub trace: Vec<f64>,
    /// Iterations run in total (all stages and restarts).
    pub iterations: usize,
}

impl KdrFit {
    /// Features z = Bᵀ·standardise(x) of raw rows `x` (N×M).
    pub fn transform(&self, x: &DMatrix<f64>) -> DMatrix<f64> {
        self.x_map.apply(x) * &self.b
    }
}

pub(crate) fn check_finite(m: &DMatrix<f64>, what: &'static str) -> Result<(), KdrError> {
    for c in 0..m.ncols() {
        for r in 0..m.nrows() {
            if !m[(r, c)].is_finite() {
                return Err(KdrError::NonFinite {
                    what,
                    row: r,
                    col: c,
                });
            }
        }
    }
    Ok(())
}

/// Validates a data set for a d-dimensional fit.
pub fn validate(
    x: &DMatrix<f64>,
    y: &DMatrix<f64>,
    u: Option<&DMatrix<f64>>,
    d: usize,
) -> Result<(), KdrError> {
    if x.nrows() == 0 || x.ncols() == 0 {
        return Err(KdrError::Empty("X"));
    }
    if y.nrows() == 0 || y.ncols() == 0 {
        return Err(KdrError::Empty("Y"));
    }
    if y.nrows() != x.nrows() {
        return Err(KdrError::RowMismatch {
            x: x.nrows(),
            other_name: "Y",
            other: y.nrows(),
        });
    }
    if let Some(u) = u {
        if u.nrows() != x.nrows() {
            return Err(KdrError::RowMismatch {
                x: x.nrows(),
                other_name: "U",
                other: u.nrows(),
            });
        }
        check_finite(u, "U")?;
    }
    check_finite(x, "X")?;
    check_finite(y, "Y")?;
    if d == 0 || d > x.ncols() {
        return Err(KdrError::BadDimension { d, m: x.ncols() });
    }
    if x.nrows() < (2 * d).max(4) {
        return Err(KdrError::TooFewSamples { n: x.nrows(), d });
    }
    Ok(())
}

/// Fits B to raw `x` (N×M), optional pass-through `u` (N×p) and response `y` (N×q).
pub fn fit(
    x: &DMatrix<f64>,
    y: &DMatrix<f64>,
    u: Option<&DMatrix<f64>>,
    opts: &KdrOptions,
) -> Result<KdrFit, KdrError> {
    validate(x, y, u, opts.dim)?;
    if !(opts.eps.is_finite() && opts.eps > 0.0) {
        return Err(KdrError::BadOption(format!(
            "eps = {} must be positive",
            opts.eps
        )));
    }
    for (name, s) in [("sigma_x", opts.sigma_x), ("sigma_y", opts.sigma_y)] {
        if let Some(s) = s {
            if !(s.is_finite() && s > 0.0) {
                return Err(KdrError::BadOption(format!(
                    "{name} = {s} must be positive"
                )));
            }
        }
    }
    let d = opts.dim;
    let m = x.ncols();
    let x_map = Standardizer::fit(x, "X", opts.standardize)?;
    let y_map = Standardizer::fit(y, "Y", opts.standardize)?;
    let xs = x_map.apply(x);
    let ys = y_map.apply(y);
    let us = match u {
        Some(u) => Some(Standardizer::fit(u, "U", opts.standardize)?.apply(u)),
        None => None,
    };
    let med_x = median_distance(&xs);
    let sigma_x = opts
        .sigma_x
        .unwrap_or(SIGMA_X_FACTOR * med_x * (d as f64 / m as f64).sqrt());
    let sigma_y = opts.sigma_y.unwrap_or_else(|| median_distance(&ys));
    let eps = opts.eps;
    let lowrank = opts.lowrank_from > 0 && x.nrows() >= opts.lowrank_from;
    // The low-rank route starts from gKDR on an evenly spaced subset of at most
    // GKDR_START_SAMPLES rows: gKDR is O(N² M r) and only has to find the basin.
    let (gx, gy) = if lowrank && xs.nrows() > GKDR_START_SAMPLES && opts.method == Method::Kdr {
        let step = xs.nrows() as f64 / GKDR_START_SAMPLES as f64;
        let rows: Vec<usize> = (0..GKDR_START_SAMPLES)
            .map(|i| (i as f64 * step) as usize)
            .collect();
        (xs.select_rows(&rows), ys.select_rows(&rows))
    } else {
        (xs.clone(), ys.clone())
    };
    let g0 = match opts.sigma_x {
        Some(s) => gkdr_standardized(&gx, &gy, d, s, sigma_y, eps),
        // gKDR as the answer: its width and ε by cross-validation; as KDR's start: the
        // defaults (the descent refines it anyway, and CV costs ~15 gKDR runs).
        None if opts.method == Method::Gkdr => gkdr_cross_validated(&gx, &gy, d, sigma_y),
        None => gkdr_iterative(&gx, &gy, d, GKDR_SIGMA_FACTOR, sigma_y, GKDR_EPS),
    };
    if opts.method == Method::Gkdr || d == m {
        let obj = Objective::new(xs, us.as_ref(), &ys, sigma_x, sigma_y, eps);
        let j = obj.value(&g0);
        return Ok(KdrFit {
            b: g0,
            objective: j,
            sigma_x,
            sigma_y,
            x_map,
            trace: vec![j],
            iterations: 0,
        });
    }
    let mut starts = vec![g0];
    for r in 0..opts.restarts {
        starts.push(random_projection(
            m,
            d,
            opts.seed.wrapping_mul(7919).wrapping_add(r as u64),
        ));
    }
    let stages = opts.anneal_stages.max(1);
    let width = |st: usize| {
        let frac = if stages == 1 {
            1.0
        } else {
            st as f64 / (stages - 1) as f64
        };
        sigma_x * opts.anneal_start.max(1.0).powf(1.0 - frac)
    };
    // Early (wide) stages only find the basin: a third of the iterations each. Every start
    // runs the first stage; only the `finalists` best of them go on through the narrower ones
    // (the later stages cost the most; the wide objective usually ranks the starts as the
    // final one does, but not always: docs/KDR.md).
    let early_iter = (opts.max_iter / 3).max(1);
    let run = |b: DMatrix<f64>, st: usize| {
        let s = width(st);
        let it = if st + 1 == stages {
            opts.max_iter
        } else {
            early_iter
        };
        if lowrank {
            let obj = lowrank::LowRankObjective::new(xs.clone(), us.as_ref(), &ys, s, sigma_y, eps)
                .with_max_rank(
                    opts.lowrank_max_rank
                        .unwrap_or_else(|| lowrank::default_rank(xs.nrows())),
                );
            descend(&obj, b, it, opts.tol)
        } else {
            let obj = Objective::new(xs.clone(), us.as_ref(), &ys, s, sigma_y, eps);
            descend(&obj, b, it, opts.tol)
        }
    };
    let mut total_iters = 0;
    let mut first: Vec<(DMatrix<f64>, f64, Vec<f64>)> = Vec::with_capacity(starts.len());
    for b0 in starts {
        let (bn, j, trace, it) = run(b0, 0);
        total_iters += it;
        first.push((bn, j, trace));
    }
    first.sort_by(|a, b| a.1.total_cmp(&b.1));
    first.truncate(opts.finalists.max(1));
    let mut best: Option<(DMatrix<f64>, f64, Vec<f64>)> = None;
    for mut cand in first {
        for st in 1..stages {
            let (bn, j, trace, it) = run(cand.0, st);
            total_iters += it;
            cand = (bn, j, trace);
        }
        if best.as_ref().is_none_or(|(_, bj, _)| cand.1 < *bj) {
            best = Some(cand);
        }
    }
    let (b, objective, trace) = best.ok_or_else(|| KdrError::BadOption("no start".into()))?;
    Ok(KdrFit {
        b,
        objective,
        sigma_x,
        sigma_y,
        x_map,
        trace,
        iterations: total_iters,
    })
}
