//! Issue 6, **quad recombination** of one face's triangle mesh (paper §7; Blossom-Quad,
//! Remacle et al. 2012, with gmsh's greedy fallback made exact by augmenting paths).
//!
//! ```text
//! FaceMesh (triangles, UV + 3D) ──candidate pairs──▶ greedy matching by 3D quality
//!        │                       (interior, unlocked,      │
//!        │                        convex in UV, exact)     ▼
//!        │                  Edmonds augmenting paths between unmatched triangles (tiers of quality)
//!        │                                                 │  ◀─ rounds: re-measure, re-pair
//!        ▼                                                 ▼
//! quads + triangles left ◀── worst-first moves ◀── doublets ◀── joins ◀── smoothing on the surface
//! ```
//!
//! 1. **Candidates.** Two triangles of the face that share a side that is neither a loop side nor
//!    a constraint make a candidate quad. It is kept only when it is strictly convex in UV
//!    (exact `orient2d` at each of its four corners, so the quad is valid in the face's map) and
//!    its 3D Verdict scaled Jacobian is at least [`QuadOptions::min_quality`].
//! 2. **Greedy matching.** Candidates by descending quality (ties by triangle index): a pair
//!    whose two triangles are both free becomes a quad.
//! 3. **Augmenting paths.** From each unmatched triangle, Edmonds' search (with blossoms) for an
//!    alternating path (candidate pair, matched pair, …) to another unmatched triangle; the
//!    path's pairs are swapped, so both become quads. It runs in [`REPAIR_TIERS`] of falling
//!    quality, so a path through good quads is taken before one that needs a poor quad, and each
//!    search visits at most [`QuadOptions::repair_visits`] triangles (its arrays are reset only
//!    where it went: linear in the face). With every triangle searched once this is a
//!    maximum-cardinality matching of the candidate graph. A face with an odd number of
//!    triangles (an odd number of boundary segments) keeps at least one: parity, which the
//!    discretization evens out where it can.
//! 4. **Smoothing** ([`QuadOptions::smoothing_passes`] Gauss–Seidel passes of the new points
//!    only): each point moves towards the mean of its ideal positions in its elements, in UV (the
//!    parallelogram completion `a + b − o` in a quad, the apex of the equilateral triangle on the
//!    opposite side in a triangle: the isoparametric smoother), full step then halved twice. A
//!    move is taken only when every element of its star stays strictly convex / counter-clockwise
//!    in UV (exact), the point lifts onto the face without clamping, and the star's worst 3D
//!    scaled Jacobian does not drop (or stays above [`GOOD_QUALITY`] while the star's mean rises).
//!    Steps 1–4 run up to [`MATCH_ROUNDS`] times: candidates measured at the smoothed
//!    positions can open paths the first round had not.
//! 5. **Joins.** Two triangles at most [`JOIN_DEPTH`] quads apart: the union of the chain is an
//!    even polygon, split anew into quads by new diagonals (the best worst scaled Jacobian over
//!    all its quadrangulations), which no pairing of the fixed triangles can give.
//! 6. **Doublets.** A new point with exactly two elements, both quads on two consecutive sides of
//!    each (valence 2: the two quads fold onto each other), is removed and its two quads merged
//!    into one, when that quad is convex in UV and no worse than the pair's worst.
//! 7. **Worst-first moves.** Each new point whose star's worst is below [`OPTIMISE_BELOW`] (0.9;
//!    quad-only keeps 0.6, see [`QuadOptions::optimise`]) tries compass moves in UV and takes
//!    the one that raises the worst most without losing more of the star's sum than that, nor
//!    shortening its sides below [`MOVE_SIDE_FLOOR`] of their mean; this is what squares up the
//!    parallelograms the smoothing leaves where rows meet.
//!
//! 8. **Chords** ([`QuadOptions::chords`] in quad-dominant mode, always for
//!    [`QuadOptions::all_quad`], `--element quad-only`). The quads below [`SPLIT_BELOW`] are
//!    split into two better triangles first, then each triangle is joined to the nearest other
//!    one by a *chord*: the breadth-first path through the quads between them (the straight way
//!    first; in a second search, also through triangles already paired; at most
//!    [`CHORD_VISITS`] elements in quad-dominant mode, the whole face for all quads), whose
//!    crossed sides get a new midpoint. The chords' sides are summed modulo 2, so every
//!    triangle has one or three split sides and every quad 0, 2 or 4, and each has a quad
//!    template (a triangle split once becomes one quad with its midpoint pushed out of it,
//!    [`CHORD_PUSH`]; three times, three quads; a quad two, three or four). A chord whose
//!    templates are not valid first tries a smaller push, then is dropped ([`CHORD_ROUNDS`]); in quad-dominant mode a chord is also
//!    dropped when a new quad is below [`QuadOptions::chord_quality`] as first placed.
//!    Smoothing and worst-first moves follow, and a second pass ([`CHORD_PASSES`]) takes the
//!    triangles whose chords were dropped; if any element is then invalid, the face keeps the
//!    mesh of the pass before. In all-quad mode, two triangles left side by side whose union is
//!    no quad or one below [`SEPARATE_FLOOR`] (in a strip face without inner points, a fan of
//!    two onto a side split at its midpoint: no chord reaches one from the other but across
//!    their own side) are moved apart, one of them a step into a quad next to it
//!    (`separate_pairs`), and the chords run once more; that is undone when it leaves a quad
//!    below [`SEPARATE_FLOOR`] and the face's worst before (W1000 whole at 1× and 0.5×: the
//!    10 and 6 triangles the parity fix had left). All-quad mode then pairs two neighbouring
//!    triangles left when their quad is valid and no worse than they are ([`LAST_PAIR_FLOOR`])
//!    and, where it did, runs the chords once more under the same guard (such a pair can leave
//!    two triangles a quad apart), splits no quad, and runs the worst-first moves once more,
//!    up to [`POLISH_PASSES`], on the final elements. Two triangles still left in the star of
//!    one new point (at most [`STAR_POINT_ELEMENTS`] elements, the rest quads) go with it: the
//!    star is filled anew with quads only, the ring split by diagonals or a fan round the point
//!    at its best place (`remove_star_points`, under the same guard; wheel at 1×: the two
//!    halves of a quad folded at an acute boundary corner, 2 triangles to none, worst 0.311 to
//!    0.326); quad-dominant mode splits the quads still below [`SPLIT_BELOW`] (step 11). A face
//!    with an odd number of boundary segments keeps one triangle: no all-quad mesh has an odd
//!    boundary, and frozen segments never change (for quad-only the discretization evens
//!    doubled skins too). This is the chord (dual-cycle) insertion of quad-mesh cleanup, local to the
//!    triangles, so the rows along the boundary stay.
//! 9. **Valence clean-up** ([`valence`], [`QuadOptions::clean_valence`], both modes) on the
//!    final elements: diagonal collapses of 3-3 diamonds and rotations of sides between two
//!    quads where they lower the number of irregular points and raise the quality around
//!    them, then the smoothing and the worst-first moves again. The face keeps the result only
//!    when its worst quad does not drop and its quad mean rises; it runs last so that no
//!    pairing or chord is changed by it (run before the chords, it changed which chords were
//!    taken, and lever's quad minimum at 1× fell from 0.422 to 0.367).
//! 10. **Mean-raising moves** ([`QuadOptions::raise_mean`], both modes; `raise_mean`) on the
//!     final elements, and again after the boundary sliding: each new point whose star's worst
//!     is below [`MEAN_SKIP_ABOVE`] moves in UV along the gradient of its star's *sum* of
//!     quality, by the longest of [`MEAN_STEPS`] that raises it, keeping the star's worst at
//!     least [`MEAN_FLOOR`] (or what it was, where lower), [`MEAN_PASSES`] passes.
//!     The smoothing aims at ideal shapes and the worst-first moves at the worst element; this
//!     aims at the mean. The face keeps the moves only when its worst element holds and its sum
//!     rises. On the shared decks' 56 quad rows it raised every mean, by +0.021 on average.
//!     The triangle mode runs the same moves on its triangles (`raise_mean_tris`).
//! 11. **Poor quads** (quad-dominant): a quad below [`SPLIT_BELOW`] becomes two triangles when
//!     both are better.
//! 12. **Mapped faces** ([`mapped`], called by the remesh for a face with one loop and no
//!     constraint or hard point inside): a face whose loop has four corners with equal segment
//!     counts on opposite sides also gets the structured grid of its sides (transfinite
//!     interpolation in UV, smoothed as above), and keeps it instead of the recombination when
//!     the grid's worst quad is no worse (or at least [`SPLIT_BELOW`]) and its mean no lower.
//!     On the shared decks such faces (flanges, strips between stiffeners, fillets) have grid
//!     means of 0.89–1.0 where the recombination's rows met in a jumble (0.83–0.9).
//!
//! **Measured** (the shared decks at 0.5× and 1× their median edge, whole, judged by the
//! shared `mesh_quality.py`; `.ci/remesh_sweep.py`). Quad-dominant: 98.6–100 % quads, quad
//! scaled Jacobian mean 0.89–0.97 (lever at 1× 0.891, every other deck 0.919 or more), min
//! 0.40–0.67. The triangles the matching leaves sit where fronts of different directions meet
//! next to irregular boundary spacing (holes, short frozen segments): there the candidate
//! graph itself has no perfect matching (deficiency of tens per thousand triangles, not
//! parity), which is what the chords are for. All-quad: 100 % quads, quad scaled Jacobian
//! mean 0.885–0.970, min 0.32–0.65 except at lever's acute input corners (0.20 at 0.5×, a
//! corner of about 12°; 0.28 at 1×, a quad at a 7.8° corner the sliding opened to 16°). The
//! mean-raising moves (step 10) gave +0.011 (quad-dominant) and +0.030 (all-quad) of these
//! means on average over the 28 rows of each mode, whole and by part.
//!
//! Boundary, constraint and kept points never move. Everything is sequential in index order:
//! the same face gives the same bytes.

use glam::{DVec2, DVec3};
use rustc_hash::{FxHashMap, FxHashSet};
use serde::Serialize;
use smallvec::SmallVec;

use crate::quality::{quad_scaled_jacobian, tri_scaled_jacobian};
use crate::uvmap::UvIndex;

pub mod valence;

/// Elements one chord search (module docs, step 8) may visit before its triangle is left
/// unpaired, in quad-dominant mode; all-quad searches go on through the whole face.
pub const CHORD_VISITS: usize = 4000;
/// How far a chord's midpoint on a triangle's side is pushed out of the triangle, square to the
/// side, as a fraction of the triangle's height over it (0: on the side, where the triangle's
/// quad would be flat).
pub const CHORD_PUSH: f64 = 0.3;

/// The chords of `separate_pairs` are undone when they leave a quad below this (and below the
/// face's worst before them): the scaled Jacobian floor of the all-quad bar.
pub const SEPARATE_FLOOR: f64 = 0.3;

/// Default [`QuadOptions::chord_quality`]: measured on the shared decks at 0.35, 0.4 and 0.5,
/// the lowest gave the most cells meeting all three quad-dominant bars (98 % quads, min 0.4,
/// mean 0.9) with the most quads.
pub const DEFAULT_CHORD_QUALITY: f64 = 0.35;

/// Quad-dominant mode: a kept point whose interior angle in the face (the sum of its triangles'
/// 3D angles there) is below this, in degrees, is an *acute corner*, and no quad may have it
/// as a corner: a quad's scaled Jacobian is at most the sine of its smallest corner angle, so
/// a quad there is poorer than a triangle (whose bound is 2/√3 times the sine). 23.6° is where
/// that sine is [`SPLIT_BELOW`].
pub const ACUTE_CORNER_DEG: f64 = 23.6;

/// Smallest 3D scaled Jacobian of a quad made of two triangles the chords left.
pub const LAST_PAIR_FLOOR: f64 = 0.1;
/// All-quad mode: the largest star (elements) of a point whose removal joins two triangles
/// (`remove_star_points`): its polygon has at most 10 corners.
pub const STAR_POINT_ELEMENTS: usize = 6;
/// All-quad mode: the grid (points per side, less one) over which `remove_star_points` looks
/// for a fan's centre, and how many finer grids round the best follow.
pub const FAN_GRID: usize = 40;
/// See [`FAN_GRID`].
pub const FAN_REFINE: usize = 2;

/// Default [`QuadOptions::min_quality`].
pub const DEFAULT_MIN_QUALITY: f64 = 0.25;
/// Default [`QuadOptions::smoothing_passes`].
pub const DEFAULT_QUAD_SMOOTHING_PASSES: usize = 8;
/// Default [`QuadOptions::repair_visits`].
pub const DEFAULT_REPAIR_VISITS: usize = 400;
/// Rounds of matching and smoothing: each later round re-pairs around the triangles left, with
/// the candidates measured at the smoothed positions.
pub const MATCH_ROUNDS: usize = 3;
/// A quad whose 3D scaled Jacobian is still below this at the end is split on a diagonal into
/// two triangles, when the worse of them is better than the quad (gmsh's `quadsToTriangles`).
pub const SPLIT_BELOW: f64 = 0.4;
/// The smoothing leaves alone a point whose star's worst 3D scaled Jacobian is at least this:
/// it is good already (most of a mesh along a straight boundary is).
pub const SMOOTH_SKIP_ABOVE: f64 = 0.95;
/// Passes of `optimise_worst`.
pub const OPTIMISE_PASSES: usize = 4;
/// Passes of the all-quad mode's last worst-first moves, once no element changes any more
/// (module docs, step 8). Measured on the shared decks: 12 and 24 gave the same figures; the
/// same polish in quad-dominant mode lowered wingbox's quad mean at 0.5x by part from 0.940 to
/// 0.931 (its moves are guarded by the star's sum, which many passes wear down), so it is not
/// run there. Running more passes before the chords instead changed which chords were taken
/// (car6 by part: 6 triangles left became 18-22).
pub const POLISH_PASSES: usize = 12;
/// Gauss–Seidel passes of the mean-raising moves (`raise_mean`; each after the first visits
/// only the stars that changed). Measured on the shared decks' 84 rows: 4 passes gave mean
/// gains of +0.0148 on average, 8 passes +0.0157.
pub const MEAN_PASSES: usize = 8;

/// A mean-raising move (`raise_mean`) keeps its star's worst 3D scaled Jacobian at least this,
/// or at least what it was where it was lower. Measured on the shared decks' 56 quad rows
/// (with a compass search of the moves, floors 0.3, 0.5, 0.6, 0.7, 0.8, 0.9, 1): a low floor
/// trades the worst element of a star for its sum and ends in poorer optima (mean gains
/// +0.006 at 0.3, +0.012 at 0.6), 0.7 gave the most (+0.015 on average, +0.004 at least),
/// higher floors a little less.
pub const MEAN_FLOOR: f64 = 0.7;

/// Stars whose worst 3D scaled Jacobian is at least this are left by `raise_mean`.
pub const MEAN_SKIP_ABOVE: f64 = 0.98;

/// The steps a mean-raising move tries along the gradient of its star's sum, longest first, as
/// fractions of the moved point's mean side in UV; the first that is allowed and raises the sum
/// is taken. A compass search instead (8 directions at 0.2, 0.1, 0.05 and 0.025, each round
/// centred on the best before: 32 lifts a point where this needs 3 to 7) gave the same means
/// (+0.0154 against +0.0157 over the 84 rows) and, in one pair of runs on the 1M-shell deck,
/// 1.4 s more in the triangle mesh stage (run-to-run noise there is about ±0.6 s).
pub const MEAN_STEPS: [f64; 5] = [0.3, 0.15, 0.075, 0.0375, 0.01875];

/// The forward-difference step of the gradient of a star's sum (`raise_mean`), as a fraction of
/// the moved point's mean side in UV.
pub const MEAN_GRADIENT_STEP: f64 = 1e-3;

/// Stars whose worst scaled Jacobian is below this get `optimise_worst` (quad-dominant mode).
/// Measured on the shared decks: from 0.6 to 0.9 (with the guards of [`Optimise::guarded`])
/// every quad-dominant mean rose, by 0.011–0.045 (W1000 1× 0.888 → 0.908, car6 1× 0.894 →
/// 0.914, lever 1× 0.821 → 0.866): the smoothing leaves 45°/135° parallelograms where rows
/// meet, which the max-min moves square up. 0.97 (unguarded) added 0.001 for 20 % more time.
pub const OPTIMISE_BELOW: f64 = 0.9;
/// [`OPTIMISE_BELOW`] for all-quad meshes (`--element quad-only`), as it was before (see
/// [`QuadOptions::optimise`]).
pub const OPTIMISE_BELOW_ALL_QUAD: f64 = 0.6;
/// A worst-first move (`optimise_worst`) may shorten a side of the moved point down to this
/// fraction of the mean of its sides, not below (or below the shortest it has already): the
/// scaled Jacobian does not see a side shrinking, and an analyst's explicit time step does.
pub const MOVE_SIDE_FLOOR: f64 = 0.5;
/// Passes of `join_triangles`.
pub const JOIN_PASSES: usize = 3;
/// Quads at most between two triangles that `join_triangles` joins.
pub const JOIN_DEPTH: usize = 3;
/// Quality floors of the augmenting-path tiers (the last is [`QuadOptions::min_quality`]).
pub const REPAIR_TIERS: [f64; 3] = [0.7, 0.5, 0.0];
/// A smoothing move that lowers the star's worst scaled Jacobian is still taken when the worst
/// stays at least this and the star's mean rises.
pub const GOOD_QUALITY: f64 = 0.8;

/// Options of the recombination. `Default` gives the documented defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct QuadOptions {
    /// Smallest 3D scaled Jacobian (dimensionless, −1…1) of a quad made from two triangles;
    /// pairs below it stay triangles. Default [`DEFAULT_MIN_QUALITY`].
    pub min_quality: f64,
    /// Gauss–Seidel smoothing passes after the matching. Default
    /// [`DEFAULT_QUAD_SMOOTHING_PASSES`].
    pub smoothing_passes: usize,
    /// Triangles one augmenting-path search may visit. Default [`DEFAULT_REPAIR_VISITS`].
    pub repair_visits: usize,
    /// All quads (`--element quad-only`): after the recombination, every triangle left is joined
    /// to the nearest other one by a chord of split quads (module docs, step 8), and no poor quad
    /// is split into triangles. A face with an odd number of boundary segments keeps one
    /// triangle (no all-quad mesh exists on its boundary). Default `false`.
    pub all_quad: bool,
    /// Quad-dominant mode: join triangles by chords too (as [`QuadOptions::all_quad`] does),
    /// keeping only chords whose new quads, as first placed, all have a 3D scaled Jacobian of at
    /// least [`QuadOptions::chord_quality`]. Default `true`.
    pub chords: bool,
    /// See [`QuadOptions::chords`] (dimensionless, −1…1). Default [`DEFAULT_CHORD_QUALITY`].
    pub chord_quality: f64,
    /// Run the valence clean-up ([`valence`]: diagonal collapses and edge rotations that lower
    /// the number of irregular points, kept only where they raise the quality around them)
    /// after the doublets. Default `true`.
    pub clean_valence: bool,
    /// Run the mean-raising moves (module docs, step 10: steps of the new points along the
    /// gradient of their stars' sum of quality) on the final elements, after the valence
    /// clean-up, and again after the boundary sliding. Default `true`.
    pub raise_mean: bool,
    /// The frontal placement's angle limit for the right-angled triangles that pair into quads
    /// (degrees; [`crate::systems::mesh2d::Mesh2dOptions::angle_limit_deg`] of the quad
    /// faces' 2D mesh). Default [`QUAD_ANGLE_LIMIT_DEG`].
    pub angle_limit_deg: f64,
}

/// Default [`QuadOptions::angle_limit_deg`] (degrees): 30, not the triangle mesher's 35
/// ([`crate::systems::mesh2d::DEFAULT_ANGLE_LIMIT_DEG`]). With 35 the quad faces took 5–15 %
/// more points and their means fell (quad-dominant car6 at 1× 0.921 → 0.908, wheel 0.953 →
/// 0.942; wingbox's minimum 0.568 → 0.408).
pub const QUAD_ANGLE_LIMIT_DEG: f64 = 30.0;

/// How the worst-first moves (`optimise_worst`) run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Optimise {
    /// Stars whose worst scaled Jacobian is below this get the moves.
    pub below: f64,
    /// A move must also keep the star's sum of qualities within what its worst gains, and the
    /// moved point's sides at least [`MOVE_SIDE_FLOOR`] of their mean (quad-dominant mode).
    pub guarded: bool,
    /// Passes at most (each after the first visits only the stars that changed).
    pub passes: usize,
}

impl QuadOptions {
    /// The worst-first moves of this mode: below [`OPTIMISE_BELOW`] and guarded
    /// (quad-dominant), or below [`OPTIMISE_BELOW_ALL_QUAD`] and unguarded, as before, with
    /// [`QuadOptions::all_quad`]. Measured in all-quad mode: with the sum guard, W1000's
    /// minimum at H = 10 fell from 0.30 to 0.24 next to the chords' templates (at 0.9 and at
    /// 0.6 alike); without it, at 0.9, car6's quads below 0.4 at 1× rose from 354 to 514.
    pub fn optimise(&self) -> Optimise {
        if self.all_quad {
            Optimise {
                below: OPTIMISE_BELOW_ALL_QUAD,
                guarded: false,
                passes: OPTIMISE_PASSES,
            }
        } else {
            Optimise {
                below: OPTIMISE_BELOW,
                guarded: true,
                passes: OPTIMISE_PASSES,
            }
        }
    }
}

impl Default for QuadOptions {
    fn default() -> Self {
        QuadOptions {
            min_quality: DEFAULT_MIN_QUALITY,
            smoothing_passes: DEFAULT_QUAD_SMOOTHING_PASSES,
            repair_visits: DEFAULT_REPAIR_VISITS,
            all_quad: false,
            chords: true,
            chord_quality: DEFAULT_CHORD_QUALITY,
            clean_valence: true,
            raise_mean: true,
            angle_limit_deg: QUAD_ANGLE_LIMIT_DEG,
        }
    }
}

/// Counts of one face's recombination.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct QuadReport {
    /// Triangles given.
    pub triangles_in: usize,
    /// Quads made by the greedy matching.
    pub greedy: usize,
    /// Augmenting paths taken (each turns two triangles into one more quad).
    pub augmented: usize,
    /// Pairs of triangles joined through the quads between them ([`JOIN_DEPTH`]).
    pub joined: usize,
    /// Doublets removed.
    pub doublets: usize,
    /// Valence clean-up: quads removed by collapsing their diagonal ([`valence`]).
    pub collapses: usize,
    /// Valence clean-up: sides of two quads rotated ([`valence`]).
    pub rotations: usize,
    /// Poor quads split into two better triangles ([`SPLIT_BELOW`]).
    pub split: usize,
    /// Smoothing moves made.
    pub moves: usize,
    /// Chords: triangle pairs joined by a chord of split quads.
    pub chords: usize,
    /// Chords: points they added.
    pub chord_points: usize,
    /// Chords: triangles left after them, that no chord reached or whose chord was dropped
    /// (an odd face keeps one; before the final split of poor quads in quad-dominant mode).
    pub unpaired: usize,
    /// All-quad mode: pairs of neighbouring triangles left after the chords made into a quad
    /// below the usual quality floor.
    pub last_pairs: usize,
    /// Chords: a pass was undone because an element stayed invalid after
    /// smoothing (the face keeps the mesh of the pass before).
    pub chords_undone: bool,
    /// Triangles moved a step away from a neighbouring triangle they could not pair with
    /// (`separate_pairs`), so a chord could join them.
    pub separated: usize,
    /// All-quad mode: new points removed whose star held two of the triangles left, the star
    /// split anew into quads (`remove_star_points`).
    pub star_points: usize,
    /// The face's mapped grid ([`mapped`]: segments along its first and second side), when it
    /// is a four-sided face whose grid is valid.
    pub mapped_grid: Option<(usize, usize)>,
    /// The mapped grid was kept instead of the recombination (it was at least as good: its
    /// worst quad no worse, or above [`SPLIT_BELOW`], and its mean no lower).
    pub mapped: bool,
    /// Quads in the result.
    pub quads: usize,
    /// Triangles left.
    pub triangles: usize,
}

/// The face's surface as the recombination sees it: the UV → 3D map (`ix` with `lift3`, the 3D
/// position of its vertices) and `up`, the normal of the face's original facet under a UV point
/// (oriented as the face is), so that no element may turn over on the surface although it is
/// valid in UV (a point next to a cut edge whose 3D position was smoothed across the cut).
pub struct FaceMap<'a> {
    /// The face's UV index.
    pub ix: &'a UvIndex,
    /// 3D position of a vertex of the face's flattening.
    pub lift3: &'a dyn Fn(u32) -> DVec3,
    /// Oriented normal of the original facet of a triangle of `ix`.
    pub up: &'a dyn Fn(u32) -> DVec3,
}

/// An element's normal (3D corners in order): the cross product of its diagonals for a quad.
fn normal_of(p3: &[DVec3]) -> DVec3 {
    if p3.len() == 3 {
        (p3[1] - p3[0]).cross(p3[2] - p3[0])
    } else {
        (p3[2] - p3[0]).cross(p3[3] - p3[1])
    }
}

impl FaceMap<'_> {
    /// Whether the element with corners `p3` (3D) and UV centroid `c` faces the way the facet
    /// under `c` does (not checked off the face).
    fn upright(&self, p3: &[DVec3], c: DVec2) -> bool {
        self.ix
            .locate(c)
            .is_none_or(|h| normal_of(p3).dot((self.up)(h.tri)) > 0.0)
    }

    fn lift(&self, q: DVec2) -> Option<(DVec3, crate::uvmap::UvHit)> {
        self.ix.lift(q, |k| (self.lift3)(k))
    }
}

/// A face's mixed mesh: the input points (some new points may be removed by the doublet step:
/// `keep[i]` says which) and its elements, counter-clockwise in UV.
#[derive(Clone, Debug, Default)]
pub struct Recombined {
    /// Quads (indices into the face's points).
    pub quads: Vec<[u32; 4]>,
    /// Triangles left.
    pub tris: Vec<[u32; 3]>,
    /// Per point: still used.
    pub keep: Vec<bool>,
    /// Counts.
    pub report: QuadReport,
}

fn orient(a: DVec2, b: DVec2, c: DVec2) -> f64 {
    robust::orient2d(
        robust::Coord { x: a.x, y: a.y },
        robust::Coord { x: b.x, y: b.y },
        robust::Coord { x: c.x, y: c.y },
    )
}

fn quad_upright(q: [u32; 4], uv: &[DVec2], pos: &[DVec3], map: &FaceMap) -> bool {
    let c = q.iter().map(|&k| uv[k as usize]).sum::<DVec2>() / 4.0;
    map.upright(&q.map(|k| pos[k as usize]), c)
}

fn convex(uv: &[DVec2], q: [u32; 4]) -> bool {
    (0..4).all(|k| {
        orient(
            uv[q[(k + 3) % 4] as usize],
            uv[q[k] as usize],
            uv[q[(k + 1) % 4] as usize],
        ) > 0.0
    })
}

/// An element of the mixed mesh.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum El {
    T([u32; 3]),
    Q([u32; 4]),
}

impl El {
    fn nodes(&self) -> &[u32] {
        match self {
            El::T(t) => t,
            El::Q(q) => q,
        }
    }
}

fn el_quality(pos: &[DVec3], e: &El, v: usize, pv: DVec3) -> f64 {
    let p = |k: u32| if k as usize == v { pv } else { pos[k as usize] };
    match e {
        El::T(t) => tri_scaled_jacobian(t.map(p)),
        El::Q(q) => quad_quality(q.map(p)),
    }
}

/// The quality the quad smoothers measure: the 3D scaled Jacobian, capped at the shortest
/// side over the longest divided by [`SHORT_SIDE`] (the scaled Jacobian does not see a side
/// shrinking to nothing: its corners can stay square).
pub(crate) fn quad_quality(c: [DVec3; 4]) -> f64 {
    let (lo, hi) = (0..4)
        .map(|k| c[k].distance_squared(c[(k + 1) % 4]))
        .fold((f64::INFINITY, 0.0f64), |(a, b), l| (a.min(l), b.max(l)));
    quad_scaled_jacobian(c).min((lo / hi).sqrt() / SHORT_SIDE)
}

/// Smooth a recombined face's new points again (index `>= n_fixed` and set in `active`;
/// `o.smoothing_passes` rounds of the smoothing, then the worst-first moves of `o`'s mode, as
/// in [`recombine`]) after its boundary points moved ([`crate::systems::slide`]). Returns the
/// moves made.
#[allow(clippy::too_many_arguments)]
pub(crate) fn resmooth(
    tris: &[[u32; 3]],
    quads: &[[u32; 4]],
    uv: &mut [DVec2],
    pos: &mut [DVec3],
    n_fixed: usize,
    active: &[bool],
    map: &FaceMap,
    o: &QuadOptions,
) -> usize {
    let els: Vec<El> = tris
        .iter()
        .map(|&t| El::T(t))
        .chain(quads.iter().map(|&q| El::Q(q)))
        .collect();
    let mut moves = repeat(o.smoothing_passes, || {
        smooth(&els, uv, pos, n_fixed, active, map)
    }) + optimise_worst(&els, uv, pos, n_fixed, active, map, o.optimise());
    if o.raise_mean {
        moves += raise_mean(&els, uv, pos, n_fixed, active, map, f64::INFINITY);
    }
    moves
}

/// Whether element `e` with point `v` at `pv` (UV) / `x` (3D) is valid: counter-clockwise
/// (triangle) or strictly convex (quad) in UV, exact, and upright on the surface: its normal
/// agrees with `up`, the normal of the facet under the moved point (one facet for the star: the
/// check is against turning over, which a neighbouring facet's tilt does not hide).
#[allow(clippy::too_many_arguments)]
fn el_valid(uv: &[DVec2], pos: &[DVec3], e: &El, v: usize, pv: DVec2, x: DVec3, up: DVec3) -> bool {
    let p = |k: u32| if k as usize == v { pv } else { uv[k as usize] };
    let ok = match e {
        El::T(t) => orient(p(t[0]), p(t[1]), p(t[2])) > 0.0,
        El::Q(q) => (0..4).all(|k| orient(p(q[(k + 3) % 4]), p(q[k]), p(q[(k + 1) % 4])) > 0.0),
    };
    let p3: SmallVec<[DVec3; 4]> = e
        .nodes()
        .iter()
        .map(|&k| if k as usize == v { x } else { pos[k as usize] })
        .collect();
    ok && normal_of(&p3).dot(up) > 0.0
}

/// The quad of triangles `t1 = [a, b, c]` and `t2` across side `a → b` (`t2 = [b, a, d]`):
/// `[a, d, b, c]`, counter-clockwise like both.
fn pair_quad(t1: [u32; 3], k: usize, t2: [u32; 3]) -> Option<[u32; 4]> {
    let (a, b, c) = (t1[k], t1[(k + 1) % 3], t1[(k + 2) % 3]);
    let d = *t2.iter().find(|&&x| x != a && x != b)?;
    Some([a, d, b, c])
}

/// Recombine a face's triangles into quads (see the module docs). `uv` / `pos` are the points'
/// UV and 3D positions (updated by the smoothing), `n_fixed` the points that never move (the
/// boundary, constraint and hard points come first), `locked` the sides that must stay edges
/// (loop sides, constraints; as `(min, max)`), `map` the face's surface.
#[allow(clippy::too_many_arguments)]
pub fn recombine(
    tris: &[[u32; 3]],
    uv: &mut Vec<DVec2>,
    pos: &mut Vec<DVec3>,
    n_fixed: usize,
    locked: &FxHashSet<(u32, u32)>,
    map: &FaceMap,
    o: &QuadOptions,
) -> Recombined {
    let nt = tris.len();
    let mut report = QuadReport {
        triangles_in: nt,
        ..Default::default()
    };
    // triangle neighbours across each side
    let mut side: FxHashMap<(u32, u32), (u32, u8)> = FxHashMap::default();
    side.reserve(nt * 2);
    let mut nbr = vec![[u32::MAX; 3]; nt];
    for (t, tri) in tris.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            if let Some((u, j)) = side.remove(&(b, a)) {
                nbr[t][k] = u;
                nbr[u as usize][j as usize] = t as u32;
            } else {
                side.insert((a, b), (t as u32, k as u8));
            }
        }
    }
    let n = uv.len();
    let acute = acute_corners(tris, pos, n_fixed, n, o);
    let mut keep = vec![true; n];
    let mut mate = vec![u32::MAX; nt];
    let mut ed = Edmonds::new(nt);
    let mut els: Vec<El> = Vec::with_capacity(nt);
    for round in 0..MATCH_ROUNDS {
        // candidates at the current positions: (quality, t1, k, t2), t1 < t2
        let mut cand_q = vec![[f64::NEG_INFINITY; 3]; nt];
        let mut cands: Vec<(f64, u32, u8, u32)> = Vec::with_capacity(nt * 3 / 2);
        for (t, tri) in tris.iter().enumerate() {
            for k in 0..3 {
                let u = nbr[t][k];
                if u == u32::MAX || (u as usize) < t {
                    continue;
                }
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                if locked.contains(&(a.min(b), a.max(b))) {
                    continue;
                }
                let Some(q) = pair_quad(*tri, k, tris[u as usize]) else {
                    continue;
                };
                if q.iter().any(|&v| acute[v as usize])
                    || !convex(uv, q)
                    || !quad_upright(q, uv, pos, map)
                {
                    continue;
                }
                let s = quad_scaled_jacobian(q.map(|i| pos[i as usize]));
                if s.is_nan() || s < o.min_quality {
                    continue;
                }
                cand_q[t][k] = s;
                let j = (0..3)
                    .find(|&j| nbr[u as usize][j] == t as u32)
                    .unwrap_or(0);
                cand_q[u as usize][j] = s;
                cands.push((s, t as u32, k as u8, u));
            }
        }
        if round == 0 {
            cands.sort_by(|x, y| y.0.total_cmp(&x.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
            for &(_, t, _, u) in &cands {
                if mate[t as usize] == u32::MAX && mate[u as usize] == u32::MAX {
                    mate[t as usize] = u;
                    mate[u as usize] = t;
                    report.greedy += 1;
                }
            }
        }
        // augmenting paths (Edmonds' blossoms), in tiers of quality
        let mut found = 0;
        for &floor in &REPAIR_TIERS {
            let floor = floor.max(o.min_quality);
            for s in 0..nt {
                if mate[s] == u32::MAX
                    && ed.augment(s as u32, &nbr, &cand_q, floor, &mut mate, o.repair_visits)
                {
                    found += 1;
                }
            }
        }
        report.augmented += found;
        if round > 0 && found == 0 {
            break;
        }
        // elements
        els.clear();
        for t in 0..nt {
            let u = mate[t];
            if u == u32::MAX {
                els.push(El::T(tris[t]));
            } else if (t as u32) < u {
                let k = (0..3).find(|&k| nbr[t][k] == u).unwrap_or(0);
                match pair_quad(tris[t], k, tris[u as usize]) {
                    Some(q) => els.push(El::Q(q)),
                    None => {
                        els.push(El::T(tris[t]));
                        els.push(El::T(tris[u as usize]));
                    }
                }
            }
        }
        // smoothing; the next round re-pairs around the triangles left, at the smoothed
        // positions
        report.moves += repeat(o.smoothing_passes, || {
            smooth(&els, uv, pos, n_fixed, &keep, map)
        });
        if !els.iter().any(|e| matches!(e, El::T(_))) {
            break;
        }
    }
    // triangles a few quads apart: their union with the quads between is an even polygon,
    // split anew into quads
    let mut joined = 0;
    for _ in 0..JOIN_PASSES {
        let j = join_triangles(&mut els, uv, pos, locked, &acute, o.min_quality, map);
        joined += j;
        if j == 0 {
            break;
        }
    }
    report.joined = joined;
    if joined > 0 {
        report.moves += repeat(o.smoothing_passes, || {
            smooth(&els, uv, pos, n_fixed, &keep, map)
        });
    }
    report.doublets = remove_doublets(&mut els, uv, pos, n_fixed, &mut keep);
    report.moves += optimise_worst(&els, uv, pos, n_fixed, &keep, map, o.optimise());
    let chords = o.all_quad || o.chords;
    if chords {
        // poor quads split into two better triangles, which the chords turn into quads again
        report.split += split_poor_quads(&mut els, uv, pos);
    }
    if chords {
        // chords, then smoothing; a second pass takes the triangles whose chords were dropped
        // (the mesh around them has changed). Every valid chord for all quads; in quad-dominant
        // mode only good ones.
        let floor = if o.all_quad {
            f64::NEG_INFINITY
        } else {
            o.chord_quality
        };
        // all quads: a face's last triangles may lie far apart (wheel at 0.5x: two faces of
        // some 7 000 quads each kept a pair 4 000 visits apart); quad-dominant keeps the cap
        // (unlimited there only turned 70 of wheel 0.5x's triangles into 66)
        let max_visits = if o.all_quad { usize::MAX } else { CHORD_VISITS };
        let has_tris = |els: &[El]| els.iter().any(|e| matches!(e, El::T(_)));
        let chord_passes = |els: &mut Vec<El>,
                            uv: &mut Vec<DVec2>,
                            pos: &mut Vec<DVec3>,
                            keep: &mut Vec<bool>,
                            report: &mut QuadReport| {
            for _ in 0..CHORD_PASSES {
                if !has_tris(els) {
                    break;
                }
                let saved = (els.clone(), uv.clone(), pos.clone(), keep.clone());
                let Some(c) =
                    chord_split(els, uv, pos, keep, locked, &acute, floor, max_visits, map)
                else {
                    report.chords_undone = true;
                    break;
                };
                report.chords += c.paths;
                report.chord_points += c.points;
                if c.paths == 0 {
                    break;
                }
                report.moves += repeat(o.smoothing_passes, || {
                    smooth(els, uv, pos, n_fixed, keep, map)
                });
                report.moves += optimise_worst(els, uv, pos, n_fixed, keep, map, o.optimise());
                if !all_valid(els, uv, pos, map) {
                    // quads the pass left folded in 3D, every element else valid: each is split
                    // into its two better triangles, which the next pass pairs anew (wheel at
                    // 1x: one folded corner quad, where undoing the pass left 46 triangles);
                    // anything else (found by the check after the split) undoes the pass
                    let folded = split_folded_quads(els, uv, pos);
                    if folded > 0 && all_valid(els, uv, pos, map) {
                        report.split += folded;
                        continue;
                    }
                    report.chords_undone = true;
                    (*els, *uv, *pos, *keep) = saved;
                    break;
                }
            }
        };
        chord_passes(&mut els, uv, pos, &mut keep, &mut report);
        let worst_quad = |els: &[El], pos: &[DVec3]| {
            els.iter()
                .filter_map(|e| match e {
                    El::Q(q) => Some(quad_scaled_jacobian(q.map(|k| pos[k as usize]))),
                    El::T(_) => None,
                })
                .fold(f64::INFINITY, f64::min)
        };
        // all quads, after a step that leaves triangles a chord may now join: the state before
        // the step and its worst quad, then the chords once more; the step and its chords are
        // undone together (report too) when they leave a quad below the worst before and
        // SEPARATE_FLOOR (on lever and car6 by part the moves apart made quads of 0.016-0.056
        // where the deck's worst had been 0.072-0.093)
        type Before = (
            (Vec<El>, Vec<DVec2>, Vec<DVec3>, Vec<bool>, QuadReport),
            f64,
        );
        let before_step =
            |els: &[El], uv: &[DVec2], pos: &[DVec3], keep: &[bool], r: &QuadReport| -> Before {
                let saved = (
                    els.to_vec(),
                    uv.to_vec(),
                    pos.to_vec(),
                    keep.to_vec(),
                    r.clone(),
                );
                (saved, worst_quad(els, pos))
            };
        let chords_after_step = |els: &mut Vec<El>,
                                 uv: &mut Vec<DVec2>,
                                 pos: &mut Vec<DVec3>,
                                 keep: &mut Vec<bool>,
                                 report: &mut QuadReport,
                                 (saved, worst): Before| {
            chord_passes(els, uv, pos, keep, report);
            if worst_quad(els, pos) < worst.min(SEPARATE_FLOOR) {
                (*els, *uv, *pos, *keep, *report) = saved;
            }
        };
        // triangles left side by side that no chord joined: one of each pair moved a step away
        if o.all_quad && !report.chords_undone && has_tris(&els) {
            let before = before_step(&els, uv, pos, &keep, &report);
            report.separated = separate_pairs(&mut els, uv, pos, locked, &acute, map);
            if report.separated > 0 {
                chords_after_step(&mut els, uv, pos, &mut keep, &mut report, before);
            }
        }
        // last resort: two triangles left side by side make a poorer quad ([`pair_any`]); such
        // pairs may leave the triangles still alone a quad apart (a strip face without inner
        // points, W1000 0.5x by part: a fan of six)
        if o.all_quad {
            report.last_pairs = pair_any(&mut els, uv, pos, locked, map);
            if report.last_pairs > 0 && !report.chords_undone && has_tris(&els) {
                // the pairs stay whatever the chords give: the guard measures from them
                let before = before_step(&els, uv, pos, &keep, &report);
                chords_after_step(&mut els, uv, pos, &mut keep, &mut report, before);
            }
        }
        // two triangles left that share a new point of quads else: the point goes, and its
        // star is split anew into quads (wheel at 1x: the two halves of a folded quad on a
        // point of two triangles and two quads, which no chord can join)
        if o.all_quad && has_tris(&els) {
            let (saved, worst) = before_step(&els, uv, pos, &keep, &report);
            report.star_points =
                remove_star_points(&mut els, uv, pos, n_fixed, &mut keep, locked, map);
            if report.star_points > 0 {
                report.moves += repeat(o.smoothing_passes, || {
                    smooth(&els, uv, pos, n_fixed, &keep, map)
                });
                report.moves += optimise_worst(&els, uv, pos, n_fixed, &keep, map, o.optimise());
                if !all_valid(&els, uv, pos, map)
                    || worst_quad(&els, pos) < worst.min(SEPARATE_FLOOR)
                {
                    (els, *uv, *pos, keep, report) = saved;
                }
            }
        }
        report.unpaired = els.iter().filter(|e| matches!(e, El::T(_))).count();
    }
    if o.all_quad {
        // the elements are final: the worst-first moves go on where the passes before stopped
        // (car6 at 0.5x: a quad of 0.284 next to the chords' templates rose to 0.420)
        let polish = Optimise {
            passes: POLISH_PASSES,
            ..o.optimise()
        };
        report.moves += optimise_worst(&els, uv, pos, n_fixed, &keep, map, polish);
    }
    if o.clean_valence {
        // on the final elements, so that no pairing or chord after it is changed by it; the
        // face keeps it only when its worst quad holds and its quad mean rises
        let saved = (els.clone(), uv.clone(), pos.clone(), keep.clone());
        let (lo0, mean0) = quad_min_mean_els(&els, pos);
        let c = valence::clean_valence(&mut els, uv, pos, n_fixed, &mut keep, locked, map);
        if c.collapses + c.rotations > 0 {
            let moves = repeat(o.smoothing_passes, || {
                smooth(&els, uv, pos, n_fixed, &keep, map)
            }) + optimise_worst(&els, uv, pos, n_fixed, &keep, map, o.optimise());
            let (lo1, mean1) = quad_min_mean_els(&els, pos);
            if lo1 >= lo0 - 1e-12 && mean1 > mean0 && all_valid(&els, uv, pos, map) {
                report.collapses = c.collapses;
                report.rotations = c.rotations;
                report.moves += moves;
            } else {
                (els, *uv, *pos, keep) = saved;
            }
        }
    }
    if o.raise_mean {
        report.moves += raise_mean(&els, uv, pos, n_fixed, &keep, map, f64::INFINITY);
    }
    let mut out = Recombined {
        keep,
        ..Default::default()
    };
    if !o.all_quad {
        report.split += split_poor_quads(&mut els, uv, pos);
    }
    for e in els {
        match e {
            El::T(t) => out.tris.push(t),
            El::Q(q) => out.quads.push(q),
        }
    }
    report.quads = out.quads.len();
    report.triangles = out.tris.len();
    out.report = report;
    out
}

/// Augmenting-path search of Edmonds' blossom algorithm on the triangle adjacency graph (each
/// triangle has at most three neighbours), with its arrays reset only where a search went, so
/// each search costs what it visits.
struct Edmonds {
    base: Vec<u32>,
    parent: Vec<u32>,
    used: Vec<bool>,
    blossom: Vec<bool>,
    on_path: Vec<bool>,
    touched: Vec<u32>,
    queue: std::collections::VecDeque<u32>,
}

impl Edmonds {
    fn new(n: usize) -> Self {
        Edmonds {
            base: (0..n as u32).collect(),
            parent: vec![u32::MAX; n],
            used: vec![false; n],
            blossom: vec![false; n],
            on_path: vec![false; n],
            touched: Vec::new(),
            queue: Default::default(),
        }
    }

    fn touch(&mut self, v: u32) {
        if !self.used[v as usize] && self.parent[v as usize] == u32::MAX {
            self.touched.push(v);
        }
    }

    fn reset(&mut self) {
        for &v in &self.touched {
            let v = v as usize;
            self.base[v] = v as u32;
            self.parent[v] = u32::MAX;
            self.used[v] = false;
            self.blossom[v] = false;
        }
        self.touched.clear();
        self.queue.clear();
    }

    fn lca(&mut self, mut a: u32, mut b: u32, mate: &[u32]) -> u32 {
        let mut path: SmallVec<[u32; 32]> = SmallVec::new();
        loop {
            a = self.base[a as usize];
            self.on_path[a as usize] = true;
            path.push(a);
            if mate[a as usize] == u32::MAX {
                break;
            }
            a = self.parent[mate[a as usize] as usize];
        }
        let r = loop {
            b = self.base[b as usize];
            if self.on_path[b as usize] {
                break b;
            }
            b = self.parent[mate[b as usize] as usize];
        };
        for v in path {
            self.on_path[v as usize] = false;
        }
        r
    }

    fn mark_path(&mut self, mut v: u32, b: u32, mut child: u32, mate: &[u32]) {
        while self.base[v as usize] != b {
            let m = mate[v as usize];
            self.blossom[self.base[v as usize] as usize] = true;
            self.blossom[self.base[m as usize] as usize] = true;
            self.parent[v as usize] = child;
            child = m;
            v = self.parent[m as usize];
        }
    }

    /// Search an augmenting path from the unmatched `root` along sides whose candidate quality
    /// is at least `floor`; when found, flip it in `mate`. Gives up after `visits` triangles.
    fn augment(
        &mut self,
        root: u32,
        nbr: &[[u32; 3]],
        cand_q: &[[f64; 3]],
        floor: f64,
        mate: &mut [u32],
        visits: usize,
    ) -> bool {
        self.touch(root);
        self.used[root as usize] = true;
        self.queue.push_back(root);
        let mut end = None;
        'search: while let Some(v) = self.queue.pop_front() {
            for k in 0..3 {
                let to = nbr[v as usize][k];
                if to == u32::MAX
                    || cand_q[v as usize][k].is_nan()
                    || cand_q[v as usize][k] < floor
                    || self.base[v as usize] == self.base[to as usize]
                    || mate[v as usize] == to
                {
                    continue;
                }
                let to_mate = mate[to as usize];
                if to == root || (to_mate != u32::MAX && self.parent[to_mate as usize] != u32::MAX)
                {
                    let cur = self.lca(v, to, mate);
                    self.mark_path(v, cur, to, mate);
                    self.mark_path(to, cur, v, mate);
                    for i in 0..self.touched.len() {
                        let x = self.touched[i] as usize;
                        if self.blossom[self.base[x] as usize] {
                            self.base[x] = cur;
                            if !self.used[x] {
                                self.used[x] = true;
                                self.queue.push_back(x as u32);
                            }
                        }
                    }
                    for i in 0..self.touched.len() {
                        let x = self.touched[i] as usize;
                        self.blossom[x] = false;
                    }
                } else if self.parent[to as usize] == u32::MAX {
                    self.touch(to);
                    self.parent[to as usize] = v;
                    if to_mate == u32::MAX {
                        end = Some(to);
                        break 'search;
                    }
                    self.touch(to_mate);
                    self.used[to_mate as usize] = true;
                    self.queue.push_back(to_mate);
                    if self.touched.len() > visits {
                        break 'search;
                    }
                }
            }
        }
        let found = end.is_some();
        let mut v = end.unwrap_or(u32::MAX);
        while v != u32::MAX {
            let pv = self.parent[v as usize];
            let ppv = mate[pv as usize];
            mate[v as usize] = pv;
            mate[pv as usize] = v;
            v = ppv;
        }
        self.reset();
        found
    }
}

/// A chain of elements (indices), from one triangle to another.
type Chain = SmallVec<[u32; 8]>;
/// The quads of a polygon's quadrangulation.
type Quads = SmallVec<[[u32; 4]; 4]>;
/// Best quadrangulations of sub-polygons, by their first and last ring index.
type Memo = FxHashMap<(usize, usize), Option<(f64, Quads)>>;

/// Join pairs of triangles at most [`JOIN_DEPTH`] quads apart (a chain of elements, each sharing
/// a side with the next, none of the sides locked): the chain's union is a polygon of an even
/// number of corners, which is split anew into quads (the split with the best worst 3D scaled
/// Jacobian among all quadrangulations by diagonals, each quad convex in UV), when its worst is
/// at least `min_quality`. This reaches splits that no pairing of the fixed triangles has (the
/// diagonals are new). Returns the pairs joined.
fn join_triangles(
    els: &mut Vec<El>,
    uv: &[DVec2],
    pos: &[DVec3],
    locked: &FxHashSet<(u32, u32)>,
    acute: &[bool],
    min_quality: f64,
    map: &FaceMap,
) -> usize {
    let side = side_map(els);
    let across = |i: u32, k: usize, els: &[El]| -> Option<u32> {
        let n = els[i as usize].nodes();
        let (a, b) = (n[k], n[(k + 1) % n.len()]);
        if locked.contains(&(a.min(b), a.max(b))) {
            return None;
        }
        side.get(&(a.min(b), a.max(b)))
            .and_then(|l| (l.len() == 2).then(|| if l[0] == i { l[1] } else { l[0] }))
    };
    // a triangle at an acute corner stays as it is
    let mut dirty: Vec<bool> = els.iter().map(|e| at_acute(e, acute)).collect();
    let mut replaced: Vec<(Chain, Quads)> = Vec::new();
    let mut joined = 0;
    for t in 0..els.len() as u32 {
        if dirty[t as usize] || !matches!(els[t as usize], El::T(_)) {
            continue;
        }
        // breadth-first over quads, to the nearest other triangle
        let mut prev: FxHashMap<u32, u32> = FxHashMap::default();
        prev.insert(t, u32::MAX);
        let mut layer = vec![t];
        let mut best: Option<(f64, Chain, Quads)> = None;
        for _depth in 0..=JOIN_DEPTH {
            let mut next = Vec::new();
            for &x in &layer {
                let m = els[x as usize].nodes().len();
                for k in 0..m {
                    let Some(y) = across(x, k, els) else { continue };
                    if dirty[y as usize] || prev.contains_key(&y) {
                        continue;
                    }
                    prev.insert(y, x);
                    match els[y as usize] {
                        El::T(_) => {
                            let mut chain: Chain = SmallVec::new();
                            let mut c = y;
                            while c != u32::MAX {
                                chain.push(c);
                                c = prev[&c];
                            }
                            if let Some((q, split)) = requad(&chain, els, uv, pos, map) {
                                if q >= min_quality && best.as_ref().is_none_or(|b| q > b.0) {
                                    best = Some((q, chain, split));
                                }
                            }
                        }
                        El::Q(_) => next.push(y),
                    }
                }
            }
            if best.is_some() || next.is_empty() {
                break;
            }
            layer = next;
        }
        if let Some((_, chain, split)) = best {
            for &c in &chain {
                dirty[c as usize] = true;
            }
            replaced.push((chain, split));
            joined += 1;
        }
    }
    if joined > 0 {
        let mut gone = vec![false; els.len()];
        let mut add = Vec::new();
        for (chain, split) in replaced {
            for c in chain {
                gone[c as usize] = true;
            }
            add.extend(split.into_iter().map(El::Q));
        }
        drop_gone(els, &gone, add);
    }
    joined
}

/// The best quadrangulation of the union of the element chain `chain` (its outline must be one
/// simple loop through every corner of its elements, of an even count up to 10): the worst 3D
/// scaled Jacobian and the quads (counter-clockwise).
fn requad(
    chain: &[u32],
    els: &[El],
    uv: &[DVec2],
    pos: &[DVec3],
    map: &FaceMap,
) -> Option<(f64, Quads)> {
    // outline: directed sides used once
    let mut sides: SmallVec<[(u32, u32); 24]> = SmallVec::new();
    let mut corners: SmallVec<[u32; 16]> = SmallVec::new();
    for &c in chain {
        let n = els[c as usize].nodes();
        for k in 0..n.len() {
            sides.push((n[k], n[(k + 1) % n.len()]));
            if !corners.contains(&n[k]) {
                corners.push(n[k]);
            }
        }
    }
    let outline: SmallVec<[(u32, u32); 24]> = sides
        .iter()
        .copied()
        .filter(|&(a, b)| !sides.contains(&(b, a)))
        .collect();
    let m = outline.len();
    // one simple loop through every corner: each corner starts exactly one outline side
    if !m.is_multiple_of(2)
        || m > 10
        || m != corners.len()
        || corners
            .iter()
            .any(|&c| outline.iter().filter(|s| s.0 == c).count() != 1)
    {
        return None;
    }
    let mut ring: SmallVec<[u32; 10]> = SmallVec::new();
    let mut cur = outline[0].0;
    for _ in 0..m {
        ring.push(cur);
        let nx = outline.iter().find(|s| s.0 == cur)?.1;
        cur = nx;
    }
    if cur != ring[0] {
        return None;
    }
    let mut memo: Memo = FxHashMap::default();
    quadrangulate(&ring, 0, m - 1, uv, pos, map, &mut memo)
}

/// Best quadrangulation of the sub-polygon `ring[i..=j]` (closed by the side `j → i`).
fn quadrangulate(
    ring: &[u32],
    i: usize,
    j: usize,
    uv: &[DVec2],
    pos: &[DVec3],
    map: &FaceMap,
    memo: &mut Memo,
) -> Option<(f64, Quads)> {
    let n = j - i + 1;
    if n < 4 || !n.is_multiple_of(2) {
        return None;
    }
    if let Some(r) = memo.get(&(i, j)) {
        return r.clone();
    }
    let quad_ok = |q: [u32; 4]| {
        if !convex(uv, q) || !quad_upright(q, uv, pos, map) {
            return None;
        }
        Some(quad_scaled_jacobian(q.map(|k| pos[k as usize])))
    };
    let mut best: Option<(f64, Quads)> = None;
    if n == 4 {
        best = quad_ok([ring[i], ring[i + 1], ring[i + 2], ring[i + 3]]).map(|q| {
            (
                q,
                SmallVec::from_slice(&[[ring[i], ring[i + 1], ring[i + 2], ring[i + 3]]]),
            )
        });
    } else {
        // the quad on side j → i: [ring[i], ring[a], ring[b], ring[j]] with the pieces between
        // of even corner counts (each piece includes its two ends)
        for a in (i + 1..j).step_by(2) {
            for b in (a + 1..j).step_by(2) {
                let q = [ring[i], ring[a], ring[b], ring[j]];
                let Some(s) = quad_ok(q) else { continue };
                let mut worst = s;
                let mut quads: Quads = SmallVec::from_slice(&[q]);
                let mut ok = true;
                for (x, y) in [(i, a), (a, b), (b, j)] {
                    if y == x + 1 {
                        continue;
                    }
                    match quadrangulate(ring, x, y, uv, pos, map, memo) {
                        Some((w, qs)) => {
                            worst = worst.min(w);
                            quads.extend(qs);
                        }
                        None => {
                            ok = false;
                            break;
                        }
                    }
                }
                if ok && best.as_ref().is_none_or(|bq| worst > bq.0) {
                    best = Some((worst, quads));
                }
            }
        }
    }
    memo.insert((i, j), best.clone());
    best
}

/// Point `v`'s star in the point → element CSR `(off, star)`, with its worst and sum of 3D
/// quality, when it has elements and its worst is not at least `below` (the points a smoothing
/// pass or a move visits).
fn poor_star<'a>(
    els: &[El],
    pos: &[DVec3],
    (off, star): (&[u32], &'a [u32]),
    v: usize,
    below: f64,
) -> Option<(&'a [u32], f64, f64)> {
    let st = &star[off[v] as usize..off[v + 1] as usize];
    if st.is_empty() {
        return None;
    }
    let (q0, sum0) = star_quality(els, pos, st, v, pos[v]);
    if q0 >= below {
        return None;
    }
    // (a NaN worst is visited)
    Some((st, q0, sum0))
}

/// The mean UV distance from point `v` to the other corners of the elements of its star `st`.
fn star_side_mean(els: &[El], uv: &[DVec2], st: &[u32], v: usize) -> f64 {
    let (mut len, mut cnt) = (0.0, 0);
    for &e in st {
        for &k in els[e as usize].nodes() {
            if k as usize != v {
                len += uv[k as usize].distance(uv[v]);
                cnt += 1;
            }
        }
    }
    len / cnt.max(1) as f64
}

/// Worst and sum of the 3D scaled Jacobian of the star `st` of point `v` with `v` at `pv`.
fn star_quality(els: &[El], pos: &[DVec3], st: &[u32], v: usize, pv: DVec3) -> (f64, f64) {
    st.iter()
        .map(|&e| el_quality(pos, &els[e as usize], v, pv))
        .fold((f64::INFINITY, 0.0), |(lo, sum), q| (lo.min(q), sum + q))
}

/// The 3D position of point `v` moved to `cand` in UV, when the move is allowed: the point lifts
/// onto the face without clamping and every element of its star `st` stays valid
/// ([`el_valid`]).
fn checked_move(
    els: &[El],
    uv: &[DVec2],
    pos: &[DVec3],
    st: &[u32],
    v: usize,
    cand: DVec2,
    map: &FaceMap,
) -> Option<DVec3> {
    let (x, h) = map.lift(cand)?;
    let up = (map.up)(h.tri);
    (!h.clamped
        && st
            .iter()
            .all(|&e| el_valid(uv, pos, &els[e as usize], v, cand, x, up)))
    .then_some(x)
}

/// Whether every element of star `st` is still valid as [`all_valid`] judges it (upright on
/// the facet under its own UV centroid, not only on the facet under the moved point, which
/// [`checked_move`] checks) with point `v` at `cand` (UV) and `x` (3D). It is asked only of
/// a move about to be taken (it locates each element's centroid), so that the smoothing never
/// makes an element that the chords' final check would reject.
#[allow(clippy::too_many_arguments)]
fn star_upright(
    els: &[El],
    uv: &[DVec2],
    pos: &[DVec3],
    st: &[u32],
    v: usize,
    cand: DVec2,
    x: DVec3,
    map: &FaceMap,
) -> bool {
    st.iter().all(|&e| {
        el_ok(
            els[e as usize].nodes(),
            |k| {
                if k as usize == v {
                    cand
                } else {
                    uv[k as usize]
                }
            },
            |k| if k as usize == v { x } else { pos[k as usize] },
            map,
        )
    })
}

/// Worst-first local optimisation, [`OPTIMISE_PASSES`] Gauss–Seidel passes: each new point
/// whose star's worst 3D scaled Jacobian is below `opt.below` ([`QuadOptions::optimise`])
/// tries compass moves in UV (8 directions, steps of 1/4, 1/8 and 1/16 of its mean side) and
/// takes the one that raises the star's worst the most (valid in UV, lifted without clamping;
/// with `opt.guarded`, also losing no more of the star's sum than the worst gains, and keeping
/// the point's sides at least [`MOVE_SIDE_FLOOR`] of their mean). After the first pass, a pass
/// visits only the points in the stars of the points that moved in the pass before: a point
/// left out of a pass whose star changes during it waits for the next pass, and after the
/// last pass it is not visited (the only way this differs from visiting every point each pass;
/// quad-only results moved by a few quads). Returns the moves made.
fn optimise_worst(
    els: &[El],
    uv: &mut [DVec2],
    pos: &mut [DVec3],
    n_fixed: usize,
    keep: &[bool],
    map: &FaceMap,
    opt: Optimise,
) -> usize {
    let n = uv.len();
    let (off, star) = stars(els, n);
    let mut moves = 0;
    let dirs: [DVec2; 8] = std::array::from_fn(|k| {
        let a = k as f64 * std::f64::consts::FRAC_PI_4;
        DVec2::new(a.cos(), a.sin())
    });
    let mut active = vec![true; n];
    for _ in 0..opt.passes {
        let mut next = vec![false; n];
        let before = moves;
        for v in n_fixed..n {
            if !keep[v] || !active[v] {
                continue;
            }
            let Some((st, q0, sum0)) = poor_star(els, pos, (&off, &star), v, opt.below) else {
                continue;
            };
            let len = star_side_mean(els, uv, st, v);
            // v's sides (guarded moves only): a move may shorten them only down to
            // MOVE_SIDE_FLOOR of their mean (or to the shortest they are already)
            let mut ends: SmallVec<[u32; 16]> = SmallVec::new();
            for &e in st.iter().filter(|_| opt.guarded) {
                let n = els[e as usize].nodes();
                let m = n.len();
                if let Some(r) = (0..m).find(|&k| n[k] as usize == v) {
                    for w in [n[(r + 1) % m], n[(r + m - 1) % m]] {
                        if !ends.contains(&w) {
                            ends.push(w);
                        }
                    }
                }
            }
            let shortest = |x: DVec3| {
                ends.iter()
                    .map(|&w| x.distance(pos[w as usize]))
                    .fold(f64::INFINITY, f64::min)
            };
            let mean3 = ends
                .iter()
                .map(|&w| pos[v].distance(pos[w as usize]))
                .sum::<f64>()
                / ends.len().max(1) as f64;
            let side_floor = shortest(pos[v]).min(MOVE_SIDE_FLOOR * mean3);
            let mut best = (q0, uv[v], pos[v]);
            for frac in [0.25, 0.125, 0.0625] {
                let center = best.1;
                for d in &dirs {
                    let cand = center + *d * (frac * len);
                    let Some(x) = checked_move(els, uv, pos, st, v, cand, map) else {
                        continue;
                    };
                    let (q, sum) = star_quality(els, pos, st, v, x);
                    if q > best.0 + 1e-9
                        && (!opt.guarded || (sum >= sum0 - (q - q0) && shortest(x) >= side_floor))
                        && star_upright(els, uv, pos, st, v, cand, x, map)
                    {
                        best = (q, cand, x);
                    }
                }
            }
            if best.0 > q0 {
                uv[v] = best.1;
                pos[v] = best.2;
                moves += 1;
                for &e in st {
                    for &k in els[e as usize].nodes() {
                        next[k as usize] = true;
                    }
                }
            }
        }
        if moves == before {
            break;
        }
        active = next;
    }
    moves
}

/// **Mean-raising moves** on a face's final elements, [`MEAN_PASSES`] Gauss–Seidel passes:
/// each new point (index `>= n_fixed`, set in `active`) whose star's worst 3D scaled Jacobian
/// is below [`MEAN_SKIP_ABOVE`] moves in UV along the gradient of its star's *sum* of 3D
/// scaled Jacobians (forward differences, [`MEAN_GRADIENT_STEP`]), by the longest of
/// [`MEAN_STEPS`] of its mean side that raises the sum, keeping the star's worst at least
/// [`MEAN_FLOOR`] (or what it was, where lower), every element valid in UV, the point lifted
/// without clamping and every element upright on the surface ([`checked_move`],
/// [`star_upright`]). The smoothing before ([`smooth`]: the isoparametric ideal positions) and
/// the worst-first moves do not aim at the mean: on the shared decks this pass raised every
/// quad row's mean (quad-dominant +0.006 to +0.019, all-quad +0.019 to +0.043) and the
/// triangle rows' by up to +0.012 (on the triangle meshes, [`raise_mean_tris`]).
///
/// The face keeps the moves only when its worst element (the quality the smoothers measure:
/// the 3D scaled Jacobian, for quads capped for short sides, [`quad_quality`]) is no lower and
/// the sum is higher; otherwise every point is put back. `outside_min` is the worst of the
/// face's elements that are not in `els` (`els` may be the part of a face around its active
/// points, [`raise_mean_tris`]; `f64::INFINITY` when it is the whole face), so the test is the
/// whole face's. Returns the moves kept.
fn raise_mean(
    els: &[El],
    uv: &mut [DVec2],
    pos: &mut [DVec3],
    n_fixed: usize,
    active: &[bool],
    map: &FaceMap,
    outside_min: f64,
) -> usize {
    let n = uv.len();
    if n <= n_fixed {
        return 0;
    }
    let measure = |pos: &[DVec3]| {
        els.iter()
            .map(|e| el_quality(pos, e, usize::MAX, DVec3::ZERO))
            .fold((outside_min, 0.0), |(lo, sum), q| (lo.min(q), sum + q))
    };
    let (lo0, sum0) = measure(pos);
    if lo0 >= MEAN_SKIP_ABOVE {
        // no star is below the skip level (a generated panel's grid of squares): nothing to
        // visit, so no CSR of stars either
        return 0;
    }
    let saved: Vec<(DVec2, DVec3)> = (n_fixed..n).map(|v| (uv[v], pos[v])).collect();
    let (off, star) = stars(els, n);
    let mut moves = 0;
    let mut visit: Vec<bool> = (0..n).map(|v| v >= n_fixed && active[v]).collect();
    for _ in 0..MEAN_PASSES {
        let mut next = vec![false; n];
        let before = moves;
        for v in n_fixed..n {
            if !visit[v] {
                continue;
            }
            let Some((st, q0, s0)) = poor_star(els, pos, (&off, &star), v, MEAN_SKIP_ABOVE) else {
                continue;
            };
            let len = star_side_mean(els, uv, st, v);
            let floor = q0.min(MEAN_FLOOR);
            // the gradient of the star's sum in UV by forward differences (the quality is a
            // min over corners, so piecewise smooth), then the longest step along it that is
            // taken
            let h = MEAN_GRADIENT_STEP * len;
            let sum_at = |q: DVec2| map.lift(q).map(|(x, _)| star_quality(els, pos, st, v, x).1);
            let (Some(fx), Some(fy)) = (sum_at(uv[v] + DVec2::X * h), sum_at(uv[v] + DVec2::Y * h))
            else {
                continue;
            };
            let g = DVec2::new(fx - s0, fy - s0);
            if !g.is_finite() || g.length_squared() <= 0.0 {
                continue;
            }
            let d = g.normalize();
            let step = MEAN_STEPS.iter().find_map(|&frac| {
                let cand = uv[v] + d * (frac * len);
                let x = checked_move(els, uv, pos, st, v, cand, map)?;
                let (q, sum) = star_quality(els, pos, st, v, x);
                (sum > s0 + 1e-9
                    && q >= floor - 1e-12
                    && star_upright(els, uv, pos, st, v, cand, x, map))
                .then_some((cand, x))
            });
            if let Some((cand, x)) = step {
                uv[v] = cand;
                pos[v] = x;
                moves += 1;
                for &e in st {
                    for &k in els[e as usize].nodes() {
                        next[k as usize] = k as usize >= n_fixed && active[k as usize];
                    }
                }
            }
        }
        if moves == before {
            break;
        }
        visit = next;
    }
    if moves == 0 {
        return 0;
    }
    // every move checked its whole star (valid in UV, upright on the surface), and an element
    // changes only when one of its corners moves: no element needs checking again here
    let (lo1, sum1) = measure(pos);
    if lo1 >= lo0 - 1e-12 && sum1 > sum0 {
        moves
    } else {
        for (k, &(u, x)) in saved.iter().enumerate() {
            uv[n_fixed + k] = u;
            pos[n_fixed + k] = x;
        }
        0
    }
}

/// [`raise_mean`] on a face's triangle mesh (the triangle mode's last smoothing step): the
/// points `>= n_fixed` set in `active` move; `outside_min` is the worst triangle of the face
/// that is not in `tris` (`f64::INFINITY` when `tris` is the whole face). Returns the moves
/// kept.
pub(crate) fn raise_mean_tris(
    tris: &[[u32; 3]],
    uv: &mut [DVec2],
    pos: &mut [DVec3],
    n_fixed: usize,
    active: &[bool],
    map: &FaceMap,
    outside_min: f64,
) -> usize {
    let els: Vec<El> = tris.iter().map(|&t| El::T(t)).collect();
    raise_mean(&els, uv, pos, n_fixed, active, map, outside_min)
}

/// A loop point whose interior angle (in UV) is below this, in degrees, is a corner of the
/// mapped mesh ([`mapped`]); every other point of the loop must be above it.
pub const MAPPED_CORNER_DEG: f64 = 150.0;

/// Fewest segments on each side of a face for the mapped mesh ([`mapped`]): with one, the grid's
/// rungs would join two boundary points, an edge another face could also have. (A strip one
/// element wide needs no grid: once its resampled side takes the frozen side's spacing, its
/// recombination is the same row of quads. Measured with 1 here: every sweep row the same.)
pub const MAPPED_MIN_SEGMENTS: usize = 2;

/// A face's mapped (structured) quad mesh ([`mapped`]).
#[derive(Clone, Debug, Default)]
pub struct Mapped {
    /// UV of every point: the face's fixed points first, as given, then the grid's.
    pub uv: Vec<DVec2>,
    /// 3D position of every point, in the same order.
    pub pos: Vec<DVec3>,
    /// The quads, counter-clockwise in UV.
    pub quads: Vec<[u32; 4]>,
    /// Grid size: segments along the first side and along the second.
    pub grid: (usize, usize),
    /// Smallest and mean 3D scaled Jacobian of the quads.
    pub quality: (f64, f64),
}

/// The **mapped mesh** of a four-sided face (paper §7's structured core, here the whole face):
/// when the face's single loop `lp` (counter-clockwise in UV, indices into `uv` / `pos`, all
/// below `n_fixed`) has exactly four corners ([`MAPPED_CORNER_DEG`]) and its opposite sides
/// have the same number of segments (at least [`MAPPED_MIN_SEGMENTS`]), the grid of the
/// transfinite (Coons) interpolation of its four sides in UV, with each side's arc-length
/// spacing blended across the face (the grid lines run from a boundary point to the one
/// opposite), lifted onto the face, then smoothed as the recombination smooths
/// ([`QuadOptions::smoothing_passes`] passes, then the worst-first moves). `None` when the face
/// is not such a face, an element is not valid (convex in UV, exact, and upright on the surface)
/// or a grid point does not lift without clamping. Rows of the grid follow every side, as an
/// analyst meshes a flange or a strip between stiffeners; the recombination of a frontal mesh
/// leaves a jumble there where the fronts of the two long sides meet.
pub fn mapped(
    lp: &[u32],
    uv: &[DVec2],
    pos: &[DVec3],
    n_fixed: usize,
    map: &FaceMap,
    o: &QuadOptions,
) -> Option<Mapped> {
    let len = lp.len();
    if len < 4 || lp.iter().any(|&k| k as usize >= n_fixed) {
        return None;
    }
    let p = |k: usize| uv[lp[k % len] as usize];
    // corners: interior angle below the limit (the face is on the left of the loop)
    let limit = MAPPED_CORNER_DEG.to_radians();
    let corners: SmallVec<[usize; 4]> = (0..len)
        .filter(|&k| {
            let o = p(k);
            let (a, b) = (p(k + 1) - o, p(k + len - 1) - o);
            let ang = a.perp_dot(b).atan2(a.dot(b));
            let ang = if ang < 0.0 {
                ang + std::f64::consts::TAU
            } else {
                ang
            };
            ang < limit
        })
        .take(5)
        .collect();
    if corners.len() != 4 {
        return None;
    }
    let seg = |a: usize, b: usize| (b + len - a) % len;
    let (n, m) = (seg(corners[0], corners[1]), seg(corners[1], corners[2]));
    if n != seg(corners[2], corners[3])
        || m != seg(corners[3], corners[0])
        || n < MAPPED_MIN_SEGMENTS
        || m < MAPPED_MIN_SEGMENTS
    {
        return None;
    }
    let c0 = corners[0];
    // boundary of the grid (i along the first side, j along the second)
    let bottom = |i: usize| lp[(c0 + i) % len];
    let right = |j: usize| lp[(c0 + n + j) % len];
    let top = |i: usize| lp[(c0 + 2 * n + m - i) % len];
    let left = |j: usize| lp[(c0 + len - j) % len];
    // arc-length parameters of each side
    let arc = |cnt: usize, at: &dyn Fn(usize) -> u32| -> Vec<f64> {
        let mut t = vec![0.0; cnt + 1];
        for k in 1..=cnt {
            t[k] = t[k - 1] + uv[at(k) as usize].distance(uv[at(k - 1) as usize]);
        }
        let total = t[cnt];
        if total.is_finite() && total > 0.0 {
            t.iter_mut().for_each(|x| *x /= total);
        }
        t
    };
    let (ub, ut) = (arc(n, &bottom), arc(n, &top));
    let (vl, vr) = (arc(m, &left), arc(m, &right));
    let q = |k: u32| uv[k as usize];
    let (p00, p10, p11, p01) = (q(bottom(0)), q(bottom(n)), q(top(n)), q(top(0)));
    let mut out = Mapped {
        uv: uv[..n_fixed].to_vec(),
        pos: pos[..n_fixed].to_vec(),
        grid: (n, m),
        ..Default::default()
    };
    // grid point (i, j) → point index
    let mut id = vec![u32::MAX; (n + 1) * (m + 1)];
    let at = |i: usize, j: usize| i * (m + 1) + j;
    for i in 0..=n {
        id[at(i, 0)] = bottom(i);
        id[at(i, m)] = top(i);
    }
    for j in 0..=m {
        id[at(0, j)] = left(j);
        id[at(n, j)] = right(j);
    }
    for i in 1..n {
        for j in 1..m {
            // the grid lines' crossing: u on the line from bottom(i) to top(i), v on the one
            // from left(j) to right(j)
            let (du, dv) = (ut[i] - ub[i], vr[j] - vl[j]);
            let u = (ub[i] + vl[j] * du) / (1.0 - du * dv);
            let v = vl[j] + u * dv;
            let x =
                q(bottom(i)) * (1.0 - v) + q(top(i)) * v + q(left(j)) * (1.0 - u) + q(right(j)) * u
                    - (p00 * ((1.0 - u) * (1.0 - v))
                        + p10 * (u * (1.0 - v))
                        + p11 * (u * v)
                        + p01 * ((1.0 - u) * v));
            if !x.is_finite() {
                return None;
            }
            let (x3, h) = map.lift(x)?;
            if h.clamped {
                return None;
            }
            id[at(i, j)] = out.uv.len() as u32;
            out.uv.push(x);
            out.pos.push(x3);
        }
    }
    let mut els: Vec<El> = Vec::with_capacity(n * m);
    for i in 0..n {
        for j in 0..m {
            els.push(El::Q([
                id[at(i, j)],
                id[at(i + 1, j)],
                id[at(i + 1, j + 1)],
                id[at(i, j + 1)],
            ]));
        }
    }
    if !all_valid(&els, &out.uv, &out.pos, map) {
        return None;
    }
    let keep = vec![true; out.uv.len()];
    repeat(o.smoothing_passes, || {
        smooth(&els, &mut out.uv, &mut out.pos, n_fixed, &keep, map)
    });
    optimise_worst(
        &els,
        &mut out.uv,
        &mut out.pos,
        n_fixed,
        &keep,
        map,
        o.optimise(),
    );
    if !all_valid(&els, &out.uv, &out.pos, map) {
        return None;
    }
    out.quads = els
        .iter()
        .filter_map(|e| match e {
            El::Q(q) => Some(*q),
            El::T(_) => None,
        })
        .collect();
    out.quality = quad_min_mean(&out.quads, &out.pos);
    Some(out)
}

/// The smallest and the mean 3D scaled Jacobian of `quads` (∞ and 0 for none).
pub fn quad_min_mean(quads: &[[u32; 4]], pos: &[DVec3]) -> (f64, f64) {
    let (mut lo, mut sum) = (f64::INFINITY, 0.0);
    for q in quads {
        let s = quad_scaled_jacobian(q.map(|k| pos[k as usize]));
        lo = lo.min(s);
        sum += s;
    }
    (lo, sum / quads.len().max(1) as f64)
}

/// The acute corners ([`ACUTE_CORNER_DEG`]) among the kept points `..n_fixed` of triangles
/// `tris` over `n` points; none in all-quad mode, where every element must be a quad.
fn acute_corners(
    tris: &[[u32; 3]],
    pos: &[DVec3],
    n_fixed: usize,
    n: usize,
    o: &QuadOptions,
) -> Vec<bool> {
    let mut acute = vec![false; n];
    if o.all_quad {
        return acute;
    }
    let mut angle = vec![0.0f64; n_fixed];
    let mut seen = vec![false; n_fixed];
    for t in tris {
        for k in 0..3 {
            let v = t[k] as usize;
            if v >= n_fixed {
                continue;
            }
            let p = pos[v];
            let a = pos[t[(k + 1) % 3] as usize] - p;
            let b = pos[t[(k + 2) % 3] as usize] - p;
            angle[v] += a.angle_between(b);
            seen[v] = true;
        }
    }
    let limit = ACUTE_CORNER_DEG.to_radians();
    for v in 0..n_fixed {
        acute[v] = seen[v] && angle[v] < limit;
    }
    acute
}

/// Whether element `e` has an acute corner ([`acute_corners`]) among its nodes.
fn at_acute(e: &El, acute: &[bool]) -> bool {
    e.nodes()
        .iter()
        .any(|&v| acute.get(v as usize).copied().unwrap_or(false))
}

/// The two triangles of quad `q` on its better diagonal, when `q` is below [`SPLIT_BELOW`] and
/// both are counter-clockwise in UV with a worse 3D scaled Jacobian above the quad's.
fn split_poor_quad(q: [u32; 4], uv: &[DVec2], pos: &[DVec3]) -> Option<[[u32; 3]; 2]> {
    let sq = quad_scaled_jacobian(q.map(|k| pos[k as usize]));
    if sq >= SPLIT_BELOW {
        return None;
    }
    let mut best: Option<(f64, [[u32; 3]; 2])> = None;
    for d in 0..2 {
        let ts = [
            [q[d], q[d + 1], q[(d + 2) % 4]],
            [q[d], q[(d + 2) % 4], q[(d + 3) % 4]],
        ];
        if !ts
            .iter()
            .all(|t| orient(uv[t[0] as usize], uv[t[1] as usize], uv[t[2] as usize]) > 0.0)
        {
            continue;
        }
        let w = ts
            .iter()
            .map(|t| tri_scaled_jacobian(t.map(|k| pos[k as usize])))
            .fold(f64::INFINITY, f64::min);
        if w > sq && best.is_none_or(|b| w > b.0) {
            best = Some((w, ts));
        }
    }
    best.map(|b| b.1)
}

/// Split every quad folded in 3D (scaled Jacobian at most 0) into its two better triangles
/// ([`split_poor_quad`]), in place. Returns the quads split.
fn split_folded_quads(els: &mut Vec<El>, uv: &[DVec2], pos: &[DVec3]) -> usize {
    split_quads(els, uv, pos, |q| {
        quad_scaled_jacobian(q.map(|k| pos[k as usize])) <= 0.0
    })
}

/// Result of [`chord_split`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct Chords {
    /// Triangle pairs joined by a chord.
    paths: usize,
    /// Points added (side midpoints and element centres).
    points: usize,
    /// Triangles that found no partner within the search's visits, or whose chord was
    /// dropped because it made an invalid element.
    unpaired: usize,
}

/// In the smoothing's measure of a quad, a side shorter than this part of the longest caps the
/// quad's quality at the ratio over this (the scaled Jacobian alone lets a side shrink to
/// nothing with square corners).
pub const SHORT_SIDE: f64 = 0.25;

/// Rounds of one chord split in which the pushes next to an invalid element are eased (or its
/// chords dropped when they cannot be); after them, each round drops the chords of the invalid
/// elements, until the rest split validly.
pub const CHORD_ROUNDS: usize = 8;

/// Passes of chords and smoothing (both quad modes).
pub const CHORD_PASSES: usize = 2;

/// Run `step` up to `passes` times, until it changes nothing; the changes it made in all.
fn repeat(passes: usize, mut step: impl FnMut() -> usize) -> usize {
    let mut all = 0;
    for _ in 0..passes {
        let m = step();
        all += m;
        if m == 0 {
            break;
        }
    }
    all
}

/// Split every quad of `els` that [`split_poor_quad`] would, in place. Returns the quads split.
fn split_poor_quads(els: &mut Vec<El>, uv: &[DVec2], pos: &[DVec3]) -> usize {
    split_quads(els, uv, pos, |_| true)
}

/// Split the quads of `els` that `pick` takes and [`split_poor_quad`] splits, in place (the two
/// triangles take the quad's place in the order). Returns the quads split.
fn split_quads(
    els: &mut Vec<El>,
    uv: &[DVec2],
    pos: &[DVec3],
    pick: impl Fn([u32; 4]) -> bool,
) -> usize {
    let mut split = 0;
    let mut out = Vec::with_capacity(els.len());
    for e in els.iter() {
        let two = match e {
            El::Q(q) if pick(*q) => split_poor_quad(*q, uv, pos),
            _ => None,
        };
        match two {
            Some([a, b]) => {
                out.push(El::T(a));
                out.push(El::T(b));
                split += 1;
            }
            None => out.push(*e),
        }
    }
    *els = out;
    split
}

/// Side (as `(min, max)`) → the elements that have it.
fn side_map(els: &[El]) -> FxHashMap<(u32, u32), SmallVec<[u32; 2]>> {
    let mut side: FxHashMap<(u32, u32), SmallVec<[u32; 2]>> = FxHashMap::default();
    for (i, e) in els.iter().enumerate() {
        let n = e.nodes();
        for k in 0..n.len() {
            let (a, b) = (n[k], n[(k + 1) % n.len()]);
            side.entry((a.min(b), a.max(b))).or_default().push(i as u32);
        }
    }
    side
}

/// Whether the element with corners `n` is valid: counter-clockwise (triangle) or strictly
/// convex (quad) in UV, exact, and upright on the surface.
fn el_ok(n: &[u32], p2: impl Fn(u32) -> DVec2, p3: impl Fn(u32) -> DVec3, map: &FaceMap) -> bool {
    let m = n.len();
    (0..m).all(|k| orient(p2(n[(k + m - 1) % m]), p2(n[k]), p2(n[(k + 1) % m])) > 0.0) && {
        let x: SmallVec<[DVec3; 4]> = n.iter().map(|&k| p3(k)).collect();
        let c = n.iter().map(|&k| p2(k)).sum::<DVec2>() / m as f64;
        map.upright(&x, c)
    }
}

/// Chords (module docs, step 8): every triangle is paired with the nearest other triangle
/// through the quads between them (breadth-first over interior, unlocked sides, the straight way
/// first; a second search for the triangles still alone may also cross triangles already
/// paired), and the sides the path crosses get a new midpoint. The crossed sides of all paths
/// are summed modulo 2, so each triangle ends with one or three split sides and each quad with
/// 0, 2 or 4, and every element has a quad template:
///
/// * a triangle `[a, b, c]` split on `a → b` at `m` becomes the quad `[a, m, b, c]`, its
///   midpoint pushed away from `c`, square to the side, by [`CHORD_PUSH`] of the triangle's
///   height (so the quad is convex and the half quads beyond it are not flat);
/// * a triangle split on all three sides becomes three quads round its centroid;
/// * a quad split on two opposite sides becomes two quads (no new centre);
/// * a quad split on two adjacent sides becomes three quads round a new centre;
/// * a quad split on all four sides becomes four quads round a new centre.
///
/// New points are appended to `uv` / `pos` / `keep` (UV midpoints and centres, lifted onto the
/// face). An element whose templates are not all valid ([`el_ok`]) or, with `floor`, has a new
/// quad below it first halves the push of its triangles' midpoints; otherwise its chords are
/// dropped and the rest split again ([`CHORD_ROUNDS`]), until no element is invalid; their
/// triangles stay. Returns `None`, with nothing changed, when a new point does not lift onto
/// the face.
#[allow(clippy::too_many_arguments)]
fn chord_split(
    els: &mut Vec<El>,
    uv: &mut Vec<DVec2>,
    pos: &mut Vec<DVec3>,
    keep: &mut Vec<bool>,
    locked: &FxHashSet<(u32, u32)>,
    acute: &[bool],
    floor: f64,
    max_visits: usize,
    map: &FaceMap,
) -> Option<Chords> {
    let key = |a: u32, b: u32| (a.min(b), a.max(b));
    let side = side_map(els);
    // neighbour of element i across its side k (u32::MAX on a loop side, constraint or seam)
    let nbr: Vec<[u32; 4]> = els
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let n = e.nodes();
            let mut r = [u32::MAX; 4];
            for k in 0..n.len() {
                let s = key(n[k], n[(k + 1) % n.len()]);
                if locked.contains(&s) {
                    continue;
                }
                if let Some(l) = side.get(&s).filter(|l| l.len() == 2) {
                    let j = if l[0] == i as u32 { l[1] } else { l[0] };
                    // an element at an acute corner is never crossed nor split
                    if !at_acute(&els[j as usize], acute) {
                        r[k] = j;
                    }
                }
            }
            r
        })
        .collect();
    let ne = els.len();
    let is_tri = |i: u32| matches!(els[i as usize], El::T(_));
    let mut out = Chords::default();
    // a triangle at an acute corner is never a chord's end
    let mut paired: Vec<bool> = els.iter().map(|e| at_acute(e, acute)).collect();
    // each chord: the sides it crosses
    let mut chords: Vec<SmallVec<[(u32, u32); 8]>> = Vec::new();
    let mut seen = vec![u32::MAX; ne];
    // (element, side of it the search came in by) per visited element
    let mut from = vec![(u32::MAX, 0u8); ne];
    let mut queue = std::collections::VecDeque::new();
    // first through quads only; then the triangles still alone may cross triangles already
    // paired (whose sides then sum to one or three splits)
    for cross in [false, true] {
        for t in 0..ne as u32 {
            if !is_tri(t) || paired[t as usize] {
                continue;
            }
            queue.clear();
            let stamp = 2 * t + cross as u32;
            seen[t as usize] = stamp;
            // quads (and triangles already paired) next to t
            for (k, &u) in nbr[t as usize].iter().take(3).enumerate() {
                if u != u32::MAX
                    && (!is_tri(u) || (cross && paired[u as usize]))
                    && seen[u as usize] != stamp
                {
                    seen[u as usize] = stamp;
                    from[u as usize] = (t, k as u8);
                    queue.push_back(u);
                }
            }
            let mut found = None;
            let mut visits = 0;
            'search: while let Some(q) = queue.pop_front() {
                visits += 1;
                if visits > max_visits {
                    break;
                }
                // the side it came in by, then (in a quad) the opposite one first; a triangle
                // already paired is crossed too (its sides then sum to one or three splits)
                let (p, pk) = from[q as usize];
                let m = if is_tri(q) { 3 } else { 4 };
                let back = (0..m)
                    .find(|&k| nbr[q as usize][k] == p)
                    .unwrap_or(pk as usize);
                let order: &[usize] = if m == 4 { &[2, 1, 3] } else { &[1, 2] };
                for &d in order {
                    let k = (back + d) % m;
                    let u = nbr[q as usize][k];
                    if u == u32::MAX || seen[u as usize] == stamp {
                        continue;
                    }
                    seen[u as usize] = stamp;
                    from[u as usize] = (q, k as u8);
                    if is_tri(u) && !paired[u as usize] {
                        found = Some(u);
                        break 'search;
                    }
                    if !is_tri(u) || cross {
                        queue.push_back(u);
                    }
                }
            }
            let Some(u) = found else {
                if cross {
                    out.unpaired += 1;
                }
                continue;
            };
            paired[t as usize] = true;
            paired[u as usize] = true;
            let mut sides = SmallVec::new();
            let mut c = u;
            while c != t {
                let (p, k) = from[c as usize];
                let n = els[p as usize].nodes();
                sides.push(key(n[k as usize], n[(k as usize + 1) % n.len()]));
                c = p;
            }
            chords.push(sides);
        }
    }
    let mut active = vec![true; chords.len()];
    // the sides of triangles (their midpoints are pushed) and the push of each eased one
    let tri_side: FxHashSet<(u32, u32)> = els
        .iter()
        .filter_map(|e| match e {
            El::T(t) => Some(t),
            El::Q(_) => None,
        })
        .flat_map(|t| (0..3).map(move |k| key(t[k], t[(k + 1) % 3])))
        .collect();
    let mut push: FxHashMap<(u32, u32), f64> = FxHashMap::default();
    // each round after the first CHORD_ROUNDS drops at least one chord
    for round in 0..CHORD_ROUNDS + chords.len() + 1 {
        let live = active.iter().filter(|&&a| a).count();
        if live == 0 {
            out.unpaired += 2 * chords.len();
            return Some(out);
        }
        // the sides crossed an odd number of times, and which chords cross each
        let mut split: FxHashMap<(u32, u32), SmallVec<[u32; 2]>> = FxHashMap::default();
        for (c, sides) in chords.iter().enumerate().filter(|(c, _)| active[*c]) {
            for s in sides {
                split.entry(*s).or_default().push(c as u32);
            }
        }
        split.retain(|_, cs| cs.len() % 2 == 1);
        let t = template(els, uv, pos, &split, &push, floor, map)?;
        // an invalid element next to a triangle's pushed midpoint first tries a smaller push;
        // otherwise its chords are dropped
        let mut bad: FxHashSet<u32> = FxHashSet::default();
        for &e in &t.bad {
            let n = els[e as usize].nodes();
            let mut eased = false;
            for k in 0..n.len() {
                let s = key(n[k], n[(k + 1) % n.len()]);
                if !split.contains_key(&s) || !tri_side.contains(&s) {
                    continue;
                }
                let p = push.entry(s).or_insert(CHORD_PUSH);
                if round < CHORD_ROUNDS && *p > CHORD_PUSH / 8.0 {
                    *p *= 0.5;
                    eased = true;
                }
            }
            if !eased {
                for k in 0..n.len() {
                    if let Some(cs) = split.get(&key(n[k], n[(k + 1) % n.len()])) {
                        bad.extend(cs.iter().copied());
                    }
                }
            }
        }
        if t.bad.is_empty() {
            out.paths = live;
            out.unpaired += 2 * (chords.len() - live);
            out.points = t.uv.len();
            uv.extend(t.uv);
            pos.extend(t.pos);
            keep.resize(uv.len(), true);
            *els = t.els;
            return Some(out);
        }
        if bad.is_empty() && round >= CHORD_ROUNDS {
            break;
        }
        for c in bad {
            active[c as usize] = false;
        }
    }
    None
}

/// The elements of [`chord_split`] for the split sides `split`: the new elements, the new
/// points (UV, 3D; numbered after `uv`'s), and the old elements whose split is not valid.
struct Templated {
    els: Vec<El>,
    uv: Vec<DVec2>,
    pos: Vec<DVec3>,
    bad: Vec<u32>,
}

fn template<V>(
    els: &[El],
    uv: &[DVec2],
    pos: &[DVec3],
    split: &FxHashMap<(u32, u32), V>,
    push: &FxHashMap<(u32, u32), f64>,
    floor: f64,
    map: &FaceMap,
) -> Option<Templated> {
    let key = |a: u32, b: u32| (a.min(b), a.max(b));
    let n0 = uv.len();
    let mut t = Templated {
        els: Vec::with_capacity(els.len() + split.len() * 2),
        uv: Vec::new(),
        pos: Vec::new(),
        bad: Vec::new(),
    };
    let add = |q: DVec2, t: &mut Templated| {
        let (x, _) = map.lift(q)?;
        t.uv.push(q);
        t.pos.push(x);
        Some((n0 + t.uv.len() - 1) as u32)
    };
    // midpoints, triangles' first (those are pushed), in element and side order
    let mut mid: FxHashMap<(u32, u32), u32> = FxHashMap::default();
    let tris_first = els
        .iter()
        .filter(|e| matches!(e, El::T(_)))
        .chain(els.iter().filter(|e| matches!(e, El::Q(_))));
    for e in tris_first {
        let n = e.nodes();
        let m = n.len();
        for k in 0..m {
            let s = key(n[k], n[(k + 1) % m]);
            if !split.contains_key(&s) || mid.contains_key(&s) {
                continue;
            }
            let (a, b) = (uv[n[k] as usize], uv[n[(k + 1) % m] as usize]);
            let mut q = (a + b) * 0.5;
            if m == 3 {
                // away from the opposite corner, square to the side, by a part of the height
                let d = b - a;
                let out = DVec2::new(d.y, -d.x) / d.length_squared().max(f64::MIN_POSITIVE);
                let h = (uv[n[(k + 2) % 3] as usize] - a).perp_dot(d).abs();
                q += out * (h * push.get(&s).copied().unwrap_or(CHORD_PUSH));
            }
            mid.insert(s, add(q, &mut t)?);
        }
    }
    for (i, e) in els.iter().enumerate() {
        let n = e.nodes();
        let m = n.len();
        let ms: SmallVec<[Option<u32>; 4]> = (0..m)
            .map(|k| mid.get(&key(n[k], n[(k + 1) % m])).copied())
            .collect();
        let cnt = ms.iter().filter(|x| x.is_some()).count();
        if cnt == 0 {
            t.els.push(*e);
            continue;
        }
        let from = t.els.len();
        let centroid = n.iter().map(|&k| uv[k as usize]).sum::<DVec2>() / m as f64;
        match (m, cnt) {
            (3, 1) => {
                let k = (0..3).find(|&k| ms[k].is_some())?;
                let (a, b, c) = (n[k], n[(k + 1) % 3], n[(k + 2) % 3]);
                t.els.push(El::Q([a, ms[k]?, b, c]));
            }
            (4, 2) if ms[0].is_some() == ms[2].is_some() => {
                let k = if ms[0].is_some() { 0 } else { 1 };
                let v = |j: usize| n[(k + j) % 4];
                let (m0, m2) = (ms[k]?, ms[(k + 2) % 4]?);
                t.els.push(El::Q([v(0), m0, m2, v(3)]));
                t.els.push(El::Q([m0, v(1), v(2), m2]));
            }
            (4, 2) => {
                // sides k and k + 1 split
                let k = (0..4).find(|&k| ms[k].is_some() && ms[(k + 1) % 4].is_some())?;
                let v = |j: usize| n[(k + j) % 4];
                let (m0, m1) = (ms[k]?, ms[(k + 1) % 4]?);
                // the centre: the first of a few places that makes the three quads convex
                let p = |j: u32| {
                    if (j as usize) < n0 {
                        uv[j as usize]
                    } else {
                        t.uv[j as usize - n0]
                    }
                };
                let (pm0, pm1, p1, p3) = (p(m0), p(m1), p(v(1)), p(v(3)));
                let cands = [
                    centroid,
                    pm0 + pm1 - p1,
                    (pm0 + pm1 + p3) / 3.0,
                    (pm0 + pm1) * 0.25 + p3 * 0.5,
                ];
                let convex_at = |o: DVec2| {
                    [
                        [pm0, p1, pm1, o],
                        [o, pm1, p(v(2)), p3],
                        [p(v(0)), pm0, o, p3],
                    ]
                    .iter()
                    .all(|q| (0..4).all(|j| orient(q[(j + 3) % 4], q[j], q[(j + 1) % 4]) > 0.0))
                };
                let c = cands
                    .iter()
                    .copied()
                    .find(|&o| convex_at(o))
                    .unwrap_or(centroid);
                let o = add(c, &mut t)?;
                t.els.push(El::Q([m0, v(1), m1, o]));
                t.els.push(El::Q([o, m1, v(2), v(3)]));
                t.els.push(El::Q([v(0), m0, o, v(3)]));
            }
            (3, 3) => {
                let o = add(centroid, &mut t)?;
                for k in 0..3 {
                    t.els.push(El::Q([n[k], ms[k]?, o, ms[(k + 2) % 3]?]));
                }
            }
            (4, 4) => {
                let o = add(centroid, &mut t)?;
                for k in 0..4 {
                    t.els.push(El::Q([n[k], ms[k]?, o, ms[(k + 3) % 4]?]));
                }
            }
            _ => {
                t.bad.push(i as u32);
                continue;
            }
        }
        let p2 = |k: u32| {
            if (k as usize) < n0 {
                uv[k as usize]
            } else {
                t.uv[k as usize - n0]
            }
        };
        let p3 = |k: u32| {
            if (k as usize) < n0 {
                pos[k as usize]
            } else {
                t.pos[k as usize - n0]
            }
        };
        if !t.els[from..].iter().all(|x| {
            el_ok(x.nodes(), p2, p3, map)
                && match x {
                    El::Q(q) => quad_scaled_jacobian(q.map(p3)) >= floor,
                    El::T(_) => true,
                }
        }) {
            t.bad.push(i as u32);
        }
    }
    Some(t)
}

/// Two triangles side by side whose union is no valid quad, or one below [`SEPARATE_FLOOR`] (in
/// a strip face without inner points: a fan of two onto a side split at its midpoint), cannot
/// be joined by a chord, whose only way between them would be their own common side; `pair_any`
/// would make the poor quad or none. One of them is moved a step away: the pentagon of it and a
/// quad next to it is split anew into a triangle and a quad ([`split_pentagon`]), so a chord
/// through the new quad joins the two. Returns the moves made.
fn separate_pairs(
    els: &mut [El],
    uv: &[DVec2],
    pos: &[DVec3],
    locked: &FxHashSet<(u32, u32)>,
    acute: &[bool],
    map: &FaceMap,
) -> usize {
    let key = |a: u32, b: u32| (a.min(b), a.max(b));
    let ok = |n: &[u32]| el_ok(n, |v| uv[v as usize], |v| pos[v as usize], map);
    let mut moves = 0;
    // each move changes two elements' sides: the map is built again after it (rare: a few per
    // face at most), capped at one move per triangle (a move leaves its pair apart)
    let tris = els.iter().filter(|e| matches!(e, El::T(_))).count();
    'again: for _ in 0..tris {
        let side = side_map(els);
        let across = |i: usize, a: u32, b: u32| -> Option<usize> {
            let s = key(a, b);
            if locked.contains(&s) {
                return None;
            }
            let l = side.get(&s).filter(|l| l.len() == 2)?;
            Some(if l[0] as usize == i { l[1] } else { l[0] } as usize)
        };
        for i in 0..els.len() {
            let El::T(ti) = els[i] else { continue };
            for k in 0..3 {
                let Some(j) = across(i, ti[k], ti[(k + 1) % 3]) else {
                    continue;
                };
                let El::T(tj) = els[j] else { continue };
                if j < i
                    || at_acute(&els[i], acute)
                    || at_acute(&els[j], acute)
                    || pair_quad(ti, k, tj).is_some_and(|q| {
                        ok(&q) && quad_scaled_jacobian(q.map(|v| pos[v as usize])) >= SEPARATE_FLOOR
                    })
                {
                    continue;
                }
                let shared = key(ti[k], ti[(k + 1) % 3]);
                // (triangle moved, quad it moves into, their new split)
                let mut best: Option<(usize, usize, Split)> = None;
                for (z, t) in [(j, tj), (i, ti)] {
                    for kk in 0..3 {
                        let (a, b, c) = (t[kk], t[(kk + 1) % 3], t[(kk + 2) % 3]);
                        let Some(w) = across(z, a, b).filter(|_| key(a, b) != shared) else {
                            continue;
                        };
                        let El::Q(q) = els[w] else { continue };
                        // the quad runs b → a → d → e: the pentagon is a, d, e, b, c
                        let Some(r) = (0..4).find(|&r| q[r] == b && q[(r + 1) % 4] == a) else {
                            continue;
                        };
                        if at_acute(&els[w], acute) {
                            continue;
                        }
                        let (d, e) = (q[(r + 2) % 4], q[(r + 3) % 4]);
                        let ring = [a, d, e, b, c];
                        if let Some(x) = split_pentagon(ring, shared, &side, locked, &ok, pos) {
                            if best.as_ref().is_none_or(|b| x.0 > b.2 .0) {
                                best = Some((z, w, x));
                            }
                        }
                    }
                }
                if let Some((z, w, (_, nt, nq))) = best {
                    els[z] = El::T(nt);
                    els[w] = El::Q(nq);
                    moves += 1;
                    continue 'again;
                }
            }
        }
        break;
    }
    moves
}

/// A split of [`split_pentagon`]: the worst 3D scaled Jacobian of the two, the triangle and the
/// quad.
type Split = (f64, [u32; 3], [u32; 4]);

/// The best new split of the pentagon `ring` (counter-clockwise) into a triangle (an ear) and a
/// quad: both valid (`ok`), the diagonal no edge yet (in `side`) nor locked, the triangle off the
/// side `shared` (which the old triangle has, so the old split is never given back); best worst
/// 3D scaled Jacobian of the two.
fn split_pentagon(
    ring: [u32; 5],
    shared: (u32, u32),
    side: &FxHashMap<(u32, u32), SmallVec<[u32; 2]>>,
    locked: &FxHashSet<(u32, u32)>,
    ok: &dyn Fn(&[u32]) -> bool,
    pos: &[DVec3],
) -> Option<Split> {
    let key = |a: u32, b: u32| (a.min(b), a.max(b));
    let mut best: Option<Split> = None;
    for s0 in 0..5 {
        let p = |m: usize| ring[(s0 + m) % 5];
        let nt = [p(0), p(1), p(2)];
        let nq = [p(2), p(3), p(4), p(0)];
        let diag = key(p(0), p(2));
        if side.contains_key(&diag)
            || locked.contains(&diag)
            || (0..3).any(|m| key(nt[m], nt[(m + 1) % 3]) == shared)
            || !ok(&nt)
            || !ok(&nq)
        {
            continue;
        }
        let qual = tri_scaled_jacobian(nt.map(|v| pos[v as usize]))
            .min(quad_scaled_jacobian(nq.map(|v| pos[v as usize])));
        if best.as_ref().is_none_or(|x| qual > x.0) {
            best = Some((qual, nt, nq));
        }
    }
    best
}

/// Pair neighbouring triangles into quads below [`QuadOptions::min_quality`] when the quad is
/// valid (convex in UV, exact, and upright), no worse than the worse of the two triangles and
/// at least [`LAST_PAIR_FLOOR`], best first. Returns the quads made.
fn pair_any(
    els: &mut Vec<El>,
    uv: &[DVec2],
    pos: &[DVec3],
    locked: &FxHashSet<(u32, u32)>,
    map: &FaceMap,
) -> usize {
    let key = |a: u32, b: u32| (a.min(b), a.max(b));
    // a side of two triangles (a quad on the other side fails the match below)
    let side = side_map(els);
    let mut cands: Vec<(f64, u32, u32, [u32; 4])> = Vec::new();
    for (i, e) in els.iter().enumerate() {
        let El::T(t) = e else { continue };
        for k in 0..3 {
            let s = key(t[k], t[(k + 1) % 3]);
            if locked.contains(&s) {
                continue;
            }
            let Some(l) = side.get(&s).filter(|l| l.len() == 2) else {
                continue;
            };
            let j = if l[0] == i as u32 { l[1] } else { l[0] };
            if (j as usize) < i {
                continue;
            }
            let El::T(u) = els[j as usize] else { continue };
            let Some(q) = pair_quad(*t, k, u) else {
                continue;
            };
            let sj = quad_scaled_jacobian(q.map(|k| pos[k as usize]));
            let worst = tri_scaled_jacobian(t.map(|k| pos[k as usize]))
                .min(tri_scaled_jacobian(u.map(|k| pos[k as usize])));
            if sj >= worst.max(LAST_PAIR_FLOOR)
                && el_ok(&q, |k| uv[k as usize], |k| pos[k as usize], map)
            {
                cands.push((sj, i as u32, j, q));
            }
        }
    }
    cands.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut used = vec![false; els.len()];
    let mut made = 0;
    for (_, i, j, q) in cands {
        if used[i as usize] || used[j as usize] {
            continue;
        }
        used[i as usize] = true;
        used[j as usize] = true;
        els[i as usize] = El::Q(q);
        made += 1;
    }
    if made > 0 {
        let mut k = 0;
        els.retain(|e| {
            k += 1;
            !(used[k - 1] && matches!(e, El::T(_)))
        });
    }
    made
}

/// The worst and the mean 3D scaled Jacobian of the quads of `els` (1, 1 without quads).
fn quad_min_mean_els(els: &[El], pos: &[DVec3]) -> (f64, f64) {
    let (mut lo, mut sum, mut n) = (1.0f64, 0.0, 0usize);
    for e in els {
        if let El::Q(q) = e {
            let s = quad_scaled_jacobian(q.map(|k| pos[k as usize]));
            lo = lo.min(s);
            sum += s;
            n += 1;
        }
    }
    (lo, if n == 0 { 1.0 } else { sum / n as f64 })
}

/// Whether every element is valid as [`el_ok`] judges it and no quad is folded in 3D (its scaled
/// Jacobian at most 0: a quad convex in UV whose corner turns against the quad's normal where
/// the face bends under it). The guard of the steps that may be undone (a chord pass, the
/// valence cleaning, the mapped grid); the moves and templates within a step only keep
/// [`el_ok`], so that smoothing can still lift a quad that starts folded (wheel at 1x: a
/// chord's corner quad on three boundary points, left at -0.22 by a pass that this refuses).
fn all_valid(els: &[El], uv: &[DVec2], pos: &[DVec3], map: &FaceMap) -> bool {
    els.iter().all(|e| {
        el_ok(e.nodes(), |k| uv[k as usize], |k| pos[k as usize], map)
            && match e {
                El::Q(q) => quad_scaled_jacobian(q.map(|k| pos[k as usize])) > 0.0,
                El::T(_) => true,
            }
    })
}

/// Vertex → elements (CSR over `n` points).
fn stars(els: &[El], n: usize) -> (Vec<u32>, Vec<u32>) {
    point_stars(els, n, El::nodes)
}

/// Point → items over `n` points, by a counting sort: CSR offsets and item ids, each point's
/// items ascending. `nodes` gives an item's points (a triangle's, an element's corners).
pub(crate) fn point_stars<T>(
    items: &[T],
    n: usize,
    nodes: impl Fn(&T) -> &[u32],
) -> (Vec<u32>, Vec<u32>) {
    let mut off = vec![0u32; n + 1];
    for it in items {
        for &v in nodes(it) {
            off[v as usize + 1] += 1;
        }
    }
    for i in 0..n {
        off[i + 1] += off[i];
    }
    let mut fill = off.clone();
    let mut star = vec![0u32; off[n] as usize];
    for (i, it) in items.iter().enumerate() {
        for &v in nodes(it) {
            star[fill[v as usize] as usize] = i as u32;
            fill[v as usize] += 1;
        }
    }
    (off, star)
}

fn remove_doublets(
    els: &mut Vec<El>,
    uv: &[DVec2],
    pos: &[DVec3],
    n_fixed: usize,
    keep: &mut [bool],
) -> usize {
    let n = uv.len();
    let mut removed = 0;
    let mut gone = vec![false; els.len()];
    let (off, star) = stars(els, n);
    let mut merged: Vec<El> = Vec::new();
    for v in n_fixed..n {
        let st: SmallVec<[u32; 4]> = star[off[v] as usize..off[v + 1] as usize]
            .iter()
            .copied()
            .filter(|&e| !gone[e as usize])
            .collect();
        if st.len() != 2 {
            continue;
        }
        let (El::Q(q1), El::Q(q2)) = (els[st[0] as usize], els[st[1] as usize]) else {
            continue;
        };
        // q1 = [v, a, x, b] rotated; q2 must be [v, b, y, a]
        let r1 = (0..4).find(|&k| q1[k] as usize == v).unwrap_or(0);
        let (a, x, b) = (q1[(r1 + 1) % 4], q1[(r1 + 2) % 4], q1[(r1 + 3) % 4]);
        let r2 = (0..4).find(|&k| q2[k] as usize == v).unwrap_or(0);
        if q2[(r2 + 1) % 4] != b || q2[(r2 + 3) % 4] != a {
            continue;
        }
        let y = q2[(r2 + 2) % 4];
        let q = [a, x, b, y];
        if !convex(uv, q) {
            continue;
        }
        let s = quad_scaled_jacobian(q.map(|i| pos[i as usize]));
        let before = quad_scaled_jacobian(q1.map(|i| pos[i as usize]))
            .min(quad_scaled_jacobian(q2.map(|i| pos[i as usize])));
        if s < before {
            continue;
        }
        gone[st[0] as usize] = true;
        gone[st[1] as usize] = true;
        merged.push(El::Q(q));
        keep[v] = false;
        removed += 1;
    }
    if removed > 0 {
        drop_gone(els, &gone, merged);
    }
    removed
}

/// All quads: a new point `v` (at least `n_fixed`, kept) with exactly two triangles in its
/// star, the rest quads, no locked side at `v` and at most [`STAR_POINT_ELEMENTS`] elements:
/// its star's outline is an even ring of `2k` corners (two sides of each quad, one of each
/// triangle) closed around `v`, which is filled anew with quads only, the best worst 3D scaled
/// Jacobian of: the ring split by diagonals ([`quadrangulate`], `v` removed), or `k` quads
/// round `v` (spokes to every other ring corner, either parity), `v` placed by [`fan_centre`].
/// Every quad must be convex in UV and upright ([`el_ok`]) and the worst at least
/// [`SEPARATE_FLOOR`]. Two triangles less per star; returns the stars filled anew.
///
/// The fan is what a corner needs where two triangles meet at a boundary point on a nearly
/// straight boundary: that point must keep two elements, which no quad of the ring's corners
/// alone gives it (wheel at 1x: the halves of a quad folded over such a point).
fn remove_star_points(
    els: &mut Vec<El>,
    uv: &mut [DVec2],
    pos: &mut [DVec3],
    n_fixed: usize,
    keep: &mut [bool],
    locked: &FxHashSet<(u32, u32)>,
    map: &FaceMap,
) -> usize {
    /// How a star is filled anew: the quads, and where `v` goes (`None`: removed).
    type Fill = (Quads, Option<(DVec2, DVec3)>);
    let n = uv.len();
    let (off, star) = stars(els, n);
    let mut gone = vec![false; els.len()];
    let mut add = Vec::new();
    let mut filled = 0;
    for t in 0..els.len() {
        let El::T(tri) = els[t] else { continue };
        if gone[t] {
            continue;
        }
        let mut best: Option<(f64, usize, Fill)> = None;
        for &v in &tri {
            let v = v as usize;
            if v < n_fixed || !keep[v] {
                continue;
            }
            let st = &star[off[v] as usize..off[v + 1] as usize];
            if st.len() > STAR_POINT_ELEMENTS
                || st.iter().any(|&e| gone[e as usize])
                || st
                    .iter()
                    .filter(|&&e| matches!(els[e as usize], El::T(_)))
                    .count()
                    != 2
            {
                continue;
            }
            let Some(ring) = star_ring(els, st, v, locked) else {
                continue;
            };
            let m = ring.len();
            let mut consider = |q: f64, fill: Fill| {
                if q >= SEPARATE_FLOOR && best.as_ref().is_none_or(|b| q > b.0) {
                    best = Some((q, v, fill));
                }
            };
            let mut memo: Memo = FxHashMap::default();
            if let Some((q, quads)) = quadrangulate(&ring, 0, m - 1, uv, pos, map, &mut memo) {
                consider(q, (quads, None));
            }
            for s in 0..2 {
                let quads: Quads = (0..m / 2)
                    .map(|i| {
                        let r = |j: usize| ring[(s + 2 * i + j) % m];
                        [r(0), r(1), r(2), v as u32]
                    })
                    .collect();
                if let Some((q, pv, xv)) = fan_centre(&quads, &ring, v, uv, pos, map) {
                    consider(q, (quads, Some((pv, xv))));
                }
            }
        }
        if let Some((_, v, (quads, place))) = best {
            for &e in &star[off[v] as usize..off[v + 1] as usize] {
                gone[e as usize] = true;
            }
            add.extend(quads.into_iter().map(El::Q));
            match place {
                Some((pv, xv)) => (uv[v], pos[v]) = (pv, xv),
                None => keep[v] = false,
            }
            filled += 1;
        }
    }
    if filled > 0 {
        drop_gone(els, &gone, add);
    }
    filled
}

/// Where the shared corner `v` of the fan `quads` (filling `ring`) is best, by a search over
/// the ring's UV box: a grid of [`FAN_GRID`]² points, then [`FAN_REFINE`] finer grids round
/// the best so far, each point lifted onto the face without clamping and every quad valid
/// ([`el_ok`]); `v`'s own place is a candidate too. Returns the worst 3D scaled Jacobian and
/// `v`'s UV and 3D position.
fn fan_centre(
    quads: &[[u32; 4]],
    ring: &[u32],
    v: usize,
    uv: &[DVec2],
    pos: &[DVec3],
    map: &FaceMap,
) -> Option<(f64, DVec2, DVec3)> {
    let judge = |c: DVec2, x: DVec3| {
        let p2 = |k: u32| if k as usize == v { c } else { uv[k as usize] };
        let p3 = |k: u32| if k as usize == v { x } else { pos[k as usize] };
        quads.iter().all(|q| el_ok(q, p2, p3, map)).then(|| {
            quads
                .iter()
                .map(|q| quad_scaled_jacobian(q.map(p3)))
                .fold(f64::INFINITY, f64::min)
        })
    };
    let mut best = judge(uv[v], pos[v]).map(|q| (q, uv[v], pos[v]));
    let (mut lo, mut hi) = ring.iter().fold(
        (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY)),
        |(l, h), &k| (l.min(uv[k as usize]), h.max(uv[k as usize])),
    );
    for _ in 0..=FAN_REFINE {
        let step = (hi - lo) / FAN_GRID as f64;
        for i in 0..=FAN_GRID {
            for j in 0..=FAN_GRID {
                let c = lo + step * DVec2::new(i as f64, j as f64);
                let Some((x, h)) = map.lift(c) else { continue };
                if h.clamped {
                    continue;
                }
                if let Some(q) = judge(c, x) {
                    if best.is_none_or(|b| q > b.0) {
                        best = Some((q, c, x));
                    }
                }
            }
        }
        let (_, c, _) = best?;
        (lo, hi) = (c - step, c + step);
    }
    best
}

/// The outline of point `v`'s star `st` (each element's corners after `v`, chained round `v`)
/// when it is one ring of distinct corners, of an even count up to 10, closed round `v`, and
/// no side at `v` is locked.
fn star_ring(
    els: &[El],
    st: &[u32],
    v: usize,
    locked: &FxHashSet<(u32, u32)>,
) -> Option<SmallVec<[u32; 10]>> {
    let mut paths: SmallVec<[SmallVec<[u32; 3]>; 6]> = SmallVec::new();
    for &e in st {
        let nd = els[e as usize].nodes();
        let r = nd.iter().position(|&x| x as usize == v)?;
        let path: SmallVec<[u32; 3]> = (1..nd.len()).map(|k| nd[(r + k) % nd.len()]).collect();
        for w in [path[0], path[path.len() - 1]] {
            let (lo, hi) = ((v as u32).min(w), (v as u32).max(w));
            if locked.contains(&(lo, hi)) {
                return None;
            }
        }
        paths.push(path);
    }
    let mut ring: SmallVec<[u32; 10]> = SmallVec::new();
    let mut used: SmallVec<[bool; 6]> = SmallVec::from_elem(false, paths.len());
    let start = *paths.first()?.first()?;
    let mut cur = start;
    for _ in 0..paths.len() {
        let i = (0..paths.len()).find(|&i| !used[i] && paths[i][0] == cur)?;
        used[i] = true;
        let p = &paths[i];
        ring.extend(p[..p.len() - 1].iter().copied());
        cur = p[p.len() - 1];
    }
    let m = ring.len();
    let distinct = (0..m).all(|i| !ring[i + 1..].contains(&ring[i]));
    (cur == start && distinct && m.is_multiple_of(2) && m <= 10).then_some(ring)
}

/// Drop the elements of `els` marked `gone` (keeping the others' order) and append `add`.
fn drop_gone(els: &mut Vec<El>, gone: &[bool], add: Vec<El>) {
    let mut out: Vec<El> = els
        .iter()
        .zip(gone)
        .filter(|(_, &g)| !g)
        .map(|(e, _)| *e)
        .collect();
    out.extend(add);
    *els = out;
}

fn equilateral_apex(a: DVec2, b: DVec2) -> DVec2 {
    // apex on the left of a → b
    let m = (a + b) * 0.5;
    let d = b - a;
    m + DVec2::new(-d.y, d.x) * (3f64.sqrt() / 2.0)
}

fn smooth(
    els: &[El],
    uv: &mut [DVec2],
    pos: &mut [DVec3],
    n_fixed: usize,
    keep: &[bool],
    map: &FaceMap,
) -> usize {
    let n = uv.len();
    let (off, star) = stars(els, n);
    let mut moves = 0;
    for v in n_fixed..n {
        if !keep[v] {
            continue;
        }
        let Some((st, lo0, sum0)) = poor_star(els, pos, (&off, &star), v, SMOOTH_SKIP_ABOVE) else {
            continue;
        };
        let mut target = DVec2::ZERO;
        for &e in st {
            let e = &els[e as usize];
            let nodes = e.nodes();
            let m = nodes.len();
            let r = (0..m).find(|&k| nodes[k] as usize == v).unwrap_or(0);
            let next = uv[nodes[(r + 1) % m] as usize];
            let prev = uv[nodes[(r + m - 1) % m] as usize];
            target += match e {
                El::Q(_) => next + prev - uv[nodes[(r + 2) % 4] as usize],
                // v, next, prev counter-clockwise: the apex on the left of prev → next
                El::T(_) => equilateral_apex(next, prev),
            };
        }
        target /= st.len() as f64;

        let d = target - uv[v];
        if !d.is_finite() {
            continue;
        }
        let mut step = 1.0;
        for _ in 0..3 {
            let cand = uv[v] + d * step;
            step *= 0.5;
            let Some(x) = checked_move(els, uv, pos, st, v, cand, map) else {
                continue;
            };
            let (lo1, sum1) = star_quality(els, pos, st, v, x);
            if (lo1 >= lo0 || (lo1 >= GOOD_QUALITY && sum1 > sum0))
                && star_upright(els, uv, pos, st, v, cand, x, map)
            {
                if (cand - uv[v]).length_squared() > 0.0 {
                    moves += 1;
                }
                uv[v] = cand;
                pos[v] = x;
                break;
            }
        }
    }
    moves
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Facets facing +z everywhere.
    fn up(_: u32) -> DVec3 {
        DVec3::Z
    }

    fn flat(ix: &UvIndex) -> FaceMap<'_> {
        FaceMap {
            ix,
            lift3: &|_| DVec3::ZERO,
            up: &up,
        }
    }

    fn grid(nx: usize, ny: usize) -> (Vec<DVec2>, Vec<[u32; 3]>) {
        let mut p = Vec::new();
        for j in 0..=ny {
            for i in 0..=nx {
                p.push(DVec2::new(i as f64, j as f64));
            }
        }
        let id = |i: usize, j: usize| (j * (nx + 1) + i) as u32;
        let mut t = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                // alternate diagonals, so the greedy has to choose
                if (i + j) % 2 == 0 {
                    t.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                    t.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
                } else {
                    t.push([id(i, j), id(i + 1, j), id(i, j + 1)]);
                    t.push([id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)]);
                }
            }
        }
        (p, t)
    }

    /// The loop of a 4 × 2 rectangle's boundary with uneven spacing on its long sides (the
    /// bottom's points at x = 0, 0.6, 1.8, 3, 4 and the top's at 0, 1, 2.2, 3.4, 4), as points
    /// of its own, and the background grid of the rectangle for the face's map.
    fn uneven_rectangle() -> (Vec<DVec2>, Vec<u32>) {
        let mut pts = Vec::new();
        for x in [0.0, 0.6, 1.8, 3.0, 4.0] {
            pts.push(DVec2::new(x, 0.0));
        }
        pts.push(DVec2::new(4.0, 1.0));
        for x in [4.0, 3.4, 2.2, 1.0, 0.0] {
            pts.push(DVec2::new(x, 2.0));
        }
        pts.push(DVec2::new(0.0, 1.0));
        let lp = (0..pts.len() as u32).collect();
        (pts, lp)
    }

    /// [`chord_split`] as all-quad mode runs it on a face without acute corners (no quality
    /// floor), with at most `visits` elements per search.
    fn chords_within(
        els: &mut Vec<El>,
        uv: &mut Vec<DVec2>,
        pos: &mut Vec<DVec3>,
        keep: &mut Vec<bool>,
        locked: &FxHashSet<(u32, u32)>,
        visits: usize,
        map: &FaceMap,
    ) -> Chords {
        let acute = vec![false; uv.len()];
        chord_split(
            els,
            uv,
            pos,
            keep,
            locked,
            &acute,
            f64::NEG_INFINITY,
            visits,
            map,
        )
        .unwrap()
    }

    /// The sides of the closed ring of points `ring` (its first point repeated last).
    fn ring_sides(ring: &[u32]) -> FxHashSet<(u32, u32)> {
        ring.windows(2)
            .map(|w| (w[0].min(w[1]), w[0].max(w[1])))
            .collect()
    }

    /// Run `job` with the map of the 4 × 2 rectangle (flat, facing +z).
    fn on_rectangle(job: impl FnOnce(&FaceMap)) {
        let (bg, bt) = grid(4, 2);
        let ix = UvIndex::build(&bg, &bt, &Default::default());
        let lift = |k: u32| bg[k as usize].extend(0.0);
        job(&FaceMap {
            ix: &ix,
            lift3: &lift,
            up: &up,
        });
    }

    #[test]
    fn a_four_sided_face_gets_the_grid_of_its_sides() {
        on_rectangle(|map| {
            let (uv, lp) = uneven_rectangle();
            let pos: Vec<DVec3> = uv.iter().map(|q| q.extend(0.0)).collect();
            let g = mapped(&lp, &uv, &pos, uv.len(), map, &QuadOptions::default()).unwrap();
            assert_eq!(g.grid, (4, 2));
            assert_eq!(g.quads.len(), 8);
            // three new points, one per inner grid line, halfway up; the boundary as given
            assert_eq!(g.uv.len(), uv.len() + 3);
            assert_eq!(&g.uv[..uv.len()], &uv[..]);
            assert_eq!(&g.pos[..uv.len()], &pos[..]);
            for q in &g.uv[uv.len()..] {
                assert!((q.y - 1.0).abs() < 0.1, "{q}");
            }
            // every point in exactly the quads a grid gives it, every quad valid
            let mut uses = vec![0; g.uv.len()];
            for q in &g.quads {
                for &k in q {
                    uses[k as usize] += 1;
                }
            }
            assert_eq!(uses.iter().filter(|&&u| u == 4).count(), 3);
            let els: Vec<El> = g.quads.iter().map(|&q| El::Q(q)).collect();
            assert!(all_valid(&els, &g.uv, &g.pos, map));
            assert!(g.quality.0 > 0.7 && g.quality.1 > 0.85, "{:?}", g.quality);
        });
    }

    #[test]
    fn a_face_with_other_than_four_corners_or_unequal_sides_gets_no_grid() {
        on_rectangle(|map| {
            let (uv, lp) = uneven_rectangle();
            let pos: Vec<DVec3> = uv.iter().map(|q| q.extend(0.0)).collect();
            let o = QuadOptions::default();
            // the right side's midpoint gone: sides of 4, 1, 4, 2 segments
            let mut short: Vec<u32> = lp.clone();
            short.retain(|&k| k != 5);
            assert!(mapped(&short, &uv, &pos, uv.len(), map, &o).is_none());
            // a corner cut off: five corners
            let mut cut = uv.clone();
            cut[0] = DVec2::new(0.3, 0.0);
            cut[11] = DVec2::new(0.0, 0.3);
            let cpos: Vec<DVec3> = cut.iter().map(|q| q.extend(0.0)).collect();
            let mut five = lp.clone();
            five.push(0);
            five.remove(0);
            assert!(mapped(&five, &cut, &cpos, cut.len(), map, &o).is_none());
            // a point of the loop that is not a fixed point
            assert!(mapped(&lp, &uv, &pos, uv.len() - 1, map, &o).is_none());
        });
    }

    #[test]
    fn a_split_grid_recombines_into_its_squares() {
        let (uv, tris) = grid(6, 4);
        let mut uv2 = uv.clone();
        let mut pos: Vec<DVec3> = uv.iter().map(|q| q.extend(0.0)).collect();
        let ix = UvIndex::build(&uv, &tris, &Default::default());
        let lift = |k: u32| uv[k as usize].extend(0.0);
        // every point fixed: the matching alone
        let r = recombine(
            &tris,
            &mut uv2,
            &mut pos,
            uv.len(),
            &FxHashSet::default(),
            &FaceMap {
                ix: &ix,
                lift3: &lift,
                up: &up,
            },
            &QuadOptions::default(),
        );
        assert_eq!(r.report.quads, 24, "{:?}", r.report);
        assert_eq!(r.tris.len(), 0);
        for q in &r.quads {
            let s = quad_scaled_jacobian(q.map(|i| pos[i as usize]));
            assert!((s - 1.0).abs() < 1e-12, "{q:?} {s}");
        }
    }

    #[test]
    fn two_triangles_a_quad_apart_become_two_quads_of_their_hexagon() {
        // a regular hexagon as triangle (0, 1, 2), quad (0, 2, 3, 5), triangle (3, 4, 5)
        let uv: Vec<DVec2> = (0..6)
            .map(|k| {
                let a = k as f64 * std::f64::consts::FRAC_PI_3;
                DVec2::new(a.cos(), a.sin())
            })
            .collect();
        let pos: Vec<DVec3> = uv.iter().map(|q| q.extend(0.0)).collect();
        let ix = UvIndex::build(
            &uv,
            &[[0, 1, 2], [0, 2, 3], [0, 3, 5], [3, 4, 5]],
            &Default::default(),
        );
        let mut els = vec![El::T([0, 1, 2]), El::Q([0, 2, 3, 5]), El::T([3, 4, 5])];
        assert_eq!(
            join_triangles(
                &mut els,
                &uv,
                &pos,
                &FxHashSet::default(),
                &[],
                0.25,
                &flat(&ix)
            ),
            1
        );
        assert_eq!(els.len(), 2);
        for e in &els {
            let El::Q(q) = e else {
                panic!("{e:?} is not a quad")
            };
            let s = quad_scaled_jacobian(q.map(|i| pos[i as usize]));
            assert!((s - 0.75f64.sqrt()).abs() < 1e-9, "{q:?} {s}");
        }
        // a locked side between them keeps them apart
        let mut els = vec![El::T([0, 1, 2]), El::Q([0, 2, 3, 5]), El::T([3, 4, 5])];
        let locked: FxHashSet<(u32, u32)> = [(0, 2)].into_iter().collect();
        assert_eq!(
            join_triangles(&mut els, &uv, &pos, &locked, &[], 0.25, &flat(&ix)),
            0
        );
    }

    #[test]
    fn a_quad_that_would_face_against_its_facet_is_never_made() {
        // the same split grid, its facets facing -z: every candidate pair is upside down
        let (uv, tris) = grid(2, 2);
        let mut pos: Vec<DVec3> = uv.iter().map(|q| q.extend(0.0)).collect();
        let ix = UvIndex::build(&uv, &tris, &Default::default());
        let r = recombine(
            &tris,
            &mut uv.clone(),
            &mut pos,
            uv.len(),
            &FxHashSet::default(),
            &FaceMap {
                ix: &ix,
                lift3: &|k| uv[k as usize].extend(0.0),
                up: &|_| -DVec3::Z,
            },
            &QuadOptions::default(),
        );
        assert_eq!((r.quads.len(), r.tris.len()), (0, 8), "{:?}", r.report);
    }

    #[test]
    fn a_locked_side_is_never_crossed() {
        let (uv, tris) = grid(1, 1);
        let mut pos: Vec<DVec3> = uv.iter().map(|q| q.extend(0.0)).collect();
        let ix = UvIndex::build(&uv, &tris, &Default::default());
        let mut locked = FxHashSet::default();
        locked.insert((0, 3));
        let r = recombine(
            &tris,
            &mut uv.clone(),
            &mut pos,
            4,
            &locked,
            &FaceMap {
                ix: &ix,
                lift3: &|k| uv[k as usize].extend(0.0),
                up: &up,
            },
            &QuadOptions::default(),
        );
        assert_eq!((r.quads.len(), r.tris.len()), (0, 2));
    }

    #[test]
    fn a_quad_convex_in_uv_but_folded_in_3d_is_invalid_and_split_into_two_triangles() {
        // the corner quad a chord left on wheel at 1x (three boundary points and the chord's
        // point 1): convex in UV, upright, but its corner at point 1 turns against its normal
        let uv = vec![
            DVec2::new(633.1698036435088, 13.292867303867382),
            DVec2::new(632.5309167960816, 10.952842708411945),
            DVec2::new(633.4581945287987, 8.965737666992332),
            DVec2::new(636.6707320561691, 13.550031791003153),
        ];
        let pos = vec![
            DVec3::new(-1244.6228264314511, -745.7619326067313, 409.06316958068976),
            DVec3::new(-1244.8063786118164, -744.9378893057933, 408.9308481091123),
            DVec3::new(-1245.4862039874808, -742.8763311342924, 408.13543247263533),
            DVec3::new(-1243.0820385126094, -745.1256844230513, 412.50021089338156),
        ];
        let q = [0u32, 1, 2, 3];
        let ix = UvIndex::build(&uv, &[[0, 1, 2], [0, 2, 3]], &Default::default());
        let n = normal_of(&pos);
        let upq = move |_: u32| n;
        let map = FaceMap {
            ix: &ix,
            lift3: &|_| DVec3::ZERO,
            up: &upq,
        };
        assert!(convex(&uv, q));
        assert!(el_ok(&q, |k| uv[k as usize], |k| pos[k as usize], &map));
        let sj = quad_scaled_jacobian(q.map(|k| pos[k as usize]));
        assert!((sj + 0.216).abs() < 1e-3, "{sj}");
        let mut els = vec![El::Q(q)];
        assert!(!all_valid(&els, &uv, &pos, &map));
        assert_eq!(split_folded_quads(&mut els, &uv, &pos), 1);
        assert_eq!(els.len(), 2);
        assert!(all_valid(&els, &uv, &pos, &map));
        for e in &els {
            let El::T(t) = e else { panic!("{e:?}") };
            assert!(tri_scaled_jacobian(t.map(|k| pos[k as usize])) > 0.2);
        }
        // a quad that is not folded is left alone
        let flat: Vec<DVec3> = uv.iter().map(|p| p.extend(0.0)).collect();
        let mut els = vec![El::Q(q)];
        let upz = |_: u32| DVec3::Z;
        let map = FaceMap {
            ix: &ix,
            lift3: &|_| DVec3::ZERO,
            up: &upz,
        };
        assert!(all_valid(&els, &uv, &flat, &map));
        assert_eq!(split_folded_quads(&mut els, &uv, &flat), 0);
        assert_eq!(els, vec![El::Q(q)]);
    }

    #[test]
    fn a_point_of_two_triangles_and_two_quads_goes_and_its_star_becomes_quads() {
        // wheel at 1x all-quad: the halves of the folded quad of the test above, triangles
        // (6, 0, 1) and (6, 1, 2), share the chord's point 6 with two quads; no chord joins
        // them (0..=3 are boundary points, 1 a 34 degree 3D corner)
        let uv = vec![
            DVec2::new(633.4581945287987, 8.965737666992332),
            DVec2::new(636.6707320561691, 13.550031791003153),
            DVec2::new(633.1698036435088, 13.292867303867382),
            DVec2::new(632.0363468329097, 14.751062558335176),
            DVec2::new(631.2545510800804, 13.63754871641844),
            DVec2::new(630.2363390565649, 12.432459041671773),
            DVec2::new(632.5309167960816, 10.952842708411945),
        ];
        let pos = vec![
            DVec3::new(-1245.4862039874808, -742.8763311342924, 408.13543247263533),
            DVec3::new(-1243.0820385126094, -745.1256844230513, 412.50021089338156),
            DVec3::new(-1244.6228264314511, -745.7619326067313, 409.06316958068976),
            DVec3::new(-1244.3540548883766, -748.9937692497915, 408.637733071182),
            DVec3::new(-1244.6618248855225, -747.8344920437996, 408.3458766232785),
            DVec3::new(-1245.313736260013, -746.9772778739837, 407.1983172597334),
            DVec3::new(-1244.8063786118164, -744.9378893057933, 408.9308481091123),
        ];
        // the face under the star: its own six facets round point 6
        let facets: Vec<[u32; 3]> = (0..6).map(|k| [6, k, (k + 1) % 6]).collect();
        let ix = UvIndex::build(&uv, &facets, &Default::default());
        let normals: Vec<DVec3> = facets
            .iter()
            .map(|t| normal_of(&t.map(|k| pos[k as usize])))
            .collect();
        let base = pos.clone();
        let lift = |k: u32| base[k as usize];
        let upf = |f: u32| normals[f as usize];
        let map = FaceMap {
            ix: &ix,
            lift3: &lift,
            up: &upf,
        };
        let start = vec![
            El::T([6, 0, 1]),
            El::T([6, 1, 2]),
            El::Q([2, 3, 4, 6]),
            El::Q([4, 5, 0, 6]),
        ];
        let (mut uv1, mut pos1) = (uv.clone(), pos.clone());
        let mut keep = vec![true; 7];
        let mut els = start.clone();
        let none = FxHashSet::default();
        assert_eq!(
            remove_star_points(&mut els, &mut uv1, &mut pos1, 6, &mut keep, &none, &map),
            1
        );
        assert!(els.iter().all(|e| matches!(e, El::Q(_))), "{els:?}");
        assert!(all_valid(&els, &uv1, &pos1, &map));
        let worst = els
            .iter()
            .map(|e| match e {
                El::Q(q) => quad_scaled_jacobian(q.map(|k| pos1[k as usize])),
                El::T(_) => f64::NEG_INFINITY,
            })
            .fold(f64::INFINITY, f64::min);
        assert!(worst >= SEPARATE_FLOOR, "{worst} {els:?}");
        // the boundary points are where they were
        assert_eq!((&uv1[..6], &pos1[..6]), (&uv[..6], &pos[..6]));
        // a fixed point, or a point with a locked side, keeps its star
        let locked: FxHashSet<(u32, u32)> = [(1, 6)].into_iter().collect();
        for (n_fixed, locked) in [(7, &none), (6, &locked)] {
            let mut els = start.clone();
            let (mut uv1, mut pos1) = (uv.clone(), pos.clone());
            let mut keep = vec![true; 7];
            assert_eq!(
                remove_star_points(&mut els, &mut uv1, &mut pos1, n_fixed, &mut keep, locked, &map),
                0
            );
            assert_eq!(els, start);
        }
    }

    #[test]
    fn a_chord_through_a_quad_turns_two_triangles_into_four_quads() {
        // the hexagon of the join test: triangle (0, 1, 2), rectangle (0, 2, 3, 5), triangle
        // (3, 4, 5); the chord crosses sides (0, 2) and (3, 5)
        let mut uv: Vec<DVec2> = (0..6)
            .map(|k| {
                let a = k as f64 * std::f64::consts::FRAC_PI_3;
                DVec2::new(a.cos(), a.sin())
            })
            .collect();
        let mut pos: Vec<DVec3> = uv.iter().map(|q| q.extend(0.0)).collect();
        let base = uv.clone();
        let ix = UvIndex::build(
            &uv,
            &[[0, 1, 2], [0, 2, 3], [0, 3, 5], [3, 4, 5]],
            &Default::default(),
        );
        let lift = |k: u32| base[k as usize].extend(0.0);
        let map = FaceMap {
            ix: &ix,
            lift3: &lift,
            up: &up,
        };
        let mut keep = vec![true; 6];
        let mut split = |els: &mut Vec<El>, uv: &mut Vec<DVec2>, pos: &mut Vec<DVec3>| {
            chords_within(
                els,
                uv,
                pos,
                &mut keep,
                &FxHashSet::default(),
                usize::MAX,
                &map,
            )
        };
        let mut els = vec![El::T([0, 1, 2]), El::Q([0, 2, 3, 5]), El::T([3, 4, 5])];
        let c = split(&mut els, &mut uv, &mut pos);
        assert_eq!((c.paths, c.points, c.unpaired), (1, 2, 0));
        assert_eq!(els.len(), 4);
        assert!(els.iter().all(|e| matches!(e, El::Q(_))), "{els:?}");
        assert!(all_valid(&els, &uv, &pos, &map));
        // the two midpoints are pushed off their sides into the rectangle, towards each other
        assert!((uv[6].length() - uv[7].length()).abs() < 1e-12);
        assert!(uv[6].length() < 0.75f64.sqrt() * 0.5 + 1e-12, "{:?}", uv[6]);
        assert_eq!(uv.len(), 8);
        // a triangle with no other triangle to reach stays
        let mut els = vec![El::T([0, 1, 2]), El::Q([0, 2, 3, 5])];
        let c = split(&mut els, &mut uv, &mut pos);
        assert_eq!((c.paths, c.unpaired), (0, 1));
        assert_eq!(els.len(), 2);
    }

    #[test]
    fn an_augmenting_path_pairs_two_isolated_triangles() {
        // a unit square split on its diagonal (t1, t2) between two flat triangles t0 (below)
        // and t3 (above): the greedy takes the square first and leaves t0 and t3 alone; the
        // path t0 → t1 = t2 → t3 re-pairs them into (t0, t1), (t2, t3)
        let uv = vec![
            DVec2::new(0.0, 0.0),
            DVec2::new(1.0, 0.0),
            DVec2::new(1.0, 1.0),
            DVec2::new(0.0, 1.0),
            DVec2::new(0.5, -0.3),
            DVec2::new(0.5, 1.3),
        ];
        let tris = vec![[0, 4, 1], [0, 1, 2], [0, 2, 3], [3, 2, 5]];
        let mut pos: Vec<DVec3> = uv.iter().map(|q| q.extend(0.0)).collect();
        let ix = UvIndex::build(&uv, &tris, &Default::default());
        let r = recombine(
            &tris,
            &mut uv.clone(),
            &mut pos,
            6,
            &FxHashSet::default(),
            &FaceMap {
                ix: &ix,
                lift3: &|k| uv[k as usize].extend(0.0),
                up: &up,
            },
            &QuadOptions {
                min_quality: -1.0,
                ..Default::default()
            },
        );
        assert_eq!((r.quads.len(), r.tris.len()), (2, 0), "{:?}", r.report);
        assert_eq!(
            (r.report.greedy, r.report.augmented),
            (1, 1),
            "{:?}",
            r.report
        );
    }

    #[test]
    fn a_chord_search_of_all_quads_goes_on_past_the_quad_dominant_cap() {
        // a strip one quad wide: the bottom at x = 0..=m, the top at x = 1..=m - 1, a triangle at
        // each end and m - 2 quads between, more than CHORD_VISITS of them
        let m = CHORD_VISITS as u32 + 500;
        let b = |i: u32| i;
        let t = |j: u32| m + 1 + j;
        let mut uv: Vec<DVec2> = (0..=m).map(|i| DVec2::new(i as f64, 0.0)).collect();
        uv.extend((1..m).map(|i| DVec2::new(i as f64, 1.0)));
        let base = uv.clone();
        let pos: Vec<DVec3> = uv.iter().map(|q| q.extend(0.0)).collect();
        let mut start = vec![El::T([b(0), b(1), t(0)])];
        let mut facets = vec![[b(0), b(1), t(0)]];
        for i in 0..m - 2 {
            start.push(El::Q([b(i + 1), b(i + 2), t(i + 1), t(i)]));
            facets.push([b(i + 1), b(i + 2), t(i + 1)]);
            facets.push([b(i + 1), t(i + 1), t(i)]);
        }
        start.push(El::T([b(m - 1), b(m), t(m - 2)]));
        facets.push([b(m - 1), b(m), t(m - 2)]);
        let ix = UvIndex::build(&uv, &facets, &Default::default());
        let mut ring: Vec<u32> = (0..=m).collect();
        ring.extend((0..m - 1).rev().map(t));
        ring.push(b(0));
        let locked = ring_sides(&ring);
        let map = FaceMap {
            ix: &ix,
            lift3: &|k| base[k as usize].extend(0.0),
            up: &up,
        };
        for (visits, paths) in [(CHORD_VISITS, 0), (usize::MAX, 1)] {
            let (mut els, mut uv, mut pos) = (start.clone(), uv.clone(), pos.clone());
            let mut keep = vec![true; uv.len()];
            let c = chords_within(
                &mut els, &mut uv, &mut pos, &mut keep, &locked, visits, &map,
            );
            assert_eq!(
                (c.paths, c.unpaired),
                (paths, 2 - 2 * paths),
                "{visits} visits"
            );
            if paths == 1 {
                // the chord splits every rung: two quads per quad, one per triangle
                assert_eq!(c.points, m as usize - 1);
                assert!(els.iter().all(|e| matches!(e, El::Q(_))));
                assert_eq!(els.len(), 2 * (m as usize - 2) + 2);
                assert!(all_valid(&els, &uv, &pos, &map));
            }
        }
    }

    #[test]
    fn triangles_a_last_pair_apart_in_a_strip_are_joined_by_a_chord() {
        // a strip of fixed points 2 × 1: the fan (b0, b1, t0), (b1, b2, t0), (b2, t1, t0),
        // (b2, t2, t1); the first two and the last two have a straight angle in their union,
        // the middle two make the unit square
        let mut uv: Vec<DVec2> = [0.0, 1.0, 2.0]
            .iter()
            .map(|&x| DVec2::new(x, 0.0))
            .chain([0.0, 1.0, 2.0].iter().map(|&x| DVec2::new(x, 1.0)))
            .collect();
        let (b0, b1, b2, t0, t1, t2) = (0, 1, 2, 3, 4, 5);
        let base = uv.clone();
        let mut pos: Vec<DVec3> = uv.iter().map(|q| q.extend(0.0)).collect();
        let tris = [[b0, b1, t0], [b1, b2, t0], [b2, t1, t0], [b2, t2, t1]];
        let ix = UvIndex::build(&uv, &tris, &Default::default());
        let locked = ring_sides(&[b0, b1, b2, t2, t1, t0, b0]);
        let map = FaceMap {
            ix: &ix,
            lift3: &|k| base[k as usize].extend(0.0),
            up: &up,
        };
        let mut keep = vec![true; 6];
        let mut chords = |els: &mut Vec<El>, uv: &mut Vec<DVec2>, pos: &mut Vec<DVec3>| {
            chords_within(els, uv, pos, &mut keep, &locked, usize::MAX, &map)
        };
        let mut els: Vec<El> = tris.iter().map(|&t| El::T(t)).collect();
        // no chord: every triangle's only way out is through another triangle
        assert_eq!(chords(&mut els, &mut uv, &mut pos).paths, 0);
        assert_eq!(els.len(), 4);
        // the last pairs make the square, and the two ends are a quad apart
        assert_eq!(pair_any(&mut els, &uv, &pos, &locked, &map), 1);
        let c = chords(&mut els, &mut uv, &mut pos);
        assert_eq!((c.paths, c.points), (1, 2));
        assert_eq!(els.len(), 4);
        assert!(els.iter().all(|e| matches!(e, El::Q(_))));
        assert!(all_valid(&els, &uv, &pos, &map));
        assert_eq!(&uv[..6], &base[..]);
    }

    #[test]
    fn two_triangles_fanned_onto_a_split_side_of_a_strip_are_moved_apart_and_joined() {
        // a strip of fixed points: the bottom at x = 0..4 (step 1), the top at x = 0, 2, 4; two
        // quads at its ends and between them the fan (1, 2, 6), (2, 3, 6) onto the bottom's
        // straight run 1-2-3, whose union has a straight angle at 2 (no quad), and whose only way
        // to each other is their common side (no chord)
        let mut uv: Vec<DVec2> = [0.0, 1.0, 2.0, 3.0, 4.0]
            .iter()
            .map(|&x| DVec2::new(x, 0.0))
            .chain([0.0, 2.0, 4.0].iter().map(|&x| DVec2::new(x, 1.0)))
            .collect();
        let base = uv.clone();
        let mut pos: Vec<DVec3> = uv.iter().map(|q| q.extend(0.0)).collect();
        let ix = UvIndex::build(
            &uv,
            &[
                [0, 1, 6],
                [0, 6, 5],
                [1, 2, 6],
                [2, 3, 6],
                [3, 4, 7],
                [3, 7, 6],
            ],
            &Default::default(),
        );
        let locked = ring_sides(&[0, 1, 2, 3, 4, 7, 6, 5, 0]);
        let map = FaceMap {
            ix: &ix,
            lift3: &|k| base[k as usize].extend(0.0),
            up: &up,
        };
        let start = vec![
            El::Q([0, 1, 6, 5]),
            El::T([1, 2, 6]),
            El::T([2, 3, 6]),
            El::Q([3, 4, 7, 6]),
        ];
        let mut keep = vec![true; 8];
        let mut chords = |els: &mut Vec<El>, uv: &mut Vec<DVec2>, pos: &mut Vec<DVec3>| {
            chords_within(els, uv, pos, &mut keep, &locked, usize::MAX, &map)
        };
        let mut els = start.clone();
        let c = chords(&mut els, &mut uv, &mut pos);
        assert_eq!((c.paths, c.unpaired), (0, 2));
        // (2, 3, 6) moves one step right, into (3, 4, 7), and the quad between them is new
        let mut els = start;
        assert_eq!(
            separate_pairs(&mut els, &uv, &pos, &locked, &[false; 8], &map),
            1
        );
        assert_eq!(els[2].nodes(), &[3, 4, 7]);
        assert_eq!(els[3].nodes(), &[7, 6, 2, 3]);
        assert!(all_valid(&els, &uv, &pos, &map));
        // nothing is left side by side: a second call moves nothing
        assert_eq!(
            separate_pairs(&mut els, &uv, &pos, &locked, &[false; 8], &map),
            0
        );
        // and the chord through the new quad joins the two: five quads, two new points
        let c = chords(&mut els, &mut uv, &mut pos);
        assert_eq!((c.paths, c.points, c.unpaired), (1, 2, 0));
        assert_eq!(els.len(), 5);
        assert!(els.iter().all(|e| matches!(e, El::Q(_))), "{els:?}");
        assert!(all_valid(&els, &uv, &pos, &map));
        assert_eq!(&uv[..8], &base[..]);
    }
}
