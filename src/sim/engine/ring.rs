//! [`Ring`]: a FIFO of fixed capacity kept in a window of a shared table.
//!
//! Every segment's places and every point's buffer are rings over one table
//! each (segment after segment, point after point), so a move is two index
//! operations and no segment or point owns an allocation of its own.

use super::table::Table;

/// A ring of `cap` places in a shared [`Table`], from `base`.
#[derive(Clone, Copy, Debug)]
pub(super) struct Ring {
    base: u32,
    /// Places.
    pub(super) cap: u32,
    /// Ring position of the head.
    head: u32,
    /// Items held.
    pub(super) len: u32,
}

impl Ring {
    /// Rings of the given capacities laid out one after the other; returns
    /// them and the total number of places their table needs.
    pub(super) fn layout(caps: impl IntoIterator<Item = u32>) -> (Vec<Ring>, u32) {
        let mut base = 0u32;
        let rings = caps
            .into_iter()
            .map(|cap| {
                let r = Ring {
                    base,
                    cap,
                    head: 0,
                    len: 0,
                };
                base += cap;
                r
            })
            .collect();
        (rings, base)
    }

    /// Whether another item fits.
    #[inline(always)]
    pub(super) fn has_room(&self) -> bool {
        self.len < self.cap
    }

    /// The head. O(1); the ring must be non-empty.
    #[inline(always)]
    pub(super) fn front<T: Copy>(&self, table: &Table<T>) -> T {
        debug_assert!(self.len > 0, "an empty ring has no head");
        table[self.base + self.head]
    }

    /// Appends `x`. O(1); the ring must have room.
    #[inline(always)]
    pub(super) fn push<T>(&mut self, table: &mut Table<T>, x: T) {
        debug_assert!(self.len < self.cap);
        let mut at = self.head + self.len;
        if at >= self.cap {
            at -= self.cap;
        }
        self.len += 1;
        table[self.base + at] = x;
    }

    /// Removes and returns the head. O(1); the ring must be non-empty.
    #[inline(always)]
    pub(super) fn pop<T: Copy>(&mut self, table: &Table<T>) -> T {
        let x = self.front(table);
        self.head += 1;
        if self.head == self.cap {
            self.head = 0;
        }
        self.len -= 1;
        x
    }

    /// The items, head first (for checks; O(len)).
    pub(super) fn iter<'a, T: Copy>(&'a self, table: &'a Table<T>) -> impl Iterator<Item = T> + 'a {
        (0..self.len).map(move |i| table[self.base + (self.head + i) % self.cap])
    }
}
