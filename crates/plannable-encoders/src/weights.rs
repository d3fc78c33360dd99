//! Loading weights from safetensors by name, with the shape checked.
//!
//! A [`Weights`] store holds the tensors of one file; a [`WeightsView`] of it
//! names them relative to a prefix, and views compose as candle's
//! `VarBuilder::pp` does: `weights.view().pp("blocks").pp(3).get("norm1.weight", ..)`
//! reads `blocks.3.norm1.weight`. So each layer is loaded from the view of
//! its own name, where the model builds it.

use std::collections::BTreeMap;
use std::fmt::Display;
use std::path::{Path, PathBuf};
use tch::{Device, Kind, Tensor};

/// What can be wrong with a weights file.
#[derive(Debug, thiserror::Error)]
pub enum WeightError {
    /// The file is missing, truncated or not safetensors.
    #[error("{path} is not a readable safetensors file ({reason}); expected the encoder's model.safetensors")]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// libtorch's reason.
        reason: String,
    },
    /// A tensor the encoder needs is absent.
    #[error("{path} has no tensor `{name}` (expected shape {expected:?}); is it the weights of another encoder?")]
    Missing {
        /// The file.
        path: PathBuf,
        /// The tensor's full name.
        name: String,
        /// The shape the encoder expects.
        expected: Vec<i64>,
    },
    /// A tensor has the wrong shape.
    #[error("{path}: tensor `{name}` has shape {found:?}, expected {expected:?}")]
    Shape {
        /// The file.
        path: PathBuf,
        /// The tensor's full name.
        name: String,
        /// The shape the encoder expects.
        expected: Vec<i64>,
        /// The shape in the file.
        found: Vec<i64>,
    },
    /// A tensor has a dtype the encoder does not take.
    #[error("{path}: tensor `{name}` is {found}, expected a floating-point tensor (f64, f32, f16 or bf16)")]
    Dtype {
        /// The file.
        path: PathBuf,
        /// The tensor's full name.
        name: String,
        /// The dtype in the file.
        found: String,
    },
}

/// The tensors of one safetensors file, handed out by name on one device.
pub struct Weights {
    path: PathBuf,
    tensors: BTreeMap<String, Tensor>,
    device: Device,
}

impl Weights {
    /// Reads every tensor of `path`; [`WeightsView::get`] moves them to `device`.
    pub fn load(path: &Path, device: Device) -> Result<Weights, WeightError> {
        let tensors = Tensor::read_safetensors(path).map_err(|e| WeightError::Unreadable {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        Ok(Weights {
            path: path.to_path_buf(),
            tensors: tensors.into_iter().collect(),
            device,
        })
    }

    /// The file the weights came from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// How many tensors the file holds.
    pub fn len(&self) -> usize {
        self.tensors.len()
    }

    /// Whether the file holds no tensors.
    pub fn is_empty(&self) -> bool {
        self.tensors.is_empty()
    }

    /// A view of every tensor, under its full name.
    pub fn view(&self) -> WeightsView<'_> {
        WeightsView {
            weights: self,
            prefix: String::new(),
        }
    }
}

/// The tensors of a [`Weights`] store under a name prefix, named relative to it.
#[derive(Clone)]
pub struct WeightsView<'a> {
    weights: &'a Weights,
    /// Empty, or the prefix without its final `.`.
    prefix: String,
}

impl<'a> WeightsView<'a> {
    /// The view of the tensors under `name` in this one: `vb.pp("attn")`
    /// of the view of `blocks.3` holds `blocks.3.attn.*`. `name` may itself
    /// hold dots (`vb.pp("encoder.layer")`) or be a number (`vb.pp(3)`).
    pub fn pp(&self, name: impl Display) -> WeightsView<'a> {
        WeightsView {
            weights: self.weights,
            prefix: self.full_name(&name.to_string()),
        }
    }

    /// The device the tensors are handed out on.
    pub fn device(&self) -> Device {
        self.weights.device
    }

    /// The tensor `name` of this view as float32 on the store's device,
    /// checked to be floating-point of shape `expected`; errors name the
    /// file and the tensor's full name.
    pub fn get(&self, name: &str, expected: &[i64]) -> Result<Tensor, WeightError> {
        let name = self.full_name(name);
        let path = || self.weights.path.clone();
        let Some(t) = self.weights.tensors.get(&name) else {
            return Err(WeightError::Missing {
                path: path(),
                name,
                expected: expected.to_vec(),
            });
        };
        if !matches!(
            t.kind(),
            Kind::Double | Kind::Float | Kind::Half | Kind::BFloat16
        ) {
            return Err(WeightError::Dtype {
                path: path(),
                name,
                found: format!("{:?}", t.kind()),
            });
        }
        if t.size() != expected {
            return Err(WeightError::Shape {
                path: path(),
                name,
                expected: expected.to_vec(),
                found: t.size(),
            });
        }
        Ok(t.to_kind(Kind::Float).to_device(self.weights.device))
    }

    /// `name` under this view's prefix.
    fn full_name(&self, name: &str) -> String {
        if self.prefix.is_empty() {
            name.to_string()
        } else {
            format!("{}.{name}", self.prefix)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A store of `tensors` written to a temporary file.
    fn store(tensors: &[(&str, Tensor)]) -> (tempfile::TempDir, Weights) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model.safetensors");
        Tensor::write_safetensors(tensors, &path).unwrap();
        let weights = Weights::load(&path, Device::Cpu).unwrap();
        (dir, weights)
    }

    #[test]
    fn views_compose_their_prefixes() {
        let w = Tensor::arange(6, (Kind::Float, Device::Cpu)).view([2, 3]);
        let (_dir, weights) = store(&[("blocks.3.attn.proj.weight", w.shallow_clone())]);
        let root = weights.view();
        let got = root
            .pp("blocks")
            .pp(3)
            .pp("attn")
            .get("proj.weight", &[2, 3]);
        assert!(got.unwrap().equal(&w));
        let dotted = root.pp("blocks.3").get("attn.proj.weight", &[2, 3]);
        assert!(dotted.unwrap().equal(&w));
    }

    #[test]
    fn errors_name_the_file_and_the_full_tensor_name() {
        let (_dir, weights) = store(&[("a.b", Tensor::zeros([2], (Kind::Float, Device::Cpu)))]);
        let view = weights.view().pp("a");
        let msg = view.get("c", &[2]).unwrap_err().to_string();
        assert!(msg.contains("no tensor `a.c`"), "{msg}");
        assert!(msg.contains("model.safetensors"), "{msg}");
        let msg = view.get("b", &[3]).unwrap_err().to_string();
        assert!(msg.contains("`a.b` has shape [2], expected [3]"), "{msg}");
    }

    #[test]
    fn floating_point_tensors_of_any_width_load_as_float32_and_others_are_refused() {
        let ones = |kind| Tensor::ones([2], (kind, Device::Cpu));
        let (_dir, weights) = store(&[
            ("f64", ones(Kind::Double)),
            ("f16", ones(Kind::Half)),
            ("bf16", ones(Kind::BFloat16)),
            ("i64", ones(Kind::Int64)),
        ]);
        for name in ["f64", "f16", "bf16"] {
            let t = weights.view().get(name, &[2]).unwrap();
            assert_eq!(t.kind(), Kind::Float, "{name}");
        }
        let err = weights.view().get("i64", &[2]).unwrap_err();
        assert!(
            matches!(&err, WeightError::Dtype { name, .. } if name == "i64"),
            "{err}"
        );
        assert!(err.to_string().contains("(f64, f32, f16 or bf16)"), "{err}");
    }
}
