//! `[plant]`: the model choice, the core's `PlantParams` and `[plant.base]`.
//!
//! # Design
//! The file format is the one the parameters always had: `[plant]` holds `model`, every field
//! of `havis_core::params::PlantParams` and the `[plant.base]` table (`BaseParams`). The
//! parameters are not declared a second time here: reading hands every key other than
//! `model` and `base`, one at a time as the TOML deserializer yields it, to `PlantParams`'
//! own derived `Deserialize` (havis-core's `serde` feature: missing keys from `REFERENCE`,
//! unknown keys refused). `#[serde(flatten)]` is not used for reading because it buffers the
//! table first, which drops `deny_unknown_fields` and the TOML spans; this way an unknown key
//! is refused with its own line, and a wrong value keeps its span. Writing flattens (`model`,
//! the parameters, then `base`), which TOML writes as the same table.

use havis_core::params::{BaseParams, PlantParams};
use serde::de::{self, DeserializeSeed, IntoDeserializer, MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize};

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
        let mut own = Own::default();
        let params = PlantParams::deserialize(de::value::MapAccessDeserializer::new(Peel { map, own: &mut own }))?;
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

/// The `[plant]` map as `PlantParams` sees it: `model` and `base` taken out into [`Own`].
struct Peel<'a, A> {
    map: A,
    own: &'a mut Own,
}

impl<'de, A: MapAccess<'de>> MapAccess<'de> for Peel<'_, A> {
    type Error = A::Error;

    fn next_key_seed<K: DeserializeSeed<'de>>(&mut self, seed: K) -> Result<Option<K::Value>, A::Error> {
        let mut seed = Some(seed);
        loop {
            match self.map.next_key_seed(Sort { seed: &mut seed })? {
                None => return Ok(None),
                Some(Sorted::Param(key)) => return Ok(Some(key)),
                Some(Sorted::Model) => self.own.model = Some(self.map.next_value()?),
                Some(Sorted::Base) => self.own.base = Some(self.map.next_value()?),
            }
        }
    }

    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, A::Error> {
        self.map.next_value_seed(seed)
    }
}

enum Sorted<T> {
    Model,
    Base,
    Param(T),
}

/// Reads one key inside the TOML deserializer's own key context (so that an error carries
/// the key's span) and passes a parameter's name on to `PlantParams`' field seed.
struct Sort<'s, K> {
    seed: &'s mut Option<K>,
}

impl<'de, K: DeserializeSeed<'de>> DeserializeSeed<'de> for Sort<'_, K> {
    type Value = Sorted<K::Value>;

    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        let name = String::deserialize(d)?;
        match name.as_str() {
            "model" => Ok(Sorted::Model),
            "base" => Ok(Sorted::Base),
            _ => {
                // `Peel` asks for one key per seed and stops at the first parameter.
                let seed = self.seed.take().ok_or_else(|| de::Error::custom("[plant]: a key was read twice"))?;
                let key: de::value::StringDeserializer<D::Error> = name.into_deserializer();
                // The field seed fails only on an unknown name; its list lacks our two keys.
                seed.deserialize(key)
                    .map(Sorted::Param)
                    .map_err(|e| de::Error::custom(format_args!("{e}, `model` or `base`")))
            }
        }
    }
}
