//! The instruction set the hot loops of the SPH and magnetization nodes
//! run with: detected once per process, [`isa`] for every loop but the
//! dipole sum's pair and multipole loops, which take [`isa_wide`] (they
//! differ only on AMD Zen 4); one switch, `FERROFLOW_ISA`, sets both, so it
//! still tests each code path.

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

/// The instruction set the loops run with (chosen once): [`preferred`],
/// or another one the environment variable `FERROFLOW_ISA` asks for
/// (`scalar`, `avx2`, `avx512`) if the CPU runs it; to test the other loops
/// on a wider CPU: `FERROFLOW_ISA=avx2 cargo test --release -p
/// ferroflow-nodes`. `FERROFLOW_SPH_SCALAR` (any value; the older switch)
/// means `scalar`. A request the CPU cannot run, or an unknown name, falls
/// back to [`preferred`] with a warning on stderr.
pub fn isa() -> Isa {
    static ON: std::sync::OnceLock<Isa> = std::sync::OnceLock::new();
    *ON.get_or_init(|| {
        let best = detected();
        let default = preferred();
        let Some(asked) = asked() else { return default };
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
                     that this CPU runs (it runs up to {best:?}); using {default:?}"
                );
                default
            }
        }
    })
}

/// The instruction set of the dipole sum's block loops (the magnetization's
/// pairs and multipoles, `magnetization::kernel`): the widest set this CPU
/// runs, also where [`preferred`] takes AVX2 (Zen 4), unless `FERROFLOW_ISA`
/// asks for one (then [`isa`], so that one switch still tests every loop).
/// These loops gather nothing; what AVX-512 gives them on Zen 4 is 32
/// registers, which hold all 32 targets of a block and their sums, so each
/// source is loaded once per block instead of once per 8 targets. Measured
/// on the coupled bench's heaped layer (40,960 particles, 2-core Zen 4
/// EPYC, 2026-12-22, alternated): one field evaluation at θ 0.25 28.9–30.1
/// ms against 31.7–33.2 with AVX2, at the CG products' θ 0.5 12.8–13.2
/// against 14.9–15.6.
pub fn isa_wide() -> Isa {
    static ON: std::sync::OnceLock<Isa> = std::sync::OnceLock::new();
    *ON.get_or_init(|| if asked().is_some() { isa() } else { detected() })
}

/// The set the environment asks for: `FERROFLOW_SPH_SCALAR` (any value)
/// means `scalar`, else `FERROFLOW_ISA` as given.
fn asked() -> Option<String> {
    if std::env::var_os("FERROFLOW_SPH_SCALAR").is_some() {
        Some("scalar".to_string())
    } else {
        std::env::var("FERROFLOW_ISA").ok()
    }
}

/// The loops that run fastest on this CPU: the widest set it runs, except
/// AVX2 on AMD family 19h (Zen 4, the only one of that family with
/// AVX-512). Zen 4 executes a 512-bit operation as two 256-bit halves, so
/// the AVX-512 loops do the AVX2 loops' arithmetic at the same rate, and
/// its 16-lane gathers (the SPH's velocity and pressure passes) are slower
/// than the AVX2 loops' row loads. Measured on a 2-core Zen 4 EPYC
/// (2026-12-21, alternated): `sph/dam_break` 12.7 / 15.8 ms a step with
/// AVX2 against 18.4 / 20.1 with AVX-512, the SPH of the coupled
/// `pipeline/ferrofluid` 26–29 against 36–38 ms, its magnetization 72–77 ms
/// either way (its dipole sum's loops since take AVX-512 all the same:
/// [`isa_wide`]).
pub fn preferred() -> Isa {
    prefer(detected(), amd_family())
}

/// [`preferred`] for a CPU whose widest set is `best` and whose AMD family
/// (`None`: not AMD) is `family`.
fn prefer(best: Isa, family: Option<u32>) -> Isa {
    if best == Isa::Avx512 && family == Some(0x19) {
        Isa::Avx2
    } else {
        best
    }
}

/// The family in CPUID leaf 1's EAX: base family, plus the extended family
/// when the base is 0xf (as on every AMD since the K8).
fn family(eax: u32) -> u32 {
    let base = (eax >> 8) & 0xf;
    let extended = (eax >> 20) & 0xff;
    if base == 0xf { base + extended } else { base }
}

/// The CPU family of an AMD processor (CPUID leaf 1: base family plus
/// extended family), `None` for other vendors and architectures.
fn amd_family() -> Option<u32> {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::__cpuid;
        // CPUID exists on every x86-64 CPU (a safe intrinsic there).
        let vendor = __cpuid(0);
        let amd = vendor.ebx == u32::from_le_bytes(*b"Auth")
            && vendor.edx == u32::from_le_bytes(*b"enti")
            && vendor.ecx == u32::from_le_bytes(*b"cAMD");
        if !amd {
            return None;
        }
        // Leaf 1 exists on every x86-64 CPU.
        Some(family(__cpuid(1).eax))
    }
    #[cfg(not(target_arch = "x86_64"))]
    None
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Family from leaf 1's EAX: this host's Zen 4 EPYC (family 25, model
    /// 17: 0x00A10F11), a Zen 3 (0x00A20F10, also 19h), a Zen 5
    /// (0x00B40F40, 1Ah) and an Intel core (0x000906EA, family 6).
    #[test]
    fn cpu_family_adds_the_extended_family_to_a_base_of_0xf() {
        assert_eq!(family(0x00A1_0F11), 0x19);
        assert_eq!(family(0x00A2_0F10), 0x19);
        assert_eq!(family(0x00B4_0F40), 0x1A);
        assert_eq!(family(0x0009_06EA), 6);
    }

    /// AVX2 on AMD family 19h with AVX-512 (Zen 4); the widest set elsewhere.
    #[test]
    fn zen_4_prefers_the_avx2_loops_and_nothing_else_is_narrowed() {
        assert_eq!(prefer(Isa::Avx512, Some(0x19)), Isa::Avx2);
        assert_eq!(prefer(Isa::Avx512, Some(0x1A)), Isa::Avx512);
        assert_eq!(prefer(Isa::Avx512, None), Isa::Avx512);
        assert_eq!(prefer(Isa::Avx2, Some(0x19)), Isa::Avx2);
        assert_eq!(prefer(Isa::Scalar, Some(0x19)), Isa::Scalar);
    }
}
