//! The physical parameters by weighted nonlinear least squares on the FRFs, with 95 %
//! intervals, and the fit's quality per band.
//!
//! # Design
//! **What is fitted.** The identifiable parameters of [`super::model::Theta`] in logarithms
//! (positive by construction): `ln k, ln c, ln alpha, ln tau` (and `ln R` with the coil
//! current). Residuals are `(G_measured - G_model) / sqrt(var / 2)`, real and imaginary
//! parts, of each path on every third bin of the band: the Hann window correlates a bin's
//! estimate with its neighbours (complex correlation -2/3 at one bin, 1/6 at two, 0 from
//! three on), so every third bin gives independent residuals, which the interval formula
//! assumes. The solver is the `levenberg-marquardt` crate (MINPACK's algorithm); the Jacobian
//! is by central differences in the logarithms (step [`JACOBIAN_STEP`]).
//!
//! **Starting values** by linear least squares (Levy's method): the base path gives `c, k`
//! from `(G_b - 1)(c s + k) = -G_b s^2` (without the base as input, the coil path below
//! 20 Hz gives `c, k, alpha` from `G_v (s^2 + c s + k) = alpha s^2`); then `tau` on a
//! logarithmic grid with `alpha` (and `1 / R`), which enter linearly, solved at each point.
//!
//! **Intervals.** `Sigma_theta = s^2 (J^T J)^-1` at the solution, `s^2 = chi^2 / (m - p)` the
//! residual variance (so a misfit widens the intervals instead of hiding in them). The
//! physical parameters follow from `K = k M, C0 = c M, KE = alpha M R, L = tau R` and the
//! known ones: in logarithms a linear system `A u = theta + known`, six unknowns; the record
//! leaves two scales free (`(aM, aC0, aK, aKE)` and `(bKE, bL, bR)`), so two knowns must
//! fix them: the mass (or the force constant) and one of resistance, force constant or
//! inductance (none for the second scale when the current is recorded). Their covariance is
//! `A^-1 Sigma A^-T` on the fitted rows, the interval `value +/- 1.96 sigma`.
//!
//! **Quality per band** (octaves from the band's bottom): for each path the
//! coherence-weighted relative error `sqrt(sum g^2 |G_m - G_f|^2 / sum g^2 |G_m|^2)` over
//! every bin, and `chi^2 / dof` over the fit bins; a band whose `chi^2 / dof` exceeds
//! [`MISFIT_CHI2`] and its own scatter (`1 + 5 sqrt(2 / dof)`) is flagged: the 1-DOF model
//! does not explain the record there (a mode it lacks).

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{SMatrix, SVector};
use nalgebra_lm::{DMatrix, DVector, Dyn, Owned};
use realfft::num_complex::Complex;

use super::frf::Frfs;
use super::model::{base_path, coil_path_smoothed, coil_paths, HannKernel, Theta, VoltageTiming};
use super::IdentifyError;

type C = Complex<f64>;

/// Step of the central-difference Jacobian in the logarithm of a parameter: the residuals are
/// smooth in it, the truncation error `~ h^2` and the rounding error `~ 1e-16 / h` balance
/// near 1e-5.
pub const JACOBIAN_STEP: f64 = 1e-5;
/// Bins between independent residuals (Hann: the window correlates neighbours up to two
/// bins apart).
pub const BIN_STRIDE: usize = 3;
/// A band is flagged when `chi^2 / dof` exceeds this and its own scatter.
pub const MISFIT_CHI2: f64 = 3.0;
/// Two-sided 95 % normal quantile.
pub const Z95: f64 = 1.959_963_984_540_054;

/// Parameters the user gives (`--known mass_kg=72,resistance_ohm=3`).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Known {
    /// Payload mass, kg.
    pub mass_kg: Option<f64>,
    /// Coil resistance, ohm.
    pub resistance_ohm: Option<f64>,
    /// Force constant, N/A.
    pub force_constant_n_per_a: Option<f64>,
    /// Coil inductance, H.
    pub inductance_h: Option<f64>,
}

impl Known {
    /// The names accepted.
    pub const NAMES: [&'static str; 4] = ["mass_kg", "resistance_ohm", "force_constant_n_per_a", "inductance_h"];

    /// Parse `name=value` pairs separated by commas.
    pub fn parse(spec: &str) -> Result<Self, IdentifyError> {
        let mut k = Known::default();
        for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let (name, value) = item
                .split_once('=')
                .ok_or_else(|| IdentifyError::new(format!("--known `{item}`: expected name=value")))?;
            let v: f64 = value
                .trim()
                .parse()
                .map_err(|_| IdentifyError::new(format!("--known {name}: `{}` is not a number", value.trim())))?;
            if !(v.is_finite() && v > 0.0) {
                return Err(IdentifyError::new(format!("--known {name} = {v}: must be finite and > 0")));
            }
            let slot = match name.trim() {
                "mass_kg" => &mut k.mass_kg,
                "resistance_ohm" => &mut k.resistance_ohm,
                "force_constant_n_per_a" => &mut k.force_constant_n_per_a,
                "inductance_h" => &mut k.inductance_h,
                other => {
                    return Err(IdentifyError::new(format!(
                        "--known: unknown parameter `{other}`; known parameters are {}",
                        Self::NAMES.join(", ")
                    )))
                }
            };
            *slot = Some(v);
        }
        Ok(k)
    }
}

/// Fit settings.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct FitOptions {
    /// Band fitted, Hz.
    pub band_hz: (f64, f64),
    /// How the recorded voltage relates to the coil.
    pub timing: VoltageTiming,
    /// Whether the base is the second input.
    pub base_input: bool,
    /// Given parameters.
    pub known: Known,
    /// Fit the coil's counter-EMF too (`e = KE^2 / (M R)`, [`super::model`]) and test whether
    /// the record shows it.
    pub counter_emf: bool,
}

/// Whether the record shows a counter-EMF (with [`FitOptions::counter_emf`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CounterEmf {
    /// `chi^2` of the fit without it less the fit with it, in units of the latter's residual
    /// variance: a likelihood-ratio statistic with one degree of freedom.
    pub delta_chi2: f64,
    /// `delta_chi2` above [`COUNTER_EMF_CHI2`]: the record shows it (95 %; a fit that does not
    /// is refused, since the counter-EMF then fixes no scale).
    pub shown: bool,
    /// The fit without it (the paper's model): its `C0` carries the counter-EMF's damping.
    pub without_chi2: f64,
}

/// The 95 % point of a chi-square of one degree of freedom: a counter-EMF that lowers the
/// fit's `chi^2` by more (in units of its residual variance) is in the record.
pub const COUNTER_EMF_CHI2: f64 = 3.841_458_820_694_124;

/// One row of the parameter table.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ParamRow {
    /// The `[plant]` key.
    pub name: &'static str,
    /// Value.
    pub value: f64,
    /// Standard deviation (0 for a known value).
    pub std: f64,
    /// 95 % interval.
    pub ci95: (f64, f64),
    /// `"fit"` or `"known"`.
    pub source: &'static str,
}

impl ParamRow {
    /// Whether `v` lies in the 95 % interval.
    pub fn contains(&self, v: f64) -> bool {
        v >= self.ci95.0 && v <= self.ci95.1
    }
}

/// Fit quality of one band and path.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct BandQuality {
    /// `"coil"`, `"base"` or `"current"`.
    pub path: &'static str,
    /// Band edges, Hz.
    pub band_hz: (f64, f64),
    /// Coherence-weighted relative error of the fitted FRF against the measured one.
    pub error: f64,
    /// `chi^2 / dof` over the fit bins.
    pub chi2_per_dof: f64,
    /// Degrees of freedom (two per fit bin).
    pub dof: usize,
    /// Median multiple coherence of the bins.
    pub coherence: f64,
    /// The 1-DOF model does not explain the record here.
    pub misfit: bool,
}

/// The fit.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct FitResult {
    /// Identifiable parameters at the solution.
    pub k: f64,
    /// `C0 / M`.
    pub c: f64,
    /// `KE / (M R)`.
    pub alpha: f64,
    /// `L / R`.
    pub tau: f64,
    /// Physical parameters (M, C0, K, KE, R, L).
    pub params: Vec<ParamRow>,
    /// Per band and path.
    pub bands: Vec<BandQuality>,
    /// Bins of the coil path used (the multisine's lines, or every third bin).
    pub coil_bins: Vec<usize>,
    /// Whether the coil excitation was periodic (lines found): no kernel on its path.
    pub periodic: bool,
    /// Weighted sum of squares.
    pub chi2: f64,
    /// Residuals minus parameters.
    pub dof: usize,
    /// Residual variance `chi^2 / dof` (1 for a model that explains the record to its noise).
    pub residual_variance: f64,
    /// Solver evaluations.
    pub evaluations: usize,
    /// Solver's termination.
    pub termination: String,
    /// What the record determines and what was given.
    pub determines: String,
    /// `KE^2 / (M R)`, s^-1 (0 without the counter-EMF option).
    pub e: f64,
    /// The counter-EMF test (with the option).
    pub counter_emf: Option<CounterEmf>,
}

impl FitResult {
    /// The row of a parameter.
    pub fn param(&self, name: &str) -> Option<&ParamRow> {
        self.params.iter().find(|p| p.name == name)
    }

    /// The fitted model.
    pub fn theta(&self) -> Theta {
        let r = self.param("resistance_ohm").map(|p| p.value);
        Theta { k: self.k, c: self.c, alpha: self.alpha, tau: self.tau, r, e: self.e }
    }
}

/// Bins of one path used by the fit.
#[derive(Clone, Debug, Default)]
pub(super) struct PathData {
    /// Bin frequencies, Hz.
    pub(super) f: Vec<f64>,
    /// Measured response.
    pub(super) g: Vec<C>,
    /// `1 / sqrt(var / 2)`.
    pub(super) w: Vec<f64>,
    /// Multiple coherence.
    pub(super) coh: Vec<f64>,
    /// Bin indices.
    pub(super) bins: Vec<usize>,
}

impl PathData {
    fn collect(fr: &Frfs, bins: &[usize], get: impl Fn(usize) -> C, var: &[f64]) -> Self {
        let mut d = PathData::default();
        if var.is_empty() {
            return d;
        }
        for &k in bins {
            let f = fr.freqs_hz[k];
            let g = get(k);
            let v = var[k];
            if g.re.is_finite() && g.im.is_finite() && v.is_finite() && v > 0.0 {
                d.f.push(f);
                d.g.push(g);
                d.w.push(1.0 / (v / 2.0).sqrt());
                d.coh.push(fr.coherence[k]);
                d.bins.push(k);
            }
        }
        d
    }
}

struct Problem {
    coil: PathData,
    base: PathData,
    current: PathData,
    fs: f64,
    df: f64,
    timing: VoltageTiming,
    kernel: HannKernel,
    /// The coil excitation is random (no lines): its path is smoothed by the kernel too.
    coil_kernel: bool,
    with_r: bool,
    /// The counter-EMF's `ln e` is the last parameter.
    with_e: bool,
    p: DVector<f64>,
}

impl Problem {
    fn theta(&self, p: &DVector<f64>) -> Theta {
        Theta {
            k: p[0].exp(),
            c: p[1].exp(),
            alpha: p[2].exp(),
            tau: p[3].exp(),
            r: self.with_r.then(|| p[4].exp()),
            e: if self.with_e { p[p.len() - 1].exp() } else { 0.0 },
        }
    }

    /// The coil path as the estimator sees it (smoothed when the excitation is random).
    fn coil_model(&self, t: &Theta, f: &[f64]) -> Vec<C> {
        if self.coil_kernel {
            coil_path_smoothed(t, f, self.fs, self.timing, self.df, &self.kernel)
        } else {
            coil_paths(t, f, self.fs, self.timing).0
        }
    }

    fn len(&self) -> usize {
        2 * (self.coil.f.len() + self.base.f.len() + self.current.f.len())
    }

    fn residuals_at(&self, p: &DVector<f64>) -> DVector<f64> {
        let t = self.theta(p);
        let mut r = DVector::zeros(self.len());
        let mut i = 0;
        let mut push = |d: &PathData, model: &[C]| {
            for ((g, m), w) in d.g.iter().zip(model).zip(&d.w) {
                let e = (g - m) * *w;
                r[i] = e.re;
                r[i + 1] = e.im;
                i += 2;
            }
        };
        let acc = self.coil_model(&t, &self.coil.f);
        push(&self.coil, &acc);
        if !self.base.f.is_empty() {
            push(&self.base, &base_path(&t, &self.base.f, self.df, Some(&self.kernel)));
        }
        if !self.current.f.is_empty() {
            let (_, cur) = coil_paths(&t, &self.current.f, self.fs, self.timing);
            push(&self.current, &cur);
        }
        r.map(|v| if v.is_finite() { v } else { 1e150 })
    }

    fn jacobian_at(&self, p: &DVector<f64>) -> DMatrix<f64> {
        let mut j = DMatrix::zeros(self.len(), p.len());
        for c in 0..p.len() {
            let (mut a, mut b) = (p.clone(), p.clone());
            a[c] += JACOBIAN_STEP;
            b[c] -= JACOBIAN_STEP;
            let d = (self.residuals_at(&a) - self.residuals_at(&b)) / (2.0 * JACOBIAN_STEP);
            j.set_column(c, &d);
        }
        j
    }

    fn cost(&self, p: &DVector<f64>) -> f64 {
        self.residuals_at(p).norm_squared()
    }
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Problem {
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

/// Bins of the band.
fn in_band(fr: &Frfs, band: (f64, f64)) -> Vec<usize> {
    (0..fr.freqs_hz.len()).filter(|&k| fr.freqs_hz[k] >= band.0 && fr.freqs_hz[k] <= band.1).collect()
}

/// The multisine's line bins in the band (coil PSD above twice both neighbours': a Hann bin
/// next to a lone line holds a quarter of its power), and whether the excitation is periodic
/// (lines in at least 80 % of the band's thirds).
fn line_bins(fr: &Frfs, band: (f64, f64)) -> (Vec<usize>, bool) {
    let p = &fr.coil_psd;
    let all = in_band(fr, band);
    let lines: Vec<usize> =
        all.iter().copied().filter(|&k| k >= 1 && k + 1 < p.len() && p[k] > 2.0 * p[k - 1].max(p[k + 1])).collect();
    let periodic = lines.len() as f64 >= 0.8 * all.len() as f64 / BIN_STRIDE as f64;
    (lines, periodic)
}

/// Real least squares `min |A x - b|^2` of a few unknowns through the normal equations.
fn small_lstsq(rows: &[(Vec<f64>, f64)], n: usize) -> Option<Vec<f64>> {
    let mut ata = DMatrix::<f64>::zeros(n, n);
    let mut atb = DVector::<f64>::zeros(n);
    for (a, b) in rows {
        for i in 0..n {
            atb[i] += a[i] * b;
            for j in 0..n {
                ata[(i, j)] += a[i] * a[j];
            }
        }
    }
    let x = ata.lu().solve(&atb)?;
    x.iter().all(|v| v.is_finite()).then(|| x.iter().copied().collect())
}

/// Starting `(c, k, alpha?)` by Levy's linearisation (module doc).
fn levy(pr: &Problem) -> Option<(f64, f64, Option<f64>)> {
    let two_pi = 2.0 * std::f64::consts::PI;
    if !pr.base.f.is_empty() {
        // (G - 1)(c s + k) = -G s^2, s = j w: rows for the real and imaginary parts.
        let mut rows = Vec::new();
        for ((f, g), w) in pr.base.f.iter().zip(&pr.base.g).zip(&pr.base.w) {
            let s = C::new(0.0, two_pi * f);
            let (a_c, a_k, rhs) = ((g - 1.0) * s, g - 1.0, -g * s * s);
            let scale = *w / (1.0 + (s * s).norm());
            rows.push((vec![a_c.re * scale, a_k.re * scale], rhs.re * scale));
            rows.push((vec![a_c.im * scale, a_k.im * scale], rhs.im * scale));
        }
        let x = small_lstsq(&rows, 2)?;
        return (x[0] > 0.0 && x[1] > 0.0).then_some((x[0], x[1], None));
    }
    // Coil path below 20 Hz, delay removed: G (s^2 + c s + k) - alpha s^2 = 0.
    let mut rows = Vec::new();
    for ((f, g), w) in pr.coil.f.iter().zip(&pr.coil.g).zip(&pr.coil.w) {
        if *f > 20.0 {
            continue;
        }
        let s = C::new(0.0, two_pi * f);
        let g = g * C::from_polar(1.0, two_pi * f / pr.fs * pr.timing.delay_samples());
        let (a_c, a_k, a_a, rhs) = (g * s, g, -(s * s), -g * s * s);
        let scale = *w / (1.0 + (s * s).norm());
        rows.push((vec![a_c.re * scale, a_k.re * scale, a_a.re * scale], rhs.re * scale));
        rows.push((vec![a_c.im * scale, a_k.im * scale, a_a.im * scale], rhs.im * scale));
    }
    let x = small_lstsq(&rows, 3)?;
    (x[0] > 0.0 && x[1] > 0.0 && x[2] > 0.0).then_some((x[0], x[1], Some(x[2])))
}

/// The weighted least-squares factor of a path linear in one parameter: `sum w^2 conj(h) g /
/// sum w^2 |h|^2`.
fn linear_scale(d: &PathData, h: &[C]) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for ((g, h), w) in d.g.iter().zip(h).zip(&d.w) {
        num += w * w * (h.conj() * g).re;
        den += w * w * h.norm_sqr();
    }
    num / den
}

/// The coil path on `coil_bins` and (with the base as input) the base path on every third bin
/// of the band: the bins and weights the fit uses.
pub(super) fn measured_paths(
    fr: &Frfs,
    coil_bins: &[usize],
    band: (f64, f64),
    base_input: bool,
) -> (PathData, PathData) {
    let stride: Vec<usize> = in_band(fr, band).into_iter().step_by(BIN_STRIDE).collect();
    let coil = PathData::collect(fr, coil_bins, |k| fr.coil(k), &fr.coil_var);
    let base =
        if base_input { PathData::collect(fr, &stride, |k| fr.base(k), &fr.base_var) } else { PathData::default() };
    (coil, base)
}

/// Fit the FRFs (see the module doc).
pub fn fit(fr: &Frfs, opts: &FitOptions) -> Result<FitResult, IdentifyError> {
    let band = opts.band_hz;
    let with_r = !fr.current_re.is_empty();
    let (lines, periodic) = line_bins(fr, band);
    let stride: Vec<usize> = in_band(fr, band).into_iter().step_by(BIN_STRIDE).collect();
    let coil_bins = if periodic { &lines } else { &stride };
    let (coil, base) = measured_paths(fr, coil_bins, band, opts.base_input);
    let current =
        if with_r { PathData::collect(fr, coil_bins, |k| fr.current(k), &fr.current_var) } else { PathData::default() };
    let n_params = if with_r { 5 } else { 4 };
    if coil.f.len() < 2 * (n_params + opts.counter_emf as usize) {
        return Err(IdentifyError::new(format!(
            "{} usable bins of the coil path in {}-{} Hz: too few to fit {n_params} parameters (is the coil excited there?)",
            coil.f.len(),
            band.0,
            band.1
        ))
        .in_band(band));
    }
    if opts.counter_emf && !opts.base_input && !with_r {
        // Its rational function has four ratios for five parameters: `e` and `c` enter it
        // only through `c + k tau + e` and `1 + c tau`, whose common scale `alpha` absorbs.
        return Err(IdentifyError::new(
            "--counter-emf with the coil path alone and no coil current: that path cannot tell a counter-EMF from the \
             damping C0 (both enter its one denominator); record the coil current (coil_a) or fit with the base as input",
        ));
    }
    // The physical mapping first: refuse an undetermined set of knowns before any work.
    let mapping = Mapping::new(&opts.known, with_r, opts.counter_emf)?;
    let mut pr = Problem {
        coil,
        base,
        current,
        fs: fr.rate_hz,
        df: fr.resolution_hz,
        timing: opts.timing,
        kernel: HannKernel::new(),
        coil_kernel: !periodic,
        with_r,
        with_e: false,
        p: DVector::zeros(n_params),
    };
    let (c0, k0, _) = levy(&pr).ok_or_else(|| {
        IdentifyError::new(format!(
            "no starting values: the FRFs in {}-{} Hz do not look like a damped resonance (check the columns' signs and units)",
            band.0, band.1
        ))
        .in_band(band)
    })?;
    // tau on a grid (0.1 ms .. 0.1 s), alpha and 1/R solved at each point.
    let mut best = (f64::INFINITY, DVector::zeros(n_params));
    for i in 0..=60 {
        let tau = 1e-4 * 10f64.powf(i as f64 / 20.0);
        let t1 = Theta { k: k0, c: c0, alpha: 1.0, tau, r: with_r.then_some(1.0), e: 0.0 };
        let acc = pr.coil_model(&t1, &pr.coil.f);
        let alpha = linear_scale(&pr.coil, &acc);
        if !(alpha.is_finite() && alpha > 0.0) {
            continue;
        }
        let mut p = DVector::from_vec(vec![k0.ln(), c0.ln(), alpha.ln(), tau.ln()]);
        if with_r {
            let (_, cur_f) = coil_paths(&t1, &pr.current.f, pr.fs, pr.timing);
            let g = linear_scale(&pr.current, &cur_f);
            if !(g.is_finite() && g > 0.0) {
                continue;
            }
            p = p.push((1.0 / g).ln());
        }
        let cost = pr.cost(&p);
        if cost < best.0 {
            best = (cost, p);
        }
    }
    if !best.0.is_finite() {
        return Err(IdentifyError::new("no starting values for the coil path (alpha, tau)").in_band(band));
    }
    pr.p = best.1;
    let (mut pr, mut report) = minimize(pr, band)?;
    let mut counter_emf = None;
    if opts.counter_emf {
        // From the paper's model's solution, its damping split between `C0` and the
        // counter-EMF at a few shares (the two are alike below `1 / tau`), the best start.
        let without = pr.cost(&pr.p);
        let base = pr.p.clone();
        pr.with_e = true;
        let mut best = (f64::INFINITY, base.clone().push(0.0));
        for share in [0.05, 0.15, 0.3, 0.5, 0.7] {
            let c = base[1].exp();
            let mut p = base.clone().push((share * c).ln());
            p[1] = ((1.0 - share) * c).ln();
            let cost = pr.cost(&p);
            if cost < best.0 {
                best = (cost, p);
            }
        }
        pr.p = best.1;
        (pr, report) = minimize(pr, band)?;
        let with = pr.cost(&pr.p);
        let dof = pr.len().saturating_sub(pr.p.len()).max(1);
        let delta = (without - with) / (with / dof as f64);
        let shown = delta > COUNTER_EMF_CHI2;
        counter_emf = Some(CounterEmf { delta_chi2: delta, shown, without_chi2: without });
        if !shown {
            // Not in the record: then it fixes no scale either, and the knowns given for it are
            // one short of the paper's model's.
            let paper = Mapping::new(&Known::default(), with_r, false).err().map(|e| e.message).unwrap_or_default();
            return Err(IdentifyError::new(format!(
                "the record does not show a counter-EMF (delta chi2 {delta:.2} < {COUNTER_EMF_CHI2:.2}, the 95 % point), \
                 so it does not fix the scale it would: fit without --counter-emf ({})",
                paper.split(": give").next().unwrap_or(&paper)
            ))
            .in_band(band));
        }
    }
    let n_params = pr.p.len();
    let p = pr.p.clone();
    let r = pr.residuals_at(&p);
    let chi2 = r.norm_squared();
    let m = r.len();
    let dof = m.saturating_sub(n_params).max(1);
    let s2 = chi2 / dof as f64;
    let j = pr.jacobian_at(&p);
    let jtj = j.transpose() * &j;
    let cov = jtj.try_inverse().ok_or_else(|| {
        IdentifyError::new(if pr.with_e {
            "the fit's information matrix is singular: a parameter (the counter-EMF, if the record does not show it) \
             is not determined by the band"
        } else {
            "the fit's information matrix is singular: a parameter is not determined by the band"
        })
        .in_band(band)
    })? * s2;
    let theta = pr.theta(&p);
    let params = mapping.rows(&p, &cov);
    let bands = band_quality(&pr, &theta, band);
    Ok(FitResult {
        k: theta.k,
        c: theta.c,
        alpha: theta.alpha,
        tau: theta.tau,
        params,
        bands,
        coil_bins: pr.coil.bins.clone(),
        periodic,
        chi2,
        dof,
        residual_variance: s2,
        evaluations: report.evaluations,
        termination: report.termination,
        determines: mapping.determines,
        e: theta.e,
        counter_emf,
    })
}

/// How a solve ended: evaluations and the solver's termination.
struct Solved {
    evaluations: usize,
    termination: String,
}

/// The Levenberg-Marquardt solve from `pr.p`; an error if it does not converge.
fn minimize(pr: Problem, band: (f64, f64)) -> Result<(Problem, Solved), IdentifyError> {
    let (pr, report) = LevenbergMarquardt::new().with_patience(200).minimize(pr);
    if !report.termination.was_successful() {
        return Err(IdentifyError::new(format!(
            "the fit did not converge ({:?} after {} evaluations)",
            report.termination, report.number_of_evaluations
        ))
        .in_band(band));
    }
    let solved = Solved { evaluations: report.number_of_evaluations, termination: format!("{:?}", report.termination) };
    Ok((pr, solved))
}

/// The log-linear map from the fitted logarithms and the knowns to the six parameters.
struct Mapping {
    /// `u = inv * (rhs)`, `u = ln [M, R, KE, L, K, C0]`.
    inv: SMatrix<f64, 6, 6>,
    /// Known values in their rows (after the fitted rows).
    known: Vec<(usize, f64)>,
    /// Columns of `u` given, with their values (reported exactly, not through `exp(ln v)`).
    given_cols: Vec<(usize, f64)>,
    n_fit: usize,
    /// With the counter-EMF: its damping `KE^2 / R` is a seventh row.
    with_e: bool,
    determines: String,
}

/// The row of the counter-EMF's damping `KE^2 / R`, N s/m (not a `[plant]` key: the linear
/// model has no counter-EMF, and its `damping_n_s_per_m` carries this on top of `C0`).
pub const COUNTER_EMF_DAMPING: &str = "counter_emf_damping_n_s_per_m";

const NAMES6: [&str; 6] =
    ["mass_kg", "resistance_ohm", "force_constant_n_per_a", "inductance_h", "stiffness_n_per_m", "damping_n_s_per_m"];

impl Mapping {
    fn new(k: &Known, with_r: bool, with_e: bool) -> Result<Self, IdentifyError> {
        // Rows: ln k = K - M; ln c = C0 - M; ln alpha = KE - M - R; ln tau = L - R; [ln R = R];
        // [ln e = 2 KE - M - R].
        let mut rows: Vec<[f64; 6]> = vec![
            [-1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            [-1.0, 0.0, 0.0, 0.0, 0.0, 1.0],
            [-1.0, -1.0, 1.0, 0.0, 0.0, 0.0],
            [0.0, -1.0, 0.0, 1.0, 0.0, 0.0],
        ];
        if with_r {
            rows.push([0.0, 1.0, 0.0, 0.0, 0.0, 0.0]);
        }
        if with_e {
            rows.push([-1.0, -1.0, 2.0, 0.0, 0.0, 0.0]);
        }
        let n_fit = rows.len();
        let mut known = Vec::new();
        let mut given = Vec::new();
        let mut given_cols = Vec::new();
        for (col, v, name) in [
            (0usize, k.mass_kg, "mass_kg"),
            (1, k.resistance_ohm, "resistance_ohm"),
            (2, k.force_constant_n_per_a, "force_constant_n_per_a"),
            (3, k.inductance_h, "inductance_h"),
        ] {
            if let Some(v) = v {
                let mut r = [0.0; 6];
                r[col] = 1.0;
                rows.push(r);
                known.push((rows.len() - 1, v.ln()));
                given.push(name);
                given_cols.push((col, v));
            }
        }
        let what = match (with_r, with_e) {
            (true, false) => {
                "the record (with the coil current) determines K/M, C0/M, KE/M, R and L; \
                 the mass or the force constant must be given"
            }
            (false, false) => {
                "the record (voltage and accelerations) determines K/M, C0/M, KE/(M R) and L/R; \
                 the mass (or the force constant) and one of resistance, force constant or inductance must be given"
            }
            (true, true) => {
                "the record (with the coil current, fitted with the counter-EMF) determines every parameter; \
                 none may be given"
            }
            (false, true) => {
                "the record (voltage and accelerations, fitted with the counter-EMF) determines K/M, C0/M, KE, \
                 M R and L/R; one of mass, resistance or inductance must be given"
            }
        };
        let need = 6 - n_fit;
        if given.len() != need {
            let got = if given.is_empty() { "none".to_string() } else { given.join(", ") };
            return Err(IdentifyError::new(if need == 0 {
                format!("{what}: drop --known, got {} ({got})", given.len())
            } else {
                format!(
                    "{what}: give {need} known parameter{} with --known (e.g. {}), got {} ({got})",
                    if need == 1 { "" } else { "s" },
                    if need == 2 { "mass_kg=72,resistance_ohm=3" } else { "mass_kg=72" },
                    given.len(),
                )
            }));
        }
        let a = SMatrix::<f64, 6, 6>::from_fn(|i, j| rows[i][j]);
        let inv = a.try_inverse().filter(|m| m.iter().all(|v| v.is_finite())).ok_or_else(|| {
            IdentifyError::new(format!(
                "{what}: the known parameters {} fix the same scale; give the mass (or the force constant) and one of \
                 resistance, force constant or inductance",
                given.join(", ")
            ))
        })?;
        let determines = format!("{what}; given: {}", if given.is_empty() { "none".into() } else { given.join(", ") });
        Ok(Self { inv, known, given_cols, n_fit, with_e, determines })
    }

    fn rows(&self, p: &DVector<f64>, cov: &DMatrix<f64>) -> Vec<ParamRow> {
        let mut rhs = SVector::<f64, 6>::zeros();
        for i in 0..self.n_fit {
            rhs[i] = p[i];
        }
        for (row, v) in &self.known {
            rhs[*row] = *v;
        }
        let u = self.inv * rhs;
        let variance = |g: &dyn Fn(usize) -> f64| {
            let mut var = 0.0;
            for a in 0..self.n_fit {
                for b in 0..self.n_fit {
                    var += g(a) * cov[(a, b)] * g(b);
                }
            }
            var.max(0.0)
        };
        let mut rows: Vec<ParamRow> = (0..6)
            .map(|i| {
                let given = self.given_cols.iter().find(|(c, _)| *c == i).map(|(_, v)| *v);
                let value = given.unwrap_or_else(|| u[i].exp());
                let std = value * variance(&|a| self.inv[(i, a)]).sqrt();
                let is_known = given.is_some();
                ParamRow {
                    name: NAMES6[i],
                    value,
                    std,
                    ci95: (value - Z95 * std, value + Z95 * std),
                    source: if is_known { "known" } else { "fit" },
                }
            })
            .collect();
        if self.with_e {
            // ln (KE^2 / R) = 2 u_KE - u_R.
            let value = (2.0 * u[2] - u[1]).exp();
            let std = value * variance(&|a| 2.0 * self.inv[(2, a)] - self.inv[(1, a)]).sqrt();
            rows.push(ParamRow {
                name: COUNTER_EMF_DAMPING,
                value,
                std,
                ci95: (value - Z95 * std, value + Z95 * std),
                source: "fit",
            });
        }
        rows
    }
}

/// Octave bands from the band's bottom.
pub fn octave_bands(band: (f64, f64)) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut lo = band.0;
    while lo < band.1 * (1.0 - 1e-9) {
        let hi = (2.0 * lo).min(band.1);
        // A last sliver under a third of an octave joins the band before it.
        if band.1 / hi < 2f64.powf(1.0 / 3.0) && hi < band.1 {
            out.push((lo, band.1));
            break;
        }
        out.push((lo, hi));
        lo = hi;
    }
    out
}

fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn band_quality(pr: &Problem, t: &Theta, band: (f64, f64)) -> Vec<BandQuality> {
    let mut paths: Vec<(&'static str, &PathData, Vec<C>)> = vec![("coil", &pr.coil, pr.coil_model(t, &pr.coil.f))];
    if !pr.base.f.is_empty() {
        paths.push(("base", &pr.base, base_path(t, &pr.base.f, pr.df, Some(&pr.kernel))));
    }
    if !pr.current.f.is_empty() {
        paths.push(("current", &pr.current, coil_paths(t, &pr.current.f, pr.fs, pr.timing).1));
    }
    paths.into_iter().flat_map(|(name, d, model)| path_quality(name, d, &model, band)).collect()
}

/// Whether a band's `chi^2 / dof` over `dof` residuals exceeds [`MISFIT_CHI2`] and its own
/// scatter `1 + 5 sqrt(2 / dof)` (module doc).
pub fn is_misfit(chi2_per_dof: f64, dof: usize) -> bool {
    chi2_per_dof > MISFIT_CHI2 && chi2_per_dof > 1.0 + 5.0 * (2.0 / dof as f64).sqrt()
}

/// The quality per octave of `model` against the measured path `d`.
pub(super) fn path_quality(name: &'static str, d: &PathData, model: &[C], band: (f64, f64)) -> Vec<BandQuality> {
    let mut out = Vec::new();
    for (lo, hi) in octave_bands(band) {
        let inb = |x: f64| (x >= lo && x < hi) || (hi == band.1 && x == hi);
        let (mut num, mut den, mut chi2, mut n, mut coh) = (0.0, 0.0, 0.0, 0usize, Vec::new());
        for (i, m) in model.iter().enumerate() {
            if !inb(d.f[i]) {
                continue;
            }
            let g2 = if d.coh[i].is_finite() { d.coh[i] } else { 0.0 };
            num += g2 * (d.g[i] - m).norm_sqr();
            den += g2 * d.g[i].norm_sqr();
            chi2 += ((d.g[i] - m) * d.w[i]).norm_sqr();
            n += 2;
            coh.push(d.coh[i]);
        }
        if n == 0 {
            continue;
        }
        let x = chi2 / n as f64;
        out.push(BandQuality {
            path: name,
            band_hz: (lo, hi),
            error: (num / den).sqrt(),
            chi2_per_dof: x,
            dof: n,
            coherence: median(coh),
            misfit: is_misfit(x, n),
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn knowns_are_parsed_and_checked() {
        let k = Known::parse("mass_kg=72, resistance_ohm=3").unwrap();
        assert_eq!(k.mass_kg, Some(72.0));
        assert_eq!(k.resistance_ohm, Some(3.0));
        assert!(Known::parse("mass=72").unwrap_err().to_string().contains("unknown parameter `mass`"));
        assert!(Known::parse("mass_kg=-1").unwrap_err().to_string().contains("> 0"));
        // Without current two knowns are needed, and R with L fix the same scale.
        let e = Mapping::new(&Known::parse("mass_kg=72").unwrap(), false, false).err().unwrap().to_string();
        assert!(e.contains("give 2 known parameters"), "{e}");
        let e = Mapping::new(&Known::parse("resistance_ohm=3,inductance_h=0.006").unwrap(), false, false)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("fix the same scale"), "{e}");
        assert!(Mapping::new(&Known::parse("mass_kg=72").unwrap(), true, false).is_ok());
        assert!(
            Mapping::new(&Known::parse("force_constant_n_per_a=25,inductance_h=0.006").unwrap(), false, false).is_ok()
        );
        // The counter-EMF fixes one scale: one known without the current, none with it; KE
        // alone is what the counter-EMF already fixes.
        for known in ["mass_kg=72", "resistance_ohm=3", "inductance_h=0.006"] {
            assert!(Mapping::new(&Known::parse(known).unwrap(), false, true).is_ok(), "{known}");
        }
        let e = Mapping::new(&Known::parse("force_constant_n_per_a=25").unwrap(), false, true).err().unwrap();
        assert!(e.to_string().contains("fix the same scale"), "{e}");
        assert!(Mapping::new(&Known::default(), true, true).is_ok());
        let e = Mapping::new(&Known::parse("mass_kg=72").unwrap(), true, true).err().unwrap().to_string();
        assert!(e.contains("none may be given: drop --known, got 1 (mass_kg)"), "{e}");
    }

    #[test]
    fn octaves_cover_the_band() {
        assert_eq!(octave_bands((1.0, 8.0)), vec![(1.0, 2.0), (2.0, 4.0), (4.0, 8.0)]);
        // 1..150: 64..128 then 128..150 is under a third of an octave: joined.
        let b = octave_bands((1.0, 150.0));
        assert_eq!(*b.last().unwrap(), (64.0, 150.0));
    }
}
