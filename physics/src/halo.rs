//! Foreign particles a cell's pair loop reads but does not update: periodic images of its
//! own particles (ghosts) and, in the runtime, neighbour cells' boundary particles.
//!
//! A halo carries only the fields the pair loop reads (position, velocity, mass, density,
//! pressure, sound speed, smoothing length, material, and the gradients when the method is
//! second order, and the in-plane deviatoric stress and the failure flag for solids). Nothing
//! is integrated here.

use crate::Vector;
use crate::store::Particles;
use serde::{Deserialize, Serialize};

/// Halo particles, struct-of-arrays.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Halo<const D: usize> {
    /// Global ids (for reports and deterministic ordering).
    #[serde(with = "crate::columns")]
    pub id: Vec<u64>,
    /// Material index.
    #[serde(with = "crate::columns")]
    pub material: Vec<u16>,
    /// Position (already shifted for periodic images).
    #[serde(with = "crate::columns")]
    pub x: Vec<Vector<D>>,
    /// Velocity.
    #[serde(with = "crate::columns")]
    pub v: Vec<Vector<D>>,
    /// Mass.
    #[serde(with = "crate::columns")]
    pub m: Vec<f64>,
    /// Density.
    #[serde(with = "crate::columns")]
    pub rho: Vec<f64>,
    /// Pressure.
    #[serde(with = "crate::columns")]
    pub p: Vec<f64>,
    /// Sound speed.
    #[serde(with = "crate::columns")]
    pub c: Vec<f64>,
    /// Specific internal energy (the pair conduction of CSPH).
    #[serde(with = "crate::columns")]
    pub e: Vec<f64>,
    /// Smoothing length.
    #[serde(with = "crate::columns")]
    pub h: Vec<f64>,
    /// ∇ρ (second order only; empty otherwise).
    #[serde(with = "crate::columns")]
    pub grad_rho: Vec<Vector<D>>,
    /// ∇p (second order only).
    #[serde(with = "crate::columns")]
    pub grad_p: Vec<Vector<D>>,
    /// ∇v (second order only).
    #[serde(with = "crate::columns")]
    pub grad_v: Vec<crate::Matrix<D>>,
    /// Kernel-gradient correction matrices (corrected schemes only; empty otherwise).
    #[serde(with = "crate::columns")]
    pub kcorr: Vec<crate::Matrix<D>>,
    /// In-plane (D×D) deviatoric stress (solid scenes only; empty otherwise).
    #[serde(with = "crate::columns")]
    pub s: Vec<crate::Matrix<D>>,
    /// Failed flag (solid scenes only).
    pub failed: Vec<bool>,
    /// Reference positions, shifted like `x` (scenes with the stiffness hourglass control
    /// only; empty otherwise). Constant: sent with the full halo of a rebuild.
    #[serde(with = "crate::columns")]
    pub x_ref: Vec<Vector<D>>,
    /// Deformation gradients of the hourglass control (from the sender's pre-pass, like the
    /// gradients; hourglass scenes only).
    pub f_def: Vec<Option<crate::Matrix<D>>>,
    /// Kernel tensors of the anisotropic stretch-following kernel (scenes with
    /// `method.stretch_kernel = "anisotropic"` only; empty otherwise), sent with `h`.
    #[serde(default)]
    #[serde(with = "crate::columns")]
    pub kernel_h: Vec<crate::Matrix<D>>,
}

impl<const D: usize> Halo<D> {
    /// Number of halo particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Removes every particle, keeping the allocations.
    pub fn clear(&mut self) {
        self.id.clear();
        self.material.clear();
        self.x.clear();
        self.v.clear();
        self.m.clear();
        self.rho.clear();
        self.p.clear();
        self.c.clear();
        self.e.clear();
        self.h.clear();
        self.grad_rho.clear();
        self.grad_p.clear();
        self.grad_v.clear();
        self.kcorr.clear();
        self.s.clear();
        self.failed.clear();
        self.x_ref.clear();
        self.f_def.clear();
        self.kernel_h.clear();
    }

    /// Appends a copy of particle `i` of `from`, displaced by `shift` (zero except for periodic images).
    pub fn push_from(&mut self, from: &Particles<D>, i: usize, shift: &Vector<D>) {
        self.id.push(from.id[i]);
        self.material.push(from.material[i]);
        self.x.push(from.x[i] + shift);
        self.v.push(from.v[i]);
        self.m.push(from.m[i]);
        self.rho.push(from.rho[i]);
        self.p.push(from.p[i]);
        self.c.push(from.c[i]);
        self.e.push(from.e[i]);
        self.h.push(from.h[i]);
        if let Some(g) = from.grad.as_ref() {
            self.grad_rho.push(g.rho[i]);
            self.grad_p.push(g.p[i]);
            self.grad_v.push(g.v[i]);
        }
        if let Some(l) = from.kcorr.as_ref() {
            self.kcorr.push(l[i]);
        }
        if let Some(sf) = from.solid.as_ref() {
            self.s.push(crate::strength::in_plane_block::<D>(&sf.s[i]));
            self.failed.push(sf.failed[i]);
            if sf.x_ref.len() == from.len() {
                self.x_ref.push(sf.x_ref[i] + shift);
            }
            if let Some(k) = sf.kernel_tensors() {
                self.kernel_h.push(k[i]);
            }
        }
    }

    /// Overwrites entry `k` with the current state of particle `i` of `from` (shifted).
    pub fn refresh_from(&mut self, k: usize, from: &Particles<D>, i: usize, shift: &Vector<D>) {
        self.x[k] = from.x[i] + shift;
        self.v[k] = from.v[i];
        self.rho[k] = from.rho[i];
        self.p[k] = from.p[i];
        self.c[k] = from.c[i];
        self.e[k] = from.e[i];
        self.h[k] = from.h[i];
        if let Some(sf) = from.solid.as_ref() {
            self.s[k] = crate::strength::in_plane_block::<D>(&sf.s[i]);
            self.failed[k] = sf.failed[i];
            if let (Some(t), Some(slot)) = (sf.kernel_tensors(), self.kernel_h.get_mut(k)) {
                *slot = t[i];
            }
        }
    }

    /// Overwrites the pre-pass results (gradients and kernel correction, whichever the store
    /// carries) of entry `k` from particle `i` of `from`, growing the arrays as needed.
    pub fn refresh_gradients_from(&mut self, k: usize, from: &Particles<D>, i: usize) {
        let n = self.len();
        if let Some(g) = from.grad.as_ref() {
            self.grad_rho.resize(n, Vector::zeros());
            self.grad_p.resize(n, Vector::zeros());
            self.grad_v.resize(n, crate::Matrix::zeros());
            self.grad_rho[k] = g.rho[i];
            self.grad_p[k] = g.p[i];
            self.grad_v[k] = g.v[i];
        }
        if let Some(l) = from.kcorr.as_ref() {
            self.kcorr.resize(n, crate::Matrix::identity());
            self.kcorr[k] = l[i];
        }
        if let Some(sf) = from.solid.as_ref()
            && sf.f_def.len() == from.len()
        {
            self.f_def.resize(n, None);
            self.f_def[k] = sf.f_def[i];
        }
    }
}
