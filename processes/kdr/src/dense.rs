//! Blocked Cholesky factorisation and triangular solves for the exact objective.
//!
//! The exact objective factorises one N×N matrix per evaluation (N = 200 at the paper's size),
//! which with nalgebra's unblocked column Cholesky was half of an evaluation. Here the
//! factorisation is right-looking in blocks of [`BLOCK`] columns: each block's panel is
//! factorised column by column, and the trailing lower triangle is updated with
//! `matrixmultiply`'s packed, SIMD `dgemm` (the kernel nalgebra itself uses for products),
//! column block by column block, so only the lower triangle (plus the upper half of each
//! diagonal block) is computed. The solves are blocked the same way.
//!
//! Storage: column-major, leading dimension `n`; only the lower triangle is read, the strict
//! upper triangle is scratch.

/// Columns per block (chosen here: 32 and 48 time alike at N = 200..1000 on the development
/// machine; 16 is slower).
pub const BLOCK: usize = 32;

/// `C (m×w) ← C − A (m×k) · B (k×w)`, given as raw parts (pointer, row stride, column stride).
///
/// # Safety
/// The three regions must be valid for the given shapes and strides, and `c` must not overlap
/// `a` or `b`.
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_sub(
    m: usize,
    k: usize,
    w: usize,
    a: (*const f64, isize, isize),
    b: (*const f64, isize, isize),
    c: (*mut f64, isize, isize),
) {
    // SAFETY: forwarded from the caller.
    unsafe {
        matrixmultiply::dgemm(
            m, k, w, -1.0, a.0, a.1, a.2, b.0, b.1, b.2, 1.0, c.0, c.1, c.2,
        );
    }
}

/// The lower triangle of S = Gᵀ G (r×r, column-major, leading dimension r) for G n×r
/// (column-major, leading dimension n), in column blocks of [`GRAM_BLOCK`] with one `dgemm`
/// each: S[j.., j..j+w] = G[:, j..]ᵀ G[:, j..j+w]. Entries above the diagonal blocks are left
/// as they were.
pub fn gram_lower(g: &[f64], n: usize, r: usize, s: &mut [f64]) {
    assert!(g.len() >= n * r, "gram_lower: g is not n×r");
    assert!(s.len() >= r * r, "gram_lower: s is not r×r");
    let (ld, lr) = (n as isize, r as isize);
    let mut jb = 0;
    while jb < r {
        let w = GRAM_BLOCK.min(r - jb);
        // SAFETY: G's columns jb..r and S's rows jb..r of columns jb..jb+w are in bounds;
        // S does not overlap G (distinct slices).
        unsafe {
            matrixmultiply::dgemm(
                r - jb,
                n,
                w,
                1.0,
                g.as_ptr().add(jb * n),
                ld,
                1,
                g.as_ptr().add(jb * n),
                1,
                ld,
                0.0,
                s.as_mut_ptr().add(jb * r + jb),
                1,
                lr,
            );
        }
        jb += w;
    }
}

/// Columns per block of [`gram_lower`] (chosen here: at N = 1000, r = 200 it takes 1.19 ms
/// against 1.71 ms for the full product; 32 and 64 time alike, 16 and 100 are slower; a
/// recursive halving was slower still).
pub const GRAM_BLOCK: usize = 48;

/// Factorises the symmetric positive-definite n×n matrix `a` (column-major, lower triangle) in
/// place into L with A = L Lᵀ (L in the lower triangle). Returns false (and leaves `a`
/// partly overwritten) when a pivot is not positive and finite: A is not positive definite.
pub fn cholesky_in_place(a: &mut [f64], n: usize) -> bool {
    assert_eq!(a.len(), n * n, "cholesky_in_place: a is not n×n");
    let mut k = 0;
    while k < n {
        let kb = BLOCK.min(n - k);
        // The panel: columns k..k+kb, rows k..n (earlier blocks are already applied).
        for j in k..k + kb {
            for p in k..j {
                let ljp = a[p * n + j];
                if ljp != 0.0 {
                    let (head, tail) = a.split_at_mut(j * n);
                    let src = &head[p * n + j..p * n + n];
                    let dst = &mut tail[j..n];
                    for (d, s) in dst.iter_mut().zip(src) {
                        *d -= ljp * s;
                    }
                }
            }
            let d = a[j * n + j];
            if !(d > 0.0 && d.is_finite()) {
                return false;
            }
            let s = d.sqrt();
            a[j * n + j] = s;
            let inv = 1.0 / s;
            for v in &mut a[j * n + j + 1..j * n + n] {
                *v *= inv;
            }
        }
        // The trailing lower triangle: A[jb.., jb..jb+w] −= P[jb..] · P[jb..jb+w]ᵀ, with
        // P = A[.., k..k+kb], one column block at a time.
        let base = a.as_mut_ptr();
        let ld = n as isize;
        let mut jb = k + kb;
        while jb < n {
            let w = BLOCK.min(n - jb);
            // SAFETY: all offsets are inside the n×n buffer; the source columns k..k+kb and
            // the target columns jb..jb+w (jb ≥ k+kb) are disjoint.
            unsafe {
                let p = base.add(k * n + jb) as *const f64;
                gemm_sub(
                    n - jb,
                    kb,
                    w,
                    (p, 1, ld),
                    (p, ld, 1),
                    (base.add(jb * n + jb), 1, ld),
                );
            }
            jb += w;
        }
        k += kb;
    }
    true
}

/// Solves L Lᵀ X = B in place (`b`: n×r column-major, leading dimension n), with L from
/// [`cholesky_in_place`].
pub fn cholesky_solve_in_place(l: &[f64], n: usize, b: &mut [f64], r: usize) {
    assert_eq!(l.len(), n * n, "cholesky_solve_in_place: l is not n×n");
    assert_eq!(b.len(), n * r, "cholesky_solve_in_place: b is not n×r");
    let ld = n as isize;
    // Forward: L Y = B, block rows top to bottom.
    let mut k = 0;
    while k < n {
        let kb = BLOCK.min(n - k);
        for c in 0..r {
            let col = &mut b[c * n..(c + 1) * n];
            for j in k..k + kb {
                let y = col[j] / l[j * n + j];
                col[j] = y;
                for i in j + 1..k + kb {
                    col[i] -= l[j * n + i] * y;
                }
            }
        }
        let below = n - k - kb;
        if below > 0 {
            // SAFETY: L's rows k+kb..n of columns k..k+kb, B's rows k..k+kb (read) and rows
            // k+kb..n (written) of all r columns: in bounds, and the B parts are disjoint rows.
            unsafe {
                let bp = b.as_mut_ptr();
                gemm_sub(
                    below,
                    kb,
                    r,
                    (l.as_ptr().add(k * n + k + kb), 1, ld),
                    (bp.add(k) as *const f64, 1, ld),
                    (bp.add(k + kb), 1, ld),
                );
            }
        }
        k += kb;
    }
    // Backward: Lᵀ X = Y, block rows bottom to top.
    let mut end = n;
    while end > 0 {
        let kb = if end.is_multiple_of(BLOCK) {
            BLOCK
        } else {
            end % BLOCK
        };
        let k = end - kb;
        let below = n - end;
        if below > 0 {
            // X_k −= L[end.., k..end]ᵀ · X[end..]; element (p, i) of the transposed block is
            // L[end + i, k + p].
            // SAFETY: as in the forward pass, with rows end..n read and k..end written.
            unsafe {
                let bp = b.as_mut_ptr();
                gemm_sub(
                    kb,
                    below,
                    r,
                    (l.as_ptr().add(k * n + end), ld, 1),
                    (bp.add(end) as *const f64, 1, ld),
                    (bp.add(k), 1, ld),
                );
            }
        }
        for c in 0..r {
            let col = &mut b[c * n..(c + 1) * n];
            for j in (k..end).rev() {
                let mut s = col[j];
                for i in j + 1..end {
                    s -= l[j * n + i] * col[i];
                }
                col[j] = s / l[j * n + j];
            }
        }
        end = k;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    fn spd(n: usize) -> DMatrix<f64> {
        let g = DMatrix::from_fn(n, n, |i, j| ((i * 7 + j * 13) % 17) as f64 / 17.0 - 0.5);
        &g * g.transpose() + DMatrix::identity(n, n) * 0.5
    }

    #[test]
    fn blocked_cholesky_and_solve_match_nalgebra_across_block_edges() {
        for n in [1, 5, BLOCK, BLOCK + 1, 3 * BLOCK - 7, 150] {
            let a = spd(n);
            let mut l = a.clone();
            assert!(cholesky_in_place(l.as_mut_slice(), n));
            let want = a.clone().cholesky().unwrap().l();
            for j in 0..n {
                for i in j..n {
                    assert!((l[(i, j)] - want[(i, j)]).abs() < 1e-10, "n {n} L[{i},{j}]");
                }
            }
            let b = DMatrix::from_fn(n, 3, |i, c| (i as f64 + 1.0) * (c as f64 - 1.2));
            let mut x = b.clone();
            cholesky_solve_in_place(l.as_slice(), n, x.as_mut_slice(), 3);
            let resid = (&a * &x - &b).abs().max();
            assert!(resid < 1e-9, "n {n}: residual {resid}");
        }
    }

    #[test]
    fn the_blocked_gram_matches_the_full_product_on_its_lower_triangle() {
        for (n, r) in [(7, 1), (50, BLOCK), (90, BLOCK + 5), (300, 2 * BLOCK + 9)] {
            let g = DMatrix::from_fn(n, r, |i, j| ((i * 5 + j * 11) % 23) as f64 / 23.0 - 0.4);
            let want = g.transpose() * &g;
            let mut s = DMatrix::<f64>::from_element(r, r, f64::NAN);
            gram_lower(g.as_slice(), n, r, s.as_mut_slice());
            for j in 0..r {
                for i in j..r {
                    assert!(
                        (s[(i, j)] - want[(i, j)]).abs() < 1e-10,
                        "({n},{r}) S[{i},{j}]"
                    );
                }
            }
        }
    }

    #[test]
    fn an_indefinite_matrix_is_refused() {
        let mut a = spd(40);
        a[(20, 20)] = -5.0;
        assert!(!cholesky_in_place(a.as_mut_slice(), 40));
        let mut nan = spd(10);
        nan[(3, 3)] = f64::NAN;
        assert!(!cholesky_in_place(nan.as_mut_slice(), 10));
    }
}
