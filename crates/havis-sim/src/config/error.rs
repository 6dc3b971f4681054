//! The one error type of scenario reading.
//!
//! # Design
//! A flat record (file, line, column, key path, message) rather than an enum: every error
//! class (syntax, unknown key, wrong type, out of range) is shown the same way,
//! `file:line:column: key: message`, and tests match on the fields.

use core::fmt;

use havis_core::params::ParamError;

use super::locate::{key_path_at, line_col, span_of_key};

/// Why a scenario was refused, and where.
#[derive(Clone, Debug, PartialEq)]
pub struct ConfigError {
    /// Source file name, if any (`<default>` for the embedded scenario).
    pub file: Option<String>,
    /// 1-based line of the offending key or value, where known.
    pub line: Option<usize>,
    /// 1-based column, where known.
    pub column: Option<usize>,
    /// Full key path, e.g. `plant.mass_kg` or `sweep.modes[2]`.
    pub key: Option<String>,
    /// What is wrong and what is allowed.
    pub message: String,
}

impl ConfigError {
    /// A range/consistency error at `key` (not yet located in a file).
    pub fn at(key: impl Into<String>, message: impl Into<String>) -> Self {
        Self { file: None, line: None, column: None, key: Some(key.into()), message: message.into() }
    }

    /// A `havis-core` parameter error, its field prefixed with the TOML section
    /// (`prefix` = `"plant."` turns `mass_kg` into `plant.mass_kg`).
    pub fn param(prefix: &str, e: ParamError) -> Self {
        Self::at(format!("{prefix}{}", e.field), format!("= {}: must be {}", super::validate::num(e.value), e.allowed))
    }

    /// Translate a `toml`/`serde` error: its span gives the line and the key path.
    pub fn from_toml(e: &toml::de::Error, text: &str, file: Option<&str>) -> Self {
        let (line, column) = match e.span() {
            Some(s) => {
                let (l, c) = line_col(text, s.start);
                (Some(l), Some(c))
            }
            None => (None, None),
        };
        let mut key = e.span().and_then(|s| key_path_at(text, s.start));
        let mut message = e.message().trim().to_owned();
        // A repeated key: its span is the key itself; say which.
        if message.starts_with("duplicate key") {
            let name = e.span().and_then(|s| text.get(s)).map(|k| k.trim().trim_matches('"').to_owned());
            if let Some(name) = name.filter(|n| !n.is_empty() && !message.contains(n.as_str())) {
                message = format!("duplicate key `{name}`: each key may appear once in its table");
                key = key.or(Some(name));
            }
        }
        Self { file: file.map(str::to_owned), line, column, key, message }
    }

    /// Fill in the file and, when the key is present in `text`, its line and column.
    pub fn located(mut self, text: &str, file: Option<&str>) -> Self {
        self.file = file.map(str::to_owned);
        if let Some(span) = self.key.as_deref().and_then(|k| span_of_key(text, k)) {
            let (l, c) = line_col(text, span.start);
            self.line = Some(l);
            self.column = Some(c);
        }
        self
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(file) = &self.file {
            write!(f, "{file}")?;
            if let Some(l) = self.line {
                write!(f, ":{l}")?;
                if let Some(c) = self.column {
                    write!(f, ":{c}")?;
                }
            }
            write!(f, ": ")?;
        }
        match &self.key {
            Some(k) if self.line.is_none() && self.file.is_some() => {
                write!(f, "{k} (not in the file; its default): {}", self.message)
            }
            Some(k) => write!(f, "{k}: {}", self.message),
            None => write!(f, "{}", self.message),
        }
    }
}

impl std::error::Error for ConfigError {}
