//! Filtered-x LMS: an adaptive FIR feedforward on the base acceleration, with the linear
//! law's mass feedback in parallel.
//!
//! # Design
//! `V = sat(V_L + y)`, volts at the coil:
//! - `V_L` is eq. (23) with mass gains only (the linear law's `Kp`, `Kv`, `Ka`, `Kj`; no base
//!   terms), on the conditioned signals of [`crate::conditioning`], as in the hybrid;
//! - `y(k) = sum_i w_i r(k - i)`, `i < taps`, is an FIR on the reference `r`, the measured base
//!   acceleration (m/s^2; weights in V / (m/s^2));
//! - the error is the measured mass acceleration `e(k)`; the weights follow the normalised
//!   filtered-x LMS step `w_i <- w_i - mu e(k) r'(k - i) / n(k)`, where `r' = S^ r` is the
//!   reference filtered by a model of the secondary path and
//!   `n(k) = sum_i r'(k - i)^2 + g^2 sum_i r(k - i)^2 + eps` (sums over the taps).
//!
//! **Normalisation.** The first term alone is the normalised LMS: a step `mu` of the error per
//! sample at every frequency. But the path's group delay grows at low frequencies (59 ms at
//! 2 Hz, 111 ms at 0.5 Hz: the mass feedback's overdamped pole near 1.9 Hz), and a filtered-x step is
//! stable only while it is small against one over that delay; there, too, `|S|` is small (it
//! rises as `f^2`), so the full step moves `y` by `mu e / |S|` per sample and runs into the
//! voltage limit before the error has answered. The second term, with `g = |S^(f_c)|` at
//! `step_corner_hz` (computed once from the model), leaves the step normalised where
//! `|S| > g` and scales it by `|S|^2 / g^2` below: the FIR adapts slowly where it could not
//! adapt stably. `eps = taps (floor |S^|)^2`, `|S^|^2` the energy of the path's impulse
//! response, keeps the step finite when the reference falls below the sensor floor.
//!
//! **Secondary path.** The path from `y` to `e` is the plant's coil-voltage-to-mass-
//! acceleration response *with the mass feedback closed around it* (the feedback acts on
//! whatever `y` does), through the one-sample command delay and the zero-order hold.
//! [`SecondaryPath::new`] builds it once from the controller's nominal model: the ZOH
//! discretisation of the plant (1-DOF, or the rig's 2-DOF when the controller's model is the
//! rig), a replica of the controller's own conditioner and mass law, and the delay; per sample
//! it is a small IIR (a 5-state plant replica, the 9 first-order conditioning sections, 7
//! multiply-adds) driven by the reference instead of `y`. It is exact for the model at every
//! frequency (an FIR would need hundreds of taps for the overdamped mass-feedback pole near
//! 2 Hz). On a drifted plant the model keeps its nominal numbers; the LMS converges while the
//! model's phase error at the excitation stays under 90 degrees.
//!
//! **Timing.** The adaptive part is off (`y = 0`, the mass feedback alone) until
//! `start_samples` (1 s by default, as the hybrid), and for `hold_off_samples` after a fault.
//! The reference, its filtered copy and the conditioner run from the first sample, so the
//! buffers are full when the FIR starts.
//!
//! **Health.** As in the hybrid ([`crate::controller::hybrid_paper`]): a non-finite acceleration
//! is a fault (not fed to any filter, 0 V that sample); a non-finite `V_L` clears the
//! conditioner; a non-finite FIR output, filtered reference or update is a fault. A fault
//! clears the weights (the FIR restarts from zero) and both delay lines and holds the
//! adaptive part off for `hold_off_samples`. Weights are clamped to `+/- weight_max` and `y` to
//! the voltage limit; no step is taken in a period where `y` or `V` is clipped (anti-windup).
//! **Divergence** (a wrong secondary-path model, a loop the model does not describe) shows as
//! an output stuck at the limit: an exponential average of "`y` or `V` clipped this period"
//! over `divergence_s` above one half (a sine beyond 1.41 times the limit) is a divergence
//! fault; after `max_divergences` of them the adaptive part stays off (mass feedback alone)
//! until [`Controller::reset`].
//!
//! Cost at the reference size (64 taps): the FIR, the two energies of the normalisation and
//! the clamped update are 4 x 64 multiply-adds, the secondary-path replica about 60; on the
//! Cortex-M4F (QEMU `-icount`, `havis-qemu-bench`) 4 070 instructions per step with the FIR on
//! and 495 before it starts, against the reference hybrid's 12 600.

use crate::analysis::digital::LoopPlant;
use crate::conditioning::ConditionerCoeffs;
use crate::controller::front_end::{guard_output, AdaptiveTiming, DivergenceGuard, FrontEnd, Guarded};
use crate::controller::gains::Gains;
use crate::controller::linear::saturate;
pub use crate::controller::secondary_path::SecondaryPath;
use crate::controller::{ControlOutput, Controller};
use crate::params::{in_range, ParamError};

/// Configuration of the adaptive part and its timing (the mass feedback and the conditioning
/// have their own: [`Gains`], [`ConditionerCoeffs`]).
///
/// With the `serde` feature this is the scenario's `[controller.fxlms]` table: the field
/// names are the keys, a missing key takes its [`FxlmsConfig::DEFAULT`] value, an unknown key
/// is refused; `voltage_limit_v` is not a key (it is the plant's). Ranges are checked by
/// [`FxlmsConfig::validate`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(default, deny_unknown_fields))]
pub struct FxlmsConfig {
    /// FIR length, samples, `[1, MAX_TAPS]` of the controller type.
    pub taps: usize,
    /// Normalised step `mu`, `(0, 1]`.
    pub step_size: f32,
    /// Bound on every weight, V / (m/s^2), `(0, 1e4]`.
    pub weight_max: f32,
    /// Time from start (or reset) to the switch-on of the FIR, s, `[0, 3600]`.
    pub start_s: f32,
    /// Mass-feedback-only time after a fault, s, `[0, 60]`.
    pub hold_off_s: f32,
    /// Coil voltage limit, V, `(0, 1000]` (in a scenario: the plant's, not a key of the
    /// section).
    #[cfg_attr(feature = "serde", serde(skip))]
    pub voltage_limit_v: f32,
    /// Leaky LMS: fraction of every weight lost per second, `[0, 10]` 1/s (0: none).
    pub weight_leak_per_s: f32,
    /// Reference level below which the step is scaled down (the regularisation of the
    /// normalisation), m/s^2, `[1e-9, 1]`.
    pub reference_floor_mps2: f32,
    /// Time constant of the divergence detector (average of "saturated"), s, `[0.01, 60]`.
    pub divergence_s: f32,
    /// Divergence faults after which the FIR stays off until reset, `[1, 1000]`.
    pub max_divergences: u32,
    /// Below this frequency the normalised step falls as `|S|^2 / |S(f_c)|^2` (see the module
    /// doc), Hz, `[0, 0.45 fs]` (0: the plain normalised step).
    pub step_corner_hz: f32,
}

impl FxlmsConfig {
    /// Defaults.
    /// - `taps = 64` (32 ms at 2 kHz): at 10 Hz the tap window spans a third of a period,
    ///   so the two eigenvalues of a tone's correlation matrix differ by a factor of 2.7
    ///   (32 taps: 11), which sets the slow mode of the LMS.
    /// - `step_size = 0.02`: the slow mode then converges with a time constant of about 0.1 s
    ///   at 10 Hz; two decades inside the filtered-x stability limit set by the secondary
    ///   path's delay (a few samples).
    /// - `weight_max = 100` V/(m/s^2): the cancelling FIR at 0.5 Hz needs about 16 per tap;
    ///   100 x 64 taps lets a diverging filter reach the voltage limit (which the divergence
    ///   detector needs) for any reference above 3 mm/s^2.
    /// - `start_s = 1`, `hold_off_s = 0.5`: as the hybrid.
    /// - `weight_leak_per_s = 0`: a leak costs cancellation where the LMS is slow (low
    ///   frequencies); the weight bound and the divergence guard keep the weights in check.
    /// - `reference_floor_mps2 = 1e-5`: below the VC-A floor's base motion (about 3 mm/s^2
    ///   at 10 Hz) and above the seismic sensors' 8 um/s^2 rms.
    /// - `divergence_s = 0.25`, `max_divergences = 3`.
    /// - `step_corner_hz = 5`: there the path's group delay is 25 ms (50 samples) and the
    ///   step it gets, `mu / 2 = 0.01`, half of one over the delay. With 2 Hz the FIR ran
    ///   away within 0.1 s at 1 Hz (a sweep point from rest; the guard latched it off), with
    ///   3 Hz it did not; 5 Hz leaves a margin on the drifted plant.
    pub const DEFAULT: Self = Self {
        taps: 64,
        step_size: 0.02,
        weight_max: 100.0,
        start_s: 1.0,
        hold_off_s: 0.5,
        voltage_limit_v: 20.0,
        weight_leak_per_s: 0.0,
        reference_floor_mps2: 1.0e-5,
        divergence_s: 0.25,
        max_divergences: 3,
        step_corner_hz: 5.0,
    };

    /// Validate against the sampling rate `fs_hz` and the largest FIR `max_taps`; convert
    /// times to sample counts. The first bad field is named with its allowed range.
    pub fn validate(&self, fs_hz: f64, max_taps: usize) -> Result<FxlmsParams, ParamError> {
        in_range("fs_hz", fs_hz, 1.0, 1.0e6, "finite and in [1, 1e6] Hz")?;
        if self.taps == 0 || self.taps > max_taps {
            return Err(ParamError { field: "taps", value: self.taps as f64, allowed: "an integer in [1, max_taps]" });
        }
        in_range("step_size", self.step_size as f64, f64::MIN_POSITIVE, 1.0, "finite and in (0, 1]")?;
        in_range("weight_max", self.weight_max as f64, f64::MIN_POSITIVE, 1.0e4, "finite and in (0, 1e4] V/(m/s^2)")?;
        let timing = AdaptiveTiming::validate("start_s", self.start_s, self.hold_off_s, self.voltage_limit_v, fs_hz)?;
        in_range("weight_leak_per_s", self.weight_leak_per_s as f64, 0.0, 10.0, "finite and in [0, 10] 1/s")?;
        in_range("reference_floor_mps2", self.reference_floor_mps2 as f64, 1e-9, 1.0, "finite and in [1e-9, 1] m/s^2")?;
        in_range("divergence_s", self.divergence_s as f64, 0.01, 60.0, "finite and in [0.01, 60] s")?;
        in_range("max_divergences", self.max_divergences as f64, 1.0, 1000.0, "an integer in [1, 1000]")?;
        in_range("step_corner_hz", self.step_corner_hz as f64, 0.0, 0.45 * fs_hz, "finite and in [0, 0.45 fs_hz] Hz")?;
        let leak = self.weight_leak_per_s as f64 / fs_hz;
        Ok(FxlmsParams {
            taps: self.taps,
            step_size: self.step_size,
            weight_max: self.weight_max,
            start_samples: timing.start_samples,
            hold_off_samples: timing.hold_off_samples,
            voltage_limit_v: self.voltage_limit_v,
            keep: (1.0 - leak).max(0.0) as f32,
            floor: self.reference_floor_mps2,
            max_divergences: self.max_divergences,
            step_corner_hz: self.step_corner_hz,
            fs_hz,
        })
    }
}

impl Default for FxlmsConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// A validated [`FxlmsConfig`], times in samples; only [`FxlmsConfig::validate`] makes one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FxlmsParams {
    taps: usize,
    step_size: f32,
    weight_max: f32,
    start_samples: u32,
    hold_off_samples: u32,
    voltage_limit_v: f32,
    /// Per-sample weight factor of the leak.
    keep: f32,
    floor: f32,
    max_divergences: u32,
    step_corner_hz: f32,
    fs_hz: f64,
}

impl FxlmsParams {
    /// FIR length.
    pub fn taps(&self) -> usize {
        self.taps
    }
    /// First sample index with the FIR on.
    pub fn start_samples(&self) -> u32 {
        self.start_samples
    }
    /// Mass-feedback-only samples after a fault.
    pub fn hold_off_samples(&self) -> u32 {
        self.hold_off_samples
    }
}

/// The last `n` samples, newest first in `buf[pos..n]` then `buf[..pos]`.
#[derive(Clone, Copy, Debug)]
struct Ring<const N: usize> {
    buf: [f32; N],
    pos: usize,
    n: usize,
}

impl<const N: usize> Ring<N> {
    fn new(n: usize) -> Self {
        Self { buf: [0.0; N], pos: 0, n: n.clamp(1, N.max(1)) }
    }
    #[inline]
    fn push(&mut self, x: f32) {
        self.pos = if self.pos == 0 { self.n - 1 } else { self.pos - 1 };
        if let Some(b) = self.buf.get_mut(self.pos) {
            *b = x;
        }
    }
    /// Newest-first as two slices.
    #[inline]
    fn halves(&self) -> (&[f32], &[f32]) {
        (self.buf.get(self.pos..self.n).unwrap_or(&[]), self.buf.get(..self.pos).unwrap_or(&[]))
    }
    #[inline]
    fn dot(&self, w: &[f32]) -> f32 {
        let (a, b) = self.halves();
        let mut s = 0.0f32;
        for (wi, xi) in w.iter().zip(a) {
            s += wi * xi;
        }
        for (wi, xi) in w.get(a.len()..).unwrap_or(&[]).iter().zip(b) {
            s += wi * xi;
        }
        s
    }
    #[inline]
    fn energy(&self) -> f32 {
        let (a, b) = self.halves();
        let mut s = 0.0f32;
        for x in a.iter().chain(b) {
            s += x * x;
        }
        s
    }
    fn clear(&mut self) {
        self.buf = [0.0; N];
        self.pos = 0;
    }
}

/// Mass feedback + filtered-x LMS FIR on the base acceleration, up to `MAX_TAPS` taps.
#[derive(Clone, Debug)]
pub struct FxlmsController<const MAX_TAPS: usize> {
    params: FxlmsParams,
    /// Conditioning, the mass law, timing, hold-off and the fault count.
    front: FrontEnd,
    /// `eps` of the normalisation, `taps (floor |S^|)^2` (units of `r'^2`).
    eps: f32,
    /// `g^2 = |S^(step_corner_hz)|^2`, the weight of the reference's energy in the
    /// normalisation.
    reference_weight: f32,
    path: SecondaryPath,
    reference: Ring<MAX_TAPS>,
    filtered: Ring<MAX_TAPS>,
    weights: [f32; MAX_TAPS],
    divergences: u32,
    /// Average of "the command was saturated" while the FIR is on.
    guard: DivergenceGuard,
    /// This period's error, if the FIR ran, its output was finite and `V` not saturated.
    pending_error: Option<f32>,
}

/// The largest FIR of the reference controller type.
pub const REFERENCE_MAX_TAPS: usize = 128;

/// The reference size: up to [`REFERENCE_MAX_TAPS`] taps (the default uses 64).
pub type ReferenceFxlms = FxlmsController<REFERENCE_MAX_TAPS>;

impl<const MAX_TAPS: usize> FxlmsController<MAX_TAPS> {
    /// Build from the configuration, the conditioning coefficients (whose `fs_hz` is the
    /// sampling rate), the mass-feedback gains (base gains ignored) and the controller's plant
    /// model (for the secondary path).
    pub fn new(
        cfg: &FxlmsConfig,
        coeffs: ConditionerCoeffs,
        gains: &Gains,
        model: &LoopPlant,
    ) -> Result<Self, ParamError> {
        let path = SecondaryPath::new(model, coeffs, gains)?;
        Self::with_secondary_path(cfg, coeffs, gains, path)
    }

    /// As [`FxlmsController::new`] with a given secondary-path model (e.g. a deliberately
    /// wrong one).
    pub fn with_secondary_path(
        cfg: &FxlmsConfig,
        coeffs: ConditionerCoeffs,
        gains: &Gains,
        path: SecondaryPath,
    ) -> Result<Self, ParamError> {
        let params = cfg.validate(coeffs.fs_hz, MAX_TAPS)?;
        let mass = Gains { kpb: 0.0, kvb: 0.0, kab: 0.0, ..*gains };
        // |S^|: the energy of the model's first 2048 samples of impulse response (1 s at
        // 2 kHz; the slowest mode the mass feedback leaves is about 0.1 s).
        let s2 = path.impulse_energy(2048);
        let eps = params.taps as f32 * params.floor * params.floor * s2;
        // 4096 samples (2 s at 2 kHz) resolve |S^| at the corner to well under 1 %: what is
        // left of the impulse response then is the conditioner's 0.05 Hz tail.
        let g = if params.step_corner_hz > 0.0 {
            path.gain_at(params.step_corner_hz as f64, params.fs_hz, 4096)
        } else {
            0.0
        };
        let reference_weight = (g * g) as f32;
        if !(eps.is_finite() && eps > 0.0 && reference_weight.is_finite()) {
            return Err(ParamError {
                field: "secondary_path",
                value: eps as f64,
                allowed: "a model whose impulse response is finite and not zero",
            });
        }
        Ok(Self {
            front: FrontEnd::new(coeffs, &mass, params.start_samples, params.hold_off_samples)?,
            eps,
            reference_weight,
            path,
            reference: Ring::new(params.taps),
            filtered: Ring::new(params.taps),
            weights: [0.0; MAX_TAPS],
            divergences: 0,
            guard: DivergenceGuard::new(cfg.divergence_s as f64, params.fs_hz),
            pending_error: None,
            params,
        })
    }

    /// The validated parameters.
    pub fn params(&self) -> &FxlmsParams {
        &self.params
    }

    /// The FIR weights in use (`taps` of them), newest sample's first.
    pub fn weights(&self) -> &[f32] {
        self.weights.get(..self.params.taps).unwrap_or(&[])
    }

    /// The weights, mutable (fault injection in tests).
    pub fn weights_mut(&mut self) -> &mut [f32] {
        let n = self.params.taps;
        self.weights.get_mut(..n).unwrap_or(&mut [])
    }

    /// Faults handled since construction or reset (non-finite values and divergences).
    pub fn faults(&self) -> u32 {
        self.front.faults()
    }

    /// Divergence faults since construction or reset.
    pub fn divergences(&self) -> u32 {
        self.divergences
    }

    /// Has the FIR been switched off for good (`max_divergences` reached)?
    pub fn adaptation_disabled(&self) -> bool {
        self.divergences >= self.params.max_divergences
    }

    /// Is the FIR in the loop this period (past the start, no hold-off, not disabled)?
    pub fn adaptive_active(&self) -> bool {
        self.front.active() && !self.adaptation_disabled()
    }

    /// After a fault (counted by the front end): the FIR from zero, its lines and the path at
    /// rest.
    fn restart(&mut self) {
        self.weights = [0.0; MAX_TAPS];
        self.reference.clear();
        self.filtered.clear();
        self.path.reset();
        self.guard.clear();
        self.pending_error = None;
    }

    fn fault(&mut self) {
        self.front.fault();
        self.restart();
    }
}

impl<const MAX_TAPS: usize> Controller for FxlmsController<MAX_TAPS> {
    fn compute(&mut self, acc_base_mps2: f32, acc_mass_mps2: f32) -> ControlOutput {
        self.pending_error = None;
        let enabled = !self.adaptation_disabled();
        let Some(c) = self.front.step(acc_base_mps2, acc_mass_mps2) else {
            self.restart();
            return self.front.zero_output();
        };
        let (v_l, active) = (c.v_l, c.active && enabled);
        let filtered = self.path.step(acc_base_mps2);
        if !filtered.is_finite() {
            self.fault();
            return ControlOutput {
                v_l,
                v_n: 0.0,
                v: saturate(v_l, self.params.voltage_limit_v),
                faults: self.front.faults(),
            };
        }
        self.reference.push(acc_base_mps2);
        self.filtered.push(filtered);
        let lim = self.params.voltage_limit_v;
        let linear_only = ControlOutput { v_l, v_n: 0.0, v: saturate(v_l, lim), faults: self.front.faults() };
        if !active {
            return linear_only;
        }
        let y = self.reference.dot(&self.weights);
        // The FIR's own output clamp, as the hybrid's network has; divergence: the FIR or the
        // command held at the limit for most of `divergence_s` (a sine beyond 1.41 times the
        // limit).
        match guard_output(&mut self.guard, v_l, y, lim) {
            Guarded::NonFinite => {
                self.fault();
                ControlOutput { faults: self.front.faults(), ..linear_only }
            }
            Guarded::Diverged => {
                self.divergences = self.divergences.saturating_add(1);
                self.fault();
                ControlOutput { faults: self.front.faults(), ..linear_only }
            }
            Guarded::Out { v_n, v, saturated } => {
                // Anti-windup: no step while the FIR or the command is clipped (the error no
                // longer sees what the weights ask for).
                if !saturated {
                    self.pending_error = Some(acc_mass_mps2);
                }
                ControlOutput { v_l, v_n, v, faults: self.front.faults() }
            }
        }
    }

    fn learn(&mut self) {
        let Some(e) = self.pending_error.take() else { return };
        let p = self.params;
        let norm = self.eps + self.filtered.energy() + self.reference_weight * self.reference.energy();
        let g = p.step_size * e / norm;
        if !g.is_finite() {
            self.fault();
            return;
        }
        let (a, b) = self.filtered.halves();
        for (w, x) in self.weights.iter_mut().zip(a.iter().chain(b)) {
            *w = (p.keep * *w - g * x).clamp(-p.weight_max, p.weight_max);
        }
    }

    fn reset(&mut self) {
        self.front.reset();
        self.restart();
        self.divergences = 0;
    }
}

/// The FIR's weights, newest tap first.
impl<const MAX_TAPS: usize> crate::digest::DigestState for FxlmsController<MAX_TAPS> {
    fn digest_state(&self, h: &mut crate::digest::Fnv1a64) {
        for &w in self.weights() {
            h.write_f32(w);
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::analysis::digital::DigitalLoop;
    use crate::conditioning::ConditionerConfig;
    use crate::params::{BaseParams, PlantParams};
    use crate::Complex;
    use core::f64::consts::PI;

    /// The mass feedback of the gains the sweep tunes at 10 Hz.
    const MASS: Gains = Gains { kv: 1000.0, ka: 10.0, ..Gains::ZERO };

    fn coeffs() -> ConditionerCoeffs {
        ConditionerConfig::REFERENCE.coefficients().unwrap()
    }

    /// `sum h[k] z^-k` at `f_hz`.
    fn dtft(h: &[f32], f_hz: f64, fs: f64) -> Complex<f64> {
        let mut s = Complex::new(0.0, 0.0);
        for (k, &x) in h.iter().enumerate() {
            let th = -2.0 * PI * f_hz * k as f64 / fs;
            s += Complex::new(libm::cos(th), libm::sin(th)) * x as f64;
        }
        s
    }

    #[test]
    fn secondary_path_is_the_closed_mass_loop_of_the_digital_analysis() {
        // Independent closed form: with base gains 0, the digital loop's
        // L/(1+L) = -learning_sensitivity, and L = z^-1 Cm P_a1, so the path from an added
        // command to the mass acceleration is z^-1 P_a1 / (1 + L) = (L/(1+L)) / Cm.
        let c = coeffs();
        for plant in [
            LoopPlant::OneDof(PlantParams::REFERENCE),
            LoopPlant::OneDof(PlantParams::REFERENCE.drifted()),
            LoopPlant::Rig(PlantParams::REFERENCE, BaseParams::REFERENCE),
        ] {
            let path = SecondaryPath::new(&plant, c, &MASS).unwrap();
            // 20 s of impulse response: the conditioner's 3.2 s corners have died out.
            let h = path.impulse_response::<40_000>();
            assert_eq!((h[0], h[1]), (0.0, 0.0), "one sample of delay and the hold");
            assert!(h[2] != 0.0);
            let d = DigitalLoop::new(&plant, &c, &MASS).unwrap();
            for f in [0.5, 1.0, 3.0, 5.5, 10.0, 20.0, 50.0, 200.0] {
                let cm = c.velocity_response(f) * MASS.kv + MASS.ka;
                let expect = -d.learning_sensitivity(f) / cm;
                let got = dtft(&h, f, 2000.0);
                let err = crate::analysis::abs(got / expect - 1.0);
                assert!(err < 2e-3, "{plant:?} {f} Hz: {got} vs {expect} ({err:e})");
            }
        }
    }

    use crate::controller::linear::LinearLoop;
    use crate::excitation::Excitation;
    use crate::plant::linear::LinearPlant;
    use crate::sim::{ClosedLoop, SensorConfig, SilRig};
    use std::vec::Vec;

    fn fxlms(cfg: &FxlmsConfig) -> ReferenceFxlms {
        ReferenceFxlms::new(cfg, coeffs(), &MASS, &LoopPlant::OneDof(PlantParams::REFERENCE)).unwrap()
    }

    fn rig(f_hz: f64) -> SilRig<LinearPlant> {
        let plant = LinearPlant::new(&PlantParams::REFERENCE, 2000.0, Excitation::reference(f_hz)).unwrap();
        SilRig::new(plant, SensorConfig::REFERENCE).unwrap()
    }

    fn cfg(start_s: f32, hold_off_s: f32) -> FxlmsConfig {
        FxlmsConfig { start_s, hold_off_s, ..FxlmsConfig::DEFAULT }
    }

    #[test]
    fn config_errors_name_the_field() {
        let fs = 2000.0;
        let d = FxlmsConfig::DEFAULT;
        let p = d.validate(fs, 128).unwrap();
        assert_eq!((p.taps(), p.start_samples(), p.hold_off_samples()), (64, 2000, 1000));
        let bad = |c: FxlmsConfig| c.validate(fs, 128).unwrap_err().field;
        assert_eq!(bad(FxlmsConfig { taps: 0, ..d }), "taps");
        assert_eq!(bad(FxlmsConfig { taps: 129, ..d }), "taps");
        assert_eq!(bad(FxlmsConfig { step_size: 0.0, ..d }), "step_size");
        assert_eq!(bad(FxlmsConfig { step_size: f32::NAN, ..d }), "step_size");
        assert_eq!(bad(FxlmsConfig { weight_max: -1.0, ..d }), "weight_max");
        assert_eq!(bad(FxlmsConfig { start_s: -1.0, ..d }), "start_s");
        assert_eq!(bad(FxlmsConfig { hold_off_s: 61.0, ..d }), "hold_off_s");
        assert_eq!(bad(FxlmsConfig { voltage_limit_v: 0.0, ..d }), "voltage_limit_v");
        assert_eq!(bad(FxlmsConfig { weight_leak_per_s: 11.0, ..d }), "weight_leak_per_s");
        assert_eq!(bad(FxlmsConfig { reference_floor_mps2: 0.0, ..d }), "reference_floor_mps2");
        assert_eq!(bad(FxlmsConfig { divergence_s: 0.0, ..d }), "divergence_s");
        assert_eq!(bad(FxlmsConfig { max_divergences: 0, ..d }), "max_divergences");
        assert_eq!(bad(FxlmsConfig { step_corner_hz: 901.0, ..d }), "step_corner_hz");
        assert_eq!(bad(FxlmsConfig { step_corner_hz: -1.0, ..d }), "step_corner_hz");
        assert_eq!(d.validate(f64::NAN, 128).unwrap_err().field, "fs_hz");
        // The type's capacity bounds the taps; the gains are checked by name.
        let e = FxlmsController::<16>::new(&d, coeffs(), &MASS, &LoopPlant::OneDof(PlantParams::REFERENCE));
        assert_eq!(e.unwrap_err().field, "taps");
        let g = Gains { ka: f64::INFINITY, ..MASS };
        let e = ReferenceFxlms::new(&d, coeffs(), &g, &LoopPlant::OneDof(PlantParams::REFERENCE));
        assert_eq!(e.unwrap_err().field, "Ka");
    }

    #[test]
    fn mass_feedback_alone_until_the_start_then_the_fir_learns() {
        let c = fxlms(&cfg(0.25, 0.1));
        let start = c.params().start_samples() as usize;
        let mut a = ClosedLoop::new(rig(10.0), c);
        // The mass feedback alone, base gains ignored.
        let lin = LinearLoop::new(coeffs(), &MASS, 20.0).unwrap();
        let mut b = ClosedLoop::new(rig(10.0), lin);
        for k in 0..2000 {
            let (sa, sb) = (a.step(), b.step());
            if k < start {
                assert_eq!(sa.control.v.to_bits(), sb.control.v.to_bits(), "k {k}");
                assert_eq!(sa.control.v_n, 0.0);
            }
            assert!(sa.control.v.is_finite() && sa.control.v.abs() <= 20.0);
            assert_eq!(sa.control.faults, 0);
        }
        assert!(a.controller.weights().iter().any(|&w| w != 0.0));
        assert_eq!(a.controller.weights().len(), 64);
    }

    #[test]
    fn non_finite_values_are_faults_with_a_hold_off() {
        let mut cl = ClosedLoop::new(rig(10.0), fxlms(&cfg(0.0, 0.05)));
        let hold = cl.controller.params().hold_off_samples() as usize;
        assert_eq!(hold, 100);
        cl.run(1000, |_| {});
        assert!(cl.controller.adaptive_active());
        // A NaN weight: the next FIR output is non-finite.
        cl.controller.weights_mut()[5] = f32::NAN;
        let s = cl.step();
        assert_eq!((s.control.faults, s.control.v_n), (1, 0.0));
        assert_eq!(s.control.v, saturate(s.control.v_l, 20.0));
        assert!(cl.controller.weights().iter().all(|&w| w == 0.0));
        for k in 0..hold {
            let s = cl.step();
            assert_eq!(s.control.v_n, 0.0, "hold-off sample {k}");
            assert_eq!(s.control.v, saturate(s.control.v_l, 20.0));
        }
        cl.run(200, |_| {});
        assert!(cl.controller.weights().iter().any(|&w| w != 0.0), "learning resumed");
        // Non-finite accelerations: 0 V, counted, never fed to a filter.
        let c = &mut cl.controller;
        for (n, bad) in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY].into_iter().enumerate() {
            let o = c.compute(bad, 0.1);
            c.learn();
            assert_eq!((o.v, o.v_l, o.v_n, o.faults), (0.0, 0.0, 0.0, 2 + 2 * n as u32));
            let o = c.compute(0.1, bad);
            c.learn();
            assert_eq!((o.v, o.faults), (0.0, 3 + 2 * n as u32));
        }
        assert_eq!(c.divergences(), 0);
        // Absurd but finite accelerations: clipped, finite.
        for k in 0..3000 {
            let x = libm::sinf(k as f32 * 0.03) * 1e30;
            let o = c.compute(x, -x);
            c.learn();
            assert!(o.v.is_finite() && o.v.abs() <= 20.0, "k {k}: {o:?}");
        }
    }

    #[test]
    fn deterministic_and_reset_restarts() {
        let run = |cl: &mut ClosedLoop<LinearPlant, ReferenceFxlms>| {
            let mut out = Vec::new();
            cl.run(3000, |s| out.push((s.control.v.to_bits(), s.control.v_n.to_bits())));
            out
        };
        let mut a = ClosedLoop::new(rig(7.5), fxlms(&cfg(0.1, 0.0)));
        let mut b = a.clone();
        let ra = run(&mut a);
        assert_eq!(ra, run(&mut b));
        a.reset();
        assert_eq!(ra, run(&mut a));
    }

    #[test]
    fn a_sign_error_in_the_path_is_caught_and_latches_the_fir_off() {
        let path =
            SecondaryPath::new(&LoopPlant::OneDof(PlantParams::REFERENCE), coeffs(), &MASS).unwrap().scaled(-1.0);
        let c = ReferenceFxlms::with_secondary_path(&cfg(0.1, 0.2), coeffs(), &MASS, path).unwrap();
        let mut cl = ClosedLoop::new(rig(10.0), c);
        cl.run(12_000, |s| assert!(s.control.v.abs() <= 20.0));
        let c = &cl.controller;
        assert_eq!((c.divergences(), c.faults()), (3, 3));
        assert!(c.adaptation_disabled());
        cl.run(1000, |s| assert_eq!(s.control.v_n, 0.0));
        cl.controller.reset();
        assert!(!cl.controller.adaptation_disabled());
    }
}
