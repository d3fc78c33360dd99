//! The perfect-perception control: latents that are the simulator's own
//! state instead of an image encoding. **Privileged state, not an encoder.**
//!
//! With the exact-dynamics critic (true dynamics, true state) and a learned
//! critic on visual latents, a learned critic on these latents (learned
//! dynamics, true state) splits a planning failure into prediction,
//! perception and score geometry. A latent state is one token: the 7-d state
//! the exact critic scores (`state`: hand position, gripper opening, first
//! object position, `obs[0:7]`) or the full 39-d observation (`state:obs`),
//! taken at the state's last env step (frame `2t`, where an encoder's history
//! ends). Caches are made from a collected dataset's state columns, with no
//! rendering; the live loop reads the worker's observation.

use plannable_core::protocol::{OBS_DIM, STATE_DIM};
use plannable_data::columns::{ENV_STATE_KEY, STATE_KEY};

/// Which part of the simulator's state the latents hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PrivilegedState {
    /// The 7-d state `obs[0:7]` the exact critic scores.
    State7,
    /// The full 39-d Meta-World observation.
    Observation,
}

impl PrivilegedState {
    /// The names `plannable encode --encoder` takes.
    pub const NAMES: [&'static str; 2] = ["state", "state:obs"];

    /// The privileged state `name` selects (`state` or `state:obs`), if any.
    pub fn from_zoo_name(name: &str) -> Option<PrivilegedState> {
        match name {
            "state" => Some(PrivilegedState::State7),
            "state:obs" => Some(PrivilegedState::Observation),
            _ => None,
        }
    }

    /// The privileged state a cache manifest names (`state`, `state-obs`), if any.
    pub fn from_manifest_name(name: &str) -> Option<PrivilegedState> {
        match name {
            "state" => Some(PrivilegedState::State7),
            "state-obs" => Some(PrivilegedState::Observation),
            _ => None,
        }
    }

    /// The name written in cache manifests.
    pub fn manifest_name(self) -> &'static str {
        match self {
            PrivilegedState::State7 => "state",
            PrivilegedState::Observation => "state-obs",
        }
    }

    /// Values per latent state (one token).
    pub fn dim(self) -> usize {
        match self {
            PrivilegedState::State7 => STATE_DIM,
            PrivilegedState::Observation => OBS_DIM,
        }
    }

    /// The dataset column the latents are read from.
    pub fn column(self) -> &'static str {
        match self {
            PrivilegedState::State7 => STATE_KEY,
            PrivilegedState::Observation => ENV_STATE_KEY,
        }
    }

    /// What the latents are, in words (the cache manifest's `preprocessing`,
    /// which the planner checks a checkpoint against).
    pub fn description(self) -> &'static str {
        match self {
            PrivilegedState::State7 => "privileged simulator state, not an encoder: obs[0:7] (hand position, gripper opening, first object position) at the state's last env step, as one token",
            PrivilegedState::Observation => "privileged simulator state, not an encoder: the full 39-d observation at the state's last env step, as one token",
        }
    }

    /// The latent of an observation: the selected values as f32.
    pub fn latent(self, obs: &[f64; OBS_DIM]) -> Vec<f32> {
        obs[..self.dim()].iter().map(|&v| v as f32).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_latents_are_the_leading_observation_values() {
        for name in PrivilegedState::NAMES {
            let s = PrivilegedState::from_zoo_name(name).unwrap();
            assert_eq!(
                PrivilegedState::from_manifest_name(s.manifest_name()),
                Some(s)
            );
        }
        assert_eq!(PrivilegedState::from_zoo_name("pixels"), None);
        let obs: [f64; OBS_DIM] = std::array::from_fn(|i| i as f64 * 0.5);
        assert_eq!(
            PrivilegedState::State7.latent(&obs),
            vec![0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
        );
        assert_eq!(PrivilegedState::Observation.latent(&obs).len(), OBS_DIM);
    }
}
