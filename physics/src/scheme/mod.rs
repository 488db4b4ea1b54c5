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
use crate::lanes::{F4, LANES, M4, T4, V4};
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
    /// Specific internal energy.
    pub e: f64,
    /// Material index.
    pub material: u16,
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

/// Four [`PairSide`]s, one per lane.
#[derive(Clone, Copy, Debug, Default)]
pub struct PairSide4<const D: usize> {
    /// Velocity.
    pub v: V4<D>,
    /// Density.
    pub rho: F4,
    /// Pressure.
    pub p: F4,
    /// Sound speed.
    pub c: F4,
    /// Contact pressure floor.
    pub p_min: F4,
    /// Shock slope.
    pub shock_slope: F4,
    /// Specific internal energy.
    pub e: F4,
    /// Material index (as a float, for lane masks).
    pub material: F4,
    /// ∇ρ.
    pub grad_rho: V4<D>,
    /// ∇p.
    pub grad_p: V4<D>,
    /// ∇v.
    pub grad_v: T4<D>,
}

impl<const D: usize> PairSide4<D> {
    /// `s` in every lane.
    #[inline(always)]
    pub fn splat(s: &PairSide<D>) -> Self {
        PairSide4 {
            v: V4::splat(&s.v),
            rho: F4::splat(s.rho),
            p: F4::splat(s.p),
            c: F4::splat(s.c),
            p_min: F4::splat(s.p_min),
            shock_slope: F4::splat(s.shock_slope),
            e: F4::splat(s.e),
            material: F4::splat(s.material as f64),
            grad_rho: V4::splat(&s.grad_rho),
            grad_p: V4::splat(&s.grad_p),
            grad_v: T4::splat(&s.grad_v),
        }
    }

    /// Lane `l` set to `s` (the gradients only with `grads`; they stay zero otherwise).
    #[inline(always)]
    pub fn set_lane(&mut self, l: usize, s: &PairSide<D>, grads: bool) {
        self.v.set_lane(l, &s.v);
        self.rho.0[l] = s.rho;
        self.p.0[l] = s.p;
        self.c.0[l] = s.c;
        self.p_min.0[l] = s.p_min;
        self.shock_slope.0[l] = s.shock_slope;
        self.e.0[l] = s.e;
        self.material.0[l] = s.material as f64;
        if grads {
            self.grad_rho.set_lane(l, &s.grad_rho);
            self.grad_p.set_lane(l, &s.grad_p);
            self.grad_v.set_lane(l, &s.grad_v);
        }
    }

    /// Lane `l` as a [`PairSide`].
    #[inline(always)]
    pub fn lane(&self, l: usize) -> PairSide<D> {
        PairSide {
            v: self.v.lane(l),
            rho: self.rho.0[l],
            p: self.p.0[l],
            c: self.c.0[l],
            p_min: self.p_min.0[l],
            shock_slope: self.shock_slope.0[l],
            e: self.e.0[l],
            material: self.material.0[l] as u16,
            grad_rho: self.grad_rho.lane(l),
            grad_p: self.grad_p.lane(l),
            grad_v: Matrix::<D>::from_fn(|r, c| self.grad_v.0[r][c].0[l]),
        }
    }
}

/// Four [`PairRates`].
#[derive(Clone, Copy, Debug, Default)]
pub struct PairRates4<const D: usize> {
    /// Acceleration of i per unit mass of j.
    pub acc: V4<D>,
    /// de_i/dt per unit mass of j.
    pub de_i: F4,
    /// de_j/dt per unit mass of i.
    pub de_j: F4,
    /// dρ_i/dt per unit mass of j.
    pub drho_i: F4,
    /// dρ_j/dt per unit mass of i.
    pub drho_j: F4,
    /// Pair signal speeds.
    pub vsig: F4,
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
    /// Whether the hydrodynamic force pass evaluates the scheme four pairs at a time
    /// ([`Self::interact4`]), in SIMD lanes.
    const LANES: bool = false;
    /// [`Self::interact`] of four pairs, each lane bitwise the scalar rates (the default
    /// evaluates lane by lane).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn interact4(
        &self,
        i: &PairSide4<D>,
        j: &PairSide4<D>,
        dx: &V4<D>,
        r: F4,
        inv_r: F4,
        grad_w: &V4<D>,
        h_ij: F4,
    ) -> PairRates4<D> {
        let mut out = PairRates4::default();
        for l in 0..LANES {
            let o = self.interact(
                &i.lane(l),
                &j.lane(l),
                &dx.lane(l),
                r.0[l],
                inv_r.0[l],
                &grad_w.lane(l),
                h_ij.0[l],
            );
            out.acc.set_lane(l, &o.acc);
            out.de_i.0[l] = o.de_i;
            out.de_j.0[l] = o.de_j;
            out.drho_i.0[l] = o.drho_i;
            out.drho_j.0[l] = o.drho_j;
            out.vsig.0[l] = o.vsig;
        }
        out
    }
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
        e: p.e[i],
        material: p.material[i],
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
        e: h.e[k],
        material: h.material[k],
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
    if S::LANES {
        return forces_own_lanes_dispatch(kernel, scheme, mats, parts, pairs);
    }
    forces_own_scalar(kernel, scheme, mats, parts, pairs)
}

/// The hydrodynamic force pass one pair at a time.
fn forces_own_scalar<const D: usize, K: Kernel, S: PairScheme<D>>(
    kernel: &K,
    scheme: &S,
    mats: &MaterialTable,
    parts: &mut Particles<D>,
    pairs: &[[u32; 2]],
) -> usize {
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

/// The next particle `i` of a pair list sorted by `i`, from position `k` on (advanced past
/// `i`'s pairs), with its partners inside the kernel support in `run` (the list's pairs only
/// within the skin dropped); `None` at the end of the list.
#[inline(always)]
fn next_run<const D: usize, K: Kernel>(
    pairs: &[[u32; 2]],
    k: &mut usize,
    xs: &[Vector<D>],
    hs: &[f64],
    run: &mut Vec<u32>,
) -> Option<usize> {
    let i = pairs.get(*k)?[0] as usize;
    let start = *k;
    while *k < pairs.len() && pairs[*k][0] as usize == i {
        *k += 1;
    }
    let (xi, hi) = (xs[i], hs[i]);
    run.clear();
    for &[_, j] in &pairs[start..*k] {
        let ju = j as usize;
        if within_support::<D, K>(&xi, &xs[ju], hi, hs[ju]).is_some() {
            run.push(j);
        }
    }
    Some(i)
}

/// The partners of up to four lanes and the lanes in use: idle lanes repeat the first
/// partner (a valid pair) and are masked out.
#[inline(always)]
fn lanes_of(chunk: &[u32]) -> ([usize; LANES], M4) {
    let idx = std::array::from_fn(|l| chunk[if l < chunk.len() { l } else { 0 }] as usize);
    (idx, M4::first(chunk.len()))
}

/// [`pair_geometry`] of four pairs, with the kernel value too.
struct LaneGeometry<const D: usize> {
    dx: V4<D>,
    r: F4,
    inv_r: F4,
    h_ij: F4,
    w: F4,
    grad_w: V4<D>,
}

/// `x_i − x_j`, `r`, `1/r`, `h_ij`, `W` and `∇_i W_ij` of four pairs, each lane bitwise the
/// scalar [`pair_geometry`] (and [`Kernel::w`]).
#[inline(always)]
fn lane_geometry<const D: usize, K: Kernel>(kernel: &K, xi: &V4<D>, hi: F4, xj: &V4<D>, hj: F4) -> LaneGeometry<D> {
    let dx = *xi - *xj;
    let r2 = dx.dot(&dx);
    let h_ij = 0.5 * (hi + hj);
    let r = r2.sqrt();
    let inv_r = 1.0 / r;
    let (w, dw) = kernel.w_dw4::<D>(r, h_ij);
    let grad_w = dx.scale(dw * inv_r);
    LaneGeometry {
        dx,
        r,
        inv_r,
        h_ij,
        w,
        grad_w,
    }
}

/// [`forces_own_lanes`] in the widest SIMD the machine has: AVX (four lanes in one register)
/// where the CPU reports AVX2, else the baseline's SSE2 (two registers). Both give the same
/// bits: the lanes compute with the same IEEE operations, and no FMA is formed.
fn forces_own_lanes_dispatch<const D: usize, K: Kernel, S: PairScheme<D>>(
    kernel: &K,
    scheme: &S,
    mats: &MaterialTable,
    parts: &mut Particles<D>,
    pairs: &[[u32; 2]],
) -> usize {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        return unsafe { forces_own_avx2(kernel, scheme, mats, parts, pairs) };
    }
    forces_own_lanes(kernel, scheme, mats, parts, pairs)
}

/// [`forces_own_lanes`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn forces_own_avx2<const D: usize, K: Kernel, S: PairScheme<D>>(
    kernel: &K,
    scheme: &S,
    mats: &MaterialTable,
    parts: &mut Particles<D>,
    pairs: &[[u32; 2]],
) -> usize {
    forces_own_lanes(kernel, scheme, mats, parts, pairs)
}

/// The force pass over own–own pairs four pairs at a time. The list is sorted by `i`: for
/// each particle `i` its partners inside the support are gathered (the list's pairs that are
/// only within the skin are dropped here), then taken four at a time into lanes, `i`'s side
/// broadcast to all four. `i`'s rates sum in the lanes and are added once its partners are
/// done ([`F4::sum`]); the partners' rates are added pair by pair in list order. Each pair's
/// rates are bitwise those of [`forces_own`]'s scalar loop; only the order in which `i`'s
/// sum is formed differs (round-off).
#[inline(always)]
fn forces_own_lanes<const D: usize, K: Kernel, S: PairScheme<D>>(
    kernel: &K,
    scheme: &S,
    mats: &MaterialTable,
    parts: &mut Particles<D>,
    pairs: &[[u32; 2]],
) -> usize {
    let n = parts.len();
    let mut dvdt = std::mem::take(&mut parts.dvdt);
    let mut drhodt = std::mem::take(&mut parts.drhodt);
    let mut dedt = std::mem::take(&mut parts.dedt);
    let mut vsig = std::mem::take(&mut parts.vsig);
    let mut sums = parts.kernel_sums.take();
    // every column cut to n, so one index check per partner covers all its loads
    let (dvdt_s, drhodt_s, dedt_s, vsig_s) = (&mut dvdt[..n], &mut drhodt[..n], &mut dedt[..n], &mut vsig[..n]);
    let (xs, hs, ms, rhos) = (&parts.x[..n], &parts.h[..n], &parts.m[..n], &parts.rho[..n]);
    let (vs, ps, cs, mat) = (&parts.v[..n], &parts.p[..n], &parts.c[..n], &parts.material[..n]);
    let es = &parts.e[..n];
    let grad = if S::RECONSTRUCTS { parts.grad.as_ref() } else { None };
    let grad = grad.map(|g| (&g.rho[..n], &g.p[..n], &g.v[..n]));
    let kc = if S::CORRECTED { parts.kcorr.as_deref() } else { None };
    let kc = kc.map(|l| &l[..n]);
    // (left a call, not inlined: the gathers' register pressure makes that the faster build)
    let side = |k: usize| {
        let (grad_rho, grad_p, grad_v) = match grad {
            Some((gr, gp, gv)) => (gr[k], gp[k], gv[k]),
            None => (Vector::zeros(), Vector::zeros(), Matrix::zeros()),
        };
        let m = mat[k] as usize;
        PairSide {
            v: vs[k],
            rho: rhos[k],
            p: ps[k],
            c: cs[k],
            p_min: mats.p_min[m],
            shock_slope: mats.shock_slope[m],
            e: es[k],
            material: mat[k],
            grad_rho,
            grad_p,
            grad_v,
        }
    };
    let mut count = 0;
    let mut run: Vec<u32> = Vec::with_capacity(128);
    let mut k = 0;
    while let Some(i) = next_run::<D, K>(pairs, &mut k, xs, hs, &mut run) {
        if run.is_empty() {
            continue;
        }
        let (xi, hi) = (xs[i], hs[i]);
        count += run.len();
        let si = PairSide4::splat(&side(i));
        let li = kc.map(|l| T4::splat(&l[i]));
        let (mi, rho_i) = (ms[i], rhos[i]);
        let (xi4, hi4) = (V4::splat(&xi), F4::splat(hi));
        let mut acc_i = V4::<D>::default();
        let (mut de_i, mut drho_i, mut vsig_i) = (F4::default(), F4::default(), F4::default());
        for chunk in run.chunks(LANES) {
            let (idx, live) = lanes_of(chunk);
            let mut xj = V4::<D>::default();
            let mut sj = PairSide4::<D>::default();
            let mut lj = T4::<D>::default();
            let (mut hj, mut mj, mut rho_j) = (F4::default(), F4::default(), F4::default());
            for (l, &j) in idx.iter().enumerate() {
                assert!(j < n);
                xj.set_lane(l, &xs[j]);
                hj.0[l] = hs[j];
                mj.0[l] = ms[j];
                rho_j.0[l] = rhos[j];
                sj.set_lane(l, &side(j), grad.is_some());
                if let Some(kc) = kc {
                    lj.set_lane(l, &kc[j]);
                }
            }
            let LaneGeometry {
                dx,
                r,
                inv_r,
                h_ij,
                w,
                grad_w,
            } = lane_geometry(kernel, &xi4, hi4, &xj, hj);
            let g = match li {
                Some(li) => (li + lj).mul_vec(&grad_w).scale(F4::splat(0.5)),
                None => grad_w,
            };
            let out = scheme.interact4(&si, &sj, &dx, r, inv_r, &g, h_ij);
            acc_i += out.acc.masked(live).scale(mj);
            de_i += (out.de_i * mj).masked(live);
            drho_i += (out.drho_i * mj).masked(live);
            vsig_i = vsig_i.max(out.vsig.masked(live));
            for (l, &j) in idx.iter().enumerate().take(chunk.len()) {
                assert!(j < n);
                dvdt_s[j] -= out.acc.lane(l) * mi;
                dedt_s[j] += out.de_j.0[l] * mi;
                drhodt_s[j] += out.drho_j.0[l] * mi;
                vsig_s[j] = vsig_s[j].max(out.vsig.0[l]);
                if let Some(ks) = sums.as_mut() {
                    ks.add(i, w.0[l], mj.0[l] / rho_j.0[l]);
                    ks.add(j, w.0[l], mi / rho_i);
                }
            }
        }
        dvdt_s[i] += acc_i.sum();
        dedt_s[i] += de_i.sum();
        drhodt_s[i] += drho_i.sum();
        vsig_s[i] = vsig_s[i].max(vsig_i.max_lane());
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
    // solid stores keep the scalar pass: with the lanes, the rubber rings' single-cell and
    // 16-cell runs differed by 1.1e-10 after 0.004 s (runtime_invariance, bound 1e-10), a
    // growth of round-off not yet understood
    let spherical = parts.solid.is_none();
    let complete = parts.grad.as_ref().is_none_or(|g| g.rho.len() == parts.len())
        && parts.kcorr.as_ref().is_none_or(|l| l.len() == parts.len());
    if spherical && complete {
        return prepass_own_lanes_dispatch(kernel, parts, pairs, grads, corr);
    }
    prepass_own_scalar(kernel, parts, pairs, grads, corr);
}

/// [`prepass_own`] one pair at a time (any kernel shape).
fn prepass_own_scalar<const D: usize, K: Kernel>(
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

/// [`prepass_own_lanes`] in the widest SIMD the machine has (see
/// [`forces_own_lanes_dispatch`]).
fn prepass_own_lanes_dispatch<const D: usize, K: Kernel>(
    kernel: &K,
    parts: &mut Particles<D>,
    pairs: &[[u32; 2]],
    grads: bool,
    corr: bool,
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        return unsafe { prepass_own_avx2(kernel, parts, pairs, grads, corr) };
    }
    prepass_own_lanes(kernel, parts, pairs, grads, corr)
}

/// [`prepass_own_lanes`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn prepass_own_avx2<const D: usize, K: Kernel>(
    kernel: &K,
    parts: &mut Particles<D>,
    pairs: &[[u32; 2]],
    grads: bool,
    corr: bool,
) {
    prepass_own_lanes(kernel, parts, pairs, grads, corr)
}

/// The pre-pass over own–own pairs four pairs at a time, for spherical kernels: as in
/// [`forces_own_lanes`], each particle's partners inside the support are taken four at a
/// time, `i`'s sums are formed in the lanes and added once, the partners' pair by pair.
#[inline(always)]
fn prepass_own_lanes<const D: usize, K: Kernel>(
    kernel: &K,
    parts: &mut Particles<D>,
    pairs: &[[u32; 2]],
    grads: bool,
    corr: bool,
) {
    let n = parts.len();
    let (mut g_col, mut l_col) = (parts.grad.take(), parts.kcorr.take());
    let mut g = g_col.as_mut().filter(|_| grads);
    let mut l = l_col.as_mut().filter(|_| corr);
    let (xs, hs, ms, rhos, ps, vs) = (
        &parts.x[..n],
        &parts.h[..n],
        &parts.m[..n],
        &parts.rho[..n],
        &parts.p[..n],
        &parts.v[..n],
    );
    let mut run: Vec<u32> = Vec::with_capacity(128);
    let mut k = 0;
    while let Some(i) = next_run::<D, K>(pairs, &mut k, xs, hs, &mut run) {
        if run.is_empty() {
            continue;
        }
        let (xi, hi) = (xs[i], hs[i]);
        let vol_i = ms[i] / rhos[i];
        let (xi4, hi4, vi4) = (V4::splat(&xi), F4::splat(hi), V4::splat(&vs[i]));
        let (rho_i, p_i) = (F4::splat(rhos[i]), F4::splat(ps[i]));
        let (mut g_rho, mut g_p) = (V4::<D>::default(), V4::<D>::default());
        let (mut g_v, mut m_i) = (T4::<D>::default(), T4::<D>::default());
        for chunk in run.chunks(LANES) {
            let (idx, live) = lanes_of(chunk);
            let (mut xj, mut vj) = (V4::<D>::default(), V4::<D>::default());
            let (mut hj, mut vol_j, mut rho_j, mut p_j) = (F4::default(), F4::default(), F4::default(), F4::default());
            for (l, &j) in idx.iter().enumerate() {
                assert!(j < n);
                xj.set_lane(l, &xs[j]);
                vj.set_lane(l, &vs[j]);
                hj.0[l] = hs[j];
                vol_j.0[l] = ms[j] / rhos[j];
                rho_j.0[l] = rhos[j];
                p_j.0[l] = ps[j];
            }
            // idle lanes contribute nothing to i (their volumes are masked below)
            let LaneGeometry { dx, grad_w, .. } = lane_geometry(kernel, &xi4, hi4, &xj, hj);
            let vol_jm = vol_j.masked(live);
            if let Some(g) = g.as_mut() {
                let d_rho = rho_j - rho_i;
                let d_p = p_j - p_i;
                let dv = vj - vi4;
                g_rho += grad_w.scale(vol_jm * d_rho);
                g_p += grad_w.scale(vol_jm * d_p);
                for a in 0..D {
                    for b in 0..D {
                        g_v.0[a][b] += dv.0[a] * grad_w.0[b] * vol_jm;
                    }
                }
                for (l, &j) in idx.iter().enumerate().take(chunk.len()) {
                    let gw = grad_w.lane(l);
                    g.rho[j] += gw * (vol_i * d_rho.0[l]);
                    g.p[j] += gw * (vol_i * d_p.0[l]);
                    g.v[j] += dv.lane(l) * gw.transpose() * vol_i;
                }
            }
            if let Some(lc) = l.as_mut() {
                for a in 0..D {
                    for b in 0..D {
                        m_i.0[a][b] += grad_w.0[a] * (-dx.0[b]) * vol_jm;
                    }
                }
                for (l, &j) in idx.iter().enumerate().take(chunk.len()) {
                    lc[j] += grad_w.lane(l) * (-dx.lane(l)).transpose() * vol_i;
                }
            }
        }
        if let Some(g) = g.as_mut() {
            g.rho[i] += g_rho.sum();
            g.p[i] += g_p.sum();
            g.v[i] += Matrix::<D>::from_fn(|a, b| g_v.0[a][b].sum());
        }
        if let Some(lc) = l.as_mut() {
            lc[i] += Matrix::<D>::from_fn(|a, b| m_i.0[a][b].sum());
        }
    }
    parts.grad = g_col;
    parts.kcorr = l_col;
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

    /// A jittered 3D lattice of a shocked, shearing gas: density, pressure and velocity vary,
    /// gradients and correction matrices from the pre-pass, pairs from the cell list.
    fn jittered_gas<const D: usize>() -> (Particles<D>, Vec<[u32; 2]>, MaterialTable) {
        use crate::kernel::CubicSpline;
        let mut p = Particles::<D> {
            grad: Some(Default::default()),
            kcorr: Some(Vec::new()),
            ..Default::default()
        };
        let n: usize = if D == 3 { 7 } else { 16 };
        let dx = 1.0 / n as f64;
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for site in 0..n.pow(D as u32) {
            let mut x = Vector::<D>::zeros();
            for a in 0..D {
                x[a] = ((site / n.pow(a as u32)) % n) as f64 * dx + 0.3 * dx * rnd();
            }
            let rho = if x[0] < 0.5 { 4.0 } else { 1.0 } * (1.0 + 0.1 * rnd());
            let mut v = Vector::<D>::zeros();
            v[0] = if x[0] < 0.5 { 1.0 } else { -0.5 } + 0.2 * rnd();
            for a in 1..D {
                v[a] = 0.3 * x[a] + rnd();
            }
            let k = p.len() as u64;
            // two materials of one gas: the pair conduction stops at their interface
            let mat = u16::from(x[D - 1] > 0.7);
            p.push(k, mat, x, v, rho * dx.powi(D as i32), rho, 1.0 + rnd());
        }
        for i in 0..p.len() {
            p.p[i] = 0.4 * p.rho[i] * p.e[i];
            p.c[i] = (1.4 * p.p[i] / p.rho[i]).sqrt();
            p.h[i] = 1.2 * (p.m[i] / p.rho[i]).powf(1.0 / D as f64);
        }
        let mut cells = crate::neighbour::CellList::<D>::new();
        let hmax = p.h.iter().cloned().fold(0.0, f64::max);
        cells.build(&p.x, 2.4 * hmax).expect("cells");
        let mut pairs = Vec::new();
        cells.pairs(&p.x, &p.h, 2.4, 0.0, &mut pairs).expect("pairs");
        clear_prepass(&mut p, true, true);
        prepass_own_scalar(&CubicSpline, &mut p, &pairs, true, true);
        finish_prepass(&mut p);
        let gas = crate::eos::EosModel::IdealGas(crate::eos::IdealGas::new(1.4).expect("gas"));
        (p, pairs, MaterialTable::of(&[gas, gas]))
    }

    #[test]
    fn the_lane_prepass_gives_the_scalar_gradients_whatever_the_simd_width() {
        prepass_case::<2>();
        prepass_case::<3>();
    }

    fn prepass_case<const D: usize>() {
        use crate::kernel::CubicSpline;
        let (p0, pairs, _) = jittered_gas::<D>();
        for (grads, corr) in [(true, true), (true, false), (false, true)] {
            let (mut a, mut b, mut c) = (p0.clone(), p0.clone(), p0.clone());
            for q in [&mut a, &mut b, &mut c] {
                clear_prepass(q, true, true);
            }
            prepass_own_scalar(&CubicSpline, &mut a, &pairs, grads, corr);
            prepass_own_lanes(&CubicSpline, &mut b, &pairs, grads, corr);
            prepass_own(&CubicSpline, &mut c, &pairs, grads, corr);
            let (gb, gc) = (b.grad.as_ref().expect("grad"), c.grad.as_ref().expect("grad"));
            assert_eq!((&gb.rho, &gb.p, &gb.v, &b.kcorr), (&gc.rho, &gc.p, &gc.v, &c.kcorr));
            let ga = a.grad.as_ref().expect("grad");
            let close = |x: f64, y: f64, s: f64| (x - y).abs() <= 1e-13 * s;
            let s_rho = ga.rho.iter().fold(0.0f64, |m, v| m.max(v.norm()));
            let s_v = ga.v.iter().fold(0.0f64, |m, v| m.max(v.norm()));
            for i in 0..a.len() {
                for d in 0..D {
                    assert!(close(ga.rho[i][d], gb.rho[i][d], s_rho.max(1e-300)));
                    assert!(close(
                        ga.p[i][d],
                        gb.p[i][d],
                        ga.p.iter().fold(1e-300f64, |m, v| m.max(v.norm()))
                    ));
                }
                assert!((ga.v[i] - gb.v[i]).norm() <= 1e-13 * s_v.max(1e-300));
                let (la, lb) = (&a.kcorr.as_ref().expect("l")[i], &b.kcorr.as_ref().expect("l")[i]);
                assert!((la - lb).norm() <= 1e-13);
            }
            assert_eq!(grads, s_rho > 0.0);
            assert_eq!(corr, a.kcorr.as_ref().expect("l")[0].norm() > 0.5);
        }
    }

    #[test]
    fn the_lane_force_pass_gives_the_scalar_rates_whatever_the_simd_width() {
        use crate::kernel::CubicSpline;
        use crate::riemann::{Acoustic, Hllc};
        fn check<S: PairScheme<3> + PairScheme<2>>(scheme: S) {
            check_d::<2, S>(scheme);
            check_d::<3, S>(scheme);
        }
        fn check_d<const D: usize, S: PairScheme<D>>(scheme: S) {
            let (mut p0, pairs, mats) = jittered_gas::<D>();
            let w0: Vec<f64> = p0.h.iter().map(|&h| CubicSpline.w::<D>(0.0, h)).collect();
            let vol: Vec<f64> = p0.m.iter().zip(&p0.rho).map(|(m, r)| m / r).collect();
            let mut ks = crate::density::KernelSums::default();
            ks.clear(w0.iter().copied(), vol.iter().copied(), true);
            p0.kernel_sums = Some(ks);
            let (mut a, mut b, mut c) = (p0.clone(), p0.clone(), p0.clone());
            let n_scalar = forces_own_scalar(&CubicSpline, &scheme, &mats, &mut a, &pairs);
            let n_lanes = forces_own_lanes(&CubicSpline, &scheme, &mats, &mut b, &pairs);
            let n_dispatch = forces_own(&CubicSpline, &scheme, &mats, &mut c, &pairs);
            assert!(n_scalar > 4 * a.len(), "{n_scalar} interactions");
            assert_eq!((n_scalar, n_lanes), (n_scalar, n_dispatch));
            // whatever the width the machine runs, the same bits
            assert_eq!(
                (&b.dvdt, &b.dedt, &b.drhodt, &b.vsig),
                (&c.dvdt, &c.dedt, &c.drhodt, &c.vsig)
            );
            // against the scalar loop: each pair is the same, i's sum is formed in another order,
            // so the rates agree to round-off relative to the largest pair term
            let scale = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            for (what, x, y) in [
                ("dedt", &a.dedt, &b.dedt),
                ("drhodt", &a.drhodt, &b.drhodt),
                ("vsig", &a.vsig, &b.vsig),
            ] {
                let s = scale(x);
                for (k, (u, v)) in x.iter().zip(y.iter()).enumerate() {
                    assert!(
                        (u - v).abs() <= 1e-13 * s,
                        "{what}[{k}]: {u} vs {v} ({})",
                        scheme.name()
                    );
                }
            }
            let s = a.dvdt.iter().fold(0.0f64, |m, x| m.max(x.norm()));
            for (u, v) in a.dvdt.iter().zip(&b.dvdt) {
                assert!((u - v).norm() <= 1e-13 * s);
            }
            assert!(s > 0.0);
            // the kernel sums are fixed-point: the same in any order
            let (ka, kb) = (
                a.kernel_sums.as_ref().expect("sums"),
                b.kernel_sums.as_ref().expect("sums"),
            );
            for i in 0..a.len() {
                assert_eq!(ka.of(i, w0[i], vol[i]), kb.of(i, w0[i], vol[i]));
                assert_eq!(ka.volume_spread(i, w0[i], vol[i]), kb.volume_spread(i, w0[i], vol[i]));
            }
            assert!(ka.of(0, w0[0], vol[0]).0 > w0[0]);
        }
        check(Csph::<Acoustic, 2, true>::new(Acoustic, Limiter::Minmod));
        check(Csph::<Acoustic, 2, true>::new(Acoustic, Limiter::VanLeer));
        check(Csph::<Acoustic, 1, true>::new(Acoustic, Limiter::Minmod));
        check(Csph::<Acoustic, 2, false>::new(Acoustic, Limiter::Minmod));
        check(Csph::<Hllc, 2, true>::new(Hllc, Limiter::Minmod));
        check(Csph::<Acoustic, 2, true>::new(Acoustic, Limiter::Minmod).with_conduction(1.0));
        check(Csph::<Hllc, 1, false>::new(Hllc, Limiter::Minmod).with_conduction(0.7));
    }

    #[test]
    fn the_pair_conduction_heats_the_colder_side_of_an_approaching_pair_only() {
        use crate::kernel::{CubicSpline, Kernel};
        use crate::riemann::Acoustic;
        let side = |v: f64, e: f64, material: u16| PairSide::<1> {
            v: Vector::<1>::new(v),
            rho: 1.0,
            p: 0.4 * e,
            c: (1.4f64 * 0.4 * e).sqrt(),
            p_min: 0.0,
            shock_slope: 1.2,
            e,
            material,
            grad_rho: Vector::zeros(),
            grad_p: Vector::zeros(),
            grad_v: Matrix::zeros(),
        };
        // i at x = 0, j at x = 0.5: ∇_i W points from j to i... along e = from i to j
        let (h, r) = (0.5, 0.5);
        let dx = Vector::<1>::new(-r);
        let grad_w = dx * (CubicSpline.dw::<1>(r, h) / r);
        let rates = |s: &Csph<Acoustic, 1, false>, i: &PairSide<1>, j: &PairSide<1>| {
            s.interact(i, j, &dx, r, 1.0 / r, &grad_w, h)
        };
        let plain = Csph::<Acoustic, 1, false>::new(Acoustic, Limiter::Minmod);
        let hot = plain.with_conduction(1.0);
        // approaching (u_i > u_j along e), i hotter: heat flows from i to j, energy conserved
        let (i, j) = (side(1.0, 3.0, 0), side(-1.0, 1.0, 0));
        let (a, b) = (rates(&plain, &i, &j), rates(&hot, &i, &j));
        let (qi, qj) = (b.de_i - a.de_i, b.de_j - a.de_j);
        assert!(qi < 0.0 && qj > 0.0, "{qi} {qj}");
        assert_eq!(qi, -qj); // equal masses: m_j q_i + m_i q_j = 0
        let g = grad_w.dot(&(dx * (-1.0 / r)));
        assert!((qj - 2.0 * 2.0 * g).abs() < 1e-12 * qj.abs()); // α (u_i − u_j)⁺ (e_i − e_j) G·e / ρ̄
        assert_eq!((a.acc, a.drho_i), (b.acc, b.drho_i)); // momentum and density untouched
        // receding, or two materials: nothing
        for (i, j) in [
            (side(-1.0, 3.0, 0), side(1.0, 1.0, 0)),
            (side(1.0, 3.0, 0), side(-1.0, 1.0, 1)),
        ] {
            let (a, b) = (rates(&plain, &i, &j), rates(&hot, &i, &j));
            assert_eq!((a.de_i, a.de_j), (b.de_i, b.de_j));
        }
    }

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
