//! Plant benchmarks: one RK4 step (issue 12 asks ≤ 100 ns; the README's "What bounds the step"
//! says why it is not), 20 s of simulated time open loop, and the latency of the libm and divider
//! operations whose chains bound the step.
//! `cargo bench -p ehps-plant --bench plant`
#![allow(missing_docs)] // criterion_group! generates undocumented items

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use ehps_plant_model::{Model, Plant, PlantParams, DEFAULT_STEP_S};

fn model() -> Model {
    Model::new(PlantParams::default()).unwrap_or_else(|e| panic!("default parameters are valid: {e}"))
}

fn bench_step(c: &mut Criterion) {
    let mut plant = Plant::new(model());
    let mut k = 0u64;
    c.bench_function("plant/rk4_step", |b| {
        b.iter(|| {
            // A command that changes sign keeps the piston inside the stroke and the valves busy.
            k += 1;
            let u = if (k / 20_000) % 2 == 0 { 3.0 } else { -3.0 };
            black_box(plant.step(black_box(u), 0.0, DEFAULT_STEP_S))
        })
    });
}

/// The latency floor under the step: a chain of 100 dependent libm `tanh`, `sqrt` or divisions
/// (each after an add, as in the model), per operation. The step's friction chain runs four
/// dependent tanh calls, its orifices four sqrt → sqrt → division chains, one per RK4 stage; the
/// tanh calls are slow only where |v/v_s| < 22 (`tanh_chain` against `tanh_chain_saturated`).
fn bench_latency_floor(c: &mut Criterion) {
    const CHAIN: usize = 100;
    let mut group = c.benchmark_group("floor");
    group.throughput(criterion::Throughput::Elements(CHAIN as u64));
    group.bench_function("tanh_chain", |b| {
        b.iter(|| {
            let mut x = black_box(0.3f64);
            for _ in 0..CHAIN {
                x = (x + 0.01).tanh();
            }
            x
        })
    });
    // the same chain where tanh rounds to ±1 (|argument| ≥ 22, as |v| ≥ 22 mm/s gives in the
    // friction): glibc returns without its expm1, so the friction chain is long only near v = 0
    group.bench_function("tanh_chain_saturated", |b| {
        b.iter(|| {
            let mut x = black_box(0.3f64);
            for _ in 0..CHAIN {
                x = (x + 30.0).tanh();
            }
            x
        })
    });
    group.bench_function("sqrt_chain", |b| {
        b.iter(|| {
            let mut x = black_box(2.0f64);
            for _ in 0..CHAIN {
                x = (x + 1.0).sqrt();
            }
            x
        })
    });
    group.bench_function("div_chain", |b| {
        b.iter(|| {
            let mut x = black_box(2.0f64);
            for _ in 0..CHAIN {
                x = 3.0 / (x + 1.0);
            }
            x
        })
    });
    group.finish();
}

fn bench_open_loop_20s(c: &mut Criterion) {
    let steps = (20.0 / DEFAULT_STEP_S) as usize;
    let commands: Vec<f64> =
        (0..steps).map(|i| 5.0 * (std::f64::consts::PI * i as f64 * DEFAULT_STEP_S / 5.0).cos()).collect();
    let mut group = c.benchmark_group("plant");
    group.sample_size(20);
    group.bench_function("open_loop_20s", |b| {
        b.iter(|| {
            let mut plant = Plant::new(model());
            for &u in &commands {
                plant.step(u, 0.0, DEFAULT_STEP_S);
            }
            black_box(plant.state())
        })
    });
    group.finish();
}

criterion_group!(benches, bench_step, bench_open_loop_20s, bench_latency_floor);
criterion_main!(benches);
