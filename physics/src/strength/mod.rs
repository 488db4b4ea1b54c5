//! Strength of solids: the deviatoric stress, evolved hypoelastically with the Jaumann rate and
//! returned radially to a von Mises yield surface whose radius each model supplies.
//!
//! # Kinematics and the dimension
//!
//! The scheme runs in `D ∈ {1, 2, 3}` dimensions with a D×D velocity gradient
//! `L_ij = ∂v_i/∂x_j` (row = velocity component, column = derivative direction). The deviatoric
//! stress is nevertheless carried as a full 3×3 symmetric, traceless tensor `S`, because the
//! out-of-plane components enter J2 even when nothing moves out of plane:
//!
//! * `D = 1` is **uniaxial strain**: `L = diag(∂v_x/∂x, 0, 0)`; `S_yy = S_zz = −S_xx/2 ≠ 0`.
//! * `D = 2` is **plane strain**: the z row and column of `L` are zero; `S_zz = −(S_xx + S_yy)`.
//!   (Axisymmetry would put the hoop rate `v_r/r` into `L_zz`; not done here.)
//! * `D = 3`: `L` as it is.
//!
//! [`embed_velocity_gradient`] does the embedding (zeros elsewhere) and [`in_plane_block`] takes
//! the D×D block of `S` back for the pair forces.
//!
//! # The update (Wilkins' scheme with an objective rate)
//!
//! With `ε̇ = (L + Lᵀ)/2`, `Ω = (L − Lᵀ)/2`, the Jaumann rate of the deviatoric stress is
//!
//! ```text
//! dS/dt = 2G (ε̇ − tr(ε̇)/3 I) + Ω S − S Ω
//! ```
//!
//! Sign check: Libersky & Petschek (1991, *Advances in the Free-Lagrange Method*, LNP 395, 248)
//! and Gray, Monaghan & Swift (CMAME 190 (2001) 6641, eq. 2.5) write, in index notation,
//! `dS^{αβ}/dt = 2G(ε̇^{αβ} − δ^{αβ} ε̇^{γγ}/3) + S^{αγ} Ω^{βγ} + Ω^{αγ} S^{γβ}` with
//! `Ω^{αβ} = (∂v^α/∂x^β − ∂v^β/∂x^α)/2`; since `S^{αγ}Ω^{βγ} = (S Ωᵀ)^{αβ} = −(S Ω)^{αβ}`,
//! that is `Ω S − S Ω` above. It is the rate that makes a rigidly rotating `S = R S0 Rᵀ` (with
//! `dR/dt = Ω R`) stationary: `d(R S0 Rᵀ)/dt = Ω S − S Ω` (test `rigid_rotation_rotates_s`).
//!
//! The spin part is integrated with the Hughes–Winget rotation (Hughes & Winget, IJNME 15
//! (1980) 1862): `S ← Q S Qᵀ`, `Q = (I − ΔtΩ/2)⁻¹(I + ΔtΩ/2)`, an exactly orthogonal,
//! second-order approximation of `exp(ΔtΩ)`, so a rigid rotation leaves `|S|` unchanged to
//! rounding. Then the elastic increment `2G Δt dev(ε̇)` is added (the trial stress), and the
//! trial is returned radially to the yield surface `σ_eq = √(3/2 S:S) ≤ Y`:
//!
//! ```text
//! S ← S · Y/σ_eq,   Δε_p = (σ_eq − Y)/(3G)   (only when σ_eq > Y)
//! ```
//!
//! (Wilkins, *Calculation of elastic-plastic flow*, Methods Comput. Phys. 3 (1964) 211). The
//! yield stress is evaluated explicitly at the start-of-step state (ε_p, T, D of the previous
//! step), so the returned stress lies exactly on that surface; hardening during the step is
//! picked up on the next one.
//!
//! # Plastic work, temperature and the internal energy
//!
//! The plastic work per unit mass of the step is `W_p = Y Δε_p / ρ` (= `S : Δε^p / ρ` with the
//! flow direction `Δε^p = (3/2) Δε_p S/Y`). Models with thermal softening raise the particle's
//! temperature by `ΔT = β W_p / c_v` (β the Taylor–Quinney fraction, c_v the specific heat),
//! stored in [`SolidState::temperature`]. That temperature is bookkeeping for the strength
//! model only. **The internal energy must receive the deviatoric work exactly once**: if the
//! pair loop's energy equation uses the full contact stress (pressure *and* deviatoric part)
//! times the contact velocity, `W_p` is already in `e` and must not be added again; if the
//! energy equation has only the pressure work, add [`StrengthStep::deviatoric_work`] (elastic
//! plus plastic deviatoric work, `Δt/ρ · S_mid : ε̇`) to `e` in the update phase.
//!
//! # Models
//!
//! A scene names its strength law in a [`StrengthSpec`] (`kind = "elastic_plastic" |
//! "johnson_cook" | "johnson_holmquist2"`); [`StrengthSpec::resolve`] validates it into a
//! [`StrengthModel`]. Hydrodynamic scenes use [`NoStrength`], a zero-sized no-op, so the pair
//! loop monomorphised for it compiles no strength code (`Strength::HAS_STRENGTH == false`).
//!
//! ```
//! use csph_physics::strength::{Strength, StrengthSpec, embed_velocity_gradient};
//! use csph_physics::Matrix;
//!
//! let spec = StrengthSpec::ElasticPlastic {
//!     preset: Some("al_6061_t6".into()),
//!     shear_modulus: None,
//!     poisson_ratio: None,
//!     yield_stress: None,
//! };
//! let al = spec.resolve(None)?;
//! let mut state = al.initial_state();
//! // 1D uniaxial compression at 1e5 1/s for 10 ns.
//! let l = embed_velocity_gradient(&Matrix::<1>::new(-1.0e5));
//! let step = al.update(&mut state, &l, 0.0, 2703.0, 1.0e-8);
//! assert!(step.delta_eps_p == 0.0 && state.s[(0, 0)] < 0.0);
//! # Ok::<(), csph_physics::strength::SolidModelError>(())
//! ```

mod elastic_plastic;
mod johnson_cook;
mod johnson_holmquist2;

pub use elastic_plastic::ElasticPlastic;
pub use johnson_cook::JohnsonCook;
pub use johnson_holmquist2::JohnsonHolmquist2;

use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// Room temperature used where a scene gives none (K): 294 K (≈ 70 °F).
pub const ROOM_TEMPERATURE: f64 = 294.0;

/// Per-particle state of a solid: the fields a strength and a damage model evolve.
///
/// Output fields: `s` (or its von Mises equivalent, [`equivalent_stress`]), `eps_p`,
/// `temperature`, `damage`, `failed`. The halo must carry `s` and `failed` (the pair forces
/// need the neighbour's stress and whether it can pull); `eps_p`, `temperature` and `damage`
/// are used only by the owning particle's update.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolidState {
    /// Deviatoric Cauchy stress S (Pa), full 3×3 symmetric and traceless whatever D is.
    pub s: Matrix3<f64>,
    /// Equivalent (von Mises) plastic strain ε_p ≥ 0, accumulated.
    pub eps_p: f64,
    /// Temperature T (K) as tracked by the strength model (plastic heating only).
    pub temperature: f64,
    /// Scalar damage D ∈ [0, 1] (JH-2's softening variable or Johnson–Cook damage).
    pub damage: f64,
    /// Failed (spalled or fractured): carries no tension and no shear; `s` is held at zero.
    pub failed: bool,
}

impl SolidState {
    /// Unstressed, undamaged material at temperature `temperature`.
    pub fn at_rest(temperature: f64) -> Self {
        Self {
            s: Matrix3::zeros(),
            eps_p: 0.0,
            temperature,
            damage: 0.0,
            failed: false,
        }
    }

    /// Mark the particle failed: `failed = true`, `damage = 1`, `s = 0`.
    #[inline]
    pub fn fail(&mut self) {
        self.failed = true;
        self.damage = 1.0;
        self.s = Matrix3::zeros();
    }
}

impl Default for SolidState {
    fn default() -> Self {
        Self::at_rest(ROOM_TEMPERATURE)
    }
}

/// What one strength update did (all per particle, for this step).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StrengthStep {
    /// Plastic strain increment Δε_p = (σ_eq,trial − Y)/(3G) ≥ 0.
    pub delta_eps_p: f64,
    /// Equivalent total strain rate `√(2/3 ė:ė)` (ė the deviatoric strain rate) used for the
    /// rate dependence (1/s).
    pub strain_rate: f64,
    /// The yield stress Y the step returned to (Pa).
    pub yield_stress: f64,
    /// Von Mises equivalent stress of the returned S (Pa).
    pub sigma_eq: f64,
    /// Plastic work per unit mass `W_p = Y Δε_p / ρ` (J/kg).
    pub plastic_work: f64,
    /// Total deviatoric work per unit mass `Δt/ρ · ½(S_n + S_{n+1}) : ε̇` (J/kg), elastic plus
    /// plastic; to be added to `e` only by an energy equation that has pressure work alone.
    pub deviatoric_work: f64,
    /// Temperature rise `β W_p / c_v` already applied to [`SolidState::temperature`] (K).
    pub delta_temperature: f64,
}

/// Plastic heating of a model: the Taylor–Quinney fraction β and the specific heat c_v.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlasticHeating {
    /// Fraction β ∈ [0, 1] of plastic work converted to heat.
    pub taylor_quinney: f64,
    /// Specific heat c_v > 0 (J/(kg K)).
    pub specific_heat: f64,
}

impl PlasticHeating {
    /// Temperature rise ΔT = β W_p / c_v for the plastic work per unit mass `plastic_work`.
    #[inline]
    pub fn temperature_rise(&self, plastic_work: f64) -> f64 {
        self.taylor_quinney * plastic_work / self.specific_heat
    }
}

/// A strength law: shear modulus and yield stress, and the per-particle stress update.
///
/// Monomorphised in the pair loop (`fn f<S: Strength>`); [`StrengthModel`] dispatches by match.
pub trait Strength {
    /// `false` only for [`NoStrength`]: lets generic code skip deviatoric terms at compile time.
    const HAS_STRENGTH: bool = true;

    /// Shear modulus G (Pa) in the given state.
    fn shear_modulus(&self, state: &SolidState) -> f64;

    /// Yield stress Y (Pa) at pressure `p` (Pa), plastic strain `eps_p`, equivalent strain rate
    /// `strain_rate` (1/s), temperature (K) and damage D.
    fn yield_stress(&self, p: f64, eps_p: f64, strain_rate: f64, temperature: f64, damage: f64) -> f64;

    /// Plastic heating (β, c_v), for models whose strength depends on temperature.
    fn heating(&self) -> Option<PlasticHeating> {
        None
    }

    /// Lowest pressure the material carries in `state` (the pair loop and the update clamp
    /// `p` to it); unbounded unless the model has a tensile limit (JH-2: `−T(1 − D)`).
    fn min_pressure(&self, _state: &SolidState) -> f64 {
        f64::NEG_INFINITY
    }

    /// The state of fresh material (zero stress, room temperature).
    fn initial_state(&self) -> SolidState {
        SolidState::default()
    }

    /// Damage the law accumulates itself after a plastic increment `delta_eps_p` at pressure
    /// `p` (JH-2: `D += Δε_p/ε_p^f(p)`); nothing for laws without intrinsic damage. Called by
    /// [`Self::update`] and by the coupled solid kick, which does its own radial return.
    fn accumulate_damage(&self, _state: &mut SolidState, _p: f64, _delta_eps_p: f64) {}

    /// Advance `state` by `dt` under the (3×3-embedded) velocity gradient `l` at pressure `p`
    /// and density `rho`: Jaumann/Hughes–Winget rotation, elastic trial, radial return, plastic
    /// heating. A failed particle keeps `s = 0` and does nothing else.
    fn update(&self, state: &mut SolidState, l: &Matrix3<f64>, p: f64, rho: f64, dt: f64) -> StrengthStep {
        hypoelastic_update(self, state, l, p, rho, dt)
    }
}

/// No strength (fluids): a zero-sized no-op.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NoStrength;

impl Strength for NoStrength {
    const HAS_STRENGTH: bool = false;

    #[inline]
    fn shear_modulus(&self, _state: &SolidState) -> f64 {
        0.0
    }

    #[inline]
    fn yield_stress(&self, _p: f64, _eps_p: f64, _rate: f64, _t: f64, _d: f64) -> f64 {
        0.0
    }

    #[inline]
    fn update(&self, _state: &mut SolidState, _l: &Matrix3<f64>, _p: f64, _rho: f64, _dt: f64) -> StrengthStep {
        StrengthStep::default()
    }
}

/// The generic strength update shared by all models (see the module docs): rotate, add the
/// elastic increment, return radially to `model.yield_stress(..)`, heat.
#[inline]
pub fn hypoelastic_update<M: Strength + ?Sized>(
    model: &M,
    state: &mut SolidState,
    l: &Matrix3<f64>,
    p: f64,
    rho: f64,
    dt: f64,
) -> StrengthStep {
    if state.failed {
        state.s = Matrix3::zeros();
        return StrengthStep::default();
    }
    let g = model.shear_modulus(state);
    let rate_dev = deviator(&strain_rate(l));
    let eq_rate = equivalent_strain_rate(&rate_dev);
    let s_old = state.s;
    let mut s = elastic_trial(&s_old, l, &rate_dev, g, dt);
    let y = model
        .yield_stress(p, state.eps_p, eq_rate, state.temperature, state.damage)
        .max(0.0);
    let delta_eps_p = radial_return(&mut s, y, g);
    state.s = s;
    state.eps_p += delta_eps_p;
    let plastic_work = y * delta_eps_p / rho;
    let delta_temperature = model.heating().map_or(0.0, |h| h.temperature_rise(plastic_work));
    state.temperature += delta_temperature;
    StrengthStep {
        delta_eps_p,
        strain_rate: eq_rate,
        yield_stress: y,
        sigma_eq: equivalent_stress(&s),
        plastic_work,
        deviatoric_work: 0.5 * dt / rho * (s_old + s).dot(&rate_dev),
        delta_temperature,
    }
}

/// The D×D velocity gradient `L_ij = ∂v_i/∂x_j` embedded in 3×3 with zeros (1D uniaxial strain,
/// 2D plane strain). Components beyond the third (D > 3) are ignored.
#[inline]
pub fn embed_velocity_gradient<const D: usize>(l: &crate::Matrix<D>) -> Matrix3<f64> {
    let mut out = Matrix3::zeros();
    let n = D.min(3);
    for i in 0..n {
        for j in 0..n {
            out[(i, j)] = l[(i, j)];
        }
    }
    out
}

/// The D×D in-plane block of a 3×3 tensor (for D ≤ 3; entries beyond 3 are zero).
#[inline]
pub fn in_plane_block<const D: usize>(s: &Matrix3<f64>) -> crate::Matrix<D> {
    let mut out = crate::Matrix::<D>::zeros();
    let n = D.min(3);
    for i in 0..n {
        for j in 0..n {
            out[(i, j)] = s[(i, j)];
        }
    }
    out
}

/// The D×D in-plane Cauchy stress `σ = −p I + S` (tension positive).
#[inline]
pub fn cauchy_stress<const D: usize>(p: f64, s: &Matrix3<f64>) -> crate::Matrix<D> {
    let mut sigma = in_plane_block::<D>(s);
    for i in 0..D.min(3) {
        sigma[(i, i)] -= p;
    }
    sigma
}

/// The normal stress along the unit pair direction `e` written as a pressure (compression
/// positive): `p − eᵀ S e`. This is what replaces `p` in the pair Riemann problem of a solid.
#[inline]
pub fn normal_stress_as_pressure<const D: usize>(p: f64, s: &Matrix3<f64>, e: &crate::Vector<D>) -> f64 {
    let n = D.min(3);
    let mut sn = 0.0;
    for i in 0..n {
        for j in 0..n {
            sn += e[i] * s[(i, j)] * e[j];
        }
    }
    p - sn
}

/// Strain rate `ε̇ = (L + Lᵀ)/2`.
#[inline]
pub fn strain_rate(l: &Matrix3<f64>) -> Matrix3<f64> {
    0.5 * (l + l.transpose())
}

/// Spin `Ω = (L − Lᵀ)/2`.
#[inline]
pub fn spin(l: &Matrix3<f64>) -> Matrix3<f64> {
    0.5 * (l - l.transpose())
}

/// Deviatoric part `m − tr(m)/3 I`.
#[inline]
pub fn deviator(m: &Matrix3<f64>) -> Matrix3<f64> {
    let mean = m.trace() / 3.0;
    let mut d = *m;
    for i in 0..3 {
        d[(i, i)] -= mean;
    }
    d
}

/// Von Mises equivalent stress `√(3/2 S:S)` of a deviatoric stress.
#[inline]
pub fn equivalent_stress(s: &Matrix3<f64>) -> f64 {
    (1.5 * s.norm_squared()).sqrt()
}

/// Equivalent strain rate `√(2/3 ė:ė)` of a deviatoric strain rate.
#[inline]
pub fn equivalent_strain_rate(rate_dev: &Matrix3<f64>) -> f64 {
    (2.0 / 3.0 * rate_dev.norm_squared()).sqrt()
}

/// Hughes–Winget rotation `Q = (I − A)⁻¹(I + A)`, `A = Δt Ω/2`, in closed form:
/// with the axial vector a of A (`|a|² = ½ A:A`), `Q = I + 2(A + A²)/(1 + |a|²)`.
#[inline]
pub fn incremental_rotation(omega: &Matrix3<f64>, dt: f64) -> Matrix3<f64> {
    let a = 0.5 * dt * omega;
    let a2 = a * a;
    let k = 0.5 * a.norm_squared();
    Matrix3::identity() + (2.0 / (1.0 + k)) * (a + a2)
}

/// Trial deviatoric stress: `Q S Qᵀ + 2G Δt dev(ε̇)`, re-projected to zero trace against drift.
/// `rate_dev` must be `deviator(strain_rate(l))`.
#[inline]
pub fn elastic_trial(s: &Matrix3<f64>, l: &Matrix3<f64>, rate_dev: &Matrix3<f64>, g: f64, dt: f64) -> Matrix3<f64> {
    let omega = spin(l);
    let rotated = if omega.norm_squared() > 0.0 {
        let q = incremental_rotation(&omega, dt);
        q * s * q.transpose()
    } else {
        *s
    };
    let trial = rotated + (2.0 * g * dt) * rate_dev;
    // symmetrise and remove the trace rounding leaves
    deviator(&(0.5 * (trial + trial.transpose())))
}

/// Radial return of `s` onto `σ_eq ≤ y` (von Mises, perfect plasticity within the step).
/// Returns the plastic strain increment `(σ_eq − y)/(3G)`, 0 when `s` is inside the surface.
/// With `y = 0` the stress is zeroed (melted or fully failed material).
#[inline]
pub fn radial_return(s: &mut Matrix3<f64>, y: f64, g: f64) -> f64 {
    let sigma_eq = equivalent_stress(s);
    if sigma_eq <= y {
        return 0.0;
    }
    *s *= y / sigma_eq;
    (sigma_eq - y) / (3.0 * g)
}

/// Longitudinal (elastic) sound speed `√(c² + 4G/(3ρ))` from the bulk sound speed `c`
/// (for the time step and the impedance of a solid).
#[inline]
pub fn longitudinal_sound_speed(c: f64, g: f64, rho: f64) -> f64 {
    (c * c + 4.0 * g / (3.0 * rho)).sqrt()
}

/// Shear modulus from bulk modulus K and Poisson's ratio ν: `G = 3K(1 − 2ν)/(2(1 + ν))`.
/// Errors name `model` and the key `poisson_ratio` (ν must lie in (−1, 0.5)) or `bulk_modulus`.
pub fn shear_modulus_from_poisson(model: &'static str, bulk_modulus: f64, nu: f64) -> Result<f64, SolidModelError> {
    check(
        model,
        "poisson_ratio",
        nu,
        nu > -1.0 && nu < 0.5,
        "must lie in (-1, 0.5): nu = 0.5 is incompressible (G/K = 0) and nu = -1 has K = 0",
    )?;
    check(model, "bulk_modulus", bulk_modulus, bulk_modulus > 0.0, "must be > 0")?;
    Ok(3.0 * bulk_modulus * (1.0 - 2.0 * nu) / (2.0 * (1.0 + nu)))
}

/// Errors of the solid models (strength and damage): a bad or missing scene-file value.
#[derive(thiserror::Error, Debug, Clone, PartialEq)]
pub enum SolidModelError {
    /// A parameter is out of range or not finite.
    #[error("{model}: {key} = {value}: {requirement}")]
    InvalidParameter {
        /// Model (`kind`) name.
        model: &'static str,
        /// Scene-file key of the parameter.
        key: &'static str,
        /// The rejected value.
        value: f64,
        /// What the value must satisfy, and why.
        requirement: String,
    },
    /// A parameter is missing and no preset supplies it.
    #[error("{model}: key `{key}` is missing and no preset was given to supply it")]
    MissingParameter {
        /// Model (`kind`) name.
        model: &'static str,
        /// The missing key.
        key: &'static str,
    },
    /// Two keys that say the same thing were both given.
    #[error("{model}: give either `{key}` or `{other}`, not both")]
    Conflict {
        /// Model (`kind`) name.
        model: &'static str,
        /// One key.
        key: &'static str,
        /// The key it conflicts with.
        other: &'static str,
    },
    /// `poisson_ratio` was given but no bulk modulus is known to turn it into G.
    #[error(
        "{model}: `poisson_ratio` needs the material's bulk modulus (from its EOS, K = rho0 c0^2); \
         none was available, give `shear_modulus` instead"
    )]
    NeedsBulkModulus {
        /// Model (`kind`) name.
        model: &'static str,
    },
    /// The preset name is not known.
    #[error("{model}: unknown preset \"{name}\"; known presets: {known}")]
    UnknownPreset {
        /// Model (`kind`) name.
        model: &'static str,
        /// The name asked for.
        name: String,
        /// The known names, comma separated.
        known: String,
    },
}

/// `Ok` when `value` is finite and `ok`, else `InvalidParameter` naming `model` and `key`.
pub(crate) fn check(
    model: &'static str,
    key: &'static str,
    value: f64,
    ok: bool,
    requirement: &str,
) -> Result<(), SolidModelError> {
    if value.is_finite() && ok {
        Ok(())
    } else {
        Err(SolidModelError::InvalidParameter {
            model,
            key,
            value,
            requirement: if value.is_finite() {
                requirement.to_string()
            } else {
                "must be a finite number".to_string()
            },
        })
    }
}

/// `explicit`, else the preset's value, else `MissingParameter`.
pub(crate) fn pick(
    model: &'static str,
    key: &'static str,
    explicit: Option<f64>,
    from_preset: Option<f64>,
) -> Result<f64, SolidModelError> {
    explicit
        .or(from_preset)
        .ok_or(SolidModelError::MissingParameter { model, key })
}

/// Look `name` up in `presets`, or `UnknownPreset` listing the known names.
pub(crate) fn find_preset<T: Copy>(
    model: &'static str,
    presets: &[(&'static str, T)],
    name: Option<&str>,
) -> Result<Option<T>, SolidModelError> {
    match name {
        None => Ok(None),
        Some(name) => presets
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, m)| Some(*m))
            .ok_or_else(|| SolidModelError::UnknownPreset {
                model,
                name: name.to_string(),
                known: presets.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", "),
            }),
    }
}

/// The shear modulus from `shear_modulus` or `poisson_ratio` (explicit values first, then the
/// preset's G). ν needs the bulk modulus.
pub(crate) fn pick_shear_modulus(
    model: &'static str,
    shear_modulus: Option<f64>,
    poisson_ratio: Option<f64>,
    from_preset: Option<f64>,
    bulk_modulus: Option<f64>,
) -> Result<f64, SolidModelError> {
    match (shear_modulus, poisson_ratio) {
        (Some(_), Some(_)) => Err(SolidModelError::Conflict {
            model,
            key: "shear_modulus",
            other: "poisson_ratio",
        }),
        (Some(g), None) => Ok(g),
        (None, Some(nu)) => {
            let k = bulk_modulus.ok_or(SolidModelError::NeedsBulkModulus { model })?;
            shear_modulus_from_poisson(model, k, nu)
        }
        (None, None) => from_preset.ok_or(SolidModelError::MissingParameter {
            model,
            key: "shear_modulus",
        }),
    }
}

/// Rate factor `1 + C ln ε̇*`, `ε̇* = rate/rate0` clamped to ≥ 1 (so the log is ≥ 0).
#[inline]
pub(crate) fn rate_factor(c: f64, rate: f64, rate0: f64) -> f64 {
    let r = rate / rate0;
    if r > 1.0 { 1.0 + c * r.ln() } else { 1.0 }
}

/// Homologous temperature `T* = (T − T_room)/(T_melt − T_room)` clamped to [0, 1].
#[inline]
pub(crate) fn homologous_temperature(t: f64, t_room: f64, t_melt: f64) -> f64 {
    ((t - t_room) / (t_melt - t_room)).clamp(0.0, 1.0)
}

/// A resolved, validated strength law.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StrengthModel {
    /// See [`ElasticPlastic`].
    ElasticPlastic(ElasticPlastic),
    /// See [`JohnsonCook`].
    JohnsonCook(JohnsonCook),
    /// See [`JohnsonHolmquist2`].
    JohnsonHolmquist2(JohnsonHolmquist2),
}

impl Strength for StrengthModel {
    #[inline]
    fn shear_modulus(&self, state: &SolidState) -> f64 {
        match self {
            StrengthModel::ElasticPlastic(m) => m.shear_modulus(state),
            StrengthModel::JohnsonCook(m) => m.shear_modulus(state),
            StrengthModel::JohnsonHolmquist2(m) => m.shear_modulus(state),
        }
    }

    #[inline]
    fn yield_stress(&self, p: f64, eps_p: f64, rate: f64, t: f64, d: f64) -> f64 {
        match self {
            StrengthModel::ElasticPlastic(m) => m.yield_stress(p, eps_p, rate, t, d),
            StrengthModel::JohnsonCook(m) => m.yield_stress(p, eps_p, rate, t, d),
            StrengthModel::JohnsonHolmquist2(m) => m.yield_stress(p, eps_p, rate, t, d),
        }
    }

    fn heating(&self) -> Option<PlasticHeating> {
        match self {
            StrengthModel::ElasticPlastic(m) => m.heating(),
            StrengthModel::JohnsonCook(m) => m.heating(),
            StrengthModel::JohnsonHolmquist2(m) => m.heating(),
        }
    }

    #[inline]
    fn min_pressure(&self, state: &SolidState) -> f64 {
        match self {
            StrengthModel::ElasticPlastic(m) => m.min_pressure(state),
            StrengthModel::JohnsonCook(m) => m.min_pressure(state),
            StrengthModel::JohnsonHolmquist2(m) => m.min_pressure(state),
        }
    }

    fn initial_state(&self) -> SolidState {
        match self {
            StrengthModel::ElasticPlastic(m) => m.initial_state(),
            StrengthModel::JohnsonCook(m) => m.initial_state(),
            StrengthModel::JohnsonHolmquist2(m) => m.initial_state(),
        }
    }

    #[inline]
    fn accumulate_damage(&self, state: &mut SolidState, p: f64, delta_eps_p: f64) {
        match self {
            StrengthModel::ElasticPlastic(m) => m.accumulate_damage(state, p, delta_eps_p),
            StrengthModel::JohnsonCook(m) => m.accumulate_damage(state, p, delta_eps_p),
            StrengthModel::JohnsonHolmquist2(m) => m.accumulate_damage(state, p, delta_eps_p),
        }
    }

    #[inline]
    fn update(&self, state: &mut SolidState, l: &Matrix3<f64>, p: f64, rho: f64, dt: f64) -> StrengthStep {
        match self {
            StrengthModel::ElasticPlastic(m) => m.update(state, l, p, rho, dt),
            StrengthModel::JohnsonCook(m) => m.update(state, l, p, rho, dt),
            StrengthModel::JohnsonHolmquist2(m) => m.update(state, l, p, rho, dt),
        }
    }
}

/// The strength law as a scene file spells it: `kind` and the model's keys. Explicit values
/// override a `preset`'s; a value neither given nor in the preset is an error. The shear
/// modulus is given as `shear_modulus` (Pa) or as `poisson_ratio` (then G = 3K(1−2ν)/(2(1+ν))
/// with K from the EOS, passed to [`StrengthSpec::resolve`]).
///
/// ```toml
/// strength = { kind = "johnson_cook", preset = "cu_ofhc", taylor_quinney = 1.0 }
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum StrengthSpec {
    /// Von Mises, elastic–perfectly plastic ([`ElasticPlastic`]).
    ElasticPlastic {
        /// Preset name (`al_6061_t6`, `cu_ofhc`).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        preset: Option<String>,
        /// Shear modulus G > 0 (Pa).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        shear_modulus: Option<f64>,
        /// Poisson's ratio ν ∈ (−1, 0.5), instead of `shear_modulus`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        poisson_ratio: Option<f64>,
        /// Yield stress Y0 > 0 (Pa).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        yield_stress: Option<f64>,
    },
    /// Johnson–Cook ([`JohnsonCook`]).
    JohnsonCook {
        /// Preset name (`cu_ofhc`, `steel_4340`, `al_6061_t6`).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        preset: Option<String>,
        /// Yield stress A > 0 (Pa).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        a: Option<f64>,
        /// Hardening modulus B ≥ 0 (Pa).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        b: Option<f64>,
        /// Hardening exponent n > 0.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        n: Option<f64>,
        /// Strain-rate coefficient C ≥ 0.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        c: Option<f64>,
        /// Thermal-softening exponent m > 0.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        m: Option<f64>,
        /// Melting temperature (K), > `t_room`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        t_melt: Option<f64>,
        /// Room (reference) temperature (K), > 0; default 294 K.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        t_room: Option<f64>,
        /// Reference strain rate ε̇0 > 0 (1/s); default 1.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        ref_strain_rate: Option<f64>,
        /// Shear modulus G > 0 (Pa).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        shear_modulus: Option<f64>,
        /// Poisson's ratio ν ∈ (−1, 0.5), instead of `shear_modulus`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        poisson_ratio: Option<f64>,
        /// Specific heat c_v > 0 (J/(kg K)).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        specific_heat: Option<f64>,
        /// Taylor–Quinney fraction β ∈ [0, 1]; default 0.9.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        taylor_quinney: Option<f64>,
    },
    /// Johnson–Holmquist 2 ceramic ([`JohnsonHolmquist2`]).
    JohnsonHolmquist2 {
        /// Preset name (`b4c`).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        preset: Option<String>,
        /// Intact strength coefficient A > 0.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        a: Option<f64>,
        /// Intact strength exponent N > 0.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        n: Option<f64>,
        /// Fractured strength coefficient B ≥ 0.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        b: Option<f64>,
        /// Fractured strength exponent M > 0.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        m: Option<f64>,
        /// Strain-rate coefficient C ≥ 0.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        c: Option<f64>,
        /// Cap on the normalised fractured strength (none if absent).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        sfmax: Option<f64>,
        /// Damage coefficient D1 > 0.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        d1: Option<f64>,
        /// Damage exponent D2 ≥ 0.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        d2: Option<f64>,
        /// Maximum hydrostatic tensile pressure T ≥ 0 (Pa).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        tensile_strength: Option<f64>,
        /// Hugoniot elastic limit (longitudinal stress, Pa).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        hel: Option<f64>,
        /// Pressure at the HEL (Pa), 0 < p_hel < hel.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        p_hel: Option<f64>,
        /// Shear modulus G > 0 (Pa).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        shear_modulus: Option<f64>,
        /// Poisson's ratio ν ∈ (−1, 0.5), instead of `shear_modulus`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        poisson_ratio: Option<f64>,
        /// Reference strain rate ε̇0 > 0 (1/s); default 1.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        ref_strain_rate: Option<f64>,
    },
}

impl StrengthSpec {
    /// Validate and build the model. `bulk_modulus` (Pa, e.g. ρ0 c0² of the material's EOS) is
    /// needed only when the spec gives `poisson_ratio` instead of `shear_modulus`.
    pub fn resolve(&self, bulk_modulus: Option<f64>) -> Result<StrengthModel, SolidModelError> {
        match self {
            StrengthSpec::ElasticPlastic {
                preset,
                shear_modulus,
                poisson_ratio,
                yield_stress,
            } => {
                let n = ElasticPlastic::NAME;
                let base = find_preset(n, &ElasticPlastic::PRESETS, preset.as_deref())?;
                let g = pick_shear_modulus(
                    n,
                    *shear_modulus,
                    *poisson_ratio,
                    base.map(|b| b.shear_modulus),
                    bulk_modulus,
                )?;
                let y = pick(n, "yield_stress", *yield_stress, base.map(|b| b.yield_stress))?;
                ElasticPlastic::new(g, y).map(StrengthModel::ElasticPlastic)
            }
            StrengthSpec::JohnsonCook {
                preset,
                a,
                b,
                n,
                c,
                m,
                t_melt,
                t_room,
                ref_strain_rate,
                shear_modulus,
                poisson_ratio,
                specific_heat,
                taylor_quinney,
            } => {
                let name = JohnsonCook::NAME;
                let base = find_preset(name, &JohnsonCook::PRESETS, preset.as_deref())?;
                let model = JohnsonCook {
                    a: pick(name, "a", *a, base.map(|x| x.a))?,
                    b: pick(name, "b", *b, base.map(|x| x.b))?,
                    n: pick(name, "n", *n, base.map(|x| x.n))?,
                    c: pick(name, "c", *c, base.map(|x| x.c))?,
                    m: pick(name, "m", *m, base.map(|x| x.m))?,
                    t_melt: pick(name, "t_melt", *t_melt, base.map(|x| x.t_melt))?,
                    t_room: t_room.or(base.map(|x| x.t_room)).unwrap_or(ROOM_TEMPERATURE),
                    ref_strain_rate: ref_strain_rate.or(base.map(|x| x.ref_strain_rate)).unwrap_or(1.0),
                    shear_modulus: pick_shear_modulus(
                        name,
                        *shear_modulus,
                        *poisson_ratio,
                        base.map(|x| x.shear_modulus),
                        bulk_modulus,
                    )?,
                    specific_heat: pick(name, "specific_heat", *specific_heat, base.map(|x| x.specific_heat))?,
                    taylor_quinney: taylor_quinney
                        .or(base.map(|x| x.taylor_quinney))
                        .unwrap_or(JohnsonCook::DEFAULT_TAYLOR_QUINNEY),
                };
                model.validated().map(StrengthModel::JohnsonCook)
            }
            StrengthSpec::JohnsonHolmquist2 {
                preset,
                a,
                n,
                b,
                m,
                c,
                sfmax,
                d1,
                d2,
                tensile_strength,
                hel,
                p_hel,
                shear_modulus,
                poisson_ratio,
                ref_strain_rate,
            } => {
                let name = JohnsonHolmquist2::NAME;
                let base = find_preset(name, &JohnsonHolmquist2::PRESETS, preset.as_deref())?;
                let model = JohnsonHolmquist2 {
                    a: pick(name, "a", *a, base.map(|x| x.a))?,
                    n: pick(name, "n", *n, base.map(|x| x.n))?,
                    b: pick(name, "b", *b, base.map(|x| x.b))?,
                    m: pick(name, "m", *m, base.map(|x| x.m))?,
                    c: pick(name, "c", *c, base.map(|x| x.c))?,
                    sfmax: sfmax.or(base.and_then(|x| x.sfmax)),
                    d1: pick(name, "d1", *d1, base.map(|x| x.d1))?,
                    d2: pick(name, "d2", *d2, base.map(|x| x.d2))?,
                    tensile_strength: pick(
                        name,
                        "tensile_strength",
                        *tensile_strength,
                        base.map(|x| x.tensile_strength),
                    )?,
                    hel: pick(name, "hel", *hel, base.map(|x| x.hel))?,
                    p_hel: pick(name, "p_hel", *p_hel, base.map(|x| x.p_hel))?,
                    shear_modulus: pick_shear_modulus(
                        name,
                        *shear_modulus,
                        *poisson_ratio,
                        base.map(|x| x.shear_modulus),
                        bulk_modulus,
                    )?,
                    ref_strain_rate: ref_strain_rate.or(base.map(|x| x.ref_strain_rate)).unwrap_or(1.0),
                };
                model.validated().map(StrengthModel::JohnsonHolmquist2)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Matrix;
    use crate::test_de::{V, parse};

    fn sym(a: [[f64; 3]; 3]) -> Matrix3<f64> {
        Matrix3::from_fn(|i, j| a[i][j])
    }

    /// A deviatoric stress with all six components nonzero.
    fn sample_s() -> Matrix3<f64> {
        deviator(&sym([
            [3.0e8, 1.0e8, -0.5e8],
            [1.0e8, -1.0e8, 0.7e8],
            [-0.5e8, 0.7e8, 0.4e8],
        ]))
    }

    fn ep(g: f64, y: f64) -> ElasticPlastic {
        ElasticPlastic::new(g, y).unwrap()
    }

    #[test]
    fn rigid_rotation_rotates_s_and_keeps_its_norm() {
        // v = ω × r about z: L = [[0, −ω, 0], [ω, 0, 0], [0, 0, 0]], pure spin, no strain rate.
        let omega = 2.0e4;
        let l = sym([[0.0, -omega, 0.0], [omega, 0.0, 0.0], [0.0, 0.0, 0.0]]);
        let model = ep(27.6e9, 1.0e12); // huge Y: no plasticity
        let mut state = SolidState::at_rest(ROOM_TEMPERATURE);
        state.s = sample_s();
        let s0 = state.s;
        let steps = 2000;
        let t_end = std::f64::consts::FRAC_PI_2 / omega; // a quarter turn
        let dt = t_end / steps as f64;
        for _ in 0..steps {
            let step = model.update(&mut state, &l, 0.0, 2700.0, dt);
            assert_eq!(step.delta_eps_p, 0.0);
        }
        // |S| is exactly invariant under the Hughes–Winget rotation (orthogonal Q): rounding
        // over 2000 steps only, 1e-12 relative.
        assert!((state.s.norm() - s0.norm()).abs() <= 1e-12 * s0.norm());
        // S(t) = R S0 Rᵀ with R the rotation by ωt about z. The Cayley rotation angle per step
        // is 2 atan(ωΔt/2) = ωΔt − (ωΔt)³/12 + …, so after N steps the angle lags by
        // N(ωΔt)³/12 = 8e-8 rad and S differs from the exact R S0 Rᵀ by at most 2·8e-8·|S|:
        // tolerance 2e-7 relative. A wrong spin sign (rotation by −ωt) fails it by O(1).
        let rot = |th: f64| sym([[th.cos(), -th.sin(), 0.0], [th.sin(), th.cos(), 0.0], [0.0, 0.0, 1.0]]);
        let r = rot(omega * t_end);
        let expected = r * s0 * r.transpose();
        assert!(
            (state.s - expected).norm() <= 2e-7 * s0.norm(),
            "{} vs {}",
            state.s,
            expected
        );
        // With the Cayley angle itself the match is exact up to rounding (1e-12 relative).
        let r = rot(steps as f64 * 2.0 * (0.5 * omega * dt).atan());
        let expected = r * s0 * r.transpose();
        assert!(
            (state.s - expected).norm() <= 1e-12 * s0.norm(),
            "{} vs {}",
            state.s,
            expected
        );
    }

    #[test]
    fn one_step_spin_matches_jaumann_rate() {
        // For a small step the rotation increment is Δt(ΩS − SΩ) + O(Δt²): checks the sign
        // convention directly against the formula. Relative error O(ωΔt) = 1e-6 → tol 1e-5.
        let l = sym([[0.0, 3.0, -1.0], [-2.0, 0.0, 4.0], [2.0, 1.0, 0.0]]);
        let s = sample_s();
        let dt = 1.0e-7;
        let w = spin(&l);
        let rate_dev = deviator(&strain_rate(&l));
        let trial = elastic_trial(&s, &l, &Matrix3::zeros(), 0.0, dt);
        let expected = dt * (w * s - s * w);
        assert!((trial - s - expected).norm() <= 1e-5 * expected.norm());
        // and the elastic part adds exactly 2GΔt dev(ε̇) (no spin in a symmetric L)
        let lsym = strain_rate(&l);
        let g = 30.0e9;
        let t2 = elastic_trial(&s, &lsym, &rate_dev, g, dt);
        assert!((t2 - s - 2.0 * g * dt * rate_dev).norm() <= 1e-9 * s.norm());
    }

    #[test]
    fn radial_return_lands_on_surface_and_is_idempotent() {
        let g = 27.6e9;
        let y = 0.29e9;
        let mut s = sample_s() * 5.0;
        let sigma_eq = equivalent_stress(&s);
        assert!(sigma_eq > y);
        let direction = s / s.norm();
        let de = radial_return(&mut s, y, g);
        // On the surface to rounding (1e-14 relative), same direction, Δε_p by the formula.
        assert!((equivalent_stress(&s) - y).abs() <= 1e-14 * y);
        assert!((s / s.norm() - direction).norm() <= 1e-14);
        assert!((de - (sigma_eq - y) / (3.0 * g)).abs() <= 1e-15 * de);
        // Idempotent: a second return changes S by at most rounding and adds (almost) no strain.
        let before = s;
        let de2 = radial_return(&mut s, y, g);
        assert!((s - before).norm() <= 1e-14 * before.norm());
        assert!(de2 <= 1e-14 * y / (3.0 * g));
        // Inside the surface: untouched.
        let mut inside = sample_s() * 1e-3;
        let copy = inside;
        assert_eq!(radial_return(&mut inside, y, g), 0.0);
        assert_eq!(inside, copy);
    }

    /// Uniaxial strain (1D) loading with p = −K ε_v: the elastic slope is K + 4G/3 and first yield
    /// is at the Hugoniot elastic limit σ_HEL = (1 − ν)/(1 − 2ν) Y.
    #[test]
    fn uniaxial_strain_gives_longitudinal_modulus_and_hel() {
        let g = 27.6e9;
        let nu = 0.33;
        let y = 0.29e9;
        let k = 2.0 * g * (1.0 + nu) / (3.0 * (1.0 - 2.0 * nu));
        let model = ep(g, y);
        let hel = (1.0 - nu) / (1.0 - 2.0 * nu) * y;
        // formula check: K + 4G/3 times the yield strain Y/(2G)
        assert!(((k + 4.0 * g / 3.0) * y / (2.0 * g) - hel).abs() <= 1e-12 * hel);

        let rate = -1.0e5; // compression, 1/s
        let dt = 1.0e-10; // strain step 1e-5, yield strain Y/(2G) ≈ 5.3e-3: ~525 steps
        let l = embed_velocity_gradient(&Matrix::<1>::new(rate));
        let mut state = model.initial_state();
        let mut eps = 0.0;
        let mut last_elastic_stress = 0.0;
        let mut first_plastic_stress = None;
        for _ in 0..2000 {
            eps += rate * dt;
            let p = -k * eps;
            let step = model.update(&mut state, &l, p, 2703.0, dt);
            let sigma_xx = cauchy_stress::<1>(p, &state.s)[(0, 0)];
            // 1D: out-of-plane deviators are nonzero and equal, trace zero (1e-9 relative)
            assert!((state.s[(1, 1)] - state.s[(2, 2)]).abs() <= 1e-9 * state.s[(0, 0)].abs());
            assert!(state.s.trace().abs() <= 1e-9 * state.s[(0, 0)].abs());
            if step.delta_eps_p == 0.0 {
                // elastic: σ_xx = (K + 4G/3) ε exactly up to the rounding of the sum (1e-10 rel.)
                assert!((sigma_xx - (k + 4.0 * g / 3.0) * eps).abs() <= 1e-10 * sigma_xx.abs());
                last_elastic_stress = -sigma_xx;
            } else if first_plastic_stress.is_none() {
                first_plastic_stress = Some(-sigma_xx);
            } else {
                // beyond yield the deviator stays on the surface: σ_xx = −p − 2Y/3 (1e-12 rel.)
                assert!((sigma_xx - (-p - 2.0 * y / 3.0)).abs() <= 1e-12 * sigma_xx.abs());
            }
        }
        let first_plastic_stress = first_plastic_stress.expect("the loading must reach yield");
        // The HEL is bracketed by the last elastic and the first plastic step; the overshoot of
        // the first plastic step is at most K |Δε| (the pressure keeps rising, the deviator is
        // capped), here 0.8 MPa against a 0.57 GPa HEL.
        assert!(last_elastic_stress <= hel * (1.0 + 1e-12));
        assert!(first_plastic_stress > hel);
        assert!(first_plastic_stress - hel <= k * (rate * dt).abs() * (1.0 + 1e-9));
    }

    #[test]
    fn plane_strain_has_out_of_plane_deviator() {
        // 2D: stretching in x and compression in y; S_zz = −(S_xx + S_yy) follows from the
        // zero trace and must be nonzero for J2 (exact to rounding, 1e-12 relative).
        let l2 = Matrix::<2>::new(2.0e4, 0.0, 0.0, -0.5e4);
        let l = embed_velocity_gradient(&l2);
        assert_eq!(l[(2, 2)], 0.0);
        let model = ep(27.6e9, 1.0e12);
        let mut state = model.initial_state();
        model.update(&mut state, &l, 0.0, 2703.0, 1.0e-8);
        let s = state.s;
        assert!(s[(2, 2)].abs() > 0.0);
        assert!((s[(2, 2)] + s[(0, 0)] + s[(1, 1)]).abs() <= 1e-12 * s.norm());
        // S_zz = 2G Δt (0 − tr(ε̇)/3)
        let expected = 2.0 * 27.6e9 * 1.0e-8 * (-(2.0e4 - 0.5e4) / 3.0);
        assert!((s[(2, 2)] - expected).abs() <= 1e-12 * expected.abs());
        let block = in_plane_block::<2>(&s);
        assert_eq!(block[(0, 0)], s[(0, 0)]);
        assert_eq!(block[(1, 1)], s[(1, 1)]);
    }

    #[test]
    fn normal_stress_along_pair() {
        // e along x in 2D: p − S_xx exactly.
        let s = sample_s();
        let e = crate::Vector::<2>::new(1.0, 0.0);
        assert_eq!(normal_stress_as_pressure(1.0e9, &s, &e), 1.0e9 - s[(0, 0)]);
        // diagonal direction: p − (S_xx + 2 S_xy + S_yy)/2 (1e-15 relative rounding)
        let d = crate::Vector::<2>::new(1.0, 1.0) / 2f64.sqrt();
        let want = 1.0e9 - 0.5 * (s[(0, 0)] + 2.0 * s[(0, 1)] + s[(1, 1)]);
        assert!((normal_stress_as_pressure(1.0e9, &s, &d) - want).abs() <= 1e-15 * 1.0e9);
    }

    #[test]
    fn failed_particle_carries_no_shear() {
        let model = ep(27.6e9, 0.29e9);
        let mut state = model.initial_state();
        state.s = sample_s();
        state.fail();
        let l = sym([[1e5, 2e4, 0.0], [0.0, -3e4, 0.0], [0.0, 0.0, 0.0]]);
        let step = model.update(&mut state, &l, 1e9, 2703.0, 1e-8);
        assert_eq!(state.s, Matrix3::zeros());
        assert_eq!(step, StrengthStep::default());
    }

    #[test]
    fn deviatoric_work_of_an_elastic_step() {
        // From S = 0 one elastic step gives S1 = 2GΔt ė and W = Δt/ρ · ½ S1 : ė = G Δt² ė:ė / ρ.
        let g = 40.0e9;
        let model = ep(g, 1.0e12);
        let l = sym([[1e4, 0.0, 0.0], [0.0, -2e4, 0.0], [0.0, 0.0, 5e3]]);
        let e = deviator(&strain_rate(&l));
        let mut state = model.initial_state();
        let dt = 1e-8;
        let step = model.update(&mut state, &l, 0.0, 8930.0, dt);
        let want = g * dt * dt * e.norm_squared() / 8930.0;
        assert!((step.deviatoric_work - want).abs() <= 1e-12 * want);
    }

    #[test]
    fn no_strength_is_a_no_op() {
        const { assert!(!NoStrength::HAS_STRENGTH) };
        assert_eq!(std::mem::size_of::<NoStrength>(), 0);
        let mut state = SolidState::default();
        let l = sym([[1e5, 2e4, 0.0], [0.0, -3e4, 0.0], [0.0, 0.0, 0.0]]);
        assert_eq!(
            NoStrength.update(&mut state, &l, 1e9, 1000.0, 1e-6),
            StrengthStep::default()
        );
        assert_eq!(state, SolidState::default());
    }

    #[test]
    fn poisson_ratio_validation_names_the_key() {
        for nu in [0.5, -1.0, 0.7, f64::NAN] {
            match shear_modulus_from_poisson("elastic_plastic", 70e9, nu) {
                Err(SolidModelError::InvalidParameter { key, model, .. }) => {
                    assert_eq!(key, "poisson_ratio");
                    assert_eq!(model, "elastic_plastic");
                }
                other => panic!("nu = {nu}: {other:?}"),
            }
        }
        // G = 3K(1 − 2ν)/(2(1 + ν)); ν = 0.25 gives G = 0.6 K exactly (1e-15 relative).
        let g = shear_modulus_from_poisson("elastic_plastic", 100e9, 0.25).unwrap();
        assert!((g - 60e9).abs() <= 1e-15 * 60e9);
    }

    #[test]
    fn spec_parses_and_resolves() {
        let spec: StrengthSpec = parse(&[("kind", V::S("elastic_plastic")), ("preset", V::S("al_6061_t6"))]).unwrap();
        let m = spec.resolve(None).unwrap();
        assert_eq!(m, StrengthModel::ElasticPlastic(ElasticPlastic::AL_6061_T6));
        // unknown keys are errors
        assert!(parse::<StrengthSpec>(&[("kind", V::S("elastic_plastic")), ("yield", V::F(1.0))]).is_err());
        // poisson_ratio needs K; with K it gives G
        let spec: StrengthSpec = parse(&[
            ("kind", V::S("elastic_plastic")),
            ("poisson_ratio", V::F(0.25)),
            ("yield_stress", V::F(1e8)),
        ])
        .unwrap();
        assert_eq!(
            spec.resolve(None),
            Err(SolidModelError::NeedsBulkModulus {
                model: "elastic_plastic"
            })
        );
        match spec.resolve(Some(100e9)).unwrap() {
            StrengthModel::ElasticPlastic(m) => assert!((m.shear_modulus - 60e9).abs() < 1e-3),
            other => panic!("{other:?}"),
        }
        // both G and ν: conflict
        let spec = StrengthSpec::ElasticPlastic {
            preset: None,
            shear_modulus: Some(1e9),
            poisson_ratio: Some(0.3),
            yield_stress: Some(1e8),
        };
        assert!(matches!(
            spec.resolve(Some(1e10)),
            Err(SolidModelError::Conflict { .. })
        ));
        // unknown preset lists the known ones
        let spec = StrengthSpec::ElasticPlastic {
            preset: Some("unobtainium".into()),
            shear_modulus: None,
            poisson_ratio: None,
            yield_stress: None,
        };
        match spec.resolve(None) {
            Err(SolidModelError::UnknownPreset { known, .. }) => assert!(known.contains("al_6061_t6")),
            other => panic!("{other:?}"),
        }
        // JC and JH-2 presets resolve
        let jc: StrengthSpec = parse(&[("kind", V::S("johnson_cook")), ("preset", V::S("cu_ofhc"))]).unwrap();
        assert_eq!(
            jc.resolve(None).unwrap(),
            StrengthModel::JohnsonCook(JohnsonCook::CU_OFHC)
        );
        let jh: StrengthSpec = parse(&[("kind", V::S("johnson_holmquist2")), ("preset", V::S("b4c"))]).unwrap();
        assert_eq!(
            jh.resolve(None).unwrap(),
            StrengthModel::JohnsonHolmquist2(JohnsonHolmquist2::B4C)
        );
    }

    #[test]
    fn longitudinal_speed() {
        // c_L² = c² + 4G/(3ρ): with c = 0 and 4G/(3ρ) = 9e6, c_L = 3000 exactly.
        assert!((longitudinal_sound_speed(0.0, 6.75e9, 1000.0) - 3000.0).abs() < 1e-9);
    }
}
