//! Which vector instructions the kernels written here run with, picked once at run time from what the
//! CPU has: AVX-512, AVX2 with FMA, or a portable path (whatever the build's target allows, SSE2 on a
//! plain x86-64 build). The binary is built for any x86-64, so a kernel that wants the wider
//! instructions is compiled once per path (a `#[target_feature]` wrapper around an `#[inline(always)]`
//! body) and [`Path::detected`] chooses among them. The `gemm` crate makes the same choice for its
//! matrix products.
//!
//! The AVX-512 path is the AVX2 intrinsics compiled with AVX-512 enabled, so it differs only where the
//! compiler vectorizes on its own (the Winograd transforms, in 512-bit registers and with gathers). On
//! the one AVX-512 CPU where the two were timed side by side (an Intel Xeon of the Ice Lake server
//! family; DESIGN.md) the 7x7 stride-2 layer ran 13-44% slower on it, and a 512-bit product kernel of
//! our own made the layers slower; so the AVX2 path is the default on AVX-512 CPUs too, and the AVX-512 one runs where `CFRA_KERNEL_PATH=avx512` asks for it.
//! `CFRA_KERNEL_PATH=portable|avx2|avx512` picks the path (to compare them on one machine); a path the
//! CPU lacks is never taken, the next narrower one is. Each path's arithmetic is tested against
//! candle's own ops (this crate's tests/kernels.rs), on the paths the machine running the tests has.

use std::sync::OnceLock;

/// One set of instructions a kernel is compiled for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Path {
    /// AVX-512F (with AVX2 and FMA).
    Avx512,
    /// AVX2 and FMA.
    Avx2,
    /// The build's baseline; multiply and add not fused.
    Portable,
}

impl Path {
    pub const ALL: [Path; 3] = [Path::Avx512, Path::Avx2, Path::Portable];

    pub fn name(self) -> &'static str {
        match self {
            Path::Avx512 => "avx512",
            Path::Avx2 => "avx2",
            Path::Portable => "portable",
        }
    }

    /// Whether this CPU can run the path.
    pub fn supported(self) -> bool {
        match self {
            Path::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Path::Avx2 => is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
            #[cfg(target_arch = "x86_64")]
            Path::Avx512 => {
                Path::Avx2.supported()
                    && is_x86_feature_detected!("avx512f")
                    && is_x86_feature_detected!("avx512vl")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The paths this CPU can run, widest first.
    pub fn available() -> Vec<Path> {
        Path::ALL.into_iter().filter(|p| p.supported()).collect()
    }

    /// The path the kernels take (decided once): the one `CFRA_KERNEL_PATH` names, AVX2 where it
    /// names none (see the module's documentation), or the widest this CPU runs below that.
    pub fn detected() -> Path {
        static PATH: OnceLock<Path> = OnceLock::new();
        *PATH.get_or_init(|| Path::chosen(std::env::var("CFRA_KERNEL_PATH").ok().as_deref()))
    }

    /// The path for a `CFRA_KERNEL_PATH` of `asked` on this CPU (AVX2 for none or a name it does not
    /// know), or the widest this CPU runs below it.
    pub fn chosen(asked: Option<&str>) -> Path {
        let wanted = Path::ALL
            .into_iter()
            .find(|p| Some(p.name()) == asked)
            .unwrap_or(Path::Avx2);
        Path::ALL
            .into_iter()
            .skip_while(|&p| p != wanted)
            .find(|p| p.supported())
            .unwrap_or(Path::Portable)
    }
}

/// What a kernel body may use on its path: on the FMA paths (`Fused`) AVX2 and FMA intrinsics, behind
/// `Arith::FMA`; on the portable one (`Separate`) plain arithmetic, multiply and add not fused (a fused
/// multiply-add without the instruction is a library call).
pub trait Arith {
    /// Whether the path has AVX2 and FMA (a kernel may then use their intrinsics).
    const FMA: bool;
}

/// The AVX2 and AVX-512 paths.
pub struct Fused;

impl Arith for Fused {
    const FMA: bool = true;
}

/// The portable path.
pub struct Separate;

impl Arith for Separate {
    const FMA: bool = false;
}

/// Defines `fn $name(path: Path, args...) [-> R]` that runs `$body::<Fused or Separate>(args...)`
/// compiled for the path's instructions. `$body` must be `#[inline(always)]` and generic over one
/// [`Arith`]. Any crate reaches it as `cfra_kernels::simd::per_path!` (the decoder's filters do).
#[macro_export]
macro_rules! per_path {
    ($vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? => $body:ident) => {
        $vis fn $name(path: $crate::simd::Path, $($arg: $ty),*) $(-> $ret)? {
            use $crate::simd::{Fused, Path, Separate};
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
            unsafe fn avx512($($arg: $ty),*) $(-> $ret)? {
                $body::<Fused>($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            unsafe fn avx2($($arg: $ty),*) $(-> $ret)? {
                $body::<Fused>($($arg),*)
            }
            match path {
                // SAFETY: `Path::detected` and the tests take a path only where the CPU supports it.
                #[cfg(target_arch = "x86_64")]
                Path::Avx512 if path.supported() => unsafe { avx512($($arg),*) },
                #[cfg(target_arch = "x86_64")]
                Path::Avx2 if path.supported() => unsafe { avx2($($arg),*) },
                _ => $body::<Separate>($($arg),*),
            }
        }
    };
}
pub use crate::per_path;

#[cfg(test)]
mod tests {
    use super::Path;

    #[test]
    fn the_default_is_avx2_and_a_named_path_is_taken_where_the_cpu_has_it() {
        let avx2 = if Path::Avx2.supported() {
            Path::Avx2
        } else {
            Path::Portable
        };
        assert_eq!(Path::chosen(None), avx2);
        assert_eq!(Path::chosen(Some("something else")), avx2);
        assert_eq!(Path::chosen(Some("avx2")), avx2);
        assert_eq!(Path::chosen(Some("portable")), Path::Portable);
        let avx512 = if Path::Avx512.supported() {
            Path::Avx512
        } else {
            avx2
        };
        assert_eq!(Path::chosen(Some("avx512")), avx512);
    }
}
