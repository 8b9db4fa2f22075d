//! The instruction sets the kernel is compiled for ([`Isa`]): which this
//! CPU runs, which is fastest, which has a fused multiply-add.
//!
//! The same Rust code is compiled once per set; the sets differ in speed,
//! never in bits. This file only names and detects them: the entries that
//! run the kernel in a set are the integrator's (`with_ray_tests!` and the
//! x86-64-v3 entry `in_v3`, kept beside the sample loops they inline, so
//! that the loops are generated in the entry's own code unit). The bits
//! are tested in `tests/kernel.rs`, which renders in every set this CPU
//! runs.

/// The instruction sets the kernel is compiled for. The same Rust code is
/// compiled once per set and chosen at run time; no set changes a result
/// (there is no floating-point contraction or fast-math, and glam picks its
/// code paths from the crate-wide target features, which stay the baseline).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// What the target guarantees (SSE2 on x86_64).
    Baseline,
    /// x86-64-v3: AVX2, FMA, BMI1/2, LZCNT, POPCNT (Haswell and later). The
    /// gain is the three-operand VEX encoding and the bit instructions.
    #[cfg(target_arch = "x86_64")]
    X86_64V3,
}

impl Isa {
    /// The fastest set this CPU runs (detected once).
    pub fn best() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            use std::sync::OnceLock;
            static BEST: OnceLock<Isa> = OnceLock::new();
            *BEST.get_or_init(|| if Isa::X86_64V3.supported() { Isa::X86_64V3 } else { Isa::Baseline })
        }
        #[cfg(not(target_arch = "x86_64"))]
        Isa::Baseline
    }

    /// Whether the set has a fused multiply-add instruction: the host then
    /// builds arenas whose triangle tests use it (`fused_triangle_test`).
    pub fn has_fma(self) -> bool {
        match self {
            Isa::Baseline => cfg!(any(target_arch = "aarch64", target_feature = "fma")),
            #[cfg(target_arch = "x86_64")]
            Isa::X86_64V3 => true,
        }
    }

    /// Whether this CPU runs the set.
    pub fn supported(self) -> bool {
        match self {
            Isa::Baseline => true,
            #[cfg(target_arch = "x86_64")]
            Isa::X86_64V3 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                    && std::arch::is_x86_feature_detected!("bmi1")
                    && std::arch::is_x86_feature_detected!("bmi2")
                    && std::arch::is_x86_feature_detected!("lzcnt")
                    && std::arch::is_x86_feature_detected!("popcnt")
            }
        }
    }
}
