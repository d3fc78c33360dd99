//! The columns of the datasets plannable collects (LeRobot v3 feature keys)
//! and their frame rate: what collection writes and encoding reads.

/// Frames per second of a collected dataset: one frame per env step of
/// 12.5 ms simulated time.
pub const FPS: u32 = 80;
/// The image feature: the `corner` camera.
pub const IMAGE_KEY: &str = "observation.images.corner";
/// The 7-d state: hand position, gripper opening, first object position.
pub const STATE_KEY: &str = "observation.state";
/// The full 39-d Meta-World observation.
pub const ENV_STATE_KEY: &str = "observation.environment_state";
/// The 4-d env action taken at the frame (zero at the final frame).
pub const ACTION_KEY: &str = "action";
/// The reward of the frame's action.
pub const REWARD_KEY: &str = "next.reward";
/// Meta-World's success flag after the frame's action.
pub const SUCCESS_KEY: &str = "next.success";
/// True at the episode's final frame.
pub const DONE_KEY: &str = "next.done";
