//! Pipeline stages, one file a system (see the design reference's stage table).
//!
//! A system reads and writes explicit inputs; hot arrays live outside the world.
//!
//! - [`topology`]: edge table of a [`crate::view::SurfaceView`]: free, manifold and non-manifold
//!   edges, boundary loops, components (stage 0 inspection; the partitioner builds on it).
//! - [`patch`]: patch selection (stage 1): the shells to remesh, their frozen, hard and free
//!   nodes and edges.

pub mod patch;
pub mod topology;
