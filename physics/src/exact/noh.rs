//! Noh's implosion problem: cold gas streaming radially inwards at constant speed stagnates
//! behind an outgoing accretion shock.
//!
//! W. F. Noh, *Errors for calculations of strong shocks using an artificial viscosity and an
//! artificial heat flux*, J. Comput. Phys. 72 (1987) 78. Initially `ρ = ρ0`, `u = −u0 r̂`,
//! `p = 0` everywhere (planar d = 1, cylindrical d = 2, spherical d = 3). For `t > 0` a shock
//! leaves the centre at speed `(γ−1)u0/2`:
//!
//! * inside, `r < r_s = (γ−1) u0 t/2`: gas at rest with `ρ = ρ0 ((γ+1)/(γ−1))^d`, specific
//!   internal energy `e = u0²/2` and `p = (γ−1) ρ e`;
//! * outside: the inflow, compressed geometrically, `ρ = ρ0 (1 + u0 t/r)^(d−1)`, `u = −u0`,
//!   `p = 0`.

use super::{ExactError, Primitive, check_dim, check_gamma, check_positive};

/// Noh's problem for given γ, dimension, ambient density and inflow speed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Noh {
    gamma: f64,
    dim: usize,
    rho0: f64,
    u0: f64,
    /// Post-shock density ρ0((γ+1)/(γ−1))^d.
    rho_post: f64,
    /// Post-shock pressure (γ−1) ρ_post u0²/2.
    p_post: f64,
}

impl Noh {
    /// Set up Noh's problem: ratio of specific heats `gamma` (> 1), dimension `dim` (1–3),
    /// ambient density `rho0` (> 0) and inflow speed `u0` (> 0; the gas moves at `−u0 r̂`).
    pub fn new(gamma: f64, dim: usize, rho0: f64, u0: f64) -> Result<Self, ExactError> {
        check_gamma(gamma)?;
        check_dim(dim)?;
        if !(rho0.is_finite() && rho0 > 0.0) {
            return Err(ExactError::NonPositiveDensity {
                which: "ambient",
                value: rho0,
            });
        }
        check_positive("inflow speed u0", u0)?;
        let rho_post = rho0 * ((gamma + 1.0) / (gamma - 1.0)).powi(dim as i32);
        let p_post = (gamma - 1.0) * rho_post * 0.5 * u0 * u0;
        Ok(Self {
            gamma,
            dim,
            rho0,
            u0,
            rho_post,
            p_post,
        })
    }

    /// Shock radius `r_s = (γ−1) u0 t/2` (zero for `t ≤ 0`).
    #[inline]
    pub fn shock_radius(&self, t: f64) -> f64 {
        0.5 * (self.gamma - 1.0) * self.u0 * t.max(0.0)
    }

    /// The state at distance `r` from the centre (negative `r` is read as `|r|`) at time `t`:
    /// density, radial velocity, pressure. For `t ≤ 0` the initial data. The shock itself
    /// (`r = r_s`) is given the post-shock state.
    #[inline]
    pub fn state(&self, r: f64, t: f64) -> Primitive {
        let r = r.abs();
        let t = t.max(0.0);
        if t > 0.0 && r <= self.shock_radius(t) {
            Primitive::new(self.rho_post, 0.0, self.p_post)
        } else if t == 0.0 || self.dim == 1 {
            Primitive::new(self.rho0, -self.u0, 0.0)
        } else {
            let f = 1.0 + self.u0 * t / r;
            let rho = if self.dim == 2 { f } else { f * f };
            Primitive::new(self.rho0 * rho, -self.u0, 0.0)
        }
    }
}

/// The solution of Noh's problem at distance `r` and time `t` (see [`Noh`]); validates its
/// parameters on every call (build a [`Noh`] once for hot loops).
pub fn noh(gamma: f64, dim: usize, rho0: f64, u0: f64, r: f64, t: f64) -> Result<Primitive, ExactError> {
    if !r.is_finite() {
        return Err(ExactError::NonFinite {
            which: "radius r",
            value: r,
        });
    }
    if !t.is_finite() {
        return Err(ExactError::NonFinite {
            which: "time t",
            value: t,
        });
    }
    Ok(Noh::new(gamma, dim, rho0, u0)?.state(r, t))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::exact::sphere_measure;

    #[test]
    fn post_shock_density_and_energy() {
        // Noh (1987): γ = 5/3, u0 = 1, ρ0 = 1 gives 4 (1D), 16 (2D), 64 (3D) and e = 1/2.
        // The formula is evaluated exactly up to rounding: relative 1e-14.
        for (dim, rho) in [(1, 4.0), (2, 16.0), (3, 64.0)] {
            let w = noh(5.0 / 3.0, dim, 1.0, 1.0, 0.1, 0.6).unwrap();
            assert!((w.rho / rho - 1.0).abs() < 1e-14, "{w:?}");
            assert_eq!(w.u, 0.0);
            assert!((w.internal_energy(5.0 / 3.0) - 0.5).abs() < 1e-14);
        }
        // r_s = t/3.
        let n = Noh::new(5.0 / 3.0, 3, 1.0, 1.0).unwrap();
        assert!((n.shock_radius(0.6) - 0.2).abs() < 1e-15);
    }

    #[test]
    fn rankine_hugoniot_at_the_shock() {
        // In the shock frame (speed S = r_s/t) mass, momentum and energy fluxes match across
        // the shock. Relative 1e-12: only rounding.
        for (gamma, dim) in [(5.0 / 3.0, 1), (1.4, 2), (5.0 / 3.0, 3), (3.0, 3)] {
            let n = Noh::new(gamma, dim, 2.0, 1.5).unwrap();
            let t = 0.7;
            let rs = n.shock_radius(t);
            let sp = rs / t;
            let a = n.state(rs * (1.0 + 1e-14), t);
            let b = n.state(rs, t);
            let (wa, wb) = (a.u - sp, b.u - sp);
            let mass = (a.rho * wa, b.rho * wb);
            let mom = (a.rho * wa * wa + a.p, b.rho * wb * wb + b.p);
            let en = |w: &Primitive, v: f64| v * (0.5 * w.rho * v * v + w.p / (gamma - 1.0)) + w.p * v;
            let energy = (en(&a, wa), en(&b, wb));
            for (x, y) in [mass, mom, energy] {
                assert!((x / y - 1.0).abs() < 1e-10, "gamma {gamma} dim {dim}: {x} vs {y}");
            }
        }
    }

    #[test]
    fn mass_is_conserved() {
        // Mass inside R at time t equals the mass initially inside R + u0 t (the gas moves
        // in at u0 outside the shock). Simpson's rule on [0, r_s] and [r_s, R] separately
        // (smooth pieces, 2000 intervals each): relative 1e-9.
        for (gamma, dim) in [(5.0 / 3.0, 1), (5.0 / 3.0, 2), (5.0 / 3.0, 3), (1.4, 3)] {
            let (rho0, u0, t, big_r) = (1.3, 0.8, 0.9, 1.0);
            let n = Noh::new(gamma, dim, rho0, u0).unwrap();
            let rs = n.shock_radius(t);
            let pow = |r: f64| r.powi(dim as i32 - 1);
            let simpson = |a: f64, b: f64, m: usize| {
                let h = (b - a) / m as f64;
                // Evaluate just inside each piece so the shock belongs to the right side.
                let eps = 1e-13 * (b - a);
                let f = |r: f64| n.state(r.clamp(a + eps, b - eps), t).rho * pow(r);
                let mut sum = f(a) + f(b);
                for i in 1..m {
                    sum += if i % 2 == 1 { 4.0 } else { 2.0 } * f(a + i as f64 * h);
                }
                sum * h / 3.0
            };
            let mass = sphere_measure(dim) * (simpson(0.0, rs, 2000) + simpson(rs, big_r, 2000));
            let initial = sphere_measure(dim) * rho0 * (big_r + u0 * t).powi(dim as i32) / dim as f64;
            assert!((mass / initial - 1.0).abs() < 1e-9, "dim {dim}: {mass} vs {initial}");
        }
    }

    #[test]
    fn initial_data_and_inflow() {
        let n = Noh::new(5.0 / 3.0, 2, 1.0, 1.0).unwrap();
        assert_eq!(n.state(0.3, 0.0), Primitive::new(1.0, -1.0, 0.0));
        // 2D pre-shock density 1 + t/r (exact arithmetic here).
        assert_eq!(n.state(0.5, 0.5), Primitive::new(2.0, -1.0, 0.0));
        assert_eq!(n.state(-0.5, 0.5), n.state(0.5, 0.5));
    }

    #[test]
    fn invalid_input_is_rejected() {
        assert!(matches!(
            noh(1.0, 3, 1.0, 1.0, 0.1, 0.1),
            Err(ExactError::InvalidGamma { .. })
        ));
        assert!(matches!(
            noh(1.4, 0, 1.0, 1.0, 0.1, 0.1),
            Err(ExactError::InvalidDimension { dim: 0 })
        ));
        assert!(noh(1.4, 3, -1.0, 1.0, 0.1, 0.1).is_err());
        assert!(noh(1.4, 3, 1.0, 0.0, 0.1, 0.1).is_err());
        assert!(noh(1.4, 3, 1.0, 1.0, f64::NAN, 0.1).is_err());
    }
}
