//! Loading weights from safetensors, name by name, with the shape checked.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use tch::Tensor;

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
        /// The tensor's name.
        name: String,
        /// The shape the encoder expects.
        expected: Vec<i64>,
    },
    /// A tensor has the wrong shape.
    #[error("{path}: tensor `{name}` has shape {found:?}, expected {expected:?}")]
    Shape {
        /// The file.
        path: PathBuf,
        /// The tensor's name.
        name: String,
        /// The shape the encoder expects.
        expected: Vec<i64>,
        /// The shape in the file.
        found: Vec<i64>,
    },
    /// A tensor has a dtype the encoder does not take.
    #[error(
        "{path}: tensor `{name}` is {found}, expected a floating-point tensor (f32, f16 or bf16)"
    )]
    Dtype {
        /// The file.
        path: PathBuf,
        /// The tensor's name.
        name: String,
        /// The dtype in the file.
        found: String,
    },
}

/// The tensors of one safetensors file, taken out by name.
pub struct Weights {
    path: PathBuf,
    tensors: BTreeMap<String, Tensor>,
}

impl Weights {
    /// Reads every tensor of `path`.
    pub fn load(path: &Path) -> Result<Weights, WeightError> {
        let tensors = Tensor::read_safetensors(path).map_err(|e| WeightError::Unreadable {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        Ok(Weights {
            path: path.to_path_buf(),
            tensors: tensors.into_iter().collect(),
        })
    }

    /// The file the weights came from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether a tensor of this name exists.
    pub fn contains(&self, name: &str) -> bool {
        self.tensors.contains_key(name)
    }

    /// The tensor `name` as float32, checked to have shape `expected`.
    pub fn get(&self, name: &str, expected: &[i64]) -> Result<Tensor, WeightError> {
        let t = self.tensors.get(name).ok_or_else(|| WeightError::Missing {
            path: self.path.clone(),
            name: name.to_string(),
            expected: expected.to_vec(),
        })?;
        if !matches!(
            t.kind(),
            tch::Kind::Float | tch::Kind::Half | tch::Kind::BFloat16 | tch::Kind::Double
        ) {
            return Err(WeightError::Dtype {
                path: self.path.clone(),
                name: name.to_string(),
                found: format!("{:?}", t.kind()),
            });
        }
        if t.size() != expected {
            return Err(WeightError::Shape {
                path: self.path.clone(),
                name: name.to_string(),
                expected: expected.to_vec(),
                found: t.size(),
            });
        }
        Ok(t.to_kind(tch::Kind::Float))
    }
}
