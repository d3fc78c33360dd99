//! What the CPU can do for bf16 and fp32 arithmetic, read from
//! `/proc/cpuinfo`: the model name and the flags that decide which kernels
//! libtorch (oneDNN) can use. Benchmarks print [`CpuReport::line`] in their
//! headers so every number says which machine gave it.
//!
//! ```
//! let report = plannable_core::cpu::CpuReport::from_cpuinfo(
//!     "processor\t: 0\nmodel name\t: Example CPU\nflags\t\t: fpu avx2 fma avx512f avx512_bf16 amx_bf16 amx_tile\n\
//!      processor\t: 1\nmodel name\t: Example CPU\nflags\t\t: fpu avx2 fma avx512f avx512_bf16 amx_bf16 amx_tile\n",
//! );
//! assert_eq!(report.model, "Example CPU");
//! assert!(report.amx_bf16 && report.avx512_bf16 && report.avx2);
//! assert_eq!(report.logical_cpus, 2);
//! assert!(report.has_fast_bf16());
//! assert!(report.line().contains("AMX-BF16 yes"));
//! ```

use serde::Serialize;

/// The CPU's model and its arithmetic features relevant to bf16/fp32 speed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct CpuReport {
    /// `model name` from `/proc/cpuinfo` (or `unknown`).
    pub model: String,
    /// Intel AMX tiles with bf16 matmul (`amx_bf16`): the big bf16 lever.
    pub amx_bf16: bool,
    /// AVX-512 bf16 dot products (`avx512_bf16`).
    pub avx512_bf16: bool,
    /// AVX-512 foundation (`avx512f`).
    pub avx512f: bool,
    /// AVX2 (`avx2`).
    pub avx2: bool,
    /// Fused multiply-add (`fma`).
    pub fma: bool,
    /// AVX-VNNI (`avx_vnni`, int8 dot products on 256-bit vectors).
    pub avx_vnni: bool,
    /// Logical CPUs listed (`processor` entries); 0 where unknown.
    pub logical_cpus: usize,
}

impl CpuReport {
    /// Parses the text of `/proc/cpuinfo` (the first processor's model and
    /// flags; the count of `processor` entries).
    pub fn from_cpuinfo(text: &str) -> CpuReport {
        let mut model = None;
        let mut flags: Option<Vec<&str>> = None;
        let mut logical_cpus = 0;
        for line in text.lines() {
            let Some((key, value)) = line.split_once(':') else {
                continue;
            };
            let (key, value) = (key.trim(), value.trim());
            match key {
                "processor" => logical_cpus += 1,
                "model name" if model.is_none() => model = Some(value.to_string()),
                // ARM kernels call it "Features".
                "flags" | "Features" if flags.is_none() => {
                    flags = Some(value.split_whitespace().collect())
                }
                _ => {}
            }
        }
        let flags = flags.unwrap_or_default();
        let has = |name: &str| flags.contains(&name);
        CpuReport {
            model: model.unwrap_or_else(|| "unknown".to_string()),
            amx_bf16: has("amx_bf16"),
            avx512_bf16: has("avx512_bf16"),
            avx512f: has("avx512f"),
            avx2: has("avx2"),
            fma: has("fma"),
            avx_vnni: has("avx_vnni"),
            logical_cpus,
        }
    }

    /// `true` where bf16 matmuls have hardware support (AMX-BF16 or
    /// AVX512-BF16); elsewhere bf16 is emulated and usually slower than fp32.
    pub fn has_fast_bf16(&self) -> bool {
        self.amx_bf16 || self.avx512_bf16
    }

    /// One line for a benchmark header, e.g. `CPU: Intel(R) Xeon(R)
    /// Processor (2 logical CPUs); AMX-BF16 yes, AVX512-BF16 yes, AVX-512F
    /// yes, AVX2 yes`.
    pub fn line(&self) -> String {
        let yn = |b: bool| if b { "yes" } else { "no" };
        format!(
            "CPU: {} ({} logical CPUs); AMX-BF16 {}, AVX512-BF16 {}, AVX-512F {}, AVX2 {}",
            self.model,
            self.logical_cpus,
            yn(self.amx_bf16),
            yn(self.avx512_bf16),
            yn(self.avx512f),
            yn(self.avx2),
        )
    }
}

/// Reads `/proc/cpuinfo`; on a system without it, a report with model
/// `unknown` and no features.
pub fn detect() -> CpuReport {
    let text = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    CpuReport::from_cpuinfo(&text)
}

/// The load average over 1, 5 and 15 minutes as `/proc/loadavg` gives it
/// (`unknown` where it cannot be read): benchmarks print it beside their
/// numbers, which a busy machine slows.
pub fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .map(|t| t.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|| "unknown".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_cpuinfo_is_unknown_without_features() {
        let r = CpuReport::from_cpuinfo("");
        assert_eq!(r.model, "unknown");
        assert!(!r.has_fast_bf16() && !r.avx2);
        assert!(r.line().contains("AMX-BF16 no"));
    }

    #[test]
    fn flag_names_match_whole_words() {
        // `amx_bf16` must not be read from `amx_bf16x` or similar.
        let r = CpuReport::from_cpuinfo("model name : X\nflags : avx2x amx_bf16x avx512_bf16\n");
        assert!(!r.avx2 && !r.amx_bf16 && r.avx512_bf16);
    }

    #[test]
    fn detect_reads_this_machine() {
        let r = detect();
        if std::path::Path::new("/proc/cpuinfo").exists() {
            assert!(r.logical_cpus >= 1);
        }
    }
}
