//! Encoding live observations exactly as the training cache was encoded:
//! the same encoder (and weights), the same token pooling, the cache's
//! storage precision, then the checkpoint's standardisation with the
//! training split's statistics.

use crate::frame_history::{histories, MissingFrame};
use plannable_data::latents::LatentDtype;
use plannable_encoders::{EncodeError, Encoder, TokenSpec};
use plannable_model::Standardiser;
use plannable_sim::Frame;
use tch::{Device, Kind, Tensor};

/// A frozen encoder with the token reduction, precision and statistics of
/// the cache a predictor was trained on.
pub struct LiveEncoder {
    encoder: Box<dyn Encoder>,
    tokens: TokenSpec,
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
            encoder,
            tokens,
            dtype,
            standardiser,
            device,
            batch: batch.max(1),
        }
    }

    /// The encoder's name, as cache manifests record it.
    pub fn name(&self) -> &str {
        self.encoder.name()
    }

    /// The device latents live on.
    pub fn device(&self) -> Device {
        self.device
    }

    /// Standardised latent states `[B, tokens, dim]` (f32, on the device) of
    /// `uint8 [B, 16, 256, 256, 3]` observation histories, in one encoder
    /// call; returns when the device has finished (so timings are the
    /// encoder's).
    pub fn encode(&self, histories: &Tensor) -> Result<Tensor, EncodeError> {
        let histories = histories.to_device(self.device);
        let tokens = tch::no_grad(|| self.encoder.encode(&histories))?;
        let reduced = self
            .tokens
            .reduce(&tokens)
            .expect("the token reduction was checked against the encoder's grid");
        let latents = self.standardiser.apply(&stored(&reduced, self.dtype));
        synchronize(self.device);
        Ok(latents)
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
