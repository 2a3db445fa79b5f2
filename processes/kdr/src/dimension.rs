//! Automatic choice of the feature dimension (the paper's future work, Sec. V): for each
//! candidate d, K-fold cross-validated kernel ridge regression of Y from Z = Bᵀx, with B fitted
//! on the training folds only.
//!
//! The chosen d is the smallest whose CV error is within [`TOLERANCE`] of the best (a parsimony
//! rule: a larger d must earn its keep).

use crate::{fit, gram, sq_dists, KdrError, KdrOptions, Standardizer};
use nalgebra::DMatrix;

/// Relative slack over the best CV error within which the smallest d wins (chosen here).
pub const TOLERANCE: f64 = 0.10;
/// Folds.
pub const FOLDS: usize = 5;
/// Kernel ridge regularisation (chosen here).
pub const RIDGE: f64 = 1e-2;

/// The score of one candidate.
#[derive(Debug, Clone, PartialEq)]
pub struct DimScore {
    /// Dimension.
    pub dim: usize,
    /// Mean CV squared error of the standardised Y (1.0 = predicting the mean).
    pub cv_error: f64,
}

/// Result of [`choose_dimension`].
#[derive(Debug, Clone)]
pub struct DimChoice {
    /// The chosen d.
    pub dim: usize,
    /// Every candidate's score.
    pub scores: Vec<DimScore>,
}

fn krr_error(
    ztr: &DMatrix<f64>,
    ytr: &DMatrix<f64>,
    zte: &DMatrix<f64>,
    yte: &DMatrix<f64>,
) -> f64 {
    let n = ztr.nrows();
    let s = crate::median_distance(ztr).max(1e-6);
    let mut k = gram(&sq_dists(ztr), s);
    for i in 0..n {
        k[(i, i)] += n as f64 * RIDGE;
    }
    let Some(ch) = k.cholesky() else {
        return f64::INFINITY;
    };
    let ymean = DMatrix::from_fn(1, ytr.ncols(), |_, c| ytr.column(c).mean());
    let yc = DMatrix::from_fn(n, ytr.ncols(), |r, c| ytr[(r, c)] - ymean[(0, c)]);
    let alpha = ch.solve(&yc);
    let c = -0.5 / (s * s);
    let kte = DMatrix::from_fn(zte.nrows(), n, |i, j| {
        let mut d = 0.0;
        for q in 0..zte.ncols() {
            let t = zte[(i, q)] - ztr[(j, q)];
            d += t * t;
        }
        (c * d).exp()
    });
    let pred = kte * alpha;
    let mut e = 0.0;
    for r in 0..yte.nrows() {
        for q in 0..yte.ncols() {
            e += (pred[(r, q)] + ymean[(0, q)] - yte[(r, q)]).powi(2);
        }
    }
    e / (yte.nrows() * yte.ncols()) as f64
}

fn rows(m: &DMatrix<f64>, idx: &[usize]) -> DMatrix<f64> {
    DMatrix::from_fn(idx.len(), m.ncols(), |r, c| m[(idx[r], c)])
}

/// Scores d = 1..=`max_dim` and picks one. `opts.dim` is ignored.
pub fn choose_dimension(
    x: &DMatrix<f64>,
    y: &DMatrix<f64>,
    max_dim: usize,
    opts: &KdrOptions,
) -> Result<DimChoice, KdrError> {
    let max_dim = max_dim.min(x.ncols()).max(1);
    crate::validate(x, y, None, 1)?;
    let ys = Standardizer::fit(y, "Y", true)?.apply(y);
    let n = x.nrows();
    let mut scores = Vec::new();
    for d in 1..=max_dim {
        let mut err = 0.0;
        for f in 0..FOLDS {
            let te: Vec<usize> = (0..n).filter(|i| i % FOLDS == f).collect();
            let tr: Vec<usize> = (0..n).filter(|i| i % FOLDS != f).collect();
            let (xtr, ytr) = (rows(x, &tr), rows(&ys, &tr));
            let o = KdrOptions {
                dim: d,
                ..opts.clone()
            };
            let fitd = fit(&xtr, &ytr, None, &o)?;
            let ztr = fitd.transform(&xtr);
            let zte = fitd.transform(&rows(x, &te));
            err += krr_error(&ztr, &ytr, &zte, &rows(&ys, &te));
        }
        scores.push(DimScore {
            dim: d,
            cv_error: err / FOLDS as f64,
        });
    }
    let best = scores
        .iter()
        .map(|s| s.cv_error)
        .fold(f64::INFINITY, f64::min);
    let dim = scores
        .iter()
        .find(|s| s.cv_error <= best * (1.0 + TOLERANCE))
        .map_or(1, |s| s.dim);
    Ok(DimChoice { dim, scores })
}

/// Cross-validated R² of predicting `y` from features: K-fold ([`FOLDS`], interleaved rows)
/// kernel ridge regression (median-heuristic width, ridge [`RIDGE`]) of the standardised `y`,
/// 1 − mean held-out squared error (so 0 = no better than the mean, 1 = perfect).
/// `features(train, test)` returns the (train, test) input rows for a fold, so that features
/// fitted on the data (a KDR B) can be fitted on the training rows only; each input column is
/// standardised with its training-rows statistics. Errors are the caller's type (any that a
/// [`KdrError`] converts into), so a feature fit can fail with its own error.
pub fn cv_r2<E: From<KdrError>>(
    y: &DMatrix<f64>,
    mut features: impl FnMut(&[usize], &[usize]) -> Result<(DMatrix<f64>, DMatrix<f64>), E>,
) -> Result<f64, E> {
    let ys = Standardizer::fit(y, "Y", true)?.apply(y);
    let n = y.nrows();
    let mut err = 0.0;
    for f in 0..FOLDS {
        let te: Vec<usize> = (0..n).filter(|i| i % FOLDS == f).collect();
        let tr: Vec<usize> = (0..n).filter(|i| i % FOLDS != f).collect();
        let (ztr, zte) = features(&tr, &te)?;
        let map = Standardizer::fit(&ztr, "features", true)?;
        err += krr_error(
            &map.apply(&ztr),
            &rows(&ys, &tr),
            &map.apply(&zte),
            &rows(&ys, &te),
        );
    }
    Ok(1.0 - err / FOLDS as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cv_r2_is_high_for_the_generating_input_and_near_zero_for_noise() {
        let n = 200;
        let z = DMatrix::from_fn(n, 1, |i, _| ((i * 37) % 101) as f64 / 50.0 - 1.0);
        let noise = DMatrix::from_fn(n, 1, |i, _| ((i * 53 + 7) % 89) as f64 / 44.0 - 1.0);
        let y = z.map(|v| (2.0 * v).sin());
        let pick = |m: &DMatrix<f64>| {
            let m = m.clone();
            move |tr: &[usize], te: &[usize]| -> Result<_, KdrError> {
                Ok((rows(&m, tr), rows(&m, te)))
            }
        };
        let good = cv_r2(&y, pick(&z)).unwrap();
        let bad = cv_r2(&y, pick(&noise)).unwrap();
        assert!(good > 0.95, "{good}");
        assert!(bad < 0.2, "{bad}");
    }
}
