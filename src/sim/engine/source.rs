//! Event sources. Each source has at most one pending event; the queue knows
//! a source by an integer key, and [`Sources`] maps between keys and
//! [`Source`]s: one range of keys per kind, in the order that makes a tick's
//! events canonical (goods, orders, points, junctions, segment heads, retries;
//! each by index).

use crate::model::plant::{JunctionId, Plant, PointId, SegmentId};

/// What an event is about.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Source {
    /// Goods arrive at the i-th incoming point.
    Goods(u32),
    /// Orders arrive.
    Orders,
    /// A point's server finishes.
    Point(PointId),
    /// A junction finishes serving.
    Junction(JunctionId),
    /// A segment's head reaches the segment's end.
    Arrive(SegmentId),
    /// A segment's headway has passed: phase 2 looks at it again.
    Wake(SegmentId),
}

impl Source {
    /// Whether the event moves a pallet (everything but goods and orders).
    #[inline(always)]
    pub(super) fn is_pallet(self) -> bool {
        !matches!(self, Source::Goods(_) | Source::Orders)
    }
}

/// The first key of each kind of [`Source`].
#[derive(Clone, Copy, Debug)]
pub(super) struct Sources {
    orders: u32,
    point: u32,
    junction: u32,
    arrive: u32,
    wake: u32,
    end: u32,
}

impl Sources {
    /// The key ranges of `p`'s sources.
    pub(super) fn new(p: &Plant) -> Sources {
        let orders = p.incoming.len() as u32;
        let point = orders + 1;
        let junction = point + p.points.len() as u32;
        let arrive = junction + p.junctions.len() as u32;
        let wake = arrive + p.segments.len() as u32;
        let end = wake + p.segments.len() as u32;
        Sources {
            orders,
            point,
            junction,
            arrive,
            wake,
            end,
        }
    }

    /// Number of keys.
    pub(super) fn len(&self) -> usize {
        self.end as usize
    }

    /// Keys below this are goods and orders, which move no pallet.
    pub(super) fn first_pallet_key(&self) -> u32 {
        self.point
    }

    /// The queue's key of `s`.
    #[inline(always)]
    pub(super) fn key(&self, s: Source) -> u32 {
        match s {
            Source::Goods(i) => i,
            Source::Orders => self.orders,
            Source::Point(p) => self.point + p.raw(),
            Source::Junction(j) => self.junction + j.raw(),
            Source::Arrive(s) => self.arrive + s.raw(),
            Source::Wake(s) => self.wake + s.raw(),
        }
    }

    /// The source of queue key `k`. Segment heads are most events, so they
    /// are told apart first.
    #[inline(always)]
    pub(super) fn source(&self, k: u32) -> Source {
        if k >= self.arrive {
            if k < self.wake {
                Source::Arrive(SegmentId::new(k - self.arrive))
            } else {
                Source::Wake(SegmentId::new(k - self.wake))
            }
        } else if k < self.orders {
            Source::Goods(k)
        } else if k == self.orders {
            Source::Orders
        } else if k < self.junction {
            Source::Point(PointId::new(k - self.point))
        } else {
            Source::Junction(JunctionId::new(k - self.junction))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every source has its own key, in canonical order, decoded back to it.
    #[test]
    fn keys_and_sources_round_trip() {
        let p = &Plant::three_loop();
        let src = Sources::new(p);
        let segs = p.segments.len();
        let mut all: Vec<Source> = (0..p.incoming.len() as u32).map(Source::Goods).collect();
        all.push(Source::Orders);
        all.extend(PointId::all(p.points.len()).map(Source::Point));
        all.extend(JunctionId::all(p.junctions.len()).map(Source::Junction));
        all.extend(SegmentId::all(segs).map(Source::Arrive));
        all.extend(SegmentId::all(segs).map(Source::Wake));
        let keys: Vec<u32> = all.iter().map(|&s| src.key(s)).collect();
        assert_eq!(keys, (0..src.len() as u32).collect::<Vec<_>>());
        assert!(all.iter().all(|&s| src.source(src.key(s)) == s));
        let pallet_keys = all.iter().filter(|s| s.is_pallet()).count();
        assert_eq!(pallet_keys, src.len() - src.first_pallet_key() as usize);
    }
}
