//! The primitive's per-tick step allocates nothing (a counting global allocator proves it).

use ccp::dmp::{Dmp, DmpParams, Integrator, Kernels};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    // Per thread, so that the test harness's own threads cannot disturb the count.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn count() -> usize {
    ALLOCATIONS.with(|c| c.get())
}

fn bump() {
    ALLOCATIONS.with(|c| c.set(c.get() + 1));
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        bump();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn the_counter_sees_allocations() {
    let before = count();
    let v = std::hint::black_box(vec![1u8; 10]);
    assert!(count() > before, "{v:?}");
}

#[test]
fn dmp_step_does_not_allocate() {
    let n = 25;
    let w: Vec<f64> = (0..n).map(|i| (i as f64).sin()).collect();
    let dmp = Dmp::new(
        DmpParams::default(),
        Kernels::paper(n, 2.0).unwrap(),
        w,
        0.1,
        0.1,
        1.1,
    )
    .unwrap();
    let mut it = Integrator::new(dmp, 0.001).unwrap();
    it.step(); // the first step may set up the cached discretisation
    let before = count();
    let mut acc = 0.0;
    for k in 0..5000 {
        acc += it.step().y;
        acc += it.step_coupled(0.01 * k as f64, -0.02).dy;
    }
    it.reset();
    acc += it.state().ddy;
    let after = count();
    assert!(acc.is_finite());
    assert_eq!(after - before, 0, "allocations during 10 000 steps");
    // Changing the step size recomputes the discretisation, still without allocating.
    let before = count();
    it.step_by(0.01);
    it.step_by(0.002);
    assert_eq!(count() - before, 0, "allocations on a Δt change");
}
