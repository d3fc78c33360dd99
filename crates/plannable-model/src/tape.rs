//! Training gradients of the linear layers as one product per layer.
//!
//! The recursive rollout runs every linear layer once on the history and
//! once per imagined step, on few rows each time (at the protocol's
//! micro-batch of 16 pooled windows, 32 rows a step). Autograd's backward
//! pass computes a layer's weight gradient per use, `g_s^T x_s` over that
//! use's rows, and adds it into the sum: for `H_train = 5`, six thin
//! products, six bias reductions and five additions of the whole matrix
//! per layer, at a fraction of the matrix kernel's speed. A [`WeightTape`]
//! runs each use with the layer's weights as constants, so that autograd
//! propagates through the layer's input alone, records the use's input and
//! output, and after autograd has carried the loss back to the outputs
//! computes each layer's gradients from all its uses at once:
//! `dW = [g_1; ..; g_n]^T [x_1; ..; x_n]`, `db = sum of the rows of [g_1;
//! ..; g_n]`. The same gradients to float rounding (another order of
//! summation); the layer norms' come from autograd as before.
//! (`docs/bench.md`, "Training step", has the measurement.)

use std::cell::RefCell;
use std::collections::HashMap;

use tch::{nn, Tensor};

use crate::predictor::{layer_norm_tensors, Predictor};

/// One use of a linear layer: its input `[.., in]` and output `[.., out]`.
#[derive(Debug)]
struct LinearUse {
    /// The layer, by its weight matrix's data address.
    layer: usize,
    input: Tensor,
    output: Tensor,
}

/// The uses of a predictor's linear layers in one forward pass with
/// gradients ([`Predictor::rollout_for_training`]), for
/// [`WeightTape::backward`] (see the module documentation).
#[derive(Debug)]
pub struct WeightTape<'a> {
    predictor: &'a Predictor,
    uses: RefCell<Vec<LinearUse>>,
}

impl<'a> WeightTape<'a> {
    /// An empty tape for `predictor`'s layers.
    pub(crate) fn new(predictor: &'a Predictor) -> WeightTape<'a> {
        WeightTape {
            predictor,
            uses: RefCell::new(Vec::new()),
        }
    }

    /// `x W^T + b` with the layer's weights as constants, the use recorded.
    /// Its output is an end of the backward pass even where it depends on
    /// no variable (an input projection of data).
    pub(crate) fn linear(&self, x: &Tensor, layer: &nn::Linear) -> Tensor {
        let bias = layer.bs.as_ref().map(Tensor::detach);
        let mut output = x.linear(&layer.ws.detach(), bias.as_ref());
        if !output.requires_grad() {
            output = output.set_requires_grad(true);
        }
        self.uses.borrow_mut().push(LinearUse {
            layer: layer.ws.data_ptr() as usize,
            input: x.detach(),
            output: output.shallow_clone(),
        });
        output
    }

    /// Backpropagates `loss` (a scalar computed from the taped pass) and
    /// adds its gradients to every variable's, as `loss.backward()` adds
    /// them on an untaped pass: the layer norms' through autograd, each
    /// linear layer's as one product over its uses. Gradients accumulate
    /// over calls until the optimiser zeroes them.
    ///
    /// # Panics
    /// If `loss` is not a scalar with gradients.
    pub fn backward(self, loss: &Tensor) {
        let uses = self.uses.into_inner();
        let linears = self.predictor.linears();
        let norms: Vec<&Tensor> = self
            .predictor
            .layer_norms()
            .into_iter()
            .flat_map(layer_norm_tensors)
            .collect();
        let linear_variables = linears
            .iter()
            .flat_map(|l| std::iter::once(&l.ws).chain(l.bs.as_ref()));
        define_gradients(linear_variables.chain(norms.iter().copied()));
        let ends: Vec<&Tensor> = uses
            .iter()
            .map(|u| &u.output)
            .chain(norms.iter().copied())
            .collect();
        let grads = Tensor::run_backward(&[loss], &ends, false, false);
        let (output_grads, norm_grads) = grads.split_at(uses.len());
        tch::no_grad(|| {
            for (variable, grad) in norms.iter().zip(norm_grads) {
                if grad.defined() {
                    let _ = variable.grad().g_add_(grad);
                }
            }
            let mut by_layer: HashMap<usize, (Vec<Tensor>, Vec<Tensor>)> = HashMap::new();
            for (u, grad) in uses.iter().zip(output_grads) {
                // An output nothing downstream of it reached the loss from.
                if !grad.defined() {
                    continue;
                }
                let (inputs, grads) = by_layer.entry(u.layer).or_default();
                inputs.push(flatten_rows(&u.input));
                grads.push(flatten_rows(grad));
            }
            for layer in linears {
                let Some((inputs, grads)) = by_layer.remove(&(layer.ws.data_ptr() as usize)) else {
                    continue;
                };
                let (x, g) = (Tensor::cat(&inputs, 0), Tensor::cat(&grads, 0));
                let _ = layer.ws.grad().addmm_(&g.tr(), &x);
                if let Some(bias) = &layer.bs {
                    let _ = bias.grad().g_add_(&g.sum_dim_intlist(0, false, None));
                }
            }
        });
    }
}

/// `x` `[.., features]` as rows `[rows, features]`.
fn flatten_rows(x: &Tensor) -> Tensor {
    let features = x.size().last().copied().unwrap_or(1);
    x.reshape([-1, features])
}

/// Gives every variable without a gradient a zero one to add to (tch has
/// no setter for a variable's gradient; a backward pass of zero times the
/// variables' sum creates it, once per variable).
fn define_gradients<'t>(variables: impl Iterator<Item = &'t Tensor>) {
    let sums: Vec<Tensor> = variables
        .filter(|v| !v.grad().defined())
        .map(|v| v.sum(None))
        .collect();
    if !sums.is_empty() {
        (Tensor::stack(&sums, 0).sum(None) * 0.0).backward();
    }
}
