//! Typed ids: one `u32` newtype per table an id indexes, so that a point id
//! cannot index the segments, nor a segment id the junctions.
//!
//! Each id is `#[repr(transparent)]` over a `u32` and its methods are
//! `const` and inlined: an id costs exactly what the bare index did, in
//! memory and in generated code. "No id" is each type's [`NONE`]
//! (`u32::MAX`, the old sentinel) rather than an `Option`, which would double
//! the size of every table that holds one; [`PointId::get`] and the like turn
//! it into an `Option` where a caller wants one.
//!
//! The plant's tables (`Plant::points`, `Plant::segments`, ...) can be
//! indexed with their own id type (`plant.segments[j.seg_cross]`); indexing
//! them with another id does not compile.
//!
//! [`NONE`]: PointId::NONE

macro_rules! ids {
    ($($(#[$doc:meta])* $name:ident;)*) => {$(
        $(#[$doc])*
        #[repr(transparent)]
        #[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Debug)]
        pub struct $name(u32);

        impl $name {
            /// No id: `u32::MAX`, which no table reaches.
            pub const NONE: $name = $name(u32::MAX);

            /// The id of index `i` (as stored in files and logs).
            #[inline(always)]
            pub const fn new(i: u32) -> $name {
                $name(i)
            }

            /// The id of position `i` of its table (tables stay far below
            /// `u32::MAX` entries: layouts are validated).
            #[inline(always)]
            pub const fn at(i: usize) -> $name {
                $name(i as u32)
            }

            /// The position in its table.
            #[inline(always)]
            pub const fn index(self) -> usize {
                self.0 as usize
            }

            /// The bare number (for logs, files and the Python API).
            #[inline(always)]
            pub const fn raw(self) -> u32 {
                self.0
            }

            /// Whether this is [`Self::NONE`].
            #[inline(always)]
            pub const fn is_none(self) -> bool {
                self.0 == u32::MAX
            }

            /// `None` for [`Self::NONE`], else the id.
            #[inline(always)]
            pub const fn get(self) -> Option<$name> {
                if self.is_none() {
                    None
                } else {
                    Some(self)
                }
            }

            /// Every id of a table of `n` entries, in order.
            pub fn all(n: usize) -> impl DoubleEndedIterator<Item = $name> + ExactSizeIterator {
                (0..n as u32).map($name)
            }
        }

        impl From<$name> for u32 {
            #[inline(always)]
            fn from(id: $name) -> u32 {
                id.0
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                self.0.fmt(f)
            }
        }
    )*};
}

ids! {
    /// A node of the network: an index into `Plant::nodes`.
    NodeId;
    /// A loop segment or connector: an index into `Plant::segments`.
    SegmentId;
    /// A point (incoming, storage or outgoing): an index into `Plant::points`.
    PointId;
    /// A junction: an index into `Plant::junctions` (connector order).
    JunctionId;
    /// A merge: an index into `Plant::merges` (connector order).
    MergeId;
    /// A loop: an index into `Plant::loops`.
    LoopId;
    /// A pallet of an episode (the engine numbers them 0.. as it places them).
    PalletId;
}

/// Lets a plant table of `$item`s be indexed by `$id` (and only by it, among
/// the ids).
macro_rules! indexed_by {
    ($($id:ty => $item:ty;)*) => {$(
        impl std::ops::Index<$id> for Vec<$item> {
            type Output = $item;
            #[inline(always)]
            fn index(&self, i: $id) -> &$item {
                &self[i.index()]
            }
        }

        impl std::ops::IndexMut<$id> for Vec<$item> {
            #[inline(always)]
            fn index_mut(&mut self, i: $id) -> &mut $item {
                &mut self[i.index()]
            }
        }

        impl std::ops::Index<$id> for [$item] {
            type Output = $item;
            #[inline(always)]
            fn index(&self, i: $id) -> &$item {
                &self[i.index()]
            }
        }
    )*};
}

pub(crate) use indexed_by;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_id_is_its_u32_and_none_is_the_old_sentinel() {
        assert_eq!(std::mem::size_of::<PointId>(), 4);
        assert_eq!(PointId::NONE.raw(), u32::MAX);
        assert!(PointId::NONE.is_none() && PointId::NONE.get().is_none());
        let s = SegmentId::at(7);
        assert_eq!((s.index(), u32::from(s), s.get()), (7, 7, Some(s)));
        assert_eq!(
            LoopId::all(3).map(LoopId::raw).collect::<Vec<_>>(),
            [0, 1, 2]
        );
    }
}
