//! The event queue: at most one pending event per *source*, popped in
//! (tick, source index) order.
//!
//! Source indices are laid out in the canonical order of the engine's phase 1
//! (goods, orders, points, junctions, segment heads, retries), so popping by
//! (tick, source) *is* the canonical order and no sequence number is needed.
//!
//! Two interchangeable implementations:
//! - [`QueueKind::Heap`]: `priority-queue`'s indexed binary heap (with the Fx
//!   hasher for the integer keys), items = sources, priority = Reverse(tick,
//!   source). Simple and general.
//! - [`QueueKind::Wheel`] (default): a calendar wheel of 4096 one-tick slots,
//!   each slot a bitset of sources, with a summary bitset of non-empty slots;
//!   events further than 4096 ticks ahead go to a `priority-queue` heap and are
//!   moved in when their tick comes. Scheduling and popping are a
//!   few bit operations, and bit order gives the canonical order for free.
//!   On three_loop it makes an hour about twice as fast as the heap alone
//!   (see `benches/engine.rs`); both give identical results (tested).
//!
//! Costs on the wheel: [`EventQueue::schedule_min`] one checked read of the
//! source's tick and two bit sets; [`EventQueue::pop_now`] a look at the
//! current slot's word of each 64 sources (one or two on the shipped plants)
//! and a trailing-zero count; [`EventQueue::next_tick`] a scan of the summary
//! words from the current slot (one word when the next event is near);
//! [`EventQueue::advance_to`] O(1) unless far-future events come due.

use crate::model::plant::Tick;
use priority_queue::PriorityQueue;
use rustc_hash::FxBuildHasher;
use std::cmp::Reverse;

const NOT_SCHEDULED: Tick = Tick::MAX;
const SRC_BITS: u32 = 24;
const SLOTS: usize = 4096;

/// Which implementation an engine uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum QueueKind {
    /// Calendar wheel with a heap for the far future.
    #[default]
    Wheel,
    /// `priority-queue` heap only.
    Heap,
}

type Heap = PriorityQueue<u32, Reverse<u64>, FxBuildHasher>;

fn key(tick: Tick, src: u32) -> Reverse<u64> {
    Reverse(((tick as u64) << SRC_BITS) | src as u64)
}

fn key_tick(k: u64) -> Tick {
    (k >> SRC_BITS) as Tick
}

/// One pending event per source, popped in (tick, source) order.
#[derive(Clone)]
pub struct EventQueue {
    kind: QueueKind,
    /// How far ahead an event goes to the wheel rather than the heap:
    /// `SLOTS` on the wheel, 0 with [`QueueKind::Heap`] (everything to the
    /// heap), so that one comparison picks the place.
    window: u64,
    sched: Vec<Tick>,
    heap: Heap,
    /// Tick of the heap's earliest event (`NOT_SCHEDULED` if none), kept so
    /// that the per-tick questions need not look into the heap.
    heap_min: Tick,
    // Wheel state. `rows[w][slot]` bit b: source 64 w + b is due at the tick
    // of `slot`; word-major with fixed-size rows so that a slot index, masked
    // to the wheel's size, needs no bounds check, and the rows in one
    // allocation so that reaching one is a single offset.
    rows: Box<[[u64; SLOTS]]>,
    summary: Box<[u64; SLOTS / 64]>,
    in_heap: Vec<bool>,
    cur: Tick,
    /// Sources with an event pending.
    len: usize,
}

impl EventQueue {
    /// A queue for `sources` sources, starting at tick 0.
    pub fn new(sources: usize, kind: QueueKind) -> EventQueue {
        assert!(sources < (1 << SRC_BITS), "too many event sources");
        let words = sources.div_ceil(64).max(1);
        EventQueue {
            kind,
            window: if kind == QueueKind::Wheel {
                SLOTS as u64
            } else {
                0
            },
            sched: vec![NOT_SCHEDULED; sources],
            heap: Heap::with_capacity_and_hasher(sources, FxBuildHasher),
            heap_min: NOT_SCHEDULED,
            rows: if kind == QueueKind::Wheel {
                vec![[0; SLOTS]; words].into_boxed_slice()
            } else {
                Box::new([])
            },
            summary: Box::new([0; SLOTS / 64]),
            in_heap: vec![false; sources],
            cur: 0,
            len: 0,
        }
    }

    /// The tick `src` is scheduled at, if any.
    pub fn scheduled(&self, src: u32) -> Option<Tick> {
        let t = self.sched[src as usize];
        (t != NOT_SCHEDULED).then_some(t)
    }

    /// How many sources have an event pending. O(1).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no source has an event pending. O(1).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Schedules `src` at `tick`, or keeps its earlier event. Returns true if
    /// `src` had nothing scheduled before.
    ///
    /// Cost: two bit sets on the wheel (an event less than 4096 ticks ahead,
    /// nearly all); O(log n) for the far future or with [`QueueKind::Heap`].
    #[inline(always)]
    pub fn schedule_min(&mut self, src: u32, tick: Tick) -> bool {
        let old = self.sched[src as usize];
        if tick >= old {
            return false;
        }
        self.sched[src as usize] = tick;
        if old == NOT_SCHEDULED {
            self.len += 1;
        } else {
            self.unlink(src, old);
        }
        debug_assert!(tick >= self.cur);
        if ((tick - self.cur) as u64) < self.window {
            self.link_wheel(src, tick);
        } else {
            self.link_heap(src, tick);
        }
        old == NOT_SCHEDULED
    }

    #[inline(always)]
    fn link_wheel(&mut self, src: u32, tick: Tick) {
        let slot = tick as usize & (SLOTS - 1);
        debug_assert!((src as usize / 64) < self.rows.len());
        // SAFETY: `src` indexed `sched` (checked) in `schedule_min`, or came
        // from the heap, which holds only such sources; `rows` has a word
        // for every 64 of `sched`'s sources.
        let row = unsafe { self.rows.get_unchecked_mut(src as usize / 64) };
        row[slot] |= 1 << (src % 64);
        self.summary[slot / 64] |= 1 << (slot % 64);
    }

    #[cold]
    fn link_heap(&mut self, src: u32, tick: Tick) {
        if self.kind == QueueKind::Wheel {
            self.in_heap[src as usize] = true;
        }
        self.heap.push(src, key(tick, src));
        self.heap_min = self.heap_min.min(tick);
    }

    fn heap_changed(&mut self) {
        self.heap_min = self
            .heap
            .peek()
            .map_or(NOT_SCHEDULED, |(_, Reverse(k))| key_tick(*k));
    }

    /// Removes `src`'s pending event, if any. Returns whether it had one.
    /// Cost: two bit clears on the wheel, O(log n) in the heap.
    pub(crate) fn cancel(&mut self, src: u32) -> bool {
        let old = self.sched[src as usize];
        if old == NOT_SCHEDULED {
            return false;
        }
        self.unlink(src, old);
        self.sched[src as usize] = NOT_SCHEDULED;
        self.len -= 1;
        true
    }

    #[cold]
    fn unlink(&mut self, src: u32, tick: Tick) {
        if self.kind == QueueKind::Heap || self.in_heap[src as usize] {
            self.in_heap[src as usize] = false;
            self.heap.remove(&src);
            self.heap_changed();
        } else {
            let slot = tick as usize & (SLOTS - 1);
            self.rows[src as usize / 64][slot] &= !(1 << (src % 64));
            self.clear_summary_if_empty(slot);
        }
    }

    fn clear_summary_if_empty(&mut self, slot: usize) {
        if self.rows.iter().all(|r| r[slot] == 0) {
            self.summary[slot / 64] &= !(1 << (slot % 64));
        }
    }

    /// The earliest scheduled tick, if any. Cost: a scan of the wheel's
    /// summary from the current slot (one word when the next event is near).
    #[inline]
    pub fn next_tick(&self) -> Option<Tick> {
        let heap_min = (self.heap_min != NOT_SCHEDULED).then_some(self.heap_min);
        match self.kind {
            QueueKind::Heap => heap_min,
            QueueKind::Wheel => {
                let wheel = self.next_wheel_tick();
                match (wheel, heap_min) {
                    (Some(a), Some(b)) => Some(a.min(b)),
                    (a, b) => a.or(b),
                }
            }
        }
    }

    fn next_wheel_tick(&self) -> Option<Tick> {
        let start = self.cur as usize & (SLOTS - 1);
        let nwords = SLOTS / 64;
        let first = start / 64;
        // The first word, from `start` on; then the others, wrapping around;
        // then the first word's bits before `start` (the far end of the window).
        let mut w = self.summary[first] & (!0u64 << (start % 64));
        // Popping leaves the current slot's summary bit set until a pop
        // finds the slot empty; skip it if it is.
        if w & 1 << (start % 64) != 0 && self.rows.iter().all(|r| r[start] == 0) {
            w &= !(1 << (start % 64));
        }
        if w != 0 {
            return Some(self.cur + (first * 64 + w.trailing_zeros() as usize - start) as Tick);
        }
        for i in 1..=nwords {
            let wi = (first + i) % nwords;
            let mut w = self.summary[wi];
            if i == nwords {
                w &= !(!0u64 << (start % 64));
            }
            if w != 0 {
                let slot = wi * 64 + w.trailing_zeros() as usize;
                let dist = (slot + SLOTS - start) % SLOTS;
                return Some(self.cur + dist as Tick);
            }
        }
        None
    }

    /// Moves the clock to `tick` (no event may be pending before it). O(1)
    /// unless far-future events come due.
    #[inline]
    pub fn advance_to(&mut self, tick: Tick) {
        debug_assert!(tick >= self.cur);
        self.cur = tick;
        if self.heap_min == tick && self.kind == QueueKind::Wheel {
            // Far-future events whose tick has come join the wheel's slot so
            // that they pop in canonical order with the others.
            while let Some((&src, &Reverse(k))) = self.heap.peek() {
                if key_tick(k) != tick {
                    break;
                }
                self.heap.pop();
                self.in_heap[src as usize] = false;
                self.link_wheel(src, tick);
            }
            self.heap_changed();
        }
    }

    /// Pops the lowest source scheduled at the current tick.
    ///
    /// Cost on the wheel: a look at the current slot's word of each 64
    /// sources and a trailing-zero count; O(log n) with [`QueueKind::Heap`].
    #[inline(always)]
    pub fn pop_now(&mut self) -> Option<u32> {
        let slot = self.cur as usize & (SLOTS - 1);
        // With `QueueKind::Heap` there are no rows: straight to the heap.
        let src = if let Some(wi) = self.rows.iter().position(|r| r[slot] != 0) {
            let word = &mut self.rows[wi][slot];
            let w = *word;
            *word = w & (w - 1);
            (wi * 64) as u32 + w.trailing_zeros()
        } else if self.kind == QueueKind::Heap {
            if self.heap_min != self.cur {
                return None;
            }
            let (src, _) = self.heap.pop()?;
            self.heap_changed();
            src
        } else {
            // The slot is done. (Clearing its summary bit here rather than at
            // its last event keeps a hard-to-predict branch off every pop.)
            self.summary[slot / 64] &= !(1u64 << (slot % 64));
            return None;
        };
        debug_assert!((src as usize) < self.sched.len());
        // SAFETY: a source is in the wheel or the heap only after indexing
        // `sched` (checked) in `schedule_min`.
        unsafe { *self.sched.get_unchecked_mut(src as usize) = NOT_SCHEDULED };
        self.len -= 1;
        Some(src)
    }
}
