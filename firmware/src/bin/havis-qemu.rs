//! QEMU `mps2-an386` image: the sampling loop against the software-in-the-loop plant.
//!
//! # Design
//! Runs the reference digest scenario ([`havis_firmware::digest::run_reference`], the same
//! function the host's `havis digest` calls) with SysTick timing every control step, then
//! prints over semihosting:
//! ```text
//! icount: <n> instructions in <t> SysTick ticks (ratio <r>/1000, expected 1250)
//! digest: <16 hex>
//! steps: <n> overruns: <n> sensor_faults: <n> controller_faults: <n> nonfinite: <n>
//! instructions/step: mean <n> max <n> (deadline <n> = 500 us of virtual time)
//! instructions/step 0-1 s, linear only: mean <n> max <n> over <n> steps
//! instructions/step 1-3 s, hybrid: mean <n> max <n> over <n> steps
//! takeover 1.5-3 s: V_L rms <x> mV, V_N rms <x> mV
//! budget: hybrid step mean <n> of 10000 instructions: <ok|OVER>
//! ```
//! Instructions, not cycles: QEMU's `-icount shift=5` SysTick (see `havis_firmware::mps2`, built for the MCU only).
//! It exits 0, or non-zero on a fault: 1 sensor fault, 2 controller fault or non-finite
//! command, 4 SysTick/instruction calibration off, 101 panic, 102 hard fault.
//!
//! Timing does not set the exit code. QEMU's virtual CPU runs one instruction per 32 ns
//! (31.25 MIPS), so its 500 us "deadline" of 15 625 instructions says nothing about a
//! 168 MHz board; the project's yardstick is the 10 000-instruction budget of the reference
//! hybrid step, reported on the `budget:` line (and overruns of the emulated deadline are
//! counted on the `steps:` line). This image is the bit-exactness check; a timing regression
//! shows in its figures, not in its exit code.
//! Run: `cd firmware && cargo run --release --bin havis-qemu`.
#![cfg_attr(target_os = "none", no_std, no_main)]
#![deny(unsafe_code)]

#[cfg(not(target_os = "none"))]
fn main() {}

#[cfg(target_os = "none")]
mod image {
    use cortex_m_rt::{entry, exception, ExceptionFrame};
    use havis_firmware::digest::run_reference;
    use havis_firmware::mps2::{calibrate, report, SysTickCounter};
    use havis_firmware::timing::{ticks_to_instructions_icount5, MPS2_SYSTICK_HZ};
    use havis_firmware::{hprintln, semihosting};

    /// Deadline in SysTick ticks: one 500 us sample period at 25 MHz = 12 500 ticks
    /// (= 15 625 instructions of QEMU's 32 ns-per-instruction virtual CPU).
    const DEADLINE_TICKS: u32 = MPS2_SYSTICK_HZ / 2_000;

    /// Calibration loop lengths: 100k and 300k iterations, 400 000 instructions apart,
    /// 320 000 ticks, well inside SysTick's 2^24 range.
    /// Instruction budget of one reference hybrid step.
    const BUDGET_INSTRUCTIONS: u64 = 10_000;

    const CAL_N1: u32 = 100_000;
    const CAL_N2: u32 = 300_000;

    #[entry]
    fn main() -> ! {
        let Some(cp) = cortex_m::Peripherals::take() else { semihosting::exit(101) };
        let mut systick = SysTickCounter::new(cp.SYST);

        let (instr, ticks) = calibrate(&mut systick, CAL_N1, CAL_N2);
        let ratio_milli = if ticks == 0 { 0 } else { instr * 1000 / ticks as u64 };
        hprintln!(
            "icount: {} instructions in {} SysTick ticks (ratio {}/1000, expected 1250)",
            instr,
            ticks,
            ratio_milli
        );
        let cal_ok = ticks_to_instructions_icount5(ticks as u64).abs_diff(instr) * 1000 <= instr;

        let run = run_reference(systick, DEADLINE_TICKS);
        let s = run.stats;
        report("", &run);
        let hybrid_mean = ticks_to_instructions_icount5(run.phases[1].mean_ticks());
        let verdict = if hybrid_mean <= BUDGET_INSTRUCTIONS { "ok" } else { "OVER" };
        hprintln!("budget: hybrid step mean {} of {} instructions: {}", hybrid_mean, BUDGET_INSTRUCTIONS, verdict);
        let code = if s.sensor_fault_events > 0 {
            1
        } else if s.controller_faults > 0 || s.nonfinite_commands > 0 {
            2
        } else if !cal_ok {
            4
        } else {
            0
        };
        semihosting::exit(code)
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
