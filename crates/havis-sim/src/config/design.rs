//! `[design]`: the model every model-based law is designed on.
//!
//! # Design
//! Every model-based part of havis (the feedforward's base gains, the default hybrid's
//! compensated law and its estimator's model, the secondary paths of fxlms and of the
//! filtered-x learner, the tuning of the linear law) is computed from one plant model. Three
//! models matter, and `[design] model` picks one:
//! - `"nominal"` (the default): the `[plant]` section, as every earlier version did;
//! - `"truth"`: the plant that is simulated (the drifted plant on the drifted curves, each
//!   drawn plant of `havis robustness`): with `hybrid-fixed`, the **oracle**, the best a
//!   correct model gives;
//! - any other string: the path of a TOML file whose `[plant]` section is the model (an
//!   identified model, `havis identify`'s `identify.toml`; other tables of that file are
//!   ignored), read and validated when the scenario is resolved; the plant that is simulated
//!   stays the scenario's `[plant]`.

use std::path::Path;

use serde::de::{self, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::Plant;
use crate::config::ConfigError;

/// `[design]`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Design {
    /// `"nominal"`, `"truth"` or the path of a TOML file with a `[plant]` section.
    pub model: DesignModel,
}

/// The design model (see the module doc).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum DesignModel {
    /// The scenario's `[plant]`.
    #[default]
    Nominal,
    /// The simulated plant.
    Truth,
    /// The `[plant]` section of this file.
    File(String),
}

impl DesignModel {
    /// The scenario spelling.
    pub fn as_str(&self) -> &str {
        match self {
            DesignModel::Nominal => "nominal",
            DesignModel::Truth => "truth",
            DesignModel::File(p) => p,
        }
    }
}

impl Serialize for DesignModel {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

impl<'de> Deserialize<'de> for DesignModel {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = DesignModel;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("\"nominal\", \"truth\" or the path of a TOML file with a [plant] section")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<DesignModel, E> {
                Ok(match v {
                    "nominal" => DesignModel::Nominal,
                    "truth" => DesignModel::Truth,
                    "" => return Err(E::invalid_value(de::Unexpected::Str(v), &self)),
                    path => DesignModel::File(path.to_string()),
                })
            }
        }
        d.deserialize_str(V)
    }
}

/// A model file: its `[plant]` section, anything else ignored.
#[derive(Deserialize)]
struct ModelFile {
    plant: Option<Plant>,
}

/// Largest design model file read: 1 MiB. A model file (`identify.toml`) is a few hundred
/// bytes of keys; anything near this is not one.
pub const MAX_MODEL_BYTES: u64 = 1 << 20;

/// Read the `[plant]` section of a model file; errors name the file and the key.
pub fn read_model_file(path: &Path) -> Result<Plant, ConfigError> {
    let name = path.display().to_string();
    // The error is the scenario's key `design.model` (the caller locates it in the scenario),
    // with the model file named in the message: a ConfigError whose file is the model and
    // whose key has no line there would read "not in the file; its default".
    let fail = |message: String| ConfigError::at("design.model", format!("the design model {name}: {message}"));
    let text = crate::input::read_text_capped(path, MAX_MODEL_BYTES).map_err(|e| fail(format!("cannot read: {e}")))?;
    let file: ModelFile = toml::from_str(&text).map_err(|e| ConfigError::from_toml(&e, &text, Some(&name)))?;
    let plant = file.plant.ok_or_else(|| fail("has no [plant] section".into()))?;
    plant.params.validate().map_err(|e| {
        ConfigError::at(
            format!("plant.{}", e.field),
            format!("= {} in the design model: must be {}", crate::config::num(e.value), e.allowed),
        )
        .located(&text, Some(&name))
    })?;
    Ok(plant)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_paths() {
        for (text, want) in [
            ("model = \"nominal\"", DesignModel::Nominal),
            ("model = \"truth\"", DesignModel::Truth),
            ("model = \"out/identify.toml\"", DesignModel::File("out/identify.toml".into())),
        ] {
            let d: Design = toml::from_str(text).unwrap();
            assert_eq!(d.model, want);
            assert_eq!(toml::to_string(&d).unwrap().trim(), text);
        }
        assert!(toml::from_str::<Design>("model = \"\"").is_err());
        assert!(toml::from_str::<Design>("model = 3").is_err());
        assert!(toml::from_str::<Design>("modle = \"truth\"").is_err());
    }

    #[test]
    fn model_files_are_read_and_checked() {
        let dir = std::env::temp_dir().join(format!("havis-design-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("m.toml");
        std::fs::write(&good, "[identify]\nnote = \"x\"\n[plant]\nmass_kg = 90.0\n").unwrap();
        assert_eq!(read_model_file(&good).unwrap().params.mass_kg, 90.0);
        let bad = dir.join("bad.toml");
        std::fs::write(&bad, "[plant]\nmass_kg = -1.0\n").unwrap();
        let e = read_model_file(&bad).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("plant.mass_kg"), "{e}");
        // Located in the model file (line 2), not "not in the file; its default".
        assert_eq!(
            e.to_string(),
            format!("{}:2:11: plant.mass_kg: = -1 in the design model: must be finite and > 0", bad.display())
        );
        let none = dir.join("none.toml");
        std::fs::write(&none, "[other]\n").unwrap();
        assert!(read_model_file(&none).unwrap_err().to_string().contains("no [plant]"));
        let e = read_model_file(&dir).unwrap_err().to_string();
        assert_eq!(e.matches("not a regular file").count(), 1, "{e}");
        assert!(e.starts_with("design.model: the design model ") && !e.contains("its default"), "{e}");
        assert!(read_model_file(&dir.join("missing.toml")).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}
