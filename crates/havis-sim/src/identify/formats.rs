//! Identification records in WAV and MCAP form, beside the CSV of [`super::record`].
//!
//! # Design
//! Every reader returns the same [`Channels`] as [`super::record::read_csv`], so the estimate
//! does not know where a record came from, and refuses bad input naming the file, the channel
//! (or topic and field) and the range allowed.
//!
//! - **WAV** ([`read_wav`]): PCM 16/24/32-bit integer or 32-bit float, one role per channel
//!   ([`ChannelMap`], `coil_v=0,base_accel_mps2=1,payload_accel_mps2=2` by default, `coil_a`
//!   and `excitation_v` optional). As in `havis evaluate --record`, a WAV sample is a fraction
//!   of digital full scale and [`WavScales`] gives the physical value there, one for all
//!   channels or one per role; a WAV record without it is refused (a WAV does not say its
//!   units). The rate is the header's. A sample at digital full scale (within
//!   [`FullScale::AT_RAIL`]) is a clipped converter, refused like a CSV channel at its rail;
//!   a float sample beyond +/-1 is out of the format's range. Samples are streamed from the
//!   file; memory is the record's samples, never a length the header declares.
//! - **MCAP** ([`read_mcap`]), read with [`crate::mcap_log::read_log_file`] (its allocations
//!   bounded by the file's size): the topic [`TOPIC_IDENTIFY`] that `havis identify
//!   --simulate` writes ([`write_mcap`]: the record's channels, one message per sample), or,
//!   in a log without it (`havis simulate`, `havis live`), the command `v` of `/controller`
//!   as `coil_v` and the true accelerations `x0_ddot`, `x1_ddot` of `/plant`, the two topics
//!   joined on log time. Both command and state are stamped with the sample they belong to,
//!   so the voltage timing is `command`. The log time gives the rate, and must be uniform:
//!   a gap (a lost sample) or a decimated log is refused with the rows where it is.
//!
//! [`write_wav`] and [`write_mcap`] write a record in those forms (the experiment's outputs,
//! and the cross-checks of the tests).

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use super::record::{uniform_rate, Channels, FullScale};
use super::IdentifyError;

/// The topic of identification records in an MCAP log.
pub const TOPIC_IDENTIFY: &str = "/identify";

/// The record's roles in the order [`write_wav`] writes them.
pub const ROLES: [&str; 5] = ["coil_v", "base_accel_mps2", "payload_accel_mps2", "coil_a", "excitation_v"];

/// Which WAV channel (0-based) holds each role.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChannelMap {
    /// Coil voltage.
    pub coil_v: usize,
    /// Base acceleration.
    pub base_accel_mps2: usize,
    /// Payload acceleration.
    pub payload_accel_mps2: usize,
    /// Coil current (optional).
    pub coil_a: Option<usize>,
    /// Excitation (optional).
    pub excitation_v: Option<usize>,
}

impl Default for ChannelMap {
    /// Channels 0, 1, 2: voltage, base, payload; no current, no excitation.
    fn default() -> Self {
        Self { coil_v: 0, base_accel_mps2: 1, payload_accel_mps2: 2, coil_a: None, excitation_v: None }
    }
}

impl ChannelMap {
    /// Parse `role=index,...` over the default map (roles of [`ROLES`]).
    pub fn parse(spec: &str) -> Result<Self, IdentifyError> {
        let mut m = Self::default();
        for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let (role, idx) = item.split_once('=').ok_or_else(|| {
                IdentifyError::new(format!("--channels `{item}`: expected role=index, roles {}", ROLES.join(", ")))
            })?;
            let idx: usize = idx.trim().parse().map_err(|_| {
                IdentifyError::new(format!(
                    "--channels `{item}`: the channel must be a whole number >= 0 (the first channel is 0)"
                ))
            })?;
            match role.trim() {
                "coil_v" => m.coil_v = idx,
                "base_accel_mps2" => m.base_accel_mps2 = idx,
                "payload_accel_mps2" => m.payload_accel_mps2 = idx,
                "coil_a" => m.coil_a = Some(idx),
                "excitation_v" => m.excitation_v = Some(idx),
                other => {
                    return Err(IdentifyError::new(format!(
                        "--channels: unknown role `{other}`; the roles are {}",
                        ROLES.join(", ")
                    )))
                }
            }
        }
        let roles = m.roles();
        for (i, (r, c)) in roles.iter().enumerate() {
            if let Some((r2, _)) = roles[..i].iter().find(|(_, c2)| c2 == c) {
                return Err(IdentifyError::new(format!("--channels: {r2} and {r} are both channel {c}")));
            }
        }
        Ok(m)
    }

    /// `(role, channel)` of every mapped role.
    pub fn roles(&self) -> Vec<(&'static str, usize)> {
        let mut v = vec![
            ("coil_v", self.coil_v),
            ("base_accel_mps2", self.base_accel_mps2),
            ("payload_accel_mps2", self.payload_accel_mps2),
        ];
        v.extend(self.coil_a.map(|c| ("coil_a", c)));
        v.extend(self.excitation_v.map(|c| ("excitation_v", c)));
        v
    }
}

/// The physical value at digital full scale of each role of a WAV record (V, m/s^2, A).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WavScales {
    /// Coil voltage, V.
    pub coil_v: Option<f64>,
    /// Base acceleration, m/s^2.
    pub base_accel_mps2: Option<f64>,
    /// Payload acceleration, m/s^2.
    pub payload_accel_mps2: Option<f64>,
    /// Coil current, A.
    pub coil_a: Option<f64>,
    /// Excitation, V.
    pub excitation_v: Option<f64>,
}

impl WavScales {
    /// The same full scale for every channel.
    pub fn all(x: f64) -> Self {
        Self {
            coil_v: Some(x),
            base_accel_mps2: Some(x),
            payload_accel_mps2: Some(x),
            coil_a: Some(x),
            excitation_v: Some(x),
        }
    }

    /// Parse `X` (every channel) or `role=X,...` (`--wav-full-scale`); each finite and > 0.
    pub fn parse(spec: &str) -> Result<Self, IdentifyError> {
        let bad = |item: &str, why: &str| IdentifyError::new(format!("--wav-full-scale `{item}`: {why}"));
        let num = |item: &str, s: &str| -> Result<f64, IdentifyError> {
            match s.trim().parse::<f64>() {
                Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
                _ => Err(bad(
                    item,
                    "the full scale must be a finite number > 0 (the physical value at digital full scale)",
                )),
            }
        };
        let spec = spec.trim();
        if !spec.contains('=') {
            return Ok(Self::all(num(spec, spec)?));
        }
        let mut s = Self::default();
        for item in spec.split(',').map(str::trim).filter(|x| !x.is_empty()) {
            let (role, x) = item.split_once('=').ok_or_else(|| bad(item, "expected role=X (or one X for all)"))?;
            let x = Some(num(item, x)?);
            match role.trim() {
                "coil_v" => s.coil_v = x,
                "base_accel_mps2" => s.base_accel_mps2 = x,
                "payload_accel_mps2" => s.payload_accel_mps2 = x,
                "coil_a" => s.coil_a = x,
                "excitation_v" => s.excitation_v = x,
                other => return Err(bad(item, &format!("unknown role `{other}`; the roles are {}", ROLES.join(", ")))),
            }
        }
        Ok(s)
    }

    /// The full scale of `role`.
    pub fn of(&self, role: &str) -> Option<f64> {
        match role {
            "coil_v" => self.coil_v,
            "base_accel_mps2" => self.base_accel_mps2,
            "payload_accel_mps2" => self.payload_accel_mps2,
            "coil_a" => self.coil_a,
            "excitation_v" => self.excitation_v,
            _ => None,
        }
    }
}

fn wav_err(file: &str, m: String) -> IdentifyError {
    IdentifyError::new(format!("record {file}: {m}")).in_file(file)
}

/// Read a WAV record (see the module doc).
pub fn read_wav(path: &Path, map: &ChannelMap, scales: &WavScales) -> Result<Channels, IdentifyError> {
    let file = path.display().to_string();
    let f = crate::input::open_regular(path).map_err(|e| wav_err(&file, format!("cannot read: {e}")))?;
    let r = hound::WavReader::new(std::io::BufReader::new(f))
        .map_err(|e| wav_err(&file, format!("not a readable WAV file: {e}")))?;
    let spec = r.spec();
    let nch = spec.channels as usize;
    let roles = map.roles();
    let mut scale = Vec::with_capacity(roles.len());
    for (role, c) in &roles {
        if *c >= nch {
            return Err(wav_err(
                &file,
                format!(
                    "channel {c} ({role}): the file has {nch} channel(s), 0-{}; map the roles with --channels {role}=N",
                    nch.saturating_sub(1)
                ),
            )
            .in_column(role));
        }
        let fs = scales.of(role).ok_or_else(|| {
            wav_err(
                &file,
                format!(
                    "channel {c} ({role}): a WAV record needs its full scale (the physical value at digital full scale): \
                     --wav-full-scale X for every channel, or --wav-full-scale {role}=X,..."
                ),
            )
            .in_column(role)
        })?;
        scale.push(fs);
    }
    // Digital full scale is 1.0 for float samples and 2^(bits-1) for integers.
    let full = match spec.sample_format {
        hound::SampleFormat::Float => 1.0,
        hound::SampleFormat::Int => (1i64 << (spec.bits_per_sample.clamp(1, 32) - 1)) as f64,
    };
    let samples: Box<dyn Iterator<Item = Result<f64, hound::Error>>> = match spec.sample_format {
        hound::SampleFormat::Float => Box::new(r.into_samples::<f32>().map(|s| s.map(f64::from))),
        hound::SampleFormat::Int => Box::new(r.into_samples::<i32>().map(|s| s.map(f64::from))),
    };
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); roles.len()];
    let mut clipped = vec![0usize; roles.len()];
    let rail = 1.0 - FullScale::AT_RAIL;
    let mut frame = vec![0.0; nch];
    let mut k = 0usize;
    for s in samples {
        let x = s.map_err(|e| wav_err(&file, format!("frame {}: cannot read: {e}", k / nch)))? / full;
        frame[k % nch] = x;
        k += 1;
        if !k.is_multiple_of(nch) {
            continue;
        }
        let fr = k / nch - 1;
        for (j, (role, c)) in roles.iter().enumerate() {
            let x = frame[*c];
            if !x.is_finite() || x.abs() > 1.0 {
                return Err(wav_err(
                    &file,
                    format!("channel {c} ({role}), frame {fr}: {x} is outside the digital range [-1, 1]"),
                )
                .in_column(role));
            }
            if x.abs() >= rail {
                clipped[j] += 1;
            }
            cols[j].push(x * scale[j]);
        }
    }
    if !k.is_multiple_of(nch) {
        return Err(wav_err(&file, format!("ends inside a frame ({} of {nch} samples)", k % nch)));
    }
    for (j, (role, c)) in roles.iter().enumerate() {
        if clipped[j] > 0 {
            return Err(wav_err(
                &file,
                format!(
                    "channel {c} ({role}): {} samples at digital full scale (|x| >= {rail} of +/-{}): the channel is \
                     clipped, the record is not linear; lower the excitation or raise the range",
                    clipped[j], scale[j]
                ),
            )
            .in_column(role));
        }
    }
    let mut it = cols.into_iter();
    let mut next = || it.next().unwrap_or_default();
    let (v, b, y) = (next(), next(), next());
    let coil_a = map.coil_a.map(|_| next());
    let excitation_v = map.excitation_v.map(|_| next());
    Ok(Channels {
        rate_hz: spec.sample_rate as f64,
        coil_v: v,
        base_accel_mps2: b,
        payload_accel_mps2: y,
        coil_a,
        excitation_v,
    })
}

/// The sample format [`write_wav`] writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WavFormat {
    /// 16-bit integer PCM (rounded to the nearest code).
    Int16,
    /// 32-bit float.
    Float32,
}

/// Write a record as a WAV file, channels in the order of [`ROLES`] (the present ones); the
/// map to read it back is returned. Values beyond a channel's full scale are refused.
pub fn write_wav(path: &Path, ch: &Channels, scales: &WavScales, fmt: WavFormat) -> Result<ChannelMap, IdentifyError> {
    let file = path.display().to_string();
    let mut cols: Vec<(&str, &[f64])> = vec![
        ("coil_v", &ch.coil_v),
        ("base_accel_mps2", &ch.base_accel_mps2),
        ("payload_accel_mps2", &ch.payload_accel_mps2),
    ];
    cols.extend(ch.coil_a.as_deref().map(|a| ("coil_a", a)));
    cols.extend(ch.excitation_v.as_deref().map(|a| ("excitation_v", a)));
    let mut map = ChannelMap::default();
    if ch.coil_a.is_some() {
        map.coil_a = Some(3);
    }
    if ch.excitation_v.is_some() {
        map.excitation_v = Some(if ch.coil_a.is_some() { 4 } else { 3 });
    }
    let rate = ch.rate_hz.round();
    if !(rate >= 1.0 && rate <= u32::MAX as f64 && (rate - ch.rate_hz).abs() < 1e-9 * rate) {
        return Err(wav_err(&file, format!("rate {} Hz: a WAV rate is a whole number of Hz", ch.rate_hz)));
    }
    let spec = hound::WavSpec {
        channels: cols.len() as u16,
        sample_rate: rate as u32,
        bits_per_sample: match fmt {
            WavFormat::Int16 => 16,
            WavFormat::Float32 => 32,
        },
        sample_format: match fmt {
            WavFormat::Int16 => hound::SampleFormat::Int,
            WavFormat::Float32 => hound::SampleFormat::Float,
        },
    };
    let mut scale = Vec::new();
    for (role, _) in &cols {
        scale.push(scales.of(role).ok_or_else(|| wav_err(&file, format!("no full scale for {role}")).in_column(role))?);
    }
    let e = |x: hound::Error| wav_err(&file, format!("cannot write: {x}"));
    let mut w = hound::WavWriter::create(path, spec).map_err(e)?;
    for i in 0..ch.len() {
        for (j, (role, x)) in cols.iter().enumerate() {
            let u = x[i] / scale[j];
            if u.is_nan() || u.abs() > 1.0 {
                return Err(wav_err(&file, format!("{role}[{i}] = {} beyond the full scale +/-{}", x[i], scale[j]))
                    .in_column(role));
            }
            match fmt {
                WavFormat::Int16 => w.write_sample((u * 32768.0).round().clamp(-32768.0, 32767.0) as i16).map_err(e)?,
                WavFormat::Float32 => w.write_sample(u as f32).map_err(e)?,
            }
        }
    }
    w.finalize().map_err(e)?;
    Ok(map)
}

/// One [`TOPIC_IDENTIFY`] message: one row of a record (see [`Channels`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct IdentifySample {
    /// Coil voltage as the DAC latched it, V (applied from the next sample).
    pub coil_v: f64,
    /// Base acceleration as read, m/s^2.
    pub base_accel_mps2: f64,
    /// Payload acceleration as read, m/s^2.
    pub payload_accel_mps2: f64,
    /// Coil current, A (where measured).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub coil_a: Option<f64>,
    /// Excitation added to the law, V (where known).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub excitation_v: Option<f64>,
}

/// The JSON Schema of [`TOPIC_IDENTIFY`] (schema name `havis.IdentifySample`).
pub fn identify_schema() -> String {
    let n = |d: &str| serde_json::json!({ "type": "number", "description": d });
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "havis.IdentifySample",
        "type": "object",
        "properties": {
            "coil_v": n("coil voltage as the DAC latched it (applied from the next sample), V"),
            "base_accel_mps2": n("base acceleration as the ADC read it, m/s^2"),
            "payload_accel_mps2": n("payload acceleration as the ADC read it, m/s^2"),
            "coil_a": n("coil current, A (where measured)"),
            "excitation_v": n("excitation added to the law, V"),
        },
        "required": ["coil_v", "base_accel_mps2", "payload_accel_mps2"],
    })
    .to_string()
}

/// Write a record as an MCAP log with the [`TOPIC_IDENTIFY`] topic (log time = sample time),
/// the scenario as its metadata, through a partial file renamed at the end.
pub fn write_mcap(path: &Path, ch: &Channels, scenario_toml: &str) -> Result<(), IdentifyError> {
    use crate::mcap_log::{sim_time_ns, LogWriter};
    let file = path.display().to_string();
    let e = |x: crate::mcap_log::LogError| IdentifyError::new(format!("{file}: {x}")).in_file(&file);
    let tmp = path.with_extension("partial.mcap");
    let mut w = LogWriter::create(&tmp, scenario_toml, crate::config::Decimation::Full).map_err(e)?;
    let c = w.add_json_channel(TOPIC_IDENTIFY, "havis.IdentifySample", &identify_schema()).map_err(e)?;
    for i in 0..ch.len() {
        let m = IdentifySample {
            coil_v: ch.coil_v[i],
            base_accel_mps2: ch.base_accel_mps2[i],
            payload_accel_mps2: ch.payload_accel_mps2[i],
            coil_a: ch.coil_a.as_ref().map(|a| a[i]),
            excitation_v: ch.excitation_v.as_ref().map(|a| a[i]),
        };
        w.write_json(c, sim_time_ns(i as f64 / ch.rate_hz), &m).map_err(e)?;
    }
    w.finish_run(&crate::output::RunStatus::complete()).map_err(e)?;
    std::fs::rename(&tmp, path).map_err(|x| IdentifyError::new(format!("cannot write {file}: {x}")).in_file(&file))
}

/// Read an MCAP record (see the module doc).
pub fn read_mcap(path: &Path) -> Result<Channels, IdentifyError> {
    let file = path.display().to_string();
    let log = crate::mcap_log::read_log_file(path)
        .map_err(|e| IdentifyError::new(format!("record {file}: cannot read as an MCAP log: {e}")).in_file(&file))?;
    let field_err = |topic: &str, field: &str, m: String| {
        let col = format!("{topic}/{field}");
        IdentifyError::new(format!("record {file}, {col}: {m}")).in_file(&file).in_column(&col)
    };
    // Every value finite: serde_json writes a non-finite number as null, read back as NaN.
    let finite = |topic: &str, field: &str, x: &[f64]| -> Result<(), IdentifyError> {
        match x.iter().position(|v| !v.is_finite()) {
            Some(j) => Err(field_err(topic, field, format!("message {j} is not a finite number"))),
            None => Ok(()),
        }
    };
    let (times, mut cols): (Vec<u64>, BTreeMap<&str, Vec<f64>>) = if log.count(TOPIC_IDENTIFY) > 0 {
        let n = log.count(TOPIC_IDENTIFY);
        let mut cols = BTreeMap::new();
        for role in ROLES {
            let x = log.column(TOPIC_IDENTIFY, role);
            let required = !matches!(role, "coil_a" | "excitation_v");
            if x.is_empty() && !required {
                continue;
            }
            if x.len() != n {
                return Err(field_err(
                    TOPIC_IDENTIFY,
                    role,
                    format!("{} values in {n} messages: every message needs it", x.len()),
                ));
            }
            finite(TOPIC_IDENTIFY, role, x)?;
            cols.insert(role, x.to_vec());
        }
        (log.log_time_ns[TOPIC_IDENTIFY].clone(), cols)
    } else {
        use crate::mcap_log::{TOPIC_CONTROLLER, TOPIC_PLANT};
        if log.count(TOPIC_PLANT) == 0 || log.count(TOPIC_CONTROLLER) == 0 {
            let topics: Vec<String> = log.log_time_ns.iter().map(|(t, v)| format!("{t} ({})", v.len())).collect();
            return Err(IdentifyError::new(format!(
                "record {file}: no {TOPIC_IDENTIFY} topic, nor both {TOPIC_PLANT} and {TOPIC_CONTROLLER} messages \
                 (the log has: {}); a record needs the coil voltage and both accelerations",
                if topics.is_empty() { "no messages".to_string() } else { topics.join(", ") }
            ))
            .in_file(&file));
        }
        let pick = |topic: &str, field: &str| -> Result<&[f64], IdentifyError> {
            let x = log.column(topic, field);
            if x.len() != log.count(topic) {
                return Err(field_err(topic, field, format!("{} values in {} messages", x.len(), log.count(topic))));
            }
            finite(topic, field, x)?;
            Ok(x)
        };
        let (tp, tc) = (&log.log_time_ns[TOPIC_PLANT], &log.log_time_ns[TOPIC_CONTROLLER]);
        let (x0, x1, v) = (pick(TOPIC_PLANT, "x0_ddot")?, pick(TOPIC_PLANT, "x1_ddot")?, pick(TOPIC_CONTROLLER, "v")?);
        // Join on log time: both topics are stamped with the sample they belong to.
        let by_time: BTreeMap<u64, usize> = tc.iter().enumerate().map(|(j, t)| (*t, j)).collect();
        let (mut t, mut cv, mut cb, mut cy) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (i, ti) in tp.iter().enumerate() {
            if let Some(&j) = by_time.get(ti) {
                t.push(*ti);
                cv.push(v[j]);
                cb.push(x0[i]);
                cy.push(x1[i]);
            }
        }
        let mut cols = BTreeMap::new();
        cols.insert("coil_v", cv);
        cols.insert("base_accel_mps2", cb);
        cols.insert("payload_accel_mps2", cy);
        (t, cols)
    };
    let t_s: Vec<f64> = times.iter().map(|t| *t as f64 * 1e-9).collect();
    let rate_hz = uniform_rate(&t_s, &file, "log time")
        .map_err(|e| IdentifyError { message: format!("{} (a lost sample, or a decimated log)", e.message), ..e })?;
    // A log of a scenario says its loop rate: a log at another rate was decimated, and the
    // held command no longer spans one sample.
    if let Some(Ok(s)) = log.scenario_toml().map(|t| crate::config::Scenario::from_toml(t, None)) {
        if let Ok(setup) = crate::setup::Setup::new(&s) {
            if (setup.fs_hz - rate_hz).abs() > 1e-6 * rate_hz {
                return Err(IdentifyError::new(format!(
                    "record {file}: log time steps at {rate_hz} Hz but the logged scenario runs at {} Hz: a decimated log \
                     cannot be identified (the command is held for one loop sample, not one logged one)",
                    setup.fs_hz
                ))
                .in_file(&file));
            }
        }
    }
    let mut take = |r: &str| cols.remove(r);
    Ok(Channels {
        rate_hz,
        coil_v: take("coil_v").unwrap_or_default(),
        base_accel_mps2: take("base_accel_mps2").unwrap_or_default(),
        payload_accel_mps2: take("payload_accel_mps2").unwrap_or_default(),
        coil_a: take("coil_a"),
        excitation_v: take("excitation_v"),
    })
}

/// A record's form, by its extension (`.wav`, `.mcap`) or else CSV.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RecordKind {
    /// CSV with named columns.
    Csv,
    /// WAV with a channel map.
    Wav,
    /// MCAP log.
    Mcap,
}

impl RecordKind {
    /// The kind of `path`.
    pub fn of(path: &Path) -> Self {
        match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("wav") => Self::Wav,
            Some("mcap") => Self::Mcap,
            _ => Self::Csv,
        }
    }
}

/// The form-specific options of a record file, as text (`--columns`, `--channels`,
/// `--wav-full-scale`); each applies to its form only.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RecordSpec {
    /// CSV: `role=name,...`.
    pub columns: Option<String>,
    /// WAV: `role=index,...`.
    pub channels: Option<String>,
    /// WAV: `X` or `role=X,...`.
    pub wav_full_scale: Option<String>,
}

/// Read a record of any form ([`RecordKind::of`] its path): the one reader of the CLI's
/// `--record` and Python's `havis.read_identify_record`. An option of another form than the
/// file's is refused (it would be ignored).
pub fn read_record(path: &Path, spec: &RecordSpec) -> Result<Channels, IdentifyError> {
    let kind = RecordKind::of(path);
    let file = path.display().to_string();
    let off = |name: &str, form: &str| {
        IdentifyError::new(format!("{name} applies to a {form} record only; {file} is not one (it would be ignored)"))
            .in_file(&file)
    };
    if spec.columns.is_some() && kind != RecordKind::Csv {
        return Err(off("columns", "CSV"));
    }
    if kind != RecordKind::Wav {
        if spec.channels.is_some() {
            return Err(off("channels", "WAV"));
        }
        if spec.wav_full_scale.is_some() {
            return Err(off("wav_full_scale", "WAV"));
        }
    }
    match kind {
        RecordKind::Csv => {
            let cols = super::Columns::default().with_renames(spec.columns.as_deref().unwrap_or(""))?;
            super::record::read_csv(path, &cols)
        }
        RecordKind::Mcap => read_mcap(path),
        RecordKind::Wav => {
            let map = ChannelMap::parse(spec.channels.as_deref().unwrap_or(""))?;
            let scales = match &spec.wav_full_scale {
                Some(x) => WavScales::parse(x)?,
                None => WavScales::default(),
            };
            read_wav(path, &map, &scales)
        }
    }
}
