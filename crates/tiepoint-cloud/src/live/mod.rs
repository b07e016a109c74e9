//! On site: a sensor's packets received live (and recorded), a capture replayed as a
//! sensor, and a GNSS rover's NMEA stream averaged into survey points.

pub mod interrupt;
pub mod listener;
pub mod replay;
pub mod rover;
pub mod serial;
pub mod splitter;

pub use listener::{ListenError, ListenOptions, Listener, StreamHealth};
pub use replay::{ReplayError, ReplayOptions, ReplayStats, replay};
pub use splitter::FrameSplitter;
