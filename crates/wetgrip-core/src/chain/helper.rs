//! A second thread for one velocity's steps, so a velocity left running
//! alone uses a lent core every step (issue 15: both cores on the critical
//! path). It is started once, when the velocity first borrows a core, and
//! spins between tasks for up to [`SPIN`] before it parks: handing a task
//! over costs a cache line's round trip between the cores instead of a
//! thread's spawn (about 50 us on this machine's EPYC, a third of the link
//! pass it used to carry). [`Helper::rest`] parks it at once, for a core
//! given back.
//!
//! The tasks borrow the step's arrays, so [`Helper::join`] erases their
//! lifetime and waits for the task's end before it returns, on every path
//! (a panic of either half included): the borrow outlives the task, as in
//! [`std::thread::scope`].

use std::cell::{Cell, UnsafeCell};
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How long the helper spins for the next task before it parks: longer
/// than the gap between two steps' tasks at N = 30,000 (0.5-1.3 ms), so a
/// stepping velocity wakes no sleeping thread but after its rare longer
/// pauses (a report window's close, a table rebuilt).
pub const SPIN: Duration = Duration::from_millis(2);

/// A task as the helper sees it: its lifetime erased (see [`Helper::join`]).
type Task = *mut (dyn FnMut() + Send + 'static);

/// What the stepping thread and the helper share.
struct Shared {
    /// The number of the last task posted.
    posted: AtomicU64,
    /// The number of the last task finished.
    done: AtomicU64,
    /// The helper is parked or about to park (it is unparked on a post).
    sleeping: AtomicBool,
    /// Park now instead of spinning (set by [`Helper::rest`], cleared by a post).
    rest: AtomicBool,
    /// The helper is to end.
    quit: AtomicBool,
    /// The task posted: written before `posted` moves on, read after it
    /// did, by one thread at a time.
    task: UnsafeCell<Option<Task>>,
}

// SAFETY: `task` is written by the one posting thread (`Helper` is
// `!Sync`, and a `join` inside a `join` runs inline, never posts) only
// after `done` showed the last task finished, before the Release store of
// `posted`; the helper takes it only after its Acquire load saw that
// number, and runs it once while the poster runs its own half and then
// waits for `done`.
unsafe impl Sync for Shared {}
// SAFETY: as above; the pointer's target is `Send`.
unsafe impl Send for Shared {}

/// A persistent second thread that runs one half of a [`Helper::join`]
/// while the calling thread runs the other.
pub struct Helper {
    shared: Arc<Shared>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// A `join` is running on this thread (a `join` inside it runs inline).
    /// Also makes `Helper` `!Sync`: one posting thread.
    busy: Cell<bool>,
}

impl std::fmt::Debug for Helper {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Helper")
            .field("posted", &self.shared.posted.load(Ordering::Relaxed))
            .finish()
    }
}

impl Helper {
    /// Starts the helper thread; the error is the operating system's when
    /// it has no thread to give.
    pub fn new() -> std::io::Result<Helper> {
        let shared = Arc::new(Shared {
            posted: AtomicU64::new(0),
            done: AtomicU64::new(0),
            sleeping: AtomicBool::new(false),
            rest: AtomicBool::new(false),
            quit: AtomicBool::new(false),
            task: UnsafeCell::new(None),
        });
        let theirs = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("wetgrip-step-helper".into())
            .spawn(move || serve(&theirs))?;
        Ok(Helper {
            shared,
            thread: Some(thread),
            busy: Cell::new(false),
        })
    }

    /// Runs `here` on this thread and `there` on the helper at the same
    /// time, and returns both results when both have ended. When one
    /// panics, its panic is resumed here after both have ended (`here`'s
    /// when both do). Called inside another `join`'s `here`, it runs both
    /// halves here, one after the other.
    pub fn join<A, B, RA, RB>(&self, here: A, there: B) -> (RA, RB)
    where
        A: FnOnce() -> RA,
        B: FnOnce() -> RB + Send,
        RB: Send,
    {
        if self.busy.replace(true) {
            return (here(), there());
        }
        let _idle = Idle(&self.busy);
        let mut there = Some(there);
        let mut out: Option<std::thread::Result<RB>> = None;
        let mut task = || {
            let f = there.take().expect("a task runs once");
            out = Some(catch_unwind(AssertUnwindSafe(f)));
        };
        let short: *mut (dyn FnMut() + Send + '_) = &mut task;
        // SAFETY: only the lifetime changes. The helper calls the task
        // before it stores this task's number in `done`, and `Finish`
        // waits for that number before this frame (which owns the task and
        // what it borrows) can end, by return or by unwinding.
        let long: Task = unsafe { std::mem::transmute(short) };
        let shared = &*self.shared;
        let number = shared.posted.load(Ordering::Relaxed) + 1;
        shared.rest.store(false, Ordering::Relaxed);
        // SAFETY: the helper has finished the last task (every posting
        // join waited for it) and reads the slot only after seeing `number`.
        unsafe { *shared.task.get() = Some(long) };
        shared.posted.store(number, Ordering::SeqCst);
        let finish = Finish { shared, number };
        if shared.sleeping.load(Ordering::SeqCst) {
            if let Some(t) = &self.thread {
                t.thread().unpark();
            }
        }
        let mine = here();
        // After this wait the helper has made its last use of `task`, so
        // `out` may be read.
        drop(finish);
        match out.expect("the helper ran the task") {
            Ok(theirs) => (mine, theirs),
            Err(panic) => resume_unwind(panic),
        }
    }

    /// Parks the helper now instead of after [`SPIN`] (the next `join`
    /// wakes it): for a core given back to its lender.
    pub fn rest(&self) {
        self.shared.rest.store(true, Ordering::Relaxed);
    }
}

/// Clears `Helper::busy` when a posting `join` ends, by return or unwinding.
struct Idle<'a>(&'a Cell<bool>);

impl Drop for Idle<'_> {
    fn drop(&mut self) {
        self.0.set(false);
    }
}

/// Waits, when dropped, until the helper has finished task `number`.
struct Finish<'a> {
    shared: &'a Shared,
    number: u64,
}

impl Drop for Finish<'_> {
    fn drop(&mut self) {
        let mut spins = 0u32;
        while self.shared.done.load(Ordering::Acquire) < self.number {
            // The helper runs the task now; yield now and then in case the
            // machine has descheduled it.
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(1 << 12) {
                std::thread::yield_now();
            } else {
                std::hint::spin_loop();
            }
        }
    }
}

impl Drop for Helper {
    fn drop(&mut self) {
        self.shared.quit.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            // `serve` catches every panic, so it ends normally.
            let _ = t.join();
        }
    }
}

/// The helper's loop: spin for the next task, park when none came for
/// [`SPIN`] or when told to rest, run each task once and say so in `done`
/// (whatever the task did: a waiting poster is never left spinning).
fn serve(shared: &Shared) {
    let mut seen = 0u64;
    loop {
        let mut since = Instant::now();
        let mut spins = 0u32;
        while shared.posted.load(Ordering::Acquire) == seen {
            if shared.quit.load(Ordering::Acquire) {
                return;
            }
            spins = spins.wrapping_add(1);
            let resting = shared.rest.load(Ordering::Relaxed);
            if !resting && (!spins.is_multiple_of(64) || since.elapsed() < SPIN) {
                std::hint::spin_loop();
                continue;
            }
            // Announce the sleep, then look again: a poster either sees
            // `sleeping` and unparks, or posted before the look (SeqCst on
            // both sides).
            shared.sleeping.store(true, Ordering::SeqCst);
            if shared.posted.load(Ordering::SeqCst) == seen && !shared.quit.load(Ordering::SeqCst) {
                std::thread::park();
            }
            shared.sleeping.store(false, Ordering::SeqCst);
            since = Instant::now();
        }
        seen = shared.posted.load(Ordering::Acquire);
        // SAFETY: the poster wrote the slot before posting `seen` and
        // waits for `done` before it writes again or ends the task.
        let task = unsafe { (*shared.task.get()).take() };
        if let Some(task) = task {
            // SAFETY: the task lives until `done` says `seen` (see `join`).
            // It catches its half's panic; a panic of its own (none is
            // known) is caught here, so `done` still moves on.
            let _ = catch_unwind(AssertUnwindSafe(|| unsafe { (*task)() }));
        }
        shared.done.store(seen, Ordering::Release);
    }
}

#[cfg(test)]
mod tests;
