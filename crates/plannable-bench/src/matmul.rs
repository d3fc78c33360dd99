//! This machine's measured matmul peak through libtorch: GFLOP/s of a square
//! fp32 and bf16 matmul on one thread and on all of libtorch's threads. The
//! one line [`MatmulPeak::line`] goes beside [`plannable_core::cpu`]'s CPU
//! line in `plannable doctor` and in benchmark headers, so a reader can tell
//! what a number means on this machine (bf16 runs several times faster than
//! fp32 where the CPU has AMX-BF16, and slower where it is emulated).

use serde::Serialize;
use std::time::Instant;
use tch::{Device, Kind, Tensor};

/// The side of the square matrices timed.
pub const SIDE: i64 = 2048;

/// GFLOP/s of a `SIDE x SIDE` matmul (the best of a few calls after a warm-up).
#[derive(Clone, Debug, Serialize)]
pub struct MatmulPeak {
    /// The matrices' side.
    pub side: i64,
    /// The side of the bf16 matrices (both thread counts): `side`, or less
    /// where bf16 runs too slowly on one thread to time at `side` (emulated).
    pub bf16_side: i64,
    /// libtorch's intra-op threads of the "all threads" columns.
    pub threads: i64,
    /// fp32, one thread.
    pub fp32_one_thread: f64,
    /// fp32, all threads.
    pub fp32_all_threads: f64,
    /// bf16, one thread.
    pub bf16_one_thread: f64,
    /// bf16, all threads.
    pub bf16_all_threads: f64,
}

/// GFLOP/s of `a.matmul(b)`: the best of `calls` calls after one warm-up.
fn gflops(a: &Tensor, b: &Tensor, calls: usize) -> f64 {
    let n = a.size()[0] as f64;
    let flops = 2.0 * n * n * n;
    let _ = a.matmul(b);
    let best = (0..calls)
        .map(|_| {
            let start = Instant::now();
            let c = a.matmul(b);
            drop(c);
            start.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min);
    flops / best / 1e9
}

/// The longest one timed call may take: where bf16 is emulated (no
/// AVX512-BF16 or AMX) a 2048-side bf16 matmul runs at well under 1 GFLOP/s
/// and would take a minute a call, so its side shrinks to fit.
const CALL_BUDGET_S: f64 = 0.25;

/// The smallest side timed.
const MIN_SIDE: i64 = 128;

/// The largest power-of-two side up to `side` whose matmul of `kind`, at
/// the rate of one `MIN_SIDE` call on the current threads, takes at most
/// [`CALL_BUDGET_S`] (and at least `MIN_SIDE`).
fn side_within_budget(side: i64, kind: Kind) -> i64 {
    let probe = Tensor::ones([MIN_SIDE, MIN_SIDE], (kind, Device::Cpu));
    let rate = gflops(&probe, &probe, 1) * 1e9;
    let mut fitting = side;
    while fitting > MIN_SIDE && 2.0 * (fitting as f64).powi(3) / rate > CALL_BUDGET_S {
        fitting /= 2;
    }
    fitting
}

/// GFLOP/s of a `side x side` matmul of `kind` on the current threads.
fn peak_of(kind: Kind, side: i64, calls: usize) -> f64 {
    let a = Tensor::randn([side, side], (Kind::Float, Device::Cpu)).to_kind(kind);
    let b = Tensor::randn([side, side], (Kind::Float, Device::Cpu)).to_kind(kind);
    gflops(&a, &b, calls)
}

/// Measures the peak on the CPU (about a second); libtorch's thread count is
/// restored afterwards.
pub fn measure() -> MatmulPeak {
    measure_side(SIDE, 3)
}

/// [`measure`] with `side x side` matrices (bf16 at a smaller side where it
/// is too slow on one thread to time at `side` within [`CALL_BUDGET_S`] a
/// call: [`MatmulPeak::bf16_side`]) and `calls` timed calls each.
pub fn measure_side(side: i64, calls: usize) -> MatmulPeak {
    let threads = tch::get_num_threads().max(1) as i64;
    tch::manual_seed(0);
    tch::no_grad(|| {
        tch::set_num_threads(1);
        let bf16_side = side_within_budget(side, Kind::BFloat16);
        let fp32_one_thread = peak_of(Kind::Float, side, calls);
        let bf16_one_thread = peak_of(Kind::BFloat16, bf16_side, calls);
        tch::set_num_threads(threads as i32);
        MatmulPeak {
            side,
            bf16_side,
            threads,
            fp32_one_thread,
            fp32_all_threads: peak_of(Kind::Float, side, calls),
            bf16_one_thread,
            bf16_all_threads: peak_of(Kind::BFloat16, bf16_side, calls),
        }
    })
}

impl MatmulPeak {
    /// E.g. `matmul peak (2048^2, libtorch): fp32 140 GFLOP/s on 1 thread,
    /// 270 on 2; bf16 1200 on 1, 2300 on 2 (bf16/fp32 8.6x on 1 thread)`.
    pub fn line(&self) -> String {
        let ratio = self.bf16_one_thread / self.fp32_one_thread.max(1e-9);
        let bf16 = |rate: f64| {
            if rate < 10.0 {
                format!("{rate:.2}")
            } else {
                format!("{rate:.0}")
            }
        };
        let bf16_side = if self.bf16_side == self.side {
            String::new()
        } else {
            format!(
                " at {s}x{s} (too slow for {t}x{t}: emulated)",
                s = self.bf16_side,
                t = self.side
            )
        };
        if self.threads == 1 {
            return format!(
                "matmul peak ({s}x{s}, libtorch, 1 thread): fp32 {:.0} GFLOP/s, bf16 {}{bf16_side} (bf16/fp32 {ratio:.1}x)",
                self.fp32_one_thread.max(self.fp32_all_threads),
                bf16(self.bf16_one_thread.max(self.bf16_all_threads)),
                s = self.side,
            );
        }
        format!(
            "matmul peak ({s}x{s}, libtorch): fp32 {:.0} GFLOP/s on 1 thread, {:.0} on {t}; bf16 {} on 1, {} on {t}{bf16_side} (bf16/fp32 {ratio:.1}x on 1 thread)",
            self.fp32_one_thread,
            self.fp32_all_threads,
            bf16(self.bf16_one_thread),
            bf16(self.bf16_all_threads),
            s = self.side,
            t = self.threads,
        )
    }
}

/// The two header lines of a benchmark: the CPU's and the matmul peak's.
pub fn header_lines() -> [String; 2] {
    [plannable_core::cpu::detect().line(), measure().line()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_small_peak_is_positive_and_restores_the_threads() {
        let before = tch::get_num_threads();
        let peak = measure_side(128, 1);
        assert_eq!(tch::get_num_threads(), before);
        assert!(peak.fp32_one_thread > 0.0 && peak.bf16_all_threads > 0.0);
        assert!(peak.line().starts_with("matmul peak (128x128"));
    }

    #[test]
    fn a_side_too_slow_for_the_budget_shrinks_to_one_that_fits() {
        // 2 x 65536^3 FLOP is 5.6e14: minutes on any CPU.
        let side = side_within_budget(1 << 16, Kind::Float);
        assert!((MIN_SIDE..1 << 16).contains(&side), "{side}");
        assert_eq!(side_within_budget(MIN_SIDE, Kind::Float), MIN_SIDE);
    }
}
