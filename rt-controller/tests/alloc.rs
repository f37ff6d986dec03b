//! After warm-up a tick allocates nothing: 10,000 mock ticks (in a trot) under a counting
//! global allocator.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator and only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller's layout is passed on unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `alloc` above with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: as for alloc and dealloc.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn ticks_do_not_allocate_after_warm_up() {
    let (mut rt, _clock) = common::runtime(Box::new(|i| Some(1000 + (i % 3) * 700)));
    // Warm up into the trot (settle is 10 ticks).
    for _ in 0..100 {
        rt.tick().unwrap();
    }
    assert_eq!(rt.bus().last_telemetry.trial_phase, 2, "in the trot");
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for _ in 0..10_000 {
        rt.tick().unwrap();
    }
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    assert_eq!(after - before, 0, "allocations in 10,000 ticks");
    assert_eq!(rt.stats().ticks, 10_100);
}
