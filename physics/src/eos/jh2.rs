//! The Johnson–Holmquist-2 polynomial EOS of ceramics (G. R. Johnson & T. J. Holmquist, AIP
//! Conf. Proc. 309 (1994) 981), without the bulking pressure; the JH-2 strength and damage
//! model that goes with it is [`crate::strength::JohnsonHolmquist2`].

use super::{Eos, EosError, EosState};

/// The JH-2 polynomial equation of state: `P = K1 μ + K2 μ² + K3 μ³` in compression
/// (`μ = ρ/ρ0 − 1 > 0`), `P = K1 μ` in tension; no bulking.
///
/// In JH-2 the specific internal energy enters only through the bulking pressure ΔP, which is
/// left out here (see the module docs). So `p(ρ, e)` does not depend on `e` at all:
/// `(∂p/∂e)_ρ = 0`, and the consistent sound speed reduces to `c = √(dP/dρ)`, i.e.
/// `c² = (K1 + 2K2 μ + 3K3 μ²)/ρ0` in compression and `K1/ρ0` in tension. `e` is only checked
/// to be finite.
///
/// The tension branch `P = K1 μ` is linear and unbounded here ([`Eos::min_pressure`] is −∞):
/// the damage-dependent limit `P ≥ −T(1 − D)` belongs to the strength model
/// ([`crate::strength::Strength::min_pressure`] of [`crate::strength::JohnsonHolmquist2`]), and the solid update clamps to it.
/// Without a strength model the material can therefore carry any tension.
///
/// In a scene: `eos = { kind = "jh2", preset = "b4c" }`, or every one of `rho0`, `k1`, `k2`,
/// `k3` (explicit values override the preset's).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jh2Eos {
    /// Reference density ρ0 > 0 (kg/m³).
    pub rho0: f64,
    /// Bulk modulus K1 > 0 (Pa).
    pub k1: f64,
    /// Second coefficient K2 (Pa).
    pub k2: f64,
    /// Third coefficient K3 ≥ 0 (Pa).
    pub k3: f64,
}

impl Jh2Eos {
    /// Model name used in error messages and scene files.
    pub const NAME: &'static str = "jh2";

    /// Boron carbide: ρ0 = 2510, K1 = 233 GPa, K2 = −593 GPa, K3 = 2800 GPa (verify).
    pub const B4C: Jh2Eos = Jh2Eos {
        rho0: 2510.0,
        k1: 233.0e9,
        k2: -593.0e9,
        k3: 2800.0e9,
    };

    /// Named presets, as spelled in scene files.
    pub const PRESETS: [(&'static str, Jh2Eos); 1] = [("b4c", Self::B4C)];

    /// The preset called `name`, if there is one.
    pub fn preset(name: &str) -> Option<Self> {
        Self::PRESETS.iter().find(|(n, _)| *n == name).map(|(_, m)| *m)
    }

    /// Slope `A = dU_s/du_p` used for the shock impedance `ρ (c + A Δu)` of the pair Riemann
    /// problem: `max((1 + K2/K1)/2, 1)`.
    ///
    /// Derivation: with no energy term the Hugoniot from (ρ0, P = 0) is the curve P(μ) itself.
    /// The Rayleigh line gives `P = ρ0 U_s u_p` and mass conservation `u_p = η U_s` with
    /// `η = 1 − ρ0/ρ = μ/(1 + μ)`, so `U_s² = P/(ρ0 η)`. Expanding `μ = η + η² + …`,
    /// `P = K1 η + (K1 + K2) η² + O(η³)`, hence `U_s = c0 (1 + ½(1 + K2/K1) η + …)` with
    /// `c0² = K1/ρ0`, and since `u_p ≈ c0 η`, the weak-shock slope is `s0 = (1 + K2/K1)/2` (the
    /// inverse of the usual conversion `K2 = K1 (2s − 1)` from a linear U_s–u_p fit). For
    /// unbounded compression (any K1 > 0, K3 ≥ 0) `η → 1` in strong shocks, so
    /// `U_s/u_p = 1/η → 1` and the strong-shock slope is 1.
    ///
    /// Ceramic fits can have a strongly negative K2: B4C has `s0 = −0.77`, an anomalous
    /// Hugoniot on which U_s falls with u_p up to μ ≈ 0.08 (≈ 16 GPa) before it rises (local
    /// slope ≈ 1.4 at 30–45 GPa). A negative A would drive the impedance below ρc and, for large
    /// Δu, below zero; so A is bounded below by the strong-shock value 1, which overestimates
    /// the impedance of weak shocks in such materials (the robust, more dissipative side).
    pub fn shock_slope(&self) -> f64 {
        (0.5 * (1.0 + self.k2 / self.k1)).max(1.0)
    }

    /// A validated EOS: ρ0 > 0, K1 > 0, K3 ≥ 0 and `K1 + 2K2 μ + 3K3 μ² > 0` for all μ ≥ 0
    /// (K2 ≥ 0, or K2² < 3 K1 K3), so that c² > 0 in every compressed state.
    pub fn new(rho0: f64, k1: f64, k2: f64, k3: f64) -> Result<Self, EosError> {
        let bad = |key: &'static str, value: f64, requirement: &'static str| EosError::InvalidParameter {
            model: Self::NAME,
            key,
            value,
            requirement,
        };
        if !(rho0.is_finite() && rho0 > 0.0) {
            return Err(bad("rho0", rho0, "must be finite and > 0 (reference density)"));
        }
        if !(k1.is_finite() && k1 > 0.0) {
            return Err(bad("k1", k1, "must be finite and > 0 (bulk modulus)"));
        }
        if !(k3.is_finite() && k3 >= 0.0) {
            return Err(bad("k3", k3, "must be finite and >= 0"));
        }
        if !(k2.is_finite() && (k2 >= 0.0 || k2 * k2 < 3.0 * k1 * k3)) {
            return Err(bad(
                "k2",
                k2,
                "must be finite with k2 >= 0 or k2^2 < 3 k1 k3 (else dP/drho < 0 at some compression)",
            ));
        }
        Ok(Self { rho0, k1, k2, k3 })
    }

    /// Pressure at excess compression μ = ρ/ρ0 − 1.
    #[inline]
    pub fn pressure(&self, mu: f64) -> f64 {
        if mu > 0.0 {
            mu * (self.k1 + mu * (self.k2 + mu * self.k3))
        } else {
            self.k1 * mu
        }
    }
}

impl Eos for Jh2Eos {
    #[inline]
    fn state(&self, rho: f64, e: f64) -> Result<EosState, EosError> {
        if !(rho.is_finite() && rho > 0.0) {
            return Err(EosError::InvalidDensity { model: Self::NAME, rho });
        }
        if !e.is_finite() {
            return Err(EosError::NonFinite {
                model: Self::NAME,
                quantity: "specific internal energy e",
                value: e,
            });
        }
        let mu = rho / self.rho0 - 1.0;
        let p = self.pressure(mu);
        let dp_dmu = if mu > 0.0 {
            self.k1 + mu * (2.0 * self.k2 + 3.0 * mu * self.k3)
        } else {
            self.k1
        };
        let c2 = dp_dmu / self.rho0;
        if c2 < 0.0 || c2.is_nan() {
            return Err(EosError::ImaginarySoundSpeed {
                model: Self::NAME,
                rho,
                e,
                p,
                c2,
            });
        }
        Ok(EosState { p, c: c2.sqrt() })
    }

    /// The pressure does not depend on e: e = 0 where `p` is the pressure at `rho` (to 1e-12
    /// relative), else [`EosError::EnergyUndetermined`].
    fn energy(&self, rho: f64, p: f64) -> Result<f64, EosError> {
        let reachable = self.state(rho, 0.0)?.p;
        if (p - reachable).abs() <= 1e-12 * self.k1.max(p.abs()) {
            Ok(0.0)
        } else {
            Err(EosError::EnergyUndetermined {
                model: Self::NAME,
                rho,
                p,
                p_reachable: reachable,
            })
        }
    }

    fn min_pressure(&self) -> f64 {
        f64::NEG_INFINITY
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eos_pressure_and_sound_speed() {
        let eos = Jh2Eos::B4C;
        // at ρ0: p = 0, c = √(K1/ρ0) (exact to rounding)
        let s0 = eos.state(2510.0, 0.0).unwrap();
        assert_eq!(s0.p, 0.0);
        assert!((s0.c - (233e9f64 / 2510.0).sqrt()).abs() <= 1e-12 * s0.c);
        // μ = 0.05: K1 μ + K2 μ² + K3 μ³ by hand (1e-12 relative)
        let rho = 2510.0 * 1.05;
        let mu: f64 = rho / 2510.0 - 1.0;
        let want = 233e9 * mu - 593e9 * mu * mu + 2800e9 * mu.powi(3);
        let s = eos.state(rho, 123.0).unwrap();
        assert!((s.p - want).abs() <= 1e-12 * want);
        // c² = dP/dρ: compare with a central difference (relative error O(h²) ~ 1e-8)
        let h = 1e-4 * rho;
        let fd = (eos.state(rho + h, 0.0).unwrap().p - eos.state(rho - h, 0.0).unwrap().p) / (2.0 * h);
        assert!((s.c * s.c - fd).abs() <= 1e-6 * fd);
        // tension is linear
        assert!((eos.state(2510.0 * 0.99, 0.0).unwrap().p - 233e9 * (0.99 - 1.0)).abs() <= 1e-3);
        // energy inverse
        assert_eq!(eos.energy(rho, want), Ok(0.0));
        assert!(matches!(
            eos.energy(rho, 0.5 * want),
            Err(EosError::EnergyUndetermined { .. })
        ));
        // validation names the key
        assert!(matches!(
            Jh2Eos::new(2510.0, 233e9, -2000e9, 2800e9),
            Err(EosError::InvalidParameter { key: "k2", .. })
        ));
        assert!(matches!(
            Jh2Eos::new(2510.0, -1.0, 0.0, 0.0),
            Err(EosError::InvalidParameter { key: "k1", .. })
        ));
        assert_eq!(Jh2Eos::new(2510.0, 233e9, -593e9, 2800e9), Ok(Jh2Eos::B4C));
    }
}
