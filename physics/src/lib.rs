//! # csph-physics
//!
//! Pure, synchronous physics for contact SPH (CSPH) and classic SPH: no I/O, no threads,
//! no `async`. The runtime's cell actors own particle stores and call these kernels per phase.
//!
//! A tour:
//! * [`store::Particles`] — the particle store, struct-of-arrays; optional blocks (gradients
//!   for second order) are allocated only when the scene's method needs them.
//! * [`kernel`] — smoothing kernels (cubic B-spline, Wendland C2/C4), normalised in 1/2/3D.
//! * [`neighbour`] — cell-list neighbour search producing pair lists, checked against brute force.
//! * [`eos`] — equations of state (ideal gas, stiffened gas, Mie–Grüneisen, the JH-2
//!   ceramic polynomial), one file each.
//! * [`riemann`] — pair Riemann solvers used at every contact (acoustic, HLLC).
//! * [`exact`] — exact reference solutions (ideal-gas Riemann problem, Sedov, Noh, Gresho).
//! * [`scheme`] — the pair interactions: [`scheme::Csph`] (Parshikov & Medin 2002) and
//!   [`scheme::ClassicSph`] (Monaghan artificial viscosity).
//! * [`density`] — how the density evolves: the contact continuity equation, or a
//!   calibrated kernel number-density sum for fluid particles that start in uniform matter.
//! * [`stepper`] — the second-order kick–drift–kick integrator, split into the phases a cell
//!   actor runs: kick/drift → state → own pairs → halo pairs → kick.
//! * [`boundary`] — periodic images (as ghost particles) and rigid walls (potential barriers).
//! * [`diagnostics`] — conserved totals and their drift; [`fragments`] — the connected
//!   bodies of a particle set (friends-of-friends over intact bonds).
//! * [`halo`] — foreign particles a pair loop reads but does not update (periodic images,
//!   neighbour cells' boundary particles), with only the fields the scene's models read;
//!   [`columns`] — serde helpers that carry each such column as one byte string.
//! * [`cell_stepper`] — the stepper behind one object-safe interface, so the runtime is
//!   compiled once per dimension whatever the kernel and scheme.
//! * [`error`] — the physics errors (bad particle state, with particle id and step).
//! * [`strength`], [`damage`] — constitutive models for solids (von Mises, Johnson–Cook,
//!   JH-2; Johnson–Cook damage, spall cutoff, the pair-density fracture rule) as pure
//!   per-particle functions, which [`solid`] applies in the kicks and
//!   [`scheme::solid`](crate::scheme) in the pair loop.
#![warn(missing_docs)]

pub mod boundary;
pub mod cell_stepper;
pub mod columns;
pub mod damage;
pub mod density;
pub mod diagnostics;
pub mod eos;
pub mod error;
pub mod exact;
pub mod fragments;
pub mod halo;
pub mod kernel;
pub mod lanes;
pub mod neighbour;
pub mod riemann;
pub mod scheme;
pub mod solid;
pub mod stepper;
pub mod store;
pub mod strength;
#[cfg(test)]
mod test_de;

/// A D-dimensional vector of `f64` (position, velocity, gradient).
pub type Vector<const D: usize> = nalgebra::SVector<f64, D>;
/// A D×D matrix (velocity gradient, later the stress tensor).
pub type Matrix<const D: usize> = nalgebra::SMatrix<f64, D, D>;

pub use error::PhysicsError;
