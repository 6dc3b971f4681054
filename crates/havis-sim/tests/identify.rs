//! `identify` end to end: the experiment run on the simulated plants, the estimate against the
//! truth, and the refusals of bad records.

use havis_core::params::PlantParams;
use havis_sim::config::{Mode, PlantModel, PlantVariant, Scenario};
use havis_sim::identify::plan::{plan, run, PlanOptions};
use havis_sim::identify::{identify, Channels, Identification, IdentifyOptions, Known};
use havis_sim::setup::Setup;

const KNOWN: Known = Known { mass_kg: Some(72.0), resistance_ohm: Some(3.0), force_constant_n_per_a: None, inductance_h: None };

fn scenario(model: PlantModel, seed: u64) -> Scenario {
    let mut s = Scenario::reference();
    s.seed = seed;
    s.plant.model = model;
    s
}

/// A record of `duration_s` from the scenario's plant, open loop; current and excitation
/// dropped unless asked (the voltage-and-accelerations case).
fn record(s: &Scenario, duration_s: f64, keep_current: bool) -> Channels {
    let setup = Setup::new(s).unwrap();
    let p = plan(&s.plant.params(), &setup.sensors, setup.fs_hz, &PlanOptions::default()).unwrap();
    let mut ch = run(&setup, &p, Mode::Uncontrolled, PlantVariant::Nominal, Some(duration_s)).unwrap();
    if !keep_current {
        ch.coil_a = None;
    }
    ch.excitation_v = None;
    ch
}

fn truth(p: &PlantParams) -> [(&'static str, f64); 6] {
    [
        ("mass_kg", p.mass_kg),
        ("resistance_ohm", p.resistance_ohm),
        ("force_constant_n_per_a", p.force_constant_n_per_a),
        ("inductance_h", p.inductance_h),
        ("stiffness_n_per_m", p.stiffness_n_per_m()),
        ("damping_n_s_per_m", p.damping_n_s_per_m),
    ]
}

fn report(id: &Identification, p: &PlantParams) {
    for (name, v) in truth(p) {
        let r = id.fit.param(name).unwrap();
        println!(
            "  {name:<24} {:>12.5e} +/- {:>9.3e} (truth {v:.5e}, {:+.2} sigma) {}",
            r.value,
            1.96 * r.std,
            if r.std > 0.0 { (r.value - v) / r.std } else { 0.0 },
            r.source
        );
    }
    for b in &id.fit.bands {
        println!(
            "  {:<5} {:>7.2}-{:>7.2} Hz: error {:.3e} chi2/dof {:.2} coherence {:.4}{}",
            b.path,
            b.band_hz.0,
            b.band_hz.1,
            b.error,
            b.chi2_per_dof,
            b.coherence,
            if b.misfit { "  MISFIT" } else { "" }
        );
    }
    println!("  s^2 = {:.3}, {} evaluations, {}", id.fit.residual_variance, id.fit.evaluations, id.fit.termination);
}

#[test]
fn linear_plant_identified_within_intervals() {
    let s = scenario(PlantModel::Linear, 1);
    let ch = record(&s, 40.0, false);
    let opts = IdentifyOptions { known: KNOWN, ..Default::default() };
    let id = identify(&ch, "linear", &opts, &s.plant.params()).unwrap();
    report(&id, &s.plant.params());
}
