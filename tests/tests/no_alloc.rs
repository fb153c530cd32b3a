//! The control loop allocates nothing per period: plant and controller nodes with the runner on
//! the in-process bus, a counting global allocator, allocations counted over 5000 periods after a
//! warm-up of 1000.
#![allow(clippy::unwrap_used)]
// The one unsafe code of the project: a counting allocator needs `unsafe impl GlobalAlloc`.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use ehps_algorithms::node::{ControlStep, ControllerNode, ControllerNodeConfig};
use ehps_algorithms::scenario::ReferenceSpec;
use ehps_algorithms::ControllerConfig;
use ehps_bus::{run_pair, InProcessBus};
use ehps_plant_model::node::{PlantNode, PlantNodeConfig};
use ehps_plant_model::{Model, Plant, PlantParams};
use ehps_protocol::{AlgorithmId, NodeEvent};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn the_loop_allocates_nothing_per_period() {
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    for algorithm in [AlgorithmId::Pid, AlgorithmId::Proposed] {
        let bus = InProcessBus::new(1024);
        let (mut p_tx, mut c_tx) = (bus.endpoint(), bus.endpoint());
        let plant = Plant::new(Model::new(PlantParams::default()).unwrap());
        let mut plant =
            PlantNode::new(plant, PlantNodeConfig { lockstep: true, ..PlantNodeConfig::default() }).unwrap();
        let config = ControllerNodeConfig {
            duration_s: Some(7.0),
            arm: true,
            lockstep: true,
            ..ControllerNodeConfig::default()
        };
        let mut ctrl = ControllerNode::new(
            algorithm,
            &ControllerConfig::default(),
            &PlantParams::default(),
            ReferenceSpec::default(),
            config,
            1,
        )
        .unwrap();
        let at = [1000u64, 6000];
        let mut marks = [0u64; 2];
        let mut steps = 0u64;
        let on_event = |event: NodeEvent<ControlStep>| {
            if let NodeEvent::Step(_) = event {
                steps += 1;
                for i in 0..2 {
                    if steps == at[i] && marks[i] == 0 {
                        marks[i] = ALLOCATIONS.load(Ordering::Relaxed);
                    }
                }
            }
        };
        runtime.block_on(async {
            let (c, p) =
                run_pair((&mut ctrl, &mut c_tx, on_event), (&mut plant, &mut p_tx, |_| {}), std::future::pending())
                    .await;
            p.unwrap();
            c.unwrap();
        });
        assert!(marks[0] > 0 && marks[1] > 0, "{marks:?}");
        let per_5000 = marks[1] - marks[0];
        assert_eq!(per_5000, 0, "{algorithm:?}: {per_5000} allocations over 5000 periods");
    }
}
