//! How close two subspaces are, and the correlation of two vectors.

use crate::*;
use nalgebra::{DMatrix, DVector};

/// ‖P_A − P_B‖_F / √(2d): 0 for the same subspace, 1 for orthogonal ones.
pub fn subspace_distance(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    let qa = orthonormalize(a);
    let qb = orthonormalize(b);
    let pa = &qa * qa.transpose();
    let pb = &qb * qb.transpose();
    (pa - pb).norm() / (2.0 * a.ncols() as f64).sqrt()
}

/// Pearson correlation of two equally long vectors.
pub fn correlation(a: &DVector<f64>, b: &DVector<f64>) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.sum() / n, b.sum() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for i in 0..a.len() {
        let (da, db) = (a[i] - ma, b[i] - mb);
        sab += da * db;
        saa += da * da;
        sbb += db * db;
    }
    sab / (saa * sbb).sqrt().max(1e-300)
}
