//! Controller benchmarks: one step of each algorithm (target ≤ 2 µs for the proposed one) and the
//! whole 20 s paper scenario of each, plant included (target ≥ 200× faster than real time, so
//! ≤ 100 ms). `cargo bench -p ehps-control --bench controllers`
#![allow(missing_docs)] // criterion_group! generates undocumented items

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use ehps_algorithms::study::{run, StudySetup};
use ehps_algorithms::{AnyController, ControlInput, ControllerConfig, Internals};
use ehps_plant_model::PlantParams;
use ehps_protocol::AlgorithmId;

fn bench_steps(c: &mut Criterion) {
    let mut group = c.benchmark_group("step");
    for a in AlgorithmId::ALL {
        let mut controller = AnyController::new(a, &ControllerConfig::default(), &PlantParams::default(), 1)
            .unwrap_or_else(|e| panic!("default configuration is valid: {e}"));
        let reference = ehps_algorithms::scenario::ReferenceSpec::default();
        let mut k = 0u64;
        group.bench_function(a.name(), |b| {
            b.iter(|| {
                // A plausible moving state so every branch (valves, networks) is exercised.
                k += 1;
                let t = (k % 200_000) as f64 * 1e-4;
                let r = reference.at(t);
                let input = ControlInput { x_m: r.x_m - 2e-4, p1_pa: 30.0e5, p2_pa: 55.0e5, reference: r };
                black_box(controller.step(black_box(&input), 1e-4).u_v())
            })
        });
    }
    group.finish();
}

fn bench_runs(c: &mut Criterion) {
    let mut group = c.benchmark_group("paper_run_20s");
    group.sample_size(10);
    let setup = StudySetup::paper();
    for a in AlgorithmId::ALL {
        group.bench_function(a.name(), |b| {
            b.iter(|| black_box(run(a, &setup, |_| {}, |_| {}).unwrap_or_else(|e| panic!("{e}"))))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_steps, bench_runs);
criterion_main!(benches);
