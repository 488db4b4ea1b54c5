//! Johnson–Cook cumulative damage (fracture) model.
//!
//! G. R. Johnson & W. H. Cook, *Fracture characteristics of three metals subjected to various
//! strains, strain rates, temperatures and pressures*, Eng. Fract. Mech. 21 (1985) 31–48,
//! eqs. (1)–(2):
//!
//! ```text
//! ε_f = [D1 + D2 exp(D3 σ*)] [1 + D4 ln ε̇*] [1 + D5 T*],   σ* = σ_m/σ_eq = −p/σ_eq,
//! D  = Σ Δε_p / ε_f,   failure at D ≥ 1.
//! ```
//!
//! σ* is the stress triaxiality (positive in tension, where with D3 < 0 the fracture strain is
//! smallest). ε̇* = ε̇/ε̇0 is clamped to ≥ 1 and T* to [0, 1], as in the strength model; the rate
//! is the equivalent total strain rate of the step ([`StrengthStep::strain_rate`]) and σ_eq the
//! returned von Mises stress ([`StrengthStep::sigma_eq`]). Steps without plastic flow, or with
//! σ_eq = 0 (melted), add no damage. A non-positive ε_f (possible with some fits far outside
//! their range) fails the particle at the first plastic step. Damage does not soften the
//! strength before failure (the 1985 paper's use); at failure the particle carries no tension
//! and no shear (see [`super`]).
//!
//! State: `damage`, `failed`. Output: `damage`, `failed`.
//!
//! Presets (D1…D5 from Johnson & Cook, Eng. Fract. Mech. 21 (1985) 31, Table 1, as quoted
//! by a secondary source: **verify** against the paper; T_melt from Johnson & Cook 1983): `steel_4340`: 0.05, 3.44, −2.12, 0.002, 0.61,
//! T_melt = 1793 K; `cu_ofhc`: 0.54, 4.89, −3.03, 0.014, 1.12, T_melt = 1356 K. T_room = 294 K.
//! The OFHC copper five are corroborated by independent code inputs that quote them from the
//! 1985 paper (BENCHMARKS.md, "Johnson–Cook damage"); the paper's own table was not read, and
//! the 4340 values were not checked.

use super::Damage;
use crate::strength::{
    ROOM_TEMPERATURE, SolidModelError, SolidState, StrengthStep, check, homologous_temperature, rate_factor,
};

/// Johnson–Cook damage parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JohnsonCookDamage {
    /// D1.
    pub d1: f64,
    /// D2.
    pub d2: f64,
    /// D3.
    pub d3: f64,
    /// D4.
    pub d4: f64,
    /// D5.
    pub d5: f64,
    /// Melting temperature (K).
    pub t_melt: f64,
    /// Room temperature (K).
    pub t_room: f64,
    /// Reference strain rate ε̇0 (1/s).
    pub ref_strain_rate: f64,
}

impl JohnsonCookDamage {
    /// Model name used in error messages and scene files.
    pub const NAME: &'static str = "johnson_cook_damage";

    /// 4340 steel (Johnson & Cook 1985; verify).
    pub const STEEL_4340: JohnsonCookDamage = JohnsonCookDamage {
        d1: 0.05,
        d2: 3.44,
        d3: -2.12,
        d4: 0.002,
        d5: 0.61,
        t_melt: 1793.0,
        t_room: ROOM_TEMPERATURE,
        ref_strain_rate: 1.0,
    };
    /// OFHC copper (Johnson & Cook 1985, as quoted by secondary sources; see the module docs).
    pub const CU_OFHC: JohnsonCookDamage = JohnsonCookDamage {
        d1: 0.54,
        d2: 4.89,
        d3: -3.03,
        d4: 0.014,
        d5: 1.12,
        t_melt: 1356.0,
        t_room: ROOM_TEMPERATURE,
        ref_strain_rate: 1.0,
    };

    /// Named presets, as spelled in scene files.
    pub const PRESETS: [(&'static str, JohnsonCookDamage); 2] =
        [("steel_4340", Self::STEEL_4340), ("cu_ofhc", Self::CU_OFHC)];

    /// The model if every value is finite, T_room > 0, T_melt > T_room, ε̇0 > 0 and the
    /// quasi-static, room-temperature fracture strain at zero triaxiality, D1 + D2, is > 0.
    pub fn validated(self) -> Result<Self, SolidModelError> {
        let n = Self::NAME;
        for (key, v) in [
            ("d1", self.d1),
            ("d2", self.d2),
            ("d3", self.d3),
            ("d4", self.d4),
            ("d5", self.d5),
        ] {
            check(n, key, v, true, "")?;
        }
        check(
            n,
            "d2",
            self.d2,
            self.d1 + self.d2 > 0.0,
            "d1 + d2 must be > 0 (the fracture strain at zero triaxiality)",
        )?;
        check(
            n,
            "t_room",
            self.t_room,
            self.t_room > 0.0,
            "must be > 0 (absolute temperature, K)",
        )?;
        check(
            n,
            "t_melt",
            self.t_melt,
            self.t_melt > self.t_room,
            &format!("must be > t_room = {} K", self.t_room),
        )?;
        check(
            n,
            "ref_strain_rate",
            self.ref_strain_rate,
            self.ref_strain_rate > 0.0,
            "must be > 0 (1/s)",
        )?;
        Ok(self)
    }

    /// Fracture strain ε_f at triaxiality `triaxiality` (= −p/σ_eq), strain rate `rate` and
    /// temperature `t`.
    #[inline]
    pub fn fracture_strain(&self, triaxiality: f64, rate: f64, t: f64) -> f64 {
        let t_star = homologous_temperature(t, self.t_room, self.t_melt);
        (self.d1 + self.d2 * (self.d3 * triaxiality).exp())
            * rate_factor(self.d4, rate, self.ref_strain_rate)
            * (1.0 + self.d5 * t_star)
    }
}

impl Damage for JohnsonCookDamage {
    #[inline]
    fn update(&self, state: &mut SolidState, p: f64, step: &StrengthStep) -> bool {
        if state.failed || step.delta_eps_p <= 0.0 || step.sigma_eq <= 0.0 {
            return false;
        }
        let eps_f = self.fracture_strain(-p / step.sigma_eq, step.strain_rate, state.temperature);
        if eps_f > 0.0 {
            state.damage += step.delta_eps_p / eps_f;
        } else {
            state.damage = 1.0;
        }
        if state.damage >= 1.0 {
            state.fail();
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fracture_strain_by_hand() {
        // σ* = 1/3 (uniaxial tension), ε̇ = 1e3/s, T = 500 K, 4340 steel; 1e-14 relative.
        let m = JohnsonCookDamage::STEEL_4340;
        let want = (0.05 + 3.44 * (-2.12f64 / 3.0).exp())
            * (1.0 + 0.002 * 1e3f64.ln())
            * (1.0 + 0.61 * (500.0 - 294.0) / (1793.0 - 294.0));
        let got = m.fracture_strain(1.0 / 3.0, 1e3, 500.0);
        assert!((got - want).abs() <= 1e-14 * want);
        // quasi-static, room temperature, zero triaxiality: D1 + D2 exactly
        assert_eq!(m.fracture_strain(0.0, 0.1, 294.0), 0.05 + 3.44);
    }

    #[test]
    fn damage_accumulates_to_one_at_the_fracture_strain() {
        // Constant σ*, rate and T: ε_f is constant and D = Σ Δε_p/ε_f. With N equal increments
        // of ε_f/N, the particle is intact after N − 1 (D = (N−1)/N to 1e-12) and has failed by
        // step N + 1 at the latest (step N lands on 1 up to rounding).
        let m = JohnsonCookDamage::CU_OFHC;
        let p = -0.1e9;
        let sigma_eq = 0.3e9;
        let rate = 1e4;
        let mut state = SolidState::default();
        let eps_f = m.fracture_strain(-p / sigma_eq, rate, state.temperature);
        let n = 100;
        let step = StrengthStep {
            delta_eps_p: eps_f / n as f64,
            strain_rate: rate,
            sigma_eq,
            ..StrengthStep::default()
        };
        for k in 1..n {
            assert!(!m.update(&mut state, p, &step));
            assert!((state.damage - k as f64 / n as f64).abs() <= 1e-12);
        }
        let failed_at_n = m.update(&mut state, p, &step);
        if !failed_at_n {
            assert!((state.damage - 1.0).abs() <= 1e-12);
            assert!(m.update(&mut state, p, &step));
        }
        assert!(state.failed);
        assert_eq!(state.damage, 1.0);
        assert_eq!(state.s, nalgebra::Matrix3::zeros());
        // once failed, nothing more happens
        assert!(!m.update(&mut state, p, &step));
    }

    #[test]
    fn tension_damages_faster_than_compression() {
        // D3 < 0: ε_f decreases with triaxiality.
        let m = JohnsonCookDamage::STEEL_4340;
        assert!(m.fracture_strain(1.0, 1.0, 294.0) < m.fracture_strain(0.0, 1.0, 294.0));
        assert!(m.fracture_strain(0.0, 1.0, 294.0) < m.fracture_strain(-1.0, 1.0, 294.0));
        // no plastic strain, no damage
        let mut s = SolidState::default();
        let step = StrengthStep {
            sigma_eq: 1e9,
            ..StrengthStep::default()
        };
        assert!(!m.update(&mut s, -1e9, &step));
        assert_eq!(s.damage, 0.0);
    }

    #[test]
    fn validation_names_the_key() {
        let cases: [(JohnsonCookDamage, &str); 4] = [
            (
                JohnsonCookDamage {
                    t_melt: 294.0,
                    ..JohnsonCookDamage::CU_OFHC
                },
                "t_melt",
            ),
            (
                JohnsonCookDamage {
                    d3: f64::NAN,
                    ..JohnsonCookDamage::CU_OFHC
                },
                "d3",
            ),
            (
                JohnsonCookDamage {
                    d1: -1.0,
                    d2: 0.5,
                    ..JohnsonCookDamage::CU_OFHC
                },
                "d2",
            ),
            (
                JohnsonCookDamage {
                    ref_strain_rate: 0.0,
                    ..JohnsonCookDamage::CU_OFHC
                },
                "ref_strain_rate",
            ),
        ];
        for (m, key) in cases {
            match m.validated() {
                Err(SolidModelError::InvalidParameter { model, key: k, .. }) => {
                    assert_eq!((model, k), ("johnson_cook_damage", key));
                }
                other => panic!("{key}: {other:?}"),
            }
        }
        for (_, m) in JohnsonCookDamage::PRESETS {
            assert_eq!(m.validated(), Ok(m));
        }
    }
}
