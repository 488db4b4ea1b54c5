//! The concrete model set, chosen once per run.
//!
//! A scene names its kernel, scheme, Riemann solver and order at run time; the pair loop is
//! generic over them. [`dispatch`] turns the run-time choice into one monomorphised call of
//! a [`ModelVisitor`], so the hot loop pays only for the physics the scene declares (a
//! first-order scene compiles no reconstruction; classic SPH compiles no Riemann solver).

use csph_physics::kernel::{CubicSpline, Kernel, KernelKind, WendlandC2, WendlandC4};
use csph_physics::riemann::{Acoustic, Hllc};
use csph_physics::scheme::{ClassicSph, Csph, Limiter, PairScheme};

/// Which pair interaction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SchemeChoice {
    /// Classic SPH with Monaghan viscosity.
    Sph {
        /// α.
        alpha: f64,
        /// β.
        beta: f64,
    },
    /// Contact SPH.
    Csph {
        /// Pair Riemann solver.
        riemann: RiemannChoice,
        /// 1 or 2.
        order: u8,
        /// Limiter (order 2).
        limiter: Limiter,
        /// Kernel-gradient correction.
        correction: bool,
        /// Pair conduction coefficient (0: off).
        conduction: f64,
    },
}

/// Pair Riemann solver of CSPH.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RiemannChoice {
    /// Acoustic (linearised) solver of Parshikov & Medin.
    Acoustic,
    /// HLLC.
    Hllc,
}

/// The whole run-time choice.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MethodChoice {
    /// Kernel.
    pub kernel: KernelKind,
    /// Scheme.
    pub scheme: SchemeChoice,
}

impl MethodChoice {
    /// A label for tables: "sph", "csph-acoustic-o1", ...
    pub fn label(&self) -> String {
        match self.scheme {
            SchemeChoice::Sph { .. } => "sph".into(),
            SchemeChoice::Csph {
                riemann,
                order,
                correction,
                ..
            } => {
                let r = match riemann {
                    RiemannChoice::Acoustic => "acoustic",
                    RiemannChoice::Hllc => "hllc",
                };
                format!("csph-{r}-o{order}{}", if correction { "" } else { "-uncorrected" })
            }
        }
    }
}

/// Code to run with a concrete kernel and scheme.
pub trait ModelVisitor<const D: usize> {
    /// Result of the visit.
    type Output;
    /// Called once with the monomorphised model set.
    fn visit<K: Kernel, S: PairScheme<D>>(self, kernel: K, scheme: S) -> Self::Output;
}

/// Calls `visitor.visit` with the kernel and scheme `choice` names. Returns `None` for an
/// order other than 1 or 2 (the scene loader rejects those before).
pub fn dispatch<const D: usize, V: ModelVisitor<D>>(choice: &MethodChoice, visitor: V) -> Option<V::Output> {
    match choice.kernel {
        KernelKind::CubicSpline => with_kernel(CubicSpline, choice, visitor),
        KernelKind::WendlandC2 => with_kernel(WendlandC2, choice, visitor),
        KernelKind::WendlandC4 => with_kernel(WendlandC4, choice, visitor),
    }
}

fn with_kernel<const D: usize, K: Kernel, V: ModelVisitor<D>>(
    kernel: K,
    choice: &MethodChoice,
    visitor: V,
) -> Option<V::Output> {
    Some(match choice.scheme {
        SchemeChoice::Sph { alpha, beta } => visitor.visit(kernel, ClassicSph { alpha, beta }),
        SchemeChoice::Csph {
            riemann,
            order,
            limiter,
            correction,
            conduction,
        } => {
            // one monomorphised scheme per (solver, order, correction)
            macro_rules! csph {
                ($r:ident, $o:literal, $c:literal) => {
                    visitor.visit(
                        kernel,
                        Csph::<$r, $o, $c>::new($r, limiter).with_conduction(conduction),
                    )
                };
            }
            match (riemann, order, correction) {
                (RiemannChoice::Acoustic, 1, true) => csph!(Acoustic, 1, true),
                (RiemannChoice::Acoustic, 2, true) => csph!(Acoustic, 2, true),
                (RiemannChoice::Hllc, 1, true) => csph!(Hllc, 1, true),
                (RiemannChoice::Hllc, 2, true) => csph!(Hllc, 2, true),
                (RiemannChoice::Acoustic, 1, false) => csph!(Acoustic, 1, false),
                (RiemannChoice::Acoustic, 2, false) => csph!(Acoustic, 2, false),
                (RiemannChoice::Hllc, 1, false) => csph!(Hllc, 1, false),
                (RiemannChoice::Hllc, 2, false) => csph!(Hllc, 2, false),
                _ => return None,
            }
        }
    })
}
