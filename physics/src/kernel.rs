//! SPH smoothing kernels in 1, 2 and 3 dimensions.
//!
//! All kernels are written as `W(r, h) = σ_D / h^D · f(q)` with `q = r / h`
//! and compact support `r < SUPPORT · h`, `SUPPORT = 2` for every kernel here.
//!
//! * [`CubicSpline`]: the M4 B-spline of Monaghan & Lattanzio, A&A 149 (1985)
//!   135, eq. (21):
//!   `f(q) = 1 − 3/2 q² + 3/4 q³` for `0 ≤ q < 1`, `1/4 (2 − q)³` for
//!   `1 ≤ q < 2`, with `σ_1 = 2/3`, `σ_2 = 10/(7π)`, `σ_3 = 1/π`.
//! * [`WendlandC2`], [`WendlandC4`]: Wendland, Adv. Comput. Math. 4 (1995)
//!   389, in the form and normalisation of Dehnen & Aly, MNRAS 425 (2012)
//!   1068, Table 1. Dehnen & Aly write `W = C / H^D · φ(r/H)` with support
//!   radius `H`; here `H = 2h`, so with `u = q/2 = r/H`,
//!   `W = (C / 2^D) / h^D · φ(u)`:
//!
//!   | kernel | D | φ(u)                               | C            | σ_D = C / 2^D |
//!   |--------|---|------------------------------------|--------------|---------------|
//!   | C2     | 1 | (1−u)³ (1+3u)                      | 5/4          | 5/8           |
//!   | C2     | 2 | (1−u)⁴ (1+4u)                      | 7/π          | 7/(4π)        |
//!   | C2     | 3 | (1−u)⁴ (1+4u)                      | 21/(2π)      | 21/(16π)      |
//!   | C4     | 1 | (1−u)⁵ (1+5u+8u²)                  | 3/2          | 3/4           |
//!   | C4     | 2 | (1−u)⁶ (1+6u+35/3 u²)              | 9/π          | 9/(4π)        |
//!   | C4     | 3 | (1−u)⁶ (1+6u+35/3 u²)              | 495/(32π)    | 495/(256π)    |
//!
//!   The constants follow from `∫ W dV = 1`, i.e. `C = 1 / ∫₀¹ φ(u) S_D u^{D−1} du`
//!   with `S_1 = 2`, `S_2 = 2π`, `S_3 = 4π` (checked symbolically and by the
//!   quadrature test below). The derivatives used are
//!   `d/du (1−u)³(1+3u) = −12u(1−u)²`, `d/du (1−u)⁴(1+4u) = −20u(1−u)³`,
//!   `d/du (1−u)⁵(1+5u+8u²) = −14u(1−u)⁴(1+4u)`,
//!   `d/du (1−u)⁶(1+6u+35/3u²) = −56/3 u(1−u)⁵(1+5u)`.
//!
//! The dimension `D` is a const generic; any `D` outside `1..=3` is rejected
//! at compile time (post-monomorphisation `const` assertion).
//!
//! Preconditions (not checked, these are hot-path functions): `h` finite and
//! `> 0`, `r ≥ 0`. For `r ≥ SUPPORT · h` every function returns exactly zero.

use crate::lanes::{F4, LANES};
use std::f64::consts::PI;

use crate::Vector;

/// `x^D` for the kernel dimension `D`, with the compile-time check `1 ≤ D ≤ 3`.
#[inline(always)]
fn pow_d<const D: usize>(x: f64) -> f64 {
    const { assert!(D >= 1 && D <= 3, "SPH kernels are defined for D = 1, 2, 3 only") };
    match D {
        1 => x,
        2 => x * x,
        _ => x * x * x,
    }
}

/// `v^{1/D}`: the length of a particle of volume `v` (its smoothing length is η times that).
#[inline(always)]
pub fn particle_size<const D: usize>(v: f64) -> f64 {
    match D {
        1 => v,
        2 => v.sqrt(),
        _ => v.cbrt(),
    }
}

/// A radially symmetric SPH smoothing kernel with compact support.
pub trait Kernel: Copy + Send + Sync + std::fmt::Debug + 'static {
    /// Support radius in units of `h`: `W(r, h) = 0` for `r ≥ SUPPORT · h`.
    const SUPPORT: f64;

    /// Kernel value `W(r, h)`, normalised so that `∫ W dV = 1` in `D` dimensions.
    fn w<const D: usize>(&self, r: f64, h: f64) -> f64;

    /// Radial derivative `∂W/∂r (r, h)` (never positive).
    fn dw<const D: usize>(&self, r: f64, h: f64) -> f64;

    /// Both `(W, ∂W/∂r)` at once, sharing the powers of `1/h` (the pair loop calls this).
    fn w_dw<const D: usize>(&self, r: f64, h: f64) -> (f64, f64);

    /// `(W, ∂W/∂r)` of four pairs, each lane bitwise [`Self::w`] and [`Self::dw`] (the
    /// vectorised pair loops call this; the default evaluates lane by lane).
    #[inline(always)]
    fn w_dw4<const D: usize>(&self, r: F4, h: F4) -> (F4, F4) {
        let mut w = F4::default();
        let mut dw = F4::default();
        for l in 0..LANES {
            w.0[l] = self.w::<D>(r.0[l], h.0[l]);
            dw.0[l] = self.dw::<D>(r.0[l], h.0[l]);
        }
        (w, dw)
    }

    /// Gradient `∇_x W(|dx|, h) = ∂W/∂r · dx / |dx|` with respect to the first
    /// point, where `dx = x_i − x_j`; zero for `dx = 0`. Exactly antisymmetric:
    /// `grad_w(−dx, h) = −grad_w(dx, h)`.
    #[inline]
    fn grad_w<const D: usize>(&self, dx: &Vector<D>, h: f64) -> Vector<D> {
        let r = dx.norm();
        if r > 0.0 {
            dx * (self.dw::<D>(r, h) / r)
        } else {
            Vector::<D>::zeros()
        }
    }
}

/// Cubic B-spline (M4) kernel of Monaghan & Lattanzio (1985), support `2h`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CubicSpline;

impl CubicSpline {
    /// Normalisation `σ_D` (2/3, 10/(7π), 1/π).
    #[inline(always)]
    const fn sigma<const D: usize>() -> f64 {
        match D {
            1 => 2.0 / 3.0,
            2 => 10.0 / (7.0 * PI),
            _ => 1.0 / PI,
        }
    }

    /// Shape `f(q)` (unnormalised).
    #[inline(always)]
    fn f(q: f64) -> f64 {
        if q < 1.0 {
            1.0 + q * q * (0.75 * q - 1.5)
        } else if q < 2.0 {
            let t = 2.0 - q;
            0.25 * t * t * t
        } else {
            0.0
        }
    }

    /// Shape derivative `f'(q)`.
    #[inline(always)]
    fn df(q: f64) -> f64 {
        if q < 1.0 {
            q * (2.25 * q - 3.0)
        } else if q < 2.0 {
            let t = 2.0 - q;
            -0.75 * t * t
        } else {
            0.0
        }
    }
}

impl Kernel for CubicSpline {
    const SUPPORT: f64 = 2.0;

    #[inline]
    fn w<const D: usize>(&self, r: f64, h: f64) -> f64 {
        let inv_h = 1.0 / h;
        Self::sigma::<D>() * pow_d::<D>(inv_h) * Self::f(r * inv_h)
    }

    #[inline]
    fn dw<const D: usize>(&self, r: f64, h: f64) -> f64 {
        let inv_h = 1.0 / h;
        Self::sigma::<D>() * pow_d::<D>(inv_h) * inv_h * Self::df(r * inv_h)
    }

    #[inline]
    fn w_dw<const D: usize>(&self, r: f64, h: f64) -> (f64, f64) {
        let inv_h = 1.0 / h;
        let norm = Self::sigma::<D>() * pow_d::<D>(inv_h);
        let q = r * inv_h;
        if q < 1.0 {
            let w = 1.0 + q * q * (0.75 * q - 1.5);
            let dw = q * (2.25 * q - 3.0);
            (norm * w, norm * inv_h * dw)
        } else if q < 2.0 {
            let t = 2.0 - q;
            let t2 = t * t;
            (norm * 0.25 * t2 * t, norm * inv_h * (-0.75 * t2))
        } else {
            (0.0, 0.0)
        }
    }

    #[inline(always)]
    fn w_dw4<const D: usize>(&self, r: F4, h: F4) -> (F4, F4) {
        // the branches of `f` and `df` as selects, in their operation order
        let inv_h = 1.0 / h;
        let norm = F4::splat(Self::sigma::<D>()) * inv_h.map(pow_d::<D>);
        let q = r * inv_h;
        let t = 2.0 - q;
        let inner = q.lt(F4::splat(1.0));
        let outer = q.lt(F4::splat(2.0));
        let f_in = 1.0 + q * q * (0.75 * q - 1.5);
        let f_out = 0.25 * t * t * t;
        let df_in = q * (2.25 * q - 3.0);
        let df_out = -0.75 * t * t;
        let f = F4::select(inner, f_in, F4::select(outer, f_out, F4::splat(0.0)));
        let df = F4::select(inner, df_in, F4::select(outer, df_out, F4::splat(0.0)));
        (norm * f, norm * inv_h * df)
    }
}

/// Wendland C2 kernel (Dehnen & Aly 2012, Table 1), rescaled to support `2h`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WendlandC2;

impl WendlandC2 {
    /// Normalisation `σ_D = C_D / 2^D` (5/8, 7/(4π), 21/(16π)).
    #[inline(always)]
    const fn sigma<const D: usize>() -> f64 {
        match D {
            1 => 5.0 / 8.0,
            2 => 7.0 / (4.0 * PI),
            _ => 21.0 / (16.0 * PI),
        }
    }

    /// `(φ(u), φ'(u))` for `0 ≤ u < 1` (caller checks the support).
    #[inline(always)]
    fn phi_dphi<const D: usize>(u: f64) -> (f64, f64) {
        let t = 1.0 - u;
        if D == 1 {
            let t2 = t * t;
            (t2 * t * (1.0 + 3.0 * u), -12.0 * u * t2)
        } else {
            let t3 = t * t * t;
            (t3 * t * (1.0 + 4.0 * u), -20.0 * u * t3)
        }
    }
}

impl Kernel for WendlandC2 {
    const SUPPORT: f64 = 2.0;

    #[inline]
    fn w<const D: usize>(&self, r: f64, h: f64) -> f64 {
        let inv_h = 1.0 / h;
        let u = 0.5 * r * inv_h;
        if u < 1.0 {
            let t = 1.0 - u;
            let phi = if D == 1 {
                t * t * t * (1.0 + 3.0 * u)
            } else {
                let t2 = t * t;
                t2 * t2 * (1.0 + 4.0 * u)
            };
            Self::sigma::<D>() * pow_d::<D>(inv_h) * phi
        } else {
            0.0
        }
    }

    #[inline]
    fn dw<const D: usize>(&self, r: f64, h: f64) -> f64 {
        let inv_h = 1.0 / h;
        let u = 0.5 * r * inv_h;
        if u < 1.0 {
            let t = 1.0 - u;
            let dphi = if D == 1 {
                -12.0 * u * t * t
            } else {
                -20.0 * u * t * t * t
            };
            // du/dr = 1 / (2h)
            Self::sigma::<D>() * pow_d::<D>(inv_h) * (0.5 * inv_h) * dphi
        } else {
            0.0
        }
    }

    #[inline]
    fn w_dw<const D: usize>(&self, r: f64, h: f64) -> (f64, f64) {
        let inv_h = 1.0 / h;
        let u = 0.5 * r * inv_h;
        if u < 1.0 {
            let norm = Self::sigma::<D>() * pow_d::<D>(inv_h);
            let (phi, dphi) = Self::phi_dphi::<D>(u);
            (norm * phi, norm * (0.5 * inv_h) * dphi)
        } else {
            (0.0, 0.0)
        }
    }
}

/// Wendland C4 kernel (Dehnen & Aly 2012, Table 1), rescaled to support `2h`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WendlandC4;

impl WendlandC4 {
    /// Normalisation `σ_D = C_D / 2^D` (3/4, 9/(4π), 495/(256π)).
    #[inline(always)]
    const fn sigma<const D: usize>() -> f64 {
        match D {
            1 => 3.0 / 4.0,
            2 => 9.0 / (4.0 * PI),
            _ => 495.0 / (256.0 * PI),
        }
    }

    /// `φ(u)` for `0 ≤ u < 1`.
    #[inline(always)]
    fn phi<const D: usize>(u: f64) -> f64 {
        let t = 1.0 - u;
        let t2 = t * t;
        if D == 1 {
            t2 * t2 * t * (1.0 + u * (5.0 + 8.0 * u))
        } else {
            let t3 = t2 * t;
            t3 * t3 * (1.0 + u * (6.0 + (35.0 / 3.0) * u))
        }
    }

    /// `φ'(u)` for `0 ≤ u < 1`.
    #[inline(always)]
    fn dphi<const D: usize>(u: f64) -> f64 {
        let t = 1.0 - u;
        let t2 = t * t;
        if D == 1 {
            -14.0 * u * t2 * t2 * (1.0 + 4.0 * u)
        } else {
            -(56.0 / 3.0) * u * t2 * t2 * t * (1.0 + 5.0 * u)
        }
    }
}

impl Kernel for WendlandC4 {
    const SUPPORT: f64 = 2.0;

    #[inline]
    fn w<const D: usize>(&self, r: f64, h: f64) -> f64 {
        let inv_h = 1.0 / h;
        let u = 0.5 * r * inv_h;
        if u < 1.0 {
            Self::sigma::<D>() * pow_d::<D>(inv_h) * Self::phi::<D>(u)
        } else {
            0.0
        }
    }

    #[inline]
    fn dw<const D: usize>(&self, r: f64, h: f64) -> f64 {
        let inv_h = 1.0 / h;
        let u = 0.5 * r * inv_h;
        if u < 1.0 {
            Self::sigma::<D>() * pow_d::<D>(inv_h) * (0.5 * inv_h) * Self::dphi::<D>(u)
        } else {
            0.0
        }
    }

    #[inline]
    fn w_dw<const D: usize>(&self, r: f64, h: f64) -> (f64, f64) {
        let inv_h = 1.0 / h;
        let u = 0.5 * r * inv_h;
        if u < 1.0 {
            let norm = Self::sigma::<D>() * pow_d::<D>(inv_h);
            (norm * Self::phi::<D>(u), norm * (0.5 * inv_h) * Self::dphi::<D>(u))
        } else {
            (0.0, 0.0)
        }
    }
}

/// Run-time choice of kernel, e.g. read from a scene file (`"cubic_spline"`,
/// `"wendland_c2"`, `"wendland_c4"`).
///
/// Hot loops should dispatch once (match on the kind, then call code generic
/// over [`Kernel`]); the methods here are convenience wrappers that match on
/// every call.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum KernelKind {
    /// [`CubicSpline`].
    #[default]
    CubicSpline,
    /// [`WendlandC2`].
    WendlandC2,
    /// [`WendlandC4`].
    WendlandC4,
}

impl KernelKind {
    /// Support radius in units of `h` of the selected kernel.
    #[inline]
    pub const fn support(self) -> f64 {
        match self {
            Self::CubicSpline => CubicSpline::SUPPORT,
            Self::WendlandC2 => WendlandC2::SUPPORT,
            Self::WendlandC4 => WendlandC4::SUPPORT,
        }
    }

    /// `W(r, h)` of the selected kernel in `D` dimensions.
    #[inline]
    pub fn w<const D: usize>(self, r: f64, h: f64) -> f64 {
        match self {
            Self::CubicSpline => CubicSpline.w::<D>(r, h),
            Self::WendlandC2 => WendlandC2.w::<D>(r, h),
            Self::WendlandC4 => WendlandC4.w::<D>(r, h),
        }
    }

    /// `∂W/∂r (r, h)` of the selected kernel in `D` dimensions.
    #[inline]
    pub fn dw<const D: usize>(self, r: f64, h: f64) -> f64 {
        match self {
            Self::CubicSpline => CubicSpline.dw::<D>(r, h),
            Self::WendlandC2 => WendlandC2.dw::<D>(r, h),
            Self::WendlandC4 => WendlandC4.dw::<D>(r, h),
        }
    }

    /// `(W, ∂W/∂r)` of the selected kernel in `D` dimensions.
    #[inline]
    pub fn w_dw<const D: usize>(self, r: f64, h: f64) -> (f64, f64) {
        match self {
            Self::CubicSpline => CubicSpline.w_dw::<D>(r, h),
            Self::WendlandC2 => WendlandC2.w_dw::<D>(r, h),
            Self::WendlandC4 => WendlandC4.w_dw::<D>(r, h),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Small deterministic PRNG (SplitMix64) so tests need no extra crate.
    struct Rng(u64);
    impl Rng {
        fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        }
        /// Uniform in [0, 1).
        fn uniform(&mut self) -> f64 {
            (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
        }
    }

    /// Surface area of the unit sphere in D dimensions (2, 2π, 4π).
    fn shell_area(d: usize) -> f64 {
        match d {
            1 => 2.0,
            2 => 2.0 * PI,
            _ => 4.0 * PI,
        }
    }

    /// ∫₀^{2h} W(r) S_D r^{D−1} dr by composite Simpson on each of [0, h]
    /// and [h, 2h] (the cubic spline's pieces join at r = h).
    fn radial_integral<K: Kernel, const D: usize>(k: K, h: f64) -> f64 {
        let n = 2000; // intervals per piece (even)
        let mut total = 0.0;
        for piece in 0..2 {
            let a = piece as f64 * h;
            let dr = h / n as f64;
            let g = |r: f64| k.w::<D>(r, h) * shell_area(D) * r.powi(D as i32 - 1);
            let mut s = g(a) + g(a + h);
            for m in 1..n {
                let wgt = if m % 2 == 1 { 4.0 } else { 2.0 };
                s += wgt * g(a + m as f64 * dr);
            }
            total += s * dr / 3.0;
        }
        total
    }

    fn check_normalisation<K: Kernel>(k: K) {
        // Each piece of every kernel here is a polynomial of degree ≤ 10 in r
        // (C4, 3D: (1−u)^6 · quadratic · r²), smooth inside [0,h] and [h,2h],
        // so Simpson's error with Δr = h/2000 is ~ Δr⁴ max|g''''|/180 ≲ 1e-12
        // relative (measured: ≤ 2.3e-14, i.e. rounding). A wrong normalisation
        // constant (a wrong rational factor or a missing π) is an O(1) error,
        // so a 1e-9 relative tolerance (tighter than the 1e-6 asked for) is far
        // above the quadrature error and far below any plausible mistake.
        // h = 0.37 also checks the 1/h^D scaling.
        for &h in &[1.0, 0.37] {
            let i1 = radial_integral::<K, 1>(k, h);
            let i2 = radial_integral::<K, 2>(k, h);
            let i3 = radial_integral::<K, 3>(k, h);
            for (d, i) in [(1, i1), (2, i2), (3, i3)] {
                assert!((i - 1.0).abs() < 1e-9, "{k:?} D={d} h={h}: ∫W dV = {i}");
            }
        }
    }

    #[test]
    fn normalisation_cubic() {
        check_normalisation(CubicSpline);
    }
    #[test]
    fn normalisation_wendland_c2() {
        check_normalisation(WendlandC2);
    }
    #[test]
    fn normalisation_wendland_c4() {
        check_normalisation(WendlandC4);
    }

    /// The constants in the tables equal the values in Dehnen & Aly (2012)
    /// Table 1 (C) divided by 2^D, and Monaghan & Lattanzio's σ.
    #[test]
    fn central_values_match_published_constants() {
        // W(0, h=1) = σ_D · f(0), f(0) = 1 for all kernels here. Tolerance: a
        // couple of ulps, since both sides are the same closed-form constant.
        let tol = 1e-15;
        let cases: [(f64, f64); 9] = [
            (CubicSpline.w::<1>(0.0, 1.0), 2.0 / 3.0),
            (CubicSpline.w::<2>(0.0, 1.0), 10.0 / (7.0 * PI)),
            (CubicSpline.w::<3>(0.0, 1.0), 1.0 / PI),
            (WendlandC2.w::<1>(0.0, 1.0), 5.0 / 4.0 / 2.0),
            (WendlandC2.w::<2>(0.0, 1.0), 7.0 / PI / 4.0),
            (WendlandC2.w::<3>(0.0, 1.0), 21.0 / (2.0 * PI) / 8.0),
            (WendlandC4.w::<1>(0.0, 1.0), 3.0 / 2.0 / 2.0),
            (WendlandC4.w::<2>(0.0, 1.0), 9.0 / PI / 4.0),
            (WendlandC4.w::<3>(0.0, 1.0), 495.0 / (32.0 * PI) / 8.0),
        ];
        for (i, (got, want)) in cases.iter().enumerate() {
            assert!((got - want).abs() <= tol * want, "case {i}: {got} vs {want}");
        }
    }

    fn check_derivative<K: Kernel, const D: usize>(k: K) {
        let h = 0.8;
        // Central difference with δ = 1e-5 h: truncation error δ²/6 |W'''| ≈
        // 2e-11 · scale, rounding error ≈ ε |W| / δ ≈ 1e-11 · scale, where
        // scale = W(0)/h. Tolerance 1e-8 · scale is far above both and far
        // below the size of any wrong derivative formula. Points within 2δ of
        // the support edge are skipped (one-sided there).
        let delta = 1e-5 * h;
        let scale = k.w::<D>(0.0, h) / h;
        let n = 997;
        for m in 0..=n {
            let r = 2.0 * h * m as f64 / n as f64;
            if r < 2.0 * delta || (r - 2.0 * h).abs() < 2.0 * delta {
                continue;
            }
            let fd = (k.w::<D>(r + delta, h) - k.w::<D>(r - delta, h)) / (2.0 * delta);
            let dw = k.dw::<D>(r, h);
            assert!((dw - fd).abs() < 1e-8 * scale, "{k:?} D={D} r={r}: dw={dw} fd={fd}");
            assert!(dw <= 0.0, "{k:?} D={D} r={r}: dw={dw} > 0");
            // w_dw must agree with the separate functions (same formulas, only
            // the operation order may differ: 1e-14 relative).
            let (w2, dw2) = k.w_dw::<D>(r, h);
            let w = k.w::<D>(r, h);
            assert!((w2 - w).abs() <= 1e-14 * scale * h, "{k:?} D={D} r={r}: w");
            assert!((dw2 - dw).abs() <= 1e-14 * scale, "{k:?} D={D} r={r}: dw");
        }
        // dW/dr(0) = 0 (the kernel is smooth at the origin).
        assert_eq!(k.dw::<D>(0.0, h), 0.0);
    }

    #[test]
    fn derivative_matches_finite_difference() {
        check_derivative::<_, 1>(CubicSpline);
        check_derivative::<_, 2>(CubicSpline);
        check_derivative::<_, 3>(CubicSpline);
        check_derivative::<_, 1>(WendlandC2);
        check_derivative::<_, 2>(WendlandC2);
        check_derivative::<_, 3>(WendlandC2);
        check_derivative::<_, 1>(WendlandC4);
        check_derivative::<_, 2>(WendlandC4);
        check_derivative::<_, 3>(WendlandC4);
    }

    fn check_support<K: Kernel, const D: usize>(k: K) {
        let h = 1.3;
        let edge = K::SUPPORT * h;
        for r in [edge, edge * (1.0 + 1e-12), edge + 1e-3, 3.0 * h, 1e6 * h, f64::INFINITY] {
            // Exact zeros: the pair loop relies on W = ∂W/∂r = 0 outside.
            assert_eq!(k.w::<D>(r, h), 0.0, "{k:?} D={D} r={r}");
            assert_eq!(k.dw::<D>(r, h), 0.0, "{k:?} D={D} r={r}");
            assert_eq!(k.w_dw::<D>(r, h), (0.0, 0.0), "{k:?} D={D} r={r}");
        }
        // Continuity at the edge: just inside, W is tiny relative to W(0)
        // (the cubic spline vanishes as (1 − r/2h)³, so at 1e-4 inside it is
        // ~1e-12 of W(0); tolerance 1e-10).
        let r_in = edge * (1.0 - 1e-4);
        assert!(k.w::<D>(r_in, h) > 0.0);
        assert!(k.w::<D>(r_in, h) < 1e-10 * k.w::<D>(0.0, h));
    }

    #[test]
    fn vanishes_at_and_beyond_support() {
        check_support::<_, 1>(CubicSpline);
        check_support::<_, 2>(CubicSpline);
        check_support::<_, 3>(CubicSpline);
        check_support::<_, 1>(WendlandC2);
        check_support::<_, 2>(WendlandC2);
        check_support::<_, 3>(WendlandC2);
        check_support::<_, 1>(WendlandC4);
        check_support::<_, 2>(WendlandC4);
        check_support::<_, 3>(WendlandC4);
    }

    fn check_antisymmetry<K: Kernel, const D: usize>(k: K, rng: &mut Rng) {
        for _ in 0..1000 {
            let xi = Vector::<D>::from_fn(|_, _| 4.0 * rng.uniform() - 2.0);
            let xj = Vector::<D>::from_fn(|_, _| 4.0 * rng.uniform() - 2.0);
            let hi = 0.5 + rng.uniform();
            let hj = 0.5 + rng.uniform();
            // Pair-averaged h, as the pair loop uses; h_ij = h_ji exactly.
            let hij = 0.5 * (hi + hj);
            let hji = 0.5 * (hj + hi);
            let gi = k.grad_w::<D>(&(xi - xj), hij);
            let gj = k.grad_w::<D>(&(xj - xi), hji);
            // Exact: negating dx is exact in floating point and |dx| is the same
            // bit pattern, so the sum must be exactly zero (tolerance 0).
            assert_eq!(gi + gj, Vector::<D>::zeros(), "{k:?} D={D}");
            // The gradient points from j towards i with magnitude |∂W/∂r| and
            // is directed towards decreasing W, i.e. gi·(xi − xj) ≤ 0.
            let r = (xi - xj).norm();
            assert!((gi.norm() - k.dw::<D>(r, hij).abs()).abs() <= 1e-14 * gi.norm().max(1e-300));
            assert!(gi.dot(&(xi - xj)) <= 0.0);
        }
    }

    #[test]
    fn gradient_antisymmetry() {
        let mut rng = Rng(42);
        check_antisymmetry::<_, 1>(CubicSpline, &mut rng);
        check_antisymmetry::<_, 2>(CubicSpline, &mut rng);
        check_antisymmetry::<_, 3>(CubicSpline, &mut rng);
        check_antisymmetry::<_, 1>(WendlandC2, &mut rng);
        check_antisymmetry::<_, 2>(WendlandC2, &mut rng);
        check_antisymmetry::<_, 3>(WendlandC2, &mut rng);
        check_antisymmetry::<_, 1>(WendlandC4, &mut rng);
        check_antisymmetry::<_, 2>(WendlandC4, &mut rng);
        check_antisymmetry::<_, 3>(WendlandC4, &mut rng);
        // Zero separation gives a zero gradient, not NaN.
        assert_eq!(
            CubicSpline.grad_w::<3>(&Vector::<3>::zeros(), 1.0),
            Vector::<3>::zeros()
        );
    }

    /// max_x |Σ_j V_j W(x − x_j, h) − 1| on a square/cubic lattice of spacing
    /// dx = 1 (V_j = dx^D = 1) with h = η·dx. By the lattice's reflection
    /// symmetries the sup over all x equals the sup over [0, 1/2]^D, sampled
    /// on a uniform grid of 26² (2D) or 16³ (3D) points including the lattice
    /// site and the cell centre (a finer 26³ grid gives the same sup in 3D).
    fn lattice_sum_error<K: Kernel, const D: usize>(k: K, eta: f64) -> f64 {
        let h = eta;
        let reach = (K::SUPPORT * h + 0.5).ceil() as i64;
        let side = 2 * reach + 1;
        let m: usize = if D == 3 { 16 } else { 26 };
        let mut worst: f64 = 0.0;
        for p in 0..m.pow(D as u32) {
            let mut rest = p;
            let x = Vector::<D>::from_fn(|_, _| {
                let v = (rest % m) as f64 / (m - 1) as f64 * 0.5;
                rest /= m;
                v
            });
            let mut sum = 0.0;
            for q in 0..side.pow(D as u32) {
                let mut rest = q;
                let xj = Vector::<D>::from_fn(|_, _| {
                    let v = rest % side - reach;
                    rest /= side;
                    v as f64
                });
                sum += k.w::<D>((x - xj).norm(), h);
            }
            worst = worst.max((sum - 1.0).abs());
        }
        worst
    }

    #[test]
    fn lattice_partition_of_unity() {
        // Cubic spline at η = h/dx = 1.2: the partition-of-unity error is the
        // aliasing of the kernel's Fourier transform at the reciprocal-lattice
        // wavenumbers 2π/dx, a property of the discretisation, not rounding.
        // Measured sup: 2D 3.7e-3, 3D 5.6e-3. Tolerances 5e-3 (2D) and 7e-3
        // (3D) leave ~25 % headroom and still fail for a wrong normalisation
        // (≥ percent level) or a wrong h scaling.
        let e2 = lattice_sum_error::<_, 2>(CubicSpline, 1.2);
        let e3 = lattice_sum_error::<_, 3>(CubicSpline, 1.2);
        assert!(e2 < 5e-3, "cubic 2D lattice sum error {e2}");
        assert!(e3 < 7e-3, "cubic 3D lattice sum error {e3}");
        // Wendland kernels need more neighbours for the same accuracy
        // (at η = 1.2 their error exceeds 1 % here), so they are checked at
        // η = 1.6: measured sups C2 4.2e-3 (2D), 2.7e-3 (3D), C4 1.8e-3 (2D),
        // 1.5e-3 (3D); tolerance 6e-3.
        for (name, e) in [
            ("C2 2D", lattice_sum_error::<_, 2>(WendlandC2, 1.6)),
            ("C2 3D", lattice_sum_error::<_, 3>(WendlandC2, 1.6)),
            ("C4 2D", lattice_sum_error::<_, 2>(WendlandC4, 1.6)),
            ("C4 3D", lattice_sum_error::<_, 3>(WendlandC4, 1.6)),
        ] {
            assert!(e < 6e-3, "Wendland {name} lattice sum error {e}");
        }
    }

    #[test]
    fn kernel_kind_serde_and_dispatch() {
        use serde::Deserialize;
        use serde::de::IntoDeserializer;
        use serde::de::value::{Error as DeError, StrDeserializer};
        let parse = |s: &'static str| {
            let d: StrDeserializer<'_, DeError> = s.into_deserializer();
            KernelKind::deserialize(d)
        };
        assert_eq!(parse("cubic_spline").ok(), Some(KernelKind::CubicSpline));
        assert_eq!(parse("wendland_c2").ok(), Some(KernelKind::WendlandC2));
        assert_eq!(parse("wendland_c4").ok(), Some(KernelKind::WendlandC4));
        assert!(parse("CubicSpline").is_err(), "names are snake_case");
        // Dispatch gives bit-identical results to the static kernels.
        for r in [0.0, 0.3, 1.0, 1.7, 2.5] {
            assert_eq!(KernelKind::WendlandC4.w::<3>(r, 1.1), WendlandC4.w::<3>(r, 1.1));
            assert_eq!(KernelKind::CubicSpline.dw::<2>(r, 1.1), CubicSpline.dw::<2>(r, 1.1));
            assert_eq!(KernelKind::WendlandC2.w_dw::<1>(r, 1.1), WendlandC2.w_dw::<1>(r, 1.1));
        }
        assert_eq!(KernelKind::WendlandC2.support(), 2.0);
    }
}
