//! Slope limiters for the second-order reconstruction along the pair line.
//!
//! The left state at the pair midpoint is `q_L = q_i + φ(δ_i, Δ/2)` with
//! `δ_i = (∇q_i·e) r/2` the particle's own extrapolation and `Δ = q_j − q_i` the pair
//! difference; symmetrically `q_R = q_j − φ(δ_j, Δ/2)`. Both limiters return 0 when the two
//! slopes disagree in sign, so an extremum is reconstructed at first order, and keep
//! `q_L` between `q_i` and `q_j`: a positive density or pressure stays positive.

use crate::lanes::F4;
use serde::{Deserialize, Serialize};

/// Which limiter the second-order reconstruction uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Limiter {
    /// minmod (van Leer 1979; the most dissipative TVD limiter): keeps `q_L` between `q_i` and the pair average.
    #[default]
    Minmod,
    /// van Leer's harmonic limiter (van Leer, J. Comput. Phys. 14 (1974) 361).
    VanLeer,
}

impl Limiter {
    /// Limited increment from the particle value toward the midpoint.
    #[inline(always)]
    pub fn limit(self, own: f64, half_difference: f64) -> f64 {
        // written as selects, not branches: the signs are data-dependent and mispredict
        let ab = own * half_difference;
        let limited = match self {
            Limiter::Minmod => own.abs().min(half_difference.abs()).copysign(own),
            Limiter::VanLeer => 2.0 * ab / (own + half_difference),
        };
        if ab > 0.0 { limited } else { 0.0 }
    }

    /// [`Self::limit`] of four lanes, bitwise.
    #[inline(always)]
    pub fn limit4(self, own: F4, half_difference: F4) -> F4 {
        let ab = own * half_difference;
        let limited = match self {
            Limiter::Minmod => own.abs().min(half_difference.abs()).copysign(own),
            Limiter::VanLeer => 2.0 * ab / (own + half_difference),
        };
        F4::select(ab.gt(F4::splat(0.0)), limited, F4::splat(0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limiters_vanish_at_extrema_and_bound_the_increment() {
        for lim in [Limiter::Minmod, Limiter::VanLeer] {
            assert_eq!(lim.limit(1.0, -1.0), 0.0);
            assert_eq!(lim.limit(0.0, 1.0), 0.0);
            // smooth data (equal slopes) are reconstructed exactly
            assert!((lim.limit(0.3, 0.3) - 0.3).abs() < 1e-15);
            // the increment never exceeds the full pair difference (2 × half difference)
            for &(a, b) in &[(5.0, 0.1), (0.1, 5.0), (-3.0, -0.2)] {
                let d: f64 = lim.limit(a, b);
                assert!(d.abs() <= 2.0 * f64::abs(b) + 1e-15, "{lim:?} {a} {b} -> {d}");
            }
        }
        assert_eq!(Limiter::Minmod.limit(5.0, 0.1), 0.1);
    }
}
