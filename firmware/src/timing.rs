//! Step timing from a free-running tick counter.
//!
//! # Design
//! A [`TickSource`] is an up-counter that wraps at `MASK + 1` (SysTick on the MCU, 24 bit;
//! nothing on the host). A [`StepMeter`] takes a tick at the start and at the end of every
//! control step, keeps the mean and the maximum, and calls a step late when it took longer
//! than its deadline in ticks. Differences are taken modulo the counter's width, so a step is
//! measured correctly as long as it is shorter than one wrap (2^24 ticks = 0.67 s at 25 MHz).
//!
//! QEMU (`mps2-an386`, `-icount shift=5`) runs one instruction per 2^5 ns = 32 ns of virtual
//! time and clocks SysTick at 25 MHz (40 ns per tick), so
//! `instructions = ticks * 40 / 32 = ticks * 5 / 4` ([`ticks_to_instructions_icount5`]).
//! The image checks this on a loop of known length at start-up.

/// A free-running up-counter.
pub trait TickSource {
    /// Counter mask: the counter counts `0..=MASK` and wraps.
    const MASK: u32;
    /// The current count.
    fn ticks(&mut self) -> u32;
}

/// A borrowed tick source is one too (several timed runs share one SysTick).
impl<T: TickSource> TickSource for &mut T {
    const MASK: u32 = T::MASK;
    fn ticks(&mut self) -> u32 {
        (**self).ticks()
    }
}

/// No timer: every step takes 0 ticks (the host, where only the outputs matter).
#[derive(Clone, Copy, Debug, Default)]
pub struct NoTicks;

impl TickSource for NoTicks {
    const MASK: u32 = u32::MAX;
    fn ticks(&mut self) -> u32 {
        0
    }
}

/// SysTick clock of the `mps2-an386` board in QEMU, Hz.
pub const MPS2_SYSTICK_HZ: u32 = 25_000_000;

/// Instructions per SysTick tick under `-icount shift=5`: 40 ns per tick / 32 ns per
/// instruction, as the exact ratio 5/4.
pub fn ticks_to_instructions_icount5(ticks: u64) -> u64 {
    ticks * 5 / 4
}

/// Mean and maximum step duration in ticks, and late steps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StepMeter {
    deadline_ticks: u32,
    start: Option<u32>,
    /// Steps measured.
    pub steps: u32,
    /// Sum of step durations, ticks.
    pub total_ticks: u64,
    /// Longest step, ticks.
    pub max_ticks: u32,
    /// Steps longer than the deadline.
    pub late: u32,
}

impl StepMeter {
    /// A meter calling a step late when it exceeds `deadline_ticks`.
    pub fn new(deadline_ticks: u32) -> Self {
        Self { deadline_ticks, ..Self::default() }
    }

    /// The deadline, ticks.
    pub fn deadline_ticks(&self) -> u32 {
        self.deadline_ticks
    }

    /// A step starts at `now`.
    pub fn begin(&mut self, now: u32) {
        self.start = Some(now);
    }

    /// The step that began last ends at `now` (counter of mask `mask`); returns `true` if
    /// it was late. Without a matching `begin`, nothing is recorded.
    pub fn end(&mut self, now: u32, mask: u32) -> bool {
        let Some(s) = self.start.take() else { return false };
        let d = now.wrapping_sub(s) & mask;
        self.steps = self.steps.saturating_add(1);
        self.total_ticks = self.total_ticks.saturating_add(d as u64);
        if d > self.max_ticks {
            self.max_ticks = d;
        }
        let late = d > self.deadline_ticks;
        if late {
            self.late = self.late.saturating_add(1);
        }
        late
    }

    /// The figures of `self` and `other` together (deadline of `self`; no step running).
    pub fn merged(&self, other: &StepMeter) -> StepMeter {
        StepMeter {
            deadline_ticks: self.deadline_ticks,
            start: None,
            steps: self.steps.saturating_add(other.steps),
            total_ticks: self.total_ticks.saturating_add(other.total_ticks),
            max_ticks: self.max_ticks.max(other.max_ticks),
            late: self.late.saturating_add(other.late),
        }
    }

    /// Mean step, ticks (0 before the first step).
    pub fn mean_ticks(&self) -> u64 {
        if self.steps == 0 {
            0
        } else {
            self.total_ticks / self.steps as u64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn meter_wraps_and_flags_late_steps() {
        let mut m = StepMeter::new(100);
        m.begin(0x00FF_FFF0);
        assert!(!m.end(0x0000_0010, 0x00FF_FFFF)); // 32 ticks across the wrap
        m.begin(5);
        assert!(m.end(200, 0x00FF_FFFF));
        assert_eq!((m.steps, m.max_ticks, m.late, m.total_ticks), (2, 195, 1, 227));
        assert_eq!(m.mean_ticks(), 113);
        assert!(!m.end(300, 0x00FF_FFFF), "no begin, nothing recorded");
        assert_eq!(m.steps, 2);
    }

    #[test]
    fn icount_ratio() {
        assert_eq!(ticks_to_instructions_icount5(12_500), 15_625);
    }
}
