//! A small gang of worker threads for stepping many [`mhs_des::env::Env`]s at once
//! (the Python `VecEnv`): each thread (the caller is thread 0) has a home
//! range of a job's chunks, which it claims from the front; a thread out of
//! work steals the others' chunks from the back. Idle workers wait actively
//! (spin, then yield) briefly before they sleep, so back-to-back steps pay
//! no thread wake-up.
//!
//! Why home ranges: a plant's engine lives in the cache of the core that
//! stepped it last. When every thread claimed chunks from one shared
//! counter, which thread got a plant changed from step to step, and a plant
//! stepped on the other core cost about 0.8 µs more (measured at 16 plants:
//! 1.9 µs of CPU per plant step instead of 1.1); with fixed halves it stays
//! near 1.1 µs. Stealing from the back keeps that property where the halves
//! finish unevenly: only the last few chunks move.
//!
//! Why not rayon: a `VecEnv` step is short (about 1.1 µs per plant, so
//! 70 µs for 64 plants), and `ThreadPool::install` parks the calling thread
//! and wakes pool threads on every call; those hand-offs (a futex wake and a
//! reschedule each way) cost as much as the second thread saved. Here the
//! caller works too, and a worker that the OS has not scheduled (a busy
//! machine) simply has its home range stolen: the caller does the work, so
//! a gang is never much slower than one thread.
//!
//! Cost of [`Gang::run`]: the chunks' work, plus per call one store per
//! thread and a compare-and-swap per chunk; a condvar notify only when
//! workers have gone to sleep (after [`SPIN`] without work).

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

/// Bits of a home word ([`Shared::homes`]) below the epoch: the range's
/// next chunk from the front (16 bits) and its end (16 bits).
const EPOCH_SHIFT: u32 = 32;

/// The most chunks a job may have (chunk indices fit 16 bits).
pub const MAX_CHUNKS: usize = u16::MAX as usize;

/// A job: called once per chunk, with the chunk's index.
type Job = dyn Fn(usize) + Sync;

/// A job reference with its lifetime erased, so 'static threads can hold it.
#[derive(Clone, Copy)]
struct JobRef(&'static Job);

/// The current job as workers read it.
#[derive(Clone, Copy)]
struct Posted {
    /// The job's epoch, as the home words hold it (32 bits).
    epoch: u64,
    job: JobRef,
    chunks: usize,
}

/// A home word on a cache line of its own: its owner claims from it all the
/// time, and a neighbour's claims must not steal that line.
#[repr(align(128))]
struct Home(AtomicU64);

struct Shared {
    /// The current job's number; workers start when it changes.
    epoch: AtomicU64,
    /// Per thread (the caller first), its home chunks not yet claimed:
    /// `epoch << 32 | front << 16 | end`, i.e. chunks `front..end` of job
    /// `epoch`. The owner claims `front`, others `end - 1`. The epoch keeps
    /// a thread late for one job from claiming chunks of the next (32 bits:
    /// it would have to sleep through 4 billion jobs between a load and its
    /// compare-and-swap).
    homes: Box<[Home]>,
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
    /// Claims a chunk of home range `h` of job `epoch`, the first one left
    /// (`front`, for the owner) or the last one (for a thief), if any.
    fn claim(&self, h: usize, epoch: u64, front: bool) -> Option<usize> {
        let word = &self.homes[h].0;
        let mut cur = word.load(Ordering::Acquire);
        loop {
            let (lo, end) = ((cur >> 16) & 0xffff, cur & 0xffff);
            if cur >> EPOCH_SHIFT != epoch || lo >= end {
                return None;
            }
            let (next, k) = if front {
                (cur + (1 << 16), lo)
            } else {
                (cur - 1, end - 1)
            };
            match word.compare_exchange_weak(cur, next, Ordering::AcqRel, Ordering::Acquire) {
                Ok(_) => return Some(k as usize),
                Err(now) => cur = now,
            }
        }
    }

    /// Runs chunks of `p` until none is left, as thread `me`: its own home
    /// range from the front, then the others' from the back. Returns a
    /// panic of the caller's own chunks (workers record theirs in
    /// `panicked`).
    fn work(&self, p: Posted, me: usize) -> Option<Box<dyn std::any::Any + Send>> {
        let mut caught = None;
        let t = self.homes.len();
        for d in 0..t {
            let h = (me + d) % t;
            while let Some(k) = self.claim(h, p.epoch, d == 0) {
                if let Err(e) = catch_unwind(AssertUnwindSafe(|| (p.job.0)(k))) {
                    if me == 0 {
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
        let threads = threads.max(2);
        let shared = Arc::new(Shared {
            epoch: AtomicU64::new(0),
            homes: (0..threads).map(|_| Home(AtomicU64::new(0))).collect(),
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
        for i in 1..threads {
            let s = Arc::clone(&gang.shared);
            // On error, dropping `gang` stops the workers already started.
            let h = std::thread::Builder::new()
                .name(format!("mhs-vecenv-{i}"))
                .spawn(move || worker(&s, i))?;
            gang.workers.push(h);
        }
        Ok(gang)
    }

    /// Threads in the gang, the caller included.
    pub fn threads(&self) -> usize {
        self.workers.len() + 1
    }

    /// Runs `job(k)` once for every chunk `k` in `0..ends[t - 1]` (at most
    /// [`MAX_CHUNKS`]), on the calling thread and the workers, and returns
    /// when all are done. Thread `j` (the caller is 0) starts with chunks
    /// `ends[j - 1]..ends[j]` (from 0 for the caller), so a job that gives
    /// each thread the same data every call keeps that data in the thread's
    /// cache. `ends` has one entry per thread ([`Gang::threads`]),
    /// ascending. A panic in any chunk is resumed here once every chunk has
    /// finished.
    pub fn run<'a>(&mut self, ends: &[usize], job: &'a (dyn Fn(usize) + Sync + 'a)) {
        let s = &*self.shared;
        let t = s.homes.len();
        assert_eq!(ends.len(), t, "one home range per thread");
        let last = ends[t - 1].min(MAX_CHUNKS);
        self.epoch = (self.epoch + 1) & 0xffff_ffff;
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
            chunks: last,
        };
        s.completed.store(0, Ordering::Relaxed);
        s.panicked.store(false, Ordering::Relaxed);
        let mut start = 0;
        for (j, h) in s.homes.iter().enumerate() {
            let end = ends[j].clamp(start, last);
            let word = p.epoch << EPOCH_SHIFT | (start as u64) << 16 | end as u64;
            h.0.store(word, Ordering::Release);
            start = end;
        }
        *lock(&s.posted) = Some(p);
        {
            // Publishing under the sleepers' lock means a worker either sees
            // the new epoch before it waits or is waiting when we notify.
            let sleepers = lock(&s.sleepers);
            s.epoch.store(p.epoch, Ordering::Release);
            if *sleepers > 0 {
                s.wake.notify_all();
            }
        }
        let mine = s.work(p, 0);
        self.wait_done(last);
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

/// Worker `me`'s loop: wait for a new epoch, claim and run chunks.
fn worker(s: &Shared, me: usize) {
    let mut seen = 0u64;
    loop {
        let t0 = Instant::now();
        let mut spins = 0u32;
        loop {
            if s.stop.load(Ordering::Acquire) {
                return;
            }
            let e = s.epoch.load(Ordering::Acquire);
            if e != seen {
                seen = e;
                break;
            }
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(16) && t0.elapsed() > SPIN {
                let mut sleepers = lock(&s.sleepers);
                *sleepers += 1;
                while s.epoch.load(Ordering::Acquire) == seen && !s.stop.load(Ordering::Acquire) {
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
            s.work(p, me);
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
            // Uneven home ranges, some empty.
            g.run(&[(round % 3).min(chunks / 2), chunks / 2, chunks], &|k| {
                hits[k].fetch_add(1, Ordering::Relaxed);
            });
        }
        let total: usize = hits.iter().map(|h| h.load(Ordering::Relaxed)).sum();
        assert_eq!(total, (0..2000).map(|r| 1 + r % 16).sum::<usize>());
    }

    #[test]
    fn a_thread_takes_another_ones_chunks_from_the_back() {
        // Chunk 1 (the worker's first) waits for chunk 2 (its last): only
        // the caller, taking it from the back of the worker's range, can
        // run it.
        let mut g = Gang::new(2).unwrap();
        for _ in 0..50 {
            let last_done = AtomicBool::new(false);
            let stuck = AtomicBool::new(false);
            g.run(&[1, 3], &|k| match k {
                1 => {
                    let t0 = Instant::now();
                    while !last_done.load(Ordering::Acquire) {
                        if t0.elapsed() > Duration::from_secs(10) {
                            stuck.store(true, Ordering::Relaxed);
                            return;
                        }
                        std::hint::spin_loop();
                    }
                }
                2 => last_done.store(true, Ordering::Release),
                _ => {}
            });
            assert!(!stuck.load(Ordering::Relaxed));
        }
    }

    #[test]
    fn a_panicking_chunk_is_resumed_after_all_finish_and_the_gang_goes_on() {
        let mut g = Gang::new(2).unwrap();
        let ran = AtomicUsize::new(0);
        for bad in [0, 5] {
            let r = catch_unwind(AssertUnwindSafe(|| {
                g.run(&[4, 8], &|k| {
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
        g.run(&[1, 4], &|_| {
            after.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(after.load(Ordering::Relaxed), 4);
    }
}
