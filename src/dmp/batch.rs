//! The batch fits of [`super::fit`] (least squares and LWR over a cycle's forcing targets),
//! arranged so that the work vectorises, with the same floating-point operations in the same
//! order as the point-by-point formulation, so the same bits (docs/performance.md,
//! "Fitting").
//!
//! # Least squares
//! The normal equations ΦᵀΦ w = Φᵀf: each entry (ΦᵀΦ)_ij = Σ_k φ_i(x_k) φ_j(x_k) and
//! (Φᵀf)_j = Σ_k f_k φ_j(x_k) is a sum over the grid points in k order. The features of every
//! point go into a table, row by row ([`Kernels::feature_rows`]: only the kernels of the
//! point's window, the rest exactly 0), and the sums are formed by blocks of four kernels by
//! four over the rows where both groups have a non-zero feature: sixteen independent sums,
//! each in k order, in four registers. The products a block adds besides the point-by-point
//! band are φ · 0 = +0 (features are ≥ 0) and f · 0 = ±0, which change no sum (a sum that
//! starts at +0 never becomes −0). The solve is [`cholesky::solve`].
//!
//! # LWR
//! w_i = Σ_k ψ_i x_k f_k / Σ_k ψ_i x_k², each kernel over the points where
//! h_i (x − c_i)² ≤ 40: four kernels side by side, one sum per lane in k order, over the
//! rows where any of the four is within its window (found by bisection when the phases
//! decrease, as on the fit grid; otherwise every row).
//!
//! Both run in AVX2 intrinsics on x86-64 CPUs that have it (selected at run time, like
//! [`Kernels::forcing`]), the portable code elsewhere; the two give the same bits (tested).

use super::kernels::{exp_neg, Kernels};
use super::{DmpError, ForcingTargets};
use crate::numeric::cholesky;
use nalgebra::DMatrix;

/// Kernels in a group: one AVX2 register of f64.
const GROUP: usize = 4;

/// Points farther from a kernel's centre than h (x − c)² = this are left out of its LWR
/// sums: their activation is below e^−40 ≈ 4·10⁻¹⁸ of the kernel's peak.
pub(super) const LWR_WINDOW_EXPONENT: f64 = 40.0;

/// The features of every point, row by row, and per group of [`GROUP`] kernels the rows
/// where any of them is non-zero.
struct FeatureTable {
    /// Row k's features at k·stride (stride = N rounded up to a multiple of [`GROUP`]).
    values: Vec<f64>,
    stride: usize,
    /// Per group: its first row with a non-zero feature and the row after its last (0, 0 if
    /// none).
    groups: Vec<(usize, usize)>,
}

impl FeatureTable {
    fn new(kernels: &Kernels, phases: &[f64]) -> Self {
        let stride = kernels.len().div_ceil(GROUP) * GROUP;
        // Filled row by row (not zeroed first: a quarter of a fit's instructions went into
        // zeroing the table).
        let mut values = Vec::with_capacity(phases.len() * stride);
        let mut ranges = Vec::with_capacity(phases.len());
        kernels.feature_rows(phases, stride, &mut values, &mut ranges);
        let mut groups = vec![(usize::MAX, 0); stride / GROUP];
        for (k, &(lo, hi)) in ranges.iter().enumerate() {
            for g in &mut groups[lo / GROUP..hi.div_ceil(GROUP)] {
                *g = (g.0.min(k), k + 1);
            }
        }
        for g in &mut groups {
            if g.0 == usize::MAX {
                *g = (0, 0);
            }
        }
        Self {
            values,
            stride,
            groups,
        }
    }

    /// The rows where both groups `a` and `b` may be non-zero.
    fn common_rows(&self, a: usize, b: usize) -> std::ops::Range<usize> {
        let ((fa, ea), (fb, eb)) = (self.groups[a], self.groups[b]);
        fa.max(fb)..ea.min(eb).max(fa.max(fb))
    }
}

/// Least squares with the ridge δ (`None`: 10⁻¹⁰ · tr(ΦᵀΦ)/N), over the points of `t`.
pub(super) fn least_squares(
    kernels: &Kernels,
    t: &ForcingTargets,
    ridge: Option<f64>,
) -> Result<Vec<f64>, DmpError> {
    let n = kernels.len();
    let rows = t.phase.len().min(t.target.len());
    let table = FeatureTable::new(kernels, &t.phase[..rows]);
    let (mut ata, mut atb) = (DMatrix::<f64>::zeros(n, n), vec![0.0; n]);
    normal_equations(&table, &t.target[..rows], n, ata.as_mut_slice(), &mut atb);
    super::fit::mirror_upper(&mut ata);
    let ridge = ridge.unwrap_or(1e-10 * ata.trace() / n as f64);
    let (mut factor, mut w) = (vec![0.0; cholesky::factor_len(n)], vec![0.0; n]);
    if !cholesky::solve(ata.as_slice(), ridge, &atb, &mut factor, &mut w) {
        return Err(DmpError::Singular("normal equations not positive definite"));
    }
    Ok(w)
}

/// The upper triangle of ΦᵀΦ (column-major N × N, 0 on entry) and Φᵀf into `ata` and `atb`.
fn normal_equations(table: &FeatureTable, f: &[f64], n: usize, ata: &mut [f64], atb: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, the only requirement of the AVX2 build.
        return unsafe { avx2::normal_equations(table, f, n, ata, atb) };
    }
    normal_equations_portable(table, f, n, ata, atb)
}

/// [`normal_equations`] for any CPU: the same blocks, lane by lane.
fn normal_equations_portable(
    table: &FeatureTable,
    f: &[f64],
    n: usize,
    ata: &mut [f64],
    atb: &mut [f64],
) {
    let (s, groups) = (table.stride, table.groups.len());
    for gi in 0..groups {
        for gj in gi..groups {
            let mut acc = [[0.0; GROUP]; GROUP];
            for k in table.common_rows(gi, gj) {
                let row = &table.values[k * s..(k + 1) * s];
                let phi_i = &row[gi * GROUP..(gi + 1) * GROUP];
                for (c, a) in acc.iter_mut().enumerate() {
                    let phi_j = row[gj * GROUP + c];
                    for (v, &p) in a.iter_mut().zip(phi_i) {
                        *v += p * phi_j;
                    }
                }
            }
            store_block(&acc, gi, gj, n, ata);
        }
        let mut acc = [0.0; GROUP];
        let (first, end) = table.groups[gi];
        for (k, &fk) in (first..end).zip(&f[first..end]) {
            let row = &table.values[k * s + gi * GROUP..k * s + (gi + 1) * GROUP];
            for (v, &p) in acc.iter_mut().zip(row) {
                *v += fk * p;
            }
        }
        store_rhs(&acc, gi, atb);
    }
}

/// Block (gi, gj)'s sums (`acc[c][l]` = entry (4gi + l, 4gj + c)) into the upper triangle.
fn store_block(acc: &[[f64; GROUP]; GROUP], gi: usize, gj: usize, n: usize, ata: &mut [f64]) {
    for (c, a) in acc.iter().enumerate() {
        let j = gj * GROUP + c;
        for (l, &v) in a.iter().enumerate() {
            let i = gi * GROUP + l;
            if i <= j && j < n {
                ata[j * n + i] = v;
            }
        }
    }
}

/// Group g's sums Σ f φ into `atb` (N long).
fn store_rhs(acc: &[f64; GROUP], g: usize, atb: &mut [f64]) {
    for (l, &v) in acc.iter().enumerate() {
        if let Some(b) = atb.get_mut(g * GROUP + l) {
            *b = v;
        }
    }
}

/// Per-kernel locally weighted regression over the points of `t` (see the module doc); a
/// kernel without a point in its window gets the sums over every point (with `f64::exp`).
pub(super) fn lwr(kernels: &Kernels, t: &ForcingTargets) -> Vec<f64> {
    let n = kernels.len();
    let rows = t.phase.len().min(t.target.len());
    let (x, f) = (&t.phase[..rows], &t.target[..rows]);
    let groups = n.div_ceil(GROUP);
    let (mut c, mut h) = (vec![0.0; groups * GROUP], vec![1.0; groups * GROUP]);
    c[..n].copy_from_slice(kernels.centres());
    h[..n].copy_from_slice(kernels.widths());
    let ranges = lwr_rows(&c[..n], &h[..n], x);
    let mut sums = vec![(0.0, 0.0); groups * GROUP];
    lwr_sums(&c, &h, x, f, &ranges, &mut sums);
    sums.truncate(n);
    c.iter()
        .zip(&h)
        .zip(sums)
        .map(|((&c, &h), (mut num, mut den))| {
            if den == 0.0 {
                for (&x, &f) in x.iter().zip(f) {
                    let psi = (-h * (x - c) * (x - c)).exp();
                    num += psi * x * f;
                    den += psi * x * x;
                }
            }
            if den > 0.0 {
                num / den
            } else {
                0.0
            }
        })
        .collect()
}

/// Per group of [`GROUP`] kernels, the rows that can be within [`LWR_WINDOW_EXPONENT`] of any
/// of them: when the phases decrease strictly, the rows with |x − c| ≤ √(41/h) for some kernel
/// of the group (a margin that rounding cannot cross), found by bisection; otherwise all.
fn lwr_rows(c: &[f64], h: &[f64], x: &[f64]) -> Vec<std::ops::Range<usize>> {
    let decreasing = x.windows(2).all(|p| p[1] < p[0]);
    c.chunks(GROUP)
        .zip(h.chunks(GROUP))
        .map(|(c, h)| {
            if !decreasing {
                return 0..x.len();
            }
            let (mut from, mut to) = (x.len(), 0);
            for (&c, &h) in c.iter().zip(h) {
                let r = ((LWR_WINDOW_EXPONENT + 1.0) / h).sqrt();
                let start = x.partition_point(|&x| x > c + r);
                let end = x.partition_point(|&x| x >= c - r);
                if start < end {
                    (from, to) = (from.min(start), to.max(end));
                }
            }
            from.min(to)..to
        })
        .collect()
}

/// The LWR sums (Σ ψ x f, Σ ψ x²) of every kernel over its group's rows, into `sums` (one
/// per kernel of the padded `c` and `h`).
fn lwr_sums(
    c: &[f64],
    h: &[f64],
    x: &[f64],
    f: &[f64],
    ranges: &[std::ops::Range<usize>],
    sums: &mut [(f64, f64)],
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, the only requirement of the AVX2 build.
        return unsafe { avx2::lwr_sums(c, h, x, f, ranges, sums) };
    }
    lwr_sums_portable(c, h, x, f, ranges, sums)
}

/// [`lwr_sums`] for any CPU: four kernels lane by lane.
fn lwr_sums_portable(
    c: &[f64],
    h: &[f64],
    x: &[f64],
    f: &[f64],
    ranges: &[std::ops::Range<usize>],
    sums: &mut [(f64, f64)],
) {
    let groups = c
        .chunks(GROUP)
        .zip(h.chunks(GROUP))
        .zip(sums.chunks_mut(GROUP));
    for (((c, h), out), rows) in groups.zip(ranges) {
        for (l, o) in out.iter_mut().enumerate() {
            let (mut num, mut den) = (0.0, 0.0);
            for (&x, &f) in x[rows.clone()].iter().zip(&f[rows.clone()]) {
                let e = h[l] * (x - c[l]) * (x - c[l]);
                if e <= LWR_WINDOW_EXPONENT {
                    let psi = exp_neg(e);
                    num += psi * x * f;
                    den += psi * x * x;
                }
            }
            *o = (num, den);
        }
    }
}

/// The two loops in AVX2 intrinsics: the same operations in the same order as the portable
/// ones, four lanes to a register, no FMA; so the same bits. (A lane outside its window adds
/// ψ = 0 where the portable code adds nothing: the same sum for finite targets.)
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{store_block, store_rhs, FeatureTable, GROUP, LWR_WINDOW_EXPONENT};
    use crate::dmp::kernels::avx2::exp_neg;
    use std::arch::x86_64::*;

    /// # Safety
    /// The CPU must support AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn normal_equations(
        table: &FeatureTable,
        f: &[f64],
        n: usize,
        ata: &mut [f64],
        atb: &mut [f64],
    ) {
        let (s, groups) = (table.stride, table.groups.len());
        let values = table.values.as_ptr();
        for gi in 0..groups {
            for gj in gi..groups {
                let mut acc = [_mm256_setzero_pd(); GROUP];
                for k in table.common_rows(gi, gj) {
                    // In bounds: row k < the table's rows, both groups within its stride.
                    let row = values.add(k * s);
                    let phi_i = _mm256_loadu_pd(row.add(gi * GROUP));
                    let phi_j = row.add(gj * GROUP);
                    for (c, a) in acc.iter_mut().enumerate() {
                        *a = _mm256_add_pd(*a, _mm256_mul_pd(phi_i, _mm256_set1_pd(*phi_j.add(c))));
                    }
                }
                let mut block = [[0.0; GROUP]; GROUP];
                for (b, a) in block.iter_mut().zip(acc) {
                    _mm256_storeu_pd(b.as_mut_ptr(), a);
                }
                store_block(&block, gi, gj, n, ata);
            }
            let (first, end) = table.groups[gi];
            let mut acc = _mm256_setzero_pd();
            for (k, &fk) in (first..end).zip(&f[first..end]) {
                let phi = _mm256_loadu_pd(values.add(k * s + gi * GROUP));
                acc = _mm256_add_pd(acc, _mm256_mul_pd(_mm256_set1_pd(fk), phi));
            }
            let mut sums = [0.0; GROUP];
            _mm256_storeu_pd(sums.as_mut_ptr(), acc);
            store_rhs(&sums, gi, atb);
        }
    }

    /// # Safety
    /// The CPU must support AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn lwr_sums(
        c: &[f64],
        h: &[f64],
        x: &[f64],
        f: &[f64],
        ranges: &[std::ops::Range<usize>],
        sums: &mut [(f64, f64)],
    ) {
        let window = _mm256_set1_pd(LWR_WINDOW_EXPONENT);
        let groups = c.chunks_exact(GROUP).zip(h.chunks_exact(GROUP));
        for (g, ((c, h), rows)) in groups.zip(ranges).enumerate() {
            let (c, h) = (_mm256_loadu_pd(c.as_ptr()), _mm256_loadu_pd(h.as_ptr()));
            let (mut num, mut den) = (_mm256_setzero_pd(), _mm256_setzero_pd());
            for (&x, &f) in x[rows.clone()].iter().zip(&f[rows.clone()]) {
                let xv = _mm256_set1_pd(x);
                let d = _mm256_sub_pd(xv, c);
                let e = _mm256_mul_pd(_mm256_mul_pd(h, d), d);
                let psi = exp_neg(_mm256_min_pd(e, window));
                let psi = _mm256_and_pd(psi, _mm256_cmp_pd::<_CMP_LE_OQ>(e, window));
                let px = _mm256_mul_pd(psi, xv);
                num = _mm256_add_pd(num, _mm256_mul_pd(px, _mm256_set1_pd(f)));
                den = _mm256_add_pd(den, _mm256_mul_pd(px, xv));
            }
            let (mut nums, mut dens) = ([0.0; GROUP], [0.0; GROUP]);
            _mm256_storeu_pd(nums.as_mut_ptr(), num);
            _mm256_storeu_pd(dens.as_mut_ptr(), den);
            for (l, o) in sums[g * GROUP..(g + 1) * GROUP].iter_mut().enumerate() {
                *o = (nums[l], dens[l]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dmp::DmpParams;

    /// Cycles as the fits see them: analytic curves over the grid, and a target over phases
    /// that do not decrease (three cycles one after the other).
    fn targets() -> Vec<ForcingTargets> {
        let p = DmpParams::default();
        let mut out: Vec<ForcingTargets> = [1.0, 1.1, 0.8]
            .iter()
            .map(|&tau| {
                let t: Vec<f64> = (0..51).map(|i| tau * i as f64 / 50.0).collect();
                let y: Vec<f64> = t
                    .iter()
                    .map(|&t| 0.3 + 0.5 * (std::f64::consts::TAU * t / tau).sin() + 0.1 * t)
                    .collect();
                ForcingTargets::from_cycle(&p, &t, &y).unwrap()
            })
            .collect();
        let mut all = out[0].clone();
        for t in &out[1..] {
            all.phase.extend(&t.phase);
            all.target.extend(&t.target);
        }
        out.push(all);
        out
    }

    #[test]
    fn the_vectorised_loops_are_bit_identical_to_the_portable_ones() {
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for n in [1, 3, 10, 25, 50] {
            let kernels = Kernels::paper(n, 2.0).unwrap();
            for t in targets() {
                let table = FeatureTable::new(&kernels, &t.phase);
                let mut portable = Vec::new();
                let mut ranges = Vec::new();
                kernels.feature_rows_portable(&t.phase, table.stride, &mut portable, &mut ranges);
                assert_eq!(bits(&table.values), bits(&portable), "N = {n}: features");
                let ((mut a1, mut b1), (mut a2, mut b2)) = (
                    (vec![0.0; n * n], vec![0.0; n]),
                    (vec![0.0; n * n], vec![0.0; n]),
                );
                normal_equations(&table, &t.target, n, &mut a1, &mut b1);
                normal_equations_portable(&table, &t.target, n, &mut a2, &mut b2);
                assert_eq!(bits(&a1), bits(&a2), "N = {n}: ΦᵀΦ");
                assert_eq!(bits(&b1), bits(&b2), "N = {n}: Φᵀf");
                let groups = n.div_ceil(GROUP);
                let (mut c, mut h) = (vec![0.0; groups * GROUP], vec![1.0; groups * GROUP]);
                c[..n].copy_from_slice(kernels.centres());
                h[..n].copy_from_slice(kernels.widths());
                let ranges = lwr_rows(&c[..n], &h[..n], &t.phase);
                let (mut s1, mut s2) = (vec![(0.0, 0.0); c.len()], vec![(0.0, 0.0); c.len()]);
                lwr_sums(&c, &h, &t.phase, &t.target, &ranges, &mut s1);
                lwr_sums_portable(&c, &h, &t.phase, &t.target, &ranges, &mut s2);
                let pairs = |s: &[(f64, f64)]| {
                    s.iter()
                        .flat_map(|p| [p.0.to_bits(), p.1.to_bits()])
                        .collect::<Vec<_>>()
                };
                assert_eq!(pairs(&s1), pairs(&s2), "N = {n}: LWR sums");
            }
        }
    }

    /// The least-squares fit point by point, as it was written before the blocks: each
    /// point's features from `Kernels::features_window`, the products on the band of the
    /// upper triangle they touch, mirrored, the same ridge and solve.
    fn band_least_squares(kernels: &Kernels, t: &ForcingTargets) -> Vec<f64> {
        let n = kernels.len();
        let mut ata = DMatrix::<f64>::zeros(n, n);
        let (mut atb, mut phi) = (vec![0.0; n], vec![0.0; n]);
        for (&x, &f) in t.phase.iter().zip(&t.target) {
            let (lo, hi) = kernels.features_window(x, &mut phi);
            let p = &phi[lo..hi];
            let m = ata.as_mut_slice();
            for (jj, &pj) in p.iter().enumerate() {
                let j = lo + jj;
                for (v, &pi) in m[j * n + lo..=j * n + j].iter_mut().zip(&p[..=jj]) {
                    *v += pj * pi;
                }
                atb[j] += f * pj;
            }
        }
        crate::dmp::fit::mirror_upper(&mut ata);
        let ridge = 1e-10 * ata.trace() / n as f64;
        let (mut factor, mut w) = (vec![0.0; cholesky::factor_len(n)], vec![0.0; n]);
        assert!(cholesky::solve(
            ata.as_slice(),
            ridge,
            &atb,
            &mut factor,
            &mut w
        ));
        w
    }

    /// LWR kernel by kernel over every point, as it was written before the groups.
    fn kernelwise_lwr(kernels: &Kernels, t: &ForcingTargets) -> Vec<f64> {
        let pairs = kernels.centres().iter().zip(kernels.widths());
        pairs
            .map(|(&c, &h)| {
                let (mut num, mut den) = (0.0, 0.0);
                for (&x, &f) in t.phase.iter().zip(&t.target) {
                    let e = h * (x - c) * (x - c);
                    if e <= LWR_WINDOW_EXPONENT {
                        let psi = exp_neg(e);
                        num += psi * x * f;
                        den += psi * x * x;
                    }
                }
                if den > 0.0 {
                    num / den
                } else {
                    0.0
                }
            })
            .collect()
    }

    #[test]
    fn the_batch_fits_are_bit_identical_to_the_point_by_point_ones() {
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for n in [3, 10, 25, 50] {
            let kernels = Kernels::paper(n, 2.0).unwrap();
            for (k, t) in targets().iter().enumerate() {
                let ls = least_squares(&kernels, t, None).unwrap();
                assert_eq!(
                    bits(&ls),
                    bits(&band_least_squares(&kernels, t)),
                    "N = {n}, cycle {k}: ls"
                );
                assert_eq!(
                    bits(&lwr(&kernels, t)),
                    bits(&kernelwise_lwr(&kernels, t)),
                    "N = {n}, cycle {k}: lwr"
                );
            }
        }
    }

    #[test]
    fn the_lwr_rows_hold_every_point_within_the_window() {
        let kernels = Kernels::paper(25, 2.0).unwrap();
        let t = &targets()[0];
        let ranges = lwr_rows(kernels.centres(), kernels.widths(), &t.phase);
        for (i, (&c, &h)) in kernels.centres().iter().zip(kernels.widths()).enumerate() {
            let rows = &ranges[i / GROUP];
            assert!(
                rows.len() < t.phase.len(),
                "kernel {i}: the window must leave rows out"
            );
            for (k, &x) in t.phase.iter().enumerate() {
                if h * (x - c) * (x - c) <= LWR_WINDOW_EXPONENT {
                    assert!(rows.contains(&k), "kernel {i}, row {k} outside {rows:?}");
                }
            }
        }
    }
}
