//! Contact SPH: Parshikov & Medin, "Smoothed particle hydrodynamics using interparticle
//! contact algorithms", J. Comput. Phys. 180 (2002) 358–382.
//!
//! For the pair (i, j) with unit vector `e` from i to j and `g = −∂W/∂r ≥ 0`, the states are
//! projected on `e` (`u_i = v_i·e`, `u_j = v_j·e`) and a 1D Riemann problem (left = i,
//! right = j) gives the contact pressure `p*` and velocity `u*`. Then (P&M eqs. 2.7–2.9 in
//! our notation)
//!
//! ```text
//! dv_i/dt = − Σ_j m_j 2 p* /(ρ_i ρ_j) g e
//! de_i/dt =   Σ_j m_j 2 p* /(ρ_i ρ_j) g (u_i − u*)
//! dρ_i/dt =   Σ_j m_j 2 (ρ_i/ρ_j) g (u_i − u*)
//! ```
//!
//! The momentum exchange is antisymmetric and `u*` is shared by both sides, so momentum and
//! total energy `Σ m (e + v²/2)` are conserved pair by pair. The dissipation at shocks comes
//! from the Riemann solver; there is no artificial viscosity.
//!
//! The impedances of the pair problem are shock impedances `Z = ρ (c + A Δu/2)` in
//! compression (`Δu = u_i − u_j > 0`, `A` the material's shock slope: (γ+1)/2 for a gas,
//! `s` for Mie–Grüneisen; Dukowicz, J. Comput. Phys. 61 (1985) 119) and acoustic ones in
//! expansion: for weak waves this is exactly the linear solution above, and a strong shock
//! into cold matter (`c → 0`, as in Noh's and Sedov's problems) gets its Rankine–Hugoniot
//! pressure `ρ (γ+1)/2 · U²` instead of none.
//!
//! Second order (`ORDER = 2`): ρ, p and u are reconstructed at the pair midpoint from the
//! particles' gradients with a [`Limiter`]; the sound speeds stay the particles' own. The
//! energy and continuity equations keep the particles' own `u_i`, `u_j`, which is what keeps
//! the exchange conservative.

use super::{Limiter, PairContact, PairRates, PairRates4, PairScheme, PairSide, PairSide4};
use crate::Vector;
use crate::lanes::{F4, T4, V4};
use crate::riemann::{PairRiemann, Side, Side4};

/// A reconstructed positive density or pressure stays within this factor of the particle's
/// own value. The contact pressure does work on the particle through its own velocity
/// (`de_i ∝ p* (v_i − v*)·G`), so an interface state the particle's thermodynamics cannot
/// reach drains its energy: at a contact of density ratio 10³ with a 10⁷ pressure jump
/// (LeBlanc's tube) a van Leer slope hands the light particle up to the heavy side's
/// pressure, the particle does that work as it is pushed away, and its energy falls to zero
/// within a few steps. Smooth data (neighbour ratios near 1) never meet the bound; across
/// a jump of more than 3:1 between two particles the reconstruction tends to first order.
pub const RECONSTRUCTION_RATIO: f64 = 2.0;

/// `value` clamped to `[own/R, own·R]` ([`RECONSTRUCTION_RATIO`]) when `own > 0`; values
/// of non-positive quantities (a solid's pressure in tension) are left to the limiter.
#[inline(always)]
fn within_ratio(value: f64, own: f64) -> f64 {
    if own > 0.0 {
        value.clamp(own / RECONSTRUCTION_RATIO, own * RECONSTRUCTION_RATIO)
    } else {
        value
    }
}

/// Contact SPH with the pair Riemann solver `R`, first (`ORDER = 1`) or second (`ORDER = 2`)
/// order, with (`CORRECTED = true`) or without the kernel-gradient correction.
///
/// With the correction the kernel gradient of the pair is `G = ½(L_i + L_j) ∇_i W_ij`
/// (antisymmetric, so conservation is kept; Bonet & Lok, CMAME 180 (1999) 97), and the
/// rates read, with `f = 2 p*/(ρ_i ρ_j)` and the contact velocity vector
/// `v* = u* e + (v̄ − (v̄·e) e)` shared by both sides:
/// `dv_i = −m_j f G`, `de_i = m_j f (v_i − v*)·G`, `dρ_i = 2 m_j (ρ_i/ρ_j)(v_i − v*)·G`.
/// Without it `G = g e` and these are exactly the formulas above. The correction removes
/// the lattice-dependent normalisation error of `Σ V_j ∇W ⊗ (x_j − x_i)` (2 % in 1D at
/// η = 1.2), which otherwise biases wave speeds and plateau states at every resolution.
#[derive(Clone, Copy, Debug)]
pub struct Csph<R: PairRiemann, const ORDER: u8, const CORRECTED: bool> {
    /// The pair Riemann solver.
    pub riemann: R,
    /// Limiter of the second-order reconstruction (unused at first order).
    pub limiter: Limiter,
    /// Coefficient `α` of the pair conduction in compression (0: off; [`Self::with_conduction`]).
    pub conduction: f64,
}

impl<R: PairRiemann, const ORDER: u8, const CORRECTED: bool> Csph<R, ORDER, CORRECTED> {
    /// A scheme with the given solver and limiter.
    pub fn new(riemann: R, limiter: Limiter) -> Self {
        const { assert!(ORDER == 1 || ORDER == 2, "CSPH order must be 1 or 2") };
        Self {
            riemann,
            limiter,
            conduction: 0.0,
        }
    }

    /// The scheme with the pair conduction `α` (0: off): each pair of particles of one
    /// material that approach each other exchanges internal energy at the rate
    ///
    /// ```text
    /// de_i/dt −= m_j α (u_i − u_j)⁺ (e_i − e_j) (G·e) / ρ̄,   de_j/dt += m_i (the same),
    /// ```
    ///
    /// `(u_i − u_j)⁺` the approach speed along the pair, `ρ̄ = (ρ_i + ρ_j)/2`, `(G·e)⁺` the
    /// pair gradient along the line of centres. It is the artificial heat flux of Noh
    /// (J. Comput. Phys. 72 (1987) 78), proportional to the velocity jump, in pair form:
    /// antisymmetric, so total energy stays conserved to round-off, and it acts only where
    /// matter is compressed, never at a contact at rest, in shear or in an expansion. What it
    /// is for: the excess entropy a shock leaves where it forms (the wall heating at Noh's
    /// centre, the first particles of a blast) is spread to the neighbours being compressed
    /// with it instead of being frozen into a few particles. Interfaces between materials
    /// conduct nothing (their specific energies belong to different equations of state).
    pub fn with_conduction(mut self, alpha: f64) -> Self {
        self.conduction = alpha;
        self
    }

    /// The contact solution `(p*, u*, v_sig)` of the pair along `e` (from i to j), with the
    /// sides' own normal velocities `ui`, `uj`: shock impedances, optional second-order
    /// reconstruction at the midpoint, the pressure floor of the two materials.
    #[inline(always)]
    fn solve<const D: usize>(
        &self,
        i: &PairSide<D>,
        j: &PairSide<D>,
        e: &Vector<D>,
        ui: f64,
        uj: f64,
        r: f64,
    ) -> (f64, f64, f64) {
        // shock impedance: in compression the wave speed grows with the velocity jump
        // (two-shock approximation), so a strong shock into cold matter (c → 0) still gets
        // its Rankine–Hugoniot pressure; in expansion this is the acoustic solution
        let half_jump = 0.5 * (ui - uj).max(0.0);
        let ci = i.c + i.shock_slope * half_jump;
        let cj = j.c + j.shock_slope * half_jump;
        let (left, right) = if ORDER == 2 {
            let half_r = 0.5 * r;
            let lim = self.limiter;
            let slope = |grad: &Vector<D>| grad.dot(e) * half_r;
            let u_slope = |gv: &crate::Matrix<D>| (gv * e).dot(e) * half_r;
            let (d_rho, d_p, d_u) = (0.5 * (j.rho - i.rho), 0.5 * (j.p - i.p), 0.5 * (uj - ui));
            (
                Side {
                    rho: within_ratio(i.rho + lim.limit(slope(&i.grad_rho), d_rho), i.rho),
                    u: ui + lim.limit(u_slope(&i.grad_v), d_u),
                    p: within_ratio(i.p + lim.limit(slope(&i.grad_p), d_p), i.p),
                    c: ci,
                },
                Side {
                    rho: within_ratio(j.rho - lim.limit(slope(&j.grad_rho), d_rho), j.rho),
                    u: uj - lim.limit(u_slope(&j.grad_v), d_u),
                    p: within_ratio(j.p - lim.limit(slope(&j.grad_p), d_p), j.p),
                    c: cj,
                },
            )
        } else {
            (
                Side {
                    rho: i.rho,
                    u: ui,
                    p: i.p,
                    c: ci,
                },
                Side {
                    rho: j.rho,
                    u: uj,
                    p: j.p,
                    c: cj,
                },
            )
        };
        let star = self.riemann.contact(&left, &right);
        let p_star = star.p.max(i.p_min.max(j.p_min));
        (p_star, star.u, 0.5 * (ci + cj) + (ui - uj).max(0.0))
    }

    /// [`Self::solve`] of four pairs, each lane bitwise.
    #[inline(always)]
    fn solve4<const D: usize>(
        &self,
        i: &PairSide4<D>,
        j: &PairSide4<D>,
        e: &V4<D>,
        ui: F4,
        uj: F4,
        r: F4,
    ) -> (F4, F4, F4) {
        let zero = F4::splat(0.0);
        let half_jump = 0.5 * (ui - uj).max(zero);
        let ci = i.c + i.shock_slope * half_jump;
        let cj = j.c + j.shock_slope * half_jump;
        let (left, right) = if ORDER == 2 {
            let half_r = 0.5 * r;
            let lim = self.limiter;
            let slope = |grad: &V4<D>| grad.dot(e) * half_r;
            let u_slope = |gv: &T4<D>| gv.mul_vec(e).dot(e) * half_r;
            let (d_rho, d_p, d_u) = (0.5 * (j.rho - i.rho), 0.5 * (j.p - i.p), 0.5 * (uj - ui));
            (
                Side4 {
                    rho: within_ratio4(i.rho + lim.limit4(slope(&i.grad_rho), d_rho), i.rho),
                    u: ui + lim.limit4(u_slope(&i.grad_v), d_u),
                    p: within_ratio4(i.p + lim.limit4(slope(&i.grad_p), d_p), i.p),
                    c: ci,
                },
                Side4 {
                    rho: within_ratio4(j.rho - lim.limit4(slope(&j.grad_rho), d_rho), j.rho),
                    u: uj - lim.limit4(u_slope(&j.grad_v), d_u),
                    p: within_ratio4(j.p - lim.limit4(slope(&j.grad_p), d_p), j.p),
                    c: cj,
                },
            )
        } else {
            (
                Side4 {
                    rho: i.rho,
                    u: ui,
                    p: i.p,
                    c: ci,
                },
                Side4 {
                    rho: j.rho,
                    u: uj,
                    p: j.p,
                    c: cj,
                },
            )
        };
        let star = self.riemann.contact4(&left, &right);
        let p_star = star.p.max(i.p_min.max(j.p_min));
        (p_star, star.u, 0.5 * (ci + cj) + (ui - uj).max(zero))
    }
}

/// [`within_ratio`] of four lanes, bitwise.
#[inline(always)]
fn within_ratio4(value: F4, own: F4) -> F4 {
    let bounded = value.clamp(own / F4::splat(RECONSTRUCTION_RATIO), own * RECONSTRUCTION_RATIO);
    F4::select(own.gt(F4::splat(0.0)), bounded, value)
}

impl<const D: usize, R: PairRiemann, const ORDER: u8, const CORRECTED: bool> PairScheme<D>
    for Csph<R, ORDER, CORRECTED>
{
    const RECONSTRUCTS: bool = ORDER == 2;
    const CORRECTED: bool = CORRECTED;

    const SOLIDS: bool = true;

    #[inline(always)]
    fn contact(&self, i: &PairSide<D>, j: &PairSide<D>, e: &Vector<D>, r: f64) -> Option<PairContact> {
        let (ui, uj) = (i.v.dot(e), j.v.dot(e));
        let (p, u, vsig) = self.solve(i, j, e, ui, uj, r);
        Some(PairContact { p, u, vsig })
    }

    #[inline(always)]
    fn interact(
        &self,
        i: &PairSide<D>,
        j: &PairSide<D>,
        dx: &Vector<D>,
        r: f64,
        inv_r: f64,
        grad_w: &Vector<D>,
        _h_ij: f64,
    ) -> PairRates<D> {
        let e = dx * (-inv_r);
        let ui = i.v.dot(&e);
        let uj = j.v.dot(&e);
        let (p_star, u_star, vsig) = self.solve(i, j, &e, ui, uj, r);
        let inv_rho_ij = 1.0 / (i.rho * j.rho);
        let f = 2.0 * p_star * inv_rho_ij;
        // G·e: the pair gradient along the line of centres
        let ge = grad_w.dot(&e);
        // work rates per unit |G| along the pair: (v_i − v*)·G and (v* − v_j)·G
        let (wi, wj) = if CORRECTED {
            // v* = u* e + ½(v_i + v_j)_⊥ ; (v_i − v*) = (u_i − u*) e + ½(v_i − v_j)_⊥
            let half_dv = (i.v - j.v) * 0.5;
            let half_dv_perp = half_dv - e * half_dv.dot(&e);
            let gp = grad_w.dot(&half_dv_perp);
            ((ui - u_star) * ge + gp, (u_star - uj) * ge + gp)
        } else {
            // G = g e exactly: only the normal part works
            ((ui - u_star) * ge, (u_star - uj) * ge)
        };
        // the pair conduction in compression ([`Self::with_conduction`])
        let q = if self.conduction > 0.0 && i.material == j.material {
            let approach = (ui - uj).max(0.0);
            self.conduction * approach * ge.max(0.0) * (i.e - j.e) / (0.5 * (i.rho + j.rho))
        } else {
            0.0
        };
        PairRates {
            acc: grad_w * (-f),
            de_i: f * wi - q,
            de_j: f * wj + q,
            drho_i: 2.0 * wi * i.rho * i.rho * inv_rho_ij,
            drho_j: 2.0 * wj * j.rho * j.rho * inv_rho_ij,
            vsig,
        }
    }

    const LANES: bool = true;

    #[inline(always)]
    fn interact4(
        &self,
        i: &PairSide4<D>,
        j: &PairSide4<D>,
        dx: &V4<D>,
        r: F4,
        inv_r: F4,
        grad_w: &V4<D>,
        _h_ij: F4,
    ) -> PairRates4<D> {
        let e = dx.scale(-inv_r);
        let ui = i.v.dot(&e);
        let uj = j.v.dot(&e);
        let (p_star, u_star, vsig) = self.solve4(i, j, &e, ui, uj, r);
        let inv_rho_ij = 1.0 / (i.rho * j.rho);
        let f = 2.0 * p_star * inv_rho_ij;
        let ge = grad_w.dot(&e);
        let (wi, wj) = if CORRECTED {
            let half_dv = (i.v - j.v).scale(F4::splat(0.5));
            let half_dv_perp = half_dv - e.scale(half_dv.dot(&e));
            let gp = grad_w.dot(&half_dv_perp);
            ((ui - u_star) * ge + gp, (u_star - uj) * ge + gp)
        } else {
            ((ui - u_star) * ge, (u_star - uj) * ge)
        };
        let q = if self.conduction > 0.0 {
            let zero = F4::splat(0.0);
            let approach = (ui - uj).max(zero);
            let q = F4::splat(self.conduction) * approach * ge.max(zero) * (i.e - j.e) / (0.5 * (i.rho + j.rho));
            F4::select(i.material.eq(j.material), q, zero)
        } else {
            F4::splat(0.0)
        };
        PairRates4 {
            acc: grad_w.scale(-f),
            de_i: f * wi - q,
            de_j: f * wj + q,
            drho_i: 2.0 * wi * i.rho * i.rho * inv_rho_ij,
            drho_j: 2.0 * wj * j.rho * j.rho * inv_rho_ij,
            vsig,
        }
    }

    fn name(&self) -> String {
        let solver = std::any::type_name::<R>()
            .rsplit("::")
            .next()
            .unwrap_or("riemann")
            .to_lowercase();
        format!("csph-{solver}-o{ORDER}{}", if CORRECTED { "" } else { "-uncorrected" })
    }
}
