//! [`Table`]: the engine's fixed-length state tables, indexed without a
//! bounds check in release builds.
//!
//! Every index the engine uses to reach a segment, point, junction, pallet,
//! ring place or bitset word comes from the plant's own tables (checked
//! against these lengths by [`Table::check_ids`] when a [`super::Sim`] is
//! built) or from the engine's rings, which hold only ids of existing
//! pallets. A table's length is fixed when it is built. So an index is always
//! in range, and checking it again at each of the tens of accesses an event
//! makes is pure cost: about a tenth of an episode's instructions went to
//! those checks and to reloading each `Vec`'s length for them.
//!
//! Debug builds (and so `cargo test` without `--release`) still check every
//! access, with a panic that names the index.

use crate::model::plant::{JunctionId, LoopId, PalletId, PointId, SegmentId};
use std::marker::PhantomData;
use std::ops::{Deref, Index, IndexMut};

/// What indexes a [`Table`]: a typed id of the plant or the engine, or a bare
/// `u32` (ring places, per-kind indices) or `usize` (bitset words).
pub(super) trait TableIndex: Copy + std::fmt::Display {
    /// The index of position `i`.
    fn at(i: usize) -> Self;
    /// The position in the table.
    fn index(self) -> usize;
    /// Whether this is the "no id" sentinel (`u32::MAX`), which
    /// [`Table::check_ids`] lets through.
    fn is_none(self) -> bool;
}

impl TableIndex for u32 {
    #[inline(always)]
    fn at(i: usize) -> u32 {
        i as u32
    }
    #[inline(always)]
    fn index(self) -> usize {
        self as usize
    }
    #[inline(always)]
    fn is_none(self) -> bool {
        self == u32::MAX
    }
}

impl TableIndex for usize {
    #[inline(always)]
    fn at(i: usize) -> usize {
        i
    }
    #[inline(always)]
    fn index(self) -> usize {
        self
    }
    #[inline(always)]
    fn is_none(self) -> bool {
        false
    }
}

macro_rules! id_index {
    ($($id:ty),*) => {$(
        impl TableIndex for $id {
            #[inline(always)]
            fn at(i: usize) -> $id {
                <$id>::at(i)
            }
            #[inline(always)]
            fn index(self) -> usize {
                <$id>::index(self)
            }
            #[inline(always)]
            fn is_none(self) -> bool {
                <$id>::is_none(self)
            }
        }
    )*};
}

id_index!(SegmentId, PointId, JunctionId, LoopId, PalletId);

/// A boxed slice of `T`s indexed by `I` (and only by `I`), with the index
/// checked only in debug builds.
///
/// Private to the engine: only indices that the engine's invariants keep in
/// range (see the module docs) may be used with it.
pub(super) struct Table<T, I = u32>(Box<[T]>, PhantomData<fn(I) -> T>);

impl<T: Clone, I> Clone for Table<T, I> {
    fn clone(&self) -> Self {
        Table(self.0.clone(), PhantomData)
    }
}

impl<T: std::fmt::Debug, I> std::fmt::Debug for Table<T, I> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

impl<T, I: TableIndex> Table<T, I> {
    /// Panics unless every id in `ids` other than "none" indexes this table:
    /// what makes the unchecked accesses sound for ids taken from the plant.
    pub(super) fn check_ids(&self, what: &str, ids: impl IntoIterator<Item = I>) {
        for i in ids {
            assert!(
                i.is_none() || i.index() < self.0.len(),
                "{what} id {i} out of range (table of {})",
                self.0.len()
            );
        }
    }

    /// Every entry with its id, in order.
    pub(super) fn enumerate(&self) -> impl Iterator<Item = (I, &T)> {
        self.0.iter().enumerate().map(|(i, x)| (I::at(i), x))
    }
}

impl<T, I> From<Vec<T>> for Table<T, I> {
    fn from(v: Vec<T>) -> Table<T, I> {
        Table(v.into_boxed_slice(), PhantomData)
    }
}

impl<T, I> Deref for Table<T, I> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        &self.0
    }
}

impl<T, I: TableIndex> Index<I> for Table<T, I> {
    type Output = T;
    #[inline(always)]
    fn index(&self, i: I) -> &T {
        let i = i.index();
        debug_assert!(i < self.0.len(), "index {i} of a table of {}", self.0.len());
        // SAFETY: the engine indexes a table only with ids that are in range
        // by construction (module docs): plant ids were checked by
        // `check_ids` and the table's length never changes.
        unsafe { self.0.get_unchecked(i) }
    }
}

impl<T, I: TableIndex> IndexMut<I> for Table<T, I> {
    #[inline(always)]
    fn index_mut(&mut self, i: I) -> &mut T {
        let i = i.index();
        debug_assert!(i < self.0.len(), "index {i} of a table of {}", self.0.len());
        // SAFETY: as for `index`.
        unsafe { self.0.get_unchecked_mut(i) }
    }
}
