//! Standardising each column to zero mean and unit variance, and mapping raw data to the fit's coordinates ([`Standardizer`]).

use crate::*;
use nalgebra::DMatrix;

/// Column means and scales; maps raw data to the standardised coordinates B lives in.
#[derive(Debug, Clone, PartialEq)]
pub struct Standardizer {
    /// Column means.
    pub mean: Vec<f64>,
    /// Column standard deviations (1 where standardising is off).
    pub scale: Vec<f64>,
}

impl Standardizer {
    /// Fits to the columns of `m` (`what` names it in errors). `standardize = false` gives the
    /// identity map.
    pub fn fit(m: &DMatrix<f64>, what: &'static str, standardize: bool) -> Result<Self, KdrError> {
        let n = m.nrows() as f64;
        let mut mean = vec![0.0; m.ncols()];
        let mut scale = vec![1.0; m.ncols()];
        for c in 0..m.ncols() {
            let col = m.column(c);
            let mu = col.sum() / n;
            let var = col.iter().map(|v| (v - mu).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
            if var.sqrt() <= 1e-12 * (1.0 + mu.abs()) {
                return Err(KdrError::ConstantColumn { what, col: c });
            }
            if standardize {
                mean[c] = mu;
                scale[c] = var.sqrt();
            }
        }
        Ok(Self { mean, scale })
    }

    /// Applies the map to `m`.
    pub fn apply(&self, m: &DMatrix<f64>) -> DMatrix<f64> {
        let mut out = m.clone();
        for c in 0..m.ncols() {
            for r in 0..m.nrows() {
                out[(r, c)] = (m[(r, c)] - self.mean[c]) / self.scale[c];
            }
        }
        out
    }

    /// Applies the map to one row.
    pub fn apply_row(&self, x: &[f64]) -> Vec<f64> {
        x.iter()
            .enumerate()
            .map(|(c, v)| (v - self.mean[c]) / self.scale[c])
            .collect()
    }
}
