//! Identification records: the channels, their CSV form, and the checks every record passes
//! before any estimate.
//!
//! # Design
//! A record is five channels at one rate ([`Channels`]): coil voltage, base and payload
//! accelerations (required), the coil current and the excitation (optional; the excitation is
//! the instrument of a closed-loop estimate, see [`super::frf`]). A CSV record has a header
//! row of names; the defaults are [`Columns::ROLES`] and each role can be renamed
//! (`coil_v=V1`). Every value is checked before any work: a missing column names the file, the
//! role and the columns the file has; a cell that is not a finite number names the file, the
//! line and the column; the time column must be strictly increasing and uniform (within
//! [`crate::record::TIME_STEP_TOL`], the rule of the base-motion records). [`Channels::check`]
//! then refuses a channel at its converter's full scale (clipped: the model is linear only
//! inside the rails), and records too short for the band (see [`super::frf`]).

use std::path::Path;

use crate::record::TIME_STEP_TOL;

use super::IdentifyError;

/// The channels of a record, SI units, one sample each per period.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Channels {
    /// Sampling rate, Hz.
    pub rate_hz: f64,
    /// Coil voltage, V (see [`super::model::VoltageTiming`]).
    pub coil_v: Vec<f64>,
    /// Base (floor) acceleration, m/s^2.
    pub base_accel_mps2: Vec<f64>,
    /// Payload acceleration, m/s^2.
    pub payload_accel_mps2: Vec<f64>,
    /// Coil current, A (optional).
    pub coil_a: Option<Vec<f64>>,
    /// The excitation added to the law, V (optional; the closed-loop instrument).
    pub excitation_v: Option<Vec<f64>>,
}

/// Column names of the roles in a CSV record.
#[derive(Clone, Debug, PartialEq)]
pub struct Columns {
    /// Time, s.
    pub t_s: String,
    /// Coil voltage, V.
    pub coil_v: String,
    /// Base acceleration, m/s^2.
    pub base_accel_mps2: String,
    /// Payload acceleration, m/s^2.
    pub payload_accel_mps2: String,
    /// Coil current, A (used when present).
    pub coil_a: String,
    /// Excitation, V (used when present).
    pub excitation_v: String,
}

impl Columns {
    /// The role names, which are also the default column names.
    pub const ROLES: [&'static str; 6] =
        ["t_s", "coil_v", "base_accel_mps2", "payload_accel_mps2", "coil_a", "excitation_v"];

    /// The default names (the roles' own).
    pub fn default_names() -> Self {
        let r = Self::ROLES;
        Self {
            t_s: r[0].into(),
            coil_v: r[1].into(),
            base_accel_mps2: r[2].into(),
            payload_accel_mps2: r[3].into(),
            coil_a: r[4].into(),
            excitation_v: r[5].into(),
        }
    }

    /// Rename roles from `role=name` pairs separated by commas (`coil_v=V1,t_s=time`).
    pub fn with_renames(mut self, spec: &str) -> Result<Self, IdentifyError> {
        for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let (role, name) = item.split_once('=').ok_or_else(|| {
                IdentifyError::new(format!("--columns `{item}`: expected role=name, roles {}", Self::ROLES.join(", ")))
            })?;
            let name = name.trim().to_string();
            match role.trim() {
                "t_s" => self.t_s = name,
                "coil_v" => self.coil_v = name,
                "base_accel_mps2" => self.base_accel_mps2 = name,
                "payload_accel_mps2" => self.payload_accel_mps2 = name,
                "coil_a" => self.coil_a = name,
                "excitation_v" => self.excitation_v = name,
                other => {
                    return Err(IdentifyError::new(format!(
                        "--columns: unknown role `{other}`; the roles are {}",
                        Self::ROLES.join(", ")
                    )))
                }
            }
        }
        Ok(self)
    }
}

impl Default for Columns {
    fn default() -> Self {
        Self::default_names()
    }
}

/// Read a CSV record (see the module doc). Errors name the file, the line and the column.
/// The file is streamed: only a regular file is opened (a FIFO would block), and a line longer
/// than [`crate::input::MAX_LINE_BYTES`] is refused at its number, so memory is the samples'.
pub fn read_csv(path: &Path, cols: &Columns) -> Result<Channels, IdentifyError> {
    use crate::input::{CappedLines, LineError, MAX_LINE_BYTES};
    let file = path.display().to_string();
    let f = crate::input::open_regular(path)
        .map_err(|e| IdentifyError::new(format!("record {file}: cannot read: {e}")).in_file(&file))?;
    let lines = CappedLines::new(std::io::BufReader::new(f), MAX_LINE_BYTES).map(|l| {
        l.map(|(i, l)| (i, if i == 1 { l.strip_prefix('\u{feff}').map(str::to_owned).unwrap_or(l) } else { l }))
            .map_err(|e| {
                let msg = match &e {
                    LineError::Io { source, .. } => format!("record {file}, line {}: cannot read: {source}", e.line()),
                    _ => format!("record {file}, line {}: {e}", e.line()),
                };
                IdentifyError::new(msg).in_file(&file)
            })
    });
    parse_lines(lines, &file, cols)
}

/// [`read_csv`] on text already read (`file` names it in errors).
pub fn parse_csv(text: &str, file: &str, cols: &Columns) -> Result<Channels, IdentifyError> {
    parse_lines(text.lines().enumerate().map(|(i, l)| Ok((i + 1, l.to_owned()))), file, cols)
}

/// The CSV rules on `(1-based line, text)` lines.
fn parse_lines(
    lines: impl Iterator<Item = Result<(usize, String), IdentifyError>>,
    file: &str,
    cols: &Columns,
) -> Result<Channels, IdentifyError> {
    let mut lines =
        lines.filter(|l| l.as_ref().map_or(true, |(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#')));
    let (_, header) =
        lines.next().ok_or_else(|| IdentifyError::new(format!("record {file}: empty")).in_file(file))??;
    let names: Vec<&str> = header.split(',').map(|s| s.trim().trim_matches('"')).collect();
    let find = |role: &str, name: &str, required: bool| -> Result<Option<usize>, IdentifyError> {
        match names.iter().position(|n| *n == name) {
            Some(i) => Ok(Some(i)),
            None if !required => Ok(None),
            None => Err(IdentifyError::new(format!(
                "record {file}: no column `{name}` for {role} (the file has: {}); name it with --columns {role}=NAME",
                crate::input::excerpt(&names.join(", "), 20 * crate::input::EXCERPT_CHARS)
            ))
            .in_file(file)
            .in_column(name)),
        }
    };
    let idx = [
        find("t_s", &cols.t_s, true)?,
        find("coil_v", &cols.coil_v, true)?,
        find("base_accel_mps2", &cols.base_accel_mps2, true)?,
        find("payload_accel_mps2", &cols.payload_accel_mps2, true)?,
        find("coil_a", &cols.coil_a, false)?,
        find("excitation_v", &cols.excitation_v, false)?,
    ];
    let mut data: [Vec<f64>; 6] = Default::default();
    for l in lines {
        let (lineno, line) = l?;
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        for (slot, (col, out)) in idx.iter().zip(data.iter_mut()).enumerate() {
            let Some(c) = *col else { continue };
            let name = names[c];
            let cell = cells.get(c).ok_or_else(|| {
                IdentifyError::new(format!("record {file}, line {lineno}: no value for column `{name}`"))
                    .in_file(file)
                    .in_column(name)
            })?;
            let v: f64 = cell.parse().map_err(|_| {
                IdentifyError::new(format!(
                    "record {file}, line {lineno}, column `{name}`: `{}` is not a number",
                    crate::input::excerpt(cell, crate::input::EXCERPT_CHARS)
                ))
                .in_file(file)
                .in_column(name)
            })?;
            if !v.is_finite() {
                return Err(IdentifyError::new(format!(
                    "record {file}, line {lineno}, column `{name}`: {v} (NaN or infinite): the record must be finite"
                ))
                .in_file(file)
                .in_column(name));
            }
            let _ = slot;
            out.push(v);
        }
    }
    let [t, v, b, y, i, e] = data;
    let rate_hz = uniform_rate(&t, file, &cols.t_s)?;
    Ok(Channels {
        rate_hz,
        coil_v: v,
        base_accel_mps2: b,
        payload_accel_mps2: y,
        coil_a: idx[4].map(|_| i),
        excitation_v: idx[5].map(|_| e),
    })
}

/// The rate of a strictly increasing, uniform time column.
pub(super) fn uniform_rate(t: &[f64], file: &str, name: &str) -> Result<f64, IdentifyError> {
    let bad =
        |m: String| IdentifyError::new(format!("record {file}, column `{name}`: {m}")).in_file(file).in_column(name);
    if t.len() < 2 {
        return Err(bad(format!("{} rows: a record needs many samples", t.len())));
    }
    let mean = (t[t.len() - 1] - t[0]) / (t.len() - 1) as f64;
    if mean.is_nan() || mean <= 0.0 {
        return Err(bad("time must increase".into()));
    }
    for (j, w) in t.windows(2).enumerate() {
        let step = w[1] - w[0];
        if step.is_nan() || step <= 0.0 || ((step - mean) / mean).abs() > TIME_STEP_TOL {
            return Err(bad(format!(
                "rows {} and {}: step {step} s against the mean {mean} s: time must increase uniformly (within {TIME_STEP_TOL})",
                j + 2,
                j + 3
            )));
        }
    }
    let rate = 1.0 / mean;
    let rounded = rate.round();
    Ok(if ((rate - rounded) / rate).abs() < 1e-9 { rounded } else { rate })
}

/// Converter full scales of the channels, for the clipping check.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FullScale {
    /// Accelerometer ADC full scale (both channels), m/s^2.
    pub accel_mps2: f64,
    /// Coil voltage full scale (the amplifier's rails), V.
    pub coil_v: f64,
}

impl FullScale {
    /// docs/plant.md: +/- 20 m/s^2 ADC, +/- 20 V amplifier (DAC 10 V times gain 2).
    pub const REFERENCE: Self = Self { accel_mps2: 20.0, coil_v: 20.0 };
    /// A sample within this fraction of full scale counts as at full scale: the top code of
    /// a 16-bit converter is `1 - 2^-15` of it, so 1e-3 catches every rail code of a
    /// converter of 10 bits or more, and no sample a linear record leaves inside the rails.
    pub const AT_RAIL: f64 = 1e-3;
}

impl Default for FullScale {
    fn default() -> Self {
        Self::REFERENCE
    }
}

impl Channels {
    /// Samples.
    pub fn len(&self) -> usize {
        self.coil_v.len()
    }

    /// Whether the record is empty.
    pub fn is_empty(&self) -> bool {
        self.coil_v.is_empty()
    }

    /// Duration, s.
    pub fn duration_s(&self) -> f64 {
        self.len() as f64 / self.rate_hz
    }

    /// The record without its first `skip_s` seconds (rounded to a sample): the settling of
    /// a run recorded from its start (`havis live --identify`). `file` names it in errors.
    pub fn skip(mut self, skip_s: f64, file: &str) -> Result<Self, IdentifyError> {
        let n = (skip_s * self.rate_hz).round();
        if !(skip_s >= 0.0 && n < self.len() as f64) {
            return Err(IdentifyError::new(format!(
                "record {file}: --skip {skip_s} s must be in [0, {:.3}) s, the record's duration",
                self.duration_s()
            ))
            .in_file(file));
        }
        let n = n as usize;
        for x in [
            Some(&mut self.coil_v),
            Some(&mut self.base_accel_mps2),
            Some(&mut self.payload_accel_mps2),
            self.coil_a.as_mut(),
            self.excitation_v.as_mut(),
        ]
        .into_iter()
        .flatten()
        {
            x.drain(..n.min(x.len()));
        }
        Ok(self)
    }

    /// Check lengths, finiteness and clipping; `file` names the record in errors.
    pub fn check(&self, file: &str, fs: &FullScale) -> Result<(), IdentifyError> {
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0) {
            return Err(IdentifyError::new(format!("record {file}: rate {} Hz must be finite and > 0", self.rate_hz))
                .in_file(file));
        }
        let n = self.len();
        let mut chans: Vec<(&str, &[f64], f64)> = vec![
            ("coil_v", &self.coil_v, fs.coil_v),
            ("base_accel_mps2", &self.base_accel_mps2, fs.accel_mps2),
            ("payload_accel_mps2", &self.payload_accel_mps2, fs.accel_mps2),
        ];
        if let Some(i) = &self.coil_a {
            chans.push(("coil_a", i, f64::INFINITY));
        }
        if let Some(e) = &self.excitation_v {
            chans.push(("excitation_v", e, fs.coil_v));
        }
        for (name, x, full) in chans {
            let err = |m: String| {
                IdentifyError::new(format!("record {file}, column {name}: {m}")).in_file(file).in_column(name)
            };
            if x.len() != n {
                return Err(err(format!("{} samples, coil_v has {n}", x.len())));
            }
            if let Some(j) = x.iter().position(|v| !v.is_finite()) {
                return Err(err(format!("sample {j} is {} (NaN or infinite): the record must be finite", x[j])));
            }
            let rail = full * (1.0 - FullScale::AT_RAIL);
            let clipped = x.iter().filter(|v| v.abs() >= rail).count();
            if clipped > 0 {
                return Err(err(format!(
                    "{clipped} samples at the converter's full scale (|x| >= {rail:.6} of +/-{full}): the channel is clipped, \
                     the record is not linear; lower the excitation or raise the range"
                )));
            }
            if x.iter().all(|v| *v == x[0]) {
                return Err(err("constant: the channel carries no signal".into()));
            }
        }
        Ok(())
    }
}
