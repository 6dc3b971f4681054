//! The digest's hash: FNV-1a 64 and each controller's contribution after the last step.
//!
//! # Design
//! FNV-1a 64 (offset basis `0xcbf29ce484222325`, prime `0x100000001b3`) over the bytes the
//! runner feeds it (`havis-firmware`'s `digest::run`: every commanded voltage's `f32` bits),
//! then each controller's learned state through [`DigestState`]: the hybrid's network
//! weights in `Mlp::weights_flat` order, the FIR's weights newest tap first, nothing for a
//! fixed law. Beside the controllers and the reference scenario (`reference.rs`), so that a
//! new controller's digest hook sits in the core with its [`ModeController`] arm.
//! Printed as `digest: <16 lower-case hex digits>` ([`DigestLine`]).

use core::fmt;

use crate::controller::feedforward::Feedforward;
use crate::controller::fxlms::FxlmsController;
use crate::controller::hybrid::HybridController;
use crate::controller::linear::LinearLoop;
use crate::controller::residual::ResidualHybrid;
use crate::controller::skyhook::Skyhook;
use crate::controller::Uncontrolled;
use crate::reference::ModeController;

/// FNV-1a 64 offset basis.
pub const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
/// FNV-1a 64 prime, 2^40 + 2^8 + 0xb3.
pub const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// An FNV-1a 64 hasher.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Fnv1a64(u64);

impl Default for Fnv1a64 {
    fn default() -> Self {
        Self(FNV_OFFSET)
    }
}

impl Fnv1a64 {
    /// A fresh hasher.
    pub fn new() -> Self {
        Self::default()
    }
    /// A hasher continuing from `state`, the [`Fnv1a64::finish`] of an earlier one.
    pub fn resume(state: u64) -> Self {
        Self(state)
    }
    /// Absorb bytes.
    pub fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.0 ^= *b as u64;
            self.0 = self.0.wrapping_mul(FNV_PRIME);
        }
    }
    /// Absorb the 4 little-endian bytes of `x.to_bits()`.
    pub fn write_f32(&mut self, x: f32) {
        self.write(&x.to_bits().to_le_bytes());
    }
    /// The hash so far.
    pub fn finish(&self) -> u64 {
        self.0
    }
}

/// A controller's contribution to the digest after the last step (its learned state).
pub trait DigestState {
    /// Absorb the final state (network weights, `f32` bits, storage order).
    fn digest_state(&self, h: &mut Fnv1a64);
}

/// The printed form: `digest: <16 hex digits>`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DigestLine(pub u64);

impl fmt::Display for DigestLine {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "digest: {:016x}", self.0)
    }
}

impl DigestState for ModeController {
    fn digest_state(&self, h: &mut Fnv1a64) {
        match self {
            ModeController::Uncontrolled(c) => c.digest_state(h),
            ModeController::Linear(c) => c.digest_state(h),
            ModeController::Skyhook(c) => c.digest_state(h),
            ModeController::Feedforward(c) => c.digest_state(h),
            ModeController::Fxlms(c) => c.digest_state(h),
            ModeController::HybridPaper(c) => c.digest_state(h),
            ModeController::Hybrid(c) => c.digest_state(h),
        }
    }
}

/// The linear controller has no learned state: it adds nothing after the commands.
impl DigestState for LinearLoop {
    fn digest_state(&self, _h: &mut Fnv1a64) {}
}

/// No controller, no state.
impl DigestState for Uncontrolled {
    fn digest_state(&self, _h: &mut Fnv1a64) {}
}

/// A fixed gain set: no learned state.
impl DigestState for Skyhook {
    fn digest_state(&self, _h: &mut Fnv1a64) {}
}

/// A fixed gain set: no learned state.
impl DigestState for Feedforward {
    fn digest_state(&self, _h: &mut Fnv1a64) {}
}

/// The FIR's weights, newest tap first.
impl<const MAX_TAPS: usize> DigestState for FxlmsController<MAX_TAPS> {
    fn digest_state(&self, h: &mut Fnv1a64) {
        for &w in self.weights() {
            h.write_f32(w);
        }
    }
}

/// The default hybrid's learned state: the filtered-x learner's four weights and the base
/// gains the law runs with (the indirect adaptation's estimate).
impl DigestState for ResidualHybrid {
    fn digest_state(&self, h: &mut Fnv1a64) {
        for &w in self.weights() {
            h.write_f32(w);
        }
        for g in self.base_gains() {
            h.write_f32(g);
        }
    }
}

/// The hybrid controller's learned state: every network weight, `weights_flat` order.
impl<const TAPS: usize, const INPUTS: usize, const HIDDEN: usize> DigestState
    for HybridController<TAPS, INPUTS, HIDDEN>
{
    fn digest_state(&self, h: &mut Fnv1a64) {
        for w in self.network().weights_flat() {
            h.write_f32(w);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a64_known_vectors() {
        // Published FNV-1a 64 test vectors.
        let mut h = Fnv1a64::new();
        assert_eq!(h.finish(), 0xcbf29ce484222325);
        h.write(b"a");
        assert_eq!(h.finish(), 0xaf63dc4c8601ec8c);
        let mut h = Fnv1a64::new();
        h.write(b"foobar");
        assert_eq!(h.finish(), 0x85944171f73967e8);
    }

    #[test]
    fn line_format() {
        extern crate std;
        use std::string::ToString;
        assert_eq!(DigestLine(0xab).to_string(), "digest: 00000000000000ab");
    }
}
