//! Which arithmetic a job trains with (`learner.numerics`).
//!
//! `native` is what burn's flex backend and gemm compute: gemm and flex's reductions pick
//! their SIMD kernels at run time (AVX-512 where the CPU has it, else AVX2), and the kernels of
//! different widths add in different orders, so a job's numbers depend on the machine kind.
//! `portable` computes every sum of the training path in one fixed order on every x86-64
//! machine, at any thread count: matrix products by `portable_gemm` (each output one chain of
//! fused multiply-adds along `k`), the loss and the acting softmax by plain loops
//! (`portable_loss`), the gradient norm by a plain loop, and `exp`, `ln` and `tanh` by the
//! `libm` crate (the C library's differ between its versions). The same binary then gives the
//! same bytes on an AVX-512 and an AVX2-only machine (`tests/numerics.rs` runs one under an
//! emulated AVX2 CPU).

use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Numerics {
    /// burn's and gemm's own kernels, picked for the CPU at run time: results depend on the
    /// machine kind (AVX-512 or AVX2).
    #[default]
    Native,
    /// Every sum in one fixed order: the same results on every x86-64 machine.
    Portable,
}

impl Numerics {
    pub fn exp(self, x: f32) -> f32 {
        match self {
            Numerics::Native => x.exp(),
            Numerics::Portable => libm::expf(x),
        }
    }

    pub fn tanh(self, x: f32) -> f32 {
        match self {
            Numerics::Native => x.tanh(),
            Numerics::Portable => libm::tanhf(x),
        }
    }

    pub fn ln(self, x: f32) -> f32 {
        match self {
            Numerics::Native => x.ln(),
            Numerics::Portable => libm::logf(x),
        }
    }
}
