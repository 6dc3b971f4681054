//! The default hybrid (the `hybrid` mode): the model-based feedforward law, compensated for
//! the conditioner and the command delay, with its base gains re-estimated online (indirect
//! adaptation); the same law without adaptation is the `hybrid-fixed` mode.
//!
//! # Design
//! `V = sat(V_L + V_N)`, volts at the coil, once per sample:
//! - `V_L`, the fixed law, from the first sample on: eq. (23) with the mass gains of the
//!   scenario and the base gains of [`ModelFeedforward`] on the controller's design model
//!   (the "feedforward" mode's law, the best fixed controller under broadband floors), plus
//!   two model-based corrections:
//!   - the conditioner's high-passed integrators: their displacement leads the true one by
//!     `4 wc / w` rad (11.4 deg at 1 Hz, what leaves the plain feedforward at |T| 0.16 near
//!     1 Hz) and their velocity by `2 wc / w`; `-Kpb 4 wc X - Kvb 2 wc x0`, `X` the leaky
//!     integral of the conditioned displacement, restores both to second order in `wc / w`;
//!   - the command delay of [`COMMAND_DELAY_SAMPLES`]: `V(t) = V*(t + d) ~ V* + d V*'`, i.e.
//!     `Kvb += d Kpb`, `Kab += d Kvb` and a base-jerk term `-d Kab j0` (`j0` the band-limited
//!     derivative of the base acceleration).
//! - `V_N` with [`Adaptation::Indirect`] (the default): the same compensated law's change for
//!   the estimated change of its three base gains, `-(dKab Phi_a + dKvb Phi_v + dKpb Phi_p)`,
//!   `Phi_a = a0 + d j0`, `Phi_v = v0 + d a0 + 2 wc x0`, `Phi_p = x0 + d v0 + 4 wc X`; the
//!   gains come from [`FeedforwardEstimator`] (the applied voltage regressed on the relative
//!   motion, see [`crate::controller::ff_estimator`]), which runs in [`Controller::learn`]
//!   after the command left. The mass feedback is not adapted, so the loop's poles are the
//!   fixed law's whatever the estimate: the base gains are a feedforward.
//!
//! The rest of this note is the filtered-x learner, kept for the ablation
//! ([`Adaptation::FilteredX`]; [`Adaptation::Off`] is `hybrid-fixed`):
//! - `V_N = sum_j w_j r_j` over [`REFERENCES`] base signals, normalised by
//!   [`RESIDUAL_SCALES`]: the displacement, velocity, acceleration and jerk of the base
//!   acceleration high-passed twice at [`WEIGHTING_CORNER_HZ`] (so that nothing below the
//!   band, where the path's delay is seconds, reaches the output or the gradient). They span
//!   the feedforward of any 1-DOF plant with its delay term: on a drifted plant the weights
//!   learn the difference between its law and the model's. The weights start at zero: the
//!   hybrid starts as the fixed law.
//! - Learning: the error is the mass velocity plus its acceleration over
//!   `2 pi error_corner_hz` (5 Hz: velocity below, acceleration above), high-passed as the
//!   references; each reference is filtered by the same weighting and the secondary path
//!   `S^` (the nominal plant with the mass feedback closed, the command delay and the hold:
//!   [`SecondaryPath`]), and the weights follow `w_j <- w_j - mu e r'_j / (P_j + d_j)`, `P_j`
//!   an exponential average of `r'_j^2` over `power_time_s` and `d_j` the power of `r'_j` for
//!   a base acceleration at `reference_floor_mps2`: a step normalised per reference, so that
//!   the displacement (strong at low frequencies) and the jerk (strong at high ones) converge
//!   alike. The filtered references cost one path replica, not four: every block is linear
//!   and time-invariant, so `S^ H_j a0 = H_j S^ a0`; `S^ a0` goes through a second copy of
//!   the reference chain.
//!
//! Why not the paper's tanh network on the delay line (`hybrid-paper`,
//! [`crate::controller::hybrid_paper`]): under broadband motion it is 2-70x worse than the fixed
//! feedforward between 3 and 30 Hz; its error `V_L` has the right fixed point only where the
//! mass feedback is stiff (below about 2 Hz), and its 1 136 weights learn from sensor noise
//! what the fixed law already does. Four weights with the exact gradient do not. The
//! measurements are in `docs/results.md`, the design in `docs/modes.md`, the variants tried
//! on the way in `CHANGELOG.md`.
//!
//! Timing, hold-off, input guard and conditioning are the shared
//! [`crate::controller::front_end`]; the adaptive part starts at `start_s` (1 s, as the
//! paper's hybrid). Health as in fxlms: a non-finite filtered reference, output or update is a
//! fault (weights cleared, filters at rest, hold-off); the adaptive output is clamped to the
//! voltage limit, each weight to `weight_max_v`, and no step is taken in a period where it or
//! the command is clipped (anti-windup); a [`DivergenceGuard`] turns a path stuck at the
//! limit into a fault, and after `max_divergences` the adaptive part stays off until reset.
//!
//! Cost on the Cortex-M4F: `havis-qemu-bench` prints it (docs/results.md).

use crate::analysis::digital::LoopPlant;
use crate::conditioning::{idx, Chain, ConditionerCoeffs, Section};
use crate::controller::feedforward::ModelFeedforward;
use crate::controller::ff_estimator::{EstimatorConfig, FeedforwardEstimator, GAINS};
use crate::controller::front_end::{guard_output, AdaptiveTiming, DivergenceGuard, FrontEnd, Guarded};
use crate::controller::gains::Gains;
use crate::controller::linear::saturate;
use crate::controller::secondary_path::SecondaryPath;
use crate::controller::{ControlOutput, Controller};
use crate::params::{in_range, ParamError, PlantParams};

/// Number of adaptive references.
pub const REFERENCES: usize = 4;

/// Names of the references (logs, tests).
pub const REFERENCE_NAMES: [&str; REFERENCES] = ["x0", "x0_dot", "x0_ddot", "x0_dddot"];

/// Reference amplitude of each reference, SI units (`m, m/s, m/s^2, m/s^3`): the base's
/// amplitudes over the reference sweep (`crate::nn::normalise`: 1 mm, 22.4 mm/s, 0.5 m/s^2),
/// and for the jerk 0.5 m/s^2 times `2 pi 50 Hz` (the sweep's top, where it is largest), the
/// network's mass-jerk scale. A weight is then in volts per reference amplitude.
pub const RESIDUAL_SCALES: [f32; REFERENCES] = [1.0e-3, 22.4e-3, 0.5, 157.0];

/// Delay from the sample instant to the command's effect, samples: one period of
/// computation (the command leaves at the next sample) plus half a period of the
/// zero-order hold.
pub const COMMAND_DELAY_SAMPLES: f64 = 1.5;

/// Amplitude of the impulse whose closed-loop response gives the estimator its noise
/// products, m/s^2: small enough that the law's response stays far inside the coil's rails
/// (the reference law puts out about 0.15 V per m/s^2 at once and integrates it), large
/// enough that the `f32` signals keep their relative precision.
pub const NOISE_IMPULSE_MPS2: f32 = 1.0e-2;

/// Time constants of the conditioner's integrators (`1 / (2 pi integrator_corner_hz)`, 3.2 s
/// at 0.05 Hz) by which the closed loop's noise response runs past the estimator's own: the
/// law's command keeps the slow modes of those integrators, and the images' regressor (an
/// integral of the command) sums their products. With the estimator's response alone (2.1 s)
/// its noise power came out 19 % short of a run with noise; one time constant more brings
/// every product within the noise test's 6 %, two leave a margin (the estimator's
/// `NOISE_RESPONSE_MAX` bounds the whole).
pub const NOISE_TAIL_TIME_CONSTANTS: f64 = 2.0;

/// Corner of the error weighting, Hz: the gradient is that of the mass acceleration
/// high-passed twice at this corner (both the error and the filtered references pass the same
/// two sections), so that what the conditioner's 0.05 Hz integrators do below the band (their
/// start-up transient, the drift of the displacement estimate), where the path's group delay
/// is seconds and a filtered-x step would not be stable, does not steer the weights. At
/// 0.5 Hz, the sweep's lowest point, the weighting is still 0.54.
pub const WEIGHTING_CORNER_HZ: f64 = 0.1;

/// How the default hybrid adapts its law.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(rename_all = "kebab-case"))]
pub enum Adaptation {
    /// Indirect (self-tuning): the base gains re-estimated online from the coil voltage and
    /// the accelerations ([`crate::controller::ff_estimator`]), the compensated law
    /// re-designed from them. The default.
    Indirect,
    /// Four filtered-x NLMS weights on the base references (the earlier default): kept for
    /// the ablation.
    FilteredX,
    /// None: the compensated fixed law alone (the `hybrid-fixed` mode).
    Off,
}

impl Adaptation {
    /// Every kind, in the order the docs list them.
    pub const ALL: [Adaptation; 3] = [Adaptation::Indirect, Adaptation::FilteredX, Adaptation::Off];

    /// The scenario name (`"indirect"`, `"filtered-x"`, `"off"`).
    pub const fn as_str(&self) -> &'static str {
        match self {
            Adaptation::Indirect => "indirect",
            Adaptation::FilteredX => "filtered-x",
            Adaptation::Off => "off",
        }
    }
}

/// Configuration of the adaptive part and its timing (the fixed law has its mass gains and
/// the plant model; the conditioning its coefficients).
///
/// With the `serde` feature this is the scenario's `[controller.hybrid]` table, the
/// estimator's fields its `[controller.hybrid.estimator]` table ([`EstimatorConfig`]): the
/// field names are the keys, a missing key takes its [`HybridConfig::DEFAULT`] value, an
/// unknown key is refused; `voltage_limit_v` is not a key (it is the plant's). Ranges are
/// checked by [`HybridConfig::validate`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(default, deny_unknown_fields))]
pub struct HybridConfig {
    /// How the law adapts (the fields below `estimator` are the filtered-x learner's).
    pub adaptation: Adaptation,
    /// The indirect adaptation's estimator.
    pub estimator: EstimatorConfig,
    /// Normalised step `mu` per reference, `(0, 0.1]`.
    pub step_size: f32,
    /// Time constant of the reference power estimates `P_j`, s, `[0.001, 60]`.
    pub power_time_s: f32,
    /// Bound on every weight, volts per reference amplitude, `(0, 1000]`.
    pub weight_max_v: f32,
    /// Time from start (or reset) to the switch-on of the adaptive part, s, `[0, 3600]`.
    pub start_s: f32,
    /// Fixed-law-only time after a fault, s, `[0, 60]`.
    pub hold_off_s: f32,
    /// Coil voltage limit, V, `(0, 1000]` (in a scenario: the plant's, not a key of the
    /// section).
    #[cfg_attr(feature = "serde", serde(skip))]
    pub voltage_limit_v: f32,
    /// Leaky learning: fraction of every weight lost per second, `[0, 10]` 1/s.
    pub weight_leak_per_s: f32,
    /// Base acceleration below which the step is scaled down (the regularisation `d_j`),
    /// m/s^2, `[1e-9, 1]`.
    pub reference_floor_mps2: f32,
    /// Time constant of the divergence guard, s, `[0.01, 60]`.
    pub divergence_s: f32,
    /// Divergence faults after which the adaptive part stays off until reset, `[1, 1000]`.
    pub max_divergences: u32,
    /// Corner of the error's weighting, Hz, `[0, 0.45 fs]`: the error is the mass velocity
    /// plus its acceleration over `2 pi error_corner_hz` (velocity below the corner,
    /// acceleration above; 0: velocity alone).
    pub error_corner_hz: f32,
}

impl HybridConfig {
    /// Defaults.
    /// - `step_size = 0.0005`: each weight's mode has a time constant of about
    ///   1 / (4 mu) = 500 samples (0.25 s at 2 kHz) where its reference is strong; the
    ///   filtered-x step must stay small against one over the path's delay, which grows to
    ///   about 220 samples at 0.5 Hz (the overdamped mass-feedback pole): 4 mu x 220 = 0.44.
    ///   Measured in the stepped-sine sweep (max |T| nominal / drifted): 0.0003
    ///   gives 0.066 / 0.076, 0.0005 0.065 / 0.074, 0.001 0.149 / 0.319, 0.003 0.30 / 0.71;
    ///   under broadband floors 0.0003-0.001 differ by less than 10 % in every band.
    /// - `power_time_s = 0.5`: a few periods of the lowest band (1 Hz), short against the
    ///   settling of an evaluation (30 s).
    /// - `weight_max_v = 100`: five times the voltage limit at the reference amplitude; the
    ///   model's own feedforward is 10.3 V at 1 mm (Kpb), so a 100 % model error is 10 V.
    /// - `start_s = 1`, `hold_off_s = 0.5`: as the paper's hybrid.
    /// - `weight_leak_per_s = 0`: four weights with the exact gradient do not random-walk
    ///   (the paper's network needs its leak for its 1 136).
    /// - `reference_floor_mps2 = 1e-5`, `divergence_s = 0.25`, `max_divergences = 3`: as fxlms.
    /// - `error_corner_hz = 5`: with the velocity alone (0) the drifted plant under a flat
    ///   acceleration floor lost 2.5x against the feedforward at 30-50 Hz (the velocity
    ///   weighs the low bands); with the acceleration alone the nominal plant lost 2x at
    ///   3-10 Hz under VC-A; with 5 Hz (15 Hz was close) every band wins on both floors.
    pub const DEFAULT: Self = Self {
        adaptation: Adaptation::Indirect,
        estimator: EstimatorConfig::DEFAULT,
        step_size: 0.0005,
        power_time_s: 0.5,
        weight_max_v: 100.0,
        start_s: 1.0,
        hold_off_s: 0.5,
        voltage_limit_v: 20.0,
        weight_leak_per_s: 0.0,
        reference_floor_mps2: 1.0e-5,
        divergence_s: 0.25,
        max_divergences: 3,
        error_corner_hz: 5.0,
    };

    /// Validate against the sampling rate, the estimator's fields too
    /// ([`EstimatorConfig::validate`], named `estimator.FIELD`); times to samples. The first
    /// bad field is named with its allowed range.
    pub fn validate(&self, fs_hz: f64) -> Result<HybridParams, ParamError> {
        in_range("fs_hz", fs_hz, 1.0, 1.0e6, "finite and in [1, 1e6] Hz")?;
        in_range("step_size", self.step_size as f64, f64::MIN_POSITIVE, 0.1, "finite and in (0, 0.1]")?;
        in_range("power_time_s", self.power_time_s as f64, 0.001, 60.0, "finite and in [0.001, 60] s")?;
        in_range("weight_max_v", self.weight_max_v as f64, f64::MIN_POSITIVE, 1000.0, "finite and in (0, 1000] V")?;
        let timing = AdaptiveTiming::validate("start_s", self.start_s, self.hold_off_s, self.voltage_limit_v, fs_hz)?;
        in_range("weight_leak_per_s", self.weight_leak_per_s as f64, 0.0, 10.0, "finite and in [0, 10] 1/s")?;
        in_range("reference_floor_mps2", self.reference_floor_mps2 as f64, 1e-9, 1.0, "finite and in [1e-9, 1] m/s^2")?;
        in_range("divergence_s", self.divergence_s as f64, 0.01, 60.0, "finite and in [0.01, 60] s")?;
        in_range("max_divergences", self.max_divergences as f64, 1.0, 1000.0, "in [1, 1000]")?;
        let corner = in_range(
            "error_corner_hz",
            self.error_corner_hz as f64,
            0.0,
            0.45 * fs_hz,
            "finite and in [0, 0.45 fs] Hz",
        )?;
        self.estimator.validate(fs_hz)?;
        Ok(HybridParams {
            adaptation: self.adaptation,
            estimator: self.estimator,
            step_size: self.step_size,
            power_alpha: (1.0 - libm::exp(-1.0 / (self.power_time_s as f64 * fs_hz))) as f32,
            weight_max_v: self.weight_max_v,
            start_samples: timing.start_samples,
            hold_off_samples: timing.hold_off_samples,
            voltage_limit_v: self.voltage_limit_v,
            keep: (1.0 - self.weight_leak_per_s as f64 / fs_hz) as f32,
            floor_mps2: self.reference_floor_mps2,
            divergence_s: self.divergence_s,
            max_divergences: self.max_divergences,
            lead_s: if corner > 0.0 { 1.0 / (2.0 * core::f64::consts::PI * corner) } else { 0.0 },
            fs_hz,
        })
    }
}

impl Default for HybridConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// A validated [`HybridConfig`], times in samples; only [`HybridConfig::validate`] makes
/// one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HybridParams {
    adaptation: Adaptation,
    estimator: EstimatorConfig,
    step_size: f32,
    power_alpha: f32,
    weight_max_v: f32,
    start_samples: u32,
    hold_off_samples: u32,
    voltage_limit_v: f32,
    keep: f32,
    floor_mps2: f32,
    divergence_s: f32,
    max_divergences: u32,
    /// `1 / (2 pi error_corner_hz)` (0 for none), s.
    lead_s: f64,
    fs_hz: f64,
}

impl HybridParams {
    /// First sample index with the adaptive part on.
    pub fn start_samples(&self) -> u32 {
        self.start_samples
    }
    /// Fixed-law-only samples after a fault.
    pub fn hold_off_samples(&self) -> u32 {
        self.hold_off_samples
    }
    /// How the law adapts.
    pub fn adaptation(&self) -> Adaptation {
        self.adaptation
    }
}

/// The three references of one (weighted) base acceleration: the integrator chain's `(x, v)`
/// and the acceleration itself, normalised.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct References {
    chain: Chain,
    jerk: f32,
}

impl References {
    #[inline]
    fn step(&mut self, c: &ConditionerCoeffs, a: f32) -> [f32; REFERENCES] {
        let (x, v) = self.chain.step(c, a);
        let j = c.differentiator.step(&mut self.jerk, a);
        let s = [x, v, a, j];
        core::array::from_fn(|j| s[j] * (1.0 / RESIDUAL_SCALES[j]))
    }
}

/// The two weighting sections in series.
#[inline]
fn weigh(w: &Section, state: &mut [f32; 2], x: f32) -> f32 {
    let [s0, s1] = state;
    w.step(s1, w.step(s0, x))
}

/// Feedforward law + the adaptive residual on the base references.
#[derive(Clone, Debug)]
pub struct HybridController {
    params: HybridParams,
    coeffs: ConditionerCoeffs,
    front: FrontEnd,
    gains: Gains,
    /// The integral of the conditioned displacement (the chain itself is the conditioner's).
    reference: References,
    /// `S^ a0` and its references.
    path: SecondaryPath,
    filtered: References,
    /// The error weighting: two high-pass sections at [`WEIGHTING_CORNER_HZ`].
    weighting: Section,
    /// Their states on the error and on `S^ a0`.
    error_hp: [f32; 2],
    path_hp: [f32; 2],
    base_hp: [f32; 2],
    /// States of `H_v` (high-pass, leaky integrator) on the path's output: the error is the
    /// mass velocity.
    velocity: [f32; 2],
    /// `1 / (2 pi ERROR_LEAD_HZ)`, s: the acceleration's share of the error.
    lead_s: f32,
    /// The leaky integral of the conditioned displacement (the fixed correction), m s.
    x_integral: f32,
    /// The filtered references of this period (the gradient).
    filtered_now: [f32; REFERENCES],
    power: [f32; REFERENCES],
    /// The fixed correction of the conditioner's integrator corners, volts per `[x0 m, X m s]`.
    correction: [f32; 3],
    /// The differentiator's state on the base acceleration (the jerk of the delay term).
    base_jerk: f32,
    /// `d_j`: the power of `r'_j` for a base acceleration at the floor.
    floor_power: [f32; REFERENCES],
    weights: [f32; REFERENCES],
    guard: DivergenceGuard,
    divergences: u32,
    pending_error: Option<f32>,
    /// The indirect adaptation: the estimator, the model's `[Kab, Kvb, Kpb]`, the gains'
    /// current deviations (volts per unit), and this period's `(a0, a1, command, accumulate)`.
    estimator: FeedforwardEstimator,
    model_gains: [f32; GAINS],
    gain_changes: [f32; GAINS],
    pending_estimate: Option<(f32, f32, f32, bool)>,
    /// `[d, 2 wc, 4 wc]`: the delay and the corner compensation of the re-designed law.
    compensation: [f32; 3],
}

impl HybridController {
    /// Build from the configuration, the conditioning coefficients (whose `fs_hz` is the
    /// sampling rate), the mass-feedback gains (their base gains are replaced by the model's
    /// feedforward), the controller's plant model (its parameters give the feedforward, the
    /// loop model the secondary path).
    pub fn new(
        cfg: &HybridConfig,
        coeffs: ConditionerCoeffs,
        mass_feedback: &Gains,
        model: &PlantParams,
        loop_model: &LoopPlant,
    ) -> Result<Self, ParamError> {
        let params = cfg.validate(coeffs.fs_hz)?;
        let model_gains = ModelFeedforward::for_plant(model)?.with_mass_feedback(mass_feedback);
        let path = SecondaryPath::new(loop_model, coeffs, &model_gains)?;
        // The command acts COMMAND_DELAY_SAMPLES late: V(t) = V*(t + d) ~ V* + d V*'.
        let d = COMMAND_DELAY_SAMPLES / coeffs.fs_hz;
        let g = model_gains;
        let gains = Gains { kvb: g.kvb + d * g.kpb, kab: g.kab + d * g.kvb, ..g };
        // d_j at 10 Hz, mid-band: |S^| |H_j| floor / scale, squared, halved (a sine's power).
        // 4096 samples resolve |S^(10 Hz)| to well under 1 % (see fxlms).
        let fs = coeffs.fs_hz;
        let s = path.gain_at(10.0, fs, 4096);
        let h = [
            {
                let x = coeffs.displacement_response(10.0);
                libm::hypot(x.re, x.im)
            },
            {
                let v = coeffs.velocity_response(10.0);
                libm::hypot(v.re, v.im)
            },
            1.0,
            {
                let j = coeffs.jerk_response(10.0);
                libm::hypot(j.re, j.im)
            },
        ];
        let hv = {
            let v = coeffs.velocity_response(10.0);
            libm::hypot(v.re, v.im) + params.lead_s
        };
        let floor_power: [f32; REFERENCES] = core::array::from_fn(|j| {
            let a = s * hv * h[j] * params.floor_mps2 as f64 / RESIDUAL_SCALES[j] as f64;
            (0.5 * a * a) as f32
        });
        if !floor_power.iter().all(|d| d.is_finite() && *d > 0.0) {
            return Err(ParamError {
                field: "secondary_path",
                value: s,
                allowed: "a model whose response at 10 Hz is finite and not zero",
            });
        }
        let weighting = Section::high_pass(2.0 * core::f64::consts::PI * WEIGHTING_CORNER_HZ, 1.0 / fs);
        let wc = coeffs.integrator_corner_rad_s();
        let correction =
            [(-2.0 * wc * model_gains.kvb) as f32, (-4.0 * wc * model_gains.kpb) as f32, (-d * model_gains.kab) as f32];
        let (l, r, ke) = (model.inductance_h, model.resistance_ohm, model.force_constant_n_per_a);
        let estimator = FeedforwardEstimator::new(
            cfg.estimator.validate(fs)?,
            [model_gains.kab, model_gains.kvb, model_gains.kpb],
            [l * model.mass_kg / ke, r * model.mass_kg / ke],
            crate::controller::ff_estimator::loop_alias_correction(loop_model, fs),
        )?;
        let mut h = Self {
            estimator,
            model_gains: [model_gains.kab as f32, model_gains.kvb as f32, model_gains.kpb as f32],
            gain_changes: [0.0; GAINS],
            pending_estimate: None,
            compensation: [d as f32, (2.0 * wc) as f32, (4.0 * wc) as f32],
            correction,
            weighting,
            error_hp: [0.0; 2],
            path_hp: [0.0; 2],
            base_hp: [0.0; 2],
            velocity: [0.0; 2],
            lead_s: params.lead_s as f32,
            x_integral: 0.0,
            base_jerk: 0.0,
            front: FrontEnd::new(coeffs, &gains, params.start_samples, params.hold_off_samples)?,
            guard: DivergenceGuard::new(params.divergence_s as f64, params.fs_hz),
            params,
            coeffs,
            gains,
            reference: References::default(),
            path,
            filtered: References::default(),
            filtered_now: [0.0; REFERENCES],
            power: [0.0; REFERENCES],
            floor_power,
            weights: [0.0; REFERENCES],
            divergences: 0,
            pending_error: None,
        };
        // Only the indirect adaptation's estimator uses them (`hybrid-fixed` is built too, once
        // per run of a robustness population, and skips the two impulse responses).
        if h.params.adaptation == Adaptation::Indirect {
            h.closed_loop_noise(loop_model)?;
        }
        Ok(h)
    }

    /// The estimator's noise products from this controller's fixed law around the loop
    /// model (`FeedforwardEstimator::set_noise_response`): an impulse of
    /// [`NOISE_IMPULSE_MPS2`] on either sensor of the model's plant at rest, the fixed law
    /// (adaptation off) closing the loop, the response scaled back to a unit impulse.
    fn closed_loop_noise(&mut self, loop_model: &LoopPlant) -> Result<(), ParamError> {
        use crate::plant::Plant;
        let rest = loop_model.at_rest(self.coeffs.fs_hz)?;
        let mut fresh = self.clone();
        fresh.params.adaptation = Adaptation::Off;
        let (mut law, mut plant, mut held) = (fresh.clone(), rest.clone(), 0.0f64);
        let a = NOISE_IMPULSE_MPS2;
        let tail = NOISE_TAIL_TIME_CONSTANTS * self.coeffs.fs_hz / self.coeffs.integrator_corner_rad_s();
        let periods = self.estimator.noise_response_periods().saturating_add(libm::ceil(tail) as u32);
        self.estimator.set_noise_response(periods, |sensor, k| {
            if k == 0 {
                law = fresh.clone();
                plant = rest.clone();
                held = 0.0;
            }
            let o = plant.outputs();
            let impulse = if k == 0 { a } else { 0.0 };
            let m0 = o.x0_ddot as f32 + if sensor == 0 { impulse } else { 0.0 };
            let m1 = o.x1_ddot as f32 + if sensor == 1 { impulse } else { 0.0 };
            let v = law.compute(m0, m1).v;
            plant.step(held);
            held = v as f64;
            (m0 / a, m1 / a, v / a)
        });
        Ok(())
    }

    /// The fixed law's seven gains (mass feedback + the model's feedforward).
    pub fn gains(&self) -> &Gains {
        &self.gains
    }

    /// The validated parameters.
    pub fn params(&self) -> &HybridParams {
        &self.params
    }

    /// The adaptive weights, volts per reference amplitude, [`REFERENCE_NAMES`] order
    /// (the filtered-x learner's; zero with the other adaptations).
    pub fn weights(&self) -> &[f32; REFERENCES] {
        &self.weights
    }

    /// The base gains `[Kab, Kvb, Kpb]` the law runs with now (the model's, plus the
    /// indirect adaptation's estimate once it is on).
    pub fn base_gains(&self) -> [f32; GAINS] {
        core::array::from_fn(|j| self.model_gains[j] + self.gain_changes[j])
    }

    /// The indirect adaptation's estimator.
    pub fn estimator(&self) -> &FeedforwardEstimator {
        &self.estimator
    }

    /// The weights, mutable (fault injection in tests).
    pub fn weights_mut(&mut self) -> &mut [f32; REFERENCES] {
        &mut self.weights
    }

    /// Faults handled since construction or reset.
    pub fn faults(&self) -> u32 {
        self.front.faults()
    }

    /// The sensors this controller runs with, for the estimator: their white noise per
    /// sample (`SensorConfig::accel_noise_rms_mps2`,
    /// [`FeedforwardEstimator::set_sensor_noise`]) and the DAC the commands go out through
    /// ([`FeedforwardEstimator::set_dac`]). Until told, the reference sensors'.
    pub fn set_sensors(&mut self, sensors: &crate::sim::SensorConfig) {
        self.estimator.set_sensor_noise(sensors.accel_noise_rms_mps2() as f32);
        self.estimator.set_dac(sensors);
    }

    /// Divergence faults since construction or reset.
    pub fn divergences(&self) -> u32 {
        self.divergences
    }

    /// Is the adaptive part in the loop for the next period?
    pub fn adaptive_active(&self) -> bool {
        self.front.active() && self.divergences < self.params.max_divergences
    }

    /// Clear the adaptive state (weights, filters, powers); the front end counts the fault.
    fn restart(&mut self) {
        self.weights = [0.0; REFERENCES];
        self.reference = References::default();
        self.filtered = References::default();
        self.path.reset();
        self.error_hp = [0.0; 2];
        self.path_hp = [0.0; 2];
        self.base_hp = [0.0; 2];
        self.velocity = [0.0; 2];
        self.filtered_now = [0.0; REFERENCES];
        self.power = [0.0; REFERENCES];
        self.guard.clear();
        self.pending_error = None;
        self.estimator.reset();
        self.gain_changes = [0.0; GAINS];
        self.pending_estimate = None;
    }

    fn fault(&mut self) {
        self.front.fault();
        self.restart();
    }
}

impl Controller for HybridController {
    fn compute(&mut self, acc_base_mps2: f32, acc_mass_mps2: f32) -> ControlOutput {
        self.pending_error = None;
        self.pending_estimate = None;
        let adaptive = self.divergences < self.params.max_divergences;
        let Some(c) = self.front.step(acc_base_mps2, acc_mass_mps2) else {
            self.restart();
            return self.front.zero_output();
        };
        let s = c.signals;
        let lim = self.params.voltage_limit_v;
        let x_int = self.coeffs.integrator.step(&mut self.x_integral, s[idx::X0]);
        let jerk = self.coeffs.differentiator.step(&mut self.base_jerk, acc_base_mps2);
        let v_l = c.v_l + self.correction[0] * s[idx::X0] + self.correction[1] * x_int + self.correction[2] * jerk;
        if !v_l.is_finite() {
            // The corrections' own states overflowed (the front end checked its law): clear
            // them as the front end clears a poisoned conditioner.
            self.x_integral = 0.0;
            self.base_jerk = 0.0;
            self.fault();
            return self.front.zero_output();
        }
        let fixed = ControlOutput { v_l, v_n: 0.0, v: saturate(v_l, lim), faults: self.front.faults() };
        match self.params.adaptation {
            Adaptation::Off => return fixed,
            Adaptation::Indirect => {
                let on = c.active && adaptive;
                let y = if on {
                    // The re-designed law's change: -(dKab Phi_a + dKvb Phi_v + dKpb Phi_p),
                    // each gain with the delay and corner compensation of the fixed law.
                    let [d, wc2, wc4] = self.compensation;
                    let phi_a = s[idx::X0_DDOT] + d * jerk;
                    let phi_v = s[idx::X0_DOT] + d * s[idx::X0_DDOT] + wc2 * s[idx::X0];
                    let phi_p = s[idx::X0] + d * s[idx::X0_DOT] + wc4 * x_int;
                    let [ga, gv, gp] = self.gain_changes;
                    (-(ga * phi_a + gv * phi_v + gp * phi_p)).clamp(-lim, lim)
                } else {
                    0.0
                };
                if !y.is_finite() {
                    self.fault();
                    return ControlOutput { faults: self.front.faults(), ..fixed };
                }
                let v = saturate(v_l + y, lim);
                self.pending_estimate = Some((acc_base_mps2, acc_mass_mps2, v, on));
                return ControlOutput { v_l, v_n: y, v, faults: self.front.faults() };
            }
            Adaptation::FilteredX => {}
        }
        let ah = weigh(&self.weighting, &mut self.base_hp, acc_base_mps2);
        let r = self.reference.step(&self.coeffs, ah);
        let sa = self.path.step(acc_base_mps2);
        // H_v of the path's output: the conditioner's velocity sections (high-pass, leaky
        // integrator), without the displacement a whole chain would also compute.
        let [hp, int] = &mut self.velocity;
        let sv = self.coeffs.integrator.step(int, self.coeffs.high_pass.step(hp, sa));
        let lead = self.lead_s;
        let sa = weigh(&self.weighting, &mut self.path_hp, sv + lead * sa);
        let e = weigh(&self.weighting, &mut self.error_hp, s[idx::X1_DOT] + lead * acc_mass_mps2);
        let rf = self.filtered.step(&self.coeffs, sa);
        if !rf.iter().all(|x| x.is_finite()) {
            self.fault();
            return ControlOutput { faults: self.front.faults(), ..fixed };
        }
        let a = self.params.power_alpha;
        for (p, x) in self.power.iter_mut().zip(&rf) {
            *p += a * (x * x - *p);
        }
        self.filtered_now = rf;
        if !(c.active && adaptive) {
            return fixed;
        }
        let mut y = 0.0f32;
        for (w, x) in self.weights.iter().zip(&r) {
            y += w * x;
        }
        match guard_output(&mut self.guard, v_l, y, lim) {
            Guarded::NonFinite => {
                self.fault();
                ControlOutput { faults: self.front.faults(), ..fixed }
            }
            Guarded::Diverged => {
                self.divergences = self.divergences.saturating_add(1);
                self.fault();
                ControlOutput { faults: self.front.faults(), ..fixed }
            }
            Guarded::Out { v_n, v, saturated } => {
                if !saturated {
                    self.pending_error = Some(e);
                }
                ControlOutput { v_l, v_n, v, faults: self.front.faults() }
            }
        }
    }

    fn learn(&mut self) {
        if let Some((a0, a1, v, on)) = self.pending_estimate.take() {
            if self.estimator.step(a0, a1, v, on) {
                let d = self.estimator.deviation();
                self.gain_changes = core::array::from_fn(|j| self.model_gains[j] * d[j]);
            } else {
                self.fault();
            }
            return;
        }
        let Some(e) = self.pending_error.take() else { return };
        let p = self.params;
        let mut next = self.weights;
        for (j, w) in next.iter_mut().enumerate() {
            let g = p.step_size * e * self.filtered_now[j] / (self.power[j] + self.floor_power[j]);
            *w = (p.keep * *w - g).clamp(-p.weight_max_v, p.weight_max_v);
        }
        if !next.iter().all(|w| w.is_finite()) {
            self.fault();
            return;
        }
        self.weights = next;
    }

    fn reset(&mut self) {
        self.front.reset();
        self.restart();
        self.x_integral = 0.0;
        self.base_jerk = 0.0;
        self.divergences = 0;
    }
}

/// The default hybrid's learned state: the filtered-x learner's four weights and the base
/// gains the law runs with (the indirect adaptation's estimate).
impl crate::digest::DigestState for HybridController {
    fn digest_state(&self, h: &mut crate::digest::Fnv1a64) {
        for &w in self.weights() {
            h.write_f32(w);
        }
        for g in self.base_gains() {
            h.write_f32(g);
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::analysis::lockin::{whole_periods_len, LockIn};
    use crate::conditioning::ConditionerConfig;
    use crate::Complex;
    use core::f64::consts::PI;

    const FS: f64 = 2000.0;

    fn mass() -> Gains {
        Gains { kv: 1000.0, ka: 10.0, ..Gains::ZERO }
    }

    fn controller(cfg: &HybridConfig) -> HybridController {
        let c = ConditionerConfig::REFERENCE.coefficients().unwrap();
        let p = PlantParams::REFERENCE;
        HybridController::new(cfg, c, &mass(), &p, &LoopPlant::OneDof(p)).unwrap()
    }

    #[test]
    fn config_errors_name_the_field() {
        let d = HybridConfig::DEFAULT;
        let cases: [(HybridConfig, &str); 8] = [
            (HybridConfig { step_size: 0.0, ..d }, "step_size"),
            (HybridConfig { step_size: f32::NAN, ..d }, "step_size"),
            (HybridConfig { power_time_s: 0.0, ..d }, "power_time_s"),
            (HybridConfig { weight_max_v: -1.0, ..d }, "weight_max_v"),
            (HybridConfig { hold_off_s: 61.0, ..d }, "hold_off_s"),
            (HybridConfig { reference_floor_mps2: 2.0, ..d }, "reference_floor_mps2"),
            (HybridConfig { max_divergences: 0, ..d }, "max_divergences"),
            (HybridConfig { error_corner_hz: 1000.0, ..d }, "error_corner_hz"),
        ];
        for (cfg, field) in cases {
            assert_eq!(cfg.validate(FS).unwrap_err().field, field);
        }
        assert!(d.validate(FS).is_ok());
    }

    /// `V_L / a0` of the fixed law at `f_hz` (mass at rest), by lock-in after settling.
    fn fixed_response(mut c: impl Controller, f_hz: f64) -> Complex<f64> {
        let w = 2.0 * PI * f_hz;
        let a0 = |k: u64| libm::sin(w * k as f64 / FS);
        let settle = (40.0 * FS) as u64; // >> 1 / wc = 3.2 s
        for k in 0..settle {
            c.compute(a0(k) as f32, 0.0);
        }
        let n = whole_periods_len(f_hz, FS, (4.0 * FS) as u64, (40.0 * FS) as u64).unwrap();
        let (mut la, mut lv) = (LockIn::new(f_hz, FS), LockIn::new(f_hz, FS));
        for k in settle..settle + n {
            la.push(a0(k));
            lv.push(c.compute(a0(k) as f32, 0.0).v_l as f64);
        }
        lv.amplitude() / la.amplitude()
    }

    #[test]
    fn the_fixed_law_is_the_models_feedforward_with_the_corners_and_the_delay_compensated() {
        // Start never reached: the fixed law alone.
        let cfg = HybridConfig { start_s: 3600.0, ..HybridConfig::DEFAULT };
        let p = PlantParams::REFERENCE;
        let ff = ModelFeedforward::for_plant(&p).unwrap();
        let coeffs = ConditionerConfig::REFERENCE.coefficients().unwrap();
        let plain = crate::controller::feedforward::Feedforward::new(&p, &mass(), coeffs, 20.0).unwrap();
        for (f, bound) in [(1.0, 0.03), (3.0, 0.006), (10.0, 0.008), (40.0, 0.05)] {
            let s = Complex::new(0.0, 2.0 * PI * f);
            // The ideal command for a0, acting 1.5 samples later: -(Kpb/s^2 + Kvb/s + Kab) e^{s d}.
            let th = s.im * COMMAND_DELAY_SAMPLES / FS;
            let ideal = -(Complex::new(ff.kpb, 0.0) / (s * s) + Complex::new(ff.kvb, 0.0) / s + ff.kab)
                * Complex::new(libm::cos(th), libm::sin(th));
            let norm = |z: Complex<f64>| libm::hypot(z.re, z.im);
            let err = |h: Complex<f64>| norm(h - ideal) / norm(ideal);
            let (ours, theirs) = (err(fixed_response(controller(&cfg), f)), err(fixed_response(plain, f)));
            std::println!("{f} Hz: relative error {ours:.5} (plain feedforward {theirs:.5})");
            // Second order in wc / w for the corners (10 (wc/w)^2: 2.5 % at 1 Hz), (w d)^2 / 2
            // for the delay (2.8 % at 40 Hz), the bilinear map's warping in between.
            assert!(ours < bound, "{f} Hz: {ours}");
            assert!(ours < theirs, "{f} Hz: {ours} vs the plain feedforward's {theirs}");
        }
    }

    /// The filtered-x learner (the ablation's): its weights.
    const FILTERED_X: HybridConfig = HybridConfig { adaptation: Adaptation::FilteredX, ..HybridConfig::DEFAULT };

    #[test]
    fn fixed_law_alone_until_the_start_then_the_weights_move() {
        let cfg = HybridConfig { start_s: 0.5, ..FILTERED_X };
        let mut c = controller(&cfg);
        let start = c.params().start_samples() as u64;
        for k in 0..2 * start {
            // 0.1 m/s^2 at 5 Hz from the top of the stroke (the base at rest, as the sweep
            // starts: a sine from zero would start with a velocity step the 3.2 s
            // integrators turn into a ramp of the displacement estimate): 0.1 mm, about
            // 1.3 V of feedforward.
            let a0 = -0.1 * libm::cos(2.0 * PI * 5.0 * k as f64 / FS) as f32;
            let out = c.compute(a0, 0.01 * a0);
            c.learn();
            if k < start {
                assert_eq!(out.v_n, 0.0, "sample {k}");
            }
        }
        assert_eq!((c.faults(), c.divergences()), (0, 0));
        assert!(c.weights().iter().any(|w| *w != 0.0), "{:?}", c.weights());
    }

    #[test]
    fn non_finite_inputs_are_faults_with_a_hold_off_and_cleared_weights() {
        let cfg = HybridConfig { start_s: 0.0, hold_off_s: 0.01, ..FILTERED_X };
        let mut c = controller(&cfg);
        for k in 0..200 {
            let a0 = -0.1 * libm::cos(2.0 * PI * 5.0 * k as f64 / FS) as f32;
            c.compute(a0, 0.01 * a0);
            c.learn();
        }
        assert!(c.weights().iter().any(|w| *w != 0.0));
        let out = c.compute(f32::NAN, 0.0);
        assert_eq!((out.v, out.faults), (0.0, 1));
        assert_eq!(c.weights(), &[0.0; REFERENCES]);
        assert!(!c.adaptive_active());
        // 0.01 s = 20 samples of the fixed law, then adaptive again.
        for _ in 0..20 {
            assert_eq!(c.compute(0.1, 0.0).v_n, 0.0);
        }
        assert!(c.adaptive_active());
        // A weight poisoned from outside is caught at the next output.
        c.weights_mut()[0] = f32::INFINITY;
        let out = c.compute(0.1, 0.0);
        assert!(out.v.is_finite() && out.faults == 2, "{out:?}");
    }

    #[test]
    fn deterministic_and_reset_restarts() {
        let run = |c: &mut HybridController| -> std::vec::Vec<u32> {
            (0..4000)
                .map(|k| {
                    let a0 = libm::sin(2.0 * PI * 7.0 * k as f64 / FS) as f32;
                    let v = c.compute(a0, 0.02 * libm::cos(2.0 * PI * 7.0 * k as f64 / FS) as f32).v;
                    c.learn();
                    v.to_bits()
                })
                .collect()
        };
        let mut c = controller(&HybridConfig::DEFAULT);
        let first = run(&mut c);
        c.reset();
        assert_eq!(run(&mut c), first);
        assert_eq!(run(&mut controller(&HybridConfig::DEFAULT)), first);
    }
}
