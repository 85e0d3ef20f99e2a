//! The instruction set the hot loops of the SPH and magnetization nodes
//! run with: detected once per process, one choice for every node, so a
//! run does not mix code paths and one switch tests each of them.

/// Instruction sets with their own loops, narrowest first (the order is
/// the "runs on" order: a CPU that runs one runs those before it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Isa {
    /// The scalar or portable (compiler-vectorized) reference loops.
    Scalar,
    /// 8 lanes: AVX2 with FMA, F16C and POPCNT (every x86-64 CPU since
    /// Haswell / Zen has them all).
    Avx2,
    /// 16 lanes: AVX-512F with POPCNT (every AVX-512 CPU has it: the SPH
    /// filters count their hits per block, and without it the count is a
    /// dozen shifts and adds).
    Avx512,
}

/// The widest instruction set this CPU runs (detected once), or a narrower
/// one the environment variable `FERROFLOW_ISA` asks for (`scalar`,
/// `avx2`, `avx512`; to test the narrower loops on a wider CPU:
/// `FERROFLOW_ISA=avx2 cargo test --release -p ferroflow-nodes`).
/// `FERROFLOW_SPH_SCALAR` (any value; the older switch) means `scalar`.
/// A request the CPU cannot run, or an unknown name, falls back to the
/// detected set with a warning on stderr.
pub fn isa() -> Isa {
    static ON: std::sync::OnceLock<Isa> = std::sync::OnceLock::new();
    *ON.get_or_init(|| {
        let best = detected();
        let asked = if std::env::var_os("FERROFLOW_SPH_SCALAR").is_some() {
            Some("scalar".to_string())
        } else {
            std::env::var("FERROFLOW_ISA").ok()
        };
        let Some(asked) = asked else { return best };
        let want = match asked.trim().to_ascii_lowercase().as_str() {
            "scalar" => Some(Isa::Scalar),
            "avx2" => Some(Isa::Avx2),
            "avx512" => Some(Isa::Avx512),
            _ => None,
        };
        match want {
            Some(w) if w <= best => w,
            _ => {
                eprintln!(
                    "warning: FERROFLOW_ISA={asked:?}: expected scalar, avx2 or avx512 \
                     that this CPU runs (it runs up to {best:?}); using {best:?}"
                );
                best
            }
        }
    })
}

/// The widest instruction set of this CPU, whatever [`isa`] was asked for.
pub fn detected() -> Isa {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        if has!("avx512f") && has!("popcnt") {
            return Isa::Avx512;
        }
        if has!("avx2") && has!("fma") && has!("f16c") && has!("popcnt") {
            return Isa::Avx2;
        }
    }
    Isa::Scalar
}
