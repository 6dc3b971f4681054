//! Recorded base acceleration from a CSV or WAV file: checked whole before any work, then
//! streamed through the loop.
//!
//! # Design
//! A record is never held in memory: [`scan_record`] reads the file once (twice for CSV) to
//! check every sample and to find its rate, length and mean, then each run plays it from the
//! file through a [`RecordStream`] (a buffered reader and the two samples around the current
//! node), so memory does not grow with the record's length (a day at 2 kHz is 173 M samples).
//! A bad line is reported with its file and line number before a long run starts:
//! - CSV: a header row naming the time (s) and acceleration (m/s^2) columns (the scenario's
//!   `time_column`, `accel_column`); every row a number in each; time strictly increasing
//!   and uniformly spaced (the step that departs most from the mean step must be within 1e-3
//!   of it, which tolerates times printed with 6 significant digits); the rate is
//!   `1 / mean step`, rounded to a whole number of Hz when within 1e-9 of one.
//! - WAV: PCM 16/24/32-bit integer or 32-bit float, first channel; the rate from the header;
//!   `wav_full_scale_mps2` maps digital full scale to m/s^2.
//!
//! The record must be sampled at least at [`MIN_RATE_FACTOR`] times the top of the band the
//! evaluation reports (a 1-80 Hz floor needs >= 160 Hz). Playback onto the plant's nodes uses
//! the core's [`havis_core::base_motion::record`] rules (linear interpolation, mean removed),
//! so a file and the same samples as an array play the same bits.

use std::io::BufReader;
use std::path::{Path, PathBuf};

use havis_core::base_motion::record::{playback_len_nodes, playback_position, playback_value};
use havis_core::base_motion::AccelSource;

use thiserror::Error;

/// The record rate must be at least this many times the highest reported frequency.
pub const MIN_RATE_FACTOR: f64 = 2.0;
/// Relative tolerance on the uniformity of CSV time steps.
pub const TIME_STEP_TOL: f64 = 1e-3;

/// A record in memory: acceleration samples, m/s^2, at `rate_hz`.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordData {
    /// Base acceleration, m/s^2.
    pub accel_mps2: Vec<f64>,
    /// Sampling rate, Hz.
    pub rate_hz: f64,
}

impl RecordData {
    /// Duration, s.
    pub fn duration_s(&self) -> f64 {
        (self.accel_mps2.len().saturating_sub(1)) as f64 / self.rate_hz
    }

    /// A borrowed view (what the runs take).
    pub fn view(&self) -> RecordView<'_> {
        RecordView { accel_mps2: &self.accel_mps2, rate_hz: self.rate_hz }
    }
}

/// A record borrowed from its owner (a [`RecordData`], or a numpy array from Python): the
/// runs never copy the samples.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecordView<'a> {
    /// Base acceleration, m/s^2.
    pub accel_mps2: &'a [f64],
    /// Sampling rate, Hz.
    pub rate_hz: f64,
}

impl RecordView<'_> {
    /// The checks a file gets, for samples from elsewhere (Python): at least two samples,
    /// every one finite (the first bad index named), a rate within the accepted range and at
    /// least [`MIN_RATE_FACTOR`] x `band_top_hz`. `what` names the argument in messages.
    pub fn check(&self, what: &str, band_top_hz: f64) -> Result<(), crate::Error> {
        use crate::Error;
        if self.accel_mps2.len() < 2 {
            return Err(Error::invalid(what, format!("{what}: {} samples, needs at least 2", self.accel_mps2.len())));
        }
        if let Some(i) = self.accel_mps2.iter().position(|x| !x.is_finite()) {
            return Err(Error::invalid(
                format!("{what}[{i}]"),
                format!("{what}[{i}] = {}: every sample must be finite", self.accel_mps2[i]),
            ));
        }
        let (lo, hi) = havis_core::base_motion::record::RATE_RANGE_HZ;
        let need = (MIN_RATE_FACTOR * band_top_hz).max(lo);
        if !(self.rate_hz.is_finite() && self.rate_hz >= need && self.rate_hz <= hi) {
            return Err(Error::invalid("fs_hz", format!("fs_hz = {}: must be in [{need}, {hi}] Hz", self.rate_hz)));
        }
        Ok(())
    }
}

/// A rate from a CSV time column within this relative distance of a whole number of Hz is
/// taken as that number: times printed in decimal (`0.0005`) are not exact binary fractions,
/// and `1 / mean step` lands an ulp or so off 2000 Hz. Rounding makes a CSV and the same
/// samples passed with `fs_hz = 2000` give the same bits.
pub const WHOLE_RATE_TOL: f64 = 1e-9;

/// Why a record file was refused; every variant names the file.
#[derive(Debug, Error)]
pub enum RecordError {
    /// The file cannot be opened or read.
    #[error("{file}: cannot read: {error}")]
    Io {
        /// The file.
        file: String,
        /// The cause, shown in the message (and so not handed out again as `source()`,
        /// which a chain printer would print a second time).
        error: std::io::Error,
    },
    /// A problem at a line of a CSV file.
    #[error("{file}:{line}: {message}")]
    Line {
        /// The file.
        file: String,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A problem with the file as a whole.
    #[error("{file}: {message}")]
    File {
        /// The file.
        file: String,
        /// What is wrong.
        message: String,
    },
}

/// How to read a record file.
#[derive(Clone, Debug)]
pub struct RecordFormat<'a> {
    /// CSV time column name.
    pub time_column: &'a str,
    /// CSV acceleration column name.
    pub accel_column: &'a str,
    /// WAV: m/s^2 at digital full scale (required for WAV).
    pub wav_full_scale_mps2: Option<f64>,
    /// Highest frequency the evaluation reports, Hz (the rate must be >= 2x it).
    pub band_top_hz: f64,
    /// Largest |acceleration| accepted, m/s^2: the accelerometer's range
    /// (`sensors.adc_full_scale_mps2`), beyond which the sensor the controller reads clips.
    pub max_abs_mps2: f64,
}

/// Where the samples are in a record file.
#[derive(Clone, Debug, PartialEq)]
pub enum Layout {
    /// CSV: column indices of time and acceleration (after the header line).
    Csv {
        /// Index of the time column.
        time: usize,
        /// Index of the acceleration column.
        accel: usize,
    },
    /// WAV: first channel of `channels`, scaled to m/s^2.
    Wav {
        /// m/s^2 per unit of digital full scale.
        scale_mps2: f64,
        /// Interleaved channels.
        channels: usize,
    },
}

/// A checked record file: what [`scan_record`] learnt, enough to stream it.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordInfo {
    /// The file.
    pub path: PathBuf,
    /// Where the samples are.
    pub layout: Layout,
    /// Sampling rate, Hz.
    pub rate_hz: f64,
    /// Number of samples.
    pub samples: u64,
    /// Mean acceleration (removed in playback), m/s^2.
    pub mean_mps2: f64,
    /// The file as it was checked: size, bytes, and modification time. A file that differs
    /// when it is read for a run is refused ([`Samples::open`]).
    pub stamp: Stamp,
}

/// Size and modification time of a file, to see that it did not change.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Stamp {
    /// Size, bytes.
    pub len: u64,
    /// Modification time, if the OS gives one.
    pub modified: Option<std::time::SystemTime>,
}

impl Stamp {
    fn of(path: &Path, file: &str) -> Result<Self, RecordError> {
        let f = crate::input::open_regular(path).map_err(io_err(file))?;
        let m = f.metadata().map_err(io_err(file))?;
        Ok(Self { len: m.len(), modified: m.modified().ok() })
    }
}

impl RecordInfo {
    /// Duration, s.
    pub fn duration_s(&self) -> f64 {
        self.samples.saturating_sub(1) as f64 / self.rate_hz
    }
}

/// Read and check a record file (`.wav` by its extension, otherwise CSV), streaming.
pub fn scan_record(path: &Path, fmt: &RecordFormat<'_>) -> Result<RecordInfo, RecordError> {
    let file = path.display().to_string();
    let is_wav = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("wav"));
    let stamp = Stamp::of(path, &file)?;
    let mut info = if is_wav { scan_wav(path, &file, fmt)? } else { scan_csv(path, &file, fmt)? };
    if Stamp::of(path, &file)? != stamp {
        return Err(RecordError::File { file, message: "changed while it was being checked".into() });
    }
    info.stamp = stamp;
    let need = MIN_RATE_FACTOR * fmt.band_top_hz;
    if info.rate_hz < need {
        return Err(RecordError::File {
            file,
            message: format!(
                "sampled at {:.6} Hz: must be >= {need} Hz ({MIN_RATE_FACTOR}x the {} Hz top of the evaluated band)",
                info.rate_hz, fmt.band_top_hz
            ),
        });
    }
    let rmax = havis_core::base_motion::record::RATE_RANGE_HZ.1;
    if info.rate_hz > rmax {
        return Err(RecordError::File {
            file,
            message: format!("sampled at {} Hz: must be <= {rmax} Hz", info.rate_hz),
        });
    }
    Ok(info)
}

/// Read and check a record file and return its samples (for small records and tests; runs
/// stream the file instead, [`RecordStream`]).
pub fn read_record(path: &Path, fmt: &RecordFormat<'_>) -> Result<RecordData, RecordError> {
    let info = scan_record(path, fmt)?;
    let accel_mps2: Result<Vec<f64>, RecordError> = Samples::open(&info)?.collect();
    Ok(RecordData { accel_mps2: accel_mps2?, rate_hz: info.rate_hz })
}

fn io_err(file: &str) -> impl Fn(std::io::Error) -> RecordError + '_ {
    move |error| RecordError::Io { file: file.into(), error }
}

/// The data lines of a CSV file: `(1-based line number, text)`, skipping blank and `#` lines;
/// a line longer than [`crate::input::MAX_LINE_BYTES`] is refused at its number.
fn csv_lines(
    path: &Path,
    file: &str,
) -> Result<impl Iterator<Item = Result<(usize, String), RecordError>>, RecordError> {
    use crate::input::{CappedLines, LineError, MAX_LINE_BYTES};
    let f = crate::input::open_regular(path).map_err(io_err(file))?;
    let file = file.to_string();
    Ok(CappedLines::new(BufReader::new(f), MAX_LINE_BYTES)
        .map(|l| {
            // A UTF-8 byte-order mark (spreadsheets on Windows write one) is not part of the header.
            l.map(|(i, l)| (i, if i == 1 { l.strip_prefix('\u{feff}').map(str::to_owned).unwrap_or(l) } else { l }))
        })
        .filter_map(move |l| match l {
            Ok((_, l)) if l.trim().is_empty() || l.starts_with('#') => None,
            Ok(l) => Some(Ok(l)),
            Err(LineError::Io { source, .. }) => Some(Err(RecordError::Io { file: file.clone(), error: source })),
            Err(e) => Some(Err(RecordError::Line { file: file.clone(), line: e.line(), message: e.to_string() })),
        }))
}

fn cell(l: &str, c: usize, what: &str, line: usize, file: &str) -> Result<f64, RecordError> {
    let line_err = |message: String| RecordError::Line { file: file.into(), line, message };
    let s = l.split(',').nth(c).map(str::trim).ok_or_else(|| line_err(format!("missing the {what} column")))?;
    let v: f64 = s.parse().map_err(|_| {
        line_err(format!("{what} '{}' is not a number", crate::input::excerpt(s, crate::input::EXCERPT_CHARS)))
    })?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(line_err(format!("{what} is {v}: must be finite")))
    }
}

fn scan_csv(path: &Path, file: &str, fmt: &RecordFormat<'_>) -> Result<RecordInfo, RecordError> {
    let line_err = |line: usize, message: String| RecordError::Line { file: file.into(), line, message };
    let mut lines = csv_lines(path, file)?;
    let Some(h) = lines.next() else {
        return Err(RecordError::File {
            file: file.into(),
            message: "is empty: expected a header row and samples".into(),
        });
    };
    let (h_line, header) = h?;
    let names: Vec<&str> = header.split(',').map(|s| s.trim().trim_matches('"')).collect();
    let col = |want: &str| {
        names.iter().position(|n| *n == want).ok_or_else(|| {
            let have = crate::input::excerpt(&names.join(", "), 20 * crate::input::EXCERPT_CHARS);
            line_err(h_line, format!("no column '{want}' in the header (columns: {have})"))
        })
    };
    let (time, accel) = (col(fmt.time_column)?, col(fmt.accel_column)?);
    // Pass 1: every cell, increasing time, count, sum, span.
    let (mut n, mut sum, mut t_first, mut t_prev) = (0u64, 0.0, 0.0, f64::NEG_INFINITY);
    for l in lines {
        let (i, l) = l?;
        let (tv, av) = (cell(&l, time, fmt.time_column, i, file)?, cell(&l, accel, fmt.accel_column, i, file)?);
        if tv <= t_prev {
            return Err(line_err(i, format!("time {tv} s is not after the previous {t_prev} s: must increase")));
        }
        if av.abs() > fmt.max_abs_mps2 {
            return Err(line_err(
                i,
                format!(
                    "acceleration {} m/s^2 is beyond the accelerometer's range, +-{} m/s^2 \
                     (sensors.adc_full_scale_mps2)",
                    crate::config::num(av),
                    fmt.max_abs_mps2
                ),
            ));
        }
        if n == 0 {
            t_first = tv;
        }
        (t_prev, n, sum) = (tv, n + 1, sum + av);
    }
    if n < 2 {
        return Err(RecordError::File { file: file.into(), message: format!("has {n} samples: needs at least 2") });
    }
    let dt = (t_prev - t_first) / (n - 1) as f64;
    // Pass 2: the step that departs most from the mean step.
    let (mut worst, mut worst_line, mut worst_step, mut prev) = (0.0, 0, dt, None);
    for l in csv_lines(path, file)?.skip(1) {
        let (i, l) = l?;
        let tv = cell(&l, time, fmt.time_column, i, file)?;
        if let Some(p) = prev {
            let step: f64 = tv - p;
            if (step - dt).abs() > worst {
                (worst, worst_line, worst_step) = ((step - dt).abs(), i, step);
            }
        }
        prev = Some(tv);
    }
    if worst > TIME_STEP_TOL * dt {
        return Err(line_err(
            worst_line,
            format!("time step {worst_step} s differs from the mean step {dt} s by more than {TIME_STEP_TOL} of it: the record must be uniformly sampled"),
        ));
    }
    let rate = 1.0 / dt;
    let whole = rate.round();
    let rate_hz = if (rate - whole).abs() <= WHOLE_RATE_TOL * whole { whole } else { rate };
    Ok(RecordInfo {
        path: path.into(),
        layout: Layout::Csv { time, accel },
        rate_hz,
        samples: n,
        mean_mps2: sum / n as f64,
        stamp: Stamp::default(),
    })
}

fn scan_wav(path: &Path, file: &str, fmt: &RecordFormat<'_>) -> Result<RecordInfo, RecordError> {
    let bad = |message: String| RecordError::File { file: file.into(), message };
    let Some(scale_mps2) = fmt.wav_full_scale_mps2 else {
        return Err(bad("is a WAV file: set excitation.wav_full_scale_mps2 (m/s^2 at digital full scale)".into()));
    };
    let r = hound::WavReader::open(path).map_err(|e| bad(format!("not a readable WAV file: {e}")))?;
    let spec = r.spec();
    let info = RecordInfo {
        path: path.into(),
        layout: Layout::Wav { scale_mps2, channels: spec.channels.max(1) as usize },
        rate_hz: spec.sample_rate as f64,
        samples: 0,
        mean_mps2: 0.0,
        stamp: Stamp::default(),
    };
    let (mut n, mut sum) = (0u64, 0.0);
    for (i, x) in Samples::open(&info)?.enumerate() {
        let x = x?;
        if !x.is_finite() {
            return Err(bad(format!("sample {i} is {x}: must be finite")));
        }
        if x.abs() > fmt.max_abs_mps2 {
            return Err(bad(format!(
                "sample {i} is {} m/s^2: beyond the accelerometer's range, +-{} m/s^2 (sensors.adc_full_scale_mps2)",
                crate::config::num(x),
                fmt.max_abs_mps2
            )));
        }
        (n, sum) = (n + 1, sum + x);
    }
    if n < 2 {
        return Err(bad(format!("has {n} samples: needs at least 2")));
    }
    Ok(RecordInfo { samples: n, mean_mps2: sum / n as f64, ..info })
}

/// The samples of a checked record file, in order, m/s^2, read as they are needed.
pub struct Samples {
    inner: Box<dyn Iterator<Item = Result<f64, RecordError>> + Send>,
    /// Samples the check counted, and those given so far.
    expected: u64,
    given: u64,
    file: String,
}

impl Samples {
    /// Open a checked record file from its first sample. A file whose size or modification
    /// time is no longer what [`scan_record`] saw is refused, and one that ends before its
    /// checked sample count gives an error there: a record is checked once and then held
    /// stable, never read as new data.
    pub fn open(info: &RecordInfo) -> Result<Self, RecordError> {
        let file = info.path.display().to_string();
        if info.stamp != Stamp::default() && Stamp::of(&info.path, &file)? != info.stamp {
            return Err(RecordError::File {
                file,
                message: "changed since it was checked (size or modification time): a record must stay as it \
                          was for the whole run"
                    .into(),
            });
        }
        let inner: Box<dyn Iterator<Item = Result<f64, RecordError>> + Send> = match info.layout {
            Layout::Csv { accel, .. } => {
                let f = file.clone();
                Box::new(csv_lines(&info.path, &file)?.skip(1).map(move |l| {
                    let (i, l) = l?;
                    cell(&l, accel, "acceleration", i, &f)
                }))
            }
            Layout::Wav { scale_mps2, channels } => {
                let bad = |message: String| RecordError::File { file: file.clone(), message };
                let r = hound::WavReader::open(&info.path).map_err(|e| bad(format!("not a readable WAV file: {e}")))?;
                let spec = r.spec();
                let f = file.clone();
                let err = move |e: hound::Error| RecordError::File { file: f.clone(), message: format!("{e}") };
                match spec.sample_format {
                    hound::SampleFormat::Float => Box::new(
                        r.into_samples::<f32>()
                            .step_by(channels)
                            .map(move |s| s.map(|x| x as f64 * scale_mps2).map_err(&err)),
                    ),
                    hound::SampleFormat::Int => {
                        let full = (1i64 << (spec.bits_per_sample - 1)) as f64;
                        Box::new(
                            r.into_samples::<i32>()
                                .step_by(channels)
                                .map(move |s| s.map(|x| x as f64 / full * scale_mps2).map_err(&err)),
                        )
                    }
                }
            }
        };
        Ok(Self { inner, expected: info.samples, given: 0, file })
    }
}

impl Iterator for Samples {
    type Item = Result<f64, RecordError>;
    fn next(&mut self) -> Option<Self::Item> {
        // A stamp-less info (built while checking) has no count to hold the file to.
        if self.expected > 0 && self.given >= self.expected {
            return None;
        }
        match self.inner.next() {
            Some(x) => {
                self.given += 1;
                Some(x)
            }
            None if self.given < self.expected => {
                let msg = format!(
                    "ended after {} of its {} checked samples: it changed during the run",
                    self.given, self.expected
                );
                self.given = self.expected;
                Some(Err(RecordError::File { file: self.file.clone(), message: msg }))
            }
            None => None,
        }
    }
}

/// A checked record file played onto the plant's node grid, streamed: two samples in
/// memory, whatever the record's length. Plays exactly what
/// [`havis_core::base_motion::record::Record`] plays from the same samples in memory.
pub struct RecordStream<'a> {
    info: &'a RecordInfo,
    samples: Option<Samples>,
    ratio: f64,
    len_nodes: u64,
    node: u64,
    /// Index of `a`; `a`, `b` the samples at `index` and `index + 1` (b = a at the end).
    index: u64,
    a: f64,
    b: f64,
}

impl core::fmt::Debug for RecordStream<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("RecordStream").field("path", &self.info.path).field("node", &self.node).finish()
    }
}

impl<'a> RecordStream<'a> {
    /// Play `info` on a grid of `node_rate_hz` (opened at the first [`AccelSource::reset`],
    /// which the driven plants call when they are built).
    pub fn new(info: &'a RecordInfo, node_rate_hz: f64) -> Self {
        let ratio = info.rate_hz / node_rate_hz;
        Self {
            info,
            samples: None,
            ratio,
            len_nodes: playback_len_nodes(info.samples, ratio),
            node: 0,
            index: 0,
            a: 0.0,
            b: 0.0,
        }
    }

    fn pull(&mut self) -> f64 {
        // The file was checked whole; a read failing now (the file changed under the run)
        // holds the last sample rather than stopping the run.
        match self.samples.as_mut().and_then(Iterator::next) {
            Some(Ok(x)) => x,
            _ => self.b,
        }
    }
}

impl AccelSource for RecordStream<'_> {
    fn next_accel_mps2(&mut self) -> f64 {
        if self.node >= self.len_nodes {
            return 0.0;
        }
        let (i, frac) = playback_position(self.node, self.ratio);
        self.node += 1;
        let last = self.info.samples - 1;
        let i = i.min(last);
        while self.index < i {
            self.a = self.b;
            self.index += 1;
            self.b = if self.index < last { self.pull() } else { self.a };
        }
        playback_value(self.a, self.b, frac, self.info.mean_mps2)
    }

    fn reset(&mut self) {
        self.samples = Samples::open(self.info).ok();
        self.node = 0;
        self.index = 0;
        self.a = self.pull();
        self.b = self.pull();
    }

    fn len_nodes(&self) -> Option<u64> {
        Some(self.len_nodes)
    }

    fn kind(&self) -> &'static str {
        "record"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FMT: RecordFormat<'static> = RecordFormat {
        time_column: "t_s",
        accel_column: "accel_mps2",
        wav_full_scale_mps2: Some(2.0),
        band_top_hz: 80.0,
        max_abs_mps2: f64::INFINITY,
    };

    fn write(name: &str, text: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("havis-record-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    fn err(name: &str, text: &str) -> String {
        read_record(&write(name, text), &FMT).unwrap_err().to_string()
    }

    #[test]
    fn reads_columns_by_name_at_the_rate_of_the_time_column() {
        let mut s = String::from("# a comment\nindex,accel_mps2,t_s\n");
        for i in 0..1000 {
            s.push_str(&format!("{i},{},{}\n", (i as f64 * 0.1).sin(), i as f64 / 500.0));
        }
        let r = read_record(&write("ok.csv", &s), &FMT).unwrap();
        assert_eq!(r.accel_mps2.len(), 1000);
        assert!((r.rate_hz - 500.0).abs() < 1e-9);
        let printed: f64 = format!("{}", (7.0f64 * 0.1).sin()).parse().unwrap();
        assert_eq!(r.accel_mps2[7], printed, "parsed exactly as printed");
    }

    #[test]
    fn bad_records_are_refused_with_file_and_line() {
        let e = err("nan.csv", "t_s,accel_mps2\n0,1\n0.001,NaN\n0.002,1\n");
        assert!(e.contains("nan.csv:3:") && e.contains("finite"), "{e}");
        let e = err("col.csv", "time,accel_mps2\n0,1\n0.001,2\n");
        assert!(e.contains("col.csv:1:") && e.contains("no column 't_s'"), "{e}");
        let e = err("order.csv", "t_s,accel_mps2\n0,1\n0.002,1\n0.001,1\n");
        assert!(e.contains("order.csv:4:") && e.contains("increase"), "{e}");
        let e = err("gap.csv", "t_s,accel_mps2\n0,1\n0.001,1\n0.002,1\n0.004,1\n0.005,1\n");
        assert!(e.contains("gap.csv:5:") && e.contains("uniformly"), "{e}");
        let e = err("slow.csv", "t_s,accel_mps2\n0,1\n0.01,1\n0.02,1\n");
        assert!(e.contains("slow.csv") && e.contains(">= 160 Hz"), "{e}");
        let e = err("empty.csv", "");
        assert!(e.contains("empty.csv") && e.contains("empty"), "{e}");
        let e = err("short.csv", "t_s,accel_mps2\n0,1\n");
        assert!(e.contains("at least 2"), "{e}");
        let e = err("text.csv", "t_s,accel_mps2\n0,1\n0.001,abc\n");
        assert!(e.contains("text.csv:3:") && e.contains("'abc' is not a number"), "{e}");
    }

    #[test]
    fn the_stream_plays_the_same_bits_as_the_samples_in_memory() {
        // Rates whose ratio to the node grid is a whole, a fractional and an inexact number.
        for (rate, node_rate) in [(2000.0, 8000.0), (1500.0, 8000.0), (2000.0 / 3.0, 2000.0)] {
            let mut s = String::from("t_s,accel_mps2\n");
            let a: Vec<f64> =
                (0..3000).map(|i| (i as f64 * 0.37).sin() + 0.25 * (i as f64 * 0.011).cos() + 0.1).collect();
            for (i, x) in a.iter().enumerate() {
                // Shortest round-trip form (Display), as numpy.savetxt("%.17g") would.
                s.push_str(&format!("{},{x}\n", i as f64 / rate));
            }
            let info = scan_record(&write("stream.csv", &s), &RecordFormat { band_top_hz: 1.0, ..FMT }).unwrap();
            assert_eq!(info.samples, 3000);
            let mut mem = havis_core::base_motion::record::Record::new(&a, info.rate_hz, node_rate).unwrap();
            let mut stream = RecordStream::new(&info, node_rate);
            stream.reset();
            assert_eq!(stream.len_nodes(), mem.len_nodes());
            for j in 0..stream.len_nodes().unwrap() + 3 {
                let (x, y) = (stream.next_accel_mps2(), mem.next_accel_mps2());
                assert_eq!(x.to_bits(), y.to_bits(), "node {j} at {rate} Hz -> {node_rate} Hz: {x} vs {y}");
            }
            // Reset replays from the start.
            stream.reset();
            mem.reset();
            assert_eq!(stream.next_accel_mps2().to_bits(), mem.next_accel_mps2().to_bits());
        }
    }

    #[test]
    fn wav_int_and_float_scale_to_full_scale() {
        let dir = std::env::temp_dir().join(format!("havis-wav-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.wav");
        let spec = hound::WavSpec {
            channels: 2,
            sample_rate: 1000,
            bits_per_sample: 16,
            sample_format: hound::SampleFormat::Int,
        };
        let mut w = hound::WavWriter::create(&p, spec).unwrap();
        for i in 0..100i16 {
            w.write_sample(i * 100).unwrap();
            w.write_sample(-1i16).unwrap(); // second channel ignored
        }
        w.finalize().unwrap();
        let r = read_record(&p, &FMT).unwrap();
        assert_eq!(r.rate_hz, 1000.0);
        assert_eq!(r.accel_mps2.len(), 100);
        assert_eq!(r.accel_mps2[3], 300.0 / 32768.0 * 2.0);
        let e = read_record(&p, &RecordFormat { wav_full_scale_mps2: None, ..FMT }).unwrap_err().to_string();
        assert!(e.contains("wav_full_scale_mps2"), "{e}");
    }

    #[test]
    fn a_record_is_held_to_what_was_checked() {
        // 1 kHz, 50 samples; a BOM before the header is not part of its first name.
        let rows: String = (0..50).map(|i| format!("{},{}\n", i as f64 * 1e-3, (i % 7) as f64 * 0.1)).collect();
        let p = write("bom.csv", &format!("\u{feff}t_s,accel_mps2\n{rows}"));
        let info = scan_record(&p, &FMT).unwrap();
        assert_eq!(info.samples, 50);
        assert_eq!(Samples::open(&info).unwrap().count(), 50);
        // Beyond the accelerometer's range: refused with the line, compactly.
        let big = write("big.csv", "t_s,accel_mps2\n0,0\n0.001,1e298\n0.002,0\n");
        let e = scan_record(&big, &RecordFormat { max_abs_mps2: 19.6, ..FMT }).unwrap_err().to_string();
        assert!(e.contains(":3") && e.contains("1e298") && e.contains("19.6"), "{e}");
        // Changed after the check (cut to half): refused when a run opens it.
        std::fs::write(&p, format!("t_s,accel_mps2\n{}", &rows[..rows.len() / 2])).unwrap();
        let e = Samples::open(&info).err().expect("a changed record is refused").to_string();
        assert!(e.contains("changed since it was checked"), "{e}");
        // Cut while being read (same size and time faked by a stale stamp): the missing
        // samples are an error, not the end of the record.
        let short = RecordInfo { stamp: Stamp::of(&p, "bom.csv").unwrap(), ..info.clone() };
        let read: Vec<_> = Samples::open(&short).unwrap().collect();
        let last = read.last().unwrap().as_ref().unwrap_err().to_string();
        assert!(last.contains("of its 50 checked samples"), "{last}");
    }
}
