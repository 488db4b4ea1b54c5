//! Johnson–Cook strength: work hardening, strain-rate hardening and thermal softening.
//!
//! G. R. Johnson & W. H. Cook, *A constitutive model and data for metals subjected to large
//! strains, high strain rates and high temperatures*, Proc. 7th Int. Symp. Ballistics, The
//! Hague (1983) 541–547, eq. (1):
//!
//! ```text
//! Y = (A + B ε_pⁿ)(1 + C ln ε̇*)(1 − T*ᵐ),
//! ε̇* = ε̇/ε̇0 (clamped to ≥ 1, so ln ε̇* ≥ 0),  T* = (T − T_room)/(T_melt − T_room) ∈ [0, 1].
//! ```
//!
//! The rate ε̇ is the equivalent total strain rate `√(2/3 ė:ė)` of the step (explicit, no lag,
//! no iteration; in fully developed plastic flow the elastic rate vanishes and it equals the
//! plastic rate the model was fitted with). At T ≥ T_melt the yield stress is zero (melt).
//! The temperature rises with the plastic work, `ΔT = β W_p / c_v` (β: Taylor–Quinney
//! fraction, default 0.9). G is constant.
//!
//! State: `s`, `eps_p`, `temperature`. Output: `s`, `eps_p`, `temperature`.
//!
//! Presets (A, B, n, C, m, T_melt):
//! * `cu_ofhc`: A = 90 MPa, B = 292 MPa, n = 0.31, C = 0.025, m = 1.09, T_melt = 1356 K
//!   (Johnson & Cook 1983, Table 1); c_v = 383 J/(kg K) (Johnson & Cook 1983, Table 1);
//!   G = 47.7 GPa (Steinberg, UCRL-MA-106439 (1996)).
//! * `steel_4340`: A = 792 MPa, B = 510 MPa, n = 0.26, C = 0.014, m = 1.03, T_melt = 1793 K
//!   (Johnson & Cook 1983); c_v = 477 J/(kg K) (Johnson & Cook 1983, Table 1);
//!   G = 77.5 GPa (a typical handbook value for low-alloy steels).
//! * `al_6061_t6`: A = 324 MPa, B = 114 MPa, n = 0.42, C = 0.002, m = 1.34 (Lesuer et al.,
//!   UCRL-JC-134118 (1999)); T_melt = 925 K, c_v = 896 J/(kg K) (handbook values for
//!   6061); G = 27.6 GPa (Steinberg 1996).
//!
//! The shear moduli, specific heats and the Al melting point were recalled, not re-read from
//! the sources: verify before relying on them. T_room = 294 K throughout.

use nalgebra::Matrix3;

use super::{
    PlasticHeating, ROOM_TEMPERATURE, SolidModelError, SolidState, Strength, StrengthStep, check,
    homologous_temperature, hypoelastic_update, rate_factor,
};

/// Johnson–Cook strength model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JohnsonCook {
    /// Quasi-static yield stress A > 0 (Pa).
    pub a: f64,
    /// Hardening modulus B ≥ 0 (Pa).
    pub b: f64,
    /// Hardening exponent n > 0.
    pub n: f64,
    /// Strain-rate coefficient C ≥ 0.
    pub c: f64,
    /// Thermal-softening exponent m > 0.
    pub m: f64,
    /// Melting temperature T_melt > T_room (K).
    pub t_melt: f64,
    /// Room (reference) temperature T_room > 0 (K).
    pub t_room: f64,
    /// Reference strain rate ε̇0 > 0 (1/s).
    pub ref_strain_rate: f64,
    /// Shear modulus G > 0 (Pa).
    pub shear_modulus: f64,
    /// Specific heat c_v > 0 (J/(kg K)).
    pub specific_heat: f64,
    /// Taylor–Quinney fraction β ∈ [0, 1].
    pub taylor_quinney: f64,
}

impl JohnsonCook {
    /// Model name used in error messages and scene files.
    pub const NAME: &'static str = "johnson_cook";
    /// Default Taylor–Quinney fraction of plastic work turned into heat.
    pub const DEFAULT_TAYLOR_QUINNEY: f64 = 0.9;

    /// OFHC copper (Johnson & Cook 1983; G from Steinberg 1996).
    pub const CU_OFHC: JohnsonCook = JohnsonCook {
        a: 90.0e6,
        b: 292.0e6,
        n: 0.31,
        c: 0.025,
        m: 1.09,
        t_melt: 1356.0,
        t_room: ROOM_TEMPERATURE,
        ref_strain_rate: 1.0,
        shear_modulus: 47.7e9,
        specific_heat: 383.0,
        taylor_quinney: Self::DEFAULT_TAYLOR_QUINNEY,
    };
    /// 4340 steel (Johnson & Cook 1983; G a handbook value, verify).
    pub const STEEL_4340: JohnsonCook = JohnsonCook {
        a: 792.0e6,
        b: 510.0e6,
        n: 0.26,
        c: 0.014,
        m: 1.03,
        t_melt: 1793.0,
        t_room: ROOM_TEMPERATURE,
        ref_strain_rate: 1.0,
        shear_modulus: 77.5e9,
        specific_heat: 477.0,
        taylor_quinney: Self::DEFAULT_TAYLOR_QUINNEY,
    };
    /// Aluminium 6061-T6 (Lesuer et al. 1999; G from Steinberg 1996).
    pub const AL_6061_T6: JohnsonCook = JohnsonCook {
        a: 324.0e6,
        b: 114.0e6,
        n: 0.42,
        c: 0.002,
        m: 1.34,
        t_melt: 925.0,
        t_room: ROOM_TEMPERATURE,
        ref_strain_rate: 1.0,
        shear_modulus: 27.6e9,
        specific_heat: 896.0,
        taylor_quinney: Self::DEFAULT_TAYLOR_QUINNEY,
    };

    /// Named presets, as spelled in scene files.
    pub const PRESETS: [(&'static str, JohnsonCook); 3] = [
        ("cu_ofhc", Self::CU_OFHC),
        ("steel_4340", Self::STEEL_4340),
        ("al_6061_t6", Self::AL_6061_T6),
    ];

    /// The model if every parameter is in range, else an error naming the key and why.
    pub fn validated(self) -> Result<Self, SolidModelError> {
        let n = Self::NAME;
        check(
            n,
            "a",
            self.a,
            self.a > 0.0,
            "must be > 0 (initial yield stress; zero yield stress is a fluid: declare no strength model)",
        )?;
        check(n, "b", self.b, self.b >= 0.0, "must be >= 0 (hardening modulus)")?;
        check(n, "n", self.n, self.n > 0.0, "must be > 0 (hardening exponent)")?;
        check(n, "c", self.c, self.c >= 0.0, "must be >= 0 (strain-rate coefficient)")?;
        check(n, "m", self.m, self.m > 0.0, "must be > 0 (thermal-softening exponent)")?;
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
            &format!(
                "must be > t_room = {} K (T* = (T - t_room)/(t_melt - t_room))",
                self.t_room
            ),
        )?;
        check(
            n,
            "ref_strain_rate",
            self.ref_strain_rate,
            self.ref_strain_rate > 0.0,
            "must be > 0 (1/s)",
        )?;
        check(
            n,
            "shear_modulus",
            self.shear_modulus,
            self.shear_modulus > 0.0,
            "must be > 0 (a negative or zero shear modulus is unphysical)",
        )?;
        check(
            n,
            "specific_heat",
            self.specific_heat,
            self.specific_heat > 0.0,
            "must be > 0 (J/(kg K))",
        )?;
        check(
            n,
            "taylor_quinney",
            self.taylor_quinney,
            (0.0..=1.0).contains(&self.taylor_quinney),
            "must lie in [0, 1] (fraction of plastic work turned into heat)",
        )?;
        Ok(self)
    }

    /// Homologous temperature T* ∈ [0, 1].
    #[inline]
    pub fn homologous_temperature(&self, t: f64) -> f64 {
        homologous_temperature(t, self.t_room, self.t_melt)
    }
}

impl Strength for JohnsonCook {
    #[inline]
    fn shear_modulus(&self, _state: &SolidState) -> f64 {
        self.shear_modulus
    }

    #[inline]
    fn yield_stress(&self, _p: f64, eps_p: f64, rate: f64, t: f64, _damage: f64) -> f64 {
        let hardening = self.a + self.b * eps_p.max(0.0).powf(self.n);
        let t_star = self.homologous_temperature(t);
        let softening = if t_star > 0.0 { 1.0 - t_star.powf(self.m) } else { 1.0 };
        hardening * rate_factor(self.c, rate, self.ref_strain_rate) * softening
    }

    #[inline]
    fn heating(&self) -> Option<PlasticHeating> {
        Some(PlasticHeating {
            taylor_quinney: self.taylor_quinney,
            specific_heat: self.specific_heat,
        })
    }

    fn initial_state(&self) -> SolidState {
        SolidState::at_rest(self.t_room)
    }

    #[inline]
    fn update(&self, state: &mut SolidState, l: &Matrix3<f64>, p: f64, rho: f64, dt: f64) -> StrengthStep {
        hypoelastic_update(self, state, l, p, rho, dt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_point_gives_a() {
        // ε_p = 0, ε̇ ≤ ε̇0, T = T_room: Y = A exactly.
        for (_, m) in JohnsonCook::PRESETS {
            assert_eq!(m.yield_stress(0.0, 0.0, 0.5, m.t_room, 0.0), m.a);
            assert_eq!(m.yield_stress(0.0, 0.0, 1.0, m.t_room - 50.0, 0.0), m.a);
        }
    }

    #[test]
    fn yield_formula_by_hand() {
        // ε_p = 0.2, ε̇ = 1e3/s, T = 600 K for Cu, evaluated term by term (1e-14 relative).
        let m = JohnsonCook::CU_OFHC;
        let want = (90e6 + 292e6 * 0.2f64.powf(0.31))
            * (1.0 + 0.025 * 1e3f64.ln())
            * (1.0 - ((600.0f64 - 294.0) / (1356.0 - 294.0)).powf(1.09));
        let got = m.yield_stress(0.0, 0.2, 1e3, 600.0, 0.0);
        assert!((got - want).abs() <= 1e-14 * want);
        // at and above melt: no strength
        assert_eq!(m.yield_stress(0.0, 0.2, 1e3, 1356.0, 0.0), 0.0);
        assert_eq!(m.yield_stress(0.0, 0.2, 1e3, 2000.0, 0.0), 0.0);
    }

    #[test]
    fn plastic_work_heats_by_beta_w_over_cv() {
        // One large shear step far beyond yield: ΔT = β W_p / c_v with W_p = Y Δε_p / ρ, exactly
        // as computed (1e-14 relative), and the state's temperature moved by ΔT.
        let m = JohnsonCook::STEEL_4340;
        let rho = 7830.0;
        let mut state = m.initial_state();
        let l = nalgebra::Matrix3::new(0.0, 1.0e5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let dt = 1.0e-7; // shear strain 1e-2, ~10× the yield strain
        let step = m.update(&mut state, &l, 0.0, rho, dt);
        assert!(step.delta_eps_p > 0.0);
        // the rate used: ė_xy = ė_yx = 5e4, so √(2/3 · 2 · 2.5e9) = 1e5/√3
        assert!((step.strain_rate - 1.0e5 / 3f64.sqrt()).abs() <= 1e-10 * step.strain_rate);
        let y = m.yield_stress(0.0, 0.0, step.strain_rate, m.t_room, 0.0);
        assert_eq!(step.yield_stress, y);
        let w = y * step.delta_eps_p / rho;
        assert!((step.plastic_work - w).abs() <= 1e-14 * w);
        let dt_want = 0.9 * w / 477.0;
        assert!((step.delta_temperature - dt_want).abs() <= 1e-14 * dt_want);
        assert!((state.temperature - (m.t_room + dt_want)).abs() <= 1e-12 * state.temperature);
        // returned to the surface (1e-14 relative)
        assert!((step.sigma_eq - y).abs() <= 1e-14 * y);
    }

    #[test]
    fn bilinear_hardening_is_johnson_cook_with_n_one_and_no_rate_or_heat() {
        // Linear isotropic hardening Y = Y0 + H ε_p (H the plastic modulus dY/dε_p, as in the
        // Wilkins–Guinan / Simo Taylor bar: Y0 = 400 MPa, H = 100 MPa) is A = Y0, B = H,
        // n = 1, C = 0, β = 0: no rate term at any rate, no heating, so T stays at t_room
        // and the thermal factor is 1. Exact to rounding (1e-15 relative).
        let m = JohnsonCook {
            a: 400e6,
            b: 100e6,
            n: 1.0,
            c: 0.0,
            m: 1.0,
            taylor_quinney: 0.0,
            shear_modulus: 43.33e9,
            ..JohnsonCook::CU_OFHC
        }
        .validated()
        .unwrap();
        for eps in [0.0, 0.1, 1.0, 3.0] {
            for rate in [0.1, 1e3, 1e6] {
                let want = 400e6 + 100e6 * eps;
                let got = m.yield_stress(0.0, eps, rate, m.t_room, 0.0);
                assert!((got - want).abs() <= 1e-15 * want, "{eps} {rate}: {got}");
            }
        }
        // a plastic step books Δε_p but no temperature rise
        let mut state = m.initial_state();
        let l = nalgebra::Matrix3::new(0.0, 1.0e5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let step = m.update(&mut state, &l, 0.0, 8930.0, 1.0e-7);
        assert!(step.delta_eps_p > 0.0 && step.plastic_work > 0.0);
        assert_eq!(step.delta_temperature, 0.0);
        assert_eq!(state.temperature, m.t_room);
    }

    #[test]
    fn validation_names_the_key() {
        let cases: [(JohnsonCook, &str); 7] = [
            (
                JohnsonCook {
                    a: 0.0,
                    ..JohnsonCook::CU_OFHC
                },
                "a",
            ),
            (
                JohnsonCook {
                    shear_modulus: -1e9,
                    ..JohnsonCook::CU_OFHC
                },
                "shear_modulus",
            ),
            (
                JohnsonCook {
                    t_melt: 294.0,
                    ..JohnsonCook::CU_OFHC
                },
                "t_melt",
            ),
            (
                JohnsonCook {
                    t_melt: 200.0,
                    ..JohnsonCook::CU_OFHC
                },
                "t_melt",
            ),
            (
                JohnsonCook {
                    taylor_quinney: 1.5,
                    ..JohnsonCook::CU_OFHC
                },
                "taylor_quinney",
            ),
            (
                JohnsonCook {
                    specific_heat: 0.0,
                    ..JohnsonCook::CU_OFHC
                },
                "specific_heat",
            ),
            (
                JohnsonCook {
                    n: f64::INFINITY,
                    ..JohnsonCook::CU_OFHC
                },
                "n",
            ),
        ];
        for (m, key) in cases {
            match m.validated() {
                Err(SolidModelError::InvalidParameter { model, key: k, .. }) => {
                    assert_eq!((model, k), ("johnson_cook", key));
                }
                other => panic!("{key}: {other:?}"),
            }
        }
        for (_, m) in JohnsonCook::PRESETS {
            assert_eq!(m.validated(), Ok(m));
        }
    }
}
