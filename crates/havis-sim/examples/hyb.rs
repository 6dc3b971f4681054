use havis_core::analysis::digital::LoopPlant;
use havis_core::conditioning::ConditionerConfig;
use havis_core::controller::Controller;
use havis_core::excitation::Excitation;
use havis_core::hybrid::{HybridConfig, ReferenceHybrid};
use havis_core::linear_controller::LinearLoop;
use havis_core::params::PlantParams;
use havis_core::plant::linear::LinearPlant;
use havis_core::sim::{ClosedLoop, SensorConfig, SilRig};

fn run<C: Controller>(c: C, f: f64, phase: f64, secs: f64, label: &str) {
    let mut e = Excitation::reference(f);
    e.phase_rad = phase;
    let plant = LinearPlant::new(&PlantParams::REFERENCE, 2000.0, e).unwrap();
    let mut cl = ClosedLoop::new(SilRig::new(plant, SensorConfig::REFERENCE).unwrap(), c);
    let win = 2000usize;
    let (mut l0, mut l1) = (havis_core::analysis::lockin::LockIn::new(f, 2000.0), havis_core::analysis::lockin::LockIn::new(f, 2000.0));
    let (mut vl, mut vn, mut a1, mut x1, mut x0, mut n, mut dc) = (0.0, 0.0, 0.0, 0.0, 0.0, 0, 0.0);
    let mut line = String::new();
    cl.run((secs * 2000.0) as u64, |s| {
        vl += (s.control.v_l as f64).powi(2);
        vn += (s.control.v_n as f64).powi(2);
        dc += s.control.v_n as f64;
        a1 += s.plant.x1_ddot.powi(2);
        x1 += s.plant.x1.powi(2);
        x0 += s.plant.x0.powi(2);
        l0.push(s.plant.x0); l1.push(s.plant.x1);
        n += 1;
        if n == win {
            let k = win as f64;
            line += &format!("t={:.1} vl={:.3} vn={:.3} dc={:+.2} T={:.3} | ", s.t_s + 0.0005, (vl / k).sqrt(), (vn / k).sqrt(), dc / k, havis_core::analysis::abs(l1.amplitude())/havis_core::analysis::abs(l0.amplitude()));
            l0 = havis_core::analysis::lockin::LockIn::new(f, 2000.0); l1 = havis_core::analysis::lockin::LockIn::new(f, 2000.0);
            let _ = (x1, x0);
            vl = 0.0; vn = 0.0; a1 = 0.0; x1 = 0.0; x0 = 0.0; n = 0; dc = 0.0;
        }
    });
    println!("{label} f={f}:\n  {line}");
    let _ = a1;
}

fn main() {
    let cfg = ConditionerConfig::REFERENCE;
    let plant = LoopPlant::OneDof(PlantParams::REFERENCE);
    let t = havis_sim::tuning::tune(&plant, &cfg, 10.0, 20.0).unwrap();
    let args: Vec<String> = std::env::args().collect();
    let f: f64 = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(10.0);
    let lr: f32 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(0.02);
    let phase: f64 = args.get(3).map(|s| s.parse().unwrap()).unwrap_or(0.0);
    let secs: f64 = args.get(4).map(|s| s.parse().unwrap()).unwrap_or(5.0);
    run(LinearLoop::new(cfg.coefficients().unwrap(), &t.gains, 20.0).unwrap(), f, phase, secs, "linear");
    let hc = HybridConfig { learning_rate: lr, ..HybridConfig::DEFAULT };
    run(ReferenceHybrid::new(&hc, cfg.coefficients().unwrap(), &t.gains).unwrap(), f, phase, secs, "hybrid-full");
    let mut g = t.gains; g.kpb = 0.0; g.kvb = 0.0; g.kab = 0.0;
    run(ReferenceHybrid::new(&hc, cfg.coefficients().unwrap(), &g).unwrap(), f, phase, secs, "hybrid-mass");
}
