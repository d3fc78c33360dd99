//! Devices (`--device cpu|cuda|cuda:N`) and what the linked libtorch offers.

use std::path::PathBuf;

/// The folder of the libtorch this binary was linked against (the venv's
/// `torch/lib`), recorded at build time.
pub const LIBTORCH_LIB: &str = env!("PLANNABLE_LIBTORCH_LIB");

/// A `--device` value that is not `cpu`, `cuda` or `cuda:N`, or names a
/// CUDA device this machine lacks.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    /// Not of the form `cpu`, `cuda` or `cuda:N`.
    #[error("the device `{0}` is not one of cpu, cuda, cuda:N")]
    Malformed(String),
    /// CUDA asked for where none is available.
    #[error(
        "the device `{asked}` asks for CUDA, but libtorch sees {available} CUDA device(s) here"
    )]
    Unavailable {
        /// The value given.
        asked: String,
        /// How many CUDA devices libtorch sees.
        available: usize,
    },
}

impl plannable_core::Classify for DeviceError {
    fn is_input_error(&self) -> bool {
        true
    }
}

/// Parses `cpu`, `cuda` (device 0) or `cuda:N` and checks that the device exists.
pub fn parse_device(spec: &str) -> Result<tch::Device, DeviceError> {
    let spec = spec.trim();
    let index = match spec {
        "cpu" => return Ok(tch::Device::Cpu),
        "cuda" => 0,
        _ => spec
            .strip_prefix("cuda:")
            .and_then(|n| n.parse::<usize>().ok())
            .ok_or_else(|| DeviceError::Malformed(spec.to_string()))?,
    };
    let available = tch::Cuda::device_count().max(0) as usize;
    if index >= available {
        return Err(DeviceError::Unavailable {
            asked: spec.to_string(),
            available,
        });
    }
    Ok(tch::Device::Cuda(index))
}

/// What the linked libtorch is and can do.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct TorchInfo {
    /// The torch wheel's version string, e.g. `2.13.0+cu130`.
    pub version: String,
    /// The library folder linked against.
    pub lib_dir: PathBuf,
    /// Whether libtorch can use CUDA here.
    pub cuda_available: bool,
    /// How many CUDA devices it sees.
    pub cuda_devices: usize,
    /// Threads libtorch uses for intra-op parallelism.
    pub threads: i32,
}

impl TorchInfo {
    /// Asks the linked libtorch; the version comes from the wheel's
    /// `torch/version.py` beside the library folder.
    pub fn probe() -> TorchInfo {
        let lib_dir = PathBuf::from(LIBTORCH_LIB);
        let version = std::fs::read_to_string(lib_dir.join("../version.py"))
            .ok()
            .and_then(|text| {
                text.lines()
                    .find_map(|l| l.strip_prefix("__version__ = "))
                    .map(|v| v.trim().trim_matches('\'').trim_matches('"').to_string())
            })
            .unwrap_or_else(|| "unknown".to_string());
        TorchInfo {
            version,
            lib_dir,
            cuda_available: tch::Cuda::is_available(),
            cuda_devices: tch::Cuda::device_count().max(0) as usize,
            threads: tch::get_num_threads(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_parses_and_garbage_is_refused() {
        assert_eq!(parse_device("cpu").unwrap(), tch::Device::Cpu);
        assert!(matches!(
            parse_device("gpu0"),
            Err(DeviceError::Malformed(_))
        ));
        assert!(matches!(
            parse_device("cuda:x"),
            Err(DeviceError::Malformed(_))
        ));
    }

    #[test]
    fn cuda_beyond_the_visible_devices_is_refused() {
        let n = tch::Cuda::device_count().max(0) as usize;
        let err = parse_device(&format!("cuda:{n}")).unwrap_err();
        assert!(err.to_string().contains("CUDA device"), "{err}");
    }

    #[test]
    fn linked_libtorch_is_the_pinned_wheel_and_computes() {
        let info = TorchInfo::probe();
        assert!(info.version.starts_with("2.13.0"), "{info:?}");
        let t = tch::Tensor::from_slice(&[1.0f32, 2.0, 3.0]);
        assert_eq!((&t * &t).sum(tch::Kind::Float).double_value(&[]), 14.0);
    }
}
