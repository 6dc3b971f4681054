//! Tapped delay line of the state values: the network's input history (paper section 3).
//!
//! # Design
//! Owns the last `TAPS` samples of `SIGNALS` values. "Every time new data comes in, the
//! previous data is pushed ... when the total number of data becomes N, the oldest data is
//! removed": a ring buffer, one write per sample, no shifting of the window.
//!
//! The ring is **mirrored**: two copies of `TAPS` slots, each sample written into slot `head`
//! of both, with `head` moving *down* (`TAPS-1, .., 1, 0, TAPS-1, ..`). Read as one flat
//! array of `2 TAPS SIGNALS` floats, the `TAPS` slots from `head` on are then the window
//! newest first, always contiguous: [`DelayLine::window`] is a borrow, not a copy. Cost per
//! push: `2 SIGNALS` stores (14 for the 7 states) instead of a copy of `TAPS SIGNALS`
//! floats (70) into a separate input array, and the first layer reads the ring directly.
//! [`DelayLine::fill`] does the copy for callers that want their own array (benchmarked
//! against the borrow in `benches/nn_step.rs`).
//!
//! Window layout (newest first): `[s_k[0..SIGNALS], s_{k-1}[0..SIGNALS], .., s_{k-TAPS+1}]`,
//! i.e. input index `tap * SIGNALS + signal`. Before `TAPS` pushes the older taps are 0.
//!
//! ## The q15 copy
//! Each sample is also quantised once as it enters ([`crate::nn::fixed::quantise_input`]: the
//! network's fixed-point first layer reads `i16`), so the window exists in both forms
//! ([`DelayLine::input`]). The Cortex-M4F kernel reads the quantised window a word (two
//! values) at a time, so the window must start on a 4-byte boundary; with an odd number of
//! signals the start alternates between even and odd elements, so there are two quantised
//! mirrors, the second one element later in memory: the even windows are read from the
//! first, the odd ones from the second (`2 SIGNALS` more stores per push, instead of
//! unaligned loads). Whether every value of the window is finite is tracked by a countdown
//! (the quantised copy maps NaN to 0 and cannot tell).

use crate::nn::fixed::Aligned;
use crate::nn::mlp::Input;

/// The second quantised mirror: one `i16` of padding, so that element `k` of the ring sits
/// at byte `2 + 2 k` from a 4-byte boundary (word-aligned for odd `k`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
struct OddMirror<const SIGNALS: usize, const TAPS: usize> {
    pad: i16,
    ring: [[[i16; SIGNALS]; TAPS]; 2],
}

/// Ring buffer of the last `TAPS` samples of `SIGNALS` values.
#[derive(Clone, Debug, PartialEq)]
pub struct DelayLine<const SIGNALS: usize, const TAPS: usize> {
    /// Two identical copies of the ring (the mirror), slot-major.
    buf: [[[f32; SIGNALS]; TAPS]; 2],
    /// The quantised mirror read for windows that start at an even element.
    q_even: Aligned<[[[i16; SIGNALS]; TAPS]; 2]>,
    /// The same, one element later in memory: read for windows that start at an odd element.
    q_odd: Aligned<OddMirror<SIGNALS, TAPS>>,
    /// Slot of the newest sample, in `0..TAPS`.
    head: usize,
    /// Pushes until the last sample with a non-finite value leaves the window (0: every
    /// value in the window is finite).
    bad_left: usize,
}

impl<const SIGNALS: usize, const TAPS: usize> Default for DelayLine<SIGNALS, TAPS> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const SIGNALS: usize, const TAPS: usize> DelayLine<SIGNALS, TAPS> {
    /// Window length `SIGNALS TAPS`.
    pub const LEN: usize = {
        assert!(SIGNALS >= 1 && TAPS >= 1, "a delay line needs at least one signal and one tap");
        SIGNALS * TAPS
    };

    /// An all-zero history.
    pub const fn new() -> Self {
        let _ = Self::LEN; // compile-time shape check
        Self {
            buf: [[[0.0; SIGNALS]; TAPS]; 2],
            q_even: Aligned([[[0; SIGNALS]; TAPS]; 2]),
            q_odd: Aligned(OddMirror { pad: 0, ring: [[[0; SIGNALS]; TAPS]; 2] }),
            head: 0,
            bad_left: 0,
        }
    }

    /// Forget the history (all taps 0).
    pub fn clear(&mut self) {
        *self = Self::new();
    }

    /// Push the newest sample; the oldest drops out.
    pub fn push(&mut self, s: &[f32; SIGNALS]) {
        self.head = if self.head == 0 { TAPS - 1 } else { self.head - 1 };
        for copy in self.buf.iter_mut() {
            if let Some(slot) = copy.get_mut(self.head) {
                *slot = *s;
            }
        }
        let finite = crate::nn::fixed::all_finite(s);
        let mut q = [0i16; SIGNALS];
        crate::nn::ops::quantise_inputs(s, &mut q);
        for copy in self.q_even.0.iter_mut() {
            if let Some(slot) = copy.get_mut(self.head) {
                *slot = q;
            }
        }
        if SIGNALS % 2 == 1 {
            for copy in self.q_odd.0.ring.iter_mut() {
                if let Some(slot) = copy.get_mut(self.head) {
                    *slot = q;
                }
            }
        }
        self.bad_left = if finite { self.bad_left.saturating_sub(1) } else { TAPS };
    }

    /// The window in both forms (values, q15 copy, whether all are finite), for
    /// [`crate::nn::Mlp::forward_input`]; `None` unless `N == LEN`. The q15 window is
    /// 4-byte aligned (module docs).
    pub fn input<const N: usize>(&self) -> Option<Input<'_, N>> {
        let start = self.head * SIGNALS;
        let qflat = if start.is_multiple_of(2) {
            self.q_even.0.as_flattened().as_flattened()
        } else {
            self.q_odd.0.ring.as_flattened().as_flattened()
        };
        let q: &[i16; N] = qflat.get(start..start + Self::LEN)?.try_into().ok()?;
        Some(Input { x: self.window_array::<N>()?, q, finite: self.bad_left == 0 })
    }

    /// The window newest first (`LEN` values, layout in the module docs), borrowed.
    pub fn window(&self) -> &[f32] {
        let flat = self.buf.as_flattened().as_flattened();
        let start = self.head * SIGNALS;
        flat.get(start..start + Self::LEN).unwrap_or(&[])
    }

    /// The window as an array reference of length `N`; `None` unless `N == LEN` (a caller
    /// with `N == SIGNALS * TAPS` asserted at compile time never sees `None`).
    pub fn window_array<const N: usize>(&self) -> Option<&[f32; N]> {
        self.window().try_into().ok()
    }

    /// Copy the window newest first into `out` (the copying alternative to
    /// [`DelayLine::window`]); returns `false` and writes nothing unless `N == LEN`.
    pub fn fill<const N: usize>(&self, out: &mut [f32; N]) -> bool {
        match self.window_array::<N>() {
            Some(w) => {
                *out = *w;
                true
            }
            None => false,
        }
    }

    /// Tap `tap` (0 = newest) of the history, if in range.
    pub fn tap(&self, tap: usize) -> Option<&[f32; SIGNALS]> {
        self.buf.first().and_then(|b| b.get((self.head + tap) % TAPS)).filter(|_| tap < TAPS)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_is_newest_first_and_drops_the_oldest() {
        let mut d = DelayLine::<3, 4>::new();
        assert_eq!(d.window(), &[0.0; 12]);
        // Push sample n = [n, 10n, 100n] for n = 1..=9 and compare with the naive shift model.
        let mut naive = [[0.0f32; 3]; 4];
        for n in 1..=9 {
            let s = [n as f32, 10.0 * n as f32, 100.0 * n as f32];
            d.push(&s);
            naive.copy_within(0..3, 1);
            naive[0] = s;
            assert_eq!(d.window(), naive.as_flattened(), "after {n} pushes");
            assert_eq!(d.tap(0), Some(&s));
            assert_eq!(d.tap(3), Some(&naive[3]));
            assert_eq!(d.tap(4), None);
        }
        let mut out = [0.0; 12];
        assert!(d.fill(&mut out));
        assert_eq!(&out[..], d.window());
        let mut wrong = [0.0; 11];
        assert!(!d.fill(&mut wrong));
        assert!(d.window_array::<12>().is_some());
        assert!(d.window_array::<13>().is_none());
        d.clear();
        assert_eq!(d.window(), &[0.0; 12]);
    }

    #[test]
    fn quantised_window_follows_the_values_is_aligned_and_tracks_non_finite_samples() {
        // Odd and even signal counts: the odd one alternates between the two mirrors.
        fn check<const S: usize, const T: usize, const N: usize>() {
            let mut d = DelayLine::<S, T>::new();
            let mut r = crate::rng::SplitMix64::new(S as u64);
            for n in 0..5 * T {
                let mut s = [0.0f32; S];
                for v in s.iter_mut() {
                    *v = crate::nn::symmetric_f32(&mut r) * 20.0; // beyond the bound too
                }
                let bad = n == 2 * T;
                if bad {
                    s[S - 1] = f32::NAN;
                }
                d.push(&s);
                let inp = d.input::<N>().unwrap();
                assert!(inp.x.iter().zip(d.window()).all(|(a, b)| a.to_bits() == b.to_bits()));
                assert!(inp.q.iter().zip(inp.x).all(|(q, x)| *q == crate::nn::fixed::quantise_input(*x)), "push {n}");
                assert_eq!(inp.q.as_ptr() as usize % 4, 0, "push {n}: window not word-aligned");
                // Not finite from the bad push until it has left the window (T pushes).
                let expect_bad = n >= 2 * T && n < 3 * T;
                assert_eq!(inp.finite, !expect_bad, "push {n}");
            }
            assert!(d.input::<1>().is_none() || N == 1);
        }
        check::<7, 10, 70>();
        check::<3, 4, 12>();
        check::<2, 5, 10>();
        let inf = {
            let mut d = DelayLine::<2, 2>::new();
            d.push(&[f32::INFINITY, 0.0]);
            d.input::<4>().unwrap().finite
        };
        assert!(!inf);
    }

    #[test]
    fn single_tap_holds_the_newest_sample() {
        let mut d = DelayLine::<2, 1>::new();
        d.push(&[1.0, 2.0]);
        d.push(&[3.0, 4.0]);
        assert_eq!(d.window(), &[3.0, 4.0]);
    }
}
