//! The combining tree of the coordinator's collectives.
//!
//! Commands and halo bands travel down, reports, h_max and link needs travel up a k-ary
//! tree whose root is the coordinator: in heap numbering the coordinator is node 0 and cell
//! `c` is node `c + 1`, so node `h` has children `k·h + 1 ..= k·h + k`. Each node merges
//! what its children send before passing it on, so no actor handles more than `k` messages
//! of a collective and its depth is `⌈log_k P⌉` hops — the work an MPI reduction or broadcast
//! does, instead of one actor receiving and sending `P` messages per step. With `k ≥ P`
//! the tree is flat: every cell talks to the coordinator directly.
//!
//! What is merged is what the flat gather collected (reports, needs and topologies keep one
//! entry per cell, sorted by cell at the root; h_max is a maximum), so the coordinator's
//! decisions, and every number of the run, do not depend on the fan-out.

use std::ops::Range;

/// The tree over `n` cells with fan-out `k`; endpoint `n` is the coordinator.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tree {
    n: usize,
    k: usize,
}

impl Tree {
    /// A tree of `n` cells and fan-out `k` (at least 2; 0 means flat).
    pub fn new(n: usize, k: usize) -> Self {
        let k = if k == 0 { n.max(2) } else { k.max(2) };
        Tree { n, k }
    }

    /// The coordinator's endpoint.
    pub fn root(&self) -> usize {
        self.n
    }

    /// Heap index of endpoint `ep` (the coordinator is 0).
    fn heap(&self, ep: usize) -> usize {
        if ep >= self.n { 0 } else { ep + 1 }
    }

    /// The endpoint a cell sends its part of a reduction to.
    pub fn parent(&self, cell: usize) -> usize {
        let p = cell / self.k;
        if p == 0 { self.n } else { p - 1 }
    }

    /// The cells below endpoint `ep` (a cell, or the coordinator), in order.
    pub fn children(&self, ep: usize) -> Range<usize> {
        let h = self.heap(ep);
        // cells whose heap index is k·h + 1 ..= k·h + k
        let first = (self.k * h).min(self.n);
        let end = (self.k * h + self.k).min(self.n);
        first..end
    }

    /// The child of `ep` whose subtree holds `cell` (`None` when `cell` is not below `ep`).
    pub fn child_towards(&self, ep: usize, cell: usize) -> Option<usize> {
        if cell >= self.n {
            return None;
        }
        let top = self.heap(ep);
        let mut h = cell + 1;
        while h > top {
            let p = (h - 1) / self.k;
            if p == top {
                return Some(h - 1);
            }
            h = p;
        }
        None
    }

    /// Levels of the tree below the coordinator.
    pub fn depth(&self) -> usize {
        let mut d = 0;
        let mut h = self.n; // the deepest heap index
        while h > 0 {
            h = (h - 1) / self.k;
            d += 1;
        }
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_cell_has_one_parent_and_is_reached_from_the_root() {
        for n in [1, 2, 3, 7, 16, 17, 100, 1024] {
            for k in [2, 3, 8, 16, 0] {
                let t = Tree::new(n, k);
                // children lists partition the cells
                let mut seen = vec![0; n];
                for ep in 0..=n {
                    for c in t.children(ep) {
                        seen[c] += 1;
                        assert_eq!(t.parent(c), ep, "n {n} k {k} cell {c}");
                    }
                }
                assert!(seen.iter().all(|&s| s == 1), "n {n} k {k}");
                // routing from the root reaches every cell through its ancestors
                for c in 0..n {
                    let mut at = t.root();
                    let mut hops = 0;
                    while at != c {
                        at = t.child_towards(at, c).expect("reachable");
                        hops += 1;
                        assert!(hops <= t.depth(), "n {n} k {k} cell {c}");
                    }
                    assert_eq!(t.child_towards(c, c), None);
                }
            }
        }
        assert_eq!(Tree::new(1024, 16).depth(), 3);
        assert_eq!(Tree::new(16, 16).depth(), 1);
        assert_eq!(Tree::new(64, 0).children(64), 0..64);
    }
}
