//! The predictor's context during an episode (PROTOCOL.md section 1): the
//! last `H` latent states and the `H - 1` action blocks between them. At the
//! episode start the first state is repeated with zero blocks between the
//! copies.

use plannable_core::protocol::BLOCK_DIM;
use tch::{Kind, Tensor};

/// The last `H` latent states (real or imagined) and the blocks between them.
#[derive(Debug)]
pub struct LatentHistory {
    /// `[1, H, tokens, dim]`, oldest first.
    latents: Tensor,
    /// `[1, H - 1, 8]`: block `i` was executed from state `i`.
    actions: Tensor,
}

impl LatentHistory {
    /// The history at an episode's start: `first` (`[tokens, dim]`) repeated
    /// `len` times with zero blocks.
    pub fn new(first: &Tensor, len: usize) -> LatentHistory {
        assert!(len >= 1, "a history holds at least one state");
        let latents = first.unsqueeze(0).repeat([len as i64, 1, 1]).unsqueeze(0);
        let actions = Tensor::zeros(
            [1, len as i64 - 1, BLOCK_DIM as i64],
            (Kind::Float, first.device()),
        );
        LatentHistory { latents, actions }
    }

    /// Appends the state `next` (`[tokens, dim]`) reached by executing
    /// `block` from the latest state; the oldest state and block leave.
    pub fn push(&mut self, block: &[f32; BLOCK_DIM], next: &Tensor) {
        let h = self.latents.size()[1];
        let block = Tensor::from_slice(block)
            .to_device(self.latents.device())
            .view([1, 1, BLOCK_DIM as i64]);
        if h > 1 {
            self.actions = Tensor::cat(&[self.actions.narrow(1, 1, h - 2), block], 1);
        }
        self.latents = Tensor::cat(
            &[
                self.latents.narrow(1, 1, h - 1),
                next.unsqueeze(0).unsqueeze(0),
            ],
            1,
        );
    }

    /// The latest state, `[tokens, dim]`.
    pub fn latest(&self) -> Tensor {
        let h = self.latents.size()[1];
        self.latents.select(1, h - 1).squeeze_dim(0)
    }

    /// The states `[1, H, tokens, dim]` and blocks `[1, H - 1, 8]`, as
    /// [`plannable_model::Predictor::rollout`] takes them.
    pub fn tensors(&self) -> (&Tensor, &Tensor) {
        (&self.latents, &self.actions)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(v: f32) -> Tensor {
        Tensor::full([2, 3], f64::from(v), (Kind::Float, tch::Device::Cpu))
    }

    /// The first value of every state of the history.
    fn firsts(h: &LatentHistory) -> Vec<f32> {
        let (z, _) = h.tensors();
        (0..z.size()[1])
            .map(|i| z.double_value(&[0, i, 0, 0]) as f32)
            .collect()
    }

    #[test]
    fn starts_with_the_first_state_repeated_and_zero_blocks() {
        let h = LatentHistory::new(&state(7.0), 4);
        let (z, a) = h.tensors();
        assert_eq!(z.size(), [1, 4, 2, 3]);
        assert_eq!(a.size(), [1, 3, 8]);
        assert_eq!(firsts(&h), vec![7.0; 4]);
        assert_eq!(a.abs().sum(Kind::Float).double_value(&[]), 0.0);
    }

    #[test]
    fn pushing_slides_states_and_blocks_in_step() {
        let mut h = LatentHistory::new(&state(0.0), 4);
        for t in 1..=5 {
            h.push(&[t as f32; BLOCK_DIM], &state(t as f32));
        }
        assert_eq!(firsts(&h), vec![2.0, 3.0, 4.0, 5.0]);
        let (_, a) = h.tensors();
        let blocks: Vec<f32> = (0..3).map(|i| a.double_value(&[0, i, 0]) as f32).collect();
        assert_eq!(blocks, vec![3.0, 4.0, 5.0], "block i leads from state i");
        assert_eq!(h.latest().size(), [2, 3]);
        assert_eq!(h.latest().double_value(&[0, 0]), 5.0);
    }

    #[test]
    fn a_history_of_one_state_has_no_blocks() {
        let mut h = LatentHistory::new(&state(1.0), 1);
        h.push(&[1.0; BLOCK_DIM], &state(2.0));
        assert_eq!(firsts(&h), vec![2.0]);
        assert_eq!(h.tensors().1.size(), [1, 0, 8]);
    }
}
