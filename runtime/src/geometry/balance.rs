//! The balancer's generator shifts: neighbour load diffusion over the Voronoi neighbours
//! among the links, `Δg_ij = κ (L_i − L_j)/(L_i + L_j) (g_i − g_j)`, by the `nearest` method
//! ([`balance_shifts`]: first order, each move capped at a quarter of the distance to the
//! nearest linked generator) or the `extent` method ([`balance_shifts_extent`]: the cell's
//! own extent as length scale, second-order diffusion, empty cells pulled towards the matter,
//! and the relative limit [`limit_relative_moves`]).

use csph_physics::Vector;

use super::generators::for_each_offset;
use super::links::Link;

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
/// **Empty cells** (`extent` 0: no particles, e.g. the part of a [`Placement::Domain`](crate::config::Placement::Domain)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Placement;
    use crate::geometry::fixtures::*;
    use crate::geometry::initial_generators;
    use csph_physics::boundary::Domain;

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
