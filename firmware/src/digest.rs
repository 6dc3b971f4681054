//! The digest of a fixed scenario: one number that says host and firmware agree bit for bit.
//!
//! # Design
//! **Definition.** FNV-1a 64 (offset basis `0xcbf29ce484222325`, prime `0x100000001b3`) over
//! the byte stream:
//! 1. for every control step `k = 0 .. steps-1`, in order: the 4 little-endian bytes of
//!    `f32::to_bits(v_cmd_k)`, where `v_cmd_k` is the coil voltage the sampling loop
//!    commanded (after saturation and fault handling, i.e. what went to the DAC);
//! 2. then the controller's final state as written by its [`DigestState`] hook (for the
//!    hybrid controller: every network weight's `f32` bits, little-endian, in the storage
//!    order of `Mlp::weights_flat`; the linear controller adds nothing).
//!
//! It is printed as one line, `digest: <16 lower-case hex digits>` ([`DigestLine`]).
//!
//! **The scenario** is `havis_core::reference` (rig, controllers, [`RunPlan::REFERENCE`])
//! and the hash with each controller's [`DigestState`] is `havis_core::digest`: the host, the
//! images and `havis live` take them from there. This module is the runner on the sampling
//! loop.
//!
//! **One code path.** [`run`] is the only loop that produces a digest; the host CLI
//! (`havis digest`) and the QEMU image both call [`run_reference`], which builds the
//! scenario and the SIL HAL and hands them to [`run`]. The QEMU bench image runs other
//! controllers through the same [`run_scenario`], and [`run_mode`] any [`Mode`]'s
//! controller (`ControllerDesign::reference`'s `build`, the core's registry): `hybrid-paper` is the reference scenario
//! itself (same digest). Their digests follow the same definition; the learned state of
//! `fxlms` is its weights (`f32` bits, newest tap first), the fixed laws add nothing. The
//! QEMU digest image prints one `<mode> digest: ...` line per mode after the reference line,
//! and the bench image their instructions per step. Only the tick source differs (none on the
//! host, SysTick on the image), and ticks never feed the arithmetic.
//!
//! **Timing and takeover.** [`run`] ends each step's timing right after the control step
//! ([`SilHal::end_step`]), so hashing is not charged to the controller; it keeps one
//! [`StepMeter`] per phase (before / from the hybrid start) and the RMS of `V_L` and `V_N`
//! over the last 1.5 s ([`Takeover`]), which shows that the network took over.
//! The RMS sums are `f64`, outside the timed part, and never feed the digest.

use havis_core::controller::{ControlOutput, Controller, Mode};
// The hash lives beside the controllers in the core; re-exported for the runner's users.
use havis_core::controller::registry::ControllerDesign;
pub use havis_core::digest::{DigestLine, DigestState, Fnv1a64, FNV_OFFSET, FNV_PRIME};
use havis_core::reference::{reference_controller, reference_rig, RunPlan};

use crate::sampling::{LoopConfig, LoopStats, SamplingLoop};
use crate::sil::{SilHal, SilPlant};
use crate::timing::{StepMeter, TickSource};

/// RMS of the two parts of the command over a window: did the network take over?
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Takeover {
    /// Samples in the window.
    pub samples: u32,
    /// Sum of `V_L^2`, V^2.
    pub v_l_sq: f64,
    /// Sum of `V_N^2`, V^2.
    pub v_n_sq: f64,
}

impl Takeover {
    /// Fold in one step's controller output.
    pub fn add(&mut self, o: &ControlOutput) {
        self.samples = self.samples.saturating_add(1);
        self.v_l_sq += o.v_l as f64 * o.v_l as f64;
        self.v_n_sq += o.v_n as f64 * o.v_n as f64;
    }
    fn rms(sq: f64, n: u32) -> f64 {
        if n == 0 {
            0.0
        } else {
            libm::sqrt(sq / n as f64)
        }
    }
    /// RMS of `V_L`, V.
    pub fn v_l_rms(&self) -> f64 {
        Self::rms(self.v_l_sq, self.samples)
    }
    /// RMS of `V_N`, V.
    pub fn v_n_rms(&self) -> f64 {
        Self::rms(self.v_n_sq, self.samples)
    }
}

/// What [`run`] measured.
#[derive(Clone, Copy, Debug, Default)]
pub struct RunReport {
    /// The digest.
    pub digest: u64,
    /// Control-step timing before and from [`RunPlan::phase_split`] (zero without ticks).
    pub phases: [StepMeter; 2],
    /// `V_L` and `V_N` RMS from [`RunPlan::takeover_from`] on.
    pub takeover: Takeover,
}

/// Run `plan.steps` samples of `lp` against `hal` and digest them (see the module doc).
pub fn run<P, C, T>(hal: &mut SilHal<P, T>, lp: &mut SamplingLoop<C>, plan: &RunPlan) -> RunReport
where
    P: SilPlant,
    C: Controller + DigestState,
    T: TickSource,
{
    let mut h = Fnv1a64::new();
    let mut r = RunReport::default();
    for k in 0..plan.steps {
        if k == plan.phase_split {
            r.phases[0] = hal.take_meter();
        }
        let out = lp.step(hal);
        hal.end_step();
        h.write_f32(out.v_cmd);
        if k >= plan.takeover_from {
            r.takeover.add(&out.ctl);
        }
    }
    let last = hal.take_meter();
    if plan.phase_split < plan.steps {
        r.phases[1] = last;
    } else {
        r.phases[0] = last;
    }
    lp.controller().digest_state(&mut h);
    r.digest = h.finish();
    r
}

/// Result of a digest run.
#[derive(Clone, Copy, Debug, Default)]
pub struct DigestRun {
    /// The digest.
    pub digest: u64,
    /// The loop's counters.
    pub stats: LoopStats,
    /// Control-step timing over the whole run (all zero without a tick source).
    pub meter: StepMeter,
    /// Control-step timing before (`[0]`) and from (`[1]`) the hybrid start.
    pub phases: [StepMeter; 2],
    /// `V_L` / `V_N` RMS over 1.5-3 s.
    pub takeover: Takeover,
    /// The controller's fault count at the end.
    pub controller_faults: u32,
}

/// Run controller `ctrl` in the digest scenario's rig and loop, timed by `timer` (deadline
/// `deadline_ticks` per step). A loop that fails to build gives digest 0.
pub fn run_scenario<C, T>(ctrl: C, timer: T, deadline_ticks: u32) -> DigestRun
where
    C: Controller + DigestState,
    T: TickSource,
{
    let cfg = LoopConfig::REFERENCE;
    let Ok(rig) = reference_rig(cfg.sample_rate_hz as f64) else { return DigestRun::default() };
    let mut hal = SilHal::with_timer(rig, timer, deadline_ticks);
    let Ok(mut lp) = SamplingLoop::new(ctrl, cfg) else { return DigestRun::default() };
    let r = run(&mut hal, &mut lp, &RunPlan::REFERENCE);
    DigestRun {
        digest: r.digest,
        stats: *lp.stats(),
        meter: r.phases[0].merged(&r.phases[1]),
        phases: r.phases,
        takeover: r.takeover,
        controller_faults: lp.stats().controller_faults,
    }
}

/// `mode`'s controller ([`ControllerDesign::reference`], built through the registry's
/// `AnyController`) in the digest scenario, timed by `timer`. A controller that fails to
/// build (validated constants) gives digest 0.
pub fn run_mode<T: TickSource>(mode: Mode, timer: T, deadline_ticks: u32) -> DigestRun {
    let design = ControllerDesign::reference(LoopConfig::REFERENCE.sample_rate_hz as f64);
    match design.and_then(|d| d.build(mode)) {
        Ok(ctrl) => run_scenario(ctrl, timer, deadline_ticks),
        Err(_) => DigestRun::default(),
    }
}

/// A mode's label in the bench image's report (`havis-qemu-bench`) and its QEMU test: its
/// name, with the size of the two sized controllers (`hybrid-70x16`, `fxlms-64`).
pub fn bench_label(mode: Mode) -> &'static str {
    match mode {
        Mode::HybridPaper => "hybrid-70x16",
        Mode::Fxlms => "fxlms-64",
        m => m.as_str(),
    }
}

/// The reference digest scenario, timed by `timer` (deadline `deadline_ticks` per step).
/// A scenario that fails to build (it is made of validated constants) gives digest 0.
pub fn run_reference<T: TickSource>(timer: T, deadline_ticks: u32) -> DigestRun {
    match reference_controller(LoopConfig::REFERENCE.sample_rate_hz as f64) {
        Ok(ctrl) => run_scenario(ctrl, timer, deadline_ticks),
        Err(_) => DigestRun::default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use havis_core::reference::{ReferenceController, ReferenceRig, REFERENCE_STEPS};

    /// The reference rig and controller at the reference loop's rate.
    fn reference_scenario() -> (ReferenceRig, ReferenceController, LoopConfig) {
        let cfg = LoopConfig::REFERENCE;
        let fs = cfg.sample_rate_hz as f64;
        (reference_rig(fs).unwrap(), reference_controller(fs).unwrap(), cfg)
    }

    #[test]
    fn sampling_loop_matches_core_closed_loop() {
        // The firmware loop and the core's ClosedLoop must command the same codes.
        extern crate std;
        let (rig, ctrl, cfg) = reference_scenario();
        let mut cl = havis_core::sim::ClosedLoop::new(rig.clone(), ctrl.clone());
        let mut hal = SilHal::new(rig);
        let mut lp = SamplingLoop::new(ctrl, cfg).unwrap();
        for k in 0..4000 {
            let s = cl.step();
            let o = lp.step(&mut hal);
            assert_eq!(o.code, s.dac, "sample {k}");
            assert_eq!(o.v_cmd.to_bits(), s.control.v.to_bits(), "sample {k}");
        }
    }

    #[test]
    fn reference_run_is_repeatable_and_healthy() {
        let a = run_reference(crate::timing::NoTicks, u32::MAX);
        let b = run_reference(crate::timing::NoTicks, u32::MAX);
        assert_eq!(a.digest, b.digest);
        assert_ne!(a.digest, 0);
        assert_eq!(a.stats.steps, REFERENCE_STEPS);
        assert_eq!(a.stats.overruns, 0);
        assert_eq!(a.stats.sensor_fault_events, 0);
        assert_eq!(a.stats.nonfinite_commands, 0);
        assert_eq!(a.controller_faults, 0);
    }

    #[test]
    fn the_network_takes_over() {
        extern crate std;
        let r = run_reference(crate::timing::NoTicks, u32::MAX);
        let (vl, vn) = (r.takeover.v_l_rms(), r.takeover.v_n_rms());
        std::println!("takeover 1.5-3 s: V_L rms {vl:.4} V, V_N rms {vn:.4} V, ratio {:.2}", vn / vl);
        assert_eq!(r.takeover.samples, 3_000);
        assert!(vn > 3.0 * vl, "V_N rms {vn} vs V_L rms {vl}");
    }

    #[test]
    fn every_mode_runs_healthy_and_hybrid_paper_is_the_reference() {
        extern crate std;
        let mut seen = std::vec::Vec::new();
        for mode in Mode::ALL {
            let r = run_mode(mode, crate::timing::NoTicks, u32::MAX);
            std::println!("{} digest: {:016x}", mode.as_str(), r.digest);
            assert_ne!(r.digest, 0, "{mode}");
            assert_eq!(r.stats.steps, REFERENCE_STEPS);
            assert_eq!((r.stats.nonfinite_commands, r.controller_faults, r.stats.sensor_fault_events), (0, 0, 0));
            assert!(!seen.contains(&r.digest), "{mode}: digest not distinct");
            seen.push(r.digest);
        }
        assert_eq!(
            run_mode(Mode::HybridPaper, crate::timing::NoTicks, u32::MAX).digest,
            run_reference(crate::timing::NoTicks, u32::MAX).digest
        );
        // The FIR takes over the base feedforward from 1 s on: by 1.5-3 s it carries the
        // command, the mass feedback only what is left.
        let r = run_mode(Mode::Fxlms, crate::timing::NoTicks, u32::MAX);
        let (vl, vn) = (r.takeover.v_l_rms(), r.takeover.v_n_rms());
        std::println!("fxlms takeover 1.5-3 s: V_L rms {vl:.4} V, V_N rms {vn:.4} V");
        assert!(vn > 10.0 * vl, "{vn} vs {vl}");
    }

    #[test]
    fn the_hybrid_adds_its_weights_to_the_digest() {
        let (rig, ctrl, cfg) = reference_scenario();
        let mut hal = SilHal::new(rig);
        let mut lp = SamplingLoop::new(ctrl, cfg).unwrap();
        let r = run(&mut hal, &mut lp, &RunPlan::REFERENCE);
        let mut lp2 = lp.clone();
        lp2.controller_mut().network_mut().weights_mut().w2[0] += 1.0e-3;
        let (mut a, mut b) = (Fnv1a64::resume(r.digest), Fnv1a64::resume(r.digest));
        // The digest is the commands' hash continued with the weights: changing one
        // weight changes the tail.
        lp.controller().digest_state(&mut a);
        lp2.controller().digest_state(&mut b);
        assert_ne!(a, b);
        assert_eq!(lp.controller().network().weights_flat().count(), 70 * 16 + 2 * 16 + 1);
    }
}
