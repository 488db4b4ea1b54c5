//! Mie–Grüneisen equation of state with a linear U_s–u_p Hugoniot as reference curve.
//!
//! Parameters and form follow Steinberg, *Equation of state and strength properties of
//! selected materials*, LLNL UCRL-MA-106439 (1996) (the form used by Spheral and Uintah). With the compression η = 1 − ρ0/ρ:
//!
//! * compression (η > 0): p = ρ0 c0² η (1 − Γ0 η/2)/(1 − s η)² + ρ0 Γ0 e,
//! * tension (η ≤ 0): p = ρ0 c0² η + ρ0 Γ0 e.
//!
//! The energy term is ρ0 Γ0 e (Γ ρ = Γ0 ρ0 held constant), not ρ Γ0 e. With that choice the
//! principal Hugoniot is reproduced exactly: on it e = ½ p (1/ρ0 − 1/ρ) = p η/(2ρ0), so the
//! energy term Γ0 η p/2 cancels the (1 − Γ0 η/2) factor and p = ρ0 c0² η/(1 − s η)² = ρ0 U_s u_p.
//!
//! Sound speed, analytically: with f(η) the cold part, dη/dρ = ρ0/ρ² and
//! f'(η) = ρ0 c0² (1 + (s − Γ0) η)/(1 − s η)³ (compression; ρ0 c0² in tension),
//! c² = (∂p/∂ρ)_e + (p/ρ²)(∂p/∂e)_ρ = ρ0 (f'(η) + Γ0 p)/ρ².
//! At ρ = ρ0, e = 0 this gives c = c0.
//!
//! Range: the fit is singular at η = 1/s (infinite pressure); states with η ≥ 1/s are rejected as
//! beyond the fit's range. States with c² < 0 (deep tension with Γ0 > 0) are rejected.
//! The fit is not a phase model: tin's β–γ transition near 9 GPa and its melt on release from
//! shocks above ~20–25 GPa are not represented.

use super::{Eos, EosError, EosState, check_density, check_finite, check_parameter};

/// Mie–Grüneisen solid with a linear shock-speed/particle-speed Hugoniot U_s = c0 + s u_p.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MieGruneisen {
    /// Reference density ρ0 (kg/m³), where p = 0 at e = 0.
    pub rho0: f64,
    /// Bulk sound speed c0 (m/s), the U_s intercept of the Hugoniot.
    pub c0: f64,
    /// Hugoniot slope s = dU_s/du_p (dimensionless).
    pub s: f64,
    /// Grüneisen coefficient Γ0 at ρ0 (ρΓ = ρ0Γ0 held constant).
    pub gamma0: f64,
}

/// A point on the principal Hugoniot (shocked from ρ0, p = 0, e = 0, at rest).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HugoniotPoint {
    /// Shock speed U_s = c0 + s u_p.
    pub shock_speed: f64,
    /// Shocked density ρ = ρ0 U_s/(U_s − u_p).
    pub rho: f64,
    /// Shock pressure p = ρ0 U_s u_p.
    pub p: f64,
    /// Shocked specific internal energy e = ½ u_p².
    pub e: f64,
}

impl MieGruneisen {
    /// Model name used in error messages and scene files.
    pub const NAME: &'static str = "mie_gruneisen";

    /// Tin (Sn), Steinberg (1996): ρ0 = 7287 kg/m³, c0 = 2590 m/s, s = 1.49, Γ0 = 2.27.
    pub const TIN: MieGruneisen = MieGruneisen {
        rho0: 7287.0,
        c0: 2590.0,
        s: 1.49,
        gamma0: 2.27,
    };
    /// Aluminium 6061-T6, Steinberg (1996): 2703, 5240, 1.40, 1.97.
    pub const AL_6061_T6: MieGruneisen = MieGruneisen {
        rho0: 2703.0,
        c0: 5240.0,
        s: 1.40,
        gamma0: 1.97,
    };
    /// Aluminium 2024-T4, Steinberg (1996): 2785, 5328, 1.338, 2.00.
    pub const AL_2024_T4: MieGruneisen = MieGruneisen {
        rho0: 2785.0,
        c0: 5328.0,
        s: 1.338,
        gamma0: 2.00,
    };
    /// Aluminium 1100-O, Steinberg (1996): 2707, 5386, 1.339, 1.97.
    pub const AL_1100_O: MieGruneisen = MieGruneisen {
        rho0: 2707.0,
        c0: 5386.0,
        s: 1.339,
        gamma0: 1.97,
    };
    /// OFHC copper, Steinberg (1996): 8930, 3940, 1.489, 2.02.
    pub const CU_OFHC: MieGruneisen = MieGruneisen {
        rho0: 8930.0,
        c0: 3940.0,
        s: 1.489,
        gamma0: 2.02,
    };
    /// Lithium fluoride (single crystal; the usual VISAR window): 2638, 5150, 1.35, 1.63.
    ///
    /// Hugoniot U_s = 5.15 + 1.35 u_p km/s at ρ0 = 2638 kg/m³ as commonly quoted from the LASL
    /// compendium (S. P. Marsh (ed.), *LASL Shock Hugoniot Data*, Univ. of California Press,
    /// 1980); these values are **from memory, verify** against it. A secondary source agrees
    /// to 0.4 %: pyko's material library (ImpactsWiki/pyko, `materials.md`) uses 2640, 5144,
    /// 1.355, Γ0 = 1.6 (see `notes/solid_refs.md`). Γ0 = 1.63 is the value usually used for
    /// LiF (from memory, verify). The fit ignores LiF's small elastic precursor (HEL well below
    /// 1 GPa) and its strength; the VISAR window correction of the apparent velocity is not an
    /// EOS matter.
    pub const LIF: MieGruneisen = MieGruneisen {
        rho0: 2638.0,
        c0: 5150.0,
        s: 1.35,
        gamma0: 1.63,
    };

    /// Named presets, as spelled in scene files.
    pub const PRESETS: [(&'static str, MieGruneisen); 6] = [
        ("tin", Self::TIN),
        ("al_6061_t6", Self::AL_6061_T6),
        ("al_2024_t4", Self::AL_2024_T4),
        ("al_1100_o", Self::AL_1100_O),
        ("cu_ofhc", Self::CU_OFHC),
        ("lif", Self::LIF),
    ];

    /// The preset called `name`, if there is one.
    pub fn preset(name: &str) -> Option<Self> {
        Self::PRESETS.iter().find(|(n, _)| *n == name).map(|(_, m)| *m)
    }

    /// A validated model: all values finite, ρ0 > 0, c0 > 0, s > 0, Γ0 ≥ 0.
    pub fn new(rho0: f64, c0: f64, s: f64, gamma0: f64) -> Result<Self, EosError> {
        let n = Self::NAME;
        check_parameter(n, "rho0", rho0, rho0 > 0.0, "must be > 0 (reference density)")?;
        check_parameter(n, "c0", c0, c0 > 0.0, "must be > 0 (bulk sound speed)")?;
        check_parameter(
            n,
            "s",
            s,
            s > 0.0,
            "must be > 0 (slope of U_s = c0 + s u_p; the fit is valid for compressions η < 1/s)",
        )?;
        check_parameter(
            n,
            "gamma0",
            gamma0,
            gamma0 >= 0.0,
            "must be >= 0 (Grüneisen coefficient)",
        )?;
        Ok(Self { rho0, c0, s, gamma0 })
    }

    /// Largest compression η = 1 − ρ0/ρ the fit accepts (exclusive): 1/s.
    #[inline]
    pub fn max_compression(&self) -> f64 {
        1.0 / self.s
    }

    /// Principal-Hugoniot state behind a shock driven at particle speed `u_p` (≥ 0) into the
    /// material at rest at ρ0, p = 0, e = 0 (Rankine–Hugoniot jump conditions).
    pub fn hugoniot(&self, u_p: f64) -> HugoniotPoint {
        let us = self.c0 + self.s * u_p;
        HugoniotPoint {
            shock_speed: us,
            rho: self.rho0 * us / (us - u_p),
            p: self.rho0 * us * u_p,
            e: 0.5 * u_p * u_p,
        }
    }

    /// Cold (reference) part f(η) and its derivative f'(η), or an error past the singularity.
    #[inline]
    fn reference_curve(&self, rho: f64, eta: f64) -> Result<(f64, f64), EosError> {
        let k = self.rho0 * self.c0 * self.c0;
        if eta <= 0.0 {
            return Ok((k * eta, k));
        }
        let one_m_seta = 1.0 - self.s * eta;
        if one_m_seta <= 0.0 {
            return Err(EosError::BeyondHugoniotFit {
                rho,
                rho0: self.rho0,
                eta,
                eta_max: self.max_compression(),
            });
        }
        let inv = 1.0 / one_m_seta;
        let inv2 = inv * inv;
        let f = k * eta * (1.0 - 0.5 * self.gamma0 * eta) * inv2;
        let df = k * (1.0 + (self.s - self.gamma0) * eta) * inv2 * inv;
        Ok((f, df))
    }
}

impl Eos for MieGruneisen {
    #[inline]
    fn state(&self, rho: f64, e: f64) -> Result<EosState, EosError> {
        check_density(Self::NAME, rho)?;
        check_finite(Self::NAME, "specific internal energy e", e)?;
        let eta = 1.0 - self.rho0 / rho;
        let (f, df) = self.reference_curve(rho, eta)?;
        let p = f + self.rho0 * self.gamma0 * e;
        let c2 = self.rho0 * (df + self.gamma0 * p) / (rho * rho);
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

    fn energy(&self, rho: f64, p: f64) -> Result<f64, EosError> {
        check_density(Self::NAME, rho)?;
        check_finite(Self::NAME, "pressure p", p)?;
        let eta = 1.0 - self.rho0 / rho;
        let (f, _) = self.reference_curve(rho, eta)?;
        if self.gamma0 == 0.0 {
            // p does not depend on e: only p = f(η) is reachable, with any e; the reachable
            // pressure (to round-off of the reference curve) is given e = 0
            if (p - f).abs() <= 1e-12 * (self.rho0 * self.c0 * self.c0) {
                return Ok(0.0);
            }
            return Err(EosError::EnergyUndetermined {
                model: Self::NAME,
                rho,
                p,
                p_reachable: f,
            });
        }
        let e = (p - f) / (self.rho0 * self.gamma0);
        // reject a (ρ, p) pair whose state would have c² < 0
        self.state(rho, e)?;
        Ok(e)
    }

    /// −ρ0 c0²/Γ0: below it the tension branch has c² < 0 (for Γ0 = 0 there is no bound,
    /// −∞). Spall is the damage model's business, not the EOS's.
    #[inline]
    fn min_pressure(&self) -> f64 {
        if self.gamma0 > 0.0 {
            -self.rho0 * self.c0 * self.c0 / self.gamma0
        } else {
            f64::NEG_INFINITY
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tin_on_a_rigid_wall_at_930_m_per_s() {
        // Hugoniot P = ρ0 (c0 + s u_p) u_p ≈ 7287 · (2590 + 1.49·930) · 930 ≈ 27 GPa. Feed the Rankine–Hugoniot
        // (ρ, e) into p(ρ, e): with the ρ0Γ0e form the Γ0 terms cancel exactly on the Hugoniot,
        // so the only error is round-off (1e-12 relative allows ~1e4 ulps for the cancellation
        // in 1 − sη).
        let tin = MieGruneisen::TIN;
        let h = tin.hugoniot(930.0);
        let p_h = 7287.0 * (2590.0 + 1.49 * 930.0) * 930.0;
        assert!((h.p - p_h).abs() <= 1e-15 * p_h);
        assert!((p_h - 26.94e9).abs() < 0.01e9, "p_H = {p_h}");
        // RH energy from the pressure, as the brief states it: e = ½ p (1/ρ0 − 1/ρ)
        let e = 0.5 * h.p * (1.0 / tin.rho0 - 1.0 / h.rho);
        assert!((e - h.e).abs() <= 1e-12 * h.e, "{e} vs ½u_p² = {}", h.e);
        let p = tin.state(h.rho, e).unwrap().p;
        assert!((p - p_h).abs() <= 1e-12 * p_h, "p = {p}, p_H = {p_h}");
    }

    #[test]
    fn every_preset_reproduces_its_hugoniot() {
        // u_p from 10 m/s to 3 km/s for every preset; same round-off tolerance as above.
        for (name, m) in MieGruneisen::PRESETS {
            for &u_p in &[10.0, 100.0, 500.0, 930.0, 2000.0, 3000.0] {
                let h = m.hugoniot(u_p);
                let p = m.state(h.rho, h.e).unwrap().p;
                assert!(
                    (p - h.p).abs() <= 1e-12 * h.p,
                    "{name} u_p = {u_p}: p = {p}, p_H = {}",
                    h.p
                );
            }
        }
    }

    #[test]
    fn sound_speed_at_reference_is_c0() {
        // η = 0, e = 0: c² = ρ0 · ρ0c0² / ρ0² = c0² up to round-off (1e-15 relative).
        for (name, m) in MieGruneisen::PRESETS {
            let s = m.state(m.rho0, 0.0).unwrap();
            assert_eq!(s.p, 0.0, "{name}");
            assert!((s.c - m.c0).abs() <= 1e-15 * m.c0, "{name}: c = {}", s.c);
        }
    }

    /// c² from centred finite differences of p(ρ, e), as an independent check of the analytic
    /// derivative (the code itself does not difference).
    fn c2_by_differences(m: &MieGruneisen, rho: f64, e: f64) -> f64 {
        let p = |r: f64, e: f64| m.state(r, e).unwrap().p;
        let hr = 1e-6 * rho;
        let he = 1e-6 * (e.abs() + m.c0 * m.c0 * 1e-2);
        let dp_drho = (p(rho + hr, e) - p(rho - hr, e)) / (2.0 * hr);
        let dp_de = (p(rho, e + he) - p(rho, e - he)) / (2.0 * he);
        dp_drho + p(rho, e) / (rho * rho) * dp_de
    }

    #[test]
    fn analytic_sound_speed_matches_finite_differences() {
        // Compression, tension and energy offsets; centred differences with relative step 1e-6
        // are accurate to ~1e-8 relative (truncation ~h², round-off ~ε/h ≈ 1e-10), so 1e-6.
        let m = MieGruneisen::TIN;
        for &(ratio, e) in &[
            (1.3, 2.0e5),
            (1.1, 0.0),
            (1.5, 1.0e6),
            (0.95, 0.0),
            (0.9, -1.0e4),
            (1.0, 5.0e4),
        ] {
            let rho = ratio * m.rho0;
            let c2 = m.state(rho, e).unwrap().c.powi(2);
            let fd = c2_by_differences(&m, rho, e);
            assert!((c2 - fd).abs() <= 1e-6 * fd, "ρ/ρ0 = {ratio}, e = {e}: {c2} vs {fd}");
        }
    }

    #[test]
    fn pressure_and_sound_speed_are_continuous_at_reference_density() {
        // both branches meet at η = 0 with the same value and slope: compare ρ0(1 ± 1e-9).
        // p changes by ~ρ0c0²·1e-9 ≈ 49 Pa over the step, c by O(1e-9) relative; tolerances
        // allow for that step, not more.
        let m = MieGruneisen::CU_OFHC;
        let lo = m.state(m.rho0 * (1.0 - 1e-9), 1.0e3).unwrap();
        let hi = m.state(m.rho0 * (1.0 + 1e-9), 1.0e3).unwrap();
        let k = m.rho0 * m.c0 * m.c0;
        assert!((hi.p - lo.p).abs() < 3e-9 * k);
        assert!((hi.c - lo.c).abs() < 1e-8 * m.c0);
    }

    #[test]
    fn energy_inverts_pressure() {
        // e(ρ, p) then p(ρ, e): round-off only (1e-9 relative to ρ0c0², since p − f(η) cancels).
        let m = MieGruneisen::AL_6061_T6;
        let k = m.rho0 * m.c0 * m.c0;
        for &(ratio, p) in &[(1.0, 1.0e5), (1.2, 2.0e10), (0.98, -1.0e9), (1.4, 8.0e10)] {
            let rho = ratio * m.rho0;
            let e = m.energy(rho, p).unwrap();
            let back = m.state(rho, e).unwrap().p;
            assert!((back - p).abs() <= 1e-9 * k, "{p} -> {back}");
        }
    }

    #[test]
    fn compression_beyond_the_fit_is_rejected() {
        let m = MieGruneisen::TIN;
        // η = 1/s exactly and beyond: ρ = ρ0/(1 − 1/s)
        let rho_sing = m.rho0 / (1.0 - 1.0 / m.s);
        for rho in [rho_sing, 1.01 * rho_sing, 10.0 * rho_sing] {
            let err = m.state(rho, 0.0).unwrap_err();
            assert!(matches!(err, EosError::BeyondHugoniotFit { .. }), "{rho}: {err}");
            let msg = err.to_string();
            assert!(msg.contains("beyond"), "{msg}");
        }
        // just below the singularity the state exists (huge pressure)
        let s = m.state(0.999 * rho_sing, 0.0).unwrap();
        assert!(s.p > 1e12);
    }

    #[test]
    fn deep_tension_is_rejected_and_min_pressure_is_the_bound() {
        let m = MieGruneisen::TIN;
        let p_min = m.min_pressure();
        assert!((p_min + 7287.0 * 2590.0 * 2590.0 / 2.27).abs() < 1.0);
        // c² = ρ0 (ρ0 c0² + Γ0 p)/ρ² changes sign exactly at p = p_min on the tension branch
        let rho = 0.9 * m.rho0;
        assert!(m.energy(rho, 0.99 * p_min).is_ok());
        assert!(matches!(
            m.energy(rho, 1.01 * p_min),
            Err(EosError::ImaginarySoundSpeed { .. })
        ));
    }

    #[test]
    fn lif_preset_values() {
        // The `lif` preset is exactly the values of its doc (ρ0 = 2638, c0 = 5150, s = 1.35,
        // Γ0 = 1.63): exact comparison, these are constants, not computed.
        let lif = MieGruneisen::preset("lif").expect("lif is a preset");
        assert_eq!(lif, MieGruneisen::LIF);
        assert_eq!((lif.rho0, lif.c0, lif.s, lif.gamma0), (2638.0, 5150.0, 1.35, 1.63));
        assert_eq!(MieGruneisen::new(2638.0, 5150.0, 1.35, 1.63), Ok(lif));
        // A 1 km/s particle speed gives U_s = 6.5 km/s and p = ρ0 U_s u_p = 17.147 GPa (hand
        // arithmetic; 1e-12 relative allows round-off only).
        let h = lif.hugoniot(1000.0);
        assert!((h.shock_speed - 6500.0).abs() <= 1e-12 * 6500.0);
        assert!((h.p - 17.147e9).abs() <= 1e-12 * 17.147e9, "p = {}", h.p);
    }

    #[test]
    fn parameters_are_checked() {
        assert!(MieGruneisen::new(7287.0, 2590.0, 1.49, 2.27).is_ok());
        let msg = MieGruneisen::new(-1.0, 2590.0, 1.49, 2.27).unwrap_err().to_string();
        assert!(msg.contains("rho0 = -1"), "{msg}");
        let msg = MieGruneisen::new(7287.0, 2590.0, 0.0, 2.27).unwrap_err().to_string();
        assert!(msg.contains("s = 0"), "{msg}");
        let msg = MieGruneisen::new(7287.0, 2590.0, 1.49, -0.1).unwrap_err().to_string();
        assert!(msg.contains("gamma0 = -0.1"), "{msg}");
        assert!(MieGruneisen::new(7287.0, f64::NAN, 1.49, 2.27).is_err());
        assert!(matches!(
            MieGruneisen::new(7287.0, 2590.0, 1.49, 0.0)
                .unwrap()
                .energy(7287.0, 1.0),
            Err(EosError::EnergyUndetermined { .. })
        ));
    }
}
