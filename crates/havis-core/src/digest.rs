//! The digest's hash: FNV-1a 64 and each controller's contribution after the last step.
//!
//! # Design
//! FNV-1a 64 (offset basis `0xcbf29ce484222325`, prime `0x100000001b3`) over the bytes the
//! runner feeds it (`havis-firmware`'s `digest::run`: every commanded voltage's `f32` bits),
//! then each controller's learned state through [`DigestState`]: the hybrid's network
//! weights in `Mlp::weights_flat` order, the FIR's weights newest tap first, nothing for a
//! fixed law. Each controller's hook is implemented beside the controller (its module in
//! `controller/`), and `AnyController` (`controller::registry`) dispatches it.
//! Printed as `digest: <16 lower-case hex digits>` ([`DigestLine`]).

use core::fmt;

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
