//! The Stiefel manifold: orthonormal bases, random ones, tangent projection and the descent with a QR retraction ([`descend`]).

use crate::*;
use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// QR retraction: the Q factor of `a` with a positive-diagonal R (so it is unique).
pub fn orthonormalize(a: &DMatrix<f64>) -> DMatrix<f64> {
    let qr = a.clone().qr();
    let mut q = qr.q();
    let r = qr.r();
    for c in 0..q.ncols() {
        if r[(c, c)] < 0.0 {
            let mut col = q.column_mut(c);
            col *= -1.0;
        }
    }
    q
}

/// A random M×d matrix with orthonormal columns (Gaussian, then QR), seeded.
pub fn random_projection(m: usize, d: usize, seed: u64) -> DMatrix<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let a = DMatrix::from_fn(m, d, |_, _| StandardNormal.sample(&mut rng));
    orthonormalize(&a)
}

/// Tangent-space projection of a Euclidean gradient at `b` on the Stiefel manifold.
pub(crate) fn tangent(b: &DMatrix<f64>, g: &DMatrix<f64>) -> DMatrix<f64> {
    let btg = b.transpose() * g;
    let sym = (&btg + btg.transpose()) * 0.5;
    g - b * sym
}

/// Minimises `obj` from `b0` on the Stiefel manifold (projected gradient, Armijo
/// backtracking, QR retraction); returns (B, J, accepted-step trace, iterations). J never
/// increases across accepted steps.
pub fn descend(
    obj: &impl ObjectiveFn,
    b0: DMatrix<f64>,
    max_iter: usize,
    tol: f64,
) -> (DMatrix<f64>, f64, Vec<f64>, usize) {
    let mut b = b0;
    let (mut j, mut g) = obj.value_and_gradient(&b);
    let mut trace = vec![j];
    let mut step = 0.5;
    let mut iters = 0;
    let mut small = 0;
    // The previous iterate and its tangent gradient, for the Barzilai–Borwein step.
    let mut prev: Option<(DMatrix<f64>, DMatrix<f64>)> = None;
    for _ in 0..max_iter {
        iters += 1;
        let xi = tangent(&b, &g);
        let gn2 = xi.norm_squared();
        if gn2.sqrt() < 1e-10 {
            break;
        }
        // Backtracking: the step is relative to the gradient's size. The first trial is the
        // Barzilai–Borwein step α = ⟨s, s⟩/⟨s, y⟩ (s = B − B_prev, y = ξ − ξ_prev: a
        // curvature estimate, so the first trial is usually accepted and the descent is far
        // faster than with a remembered step; Wen & Yin 2013 use it on the Stiefel manifold),
        // at most one unit of relative step.
        let scale = 1.0 / gn2.sqrt();
        let bb = prev.as_ref().and_then(|(bp, xp)| {
            let s = &b - bp;
            let yv = &xi - xp;
            let sy = s.dot(&yv);
            (sy > 0.0).then(|| s.norm_squared() / sy)
        });
        let mut t = match bb {
            Some(alpha) => (alpha / scale).min(1.0),
            None => step * 2.0,
        };
        let mut accepted = None;
        for trial in 0..20 {
            let cand = orthonormalize(&(&b - &xi * (t * scale)));
            // The first trial (usually accepted) computes the gradient with the value: one
            // factorisation instead of two per iteration.
            let (jc, gc) = if trial == 0 {
                let (v, gr) = obj.value_and_gradient(&cand);
                (v, Some(gr))
            } else {
                (obj.value(&cand), None)
            };
            if jc <= j - 1e-4 * t * scale * gn2 {
                accepted = Some((cand, jc, gc));
                break;
            }
            t *= 0.5;
        }
        let Some((bn, jn, gn)) = accepted else {
            break;
        };
        step = t;
        let rel = (j - jn) / j.abs().max(1e-300);
        prev = Some((b, xi));
        b = bn;
        let (jv, gv) = match gn {
            Some(gr) => (jn, gr),
            None => obj.value_and_gradient(&b),
        };
        j = jv;
        g = gv;
        trace.push(j);
        if rel < tol {
            small += 1;
            if small >= 2 {
                break;
            }
        } else {
            small = 0;
        }
    }
    (b, j, trace, iters)
}
