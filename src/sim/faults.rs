//! Faults injected into the simulated nodes and the link to the controller (`run`
//! configuration `faults`), so that each rule of the safety supervisor can be tested on the
//! simulated bus as it would meet it in the field (issue 7, docs/faults.md):
//!
//! - **the link**: frames lost at random (`FrameLoss`) or in a burst (`LossBurst`), delayed
//!   with jitter (`Delay`), state frames reordered (`Reorder`), one payload bit flipped
//!   (`BitFlip`) or the CRC corrupted (`CorruptCrc`);
//! - **a node**: falling silent (`Silence`), sending an emergency stop (`EStop`);
//! - **a sensor**: stuck (`Stuck`), noisy (`NoisySensor`), non-finite (`NanSensor`), or an
//!   inclinometer reading a fixed value (`Inclinometer`).
//!
//! ```ron
//! faults: [
//!   (at_s: 1.0, fault: FrameLoss(probability: 0.1, duration_s: 0.5)),
//!   (at_s: 1.0, fault: Delay(joint: Some(0), delay_s: 0.005, jitter_s: 0.002, duration_s: 1.0)),
//!   (at_s: 2.0, fault: Silence(joint: 0, duration_s: 0.1)),
//!   (at_s: 3.0, fault: BitFlip(joint: 0, frames: 5)),
//!   (at_s: 4.0, fault: NanSensor(joint: 0, sensor: inclinometer)),
//! ]
//! ```
//!
//! `joint: None` (the default where a field takes it) means every sender on the bus: the joint
//! nodes and the shoes. Link faults act on the node → controller direction only.
//!
//! Randomness (which frame is lost, the jitter, the flipped bit, the noise) comes from one
//! SplitMix64 generator seeded from the run's seed and drawn in the simulation's own order, so
//! the same seed gives the same session, byte for byte. Nothing here allocates after
//! [`Faults::new`].

/// One injected fault: what, and from when.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    /// Simulated time it starts, s.
    pub at_s: f64,
    /// What happens.
    pub fault: Fault,
}

/// A sensor of a joint node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sensor {
    /// The absolute joint encoder (the angle; the velocity comes from the motor-side encoder
    /// and is not affected).
    Encoder,
    /// The strap inclinometers (the pilot's angle).
    Inclinometer,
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
    /// Each frame from the sender is lost with `probability`, for `duration_s`.
    FrameLoss {
        /// Joint index of the sending node; None: every sender.
        #[serde(default)]
        joint: Option<u8>,
        /// Probability of losing a frame, 0 to 1.
        probability: f64,
        /// How long, s.
        duration_s: f64,
    },
    /// The sender's next `frames` frames are lost.
    LossBurst {
        /// Joint index of the sending node; None: every sender.
        #[serde(default)]
        joint: Option<u8>,
        /// How many frames.
        frames: u32,
    },
    /// Frames from the sender arrive `delay_s` plus a uniform `[0, jitter_s)` late, for
    /// `duration_s`, in the order they were sent (a node's transmit queue is a FIFO).
    Delay {
        /// Joint index of the sending node; None: every sender.
        #[serde(default)]
        joint: Option<u8>,
        /// Fixed delay, s.
        delay_s: f64,
        /// Uniform jitter on top, s.
        #[serde(default)]
        jitter_s: f64,
        /// How long, s.
        duration_s: f64,
    },
    /// The joint's state frames go out in swapped pairs (each older frame after the newer
    /// one), for `duration_s`.
    Reorder {
        /// Joint index.
        joint: u8,
        /// How long, s.
        duration_s: f64,
    },
    /// The joint's next `frames` state frames each have one payload bit (bytes 1 to 7, chosen
    /// by the seed) flipped after the CRC was computed.
    BitFlip {
        /// Joint index.
        joint: u8,
        /// How many frames.
        frames: u32,
    },
    /// The sensor keeps its reading from the fault's start on.
    Stuck {
        /// Joint index.
        joint: u8,
        /// Which sensor.
        sensor: Sensor,
    },
    /// The sensor's reading gets white noise of `sd_rad` (1 SD) from then on.
    NoisySensor {
        /// Joint index.
        joint: u8,
        /// Which sensor.
        sensor: Sensor,
        /// Noise, rad (1 SD).
        sd_rad: f64,
    },
    /// The sensor reads NaN from then on. A NaN has no fixed-point code: the node does what
    /// the DBC gives it, the `Fault` status flag ("a drive or sensor fault"), and sends the
    /// signal at its positive full scale (i16 maximum).
    NanSensor {
        /// Joint index.
        joint: u8,
        /// Which sensor.
        sensor: Sensor,
    },
    /// The joint's simulated commercial drive (`sim::drives`, `--drive ak-mit|cia402`) reports
    /// error `code` from then on: an AK drive in its replies' error byte (and stops driving),
    /// a CiA 402 drive as EMCY `code`, going to Fault. The node protocol ignores it.
    DriveError {
        /// Joint index.
        joint: u8,
        /// AK error code (1 to 255) or CiA 402 EMCY code.
        code: u16,
    },
    /// The joint's simulated drive runs hot from then on: an AK drive reports `celsius` in its
    /// replies; a CiA 402 drive (whose PDOs carry no temperature) sends EMCY 0x4310
    /// (excess drive temperature) and goes to Fault when `celsius` is above 80 °C, as a drive's
    /// own protection would.
    DriveTemperature {
        /// Joint index.
        joint: u8,
        /// The temperature, °C.
        celsius: f64,
    },
    /// The joint's simulated drive draws `amps` from then on: reported by an AK drive (its
    /// current, or the torque that current gives), by a CiA 402 drive as its actual torque ‰
    /// (of the rated current). The drive's plan needs `max_current_a` for the host to know.
    DriveCurrent {
        /// Joint index.
        joint: u8,
        /// The current, A.
        amps: f64,
    },
    /// The simulated drives' bus goes bus-off from then on: nothing is received or sent.
    BusOff,
}

/// Longest `delay_s + jitter_s` the simulated bus's receive queue is sized for, s.
pub const MAX_DELAY_S: f64 = 0.1;

/// A fault of the configuration's `faults` list that its checks refuse; `index` is its place
/// in the list.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FaultError {
    /// A drive temperature that is not finite.
    #[error("faults[{index}]: DriveTemperature.celsius must be finite, got {value}")]
    Temperature {
        /// The fault's index.
        index: usize,
        /// `celsius`.
        value: f64,
    },
    /// A drive current that is negative or not finite.
    #[error("faults[{index}]: DriveCurrent.amps must be a finite number ≥ 0, got {value}")]
    Current {
        /// The fault's index.
        index: usize,
        /// `amps`.
        value: f64,
    },
    /// `at_s` is negative or not finite.
    #[error("faults[{index}].at_s must be a finite time ≥ 0, got {value}")]
    Start {
        /// The fault's index.
        index: usize,
        /// `at_s`.
        value: f64,
    },
    /// A duration or SD is not a finite number > 0.
    #[error("faults[{index}]: {field} must be a finite number > 0, got {value}")]
    NotPositive {
        /// The fault's index.
        index: usize,
        /// The field (`Silence.duration_s`).
        field: String,
        /// Its value.
        value: f64,
    },
    /// A frame count of 0.
    #[error("faults[{index}]: {field} must be at least 1, got 0")]
    NoFrames {
        /// The fault's index.
        index: usize,
        /// The field (`BitFlip.frames`).
        field: String,
    },
    /// An inclinometer reading that is not finite.
    #[error("faults[{index}]: Inclinometer.value_rad must be finite, got {value} (a NaN reading is NanSensor)")]
    Reading {
        /// The fault's index.
        index: usize,
        /// `value_rad`.
        value: f64,
    },
    /// A loss probability outside [0, 1].
    #[error("faults[{index}]: FrameLoss.probability must be in [0, 1], got {value}")]
    Probability {
        /// The fault's index.
        index: usize,
        /// `probability`.
        value: f64,
    },
    /// A delay the receive queue is not sized for.
    #[error("faults[{index}]: Delay.delay_s ({delay_s}) and jitter_s ({jitter_s}) must be ≥ 0 with a sum of at most {} s", MAX_DELAY_S)]
    Delay {
        /// The fault's index.
        index: usize,
        /// `delay_s`.
        delay_s: f64,
        /// `jitter_s`.
        jitter_s: f64,
    },
    /// A drive error code of 0.
    #[error("faults[{index}]: DriveError.code must not be 0 (0 is no error)")]
    DriveErrorCode {
        /// The fault's index.
        index: usize,
    },
    /// A joint the plant does not have.
    #[error("faults[{index}]: joint {joint}, but the plant has {joints} joint(s) (0 to {})", joints - 1)]
    Joint {
        /// The fault's index.
        index: usize,
        /// The joint named.
        joint: u8,
        /// The plant's joints.
        joints: usize,
    },
}

fn positive(index: usize, field: &str, value: f64) -> Result<(), FaultError> {
    if value > 0.0 && value.is_finite() {
        Ok(())
    } else {
        Err(FaultError::NotPositive {
            index,
            field: field.to_string(),
            value,
        })
    }
}

fn at_least_one(index: usize, field: &str, n: u32) -> Result<(), FaultError> {
    if n >= 1 {
        Ok(())
    } else {
        Err(FaultError::NoFrames {
            index,
            field: field.to_string(),
        })
    }
}

impl Fault {
    /// The variant's name, for messages.
    pub fn name(&self) -> &'static str {
        match self {
            Fault::Silence { .. } => "Silence",
            Fault::CorruptCrc { .. } => "CorruptCrc",
            Fault::EStop { .. } => "EStop",
            Fault::Inclinometer { .. } => "Inclinometer",
            Fault::FrameLoss { .. } => "FrameLoss",
            Fault::LossBurst { .. } => "LossBurst",
            Fault::Delay { .. } => "Delay",
            Fault::Reorder { .. } => "Reorder",
            Fault::BitFlip { .. } => "BitFlip",
            Fault::Stuck { .. } => "Stuck",
            Fault::NoisySensor { .. } => "NoisySensor",
            Fault::NanSensor { .. } => "NanSensor",
            Fault::DriveError { .. } => "DriveError",
            Fault::DriveTemperature { .. } => "DriveTemperature",
            Fault::DriveCurrent { .. } => "DriveCurrent",
            Fault::BusOff => "BusOff",
        }
    }

    /// The joint a fault names, if it names one.
    fn joint(&self) -> Option<u8> {
        match *self {
            Fault::Silence { joint, .. }
            | Fault::CorruptCrc { joint, .. }
            | Fault::Inclinometer { joint, .. }
            | Fault::Reorder { joint, .. }
            | Fault::BitFlip { joint, .. }
            | Fault::Stuck { joint, .. }
            | Fault::NoisySensor { joint, .. }
            | Fault::NanSensor { joint, .. }
            | Fault::DriveError { joint, .. }
            | Fault::DriveTemperature { joint, .. }
            | Fault::DriveCurrent { joint, .. } => Some(joint),
            Fault::FrameLoss { joint, .. }
            | Fault::LossBurst { joint, .. }
            | Fault::Delay { joint, .. } => joint,
            Fault::EStop { .. } | Fault::BusOff => None,
        }
    }

    /// Checks the values of the variant (not the joint), naming the field.
    fn validate_values(&self, k: usize) -> Result<(), FaultError> {
        let n = self.name();
        match *self {
            Fault::Silence { duration_s, .. } | Fault::Reorder { duration_s, .. } => {
                positive(k, &format!("{n}.duration_s"), duration_s)
            }
            Fault::CorruptCrc { frames, .. }
            | Fault::LossBurst { frames, .. }
            | Fault::BitFlip { frames, .. } => at_least_one(k, &format!("{n}.frames"), frames),
            Fault::Inclinometer { value_rad, .. } if !value_rad.is_finite() => {
                Err(FaultError::Reading {
                    index: k,
                    value: value_rad,
                })
            }
            Fault::FrameLoss {
                probability,
                duration_s,
                ..
            } => {
                if !(0.0..=1.0).contains(&probability) {
                    return Err(FaultError::Probability {
                        index: k,
                        value: probability,
                    });
                }
                positive(k, "FrameLoss.duration_s", duration_s)
            }
            Fault::Delay {
                delay_s,
                jitter_s,
                duration_s,
                ..
            } => {
                if !(delay_s >= 0.0 && jitter_s >= 0.0 && delay_s + jitter_s <= MAX_DELAY_S) {
                    return Err(FaultError::Delay {
                        index: k,
                        delay_s,
                        jitter_s,
                    });
                }
                positive(k, "Delay.duration_s", duration_s)
            }
            Fault::NoisySensor { sd_rad, .. } => positive(k, "NoisySensor.sd_rad", sd_rad),
            Fault::DriveTemperature { celsius, .. } if !celsius.is_finite() => {
                Err(FaultError::Temperature {
                    index: k,
                    value: celsius,
                })
            }
            Fault::DriveCurrent { amps, .. } if !(amps >= 0.0 && amps.is_finite()) => {
                Err(FaultError::Current {
                    index: k,
                    value: amps,
                })
            }
            Fault::DriveError { code: 0, .. } => Err(FaultError::DriveErrorCode { index: k }),
            _ => Ok(()),
        }
    }
}

impl FaultSpec {
    /// Checks the values against a plant of `joints` joints.
    pub fn validate(&self, k: usize, joints: usize) -> Result<(), FaultError> {
        if !(self.at_s >= 0.0 && self.at_s.is_finite()) {
            return Err(FaultError::Start {
                index: k,
                value: self.at_s,
            });
        }
        self.fault.validate_values(k)?;
        match self.fault.joint() {
            Some(j) if usize::from(j) >= joints => Err(FaultError::Joint {
                index: k,
                joint: j,
                joints,
            }),
            _ => Ok(()),
        }
    }
}

/// SplitMix64 (Steele, Lea, Flood 2014): small, fast, and enough for choosing lost frames.
#[derive(Debug, Clone, Default)]
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal (Box–Muller; one of the pair).
    fn gauss(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// What the link does with one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Link {
    /// The frame is lost.
    Lost,
    /// The frame arrives at this time, ns.
    Arrives(u64),
}

/// Senders whose order the link keeps: four joint nodes and everyone else.
const SENDERS: usize = 5;

/// Counts of what the faults did, for the end-of-run summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Injected {
    /// Frames lost (`FrameLoss`, `LossBurst`).
    pub lost: u64,
    /// Frames delayed (`Delay`).
    pub delayed: u64,
    /// State frames sent out of order (`Reorder`).
    pub reordered: u64,
    /// State frames with a flipped bit (`BitFlip`) or a corrupted CRC (`CorruptCrc`).
    pub corrupted: u64,
}

/// The faults' state while a simulation runs. Allocation-free after construction.
#[derive(Debug, Clone, Default)]
pub struct Faults {
    specs: Vec<FaultSpec>,
    /// Frames still to corrupt, flip or lose, per fault.
    left: Vec<u32>,
    /// Whether a one-shot fault (the e-stop) has fired.
    fired: Vec<bool>,
    /// A stuck sensor's reading, per fault (None until its first sample).
    held: Vec<Option<f64>>,
    /// Latest arrival time given to each sender's frames, ns (a sender's frames keep order).
    last_arrival_ns: [u64; SENDERS],
    rng: SplitMix64,
    injected: Injected,
}

impl Faults {
    /// The faults of a run whose seed is `seed`.
    pub fn new(specs: &[FaultSpec], seed: u64) -> Self {
        Self {
            specs: specs.to_vec(),
            left: specs
                .iter()
                .map(|s| match s.fault {
                    Fault::CorruptCrc { frames, .. }
                    | Fault::BitFlip { frames, .. }
                    | Fault::LossBurst { frames, .. } => frames,
                    _ => 0,
                })
                .collect(),
            fired: vec![false; specs.len()],
            held: vec![None; specs.len()],
            last_arrival_ns: [0; SENDERS],
            // Its own stream: the sensors' generators are seeded from the same seed.
            rng: SplitMix64(seed ^ 0xFA17_5EED_0000_0007),
            injected: Injected::default(),
        }
    }

    /// What the faults did so far.
    pub fn injected(&self) -> Injected {
        self.injected
    }

    /// Whether any fault is configured.
    pub fn any(&self) -> bool {
        !self.specs.is_empty()
    }

    fn started(s: &FaultSpec, t_s: f64) -> bool {
        t_s + 1e-12 >= s.at_s
    }

    fn during(s: &FaultSpec, t_s: f64, duration_s: f64) -> bool {
        Self::started(s, t_s) && t_s < s.at_s + duration_s
    }

    fn matches(joint: Option<u8>, sender: Option<usize>) -> bool {
        match joint {
            None => true,
            Some(j) => sender == Some(usize::from(j)),
        }
    }

    /// Whether joint `j`'s node is silent at `t_s`.
    pub fn silent(&self, j: usize, t_s: f64) -> bool {
        self.specs.iter().any(|s| match s.fault {
            Fault::Silence { joint, duration_s } => {
                usize::from(joint) == j && Self::during(s, t_s, duration_s)
            }
            _ => false,
        })
    }

    /// Whether joint `j`'s state frame at `t_s` is to be corrupted (counts it).
    pub fn corrupt(&mut self, j: usize, t_s: f64) -> bool {
        self.take_frame(j, t_s, |f| matches!(f, Fault::CorruptCrc { .. }))
    }

    /// The bit (8 to `8·dlc − 1`) to flip in joint `j`'s state frame of `dlc` bytes at `t_s`,
    /// if a `BitFlip` is due (counts it).
    pub fn bit_flip(&mut self, j: usize, t_s: f64, dlc: usize) -> Option<usize> {
        if !self.take_frame(j, t_s, |f| matches!(f, Fault::BitFlip { .. })) {
            return None;
        }
        let payload_bits = 8 * (dlc.max(2) - 1) as u64;
        Some(8 + (self.rng.next_u64() % payload_bits) as usize)
    }

    fn take_frame(&mut self, j: usize, t_s: f64, kind: fn(&Fault) -> bool) -> bool {
        for (i, s) in self.specs.iter().enumerate() {
            let ours = kind(&s.fault) && s.fault.joint().map(usize::from) == Some(j);
            if ours && Self::started(s, t_s) && self.left[i] > 0 {
                self.left[i] -= 1;
                self.injected.corrupted += 1;
                return true;
            }
        }
        false
    }

    /// Whether joint `j`'s state frames go out in swapped pairs at `t_s`.
    pub fn reorder(&self, j: usize, t_s: f64) -> bool {
        self.specs.iter().any(|s| match s.fault {
            Fault::Reorder { joint, duration_s } => {
                usize::from(joint) == j && Self::during(s, t_s, duration_s)
            }
            _ => false,
        })
    }

    /// Counts a state frame sent out of order.
    pub fn count_reordered(&mut self) {
        self.injected.reordered += 1;
    }

    /// What the link does with a frame that `sender` (a joint index; None: a shoe) puts on
    /// the bus at `t_ns`: lost, or when it arrives.
    pub fn link(&mut self, sender: Option<usize>, t_ns: u64) -> Link {
        let t_s = t_ns as f64 * 1e-9;
        let mut delay_ns = 0u64;
        for (i, s) in self.specs.iter().enumerate() {
            match s.fault {
                // Drawn only while the fault is active, so that the stream does not depend on
                // frames outside its window.
                Fault::FrameLoss {
                    joint,
                    probability,
                    duration_s,
                } if Self::matches(joint, sender)
                    && Self::during(s, t_s, duration_s)
                    && self.rng.uniform() < probability =>
                {
                    self.injected.lost += 1;
                    return Link::Lost;
                }
                Fault::LossBurst { joint, .. }
                    if Self::matches(joint, sender)
                        && Self::started(s, t_s)
                        && self.left[i] > 0 =>
                {
                    self.left[i] -= 1;
                    self.injected.lost += 1;
                    return Link::Lost;
                }
                Fault::Delay {
                    joint,
                    delay_s,
                    jitter_s,
                    duration_s,
                } if Self::matches(joint, sender) && Self::during(s, t_s, duration_s) => {
                    let d = delay_s + jitter_s * self.rng.uniform();
                    delay_ns = delay_ns.max((d * 1e9).round() as u64);
                }
                _ => {}
            }
        }
        if delay_ns > 0 {
            self.injected.delayed += 1;
        }
        let k = sender.unwrap_or(SENDERS - 1).min(SENDERS - 1);
        let at = (t_ns + delay_ns).max(self.last_arrival_ns[k]);
        self.last_arrival_ns[k] = at;
        Link::Arrives(at)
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

    /// Joint `j`'s `sensor` reading `value` at `t_s` as the faults leave it: held (stuck),
    /// noisy, or NaN.
    pub fn sensor(&mut self, j: usize, sensor: Sensor, t_s: f64, value: f64) -> f64 {
        let mut v = value;
        for (i, s) in self.specs.iter().enumerate() {
            if !Self::started(s, t_s) || s.fault.joint().map(usize::from) != Some(j) {
                continue;
            }
            match s.fault {
                Fault::Stuck { sensor: x, .. } if x == sensor => {
                    v = *self.held[i].get_or_insert(v);
                }
                Fault::NoisySensor {
                    sensor: x, sd_rad, ..
                } if x == sensor => {
                    v += sd_rad * self.rng.gauss();
                }
                Fault::NanSensor { sensor: x, .. } if x == sensor => v = f64::NAN,
                _ => {}
            }
        }
        v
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
mod tests;
