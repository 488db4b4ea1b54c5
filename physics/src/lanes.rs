//! Four pairs at a time: lane types for the vectorised pair loops.
//!
//! [`F4`] holds one `f64` per lane, [`M4`] one flag per lane, [`V4`] a `D`-vector and [`T4`] a
//! `D×D` matrix of lanes. Every operation is a plain loop over the four lanes, written so
//! that the compiler turns it into one SIMD instruction (two with SSE2, one with AVX); no
//! branch depends on a lane's value — choices are [`F4::select`]s. Each lane computes with
//! exactly the IEEE operations, in the same order, that the scalar code does, so a pair gives
//! the same bits whichever width the machine runs ([`crate::scheme`] dispatches at run time).

use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// Lanes per vector.
pub const LANES: usize = 4;

/// Four `f64` lanes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C, align(32))]
pub struct F4(pub [f64; LANES]);

/// Four flags.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct M4(pub [bool; LANES]);

impl M4 {
    /// The first `n` lanes set.
    #[inline(always)]
    pub fn first(n: usize) -> Self {
        M4(std::array::from_fn(|l| l < n))
    }

    /// Lane-wise and.
    #[inline(always)]
    pub fn and(self, o: Self) -> Self {
        M4(std::array::from_fn(|l| self.0[l] & o.0[l]))
    }
}

impl F4 {
    /// All lanes `x`.
    #[inline(always)]
    pub fn splat(x: f64) -> Self {
        F4([x; LANES])
    }

    /// `f` applied to each lane.
    #[inline(always)]
    pub fn map(self, f: impl Fn(f64) -> f64) -> Self {
        F4(std::array::from_fn(|l| f(self.0[l])))
    }

    /// `f` applied lane by lane to `self` and `o`.
    #[inline(always)]
    pub fn zip(self, o: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        F4(std::array::from_fn(|l| f(self.0[l], o.0[l])))
    }

    /// Square root.
    #[inline(always)]
    pub fn sqrt(self) -> Self {
        self.map(f64::sqrt)
    }

    /// Absolute value.
    #[inline(always)]
    pub fn abs(self) -> Self {
        self.map(f64::abs)
    }

    /// The magnitude of `self` with the sign of `sign`.
    #[inline(always)]
    pub fn copysign(self, sign: Self) -> Self {
        self.zip(sign, f64::copysign)
    }

    /// `self < o`.
    #[inline(always)]
    pub fn lt(self, o: Self) -> M4 {
        M4(std::array::from_fn(|l| self.0[l] < o.0[l]))
    }

    /// `self > o`.
    #[inline(always)]
    pub fn gt(self, o: Self) -> M4 {
        M4(std::array::from_fn(|l| self.0[l] > o.0[l]))
    }

    /// `self == o`.
    #[inline(always)]
    pub fn eq(self, o: Self) -> M4 {
        M4(std::array::from_fn(|l| self.0[l] == o.0[l]))
    }

    /// `a` where `m` is set, else `b`.
    #[inline(always)]
    pub fn select(m: M4, a: Self, b: Self) -> Self {
        F4(std::array::from_fn(|l| if m.0[l] { a.0[l] } else { b.0[l] }))
    }

    /// The lanes of `self` where `m` is set, 0 elsewhere.
    #[inline(always)]
    pub fn masked(self, m: M4) -> Self {
        Self::select(m, self, F4::splat(0.0))
    }

    /// [`f64::max`] lane by lane (non-NaN operands).
    #[inline(always)]
    pub fn max(self, o: Self) -> Self {
        F4(std::array::from_fn(|l| {
            let (a, b) = (self.0[l], o.0[l]);
            if a > b { a } else { b }
        }))
    }

    /// [`f64::min`] lane by lane (non-NaN operands).
    #[inline(always)]
    pub fn min(self, o: Self) -> Self {
        F4(std::array::from_fn(|l| {
            let (a, b) = (self.0[l], o.0[l]);
            if a < b { a } else { b }
        }))
    }

    /// [`f64::clamp`] lane by lane (`lo ≤ hi`).
    #[inline(always)]
    pub fn clamp(self, lo: Self, hi: Self) -> Self {
        F4(std::array::from_fn(|l| {
            let x = self.0[l];
            if x < lo.0[l] {
                lo.0[l]
            } else if x > hi.0[l] {
                hi.0[l]
            } else {
                x
            }
        }))
    }

    /// Sum of the lanes in a fixed order, `((l0 + l1) + l2) + l3`.
    #[inline(always)]
    pub fn sum(self) -> f64 {
        ((self.0[0] + self.0[1]) + self.0[2]) + self.0[3]
    }

    /// Largest lane.
    #[inline(always)]
    pub fn max_lane(self) -> f64 {
        self.0[0].max(self.0[1]).max(self.0[2]).max(self.0[3])
    }
}

macro_rules! lane_op {
    ($tr:ident, $f:ident, $op:tt, $atr:ident, $af:ident) => {
        impl $tr for F4 {
            type Output = F4;
            #[inline(always)]
            fn $f(self, o: F4) -> F4 {
                F4(std::array::from_fn(|l| self.0[l] $op o.0[l]))
            }
        }
        impl $tr<f64> for F4 {
            type Output = F4;
            #[inline(always)]
            fn $f(self, o: f64) -> F4 {
                F4(std::array::from_fn(|l| self.0[l] $op o))
            }
        }
        impl $tr<F4> for f64 {
            type Output = F4;
            #[inline(always)]
            fn $f(self, o: F4) -> F4 {
                F4(std::array::from_fn(|l| self $op o.0[l]))
            }
        }
        impl $atr for F4 {
            #[inline(always)]
            fn $af(&mut self, o: F4) {
                *self = *self $op o;
            }
        }
    };
}
lane_op!(Add, add, +, AddAssign, add_assign);
lane_op!(Sub, sub, -, SubAssign, sub_assign);
lane_op!(Mul, mul, *, MulAssign, mul_assign);

impl Div for F4 {
    type Output = F4;
    #[inline(always)]
    fn div(self, o: F4) -> F4 {
        F4(std::array::from_fn(|l| self.0[l] / o.0[l]))
    }
}

impl Div<F4> for f64 {
    type Output = F4;
    #[inline(always)]
    fn div(self, o: F4) -> F4 {
        F4(std::array::from_fn(|l| self / o.0[l]))
    }
}

impl Neg for F4 {
    type Output = F4;
    #[inline(always)]
    fn neg(self) -> F4 {
        self.map(|x| -x)
    }
}

/// A `D`-vector of lanes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct V4<const D: usize>(pub [F4; D]);

impl<const D: usize> Default for V4<D> {
    fn default() -> Self {
        V4([F4::default(); D])
    }
}

impl<const D: usize> V4<D> {
    /// Every lane `v`.
    #[inline(always)]
    pub fn splat(v: &crate::Vector<D>) -> Self {
        V4(std::array::from_fn(|a| F4::splat(v[a])))
    }

    /// Lane `l` set to `v`.
    #[inline(always)]
    pub fn set_lane(&mut self, l: usize, v: &crate::Vector<D>) {
        for a in 0..D {
            self.0[a].0[l] = v[a];
        }
    }

    /// Lane `l` as a vector.
    #[inline(always)]
    pub fn lane(&self, l: usize) -> crate::Vector<D> {
        crate::Vector::<D>::from_fn(|a, _| self.0[a].0[l])
    }

    /// Dot product, summed over the axes in order (as nalgebra does).
    #[inline(always)]
    pub fn dot(&self, o: &Self) -> F4 {
        let mut s = self.0[0] * o.0[0];
        for a in 1..D {
            s += self.0[a] * o.0[a];
        }
        s
    }

    /// Each component times `s`.
    #[inline(always)]
    pub fn scale(&self, s: F4) -> Self {
        V4(std::array::from_fn(|a| self.0[a] * s))
    }

    /// Sum of the lanes of each component ([`F4::sum`]).
    #[inline(always)]
    pub fn sum(&self) -> crate::Vector<D> {
        crate::Vector::<D>::from_fn(|a, _| self.0[a].sum())
    }

    /// The lanes where `m` is set, 0 elsewhere.
    #[inline(always)]
    pub fn masked(&self, m: M4) -> Self {
        V4(std::array::from_fn(|a| self.0[a].masked(m)))
    }
}

impl<const D: usize> Add for V4<D> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        V4(std::array::from_fn(|a| self.0[a] + o.0[a]))
    }
}

impl<const D: usize> Sub for V4<D> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        V4(std::array::from_fn(|a| self.0[a] - o.0[a]))
    }
}

impl<const D: usize> AddAssign for V4<D> {
    #[inline(always)]
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}

/// A `D×D` matrix of lanes, `T4.0[row][column]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct T4<const D: usize>(pub [[F4; D]; D]);

impl<const D: usize> Default for T4<D> {
    fn default() -> Self {
        T4([[F4::default(); D]; D])
    }
}

impl<const D: usize> T4<D> {
    /// Every lane `m`.
    #[inline(always)]
    pub fn splat(m: &crate::Matrix<D>) -> Self {
        T4(std::array::from_fn(|r| std::array::from_fn(|c| F4::splat(m[(r, c)]))))
    }

    /// Lane `l` set to `m`.
    #[inline(always)]
    pub fn set_lane(&mut self, l: usize, m: &crate::Matrix<D>) {
        for r in 0..D {
            for c in 0..D {
                self.0[r][c].0[l] = m[(r, c)];
            }
        }
    }

    /// `self · v`, each row summed over the columns in order (as nalgebra's product).
    #[inline(always)]
    pub fn mul_vec(&self, v: &V4<D>) -> V4<D> {
        V4(std::array::from_fn(|r| {
            let mut s = self.0[r][0] * v.0[0];
            for c in 1..D {
                s += self.0[r][c] * v.0[c];
            }
            s
        }))
    }
}

impl<const D: usize> Add for T4<D> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        T4(std::array::from_fn(|r| {
            std::array::from_fn(|c| self.0[r][c] + o.0[r][c])
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_compute_what_scalars_compute() {
        let a = F4([1.5, -2.0, 0.25, 3.0]);
        let b = F4([0.5, 4.0, -1.0, 3.0]);
        for l in 0..LANES {
            let (x, y) = (a.0[l], b.0[l]);
            assert_eq!((a + b).0[l], x + y);
            assert_eq!((a * b).0[l], x * y);
            assert_eq!((a / b).0[l], x / y);
            assert_eq!(a.max(b).0[l], x.max(y));
            assert_eq!(a.min(b).0[l], x.min(y));
            assert_eq!(a.abs().sqrt().0[l], x.abs().sqrt());
            assert_eq!(a.clamp(F4::splat(-1.0), F4::splat(2.0)).0[l], x.clamp(-1.0, 2.0));
            assert_eq!(a.copysign(b).0[l], x.copysign(y));
        }
        assert_eq!(F4::select(a.gt(b), a, b), a.max(b));
        assert_eq!(a.masked(M4::first(2)), F4([1.5, -2.0, 0.0, 0.0]));
        assert_eq!(a.sum(), ((1.5 + -2.0) + 0.25) + 3.0);
        assert_eq!(a.max_lane(), 3.0);
        // vectors and matrices against nalgebra
        let u = crate::Vector::<3>::new(0.3, -1.2, 2.0);
        let w = crate::Vector::<3>::new(-0.7, 0.4, 1.1);
        let m = crate::Matrix::<3>::new(1.0, 0.2, -0.3, 0.5, 2.0, 0.1, -0.4, 0.6, 1.5);
        let (mut u4, w4) = (V4::<3>::splat(&u), V4::<3>::splat(&w));
        u4.set_lane(2, &w);
        assert_eq!(u4.dot(&w4).0[0], u.dot(&w));
        assert_eq!(u4.lane(2), w);
        assert_eq!(T4::<3>::splat(&m).mul_vec(&w4).lane(1), m * w);
        assert_eq!(
            (T4::<3>::splat(&m) + T4::<3>::splat(&m)).mul_vec(&w4).lane(3),
            (m + m) * w
        );
    }
}
