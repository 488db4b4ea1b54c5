//! The pair loop of solid scenes: contact SPH with a stress tensor.
//!
//! Parshikov & Medin (J. Comput. Phys. 180 (2002) 358, sec. 5) extend contact SPH to
//! elastic–plastic solids by solving the pair Riemann problem for the **normal** stress with
//! the **longitudinal** impedance. With `σ = −p I + S`, unit vector `e` from i to j and the
//! pair-averaged deviator `S̄ = (S_i + S_j)/2`, the sides of the pair problem are
//!
//! ```text
//! P_i = p_i − eᵀ S̄ e,  P_j = p_j − eᵀ S̄ e   (normal stress as a pressure, compression positive)
//! c_i = √(c_bulk² + 4G/(3ρ_i))   (longitudinal sound speed: set by the stepper's state phase)
//! ```
//!
//! and the contact solution `(P*, u*)` comes from the scheme's Riemann solver exactly as for a
//! fluid. The deviatoric part enters **as a pair average on both sides**, not as each
//! particle's own `eᵀ S_i e`: the pressure is reconstructed to the pair midpoint (second-order
//! schemes) but the deviator is not, so a per-particle `eᵀ S_i e` would put a first-order jump
//! `eᵀ(S_j − S_i)e` into the contact velocity `u* = ū + (P_i − P_j)/(Z_i + Z_j)` and dissipate
//! elastic energy in smooth flow. Measured (BENCHMARKS, "Solids"): averaging lowers the
//! plate-impact L1(v) error by 22 % and the loss of a freely breathing elastic ring by 40 %,
//! with the spall pull-back unchanged. Velocity jumps are still upwinded through the impedance
//! term of `P*`. The **tangential** traction is likewise the average `τ* = [S̄ e]_⊥` —
//! traction continuity across the contact, without a shear Riemann problem: shear waves carry
//! no shocks in these problems, and a shear-impedance term `Z_s Δv_⊥` would act as a shear
//! viscosity on every rotating or sliding body. The pair's contact stress tensor is therefore
//!
//! ```text
//! σ* = S̄ − (P* + eᵀ S̄ e) I        (so that eᵀ σ* e = −P*, and σ*e has the shear part of S̄e)
//! ```
//!
//! and, with the (corrected) kernel gradient `G = ∇_i W_ij` and the contact velocity
//! `v* = u* e + v̄_⊥`, per unit partner mass:
//!
//! ```text
//! dv_i/dt  =  2/(ρ_i ρ_j) σ* G                     dv_j/dt = −(same) · m_i/m_j
//! de_i/dt  = −2/(ρ_i ρ_j) (v_i − v*)·σ* G          de_j/dt = 2/(ρ_i ρ_j) (v_j − v*)·σ* G
//! dρ_i/dt  =  2 (ρ_i/ρ_j) (v_i − v*)·G             dρ_j/dt = 2 (ρ_j/ρ_i) (v* − v_j)·G
//! (∇v)_i  +=  2 (m_j/ρ_j) (v* − v_i) ⊗ G           (∇v)_j += 2 (m_i/ρ_i) (v* − v_j) ⊗ (−G)
//! ```
//!
//! With `S = 0` these are exactly the fluid formulas of [`super::Csph`]. Momentum is
//! exchanged antisymmetrically and the work terms sum to minus the kinetic-energy change, so
//! momentum and total energy are conserved pair by pair for any `σ*` and `v*`. The velocity
//! gradient uses the contact velocity, so `tr(∇v)_i = −(dρ_i/dt)/ρ_i` exactly: the
//! volumetric strain the stress sees is the one the density sees. The energy equation holds
//! the full stress work (pressure and deviatoric, elastic and plastic), so the strength
//! update adds none.
//!
//! **Fracture and contact.** A pair is *cut* when either particle has failed, when it joins
//! two materials one of which declares a free contact (bodies that touch but are not welded:
//! flyer and target, colliding rings), or when the pair-density rule breaks it (`(ρ_i + ρ_j)/2 < f_c ρ_ref`; see [`crate::damage::PairDensity`]). A failed
//! particle presents `max(p, 0)` and no deviatoric stress. A cut pair whose contact stress
//! would be tensile (`P* < 0`) does not interact at all — no force, no work, no density or
//! velocity-gradient contribution: the two particles see each other as a free surface and
//! separate. A cut pair in compression interacts with the normal contact stress only (no
//! shear), so fragments that meet again collide.
//!
//! **Stiffness hourglass control** (`method.hourglass_stiffness = α`, off by default;
//! Ganzenmüller, CMAME 286 (2015) 87, there in total-Lagrangian SPH). The stress
//! divergence does not see particle-scale displacement modes that leave the velocity
//! gradient unchanged (zigzag/hourglass modes); the control gives them an elastic stiffness.
//! With the reference (initial) positions `X`, every particle gets the deformation gradient
//! that best maps its bonded neighbours' reference offsets onto their current ones,
//!
//! ```text
//! F_i = [Σ_j w_ij (x_j − x_i) ⊗ (X_j − X_i)] [Σ_j w_ij (X_j − X_i) ⊗ (X_j − X_i)]⁻¹,
//! w_ij = V_j (−∂W/∂r)(|X_ij|)/|X_ij|     (the corrected reference kernel gradient of TLSPH)
//! ```
//!
//! and a bonded pair the error of the affine prediction along the pair line,
//! `δ = ((F_i + F_j) X_ij − 2 x_ij)·e` (positive when the pair is shorter than its two
//! deformation gradients predict). The pair force on i is `f_i = −½ α V_i V_j W(|X_ij|) E δ
//! /|X_ij|² e` (E Young's modulus from the bulk and shear moduli), added to the contact
//! traction as `−¼ α E W(|X_ij|) δ/|X_ij|² e`: it depends on positions only (a spring, not a
//! damper), it is antisymmetric (momentum kept), and the pair's energy equation books its
//! work like the stress work (total energy kept; the hourglass energy sits in `e`). Only
//! bonded (uncut) pairs of two intact materials with strength take part, so a free contact,
//! a crack or a fluid is not held together; the signal speed of such pairs grows by
//! `√(1 + α/4)` (a 1D zigzag estimate puts the spring's extra frequency² at ≈ 0.1 α of the
//! elastic one; measured on the rubber rings at α = 20: the same record as with `√(1 + α)`).
//! The springs measure from the initial positions with the elastic modulus, so they also
//! resist plastic flow: meant for elastic bodies (a Taylor bar at α = 20 keeps a foot 35 %
//! too small; BENCHMARKS). It needs reference positions in the solid block (recorded at the
//! start only when the scene enables it; they migrate with the particle). `F_i` sums over
//! own and halo pairs, so it is computed in the pre-pass (before the force pass, like the
//! second-order gradients): a cell actor sends its halo members' `F` with their gradients,
//! and their reference positions with the full halo of a rebuild. Periodic axes are refused
//! (a particle wrapped across the box would need its reference position wrapped with it).

use super::{MaterialTable, PairScheme, PairSide, pair_geometry_of, scheme_gradient};
use crate::halo::Halo;
use crate::kernel::Kernel;
use crate::store::Particles;
use crate::{Matrix, Vector};

/// The rates of one solid pair, per unit partner mass (see the module docs).
struct SolidRates<const D: usize> {
    acc: Vector<D>,
    de_i: f64,
    de_j: f64,
    drho_i: f64,
    drho_j: f64,
    /// `2 (v* − v_i) ⊗ G / ρ_j` (times m_j gives the contribution to (∇v)_i).
    lv_i: Matrix<D>,
    /// `2 (v* − v_j) ⊗ (−G) / ρ_i`.
    lv_j: Matrix<D>,
    vsig: f64,
}

/// Monaghan's artificial stress tensor of a particle: in the principal frame of its in-plane
/// Cauchy stress `σ = S − p I`, `R_a = −ε σ_a / ρ²` for the tensile principal stresses
/// (`σ_a > 0`), 0 otherwise (Monaghan, JCP 159 (2000) 290, eq. 3.6; Gray, Monaghan & Swift,
/// CMAME 190 (2001) 6641, eqs. 4.5–4.7).
fn artificial_stress<const D: usize>(s: &Matrix<D>, p: f64, rho: f64, eps: f64, failed: bool) -> Matrix<D> {
    if failed {
        return Matrix::zeros();
    }
    let sigma = s - Matrix::<D>::identity() * p;
    // in 3×3 (zeros beyond D: their eigenvalue 0 adds nothing), then the D×D block back
    let eig = nalgebra::SymmetricEigen::new(crate::strength::embed_velocity_gradient::<D>(&sigma));
    let r = eig
        .eigenvalues
        .map(|l| if l > 0.0 { -eps * l / (rho * rho) } else { 0.0 });
    let full = eig.eigenvectors * nalgebra::Matrix3::from_diagonal(&r) * eig.eigenvectors.transpose();
    crate::strength::in_plane_block::<D>(&full)
}

/// `eᵀ S e`.
#[inline(always)]
fn normal_component<const D: usize>(s: &Matrix<D>, e: &Vector<D>) -> f64 {
    (s * e).dot(e)
}

/// The pair's rates; `None` when the pair does not interact (cut and in tension).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn solid_pair<const D: usize, S: PairScheme<D>>(
    scheme: &S,
    mut si: PairSide<D>,
    mut sj: PairSide<D>,
    s_i: &Matrix<D>,
    s_j: &Matrix<D>,
    cut: bool,
    dx: &Vector<D>,
    r: f64,
    inv_r: f64,
    g: &Vector<D>,
    art: Option<Matrix<D>>,
    hourglass: Option<(Vector<D>, f64)>,
) -> Option<SolidRates<D>> {
    let e = dx * (-inv_r);
    // both sides present the pair-averaged deviatoric normal stress (see the module docs)
    let s_bar = (s_i + s_j) * 0.5;
    let sn_bar = normal_component(&s_bar, &e);
    si.p -= sn_bar;
    sj.p -= sn_bar;
    let contact = scheme.contact(&si, &sj, &e, r)?;
    if cut && contact.p < 0.0 {
        return None;
    }
    let inv_rho_ij = 1.0 / (si.rho * sj.rho);
    // σ* G with σ* = S̄ − (P* + eᵀS̄e) I; a cut pair carries the normal contact stress only
    let mut traction = if cut {
        g * (-contact.p)
    } else {
        s_bar * g - g * (contact.p + sn_bar)
    };
    // artificial stress as part of the contact stress: σ*_art = ρ_i ρ_j/2 · f^n (R_i + R_j)
    if let (Some(a), false) = (art, cut) {
        traction += a * g * (0.5 * si.rho * sj.rho);
    }
    // stiffness hourglass control (bonded pairs only; the caller passes None for cut pairs)
    let mut vsig = contact.vsig;
    if let Some((t_hg, speedup)) = hourglass {
        traction += t_hg;
        vsig *= speedup;
    }
    let force = traction * (2.0 * inv_rho_ij);
    let v_bar = (si.v + sj.v) * 0.5;
    let v_star = e * contact.u + (v_bar - e * v_bar.dot(&e));
    let (dvi, dvj) = (si.v - v_star, sj.v - v_star);
    let (wi, wj) = (dvi.dot(g), -dvj.dot(g));
    Some(SolidRates {
        acc: force,
        de_i: -dvi.dot(&force),
        de_j: dvj.dot(&force),
        drho_i: 2.0 * wi * si.rho * si.rho * inv_rho_ij,
        drho_j: 2.0 * wj * sj.rho * sj.rho * inv_rho_ij,
        lv_i: (-dvi) * g.transpose() * (2.0 / sj.rho),
        lv_j: dvj * g.transpose() * (2.0 / si.rho),
        vsig,
    })
}

/// `f^n` with `f = W(r, h)/W(Δp, h)`, n = 4.
#[inline(always)]
fn art_factor<K: Kernel>(kernel: &K, mats: &MaterialTable, r: f64, h: f64) -> f64 {
    let w_dp = kernel.w::<1>(mats.artificial_stress_dp, h);
    if w_dp <= 0.0 {
        return 0.0;
    }
    let f = kernel.w::<1>(r, h) / w_dp;
    (f * f) * (f * f)
}

/// How the pair of materials `mi`, `mj` at densities `ri`, `rj` and pressures `pi`, `pj` is
/// bonded: `(cut, rule)` with `cut` when a free contact or the pair-density rule opens it, and
/// `rule = Some(broken)` when the pair-density rule judges it (either material declares it, no
/// free contact), which is what the rule's bond counters count. The rule breaks a bond whose
/// mean density is below the critical one *in tension* (mean pressure < 0): a bond fails by
/// being pulled apart, so hot matter expanded below the cold critical density while its
/// pressure is still positive (an exploding wire) stays one body.
#[inline(always)]
fn pair_bond(
    mats: &MaterialTable,
    mi: usize,
    mj: usize,
    (ri, pi): (f64, f64),
    (rj, pj): (f64, f64),
) -> (bool, Option<bool>) {
    if mi != mj && (mats.free_contact[mi] || mats.free_contact[mj]) {
        return (true, None);
    }
    let crit = mats.break_density[mi].max(mats.break_density[mj]);
    if crit > 0.0 {
        let broken = 0.5 * (ri + rj) < crit && pi + pj < 0.0;
        (broken, Some(broken))
    } else {
        (false, None)
    }
}

/// Whether a free contact or the pair-density rule opens the pair (see [`pair_bond`]).
#[inline(always)]
fn bond_broken(mats: &MaterialTable, mi: usize, mj: usize, i: (f64, f64), j: (f64, f64)) -> bool {
    pair_bond(mats, mi, mj, i, j).0
}

/// Sizes the bond counters of a scene with the pair-density rule (a no-op otherwise).
fn size_bond_counters<const D: usize>(mats: &MaterialTable, sf: &mut crate::store::SolidFields<D>, n: usize) {
    if mats.break_density.iter().any(|&c| c > 0.0) && sf.bonds.len() != n {
        sf.bonds.resize(n, [0, 0]);
    }
}

/// The side a solid particle presents: pressure `max(p, 0)` once failed.
#[inline(always)]
fn failed_side<const D: usize>(mut side: PairSide<D>, failed: bool) -> PairSide<D> {
    if failed {
        side.p = side.p.max(0.0);
    }
    side
}

/// Whether the pair takes part in the hourglass control: bonded (not cut) and both materials
/// have a hourglass modulus (intact solids with strength).
#[inline(always)]
fn hourglass_bonded(mats: &MaterialTable, cut: bool, mi: usize, mj: usize) -> bool {
    !cut && mats.hourglass_modulus[mi] > 0.0 && mats.hourglass_modulus[mj] > 0.0
}

/// One bonded pair's terms of the deformation-gradient fit, `k x_ij X_ijᵀ` and `k X_ij X_ijᵀ`
/// with `k = −W'(|X_ij|)/|X_ij|` (`x_ij`, `X_ij`: current and reference separations, j minus
/// i); `None` outside the kernel's support.
#[inline(always)]
fn fit_terms<const D: usize, K: Kernel>(
    kernel: &K,
    dx: &Vector<D>,
    dx_ref: &Vector<D>,
    h_ij: f64,
) -> Option<(Matrix<D>, Matrix<D>)> {
    let r_ref = dx_ref.norm();
    if !(r_ref > 0.0 && r_ref < K::SUPPORT * h_ij) {
        return None;
    }
    let k = -kernel.dw::<D>(r_ref, h_ij) / r_ref;
    Some((dx * dx_ref.transpose() * k, dx_ref * dx_ref.transpose() * k))
}

/// The smoothing lengths the deformation-gradient fit weights with: the pairs' own (`None`),
/// or, for the anisotropic stretch-following kernel, the density-sized `η (m/ρ)^{1/D}`, so
/// that the fitted F does not depend on the kernel it shapes. (A fit over the stretched
/// support fed the stretch back into F: at η = 1.2 a one-cell run and the single-cell driver
/// then drifted apart at the foot's rim, by a factor of about 10³ every 2.5 µs; with this
/// fit they agree bitwise. BENCHMARKS, "Taylor bar", session 21.)
fn fit_lengths<const D: usize>(mats: &MaterialTable, m: &[f64], rho: &[f64]) -> Option<Vec<f64>> {
    (mats.fit_eta > 0.0).then(|| {
        m.iter()
            .zip(rho)
            .map(|(&m, &rho)| mats.fit_eta * crate::kernel::particle_size::<D>(m / rho))
            .collect()
    })
}

/// Hourglass pre-pass over own pairs: starts the sums of the deformation-gradient fit (see the
/// module docs), `A_i = Σ_j V_j k_ij x_ij X_ijᵀ` and `B_i = Σ_j V_j k_ij X_ij X_ijᵀ` over the
/// bonded pairs (both sides). No-op unless the hourglass control is on and the store carries
/// reference positions.
pub(crate) fn hourglass_prepass_own<const D: usize, K: Kernel>(
    kernel: &K,
    mats: &MaterialTable,
    parts: &mut Particles<D>,
    pairs: &[[u32; 2]],
) {
    let n = parts.len();
    let Some(sf) = parts.solid.as_mut() else {
        return;
    };
    sf.hg_sums.clear();
    sf.f_def.clear();
    if !mats.needs_deformation_gradient() || sf.x_ref.len() != n {
        return;
    }
    sf.hg_sums.resize(n, (Matrix::<D>::zeros(), Matrix::<D>::zeros()));
    let fit_h = fit_lengths::<D>(mats, &parts.m, &parts.rho);
    let h = fit_h.as_deref().unwrap_or(&parts.h);
    for &[i, j] in pairs {
        let (i, j) = (i as usize, j as usize);
        let (mi, mj) = (parts.material[i] as usize, parts.material[j] as usize);
        let cut = sf.failed[i]
            || sf.failed[j]
            || bond_broken(mats, mi, mj, (parts.rho[i], parts.p[i]), (parts.rho[j], parts.p[j]));
        if !hourglass_bonded(mats, cut, mi, mj) {
            continue;
        }
        let dx_ref = sf.x_ref[j] - sf.x_ref[i];
        let h_ij = 0.5 * (h[i] + h[j]);
        let Some((outer_x, outer_r)) = fit_terms(kernel, &(parts.x[j] - parts.x[i]), &dx_ref, h_ij) else {
            continue;
        };
        let (vi, vj) = (parts.m[i] / parts.rho[i], parts.m[j] / parts.rho[j]);
        sf.hg_sums[i].0 += outer_x * vj;
        sf.hg_sums[i].1 += outer_r * vj;
        sf.hg_sums[j].0 += outer_x * vi;
        sf.hg_sums[j].1 += outer_r * vi;
    }
}

/// Hourglass pre-pass over own–halo pairs (own side only): adds the halo's bonded
/// neighbours to the sums of [`hourglass_prepass_own`]. The halo must carry reference
/// positions; a halo without them (hourglass off) adds nothing.
pub(crate) fn hourglass_prepass_halo<const D: usize, K: Kernel>(
    kernel: &K,
    mats: &MaterialTable,
    parts: &mut Particles<D>,
    halo: &Halo<D>,
    pairs: &[[u32; 2]],
) {
    let n = parts.len();
    let Some(sf) = parts.solid.as_mut() else {
        return;
    };
    if sf.hg_sums.len() != n || halo.x_ref.len() != halo.len() {
        return;
    }
    let fit_own = fit_lengths::<D>(mats, &parts.m, &parts.rho);
    let fit_halo = fit_lengths::<D>(mats, &halo.m, &halo.rho);
    let (h_own, h_halo) = (
        fit_own.as_deref().unwrap_or(&parts.h),
        fit_halo.as_deref().unwrap_or(&halo.h),
    );
    for &[i, k] in pairs {
        let (i, k) = (i as usize, k as usize);
        let (mi, mk) = (parts.material[i] as usize, halo.material[k] as usize);
        let failed_k = halo.failed.get(k).copied().unwrap_or(false);
        let cut =
            sf.failed[i] || failed_k || bond_broken(mats, mi, mk, (parts.rho[i], parts.p[i]), (halo.rho[k], halo.p[k]));
        if !hourglass_bonded(mats, cut, mi, mk) {
            continue;
        }
        let dx_ref = halo.x_ref[k] - sf.x_ref[i];
        let h_ij = 0.5 * (h_own[i] + h_halo[k]);
        let Some((outer_x, outer_r)) = fit_terms(kernel, &(halo.x[k] - parts.x[i]), &dx_ref, h_ij) else {
            continue;
        };
        let vk = halo.m[k] / halo.rho[k];
        sf.hg_sums[i].0 += outer_x * vk;
        sf.hg_sums[i].1 += outer_r * vk;
    }
}

/// Ends the hourglass pre-pass: `F_i = A_i B_i⁻¹`, `None` for a particle whose bonded
/// reference neighbourhood does not span D dimensions (det B small against |B|^D).
pub(crate) fn hourglass_finish<const D: usize>(parts: &mut Particles<D>) {
    let Some(sf) = parts.solid.as_mut() else {
        return;
    };
    sf.f_def = sf
        .hg_sums
        .iter()
        .map(|(a, b)| {
            let (det, inv) = super::det_and_inverse(b);
            let scale = b.norm().powi(D as i32);
            (scale > 0.0 && det.abs() > 1e-6 * scale).then(|| a * inv)
        })
        .collect();
}

/// The stretch factor `s = min(cap, max(1, λ_max / J^{1/D}))` of a deformation gradient `F`:
/// λ_max its largest singular value, J = |det F|. `s` is 1 for any rotation or uniform
/// dilatation, and the largest isochoric stretch otherwise.
pub(crate) fn stretch_factor<const D: usize>(f: &Matrix<D>, cap: f64) -> f64 {
    let c = crate::strength::embed_velocity_gradient::<D>(&(f.transpose() * f));
    // FᵀF padded to 3×3 with zeros: its D largest eigenvalues are FᵀF's
    let lambda_max = nalgebra::SymmetricEigen::new(c).eigenvalues.max().max(0.0).sqrt();
    let j = super::det_and_inverse(f).0.abs();
    if !(j > 0.0 && lambda_max.is_finite()) {
        return 1.0;
    }
    (lambda_max / j.powf(1.0 / D as f64)).clamp(1.0, cap)
}

/// The clamped stretch tensor `T = Σ_k min(cap, max(1, ν_k)) n_k n_kᵀ` of a deformation
/// gradient `F`: `ν_k² J^{2/D}` and `n_k` the eigenvalues and eigenvectors of the left
/// Cauchy–Green tensor `F Fᵀ` (so `n_k` are the principal directions in the current
/// configuration), J = |det F|. The anisotropic kernel of a particle is the ellipsoid
/// `η (m/ρ)^{1/D} T`: it widens along the directions the body is stretched in (by the
/// isochoric stretch, up to the cap) and keeps the density-sized axis along the others, so a
/// squeezed direction keeps its resolution. `T = I` for rotations and uniform dilatations;
/// its largest eigenvalue is [`stretch_factor`]'s `s`.
pub(crate) fn stretch_tensor<const D: usize>(f: &Matrix<D>, cap: f64) -> Matrix<D> {
    let j = super::det_and_inverse(f).0.abs();
    if !(j > 0.0 && j.is_finite()) {
        return Matrix::identity();
    }
    let jd = j.powf(1.0 / D as f64);
    // F Fᵀ padded to 3×3 with zeros: the padded axis has eigenvalue 0, so its clamped factor
    // 1 lands outside the D×D block
    let eig = nalgebra::SymmetricEigen::new(crate::strength::embed_velocity_gradient::<D>(&(f * f.transpose())));
    if !eig.eigenvalues.iter().all(|l| l.is_finite()) {
        return Matrix::identity();
    }
    let t = eig.eigenvalues.map(|l| (l.max(0.0).sqrt() / jd).clamp(1.0, cap));
    let full = eig.eigenvectors * nalgebra::Matrix3::from_diagonal(&t) * eig.eigenvectors.transpose();
    let mut block = crate::strength::in_plane_block::<D>(&full);
    // exactly symmetric, so the pair tensors are too
    block = (block + block.transpose()) * 0.5;
    block
}

/// Updates each solid particle's stretch factor (and, for the anisotropic kernel, its stretch
/// tensor) from the deformation gradient of this step's pre-pass (particles without one keep
/// theirs); the next [`crate::stepper::Stepper::update_state`] scales the smoothing length (and
/// the kernel tensor) by it. No-op unless the store carries the factors.
pub(crate) fn stretch_update<const D: usize>(parts: &mut Particles<D>, cap: f64) {
    let Some(sf) = parts.solid.as_mut() else {
        return;
    };
    if sf.stretch.len() != sf.f_def.len() {
        return;
    }
    for (s, f) in sf.stretch.iter_mut().zip(&sf.f_def) {
        if let Some(f) = f {
            *s = stretch_factor(f, cap);
        }
    }
    if sf.stretch_tensor.len() == sf.f_def.len() {
        for (t, f) in sf.stretch_tensor.iter_mut().zip(&sf.f_def) {
            if let Some(f) = f {
                *t = stretch_tensor(f, cap);
            }
        }
    }
}

/// The hourglass traction of a bonded pair and its signal-speed factor, `None` when either
/// particle has no deformation gradient. `dx = x_i − x_j`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn hourglass_traction<const D: usize, K: Kernel>(
    kernel: &K,
    mats: &MaterialTable,
    f_i: Option<&Matrix<D>>,
    f_j: Option<&Matrix<D>>,
    dx_ref: &Vector<D>,
    dx: &Vector<D>,
    inv_r: f64,
    h_ij: f64,
    modulus: f64,
) -> Option<(Vector<D>, f64)> {
    let (f_i, f_j) = (f_i?, f_j?);
    let r_ref2 = dx_ref.norm_squared();
    if r_ref2 == 0.0 {
        return None;
    }
    let w = kernel.w::<D>(r_ref2.sqrt(), h_ij);
    if w <= 0.0 {
        return None;
    }
    let e = dx * (-inv_r);
    // δ = ((F_i + F_j) X_ij − 2 x_ij)·e, x_ij = x_j − x_i = −dx
    let delta = ((f_i + f_j) * dx_ref + dx * 2.0).dot(&e);
    let alpha = mats.hourglass_stiffness;
    Some((
        e * (-0.25 * alpha * modulus * w * delta / r_ref2),
        (1.0 + 0.25 * alpha).sqrt(),
    ))
}

/// Force pass over own–own pairs of a solid scene (both sides updated).
pub(super) fn forces_own_solid<const D: usize, K: Kernel, S: PairScheme<D>>(
    kernel: &K,
    scheme: &S,
    mats: &MaterialTable,
    parts: &mut Particles<D>,
    pairs: &[[u32; 2]],
) -> usize {
    let Some(mut sf) = parts.solid.take() else {
        return 0;
    };
    size_bond_counters(mats, &mut sf, parts.x.len());
    let counting = !sf.bonds.is_empty();
    let s2: Vec<Matrix<D>> = sf.s.iter().map(crate::strength::in_plane_block::<D>).collect();
    let eps = mats.artificial_stress;
    let art_r: Vec<Matrix<D>> = if eps > 0.0 {
        (0..s2.len())
            .map(|i| artificial_stress(&s2[i], parts.p[i], parts.rho[i], eps, sf.failed[i]))
            .collect()
    } else {
        Vec::new()
    };
    // the deformation gradients come from the pre-pass (own and halo pairs), which forms them
    // only for a store that carries reference positions
    let hourglass_on = mats.hourglass_stiffness > 0.0 && sf.f_def.len() == parts.len();
    let kh = crate::store::full_column(&sf.kernel_h, parts.len());
    let mut dvdt = std::mem::take(&mut parts.dvdt);
    let mut drhodt = std::mem::take(&mut parts.drhodt);
    let mut dedt = std::mem::take(&mut parts.dedt);
    let mut vsig = std::mem::take(&mut parts.vsig);
    let mut sums = parts.kernel_sums.take();
    let mut count = 0;
    for &[i, j] in pairs {
        let (i, j) = (i as usize, j as usize);
        let tensors = (kh.map(|k| &k[i]), kh.map(|k| &k[j]));
        let Some((dx, r, inv_r, grad_w, h_ij)) =
            pair_geometry_of(kernel, &parts.x[i], &parts.x[j], parts.h[i], parts.h[j], tensors)
        else {
            continue;
        };
        count += 1;
        let art = (eps > 0.0).then(|| (art_r[i] + art_r[j]) * art_factor(kernel, mats, r, h_ij));
        let kc = parts.kcorr.as_deref();
        let g = scheme_gradient(S::CORRECTED, grad_w, kc.map(|l| &l[i]), kc.map(|l| &l[j]));
        let (fi, fj) = (sf.failed[i], sf.failed[j]);
        let (mi_t, mj_t) = (parts.material[i] as usize, parts.material[j] as usize);
        let (bond_cut, rule) = pair_bond(mats, mi_t, mj_t, (parts.rho[i], parts.p[i]), (parts.rho[j], parts.p[j]));
        let cut = fi || fj || bond_cut;
        if counting && let Some(broken) = rule {
            let b = u32::from(broken);
            sf.bonds[i][0] += b;
            sf.bonds[i][1] += 1;
            sf.bonds[j][0] += b;
            sf.bonds[j][1] += 1;
        }
        let si = failed_side(super::own_side(parts, mats, i, S::RECONSTRUCTS), fi);
        let sj = failed_side(super::own_side(parts, mats, j, S::RECONSTRUCTS), fj);
        let hourglass = if hourglass_on && hourglass_bonded(mats, cut, mi_t, mj_t) {
            let modulus = 0.5 * (mats.hourglass_modulus[mi_t] + mats.hourglass_modulus[mj_t]);
            let dx_ref = sf.x_ref[j] - sf.x_ref[i];
            let (f_i, f_j) = (sf.f_def[i].as_ref(), sf.f_def[j].as_ref());
            hourglass_traction(kernel, mats, f_i, f_j, &dx_ref, &dx, inv_r, h_ij, modulus)
        } else {
            None
        };
        // every pair in the support counts in the kernel sums, cut or not (a function of the
        // positions)
        if let Some(ks) = sums.as_mut() {
            let w = kernel.w::<D>(r, h_ij);
            ks.add(i, w, parts.m[j] / parts.rho[j]);
            ks.add(j, w, parts.m[i] / parts.rho[i]);
        }
        let Some(out) = solid_pair(scheme, si, sj, &s2[i], &s2[j], cut, &dx, r, inv_r, &g, art, hourglass) else {
            continue;
        };
        let (mi, mj) = (parts.m[i], parts.m[j]);
        dvdt[i] += out.acc * mj;
        dvdt[j] -= out.acc * mi;
        dedt[i] += out.de_i * mj;
        dedt[j] += out.de_j * mi;
        drhodt[i] += out.drho_i * mj;
        drhodt[j] += out.drho_j * mi;
        sf.lv[i] += out.lv_i * mj;
        sf.lv[j] += out.lv_j * mi;
        vsig[i] = vsig[i].max(out.vsig);
        vsig[j] = vsig[j].max(out.vsig);
    }
    parts.kernel_sums = sums;
    parts.dvdt = dvdt;
    parts.drhodt = drhodt;
    parts.dedt = dedt;
    parts.vsig = vsig;
    parts.solid = Some(sf);
    count
}

/// Force pass over own–halo pairs of a solid scene (own side only).
pub(super) fn forces_halo_solid<const D: usize, K: Kernel, S: PairScheme<D>>(
    kernel: &K,
    scheme: &S,
    mats: &MaterialTable,
    parts: &mut Particles<D>,
    halo: &Halo<D>,
    pairs: &[[u32; 2]],
) -> usize {
    let Some(mut sf) = parts.solid.take() else {
        return 0;
    };
    size_bond_counters(mats, &mut sf, parts.x.len());
    let counting = !sf.bonds.is_empty();
    let mut dvdt = std::mem::take(&mut parts.dvdt);
    let mut drhodt = std::mem::take(&mut parts.drhodt);
    let mut dedt = std::mem::take(&mut parts.dedt);
    let mut vsig = std::mem::take(&mut parts.vsig);
    let zero = Matrix::<D>::zeros();
    let s2: Vec<Matrix<D>> = sf.s.iter().map(crate::strength::in_plane_block::<D>).collect();
    let eps = mats.artificial_stress;
    let (art_own, art_halo): (Vec<Matrix<D>>, Vec<Matrix<D>>) = if eps > 0.0 {
        (
            (0..parts.len())
                .map(|i| artificial_stress(&s2[i], parts.p[i], parts.rho[i], eps, sf.failed[i]))
                .collect(),
            (0..halo.len())
                .map(|k| {
                    let s = halo.s.get(k).copied().unwrap_or(zero);
                    let failed = halo.failed.get(k).copied().unwrap_or(false);
                    artificial_stress(&s, halo.p[k], halo.rho[k], eps, failed)
                })
                .collect(),
        )
    } else {
        (Vec::new(), Vec::new())
    };
    let hourglass_on = mats.hourglass_stiffness > 0.0
        && sf.f_def.len() == parts.len()
        && halo.x_ref.len() == halo.len()
        && halo.f_def.len() == halo.len();
    let kh = crate::store::full_column(&sf.kernel_h, parts.len());
    let mut sums = parts.kernel_sums.take();
    let mut count = 0;
    for &[i, k] in pairs {
        let (i, k) = (i as usize, k as usize);
        let tensors = (kh.map(|t| &t[i]), halo.kernel_h.get(k));
        let Some((dx, r, inv_r, grad_w, h_ij)) =
            pair_geometry_of(kernel, &parts.x[i], &halo.x[k], parts.h[i], halo.h[k], tensors)
        else {
            continue;
        };
        count += 1;
        let art = (eps > 0.0).then(|| (art_own[i] + art_halo[k]) * art_factor(kernel, mats, r, h_ij));
        let g = scheme_gradient(
            S::CORRECTED,
            grad_w,
            parts.kcorr.as_deref().map(|l| &l[i]),
            halo.kcorr.get(k),
        );
        let fi = sf.failed[i];
        let fk = halo.failed.get(k).copied().unwrap_or(false);
        let (mi_t, mk_t) = (parts.material[i] as usize, halo.material[k] as usize);
        let (bond_cut, rule) = pair_bond(mats, mi_t, mk_t, (parts.rho[i], parts.p[i]), (halo.rho[k], halo.p[k]));
        let cut = fi || fk || bond_cut;
        if counting && let Some(broken) = rule {
            sf.bonds[i][0] += u32::from(broken);
            sf.bonds[i][1] += 1;
        }
        let si = failed_side(super::own_side(parts, mats, i, S::RECONSTRUCTS), fi);
        let sk = failed_side(super::halo_side(halo, mats, k, S::RECONSTRUCTS), fk);
        let s_k = halo.s.get(k).unwrap_or(&zero);
        let hourglass = if hourglass_on && hourglass_bonded(mats, cut, mi_t, mk_t) {
            let modulus = 0.5 * (mats.hourglass_modulus[mi_t] + mats.hourglass_modulus[mk_t]);
            let dx_ref = halo.x_ref[k] - sf.x_ref[i];
            let (f_i, f_k) = (sf.f_def[i].as_ref(), halo.f_def[k].as_ref());
            hourglass_traction(kernel, mats, f_i, f_k, &dx_ref, &dx, inv_r, h_ij, modulus)
        } else {
            None
        };
        if let Some(ks) = sums.as_mut() {
            let w = kernel.w::<D>(r, h_ij);
            ks.add(i, w, halo.m[k] / halo.rho[k]);
        }
        let Some(out) = solid_pair(scheme, si, sk, &s2[i], s_k, cut, &dx, r, inv_r, &g, art, hourglass) else {
            continue;
        };
        let mk = halo.m[k];
        dvdt[i] += out.acc * mk;
        dedt[i] += out.de_i * mk;
        drhodt[i] += out.drho_i * mk;
        sf.lv[i] += out.lv_i * mk;
        vsig[i] = vsig[i].max(out.vsig);
    }
    parts.kernel_sums = sums;
    parts.dvdt = dvdt;
    parts.drhodt = drhodt;
    parts.dedt = dedt;
    parts.vsig = vsig;
    parts.solid = Some(sf);
    count
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stretch_tensor_widens_only_the_stretched_directions() {
        let rot = nalgebra::Rotation3::from_euler_angles(0.4, 0.2, -0.9).into_inner();
        let id = Matrix::<3>::identity();
        assert!((stretch_tensor(&rot, 3.0) - id).norm() < 1e-12);
        assert!((stretch_tensor(&(rot * 1.7), 3.0) - id).norm() < 1e-12);
        // the foot of a Taylor bar: stretched 2.2x along the hoop (the current configuration's
        // direction q = R e1), squeezed along the axis, same volume, then rotated
        let foot = Matrix::<3>::from_diagonal(&Vector::<3>::new(2.2, 1.0, 1.0 / 2.2));
        let f = rot * foot;
        let t = stretch_tensor(&f, 3.0);
        let q = rot * Vector::<3>::x();
        let expected = id + q * q.transpose() * 1.2;
        assert!((t - expected).norm() < 1e-12, "{t}");
        assert!((t.symmetric_eigenvalues().max() - stretch_factor(&f, 3.0)).abs() < 1e-12);
        // capped, and 2D
        assert!((stretch_tensor(&f, 1.5).symmetric_eigenvalues().max() - 1.5).abs() < 1e-12);
        let f2 = Matrix::<2>::new(2.0, 0.0, 0.0, 0.5);
        let t2 = stretch_tensor(&f2, 3.0);
        assert!((t2 - Matrix::<2>::new(2.0, 0.0, 0.0, 1.0)).norm() < 1e-12, "{t2}");
    }

    #[test]
    fn stretch_factor_is_one_for_rotations_and_dilatations_and_the_isochoric_stretch_otherwise() {
        let (c, s) = (0.6_f64, 0.8_f64);
        let rot = Matrix::<3>::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
        assert!((stretch_factor(&rot, 3.0) - 1.0).abs() < 1e-12);
        assert!((stretch_factor(&(rot * 1.7), 3.0) - 1.0).abs() < 1e-12);
        // the foot of a Taylor bar: hoop stretched 2.2x, squeezed along the axis, same volume
        let foot = Matrix::<3>::from_diagonal(&Vector::<3>::new(1.0 / 2.2, 1.0, 2.2));
        assert!((stretch_factor(&(rot * foot), 3.0) - 2.2).abs() < 1e-12);
        assert_eq!(stretch_factor(&foot, 1.5), 1.5);
        // a volume change does not count: twice the volume, stretched along one axis only
        let uni = Matrix::<3>::from_diagonal(&Vector::<3>::new(2.0, 1.0, 1.0));
        assert!((stretch_factor(&uni, 3.0) - 2.0 / 2.0_f64.cbrt()).abs() < 1e-12);
        // a pure compression along one axis stretches nothing, relative to the volume: the
        // two free axes are the largest stretch
        let squeeze = Matrix::<2>::from_diagonal(&Vector::<2>::new(0.5, 1.0));
        assert!((stretch_factor(&squeeze, 3.0) - 1.0 / 0.5_f64.sqrt()).abs() < 1e-12);
        // a degenerate fit leaves the kernel alone
        assert_eq!(stretch_factor(&Matrix::<3>::zeros(), 3.0), 1.0);
    }
}
