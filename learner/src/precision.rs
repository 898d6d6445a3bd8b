//! Which number format the learner's matrix products use, and the check behind `auto`.
//!
//! bf16 pays only where the CPU multiplies bf16 natively (AVX512-BF16 or AMX tiles, used by
//! libtorch's oneDNN path); elsewhere libtorch converts every element and bf16 is slower than
//! fp32. `auto` therefore asks the CPU first, then measures both formats on the learner's own
//! matrix shapes and takes bf16 only when it is clearly faster.

use bodyguard_shared::Precision;
use std::time::Instant;
use tch::{Device, Kind, Tensor};

/// The tensor kind of the matrix products (`auto` is resolved once per process).
pub fn kind(p: Precision) -> Kind {
    static AUTO: std::sync::OnceLock<Precision> = std::sync::OnceLock::new();
    match p {
        Precision::Bf16 => Kind::BFloat16,
        Precision::Fp32 => Kind::Float,
        Precision::Auto => kind(*AUTO.get_or_init(|| resolve(Precision::Auto).0)),
    }
}

/// The CPU's bf16 features, from /proc/cpuinfo (empty elsewhere or when it has none).
pub fn cpu_bf16_flags() -> Vec<&'static str> {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let flags: Vec<&str> = info
        .lines()
        .find(|l| l.starts_with("flags"))
        .map(|l| l.split_whitespace().collect())
        .unwrap_or_default();
    ["avx512_bf16", "amx_bf16"].into_iter().filter(|f| flags.contains(f)).collect()
}

/// Seconds per batched product `[4, b, k] x [4, k, n]` in `kind`, best of a few rounds.
pub fn time_bmm(kind: Kind, b: i64, k: i64, n: i64, reps: usize) -> f64 {
    let x = Tensor::rand(&[4, b, k], (Kind::Float, Device::Cpu)).to_kind(kind);
    let w = Tensor::rand(&[4, k, n], (Kind::Float, Device::Cpu)).to_kind(kind);
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let t = Instant::now();
        for _ in 0..reps {
            let _ = x.bmm(&w);
        }
        best = best.min(t.elapsed().as_secs_f64() / reps as f64);
    }
    best
}

/// Resolve `auto` (fp32 and bf16 stay as they are). Returns the choice and why.
pub fn resolve(p: Precision) -> (Precision, String) {
    match p {
        Precision::Fp32 => (p, "fp32 as configured".into()),
        Precision::Bf16 => (p, "bf16 as configured".into()),
        Precision::Auto => {
            let flags = cpu_bf16_flags();
            if flags.is_empty() {
                return (
                    Precision::Fp32,
                    "auto: fp32 (the CPU has neither avx512_bf16 nor amx_bf16)".into(),
                );
            }
            // The critic's first layer at batch 1024, the largest product of an update.
            let f32_s = time_bmm(Kind::Float, 1024, 200, 64, 20);
            let bf16_s = time_bmm(Kind::BFloat16, 1024, 200, 64, 20);
            let ratio = f32_s / bf16_s;
            let choice = if ratio >= 1.3 { Precision::Bf16 } else { Precision::Fp32 };
            let name = if choice == Precision::Bf16 { "bf16" } else { "fp32" };
            (
                choice,
                format!(
                    "auto: {name} (CPU has {}; bf16 products measured {ratio:.2}x fp32's speed)",
                    flags.join(", ")
                ),
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_choices_stay_and_auto_resolves_to_a_concrete_one() {
        assert_eq!(resolve(Precision::Fp32).0, Precision::Fp32);
        assert_eq!(resolve(Precision::Bf16).0, Precision::Bf16);
        let (p, why) = resolve(Precision::Auto);
        assert_ne!(p, Precision::Auto);
        assert!(why.starts_with("auto: "), "{why}");
        if cpu_bf16_flags().is_empty() {
            assert_eq!(p, Precision::Fp32, "no native bf16: {why}");
        }
    }
}
