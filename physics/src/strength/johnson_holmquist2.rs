//! Johnson–Holmquist 2 (JH-2) model for brittle ceramics: pressure-dependent intact and
//! fractured strength and damage by plastic strain; its polynomial EOS is [`crate::eos::Jh2Eos`].
//!
//! G. R. Johnson & T. J. Holmquist, *An improved computational constitutive model for brittle
//! materials*, in *High-Pressure Science and Technology — 1993*, AIP Conf. Proc. 309 (1994)
//! 981–984. All stresses are normalised by the Hugoniot elastic limit (HEL) state:
//! `σ* = σ/σ_HEL`, `P* = P/P_HEL`, `T* = T/P_HEL`, with `σ_HEL = (3/2)(HEL − P_HEL)` the von
//! Mises stress at the HEL (uniaxial strain: `HEL = P_HEL + (2/3) σ_HEL`).
//!
//! ```text
//! intact     σ*_i = A (P* + T*)ᴺ (1 + C ln ε̇*)           (0 for P* + T* ≤ 0)
//! fractured  σ*_f = B (P*)ᴹ (1 + C ln ε̇*) ≤ SFMAX         (0 for P* ≤ 0)
//! strength   σ*   = σ*_i − D (σ*_i − σ*_f),   Y = σ* σ_HEL
//! damage     D = Σ Δε_p / ε_p^f,   ε_p^f = D1 (P* + T*)^D2   (D ≤ 1)
//! EOS        P = K1 μ + K2 μ² + K3 μ³ (μ = ρ/ρ0 − 1 > 0),   P = K1 μ (tension)
//! tension    P ≥ −T (1 − D)
//! ```
//!
//! `ε̇* = ε̇/ε̇0` is clamped to ≥ 1 as in [`super::JohnsonCook`]; ε̇ is the equivalent total strain
//! rate of the step. Where `P* + T* ≤ 0` the fracture strain is zero and any plastic strain
//! fails the material at once (D = 1).
//!
//! **Left out**: the bulking pressure ΔP (the energy released by the strength loss turned into
//! pressure, fraction β); `β` is therefore not a parameter here. Also no SIMAX cap on the intact
//! strength (an LS-DYNA addition) and no EFMIN floor on the fracture strain.
//!
//! State: `s`, `eps_p`, `damage`. Output: `s`, `eps_p`, `damage`. The pair loop / update must
//! clamp the pressure to [`Strength::min_pressure`] `= −T(1 − D)`.
//!
//! Preset `b4c` (boron carbide; Johnson & Holmquist, J. Appl. Phys. 85 (1999) 8060, as
//! quoted by a secondary source, not checked against the paper's table: **verify**): ρ0 = 2510 kg/m³, A = 0.927, N = 0.67,
//! B = 0.7, M = 0.85, C = 0.005, D1 = 0.001, D2 = 0.5, T = 0.26 GPa, HEL = 19 GPa,
//! P_HEL = 8.71 GPa, G = 197 GPa, K1 = 233 GPa, K2 = −593 GPa, K3 = 2800 GPa (G, K2, K3, β:
//! verify). These are mutually consistent: the uniaxial-strain elastic state with
//! `P(μ) + (4/3) G μ/(1+μ) = HEL` has `P = 8.707 GPa`, P_HEL to 0.04 % (test `b4c_hel_is_consistent`).
//! The fit does not pass exactly through the HEL point: σ*_i(P* = 1) = 0.946.

use nalgebra::Matrix3;

use super::{SolidModelError, SolidState, Strength, StrengthStep, check, hypoelastic_update, rate_factor};

/// JH-2 strength and damage (the EOS is [`crate::eos::Jh2Eos`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JohnsonHolmquist2 {
    /// Intact strength coefficient A > 0.
    pub a: f64,
    /// Intact strength exponent N > 0.
    pub n: f64,
    /// Fractured strength coefficient B ≥ 0.
    pub b: f64,
    /// Fractured strength exponent M > 0.
    pub m: f64,
    /// Strain-rate coefficient C ≥ 0.
    pub c: f64,
    /// Cap on the normalised fractured strength σ*_f (`None`: no cap).
    pub sfmax: Option<f64>,
    /// Damage coefficient D1 > 0.
    pub d1: f64,
    /// Damage exponent D2 ≥ 0.
    pub d2: f64,
    /// Maximum hydrostatic tension T ≥ 0 (Pa).
    pub tensile_strength: f64,
    /// Hugoniot elastic limit (longitudinal stress, Pa).
    pub hel: f64,
    /// Pressure at the HEL, 0 < P_HEL < HEL (Pa).
    pub p_hel: f64,
    /// Shear modulus G > 0 (Pa).
    pub shear_modulus: f64,
    /// Reference strain rate ε̇0 > 0 (1/s).
    pub ref_strain_rate: f64,
}

impl JohnsonHolmquist2 {
    /// Model name used in error messages and scene files.
    pub const NAME: &'static str = "johnson_holmquist2";

    /// Boron carbide (see the module docs: to verify against the paper's table).
    pub const B4C: JohnsonHolmquist2 = JohnsonHolmquist2 {
        a: 0.927,
        n: 0.67,
        b: 0.7,
        m: 0.85,
        c: 0.005,
        sfmax: None,
        d1: 0.001,
        d2: 0.5,
        tensile_strength: 0.26e9,
        hel: 19.0e9,
        p_hel: 8.71e9,
        shear_modulus: 197.0e9,
        ref_strain_rate: 1.0,
    };

    /// Named presets, as spelled in scene files.
    pub const PRESETS: [(&'static str, JohnsonHolmquist2); 1] = [("b4c", Self::B4C)];

    /// The model if every parameter is in range, else an error naming the key and why.
    pub fn validated(self) -> Result<Self, SolidModelError> {
        let name = Self::NAME;
        check(
            name,
            "a",
            self.a,
            self.a > 0.0,
            "must be > 0 (intact strength; zero strength is a fluid: declare no strength model)",
        )?;
        check(name, "n", self.n, self.n > 0.0, "must be > 0")?;
        check(name, "b", self.b, self.b >= 0.0, "must be >= 0")?;
        check(name, "m", self.m, self.m > 0.0, "must be > 0")?;
        check(name, "c", self.c, self.c >= 0.0, "must be >= 0")?;
        if let Some(sfmax) = self.sfmax {
            check(name, "sfmax", sfmax, sfmax > 0.0, "must be > 0 when given")?;
        }
        check(
            name,
            "d1",
            self.d1,
            self.d1 > 0.0,
            "must be > 0 (fracture strain scale)",
        )?;
        check(name, "d2", self.d2, self.d2 >= 0.0, "must be >= 0")?;
        check(
            name,
            "tensile_strength",
            self.tensile_strength,
            self.tensile_strength >= 0.0,
            "must be >= 0 (maximum hydrostatic tension, Pa)",
        )?;
        check(name, "p_hel", self.p_hel, self.p_hel > 0.0, "must be > 0 (Pa)")?;
        check(
            name,
            "hel",
            self.hel,
            self.hel > self.p_hel,
            &format!(
                "must be > p_hel = {} (sigma_HEL = 1.5 (hel - p_hel) must be > 0)",
                self.p_hel
            ),
        )?;
        check(
            name,
            "shear_modulus",
            self.shear_modulus,
            self.shear_modulus > 0.0,
            "must be > 0 (a negative or zero shear modulus is unphysical)",
        )?;
        check(
            name,
            "ref_strain_rate",
            self.ref_strain_rate,
            self.ref_strain_rate > 0.0,
            "must be > 0 (1/s)",
        )?;
        Ok(self)
    }

    /// Von Mises stress at the HEL, σ_HEL = (3/2)(HEL − P_HEL) (Pa).
    #[inline]
    pub fn sigma_hel(&self) -> f64 {
        1.5 * (self.hel - self.p_hel)
    }

    /// Normalised intact strength σ*_i at normalised pressure `p_star` and strain rate `rate`.
    #[inline]
    pub fn intact_strength(&self, p_star: f64, rate: f64) -> f64 {
        let x = p_star + self.tensile_strength / self.p_hel;
        if x <= 0.0 {
            return 0.0;
        }
        self.a * x.powf(self.n) * rate_factor(self.c, rate, self.ref_strain_rate)
    }

    /// Normalised fractured strength σ*_f (capped by SFMAX).
    #[inline]
    pub fn fractured_strength(&self, p_star: f64, rate: f64) -> f64 {
        if p_star <= 0.0 {
            return 0.0;
        }
        let f = self.b * p_star.powf(self.m) * rate_factor(self.c, rate, self.ref_strain_rate);
        self.sfmax.map_or(f, |cap| f.min(cap))
    }

    /// Plastic strain to fracture ε_p^f = D1 (P* + T*)^D2 (0 in hydrostatic tension beyond T).
    #[inline]
    pub fn fracture_strain(&self, p: f64) -> f64 {
        let x = (p + self.tensile_strength) / self.p_hel;
        if x <= 0.0 { 0.0 } else { self.d1 * x.powf(self.d2) }
    }
}

impl Strength for JohnsonHolmquist2 {
    #[inline]
    fn shear_modulus(&self, _state: &SolidState) -> f64 {
        self.shear_modulus
    }

    #[inline]
    fn yield_stress(&self, p: f64, _eps_p: f64, rate: f64, _t: f64, damage: f64) -> f64 {
        let p_star = p / self.p_hel;
        let intact = self.intact_strength(p_star, rate);
        let strength = if damage > 0.0 {
            intact - damage.min(1.0) * (intact - self.fractured_strength(p_star, rate))
        } else {
            intact
        };
        strength.max(0.0) * self.sigma_hel()
    }

    #[inline]
    fn min_pressure(&self, state: &SolidState) -> f64 {
        -self.tensile_strength * (1.0 - state.damage.clamp(0.0, 1.0))
    }

    /// Damage: `D += Δε_p/ε_p^f(p)`, capped at 1.
    #[inline]
    fn accumulate_damage(&self, state: &mut SolidState, p: f64, delta_eps_p: f64) {
        if delta_eps_p > 0.0 {
            let eps_f = self.fracture_strain(p);
            state.damage = if eps_f > 0.0 {
                (state.damage + delta_eps_p / eps_f).min(1.0)
            } else {
                1.0
            };
        }
    }

    /// The shared update, then damage.
    #[inline]
    fn update(&self, state: &mut SolidState, l: &Matrix3<f64>, p: f64, rho: f64, dt: f64) -> StrengthStep {
        let step = hypoelastic_update(self, state, l, p, rho, dt);
        self.accumulate_damage(state, p, step.delta_eps_p);
        step
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Matrix;
    use crate::eos::{Eos, Jh2Eos};
    use crate::strength::{cauchy_stress, embed_velocity_gradient};

    #[test]
    fn b4c_hel_is_consistent() {
        // Uniaxial-strain elastic state at the HEL: HEL = P(μ) + (4/3) G ε with ε = μ/(1+μ)
        // (engineering strain 1 − ρ0/ρ). Solve for μ by bisection, then P(μ) must be P_HEL and
        // 2Gε must be σ_HEL. Tolerance 1 %: the published values are rounded to 2–3 digits.
        let m = JohnsonHolmquist2::B4C;
        let eos = Jh2Eos::B4C;
        let g = m.shear_modulus;
        let f = |mu: f64| eos.pressure(mu) + 4.0 / 3.0 * g * mu / (1.0 + mu) - m.hel;
        let (mut lo, mut hi) = (0.0, 0.2);
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if f(mid) > 0.0 { hi = mid } else { lo = mid }
        }
        let mu = 0.5 * (lo + hi);
        let p = eos.pressure(mu);
        assert!((p - m.p_hel).abs() <= 0.01 * m.p_hel, "P(mu_HEL) = {p}");
        let sigma_eq = 2.0 * g * mu / (1.0 + mu);
        assert!((sigma_eq - m.sigma_hel()).abs() <= 0.01 * m.sigma_hel(), "{sigma_eq}");
    }

    #[test]
    fn strength_at_hel_point() {
        // Consistent normalisation: A chosen so that σ*_i(P* = 1) = 1 gives Y(P_HEL) = σ_HEL to
        // rounding (1e-12 relative).
        let t_star = JohnsonHolmquist2::B4C.tensile_strength / JohnsonHolmquist2::B4C.p_hel;
        let consistent = JohnsonHolmquist2 {
            a: (1.0 + t_star).powf(-JohnsonHolmquist2::B4C.n),
            ..JohnsonHolmquist2::B4C
        };
        let y = consistent.yield_stress(consistent.p_hel, 0.0, 1.0, 0.0, 0.0);
        assert!((y - consistent.sigma_hel()).abs() <= 1e-12 * y);
        // The published B4C fit: σ*_i(1) = 0.927 · (1 + 0.26/8.71)^0.67 = 0.9455, within 6 % of
        // 1 (the fit is not forced through the HEL point); exact value to 1e-12.
        let b4c = JohnsonHolmquist2::B4C;
        let s = b4c.yield_stress(b4c.p_hel, 0.0, 1.0, 0.0, 0.0) / b4c.sigma_hel();
        assert!((s - 0.927 * (1.0 + 0.26 / 8.71f64).powf(0.67)).abs() <= 1e-12);
        assert!((s - 1.0).abs() <= 0.06, "sigma*_i(P* = 1) = {s}");
    }

    #[test]
    fn damage_interpolates_between_intact_and_fractured() {
        let m = JohnsonHolmquist2 {
            sfmax: Some(0.2),
            ..JohnsonHolmquist2::B4C
        };
        let p = 2.0 * m.p_hel;
        let rate = 1.0e3;
        let i = m.intact_strength(2.0, rate);
        let f = m.fractured_strength(2.0, rate);
        // cap active: B 2^M (1 + C ln 1e3) = 1.27 > 0.2
        assert_eq!(f, 0.2);
        for d in [0.0, 0.3, 1.0] {
            let y = m.yield_stress(p, 0.0, rate, 0.0, d) / m.sigma_hel();
            assert!((y - (i - d * (i - f))).abs() <= 1e-14);
        }
        // tension: intact strength vanishes at P = −T, fractured at P = 0
        assert_eq!(m.yield_stress(-m.tensile_strength, 0.0, 1.0, 0.0, 0.0), 0.0);
        assert_eq!(m.yield_stress(-1.0, 0.0, 1.0, 0.0, 1.0), 0.0);
        // the tensile limit degrades with damage
        let mut st = SolidState::default();
        assert_eq!(m.min_pressure(&st), -0.26e9);
        st.damage = 0.5;
        assert_eq!(m.min_pressure(&st), -0.13e9);
    }

    #[test]
    fn damage_reaches_one_at_the_fracture_strain() {
        // Constant pressure: D = Σ Δε_p / ε_f reaches 1 when Σ Δε_p = ε_f = D1 (P* + T*)^D2.
        // Drive with pure shear at fixed p and check D against Σ Δε_p / ε_f (1e-12 relative),
        // then D = 1 once Σ Δε_p ≥ ε_f.
        let m = JohnsonHolmquist2::B4C;
        let p = 4.0e9;
        let eps_f = m.fracture_strain(p);
        assert!((eps_f - 0.001 * ((4.0e9 + 0.26e9) / 8.71e9f64).powf(0.5)).abs() <= 1e-18);
        let mut state = m.initial_state();
        let gamma_dot = 1.0e5;
        let l = Matrix3::new(0.0, gamma_dot, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let dt = 1.0e-9;
        let mut reached = false;
        for _ in 0..20000 {
            let step = m.update(&mut state, &l, p, 2510.0, dt);
            let _ = step;
            if state.eps_p < eps_f * (1.0 - 1e-9) {
                assert!((state.damage - state.eps_p / eps_f).abs() <= 1e-9 * state.damage.max(1e-300));
                assert!(state.damage < 1.0);
            } else {
                reached = true;
                assert_eq!(state.damage, 1.0);
            }
        }
        assert!(reached, "eps_p = {} never reached eps_f = {eps_f}", state.eps_p);
        // fully damaged: the strength is the fractured one
        let y = m.yield_stress(p, state.eps_p, 1.0, 0.0, state.damage);
        assert!((y / m.sigma_hel() - m.fractured_strength(p / m.p_hel, 1.0)).abs() <= 1e-14);
    }

    #[test]
    fn uniaxial_strain_yields_near_the_hel() {
        // 1D uniaxial compression with the JH-2 EOS and strength: the first plastic step's axial
        // stress is the model's own HEL. Because σ*_i(P* = 1) = 0.946 (not 1) and the
        // hypoelastic strain is logarithmic, it lies below the 19 GPa input; 5 % tolerance.
        let m = JohnsonHolmquist2::B4C;
        let eos = Jh2Eos::B4C;
        let rate = -1.0e5;
        let dt = 2.0e-10; // strain step 2e-5, HEL strain ~ 0.039: ~2000 steps
        let l = embed_velocity_gradient(&Matrix::<1>::new(rate));
        let mut state = m.initial_state();
        let mut rho = eos.rho0;
        let mut first = None;
        for _ in 0..4000 {
            rho *= (-rate * dt).exp();
            let p = eos.state(rho, 0.0).unwrap().p;
            let step = m.update(&mut state, &l, p, rho, dt);
            if step.delta_eps_p > 0.0 {
                first = Some(-cauchy_stress::<1>(p, &state.s)[(0, 0)]);
                break;
            }
        }
        let hel = first.expect("must yield");
        assert!((hel - m.hel).abs() <= 0.05 * m.hel, "HEL = {hel}");
    }

    #[test]
    fn validation_names_the_key() {
        let cases: [(JohnsonHolmquist2, &str); 5] = [
            (
                JohnsonHolmquist2 {
                    a: 0.0,
                    ..JohnsonHolmquist2::B4C
                },
                "a",
            ),
            (
                JohnsonHolmquist2 {
                    shear_modulus: -1.0,
                    ..JohnsonHolmquist2::B4C
                },
                "shear_modulus",
            ),
            (
                JohnsonHolmquist2 {
                    hel: 8.0e9,
                    ..JohnsonHolmquist2::B4C
                },
                "hel",
            ),
            (
                JohnsonHolmquist2 {
                    d1: 0.0,
                    ..JohnsonHolmquist2::B4C
                },
                "d1",
            ),
            (
                JohnsonHolmquist2 {
                    sfmax: Some(-1.0),
                    ..JohnsonHolmquist2::B4C
                },
                "sfmax",
            ),
        ];
        for (m, key) in cases {
            match m.validated() {
                Err(SolidModelError::InvalidParameter { model, key: k, .. }) => {
                    assert_eq!((model, k), ("johnson_holmquist2", key));
                }
                other => panic!("{key}: {other:?}"),
            }
        }
        assert_eq!(JohnsonHolmquist2::B4C.validated(), Ok(JohnsonHolmquist2::B4C));
    }
}
