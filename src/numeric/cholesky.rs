//! Solving (A + δI) w = b for a symmetric positive definite A by a Cholesky factorisation
//! A + δI = L Lᵀ, in place and allocation-free: the solve of the least-squares fits and of the
//! refit at every heel strike ([`crate::dmp::Rls`]).
//!
//! Every entry is formed as in the textbook's row-by-row algorithm, by the same operations in
//! the same order: L_jj = √(A_jj + δ − Σ_k L_jk²) and L_ij = (A_ij − Σ_k L_ik L_jk) / L_jj, the
//! sums over k in increasing order; L y = b forward, then Lᵀ w = y backward, each w_i from
//! y_i − Σ_{k>i} L_ki w_k with k increasing. So the result is the same bits as the plain
//! algorithm (tested in `dmp::fit`); only the arrangement differs, so that the work vectorises:
//! L is kept by columns (L_ik at k·N + i), four rows of a column are formed side by side
//! (the L_ik of neighbouring rows are adjacent), and the forward substitution subtracts
//! L_·k y_k column by column. The back substitution stays one dot product per row (its order
//! needs the w computed last first).
//!
//! On x86-64 with AVX2 the factorisation and the substitutions run in AVX2 intrinsics (eight
//! rows a pass, two registers; no FMA, which would round differently), selected at run time
//! like [`crate::dmp::Kernels::forcing`]; on AArch64 in NEON intrinsics (eight rows a pass,
//! four registers of two; compiled in: every AArch64 CPU has NEON, and the feature
//! `portable-aarch64` leaves it out); elsewhere the portable code, whose inner loops the
//! compiler vectorises for the target's lanes. Both give the same bits (tested below). Why it
//! is written out: the solve of a 25 × 25 system is ≈ 3,000 products, and in the portable
//! form the bookkeeping of 25 short columns cost several times the arithmetic
//! (docs/performance.md, "The worst tick and the heel-strike refit").

/// Rows of L formed side by side by the portable code.
const LANES: usize = 4;

/// How far past the last column's end the solve may read and write (the AVX2 code's two
/// registers of four rows): the factor buffer is that much longer than N².
const PAD: usize = 8;

/// The length of [`solve`]'s `factor` for N unknowns: N² and room for the last group of rows
/// to read and write eight entries past the end of a column.
pub fn factor_len(n: usize) -> usize {
    n * n + PAD
}

/// Solves (A + δI) w = b for the symmetric `a` (N × N, column-major, only its lower triangle
/// read) into `w` (N long), with `factor` ([`factor_len`] long) as the workspace that receives
/// L (column-major lower triangle: L_ik at k·N + i; the entries above the diagonal are
/// scratch). False when A + δI is not positive definite (or a buffer has the wrong length).
pub fn solve(a: &[f64], delta: f64, b: &[f64], factor: &mut [f64], w: &mut [f64]) -> bool {
    let n = b.len();
    if a.len() != n * n || w.len() != n || factor.len() < factor_len(n) {
        return false;
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, and the lengths are checked above.
        return unsafe { avx2::solve(a, delta, b, factor, w) };
    }
    #[cfg(ccp_neon)]
    {
        // SAFETY: every AArch64 CPU has NEON, and the lengths are checked above.
        unsafe { neon::solve(a, delta, b, factor, w) }
    }
    #[cfg(not(ccp_neon))]
    {
        solve_portable(a, delta, b, factor, w)
    }
}

/// [`solve`] for any CPU (the lengths checked by the caller).
#[cfg_attr(ccp_neon, allow(dead_code))]
fn solve_portable(a: &[f64], delta: f64, b: &[f64], factor: &mut [f64], w: &mut [f64]) -> bool {
    let n = b.len();
    for j in 0..n {
        for r in (j..n).step_by(LANES) {
            let rows = (n - r).min(LANES);
            let mut acc = [0.0; LANES];
            acc[..rows].copy_from_slice(&a[j * n + r..j * n + r + rows]);
            if r == j {
                acc[0] += delta;
            }
            // Lanes past the last row read the next column's top (any finite or not value:
            // they are not stored).
            for k in 0..j {
                let ljk = factor[k * n + j];
                let l = &factor[k * n + r..k * n + r + LANES];
                for (v, &lik) in acc.iter_mut().zip(l) {
                    *v -= lik * ljk;
                }
            }
            factor[j * n + r..j * n + r + rows].copy_from_slice(&acc[..rows]);
        }
        let column = &mut factor[j * n + j..j * n + n];
        let d = column[0];
        if !(d > 0.0) {
            return false;
        }
        let d = d.sqrt();
        column[0] = d;
        column[1..].iter_mut().for_each(|v| *v /= d);
    }
    // L y = b, column by column, then Lᵀ w = y.
    w.copy_from_slice(b);
    for k in 0..n {
        let column = &factor[k * n + k..k * n + n];
        let wk = w[k] / column[0];
        w[k] = wk;
        for (v, &l) in w[k + 1..].iter_mut().zip(&column[1..]) {
            *v -= l * wk;
        }
    }
    for i in (0..n).rev() {
        let column = &factor[i * n + i..i * n + n];
        let mut v = w[i];
        for (&l, &wk) in column[1..].iter().zip(&w[i + 1..]) {
            v -= l * wk;
        }
        w[i] = v / column[0];
    }
    true
}

/// [`solve`] in AVX2 intrinsics: the same operations in the same order, four rows to a
/// register, eight rows a pass.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::PAD;
    use std::arch::x86_64::*;

    /// # Safety
    /// The CPU must support AVX2; `a` is N², `b` and `w` N, `factor` at least N² + [`PAD`]
    /// long.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn solve(
        a: &[f64],
        delta: f64,
        b: &[f64],
        factor: &mut [f64],
        w: &mut [f64],
    ) -> bool {
        let n = b.len();
        debug_assert!(a.len() == n * n && w.len() == n && factor.len() >= n * n + PAD);
        let f = factor.as_mut_ptr();
        for j in 0..n {
            // SAFETY (all of this loop): every access is at k·N + r + 8 or below for
            // k ≤ j < N and r < N, within N² + PAD; `a` is read only within its N².
            let mut r = j;
            while r < n {
                let (mut lo, mut hi) = (load_column(a, j * n + r), load_column(a, j * n + r + 4));
                if r == j {
                    lo = _mm256_blend_pd::<1>(lo, _mm256_add_pd(lo, _mm256_set1_pd(delta)));
                }
                let (mut k, ljk) = (0, f.add(j));
                while k + 2 <= j {
                    let (c0, c1) = (f.add(k * n + r), f.add((k + 1) * n + r));
                    let (l0, l1) = (
                        _mm256_set1_pd(*ljk.add(k * n)),
                        _mm256_set1_pd(*ljk.add((k + 1) * n)),
                    );
                    lo = _mm256_sub_pd(lo, _mm256_mul_pd(_mm256_loadu_pd(c0), l0));
                    hi = _mm256_sub_pd(hi, _mm256_mul_pd(_mm256_loadu_pd(c0.add(4)), l0));
                    lo = _mm256_sub_pd(lo, _mm256_mul_pd(_mm256_loadu_pd(c1), l1));
                    hi = _mm256_sub_pd(hi, _mm256_mul_pd(_mm256_loadu_pd(c1.add(4)), l1));
                    k += 2;
                }
                if k < j {
                    let c0 = f.add(k * n + r);
                    let l0 = _mm256_set1_pd(*ljk.add(k * n));
                    lo = _mm256_sub_pd(lo, _mm256_mul_pd(_mm256_loadu_pd(c0), l0));
                    hi = _mm256_sub_pd(hi, _mm256_mul_pd(_mm256_loadu_pd(c0.add(4)), l0));
                }
                // Lanes past the last row land above the diagonal of later columns (scratch,
                // written before it is read) or in the padding.
                _mm256_storeu_pd(f.add(j * n + r), lo);
                _mm256_storeu_pd(f.add(j * n + r + 4), hi);
                r += 8;
            }
            let diag = f.add(j * n + j);
            let d = *diag;
            if !(d > 0.0) {
                return false;
            }
            let d = d.sqrt();
            *diag = d;
            let dv = _mm256_set1_pd(d);
            let mut i = j + 1;
            while i < n {
                let p = f.add(j * n + i);
                _mm256_storeu_pd(p, _mm256_div_pd(_mm256_loadu_pd(p), dv));
                i += 4;
            }
        }
        forward(n, f, b, w);
        super::backward(n, f, w);
        true
    }

    /// Four entries of a column of A from `at`, zero past its end.
    ///
    /// # Safety
    /// AVX2.
    #[inline(always)]
    unsafe fn load_column(a: &[f64], at: usize) -> __m256d {
        if at + 4 <= a.len() {
            // SAFETY: in bounds, just checked.
            _mm256_loadu_pd(a.as_ptr().add(at))
        } else {
            let mut v = [0.0; 4];
            for (o, &x) in v.iter_mut().zip(a.get(at..).unwrap_or(&[])) {
                *o = x;
            }
            _mm256_loadu_pd(v.as_ptr())
        }
    }

    /// L y = b into `w`, column by column: y_k = w_k / L_kk, then w_i −= L_ik y_k below.
    ///
    /// # Safety
    /// AVX2; `f` the factor of N unknowns ([`PAD`] long past N²), `b` and `w` N long.
    #[inline(always)]
    unsafe fn forward(n: usize, f: *const f64, b: &[f64], w: &mut [f64]) {
        w.copy_from_slice(b);
        let wp = w.as_mut_ptr();
        for k in 0..n {
            // SAFETY: k < N, and the vector accesses stop at i + 4 ≤ N.
            let column = f.add(k * n);
            let wk = *wp.add(k) / *column.add(k);
            *wp.add(k) = wk;
            let wv = _mm256_set1_pd(wk);
            let mut i = k + 1;
            while i + 4 <= n {
                let v = _mm256_loadu_pd(wp.add(i));
                let l = _mm256_loadu_pd(column.add(i));
                _mm256_storeu_pd(wp.add(i), _mm256_sub_pd(v, _mm256_mul_pd(l, wv)));
                i += 4;
            }
            while i < n {
                *wp.add(i) -= *column.add(i) * wk;
                i += 1;
            }
        }
    }
}

/// Lᵀ w = y in place, row by row from the last: w_i = (y_i − Σ_{k>i} L_ki w_k) / L_ii,
/// the sum with k increasing, four terms an iteration.
///
/// # Safety
/// `f` the factor of N unknowns, `w` N long. (Scalar code: the AVX2 and NEON solves share
/// it.)
#[cfg(any(target_arch = "x86_64", ccp_neon))]
#[inline(always)]
pub(crate) unsafe fn backward(n: usize, f: *const f64, w: &mut [f64]) {
    let wp = w.as_mut_ptr();
    for i in (0..n).rev() {
        // SAFETY: every index is below N within the column and within w.
        let column = f.add(i * n);
        let mut v = *wp.add(i);
        let mut k = i + 1;
        while k + 4 <= n {
            v -= *column.add(k) * *wp.add(k);
            v -= *column.add(k + 1) * *wp.add(k + 1);
            v -= *column.add(k + 2) * *wp.add(k + 2);
            v -= *column.add(k + 3) * *wp.add(k + 3);
            k += 4;
        }
        while k < n {
            v -= *column.add(k) * *wp.add(k);
            k += 1;
        }
        *wp.add(i) = v / *column.add(i);
    }
}

/// [`solve`] in NEON intrinsics: the same operations in the same order as the portable code,
/// two rows to a register, eight rows a pass (four registers), as the AVX2 build.
#[cfg(ccp_neon)]
mod neon {
    use super::PAD;
    use std::arch::aarch64::*;

    /// # Safety
    /// `a` is N², `b` and `w` N, `factor` at least N² + [`PAD`] long (NEON is part of every
    /// AArch64 CPU).
    pub(super) unsafe fn solve(
        a: &[f64],
        delta: f64,
        b: &[f64],
        factor: &mut [f64],
        w: &mut [f64],
    ) -> bool {
        let n = b.len();
        debug_assert!(a.len() == n * n && w.len() == n && factor.len() >= n * n + PAD);
        let f = factor.as_mut_ptr();
        for j in 0..n {
            // SAFETY (all of this loop): every access is at k·N + r + 8 or below for
            // k ≤ j < N and r < N, within N² + PAD; `a` is read only within its N².
            let mut r = j;
            while r < n {
                // Eight rows a pass, four or two for the last rows of the column (the same
                // operations for every row it forms: rows are independent).
                match n - r {
                    1..=2 => rows::<1>(a, delta, f, n, j, r),
                    3..=4 => rows::<2>(a, delta, f, n, j, r),
                    _ => rows::<4>(a, delta, f, n, j, r),
                }
                r += 8;
            }
            let diag = f.add(j * n + j);
            let d = *diag;
            if !(d > 0.0) {
                return false;
            }
            let d = d.sqrt();
            *diag = d;
            let dv = vdupq_n_f64(d);
            let mut i = j + 1;
            while i < n {
                let p = f.add(j * n + i);
                vst1q_f64(p, vdivq_f64(vld1q_f64(p), dv));
                i += 2;
            }
        }
        forward(n, f, b, w);
        super::backward(n, f, w);
        true
    }

    /// Rows r .. r + 2R of column j of L (before the scaling by L_jj): A's entries less
    /// Σ_k L_ik L_jk, the k loop by two; the lanes past the column's last row land above the
    /// diagonal of later columns (scratch, written before it is read) or in the padding.
    ///
    /// # Safety
    /// As [`solve`]'s loop: `f` the factor of N unknowns ([`PAD`] long past N²), `a` N², and
    /// j ≤ r < N.
    #[inline(always)]
    unsafe fn rows<const R: usize>(
        a: &[f64],
        delta: f64,
        f: *mut f64,
        n: usize,
        j: usize,
        r: usize,
    ) {
        let at = j * n + r;
        let mut acc = [vdupq_n_f64(0.0); R];
        if at + 2 * R <= a.len() {
            let p = a.as_ptr().add(at);
            for (q, v) in acc.iter_mut().enumerate() {
                *v = vld1q_f64(p.add(2 * q));
            }
        } else {
            for (q, v) in acc.iter_mut().enumerate() {
                *v = load_column(a, at + 2 * q);
            }
        }
        if r == j {
            acc[0] = vsetq_lane_f64::<0>(vgetq_lane_f64::<0>(acc[0]) + delta, acc[0]);
        }
        let (mut k, ljk) = (0, f.add(j));
        while k + 2 <= j {
            let (c0, c1) = (f.add(k * n + r), f.add((k + 1) * n + r));
            let (l0, l1) = (*ljk.add(k * n), *ljk.add((k + 1) * n));
            for (q, v) in acc.iter_mut().enumerate() {
                *v = vsubq_f64(*v, vmulq_n_f64(vld1q_f64(c0.add(2 * q)), l0));
            }
            for (q, v) in acc.iter_mut().enumerate() {
                *v = vsubq_f64(*v, vmulq_n_f64(vld1q_f64(c1.add(2 * q)), l1));
            }
            k += 2;
        }
        if k < j {
            let c0 = f.add(k * n + r);
            let l0 = *ljk.add(k * n);
            for (q, v) in acc.iter_mut().enumerate() {
                *v = vsubq_f64(*v, vmulq_n_f64(vld1q_f64(c0.add(2 * q)), l0));
            }
        }
        for (q, v) in acc.iter().enumerate() {
            vst1q_f64(f.add(at + 2 * q), *v);
        }
    }

    /// Two entries of a column of A from `at`, zero past its end.
    #[inline(always)]
    fn load_column(a: &[f64], at: usize) -> float64x2_t {
        match a.get(at..at + 2) {
            // SAFETY: two values, in bounds.
            Some(v) => unsafe { vld1q_f64(v.as_ptr()) },
            None => {
                let mut v = [0.0; 2];
                for (o, &x) in v.iter_mut().zip(a.get(at..).unwrap_or(&[])) {
                    *o = x;
                }
                // SAFETY: a local array of two.
                unsafe { vld1q_f64(v.as_ptr()) }
            }
        }
    }

    /// L y = b into `w`, column by column: y_k = w_k / L_kk, then w_i −= L_ik y_k below.
    ///
    /// # Safety
    /// `f` the factor of N unknowns ([`PAD`] long past N²), `b` and `w` N long.
    #[inline(always)]
    unsafe fn forward(n: usize, f: *const f64, b: &[f64], w: &mut [f64]) {
        w.copy_from_slice(b);
        let wp = w.as_mut_ptr();
        for k in 0..n {
            // SAFETY: k < N, and the vector accesses stop at i + 2 ≤ N.
            let column = f.add(k * n);
            let wk = *wp.add(k) / *column.add(k);
            *wp.add(k) = wk;
            let mut i = k + 1;
            while i + 2 <= n {
                let v = vld1q_f64(wp.add(i));
                let l = vld1q_f64(column.add(i));
                vst1q_f64(wp.add(i), vsubq_f64(v, vmulq_n_f64(l, wk)));
                i += 2;
            }
            if i < n {
                *wp.add(i) -= *column.add(i) * wk;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A symmetric positive definite N × N matrix with a band, as the fits' normal equations,
    /// and a right-hand side.
    fn system(n: usize) -> (Vec<f64>, Vec<f64>) {
        let mut a = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                let d = i.abs_diff(j) as f64;
                let band = if d < 6.0 { (-(d * d) / 4.0).exp() } else { 0.0 };
                // Diagonally dominant (row sums of the band below 5.1 for N ≤ 50).
                let diagonal = if i == j { 6.0 } else { 0.0 };
                a[j * n + i] = band * (1.0 + 0.01 * (i + j) as f64) + diagonal;
            }
        }
        let b = (0..n).map(|i| (i as f64 * 0.7).sin() + 0.3).collect();
        (a, b)
    }

    #[test]
    fn the_solve_is_bit_identical_on_every_build_and_solves_the_system() {
        for n in [1, 2, 3, 4, 5, 7, 8, 9, 10, 16, 17, 25, 33, 50] {
            let (a, b) = system(n);
            let delta = 1e-6;
            let (mut fa, mut wa) = (vec![0.0; factor_len(n)], vec![0.0; n]);
            let (mut fp, mut wp) = (vec![0.0; factor_len(n)], vec![0.0; n]);
            assert!(solve(&a, delta, &b, &mut fa, &mut wa), "N = {n}");
            assert!(solve_portable(&a, delta, &b, &mut fp, &mut wp), "N = {n}");
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(&wa),
                bits(&wp),
                "N = {n}: the build this CPU selects vs portable"
            );
            for i in 0..n {
                let r: f64 = (0..n).map(|j| a[j * n + i] * wa[j]).sum::<f64>() + delta * wa[i];
                assert!((r - b[i]).abs() < 1e-9, "N = {n}, row {i}: {r} vs {}", b[i]);
            }
        }
    }

    #[test]
    fn an_indefinite_matrix_or_wrong_lengths_are_refused() {
        let (mut a, b) = system(9);
        a[4 * 9 + 4] = -5.0;
        let (mut f, mut w) = (vec![0.0; factor_len(9)], vec![0.0; 9]);
        assert!(!solve(&a, 0.0, &b, &mut f, &mut w));
        assert!(!solve_portable(&a, 0.0, &b, &mut f, &mut w));
        assert!(!solve(&a, 0.0, &b, &mut f[..80], &mut w));
        assert!(!solve(&a[..80], 0.0, &b, &mut f, &mut w));
    }
}
