//! Online estimate of the base feedforward gains from the coil voltage and the two
//! accelerations: the indirect adaptation of the default hybrid.
//!
//! # Design
//! The payload's equation with the coil's electrical state (counter-EMF neglected, as the
//! paper's model), solved for the coil voltage, with `y = x1 - x0` and `r = a1 - a0`:
//!
//! `v = (L s + R)(M s^2 x1 + C0 s y + K y) / KE = m1 j1 + m2 a1 + Kab r + Kvb y' + Kpb y`,
//!
//! `m1 = L M / KE`, `m2 = R M / KE`, and `Kab = C0 L / KE`, `Kvb = (C0 R + L K) / KE`,
//! `Kpb = K R / KE`: the very base gains that null eq. (24)'s numerator. So the gains a base
//! feedforward needs are the coefficients of a linear regression of the applied voltage on the
//! measured relative motion, whatever the payload's mass (which only enters through `a1`, small
//! once the payload is isolated). This module estimates their relative deviations
//! `delta_j = K_j / K_j,model - 1` from the model's gains, once per window:
//!
//! - **Signals**, volts, once per period after the command left: the applied voltage is the
//!   command of [`COMMAND_DELAY_SAMPLES`](crate::controller::hybrid::COMMAND_DELAY_SAMPLES)
//!   before, held: its band-limited value at the sample instant is the commands' linear-phase
//!   interpolation at `k - 1.5` with the hold's `sinc` (`(13 (u1 + u2) - (u0 + u3)) / 24`,
//!   exact to fourth order in `w T`), each command as the DAC puts it out (on its grid,
//!   [`FeedforwardEstimator::set_dac`]: the quantisation error drives the payload, and
//!   regressed on the command it reads as a change of `Kab`). The accelerations are the raw
//!   samples.
//! - **Filters**: every signal passes the same band `F = HP^3 LP^2` (first-order bilinear
//!   sections, high-pass at `band_low_hz`, low-pass at `band_high_hz`); the velocity and the
//!   displacement of `r` are `F / s` and `F / s^2` with the integrations taken inside the band
//!   (`HP / s` is a leaky integrator), so an offset of either accelerometer never reaches a
//!   regressor (`F / s^2` still has one zero at DC), and the equation holds between the
//!   filtered signals as between the raw ones, but for two terms of second order in `w T`
//!   (2e-3 at 50 Hz): the bilinear map's warping of `s` by `(w T)^2 / 12` in each integration,
//!   and the held voltage's images' `-(T^2 / 12) v''` (below). For the velocity the two
//!   cancel; the displacement regressor is corrected by `-(T^2 / 12) F r`, the acceleration
//!   regressor by `+(T^2 / 12) F r''` (left in, they biased `Kab` by 1.7e-3 under a flat
//!   floor).
//! - **The held voltage's images**: sampled back, the hold's spectrum above Nyquist adds, to
//!   first order, a gain, a lead and an integral of the voltage to its effect
//!   ([`alias_correction`]); the gain and the lead are applied with the model's values, the
//!   integral (dominant at the lowest frequencies) is a regressor of its own.
//! - **Least squares**: six regressors, volts: `K_j,model F_j r` for the three gains, the
//!   images' integral, and the payload's own terms `m1 j1` and `m2 a1` (nuisance parameters,
//!   each its own: one term with the model's `L / R` biased the gains on a plant whose coil
//!   differs, in proportion to the payload's motion, which is large while the law is still
//!   the model's, so the bias decayed only with the memory); the residual `e` is the filtered
//!   voltage less all six at the model's values, so the solution is the relative deviations. Every
//!   regressor and `e` are split into three bands by the same sections (below, between and
//!   above [`SPLIT_HZ`]); each band accumulates its own `R = sum phi phi^T`, `p = sum phi e` in
//!   blocks of [`BLOCK`] samples (an `f32` sum never runs over more than 64 terms before it is
//!   folded into the window's), the windows into exponentially forgotten totals
//!   (`memory_s`); after every window the bands' totals are added, each divided by its
//!   trace (so a floor whose power falls as f^-2 does not leave the upper bands to the lowest
//!   one's errors), and `(R + Lambda) delta = p` is solved by `LDL^T`. The Tikhonov loading
//!   `Lambda` ([`Loading`]) is `regularisation * trace(R) / 6` on every regressor (uniform: a
//!   direction the floor does not excite stays at the model's value), or set per band and
//!   regressor by who gives that regressor its power (per-regressor, the default: the
//!   uniform share where the sensors' noise does,
//!   [`LOADING_FLOOR`] of it where the floor does, so that a small-scale regressor the floor
//!   drives is not pinned: `Kab`'s, about 1e-2 of the voltage, which the uniform loading
//!   holds near the model on a drifted rig under a falling floor; a window whose
//!   solution puts a gain beyond `max_deviation` takes the uniform solve instead). The
//!   estimate is bounded by `max_deviation`.
//! - **The sensors' noise**: the accelerometers' white noise is in the regressors and, through
//!   the model's terms, in the residual; regressed on itself it would draw every coefficient
//!   the floor leaves unexcited toward a deviation of -1 (errors in variables: under a tone
//!   above 30 Hz, `Kab` and `Kpb` together). Its expected products per period, band and unit
//!   variance are the sums over the impulse response of the loop that carries it: the
//!   estimator's filters alone at construction, the fixed law's closed loop around the model
//!   once the controller gives it ([`FeedforwardEstimator::set_noise_response`]: the command
//!   passes the noise on and moves the payload, and below the suspension's frequency the
//!   products of that motion are as large as the noise's own); at the solve each band's total
//!   has them, times the periods it holds and the noise's variance per sample
//!   ([`FeedforwardEstimator::set_sensor_noise`]), removed from its right-hand side, and a
//!   band whose trace is under [`MIN_BAND_SNR`] times its noise's is left out.
//! - **The solve in stages**: that work is spread over the [`SOLVE_STAGES`] periods after the
//!   window's last one, one band's fold a period, then the solve (per-regressor: and the
//!   choice), while the next window sums its first block (the window's sums are next
//!   written a block later). A period
//!   carries at most one stage, so the worst period costs little more than a block's end.
//!
//! Cost: about 45 first-order sections and 60 multiply-accumulates a period, a block's fold
//! into the window's sums every 64 periods, one stage of the solve in the four periods after
//! every window (the QEMU bench prints the mean and the worst step); no allocation, no panic;
//! a non-finite value restarts the estimate (the caller counts the fault). Units: volts for
//! the signals and the residual, `delta` dimensionless.

use crate::conditioning::Section;
use crate::params::{in_range, ParamError};

/// Number of estimated gains: `[Kab, Kvb, Kpb]`.
pub const GAINS: usize = 3;

/// Names of the estimated gains, in order (logs, tests).
pub const GAIN_NAMES: [&str; GAINS] = ["Kab", "Kvb", "Kpb"];

/// Bands of the normalised least squares: below [`SPLIT_HZ`]`[0]`, between, above `[1]`.
pub const BANDS: usize = 3;

/// Corners of the band split, Hz: the floors' 1-3 Hz band, where a falling spectrum puts most
/// of its power, from the 3-10 and 10-30 Hz bands and those from the top.
pub const SPLIT_HZ: [f64; 2] = [4.0, 16.0];

/// A band enters the solve only where its regressors' power is at least this multiple of
/// what the sensors' noise alone gives them. Where a floor leaves a band to the noise (a tone
/// at 40 Hz leaves the two bands below 16 Hz with the noise of the integrated regressors,
/// strongest at the band's low corner), the noise regressed on itself would draw every
/// coefficient that the signal does not fix toward zero, a relative deviation of -1 (errors in
/// variables). Removing the noise's expected products takes the bias out of the mean; what
/// stays is their scatter over the memory, a few percent of the noise's power, which a band
/// near the limit passes on to the directions it leaves unexcited: the ratio keeps that under
/// the signal's own information by more than an order of magnitude (the sweeps that chose it
/// are in CHANGELOG.md).
pub const MIN_BAND_SNR: f32 = 30.0;

/// Under [`Loading::PerRegressor`]: the share of the Tikhonov loading
/// (`regularisation * trace_b / 6` per regressor and band) that a regressor keeps where the
/// floor, not the sensors' noise, gives it its power; where the noise gives it all of it, it
/// has the whole loading (in between, `LOADING_FLOOR` plus the noise's share). At the default
/// `regularisation = 1e-4` a regressor the floor drives is loaded with 1.7e-8 of its band's
/// trace: under the smallest regressor's power on the reference rig (`Kab`'s, about 1e-4 of
/// the voltage's power at 1e-2 of its amplitude) by more than three orders, so that it no
/// longer biases that gain toward the model. What such a light loading cannot do is hold a
/// direction the floor leaves unexcited: under a pure tone near the base law's in-phase zero
/// (`Kpb = Kab w^2`, 27-43 Hz on the reference plant) with ideal sensors the common scaling of
/// `Kab` and `Kpb` is fixed by nothing but the sums' rounding and runs to the bound; there the
/// solution with a gain beyond `max_deviation` is replaced by the uniform loading's solve.
/// Within the bound a light loading passes on whatever systematic error the regression has
/// to the directions a tone leaves unexcited: the closed loop's noise, the DAC's steps, the
/// second-order terms and an unseen start are removed for that reason (module doc; the
/// values tried are in CHANGELOG.md).
pub const LOADING_FLOOR: f32 = 1.0e-3;

/// Periods of the impulse response over which [`FeedforwardEstimator::set_sensor_noise`]
/// sums the noise products, per `1 / (2 pi band_low_hz)` (the slowest time constant: the
/// high-pass and leaky-integrator sections at the band's low corner, five in cascade for the
/// displacement regressor, whose response `t^4 e^(-w t)` is below 1e-4 of its peak after 20
/// time constants); at most [`NOISE_RESPONSE_MAX`].
pub const NOISE_RESPONSE_TIME_CONSTANTS: f64 = 20.0;

/// Bound on the impulse response's length, periods: 2^18, about 2 s of work at
/// construction on the M4F at the worst (a 0.05 Hz low corner at 20 kHz would need 1.3 M).
pub const NOISE_RESPONSE_MAX: u32 = 1 << 18;

/// Samples per block of the `f32` sums: 64 terms add at most `64 u` of relative error before
/// they are folded into the window's sums.
pub const BLOCK: u32 = 64;

/// Periods over which a finished window's solve is spread, counted from the period after the
/// window's last sample: one per band (its window folded into its total, the total divided by
/// its trace into the combined equations), then the `LDL^T` solve with the per-regressor
/// loading, then the choice: that solution, or (a gain beyond `max_deviation`) a second solve
/// with the uniform loading on top. All of it is about 2 000 instructions on the M4F (QEMU
/// bench), twice the default hybrid's mean period of about 1 000: in one period it would take
/// that period over the 2 500 budget; one stage a period adds at most one band's fold or one
/// solve to a period's cost. The estimate moves `SOLVE_STAGES` periods (2.5 ms at 2 kHz)
/// after the window's end, nothing against a 30 s memory.
pub const SOLVE_STAGES: u32 = BANDS as u32 + 2;

impl Loading {
    /// Periods of the solve under this loading: [`SOLVE_STAGES`], or one fewer under
    /// [`Loading::Uniform`], which has no choice to make (its estimate moves a period earlier).
    pub const fn solve_stages(self) -> u32 {
        match self {
            Loading::Uniform => SOLVE_STAGES - 1,
            Loading::PerRegressor => SOLVE_STAGES,
        }
    }
}

// The stages read a finished window's sums while the next window accumulates its first
// block: the next fold into those sums comes `min(BLOCK, window_samples) >= BLOCK` periods
// after the window's end (`validate` requires a window of at least one block), so the stages
// must end before it.
const _: () = assert!(SOLVE_STAGES < BLOCK);

/// The first-order effect of the held voltage's images on the sampled payload, as a
/// correction of the voltage: `[c0, cd, ci]` with `v_eff = (1 - c0) v - cd v' - ci int v`.
///
/// The sampled response to a held voltage is `sum_n G(j W_n) H(j W_n) / T` over the images
/// `W_n = w + n ws`; for `n != 0`, `G(j W) ~ KE / (L M j W)` (coil and payload inertia) and
/// `H(j W_n) / T ~ w / W_n` times the baseband hold, so the images add
/// `-s KE (T^2 / 12) / (L M)` (the sum of `1 / W_n^2` is `T^2 / 12`) to the baseband's
/// `G(s)`. Moved to the voltage side through `(L s + R)(M s^2 + C0 s + K) / KE`, that is
/// `-(T^2 / 12)(L s + R)(M s^2 + C0 s + K) / (L M s)`: a gain `(R C0 + L K) / (L M)`, a lead
/// `R / L + C0 / M` and an integral `R K / (L M)`, each times `T^2 / 12` (the `s^2` term is the
/// hold's own `(w T)^2 / 12`, left out). On the reference plant at 2 kHz: 1.2e-4, 1.1e-5 s and
/// 0.0128 /s: at 1 Hz the integral is 2e-3 of the voltage in quadrature, enough to bias the
/// velocity gain by about 1 % if it were left out.
pub fn alias_correction(p: &crate::params::PlantParams, fs_hz: f64) -> [f64; 3] {
    reaction_alias_correction(p, 0.0, fs_hz)
}

/// [`alias_correction`] on a loop model: on the 2-DOF rig the actuator's reaction moves the
/// base as well. At the images' frequencies both masses are inertia-bound, so the images of
/// the sampled base acceleration are `-M / Mb` times the payload's, and those of the relative
/// displacement `y` `(1 + M / Mb)` times the payload's: the spring's and the damper's terms
/// of the correction (`C0`, `K`) carry that factor, the payload's own (`R M`) does not:
/// `[c0, cd, ci] = T^2 / 12 [(1 + rho)(R C0 + L K) / (L M), R / L + (1 + rho) C0 / M,
/// (1 + rho) R K / (L M)]`, `rho = M / Mb` (1.8 on the reference rig).
pub fn loop_alias_correction(model: &crate::analysis::digital::LoopPlant, fs_hz: f64) -> [f64; 3] {
    use crate::analysis::digital::LoopPlant;
    match model {
        LoopPlant::OneDof(p) => alias_correction(p, fs_hz),
        LoopPlant::Rig(p, b) => reaction_alias_correction(p, p.mass_kg / b.mass_kg, fs_hz),
    }
}

fn reaction_alias_correction(p: &crate::params::PlantParams, rho: f64, fs_hz: f64) -> [f64; 3] {
    let t2 = 1.0 / (12.0 * fs_hz * fs_hz);
    let (l, r, m) = (p.inductance_h, p.resistance_ohm, p.mass_kg);
    let (k, c0) = (p.stiffness_n_per_m(), p.damping_n_s_per_m);
    let y = 1.0 + rho;
    [t2 * y * (r * c0 + l * k) / (l * m), t2 * (r / l + y * c0 / m), t2 * y * r * k / (l * m)]
}

/// How the least squares is loaded (Tikhonov) toward the model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(rename_all = "kebab-case"))]
pub enum Loading {
    /// `regularisation * trace / 6` on every regressor alike. It holds every direction a
    /// floor leaves unexcited at the model, and pins the regressor with the smallest scale,
    /// `Kab`'s, toward the model under floors whose power falls with frequency (a drifted
    /// plant's `Kab` stays near the model's: on the drifted rig the hybrid ends up to 9x
    /// the oracle at 3-10 Hz).
    Uniform,
    /// Per band and regressor by who gives the regressor its power (the default): the
    /// uniform loading where the sensors' noise does, [`LOADING_FLOOR`] of it where the floor
    /// does; a window whose solution puts a gain beyond `max_deviation` takes the uniform
    /// loading's solve instead. Under broadband floors the gains of a drifted plant come out
    /// free of the pinning; under a single tone at a time (the stepped sine) what the tone
    /// leaves unexcited is held by the sensors' noise in the regressors and by the
    /// estimate's own history.
    #[default]
    PerRegressor,
}

/// Configuration of the estimator.
///
/// With the `serde` feature this is the scenario's `[controller.hybrid.estimator]` table: the
/// field names are the keys, a missing key takes its [`EstimatorConfig::DEFAULT`] value, an
/// unknown key is refused; `noise_rms_mps2` is not a key (it is the sensors'). Ranges are
/// checked by [`EstimatorConfig::validate`], which names a field `estimator.FIELD`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(default, deny_unknown_fields))]
pub struct EstimatorConfig {
    /// High-pass corner of the estimation band (three sections), Hz, `[0.05, 20]`.
    pub band_low_hz: f32,
    /// Low-pass corner of the estimation band (two sections), Hz, `[1, 0.1 fs]`, above
    /// `band_low_hz`.
    pub band_high_hz: f32,
    /// Memory of the estimate (time constant of the forgetting), s, `[0.1, 3600]`.
    pub memory_s: f32,
    /// Period of the solve, s, `[0.01, 10]` (at least one block).
    pub window_s: f32,
    /// Tikhonov weight relative to the mean eigenvalue of `R`, `[0, 1]` (how it is spread:
    /// `loading`).
    pub regularisation: f32,
    /// How the loading is spread over the regressors: [`Loading`].
    pub loading: Loading,
    /// Bound on every relative deviation, `(0, 10]`.
    pub max_deviation: f32,
    /// Each accelerometer's white noise per sample, quantisation included, rms, m/s^2,
    /// `[0, 1e4]`: its expected products are removed from the sums and a band it dominates is
    /// left out ([`MIN_BAND_SNR`]). Set from the sensors the loop runs with
    /// ([`FeedforwardEstimator::set_sensor_noise`]; in a scenario: the sensors', not a key).
    #[cfg_attr(feature = "serde", serde(skip))]
    pub noise_rms_mps2: f32,
}

impl EstimatorConfig {
    /// Defaults.
    /// - `band_low_hz = 1.5`: well above the conditioner's 0.05 Hz corners (their start
    ///   transient does not reach the estimate), and where the images' correction, which grows
    ///   as `1 / f` and is taken with the model's mass and stiffness, is still small.
    /// - `band_high_hz = 35`: inside the 30-50 Hz band, where the bilinear map's
    ///   `(w T)^2 / 12` is 1.2e-3 at the corner and falls as `f^2` below it, so that strong
    ///   tones near the top of the floor band (2.7e-3 at 57 Hz) do not steer the gains.
    /// - `memory_s = 30`: the gains are the plant's, which a floor does not move; the longer
    ///   the memory, the smaller the estimate's own noise against the nominal plant's 1e-4
    ///   mid-band residual.
    /// - `window_s = 0.128`: 256 samples at 2 kHz, four blocks.
    /// - `regularisation = 1e-4`, `loading = PerRegressor`, `max_deviation = 0.9`.
    /// - `noise_rms_mps2`: the reference sensors' (`SensorConfig::REFERENCE`): 1 mm/s^2 of
    ///   white noise and the 16-bit ADC's quantisation over +/- 20 m/s^2
    ///   (`LSB^2 / 12 = 3.1e-8`), `sqrt(1e-6 + 3.1e-8)`, as
    ///   `SensorConfig::accel_noise_rms_mps2` gives it (a test holds the two equal).
    pub const DEFAULT: Self = Self {
        band_low_hz: 1.5,
        band_high_hz: 35.0,
        memory_s: 30.0,
        window_s: 0.128,
        regularisation: 1.0e-4,
        loading: Loading::PerRegressor,
        max_deviation: 0.9,
        noise_rms_mps2: 1.015_403_4e-3,
    };

    /// Validate against the sampling rate; the first bad field is named with its range.
    pub fn validate(&self, fs_hz: f64) -> Result<EstimatorParams, ParamError> {
        in_range("fs_hz", fs_hz, 1.0, 1.0e6, "finite and in [1, 1e6] Hz")?;
        let lo = in_range("estimator.band_low_hz", self.band_low_hz as f64, 0.05, 20.0, "finite and in [0.05, 20] Hz")?;
        let hi = in_range(
            "estimator.band_high_hz",
            self.band_high_hz as f64,
            1.0,
            0.1 * fs_hz,
            "finite and in [1, 0.1 fs] Hz",
        )?;
        if hi <= 2.0 * lo {
            return Err(ParamError {
                field: "estimator.band_high_hz",
                value: hi,
                allowed: "above twice estimator.band_low_hz",
            });
        }
        in_range("estimator.memory_s", self.memory_s as f64, 0.1, 3600.0, "finite and in [0.1, 3600] s")?;
        let window = in_range("estimator.window_s", self.window_s as f64, 0.01, 10.0, "finite and in [0.01, 10] s")?;
        let window_samples = libm::round(window * fs_hz) as u32;
        if window_samples < BLOCK {
            return Err(ParamError {
                field: "estimator.window_s",
                value: window,
                allowed: "at least 64 samples (one block) at the sampling rate",
            });
        }
        in_range("estimator.regularisation", self.regularisation as f64, 0.0, 1.0, "finite and in [0, 1]")?;
        in_range(
            "estimator.max_deviation",
            self.max_deviation as f64,
            f64::MIN_POSITIVE,
            10.0,
            "finite and in (0, 10]",
        )?;
        let noise = in_range(
            "estimator.noise_rms_mps2",
            self.noise_rms_mps2 as f64,
            0.0,
            1.0e4,
            "finite and in [0, 1e4] m/s^2 (the ADC's full-scale range)",
        )?;
        let t = 1.0 / fs_hz;
        let two_pi = 2.0 * core::f64::consts::PI;
        let response = libm::ceil(NOISE_RESPONSE_TIME_CONSTANTS * fs_hz / (two_pi * lo));
        Ok(EstimatorParams {
            noise_var: (noise * noise) as f32,
            noise_response: (response.min(NOISE_RESPONSE_MAX as f64)) as u32,
            high_pass: Section::high_pass(two_pi * lo, t),
            integrator: Section::leaky_integrator(two_pi * lo, t),
            low_pass: Section::leaky_integrator(two_pi * hi, t),
            low_pass_derivative: Section::high_pass(two_pi * hi, t),
            split_low: {
                let w = two_pi * SPLIT_HZ[0];
                let li = Section::leaky_integrator(w, t);
                Section { b0: li.b0 * w as f32, b1: li.b1 * w as f32, a1: li.a1 }
            },
            split_high: Section::high_pass(two_pi * SPLIT_HZ[1], t),
            w_high: (two_pi * hi) as f32,
            images_s2: (t * t / 12.0) as f32,
            window_samples,
            forget: libm::exp(-window / self.memory_s as f64) as f32,
            regularisation: self.regularisation,
            loading: self.loading,
            max_deviation: self.max_deviation,
        })
    }
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// A validated [`EstimatorConfig`]; only [`EstimatorConfig::validate`] makes one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EstimatorParams {
    high_pass: Section,
    /// `1 / (s + w_low)` (the high-pass over `s`).
    integrator: Section,
    /// `1 / (s + w_high)`; times `w_high` the low-pass.
    low_pass: Section,
    /// `s / (s + w_high)`: times `w_high`, `s` times the low-pass.
    low_pass_derivative: Section,
    /// The band split: `w / (s + w)` at `SPLIT_HZ[0]`, `s / (s + w)` at `SPLIT_HZ[1]`.
    split_low: Section,
    split_high: Section,
    w_high: f32,
    /// `T^2 / 12`, s^2: the second-order terms of the images and the bilinear integrations
    /// ([`FeedforwardEstimator::step`]'s regressors).
    images_s2: f32,
    window_samples: u32,
    forget: f32,
    /// `noise_rms_mps2^2`.
    noise_var: f32,
    /// Periods of the noise's impulse response.
    noise_response: u32,
    regularisation: f32,
    loading: Loading,
    max_deviation: f32,
}

/// Number of estimated parameters: the three gains, the images' integral coefficient and the
/// payload's two terms `m1 j1`, `m2 a1`, each its own (a single mass term with the model's
/// `m1 / m2 = L / R` biases the gains on a plant whose coil time constant differs, in
/// proportion to the payload's motion: large while the law is still the model's).
pub const PARAMETERS: usize = GAINS + 3;

/// Symmetric normal equations (full storage, the upper triangle used) and their right-hand
/// side, over [`PARAMETERS`] regressors.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Normal {
    r: [[f32; PARAMETERS]; PARAMETERS],
    p: [f32; PARAMETERS],
}

impl Normal {
    #[inline]
    fn push(&mut self, phi: &[f32; PARAMETERS], e: f32) {
        for i in 0..PARAMETERS {
            for j in i..PARAMETERS {
                self.r[i][j] += phi[i] * phi[j];
            }
            self.p[i] += phi[i] * e;
        }
    }

    /// One period's band signals `[band][signal]` (the residual last) into per-band sums.
    #[inline]
    fn push_bands(sums: &mut [Normal; BANDS], bands: &[[f32; PARAMETERS + 1]; BANDS]) {
        for (acc, b) in sums.iter_mut().zip(bands) {
            let phi: &[f32; PARAMETERS] = b[..PARAMETERS].try_into().unwrap_or(&[0.0; PARAMETERS]);
            acc.push(phi, b[PARAMETERS]);
        }
    }

    /// `self <- self + scale other`.
    fn add_scaled(&mut self, other: &Normal, scale: f32) {
        for i in 0..PARAMETERS {
            for j in i..PARAMETERS {
                self.r[i][j] += scale * other.r[i][j];
            }
            self.p[i] += scale * other.p[i];
        }
    }

    fn fold(&mut self, other: &Normal, keep: f32) {
        for i in 0..PARAMETERS {
            for j in i..PARAMETERS {
                self.r[i][j] = keep * self.r[i][j] + other.r[i][j];
            }
            self.p[i] = keep * self.p[i] + other.p[i];
        }
    }

    /// `(R + rho I)^-1 p` by `LDL^T`, `rho = (regularisation / n + 1e-12) trace` (the
    /// per-regressor loading is in `R` already, [`FeedforwardEstimator::band_equations`]: at
    /// `regularisation = 0` the `1e-12` only keeps a pivot of an unexcited direction off
    /// zero); `None` if a pivot is not positive (nothing excited) or the result is not finite.
    fn solve(&self, regularisation: f32) -> Option<[f32; PARAMETERS]> {
        const N: usize = PARAMETERS;
        let trace: f32 = (0..N).map(|i| self.r[i][i]).sum();
        if !(trace > 0.0 && trace.is_finite()) {
            return None;
        }
        let rho = regularisation * trace * (1.0 / N as f32) + trace * 1.0e-12;
        // L (unit lower, below the diagonal) and D, from the symmetric A = R + rho I.
        let mut l = [[0.0f32; N]; N];
        let mut d = [0.0f32; N];
        for j in 0..N {
            let mut dj = self.r[j][j] + rho;
            for k in 0..j {
                dj -= l[j][k] * l[j][k] * d[k];
            }
            if dj.is_nan() || dj <= 0.0 {
                return None;
            }
            d[j] = dj;
            for i in j + 1..N {
                let mut a = self.r[j][i];
                for k in 0..j {
                    a -= l[i][k] * l[j][k] * d[k];
                }
                l[i][j] = a / dj;
            }
        }
        let mut z = self.p;
        for i in 0..N {
            for k in 0..i {
                z[i] -= l[i][k] * z[k];
            }
        }
        let mut x = [0.0f32; N];
        for i in (0..N).rev() {
            let mut xi = z[i] / d[i];
            for k in i + 1..N {
                xi -= l[k][i] * x[k];
            }
            x[i] = xi;
        }
        x.iter().all(|v| v.is_finite()).then_some(x)
    }
}

/// One acceleration's band-limited motion: `F a`, `F / s a`, `F / s^2 a` from `LP^2 a`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Motion {
    high: [f32; 3],
    velocity: f32,
    displacement: [f32; 2],
}

impl Motion {
    /// `[F a, F / s a, F / s^2 a]` from `a` already low-passed twice.
    #[inline]
    fn step(&mut self, p: &EstimatorParams, low: f32) -> [f32; GAINS] {
        let h1 = p.high_pass.step(&mut self.high[0], low);
        let h2 = p.high_pass.step(&mut self.high[1], h1);
        let a = p.high_pass.step(&mut self.high[2], h2);
        let v = p.integrator.step(&mut self.velocity, h2);
        let i1 = p.integrator.step(&mut self.displacement[0], h1);
        let x = p.integrator.step(&mut self.displacement[1], i1);
        [a, v, x]
    }
}

/// Filter states of the estimator (all `f32`, zero at rest).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct States {
    /// Commands `u[k-1], u[k-2], u[k-3]`.
    commands: [f32; 3],
    v_low: [f32; 2],
    /// The voltage's three high-pass sections and its in-band integral (`F v`, `F / s v`).
    v_high: [f32; 3],
    v_integral: f32,
    v_derivative: f32,
    v_derivative_high: [f32; 3],
    base_low: [f32; 2],
    base: Motion,
    /// The relative motion's second derivative (`s^2` times the two low-pass sections, as
    /// two derivative sections, then the three high-pass ones): the acceleration regressor's
    /// second-order correction.
    base_derivative: [f32; 2],
    base_second_high: [f32; 3],
    mass_low: [f32; 2],
    mass_high: [f32; 3],

    mass_derivative: f32,
    jerk_high: [f32; 3],
}

/// The coil voltages a DAC can put out: the command as the coil gets it is its nearest code
/// (halves away from zero, clamped to the codes), times the volts per code. The quantisation
/// error is the coil's input that the command does not show: in the closed loop the payload
/// answers it and the regressors carry that answer, so that regressed on the command it
/// biased `Kab` by 7e-3 on the nominal plant under a quiet floor with the reference 16-bit
/// DAC (its 0.6 mV steps), and by 1e-4 with a 24-bit one.
#[derive(Clone, Copy, Debug, PartialEq)]
struct DacGrid {
    codes_per_volt: f32,
    volts_per_code: f32,
    min_code: f32,
    max_code: f32,
}

impl DacGrid {
    /// The grid of `sensors`' DAC behind its amplifier.
    fn of(sensors: &crate::sim::SensorConfig) -> Self {
        let volts_per_code = sensors.dac.units_per_lsb() * sensors.amplifier_gain;
        Self {
            codes_per_volt: (1.0 / volts_per_code) as f32,
            volts_per_code: volts_per_code as f32,
            min_code: sensors.dac.min_code() as f32,
            max_code: sensors.dac.max_code() as f32,
        }
    }

    #[inline]
    fn applied(&self, command_v: f32) -> f32 {
        let code = libm::roundf(command_v * self.codes_per_volt).clamp(self.min_code, self.max_code);
        code * self.volts_per_code
    }
}

/// The estimator: filters, sums, and the latest estimate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeedforwardEstimator {
    params: EstimatorParams,
    /// The model's `[Kab, Kvb, Kpb]`, volts per `m/s^2, m/s, m`.
    model: [f32; GAINS],
    /// The model's payload terms `[m1, m2]` (`L M / KE`, `R M / KE`).
    payload: [f32; 2],
    /// [`alias_correction`] of the model.
    alias: [f32; 3],
    /// The DAC's grid the command is put out on ([`FeedforwardEstimator::set_dac`]).
    dac: DacGrid,
    states: States,
    /// The band split of every regressor and the residual: states of the low-pass and the
    /// high-pass section of each of the `PARAMETERS + 1` signals.
    split: [[f32; 4]; PARAMETERS + 1],
    block: [Normal; BANDS],
    window: [Normal; BANDS],
    total: [Normal; BANDS],
    in_block: u32,
    in_window: u32,
    /// The finished window's solve, spread over the periods after its end: 0 idle,
    /// `1..=BANDS` folds band `stage - 1` into its total, `BANDS + 1` solves.
    stage: u8,
    /// The bands' totals, each divided by its trace, summed as the stages fold them.
    combined: Normal,
    /// The sensors' noise products per period, band and unit variance (`new`, then
    /// [`FeedforwardEstimator::set_noise_response`]).
    noise: [Normal; BANDS],
    /// Periods summed in the totals, forgotten as they are.
    count: f32,
    windows: u32,
    deviation: [f32; GAINS],
    /// The window's solution with the per-regressor loading alone, if every gain is within
    /// `max_deviation` (stage `BANDS + 1` to `BANDS + 2`).
    light: Option<[f32; PARAMETERS]>,
}

impl FeedforwardEstimator {
    /// An estimator around the model's base gains `[Kab, Kvb, Kpb]` and payload terms
    /// `[L M / KE, R M / KE]`.
    pub fn new(
        params: EstimatorParams,
        model: [f64; GAINS],
        payload: [f64; 2],
        alias: [f64; 3],
    ) -> Result<Self, ParamError> {
        for (g, name) in model.iter().zip(GAIN_NAMES) {
            in_range(name, *g, f64::MIN_POSITIVE, 1.0e12, "a finite positive model gain")?;
        }
        let mut e = Self {
            params,
            model: model.map(|g| g as f32),
            payload: payload.map(|g| g as f32),
            alias: alias.map(|g| g as f32),
            dac: DacGrid::of(&crate::sim::SensorConfig::REFERENCE),
            states: States::default(),
            split: [[0.0; 4]; PARAMETERS + 1],
            block: [Normal::default(); BANDS],
            window: [Normal::default(); BANDS],
            total: [Normal::default(); BANDS],
            in_block: 0,
            in_window: 0,
            stage: 0,
            combined: Normal::default(),
            noise: [Normal::default(); BANDS],
            count: 0.0,
            windows: 0,
            deviation: [0.0; GAINS],
            light: None,
        };
        e.noise = e.open_loop_noise();
        Ok(e)
    }

    /// The noise products per unit variance with the command independent of the noise (an
    /// impulse on either sensor, no command): the estimator alone.
    fn open_loop_noise(&self) -> [Normal; BANDS] {
        self.noise_normals(self.params.noise_response, |sensor, k| {
            let x = if k == 0 { 1.0 } else { 0.0 };
            if sensor == 0 {
                (x, 0.0, 0.0)
            } else {
                (0.0, x, 0.0)
            }
        })
    }

    /// Periods of the noise's impulse response that [`FeedforwardEstimator::set_noise_response`]
    /// asks for, per sensor.
    pub fn noise_response_periods(&self) -> u32 {
        self.params.noise_response
    }

    /// The noise products from the loop's response to the sensors' noise: `response(sensor,
    /// k)` gives, `k` periods after a unit impulse on sensor `sensor` (0 the base's, 1 the
    /// payload's) at rest, the two measured accelerations (the impulse plus the motion the
    /// loop's own command gave the plant), m/s^2, and the command computed from them, V, for
    /// `k` in `0..noise_response_periods()`, sensor 0 first. In a closed loop the command
    /// carries the noise and moves the payload, so that the measured motion is correlated
    /// with the noise beyond the noise itself; products from the estimator alone
    /// (`new`'s) miss that, and below the suspension's frequency, where the payload follows
    /// the force the law puts out for the noise, the miss is the size of the products.
    pub fn set_noise_response(&mut self, periods: u32, response: impl FnMut(usize, u32) -> (f32, f32, f32)) {
        let n = self.noise_normals(periods.min(NOISE_RESPONSE_MAX), response);
        let finite = n.iter().all(|b| b.r.iter().flatten().chain(&b.p).all(|x| x.is_finite()));
        if finite {
            self.noise = n;
        }
    }

    /// The sensors' white noise per sample, rms, m/s^2 (`SensorConfig::accel_noise_rms_mps2`
    /// of the sensors the loop runs with), in place of the configured one: it scales the noise
    /// products per unit variance.
    pub fn set_sensor_noise(&mut self, noise_rms_mps2: f32) {
        let rms = if noise_rms_mps2.is_finite() { noise_rms_mps2.clamp(0.0, 1.0e4) } else { 0.0 };
        self.params.noise_var = rms * rms;
    }

    /// The DAC (and amplifier) of `sensors` as the one the commands go out through, in place
    /// of the reference sensors': the estimator regresses the voltage the coil gets, the
    /// command on the DAC's grid. A sensor set that does not validate leaves it as it was.
    pub fn set_dac(&mut self, sensors: &crate::sim::SensorConfig) {
        let g = DacGrid::of(sensors);
        if g.codes_per_volt.is_finite() && g.volts_per_code.is_finite() && g.volts_per_code > 0.0 {
            self.dac = g;
        }
    }

    /// The relative deviations of `[Kab, Kvb, Kpb]` from the model's (0 until the first
    /// solve).
    pub fn deviation(&self) -> &[f32; GAINS] {
        &self.deviation
    }

    /// The estimated gains `[Kab, Kvb, Kpb]`.
    pub fn gains(&self) -> [f32; GAINS] {
        core::array::from_fn(|j| self.model[j] * (1.0 + self.deviation[j]))
    }

    /// Windows solved since construction or reset.
    pub fn windows(&self) -> u32 {
        self.windows
    }

    /// One period: the accelerations sampled now (m/s^2) and the command computed from them
    /// (volts, as sent). With `accumulate` false the filters run but nothing is summed (the
    /// start, a hold-off). Returns `false` on a non-finite value (the estimator has then
    /// restarted: filters, sums and estimate).
    #[inline]
    pub fn step(&mut self, acc_base_mps2: f32, acc_mass_mps2: f32, command_v: f32, accumulate: bool) -> bool {
        // A finished window's solve goes on whether or not this period is summed.
        self.advance_solve();
        let applied = self.dac.applied(command_v);
        let Some((phi, e)) = self.regressors(acc_base_mps2, acc_mass_mps2, applied) else {
            self.reset();
            return false;
        };
        if !accumulate {
            return true;
        }
        let bands = self.split_bands(&phi, e);
        self.accumulate(&bands);
        true
    }

    /// The filters of one period: the six regressors and the residual at the model's values,
    /// volts; `None` if a value is not finite.
    #[inline]
    fn regressors(
        &mut self,
        acc_base_mps2: f32,
        acc_mass_mps2: f32,
        command_v: f32,
    ) -> Option<([f32; PARAMETERS], f32)> {
        let p = &self.params;
        let s = &mut self.states;
        let [u1, u2, u3] = s.commands;
        let applied = (13.0 * (u1 + u2) - (command_v + u3)) * (1.0 / 24.0);
        s.commands = [command_v, u1, u2];
        let wl = p.w_high;
        let low2 = |st: &mut [f32; 2], x: f32| {
            let y = wl * p.low_pass.step(&mut st[0], x);
            wl * p.low_pass.step(&mut st[1], y)
        };
        let high3 = |st: &mut [f32; 3], x: f32| {
            let y = p.high_pass.step(&mut st[0], x);
            let y = p.high_pass.step(&mut st[1], y);
            p.high_pass.step(&mut st[2], y)
        };
        // The held voltage's images (the hold's spectrum above Nyquist, sampled back): to first
        // order they add `-(T^2 / 12)(L s + R)(M s^2 + C0 s + K) / (L M s)` times the voltage's
        // effect (see `alias_correction`), an integral of `v` that dominates at the lowest
        // frequencies, where the voltage's own effect on the payload falls as `f^2`.
        let v_in = wl * p.low_pass.step(&mut s.v_low[0], applied);
        let v_lp = wl * p.low_pass.step(&mut s.v_low[1], v_in);
        let vh1 = p.high_pass.step(&mut s.v_high[0], v_lp);
        let vh2 = p.high_pass.step(&mut s.v_high[1], vh1);
        let vm = [p.high_pass.step(&mut s.v_high[2], vh2), p.integrator.step(&mut s.v_integral, vh2)];
        let v_d = high3(&mut s.v_derivative_high, wl * p.low_pass_derivative.step(&mut s.v_derivative, v_in));
        let [c0, cd, ci] = self.alias;
        let v_f = (1.0 - c0) * vm[0] - cd * v_d;
        // The images' integral term depends on the plant (`R K / (L M)`): a fourth regressor,
        // its coefficient estimated relative to the model's.
        let v_int = -ci * vm[1];
        // The relative motion `r = a1 - a0`: the regressors `K_j F_j r`; the payload's own
        // terms `m1 j1 + m2 a1` from the model, the jerk from the first low-pass split into
        // its derivative part.
        let r = acc_mass_mps2 - acc_base_mps2;
        let b = s.base.step(p, low2(&mut s.base_low, r));
        // Second order in `w T`, two effects meet: the held voltage's images add
        // `-(T^2 / 12) v''` to the voltage's effect (the `s^2` term of `alias_correction`), so
        // the regressors the voltage answers are `phi + (T^2 / 12) phi''`; and the bilinear
        // map's integrator is `1 / s_d`, `s_d = s (1 + (w T)^2 / 12)`, so the integrated
        // regressors come out `(1 + (w T)^2 / 12)^-k` of the true velocity and displacement.
        // For the velocity the two cancel; the displacement keeps `(T^2 / 12) r` too much,
        // and the acceleration lacks `(T^2 / 12) r''`. Left in, they biased `Kab` by about
        // `Kpb T^2 / (12 Kab)` = 1.4e-3 each under a broadband floor, and the base law under a
        // strong tone near the band's top. Corrected, `(w T)^4` is left.
        let d1 = wl * p.low_pass_derivative.step(&mut s.base_derivative[0], r);
        let d2 = high3(&mut s.base_second_high, wl * p.low_pass_derivative.step(&mut s.base_derivative[1], d1));
        let b = [b[0] + p.images_s2 * d2, b[1], b[2] - p.images_s2 * b[0]];
        let phi = [self.model[0] * b[0], self.model[1] * b[1], self.model[2] * b[2]];
        let m_in = wl * p.low_pass.step(&mut s.mass_low[0], acc_mass_mps2);
        let m_lp = wl * p.low_pass.step(&mut s.mass_low[1], m_in);
        let m_f = high3(&mut s.mass_high, m_lp);
        let j_f = high3(&mut s.jerk_high, wl * p.low_pass_derivative.step(&mut s.mass_derivative, m_in));
        let (jerk_f, acc_f) = (self.payload[0] * j_f, self.payload[1] * m_f);
        let e = v_f + v_int - jerk_f - acc_f - (phi[0] + phi[1] + phi[2]);
        let phi = [phi[0], phi[1], phi[2], v_int, jerk_f, acc_f];
        (e.is_finite() && phi.iter().all(|x| x.is_finite())).then_some((phi, e))
    }

    /// The band split of the regressors and the residual: `[band][signal]`, the residual
    /// last.
    #[inline]
    fn split_bands(&mut self, phi: &[f32; PARAMETERS], e: f32) -> [[f32; PARAMETERS + 1]; BANDS] {
        let p = &self.params;
        // Three bands, the same four sections on every signal: below (two low-pass
        // sections), above (two high-pass sections) and between the split corners (the rest);
        // each band's equations are weighed by their trace at the solve, so a floor whose
        // power falls as f^-2 does not leave the upper bands to the lowest one's errors.
        let mut bands = [[0.0f32; PARAMETERS + 1]; BANDS];
        for (i, x) in phi.iter().chain(core::iter::once(&e)).enumerate() {
            let [l0, l1, h0, h1] = &mut self.split[i];
            let l = p.split_low.step(l1, p.split_low.step(l0, *x));
            let h = p.split_high.step(h1, p.split_high.step(h0, *x));
            bands[0][i] = l;
            bands[1][i] = *x - l - h;
            bands[2][i] = h;
        }
        bands
    }

    /// Sum one period's band signals into the blocks and the window; a complete window
    /// starts its solve.
    #[inline]
    fn accumulate(&mut self, bands: &[[f32; PARAMETERS + 1]; BANDS]) {
        Normal::push_bands(&mut self.block, bands);
        self.in_block += 1;
        self.in_window += 1;
        if self.in_block >= BLOCK || self.in_window >= self.params.window_samples {
            for (w, b) in self.window.iter_mut().zip(&mut self.block) {
                w.fold(b, 1.0);
                *b = Normal::default();
            }
            self.in_block = 0;
        }
        if self.in_window >= self.params.window_samples {
            // The window is complete: its solve runs over the next periods (`advance_solve`).
            self.in_window = 0;
            self.stage = 1;
        }
    }

    /// The expected sums of one period's products of the sensors' white noise of unit
    /// variance on both sensors, per band: `R` the regressors' (`E[phi phi^T]`), `p` the
    /// regressors' with the residual's (`E[phi e]`). Each is the sum over an impulse response
    /// (the noise is white and the two sensors independent): `response(sensor, k)` gives the
    /// two accelerations and the command `k` periods after a unit impulse on `sensor`, run
    /// through a copy of the filters at rest for the noise's response time.
    fn noise_normals(&self, periods: u32, mut response: impl FnMut(usize, u32) -> (f32, f32, f32)) -> [Normal; BANDS] {
        let mut n = [Normal::default(); BANDS];
        for sensor in 0..2 {
            let mut c = *self;
            c.states = States::default();
            c.split = [[0.0; 4]; PARAMETERS + 1];
            let mut sums = [Normal::default(); BANDS];
            for k in 0..periods {
                let (a0, a1, v) = response(sensor, k);
                let Some((phi, e)) = c.regressors(a0, a1, v) else { break };
                Normal::push_bands(&mut sums, &c.split_bands(&phi, e));
            }
            for (t, s) in n.iter_mut().zip(&sums) {
                t.add_scaled(s, 1.0);
            }
        }
        n
    }

    /// One stage of the finished window's solve, if one is pending: stage `b + 1` folds band
    /// `b`'s window into its forgotten total and adds that total, divided by its trace, to the
    /// combined equations; stage `BANDS + 1` solves them with their per-regressor loading;
    /// stage `BANDS + 2` takes that solution if every gain is within `max_deviation`, and
    /// otherwise solves again with the uniform loading on top ([`LOADING_FLOOR`]), and
    /// bounds the estimate. One stage a period, so that no period carries more than one
    /// band's fold or one solve (see [`SOLVE_STAGES`]).
    #[inline]
    fn advance_solve(&mut self) {
        let stage = self.stage as usize;
        if stage == 0 {
            return;
        }
        if stage <= BANDS {
            let b = stage - 1;
            if b == 0 {
                self.combined = Normal::default();
                self.count = self.params.forget * self.count + self.params.window_samples as f32;
            }
            self.total[b].fold(&self.window[b], self.params.forget);
            self.window[b] = Normal::default();
            if let Some((c, weight)) = self.band_equations(b) {
                self.combined.add_scaled(&c, weight);
            }
            self.stage += 1;
            return;
        }
        let m = self.params.max_deviation;
        if stage == BANDS + 1 && self.params.loading == Loading::PerRegressor {
            self.light = self.combined.solve(0.0).filter(|d| d[..GAINS].iter().all(|x| x.abs() <= m));
            self.stage += 1;
            return;
        }
        self.stage = 0;
        self.windows = self.windows.saturating_add(1);
        if let Some(d) = self.light.take().or_else(|| self.combined.solve(self.params.regularisation)) {
            self.deviation = core::array::from_fn(|j| d[j].clamp(-m, m));
        }
    }

    /// Band `b`'s forgotten total as it enters the combined equations, with its weight (one
    /// over its trace): the sensors' expected noise products removed from the right-hand
    /// side (what the noise adds to `R` stays, so that a direction the floor excites little
    /// is drawn to the model rather than away from it), and the Tikhonov loading added to the
    /// diagonal, regressor by regressor: `regularisation trace / PARAMETERS` times
    /// [`LOADING_FLOOR`] plus the noise's share of that regressor's power (1 where the power
    /// is not positive or not finite). `None` for a band without power or under
    /// [`MIN_BAND_SNR`] times its noise's.
    fn band_equations(&self, b: usize) -> Option<(Normal, f32)> {
        let (t, nz) = (&self.total[b], &self.noise[b]);
        let trace: f32 = (0..PARAMETERS).map(|i| t.r[i][i]).sum();
        let scale = self.count * self.params.noise_var;
        let noise: f32 = scale * (0..PARAMETERS).map(|i| nz.r[i][i]).sum::<f32>();
        if !(trace > 0.0 && trace.is_finite() && trace >= MIN_BAND_SNR * noise) {
            return None;
        }
        let loading = self.params.regularisation * trace * (1.0 / PARAMETERS as f32);
        let per_regressor = self.params.loading == Loading::PerRegressor;
        let mut c = *t;
        for i in 0..PARAMETERS {
            c.p[i] -= scale * nz.p[i];
            if per_regressor {
                let share = scale * nz.r[i][i] / t.r[i][i];
                let share = if share.is_finite() { share.clamp(0.0, 1.0) } else { 1.0 };
                c.r[i][i] += loading * (LOADING_FLOOR + share);
            }
        }
        Some((c, 1.0 / trace))
    }

    /// Forget the sums from before now (the filters keep running): after a fault elsewhere.
    pub fn clear_sums(&mut self) {
        self.block = [Normal::default(); BANDS];
        self.window = [Normal::default(); BANDS];
        self.in_block = 0;
        self.in_window = 0;
        self.stage = 0;
    }

    /// Back to rest: filters, sums, estimate.
    pub fn reset(&mut self) {
        self.states = States::default();
        self.clear_sums();
        self.total = [Normal::default(); BANDS];
        self.count = 0.0;
        self.split = [[0.0; 4]; PARAMETERS + 1];
        self.windows = 0;
        self.deviation = [0.0; GAINS];
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    #[test]
    fn config_errors_name_the_field() {
        let d = EstimatorConfig::DEFAULT;
        let cases: [(EstimatorConfig, &str); 7] = [
            (EstimatorConfig { band_low_hz: 0.0, ..d }, "estimator.band_low_hz"),
            (EstimatorConfig { band_high_hz: 500.0, ..d }, "estimator.band_high_hz"),
            (EstimatorConfig { band_high_hz: 0.9, band_low_hz: 0.5, ..d }, "estimator.band_high_hz"),
            (EstimatorConfig { memory_s: f32::NAN, ..d }, "estimator.memory_s"),
            (EstimatorConfig { window_s: 0.01, ..d }, "estimator.window_s"),
            (EstimatorConfig { max_deviation: 0.0, ..d }, "estimator.max_deviation"),
            (EstimatorConfig { noise_rms_mps2: f32::NAN, ..d }, "estimator.noise_rms_mps2"),
        ];
        for (cfg, field) in cases {
            assert_eq!(cfg.validate(2000.0).unwrap_err().field, field, "{cfg:?}");
        }
        assert!(d.validate(2000.0).is_ok());
    }

    /// The window's solve as it was done in the window's last period: every band folded and
    /// added, then solved, on a copy of the estimator taken right after that period.
    fn solve_at_once(e: &FeedforwardEstimator) -> [f32; GAINS] {
        let mut c = *e;
        let mut combined = Normal::default();
        c.count = c.params.forget * c.count + c.params.window_samples as f32;
        for b in 0..BANDS {
            c.total[b].fold(&c.window[b], c.params.forget);
            if let Some((eq, weight)) = c.band_equations(b) {
                combined.add_scaled(&eq, weight);
            }
        }
        let m = c.params.max_deviation;
        let light = (c.params.loading == Loading::PerRegressor)
            .then(|| combined.solve(0.0).filter(|d| d[..GAINS].iter().all(|x| x.abs() <= m)))
            .flatten();
        light
            .or_else(|| combined.solve(c.params.regularisation))
            .map_or(c.deviation, |d| core::array::from_fn(|j| d[j].clamp(-m, m)))
    }

    #[test]
    fn a_windows_solve_spread_over_its_stages_gives_the_at_once_estimate() {
        for loading in [Loading::Uniform, Loading::PerRegressor] {
            solve_in_stages(loading);
        }
    }

    fn solve_in_stages(loading: Loading) {
        // The reference plant's model: its base gains and payload terms, seeded white
        // accelerations and a command partly made of them (so the regression has something to
        // fit) and partly independent (so the estimate moves off zero).
        let p = crate::params::PlantParams::REFERENCE;
        let fs = 2000.0;
        let params = EstimatorConfig { loading, ..EstimatorConfig::DEFAULT }.validate(fs).unwrap();
        let stages = loading.solve_stages();
        let (l, r, ke, m) = (p.inductance_h, p.resistance_ohm, p.force_constant_n_per_a, p.mass_kg);
        let mut e = FeedforwardEstimator::new(
            params,
            [0.150, 95.53, 10_284.0],
            [l * m / ke, r * m / ke],
            alias_correction(&p, fs),
        )
        .unwrap();
        // Sensors 100x quieter than the signals at their start (the filters' transient):
        // every band in the solve, its noise products removed.
        e.set_sensor_noise(1.0e-4);
        let mut rng = crate::rng::SplitMix64::new(22);
        let mut period = |e: &mut FeedforwardEstimator| {
            let a0 = 0.01 * rng.normal() as f32;
            let a1 = 0.001 * rng.normal() as f32;
            assert!(e.step(a0, a1, 0.15 * (a1 - a0) + 0.01 * rng.normal() as f32, true));
        };
        let window = params.window_samples;
        // The first window's last period: nothing solved yet.
        for _ in 0..window {
            period(&mut e);
        }
        assert_eq!((e.stage, e.windows(), *e.deviation()), (1, 0, [0.0; GAINS]), "the window's end, not solved");
        let want = solve_at_once(&e);
        assert!(want.iter().all(|d| d.is_finite()) && want != [0.0; GAINS], "a real estimate: {want:?}");
        // The next periods sum the next window while the stages read this one's sums.
        for stage in 1..stages {
            period(&mut e);
            assert_eq!((e.windows(), *e.deviation()), (0, [0.0; GAINS]), "stage {stage} of {stages}: not solved");
        }
        period(&mut e);
        assert_eq!(e.windows(), 1, "solved {stages} periods after the window's end");
        // The same operations in the same order: equal to the bit.
        assert_eq!(e.deviation().map(f32::to_bits), want.map(f32::to_bits));
        // Over many windows, every window ends `window` periods after the previous one and is
        // solved `stages` periods later, and the next window's sums have not moved the
        // pending one's. `t`: periods since the first window's end.
        let (mut t, mut last_end) = (stages, 0);
        while e.windows() < 17 {
            period(&mut e);
            t += 1;
            if e.stage == 1 {
                assert_eq!(t - last_end, window, "period {t}: a window every {window} periods");
                last_end = t;
                let (n, want) = (e.windows(), solve_at_once(&e));
                for _ in 0..stages {
                    assert_eq!(e.windows(), n, "period {t}: solved early");
                    period(&mut e);
                    t += 1;
                }
                assert_eq!(e.windows(), n + 1, "period {t}: solved {stages} periods after the end");
                assert_eq!(e.deviation().map(f32::to_bits), want.map(f32::to_bits), "window {n}");
            }
        }
    }

    #[test]
    fn clearing_the_sums_drops_a_pending_solve() {
        let p = crate::params::PlantParams::REFERENCE;
        let params = EstimatorConfig::DEFAULT.validate(2000.0).unwrap();
        let mut e =
            FeedforwardEstimator::new(params, [0.150, 95.53, 10_284.0], [1e-3, 1e-2], alias_correction(&p, 2000.0))
                .unwrap();
        let mut rng = crate::rng::SplitMix64::new(5);
        while e.stage != 1 {
            assert!(e.step(0.01 * rng.normal() as f32, 0.0, 0.1 * rng.normal() as f32, true));
        }
        e.clear_sums();
        for _ in 0..2 * SOLVE_STAGES {
            assert!(e.step(0.0, 0.0, 0.0, false));
        }
        assert_eq!((e.windows(), *e.deviation()), (0, [0.0; GAINS]), "the cleared window is not solved");
    }

    #[test]
    fn ldlt_solves_a_known_system() {
        // R = A^T A for a well-conditioned A, p = R x: the solve gives x back.
        let mut n = Normal::default();
        let rows = [
            [1.0, 0.2, -0.1, 0.05, 0.1, 0.0],
            [0.3, 1.5, 0.2, -0.3, 0.0, 0.2],
            [-0.2, 0.1, 0.8, 0.1, -0.2, 0.1],
            [0.5, -0.4, 0.3, 0.9, 0.3, -0.1],
            [0.1, 0.1, -0.6, 0.2, 1.1, 0.3],
            [0.2, -0.3, 0.1, 0.0, 0.4, 1.2],
            [0.1, 0.4, -0.2, 0.3, 0.0, -0.5],
        ];
        let x = [0.12f32, -0.05, 0.3, -0.2, 0.07, 0.15];
        for row in rows {
            let e: f32 = row.iter().zip(&x).map(|(a, b)| a * b).sum();
            n.push(&row, e);
        }
        let got = n.solve(0.0).unwrap();
        for (g, w) in got.iter().zip(&x) {
            assert!((g - w).abs() < 1e-5, "{got:?} vs {x:?}");
        }
        assert_eq!(Normal::default().solve(0.0), None, "nothing excited: no estimate");
    }

    fn reference_estimator(fs: f64) -> FeedforwardEstimator {
        reference_estimator_with(fs, Loading::Uniform)
    }

    fn reference_estimator_with(fs: f64, loading: Loading) -> FeedforwardEstimator {
        let p = crate::params::PlantParams::REFERENCE;
        let (l, r, ke, m) = (p.inductance_h, p.resistance_ohm, p.force_constant_n_per_a, p.mass_kg);
        let params = EstimatorConfig { loading, ..EstimatorConfig::DEFAULT }.validate(fs).unwrap();
        FeedforwardEstimator::new(params, [0.150, 95.53, 10_284.0], [l * m / ke, r * m / ke], alias_correction(&p, fs))
            .unwrap()
    }

    #[test]
    fn the_default_noise_is_the_reference_sensors() {
        let want = crate::sim::SensorConfig::REFERENCE.accel_noise_rms_mps2() as f32;
        assert_eq!(EstimatorConfig::DEFAULT.noise_rms_mps2.to_bits(), want.to_bits(), "{want:e}");
        // And so setting the reference sensors' noise leaves a default estimator as it was.
        let e = reference_estimator(2000.0);
        let mut f = e;
        f.set_sensor_noise(want);
        assert_eq!(e, f);
    }

    #[test]
    fn the_noise_products_are_those_of_white_noise_through_the_filters() {
        // Two independent computations of `E[phi phi^T]` and `E[phi e]` per band for white
        // noise of unit variance on both accelerometers: the impulse-response sums, and the
        // mean products over 2^22 periods of seeded noise (no command). A mean product's
        // scatter over a run of n periods is about sqrt(2 tau / n) times the rms of its two
        // factors, tau the regressors' correlation time (a few hundred periods: the band's
        // 1.5 Hz corner): about 1.5 % here; the bound, 6 %, is four of those.
        let fs = 2000.0;
        let mut e = reference_estimator(fs);
        e.set_sensor_noise(1.0);
        let want = e.noise;
        let mut run = reference_estimator(fs);
        let mut rng = crate::rng::SplitMix64::new(5);
        let mut sums = [Normal::default(); BANDS];
        let mut ee = [0.0f64; BANDS];
        let n = 1u32 << 22;
        // The filters' start transient (the bands' slowest corner, 1.5 Hz) is left out.
        for k in 0..n + 20_000 {
            let (a0, a1) = (rng.normal() as f32, rng.normal() as f32);
            let (phi, r) = run.regressors(a0, a1, 0.0).unwrap();
            let bands = run.split_bands(&phi, r);
            if k >= 20_000 {
                for ((acc, b), ee) in sums.iter_mut().zip(&bands).zip(&mut ee) {
                    let phi_b: [f32; PARAMETERS] = core::array::from_fn(|i| b[i]);
                    acc.push(&phi_b, b[PARAMETERS]);
                    *ee += (b[PARAMETERS] as f64).powi(2);
                }
            }
        }
        for b in 0..BANDS {
            for i in [0, 1, 2, 4, 5] {
                let (got, w) = (sums[b].r[i][i] / n as f32, want[b].r[i][i]);
                assert!((got / w - 1.0).abs() < 0.06, "band {b}, R[{i}][{i}]: {got:e} run, {w:e} impulse response");
                let (got, w) = (sums[b].p[i] / n as f32, want[b].p[i]);
                // A mean product's scatter scales with the rms of its two factors.
                let scale = libm::sqrt(want[b].r[i][i] as f64 * ee[b] / n as f64) as f32;
                assert!((got - w).abs() < 0.06 * scale, "band {b}, p[{i}]: {got:e} run, {w:e} impulse response");
            }
            // The images' integral is a function of the voltage alone: no noise product.
            assert_eq!((want[b].r[3][3], want[b].p[3]), (0.0, 0.0), "band {b}");
        }
    }

    #[test]
    fn under_a_tone_with_ideal_sensors_the_law_at_the_tone_holds() {
        // Under the per-regressor loading (the uniform one is run too, its bounds the same):
        // no noise at all: every regressor the tone drives has its power from the floor, so it
        // keeps only `LOADING_FLOOR` of the loading, and the direction of the gains one tone
        // leaves unexcited has no power of its own. Near the base law's in-phase zero
        // (`Kpb = Kab w^2`, 27-43 Hz here) the common scaling of `Kab` and `Kpb` is then fixed
        // by the sums' rounding alone and ran to the bound, moving the law at the tone by
        // 23 % (27 Hz); the uniform loading's solve, taken when a gain is beyond the bound,
        // holds it. Bounds: the law within 5e-3 at the tone (the noisy test's; measured
        // 4.9e-4..3.9e-3) and no gain at half its bound (measured at most 0.19, that common
        // scaling at 43 Hz). The sums start at 10 s: a tone switched on at rest has a
        // velocity step `a / w` the synthetic voltage does not, and the start transient it
        // leaves in the band below 4 Hz, alone there with ideal sensors, weighs as much as
        // the tone's own band.
        let m = EstimatorConfig::DEFAULT.max_deviation;
        for (loading, f) in
            [Loading::Uniform, Loading::PerRegressor].into_iter().flat_map(|l| [3.0, 12.0, 27.0, 43.0].map(|f| (l, f)))
        {
            let d = tone_with_noise(loading, f, 0.0, 0.0, 40.0, 10.0);
            let change = law_change(f, &d);
            std::println!("{loading:?}, {f} Hz: deviations {d:?}, the law moved {change:.2e}");
            assert!(change < 5.0e-3, "{loading:?}, {f} Hz: the law moved {change:.2e} ({d:?})");
            assert!(d.iter().all(|x| x.abs() < 0.5 * m), "{loading:?}, {f} Hz: deviations {d:?}");
        }
    }

    /// Deviations after `seconds` of a pure base tone at `f_hz` (amplitude 0.5 m/s^2, the
    /// payload still) with white noise of `noise` rms on both accelerometers and the
    /// voltage the model's plant needs, as commanded 1.5 periods ahead of its effect; the
    /// estimator told `told` as the sensors' noise.
    fn tone_with_noise(loading: Loading, f_hz: f64, noise: f64, told: f32, seconds: f64, start_s: f64) -> [f32; GAINS] {
        let fs = 2000.0;
        let mut e = reference_estimator_with(fs, loading);
        e.set_sensor_noise(told);
        let [kab, kvb, kpb] = e.model.map(|g| g as f64);
        let (w, a) = (2.0 * core::f64::consts::PI * f_hz, 0.5);
        let mut rng = crate::rng::SplitMix64::new(9);
        let n = (seconds * fs) as u32;
        for k in 0..n {
            let t = k as f64 / fs;
            // r = -a0, y = x1 - x0 = -x0 = (a / w^2) sin, y' = (a / w) cos.
            let v = |t: f64| {
                -kab * a * libm::sin(w * t) + kvb * a / w * libm::cos(w * t) + kpb * a / (w * w) * libm::sin(w * t)
            };
            let a0 = a * libm::sin(w * t) + noise * rng.normal();
            let a1 = noise * rng.normal();
            assert!(e.step(a0 as f32, a1 as f32, v(t + 1.5 / fs) as f32, t > start_s));
        }
        *e.deviation()
    }

    /// The relative change of the base law at `f_hz` that deviations `d` make:
    /// `|sum_j d_j K_j (jw)^(2 - j)| / |sum_j K_j (jw)^(2 - j)|` (the law on the base
    /// displacement, `[Kab, Kvb, Kpb]` on `x0'', x0', x0`).
    fn law_change(f_hz: f64, d: &[f32; GAINS]) -> f64 {
        let e = reference_estimator(2000.0);
        let w = 2.0 * core::f64::consts::PI * f_hz;
        let [kab, kvb, kpb] = e.model.map(|g| g as f64);
        let law = |c: [f64; 3]| crate::Complex::new(c[2] - c[0] * w * w, w * c[1]);
        let change = law([kab * d[0] as f64, kvb * d[1] as f64, kpb * d[2] as f64]);
        crate::analysis::abs(change) / crate::analysis::abs(law([kab, kvb, kpb]))
    }

    #[test]
    fn under_a_tone_the_sensor_noise_does_not_draw_the_gains_away() {
        // The class of the reference sweep's 30-50 Hz excess: a tone leaves bands to the
        // noise and a direction of (Kab, Kpb) unexcited. Told the noise, the estimator stays
        // near the model (the voltage is the model's): its law moves by at most 5e-3 at the
        // tone (measured 2e-4..4.3e-3, the largest at 43 Hz, where the synthetic voltage here
        // lacks the hold's own `(w T)^2 / 24` = 7.6e-4); told none, the noise regressed on
        // itself draws the gains toward zero, to their bound (measured 2.4e-2..0.7). Tones
        // at 12, 27 and 43 Hz (one in each band), the reference sensors' noise and ten times it.
        // Both loadings.
        for (loading, f) in
            [Loading::Uniform, Loading::PerRegressor].into_iter().flat_map(|l| [12.0, 27.0, 43.0].map(|f| (l, f)))
        {
            for noise in [1.0e-3, 1.0e-2] {
                let told = law_change(f, &tone_with_noise(loading, f, noise, noise as f32, 40.0, 1.0));
                let blind = law_change(f, &tone_with_noise(loading, f, noise, 0.0, 40.0, 1.0));
                assert!(told < 5.0e-3, "{loading:?}, {f} Hz, noise {noise}: told the noise, the law moved {told:.2e}");
                assert!(
                    blind > 1.0e-2 && blind > 4.0 * told,
                    "{loading:?}, {f} Hz, noise {noise}: not told, {blind:.2e} against {told:.2e}"
                );
            }
        }
    }

    #[test]
    fn the_closed_loops_noise_products_are_those_of_the_loop_run_with_noise() {
        // Two independent computations of `E[phi phi^T]` and `E[phi e]` per band and unit
        // variance in the default hybrid's closed loop around the reference plant (its fixed
        // law, the base still): the impulse responses `HybridController::new` hands the
        // estimator ([`FeedforwardEstimator::set_noise_response`]), and the mean products
        // over 2^22 periods of that loop run with seeded noise on both sensors. Bounds as
        // the open-loop test's (6 %, four times a mean product's scatter). And the loop
        // matters: in the band below 4 Hz the estimator-alone products of the velocity and
        // displacement regressors with the residual are off by more than the bound (measured
        // printed), the miss that made the hybrid take the noise for a change of the plant
        // under slow tones.
        use crate::analysis::digital::LoopPlant;
        use crate::conditioning::ConditionerConfig;
        use crate::controller::gains::Gains;
        use crate::controller::hybrid::{HybridConfig, HybridController};
        use crate::controller::Controller;
        use crate::plant::Plant;
        let p = crate::params::PlantParams::REFERENCE;
        let coeffs = ConditionerConfig::REFERENCE.coefficients().unwrap();
        let mass = Gains { kv: 1000.0, ka: 10.0, ..Gains::ZERO };
        let hybrid = HybridController::new(&HybridConfig::DEFAULT, coeffs, &mass, &p, &LoopPlant::OneDof(p)).unwrap();
        let want = hybrid.estimator().noise;
        // The loop is run with the fixed law (the adaptation off, so that nothing moves it).
        let cfg = HybridConfig { adaptation: crate::controller::hybrid::Adaptation::Off, ..HybridConfig::DEFAULT };
        let mut law = HybridController::new(&cfg, coeffs, &mass, &p, &LoopPlant::OneDof(p)).unwrap();
        let mut alone = *hybrid.estimator();
        alone.noise = alone.open_loop_noise();
        let mut run = *hybrid.estimator();
        run.states = States::default();
        let fs = coeffs.fs_hz;
        let mut plant = crate::plant::linear::LinearPlant::new(&p, fs, crate::excitation::Excitation::NONE).unwrap();
        let mut rng = crate::rng::SplitMix64::new(11);
        // Small enough for the law's response to stay linear (far from the rails).
        let sigma = 1.0e-3f64;
        // Per band: the regressors' squares, their products with the residual, its square.
        let (mut rr, mut pe, mut ee) = ([[0.0f64; PARAMETERS]; BANDS], [[0.0f64; PARAMETERS]; BANDS], [0.0f64; BANDS]);
        let (skip, n) = (20_000u32, 1u32 << 22);
        let mut held = 0.0;
        for k in 0..skip + n {
            let o = plant.outputs();
            let m0 = (o.x0_ddot + sigma * rng.normal()) as f32;
            let m1 = (o.x1_ddot + sigma * rng.normal()) as f32;
            let v = law.compute(m0, m1).v;
            plant.step(held);
            held = v as f64;
            let (phi, r) = run.regressors(m0, m1, v).unwrap();
            let bands = run.split_bands(&phi, r);
            if k >= skip {
                for (((x, rr), pe), ee) in bands.iter().zip(&mut rr).zip(&mut pe).zip(&mut ee) {
                    let e = x[PARAMETERS] as f64;
                    for ((xi, r), p) in x.iter().zip(rr.iter_mut()).zip(pe.iter_mut()) {
                        *r += (*xi as f64).powi(2);
                        *p += *xi as f64 * e;
                    }
                    *ee += e * e;
                }
            }
        }
        let unit = sigma * sigma * n as f64;
        for b in 0..BANDS {
            for i in 0..PARAMETERS {
                let (got, w) = (rr[b][i] / unit, want[b].r[i][i] as f64);
                assert!((got / w - 1.0).abs() < 0.06, "band {b}, R[{i}][{i}]: {got:e} run, {w:e} impulse response");
                let scale = libm::sqrt(w * ee[b] / unit);
                let (got, w) = (pe[b][i] / unit, want[b].p[i] as f64);
                let miss = (alone.noise[b].p[i] as f64 - w).abs() / scale;
                std::println!(
                    "band {b}, p[{i}]: run {got:.3e}, closed loop {w:.3e}, alone {:.3e} ({miss:.2} of the scale)",
                    alone.noise[b].p[i]
                );
                assert!((got - w).abs() < 0.06 * scale, "band {b}, p[{i}]: {got:e} run, {w:e} impulse response");
                if b == 0 && (i == 1 || i == 2) {
                    assert!(miss > 0.06, "band 0, p[{i}]: the estimator alone is as good ({miss:.3})");
                }
            }
        }
    }
}
