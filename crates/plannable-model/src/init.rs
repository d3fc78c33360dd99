//! Seeded initial weights of linear layers, drawn from plannable's own
//! random streams ([`plannable_core::seeding`]) and never from libtorch's
//! global generator: the same seed gives the same weights whatever else the
//! process draws at the same time (a global generator is shared by every
//! thread, so a draw beside an initialisation would change it).

use plannable_core::seeding::rng_for;
use rand::Rng;
use tch::{nn, Tensor};

/// A linear layer `inputs -> outputs` with a bias, created with zeros: its
/// values come from [`draw_linear`] or from a loaded checkpoint.
pub(crate) fn zeroed_linear(p: nn::Path, inputs: i64, outputs: i64) -> nn::Linear {
    let zeros = nn::LinearConfig {
        ws_init: nn::Init::Const(0.0),
        bs_init: Some(nn::Init::Const(0.0)),
        bias: true,
    };
    nn::linear(p, inputs, outputs, zeros)
}

/// How a linear layer's initial values are drawn.
#[derive(Debug, Clone, Copy)]
pub(crate) enum LinearInit {
    /// tch's default: weights uniform within `sqrt(6 / fan_in)`
    /// (Kaiming-uniform with the ReLU gain; PyTorch's `nn.Linear` uses
    /// `1 / sqrt(fan_in)`), bias within `1 / sqrt(fan_in)`.
    Default,
    /// Weights uniform within `scale / sqrt(fan_in)`, bias zero.
    Scaled(f64),
}

/// Draws `linear`'s weights and bias in place by `init` from the stream
/// `(seed, "init", name)`.
pub(crate) fn draw_linear(linear: &nn::Linear, init: LinearInit, seed: u64, name: &str) {
    let mut rng = rng_for(seed, &["init", name]);
    let fan_in = linear.ws.size()[1] as f64;
    let (weight_bound, bias_bound) = match init {
        LinearInit::Default => ((6.0 / fan_in).sqrt(), 1.0 / fan_in.sqrt()),
        LinearInit::Scaled(scale) => (scale / fan_in.sqrt(), 0.0),
    };
    fill_uniform(&linear.ws, weight_bound, &mut rng);
    if let Some(bias) = &linear.bs {
        fill_uniform(bias, bias_bound, &mut rng);
    }
}

/// Overwrites `t` with values uniform in `[-bound, bound)` (zeros for a
/// zero bound), drawn in row-major order.
fn fill_uniform(t: &Tensor, bound: f64, rng: &mut impl Rng) {
    let count = t.numel();
    let values: Vec<f32> = if bound > 0.0 {
        let bound = bound as f32;
        (0..count)
            .map(|_| rng.random_range(-bound..bound))
            .collect()
    } else {
        vec![0.0; count]
    };
    let drawn = Tensor::from_slice(&values)
        .reshape(t.size())
        .to_device(t.device())
        .to_kind(t.kind());
    tch::no_grad(|| t.shallow_clone().copy_(&drawn));
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    fn drawn(seed: u64, name: &str, init: LinearInit) -> nn::Linear {
        let vs = nn::VarStore::new(Device::Cpu);
        let linear = zeroed_linear(vs.root() / "l", 200, 30);
        draw_linear(&linear, init, seed, name);
        linear
    }

    fn max_abs(t: &Tensor) -> f64 {
        t.abs().max().double_value(&[])
    }

    #[test]
    fn the_same_seed_and_name_give_the_same_values_and_others_differ() {
        let a = drawn(1, "x", LinearInit::Default);
        let b = drawn(1, "x", LinearInit::Default);
        assert!(a.ws.equal(&b.ws) && a.bs.as_ref().unwrap().equal(b.bs.as_ref().unwrap()));
        assert!(!a.ws.equal(&drawn(2, "x", LinearInit::Default).ws));
        assert!(!a.ws.equal(&drawn(1, "y", LinearInit::Default).ws));
    }

    #[test]
    fn draws_fill_their_bounds() {
        let linear = drawn(3, "x", LinearInit::Default);
        let bound = (6.0f64 / 200.0).sqrt();
        let w = max_abs(&linear.ws);
        assert!(
            w <= bound && w > 0.95 * bound,
            "weights reach {w} of {bound}"
        );
        // Uniform: the variance is bound^2 / 3.
        let var = linear.ws.var(false).double_value(&[]);
        assert!(
            (var / (bound * bound / 3.0) - 1.0).abs() < 0.05,
            "variance {var}"
        );
        let b = max_abs(linear.bs.as_ref().unwrap());
        assert!(b <= 1.0 / 200f64.sqrt() && b > 0.0);
        let head = drawn(3, "head", LinearInit::Scaled(0.1));
        assert!(max_abs(&head.ws) <= 0.1 / 200f64.sqrt());
        assert_eq!(max_abs(head.bs.as_ref().unwrap()), 0.0);
        assert_eq!(head.ws.kind(), Kind::Float);
    }
}
