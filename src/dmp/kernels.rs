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
//! The kernels kept are normalised exactly as before (the same activations, summed in the same
//! order), and the tiny-sum fallback re-evaluates the same kept set with the shifted exponent.
//! For the paper's N = 25 (neighbours at e ≈ 0.58 k² for k kernels apart) about 8 kernels each
//! side of the nearest are kept, so the ends of the cycle evaluate 9 kernels instead of 25.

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

/// The paper's σ for N kernels: 0.0386 at N = 25, scaled with the spacing 1/(N−1) otherwise.
pub fn paper_sigma(n: usize) -> f64 {
    PAPER_SIGMA * 24.0 / n.saturating_sub(1).max(1) as f64
}

/// The centres c_i and widths h_i of N Gaussian kernels in phase.
#[derive(Debug, Clone, PartialEq)]
pub struct Kernels {
    centres: Vec<f64>,
    widths: Vec<f64>,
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
        Ok(Self { centres, widths })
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
        Ok(Self { centres, widths })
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
        // As in `forcing`: unshifted exponents unless their sum is tiny.
        let mut sum = activations(0.0);
        if sum < TINY_SUM {
            sum = activations(nearest);
        }
        let scale = x / sum;
        out.iter_mut().for_each(|o| *o *= scale);
    }

    /// The forcing term f(x), eq (3), and its derivative df/dx, for weights `w`.
    pub fn forcing(&self, w: &[f64], x: f64) -> (f64, f64) {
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
