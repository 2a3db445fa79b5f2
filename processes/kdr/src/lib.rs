//! Kernel dimension reduction (Fukumizu, Bach & Jordan, JMLR 2004 / Ann. Stat. 2009), as used
//! by Morimoto et al. (ICRA 2008, Sec. III-A), with gradient-based KDR (Fukumizu & Leng, JASA
//! 2014), a seeded random-projection baseline and a cross-validated choice of the dimension.
//!
//! # The problem
//! Given samples x_i ∈ R^M (optionally with pass-through inputs u_i ∈ R^p that are kept as they
//! are, like the policy output u of the paper's eq. 1) and responses y_i ∈ R^q, find B ∈ R^{M×d},
//! BᵀB = I, such that y is explained by z = [Bᵀx, u] as well as by [x, u]. KDR minimises
//!
//! J(B) = Tr[ K_Y^c (K_Z^c + N·ε·I)^{-1} ]       (paper eq. 6)
//!
//! with centred Gram matrices K^c = H K H, H = I − 11ᵀ/N (eq. 7).
//!
//! # Kernel convention
//! Gaussian kernels k(a, b) = exp(−‖a − b‖² / (2 s²)) — the paper's eq. 8 — for Z and for Y. A
//! width `s` given by the user always means this `s`.
//!
//! # Defaults
//! * Inputs standardised (each column of X, U and Y to zero mean and unit variance) unless
//!   [`KdrOptions::standardize`] is false. B is then a basis in the standardised coordinates;
//!   [`Standardizer`] maps raw data there.
//! * Widths by the median heuristic: s_x = 0.5 × the median pairwise distance of the
//!   standardised X × √(d/M) (√(d/M): the typical distance after projecting to d of M
//!   dimensions; 0.5: [`SIGMA_X_FACTOR`]), s_y = median pairwise distance of Y.
//! * ε = 1e-3 (chosen here; N·ε = 0.2 at N = 200).
//!
//! # Optimisation
//! Steepest descent on the Stiefel manifold: the Euclidean gradient (analytic, [`gradient`]) is
//! projected to the tangent space at B, a backtracking (Armijo) line search picks the step, and
//! the QR retraction returns to the manifold. The kernel width is annealed from
//! [`KdrOptions::anneal_start`]·s_x down to s_x; the objective never increases across accepted
//! steps at a fixed width. Several restarts (random orthonormal, and gKDR) keep the best.

//!
//! # Modules
//! [`options`] (what a fit is asked), [`standardize`], [`kernel`] (Gram matrices, widths),
//! [`objective`] (eq. 6 and its gradient), [`stiefel`] (the manifold and the descent),
//! [`gkdr`] (the closed-form starts), [`fit`] (a whole fit), [`dimension`] (choosing d),
//! [`dense`] and [`lowrank`] (the exact and the large-N routes), [`metrics`]. Depends on
//! nalgebra, matrixmultiply and rand only.

#![deny(missing_docs)]

pub mod dense;

pub mod dimension;

#[cfg(feature = "fixture")]
pub mod fixture;

pub mod lowrank;

/// Errors: bad input never produces a B.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum KdrError {
    /// A value is NaN or infinite.
    #[error("{what} has a non-finite value at row {row}, column {col}")]
    NonFinite {
        /// Which matrix.
        what: &'static str,
        /// Row (0-based).
        row: usize,
        /// Column (0-based).
        col: usize,
    },
    /// Too few samples for the dimension.
    #[error("{n} samples are too few for d = {d} (need at least 2·d and 4)")]
    TooFewSamples {
        /// Samples.
        n: usize,
        /// Dimension.
        d: usize,
    },
    /// X and Y (or U) have different numbers of rows.
    #[error("row counts differ: X has {x}, {other_name} has {other}")]
    RowMismatch {
        /// X rows.
        x: usize,
        /// The other matrix.
        other_name: &'static str,
        /// Its rows.
        other: usize,
    },
    /// A column does not vary (standardising would divide by zero).
    #[error("{what} column {col} is constant")]
    ConstantColumn {
        /// Which matrix.
        what: &'static str,
        /// Column.
        col: usize,
    },
    /// d is zero or larger than the input dimension.
    #[error("d = {d} must be between 1 and the input dimension M = {m}")]
    BadDimension {
        /// Requested d.
        d: usize,
        /// Input dimension.
        m: usize,
    },
    /// The data set is empty.
    #[error("{0} is empty")]
    Empty(&'static str),
    /// An option is out of range.
    #[error("invalid option: {0}")]
    BadOption(String),
}

pub mod fit;
pub mod gkdr;
pub mod kernel;
pub mod metrics;
pub mod objective;
pub mod options;
pub mod standardize;
pub mod stiefel;

pub use fit::*;
pub use gkdr::*;
pub use kernel::*;
pub use metrics::*;
pub use objective::*;
pub use options::*;
pub use standardize::*;
pub use stiefel::*;
