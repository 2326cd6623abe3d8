//! One offline update from logged roll-outs (`learn-ccp --mode update`): the on-disk step of a
//! robot-in-the-loop optimisation. Because a session logs the roll-outs exactly (ε and r per
//! step, Θ), the update equals the one the online learner computed from the same roll-outs, to
//! the bit; the exploration continues from the distribution the roll-outs were drawn from.

use super::noise::{Exploration, ExplorationState};
use super::pi2::{Rollout, Workspace, N_THETA};
use super::schedule::{apply_update, LearnParams};
use crate::theta::ParamsFile;

/// A cause carried as an error, whatever its module's error type.
type Cause = Box<dyn std::error::Error + Send + Sync>;

/// One logged noisy roll-out.
#[derive(Debug, Clone, PartialEq)]
pub struct LoggedRollout {
    /// The Θ it explored around.
    pub theta: [f64; N_THETA],
    /// ε and the (weighted) cost per step.
    pub rollout: Rollout,
    /// The exploration as drawn, before clamping (ε where the session has no `draws`).
    pub draws: Vec<[f64; N_THETA]>,
}

/// The Θ file the roll-outs are checked against (`--params`): its name in messages, its content.
#[derive(Debug, Clone, Copy)]
pub struct GivenTheta<'a> {
    /// The file, as given.
    pub name: &'a str,
    /// Its content.
    pub file: &'a ParamsFile,
}

/// One joint's update.
#[derive(Debug, Clone, PartialEq)]
pub struct JointUpdate {
    /// The Θ the batch explored around.
    pub from: [f64; N_THETA],
    /// The updated Θ.
    pub next: [f64; N_THETA],
    /// The adapted exploration, for the next batch.
    pub exploration: ExplorationState,
    /// The roll-outs used (K).
    pub rollouts: usize,
}

/// Why an offline update cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum OfflineError {
    /// The Θ file and the sessions name different joints.
    #[error("{file}: Θ for joints {have:?}, but the sessions explored joints {want:?}")]
    Joints {
        /// The Θ file.
        file: String,
        /// Its joints.
        have: Vec<String>,
        /// The sessions' joints.
        want: Vec<String>,
    },
    /// Fewer noisy roll-outs than a batch.
    #[error("joint {joint}: an update needs K = {k} noisy roll-outs, the sessions log {logged}")]
    TooFew {
        /// The joint.
        joint: String,
        /// K.
        k: usize,
        /// The roll-outs logged.
        logged: usize,
    },
    /// The last K roll-outs are not one batch.
    #[error("joint {joint}: the last {k} noisy roll-outs explored around different Θ; record a complete batch")]
    MixedBatch {
        /// The joint.
        joint: String,
        /// K.
        k: usize,
    },
    /// The Θ file's Θ is not the one the batch explored around.
    #[error("{file}: joint {joint}: Θ {want:?}, but the last roll-outs explored around {theta:?}")]
    OtherTheta {
        /// The Θ file.
        file: String,
        /// The joint.
        joint: String,
        /// The file's Θ.
        want: [f64; N_THETA],
        /// The batch's.
        theta: [f64; N_THETA],
    },
    /// The Θ file's exploration state does not fit the learning settings.
    #[error("{file}: joint {joint}: {source}")]
    Resume {
        /// The Θ file.
        file: String,
        /// The joint.
        joint: String,
        /// Why.
        source: Cause,
    },
    /// The update or the adaptation failed.
    #[error("joint {joint}: {source}")]
    Update {
        /// The joint.
        joint: String,
        /// Why.
        source: super::pi2::UpdateError,
    },
}

/// Refuses a Θ file whose joints are not the ones the sessions explored.
pub fn check_joints<'a>(
    given: GivenTheta,
    explored: impl IntoIterator<Item = &'a String>,
) -> Result<(), OfflineError> {
    let have: Vec<String> = given.file.joints.keys().cloned().collect();
    let want: Vec<String> = explored.into_iter().cloned().collect();
    match have == want {
        true => Ok(()),
        false => Err(OfflineError::Joints {
            file: given.name.into(),
            have,
            want,
        }),
    }
}

/// The update of `joint` from its last K logged roll-outs (`logged`, in order), checked against
/// `given` when there is one; the exploration continues from the Θ file's state, else from the
/// configuration's σ (as the online learner's first batch).
pub fn update_joint(
    joint: &str,
    logged: &[LoggedRollout],
    given: Option<GivenTheta>,
    p: &LearnParams,
) -> Result<JointUpdate, OfflineError> {
    let k = p.update.rollouts;
    if logged.len() < k {
        return Err(OfflineError::TooFew {
            joint: joint.into(),
            k,
            logged: logged.len(),
        });
    }
    let batch = &logged[logged.len() - k..];
    let theta = batch[0].theta;
    if batch.iter().any(|l| l.theta != theta) {
        return Err(OfflineError::MixedBatch {
            joint: joint.into(),
            k,
        });
    }
    if let Some(g) = given {
        if let Some(t) = g.file.joints.get(joint) {
            let want = t.to_array();
            if want != theta {
                return Err(OfflineError::OtherTheta {
                    file: g.name.into(),
                    joint: joint.into(),
                    want,
                    theta,
                });
            }
        }
    }
    let failed = |source| OfflineError::Update {
        joint: joint.into(),
        source,
    };
    let rollouts: Vec<Rollout> = batch.iter().map(|l| l.rollout.clone()).collect();
    let draws: Vec<_> = batch.iter().map(|l| l.draws.clone()).collect();
    let next = apply_update(&theta, &rollouts, p).map_err(failed)?;
    let state = given.and_then(|g| g.file.exploration.get(joint).map(|s| (g.name, s)));
    let mut noise = match state {
        Some((name, state)) => Exploration::resume(p, state).map_err(|e| OfflineError::Resume {
            file: name.into(),
            joint: joint.into(),
            source: e.into(),
        })?,
        None => Exploration::new(p),
    };
    noise
        .adapt(&mut Workspace::default(), &theta, &rollouts, &draws, p)
        .map_err(failed)?;
    Ok(JointUpdate {
        from: theta,
        next,
        exploration: noise.state(),
        rollouts: k,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn logged(theta: [f64; N_THETA], k: usize) -> LoggedRollout {
        LoggedRollout {
            theta,
            rollout: Rollout {
                eps: vec![[0.1 * k as f64, 0.0, 0.0, 0.0]; 50],
                cost: (0..50).map(|i| (i + k) as f64).collect(),
            },
            draws: vec![[0.1 * k as f64, 0.0, 0.0, 0.0]; 50],
        }
    }

    #[test]
    fn an_update_needs_a_complete_batch_around_one_theta() {
        let p = LearnParams::default();
        let k = p.update.rollouts;
        let theta = [1.0, 0.1, 1.0, 0.01];
        let few: Vec<_> = (0..k - 1).map(|i| logged(theta, i)).collect();
        assert!(matches!(
            update_joint("knee", &few, None, &p),
            Err(OfflineError::TooFew { logged, .. }) if logged == k - 1
        ));
        let mut mixed: Vec<_> = (0..k).map(|i| logged(theta, i)).collect();
        mixed[k - 1].theta[0] = 2.0;
        assert!(matches!(
            update_joint("knee", &mixed, None, &p),
            Err(OfflineError::MixedBatch { .. })
        ));
        let batch: Vec<_> = (0..k).map(|i| logged(theta, i)).collect();
        let u = update_joint("knee", &batch, None, &p).expect("a complete batch");
        assert_eq!((u.from, u.rollouts), (theta, k));
        let rollouts: Vec<Rollout> = batch.iter().map(|l| l.rollout.clone()).collect();
        assert_eq!(
            u.next,
            apply_update(&theta, &rollouts, &p).unwrap(),
            "the online rule"
        );
    }
}
