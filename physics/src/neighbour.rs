//! Cell-list neighbour search for SPH particle pairs.
//!
//! Points are binned into a uniform grid of cubic cells over their bounding
//! box with a stable counting sort (the "chaining mesh" of Hockney &
//! Eastwood, *Computer Simulation Using Particles*, 1988). Two particles `i`,
//! `j` are neighbours when
//!
//! ```text
//! |x_i − x_j| < support · (h_i + h_j) / 2 + skin,
//! ```
//!
//! i.e. with the pair-averaged smoothing length `h_ij = (h_i + h_j)/2`
//! (evaluated as `|x_i − x_j|² < c²` with `c = (support/2)·(h_i + h_j) + skin`,
//! bit-identically in the cell search and in the brute-force reference).
//! There is no periodic wrapping; periodic boxes are handled by the caller
//! with ghost copies and [`CellList::cross_pairs`].
//!
//! For each particle `i` the search visits only the cells whose box lies
//! within `c_i^max = (support/2)·(h_i + h_max) + skin` of `x_i` (an exact
//! box–sphere test per row of cells, with a tiny safety margin for rounding);
//! a row of cells along axis 0 is one contiguous slice of the sorted index
//! array. Any positive cell size is therefore correct; the cell size only
//! affects speed.
//!
//! Degenerate inputs: empty input and single points give no pairs; all points
//! in one cell is fine; a bounding box that would need more than
//! `4·n + 1024` cells (at most 2³¹) grows the cell size until it fits, so
//! memory stays `O(n)`; non-finite coordinates make [`CellList::build`]
//! return [`NeighbourError::NonFinitePosition`].

use crate::Vector;

/// Why a neighbour search could not be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NeighbourError {
    /// A point coordinate is NaN or infinite.
    #[error("point {index} has non-finite coordinate {value} on axis {axis}")]
    NonFinitePosition {
        /// Index of the point.
        index: usize,
        /// Axis of the bad coordinate.
        axis: usize,
        /// The coordinate value.
        value: f64,
    },
    /// The requested cell size is not a finite positive number.
    #[error("cell size {0} must be finite and > 0")]
    BadCellSize(f64),
    /// A smoothing length is not a finite positive number.
    #[error("smoothing length {what}[{index}] = {value} must be finite and > 0")]
    BadSmoothingLength {
        /// Which array (`"h"` or `"hy"`).
        what: &'static str,
        /// Index of the bad entry.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// The support factor is not a finite positive number.
    #[error("kernel support {0} must be finite and > 0")]
    BadSupport(f64),
    /// The skin is negative or not finite.
    #[error("skin {0} must be finite and >= 0")]
    BadSkin(f64),
    /// Two arrays that must have the same length do not.
    #[error("{what} has length {got}, expected {expected}")]
    LengthMismatch {
        /// Which array.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The length it must have.
        expected: usize,
    },
    /// A row range outside `0..n`.
    #[error("row range {start}..{end} is not within 0..{n}")]
    BadRange {
        /// Range start.
        start: usize,
        /// Range end.
        end: usize,
        /// Number of built points.
        n: usize,
    },
    /// More points than `u32` indices can address.
    #[error("{0} points: at most {max} are supported (u32 indices)", max = u32::MAX)]
    TooManyPoints(usize),
}

/// Hard cap on the number of cells (cell indices are stored as `u32`).
const MAX_CELLS_HARD: usize = 1 << 31;

/// The exact neighbour rule, shared bit-for-bit by the cell search and the
/// brute-force reference. `half_support = support / 2`.
#[inline(always)]
fn within<const D: usize>(a: &Vector<D>, b: &Vector<D>, ha: f64, hb: f64, half_support: f64, skin: f64) -> bool {
    let c = half_support * (ha + hb) + skin;
    let mut d2 = 0.0;
    for k in 0..D {
        let t = a[k] - b[k];
        d2 += t * t;
    }
    // `c > 0` keeps the squared form equivalent to |d| < c for odd inputs
    // (negative h) in the brute-force reference.
    (c > 0.0) & (d2 < c * c)
}

/// `floor(v)` without a libm call (the default x86-64 target lacks SSE4.1's
/// `roundsd`). Exact for |v| < 2⁶³; beyond that (and for ±∞) it saturates to
/// ±2⁶³, which callers only compare against the grid bounds; NaN gives 0.
#[inline(always)]
fn fast_floor(v: f64) -> f64 {
    let t = v as i64 as f64;
    if t > v { t - 1.0 } else { t }
}

/// Uniform cell grid over a point set, with reusable buffers.
///
/// Typical use: `build` once per step, then `pairs` (and `cross_pairs` for
/// ghost particles). For speed, keep the particles stored in the order given
/// by [`CellList::cell_order`] (re-sort every few steps): the search walks
/// particles in storage order and reads neighbours cell by cell.
#[derive(Debug, Clone)]
pub struct CellList<const D: usize> {
    /// Number of built points.
    n: usize,
    /// Lower corner of the grid.
    origin: [f64; D],
    /// Cell edge actually used (≥ the requested one).
    cell: f64,
    /// `1 / cell`.
    inv_cell: f64,
    /// Cells per axis (each ≥ 1).
    dims: [usize; D],
    /// Linear-index strides, axis 0 fastest.
    strides: [usize; D],
    /// `cell_start[c]..cell_start[c + 1]` indexes `sorted` for cell `c`.
    cell_start: Vec<u32>,
    /// Point indices grouped by cell, ascending within each cell.
    sorted: Vec<u32>,
    /// Cell of each point (scratch of the counting sort, kept for reuse).
    point_cell: Vec<u32>,
    /// Whether `sorted` is the identity (points already stored in cell order).
    identity: bool,
}

impl<const D: usize> Default for CellList<D> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const D: usize> CellList<D> {
    /// An empty cell list (no points, no allocation).
    pub fn new() -> Self {
        const { assert!(D >= 1, "CellList needs D >= 1") };
        Self {
            n: 0,
            origin: [0.0; D],
            cell: 1.0,
            inv_cell: 1.0,
            dims: [1; D],
            strides: [0; D],
            cell_start: Vec::new(),
            sorted: Vec::new(),
            point_cell: Vec::new(),
            identity: true,
        }
    }

    /// Number of points of the last successful `build`.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether the last `build` had no points (or none was done).
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Cell edge actually used by the last `build` (larger than requested if
    /// the number of cells had to be capped).
    pub fn cell_size(&self) -> f64 {
        self.cell
    }

    /// Number of grid cells of the last `build`.
    pub fn num_cells(&self) -> usize {
        self.cell_start.len().saturating_sub(1)
    }

    /// Build over points `x` with cell edge `cell_size`. Reuses allocations.
    ///
    /// `cell_size` is normally the largest pair cutoff `support·h_max + skin`,
    /// which is also the fastest choice measured (3D, ~60 neighbours: cells
    /// of 1/2 or 1/3 of the cutoff were 1.5–3× slower). Any finite positive
    /// value gives correct pairs: the search widens its stencil as needed.
    /// If the bounding box would need more than `4·n + 1024` cells the cell
    /// size is enlarged. On error the list is left empty.
    pub fn build(&mut self, x: &[Vector<D>], cell_size: f64) -> Result<(), NeighbourError> {
        self.n = 0;
        self.cell_start.clear();
        self.sorted.clear();
        if !(cell_size.is_finite() && cell_size > 0.0) {
            return Err(NeighbourError::BadCellSize(cell_size));
        }
        let n = x.len();
        if n >= u32::MAX as usize {
            return Err(NeighbourError::TooManyPoints(n));
        }
        // Bounding box, checking finiteness.
        let mut lo = [f64::INFINITY; D];
        let mut hi = [f64::NEG_INFINITY; D];
        for (index, p) in x.iter().enumerate() {
            for axis in 0..D {
                let v = p[axis];
                if !v.is_finite() {
                    return Err(NeighbourError::NonFinitePosition { index, axis, value: v });
                }
                lo[axis] = lo[axis].min(v);
                hi[axis] = hi[axis].max(v);
            }
        }
        if n == 0 {
            lo = [0.0; D];
            hi = [0.0; D];
        }
        // Half extents (0.5·hi − 0.5·lo cannot overflow, even for points
        // near ±f64::MAX); cells per axis = floor(2·half/cell) + 1.
        let mut half = [0.0; D];
        for a in 0..D {
            half[a] = 0.5 * hi[a] - 0.5 * lo[a];
        }
        let per_axis = |a: usize, inv_cell: f64| -> f64 { (2.0 * (half[a] * inv_cell)).floor() + 1.0 };
        // Choose the cell edge: requested, grown until the cell count fits.
        let max_cells = (4 * n + 1024).min(MAX_CELLS_HARD);
        let mut cell = cell_size;
        let count = |cell: f64| -> f64 { (0..D).map(|a| per_axis(a, 1.0 / cell)).product::<f64>() };
        // Written so that a NaN count would not fit.
        let fits = |t: f64| t <= max_cells as f64;
        let mut total = count(cell);
        let mut guard = 0;
        while !fits(total) && guard < 200 {
            let grow = (total / max_cells as f64).powf(1.0 / D as f64);
            cell *= if grow.is_finite() { grow.max(1.01) } else { 1e3 };
            total = count(cell);
            guard += 1;
        }
        if !fits(total) || !cell.is_finite() {
            // Cannot happen for finite coordinates, but never index out of
            // range: fall back to a single cell.
            cell = f64::MAX;
        }
        let inv_cell = 1.0 / cell;
        let mut dims = [1usize; D];
        let mut strides = [0usize; D];
        let mut ncells = 1usize;
        for a in 0..D {
            let d = per_axis(a, inv_cell);
            dims[a] = if d.is_finite() && d >= 1.0 {
                (d as usize).max(1)
            } else {
                1
            };
            strides[a] = ncells;
            ncells = ncells.saturating_mul(dims[a]);
        }
        if ncells > max_cells {
            // Rounding pushed the count over: collapse to one cell.
            dims = [1; D];
            ncells = 1;
            for s in strides.iter_mut() {
                *s = 0;
            }
            cell = f64::MAX;
        }
        self.origin = lo;
        self.cell = cell;
        self.inv_cell = 1.0 / cell;
        self.dims = dims;
        self.strides = strides;

        // Counting sort, stable (ascending point index within each cell).
        self.point_cell.clear();
        self.point_cell.reserve(n);
        self.cell_start.clear();
        self.cell_start.resize(ncells + 1, 0);
        for p in x {
            let mut c = 0usize;
            for a in 0..D {
                c += self.axis_cell(a, self.coord(a, p[a])) * self.strides[a];
            }
            self.point_cell.push(c as u32);
            self.cell_start[c] += 1;
        }
        // Inclusive prefix sum: cell_start[c] = end of cell c.
        let mut acc = 0u32;
        for v in self.cell_start.iter_mut() {
            acc += *v;
            *v = acc;
        }
        self.sorted.clear();
        self.sorted.resize(n, 0);
        for i in (0..n).rev() {
            let c = self.point_cell[i] as usize;
            self.cell_start[c] -= 1;
            self.sorted[self.cell_start[c] as usize] = i as u32;
        }
        // Now cell_start[c] = start of cell c; the sentinel is n.
        self.cell_start[ncells] = n as u32;
        self.identity = self.sorted.iter().enumerate().all(|(p, &j)| p == j as usize);
        self.n = n;
        Ok(())
    }

    /// Continuous grid coordinates of point `p` (cell units).
    #[inline(always)]
    fn grid_coords(&self, p: &Vector<D>) -> [f64; D] {
        let mut f = [0.0; D];
        for (a, fa) in f.iter_mut().enumerate() {
            *fa = self.coord(a, p[a]);
        }
        f
    }

    /// Continuous grid coordinate of value `v` on axis `a` (cell units).
    #[inline(always)]
    fn coord(&self, a: usize, v: f64) -> f64 {
        let d = v - self.origin[a];
        if d.is_finite() {
            d * self.inv_cell
        } else {
            // |v − origin| overflowed (coordinates near ±f64::MAX).
            v * self.inv_cell - self.origin[a] * self.inv_cell
        }
    }

    /// Cell index on axis `a` of continuous coordinate `f`, clamped to the grid
    /// (NaN maps to 0).
    #[inline(always)]
    fn axis_cell(&self, a: usize, f: f64) -> usize {
        let c = fast_floor(f);
        if c >= 0.0 {
            (c as usize).min(self.dims[a] - 1)
        } else {
            0
        }
    }

    /// Inclusive cell range on axis `a` covering `[f − r, f + r]`, or `None`
    /// if that interval misses the grid. A NaN `f` (only from a non-finite
    /// point passed to `pairs`) gives cell 0; the exact test then rejects
    /// every candidate, as the brute-force rule does.
    #[inline(always)]
    fn axis_range(&self, a: usize, f: f64, r: f64) -> Option<(usize, usize)> {
        let lo = fast_floor(f - r);
        let hi = fast_floor(f + r);
        let top = (self.dims[a] - 1) as f64;
        if hi >= 0.0 && lo <= top {
            let lo = if lo > 0.0 { lo as usize } else { 0 };
            let hi = if hi < top { hi as usize } else { self.dims[a] - 1 };
            Some((lo, hi))
        } else {
            None
        }
    }

    /// Calls `visit(c0, c1)` for every row of cells `c0..=c1` (consecutive
    /// along axis 0) whose boxes come within `rsel` (cell units) of the
    /// continuous grid point `f`; the row's candidates are
    /// `sorted[cell_start[c0]..cell_start[c1 + 1]]`.
    #[inline(always)]
    fn for_each_row(&self, f: &[f64; D], rsel: f64, mut visit: impl FnMut(usize, usize)) {
        let r2 = rsel * rsel;
        let mut lo = [0usize; D];
        let mut hi = [0usize; D];
        for a in 1..D {
            match self.axis_range(a, f[a], rsel) {
                Some((l, h)) => {
                    lo[a] = l;
                    hi[a] = h;
                }
                None => return,
            }
        }
        let mut c = lo;
        loop {
            // Squared distance from f to the row's box in axes 1..D.
            let mut s = 0.0;
            let mut base = 0usize;
            for a in 1..D {
                let cf = c[a] as f64;
                let d = (cf - f[a]).max(f[a] - (cf + 1.0)).max(0.0);
                s += d * d;
                base += c[a] * self.strides[a];
            }
            if s < r2 {
                let rem = (r2 - s).sqrt();
                if let Some((l0, h0)) = self.axis_range(0, f[0], rem) {
                    visit(base + l0, base + h0);
                }
            }
            // Odometer over axes 1..D.
            let mut a = 1;
            loop {
                if a >= D {
                    return;
                }
                c[a] += 1;
                if c[a] <= hi[a] {
                    break;
                }
                c[a] = lo[a];
                a += 1;
            }
        }
    }

    /// Selection radius in cell units for a maximal cutoff `cut` (with a
    /// margin that covers rounding in the grid coordinates).
    #[inline(always)]
    fn selection_radius(&self, cut: f64) -> f64 {
        let max_dim = self.dims.iter().copied().max().unwrap_or(1) as f64;
        cut * self.inv_cell * (1.0 + 1e-12) + 1e-6 + 1e-14 * max_dim
    }

    /// All pairs `[i, j]`, `i < j`, among the built points with
    /// `|x_i − x_j| < support·(h_i + h_j)/2 + skin`, written to `out` (cleared
    /// first) sorted by `(i, j)`.
    ///
    /// `x` must be the positions passed to the last `build` (pairs are only
    /// looked for in the cells the points were binned into); `h` may be new.
    /// Points stored in [`CellList::cell_order`] take a fast path (about 2×).
    pub fn pairs(
        &self,
        x: &[Vector<D>],
        h: &[f64],
        support: f64,
        skin: f64,
        out: &mut Vec<[u32; 2]>,
    ) -> Result<(), NeighbourError> {
        self.pairs_range(x, h, support, skin, 0..self.n, out)
    }

    /// Like [`CellList::pairs`], but only the pairs found from the particles
    /// in `rows`, sorted by `(i, j)`. The union of the outputs for consecutive
    /// ranges is exactly the output of `pairs` (concatenated in order when no
    /// particle's cutoff exceeds the cell size; otherwise sort the union), so
    /// callers can split the work across threads. Each call costs an extra
    /// `O(n)` gather unless the points are in cell order.
    pub fn pairs_range(
        &self,
        x: &[Vector<D>],
        h: &[f64],
        support: f64,
        skin: f64,
        rows: std::ops::Range<usize>,
        out: &mut Vec<[u32; 2]>,
    ) -> Result<(), NeighbourError> {
        out.clear();
        check_len("x", x.len(), self.n)?;
        check_len("h", h.len(), self.n)?;
        if rows.start > rows.end || rows.end > self.n {
            return Err(NeighbourError::BadRange {
                start: rows.start,
                end: rows.end,
                n: self.n,
            });
        }
        let h_max = check_params(h, "h", support, skin)?;
        let half_support = 0.5 * support;
        // Neighbour indices of the current particle; grows to the largest
        // candidate count once, then is reused.
        let mut buf: Vec<u32> = Vec::new();
        if self.identity {
            // Points are stored in cell order (position in the grid's sorted
            // array == index): every row is a contiguous index range, the
            // `j > i` half is a suffix of it, and rows come in increasing
            // index order, so each particle's list is already sorted.
            //
            // Two classes keep a few large smoothing lengths (the hot, thin
            // centre of a blast) from inflating every particle's search:
            // "normal" particles (h ≤ h_lim, the largest h whose cutoff fits
            // one cell) search a radius set by h_lim and take only normal
            // partners; a "large" particle searches its own radius
            // `support·h_i + skin` and takes every normal partner and the
            // large ones it owns (smaller h, or equal h and larger index).
            // Each pair is found exactly once; the large particles' pairs are
            // sorted apart and merged in at the end.
            let h_lim = ((self.cell_size() - skin) / support).clamp(0.0, h_max);
            let any_large = h_max > h_lim;
            let mut large: Vec<[u32; 2]> = Vec::new();
            for i in rows {
                let (xi, hi) = (&x[i], h[i]);
                let f = self.grid_coords(xi);
                let iu = i as u32;
                if hi > h_lim {
                    let rsel = self.selection_radius(support * hi + skin);
                    self.for_each_row(&f, rsel, |c0, c1| {
                        let start = self.cell_start[c0] as usize;
                        let end = self.cell_start[c1 + 1] as usize;
                        for (j, (xj, &hj)) in (start..end).zip(x[start..end].iter().zip(&h[start..end])) {
                            let owned = hj <= h_lim || hj < hi || (hj == hi && j > i);
                            if j != i && owned && within(xi, xj, hi, hj, half_support, skin) {
                                let ju = j as u32;
                                large.push([iu.min(ju), iu.max(ju)]);
                            }
                        }
                    });
                    continue;
                }
                let rsel = self.selection_radius(half_support * (hi + h_lim) + skin);
                let mut count = 0usize;
                self.for_each_row(&f, rsel, |c0, c1| {
                    let start = (self.cell_start[c0] as usize).max(i + 1);
                    let end = self.cell_start[c1 + 1] as usize;
                    if start >= end {
                        return;
                    }
                    let len = end - start;
                    if buf.len() < count + len {
                        buf.resize(count + len, 0);
                    }
                    let dst = &mut buf[count..count + len];
                    let mut c = 0usize;
                    // Branch-free: always store, advance only on a hit.
                    for (j, (xj, &hj)) in (start..end).zip(x[start..end].iter().zip(&h[start..end])) {
                        dst[c] = j as u32;
                        c += (within(xi, xj, hi, hj, half_support, skin) & (hj <= h_lim)) as usize;
                    }
                    count += c;
                });
                out.extend(buf[..count].iter().map(|&j| [iu, j]));
            }
            if any_large {
                // the normal pairs are already in (i, j) order: sort the few large-h
                // pairs and merge (a full sort of 10⁶ pairs would cost ~10 % of a step)
                large.sort_unstable();
                // merged from the back into the list's own (exactly grown) buffer: no second
                // copy of the whole list at the peak
                let n_normal = out.len();
                out.reserve_exact(large.len());
                out.resize(n_normal + large.len(), [0, 0]);
                let (mut a, mut b, mut w) = (n_normal, large.len(), n_normal + large.len());
                while b > 0 {
                    w -= 1;
                    if a > 0 && out[a - 1] > large[b - 1] {
                        out[w] = out[a - 1];
                        a -= 1;
                    } else {
                        out[w] = large[b - 1];
                        b -= 1;
                    }
                }
            }
            return Ok(());
        }
        // General order: positions and h gathered into cell order (one O(n)
        // pass per call), so each row of cells is a contiguous slice.
        let xs: Vec<Vector<D>> = self.sorted.iter().map(|&j| x[j as usize]).collect();
        let hs: Vec<f64> = self.sorted.iter().map(|&j| h[j as usize]).collect();
        for i in rows {
            let (xi, hi) = (&x[i], h[i]);
            let f = self.grid_coords(xi);
            let rsel = self.selection_radius(half_support * (hi + h_max) + skin);
            let iu = i as u32;
            let mut count = 0usize;
            self.for_each_row(&f, rsel, |c0, c1| {
                let start = self.cell_start[c0] as usize;
                let end = self.cell_start[c1 + 1] as usize;
                let len = end - start;
                if buf.len() < count + len {
                    buf.resize(count + len, 0);
                }
                let dst = &mut buf[count..count + len];
                let mut c = 0usize;
                let cand = self.sorted[start..end].iter().zip(&xs[start..end]).zip(&hs[start..end]);
                for ((&j, xj), &hj) in cand {
                    dst[c] = j;
                    c += ((j > iu) & within(xi, xj, hi, hj, half_support, skin)) as usize;
                }
                count += c;
            });
            let row = &mut buf[..count];
            if !row.is_sorted() {
                row.sort_unstable();
            }
            out.extend(row.iter().map(|&j| [iu, j]));
        }
        Ok(())
    }

    /// Pairs `[i, k]` between the built points `x` (index `i`) and query
    /// points `y` (index `k`) with `|x_i − y_k| < support·(h_i + hy_k)/2 + skin`,
    /// written to `out` (cleared first) sorted by `(i, k)`. Query points may
    /// lie outside the built bounding box; non-finite query points have no
    /// neighbours (as in the brute-force rule).
    // The argument list is the agreed API (two point sets with their h).
    #[allow(clippy::too_many_arguments)]
    pub fn cross_pairs(
        &self,
        x: &[Vector<D>],
        h: &[f64],
        y: &[Vector<D>],
        hy: &[f64],
        support: f64,
        skin: f64,
        out: &mut Vec<[u32; 2]>,
    ) -> Result<(), NeighbourError> {
        out.clear();
        check_len("x", x.len(), self.n)?;
        check_len("h", h.len(), self.n)?;
        check_len("hy", hy.len(), y.len())?;
        if y.len() >= u32::MAX as usize {
            return Err(NeighbourError::TooManyPoints(y.len()));
        }
        let h_max = check_params(h, "h", support, skin)?;
        check_params(hy, "hy", support, skin)?;
        if self.n == 0 {
            return Ok(());
        }
        let half_support = 0.5 * support;
        let xs: Vec<Vector<D>> = self.sorted.iter().map(|&j| x[j as usize]).collect();
        let hs: Vec<f64> = self.sorted.iter().map(|&j| h[j as usize]).collect();
        for (k, (yk, &hk)) in y.iter().zip(hy).enumerate() {
            if !yk.iter().all(|v| v.is_finite()) {
                continue;
            }
            let cut = half_support * (hk + h_max) + skin;
            let rsel = self.selection_radius(cut);
            let f = self.grid_coords(yk);
            let ku = k as u32;
            self.for_each_row(&f, rsel, |c0, c1| {
                let start = self.cell_start[c0] as usize;
                let end = self.cell_start[c1 + 1] as usize;
                let ids = &self.sorted[start..end];
                for ((&i, xi), &hi) in ids.iter().zip(&xs[start..end]).zip(&hs[start..end]) {
                    if within(xi, yk, hi, hk, half_support, skin) {
                        out.push([i, ku]);
                    }
                }
            });
        }
        out.sort_unstable_by_key(|p| ((p[0] as u64) << 32) | p[1] as u64);
        Ok(())
    }

    /// A permutation that orders the built points by cell, `perm[new] = old`:
    /// cells in the grid's lexicographic order (axis 0 fastest), points
    /// within a cell by index.
    ///
    /// After storing particles in this order (and rebuilding), the list
    /// detects that its points are in cell order and [`CellList::pairs`]
    /// takes a fast path: each particle scans only the half of its
    /// neighbourhood with larger indices, and needs no sorting. Neighbouring
    /// cells along axis 0 are adjacent in memory, along axis 1 one grid row
    /// apart. Re-sort every few steps as particles drift.
    pub fn cell_order(&self) -> Vec<u32> {
        self.sorted.clone()
    }

    /// A permutation that orders the built points cell by cell along a Morton
    /// (Z-order) space-filling curve, points within a cell by index:
    /// `perm[new] = old`. Space-filling-curve order usually gives generic
    /// pair loops better memory locality than [`CellList::cell_order`], but
    /// `pairs` then takes its general (about 2× slower) path.
    pub fn morton_order(&self) -> Vec<u32> {
        let ncells = self.num_cells();
        let mut cells: Vec<(u128, u32)> = Vec::new();
        for c in 0..ncells {
            if self.cell_start[c] == self.cell_start[c + 1] {
                continue;
            }
            // Decompose the linear index and interleave the coordinates' bits.
            let mut rest = c;
            let mut key = 0u128;
            let mut coords = [0u32; D];
            for a in (0..D).rev() {
                let s = self.strides[a].max(1);
                coords[a] = (rest / s) as u32;
                rest %= s;
            }
            for bit in 0..32 {
                for (a, &ca) in coords.iter().enumerate() {
                    key |= (((ca >> bit) & 1) as u128) << (bit * D + a);
                }
            }
            cells.push((key, c as u32));
        }
        cells.sort_unstable();
        let mut perm = Vec::with_capacity(self.n);
        for (_, c) in cells {
            let c = c as usize;
            let (s, e) = (self.cell_start[c] as usize, self.cell_start[c + 1] as usize);
            perm.extend_from_slice(&self.sorted[s..e]);
        }
        perm
    }
}

/// Error unless `got == expected`.
fn check_len(what: &'static str, got: usize, expected: usize) -> Result<(), NeighbourError> {
    if got == expected {
        Ok(())
    } else {
        Err(NeighbourError::LengthMismatch { what, got, expected })
    }
}

/// Validates `support`, `skin` and every `h`; returns `max h` (0 if empty).
fn check_params(h: &[f64], what: &'static str, support: f64, skin: f64) -> Result<f64, NeighbourError> {
    if !(support.is_finite() && support > 0.0) {
        return Err(NeighbourError::BadSupport(support));
    }
    if !(skin.is_finite() && skin >= 0.0) {
        return Err(NeighbourError::BadSkin(skin));
    }
    let mut h_max: f64 = 0.0;
    for (index, &value) in h.iter().enumerate() {
        if !(value.is_finite() && value > 0.0) {
            return Err(NeighbourError::BadSmoothingLength { what, index, value });
        }
        h_max = h_max.max(value);
    }
    Ok(h_max)
}

/// O(N²) reference for [`CellList::pairs`]: same cutoff rule (bit-identical),
/// same output order. Inputs are not validated; mismatched lengths use the
/// shorter of `x` and `h`.
pub fn brute_force_pairs<const D: usize>(x: &[Vector<D>], h: &[f64], support: f64, skin: f64, out: &mut Vec<[u32; 2]>) {
    out.clear();
    let n = x.len().min(h.len());
    let half_support = 0.5 * support;
    for i in 0..n {
        for j in i + 1..n {
            if within(&x[i], &x[j], h[i], h[j], half_support, skin) {
                out.push([i as u32, j as u32]);
            }
        }
    }
}

/// O(N·M) reference for [`CellList::cross_pairs`]: same cutoff rule
/// (bit-identical), same output order `(i, k)`. Inputs are not validated;
/// mismatched lengths use the shorter array of each set.
pub fn brute_force_cross_pairs<const D: usize>(
    x: &[Vector<D>],
    h: &[f64],
    y: &[Vector<D>],
    hy: &[f64],
    support: f64,
    skin: f64,
    out: &mut Vec<[u32; 2]>,
) {
    out.clear();
    let n = x.len().min(h.len());
    let m = y.len().min(hy.len());
    let half_support = 0.5 * support;
    for i in 0..n {
        for k in 0..m {
            if within(&x[i], &y[k], h[i], hy[k], half_support, skin) {
                out.push([i as u32, k as u32]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SplitMix64, so tests need no extra crate.
    struct Rng(u64);
    impl Rng {
        fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        }
        fn uniform(&mut self) -> f64 {
            (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
        }
        /// Standard normal (Box–Muller).
        fn normal(&mut self) -> f64 {
            let u1 = 1.0 - self.uniform();
            let u2 = self.uniform();
            (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
        }
    }

    /// `n` points: uniform in [0, 1)^D, or (clustered) a mix of uniform
    /// background and a few tight Gaussian blobs; h = h0 · 10^U(0,1) (so h
    /// varies by 10×) in the clustered case, h0 · U(0.8, 1.2) otherwise.
    fn cloud<const D: usize>(rng: &mut Rng, n: usize, h0: f64, clustered: bool) -> (Vec<Vector<D>>, Vec<f64>) {
        let centres: Vec<Vector<D>> = (0..4).map(|_| Vector::<D>::from_fn(|_, _| rng.uniform())).collect();
        let mut x = Vec::with_capacity(n);
        let mut h = Vec::with_capacity(n);
        for m in 0..n {
            let p = if clustered && m % 3 != 0 {
                let c = centres[m % centres.len()];
                c + Vector::<D>::from_fn(|_, _| 0.02 * rng.normal())
            } else {
                Vector::<D>::from_fn(|_, _| rng.uniform())
            };
            x.push(p);
            h.push(if clustered {
                h0 * 10f64.powf(rng.uniform())
            } else {
                h0 * (0.8 + 0.4 * rng.uniform())
            });
        }
        // A few exact duplicates (distance 0 is a pair).
        if n > 10 {
            x[n - 1] = x[0];
            x[n - 2] = x[1];
        }
        (x, h)
    }

    fn check_against_brute<const D: usize>(seed: u64, clustered: bool) {
        let mut rng = Rng(seed);
        let mut cl = CellList::<D>::new();
        let (mut got, mut want) = (Vec::new(), Vec::new());
        for trial in 0..6 {
            let n = 50 + (rng.uniform() * 700.0) as usize;
            // h0 such that each point has a handful to tens of neighbours.
            let h0 = 0.5 * (1.0 / n as f64).powf(1.0 / D as f64) * (1.0 + 2.0 * rng.uniform());
            let (x, h) = cloud::<D>(&mut rng, n, h0, clustered);
            let support = 2.0;
            let skin = if trial % 2 == 0 { 0.0 } else { h0 * rng.uniform() };
            let h_max = h.iter().copied().fold(0.0, f64::max);
            // Cell sizes: the largest cutoff, half of it (stencil reach 2),
            // and a larger one.
            for factor in [1.0, 0.5, 1.7, 0.3] {
                let cell = factor * (support * h_max + skin);
                cl.build(&x, cell).unwrap();
                cl.pairs(&x, &h, support, skin, &mut got).unwrap();
                brute_force_pairs(&x, &h, support, skin, &mut want);
                assert!(!want.is_empty(), "test should produce pairs");
                assert_eq!(got, want, "D={D} n={n} trial={trial} factor={factor}");

                // Same points stored in cell order: the fast path.
                let perm = cl.cell_order();
                let xp: Vec<Vector<D>> = perm.iter().map(|&p| x[p as usize]).collect();
                let hp: Vec<f64> = perm.iter().map(|&p| h[p as usize]).collect();
                cl.build(&xp, cell).unwrap();
                assert!(cl.identity);
                cl.pairs(&xp, &hp, support, skin, &mut got).unwrap();
                brute_force_pairs(&xp, &hp, support, skin, &mut want);
                assert_eq!(got, want, "cell order D={D} n={n} trial={trial} factor={factor}");
                cl.build(&x, cell).unwrap();

                // Query points: some inside, some outside the bounding box.
                let m = 40 + (rng.uniform() * 200.0) as usize;
                let (mut y, hy) = cloud::<D>(&mut rng, m, h0, clustered);
                for p in y.iter_mut().step_by(3) {
                    *p = p.map(|v| 1.4 * v - 0.2);
                }
                cl.cross_pairs(&x, &h, &y, &hy, support, skin, &mut got).unwrap();
                brute_force_cross_pairs(&x, &h, &y, &hy, support, skin, &mut want);
                assert!(!want.is_empty(), "test should produce cross pairs");
                assert_eq!(got, want, "cross D={D} n={n} trial={trial}");
            }
        }
    }

    // Exact equality with the brute-force reference (same set, same order):
    // both evaluate the identical floating-point expression, so any missed or
    // extra pair is a search bug, not rounding.
    #[test]
    fn pairs_match_brute_force_1d() {
        check_against_brute::<1>(1, false);
        check_against_brute::<1>(2, true);
    }
    #[test]
    fn pairs_match_brute_force_2d() {
        check_against_brute::<2>(3, false);
        check_against_brute::<2>(4, true);
    }
    #[test]
    fn pairs_match_brute_force_3d() {
        check_against_brute::<3>(5, false);
        check_against_brute::<3>(6, true);
    }

    #[test]
    fn pairs_range_concatenates_to_pairs() {
        let mut rng = Rng(31);
        let (x, h) = cloud::<3>(&mut rng, 900, 0.03, true);
        let mut cl = CellList::<3>::new();
        let (mut all, mut part, mut joined) = (Vec::new(), Vec::new(), Vec::new());
        for reorder in [false, true] {
            let (x, h) = if reorder {
                let perm = cl.cell_order();
                (
                    perm.iter().map(|&p| x[p as usize]).collect::<Vec<_>>(),
                    perm.iter().map(|&p| h[p as usize]).collect::<Vec<_>>(),
                )
            } else {
                (x.clone(), h.clone())
            };
            cl.build(&x, 0.6).unwrap();
            assert_eq!(cl.identity, reorder);
            cl.pairs(&x, &h, 2.0, 0.01, &mut all).unwrap();
            joined.clear();
            for r in [0..0, 0..1, 1..300, 300..301, 301..900] {
                cl.pairs_range(&x, &h, 2.0, 0.01, r, &mut part).unwrap();
                joined.extend_from_slice(&part);
            }
            assert!(!all.is_empty());
            // with large-h particles (h above the cell's capacity) their pairs may land in
            // an earlier row's range: the union is the same, the order is restored by sorting
            joined.sort_unstable();
            assert_eq!(joined, all);
        }
        assert!(matches!(
            cl.pairs_range(&x, &h, 2.0, 0.0, 5..901, &mut part),
            Err(NeighbourError::BadRange { end: 901, .. })
        ));
    }

    #[test]
    fn empty_and_single_point() {
        let mut cl = CellList::<3>::new();
        let mut out = vec![[7, 7]];
        // Unbuilt list: zero points.
        cl.pairs(&[], &[], 2.0, 0.0, &mut out).unwrap();
        assert!(out.is_empty());
        cl.build(&[], 1.0).unwrap();
        assert!(cl.is_empty());
        cl.pairs(&[], &[], 2.0, 0.0, &mut out).unwrap();
        assert!(out.is_empty());
        let y = [Vector::<3>::zeros()];
        cl.cross_pairs(&[], &[], &y, &[1.0], 2.0, 0.0, &mut out).unwrap();
        assert!(out.is_empty());
        assert!(cl.cell_order().is_empty());

        let x = [Vector::<3>::new(0.3, -2.0, 5.0)];
        cl.build(&x, 1.0).unwrap();
        cl.pairs(&x, &[1.0], 2.0, 0.1, &mut out).unwrap();
        assert!(out.is_empty());
        assert_eq!(cl.cell_order(), vec![0]);
        // The single point does see a query next to it.
        let y = [Vector::<3>::new(0.3, -2.0, 6.0)];
        cl.cross_pairs(&x, &[1.0], &y, &[1.0], 2.0, 0.0, &mut out).unwrap();
        assert_eq!(out, vec![[0, 0]]);
    }

    #[test]
    fn degenerate_geometries_match_brute_force() {
        let mut rng = Rng(11);
        let mut cl = CellList::<3>::new();
        let (mut got, mut want) = (Vec::new(), Vec::new());
        // All points in one cell (cell much larger than the box).
        let x: Vec<Vector<3>> = (0..300).map(|_| Vector::<3>::from_fn(|_, _| rng.uniform())).collect();
        let h = vec![0.05; x.len()];
        cl.build(&x, 100.0).unwrap();
        assert_eq!(cl.num_cells(), 1);
        cl.pairs(&x, &h, 2.0, 0.0, &mut got).unwrap();
        brute_force_pairs(&x, &h, 2.0, 0.0, &mut want);
        assert!(!want.is_empty());
        assert_eq!(got, want);

        // Huge bounding box relative to the cell: two clusters 1e12 apart.
        // The cell count is capped (4n + 1024), so the cell grows.
        let mut x2 = x.clone();
        for p in x2.iter_mut().skip(150) {
            *p += Vector::<3>::new(1e12, -3e11, 7e11);
        }
        cl.build(&x2, 0.1).unwrap();
        assert!(cl.num_cells() <= 4 * x2.len() + 1024);
        assert!(cl.cell_size() > 0.1);
        cl.pairs(&x2, &h, 2.0, 0.0, &mut got).unwrap();
        brute_force_pairs(&x2, &h, 2.0, 0.0, &mut want);
        assert!(!want.is_empty());
        assert_eq!(got, want);

        // Points near ±f64::MAX: extent overflows; must not panic and must
        // still agree with the reference (which finds only the duplicates).
        let x3 = vec![
            Vector::<3>::new(f64::MAX, 0.0, 0.0),
            Vector::<3>::new(-f64::MAX, 0.0, 0.0),
            Vector::<3>::new(f64::MAX, 0.0, 0.0),
            Vector::<3>::new(0.0, 0.0, 0.0),
        ];
        cl.build(&x3, 1.0).unwrap();
        cl.pairs(&x3, &[1.0; 4], 2.0, 0.0, &mut got).unwrap();
        brute_force_pairs(&x3, &[1.0; 4], 2.0, 0.0, &mut want);
        assert_eq!(want, vec![[0, 2]]);
        assert_eq!(got, want);

        // A lattice with spacing equal to the cutoff and the cell size: many
        // pair distances tie with the cutoff and points sit exactly on cell
        // faces, which exercises the rounding margin of the cell selection.
        let x5: Vec<Vector<3>> = (0..512)
            .map(|m| Vector::<3>::new((m % 8) as f64, ((m / 8) % 8) as f64, (m / 64) as f64) * 0.1)
            .collect();
        let h5 = vec![0.05; x5.len()];
        for cell in [0.1, 0.05, 0.1 * (1.0 - 1e-15), 0.1 * (1.0 + 1e-15)] {
            for skin in [0.0, 1e-17, 0.0414] {
                cl.build(&x5, cell).unwrap();
                cl.pairs(&x5, &h5, 2.0, skin, &mut got).unwrap();
                brute_force_pairs(&x5, &h5, 2.0, skin, &mut want);
                assert_eq!(got, want, "lattice cell={cell} skin={skin}");
            }
        }

        // Flat (2D-like) point set in 3D: one axis has zero extent.
        let x4: Vec<Vector<3>> = (0..400)
            .map(|_| Vector::<3>::new(rng.uniform(), rng.uniform(), 0.5))
            .collect();
        let h4 = vec![0.03; x4.len()];
        cl.build(&x4, 0.12).unwrap();
        cl.pairs(&x4, &h4, 2.0, 0.01, &mut got).unwrap();
        brute_force_pairs(&x4, &h4, 2.0, 0.01, &mut want);
        assert!(!want.is_empty());
        assert_eq!(got, want);
    }

    #[test]
    fn invalid_input_is_an_error() {
        let mut cl = CellList::<2>::new();
        let x = vec![Vector::<2>::new(0.0, 0.0), Vector::<2>::new(f64::NAN, 1.0)];
        assert!(matches!(
            cl.build(&x, 1.0),
            Err(NeighbourError::NonFinitePosition { index: 1, axis: 0, value }) if value.is_nan()
        ));
        let y = vec![Vector::<2>::new(0.0, 0.0), Vector::<2>::new(0.0, f64::INFINITY)];
        assert!(matches!(
            cl.build(&y, 1.0),
            Err(NeighbourError::NonFinitePosition { index: 1, axis: 1, .. })
        ));
        assert!(cl.is_empty(), "failed build leaves the list empty");
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(cl.build(&x[..1], bad), Err(NeighbourError::BadCellSize(_))));
        }
        let x = vec![Vector::<2>::new(0.0, 0.0), Vector::<2>::new(0.5, 0.0)];
        cl.build(&x, 1.0).unwrap();
        let mut out = Vec::new();
        assert!(matches!(
            cl.pairs(&x, &[1.0], 2.0, 0.0, &mut out),
            Err(NeighbourError::LengthMismatch {
                what: "h",
                got: 1,
                expected: 2
            })
        ));
        assert!(matches!(
            cl.pairs(&x, &[1.0, -1.0], 2.0, 0.0, &mut out),
            Err(NeighbourError::BadSmoothingLength { index: 1, .. })
        ));
        assert!(matches!(
            cl.pairs(&x, &[1.0, 1.0], f64::NAN, 0.0, &mut out),
            Err(NeighbourError::BadSupport(_))
        ));
        assert!(matches!(
            cl.pairs(&x, &[1.0, 1.0], 2.0, -0.1, &mut out),
            Err(NeighbourError::BadSkin(_))
        ));
        // Non-finite query points are skipped, as the reference rule implies.
        let q = vec![Vector::<2>::new(f64::NAN, 0.0), Vector::<2>::new(0.1, 0.0)];
        cl.cross_pairs(&x, &[1.0, 1.0], &q, &[1.0, 1.0], 2.0, 0.0, &mut out)
            .unwrap();
        assert_eq!(out, vec![[0, 1], [1, 1]]);
        let mut want = Vec::new();
        brute_force_cross_pairs(&x, &[1.0, 1.0], &q, &[1.0, 1.0], 2.0, 0.0, &mut want);
        assert_eq!(out, want);
    }

    /// Checks that `perm` is a permutation of `0..n` in which each cell's
    /// points form one contiguous run, ascending in index.
    fn check_cell_permutation(cl: &CellList<3>, perm: &[u32], n: usize) {
        assert_eq!(perm.len(), n);
        let mut seen = vec![false; n];
        for &p in perm {
            assert!(!seen[p as usize], "index {p} repeated");
            seen[p as usize] = true;
        }
        assert!(seen.iter().all(|&s| s));
        // Each cell's points form one contiguous run, ascending in index.
        let cells: Vec<u32> = perm.iter().map(|&p| cl.point_cell[p as usize]).collect();
        let mut done = vec![false; cl.num_cells()];
        for (m, w) in perm.windows(2).enumerate() {
            if cells[m] == cells[m + 1] {
                assert!(w[0] < w[1], "ascending within a cell");
            } else {
                assert!(!done[cells[m] as usize], "cell {} split", cells[m]);
                done[cells[m] as usize] = true;
            }
        }
        assert!(!done[cells[perm.len() - 1] as usize]);
    }

    #[test]
    fn cell_orders_are_permutations() {
        let mut rng = Rng(21);
        let mut cl = CellList::<3>::new();
        let (x, h) = cloud::<3>(&mut rng, 2000, 0.02, true);
        cl.build(&x, 0.05).unwrap();
        check_cell_permutation(&cl, &cl.cell_order(), x.len());
        check_cell_permutation(&cl, &cl.morton_order(), x.len());
        // Reordering by `cell_order` and rebuilding makes the stored order
        // the identity (the fast path of `pairs`), with the same pairs as the
        // reference.
        let perm = cl.cell_order();
        let xp: Vec<Vector<3>> = perm.iter().map(|&p| x[p as usize]).collect();
        let hp: Vec<f64> = perm.iter().map(|&p| h[p as usize]).collect();
        assert!(!cl.identity);
        cl.build(&xp, 0.05).unwrap();
        assert!(cl.identity, "reordered points are in cell order");
        let (mut got, mut want) = (Vec::new(), Vec::new());
        cl.pairs(&xp, &hp, 2.0, 0.0, &mut got).unwrap();
        brute_force_pairs(&xp, &hp, 2.0, 0.0, &mut want);
        assert!(!want.is_empty());
        assert_eq!(got, want);
    }

    /// Timing: 1e5 points in 3D, ~60 neighbours each (`cargo test --release
    /// -p csph-physics -- --ignored --nocapture neighbour_timing`). Reports
    /// the best of 5 runs; asserts nothing.
    #[test]
    #[ignore]
    fn neighbour_timing() {
        use std::time::Instant;
        let n = 100_000;
        let mut rng = Rng(99);
        let x0: Vec<Vector<3>> = (0..n).map(|_| Vector::<3>::from_fn(|_, _| rng.uniform())).collect();
        // n · (4/3)π (2h)³ = 60 neighbours.
        let h0 = 0.5 * (60.0 / (n as f64 * 4.0 / 3.0 * std::f64::consts::PI)).cbrt();
        let h = vec![h0; n];
        let cut = 2.0 * h0;
        let mut cl = CellList::<3>::new();
        let mut out = Vec::new();
        for (label, factor) in [
            ("random order", 1.0),
            ("random order", 0.5),
            ("Morton order", 1.0),
            ("cell order (fast path)", 1.0),
        ] {
            let x: Vec<Vector<3>> = match label {
                "random order" => x0.clone(),
                _ => {
                    cl.build(&x0, factor * cut).unwrap();
                    let perm = if label == "Morton order" {
                        cl.morton_order()
                    } else {
                        cl.cell_order()
                    };
                    perm.iter().map(|&p| x0[p as usize]).collect()
                }
            };
            let (mut tb, mut tp) = (f64::MAX, f64::MAX);
            for _ in 0..5 {
                let t0 = Instant::now();
                cl.build(&x, factor * cut).unwrap();
                tb = tb.min(t0.elapsed().as_secs_f64());
                let t0 = Instant::now();
                cl.pairs(&x, &h, 2.0, 0.0, &mut out).unwrap();
                tp = tp.min(t0.elapsed().as_secs_f64());
            }
            println!(
                "{label}, cell = {factor}·cutoff: build {:.2} ms, pairs {:.2} ms, {} pairs \
                 ({:.1} neighbours/particle), {:.3e} pairs/s",
                tb * 1e3,
                tp * 1e3,
                out.len(),
                2.0 * out.len() as f64 / n as f64,
                out.len() as f64 / tp
            );
        }
    }
}
