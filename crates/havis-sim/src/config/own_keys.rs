//! A core type's table with keys of the scenario's own beside its fields: `[plant]`
//! (`PlantParams` with `model` and `base`), `[controller.hybrid_paper]` (`HybridPaperConfig`
//! with `linear_law`).
//!
//! # Design
//! The core type's fields are not declared a second time: reading hands every key other than
//! the own ones, one at a time as the TOML deserializer yields it, to the core type's own
//! derived `Deserialize` (havis-core's `serde` feature: missing keys from its default, unknown
//! keys refused). `#[serde(flatten)]` is not used for reading because it buffers the table
//! first, which drops `deny_unknown_fields` and the TOML spans; this way an unknown key is
//! refused with its own line (its message listing the own keys after the core type's), and a
//! wrong value keeps its span. Writing may flatten: TOML writes the same table.

use serde::de::{self, DeserializeSeed, IntoDeserializer, MapAccess};
use serde::{Deserialize, Deserializer};

/// The own keys of a table and where their values go.
pub(super) trait OwnKeys<'de>: Default {
    /// The own keys, in the order an unknown key's message lists them.
    const KEYS: &'static [&'static str];

    /// Read the value of `KEYS[index]` from `map` (its next value).
    fn read<A: MapAccess<'de>>(&mut self, index: usize, map: &mut A) -> Result<(), A::Error>;
}

/// Read a table: `T` from every key not in `O::KEYS`, `O` from the others.
pub(super) fn read<'de, T: Deserialize<'de>, O: OwnKeys<'de>, A: MapAccess<'de>>(map: A) -> Result<(T, O), A::Error> {
    let mut own = O::default();
    let t = T::deserialize(de::value::MapAccessDeserializer::new(Peel { map, own: &mut own }))?;
    Ok((t, own))
}

/// The map as `T` sees it: the own keys taken out into `O`.
struct Peel<'a, A, O> {
    map: A,
    own: &'a mut O,
}

impl<'de, A: MapAccess<'de>, O: OwnKeys<'de>> MapAccess<'de> for Peel<'_, A, O> {
    type Error = A::Error;

    fn next_key_seed<K: DeserializeSeed<'de>>(&mut self, seed: K) -> Result<Option<K::Value>, A::Error> {
        let mut seed = Some(seed);
        loop {
            match self.map.next_key_seed(Sort { seed: &mut seed, keys: O::KEYS })? {
                None => return Ok(None),
                Some(Sorted::Field(key)) => return Ok(Some(key)),
                Some(Sorted::Own(index)) => self.own.read(index, &mut self.map)?,
            }
        }
    }

    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, A::Error> {
        self.map.next_value_seed(seed)
    }
}

enum Sorted<T> {
    Own(usize),
    Field(T),
}

/// Reads one key inside the TOML deserializer's own key context (so that an error carries
/// the key's span) and passes a field's name on to the core type's field seed.
struct Sort<'s, K> {
    seed: &'s mut Option<K>,
    keys: &'static [&'static str],
}

impl<'de, K: DeserializeSeed<'de>> DeserializeSeed<'de> for Sort<'_, K> {
    type Value = Sorted<K::Value>;

    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        let name = String::deserialize(d)?;
        if let Some(index) = self.keys.iter().position(|k| *k == name) {
            return Ok(Sorted::Own(index));
        }
        // `Peel` asks for one key per seed and stops at the first field.
        let seed = self.seed.take().ok_or_else(|| de::Error::custom("a key was read twice"))?;
        let key: de::value::StringDeserializer<D::Error> = name.into_deserializer();
        // The field seed fails only on an unknown name; its list lacks the own keys. The
        // deserializer's message ends with a line break, which would split the list.
        seed.deserialize(key)
            .map(Sorted::Field)
            .map_err(|e| de::Error::custom(format_args!("{}{}", e.to_string().trim_end(), listed(self.keys))))
    }
}

/// The own keys as the end of serde's "expected one of" list: ", `model` or `base`".
fn listed(keys: &[&str]) -> String {
    match keys.split_last() {
        None => String::new(),
        Some((last, rest)) => {
            let rest: String = rest.iter().map(|k| format!(", `{k}`")).collect();
            format!("{rest} or `{last}`")
        }
    }
}
