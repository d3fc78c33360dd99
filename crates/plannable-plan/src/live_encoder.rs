//! Encoding live observations exactly as the training cache was encoded:
//! the same encoder (and weights) and token pooling, or the same privileged
//! state (the perfect-perception control, read from the observation), the
//! cache's storage precision, then the checkpoint's standardisation with the
//! training split's statistics.

use crate::closed_loop::Demonstration;
use crate::frame_history::{histories, MissingFrame};
use plannable_data::latents::LatentDtype;
use plannable_encoders::{EncodeError, Encoder, PrivilegedState, TokenSpec};
use plannable_model::Standardiser;
use plannable_sim::{Frame, Observation};
use tch::{Device, Kind, Tensor};

/// What turns an observation into a latent state.
enum Perception {
    /// A frozen encoder of the 16-frame history, with its token reduction.
    Frames {
        encoder: Box<dyn Encoder>,
        tokens: TokenSpec,
    },
    /// The simulator's own state: no frames needed.
    State(PrivilegedState),
}

/// A frozen encoder (or privileged state) with the token reduction,
/// precision and statistics of the cache a predictor was trained on.
pub struct LiveEncoder {
    perception: Perception,
    dtype: LatentDtype,
    standardiser: Standardiser,
    device: Device,
    batch: usize,
}

impl LiveEncoder {
    /// Wraps `encoder` (already on `device`); `tokens` must fit its grid
    /// (checked by the caller with [`TokenSpec::check`]). Histories are
    /// encoded `batch` at a time.
    pub fn new(
        encoder: Box<dyn Encoder>,
        tokens: TokenSpec,
        dtype: LatentDtype,
        standardiser: Standardiser,
        device: Device,
        batch: usize,
    ) -> LiveEncoder {
        LiveEncoder {
            perception: Perception::Frames { encoder, tokens },
            dtype,
            standardiser,
            device,
            batch: batch.max(1),
        }
    }

    /// `encoder`'s latents with `tokens` as they come, in f32 and without
    /// standardisation (mean 0, std 1): for benchmarks and tests of an
    /// untrained predictor, which has no training statistics. `tokens` must
    /// fit its grid, as for [`LiveEncoder::new`].
    pub fn unstandardised(
        encoder: Box<dyn Encoder>,
        tokens: TokenSpec,
        device: Device,
        batch: usize,
    ) -> LiveEncoder {
        let (_, dim) = encoder.output_shape();
        let standardiser = Standardiser::identity(tokens.tokens(), dim);
        LiveEncoder::new(
            encoder,
            tokens,
            LatentDtype::F32,
            standardiser,
            device,
            batch,
        )
    }

    /// Privileged-state latents (one token of the state's values) with the
    /// cache's precision and statistics.
    pub fn state(
        state: PrivilegedState,
        dtype: LatentDtype,
        standardiser: Standardiser,
        device: Device,
    ) -> LiveEncoder {
        LiveEncoder {
            perception: Perception::State(state),
            dtype,
            standardiser,
            device,
            batch: 1,
        }
    }

    /// The encoder's name, as cache manifests record it.
    pub fn name(&self) -> &str {
        match &self.perception {
            Perception::Frames { encoder, .. } => encoder.name(),
            Perception::State(s) => s.manifest_name(),
        }
    }

    /// Whether latents are encoded from rendered frames (else they are read
    /// from observations, and nothing needs rendering).
    pub fn needs_frames(&self) -> bool {
        matches!(self.perception, Perception::Frames { .. })
    }

    /// The device latents live on.
    pub fn device(&self) -> Device {
        self.device
    }

    /// Standardised latent states `[B, tokens, dim]` (f32, on the device) of
    /// `uint8 [B, 16, 256, 256, 3]` observation histories, in one encoder
    /// call; returns when the device has finished (so timings are the
    /// encoder's).
    ///
    /// # Panics
    ///
    /// For privileged-state latents, which are not made from frames.
    pub fn encode(&self, histories: &Tensor) -> Result<Tensor, EncodeError> {
        let Perception::Frames { encoder, tokens } = &self.perception else {
            panic!("privileged-state latents are read from observations, not frames");
        };
        let histories = histories.to_device(self.device);
        let tokens_out = tch::no_grad(|| encoder.encode(&histories))?;
        let reduced = tokens
            .reduce(&tokens_out)
            .expect("the token reduction was checked against the encoder's grid");
        Ok(self.finish(&reduced))
    }

    /// Standardised privileged-state latents `[B, 1, dim]` of observations.
    ///
    /// # Panics
    ///
    /// For an encoder of frames.
    pub fn encode_observations(&self, observations: &[Observation]) -> Tensor {
        let Perception::State(state) = self.perception else {
            panic!("an encoder's latents are made from frames, not observations");
        };
        let values: Vec<f32> = observations
            .iter()
            .flat_map(|o| state.latent(&o.0))
            .collect();
        let raw =
            Tensor::from_slice(&values).reshape([observations.len() as i64, 1, state.dim() as i64]);
        self.finish(&raw.to_device(self.device))
    }

    /// Rounds `latents` `[B, tokens, dim]` to the cache's precision and
    /// standardises them; returns when the device has finished.
    fn finish(&self, latents: &Tensor) -> Tensor {
        let latents = self.standardiser.apply(&stored(latents, self.dtype));
        synchronize(self.device);
        latents
    }

    /// The standardised latent states `[ends.len(), tokens, dim]` of the
    /// histories ending at env steps `ends` of a recorded rollout
    /// (`frame(step)`: the frame after env step `step`), encoded in batches.
    pub fn encode_steps<'a>(
        &self,
        frame: impl Fn(usize) -> Option<&'a Frame> + Copy,
        ends: &[usize],
    ) -> Result<Tensor, LiveEncodeError> {
        let mut parts = Vec::new();
        for chunk in ends.chunks(self.batch) {
            parts.push(self.encode(&histories(frame, chunk)?)?);
        }
        Ok(Tensor::cat(&parts, 0))
    }

    /// The standardised latent states `[points.len(), tokens, dim]` of the
    /// demonstration points `points` (indices into `demo.points`): encoded
    /// from the demonstration's frames, or read from its observations.
    pub fn encode_demo_points(
        &self,
        demo: &Demonstration,
        points: &[usize],
    ) -> Result<Tensor, LiveEncodeError> {
        if self.needs_frames() {
            let steps = demo.point_steps();
            let ends: Vec<usize> = points.iter().map(|&i| steps[i]).collect();
            self.encode_steps(|s| demo.frames.get(s), &ends)
        } else {
            let observations: Vec<Observation> = points.iter().map(|&i| demo.points[i]).collect();
            Ok(self.encode_observations(&observations))
        }
    }
}

/// Waits for the work queued on `device` (a no-op on the CPU), so that the
/// wall time of a step is spent in it rather than at the next copy.
pub fn synchronize(device: Device) {
    if let Device::Cuda(index) = device {
        tch::Cuda::synchronize(index as i64);
    }
}

/// What can stop encoding a recorded rollout.
#[derive(Debug, thiserror::Error)]
pub enum LiveEncodeError {
    /// The encoder failed.
    #[error(transparent)]
    Encode(#[from] EncodeError),
    /// A frame the histories need is absent.
    #[error(transparent)]
    Frame(#[from] MissingFrame),
}

/// Latents rounded as a cache of `dtype` stores them (f16 caches hold
/// half-precision values, so live latents are rounded the same way).
fn stored(latents: &Tensor, dtype: LatentDtype) -> Tensor {
    let latents = latents.to_kind(Kind::Float);
    match dtype {
        LatentDtype::F32 => latents,
        LatentDtype::F16 => latents.to_kind(Kind::Half).to_kind(Kind::Float),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_precision_caches_round_like_the_cache_writer() {
        let values = [0.1f32, 1.0 / 3.0, 1234.567, -2.0e-5];
        let rounded: Vec<f32> =
            Vec::try_from(stored(&Tensor::from_slice(&values), LatentDtype::F16)).unwrap();
        let expected: Vec<f32> = values
            .iter()
            .map(|&v| half::f16::from_f32(v).to_f32())
            .collect();
        assert_eq!(rounded, expected);
        let kept: Vec<f32> =
            Vec::try_from(stored(&Tensor::from_slice(&values), LatentDtype::F32)).unwrap();
        assert_eq!(kept, values);
    }
}
