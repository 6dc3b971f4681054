//! The error of havis-sim's functions: what was refused or failed, and where.
//!
//! # Design
//! One enum for the crate, one variant per class of failure, each carrying what locates it:
//! a scenario's file, line and key path ([`ConfigError`]), a record file and line
//! ([`RecordError`]), a result path ([`OutputError`]), or the key path of a value refused at
//! run time ([`Error::Param`], [`Error::Invalid`]). A variant that wraps a typed cause (a
//! core analysis, an estimator, the MCAP writer) shows only its own context in `Display` and
//! hands the cause out as `source()`: a chain printer (the CLI's `{:#}`, the bindings'
//! [`chain`]) shows each part once, `context: cause: cause`.

use std::path::PathBuf;

use havis_core::analysis::AnalysisError;
use havis_core::params::ParamError;

use crate::config::ConfigError;
use crate::estimate::third_octave::ThirdOctaveError;
use crate::estimate::welch::WelchError;
use crate::lockin::LockInError;
use crate::mcap_log::LogError;
use crate::output::OutputError;
use crate::record::RecordError;

/// Why a havis-sim function refused its input or failed.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The scenario was refused (file, line, key path, allowed range).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A record file was refused (file, line).
    #[error(transparent)]
    Record(#[from] RecordError),
    /// A result file or the output directory failed (path, action, I/O cause).
    #[error(transparent)]
    Output(#[from] OutputError),
    /// A core parameter was refused; `section` is its scenario table, so that the message
    /// reads as the key path: `plant.` + `mass_kg = -1: must be finite and > 0`.
    #[error("{section}{error}")]
    Param {
        /// The key prefix (`"plant."`, `"controller.hybrid_paper."`).
        section: &'static str,
        /// The core's error: field, value, allowed range.
        error: ParamError,
    },
    /// A value given at run time (an argument, a spec, a derived setting) is out of range.
    #[error("{message}")]
    Invalid {
        /// Its key path or argument name (`freq_hz`, `excitation.kind`, `gains`).
        key: String,
        /// What is wrong and what is allowed, naming the key.
        message: String,
    },
    /// A closed-form or digital-loop analysis gave no result.
    #[error("{context}")]
    Analysis {
        /// Which analysis, of what (`the linear loop on the nominal plant`).
        context: String,
        /// The core's reason.
        #[source]
        source: AnalysisError,
    },
    /// A Welch estimator could not be set up.
    #[error("{context}")]
    Welch {
        /// Which estimate (`evaluate.resolution_hz`).
        context: String,
        /// The estimator's reason.
        #[source]
        source: WelchError,
    },
    /// 1/3-octave bands could not be formed.
    #[error("1/3 octaves")]
    ThirdOctave(#[source] ThirdOctaveError),
    /// A lock-in window does not fit the frequency.
    #[error("lock-in window at {freq_hz} Hz")]
    LockIn {
        /// The frequency measured.
        freq_hz: f64,
        /// Why.
        #[source]
        source: LockInError,
    },
    /// Writing an MCAP log failed: shown as the file (or `writing the log` where it is not
    /// known here), the writer's reason after it, which names the log itself (`MCAP log
    /// I/O: ...`).
    #[error("{}", path.as_ref().map(|p| p.display().to_string()).unwrap_or_else(|| "writing the log".into()))]
    Log {
        /// The log file, where known.
        path: Option<PathBuf>,
        /// The writer's reason.
        #[source]
        source: LogError,
    },
    /// An error of a step, with what the step was for (`controller.gains: ...`).
    #[error("{context}")]
    In {
        /// What the step was for (a key path, a mode and plant).
        context: String,
        /// Why it failed.
        #[source]
        source: Box<Error>,
    },
    /// A result could not be encoded (JSON, TOML).
    #[error("cannot encode {what}")]
    Encode {
        /// What was being encoded.
        what: &'static str,
        /// The encoder's reason.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// Results passed between processes were refused (another scenario, a damaged message).
    #[error("{0}")]
    Transport(String),
    /// The worker threads could not be started or stopped early.
    #[error("{0}")]
    Threads(String),
}

impl Error {
    /// A closure turning a core [`ParamError`] into [`Error::Param`] under `section`.
    pub fn param(section: &'static str) -> impl Fn(ParamError) -> Self {
        move |error| Self::Param { section, error }
    }

    /// [`Error::Invalid`] at `key`.
    pub fn invalid(key: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Invalid { key: key.into(), message: message.into() }
    }

    /// A closure turning an [`AnalysisError`] into [`Error::Analysis`] with `context`.
    pub fn analysis(context: impl Into<String>) -> impl FnOnce(AnalysisError) -> Self {
        let context = context.into();
        move |source| Self::Analysis { context, source }
    }

    /// A closure turning a [`LogError`] into [`Error::Log`] at `path`.
    pub fn log(path: Option<PathBuf>) -> impl FnOnce(LogError) -> Self {
        move |source| Self::Log { path, source }
    }

    /// This error as the cause of a step described by `context`.
    pub fn context(self, context: impl Into<String>) -> Self {
        Self::In { context: context.into(), source: Box::new(self) }
    }

    /// The key path this error is about, where it has one.
    pub fn key(&self) -> Option<String> {
        match self {
            Self::Config(e) => e.key.clone(),
            Self::Param { section, error } => Some(format!("{section}{}", error.field)),
            Self::Invalid { key, .. } => Some(key.clone()),
            _ => None,
        }
    }
}

/// `e` and its causes, `context: cause: cause`, each part once (what the CLI prints). A
/// cause whose text the message already ends with is not repeated: an error that shows its
/// cause in its own text and also hands it out as `source()` (an I/O error wrapped with its
/// path, [`OutputError`]) would otherwise print it twice.
pub fn chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut out = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !text.is_empty() && !out.ends_with(&text) {
            out.push_str(": ");
            out.push_str(&text);
        }
        cause = c.source();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_log_error_names_the_log_once() {
        let io = || LogError::Io(std::io::Error::new(std::io::ErrorKind::StorageFull, "No space left on device"));
        let e = Error::Log { path: Some(PathBuf::from("out/evaluate.mcap")), source: io() };
        assert_eq!(chain(&e), "out/evaluate.mcap: MCAP log I/O: No space left on device");
        let e = Error::Log { path: None, source: io() };
        assert_eq!(chain(&e), "writing the log: MCAP log I/O: No space left on device");
    }

    #[test]
    fn chain_shows_context_then_cause_once() {
        let e = Error::analysis("the linear loop on the nominal plant")(AnalysisError::NonFinite { what: "A" });
        let text = chain(&e);
        assert!(text.starts_with("the linear loop on the nominal plant: "), "{text}");
        assert_eq!(text.matches("the linear loop").count(), 1, "{text}");
        assert_eq!(text, format!("the linear loop on the nominal plant: {}", AnalysisError::NonFinite { what: "A" }));
        let p = Error::param("plant.")(ParamError { field: "mass_kg", value: -1.0, allowed: "finite and > 0" });
        assert_eq!(chain(&p), "plant.mass_kg = -1: must be finite and > 0");
        assert_eq!(p.key().as_deref(), Some("plant.mass_kg"));
        // A wrapper that shows its cause and hands it out too: the cause once.
        let io = std::io::Error::new(std::io::ErrorKind::InvalidInput, "is a FIFO (named pipe), not a regular file");
        let o = Error::Output(OutputError { path: "f.csv".into(), action: "write", source: io });
        let text = chain(&o);
        assert_eq!(text.matches("not a regular file").count(), 1, "{text}");
        assert_eq!(text, "cannot write f.csv: is a FIFO (named pipe), not a regular file");
    }
}
