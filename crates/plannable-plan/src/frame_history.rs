//! Observation histories cut from rendered frames exactly as `plannable
//! encode` cuts them from a collected episode: the history of control step
//! `t` is the 16 frames ending at env step `2t`, the first frame repeated
//! before the episode starts ([`history_indices`]).

use plannable_encoders::stage::history_indices;
use plannable_encoders::{FRAME_SIZE, HISTORY_FRAMES};
use plannable_sim::Frame;
use std::collections::VecDeque;
use tch::Tensor;

/// A frame a history needs was never rendered (or already dropped).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("the observation history ending at env step {end} needs the frame of env step {missing}, which was not rendered")]
pub struct MissingFrame {
    /// The last env step of the history.
    pub end: usize,
    /// The env step whose frame is absent.
    pub missing: usize,
}

/// The histories ending at env steps `ends`, as `uint8 [ends.len(), 16, 256,
/// 256, 3]`, with `frame(step)` the frame rendered after env step `step`.
pub fn histories<'a>(
    frame: impl Fn(usize) -> Option<&'a Frame>,
    ends: &[usize],
) -> Result<Tensor, MissingFrame> {
    let mut bytes = Vec::with_capacity(ends.len() * HISTORY_FRAMES * FRAME_SIZE * FRAME_SIZE * 3);
    let (mut height, mut width) = (FRAME_SIZE as i64, FRAME_SIZE as i64);
    for &end in ends {
        for step in history_indices(end) {
            let step = step as usize;
            let f = frame(step).ok_or(MissingFrame { end, missing: step })?;
            (height, width) = (i64::from(f.height), i64::from(f.width));
            bytes.extend_from_slice(&f.rgb);
        }
    }
    Ok(Tensor::from_slice(&bytes).view([
        ends.len() as i64,
        HISTORY_FRAMES as i64,
        height,
        width,
        3,
    ]))
}

/// The frames of the last 16 env steps of a live episode, by env step.
#[derive(Debug, Default)]
pub struct FrameHistory {
    frames: VecDeque<(usize, Frame)>,
}

impl FrameHistory {
    /// An empty history.
    pub fn new() -> FrameHistory {
        FrameHistory::default()
    }

    /// Adds the frame rendered after env step `step` (steps increase) and
    /// drops the frames no history ending at `step` or later needs.
    pub fn push(&mut self, step: usize, frame: Frame) {
        debug_assert!(self.frames.back().is_none_or(|(s, _)| *s < step));
        self.frames.push_back((step, frame));
        while self
            .frames
            .front()
            .is_some_and(|(s, _)| s + HISTORY_FRAMES <= step)
        {
            self.frames.pop_front();
        }
    }

    /// The history ending at env step `end`, `uint8 [1, 16, 256, 256, 3]`.
    pub fn history(&self, end: usize) -> Result<Tensor, MissingFrame> {
        histories(
            |step| self.frames.iter().find(|(s, _)| *s == step).map(|(_, f)| f),
            &[end],
        )
    }
}

/// A 256x256 frame whose every byte is `value` (for tests).
#[cfg(test)]
pub(crate) fn uniform_frame(value: u8) -> Frame {
    Frame {
        width: FRAME_SIZE as u32,
        height: FRAME_SIZE as u32,
        rgb: vec![value; FRAME_SIZE * FRAME_SIZE * 3],
    }
}

#[cfg(test)]
mod tests {
    use super::uniform_frame as frame;
    use super::*;

    /// The first byte of each of the 16 frames of a `[1, 16, ...]` history.
    fn frame_values(h: &Tensor) -> Vec<u8> {
        (0..HISTORY_FRAMES as i64)
            .map(|k| h.int64_value(&[0, k, 0, 0, 0]) as u8)
            .collect()
    }

    #[test]
    fn live_histories_equal_the_encode_stage_cut() {
        let mut live = FrameHistory::new();
        let all: Vec<Frame> = (0..40u8).map(frame).collect();
        for (step, f) in all.iter().enumerate() {
            live.push(step, f.clone());
            if step % 2 == 0 {
                let h = live.history(step).unwrap();
                assert_eq!(h.size(), [1, 16, 256, 256, 3]);
                let expected: Vec<u8> = history_indices(step).iter().map(|&i| i as u8).collect();
                assert_eq!(frame_values(&h), expected, "step {step}");
                let offline = histories(|s| all.get(s), &[step]).unwrap();
                assert!(offline.equal(&h));
            }
        }
        assert_eq!(
            live.frames.len(),
            HISTORY_FRAMES,
            "older frames are dropped"
        );
    }

    #[test]
    fn a_frame_never_rendered_is_named() {
        let mut live = FrameHistory::new();
        live.push(0, frame(0));
        live.push(2, frame(2));
        assert_eq!(
            live.history(2).unwrap_err(),
            MissingFrame { end: 2, missing: 1 }
        );
    }
}
