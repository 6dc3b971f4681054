//! The paper's continuous-time closed loop, eqs. (20), (22) and (24).
//!
//! # Design
//! With `V = -(Kp + Kv s + Ka s^2 + Kj s^3) x1 - (Kpb + Kvb s + Kab s^2) x0` on the plant
//! `(L s + R)(M s^2 + C0 s + K) x1 = (L s + R)(C0 s + K) x0 + KE v`:
//!
//! `x1/x0 = [(C0 L - KE Kab) s^2 + (C0 R + L K - KE Kvb) s + K R - KE Kpb]
//!        / [(L M + KE Kj) s^3 + (M R + C0 L + KE Ka) s^2 + (C0 R + L K + KE Kv) s + K R + KE Kp]`
//!
//! Eqs. (20) and (22) are the special cases with only mass or only base gains. Two
//! independent evaluations are provided: [`ContinuousLoop::response`] from the polynomials and
//! [`ContinuousLoop::response_state_space`] by solving the plant's state-space model (the
//! matrices the simulation is built from) with the feedback law at `s = j w`.
//!
//! Stability ([`ContinuousLoop::verdict`]) is decided by Routh-Hurwitz on the whole
//! denominator ([`routh_hurwitz`]): every coefficient is kept, however small the leading one
//! is next to the others (a large `Kp` makes `L M` 1e-14 of `K R + KE Kp`, and dropping it
//! would drop a right-half-plane pair). It is cross-checked against two root computations:
//! the eigenvalues of the polynomial's companion matrix ([`poly_roots`], the poles reported)
//! and the eigenvalues of the closed-loop state matrix built from the plant's own matrices and
//! the feedback law ([`ContinuousLoop::closed_loop_matrix`]), which never forms the
//! polynomial. Each eigenvalue set is allowed an uncertainty band around the imaginary axis
//! ([`MARGINAL_REL`] of its scale); if the Routh-Hurwitz count of right-half-plane roots is
//! not consistent with both sets, the analysis is an error, not a verdict.

use core::f64::consts::PI;

use nalgebra::{Matrix3, RowVector3, SMatrix, Vector3};

use super::{abs, eigenvalues, AnalysisError, Stability};
use crate::controller::gains::Gains;
use crate::params::PlantParams;
use crate::plant::linear::LinearModel;
use crate::Complex;

/// Half-width of the band around the imaginary axis inside which a computed eigenvalue's sign
/// is not trusted, relative to the matrix's scale (its largest entry after balancing, or its
/// largest eigenvalue, whichever is larger). A backward-stable eigen-solver is accurate to
/// about `eps |A|` for a well-conditioned eigenvalue and `sqrt(eps) |A|` (1.5e-8) for a
/// nearly double one; 1e-7 covers both. Routh-Hurwitz, computed on the coefficients, decides
/// inside the band.
pub const MARGINAL_REL: f64 = 1e-7;

/// Most coefficients [`routh_hurwitz`] takes (degree 15; the loop's polynomials are cubic).
pub const MAX_RH_COEFFS: usize = 16;

/// Up to three closed-loop poles, rad/s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Poles {
    roots: [Complex<f64>; 3],
    len: usize,
}

impl Poles {
    /// The poles, sorted by decreasing real part.
    pub fn as_slice(&self) -> &[Complex<f64>] {
        &self.roots[..self.len]
    }
}

/// The stability verdict of the continuous loop with the evidence behind it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Verdict {
    /// No root in the closed right half-plane (Routh-Hurwitz, cross-checked).
    pub stable: bool,
    /// Right-half-plane roots by Routh-Hurwitz (`None`: a root on the imaginary axis or a
    /// root pair symmetric about the origin, i.e. marginal; never stable).
    pub rhp_roots: Option<usize>,
    /// The poles (companion-matrix eigenvalues of the full denominator, polished).
    pub poles: Poles,
    /// The largest real part of the poles, rad/s.
    pub margin: f64,
}

/// The continuous closed loop of a plant and a gain set.
#[derive(Clone, Copy, Debug)]
pub struct ContinuousLoop {
    gains: Gains,
    model: LinearModel,
    /// Numerator coefficients, ascending powers of s.
    num: [f64; 3],
    /// Denominator coefficients, ascending powers of s.
    den: [f64; 4],
}

impl ContinuousLoop {
    /// Build from plant parameters and gains, both validated (gains within their range on
    /// the plant, [`Gains::check_range`]).
    ///
    /// The passive isolator (no gains) passes the base motion at 0 Hz exactly (`T(0) = KR/KR`)
    /// and amplifies it near its natural frequency; the tuned mass feedback is stable:
    /// ```
    /// use havis_core::analysis::continuous::ContinuousLoop;
    /// use havis_core::controller::gains::Gains;
    /// use havis_core::params::PlantParams;
    ///
    /// let p = PlantParams::REFERENCE;
    /// let passive = ContinuousLoop::new(&p, &Gains::ZERO)?;
    /// assert_eq!(passive.transmissibility(0.0), 1.0);
    /// assert!(passive.transmissibility(p.natural_frequency_hz()) > 3.0);
    ///
    /// let fed_back = ContinuousLoop::new(&p, &Gains { kv: 1000.0, ka: 10.0, ..Gains::ZERO })?;
    /// assert!(fed_back.stability()?.stable);
    /// assert!(fed_back.transmissibility(10.0) < passive.transmissibility(10.0));
    /// # Ok::<(), havis_core::analysis::AnalysisError>(())
    /// ```
    pub fn new(p: &PlantParams, g: &Gains) -> Result<Self, AnalysisError> {
        let model = LinearModel::new(p)?;
        g.check_range(p)?;
        let (m, c0, k) = (p.mass_kg, p.damping_n_s_per_m, p.stiffness_n_per_m());
        let (ke, r, l) = (p.force_constant_n_per_a, p.resistance_ohm, p.inductance_h);
        let num = [k * r - ke * g.kpb, c0 * r + l * k - ke * g.kvb, c0 * l - ke * g.kab];
        let den = [k * r + ke * g.kp, c0 * r + l * k + ke * g.kv, m * r + c0 * l + ke * g.ka, l * m + ke * g.kj];
        if num.iter().chain(den.iter()).any(|c| !c.is_finite()) {
            return Err(AnalysisError::NonFinite { what: "transfer function of eq. (24)" });
        }
        Ok(Self { gains: *g, model, num, den })
    }

    /// Numerator of eq. (24), ascending powers of s.
    pub fn numerator(&self) -> [f64; 3] {
        self.num
    }

    /// Denominator of eq. (24), ascending powers of s.
    pub fn denominator(&self) -> [f64; 4] {
        self.den
    }

    /// `x1/x0 (j 2 pi f)` from the polynomials of eq. (24).
    pub fn response(&self, f_hz: f64) -> Complex<f64> {
        let s = Complex::new(0.0, 2.0 * PI * f_hz);
        polyval(&self.num, s) / polyval(&self.den, s)
    }

    /// `x1/x0 (j 2 pi f)` by solving `(sI - A) X = B_base [1, s] + b_v V` with
    /// `V = -Km(s) x1 - Kb(s) x0` at `s = j 2 pi f`, without the polynomials.
    pub fn response_state_space(&self, f_hz: f64) -> Complex<f64> {
        let s = Complex::new(0.0, 2.0 * PI * f_hz);
        let g = &self.gains;
        let km = polyval(&[g.kp, g.kv, g.ka, g.kj], s);
        let kb = polyval(&[g.kpb, g.kvb, g.kab], s);
        let m: Matrix3<Complex<f64>> = Matrix3::identity() * s - self.model.a.map(|x| Complex::new(x, 0.0));
        let lu = m.lu();
        let u_base =
            self.model.b_base.map(|x| Complex::new(x, 0.0)) * nalgebra::Vector2::new(Complex::new(1.0, 0.0), s);
        let bv: Vector3<Complex<f64>> = self.model.b_v.map(|x| Complex::new(x, 0.0));
        let (Some(xb), Some(xv)) = (lu.solve(&u_base), lu.solve(&bv)) else {
            return Complex::new(f64::NAN, f64::NAN);
        };
        // x1 = xb[0] + xv[0] V ; V = -km x1 - kb  =>  V = -(km xb[0] + kb) / (1 + km xv[0])
        let v = -(km * xb[0] + kb) / (Complex::new(1.0, 0.0) + km * xv[0]);
        xb[0] + xv[0] * v
    }

    /// `|x1/x0|` at `f_hz`.
    pub fn transmissibility(&self, f_hz: f64) -> f64 {
        abs(self.response(f_hz))
    }

    /// The closed-loop state matrix over `[x1, x1', i_a]`, from the plant's matrices and the
    /// mass feedback law alone (the base gains only drive the loop, they do not move its
    /// poles). With `x1'' = a1 x` (`a1` the acceleration row of `A`) and
    /// `x1''' = a1 (A x + b_v V)`, the law `V = -(Kp x1 + Kv x1' + Ka x1'' + Kj x1''')` is
    /// `V = F x` with `F = -([Kp, Kv, 0] + Ka a1 + Kj a1 A) / (1 + Kj a1 b_v)`, and
    /// `A_cl = A + b_v F`. A jerk gain with `1 + Kj a1 b_v = 0` (`Kj = -L M / KE` exactly)
    /// leaves the law implicit: [`AnalysisError::Degenerate`].
    pub fn closed_loop_matrix(&self) -> Result<Matrix3<f64>, AnalysisError> {
        let (a, bv, g) = (&self.model.a, &self.model.b_v, &self.gains);
        let a1: RowVector3<f64> = a.row(1).into_owned();
        let d = 1.0 + g.kj * (a1 * bv)[0];
        if d == 0.0 {
            return Err(AnalysisError::Degenerate {
                what: "Kj = -L M / KE cancels the leading coefficient L M + KE Kj: a closed-loop pole at infinity",
            });
        }
        let f: RowVector3<f64> = -(RowVector3::new(g.kp, g.kv, 0.0) + a1 * g.ka + (a1 * a) * g.kj) / d;
        let acl = a + bv * f;
        if acl.iter().any(|x| !x.is_finite()) {
            return Err(AnalysisError::NonFinite { what: "closed-loop state matrix" });
        }
        Ok(acl)
    }

    /// Eigenvalues of [`Self::closed_loop_matrix`], rad/s.
    pub fn state_space_poles(&self) -> Result<[Complex<f64>; 3], AnalysisError> {
        eigenvalues(&self.closed_loop_matrix()?)
    }

    /// Roots of the denominator: all three, from the companion matrix with the leading
    /// coefficient kept ([`poly_roots`]).
    pub fn poles(&self) -> Result<Poles, AnalysisError> {
        poly_roots(&self.den)
    }

    /// The stability verdict: Routh-Hurwitz on the full denominator, cross-checked against
    /// the companion-matrix roots and the state-space eigenvalues (see the module doc).
    pub fn verdict(&self) -> Result<Verdict, AnalysisError> {
        // The state matrix first: it refuses the degenerate Kj = -L M / KE by name.
        let acl = self.closed_loop_matrix()?;
        let rh = routh_hurwitz(&self.den)?;
        let poles = self.poles()?;
        let ss = eigenvalues(&acl)?;
        let comp_scale = companion_scale(&self.den);
        let ss_scale = acl.iter().map(|x| libm::fabs(*x)).fold(0.0, f64::max);
        let (c_def, c_unc) = rhp_counts(poles.as_slice(), comp_scale);
        let (s_def, s_unc) = rhp_counts(&ss, ss_scale);
        let consistent = |def: usize, unc: usize| match rh.rhp_roots {
            Some(n) => def <= n && n <= def + unc,
            None => def + unc >= 1,
        };
        if !(consistent(c_def, c_unc) && consistent(s_def, s_unc)) {
            return Err(AnalysisError::Disagreement {
                routh_hurwitz: rh.rhp_roots.unwrap_or(usize::MAX),
                state_space: s_def,
                companion: c_def,
            });
        }
        let margin = poles.as_slice().iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max);
        Ok(Verdict { stable: rh.stable(), rhp_roots: rh.rhp_roots, poles, margin })
    }

    /// [`Self::verdict`] as a [`Stability`]: stable when Routh-Hurwitz finds no root in the
    /// closed right half-plane; `margin` is the largest real part of the poles.
    pub fn stability(&self) -> Result<Stability, AnalysisError> {
        self.verdict().map(|v| Stability { stable: v.stable, margin: v.margin })
    }
}

/// `(clearly right-half-plane, within the marginal band)` counts of `roots` of a matrix of
/// scale `scale` (see [`MARGINAL_REL`]).
fn rhp_counts(roots: &[Complex<f64>], scale: f64) -> (usize, usize) {
    let big = roots.iter().map(|z| abs(*z)).fold(scale, f64::max);
    let tol = MARGINAL_REL * big;
    let def = roots.iter().filter(|z| z.re > tol).count();
    let unc = roots.iter().filter(|z| libm::fabs(z.re) <= tol).count();
    (def, unc)
}

/// Largest entry of the (monic) companion matrix of `c`.
fn companion_scale(c: &[f64; 4]) -> f64 {
    let lead = c.iter().rposition(|&x| x != 0.0).map_or(1.0, |i| c[i]);
    c.iter().map(|x| libm::fabs(x / lead)).fold(1.0, f64::max)
}

/// `sum c_i s^i`.
pub fn polyval(c: &[f64], s: Complex<f64>) -> Complex<f64> {
    let mut acc = Complex::new(0.0, 0.0);
    for &ci in c.iter().rev() {
        acc = acc * s + ci;
    }
    acc
}

/// What [`routh_hurwitz`] found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RouthHurwitz {
    /// Degree of the polynomial (exactly zero leading coefficients removed).
    pub degree: usize,
    /// Roots with a positive real part: the sign changes of the first column of the Routh
    /// array. `None` when a whole row of the array vanishes (roots symmetric about the
    /// origin, such as a pair on the imaginary axis), when a root is at `s = 0`, or when the
    /// epsilon method's two signs disagree: marginal or undecided, never stable.
    pub rhp_roots: Option<usize>,
}

impl RouthHurwitz {
    /// All roots strictly in the left half-plane.
    pub fn stable(&self) -> bool {
        self.rhp_roots == Some(0)
    }
}

/// Routh-Hurwitz on `c0 + c1 s + ... + cn s^n` (ascending, at most [`MAX_RH_COEFFS`]
/// coefficients), every coefficient kept: only an exactly zero leading coefficient lowers the
/// degree. To keep the array's products in range the polynomial is first scaled: rewritten
/// in `t = s / sigma` with `sigma = |c0 / cn|^(1/n)` (the geometric mean of the root
/// magnitudes) when `c0 != 0` and that stays finite, then divided by its largest coefficient.
/// Neither changes the signs of the roots' real parts. Non-finite coefficients are an error.
pub fn routh_hurwitz(c: &[f64]) -> Result<RouthHurwitz, AnalysisError> {
    if c.iter().any(|x| !x.is_finite()) {
        return Err(AnalysisError::NonFinite { what: "characteristic polynomial" });
    }
    if c.len() > MAX_RH_COEFFS {
        return Err(AnalysisError::Degenerate { what: "Routh-Hurwitz takes polynomials of degree 15 at most" });
    }
    let Some(n) = c.iter().rposition(|&x| x != 0.0) else {
        return Err(AnalysisError::Degenerate { what: "the characteristic polynomial is identically zero" });
    };
    if n == 0 {
        return Ok(RouthHurwitz { degree: 0, rhp_roots: Some(0) });
    }
    let mut a = [0.0f64; MAX_RH_COEFFS];
    a[..=n].copy_from_slice(&c[..=n]);
    if a[0] != 0.0 {
        let sigma = libm::pow(libm::fabs(a[0] / a[n]), 1.0 / n as f64);
        let mut scaled = a;
        let mut p = 1.0;
        for x in scaled[..=n].iter_mut() {
            *x *= p;
            p *= sigma;
        }
        // Only if no coefficient over- or underflowed (a zero would fake a marginal root).
        let ok = sigma.is_finite() && sigma > 0.0;
        if ok && scaled[..=n].iter().zip(&a[..=n]).all(|(s, o)| s.is_finite() && ((*s == 0.0) == (*o == 0.0))) {
            a = scaled;
        }
    }
    let big = a[..=n].iter().fold(0.0f64, |m, x| m.max(libm::fabs(*x)));
    for x in a[..=n].iter_mut() {
        *x /= big;
    }
    // A zero that opens a row of the array is replaced by a tiny value of either sign (the
    // epsilon method); the count is trusted only if both signs give the same one.
    match (routh_count(&a, n, 1.0), routh_count(&a, n, -1.0)) {
        (Some(p), Some(m)) if p == m => Ok(RouthHurwitz { degree: n, rhp_roots: Some(p) }),
        _ => Ok(RouthHurwitz { degree: n, rhp_roots: None }),
    }
}

/// Sign changes of the first column of the Routh array of `a[0..=n]` (ascending, scaled to
/// at most 1), or `None` if a whole row vanishes (roots symmetric about the origin, which
/// includes roots on the imaginary axis). A zero opening an otherwise non-zero row is
/// replaced by `eps_sign * 1e-12` times the row's largest entry: small enough to stand for
/// the limit of the epsilon method (the signs below it settle once epsilon is far below the
/// other entries, which the scaling keeps near 1), large enough that the `1 / epsilon` it
/// brings into the following rows stays far from overflow over 15 rows.
fn routh_count(a: &[f64; MAX_RH_COEFFS], n: usize, eps_sign: f64) -> Option<usize> {
    // Rows, highest power first: r0 = [a_n, a_{n-2}, ...], r1 = [a_{n-1}, a_{n-3}, ...];
    // r_{k+1}[j] = r_{k-1}[j+1] - r_{k-1}[0] r_k[j+1] / r_k[0]. The signs of r0[0], r1[0],
    // ..., r_n[0] change once per root in the right half-plane.
    const W: usize = MAX_RH_COEFFS / 2 + 1;
    let mut prev = [0.0f64; W];
    let mut cur = [0.0f64; W];
    for j in 0..W {
        if n >= 2 * j {
            prev[j] = a[n - 2 * j];
        }
        if n > 2 * j {
            cur[j] = a[n - 2 * j - 1];
        }
    }
    let mut changes = 0;
    let mut positive = prev[0] > 0.0;
    for _ in 0..n {
        if cur.iter().any(|x| !x.is_finite()) {
            return None;
        }
        if cur[0] == 0.0 {
            let row = cur.iter().fold(0.0f64, |m, x| m.max(libm::fabs(*x)));
            if row == 0.0 {
                return None;
            }
            cur[0] = eps_sign * 1e-12 * row;
        }
        if (cur[0] > 0.0) != positive {
            changes += 1;
        }
        positive = cur[0] > 0.0;
        let mut next = [0.0f64; W];
        for j in 0..W - 1 {
            next[j] = prev[j + 1] - prev[0] * cur[j + 1] / cur[0];
        }
        prev = cur;
        cur = next;
    }
    Some(changes)
}

/// Roots of `c0 + c1 s + c2 s^2 + c3 s^3`: eigenvalues of the companion matrix (balanced,
/// iteration-capped, [`eigenvalues`]) with every coefficient kept, however small the leading
/// one is next to the others; only an exactly zero leading coefficient lowers the degree.
/// Then two Newton steps on the polynomial. Sorted by decreasing real part.
pub fn poly_roots(c: &[f64; 4]) -> Result<Poles, AnalysisError> {
    if c.iter().any(|x| !x.is_finite()) {
        return Err(AnalysisError::NonFinite { what: "characteristic polynomial" });
    }
    let deg = c.iter().rposition(|&x| x != 0.0).unwrap_or(0);
    let mut roots = [Complex::new(0.0, 0.0); 3];
    let lead = c[deg];
    match deg {
        3 => roots = eigenvalues(&companion::<3>(&[c[0] / lead, c[1] / lead, c[2] / lead]))?,
        2 => roots[..2].copy_from_slice(&eigenvalues(&companion::<2>(&[c[0] / lead, c[1] / lead]))?),
        1 => roots[0] = Complex::new(-c[0] / c[1], 0.0),
        _ => {}
    }
    for z in roots[..deg].iter_mut() {
        *z = polish(c, *z);
    }
    if roots.iter().any(|z| !(z.re.is_finite() && z.im.is_finite())) {
        return Err(AnalysisError::NonFinite { what: "poles" });
    }
    let mut p = Poles { roots, len: deg };
    // Sort by decreasing real part, then by imaginary part, for stable reporting.
    let s = &mut p.roots[..deg];
    for i in 1..s.len() {
        let mut j = i;
        while j > 0 && (s[j].re > s[j - 1].re || (s[j].re == s[j - 1].re && s[j].im > s[j - 1].im)) {
            s.swap(j, j - 1);
            j -= 1;
        }
    }
    Ok(p)
}

/// Roots of the cubic under the name it had before [`poly_roots`]; the same function.
pub fn roots_up_to_cubic(c: &[f64; 4]) -> Result<Poles, AnalysisError> {
    poly_roots(c)
}

/// The companion matrix of the monic `a0 + a1 s + ... + s^N` (`a` = `[a0 .. a_{N-1}]`).
fn companion<const N: usize>(a: &[f64; N]) -> SMatrix<f64, N, N> {
    let mut m = SMatrix::<f64, N, N>::zeros();
    for i in 1..N {
        m[(i, i - 1)] = 1.0;
    }
    for i in 0..N {
        m[(i, N - 1)] = -a[i];
    }
    m
}

/// Two Newton steps on the polynomial to remove the eigen-solver's rounding (a step that
/// would leave the finite numbers is not taken).
fn polish(c: &[f64; 4], mut z: Complex<f64>) -> Complex<f64> {
    for _ in 0..2 {
        let p = polyval(c, z);
        let dp = polyval(&[c[1], 2.0 * c[2], 3.0 * c[3]], z);
        if abs(dp) > 0.0 {
            let nz = z - p / dp;
            if nz.re.is_finite() && nz.im.is_finite() {
                z = nz;
            }
        }
    }
    z
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::peak_on_grid;

    fn reference(g: Gains) -> ContinuousLoop {
        ContinuousLoop::new(&PlantParams::REFERENCE, &g).unwrap()
    }

    fn peak(l: &ContinuousLoop) -> (f64, f64) {
        peak_on_grid(0.1, 100.0, 0.001, |f| l.transmissibility(f))
    }

    #[test]
    fn polynomial_and_state_space_agree() {
        let sets = [
            Gains::ZERO,
            Gains::PAPER_FIG5,
            Gains { kj: 0.0, ..Gains::PAPER_FIG5 },
            Gains { kp: 200.0, kv: 20.0, ka: 5.0, kj: 1.0, kpb: 1000.0, kvb: 30.0, kab: -3.0 },
        ];
        for g in sets {
            let l = reference(g);
            for i in 0..200 {
                let f = 0.1 * libm::pow(1000.0, i as f64 / 199.0); // 0.1 .. 100 Hz
                let a = l.response(f);
                let b = l.response_state_space(f);
                let rel = abs(a - b) / abs(a);
                assert!(rel < 1e-9, "{g:?} at {f} Hz: {a} vs {b} (rel {rel:e})");
            }
        }
    }

    #[test]
    fn uncontrolled_peak() {
        let l = reference(Gains::ZERO);
        let (f, t) = peak(&l);
        assert!((t - 4.06).abs() < 0.02, "peak {t}");
        assert!((f - 5.51).abs() < 0.05, "at {f} Hz");
        assert!(l.stability().unwrap().stable);
        // Far below resonance the mass follows the base; far above it is isolated.
        assert!((l.transmissibility(0.1) - 1.0).abs() < 0.01);
        assert!(l.transmissibility(50.0) < 0.1);
    }

    #[test]
    fn figure_5_set_is_unstable_with_the_known_pair() {
        let l = reference(Gains::PAPER_FIG5);
        let st = l.stability().unwrap();
        assert!(!st.stable);
        let p = l.poles().unwrap();
        let rhp: heapless_like::Vec3 = p.as_slice().iter().filter(|z| z.re > 0.0).copied().collect();
        assert_eq!(rhp.len(), 2, "{:?}", p.as_slice());
        for z in rhp.iter() {
            assert!((z.re - 2.2).abs() < 0.1, "{z}");
            assert!((libm::fabs(z.im) - 6.2).abs() < 0.1, "{z}");
        }
        // Without jerk: stable, peak |T| about 0.55 near 37 Hz.
        let l0 = reference(Gains { kj: 0.0, ..Gains::PAPER_FIG5 });
        assert!(l0.stability().unwrap().stable);
        let (f, t) = peak(&l0);
        assert!((t - 0.55).abs() < 0.02, "peak {t}");
        assert!((f - 37.0).abs() < 3.0, "at {f} Hz");
    }

    #[test]
    fn any_mass_jerk_gain_of_one_or_more_is_unstable() {
        for kj in [1.0, 2.0, 5.0, 50.0, 500.0] {
            assert!(!reference(Gains { kj, ..Gains::ZERO }).stability().unwrap().stable, "Kj = {kj}");
        }
    }

    #[test]
    fn verdict_agrees_with_routh_hurwitz() {
        // Independent check: a cubic a3 s^3 + a2 s^2 + a1 s + a0 with a3 > 0 is stable iff all
        // coefficients are positive and a2 a1 > a3 a0. On the reference plant the jerk gain
        // alone crosses the boundary near Kj = 0.06.
        let mut crossings = 0;
        let mut last = true;
        for i in 0..400 {
            let kj = -0.1 + i as f64 * 0.001;
            for kv in [0.0, 100.0, 1000.0] {
                let l = reference(Gains { kj, kv, ..Gains::ZERO });
                let [a0, a1, a2, a3] = l.denominator();
                let routh = a3 > 0.0 && a2 > 0.0 && a1 > 0.0 && a0 > 0.0 && a2 * a1 > a3 * a0;
                assert_eq!(l.stability().unwrap().stable, routh, "Kj = {kj}, Kv = {kv}");
                if kv == 0.0 {
                    if routh != last {
                        crossings += 1;
                    }
                    last = routh;
                }
            }
        }
        // Unstable below -LM/KE (leading coefficient negative), stable, then unstable again.
        assert_eq!(crossings, 3);
    }

    #[test]
    fn figure_3_trends_mass_feedback() {
        // (a) Ka lowers the resonance frequency.
        let f: [f64; 4] = [0.0, 5.0, 10.0, 20.0].map(|ka| peak(&reference(Gains { ka, ..Gains::ZERO })).0);
        assert!(f.windows(2).all(|w| w[1] < w[0]), "{f:?}");
        // (b) Kv lowers the resonance peak until |T| < 1 everywhere at Kv = 500.
        let t: [f64; 4] = [0.0, 20.0, 100.0, 500.0].map(|kv| peak(&reference(Gains { kv, ..Gains::ZERO })).1);
        assert!(t.windows(2).all(|w| w[1] < w[0]), "{t:?}");
        assert!(t[3] < 1.0 + 1e-9, "{t:?}");
        // (c) Kp changes little: peak within 5 % and frequency within 2 % up to Kp = 200.
        let (f0, t0) = peak(&reference(Gains::ZERO));
        let (f2, t2) = peak(&reference(Gains { kp: 200.0, ..Gains::ZERO }));
        assert!((t2 / t0 - 1.0).abs() < 0.05 && (f2 / f0 - 1.0).abs() < 0.02, "{t0} {t2} {f0} {f2}");
    }

    #[test]
    fn figure_4_trends_base_feedback() {
        // (a) Kab < 0 lowers the peak, Kab > 0 raises it.
        let t = |kab: f64| peak(&reference(Gains { kab, ..Gains::ZERO })).1;
        assert!(t(-10.0) < t(-3.0) && t(-3.0) < t(0.0) && t(0.0) < t(10.0));
        // (c) Kpb -> K R / KE drives |T| at low frequency towards 0.
        let lo = |kpb: f64| reference(Gains { kpb, ..Gains::ZERO }).transmissibility(0.1);
        let v = [0.0, 1000.0, 5000.0, 10_285.0].map(lo);
        assert!(v.windows(2).all(|w| w[1] < w[0]), "{v:?}");
        assert!(v[3] < 0.01, "{v:?}");
        // (d) base jerk: |T| grows with frequency and with Kjb, far above 1. With the coil
        // inductance in the model it levels off at KE Kjb / (L M) (60 per unit Kjb here)
        // instead of growing without bound as in the paper's inductance-free reading.
        let p = PlantParams::REFERENCE;
        let l = reference(Gains::ZERO);
        let with_kjb = |kjb: f64, f: f64| {
            let s = Complex::new(0.0, 2.0 * PI * f);
            // eq. (22): the numerator gains -KE Kjb s^3.
            let n = polyval(&l.numerator(), s) - s * s * s * (p.force_constant_n_per_a * kjb);
            abs(n / polyval(&l.denominator(), s))
        };
        for kjb in [0.1, 0.5, 1.0] {
            let t: [f64; 5] = [20.0, 50.0, 100.0, 300.0, 1000.0].map(|f| with_kjb(kjb, f));
            assert!(t.windows(2).all(|w| w[1] > w[0]), "Kjb = {kjb}: {t:?}");
            let plateau = p.force_constant_n_per_a * kjb / (p.inductance_h * p.mass_kg);
            assert!((t[4] / plateau - 1.0).abs() < 0.05 && t[4] > 5.0, "Kjb = {kjb}: {t:?} vs {plateau}");
        }
        assert!(with_kjb(1.0, 100.0) > with_kjb(0.5, 100.0));
    }

    /// Expand `prod (s - r)` (real roots and conjugate pairs `a +/- b j` given as `(a, b)`),
    /// ascending coefficients.
    fn expand(real: &[f64], pairs: &[(f64, f64)]) -> std::vec::Vec<f64> {
        let mut c = std::vec![1.0];
        let mul = |c: &std::vec::Vec<f64>, f: &[f64]| {
            let mut out = std::vec![0.0; c.len() + f.len() - 1];
            for (i, a) in c.iter().enumerate() {
                for (j, b) in f.iter().enumerate() {
                    out[i + j] += a * b;
                }
            }
            out
        };
        for &r in real {
            c = mul(&c, &[-r, 1.0]);
        }
        for &(a, b) in pairs {
            c = mul(&c, &[a * a + b * b, -2.0 * a, 1.0]);
        }
        c
    }

    #[test]
    fn routh_hurwitz_counts_right_half_plane_roots_of_known_polynomials() {
        /// Real roots, complex pairs `(re, im)`, expected right-half-plane count.
        type Case<'a> = (&'a [f64], &'a [(f64, f64)], Option<usize>);
        let cases: [Case; 9] = [
            (&[-1.0, -2.0, -3.0], &[], Some(0)),
            (&[1.0, -2.0, -3.0], &[], Some(1)),
            (&[1.0, 2.0, -3.0], &[], Some(2)),
            (&[-1.0], &[(0.5, 3.0)], Some(2)),
            (&[-1.0, -1e4], &[(-0.01, 100.0), (2.0, 1.0)], Some(2)),
            (&[-1e-3, -1e6], &[(-5.0, 2e3)], Some(0)),
            (&[3.0, 1e5, -7.0], &[(1.0, 1.0), (-1.0, 1.0)], Some(4)),
            (&[-1.0], &[(0.0, 1.0)], None), // roots on the imaginary axis
            (&[0.0, -1.0], &[], None),      // a root at s = 0
        ];
        for (real, pairs, expect) in cases {
            let c = expand(real, pairs);
            let rh = routh_hurwitz(&c).unwrap();
            assert_eq!(rh.rhp_roots, expect, "{real:?} {pairs:?}: {c:?}");
            assert_eq!(rh.degree, real.len() + 2 * pairs.len());
            // A constant factor of either sign changes nothing.
            let neg: std::vec::Vec<f64> = c.iter().map(|x| -1e-30 * x).collect();
            assert_eq!(routh_hurwitz(&neg).unwrap().rhp_roots, expect);
        }
        // Exact zeros at the top lower the degree; a NaN is refused.
        assert_eq!(routh_hurwitz(&[2.0, 1.0, 0.0, 0.0]).unwrap(), RouthHurwitz { degree: 1, rhp_roots: Some(0) });
        assert!(matches!(routh_hurwitz(&[1.0, f64::NAN, 1.0]), Err(AnalysisError::NonFinite { .. })));
        assert!(routh_hurwitz(&[0.0, 0.0]).is_err());
    }

    #[test]
    fn a_leading_coefficient_tiny_next_to_the_others_keeps_its_root() {
        // 1 + s + s^2 + c3 s^3: with c3 = -1e-20 one root sits near +1e20 (right half-plane);
        // with c3 = +1e-20 near -1e20. Dropping c3 (as a relative threshold would) loses it.
        for (c3, rhp) in [(-1e-20, 1), (1e-20, 0)] {
            let c = [1.0, 1.0, 1.0, c3];
            assert_eq!(routh_hurwitz(&c).unwrap().rhp_roots, Some(rhp));
            let p = poly_roots(&c).unwrap();
            assert_eq!(p.as_slice().len(), 3);
            let far = p.as_slice().iter().find(|z| abs(**z) > 1e19).copied().unwrap();
            assert!((far.re / (-1.0 / c3) - 1.0).abs() < 1e-6, "{far}");
        }
        // The same class on the loop: Kp = 2e12 makes L M 8e-15 of the constant term. The
        // cubic has a right-half-plane pair (a2 a1 < a3 a0), all three roots are reported.
        let l = reference(Gains { kp: 2e12, ..Gains::ZERO });
        let v = l.verdict().unwrap();
        assert!(!v.stable);
        assert_eq!(v.rhp_roots, Some(2));
        assert_eq!(v.poles.as_slice().len(), 3);
        let [a0, a1, a2, a3] = l.denominator();
        assert!(a2 * a1 < a3 * a0);
    }

    #[test]
    fn verdict_of_large_gains_is_the_state_space_one() {
        let sets = [
            (Gains { kp: 2e12, ..Gains::ZERO }, false),
            (Gains { kp: -2e12, ..Gains::ZERO }, false),
            (Gains { kv: 1e9, ..Gains::ZERO }, true),
            (Gains { kv: -1e9, ..Gains::ZERO }, false),
            (Gains { ka: -1e6, ..Gains::ZERO }, false),
            (Gains { ka: 1e6, ..Gains::ZERO }, true),
            (Gains { kj: 1e4, ..Gains::ZERO }, false),
            (Gains { kp: 1e15, kv: 1e11, ka: 1e5, ..Gains::ZERO }, true),
            (Gains { kp: 2e12, kv: 1e9, ka: -1e6, kj: 50.0, kpb: 1e12, kvb: -1e9, kab: 1e6 }, false),
        ];
        for (g, expect) in sets {
            let l = reference(g);
            let v = l.verdict().unwrap_or_else(|e| panic!("{g:?}: {e}"));
            assert_eq!(v.stable, expect, "{g:?}: {v:?}");
            // Independently: the eigenvalues of the closed-loop state matrix.
            let ss = l.state_space_poles().unwrap();
            assert_eq!(ss.iter().all(|z| z.re < 0.0), expect, "{g:?}: {ss:?}");
            // Each reported pole is one of them (relative to the largest).
            let big = ss.iter().map(|z| abs(*z)).fold(0.0, f64::max);
            assert_eq!(v.poles.as_slice().len(), 3);
            for z in v.poles.as_slice() {
                let d = ss.iter().map(|w| abs(*w - *z)).fold(f64::INFINITY, f64::min);
                assert!(d < 1e-6 * big, "{g:?}: pole {z} not among {ss:?}");
            }
        }
    }

    #[test]
    fn routh_hurwitz_and_state_space_eigenvalues_agree_over_a_grid_of_gains() {
        let kps = [-1e12, -1e3, 0.0, 1e2, 1e5, 1e9, 2e12];
        let kvs = [-1e6, -50.0, 0.0, 30.0, 1e3, 1e9];
        let kas = [-1e6, -20.0, 0.0, 5.0, 1e4];
        let kjs = [-1e3, -0.01, 0.0, 0.03, 1.0, 50.0];
        let (mut compared, mut total, mut unstable) = (0, 0, 0);
        for kp in kps {
            for kv in kvs {
                for ka in kas {
                    for kj in kjs {
                        let g = Gains { kp, kv, ka, kj, ..Gains::ZERO };
                        let l = reference(g);
                        total += 1;
                        // The cross-checked verdict never refuses on this grid.
                        let v = l.verdict().unwrap_or_else(|e| panic!("{g:?}: {e}"));
                        let rh = routh_hurwitz(&l.denominator()).unwrap();
                        assert_eq!(v.rhp_roots, rh.rhp_roots);
                        unstable += usize::from(!v.stable);
                        // Exact count comparison wherever no eigenvalue is near the axis.
                        let ss = l.state_space_poles().unwrap();
                        let big = ss.iter().map(|z| abs(*z)).fold(0.0, f64::max);
                        if ss.iter().all(|z| z.re.abs() > 1e-6 * big) {
                            compared += 1;
                            let n = ss.iter().filter(|z| z.re > 0.0).count();
                            assert_eq!(rh.rhp_roots, Some(n), "{g:?}: {ss:?}");
                        }
                    }
                }
            }
        }
        assert!(compared * 2 > total, "only {compared} of {total} compared");
        assert!(unstable > total / 4 && unstable < total, "{unstable} of {total} unstable: a one-sided grid");
    }

    #[test]
    fn the_verdict_flips_exactly_where_the_leading_coefficient_changes_sign() {
        // Kj alone, around -L M / KE where L M + KE Kj = 0: a pole runs off to infinity and
        // comes back on the other side. Just above, the leading coefficient is tiny and
        // positive (stable); just below it is negative (one root in the right half-plane).
        let p = PlantParams::REFERENCE;
        let kj0 = -p.inductance_h * p.mass_kg / p.force_constant_n_per_a;
        for rel in [1e-3, 1e-6, 1e-9] {
            let above = reference(Gains { kj: kj0 * (1.0 - rel), ..Gains::ZERO }).verdict().unwrap();
            let below = reference(Gains { kj: kj0 * (1.0 + rel), ..Gains::ZERO }).verdict().unwrap();
            assert!(above.stable, "{rel}: {above:?}");
            assert_eq!(below.rhp_roots, Some(1), "{rel}: {below:?}");
        }
    }

    #[test]
    fn gains_at_their_bounds_give_a_pole_near_the_limit_and_a_verdict() {
        use crate::controller::gains::{GainBounds, MAX_POLE_RAD_S};
        let p = PlantParams::REFERENCE;
        let b = GainBounds::for_plant(&p).unwrap().max_abs;
        for i in 0..3 {
            let mut a = [0.0; 7];
            a[i] = b[i];
            let v = reference(Gains::from_array(a)).verdict().unwrap();
            let big = v.poles.as_slice().iter().map(|z| abs(*z)).fold(0.0, f64::max);
            assert!((big / MAX_POLE_RAD_S - 1.0).abs() < 0.05, "{}: {big:e}", Gains::NAMES[i]);
        }
        // Every sign combination of every gain at its bound: a verdict or an error, never a
        // hang or a NaN.
        for mask in 0..128u32 {
            let a: [f64; 7] = core::array::from_fn(|i| if mask >> i & 1 == 1 { b[i] } else { -b[i] });
            let l = reference(Gains::from_array(a));
            if let Ok(v) = l.verdict() {
                assert!(v.margin.is_finite() && v.poles.as_slice().iter().all(|z| z.re.is_finite()));
            }
            assert!(l.transmissibility(10.0).is_finite());
        }
        // Beyond the bound, or not finite: refused by name at construction.
        for v in [b[1] * 1.01, 1e305, f64::INFINITY, f64::NAN] {
            match ContinuousLoop::new(&p, &Gains { kv: v, ..Gains::ZERO }) {
                Err(AnalysisError::Gain(e)) => assert_eq!(e.gain, "Kv"),
                other => panic!("Kv = {v}: {other:?}"),
            }
        }
    }

    /// A tiny fixed-capacity collection for the test above (no alloc in the crate).
    mod heapless_like {
        use crate::Complex;
        #[derive(Default)]
        pub struct Vec3 {
            v: [Complex<f64>; 3],
            n: usize,
        }
        impl Vec3 {
            pub fn len(&self) -> usize {
                self.n
            }
            pub fn iter(&self) -> impl Iterator<Item = &Complex<f64>> {
                self.v[..self.n].iter()
            }
        }
        impl core::iter::FromIterator<Complex<f64>> for Vec3 {
            fn from_iter<I: IntoIterator<Item = Complex<f64>>>(it: I) -> Self {
                let mut s = Self::default();
                for z in it {
                    s.v[s.n] = z;
                    s.n += 1;
                }
                s
            }
        }
    }
}
