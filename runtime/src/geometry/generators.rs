//! Generators and the assignment of particles to cells: the placement lattices and the
//! count-balanced start, the grid of generator images for nearest-generator and ball queries,
//! and the initial assignment of particles to their nearest generator (periodic images
//! included).

use csph_physics::Vector;
use csph_physics::boundary::Domain;

use crate::config::Placement;

/// Counts per axis of a lattice of `cells` cells, as close to cubic cells over a box of edges
/// `extent` as the factorisation of `cells` allows.
pub fn lattice_shape<const D: usize>(cells: usize, extent: &Vector<D>) -> [usize; D] {
    let mut best = [1usize; D];
    best[0] = cells.max(1);
    let mut best_score = f64::INFINITY;
    let mut counts = [1usize; D];
    fn rec<const D: usize>(
        axis: usize,
        left: usize,
        counts: &mut [usize; D],
        extent: &Vector<D>,
        best: &mut [usize; D],
        best_score: &mut f64,
    ) {
        if axis + 1 == D {
            counts[axis] = left;
            // score: spread of log cell edges (0 for cubic cells)
            let edges: Vec<f64> = (0..D)
                .map(|a| (extent[a].max(1e-300) / counts[a] as f64).ln())
                .collect();
            let hi = edges.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let lo = edges.iter().cloned().fold(f64::INFINITY, f64::min);
            let score = hi - lo;
            if score < *best_score - 1e-12 {
                *best_score = score;
                *best = *counts;
            }
            return;
        }
        for d in 1..=left {
            if left % d == 0 {
                counts[axis] = d;
                rec(axis + 1, left / d, counts, extent, best, best_score);
            }
        }
    }
    rec(0, cells.max(1), &mut counts, extent, &mut best, &mut best_score);
    best
}

/// Initial generators: cell centres of a lattice over `[lo, hi]`; with
/// [`Placement::Crowded`] the axis-0 coordinates are squeezed into the first `fraction` of
/// the box, with [`Placement::Wave`] they are moved by a smooth monotone map (an imbalanced
/// start for the balancer).
pub fn initial_generators<const D: usize>(
    placement: Placement,
    cells: usize,
    lo: &Vector<D>,
    hi: &Vector<D>,
) -> Vec<Vector<D>> {
    let extent = hi - lo;
    let shape = lattice_shape::<D>(cells, &extent);
    let mut out = Vec::with_capacity(cells);
    for c in 0..cells {
        let mut rest = c;
        let mut g = Vector::<D>::zeros();
        for a in 0..D {
            let k = rest % shape[a];
            rest /= shape[a];
            g[a] = lo[a] + extent[a] * (k as f64 + 0.5) / shape[a] as f64;
        }
        match placement {
            Placement::Crowded { fraction } => g[0] = lo[0] + fraction * (g[0] - lo[0]),
            Placement::Wave { amplitude } if extent[0] > 0.0 => {
                let u = (g[0] - lo[0]) / extent[0];
                let tau = 2.0 * std::f64::consts::PI;
                g[0] = lo[0] + extent[0] * (u - amplitude / tau * (tau * u).sin());
            }
            _ => {}
        }
        out.push(g);
    }
    out
}

/// Generators of the [`Placement::Counts`] start: the particles are split by recursive
/// coordinate bisection into `cells` parts of equal count, laid out as the lattice
/// [`lattice_shape`] picks for their bounding box (slabs along axis 0 of equal count, each
/// slab cut into equal-count columns along axis 1, and so on), and each generator sits at its
/// part's centroid. Cell `c` is the part of lattice index `c = k_0 + s_0 (k_1 + s_1 k_2)`, the
/// order of [`initial_generators`]. Ties in a coordinate go by particle index, so every rank
/// of a run computes the same generators. Where the matter's density is uniform the Voronoi
/// cells of these centroids are close to the parts; elsewhere the count imbalance they leave
/// is for the balancer (test `count_placement_balances_the_particle_counts`).
pub fn count_balanced_generators<const D: usize>(x: &[Vector<D>], cells: usize) -> Vec<Vector<D>> {
    let cells = cells.max(1);
    if x.is_empty() {
        return vec![Vector::zeros(); cells];
    }
    let mut lo = Vector::<D>::repeat(f64::INFINITY);
    let mut hi = Vector::<D>::repeat(f64::NEG_INFINITY);
    for p in x {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let shape = lattice_shape::<D>(cells, &(hi - lo));
    let mut out = vec![Vector::<D>::zeros(); cells];
    let mut idx: Vec<usize> = (0..x.len()).collect();
    fn split<const D: usize>(
        x: &[Vector<D>],
        idx: &mut [usize],
        axis: usize,
        shape: &[usize; D],
        cell: usize,
        stride: usize,
        out: &mut [Vector<D>],
    ) {
        if axis == D {
            if !idx.is_empty() {
                let sum = idx.iter().fold(Vector::<D>::zeros(), |s, &i| s + x[i]);
                out[cell] = sum / idx.len() as f64;
            }
            return;
        }
        idx.sort_unstable_by(|&a, &b| x[a][axis].total_cmp(&x[b][axis]).then(a.cmp(&b)));
        let (n, s) = (idx.len(), shape[axis]);
        let mut start = 0;
        for k in 0..s {
            let end = (k + 1) * n / s;
            split(
                x,
                &mut idx[start..end],
                axis + 1,
                shape,
                cell + k * stride,
                stride * s,
                out,
            );
            start = end;
        }
    }
    split(x, &mut idx, 0, &shape, 0, 1, &mut out);
    out
}

/// Calls `f(k)` for every lattice offset in the given per-axis ranges.
pub(super) fn for_each_offset<const D: usize>(ranges: &[(i64, i64); D], mut f: impl FnMut(Vector<D>)) {
    let mut k: [i64; D] = std::array::from_fn(|a| ranges[a].0);
    loop {
        f(Vector::<D>::from_fn(|a, _| k[a] as f64));
        let mut a = 0;
        loop {
            if a == D {
                return;
            }
            k[a] += 1;
            if k[a] <= ranges[a].1 {
                break;
            }
            k[a] = ranges[a].0;
            a += 1;
        }
    }
}

/// A uniform grid over the generators for nearest-generator and ball queries, periodic
/// images included. Bins are about one generator wide, so a query visits the generators near
/// its point only: the cost of a rebuild's geometry grows with the particles near cell
/// boundaries, not with the number of cells.
pub struct GeneratorGrid<const D: usize> {
    /// The generators (read by the link needs' candidate lists).
    pub(super) gens: Vec<Vector<D>>,
    lo: Vector<D>,
    hi: Vector<D>,
    bin: f64,
    dims: [usize; D],
    start: Vec<u32>,
    items: Vec<u32>,
    /// The box edges `L` (read by the link needs' candidate lists).
    pub(super) len: Vector<D>,
    periodic: [bool; D],
}

/// One generator image found by a [`GeneratorGrid`] query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Image<const D: usize> {
    /// The cell.
    pub cell: usize,
    /// Lattice offset `k` of the image.
    pub offset: Vector<D>,
    /// `g_cell + k ⊙ L`.
    pub at: Vector<D>,
    /// Squared distance from the query point.
    pub d2: f64,
}

impl<const D: usize> Image<D> {
    /// Total order of candidates: distance, then cell id, then offset (lexicographic), so the
    /// nearest image is a deterministic function of the point.
    pub(super) fn before(&self, other: &Image<D>) -> bool {
        if self.d2 != other.d2 {
            return self.d2 < other.d2;
        }
        if self.cell != other.cell {
            return self.cell < other.cell;
        }
        self.offset.as_slice() < other.offset.as_slice()
    }
}

impl<const D: usize> GeneratorGrid<D> {
    /// The grid over `gens` (cell `c` at `gens[c]`) in `domain`.
    pub fn new(gens: &[Vector<D>], domain: &Domain<D>) -> Self {
        let n = gens.len().max(1);
        let mut lo = Vector::<D>::repeat(f64::INFINITY);
        let mut hi = Vector::<D>::repeat(f64::NEG_INFINITY);
        for g in gens {
            lo = lo.inf(g);
            hi = hi.sup(g);
        }
        if gens.is_empty() {
            (lo, hi) = (Vector::zeros(), Vector::zeros());
        }
        let ext = hi - lo;
        let mut spread: Vec<f64> = ext.iter().cloned().filter(|&e| e > 0.0).collect();
        if spread.is_empty() {
            // one generator (or all at one point): the bin from the box, not a fixed length,
            // so that the first searches around a point see its nearest periodic images
            spread = domain.length().iter().cloned().filter(|&e| e > 0.0).collect();
        }
        let mut bin = if spread.is_empty() {
            1.0
        } else {
            (spread.iter().product::<f64>() / n as f64).powf(1.0 / spread.len() as f64)
        };
        if !(bin.is_finite() && bin > 0.0) {
            bin = 1.0;
        }
        let dims_for = |bin: f64| -> [usize; D] {
            std::array::from_fn(|a| ((ext[a] / bin).floor() as usize + 1).clamp(1, 1 << 20))
        };
        let mut dims = dims_for(bin);
        while dims.iter().product::<usize>() > 4 * n + 16 {
            bin *= 1.5;
            dims = dims_for(bin);
        }
        let total: usize = dims.iter().product();
        let bin_of = |g: &Vector<D>| -> usize {
            let mut idx = 0;
            for a in (0..D).rev() {
                let i = (((g[a] - lo[a]) / bin).floor().max(0.0) as usize).min(dims[a] - 1);
                idx = idx * dims[a] + i;
            }
            idx
        };
        let mut count = vec![0u32; total + 1];
        for g in gens {
            count[bin_of(g) + 1] += 1;
        }
        for i in 0..total {
            count[i + 1] += count[i];
        }
        let mut fill = count.clone();
        let mut items = vec![0u32; gens.len()];
        for (c, g) in gens.iter().enumerate() {
            let b = bin_of(g);
            items[fill[b] as usize] = c as u32;
            fill[b] += 1;
        }
        GeneratorGrid {
            gens: gens.to_vec(),
            lo,
            hi,
            bin,
            dims,
            start: count,
            items,
            len: domain.length(),
            periodic: std::array::from_fn(|a| domain.periodic[a] && domain.length()[a] > 0.0),
        }
    }

    /// The generators.
    pub fn generators(&self) -> &[Vector<D>] {
        &self.gens
    }

    /// Calls `f` for every generator image within `r` of `x` (in an unspecified order).
    pub fn for_each_within(&self, x: &Vector<D>, r: f64, mut f: impl FnMut(Image<D>)) {
        if self.gens.is_empty() || r.is_nan() || r < 0.0 {
            return;
        }
        let r2 = r * r;
        let mut ranges = [(0i64, 0i64); D];
        for a in 0..D {
            if self.periodic[a] {
                let l = self.len[a];
                let k0 = ((x[a] - r - self.hi[a]) / l).ceil().clamp(-1e6, 1e6) as i64;
                let k1 = ((x[a] + r - self.lo[a]) / l).floor().clamp(-1e6, 1e6) as i64;
                if k1 < k0 {
                    return;
                }
                // no query needs more than a few images per axis; a huge radius keeps the
                // 65 images around the point's own (not the first 65 from one end)
                let kc = ((x[a] - 0.5 * (self.lo[a] + self.hi[a])) / l).round().clamp(-1e6, 1e6) as i64;
                ranges[a] = (k0.max(kc - 32), k1.min(kc + 32));
                if ranges[a].1 < ranges[a].0 {
                    return;
                }
            } else if x[a] + r < self.lo[a] || x[a] - r > self.hi[a] {
                return;
            }
        }
        for_each_offset(&ranges, |k| {
            let y = x - k.component_mul(&self.len);
            let mut b_lo = [0usize; D];
            let mut b_hi = [0usize; D];
            for a in 0..D {
                let i0 = ((y[a] - r - self.lo[a]) / self.bin).floor();
                let i1 = ((y[a] + r - self.lo[a]) / self.bin).floor();
                if i1 < 0.0 || i0 > (self.dims[a] - 1) as f64 {
                    return;
                }
                b_lo[a] = i0.max(0.0) as usize;
                b_hi[a] = (i1 as usize).min(self.dims[a] - 1);
            }
            let mut i = b_lo;
            loop {
                let mut idx = 0;
                for a in (0..D).rev() {
                    idx = idx * self.dims[a] + i[a];
                }
                for &c in &self.items[self.start[idx] as usize..self.start[idx + 1] as usize] {
                    let g = &self.gens[c as usize];
                    let d2 = (g - y).norm_squared();
                    if d2 <= r2 {
                        f(Image {
                            cell: c as usize,
                            offset: k,
                            at: g + k.component_mul(&self.len),
                            d2,
                        });
                    }
                }
                let mut a = 0;
                loop {
                    if a == D {
                        return;
                    }
                    i[a] += 1;
                    if i[a] <= b_hi[a] {
                        break;
                    }
                    i[a] = b_lo[a];
                    a += 1;
                }
            }
        });
    }

    /// The nearest generator image to `x` among those `keep` accepts (ties: lower cell id,
    /// then lower offset), or `None` if `keep` accepts none.
    pub fn nearest_where(&self, x: &Vector<D>, keep: impl Fn(&Image<D>) -> bool) -> Option<Image<D>> {
        if self.gens.is_empty() {
            return None;
        }
        let scale = (self.hi - self.lo).norm() + self.len.norm() + self.bin;
        let mut r = self.bin;
        loop {
            let mut best: Option<Image<D>> = None;
            self.for_each_within(x, r, |im| {
                if keep(&im) && best.as_ref().is_none_or(|b| im.before(b)) {
                    best = Some(im);
                }
            });
            // every image within r was seen, so one found within r is the nearest
            if let Some(b) = best {
                return Some(b);
            }
            if r > 4.0 * (scale + (x - self.lo).norm()) {
                return None;
            }
            r *= 2.0;
        }
    }

    /// The nearest generator image to `x`.
    pub fn nearest(&self, x: &Vector<D>) -> Option<Image<D>> {
        self.nearest_where(x, |_| true)
    }
}

/// Index of the nearest among `(cell, image position)` candidates, ties to the lower cell id
/// (then to the earlier candidate).
#[inline]
pub fn nearest<const D: usize>(x: &Vector<D>, candidates: &[(usize, Vector<D>)]) -> usize {
    let mut best = 0;
    let mut best_d = f64::INFINITY;
    for (k, (cell, g)) in candidates.iter().enumerate() {
        let d = (x - g).norm_squared();
        if d < best_d || (d == best_d && *cell < candidates[best].0) {
            best = k;
            best_d = d;
        }
    }
    best
}

/// Initial assignment of particles (in box coordinates) to cells: for each, the cell and the
/// shift `k⊙L` such that the particle lies near `g_cell` at `x − shift`... returned as
/// `(cell, position in the cell's frame)`.
pub fn assign_initial<const D: usize>(
    x: &[Vector<D>],
    gens: &[Vector<D>],
    domain: &Domain<D>,
) -> Vec<(usize, Vector<D>)> {
    let len = domain.length();
    // every generator with its images one box length around (particles and generators are in the box)
    let mut candidates = Vec::new();
    let ranges: [(i64, i64); D] = std::array::from_fn(|a| if domain.periodic[a] { (-1, 1) } else { (0, 0) });
    for (c, g) in gens.iter().enumerate() {
        for_each_offset(&ranges, |k| candidates.push((c, g + k.component_mul(&len))));
    }
    x.iter()
        .map(|xi| {
            let k = nearest(xi, &candidates);
            let (cell, img) = candidates[k];
            // the particle is near the image img = g + s; in the cell's frame it sits at x − s
            (cell, xi - (img - gens[cell]))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::fixtures::*;

    #[test]
    fn lattice_shapes_follow_the_box() {
        assert_eq!(lattice_shape::<2>(16, &Vector::<2>::new(1.0, 1.0)), [4, 4]);
        assert_eq!(lattice_shape::<2>(8, &Vector::<2>::new(2.0, 1.0)), [4, 2]);
        assert_eq!(lattice_shape::<1>(7, &Vector::<1>::new(1.0)), [7]);
        assert_eq!(lattice_shape::<3>(8, &Vector::<3>::new(1.0, 1.0, 1.0)), [2, 2, 2]);
    }

    #[test]
    fn the_wave_placement_spreads_cell_widths_by_the_amplitude() {
        // 32 columns on the unit box: the Voronoi width of column k is half the distance
        // between its neighbours (periodic); the map's slope 1 - A cos 2πu puts the widest
        // column at about 1 + A and the narrowest at about 1 - A times the mean (the lattice
        // samples the slope at column centres, hence the 2 % allowance)
        let a = 0.8;
        let gens = initial_generators::<1>(
            Placement::Wave { amplitude: a },
            32,
            &Vector::zeros(),
            &Vector::repeat(1.0),
        );
        let xs: Vec<f64> = gens.iter().map(|g| g[0]).collect();
        assert!(xs.windows(2).all(|w| w[1] > w[0]), "the map is monotone");
        assert!(xs[0] > 0.0 && xs[31] < 1.0);
        let n = xs.len();
        let widths: Vec<f64> = (0..n)
            .map(|k| {
                let next = if k + 1 < n { xs[k + 1] } else { xs[0] + 1.0 };
                let prev = if k > 0 { xs[k - 1] } else { xs[n - 1] - 1.0 };
                0.5 * (next - prev) * n as f64
            })
            .collect();
        let (lo, hi) = widths
            .iter()
            .fold((f64::MAX, f64::MIN), |(l, h), &w| (l.min(w), h.max(w)));
        assert!((hi - (1.0 + a)).abs() < 0.02 * (1.0 + a), "widest column {hi}");
        assert!((lo - (1.0 - a)).abs() < 0.02 * (1.0 + a), "narrowest column {lo}");
    }

    #[test]
    fn the_grid_finds_the_nearest_image_as_a_full_scan_does() {
        let mut seed = 7;
        for periodic in [false, true] {
            let d = unit_box::<2>(periodic);
            let gens: Vec<Vector<2>> = (0..37)
                .map(|_| Vector::<2>::new(lcg(&mut seed), 0.3 * lcg(&mut seed)))
                .collect();
            let grid = GeneratorGrid::new(&gens, &d);
            let mut all = Vec::new();
            let r: (i64, i64) = if periodic { (-2, 2) } else { (0, 0) };
            for (c, g) in gens.iter().enumerate() {
                for_each_offset(&[r, r], |k| all.push((c, g + k)));
            }
            for _ in 0..500 {
                // points inside and well outside the box
                let x = Vector::<2>::new(3.0 * lcg(&mut seed) - 1.0, 3.0 * lcg(&mut seed) - 1.0);
                let im = grid.nearest(&x).expect("generators exist");
                let best = all.iter().map(|(_, g)| (x - g).norm()).fold(f64::INFINITY, f64::min);
                // d2 is measured in the image's frame (x − k⊙L against g): round-off apart
                assert!((im.d2.sqrt() - (x - im.at).norm()).abs() <= 1e-14);
                assert!((im.d2.sqrt() - best).abs() <= 1e-15, "{} vs {best}", im.d2.sqrt());
            }
        }
    }

    #[test]
    fn assignment_uses_periodic_images() {
        let d = unit_box::<1>(true);
        let gens = vec![Vector::<1>::new(0.1), Vector::<1>::new(0.5)];
        // 0.95 is 0.15 from the image of g0 at 1.1 and 0.45 from g1
        let a = assign_initial(&[Vector::<1>::new(0.95), Vector::<1>::new(0.3)], &gens, &d);
        assert_eq!(a[0].0, 0);
        assert!((a[0].1[0] - (-0.05)).abs() < 1e-15);
        // 0.3 is equidistant: ties go to the lower id
        assert_eq!(a[1].0, 0);
    }

    /// Cell counts (max / mean) of the Voronoi cells of `gens` over the particles `xs`.
    fn count_imbalance(xs: &[Vector<2>], gens: &[Vector<2>], d: &Domain<2>) -> f64 {
        let mut n = vec![0usize; gens.len()];
        for (c, _) in assign_initial(xs, gens, d) {
            n[c] += 1;
        }
        *n.iter().max().unwrap() as f64 * gens.len() as f64 / xs.len() as f64
    }

    #[test]
    fn count_placement_balances_the_particle_counts() {
        // matter on [0, 0.3] x [0, 0.5] of a 1 x 0.5 box, periodic in y (the jet's layout):
        // the domain lattice leaves half the cells empty, the count placement none
        let d = Domain {
            min: Vector::<2>::zeros(),
            max: Vector::<2>::new(1.0, 0.5),
            periodic: [false, true],
        };
        let uniform: Vec<Vector<2>> = lattice2(40)
            .into_iter()
            .map(|x| Vector::<2>::new(0.3 * x[0], 0.5 * x[1]))
            .collect();
        // the same particles with the density rising 4x towards x = 0 (x -> 0.3 (x/0.3)^2)
        let graded: Vec<Vector<2>> = uniform
            .iter()
            .map(|x| Vector::<2>::new(x[0] * x[0] / 0.3, x[1]))
            .collect();
        let domain16 = initial_generators::<2>(Placement::Domain, 16, &d.min, &d.max);
        // bounds: exact for the uniform lattice; 1.20 measured for the graded one, 1.25 allowed
        for (xs, bound) in [(&uniform, 1.0), (&graded, 1.25)] {
            let gens = count_balanced_generators(xs, 16);
            assert_eq!(gens.len(), 16);
            let counts = count_imbalance(xs, &gens, &d);
            let domain = count_imbalance(xs, &domain16, &d);
            // a uniform lattice of 40 x 40 splits into 16 parts of exactly 100 whose
            // centroids' Voronoi cells are those parts; a graded density leaves some
            // imbalance (the Voronoi cells of the centroids are not the parts)
            assert!(counts <= bound + 1e-12, "count placement: max/mean {counts}");
            assert!(domain >= 2.0, "domain placement: max/mean {domain}");
            // deterministic: the same generators again, bit for bit
            assert_eq!(gens, count_balanced_generators(xs, 16));
        }
        // more cells than distinct coordinates along an axis and a single particle still give
        // finite generators, one per cell
        let few = vec![Vector::<2>::new(0.1, 0.1); 3];
        let g = count_balanced_generators(&few, 3);
        assert!(g.iter().all(|g| g.iter().all(|v| v.is_finite())) && g.len() == 3);
    }
}
