//! Acoustic (linearised) contact solution of Parshikov & Medin, J. Comput. Phys. 180 (2002)
//! 358, the contact state of two half-spaces joined by linear waves. With impedances Z = ρc:
//!
//! u* = (Z_L u_L + Z_R u_R + p_L − p_R)/(Z_L + Z_R),
//! p* = (Z_R p_L + Z_L p_R + Z_L Z_R (u_L − u_R))/(Z_L + Z_R).
//!
//! It is evaluated in the algebraically equal form
//!
//! u* = ½(u_L + u_R) + [½(Z_L − Z_R)(u_L − u_R) + (p_L − p_R)]/(Z_L + Z_R),
//! p* = ½(p_L + p_R) + [½(Z_R − Z_L)(p_L − p_R) + Z_L Z_R (u_L − u_R)]/(Z_L + Z_R),
//!
//! which costs one division and is exact, bit for bit, for a uniform state (p* = p, u* = u) and
//! under mirroring (swap sides and negate velocities: same p*, negated u*), because every
//! bracket is built from differences that vanish or change sign exactly.
//!
//! If both impedances are zero (two cold, pressureless gas particles) the solution is
//! undefined; the solver then returns the means ½(p_L + p_R), ½(u_L + u_R). NaN inputs give NaN.

use super::{Contact, Contact4, PairRiemann, Side, Side4};
use crate::lanes::F4;

/// Parshikov & Medin (2002) acoustic contact solver.
#[derive(Clone, Copy, Debug, Default)]
pub struct Acoustic;

impl PairRiemann for Acoustic {
    #[inline]
    fn contact(&self, left: &Side, right: &Side) -> Contact {
        let zl = left.rho * left.c;
        let zr = right.rho * right.c;
        let zsum = zl + zr;
        let u_mean = 0.5 * (left.u + right.u);
        let p_mean = 0.5 * (left.p + right.p);
        if zsum == 0.0 {
            return Contact { p: p_mean, u: u_mean };
        }
        let inv = 1.0 / zsum;
        let du = left.u - right.u;
        let dp = left.p - right.p;
        Contact {
            p: p_mean + (0.5 * (zr - zl) * dp + zl * zr * du) * inv,
            u: u_mean + (0.5 * (zl - zr) * du + dp) * inv,
        }
    }

    #[inline(always)]
    fn contact4(&self, left: &Side4, right: &Side4) -> Contact4 {
        let zl = left.rho * left.c;
        let zr = right.rho * right.c;
        let zsum = zl + zr;
        let u_mean = 0.5 * (left.u + right.u);
        let p_mean = 0.5 * (left.p + right.p);
        // lanes with zsum = 0 take the means (their quotient below is not used)
        let cold = zsum.eq(F4::splat(0.0));
        let inv = 1.0 / zsum;
        let du = left.u - right.u;
        let dp = left.p - right.p;
        Contact4 {
            p: F4::select(cold, p_mean, p_mean + (0.5 * (zr - zl) * dp + zl * zr * du) * inv),
            u: F4::select(cold, u_mean, u_mean + (0.5 * (zl - zr) * du + dp) * inv),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn side(rho: f64, u: f64, p: f64, c: f64) -> Side {
        Side { rho, u, p, c }
    }

    #[test]
    fn matches_the_published_formula() {
        // The rewritten form must agree with Parshikov & Medin's expressions to round-off
        // (1e-14 relative to the largest term).
        let l = side(7287.0, 120.0, 3.0e9, 3100.0);
        let r = side(2703.0, -40.0, 1.0e8, 5300.0);
        let (zl, zr) = (l.rho * l.c, r.rho * r.c);
        let u = (zl * l.u + zr * r.u + l.p - r.p) / (zl + zr);
        let p = (zr * l.p + zl * r.p + zl * zr * (l.u - r.u)) / (zl + zr);
        let got = Acoustic.contact(&l, &r);
        assert!((got.u - u).abs() <= 1e-14 * u.abs().max(l.u.abs()), "{} vs {u}", got.u);
        assert!((got.p - p).abs() <= 1e-14 * p.abs().max(l.p), "{} vs {p}", got.p);
    }

    #[test]
    fn pressure_is_linear_in_the_velocity_jump() {
        // p*(Δu) − p*(0) = Z_L Z_R/(Z_L + Z_R) · Δu exactly in exact arithmetic; in floating
        // point the slope is reproduced to ~1e-12 relative (the difference of two ~1e9 numbers).
        let base_l = side(1000.0, 0.0, 1.0e5, 1500.0);
        let r = side(2700.0, 0.0, 1.0e5, 5200.0);
        let (zl, zr) = (base_l.rho * base_l.c, r.rho * r.c);
        let slope = zl * zr / (zl + zr);
        let p0 = Acoustic.contact(&base_l, &r).p;
        for du in [1.0, 10.0, 100.0, -50.0] {
            let l = Side { u: du, ..base_l };
            let p = Acoustic.contact(&l, &r).p;
            let measured = (p - p0) / du;
            assert!(
                (measured - slope).abs() <= 1e-9 * slope,
                "Δu = {du}: {measured} vs {slope}"
            );
        }
    }

    #[test]
    fn equal_impedances_give_the_textbook_collision() {
        // Two identical blocks colliding at ±v: u* = 0, p* = p + Z v (Z = ρc): exact here
        // (all operands are small integers).
        let l = side(2.0, 3.0, 5.0, 4.0);
        let r = side(2.0, -3.0, 5.0, 4.0);
        assert_eq!(
            Acoustic.contact(&l, &r),
            Contact {
                p: 5.0 + 8.0 * 3.0,
                u: 0.0
            }
        );
    }

    #[test]
    fn zero_impedance_falls_back_to_the_mean() {
        let l = side(1.0, -1.0, 0.0, 0.0);
        let r = side(1.0, 1.0, 0.0, 0.0);
        assert_eq!(Acoustic.contact(&l, &r), Contact { p: 0.0, u: 0.0 });
        // a NaN sound speed is not hidden
        let bad = side(1.0, 0.0, 1.0, f64::NAN);
        assert!(Acoustic.contact(&bad, &r).p.is_nan());
    }
}
