//! Links between cells and the halo band: what a cell's particles need from a new
//! decomposition at a rebuild ([`link_needs`]), the band test ([`within_band`]) and the
//! coordinator's links from the cells' needs ([`links_from_needs`]).

use csph_physics::Vector;
use csph_physics::boundary::Domain;
use serde::{Deserialize, Serialize};

use super::generators::{GeneratorGrid, Image};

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

/// A periodic image offset (whole box lengths per axis) as an exact integer key.
fn offset_key<const D: usize>(k: &Vector<D>) -> [i64; D] {
    std::array::from_fn(|a| k[a].round() as i64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Placement;
    use crate::geometry::fixtures::*;
    use crate::geometry::generators::for_each_offset;
    use crate::geometry::{assign_initial, initial_generators};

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
}
