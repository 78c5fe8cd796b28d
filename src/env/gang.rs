//! A small gang of worker threads for stepping many [`super::Env`]s at once
//! (the Python `VecEnv`): a job is cut into chunks that the calling thread
//! and the workers claim from one counter, and idle workers wait actively
//! (spin, then yield) briefly before they sleep, so back-to-back steps pay
//! no thread wake-up.
//!
//! Why not rayon: a `VecEnv` step is short (about 1.5 µs per plant, so
//! 100 µs for 64 plants), and `ThreadPool::install` parks the calling thread
//! and wakes pool threads on every call; those hand-offs (a futex wake and a
//! reschedule each way) cost as much as the second thread saved. Here the
//! caller works too, and because chunks are claimed rather than assigned, a
//! worker that the OS has not scheduled (a busy machine) simply gets no
//! chunk: the caller does the work, so a gang is never much slower than one
//! thread.
//!
//! Cost of [`Gang::run`]: the chunks' work, plus per call one store and a
//! compare-and-swap per chunk; a condvar notify only when workers have gone
//! to sleep (after [`SPIN`] without work).

use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long an idle worker waits actively before it sleeps: longer than the
/// Python work between two steps of a tight loop (10-20 µs), short enough
/// not to hold a shared core for long once the steps stop.
pub const SPIN: Duration = Duration::from_micros(60);

/// Pure spinning (no yield) for this long first: a core that nothing else
/// wants answers fastest that way.
const HOT_SPIN: Duration = Duration::from_micros(3);

/// One round of active waiting begun at `t0`: a pause instruction while
/// young, then a yield, so that on a busy machine the core goes to whoever
/// can use it (our own caller included) instead of to spinning.
fn pause(t0: Instant, spins: u32) {
    if spins < 64 || t0.elapsed() < HOT_SPIN {
        std::hint::spin_loop();
    } else {
        std::thread::yield_now();
    }
}

/// How long the caller spins for chunks that workers still run before it
/// sleeps (a worker preempted mid-chunk can take a scheduler slice).
const WAIT_SPIN: Duration = Duration::from_micros(100);

/// Bits of [`Shared::claim`] holding the next chunk index; the rest hold
/// the job's epoch, so a worker late for one job cannot claim chunks of the
/// next.
const IDX_BITS: u32 = 24;

/// The most chunks a job may have.
pub const MAX_CHUNKS: usize = (1 << IDX_BITS) - 1;

/// A job: called once per chunk, with the chunk's index.
type Job = dyn Fn(usize) + Sync;

/// A job reference with its lifetime erased, so 'static threads can hold it.
#[derive(Clone, Copy)]
struct JobRef(&'static Job);

/// The current job as workers read it.
#[derive(Clone, Copy)]
struct Posted {
    epoch: u64,
    job: JobRef,
    chunks: usize,
}

struct Shared {
    /// `epoch << IDX_BITS | next chunk to claim`.
    claim: AtomicU64,
    /// The job of the current epoch (None between jobs).
    posted: Mutex<Option<Posted>>,
    /// Chunks of the current job finished (by anyone).
    completed: AtomicUsize,
    /// A worker's chunk panicked.
    panicked: AtomicBool,
    /// The gang is being dropped.
    stop: AtomicBool,
    /// Workers asleep (waiting on `wake`), counted under this lock.
    sleepers: Mutex<usize>,
    wake: Condvar,
    /// The caller is asleep waiting for the last chunks.
    caller_asleep: Mutex<bool>,
    done: Condvar,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // The locks guard plain values, valid whatever a panicking holder did.
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

impl Shared {
    /// Claims the next chunk of job `epoch`, if any is left.
    fn next_chunk(&self, epoch: u64, chunks: usize) -> Option<usize> {
        let mut cur = self.claim.load(Ordering::Acquire);
        loop {
            let idx = (cur & MAX_CHUNKS as u64) as usize;
            if cur >> IDX_BITS != epoch || idx >= chunks {
                return None;
            }
            match self.claim.compare_exchange_weak(
                cur,
                cur + 1,
                Ordering::AcqRel,
                Ordering::Acquire,
            ) {
                Ok(_) => return Some(idx),
                Err(now) => cur = now,
            }
        }
    }

    /// Runs claimed chunks of `p` until none is left; returns a panic of
    /// the caller's own chunks (workers record theirs in `panicked`).
    fn work(&self, p: Posted, caller: bool) -> Option<Box<dyn std::any::Any + Send>> {
        let mut caught = None;
        while let Some(k) = self.next_chunk(p.epoch, p.chunks) {
            if let Err(e) = catch_unwind(AssertUnwindSafe(|| (p.job.0)(k))) {
                if caller {
                    caught.get_or_insert(e);
                } else {
                    self.panicked.store(true, Ordering::Release);
                }
            }
            if self.completed.fetch_add(1, Ordering::AcqRel) + 1 == p.chunks {
                let asleep = lock(&self.caller_asleep);
                if *asleep {
                    self.done.notify_one();
                }
            }
        }
        caught
    }
}

/// A gang of worker threads plus the calling thread.
pub struct Gang {
    shared: Arc<Shared>,
    workers: Vec<JoinHandle<()>>,
    epoch: u64,
}

impl Gang {
    /// A gang of `threads` threads (at least 2), the caller included.
    pub fn new(threads: usize) -> std::io::Result<Gang> {
        let shared = Arc::new(Shared {
            claim: AtomicU64::new(0),
            posted: Mutex::new(None),
            completed: AtomicUsize::new(0),
            panicked: AtomicBool::new(false),
            stop: AtomicBool::new(false),
            sleepers: Mutex::new(0),
            wake: Condvar::new(),
            caller_asleep: Mutex::new(false),
            done: Condvar::new(),
        });
        let mut gang = Gang {
            shared,
            workers: Vec::new(),
            epoch: 0,
        };
        for i in 1..threads.max(2) {
            let s = Arc::clone(&gang.shared);
            // On error, dropping `gang` stops the workers already started.
            let h = std::thread::Builder::new()
                .name(format!("mhs-vecenv-{i}"))
                .spawn(move || worker(&s))?;
            gang.workers.push(h);
        }
        Ok(gang)
    }

    /// Threads in the gang, the caller included.
    pub fn threads(&self) -> usize {
        self.workers.len() + 1
    }

    /// Runs `job(k)` once for every chunk `k` in `0..chunks` (at most
    /// [`MAX_CHUNKS`]), on the calling thread and the workers, and returns
    /// when all are done. A panic in any chunk is resumed here once every
    /// chunk has finished.
    pub fn run<'a>(&mut self, chunks: usize, job: &'a (dyn Fn(usize) + Sync + 'a)) {
        let chunks = chunks.min(MAX_CHUNKS);
        let s = &*self.shared;
        self.epoch = (self.epoch + 1) & (u64::MAX >> IDX_BITS);
        // SAFETY: workers call the job only for chunks they claim with this
        // epoch, and this function returns (or unwinds) only after every
        // chunk is completed and the job is unposted; a worker reading the
        // job later sees another epoch and claims nothing. So `job`
        // outlives every call.
        let erased: &'static Job =
            unsafe { std::mem::transmute::<&'a (dyn Fn(usize) + Sync + 'a), &'static Job>(job) };
        let p = Posted {
            epoch: self.epoch,
            job: JobRef(erased),
            chunks,
        };
        s.completed.store(0, Ordering::Relaxed);
        s.panicked.store(false, Ordering::Relaxed);
        *lock(&s.posted) = Some(p);
        {
            // Publishing under the sleepers' lock means a worker either sees
            // the new epoch before it waits or is waiting when we notify.
            let sleepers = lock(&s.sleepers);
            s.claim.store(p.epoch << IDX_BITS, Ordering::Release);
            if *sleepers > 0 {
                s.wake.notify_all();
            }
        }
        let mine = s.work(p, true);
        self.wait_done(chunks);
        *lock(&s.posted) = None;
        if let Some(e) = mine {
            resume_unwind(e);
        }
        if s.panicked.load(Ordering::Acquire) {
            panic!("a chunk run by a gang worker panicked");
        }
    }

    fn wait_done(&self, chunks: usize) {
        let s = &*self.shared;
        let t0 = Instant::now();
        let mut spins = 0u32;
        while s.completed.load(Ordering::Acquire) < chunks {
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(16) && t0.elapsed() > WAIT_SPIN {
                let mut asleep = lock(&s.caller_asleep);
                *asleep = true;
                while s.completed.load(Ordering::Acquire) < chunks {
                    asleep = s.done.wait(asleep).unwrap_or_else(PoisonError::into_inner);
                }
                *asleep = false;
                return;
            }
            pause(t0, spins);
        }
    }
}

impl Drop for Gang {
    fn drop(&mut self) {
        let s = &*self.shared;
        {
            let _g = lock(&s.sleepers);
            s.stop.store(true, Ordering::Release);
            s.wake.notify_all();
        }
        for h in self.workers.drain(..) {
            // A worker catches its chunks' panics, so join has nothing to say.
            let _ = h.join();
        }
    }
}

/// A worker's loop: wait for a new epoch, claim and run chunks.
fn worker(s: &Shared) {
    let mut seen = 0u64;
    loop {
        let t0 = Instant::now();
        let mut spins = 0u32;
        loop {
            if s.stop.load(Ordering::Acquire) {
                return;
            }
            let e = s.claim.load(Ordering::Acquire) >> IDX_BITS;
            if e != seen {
                seen = e;
                break;
            }
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(16) && t0.elapsed() > SPIN {
                let mut sleepers = lock(&s.sleepers);
                *sleepers += 1;
                while s.claim.load(Ordering::Acquire) >> IDX_BITS == seen
                    && !s.stop.load(Ordering::Acquire)
                {
                    sleepers = s
                        .wake
                        .wait(sleepers)
                        .unwrap_or_else(PoisonError::into_inner);
                }
                *sleepers -= 1;
            } else {
                pause(t0, spins);
            }
        }
        let posted = *lock(&s.posted);
        if let Some(p) = posted {
            // A stale job (p.epoch != seen) has no chunk left to claim.
            s.work(p, false);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_chunk_runs_once_per_job() {
        let mut g = Gang::new(3).unwrap();
        let hits: Vec<AtomicUsize> = (0..16).map(|_| AtomicUsize::new(0)).collect();
        for round in 0..2000 {
            if round % 200 == 0 {
                // Let the workers fall asleep now and then.
                std::thread::sleep(SPIN * 3);
            }
            let chunks = 1 + round % 16;
            g.run(chunks, &|k| {
                hits[k].fetch_add(1, Ordering::Relaxed);
            });
        }
        let total: usize = hits.iter().map(|h| h.load(Ordering::Relaxed)).sum();
        assert_eq!(total, (0..2000).map(|r| 1 + r % 16).sum::<usize>());
    }

    #[test]
    fn a_panicking_chunk_is_resumed_after_all_finish_and_the_gang_goes_on() {
        let mut g = Gang::new(2).unwrap();
        let ran = AtomicUsize::new(0);
        for bad in [0, 5] {
            let r = catch_unwind(AssertUnwindSafe(|| {
                g.run(8, &|k| {
                    ran.fetch_add(1, Ordering::Relaxed);
                    if k == bad {
                        panic!("chunk {k}");
                    }
                })
            }));
            assert!(r.is_err());
        }
        assert_eq!(ran.load(Ordering::Relaxed), 16);
        let after = AtomicUsize::new(0);
        g.run(4, &|_| {
            after.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(after.load(Ordering::Relaxed), 4);
    }
}
