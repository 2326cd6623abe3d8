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
//! `SKIP_EXPONENT` = 40 of the smallest, e_min. A skipped kernel's activation is then below
//! e^−40 ≈ 4.2·10⁻¹⁸ of the largest one's, so even N = 200 skipped kernels change ΣΨ and ΣwΨ
//! by less than 10⁻¹⁵ relative to that largest term (times max |w_i| for ΣwΨ). Its slope term
//! 2h_i |x − c_i| Ψ_i = 2√(h_i e_i) Ψ_i is negligible for the same reason: √e·e^−e falls
//! for e > ½, so with e_i ≥ 40 it is below 2√(40 h_i)·e^−40 ≈ 5.3·10⁻¹⁷ √h_i of the largest
//! activation, about 6·10⁻¹⁷ of the steepest slope √(2h_i/e) a kernel of that width and peak has
//! (this is for e_min ≲ 1, a phase among the centres; far outside them the slopes of all
//! kernels grow alike, as √e_min).
//! For the paper's N = 25 (neighbours at e ≈ 0.58 k² for k kernels apart) about 8 kernels each
//! side of the nearest are kept, so the ends of the cycle evaluate 9 kernels instead of 25.
//!
//! # Finding the kept kernels without computing every exponent
//! e_min needs all N exponents, so [`Kernels::forcing`] first looks the phase up in precomputed
//! *windows*: kernel i's window is where e_i ≤ `WINDOW_EXPONENT` = 42, i.e.
//! |x − c_i| ≤ √(42/h_i); the 2N window ends, sorted, cut the phase axis into intervals, and
//! each interval stores the index range of the kernels whose window covers it (a binary search
//! finds the interval). Only that range is evaluated, keeping the kernels with e_i ≤ 42. When
//! their activations sum to s ≥ e^−2 (every phase among the centres, where e_min ≲ 1), each
//! skipped kernel has Ψ_j < e^−42 ≤ e^−40 s, the same bound as above, now relative to the sum
//! (s ≥ the largest activation, and the error of the normalised mixture ΣwΨ/ΣΨ is
//! Σ_skipped Ψ_j |w_j − φ| / s, so this is the quantity that matters): f changes by at most
//! x · N e^−40 · 2 max|w_i| and the slope term by 2√(42 h_j) e^−40 of s. Where e_min ≤ 2 the
//! kept set is that of the rule relative to e_min plus the kernels with e_min + 40 < e_i ≤ 42,
//! so it only adds terms. Otherwise (a phase far from every centre: s < e^−2) the rule relative
//! to e_min is used, computing every exponent.
//!
//! In the windowed path the activations come from an inlined e^−e (Taylor polynomial after
//! reduction by ln 2, within 4 ulp of `f64::exp`, tested) instead of a call into libm, and the
//! kernels are summed in four interleaved partial sums, so that the compiler evaluates several
//! kernels at once; that changes the result only by rounding. The unit test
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
/// [`Kernels::forcing`]: its activation relative to the nearest kernel's is below e^−40 ≈ 4e-18
/// (see the module doc for the bound on the sums and slopes).
const SKIP_EXPONENT: f64 = 40.0;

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
#[derive(Debug, Clone, PartialEq)]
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
}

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
            .collect();
        Self { breaks, spans }
    }

    /// The index range of the kernels that can have h_i (x − c_i)² ≤ `WINDOW_EXPONENT`.
    fn span(&self, x: f64) -> (usize, usize) {
        self.spans[self.breaks.partition_point(|&b| b < x)]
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
        let (lo, hi) = self.windows.span(x);
        if let Some(w) = w.get(lo..hi) {
            let (a, s, da, ds) = window_sums(&self.centres[lo..hi], &self.widths[lo..hi], w, x);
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

/// Kernels evaluated side by side in [`window_sums`] (two SSE2 registers of f64).
const LANES: usize = 4;

/// Σ wΨ, ΣΨ and their derivatives in x over the kernels of one window whose exponent is at most
/// `WINDOW_EXPONENT`, with [`exp_neg`] for the activations. The kernels go through in groups of
/// [`LANES`] with one partial sum per lane, added at the end: without that order of summation
/// the compiler must add one kernel after the other and cannot evaluate several at once.
fn window_sums(centres: &[f64], widths: &[f64], w: &[f64], x: f64) -> (f64, f64, f64, f64) {
    let mut acc = [[0.0; LANES]; 4];
    let (cs, hs, ws) = (
        centres.chunks_exact(LANES),
        widths.chunks_exact(LANES),
        w.chunks_exact(LANES),
    );
    let (c_rest, h_rest, w_rest) = (cs.remainder(), hs.remainder(), ws.remainder());
    for ((c, h), wi) in cs.zip(hs).zip(ws) {
        let lane = |v: &[f64]| -> [f64; LANES] { v.try_into().unwrap_or([0.0; LANES]) };
        add_lanes(&mut acc, x, lane(c), lane(h), lane(wi));
    }
    if !c_rest.is_empty() {
        // Padding kernels 10 below x with h = 1: exponent 100, beyond the window, so Ψ = 0.
        let (mut c, mut h, mut wi) = ([x - 10.0; LANES], [1.0; LANES], [0.0; LANES]);
        c[..c_rest.len()].copy_from_slice(c_rest);
        h[..h_rest.len()].copy_from_slice(h_rest);
        wi[..w_rest.len()].copy_from_slice(w_rest);
        add_lanes(&mut acc, x, c, h, wi);
    }
    let total = |v: [f64; LANES]| (v[0] + v[2]) + (v[1] + v[3]);
    (total(acc[0]), total(acc[1]), total(acc[2]), total(acc[3]))
}

/// Adds [`LANES`] kernels' wΨ, Ψ, w dΨ/dx and dΨ/dx to the lanes of `acc`.
#[inline(always)]
fn add_lanes(
    acc: &mut [[f64; LANES]; 4],
    x: f64,
    c: [f64; LANES],
    h: [f64; LANES],
    w: [f64; LANES],
) {
    for j in 0..LANES {
        let d = x - c[j];
        let e = h[j] * d * d;
        let psi = exp_neg(e.min(WINDOW_EXPONENT));
        let psi = if e <= WINDOW_EXPONENT { psi } else { 0.0 };
        let dpsi = -2.0 * h[j] * d * psi;
        acc[0][j] += w[j] * psi;
        acc[1][j] += psi;
        acc[2][j] += w[j] * dpsi;
        acc[3][j] += dpsi;
    }
}

/// 1/k! for k = 0…12: the Taylor polynomial of e^r, whose remainder on |r| ≤ ln 2/2 is below
/// (ln 2/2)¹³/13! ≈ 1.7·10⁻¹⁶ (relative to e^r ≥ 2^−½: 2.4·10⁻¹⁶).
const EXP_TAYLOR: [f64; 13] = [
    1.0,
    1.0,
    1.0 / 2.0,
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5040.0,
    1.0 / 40320.0,
    1.0 / 362880.0,
    1.0 / 3628800.0,
    1.0 / 39916800.0,
    1.0 / 479001600.0,
];

/// e^−e for 0 ≤ e ≤ 700, without a call into libm: −e = n ln 2 + r with n an integer and
/// |r| ≤ ln 2/2, e^r from its Taylor polynomial and the factor 2ⁿ added to the exponent bits.
/// Relative error within a few units in the last place of `f64::exp` (tested below); all plain
/// arithmetic, so it inlines into the kernel loop.
#[inline(always)]
fn exp_neg(e: f64) -> f64 {
    // Adding 1.5·2⁵² rounds to an integer, which then sits in the low bits of the sum.
    const ROUND: f64 = 6_755_399_441_055_744.0;
    // ln 2 split so that n·LN2_HI is exact for |n| < 2²⁰ (fdlibm's constants).
    const LN2_HI: f64 = 0.693_147_180_369_123_8;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    let t = -e * std::f64::consts::LOG2_E + ROUND;
    let n = t - ROUND;
    let r = (-e - n * LN2_HI) - n * LN2_LO;
    let p = EXP_TAYLOR[..12]
        .iter()
        .rev()
        .fold(EXP_TAYLOR[12], |p, &k| p * r + k);
    let n_bits = t.to_bits().wrapping_sub(ROUND.to_bits());
    f64::from_bits(p.to_bits().wrapping_add(n_bits << 52))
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
            assert!(
                (f - full.0).abs() <= 1e-13 * full.0.abs().max(1.0),
                "x = {x}"
            );
            assert!(
                (d - full.1).abs() <= 1e-12 * full.1.abs().max(1.0),
                "x = {x}"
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

    /// The bound of the module doc, against the exact full sum: skipped kernels change f by at
    /// most x · N e^−40 · 2 max|w| and df/dx by the slope bound, to which the rounding of ~N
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
