//! One test per error class, plus the default round trip.

use super::*;

fn err(text: &str) -> ConfigError {
    Scenario::from_toml(text, Some("s.toml")).unwrap_err()
}

#[test]
fn default_toml_is_the_default() {
    let parsed = Scenario::from_toml(DEFAULT_TOML, Some("<default>")).unwrap();
    assert_eq!(parsed, Scenario::default());
    assert_eq!(Scenario::reference(), Scenario::default());
    assert_eq!(parsed.plant.params(), havis_core::params::PlantParams::REFERENCE);
    assert_eq!(parsed.plant.base, havis_core::params::BaseParams::REFERENCE);
    assert_eq!(parsed.sweep.point_count(), 100);
    let f = parsed.sweep.frequencies_hz();
    assert_eq!((f[0], f[99]), (0.5, 50.0));
    assert_eq!(parsed.controller.gains.spec(), GainsSpec::TuneAt(10.0));
    assert_eq!(parsed.sensors.config(1), havis_core::sim::SensorConfig::REFERENCE);
    assert_eq!(parsed.controller.conditioning.config(2000.0), havis_core::conditioning::ConditionerConfig::REFERENCE);
    // Every mode's settings are its core config's DEFAULT (seed 0: the network's seed is the
    // default's, the voltage limit the reference plant's 20 V).
    let m = parsed.controller.settings(0, 20.0);
    assert_eq!(m.hybrid_paper, havis_core::controller::hybrid_paper::HybridPaperConfig::DEFAULT);
    assert_eq!(m.hybrid, havis_core::controller::hybrid::HybridConfig::DEFAULT);
    assert_eq!(parsed.controller.hybrid_paper.linear_law, LinearLaw::Mass);
}

#[test]
fn empty_file_is_the_default_and_partial_files_override() {
    assert_eq!(Scenario::from_toml("", None).unwrap(), Scenario::default());
    let s = Scenario::from_toml("[plant]\nmass_kg = 80.0\n[logging]\ndecimation = \"full\"\n", None).unwrap();
    assert_eq!(s.plant.params.mass_kg, 80.0);
    assert_eq!(s.plant.params.resistance_ohm, 3.0);
    assert_eq!(s.logging.decimation, Decimation::Full);
}

#[test]
fn serialised_scenario_reads_back_equal() {
    let mut s = Scenario::default();
    s.controller.gains = GainsSection { tune_at_hz: None, kv: Some(500.0), kpb: Some(10285.0), ..Default::default() };
    let text = toml::to_string(&s).unwrap();
    assert_eq!(Scenario::from_toml(&text, None).unwrap(), s);
}

#[test]
fn syntax_error_has_file_and_line() {
    let e = err("[sweep]\nstart_hz = 0.5\nstop_hz = = 3\n");
    assert_eq!(e.file.as_deref(), Some("s.toml"));
    assert_eq!(e.line, Some(3));
}

#[test]
fn unknown_key_names_its_path_and_line() {
    let e = err("seed = 3\n[plant]\nmass_kg = 70.0\nmas_kg = 70.0\n");
    assert_eq!(e.line, Some(4), "{e}");
    assert_eq!(e.key.as_deref(), Some("plant.mas_kg"), "{e}");
    assert!(e.message.contains("unknown field"), "{e}");
    // Unknown table.
    let e = err("[plants]\nx = 1\n");
    assert_eq!(e.key.as_deref(), Some("plants"), "{e}");
    assert_eq!(e.line, Some(1));
}

#[test]
fn sections_read_as_core_configs_keep_their_keys_ranges_and_lines() {
    // [controller.fxlms] is the core's FxlmsConfig: a key reads into it, the plant gives the
    // voltage limit, which is not a key of the section.
    let s = Scenario::from_toml("[controller.fxlms]\ntaps = 32\nstep_size = 0.05\n", None).unwrap();
    let f = s.controller.settings(s.seed, 12.0).fxlms;
    assert_eq!((f.taps, f.step_size, f.voltage_limit_v), (32, 0.05, 12.0));
    assert_eq!(f.start_s, havis_core::controller::fxlms::FxlmsConfig::DEFAULT.start_s);
    let e = err("[controller.fxlms]\ntaps = 32\nvoltage_limit_v = 5.0\n");
    assert_eq!((e.key.as_deref(), e.line), (Some("controller.fxlms.voltage_limit_v"), Some(3)), "{e}");
    assert!(e.message.contains("unknown field"), "{e}");
    // A value out of the core's range: the key, its line and the range; a wrong type: the key.
    let e = err("[controller.fxlms]\nstep_size = 1.5\n");
    assert_eq!((e.key.as_deref(), e.line), (Some("controller.fxlms.step_size"), Some(2)), "{e}");
    assert!(e.message.contains("= 1.5: must be finite and in (0, 1]"), "{e}");
    let e = err("[controller.fxlms]\nmax_divergences = -1\n");
    assert_eq!((e.key.as_deref(), e.line), (Some("controller.fxlms.max_divergences"), Some(2)), "{e}");
    // [controller.skyhook] is the core's SkyhookConfig, keys Kv and Ka; a bad gain is named.
    let s = Scenario::from_toml("[controller.skyhook]\nKa = 5.0\n", None).unwrap();
    assert_eq!(
        s.controller.settings(s.seed, 20.0).skyhook,
        havis_core::controller::skyhook::SkyhookConfig { kv: 1000.0, ka: 5.0 }
    );
    let e = err("[controller.skyhook]\nkv = 5.0\n");
    assert_eq!((e.key.as_deref(), e.line), (Some("controller.skyhook.kv"), Some(2)), "{e}");
    let e = err("[controller.skyhook]\nKv = nan\n");
    assert_eq!((e.key.as_deref(), e.line), (Some("controller.skyhook.Kv"), Some(2)), "{e}");
    // The settling check shows the value as the file wrote it (not the f32's 1.100000023841858).
    let e = err("[sweep]\nsettle_s = 1.0\n[controller.fxlms]\nstart_s = 1.1\n");
    assert_eq!(e.key.as_deref(), Some("controller.fxlms.start_s"), "{e}");
    assert!(e.message.contains("= 1.1:"), "{e}");
}

#[test]
fn wrong_type_names_its_path() {
    let e = err("[sampling]\nrate_hz = \"fast\"\n");
    assert_eq!(e.key.as_deref(), Some("sampling.rate_hz"), "{e}");
    assert_eq!(e.line, Some(2));
    let e = err("[sweep]\nmodes = [\"linear\", \"fuzzy\"]\n");
    assert_eq!(e.key.as_deref(), Some("sweep.modes[1]"), "{e}");
    assert!(e.message.contains("hybrid"), "lists the allowed variants: {e}");
    let e = err("[logging]\ndecimation = \"half\"\n");
    assert_eq!(e.key.as_deref(), Some("logging.decimation"), "{e}");
    assert!(e.message.contains("full"), "{e}");
    let e = err("seed = -1\n");
    assert_eq!(e.key.as_deref(), Some("seed"), "{e}");
}

#[test]
fn out_of_range_names_key_range_and_line() {
    let e = err("[plant]\nmodel = \"rig\"\nmass_kg = -72.0\n");
    assert_eq!(e.key.as_deref(), Some("plant.mass_kg"));
    assert_eq!(e.line, Some(3));
    assert!(e.message.contains("> 0"), "{e}");
    let e = err("[sampling]\nrate_hz = 500.0\n");
    assert_eq!(e.key.as_deref(), Some("sampling.rate_hz"));
    assert!(e.message.contains("[1000, 20000]"), "{e}");
    assert_eq!(e.to_string(), "s.toml:2:11: sampling.rate_hz: = 500: must be in [1000, 20000] Hz");
    let e = err("[sampling]\nrate_hz = 25000.0\n");
    assert_eq!(e.key.as_deref(), Some("sampling.rate_hz"));
    let e = err("[plant.base]\ndamping_ratio = -0.1\n");
    assert_eq!(e.key.as_deref(), Some("plant.base.damping_ratio"), "{e}");
    let e = err("[sensors]\nadc_bits = 30\n");
    assert_eq!(e.key.as_deref(), Some("sensors.adc_bits"), "{e}");
    let e = err("[sensors]\nnoise_rms_mps2 = -1e-3\n");
    assert_eq!(e.key.as_deref(), Some("sensors.noise_rms_mps2"), "{e}");
    // 0.45 fs at 2 kHz is 900 Hz.
    let e = err("[controller.conditioning]\njerk_bandwidth_hz = 950.0\n");
    assert_eq!(e.key.as_deref(), Some("controller.conditioning.jerk_bandwidth_hz"), "{e}");
    assert!(e.message.contains("0.45 fs"), "{e}");
    let e = err("[controller.hybrid_paper]\nlearning_rate = 1.5\n");
    assert_eq!(e.key.as_deref(), Some("controller.hybrid_paper.learning_rate"), "{e}");
    let e = err("[controller.hybrid_paper]\nweight_max = inf\n");
    assert_eq!(e.key.as_deref(), Some("controller.hybrid_paper.weight_max"), "{e}");
    let e = err("[plant]\nvoltage_limit_v = 5000.0\n");
    assert_eq!(e.key.as_deref(), Some("plant.voltage_limit_v"), "{e}");
}

#[test]
fn sections_are_named_after_their_modes_and_old_names_are_refused_with_the_new() {
    // The new names read into the modes' settings...
    let s =
        Scenario::from_toml("[controller.hybrid]\nstart_s = 2.0\n[controller.hybrid_paper]\nhold_off_s = 0.25\n", None)
            .unwrap();
    assert_eq!((s.controller.hybrid.start_s, s.controller.hybrid_paper.config.hold_off_s), (2.0, 0.25));
    let m = s.controller.settings(s.seed, 20.0);
    assert_eq!((m.hybrid.start_s, m.hybrid_paper.hold_off_s), (2.0, 0.25));
    // ...and their range errors are located in them.
    let e = err("[controller.hybrid]\nstep_size = 0.5\n");
    assert_eq!((e.key.as_deref(), e.line), (Some("controller.hybrid.step_size"), Some(2)), "{e}");
    // An old name, as a table or as a dotted key, is refused at its line, naming the new one.
    for (text, old, new, line) in [
        ("seed = 3\n[controller.residual]\nstart_s = 2.0\n", "controller.residual", "controller.hybrid", 2),
        ("[controller.network]\nlearning_rate = 0.1\n", "controller.network", "controller.hybrid_paper", 1),
        ("[controller]\nresidual.start_s = 2.0\n", "controller.residual", "controller.hybrid", 2),
    ] {
        let e = err(text);
        assert_eq!((e.key.as_deref(), e.line, e.file.as_deref()), (Some(old), Some(line), Some("s.toml")), "{e}");
        assert!(e.message.contains(&format!("[{old}] is now [{new}]")), "{e}");
    }
}

#[test]
fn nan_gain_is_refused_by_name() {
    let e = err("[controller.gains]\nKp = 1.0\nKvb = nan\n");
    assert_eq!(e.key.as_deref(), Some("controller.gains.Kvb"), "{e}");
    assert_eq!(e.line, Some(3));
    assert!(e.message.contains("finite"));
    // tune_at_hz together with named gains is ambiguous...
    let e = err("[controller.gains]\ntune_at_hz = 10.0\nKp = 1.0\n");
    assert_eq!(e.key.as_deref(), Some("controller.gains.tune_at_hz"), "{e}");
    // ...named gains alone replace the default tuning; missing ones are 0.
    let s = Scenario::from_toml("[controller.gains]\nKv = 500.0\n", None).unwrap();
    let g = havis_core::controller::gains::Gains { kv: 500.0, ..havis_core::controller::gains::Gains::ZERO };
    assert_eq!(s.controller.gains.spec(), GainsSpec::Fixed(g));
}

#[test]
fn window_must_hold_integer_periods() {
    // 0.3 Hz steps: 1 s holds 0.3 periods at the first point.
    let e = err("[sweep]\nstart_hz = 0.3\nstop_hz = 3.0\nstep_hz = 0.3\nwindow_s = 1.0\n[controller.conditioning]\nintegrator_corner_hz = 0.01\n");
    assert_eq!(e.key.as_deref(), Some("sweep.window_s"), "{e}");
    assert!(e.message.contains("integer number of periods"), "{e}");
    // 10 s fixes it.
    Scenario::from_toml(
        "[sweep]\nstart_hz = 0.3\nstop_hz = 3.0\nstep_hz = 0.3\nwindow_s = 10.0\n[controller.conditioning]\nintegrator_corner_hz = 0.01\n",
        None,
    )
    .unwrap();
    // Fractional samples.
    let e = err("[sweep]\nwindow_s = 2.0001\n");
    assert!(e.message.contains("samples"), "{e}");
}

#[test]
fn consistency_errors_point_at_the_default_when_absent() {
    // Raising start_hz above nothing is fine; lowering it under the integrator corner is not.
    let e = err("[sweep]\nstart_hz = 0.04\nstop_hz = 50.04\nstep_hz = 0.5\nwindow_s = 50.0\n");
    assert_eq!(e.key.as_deref(), Some("controller.conditioning.integrator_corner_hz"), "{e}");
    assert_eq!(e.line, None);
    assert!(e.to_string().contains("not in the file"), "{e}");
}

#[test]
fn repeated_mode_is_refused() {
    let e = err("[sweep]\nmodes = [\"linear\", \"linear\"]\n");
    assert_eq!(e.key.as_deref(), Some("sweep.modes[1]"));
    assert_eq!(e.line, Some(2));
}

/// `[plant]` is the core's `PlantParams` plus `model` and `[plant.base]` (`plant.rs`): the
/// three kinds of key in any order, each error at its own line, the written table unchanged.
#[test]
fn plant_table_reads_the_core_type_in_any_key_order() {
    let s = Scenario::from_toml(
        "[plant]\nmass_kg = 80.0\nmodel = \"rig\"\nheat_ratio = 1.3\n[plant.base]\nmass_kg = 50.0\n",
        None,
    )
    .unwrap();
    assert_eq!(s.plant.model, PlantModel::Rig);
    let p = havis_core::params::PlantParams {
        mass_kg: 80.0,
        heat_ratio: 1.3,
        ..havis_core::params::PlantParams::REFERENCE
    };
    assert_eq!(s.plant.params, p);
    assert_eq!(
        s.plant.base,
        havis_core::params::BaseParams { mass_kg: 50.0, ..havis_core::params::BaseParams::REFERENCE }
    );
    // An unknown key after `model`: its own line, and the list offers `model` and `base` too.
    let e = err("[plant]\nmodel = \"rig\"\nmass_kg = 70.0\nvolume = 1e-4\n");
    assert_eq!((e.key.as_deref(), e.line), (Some("plant.volume"), Some(4)), "{e}");
    assert!(e.message.contains("`voltage_limit_v`, `model` or `base`"), "{e}");
    assert!(!e.message.contains('\n'), "one line: {e}");
    // A wrong type inside the core type keeps the value's span.
    let e = err("[plant]\nmodel = \"linear\"\n\ninductance_h = \"6 mH\"\n");
    assert_eq!((e.key.as_deref(), e.line), (Some("plant.inductance_h"), Some(4)), "{e}");
    // An unknown model and an unknown base key.
    let e = err("[plant]\nmass_kg = 70.0\nmodel = \"rigid\"\n");
    assert_eq!((e.key.as_deref(), e.line), (Some("plant.model"), Some(3)), "{e}");
    let e = err("[plant.base]\nmass = 40.0\n");
    assert_eq!((e.key.as_deref(), e.line), (Some("plant.base.mass"), Some(2)), "{e}");
    // Written: `model`, the 13 parameters in declaration order, then `[plant.base]`.
    let text = toml::to_string(&Scenario::default()).unwrap();
    let plant = &text[text.find("[plant]\n").unwrap()..];
    let keys: Vec<&str> = plant.lines().skip(1).take(15).map(|l| l.split(" = ").next().unwrap()).collect();
    assert_eq!(keys[0], "model");
    assert_eq!(&keys[1..3], ["mass_kg", "spring_area_m2"]);
    assert_eq!(keys[13], "voltage_limit_v");
    assert_eq!(keys[14], "");
    assert!(plant.contains("\n[plant.base]\nmass_kg = 40.0\n"), "{plant}");
}

/// `[controller.hybrid]` (with `[controller.hybrid.estimator]`) and
/// `[controller.hybrid_paper]` are the core's `HybridConfig`, `EstimatorConfig` and
/// `HybridPaperConfig` (`linear_law` the paper section's own key): defaults, keys, refusals,
/// ranges and the written form.
#[test]
fn hybrid_sections_are_the_core_configs() {
    use havis_core::controller::ff_estimator::EstimatorConfig;
    use havis_core::controller::hybrid::HybridConfig;
    use havis_core::controller::hybrid_paper::HybridPaperConfig;
    // The defaults are the core's DEFAULT bit for bit (Debug shows every f32 exactly, -0 too),
    // from the code and from the embedded default file.
    for c in [Scenario::default().controller, Scenario::reference().controller] {
        assert_eq!(format!("{:?}", c.hybrid), format!("{:?}", HybridConfig::DEFAULT));
        assert_eq!(format!("{:?}", c.hybrid.estimator), format!("{:?}", EstimatorConfig::DEFAULT));
        assert_eq!(format!("{:?}", c.hybrid_paper.config), format!("{:?}", HybridPaperConfig::DEFAULT));
        assert_eq!(c.hybrid_paper.linear_law, LinearLaw::Mass);
    }
    // Keys read into the core configs, the estimator's from its own table; the rest default.
    let text = "[controller.hybrid]\nstep_size = 0.001\nadaptation = \"filtered-x\"\n\
                [controller.hybrid.estimator]\nband_low_hz = 2.0\nmemory_s = 10.0\n\
                [controller.hybrid_paper]\nlinear_law = \"all\"\nlearning_rate = 0.05\n";
    let s = Scenario::from_toml(text, None).unwrap();
    let (h, e, p) = (s.controller.hybrid, s.controller.hybrid.estimator, &s.controller.hybrid_paper);
    assert_eq!((h.step_size, h.adaptation, h.start_s), (0.001, Adaptation::FilteredX, HybridConfig::DEFAULT.start_s));
    assert_eq!((e.band_low_hz, e.memory_s, e.window_s), (2.0, 10.0, EstimatorConfig::DEFAULT.window_s));
    assert_eq!((p.linear_law, p.config.learning_rate), (LinearLaw::All, 0.05));
    assert_eq!(p.config.weight_max, HybridPaperConfig::DEFAULT.weight_max);
    // What the scenario gives elsewhere: the plant's limit, the seed (the default network's
    // for seed 0), the reference input scales; the sensors' noise is set where a loop is built.
    let m = s.controller.settings(0, 12.0);
    assert_eq!((m.hybrid.voltage_limit_v, m.hybrid_paper.voltage_limit_v), (12.0, 12.0));
    assert_eq!(m.hybrid_paper.seed, HybridPaperConfig::DEFAULT.seed);
    assert_eq!(m.hybrid_paper.input_scales, HybridPaperConfig::DEFAULT.input_scales);
    assert_eq!(m.hybrid.estimator.noise_rms_mps2, EstimatorConfig::DEFAULT.noise_rms_mps2);

    // An unknown key in each section, and the fields given elsewhere, refused at their line.
    for (text, key, line) in [
        ("[controller.hybrid]\nstart_s = 1.0\nstep = 0.1\n", "controller.hybrid.step", 3),
        ("[controller.hybrid]\nvoltage_limit_v = 5.0\n", "controller.hybrid.voltage_limit_v", 2),
        ("[controller.hybrid.estimator]\nband_lo_hz = 2.0\n", "controller.hybrid.estimator.band_lo_hz", 2),
        ("[controller.hybrid.estimator]\nnoise_rms_mps2 = 1e-3\n", "controller.hybrid.estimator.noise_rms_mps2", 2),
        ("[controller.hybrid_paper]\nlinear_law = \"all\"\nlearning = 0.1\n", "controller.hybrid_paper.learning", 3),
        ("[controller.hybrid_paper]\nseed = 3\n", "controller.hybrid_paper.seed", 2),
        ("[controller.hybrid_paper]\nvoltage_limit_v = 5.0\n", "controller.hybrid_paper.voltage_limit_v", 2),
        ("[controller.hybrid_paper]\nupdate_blocks = 4\n", "controller.hybrid_paper.update_blocks", 2),
    ] {
        let e = err(text);
        assert_eq!((e.key.as_deref(), e.line), (Some(key), Some(line)), "{e}");
        assert!(e.message.contains("unknown field"), "{e}");
    }
    // The paper section's list offers its own key after the core's.
    let e = err("[controller.hybrid_paper]\nlearning = 0.1\n");
    assert!(e.message.contains("`learning_rate`") && e.message.contains("`weight_leak_per_s` or `linear_law`"), "{e}");
    assert!(!e.message.contains('\n'), "one line: {e}");
    // A wrong value of either kind of key keeps its line.
    let e = err("[controller.hybrid_paper]\nweight_max = 1.0\nlinear_law = \"some\"\n");
    assert_eq!((e.key.as_deref(), e.line), (Some("controller.hybrid_paper.linear_law"), Some(3)), "{e}");
    let e = err("[controller.hybrid_paper]\nlinear_law = \"all\"\nlearning_rate = \"fast\"\n");
    assert_eq!((e.key.as_deref(), e.line), (Some("controller.hybrid_paper.learning_rate"), Some(3)), "{e}");

    // The old flat keys of the estimator, as a key of the table or dotted, refused with the new.
    for (old, new) in MOVED_KEYS {
        let leaf = old.rsplit('.').next().unwrap();
        for (text, line) in [
            (format!("[controller.hybrid]\nstart_s = 1.0\n{leaf} = 1.0\n"), 3),
            (format!("[controller]\nhybrid.{leaf} = 1.0\n"), 2),
        ] {
            let e = err(&text);
            assert_eq!((e.key.as_deref(), e.line), (Some(old), Some(line)), "{e}");
            assert!(e.message.contains(&format!("is now {new}")), "{e}");
        }
    }

    // A value out of its range: the key at its line, and the core's range.
    for (text, key, message) in [
        (
            "[controller.hybrid.estimator]\nband_low_hz = 30.0\n",
            "estimator.band_low_hz",
            "= 30: must be finite and in [0.05, 20] Hz",
        ),
        (
            "[controller.hybrid.estimator]\nband_high_hz = 2.0\n",
            "estimator.band_high_hz",
            "= 2: must be above twice estimator.band_low_hz",
        ),
        (
            "[controller.hybrid.estimator]\nmax_deviation = 0.0\n",
            "estimator.max_deviation",
            "= 0: must be finite and in (0, 10]",
        ),
        ("[controller.hybrid]\npower_time_s = 100.0\n", "power_time_s", "= 100: must be finite and in [0.001, 60] s"),
        ("[controller.hybrid]\nmax_divergences = 0\n", "max_divergences", "= 0: must be in [1, 1000]"),
    ] {
        let e = err(text);
        let key = format!("controller.hybrid.{key}");
        assert_eq!((e.key.as_deref(), e.line), (Some(key.as_str()), Some(2)), "{e}");
        assert!(e.message.contains(message), "{e}");
    }
    let e = err("[controller.hybrid_paper]\nweight_leak_per_s = 11.0\n");
    assert_eq!((e.key.as_deref(), e.line), (Some("controller.hybrid_paper.weight_leak_per_s"), Some(2)), "{e}");
    assert!(e.message.contains("= 11: must be finite and in [0, 10] 1/s"), "{e}");
    // The settling checks show a start as the file wrote it (not the f32's 1.100000023841858).
    for (section, key) in [("hybrid", "start_s"), ("hybrid_paper", "hybrid_start_s")] {
        let e = err(&format!("[sweep]\nsettle_s = 1.0\n[controller.{section}]\n{key} = 1.1\n"));
        assert_eq!((e.key, e.line), (Some(format!("controller.{section}.{key}")), Some(4)));
        assert!(e.message.contains("= 1.1:"), "{}", e.message);
    }

    // Written and read back equal; the f32 fields written as the file gives them.
    let text = toml::to_string(&s).unwrap();
    let table = |name: &str| {
        let start = text.find(&format!("\n[{name}]\n")).unwrap();
        text[start + 1..].split("\n\n").next().unwrap().to_owned()
    };
    assert_eq!(
        table("controller.hybrid.estimator"),
        "[controller.hybrid.estimator]\nband_low_hz = 2.0\nband_high_hz = 35.0\nmemory_s = 10.0\nwindow_s = 0.128\n\
         regularisation = 0.0001\nloading = \"per-regressor\"\nmax_deviation = 0.9"
    );
    assert!(!table("controller.hybrid").contains("voltage_limit_v"), "{text}");
    assert_eq!(
        table("controller.hybrid_paper"),
        "[controller.hybrid_paper]\nlearning_rate = 0.05\nweight_max = 32.0\nhybrid_start_s = 1.0\nhold_off_s = 0.5\n\
         learn_biases = false\nweight_leak_per_s = 0.5\nlinear_law = \"all\""
    );
    assert_eq!(Scenario::from_toml(&text, None).unwrap(), s);
    let text = toml::to_string(&Scenario::default()).unwrap();
    assert!(text.contains("\nwindow_s = 0.128\n") && text.contains("\nstep_size = 0.0005\n"), "{text}");
    assert_eq!(Scenario::from_toml(&text, None).unwrap(), Scenario::default());
}

#[test]
fn the_estimators_loading_is_a_named_choice() {
    use havis_core::controller::ff_estimator::Loading;
    let s = Scenario::from_toml("[controller.hybrid.estimator]\nloading = \"uniform\"\n", None).unwrap();
    assert_eq!(s.controller.hybrid.estimator.loading, Loading::Uniform);
    assert_eq!(Scenario::reference().controller.hybrid.estimator.loading, Loading::PerRegressor);
    let e = err("[controller.hybrid.estimator]\nloading = \"ridge\"\n");
    assert_eq!(e.line, Some(2), "{e}");
    assert!(e.message.contains("uniform") && e.message.contains("per-regressor"), "{e}");
}
