//! The [`Env`] trait every simulator backend implements, and the values it
//! trades in.

use crate::error::SimError;
use crate::tasks::Task;
use plannable_core::protocol::{ACTION_DIM, OBS_DIM, STATE_DIM};
use serde::{Deserialize, Serialize};

/// One env action: xyz mocap displacement and grip effort, each in [-1, 1].
pub type Action = [f32; ACTION_DIM];
/// The 7-d state `obs[0:7]`.
pub type State7 = [f64; STATE_DIM];

/// One 39-d Meta-World observation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation(pub [f64; OBS_DIM]);

impl Observation {
    /// The 7-d state: hand position, gripper opening, first object position.
    pub fn state7(&self) -> State7 {
        self.0[..STATE_DIM].try_into().expect("7 of 39")
    }

    /// Whether two observations are identical bit for bit (NaN-safe).
    pub fn bit_eq(&self, other: &Observation) -> bool {
        self.0
            .iter()
            .zip(other.0.iter())
            .all(|(a, b)| a.to_bits() == b.to_bits())
    }
}

/// How frames are rendered: size, camera and scene quality.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RenderSettings {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// MuJoCo camera name (`corner` in the protocol).
    pub camera: String,
    /// Fast scene flags: no multisampling, shadows or reflections.
    pub fast: bool,
}

impl Default for RenderSettings {
    /// The protocol's rendering: 256x256 from the `corner` camera, fast scene.
    fn default() -> Self {
        RenderSettings {
            width: 256,
            height: 256,
            camera: "corner".into(),
            fast: true,
        }
    }
}

/// The render settings a worker actually applied, recorded with every dataset.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct AppliedRender {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// MuJoCo camera name.
    pub camera: String,
    /// Whether the fast scene settings were asked for.
    pub fast: bool,
    /// `model.vis.quality.offsamples` (multisampling; 0 when fast).
    pub offsamples: i64,
    /// Whether shadows are rendered.
    pub shadows: bool,
    /// Whether reflections are rendered.
    pub reflections: bool,
    /// How the raw image was flipped to stand upright (`both` for `corner`).
    pub flip: String,
    /// The MuJoCo GL backend (`egl` or `osmesa`).
    #[serde(default)]
    pub gl: String,
}

/// One RGB frame, row-major, 3 bytes a pixel, upright.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Frame {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `height * width * 3` bytes.
    pub rgb: Vec<u8>,
}

/// Which frames a step request renders, ordered from the least to the most
/// demanding (so two requests combine with `max`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum RenderWhen {
    /// No frames.
    Never,
    /// One frame after the last action.
    Last,
    /// One frame after every action.
    Every,
}

impl RenderWhen {
    /// The protocol's name for this choice.
    pub fn wire_name(self) -> &'static str {
        match self {
            RenderWhen::Never => "none",
            RenderWhen::Last => "last",
            RenderWhen::Every => "all",
        }
    }
}

/// What a run of env actions produced.
#[derive(Clone, Debug, PartialEq)]
pub struct StepOutcome {
    /// The observation after each action.
    pub obs: Vec<Observation>,
    /// The reward of each action.
    pub reward: Vec<f64>,
    /// `info["success"]` after each action.
    pub success: Vec<bool>,
    /// Whether the env's own path-length limit was reached.
    pub truncated: bool,
    /// The frames asked for by [`RenderWhen`].
    pub frames: Vec<Frame>,
}

/// An opaque, bit-exact snapshot of a simulator's state.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SimState(pub Vec<u8>);

/// The per-step 7-d states of a batch of candidate action sequences simulated
/// from one state.
#[derive(Clone, Debug, PartialEq)]
pub struct BranchOutcome {
    /// Number of candidates.
    pub candidates: usize,
    /// Env steps per candidate.
    pub steps: usize,
    /// `candidates * steps` states, candidate-major.
    pub states: Vec<State7>,
    /// `candidates * steps` success flags, when they were asked for.
    pub success: Option<Vec<bool>>,
    /// Seconds the simulator spent on the request (the rest of its wall time
    /// is transport).
    pub worker_seconds: f64,
}

impl BranchOutcome {
    /// The states of candidate `i`, one per env step.
    pub fn candidate(&self, i: usize) -> &[State7] {
        &self.states[i * self.steps..(i + 1) * self.steps]
    }
}

/// A simulator that can reset to a seeded initial state, step, render, act as
/// its own scripted expert, snapshot itself and roll out batches of branches.
pub trait Env {
    /// The task this env simulates.
    fn task(&self) -> Task;

    /// Resets to the initial state that `seed` determines, rendering the first
    /// frame when asked.
    fn reset(&mut self, seed: u64, render: bool) -> Result<(Observation, Option<Frame>), SimError>;

    /// Applies the actions in order.
    fn step(&mut self, actions: &[Action], render: RenderWhen) -> Result<StepOutcome, SimError>;

    /// Renders the current state.
    fn render(&mut self) -> Result<Frame, SimError>;

    /// The scripted expert's action for the current observation.
    fn expert_action(&mut self) -> Result<Action, SimError>;

    /// Takes a bit-exact snapshot.
    fn save_state(&mut self) -> Result<SimState, SimError>;

    /// Restores a snapshot; returns the observation current when it was taken.
    fn restore_state(&mut self, state: &SimState) -> Result<Observation, SimError>;

    /// Simulates each of `candidates.len() / steps` action sequences of
    /// `steps` env actions from the current state (candidate-major), restoring
    /// the state after each; the env is left as it was.
    fn branch(
        &mut self,
        candidates: &[Action],
        steps: usize,
        with_success: bool,
    ) -> Result<BranchOutcome, SimError>;
}
