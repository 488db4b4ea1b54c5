//! Spall by a tensile-pressure cutoff: a particle fails when its pressure falls below
//! `−σ_sp`.
//!
//! The simplest spall model (an instantaneous cutoff, as in the 1D code pyko and in the early
//! hydrocodes; see Antoun, Seaman, Curran, Kanel, Razorenov & Utkin, *Spall Fracture*,
//! Springer (2003), ch. 7): `p < −σ_sp` ⇒ failed. A failed particle carries no tension and no
//! shear: its deviatoric stress is zeroed and held at zero, and every pair it belongs to clamps
//! its contact pressure at 0 from below (see [`super`] for what the pair loop must do). It can
//! still be recompressed (p ≥ 0 is transmitted). Failure is permanent (no healing).
//!
//! σ_sp is the dynamic spall strength (from the free-surface pull-back, σ_sp ≈ ½ ρ0 c0 Δu_fs);
//! a static tensile strength is far too low.
//!
//! State: `failed`. Output: `failed` (and `damage` = 1 once failed).
//!
//! Presets:
//! * `cu_ofhc`: σ_sp = 1.35 GPa (the value the pyko hydrocode uses for copper).
//! * `al_5083_h116`: σ_sp = 0.81 GPa, the through-thickness average of Whelchel, Kennedy,
//!   Dwivedi, Sanders & Thadhani, J. Appl. Phys. 113 (2013) 233504 (symmetric plate impact,
//!   1.5–6.2 GPa; 0.95–1.06 GPa for thinner samples and other directions).

use super::Damage;
use crate::strength::{SolidModelError, SolidState, StrengthStep, check};

/// Tensile-pressure cutoff.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpallCutoff {
    /// Spall strength σ_sp > 0 (Pa): failure when p < −σ_sp.
    pub spall_strength: f64,
}

impl SpallCutoff {
    /// Model name used in error messages and scene files.
    pub const NAME: &'static str = "spall";

    /// OFHC copper, σ_sp = 1.35 GPa (pyko).
    pub const CU_OFHC: SpallCutoff = SpallCutoff { spall_strength: 1.35e9 };
    /// Aluminium 5083-H116, σ_sp = 0.81 GPa (Whelchel et al. 2013).
    pub const AL_5083_H116: SpallCutoff = SpallCutoff { spall_strength: 0.81e9 };

    /// Named presets, as spelled in scene files.
    pub const PRESETS: [(&'static str, SpallCutoff); 2] =
        [("cu_ofhc", Self::CU_OFHC), ("al_5083_h116", Self::AL_5083_H116)];

    /// A validated cutoff: σ_sp finite and > 0.
    pub fn new(spall_strength: f64) -> Result<Self, SolidModelError> {
        check(
            Self::NAME,
            "spall_strength",
            spall_strength,
            spall_strength > 0.0,
            "must be > 0 (Pa; failure when p < -spall_strength)",
        )?;
        Ok(Self { spall_strength })
    }

    /// Whether pressure `p` breaks the material: `p < −σ_sp`.
    #[inline]
    pub fn breaks(&self, p: f64) -> bool {
        p < -self.spall_strength
    }
}

impl Damage for SpallCutoff {
    #[inline]
    fn update(&self, state: &mut SolidState, p: f64, _step: &StrengthStep) -> bool {
        if !state.failed && self.breaks(p) {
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
    fn triggers_below_minus_sigma_sp_only() {
        let m = SpallCutoff::CU_OFHC;
        let step = StrengthStep::default();
        // at −σ_sp exactly, and just above, and in compression: intact
        for p in [-1.35e9, -1.35e9 * (1.0 - 1e-12), -1.0e9, 0.0, 5.0e9] {
            let mut s = SolidState::default();
            assert!(!m.update(&mut s, p, &step), "p = {p}");
            assert!(!s.failed);
        }
        // just below: failed, no shear, damage 1
        let mut s = SolidState::default();
        s.s[(0, 1)] = 1e8;
        s.s[(1, 0)] = 1e8;
        assert!(m.update(&mut s, -1.35e9 * (1.0 + 1e-12), &step));
        assert!(s.failed);
        assert_eq!(s.damage, 1.0);
        assert_eq!(s.s, nalgebra::Matrix3::zeros());
        // reported once
        assert!(!m.update(&mut s, -2e9, &step));
        assert!(s.failed);
    }

    #[test]
    fn validation_names_the_key() {
        for v in [0.0, -1e9, f64::NAN] {
            assert!(matches!(
                SpallCutoff::new(v),
                Err(SolidModelError::InvalidParameter {
                    model: "spall",
                    key: "spall_strength",
                    ..
                })
            ));
        }
    }
}
