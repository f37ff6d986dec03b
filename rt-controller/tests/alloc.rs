//! After warm-up the loop's thread allocates nothing: 10,000 mock ticks with the product's bus
//! (the iceoryx2 worker), logging on, a telemetry subscriber that joins in the middle, and
//! trials that start and end inside the window. Only the loop's thread is counted: the worker
//! thread allocates (connections, log lines) by design.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

use iceoryx2::prelude::*;
use rt_controller::ipc::WorkerBus;
use rt_controller::mock::{MockClock, MockLink};
use rt_controller::runtime::{Bus, Pacing, Runtime, RuntimeConfig};
use slimdog_protocol::shm::{ServiceKind, Telemetry, TrialPlan, open_service};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static COUNTED: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if COUNTED.with(Cell::get) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards to the system allocator and only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: the caller's layout is passed on unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `alloc` above with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: as for alloc and dealloc.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// A bus that hands out plans from a fixed array, then forwards to the worker bus.
struct Planned {
    inner: WorkerBus,
    plans: [Option<TrialPlan>; 8],
    next: usize,
}

impl Bus for Planned {
    fn poll_plan(&mut self) -> Option<TrialPlan> {
        let p = self.plans.get_mut(self.next).and_then(Option::take);
        if p.is_some() {
            self.next += 1;
        }
        p
    }
    fn publish_telemetry(&mut self, sample: &Telemetry) {
        self.inner.publish_telemetry(sample)
    }
    fn publish_summary(&mut self, s: &slimdog_protocol::shm::EpisodeSummary) {
        self.inner.publish_summary(s)
    }
    fn event(&mut self, e: rt_controller::runtime::Event) {
        self.inner.event(e)
    }
    fn termination_requested(&mut self) -> bool {
        self.inner.termination_requested()
    }
}

#[test]
fn the_loop_thread_does_not_allocate_after_warm_up_with_the_real_bus() {
    slimdog_config::logging::init();
    let instance = format!("alloc-{}", std::process::id());
    let (robot, exp) = common::configs();
    let (clock, handle) = MockClock::new();
    let mut link = MockLink::new(handle, Box::new(|i| Some(1000 + (i % 3) * 700)));
    link.gauge_raw = robot.gauge.offset_counts as i32 + 5 * robot.gauge.counts_per_newton as i32;
    let mut plans = [None; 8];
    // Trial 0 warms up; trials 1..=5 (1 s each with settle and rest) start and end in the
    // window of 10,000 ticks (50 s).
    for (i, p) in plans.iter_mut().enumerate().take(6) {
        *p = Some(TrialPlan {
            trial: i as u32,
            ..common::plan(i as u32, 1.0)
        });
    }
    let bus = Planned {
        inner: WorkerBus::open(&instance).unwrap(),
        plans,
        next: 0,
    };
    let cfg = RuntimeConfig::new(&robot, &exp);
    let mut rt = Runtime::new(
        &robot,
        cfg,
        clock,
        link.into_device(),
        bus,
        Pacing::Realtime,
    )
    .unwrap();
    rt.start().unwrap();
    // Warm up through the soft start (the servos woken in the rest pose leg by leg and raised to
    // standing)
    // and trial 0 (settle 10 ticks, trot 200, rest 10) into trial 1.
    let soft = rt_controller::law::SoftStart::new(&robot);
    let warm_up = 300 + 3 * soft.leg_interval_ticks + soft.hold_ticks + soft.ramp_ticks;
    for _ in 0..warm_up {
        rt.tick().unwrap();
    }
    assert_eq!(rt.stats().trials, 1);
    let mut late = None;
    COUNTED.with(|c| c.set(true));
    for k in 0..10_000 {
        if k == 3000 {
            // A subscriber joins late (its connection is set up by the worker, not the loop).
            COUNTED.with(|c| c.set(false));
            let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
            let sub = open_service::<Telemetry>(&node, &instance, ServiceKind::Telemetry)
                .unwrap()
                .subscriber_builder()
                .create()
                .unwrap();
            late = Some((sub, node));
            COUNTED.with(|c| c.set(true));
        }
        rt.tick().unwrap();
    }
    COUNTED.with(|c| c.set(false));
    let allocations = ALLOCATIONS.load(Ordering::Relaxed);
    assert_eq!(
        allocations, 0,
        "allocations on the loop's thread in 10,000 ticks"
    );
    assert_eq!(rt.stats().ticks, warm_up + 10_000);
    assert_eq!(
        rt.stats().trials,
        6,
        "trials 1..=5 started and ended in the window"
    );
    drop(late);
    let counts = rt.bus_mut().inner.close();
    assert_eq!(counts.summaries_dropped + counts.summary_failures, 0);
    assert_eq!(counts.events_dropped, 0);
}
