//! Scenarios: what a sweep or a simulation runs, read from TOML.
//!
//! # Design
//! - One plain `serde` struct per TOML table, every one `deny_unknown_fields`, every one
//!   `default`ed from the reference experiment, so a user file names only what it changes.
//!   The embedded [`DEFAULT_TOML`] spells out every key and is tested to equal
//!   [`Scenario::default`], so the two cannot drift apart.
//! - Reading is split in two steps, both before any work starts: `serde` (syntax, unknown
//!   keys, types) and [`Scenario::validate`] (ranges, consistency). Both report a
//!   [`ConfigError`] with the full key path (`plant.mass_kg`), the allowed range, and the file
//!   and line where the TOML gives a span (`locate.rs`).
//! - Physical parameters reuse `havis-core`'s types and their `validate()`; this module only
//!   adds the section prefix.

mod base_motion;
mod design;
mod error;
mod locate;
mod own_keys;
mod plant;
mod types;
mod uncertainty;
mod validate;
pub use validate::{num, num4, plant_keys};

pub use base_motion::{vc_level_mps, Evaluate, Excitation, SensorPreset, Tone, VC_CLASSES};
pub use design::{read_model_file, Design, DesignModel};
pub use error::ConfigError;
pub use locate::{key_path_at, span_of_key};
pub use plant::Plant;
pub use types::*;
pub use uncertainty::{nominal_param, set_param, Dist, Uncertainty, Unit, UNCERTAIN_PARAMS};

/// The reference scenario as TOML text, every key with its default and its reason.
pub const DEFAULT_TOML: &str = include_str!("../default.toml");

impl Scenario {
    /// Parse and validate a scenario from TOML text. `file` names the source in errors.
    ///
    /// Keys left out keep the reference scenario's values; a value out of range is refused
    /// with its file, line and key:
    /// ```
    /// use havis_sim::config::Scenario;
    ///
    /// let s = Scenario::from_toml("[sweep]\nstart_hz = 2.0\n", Some("my.toml"))?;
    /// assert_eq!(s.sweep.start_hz, 2.0);
    /// assert_eq!(s.sweep.stop_hz, Scenario::reference().sweep.stop_hz);
    ///
    /// let e = Scenario::from_toml("[sweep]\nstart_hz = -1.0\n", Some("my.toml")).unwrap_err();
    /// assert_eq!((e.file.as_deref(), e.line), (Some("my.toml"), Some(2)));
    /// assert!(e.to_string().contains("sweep.start_hz"), "{e}");
    /// # Ok::<(), havis_sim::config::ConfigError>(())
    /// ```
    pub fn from_toml(text: &str, file: Option<&str>) -> Result<Self, ConfigError> {
        if let Some(e) = renamed_section(text) {
            return Err(e.located(text, file));
        }
        let scenario: Scenario = toml::from_str(text).map_err(|e| ConfigError::from_toml(&e, text, file))?;
        scenario.validate().map_err(|e| e.located(text, file))?;
        Ok(scenario)
    }

    /// Read, parse and validate a scenario file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, ConfigError> {
        let name = path.display().to_string();
        let text = crate::input::read_text_capped(path, crate::input::MAX_SCENARIO_BYTES).map_err(|e| ConfigError {
            file: Some(name.clone()),
            line: None,
            column: None,
            key: None,
            message: format!("cannot read: {e}"),
        })?;
        Self::from_toml(&text, Some(&name))
    }

    /// The embedded reference scenario (parsed from [`DEFAULT_TOML`]).
    pub fn reference() -> Self {
        // The embedded text is tested to parse and validate (`default_toml_is_the_default`).
        Self::from_toml(DEFAULT_TOML, Some("<default>")).unwrap_or_default()
    }
}

/// Sections that are now named after the mode they configure: `(old, new)`. A file with an
/// old name is refused with the new one (rather than serde's "unknown field" list).
pub const RENAMED_SECTIONS: [(&str, &str); 2] =
    [("controller.network", "controller.hybrid_paper"), ("controller.residual", "controller.hybrid")];

/// Keys that moved into a table of their own, named as the core's field: `(old, new)`. The
/// estimator's are `[controller.hybrid.estimator]`, the core's `EstimatorConfig`.
pub const MOVED_KEYS: [(&str, &str); 6] = [
    ("controller.hybrid.estimator_band_low_hz", "controller.hybrid.estimator.band_low_hz"),
    ("controller.hybrid.estimator_band_high_hz", "controller.hybrid.estimator.band_high_hz"),
    ("controller.hybrid.estimator_memory_s", "controller.hybrid.estimator.memory_s"),
    ("controller.hybrid.estimator_window_s", "controller.hybrid.estimator.window_s"),
    ("controller.hybrid.estimator_regularisation", "controller.hybrid.estimator.regularisation"),
    ("controller.hybrid.estimator_max_deviation", "controller.hybrid.estimator.max_deviation"),
];

/// The first old section name ([`RENAMED_SECTIONS`]) or moved key ([`MOVED_KEYS`]) `text`
/// uses, as an error at that key naming the new one.
fn renamed_section(text: &str) -> Option<ConfigError> {
    let section = RENAMED_SECTIONS.iter().find(|(old, _)| span_of_key(text, old).is_some()).map(|(old, new)| {
        ConfigError::at(*old, format!("[{old}] is now [{new}] (sections are named after their mode): rename it"))
    });
    section.or_else(|| {
        MOVED_KEYS.iter().find(|(old, _)| span_of_key(text, old).is_some()).map(|(old, new)| {
            let (table, key) = new.rsplit_once('.').unwrap_or(("", new));
            ConfigError::at(
                *old,
                format!("is now {new} (`{key}` in [{table}], the estimator's own table): move it there"),
            )
        })
    })
}

#[cfg(test)]
mod tests;
