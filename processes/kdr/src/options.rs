//! What a fit is asked: the method, the dimension, widths, ε, starts, annealing ([`KdrOptions`]).

/// Which estimator to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// The iterative KDR of eq. 6 on the Stiefel manifold.
    Kdr,
    /// Gradient-based KDR (closed form, eigenvectors).
    Gkdr,
}

/// Options of a fit. Defaults: see the crate docs.
#[derive(Debug, Clone, PartialEq)]
pub struct KdrOptions {
    /// Feature dimension d.
    pub dim: usize,
    /// Estimator.
    pub method: Method,
    /// Kernel width on Z (eq. 8's s); `None`: median heuristic.
    pub sigma_x: Option<f64>,
    /// Kernel width on Y; `None`: median heuristic.
    pub sigma_y: Option<f64>,
    /// Regularisation ε (eq. 6).
    pub eps: f64,
    /// Random restarts (besides the gKDR start).
    pub restarts: usize,
    /// How many starts, the best by J after the first (widest) annealing stage, go on through
    /// the later stages; the best of them by the final J is the answer (1: only the best;
    /// at least 1). The wide stage's ranking can differ from the final one.
    pub finalists: usize,
    /// Seed of the random starts.
    pub seed: u64,
    /// Standardise inputs.
    pub standardize: bool,
    /// Iterations per annealing stage, at most.
    pub max_iter: usize,
    /// Annealing: the first stage's width is this many times the final one (1: no annealing).
    pub anneal_start: f64,
    /// Number of annealing stages.
    pub anneal_stages: usize,
    /// Convergence: stop a stage when the relative decrease of J is below this.
    pub tol: f64,
    /// Use the low-rank (incomplete Cholesky) route for N at or above this (0: never).
    pub lowrank_from: usize,
    /// The low-rank route's largest number of landmarks; `None`: [`lowrank::default_rank`]
    /// (⌈√(10 N)⌉).
    pub lowrank_max_rank: Option<usize>,
}

impl Default for KdrOptions {
    fn default() -> Self {
        Self {
            dim: 1,
            method: Method::Kdr,
            sigma_x: None,
            sigma_y: None,
            eps: 1e-3,
            restarts: 2,
            finalists: 1,
            seed: 0,
            standardize: true,
            max_iter: 60,
            anneal_start: 3.0,
            anneal_stages: 3,
            tol: 1e-6,
            lowrank_from: 1000,
            lowrank_max_rank: None,
        }
    }
}
