//! Voronoi geometry of the decomposition: initial generators, particle assignment (nearest
//! generator, periodic images included), the neighbour links between cells and the halo
//! band test, and the generator shifts of the balancer.
//!
//! Frames: every cell keeps its particles in its own *unwrapped* frame, i.e. near its
//! generator, never wrapped into the periodic box. A link `(peer, k)` of cell `a` says that
//! the image of `peer`'s generator at `g_peer + k ⊙ L` (k integer per periodic axis, L the box
//! edges) is close enough to `g_a` to exchange halo particles or migrants. A particle `x`
//! that `a` sends along that link arrives in `peer`'s frame as `x − k ⊙ L`; the reverse link
//! is `(a, −k)`. A cell may be its own neighbour through an image (`peer = a`, `k ≠ 0`).
//!
//! Three parts, re-exported here: `generators` (initial generators, placement lattices, the
//! generator grid, the assignment of particles to cells), `links` (links, link needs, the
//! halo band) and `balance` (the balancer's generator shifts, methods `extent` and
//! `nearest`).

mod balance;
#[cfg(test)]
mod fixtures;
mod generators;
mod links;

pub use balance::{balance_shifts, balance_shifts_extent, limit_relative_moves};
pub use generators::{
    GeneratorGrid, Image, assign_initial, count_balanced_generators, initial_generators, lattice_shape, nearest,
};
pub use links::{Link, LinkNeed, Target, link_needs, links_from_needs, within_band};
