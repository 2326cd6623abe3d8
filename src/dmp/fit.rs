//! Learning the kernel weights w_i from a demonstrated cycle (imitation learning, Sec. II-A1).
//!
//! # Forcing targets
//! With the forcing term in the velocity equation (2), the target is f_d(t) = τ ẏ_d(t) − z(t),
//! where z(t) is eq (1) integrated along the demonstration y_d from z(0) = 0. No acceleration of
//! the (noisy, coarsely sampled) demonstration is needed, only its velocity. The demonstration is
//! interpolated by a not-a-knot cubic spline ([`crate::numeric::spline`]) and resampled at
//! [`FIT_GRID_STEPS`] equal steps of its cycle; z is integrated exactly on that grid (first-order
//! hold on y). The start is y₀ = y_d(0), the goal g = y_d(τ), the period τ the cycle's duration.
//!
//! # Solvers
//! - [`Solver::Lwr`], the paper's locally weighted regression (the paper's ref. 27): each weight is fitted on its
//!   own, w_i = Σ_t Ψ_i x f_d / Σ_t Ψ_i x² (Schaal & Atkeson 1998; Ijspeert et al. 2013, eq 2.14).
//!   It ignores that neighbouring kernels overlap, so it blurs the target.
//! - [`Solver::Ls`], global least squares over the same normalised features φ_i = Ψ_i x / ΣΨ:
//!   min ‖Φ w − f_d‖² + δ‖w‖², with a ridge δ = 10⁻¹⁰ · tr(ΦᵀΦ)/N that only guards the
//!   conditioning. Same kernels, same primitive, only the weights differ; the more accurate
//!   (see the README's measured table), hence the default.
//! - Both batch solvers evaluate each grid point's kernels only within their windows and with
//!   the inlined exponential of [`Kernels::forcing`]; the weights agree with the plain
//!   algorithm (every kernel, `f64::exp`, dense normal equations) to 10⁻¹² of the largest
//!   weight on every shipped curve at N = 10, 25, 50 (test
//!   `the_fast_batch_fits_are_the_plain_ones_to_1e_12`; docs/performance.md, "Fitting").
//!   Their sums are formed by groups of four kernels (`dmp::batch`), bit for bit those of the
//!   point-by-point formulation.
//! - [`Rls`], recursive least squares over the same features, fed one cycle at a time: the
//!   incremental fit that refits the primitive after every observed gait cycle. With forgetting
//!   factor 1 it converges to the batch least-squares fit of all cycles seen.

use super::{positive, Dmp, DmpError, DmpParams, Integrator, Kernels};
use crate::numeric::cholesky;
use crate::numeric::spline::{CubicSpline, SplineBuilder};
use nalgebra::{DMatrix, DVector};

/// Steps of the grid on which a demonstrated cycle is resampled for fitting.
pub const FIT_GRID_STEPS: usize = 1000;

/// Largest integration step when a fit is checked against its demonstration, s (1 kHz).
pub const CHECK_DT_S: f64 = 0.001;

/// Prior precision of [`Rls`]: P₀ = I/δ₀.
pub const RLS_PRIOR: f64 = 1e-6;

/// Which regression turns forcing targets into weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Solver {
    /// Per-kernel locally weighted regression, as in the paper.
    Lwr,
    /// Global (ridge-guarded) least squares over the normalised features.
    #[default]
    Ls,
}

impl Solver {
    /// The name used on the command line and in artifacts.
    pub fn name(self) -> &'static str {
        match self {
            Solver::Lwr => "lwr",
            Solver::Ls => "ls",
        }
    }
}

/// How to fit: constants, kernels and solver.
#[derive(Debug, Clone)]
pub struct FitOptions {
    /// α_z, β_z, α_x.
    pub params: DmpParams,
    /// The kernels (centres and widths).
    pub kernels: Kernels,
    /// The regression.
    pub solver: Solver,
}

/// A demonstrated cycle resampled for fitting: phase and forcing target on a uniform grid.
#[derive(Debug, Clone, Default)]
pub struct ForcingTargets {
    /// Phase x at each grid point.
    pub phase: Vec<f64>,
    /// f_d at each grid point.
    pub target: Vec<f64>,
    /// y_d(0), rad.
    pub start_rad: f64,
    /// y_d(τ), rad.
    pub goal_rad: f64,
    /// τ, s.
    pub period_s: f64,
}

impl ForcingTargets {
    /// Targets of one cycle sampled at `times_s` (increasing; the cycle runs from the first time
    /// to the last) with angles `y_rad`.
    pub fn from_cycle(
        params: &DmpParams,
        times_s: &[f64],
        y_rad: &[f64],
    ) -> Result<Self, DmpError> {
        let mut targets = Self::default();
        targets.refill(params, &mut CubicSpline::default(), times_s, y_rad)?;
        Ok(targets)
    }

    /// [`ForcingTargets::from_cycle`] into these buffers, with `spline` as the spline's
    /// workspace: no allocation once the buffers have grown to the grid and the longest cycle.
    pub fn refill(
        &mut self,
        params: &DmpParams,
        spline: &mut CubicSpline,
        times_s: &[f64],
        y_rad: &[f64],
    ) -> Result<(), DmpError> {
        params.validate()?;
        spline.refit(times_s, y_rad).map_err(spline_error)?;
        self.phase.clear();
        self.phase
            .extend((0..=FIT_GRID_STEPS).map(|k| grid_phase(params, k)));
        self.target.resize(FIT_GRID_STEPS + 1, 0.0);
        (self.start_rad, self.goal_rad, self.period_s) =
            walk_grid(params, spline, &mut self.target)?;
        Ok(())
    }
}

/// The phase at grid point k: exp(−α_x t/τ) with t/τ = k/M formed exactly, so that every
/// cycle has the same grid phases.
fn grid_phase(params: &DmpParams, k: usize) -> f64 {
    (-params.alpha_x * (k as f64 / FIT_GRID_STEPS as f64)).exp()
}

/// A spline's refusal as the fit's error.
fn spline_error(e: crate::numeric::spline::SplineError) -> DmpError {
    match e {
        crate::numeric::spline::SplineError::TooFewSamples(n) => DmpError::TooFewSamples {
            samples: n,
            kernels: 2,
        },
        _ => DmpError::Singular("sample times must increase strictly"),
    }
}

/// Grid points whose spline values are computed side by side in [`walk_grid`].
const GRID_LANES: usize = 4;

/// The forcing targets f_d at the [`FIT_GRID_STEPS`] + 1 points of the fit grid of the cycle
/// `spline` describes, in order, into `out` (that long); returns (start, goal, period).
///
/// The spline is evaluated [`GRID_LANES`] grid points at a time
/// ([`CubicSpline::eval_sweep_lanes`]: the same operations lane by lane, so that the compiler
/// can put them side by side in vector registers), then z is integrated and f_d formed point
/// by point: every value is the same bits as point-by-point evaluation. On x86-64 with AVX2
/// the walk runs in intrinsics (`avx2::walk_grid`, the same operations again), on AArch64 in
/// NEON intrinsics (`neon::walk_grid`).
fn walk_grid(
    params: &DmpParams,
    spline: &CubicSpline,
    out: &mut [f64],
) -> Result<(f64, f64, f64), DmpError> {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, the only requirement of the AVX2 build.
        return unsafe { avx2::walk_grid(params, spline, out) };
    }
    #[cfg(ccp_neon)]
    {
        // SAFETY: every AArch64 CPU has NEON, the only requirement of the NEON build.
        unsafe { neon::walk_grid(params, spline, out) }
    }
    #[cfg(not(ccp_neon))]
    {
        walk_grid_portable(params, spline, out)
    }
}

/// The constants of a walk over the fit grid of the cycle a spline describes.
struct GridWalk {
    t0: f64,
    tau: f64,
    start: f64,
    /// The spline's slope at t0 (`eval(t0)`'s: the AVX2 and NEON walks' first point).
    #[cfg_attr(not(any(target_arch = "x86_64", ccp_neon)), allow(dead_code))]
    start_slope: f64,
    goal: f64,
    /// The grid step, s.
    h: f64,
    /// z' = −a z + a β_z (g − y), integrated exactly over a step with y linear across it:
    /// z ← e z + g0 v_prev + g1 (v − v_prev), v = a β_z (g − y).
    e: f64,
    g0: f64,
    g1: f64,
    /// a β_z.
    drive_gain: f64,
}

impl GridWalk {
    fn new(params: &DmpParams, spline: &CubicSpline) -> Result<Self, DmpError> {
        let (t0, t1) = spline.domain();
        let tau = positive("period", t1 - t0)?;
        let ((start, start_slope), (goal, _)) = spline.eval_ends();
        let h = tau / FIT_GRID_STEPS as f64;
        let a = params.alpha_z / tau;
        let e = (-a * h).exp();
        let g0 = (1.0 - e) / a;
        let g1 = g0 - (1.0 - e * (1.0 + a * h)) / (a * a * h);
        Ok(Self {
            t0,
            tau,
            start,
            start_slope,
            goal,
            h,
            e,
            g0,
            g1,
            drive_gain: a * params.beta_z,
        })
    }

    /// a β_z (g − y).
    fn drive(&self, y: f64) -> f64 {
        self.drive_gain * (self.goal - y)
    }
}

/// [`walk_grid`] for any CPU.
#[cfg_attr(ccp_neon, allow(dead_code))]
fn walk_grid_portable(
    params: &DmpParams,
    spline: &CubicSpline,
    out: &mut [f64],
) -> Result<(f64, f64, f64), DmpError> {
    let g = GridWalk::new(params, spline)?;
    let mut z = 0.0;
    let mut prev_v = g.drive(g.start);
    let mut cursor = 0;
    let mut target = |k: usize, y: f64, dy: f64| {
        if k > 0 {
            let v = g.drive(y);
            z = g.e * z + g.g0 * prev_v + g.g1 * (v - prev_v);
            prev_v = v;
        }
        g.tau * dy - z
    };
    let out = &mut out[..=FIT_GRID_STEPS];
    let blocks = out.len() / GRID_LANES;
    for (b, block) in out.chunks_exact_mut(GRID_LANES).enumerate() {
        let k0 = b * GRID_LANES;
        let t: [f64; GRID_LANES] = std::array::from_fn(|l| g.t0 + (k0 + l) as f64 * g.h);
        let (y, dy) = spline.eval_sweep_lanes(t, &mut cursor);
        for (l, f) in block.iter_mut().enumerate() {
            *f = target(k0 + l, y[l], dy[l]);
        }
    }
    let tail = blocks * GRID_LANES;
    for (k, f) in out.iter_mut().enumerate().skip(tail) {
        let (y, dy) = spline.eval_sweep(g.t0 + k as f64 * g.h, &mut cursor);
        *f = target(k, y, dy);
    }
    Ok((g.start, g.goal, g.tau))
}

/// Fits a primitive to one demonstrated cycle ([`Fitter::new`], then [`Fitter::fit`]; to fit
/// several cycles or joints with the same options, keep the [`Fitter`]).
pub fn fit(opts: &FitOptions, times_s: &[f64], y_rad: &[f64]) -> Result<Dmp, DmpError> {
    check_samples(opts, times_s)?;
    Fitter::new(opts)?.fit(times_s, y_rad)
}

/// At least as many samples as kernels.
fn check_samples(opts: &FitOptions, times_s: &[f64]) -> Result<(), DmpError> {
    let n = opts.kernels.len();
    if times_s.len() < n {
        return Err(DmpError::TooFewSamples {
            samples: times_s.len(),
            kernels: n,
        });
    }
    Ok(())
}

/// A batch fit's work on the fit grid that does not depend on the demonstration, done once
/// for a set of [`FitOptions`]: the grid's phases exp(−α_x k/M) (the grid is uniform in t/τ,
/// so they are the same for every cycle) and, for least squares, the features of every grid
/// point by group and ΦᵀΦ with its ridge; for LWR, the products ψ x of every kernel's points
/// and the denominators Σ ψ x². A fit then resamples its demonstration on the grid and forms
/// Φᵀf (or the LWR numerators) and solves: the same operations in the same order as a fit
/// from scratch, so the same weights, bit for bit (tested), for about a tenth of the
/// instructions (docs/performance.md, "Fitting"). `fit-dmp` and `run` fit every joint of a
/// demonstration with one.
#[derive(Debug, Clone)]
pub struct Fitter {
    opts: FitOptions,
    grid: GridFit,
    /// The spline's workspace and the targets of the last fit.
    spline: CubicSpline,
    targets: Vec<f64>,
}

/// The solver's part of a [`Fitter`].
#[derive(Debug, Clone)]
enum GridFit {
    Ls(super::batch::LsGrid),
    Lwr(super::batch::LwrGrid),
}

impl Fitter {
    /// The grid's work for `opts` (about as much as one fit from scratch).
    pub fn new(opts: &FitOptions) -> Result<Self, DmpError> {
        opts.params.validate()?;
        let phases: Vec<f64> = (0..=FIT_GRID_STEPS)
            .map(|k| grid_phase(&opts.params, k))
            .collect();
        let grid = match opts.solver {
            Solver::Ls => GridFit::Ls(super::batch::LsGrid::new(&opts.kernels, &phases)),
            Solver::Lwr => GridFit::Lwr(super::batch::LwrGrid::new(&opts.kernels, &phases)),
        };
        Ok(Self {
            opts: opts.clone(),
            grid,
            spline: CubicSpline::default(),
            targets: vec![0.0; FIT_GRID_STEPS + 1],
        })
    }

    /// The options this fitter fits with.
    pub fn options(&self) -> &FitOptions {
        &self.opts
    }

    /// Fits a primitive to one demonstrated cycle: the same primitive as [`fit`].
    pub fn fit(&mut self, times_s: &[f64], y_rad: &[f64]) -> Result<Dmp, DmpError> {
        check_samples(&self.opts, times_s)?;
        self.spline.refit(times_s, y_rad).map_err(spline_error)?;
        let (start, goal, tau) = walk_grid(&self.opts.params, &self.spline, &mut self.targets)?;
        let w = match &mut self.grid {
            GridFit::Ls(grid) => grid.solve(&self.targets, None)?,
            GridFit::Lwr(grid) => grid.solve(&self.targets),
        };
        Dmp::new(
            self.opts.params,
            self.opts.kernels.clone(),
            w,
            start,
            goal,
            tau,
        )
    }
}

/// Per-kernel locally weighted regression: w_i = Σ Ψ_i x f / Σ Ψ_i x², over the grid points
/// within each kernel's window (h (x − c)² ≤ 40: activations below e^−40 ≈ 4·10⁻¹⁸ of the
/// kernel's peak are left out), the activations from the inlined exponential, four kernels
/// side by side (`dmp::batch`). A kernel without a grid point in its window gets the sums over
/// every point (with `f64::exp`), as before the window.
pub fn lwr(kernels: &Kernels, t: &ForcingTargets) -> Vec<f64> {
    super::batch::lwr(kernels, t)
}

/// Global least squares over the normalised features (see the module doc for the ridge).
pub fn least_squares(kernels: &Kernels, t: &ForcingTargets) -> Result<Vec<f64>, DmpError> {
    least_squares_with_ridge(kernels, t, None)
}

/// [`least_squares`] with an explicit absolute ridge δ (`None`: the default relative one).
///
/// The normal equations are formed from each grid point's non-zero features only (a point
/// lies within the windows of about 16 of 25 kernels, with the inlined exponential), by
/// blocks of four kernels by four (`dmp::batch`; docs/performance.md, "Fitting").
pub fn least_squares_with_ridge(
    kernels: &Kernels,
    t: &ForcingTargets,
    ridge: Option<f64>,
) -> Result<Vec<f64>, DmpError> {
    super::batch::least_squares(kernels, t, ridge)
}

/// The refit's grid walk and Σ f φ for AVX2: the same operations in the same order as the
/// portable functions, four lanes to a register, and no FMA (not enabled: it would round
/// differently), hence the same bits (the bit-identity tests run whichever build the CPU
/// selects; docs/performance.md).
/// Selected at run time, as [`Kernels::forcing`]'s AVX2 build: the baseline x86-64 target
/// has only SSE2's two lanes.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{CubicSpline, DmpError, DmpParams, GridFeatures};
    use crate::numeric::spline::avx2::Sweep4;
    use std::arch::x86_64::*;

    /// [`super::walk_grid`] in AVX2 intrinsics: the first point on its own (z = 0 there),
    /// then four grid points at a time: their spline values by [`Sweep4`], the drives
    /// v = a β_z (g − y) and the terms g0 v_prev and g1 (v − v_prev) of z's update side by
    /// side, z itself point after point (each update in the portable order), f_d side by side
    /// again. Every value is the bits of the portable walk.
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn walk_grid(
        params: &DmpParams,
        spline: &CubicSpline,
        out: &mut [f64],
    ) -> Result<(f64, f64, f64), DmpError> {
        let g = super::GridWalk::new(params, spline)?;
        let m = super::FIT_GRID_STEPS;
        let out = &mut out[..=m];
        // t0 + 0 h is t0: the slope there is the walk's (no search).
        out[0] = g.tau * g.start_slope - 0.0;
        let (mut z, mut prev) = (0.0, g.drive(g.start));
        let splat = _mm256_set1_pd;
        let (t0, h, tau) = (splat(g.t0), splat(g.h), splat(g.tau));
        let (goal, gain, g0, g1) = (splat(g.goal), splat(g.drive_gain), splat(g.g0), splat(g.g1));
        let sweep = Sweep4::new(spline);
        let mut k = _mm256_set_pd(4.0, 3.0, 2.0, 1.0);
        let blocks = m / 4;
        for block in out[1..=4 * blocks].chunks_exact_mut(4) {
            let (y, dy) = sweep.eval(_mm256_add_pd(t0, _mm256_mul_pd(k, h)));
            let v = _mm256_mul_pd(gain, _mm256_sub_pd(goal, y));
            // v_prev of each lane: the lane before, the last block's last for the first.
            let v_prev =
                _mm256_blend_pd::<1>(_mm256_permute4x64_pd::<0b10_01_00_11>(v), splat(prev));
            let (mut from_prev, mut from_step, mut zs) = ([0.0; 4], [0.0; 4], [0.0; 4]);
            _mm256_storeu_pd(from_prev.as_mut_ptr(), _mm256_mul_pd(g0, v_prev));
            _mm256_storeu_pd(
                from_step.as_mut_ptr(),
                _mm256_mul_pd(g1, _mm256_sub_pd(v, v_prev)),
            );
            for l in 0..4 {
                z = g.e * z + from_prev[l] + from_step[l];
                zs[l] = z;
            }
            prev = _mm256_cvtsd_f64(_mm256_permute4x64_pd::<0b11_11_11_11>(v));
            let f = _mm256_sub_pd(_mm256_mul_pd(tau, dy), _mm256_loadu_pd(zs.as_ptr()));
            _mm256_storeu_pd(block.as_mut_ptr(), f);
            k = _mm256_add_pd(k, splat(4.0));
        }
        for (k, f) in out.iter_mut().enumerate().skip(4 * blocks + 1) {
            let (y, dy) = spline.eval(g.t0 + k as f64 * g.h);
            let v = g.drive(y);
            z = g.e * z + g.g0 * prev + g.g1 * (v - prev);
            prev = v;
            *f = g.tau * dy - z;
        }
        Ok((g.start, g.goal, g.tau))
    }

    /// [`GridFeatures::add_targets`] in AVX2 intrinsics: a group's four sums in one register,
    /// four grid rows an iteration, each row's product added in turn (k order).
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn add_targets(grid: &GridFeatures, targets: &[f64], rhs: &mut [f64]) {
        let mut columns = &grid.columns[..];
        for (lanes, &(first, rows)) in rhs.chunks_mut(4).zip(&grid.groups) {
            let (group, rest) = columns.split_at(rows);
            let f = &targets[first..first + rows];
            let mut sums = [0.0; 4];
            sums[..lanes.len()].copy_from_slice(lanes);
            let mut acc = _mm256_loadu_pd(sums.as_ptr());
            // In bounds: row k of the group is 4 values at 4k, k < rows = f.len() = group.len().
            let (fp, phi) = (f.as_ptr(), group.as_ptr().cast::<f64>());
            macro_rules! row {
                ($k:expr) => {
                    _mm256_mul_pd(
                        _mm256_set1_pd(*fp.add($k)),
                        _mm256_loadu_pd(phi.add(4 * $k)),
                    )
                };
            }
            let mut k = 0;
            while k + 4 <= rows {
                acc = _mm256_add_pd(acc, row!(k));
                acc = _mm256_add_pd(acc, row!(k + 1));
                acc = _mm256_add_pd(acc, row!(k + 2));
                acc = _mm256_add_pd(acc, row!(k + 3));
                k += 4;
            }
            while k < rows {
                acc = _mm256_add_pd(acc, row!(k));
                k += 1;
            }
            _mm256_storeu_pd(sums.as_mut_ptr(), acc);
            let used = lanes.len();
            lanes.copy_from_slice(&sums[..used]);
            columns = rest;
        }
    }
}

/// The refit's grid walk and Σ f φ for NEON (AArch64): the same operations in the same order
/// as the portable functions, two lanes to a register (a block of four grid points, or a
/// group of four kernels, in two registers), no fused multiply-add, hence the same bits
/// (the bit-identity tests compare them under qemu, `make test-aarch64`; docs/performance.md).
/// NEON is part of every AArch64 CPU: compiled in, no run-time selection (the feature
/// `portable-aarch64` leaves it out).
#[cfg(ccp_neon)]
mod neon {
    use super::{CubicSpline, DmpError, DmpParams, GridFeatures};
    use crate::numeric::spline::neon::Sweep4;
    use std::arch::aarch64::*;

    /// [`super::walk_grid`] in NEON intrinsics, arranged as the AVX2 build: the first point
    /// on its own (z = 0 there), then four grid points at a time: their spline values by
    /// [`Sweep4`], the drives v = a β_z (g − y) and the terms g0 v_prev and g1 (v − v_prev)
    /// of z's update side by side, z itself point after point (each update in the portable
    /// order), f_d side by side again. Every value is the bits of the portable walk.
    ///
    /// # Safety
    /// None beyond NEON (which every AArch64 CPU has); unsafe for the intrinsics' loads.
    pub(super) unsafe fn walk_grid(
        params: &DmpParams,
        spline: &CubicSpline,
        out: &mut [f64],
    ) -> Result<(f64, f64, f64), DmpError> {
        let g = super::GridWalk::new(params, spline)?;
        let m = super::FIT_GRID_STEPS;
        let out = &mut out[..=m];
        // t0 + 0 h is t0: the slope there is the walk's (no search).
        out[0] = g.tau * g.start_slope - 0.0;
        let (mut z, mut prev) = (0.0, g.drive(g.start));
        let splat = vdupq_n_f64;
        let (t0, h, tau) = (splat(g.t0), splat(g.h), splat(g.tau));
        let (goal, gain) = (splat(g.goal), splat(g.drive_gain));
        let sweep = Sweep4::new(spline);
        let (mut k_lo, mut k_hi) = (
            vcombine_f64(vdup_n_f64(1.0), vdup_n_f64(2.0)),
            vcombine_f64(vdup_n_f64(3.0), vdup_n_f64(4.0)),
        );
        let four = splat(4.0);
        let blocks = m / 4;
        for block in out[1..=4 * blocks].chunks_exact_mut(4) {
            let t = [
                vaddq_f64(t0, vmulq_f64(k_lo, h)),
                vaddq_f64(t0, vmulq_f64(k_hi, h)),
            ];
            let ([y_lo, y_hi], [dy_lo, dy_hi]) = sweep.eval(t);
            let (v_lo, v_hi) = (
                vmulq_f64(gain, vsubq_f64(goal, y_lo)),
                vmulq_f64(gain, vsubq_f64(goal, y_hi)),
            );
            // v_prev of each lane: the lane before, the last block's last for the first.
            let (p_lo, p_hi) = (
                vextq_f64::<1>(splat(prev), v_lo),
                vextq_f64::<1>(v_lo, v_hi),
            );
            let (mut from_prev, mut from_step) = ([0.0; 4], [0.0; 4]);
            vst1q_f64(from_prev.as_mut_ptr(), vmulq_n_f64(p_lo, g.g0));
            vst1q_f64(from_prev.as_mut_ptr().add(2), vmulq_n_f64(p_hi, g.g0));
            vst1q_f64(
                from_step.as_mut_ptr(),
                vmulq_n_f64(vsubq_f64(v_lo, p_lo), g.g1),
            );
            vst1q_f64(
                from_step.as_mut_ptr().add(2),
                vmulq_n_f64(vsubq_f64(v_hi, p_hi), g.g1),
            );
            let mut zs = [0.0; 4];
            for l in 0..4 {
                z = g.e * z + from_prev[l] + from_step[l];
                zs[l] = z;
            }
            prev = vgetq_lane_f64::<1>(v_hi);
            let f = block.as_mut_ptr();
            vst1q_f64(f, vsubq_f64(vmulq_f64(tau, dy_lo), vld1q_f64(zs.as_ptr())));
            vst1q_f64(
                f.add(2),
                vsubq_f64(vmulq_f64(tau, dy_hi), vld1q_f64(zs.as_ptr().add(2))),
            );
            k_lo = vaddq_f64(k_lo, four);
            k_hi = vaddq_f64(k_hi, four);
        }
        for (k, f) in out.iter_mut().enumerate().skip(4 * blocks + 1) {
            let (y, dy) = spline.eval(g.t0 + k as f64 * g.h);
            let v = g.drive(y);
            z = g.e * z + g.g0 * prev + g.g1 * (v - prev);
            prev = v;
            *f = g.tau * dy - z;
        }
        Ok((g.start, g.goal, g.tau))
    }

    /// [`GridFeatures::add_targets`] in NEON intrinsics: a group's four sums in two
    /// registers, each row's product added in turn (k order), eight rows an iteration (their
    /// targets two to a load, multiplied in by element).
    ///
    /// # Safety
    /// None beyond NEON (which every AArch64 CPU has); unsafe for the intrinsics' loads.
    pub(super) unsafe fn add_targets(grid: &GridFeatures, targets: &[f64], rhs: &mut [f64]) {
        let mut columns = &grid.columns[..];
        for (lanes, &(first, rows)) in rhs.chunks_mut(4).zip(&grid.groups) {
            let (group, rest) = columns.split_at(rows);
            let f = &targets[first..first + rows];
            let mut sums = [0.0; 4];
            sums[..lanes.len()].copy_from_slice(lanes);
            let (mut lo, mut hi) = (vld1q_f64(sums.as_ptr()), vld1q_f64(sums.as_ptr().add(2)));
            // In bounds: row k of the group is 4 values at 4k, k < rows = f.len() = group.len().
            let (fp, phi) = (f.as_ptr(), group.as_ptr().cast::<f64>());
            macro_rules! row {
                ($k:expr, $f:expr, $lane:literal) => {{
                    let (a, b) = (vld1q_f64(phi.add(4 * $k)), vld1q_f64(phi.add(4 * $k + 2)));
                    lo = vaddq_f64(lo, vmulq_laneq_f64::<$lane>(a, $f));
                    hi = vaddq_f64(hi, vmulq_laneq_f64::<$lane>(b, $f));
                }};
            }
            let mut k = 0;
            while k + 8 <= rows {
                let (f01, f23) = (vld1q_f64(fp.add(k)), vld1q_f64(fp.add(k + 2)));
                let (f45, f67) = (vld1q_f64(fp.add(k + 4)), vld1q_f64(fp.add(k + 6)));
                row!(k, f01, 0);
                row!(k + 1, f01, 1);
                row!(k + 2, f23, 0);
                row!(k + 3, f23, 1);
                row!(k + 4, f45, 0);
                row!(k + 5, f45, 1);
                row!(k + 6, f67, 0);
                row!(k + 7, f67, 1);
                k += 8;
            }
            if k + 4 <= rows {
                let (f01, f23) = (vld1q_f64(fp.add(k)), vld1q_f64(fp.add(k + 2)));
                row!(k, f01, 0);
                row!(k + 1, f01, 1);
                row!(k + 2, f23, 0);
                row!(k + 3, f23, 1);
                k += 4;
            }
            while k < rows {
                let f = vdupq_n_f64(*fp.add(k));
                row!(k, f, 0);
                k += 1;
            }
            vst1q_f64(sums.as_mut_ptr(), lo);
            vst1q_f64(sums.as_mut_ptr().add(2), hi);
            let used = lanes.len();
            lanes.copy_from_slice(&sums[..used]);
            columns = rest;
        }
    }
}

/// How well a primitive reproduces a demonstration, at the demonstration's own sample times.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reproduction {
    /// Mean squared error divided by the variance of the demonstration.
    pub nmse: f64,
    /// Largest absolute error, rad.
    pub max_error_rad: f64,
    /// Root mean squared error, rad.
    pub rmse_rad: f64,
}

/// Integrates `dmp` at ≤ 1 kHz to every sample time of the demonstration and compares.
pub fn reproduction(dmp: &Dmp, times_s: &[f64], y_rad: &[f64]) -> Result<Reproduction, DmpError> {
    let t0 = times_s.first().copied().unwrap_or(0.0);
    let rel: Vec<f64> = times_s.iter().map(|t| t - t0).collect();
    let mut it = Integrator::new(dmp.clone(), CHECK_DT_S)?;
    let out = it.sample_at(&rel, CHECK_DT_S);
    let err: Vec<f64> = out.iter().zip(y_rad).map(|(s, y)| s.y - y).collect();
    Ok(Reproduction {
        nmse: crate::numeric::nmse(&err, y_rad),
        max_error_rad: err.iter().fold(0.0, |m, e| m.max(e.abs())),
        rmse_rad: (err.iter().map(|e| e * e).sum::<f64>() / err.len() as f64).sqrt(),
    })
}

/// Recursive least squares over the normalised features: the incremental, per-cycle fit.
///
/// Kept in information form: A ← λA + Σ φφᵀ and b ← λb + Σ φ f over each new cycle, then
/// (A + δ₀I) w = b. Forgetting is applied once per *cycle*, so that all samples of a cycle weigh
/// alike. Per-sample exponential forgetting, the textbook RLS, does not suit these features:
/// each kernel sees data only during its part of the cycle, so by the end of a cycle the start
/// is forgotten and the weakly excited combinations of neighbouring kernels wind up (with 0.995
/// per sample a test curve's weights reached ±100 for a true ±8). With λ = 1 the result is the
/// batch ridge regression with δ₀ = [`RLS_PRIOR`] over every sample seen.
///
/// # Cost of an update
/// A controller refits at every heel strike, inside its control tick, so an update is built to
/// be cheap (docs/performance.md, "The heel-strike refit"): the features of the fit grid and
/// their Gram matrix Σφφᵀ are the same for every cycle and computed once, in [`Rls::new`];
/// the demonstration's spline can be built sample by sample during the cycle
/// ([`SplineBuilder`], [`Rls::update_built`]); what is left at the heel strike is the back
/// substitution of the spline, one pass over the grid forming Σ f φ over each row's non-zero
/// features, and a 25 × 25 Cholesky solve. Every sum is formed in the order of the plain
/// algorithm, so the weights are bit-identical to it (tested below).
#[derive(Debug, Clone)]
pub struct Rls {
    params: DmpParams,
    kernels: Kernels,
    forgetting: f64,
    info: DMatrix<f64>,
    rhs: DVector<f64>,
    w: DVector<f64>,
    last: Option<(f64, f64, f64)>,
    cycles: usize,
    grid: GridFeatures,
    work: RlsWork,
}

/// The buffers of an update, kept between cycles so that an update allocates nothing once
/// they have grown to the longest cycle.
#[derive(Debug, Clone)]
struct RlsWork {
    spline: CubicSpline,
    info: DMatrix<f64>,
    rhs: DVector<f64>,
    /// The forcing targets of the cycle's grid points.
    targets: Vec<f64>,
    /// The Cholesky factor L, column-major lower triangle (column k at k·N).
    factor: Vec<f64>,
    w: DVector<f64>,
}

impl RlsWork {
    fn new(n: usize) -> Self {
        Self {
            spline: CubicSpline::default(),
            info: DMatrix::zeros(n, n),
            rhs: DVector::zeros(n),
            targets: vec![0.0; FIT_GRID_STEPS + 1],
            factor: vec![0.0; cholesky::factor_len(n)],
            w: DVector::zeros(n),
        }
    }
}

/// Kernels whose Σ_k f_k φ_k are accumulated side by side by [`GridFeatures::add_targets`].
const RHS_LANES: usize = 4;

/// The fit grid's phases exp(−α_x k/M), their truncated features and the Gram matrix
/// Σ_k φ_k φ_kᵀ. The grid is uniform in t/τ, so all of it is the same for every cycle: an
/// update only forms Σ_k f_k φ_k.
///
/// The features are kept by column, for groups of [`RHS_LANES`] neighbouring kernels: for
/// each group, the grid rows where any of its features is non-zero, [`RHS_LANES`] values a
/// row. Σ_k f_k φ_k is then one pass per group over its rows, with [`RHS_LANES`]
/// independent sums (one per kernel, each in k order) that the compiler keeps side by side in
/// registers.
#[derive(Debug, Clone)]
struct GridFeatures {
    /// The groups' rows of features, one after the other (0 for a kernel beyond N).
    columns: Vec<[f64; RHS_LANES]>,
    /// Per group: its first grid row and its number of rows (from `columns`' start, in order).
    groups: Vec<(usize, usize)>,
    /// Σ_k φ_k φ_kᵀ (both triangles).
    gram: DMatrix<f64>,
}

impl GridFeatures {
    fn new(params: &DmpParams, kernels: &Kernels) -> Self {
        let n = kernels.len();
        let rows = FIT_GRID_STEPS + 1;
        let mut features = vec![0.0; rows * n];
        let mut gram = DMatrix::zeros(n, n);
        for (k, row) in features.chunks_exact_mut(n).enumerate() {
            kernels.features_truncated(grid_phase(params, k), row);
            upper_rank_one(&mut gram, row);
        }
        mirror_upper(&mut gram);
        let (mut columns, mut groups) = (Vec::new(), Vec::new());
        for first_kernel in (0..n).step_by(RHS_LANES) {
            let lanes = first_kernel..(first_kernel + RHS_LANES).min(n);
            let nonzero = |k: &usize| features[k * n..][lanes.clone()].iter().any(|&p| p != 0.0);
            let first = (0..rows).find(nonzero).unwrap_or(0);
            let end = (0..rows).rfind(nonzero).map_or(first, |k| k + 1);
            for k in first..end {
                let mut row = [0.0; RHS_LANES];
                row[..lanes.len()].copy_from_slice(&features[k * n..][lanes.clone()]);
                columns.push(row);
            }
            groups.push((first, end - first));
        }
        Self {
            columns,
            groups,
            gram,
        }
    }

    /// rhs += Σ_k f_k φ_k for the targets f of the grid's points, each entry's sum formed in
    /// k order over the rows where its group is non-zero. The products of the plain sum that
    /// this adds besides are f_k · 0 = ±0, which change no sum that is not itself exactly 0.
    fn add_targets(&self, targets: &[f64], rhs: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, the only requirement of the AVX2 build.
            return unsafe { avx2::add_targets(self, targets, rhs) };
        }
        #[cfg(ccp_neon)]
        {
            // SAFETY: every AArch64 CPU has NEON, the only requirement of the NEON build.
            unsafe { neon::add_targets(self, targets, rhs) }
        }
        #[cfg(not(ccp_neon))]
        {
            self.add_targets_portable(targets, rhs)
        }
    }

    /// [`GridFeatures::add_targets`] for any CPU.
    #[cfg_attr(ccp_neon, allow(dead_code))]
    fn add_targets_portable(&self, targets: &[f64], rhs: &mut [f64]) {
        let mut columns = &self.columns[..];
        for (lanes, &(first, rows)) in rhs.chunks_mut(RHS_LANES).zip(&self.groups) {
            let mut acc = [0.0; RHS_LANES];
            acc[..lanes.len()].copy_from_slice(lanes);
            let (group, rest) = columns.split_at(rows);
            for (&f, phi) in targets[first..first + rows].iter().zip(group) {
                for (a, &p) in acc.iter_mut().zip(phi) {
                    *a += f * p;
                }
            }
            let used = lanes.len();
            lanes.copy_from_slice(&acc[..used]);
            columns = rest;
        }
    }
}

/// info += φ φᵀ on and above the diagonal only (info is symmetric: the lower triangle is
/// copied by [`mirror_upper`]), skipping the columns of kernels whose feature is exactly 0
/// (those `Kernels::features_truncated` left out: adding 0 changes no entry): the same sums in
/// the same order as a full rank-one update, at a fraction of the cost.
fn upper_rank_one(info: &mut DMatrix<f64>, phi: &[f64]) {
    let n = phi.len();
    let m = info.as_mut_slice();
    for (j, &pj) in phi.iter().enumerate() {
        if pj == 0.0 {
            continue;
        }
        let column = &mut m[j * n..j * n + j + 1];
        for (v, &pi) in column.iter_mut().zip(&phi[..=j]) {
            *v += pj * pi;
        }
    }
}

/// Copies the upper triangle of a square matrix onto its lower one.
pub(super) fn mirror_upper(info: &mut DMatrix<f64>) {
    let n = info.nrows();
    for j in 0..n {
        for i in 0..j {
            info[(j, i)] = info[(i, j)];
        }
    }
}

impl Rls {
    /// An empty fit. `forgetting` ∈ (0, 1] is the weight of everything seen before each new
    /// cycle (1: nothing is forgotten). Computes the grid's features and their Gram matrix
    /// (about a millisecond at N = 25: once, not in a control tick).
    pub fn new(params: DmpParams, kernels: Kernels, forgetting: f64) -> Result<Self, DmpError> {
        params.validate()?;
        if !(forgetting > 0.0 && forgetting <= 1.0) {
            return Err(DmpError::Invalid(
                "forgetting factor (in (0, 1])",
                forgetting,
            ));
        }
        let n = kernels.len();
        Ok(Self {
            grid: GridFeatures::new(&params, &kernels),
            params,
            kernels,
            forgetting,
            info: DMatrix::zeros(n, n),
            rhs: DVector::zeros(n),
            w: DVector::zeros(n),
            last: None,
            cycles: 0,
            work: RlsWork::new(n),
        })
    }

    /// Grows every buffer for cycles of up to `samples` samples, so that
    /// [`Rls::update_cycle`] on such cycles allocates nothing, not even the first time.
    pub fn reserve(&mut self, samples: usize) {
        self.work.spline.reserve(samples);
    }

    /// Feeds one observed cycle; start, goal and period follow the latest cycle. Allocates
    /// nothing once its buffers have grown to the longest cycle; on an error the fit is left
    /// as it was.
    pub fn update_cycle(&mut self, times_s: &[f64], y_rad: &[f64]) -> Result<(), DmpError> {
        let mut spline = std::mem::take(&mut self.work.spline);
        let result = spline
            .refit(times_s, y_rad)
            .map_err(spline_error)
            .and_then(|()| self.update_spline(&spline));
        self.work.spline = spline;
        result
    }

    /// [`Rls::update_cycle`] with the cycle's samples pushed into `cycle` as they came (the
    /// spline's elimination is then spread over the cycle); the same result, bit for bit.
    pub fn update_built(&mut self, cycle: &mut SplineBuilder) -> Result<(), DmpError> {
        let spline = cycle.finish().map_err(spline_error)?;
        self.update_spline(spline)
    }

    /// Feeds the cycle that `spline` interpolates.
    fn update_spline(&mut self, spline: &CubicSpline) -> Result<(), DmpError> {
        let work = &mut self.work;
        let rhs = work.rhs.as_mut_slice();
        for (r, &prev) in rhs.iter_mut().zip(self.rhs.iter()) {
            *r = prev * self.forgetting;
        }
        let grid = &self.grid;
        let (start, goal, tau) = walk_grid(&self.params, spline, &mut work.targets)?;
        grid.add_targets(&work.targets, rhs);
        // info = λ info + Σ_k φ_k φ_kᵀ, the sum being the same for every cycle.
        let info = work.info.as_mut_slice();
        let (prev, gram) = (self.info.as_slice(), grid.gram.as_slice());
        for ((v, &prev), &g) in info.iter_mut().zip(prev).zip(gram) {
            *v = prev * self.forgetting + g;
        }
        if !cholesky::solve(
            work.info.as_slice(),
            RLS_PRIOR,
            work.rhs.as_slice(),
            &mut work.factor,
            work.w.as_mut_slice(),
        ) {
            return Err(DmpError::Singular(
                "information matrix not positive definite",
            ));
        }
        std::mem::swap(&mut self.info, &mut work.info);
        std::mem::swap(&mut self.rhs, &mut work.rhs);
        std::mem::swap(&mut self.w, &mut work.w);
        self.last = Some((start, goal, tau));
        self.cycles += 1;
        Ok(())
    }

    /// Number of cycles fed so far.
    pub fn cycles(&self) -> usize {
        self.cycles
    }

    /// The current weights.
    pub fn weights(&self) -> &[f64] {
        self.w.as_slice()
    }

    /// Writes the current weights, start, goal and period into `dmp` (which must have this
    /// fit's kernels) without allocating; false (and `dmp` unchanged) before the first cycle.
    pub fn write_into(&self, dmp: &mut Dmp) -> Result<bool, DmpError> {
        let Some((y0, g, tau)) = self.last else {
            return Ok(false);
        };
        if dmp.kernels() != &self.kernels {
            return Err(DmpError::Singular(
                "the primitive has other kernels than the fit",
            ));
        }
        dmp.set_weights(self.w.as_slice())?;
        dmp.set_start_goal_period(y0, g, tau)?;
        Ok(true)
    }

    /// The current primitive, or `None` before the first cycle.
    pub fn dmp(&self) -> Option<Result<Dmp, DmpError>> {
        let (y0, g, tau) = self.last?;
        Some(Dmp::new(
            self.params,
            self.kernels.clone(),
            self.w.iter().copied().collect(),
            y0,
            g,
            tau,
        ))
    }
}

/// The batch fits as they are written in a textbook, before the band and the inlined
/// exponential: every kernel at every grid point with `f64::exp`, dense rank-one updates,
/// nalgebra's Cholesky. The reference the fast fits are tested against (to 1e-12) and that
/// `make bench-worst-tick` counts beside them; not used by `fit`.
pub mod plain {
    use super::{ForcingTargets, Kernels};
    use nalgebra::{DMatrix, DVector, DVectorView};

    /// Least squares with the same ridge as [`super::fit`]'s.
    pub fn least_squares(kernels: &Kernels, t: &ForcingTargets) -> Vec<f64> {
        let n = kernels.len();
        let mut ata = DMatrix::<f64>::zeros(n, n);
        let mut atb = DVector::<f64>::zeros(n);
        let mut phi = vec![0.0; n];
        for (&x, &f) in t.phase.iter().zip(&t.target) {
            kernels.features(x, &mut phi);
            let p = DVectorView::from_slice(&phi, n);
            ata.ger(1.0, &p, &p, 1.0);
            atb.axpy(f, &p, 1.0);
        }
        let ridge = 1e-10 * ata.trace() / n as f64;
        for i in 0..n {
            ata[(i, i)] += ridge;
        }
        ata.cholesky()
            .expect("the ridge makes the normal equations positive definite")
            .solve(&atb)
            .iter()
            .copied()
            .collect()
    }

    /// LWR over every grid point.
    pub fn lwr(kernels: &Kernels, t: &ForcingTargets) -> Vec<f64> {
        let pairs = kernels.centres().iter().zip(kernels.widths());
        pairs
            .map(|(&c, &h)| {
                let (mut num, mut den) = (0.0, 0.0);
                for (&x, &f) in t.phase.iter().zip(&t.target) {
                    let psi = (-h * (x - c) * (x - c)).exp();
                    num += psi * x * f;
                    den += psi * x * x;
                }
                num / den
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts(n: usize, solver: Solver) -> FitOptions {
        FitOptions {
            params: DmpParams::default(),
            kernels: Kernels::paper(n, 2.0).unwrap(),
            solver,
        }
    }

    /// An analytic, gait-like cycle: non-zero start and end velocity, two bumps.
    fn curve(t: f64, tau: f64) -> f64 {
        let s = t / tau;
        0.3 + 0.5 * (2.0 * std::f64::consts::PI * s).sin()
            + 0.2 * (4.0 * std::f64::consts::PI * s + 0.3).cos()
    }

    fn sampled(tau: f64, n: usize) -> (Vec<f64>, Vec<f64>) {
        let t: Vec<f64> = (0..n).map(|i| tau * i as f64 / (n - 1) as f64).collect();
        let y = t.iter().map(|&t| curve(t, tau)).collect();
        (t, y)
    }

    /// The shipped curves' cycles (hip and knee at each speed), as `fit-dmp` resamples them.
    fn shipped_cycles() -> Vec<(String, Vec<f64>, Vec<f64>)> {
        use crate::gait::{conditions::Speed, cycles::demonstration, parse_csv, shipped};
        let cols = ["hip_flexion_mean_deg", "knee_flexion_mean_deg"].map(String::from);
        let mut out = Vec::new();
        for speed in Speed::ALL {
            let csv = shipped::csv(speed);
            let data = parse_csv(csv.as_bytes(), &shipped::file_name(speed), &cols).unwrap();
            let demo = demonstration(&data, Some(1.1)).unwrap();
            for j in &demo.joints {
                let name = format!("{} {}", speed.name(), j.column);
                out.push((name, demo.times_s.clone(), j.y_rad.clone()));
            }
        }
        out
    }

    #[test]
    fn the_fast_batch_fits_are_the_plain_ones_to_1e_12() {
        for n in [10, 25, 50] {
            let kernels = Kernels::paper(n, 2.0).unwrap();
            for (name, t, y) in shipped_cycles() {
                let ft = ForcingTargets::from_cycle(&DmpParams::default(), &t, &y).unwrap();
                let pairs = [
                    (
                        "ls",
                        least_squares(&kernels, &ft).unwrap(),
                        plain::least_squares(&kernels, &ft),
                    ),
                    ("lwr", lwr(&kernels, &ft), plain::lwr(&kernels, &ft)),
                ];
                for (solver, fast, plain) in pairs {
                    let scale = plain.iter().fold(0.0f64, |m, w| m.max(w.abs()));
                    let gap = fast
                        .iter()
                        .zip(&plain)
                        .map(|(a, b)| (a - b).abs())
                        .fold(0.0, f64::max);
                    assert!(
                        gap <= 1e-12 * scale,
                        "{name}, {solver}, N = {n}: max |Δw| {gap:e} (max |w| {scale})"
                    );
                }
            }
        }
    }

    #[test]
    fn a_kept_fitter_gives_the_primitives_of_fits_from_scratch() {
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for solver in [Solver::Ls, Solver::Lwr] {
            for n in [10, 25] {
                let o = opts(n, solver);
                let mut fitter = Fitter::new(&o).unwrap();
                // Every shipped curve after the others through one fitter, and a curve of
                // other times and samples in between.
                let mut cycles = shipped_cycles();
                let (t, y) = sampled(0.9, 77);
                cycles.insert(3, ("analytic".into(), t, y));
                for (name, t, y) in cycles {
                    let kept = fitter.fit(&t, &y).unwrap();
                    let fresh = fit(&o, &t, &y).unwrap();
                    let label = format!("{name}, {}, N = {n}", solver.name());
                    assert_eq!(bits(kept.weights()), bits(fresh.weights()), "{label}");
                    assert_eq!(kept, fresh, "{label}");
                }
                let (t, y) = sampled(1.0, n - 1);
                assert_eq!(
                    fitter.fit(&t, &y).unwrap_err(),
                    DmpError::TooFewSamples {
                        samples: n - 1,
                        kernels: n
                    }
                );
            }
        }
    }

    /// The grid walk as it was written before the lanes: point by point with
    /// `CubicSpline::eval_sweep`.
    fn walk_grid_by_point(p: &DmpParams, spline: &CubicSpline) -> Vec<f64> {
        let (t0, t1) = spline.domain();
        let tau = t1 - t0;
        let (start, _) = spline.eval(t0);
        let (goal, _) = spline.eval(t1);
        let h = tau / FIT_GRID_STEPS as f64;
        let a = p.alpha_z / tau;
        let e = (-a * h).exp();
        let g0 = (1.0 - e) / a;
        let g1 = g0 - (1.0 - e * (1.0 + a * h)) / (a * a * h);
        let drive = |y: f64| a * p.beta_z * (goal - y);
        let (mut z, mut prev_v, mut cursor) = (0.0, drive(start), 0);
        let mut out = Vec::new();
        for k in 0..=FIT_GRID_STEPS {
            let t = k as f64 * h;
            let (y, dy) = spline.eval_sweep(t0 + t, &mut cursor);
            if k > 0 {
                let v = drive(y);
                z = e * z + g0 * prev_v + g1 * (v - prev_v);
                prev_v = v;
            }
            out.push(tau * dy - z);
        }
        out
    }

    #[test]
    fn the_grid_walk_is_bit_identical_to_point_by_point_evaluation() {
        let p = DmpParams::default();
        let bits = |v: &[f64]| v.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let mut cycles = shipped_cycles();
        // As a controller records them: 1 kHz and 500 Hz ticks accumulated, a noisy pilot.
        for (rate, n) in [(1000.0, 1100), (500.0, 551), (1000.0, 377)] {
            let (mut t, mut tick) = (Vec::new(), 0.0);
            for _ in 0..n {
                t.push(tick);
                tick += 1.0 / rate;
            }
            let y = t
                .iter()
                .enumerate()
                .map(|(i, &t)| curve(t, tick) + 0.002 * (i as f64).sin());
            cycles.push((format!("{rate} Hz"), t.clone(), y.collect()));
        }
        // Knots far from evenly spaced, so that the AVX2 sweep's guessed segments are wrong
        // and it falls back to the search.
        let t: Vec<f64> = (0..60).map(|i| 1.1 * (i as f64 / 59.0).powi(2)).collect();
        let y = t.iter().map(|&t| curve(t, 1.1)).collect();
        cycles.push(("uneven knots".into(), t, y));
        for (name, t, y) in cycles {
            let s = CubicSpline::not_a_knot(&t, &y).unwrap();
            let want = walk_grid_by_point(&p, &s);
            let mut out = vec![0.0; FIT_GRID_STEPS + 1];
            walk_grid(&p, &s, &mut out).unwrap();
            assert_eq!(
                bits(&out),
                bits(&want),
                "{name} (the build this CPU selects)"
            );
            walk_grid_portable(&p, &s, &mut out).unwrap();
            assert_eq!(bits(&out), bits(&want), "{name} (portable)");
        }
    }

    #[test]
    fn least_squares_beats_lwr_on_an_analytic_curve() {
        let (t, y) = sampled(1.1, 51);
        let ls = reproduction(&fit(&opts(25, Solver::Ls), &t, &y).unwrap(), &t, &y).unwrap();
        let lwr = reproduction(&fit(&opts(25, Solver::Lwr), &t, &y).unwrap(), &t, &y).unwrap();
        assert!(ls.nmse < 1e-5, "ls nMSE {}", ls.nmse);
        assert!(lwr.nmse < 1e-2, "lwr nMSE {}", lwr.nmse);
        assert!(ls.rmse_rad * 2.0 < lwr.rmse_rad, "ls {ls:?} lwr {lwr:?}");
    }

    #[test]
    fn forcing_targets_reproduce_exactly_when_fed_back() {
        // If f equals the targets exactly, the primitive reproduces the demonstration: check
        // the identity τẏ = z + f_d on the grid by integrating z independently (fine Euler).
        let (t, y) = sampled(1.0, 201);
        let p = DmpParams::default();
        let ft = ForcingTargets::from_cycle(&p, &t, &y).unwrap();
        let s = CubicSpline::not_a_knot(&t, &y).unwrap();
        let (mut z, n) = (0.0, 200_000);
        let h = 1.0 / n as f64;
        for k in 0..n {
            let (yk, _) = s.eval(k as f64 * h);
            z += h * p.alpha_z * (p.beta_z * (ft.goal_rad - yk) - z);
        }
        let (_, dy_end) = s.eval(1.0);
        assert!((ft.target[FIT_GRID_STEPS] - (dy_end - z)).abs() < 1e-4);
    }

    #[test]
    fn fitted_cycle_reproduces_its_end_velocity() {
        let (t, y) = sampled(1.1, 51);
        let d = fit(&opts(25, Solver::Ls), &t, &y).unwrap();
        let mut it = Integrator::new(d, 0.001).unwrap();
        let end = it.sample_at(&[1.1], 0.001)[0];
        let h = 1e-6;
        let velocity = |t: f64| (curve(t + h, 1.1) - curve(t - h, 1.1)) / (2.0 * h);
        let want = velocity(1.1);
        let peak = (0..=1100)
            .map(|k| velocity(k as f64 * 0.001).abs())
            .fold(0.0, f64::max);
        assert!(want.abs() > 0.3 * peak, "the test curve must end moving");
        // 25 kernels fit this two-harmonic curve's velocity to about 1 % of its peak.
        assert!(
            (end.dy - want).abs() < 0.02 * peak,
            "{} vs {want} (peak {peak})",
            end.dy
        );
    }

    #[test]
    fn too_few_samples_for_the_kernels_is_refused() {
        let (t, y) = sampled(1.0, 10);
        assert_eq!(
            fit(&opts(25, Solver::Ls), &t, &y).unwrap_err(),
            DmpError::TooFewSamples {
                samples: 10,
                kernels: 25
            }
        );
    }

    #[test]
    fn incremental_fit_converges_to_the_batch_fit() {
        // Three cycles with different noise; batch least squares on all of their targets
        // against RLS fed one cycle at a time.
        let o = opts(25, Solver::Ls);
        let mut rls = Rls::new(o.params, o.kernels.clone(), 1.0).unwrap();
        let (mut phase, mut target) = (Vec::new(), Vec::new());
        for c in 0..3 {
            let (t, mut y) = sampled(1.0 + 0.05 * c as f64, 51);
            for (i, v) in y.iter_mut().enumerate() {
                *v += 0.01 * ((i * (c + 3)) as f64).sin();
            }
            rls.update_cycle(&t, &y).unwrap();
            let ft = ForcingTargets::from_cycle(&o.params, &t, &y).unwrap();
            phase.extend(ft.phase);
            target.extend(ft.target);
        }
        let all = ForcingTargets {
            phase,
            target,
            start_rad: 0.0,
            goal_rad: 0.0,
            period_s: 1.0,
        };
        // Fed with forgetting 1 and prior P₀ = I/δ₀, RLS is batch ridge regression with δ₀.
        let batch = least_squares_with_ridge(&o.kernels, &all, Some(RLS_PRIOR)).unwrap();
        let scale = batch.iter().fold(0.0f64, |m, w| m.max(w.abs()));
        for (a, b) in rls.weights().iter().zip(&batch) {
            assert!((a - b).abs() < 1e-6 * scale, "rls {a} vs batch {b}");
        }
        assert_eq!(rls.cycles(), 3);
        assert!((rls.dmp().unwrap().unwrap().period_s() - 1.1).abs() < 1e-12);
    }

    /// RLS as the plain algorithm, the way it was written before the grid's features and their
    /// Gram matrix were kept: every cycle's targets, the truncated features of every grid row,
    /// the Gram matrix summed row by row, λ·A + Gram, and a textbook Cholesky solve (indexed
    /// as the textbook writes it).
    #[allow(clippy::needless_range_loop)]
    fn plain_rls(o: &FitOptions, forgetting: f64, cycles: &[(Vec<f64>, Vec<f64>)]) -> Vec<f64> {
        let n = o.kernels.len();
        let (mut info, mut rhs) = (vec![vec![0.0; n]; n], vec![0.0; n]);
        let mut phi = vec![0.0; n];
        for (t, y) in cycles {
            let ft = ForcingTargets::from_cycle(&o.params, t, y).unwrap();
            let mut gram = vec![vec![0.0; n]; n];
            rhs.iter_mut().for_each(|r| *r *= forgetting);
            for (&x, &f) in ft.phase.iter().zip(&ft.target) {
                o.kernels.features_truncated(x, &mut phi);
                for i in 0..n {
                    for j in 0..n {
                        gram[i][j] += phi[i] * phi[j];
                    }
                    rhs[i] += f * phi[i];
                }
            }
            for i in 0..n {
                for j in 0..n {
                    info[i][j] = info[i][j] * forgetting + gram[i][j];
                }
            }
        }
        let mut l = vec![vec![0.0; n]; n];
        for j in 0..n {
            let mut d = info[j][j] + RLS_PRIOR;
            for k in 0..j {
                d -= l[j][k] * l[j][k];
            }
            l[j][j] = d.sqrt();
            for i in j + 1..n {
                let mut v = info[i][j];
                for k in 0..j {
                    v -= l[i][k] * l[j][k];
                }
                l[i][j] = v / l[j][j];
            }
        }
        let mut w = vec![0.0; n];
        for i in 0..n {
            let mut v = rhs[i];
            for k in 0..i {
                v -= l[i][k] * w[k];
            }
            w[i] = v / l[i][i];
        }
        for i in (0..n).rev() {
            let mut v = w[i];
            for k in i + 1..n {
                v -= l[k][i] * w[k];
            }
            w[i] = v / l[i][i];
        }
        w
    }

    #[test]
    fn the_fast_update_is_bit_identical_to_the_plain_algorithm() {
        let o = opts(25, Solver::Ls);
        // Cycles as a controller records them: ticks of 2 ms accumulated, a noisy pilot.
        let cycles: Vec<(Vec<f64>, Vec<f64>)> = (0..4)
            .map(|c| {
                let n = 520 + 37 * c;
                let mut t = Vec::with_capacity(n);
                let mut tick = 0.0;
                for _ in 0..n {
                    t.push(tick);
                    tick += 0.002;
                }
                let tau = t[n - 1];
                let y = t
                    .iter()
                    .enumerate()
                    .map(|(i, &t)| curve(t, tau) + 0.003 * ((i * (c + 2)) as f64).sin())
                    .collect();
                (t, y)
            })
            .collect();
        for forgetting in [0.1, 1.0] {
            let mut by_cycle = Rls::new(o.params, o.kernels.clone(), forgetting).unwrap();
            let mut built = by_cycle.clone();
            let mut builder = SplineBuilder::with_capacity(700);
            for (k, (t, y)) in cycles.iter().enumerate() {
                by_cycle.update_cycle(t, y).unwrap();
                for (&t, &y) in t.iter().zip(y) {
                    builder.push(t, y);
                }
                built.update_built(&mut builder).unwrap();
                builder.clear();
                let plain = plain_rls(&o, forgetting, &cycles[..=k]);
                let bits = |w: &[f64]| w.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(
                    bits(by_cycle.weights()),
                    bits(&plain),
                    "cycle {k}, λ {forgetting}"
                );
                assert_eq!(
                    bits(built.weights()),
                    bits(&plain),
                    "cycle {k}, λ {forgetting}"
                );
            }
        }
    }

    #[test]
    fn repeated_cycles_drive_rls_to_the_single_cycle_fit() {
        let o = opts(25, Solver::Ls);
        let (t, y) = sampled(1.1, 51);
        let batch = fit(&o, &t, &y).unwrap();
        let mut rls = Rls::new(o.params, o.kernels.clone(), 1.0).unwrap();
        let scale = batch.weights().iter().fold(0.0f64, |m, w| m.max(w.abs()));
        let gap = |r: &Rls| {
            r.weights()
                .iter()
                .zip(batch.weights())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        };
        rls.update_cycle(&t, &y).unwrap();
        let first = gap(&rls);
        for _ in 0..9 {
            rls.update_cycle(&t, &y).unwrap();
        }
        assert!(gap(&rls) < first, "more cycles must bring RLS closer");
        assert!(gap(&rls) < 1e-5 * scale, "{} (scale {scale})", gap(&rls));
    }

    #[test]
    fn forgetting_tracks_a_changed_pattern_faster() {
        let o = opts(25, Solver::Ls);
        let (t, y) = sampled(1.0, 51);
        let y2: Vec<f64> = y
            .iter()
            .zip(&t)
            .map(|(v, t)| v + 0.3 * (3.0 * t).sin())
            .collect();
        let target = fit(&o, &t, &y2).unwrap();
        let gap = |r: &Rls| {
            let d = r.dmp().unwrap().unwrap();
            reproduction(&d, &t, &y2).unwrap().rmse_rad
        };
        let mut errs = Vec::new();
        for forgetting in [1.0, 0.3] {
            let mut r = Rls::new(o.params, o.kernels.clone(), forgetting).unwrap();
            for _ in 0..5 {
                r.update_cycle(&t, &y).unwrap();
            }
            r.update_cycle(&t, &y2).unwrap();
            errs.push(gap(&r));
        }
        let floor = reproduction(&target, &t, &y2).unwrap().rmse_rad;
        // λ = 1: the new cycle is 1 of 6 equal votes; λ = 0.3: the old ones weigh 0.43 in all.
        assert!(errs[1] < 0.5 * errs[0], "forgetting {errs:?}");
        assert!(errs[1] > floor, "{errs:?} vs floor {floor}");
    }
}
