//! Not-a-knot cubic spline through samples, for turning a sampled demonstration into a
//! smooth curve with a derivative.
//!
//! Why not-a-knot: a gait cycle ends with a non-zero velocity, and the DMP must reproduce it.
//! A natural spline forces y'' = 0 at both ends, which bends the end slopes; not-a-knot (third
//! derivative continuous across the second and the second-to-last knot) does not assume
//! anything about the ends. The formulation (slopes as unknowns, a tridiagonal system) follows
//! SciPy's `CubicSpline(bc_type="not-a-knot")`, so the two agree to rounding.

use thiserror::Error;

/// Why a spline could not be built.
#[derive(Debug, Clone, Error, PartialEq)]
pub enum SplineError {
    /// Fewer than two samples.
    #[error("a spline needs at least 2 samples, got {0}")]
    TooFewSamples(usize),
    /// Abscissae not strictly increasing (index of the first offender).
    #[error("sample times must increase strictly (sample {0} is not after the one before it)")]
    NotIncreasing(usize),
    /// `x` and `y` differ in length.
    #[error("{0} sample times but {1} values")]
    LengthMismatch(usize, usize),
}

/// A piecewise cubic Hermite curve with knot values and knot slopes.
///
/// [`CubicSpline::refit`] builds a new spline in the buffers of an old one, so that a
/// controller refitting every gait cycle allocates nothing once the buffers have grown to the
/// longest cycle.
#[derive(Debug, Clone, Default)]
pub struct CubicSpline {
    x: Vec<f64>,
    y: Vec<f64>,
    slope: Vec<f64>,
    scratch: Scratch,
}

/// The working arrays of a fit: knot spacings, secants and the tridiagonal system.
#[derive(Debug, Clone, Default)]
struct Scratch {
    dx: Vec<f64>,
    secant: Vec<f64>,
    sub: Vec<f64>,
    diag: Vec<f64>,
    sup: Vec<f64>,
}

impl CubicSpline {
    /// Builds the not-a-knot spline through `(x[i], y[i])`. Two samples give a line and three
    /// a parabola, as in SciPy.
    pub fn not_a_knot(x: &[f64], y: &[f64]) -> Result<Self, SplineError> {
        let mut s = Self::default();
        s.refit(x, y)?;
        Ok(s)
    }

    /// Grows the buffers for splines of up to `samples` knots, so that refits of that size
    /// allocate nothing.
    pub fn reserve(&mut self, samples: usize) {
        let w = &mut self.scratch;
        for v in [
            &mut self.x,
            &mut self.y,
            &mut self.slope,
            &mut w.dx,
            &mut w.secant,
            &mut w.sub,
            &mut w.diag,
            &mut w.sup,
        ] {
            v.reserve(samples.saturating_sub(v.len()));
        }
    }

    /// [`CubicSpline::not_a_knot`] in this spline's buffers: no allocation when they are
    /// already as long as `x`. On an error the spline is left empty.
    pub fn refit(&mut self, x: &[f64], y: &[f64]) -> Result<(), SplineError> {
        for v in [&mut self.x, &mut self.y, &mut self.slope] {
            v.clear();
        }
        if x.len() != y.len() {
            return Err(SplineError::LengthMismatch(x.len(), y.len()));
        }
        let n = x.len();
        if n < 2 {
            return Err(SplineError::TooFewSamples(n));
        }
        if let Some(i) = (1..n).find(|&i| !(x[i] > x[i - 1])) {
            return Err(SplineError::NotIncreasing(i));
        }
        let w = &mut self.scratch;
        w.dx.clear();
        w.dx.extend(x.windows(2).map(|p| p[1] - p[0]));
        w.secant.clear();
        w.secant
            .extend((0..n - 1).map(|i| (y[i + 1] - y[i]) / w.dx[i]));
        match n {
            2 => self.slope.extend([w.secant[0]; 2]),
            3 => self.slope.extend(parabola_slopes(x, &w.dx, &w.secant)),
            _ => not_a_knot_slopes(x, w, &mut self.slope),
        }
        self.x.extend_from_slice(x);
        self.y.extend_from_slice(y);
        Ok(())
    }

    /// First and last abscissa.
    pub fn domain(&self) -> (f64, f64) {
        (self.x[0], self.x[self.x.len() - 1])
    }

    /// [`CubicSpline::eval`] at the first and the last knot, bit for bit (their segments
    /// are the first and the last: no search).
    pub fn eval_ends(&self) -> ((f64, f64), (f64, f64)) {
        let n = self.x.len();
        (
            self.eval_in(0, self.x[0]),
            self.eval_in(n.saturating_sub(2), self.x[n - 1]),
        )
    }

    /// Value and first derivative at `t` (the end pieces are extended outside the domain).
    pub fn eval(&self, t: f64) -> (f64, f64) {
        self.eval_in(self.segment(t), t)
    }

    /// [`CubicSpline::eval`] for increasing `t` across calls: `cursor` (start it at 0) keeps
    /// the segment of the last call, so a sweep costs O(1) per point instead of a binary
    /// search. Any `t` gives the same result as `eval`.
    pub fn eval_sweep(&self, t: f64, cursor: &mut usize) -> (f64, f64) {
        let ([value], [deriv]) = self.eval_sweep_lanes([t], cursor);
        (value, deriv)
    }

    /// [`CubicSpline::eval_sweep`] at L points (in increasing order) at once: the segments
    /// are found one after the other, then the L cubics are evaluated lane by lane with the
    /// operations of a single evaluation, so that the compiler can evaluate them side by side
    /// in vector registers and every lane is bit-identical to `eval` (tested).
    #[inline(always)]
    pub fn eval_sweep_lanes<const L: usize>(
        &self,
        t: [f64; L],
        cursor: &mut usize,
    ) -> ([f64; L], [f64; L]) {
        let segment = self.sweep_segments(t, cursor);
        self.eval_lanes(segment, t)
    }

    /// The segments of [`CubicSpline::eval_sweep_lanes`]' points (each below `len − 1`).
    #[inline(always)]
    pub fn sweep_segments<const L: usize>(&self, t: [f64; L], cursor: &mut usize) -> [usize; L] {
        let x = &self.x[..];
        let last = x.len() - 2;
        // The knots above the cursor's segment start: x[i + 1] is `above[i]`.
        let above = &x[1..=last];
        let mut segment = [0; L];
        let mut i = (*cursor).min(last);
        for (s, &t) in segment.iter_mut().zip(&t) {
            if t < x[i] {
                i = self.segment(t);
            } else {
                while let Some(&next) = above.get(i) {
                    if !(next <= t) {
                        break;
                    }
                    i += 1;
                }
            }
            *s = i;
        }
        *cursor = i;
        segment
    }

    /// The value and slope of segment `i[l]`'s cubic at `t[l]`, for each lane l.
    #[inline(always)]
    pub fn eval_lanes<const L: usize>(&self, i: [usize; L], t: [f64; L]) -> ([f64; L], [f64; L]) {
        // Every slice as long as x and every index clamped to its last segment, so that the
        // compiler needs one bounds check per slice, not one per load.
        let n = self.x.len();
        let (y, slope) = (&self.y[..n], &self.slope[..n]);
        let i = i.map(|i| i.min(n - 2));
        let knots = |v: &[f64]| -> ([f64; L], [f64; L]) { (i.map(|i| v[i]), i.map(|i| v[i + 1])) };
        let ((x0, x1), (y0, y1), (d0, d1)) = (knots(&self.x), knots(y), knots(slope));
        let (mut value, mut deriv) = ([0.0; L], [0.0; L]);
        for l in 0..L {
            let h = x1[l] - x0[l];
            let s = (t[l] - x0[l]) / h;
            let (m0, m1) = (d0[l] * h, d1[l] * h);
            let s2 = s * s;
            let s3 = s2 * s;
            value[l] = (2.0 * s3 - 3.0 * s2 + 1.0) * y0[l]
                + (s3 - 2.0 * s2 + s) * m0
                + (-2.0 * s3 + 3.0 * s2) * y1[l]
                + (s3 - s2) * m1;
            deriv[l] = ((6.0 * s2 - 6.0 * s) * y0[l]
                + (3.0 * s2 - 4.0 * s + 1.0) * m0
                + (-6.0 * s2 + 6.0 * s) * y1[l]
                + (3.0 * s2 - 2.0 * s) * m1)
                / h;
        }
        (value, deriv)
    }

    fn eval_in(&self, i: usize, t: f64) -> (f64, f64) {
        let ([value], [deriv]) = self.eval_lanes([i], [t]);
        (value, deriv)
    }

    /// Value, first and second derivative at `t`.
    pub fn eval2(&self, t: f64) -> (f64, f64, f64) {
        let i = self.segment(t);
        let h = self.x[i + 1] - self.x[i];
        let s = (t - self.x[i]) / h;
        let (y0, y1) = (self.y[i], self.y[i + 1]);
        let (m0, m1) = (self.slope[i] * h, self.slope[i + 1] * h);
        let (value, deriv) = self.eval(t);
        let second = ((12.0 * s - 6.0) * y0
            + (6.0 * s - 4.0) * m0
            + (-12.0 * s + 6.0) * y1
            + (6.0 * s - 2.0) * m1)
            / (h * h);
        (value, deriv, second)
    }

    fn segment(&self, t: f64) -> usize {
        let last = self.x.len() - 2;
        match self.x.partition_point(|&xi| xi <= t) {
            0 => 0,
            k => (k - 1).min(last),
        }
    }
}

/// The AVX2 twins of [`CubicSpline::eval_lanes`] and of a sweep, for the fit grid's walk
/// (`dmp::fit`, whose AVX2 build calls them): the knots' values loaded by gathers, then the
/// same operations in the same order, four lanes to a register and without FMA, so the same
/// bits (tested in `dmp::fit`). The compiler does not vectorise the portable lanes this far by
/// itself.
#[cfg(target_arch = "x86_64")]
pub(crate) mod avx2 {
    use super::CubicSpline;
    use std::arch::x86_64::*;

    /// Four points of an increasing sweep at a time. Each point's segment is guessed from the
    /// knots' mean spacing, moved by one knot if the guess is off (a cycle recorded at a
    /// steady rate, or sampled evenly, has its knots within a fraction of a spacing of the
    /// uniform grid), and checked; a block with a point still outside its guessed segment
    /// takes the search of [`CubicSpline::eval`] instead. So every point gets the segment
    /// `eval` gives it, whatever the knots.
    pub(crate) struct Sweep4<'a> {
        s: &'a CubicSpline,
        x0: __m256d,
        per_unit: __m256d,
        last: __m256i,
        last32: __m128i,
    }

    impl<'a> Sweep4<'a> {
        /// # Safety
        /// The CPU must support AVX2 (the caller is compiled for it: this is inlined).
        #[inline(always)]
        pub(crate) unsafe fn new(s: &'a CubicSpline) -> Self {
            let (x, n) = (&s.x, s.x.len());
            let last = n.saturating_sub(2).min(i32::MAX as usize);
            let mut per_unit = (n - 1) as f64 / (x[n - 1] - x[0]);
            if !per_unit.is_finite() {
                per_unit = 0.0;
            }
            Self {
                s,
                x0: _mm256_set1_pd(x[0]),
                per_unit: _mm256_set1_pd(per_unit),
                last: _mm256_set1_epi64x(last as i64),
                last32: _mm_set1_epi32(last as i32),
            }
        }

        /// The segments of four points, in `eval`'s sense: the last knot at or below each
        /// point (the first and last segments extended outside the domain).
        ///
        /// # Safety
        /// AVX2.
        #[inline(always)]
        unsafe fn segments(&self, t: __m256d) -> (__m256i, __m256d, __m256d) {
            let x = &self.s.x[..];
            let zero = _mm256_setzero_si256();
            let guess =
                _mm256_cvttpd_epi32(_mm256_mul_pd(_mm256_sub_pd(t, self.x0), self.per_unit));
            let guess = _mm_min_epi32(_mm_max_epi32(guess, _mm_setzero_si128()), self.last32);
            let mut i = _mm256_cvtepi32_epi64(guess);
            // In bounds (here and below): 0 ≤ i ≤ last = len − 2.
            let (lo, hi) = (gather(x, 0, i), gather(x, 1, i));
            let above_first = _mm256_cmpgt_epi64(i, zero);
            let below_last = _mm256_cmpgt_epi64(self.last, i);
            let down = _mm256_and_si256(lt(t, lo), above_first);
            let up = _mm256_and_si256(lt_eq(hi, t), below_last);
            i = _mm256_sub_epi64(_mm256_add_epi64(i, down), up);
            let (lo, hi) = (gather(x, 0, i), gather(x, 1, i));
            let wrong = _mm256_or_si256(
                _mm256_and_si256(lt(t, lo), _mm256_cmpgt_epi64(i, zero)),
                _mm256_and_si256(lt_eq(hi, t), _mm256_cmpgt_epi64(self.last, i)),
            );
            if _mm256_movemask_pd(_mm256_castsi256_pd(wrong)) == 0 {
                return (i, lo, hi);
            }
            let mut at = [0.0; 4];
            _mm256_storeu_pd(at.as_mut_ptr(), t);
            let found = at.map(|t| self.s.segment(t) as i64);
            let i = _mm256_loadu_si256(found.as_ptr().cast());
            (i, gather(x, 0, i), gather(x, 1, i))
        }

        /// Value and slope at four points (in increasing order across calls or not: any
        /// points), each as [`CubicSpline::eval`] gives them, bit for bit.
        ///
        /// # Safety
        /// AVX2.
        #[inline(always)]
        pub(crate) unsafe fn eval(&self, t: __m256d) -> (__m256d, __m256d) {
            let (i, x0, x1) = self.segments(t);
            let (y, slope) = (&self.s.y[..], &self.s.slope[..]);
            let (y0, y1) = (gather(y, 0, i), gather(y, 1, i));
            let (d0, d1) = (gather(slope, 0, i), gather(slope, 1, i));
            hermite(t, [x0, x1], [y0, y1], [d0, d1])
        }
    }

    /// t < x as a lane mask.
    #[inline(always)]
    unsafe fn lt(t: __m256d, x: __m256d) -> __m256i {
        _mm256_castpd_si256(_mm256_cmp_pd::<_CMP_LT_OQ>(t, x))
    }

    /// x ≤ t as a lane mask.
    #[inline(always)]
    unsafe fn lt_eq(x: __m256d, t: __m256d) -> __m256i {
        _mm256_castpd_si256(_mm256_cmp_pd::<_CMP_LE_OQ>(x, t))
    }

    /// The cubic Hermite pieces' value and slope at `t` (the operations of
    /// [`CubicSpline::eval_lanes`], in its order).
    #[inline(always)]
    unsafe fn hermite(
        tv: __m256d,
        [x0, x1]: [__m256d; 2],
        [y0, y1]: [__m256d; 2],
        [d0, d1]: [__m256d; 2],
    ) -> (__m256d, __m256d) {
        macro_rules! c {
            ($v:expr) => {
                _mm256_set1_pd($v)
            };
        }
        macro_rules! add {
            ($a:expr, $b:expr) => {
                _mm256_add_pd($a, $b)
            };
        }
        macro_rules! sub {
            ($a:expr, $b:expr) => {
                _mm256_sub_pd($a, $b)
            };
        }
        macro_rules! mul {
            ($a:expr, $b:expr) => {
                _mm256_mul_pd($a, $b)
            };
        }
        let h = sub!(x1, x0);
        let sv = _mm256_div_pd(sub!(tv, x0), h);
        let (m0, m1) = (mul!(d0, h), mul!(d1, h));
        let s2 = mul!(sv, sv);
        let s3 = mul!(s2, sv);
        let a0 = add!(sub!(mul!(c!(2.0), s3), mul!(c!(3.0), s2)), c!(1.0));
        let b0 = add!(sub!(s3, mul!(c!(2.0), s2)), sv);
        let a1 = add!(mul!(c!(-2.0), s3), mul!(c!(3.0), s2));
        let b1 = sub!(s3, s2);
        let value = add!(
            add!(add!(mul!(a0, y0), mul!(b0, m0)), mul!(a1, y1)),
            mul!(b1, m1)
        );
        let da0 = sub!(mul!(c!(6.0), s2), mul!(c!(6.0), sv));
        let db0 = add!(sub!(mul!(c!(3.0), s2), mul!(c!(4.0), sv)), c!(1.0));
        let da1 = add!(mul!(c!(-6.0), s2), mul!(c!(6.0), sv));
        let db1 = sub!(mul!(c!(3.0), s2), mul!(c!(2.0), sv));
        let deriv = _mm256_div_pd(
            add!(
                add!(add!(mul!(da0, y0), mul!(db0, m0)), mul!(da1, y1)),
                mul!(db1, m1)
            ),
            h,
        );
        (value, deriv)
    }

    /// v[idx + off] for each lane of `idx`.
    ///
    /// # Safety
    /// AVX2, and idx + off within `v` in every lane.
    #[inline(always)]
    unsafe fn gather(v: &[f64], off: usize, idx: __m256i) -> __m256d {
        _mm256_i64gather_pd::<8>(v.as_ptr().add(off), idx)
    }
}

/// The NEON twins of [`CubicSpline::eval_lanes`] and of a sweep, for the fit grid's walk
/// (`dmp::fit`'s NEON build): each point's segment guessed from the knots' mean spacing in
/// vectors and checked against the segment's two knots, which the evaluation loads anyway (a
/// segment's pair as one load, interleaved into two lanes), then the operations of
/// `eval_lanes` in its order, two lanes to a register and without fused multiply-add, so the
/// same bits (tested in `dmp::fit` and below).
#[cfg(ccp_neon)]
pub(crate) mod neon {
    use super::CubicSpline;
    use std::arch::aarch64::*;

    /// Four points at a time, as two registers of two lanes. Each point's segment is guessed
    /// from the knots' mean spacing (a cycle recorded at a steady rate has its knots within a
    /// fraction of a spacing of the uniform grid) and checked against the guessed segment's
    /// knots; a block with a point outside its guessed segment moves that point by one knot
    /// and, if that is still not its segment, takes the search of [`CubicSpline::eval`]. So
    /// every point gets the segment `eval` gives it, whatever the knots and in any order.
    pub(crate) struct Sweep4<'a> {
        s: &'a CubicSpline,
        x0: float64x2_t,
        per_unit: float64x2_t,
        /// The last segment, len − 2, as a float (the guess's clamp) and as an integer.
        last_f: float64x2_t,
        last: uint64x2_t,
    }

    /// Two lanes' knot indices as byte offsets into an `f64` slice (shifted in the vector,
    /// once for the three slices a segment's knots are loaded from).
    #[derive(Clone, Copy)]
    struct Offsets(usize, usize);

    impl Offsets {
        /// # Safety
        /// None beyond NEON (which every AArch64 CPU has).
        #[inline(always)]
        unsafe fn of(i: uint64x2_t) -> Self {
            let bytes = vshlq_n_u64::<3>(i);
            Self(
                vgetq_lane_u64::<0>(bytes) as usize,
                vgetq_lane_u64::<1>(bytes) as usize,
            )
        }
    }

    impl<'a> Sweep4<'a> {
        /// A sweep over `s`'s segments.
        #[inline(always)]
        pub(crate) fn new(s: &'a CubicSpline) -> Self {
            let (x, n) = (&s.x, s.x.len());
            let last = n.saturating_sub(2);
            let mut per_unit = (n - 1) as f64 / (x[n - 1] - x[0]);
            if !per_unit.is_finite() {
                per_unit = 0.0;
            }
            // SAFETY: register set-ups only (NEON, which every AArch64 CPU has).
            unsafe {
                Self {
                    s,
                    x0: vdupq_n_f64(x[0]),
                    per_unit: vdupq_n_f64(per_unit),
                    last_f: vdupq_n_f64(last as f64),
                    last: vdupq_n_u64(last as u64),
                }
            }
        }

        /// The guessed segments of two points, in [0, len − 2].
        ///
        /// # Safety
        /// None beyond NEON (which every AArch64 CPU has).
        #[inline(always)]
        unsafe fn guess(&self, t: float64x2_t) -> uint64x2_t {
            let g = vmulq_f64(vsubq_f64(t, self.x0), self.per_unit);
            // FMAXNM takes 0 for a NaN; the clamped float truncates into range.
            vcvtq_u64_f64(vminnmq_f64(vmaxnmq_f64(g, vdupq_n_f64(0.0)), self.last_f))
        }

        /// Segment `i`'s knots [v[i], v[i + 1]] of two lanes, as (v[i₀], v[i₁]) and
        /// (v[i₀ + 1], v[i₁ + 1]).
        ///
        /// # Safety
        /// NEON, and i ≤ len − 2 in both lanes, `v` as long as the knots.
        #[inline(always)]
        unsafe fn knots(v: &[f64], i: uint64x2_t) -> (float64x2_t, float64x2_t) {
            Self::knots_at(v, Offsets::of(i))
        }

        /// [`Sweep4::knots`] at the byte offsets of the indices.
        ///
        /// # Safety
        /// As [`Sweep4::knots`].
        #[inline(always)]
        unsafe fn knots_at(v: &[f64], at: Offsets) -> (float64x2_t, float64x2_t) {
            let p = v.as_ptr().cast::<u8>();
            let a = vld1q_f64(p.add(at.0).cast());
            let b = vld1q_f64(p.add(at.1).cast());
            (vzip1q_f64(a, b), vzip2q_f64(a, b))
        }

        /// The lanes that may not be in their guessed segment (knots `lo`, `hi`): below x[i]
        /// or at or above x[i + 1]. Every lane outside this mask has its segment (the first
        /// and last segments, extended outside the domain, are right below x[0] and at or
        /// above x[len − 1] as well: [`Sweep4::wrong`] decides those, on the slow path).
        ///
        /// # Safety
        /// None beyond NEON (which every AArch64 CPU has).
        #[inline(always)]
        unsafe fn maybe_wrong(t: float64x2_t, (lo, hi): (float64x2_t, float64x2_t)) -> uint64x2_t {
            vorrq_u64(vcltq_f64(t, lo), vcleq_f64(hi, t))
        }

        /// The lanes whose point `t` is not in segment `i` (knots `lo`, `hi`) in `eval`'s
        /// sense: below x[i] with i > 0, or at or above x[i + 1] with i < len − 2.
        ///
        /// # Safety
        /// None beyond NEON (which every AArch64 CPU has).
        #[inline(always)]
        unsafe fn wrong(
            &self,
            t: float64x2_t,
            i: uint64x2_t,
            (lo, hi): (float64x2_t, float64x2_t),
        ) -> (uint64x2_t, uint64x2_t) {
            let down = vandq_u64(vcltq_f64(t, lo), vtstq_u64(i, i));
            let up = vandq_u64(vcleq_f64(hi, t), vcltq_u64(i, self.last));
            (down, up)
        }

        /// Value and slope at four points (any points; increasing ones at a steady spacing
        /// take the fast path), each as [`CubicSpline::eval`] gives them, bit for bit.
        ///
        /// # Safety
        /// None beyond NEON (which every AArch64 CPU has).
        #[inline(always)]
        pub(crate) unsafe fn eval(
            &self,
            t: [float64x2_t; 2],
        ) -> ([float64x2_t; 2], [float64x2_t; 2]) {
            let x = &self.s.x[..];
            let i = [self.guess(t[0]), self.guess(t[1])];
            // In bounds (here and below): every index is in [0, len − 2].
            let xs = [Self::knots(x, i[0]), Self::knots(x, i[1])];
            let any = vorrq_u64(
                Self::maybe_wrong(t[0], xs[0]),
                Self::maybe_wrong(t[1], xs[1]),
            );
            if vmaxvq_u32(vreinterpretq_u32_u64(any)) != 0 {
                // Only the points go on (the slow path guesses again): nothing of the fast
                // path stays live into it.
                return self.eval_repaired(t[0], t[1]);
            }
            self.eval_at(t, i, xs)
        }

        /// The four points' values and slopes from their segments and the segments' knots.
        ///
        /// # Safety
        /// NEON, and every index in [0, len − 2].
        #[inline(always)]
        unsafe fn eval_at(
            &self,
            t: [float64x2_t; 2],
            i: [uint64x2_t; 2],
            xs: [(float64x2_t, float64x2_t); 2],
        ) -> ([float64x2_t; 2], [float64x2_t; 2]) {
            let lo = self.pair(t[0], i[0], xs[0]);
            let hi = self.pair(t[1], i[1], xs[1]);
            ([lo.0, hi.0], [lo.1, hi.1])
        }

        /// The slow path of [`Sweep4::eval`], out of the fast path's way: the lanes not in
        /// their segment in `eval`'s sense moved by one knot (a mask is all ones, −1:
        /// i + down − up, within [0, len − 2] by the masks), checked again, and a block
        /// still wrong searched as `eval` searches.
        ///
        /// # Safety
        /// None beyond NEON (which every AArch64 CPU has).
        #[inline(always)]
        unsafe fn eval_repaired(
            &self,
            t0: float64x2_t,
            t1: float64x2_t,
        ) -> ([float64x2_t; 2], [float64x2_t; 2]) {
            let (t, x) = ([t0, t1], &self.s.x[..]);
            let mut i = [self.guess(t[0]), self.guess(t[1])];
            let mut xs = [Self::knots(x, i[0]), Self::knots(x, i[1])];
            let mut still = vdupq_n_u64(0);
            for h in 0..2 {
                let (down, up) = self.wrong(t[h], i[h], xs[h]);
                i[h] = vsubq_u64(vaddq_u64(i[h], down), up);
                xs[h] = Self::knots(x, i[h]);
                let (d, u) = self.wrong(t[h], i[h], xs[h]);
                still = vorrq_u64(still, vorrq_u64(d, u));
            }
            if vmaxvq_u32(vreinterpretq_u32_u64(still)) != 0 {
                for h in 0..2 {
                    let found = [
                        self.s.segment(vgetq_lane_f64::<0>(t[h])) as u64,
                        self.s.segment(vgetq_lane_f64::<1>(t[h])) as u64,
                    ];
                    i[h] = vld1q_u64(found.as_ptr());
                    xs[h] = Self::knots(x, i[h]);
                }
            }
            self.eval_at(t, i, xs)
        }

        /// Value and slope at two points of segments `i`, whose knots are `xs`.
        ///
        /// # Safety
        /// NEON, and i ≤ len − 2 in both lanes.
        #[inline(always)]
        unsafe fn pair(
            &self,
            t: float64x2_t,
            i: uint64x2_t,
            (x0, x1): (float64x2_t, float64x2_t),
        ) -> (float64x2_t, float64x2_t) {
            let (s, at) = (self.s, Offsets::of(i));
            let (y0, y1) = Self::knots_at(&s.y, at);
            let (d0, d1) = Self::knots_at(&s.slope, at);
            hermite(t, [x0, x1], [y0, y1], [d0, d1])
        }
    }

    /// The cubic Hermite pieces' value and slope at `t` (the operations of
    /// [`CubicSpline::eval_lanes`], in its order).
    ///
    /// # Safety
    /// None beyond NEON (which every AArch64 CPU has).
    #[inline(always)]
    unsafe fn hermite(
        tv: float64x2_t,
        [x0, x1]: [float64x2_t; 2],
        [y0, y1]: [float64x2_t; 2],
        [d0, d1]: [float64x2_t; 2],
    ) -> (float64x2_t, float64x2_t) {
        let c = vdupq_n_f64;
        let (add, sub, mul) = (vaddq_f64, vsubq_f64, vmulq_f64);
        let h = sub(x1, x0);
        let sv = vdivq_f64(sub(tv, x0), h);
        let (m0, m1) = (mul(d0, h), mul(d1, h));
        let s2 = mul(sv, sv);
        let s3 = mul(s2, sv);
        let a0 = add(sub(mul(c(2.0), s3), mul(c(3.0), s2)), c(1.0));
        let b0 = add(sub(s3, mul(c(2.0), s2)), sv);
        let a1 = add(mul(c(-2.0), s3), mul(c(3.0), s2));
        let b1 = sub(s3, s2);
        let value = add(add(add(mul(a0, y0), mul(b0, m0)), mul(a1, y1)), mul(b1, m1));
        let da0 = sub(mul(c(6.0), s2), mul(c(6.0), sv));
        let db0 = add(sub(mul(c(3.0), s2), mul(c(4.0), sv)), c(1.0));
        let da1 = add(mul(c(-6.0), s2), mul(c(6.0), sv));
        let db1 = sub(mul(c(3.0), s2), mul(c(2.0), sv));
        let deriv = vdivq_f64(
            add(
                add(add(mul(da0, y0), mul(db0, m0)), mul(da1, y1)),
                mul(db1, m1),
            ),
            h,
        );
        (value, deriv)
    }
}

/// A not-a-knot spline built one sample at a time, for a controller that refits at every heel
/// strike: each [`SplineBuilder::push`] forms the new interior row of the tridiagonal system
/// and eliminates it at once (O(1), allocation-free within the capacity), so that
/// [`SplineBuilder::finish`] only forms the last row and back-substitutes. The operations, and
/// their order, are those of [`CubicSpline::refit`] (row by row, the same Thomas elimination),
/// so the two give bit-identical splines (tested below).
#[derive(Debug, Clone, Default)]
pub struct SplineBuilder {
    spline: CubicSpline,
    /// Samples the buffers were reserved for.
    capacity: usize,
    /// The first sample that did not increase, if any.
    not_increasing: Option<usize>,
    /// [`SplineBuilder::finish`] solved the system: the next push starts a new curve.
    finished: bool,
}

impl SplineBuilder {
    /// An empty builder with room for `samples` samples.
    pub fn with_capacity(samples: usize) -> Self {
        let mut b = Self::default();
        b.spline.reserve(samples);
        b.capacity = samples;
        b
    }

    /// Samples pushed since the last [`SplineBuilder::clear`].
    pub fn len(&self) -> usize {
        self.spline.x.len()
    }

    /// No sample pushed yet.
    pub fn is_empty(&self) -> bool {
        self.spline.x.is_empty()
    }

    /// Samples the buffers were reserved for (more grow them).
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// The last sample's value.
    pub fn last_y(&self) -> Option<f64> {
        self.spline.y.last().copied()
    }

    /// Forgets every sample (keeps the buffers).
    pub fn clear(&mut self) {
        let s = &mut self.spline;
        let w = &mut s.scratch;
        for v in [
            &mut s.x,
            &mut s.y,
            &mut s.slope,
            &mut w.dx,
            &mut w.secant,
            &mut w.sub,
            &mut w.diag,
            &mut w.sup,
        ] {
            v.clear();
        }
        self.not_increasing = None;
        self.finished = false;
    }

    /// Appends the sample (x, y) and eliminates the row it completes. Allocates only beyond
    /// the capacity. After a [`SplineBuilder::finish`] it starts a new curve, as after
    /// [`SplineBuilder::clear`].
    pub fn push(&mut self, x: f64, y: f64) {
        if self.finished {
            self.clear();
        }
        let s = &mut self.spline;
        let j = s.x.len();
        s.x.push(x);
        s.y.push(y);
        if j == 0 {
            return;
        }
        if !(x > s.x[j - 1]) && self.not_increasing.is_none() {
            self.not_increasing = Some(j);
        }
        let w = &mut s.scratch;
        w.dx.push(x - s.x[j - 1]);
        w.secant.push((y - s.y[j - 1]) / w.dx[j - 1]);
        if j < 2 {
            return;
        }
        let (dx, secant) = (&w.dx, &w.secant);
        if j == 2 {
            // Row 0, the not-a-knot condition at the start (as in `not_a_knot_slopes`).
            let d = s.x[2] - s.x[0];
            w.diag.push(dx[1]);
            w.sup.push(d);
            s.slope
                .push(((dx[0] + 2.0 * d) * dx[1] * secant[0] + dx[0] * dx[0] * secant[1]) / d);
        }
        // Interior row i = j − 1, eliminated with row i − 1 (`solve_tridiagonal`'s forward
        // sweep).
        let i = j - 1;
        let sub = dx[i];
        let mut diag = 2.0 * (dx[i - 1] + dx[i]);
        let mut rhs = 3.0 * (dx[i] * secant[i - 1] + dx[i - 1] * secant[i]);
        let m = sub / w.diag[i - 1];
        diag -= m * w.sup[i - 1];
        rhs -= m * s.slope[i - 1];
        w.diag.push(diag);
        w.sup.push(dx[i - 1]);
        s.slope.push(rhs);
    }

    /// The spline through every sample pushed: the last row of the system and the back
    /// substitution, O(samples) but a few operations per sample. Bit-identical to
    /// [`CubicSpline::not_a_knot`] of the same samples, errors included.
    pub fn finish(&mut self) -> Result<&CubicSpline, SplineError> {
        let n = self.len();
        if self.finished {
            return Ok(&self.spline);
        }
        if n < 2 {
            return Err(SplineError::TooFewSamples(n));
        }
        if let Some(i) = self.not_increasing {
            return Err(SplineError::NotIncreasing(i));
        }
        let s = &mut self.spline;
        let w = &mut s.scratch;
        let (x, dx, secant) = (&s.x, &w.dx, &w.secant);
        match n {
            2 => {
                s.slope.clear();
                s.slope.extend([secant[0]; 2]);
            }
            3 => {
                s.slope.clear();
                s.slope.extend(parabola_slopes(x, dx, secant));
            }
            _ => {
                let d = x[n - 1] - x[n - 3];
                let mut diag = dx[n - 3];
                let mut rhs = (dx[n - 2] * dx[n - 2] * secant[n - 3]
                    + (2.0 * d + dx[n - 2]) * dx[n - 3] * secant[n - 2])
                    / d;
                let m = d / w.diag[n - 2];
                diag -= m * w.sup[n - 2];
                rhs -= m * s.slope[n - 2];
                w.diag.push(diag);
                w.sup.push(0.0);
                s.slope.push(rhs);
                back_substitute(&w.diag, &w.sup, &mut s.slope);
            }
        }
        self.finished = true;
        Ok(&self.spline)
    }
}

fn parabola_slopes(x: &[f64], dx: &[f64], secant: &[f64]) -> [f64; 3] {
    // The parabola through three points: its second derivative is constant.
    let curvature = (secant[1] - secant[0]) / (x[2] - x[0]);
    [
        secant[0] - curvature * dx[0],
        secant[0] + curvature * dx[0],
        secant[1] + curvature * dx[1],
    ]
}

/// The knot slopes of the not-a-knot spline, into `rhs` (empty on entry).
fn not_a_knot_slopes(x: &[f64], w: &mut Scratch, rhs: &mut Vec<f64>) {
    let n = x.len();
    let (dx, secant) = (&w.dx, &w.secant);
    for v in [&mut w.sub, &mut w.diag, &mut w.sup] {
        v.clear();
        v.resize(n, 0.0);
    }
    rhs.resize(n, 0.0);
    let (sub, diag, sup) = (&mut w.sub, &mut w.diag, &mut w.sup);
    let d = x[2] - x[0];
    diag[0] = dx[1];
    sup[0] = d;
    rhs[0] = ((dx[0] + 2.0 * d) * dx[1] * secant[0] + dx[0] * dx[0] * secant[1]) / d;
    for i in 1..n - 1 {
        sub[i] = dx[i];
        diag[i] = 2.0 * (dx[i - 1] + dx[i]);
        sup[i] = dx[i - 1];
        rhs[i] = 3.0 * (dx[i] * secant[i - 1] + dx[i - 1] * secant[i]);
    }
    let d = x[n - 1] - x[n - 3];
    sub[n - 1] = d;
    diag[n - 1] = dx[n - 3];
    rhs[n - 1] = (dx[n - 2] * dx[n - 2] * secant[n - 3]
        + (2.0 * d + dx[n - 2]) * dx[n - 3] * secant[n - 2])
        / d;
    solve_tridiagonal(sub, diag, sup, rhs);
}

/// Thomas algorithm; the solution replaces `rhs`. The not-a-knot system is not diagonally
/// dominant in its first and last row, but elimination of it is stable for any increasing
/// knots (the pivots stay positive), which the tests exercise on non-uniform grids.
fn solve_tridiagonal(sub: &[f64], diag: &mut [f64], sup: &[f64], rhs: &mut [f64]) {
    let n = diag.len();
    for i in 1..n {
        let m = sub[i] / diag[i - 1];
        diag[i] -= m * sup[i - 1];
        rhs[i] -= m * rhs[i - 1];
    }
    back_substitute(diag, sup, rhs);
}

/// The second half of the Thomas algorithm, on the eliminated system.
fn back_substitute(diag: &[f64], sup: &[f64], rhs: &mut [f64]) {
    let n = diag.len();
    assert!(n > 0 && sup.len() >= n && rhs.len() >= n);
    let mut next = rhs[n - 1] / diag[n - 1];
    rhs[n - 1] = next;
    // Rows i = n − 2 down to 0, four a step (the loads in pairs): each row's operations
    // as rhs[i] = (rhs[i] − sup[i] rhs[i + 1]) / diag[i].
    let (d, s, r) = (diag.as_ptr(), sup.as_ptr(), rhs.as_mut_ptr());
    let mut i = n - 1;
    // SAFETY: every index is below n − 1, within the three slices (checked above).
    unsafe {
        let row = |i: usize, next: f64| -> f64 {
            let v = (*r.add(i) - *s.add(i) * next) / *d.add(i);
            *r.add(i) = v;
            v
        };
        while i >= 4 {
            i -= 4;
            next = row(i + 3, next);
            next = row(i + 2, next);
            next = row(i + 1, next);
            next = row(i, next);
        }
        while i > 0 {
            i -= 1;
            next = row(i, next);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ends_evaluate_exactly_as_single_evaluations() {
        let bits = |v: (f64, f64)| (v.0.to_bits(), v.1.to_bits());
        let knots: [&[f64]; 3] = [
            &[0.0, 0.1, 0.35, 0.4, 0.8, 1.3, 1.31, 2.0],
            &[0.5, 1.5],
            &[0.0, 0.2, 1.0],
        ];
        for x in knots {
            let y: Vec<f64> = x.iter().map(|t| (3.0 * t).sin()).collect();
            let s = CubicSpline::not_a_knot(x, &y).unwrap();
            let (first, last) = s.eval_ends();
            assert_eq!(bits(first), bits(s.eval(x[0])), "{x:?}");
            assert_eq!(bits(last), bits(s.eval(x[x.len() - 1])), "{x:?}");
        }
    }

    #[test]
    fn a_sweep_evaluates_exactly_as_single_evaluations() {
        let x = [0.0, 0.1, 0.35, 0.4, 0.8, 1.3, 1.31, 2.0];
        let y = [0.3, -0.2, 0.5, 0.1, 0.9, -0.4, 0.0, 0.7];
        let s = CubicSpline::not_a_knot(&x, &y).unwrap();
        let mut cursor = 0;
        // Before, inside (on and between knots) and after the domain, then a step back.
        for t in [-0.5, 0.0, 0.05, 0.1, 0.37, 1.3, 1.305, 2.0, 2.5, 0.2] {
            assert_eq!(s.eval_sweep(t, &mut cursor), s.eval(t), "t = {t}");
        }
    }

    #[test]
    fn a_sweep_of_four_lanes_is_bit_identical_to_single_evaluations() {
        let x: Vec<f64> = (0..60)
            .map(|i| 0.01 * i as f64 + 1e-3 * (i as f64).sin())
            .collect();
        let y: Vec<f64> = (0..60).map(|i| (i as f64 * 0.2).sin()).collect();
        let s = CubicSpline::not_a_knot(&x, &y).unwrap();
        let bits = |v: (f64, f64)| (v.0.to_bits(), v.1.to_bits());
        let mut cursor = 0;
        // Several points in one segment, points on knots, and past the end.
        let t: Vec<f64> = (0..64).map(|k| -0.002 + k as f64 * 0.0097).collect();
        for block in t.chunks_exact(4) {
            let (v, d) = s.eval_sweep_lanes([block[0], block[1], block[2], block[3]], &mut cursor);
            for l in 0..4 {
                assert_eq!(
                    bits((v[l], d[l])),
                    bits(s.eval(block[l])),
                    "t = {}",
                    block[l]
                );
            }
        }
    }

    /// The NEON sweep (AArch64; run under qemu by `make test-aarch64`) against `eval`.
    #[cfg(ccp_neon)]
    #[test]
    fn the_neon_sweep_is_bit_identical_to_single_evaluations() {
        // The sweep's three paths: knots near the uniform grid (the guess right, or off by
        // one knot near a knot: moved), one knot far off it (moved, or off by more than one:
        // searched) and quadratically spaced knots (searched).
        let jittered: Vec<f64> = (0..60)
            .map(|i| 0.01 * i as f64 + 1e-3 * (i as f64).sin())
            .collect();
        let mut shifted: Vec<f64> = (0..60).map(|i| 0.01 * i as f64).collect();
        shifted[30] += 0.0085;
        shifted[31] += 0.0088;
        let quadratic: Vec<f64> = (0..60).map(|i| 0.6 * (i as f64 / 59.0).powi(2)).collect();
        for x in [jittered, shifted, quadratic] {
            let y: Vec<f64> = (0..60).map(|i| (i as f64 * 0.2).sin()).collect();
            let s = CubicSpline::not_a_knot(&x, &y).unwrap();
            neon_sweep_matches(&s);
        }
    }

    /// The NEON sweep of `s` at points before, across and past its knots against `eval`.
    #[cfg(ccp_neon)]
    fn neon_sweep_matches(s: &CubicSpline) {
        use std::arch::aarch64::*;
        let bits = |v: (f64, f64)| (v.0.to_bits(), v.1.to_bits());
        let sweep = neon::Sweep4::new(s);
        // Several points in one segment, points on knots, before the start and past the end.
        let t: Vec<f64> = (0..64).map(|k| -0.002 + k as f64 * 0.0097).collect();
        for block in t.chunks_exact(4) {
            // SAFETY: loads of two values from a block of four.
            let tv = unsafe { [vld1q_f64(block.as_ptr()), vld1q_f64(block.as_ptr().add(2))] };
            // SAFETY: NEON, which every AArch64 CPU has.
            let (v, d) = unsafe { sweep.eval(tv) };
            let mut got = [0.0; 8];
            // SAFETY: stores of two values each into an array of eight.
            unsafe {
                vst1q_f64(got.as_mut_ptr(), v[0]);
                vst1q_f64(got.as_mut_ptr().add(2), v[1]);
                vst1q_f64(got.as_mut_ptr().add(4), d[0]);
                vst1q_f64(got.as_mut_ptr().add(6), d[1]);
            }
            for l in 0..4 {
                assert_eq!(
                    bits((got[l], got[4 + l])),
                    bits(s.eval(block[l])),
                    "t = {}",
                    block[l]
                );
            }
        }
    }

    #[test]
    fn reproduces_a_cubic_exactly_on_a_nonuniform_grid() {
        // Not-a-knot splines reproduce every cubic polynomial exactly.
        let x = [0.0, 0.1, 0.35, 0.4, 0.8, 1.3, 1.31, 2.0];
        let p = |t: f64| 1.0 - 2.0 * t + 0.5 * t * t - 0.7 * t * t * t;
        let dp = |t: f64| -2.0 + t - 2.1 * t * t;
        let ddp = |t: f64| 1.0 - 4.2 * t;
        let y: Vec<f64> = x.iter().map(|&t| p(t)).collect();
        let s = CubicSpline::not_a_knot(&x, &y).unwrap();
        for k in 0..=200 {
            let t = 2.0 * k as f64 / 200.0;
            let (v, d) = s.eval(t);
            assert!((v - p(t)).abs() < 1e-11, "value at {t}: {v} vs {}", p(t));
            assert!((d - dp(t)).abs() < 1e-9, "slope at {t}: {d} vs {}", dp(t));
            let (_, _, dd) = s.eval2(t);
            assert!(
                (dd - ddp(t)).abs() < 1e-7,
                "curvature at {t}: {dd} vs {}",
                ddp(t)
            );
        }
    }

    #[test]
    fn three_points_give_the_parabola_and_two_a_line() {
        let s = CubicSpline::not_a_knot(&[0.0, 1.0, 3.0], &[1.0, 2.0, 10.0]).unwrap();
        // y = 1 + 0*t + t^2 ... solve: a + b + c = 2, a + 3b + 9c = 10, a = 1 → c = 1, b = 0.
        let (v, d) = s.eval(2.0);
        assert!((v - 5.0).abs() < 1e-12 && (d - 4.0).abs() < 1e-12);
        let l = CubicSpline::not_a_knot(&[0.0, 2.0], &[1.0, 5.0]).unwrap();
        assert_eq!(l.eval(1.0), (3.0, 2.0));
    }

    /// The slopes of a spline, bit for bit.
    fn slope_bits(s: &CubicSpline) -> Vec<u64> {
        s.slope.iter().map(|v| v.to_bits()).collect()
    }

    #[test]
    fn a_spline_built_sample_by_sample_is_bit_identical_to_the_batch_one() {
        let mut b = SplineBuilder::with_capacity(8);
        for n in [2, 3, 4, 5, 9, 40, 1101] {
            // Non-uniform knots (as a controller's accumulated tick times) and a rough curve.
            let x: Vec<f64> = (0..n)
                .map(|i| 0.001 * i as f64 + 1e-4 * (i as f64 * 0.7).sin())
                .collect();
            let y: Vec<f64> = (0..n)
                .map(|i| (i as f64 * 0.05).sin() + 0.01 * (i as f64 * 3.1).cos())
                .collect();
            let batch = CubicSpline::not_a_knot(&x, &y).unwrap();
            for (&xi, &yi) in x.iter().zip(&y) {
                b.push(xi, yi);
            }
            assert_eq!(b.len(), n);
            let built = b.finish().unwrap().clone();
            assert_eq!(slope_bits(&built), slope_bits(&batch), "{n} samples");
            assert_eq!((built.x.clone(), built.y.clone()), (batch.x, batch.y));
            // A finished curve is over: the next push starts another (as after a clear).
            b.push(0.0, 1.0);
            assert_eq!(b.len(), 1);
            b.clear();
        }
    }

    #[test]
    fn the_builder_refuses_what_the_batch_spline_refuses() {
        let mut b = SplineBuilder::default();
        b.push(0.0, 0.0);
        assert_eq!(b.finish().unwrap_err(), SplineError::TooFewSamples(1));
        for x in [1.0, 1.0, 2.0, 3.0] {
            b.push(x, 0.0);
        }
        assert_eq!(b.finish().unwrap_err(), SplineError::NotIncreasing(2));
        b.clear();
        for x in [0.0, f64::NAN, 1.0, 2.0] {
            b.push(x, 0.0);
        }
        assert_eq!(b.finish().unwrap_err(), SplineError::NotIncreasing(1));
    }

    #[test]
    fn refuses_bad_abscissae() {
        assert_eq!(
            CubicSpline::not_a_knot(&[0.0, 1.0, 1.0], &[0.0; 3]).unwrap_err(),
            SplineError::NotIncreasing(2)
        );
        assert_eq!(
            CubicSpline::not_a_knot(&[0.0, f64::NAN], &[0.0; 2]).unwrap_err(),
            SplineError::NotIncreasing(1)
        );
        assert_eq!(
            CubicSpline::not_a_knot(&[0.0], &[0.0]).unwrap_err(),
            SplineError::TooFewSamples(1)
        );
    }
}
