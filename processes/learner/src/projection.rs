//! The feature: the projection B fitted by KDR (or drawn at random) on the exploration
//! samples, with the standardisation it applies ([`Projection`], [`fit_projection`]).

use crate::learner::*;
use cb_kdr::{fit, random_projection, KdrOptions, Standardizer};
use cb_shm_types::STATE_DIM;
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// The projection to the feature space.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Projection {
    /// Column means of x^f.
    pub mean: Vec<f64>,
    /// Column scales of x^f.
    pub scale: Vec<f64>,
    /// B, column-major STATE_DIM × d.
    pub b: Vec<f64>,
    /// d.
    pub dim: usize,
    /// Feature scale: the features are divided by their exploration std (so the NGnet grid fits).
    pub feature_scale: Vec<f64>,
}

impl Projection {
    /// x = Bᵀ·standardise(x^f), each component in units of its exploration spread. `xf` holds
    /// [`STATE_DIM`] values (a section's state, or a transition's).
    pub fn feature(&self, xf: &[f64]) -> Vec<f64> {
        (0..self.dim)
            .map(|c| {
                let mut z = 0.0;
                for r in 0..STATE_DIM {
                    z += self.b[c * STATE_DIM + r] * (xf[r] - self.mean[r]) / self.scale[r];
                }
                z / self.feature_scale[c]
            })
            .collect()
    }
}

/// Fits the feature map (KDR or the random baseline, per `cfg.features`) on exploration
/// transitions `data`.
pub fn fit_projection(
    cfg: &LearnerConfig,
    data: &[Transition],
) -> Result<Projection, LearnerError> {
    let n = data.len();
    let d = cfg.dim();
    // Columns that never moved get zero weight in B.
    let live = live_columns(data);
    let xl = DMatrix::from_fn(n, live.len(), |r, c| data[r].xf[live[c]]);
    let map = Standardizer::fit(&xl, "x^f", true)?;
    let bl = match cfg.features {
        FeatureKind::Kdr => {
            // The actions: u(k), and the torso gain where it is one.
            let actions: Vec<Vec<f64>> = data.iter().map(Transition::action).collect();
            let w = actions.first().map_or(1, Vec::len);
            let u = DMatrix::from_fn(n, w, |r, c| actions[r][c]);
            let y = DMatrix::from_fn(n, 1, |r, _| data[r].y);
            let opts = KdrOptions {
                dim: d,
                sigma_x: Some(cfg.kdr_sigma),
                sigma_y: Some(cfg.kdr_sigma),
                eps: cfg.kdr_eps,
                restarts: KDR_RESTARTS,
                finalists: KDR_FINALISTS,
                seed: cfg.seed,
                ..Default::default()
            };
            fit(&xl, &y, cfg.kdr_with_action.then_some(&u), &opts)?.b
        }
        FeatureKind::Random => random_projection(live.len(), d, cfg.seed.wrapping_add(1000)),
    };
    let mut mean = vec![0.0; STATE_DIM];
    let mut scale = vec![1.0; STATE_DIM];
    let mut b = vec![0.0; STATE_DIM * d];
    for (k, &c) in live.iter().enumerate() {
        mean[c] = map.mean[k];
        scale[c] = map.scale[k];
        for j in 0..d {
            b[j * STATE_DIM + c] = bl[(k, j)];
        }
    }
    let mut p = Projection {
        mean,
        scale,
        b,
        dim: d,
        feature_scale: vec![1.0; d],
    };
    // Feature spread over the exploration data.
    for j in 0..d {
        let f: Vec<f64> = data.iter().map(|t| p.feature(&t.xf)[j]).collect();
        let m = f.iter().sum::<f64>() / n as f64;
        let sd = (f.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n as f64).sqrt();
        p.feature_scale[j] = sd.max(1e-9);
    }
    Ok(p)
}

/// The state columns that moved over `data` (variance above 1e-16): a column that never moved
/// (e.g. a joint the pattern does not drive) cannot be standardised.
pub(crate) fn live_columns(data: &[Transition]) -> Vec<usize> {
    let n = data.len() as f64;
    (0..STATE_DIM)
        .filter(|&c| {
            let m = data.iter().map(|t| t.xf[c]).sum::<f64>() / n;
            data.iter().map(|t| (t.xf[c] - m).powi(2)).sum::<f64>() / n > 1e-16
        })
        .collect()
}
