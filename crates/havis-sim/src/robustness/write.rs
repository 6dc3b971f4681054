//! The report as files: `robustness.json` and `robustness.csv`.
//!
//! # Design
//! The JSON is the report's serde form (NaN, which only a nominal loop that could not be
//! simulated gives, is `null`); the CSV has one row per frequency and a column per band. A
//! file that cannot be written is an [`OutputError`] naming the path.

use std::path::Path;

use super::report::{OracleRatio, RobustnessReport};
use crate::output::OutputError;
use crate::Error;

fn io_err<'a>(path: &'a Path, action: &'static str) -> impl FnOnce(std::io::Error) -> OutputError + 'a {
    move |source| OutputError { path: path.to_path_buf(), action, source }
}

impl RobustnessReport {
    /// Pretty JSON (NaN, which only a nominal loop that could not be simulated gives, is `null`).
    pub fn to_json(&self) -> Result<String, Error> {
        serde_json::to_string_pretty(self)
            .map_err(|e| Error::Encode { what: "the robustness report", source: e.into() })
    }

    /// The CSV: one row per frequency; per mode `p5_<mode>`, `p50_<mode>`, `p95_<mode>`,
    /// `nominal_<mode>` (empty cells where a mode had no counted plant); then, when the
    /// oracle ran, `nominal_oracle` and per mode the bands of the ratio to the oracle,
    /// `oracle_ratio_p5_<mode>`, `oracle_ratio_p50_<mode>`, `oracle_ratio_p95_<mode>`.
    pub fn to_csv(&self) -> String {
        let mut s = String::from("freq_hz");
        for m in &self.modes {
            for c in ["p5", "p50", "p95", "nominal"] {
                s.push_str(&format!(",{c}_{}", m.mode));
            }
        }
        if self.oracle.is_some() {
            s.push_str(",nominal_oracle");
        }
        let ratios: Vec<(&str, &OracleRatio)> =
            self.modes.iter().filter_map(|m| m.oracle_ratio.as_ref().map(|o| (m.mode.as_str(), o))).collect();
        for (name, _) in &ratios {
            for c in ["p5", "p50", "p95"] {
                s.push_str(&format!(",oracle_ratio_{c}_{name}"));
            }
        }
        s.push('\n');
        let cell = |v: Option<&Vec<f64>>, i: usize| v.and_then(|v| v.get(i)).map_or(String::new(), |x| x.to_string());
        for (i, f) in self.freq_hz.iter().enumerate() {
            s.push_str(&f.to_string());
            for m in &self.modes {
                for v in [m.p5.as_ref(), m.p50.as_ref(), m.p95.as_ref(), Some(&m.nominal_transmissibility)] {
                    s.push(',');
                    s.push_str(&cell(v, i));
                }
            }
            if let Some(o) = &self.oracle {
                s.push(',');
                s.push_str(&cell(Some(&o.nominal_transmissibility), i));
            }
            for (_, o) in &ratios {
                for v in [o.p5.as_ref(), o.p50.as_ref(), o.p95.as_ref()] {
                    s.push(',');
                    s.push_str(&cell(v, i));
                }
            }
            s.push('\n');
        }
        s
    }

    /// Write `robustness.json` (or any path).
    pub fn write_json(&self, path: &Path) -> Result<(), OutputError> {
        let text = self.to_json().map_err(|e| OutputError {
            path: path.to_path_buf(),
            action: "encode JSON for",
            source: std::io::Error::other(e),
        })?;
        std::fs::write(path, text + "\n").map_err(io_err(path, "write"))
    }

    /// Write `robustness.csv` (or any path).
    pub fn write_csv(&self, path: &Path) -> Result<(), OutputError> {
        std::fs::write(path, self.to_csv()).map_err(io_err(path, "write"))
    }
}
