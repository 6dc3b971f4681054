//! One simulated identification run written as CSV, WAV and MCAP, read back by the readers
//! `havis identify --record` uses, and identified: the same parameters from every form
//! (exactly for the text forms, within the WAV's quantisation), and the refusals of bad
//! WAV and MCAP records.

use std::path::PathBuf;

use havis_sim::config::{Decimation, Mode, PlantVariant, Scenario};
use havis_sim::identify::formats::{read_mcap, read_wav, write_mcap, write_wav, ChannelMap, WavFormat, WavScales};
use havis_sim::identify::plan::{plan, run, to_csv, PlanOptions};
use havis_sim::identify::record::read_csv;
use havis_sim::identify::{identify, Channels, Columns, Identification, IdentifyOptions, Known};
use havis_sim::mcap_log::{sim_time_ns, ControllerSample, ExcitationSample, LogWriter, PlantSample};
use havis_sim::setup::Setup;

fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("havis-identify-formats-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The plan's 45 s open-loop run on the reference linear plant (seed 1), with the current
/// and the excitation.
fn record(s: &Scenario) -> Channels {
    let setup = Setup::new(s).unwrap();
    let p = plan(&s.plant.params(), &setup.sensors, setup.fs_hz, &PlanOptions::default()).unwrap();
    run(&setup, &p, Mode::Uncontrolled, PlantVariant::Nominal, Some(45.1)).unwrap()
}

fn ident(ch: &Channels, s: &Scenario, known: Known) -> Identification {
    identify(ch, "test", &IdentifyOptions { known, ..Default::default() }, &s.plant.params()).unwrap()
}

const FITTED: [&str; 4] = ["force_constant_n_per_a", "inductance_h", "stiffness_n_per_m", "damping_n_s_per_m"];

/// Largest |difference| of the fitted parameters of `b` from `a`, in units of what the WAV
/// may move them: 1e-3 of `a`'s 95 % half-width, or the 32-bit float's relative resolution
/// 2^-24 of the value where the interval is narrower than that (the noise-free simulated
/// current pins the inductance to 7e-10 relative, below any WAV sample's precision).
fn shift(a: &Identification, b: &Identification) -> f64 {
    FITTED
        .iter()
        .map(|n| {
            let (pa, pb) = (a.fit.param(n).unwrap(), b.fit.param(n).unwrap());
            let half = 0.5 * (pa.ci95.1 - pa.ci95.0);
            let allowed = (1e-3 * half).max(f64::from(f32::EPSILON) / 2.0 * pa.value.abs());
            println!(
                "  {n:<24} {:.9e} -> {:.9e}: moved {:.2e} of the half-width {:.3e} ({:.2e} relative)",
                pa.value,
                pb.value,
                (pb.value - pa.value).abs() / half,
                half,
                half / pa.value
            );
            (pb.value - pa.value).abs() / allowed
        })
        .fold(0.0, f64::max)
}

fn same_params(a: &Identification, b: &Identification, what: &str) {
    for (pa, pb) in a.fit.params.iter().zip(&b.fit.params) {
        assert_eq!(pa.name, pb.name);
        assert_eq!(pa.value, pb.value, "{what}: {}", pa.name);
        assert_eq!(pa.ci95, pb.ci95, "{what}: {}", pa.name);
    }
}

#[test]
fn csv_wav_and_mcap_of_one_run_give_the_same_parameters() {
    let s = Scenario::reference();
    let ch = record(&s);
    let d = dir("same");
    let mass = Known { mass_kg: Some(72.0), ..Known::default() };
    let reference = ident(&ch, &s, mass);

    // CSV and MCAP carry every f64 to the bit (shortest round-trip printing, serde_json's
    // float_roundtrip): the same channels, so the same parameters, exactly.
    let csv = d.join("r.csv");
    std::fs::write(&csv, to_csv(&ch)).unwrap();
    let from_csv = read_csv(&csv, &Columns::default()).unwrap();
    assert_eq!(from_csv, ch);
    same_params(&reference, &ident(&from_csv, &s, mass), "csv");

    let mcap = d.join("r.mcap");
    write_mcap(&mcap, &ch, &toml::to_string(&s).unwrap()).unwrap();
    let from_mcap = read_mcap(&mcap).unwrap();
    assert_eq!(from_mcap, ch);
    same_params(&reference, &ident(&from_mcap, &s, mass), "mcap");

    // 32-bit float WAV: each sample rounded to 24 significant bits, a relative error of at
    // most 2^-24 = 6e-8. On the payload channel (about 0.1 m/s^2 rms) that is 6e-9 m/s^2
    // against the 1e-3 m/s^2 sensor noise, so the estimate moves by ~1e-5 of its standard
    // deviation; 1e-3 of the 95 % half-width leaves two decades of margin.
    let scales = WavScales {
        coil_v: Some(20.0),
        base_accel_mps2: Some(20.0),
        payload_accel_mps2: Some(20.0),
        coil_a: Some(5.0),
        excitation_v: Some(20.0),
    };
    let wav = d.join("r32.wav");
    let map = write_wav(&wav, &ch, &scales, WavFormat::Float32).unwrap();
    assert_eq!(map, ChannelMap::parse("coil_a=3,excitation_v=4").unwrap());
    let from_wav = read_wav(&wav, &map, &scales).unwrap();
    assert_eq!(from_wav.rate_hz, ch.rate_hz);
    let f32_shift = shift(&reference, &ident(&from_wav, &s, mass));
    println!("float WAV: largest shift {f32_shift:.2e} of the allowance");
    assert!(f32_shift < 1.0, "float WAV moved the fit by {f32_shift} of the allowance");

    // 16-bit WAV of voltage and accelerations only, full scales 20 V and 20 m/s^2: those of
    // the reference's 16-bit DAC (10 V times the amplifier's 2) and 16-bit ADC, so a WAV code
    // is the converter's code and the quantisation adds nothing beyond the f32 rounding of
    // the ADC's scaling (<= 6e-8 relative). The same 1e-3 bound holds; measured below it.
    let mut vy = ch.clone();
    vy.coil_a = None;
    vy.excitation_v = None;
    let mr = Known { mass_kg: Some(72.0), resistance_ohm: Some(3.0), ..Known::default() };
    let reference_vy = ident(&vy, &s, mr);
    let wav16 = d.join("r16.wav");
    let map16 = write_wav(&wav16, &vy, &WavScales::all(20.0), WavFormat::Int16).unwrap();
    let from16 = read_wav(&wav16, &map16, &WavScales::all(20.0)).unwrap();
    let max_code_err =
        from16.payload_accel_mps2.iter().zip(&vy.payload_accel_mps2).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    println!("16-bit WAV: payload off by at most {max_code_err:.2e} m/s^2 (LSB {:.2e})", 40.0 / 65536.0);
    // Less than a tenth of an LSB: the codes are the ADC's.
    assert!(max_code_err < 0.1 * 40.0 / 65536.0, "{max_code_err}");
    let i16_shift = shift(&reference_vy, &ident(&from16, &s, mr));
    println!("16-bit WAV: largest shift {i16_shift:.2e} of the allowance");
    assert!(i16_shift < 1.0, "16-bit WAV moved the fit by {i16_shift} of the allowance");

    // A `havis simulate`/`havis live` style log: `/controller` v and `/plant` x0_ddot,
    // x1_ddot joined on log time give the voltage-and-accelerations record.
    let sim = d.join("sim.mcap");
    let mut w = LogWriter::create(&sim, &toml::to_string(&s).unwrap(), Decimation::Full).unwrap();
    for i in 0..vy.len() {
        let p = PlantSample { x0_ddot: vy.base_accel_mps2[i], x1_ddot: vy.payload_accel_mps2[i], ..Default::default() };
        let c = ControllerSample { v: vy.coil_v[i], ..Default::default() };
        let e = ExcitationSample { kind: "vc", ..Default::default() };
        w.sample(i as u64, sim_time_ns(i as f64 / vy.rate_hz), &p, &c, &e).unwrap();
    }
    w.finish().unwrap();
    let from_sim = read_mcap(&sim).unwrap();
    assert_eq!(from_sim, vy);
    same_params(&reference_vy, &ident(&from_sim, &s, mr), "simulate-style mcap");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn bad_wav_and_mcap_records_are_refused_naming_file_channel_and_range() {
    let d = dir("bad");
    let n = 4000;
    let ch = Channels {
        rate_hz: 2000.0,
        coil_v: (0..n).map(|i| (i as f64 * 0.01).sin()).collect(),
        base_accel_mps2: (0..n).map(|i| 0.1 * (i as f64 * 0.013).cos()).collect(),
        payload_accel_mps2: (0..n).map(|i| 0.1 * (i as f64 * 0.017).sin()).collect(),
        coil_a: None,
        excitation_v: None,
    };
    let wav = d.join("x.wav");
    let file = wav.display().to_string();
    let map = write_wav(&wav, &ch, &WavScales::all(2.0), WavFormat::Int16).unwrap();

    let e = read_wav(&wav, &map, &WavScales::default()).unwrap_err();
    assert!(e.message.contains(&file) && e.message.contains("coil_v") && e.message.contains("--wav-full-scale"), "{e}");
    assert_eq!(e.column.as_deref(), Some("coil_v"));

    let e = read_wav(&wav, &ChannelMap::parse("coil_a=7").unwrap(), &WavScales::all(2.0)).unwrap_err();
    assert!(e.message.contains("channel 7 (coil_a)") && e.message.contains("3 channel(s), 0-2"), "{e}");

    // A channel at digital full scale is clipped.
    let mut clipped = ch.clone();
    clipped.payload_accel_mps2[100] = 2.0;
    write_wav(&wav, &clipped, &WavScales::all(2.0), WavFormat::Int16).unwrap();
    let e = read_wav(&wav, &map, &WavScales::all(2.0)).unwrap_err();
    assert!(e.message.contains("channel 2 (payload_accel_mps2)") && e.message.contains("clipped"), "{e}");

    assert!(ChannelMap::parse("coil_v=1").unwrap_err().message.contains("both channel 1"));
    assert!(WavScales::parse("coil_v=-1").unwrap_err().message.contains("> 0"));
    assert_eq!(WavScales::parse("3").unwrap(), WavScales::all(3.0));

    // MCAP: a log without the record's topics, and one with a lost sample.
    let s = Scenario::reference();
    let toml_text = toml::to_string(&s).unwrap();
    let empty = d.join("empty.mcap");
    LogWriter::create(&empty, &toml_text, Decimation::Full).unwrap().finish().unwrap();
    let e = read_mcap(&empty).unwrap_err();
    assert!(e.message.contains("/identify") && e.message.contains("no messages"), "{e}");

    let gap = d.join("gap.mcap");
    let mut w = LogWriter::create(&gap, &toml_text, Decimation::Full).unwrap();
    for i in (0..n).filter(|i| *i != 1234) {
        let t = sim_time_ns(i as f64 / 2000.0);
        w.write_plant(
            t,
            &PlantSample { x0_ddot: ch.base_accel_mps2[i], x1_ddot: ch.payload_accel_mps2[i], ..Default::default() },
        )
        .unwrap();
        w.write_controller(t, &ControllerSample { v: ch.coil_v[i], ..Default::default() }).unwrap();
    }
    w.finish().unwrap();
    let e = read_mcap(&gap).unwrap_err();
    assert!(e.message.contains(&gap.display().to_string()) && e.message.contains("lost sample"), "{e}");

    // A log decimated to 1 kHz of a 2 kHz scenario.
    let dec = d.join("dec.mcap");
    let mut w = LogWriter::create(&dec, &toml_text, Decimation::Full).unwrap();
    for i in 0..n {
        let t = sim_time_ns(i as f64 / 1000.0);
        w.write_plant(t, &PlantSample::default()).unwrap();
        w.write_controller(t, &ControllerSample::default()).unwrap();
    }
    w.finish().unwrap();
    let e = read_mcap(&dec).unwrap_err();
    assert!(e.message.contains("decimated") && e.message.contains("2000 Hz"), "{e}");
    let _ = std::fs::remove_dir_all(&d);
}
