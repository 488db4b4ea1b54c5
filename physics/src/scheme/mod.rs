//! Pair interactions: the heart of the method.
//!
//! A scheme turns the states of a pair (i, j) into rates for both particles. Two schemes:
//! * [`Csph`] — contact SPH (Parshikov & Medin, J. Comput. Phys. 180 (2002) 358): a 1D
//!   Riemann problem on the pair line supplies the contact pressure `p*` and velocity `u*`,
//!   which replace the pair averages; no artificial viscosity. First order, or second order
//!   with a limited reconstruction of the left/right states at the pair midpoint.
//! * [`ClassicSph`] — the standard symmetric form with Monaghan's artificial viscosity
//!   (Monaghan, Annu. Rev. Astron. Astrophys. 30 (1992) 543), the baseline.
//!
//! Conventions: `dx = x_i − x_j`, `r = |dx|`, `e = −dx/r` is the unit vector from i to j,
//! `∂W/∂r ≤ 0` is evaluated at the pair-averaged smoothing length `h_ij = (h_i + h_j)/2`,
//! so `∇_i W_ij = (dx/r) ∂W/∂r = −∇_j W_ji` and every pair exchange is antisymmetric:
//! momentum and total energy are conserved by each pair to round-off.
//!
//! The loops take **which particles to update** and **where their neighbours live**: own–own
//! pairs update both sides ([`forces_own`]), own–halo pairs update the own side only
//! ([`forces_halo`]), so a cell computes its own pairs while its halo is in flight.

mod classic_sph;
mod csph;
mod reconstruct;
pub(crate) mod solid;

pub use classic_sph::ClassicSph;
pub use csph::Csph;
pub use reconstruct::Limiter;

use crate::halo::Halo;
use crate::kernel::Kernel;
use crate::store::Particles;
use crate::{Matrix, Vector};

/// Per-material constants the pair loop reads (indexed by the particles' material id).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MaterialTable {
    /// Contact-pressure floor (0 for a gas, which cannot pull).
    pub p_min: Vec<f64>,
    /// Shock slope `A` for the shock impedance.
    pub shock_slope: Vec<f64>,
    /// Pair-density fracture threshold `f_c ρ_ref` of the material (0: no pair rule). A pair
    /// whose mean density `(ρ_i + ρ_j)/2` is below the larger threshold of its two materials
    /// no longer carries tension (solid scenes only).
    pub break_density: Vec<f64>,
    /// Whether the material's interfaces with other materials are free contacts (no tension,
    /// no shear across them; solid scenes only).
    pub free_contact: Vec<bool>,
    /// Monaghan's artificial stress coefficient ε (0: off; solid scenes only): pairs get
    /// `f^n (R_i + R_j)` with `R = −ε σ_tension/ρ²` in the principal frame and
    /// `f = W(r)/W(Δp)`, n = 4 (Monaghan, JCP 159 (2000) 290; Gray, Monaghan & Swift 2001).
    pub artificial_stress: f64,
    /// The initial particle spacing Δp of the artificial stress.
    pub artificial_stress_dp: f64,
    /// Stiffness hourglass-control coefficient α (0: off; solid scenes only): bonded pairs of
    /// intact solids resist the part of their relative displacement (from the reference
    /// positions) that the particles' deformation gradients do not predict (Ganzenmüller,
    /// CMAME 286 (2015) 87; see `solid.rs`).
    pub hourglass_stiffness: f64,
    /// Young's modulus `E = 9KG/(3K + G)` of each material for the hourglass control (0 for
    /// materials without strength: they get none). Also marks the materials whose bonded pairs
    /// enter the deformation-gradient fit of the stretch-following smoothing length.
    pub hourglass_modulus: Vec<f64>,
    /// Cap of the stretch-following smoothing length (≤ 1: off; solid scenes only): a particle
    /// of a solid with strength gets `h = η (m/ρ)^{1/D} · s`, `s = min(cap, max(1, λ_max /
    /// J^{1/D}))` from the largest principal stretch λ_max and the volume ratio J of its
    /// deformation gradient (see `solid.rs`).
    pub stretch_h_cap: f64,
    /// Whether the stretch-following kernel is anisotropic (an ellipsoid with the principal
    /// axes `η (m/ρ)^{1/D} · min(cap, max(1, ν_k))`, ν_k the isochoric principal stretches)
    /// instead of a sphere of the largest of them (see `solid.rs`).
    pub stretch_anisotropic: bool,
    /// η of the density-sized smoothing length the deformation-gradient fit weights with
    /// (0: the pairs' own smoothing lengths; set for the anisotropic kernel).
    pub fit_eta: f64,
    /// Whether the force pass accumulates the kernel sums of the kernel-sum density update
    /// ([`crate::density`]) into [`Particles::kernel_sums`].
    pub kernel_sums: bool,
}

impl MaterialTable {
    /// The table of a list of equations of state.
    pub fn of(eos: &[crate::eos::EosModel]) -> Self {
        use crate::eos::Eos;
        MaterialTable {
            p_min: eos.iter().map(|m| m.min_pressure()).collect(),
            shock_slope: eos.iter().map(|m| m.shock_slope()).collect(),
            break_density: vec![0.0; eos.len()],
            free_contact: vec![false; eos.len()],
            artificial_stress: 0.0,
            artificial_stress_dp: 0.0,
            hourglass_stiffness: 0.0,
            hourglass_modulus: vec![0.0; eos.len()],
            stretch_h_cap: 1.0,
            stretch_anisotropic: false,
            fit_eta: 0.0,
            kernel_sums: false,
        }
    }

    /// Whether the pre-pass fits each solid particle's deformation gradient (the hourglass
    /// control's springs, or the stretch-following smoothing length).
    pub fn needs_deformation_gradient(&self) -> bool {
        self.hourglass_stiffness > 0.0 || self.stretch_h_cap > 1.0
    }
}

/// The state of one side of a pair, gathered from a store or a halo.
#[derive(Clone, Copy, Debug)]
pub struct PairSide<const D: usize> {
    /// Velocity.
    pub v: Vector<D>,
    /// Density.
    pub rho: f64,
    /// Pressure.
    pub p: f64,
    /// Sound speed.
    pub c: f64,
    /// Lowest pressure the material carries (contact pressure floor).
    pub p_min: f64,
    /// Shock slope `A` of the material (shock impedance `ρ (c + A Δu)`).
    pub shock_slope: f64,
    /// ∇ρ (zero unless the scheme needs gradients).
    pub grad_rho: Vector<D>,
    /// ∇p.
    pub grad_p: Vector<D>,
    /// ∇v.
    pub grad_v: Matrix<D>,
}

/// Rates produced by one pair. Partner masses are applied by the loop:
/// `dv_i += m_j acc`, `dv_j −= m_i acc`, `de_i += m_j de_i`, `de_j += m_i de_j`,
/// `dρ_i += m_j drho_i`, `dρ_j += m_i drho_j`.
#[derive(Clone, Copy, Debug)]
pub struct PairRates<const D: usize> {
    /// Acceleration of i per unit mass of j.
    pub acc: Vector<D>,
    /// de_i/dt per unit mass of j.
    pub de_i: f64,
    /// de_j/dt per unit mass of i.
    pub de_j: f64,
    /// dρ_i/dt per unit mass of j.
    pub drho_i: f64,
    /// dρ_j/dt per unit mass of i.
    pub drho_j: f64,
    /// Pair signal speed (CFL).
    pub vsig: f64,
}

/// The contact solution of a pair's Riemann problem along the pair line (solid pairs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairContact {
    /// Contact normal stress as a pressure (compression positive), after the pressure floor.
    pub p: f64,
    /// Contact velocity along `e` (from i to j).
    pub u: f64,
    /// Pair signal speed (CFL).
    pub vsig: f64,
}

/// A pair interaction, monomorphised into the pair loop.
pub trait PairScheme<const D: usize>: Copy + Send + Sync + 'static {
    /// Whether the scheme reconstructs with particle gradients (second order).
    const RECONSTRUCTS: bool;
    /// Whether the scheme uses the kernel-gradient correction `G_ij = ½(L_i + L_j) ∇_i W_ij`.
    const CORRECTED: bool;
    /// Whether a pre-pass over the pairs (gradients and/or correction matrices) must run before
    /// the force pass — and so, in the runtime, a second halo exchange carrying its results.
    const NEEDS_GRADIENTS: bool = Self::RECONSTRUCTS || Self::CORRECTED;
    /// Rates of the pair; `dx = x_i − x_j`, `r = |dx| > 0` and `inv_r = 1/r` (shared so no
    /// scheme divides again), `grad_w` the (corrected when [`Self::CORRECTED`]) kernel
    /// gradient `∇_i W_ij`, antisymmetric in i and j; `h_ij` the pair smoothing length.
    #[allow(clippy::too_many_arguments)]
    fn interact(
        &self,
        i: &PairSide<D>,
        j: &PairSide<D>,
        dx: &Vector<D>,
        r: f64,
        inv_r: f64,
        grad_w: &Vector<D>,
        h_ij: f64,
    ) -> PairRates<D>;
    /// Short name for reports ("csph-acoustic-o2", "sph").
    fn name(&self) -> String;
    /// Whether the scheme supports solids ([`Self::contact`] gives a contact solution).
    const SOLIDS: bool = false;
    /// The contact solution of the pair along the unit vector `e` from i to j, `r` the pair
    /// distance; the sides carry the normal stress (as a pressure) in `p` and the longitudinal
    /// sound speed in `c`. `None` for schemes without a contact solution (no solids).
    #[inline(always)]
    fn contact(&self, _i: &PairSide<D>, _j: &PairSide<D>, _e: &Vector<D>, _r: f64) -> Option<PairContact> {
        None
    }
}

#[inline(always)]
fn own_side<const D: usize>(p: &Particles<D>, mats: &MaterialTable, i: usize, grads: bool) -> PairSide<D> {
    let (grad_rho, grad_p, grad_v) = match (grads, p.grad.as_ref()) {
        (true, Some(g)) => (g.rho[i], g.p[i], g.v[i]),
        _ => (Vector::zeros(), Vector::zeros(), Matrix::zeros()),
    };
    PairSide {
        v: p.v[i],
        rho: p.rho[i],
        p: p.p[i],
        c: p.c[i],
        p_min: mats.p_min[p.material[i] as usize],
        shock_slope: mats.shock_slope[p.material[i] as usize],
        grad_rho,
        grad_p,
        grad_v,
    }
}

#[inline(always)]
fn halo_side<const D: usize>(h: &Halo<D>, mats: &MaterialTable, k: usize, grads: bool) -> PairSide<D> {
    let (grad_rho, grad_p, grad_v) = if grads && k < h.grad_rho.len() {
        (h.grad_rho[k], h.grad_p[k], h.grad_v[k])
    } else {
        (Vector::zeros(), Vector::zeros(), Matrix::zeros())
    };
    PairSide {
        v: h.v[k],
        rho: h.rho[k],
        p: h.p[k],
        c: h.c[k],
        p_min: mats.p_min[h.material[k] as usize],
        shock_slope: mats.shock_slope[h.material[k] as usize],
        grad_rho,
        grad_p,
        grad_v,
    }
}

/// `(x_i − x_j, r², h_ij)` of a pair inside the sphere `S h_ij` (the list may hold pairs up to
/// the skin), `None` outside it or for coincident particles.
#[inline(always)]
fn within_support<const D: usize, K: Kernel>(
    xi: &Vector<D>,
    xj: &Vector<D>,
    hi: f64,
    hj: f64,
) -> Option<(Vector<D>, f64, f64)> {
    let dx = xi - xj;
    let r2 = dx.norm_squared();
    let h_ij = 0.5 * (hi + hj);
    let rc = K::SUPPORT * h_ij;
    if r2 >= rc * rc || r2 == 0.0 {
        return None;
    }
    Some((dx, r2, h_ij))
}

/// Pairs whose separation is inside the kernel support: `(dx, r, 1/r, ∇_i W_ij, h_ij)`.
#[inline(always)]
fn pair_geometry<const D: usize, K: Kernel>(
    kernel: &K,
    xi: &Vector<D>,
    xj: &Vector<D>,
    hi: f64,
    hj: f64,
) -> Option<(Vector<D>, f64, f64, Vector<D>, f64)> {
    let (dx, r2, h_ij) = within_support::<D, K>(xi, xj, hi, hj)?;
    let r = r2.sqrt();
    let inv_r = 1.0 / r;
    Some((dx, r, inv_r, dx * (kernel.dw::<D>(r, h_ij) * inv_r), h_ij))
}

/// [`pair_geometry`] for an anisotropic kernel: the pair's kernel tensor is the mean
/// `H_ij = ½(H_i + H_j)` of the two particles' (symmetric, positive definite, largest
/// eigenvalue their `h`), and with `G = H_ij⁻¹`, `η = G x_ij`, `q = |η|` the kernel is
/// `W_ij = det G · w(q)` and its gradient `∇_i W_ij = det G · w'(q) · Gᵀ η / q` (w the kernel
/// at unit smoothing length; Owen, Villumsen, Shapiro & Martel, ApJS 116 (1998) 155). For
/// `H = h I` this is the spherical kernel; it stays antisymmetric in i and j. The returned
/// `h_ij` is the mean of the largest axes, which bounds the support: `|x_ij| ≤ S h_ij`.
#[inline(always)]
fn pair_geometry_aniso<const D: usize, K: Kernel>(
    kernel: &K,
    xi: &Vector<D>,
    xj: &Vector<D>,
    (hi, hj): (f64, f64),
    (ki, kj): (&Matrix<D>, &Matrix<D>),
) -> Option<(Vector<D>, f64, f64, Vector<D>, f64)> {
    let (dx, r2, h_ij) = within_support::<D, K>(xi, xj, hi, hj)?;
    let (det_h, g) = det_and_inverse(&((ki + kj) * 0.5));
    if det_h.is_nan() || det_h <= 0.0 {
        return None;
    }
    let eta = g * dx;
    let q = eta.norm();
    if q >= K::SUPPORT || q == 0.0 {
        return None;
    }
    let r = r2.sqrt();
    let grad = (g.transpose() * eta) * (kernel.dw::<D>(q, 1.0) / (q * det_h));
    Some((dx, r, 1.0 / r, grad, h_ij))
}

/// [`pair_geometry`], or [`pair_geometry_aniso`] when both sides carry kernel tensors.
#[inline(always)]
fn pair_geometry_of<const D: usize, K: Kernel>(
    kernel: &K,
    xi: &Vector<D>,
    xj: &Vector<D>,
    hi: f64,
    hj: f64,
    tensors: (Option<&Matrix<D>>, Option<&Matrix<D>>),
) -> Option<(Vector<D>, f64, f64, Vector<D>, f64)> {
    match tensors {
        (Some(a), Some(b)) => pair_geometry_aniso(kernel, xi, xj, (hi, hj), (a, b)),
        _ => pair_geometry(kernel, xi, xj, hi, hj),
    }
}

/// The kernel gradient a scheme uses: raw, or corrected with the pair-averaged matrices.
#[inline(always)]
fn scheme_gradient<const D: usize>(
    corrected: bool,
    grad_w: Vector<D>,
    li: Option<&Matrix<D>>,
    lj: Option<&Matrix<D>>,
) -> Vector<D> {
    match (corrected, li, lj) {
        (true, Some(a), Some(b)) => (a + b) * grad_w * 0.5,
        _ => grad_w,
    }
}

/// Force pass over own–own pairs (i < j, both updated). Rates are accumulated (call
/// [`Particles::zero_rates`] first). `mats` holds the per-material constants. Returns the
/// number of pairs inside the kernel support (the pair interactions evaluated).
pub fn forces_own<const D: usize, K: Kernel, S: PairScheme<D>>(
    kernel: &K,
    scheme: &S,
    mats: &MaterialTable,
    parts: &mut Particles<D>,
    pairs: &[[u32; 2]],
) -> usize {
    if parts.solid.is_some() {
        return solid::forces_own_solid(kernel, scheme, mats, parts, pairs);
    }
    let mut dvdt = std::mem::take(&mut parts.dvdt);
    let mut drhodt = std::mem::take(&mut parts.drhodt);
    let mut dedt = std::mem::take(&mut parts.dedt);
    let mut vsig = std::mem::take(&mut parts.vsig);
    let mut sums = parts.kernel_sums.take();
    let mut count = 0;
    for &[i, j] in pairs {
        let (i, j) = (i as usize, j as usize);
        let Some((dx, r, inv_r, grad_w, h_ij)) =
            pair_geometry(kernel, &parts.x[i], &parts.x[j], parts.h[i], parts.h[j])
        else {
            continue;
        };
        count += 1;
        let kc = parts.kcorr.as_deref();
        let g = scheme_gradient(S::CORRECTED, grad_w, kc.map(|l| &l[i]), kc.map(|l| &l[j]));
        let si = own_side(parts, mats, i, S::RECONSTRUCTS);
        let sj = own_side(parts, mats, j, S::RECONSTRUCTS);
        let out = scheme.interact(&si, &sj, &dx, r, inv_r, &g, h_ij);
        let (mi, mj) = (parts.m[i], parts.m[j]);
        dvdt[i] += out.acc * mj;
        dvdt[j] -= out.acc * mi;
        dedt[i] += out.de_i * mj;
        dedt[j] += out.de_j * mi;
        drhodt[i] += out.drho_i * mj;
        drhodt[j] += out.drho_j * mi;
        vsig[i] = vsig[i].max(out.vsig);
        vsig[j] = vsig[j].max(out.vsig);
        // the kernel sums take the spherical kernel at the pair's h whatever the force uses
        if let Some(ks) = sums.as_mut() {
            let w = kernel.w::<D>(r, h_ij);
            ks.add(i, w, mj / parts.rho[j]);
            ks.add(j, w, mi / parts.rho[i]);
        }
    }
    parts.kernel_sums = sums;
    parts.dvdt = dvdt;
    parts.drhodt = drhodt;
    parts.dedt = dedt;
    parts.vsig = vsig;
    count
}

/// Force pass over own–halo pairs `(i, k)`: only the own particle `i` is updated. Returns
/// the number of pairs inside the kernel support.
pub fn forces_halo<const D: usize, K: Kernel, S: PairScheme<D>>(
    kernel: &K,
    scheme: &S,
    mats: &MaterialTable,
    parts: &mut Particles<D>,
    halo: &Halo<D>,
    pairs: &[[u32; 2]],
) -> usize {
    if parts.solid.is_some() {
        return solid::forces_halo_solid(kernel, scheme, mats, parts, halo, pairs);
    }
    let mut dvdt = std::mem::take(&mut parts.dvdt);
    let mut drhodt = std::mem::take(&mut parts.drhodt);
    let mut dedt = std::mem::take(&mut parts.dedt);
    let mut vsig = std::mem::take(&mut parts.vsig);
    let mut sums = parts.kernel_sums.take();
    let mut count = 0;
    for &[i, k] in pairs {
        let (i, k) = (i as usize, k as usize);
        let Some((dx, r, inv_r, grad_w, h_ij)) = pair_geometry(kernel, &parts.x[i], &halo.x[k], parts.h[i], halo.h[k])
        else {
            continue;
        };
        count += 1;
        let g = scheme_gradient(
            S::CORRECTED,
            grad_w,
            parts.kcorr.as_deref().map(|l| &l[i]),
            halo.kcorr.get(k),
        );
        let si = own_side(parts, mats, i, S::RECONSTRUCTS);
        let sk = halo_side(halo, mats, k, S::RECONSTRUCTS);
        let out = scheme.interact(&si, &sk, &dx, r, inv_r, &g, h_ij);
        let mk = halo.m[k];
        dvdt[i] += out.acc * mk;
        dedt[i] += out.de_i * mk;
        drhodt[i] += out.drho_i * mk;
        vsig[i] = vsig[i].max(out.vsig);
        if let Some(ks) = sums.as_mut() {
            let w = kernel.w::<D>(r, h_ij);
            ks.add(i, w, mk / halo.rho[k]);
        }
    }
    parts.kernel_sums = sums;
    parts.dvdt = dvdt;
    parts.drhodt = drhodt;
    parts.dedt = dedt;
    parts.vsig = vsig;
    count
}

/// Pre-pass over own–own pairs: accumulates the raw gradients
/// `Σ_j (m_j/ρ_j)(f_j − f_i) ∇_i W_ij` of ρ, p and v (when `grads`) and the moment matrices
/// `M_i = Σ_j (m_j/ρ_j) ∇_i W_ij ⊗ (x_j − x_i)` (when `corr`; `M = I` for exact gradients of
/// linear fields). Call [`finish_prepass`] once all contributions are in.
pub fn prepass_own<const D: usize, K: Kernel>(
    kernel: &K,
    parts: &mut Particles<D>,
    pairs: &[[u32; 2]],
    grads: bool,
    corr: bool,
) {
    let mut g = parts.grad.take();
    let mut l = parts.kcorr.take();
    let kh = parts.solid.as_ref().and_then(|sf| sf.kernel_tensors());
    for &[i, j] in pairs {
        let (i, j) = (i as usize, j as usize);
        let tensors = (kh.map(|k| &k[i]), kh.map(|k| &k[j]));
        let Some((dx, _, _, grad_w, _)) =
            pair_geometry_of(kernel, &parts.x[i], &parts.x[j], parts.h[i], parts.h[j], tensors)
        else {
            continue;
        };
        let vol_i = parts.m[i] / parts.rho[i];
        let vol_j = parts.m[j] / parts.rho[j];
        if let (true, Some(g)) = (grads, g.as_mut()) {
            let d_rho = parts.rho[j] - parts.rho[i];
            let d_p = parts.p[j] - parts.p[i];
            let dv_outer = (parts.v[j] - parts.v[i]) * grad_w.transpose();
            g.rho[i] += grad_w * (vol_j * d_rho);
            g.rho[j] += grad_w * (vol_i * d_rho);
            g.p[i] += grad_w * (vol_j * d_p);
            g.p[j] += grad_w * (vol_i * d_p);
            g.v[i] += dv_outer * vol_j;
            g.v[j] += dv_outer * vol_i;
        }
        if let (true, Some(l)) = (corr, l.as_mut()) {
            // ∇_j W_ji ⊗ (x_i − x_j) = ∇_i W_ij ⊗ (x_j − x_i): the same outer product
            let outer = grad_w * (-dx).transpose();
            l[i] += outer * vol_j;
            l[j] += outer * vol_i;
        }
    }
    parts.grad = g;
    parts.kcorr = l;
}

/// Pre-pass over own–halo pairs: only the own particle is updated.
pub fn prepass_halo<const D: usize, K: Kernel>(
    kernel: &K,
    parts: &mut Particles<D>,
    halo: &Halo<D>,
    pairs: &[[u32; 2]],
    grads: bool,
    corr: bool,
) {
    let mut g = parts.grad.take();
    let mut l = parts.kcorr.take();
    let kh = parts.solid.as_ref().and_then(|sf| sf.kernel_tensors());
    for &[i, k] in pairs {
        let (i, k) = (i as usize, k as usize);
        let tensors = (kh.map(|t| &t[i]), halo.kernel_h.get(k));
        let Some((dx, _, _, grad_w, _)) =
            pair_geometry_of(kernel, &parts.x[i], &halo.x[k], parts.h[i], halo.h[k], tensors)
        else {
            continue;
        };
        let vol_k = halo.m[k] / halo.rho[k];
        if let (true, Some(g)) = (grads, g.as_mut()) {
            g.rho[i] += grad_w * (vol_k * (halo.rho[k] - parts.rho[i]));
            g.p[i] += grad_w * (vol_k * (halo.p[k] - parts.p[i]));
            g.v[i] += (halo.v[k] - parts.v[i]) * grad_w.transpose() * vol_k;
        }
        if let (true, Some(l)) = (corr, l.as_mut()) {
            l[i] += grad_w * (-dx).transpose() * vol_k;
        }
    }
    parts.grad = g;
    parts.kcorr = l;
}

/// Determinant and inverse (adjugate / det) of a 1×1, 2×2 or 3×3 matrix; the inverse is
/// meaningless when the determinant is 0 (callers weight it out).
#[inline]
fn det_and_inverse<const D: usize>(m: &Matrix<D>) -> (f64, Matrix<D>) {
    let mut inv = Matrix::<D>::zeros();
    match D {
        1 => {
            let d = m[(0, 0)];
            inv[(0, 0)] = 1.0 / d;
            (d, inv)
        }
        2 => {
            let d = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
            let r = 1.0 / d;
            inv[(0, 0)] = m[(1, 1)] * r;
            inv[(0, 1)] = -m[(0, 1)] * r;
            inv[(1, 0)] = -m[(1, 0)] * r;
            inv[(1, 1)] = m[(0, 0)] * r;
            (d, inv)
        }
        _ => {
            let a = |r: usize, c: usize| m[(r, c)];
            let c00 = a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1);
            let c01 = a(1, 2) * a(2, 0) - a(1, 0) * a(2, 2);
            let c02 = a(1, 0) * a(2, 1) - a(1, 1) * a(2, 0);
            let d = a(0, 0) * c00 + a(0, 1) * c01 + a(0, 2) * c02;
            let r = 1.0 / d;
            inv[(0, 0)] = c00 * r;
            inv[(1, 0)] = c01 * r;
            inv[(2, 0)] = c02 * r;
            inv[(0, 1)] = (a(0, 2) * a(2, 1) - a(0, 1) * a(2, 2)) * r;
            inv[(1, 1)] = (a(0, 0) * a(2, 2) - a(0, 2) * a(2, 0)) * r;
            inv[(2, 1)] = (a(0, 1) * a(2, 0) - a(0, 0) * a(2, 1)) * r;
            inv[(0, 2)] = (a(0, 1) * a(1, 2) - a(0, 2) * a(1, 1)) * r;
            inv[(1, 2)] = (a(0, 2) * a(1, 0) - a(0, 0) * a(1, 2)) * r;
            inv[(2, 2)] = (a(0, 0) * a(1, 1) - a(0, 1) * a(1, 0)) * r;
            (d, inv)
        }
    }
}

/// Weight of the correction for a moment matrix with determinant `det`: 1 in the bulk
/// (`det ≈ 1`), falling smoothly to 0 (no correction) for the deficient neighbourhoods of
/// free surfaces and isolated particles, where inverting `M` would amplify noise.
#[inline]
fn correction_weight(det: f64) -> f64 {
    const LOW: f64 = 0.35;
    const HIGH: f64 = 0.7;
    let t = ((det - LOW) / (HIGH - LOW)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Completes the pre-pass: turns the moment matrices into correction matrices
/// `L_i = I + w(det M_i)(M_i⁻¹ − I)` and applies them to the raw gradients (`L_i ∇f`,
/// `∇v L_iᵀ`), so gradients of linear fields are exact in the bulk. Without correction
/// matrices the raw gradients are left as they are.
pub fn finish_prepass<const D: usize>(parts: &mut Particles<D>) {
    let Some(l) = parts.kcorr.as_mut() else {
        return;
    };
    for (i, li) in l.iter_mut().enumerate() {
        let m = *li;
        let (det, inv) = det_and_inverse(&m);
        let w = correction_weight(det);
        *li = if w > 0.0 {
            Matrix::identity() + (inv - Matrix::identity()) * w
        } else {
            Matrix::identity()
        };
        if let Some(g) = parts.grad.as_mut() {
            // raw ∇f = M ∇f_true for linear f, and raw ∇v = (∇v)_true Mᵀ
            g.rho[i] = *li * g.rho[i];
            g.p[i] = *li * g.p[i];
            g.v[i] *= li.transpose();
        }
    }
}

/// Sets the pre-pass accumulators to zero (gradients) and the moment matrices to zero.
pub fn clear_prepass<const D: usize>(parts: &mut Particles<D>, grads: bool, corr: bool) {
    let n = parts.len();
    if grads {
        parts.grad.get_or_insert_with(Default::default).clear(n);
    }
    if corr {
        let l = parts.kcorr.get_or_insert_with(Vec::new);
        l.clear();
        l.resize(n, Matrix::zeros());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_inverse_is_exact() {
        let m3 = Matrix::<3>::new(2.0, 0.3, -0.1, 0.2, 1.5, 0.4, -0.3, 0.1, 0.9);
        let (d, inv) = det_and_inverse(&m3);
        assert!((d - m3.determinant()).abs() < 1e-14);
        // a well-conditioned 3×3: the product is I to a few ulps
        assert!((m3 * inv - Matrix::<3>::identity()).norm() < 1e-14);
        let m2 = Matrix::<2>::new(1.1, 0.2, -0.4, 0.8);
        let (d2, inv2) = det_and_inverse(&m2);
        assert!((d2 - m2.determinant()).abs() < 1e-15);
        assert!((m2 * inv2 - Matrix::<2>::identity()).norm() < 1e-15);
    }

    #[test]
    fn anisotropic_kernel_is_the_spherical_one_for_isotropic_tensors_and_the_gradient_of_its_value() {
        use crate::kernel::CubicSpline;
        let k = CubicSpline;
        let (xi, xj) = (Vector::<3>::new(0.3, -0.2, 0.5), Vector::<3>::new(0.1, 0.4, 0.2));
        let (hi, hj) = (0.5, 0.6);
        let (iso_dx, iso_r, _, iso_g, iso_h) = pair_geometry(&k, &xi, &xj, hi, hj).expect("inside the support");
        let (ti, tj) = (Matrix::<3>::identity() * hi, Matrix::<3>::identity() * hj);
        let (dx, r, _, g, h) = pair_geometry_aniso(&k, &xi, &xj, (hi, hj), (&ti, &tj)).expect("inside");
        assert_eq!((dx, r, h), (iso_dx, iso_r, iso_h));
        assert!((g - iso_g).norm() < 1e-12 * iso_g.norm(), "{g} vs {iso_g}");
        // an ellipsoid: the gradient is that of W = det G · w(|G x|), by central differences,
        // and antisymmetric
        let rot = nalgebra::Rotation3::from_euler_angles(0.3, -0.7, 1.1).into_inner();
        let ti = rot * Matrix::<3>::from_diagonal(&Vector::<3>::new(1.4, 0.5, 0.5)) * rot.transpose();
        let tj = rot * Matrix::<3>::from_diagonal(&Vector::<3>::new(1.2, 0.6, 0.55)) * rot.transpose();
        let w_at = |d: &Vector<3>| {
            let (det_h, gm) = det_and_inverse(&((ti + tj) * 0.5));
            k.w::<3>((gm * d).norm(), 1.0) / det_h
        };
        let (dx, _, _, g, _) = pair_geometry_aniso(&k, &xi, &xj, (1.4, 1.2), (&ti, &tj)).expect("inside");
        let eps = 1e-6;
        for a in 0..3 {
            let mut e = Vector::<3>::zeros();
            e[a] = eps;
            let fd = (w_at(&(dx + e)) - w_at(&(dx - e))) / (2.0 * eps);
            assert!((fd - g[a]).abs() < 1e-6 * g.norm(), "component {a}: {fd} vs {}", g[a]);
        }
        let (_, _, _, g_ji, _) = pair_geometry_aniso(&k, &xj, &xi, (1.2, 1.4), (&tj, &ti)).expect("inside");
        assert!((g + g_ji).norm() < 1e-15 * g.norm());
        // outside the ellipsoid along its short axis, though inside the sphere of its long one
        let short = rot * Vector::<3>::new(0.0, 1.0, 0.0);
        let far = xj + short * 1.3;
        assert!(pair_geometry_aniso(&k, &far, &xj, (1.4, 1.2), (&ti, &tj)).is_none());
        assert!(pair_geometry(&k, &far, &xj, 1.4, 1.2).is_some());
    }

    #[test]
    fn correction_weight_is_smooth_and_bounded() {
        assert_eq!(correction_weight(0.0), 0.0);
        assert_eq!(correction_weight(1.0), 1.0);
        let mut last = 0.0;
        for k in 0..=100 {
            let w = correction_weight(k as f64 / 100.0);
            assert!((0.0..=1.0).contains(&w) && w >= last);
            last = w;
        }
    }
}
