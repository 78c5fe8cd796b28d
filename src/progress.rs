//! How long work says how far it has got, without printing anything: the
//! studies and the trainer count into a [`Meter`]; the command line hands
//! them an indicatif bar (its `Meter` impl is in `cli`), a library user
//! anything else, or [`Silent`].

/// A count of finished work, with an optional length, position and status
/// line. Every method but [`Meter::inc`] may be ignored.
pub trait Meter: Send + Sync {
    /// `n` more units finished.
    fn inc(&self, n: u64);
    /// The whole length of the work, in units.
    fn set_length(&self, _len: u64) {}
    /// Units finished so far.
    fn set_position(&self, _pos: u64) {}
    /// A short status line.
    fn set_message(&self, _msg: String) {}
    /// The work is over.
    fn finish_and_clear(&self) {}
}

/// A meter nobody watches.
#[derive(Debug, Clone, Copy, Default)]
pub struct Silent;

impl Meter for Silent {
    fn inc(&self, _: u64) {}
}

/// A boxed meter is a meter (the studies that start one bar per phase
/// receive them boxed).
impl<M: Meter + ?Sized> Meter for Box<M> {
    fn inc(&self, n: u64) {
        (**self).inc(n)
    }

    fn set_length(&self, len: u64) {
        (**self).set_length(len)
    }

    fn set_position(&self, pos: u64) {
        (**self).set_position(pos)
    }

    fn set_message(&self, msg: String) {
        (**self).set_message(msg)
    }

    fn finish_and_clear(&self) {
        (**self).finish_and_clear()
    }
}
