//! QEMU `mps2-an386` bench image: instructions per control step of every controller.
//!
//! # Design
//! Runs the digest scenario's rig and loop ([`havis_firmware::digest::run_scenario`], the
//! code path of the digest image) once per controller with one SysTick: every mode of
//! `Mode::ALL` in its order, each built by the core's registry (`ControllerDesign::reference`)
//! and handed over as its concrete type (`ControllerDesign::visit`), labelled with its name
//! (`hybrid-paper` as `hybrid-70x16`, `fxlms` as `fxlms-64`), then `hybrid-140x32`
//! (`HybridPaperController<20, 140, 32>`). So `uncontrolled` is the sampling loop with a 0 V
//! controller (what every step costs anyway); `linear`, `skyhook`, `feedforward` their gain
//! sets in the linear loop; `hybrid-70x16` the reference hybrid `<10, 70, 16>` (its digest
//! equals the digest image's; phase `0-1 s` is its linear-only part, `1-3 s` forward +
//! backward); `fxlms-64` the reference filtered-x LMS (`FxlmsController<128>`, 64 taps; phase
//! `0-1 s` is its mass feedback with the reference and the secondary-path replica running,
//! `1-3 s` adds the FIR and its update); `hybrid`, `hybrid-fixed` the default hybrid
//! (`HybridController`: its estimator's filters run from the start, its sums and solves once the
//! adaptation starts, one stage of a window's solve in each of the four steps after the
//! window) and its fixed law alone. A new mode is benched (and its digest checked) without an
//! edit here.
//!
//! Then a breakdown of the reference network alone (`Mlp<70, 16>`, seeded, the hybrid's
//! default update blocks, inputs uniform in `[-1, 1)`, 64 forward/update pairs after 64 warm-up
//! pairs): `forward_borrowed`, `backward_update_with`, and the activation of 16 units
//! (`nn::ops::tanh_in_place`), each net of the SysTick-read overhead; then a check of that
//! activation kernel against `nn::arith::tanh`, value by value (a difference fails the run).
//!
//! Trace mode (semihosting argument `trace`, `scripts/m4_cycles.py` runs it): a short run of
//! the two hybrid sizes in the same rig and loop (20 linear steps, then 150 / 50 hybrid steps)
//! and of the network's parts (forward, update, leak, tanh) for both sizes, each timed part
//! bracketed by marker functions; QEMU logs the executed instructions and the script turns
//! them into a Cortex-M4 cycle estimate.
//!
//! Every line is prefixed with the controller's name (format of
//! `havis_firmware::mps2::report`); the `<name> digest:` lines of the modes are the digests of
//! [`havis_firmware::digest::run_mode`] for their modes, which `tests/tests/firmware_qemu.rs`
//! checks against the host (the phase labels of the report read "linear only" and "hybrid"
//! for every controller: for `fxlms-64` they are its mass feedback alone and with the FIR).
//! Figures are **instructions** (QEMU `-icount shift=5`,
//! SysTick x 5/4), not cycles, of steps 2-8 of the sampling loop; the simulated plant and the
//! digest's own bookkeeping are outside the timed part. Overruns of the emulated 500 us
//! deadline are reported, not fatal (the 140x32 network is expected to exceed it). Exit 0,
//! or 2 on a controller fault / non-finite command or a tanh kernel difference, 101 panic,
//! 102 hard fault.
//! Run: `cd firmware && cargo run --release --bin havis-qemu-bench`.
#![cfg_attr(target_os = "none", no_std, no_main)]
#![deny(unsafe_code)]

#[cfg(not(target_os = "none"))]
fn main() {}

#[cfg(target_os = "none")]
mod image {
    use cortex_m_rt::{entry, exception, ExceptionFrame};
    use havis_core::controller::hybrid_paper::HybridPaperController;
    use havis_core::controller::registry::{AnyController, ControllerDesign, WithController};
    use havis_core::controller::{Controller, Mode};
    use havis_core::digest::DigestState;
    use havis_core::nn::{symmetric_f32, Mlp, MlpLimits};
    use havis_core::reference::hybrid_paper_controller;
    use havis_core::rng::SplitMix64;
    use havis_firmware::digest::{bench_label, run_scenario, DigestRun};
    use havis_firmware::mps2::{report, SysTickCounter};
    use havis_firmware::sampling::LoopConfig;
    use havis_firmware::timing::MPS2_SYSTICK_HZ;
    use havis_firmware::timing::{ticks_to_instructions_icount5, TickSource};
    use havis_firmware::{hprintln, semihosting};

    /// One 500 us sample period at 25 MHz.
    const DEADLINE_TICKS: u32 = MPS2_SYSTICK_HZ / 2_000;

    /// A bare network as the hybrid controller builds it (seeded, biases held, the default
    /// update blocks unless `blocks` says otherwise), with weight bound `wmax`.
    fn bench_net<const INPUTS: usize, const HIDDEN: usize>(
        wmax: f32,
        biases: bool,
        blocks: usize,
    ) -> Option<Mlp<INPUTS, HIDDEN>> {
        let lim = MlpLimits::new(wmax, 20.0).ok()?;
        Mlp::seeded(0x0048_4156_4953, lim).with_bias_learning(biases).with_update_blocks(blocks).ok()
    }

    /// `HybridPaperConfig::DEFAULT.update_blocks`, what the hybrid controllers run.
    const BLOCKS: usize = havis_core::controller::hybrid_paper::HybridPaperConfig::DEFAULT.update_blocks;

    fn healthy(r: &DigestRun) -> bool {
        r.stats.controller_faults == 0 && r.stats.nonfinite_commands == 0 && r.stats.sensor_fault_events == 0
    }

    /// Mean and max of `n` timed intervals, ticks.
    #[derive(Default)]
    struct Acc {
        n: u64,
        sum: u64,
        max: u32,
    }

    impl Acc {
        fn add(&mut self, d: u32) {
            self.n += 1;
            self.sum += d as u64;
            self.max = self.max.max(d);
        }
        fn print(&self, what: &str, overhead: u32) {
            let mean = self.sum.checked_div(self.n).unwrap_or(0);
            hprintln!(
                "parts-70x16 {}: mean {} max {} instructions",
                what,
                ticks_to_instructions_icount5(mean.saturating_sub(overhead as u64)),
                ticks_to_instructions_icount5(self.max.saturating_sub(overhead) as u64)
            );
        }
    }

    /// The reference network's parts, timed one by one (see the module doc).
    fn parts(t: &mut SysTickCounter) {
        const MASK: u32 = <SysTickCounter as TickSource>::MASK;
        let Some(mut net) = bench_net::<70, 16>(32.0, false, BLOCKS) else { return };
        let mut rng = SplitMix64::new(3);
        let mut x = [0.0f32; 70];
        let (mut fwd, mut upd, mut tanh) = (Acc::default(), Acc::default(), Acc::default());
        let a = t.ticks();
        let b = t.ticks();
        let overhead = b.wrapping_sub(a) & MASK;
        for n in 0..128 {
            for v in x.iter_mut() {
                *v = symmetric_f32(&mut rng);
            }
            let a = t.ticks();
            let y = net.forward_borrowed(core::hint::black_box(&x));
            let b = t.ticks();
            let _ = net.backward_update_with(&x, 0.5 * x[0] - 0.25 * x[13] - y, 0.02);
            let c = t.ticks();
            let mut hs = [0.0f32; 16];
            for (h, xv) in hs.iter_mut().zip(x.iter()) {
                *h = core::hint::black_box(*xv) * 1.5;
            }
            let d = t.ticks();
            havis_core::nn::ops::tanh_in_place(core::hint::black_box(&mut hs));
            let e = t.ticks();
            core::hint::black_box(&hs);
            if n >= 64 {
                fwd.add(b.wrapping_sub(a) & MASK);
                upd.add(c.wrapping_sub(b) & MASK);
                tanh.add(e.wrapping_sub(d) & MASK);
            }
        }
        fwd.print("forward_borrowed (1120 MACs + 16 tanh)", overhead);
        upd.print("backward_update_with (70 x 16 / update_blocks weight updates + bounds)", overhead);
        tanh.print("16 x tanh (nn::ops::tanh_in_place)", overhead);
    }

    /// Trace mode (`-semihosting-config ...,arg=trace`, used by `scripts/m4_cycles.py`): a
    /// short run whose executed instruction stream QEMU logs. Each timed part is bracketed by
    /// calls to two `#[inline(never)]` marker functions, `trace_mark_in_<part>` and
    /// `trace_mark_out`, that the script finds by name in the symbol table; it counts the
    /// instructions executed between them (outside the markers) and weights them with the
    /// Cortex-M4 timings. The parts are those of the SysTick figures of the normal run.
    mod trace {
        use super::*;
        use havis_core::controller::hybrid_paper::HybridPaperConfig;
        use havis_core::nn::MlpWeights;
        use havis_core::reference::{reference_rig, RunPlan, REFERENCE_GAINS, REFERENCE_HYBRID_PAPER};
        use havis_firmware::digest::run;
        use havis_firmware::sampling::SamplingLoop;
        use havis_firmware::sil::SilHal;

        /// Linear-only steps before the hybrid start in the traced runs.
        const LINEAR_STEPS: u32 = 20;

        macro_rules! markers {
            ($($name:ident = $id:expr;)*) => {$(
                // A distinct constant per marker keeps LLVM from merging the bodies.
                #[inline(never)]
                fn $name() {
                    core::hint::black_box($id as u32);
                }
            )*};
        }
        markers! {
            trace_mark_out = 0;
            trace_mark_in_linear_70x16 = 1;
            trace_mark_in_hybrid_70x16 = 2;
            trace_mark_in_linear_140x32 = 3;
            trace_mark_in_hybrid_140x32 = 4;
            trace_mark_in_forward_70x16 = 5;
            trace_mark_in_update_70x16 = 6;
            trace_mark_in_leak_70x16 = 7;
            trace_mark_in_tanh16 = 8;
            trace_mark_in_forward_140x32 = 9;
            trace_mark_in_update_140x32 = 10;
            trace_mark_in_leak_140x32 = 11;
            trace_mark_in_tanh32 = 12;
            trace_mark_in_update_biases_70x16 = 13;
            trace_mark_in_update_clamped_70x16 = 14;
            trace_mark_in_update_full_70x16 = 15;
        }

        /// A tick source that marks the timed part of each loop step instead of reading a
        /// counter. `SilHal` reads its timer three times per step: at the end of the wait (out),
        /// at the start of the timed part (in) and in `end_step` (out).
        struct MarkTicks {
            calls: u32,
            linear: fn(),
            hybrid: fn(),
        }

        impl TickSource for MarkTicks {
            const MASK: u32 = u32::MAX;
            fn ticks(&mut self) -> u32 {
                let n = self.calls;
                self.calls = n.wrapping_add(1);
                if n % 3 == 1 {
                    if n / 3 < LINEAR_STEPS {
                        (self.linear)()
                    } else {
                        (self.hybrid)()
                    }
                } else {
                    trace_mark_out();
                }
                n
            }
        }

        fn loop_run<const TAPS: usize, const INPUTS: usize, const HIDDEN: usize>(
            hybrid_steps: u32,
            linear: fn(),
            hybrid: fn(),
        ) -> bool {
            let cfg = LoopConfig::REFERENCE;
            let h = HybridPaperConfig {
                hybrid_start_s: LINEAR_STEPS as f32 / cfg.sample_rate_hz,
                ..REFERENCE_HYBRID_PAPER
            };
            let Ok(coeffs) =
                havis_core::conditioning::ConditionerConfig::at_rate(cfg.sample_rate_hz as f64).coefficients()
            else {
                return false;
            };
            let Ok(ctrl) = HybridPaperController::<TAPS, INPUTS, HIDDEN>::new(&h, coeffs, &REFERENCE_GAINS) else {
                return false;
            };
            let Ok(rig) = reference_rig(cfg.sample_rate_hz as f64) else { return false };
            let mut hal = SilHal::with_timer(rig, MarkTicks { calls: 0, linear, hybrid }, u32::MAX);
            let Ok(mut lp) = SamplingLoop::new(ctrl, cfg) else { return false };
            let steps = LINEAR_STEPS + hybrid_steps;
            let plan = RunPlan { steps, phase_split: LINEAR_STEPS, takeover_from: steps };
            run(&mut hal, &mut lp, &plan);
            lp.stats().controller_faults == 0
        }

        /// The network's parts one by one, as `parts` times them.
        fn net_parts<const INPUTS: usize, const HIDDEN: usize>(marks: [fn(); 4], pairs: u32) {
            let Some(mut net) = bench_net::<INPUTS, HIDDEN>(32.0, false, BLOCKS) else { return };
            let mut rng = SplitMix64::new(3);
            let mut x = [0.0f32; INPUTS];
            let mut hs = [0.0f32; HIDDEN];
            let _ = MlpWeights::<INPUTS, HIDDEN>::PARAMS;
            for _ in 0..pairs {
                for v in x.iter_mut() {
                    *v = symmetric_f32(&mut rng);
                }
                for (h, xv) in hs.iter_mut().zip(x.iter()) {
                    *h = core::hint::black_box(*xv) * 1.5;
                }
                marks[0]();
                let y = net.forward_borrowed(core::hint::black_box(&x));
                trace_mark_out();
                marks[1]();
                let _ = net.backward_update_with(&x, 0.5 * x[0] - 0.25 * x[13] - y, 0.02);
                trace_mark_out();
                marks[2]();
                net.leak_next_unit(core::hint::black_box(0.9995));
                trace_mark_out();
                marks[3]();
                havis_core::nn::ops::tanh_in_place(core::hint::black_box(&mut hs));
                trace_mark_out();
                core::hint::black_box(&hs);
            }
        }

        /// The update's variants at the reference size: with bias learning on, with every row
        /// on the clamped path (a weight bound below the initial weights), and with every
        /// unit's input weights stepped (one update block).
        fn update_variants(pairs: u32) {
            for (mark, wmax, biases, blocks) in [
                (trace_mark_in_update_biases_70x16 as fn(), 32.0, true, BLOCKS),
                (trace_mark_in_update_clamped_70x16, 0.02, false, BLOCKS),
                (trace_mark_in_update_full_70x16, 32.0, false, 1),
            ] {
                let Some(mut net) = bench_net::<70, 16>(wmax, biases, blocks) else { return };
                let mut rng = SplitMix64::new(3);
                let mut x = [0.0f32; 70];
                for _ in 0..pairs {
                    for v in x.iter_mut() {
                        *v = symmetric_f32(&mut rng);
                    }
                    let y = net.forward_borrowed(core::hint::black_box(&x));
                    mark();
                    let _ = net.backward_update_with(&x, 0.5 * x[0] - 0.25 * x[13] - y, 0.02);
                    trace_mark_out();
                }
            }
        }

        /// The traced run; true if every controller stayed healthy.
        pub fn run_all() -> bool {
            let mut ok = loop_run::<10, 70, 16>(150, trace_mark_in_linear_70x16, trace_mark_in_hybrid_70x16);
            ok &= loop_run::<20, 140, 32>(50, trace_mark_in_linear_140x32, trace_mark_in_hybrid_140x32);
            net_parts::<70, 16>(
                [
                    trace_mark_in_forward_70x16,
                    trace_mark_in_update_70x16,
                    trace_mark_in_leak_70x16,
                    trace_mark_in_tanh16,
                ],
                64,
            );
            net_parts::<140, 32>(
                [
                    trace_mark_in_forward_140x32,
                    trace_mark_in_update_140x32,
                    trace_mark_in_leak_140x32,
                    trace_mark_in_tanh32,
                ],
                32,
            );
            update_variants(32);
            ok
        }
    }

    /// Does the network's tanh kernel give the bits of `nn::arith::tanh`? Every 65 537th
    /// `f32` bit pattern (65 536 values, every exponent and both signs) and the special
    /// values, 16 at a time; NaN only has to stay NaN. Prints the count of differences.
    fn tanh_kernel_matches() -> bool {
        let mut bad = 0u32;
        let mut total = 0u32;
        let mut buf = [0.0f32; 16];
        let specials =
            [0.0f32, -0.0, 9.5, -9.5, 9.02, 1e-30, f32::INFINITY, f32::NEG_INFINITY, f32::NAN, 0.5, -0.5, 3.0];
        let mut bits = 0u32;
        let mut n = 0usize;
        let check = |buf: &mut [f32; 16], len: usize, bad: &mut u32, total: &mut u32| {
            let want = buf.map(havis_core::nn::arith::tanh);
            havis_core::nn::ops::tanh_in_place(&mut buf[..len]);
            for (g, w) in buf[..len].iter().zip(&want) {
                *total += 1;
                if !(g.to_bits() == w.to_bits() || (g.is_nan() && w.is_nan())) {
                    *bad += 1;
                }
            }
        };
        loop {
            buf[n] = f32::from_bits(bits);
            n += 1;
            if n == 16 {
                check(&mut buf, 16, &mut bad, &mut total);
                n = 0;
            }
            let Some(next) = bits.checked_add(65_537) else { break };
            bits = next;
        }
        buf[..specials.len()].copy_from_slice(&specials);
        check(&mut buf, specials.len(), &mut bad, &mut total); // 12: an even count
        check(&mut buf, 11, &mut bad, &mut total); // odd: the last one through the Rust path
        hprintln!("tanh kernel: {} of {} values differ from nn::arith::tanh", bad, total);
        bad == 0
    }

    /// Do the quantisation kernels give the values of their definitions
    /// (`nn::fixed::quantise_input`, `nn::fixed::quantise_into`)? Inputs: every 65 537th
    /// `f32` bit pattern (every exponent, both signs, infinities and NaNs) and the ties and
    /// edges of the q15 grid, 7 at a time (the delay line's batch). Rows: 64 seeded rows of 70
    /// weights, each at its fitted multiplier and at 1.3x, 2x and 1e6 times it (in and out of
    /// range): the verdict, and when it is true the sum and values. Prints the counts.
    fn quantise_kernels_match() -> bool {
        use havis_core::nn::fixed;
        let (mut bad, mut total) = (0u32, 0u32);
        let mut check_inputs = |x: &[f32]| {
            let mut q = [0i16; 7];
            havis_core::nn::ops::quantise_inputs(x, &mut q[..x.len()]);
            for (qi, xi) in q.iter().zip(x) {
                total += 1;
                if *qi != fixed::quantise_input(*xi) {
                    bad += 1;
                }
            }
        };
        let mut buf = [0.0f32; 7];
        let (mut bits, mut n) = (0u32, 0usize);
        loop {
            buf[n] = f32::from_bits(bits);
            n += 1;
            if n == 7 {
                check_inputs(&buf);
                n = 0;
            }
            let Some(next) = bits.checked_add(65_537) else { break };
            bits = next;
        }
        for k in -40i32..40 {
            let t = (k as f32 + 0.5) / fixed::INPUT_SCALE; // ties
            check_inputs(&[t, -t, 16.0, -16.0, 15.999_75, -15.999_75, (k * 819) as f32 / fixed::INPUT_SCALE]);
        }
        let (mut rbad, mut rtotal) = (0u32, 0u32);
        let mut r = havis_core::rng::SplitMix64::new(77);
        for _ in 0..64 {
            let w: [f32; 70] = core::array::from_fn(|_| symmetric_f32(&mut r) * 0.3);
            let mut q = [0i16; 70];
            let Some(c) = fixed::fit_row(&w, &mut q) else { return false };
            for f in [1.0f32, 1.3, 2.0, 1e6] {
                let (mut qa, mut qb) = (fixed::Aligned([0i16; 70]), [0i16; 70]);
                let (sa, oka) = havis_core::nn::ops::quantise_into(&w, c * f, &mut qa.0);
                let (sb, okb) = fixed::quantise_into(&w, c * f, &mut qb);
                rtotal += 1;
                if oka != okb || (okb && (sa != sb || qa.0 != qb)) {
                    rbad += 1;
                }
            }
        }
        hprintln!(
            "quantise kernels: {} of {} inputs and {} of {} rows differ from nn::fixed",
            bad,
            total,
            rbad,
            rtotal
        );
        bad == 0 && rbad == 0
    }

    fn trace_requested() -> bool {
        let mut buf = [0u8; 64];
        let mut block = [buf.as_mut_ptr() as u32, buf.len() as u32];
        let mut r0: u32 = 0x15;
        // SAFETY: `bkpt 0xab` is the Thumb semihosting trap; for SYS_GET_CMDLINE the host
        // writes at most `block[1]` bytes into `buf` and the string length into `block[1]`,
        // both live on this stack frame for the whole call, and the result into r0.
        #[allow(unsafe_code)]
        unsafe {
            core::arch::asm!("bkpt #0xab", inout("r0") r0, in("r1") block.as_mut_ptr() as u32, options(nostack, preserves_flags));
        }
        let n = (block[1] as usize).min(buf.len());
        r0 == 0 && buf[..n].windows(5).any(|w| w == b"trace")
    }

    /// Run one mode's concrete controller in the digest scenario and report it; healthy?
    struct Bench<'a> {
        systick: &'a mut SysTickCounter,
        label: &'static str,
    }

    impl WithController for Bench<'_> {
        type Output = bool;
        fn with<C: Controller + DigestState + Clone + Into<AnyController>>(self, c: C) -> bool {
            let r = run_scenario(c, &mut *self.systick, DEADLINE_TICKS);
            report(self.label, &r);
            healthy(&r)
        }
    }

    #[entry]
    fn main() -> ! {
        let Some(cp) = cortex_m::Peripherals::take() else { semihosting::exit(101) };
        if trace_requested() {
            let ok = trace::run_all();
            hprintln!("trace: done");
            semihosting::exit(if ok { 0 } else { 2 })
        }
        let mut systick = SysTickCounter::new(cp.SYST);
        let fs = LoopConfig::REFERENCE.sample_rate_hz as f64;
        let mut ok = true;

        hprintln!("bench: instructions per control step (QEMU -icount shift=5, SysTick x 5/4), not cycles");
        // Every mode of the registry, each as its concrete type (`ControllerDesign::visit`: no
        // `AnyController` match in the step, which costs about 40 instructions); `uncontrolled`
        // is the sampling loop itself (ADC codes, scaling, saturation, DAC code) with 0 V.
        match ControllerDesign::reference(fs) {
            Ok(design) => {
                for mode in Mode::ALL {
                    let bench = Bench { systick: &mut systick, label: bench_label(mode) };
                    ok &= design.visit(mode, bench).unwrap_or(false);
                }
            }
            Err(_) => ok = false,
        }
        let big: Result<HybridPaperController<20, 140, 32>, _> = hybrid_paper_controller(fs);
        match big {
            Ok(c) => {
                let r = run_scenario(c, &mut systick, DEADLINE_TICKS);
                report("hybrid-140x32", &r);
                ok &= healthy(&r);
            }
            Err(_) => ok = false,
        }
        parts(&mut systick);
        ok &= tanh_kernel_matches();
        ok &= quantise_kernels_match();
        // The controller state lives on the stack (no .bss/.data): its size is the RAM it takes.
        hprintln!(
            "ram: LinearLoop {} B, HybridPaperController<10,70,16> {} B, HybridPaperController<20,140,32> {} B, SamplingLoop<ref hybrid> {} B",
            core::mem::size_of::<havis_core::controller::linear::LinearLoop>(),
            core::mem::size_of::<HybridPaperController<10, 70, 16>>(),
            core::mem::size_of::<HybridPaperController<20, 140, 32>>(),
            core::mem::size_of::<havis_firmware::sampling::SamplingLoop<HybridPaperController<10, 70, 16>>>()
        );
        hprintln!(
            "ram: Skyhook {} B, Feedforward {} B, FxlmsController<128> {} B, HybridController {} B",
            core::mem::size_of::<havis_core::controller::skyhook::Skyhook>(),
            core::mem::size_of::<havis_core::controller::feedforward::Feedforward>(),
            core::mem::size_of::<havis_core::controller::fxlms::ReferenceFxlms>(),
            core::mem::size_of::<havis_core::controller::hybrid::HybridController>()
        );
        semihosting::exit(if ok { 0 } else { 2 })
    }

    #[panic_handler]
    fn panic(info: &core::panic::PanicInfo) -> ! {
        hprintln!("panic: {}", info);
        semihosting::exit(101)
    }

    #[exception]
    #[allow(unsafe_code)]
    // SAFETY: cortex-m-rt requires the HardFault handler to be an `unsafe fn`; it only reads
    // the stacked frame it is given and exits.
    unsafe fn HardFault(ef: &ExceptionFrame) -> ! {
        hprintln!("hard fault at pc {:#010x}", ef.pc());
        semihosting::exit(102)
    }
}
