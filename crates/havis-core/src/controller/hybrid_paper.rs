//! The `hybrid-paper` mode, the hybrid controller of paper section 3: linear law (eq. 23)
//! plus an online-trained network, `V = sat(V_L + V_N)`.
//!
//! # Design
//! Owns the per-sample state (conditioner, delay line, network, counters) and a validated
//! copy of its configuration ([`HybridPaperParams`], built once from [`HybridPaperConfig`] by
//! [`HybridPaperController::new`]; the per-sample path only reads it).
//!
//! One period, in the order of [`Controller`]:
//! - [`Controller::compute`]: accelerations (m/s^2) -> conditioning -> the 7 signals (SI) ->
//!   `V_L` (volts) -> normalise, push into the delay line -> network forward on the
//!   newest-first window (borrowed from the ring, no copy) -> `V_N` (0 before the hybrid
//!   start and during a hold-off) -> `V = sat(V_L + V_N)`, volts at the coil, never non-finite.
//! - [`Controller::learn`]: one back-propagation step with `V_L` as the error
//!   ([`crate::nn::mlp`]), only if this period's forward pass ran and was finite.
//!
//! Mode timing (sample `k = 0` is the first `compute` after construction or reset): linear
//! only while `k < hybrid_start_samples` (1 s default, as in the paper's experiment), then
//! hybrid.
//!
//! Anti-windup: no learning step in a period where `V_L + V_N` is beyond the voltage limit
//! and `V_L` points further out (the network's own output clamp has the same rule).
//!
//! Health: a non-finite acceleration, `V_L`, network output or learning step is a fault. The
//! fault counter is incremented, the network is re-initialised (seed or initial weights),
//! the delay line is cleared, and the linear controller runs alone for `hold_off_samples`
//! before the network is used and trained again. A non-finite acceleration is not fed to the
//! conditioner (its filter states stay clean) and that sample outputs 0 V; a non-finite
//! `V_L` (poisoned filters) also clears the conditioner and outputs 0 V.
//!
//! Cost at the reference size (70 inputs, 16 hidden): about 2.9 kFLOP per period with the
//! default 8 update blocks (4.9 k moving every weight), see `benches/nn_step.rs`.

use crate::conditioning::{ConditionerCoeffs, SIGNALS};
use crate::controller::front_end::{AdaptiveTiming, FrontEnd};
use crate::controller::gains::Gains;
use crate::controller::linear::saturate;
use crate::controller::{ControlOutput, Controller};
use crate::nn::normalise::REFERENCE_SCALES;
use crate::nn::{DelayLine, Mlp, MlpLimits, MlpWeights, Normaliser, StepError};
use crate::params::{in_range, ParamError};

/// Field names of [`HybridPaperConfig::input_scales`], signal order.
const SCALE_FIELDS: [&str; SIGNALS] = [
    "input_scales.x0",
    "input_scales.x0_dot",
    "input_scales.x0_ddot",
    "input_scales.x1",
    "input_scales.x1_dot",
    "input_scales.x1_ddot",
    "input_scales.x1_dddot",
];

/// Configuration of the neural part and of the mode timing (the linear law and the
/// conditioning have their own: [`Gains`], [`ConditionerCoeffs`]).
///
/// With the `serde` feature this is the scenario's `[controller.hybrid_paper]` table: the
/// field names are the keys, a missing key takes its [`HybridPaperConfig::DEFAULT`] value, an
/// unknown key is refused. Not keys: `seed` (the scenario's), `voltage_limit_v` (the
/// plant's), `input_scales` and `update_blocks` (`DEFAULT`'s: the inputs' normalisation and
/// the M4F's per-sample budget are set with them). Ranges are checked by
/// [`HybridPaperConfig::validate`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(default, deny_unknown_fields))]
pub struct HybridPaperConfig {
    /// NLMS step `lr`, the fraction of `V_L` the network takes over per sample for the
    /// current input pattern (dimensionless, `(0, 1]`; see [`crate::nn::mlp`]).
    pub learning_rate: f32,
    /// Bound on every weight, `(0, 1000]`.
    pub weight_max: f32,
    /// Time from start (or reset) to the switch to hybrid mode, s, `[0, 3600]`.
    pub hybrid_start_s: f32,
    /// Linear-only time after a fault, s, `[0, 60]`.
    pub hold_off_s: f32,
    /// Seed of the network initialisation (also used after a fault).
    #[cfg_attr(feature = "serde", serde(skip))]
    pub seed: u64,
    /// Coil voltage limit for `V` and for `V_N`, V, `(0, 1000]`.
    #[cfg_attr(feature = "serde", serde(skip))]
    pub voltage_limit_v: f32,
    /// Train the network biases (default `false`: an odd network, no DC output; see
    /// [`Mlp::with_bias_learning`]).
    pub learn_biases: bool,
    /// Reference amplitude per signal (SI units, conditioner order) that normalises the
    /// network inputs to about 1; each in `[1e-12, 1e12]`.
    #[cfg_attr(feature = "serde", serde(skip))]
    pub input_scales: [f32; SIGNALS],
    /// Leaky learning: fraction of every weight lost per second, `[0, 10]` 1/s (0: none).
    /// See [`Mlp::leak_next_unit`].
    pub weight_leak_per_s: f32,
    /// Blocks of hidden units whose input weights are stepped in turn, one block per
    /// learning step, with `update_blocks` times the step (see [`Mlp::with_update_blocks`]);
    /// 1 steps every weight. In `[1, 1024]`. The count used is at most the network's hidden
    /// units (one unit per block) and at most `1 / learning_rate`: a moved block's step is
    /// `update_blocks * learning_rate` of the error in the worst case (one block carrying
    /// the whole gradient), kept within the NLMS range of a full step (`<= 1`), so a large
    /// learning rate steps every weight.
    #[cfg_attr(feature = "serde", serde(skip))]
    pub update_blocks: usize,
}

impl HybridPaperConfig {
    /// Defaults.
    /// - `learning_rate = 0.02`: the network absorbs 2 % of the remaining `V_L` per sample
    ///   for a repeated pattern, a time constant of about 50 samples (25 ms at 2 kHz) per
    ///   input direction; well inside the paper's "most of V within 0.5 s" and a decade below
    ///   NLMS's stability limit of 2, so that the closed loop (the plant reacts to `V_N`
    ///   while the network learns) sees a slow adaptation. To be tuned in the closed-loop sweep.
    /// - `weight_max = 32`: `w2` is volts per unit activation; 32 lets a single hidden unit
    ///   drive the full 20 V with margin; for `w1` on unit-scale inputs it is far into tanh
    ///   saturation: a bound, never an operating point.
    /// - `hybrid_start_s = 1`: the paper runs the linear controller alone for the first 1 s.
    /// - `hold_off_s = 0.5`: the paper's network takeover time; the linear loop alone for as
    ///   long re-settles before a fresh network starts learning.
    /// - `voltage_limit_v = 20`: the amplifier on the paper's 40 V supply.
    /// - `learn_biases = false`: the conditioned signals are AC-coupled (high-passed
    ///   integrators), so a DC part of `V_N` (a static push on the mass) never shows in `V_L`
    ///   and a trained bias can drift. Held at 0, the network is odd. (Observed in a
    ///   closed-loop run on the reference linear plant: a DC part of V_N still appears while
    ///   the conditioner's 3.2 s integrator transients carry DC into the inputs, i.e. for a
    ///   hybrid start before they have settled, and briefly after the switch-on.)
    /// - `input_scales`: [`REFERENCE_SCALES`] (derived from the reference sweep).
    /// - `weight_leak_per_s = 0.5`: a 2 s time constant, four times the paper's 0.5 s
    ///   takeover. Without a leak a continuous sweep's weights random-walk along the
    ///   sensor-noise directions: in the reference sweep |T| went erratic between 0.002 and
    ///   0.05 from 40 to 50 Hz (and up to 1 with the noise grown over a whole sweep); with
    ///   it |T| stays between 0.003 and 0.01 there, at the price of a residual V_L of a few
    ///   per cent of V_N (leak against learning rate) that leaves |T| near 0.01 mid-band.
    /// - `update_blocks = 8`: the input weights of 2 of the 16 reference units move per
    ///   sample (8x the step, each pair once every 8 samples; `w2` every sample), 1/8 of the
    ///   per-weight update work, the largest part of a Cortex-M4F step. Isolation unchanged
    ///   within the bounds of `tests/tests/hybrid_closed_loop.rs`: in the reference sweep max
    ///   |T| 0.190 / 0.181 (nominal / drifted) against 0.190 / 0.180 with every weight
    ///   stepped, median |T| above 1 Hz within 1.3 %; point by point 0.65-1.16 times, the
    ///   extremes near 46 Hz where |T| is 0.007.
    pub const DEFAULT: Self = Self {
        learning_rate: 0.02,
        weight_max: 32.0,
        hybrid_start_s: 1.0,
        hold_off_s: 0.5,
        seed: 0x0048_4156_4953, // "HAVIS" in ASCII
        voltage_limit_v: 20.0,
        learn_biases: false,
        input_scales: REFERENCE_SCALES,
        weight_leak_per_s: 0.5,
        update_blocks: 8,
    };

    /// Validate against the sampling rate `fs_hz` and convert times to sample counts.
    /// The first bad field is named with its allowed range.
    pub fn validate(&self, fs_hz: f64) -> Result<HybridPaperParams, ParamError> {
        in_range("fs_hz", fs_hz, 1.0, 1.0e6, "finite and in [1, 1e6] Hz")?;
        in_range("learning_rate", self.learning_rate as f64, f64::MIN_POSITIVE, 1.0, "finite and in (0, 1]")?;
        in_range("weight_max", self.weight_max as f64, f64::MIN_POSITIVE, 1000.0, "finite and in (0, 1000]")?;
        let timing = AdaptiveTiming::validate(
            "hybrid_start_s",
            self.hybrid_start_s,
            self.hold_off_s,
            self.voltage_limit_v,
            fs_hz,
        )?;
        in_range("weight_leak_per_s", self.weight_leak_per_s as f64, 0.0, 10.0, "finite and in [0, 10] 1/s")?;
        if !(1..=1024).contains(&self.update_blocks) {
            return Err(ParamError {
                field: "update_blocks",
                value: self.update_blocks as f64,
                allowed: "in [1, 1024]",
            });
        }
        // At most 1 / learning_rate blocks (>= 1: learning_rate <= 1), see the field.
        let update_blocks = self.update_blocks.min(libm::floor(1.0 / self.learning_rate as f64) as usize);
        let normaliser = Normaliser::new(&self.input_scales, &SCALE_FIELDS)?;
        let limits = MlpLimits::new(self.weight_max, self.voltage_limit_v)?;
        Ok(HybridPaperParams {
            weight_leak_per_sample: (self.weight_leak_per_s as f64 / fs_hz) as f32,
            learning_rate: self.learning_rate,
            learn_biases: self.learn_biases,
            hybrid_start_samples: timing.start_samples,
            hold_off_samples: timing.hold_off_samples,
            seed: self.seed,
            voltage_limit_v: self.voltage_limit_v,
            limits,
            normaliser,
            update_blocks,
        })
    }
}

impl Default for HybridPaperConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// A validated [`HybridPaperConfig`], times in samples; only [`HybridPaperConfig::validate`] makes one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HybridPaperParams {
    weight_leak_per_sample: f32,
    learning_rate: f32,
    learn_biases: bool,
    hybrid_start_samples: u32,
    hold_off_samples: u32,
    seed: u64,
    voltage_limit_v: f32,
    limits: MlpLimits,
    normaliser: Normaliser<SIGNALS>,
    update_blocks: usize,
}

impl HybridPaperParams {
    /// NLMS step.
    pub fn learning_rate(&self) -> f32 {
        self.learning_rate
    }
    /// First sample index of hybrid mode.
    pub fn hybrid_start_samples(&self) -> u32 {
        self.hybrid_start_samples
    }
    /// Linear-only samples after a fault.
    pub fn hold_off_samples(&self) -> u32 {
        self.hold_off_samples
    }
    /// Coil voltage limit, V.
    pub fn voltage_limit_v(&self) -> f32 {
        self.voltage_limit_v
    }
}

/// Per-call factor of [`Mlp::leak_next_unit`] for `hidden` units: each unit is visited once
/// every `hidden` samples, so it loses `hidden` samples' worth of leak at once (>= 0).
fn leak_keep(p: &HybridPaperParams, hidden: usize) -> f32 {
    let k = 1.0 - p.weight_leak_per_sample * hidden as f32;
    if k > 0.0 {
        k
    } else {
        0.0
    }
}

/// Where a fresh network comes from (at construction, reset and after a fault).
#[derive(Clone, Copy, Debug)]
enum Init<const INPUTS: usize, const HIDDEN: usize> {
    /// [`MlpWeights::seeded`].
    Seed(u64),
    /// A trained set, e.g. in flash.
    Weights(&'static MlpWeights<INPUTS, HIDDEN>),
}

/// Linear controller + tapped-delay-line network, `TAPS` samples of the 7 signals
/// (`INPUTS == 7 TAPS`, checked at compile time), `HIDDEN` tanh units.
#[derive(Clone, Debug)]
pub struct HybridPaperController<const TAPS: usize, const INPUTS: usize, const HIDDEN: usize> {
    params: HybridPaperParams,
    /// Factor applied to one hidden unit per learning step (each unit once every HIDDEN
    /// steps): `1 - HIDDEN * leak per sample`.
    leak_keep: f32,
    /// Conditioning, the linear law, mode timing, hold-off and the fault count.
    front: FrontEnd,
    init: Init<INPUTS, HIDDEN>,
    delay: DelayLine<SIGNALS, TAPS>,
    net: Mlp<INPUTS, HIDDEN>,
    /// `V_L` of this period if its forward pass ran and was finite: what `learn` uses.
    pending_v_l: Option<f32>,
    /// Sign of this period's saturation of `V_L + V_N` (+1 above, -1 below, 0 inside).
    saturated: i8,
}

/// The reference size: 7 signals x 10 taps = 70 inputs, 16 hidden units.
pub type ReferenceHybridPaper = HybridPaperController<10, 70, 16>;

impl<const TAPS: usize, const INPUTS: usize, const HIDDEN: usize> HybridPaperController<TAPS, INPUTS, HIDDEN> {
    /// Build from the hybrid configuration, the conditioning coefficients (whose `fs_hz` is
    /// the sampling rate) and the linear gains.
    pub fn new(cfg: &HybridPaperConfig, coeffs: ConditionerCoeffs, gains: &Gains) -> Result<Self, ParamError> {
        const { assert!(INPUTS == SIGNALS * TAPS, "INPUTS must be 7 * TAPS") };
        let params = cfg.validate(coeffs.fs_hz)?;
        Ok(Self {
            leak_keep: leak_keep(&params, HIDDEN),
            params,
            front: FrontEnd::new(coeffs, gains, params.hybrid_start_samples, params.hold_off_samples)?,
            init: Init::Seed(params.seed),
            delay: DelayLine::new(),
            net: Self::network_for(&params, Mlp::seeded(params.seed, params.limits))?,
            pending_v_l: None,
            saturated: 0,
        })
    }

    /// As [`HybridPaperController::new`], starting (and restarting after a fault) from a trained
    /// weight set instead of the seed. Refused if a weight is non-finite or beyond
    /// `weight_max`.
    pub fn with_initial_weights(
        cfg: &HybridPaperConfig,
        coeffs: ConditionerCoeffs,
        gains: &Gains,
        weights: &'static MlpWeights<INPUTS, HIDDEN>,
    ) -> Result<Self, ParamError> {
        let mut c = Self::new(cfg, coeffs, gains)?;
        if let Some(bad) = weights.iter().find(|w| !(w.is_finite() && w.abs() <= cfg.weight_max)) {
            return Err(ParamError {
                field: "initial_weights",
                value: *bad as f64,
                allowed: "finite and within +/- weight_max",
            });
        }
        c.init = Init::Weights(weights);
        c.restart_network();
        Ok(c)
    }

    /// The validated parameters.
    pub fn params(&self) -> &HybridPaperParams {
        &self.params
    }

    /// The network (weights for logging or saving).
    pub fn network(&self) -> &Mlp<INPUTS, HIDDEN> {
        &self.net
    }

    /// The network's current input window (normalised, newest first): the input of this
    /// period's forward pass.
    pub fn input_window(&self) -> Option<&[f32; INPUTS]> {
        self.delay.window_array::<INPUTS>()
    }

    /// The network, mutable (fault injection in tests, loading weights at run time). A
    /// non-finite weight written here is caught as a fault at the next forward pass.
    pub fn network_mut(&mut self) -> &mut Mlp<INPUTS, HIDDEN> {
        &mut self.net
    }

    /// Faults handled since construction or reset.
    pub fn faults(&self) -> u32 {
        self.front.faults()
    }

    /// Is the network in the loop this period (past the start, no hold-off)?
    pub fn network_active(&self) -> bool {
        self.front.active()
    }

    /// Linear-only samples left after the last fault.
    pub fn hold_off_remaining(&self) -> u32 {
        self.front.hold_off_remaining()
    }

    /// `net` with the configured bias learning and update blocks (at most one per unit).
    fn network_for(p: &HybridPaperParams, net: Mlp<INPUTS, HIDDEN>) -> Result<Mlp<INPUTS, HIDDEN>, ParamError> {
        net.with_bias_learning(p.learn_biases).with_update_blocks(p.update_blocks.min(HIDDEN))
    }

    fn restart_network(&mut self) {
        match self.init {
            Init::Seed(s) => self.net.reseed(s),
            Init::Weights(w) => {
                // The block count was accepted by `new`: this cannot fail.
                if let Ok(n) = Self::network_for(&self.params, Mlp::from_weights(*w, self.params.limits)) {
                    self.net = n;
                }
            }
        }
    }

    /// After a fault (counted by the front end): a fresh network, an empty delay line.
    fn restart(&mut self) {
        self.restart_network();
        self.delay.clear();
        self.pending_v_l = None;
    }

    fn fault(&mut self) {
        self.front.fault();
        self.restart();
    }
}

impl<const TAPS: usize, const INPUTS: usize, const HIDDEN: usize> Controller
    for HybridPaperController<TAPS, INPUTS, HIDDEN>
{
    fn compute(&mut self, acc_base_mps2: f32, acc_mass_mps2: f32) -> ControlOutput {
        self.pending_v_l = None;
        let Some(c) = self.front.step(acc_base_mps2, acc_mass_mps2) else {
            self.restart();
            return self.front.zero_output();
        };
        let (s, v_l, active) = (c.signals, c.v_l, c.active);
        self.delay.push(&self.params.normaliser.apply(&s));
        let mut v_n = 0.0;
        if active {
            // Always Some: INPUTS == SIGNALS * TAPS is asserted at compile time in `new`.
            if let Some(input) = self.delay.input::<INPUTS>() {
                let y = self.net.forward_input(&input);
                if y.is_finite() {
                    v_n = y;
                    self.pending_v_l = Some(v_l);
                } else {
                    self.fault();
                }
            }
        }
        // v_l and v_n are finite here; saturate maps anything else to 0 V regardless.
        let sum = v_l + v_n;
        let lim = self.params.voltage_limit_v;
        self.saturated = if sum > lim {
            1
        } else if sum < -lim {
            -1
        } else {
            0
        };
        let v = saturate(sum, lim);
        ControlOutput { v_l, v_n, v, faults: self.front.faults() }
    }

    fn learn(&mut self) {
        let Some(v_l) = self.pending_v_l.take() else { return };
        // Anti-windup on the total command: when V is saturated and V_L asks for more in
        // the same direction, a larger V_N cannot reach the plant; learning it would only
        // wind the network up against the voltage limit.
        if (self.saturated > 0 && v_l > 0.0) || (self.saturated < 0 && v_l < 0.0) {
            return;
        }
        let Some(x) = self.delay.window_array::<INPUTS>() else { return };
        // NoForward cannot happen (pending only after a good forward); NonFinite is a fault.
        if let Err(StepError::NonFinite) = self.net.backward_update_with(x, v_l, self.params.learning_rate) {
            self.fault();
            return;
        }
        self.net.leak_next_unit(self.leak_keep);
    }

    fn reset(&mut self) {
        self.front.reset();
        self.delay.clear();
        self.restart_network();
        self.pending_v_l = None;
        self.saturated = 0;
    }
}

/// The hybrid controller's learned state: every network weight, `weights_flat` order.
impl<const TAPS: usize, const INPUTS: usize, const HIDDEN: usize> crate::digest::DigestState
    for HybridPaperController<TAPS, INPUTS, HIDDEN>
{
    fn digest_state(&self, h: &mut crate::digest::Fnv1a64) {
        for w in self.network().weights_flat() {
            h.write_f32(w);
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::conditioning::ConditionerConfig;
    use crate::controller::linear::LinearLoop;
    use std::vec::Vec;

    /// Velocity feedback plus the cancelling Kpb: a simple, stable-looking gain set; these
    /// tests exercise the controller's logic, not the loop's stability.
    const GAINS: Gains = Gains { kp: 0.0, kv: 500.0, ka: 5.0, kj: 0.0, kpb: 10_285.0, kvb: 10.0, kab: -5.0 };

    fn coeffs() -> ConditionerCoeffs {
        ConditionerConfig::REFERENCE.coefficients().unwrap()
    }

    fn cfg(start_s: f32, hold_s: f32) -> HybridPaperConfig {
        HybridPaperConfig { hybrid_start_s: start_s, hold_off_s: hold_s, ..HybridPaperConfig::DEFAULT }
    }

    /// Open-loop accelerations: a 10 Hz base motion of 0.5 m/s^2 and a mass response
    /// that depends on the command through a crude one-sample model (enough to make the
    /// network's inputs and error move).
    fn acc(k: usize, v: f32) -> (f32, f32) {
        let t = k as f32 / 2000.0;
        let ab = 0.5 * libm::sinf(2.0 * core::f32::consts::PI * 10.0 * t);
        (ab, 0.8 * ab + 0.01 * v)
    }

    #[test]
    fn config_errors_name_the_field() {
        let fs = 2000.0;
        assert!(HybridPaperConfig::DEFAULT.validate(fs).is_ok());
        let bad = |c: HybridPaperConfig| c.validate(fs).unwrap_err().field;
        assert_eq!(bad(HybridPaperConfig { learning_rate: 0.0, ..HybridPaperConfig::DEFAULT }), "learning_rate");
        assert_eq!(bad(HybridPaperConfig { learning_rate: 1.5, ..HybridPaperConfig::DEFAULT }), "learning_rate");
        assert_eq!(bad(HybridPaperConfig { weight_max: f32::NAN, ..HybridPaperConfig::DEFAULT }), "weight_max");
        assert_eq!(bad(HybridPaperConfig { hybrid_start_s: -1.0, ..HybridPaperConfig::DEFAULT }), "hybrid_start_s");
        assert_eq!(bad(HybridPaperConfig { hold_off_s: f32::INFINITY, ..HybridPaperConfig::DEFAULT }), "hold_off_s");
        assert_eq!(bad(HybridPaperConfig { voltage_limit_v: 0.0, ..HybridPaperConfig::DEFAULT }), "voltage_limit_v");
        let mut s = REFERENCE_SCALES;
        s[6] = 0.0;
        assert_eq!(bad(HybridPaperConfig { input_scales: s, ..HybridPaperConfig::DEFAULT }), "input_scales.x1_dddot");
        assert_eq!(HybridPaperConfig::DEFAULT.validate(f64::NAN).unwrap_err().field, "fs_hz");
        for b in [0, 1025] {
            assert_eq!(bad(HybridPaperConfig { update_blocks: b, ..HybridPaperConfig::DEFAULT }), "update_blocks");
        }
        let p = HybridPaperConfig::DEFAULT.validate(fs).unwrap();
        assert_eq!(p.hybrid_start_samples(), 2000);
        assert_eq!(p.hold_off_samples(), 1000);
        // An invalid gain is reported by the linear controller's own name.
        let g = Gains { kv: f64::NAN, ..GAINS };
        assert_eq!(ReferenceHybridPaper::new(&HybridPaperConfig::DEFAULT, coeffs(), &g).unwrap_err().field, "Kv");
    }

    #[test]
    fn linear_only_until_the_start_then_the_network_learns() {
        let mut h = ReferenceHybridPaper::new(&cfg(0.05, 0.01), coeffs(), &GAINS).unwrap();
        let mut lin = LinearLoop::new(coeffs(), &GAINS, 20.0).unwrap();
        let start = h.params().hybrid_start_samples() as usize;
        assert_eq!(start, 100);
        let mut v = 0.0;
        let mut vn_max = 0.0f32;
        for k in 0..2000 {
            let (ab, am) = acc(k, v);
            let o = h.compute(ab, am);
            h.learn();
            let ol = lin.compute(ab, am);
            if k < start {
                // Exactly the lead's linear loop: same conditioning, law and saturation.
                assert_eq!(o.v_n, 0.0, "k {k}");
                assert_eq!(o.v.to_bits(), ol.v.to_bits(), "k {k}");
            } else {
                vn_max = vn_max.max(o.v_n.abs());
            }
            assert!(o.v.is_finite() && o.v.abs() <= 20.0);
            assert_eq!(o.faults, 0);
            v = o.v;
        }
        // The seeded network starts at exactly 0 V and must have learned something.
        assert!(vn_max > 0.1, "{vn_max}");
    }

    #[test]
    fn nan_weight_mid_run_resets_holds_off_and_resumes() {
        let hold = 0.05; // 100 samples at 2 kHz
        let mut h = ReferenceHybridPaper::new(&cfg(0.0, hold), coeffs(), &GAINS).unwrap();
        let hold_n = h.params().hold_off_samples() as usize;
        assert_eq!(hold_n, 100);
        let mut v = 0.0;
        let step = |h: &mut ReferenceHybridPaper, k: usize, v: &mut f32| {
            let (ab, am) = acc(k, *v);
            let o = h.compute(ab, am);
            h.learn();
            assert!(o.v.is_finite() && o.v.abs() <= 20.0, "k {k}: {o:?}");
            *v = o.v;
            o
        };
        for k in 0..1000 {
            step(&mut h, k, &mut v);
        }
        let learned: Vec<f32> = h.network().weights_flat().collect();
        h.network_mut().weights_mut().w2[3] = f32::NAN;
        let o = step(&mut h, 1000, &mut v);
        assert_eq!(o.faults, 1);
        assert_eq!(o.v_n, 0.0);
        assert_eq!(o.v, saturate(o.v_l, 20.0)); // the linear controller alone
        assert!(h.network().weights().is_finite());
        let fresh: Vec<f32> = h.network().weights_flat().collect();
        assert_ne!(fresh, learned);
        assert_eq!(h.network().weights(), &MlpWeights::seeded(HybridPaperConfig::DEFAULT.seed));
        // Hold-off: exactly hold_n more linear-only samples, network untouched.
        for k in 1001..1001 + hold_n {
            let o = step(&mut h, k, &mut v);
            assert_eq!(o.v_n, 0.0, "k {k}");
            assert_eq!(o.v, saturate(o.v_l, 20.0));
            assert_eq!(o.faults, 1);
        }
        assert_eq!(h.network().weights_flat().collect::<Vec<_>>(), fresh);
        // Then learning resumes.
        let mut vn_max = 0.0f32;
        for k in 1001 + hold_n..3000 {
            vn_max = vn_max.max(step(&mut h, k, &mut v).v_n.abs());
        }
        assert!(vn_max > 0.1, "{vn_max}");
        assert_ne!(h.network().weights_flat().collect::<Vec<_>>(), fresh);
        assert_eq!(h.faults(), 1);
    }

    #[test]
    fn non_finite_accelerations_never_reach_the_dac() {
        let mut h = ReferenceHybridPaper::new(&cfg(0.0, 0.01), coeffs(), &GAINS).unwrap();
        let mut v = 0.0;
        for k in 0..500 {
            let (ab, am) = acc(k, v);
            v = h.compute(ab, am).v;
            h.learn();
        }
        for (n, bad) in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY].into_iter().enumerate() {
            let o = h.compute(bad, 0.1);
            assert_eq!((o.v, o.v_l, o.v_n), (0.0, 0.0, 0.0));
            assert_eq!(o.faults, 2 * n as u32 + 1);
            h.learn();
            let o = h.compute(0.1, bad);
            assert_eq!(o.v, 0.0);
            assert_eq!(o.faults, 2 * n as u32 + 2);
            h.learn();
        }
        // The conditioner was never fed the bad samples: the next outputs are finite.
        // Finite but absurd accelerations: saturated, still finite.
        for k in 0..2000 {
            let (ab, am) = acc(k, v);
            let o = h.compute(ab * 1e30, am * -1e30);
            h.learn();
            assert!(o.v.is_finite() && o.v.abs() <= 20.0, "k {k}: {o:?}");
            v = 0.0;
        }
    }

    #[test]
    fn deterministic_and_reset_restarts() {
        let run = |h: &mut ReferenceHybridPaper| {
            let mut v = 0.0;
            let mut out = Vec::new();
            for k in 0..3000 {
                let (ab, am) = acc(k, v);
                let o = h.compute(ab, am);
                h.learn();
                v = o.v;
                out.push((o.v.to_bits(), o.v_n.to_bits()));
            }
            out
        };
        let mut a = ReferenceHybridPaper::new(&cfg(0.1, 0.0), coeffs(), &GAINS).unwrap();
        let mut b = a.clone();
        let ra = run(&mut a);
        assert_eq!(ra, run(&mut b));
        a.reset();
        assert_eq!(ra, run(&mut a));
        let mut c =
            ReferenceHybridPaper::new(&HybridPaperConfig { seed: 7, ..cfg(0.1, 0.0) }, coeffs(), &GAINS).unwrap();
        assert_ne!(ra, run(&mut c));
    }

    #[test]
    fn update_blocks_are_capped_by_the_hidden_units_and_the_learning_rate() {
        let blocks =
            |c: &HybridPaperConfig| ReferenceHybridPaper::new(c, coeffs(), &GAINS).unwrap().network().update_blocks();
        assert_eq!(blocks(&HybridPaperConfig::DEFAULT), 8);
        assert_eq!(blocks(&HybridPaperConfig { update_blocks: 40, ..HybridPaperConfig::DEFAULT }), 16); // one unit each
        assert_eq!(blocks(&HybridPaperConfig { learning_rate: 0.3, ..HybridPaperConfig::DEFAULT }), 3); // floor(1 / 0.3)
        assert_eq!(blocks(&HybridPaperConfig { learning_rate: 1.0, ..HybridPaperConfig::DEFAULT }), 1);
        let small = HybridPaperController::<2, 14, 3>::new(&HybridPaperConfig::DEFAULT, coeffs(), &GAINS).unwrap();
        assert_eq!(small.network().update_blocks(), 3);
        // Kept through a fault's restart from flashed weights.
        static W: MlpWeights<14, 3> = MlpWeights { w1: [[0.05; 14]; 3], b1: [0.0; 3], w2: [1.0; 3], b2: 0.0 };
        let mut h =
            HybridPaperController::<2, 14, 3>::with_initial_weights(&cfg(0.0, 0.0), coeffs(), &GAINS, &W).unwrap();
        h.network_mut().weights_mut().b2 = f32::NAN;
        assert_eq!(h.compute(0.1, 0.1).faults, 1);
        assert_eq!(h.network().update_blocks(), 3);
    }

    #[test]
    fn restarts_from_flashed_weights() {
        static TRAINED: MlpWeights<14, 3> =
            MlpWeights { w1: [[0.05; 14]; 3], b1: [0.0; 3], w2: [1.0, -0.5, 2.0], b2: 0.1 };
        let mut h = HybridPaperController::<2, 14, 3>::with_initial_weights(&cfg(0.0, 0.0), coeffs(), &GAINS, &TRAINED)
            .unwrap();
        assert_eq!(h.network().weights(), &TRAINED);
        let o = h.compute(0.1, 0.1);
        assert!(o.v_n != 0.0);
        h.network_mut().weights_mut().b2 = f32::INFINITY;
        let o = h.compute(0.1, 0.1);
        assert_eq!(o.faults, 1);
        assert_eq!(h.network().weights(), &TRAINED);
        static BAD: MlpWeights<14, 3> =
            MlpWeights { w1: [[0.05; 14]; 3], b1: [0.0; 3], w2: [1.0, -0.5, 99.0], b2: 0.1 };
        let e = HybridPaperController::<2, 14, 3>::with_initial_weights(&cfg(0.0, 0.0), coeffs(), &GAINS, &BAD)
            .unwrap_err();
        assert_eq!(e.field, "initial_weights");
    }
}
