//! Online learning inside the loop: one [`Learner`] per joint (Table I), the hand-off of each
//! tick's Θ into the controller, the roll-outs and updates at heel strikes as session events,
//! and, at the end, the learned Θ as a `ccp_params` artifact.
//!
//! Everything that allocates happens in [`Learning::new`]: the learners reserve room for every
//! cycle of the walk, so that no heel strike allocates (`tests/alloc.rs`).

use super::logger::Logger;
use crate::can::Bus;
use crate::control::controller::{Controller, JointSetup, TickReport};
use crate::control::primitive::{Kind, Theta};
use crate::learn::noise::ExplorationState;
use crate::learn::pi2::Algorithm;
use crate::learn::schedule::{CostSample, CycleKind, LearnParams, Learner};
use crate::session::Event;
use crate::theta::ParamsFile;
use std::collections::BTreeMap;

/// How the loop learns: the schedule's parameters, where each joint's exploration resumes,
/// and whether Θ is only explored around (never updated).
#[derive(Debug, Clone)]
pub struct LearnPlan {
    /// The schedule (Table I) and update rule.
    pub params: LearnParams,
    /// Per joint, the exploration a Θ file kept (`--explore --params`), else `None`.
    pub explorations: Vec<Option<ExplorationState>>,
    /// Walk the schedule without updating Θ (`--explore`).
    pub explore_only: bool,
}

/// A joint's kept exploration does not fit the configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{source}")]
pub struct ResumeError {
    /// The joint's index.
    pub joint: usize,
    /// Why its exploration was refused.
    #[source]
    pub source: crate::learn::noise::ExplorationError,
}

/// The learners of a run (none without learning).
pub struct Learning {
    learners: Vec<Learner>,
    algorithm: Option<Algorithm>,
}

impl Learning {
    /// No learning: the controller's Θ stays as configured.
    pub fn off() -> Self {
        Self {
            learners: Vec::new(),
            algorithm: None,
        }
    }

    /// A learner per joint of `setups`, starting from its CCP's Θ (else Θ = 0), seeded from
    /// `seed` and the joint's index, with room for every cycle of a walk of `duration_ns` at
    /// half the expected `period_s` (four hours when the run lasts until Ctrl-C).
    pub fn new(
        plan: &LearnPlan,
        setups: &[JointSetup],
        dt_ns: u64,
        period_s: f64,
        seed: u64,
        duration_ns: Option<u64>,
    ) -> Result<Self, ResumeError> {
        let learners = setups
            .iter()
            .enumerate()
            .map(|(j, s)| {
                let start = match s.motion.kind() {
                    Kind::Ccp(t) => t,
                    _ => Theta::default(),
                };
                let dt = dt_ns as f64 * 1e-9;
                let mut l = Learner::new(
                    plan.params,
                    start,
                    dt,
                    period_s,
                    seed ^ (0x1ea7_0000 + j as u64),
                );
                if let Some(state) = plan.explorations.get(j).copied().flatten() {
                    l = l
                        .resume_exploration(&state)
                        .map_err(|source| ResumeError { joint: j, source })?;
                }
                let walk_s = duration_ns.map_or(4.0 * 3600.0, |d| d as f64 * 1e-9);
                l.reserve_cycles((walk_s / (0.5 * period_s)).ceil() as usize + 1);
                Ok(if plan.explore_only {
                    l.explore_only()
                } else {
                    l
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            learners,
            algorithm: Some(plan.params.algorithm),
        })
    }

    /// Whether the run learns (or explores).
    pub fn is_on(&self) -> bool {
        !self.learners.is_empty()
    }

    /// The learners, in joint order.
    pub fn learners(&self) -> &[Learner] {
        &self.learners
    }

    /// The update rule's name.
    pub fn algorithm_name(&self) -> &'static str {
        self.algorithm.unwrap_or(Algorithm::Pi2).name()
    }

    /// Before a tick: each joint's Θ for this tick (the cycle's noisy or noiseless Θ) into its
    /// primitive.
    pub fn hand_off<B: Bus>(&self, c: &mut Controller<B>) {
        for (j, l) in self.learners.iter().enumerate() {
            c.motion_mut(j).set_theta(l.tick_theta());
        }
    }

    /// After a tick: each joint's learner gets its tick cost; at a heel strike the cycle is
    /// finished first and its roll-out and any update are logged as events.
    pub fn after_tick(&mut self, r: &TickReport, log: &mut Logger) {
        for j in 0..self.learners.len() {
            let tick = &r.joints[j];
            if tick.heel_strike {
                self.heel_strike(j, r.t_ns, log);
            }
            self.learners[j].tick(CostSample::of(tick));
        }
    }

    fn heel_strike(&mut self, j: usize, t_ns: u64, log: &mut Logger) {
        let joint = j as u8;
        let (rec, upd) = self.learners[j].heel_strike();
        if let Some(rec) = rec {
            let (noisy, index) = match rec.kind {
                CycleKind::Noisy(k) => (true, k as u16),
                _ => (false, 0),
            };
            let l = &self.learners[j];
            let steps = l.last_cost().len();
            for i in 0..steps {
                log.push_event(Event::RolloutStep {
                    joint,
                    step: i as u16,
                    eps: l.last_eps()[i],
                    draw: l.last_draws()[i],
                    cost: l.last_cost()[i],
                });
            }
            log.push_event(Event::RolloutEnd {
                t_ns,
                joint,
                noisy,
                index,
                steps: steps as u16,
                theta: rec.theta,
                total: rec.total,
                surprise: rec.surprise,
                weight: rec.weight,
            });
        }
        if let Some(u) = upd {
            log.push_event(Event::Update {
                t_ns,
                joint,
                iteration: u.iteration as u32,
                algorithm: self.algorithm_name(),
                before: u.before,
                after: u.after,
                guard: u.guard,
            });
        }
    }

    /// One line per joint on what learning did (for the end-of-run summary).
    pub fn lines<'a>(&self, names: impl Iterator<Item = &'a str>) -> Vec<String> {
        let mut names = names;
        let mut out = Vec::new();
        for l in &self.learners {
            let name = names.next().unwrap_or("?");
            let t = l.theta();
            let e = l.evaluations();
            let first = e.first().map_or("-".to_string(), |v| format!("{v:.1}"));
            let last = e.last().map_or("-".to_string(), |v| format!("{v:.1}"));
            if l.explores_only() {
                out.push(format!(
                    "{name}: explored around Θ = [c_k {:.4}, c_d {:.4}, k_p {:.4}, k_d {:.4}] (not updated): {} evaluations, R {first} … {last}",
                    t.c_k, t.c_d, t.k_p, t.k_d, e.len()
                ));
                continue;
            }
            out.push(format!(
                "{name}: learned Θ = [c_k {:.4}, c_d {:.4}, k_p {:.4}, k_d {:.4}] after {} updates and {} guard reverts; R {first} → {last}{}",
                t.c_k,
                t.c_d,
                t.k_p,
                t.k_d,
                l.history().len(),
                l.reverts(),
                if l.converged() { " (converged)" } else { "" }
            ));
        }
        out
    }

    /// The learned Θ of every joint, with its history and where exploration left off.
    pub fn params_file<'a>(&self, names: impl Iterator<Item = &'a str>) -> ParamsFile {
        let mut names = names;
        let mut joints = BTreeMap::new();
        let mut history = BTreeMap::new();
        let mut exploration = BTreeMap::new();
        for l in &self.learners {
            let name = names.next().unwrap_or("?").to_string();
            joints.insert(name.clone(), l.theta());
            exploration.insert(name.clone(), l.exploration().state());
            history.insert(name, l.evaluations().to_vec());
        }
        let alg = self.algorithm_name();
        ParamsFile {
            format_version: crate::theta::FORMAT_VERSION,
            kind: crate::theta::KIND.into(),
            joints,
            note: format!("learned online by `ccp run --learn` ({alg})"),
            algorithm: Some(alg.into()),
            history,
            products: BTreeMap::new(),
            settings: self.learners.first().map(|l| *l.params()),
            sources: Vec::new(),
            exploration,
        }
        .with_products()
    }
}
