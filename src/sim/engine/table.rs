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

use std::ops::{Deref, Index, IndexMut};

/// A boxed slice whose indexing is checked only in debug builds.
///
/// Private to the engine: only indices that the engine's invariants keep in
/// range (see the module docs) may be used with it.
#[derive(Clone, Debug)]
pub(super) struct Table<T>(Box<[T]>);

impl<T> Table<T> {
    /// Panics unless every id in `ids` other than `NONE` indexes this table:
    /// what makes the unchecked accesses sound for ids taken from the plant.
    pub(super) fn check_ids(&self, what: &str, ids: impl IntoIterator<Item = u32>) {
        for i in ids {
            assert!(
                i == crate::model::plant::NONE || (i as usize) < self.0.len(),
                "{what} id {i} out of range (table of {})",
                self.0.len()
            );
        }
    }
}

/// Ids are `u32` (the plant's and the engine's): a table takes them as they
/// are, so the engine's code reads `segs[s]`, not `segs[s as usize]`.
impl<T> Index<u32> for Table<T> {
    type Output = T;
    #[inline(always)]
    fn index(&self, i: u32) -> &T {
        &self[i as usize]
    }
}

impl<T> IndexMut<u32> for Table<T> {
    #[inline(always)]
    fn index_mut(&mut self, i: u32) -> &mut T {
        &mut self[i as usize]
    }
}

impl<T> From<Vec<T>> for Table<T> {
    fn from(v: Vec<T>) -> Table<T> {
        Table(v.into_boxed_slice())
    }
}

impl<T> Deref for Table<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        &self.0
    }
}

impl<T> Index<usize> for Table<T> {
    type Output = T;
    #[inline(always)]
    fn index(&self, i: usize) -> &T {
        debug_assert!(i < self.0.len(), "index {i} of a table of {}", self.0.len());
        // SAFETY: the engine indexes a table only with ids that are in range
        // by construction (module docs): plant ids were checked by
        // `check_ids` and the table's length never changes.
        unsafe { self.0.get_unchecked(i) }
    }
}

impl<T> IndexMut<usize> for Table<T> {
    #[inline(always)]
    fn index_mut(&mut self, i: usize) -> &mut T {
        debug_assert!(i < self.0.len(), "index {i} of a table of {}", self.0.len());
        // SAFETY: as for `index`.
        unsafe { self.0.get_unchecked_mut(i) }
    }
}
