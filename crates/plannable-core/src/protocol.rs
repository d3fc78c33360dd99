//! The protocol's fixed sizes (PROTOCOL.md, "Vocabulary" and sections 1-2),
//! defined once for every crate.

/// Values of one Meta-World action: xyz of the mocap target and grip effort.
pub const ACTION_DIM: usize = 4;
/// Env steps (actions) per control step.
pub const ENV_STEPS_PER_BLOCK: usize = 2;
/// Values of one action block: [`ENV_STEPS_PER_BLOCK`] consecutive actions.
pub const BLOCK_DIM: usize = ACTION_DIM * ENV_STEPS_PER_BLOCK;
/// Values of the full Meta-World observation.
pub const OBS_DIM: usize = 39;
/// Values of the low-dimensional state the exact critic scores: hand
/// position (3), gripper opening (1), first object position (3).
pub const STATE_DIM: usize = 7;
/// Env-step frames in an observation history (what one latent state sees).
pub const HISTORY_FRAMES: usize = 16;
/// Side of a rendered frame in pixels.
pub const FRAME_SIZE: usize = 256;
/// Env actions an episode may take before it ends unsolved.
pub const EPISODE_ENV_STEPS: usize = 200;
/// Control steps an episode may take ([`EPISODE_ENV_STEPS`] in blocks).
pub const EPISODE_BLOCKS: usize = EPISODE_ENV_STEPS / ENV_STEPS_PER_BLOCK;
/// The reset seed of evaluation episode 0: episode `e` resets with `10000 + e`.
pub const EVAL_SEED_BASE: u64 = 10_000;
