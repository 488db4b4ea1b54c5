//! Placement of cells on ranks by generator position: recursive coordinate bisection of the
//! generators, weighted by each cell's particles, so that every rank gets a compact group of
//! neighbouring cells (its halo traffic stays mostly inside the rank) and about the same
//! number of particles. Deterministic: every rank computes the same map from the same
//! generators and counts.

use csph_physics::Vector;

/// Rank of every cell: `ranks` compact groups of cells with about equal total `weight`.
/// Every rank gets at least one cell; needs `ranks ≤ generators.len()`.
pub fn place_cells<const D: usize>(generators: &[Vector<D>], weight: &[f64], ranks: usize) -> Vec<usize> {
    let mut rank_of = vec![0; generators.len()];
    let idx: Vec<usize> = (0..generators.len()).collect();
    split(generators, weight, idx, 0, ranks.max(1), &mut rank_of);
    rank_of
}

/// Total `weight` of every rank under `rank_of`.
pub fn rank_loads(weight: &[f64], rank_of: &[usize], ranks: usize) -> Vec<f64> {
    let mut load = vec![0.0; ranks];
    for (&w, &r) in weight.iter().zip(rank_of) {
        if let Some(l) = load.get_mut(r) {
            *l += w.max(0.0);
        }
    }
    load
}

/// A new placement for cells now placed by `old`: [`place_cells`] on the current generators
/// and weights, its groups then numbered so that each keeps as much of an old rank's weight
/// as possible (greedy matching on the overlap, ties by rank number), so that only the
/// cells that must move do. Deterministic.
pub fn replace_cells<const D: usize>(
    generators: &[Vector<D>],
    weight: &[f64],
    ranks: usize,
    old: &[usize],
) -> Vec<usize> {
    let groups = place_cells(generators, weight, ranks);
    // overlap[(group, old rank)] = weight the group keeps on that rank
    let mut overlap: std::collections::BTreeMap<(usize, usize), f64> = std::collections::BTreeMap::new();
    for (c, &g) in groups.iter().enumerate() {
        let w = weight.get(c).copied().unwrap_or(0.0).max(0.0) + 1e-300;
        *overlap.entry((g, old.get(c).copied().unwrap_or(g))).or_insert(0.0) += w;
    }
    let mut pairs: Vec<((usize, usize), f64)> = overlap.into_iter().collect();
    pairs.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let mut label = vec![usize::MAX; ranks];
    let mut taken = vec![false; ranks];
    for ((g, r), _) in pairs {
        if g < ranks && r < ranks && label[g] == usize::MAX && !taken[r] {
            label[g] = r;
            taken[r] = true;
        }
    }
    let mut free = (0..ranks).filter(|&r| !taken[r]);
    for l in label.iter_mut() {
        if *l == usize::MAX {
            *l = free.next().unwrap_or(0);
        }
    }
    groups.iter().map(|&g| label.get(g).copied().unwrap_or(0)).collect()
}

fn split<const D: usize>(
    g: &[Vector<D>],
    w: &[f64],
    mut idx: Vec<usize>,
    first: usize,
    ranks: usize,
    out: &mut [usize],
) {
    if ranks <= 1 || idx.len() <= 1 {
        for i in idx {
            out[i] = first;
        }
        return;
    }
    // the axis of largest extent
    let mut lo = Vector::<D>::repeat(f64::INFINITY);
    let mut hi = Vector::<D>::repeat(f64::NEG_INFINITY);
    for &i in &idx {
        lo = lo.inf(&g[i]);
        hi = hi.sup(&g[i]);
    }
    let axis = (hi - lo).imax();
    idx.sort_by(|&a, &b| g[a][axis].total_cmp(&g[b][axis]).then(a.cmp(&b)));
    let left_ranks = ranks / 2;
    let weight = |i: usize| w.get(i).copied().unwrap_or(1.0).max(0.0);
    let total: f64 = idx.iter().map(|&i| weight(i)).sum();
    let target = total * left_ranks as f64 / ranks as f64;
    // every side keeps at least one cell per rank
    let (kmin, kmax) = (left_ranks, idx.len() - (ranks - left_ranks));
    let mut acc = 0.0;
    let mut cut = kmin;
    let mut best_err = f64::INFINITY;
    for (k, &i) in idx.iter().enumerate() {
        let n = k + 1;
        acc += weight(i);
        if n >= kmin && n <= kmax {
            let e = (acc - target).abs();
            if e < best_err {
                best_err = e;
                cut = n;
            }
        }
    }
    let right = idx.split_off(cut);
    split(g, w, idx, first, left_ranks, out);
    split(g, w, right, first + left_ranks, ranks - left_ranks, out);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_splits_into_compact_equal_groups() {
        // 4 × 4 lattice, 4 ranks: four 2 × 2 blocks
        let g: Vec<Vector<2>> = (0..16)
            .map(|k| Vector::<2>::new((k % 4) as f64, (k / 4) as f64))
            .collect();
        let r = place_cells(&g, &[1.0; 16], 4);
        for rank in 0..4 {
            let cells: Vec<usize> = (0..16).filter(|&c| r[c] == rank).collect();
            assert_eq!(cells.len(), 4, "rank {rank}: {cells:?}");
            let xs: Vec<f64> = cells.iter().map(|&c| g[c][0]).collect();
            let ys: Vec<f64> = cells.iter().map(|&c| g[c][1]).collect();
            let span =
                |v: &[f64]| v.iter().cloned().fold(f64::MIN, f64::max) - v.iter().cloned().fold(f64::MAX, f64::min);
            assert!(
                span(&xs) <= 1.0 && span(&ys) <= 1.0,
                "rank {rank} not compact: {cells:?}"
            );
        }
    }

    #[test]
    fn weights_balance_and_every_rank_gets_a_cell() {
        let g: Vec<Vector<1>> = (0..8).map(|k| Vector::<1>::new(k as f64)).collect();
        // one heavy cell at the end
        let w = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 7.0];
        let r = place_cells(&g, &w, 2);
        assert_eq!(r, vec![0, 0, 0, 0, 0, 0, 0, 1]);
        let r = place_cells(&g, &[1.0; 8], 8);
        let mut s = r.clone();
        s.sort_unstable();
        assert_eq!(s, (0..8).collect::<Vec<_>>());
    }

    #[test]
    fn replacing_moves_only_what_must_move() {
        // 8 cells in a row on 2 ranks; the right half gets 3× heavier: the split moves left
        let g: Vec<Vector<2>> = (0..8).map(|k| Vector::<2>::new(k as f64, 0.0)).collect();
        let old = place_cells(&g, &[1.0; 8], 2);
        assert_eq!(old, vec![0, 0, 0, 0, 1, 1, 1, 1]);
        let w = [1.0, 1.0, 1.0, 1.0, 3.0, 3.0, 3.0, 3.0];
        let new = replace_cells(&g, &w, 2, &old);
        // total 16: the best cut gives the left rank 4 + 3 (cells 0..5) and the right 9 → or
        // 4 + 3 + 3 = 10 vs 6; the first is closer to 8 (error 1 vs 2)
        assert_eq!(new, vec![0, 0, 0, 0, 0, 1, 1, 1]);
        let (a, b) = (rank_loads(&w, &old, 2), rank_loads(&w, &new, 2));
        assert_eq!(a, vec![4.0, 12.0]);
        assert_eq!(b, vec![7.0, 9.0]);
        // the labels follow the old ranks even when the groups' order would swap them
        let flipped: Vec<usize> = old.iter().map(|&r| 1 - r).collect();
        let again = replace_cells(&g, &w, 2, &flipped);
        assert_eq!(again, vec![1, 1, 1, 1, 1, 0, 0, 0]);
    }
}
