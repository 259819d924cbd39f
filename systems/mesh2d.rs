//! Stage 7, **2D triangle mesher** (paper §7, issue 5 step 3): fill a planar domain given as
//! closed loops of fixed boundary points (plus interior constraint segments and hard points) with
//! triangles at a size field.
//!
//! ```text
//! Domain2d ──validate──▶ CDT of the fixed points + segments (spade) ──▶ frontal point insertion
//!   (exact predicates)        │ classify faces (flood fill + winding)      │ (size field, Rebay)
//!                             ▼                                            ▼
//!   Mesh2d + report ◀── worst-first improvement ◀── smooth + re-Delaunay (local flips, own arrays)
//! ```
//!
//! 1. **Validation** (exact `robust::orient2d`): finite coordinates, distinct points, indices in
//!    range, no zero-length segment, no two segments (loop sides and constraints) crossing,
//!    touching or overlapping except at a shared end point, no point lying inside a segment, every
//!    point that is not on a loop inside the domain and every constraint inside it. Each error names
//!    the offending points and says how to fix the input.
//! 2. **Domain.** A point is inside when an *odd* number of loops wind around it (non-zero winding
//!    number per loop), so loops may come in any orientation: a loop inside nothing is an outer
//!    boundary, a loop inside one loop is a hole, a loop inside a hole is an island, and so on.
//! 3. **Kernel.** spade's `ConstrainedDelaunayTriangulation`, built by inserting the input points in
//!    input order (so vertex `i` is point `i`), then every loop side and constraint as a
//!    constraint edge, in input order; not spade's bulk load, whose order of the skipped points is
//!    random (see `build`). spade's own `refine` is *not* used (one global area, and it can leave
//!    bad triangles next to unsplittable edges, see the reference §1a). No point is ever
//!    inserted on a constraint edge, so boundary and constraint segments are never split.
//! 4. **Point placement: frontal Delaunay** (Rebay 1993, as in gmsh's "Frontal-Delaunay"). A
//!    triangle is *accepted* when its circumradius is at most [`Mesh2dOptions::accept_ratio`] times
//!    the circumradius `h/√3` of the equilateral triangle of side `h = size(centroid)` and its
//!    smallest angle is at least [`Mesh2dOptions::angle_limit_deg`]. An unaccepted triangle next to
//!    the front (a segment or an accepted triangle) gets a new point on the perpendicular bisector
//!    of its front edge, at the distance that makes the new triangle on that edge have the target
//!    circumradius (never beyond the old triangle's circumcircle). The worst such triangle goes
//!    first (a binary heap keyed by the ratio, ties by vertex index: deterministic); only
//!    unaccepted faces enter the heap (acceptance depends on the triangle alone), each at most once
//!    while queued. A point is
//!    refused when it is not reachable from its triangle without crossing a segment (an exact
//!    straight walk from the triangle's centroid, local; spade's line iterator only for degenerate
//!    walks through a vertex), lies on a
//!    segment, falls inside the diametral circle of a nearby segment (it would need a split), or is
//!    closer than [`Mesh2dOptions::min_distance`]` · size` to a nearby vertex. Triangles left
//!    unaccepted after the front has swept the domain get their circumcentre (same refusals), a few
//!    sweeps at most ([`MAX_SWEEPS`]).
//!    **For quads** ([`triangulate_for_quads`]) the target is the right isosceles triangle of
//!    legs `h` (circumradius `h/√2`), and the front edge's candidates come first from a square
//!    grid along a given cross field: the corners `a + h u`, `b + h u` of the four field
//!    directions `u`, best first by how close their L∞ distances to the edge's ends are to `h`
//!    (Remacle et al. 2013), so the triangles pair into near-squares.
//!    **Lattice seeding** ([`Mesh2dOptions::lattice`], a size the caller knows to be uniform):
//!    before the front, the interior farther than [`LATTICE_CLEARANCE`] sizes from the boundary
//!    gets the equilateral lattice at the size (`seed_lattice`), whose triangles are
//!    accepted as they are, so the front fills only the band along the boundary.
//! 5. **Improvement.** [`Mesh2dOptions::smoothing_passes`] passes of Laplacian smoothing of the new
//!    points only (Gauss–Seidel in index order). A move (full step, then halved twice) is taken
//!    only when every triangle of the point's star stays counter-clockwise (exact `orient2d`) and the
//!    star's worst scaled Jacobian does not decrease. The points move in the mesher's own triangle
//!    arrays (`TriMesh`: triangles + neighbours + point stars; spade has no vertex move), and
//!    each pass is followed by Lawson flips (exact `incircle`) of the sides around the moved
//!    points until every non-segment side is locally Delaunay: the same constrained Delaunay
//!    triangulation a CDT rebuild gives (up to cocircular ties), at a fraction of the cost.
//!    Then **valence flips** ([`Mesh2dOptions::valence_rounds`]): a side is flipped when that
//!    brings its four points' triangle counts closer to the ideal (6 inside, the corner angle /
//!    60° at an input point) and neither new triangle is a sliver, each round followed by
//!    smoothing of the flipped points and their neighbours, without Lawson flips (they would undo
//!    it). Frontal insertion under a graded size field leaves many valence-5/7 pairs (a square
//!    graded at the default transition: 625 of 1616 new points irregular, 437 after; mean
//!    0.902 → 0.908; gmsh 4.15's Frontal-Delaunay, algorithm 6, gives 0.896 on it).
//!    Then **worst-first improvement** of the triangles whose scaled Jacobian is below
//!    [`Mesh2dOptions::improve_below`], [`Mesh2dOptions::improve_rounds`] rounds: flip a side of
//!    such a triangle when that raises the worse of the two triangles on it without lowering
//!    their sum, then move each of its new corners towards the apex of the equilateral triangle on
//!    the opposite side of its star's worst triangle or by small compass steps, keeping the best
//!    step that raises the star's worst value by more than it lowers the star's sum. Input points
//!    never move.
//! 6. **Checks** on the result: every segment is an edge, every triangle is strictly
//!    counter-clockwise (exact), every point is a vertex; a failure is an error, never a bad mesh.
//!
//! **Partial success** is data: [`Mesh2dReport::complete`] is false (with a note) when the point
//! budget [`Mesh2dOptions::max_new_points`] ran out; the mesh is still valid.
//!
//! **Limits.** Segments are never split, so a triangle whose three corners are input points (a
//! strip narrower than the size between two boundary runs whose points face each other) or that
//! sits in an acute input corner keeps the quality the boundary gives it: the constrained Delaunay
//! triangulation already maximises the smallest angle over the fixed points, and a new point
//! there would be closer than `min_distance · size`. The fix for those is upstream: the size
//! field grades the size to the strip width, and for triangles the discretizer staggers the
//! points of a one-row strip's two runs
//! ([`crate::systems::discretize::DiscretizeOptions::stagger_sides`]); see
//! `tests/mesh2d_quality.rs`.
//!
//! **Cost** (release, shared 2-core VM, the 100k triangles of `benches/mesh2d.rs`: 0.26–0.31 s,
//! of which frontal insertion about 60 %, smoothing 20 %, flips 10 %, checks and report 9 %;
//! [`triangulate_profiled`] gives the split, the bench prints it). Every
//! insertion is local (a short exact walk, spade's hinted insert, a star update); no CDT is
//! rebuilt. Validation is a sweep over x-sorted bounding boxes. Everything is sequential
//! and ordered by index, so the result is the same bytes whatever the thread count.

// Numeric code indexes several parallel arrays by the same id.
#![allow(clippy::needless_range_loop)]

use std::cmp::Ordering;
use std::collections::BinaryHeap;
use std::f64::consts::FRAC_1_SQRT_2;

use glam::{DVec2, DVec3};
use robust::{incircle, orient2d, Coord};
use serde::Serialize;
use spade::handles::{FixedFaceHandle, FixedVertexHandle, InnerTag};
use spade::{ConstrainedDelaunayTriangulation, Point2, PositionInTriangulation, Triangulation};

use crate::quality::tri_scaled_jacobian;
use crate::systems::stitch::dist_point_segment;

type Cdt = ConstrainedDelaunayTriangulation<Point2<f64>>;

/// Default [`Mesh2dOptions::accept_ratio`] (dimensionless).
pub const DEFAULT_ACCEPT_RATIO: f64 = 1.3;
/// Default [`Mesh2dOptions::angle_limit_deg`] (degrees). 35, not 30: a triangle of 30–35° is
/// a scaled Jacobian of 0.58–0.66, and at 30 a strip a little wider than the boundary spacing
/// kept its rows of right-angled pairs at 0.61 (hinge at twice its size: 32°, 3.1 × 5). Measured
/// on the shared decks at 2×: hinge mean 0.875 → 0.884, W1000 0.883 → 0.886, car6 min 0.543 →
/// 0.577, at 1–8 % more triangles; at 0.5× wingbox by part min 0.524 → 0.597 (fandisk 2× mean
/// −0.002, car6 0.5× min 0.625 → 0.617). On the generated fixtures the minima move both ways
/// (plate with holes 0.78 → 0.72, tube lifted 0.68 → 0.77) and the means stay within ±0.003.
/// The quad faces keep 30 ([`crate::systems::quad::QUAD_ANGLE_LIMIT_DEG`]).
pub const DEFAULT_ANGLE_LIMIT_DEG: f64 = 35.0;
/// Default [`Mesh2dOptions::min_distance`] (fraction of the local size).
pub const DEFAULT_MIN_DISTANCE: f64 = 0.6;
/// Default [`Mesh2dOptions::max_new_points`] (points).
pub const DEFAULT_MAX_NEW_POINTS: usize = 10_000_000;
/// Default [`Mesh2dOptions::smoothing_passes`] (passes).
pub const DEFAULT_SMOOTHING_PASSES: usize = 6;
/// Default [`Mesh2dOptions::valence_rounds`] (rounds).
pub const DEFAULT_VALENCE_ROUNDS: usize = 3;
/// A valence flip is refused when a new triangle would have a scaled Jacobian below this and
/// below the worse of the two old ones (the smoothing after the flips repairs shape, not
/// slivers). Measured on the shared decks: 0.3 lowered car6 2x's minimum 0.603 -> 0.522, 0.6
/// gained less on the means (hinge 2x 0.880, where 0.5 gives 0.886).
pub const VALENCE_FLIP_MIN_SJ: f64 = 0.5;
/// Smoothing passes over the points of the flipped sides after each valence round.
pub const VALENCE_SMOOTHING_PASSES: usize = 4;
/// Default [`Mesh2dOptions::improve_below`] (scaled Jacobian).
pub const DEFAULT_IMPROVE_BELOW: f64 = 0.7;
/// Default [`Mesh2dOptions::improve_rounds`] (rounds).
pub const DEFAULT_IMPROVE_ROUNDS: usize = 4;
/// Lattice points ([`Mesh2dOptions::lattice`]) keep at least this many sizes from every segment
/// and input point, so the front from the boundary has a band to fill. Measured on the
/// 1M-shell generated deck (minimum / mean scaled Jacobian of the 2.31M triangles, 0.707 / 0.997
/// without the lattice): 1.0 gives 0.689 / 0.998, 1.5 gives 0.735 / 0.998, 2.0 gives
/// 0.726 / 0.997; the door panel fixture at h = 4 (0.71 / 0.982 without): 1.5 gives
/// 0.71 / 0.983, 2.0 0.70 / 0.983, 4.0 0.70 / 0.980.
pub const LATTICE_CLEARANCE: f64 = 1.5;
/// A domain is seeded with a lattice only when it would get at least this many lattice points
/// (small faces keep the purely frontal mesh).
pub const LATTICE_MIN_POINTS: usize = 2000;
/// A lattice point is kept only where the size field is within this fraction of the lattice's
/// size (a face whose size grades up from fine boundaries gets the lattice where the grading
/// has reached it).
pub const LATTICE_SIZE_TOLERANCE: f64 = 0.02;
/// Levels of the coarse-to-fine insertion of the lattice points (see `seed_lattice`).
const LATTICE_LEVELS: u32 = 6;
/// The Laplacian smoothing passes of a seeded face move only the lattice points within this
/// many rings of a point that is not a lattice point: the lattice farther in is equilateral
/// at the size already, and smoothing it only spreads the band's irregularity into it, at
/// the cost of a visit of every point each pass. Measured on the 1M-shell generated deck
/// (8 faces of 144k new points; smoothing them all, the 6 passes moved 30k-70k points each,
/// most by less than 1e-9): the triangles' minimum scaled Jacobian is 0.717 with 1 ring,
/// 0.724 with 2, 0.731 with 3, 0.735 with 4 as with every point; the mesh, lift and smooth
/// stage 4.6-5.4 -> 3.2-3.9 s (alternated runs beside a sweep; on a quiet machine the stage
/// took 3.15-3.70 s before this and the slide and stitch changes of the same stop, 2.60-3.57 s
/// after).
pub const LATTICE_SMOOTHED_RINGS: usize = 4;
/// A front edge whose L∞ length in the cross frame is more than this times its length runs
/// along the field (within about 18°) and makes a square of its own side.
pub const ALIGNED_COS: f64 = 0.95;
/// Circumcentre sweeps after the front has emptied (each sweep visits every unaccepted triangle).
pub const MAX_SWEEPS: usize = 4;

/// Options of [`triangulate`]. `Default` gives the documented defaults.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Mesh2dOptions {
    /// A triangle is accepted (left alone) when its circumradius is at most this many times the
    /// circumradius of the equilateral triangle of side `size(centroid)`. Dimensionless, > 1;
    /// default [`DEFAULT_ACCEPT_RATIO`]. Smaller gives more, slightly shorter edges.
    pub accept_ratio: f64,
    /// A triangle whose smallest angle is below this is refined even when small enough (when a
    /// point can be placed without splitting a segment). Degrees, in [0, 35]; default
    /// [`DEFAULT_ANGLE_LIMIT_DEG`].
    pub angle_limit_deg: f64,
    /// A new point closer than this fraction of the local size to a nearby vertex is refused.
    /// Fraction of `size(p)`, in (0, 1]; default [`DEFAULT_MIN_DISTANCE`].
    pub min_distance: f64,
    /// Safety limit on inserted points; when reached the mesh is returned valid but with
    /// `complete = false`. Points; default [`DEFAULT_MAX_NEW_POINTS`].
    pub max_new_points: usize,
    /// Smoothing + re-Delaunay passes over the new points. Passes; default
    /// [`DEFAULT_SMOOTHING_PASSES`]; 0 turns improvement off.
    pub smoothing_passes: usize,
    /// Rounds of valence flips after the smoothing: a side is flipped when that brings the
    /// triangle counts of its four points closer to their ideal (6 inside, the corner angle /
    /// 60 degrees on the boundary), each round followed by smoothing of the points it touched
    /// (no re-Delaunay: Lawson flips would undo them). Rounds; default
    /// [`DEFAULT_VALENCE_ROUNDS`]; 0 turns it off, and so does `smoothing_passes = 0`.
    pub valence_rounds: usize,
    /// Triangles whose scaled Jacobian is below this get worst-first improvement after the
    /// smoothing (quality edge flips, then moves of their new corners that raise their star's
    /// worst value). Scaled Jacobian, in [0, 1]; default [`DEFAULT_IMPROVE_BELOW`]; 0 turns it off.
    pub improve_below: f64,
    /// Rounds of that improvement (each re-collects the bad triangles). Rounds; default
    /// [`DEFAULT_IMPROVE_ROUNDS`]; 0 turns it off.
    pub improve_rounds: usize,
    /// The size the field has over the domain's interior (UV units): where the field is within
    /// [`LATTICE_SIZE_TOLERANCE`] of it and farther than [`LATTICE_CLEARANCE`] times it from
    /// every segment and input point, the domain is seeded with the equilateral lattice of that
    /// side before the frontal insertion, which then fills only the rest (the band along the
    /// boundary, and any grading zone; see `seed_lattice`). Triangles only (not
    /// [`triangulate_for_quads`]); a domain that would get fewer than [`LATTICE_MIN_POINTS`]
    /// lattice points is not seeded. Default `None`.
    pub lattice: Option<f64>,
}

impl Default for Mesh2dOptions {
    fn default() -> Self {
        Mesh2dOptions {
            accept_ratio: DEFAULT_ACCEPT_RATIO,
            angle_limit_deg: DEFAULT_ANGLE_LIMIT_DEG,
            min_distance: DEFAULT_MIN_DISTANCE,
            max_new_points: DEFAULT_MAX_NEW_POINTS,
            smoothing_passes: DEFAULT_SMOOTHING_PASSES,
            valence_rounds: DEFAULT_VALENCE_ROUNDS,
            improve_below: DEFAULT_IMPROVE_BELOW,
            improve_rounds: DEFAULT_IMPROVE_ROUNDS,
            lattice: None,
        }
    }
}

/// A planar domain: closed loops of fixed points, interior constraints and hard points.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Domain2d {
    /// Boundary points, interior hard points, constraint end points (UV units). Every one becomes
    /// a node of the mesh with the same index.
    pub points: Vec<DVec2>,
    /// Closed loops of point indices (the first is not repeated at the end); any orientation.
    /// Outer boundaries and holes are told apart by nesting (odd winding parity = inside).
    pub loops: Vec<Vec<u32>>,
    /// Interior constraint segments (e.g. a crease inside a face): edges of the output, never split.
    pub constraints: Vec<[u32; 2]>,
    /// Interior points that must be nodes (points on no loop and no constraint are hard points
    /// anyway; listing them here documents the intent).
    pub hard_points: Vec<u32>,
}

/// min / mean / max of a quantity (NaN when there is no sample).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stat {
    /// Smallest sample.
    pub min: f64,
    /// Arithmetic mean.
    pub mean: f64,
    /// Largest sample.
    pub max: f64,
    /// Number of samples.
    pub count: usize,
}

impl Stat {
    fn of(it: impl Iterator<Item = f64>) -> Stat {
        let (mut min, mut max, mut sum, mut n) = (f64::INFINITY, f64::NEG_INFINITY, 0.0, 0usize);
        for v in it {
            min = min.min(v);
            max = max.max(v);
            sum += v;
            n += 1;
        }
        if n == 0 {
            return Stat {
                min: f64::NAN,
                mean: f64::NAN,
                max: f64::NAN,
                count: 0,
            };
        }
        Stat {
            min,
            mean: sum / n as f64,
            max,
            count: n,
        }
    }
}

/// What [`triangulate`] did and the quality it reached.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Mesh2dReport {
    /// Input points (all kept, same indices).
    pub input_points: usize,
    /// Points the mesher added (indices `input_points..`).
    pub new_points: usize,
    /// Output triangles.
    pub triangles: usize,
    /// Smallest triangle angle (degrees).
    pub min_angle_deg: f64,
    /// Triangle scaled Jacobian (Verdict, `crate::quality::tri_scaled_jacobian` on z = 0).
    pub scaled_jacobian: Stat,
    /// Triangles whose smallest angle is below the option's angle limit.
    pub below_angle_limit: usize,
    /// Edge length / `size(midpoint)`, every edge.
    pub edge_size: Stat,
    /// Edge length / `size(midpoint)`, edges between two new points (away from the boundary).
    pub interior_edge_size: Stat,
    /// Accepted smoothing moves over all passes.
    pub smoothing_moves: usize,
    /// New points seeded from the lattice ([`Mesh2dOptions::lattice`]; counted in
    /// `new_points` too).
    pub lattice_points: usize,
    /// False when the point budget ran out (the mesh is valid but may be coarser than asked).
    pub complete: bool,
    /// Human-readable remarks (budget, refused points, ...).
    pub notes: Vec<String>,
}

/// The mesh of a [`Domain2d`].
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh2d {
    /// The input points first (same indices), then the new ones.
    pub points: Vec<DVec2>,
    /// Triangles, counter-clockwise, indices into `points`.
    pub tris: Vec<[u32; 3]>,
    /// Counts and quality.
    pub report: Mesh2dReport,
}

/// Why a domain could not be meshed. Every message names the offending input and the fix.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Mesh2dError {
    /// Not enough input to make a domain.
    #[error("too few points: {what}; give at least one closed loop of 3 or more distinct points")]
    TooFew {
        /// What is missing.
        what: String,
    },
    /// An index past the end of `points`.
    #[error("{context} refers to point {point}, but there are only {count} points; fix the index")]
    BadIndex {
        /// Where the index appears (loop k, constraint k, hard point k).
        context: String,
        /// The index.
        point: u32,
        /// `points.len()`.
        count: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("point {point} has a non-finite coordinate ({x}, {y}); fix the flattening or drop the point")]
    NonFinite {
        /// The point.
        point: u32,
        /// Its x.
        x: f64,
        /// Its y.
        y: f64,
    },
    /// Two points at the same position.
    #[error("points {a} and {b} coincide at ({x}, {y}); merge them (use one index for both)")]
    Duplicate {
        /// Lower index.
        a: u32,
        /// Higher index.
        b: u32,
        /// Position x.
        x: f64,
        /// Position y.
        y: f64,
    },
    /// A segment from a point to itself.
    #[error("{context} has a zero-length segment at point {point}; remove the repeated index")]
    ZeroSegment {
        /// Where (loop k, constraint k).
        context: String,
        /// The point.
        point: u32,
    },
    /// Two segments cross, touch or overlap away from a shared end point.
    #[error(
        "segment {}-{} crosses, touches or overlaps segment {}-{}; loops and constraints must \
         not self-intersect or cross each other: fix the point order or split them at a shared point",
        a[0], a[1], b[0], b[1]
    )]
    Crossing {
        /// First segment (point indices).
        a: [u32; 2],
        /// Second segment (point indices).
        b: [u32; 2],
    },
    /// A point lies inside a segment it is not an end of.
    #[error(
        "point {point} lies on segment {}-{} without being one of its ends; insert it into the \
         loop (or constraint) between them, or move it", seg[0], seg[1]
    )]
    PointOnSegment {
        /// The point.
        point: u32,
        /// The segment.
        seg: [u32; 2],
    },
    /// A hard or constraint point outside every outer loop or inside a hole.
    #[error("point {point} at ({x}, {y}) is outside the domain (outside the outer loops or inside a hole); drop it or fix the loops")]
    Outside {
        /// The point.
        point: u32,
        /// Position x.
        x: f64,
        /// Position y.
        y: f64,
    },
    /// A constraint running outside the domain.
    #[error("constraint {}-{} runs outside the domain; drop it or move its ends inside", seg[0], seg[1])]
    ConstraintOutside {
        /// The constraint.
        seg: [u32; 2],
    },
    /// The size field gave a non-finite or non-positive value.
    #[error("the size field gives {value} at ({x}, {y}); it must be finite and > 0 everywhere in the domain")]
    BadSize {
        /// Where x.
        x: f64,
        /// Where y.
        y: f64,
        /// What it gave.
        value: f64,
    },
    /// An option out of its range.
    #[error("option {name} = {value} is out of range ({range}); use the documented default")]
    BadOption {
        /// Field name.
        name: &'static str,
        /// Given value.
        value: f64,
        /// Allowed range.
        range: &'static str,
    },
    /// The CDT kernel or a final check failed (a bug: please report with the domain).
    #[error("internal mesher failure: {what}; please report it with the input domain")]
    Internal {
        /// What went wrong.
        what: String,
    },
}

// ---------------------------------------------------------------------------------------------
// exact geometry helpers

#[inline]
fn c(p: DVec2) -> Coord<f64> {
    Coord { x: p.x, y: p.y }
}

/// Exact orientation: > 0 when `a, b, q` turn counter-clockwise.
#[inline]
fn orient(a: DVec2, b: DVec2, q: DVec2) -> f64 {
    orient2d(c(a), c(b), c(q))
}

/// `q` (known collinear with `a, b`) lies in the closed box of `a, b`.
#[inline]
fn in_box(a: DVec2, b: DVec2, q: DVec2) -> bool {
    q.x >= a.x.min(b.x) && q.x <= a.x.max(b.x) && q.y >= a.y.min(b.y) && q.y <= a.y.max(b.y)
}

/// Two segments conflict: they share a point that is not a common end, or overlap.
fn seg_conflict(p: &[DVec2], s: [u32; 2], t: [u32; 2]) -> bool {
    let same = |a: u32, b: u32| a == b;
    if (same(s[0], t[0]) && same(s[1], t[1])) || (same(s[0], t[1]) && same(s[1], t[0])) {
        return true;
    }
    for (i, j) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
        if s[i] == t[j] {
            let k = p[s[i] as usize];
            let a = p[s[1 - i] as usize];
            let b = p[t[1 - j] as usize];
            return orient(k, a, b) == 0.0 && (a - k).dot(b - k) > 0.0;
        }
    }
    let (a, b, c2, d) = (
        p[s[0] as usize],
        p[s[1] as usize],
        p[t[0] as usize],
        p[t[1] as usize],
    );
    let o1 = orient(a, b, c2);
    let o2 = orient(a, b, d);
    let o3 = orient(c2, d, a);
    let o4 = orient(c2, d, b);
    if ((o1 > 0.0 && o2 < 0.0) || (o1 < 0.0 && o2 > 0.0))
        && ((o3 > 0.0 && o4 < 0.0) || (o3 < 0.0 && o4 > 0.0))
    {
        return true;
    }
    (o1 == 0.0 && in_box(a, b, c2))
        || (o2 == 0.0 && in_box(a, b, d))
        || (o3 == 0.0 && in_box(c2, d, a))
        || (o4 == 0.0 && in_box(c2, d, b))
}

/// Loops winding (non-zero) around `q`, counted; odd = inside. `q` must not lie on a loop.
fn inside(p: &[DVec2], loops: &[Vec<u32>], q: DVec2) -> bool {
    let mut odd = false;
    for l in loops {
        let mut wn = 0i64;
        for k in 0..l.len() {
            let a = p[l[k] as usize];
            let b = p[l[(k + 1) % l.len()] as usize];
            if a.y <= q.y {
                if b.y > q.y && orient(a, b, q) > 0.0 {
                    wn += 1;
                }
            } else if b.y <= q.y && orient(a, b, q) < 0.0 {
                wn -= 1;
            }
        }
        if wn != 0 {
            odd = !odd;
        }
    }
    odd
}

fn angles_deg(t: [DVec2; 3]) -> f64 {
    let mut m = f64::INFINITY;
    for i in 0..3 {
        let u = t[(i + 1) % 3] - t[i];
        let v = t[(i + 2) % 3] - t[i];
        let cs = (u.dot(v) / (u.length() * v.length())).clamp(-1.0, 1.0);
        m = m.min(cs.acos().to_degrees());
    }
    m
}

/// Scaled Jacobian of a planar triangle: the value of [`tri_scaled_jacobian`] on z = 0 (up to
/// rounding) with one square root, for the smoothing decisions.
#[inline]
fn sj(t: [DVec2; 3]) -> f64 {
    let (a, b, c) = (t[1] - t[0], t[2] - t[1], t[0] - t[2]);
    let (la, lb, lc) = (a.length_squared(), b.length_squared(), c.length_squared());
    let mx = (la * lb).max(lb * lc).max(lc * la);
    if !(mx > 0.0 && mx.is_finite()) {
        return 0.0;
    }
    (2.0 / 3f64.sqrt()) * a.perp_dot(-c).abs() / mx.sqrt()
}

fn circumcircle(t: [DVec2; 3]) -> Option<(DVec2, f64)> {
    let b = t[1] - t[0];
    let cc = t[2] - t[0];
    let d = 2.0 * b.perp_dot(cc);
    if d == 0.0 || !d.is_finite() {
        return None;
    }
    let (lb, lc) = (b.length_squared(), cc.length_squared());
    let o = DVec2::new(cc.y * lb - b.y * lc, b.x * lc - cc.x * lb) / d;
    let centre = t[0] + o;
    (centre.is_finite()).then(|| (centre, o.length()))
}

// ---------------------------------------------------------------------------------------------
// validation

/// All segments (loop sides, then constraints), each with its context for messages.
fn segments(d: &Domain2d) -> Result<Vec<[u32; 2]>, Mesh2dError> {
    let n = d.points.len();
    let check = |context: &dyn Fn() -> String, i: u32| -> Result<(), Mesh2dError> {
        if (i as usize) < n {
            Ok(())
        } else {
            Err(Mesh2dError::BadIndex {
                context: context(),
                point: i,
                count: n,
            })
        }
    };
    let mut segs = Vec::new();
    for (li, l) in d.loops.iter().enumerate() {
        if l.len() < 3 {
            return Err(Mesh2dError::TooFew {
                what: format!("loop {li} has {} point(s)", l.len()),
            });
        }
        for k in 0..l.len() {
            check(&|| format!("loop {li}"), l[k])?;
            let s = [l[k], l[(k + 1) % l.len()]];
            if s[0] == s[1] {
                return Err(Mesh2dError::ZeroSegment {
                    context: format!("loop {li}"),
                    point: s[0],
                });
            }
            segs.push(s);
        }
    }
    for (ci, s) in d.constraints.iter().enumerate() {
        check(&|| format!("constraint {ci}"), s[0])?;
        check(&|| format!("constraint {ci}"), s[1])?;
        if s[0] == s[1] {
            return Err(Mesh2dError::ZeroSegment {
                context: format!("constraint {ci}"),
                point: s[0],
            });
        }
        segs.push(*s);
    }
    for (hi, &h) in d.hard_points.iter().enumerate() {
        check(&|| format!("hard point {hi}"), h)?;
    }
    Ok(segs)
}

fn validate(d: &Domain2d, segs: &[[u32; 2]]) -> Result<(), Mesh2dError> {
    let p = &d.points;
    if p.len() < 3 {
        return Err(Mesh2dError::TooFew {
            what: format!("{} point(s) given", p.len()),
        });
    }
    if d.loops.is_empty() {
        return Err(Mesh2dError::TooFew {
            what: "no loop given".into(),
        });
    }
    for (i, q) in p.iter().enumerate() {
        if !q.is_finite() {
            return Err(Mesh2dError::NonFinite {
                point: i as u32,
                x: q.x,
                y: q.y,
            });
        }
    }
    // duplicates
    let mut order: Vec<u32> = (0..p.len() as u32).collect();
    order.sort_by(|&a, &b| {
        let (pa, pb) = (p[a as usize], p[b as usize]);
        pa.x.total_cmp(&pb.x)
            .then(pa.y.total_cmp(&pb.y))
            .then(a.cmp(&b))
    });
    for w in order.windows(2) {
        if p[w[0] as usize] == p[w[1] as usize] {
            let (a, b) = (w[0].min(w[1]), w[0].max(w[1]));
            let q = p[a as usize];
            return Err(Mesh2dError::Duplicate {
                a,
                b,
                x: q.x,
                y: q.y,
            });
        }
    }
    // sweep over x-sorted boxes: segments against segments, points against segments
    #[derive(Clone, Copy)]
    enum Item {
        Seg([u32; 2]),
        Pt(u32),
    }
    let mut items: Vec<(f64, f64, Item)> = Vec::with_capacity(segs.len() + p.len());
    for &s in segs {
        let (a, b) = (p[s[0] as usize], p[s[1] as usize]);
        items.push((a.x.min(b.x), a.x.max(b.x), Item::Seg(s)));
    }
    for i in 0..p.len() {
        items.push((p[i].x, p[i].x, Item::Pt(i as u32)));
    }
    items.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let ybox = |it: &Item| -> (f64, f64) {
        match *it {
            Item::Seg(s) => {
                let (a, b) = (p[s[0] as usize], p[s[1] as usize]);
                (a.y.min(b.y), a.y.max(b.y))
            }
            Item::Pt(i) => (p[i as usize].y, p[i as usize].y),
        }
    };
    for i in 0..items.len() {
        let (_, xmax, a) = items[i];
        let ya = ybox(&a);
        for j in i + 1..items.len() {
            let (xmin_b, _, b) = items[j];
            if xmin_b > xmax {
                break;
            }
            let yb = ybox(&b);
            if yb.0 > ya.1 || yb.1 < ya.0 {
                continue;
            }
            match (a, b) {
                (Item::Seg(s), Item::Seg(t)) => {
                    if seg_conflict(p, s, t) {
                        return Err(Mesh2dError::Crossing { a: s, b: t });
                    }
                }
                (Item::Seg(s), Item::Pt(q)) | (Item::Pt(q), Item::Seg(s)) => {
                    if q != s[0] && q != s[1] {
                        let (sa, sb, pq) = (p[s[0] as usize], p[s[1] as usize], p[q as usize]);
                        if orient(sa, sb, pq) == 0.0 && in_box(sa, sb, pq) {
                            return Err(Mesh2dError::PointOnSegment { point: q, seg: s });
                        }
                    }
                }
                (Item::Pt(_), Item::Pt(_)) => {}
            }
        }
    }
    // points off the loops must be inside; constraints must run inside
    let mut on_loop = vec![false; p.len()];
    for l in &d.loops {
        for &i in l {
            on_loop[i as usize] = true;
        }
    }
    for i in 0..p.len() {
        if !on_loop[i] && !inside(p, &d.loops, p[i]) {
            return Err(Mesh2dError::Outside {
                point: i as u32,
                x: p[i].x,
                y: p[i].y,
            });
        }
    }
    for s in &d.constraints {
        let m = (p[s[0] as usize] + p[s[1] as usize]) * 0.5;
        if !inside(p, &d.loops, m) {
            return Err(Mesh2dError::ConstraintOutside { seg: *s });
        }
    }
    Ok(())
}

fn check_options(o: &Mesh2dOptions) -> Result<(), Mesh2dError> {
    let bad = |name, value, range| Err(Mesh2dError::BadOption { name, value, range });
    if !(o.accept_ratio > 1.0 && o.accept_ratio <= 10.0) {
        return bad("accept_ratio", o.accept_ratio, "(1, 10]");
    }
    if !(0.0..=35.0).contains(&o.angle_limit_deg) {
        return bad("angle_limit_deg", o.angle_limit_deg, "[0, 35]");
    }
    if !(o.min_distance > 0.0 && o.min_distance <= 1.0) {
        return bad("min_distance", o.min_distance, "(0, 1]");
    }
    if !(0.0..=1.0).contains(&o.improve_below) {
        return bad("improve_below", o.improve_below, "[0, 1]");
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// kernel

fn sp(p: DVec2) -> Point2<f64> {
    Point2::new(p.x, p.y)
}

fn dv(p: Point2<f64>) -> DVec2 {
    DVec2::new(p.x, p.y)
}

/// Seed the CDT of the input (`cdt`, its vertices the input points) with the equilateral lattice
/// of side `h` ([`Mesh2dOptions::lattice`]): rows `√3/2 · h` apart, every other row shifted by
/// `h/2`, from the corner of the input's bounding box; a lattice point is kept when it lies
/// at least [`LATTICE_CLEARANCE`]` · h` from every segment and input point (a uniform grid of
/// the segments, cells of that width), inside the domain (below), and where `size` is within
/// [`LATTICE_SIZE_TOLERANCE`] of `h` (asked last: a located field is slow off the domain, where
/// it searches for the nearest triangle). Kept points are inserted coarse to fine (the points whose
/// row and column indices are multiples of 2^[`LATTICE_LEVELS`] first, then of each lower
/// power of two; each level row by row, each row in the opposite direction to the last, each
/// insert hinted by the last vertex): row by row alone, every insert met the long fan of
/// triangles from the row's end to the far boundary, and the flips cost 3.5 µs a point;
/// coarse to fine, each insert changes a few triangles of its own level. Returns the number
/// inserted; 0 when the domain would get fewer than
/// [`LATTICE_MIN_POINTS`], when it fills less than an eighth of its bounding box (a thin
/// diagonal strip: the lattice would be mostly outside), or when the budget is smaller.
///
/// Inside is decided per lattice row by the parity of the loop sides it crosses left of the
/// point (the odd-winding rule of [`classify`]; locating each point in the input's CDT instead,
/// whose long thin triangles span the face, took 0.29 s for a 142k-point face against 0.01 s).
///
/// The lattice triangles are accepted as they are (equilateral at the size), so the frontal
/// insertion only fills the band between them and the boundary, from both sides. On a face of
/// the generated 250k-shell deck (uniform size, 146k points, 290k triangles; one thread): the
/// frontal insertion took 0.78–0.94 s, seeding 142k lattice points 0.09 s and the front
/// after it 0.05 s; the smoothing and re-Delaunay 0.52 → 0.19 s (the lattice points hardly
/// move); the whole mesh, lift and smooth stage of the deck 4.14 → 1.72 s.
fn seed_lattice(
    cdt: &mut Cdt,
    d: &Domain2d,
    segs: &[[u32; 2]],
    h: f64,
    size: &dyn Fn(DVec2) -> f64,
    budget: usize,
) -> Result<usize, Mesh2dError> {
    if !(h.is_finite() && h > 0.0) || d.points.is_empty() {
        return Ok(0);
    }
    let inside = classify(cdt, d);
    let mut area = 0.0;
    for f in cdt.fixed_inner_faces() {
        if inside[f.index()] {
            let [a, b, c] = cdt.face(f).positions().map(dv);
            area += 0.5 * (b - a).perp_dot(c - a);
        }
    }
    let row = h * 3f64.sqrt() / 2.0;
    let expected = area / (h * row);
    if expected.is_nan() || expected < LATTICE_MIN_POINTS as f64 || expected > budget as f64 {
        return Ok(0);
    }
    let (mut lo, mut hi) = (d.points[0], d.points[0]);
    for &p in &d.points {
        lo = lo.min(p);
        hi = hi.max(p);
    }
    let ext = hi - lo;
    let (nx, ny) = ((ext.x / h).ceil() + 2.0, (ext.y / row).ceil() + 1.0);
    if nx.is_nan() || ny.is_nan() || nx * ny > 8.0 * expected {
        return Ok(0);
    }
    let (nx, ny) = (nx as usize, ny as usize);
    // the segments and input points by grid cell (cells `clear` wide)
    let clear = LATTICE_CLEARANCE * h;
    let (gx, gy) = (
        (ext.x / clear).floor() as usize + 1,
        (ext.y / clear).floor() as usize + 1,
    );
    let cell = |p: DVec2| -> (usize, usize) {
        let q = (p - lo) / clear;
        (
            (q.x.max(0.0) as usize).min(gx - 1),
            (q.y.max(0.0) as usize).min(gy - 1),
        )
    };
    let mut count = vec![0u32; gx * gy + 1];
    let mut items: Vec<(usize, u32)> = Vec::new(); // (cell, item): item < segs.len() a segment
    let add = |a: DVec2, b: DVec2, item: u32, items: &mut Vec<(usize, u32)>| {
        let (c0, c1) = (cell(a.min(b)), cell(a.max(b)));
        for iy in c0.1..=c1.1 {
            for ix in c0.0..=c1.0 {
                items.push((iy * gx + ix, item));
            }
        }
    };
    for (k, sgm) in segs.iter().enumerate() {
        let (a, b) = (d.points[sgm[0] as usize], d.points[sgm[1] as usize]);
        add(a, b, k as u32, &mut items);
    }
    for (k, &p) in d.points.iter().enumerate() {
        add(p, p, (segs.len() + k) as u32, &mut items);
    }
    for &(c, _) in &items {
        count[c + 1] += 1;
    }
    for c in 0..gx * gy {
        count[c + 1] += count[c];
    }
    let mut fill = count.clone();
    let mut by_cell = vec![0u32; items.len()];
    for &(c, it) in &items {
        by_cell[fill[c] as usize] = it;
        fill[c] += 1;
    }
    let far = |p: DVec2| -> bool {
        let (cx, cy) = cell(p);
        for iy in cy.saturating_sub(1)..=(cy + 1).min(gy - 1) {
            for ix in cx.saturating_sub(1)..=(cx + 1).min(gx - 1) {
                let c = iy * gx + ix;
                for &it in &by_cell[count[c] as usize..count[c + 1] as usize] {
                    let it = it as usize;
                    let (a, b) = match segs.get(it) {
                        Some(sg) => (d.points[sg[0] as usize], d.points[sg[1] as usize]),
                        None => (d.points[it - segs.len()], d.points[it - segs.len()]),
                    };
                    if dist_point_segment(p.extend(0.0), a.extend(0.0), b.extend(0.0)) < clear {
                        return false;
                    }
                }
            }
        }
        true
    };
    // inside by the parity of the loop sides a row crosses left of the point (half-open in y,
    // as the exact odd-winding rule of `classify` for points off the loops: the kept points
    // are far from them)
    let mut cross: Vec<Vec<f64>> = vec![Vec::new(); ny];
    for lp in &d.loops {
        for k in 0..lp.len() {
            let (a, b) = (
                d.points[lp[k] as usize],
                d.points[lp[(k + 1) % lp.len()] as usize],
            );
            let (y0, y1) = (a.y.min(b.y), a.y.max(b.y));
            let j0 = (((y0 - lo.y) / row).floor().max(0.0) as usize).min(ny - 1);
            let j1 = (((y1 - lo.y) / row).ceil().max(0.0) as usize).min(ny - 1);
            for (j, xs) in cross.iter_mut().enumerate().take(j1 + 1).skip(j0) {
                let y = lo.y + j as f64 * row;
                if (a.y <= y) != (b.y <= y) {
                    xs.push(a.x + (y - a.y) * (b.x - a.x) / (b.y - a.y));
                }
            }
        }
    }
    for xs in &mut cross {
        xs.sort_unstable_by(f64::total_cmp);
    }
    // the kept points, coarse to fine, each level in serpentine row order
    let mut keep: Vec<DVec2> = Vec::new();
    let level_of = |i: usize, j: usize| (i | j | (1 << LATTICE_LEVELS)).trailing_zeros();
    for level in (0..=LATTICE_LEVELS).rev() {
        let step = 1usize << level;
        let rows: Vec<usize> = (0..ny).step_by(step).collect();
        let cols: Vec<usize> = (0..nx).step_by(step).collect();
        for (r, &j) in rows.iter().enumerate() {
            let y = lo.y + j as f64 * row;
            let shift = if j % 2 == 1 { 0.5 * h } else { 0.0 };
            for c in 0..cols.len() {
                let i = if r % 2 == 0 {
                    cols[c]
                } else {
                    cols[cols.len() - 1 - c]
                };
                if level_of(i, j) != level {
                    continue;
                }
                let p = DVec2::new(lo.x - h + shift + i as f64 * h, y);
                // the size last: the caller's field may be slow off the domain
                if far(p)
                    && cross[j].partition_point(|&x| x < p.x) % 2 == 1
                    && (size(p) - h).abs() <= LATTICE_SIZE_TOLERANCE * h
                {
                    keep.push(p);
                }
            }
        }
    }
    if keep.len() > budget {
        return Ok(0);
    }
    let mut last = None;
    let mut added = 0;
    for p in keep {
        let before = cdt.num_vertices();
        let v = insert_hinted(cdt, p, last, &|| format!("of the lattice point {p}"))?;
        if v.index() >= before {
            added += 1;
        }
        last = Some(v);
    }
    Ok(added)
}

/// Insert `p` into `cdt`, the walk starting at `hint` when there is one; `what` names the point
/// in the error.
fn insert_hinted(
    cdt: &mut Cdt,
    p: DVec2,
    hint: Option<FixedVertexHandle>,
    what: &dyn Fn() -> String,
) -> Result<FixedVertexHandle, Mesh2dError> {
    match hint {
        Some(h) => cdt.insert_with_hint(sp(p), h),
        None => cdt.insert(sp(p)),
    }
    .map_err(|e| Mesh2dError::Internal {
        what: format!("spade insertion {}: {e:?}", what()),
    })
}

/// The CDT of `pts` with `segs` as constraints; vertex `i` is point `i`.
///
/// Built by inserting the points one by one in input order (each walk starts at the point
/// before: loops are in order, so walks are short), then the constraints in input order.
/// spade's `try_bulk_load_cdt` is faster but not deterministic: it inserts the vertices its
/// hull sweep skips (points at the same angle from its centre, common on the straight sides of
/// mesh faces) and their constraints in the iteration order of a `std` hash set, which is
/// random per set. That changed the order of the CDT's faces from run to run (and, where the
/// skipped points are cocircular, could change which diagonal a square gets): car6's faces
/// were remeshed differently on every run.
fn build(pts: &[DVec2], segs: &[[u32; 2]]) -> Result<Cdt, Mesh2dError> {
    let mut cdt = Cdt::with_capacity(pts.len(), 3 * pts.len(), 2 * pts.len());
    let mut hint = None;
    for (i, &p) in pts.iter().enumerate() {
        let v = insert_hinted(&mut cdt, p, hint, &|| format!("of point {i}"))?;
        if v.index() != i {
            return Err(Mesh2dError::Internal {
                what: format!("CDT renumbered point {i} (as {})", v.index()),
            });
        }
        hint = Some(v);
    }
    for s in segs {
        let [a, b] = s.map(|k| FixedVertexHandle::from_index(k as usize));
        if cdt.try_add_constraint(a, b).is_empty() {
            return Err(Mesh2dError::Internal {
                what: format!("spade found constraint {}-{} in conflict", s[0], s[1]),
            });
        }
    }
    if cdt.num_vertices() != pts.len() {
        return Err(Mesh2dError::Internal {
            what: format!(
                "CDT has {} vertices for {} points",
                cdt.num_vertices(),
                pts.len()
            ),
        });
    }
    for (i, v) in cdt.vertices().enumerate() {
        if dv(v.position()) != pts[i] {
            return Err(Mesh2dError::Internal {
                what: format!("CDT renumbered point {i}"),
            });
        }
    }
    Ok(cdt)
}

/// Inside flag per inner face index (index 0 = outer face, false): components of faces joined
/// across non-constraint edges, each classified by the winding parity of one face's centroid.
fn classify(cdt: &Cdt, d: &Domain2d) -> Vec<bool> {
    // Parity flood from the outer face: crossing a loop segment toggles inside/outside; crossing
    // an interior constraint (a crease) or an ordinary edge does not. Topological, so a sliver
    // between nearly collinear boundary points and the convex hull is classified exactly (a
    // point-in-polygon test of its centroid can round to the wrong side).
    let mut loop_edges: Vec<(u32, u32)> = Vec::new();
    for l in &d.loops {
        for k in 0..l.len() {
            let (a, b) = (l[k], l[(k + 1) % l.len()]);
            loop_edges.push((a.min(b), a.max(b)));
        }
    }
    loop_edges.sort_unstable();
    let is_loop = |a: u32, b: u32| loop_edges.binary_search(&(a.min(b), a.max(b))).is_ok();
    let nf = cdt.num_all_faces();
    let mut state = vec![0u8; nf]; // 0 unseen, 1 inside, 2 outside
    state[cdt.outer_face().fix().index()] = 2;
    let mut stack = Vec::new();
    // seed: the inner faces on the convex hull, seen from the outer face
    for e in cdt.convex_hull() {
        let Some(n) = e.rev().face().as_inner() else {
            continue;
        };
        let n = n.fix();
        if state[n.index()] != 0 {
            continue;
        }
        let [a, b] = [e.from(), e.to()].map(|v| v.fix().index() as u32);
        let toggle = e.is_constraint_edge() && is_loop(a, b);
        state[n.index()] = if toggle { 1 } else { 2 };
        stack.push(n);
    }
    while let Some(h) = stack.pop() {
        let here = state[h.index()];
        for e in cdt.face(h).adjacent_edges() {
            let Some(n) = e.rev().face().as_inner() else {
                continue;
            };
            let n = n.fix();
            if state[n.index()] != 0 {
                continue;
            }
            let [a, b] = [e.from(), e.to()].map(|v| v.fix().index() as u32);
            let toggle = e.is_constraint_edge() && is_loop(a, b);
            state[n.index()] = if toggle { 3 - here } else { here };
            stack.push(n);
        }
    }
    state.into_iter().map(|s| s == 1).collect()
}

/// A heap entry: a face by its vertex triple (smallest first, counter-clockwise), keyed by badness.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Item {
    bad: f64,
    tri: [u32; 3],
    /// The face index the triangle had when pushed (not part of the order): a triangle keeps
    /// its index while it exists and, once gone, never comes back (every triangle an insertion
    /// makes has the new vertex), so the item is live exactly when that face still has `tri`.
    face: FixedFaceHandle<InnerTag>,
}
impl Eq for Item {}
impl Ord for Item {
    fn cmp(&self, o: &Self) -> Ordering {
        self.bad
            .total_cmp(&o.bad)
            .then_with(|| o.tri.cmp(&self.tri))
    }
}
impl PartialOrd for Item {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

fn canon(v: [u32; 3]) -> [u32; 3] {
    let k = (0..3).min_by_key(|&i| v[i]).unwrap_or(0);
    [v[k], v[(k + 1) % 3], v[(k + 2) % 3]]
}

/// Candidate points of one face (at most three front points and the circumcentre).
type Cands = smallvec::SmallVec<[DVec2; 4]>;

/// Where a straight walk ends ([`Mesher::walk`]).
enum Walk {
    /// Strictly inside this face.
    Face(FixedFaceHandle<InnerTag>),
    /// On this edge (not at an end).
    Edge(spade::handles::FixedDirectedEdgeHandle),
    /// The walk crosses a segment or leaves the triangulation.
    Blocked,
    /// A degenerate case: decide otherwise.
    Unsure,
}

struct Mesher<'a> {
    size: &'a dyn Fn(DVec2) -> f64,
    /// The cross field (angle of one of its four directions, radians) of a mesh for quads:
    /// points go on a square grid along it (see [`triangulate_for_quads`]).
    cross: Option<&'a dyn Fn(DVec2) -> f64>,
    /// `sin(angle_limit_deg)`.
    sin_limit: f64,
    /// The vertex triple last pushed for each face index and not popped since (a face already in
    /// the heap with the same triangle, hence the same key, is not pushed again).
    queued: Vec<[u32; 3]>,
    /// Acceptance of the vertex triple each face index had when last judged (by
    /// [`Mesher::push_unaccepted`]), so [`Mesher::candidates`] need not judge its neighbours
    /// again.
    judged: Vec<([u32; 3], bool)>,
    /// Faces popped and left unaccepted (no front yet, or no admissible point): with the faces
    /// never popped being accepted ones, the unaccepted faces a sweep revisits are those of them
    /// that still exist.
    skipped: Vec<(FixedFaceHandle<InnerTag>, [u32; 3])>,
    o: &'a Mesh2dOptions,
    cdt: Cdt,
    added: usize,
    refused: usize,
    budget_hit: bool,
}

impl Mesher<'_> {
    fn h(&self, p: DVec2) -> Result<f64, Mesh2dError> {
        let v = (self.size)(p);
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(Mesh2dError::BadSize {
                x: p.x,
                y: p.y,
                value: v,
            })
        }
    }

    fn pos(&self, f: FixedFaceHandle<InnerTag>) -> [DVec2; 3] {
        self.cdt.face(f).positions().map(dv)
    }

    /// Ratio of circumradius to the target one (`h/√3`), and whether the face is accepted.
    fn badness(&self, f: FixedFaceHandle<InnerTag>) -> Result<(f64, bool), Mesh2dError> {
        self.badness_of(self.pos(f))
    }

    /// [`Mesher::badness`] of the triangle `t` (counter-clockwise positions).
    fn badness_of(&self, t: [DVec2; 3]) -> Result<(f64, bool), Mesh2dError> {
        let g = (t[0] + t[1] + t[2]) / 3.0;
        let h = self.h(g)?;
        // no trigonometry: sin(smallest angle) = 2 area / (product of the two longest sides);
        // the smallest angle is below 60 degrees, where sin is monotone
        let (a2, b2, c2) = (
            t[0].distance_squared(t[1]),
            t[1].distance_squared(t[2]),
            t[2].distance_squared(t[0]),
        );
        let area2 = (t[1] - t[0]).perp_dot(t[2] - t[0]);
        if !(area2 > 0.0 && area2.is_finite()) {
            return Ok((f64::INFINITY, false));
        }
        // the circumradius from the circumcentre (as the candidates use it): congruent
        // triangles of regular layouts get the same heap key bit for bit
        // the target is the equilateral triangle of side h, or for quads the right isosceles
        // triangle of legs h (half a square)
        let r = circumcircle(t).map(|c| c.1).unwrap_or(f64::INFINITY);
        let rho = if self.cross.is_some() {
            r / (FRAC_1_SQRT_2 * h)
        } else {
            r * 3f64.sqrt() / h
        };
        let sin_min = area2 / (a2 * b2).max(b2 * c2).max(c2 * a2).sqrt();
        // within rounding of the limit (regular layouts sit exactly on 30 degrees), decide with
        // the arc-cosine as the report does
        const TIE: f64 = 1e-9;
        let angle_ok = if (sin_min - self.sin_limit).abs() <= TIE {
            angles_deg(t) >= self.o.angle_limit_deg
        } else {
            sin_min >= self.sin_limit
        };
        Ok((rho, rho <= self.o.accept_ratio && angle_ok))
    }

    /// The face that had the (canonical) triangle `tri` at index `face`, while it still has it
    /// (see [`Item::face`]).
    fn live(
        &self,
        face: FixedFaceHandle<InnerTag>,
        tri: [u32; 3],
    ) -> Option<FixedFaceHandle<InnerTag>> {
        let vs = self.cdt.face(face).vertices();
        (canon(vs.map(|v| v.fix().index() as u32)) == tri).then_some(face)
    }

    /// Whether face `f` is accepted: the recorded judgement of its triangle when there is one,
    /// else [`Mesher::badness`].
    fn accepted(&self, f: FixedFaceHandle<InnerTag>) -> Result<bool, Mesh2dError> {
        let tri = canon(self.cdt.face(f).vertices().map(|v| v.fix().index() as u32));
        match self.judged.get(f.index()) {
            Some(&(t, ok)) if t == tri => Ok(ok),
            _ => Ok(self.badness(f)?.1),
        }
    }

    /// Straight walk (exact `orient2d`) from `g`, strictly inside face `from`, to `x`: the face or
    /// edge holding `x`, or [`Walk::Blocked`] when the segment crosses a segment (constraint) or
    /// leaves the triangulation. Local (a few faces), unlike spade's line iterator, which first
    /// locates `g` from the last used vertex. Degenerate cases (the segment through a vertex, `x`
    /// on a vertex, `g` not strictly inside) give [`Walk::Unsure`].
    fn walk(&self, from: FixedFaceHandle<InnerTag>, g: DVec2, x: DVec2) -> Walk {
        let t = self.pos(from);
        if !(orient(t[0], t[1], g) > 0.0
            && orient(t[1], t[2], g) > 0.0
            && orient(t[2], t[0], g) > 0.0)
        {
            return Walk::Unsure;
        }
        let mut f = self.cdt.face(from);
        for _ in 0..100_000 {
            let es = f.adjacent_edges();
            let ps = f.positions().map(dv);
            let o = [0, 1, 2].map(|k| orient(ps[k], ps[(k + 1) % 3], x));
            if o.iter().all(|&v| v >= 0.0) {
                let zeros = o.iter().filter(|&&v| v == 0.0).count();
                return match zeros {
                    0 => Walk::Face(f.fix()),
                    1 => {
                        let k = o.iter().position(|&v| v == 0.0).unwrap_or(0);
                        Walk::Edge(es[k].fix())
                    }
                    _ => Walk::Unsure,
                };
            }
            let mut exit = None;
            for k in 0..3 {
                if o[k] < 0.0 {
                    let sa = orient(g, x, ps[k]);
                    let sb = orient(g, x, ps[(k + 1) % 3]);
                    if sa == 0.0 || sb == 0.0 {
                        return Walk::Unsure;
                    }
                    if (sa > 0.0) != (sb > 0.0) {
                        exit = Some(k);
                        break;
                    }
                }
            }
            let Some(k) = exit else {
                return Walk::Unsure;
            };
            if es[k].is_constraint_edge() {
                return Walk::Blocked;
            }
            match es[k].rev().face().as_inner() {
                Some(n) => f = n,
                None => return Walk::Blocked,
            }
        }
        Walk::Unsure
    }

    /// Whether point `x`, proposed from face `from`, may be inserted.
    fn admissible(&self, from: FixedFaceHandle<InnerTag>, x: DVec2) -> Result<bool, Mesh2dError> {
        if !x.is_finite() {
            return Ok(false);
        }
        let fh = self.cdt.face(from);
        let t = self.pos(from);
        // strictly inside `from` (exact): reachable and located without a walk
        let in_from = orient(t[0], t[1], x) > 0.0
            && orient(t[1], t[2], x) > 0.0
            && orient(t[2], t[0], x) > 0.0;
        let mut faces = [None, None];
        if in_from {
            faces[0] = Some(from);
        } else {
            let g = (t[0] + t[1] + t[2]) / 3.0;
            match self.walk(from, g, x) {
                Walk::Blocked => return Ok(false),
                Walk::Face(f) => faces[0] = Some(f),
                Walk::Edge(e) => {
                    let e = self.cdt.directed_edge(e);
                    if e.is_constraint_edge() {
                        return Ok(false);
                    }
                    faces = [e.face(), e.rev().face()].map(|f| f.as_inner().map(|f| f.fix()));
                }
                Walk::Unsure => {
                    // a degenerate walk (through a vertex): spade's line iterator and locate
                    if x != g && self.cdt.intersects_constraint(sp(g), sp(x)) {
                        return Ok(false);
                    }
                    let hint = fh.vertices()[0].fix();
                    match self.cdt.locate_with_hint(sp(x), hint) {
                        PositionInTriangulation::OnFace(f) => faces[0] = Some(f),
                        PositionInTriangulation::OnEdge(e) => {
                            let e = self.cdt.directed_edge(e);
                            if e.is_constraint_edge() {
                                return Ok(false);
                            }
                            faces =
                                [e.face(), e.rev().face()].map(|f| f.as_inner().map(|f| f.fix()));
                        }
                        _ => return Ok(false),
                    }
                }
            }
        }
        let hx = self.h(x)?;
        let dmin2 = (self.o.min_distance * hx).powi(2);
        for f in faces.into_iter().flatten() {
            let fh = self.cdt.face(f);
            let [e0, e1, e2] = fh.adjacent_edges();
            let near = [
                Some(fh),
                e0.rev().face().as_inner(),
                e1.rev().face().as_inner(),
                e2.rev().face().as_inner(),
            ];
            for nf in near.into_iter().flatten() {
                for v in nf.vertices() {
                    if dv(v.position()).distance_squared(x) < dmin2 {
                        return Ok(false);
                    }
                }
                for e in nf.adjacent_edges() {
                    if e.is_constraint_edge() {
                        let [a, b] = e.positions().map(dv);
                        if (a - x).dot(b - x) <= 0.0 {
                            return Ok(false);
                        }
                    }
                }
            }
        }
        Ok(true)
    }

    /// Candidate points for an unaccepted face: Rebay points on its front edges (shortest first),
    /// then (when `forced`, or when no front point stays in the circumcircle) its circumcentre.
    /// Also says whether the face has a front edge (a segment or an accepted neighbour); without
    /// one and not `forced`, no candidate is given (the face waits for the front).
    fn candidates(
        &self,
        f: FixedFaceHandle<InnerTag>,
        forced: bool,
    ) -> Result<(bool, Cands), Mesh2dError> {
        let fh = self.cdt.face(f);
        let t = self.pos(f);
        let Some((cc, r)) = circumcircle(t) else {
            return Ok((false, Cands::new()));
        };
        let mut fronts: smallvec::SmallVec<[(f64, DVec2, DVec2); 3]> = Default::default();
        for e in fh.adjacent_edges() {
            let front = if e.is_constraint_edge() {
                true
            } else {
                match e.rev().face().as_inner() {
                    Some(n) => self.accepted(n.fix())?,
                    None => false,
                }
            };
            if front {
                let [a, b] = e.positions().map(dv);
                fronts.push(((b - a).length(), a, b));
            }
        }
        fronts.sort_by(|x, y| x.0.total_cmp(&y.0));
        let mut out = Cands::new();
        if let Some(cross) = self.cross {
            self.grid_candidates(cross, &fronts, cc, r, &mut out)?;
        }
        for &(l, a, b) in &fronts {
            let m = (a + b) * 0.5;
            // inward normal: the face is on the left of a→b (counter-clockwise)
            let n = (b - a).perp() / l;
            let half = 0.5 * l;
            let q = (cc - m).dot(n);
            let hm = self.h(m)? / 3f64.sqrt();
            let rho_m = if q > 0.0 {
                hm.max(half).min((half * half + q * q) / (2.0 * q))
            } else {
                hm.max(half)
            };
            let dist = rho_m + (rho_m * rho_m - half * half).max(0.0).sqrt();
            let x = m + n * dist;
            // stay inside the old circumcircle so the face is destroyed
            if x.distance(cc) < r {
                out.push(x);
            }
        }
        if !forced && fronts.is_empty() {
            return Ok((false, out));
        }
        if forced || out.is_empty() {
            out.push(cc);
        }
        Ok((true, out))
    }

    /// Square-grid candidates of a mesh for quads (Remacle et al. 2013, the L∞ frontal point
    /// placement): for each front edge `a → b`, the points `a + h u` and `b + h u` for the four
    /// directions `u` of the cross field at its midpoint, on the face's side of the edge and
    /// inside its circumcircle, best first by how far their L∞ distances (in the cross frame) to
    /// `a` and `b` are from `h`: an edge along the field gets the square's far corners, a
    /// diagonal its third corner, so the triangles are halves of squares.
    fn grid_candidates(
        &self,
        cross: &dyn Fn(DVec2) -> f64,
        fronts: &[(f64, DVec2, DVec2)],
        cc: DVec2,
        r: f64,
        out: &mut Cands,
    ) -> Result<(), Mesh2dError> {
        let mut best: smallvec::SmallVec<[(f64, DVec2); 8]> = Default::default();
        for &(l, a, b) in fronts {
            let m = (a + b) * 0.5;
            let n = (b - a).perp() / l;
            let th = cross(m);
            if !th.is_finite() {
                continue;
            }
            let ex = DVec2::new(th.cos(), th.sin());
            let ey = ex.perp();
            let linf = |d: DVec2| d.dot(ex).abs().max(d.dot(ey).abs());
            // an edge along the field makes a square of its own length (within a factor of
            // the size), so a boundary spaced off the size still starts a row of squares
            let hs = self.h(m)?;
            let along = linf(b - a) / l > ALIGNED_COS;
            let h = if along && l > 0.5 * hs && l < 2.0 * hs {
                l
            } else {
                hs
            };
            for base in [a, b] {
                for u in [ex, ey, -ex, -ey] {
                    let x = base + u * h;
                    if (x - a).dot(n) < 0.3 * h || x.distance(cc) >= r {
                        continue;
                    }
                    let score = ((linf(x - a) - h).abs() + (linf(x - b) - h).abs()) / h;
                    if score > 0.6 {
                        continue;
                    }
                    if best
                        .iter()
                        .any(|&(_, y)| y.distance_squared(x) < 1e-6 * h * h)
                    {
                        continue;
                    }
                    best.push((score, x));
                }
            }
        }
        best.sort_by(|x, y| {
            x.0.total_cmp(&y.0)
                .then(x.1.x.total_cmp(&y.1.x))
                .then(x.1.y.total_cmp(&y.1.y))
        });
        out.extend(best.into_iter().map(|(_, x)| x));
        Ok(())
    }

    /// Push the unaccepted faces of the star of the new vertex `v`, and the faces across its
    /// outer sides that may have gained a front (the star face on that side is accepted; in
    /// `forced` sweeps, all of them).
    fn push_star(
        &mut self,
        v: FixedVertexHandle,
        heap: &mut BinaryHeap<Item>,
        forced: bool,
    ) -> Result<(), Mesh2dError> {
        type Pair = (FixedFaceHandle<InnerTag>, Option<FixedFaceHandle<InnerTag>>);
        let mut faces: smallvec::SmallVec<[Pair; 12]> = Default::default();
        for e in self.cdt.vertex(v).out_edges() {
            if let Some(f) = e.face().as_inner() {
                // the star's other faces are pushed by their own out-edge; only the face across
                // the side opposite `v` can have changed its front status
                let opp = e.next();
                let n = if opp.is_constraint_edge() {
                    None
                } else {
                    opp.rev().face().as_inner().map(|n| n.fix())
                };
                faces.push((f.fix(), n));
            }
        }
        for (f, n) in faces {
            let accepted = self.push_unaccepted(f, heap)?;
            if let Some(n) = n {
                if accepted || forced {
                    self.push_unaccepted(n, heap)?;
                }
            }
        }
        Ok(())
    }

    /// Push `f` unless it is accepted (acceptance depends on the face alone, so an accepted face
    /// never needs a visit). Returns whether it is accepted.
    fn push_unaccepted(
        &mut self,
        f: FixedFaceHandle<InnerTag>,
        heap: &mut BinaryHeap<Item>,
    ) -> Result<bool, Mesh2dError> {
        let vs = self.cdt.face(f).vertices();
        let tri = canon(vs.map(|v| v.fix().index() as u32));
        let k = f.index();
        if k >= self.queued.len() {
            self.queued
                .resize(self.cdt.num_all_faces().max(k + 1), [NONE; 3]);
        }
        if self.queued[k] == tri {
            return Ok(false);
        }
        let (bad, ok) = self.badness_of(vs.map(|v| dv(v.position())))?;
        if k >= self.judged.len() {
            self.judged
                .resize(self.cdt.num_all_faces().max(k + 1), ([NONE; 3], false));
        }
        self.judged[k] = (tri, ok);
        if !ok {
            self.queued[k] = tri;
            heap.push(Item { bad, tri, face: f });
        }
        Ok(ok)
    }

    /// Process the heap; `forced` lets faces without a front use their circumcentre.
    fn run(&mut self, heap: &mut BinaryHeap<Item>, forced: bool) -> Result<usize, Mesh2dError> {
        let mut inserted = 0;
        while let Some(it) = heap.pop() {
            let Some(f) = self.live(it.face, it.tri) else {
                continue;
            };
            if let Some(q) = self.queued.get_mut(f.index()) {
                *q = [NONE; 3];
            }
            // the same triangle as when pushed, so still unaccepted
            let (has_front, cands) = self.candidates(f, forced)?;
            if !has_front && !forced {
                self.skipped.push((it.face, it.tri));
                continue;
            }
            let mut done = false;
            for x in cands {
                if self.admissible(f, x)? {
                    if self.added >= self.o.max_new_points {
                        self.budget_hit = true;
                        return Ok(inserted);
                    }
                    let before = self.cdt.num_vertices();
                    let hint = self.cdt.face(f).vertices()[0].fix();
                    let v = self.cdt.insert_with_hint(sp(x), hint).map_err(|e| {
                        Mesh2dError::Internal {
                            what: format!("spade insert: {e:?}"),
                        }
                    })?;
                    if v.index() < before {
                        continue; // landed on an existing vertex: nothing added
                    }
                    self.added += 1;
                    inserted += 1;
                    self.push_star(v, heap, forced)?;
                    done = true;
                    break;
                }
            }
            if !done {
                self.refused += 1;
                self.skipped.push((it.face, it.tri));
            }
        }
        Ok(inserted)
    }
}

// ---------------------------------------------------------------------------------------------
// improvement: the inside triangles with adjacency, edge flips and point moves

/// No neighbour: the side is a segment (loop side or constraint), never flipped.
const NONE: u32 = u32::MAX;

/// Index of a triangle in [`TriMesh`] (hot arrays are indexed by `u32`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
struct TriId(u32);

impl TriId {
    #[inline]
    fn ix(self) -> usize {
        self.0 as usize
    }
}

/// The inside triangles of the CDT with their neighbours, for the improvement phase (spade has no
/// vertex move: the points move here and local flips keep the mesh Delaunay, instead of a CDT
/// rebuild per smoothing pass).
struct TriMesh {
    /// Counter-clockwise triangles (point indices).
    tris: Vec<[u32; 3]>,
    /// `nbr[t][k]`: the triangle across side `k` (`tris[t][k]` → `tris[t][k + 1]`), or [`NONE`]
    /// for a segment.
    nbr: Vec<[u32; 3]>,
    /// Star of every point: `star[star_off[i]..star_off[i + 1]]` are the triangles around `i`.
    star_off: Vec<u32>,
    /// See `star_off`.
    star: Vec<TriId>,
}

impl TriMesh {
    fn from_cdt(cdt: &Cdt, inside: &[bool]) -> TriMesh {
        let mut id = vec![NONE; cdt.num_all_faces()];
        let mut tris = Vec::with_capacity(cdt.num_inner_faces());
        for f in cdt.inner_faces() {
            if inside[f.fix().index()] {
                id[f.fix().index()] = tris.len() as u32;
                tris.push(f.vertices().map(|v| v.fix().index() as u32));
            }
        }
        let mut nbr = vec![[NONE; 3]; tris.len()];
        for f in cdt.inner_faces() {
            let t = id[f.fix().index()];
            if t == NONE {
                continue;
            }
            for (k, e) in f.adjacent_edges().iter().enumerate() {
                if e.is_constraint_edge() {
                    continue;
                }
                if let Some(n) = e.rev().face().as_inner() {
                    nbr[t as usize][k] = id[n.fix().index()];
                }
            }
        }
        let mut m = TriMesh {
            tris,
            nbr,
            star_off: Vec::new(),
            star: Vec::new(),
        };
        m.stars(cdt.num_vertices());
        m
    }

    /// Rebuild the point stars (counting sort by point, triangles in index order).
    fn stars(&mut self, np: usize) {
        let mut off = vec![0u32; np + 1];
        for t in &self.tris {
            for &i in t {
                off[i as usize + 1] += 1;
            }
        }
        for i in 0..np {
            off[i + 1] += off[i];
        }
        let mut fill = off.clone();
        let mut star = vec![TriId(0); off[np] as usize];
        for (t, tri) in self.tris.iter().enumerate() {
            for &i in tri {
                star[fill[i as usize] as usize] = TriId(t as u32);
                fill[i as usize] += 1;
            }
        }
        self.star_off = off;
        self.star = star;
    }

    fn star_of(&self, i: usize) -> &[TriId] {
        &self.star[self.star_off[i] as usize..self.star_off[i + 1] as usize]
    }

    /// The two other corners `(b, c)` of triangle `t` seen from its corner `i` (counter-clockwise
    /// `i, b, c`).
    #[inline]
    fn opposite(&self, t: TriId, i: u32) -> (u32, u32) {
        let v = self.tris[t.ix()];
        if v[0] == i {
            (v[1], v[2])
        } else if v[1] == i {
            (v[2], v[0])
        } else {
            (v[0], v[1])
        }
    }

    /// Worst scaled Jacobian of the star of `i` with `i` at `x`, or `None` when a triangle of the
    /// star would not be strictly counter-clockwise (exact).
    fn star_quality(&self, pts: &[DVec2], i: u32, x: DVec2) -> Option<f64> {
        self.star_min_sum(pts, i, x).map(|q| q.0)
    }

    /// Worst and summed scaled Jacobian of the star of `i` with `i` at `x` (`None` as in
    /// [`TriMesh::star_quality`]).
    fn star_min_sum(&self, pts: &[DVec2], i: u32, x: DVec2) -> Option<(f64, f64)> {
        let (mut q, mut sum) = (f64::INFINITY, 0.0);
        for &t in self.star_of(i as usize) {
            let (b, c) = self.opposite(t, i);
            let (pb, pc) = (pts[b as usize], pts[c as usize]);
            if orient(x, pb, pc) <= 0.0 {
                return None;
            }
            let s = sj([x, pb, pc]);
            q = q.min(s);
            sum += s;
        }
        Some((q, sum))
    }

    /// Side of `u` facing `t`.
    #[inline]
    fn side_to(&self, u: u32, t: u32) -> Option<usize> {
        (0..3).find(|&j| self.nbr[u as usize][j] == t)
    }

    /// The flip of side `k` of `t`: `(a, b, c, d, u, j)` with `t = (a, b, c)`, `u = (b, a, d)`
    /// and `j` the side of `u` facing `t`; `None` for a segment.
    #[inline]
    fn quad(&self, t: u32, k: usize) -> Option<(u32, u32, u32, u32, u32, usize)> {
        let u = self.nbr[t as usize][k];
        if u == NONE {
            return None;
        }
        let j = self.side_to(u, t)?;
        let tv = self.tris[t as usize];
        let d = self.tris[u as usize][(j + 2) % 3];
        Some((tv[k], tv[(k + 1) % 3], tv[(k + 2) % 3], d, u, j))
    }

    /// Flip side `k` of `t` (not a segment) when both new triangles are strictly
    /// counter-clockwise (exact); the stars are stale afterwards. Returns whether it flipped.
    fn flip(&mut self, pts: &[DVec2], t: u32, k: usize) -> bool {
        let Some((a, b, c, d, u, j)) = self.quad(t, k) else {
            return false;
        };
        let p = |i: u32| pts[i as usize];
        if orient(p(c), p(a), p(d)) <= 0.0 || orient(p(d), p(b), p(c)) <= 0.0 {
            return false;
        }
        let (ti, ui) = (t as usize, u as usize);
        let nb_bc = self.nbr[ti][(k + 1) % 3];
        let nb_ca = self.nbr[ti][(k + 2) % 3];
        let nb_ad = self.nbr[ui][(j + 1) % 3];
        let nb_db = self.nbr[ui][(j + 2) % 3];
        let s_bc = if nb_bc == NONE {
            None
        } else {
            self.side_to(nb_bc, t)
        };
        let s_ad = if nb_ad == NONE {
            None
        } else {
            self.side_to(nb_ad, u)
        };
        self.tris[ti] = [c, a, d];
        self.nbr[ti] = [nb_ca, nb_ad, u];
        self.tris[ui] = [d, b, c];
        self.nbr[ui] = [nb_db, nb_bc, t];
        if let Some(s) = s_bc {
            self.nbr[nb_bc as usize][s] = u;
        }
        if let Some(s) = s_ad {
            self.nbr[nb_ad as usize][s] = t;
        }
        true
    }

    /// Lawson flips from the sides in `stack` until every non-segment side is locally Delaunay
    /// (exact `incircle`): the constrained Delaunay triangulation of the moved points, as a CDT
    /// rebuild would give (up to cocircular ties). Returns the number of flips.
    fn delaunay(&mut self, pts: &[DVec2], stack: &mut Vec<(u32, u8)>) -> usize {
        let mut flips = 0;
        // Lawson flips terminate; the cap only guards against a kernel bug
        let cap = 20 * self.tris.len() + 1000;
        while let Some((t, k)) = stack.pop() {
            let Some((a, b, c, d, u, _)) = self.quad(t, k as usize) else {
                continue;
            };
            let p = |i: u32| c2(pts[i as usize]);
            if incircle(p(a), p(b), p(c), p(d)) <= 0.0 {
                continue;
            }
            if self.flip(pts, t, k as usize) {
                flips += 1;
                if flips > cap {
                    break;
                }
                stack.extend([(t, 0), (t, 1), (u, 0), (u, 1)]);
            }
        }
        flips
    }

    /// Every side of the stars of the points in `moved` (for [`TriMesh::delaunay`]).
    /// Each side once (the side between two touched triangles from the lower index).
    fn sides_around(&self, moved: &[u32], stack: &mut Vec<(u32, u8)>) {
        let mut touched = vec![false; self.tris.len()];
        for &i in moved {
            for &t in self.star_of(i as usize) {
                touched[t.ix()] = true;
            }
        }
        for (t, &on) in touched.iter().enumerate() {
            if !on {
                continue;
            }
            for k in 0..3u8 {
                let u = self.nbr[t][k as usize];
                if u != NONE && (!touched[u as usize] || (t as u32) < u) {
                    stack.push((t as u32, k));
                }
            }
        }
    }
}

#[inline]
fn c2(p: DVec2) -> Coord<f64> {
    c(p)
}

/// Faces of at least this many triangles have their new points and triangles renumbered in
/// Z-order of their UV positions after the 2D smoothing (`spatial_order`). Below it a face's
/// arrays stay within the caches whatever their order, and the renumbering would only change the
/// order the 3D smoothing and the pairing visit them in (their results move by chance, up or
/// down); above it the renumbering keeps the later stages' cost per element from growing with
/// the face (the recombination of the 1M-shell generated panel, 8 faces of 250 000 triangles:
/// 17.6 → 12.0 s).
pub const SPATIAL_ORDER_FROM: usize = 1 << 16;

/// Morton (Z-order) key of `p` in the box `lo + [0, 1/inv]²`: 16 bits per axis, interleaved.
fn morton(p: DVec2, lo: DVec2, inv: DVec2) -> u32 {
    fn spread(v: u32) -> u32 {
        let mut x = v & 0xffff;
        x = (x | (x << 8)) & 0x00ff_00ff;
        x = (x | (x << 4)) & 0x0f0f_0f0f;
        x = (x | (x << 2)) & 0x3333_3333;
        (x | (x << 1)) & 0x5555_5555
    }
    let q = ((p - lo) * inv * 65535.0).clamp(DVec2::ZERO, DVec2::splat(65535.0));
    spread(q.x as u32) | (spread(q.y as u32) << 1)
}

/// Renumber the new points (`n0..`, the input points keep their indices) and the triangles in
/// Z-order of their UV positions (centroids), ties by the old index. The frontal insertion adds
/// points worst triangle first, all over the face, so in insertion order the points of one
/// star lie far apart in memory; on a face of a few hundred thousand triangles every later stage
/// (lift, 3D smoothing, recombination, stitch) then waits on cache misses, and its cost per
/// element grows with the face. In Z-order a star's points and triangles are mostly close in memory.
fn spatial_order(pts: &mut [DVec2], n0: usize, m: &mut TriMesh) {
    if pts.is_empty() {
        return;
    }
    let (mut lo, mut hi) = (pts[0], pts[0]);
    for &p in pts.iter() {
        lo = lo.min(p);
        hi = hi.max(p);
    }
    let ext = (hi - lo).max(DVec2::splat(f64::MIN_POSITIVE));
    let inv = DVec2::ONE / ext;
    // points: old index → new index
    let mut order: Vec<(u32, u32)> = (n0..pts.len())
        .map(|i| (morton(pts[i], lo, inv), i as u32))
        .collect();
    order.sort_unstable();
    let mut new_of: Vec<u32> = (0..pts.len() as u32).collect();
    let old = pts.to_vec();
    for (k, &(_, i)) in order.iter().enumerate() {
        let ni = n0 + k;
        new_of[i as usize] = ni as u32;
        pts[ni] = old[i as usize];
    }
    for t in m.tris.iter_mut() {
        *t = t.map(|i| new_of[i as usize]);
    }
    // triangles: by the key of their centroid
    let mut torder: Vec<(u32, u32)> = m
        .tris
        .iter()
        .enumerate()
        .map(|(t, v)| {
            let c = (pts[v[0] as usize] + pts[v[1] as usize] + pts[v[2] as usize]) / 3.0;
            (morton(c, lo, inv), t as u32)
        })
        .collect();
    torder.sort_unstable();
    let mut tnew = vec![0u32; m.tris.len()];
    for (k, &(_, t)) in torder.iter().enumerate() {
        tnew[t as usize] = k as u32;
    }
    let tris: Vec<[u32; 3]> = torder.iter().map(|&(_, t)| m.tris[t as usize]).collect();
    let nbr: Vec<[u32; 3]> = torder
        .iter()
        .map(|&(_, t)| m.nbr[t as usize].map(|u| if u == NONE { NONE } else { tnew[u as usize] }))
        .collect();
    m.tris = tris;
    m.nbr = nbr;
    m.stars(pts.len());
}

/// The new points the Laplacian passes of a face seeded with `seeded` lattice points (indices
/// `n0..n0 + seeded`, inserted right after the input points) move, ascending: every new point
/// but the lattice points farther than [`LATTICE_SMOOTHED_RINGS`] rings from a new point that
/// is not one. `None` (every new point) without a lattice.
fn smoothed_points(m: &TriMesh, n: usize, n0: usize, seeded: usize) -> Option<Vec<u32>> {
    if seeded == 0 {
        return None;
    }
    let lattice = |i: usize| (n0..n0 + seeded).contains(&i);
    // rings out from the points that are not lattice points (the input points count: the
    // band between them and the lattice is frontal)
    let mut near: Vec<bool> = (0..n).map(|i| !lattice(i)).collect();
    for _ in 0..LATTICE_SMOOTHED_RINGS {
        let mut next = near.clone();
        for i in n0..n0 + seeded.min(n - n0) {
            if near[i] {
                continue;
            }
            next[i] = m.star_of(i).iter().any(|&t| {
                let (b, c) = m.opposite(t, i as u32);
                near[b as usize] || near[c as usize]
            });
        }
        near = next;
    }
    Some((n0..n).filter(|&i| near[i]).map(|i| i as u32).collect())
}

/// One Gauss–Seidel pass of Laplacian smoothing over the new points (index order): a move (full
/// step, then halved twice) is taken only when the star stays strictly counter-clockwise and its
/// worst scaled Jacobian does not decrease. Returns the moved points.
fn laplace_pass(m: &TriMesh, pts: &mut [DVec2], n0: usize) -> Vec<u32> {
    laplace_points(m, pts, n0..pts.len())
}

/// [`laplace_pass`] over the given new points only, in the given order.
fn laplace_points(
    m: &TriMesh,
    pts: &mut [DVec2],
    points: impl IntoIterator<Item = usize>,
) -> Vec<u32> {
    let mut moved = Vec::new();
    for i in points {
        let iu = i as u32;
        let p = pts[i];
        let st = m.star_of(i);
        if st.is_empty() {
            continue;
        }
        let mut target = DVec2::ZERO;
        for &t in st {
            target += pts[m.opposite(t, iu).0 as usize];
        }
        target /= st.len() as f64;
        let full = p + (target - p);
        // the star at `p` and at the full step in one sweep over it
        let (mut q0, mut q1) = (f64::INFINITY, Some(f64::INFINITY));
        let mut valid = true;
        for &t in st {
            let (b, c) = m.opposite(t, iu);
            let (pb, pc) = (pts[b as usize], pts[c as usize]);
            if orient(p, pb, pc) <= 0.0 {
                valid = false;
                break;
            }
            q0 = q0.min(sj([p, pb, pc]));
            if let Some(q) = q1 {
                q1 = (orient(full, pb, pc) > 0.0).then(|| q.min(sj([full, pb, pc])));
            }
        }
        if !valid || full == p {
            continue;
        }
        if q1.is_some_and(|q| q >= q0) {
            pts[i] = full;
            moved.push(iu);
            continue;
        }
        for step in [0.5, 0.25] {
            let x = p + (target - p) * step;
            if x == p {
                break;
            }
            if let Some(q) = m.star_quality(pts, iu, x) {
                if q >= q0 {
                    pts[i] = x;
                    moved.push(iu);
                    break;
                }
            }
        }
    }
    moved
}

/// Move the new point `i` to raise the worst scaled Jacobian of its star (a derivative-free
/// max-min search): each iteration tries steps towards the apex of the equilateral triangle on
/// the side opposite `i` in the star's worst triangle (full, 1/2, 1/4, 1/8) and 8 compass steps of
/// a tenth of the star's mean edge length (halved when nothing is found), and takes the best one
/// that raises the star's worst value by more than it lowers the star's sum (so the mean pays
/// at most what the worst gains). Returns whether it moved.
fn optimise_point(m: &TriMesh, pts: &mut [DVec2], i: u32, iters: usize) -> bool {
    let mut moved = false;
    let Some((mut q0, mut sum0)) = m.star_min_sum(pts, i, pts[i as usize]) else {
        return false;
    };
    let x0 = pts[i as usize];
    let st = m.star_of(i as usize);
    let mean_edge = st
        .iter()
        .map(|&t| pts[m.opposite(t, i).0 as usize].distance(x0))
        .sum::<f64>()
        / st.len().max(1) as f64;
    let mut delta = 0.1 * mean_edge;
    const DIRS: [(f64, f64); 8] = [
        (1.0, 0.0),
        (FRAC_1_SQRT_2, FRAC_1_SQRT_2),
        (0.0, 1.0),
        (-FRAC_1_SQRT_2, FRAC_1_SQRT_2),
        (-1.0, 0.0),
        (-FRAC_1_SQRT_2, -FRAC_1_SQRT_2),
        (0.0, -1.0),
        (FRAC_1_SQRT_2, -FRAC_1_SQRT_2),
    ];
    for _ in 0..iters {
        let x0 = pts[i as usize];
        // worst triangle of the star (first in star order on ties)
        let mut worst = (f64::INFINITY, x0);
        for &t in m.star_of(i as usize) {
            let (b, c) = m.opposite(t, i);
            let (pb, pc) = (pts[b as usize], pts[c as usize]);
            let s = sj([x0, pb, pc]);
            if s < worst.0 {
                let mid = (pb + pc) * 0.5;
                // (x, b, c) counter-clockwise: x is on the left of b → c
                worst = (s, mid + (pc - pb).perp() * (3f64.sqrt() * 0.5));
            }
        }
        let ideal = worst.1;
        let mut best: Option<(f64, f64, DVec2)> = None;
        let tries = [1.0, 0.5, 0.25, 0.125]
            .map(|step| x0 + (ideal - x0) * step)
            .into_iter()
            .chain(DIRS.iter().map(|&(dx, dy)| x0 + DVec2::new(dx, dy) * delta));
        for x in tries {
            if x == x0 {
                continue;
            }
            if let Some((q, sum)) = m.star_min_sum(pts, i, x) {
                if q > q0 + 1e-12 && sum >= sum0 - (q - q0) && best.is_none_or(|b| q > b.0) {
                    best = Some((q, sum, x));
                }
            }
        }
        match best {
            Some((q, sum, x)) => {
                pts[i as usize] = x;
                (q0, sum0) = (q, sum);
                moved = true;
            }
            None => {
                delta *= 0.5;
                if delta < 1e-3 * mean_edge {
                    break;
                }
            }
        }
    }
    moved
}

/// The ideal triangle count of every point: 6 for a new point (always inside), the corner
/// angle sum / 60 degrees (rounded, at least 1) for an input point (boundary points and hard
/// points; fixed points, so this does not change while sides flip and new points move).
fn ideal_valence(m: &TriMesh, pts: &[DVec2], n0: usize) -> Vec<f64> {
    let mut angle = vec![0.0f64; n0];
    for t in &m.tris {
        for k in 0..3 {
            let i = t[k] as usize;
            if i < n0 {
                let (u, v) = (
                    pts[t[(k + 1) % 3] as usize] - pts[i],
                    pts[t[(k + 2) % 3] as usize] - pts[i],
                );
                angle[i] += u.perp_dot(v).atan2(u.dot(v));
            }
        }
    }
    let mut ideal: Vec<f64> = angle
        .iter()
        .map(|a| (a / (std::f64::consts::PI / 3.0)).round().max(1.0))
        .collect();
    ideal.resize(pts.len(), 6.0);
    ideal
}

/// One round of valence flips (see [`Mesh2dOptions::valence_rounds`]): in triangle order, flip
/// a side (once per pair, from its lower triangle) when that lowers the sum of squared
/// deviations of its four points' triangle counts from `ideal` and keeps both new triangles at
/// least [`VALENCE_FLIP_MIN_SJ`] or the worse old one. `count` holds the triangle counts and
/// is kept up to date. Appends the new points of every flipped side to `touched`; the stars are
/// stale afterwards. Returns the number of flips.
fn valence_flips(
    m: &mut TriMesh,
    pts: &[DVec2],
    n0: usize,
    ideal: &[f64],
    count: &mut [i32],
    touched: &mut Vec<u32>,
) -> usize {
    let dev = |i: u32, c: i32| {
        let d = f64::from(c) - ideal[i as usize];
        d * d
    };
    let mut flips = 0;
    for t in 0..m.tris.len() as u32 {
        for k in 0..3 {
            let Some((a, b, c, d, u, _)) = m.quad(t, k) else {
                continue;
            };
            // a new side between two input points could be a side of another face's mesh
            // too (two points of a shared boundary), which the stitch would refuse
            if u < t || (c as usize) < n0 && (d as usize) < n0 {
                continue;
            }
            let [ca, cb, cc, cd] = [a, b, c, d].map(|i| count[i as usize]);
            let before = dev(a, ca) + dev(b, cb) + dev(c, cc) + dev(d, cd);
            let after = dev(a, ca - 1) + dev(b, cb - 1) + dev(c, cc + 1) + dev(d, cd + 1);
            // counts are integers and ideals whole numbers: a real gain is at least 2
            if after >= before - 0.5 {
                continue;
            }
            let p = |i: u32| pts[i as usize];
            let old = sj([p(a), p(b), p(c)]).min(sj([p(b), p(a), p(d)]));
            let new = sj([p(c), p(a), p(d)]).min(sj([p(d), p(b), p(c)]));
            if new < VALENCE_FLIP_MIN_SJ.min(old) || !m.flip(pts, t, k) {
                continue;
            }
            count[a as usize] -= 1;
            count[b as usize] -= 1;
            count[c as usize] += 1;
            count[d as usize] += 1;
            touched.extend([a, b, c, d].into_iter().filter(|&i| i as usize >= n0));
            flips += 1;
            // the triangle is a new one now: go on with the next
            break;
        }
    }
    flips
}

/// [`Mesh2dOptions::valence_rounds`] rounds of [`valence_flips`], each followed by
/// [`VALENCE_SMOOTHING_PASSES`] smoothing passes over the new points it touched and their
/// neighbours (in index order); stops early when a round flips nothing. Leaves the stars up to
/// date. Returns the smoothing moves.
fn improve_valence(m: &mut TriMesh, pts: &mut [DVec2], n0: usize, rounds: usize) -> usize {
    let ideal = ideal_valence(m, pts, n0);
    let mut count = vec![0i32; pts.len()];
    for t in &m.tris {
        for &i in t {
            count[i as usize] += 1;
        }
    }
    let mut moves = 0;
    let mut touched = Vec::new();
    for _ in 0..rounds {
        touched.clear();
        let flips = valence_flips(m, pts, n0, &ideal, &mut count, &mut touched);
        m.stars(pts.len());
        if flips == 0 {
            break;
        }
        touched.sort_unstable();
        touched.dedup();
        // and their neighbours: the points whose stars the moves change
        let mut ring = touched.clone();
        for &i in &touched {
            for &t in m.star_of(i as usize) {
                ring.extend(m.tris[t.ix()].into_iter().filter(|&j| j as usize >= n0));
            }
        }
        ring.sort_unstable();
        ring.dedup();
        touched = ring;
        for _ in 0..VALENCE_SMOOTHING_PASSES {
            let moved = laplace_points(m, pts, touched.iter().map(|&i| i as usize));
            moves += moved.len();
            if moved.is_empty() {
                break;
            }
        }
    }
    moves
}

/// Flip side `k` of `t` when that raises the worse scaled Jacobian of the two triangles on it.
fn quality_flip(m: &mut TriMesh, pts: &[DVec2], t: u32, k: usize) -> bool {
    let Some((a, b, c, d, _, _)) = m.quad(t, k) else {
        return false;
    };
    let p = |i: u32| pts[i as usize];
    let (s0, s1) = (sj([p(a), p(b), p(c)]), sj([p(b), p(a), p(d)]));
    let (s2, s3) = (sj([p(c), p(a), p(d)]), sj([p(d), p(b), p(c)]));
    s2.min(s3) > s0.min(s1) + 1e-12 && s2 + s3 >= s0 + s1 && m.flip(pts, t, k)
}

/// Worst-first improvement of the triangles whose scaled Jacobian is below `below`: quality
/// flips of their sides, then [`optimise_point`] on their new corners, `rounds` times (each round
/// re-collects the bad triangles). Returns the point moves made.
fn improve_worst(
    m: &mut TriMesh,
    pts: &mut [DVec2],
    n0: usize,
    below: f64,
    rounds: usize,
) -> usize {
    let mut moves = 0;
    for _ in 0..rounds {
        let mut bad: Vec<(f64, u32)> = m
            .tris
            .iter()
            .enumerate()
            .filter_map(|(t, v)| {
                let s = sj(v.map(|i| pts[i as usize]));
                (s < below).then_some((s, t as u32))
            })
            .collect();
        if bad.is_empty() {
            break;
        }
        bad.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
        let mut changed = false;
        for &(_, t) in &bad {
            for k in 0..3 {
                if quality_flip(m, pts, t, k) {
                    changed = true;
                    break;
                }
            }
        }
        m.stars(pts.len());
        for &(_, t) in &bad {
            for i in m.tris[t as usize] {
                if i as usize >= n0 && optimise_point(m, pts, i, 12) {
                    moves += 1;
                    changed = true;
                }
            }
        }
        if !changed {
            break;
        }
    }
    moves
}

/// Mesh the domain `d` with triangles of edge length about `size(p)` (UV units) at `p`.
///
/// Every input point is a node with its index; every loop side and constraint is an edge, never
/// split; no triangle lies outside the outer loops or inside a hole; every triangle is strictly
/// counter-clockwise (exact predicate). See the module notes for the method.
///
/// # Errors
/// Invalid input ([`Mesh2dError`] names the offending points and the fix), a size field that is
/// not finite and positive, options out of range, or an internal kernel failure.
pub fn triangulate(
    d: &Domain2d,
    size: &dyn Fn(DVec2) -> f64,
    o: &Mesh2dOptions,
) -> Result<Mesh2d, Mesh2dError> {
    triangulate_profiled(d, size, o).0
}

/// [`triangulate`] for a quad mesh to come: the triangles are halves of squares of side
/// `size` along the cross field `cross` (the angle, radians, of one of its four directions at a
/// point), the frontal point placement on a square grid (Remacle et al. 2013), so that pairing
/// them gives near-squares. Give `o` with the smoothing off: it pulls triangles towards
/// equilateral ones.
///
/// # Errors
/// As [`triangulate`].
pub fn triangulate_for_quads(
    d: &Domain2d,
    size: &dyn Fn(DVec2) -> f64,
    cross: &dyn Fn(DVec2) -> f64,
    o: &Mesh2dOptions,
) -> Result<Mesh2d, Mesh2dError> {
    let mut prof = Mesh2dProfile::default();
    mesh_impl(d, size, Some(cross), o, &mut prof)
}

/// Wall-clock seconds spent in each phase of one [`triangulate_profiled`] call. Kept out of
/// [`Mesh2d`] so that the mesh and its report are the same bytes every run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Mesh2dProfile {
    /// Option checks and input validation (seconds).
    pub validate: f64,
    /// Initial CDT of the input points and segments (seconds).
    pub build: f64,
    /// Frontal point insertion (seconds).
    pub front: f64,
    /// Circumcentre sweeps after the front (seconds).
    pub sweeps: f64,
    /// Smoothing and local improvement (seconds).
    pub smooth: f64,
    /// Re-Delaunay: edge flips or CDT rebuilds (seconds).
    pub redelaunay: f64,
    /// Output triangles and final checks (seconds).
    pub output: f64,
    /// Quality report (seconds).
    pub report: f64,
}

impl Mesh2dProfile {
    /// The phases as (name, seconds), in pipeline order.
    pub fn phases(&self) -> [(&'static str, f64); 8] {
        [
            ("validate", self.validate),
            ("build", self.build),
            ("front", self.front),
            ("sweeps", self.sweeps),
            ("smooth", self.smooth),
            ("redelaunay", self.redelaunay),
            ("output", self.output),
            ("report", self.report),
        ]
    }
}

/// [`triangulate`], also timing its phases (the timing is returned even when meshing fails, up
/// to the failing phase).
pub fn triangulate_profiled(
    d: &Domain2d,
    size: &dyn Fn(DVec2) -> f64,
    o: &Mesh2dOptions,
) -> (Result<Mesh2d, Mesh2dError>, Mesh2dProfile) {
    let mut prof = Mesh2dProfile::default();
    let r = mesh_impl(d, size, None, o, &mut prof);
    (r, prof)
}

fn lap(t: &mut std::time::Instant) -> f64 {
    let now = std::time::Instant::now();
    let s = (now - *t).as_secs_f64();
    *t = now;
    s
}

fn mesh_impl(
    d: &Domain2d,
    size: &dyn Fn(DVec2) -> f64,
    cross: Option<&dyn Fn(DVec2) -> f64>,
    o: &Mesh2dOptions,
    prof: &mut Mesh2dProfile,
) -> Result<Mesh2d, Mesh2dError> {
    let mut clock = std::time::Instant::now();
    check_options(o)?;
    let segs = segments(d)?;
    validate(d, &segs)?;
    prof.validate = lap(&mut clock);
    let n0 = d.points.len();
    let mut cdt = build(&d.points, &segs)?;
    let seeded = match (o.lattice, cross) {
        (Some(h), None) => seed_lattice(&mut cdt, d, &segs, h, size, o.max_new_points)?,
        _ => 0,
    };
    prof.build = lap(&mut clock);
    let mut m = Mesher {
        size,
        cross,
        sin_limit: o.angle_limit_deg.to_radians().sin(),
        queued: Vec::new(),
        judged: Vec::new(),
        skipped: Vec::new(),
        o,
        cdt,
        added: seeded,
        refused: 0,
        budget_hit: false,
    };

    // frontal insertion
    let inside_f = classify(&m.cdt, d);
    let mut heap = BinaryHeap::new();
    let faces: Vec<_> = m.cdt.fixed_inner_faces().collect();
    for f in faces {
        if inside_f[f.index()] {
            m.push_unaccepted(f, &mut heap)?;
        }
    }
    m.run(&mut heap, false)?;
    prof.front = lap(&mut clock);
    for _ in 0..MAX_SWEEPS {
        if m.budget_hit {
            break;
        }
        // every unaccepted inside face: every face entered the heap when made (inside faces
        // only, unaccepted ones only), so the unaccepted faces left are the skipped ones that
        // still exist
        let mut heap = BinaryHeap::new();
        m.queued.clear();
        for (face, tri) in std::mem::take(&mut m.skipped) {
            if let Some(f) = m.live(face, tri) {
                m.push_unaccepted(f, &mut heap)?;
            }
        }
        if heap.is_empty() || m.run(&mut heap, true)? == 0 {
            break;
        }
    }
    prof.sweeps = lap(&mut clock);
    let (refused, budget_hit) = (m.refused, m.budget_hit);
    let cdt = m.cdt;
    let mut pts: Vec<DVec2> = cdt.vertices().map(|v| dv(v.position())).collect();
    let inside_f = classify(&cdt, d);
    let mut tm = TriMesh::from_cdt(&cdt, &inside_f);
    drop(cdt);
    prof.output += lap(&mut clock);

    // smoothing + local re-Delaunay (flips), then worst-first improvement
    let mut moves = 0usize;
    let mut stack = Vec::new();
    let smoothed = smoothed_points(&tm, pts.len(), n0, seeded);
    for _ in 0..o.smoothing_passes {
        if pts.len() == n0 {
            break;
        }
        let moved = match &smoothed {
            Some(list) => laplace_points(&tm, &mut pts, list.iter().map(|&i| i as usize)),
            None => laplace_pass(&tm, &mut pts, n0),
        };
        moves += moved.len();
        prof.smooth += lap(&mut clock);
        tm.sides_around(&moved, &mut stack);
        tm.delaunay(&pts, &mut stack);
        tm.stars(pts.len());
        prof.redelaunay += lap(&mut clock);
        if moved.is_empty() {
            break;
        }
    }
    if o.smoothing_passes > 0 && o.valence_rounds > 0 && pts.len() > n0 {
        moves += improve_valence(&mut tm, &mut pts, n0, o.valence_rounds);
    }
    moves += improve_worst(&mut tm, &mut pts, n0, o.improve_below, o.improve_rounds);
    prof.smooth += lap(&mut clock);
    if tm.tris.len() >= SPATIAL_ORDER_FROM {
        spatial_order(&mut pts, n0, &mut tm);
    }
    // checks; the unique edges (each shared side once, from its lower triangle; segment sides
    // sorted and deduplicated, an interior constraint having a triangle on both sides)
    let mut edges: Vec<[u32; 2]> = Vec::with_capacity(3 * tm.tris.len() / 2 + 16);
    let mut seg_sides: Vec<(u32, u32)> = Vec::new();
    let mut used = vec![false; pts.len()];
    for (ti, t) in tm.tris.iter().enumerate() {
        let [a, b, cc] = t.map(|i| pts[i as usize]);
        if orient(a, b, cc) <= 0.0 {
            return Err(Mesh2dError::Internal {
                what: format!("triangle {t:?} is not counter-clockwise"),
            });
        }
        for k in 0..3 {
            let (i, j) = (t[k], t[(k + 1) % 3]);
            used[i as usize] = true;
            let u = tm.nbr[ti][k];
            if u == NONE {
                seg_sides.push((i.min(j), i.max(j)));
            } else if (ti as u32) < u {
                edges.push([i.min(j), i.max(j)]);
            }
        }
    }
    seg_sides.sort_unstable();
    seg_sides.dedup();
    for s in &segs {
        if seg_sides
            .binary_search(&(s[0].min(s[1]), s[0].max(s[1])))
            .is_err()
        {
            return Err(Mesh2dError::Internal {
                what: format!("segment {}-{} is not an edge", s[0], s[1]),
            });
        }
    }
    edges.extend(seg_sides.iter().map(|&(i, j)| [i, j]));
    let tris = tm.tris;
    if let Some(i) = used.iter().position(|u| !u) {
        return Err(Mesh2dError::Internal {
            what: format!("point {i} is in no triangle"),
        });
    }

    prof.output += lap(&mut clock);
    let mut notes = Vec::new();
    if budget_hit {
        notes.push(format!(
            "point budget max_new_points = {} reached: the mesh is valid but coarser than the size field",
            o.max_new_points
        ));
    }
    if refused > 0 {
        notes.push(format!(
            "{refused} unaccepted triangle visit(s) found no admissible point (next to unsplittable segments)"
        ));
    }
    let mut report = report(&pts, &tris, &edges, n0, size, o, moves, !budget_hit, notes)?;
    report.lattice_points = seeded;
    prof.report = lap(&mut clock);
    Ok(Mesh2d {
        points: pts,
        tris,
        report,
    })
}

#[allow(clippy::too_many_arguments)]
fn report(
    pts: &[DVec2],
    tris: &[[u32; 3]],
    edges: &[[u32; 2]],
    n0: usize,
    size: &dyn Fn(DVec2) -> f64,
    o: &Mesh2dOptions,
    moves: usize,
    complete: bool,
    notes: Vec<String>,
) -> Result<Mesh2dReport, Mesh2dError> {
    let tp = |t: &[u32; 3]| t.map(|i| pts[i as usize]);
    let mut min_angle = f64::INFINITY;
    let mut below = 0;
    for t in tris {
        let a = angles_deg(tp(t));
        min_angle = min_angle.min(a);
        if a < o.angle_limit_deg {
            below += 1;
        }
    }
    let sjs = Stat::of(tris.iter().map(|t| {
        let p = tp(t);
        tri_scaled_jacobian(p.map(|q| DVec3::new(q.x, q.y, 0.0)))
    }));
    let mut ratios = Vec::with_capacity(edges.len());
    let mut inner = Vec::new();
    for e in edges {
        let (a, b) = (pts[e[0] as usize], pts[e[1] as usize]);
        let m = (a + b) * 0.5;
        let h = size(m);
        if !(h.is_finite() && h > 0.0) {
            return Err(Mesh2dError::BadSize {
                x: m.x,
                y: m.y,
                value: h,
            });
        }
        let r = a.distance(b) / h;
        ratios.push(r);
        if e[0] as usize >= n0 && e[1] as usize >= n0 {
            inner.push(r);
        }
    }
    Ok(Mesh2dReport {
        input_points: n0,
        new_points: pts.len() - n0,
        triangles: tris.len(),
        min_angle_deg: if tris.is_empty() { f64::NAN } else { min_angle },
        scaled_jacobian: sjs,
        below_angle_limit: below,
        edge_size: Stat::of(ratios.into_iter()),
        interior_edge_size: Stat::of(inner.into_iter()),
        smoothing_moves: moves,
        lattice_points: 0,
        complete,
        notes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64) -> DVec2 {
        DVec2::new(x, y)
    }

    /// A 10 × 10 square with 4 points a side on the loop and `n` pseudo-random interior points.
    fn square_cloud(n: usize, seed: u64) -> (Domain2d, Vec<[u32; 2]>) {
        let mut d = Domain2d::default();
        for k in 0..16 {
            let (side, t) = (k / 4, (k % 4) as f64 * 2.5);
            d.points.push(match side {
                0 => v(t, 0.0),
                1 => v(10.0, t),
                2 => v(10.0 - t, 10.0),
                _ => v(0.0, 10.0 - t),
            });
        }
        d.loops.push((0..16).collect());
        let mut r = seed;
        let mut next = || {
            r = r
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            0.5 + 9.0 * ((r >> 11) as f64 / (1u64 << 53) as f64)
        };
        for _ in 0..n {
            let p = v(next(), next());
            d.points.push(p);
        }
        let segs = segments(&d).expect("segments");
        (d, segs)
    }

    fn tri_set(tris: &[[u32; 3]]) -> Vec<[u32; 3]> {
        let mut t: Vec<[u32; 3]> = tris.iter().map(|&t| canon(t)).collect();
        t.sort_unstable();
        t
    }

    /// Irregular new points (triangle count not 6) and the triangle scaled Jacobian (min, mean)
    /// of a 100 x 100 square meshed at a size growing by 0.25 per unit away from its sides
    /// (the default transition 1.25), from 1 to 8.
    fn graded_square(o: &Mesh2dOptions) -> (usize, f64, f64) {
        let n = 100;
        let mut d = Domain2d::default();
        for side in 0..4 {
            for i in 0..n {
                let t = i as f64;
                d.points.push(match side {
                    0 => v(t, 0.0),
                    1 => v(100.0, t),
                    2 => v(100.0 - t, 100.0),
                    _ => v(0.0, 100.0 - t),
                });
            }
        }
        d.loops.push((0..4 * n as u32).collect());
        let size = |p: DVec2| {
            let w = p.x.min(p.y).min(100.0 - p.x).min(100.0 - p.y);
            (1.0 + 0.25 * w).min(8.0)
        };
        let m = triangulate(&d, &size, o).expect("mesh");
        for t in &m.tris {
            let [a, b, c] = t.map(|i| m.points[i as usize]);
            assert!(orient(a, b, c) > 0.0, "{t:?} is not counter-clockwise");
        }
        let mut count = vec![0usize; m.points.len()];
        for t in &m.tris {
            for &i in t {
                count[i as usize] += 1;
            }
        }
        let irregular = count[d.points.len()..].iter().filter(|&&c| c != 6).count();
        let q = m.report.scaled_jacobian;
        (irregular, q.min, q.mean)
    }

    #[test]
    fn valence_flips_make_fewer_irregular_points_and_a_better_mean_in_a_graded_mesh() {
        let off = Mesh2dOptions {
            valence_rounds: 0,
            ..Default::default()
        };
        let (irr0, min0, mean0) = graded_square(&off);
        let (irr1, min1, mean1) = graded_square(&Mesh2dOptions::default());
        assert!(irr1 * 10 < irr0 * 8, "irregular points {irr0} -> {irr1}");
        assert!(mean1 > mean0 + 0.003, "mean {mean0} -> {mean1}");
        assert!(min1 >= min0 - 0.02, "min {min0} -> {min1}");
    }

    #[test]
    fn lawson_flips_after_moving_points_give_the_cdt_a_rebuild_gives() {
        let (d, segs) = square_cloud(300, 7);
        let cdt = build(&d.points, &segs).expect("cdt");
        let mut tm = TriMesh::from_cdt(&cdt, &classify(&cdt, &d));
        let mut pts = d.points.clone();
        // move every interior point a little wherever its star stays valid (Gauss–Seidel)
        let mut moved = Vec::new();
        for i in 16..pts.len() {
            let x = pts[i]
                + v(
                    0.17 * ((i * 7) % 5) as f64 - 0.3,
                    0.13 * ((i * 3) % 7) as f64 - 0.4,
                );
            if tm.star_quality(&pts, i as u32, x).is_some() {
                pts[i] = x;
                moved.push(i as u32);
            }
        }
        assert!(moved.len() > 100, "only {} moves", moved.len());
        let mut stack = Vec::new();
        tm.sides_around(&moved, &mut stack);
        let flips = tm.delaunay(&pts, &mut stack);
        assert!(
            flips > 0,
            "the moves should break the Delaunay property somewhere"
        );
        let rebuilt = build(&pts, &segs).expect("rebuild");
        let inside = classify(&rebuilt, &d);
        let want: Vec<[u32; 3]> = rebuilt
            .inner_faces()
            .filter(|f| inside[f.fix().index()])
            .map(|f| f.vertices().map(|v| v.fix().index() as u32))
            .collect();
        assert_eq!(tri_set(&tm.tris), tri_set(&want));
        // and the adjacency is consistent: every neighbour points back
        for (t, n) in tm.nbr.iter().enumerate() {
            for &u in n {
                if u != NONE {
                    assert!(tm.side_to(u, t as u32).is_some(), "{t} -> {u} is one-way");
                }
            }
        }
    }

    #[test]
    fn worst_first_improvement_raises_the_worst_triangle_and_keeps_every_triangle_ccw() {
        let (d, segs) = square_cloud(40, 3);
        let cdt = build(&d.points, &segs).expect("cdt");
        let mut tm = TriMesh::from_cdt(&cdt, &classify(&cdt, &d));
        let mut pts = d.points.clone();
        let worst = |tm: &TriMesh, pts: &[DVec2]| {
            tm.tris
                .iter()
                .map(|t| sj(t.map(|i| pts[i as usize])))
                .fold(f64::INFINITY, f64::min)
        };
        let before = worst(&tm, &pts);
        let moves = improve_worst(&mut tm, &mut pts, 16, 0.7, 4);
        let after = worst(&tm, &pts);
        assert!(
            moves > 0 && after > before,
            "worst {before} -> {after}, {moves} moves"
        );
        assert_eq!(&pts[..16], &d.points[..16], "input points moved");
        for t in &tm.tris {
            let [a, b, c] = t.map(|i| pts[i as usize]);
            assert!(orient(a, b, c) > 0.0, "{t:?} not counter-clockwise");
        }
    }

    #[test]
    fn the_straight_walk_stops_at_a_segment_and_crosses_ordinary_edges() {
        // a square split by an interior constraint x = 5 (points 4, 5), one point each side
        let d = Domain2d {
            points: vec![
                v(0.0, 0.0),
                v(10.0, 0.0),
                v(10.0, 10.0),
                v(0.0, 10.0),
                v(5.0, 0.5),
                v(5.0, 9.5),
                v(2.0, 5.0),
                v(8.0, 5.0),
            ],
            loops: vec![vec![0, 1, 2, 3]],
            constraints: vec![[4, 5]],
            hard_points: vec![6, 7],
        };
        let segs = segments(&d).expect("segments");
        let o = Mesh2dOptions::default();
        let m = Mesher {
            size: &|_| 1.0,
            cross: None,
            sin_limit: 0.5,
            queued: Vec::new(),
            judged: Vec::new(),
            skipped: Vec::new(),
            o: &o,
            cdt: build(&d.points, &segs).expect("cdt"),
            added: 0,
            refused: 0,
            budget_hit: false,
        };
        // a face left of the constraint with vertex 6
        let f = m
            .cdt
            .fixed_inner_faces()
            .find(|&f| {
                let p = m.pos(f);
                m.cdt
                    .face(f)
                    .vertices()
                    .iter()
                    .any(|v| v.fix().index() == 6)
                    && p.iter().all(|q| q.x <= 5.0)
            })
            .expect("a face left of the crease");
        let t = m.pos(f);
        let g = (t[0] + t[1] + t[2]) / 3.0;
        assert!(matches!(m.walk(f, g, v(7.0, 5.0)), Walk::Blocked));
        assert!(matches!(m.walk(f, g, v(12.0, 5.0)), Walk::Blocked));
        match m.walk(f, g, v(1.0, 1.0)) {
            Walk::Face(h) => {
                let p = m.pos(h);
                assert!(
                    orient(p[0], p[1], v(1.0, 1.0)) > 0.0
                        && orient(p[1], p[2], v(1.0, 1.0)) > 0.0
                        && orient(p[2], p[0], v(1.0, 1.0)) > 0.0
                );
            }
            _ => panic!("(1, 1) is reachable from the left of the crease"),
        }
    }

    #[test]
    fn segments_sharing_only_an_end_do_not_conflict_but_collinear_overlaps_do() {
        let p = [
            v(0.0, 0.0),
            v(1.0, 0.0),
            v(2.0, 0.0),
            v(1.0, 1.0),
            v(0.5, 0.0),
        ];
        assert!(
            !seg_conflict(&p, [0, 1], [1, 2]),
            "a straight continuation is fine"
        );
        assert!(!seg_conflict(&p, [0, 1], [1, 3]), "a corner is fine");
        assert!(seg_conflict(&p, [0, 2], [4, 1]), "collinear overlap");
        assert!(seg_conflict(&p, [0, 1], [1, 0]), "the same segment twice");
        assert!(
            seg_conflict(&p, [0, 2], [1, 0]),
            "overlap from a shared end"
        );
        assert!(seg_conflict(&p, [0, 2], [3, 4]), "touching inside");
    }

    #[test]
    fn crossing_is_decided_exactly_for_nearly_collinear_segments() {
        // c lies a hair below the line a-b, d a hair above: a proper crossing that a
        // floating-point cross product with cancellation would get wrong
        let e = f64::EPSILON;
        let p = [
            v(0.0, 0.0),
            v(1e8, 1e8),
            v(5e7, 5e7 - 8.0 * e * 5e7),
            v(5e7, 5e7 + 8.0 * e * 5e7),
            v(-1.0, 3.0),
        ];
        assert!(seg_conflict(&p, [0, 1], [2, 3]));
        assert!(!seg_conflict(&p, [0, 1], [3, 4]));
    }

    #[test]
    fn winding_parity_makes_holes_and_islands_whatever_the_orientation() {
        let p = vec![
            v(0.0, 0.0),
            v(10.0, 0.0),
            v(10.0, 10.0),
            v(0.0, 10.0), // outer, CCW
            v(2.0, 2.0),
            v(8.0, 2.0),
            v(8.0, 8.0),
            v(2.0, 8.0), // hole, CCW too
            v(4.0, 4.0),
            v(4.0, 6.0),
            v(6.0, 6.0),
            v(6.0, 4.0), // island, CW
        ];
        let loops = vec![vec![0, 1, 2, 3], vec![4, 5, 6, 7], vec![8, 9, 10, 11]];
        assert!(inside(&p, &loops, v(1.0, 5.0)));
        assert!(!inside(&p, &loops, v(3.0, 5.0)));
        assert!(inside(&p, &loops, v(5.0, 5.0)));
        assert!(!inside(&p, &loops, v(11.0, 5.0)));
    }

    #[test]
    fn heap_order_is_worst_first_then_lowest_vertex_indices() {
        // the face handle rides along and takes no part in the order
        let cdt = build(&[v(0.0, 0.0), v(1.0, 0.0), v(0.0, 1.0)], &[]).expect("cdt");
        let face = cdt.fixed_inner_faces().next().expect("a face");
        let mut h = BinaryHeap::new();
        for (bad, tri) in [(1.0, [3, 4, 5]), (2.0, [7, 8, 9]), (1.0, [0, 1, 2])] {
            h.push(Item { bad, tri, face });
        }
        let order: Vec<[u32; 3]> = std::iter::from_fn(|| h.pop().map(|i| i.tri)).collect();
        assert_eq!(order, vec![[7, 8, 9], [0, 1, 2], [3, 4, 5]]);
        assert_eq!(canon([5, 2, 9]), [2, 9, 5]);
    }

    #[test]
    fn options_out_of_range_are_refused_by_name() {
        let d = Domain2d {
            points: vec![v(0.0, 0.0), v(1.0, 0.0), v(0.0, 1.0)],
            loops: vec![vec![0, 1, 2]],
            ..Default::default()
        };
        let o = Mesh2dOptions {
            accept_ratio: 0.5,
            ..Default::default()
        };
        match triangulate(&d, &|_| 1.0, &o) {
            Err(Mesh2dError::BadOption { name, .. }) => assert_eq!(name, "accept_ratio"),
            r => panic!("expected BadOption, got {r:?}"),
        }
    }

    #[test]
    fn points_for_quads_make_halves_of_squares_along_the_cross_field() {
        // a 10 × 10 square, boundary spaced 1, size 1, the field along x
        let mut points = Vec::new();
        for k in 0..10 {
            points.push(v(k as f64, 0.0));
        }
        for k in 0..10 {
            points.push(v(10.0, k as f64));
        }
        for k in 0..10 {
            points.push(v(10.0 - k as f64, 10.0));
        }
        for k in 0..10 {
            points.push(v(0.0, 10.0 - k as f64));
        }
        let d = Domain2d {
            loops: vec![(0..40).collect()],
            points,
            ..Default::default()
        };
        let o = Mesh2dOptions {
            smoothing_passes: 0,
            improve_rounds: 0,
            ..Default::default()
        };
        let m = triangulate_for_quads(&d, &|_| 1.0, &|_| 0.0, &o).expect("mesh");
        let right = m
            .tris
            .iter()
            .filter(|t| {
                let p = t.map(|i| m.points[i as usize]);
                (0..3).any(|k| {
                    let (a, b) = (p[(k + 1) % 3] - p[k], p[(k + 2) % 3] - p[k]);
                    (a.dot(b) / (a.length() * b.length())).abs() < 0.02
                        && (a.length() / b.length() - 1.0).abs() < 0.02
                })
            })
            .count();
        assert!(
            right * 10 >= m.tris.len() * 9,
            "{right} of {} triangles are right isosceles",
            m.tris.len()
        );
        // the square grid itself: two triangles for each of the 100 unit squares
        assert_eq!(m.tris.len(), 200);
    }

    #[test]
    fn a_domain_smaller_than_the_size_is_its_own_triangulation() {
        let d = Domain2d {
            points: vec![v(0.0, 0.0), v(1.0, 0.0), v(1.0, 1.0), v(0.0, 1.0)],
            loops: vec![vec![3, 2, 1, 0]], // clockwise
            ..Default::default()
        };
        let m = triangulate(&d, &|_| 5.0, &Mesh2dOptions::default()).expect("tiny domain");
        assert_eq!(m.report.new_points, 0);
        assert_eq!(m.tris.len(), 2);
        for t in &m.tris {
            let [a, b, c] = t.map(|i| m.points[i as usize]);
            assert!(orient(a, b, c) > 0.0);
        }
    }

    #[test]
    fn two_disjoint_outer_loops_are_both_meshed() {
        let mut d = Domain2d::default();
        for x0 in [0.0, 5.0] {
            let b = d.points.len() as u32;
            d.points
                .extend([v(x0, 0.0), v(x0 + 2.0, 0.0), v(x0 + 2.0, 2.0), v(x0, 2.0)]);
            d.loops.push(vec![b, b + 1, b + 2, b + 3]);
        }
        let m = triangulate(&d, &|_| 0.5, &Mesh2dOptions::default()).expect("two squares");
        let area: f64 = m
            .tris
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| m.points[i as usize]);
                0.5 * (b - a).perp_dot(c - a)
            })
            .sum();
        assert!((area - 8.0).abs() < 1e-9, "area {area}");
        assert!(m.tris.iter().all(|t| {
            let g = t.iter().map(|&i| m.points[i as usize]).sum::<DVec2>() / 3.0;
            !(g.x > 2.0 && g.x < 5.0)
        }));
    }

    /// Eight nearly collinear points (the UV of a stretch of one long side of a car6 face, where
    /// the run-to-run differences were found): spade's bulk load skipped some of them in its hull
    /// sweep and inserted them in the order of a `std` hash set, random per set, so the CDT's
    /// faces came out in a different order from one build to the next, and the face was meshed
    /// differently on every run. The sequential build gives the same faces in the same order.
    #[test]
    fn the_cdt_is_the_same_every_build_where_points_are_nearly_collinear() {
        let d = Domain2d {
            points: vec![
                v(1757.8793036246866, 45.25344512405758),
                v(1660.2193520495086, 42.73936508885938),
                v(1627.6660220416422, 41.90133808050959),
                v(1595.1126920337756, 41.063311072159806),
                v(1562.5593620259092, 40.22528406381002),
                v(1367.2393790868778, 35.197121939266296),
                v(1302.1327174186695, 33.52106788002671),
                v(1269.579386584565, 32.68304085040692),
            ],
            loops: vec![(0..8).collect()],
            ..Default::default()
        };
        let segs = segments(&d).expect("segments");
        let first = build(&d.points, &segs).expect("cdt");
        let faces = |c: &Cdt| -> Vec<[usize; 3]> {
            c.inner_faces()
                .map(|f| f.vertices().map(|v| v.fix().index()))
                .collect()
        };
        let f0 = faces(&first);
        assert!(!f0.is_empty());
        for _ in 0..20 {
            assert_eq!(faces(&build(&d.points, &segs).expect("cdt")), f0);
        }
    }
}
