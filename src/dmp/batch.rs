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
#[derive(Debug, Clone)]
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

/// What least squares keeps of a grid between fits: ΦᵀΦ (both triangles) and its default
/// ridge, and the feature table for Φᵀf. All of it depends only on the kernels and the grid's
/// phases, not on the targets (the fit grid's phases are the same for every cycle).
#[derive(Debug, Clone)]
pub(super) struct LsGrid {
    n: usize,
    /// ΦᵀΦ, column-major N × N, both triangles.
    ata: DMatrix<f64>,
    /// 10⁻¹⁰ · tr(ΦᵀΦ)/N.
    default_ridge: f64,
    table: FeatureTable,
    /// Φᵀf and the Cholesky factor of a solve.
    atb: Vec<f64>,
    factor: Vec<f64>,
}

impl LsGrid {
    /// ΦᵀΦ and the features of `phases`.
    pub(super) fn new(kernels: &Kernels, phases: &[f64]) -> Self {
        let n = kernels.len();
        let table = FeatureTable::new(kernels, phases);
        let mut ata = DMatrix::<f64>::zeros(n, n);
        gram(&table, n, ata.as_mut_slice());
        super::fit::mirror_upper(&mut ata);
        let default_ridge = 1e-10 * ata.trace() / n as f64;
        Self {
            n,
            ata,
            default_ridge,
            table,
            atb: vec![0.0; n],
            factor: vec![0.0; cholesky::factor_len(n)],
        }
    }

    /// The weights for the targets `f` of the grid's points, with the ridge δ (`None`:
    /// 10⁻¹⁰ · tr(ΦᵀΦ)/N).
    pub(super) fn solve(&mut self, f: &[f64], ridge: Option<f64>) -> Result<Vec<f64>, DmpError> {
        rhs(&self.table, f, &mut self.atb);
        let ridge = ridge.unwrap_or(self.default_ridge);
        let mut w = vec![0.0; self.n];
        if !cholesky::solve(
            self.ata.as_slice(),
            ridge,
            &self.atb,
            &mut self.factor,
            &mut w,
        ) {
            return Err(DmpError::Singular("normal equations not positive definite"));
        }
        Ok(w)
    }
}

/// Least squares with the ridge δ (`None`: 10⁻¹⁰ · tr(ΦᵀΦ)/N), over the points of `t`.
pub(super) fn least_squares(
    kernels: &Kernels,
    t: &ForcingTargets,
    ridge: Option<f64>,
) -> Result<Vec<f64>, DmpError> {
    let rows = t.phase.len().min(t.target.len());
    LsGrid::new(kernels, &t.phase[..rows]).solve(&t.target[..rows], ridge)
}

/// The upper triangle of ΦᵀΦ (column-major N × N, 0 on entry) into `ata`.
fn gram(table: &FeatureTable, n: usize, ata: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, the only requirement of the AVX2 build.
        return unsafe { avx2::gram(table, n, ata) };
    }
    gram_portable(table, n, ata)
}

/// [`gram`] for any CPU: the same blocks, lane by lane.
fn gram_portable(table: &FeatureTable, n: usize, ata: &mut [f64]) {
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
    }
}

/// Φᵀf (N long) from the feature table: per group, four sums side by side, each in k order
/// over the group's rows.
fn rhs(table: &FeatureTable, f: &[f64], atb: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, the only requirement of the AVX2 build.
        return unsafe { avx2::rhs(table, f, atb) };
    }
    rhs_portable(table, f, atb)
}

/// [`rhs`] for any CPU.
fn rhs_portable(table: &FeatureTable, f: &[f64], atb: &mut [f64]) {
    let s = table.stride;
    for (g, &(first, end)) in table.groups.iter().enumerate() {
        let mut acc = [0.0; GROUP];
        for (k, &fk) in (first..end).zip(&f[first..end]) {
            let row = &table.values[k * s + g * GROUP..k * s + (g + 1) * GROUP];
            for (v, &p) in acc.iter_mut().zip(row) {
                *v += fk * p;
            }
        }
        store_rhs(&acc, g, atb);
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

/// What LWR keeps of a grid between fits: per group of [`GROUP`] kernels the products ψ x of
/// its rows (ψ = 0 outside a kernel's window) and per kernel the denominator Σ ψ x², all of
/// which depend only on the kernels and the grid's phases; the numerator Σ (ψ x) f is what a
/// fit adds, in the same order as before, so the same bits.
#[derive(Debug, Clone)]
pub(super) struct LwrGrid {
    n: usize,
    /// Per group, the rows it sums over (from [`lwr_rows`]).
    ranges: Vec<std::ops::Range<usize>>,
    /// The groups' rows of ψ x, one after the other (one value per kernel of the padded
    /// group).
    px: Vec<[f64; GROUP]>,
    /// Σ ψ x² per kernel (N long).
    den: Vec<f64>,
    /// The kernels without a point in their window: (kernel, ψ x at every point, with
    /// `f64::exp`), summed over every point after the window's (empty) sum.
    fallback: Vec<(usize, Vec<f64>)>,
}

impl LwrGrid {
    /// The products and denominators of `phases`.
    pub(super) fn new(kernels: &Kernels, x: &[f64]) -> Self {
        let n = kernels.len();
        let groups = n.div_ceil(GROUP);
        let (mut c, mut h) = (vec![0.0; groups * GROUP], vec![1.0; groups * GROUP]);
        c[..n].copy_from_slice(kernels.centres());
        h[..n].copy_from_slice(kernels.widths());
        let ranges = lwr_rows(&c[..n], &h[..n], x);
        let (px, mut den) = products(&c, &h, x, &ranges, lwr_products);
        den.truncate(n);
        let mut fallback = Vec::new();
        for (i, d) in den.iter_mut().enumerate() {
            if *d == 0.0 {
                let (c, h) = (c[i], h[i]);
                let q: Vec<f64> = x
                    .iter()
                    .map(|&x| (-h * (x - c) * (x - c)).exp() * x)
                    .collect();
                for (&q, &x) in q.iter().zip(x) {
                    *d += q * x;
                }
                fallback.push((i, q));
            }
        }
        Self {
            n,
            ranges,
            px,
            den,
            fallback,
        }
    }

    /// The weights for the targets `f` of the grid's points.
    pub(super) fn solve(&self, f: &[f64]) -> Vec<f64> {
        let groups = self.n.div_ceil(GROUP);
        let mut num = vec![0.0; groups * GROUP];
        lwr_numerators(&self.px, &self.ranges, f, &mut num);
        for (i, q) in &self.fallback {
            for (&q, &f) in q.iter().zip(f) {
                num[*i] += q * f;
            }
        }
        num.iter()
            .zip(&self.den)
            .map(|(&num, &den)| if den > 0.0 { num / den } else { 0.0 })
            .collect()
    }
}

/// Per-kernel locally weighted regression over the points of `t` (see the module doc); a
/// kernel without a point in its window gets the sums over every point (with `f64::exp`).
pub(super) fn lwr(kernels: &Kernels, t: &ForcingTargets) -> Vec<f64> {
    let rows = t.phase.len().min(t.target.len());
    LwrGrid::new(kernels, &t.phase[..rows]).solve(&t.target[..rows])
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

/// The signature of [`lwr_products`] and its portable twin.
type Products = fn(&[f64], &[f64], &[f64], &[std::ops::Range<usize>], Slots, &mut [f64]);

/// Rows of ψ x not yet written.
type Slots<'a> = &'a mut [std::mem::MaybeUninit<[f64; GROUP]>];

/// The products ψ x of every group's rows and the denominators, by `f` ([`lwr_products`]),
/// into a table that is not zeroed first (zeroing it was a sixth of a fit's instructions).
fn products(
    c: &[f64],
    h: &[f64],
    x: &[f64],
    ranges: &[std::ops::Range<usize>],
    f: Products,
) -> (Vec<[f64; GROUP]>, Vec<f64>) {
    let rows: usize = ranges.iter().map(|r| r.len()).sum();
    let mut px = Vec::with_capacity(rows);
    let mut den = vec![0.0; c.len()];
    f(
        c,
        h,
        x,
        ranges,
        &mut px.spare_capacity_mut()[..rows],
        &mut den,
    );
    // SAFETY: `f` writes every one of the `rows` slots (the groups' rows, one after the other).
    unsafe { px.set_len(rows) };
    (px, den)
}

/// The products ψ x of every group's rows into `px` (their total long), group after group, and
/// the denominators Σ ψ x² of every kernel of the padded `c` and `h` into `den` (that long).
fn lwr_products(
    c: &[f64],
    h: &[f64],
    x: &[f64],
    ranges: &[std::ops::Range<usize>],
    px: Slots,
    den: &mut [f64],
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, the only requirement of the AVX2 build.
        return unsafe { avx2::lwr_products(c, h, x, ranges, px, den) };
    }
    lwr_products_portable(c, h, x, ranges, px, den)
}

/// [`lwr_products`] for any CPU: four kernels lane by lane.
fn lwr_products_portable(
    c: &[f64],
    h: &[f64],
    x: &[f64],
    ranges: &[std::ops::Range<usize>],
    px: Slots,
    den: &mut [f64],
) {
    let groups = c
        .chunks(GROUP)
        .zip(h.chunks(GROUP))
        .zip(den.chunks_mut(GROUP));
    let mut px = px;
    for (((c, h), den), rows) in groups.zip(ranges) {
        let (group, rest) = std::mem::take(&mut px).split_at_mut(rows.len());
        let mut sums = [0.0; GROUP];
        for (&x, slot) in x[rows.clone()].iter().zip(group) {
            let mut row = [0.0; GROUP];
            for (l, (p, s)) in row.iter_mut().zip(&mut sums).enumerate() {
                let e = h[l] * (x - c[l]) * (x - c[l]);
                if e <= LWR_WINDOW_EXPONENT {
                    *p = exp_neg(e) * x;
                    *s += *p * x;
                }
            }
            slot.write(row);
        }
        den.copy_from_slice(&sums);
        px = rest;
    }
}

/// The numerators Σ (ψ x) f of every kernel (`num`, one per kernel of the padded groups),
/// each over its group's rows in k order.
fn lwr_numerators(
    px: &[[f64; GROUP]],
    ranges: &[std::ops::Range<usize>],
    f: &[f64],
    num: &mut [f64],
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, the only requirement of the AVX2 build.
        return unsafe { avx2::lwr_numerators(px, ranges, f, num) };
    }
    lwr_numerators_portable(px, ranges, f, num)
}

/// [`lwr_numerators`] for any CPU.
fn lwr_numerators_portable(
    px: &[[f64; GROUP]],
    ranges: &[std::ops::Range<usize>],
    f: &[f64],
    num: &mut [f64],
) {
    let mut px = px;
    for (rows, out) in ranges.iter().zip(num.chunks_mut(GROUP)) {
        let (group, rest) = px.split_at(rows.len());
        let mut acc = [0.0; GROUP];
        for (&f, p) in f[rows.clone()].iter().zip(group) {
            for (a, &p) in acc.iter_mut().zip(p) {
                *a += p * f;
            }
        }
        out.copy_from_slice(&acc);
        px = rest;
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
    pub(super) unsafe fn gram(table: &FeatureTable, n: usize, ata: &mut [f64]) {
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
        }
    }

    /// # Safety
    /// The CPU must support AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn rhs(table: &FeatureTable, f: &[f64], atb: &mut [f64]) {
        let (s, values) = (table.stride, table.values.as_ptr());
        for (g, &(first, end)) in table.groups.iter().enumerate() {
            let mut acc = _mm256_setzero_pd();
            for (k, &fk) in (first..end).zip(&f[first..end]) {
                // In bounds: row k < the table's rows, group g within its stride.
                let phi = _mm256_loadu_pd(values.add(k * s + g * GROUP));
                acc = _mm256_add_pd(acc, _mm256_mul_pd(_mm256_set1_pd(fk), phi));
            }
            let mut sums = [0.0; GROUP];
            _mm256_storeu_pd(sums.as_mut_ptr(), acc);
            store_rhs(&sums, g, atb);
        }
    }

    /// # Safety
    /// The CPU must support AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn lwr_numerators(
        px: &[[f64; GROUP]],
        ranges: &[std::ops::Range<usize>],
        f: &[f64],
        num: &mut [f64],
    ) {
        let mut px = px;
        for (rows, out) in ranges.iter().zip(num.chunks_exact_mut(GROUP)) {
            let (group, rest) = px.split_at(rows.len());
            let mut acc = _mm256_setzero_pd();
            for (&f, p) in f[rows.clone()].iter().zip(group) {
                acc = _mm256_add_pd(
                    acc,
                    _mm256_mul_pd(_mm256_loadu_pd(p.as_ptr()), _mm256_set1_pd(f)),
                );
            }
            _mm256_storeu_pd(out.as_mut_ptr(), acc);
            px = rest;
        }
    }

    /// # Safety
    /// The CPU must support AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn lwr_products(
        c: &[f64],
        h: &[f64],
        x: &[f64],
        ranges: &[std::ops::Range<usize>],
        px: super::Slots,
        den: &mut [f64],
    ) {
        let window = _mm256_set1_pd(LWR_WINDOW_EXPONENT);
        let groups = c.chunks_exact(GROUP).zip(h.chunks_exact(GROUP));
        let mut px = px;
        for (g, ((c, h), rows)) in groups.zip(ranges).enumerate() {
            let (group, rest) = std::mem::take(&mut px).split_at_mut(rows.len());
            let (c, h) = (_mm256_loadu_pd(c.as_ptr()), _mm256_loadu_pd(h.as_ptr()));
            let mut sum = _mm256_setzero_pd();
            for (&x, slot) in x[rows.clone()].iter().zip(group) {
                let xv = _mm256_set1_pd(x);
                let d = _mm256_sub_pd(xv, c);
                let e = _mm256_mul_pd(_mm256_mul_pd(h, d), d);
                let psi = exp_neg(_mm256_min_pd(e, window));
                let psi = _mm256_and_pd(psi, _mm256_cmp_pd::<_CMP_LE_OQ>(e, window));
                let p = _mm256_mul_pd(psi, xv);
                sum = _mm256_add_pd(sum, _mm256_mul_pd(p, xv));
                // A slot holds four f64: the store initialises all of it.
                _mm256_storeu_pd(slot.as_mut_ptr().cast::<f64>(), p);
            }
            _mm256_storeu_pd(den[g * GROUP..(g + 1) * GROUP].as_mut_ptr(), sum);
            px = rest;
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
                gram(&table, n, &mut a1);
                gram_portable(&table, n, &mut a2);
                rhs(&table, &t.target, &mut b1);
                rhs_portable(&table, &t.target, &mut b2);
                assert_eq!(bits(&a1), bits(&a2), "N = {n}: ΦᵀΦ");
                assert_eq!(bits(&b1), bits(&b2), "N = {n}: Φᵀf");
                let groups = n.div_ceil(GROUP);
                let (mut c, mut h) = (vec![0.0; groups * GROUP], vec![1.0; groups * GROUP]);
                c[..n].copy_from_slice(kernels.centres());
                h[..n].copy_from_slice(kernels.widths());
                let ranges = lwr_rows(&c[..n], &h[..n], &t.phase);
                let (p1, d1) = products(&c, &h, &t.phase, &ranges, lwr_products);
                let (p2, d2) = products(&c, &h, &t.phase, &ranges, lwr_products_portable);
                let flat = |p: &[[f64; GROUP]]| bits(p.as_flattened());
                assert_eq!(flat(&p1), flat(&p2), "N = {n}: LWR's ψ x");
                assert_eq!(bits(&d1), bits(&d2), "N = {n}: LWR's Σ ψ x²");
                let (mut n1, mut n2) = (vec![0.0; c.len()], vec![0.0; c.len()]);
                lwr_numerators(&p1, &ranges, &t.target, &mut n1);
                lwr_numerators_portable(&p1, &ranges, &t.target, &mut n2);
                assert_eq!(bits(&n1), bits(&n2), "N = {n}: LWR's Σ ψ x f");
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
