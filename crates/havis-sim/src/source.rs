//! From the scenario's `[excitation]` to an [`AccelSource`] for the driven plants.
//!
//! # Design
//! [`AnySource`] is the run-time choice among the core's sources, without allocation per
//! sample (the generators are boxed once: the shaped one holds 1 024 tones). Every run of an
//! evaluation builds its own source from the same seed, so all modes and plants see the same
//! floor, sample for sample (a paired comparison). A record is borrowed from the caller's
//! [`crate::record::RecordData`] (or a numpy array): never copied.

use havis_core::base_motion::multisine::{Multisine, Tone as CoreTone};
use havis_core::base_motion::record::Record;
use havis_core::base_motion::shaped::{ShapedDefault, Target, DEFAULT_DF_HZ};
use havis_core::base_motion::AccelSource;

use crate::config::{vc_level_mps, Excitation, Scenario};
use crate::record::{RecordInfo, RecordStream, RecordView};
use crate::Error;

/// Most tones of a configured multi-sine (the scenario allows 256).
pub const MULTISINE_TONES: usize = 256;

/// A VC floor is synthesised this far under its class line (-0.25 dB): a floor exactly on
/// the line meets or misses it by the estimator's scatter (a few hundredths of a dB per band),
/// so it is placed where it measures as its class.
pub const VC_MARGIN: f64 = 0.971_627_951_577_106_2; // 10^(-0.25 / 20)

/// Any base-acceleration source a scenario can name (not `Clone`: a streamed file has one
/// reader per run).
#[derive(Debug)]
pub enum AnySource<'a> {
    /// `kind = "multisine"`.
    Multisine(Box<Multisine<MULTISINE_TONES>>),
    /// `kind = "random"` or `"vc"`: a seeded random-phase multisine shaped to the target.
    Shaped(Box<ShapedDefault>),
    /// An array from Python (or any samples in memory).
    Record(Record<'a>),
    /// `kind = "record"`: a checked file, streamed.
    Stream(Box<RecordStream<'a>>),
}

/// A recorded base acceleration for a run: samples in memory, or a checked file.
#[derive(Clone, Copy, Debug)]
pub enum RecordInput<'a> {
    /// Borrowed samples (a numpy array).
    Samples(RecordView<'a>),
    /// A file checked by [`crate::record::scan_record`], streamed by each run.
    File(&'a RecordInfo),
}

impl AccelSource for AnySource<'_> {
    fn next_accel_mps2(&mut self) -> f64 {
        match self {
            AnySource::Multisine(s) => s.next_accel_mps2(),
            AnySource::Shaped(s) => s.next_accel_mps2(),
            AnySource::Record(s) => s.next_accel_mps2(),
            AnySource::Stream(s) => s.next_accel_mps2(),
        }
    }
    fn reset(&mut self) {
        match self {
            AnySource::Multisine(s) => s.reset(),
            AnySource::Shaped(s) => s.reset(),
            AnySource::Record(s) => s.reset(),
            AnySource::Stream(s) => s.reset(),
        }
    }
    fn len_nodes(&self) -> Option<u64> {
        match self {
            AnySource::Multisine(s) => s.len_nodes(),
            AnySource::Shaped(s) => s.len_nodes(),
            AnySource::Record(s) => s.len_nodes(),
            AnySource::Stream(s) => s.len_nodes(),
        }
    }
    fn kind(&self) -> &'static str {
        match self {
            AnySource::Multisine(s) => s.kind(),
            AnySource::Shaped(s) => s.kind(),
            AnySource::Record(s) => s.kind(),
            AnySource::Stream(s) => s.kind(),
        }
    }
}

/// The source of the scenario's `[excitation]` on a grid of `node_rate_hz`; `record` must be
/// given for `kind = "record"` (read and checked by [`crate::record::read_record`]), and
/// when given it is the motion whatever the kind (Python passes its array this way).
pub fn build<'a>(scn: &Scenario, node_rate_hz: f64, record: Option<RecordInput<'a>>) -> Result<AnySource<'a>, Error> {
    let shaped = |t: Target| {
        ShapedDefault::new(node_rate_hz, DEFAULT_DF_HZ, scn.seed, t)
            .map(|s| AnySource::Shaped(Box::new(s)))
            .map_err(|e| Error::invalid("excitation", format!("excitation: {e}")))
    };
    match record {
        Some(RecordInput::Samples(r)) => return record_source(r, node_rate_hz),
        Some(RecordInput::File(f)) => return Ok(AnySource::Stream(Box::new(RecordStream::new(f, node_rate_hz)))),
        None => {}
    }
    match &scn.excitation {
        Excitation::SteppedSine => Err(Error::invalid(
            "excitation.kind",
            "excitation.kind = \"stepped_sine\" is the sweep: run `havis sweep` for it",
        )),
        Excitation::Random { band_hz: [lo, hi], rms_mps2 } => {
            shaped(Target::FlatAccel { f_lo_hz: *lo, f_hi_hz: *hi, rms_mps2: *rms_mps2 })
        }
        Excitation::Vc { class } => {
            let v = vc_level_mps(class).ok_or_else(|| {
                Error::invalid("excitation.class", format!("excitation.class = \"{class}\": unknown"))
            })?;
            shaped(Target::BandVelocity { velocity_rms_mps: v * VC_MARGIN })
        }
        Excitation::Multisine { tones } => {
            let t: Vec<CoreTone> =
                tones.iter().map(|t| CoreTone::new(t.freq_hz, t.amplitude_mps2, t.phase_rad)).collect();
            Multisine::new(node_rate_hz, &t)
                .map(|m| AnySource::Multisine(Box::new(m)))
                .map_err(|e| Error::invalid("excitation.tones", format!("excitation.tones: {e}")))
        }
        Excitation::Record { .. } => {
            Err(Error::invalid("excitation.kind", "excitation.kind = \"record\": the record file was not read"))
        }
    }
}

/// A record's samples as a source (borrowed).
pub fn record_source(r: RecordView<'_>, node_rate_hz: f64) -> Result<AnySource<'_>, Error> {
    Record::new(r.accel_mps2, r.rate_hz, node_rate_hz)
        .map(AnySource::Record)
        .map_err(|e| Error::invalid("record", format!("record: {e}")))
}
