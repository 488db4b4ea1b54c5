//! Pair Riemann solvers: the contact state between two particles.
//!
//! # The projection convention
//!
//! In contact SPH (Parshikov & Medin, J. Comput. Phys. 180 (2002) 358) every interacting pair
//! (i, j) exchanges momentum and energy through the contact of a 1D Riemann problem posed on the
//! line joining the two particles. With positions x_i, x_j:
//!
//! * e = (x_j − x_i)/|x_j − x_i| is the unit vector **from i to j**;
//! * the **left** state is particle i and the **right** state is particle j;
//! * velocities are projected on e: u_L = v_i · e, u_R = v_j · e; density, pressure and sound
//!   speed are the particles' own (or reconstructed along the line, as in Inutsuka's GSPH).
//!
//! So u_L > u_R means the particles approach (compression, p* above both pressures), and
//! u_L < u_R means they separate. The solver returns the contact pressure p* and the contact
//! velocity u* along e; the pair force on i is along −e with magnitude proportional to p*, and
//! the work term uses u*. Solving (j, i) instead of (i, j) reverses e, which swaps the sides and
//! negates the projected velocities; both solvers here are exactly (bit for bit) symmetric under
//! that mirroring, giving the same p* and −u*, so the pair loop may solve each pair once.
//!
//! # Solvers
//!
//! * [`Acoustic`]: the linearised (acoustic) contact of Parshikov & Medin, Z = ρc impedances;
//!   exact for weak waves, cheap (one division).
//! * [`Hllc`]: HLLC's contact state with Davis wave speeds (Toro, ch. 10); EOS independent.
//!
//! Neither clamps p*: the caller clamps it to the material's `Eos::min_pressure`. Neither is the
//! exact Riemann solution: on Sod's problem both are off by 25–40 % (see the tests).
//!
//! ```
//! use csph_physics::riemann::{Acoustic, PairRiemann, Side};
//!
//! // two identical particles approaching each other at 1 m/s each along e
//! let i = Side { rho: 1000.0, u: 1.0, p: 1.0e5, c: 1500.0 };
//! let j = Side { rho: 1000.0, u: -1.0, p: 1.0e5, c: 1500.0 };
//! let star = Acoustic.contact(&i, &j);
//! assert_eq!(star.u, 0.0);
//! assert_eq!(star.p, 1.0e5 + 1000.0 * 1500.0 * 1.0); // p + Z v
//! ```

mod acoustic;
mod hllc;

use crate::lanes::{F4, LANES};

pub use acoustic::Acoustic;
pub use hllc::Hllc;

/// One side of a pair Riemann problem, projected on the pair line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Side {
    /// Density ρ (> 0).
    pub rho: f64,
    /// Velocity along e (the unit vector from i to j): u = v · e.
    pub u: f64,
    /// Pressure p.
    pub p: f64,
    /// Sound speed c (≥ 0).
    pub c: f64,
}

impl Side {
    /// Acoustic impedance Z = ρc.
    #[inline]
    pub fn impedance(&self) -> f64 {
        self.rho * self.c
    }
}

/// Contact (star) state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contact {
    /// Contact pressure p*.
    pub p: f64,
    /// Contact velocity u* along e.
    pub u: f64,
}

/// Four [`Side`]s, one per lane.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Side4 {
    /// Density.
    pub rho: F4,
    /// Velocity along e.
    pub u: F4,
    /// Pressure.
    pub p: F4,
    /// Sound speed.
    pub c: F4,
}

impl Side4 {
    /// Lane `l` as a [`Side`].
    #[inline(always)]
    pub fn lane(&self, l: usize) -> Side {
        Side {
            rho: self.rho.0[l],
            u: self.u.0[l],
            p: self.p.0[l],
            c: self.c.0[l],
        }
    }
}

/// Four [`Contact`]s.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Contact4 {
    /// Contact pressures.
    pub p: F4,
    /// Contact velocities.
    pub u: F4,
}

/// A solver for the contact state of a pair Riemann problem (left = i, right = j).
pub trait PairRiemann: Copy + Send + Sync + 'static {
    /// The contact state between `left` (particle i) and `right` (particle j).
    fn contact(&self, left: &Side, right: &Side) -> Contact;

    /// [`Self::contact`] of four pairs, each lane bitwise the scalar solution (the default
    /// solves lane by lane).
    #[inline(always)]
    fn contact4(&self, left: &Side4, right: &Side4) -> Contact4 {
        let mut out = Contact4::default();
        for l in 0..LANES {
            let c = self.contact(&left.lane(l), &right.lane(l));
            out.p.0[l] = c.p;
            out.u.0[l] = c.u;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An ideal-gas side with c = √(γ p/ρ).
    fn gas(rho: f64, u: f64, p: f64, gamma: f64) -> Side {
        Side {
            rho,
            u,
            p,
            c: (gamma * p / rho).sqrt(),
        }
    }

    fn mirrored(s: &Side) -> Side {
        Side { u: -s.u, ..*s }
    }

    /// Pairs covering compression, expansion, shear-free impacts and mixed materials.
    fn cases() -> Vec<(Side, Side)> {
        vec![
            (gas(1.0, 0.0, 1.0, 1.4), gas(0.125, 0.0, 0.1, 1.4)),
            (gas(1.0, -2.0, 0.4, 1.4), gas(1.0, 2.0, 0.4, 1.4)),
            (gas(1.0, 0.0, 1000.0, 1.4), gas(1.0, 0.0, 0.01, 1.4)),
            (gas(5.99924, 19.5975, 460.894, 1.4), gas(5.99242, -6.19633, 46.095, 1.4)),
            (
                Side {
                    rho: 7287.0,
                    u: 465.0,
                    p: 0.0,
                    c: 2590.0,
                },
                Side {
                    rho: 2703.0,
                    u: -3.0e-3,
                    p: 1.0e5,
                    c: 5240.0,
                },
            ),
            (
                Side {
                    rho: 0.3,
                    u: 1e-7,
                    p: 3e-9,
                    c: 0.1,
                },
                Side {
                    rho: 3e4,
                    u: -17.0,
                    p: 4e11,
                    c: 8e3,
                },
            ),
        ]
    }

    fn check_mirror<R: PairRiemann>(solver: R, name: &str) {
        // exact equality: the solvers are written so that mirroring is bit-for-bit symmetric
        for (l, r) in cases() {
            let a = solver.contact(&l, &r);
            let b = solver.contact(&mirrored(&r), &mirrored(&l));
            assert_eq!(a.p, b.p, "{name}: p* not mirror symmetric for {l:?} | {r:?}");
            assert_eq!(a.u, -b.u, "{name}: u* not mirror antisymmetric for {l:?} | {r:?}");
        }
    }

    #[test]
    fn both_solvers_are_mirror_symmetric() {
        check_mirror(Acoustic, "acoustic");
        check_mirror(Hllc, "hllc");
    }

    fn check_uniform<R: PairRiemann>(solver: R, name: &str) {
        // exact equality for a uniform state, including awkward magnitudes where a naive
        // weighted mean would round (u ≫ c, p ≪ ρc²)
        for s in [
            gas(1.0, 0.0, 1.0, 1.4),
            gas(0.125, 0.3, 0.1, 1.4),
            Side {
                rho: 7287.0,
                u: 1.0e10,
                p: 3.0e-7,
                c: 2590.0,
            },
            Side {
                rho: 1.0e-3,
                u: -0.1,
                p: 7.0e9,
                c: 0.7,
            },
        ] {
            let star = solver.contact(&s, &s);
            assert_eq!(star, Contact { p: s.p, u: s.u }, "{name}: {s:?}");
        }
    }

    #[test]
    fn uniform_state_is_reproduced_exactly() {
        check_uniform(Acoustic, "acoustic");
        check_uniform(Hllc, "hllc");
    }

    #[test]
    fn hllc_approaches_acoustic_for_weak_waves() {
        // Base state ρ = 1, p = 1, γ = 1.4 (ρc² = 1.4) perturbed by relative amplitude ε in p,
        // u (in units of c) and ρ. The solvers differ only through the wave speeds:
        // HLLC's a_L = ρ_L (S_L − u_L) replaces −Z_L and differs from it by at most
        // ρ_L (|u_L − u_R| + |c_L − c_R|) = O(ε), so the contact states differ by O(ε) relative to
        // the wave strength (ρc² ε for p*, c ε for u*). Measured ratio |Δ|/(strength · ε):
        // 1.37 (mixed jumps), 2.00 (symmetric collision, where a_L = −ρ(c + 2cε) exactly), and
        // 0 (separating flows and pure pressure jumps: the Davis speeds then pick each side's own
        // characteristic and HLLC reduces to the acoustic formula). Tolerance 2.5 ε at
        // ε = 1e-2, 1e-3, 1e-4, which also checks the first-order convergence.
        let (rho, p, gamma): (f64, f64, f64) = (1.0, 1.0, 1.4);
        let c = (gamma * p / rho).sqrt();
        for eps in [1e-2, 1e-3, 1e-4] {
            for (dl, dr) in [
                ((1.0, 0.5, -0.3), (-1.0, -0.5, 0.2)),
                ((0.0, 1.0, 0.0), (0.0, -1.0, 0.0)),
                ((1.0, 0.0, 1.0), (0.0, 0.0, 0.0)),
                ((-0.7, -1.0, 0.4), (0.3, 0.8, -0.9)),
            ] {
                let make = |(dp, du, drho): (f64, f64, f64)| {
                    gas(rho * (1.0 + eps * drho), c * eps * du, p * (1.0 + eps * dp), gamma)
                };
                let (l, r) = (make(dl), make(dr));
                let a = Acoustic.contact(&l, &r);
                let h = Hllc.contact(&l, &r);
                let dp_rel = (a.p - h.p).abs() / (rho * c * c * eps);
                let du_rel = (a.u - h.u).abs() / (c * eps);
                assert!(dp_rel <= 2.5 * eps, "ε = {eps}, {dl:?}|{dr:?}: Δp*/strength = {dp_rel}");
                assert!(du_rel <= 2.5 * eps, "ε = {eps}, {dl:?}|{dr:?}: Δu*/strength = {du_rel}");
            }
        }
    }

    #[test]
    fn hllc_equals_acoustic_when_davis_speeds_are_each_sides_own() {
        // Separating pair with S_L = u_L − c_L and S_R = u_R + c_R: then a_L = −Z_L, a_R = Z_R
        // and HLLC's S*, p* are algebraically the acoustic u*, p*. Round-off only: 1e-12
        // relative to the wave strength ρc² (p) and c (u).
        let l = Side {
            rho: 1.3,
            u: -0.4,
            p: 2.0,
            c: 1.1,
        };
        let r = Side {
            rho: 0.7,
            u: 0.5,
            p: 0.3,
            c: 0.9,
        };
        let a = Acoustic.contact(&l, &r);
        let h = Hllc.contact(&l, &r);
        assert!((a.p - h.p).abs() <= 1e-12 * 1.3 * 1.1 * 1.1, "{a:?} vs {h:?}");
        assert!((a.u - h.u).abs() <= 1e-12 * 1.1, "{a:?} vs {h:?}");
    }

    #[test]
    fn sod_contact_within_stated_tolerance_of_the_exact_solution() {
        // Sod (Toro Table 4.2, test 1): exact p* = 0.30313, u* = 0.92745. Both approximate
        // solvers linearise about the initial states and underestimate the contact state badly
        // for this strong rarefaction + shock: measured acoustic p* = 0.1905 (−37 %),
        // u* = 0.6842 (−26 %); HLLC (Davis speeds) p* = 0.2000 (−34 %), u* = 0.6761 (−27 %).
        // Tolerances: p* within 40 %, u* within 30 %, and each must lie between the exact
        // value's sign-correct bounds (p_R < p* < p_L, u* > 0).
        let l = gas(1.0, 0.0, 1.0, 1.4);
        let r = gas(0.125, 0.0, 0.1, 1.4);
        let (p_exact, u_exact) = (0.30313, 0.92745);
        for (name, star) in [("acoustic", Acoustic.contact(&l, &r)), ("hllc", Hllc.contact(&l, &r))] {
            let ep = (star.p - p_exact).abs() / p_exact;
            let eu = (star.u - u_exact).abs() / u_exact;
            assert!(ep <= 0.40, "{name}: p* = {} ({:.1} % off)", star.p, 100.0 * ep);
            assert!(eu <= 0.30, "{name}: u* = {} ({:.1} % off)", star.u, 100.0 * eu);
            assert!(star.p > r.p && star.p < l.p, "{name}: p* = {}", star.p);
            assert!(star.u > 0.0, "{name}: u* = {}", star.u);
        }
    }

    #[test]
    fn acoustic_pressure_slope_is_the_series_impedance() {
        // p* is linear in u_L − u_R with slope Z_L Z_R/(Z_L + Z_R) (tolerance 1e-12 relative:
        // two evaluations differing by a small multiple of the slope, round-off only).
        let l = gas(1.0, 0.0, 1.0, 1.4);
        let r = gas(0.125, 0.0, 0.1, 1.4);
        let slope = l.impedance() * r.impedance() / (l.impedance() + r.impedance());
        let p0 = Acoustic.contact(&l, &r).p;
        for du in [0.5, 1.0, 2.0, -0.25] {
            let p = Acoustic.contact(&Side { u: du, ..l }, &r).p;
            assert!(((p - p0) / du - slope).abs() <= 1e-12 * slope, "Δu = {du}");
        }
    }
}
