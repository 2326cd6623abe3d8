//! Faults injected into the simulated nodes (`run` configuration `faults`), so that each rule
//! of the safety supervisor can be tested on the simulated bus as it would meet it in the
//! field: a node falling silent, corrupted frames, an emergency stop, a broken inclinometer.
//!
//! ```ron
//! faults: [
//!   (at_s: 2.0, fault: Silence(joint: 0, duration_s: 0.1)),
//!   (at_s: 3.0, fault: CorruptCrc(joint: 0, frames: 5)),
//!   (at_s: 4.0, fault: EStop(node: 16)),
//!   (at_s: 5.0, fault: Inclinometer(joint: 0, value_rad: 3.5)),
//! ]
//! ```

/// One injected fault: what, and from when.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    /// Simulated time it starts, s.
    pub at_s: f64,
    /// What happens.
    pub fault: Fault,
}

/// What an injected fault does.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Fault {
    /// The joint's node sends no state (nor diagnostic) frames for `duration_s`.
    Silence {
        /// Joint index.
        joint: u8,
        /// How long, s.
        duration_s: f64,
    },
    /// The joint's next `frames` state frames go out with a wrong CRC.
    CorruptCrc {
        /// Joint index.
        joint: u8,
        /// How many frames.
        frames: u32,
    },
    /// Node `node` (its protocol code: 0x10 + joint, 0x20 + shoe) sends an emergency stop.
    EStop {
        /// Node code.
        node: u8,
    },
    /// The joint's strap inclinometer reads `value_rad` from then on (broken or stuck).
    Inclinometer {
        /// Joint index.
        joint: u8,
        /// The reading, rad.
        value_rad: f64,
    },
}

impl FaultSpec {
    /// Checks the values against a plant of `joints` joints.
    pub fn validate(&self, k: usize, joints: usize) -> Result<(), String> {
        if !(self.at_s >= 0.0 && self.at_s.is_finite()) {
            return Err(format!(
                "faults[{k}].at_s must be a finite time ≥ 0, got {}",
                self.at_s
            ));
        }
        let joint = match self.fault {
            Fault::Silence { joint, duration_s } => {
                if !(duration_s > 0.0 && duration_s.is_finite()) {
                    return Err(format!(
                        "faults[{k}]: Silence.duration_s must be > 0, got {duration_s}"
                    ));
                }
                Some(joint)
            }
            Fault::CorruptCrc { joint, .. } => Some(joint),
            Fault::Inclinometer { joint, .. } => Some(joint),
            Fault::EStop { .. } => None,
        };
        match joint {
            Some(j) if usize::from(j) >= joints => Err(format!(
                "faults[{k}]: joint {j}, but the plant has {joints} joint(s) (0 to {})",
                joints - 1
            )),
            _ => Ok(()),
        }
    }
}

/// The faults' state while a simulation runs. Allocation-free after construction.
#[derive(Debug, Clone, Default)]
pub struct Faults {
    specs: Vec<FaultSpec>,
    /// Corrupted frames still to send, per fault.
    left: Vec<u32>,
    /// Whether a one-shot fault (the e-stop) has fired.
    fired: Vec<bool>,
}

impl Faults {
    /// The faults of a run.
    pub fn new(specs: &[FaultSpec]) -> Self {
        Self {
            specs: specs.to_vec(),
            left: specs
                .iter()
                .map(|s| match s.fault {
                    Fault::CorruptCrc { frames, .. } => frames,
                    _ => 0,
                })
                .collect(),
            fired: vec![false; specs.len()],
        }
    }

    fn started(s: &FaultSpec, t_s: f64) -> bool {
        t_s + 1e-12 >= s.at_s
    }

    /// Whether joint `j`'s node is silent at `t_s`.
    pub fn silent(&self, j: usize, t_s: f64) -> bool {
        self.specs.iter().any(|s| match s.fault {
            Fault::Silence { joint, duration_s } => {
                usize::from(joint) == j && Self::started(s, t_s) && t_s < s.at_s + duration_s
            }
            _ => false,
        })
    }

    /// Whether joint `j`'s state frame at `t_s` is to be corrupted (counts it).
    pub fn corrupt(&mut self, j: usize, t_s: f64) -> bool {
        for (i, s) in self.specs.iter().enumerate() {
            if let Fault::CorruptCrc { joint, .. } = s.fault {
                if usize::from(joint) == j && Self::started(s, t_s) && self.left[i] > 0 {
                    self.left[i] -= 1;
                    return true;
                }
            }
        }
        false
    }

    /// The inclinometer reading of joint `j` at `t_s`, if a fault overrides it.
    pub fn inclinometer(&self, j: usize, t_s: f64) -> Option<f64> {
        self.specs.iter().rev().find_map(|s| match s.fault {
            Fault::Inclinometer { joint, value_rad }
                if usize::from(joint) == j && Self::started(s, t_s) =>
            {
                Some(value_rad)
            }
            _ => None,
        })
    }

    /// The node code of an e-stop due at `t_s` (each fires once).
    pub fn estop(&mut self, t_s: f64) -> Option<u8> {
        for (i, s) in self.specs.iter().enumerate() {
            if let Fault::EStop { node } = s.fault {
                if !self.fired[i] && Self::started(s, t_s) {
                    self.fired[i] = true;
                    return Some(node);
                }
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_fault_acts_from_its_time() {
        let specs = [
            FaultSpec {
                at_s: 1.0,
                fault: Fault::Silence {
                    joint: 0,
                    duration_s: 0.5,
                },
            },
            FaultSpec {
                at_s: 2.0,
                fault: Fault::CorruptCrc {
                    joint: 1,
                    frames: 2,
                },
            },
            FaultSpec {
                at_s: 3.0,
                fault: Fault::EStop { node: 0x10 },
            },
            FaultSpec {
                at_s: 4.0,
                fault: Fault::Inclinometer {
                    joint: 0,
                    value_rad: 3.5,
                },
            },
        ];
        let mut f = Faults::new(&specs);
        assert!(!f.silent(0, 0.99) && f.silent(0, 1.0) && f.silent(0, 1.49) && !f.silent(0, 1.5));
        assert!(!f.silent(1, 1.2));
        assert!(!f.corrupt(1, 1.9));
        assert!(f.corrupt(1, 2.0) && f.corrupt(1, 2.001) && !f.corrupt(1, 2.002));
        assert_eq!(f.estop(2.9), None);
        assert_eq!(f.estop(3.0), Some(0x10));
        assert_eq!(f.estop(3.1), None, "once");
        assert_eq!(f.inclinometer(0, 3.9), None);
        assert_eq!(f.inclinometer(0, 4.0), Some(3.5));
        assert!(specs[0].validate(0, 1).is_ok());
        assert!(specs[1]
            .validate(1, 1)
            .unwrap_err()
            .contains("joint 1, but the plant has 1"));
    }
}
