//! Command-line values taken from the core's and the scenario's own name lists.
//!
//! # Design
//! Every `--mode` and `--plant` argument parses with these, so the CLI accepts exactly the
//! names the scenario and Python accept ([`Mode::ALL`], [`PlantVariant::ALL`]) and `--help`
//! lists them with one line each; nothing here re-lists a mode by hand.

use std::path::Path;

use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use havis_sim::config::{Excitation, Mode, PlantVariant};

/// Parser for a controller mode: `uncontrolled`, `linear`, `hybrid`, ...
pub fn mode_parser() -> impl TypedValueParser<Value = Mode> {
    PossibleValuesParser::new(Mode::ALL.map(|m| PossibleValue::new(m.as_str()).help(m.summary())))
        .try_map(|s| Mode::from_name(&s).ok_or("unknown mode"))
}

/// Parser for a plant variant: `nominal`, `drifted`.
pub fn plant_parser() -> impl TypedValueParser<Value = PlantVariant> {
    PossibleValuesParser::new(PlantVariant::ALL.map(|p| PossibleValue::new(p.as_str())))
        .try_map(|s| PlantVariant::ALL.into_iter().find(|p| p.as_str() == s).ok_or("unknown plant"))
}

/// A base motion named on the command line (`--excitation`): `vc` (a VC-A floor), `vc-a` ..
/// `vc-g`, or `random` (flat 1-80 Hz, 0.01 m/s^2 rms); other kinds are scenario tables.
pub fn excitation(name: &str) -> Result<Excitation, String> {
    let k = name.to_ascii_lowercase();
    match k.as_str() {
        "vc" => Ok(Excitation::Vc { class: "VC-A".into() }),
        "random" => Ok(Excitation::Random { band_hz: [1.0, 80.0], rms_mps2: 0.01 }),
        c if c.starts_with("vc-") => Ok(Excitation::Vc { class: c.to_ascii_uppercase() }),
        other => Err(format!(
            "--excitation '{other}': expected vc, random or vc-a .. vc-g (other kinds: [excitation] in a scenario)"
        )),
    }
}

/// A recorded base motion named on the command line (`--record FILE`, WAV files with
/// `--wav-full-scale`): CSV columns `t_s` and `accel_mps2`.
pub fn record_excitation(file: &Path, wav_full_scale_mps2: Option<f64>) -> anyhow::Result<Excitation> {
    // `--wav-full-scale` scales WAV samples only; with a CSV record it would be ignored.
    let is_wav = file.extension().is_some_and(|e| e.eq_ignore_ascii_case("wav"));
    if wav_full_scale_mps2.is_some() && !is_wav {
        anyhow::bail!(
            "--wav-full-scale applies to WAV records only; {} is read as CSV (its values are m/s^2)",
            file.display()
        );
    }
    Ok(Excitation::Record {
        file: file.to_path_buf(),
        time_column: "t_s".into(),
        accel_column: "accel_mps2".into(),
        wav_full_scale_mps2,
    })
}
