//! `act`, `reset` and `restore` perform no heap allocation: a counting global allocator (this
//! test binary only) counts allocations made by the test thread while the flag is on.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use policy_runtime::{Activation, Policy};

struct Counting;

thread_local! {
    // `const` thread-locals need no lazy initialisation or destructor, so the allocator may
    // touch them without allocating itself.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.with(|n| n.set(n.get() + 1));
        }
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.with(|n| n.set(n.get() + 1));
        }
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations made by `f` on this thread.
fn allocations_in(f: impl FnOnce()) -> usize {
    ALLOCATIONS.with(|n| n.set(0));
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCATIONS.with(Cell::get)
}

#[test]
fn the_counter_sees_allocations() {
    // Guards against a counter that never counts.
    let n = allocations_in(|| {
        std::hint::black_box(vec![1u8; 64]);
    });
    assert_eq!(n, 1);
}

#[test]
fn act_reset_and_restore_do_not_allocate() {
    let architectures = [
        common::bench_metadata(),
        common::metadata(10, 2, 0, &[48, 32, 16], Activation::Tanh),
        common::metadata(7, 3, 24, &[40], Activation::Elu),
        common::metadata(5, 2, 16, &[], Activation::Relu),
    ];
    for meta in architectures {
        let mut policy = Policy::from_bytes(&common::file(&meta, 5)).unwrap();
        let observations = common::observations(meta.obs_size, 200, 6);
        let mut action = vec![0.0f32; meta.action_size];
        let snapshot = policy.state().clone();
        let bad_obs = vec![f32::NAN; meta.obs_size];
        let n = allocations_in(|| {
            for (t, obs) in observations.iter().enumerate() {
                policy.act(obs, &mut action).unwrap();
                if t % 50 == 0 {
                    policy.reset();
                }
                if t % 70 == 0 {
                    policy.restore(&snapshot).unwrap();
                }
            }
            // Errors are allocation-free too.
            assert!(policy.act(&bad_obs, &mut action).is_err());
            assert!(policy.act(&observations[0][1..], &mut action).is_err());
        });
        assert_eq!(n, 0, "{meta}: act allocated {n} times");
        assert!(action.iter().all(|v| v.is_finite()));
    }
}
