//! Test fixtures shared by the geometry tests: boxes, particle lattices, a deterministic
//! random sequence, and the links of a decomposition drawn as a rebuild draws them.

use csph_physics::Vector;
use csph_physics::boundary::Domain;

use super::{GeneratorGrid, Link, LinkNeed, assign_initial, link_needs, links_from_needs};

/// The unit box, periodic along every axis or along none.
pub(super) fn unit_box<const D: usize>(periodic: bool) -> Domain<D> {
    Domain {
        min: Vector::<D>::zeros(),
        max: Vector::<D>::repeat(1.0),
        periodic: [periodic; D],
    }
}

/// Links of cells whose particles, in box coordinates, are assigned to their nearest
/// generator (the state after a rebuild's migration).
pub(super) fn links_of<const D: usize>(
    xs: &[Vector<D>],
    gens: &[Vector<D>],
    band: f64,
    d: &Domain<D>,
) -> (Vec<Vec<Vector<D>>>, Vec<Vec<Link<D>>>) {
    let mut own = vec![Vec::new(); gens.len()];
    for (c, x) in assign_initial(xs, gens, d) {
        own[c].push(x);
    }
    let grid = GeneratorGrid::new(gens, d);
    let needs: Vec<LinkNeed<D>> = (0..gens.len())
        .flat_map(|c| link_needs(c, &own[c], &grid, band).1)
        .collect();
    let links = links_from_needs(gens, &needs, band, d);
    (own, links)
}

/// A deterministic pseudo-random sequence in [0, 1).
pub(super) fn lcg(seed: &mut u64) -> f64 {
    *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (*seed >> 11) as f64 / (1u64 << 53) as f64
}

/// The centres of an `n × n` lattice on the unit square.
pub(super) fn lattice2(n: usize) -> Vec<Vector<2>> {
    let mut xs = Vec::new();
    for i in 0..n {
        for j in 0..n {
            xs.push(Vector::<2>::new(
                (i as f64 + 0.5) / n as f64,
                (j as f64 + 0.5) / n as f64,
            ));
        }
    }
    xs
}
