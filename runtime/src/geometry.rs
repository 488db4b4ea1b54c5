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

use csph_physics::Vector;
use csph_physics::boundary::Domain;
use serde::{Deserialize, Serialize};

use crate::config::Placement;

/// One neighbour relation of a cell: the image of `peer`'s generator at `image`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Link<const D: usize> {
    /// The neighbour cell.
    pub peer: usize,
    /// Lattice offset `k` (integers stored as f64; zero along non-periodic axes).
    pub offset: Vector<D>,
    /// `g_peer + k ⊙ L`, in this cell's frame.
    pub image: Vector<D>,
}

impl<const D: usize> Link<D> {
    /// The shift `k ⊙ L` a particle loses when it travels along this link.
    pub fn shift(&self, domain: &Domain<D>) -> Vector<D> {
        self.offset.component_mul(&domain.length())
    }
}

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
fn for_each_offset<const D: usize>(ranges: &[(i64, i64); D], mut f: impl FnMut(Vector<D>)) {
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
    gens: Vec<Vector<D>>,
    lo: Vector<D>,
    hi: Vector<D>,
    bin: f64,
    dims: [usize; D],
    start: Vec<u32>,
    items: Vec<u32>,
    len: Vector<D>,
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
    fn before(&self, other: &Image<D>) -> bool {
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

/// A link a cell needs at a rebuild: `cell` and `peer` through the image `offset` of the
/// peer's generator, in `cell`'s frame. The coordinator adds the reverse link.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LinkNeed<const D: usize> {
    /// The cell that needs the link.
    pub cell: u32,
    /// The other end.
    pub peer: u32,
    /// Lattice offset of the peer's image in `cell`'s frame.
    pub offset: Vector<D>,
    /// The smallest signed distance from a particle to the bisector that asked for the link
    /// (−∞ for a migration path): the link is needed at any halo band `b` with
    /// [`within_band`]`(dist, b)`, so needs drawn for a wider band serve every narrower one.
    pub dist: f64,
    /// Whether particles of `cell` go to `peer` (a migration path): the peer then awaits a
    /// batch of migrants from `cell`, and from no cell that sends it none.
    #[serde(default)]
    pub migrates: bool,
}

/// Whether a need at bisector distance `dist` is within the halo band `band` (the halo-choice
/// test, with a relative margin of 1e-6 for round-off).
#[inline]
pub fn within_band(dist: f64, band: f64) -> bool {
    dist < band * (1.0 + 1e-6)
}

/// Where one particle goes at a rebuild: the cell of its nearest generator image and that
/// image's offset (zero for a particle that stays).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target<const D: usize> {
    /// The cell.
    pub cell: usize,
    /// Offset of the cell's generator image nearest to the particle, in the sender's frame.
    pub offset: Vector<D>,
}

impl<const D: usize> Target<D> {
    /// The shift `k ⊙ L` the particle loses on its way to the target (as [`Link::shift`]).
    pub fn shift(&self, domain: &Domain<D>) -> Vector<D> {
        self.offset.component_mul(&domain.length())
    }
}

/// What the particles of cell `me` (positions `xs` in its frame) need from the new
/// decomposition: each particle's target cell and the links that the migration and the
/// halos will use. A particle `x` that goes to cell `c` (nearest image `g_c + k_c⊙L`) needs
/// `(me, c, k_c)` to get there, and once there a link `(c, b, k − k_c)` to every generator
/// image `g_b + k⊙L` whose bisector with `c` lies within the halo band: the signed distance
/// `(|x − g_b|² − |x − g_c|²) / (2 |g_b − g_c|) < band` (exactly the halo-choice test, with a
/// relative margin of 1e-6 for round-off). Such images lie within `|x − g_c| + 2·band` of
/// `x`, which bounds the query. Particles deeper than `ρ − band` inside their own cell, `ρ`
/// half the distance to the nearest other generator image, need nothing and are skipped.
///
/// Every pair of particles within `band` of each other in different cells gets its link
/// from both ends, so the links built from all cells' needs ([`links_from_needs`]) cover
/// every halo pair and every migrant, and a cell with one far particle links only to the
/// cells around that particle (not, as a radius test would, to every cell within that
/// radius).
pub fn link_needs<const D: usize>(
    me: usize,
    xs: &[Vector<D>],
    grid: &GeneratorGrid<D>,
    band: f64,
) -> (Vec<Target<D>>, Vec<LinkNeed<D>>) {
    link_needs_with(me, xs, grid, band, true)
}

/// Most candidate images the per-cell fast path of [`link_needs`] scans per particle; a cell
/// whose particles would need more (a far stray particle, a huge band) queries the grid per
/// particle instead.
const MAX_CANDIDATES: usize = 48;

/// The generator images any particle within `r0` of `me`'s generator can need, with the
/// marks of the needs found so far. A particle at `x`, `|x − g| ≤ r0`, has its nearest image
/// within `|x − g| ≤ r0` of `x`, and every image it needs within `d_c + 2·band` of `x`, so all
/// lie within `2 r0 + 2 band` of `g`: scanning that list gives what the grid queries give,
/// with the same distances computed the same way (so the same nearest image and the same
/// needs, bit for bit), at a fraction of the cost.
struct Candidates<const D: usize> {
    r0: f64,
    imgs: Vec<Image<D>>,
    /// `g_c` and `k ⊙ L` of each image (the grid's query computes `|g_c − (x − k⊙L)|²`).
    gens: Vec<Vector<D>>,
    kl: Vec<Vector<D>>,
    /// `|at_b − at_c|` for every pair of images.
    gap: Vec<f64>,
    d2: Vec<f64>,
    /// Needs `(me, c, k_c)`, by image; `(c, b, k_b − k_c)`, by image pair, with the
    /// smallest bisector distance that asked for it (∞: not needed).
    to: Vec<bool>,
    pair: Vec<f64>,
}

impl<const D: usize> Candidates<D> {
    /// The candidates of the particles of `me` outside its inner ball, if few enough: for a
    /// radius covering them all, or else 90 % of them.
    fn around(me: usize, xs: &[Vector<D>], grid: &GeneratorGrid<D>, skip: f64, bandm: f64) -> Option<Self> {
        let g = grid.generators()[me];
        let mut r: Vec<f64> = xs.iter().map(|x| (x - g).norm()).filter(|&r| r >= skip).collect();
        if r.is_empty() {
            return None;
        }
        let all = r.iter().cloned().fold(0.0, f64::max);
        let k = ((r.len() * 9) / 10).min(r.len() - 1);
        let (_, most, _) = r.select_nth_unstable_by(k, f64::total_cmp);
        let most = *most;
        for r0 in [all, most] {
            let mut imgs = Vec::new();
            grid.for_each_within(&g, (2.0 * r0 + 2.0 * bandm) * (1.0 + 1e-6), |im| imgs.push(im));
            if imgs.len() <= MAX_CANDIDATES && r0.is_finite() {
                let n = imgs.len();
                let gens = imgs.iter().map(|im| grid.gens[im.cell]).collect();
                let kl = imgs.iter().map(|im| im.offset.component_mul(&grid.len)).collect();
                let mut gap = vec![0.0; n * n];
                for (c, ic) in imgs.iter().enumerate() {
                    for (b, ib) in imgs.iter().enumerate() {
                        gap[c * n + b] = (ib.at - ic.at).norm();
                    }
                }
                return Some(Self {
                    r0,
                    imgs,
                    gens,
                    kl,
                    gap,
                    d2: vec![0.0; n],
                    to: vec![false; n],
                    pair: vec![f64::INFINITY; n * n],
                });
            }
        }
        None
    }

    /// Target of the particle at `x` (`|x − g| ≤ r0`), marking its needs.
    fn visit(&mut self, me: usize, x: &Vector<D>, bandm: f64) -> Target<D> {
        let n = self.imgs.len();
        let mut best = 0;
        for j in 0..n {
            let y = x - self.kl[j];
            self.d2[j] = (self.gens[j] - y).norm_squared();
            self.imgs[j].d2 = self.d2[j];
            if j > 0 && self.imgs[j].before(&self.imgs[best]) {
                best = j;
            }
        }
        let c = self.imgs[best];
        if !(c.cell == me && c.offset == Vector::<D>::zeros()) {
            self.to[best] = true;
        }
        let r = (c.d2.sqrt() + 2.0 * bandm) * (1.0 + 1e-9);
        let r2 = r * r;
        for b in 0..n {
            if b == best || self.d2[b] > r2 {
                continue;
            }
            let gap = self.gap[best * n + b];
            let dist = if gap == 0.0 {
                f64::NEG_INFINITY
            } else {
                (self.d2[b] - c.d2) / (2.0 * gap)
            };
            if dist < bandm {
                let slot = &mut self.pair[best * n + b];
                *slot = slot.min(dist);
            }
        }
        Target {
            cell: c.cell,
            offset: c.offset,
        }
    }

    fn drain_into(self, me: usize, set: &mut NeedSet<D>) {
        let n = self.imgs.len();
        for (c, ic) in self.imgs.iter().enumerate() {
            if self.to[c] {
                note(
                    set,
                    (me as u32, ic.cell as u32, offset_key(&ic.offset)),
                    f64::NEG_INFINITY,
                    true,
                );
            }
            for (b, ib) in self.imgs.iter().enumerate() {
                let dist = self.pair[c * n + b];
                if dist < f64::INFINITY {
                    note(
                        set,
                        (ic.cell as u32, ib.cell as u32, offset_key(&(ib.offset - ic.offset))),
                        dist,
                        false,
                    );
                }
            }
        }
    }
}

/// The needs found so far, `(cell, peer, offset)` with the smallest bisector distance and
/// whether particles migrate along it.
type NeedSet<const D: usize> = std::collections::BTreeMap<(u32, u32, [i64; D]), (f64, bool)>;

/// Adds a need, keeping its smallest distance (and the mark of a migration path).
fn note<const D: usize>(set: &mut NeedSet<D>, key: (u32, u32, [i64; D]), dist: f64, migrates: bool) {
    set.entry(key)
        .and_modify(|(d, m)| {
            *d = d.min(dist);
            *m |= migrates;
        })
        .or_insert((dist, migrates));
}

/// [`link_needs`], with (`fast`) or without the per-cell candidate list (the per-particle grid
/// queries it must agree with).
fn link_needs_with<const D: usize>(
    me: usize,
    xs: &[Vector<D>],
    grid: &GeneratorGrid<D>,
    band: f64,
    fast: bool,
) -> (Vec<Target<D>>, Vec<LinkNeed<D>>) {
    let g = grid.generators()[me];
    let zero = Vector::<D>::zeros();
    let inner = grid
        .nearest_where(&g, |im| !(im.cell == me && im.offset == zero))
        .map_or(f64::INFINITY, |im| 0.5 * im.d2.sqrt());
    // the margin of `within_band`
    let bandm = band * (1.0 + 1e-6);
    // relative margin: the skip must never drop a particle the full test would keep
    let skip = (inner - bandm) * (1.0 - 1e-9);
    let mut set = NeedSet::<D>::new();
    let mut targets = Vec::with_capacity(xs.len());
    let mut cand = if fast {
        Candidates::around(me, xs, grid, skip, bandm)
    } else {
        None
    };
    for x in xs {
        let r = (x - g).norm();
        if r < skip {
            targets.push(Target { cell: me, offset: zero });
            continue;
        }
        if let Some(cd) = cand.as_mut()
            && r <= cd.r0
        {
            targets.push(cd.visit(me, x, bandm));
            continue;
        }
        let Some(c) = grid.nearest(x) else {
            targets.push(Target { cell: me, offset: zero });
            continue;
        };
        if !(c.cell == me && c.offset == zero) {
            note(
                &mut set,
                (me as u32, c.cell as u32, offset_key(&c.offset)),
                f64::NEG_INFINITY,
                true,
            );
        }
        let dc = c.d2.sqrt();
        grid.for_each_within(x, (dc + 2.0 * bandm) * (1.0 + 1e-9), |b| {
            if b.cell == c.cell && b.offset == c.offset {
                return;
            }
            let gap = (b.at - c.at).norm();
            let dist = if gap == 0.0 {
                f64::NEG_INFINITY
            } else {
                (b.d2 - c.d2) / (2.0 * gap)
            };
            if dist < bandm {
                note(
                    &mut set,
                    (c.cell as u32, b.cell as u32, offset_key(&(b.offset - c.offset))),
                    dist,
                    false,
                );
            }
        });
        targets.push(Target {
            cell: c.cell,
            offset: c.offset,
        });
    }
    if let Some(cd) = cand {
        cd.drain_into(me, &mut set);
    }
    let needs = set
        .into_iter()
        .map(|((cell, peer, k), (dist, migrates))| LinkNeed {
            cell,
            peer,
            offset: Vector::<D>::from_fn(|a, _| k[a] as f64),
            dist,
            migrates,
        })
        .collect();
    (targets, needs)
}

/// The links of every cell from the cells' needs ([`link_needs`]) within the halo band
/// `band` (needs drawn for a band at least as wide): each need and its reverse
/// `(peer, cell, −k)`, sorted by `(peer, k)`, image `g_peer + k⊙L`. The coordinator's work is
/// linear in the number of needs.
pub fn links_from_needs<const D: usize>(
    gens: &[Vector<D>],
    needs: &[LinkNeed<D>],
    band: f64,
    domain: &Domain<D>,
) -> Vec<Vec<Link<D>>> {
    let n = gens.len();
    let len = domain.length();
    let mut sets = vec![std::collections::BTreeSet::<(usize, [i64; D])>::new(); n];
    for nd in needs {
        let (a, b) = (nd.cell as usize, nd.peer as usize);
        if a >= n || b >= n || !within_band(nd.dist, band) {
            continue;
        }
        let k = offset_key(&nd.offset);
        if a == b && k.iter().all(|&v| v == 0) {
            continue;
        }
        sets[a].insert((b, k));
        sets[b].insert((a, k.map(|v| -v)));
    }
    sets.into_iter()
        .map(|set| {
            set.into_iter()
                .map(|(peer, k)| {
                    let offset = Vector::<D>::from_fn(|a, _| k[a] as f64);
                    Link {
                        peer,
                        offset,
                        image: gens[peer] + offset.component_mul(&len),
                    }
                })
                .collect()
        })
        .collect()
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

/// Generator shifts of the balancer, cell by cell:
/// `Δr_i = (1 − σ) Δr_mc,i + σ Σ_j Δg_ij`, `Δg_ij = κ (L_i − L_j)/(L_i + L_j) (g_i − g_j)`
/// over the Voronoi neighbours `j ≠ i` among the links (Gabriel test: no other generator is
/// nearer to the midpoint of `g_i` and `g_j`; periodic images as given by the links). A loaded
/// cell's neighbours move towards it (so it shrinks). The total is clamped to a quarter of
/// the distance to the nearest linked generator, so two generators that approach each other
/// never cross each other's bisector.
pub fn balance_shifts<const D: usize>(
    gens: &[Vector<D>],
    links: &[Vec<Link<D>>],
    load: &[f64],
    flow: &[Vector<D>],
    sigma: f64,
    gain: f64,
) -> Vec<Vector<D>> {
    (0..gens.len())
        .map(|i| {
            let mut bal = Vector::<D>::zeros();
            let d_min = links[i]
                .iter()
                .map(|l| (gens[i] - l.image).norm())
                .fold(f64::INFINITY, f64::min);
            // only Voronoi neighbours push (the links also hold farther cells, for migration)
            for a in gabriel_neighbours(gens, links, i) {
                let l = &links[i][a];
                let r = gens[i] - l.image;
                let (li, lj) = (load[i], load[l.peer]);
                let s = li + lj;
                if s > 0.0 {
                    bal += r * (gain * (li - lj) / s);
                }
            }
            let mut dr = flow[i] * (1.0 - sigma) + bal * sigma;
            let cap = 0.25 * d_min;
            let n = dr.norm();
            if n > cap && n > 0.0 {
                dr *= cap / n;
            }
            if !dr.iter().all(|v| v.is_finite()) {
                dr = Vector::zeros();
            }
            dr
        })
        .collect()
}

/// The Voronoi neighbours `j ≠ i` among the links of `i` (Gabriel test: no other linked
/// generator nearer to the midpoint of `g_i` and the image of `g_j`), as indices into
/// `links[i]`.
fn gabriel_neighbours<const D: usize>(gens: &[Vector<D>], links: &[Vec<Link<D>>], i: usize) -> Vec<usize> {
    let mut out = Vec::new();
    for (a, l) in links[i].iter().enumerate() {
        if l.peer == i {
            continue;
        }
        let mid = (gens[i] + l.image) * 0.5;
        let d2 = (mid - gens[i]).norm_squared();
        if links[i]
            .iter()
            .enumerate()
            .any(|(b, k)| b != a && (mid - k.image).norm_squared() < d2)
        {
            continue;
        }
        out.push(a);
    }
    out
}

/// Generator shifts of the balancer, method `extent` (the default): the same neighbour load
/// diffusion as [`balance_shifts`], `Δr_i = (1 − σ) Δr_mc,i + b_i`, with three changes that
/// let a crowded start spread out in a few windows instead of hundreds:
///
/// * **the cell's own extent as the length scale**: `Δg_ij = κ (L_i − L_j)/(L_i + L_j)
///   (g_i − g_j) · max(1, R_i / |g_i − g_j|)`, `R_i` the RMS distance of the cell's particles
///   from its generator (reported by the cell). A huge cell whose generator sits at its edge,
///   next to crowded light neighbours, moves by a fraction of its own size (into its empty
///   part), not of the tiny distance to those neighbours; for cells of similar size
///   (`R_i < |g_i − g_j|`) nothing changes;
/// * **a relative limit instead of the absolute cap** ([`limit_relative_moves`]): every linked
///   pair may change its separation vector by at most half its length, so generators never
///   cross or coincide, while a crowded group can move together (the old cap, a quarter of the
///   distance to the nearest generator, kept crowded generators nearly still);
/// * **second-order diffusion** (momentum, Muthukrishnan, Ghosh & Schultz 1998):
///   `b_i = β σ Σ_j Δg_ij + (β − 1) b_i,prev` with `b_i,prev` the balancing part applied in the
///   previous window; β = 1 is the plain first-order step, 1 < β < 2 propagates a load
///   imbalance across the cells in O(cells across) windows instead of O(cells across²).
///
/// **Empty cells** (`extent` 0: no particles, e.g. the part of a [`Placement::Domain`]
/// lattice the matter has not reached) are pulled towards the matter: the balancing part of
/// an empty cell's move is `β σ κ (t_i − g_i) + (β − 1) b_i,prev`, `t_i` the nearest
/// generator (or periodic image) of a cell with particles, at most half the distance
/// `|t_i − g_i|` so that it never overshoots. Diffusion alone would leave a cell that has
/// no particles and no linked loaded neighbour where it is: cells are linked only through
/// their particles, and an empty cell's neighbours are empty too. The box lengths of the
/// periodic images are read off the links (an axis that no link crosses is taken as not
/// periodic); when no cell has particles nothing is pulled.
#[allow(clippy::too_many_arguments)]
pub fn balance_shifts_extent<const D: usize>(
    gens: &[Vector<D>],
    links: &[Vec<Link<D>>],
    load: &[f64],
    flow: &[Vector<D>],
    sigma: f64,
    gain: f64,
    extent: &[f64],
    prev: &[Vector<D>],
    momentum: f64,
) -> Vec<Vector<D>> {
    let n = gens.len();
    let mut dr: Vec<Vector<D>> = (0..n)
        .map(|i| {
            let mut bal = Vector::<D>::zeros();
            for a in gabriel_neighbours(gens, links, i) {
                let l = &links[i][a];
                let (li, lj) = (load[i], load[l.peer]);
                let s = li + lj;
                let r = gens[i] - l.image;
                let d = r.norm();
                if !(s > 0.0 && d > 0.0) {
                    continue;
                }
                let stretch = extent.get(i).map_or(1.0, |&e| if e > d { e / d } else { 1.0 });
                bal += r * (gain * (li - lj) / s * stretch);
            }
            let p = prev.get(i).copied().unwrap_or_else(Vector::zeros);
            let d = flow[i] * (1.0 - sigma) + bal * (momentum * sigma) + p * (momentum - 1.0);
            if d.iter().all(|v| v.is_finite()) {
                d
            } else {
                Vector::zeros()
            }
        })
        .collect();
    pull_empty_cells(gens, links, flow, sigma, gain, extent, prev, momentum, &mut dr);
    limit_relative_moves(gens, links, &mut dr, 0.5);
    dr
}

/// The empty cells' moves of [`balance_shifts_extent`]: every cell `i` with `extent[i] == 0`
/// gets `(1 − σ) Δr_mc,i + min(1, |t_i − g_i| / 2 |b|) b`,
/// `b = β σ κ (t_i − g_i) + (β − 1) b_i,prev`, `t_i` the nearest generator image of a cell
/// with `extent > 0` (ties: the lower cell id, then the first image).
#[allow(clippy::too_many_arguments)]
fn pull_empty_cells<const D: usize>(
    gens: &[Vector<D>],
    links: &[Vec<Link<D>>],
    flow: &[Vector<D>],
    sigma: f64,
    gain: f64,
    extent: &[f64],
    prev: &[Vector<D>],
    momentum: f64,
    dr: &mut [Vector<D>],
) {
    let n = gens.len().min(extent.len()).min(dr.len());
    let loaded = |j: usize| extent.get(j).is_some_and(|&e| e > 0.0);
    if !(0..n).any(|i| !loaded(i)) || !(0..n).any(loaded) {
        return;
    }
    // box lengths of the periodic axes, from the links' images: image = g_peer + k ⊙ L
    let mut len: [Option<f64>; D] = [None; D];
    for l in links.iter().flatten() {
        for (a, slot) in len.iter_mut().enumerate() {
            if slot.is_none() && l.offset[a] != 0.0 && l.peer < gens.len() {
                let v = (l.image[a] - gens[l.peer][a]) / l.offset[a];
                if v.is_finite() && v > 0.0 {
                    *slot = Some(v);
                }
            }
        }
    }
    let ranges: [(i64, i64); D] = std::array::from_fn(|a| if len[a].is_some() { (-1, 1) } else { (0, 0) });
    let len = Vector::<D>::from_fn(|a, _| len[a].unwrap_or(0.0));
    for i in (0..n).filter(|&i| !loaded(i)) {
        let g = gens[i];
        let mut best: Option<(f64, Vector<D>)> = None;
        for (j, gj) in gens.iter().enumerate().take(n) {
            if !loaded(j) {
                continue;
            }
            for_each_offset(&ranges, |k| {
                let t = gj + k.component_mul(&len);
                let d2 = (t - g).norm_squared();
                if best.is_none_or(|(b, _)| d2 < b) {
                    best = Some((d2, t));
                }
            });
        }
        let Some((d2, t)) = best else { continue };
        let p = prev.get(i).copied().unwrap_or_else(Vector::zeros);
        let mut b = (t - g) * (momentum * sigma * gain) + p * (momentum - 1.0);
        let (bn, cap) = (b.norm(), 0.5 * d2.sqrt());
        if bn > cap && bn > 0.0 {
            b *= cap / bn;
        }
        let f = flow.get(i).copied().unwrap_or_else(Vector::zeros);
        let d = f * (1.0 - sigma) + b;
        if d.iter().all(|v| v.is_finite()) {
            dr[i] = d;
        }
    }
}

/// Limits the relative moves: every linked pair `i ≠ j` may change its separation vector by
/// at most `frac` of its length, `|Δr_i − Δr_j| ≤ frac |g_i − g_j|`, so no two linked
/// generators cross or coincide. A pair in violation is first brought within the limit by
/// changing the move of the slower of the two (the faster keeps its move and pushes or drags
/// the slower along: a crowded group moves together), pair by pair for up to 32 sweeps;
/// whatever still violates is then scaled down, both moves of a pair by the factor that just
/// satisfies it (factors only fall; all zero satisfies every pair), for up to 64 passes, and
/// the moves of pairs still in violation after that are dropped.
pub fn limit_relative_moves<const D: usize>(
    gens: &[Vector<D>],
    links: &[Vec<Link<D>>],
    dr: &mut [Vector<D>],
    frac: f64,
) {
    let n = gens.len();
    let excess = |dr: &[Vector<D>], i: usize, l: &Link<D>| -> Option<f64> {
        if l.peer == i {
            return None;
        }
        let lim = frac * (gens[i] - l.image).norm();
        let v = (dr[i] - dr[l.peer]).norm();
        (v > lim).then(|| 0.999 * lim / v)
    };
    for _sweep in 0..32 {
        let mut bad = false;
        for i in 0..n {
            for l in &links[i] {
                if let Some(c) = excess(dr, i, l) {
                    bad = true;
                    let j = l.peer;
                    let (fast, slow) = if dr[i].norm() >= dr[j].norm() { (i, j) } else { (j, i) };
                    dr[slow] = dr[fast] - (dr[fast] - dr[slow]) * c;
                }
            }
        }
        if !bad {
            return;
        }
    }
    for pass in 0..=64 {
        let mut bad = false;
        for i in 0..n {
            for l in &links[i] {
                if let Some(c) = excess(dr, i, l) {
                    bad = true;
                    let c = if pass < 64 { c } else { 0.0 };
                    dr[i] *= c;
                    dr[l.peer] *= c;
                }
            }
        }
        if !bad {
            break;
        }
    }
}

/// A periodic image offset (whole box lengths per axis) as an exact integer key.
fn offset_key<const D: usize>(k: &Vector<D>) -> [i64; D] {
    std::array::from_fn(|a| k[a].round() as i64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_box<const D: usize>(periodic: bool) -> Domain<D> {
        Domain {
            min: Vector::<D>::zeros(),
            max: Vector::<D>::repeat(1.0),
            periodic: [periodic; D],
        }
    }

    /// One cell on a long, thin box periodic across (the jet's 1.2 x 0.2 mm, periodic in y):
    /// its generator's nearest other images are its own at ±L_y, and particles near the
    /// periodic faces need links to them. (The grid of a single generator used a 1 m bin, so
    /// the first search found only images ~1 m away, every particle was deeper than half
    /// that, and the cell ran as if the axis were not periodic: 106 steps on the coarse jet
    /// against the single-cell driver's 98.)
    #[test]
    fn a_single_cell_links_to_its_own_periodic_images() {
        let d = Domain::<2> {
            min: Vector::<2>::zeros(),
            max: Vector::<2>::new(1.2e-3, 0.2e-3),
            periodic: [false, true],
        };
        let g = Vector::<2>::new(0.18e-3, 0.1e-3);
        let grid = GeneratorGrid::new(&[g], &d);
        let other = grid
            .nearest_where(&g, |im| im.offset != Vector::<2>::zeros())
            .expect("an image");
        assert!(
            (other.d2.sqrt() - 0.2e-3).abs() < 1e-12,
            "nearest other image at {:e}",
            other.d2.sqrt()
        );
        assert_eq!(other.offset[0], 0.0);
        let xs = [Vector::<2>::new(0.01e-3, 0.195e-3), Vector::<2>::new(0.3e-3, 0.004e-3)];
        let (targets, needs) = link_needs(0, &xs, &grid, 3e-5);
        assert!(targets.iter().all(|t| t.cell == 0 && t.offset == Vector::<2>::zeros()));
        for k in [1.0, -1.0] {
            assert!(
                needs
                    .iter()
                    .any(|n| n.cell == 0 && n.peer == 0 && n.offset == Vector::<2>::new(0.0, k)),
                "no need for the image at offset {k}: {needs:?}"
            );
        }
    }

    #[test]
    fn lattice_shapes_follow_the_box() {
        assert_eq!(lattice_shape::<2>(16, &Vector::<2>::new(1.0, 1.0)), [4, 4]);
        assert_eq!(lattice_shape::<2>(8, &Vector::<2>::new(2.0, 1.0)), [4, 2]);
        assert_eq!(lattice_shape::<1>(7, &Vector::<1>::new(1.0)), [7]);
        assert_eq!(lattice_shape::<3>(8, &Vector::<3>::new(1.0, 1.0, 1.0)), [2, 2, 2]);
    }

    /// Links of cells whose particles, in box coordinates, are assigned to their nearest
    /// generator (the state after a rebuild's migration).
    fn links_of<const D: usize>(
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
    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    fn lattice2(n: usize) -> Vec<Vector<2>> {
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
    fn links_are_symmetric_and_include_self_images() {
        let d = unit_box::<2>(true);
        let gens = initial_generators::<2>(Placement::Grid, 4, &Vector::zeros(), &Vector::repeat(1.0));
        let (_, links) = links_of(&lattice2(20), &gens, 0.05, &d);
        for (a, la) in links.iter().enumerate() {
            assert!(!la.is_empty());
            for l in la {
                let back = links[l.peer].iter().any(|m| m.peer == a && m.offset == -l.offset);
                assert!(back, "link {a} -> {} {:?} has no reverse", l.peer, l.offset);
            }
        }
        // one cell in a periodic box is its own neighbour through its 8 images
        let (_, one) = links_of(&lattice2(20), &[Vector::<2>::new(0.5, 0.5)], 0.05, &d);
        assert_eq!(one[0].len(), 8);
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
    fn needed_links_cover_every_halo_pair_and_migrant() {
        // irregular generators and particles; after assignment, every two particles of
        // different cells (or of one cell through an image) within the band must be linked
        // through the right image, and every particle's target must be linked to its cell
        let mut seed = 11;
        for periodic in [false, true] {
            let d = unit_box::<2>(periodic);
            let gens: Vec<Vector<2>> = (0..23)
                .map(|_| Vector::<2>::new(lcg(&mut seed), lcg(&mut seed)))
                .collect();
            let xs: Vec<Vector<2>> = (0..1500)
                .map(|_| Vector::<2>::new(lcg(&mut seed), lcg(&mut seed)))
                .collect();
            let band = 0.06;
            let (own, links) = links_of(&xs, &gens, band, &d);
            assert_covered(&own, &links, band, &d);
            // move the generators: the particles' targets must be reachable
            let moved: Vec<Vector<2>> = gens
                .iter()
                .map(|g| g + Vector::<2>::new(0.05 * (lcg(&mut seed) - 0.5), 0.05 * (lcg(&mut seed) - 0.5)))
                .collect();
            let grid = GeneratorGrid::new(&moved, &d);
            let mut needs = Vec::new();
            let mut targets = Vec::new();
            for (c, xs) in own.iter().enumerate() {
                let (t, n) = link_needs(c, xs, &grid, band);
                targets.push(t);
                needs.extend(n);
            }
            let links = links_from_needs(&moved, &needs, band, &d);
            // the needs marked as migration paths are exactly the ways the particles leave by
            // (the receivers await a batch along each, so a missing mark would lose migrants
            // and a stray one hang a cell)
            let marked: std::collections::BTreeSet<(u32, u32, [i64; 2])> = needs
                .iter()
                .filter(|n| n.migrates)
                .map(|n| (n.cell, n.peer, offset_key(&n.offset)))
                .collect();
            let paths: std::collections::BTreeSet<(u32, u32, [i64; 2])> = targets
                .iter()
                .enumerate()
                .flat_map(|(c, ts)| {
                    ts.iter()
                        .filter(move |t| !(t.cell == c && t.offset == Vector::<2>::zeros()))
                        .map(move |t| (c as u32, t.cell as u32, offset_key(&t.offset)))
                })
                .collect();
            assert!(
                paths.iter().any(|p| p.0 != p.1),
                "the moved generators take particles across"
            );
            assert_eq!(marked, paths);
            for (c, ts) in targets.iter().enumerate() {
                for (t, x) in ts.iter().zip(&own[c]) {
                    let best = grid.nearest(x).expect("generators exist");
                    assert_eq!((t.cell, t.offset), (best.cell, best.offset));
                    if !(t.cell == c && t.offset == Vector::<2>::zeros()) {
                        assert!(links[c].iter().any(|l| l.peer == t.cell && l.offset == t.offset));
                    }
                }
            }
            // and after the migration the halos are covered too
            let mut after = vec![Vec::new(); moved.len()];
            for (c, ts) in targets.iter().enumerate() {
                for (t, x) in ts.iter().zip(&own[c]) {
                    after[t.cell].push(x - t.offset.component_mul(&d.length()));
                }
            }
            assert_covered(&after, &links, band, &d);
        }
    }

    /// Every two particles of different cells (or of one cell through an image) within
    /// `band` of each other are linked through the right image.
    fn assert_covered(own: &[Vec<Vector<2>>], links: &[Vec<Link<2>>], band: f64, d: &Domain<2>) {
        let len = d.length();
        let r: (i64, i64) = if d.periodic[0] { (-1, 1) } else { (0, 0) };
        for a in 0..own.len() {
            for b in 0..own.len() {
                for_each_offset(&[r, r], |k| {
                    if a == b && k == Vector::<2>::zeros() {
                        return;
                    }
                    let shift = k.component_mul(&len);
                    let close = own[a]
                        .iter()
                        .any(|x| own[b].iter().any(|y| (y + shift - x).norm() < band));
                    if close {
                        assert!(
                            links[a].iter().any(|l| l.peer == b && l.offset == k),
                            "cells {a}, {b} through {k:?} interact but are not linked"
                        );
                    }
                });
            }
        }
    }

    #[test]
    fn the_candidate_list_gives_the_grid_queries_needs_bit_for_bit() {
        // the fast path of link_needs (one candidate list per cell) against per-particle grid
        // queries: the same targets and the same needs, exactly, for cells whose particles
        // sit in their own region, drifted into neighbours' (moved generators), scattered
        // far (strays beyond the list's radius), in 1D, 2D and 3D, periodic or not
        fn compare<const D: usize>(seed: &mut u64, periodic: bool, cells: usize, n: usize, band: f64, stray: f64) {
            let d = unit_box::<D>(periodic);
            let gens: Vec<Vector<D>> = (0..cells).map(|_| Vector::<D>::from_fn(|_, _| lcg(seed))).collect();
            let xs: Vec<Vector<D>> = (0..n).map(|_| Vector::<D>::from_fn(|_, _| lcg(seed))).collect();
            let mut own = vec![Vec::new(); cells];
            for (c, x) in assign_initial(&xs, &gens, &d) {
                own[c].push(x);
            }
            // a few particles far outside their cell (a jet's tip, a stray)
            for (c, o) in own.iter_mut().enumerate() {
                if c % 3 == 0 && !o.is_empty() {
                    o[0] = Vector::<D>::from_fn(|_, _| stray * (lcg(seed) - 0.5) + 0.5);
                }
            }
            let moved: Vec<Vector<D>> = gens
                .iter()
                .map(|g| g + Vector::<D>::from_fn(|_, _| 0.1 * (lcg(seed) - 0.5)))
                .collect();
            let mut fast_used = 0;
            for gs in [&gens, &moved] {
                let grid = GeneratorGrid::new(gs, &d);
                for (c, xs) in own.iter().enumerate() {
                    let (tf, nf) = link_needs_with(c, xs, &grid, band, true);
                    let (ts, ns) = link_needs_with(c, xs, &grid, band, false);
                    assert_eq!(tf, ts, "targets of cell {c} ({D}D, periodic {periodic})");
                    assert_eq!(nf, ns, "needs of cell {c} ({D}D, periodic {periodic})");
                    let skip = 0.0;
                    fast_used += usize::from(Candidates::around(c, xs, &grid, skip, band).is_some());
                }
            }
            // the comparison is only worth something if the fast path ran
            assert!(fast_used > 0, "no cell took the candidate list ({D}D)");
        }
        let mut seed = 5;
        for periodic in [false, true] {
            compare::<1>(&mut seed, periodic, 9, 400, 0.03, 1.0);
            compare::<2>(&mut seed, periodic, 23, 2000, 0.05, 1.0);
            compare::<2>(&mut seed, periodic, 40, 3000, 0.02, 3.0);
            compare::<3>(&mut seed, periodic, 27, 3000, 0.08, 1.0);
        }
    }

    #[test]
    fn needs_drawn_for_a_wider_band_give_the_narrower_bands_needs_exactly() {
        // the coordinator's speculative rebuild round: needs drawn with a band hint, then
        // filtered at the exact band, must be the needs drawn at the exact band (keys and
        // distances, bit for bit) and the targets the same; a hint as wide as 1.5x and one
        // only just wider, moved generators, strays, 1D to 3D, periodic or not
        fn compare<const D: usize>(seed: &mut u64, periodic: bool, cells: usize, n: usize, band: f64) {
            let d = unit_box::<D>(periodic);
            let gens: Vec<Vector<D>> = (0..cells).map(|_| Vector::<D>::from_fn(|_, _| lcg(seed))).collect();
            let xs: Vec<Vector<D>> = (0..n).map(|_| Vector::<D>::from_fn(|_, _| lcg(seed))).collect();
            let mut own = vec![Vec::new(); cells];
            for (c, x) in assign_initial(&xs, &gens, &d) {
                own[c].push(x);
            }
            for (c, o) in own.iter_mut().enumerate() {
                if c % 4 == 1 && !o.is_empty() {
                    o[0] = Vector::<D>::from_fn(|_, _| 2.0 * (lcg(seed) - 0.5) + 0.5);
                }
            }
            let moved: Vec<Vector<D>> = gens
                .iter()
                .map(|g| g + Vector::<D>::from_fn(|_, _| 0.1 * (lcg(seed) - 0.5)))
                .collect();
            let grid = GeneratorGrid::new(&moved, &d);
            let mut dropped = 0;
            for (c, xs) in own.iter().enumerate() {
                let (t, exact) = link_needs(c, xs, &grid, band);
                for wide in [1.5 * band, band * (1.0 + 1e-3)] {
                    let (tw, nw) = link_needs(c, xs, &grid, wide);
                    assert_eq!(t, tw, "targets of cell {c} ({D}D, periodic {periodic})");
                    let kept: Vec<LinkNeed<D>> = nw.iter().filter(|n| within_band(n.dist, band)).cloned().collect();
                    dropped += nw.len() - kept.len();
                    assert_eq!(kept, exact, "needs of cell {c} ({D}D, periodic {periodic})");
                }
            }
            // the filter must have had something to drop
            assert!(dropped > 0, "the wider band asked for no extra link ({D}D)");
            let all =
                |b: f64| -> Vec<LinkNeed<D>> { (0..cells).flat_map(|c| link_needs(c, &own[c], &grid, b).1).collect() };
            assert_eq!(
                links_from_needs(&moved, &all(1.5 * band), band, &d),
                links_from_needs(&moved, &all(band), band, &d)
            );
        }
        let mut seed = 11;
        for periodic in [false, true] {
            compare::<1>(&mut seed, periodic, 9, 400, 0.03);
            compare::<2>(&mut seed, periodic, 23, 2000, 0.05);
            compare::<3>(&mut seed, periodic, 27, 3000, 0.08);
        }
    }

    #[test]
    fn a_far_particle_links_only_to_the_cells_around_it() {
        // 16 cells on [0, 1]²; cell 0 (corner) also owns a particle far out past its corner,
        // still in its Voronoi region. A radius test would link cell 0 to every cell within
        // twice that radius (all of them); the particle test links it to its neighbours.
        let d = Domain {
            min: Vector::<2>::repeat(-5.0),
            max: Vector::<2>::repeat(5.0),
            periodic: [false; 2],
        };
        let gens = initial_generators::<2>(Placement::Grid, 16, &Vector::zeros(), &Vector::repeat(1.0));
        let mut xs = lattice2(40);
        xs.push(Vector::<2>::new(-2.0, -2.0));
        let (own, links) = links_of(&xs, &gens, 0.06, &d);
        assert!(own[0].contains(&Vector::<2>::new(-2.0, -2.0)));
        let mut peers: Vec<usize> = links[0].iter().map(|l| l.peer).collect();
        peers.dedup();
        // the Voronoi neighbours of the corner cell, and its diagonal neighbour (whose
        // bisector passes within the band of cell 0's particles)
        assert_eq!(peers, vec![1, 4, 5]);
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

    #[test]
    fn balance_moves_neighbours_towards_the_loaded_cell() {
        let d = unit_box::<1>(false);
        let gens = vec![Vector::<1>::new(0.25), Vector::<1>::new(0.75)];
        let xs: Vec<Vector<1>> = (0..20).map(|i| Vector::<1>::new((i as f64 + 0.5) / 20.0)).collect();
        let (_, links) = links_of(&xs, &gens, 0.05, &d);
        let s = balance_shifts(&gens, &links, &[0.9, 0.3], &[Vector::zeros(); 2], 1.0, 0.25);
        // loaded cell 0 moves away from 1 (negative), cell 1 moves towards 0 (negative too)
        assert!(s[0][0] < 0.0 && s[1][0] < 0.0, "{s:?}");
        // clamp: at most a quarter of the distance 0.5
        assert!(s.iter().all(|v| v.norm() <= 0.125 + 1e-15));
    }

    /// The synthetic static test: particles uniform on a lattice of `lat × lat` in the
    /// periodic unit square, generators crowded into the first half along x, each cell's load
    /// its particle count; iterated as the coordinator does (links redrawn from the particles
    /// every window, the shifts added to the generators). `extent: false` runs the one-step
    /// method with the absolute cap ([`balance_shifts`]). Returns the imbalance (max / mean
    /// particles) per window and the smallest distance between two generators seen.
    fn crowded_run(cells: usize, lat: usize, windows: usize, extent: bool, momentum: f64) -> (Vec<f64>, f64) {
        crowded_run_n(cells, lat, windows, extent, momentum, 0.5, 0.0)
    }

    fn crowded_run_n(
        cells: usize,
        lat: usize,
        windows: usize,
        extent: bool,
        momentum: f64,
        fraction: f64,
        noise: f64,
    ) -> (Vec<f64>, f64) {
        let mut seed = 7u64;
        let d = unit_box::<2>(true);
        let xs = lattice2(lat);
        let mut gens = initial_generators::<2>(
            Placement::Crowded { fraction },
            cells,
            &Vector::zeros(),
            &Vector::repeat(1.0),
        );
        let (sigma, gain) = (0.5, 0.5);
        let flow = vec![Vector::zeros(); cells];
        let mut prev = vec![Vector::<2>::zeros(); cells];
        let mut imb = Vec::new();
        let mut d_min = f64::INFINITY;
        for _ in 0..=windows {
            let (own, links) = links_of(&xs, &gens, 0.02, &d);
            let load: Vec<f64> = own.iter().map(|o| o.len() as f64).collect();
            let mean = load.iter().sum::<f64>() / cells as f64;
            imb.push(load.iter().cloned().fold(0.0, f64::max) / mean);
            let load: Vec<f64> = load
                .iter()
                .map(|l| l * (1.0 + noise * (2.0 * lcg(&mut seed) - 1.0)))
                .collect();
            for (a, ga) in gens.iter().enumerate() {
                for gb in &gens[a + 1..] {
                    let mut r = ga - gb;
                    r.iter_mut().for_each(|v| *v -= v.round());
                    d_min = d_min.min(r.norm());
                }
            }
            let s = if extent {
                let radius: Vec<f64> = own
                    .iter()
                    .zip(&gens)
                    .map(|(o, g)| {
                        let s2: f64 = o.iter().map(|x| (x - g).norm_squared()).sum();
                        if o.is_empty() {
                            0.0
                        } else {
                            (s2 / o.len() as f64).sqrt()
                        }
                    })
                    .collect();
                let s = balance_shifts_extent(&gens, &links, &load, &flow, sigma, gain, &radius, &prev, momentum);
                prev = s.clone();
                s
            } else {
                balance_shifts(&gens, &links, &load, &flow, sigma, gain)
            };
            for (g, s) in gens.iter_mut().zip(&s) {
                *g += s;
            }
        }
        (imb, d_min)
    }

    #[test]
    fn the_extent_balancer_converges_from_a_crowded_start() {
        // 64 particles per cell at 64 and 256 cells; the crowded start's imbalance 2.5 / 4.5
        for (cells, lat, windows) in [(64, 64, 10), (256, 128, 20)] {
            let (imb, d_min) = crowded_run(cells, lat, 30, true, 1.5);
            let (first_order, _) = crowded_run(cells, lat, 30, true, 1.0);
            let (old, _) = crowded_run(cells, lat, 30, false, 1.0);
            eprintln!(
                "cells {cells}:\n  extent, β 1.5 {imb:.2?}\n  extent, β 1 {first_order:.2?}\n  one step, absolute cap {old:.2?}\n  closest generators {d_min:.3e}"
            );
            assert!(imb[0] > 2.4, "the start is crowded: {}", imb[0]);
            // below 1.3 within `windows` windows, and it stays below 1.4 (no oscillation)
            let k = imb.iter().position(|&v| v < 1.3).expect("reaches 1.3");
            assert!(k <= windows, "cells {cells}: {k} windows to 1.3: {imb:.2?}");
            assert!(imb[k..].iter().all(|&v| v < 1.4), "cells {cells}: {imb:.2?}");
            // the old method is far from it after as many windows
            let k_old = old.iter().position(|&v| v < 1.3).unwrap_or(old.len());
            assert!(k_old > k + 3, "cells {cells}: old {old:.2?}");
            // generators never cross or coincide: no pair closer than a tenth of the crowded
            // lattice's spacing along x
            let side = (cells as f64).sqrt();
            assert!(d_min > 0.1 * 0.5 / side, "cells {cells}: closest generators {d_min}");
        }
    }

    #[test]
    #[ignore]
    fn noisy_variants() {
        for (cells, lat, fraction) in [(16, 64, 0.25), (64, 64, 0.25)] {
            for noise in [0.0, 0.3] {
                for (ext, beta) in [(false, 1.0), (true, 1.0), (true, 1.5)] {
                    let (imb, _) = crowded_run_n(cells, lat, 100, ext, beta, fraction, noise);
                    eprintln!(
                        "cells {cells} noise {noise} extent {ext} beta {beta}: {:.2?}",
                        imb.iter().step_by(10).collect::<Vec<_>>()
                    );
                }
            }
        }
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

    #[test]
    fn empty_cells_are_pulled_towards_the_matter() {
        // matter only on [0, 0.3] of a periodic-in-y box: a domain lattice of 4 x 2 leaves
        // the cells of the two right columns empty, with no links to anyone (their
        // neighbours hold no particles either); the balancer moves them towards the matter,
        // never past the nearest loaded generator, and leaves no NaN
        let d = Domain {
            min: Vector::<2>::zeros(),
            max: Vector::<2>::new(1.0, 0.5),
            periodic: [false, true],
        };
        let gens = initial_generators::<2>(Placement::Domain, 8, &d.min, &d.max);
        let xs: Vec<Vector<2>> = lattice2(40)
            .into_iter()
            .map(|x| Vector::<2>::new(0.3 * x[0], 0.5 * x[1]))
            .collect();
        let (own, links) = links_of(&xs, &gens, 0.02, &d);
        let empty: Vec<usize> = (0..8).filter(|&c| own[c].is_empty()).collect();
        assert!(empty.len() >= 4, "{empty:?}");
        for &c in &empty {
            assert!(links[c].is_empty(), "empty cell {c} has links");
        }
        let load: Vec<f64> = own.iter().map(|o| o.len() as f64).collect();
        let radius: Vec<f64> = own
            .iter()
            .zip(&gens)
            .map(|(o, g)| {
                if o.is_empty() {
                    0.0
                } else {
                    (o.iter().map(|x| (x - g).norm_squared()).sum::<f64>() / o.len() as f64).sqrt()
                }
            })
            .collect();
        let flow = vec![Vector::zeros(); 8];
        let mut g = gens.clone();
        let mut prev = vec![Vector::<2>::zeros(); 8];
        for _ in 0..3 {
            let s = balance_shifts_extent(&g, &links, &load, &flow, 0.5, 0.25, &radius, &prev, 1.5);
            assert!(s.iter().all(|v| v.iter().all(|c| c.is_finite())));
            for &c in &empty {
                // towards smaller x (the matter), along x only (the lattice is symmetric in y)
                assert!(s[c][0] < 0.0, "cell {c}: {:?}", s[c]);
                assert!(s[c][1].abs() < 1e-12, "cell {c}: {:?}", s[c]);
            }
            for (gi, si) in g.iter_mut().zip(&s) {
                *gi += si;
            }
            prev = s;
        }
        // they approached, and none passed the loaded column's generators
        let x_loaded = (0..8)
            .filter(|c| !empty.contains(c))
            .map(|c| g[c][0])
            .fold(f64::NEG_INFINITY, f64::max);
        for &c in &empty {
            assert!(
                g[c][0] < gens[c][0] - 0.05 && g[c][0] > x_loaded,
                "cell {c}: {} -> {}",
                gens[c][0],
                g[c][0]
            );
        }
    }

    #[test]
    fn the_relative_limit_keeps_linked_generators_apart() {
        // two generators rushing at each other, a third dragged along: every linked pair
        // keeps at least half its distance
        let d = unit_box::<1>(false);
        let gens = vec![Vector::<1>::new(0.2), Vector::<1>::new(0.4), Vector::<1>::new(0.8)];
        let xs: Vec<Vector<1>> = (0..50).map(|i| Vector::<1>::new((i as f64 + 0.5) / 50.0)).collect();
        let (_, links) = links_of(&xs, &gens, 0.05, &d);
        let mut dr = vec![Vector::<1>::new(0.5), Vector::<1>::new(-0.5), Vector::<1>::new(0.0)];
        limit_relative_moves(&gens, &links, &mut dr, 0.5);
        for (i, li) in links.iter().enumerate() {
            for l in li {
                let before = (gens[i] - gens[l.peer]).norm();
                let after = (gens[i] + dr[i] - gens[l.peer] - dr[l.peer]).norm();
                assert!(
                    after >= 0.5 * before - 1e-12,
                    "{i}-{}: {before} -> {after}, {dr:?}",
                    l.peer
                );
            }
        }
        assert!(dr.iter().all(|v| v[0].is_finite()));
    }
}
