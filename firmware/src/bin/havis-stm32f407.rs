//! STM32F407 board image: the sampling loop on the real converters.
//!
//! # Design
//! Starts the board (`havis_firmware::stm32f407::Board`, built for the MCU only: 168 MHz, TIM2 at 2 kHz triggering
//! the ADC1 injected pair and the DAC), builds the reference controller for the board's
//! 12-bit loop configuration, and steps the sampling loop forever. The loop's per-sample path
//! is bounded; the outer `loop` is the sampling process itself. A panic or a failed start
//! drives the coil to 0 V and parks the core.
//!
//! Build: `cargo build --release --target thumbv7em-none-eabihf --bin havis-stm32f407`.
//! Flash and run (not done in CI): `probe-rs run --chip STM32F407VGTx
//! target/thumbv7em-none-eabihf/release/havis-stm32f407`.
#![cfg_attr(target_os = "none", no_std, no_main)]
#![deny(unsafe_code)]

#[cfg(not(target_os = "none"))]
fn main() {}

#[cfg(target_os = "none")]
mod image {
    use cortex_m_rt::entry;
    use havis_core::reference::reference_controller;
    use havis_firmware::sampling::SamplingLoop;
    use havis_firmware::stm32f407::{dac_to_zero_volts, Board, BOARD_LOOP_CONFIG};
    use stm32f4::stm32f407 as pac;

    fn park() -> ! {
        loop {
            cortex_m::asm::wfi();
        }
    }

    #[entry]
    fn main() -> ! {
        let Some(dp) = pac::Peripherals::take() else { park() };
        let Ok(mut board) = Board::new(dp) else { park() };
        let Ok(ctrl) = reference_controller(BOARD_LOOP_CONFIG.sample_rate_hz as f64) else { park() };
        let Ok(mut lp) = SamplingLoop::new(ctrl, BOARD_LOOP_CONFIG) else { park() };
        loop {
            lp.step(&mut board);
        }
    }

    #[panic_handler]
    fn panic(_info: &core::panic::PanicInfo) -> ! {
        // SAFETY: after a panic no other code runs on this single-core MCU, so taking the
        // DAC's registers here cannot race with their owner; we only write the 0 V code.
        #[allow(unsafe_code)]
        let dac = unsafe { pac::DAC::steal() };
        dac_to_zero_volts(&dac);
        park()
    }
}
