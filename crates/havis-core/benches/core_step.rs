//! One plant step (linear exact, nonlinear RK4, 2-DOF rig), one conditioning +
//! linear-controller step, and one whole closed-loop period of the sweep (SIL rig: linear
//! plant, two noisy accelerometers, ADC, DAC; with no controller and with the reference
//! hybrid), at the reference configuration (2 kHz).

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use havis_core::conditioning::ConditionerConfig;
use havis_core::controller::gains::Gains;
use havis_core::controller::linear::LinearLoop;
use havis_core::controller::Controller;
use havis_core::excitation::Excitation;
use havis_core::params::{BaseParams, PlantParams};
use havis_core::plant::{linear::LinearPlant, nonlinear::NonlinearPlant, rig::RigPlant, Plant};

fn plant_steps(c: &mut Criterion) {
    let p = PlantParams::REFERENCE;
    let e = Excitation::reference(10.0);
    let mut lin = LinearPlant::new(&p, 2000.0, e).unwrap();
    c.bench_function("plant_step/linear_1dof", |b| {
        b.iter(|| {
            lin.step(black_box(1.0));
            black_box(lin.outputs().x1_ddot)
        })
    });
    let mut nl = NonlinearPlant::new(&p, 2000.0, e).unwrap();
    c.bench_function("plant_step/nonlinear_rk4x4", |b| {
        b.iter(|| {
            nl.step(black_box(1.0));
            black_box(nl.outputs().x1_ddot)
        })
    });
    let mut rig = RigPlant::new(&p, &BaseParams::REFERENCE, 2000.0, e).unwrap();
    c.bench_function("plant_step/rig_2dof", |b| {
        b.iter(|| {
            rig.step(black_box(1.0));
            black_box(rig.outputs().x1_ddot)
        })
    });
}

fn controller_step(c: &mut Criterion) {
    let coeffs = ConditionerConfig::REFERENCE.coefficients().unwrap();
    let g = Gains { kp: 100.0, kv: 300.0, ka: 5.0, kj: 0.01, kpb: 2000.0, kvb: 20.0, kab: -3.0 };
    let mut l = LinearLoop::new(coeffs, &g, 20.0).unwrap();
    let mut k = 0u32;
    c.bench_function("controller_step/conditioning+linear", |b| {
        b.iter(|| {
            k = k.wrapping_add(1);
            let a = (k % 100) as f32 * 1e-3;
            black_box(l.compute(black_box(a), black_box(-a)).v)
        })
    });
}

/// What a continuous hybrid sweep step costs besides the network: the rig alone (plant,
/// noise, converters, the `Sample`), its sensor read, and the whole period with the hybrid.
fn closed_loop_period(c: &mut Criterion) {
    use havis_core::controller::hybrid_paper::{HybridPaperConfig, ReferenceHybridPaper};
    use havis_core::controller::Uncontrolled;
    use havis_core::sim::{ClosedLoop, SensorConfig, SilRig};
    let p = PlantParams::REFERENCE;
    let rig = || {
        SilRig::new(LinearPlant::new(&p, 2000.0, Excitation::reference(10.0)).unwrap(), SensorConfig::REFERENCE)
            .unwrap()
    };
    let mut r = rig();
    c.bench_function("sil_period/read_adc (plant outputs, 2 normal draws, 2 ADC codes)", |b| {
        b.iter(|| black_box(r.read_adc()))
    });
    let mut cl = ClosedLoop::new(rig(), Uncontrolled);
    c.bench_function("sil_period/uncontrolled (rig + loop)", |b| b.iter(|| black_box(cl.step().dac)));
    let coeffs = ConditionerConfig::REFERENCE.coefficients().unwrap();
    let g = Gains { kv: 1000.0, ka: 10.0, ..Gains::ZERO };
    let cfg = HybridPaperConfig { hybrid_start_s: 0.0, ..HybridPaperConfig::DEFAULT };
    let mut cl = ClosedLoop::new(rig(), ReferenceHybridPaper::new(&cfg, coeffs, &g).unwrap());
    c.bench_function("sil_period/reference hybrid (rig + loop + compute + learn)", |b| {
        b.iter(|| black_box(cl.step().dac))
    });
}

criterion_group!(benches, plant_steps, controller_step, closed_loop_period);
criterion_main!(benches);
