//! Minimal ARM semihosting: print lines and exit with a code.
//!
//! # Design
//! Two operations are enough: `SYS_WRITE0` (0x04, a NUL-terminated string) and
//! `SYS_EXIT_EXTENDED` (0x20, parameter block `[ADP_Stopped_ApplicationExit = 0x20026, code]`),
//! which makes QEMU exit with `code`. A line is buffered on the stack (no heap) and sent in
//! one trap. Only for QEMU or a debugger-attached board: without a debugger, `bkpt` faults.

use core::fmt::{self, Write};

/// `SYS_WRITE0`: write a NUL-terminated string to the debug console.
const SYS_WRITE0: u32 = 0x04;
/// `SYS_EXIT_EXTENDED`: exit with a reason and a code.
const SYS_EXIT_EXTENDED: u32 = 0x20;
/// `ADP_Stopped_ApplicationExit`: the reason for a normal exit, carrying the code.
const ADP_STOPPED_APPLICATION_EXIT: u32 = 0x20026;

fn call(op: u32, arg: u32) -> u32 {
    let mut r0 = op;
    // SAFETY: `bkpt 0xab` is the Thumb semihosting trap; the host reads r0 (operation) and r1
    // (pointer to a parameter block or string that the caller keeps alive for the call) and
    // writes the result to r0. It touches no other register and no stack.
    #[allow(unsafe_code)]
    unsafe {
        core::arch::asm!("bkpt #0xab", inout("r0") r0, in("r1") arg, options(nostack, preserves_flags));
    }
    r0
}

/// A line buffer flushed through `SYS_WRITE0`.
pub struct Console {
    buf: [u8; 128],
    len: usize,
}

impl Console {
    /// An empty console buffer.
    pub const fn new() -> Self {
        Self { buf: [0; 128], len: 0 }
    }

    /// Send what is buffered.
    pub fn flush(&mut self) {
        if self.len == 0 {
            return;
        }
        self.buf[self.len] = 0;
        call(SYS_WRITE0, self.buf.as_ptr() as u32);
        self.len = 0;
    }
}

impl Default for Console {
    fn default() -> Self {
        Self::new()
    }
}

impl Write for Console {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        for &b in s.as_bytes() {
            // Keep one byte for the terminating NUL; NUL in the text would cut it short.
            if self.len + 1 >= self.buf.len() {
                self.flush();
            }
            self.buf[self.len] = if b == 0 { b'?' } else { b };
            self.len += 1;
            if b == b'\n' {
                self.flush();
            }
        }
        Ok(())
    }
}

/// Print formatted text to the host.
pub fn print(args: fmt::Arguments) {
    let mut c = Console::new();
    let _ = c.write_fmt(args);
    c.flush();
}

/// `println!` over semihosting.
#[macro_export]
macro_rules! hprintln {
    ($($arg:tt)*) => {
        $crate::semihosting::print(format_args!("{}\n", format_args!($($arg)*)))
    };
}

/// Exit the emulator (or stop the debugger's session) with `code`.
pub fn exit(code: u32) -> ! {
    let block = [ADP_STOPPED_APPLICATION_EXIT, code];
    call(SYS_EXIT_EXTENDED, block.as_ptr() as u32);
    // Not reached under QEMU; a debugger may resume: park.
    loop {
        cortex_m::asm::wfi();
    }
}
