//! One network step (forward + back-propagation + update) and one hybrid control period.
//!
//! FLOPs per network step, counted from the layer sizes (I inputs, H hidden units; a
//! multiply or an add is one FLOP; comparisons of the clamps and `tanhf` not counted, the
//! latter reported as H calls):
//! - forward: H dot products of I plus bias (2 I each), the finite-check sum (1 each), the
//!   output dot product plus bias (2 H), the check (1): `2 I H + 3 H + 1`;
//! - backward + update: `g_j = w2 (1 - h^2)` (3 H), `sum h^2`, `sum g^2` (4 H), `x . x`
//!   (2 I), `||phi||^2` and `k` (5), then per hidden unit `k g_j` (1), the row update
//!   `w += kg x` (2 I), `w2 += k h` (2), `b1 += kg` (1): `2 I H + 11 H + 2 I + 5`;
//! - total `4 I H + 14 H + 2 I + 6`: 4 850 at 70 x 16, 18 654 at 140 x 32.
//!
//! Run: `cargo bench -p havis-core --bench nn_step -- --warm-up-time 1 --measurement-time 3`.

use criterion::{criterion_group, Criterion};
use havis_core::conditioning::ConditionerConfig;
use havis_core::controller::gains::Gains;
use havis_core::controller::hybrid_paper::{HybridPaperConfig, ReferenceHybridPaper};
use havis_core::controller::Controller;
use havis_core::nn::{DelayLine, Mlp, MlpLimits};
use std::hint::black_box;

const fn flops(i: usize, h: usize) -> usize {
    4 * i * h + 14 * h + 2 * i + 6
}

fn input<const N: usize>(k: usize) -> [f32; N] {
    core::array::from_fn(|i| libm::sinf(0.37 * (i + k) as f32))
}

fn bench_size<const I: usize, const H: usize, const TAPS: usize>(c: &mut Criterion) {
    let limits = MlpLimits::new(32.0, 20.0).unwrap();
    let name = format!("{I}x{H} ({} FLOP)", flops(I, H));
    let mut g = c.benchmark_group(name);

    // The spec'd API: forward(&x) copies x into the network's cache, backward_update uses it.
    let mut net = Mlp::<I, H>::seeded(1, limits);
    let xs: Vec<[f32; I]> = (0..64).map(input).collect();
    let mut k = 0usize;
    g.bench_function("mlp forward+backward (cached input)", |b| {
        b.iter(|| {
            let x = &xs[k & 63];
            k += 1;
            let y = net.forward(black_box(x));
            let e = 0.1 * x[0] - 0.01 * y;
            net.backward_update(e, 0.02).ok();
            black_box(y)
        })
    });

    // Delay-line paths at the same size: push 7 signals then (a) borrow the mirrored ring's
    // window, no copy, or (b) copy the window into an array first.
    let mut net = Mlp::<I, H>::seeded(1, limits);
    let mut dl = DelayLine::<7, TAPS>::new();
    let sig: Vec<[f32; 7]> = (0..64).map(input).collect();
    g.bench_function("push+mlp step, borrowed window", |b| {
        b.iter(|| {
            let s = &sig[k & 63];
            k += 1;
            dl.push(black_box(s));
            let x = dl.window_array::<I>().unwrap();
            let y = net.forward_borrowed(x);
            net.backward_update_with(x, 0.1 * s[0] - 0.01 * y, 0.02).ok();
            black_box(y)
        })
    });
    let mut net = Mlp::<I, H>::seeded(1, limits);
    let mut buf = [0.0f32; I];
    g.bench_function("push+mlp step, copied window", |b| {
        b.iter(|| {
            let s = &sig[k & 63];
            k += 1;
            dl.push(black_box(s));
            dl.fill(&mut buf);
            let y = net.forward(&buf);
            net.backward_update(0.1 * s[0] - 0.01 * y, 0.02).ok();
            black_box(y)
        })
    });
    g.finish();
}

fn bench_hybrid(c: &mut Criterion) {
    let coeffs = ConditionerConfig::REFERENCE.coefficients().unwrap();
    let gains = Gains { kp: 0.0, kv: 150.0, ka: 2.0, kj: 0.0, kpb: 0.0, kvb: 0.0, kab: 0.0 };
    let cfg = HybridPaperConfig { hybrid_start_s: 0.0, ..HybridPaperConfig::DEFAULT };
    let mut h = ReferenceHybridPaper::new(&cfg, coeffs, &gains).unwrap();
    let acc: Vec<[f32; 2]> = (0..2000)
        .map(|k| {
            let a = 0.5 * libm::sinf(2.0 * core::f32::consts::PI * 10.0 * k as f32 / 2000.0);
            [a, 0.3 * a]
        })
        .collect();
    let mut k = 0usize;
    c.bench_function("hybrid 10 taps x 7, 16 hidden: compute+learn", |b| {
        b.iter(|| {
            let a = &acc[k % 2000];
            k += 1;
            let o = h.compute(black_box(a[0]), black_box(a[1]));
            h.learn();
            black_box(o)
        })
    });
}

fn benches(c: &mut Criterion) {
    bench_size::<70, 16, 10>(c);
    bench_size::<140, 32, 20>(c);
    bench_hybrid(c);
}

/// Best batch of `batches` x `per` calls, ns per call: on a shared machine the fastest batch
/// is the one least disturbed by other work (criterion's mean and median are not).
fn best_ns(batches: usize, per: usize, mut f: impl FnMut()) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..batches {
        let t = std::time::Instant::now();
        for _ in 0..per {
            f();
        }
        best = best.min(t.elapsed().as_nanos() as f64 / per as f64);
    }
    best
}

/// The network step's figures (CHANGELOG.md's benchmark tables) as best-of-batches (printed before criterion's).
fn best_of_batches() {
    let limits = MlpLimits::new(32.0, 20.0).unwrap();
    fn net_step<const I: usize, const H: usize>(limits: MlpLimits, blocks: usize) -> f64 {
        let mut net = Mlp::<I, H>::seeded(1, limits).with_update_blocks(blocks).unwrap();
        let xs: Vec<[f32; I]> = (0..64).map(input).collect();
        let mut k = 0usize;
        best_ns(40, 5000, || {
            let x = &xs[k & 63];
            k += 1;
            let y = net.forward(black_box(x));
            net.backward_update(0.1 * x[0] - 0.01 * y, 0.02).ok();
            black_box(y);
        })
    }
    let blocks = HybridPaperConfig::DEFAULT.update_blocks;
    let a = net_step::<70, 16>(limits, 1);
    let a8 = net_step::<70, 16>(limits, blocks);
    let b = net_step::<140, 32>(limits, 1);
    let b8 = net_step::<140, 32>(limits, blocks);
    let coeffs = ConditionerConfig::REFERENCE.coefficients().unwrap();
    let gains = Gains { kp: 0.0, kv: 150.0, ka: 2.0, kj: 0.0, kpb: 0.0, kvb: 0.0, kab: 0.0 };
    let cfg = HybridPaperConfig { hybrid_start_s: 0.0, ..HybridPaperConfig::DEFAULT };
    let mut h = ReferenceHybridPaper::new(&cfg, coeffs, &gains).unwrap();
    let mut k = 0usize;
    let c = best_ns(40, 5000, || {
        let a = 0.5 * libm::sinf(2.0 * core::f32::consts::PI * 10.0 * (k % 2000) as f32 / 2000.0);
        k += 1;
        let o = h.compute(black_box(a), black_box(0.3 * a));
        h.learn();
        black_box(o);
    });
    println!(
        "best of 40 batches: network 70x16 step {a:.0} ns ({a8:.0} ns with {blocks} update blocks), 140x32 {b:.0} ns ({b8:.0} ns), hybrid period (incl. one sinf) {c:.0} ns; AVX2 copy: {}",
        havis_core::nn::ops::uses_avx2()
    );
}

criterion_group!(nn, benches);

fn main() {
    best_of_batches();
    nn();
    Criterion::default().configure_from_args().final_summary();
}
