//! `[plant]`: the model choice, the core's `PlantParams` and `[plant.base]`.
//!
//! # Design
//! The file format is the one the parameters always had: `[plant]` holds `model`, every field
//! of `havis_core::params::PlantParams` and the `[plant.base]` table (`BaseParams`). The
//! parameters are not declared a second time here: `model` and `base` are the table's own
//! keys, every other key goes to `PlantParams`' derived `Deserialize` (`own_keys.rs`: no
//! `#[serde(flatten)]` for reading, so an unknown key is refused at its line). Writing
//! flattens (`model`, the parameters, then `base`), which TOML writes as the same table.

use havis_core::params::{BaseParams, PlantParams};
use serde::de::{MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize};

use super::own_keys::{self, OwnKeys};
use super::{PlantModel, PlantVariant};

/// `[plant]`: which model to simulate, its parameters and the rig's base.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Plant {
    /// Which model to simulate.
    pub model: PlantModel,
    /// The parameters: the keys of `[plant]` other than `model` and `base`.
    #[serde(flatten)]
    pub params: PlantParams,
    /// `[plant.base]`: the rig's base (used by `model = "rig"`).
    pub base: BaseParams,
}

impl Default for Plant {
    fn default() -> Self {
        Self { model: PlantModel::Linear, params: PlantParams::REFERENCE, base: BaseParams::REFERENCE }
    }
}

impl Plant {
    /// The nominal plant (a copy of [`Plant::params`]).
    pub fn params(&self) -> PlantParams {
        self.params
    }

    /// The plant a run simulates: nominal, or `PlantParams::drifted()` of it.
    pub fn params_for(&self, variant: PlantVariant) -> PlantParams {
        match variant {
            PlantVariant::Nominal => self.params,
            PlantVariant::Drifted => self.params.drifted(),
        }
    }
}

impl<'de> Deserialize<'de> for Plant {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_map(PlantVisitor)
    }
}

struct PlantVisitor;

impl<'de> Visitor<'de> for PlantVisitor {
    type Value = Plant;

    fn expecting(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("the [plant] table")
    }

    fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<Plant, A::Error> {
        let (params, own) = own_keys::read::<PlantParams, Own, A>(map)?;
        let d = Plant::default();
        Ok(Plant { model: own.model.unwrap_or(d.model), params, base: own.base.unwrap_or(d.base) })
    }
}

/// The keys of `[plant]` that are not `PlantParams` fields.
#[derive(Default)]
struct Own {
    model: Option<PlantModel>,
    base: Option<BaseParams>,
}

impl<'de> OwnKeys<'de> for Own {
    const KEYS: &'static [&'static str] = &["model", "base"];

    fn read<A: MapAccess<'de>>(&mut self, index: usize, map: &mut A) -> Result<(), A::Error> {
        match index {
            0 => self.model = Some(map.next_value()?),
            _ => self.base = Some(map.next_value()?),
        }
        Ok(())
    }
}
