//! From a record to a model: the nonparametric FRFs of both paths, the physical parameters
//! with 95 % intervals, the fit's quality per band, and the `[plant]` every command accepts.
//!
//! # Design
//! One function, [`identify`], for the CLI (`havis identify --record FILE`) and Python
//! (`havis.identify(...)`): [`record::Channels`] in (read from a CSV by [`record::read_csv`],
//! or arrays), an [`Identification`] out. The steps, each refusing bad input with the file,
//! column or band it concerns, before anything is written:
//! 1. [`record::Channels::check`]: finite, same lengths, no channel at its converter's full
//!    scale (clipped);
//! 2. [`frf::estimate`]: two-input H1 (instrumental variables when the excitation is
//!    recorded) with coherence and variance per bin; too short a record for
//!    [`frf::MIN_AVERAGES`] averages at the band's resolution is refused;
//! 3. the band checks: an octave of the band where the coil path's estimate is noise
//!    (median `|G|^2 / var` below [`MIN_SNR`]) is refused (no excitation there); an octave of
//!    low coherence (median below [`LOW_COHERENCE`]) is a warning;
//! 4. [`fit::fit`]: weighted least squares of the model of [`model`], intervals, per-band
//!    quality and the model-order flag;
//! 5. [`rational`]: a rational transfer function of stated order on each path, beside the
//!    physical fit: where that flags a band, the poles of the mode it lacks;
//! 6. [`Identification::plant`]: the `[plant]` section, the fitted values in the scenario's
//!    parameterisation (`K` through the spring volume, the geometry kept).
//!
//! [`write_outputs`] writes `identify.toml`, `identify.json` and `identify.png` through
//! partial files renamed at the end, so a failure leaves none of them.
//!
//! [`plan`] is the experiment that produces such a record.

pub mod fit;
pub mod formats;
pub mod frf;
pub mod model;
pub mod plan;
pub mod plot;
pub mod rational;
pub mod record;

use std::fmt;
use std::path::{Path, PathBuf};

use havis_core::params::PlantParams;
use realfft::num_complex::Complex;

use crate::config::{Plant, PlantModel, Scenario};
use crate::output::{OutputFiles, RunStatus};

pub use fit::{FitResult, Known};
pub use frf::Frfs;
pub use model::VoltageTiming;
pub use rational::RationalFit;
pub use record::{Channels, Columns, FullScale};

/// Below this median `|G|^2 / var` over an octave (a relative standard deviation above 50 %
/// per bin) the coil path carries no information there: no excitation in that band.
pub const MIN_SNR: f64 = 4.0;
/// Below this median multiple coherence an octave is reported as a warning.
pub const LOW_COHERENCE: f64 = 0.5;

/// A refused record or fit: what, and where (file, column, band).
#[derive(Clone, Debug, PartialEq)]
pub struct IdentifyError {
    /// The message (names the file, column or band where there is one).
    pub message: String,
    /// The record file.
    pub file: Option<String>,
    /// The column.
    pub column: Option<String>,
    /// The band, Hz.
    pub band_hz: Option<(f64, f64)>,
}

impl IdentifyError {
    /// A message.
    pub fn new(message: impl Into<String>) -> Self {
        Self { message: message.into(), file: None, column: None, band_hz: None }
    }
    /// With the file.
    pub fn in_file(mut self, f: &str) -> Self {
        self.file = Some(f.into());
        self
    }
    /// With the column.
    pub fn in_column(mut self, c: &str) -> Self {
        self.column = Some(c.into());
        self
    }
    /// With the band.
    pub fn in_band(mut self, b: (f64, f64)) -> Self {
        self.band_hz = Some(b);
        self
    }
}

impl fmt::Display for IdentifyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)?;
        if let Some(file) = &self.file {
            if !self.message.contains(file.as_str()) {
                write!(f, " (record {file})")?;
            }
        }
        Ok(())
    }
}

impl std::error::Error for IdentifyError {}

/// Settings of an identification.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct IdentifyOptions {
    /// Band fitted, Hz.
    pub band_hz: (f64, f64),
    /// Welch segment (the multisine's period); `None`: [`plan::segment_for`] of the band.
    pub segment_len: Option<usize>,
    /// How the recorded voltage relates to the coil.
    pub timing: VoltageTiming,
    /// Whether the base is the second input (else the coil path alone).
    pub base_input: bool,
    /// Given parameters.
    pub known: Known,
    /// Converter full scales for the clipping check.
    pub full_scale: FullScale,
    /// Mechanical poles of the rational fit (2 for the 1-DOF model, 2 more per mode, up to
    /// [`rational::MAX_ORDER`]); `None`: the smallest order that explains every octave.
    pub rational_order: Option<usize>,
    /// Fit the coil's counter-EMF too and say whether the record shows it
    /// ([`fit::FitOptions::counter_emf`]).
    pub counter_emf: bool,
}

impl Default for IdentifyOptions {
    fn default() -> Self {
        Self {
            band_hz: plan::PlanOptions::default().band_hz,
            segment_len: None,
            timing: VoltageTiming::Command,
            base_input: true,
            known: Known::default(),
            full_scale: FullScale::REFERENCE,
            rational_order: None,
            counter_emf: false,
        }
    }
}

/// The result.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Identification {
    /// Where the record came from (a file name, or `"arrays"`).
    pub source: String,
    /// Samples, rate and duration of the record.
    pub samples: usize,
    /// Sampling rate, Hz.
    pub rate_hz: f64,
    /// Duration, s.
    pub duration_s: f64,
    /// The settings.
    pub options: IdentifyOptions,
    /// The nonparametric FRFs.
    pub frfs: Frfs,
    /// The parametric fit.
    pub fit: FitResult,
    /// The rational fit of each path (coil, then base when it is an input).
    pub rational: Vec<RationalFit>,
    /// Warnings (low coherence, misfit bands).
    pub warnings: Vec<String>,
    /// The identified `[plant]` (model `linear`).
    pub plant: PlantParams,
}

impl Identification {
    /// The fitted FRFs (coil, base) at `f_hz`, as the estimator sees them.
    pub fn model_frfs(&self, f_hz: &[f64]) -> (Vec<Complex<f64>>, Vec<Complex<f64>>) {
        let t = self.fit.theta();
        let k = model::HannKernel::new();
        let c = if self.fit.periodic {
            model::coil_paths(&t, f_hz, self.rate_hz, self.options.timing).0
        } else {
            model::coil_path_smoothed(&t, f_hz, self.rate_hz, self.options.timing, self.frfs.resolution_hz, &k)
        };
        let b = model::base_path(&t, f_hz, self.frfs.resolution_hz, Some(&k));
        (c, b)
    }

    /// The rational fits at `f_hz`, as the estimator sees them: `(path, FRF)` per fit.
    pub fn rational_frfs(&self, f_hz: &[f64]) -> Vec<(&'static str, Vec<Complex<f64>>)> {
        let k = model::HannKernel::new();
        let smoothed = Some((&k, self.frfs.resolution_hz));
        self.rational
            .iter()
            .map(|r| {
                let (timing, kernel) = if r.path == "coil" {
                    (self.options.timing, if self.fit.periodic { None } else { smoothed })
                } else {
                    (VoltageTiming::Sampled, smoothed)
                };
                (r.path, r.frf(f_hz, timing, self.rate_hz, kernel))
            })
            .collect()
    }

    /// The `[plant]` section as TOML, with a header comment saying where it came from.
    pub fn plant_toml(&self) -> Result<String, IdentifyError> {
        #[derive(serde::Serialize)]
        struct File<'a> {
            plant: &'a Plant,
        }
        let plant = Plant { model: PlantModel::Linear, params: self.plant, base: Default::default() };
        let body =
            toml::to_string(&File { plant: &plant }).map_err(|e| IdentifyError::new(format!("identify.toml: {e}")))?;
        let mut head = format!(
            "# Identified by `havis identify` from {} ({:.1} s at {} Hz, band {}-{} Hz).\n# {}.\n",
            self.source,
            self.duration_s,
            self.rate_hz,
            self.options.band_hz.0,
            self.options.band_hz.1,
            self.fit.determines
        );
        head.push_str("# Stiffness K is carried by volume_m3 (the spring geometry of the template kept).\n");
        if let Some(c) = &self.fit.counter_emf {
            head.push_str(&format!(
                "# Fitted with the counter-EMF (delta chi2 {:.2} against the paper's model); damping_n_s_per_m is C0 \
                 plus its damping KE^2/R (the linear model has none).\n",
                c.delta_chi2
            ));
        }
        for p in &self.fit.params {
            head.push_str(&format!(
                "#   {:<24} {:>12.6e}  95 % [{:.6e}, {:.6e}]  ({})\n",
                p.name, p.value, p.ci95.0, p.ci95.1, p.source
            ));
        }
        // The rational fits beside the physical one: comments (no command simulates a
        // rational plant), in full in identify.json.
        for r in &self.rational {
            let roots = |v: &[rational::Root]| {
                v.iter().map(|p| format!("{:.4} Hz ({:.4})", p.frequency_hz, p.damping)).collect::<Vec<_>>().join(", ")
            };
            let coefs = |v: &[f64]| v.iter().map(|c| format!("{c:.6e}")).collect::<Vec<_>>().join(", ");
            head.push_str(&format!(
                "# Rational fit, {} path: {} mechanical poles (degrees {}/{}), {}; in x = s / {:.6e} rad/s, \
                 ascending powers:\n#   num = [{}]\n#   den = [{}]\n#   poles (damping): {}\n#   zeros (damping): {}\n",
                r.path,
                r.order,
                r.num_degree,
                r.den_degree,
                if r.explained { "explains every octave" } else { "does not explain every octave" },
                r.omega_scale_rad_s,
                coefs(&r.num),
                coefs(&r.den),
                roots(&r.poles),
                if r.zeros.is_empty() { "none".into() } else { roots(&r.zeros) }
            ));
        }
        let text = head + &body;
        // Every command reads [plant] through the scenario parser: check that it does.
        Scenario::from_toml(&text, Some("identify.toml"))
            .map_err(|e| IdentifyError::new(format!("identify.toml does not parse back as a scenario: {e}")))?;
        Ok(text)
    }
}

/// The template with the identified values; `K` through `volume_m3`.
fn plant_from(template: &PlantParams, fit: &FitResult) -> Result<PlantParams, IdentifyError> {
    let v = |n: &str| fit.param(n).map(|p| p.value).unwrap_or(f64::NAN);
    let mut p = *template;
    p.mass_kg = v("mass_kg");
    // The linear model has no counter-EMF: below `1 / tau` it is a damping `KE^2 / R`, which
    // the `[plant]` carries on top of `C0` (as the fit without it does).
    p.damping_n_s_per_m = v("damping_n_s_per_m") + fit.param(fit::COUNTER_EMF_DAMPING).map_or(0.0, |r| r.value);
    p.force_constant_n_per_a = v("force_constant_n_per_a");
    p.resistance_ohm = v("resistance_ohm");
    p.inductance_h = v("inductance_h");
    let k = v("stiffness_n_per_m");
    let a = p.equivalent_area_m2();
    let air = k - p.bellows_stiffness_n_per_m - p.actuator_stiffness_n_per_m;
    if air > 0.0 {
        p.volume_m3 = p.pressure_pa * a * p.heat_ratio * a / air;
    } else {
        // Stiffer parts alone exceed K: carry it in the bellows with the air term kept.
        p.bellows_stiffness_n_per_m =
            k - p.actuator_stiffness_n_per_m - (p.air_stiffness_n_per_m() - p.bellows_stiffness_n_per_m);
    }
    p.validate().map_err(|e| IdentifyError::new(format!("the identified plant is not valid: plant.{e}")))?;
    Ok(p)
}

/// Identify a record (see the module doc). `source` names it in messages; `template` gives
/// the parameters a record does not determine (geometry, voltage limit).
pub fn identify(
    ch: &Channels,
    source: &str,
    opts: &IdentifyOptions,
    template: &PlantParams,
) -> Result<Identification, IdentifyError> {
    let tag = |e: IdentifyError| if e.file.is_none() { e.in_file(source) } else { e };
    ch.check(source, &opts.full_scale).map_err(tag)?;
    let (lo, hi) = opts.band_hz;
    if !(lo > 0.0 && hi > lo && hi <= 0.45 * ch.rate_hz) {
        return Err(tag(IdentifyError::new(format!(
            "record {source}: band {lo}-{hi} Hz must satisfy 0 < lo < hi <= 0.45 fs = {} Hz",
            0.45 * ch.rate_hz
        ))
        .in_band((lo, hi))));
    }
    if let Some(o) = opts.rational_order {
        if !(2..=rational::MAX_ORDER).contains(&o) {
            return Err(tag(IdentifyError::new(format!(
                "rational_order (--rational-order) = {o}: must be in 2..={} (mechanical poles: 2 for the 1-DOF model, \
                 2 more per mode)",
                rational::MAX_ORDER
            ))));
        }
    }
    let n = opts.segment_len.unwrap_or_else(|| plan::segment_for(ch.rate_hz, lo));
    let frfs = frf::estimate(ch, n, opts.base_input).map_err(|e| {
        tag(IdentifyError { message: format!("record {source}: {} for the band from {lo} Hz", e.message), ..e }
            .in_band((lo, hi)))
    })?;
    let mut warnings = Vec::new();
    for (b_lo, b_hi) in fit::octave_bands((lo, hi)) {
        let ks: Vec<usize> =
            (0..frfs.freqs_hz.len()).filter(|&k| frfs.freqs_hz[k] >= b_lo && frfs.freqs_hz[k] <= b_hi).collect();
        if ks.is_empty() {
            continue;
        }
        let snr: Vec<f64> = ks.iter().map(|&k| frfs.coil(k).norm_sqr() / frfs.coil_var[k]).collect();
        let coh: Vec<f64> = ks.iter().map(|&k| frfs.coherence[k]).collect();
        let (snr, coh) = (fit_median(snr), fit_median(coh));
        if snr.is_nan() || snr < MIN_SNR {
            return Err(tag(IdentifyError::new(format!(
                "record {source}, column coil_v: no excitation in {b_lo:.3}-{b_hi:.3} Hz (median |G|^2/var {snr:.3} < {MIN_SNR}): \
                 the coil path there is noise (no excitation, or the base moves with the coil); excite the band or narrow --band"
            ))
            .in_column("coil_v")
            .in_band((b_lo, b_hi))));
        }
        if coh < LOW_COHERENCE {
            warnings.push(format!(
                "{b_lo:.3}-{b_hi:.3} Hz: low coherence (median {coh:.3} < {LOW_COHERENCE}): noise or non-linearity; \
                 the estimate there is weighted down"
            ));
        }
    }
    let fit = fit::fit(
        &frfs,
        &fit::FitOptions {
            band_hz: (lo, hi),
            timing: opts.timing,
            base_input: opts.base_input,
            known: opts.known,
            counter_emf: opts.counter_emf,
        },
    )
    .map_err(tag)?;
    for b in fit.bands.iter().filter(|b| b.misfit) {
        warnings.push(format!(
            "{} path {:.3}-{:.3} Hz: the 1-DOF model does not explain the record (chi2/dof {:.1}, coherence-weighted error {:.2} %): \
             a mode the model lacks",
            b.path,
            b.band_hz.0,
            b.band_hz.1,
            b.chi2_per_dof,
            100.0 * b.error
        ));
    }
    let rational = rational_fits(&frfs, &fit, opts);
    for r in &rational {
        if !fit.bands.iter().any(|b| b.misfit && b.path == r.path) {
            continue;
        }
        let worst = r.bands.iter().map(|b| b.chi2_per_dof).fold(0.0, f64::max);
        let poles: Vec<String> =
            r.poles.iter().map(|p| format!("{:.3} Hz (damping {:.3})", p.frequency_hz, p.damping)).collect();
        warnings.push(format!(
            "{} path: a rational fit of {} mechanical poles (degrees {}/{}) {} (worst octave chi2/dof {worst:.2}); \
             its poles: {}",
            r.path,
            r.order,
            r.num_degree,
            r.den_degree,
            if r.explained { "explains every octave" } else { "does not explain every octave either" },
            poles.join(", ")
        ));
    }
    let plant = plant_from(template, &fit).map_err(tag)?;
    Ok(Identification {
        source: source.to_string(),
        samples: ch.len(),
        rate_hz: ch.rate_hz,
        duration_s: ch.duration_s(),
        options: opts.clone(),
        frfs,
        fit,
        rational,
        warnings,
        plant,
    })
}

/// The rational fits of the paths the physical fit used, on its bins and weights.
fn rational_fits(frfs: &Frfs, fit: &FitResult, opts: &IdentifyOptions) -> Vec<RationalFit> {
    let (coil, base) = fit::measured_paths(frfs, &fit.coil_bins, opts.band_hz, opts.base_input);
    let kernel = model::HannKernel::new();
    let smoothed = Some((&kernel, frfs.resolution_hz));
    let mut specs = vec![rational::PathSpec {
        name: "coil",
        data: &coil,
        timing: opts.timing,
        fs: frfs.rate_hz,
        kernel: if fit.periodic { None } else { smoothed },
        extra_poles: 1,
    }];
    if opts.base_input {
        specs.push(rational::PathSpec {
            name: "base",
            data: &base,
            timing: VoltageTiming::Sampled,
            fs: frfs.rate_hz,
            kernel: smoothed,
            extra_poles: 0,
        });
    }
    specs.iter().filter_map(|s| rational::fit_path(s, opts.band_hz, opts.rational_order)).collect()
}

fn fit_median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// The names `write_outputs` writes.
pub const OUTPUT_NAMES: [&str; 3] = ["identify.toml", "identify.json", "identify.png"];

/// Write `identify.{toml,json,png}` into `dir` (partial files renamed at the end: on any
/// error none of the three is left). Returns the paths.
pub fn write_outputs(dir: &Path, id: &Identification) -> Result<Vec<PathBuf>, IdentifyError> {
    let io = |e: crate::output::OutputError| IdentifyError::new(e.to_string());
    let files = OutputFiles::prepare(dir, &OUTPUT_NAMES).map_err(io)?;
    let toml_text = id.plant_toml()?;
    let write = |name: &str, bytes: &[u8]| {
        std::fs::write(files.partial(name), bytes).map_err(|e| IdentifyError::new(format!("cannot write {name}: {e}")))
    };
    let result = (|| {
        write("identify.toml", toml_text.as_bytes())?;
        let json = serde_json::to_string_pretty(id).map_err(|e| IdentifyError::new(format!("identify.json: {e}")))?;
        write("identify.json", json.as_bytes())?;
        plot::identify_png(&files.partial("identify.png"), id).map_err(|e| IdentifyError::new(e.to_string()))?;
        Ok(())
    })();
    match result {
        Ok(()) => files.finish(&RunStatus::complete()).map_err(io),
        Err(e) => {
            for n in OUTPUT_NAMES {
                let _ = std::fs::remove_file(files.partial(n));
            }
            Err(e)
        }
    }
}
