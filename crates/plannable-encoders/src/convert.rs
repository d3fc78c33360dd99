//! `plannable convert-weights`: official checkpoints (`.pt`/`.pth` pickles,
//! Flax `.npz`) into the folders the encoders load (`config.json` +
//! `model.safetensors`).
//!
//! The conversion itself is Python (`python -m
//! plannable_tools.convert_weights`, in `python/plannable_tools/`, run with
//! the project virtualenv's torch, which reads the pickles with
//! `weights_only=True`): no checkpoint is ever unpickled in Rust. What the
//! converter writes is then checked by the Rust loader like any weights
//! folder.

use crate::python_tools::PythonTools;
use std::path::PathBuf;

/// The encoders whose official checkpoints need converting.
pub const CONVERTIBLE: [&str; 4] = ["videomaev2", "vjepa2.1", "vjepa2-ac", "videoprism"];

/// The Python module that converts (in `plannable_tools`).
const MODULE: &str = "convert_weights";

/// One conversion, as `plannable convert-weights` asks for it.
#[derive(Clone, Debug)]
pub struct Conversion {
    /// The encoder (one of [`CONVERTIBLE`]).
    pub encoder: String,
    /// The official checkpoint.
    pub input: PathBuf,
    /// The folder to write.
    pub out: PathBuf,
    /// Attention heads, for a width that is not a released size.
    pub num_heads: Option<u32>,
    /// The input size in pixels, if not the released one.
    pub image_size: Option<u32>,
    /// V-JEPA 2.1: the checkpoint entry holding the encoder.
    pub key: Option<String>,
    /// Unpickle a trusted checkpoint that holds more than tensors.
    pub allow_pickle: bool,
}

/// Why a conversion did not happen.
#[derive(Debug, thiserror::Error)]
pub enum ConvertError {
    /// No converter for this encoder.
    #[error("the encoder `{0}` has no converter (convertible: {list}); pixels, dinov2 and vjepa2 load their Hugging Face folders directly", list = CONVERTIBLE.join(", "))]
    NotConvertible(String),
    /// The interpreter could not be started.
    #[error("cannot run {python}")]
    Spawn {
        /// The interpreter.
        python: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The converter refused the input (its one-line reason).
    #[error("{0}")]
    Refused(String),
    /// The converter failed otherwise.
    #[error("the weight converter (plannable_tools.{MODULE}) failed with {status}:\n{stderr}")]
    Failed {
        /// Its exit status.
        status: String,
        /// Its standard error.
        stderr: String,
    },
}

impl plannable_core::Classify for ConvertError {
    /// An encoder without a converter or an input the converter refuses is
    /// the user's; the interpreter failing is a runtime failure.
    fn is_input_error(&self) -> bool {
        matches!(
            self,
            ConvertError::NotConvertible(_) | ConvertError::Refused(_)
        )
    }
}

/// Runs the converter; returns its one-line summary.
pub fn convert_weights(
    tools: &PythonTools,
    conversion: &Conversion,
) -> Result<String, ConvertError> {
    if !CONVERTIBLE.contains(&conversion.encoder.as_str()) {
        return Err(ConvertError::NotConvertible(conversion.encoder.clone()));
    }
    let mut cmd = tools.module(MODULE);
    cmd.arg("--encoder").arg(&conversion.encoder);
    cmd.arg("--input").arg(&conversion.input);
    cmd.arg("--out").arg(&conversion.out);
    if let Some(n) = conversion.num_heads {
        cmd.arg("--num-heads").arg(n.to_string());
    }
    if let Some(s) = conversion.image_size {
        cmd.arg("--image-size").arg(s.to_string());
    }
    if let Some(k) = &conversion.key {
        cmd.arg("--key").arg(k);
    }
    if conversion.allow_pickle {
        cmd.arg("--allow-pickle");
    }
    let output = cmd.output().map_err(|source| ConvertError::Spawn {
        python: tools.python.clone(),
        source,
    })?;
    let stderr = String::from_utf8_lossy(&output.stderr).trim().to_string();
    match output.status.code() {
        Some(0) => Ok(String::from_utf8_lossy(&output.stdout).trim().to_string()),
        Some(2) if stderr.starts_with("error: ") && !stderr.contains('\n') => Err(
            ConvertError::Refused(stderr.trim_start_matches("error: ").to_string()),
        ),
        _ => Err(ConvertError::Failed {
            status: output.status.to_string(),
            stderr,
        }),
    }
}
