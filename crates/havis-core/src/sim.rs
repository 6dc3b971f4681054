//! Closed-loop simulation: plant + sensors + converters + controller, one sample at a time.
//!
//! # Design
//! [`SilRig`] is everything outside the controller: the plant, the two accelerometers (white
//! noise, then the ADC's quantisation and rails), and the DAC into the amplifier. Timing of
//! one period `[t_k, t_k+1)`, the order every caller must keep:
//! 1. [`SilRig::read_adc`] samples both accelerations at `t_k`;
//! 2. the controller computes; [`SilRig::write_dac`] stores its code;
//! 3. [`SilRig::advance`] integrates the plant over the period with the code latched at
//!    `t_k` (written during the previous period), then latches the new one.
//!
//! So a command computed from the samples at `t_k` drives the coil from `t_k+1` on: one full
//! sample of delay, as with a timer-latched DAC. The same rig is the firmware's
//! software-in-the-loop HAL, so host and QEMU runs execute identical code.
//! [`ClosedLoop`] drives a rig and a [`Controller`] and hands every [`Sample`] to a sink.

use crate::controller::{ControlOutput, Controller};
use crate::excitation::Excitation;
use crate::io::{AdcCode, ConverterScale, DacCode, Quantiser};
use crate::params::{in_range, non_negative, ParamError};
use crate::plant::{Plant, PlantOutputs, SinePlant};
use crate::rng::SplitMix64;

/// Sensors and converters between the plant and the controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorConfig {
    /// Accelerometer ADC (both channels).
    pub accel: ConverterScale,
    /// Actuator DAC.
    pub dac: ConverterScale,
    /// Amplifier gain from DAC volts to coil volts.
    pub amplifier_gain: f64,
    /// White accelerometer noise, rms, m/s^2 (before the ADC).
    pub noise_rms_mps2: f64,
    /// Noise seed.
    pub seed: u64,
}

impl SensorConfig {
    /// docs/plant.md: 16-bit +/- 20 m/s^2 ADC, 16-bit +/- 10 V DAC, amplifier gain 2;
    /// noise 1 mm/s^2 rms over the 1 kHz band at 2 kHz (32 ug/sqrt(Hz)), about 1.6 LSB.
    pub const REFERENCE: Self = Self {
        accel: ConverterScale::ACCEL_DEFAULT,
        dac: ConverterScale::DAC_DEFAULT,
        amplifier_gain: 2.0,
        noise_rms_mps2: 1.0e-3,
        seed: 1,
    };

    /// Accelerometer ranges a scenario may give, m/s^2: 1e-4 .. 1e4 (10 ug to 1000 g full
    /// scale, the span from seismic to shock accelerometers). Beyond it the converter stops
    /// describing the isolator: at 1e4 m/s^2 and 16 bits one LSB is 0.3 m/s^2, the size of
    /// the sweep's whole 0.5 m/s^2 excitation, and at 1e300 the quantisation noise
    /// `LSB^2 / 12` overflows (and the controller's `f32` value of a code is infinite from
    /// 3.4e38 on); below 1e-4 m/s^2 every floor but the quietest saturates the rails.
    pub const ADC_FULL_SCALE_RANGE_MPS2: (f64, f64) = (1e-4, 1e4);
    /// DAC ranges, V: 1e-3 .. 1e3 (a factor 1e4 either way of the reference's 10 V; DAC
    /// outputs are 1-10 V): the coil voltage is the DAC's times the amplifier's gain, and
    /// [`SensorConfig::AMPLIFIER_GAIN_RANGE`] keeps the product within 1e-6 .. 1e6 V, where
    /// one LSB stays a normal `f32` and the voltage limit (20 V) a few codes to all of them.
    pub const DAC_FULL_SCALE_RANGE_V: (f64, f64) = (1e-3, 1e3);
    /// Amplifier gains: 1e-3 .. 1e3 (the reference's 2, a factor 500 either way).
    pub const AMPLIFIER_GAIN_RANGE: (f64, f64) = (1e-3, 1e3);

    /// Check every field (names as in the configuration).
    pub fn validate(&self) -> Result<(), ParamError> {
        self.accel.validate("adc_bits", "adc_full_scale_mps2")?;
        let (lo, hi) = Self::ADC_FULL_SCALE_RANGE_MPS2;
        in_range("adc_full_scale_mps2", self.accel.full_scale, lo, hi, "in [1e-4, 1e4] m/s^2 (10 ug to 1000 g)")?;
        self.dac.validate("dac_bits", "dac_full_scale_v")?;
        let (lo, hi) = Self::DAC_FULL_SCALE_RANGE_V;
        in_range("dac_full_scale_v", self.dac.full_scale, lo, hi, "in [1e-3, 1e3] V")?;
        let (lo, hi) = Self::AMPLIFIER_GAIN_RANGE;
        in_range("amplifier_gain", self.amplifier_gain, lo, hi, "in [1e-3, 1e3]")?;
        non_negative("noise_rms_mps2", self.noise_rms_mps2)?;
        // Noise of the ADC's whole range puts a third of the codes at the rails; beyond it
        // the accelerometer measures its own noise (and at 1e300 its power overflows).
        if self.noise_rms_mps2 > self.accel.full_scale {
            return Err(ParamError {
                field: "noise_rms_mps2",
                value: self.noise_rms_mps2,
                allowed: "<= adc_full_scale_mps2 (noise beyond the ADC's range is all the accelerometer measures)",
            });
        }
        Ok(())
    }

    /// Each accelerometer's white noise per sample as the controller sees it, rms, m/s^2:
    /// the analog noise and the ADC's quantisation (`LSB^2 / 12`, uniform over a code for a
    /// signal that moves by more than one), added in power.
    pub fn accel_noise_rms_mps2(&self) -> f64 {
        let lsb = self.accel.units_per_lsb();
        libm::sqrt(self.noise_rms_mps2 * self.noise_rms_mps2 + lsb * lsb / 12.0)
    }

    /// Coil volts of a DAC code.
    pub fn coil_volts(&self, code: DacCode) -> f64 {
        self.dac.to_units_f64(code.0) * self.amplifier_gain
    }

    /// Acceleration in m/s^2 of an ADC code, as the controller sees it.
    pub fn accel_mps2(&self, code: AdcCode) -> f32 {
        self.accel.to_units_f32(code.0)
    }
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self::REFERENCE
    }
}

/// Plant + accelerometers + ADC + DAC + amplifier, with a one-sample command delay.
#[derive(Clone, Debug)]
pub struct SilRig<P: Plant> {
    plant: P,
    sensors: SensorConfig,
    rng: SplitMix64,
    /// The ADC's quantiser (gain 1) and the DAC's of coil volts (the amplifier's gain).
    adc: Quantiser,
    dac: Quantiser,
    latched: DacCode,
    pending: DacCode,
}

impl<P: Plant> SilRig<P> {
    /// Build around a plant.
    pub fn new(plant: P, sensors: SensorConfig) -> Result<Self, ParamError> {
        sensors.validate()?;
        Ok(Self {
            plant,
            rng: SplitMix64::new(sensors.seed),
            adc: Quantiser::new(sensors.accel, 1.0),
            dac: Quantiser::new(sensors.dac, sensors.amplifier_gain),
            sensors,
            latched: DacCode(0),
            pending: DacCode(0),
        })
    }

    /// Sample both accelerometers now: `[base, mass]` codes.
    pub fn read_adc(&mut self) -> [AdcCode; 2] {
        let o = self.plant.outputs();
        let s = self.sensors.noise_rms_mps2;
        let n0 = if s > 0.0 { s * self.rng.normal() } else { 0.0 };
        let n1 = if s > 0.0 { s * self.rng.normal() } else { 0.0 };
        [AdcCode(self.adc.quantise(o.x0_ddot + n0)), AdcCode(self.adc.quantise(o.x1_ddot + n1))]
    }

    /// DAC code for a commanded coil voltage: `sensors.dac.quantise(coil_v / amplifier_gain)`
    /// (rounded, saturated at the DAC's rails), the same code without the divisions.
    pub fn dac_code(&self, coil_v: f32) -> DacCode {
        DacCode(self.dac.quantise(coil_v as f64))
    }

    /// Store the command for the next period.
    pub fn write_dac(&mut self, code: DacCode) {
        self.pending = code;
    }

    /// Integrate one period with the latched command, then latch the pending one.
    pub fn advance(&mut self) {
        let v = self.sensors.coil_volts(self.latched);
        self.plant.step(v);
        self.latched = self.pending;
    }

    /// Coil voltage applied during the current period, V.
    pub fn applied_volts(&self) -> f64 {
        self.sensors.coil_volts(self.latched)
    }

    /// The plant.
    pub fn plant(&self) -> &P {
        &self.plant
    }

    /// The plant, mutable: a change of the plant mid-run (e.g.
    /// [`crate::plant::driven::DrivenPlant::change_linear_params`]).
    pub fn plant_mut(&mut self) -> &mut P {
        &mut self.plant
    }

    /// Back to rest at t = 0 (plant, noise sequence and converters).
    pub fn reset(&mut self) {
        self.plant.reset();
        self.rng = SplitMix64::new(self.sensors.seed);
        self.latched = DacCode(0);
        self.pending = DacCode(0);
    }
}

/// Everything about one sample period.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sample {
    /// Time of the sample, s.
    pub t_s: f64,
    /// True plant motion at `t_s`.
    pub plant: PlantOutputs,
    /// Excitation in force.
    pub excitation_freq_hz: f64,
    /// Excitation amplitude, m.
    pub excitation_amplitude_m: f64,
    /// Kind of base motion ([`Plant::base_kind`]: `"sine"`, `"vc"`, `"record"`, ...).
    pub base_kind: &'static str,
    /// ADC codes `[base, mass]`.
    pub adc: [AdcCode; 2],
    /// What the controller produced.
    pub control: ControlOutput,
    /// DAC code written (takes effect at the next sample).
    pub dac: DacCode,
    /// Coil voltage applied during this period (the previous command), V.
    pub v_applied: f64,
}

/// A rig and a controller stepped together.
#[derive(Clone, Debug)]
pub struct ClosedLoop<P: Plant, C: Controller> {
    /// Plant side.
    pub rig: SilRig<P>,
    /// Controller.
    pub controller: C,
}

impl<P: Plant, C: Controller> ClosedLoop<P, C> {
    /// Pair a rig with a controller.
    pub fn new(rig: SilRig<P>, controller: C) -> Self {
        Self { rig, controller }
    }

    /// One sample period, in the order of the module doc.
    pub fn step(&mut self) -> Sample {
        let t_s = self.rig.plant.time_s();
        let plant = self.rig.plant.outputs();
        let exc: Excitation = self.rig.plant.excitation();
        let adc = self.rig.read_adc();
        let s = &self.rig.sensors;
        let control = self.controller.compute(s.accel_mps2(adc[0]), s.accel_mps2(adc[1]));
        let dac = self.rig.dac_code(control.v);
        self.rig.write_dac(dac);
        self.controller.learn();
        let v_applied = self.rig.applied_volts();
        self.rig.advance();
        Sample {
            t_s,
            plant,
            excitation_freq_hz: exc.freq_hz,
            excitation_amplitude_m: exc.amplitude_m,
            base_kind: self.rig.plant.base_kind(),
            adc,
            control,
            dac,
            v_applied,
        }
    }

    /// `n` periods, each sample handed to `sink`.
    pub fn run(&mut self, n: u64, mut sink: impl FnMut(&Sample)) {
        for _ in 0..n {
            let s = self.step();
            sink(&s);
        }
    }

    /// Back to rest at t = 0 with the controller reset.
    pub fn reset(&mut self) {
        self.rig.reset();
        self.controller.reset();
    }
}

impl<P: SinePlant, C: Controller> ClosedLoop<P, C> {
    /// Change the excitation from the next sample on (phase-continuous).
    pub fn set_excitation(&mut self, e: Excitation) {
        self.rig.plant.set_excitation(e);
    }

    /// Run until the base reaches an upper turning point (velocity from positive to not
    /// positive), at most one period of the current excitation plus one sample, then switch
    /// to `e` there: at that instant the base velocity is zero before and after, so the
    /// conditioning integrators see no velocity step. Returns the samples run.
    pub fn step_excitation(&mut self, e: Excitation, mut sink: impl FnMut(&Sample)) -> u64 {
        let old = self.rig.plant.excitation();
        let period_samples = if old.freq_hz > 0.0 {
            libm::ceil(1.0 / (old.freq_hz * self.rig.plant.sample_period_s())) as u64 + 1
        } else {
            0
        };
        let mut n = 0;
        let mut prev = self.rig.plant.outputs().x0_dot;
        while n < period_samples {
            let s = self.step();
            sink(&s);
            n += 1;
            let v = self.rig.plant.outputs().x0_dot;
            if prev > 0.0 && v <= 0.0 {
                break;
            }
            prev = v;
        }
        self.set_excitation(e);
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::abs;
    use crate::analysis::continuous::ContinuousLoop;
    use crate::analysis::digital::{DigitalLoop, LoopPlant};
    use crate::analysis::lockin::{whole_periods_len, LockIn};
    use crate::conditioning::ConditionerConfig;
    use crate::controller::gains::Gains;
    use crate::controller::linear::LinearLoop;
    use crate::controller::Uncontrolled;
    use crate::params::PlantParams;
    use crate::plant::linear::LinearPlant;
    use crate::plant::nonlinear::NonlinearPlant;

    #[test]
    fn sensor_ranges_refuse_extremes_by_field_and_keep_the_reference() {
        assert!(SensorConfig::REFERENCE.validate().is_ok());
        let with = |f: &dyn Fn(&mut SensorConfig)| {
            let mut s = SensorConfig::REFERENCE;
            f(&mut s);
            s.validate().err().map(|e| e.field)
        };
        for v in [1e300, 1e30, 1e5, 1e-5, 1e-300, 0.0, -1.0] {
            assert_eq!(with(&|s| s.accel.full_scale = v), Some("adc_full_scale_mps2"), "{v}");
        }
        // The ends of the range are accepted (noise 0 keeps the noise bound out of it).
        let (lo, hi) = SensorConfig::ADC_FULL_SCALE_RANGE_MPS2;
        assert_eq!(with(&|s| (s.accel.full_scale, s.noise_rms_mps2) = (lo, 0.0)), None);
        assert_eq!(with(&|s| s.accel.full_scale = hi), None);
        for v in [1e300, 1e4, 1e-4, 0.0] {
            assert_eq!(with(&|s| s.dac.full_scale = v), Some("dac_full_scale_v"), "{v}");
            assert_eq!(with(&|s| s.amplifier_gain = v), Some("amplifier_gain"), "{v}");
        }
        // Noise up to the ADC's full scale, not beyond (1e300 overflowed its power).
        assert_eq!(with(&|s| s.noise_rms_mps2 = 20.0), None);
        assert_eq!(with(&|s| s.noise_rms_mps2 = 20.000001), Some("noise_rms_mps2"));
        assert_eq!(with(&|s| s.noise_rms_mps2 = 1e300), Some("noise_rms_mps2"));
        // At the range's top the quantisation noise and the controller's f32 code values
        // are finite.
        let top = ConverterScale { bits: 24, full_scale: SensorConfig::ADC_FULL_SCALE_RANGE_MPS2.1 };
        let lsb = top.units_per_lsb();
        assert!((lsb * lsb / 12.0).is_finite() && top.to_units_f32(top.max_code()).is_finite());
    }

    /// Converters fine enough (24 bit) and noise-free, so that only the dynamics are compared.
    const IDEAL: SensorConfig = SensorConfig {
        accel: ConverterScale { bits: 24, full_scale: 20.0 },
        dac: ConverterScale { bits: 24, full_scale: 10.0 },
        amplifier_gain: 2.0,
        noise_rms_mps2: 0.0,
        seed: 1,
    };

    /// Settle for `settle_s`, then lock in on x1 and x0 over >= 2 s of whole periods.
    fn measure<P: Plant, C: Controller>(cl: &mut ClosedLoop<P, C>, f: f64, fs: f64, settle_s: f64) -> f64 {
        cl.run((settle_s * fs) as u64, |_| {});
        let n = whole_periods_len(f, fs, (2.0 * fs) as u64, (20.0 * fs) as u64).unwrap();
        let (mut l0, mut l1) = (LockIn::new(f, fs), LockIn::new(f, fs));
        cl.run(n, |s| {
            l0.push(s.plant.x0);
            l1.push(s.plant.x1);
        });
        abs(l1.amplitude()) / abs(l0.amplitude())
    }

    #[test]
    fn discretised_plant_matches_closed_form() {
        let p = PlantParams::REFERENCE;
        let a = ContinuousLoop::new(&p, &Gains::ZERO).unwrap();
        for f in [1.0, 5.5, 20.0] {
            let plant = LinearPlant::new(&p, 2000.0, Excitation::reference(f)).unwrap();
            let mut cl = ClosedLoop::new(SilRig::new(plant, IDEAL).unwrap(), Uncontrolled);
            let t = measure(&mut cl, f, 2000.0, 8.0);
            let r = t / a.transmissibility(f) - 1.0;
            // 0.1 % is the bound; the exact discretisation leaves only the decayed
            // start-up transient (e^{-8 s / 0.22 s}).
            assert!(r.abs() < 1e-3, "{f} Hz: {t} ({r:e})");
        }
    }

    #[test]
    fn linear_loop_in_time_matches_the_digital_loop_analysis() {
        // A stable set with every kind of term, through the real conditioning and delay.
        let g = Gains { kp: 100.0, kv: 300.0, ka: 5.0, kj: 0.01, kpb: 2000.0, kvb: 20.0, kab: -3.0 };
        let cfg = ConditionerConfig::REFERENCE;
        let d = DigitalLoop::new(&LoopPlant::OneDof(PlantParams::REFERENCE), &cfg.coefficients().unwrap(), &g).unwrap();
        assert!(d.stability().stable);
        for f in [2.0, 5.5, 10.0, 40.0] {
            let plant = LinearPlant::new(&PlantParams::REFERENCE, 2000.0, Excitation::reference(f)).unwrap();
            let ctrl = LinearLoop::new(cfg.coefficients().unwrap(), &g, 20.0).unwrap();
            let mut cl = ClosedLoop::new(SilRig::new(plant, IDEAL).unwrap(), ctrl);
            let t = measure(&mut cl, f, 2000.0, 40.0);
            let r = t / d.transmissibility(f) - 1.0;
            // f32 controller, 24-bit converters, filter transients after 40 s (12 time
            // constants of the 0.05 Hz corners): within 0.2 %.
            assert!(r.abs() < 2e-3, "{f} Hz: {t} vs {} ({r:e})", d.transmissibility(f));
        }
    }

    #[test]
    fn nonlinear_spring_agrees_for_small_motion_and_departs_at_large_stroke() {
        let p = PlantParams::REFERENCE;
        let fs = 2000.0;
        let run = |amp: f64, f: f64, nonlinear: bool| {
            let e = Excitation { amplitude_m: amp, freq_hz: f, phase_rad: 0.0 };
            if nonlinear {
                let plant = NonlinearPlant::new(&p, fs, e).unwrap();
                measure(&mut ClosedLoop::new(SilRig::new(plant, IDEAL).unwrap(), Uncontrolled), f, fs, 8.0)
            } else {
                let plant = LinearPlant::new(&p, fs, e).unwrap();
                measure(&mut ClosedLoop::new(SilRig::new(plant, IDEAL).unwrap(), Uncontrolled), f, fs, 8.0)
            }
        };
        for f in [1.0, 5.5, 20.0] {
            let (lin, nl) = (run(1e-4, f, false), run(1e-4, f, true));
            let r = nl / lin - 1.0;
            assert!(r.abs() < 5e-3, "0.1 mm at {f} Hz: {r:e}");
        }
        // At 10 mm near resonance the stroke is a large part of the spring volume.
        let (lin, nl) = (run(1e-2, 5.5, false), run(1e-2, 5.5, true));
        let r = nl / lin - 1.0;
        std::println!("10 mm base motion at 5.5 Hz: nonlinear |T| = {nl:.4}, linear {lin:.4} ({:+.1} %)", r * 100.0);
        assert!(r.abs() > 0.02, "{r}");
    }
}
