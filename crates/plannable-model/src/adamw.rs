//! AdamW on tch tensors, with its state in the open.
//!
//! tch's built-in optimiser keeps its moments inside libtorch, out of reach,
//! so an interrupted training run could not be continued to the same result.
//! [`AdamW`] is the same algorithm (PyTorch's `torch.optim.AdamW`, as libtorch
//! implements it): decoupled weight decay `p <- p (1 - lr wd)`, then
//! `m <- b1 m + (1 - b1) g`, `v <- b2 v + (1 - b2) g^2`, and
//! `p <- p - lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)` at step
//! `t` (from 1). Its moments and step count can be read out
//! ([`AdamW::state`]) and put back ([`AdamW::restore`]).

use std::collections::BTreeMap;

use tch::{nn, Tensor};

/// The hyper-parameters of [`AdamW`] other than the learning rate, which is
/// given at every step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamWConfig {
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Added to the denominator.
    pub eps: f64,
    /// Decoupled weight decay (multiplied by the learning rate).
    pub weight_decay: f64,
}

/// One variable with its moments.
#[derive(Debug)]
struct Slot {
    param: Tensor,
    exp_avg: Tensor,
    exp_avg_sq: Tensor,
}

/// AdamW over every trainable variable of a VarStore (see the module
/// documentation).
#[derive(Debug)]
pub struct AdamW {
    cfg: AdamWConfig,
    /// Variables by VarStore name.
    slots: BTreeMap<String, Slot>,
    /// Optimiser steps taken.
    steps: u64,
}

/// The prefix of first-moment tensors in [`AdamW::state`].
const EXP_AVG: &str = "exp_avg.";
/// The prefix of second-moment tensors in [`AdamW::state`].
const EXP_AVG_SQ: &str = "exp_avg_sq.";

/// The optimiser state offered to [`AdamW::restore`] does not fit the variables.
#[derive(Debug, thiserror::Error)]
#[error("optimiser state: {0}")]
pub struct AdamWStateError(pub String);

impl AdamW {
    /// An optimiser over the trainable variables of `vs`, with zero moments.
    pub fn new(vs: &nn::VarStore, cfg: AdamWConfig) -> AdamW {
        let slots = vs
            .variables()
            .into_iter()
            .filter(|(_, p)| p.requires_grad())
            .map(|(name, param)| {
                let slot = Slot {
                    exp_avg: param.zeros_like(),
                    exp_avg_sq: param.zeros_like(),
                    param,
                };
                (name, slot)
            })
            .collect();
        AdamW {
            cfg,
            slots,
            steps: 0,
        }
    }

    /// Optimiser steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Zeroes the gradients of every variable that has one.
    pub fn zero_grad(&mut self) {
        for slot in self.slots.values() {
            let mut grad = slot.param.grad();
            if grad.defined() {
                let _ = grad.zero_();
            }
        }
    }

    /// One AdamW update of every variable with a gradient, at learning rate `lr`.
    pub fn step(&mut self, lr: f64) {
        self.steps += 1;
        let AdamWConfig {
            beta1,
            beta2,
            eps,
            weight_decay,
        } = self.cfg;
        let t = self.steps as i32;
        let step_size = lr / (1.0 - beta1.powi(t));
        let correction2_sqrt = (1.0 - beta2.powi(t)).sqrt();
        tch::no_grad(|| {
            // One scratch buffer of the largest variable's size serves every
            // update: no temporaries, fewer passes over memory than the
            // textbook order (the update is the same to float rounding).
            let Some(first) = self.slots.values().next() else {
                return;
            };
            let largest = self.slots.values().map(|s| s.param.numel()).max();
            let buffer = Tensor::empty(
                [largest.unwrap_or(0) as i64],
                (first.param.kind(), first.param.device()),
            );
            for slot in self.slots.values_mut() {
                let grad = slot.param.grad();
                if !grad.defined() {
                    continue;
                }
                let mut scratch = buffer
                    .narrow(0, 0, slot.param.numel() as i64)
                    .view(slot.param.size().as_slice());
                let _ = slot.param.g_mul_scalar_(1.0 - lr * weight_decay);
                let _ = slot.exp_avg.lerp_(&grad, 1.0 - beta1);
                // v <- b2 v + (1 - b2) g^2.
                let _ = grad.mul_out(&scratch, &grad);
                let _ = slot.exp_avg_sq.lerp_(&scratch, 1.0 - beta2);
                // p <- p - step_size m / (sqrt(v) / c2 + eps), written as
                // p + m / ((sqrt(v) + eps c2) / (-step_size c2)).
                let _ = slot.exp_avg_sq.sqrt_out(&scratch);
                let _ = scratch
                    .g_add_scalar_(eps * correction2_sqrt)
                    .g_div_scalar_(-step_size * correction2_sqrt);
                let _ = slot.param.addcdiv_(&slot.exp_avg, &scratch);
            }
        });
    }

    /// The moments by name (`exp_avg.<variable>`, `exp_avg_sq.<variable>`),
    /// for saving; the step count is [`AdamW::steps`].
    pub fn state(&self) -> Vec<(String, Tensor)> {
        self.slots
            .iter()
            .flat_map(|(name, slot)| {
                [
                    (format!("{EXP_AVG}{name}"), slot.exp_avg.shallow_clone()),
                    (
                        format!("{EXP_AVG_SQ}{name}"),
                        slot.exp_avg_sq.shallow_clone(),
                    ),
                ]
            })
            .collect()
    }

    /// Puts back moments saved by [`AdamW::state`] (looked up by name in
    /// `tensors`, which may hold other tensors too) and the step count.
    pub fn restore(
        &mut self,
        tensors: &BTreeMap<String, Tensor>,
        steps: u64,
    ) -> Result<(), AdamWStateError> {
        for (name, slot) in &mut self.slots {
            for (prefix, moment) in [
                (EXP_AVG, &mut slot.exp_avg),
                (EXP_AVG_SQ, &mut slot.exp_avg_sq),
            ] {
                let key = format!("{prefix}{name}");
                let saved = tensors
                    .get(&key)
                    .ok_or_else(|| AdamWStateError(format!("no tensor `{key}`")))?;
                if saved.size() != moment.size() || saved.kind() != moment.kind() {
                    return Err(AdamWStateError(format!(
                        "`{key}` is {:?} {:?}, expected {:?} {:?}",
                        saved.kind(),
                        saved.size(),
                        moment.kind(),
                        moment.size()
                    )));
                }
                moment.copy_(saved);
            }
        }
        self.steps = steps;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::nn::{Module, OptimizerConfig};
    use tch::{Device, Kind};

    const CFG: AdamWConfig = AdamWConfig {
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-8,
        weight_decay: 0.05,
    };

    /// `problem` seeds libtorch's global RNG: tests must not interleave.
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

    /// A small regression problem on a two-layer net; returns its VarStore and
    /// a closure computing the loss.
    fn problem() -> (nn::VarStore, impl Fn() -> Tensor) {
        tch::manual_seed(3);
        let vs = nn::VarStore::new(Device::Cpu);
        let net = nn::seq()
            .add(nn::linear(vs.root() / "a", 5, 7, Default::default()))
            .add_fn(|x| x.tanh())
            .add(nn::linear(vs.root() / "b", 7, 2, Default::default()));
        let x = Tensor::randn([11, 5], (Kind::Float, Device::Cpu));
        let y = Tensor::randn([11, 2], (Kind::Float, Device::Cpu));
        (vs, move || (net.forward(&x) - &y).square().mean(None))
    }

    fn weights(vs: &nn::VarStore) -> Tensor {
        let mut vars: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        Tensor::cat(
            &vars
                .iter()
                .map(|(_, t)| t.flatten(0, -1))
                .collect::<Vec<_>>(),
            0,
        )
    }

    #[test]
    fn matches_libtorch_adamw() {
        let _guard = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        let lrs = [1e-2, 3e-2, 5e-3, 1e-2, 2e-2, 1e-3];
        let (vs_ours, loss_ours) = problem();
        let mut ours = AdamW::new(&vs_ours, CFG);
        let (vs_ref, loss_ref) = problem();
        let mut reference = nn::AdamW {
            beta1: CFG.beta1,
            beta2: CFG.beta2,
            wd: CFG.weight_decay,
            eps: CFG.eps,
            amsgrad: false,
        }
        .build(&vs_ref, 1e-2)
        .unwrap();
        for &lr in &lrs {
            ours.zero_grad();
            loss_ours().backward();
            ours.step(lr);
            reference.set_lr(lr);
            reference.zero_grad();
            loss_ref().backward();
            reference.step();
        }
        let (a, b) = (weights(&vs_ours), weights(&vs_ref));
        let moved = (&b - weights(&problem().0)).abs().max().double_value(&[]);
        let gap = (&a - &b).abs().max().double_value(&[]);
        assert!(moved > 1e-2, "the reference barely moved: {moved}");
        assert!(gap < 1e-6, "ours and libtorch's differ by {gap}");
        assert_eq!(ours.steps(), lrs.len() as u64);
    }

    #[test]
    fn a_restored_state_continues_identically() {
        let _guard = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        let run = |split: Option<usize>| {
            let (vs, loss) = problem();
            let mut opt = AdamW::new(&vs, CFG);
            for i in 0..6 {
                if split == Some(i) {
                    let saved: BTreeMap<String, Tensor> = opt
                        .state()
                        .into_iter()
                        .map(|(n, t)| (n, t.copy()))
                        .collect();
                    let steps = opt.steps();
                    opt = AdamW::new(&vs, CFG);
                    opt.restore(&saved, steps).unwrap();
                }
                opt.zero_grad();
                loss().backward();
                opt.step(1e-2);
            }
            weights(&vs)
        };
        assert!(run(None).equal(&run(Some(3))));
        let (vs, _) = problem();
        let mut opt = AdamW::new(&vs, CFG);
        let err = opt.restore(&BTreeMap::new(), 1).unwrap_err();
        assert!(err.to_string().contains("no tensor `exp_avg."), "{err}");
    }
}
