use super::*;

/// Both halves run, each on its own thread, and their results come back.
#[test]
fn both_halves_run_on_two_threads() {
    let helper = Helper::new().unwrap();
    let here = std::thread::current().id();
    let (a, b) = helper.join(
        || (std::thread::current().id(), 1),
        || (std::thread::current().id(), 2),
    );
    assert_eq!((a.0, a.1, b.1), (here, 1, 2));
    assert_ne!(b.0, here, "the second half ran on the helper");
}

/// The halves borrow disjoint parts of one array mutably, join after join,
/// and every write of the helper is seen after its join.
#[test]
fn borrowed_halves_are_written_before_join_returns() {
    let helper = Helper::new().unwrap();
    let mut v = vec![0u64; 10_000];
    for round in 1..=1_000u64 {
        let (lo, hi) = v.split_at_mut(5_000);
        let (s, t) = helper.join(
            || {
                lo.iter_mut().for_each(|x| *x += round);
                lo.iter().sum::<u64>()
            },
            || {
                hi.iter_mut().for_each(|x| *x += 2 * round);
                hi.iter().sum::<u64>()
            },
        );
        let tri = round * (round + 1) / 2;
        assert_eq!((s, t), (5_000 * tri, 10_000 * tri));
    }
    assert!(v[..5_000].iter().all(|&x| x == 500_500));
    assert!(v[5_000..].iter().all(|&x| x == 1_001_000));
}

/// A helper that has parked (no task for longer than it spins) wakes for
/// the next one.
#[test]
fn a_parked_helper_wakes_for_the_next_task() {
    let helper = Helper::new().unwrap();
    for _ in 0..3 {
        std::thread::sleep(SPIN * 3);
        let (_, b) = helper.join(|| (), || 7);
        assert_eq!(b, 7);
    }
}

/// A panic of the helper's half reaches the caller after the other half
/// ended, and the helper keeps serving.
#[test]
fn a_panic_on_the_helper_is_resumed_by_the_caller() {
    let helper = Helper::new().unwrap();
    let mut ran_here = false;
    let caught = catch_unwind(AssertUnwindSafe(|| {
        helper.join(|| ran_here = true, || -> () { panic!("the helper's half") })
    }));
    let panic = caught.expect_err("the panic is resumed");
    assert_eq!(panic.downcast_ref::<&str>(), Some(&"the helper's half"));
    assert!(ran_here);
    assert_eq!(helper.join(|| 1, || 2), (1, 2));
}

/// A panic of the caller's half waits for the helper's half, which
/// borrows the caller's frame, before it unwinds past it.
#[test]
fn a_panic_here_waits_for_the_helpers_half() {
    let helper = Helper::new().unwrap();
    let done = AtomicBool::new(false);
    let caught = catch_unwind(AssertUnwindSafe(|| {
        helper.join(
            || -> () { panic!("the caller's half") },
            || {
                std::thread::sleep(Duration::from_millis(50));
                done.store(true, Ordering::SeqCst);
            },
        )
    }));
    assert!(caught.is_err());
    assert!(done.load(Ordering::SeqCst), "the helper's half ended first");
    assert_eq!(helper.join(|| 3, || 4), (3, 4));
}

/// A `join` inside a `join`'s own half runs both its halves inline (it
/// cannot post while the helper holds the outer task) and the outer join
/// still ends.
#[test]
fn a_join_inside_a_join_runs_inline() {
    let helper = Helper::new().unwrap();
    let here = std::thread::current().id();
    let ((inner_a, inner_b), outer) = helper.join(
        || {
            helper.join(
                || std::thread::current().id(),
                || std::thread::current().id(),
            )
        },
        || 5,
    );
    assert_eq!((inner_a, inner_b, outer), (here, here, 5));
    assert_eq!(helper.join(|| 1, || 2), (1, 2));
}

/// A resting helper parks at once and wakes for the next task.
#[test]
fn a_resting_helper_wakes_for_the_next_task() {
    let helper = Helper::new().unwrap();
    for k in 0..3 {
        helper.rest();
        std::thread::sleep(Duration::from_millis(1));
        assert_eq!(helper.join(|| k, || k + 1), (k, k + 1));
    }
}
