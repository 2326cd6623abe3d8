//! Gaussian basis functions Ψ_i(x) = exp(−h_i (x − c_i)²) of the forcing term, eqs (3)–(4),
//! and the forcing term itself.
//!
//! # Centres
//! The N centres are spaced evenly in *time* over one cycle and mapped to phase through the
//! canonical system's solution x(t) = exp(−α_x t/τ): c_i = exp(−α_x s_i), s_i = (i−1)/(N−1),
//! i = 1…N (a single kernel sits at s = ½). Evenly spaced phase centres would crowd the kernels
//! into the start of the cycle, because x decays exponentially.
//!
//! # Widths, and the paper's σ_i = 0.0386
//! Table II gives one number, "variance of Gaussians σ_i = 0.0386", without saying in which
//! variable. We read it as the standard deviation of each kernel in *normalised time*
//! s = t/τ ∈ [0, 1]: it is one kernel spacing for N = 25 (1/(N−1) = 0.0417; 1/(N+1) = 0.0385),
//! so neighbouring kernels cross at 0.56 of their peak, the usual overlap. Mapping it to phase by
//! the local slope |dx/ds| = α_x x gives σ_x,i = α_x c_i σ and
//!
//! h_i = 1 / (2 (α_x c_i σ)²),
//!
//! from h ≈ 84 at the first kernel to h ≈ 4600 at the last for the Table II constants. Two other
//! readings were tried and rejected: σ as a standard deviation in phase (h = 1/(2σ²) = 336 for
//! every kernel) makes the first kernels 21 ms wide and the last 160 ms wide in time for a 1.1 s
//! cycle, wasting resolution where gait curves bend most; σ as a variance in phase (h = 13) gives
//! kernels so wide that locally weighted regression cannot fit a gait cycle at all. For other N
//! we keep the same overlap by scaling σ with the spacing: σ = 0.0386 · 24/(N−1)
//! ([`Kernels::paper`]); an explicit σ can be given with [`Kernels::evenly_in_time`].
//!
//! # Skipping negligible kernels in the forcing term
//! [`Kernels::forcing`] evaluates only the kernels whose exponent e_i = h_i (x − c_i)² is within
//! `SKIP_EXPONENT` = 30 of the smallest, e_min. A skipped kernel's activation is then below
//! e^−30 ≈ 9.4·10⁻¹⁴ of the largest one's, so even N = 200 skipped kernels change ΣΨ and ΣwΨ
//! by less than 2·10⁻¹¹ relative to that largest term (times max |w_i| for ΣwΨ). That is far
//! below anything the primitive drives: the knee reference is about 1 rad and the reproduction
//! error of the fit 1.6·10⁻⁴ rad (docs/performance.md). Its slope
//! term 2h_i |x − c_i| Ψ_i = 2√(h_i e_i) Ψ_i is negligible for the same reason: √e·e^−e falls
//! for e > ½, so with e_i ≥ 30 it is below 2√(30 h_i)·e^−30 ≈ 1.0·10⁻¹² √h_i of the largest
//! activation, about 10⁻¹² of the steepest slope √(2h_i/e) a kernel of that width and peak has
//! (this is for e_min ≲ 1, a phase among the centres; far outside them the slopes of all
//! kernels grow alike, as √e_min).
//! For the paper's N = 25 (neighbours at e ≈ 0.58 k² for k kernels apart) about 7 kernels each
//! side of the nearest are kept, so the ends of the cycle evaluate 8 kernels instead of 25.
//! (Until the `dmp-speed` branch the bound was e^−40, 8 kernels each side; e^−30 keeps 16
//! kernels, one group of four fewer, at N = 25.)
//!
//! # Finding the kept kernels without computing every exponent
//! e_min needs all N exponents, so [`Kernels::forcing`] first looks the phase up in precomputed
//! *windows*: kernel i's window is where e_i ≤ `WINDOW_EXPONENT` = 32, i.e.
//! |x − c_i| ≤ √(32/h_i); the 2N window ends, sorted, cut the phase axis into intervals, and
//! each interval stores the index range of the kernels whose window covers it (a uniform grid
//! over the window ends finds the interval in one step and a short walk, not a binary search).
//! Only that range is evaluated, keeping the kernels with e_i ≤ 32. When
//! their activations sum to s ≥ e^−2 (every phase among the centres, where e_min ≲ 1), each
//! skipped kernel has Ψ_j < e^−32 ≤ e^−30 s, the same bound as above, now relative to the sum
//! (s ≥ the largest activation, and the error of the normalised mixture ΣwΨ/ΣΨ is
//! Σ_skipped Ψ_j |w_j − φ| / s, so this is the quantity that matters): f changes by at most
//! x · N e^−30 · 2 max|w_i| and the slope term by 2√(32 h_j) e^−30 of s. Where e_min ≤ 2 the
//! kept set is that of the rule relative to e_min plus the kernels with e_min + 30 < e_i ≤ 32,
//! so it only adds terms. Otherwise (a phase far from every centre: s < e^−2) the rule relative
//! to e_min is used, computing every exponent.
//!
//! # Evaluating the kept kernels
//! The index range is widened with its neighbours to a multiple of four kernels (those beyond
//! the window exponent add exactly 0; the widened range of every interval is stored beside its
//! span, so a step does no arithmetic on it), and the kernels go through four at a time with one
//! partial sum per lane. The activations come from an inlined e^−e (a 64-entry table of
//! 2^−j/64 and a degree-5 polynomial, as glibc's `exp`; within 4 ulp of `f64::exp`, tested)
//! instead of a call into libm. On a CPU with AVX2 the same operations run four lanes to a
//! register (selected at run time, bit-identical to the SSE2 code, tested); that is the one
//! `unsafe` of this module, measured in docs/performance.md. All of this changes the
//! result only by rounding. The unit test
//! `windowed_forcing_is_within_the_documented_bound_of_the_full_sum` checks the bound above
//! against the exact full sum (every kernel, `f64::exp`) for N = 10, 25, 50, 200 and an unsorted
//! set. `Kernels::features_truncated` (the online fit's features) keeps the same kernels.

use super::DmpError;

/// Kernel standard deviation in normalised time at N = 25 (Table II).
pub const PAPER_SIGMA: f64 = 0.0386;

/// Below this activation sum the kernels are re-evaluated with a shifted exponent, so that a
/// phase far from every centre still gives the weight of the nearest kernel and not 0/0.
const TINY_SUM: f64 = 1e-200;

/// A kernel whose exponent exceeds the smallest by more than this is skipped by
/// [`Kernels::forcing`]: its activation relative to the nearest kernel's is below e^−30 ≈ 9e-14
/// (see the module doc for the bound on the sums and slopes).
const SKIP_EXPONENT: f64 = 30.0;

/// Each kernel's phase window is where its exponent h_i (x − c_i)² is at most this. Where the
/// kept activations sum to at least [`MIN_WINDOW_SUM`] = e^−(`WINDOW_EXPONENT` − `SKIP_EXPONENT`),
/// every kernel outside its window is below e^−`SKIP_EXPONENT` of that sum.
const WINDOW_EXPONENT: f64 = SKIP_EXPONENT + 2.0;

/// e^−2: the smallest activation sum for which the windows alone decide the kept kernels.
const MIN_WINDOW_SUM: f64 = 0.135_335_283_236_612_7;

/// The paper's σ for N kernels: 0.0386 at N = 25, scaled with the spacing 1/(N−1) otherwise.
pub fn paper_sigma(n: usize) -> f64 {
    PAPER_SIGMA * 24.0 / n.saturating_sub(1).max(1) as f64
}

/// The centres c_i and widths h_i of N Gaussian kernels in phase.
#[derive(Debug, Clone)]
pub struct Kernels {
    centres: Vec<f64>,
    widths: Vec<f64>,
    /// Derived from the centres and widths: which kernels can be kept at a phase.
    windows: Windows,
}

/// The phase windows |x − c_i| ≤ √(`WINDOW_EXPONENT`/h_i) of all kernels, as a partition of
/// the phase axis: `spans[k]` is the smallest index range holding every kernel whose window
/// covers the phase interval (`breaks[k−1]`, `breaks[k]`) (with `breaks[−1]` = −∞ and
/// `breaks[len]` = +∞).
#[derive(Debug, Clone, PartialEq)]
struct Windows {
    breaks: Vec<f64>,
    spans: Vec<(usize, usize)>,
    /// `spans[k]` widened with its neighbouring kernels to a multiple of [`LANES`] (those
    /// beyond the window exponent add exactly 0), so that [`Kernels::forcing`] needs no
    /// padding and no arithmetic on the span at each step; a set of fewer kernels is taken
    /// whole.
    groups: Vec<(usize, usize)>,
    /// A uniform grid over the breaks, so that [`Windows::span`] need not search them: grid
    /// cell k starts at `origin` + k/`cells_per_unit`, and `below[k]` counts the breaks below
    /// the start of cell k − 1 (one cell back, so that the rounding of x to its cell cannot
    /// overcount).
    origin: f64,
    cells_per_unit: f64,
    below: Vec<usize>,
}

/// Grid cells per break in [`Windows`]: enough that a cell holds about one break.
const CELLS_PER_BREAK: usize = 4;

impl Windows {
    fn new(centres: &[f64], widths: &[f64]) -> Self {
        let window = |i: usize| {
            let r = (WINDOW_EXPONENT / widths[i]).sqrt();
            (centres[i] - r, centres[i] + r)
        };
        let mut breaks: Vec<f64> = (0..centres.len())
            .flat_map(|i| {
                let (lo, hi) = window(i);
                [lo, hi]
            })
            .collect();
        breaks.sort_by(f64::total_cmp);
        breaks.dedup();
        let spans = (0..=breaks.len())
            .map(|k| {
                if k == 0 || k == breaks.len() {
                    return (0, 0);
                }
                let (from, to) = (breaks[k - 1], breaks[k]);
                let mut covering = (0..centres.len()).filter(|&i| {
                    let (lo, hi) = window(i);
                    lo <= from && to <= hi
                });
                match covering.next() {
                    None => (0, 0),
                    Some(first) => (first, covering.next_back().unwrap_or(first) + 1),
                }
            })
            .collect::<Vec<_>>();
        let n = centres.len();
        let groups = spans
            .iter()
            .map(|&(lo, hi)| {
                let len = (hi - lo).div_ceil(LANES) * LANES;
                if len <= n {
                    let lo = lo.min(n - len);
                    (lo, lo + len)
                } else {
                    (0, n)
                }
            })
            .collect();
        let (origin, last) = (breaks[0], breaks[breaks.len() - 1]);
        let cells = CELLS_PER_BREAK * breaks.len();
        let mut cells_per_unit = cells as f64 / (last - origin);
        if !cells_per_unit.is_finite() {
            // One break, or a range too wide for f64: a single cell, searched from the start.
            cells_per_unit = 0.0;
        }
        let below = (0..cells)
            .map(|k| {
                let start = origin + k.saturating_sub(1) as f64 / cells_per_unit;
                if k == 0 {
                    0
                } else {
                    breaks.partition_point(|&b| b < start)
                }
            })
            .collect();
        Self {
            breaks,
            spans,
            groups,
            origin,
            cells_per_unit,
            below,
        }
    }

    /// The index range of the kernels that can have h_i (x − c_i)² ≤ `WINDOW_EXPONENT`.
    fn span(&self, x: f64) -> (usize, usize) {
        self.spans[self.breaks_below(x)]
    }

    /// [`Windows::span`] widened to whole groups of [`LANES`] kernels (`groups`).
    #[inline(always)]
    fn groups(&self, x: f64) -> (usize, usize) {
        self.groups[self.breaks_below(x)]
    }

    /// The number of breaks below x (0 for a NaN), from the grid and a short walk.
    #[inline(always)]
    fn breaks_below(&self, x: f64) -> usize {
        // `as` saturates: a phase below the origin (or NaN) is cell 0.
        let cell = (((x - self.origin) * self.cells_per_unit) as usize).min(self.below.len() - 1);
        let mut k = self.below[cell];
        while self.breaks.get(k).is_some_and(|&b| b < x) {
            k += 1;
        }
        k
    }
}

/// Equal centres and widths: the windows are derived from them (a heel strike's refit checks
/// that the primitive it writes has the fit's kernels; comparing the derived tables as well
/// was some 350 more comparisons a joint in that tick).
impl PartialEq for Kernels {
    fn eq(&self, other: &Self) -> bool {
        self.centres == other.centres && self.widths == other.widths
    }
}

impl Kernels {
    /// N kernels evenly spaced in time with the paper's overlap (see the module doc).
    pub fn paper(n: usize, alpha_x: f64) -> Result<Self, DmpError> {
        Self::evenly_in_time(n, alpha_x, paper_sigma(n))
    }

    /// N kernels evenly spaced in time, each of standard deviation `sigma` in normalised time.
    pub fn evenly_in_time(n: usize, alpha_x: f64, sigma: f64) -> Result<Self, DmpError> {
        if n == 0 {
            return Err(DmpError::NoKernels);
        }
        if !(sigma > 0.0 && sigma.is_finite()) {
            return Err(DmpError::Invalid("kernel sigma", sigma));
        }
        if !(alpha_x > 0.0 && alpha_x.is_finite()) {
            return Err(DmpError::Invalid("alpha_x", alpha_x));
        }
        let s = |i: usize| {
            if n == 1 {
                0.5
            } else {
                i as f64 / (n - 1) as f64
            }
        };
        let centres: Vec<f64> = (0..n).map(|i| (-alpha_x * s(i)).exp()).collect();
        let widths = centres
            .iter()
            .map(|&c| 1.0 / (2.0 * (alpha_x * c * sigma).powi(2)))
            .collect();
        Ok(Self::with_windows(centres, widths))
    }

    /// Kernels from stored centres and widths (as read from an artifact), validated.
    pub fn from_parts(centres: Vec<f64>, widths: Vec<f64>) -> Result<Self, DmpError> {
        if centres.is_empty() {
            return Err(DmpError::NoKernels);
        }
        if centres.len() != widths.len() {
            return Err(DmpError::Lengths(
                "kernel widths",
                centres.len(),
                widths.len(),
            ));
        }
        if let Some(&c) = centres.iter().find(|c| !c.is_finite()) {
            return Err(DmpError::Invalid("kernel centre", c));
        }
        if let Some(&h) = widths.iter().find(|h| !(**h > 0.0 && h.is_finite())) {
            return Err(DmpError::Invalid("kernel width", h));
        }
        Ok(Self::with_windows(centres, widths))
    }

    fn with_windows(centres: Vec<f64>, widths: Vec<f64>) -> Self {
        let windows = Windows::new(&centres, &widths);
        Self {
            centres,
            widths,
            windows,
        }
    }

    /// Number of kernels N.
    pub fn len(&self) -> usize {
        self.centres.len()
    }

    /// Always false: a kernel set has at least one kernel.
    pub fn is_empty(&self) -> bool {
        self.centres.is_empty()
    }

    /// Centres c_i in phase.
    pub fn centres(&self) -> &[f64] {
        &self.centres
    }

    /// Widths h_i (inverse squared length, eq 4).
    pub fn widths(&self) -> &[f64] {
        &self.widths
    }

    /// The normalised features φ_i(x) = Ψ_i(x) x / Σ_j Ψ_j(x), so that f(x) = Σ_i w_i φ_i(x).
    pub fn features(&self, x: f64, out: &mut [f64]) {
        let shift = self.exponent_shift(x);
        let mut sum = 0.0;
        for ((o, &c), &h) in out.iter_mut().zip(&self.centres).zip(&self.widths) {
            *o = (shift - h * (x - c) * (x - c)).exp();
            sum += *o;
        }
        let scale = x / sum;
        out.iter_mut().for_each(|o| *o *= scale);
    }

    /// [`Kernels::features`] with the kernels that [`Kernels::forcing`] skips (see the module
    /// doc) set to exactly 0 and left out of the normalisation, so that a caller can skip them
    /// too (the online fit's rank-one updates).
    pub(super) fn features_truncated(&self, x: f64, out: &mut [f64]) {
        let (lo, hi) = self.windows.span(x);
        out.fill(0.0);
        let mut sum = 0.0;
        for i in lo..hi.min(out.len()) {
            let e = self.widths[i] * (x - self.centres[i]) * (x - self.centres[i]);
            if e <= WINDOW_EXPONENT {
                out[i] = (-e).exp();
                sum += out[i];
            }
        }
        if sum >= MIN_WINDOW_SUM {
            let scale = x / sum;
            out.iter_mut().for_each(|o| *o *= scale);
        } else {
            self.features_scanned(x, out);
        }
    }

    /// [`Kernels::features_truncated`] for a batch fit: the activations from the inlined
    /// exponential (within a few ulp of `f64::exp`) instead of libm's, written only within the
    /// returned index range, outside which every feature is 0. Features of kernels inside the
    /// range but beyond the window exponent are written as 0.
    pub(super) fn features_window(&self, x: f64, out: &mut [f64]) -> (usize, usize) {
        let (lo, hi) = self.windows.span(x);
        let hi = hi.min(out.len());
        let mut sum = 0.0;
        let kernels = self.centres[lo..hi].iter().zip(&self.widths[lo..hi]);
        for (o, (&c, &h)) in out[lo..hi].iter_mut().zip(kernels) {
            let d = x - c;
            let e = h * d * d;
            *o = if e <= WINDOW_EXPONENT {
                exp_neg(e)
            } else {
                0.0
            };
            sum += *o;
        }
        if sum >= MIN_WINDOW_SUM && lo < hi {
            let scale = x / sum;
            out[lo..hi].iter_mut().for_each(|o| *o *= scale);
            (lo, hi)
        } else {
            self.features_scanned(x, out);
            (0, out.len())
        }
    }

    /// [`Kernels::features_window`] at every phase of `phases`, appended to `table` row by row
    /// (`stride` ≥ N rounded up to a multiple of 4 values a row, every feature outside the
    /// row's range 0), each row's range appended to `ranges`. On x86-64 with AVX2 in
    /// intrinsics (`avx2::feature_rows`, the same bits, tested).
    pub(super) fn feature_rows(
        &self,
        phases: &[f64],
        stride: usize,
        table: &mut Vec<f64>,
        ranges: &mut Vec<(usize, usize)>,
    ) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, the only requirement of the AVX2 build.
            return unsafe { avx2::feature_rows(self, phases, stride, table, ranges) };
        }
        self.feature_rows_portable(phases, stride, table, ranges);
    }

    /// [`Kernels::feature_rows`] for any CPU.
    pub(super) fn feature_rows_portable(
        &self,
        phases: &[f64],
        stride: usize,
        table: &mut Vec<f64>,
        ranges: &mut Vec<(usize, usize)>,
    ) {
        let n = self.len();
        let mut row = vec![0.0; stride.max(n)];
        for &x in phases {
            row.fill(0.0);
            ranges.push(self.features_window(x, &mut row[..n]));
            table.extend_from_slice(&row[..stride]);
        }
    }

    /// [`Kernels::features_truncated`] far from every centre: the skipping rule relative to the
    /// nearest kernel (every exponent computed).
    fn features_scanned(&self, x: f64, out: &mut [f64]) {
        let nearest = self.exponent_shift(x);
        let cutoff = nearest + SKIP_EXPONENT;
        let mut activations = |shift: f64| {
            let mut sum = 0.0;
            for ((o, &c), &h) in out.iter_mut().zip(&self.centres).zip(&self.widths) {
                let e = h * (x - c) * (x - c);
                *o = if e > cutoff { 0.0 } else { (shift - e).exp() };
                sum += *o;
            }
            sum
        };
        // As in `forcing_scanned`: unshifted exponents unless their sum is tiny.
        let mut sum = activations(0.0);
        if sum < TINY_SUM {
            sum = activations(nearest);
        }
        let scale = x / sum;
        out.iter_mut().for_each(|o| *o *= scale);
    }

    /// The forcing term f(x), eq (3), and its derivative df/dx, for weights `w`.
    pub fn forcing(&self, w: &[f64], x: f64) -> (f64, f64) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, the only requirement of `avx2::forcing`.
            return unsafe { avx2::forcing(self, w, x) };
        }
        self.forcing_baseline(w, x)
    }

    /// [`Kernels::forcing`] without AVX2: NEON on AArch64, the portable code elsewhere. Out of
    /// line, so that the AVX2 path of `forcing` is a jump and saves no registers for this one.
    #[inline(never)]
    fn forcing_baseline(&self, w: &[f64], x: f64) -> (f64, f64) {
        #[cfg(ccp_neon)]
        {
            // SAFETY: every AArch64 CPU has NEON, the only requirement of `neon::window_sums`.
            self.forcing_with(w, x, |c, h, w, x| unsafe { neon::window_sums(c, h, w, x) })
        }
        #[cfg(not(ccp_neon))]
        {
            self.forcing_with(w, x, window_sums_portable)
        }
    }

    /// [`Kernels::forcing`] with `sums` for [`window_sums_portable`] (or its AVX2 twin): inlined
    /// into each, so that the AVX2 build of the whole step is one function.
    #[inline(always)]
    pub(super) fn forcing_with(
        &self,
        w: &[f64],
        x: f64,
        sums: impl Fn(&[f64], &[f64], &[f64], f64) -> (f64, f64, f64, f64),
    ) -> (f64, f64) {
        // The window's kernels, widened to whole groups of LANES (`Windows::groups`).
        let (lo, hi) = self.windows.groups(x);
        let range = lo..hi;
        if let (Some(c), Some(h), Some(w)) = (
            self.centres.get(range.clone()),
            self.widths.get(range.clone()),
            w.get(range),
        ) {
            let (a, s, da, ds) = sums(c, h, w, x);
            if s >= MIN_WINDOW_SUM {
                let inv = 1.0 / s;
                let phi = a * inv;
                let dphi = (da - phi * ds) * inv;
                return (x * phi, phi + x * dphi);
            }
        }
        self.forcing_scanned(w, x)
    }

    /// [`Kernels::forcing`] far from every centre (or for too few weights): every exponent is
    /// computed and the kernels are kept relative to the nearest one.
    fn forcing_scanned(&self, w: &[f64], x: f64) -> (f64, f64) {
        let nearest = self.exponent_shift(x);
        let (mut a, mut s, mut da, mut ds) = self.sums(w, x, 0.0, nearest + SKIP_EXPONENT);
        if s < TINY_SUM {
            (a, s, da, ds) = self.sums(w, x, nearest, nearest + SKIP_EXPONENT);
        }
        let phi = a / s;
        let dphi = (da * s - a * ds) / (s * s);
        (x * phi, phi + x * dphi)
    }

    /// Σ wΨ, ΣΨ and their derivatives in x over the kernels whose exponent h (x − c)² is at
    /// most `cutoff`, with every exponent raised by `shift`.
    fn sums(&self, w: &[f64], x: f64, shift: f64, cutoff: f64) -> (f64, f64, f64, f64) {
        let (mut a, mut s, mut da, mut ds) = (0.0, 0.0, 0.0, 0.0);
        for ((&c, &h), &wi) in self.centres.iter().zip(&self.widths).zip(w) {
            let d = x - c;
            let e = h * d * d;
            if e > cutoff {
                continue;
            }
            let psi = (shift - e).exp();
            let dpsi = -2.0 * h * d * psi;
            a += wi * psi;
            s += psi;
            da += wi * dpsi;
            ds += dpsi;
        }
        (a, s, da, ds)
    }

    /// The smallest exponent h_i (x − c_i)²: subtracting it makes the largest activation 1.
    fn exponent_shift(&self, x: f64) -> f64 {
        self.centres
            .iter()
            .zip(&self.widths)
            .map(|(&c, &h)| h * (x - c) * (x - c))
            .fold(f64::INFINITY, f64::min)
    }
}

/// Kernels evaluated side by side in [`window_sums_portable`] (two SSE2 registers of f64, one
/// AVX2 register).
const LANES: usize = 4;

/// The AVX2 build of [`Kernels::forcing`], with [`window_sums_portable`] written out in AVX2
/// intrinsics: the same operations in the same order, four kernels to a register, so the same
/// bits (tested), and no FMA, which would round differently. Selected at run time because the
/// baseline x86-64 target has only SSE2, whose two lanes and two-operand instructions make the
/// step almost twice as slow (docs/performance.md); the compiler does not vectorise the
/// portable code for AVX2 by itself (it splits the exponential into scalar lanes around the
/// table lookup).
#[cfg(target_arch = "x86_64")]
pub(super) mod avx2 {
    use super::{totals, Kernels, EXP2_NEG, LANES, MIN_WINDOW_SUM, TABLE_BITS, WINDOW_EXPONENT};
    use std::arch::x86_64::*;

    /// [`Kernels::forcing`] compiled for AVX2, with [`window_sums`] inlined.
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn forcing(k: &Kernels, w: &[f64], x: f64) -> (f64, f64) {
        // SAFETY: the caller guarantees AVX2, and this function is compiled with it.
        k.forcing_with(w, x, |c, h, w, x| unsafe { window_sums(c, h, w, x) })
    }

    /// [`super::window_sums_portable`] in AVX2 intrinsics. Not itself marked for AVX2 (an
    /// `inline(always)` function cannot be), it is inlined into [`forcing`] and into the
    /// integrator's AVX2 step (`Integrator::advance_avx2`), which are. The closure that calls
    /// it must be written inside such a function: a closure inherits the target features of
    /// the function it is written in, and without them the intrinsics are not inlined.
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[inline(always)]
    pub(in crate::dmp) unsafe fn window_sums(
        centres: &[f64],
        widths: &[f64],
        w: &[f64],
        x: f64,
    ) -> (f64, f64, f64, f64) {
        let n = centres.len().min(widths.len()).min(w.len()) / LANES * LANES;
        let (xv, window) = (_mm256_set1_pd(x), _mm256_set1_pd(WINDOW_EXPONENT));
        let mut acc = [_mm256_setzero_pd(); 4];
        for i in (0..n).step_by(LANES) {
            // In bounds: i + LANES ≤ n ≤ the length of each slice.
            let c = _mm256_loadu_pd(centres.as_ptr().add(i));
            let h = _mm256_loadu_pd(widths.as_ptr().add(i));
            let wi = _mm256_loadu_pd(w.as_ptr().add(i));
            let d = _mm256_sub_pd(xv, c);
            let hd = _mm256_mul_pd(h, d);
            let e = _mm256_mul_pd(hd, d);
            // min_pd returns its second operand for a NaN, as f64::min does.
            let psi = exp_neg(_mm256_min_pd(e, window));
            let psi = _mm256_and_pd(psi, _mm256_cmp_pd::<_CMP_LE_OQ>(e, window));
            let half_slope = _mm256_mul_pd(hd, psi);
            acc[0] = _mm256_add_pd(acc[0], _mm256_mul_pd(wi, psi));
            acc[1] = _mm256_add_pd(acc[1], psi);
            acc[2] = _mm256_add_pd(acc[2], _mm256_mul_pd(wi, half_slope));
            acc[3] = _mm256_add_pd(acc[3], half_slope);
        }
        let mut lanes = [[0.0; LANES]; 4];
        for (out, v) in lanes.iter_mut().zip(acc) {
            _mm256_storeu_pd(out.as_mut_ptr(), v);
        }
        totals(lanes, centres, widths, w, x)
    }

    /// [`Kernels::feature_rows`] in AVX2 intrinsics: per row, the exponents and activations
    /// of the window's kernels four at a time (the lanes outside the window or beyond the
    /// window exponent set to 0), their sum in kernel order, the scaling four at a time: the
    /// operations of [`Kernels::features_window`], so the same bits.
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn feature_rows(
        k: &Kernels,
        phases: &[f64],
        stride: usize,
        table: &mut Vec<f64>,
        ranges: &mut Vec<(usize, usize)>,
    ) {
        let n = k.len();
        let groups = n.div_ceil(LANES);
        assert!(
            stride >= groups * LANES && stride.is_multiple_of(LANES),
            "a row holds whole groups"
        );
        let (mut c, mut h) = (vec![0.0; groups * LANES], vec![1.0; groups * LANES]);
        c[..n].copy_from_slice(&k.centres);
        h[..n].copy_from_slice(&k.widths);
        let window = _mm256_set1_pd(WINDOW_EXPONENT);
        let lane = _mm256_set_epi64x(3, 2, 1, 0);
        let start = table.len();
        table.reserve(phases.len() * stride);
        for (r, &x) in phases.iter().enumerate() {
            // SAFETY: the reserved capacity holds every row; the row is written whole (zeros)
            // before any part of it is read or referenced, so the slice below is initialised.
            let p = table.as_mut_ptr().add(start + r * stride);
            for g in 0..stride / LANES {
                _mm256_storeu_pd(p.add(g * LANES), _mm256_setzero_pd());
            }
            let row = std::slice::from_raw_parts_mut(p, stride);
            let (lo, hi) = k.windows.span(x);
            let hi = hi.min(n);
            if lo < hi {
                let xv = _mm256_set1_pd(x);
                let (after, before) = (
                    _mm256_set1_epi64x(lo as i64 - 1),
                    _mm256_set1_epi64x(hi as i64),
                );
                for g in lo / LANES..hi.div_ceil(LANES) {
                    // In bounds: g < groups, and c, h and the row hold groups · LANES values.
                    let at = g * LANES;
                    let d = _mm256_sub_pd(xv, _mm256_loadu_pd(c.as_ptr().add(at)));
                    let e = _mm256_mul_pd(_mm256_mul_pd(_mm256_loadu_pd(h.as_ptr().add(at)), d), d);
                    let psi = exp_neg(_mm256_min_pd(e, window));
                    let i = _mm256_add_epi64(lane, _mm256_set1_epi64x(at as i64));
                    let inside = _mm256_and_si256(
                        _mm256_cmpgt_epi64(i, after),
                        _mm256_cmpgt_epi64(before, i),
                    );
                    let keep = _mm256_and_pd(
                        _mm256_cmp_pd::<_CMP_LE_OQ>(e, window),
                        _mm256_castsi256_pd(inside),
                    );
                    _mm256_storeu_pd(row.as_mut_ptr().add(at), _mm256_and_pd(psi, keep));
                }
                let mut sum = 0.0;
                for &v in &row[lo..hi] {
                    sum += v;
                }
                if sum >= MIN_WINDOW_SUM {
                    let scale = _mm256_set1_pd(x / sum);
                    for g in lo / LANES..hi.div_ceil(LANES) {
                        let p = row.as_mut_ptr().add(g * LANES);
                        _mm256_storeu_pd(p, _mm256_mul_pd(_mm256_loadu_pd(p), scale));
                    }
                    ranges.push((lo, hi));
                    continue;
                }
            }
            k.features_scanned(x, &mut row[..n]);
            ranges.push((0, n));
        }
        // SAFETY: every row up to this length was written above.
        table.set_len(start + phases.len() * stride);
    }

    /// [`super::exp_neg`] on four lanes (inlined into [`forcing`] like [`window_sums`]).
    #[inline(always)]
    pub(in crate::dmp) unsafe fn exp_neg(e: __m256d) -> __m256d {
        use super::exp_consts::*;
        let splat = _mm256_set1_pd;
        let t = _mm256_add_pd(_mm256_mul_pd(e, splat(SCALE)), splat(ROUND));
        let n = _mm256_sub_pd(t, splat(ROUND));
        let r = _mm256_add_pd(
            _mm256_sub_pd(_mm256_mul_pd(n, splat(STEP_HI)), e),
            _mm256_mul_pd(n, splat(STEP_LO)),
        );
        let r2 = _mm256_mul_pd(r, r);
        let low = _mm256_add_pd(splat(0.5), _mm256_mul_pd(r, splat(1.0 / 6.0)));
        let high = _mm256_add_pd(splat(1.0 / 24.0), _mm256_mul_pd(r, splat(1.0 / 120.0)));
        let q = _mm256_add_pd(
            _mm256_add_pd(r, _mm256_mul_pd(r2, low)),
            _mm256_mul_pd(_mm256_mul_pd(r2, r2), high),
        );
        let bits = _mm256_sub_epi64(_mm256_castpd_si256(t), _mm256_set1_epi64x(ROUND_BITS));
        let index = _mm256_and_si256(bits, _mm256_set1_epi64x((1 << TABLE_BITS) - 1));
        // In bounds: every index is below 2^TABLE_BITS, the table's length.
        let scale = _mm256_i64gather_pd::<8>(EXP2_NEG.as_ptr(), index);
        let m = _mm256_srli_epi64::<{ TABLE_BITS as i32 }>(bits);
        let p = _mm256_add_pd(scale, _mm256_mul_pd(scale, q));
        _mm256_castsi256_pd(_mm256_sub_epi64(
            _mm256_castpd_si256(p),
            _mm256_slli_epi64::<52>(m),
        ))
    }
}

/// The NEON build of [`Kernels::forcing`]'s sums (AArch64): [`window_sums_portable`] and
/// [`exp_neg`] in NEON intrinsics, a group of four kernels in two registers of two lanes, the
/// same operations in the same order (no fused multiply-add), so the same bits (tested).
#[cfg(ccp_neon)]
mod neon {
    use super::{totals, EXP2_NEG, LANES, TABLE_BITS, WINDOW_EXPONENT};
    use std::arch::aarch64::*;

    /// [`super::window_sums_portable`] in NEON intrinsics.
    ///
    /// # Safety
    /// None beyond NEON (which every AArch64 CPU has); unsafe for the intrinsics' loads.
    #[inline(always)]
    pub(super) unsafe fn window_sums(
        centres: &[f64],
        widths: &[f64],
        w: &[f64],
        x: f64,
    ) -> (f64, f64, f64, f64) {
        let n = centres.len().min(widths.len()).min(w.len()) / LANES * LANES;
        let (xv, window) = (vdupq_n_f64(x), vdupq_n_f64(WINDOW_EXPONENT));
        let mut acc = [[vdupq_n_f64(0.0); 2]; 4];
        for i in (0..n).step_by(LANES) {
            for half in 0..2 {
                // In bounds: i + LANES ≤ n ≤ the length of each slice.
                let at = i + 2 * half;
                let c = vld1q_f64(centres.as_ptr().add(at));
                let h = vld1q_f64(widths.as_ptr().add(at));
                let wi = vld1q_f64(w.as_ptr().add(at));
                let d = vsubq_f64(xv, c);
                let hd = vmulq_f64(h, d);
                let e = vmulq_f64(hd, d);
                // FMINNM returns the number for a NaN, as f64::min does.
                let psi = exp_neg(vminnmq_f64(e, window));
                let psi = vreinterpretq_f64_u64(vandq_u64(
                    vreinterpretq_u64_f64(psi),
                    vcleq_f64(e, window),
                ));
                let half_slope = vmulq_f64(hd, psi);
                acc[0][half] = vaddq_f64(acc[0][half], vmulq_f64(wi, psi));
                acc[1][half] = vaddq_f64(acc[1][half], psi);
                acc[2][half] = vaddq_f64(acc[2][half], vmulq_f64(wi, half_slope));
                acc[3][half] = vaddq_f64(acc[3][half], half_slope);
            }
        }
        let mut lanes = [[0.0; LANES]; 4];
        for (out, [lo, hi]) in lanes.iter_mut().zip(acc) {
            vst1q_f64(out.as_mut_ptr(), lo);
            vst1q_f64(out.as_mut_ptr().add(2), hi);
        }
        totals(lanes, centres, widths, w, x)
    }

    /// [`super::exp_neg`] on two lanes (the table read lane by lane: NEON has no gather).
    ///
    /// # Safety
    /// None beyond NEON (which every AArch64 CPU has).
    #[inline(always)]
    unsafe fn exp_neg(e: float64x2_t) -> float64x2_t {
        use super::exp_consts::*;
        let splat = vdupq_n_f64;
        let t = vaddq_f64(vmulq_f64(e, splat(SCALE)), splat(ROUND));
        let n = vsubq_f64(t, splat(ROUND));
        let r = vaddq_f64(
            vsubq_f64(vmulq_f64(n, splat(STEP_HI)), e),
            vmulq_f64(n, splat(STEP_LO)),
        );
        let r2 = vmulq_f64(r, r);
        let low = vaddq_f64(splat(0.5), vmulq_f64(r, splat(1.0 / 6.0)));
        let high = vaddq_f64(splat(1.0 / 24.0), vmulq_f64(r, splat(1.0 / 120.0)));
        let q = vaddq_f64(
            vaddq_f64(r, vmulq_f64(r2, low)),
            vmulq_f64(vmulq_f64(r2, r2), high),
        );
        let bits = vsubq_s64(vreinterpretq_s64_f64(t), vdupq_n_s64(ROUND_BITS));
        let mask = (1 << TABLE_BITS) - 1;
        let (i0, i1) = (
            (vgetq_lane_s64::<0>(bits) & mask) as usize,
            (vgetq_lane_s64::<1>(bits) & mask) as usize,
        );
        let scale = vsetq_lane_f64::<1>(EXP2_NEG[i1], vdupq_n_f64(EXP2_NEG[i0]));
        let m = vshrq_n_u64::<{ TABLE_BITS as i32 }>(vreinterpretq_u64_s64(bits));
        let p = vaddq_f64(scale, vmulq_f64(scale, q));
        vreinterpretq_f64_u64(vsubq_u64(vreinterpretq_u64_f64(p), vshlq_n_u64::<52>(m)))
    }
}

/// Σ wΨ, ΣΨ and their derivatives in x over the kernels of one window whose exponent is at most
/// `WINDOW_EXPONENT`, with [`exp_neg`] for the activations; the window's length is a multiple
/// of [`LANES`] (or the whole set). The kernels go through in groups of [`LANES`] with one
/// partial sum per lane, added at the end: without that order of summation the compiler must
/// add one kernel after the other and cannot evaluate several at once. For any x86-64 (SSE2)
/// or other target; `avx2::window_sums` is its twin.
#[cfg_attr(ccp_neon, allow(dead_code))]
#[inline(always)]
fn window_sums_portable(
    centres: &[f64],
    widths: &[f64],
    w: &[f64],
    x: f64,
) -> (f64, f64, f64, f64) {
    let mut acc = [[0.0; LANES]; 4];
    let groups = centres
        .chunks_exact(LANES)
        .zip(widths.chunks_exact(LANES))
        .zip(w.chunks_exact(LANES));
    for ((c, h), wi) in groups {
        let lane = |v: &[f64]| -> [f64; LANES] { v.try_into().unwrap_or([0.0; LANES]) };
        add_lanes(&mut acc, x, lane(c), lane(h), lane(wi));
    }
    totals(acc, centres, widths, w, x)
}

/// The sums of [`window_sums_portable`] from the lanes of `acc`, plus the kernels after the last whole
/// group of [`LANES`] (a set of fewer kernels than a window), one at a time.
#[inline(always)]
fn totals(
    acc: [[f64; LANES]; 4],
    centres: &[f64],
    widths: &[f64],
    w: &[f64],
    x: f64,
) -> (f64, f64, f64, f64) {
    let n = centres.len().min(widths.len()).min(w.len());
    let mut tail = [[0.0; LANES]; 4];
    for i in n / LANES * LANES..n {
        let mut one = [[0.0; 1]; 4];
        add_lanes::<1>(&mut one, x, [centres[i]], [widths[i]], [w[i]]);
        for (t, o) in tail.iter_mut().zip(one) {
            t[0] += o[0];
        }
    }
    let total = |v: [f64; LANES], t: [f64; LANES]| (v[0] + v[2]) + (v[1] + v[3]) + t[0];
    let slope = |v, t| -2.0 * total(v, t);
    (
        total(acc[0], tail[0]),
        total(acc[1], tail[1]),
        slope(acc[2], tail[2]),
        slope(acc[3], tail[3]),
    )
}

/// Adds L kernels' wΨ, Ψ, w dΨ/dx and dΨ/dx to the lanes of `acc`.
#[inline(always)]
fn add_lanes<const L: usize>(
    acc: &mut [[f64; L]; 4],
    x: f64,
    c: [f64; L],
    h: [f64; L],
    w: [f64; L],
) {
    for j in 0..L {
        let d = x - c[j];
        let hd = h[j] * d;
        let e = hd * d;
        let psi = exp_neg(e.min(WINDOW_EXPONENT));
        let psi = if e <= WINDOW_EXPONENT { psi } else { 0.0 };
        // −dΨ/dx / 2; the factor −2 (exact) is applied to the sums.
        let half_slope = hd * psi;
        acc[0][j] += w[j] * psi;
        acc[1][j] += psi;
        acc[2][j] += w[j] * half_slope;
        acc[3][j] += half_slope;
    }
}

/// log2 of the number of entries of [`EXP2_NEG`].
const TABLE_BITS: u32 = 6;

/// 2^(−j/64) for j = 0…63, correctly rounded (from 50-digit decimal arithmetic; tested against
/// `f64::exp2`).
#[rustfmt::skip]
#[allow(clippy::approx_constant)] // 2^−32/64 is 1/√2: the table spells it out like the rest.
static EXP2_NEG: [f64; 1 << TABLE_BITS] = [
    1.0, 0.9892280131939755, 0.9785720620877001, 0.9680308967461472,
    0.9576032806985737, 0.9472879907934828, 0.93708381705515, 0.9269895625416927,
    0.9170040432046712, 0.9071260877501994, 0.8973545375015536, 0.8876882462632606,
    0.8781260801866497, 0.8686669176368531, 0.859309649061239, 0.8500531768592617,
    0.8408964152537145, 0.8318382901633682, 0.8228777390769825, 0.8140137109286739,
    0.8052451659746271, 0.7965710756711335, 0.7879904225539432, 0.7795022001189185,
    0.7711054127039704, 0.7627990753722692, 0.7545822137967114, 0.7464538641456324,
    0.7384130729697497, 0.7304588970903235, 0.7225904034885233, 0.714806669195985,
    0.7071067811865476, 0.6994898362691556, 0.691954940981916, 0.6845012114872953,
    0.6771277734684463, 0.6698337620266515, 0.6626183215798707, 0.6554806057623822,
    0.6484197773255048, 0.6414350080393891, 0.6345254785958666, 0.6276903785123455,
    0.620928906036742, 0.614240268053435, 0.6076236799902345, 0.6010783657263515,
    0.5946035575013605, 0.5881984958251406, 0.5818624293887887, 0.5755946149764913,
    0.5693943173783458, 0.5632608093041209, 0.5571933712979462, 0.5511912916539204,
    0.5452538663326288, 0.5393803988785599, 0.5335702003384118, 0.5278225891802786,
    0.5221368912137069, 0.5165124395106142, 0.5109485743270583, 0.5054446430258502,
];

/// The constants of [`exp_neg`].
mod exp_consts {
    use super::TABLE_BITS;
    /// Adding 1.5·2⁵² rounds to an integer, which then sits in the low bits of the sum.
    pub const ROUND: f64 = 6_755_399_441_055_744.0;
    /// The bits of [`ROUND`], as the AVX2 and NEON code subtracts them.
    #[cfg(any(target_arch = "x86_64", ccp_neon))]
    pub const ROUND_BITS: i64 = 0x4338_0000_0000_0000;
    /// 64/ln 2.
    pub const SCALE: f64 = (1 << TABLE_BITS) as f64 * std::f64::consts::LOG2_E;
    /// ln 2/64 split so that n·STEP_HI is exact for n < 2²⁰ (fdlibm's ln 2, divided by 64).
    pub const STEP_HI: f64 = 0.693_147_180_369_123_8 / (1 << TABLE_BITS) as f64;
    /// The rest of ln 2/64.
    pub const STEP_LO: f64 = 1.908_214_929_270_587_7e-10 / (1 << TABLE_BITS) as f64;
}

/// e^−e for 0 ≤ e ≤ 700, without a call into libm (the table-driven reduction of Tang, ACM
/// TOMS 15(2), 1989, as in glibc's `exp`): −e = −n ln 2/64 + r with n an integer and
/// |r| ≤ ln 2/128, so e^−e = 2^−⌊n/64⌋ · 2^−(n mod 64)/64 · e^r, the middle factor from
/// [`EXP2_NEG`], e^r − 1 from its degree-5 Taylor polynomial (remainder below
/// (ln 2/128)⁶/6! ≈ 3.5·10⁻¹⁷) and the power of two subtracted from the exponent bits.
/// Relative error within a few units in the last place of `f64::exp` (tested below); all plain
/// arithmetic and one table load, so it inlines into the kernel loop.
#[inline(always)]
pub(super) fn exp_neg(e: f64) -> f64 {
    use exp_consts::*;
    let t = e * SCALE + ROUND;
    let n = t - ROUND;
    let r = (n * STEP_HI - e) + n * STEP_LO;
    // e^r − 1 = r + r²/2 + r³/6 + r⁴/24 + r⁵/120, by Estrin's scheme (short dependency chains).
    let r2 = r * r;
    let q = r + r2 * (0.5 + r * (1.0 / 6.0)) + (r2 * r2) * (1.0 / 24.0 + r * (1.0 / 120.0));
    let bits = t.to_bits().wrapping_sub(ROUND.to_bits());
    let scale = EXP2_NEG[(bits & ((1 << TABLE_BITS) - 1)) as usize];
    let m = bits >> TABLE_BITS;
    f64::from_bits((scale + scale * q).to_bits().wrapping_sub(m << 52))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centres_are_evenly_spaced_in_time() {
        let k = Kernels::paper(25, 2.0).unwrap();
        assert_eq!(k.len(), 25);
        assert!((k.centres()[0] - 1.0).abs() < 1e-15);
        assert!((k.centres()[24] - (-2.0f64).exp()).abs() < 1e-15);
        // ln c_i is linear in i.
        for i in 1..25 {
            let step = k.centres()[i].ln() - k.centres()[i - 1].ln();
            assert!((step + 2.0 / 24.0).abs() < 1e-12);
        }
        // h_1 = 1/(2 (2·0.0386)²) ≈ 83.9.
        assert!((k.widths()[0] - 83.89).abs() < 0.01, "{}", k.widths()[0]);
    }

    #[test]
    fn neighbours_overlap_at_the_documented_height() {
        let k = Kernels::paper(25, 2.0).unwrap();
        for i in 0..24 {
            let c = k.centres()[i + 1];
            let psi = (-k.widths()[i] * (c - k.centres()[i]).powi(2)).exp();
            // 0.56 in normalised time; slightly different in phase because of the curvature.
            assert!((0.45..0.65).contains(&psi), "kernel {i}: {psi}");
        }
    }

    #[test]
    fn normalised_features_sum_to_the_phase() {
        let k = Kernels::paper(25, 2.0).unwrap();
        let mut phi = vec![0.0; 25];
        for x in [1.0, 0.7, 0.3, 0.135, 0.05, 1e-6] {
            k.features(x, &mut phi);
            let sum: f64 = phi.iter().sum();
            assert!((sum - x).abs() < 1e-14 * x.max(1.0), "x = {x}: Σφ = {sum}");
        }
    }

    #[test]
    fn forcing_derivative_matches_finite_differences() {
        let k = Kernels::paper(10, 2.0).unwrap();
        let w: Vec<f64> = (0..10).map(|i| (i as f64 * 0.7).sin() * 3.0).collect();
        for x in [0.95, 0.6, 0.2, 0.14] {
            let e = 1e-6;
            let fd = (k.forcing(&w, x + e).0 - k.forcing(&w, x - e).0) / (2.0 * e);
            let (_, d) = k.forcing(&w, x);
            assert!(
                (fd - d).abs() < 1e-5 * d.abs().max(1.0),
                "x = {x}: {d} vs {fd}"
            );
        }
    }

    #[test]
    fn skipping_negligible_kernels_matches_the_full_sum() {
        let k = Kernels::paper(25, 2.0).unwrap();
        let w: Vec<f64> = (0..25).map(|i| 100.0 * (i as f64 * 0.9).sin()).collect();
        for i in 0..=2000 {
            let x = (-2.5 * i as f64 / 2000.0).exp();
            let (mut a, mut s, mut da, mut ds) = (0.0, 0.0, 0.0, 0.0);
            for ((&c, &h), &wi) in k.centres().iter().zip(k.widths()).zip(&w) {
                let psi = (-h * (x - c) * (x - c)).exp();
                let dpsi = -2.0 * h * (x - c) * psi;
                (a, s, da, ds) = (a + wi * psi, s + psi, da + wi * dpsi, ds + dpsi);
            }
            let full = (x * a / s, a / s + x * (da * s - a * ds) / (s * s));
            let (f, d) = k.forcing(&w, x);
            // Rounding, plus the skipped kernels' share of the module doc's bound.
            let trunc = 25.0 * (-SKIP_EXPONENT).exp() * 2.0 * 100.0;
            let slope = 2.0 * (WINDOW_EXPONENT * k.widths()[24]).sqrt() * trunc;
            assert!(
                (f - full.0).abs() <= 1e-13 * full.0.abs().max(1.0) + x * trunc,
                "x = {x}: {f} vs {}",
                full.0
            );
            assert!(
                (d - full.1).abs() <= 1e-12 * full.1.abs().max(1.0) + trunc + x * slope,
                "x = {x}: {d} vs {}",
                full.1
            );
            let mut phi = vec![0.0; 25];
            k.features_truncated(x, &mut phi);
            let sum: f64 = phi.iter().sum();
            assert!((sum - x).abs() < 1e-14, "x = {x}: Σφ = {sum}");
        }
    }

    /// f and df/dx from every kernel, with no skipping and `f64::exp`: the exact full sum.
    fn full_sum(k: &Kernels, w: &[f64], x: f64) -> (f64, f64) {
        let (mut a, mut s, mut da, mut ds) = (0.0, 0.0, 0.0, 0.0);
        for ((&c, &h), &wi) in k.centres().iter().zip(k.widths()).zip(w) {
            let psi = (-h * (x - c) * (x - c)).exp();
            let dpsi = -2.0 * h * (x - c) * psi;
            (a, s, da, ds) = (a + wi * psi, s + psi, da + wi * dpsi, ds + dpsi);
        }
        (x * a / s, a / s + x * (da * s - a * ds) / (s * s))
    }

    #[test]
    fn the_inlined_exponential_matches_libm() {
        let mut worst: f64 = 0.0;
        for i in 0..=200_000 {
            let e = 700.0 * (i as f64 / 200_000.0).powi(3);
            let exact = (-e).exp();
            worst = worst.max((exp_neg(e) - exact).abs() / exact);
        }
        assert!(worst <= 4.0 * f64::EPSILON, "relative error {worst:e}");
        assert_eq!(exp_neg(0.0), 1.0);
        assert_eq!(MIN_WINDOW_SUM, (SKIP_EXPONENT - WINDOW_EXPONENT).exp());
    }

    #[test]
    fn the_exponential_table_is_within_an_ulp_of_exp2() {
        for (j, &t) in EXP2_NEG.iter().enumerate() {
            let exact = (-(j as f64) / EXP2_NEG.len() as f64).exp2();
            assert!(
                (t - exact).abs() <= exact * f64::EPSILON,
                "j = {j}: {t} vs {exact}"
            );
        }
    }

    /// The AVX2 path must give the bits of the portable one, or results would depend on the CPU.
    /// (`#[cfg]`, not `cfg!`: the detection macro does not compile for other architectures.)
    /// The NEON build likewise (AArch64: run under qemu by `make test-aarch64`).
    #[cfg(ccp_neon)]
    #[test]
    fn the_neon_forcing_is_bit_identical_to_the_portable_one() {
        for n in [1, 2, 5, 10, 25, 50] {
            let k = Kernels::paper(n, 2.0).unwrap();
            let w: Vec<f64> = (0..n).map(|i| 100.0 * (i as f64 * 0.9).sin()).collect();
            for i in 0..=3000 {
                let x = -0.05 + 1.1 * i as f64 / 3000.0;
                let (f, d) = k.forcing(&w, x);
                let (f_portable, d_portable) = k.forcing_with(&w, x, window_sums_portable);
                assert_eq!(f.to_bits(), f_portable.to_bits(), "N = {n}, x = {x}");
                assert_eq!(d.to_bits(), d_portable.to_bits(), "N = {n}, x = {x}");
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_avx2_forcing_is_bit_identical_to_the_portable_one() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            // A skip shows in the output and in `.ci/run`'s count (tests/common's `skip`).
            use std::io::Write;
            let _ = writeln!(
                std::io::stderr(),
                "test-skipped: the_avx2_forcing_is_bit_identical_to_the_portable_one: this CPU has no AVX2"
            );
            return;
        }
        for n in [1, 2, 5, 10, 25, 50] {
            let k = Kernels::paper(n, 2.0).unwrap();
            let w: Vec<f64> = (0..n).map(|i| 100.0 * (i as f64 * 0.9).sin()).collect();
            for i in 0..=3000 {
                let x = -0.05 + 1.1 * i as f64 / 3000.0;
                let (f, d) = k.forcing(&w, x);
                let (f_portable, d_portable) = k.forcing_with(&w, x, window_sums_portable);
                assert_eq!(f.to_bits(), f_portable.to_bits(), "N = {n}, x = {x}");
                assert_eq!(d.to_bits(), d_portable.to_bits(), "N = {n}, x = {x}");
            }
        }
    }

    #[test]
    fn the_grid_finds_the_same_window_as_a_search_of_the_breaks() {
        let sets = [
            Kernels::paper(1, 2.0).unwrap(),
            Kernels::paper(25, 2.0).unwrap(),
            Kernels::paper(50, 2.0).unwrap(),
            Kernels::from_parts(vec![0.5, 0.9, 0.2, 0.6], vec![3e3, 50.0, 1e4, 1e5]).unwrap(),
            Kernels::from_parts(vec![-1e300, 1e300], vec![1.0, 1.0]).unwrap(),
        ];
        for k in &sets {
            let b = &k.windows.breaks;
            let xs = (0..=20_000).map(|i| -0.2 + 1.4 * i as f64 / 20_000.0);
            for x in xs.chain(b.iter().copied()).chain([f64::NAN, -1e308, 1e308]) {
                let searched = b.partition_point(|&v| v < x);
                assert_eq!(k.windows.breaks_below(x), searched, "x = {x}");
            }
        }
    }

    #[test]
    fn every_kernel_outside_the_window_span_is_beyond_the_window_exponent() {
        let sets = [
            Kernels::paper(10, 2.0).unwrap(),
            Kernels::paper(25, 2.0).unwrap(),
            Kernels::paper(50, 2.0).unwrap(),
            // Unsorted, with a wide kernel among narrow ones.
            Kernels::from_parts(vec![0.5, 0.9, 0.2, 0.6], vec![3e3, 50.0, 1e4, 1e5]).unwrap(),
        ];
        for k in &sets {
            for i in 0..=5000 {
                let x = -0.1 + 1.3 * i as f64 / 5000.0;
                let (lo, hi) = k.windows.span(x);
                for j in (0..lo).chain(hi..k.len()) {
                    let e = k.widths()[j] * (x - k.centres()[j]).powi(2);
                    assert!(
                        e > WINDOW_EXPONENT * (1.0 - 1e-12),
                        "x = {x}, kernel {j}: {e}"
                    );
                }
            }
        }
    }

    /// The precomputed groups are each span widened as little as whole groups allow: its
    /// length rounded up to a multiple of LANES, moved back only as far as the set's end needs
    /// (or the whole set when it has fewer kernels), so that the lanes hold the same kernels as
    /// when the step widened the span itself.
    #[test]
    fn each_group_range_is_its_span_widened_to_whole_groups() {
        let sets = [
            Kernels::paper(1, 2.0).unwrap(),
            Kernels::paper(3, 2.0).unwrap(),
            Kernels::paper(10, 2.0).unwrap(),
            Kernels::paper(25, 2.0).unwrap(),
            Kernels::paper(50, 2.0).unwrap(),
            Kernels::from_parts(
                vec![0.5, 0.9, 0.2, 0.6, 0.3],
                vec![3e3, 50.0, 1e4, 1e5, 9.0],
            )
            .unwrap(),
        ];
        for k in &sets {
            let n = k.len();
            let w = &k.windows;
            assert_eq!(w.groups.len(), w.spans.len());
            let mut widened = 0;
            for (&(lo, hi), &(start, end)) in w.spans.iter().zip(&w.groups) {
                let len = end - start;
                assert!(end <= n, "N = {n}: {start}..{end}");
                if hi - lo > n / LANES * LANES && hi > lo {
                    assert_eq!((start, end), (0, n), "N = {n}: span {lo}..{hi}");
                    continue;
                }
                assert!(len.is_multiple_of(LANES), "N = {n}: {start}..{end}");
                assert!(
                    len >= hi - lo && len < hi - lo + LANES,
                    "N = {n}: {lo}..{hi}"
                );
                assert!(
                    start <= lo && end >= hi,
                    "N = {n}: {lo}..{hi} in {start}..{end}"
                );
                assert!(
                    start == lo || end == n,
                    "N = {n}: {lo}..{hi} moved to {start}"
                );
                widened += usize::from(len > hi - lo);
            }
            if n >= 10 {
                assert!(widened > 0, "N = {n}: no span was widened");
            }
        }
    }

    /// The bound of the module doc, against the exact full sum: skipped kernels change f by at
    /// most x · N e^−30 · 2 max|w| and df/dx by the slope bound, to which the rounding of ~N
    /// terms (the inlined exponential's and the sums') is added.
    #[test]
    fn windowed_forcing_is_within_the_documented_bound_of_the_full_sum() {
        let sets = [
            Kernels::paper(10, 2.0).unwrap(),
            Kernels::paper(25, 2.0).unwrap(),
            Kernels::paper(50, 2.0).unwrap(),
            Kernels::paper(200, 2.0).unwrap(),
            Kernels::from_parts(vec![0.5, 0.9, 0.2, 0.6], vec![3e3, 50.0, 1e4, 1e5]).unwrap(),
        ];
        for k in &sets {
            let n = k.len();
            let w: Vec<f64> = (0..n).map(|i| 100.0 * (i as f64 * 0.9).sin()).collect();
            let w_max = w.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let h_max = k.widths().iter().fold(0.0f64, |m, v| m.max(*v));
            let rounding = 64.0 * n as f64 * f64::EPSILON;
            // Among the centres (e_min ≲ 1), as the bound says; beyond them the full sum's own
            // slope loses digits to cancellation (measured: 1e-7 relative at N = 200).
            let (c_lo, c_hi) = (k.centres().iter().fold(1.0f64, |m, v| m.min(*v)), 1.0);
            for i in 0..=4000 {
                let x = c_lo + (c_hi - c_lo) * i as f64 / 4000.0;
                let (f, d) = k.forcing(&w, x);
                let (f_full, d_full) = full_sum(k, &w, x);
                let trunc = n as f64 * (-SKIP_EXPONENT).exp() * 2.0 * w_max;
                let f_bound = x * (trunc + rounding * w_max);
                let slope = 2.0 * (WINDOW_EXPONENT * h_max).sqrt() * trunc;
                let d_bound = f_bound / x + x * (slope + rounding * w_max * h_max.sqrt() * 4.0);
                assert!(
                    (f - f_full).abs() <= f_bound,
                    "N = {n}, x = {x}: {f} vs {f_full}"
                );
                assert!(
                    (d - d_full).abs() <= d_bound,
                    "N = {n}, x = {x}: {d} vs {d_full}"
                );
            }
        }
    }

    #[test]
    fn far_from_every_centre_the_nearest_weight_wins() {
        let k = Kernels::from_parts(vec![0.9, 0.5], vec![1e6, 1e6]).unwrap();
        let (f, _) = k.forcing(&[2.0, 7.0], 0.0);
        assert!((f - 0.0).abs() < 1e-300);
        let (f, _) = k.forcing(&[2.0, 7.0], 0.01);
        assert!((f - 7.0 * 0.01).abs() < 1e-12, "{f}");
    }

    #[test]
    fn refuses_degenerate_sets() {
        assert_eq!(Kernels::paper(0, 2.0), Err(DmpError::NoKernels));
        assert!(Kernels::from_parts(vec![1.0], vec![0.0]).is_err());
        assert!(Kernels::from_parts(vec![1.0, 0.5], vec![1.0]).is_err());
        assert!(Kernels::evenly_in_time(5, 2.0, f64::NAN).is_err());
    }
}
