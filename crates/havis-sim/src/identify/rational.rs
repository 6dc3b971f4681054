//! A rational transfer function of stated order fitted to each measured FRF, beside the
//! 1-DOF model: where the physical fit flags a band, its poles show the mode the model lacks.
//!
//! # Design
//! **Model.** Each path (coil voltage to payload acceleration, base to payload) as
//! `G(s) = N(x) / D(x)`, `x = s / omega0`, `D` monic of degree `n`, `N` of degree `n - 1`:
//! strictly proper like both physical paths (the base path `(c s + k) / (s^2 + c s + k)`, the
//! coil path `alpha s^2 / ((1 + tau s)(s^2 + c s + k))`, relative degree 1). The order `N` is
//! counted in mechanical poles: the base path has `n = N` poles, the coil path `n = N + 1`
//! (the coil's `R / L`). The 1-DOF model is `N = 2`; each mode it lacks adds 2. `omega0 = 2 pi
//! sqrt(f_lo f_hi)` over the path's bins puts the band's geometric centre at `|x| = 1`, so the
//! coefficients of modes in the band are of order one and the powers of `x` stay within
//! `(f_hi / f_lo)^(n / 2)` of each other.
//!
//! **As the estimator sees it**, like the physical model ([`super::model`]): the coil path
//! through the hold and the latch (`command`: `z^-1` times the zero-order-hold equivalent;
//! `held`: the equivalent; `sampled`: `G(j w)`), a randomly driven path (the base; the coil
//! without lines) smoothed by the window's kernel. The hold equivalent is exact by partial
//! fractions: with `G(s) / s = r0 / s + sum r_i / (s - p_i)` (distinct poles),
//! `G_d(z) = r0 + sum r_i (z - 1) / (z - e^(p_i T))`.
//!
//! **Fit.** Levy's linear least squares `min sum w^2 |N - G D|^2` gives the first
//! coefficients; Sanathanan-Koerner iterations divide each row by the previous `|D|`, so the
//! quantity minimised tends to the output error `sum w^2 |G - N / D|^2`. Both run on the
//! measured FRF with the hold's first-order effect `e^(-j w T d) sinc(w T / 2)` divided out
//! (`d` = [`VoltageTiming::delay_samples`]), by SVD with the columns equilibrated. The
//! Levenberg-Marquardt solver of [`super::fit`] then refines all `2 n` coefficients with the
//! exact model above, from the best of the iterations and, from the second order on, from the
//! order below with a mode ([`START_DAMPING`]) added at the centre of each of its worst flagged
//! octaves (at most [`MAX_NEW_MODE_STARTS`]); the lowest `chi^2` wins. The iterations alone can
//! settle on a wrong minimum: on the rig's coil path at the right order they put real poles
//! where its base mode is (worst octave 574). Weights and bins are the physical
//! fit's (`1 / sqrt(var / 2)`, the multisine's lines or every third bin), so the `chi^2 / dof`
//! per octave compare one to one.
//!
//! **Order rule.** Unless given ([`IdentifyOptions::rational_order`](super::IdentifyOptions)),
//! the smallest `N` from the 1-DOF model's 2 up to [`MAX_ORDER`] whose every octave passes the
//! physical fit's misfit test ([`super::fit::is_misfit`]). When none passes, the order of the
//! lowest `chi^2 / dof` is reported, marked not explained.
//!
//! **Poles** are the roots of `D` (companion matrix, Schur) times `omega0`: natural frequency
//! `|p| / 2 pi` and damping `-Re p / |p|`, one of each conjugate pair. Their standard
//! deviations come from the coefficients' covariance `s^2 (J^T J)^+` through the first-order
//! `dp = -sum_i p^i da_i / D'(p)` (scaled variable).

use std::f64::consts::PI;

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra_lm::{DMatrix, DVector, Dyn, Owned};
use realfft::num_complex::Complex;

use super::fit::{path_quality, BandQuality, PathData, JACOBIAN_STEP};
use super::model::{HannKernel, VoltageTiming};

type C = Complex<f64>;

/// Largest order `N` (mechanical poles) fitted: the 1-DOF model's 2 and three modes more.
/// Above it the coefficients of a polynomial over two decades lose the digits a pole needs
/// (`(f_hi / f_lo)^(n / 2)` near 1e10 for 1-200 Hz at `n = 9`).
pub const MAX_ORDER: usize = 8;
/// Sanathanan-Koerner iterations at most; they stop earlier when the denominator's
/// coefficients move by less than [`SK_TOLERANCE`] (relative).
pub const SK_ITERATIONS: usize = 40;
/// Relative change of the denominator at which the iterations have converged.
pub const SK_TOLERANCE: f64 = 1e-10;

/// A pole or a zero of the rational fit.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Root {
    /// Natural frequency `|p| / 2 pi`, Hz.
    pub frequency_hz: f64,
    /// Damping ratio `-Re p / |p|` (1 for a stable real root, negative when unstable).
    pub damping: f64,
    /// Real part, rad/s.
    pub re_rad_s: f64,
    /// Imaginary part (>= 0: one of a conjugate pair), rad/s.
    pub im_rad_s: f64,
    /// Standard deviation of the frequency, Hz (poles only).
    pub frequency_std_hz: Option<f64>,
    /// Standard deviation of the damping ratio (poles only).
    pub damping_std: Option<f64>,
}

/// One order tried by the rule.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct OrderTrial {
    /// Mechanical poles `N`.
    pub order: usize,
    /// Denominator degree.
    pub den_degree: usize,
    /// `chi^2 / dof` over the path (parameters subtracted).
    pub chi2_per_dof: f64,
    /// The worst octave's `chi^2 / dof`.
    pub worst_band_chi2_per_dof: f64,
    /// No octave flagged.
    pub explained: bool,
}

/// The rational fit of one path.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct RationalFit {
    /// `"coil"` or `"base"`.
    pub path: &'static str,
    /// Mechanical poles `N` (the 1-DOF model is 2).
    pub order: usize,
    /// How the order was chosen.
    pub rule: String,
    /// Numerator degree (`n - 1`).
    pub num_degree: usize,
    /// Denominator degree `n`.
    pub den_degree: usize,
    /// `omega0`, rad/s: the coefficients are in `x = s / omega0`.
    pub omega_scale_rad_s: f64,
    /// Numerator coefficients, ascending powers of `x`.
    pub num: Vec<f64>,
    /// Denominator coefficients, ascending powers of `x`, the last 1.
    pub den: Vec<f64>,
    /// Poles, by frequency.
    pub poles: Vec<Root>,
    /// Zeros, by frequency.
    pub zeros: Vec<Root>,
    /// Per octave, as the physical fit's.
    pub bands: Vec<BandQuality>,
    /// Weighted sum of squares.
    pub chi2: f64,
    /// Residuals minus coefficients.
    pub dof: usize,
    /// `chi2 / dof`.
    pub chi2_per_dof: f64,
    /// No octave flagged.
    pub explained: bool,
    /// The orders tried.
    pub tried: Vec<OrderTrial>,
    /// Solver evaluations of the refinement.
    pub evaluations: usize,
    /// Solver's termination.
    pub termination: String,
}

impl RationalFit {
    /// The fitted path at `f_hz` as the estimator sees it: `timing` of the coil voltage
    /// (`Sampled` for the base path), smoothed by `kernel` at its bin spacing when given.
    pub fn frf(
        &self,
        f_hz: &[f64],
        timing: VoltageTiming,
        fs_hz: f64,
        kernel: Option<(&HannKernel, f64)>,
    ) -> Vec<Complex<f64>> {
        let r = Rational { num: self.num.clone(), den: self.den.clone(), w0: self.omega_scale_rad_s };
        let d = PathData::default();
        let spec = PathSpec { name: self.path, data: &d, timing, fs: fs_hz, kernel, extra_poles: 0 };
        r.response(&spec, f_hz)
    }
}

/// A measured path and how the estimator sees a model of it.
pub(super) struct PathSpec<'a> {
    /// `"coil"` or `"base"`.
    pub name: &'static str,
    /// The bins.
    pub data: &'a PathData,
    /// The coil path's voltage timing; `Sampled` (continuous) for the base path.
    pub timing: VoltageTiming,
    /// Sampling rate, Hz.
    pub fs: f64,
    /// Window kernel and bin spacing for a randomly driven path.
    pub kernel: Option<(&'a HannKernel, f64)>,
    /// Poles beyond the mechanical ones (the coil path's 1).
    pub extra_poles: usize,
}

/// `sum c_j x^j`.
fn poly(c: &[f64], x: C) -> C {
    c.iter().rev().fold(C::new(0.0, 0.0), |acc, &a| acc * x + a)
}

/// Derivative of [`poly`].
fn dpoly(c: &[f64], x: C) -> C {
    c.iter().enumerate().skip(1).rev().fold(C::new(0.0, 0.0), |acc, (j, &a)| acc * x + a * j as f64)
}

/// Roots of `sum c_j x^j` (`c` monic: last 1) from the companion matrix; `None` when not
/// finite or the Schur iteration does not converge.
fn roots(c: &[f64]) -> Option<Vec<C>> {
    let n = c.len() - 1;
    if n == 0 {
        return Some(Vec::new());
    }
    if !c.iter().all(|v| v.is_finite()) {
        return None;
    }
    let mut m = DMatrix::<f64>::zeros(n, n);
    for i in 0..n - 1 {
        m[(i, i + 1)] = 1.0;
    }
    for j in 0..n {
        m[(n - 1, j)] = -c[j] / c[n];
    }
    let schur = nalgebra_lm::Schur::try_new(m, f64::EPSILON, 10_000)?;
    let r: Vec<C> = schur.complex_eigenvalues().iter().map(|z| C::new(z.re, z.im)).collect();
    r.iter().all(|z| z.re.is_finite() && z.im.is_finite()).then_some(r)
}

/// The rational model in the scaled variable.
#[derive(Clone, Debug)]
struct Rational {
    num: Vec<f64>,
    den: Vec<f64>,
    w0: f64,
}

impl Rational {
    fn from_params(p: &DVector<f64>, n: usize, w0: f64) -> Self {
        let num = p.iter().take(n).copied().collect();
        let mut den: Vec<f64> = p.iter().skip(n).copied().collect();
        den.push(1.0);
        Self { num, den, w0 }
    }

    fn params(&self) -> DVector<f64> {
        let n = self.den.len() - 1;
        DVector::from_iterator(2 * n, self.num.iter().chain(&self.den[..n]).copied())
    }

    fn continuous(&self, f: f64) -> C {
        let x = C::new(0.0, 2.0 * PI * f / self.w0);
        poly(&self.num, x) / poly(&self.den, x)
    }

    /// The path as the estimator sees it at `f` (module doc); NaN where it cannot be
    /// evaluated (a repeated pole or one at the origin in the hold equivalent).
    fn response(&self, spec: &PathSpec, f: &[f64]) -> Vec<C> {
        let nan = C::new(f64::NAN, f64::NAN);
        let fine: Vec<f64> = match spec.kernel {
            Some((k, df)) => f.iter().flat_map(|f| k.nu.iter().map(move |nu| f + nu * df)).collect(),
            None => f.to_vec(),
        };
        let g: Vec<C> = if spec.timing == VoltageTiming::Sampled {
            fine.iter().map(|&f| self.continuous(f)).collect()
        } else {
            let t = 1.0 / spec.fs;
            let Some(p) = roots(&self.den) else { return vec![nan; f.len()] };
            let r0 = self.num[0] / self.den[0];
            let terms: Vec<(C, C)> = p
                .iter()
                .map(|&pi| (poly(&self.num, pi) / (pi * dpoly(&self.den, pi)), (pi * self.w0 * t).exp()))
                .collect();
            fine.iter()
                .map(|&f| {
                    let z = C::from_polar(1.0, 2.0 * PI * f * t);
                    let g = terms.iter().fold(C::new(r0, 0.0), |acc, (r, e)| acc + r * (z - 1.0) / (z - e));
                    if spec.timing == VoltageTiming::Command {
                        g / z
                    } else {
                        g
                    }
                })
                .collect()
        };
        match spec.kernel {
            Some((k, _)) => g.chunks(k.nu.len()).map(|c| c.iter().zip(&k.w).map(|(g, w)| g * *w).sum()).collect(),
            None => g,
        }
    }
}

/// The hold's first-order effect on the coil path, divided out for the linear iterations.
fn hold_factor(timing: VoltageTiming, f: f64, fs: f64) -> C {
    if timing == VoltageTiming::Sampled {
        return C::new(1.0, 0.0);
    }
    let h = PI * f / fs;
    let sinc = if h.abs() < 1e-12 { 1.0 } else { h.sin() / h };
    C::from_polar(sinc, -2.0 * h * timing.delay_samples())
}

/// Real least squares `min |A x - b|` by SVD with the columns scaled to unit norm.
fn lstsq(mut a: DMatrix<f64>, b: &DVector<f64>) -> Option<DVector<f64>> {
    let scale: Vec<f64> = a.column_iter().map(|c| c.norm()).collect();
    if scale.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return None;
    }
    for (j, s) in scale.iter().enumerate() {
        a.column_mut(j).unscale_mut(*s);
    }
    let x = a.svd(true, true).solve(b, 1e-14).ok()?;
    let x = DVector::from_iterator(x.len(), x.iter().zip(&scale).map(|(v, s)| v / s));
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Levy's start and the Sanathanan-Koerner iterations for a denominator of degree `n`;
/// the iterate of the lowest output error on the hold-corrected data.
fn sk(d: &PathData, g: &[C], n: usize, w0: f64) -> Option<Rational> {
    let xs: Vec<C> = d.f.iter().map(|f| C::new(0.0, 2.0 * PI * f / w0)).collect();
    let mut prev = vec![1.0; xs.len()];
    let mut best: Option<(f64, Rational)> = None;
    let mut last: Option<Vec<f64>> = None;
    for _ in 0..SK_ITERATIONS {
        let rows = 2 * xs.len();
        let mut a = DMatrix::<f64>::zeros(rows, 2 * n);
        let mut b = DVector::<f64>::zeros(rows);
        for (k, x) in xs.iter().enumerate() {
            let q = d.w[k] / prev[k];
            let mut xp = C::new(q, 0.0);
            for j in 0..n {
                let (num, den) = (xp, -g[k] * xp);
                a[(2 * k, j)] = num.re;
                a[(2 * k + 1, j)] = num.im;
                a[(2 * k, n + j)] = den.re;
                a[(2 * k + 1, n + j)] = den.im;
                xp *= x;
            }
            let rhs = g[k] * xp;
            b[2 * k] = rhs.re;
            b[2 * k + 1] = rhs.im;
        }
        let Some(p) = lstsq(a, &b) else { break };
        let r = Rational::from_params(&p, n, w0);
        let cost: f64 = xs
            .iter()
            .enumerate()
            .map(|(k, x)| ((g[k] - poly(&r.num, *x) / poly(&r.den, *x)) * d.w[k]).norm_sqr())
            .sum();
        if cost.is_finite() && best.as_ref().is_none_or(|(c, _)| cost < *c) {
            best = Some((cost, r.clone()));
        }
        let scale = r.den.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        let moved = last.as_ref().map(|l| l.iter().zip(&r.den).fold(0.0f64, |m, (a, b)| m.max((a - b).abs())) / scale);
        if moved.is_some_and(|m| m < SK_TOLERANCE) {
            break;
        }
        prev = xs.iter().map(|x| poly(&r.den, *x).norm().max(f64::MIN_POSITIVE)).collect();
        last = Some(r.den.clone());
    }
    best.map(|(_, r)| r)
}

struct Problem<'a> {
    spec: &'a PathSpec<'a>,
    n: usize,
    w0: f64,
    p: DVector<f64>,
}

impl Problem<'_> {
    fn residuals_at(&self, p: &DVector<f64>) -> DVector<f64> {
        let d = self.spec.data;
        let m = Rational::from_params(p, self.n, self.w0).response(self.spec, &d.f);
        let mut r = DVector::zeros(2 * d.f.len());
        for (k, (g, m)) in d.g.iter().zip(&m).enumerate() {
            let e = (g - m) * d.w[k];
            r[2 * k] = e.re;
            r[2 * k + 1] = e.im;
        }
        r.map(|v| if v.is_finite() { v } else { 1e150 })
    }

    /// Central differences, the step [`JACOBIAN_STEP`] relative to each coefficient (or to
    /// the largest, for one near zero).
    fn jacobian_at(&self, p: &DVector<f64>) -> DMatrix<f64> {
        let floor = 1e-3 * p.amax().max(1e-12);
        let mut j = DMatrix::zeros(2 * self.spec.data.f.len(), p.len());
        for c in 0..p.len() {
            let h = JACOBIAN_STEP * p[c].abs().max(floor);
            let (mut a, mut b) = (p.clone(), p.clone());
            a[c] += h;
            b[c] -= h;
            j.set_column(c, &((self.residuals_at(&a) - self.residuals_at(&b)) / (2.0 * h)));
        }
        j
    }
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.p.copy_from(x);
    }
    fn params(&self) -> DVector<f64> {
        self.p.clone()
    }
    fn residuals(&self) -> Option<DVector<f64>> {
        Some(self.residuals_at(&self.p))
    }
    fn jacobian(&self) -> Option<DMatrix<f64>> {
        Some(self.jacobian_at(&self.p))
    }
}

/// Roots in rad/s, one of each conjugate pair, by frequency; with standard deviations from
/// `grad` (the complex gradient of each root in the scaled variable against the
/// denominator's coefficients) and their covariance `cov`.
fn describe(r: &[C], w0: f64, std: Option<(&[f64], &DMatrix<f64>)>) -> Vec<Root> {
    let mut out: Vec<Root> = r
        .iter()
        .filter(|z| z.im >= -1e-12 * z.norm())
        .map(|&z| {
            let s = z * w0;
            let mag = s.norm();
            let (mut fs, mut ds) = (None, None);
            if let Some((den, cov)) = std {
                // dz = -sum_i z^i da_i / D'(z), i < n.
                let n = den.len() - 1;
                let dd = dpoly(den, z);
                let g: Vec<C> = (0..n).map(|i| -z.powu(i as u32) / dd * w0).collect();
                // d|s| = (Re s Re ds + Im s Im ds) / |s|, d zeta = -(Re ds |s| - Re s d|s|) / |s|^2.
                let grad_mag: Vec<f64> = g.iter().map(|gi| (s.re * gi.re + s.im * gi.im) / mag).collect();
                let grad_zeta: Vec<f64> =
                    g.iter().zip(&grad_mag).map(|(gi, gm)| -(gi.re * mag - s.re * gm) / (mag * mag)).collect();
                let quad = |v: &[f64]| {
                    let mut q = 0.0;
                    for a in 0..n {
                        for b in 0..n {
                            q += v[a] * cov[(a, b)] * v[b];
                        }
                    }
                    q.max(0.0).sqrt()
                };
                fs = Some(quad(&grad_mag) / (2.0 * PI));
                ds = Some(quad(&grad_zeta));
            }
            Root {
                frequency_hz: mag / (2.0 * PI),
                damping: if mag > 0.0 { -s.re / mag } else { 1.0 },
                re_rad_s: s.re,
                im_rad_s: s.im.abs(),
                frequency_std_hz: fs,
                damping_std: ds,
            }
        })
        .collect();
    out.sort_by(|a, b| a.frequency_hz.total_cmp(&b.frequency_hz));
    out
}

/// The numerator that best fits the hold-corrected data `g` for the denominator `den`:
/// `min sum |w (g - N / D)|^2`, linear in `N`.
fn numerator_for(d: &PathData, g: &[C], den: &[f64], w0: f64) -> Option<Rational> {
    let n = den.len() - 1;
    let mut a = DMatrix::<f64>::zeros(2 * d.f.len(), n);
    let mut b = DVector::<f64>::zeros(2 * d.f.len());
    for (k, f) in d.f.iter().enumerate() {
        let x = C::new(0.0, 2.0 * PI * f / w0);
        let q = d.w[k] / poly(den, x);
        let mut xp = q;
        for j in 0..n {
            a[(2 * k, j)] = xp.re;
            a[(2 * k + 1, j)] = xp.im;
            xp *= x;
        }
        let rhs = g[k] * d.w[k];
        b[2 * k] = rhs.re;
        b[2 * k + 1] = rhs.im;
    }
    let num = lstsq(a, &b)?;
    Some(Rational { num: num.iter().copied().collect(), den: den.to_vec(), w0 })
}

/// `den` times `x^2 + 2 zeta w x + w^2`, `w = 2 pi f / w0`: a mode added.
fn with_mode(den: &[f64], f_hz: f64, zeta: f64, w0: f64) -> Vec<f64> {
    let w = 2.0 * PI * f_hz / w0;
    let q = [w * w, 2.0 * zeta * w, 1.0];
    let mut out = vec![0.0; den.len() + 2];
    for (i, a) in den.iter().enumerate() {
        for (j, b) in q.iter().enumerate() {
            out[i + j] += a * b;
        }
    }
    out
}

/// Damping of the mode added at a flagged band's centre to start the next order: a lightly
/// damped mode (the solver moves it; 0.05 is the middle of the 0.01-0.2 of air springs and
/// structures on a logarithmic scale).
pub const START_DAMPING: f64 = 0.05;
/// Flagged bands (the worst first) at whose centres a mode is tried, at most.
pub const MAX_NEW_MODE_STARTS: usize = 4;

/// Fit a rational of `order` mechanical poles from the Sanathanan-Koerner start and, when
/// `prev` (the order below) is given, from it with a mode added at the centre of each of its
/// worst flagged octaves; the lowest `chi^2` wins. `None` when the bins are too few or no
/// start can be fitted.
fn fit_order(spec: &PathSpec, band: (f64, f64), order: usize, prev: Option<&RationalFit>) -> Option<RationalFit> {
    let d = spec.data;
    let n = order + spec.extra_poles;
    if d.f.len() < 2 * n || n == 0 {
        return None;
    }
    let (f_lo, f_hi) = d.f.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &f| (a.min(f), b.max(f)));
    let w0 = 2.0 * PI * (f_lo * f_hi).sqrt();
    let g: Vec<C> = d.f.iter().zip(&d.g).map(|(&f, g)| g / hold_factor(spec.timing, f, spec.fs)).collect();
    let mut starts: Vec<Rational> = sk(d, &g, n, w0).into_iter().collect();
    if let Some(prev) = prev.filter(|p| p.den_degree + 2 == n && p.omega_scale_rad_s == w0) {
        let mut flagged: Vec<&BandQuality> = prev.bands.iter().filter(|b| b.misfit).collect();
        flagged.sort_by(|a, b| b.chi2_per_dof.total_cmp(&a.chi2_per_dof));
        for b in flagged.iter().take(MAX_NEW_MODE_STARTS) {
            let den = with_mode(&prev.den, (b.band_hz.0 * b.band_hz.1).sqrt(), START_DAMPING, w0);
            starts.extend(numerator_for(d, &g, &den, w0));
        }
    }
    let mut best: Option<(f64, Problem, levenberg_marquardt::MinimizationReport<f64>)> = None;
    for start in starts {
        let problem = Problem { spec, n, w0, p: start.params() };
        let (problem, report) = LevenbergMarquardt::new().with_patience(100).minimize(problem);
        let cost = problem.residuals_at(&problem.p).norm_squared();
        if cost.is_finite() && best.as_ref().is_none_or(|(c, _, _)| cost < *c) {
            best = Some((cost, problem, report));
        }
    }
    let (_, problem, report) = best?;
    let p = problem.p.clone();
    let r = problem.residuals_at(&p);
    let chi2 = r.norm_squared();
    if !chi2.is_finite() || chi2 >= 1e299 {
        return None;
    }
    let dof = r.len().saturating_sub(2 * n).max(1);
    let s2 = chi2 / dof as f64;
    let rat = Rational::from_params(&p, n, w0);
    let j = problem.jacobian_at(&p);
    let jtj = j.transpose() * &j;
    let cov = jtj.svd(true, true).pseudo_inverse(1e-300).ok().map(|c| c * s2);
    // The denominator's block (its coefficients follow the numerator's).
    let cov_den = cov.as_ref().map(|c| c.view((n, n), (n, n)).into_owned());
    let poles = roots(&rat.den)?;
    let num_monic: Vec<f64> = {
        let lead = *rat.num.last().unwrap_or(&1.0);
        rat.num.iter().map(|v| v / lead).collect()
    };
    let zeros = roots(&num_monic).unwrap_or_default();
    let model = rat.response(spec, &d.f);
    let bands = path_quality(spec.name, d, &model, band);
    let explained = bands.iter().all(|b| !b.misfit);
    Some(RationalFit {
        path: spec.name,
        order,
        rule: String::new(),
        num_degree: n - 1,
        den_degree: n,
        omega_scale_rad_s: w0,
        num: rat.num.clone(),
        den: rat.den.clone(),
        poles: describe(&poles, w0, cov_den.as_ref().map(|c| (&rat.den[..], c))),
        zeros: describe(&zeros, w0, None),
        bands,
        chi2,
        dof,
        chi2_per_dof: s2,
        explained,
        tried: Vec::new(),
        evaluations: report.number_of_evaluations,
        termination: format!("{:?}", report.termination),
    })
}

/// The rational fit of one path: of `order` mechanical poles when given, else by the rule
/// (module doc). `None` when no order could be fitted (too few bins).
pub(super) fn fit_path(spec: &PathSpec, band: (f64, f64), order: Option<usize>) -> Option<RationalFit> {
    // A given order is reached through the orders below it (of its parity), each starting
    // the next.
    let orders: Vec<usize> = match order {
        Some(o) => (2 + o % 2..=o).step_by(2).collect(),
        None => (2..=MAX_ORDER).step_by(2).collect(),
    };
    let mut tried = Vec::new();
    let mut best: Option<RationalFit> = None;
    let mut prev: Option<RationalFit> = None;
    for o in orders {
        let Some(fit) = fit_order(spec, band, o, prev.as_ref()) else { continue };
        prev = Some(fit.clone());
        tried.push(OrderTrial {
            order: o,
            den_degree: fit.den_degree,
            chi2_per_dof: fit.chi2_per_dof,
            worst_band_chi2_per_dof: fit.bands.iter().map(|b| b.chi2_per_dof).fold(0.0, f64::max),
            explained: fit.explained,
        });
        let done = fit.explained;
        if order.is_some() || best.as_ref().is_none_or(|b| done || fit.chi2_per_dof < b.chi2_per_dof) {
            best = Some(fit);
        }
        if done && order.is_none() {
            break;
        }
    }
    let mut fit = best?;
    fit.rule = match order {
        Some(o) => format!("given: {o} mechanical poles"),
        None if fit.explained => format!(
            "the smallest order from the 1-DOF model's 2 mechanical poles up to {MAX_ORDER} with no octave flagged"
        ),
        None => format!(
            "no order up to {MAX_ORDER} mechanical poles explains every octave: the lowest chi2/dof of those tried"
        ),
    };
    fit.tried = tried;
    Some(fit)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::identify::model::{coil_paths, Theta};

    /// The hold equivalent by partial fractions is the state-space one of
    /// [`super::super::model::coil_paths`] for the 1-DOF coil path, to rounding.
    #[test]
    fn hold_equivalent_matches_the_state_space_one() {
        let t = Theta { k: 1233.0, c: 8.99, alpha: 0.12, tau: 0.002, r: None, e: 0.0 };
        let f: Vec<f64> = (1..200).map(|i| i as f64 * 1.7).collect();
        let fs = 2000.0;
        // alpha s^2 / ((1 + tau s)(s^2 + c s + k)) in x = s / w0, monic denominator.
        let w0 = 2.0 * PI * 10.0;
        let tau = t.tau;
        // (s + 1/tau)(s^2 + c s + k) = s^3 + (c + 1/tau) s^2 + (k + c/tau) s + k/tau.
        let den_s = [t.k / tau, t.k + t.c / tau, t.c + 1.0 / tau, 1.0];
        let num_s = [0.0, 0.0, t.alpha / tau];
        let den: Vec<f64> = den_s.iter().enumerate().map(|(j, a)| a * w0.powi(j as i32) / w0.powi(3)).collect();
        let num: Vec<f64> = num_s.iter().enumerate().map(|(j, b)| b * w0.powi(j as i32) / w0.powi(3)).collect();
        let r = Rational { num, den, w0 };
        let d = PathData::default();
        for timing in [VoltageTiming::Command, VoltageTiming::Held, VoltageTiming::Sampled] {
            let spec = PathSpec { name: "coil", data: &d, timing, fs, kernel: None, extra_poles: 1 };
            let a = r.response(&spec, &f);
            let (b, _) = coil_paths(&t, &f, fs, timing);
            for i in 0..f.len() {
                let e = (a[i] / b[i] - 1.0).norm();
                assert!(e < 1e-9, "{timing:?} {} Hz: {e}", f[i]);
            }
        }
    }

    /// Closed form: the FRF of a known two-mode system (3 Hz, damping 0.05; 12 Hz, damping
    /// 0.02; a zero at 20 Hz) on 1-50 Hz, 0.05 Hz apart, with complex noise of relative
    /// standard deviation 1e-3 per bin, continuous and through the hold and latch. The rule
    /// picks 4 mechanical poles (2 leaves the second mode unexplained); each pole within 4 of
    /// its standard deviations of the truth, and those deviations below 1e-3 of the
    /// frequency and 3 % of the damping (the noise's 1e-3 per bin over ~100 bins per
    /// half-power band: ~1e-4 of the frequency).
    #[test]
    fn two_mode_poles_are_recovered() {
        let modes = [(3.0, 0.05), (12.0, 0.02)];
        let wz = 2.0 * PI * 20.0;
        let truth = |s: C| {
            let mut g = C::new(1.0, 0.0) + s / wz;
            for (f, z) in modes {
                let w = 2.0 * PI * f;
                g *= w * w / (s * s + s * 2.0 * z * w + w * w);
            }
            g
        };
        let f: Vec<f64> = (20..=1000).map(|i| i as f64 * 0.05).collect();
        let fs = 2000.0;
        for timing in [VoltageTiming::Sampled, VoltageTiming::Command] {
            // The hold equivalent of the truth from its own coefficients (checked against the
            // state-space one above).
            let exact: Vec<C> = if timing == VoltageTiming::Sampled {
                f.iter().map(|&f| truth(C::new(0.0, 2.0 * PI * f))).collect()
            } else {
                let w0 = 2.0 * PI * 10.0;
                // Monic denominator and numerator in x = s / w0.
                let (w1, w2) = (2.0 * PI * modes[0].0, 2.0 * PI * modes[1].0);
                let q1 = [w1 * w1, 2.0 * modes[0].1 * w1, 1.0];
                let q2 = [w2 * w2, 2.0 * modes[1].1 * w2, 1.0];
                let mut den_s = [0.0; 5];
                for a in 0..3 {
                    for b in 0..3 {
                        den_s[a + b] += q1[a] * q2[b];
                    }
                }
                let gain = w1 * w1 * w2 * w2;
                let num_s = [gain, gain / wz, 0.0, 0.0];
                let den = den_s.iter().enumerate().map(|(j, a)| a * w0.powi(j as i32) / w0.powi(4)).collect();
                let num = num_s.iter().enumerate().map(|(j, b)| b * w0.powi(j as i32) / w0.powi(4)).collect();
                let d = PathData::default();
                let spec = PathSpec { name: "base", data: &d, timing, fs, kernel: None, extra_poles: 0 };
                Rational { num, den, w0 }.response(&spec, &f)
            };
            let mut rng = havis_core::rng::SplitMix64::new(5);
            let mut d = PathData::default();
            for (i, (&f, g)) in f.iter().zip(&exact).enumerate() {
                let sd = 1e-3 * g.norm();
                // E|dG|^2 = sd^2: sd / sqrt(2) on each part.
                let noise = C::new(rng.normal(), rng.normal()) * (sd / 2f64.sqrt());
                d.f.push(f);
                d.g.push(g + noise);
                d.w.push(1.0 / (sd * sd / 2.0).sqrt());
                d.coh.push(1.0);
                d.bins.push(i);
            }
            let spec = PathSpec { name: "base", data: &d, timing, fs, kernel: None, extra_poles: 0 };
            let r = fit_path(&spec, (1.0, 50.0), None).unwrap();
            assert_eq!(r.order, 4, "{timing:?}: {:?}", r.tried);
            assert!(r.explained && !r.tried[0].explained, "{timing:?}: {:?}", r.tried);
            assert!((r.chi2_per_dof - 1.0).abs() < 5.0 * (2.0 / r.dof as f64).sqrt(), "{}", r.chi2_per_dof);
            assert_eq!(r.poles.len(), 2);
            for (p, (f0, z0)) in r.poles.iter().zip(modes) {
                let (fs_, zs) = (p.frequency_std_hz.unwrap(), p.damping_std.unwrap());
                println!(
                    "{timing:?}: {:.6} Hz +/- {fs_:.2e} (truth {f0}), damping {:.6} +/- {zs:.2e} (truth {z0})",
                    p.frequency_hz, p.damping
                );
                assert!((p.frequency_hz - f0).abs() < 4.0 * fs_, "{} vs {f0}", p.frequency_hz);
                assert!((p.damping - z0).abs() < 4.0 * zs, "{} vs {z0}", p.damping);
                assert!(fs_ < 1e-3 * f0 && zs < 0.03 * z0, "{fs_} {zs}");
            }
        }
    }
}
