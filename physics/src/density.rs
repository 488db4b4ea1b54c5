//! How a particle's density evolves: the contact continuity equation, or a calibrated
//! kernel number-density sum.
//!
//! **Why not the continuity equation alone.** CSPH's continuity equation (Parshikov & Medin,
//! J. Comput. Phys. 180 (2002) 358, eq. 2.7) and its energy equation are driven by the same
//! pair work `(v_i − v*)·G_ij`, and in smooth flow the density it integrates agrees with the
//! density the particles' spacing implies. Through a shock it does not: the contact velocity
//! `u*` carries the Riemann solver's dissipation, which acts on the density as a diffusion
//! whose weight `1/Z` (the pair impedance) changes across the shock, and its integral over
//! the shock's passage leaves a density offset of fixed relative size — in particle units a
//! shock always looks the same, so the offset does not shrink with resolution. Measured on
//! Sod's shocked plateau, the spacing density `m/Δx` is right (+0.04 %) and so is the
//! internal energy (+0.004 %), but the continuity density is −1.75 % at every resolution,
//! and the pressure with it. Integrating the particle velocities instead of `u*` (the
//! classic `Σ V_j (v_i − v_j)·G`) overshoots by +2.7 %: no local divergence estimate is
//! the exact time derivative of a function of the positions, so each leaves its own
//! shock offset.
//!
//! **The kernel sum.** The number density `n_i = Σ_j W(r_ij, h_ij)` (self term included)
//! is a function of the positions. A particle that follows it has, at the end of every step,
//!
//! ```text
//! ρ_i = κ_i m_i n_i,        κ_i = ρ_i(0) / (m_i n_i(0))  fixed for the run,
//! ```
//!
//! so a particle that crosses a shock ends with `ρ_2/ρ_1 = n_2/n_1`, the spacing ratio up to
//! the change of the kernel sum's lattice error (a function of `h/Δx`, the same before and
//! after an isotropic compression, and exactly so in 1D), and the initial state is kept
//! exactly whatever the lattice. The number-density form (Hu & Adams, J. Comput. Phys. 213
//! (2006) 844) keeps interfaces between materials of very different particle masses sharp.
//! The continuity equation still gives the rate `dρ/dt` that predicts the mid-step and
//! end-of-step states on which the forces are evaluated; only the end-of-step density is
//! re-anchored, so an error of the sum (its dependence on `h` at fixed positions) stays local
//! and never accumulates. Integrating the kernel sum's rate `Σ_j (v_i − v_j)·∇_i W_ij / n_i`
//! instead, without its `∂W/∂h` term, was tried: it drifts from the sum through the shock
//! (+2.6 % on Sod).
//!
//! **Who follows it.** A kernel sum is only a density where the kernel is full and the
//! matter in it uniform. Near a free surface or a wall the sum is short of neighbours, and
//! following it would turn the closing of a gap (an impact) or the opening of one into a
//! density change; across a discontinuity of the initial lattice (Sod's 8:1 spacing jump)
//! it smooths, and `κ` calibrated on the initial smoothing is wrong once the flow changes
//! the jump. So the choice is made once, at the first force pass, from the Shepard sum
//! `Γ_i = Σ_j (m_j/ρ_j) W_ij` (1 in a uniform interior, 0.5–0.8 at a surface) and the
//! relative spread of the volumes `m_j/ρ_j` in the kernel: a particle with either departing
//! by more than [`UNIFORM_START`] follows the continuity equation for the whole run, every
//! other particle of a fluid (a material without strength or damage law) the kernel sum.
//! Solids keep the continuity equation: with the sum, the aluminium flyer and target of
//! `inputs/al_spall.toml` (elastic–plastic, spall cutoff) grew round-off by 10⁸ in 10⁻⁷ s
//! and ended with ±3 % density noise where the continuity equation's profile is smooth. A
//! fluid particle follows the sum until it is pulled (`p < −10⁻³ ρc²`: in tension a
//! kernel-sum density clumps, the tensile instability of summation SPH), from when on it
//! keeps the continuity equation for good (a one-way switch cannot ratchet). Measured
//! alternatives that switch in time (by `Γ`, by the volume spread, by a compression
//! indicator) all leak continuity into part of the shock and ratchet between the two
//! densities: on Toro's test 3 they leave −8 % to +0.8 % on the shocked shell, against
//! −0.01 % for the sum. Mass, momentum and energy exchange
//! are untouched: the pair rates stay antisymmetric, so the conservation properties of the
//! scheme do not depend on the density update.

use serde::{Deserialize, Serialize};

/// How the density of every particle evolves (`method.density`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DensityUpdate {
    /// The contact continuity equation alone (Parshikov & Medin 2002).
    Continuity,
    /// The kernel number-density sum, calibrated per particle at the start, for particles
    /// that start in uniform matter; the continuity equation for the others (module docs).
    /// The default: it is the only update whose shocked states converge.
    #[default]
    KernelSum,
}

/// Largest departure `|Γ − 1|` of the initial Shepard sum, and largest relative spread of
/// the initial volumes in the kernel, of a particle that follows the kernel sum: one with
/// more starts within a kernel's reach of a free surface, a wall or a discontinuity of the
/// initial lattice, and follows the continuity equation for the whole run.
pub const UNIFORM_START: f64 = 0.05;

/// Tension, as a fraction of `ρc²`, from which a particle leaves the kernel sum for good.
pub const TENSION_FRACTION: f64 = 1e-3;

/// Whether a particle whose initial kernel has the Shepard sum `shepard` and the relative
/// volume spread `spread` follows the kernel sum (module docs).
#[inline]
pub fn follows_kernel_sum(shepard: f64, spread: f64) -> bool {
    (shepard - 1.0).abs() <= UNIFORM_START && spread <= UNIFORM_START
}

/// Fixed-point unit of the kernel sums: `2⁶⁴`.
const UNIT: f64 = 18_446_744_073_709_551_616.0;

/// A dimensionless pair term as an exact fixed-point integer: `trunc(x · 2⁶⁴)`.
///
/// For `|x| < 2⁵³` it is formed from three 64-bit truncations (`x = a + 2⁻³²(b + 2⁻³² c')`
/// with every part of the sign of `x`, each step exact), which costs a few instructions where
/// the compiler's `f64 → i128` conversion is a library call; larger values (never a kernel
/// term) and NaN take that call.
#[inline(always)]
fn fixed(x: f64) -> i128 {
    const TWO_32: f64 = 4_294_967_296.0;
    if x.is_nan() || x.abs() >= 9.0e15 {
        return (x * UNIT) as i128;
    }
    let a = x as i64;
    let s1 = (x - a as f64) * TWO_32;
    let b = s1 as i64;
    let c = ((s1 - b as f64) * TWO_32) as i64;
    ((a as i128) << 64) + ((b as i128) << 32) + c as i128
}

/// Fixed-point unit of the number-density sum: `2⁵²` of `W(0, h_i)`.
const NUMBER_UNIT: f64 = 4_503_599_627_370_496.0;

/// A number-density term `W_ij / W(0, h_i)` as a fixed-point integer, `trunc(x · 2⁵²)`: one
/// 64-bit conversion (a term is below 2³ — `h_ij ≥ h_i/2` — far from the 2¹¹ at which the
/// conversion saturates; NaN gives 0). Resolution 2⁻⁵² of the particle's own `W(0, h_i)`, as
/// fine as an `f64` sum of terms of order 1.
#[inline(always)]
fn number_term(x: f64) -> i128 {
    (x * NUMBER_UNIT) as i64 as i128
}

/// Per-particle sums of one force pass, accumulated pair by pair (scratch: sized and cleared
/// with the rates, read once all pairs are in).
///
/// The sums are integers (fixed point: `2⁻⁵²` of `W(0, h_i)` for the number density, `2⁻⁶⁴`
/// of 1 for the Shepard sum and of `m_i/ρ_i` for the volumes' second moment), so
/// their value does not depend on the order in which own pairs, periodic images and the
/// halos of neighbour cells are added: a kernel sum's last bits would otherwise differ
/// between decompositions, where the continuity rate of a body in rigid motion is exactly
/// zero in any order (BENCHMARKS, "Shocked states").
#[derive(Clone, Debug, Default)]
pub struct KernelSums {
    /// `Σ_j W_ij / W(0, h_i)` over the pairs (the self term is added at the end).
    number: Vec<i128>,
    /// `Σ_j (m_j/ρ_j) W_ij` over the pairs.
    shepard: Vec<i128>,
    /// `Σ_j (m_j/ρ_j)² W_ij / (m_i/ρ_i)` over the pairs.
    volume_sq: Vec<i128>,
    /// `1/W(0, h_i)`.
    inv_w0: Vec<f64>,
    /// `ρ_i/m_i`.
    inv_vol: Vec<f64>,
    /// Whether the pass also sums the Shepard sum and the volumes' second moment: only a
    /// particle's first pass needs them (its calibration), so later passes add one term.
    moments: bool,
}

impl KernelSums {
    /// Sized for the particles whose self-kernel values `W(0, h_i)` and volumes `m_i/ρ_i`
    /// are given, every sum zero; with `moments`, the pass also forms the Shepard sums and
    /// volume spreads a calibration needs.
    pub fn clear(&mut self, w_self: impl Iterator<Item = f64>, vol: impl Iterator<Item = f64>, moments: bool) {
        self.moments = moments;
        self.inv_w0.clear();
        self.inv_w0.extend(w_self.map(|w| 1.0 / w));
        self.inv_vol.clear();
        self.inv_vol.extend(vol.map(|v| 1.0 / v));
        let n = self.inv_w0.len();
        for col in [&mut self.number, &mut self.shepard, &mut self.volume_sq] {
            col.clear();
            col.resize(n, 0);
        }
    }

    /// Number of particles the sums are sized for.
    pub fn len(&self) -> usize {
        self.number.len()
    }

    /// True when sized for no particle.
    pub fn is_empty(&self) -> bool {
        self.number.is_empty()
    }

    /// Adds the pair (i, j) to i's sums: kernel value `w` and the partner's volume
    /// `vol_j = m_j/ρ_j`.
    #[inline(always)]
    pub fn add(&mut self, i: usize, w: f64, vol_j: f64) {
        self.number[i] += number_term(w * self.inv_w0[i]);
        if self.moments {
            self.shepard[i] += fixed(vol_j * w);
            self.volume_sq[i] += fixed(vol_j * vol_j * w * self.inv_vol[i]);
        }
    }

    #[inline]
    fn float(x: i128) -> f64 {
        x as f64 / UNIT
    }

    /// Relative spread (kernel-weighted standard deviation over the mean) of the volumes in
    /// the kernel of particle `i`, the self term included.
    #[inline]
    pub fn volume_spread(&self, i: usize, w_self: f64, vol_i: f64) -> f64 {
        let (n, s1) = self.of(i, w_self, vol_i);
        let s2 = Self::float(self.volume_sq[i]) * vol_i + vol_i * vol_i * w_self;
        ((n * s2 / (s1 * s1)) - 1.0).max(0.0).sqrt()
    }

    /// `(n_i, Γ_i)` of particle `i`, the self term `w_self = W(0, h_i)` added (`Γ_i` only
    /// from a pass with moments).
    #[inline]
    pub fn of(&self, i: usize, w_self: f64, vol_i: f64) -> (f64, f64) {
        (
            w_self * (1.0 + self.number[i] as f64 / NUMBER_UNIT),
            Self::float(self.shepard[i]) + vol_i * w_self,
        )
    }
}

/// The initial calibration `κ_i` of a particle from its first kernel sums: `ρ_i/(m_i n_i)`
/// when it follows the kernel sum, 0 when it follows the continuity equation.
#[inline]
pub fn calibration(number: f64, shepard: f64, spread: f64, mass: f64, rho: f64) -> f64 {
    if follows_kernel_sum(shepard, spread) && number > 0.0 {
        rho / (mass * number)
    } else {
        0.0
    }
}

/// The end-of-step density of a particle with calibration `κ` (0: continuity) and number
/// density `n`, given its density from the continuity equation (module docs).
#[inline]
pub fn anchored(number: f64, kappa: f64, mass: f64, rho_continuity: f64) -> f64 {
    if kappa > 0.0 {
        kappa * mass * number
    } else {
        rho_continuity
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fast_fixed_point_conversion_is_the_exact_truncation() {
        let mut seed = 7u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            seed
        };
        let mut values = vec![
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.5,
            2f64.powi(-64),
            -(2f64.powi(-70)),
            8.9e15,
            -8.9e15,
            1e20,
        ];
        for _ in 0..100_000 {
            let bits = next();
            // mantissa and sign at random, exponents from 2^-80 to 2^50
            let e = (bits % 131) as i32 - 80;
            let m = 1.0 + (next() >> 12) as f64 / (1u64 << 52) as f64;
            let x = m * 2f64.powi(e) * if bits & (1 << 63) != 0 { -1.0 } else { 1.0 };
            values.push(x);
            values.push(x.trunc());
        }
        for x in values {
            assert_eq!(fixed(x), (x * UNIT) as i128, "{x:e}");
        }
        assert_eq!(fixed(f64::NAN), 0);
    }

    #[test]
    fn only_uniform_starts_follow_the_kernel_sum() {
        assert!(follows_kernel_sum(1.002, 0.0));
        assert!(!follows_kernel_sum(0.7, 0.0)); // a free surface or a wall
        assert!(!follows_kernel_sum(1.2, 0.3)); // the dense side of a contact
        assert!(!follows_kernel_sum(1.0, 0.5)); // volumes that differ across the kernel
        assert_eq!(calibration(2.0, 1.0, 0.0, 0.5, 1.0), 1.0);
        assert_eq!(calibration(2.0, 0.6, 0.0, 0.5, 1.0), 0.0);
    }

    #[test]
    fn kernel_sums_do_not_depend_on_the_order_of_the_pairs() {
        let terms = [(0.37, 1.3), (1e-9, 0.7), (0.21, 2.9), (0.0071, 1.1), (0.5, 0.9)];
        let (mut a, mut b) = (KernelSums::default(), KernelSums::default());
        a.clear([1.7].into_iter(), [1.2].into_iter(), true);
        b.clear([1.7].into_iter(), [1.2].into_iter(), true);
        for &(w, v) in &terms {
            a.add(0, w, v);
        }
        for &(w, v) in terms.iter().rev() {
            b.add(0, w, v);
        }
        assert_eq!(a.of(0, 1.7, 1.2), b.of(0, 1.7, 1.2));
        let plain: f64 = 1.7 + terms.iter().map(|t| t.0).sum::<f64>();
        assert!((a.of(0, 1.7, 1.2).0 - plain).abs() < 1e-14);
    }

    #[test]
    fn volume_spread_is_zero_for_equal_volumes() {
        let mut s = KernelSums::default();
        s.clear([1.0].into_iter(), [2.0].into_iter(), true);
        s.add(0, 0.5, 2.0);
        s.add(0, 0.25, 2.0);
        assert!(s.volume_spread(0, 1.0, 2.0) < 1e-12);
        s.add(0, 0.25, 4.0);
        assert!(s.volume_spread(0, 1.0, 2.0) > 0.1);
    }
}
