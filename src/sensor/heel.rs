//! Heel strikes detected from a knee's angle, for a set-up without shoe sensors.
//!
//! A knee flexes far in swing (50–65°) and is nearly straight when the heel strikes; it then
//! flexes again under load. The detector arms when the knee passes `arm_rad` (swing), waits
//! for the swing's extension (the knee extending faster than `velocity_rad_s`: noise on the
//! way up through `arm_rad` does not fire it) and fires at the first tick after that at which
//! the knee, back below `arm_rad`, flexes again faster than `velocity_rad_s`: the end of the swing's extension, which is the heel strike in the
//! paper's sine walk (θ = θ₀ + A(1 − cos 2πφ)/2 has its minimum at φ = 0) and a few per cent of
//! the cycle after the terminal-swing minimum in a clinical walk. One strike per swing: it
//! re-arms only at the next swing. Measured on simulated walks in the tests below and stated
//! in docs/field.md (Drives, the pilot's side).

/// The detector's settings and state (plain data, no allocation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeelDetector {
    arm_rad: f64,
    velocity_rad_s: f64,
    stage: Stage,
}

/// Where in a cycle the detector is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stage {
    /// Waiting for a swing.
    Idle,
    /// In swing (the knee above `arm_rad`).
    Swing,
    /// The swing's extension seen (flexion velocity below −`velocity_rad_s`).
    Extending,
}

impl HeelDetector {
    /// Arms above `arm_rad`, fires on flexion faster than `velocity_rad_s` below it.
    pub fn new(arm_rad: f64, velocity_rad_s: f64) -> Self {
        Self {
            arm_rad,
            velocity_rad_s,
            stage: Stage::Idle,
        }
    }

    /// One sample of the knee (rad, rad/s); true at a detected heel strike.
    pub fn step(&mut self, angle_rad: f64, velocity_rad_s: f64) -> bool {
        if !angle_rad.is_finite() || !velocity_rad_s.is_finite() {
            return false;
        }
        match self.stage {
            Stage::Idle if angle_rad > self.arm_rad => self.stage = Stage::Swing,
            Stage::Swing if velocity_rad_s < -self.velocity_rad_s => self.stage = Stage::Extending,
            Stage::Extending
                if angle_rad < self.arm_rad && velocity_rad_s > self.velocity_rad_s =>
            {
                self.stage = Stage::Idle;
                return true;
            }
            _ => {}
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::pilot::{Layout, Pilot, Protocol};
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// Latencies (s) of the detected strikes against the pilot's, and the misses and extra
    /// detections, for the knee of leg `knee` (plant joint index), sampled at 1 kHz with
    /// encoder-like noise.
    fn score(pilot: &Pilot, knee: usize, right: bool, noise: f64) -> (Vec<f64>, usize, usize) {
        let mut truth = Vec::new();
        pilot.heel_strikes(-1.0, pilot.duration_s(), |t, r, _| {
            if r == right {
                truth.push(t)
            }
        });
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let n = Normal::new(0.0, noise).unwrap();
        let mut d = HeelDetector::new(0.5, 0.1);
        let mut found = Vec::new();
        let dt = 1e-3;
        let steps = (pilot.duration_s() / dt) as usize;
        for k in 0..steps {
            let t = k as f64 * dt;
            let s = pilot.sample(t);
            let (a, v) = (s.angle[knee], s.velocity[knee]);
            if d.step(a + n.sample(&mut rng), v + 10.0 * n.sample(&mut rng)) {
                found.push(t);
            }
        }
        let mut lat = Vec::new();
        let mut misses = 0;
        let end = pilot.duration_s() - 0.25;
        for &t in truth.iter().skip(1).filter(|&&t| t < end) {
            // The first strike (t = 0) has no swing before it, the one at the walk's end no
            // stance after it: nothing to detect.
            match found.iter().find(|&&f| (f - t).abs() < 0.25) {
                Some(&f) => lat.push(f - t),
                None => misses += 1,
            }
        }
        let extra = found
            .iter()
            .filter(|&&f| !truth.iter().any(|&t| (f - t).abs() < 0.25))
            .count();
        (lat, misses, extra)
    }

    #[test]
    fn detection_from_the_knee_angle_finds_every_strike_of_the_sine_walk_and_of_a_clinical_walk() {
        let sine = Pilot::new(Protocol::paper_sine(), Layout::Knee).unwrap();
        let (lat, misses, extra) = score(&sine, 0, false, 0.001);
        assert_eq!((misses, extra), (0, 0), "{lat:?}");
        let worst = lat.iter().fold(0.0f64, |m, l| m.max(l.abs()));
        assert!(worst < 0.02, "paper-sine latency up to {worst} s: {lat:?}");
        let walk = Pilot::new(Protocol::walk("free*10", 0.9).unwrap(), Layout::TwoLegs).unwrap();
        for (knee, right) in [(1, false), (3, true)] {
            let (lat, misses, extra) = score(&walk, knee, right, 0.001);
            assert_eq!((misses, extra), (0, 0), "knee {knee}: {lat:?}");
            let mean = lat.iter().sum::<f64>() / lat.len() as f64;
            assert!(
                mean.abs() < 0.06,
                "walk knee {knee}: mean latency {mean} s: {lat:?}"
            );
        }
    }
}
