use havis_core::analysis::{abs, lockin::LockIn};
use havis_sim::config::{Mode, PlantVariant, Scenario};
use havis_sim::setup::{AnyController, Setup};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let f0: f64 = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(20.0);
    let f1: f64 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(50.0);
    let lr: f64 = args.get(3).map(|s| s.parse().unwrap()).unwrap_or(0.02);
    let mut scn = Scenario::reference();
    scn.controller.network.learning_rate = lr;
    scn.controller.network.weight_leak_per_s = args.get(4).map(|s| s.parse().unwrap()).unwrap_or(0.5);
    let setup = Setup::new(&scn).unwrap();
    let mut cl = setup.closed_loop(Mode::Hybrid, PlantVariant::Nominal, setup.excitation(f0)).unwrap();
    let mut f = f0;
    let mut first = true;
    while f <= f1 + 1e-9 {
        if !first { cl.step_excitation(setup.excitation(f), |_| {}); }
        first = false;
        cl.run(10000, |_| {});
        let (mut l0, mut l1) = (LockIn::new(f, 2000.0), LockIn::new(f, 2000.0));
        let mut vl = 0.0; let mut vn = 0.0;
        cl.run(4000, |s| { l0.push(s.plant.x0); l1.push(s.plant.x1); vl += (s.control.v_l as f64).powi(2); vn += (s.control.v_n as f64).powi(2); });
        let (mw1, mw2, sat) = if let AnyController::Hybrid(h) = &cl.controller {
            let w = h.network().weights();
            let mw1 = w.w1.iter().flatten().fold(0.0f32, |a, x| a.max(x.abs()));
            let mw2 = w.w2.iter().fold(0.0f32, |a, x| a.max(x.abs()));
            (mw1, mw2, 0)
        } else { (0.0, 0.0, 0) };
        println!("{f:5.1} T={:.4} vl={:.3} vn={:.3} |w1|max={mw1:.2} |w2|max={mw2:.2} {sat}", abs(l1.amplitude())/abs(l0.amplitude()), (vl/4000.0f64).sqrt(), (vn/4000.0f64).sqrt());
        f += 0.5;
    }
}
