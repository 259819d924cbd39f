//! Pipeline stages, one file a system (see the design reference's stage table).
//!
//! A system reads and writes explicit inputs; hot arrays live outside the world.
//!
//! - [`topology`]: edge table of a [`crate::view::SurfaceView`]: free, manifold and non-manifold
//!   edges, boundary loops, components (stage 0 inspection; the partitioner builds on it).
//! - [`patch`]: stage 1, patch selection: the shells to remesh, their frozen, hard and free
//!   nodes and edges.
//! - [`facets`]: stage 2, shells → triangle facets (quads split on the better diagonal).
//! - [`features`]: stage 3, feature edges by class (dihedral hysteresis, ridges, clues, boundaries).
//! - [`faces`]: stage 4, virtual faces, cuts, node loops, scars, virtual edges.
//! - [`partition`]: stages 1–4 in one call, invariants, report, VTK, ECS commit.
//! - [`discretize`]: issue 5 system 1: virtual edges resampled at the target size (frozen edges
//!   kept), and each face's 2D boundary (UV loops, constraints, hard points) for the mesher.
//! - [`domains`]: stage 5 over a patch: flatten every face, recut faces whose map folds, report,
//!   VTK of the 2D layouts.
//! - [`flatten`]: stage 5, a valid low-distortion UV domain per virtual face (LSCM → ARAP, checks,
//!   fallbacks, distortion report).
//! - [`mesh2d`]: stage 7, the 2D triangle mesher: closed loops + constraints + hard points →
//!   triangles at a size field (spade CDT kernel, frontal point placement, smoothing).
//! - [`remesh`]: issue 5 stages 6–10 over a patch: size field, per-face 2D mesh, lift onto the
//!   original facets, 3D-measured flips and smoothing, shared-chord splits, assembly.
//! - [`quad`]: issue 6, the recombination of a face's triangles into quads (greedy pairing by 3D
//!   quality, Edmonds augmenting paths, joins of triangles a few quads apart, isoparametric and
//!   worst-first smoothing on the surface).
//! - [`slivers`]: remesh stage 5a, virtual topology: strips of a face narrower than a fraction of
//!   the target size (between two feature chains that nearly coincide) join a neighbour face.
//! - [`stitch`]: issue 5 system 6, the transactional stitch: a patch's new mesh replaces its old
//!   shells (labels, cards, deletion of unused nodes, conformity checks; all or nothing).

pub mod discretize;
pub mod domains;
pub mod faces;
pub mod facets;
pub mod features;
pub mod flatten;
pub mod mesh2d;
pub mod partition;
pub mod patch;
pub mod quad;
pub mod remesh;
pub mod slide;
pub mod slivers;
pub mod stitch;
pub mod topology;
