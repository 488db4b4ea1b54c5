//! Exact Riemann solver for the 1D Euler equations with an ideal gas (γ-law) equation of state.
//!
//! Follows E. F. Toro, *Riemann Solvers and Numerical Methods for Fluid Dynamics*, 3rd ed.
//! (Springer, 2009), chapter 4:
//!
//! * the star pressure `p*` is the root of `f(p) = f_L(p) + f_R(p) + (u_R − u_L)` (eq. 4.5), with
//!   `f_K` the shock branch (eq. 4.6, `p > p_K`) or the rarefaction branch (eq. 4.7, `p ≤ p_K`);
//! * `f` is increasing and concave (§4.3.1), so Newton's method (eq. 4.44) converges; it is
//!   started from Toro's adaptive guess (PVRS when the pressures are close, two-rarefaction
//!   guess when `p_PV` is below both pressures, two-shock guess otherwise, §9.5.1) and guarded
//!   by a bracket, falling back to bisection if a step leaves it;
//! * `u* = ½(u_L + u_R) + ½(f_R(p*) − f_L(p*))` (eq. 4.9); the star densities follow from the
//!   shock (eq. 4.50, 4.57) or isentropic (eq. 4.53, 4.60) relations;
//! * sampling at `ξ = x/t` follows §4.5 (fans: eq. 4.56 and 4.63);
//! * a vacuum opens when `u_R − u_L ≥ 2(c_L + c_R)/(γ − 1)` (pressure positivity condition,
//!   eq. 4.40). [`ExactRiemann::star`] then returns [`ExactError::Vacuum`];
//!   [`ExactRiemann::solve`] returns the vacuum solution of §4.6.3: two rarefactions whose
//!   tails are the vacuum fronts `u_L + 2c_L/(γ−1)` and `u_R − 2c_R/(γ−1)`.
//!
//! Initial states with zero density or pressure are not accepted.

use super::{ExactError, check_gamma};
use serde::{Deserialize, Serialize};

/// A primitive state of an ideal gas: density, velocity, pressure.
///
/// In the multi-dimensional solutions ([`super::Sedov`], [`super::Noh`]) `u` is the radial
/// velocity.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Primitive {
    /// Mass density.
    pub rho: f64,
    /// Velocity (radial velocity in the radially symmetric solutions).
    pub u: f64,
    /// Pressure.
    pub p: f64,
}

impl Primitive {
    /// Build a state from density, velocity and pressure.
    #[inline]
    pub const fn new(rho: f64, u: f64, p: f64) -> Self {
        Self { rho, u, p }
    }

    /// Adiabatic sound speed `sqrt(γ p / ρ)`; zero in a vacuum (`ρ = 0`).
    #[inline]
    pub fn sound_speed(&self, gamma: f64) -> f64 {
        if self.rho > 0.0 {
            (gamma * self.p / self.rho).sqrt()
        } else {
            0.0
        }
    }

    /// Specific internal energy `p / ((γ − 1) ρ)`; zero in a vacuum (`ρ = 0`).
    #[inline]
    pub fn internal_energy(&self, gamma: f64) -> f64 {
        if self.rho > 0.0 {
            self.p / ((gamma - 1.0) * self.rho)
        } else {
            0.0
        }
    }
}

/// The star region between the two nonlinear waves: common pressure and velocity, and the
/// densities on either side of the contact.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Star {
    /// Star pressure `p*`.
    pub p: f64,
    /// Star (contact) velocity `u*`.
    pub u: f64,
    /// Density between the left wave and the contact, `ρ*L`.
    pub rho_left: f64,
    /// Density between the contact and the right wave, `ρ*R`.
    pub rho_right: f64,
}

/// Exact Riemann solver for an ideal gas with ratio of specific heats `γ`.
#[derive(Clone, Copy, Debug)]
pub struct ExactRiemann {
    g: Gas,
}

/// Constants of the γ-law gas that the formulas use (Toro's G1…G8, named).
#[derive(Clone, Copy, Debug)]
struct Gas {
    gamma: f64,
    /// (γ − 1)/(2γ)
    z: f64,
    /// (γ + 1)/(2γ)
    zp: f64,
    /// 2γ/(γ − 1)
    inv_z: f64,
    /// 2/(γ − 1)
    two_over_gm1: f64,
    /// 2/(γ + 1)
    two_over_gp1: f64,
    /// (γ − 1)/(γ + 1)
    gm1_over_gp1: f64,
    /// (γ − 1)/2
    half_gm1: f64,
}

impl Gas {
    fn new(gamma: f64) -> Self {
        Self {
            gamma,
            z: (gamma - 1.0) / (2.0 * gamma),
            zp: (gamma + 1.0) / (2.0 * gamma),
            inv_z: 2.0 * gamma / (gamma - 1.0),
            two_over_gm1: 2.0 / (gamma - 1.0),
            two_over_gp1: 2.0 / (gamma + 1.0),
            gm1_over_gp1: (gamma - 1.0) / (gamma + 1.0),
            half_gm1: 0.5 * (gamma - 1.0),
        }
    }

    /// `f_K(p)` and its derivative for the state `s` with sound speed `c` (Toro eq. 4.6, 4.7,
    /// 4.37).
    #[inline]
    fn pressure_function(&self, p: f64, s: &Primitive, c: f64) -> (f64, f64) {
        if p > s.p {
            // Shock branch.
            let a = self.two_over_gp1 / s.rho;
            let b = self.gm1_over_gp1 * s.p;
            let q = (a / (p + b)).sqrt();
            let f = (p - s.p) * q;
            let df = q * (1.0 - 0.5 * (p - s.p) / (p + b));
            (f, df)
        } else {
            // Rarefaction branch.
            let ratio = p / s.p;
            let f = self.two_over_gm1 * c * (ratio.powf(self.z) - 1.0);
            let df = ratio.powf(-self.zp) / (s.rho * c);
            (f, df)
        }
    }

    /// Density behind the wave that takes state `s` to pressure `p` (shock or isentrope).
    #[inline]
    fn star_density(&self, p: f64, s: &Primitive) -> f64 {
        let ratio = p / s.p;
        if p > s.p {
            s.rho * (ratio + self.gm1_over_gp1) / (self.gm1_over_gp1 * ratio + 1.0)
        } else {
            s.rho * ratio.powf(1.0 / self.gamma)
        }
    }
}

/// Check a state and return its sound speed.
fn check_state(g: &Gas, s: &Primitive, side: &'static str) -> Result<f64, ExactError> {
    if !(s.rho.is_finite() && s.rho > 0.0) {
        return Err(ExactError::NonPositiveDensity {
            which: side,
            value: s.rho,
        });
    }
    if !(s.p.is_finite() && s.p > 0.0) {
        return Err(ExactError::NonPositivePressure {
            which: side,
            value: s.p,
        });
    }
    if !s.u.is_finite() {
        let which = if side == "left" {
            "left velocity"
        } else {
            "right velocity"
        };
        return Err(ExactError::NonFinite { which, value: s.u });
    }
    Ok((g.gamma * s.p / s.rho).sqrt())
}

/// Relative change of the pressure iterate at which Newton's method stops. Newton converges
/// quadratically, so the last step leaves an error far below this.
const PRESSURE_TOLERANCE: f64 = 1e-13;
/// Iteration cap for the star-pressure solve (bisection steps included).
const MAX_ITERATIONS: usize = 200;

impl ExactRiemann {
    /// A solver for the ratio of specific heats `gamma` (finite, > 1).
    pub fn new(gamma: f64) -> Result<Self, ExactError> {
        check_gamma(gamma)?;
        Ok(Self { g: Gas::new(gamma) })
    }

    /// The ratio of specific heats.
    #[inline]
    pub fn gamma(&self) -> f64 {
        self.g.gamma
    }

    /// The star state of the Riemann problem `left | right`.
    ///
    /// Errors: invalid states (non-positive or non-finite density or pressure, non-finite
    /// velocity), [`ExactError::Vacuum`] when the states separate fast enough to open a vacuum
    /// (then there is no star state; see [`Self::solve`]), or [`ExactError::NoConvergence`].
    pub fn star(&self, left: Primitive, right: Primitive) -> Result<Star, ExactError> {
        let g = &self.g;
        let cl = check_state(g, &left, "left")?;
        let cr = check_state(g, &right, "right")?;
        self.star_with_sound_speeds(&left, &right, cl, cr)
    }

    fn star_with_sound_speeds(
        &self,
        left: &Primitive,
        right: &Primitive,
        cl: f64,
        cr: f64,
    ) -> Result<Star, ExactError> {
        let g = &self.g;
        let du = right.u - left.u;
        let critical = g.two_over_gm1 * (cl + cr);
        if du >= critical {
            return Err(ExactError::Vacuum { du, critical });
        }
        let f = |p: f64| {
            let (fl, dfl) = g.pressure_function(p, left, cl);
            let (fr, dfr) = g.pressure_function(p, right, cr);
            (fl + fr + du, dfl + dfr)
        };

        // f is increasing and concave; f(0) = du - critical < 0, so p* > 0. Keep a bracket
        // lo < p* < hi and fall back to bisection if a Newton step leaves it.
        let mut lo = 0.0_f64;
        let mut hi = f64::INFINITY;
        let mut p = self.guess(left, right, cl, cr);
        let mut change = f64::INFINITY;
        for _ in 0..MAX_ITERATIONS {
            let (fp, dfp) = f(p);
            if fp == 0.0 {
                change = 0.0;
                break;
            }
            if fp < 0.0 {
                lo = lo.max(p);
            } else {
                hi = hi.min(p);
            }
            let mut next = p - fp / dfp;
            if !(next > lo && next < hi) {
                next = if hi.is_finite() {
                    0.5 * (lo + hi)
                } else {
                    2.0 * p.max(lo)
                };
            }
            change = 2.0 * (next - p).abs() / (next + p);
            p = next;
            if change < PRESSURE_TOLERANCE {
                break;
            }
        }
        let converged = change < PRESSURE_TOLERANCE && p.is_finite();
        if !converged {
            return Err(ExactError::NoConvergence {
                what: "star pressure (Newton iteration)",
                iterations: MAX_ITERATIONS,
                change,
            });
        }
        let (fl, _) = g.pressure_function(p, left, cl);
        let (fr, _) = g.pressure_function(p, right, cr);
        Ok(Star {
            p,
            u: 0.5 * (left.u + right.u) + 0.5 * (fr - fl),
            rho_left: g.star_density(p, left),
            rho_right: g.star_density(p, right),
        })
    }

    /// Toro's adaptive initial guess for `p*` (§9.5.1): PVRS if it lies between the two
    /// pressures and they differ by less than a factor 2, else the two-rarefaction guess if
    /// PVRS is below both, else the two-shock guess. Always positive.
    fn guess(&self, left: &Primitive, right: &Primitive, cl: f64, cr: f64) -> f64 {
        let g = &self.g;
        let du = right.u - left.u;
        let (pmin, pmax) = if left.p < right.p {
            (left.p, right.p)
        } else {
            (right.p, left.p)
        };
        let ppv = (0.5 * (left.p + right.p) - 0.125 * du * (left.rho + right.rho) * (cl + cr)).max(0.0);
        let guess = if pmax / pmin <= 2.0 && ppv >= pmin && ppv <= pmax {
            ppv
        } else if ppv < pmin {
            // Two-rarefaction approximation (exact when both waves are rarefactions).
            let num = cl + cr - g.half_gm1 * du;
            let den = cl / left.p.powf(g.z) + cr / right.p.powf(g.z);
            (num / den).powf(g.inv_z)
        } else {
            // Two-shock approximation evaluated at the PVRS pressure.
            let gk = |s: &Primitive| {
                let a = g.two_over_gp1 / s.rho;
                let b = g.gm1_over_gp1 * s.p;
                (a / (ppv + b)).sqrt()
            };
            let gl = gk(left);
            let gr = gk(right);
            (gl * left.p + gr * right.p - du) / (gl + gr)
        };
        if guess.is_finite() && guess > 0.0 {
            guess
        } else {
            // Cannot happen for valid non-vacuum input, but keep the iteration well posed.
            1e-6 * pmin
        }
    }

    /// The solution at the similarity coordinate `xi = (x − x0)/t`, given the star state
    /// returned by [`Self::star`] for the same `left` and `right`.
    ///
    /// The states must be valid (as checked by [`Self::star`]). For many points use
    /// [`Self::solve`] and [`RiemannSolution::sample`], which precompute the wave speeds.
    #[inline]
    pub fn sample(&self, left: Primitive, right: Primitive, star: &Star, xi: f64) -> Primitive {
        let cl = left.sound_speed(self.g.gamma);
        let cr = right.sound_speed(self.g.gamma);
        RiemannSolution::with_star(self.g, left, right, cl, cr, *star).sample(xi)
    }

    /// The full solution of the Riemann problem `left | right`, vacuum generation included:
    /// when the pressure positivity condition fails, the result is the two rarefactions into
    /// vacuum of Toro §4.6.3 (no star state).
    pub fn solve(&self, left: Primitive, right: Primitive) -> Result<RiemannSolution, ExactError> {
        let g = self.g;
        let cl = check_state(&g, &left, "left")?;
        let cr = check_state(&g, &right, "right")?;
        match self.star_with_sound_speeds(&left, &right, cl, cr) {
            Ok(star) => Ok(RiemannSolution::with_star(g, left, right, cl, cr, star)),
            Err(ExactError::Vacuum { .. }) => Ok(RiemannSolution::with_vacuum(g, left, right, cl, cr)),
            Err(e) => Err(e),
        }
    }

    /// The solution at positions `xs` at time `t` for a diaphragm at `x0` (left state for
    /// `x < x0`). At `t = 0` this is the initial data. A vacuum between the states is
    /// returned as such (see [`Self::solve`]).
    pub fn profile(
        &self,
        left: Primitive,
        right: Primitive,
        x0: f64,
        t: f64,
        xs: &[f64],
    ) -> Result<Vec<Primitive>, ExactError> {
        if !x0.is_finite() {
            return Err(ExactError::NonFinite {
                which: "diaphragm position x0",
                value: x0,
            });
        }
        if !(t.is_finite() && t >= 0.0) {
            return Err(ExactError::NonPositive {
                which: "time t (must be >= 0)",
                value: t,
            });
        }
        let sol = self.solve(left, right)?;
        Ok(xs
            .iter()
            .map(|&x| {
                if t > 0.0 {
                    sol.sample((x - x0) / t)
                } else if x < x0 {
                    left
                } else {
                    right
                }
            })
            .collect())
    }
}

/// A solved Riemann problem, ready to sample: the star state (if there is one) and the wave
/// speeds, precomputed.
#[derive(Clone, Copy, Debug)]
pub struct RiemannSolution {
    g: Gas,
    left: Primitive,
    right: Primitive,
    cl: f64,
    cr: f64,
    /// `None` when a vacuum opens between the states.
    star: Option<Star>,
    /// Left wave: head and tail speeds (equal, the shock speed, for a shock).
    left_head: f64,
    left_tail: f64,
    left_shock: bool,
    /// Right wave: head and tail speeds (equal for a shock).
    right_head: f64,
    right_tail: f64,
    right_shock: bool,
}

impl RiemannSolution {
    fn with_star(g: Gas, left: Primitive, right: Primitive, cl: f64, cr: f64, star: Star) -> Self {
        let (left_head, left_tail, left_shock) = if star.p > left.p {
            // Shock speed, Toro eq. 4.52.
            let s = left.u - cl * (g.zp * star.p / left.p + g.z).sqrt();
            (s, s, true)
        } else {
            let c_star = cl * (star.p / left.p).powf(g.z);
            (left.u - cl, star.u - c_star, false)
        };
        let (right_head, right_tail, right_shock) = if star.p > right.p {
            // Toro eq. 4.59.
            let s = right.u + cr * (g.zp * star.p / right.p + g.z).sqrt();
            (s, s, true)
        } else {
            let c_star = cr * (star.p / right.p).powf(g.z);
            (right.u + cr, star.u + c_star, false)
        };
        Self {
            g,
            left,
            right,
            cl,
            cr,
            star: Some(star),
            left_head,
            left_tail,
            left_shock,
            right_head,
            right_tail,
            right_shock,
        }
    }

    fn with_vacuum(g: Gas, left: Primitive, right: Primitive, cl: f64, cr: f64) -> Self {
        Self {
            g,
            left,
            right,
            cl,
            cr,
            star: None,
            left_head: left.u - cl,
            left_tail: left.u + g.two_over_gm1 * cl,
            left_shock: false,
            right_head: right.u + cr,
            right_tail: right.u - g.two_over_gm1 * cr,
            right_shock: false,
        }
    }

    /// The star state, or `None` when a vacuum opens between the states.
    #[inline]
    pub fn star(&self) -> Option<&Star> {
        self.star.as_ref()
    }

    /// Speeds of the left wave: `(head, tail)` of a rarefaction, or the shock speed twice.
    /// With a vacuum the tail is the left vacuum front.
    #[inline]
    pub fn left_wave(&self) -> (f64, f64) {
        (self.left_head, self.left_tail)
    }

    /// Speeds of the right wave: `(head, tail)` of a rarefaction, or the shock speed twice.
    /// With a vacuum the tail is the right vacuum front.
    #[inline]
    pub fn right_wave(&self) -> (f64, f64) {
        (self.right_head, self.right_tail)
    }

    /// State inside the left rarefaction fan (Toro eq. 4.56).
    #[inline]
    fn left_fan(&self, xi: f64) -> Primitive {
        let g = &self.g;
        let l = &self.left;
        let base = (g.two_over_gp1 + g.gm1_over_gp1 / self.cl * (l.u - xi)).max(0.0);
        Primitive {
            rho: l.rho * base.powf(g.two_over_gm1),
            u: g.two_over_gp1 * (self.cl + g.half_gm1 * l.u + xi),
            p: l.p * base.powf(g.inv_z),
        }
    }

    /// State inside the right rarefaction fan (Toro eq. 4.63).
    #[inline]
    fn right_fan(&self, xi: f64) -> Primitive {
        let g = &self.g;
        let r = &self.right;
        let base = (g.two_over_gp1 - g.gm1_over_gp1 / self.cr * (r.u - xi)).max(0.0);
        Primitive {
            rho: r.rho * base.powf(g.two_over_gm1),
            u: g.two_over_gp1 * (-self.cr + g.half_gm1 * r.u + xi),
            p: r.p * base.powf(g.inv_z),
        }
    }

    /// The solution at the similarity coordinate `xi = (x − x0)/t`.
    ///
    /// Inside a vacuum the result is `ρ = 0, p = 0, u = ξ` (the velocity is not defined
    /// there; `u = ξ` joins the velocities of the two vacuum fronts continuously).
    #[inline]
    pub fn sample(&self, xi: f64) -> Primitive {
        let Some(star) = self.star else {
            return if xi <= self.left_head {
                self.left
            } else if xi < self.left_tail {
                self.left_fan(xi)
            } else if xi <= self.right_tail {
                Primitive::new(0.0, xi, 0.0)
            } else if xi < self.right_head {
                self.right_fan(xi)
            } else {
                self.right
            };
        };
        if xi <= star.u {
            let inner = Primitive::new(star.rho_left, star.u, star.p);
            if self.left_shock {
                if xi <= self.left_head { self.left } else { inner }
            } else if xi <= self.left_head {
                self.left
            } else if xi >= self.left_tail {
                inner
            } else {
                self.left_fan(xi)
            }
        } else {
            let inner = Primitive::new(star.rho_right, star.u, star.p);
            if self.right_shock {
                if xi >= self.right_head { self.right } else { inner }
            } else if xi >= self.right_head {
                self.right
            } else if xi <= self.right_tail {
                inner
            } else {
                self.right_fan(xi)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(rho: f64, u: f64, p: f64) -> Primitive {
        Primitive::new(rho, u, p)
    }

    /// Toro's tests 1–5 (Table 4.1) with the published p*, u* (Toro 2009, Table 4.3).
    const TORO: [(Primitive, Primitive, f64, f64); 5] = [
        (
            Primitive::new(1.0, 0.0, 1.0),
            Primitive::new(0.125, 0.0, 0.1),
            0.30313,
            0.92745,
        ),
        (
            Primitive::new(1.0, -2.0, 0.4),
            Primitive::new(1.0, 2.0, 0.4),
            0.00189,
            0.0,
        ),
        (
            Primitive::new(1.0, 0.0, 1000.0),
            Primitive::new(1.0, 0.0, 0.01),
            460.894,
            19.5975,
        ),
        (
            Primitive::new(1.0, 0.0, 0.01),
            Primitive::new(1.0, 0.0, 100.0),
            46.0950,
            -6.19633,
        ),
        (
            Primitive::new(5.99924, 19.5975, 460.894),
            Primitive::new(5.99242, -6.19633, 46.0950),
            1691.64,
            8.68975,
        ),
    ];

    #[test]
    fn toro_star_values() {
        let s = ExactRiemann::new(1.4).unwrap();
        for (i, (l, r, p, u)) in TORO.iter().enumerate() {
            let star = s.star(*l, *r).unwrap();
            if i == 1 {
                // Test 2: p* = 0.00189 is printed with 3 significant digits, so only half a
                // unit of the last digit (5e-6 absolute) can be asked for; u* = 0 exactly by
                // symmetry, so only rounding error (1e-12) is allowed.
                assert!((star.p - p).abs() < 5e-6, "test 2 p* = {}", star.p);
                assert!(star.u.abs() < 1e-12, "test 2 u* = {}", star.u);
            } else {
                // 5–6 significant digits printed: relative 1e-4 is above the rounding
                // (≤ 1.7e-5 relative) and far below any modelling error.
                assert!(((star.p - p) / p).abs() < 1e-4, "test {} p* = {}", i + 1, star.p);
                assert!(((star.u - u) / u).abs() < 1e-4, "test {} u* = {}", i + 1, star.u);
            }
        }
    }

    #[test]
    fn sod_star_densities() {
        // Published ρ*L = 0.42632, ρ*R = 0.26557 (5 digits): relative 1e-4.
        let s = ExactRiemann::new(1.4).unwrap();
        let star = s.star(TORO[0].0, TORO[0].1).unwrap();
        assert!((star.rho_left / 0.42632 - 1.0).abs() < 1e-4, "{star:?}");
        assert!((star.rho_right / 0.26557 - 1.0).abs() < 1e-4, "{star:?}");
    }

    #[test]
    fn test3_and_test4_shocked_states_are_test5_inputs() {
        // Toro built test 5 from the shocked states of tests 3 and 4: the state behind the
        // right shock of test 3 is (5.99924, 19.5975, 460.894) and the one behind the left
        // shock of test 4 is (5.99242, -6.19633, 46.0950). 6 digits printed: relative 1e-4.
        let s = ExactRiemann::new(1.4).unwrap();
        let star3 = s.star(TORO[2].0, TORO[2].1).unwrap();
        assert!((star3.rho_right / 5.99924 - 1.0).abs() < 1e-4, "{star3:?}");
        let star4 = s.star(TORO[3].0, TORO[3].1).unwrap();
        assert!((star4.rho_left / 5.99242 - 1.0).abs() < 1e-4, "{star4:?}");
    }

    #[test]
    fn star_state_solves_the_pressure_equation() {
        // The root must satisfy f(p*) = 0 to rounding: relative 1e-12 of the velocity scale.
        let s = ExactRiemann::new(1.4).unwrap();
        for (l, r, _, _) in TORO {
            let star = s.star(l, r).unwrap();
            let (cl, cr) = (l.sound_speed(1.4), r.sound_speed(1.4));
            let (fl, _) = s.g.pressure_function(star.p, &l, cl);
            let (fr, _) = s.g.pressure_function(star.p, &r, cr);
            let scale = cl + cr + l.u.abs() + r.u.abs();
            assert!((fl + fr + r.u - l.u).abs() < 1e-12 * scale);
        }
    }

    #[test]
    fn random_problems_converge() {
        // 20 000 problems, densities and pressures log-uniform over 12 decades, velocities up
        // to ±30 (sound speeds span 1e-6…1e6), γ in (1.05, 3): every non-vacuum case must
        // converge and satisfy f(p*) = 0 to 1e-9 of the velocity scale (rounding in the
        // pressure function grows with the pressure ratio; 1e-9 still catches any wrong root).
        let mut seed = 0x2545_f491_4f6c_dd1d_u64;
        let mut uniform = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut vacua = 0;
        for _ in 0..20_000 {
            let gamma = 1.05 + 1.95 * uniform();
            let s = ExactRiemann::new(gamma).unwrap();
            let mut decades = || 10f64.powf(12.0 * uniform() - 6.0);
            let (rho_l, p_l, rho_r, p_r) = (decades(), decades(), decades(), decades());
            let l = state(rho_l, 60.0 * uniform() - 30.0, p_l);
            let r = state(rho_r, 60.0 * uniform() - 30.0, p_r);
            match s.star(l, r) {
                Ok(star) => {
                    let (cl, cr) = (l.sound_speed(gamma), r.sound_speed(gamma));
                    let (fl, _) = s.g.pressure_function(star.p, &l, cl);
                    let (fr, _) = s.g.pressure_function(star.p, &r, cr);
                    let scale = cl + cr + l.u.abs() + r.u.abs() + fl.abs() + fr.abs();
                    assert!(
                        (fl + fr + r.u - l.u).abs() <= 1e-9 * scale,
                        "gamma {gamma}: {l:?} {r:?} -> {star:?}"
                    );
                    assert!(star.p > 0.0 && star.rho_left > 0.0 && star.rho_right > 0.0);
                }
                Err(ExactError::Vacuum { .. }) => vacua += 1,
                Err(e) => panic!("gamma {gamma}: {l:?} {r:?}: {e}"),
            }
        }
        // Both branches were exercised.
        assert!(vacua > 100 && vacua < 19_000, "{vacua} vacua");
    }

    #[test]
    fn mirror_symmetry() {
        // Reflecting x -> -x swaps the states and flips velocities: p* is unchanged and u*
        // changes sign (to rounding, 1e-12 relative).
        let s = ExactRiemann::new(1.4).unwrap();
        for (l, r, _, _) in TORO {
            let a = s.star(l, r).unwrap();
            let b = s.star(state(r.rho, -r.u, r.p), state(l.rho, -l.u, l.p)).unwrap();
            assert!((a.p - b.p).abs() <= 1e-12 * a.p);
            assert!((a.u + b.u).abs() <= 1e-12 * (a.u.abs() + 1.0));
            assert!((a.rho_left - b.rho_right).abs() <= 1e-12 * a.rho_left);
        }
    }

    #[test]
    fn far_field_returns_inputs_and_contact_is_continuous() {
        let s = ExactRiemann::new(1.4).unwrap();
        for (l, r, _, _) in TORO {
            let star = s.star(l, r).unwrap();
            // All wave speeds of these tests are below 100 in magnitude: exact equality.
            assert_eq!(s.sample(l, r, &star, -1e3), l);
            assert_eq!(s.sample(l, r, &star, 1e3), r);
            // Across the contact u and p are continuous, ρ jumps from ρ*L to ρ*R.
            let a = s.sample(l, r, &star, star.u - 1e-9);
            let b = s.sample(l, r, &star, star.u + 1e-9);
            assert_eq!((a.u, a.p, a.rho), (star.u, star.p, star.rho_left));
            assert_eq!((b.u, b.p, b.rho), (star.u, star.p, star.rho_right));
        }
    }

    #[test]
    fn rarefaction_fan_is_continuous() {
        // Sod: left rarefaction from u_L − c_L to u* − c*L. At its edges the fan formula must
        // give the neighbouring states (relative 1e-12: rounding only).
        let s = ExactRiemann::new(1.4).unwrap();
        let sol = s.solve(TORO[0].0, TORO[0].1).unwrap();
        let (head, tail) = sol.left_wave();
        let star = *sol.star().unwrap();
        let at_head = sol.left_fan(head);
        let at_tail = sol.left_fan(tail);
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + b.abs());
        assert!(close(at_head.rho, 1.0) && close(at_head.u, 0.0) && close(at_head.p, 1.0));
        assert!(close(at_tail.rho, star.rho_left) && close(at_tail.u, star.u));
        assert!(close(at_tail.p, star.p));
    }

    /// Midpoint-rule integrals of mass, momentum and energy over [a, b] at time t.
    fn integrals(sol: &RiemannSolution, a: f64, b: f64, t: f64, n: usize) -> [f64; 3] {
        let h = (b - a) / n as f64;
        let gm1 = sol.g.gamma - 1.0;
        let mut sum = [0.0; 3];
        for i in 0..n {
            let x = a + (i as f64 + 0.5) * h;
            let w = sol.sample(x / t);
            sum[0] += w.rho * h;
            sum[1] += w.rho * w.u * h;
            sum[2] += (0.5 * w.rho * w.u * w.u + w.p / gm1) * h;
        }
        sum
    }

    #[test]
    fn sod_conserves_mass_momentum_energy() {
        // Sod on [-1, 1] at t = 0.2: all waves stay inside (|speeds| < 2), and u = 0 at both
        // ends, so mass and energy are conserved and momentum grows by (p_L − p_R) t.
        // Midpoint rule with h = 1e-5: each of the 3 discontinuities costs at most
        // h·|jump| ≤ 1e-5 · 2.5; the fan is smooth (O(h²)). Tolerance 1e-4 absolute.
        let s = ExactRiemann::new(1.4).unwrap();
        let (l, r) = (TORO[0].0, TORO[0].1);
        let sol = s.solve(l, r).unwrap();
        let t = 0.2;
        let [m, q, e] = integrals(&sol, -1.0, 1.0, t, 200_000);
        assert!((m - (l.rho + r.rho)).abs() < 1e-4, "mass {m}");
        assert!((q - (l.p - r.p) * t).abs() < 1e-4, "momentum {q}");
        assert!((e - (l.p + r.p) / 0.4).abs() < 1e-4, "energy {e}");
    }

    #[test]
    fn strong_shock_test3_conserves_mass() {
        // Test 3 on [-1, 1] at t = 0.012 (fastest wave ≈ 23.5, so |x| < 0.3 is disturbed).
        // Same quadrature argument; jumps in ρ are ≤ 6, so tolerance 1e-4 absolute.
        let s = ExactRiemann::new(1.4).unwrap();
        let (l, r) = (TORO[2].0, TORO[2].1);
        let sol = s.solve(l, r).unwrap();
        let [m, _, e] = integrals(&sol, -1.0, 1.0, 0.012, 200_000);
        assert!((m - 2.0).abs() < 1e-4, "mass {m}");
        // Energy is 1000/0.4 + 0.01/0.4 ≈ 2500: relative 1e-6.
        let e0 = (l.p + r.p) / 0.4;
        assert!((e / e0 - 1.0).abs() < 1e-6, "energy {e}");
    }

    #[test]
    fn vacuum_is_detected_and_solved() {
        // u_R − u_L = 10 > 2 (c_L + c_R)/(γ−1) ≈ 7.48: a vacuum opens.
        let s = ExactRiemann::new(1.4).unwrap();
        let (l, r) = (state(1.0, -5.0, 0.4), state(1.0, 5.0, 0.4));
        match s.star(l, r) {
            Err(ExactError::Vacuum { du, critical }) => {
                assert_eq!(du, 10.0);
                assert!((critical - 10.0 * (0.56f64).sqrt()).abs() < 1e-12);
            }
            other => panic!("expected a vacuum error, got {other:?}"),
        }
        let sol = s.solve(l, r).unwrap();
        assert!(sol.star().is_none());
        let mid = sol.sample(0.0);
        assert_eq!((mid.rho, mid.p, mid.u), (0.0, 0.0, 0.0));
        // Mass balance on [-2, 2] at t = 0.1 (heads at ∓5.75 t, so |x| < 0.58 is disturbed):
        // the initial 4 minus the outflow ρ|u| t = 0.5 through each end, i.e. 3.
        // Tolerance as in the Sod test.
        let [m, _, _] = integrals(&sol, -2.0, 2.0, 0.1, 200_000);
        assert!((m - 3.0).abs() < 1e-4, "mass {m}");
    }

    #[test]
    fn near_vacuum_limit_is_continuous() {
        // Just below the critical separation the star pressure is tiny but positive, and the
        // solution at ξ = 0 has a density that goes to zero continuously.
        let s = ExactRiemann::new(1.4).unwrap();
        let c = (0.56f64).sqrt();
        let half = 2.0 * c / 0.4 * (1.0 - 1e-6);
        let star = s.star(state(1.0, -half, 0.4), state(1.0, half, 0.4)).unwrap();
        assert!(star.p > 0.0 && star.p < 1e-30, "{star:?}");
        assert!(star.rho_left < 1e-20);
    }

    #[test]
    fn invalid_input_is_rejected() {
        assert!(matches!(ExactRiemann::new(1.0), Err(ExactError::InvalidGamma { .. })));
        assert!(ExactRiemann::new(f64::NAN).is_err());
        let s = ExactRiemann::new(1.4).unwrap();
        let good = state(1.0, 0.0, 1.0);
        assert!(matches!(
            s.star(state(0.0, 0.0, 1.0), good),
            Err(ExactError::NonPositiveDensity { which: "left", .. })
        ));
        assert!(matches!(
            s.star(good, state(1.0, 0.0, -1.0)),
            Err(ExactError::NonPositivePressure { which: "right", .. })
        ));
        assert!(s.star(good, state(1.0, f64::NAN, 1.0)).is_err());
        assert!(s.profile(good, good, 0.0, -1.0, &[0.0]).is_err());
    }

    #[test]
    fn profile_matches_sample_and_initial_data() {
        let s = ExactRiemann::new(1.4).unwrap();
        let (l, r) = (TORO[0].0, TORO[0].1);
        let star = s.star(l, r).unwrap();
        let xs = [0.1, 0.4, 0.5, 0.6, 0.9];
        let prof = s.profile(l, r, 0.5, 0.2, &xs).unwrap();
        for (x, w) in xs.iter().zip(&prof) {
            assert_eq!(*w, s.sample(l, r, &star, (x - 0.5) / 0.2));
        }
        let init = s.profile(l, r, 0.5, 0.0, &xs).unwrap();
        assert_eq!(init[1], l);
        assert_eq!(init[2], r);
    }
}
