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

/// Read the `[plant]` section of a model file; errors name the file and the key.
pub fn read_model_file(path: &Path) -> Result<Plant, ConfigError> {
    let name = path.display().to_string();
    let fail = |message: String| ConfigError {
        file: Some(name.clone()),
        line: None,
        column: None,
        key: Some("design.model".into()),
        message,
    };
    let meta = std::fs::metadata(path).map_err(|e| fail(format!("cannot read the design model: {e}")))?;
    if !meta.is_file() {
        return Err(fail("the design model is not a regular file".into()));
    }
    // A model file is a few hundred bytes; refuse anything absurd before reading it.
    if meta.len() > 1 << 20 {
        return Err(fail(format!("the design model is {} bytes; at most 1 MiB is read", meta.len())));
    }
    let text = std::fs::read_to_string(path).map_err(|e| fail(format!("cannot read the design model: {e}")))?;
    let file: ModelFile = toml::from_str(&text).map_err(|e| ConfigError::from_toml(&e, &text, Some(&name)))?;
    let plant = file.plant.ok_or_else(|| fail("the design model file has no [plant] section".into()))?;
    plant.params.validate().map_err(|e| ConfigError {
        key: Some(format!("plant.{}", e.field)),
        message: format!("{} = {} in the design model: allowed {}", e.field, e.value, e.allowed),
        ..fail(String::new())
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
        let none = dir.join("none.toml");
        std::fs::write(&none, "[other]\n").unwrap();
        assert!(read_model_file(&none).unwrap_err().to_string().contains("no [plant]"));
        assert!(read_model_file(&dir).unwrap_err().to_string().contains("not a regular file"));
        assert!(read_model_file(&dir.join("missing.toml")).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}
