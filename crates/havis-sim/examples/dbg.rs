use havis_core::analysis::digital::{DigitalLoop, LoopPlant};
use havis_core::conditioning::ConditionerConfig;
use havis_core::params::{PlantParams, BaseParams};
fn main() {
    let cfg = ConditionerConfig::REFERENCE;
    let c = cfg.coefficients().unwrap();
    for plant in [LoopPlant::OneDof(PlantParams::REFERENCE), LoopPlant::Rig(PlantParams::REFERENCE, BaseParams::REFERENCE)] {
        let t = havis_sim::tuning::tune(&plant, &cfg, 10.0, 20.0).unwrap();
        println!("{:?}", t);
        let l = DigitalLoop::new(&plant, &c, &t.gains).unwrap();
        let p2 = match plant { LoopPlant::OneDof(p) => LoopPlant::OneDof(p.drifted()), LoopPlant::Rig(p,b) => LoopPlant::Rig(p.drifted(), b) };
        let ld = DigitalLoop::new(&p2, &c, &t.gains).unwrap();
        println!("drifted stable {:?}", ld.stability());
        for f in [0.5, 1.0, 2.0, 3.0, 5.5, 8.0, 10.0, 12.0, 20.0, 30.0, 50.0] {
            println!("{f:5}: lin {:.3} fel {:.3} | drifted lin {:.3} fel {:.3}", l.transmissibility(f), l.learned_limit(f), ld.transmissibility(f), ld.learned_limit(f));
        }
    }
}
