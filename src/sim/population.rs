//! A seeded population of pilots who differ as people do: in body, in how they walk, and in
//! how much each step varies (issue 19; `ccp make-pilot --population N --seed S -o DIR`).
//!
//! **Curves.** Pilot i's hip (and knee) curve at speed s is the shipped mean plus a deviation
//! within the clinical spread, d(φ) = SD_s(φ) · z_s(φ), SD_s the between-subject standard
//! deviation column of the shipped data (Schwartz et al. 2008, `data/gait/`), z_s a smooth,
//! periodic, zero-mean, unit-variance random curve:
//!
//! ```text
//! z(φ) = Σ_{k=0..K} √w_k (a_k cos 2πkφ + b_k sin 2πkφ),  a_k, b_k ~ N(0, 1),
//! w_k ∝ exp(−k²/2ℓ²), Σ w_k = 1 (b_0 = 0)
//! ```
//!
//! (a stationary Gaussian process on the cycle; ℓ = [`SMOOTHNESS_HARMONICS`] harmonics, so a
//! pilot's curve differs from the mean by a few smooth bumps, never by noise). Across speeds
//! the deviations are correlated: z_s = √ρ z_common + √(1 − ρ) z_s,own, so that two speeds'
//! deviations correlate at ρ = [`SPEED_CORRELATION`] — a pilot who flexes the knee more at
//! free speed does so at fast speed too (our assumption; the shipped data are group means and
//! cannot say how one subject's curves covary across speeds). Hip and knee deviations are drawn independently. The whole deviation is scaled by
//! `spread` (1: the clinical SD).
//!
//! **Bodies** (our assumption, stated): height ~ N(1.72 m, 0.09 m) clamped to 1.50–1.95 m, body
//! mass index ~ N(24.5, 3.5) clamped to 18.5–35 kg/m², mass = BMI·h² (adult ranges of the kind
//! that Winter's (2009) segment tables, used for the segments, are meant for). Cuffs: the
//! mass-interpolated values of A, B and C ([`super::profile::cuffs_for_mass`]) times a
//! log-normal factor exp(0.15 u) (fit and padding differ), u ~ N(0, 1) clamped to ±2.
//!
//! **Step-to-step variability**: stride-period SD uniform in 1–3 % (the coefficient of
//! variation of healthy adults' stride time is about 1–3 %, Hausdorff et al. 1995),
//! amplitude SD uniform in 2–5 % (our assumption).

use super::pilot::PilotBody;
use super::profile::{cuffs_for_mass, Gait, PilotProfile, Provenance, SpeedCurves, Variability};
use crate::gait::conditions::Speed;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::borrow::Cow;
use std::f64::consts::TAU;

/// Harmonics in a deviation curve (K).
pub const HARMONICS: usize = 8;
/// ℓ: the deviation's smoothness, in harmonics.
pub const SMOOTHNESS_HARMONICS: f64 = 2.0;
/// ρ: correlation of a pilot's deviations between two speed groups.
pub const SPEED_CORRELATION: f64 = 0.7;
/// Most pilots a population may have.
pub const MAX_PILOTS: usize = 1000;

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u: f64 = StandardNormal.sample(rng);
    u.clamp(-2.0, 2.0)
}

/// Coefficients of one z curve.
type Coeffs = [(f64, f64); HARMONICS + 1];

fn draw(rng: &mut ChaCha8Rng) -> Coeffs {
    std::array::from_fn(|k| {
        let a: f64 = StandardNormal.sample(rng);
        let b: f64 = if k == 0 {
            0.0
        } else {
            StandardNormal.sample(rng)
        };
        (a, b)
    })
}

fn weights() -> [f64; HARMONICS + 1] {
    let w: [f64; HARMONICS + 1] = std::array::from_fn(|k| {
        let k = k as f64;
        (-(k * k) / (2.0 * SMOOTHNESS_HARMONICS * SMOOTHNESS_HARMONICS)).exp()
    });
    let sum: f64 = w.iter().sum();
    w.map(|v| v / sum)
}

/// z at phase `phi` (0–1) of the mix √ρ·common + √(1−ρ)·own.
fn z(common: &Coeffs, own: &Coeffs, w: &[f64; HARMONICS + 1], phi: f64) -> f64 {
    let r = SPEED_CORRELATION.sqrt();
    let s = (1.0 - SPEED_CORRELATION).sqrt();
    (0..=HARMONICS)
        .map(|k| {
            let (sn, cs) = (TAU * k as f64 * phi).sin_cos();
            let (a, b) = (
                r * common[k].0 + s * own[k].0,
                r * common[k].1 + s * own[k].1,
            );
            w[k].sqrt() * (a * cs + b * sn)
        })
        .sum()
}

/// Why a population could not be drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PopulationError {
    /// No pilots, or more than [`MAX_PILOTS`].
    #[error("--population {n}: expected 1 to {} pilots", MAX_PILOTS)]
    Count {
        /// The pilots asked for.
        n: usize,
    },
    /// A spread outside 0 to 3 clinical SDs.
    #[error("--spread {spread}: expected 0 to 3 (clinical SDs)")]
    Spread {
        /// The spread asked for.
        spread: f64,
    },
    /// A shipped curve table lacks a column.
    #[error("the shipped {} curves have no column {column}", speed.name())]
    ShippedColumn {
        /// The speed group.
        speed: Speed,
        /// The column.
        column: String,
    },
    /// A shipped curve table has a cell that is not a number.
    #[error("the shipped {} curves, row {row}: not a number", speed.name())]
    ShippedRow {
        /// The speed group.
        speed: Speed,
        /// The 1-based row (the header is row 1).
        row: usize,
    },
}

/// The shipped mean and SD curves of one speed: (percent, hip mean, hip SD, knee mean, knee
/// SD), rad.
type Shipped = (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>);

fn shipped(speed: Speed) -> Result<Shipped, PopulationError> {
    // `gait::parse_csv` reads angle columns only (it refuses the `_sd_` spreads by design), so
    // the shipped file, a plain numeric table, is read here.
    let text = crate::gait::shipped::csv(speed);
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .unwrap_or("")
        .split(',')
        .map(str::trim)
        .collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .ok_or_else(|| PopulationError::ShippedColumn {
                speed,
                column: name.to_string(),
            })
    };
    let idx = [
        col("percent_gait_cycle")?,
        col("hip_flexion_mean_deg")?,
        col("hip_flexion_sd_deg")?,
        col("knee_flexion_mean_deg")?,
        col("knee_flexion_sd_deg")?,
    ];
    let mut cols: [Vec<f64>; 5] = Default::default();
    for (n, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let cells: Vec<&str> = line.split(',').collect();
        for (c, &i) in cols.iter_mut().zip(&idx) {
            let v: f64 = cells
                .get(i)
                .and_then(|v| v.trim().parse().ok())
                .ok_or(PopulationError::ShippedRow { speed, row: n + 2 })?;
            c.push(v);
        }
    }
    let [pct, hm, hs, km, ks] = cols;
    let rad = |v: Vec<f64>| v.into_iter().map(f64::to_radians).collect();
    Ok((pct, rad(hm), rad(hs), rad(km), rad(ks)))
}

/// `n` pilots from `seed`, their deviations scaled by `spread` (1: the clinical SD), named
/// `P001`, `P002`, …
pub fn population(n: usize, seed: u64, spread: f64) -> Result<Vec<PilotProfile>, PopulationError> {
    if n == 0 || n > MAX_PILOTS {
        return Err(PopulationError::Count { n });
    }
    if !(0.0..=3.0).contains(&spread) {
        return Err(PopulationError::Spread { spread });
    }
    let curves: Vec<(Speed, Shipped)> = Speed::ALL
        .iter()
        .map(|&s| shipped(s).map(|c| (s, c)))
        .collect::<Result<_, _>>()?;
    let w = weights();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9090_1a71);
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let height = (1.72 + 0.09 * normal(&mut rng)).clamp(1.50, 1.95);
        let bmi = (24.5 + 3.5 * normal(&mut rng)).clamp(18.5, 35.0);
        let mass = bmi * height * height;
        let (k, c) = cuffs_for_mass(mass);
        let cuff = (0.15 * normal(&mut rng)).exp();
        let variability = Variability {
            period_sd_frac: (rng.gen_range(0.01..=0.03) * 1e4f64).round() / 1e4,
            amplitude_sd_frac: (rng.gen_range(0.02..=0.05) * 1e4f64).round() / 1e4,
        };
        let common = [draw(&mut rng), draw(&mut rng)];
        let mut gait = Vec::with_capacity(curves.len());
        for (speed, (pct, hm, hs, km, ks)) in &curves {
            let own = [draw(&mut rng), draw(&mut rng)];
            let dev = |j: usize, mean: &[f64], sd: &[f64]| -> Vec<f64> {
                pct.iter()
                    .zip(mean.iter().zip(sd))
                    .map(|(p, (m, s))| m + spread * s * z(&common[j], &own[j], &w, p / 100.0))
                    .collect()
            };
            // No hyperextension: a knee curve a clinical SD below the mean reaches −10° in
            // stance, the exoskeleton knee's limit (measured: 3 of 8 pilots stopped safe).
            let knee = dev(1, km, ks).into_iter().map(|v| v.max(0.0)).collect();
            gait.push(SpeedCurves {
                speed: *speed,
                percent: pct.clone(),
                hip_rad: dev(0, hm, hs),
                knee_rad: knee,
            });
        }
        out.push(PilotProfile {
            body: PilotBody {
                name: Cow::Owned(format!("P{:03}", i + 1)),
                height_m: (height * 1000.0).round() / 1000.0,
                mass_kg: (mass * 10.0).round() / 10.0,
                cuff_stiffness_n_per_m: (k * cuff).round(),
                cuff_damping_ns_per_m: (c * 10.0).round() / 10.0,
            },
            gait: Gait::Curves(gait),
            variability,
            overrides: Default::default(),
            provenance: Provenance {
                made_by: format!("ccp {}", crate::VERSION),
                source: format!(
                    "ccp make-pilot --population {n} --seed {seed} --spread {spread}: pilot {} (sim::population)",
                    i + 1
                ),
                notes: String::new(),
            },
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn z_has_unit_variance_and_is_periodic() {
        let w = weights();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (mut s2, mut n) = (0.0, 0);
        for _ in 0..2000 {
            let (c, o) = (draw(&mut rng), draw(&mut rng));
            assert!((z(&c, &o, &w, 0.0) - z(&c, &o, &w, 1.0)).abs() < 1e-9);
            s2 += z(&c, &o, &w, 0.37).powi(2);
            n += 1;
        }
        let var = s2 / n as f64;
        assert!((var - 1.0).abs() < 0.1, "{var}");
    }

    #[test]
    fn pilots_differ_within_the_spread_and_repeat_by_seed() {
        let a = population(20, 5, 1.0).unwrap();
        assert_eq!(a, population(20, 5, 1.0).unwrap());
        assert_ne!(a, population(20, 6, 1.0).unwrap());
        let (_, hm, hs, _, _) = shipped(Speed::Free).unwrap();
        let mut within = 0;
        let mut total = 0;
        for p in &a {
            // Each one's file is valid.
            PilotProfile::from_ron(&p.to_ron()).unwrap();
            let Gait::Curves(c) = &p.gait else { panic!() };
            let free = c.iter().find(|s| s.speed == Speed::Free).unwrap();
            for j in 0..hm.len() {
                total += 1;
                within += ((free.hip_rad[j] - hm[j]).abs() <= 2.0 * hs[j]) as usize;
            }
            assert!((1.5..=1.95).contains(&p.body.height_m));
        }
        // A unit-variance deviation is within 2 SD about 95 % of the time.
        let share = within as f64 / total as f64;
        assert!((0.9..=0.995).contains(&share), "{share}");
    }

    /// The deviations at two speeds of one pilot are correlated at about ρ.
    #[test]
    fn deviations_are_correlated_across_speeds() {
        let w = weights();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
        for _ in 0..3000 {
            let c = draw(&mut rng);
            let (o1, o2) = (draw(&mut rng), draw(&mut rng));
            let (x, y) = (z(&c, &o1, &w, 0.2), z(&c, &o2, &w, 0.2));
            sxy += x * y;
            sxx += x * x;
            syy += y * y;
        }
        let r = sxy / (sxx * syy).sqrt();
        assert!((r - SPEED_CORRELATION).abs() < 0.06, "{r}");
    }
}
