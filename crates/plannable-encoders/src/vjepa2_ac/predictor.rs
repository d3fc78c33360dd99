//! The action-conditioned predictor (`VisionTransformerPredictorAC`) and
//! the autoregressive imagination of `cem`'s rollout; see the module docs.

use super::{
    compute_new_pose, normalize_reps, FolderConfig, PredictorConfig, Vjepa2AcError, MODEL_TYPE,
};
use crate::rope::{grid_positions, Rope, RopeLayout};
use crate::vit::{Block, HfFolder, LayerNorm, Linear, LoadError, SelfAttention};
use std::path::Path;
use tch::{Device, Kind, Tensor};

/// The tokens put before each frame's patches: action, then state.
const COND_TOKENS: i64 = 2;

/// The V-JEPA 2-AC predictor on one device (float32, inference only).
pub struct Vjepa2AcPredictor {
    config: PredictorConfig,
    device: Device,
    predictor_embed: Linear,
    action_encoder: Linear,
    state_encoder: Linear,
    blocks: Vec<Block>,
    predictor_norm: LayerNorm,
    predictor_proj: Linear,
}

/// An imagined trajectory ([`Vjepa2AcPredictor::rollout`]).
pub struct Rollout {
    /// The imagined layer-normed latents `[B, K, N, E]`.
    pub latents: Tensor,
    /// The states `[B, C + K, 7]`: the context's, then one after each candidate action.
    pub states: Tensor,
}

impl Vjepa2AcPredictor {
    /// Loads `dir/config.json` (`model_type` `vjepa2_ac`) and
    /// `dir/predictor.safetensors` onto `device`, checking every tensor's
    /// name and shape against the config's `predictor` sizes.
    pub fn load(dir: &Path, device: Device) -> Result<Vjepa2AcPredictor, LoadError> {
        let folder: HfFolder<FolderConfig> =
            HfFolder::read_with(dir, &[MODEL_TYPE], device, "predictor.safetensors")?;
        let c = folder.config.predictor.clone();
        if c.use_extrinsics {
            return Err(folder.unsupported("predictor.use_extrinsics true".into()));
        }
        if c.embed_dim != folder.config.vit.embed_dim {
            return Err(folder.unsupported(format!(
                "predictor.embed_dim {} with an encoder of width {}",
                c.embed_dim, folder.config.vit.embed_dim
            )));
        }
        // 4 input linears, 12 tensors a block, the final norm and projection.
        folder.require_tensor_count(
            (8 + 12 * c.depth + 4) as usize,
            &format!("{} predictor blocks", c.depth),
        )?;
        let d = c.predictor_embed_dim;
        let cfg = folder.block_config(d, c.num_heads, c.mlp_hidden_dim, c.layer_norm_eps)?;
        let vb = folder.weights();
        // Present in every checkpoint, unused without extrinsics: checked, not kept.
        Linear::load(&vb.pp("extrinsics_encoder"), c.action_dim - 1, d, true)?;
        let blocks = (0..c.depth)
            .map(|i| {
                let block = vb.pp("predictor_blocks").pp(i);
                let attn = block.pp("attn");
                let qkv = Linear::load(&attn.pp("qkv"), d, 3 * d, c.qkv_bias)?;
                let attention = SelfAttention::load(qkv, &attn.pp("proj"), &cfg)?;
                Block::load(&block, ["norm1", "norm2"], attention, &cfg)
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Vjepa2AcPredictor {
            predictor_embed: Linear::load(&vb.pp("predictor_embed"), c.embed_dim, d, true)?,
            action_encoder: Linear::load(&vb.pp("action_encoder"), c.action_dim, d, true)?,
            state_encoder: Linear::load(&vb.pp("state_encoder"), c.state_dim, d, true)?,
            blocks,
            predictor_norm: LayerNorm::load(&vb.pp("predictor_norm"), &cfg)?,
            predictor_proj: Linear::load(&vb.pp("predictor_proj"), d, c.embed_dim, true)?,
            config: c,
            device,
        })
    }

    /// The sizes it was loaded with.
    pub fn config(&self) -> &PredictorConfig {
        &self.config
    }

    /// The device it runs on.
    pub fn device(&self) -> Device {
        self.device
    }

    /// The reference's `forward(x, actions, states)`: latents `z [B, T*N,
    /// E]` (N = tokens per frame), `actions [B, T, 7]`, `states [B, T, 7]`
    /// to predicted latents `[B, T*N, E]` (frame `t` predicts frame `t+1`;
    /// not layer-normed), on the model's device, float32.
    pub fn forward(
        &self,
        z: &Tensor,
        actions: &Tensor,
        states: &Tensor,
    ) -> Result<Tensor, Vjepa2AcError> {
        let c = &self.config;
        let n = c.tokens_per_frame();
        let zs = z.size();
        if zs.len() != 3 || zs[1] == 0 || zs[1] % n != 0 || zs[2] != c.embed_dim {
            return Err(Vjepa2AcError::Shape {
                what: "the latents",
                got: zs,
                expected: format!("[B, T * {n}, {}]", c.embed_dim),
            });
        }
        let (b, t) = (zs[0], zs[1] / n);
        for (what, x, dim) in [
            ("the actions", actions, c.action_dim),
            ("the states", states, c.state_dim),
        ] {
            if x.size() != [b, t, dim] {
                return Err(Vjepa2AcError::Shape {
                    what,
                    got: x.size(),
                    expected: format!("[{b}, {t}, {dim}] (batch and frames of the latents)"),
                });
            }
        }
        if t > c.max_frames {
            return Err(Vjepa2AcError::TooManyFrames {
                frames: t,
                max: c.max_frames,
            });
        }
        let d = c.predictor_embed_dim;
        let on = |x: &Tensor| x.to_device(self.device).to_kind(Kind::Float);
        Ok(tch::no_grad(|| {
            let x = self.predictor_embed.forward(&on(z)).view([b, t, n, d]);
            let a = self.action_encoder.forward(&on(actions)).unsqueeze(2);
            let s = self.state_encoder.forward(&on(states)).unsqueeze(2);
            let x = Tensor::cat(&[a, s, x], 2).flatten(1, 2);
            let mask = block_causal_mask(t, n + COND_TOKENS, self.device);
            let rope = Rope::new(&self.positions(t), d / c.num_heads, RopeLayout::Tiled);
            let rotate = |q: &Tensor| rope.apply(q);
            let x = self.blocks.iter().fold(x, |x, block| {
                block.forward_masked(&x, Some(&rotate), Some(&mask))
            });
            let x = x
                .view([b, t, n + COND_TOKENS, d])
                .narrow(2, COND_TOKENS, n)
                .reshape([b, t * n, d]);
            self.predictor_proj
                .forward(&self.predictor_norm.forward(&x))
        }))
    }

    /// The RoPE (depth, height, width) positions of the `t * (2 + N)`
    /// tokens: depth the frame index for every token; height and width the
    /// patch's row and column (scaled by `grid / H = 1`), and 0 (no turn)
    /// for the action and state tokens, which the reference turns on the
    /// depth segment only.
    fn positions(&self, t: i64) -> [Tensor; 3] {
        let c = &self.config;
        let per_frame = c.tokens_per_frame() + COND_TOKENS;
        let [_, rows, cols] = grid_positions(
            c.tokens_per_frame(),
            c.grid_height,
            c.grid_width,
            self.device,
        );
        let cond = Tensor::zeros([COND_TOKENS], (Kind::Float, self.device));
        let frame = |p: Tensor| Tensor::cat(&[cond.shallow_clone(), p], 0).repeat([t]);
        let depth = Tensor::arange(t, (Kind::Float, self.device))
            .repeat_interleave_self_int(per_frame, 0, None);
        [depth, frame(rows), frame(cols)]
    }

    /// `cem`'s rollout with given candidate actions, batched over the candidates:
    /// from `context` latents `[C, N, E]` (layer-normed, as
    /// [`crate::Vjepa2AcEncoder`] makes them), the context's states `[C,
    /// 7]` and the `C - 1` actions between them `[C-1, 7]`, imagines the
    /// `K` frames after the candidate action sequences `[B, K, 7]`. Step `h`
    /// runs the predictor on the whole trajectory (`C + h` frames, the
    /// actions so far, the states so far), keeps its last frame, layer-norms
    /// it ([`normalize_reps`]) and moves each state by [`compute_new_pose`]
    /// with the step's action. `C + K - 1` must not exceed `max_frames`.
    pub fn rollout(
        &self,
        context: &Tensor,
        context_states: &Tensor,
        context_actions: &Tensor,
        candidates: &Tensor,
    ) -> Result<Rollout, Vjepa2AcError> {
        let c = &self.config;
        let n = c.tokens_per_frame();
        let cs = context.size();
        if cs.len() != 3 || cs[0] == 0 || cs[1] != n || cs[2] != c.embed_dim {
            return Err(Vjepa2AcError::Shape {
                what: "the context latents",
                got: cs,
                expected: format!("[C >= 1, {n}, {}]", c.embed_dim),
            });
        }
        let frames_c = cs[0];
        let shape_err = |what, x: &Tensor, expected: String| Vjepa2AcError::Shape {
            what,
            got: x.size(),
            expected,
        };
        if context_states.size() != [frames_c, c.state_dim] {
            return Err(shape_err(
                "the context states",
                context_states,
                format!("[{frames_c}, {}]", c.state_dim),
            ));
        }
        if context_actions.size() != [frames_c - 1, c.action_dim] {
            return Err(shape_err(
                "the context actions",
                context_actions,
                format!("[{}, {}]", frames_c - 1, c.action_dim),
            ));
        }
        let ks = candidates.size();
        if ks.len() != 3 || ks[1] == 0 || ks[2] != c.action_dim {
            return Err(shape_err(
                "the candidate actions",
                candidates,
                format!("[B, K >= 1, {}]", c.action_dim),
            ));
        }
        let (b, k) = (ks[0], ks[1]);
        if frames_c + k - 1 > c.max_frames {
            return Err(Vjepa2AcError::TooManyFrames {
                frames: frames_c + k - 1,
                max: c.max_frames,
            });
        }
        let on = |x: &Tensor| x.to_device(self.device).to_kind(Kind::Float);
        let candidates = on(candidates);
        let mut frames = on(context)
            .unsqueeze(0)
            .expand([b, frames_c, n, c.embed_dim], false);
        let mut states = on(context_states)
            .unsqueeze(0)
            .expand([b, frames_c, c.state_dim], false);
        let mut actions = on(context_actions)
            .unsqueeze(0)
            .expand([b, frames_c - 1, c.action_dim], false);
        let mut imagined = Vec::with_capacity(k as usize);
        for h in 0..k {
            actions = Tensor::cat(&[actions, candidates.narrow(1, h, 1)], 1);
            let t = frames_c + h;
            let out = self.forward(&frames.reshape([b, t * n, c.embed_dim]), &actions, &states)?;
            let next = tch::no_grad(|| normalize_reps(&out.narrow(1, (t - 1) * n, n)));
            let pose = compute_new_pose(&states.select(1, t - 1), &actions.select(1, t - 1));
            frames = Tensor::cat(&[frames, next.unsqueeze(1)], 1);
            states = Tensor::cat(&[states, pose.unsqueeze(1)], 1);
            imagined.push(next);
        }
        Ok(Rollout {
            latents: Tensor::stack(&imagined, 1),
            states,
        })
    }

    /// The imagined layer-normed latents `[B, K, N, E]` of
    /// [`Vjepa2AcPredictor::rollout`] (on the model's device).
    pub fn imagine(
        &self,
        context: &Tensor,
        context_states: &Tensor,
        context_actions: &Tensor,
        candidates: &Tensor,
    ) -> Result<Tensor, Vjepa2AcError> {
        Ok(self
            .rollout(context, context_states, context_actions, candidates)?
            .latents)
    }
}

/// `build_action_block_causal_attention_mask(T, H, W, add_tokens)` for
/// `frames` frames of `tokens_per_frame` tokens (conditioning tokens
/// included): bool `[N, N]`, true where query `i` may attend to key `j`,
/// i.e. where `j`'s frame is not after `i`'s. (The reference builds it for
/// its 32 frames and slices it; for fewer frames that is this.)
pub fn block_causal_mask(frames: i64, tokens_per_frame: i64, device: Device) -> Tensor {
    let frame = Tensor::arange(frames * tokens_per_frame, (Kind::Int64, device))
        .divide_scalar_mode(tokens_per_frame, "floor");
    frame.unsqueeze(0).le_tensor(&frame.unsqueeze(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mask_is_dense_within_a_frame_and_causal_across() {
        let m = block_causal_mask(3, 2, Device::Cpu);
        let rows: Vec<Vec<bool>> = (0..6)
            .map(|i| Vec::<bool>::try_from(m.get(i)).unwrap())
            .collect();
        assert_eq!(rows[0], [true, true, false, false, false, false]);
        assert_eq!(rows[1], [true, true, false, false, false, false]);
        assert_eq!(rows[3], [true, true, true, true, false, false]);
        assert_eq!(rows[5], [true; 6]);
    }
}
