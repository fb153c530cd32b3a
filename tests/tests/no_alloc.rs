//! The control loop allocates nothing per period: plant and controller nodes with the runner on
//! the in-process bus, a counting global allocator, allocations counted over 5000 periods after a
//! warm-up of 1000; and the controller as CiA 402 master of the emulated rig (DBC-mapped
//! sensors), its own calls counted over 5000 periods (the emulator is a test device and is not
//! counted). Counts are per thread, so the two tests do not see each other.
#![allow(clippy::unwrap_used)]
// The one unsafe code of the project: a counting allocator needs `unsafe impl GlobalAlloc`.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use ehps_algorithms::node::{ControlStep, ControllerNode, ControllerNodeConfig};
use ehps_algorithms::scenario::ReferenceSpec;
use ehps_algorithms::ControllerConfig;
use ehps_bus::{run_pair, InProcessBus};
use ehps_plant_model::node::{PlantNode, PlantNodeConfig};
use ehps_plant_model::{Model, Plant, PlantParams};
use ehps_protocol::{AlgorithmId, NodeEvent};

struct Counting;

thread_local! {
    // const-initialised: reading it from the allocator never allocates
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

fn count() {
    // `try_with`: a thread being torn down has no slot left, and that is not a period
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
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
                        marks[i] = allocations();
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

#[test]
fn the_cia402_master_allocates_nothing_per_period() {
    use ehps_algorithms::node::{ControllerIo, DriveSpec};
    use ehps_canopen::{DriveConfig, EmulatedDrive};
    use ehps_plant_model::canopen_rig::CanopenRigNode;
    use ehps_protocol::{CanFrame, Node};
    use ehps_sensor_map::SensorMap;

    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let map = SensorMap::load(&root.join("config/sensor-map-rig.toml")).unwrap();
    let drive = DriveConfig::default();
    let emulated = EmulatedDrive::new(drive.node_id, drive.velocity_units_per_rad_s).unwrap();
    let plant = Plant::new(Model::new(PlantParams::default()).unwrap());
    let mut rig = CanopenRigNode::new(plant, PlantNodeConfig::default(), emulated, &map).unwrap();
    let config = ControllerNodeConfig { arm: true, ..ControllerNodeConfig::default() };
    let io = ControllerIo { sensors: map, drive: DriveSpec::Cia402(drive) };
    let mut ctrl = ControllerNode::with_io(
        AlgorithmId::Proposed,
        &ControllerConfig::default(),
        &PlantParams::default(),
        ReferenceSpec::default(),
        config,
        1,
        io,
    )
    .unwrap();
    // a virtual clock; frames cross at once; buffers reused, as the runner's are
    let (mut now, mut steps, mut counted) = (0u64, 0u64, 0u64);
    let (mut out, mut to_rig, mut to_ctrl) = (Vec::with_capacity(64), Vec::with_capacity(64), Vec::with_capacity(64));
    let step_ctrl = |ctrl: &mut ControllerNode,
                     f: &dyn Fn(&mut ControllerNode, &mut Vec<CanFrame>),
                     out: &mut Vec<CanFrame>,
                     steps: &mut u64| {
        let before = allocations();
        f(ctrl, out);
        while let Some(e) = ctrl.poll_event() {
            *steps += u64::from(matches!(e, NodeEvent::Step(_)));
        }
        allocations() - before
    };
    while steps < 6000 && now < 20_000_000 {
        let t_ctrl = ctrl.next_deadline_us().unwrap_or(u64::MAX);
        let t_rig = rig.next_deadline_us().unwrap_or(u64::MAX);
        now = now.max(t_ctrl.min(t_rig));
        if t_ctrl <= now {
            let n = step_ctrl(&mut ctrl, &|c, o| c.on_timer(now, o), &mut out, &mut steps);
            counted += if steps >= 1000 { n } else { 0 };
            to_rig.append(&mut out);
        }
        if t_rig <= now {
            rig.on_timer(now, &mut to_ctrl);
        }
        while !to_rig.is_empty() || !to_ctrl.is_empty() {
            for f in to_rig.drain(..) {
                rig.on_frame(now, &f, &mut to_ctrl);
            }
            while rig.poll_event().is_some() {}
            let frames: Vec<CanFrame> = std::mem::take(&mut to_ctrl);
            for f in &frames {
                let n = step_ctrl(&mut ctrl, &|c, o| c.on_frame(now, f, o), &mut out, &mut steps);
                counted += if steps >= 1000 { n } else { 0 };
                to_rig.append(&mut out);
            }
        }
    }
    assert_eq!(steps, 6000, "armed and stepping once per SYNC");
    assert_eq!(counted, 0, "{counted} allocations in the controller over 5000 periods");
}
