//! Damage and fracture of solids: when a particle (or a pair bond) stops carrying tension.
//!
//! Two kinds of rule:
//!
//! * **per particle** ([`Damage`]): the model reads the particle's pressure and what the
//!   strength update did ([`StrengthStep`]) and advances [`SolidState::damage`]; at failure it
//!   calls [`SolidState::fail`] (`failed = true`, `damage = 1`, `s = 0`). Models:
//!   [`JohnsonCookDamage`] (fracture strain from triaxiality, rate and temperature) and
//!   [`SpallCutoff`] (tensile-pressure cutoff).
//! * **per pair** ([`PairDensity`]): the original code's MD-derived rule; a pair whose mean
//!   density drops below a fraction of the reference density no longer pulls.
//!
//! # What the pair loop must do with a failed particle
//!
//! A failed particle carries **no tension and no shear**:
//! * its deviatoric stress is zero (the strength update keeps `s = 0`);
//! * its own pressure enters the pair Riemann problem as `max(p, 0)` ([`effective_pressure`]);
//! * for every pair with a failed member (or a broken pair bond), the contact pressure is
//!   clamped at 0 from below, `p* ← max(p*, 0)` ([`no_tension`]): compression (re-contact)
//!   is still transmitted, tension is not.
//!
//! The halo therefore has to carry each particle's `failed` flag (and `s`) next to its state.
//!
//! A scene names its damage law in a [`DamageSpec`] (`kind = "johnson_cook" | "spall" |
//! "pair_density"`); [`DamageSpec::resolve`] validates it into a [`DamageModel`]. Scenes
//! without fracture use [`NoDamage`] (zero-sized, `Damage::HAS_DAMAGE == false`).

mod johnson_cook;
mod pair_density;
mod spall;

pub use johnson_cook::JohnsonCookDamage;
pub use pair_density::{PairDensity, pair_broken, pair_contact_stress, pair_density};
pub use spall::SpallCutoff;

use serde::{Deserialize, Serialize};

use crate::strength::{ROOM_TEMPERATURE, SolidModelError, SolidState, StrengthStep, find_preset, pick};

/// A per-particle damage law.
pub trait Damage {
    /// `false` only for [`NoDamage`]: lets generic code skip damage at compile time.
    const HAS_DAMAGE: bool = true;

    /// Advance the damage of `state` after a strength update `step` at pressure `p` (Pa).
    /// Returns `true` if the particle failed in this call (it was not failed before).
    fn update(&self, state: &mut SolidState, p: f64, step: &StrengthStep) -> bool;

    /// The pair-bond rule of this model, if it has one ([`PairDensity`]).
    fn pair_rule(&self) -> Option<PairDensity> {
        None
    }
}

/// No damage: a zero-sized no-op.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NoDamage;

impl Damage for NoDamage {
    const HAS_DAMAGE: bool = false;

    #[inline]
    fn update(&self, _state: &mut SolidState, _p: f64, _step: &StrengthStep) -> bool {
        false
    }
}

/// The pressure a particle presents to its pairs: `max(p, 0)` if it has failed, else `p`.
#[inline]
pub fn effective_pressure(p: f64, failed: bool) -> f64 {
    if failed { p.max(0.0) } else { p }
}

/// Contact pressure of a pair that cannot pull (`cut`: a failed member or a broken bond):
/// `max(p*, 0)`; unchanged otherwise. Pressure sign convention (compression positive).
#[inline]
pub fn no_tension(p_star: f64, cut: bool) -> f64 {
    if cut { p_star.max(0.0) } else { p_star }
}

/// A resolved, validated damage law.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DamageModel {
    /// See [`JohnsonCookDamage`].
    JohnsonCook(JohnsonCookDamage),
    /// See [`SpallCutoff`].
    Spall(SpallCutoff),
    /// See [`PairDensity`] (no per-particle damage; the rule acts on pairs).
    PairDensity(PairDensity),
}

impl Damage for DamageModel {
    #[inline]
    fn update(&self, state: &mut SolidState, p: f64, step: &StrengthStep) -> bool {
        match self {
            DamageModel::JohnsonCook(m) => m.update(state, p, step),
            DamageModel::Spall(m) => m.update(state, p, step),
            DamageModel::PairDensity(m) => m.update(state, p, step),
        }
    }

    fn pair_rule(&self) -> Option<PairDensity> {
        match self {
            DamageModel::PairDensity(m) => Some(*m),
            DamageModel::JohnsonCook(_) | DamageModel::Spall(_) => None,
        }
    }
}

/// The damage law as a scene file spells it. Explicit values override a `preset`'s.
///
/// ```toml
/// damage = { kind = "spall", preset = "cu_ofhc" }
/// damage = { kind = "pair_density", fraction = 0.8 }   # rho_ref from the EOS's rho0
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DamageSpec {
    /// Johnson–Cook fracture ([`JohnsonCookDamage`]).
    JohnsonCook {
        /// Preset name (`steel_4340`, `cu_ofhc`).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        preset: Option<String>,
        /// D1 (fracture strain constant).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        d1: Option<f64>,
        /// D2 (triaxiality amplitude).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        d2: Option<f64>,
        /// D3 (triaxiality exponent, usually < 0).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        d3: Option<f64>,
        /// D4 (strain-rate coefficient).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        d4: Option<f64>,
        /// D5 (temperature coefficient).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        d5: Option<f64>,
        /// Melting temperature (K), > `t_room`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        t_melt: Option<f64>,
        /// Room temperature (K); default 294 K.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        t_room: Option<f64>,
        /// Reference strain rate ε̇0 > 0 (1/s); default 1.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        ref_strain_rate: Option<f64>,
    },
    /// Tensile-pressure cutoff ([`SpallCutoff`]).
    Spall {
        /// Preset name (`cu_ofhc`, `al_5083_h116`).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        preset: Option<String>,
        /// Spall strength σ_sp > 0 (Pa): failure when p < −σ_sp.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        spall_strength: Option<f64>,
    },
    /// Pair-density bond breaking ([`PairDensity`]).
    PairDensity {
        /// Critical fraction f_c ∈ (0, 1] of the reference density.
        fraction: f64,
        /// Reference density (kg/m³); default: the EOS's ρ0, passed to `resolve`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        rho_ref: Option<f64>,
    },
}

impl DamageSpec {
    /// Validate and build the model. `reference_density` (the EOS's ρ0) is the default
    /// `rho_ref` of the pair-density rule.
    pub fn resolve(&self, reference_density: Option<f64>) -> Result<DamageModel, SolidModelError> {
        match self {
            DamageSpec::JohnsonCook {
                preset,
                d1,
                d2,
                d3,
                d4,
                d5,
                t_melt,
                t_room,
                ref_strain_rate,
            } => {
                let n = JohnsonCookDamage::NAME;
                let base = find_preset(n, &JohnsonCookDamage::PRESETS, preset.as_deref())?;
                JohnsonCookDamage {
                    d1: pick(n, "d1", *d1, base.map(|b| b.d1))?,
                    d2: pick(n, "d2", *d2, base.map(|b| b.d2))?,
                    d3: pick(n, "d3", *d3, base.map(|b| b.d3))?,
                    d4: pick(n, "d4", *d4, base.map(|b| b.d4))?,
                    d5: pick(n, "d5", *d5, base.map(|b| b.d5))?,
                    t_melt: pick(n, "t_melt", *t_melt, base.map(|b| b.t_melt))?,
                    t_room: t_room.or(base.map(|b| b.t_room)).unwrap_or(ROOM_TEMPERATURE),
                    ref_strain_rate: ref_strain_rate.or(base.map(|b| b.ref_strain_rate)).unwrap_or(1.0),
                }
                .validated()
                .map(DamageModel::JohnsonCook)
            }
            DamageSpec::Spall { preset, spall_strength } => {
                let n = SpallCutoff::NAME;
                let base = find_preset(n, &SpallCutoff::PRESETS, preset.as_deref())?;
                let s = pick(n, "spall_strength", *spall_strength, base.map(|b| b.spall_strength))?;
                SpallCutoff::new(s).map(DamageModel::Spall)
            }
            DamageSpec::PairDensity { fraction, rho_ref } => {
                let rho_ref = rho_ref.or(reference_density).ok_or(SolidModelError::MissingParameter {
                    model: PairDensity::NAME,
                    key: "rho_ref",
                })?;
                PairDensity::new(*fraction, rho_ref).map(DamageModel::PairDensity)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_de::{V, parse};

    #[test]
    fn failed_particles_do_not_pull() {
        assert_eq!(effective_pressure(-1e9, true), 0.0);
        assert_eq!(effective_pressure(2e9, true), 2e9);
        assert_eq!(effective_pressure(-1e9, false), -1e9);
        assert_eq!(no_tension(-5.0, true), 0.0);
        assert_eq!(no_tension(5.0, true), 5.0);
        assert_eq!(no_tension(-5.0, false), -5.0);
    }

    #[test]
    fn no_damage_is_a_no_op() {
        const { assert!(!NoDamage::HAS_DAMAGE) };
        let mut s = SolidState::default();
        assert!(!NoDamage.update(&mut s, -1e12, &StrengthStep::default()));
        assert_eq!(s, SolidState::default());
    }

    #[test]
    fn spec_parses_and_resolves() {
        let spall: DamageSpec = parse(&[("kind", V::S("spall")), ("preset", V::S("cu_ofhc"))]).unwrap();
        assert_eq!(spall.resolve(None), Ok(DamageModel::Spall(SpallCutoff::CU_OFHC)));
        let jc: DamageSpec = parse(&[
            ("kind", V::S("johnson_cook")),
            ("preset", V::S("steel_4340")),
            ("d1", V::F(0.1)),
        ])
        .unwrap();
        match jc.resolve(None).unwrap() {
            DamageModel::JohnsonCook(m) => {
                assert_eq!(m.d1, 0.1);
                assert_eq!(m.d2, JohnsonCookDamage::STEEL_4340.d2);
            }
            other => panic!("{other:?}"),
        }
        let pd: DamageSpec = parse(&[("kind", V::S("pair_density")), ("fraction", V::F(0.8))]).unwrap();
        assert_eq!(
            pd.resolve(None),
            Err(SolidModelError::MissingParameter {
                model: "pair_density",
                key: "rho_ref"
            })
        );
        let model = pd.resolve(Some(2700.0)).unwrap();
        assert_eq!(model.pair_rule(), Some(PairDensity::new(0.8, 2700.0).unwrap()));
        assert!(parse::<DamageSpec>(&[("kind", V::S("spall")), ("sigma", V::F(1.0))]).is_err());
    }
}
