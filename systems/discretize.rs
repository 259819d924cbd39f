//! Issue 5 system 1, **discretize** the virtual edges, and hand each face's 2D boundary to the
//! mesher (paper §4 steps VII–VIII, §9 frozen boundary edges, §11 conformity for the stitch).
//!
//! ## Discretization ([`discretize`])
//! Every virtual edge of the partition is discretized **once**, so the faces on its sides share
//! its points and conform.
//! - A **frozen** edge ([`EdgeClass::Frozen`]) keeps exactly its original nodes: every point is an
//!   [`EdgePoint::Node`] and its position is the node's position, bit for bit.
//! - Every other edge (free, sharp, clue, part change, cut, non-manifold) is **resampled** along
//!   its 3D polyline. The edge is first split at its kept nodes: its ends (corners), and every
//!   frozen or hard node inside it ([`VEdge::fixed`], and any node the input flags frozen or
//!   hard). Each piece gets `n = max(1, round(∫ ds / size))` segments, the integral of the inverse
//!   target size along the arc length (midpoint rule on
//!   [`DiscretizeOptions::samples_per_edge`] equal sub-intervals of every mesh edge), and its
//!   new points are placed at equal steps of that integral. So a graded size field gives graded
//!   spacing, and the point count is about length / size.
//! - An edge that closes on itself (its first node is its last) gets at least
//!   [`DiscretizeOptions::min_closed_segments`] segments (default 3), and every loop of a face at
//!   least 3 segments in total, so no loop collapses to a point or a digon. Segments are added
//!   where the integral per segment is largest (the first such piece on a tie).
//! - New points lie exactly on the original polyline: an [`EdgePoint::OnEdge`] names a mesh edge
//!   of the [`FacetMesh`](crate::systems::features::FacetMesh) and a parameter `t` from its first node to its second; its position is
//!   `lerp(p0, p1, t)` (so it is on the facet edge up to rounding).
//! - The size field is sampled through `size(p)`. A sample that is not finite and positive (or
//!   whose inverse is not finite) is replaced by the length of its piece (one segment's worth) and
//!   counted in [`EdgeDiscretization::invalid_sizes`]; a piece asking for more than
//!   [`DiscretizeOptions::max_segments`] segments is capped ([`EdgeDiscretization::capped`]).
//!   A virtual edge whose nodes and mesh edges do not agree (a partition that does not belong to
//!   the view) keeps its nodes and says why in [`EdgeDiscretization::error`]. Nothing panics.
//!
//! - For the quad modes, the opposite sides of four-sided faces get equal segment counts where
//!   their free and feature edges allow it ([`DiscretizeOptions::match_sides`]), so such a face
//!   can take a mapped grid, and every face an even count where it can
//!   ([`DiscretizeOptions::even_faces`]): parity, then the side matching again, then parity
//!   once more (a match flips the four-sided face across the bumped edge, which may not match
//!   in turn). Where the smaller side cannot take segments (frozen), the larger gives them
//!   back; a strip narrower than its frozen side's spacing matches it whatever the gain
//!   (`frozen_strips`); last, a resampled side opposite a frozen side takes the frozen side's
//!   spacing (`profile_sides`), so the grid lines of the mapped mesh, or the rows of the
//!   recombined triangles, run straight across.
//! - For triangles, the counts are matched the same way, then the long sides of a one-row
//!   strip (a four-sided face narrower than its side spacing) are staggered instead of
//!   profiled ([`DiscretizeOptions::stagger_sides`]): a side that is one
//!   resampled virtual edge takes its points halfway between those opposite it, so the row
//!   holds isosceles triangles, not right-angled pairs (`stagger_sides`).
//!
//! ## Face boundary ([`face_boundary`])
//! For one face, the UV of every point of its loops, interior constraint edges and hard points,
//! in the face's flattening ([`FaceUv`]). A point on mesh edge `(a, b)` at `t` maps to
//! `lerp(uv(a), uv(b), t)`, where `uv(a)`, `uv(b)` are the local vertices of the facet on the
//! face's side of that edge (a node may have two local vertices at a pinch, so the facet decides,
//! not a node map). Points are shared within the face by local vertex (nodes) or by virtual edge
//! point and facet (new points); [`FaceBoundary2d::refs`] names the global point, equal for the
//! two faces of a shared edge. The loops are then checked with exact predicates
//! (`robust::orient2d`): each is closed with at least 3 points, visits no point twice, no two
//! of its segments cross or touch except consecutive ones at their common point, no two loops
//! cross or overlap (they may share a point), no constraint segment crosses a loop or another
//! constraint, and no hard point lies on a segment or on another hard point. A failure is a
//! [`DiscretizeError`] naming the face, the loop and the virtual edges of the offending segments.
//!
//! ## Both at once ([`discretize_faces`])
//! Coarse chords of two loops that run close together can cross in UV although the original
//! polylines do not. [`discretize_faces`] discretizes, builds every face, and doubles the
//! segments of the virtual edges named by a crossing error, up to
//! [`DiscretizeOptions::max_refine_rounds`] times; edges still involved then keep their original
//! nodes ([`KEEP_NODES`]), whose polylines are the boundary of the injective flattening and so
//! never cross. The refinement is per virtual edge, so shared edges stay conforming. This is the
//! entry point for the pipeline; [`discretize`] and [`face_boundary`] are its parts.

// Index-heavy geometry code over parallel arrays.
#![allow(clippy::needless_range_loop)]

use glam::{DVec2, DVec3};
use rustc_hash::FxHashMap;
use serde::Serialize;
use smallvec::SmallVec;

use crate::systems::faces::{NodeLoop, VEdge, VFace};
use crate::systems::features::{EdgeClass, HalfEdge};
use crate::systems::flatten::FaceUv;
use crate::systems::partition::{PartitionInput, Partitioned};
use crate::view::NodeIdx;

/// Default [`DiscretizeOptions::samples_per_edge`].
pub const DEFAULT_SAMPLES_PER_EDGE: u32 = 4;
/// Default [`DiscretizeOptions::min_closed_segments`].
pub const DEFAULT_MIN_CLOSED_SEGMENTS: u32 = 3;
/// Default [`DiscretizeOptions::max_segments`].
pub const DEFAULT_MAX_SEGMENTS: u32 = 1_000_000;
/// Default [`DiscretizeOptions::max_refine_rounds`].
pub const DEFAULT_MAX_REFINE_ROUNDS: u32 = 4;
/// A [`Discretized::refine`] value: the edge keeps its original nodes (the last resort of
/// [`discretize_faces`]; the boundary of an injective flattening is simple, so its original
/// polylines never cross).
pub const KEEP_NODES: u32 = u32::MAX;
/// Fewest segments of a face loop (a loop with fewer is a point or a digon).
pub const MIN_LOOP_SEGMENTS: u32 = 3;

/// Options of the discretization.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DiscretizeOptions {
    /// Size samples per mesh edge for the integral of 1/size along a virtual edge (midpoint rule
    /// on this many equal sub-intervals of each mesh edge; at least 1). Default
    /// [`DEFAULT_SAMPLES_PER_EDGE`] (4). Count, no unit.
    pub samples_per_edge: u32,
    /// Fewest segments of a resampled virtual edge whose first node is its last (a closed
    /// edge). Default [`DEFAULT_MIN_CLOSED_SEGMENTS`] (3). Count; values below 3 are raised to 3.
    pub min_closed_segments: u32,
    /// Most segments of one piece of a virtual edge (between two kept nodes); a size field asking
    /// for more is capped and the edge is flagged [`EdgeDiscretization::capped`]. Default
    /// [`DEFAULT_MAX_SEGMENTS`] (10⁶). Count.
    pub max_segments: u32,
    /// Rounds of [`discretize_faces`]: after each, the virtual edges of segments that cross in
    /// some face's UV get twice their segments (chords closer to the curve), and the faces are
    /// built again. Default [`DEFAULT_MAX_REFINE_ROUNDS`] (4, so at most 16× the segments the
    /// size field asks for). Count. After these rounds, one more keeps the original nodes of
    /// the edges still involved ([`KEEP_NODES`]); 0 goes to that round at once.
    pub max_refine_rounds: u32,
    /// Give every face an even number of boundary segments where the free and feature edges
    /// allow it (`even_faces`), so its triangles can all pair into quads. Default false (on for
    /// the quad modes).
    pub even_faces: bool,
    /// With `even_faces`: treat the two copies of a doubled skin (faces with the same virtual
    /// edges, joined by non-manifold edges of four faces) as one, so their edges can even them
    /// out too. Default false (on for quad-only: there an odd face keeps a triangle; in
    /// quad-dominant mode it is left off, because on needle faces, car6's one-facet slivers, an
    /// even count leaves two triangles at the acute corner instead of one).
    pub even_doubled: bool,
    /// Give the opposite sides of every four-sided face the same number of segments where its
    /// free and feature edges allow it (`match_sides`), so the face can take a mapped quad grid
    /// ([`crate::systems::quad::mapped`]), and a resampled side opposite a frozen one the frozen
    /// spacing (`profile_sides`). Default false (on for the quad modes). The count matching
    /// alone also runs with [`DiscretizeOptions::stagger_sides`], before the staggering
    /// (measured without it for triangles: wingbox by part 2× min 0.641 → 0.570, hinge 2×
    /// mean 0.875 → 0.871).
    pub match_sides: bool,
    /// Stagger the two long sides of every one-row strip (a four-sided face narrower than its
    /// side spacing): a side that is one resampled virtual edge takes its points halfway
    /// between the points opposite (`stagger_sides`), so the triangles across the strip are
    /// isosceles instead of right-angled pairs. Default false (on for triangles; quads want the
    /// sides aligned, `match_sides`).
    pub stagger_sides: bool,
}

impl Default for DiscretizeOptions {
    fn default() -> Self {
        DiscretizeOptions {
            samples_per_edge: DEFAULT_SAMPLES_PER_EDGE,
            min_closed_segments: DEFAULT_MIN_CLOSED_SEGMENTS,
            max_segments: DEFAULT_MAX_SEGMENTS,
            max_refine_rounds: DEFAULT_MAX_REFINE_ROUNDS,
            even_faces: false,
            even_doubled: false,
            match_sides: false,
            stagger_sides: false,
        }
    }
}

/// Serialize a node index as its number.
fn ser_node<S: serde::Serializer>(n: &NodeIdx, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_u32(n.0)
}

/// A point of a discretized virtual edge.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum EdgePoint {
    /// An existing node kept (a corner, a frozen-edge node, a frozen or hard node).
    Node(#[serde(serialize_with = "ser_node")] NodeIdx),
    /// A new point on mesh edge `edge` (a [`crate::systems::features::FacetMesh`] edge id) at
    /// parameter `t` in [0, 1] from `edges[edge][0]` to `edges[edge][1]`.
    OnEdge {
        /// Mesh edge id.
        edge: u32,
        /// Parameter from the edge's first node (0) to its second (1).
        t: f64,
    },
}

/// The discretization of one virtual edge, ordered from `vedge.nodes[0]` to its last node (for an
/// edge whose first node is its last, that node is not repeated).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct EdgeDiscretization {
    /// The points in order.
    pub points: Vec<EdgePoint>,
    /// Their 3D positions (a kept node's position bit for bit; `lerp` on the mesh edge for a new
    /// point).
    pub pos: Vec<DVec3>,
    /// Size samples that were not finite and positive and were replaced (see the module docs).
    pub invalid_sizes: u32,
    /// True when a piece asked for more than [`DiscretizeOptions::max_segments`] segments.
    pub capped: bool,
    /// Set when the edge's data was inconsistent and its nodes were kept as they are (why, and
    /// what to fix).
    pub error: Option<String>,
}

impl EdgeDiscretization {
    /// Number of segments (points − 1 for an open edge, points for one that closes on itself).
    pub fn segments(&self, closes: bool) -> usize {
        if closes {
            self.points.len()
        } else {
            self.points.len().saturating_sub(1)
        }
    }
}

/// Which global point a face boundary point is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
pub enum PointRef {
    /// An existing node (kept: corner, frozen, hard).
    Node(#[serde(serialize_with = "ser_node")] NodeIdx),
    /// Point `index` of virtual edge `vedge`'s [`EdgeDiscretization::points`] (a new point).
    EdgePoint {
        /// Virtual edge id.
        vedge: u32,
        /// Index in its points.
        index: u32,
    },
}

/// What the 2D mesher needs for one face, in the face's UV.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FaceBoundary2d {
    /// UV of every boundary, constraint and hard point.
    pub points: Vec<DVec2>,
    /// Per point: which global point it is (faces sharing a virtual edge share its points).
    pub refs: Vec<PointRef>,
    /// One per node loop of the face, outer first, in loop order (face on the left): indices into
    /// `points`, not repeated at the end.
    pub loops: Vec<Vec<u32>>,
    /// Segments of the face's interior virtual edges (indices into `points`).
    pub constraints: Vec<[u32; 2]>,
    /// The face's interior hard points (indices into `points`).
    pub hard_points: Vec<u32>,
}

/// Why a face's 2D boundary could not be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum DiscretizeError {
    /// The face id is out of range.
    #[error(
        "face {face} does not exist: the partition has {faces} faces; pass a face id below {faces}"
    )]
    NoFace {
        /// The face asked for.
        face: usize,
        /// How many faces there are.
        faces: usize,
    },
    /// The UV domain is not the face's (or its flattening failed).
    #[error(
        "face {face}: the UV domain has {tris} triangles but the face has {facets} facets; pass the \
         face's own FaceUv from flatten_patch (a failed flattening has none: leave the face as it is)"
    )]
    UvMismatch {
        /// The face.
        face: usize,
        /// Triangles of the UV domain given.
        tris: usize,
        /// Facets of the face.
        facets: usize,
    },
    /// The edge discretizations are not those of this partition.
    #[error(
        "{given} edge discretizations for {vedges} virtual edges: pass the output of discretize on \
         this partition (after any recut)"
    )]
    EdgesMismatch {
        /// Discretizations given.
        given: usize,
        /// Virtual edges of the partition.
        vedges: usize,
    },
    /// The face's flattening folds: no boundary is built.
    #[error("face {face}: its flattening is not injective (folded); leave the face as it is or recut it")]
    NotInjective {
        /// The face.
        face: usize,
    },
    /// The partition or discretization data of a loop do not agree.
    #[error(
        "face {face}, loop {loop_id}: {detail}; discretize and flatten this very partition again"
    )]
    Inconsistent {
        /// The face.
        face: usize,
        /// The loop (index into `Partition::loops`), or `u32::MAX` for an interior edge or hard
        /// point.
        loop_id: u32,
        /// What does not agree.
        detail: String,
    },
    /// A point's UV is not finite.
    #[error("face {face}, loop {loop_id}: the UV of {point:?} is not finite; the face's flattening failed, leave the face as it is")]
    NonFiniteUv {
        /// The face.
        face: usize,
        /// The loop, or `u32::MAX` for an interior edge or hard point.
        loop_id: u32,
        /// The point.
        point: PointRef,
    },
    /// A loop is not a simple closed polygon in UV.
    #[error("face {face}, loop {loop_id} is not simple in UV: {detail}; refine the size field near it or recut the face")]
    LoopNotSimple {
        /// The face.
        face: usize,
        /// The loop.
        loop_id: u32,
        /// What is wrong (which points or segments).
        detail: String,
        /// The virtual edges of the offending segments (refine these).
        vedges: Vec<u32>,
        /// The end points of the offending segments (where to refine), when known.
        at: Vec<PointRef>,
    },
    /// Two loops of the face cross or overlap in UV.
    #[error("face {face}: loops {a} and {b} cross or overlap in UV: {detail}; refine the size field near them or recut the face")]
    LoopsCross {
        /// The face.
        face: usize,
        /// One loop.
        a: u32,
        /// The other loop.
        b: u32,
        /// Where.
        detail: String,
        /// The virtual edges of the two segments (refine these).
        vedges: Vec<u32>,
        /// The end points of the two segments.
        at: Vec<PointRef>,
    },
    /// An interior constraint edge or hard point crosses or touches a loop, another constraint or
    /// another hard point.
    #[error("face {face}: {what} crosses or touches {other} in UV: {detail}; refine the size field near it")]
    ConstraintCrosses {
        /// The face.
        face: usize,
        /// The constraint (`interior edge V` or `hard point N`).
        what: String,
        /// What it meets (`loop L`, `interior edge V`, `hard point N`).
        other: String,
        /// Where.
        detail: String,
        /// The virtual edges of the segments (refine these; none for two hard points).
        vedges: Vec<u32>,
        /// The end points of the offending segments.
        at: Vec<PointRef>,
    },
}

// ---------------------------------------------------------------------------------------------
// Discretization

/// One piece of a virtual edge between two kept nodes: from node index `a` of the vedge.
#[derive(Clone, Debug)]
struct Piece {
    a: usize,
    /// Cumulative integral of 1/size over the sub-intervals, `k·(b − a) + 1` values from 0.
    cum: Vec<f64>,
    /// Segments.
    n: u32,
}

impl Piece {
    fn total(&self) -> f64 {
        self.cum.last().copied().unwrap_or(0.0)
    }
    fn per_segment(&self) -> f64 {
        self.total() / self.n.max(1) as f64
    }
}

/// The plan of one virtual edge before its points are placed.
#[derive(Clone, Debug, Default)]
struct Plan {
    /// `None` for an edge that keeps its nodes (frozen or inconsistent).
    pieces: Option<Vec<Piece>>,
    invalid_sizes: u32,
    capped: bool,
    error: Option<String>,
    /// Where the points go instead of at equal integrals of 1/size: per piece, the arc-length
    /// fractions (0..1, increasing, along the piece) of its inner points, copied from a frozen
    /// side opposite (`profile_sides`), one value per inner point.
    profile: Option<Vec<Vec<f64>>>,
}

impl Plan {
    fn segments(&self, v: &VEdge) -> u64 {
        match &self.pieces {
            Some(p) => p.iter().map(|x| x.n as u64).sum(),
            None => v.edges.len() as u64,
        }
    }
    /// The piece whose integral per segment would stay smallest with one segment fewer, and
    /// that integral; `None` when no piece has two segments (a piece keeps at least one).
    fn unbump_target(&self) -> Option<(usize, f64)> {
        self.pieces
            .as_ref()?
            .iter()
            .enumerate()
            .filter(|(_, p)| p.n > 1)
            .map(|(i, p)| (i, p.total() / (p.n - 1) as f64))
            .min_by(|x, y| x.1.total_cmp(&y.1).then(x.0.cmp(&y.0)))
    }
    /// Take one segment from the piece of [`Plan::unbump_target`]; false when it cannot.
    fn unbump(&mut self) -> bool {
        match (self.unbump_target(), self.pieces.as_mut()) {
            (Some((i, _)), Some(pieces)) => {
                pieces[i].n -= 1;
                true
            }
            _ => false,
        }
    }
    /// Add one segment to the piece with the largest integral per segment; false when it cannot.
    fn bump(&mut self, max: u32) -> bool {
        let Some(pieces) = &mut self.pieces else {
            return false;
        };
        let mut best: Option<usize> = None;
        for (i, p) in pieces.iter().enumerate() {
            if p.n >= max {
                continue;
            }
            if best.is_none_or(|b| p.per_segment() > pieces[b].per_segment()) {
                best = Some(i);
            }
        }
        match best {
            Some(i) => {
                pieces[i].n += 1;
                true
            }
            None => false,
        }
    }
}

#[inline]
fn pos_of(pos: &[DVec3], n: NodeIdx) -> Option<DVec3> {
    pos.get(n.idx()).copied()
}

/// Why a virtual edge's nodes and mesh edges disagree, if they do.
fn inconsistency(p: &Partitioned, pos: &[DVec3], v: &VEdge) -> Option<String> {
    if v.nodes.len() != v.edges.len() + 1 || v.edges.is_empty() {
        return Some(format!(
            "{} nodes for {} mesh edges (need one more node than edges, at least one edge)",
            v.nodes.len(),
            v.edges.len()
        ));
    }
    for (i, &e) in v.edges.iter().enumerate() {
        let Some(&[a, b]) = p.mesh.edges.get(e as usize) else {
            return Some(format!(
                "mesh edge {e} does not exist (the mesh has {})",
                p.mesh.len()
            ));
        };
        let (x, y) = (v.nodes[i], v.nodes[i + 1]);
        if !((a == x && b == y) || (a == y && b == x)) {
            return Some(format!(
                "mesh edge {e} joins nodes {}–{}, not {}–{}",
                a.0, b.0, x.0, y.0
            ));
        }
        for n in [a, b] {
            match pos_of(pos, n) {
                Some(q) if q.is_finite() => {}
                Some(_) => return Some(format!("node index {} has a non-finite position", n.0)),
                None => {
                    return Some(format!(
                        "node index {} is beyond the view's {} nodes",
                        n.0,
                        pos.len()
                    ))
                }
            }
        }
    }
    None
}

fn plan_edge(
    input: &PartitionInput,
    p: &Partitioned,
    v: &VEdge,
    size: &dyn Fn(DVec3) -> f64,
    o: &DiscretizeOptions,
    factor: u32,
) -> Plan {
    let pos = &input.view.positions;
    if let Some(why) = inconsistency(p, pos, v) {
        return Plan {
            error: Some(why),
            ..Default::default()
        };
    }
    if v.class == EdgeClass::Frozen || factor == KEEP_NODES {
        return Plan::default();
    }
    let flagged = |n: NodeIdx| {
        input.frozen.get(n.idx()).copied().unwrap_or(false)
            || input.hard.get(n.idx()).copied().unwrap_or(false)
    };
    let mut fixed = v.fixed.clone();
    fixed.sort_unstable();
    let last = v.nodes.len() - 1;
    let mut cuts = vec![0usize];
    for i in 1..last {
        let n = v.nodes[i];
        if fixed.binary_search(&n).is_ok() || flagged(n) {
            cuts.push(i);
        }
    }
    cuts.push(last);
    let k = o.samples_per_edge.max(1) as usize;
    let max = o.max_segments.max(1);
    let mut plan = Plan::default();
    let mut pieces = Vec::with_capacity(cuts.len() - 1);
    for w in cuts.windows(2) {
        let (a, b) = (w[0], w[1]);
        let piece_len: f64 = (a..b)
            .map(|i| (pos[v.nodes[i + 1].idx()] - pos[v.nodes[i].idx()]).length())
            .sum();
        let fallback = if piece_len > 0.0 && piece_len.is_finite() {
            1.0 / piece_len
        } else {
            1.0
        };
        let mut cum = Vec::with_capacity(k * (b - a) + 1);
        cum.push(0.0);
        let mut acc = 0.0f64;
        for i in a..b {
            let (p0, p1) = (pos[v.nodes[i].idx()], pos[v.nodes[i + 1].idx()]);
            let sub = (p1 - p0).length() / k as f64;
            for s in 0..k {
                let m = p0.lerp(p1, (s as f64 + 0.5) / k as f64);
                let h = size(m);
                let d = 1.0 / h;
                let d = if h > 0.0 && h.is_finite() && d.is_finite() {
                    d
                } else {
                    plan.invalid_sizes += 1;
                    fallback
                };
                acc += d * sub;
                cum.push(acc);
            }
        }
        let want = acc.round().max(1.0) * factor.max(1) as f64;
        let n = if want.is_finite() && want >= 1.0 {
            if want > max as f64 {
                plan.capped = true;
                max
            } else {
                want as u32
            }
        } else {
            1
        };
        pieces.push(Piece { a, cum, n });
    }
    plan.pieces = Some(pieces);
    if v.nodes[0] == v.nodes[last] {
        let min = o.min_closed_segments.max(MIN_LOOP_SEGMENTS) as u64;
        while plan.segments(v) < min && plan.bump(max) {}
    }
    plan
}

/// Place the points of a planned edge.
fn place(p: &Partitioned, pos: &[DVec3], v: &VEdge, plan: Plan, k: usize) -> EdgeDiscretization {
    let closes = v.nodes.first() == v.nodes.last() && v.nodes.len() > 1;
    let mut out = EdgeDiscretization {
        invalid_sizes: plan.invalid_sizes,
        capped: plan.capped,
        error: plan.error,
        ..Default::default()
    };
    let keep_node = |out: &mut EdgeDiscretization, n: NodeIdx| {
        out.points.push(EdgePoint::Node(n));
        out.pos
            .push(pos_of(pos, n).unwrap_or(DVec3::splat(f64::NAN)));
    };
    let Some(pieces) = plan.pieces else {
        let m = if closes {
            v.nodes.len() - 1
        } else {
            v.nodes.len()
        };
        for &n in &v.nodes[..m] {
            keep_node(&mut out, n);
        }
        return out;
    };
    let profile = plan.profile.filter(|pr| {
        pr.len() == pieces.len()
            && pr
                .iter()
                .zip(&pieces)
                .all(|(f, pc)| f.len() + 1 == pc.n as usize)
    });
    for (pi, pc) in pieces.iter().enumerate() {
        keep_node(&mut out, v.nodes[pc.a]);
        let total = pc.total();
        if pc.n <= 1 || total <= 0.0 || !total.is_finite() {
            continue;
        }
        if let Some(pr) = profile.as_ref().map(|x| &x[pi]) {
            // arc length along the vedge's polyline, the same sub-intervals as `cum`
            let mut arc = Vec::with_capacity(pc.cum.len());
            arc.push(0.0);
            let mut acc = 0.0;
            for i in pc.a..pc.a + (pc.cum.len() - 1) / k {
                let sub = (pos[v.nodes[i + 1].idx()] - pos[v.nodes[i].idx()]).length() / k as f64;
                for _ in 0..k {
                    acc += sub;
                    arc.push(acc);
                }
            }
            if acc > 0.0 && acc.is_finite() {
                place_at(
                    p,
                    pos,
                    v,
                    pc.a,
                    k,
                    &arc,
                    pr.iter().map(|f| f * acc),
                    &mut out,
                );
                continue;
            }
        }
        let n = pc.n;
        place_at(
            p,
            pos,
            v,
            pc.a,
            k,
            &pc.cum,
            (1..n).map(|q| total * q as f64 / n as f64),
            &mut out,
        );
    }
    if !closes {
        keep_node(&mut out, v.nodes[v.nodes.len() - 1]);
    }
    out
}

/// Push the points of a piece starting at vedge node `a` at the increasing values `at` of
/// `cum` (cumulative over the piece's sub-intervals, `k` per mesh edge).
#[allow(clippy::too_many_arguments)]
fn place_at(
    p: &Partitioned,
    pos: &[DVec3],
    v: &VEdge,
    a: usize,
    k: usize,
    cum: &[f64],
    at: impl Iterator<Item = f64>,
    out: &mut EdgeDiscretization,
) {
    let mut j = 0usize; // sub-interval index
    let subs = cum.len() - 1;
    for c in at {
        while j + 1 < subs && cum[j + 1] <= c {
            j += 1;
        }
        let w = cum[j + 1] - cum[j];
        let frac = if w > 0.0 {
            ((c - cum[j]) / w).clamp(0.0, 1.0)
        } else {
            0.5
        };
        let i = a + j / k; // node index of the mesh edge's start along the vedge
        let s = ((j % k) as f64 + frac) / k as f64;
        let e = v.edges[i];
        let [e0, e1] = p.mesh.edges[e as usize];
        let t = if e0 == v.nodes[i] { s } else { 1.0 - s };
        out.points.push(EdgePoint::OnEdge { edge: e, t });
        out.pos.push(pos[e0.idx()].lerp(pos[e1.idx()], t));
    }
}

/// Discretize every virtual edge of `p` (see the module docs): one [`EdgeDiscretization`] per
/// `p.partition.vedges` entry, in order. `input` is what `p` was partitioned from (positions,
/// frozen and hard flags); `size(x)` is the target edge length at 3D point `x` (model units).
/// Sequential (the size field need not be `Sync`), so the result does not depend on threads.
pub fn discretize(
    input: &PartitionInput,
    p: &Partitioned,
    size: &dyn Fn(DVec3) -> f64,
    o: &DiscretizeOptions,
) -> Vec<EdgeDiscretization> {
    discretize_refined(input, p, size, o, &[])
}

/// [`discretize`] with a segment multiplier per virtual edge (missing entries are 1).
fn discretize_refined(
    input: &PartitionInput,
    p: &Partitioned,
    size: &dyn Fn(DVec3) -> f64,
    o: &DiscretizeOptions,
    refine: &[u32],
) -> Vec<EdgeDiscretization> {
    let vedges = &p.partition.vedges;
    let mut plans: Vec<Plan> = vedges
        .iter()
        .enumerate()
        .map(|(i, v)| plan_edge(input, p, v, size, o, refine.get(i).copied().unwrap_or(1)))
        .collect();
    // Every loop at least MIN_LOOP_SEGMENTS segments: bump its most under-resolved edge.
    let max = o.max_segments.max(1);
    for l in &p.partition.loops {
        for _ in 0..MIN_LOOP_SEGMENTS {
            let total: u64 = l
                .vedges
                .iter()
                .filter_map(|&(ve, _)| {
                    Some(plans.get(ve as usize)?.segments(vedges.get(ve as usize)?))
                })
                .sum();
            if total >= MIN_LOOP_SEGMENTS as u64 {
                break;
            }
            let best = l
                .vedges
                .iter()
                .map(|&(ve, _)| ve as usize)
                .filter(|&ve| {
                    plans
                        .get(ve)
                        .and_then(|pl| pl.pieces.as_ref())
                        .is_some_and(|ps| ps.iter().any(|x| x.n < max))
                })
                .max_by(|&a, &b| {
                    let r = |ve: usize| {
                        plans[ve].pieces.as_ref().map_or(0.0, |ps| {
                            ps.iter().map(Piece::per_segment).fold(0.0, f64::max)
                        })
                    };
                    r(a).total_cmp(&r(b)).then(b.cmp(&a))
                });
            match best {
                Some(ve) => {
                    plans[ve].bump(max);
                }
                None => break,
            }
        }
    }
    let pos = &input.view.positions;
    let part = &p.partition;
    // the four-sided faces do not depend on the counts: found once for both matchings
    let four = if o.match_sides || o.stagger_sides {
        four_sided_faces(vedges, &part.loops, &part.faces, pos)
    } else {
        Vec::new()
    };
    let strips = frozen_strips(vedges, &part.faces, &four, pos);
    // the count matching runs for both (see `DiscretizeOptions::match_sides`)
    let match_all = |plans: &mut [Plan]| match_sides(plans, vedges, &four, &strips, max);
    let even_all = |plans: &mut [Plan]| {
        if o.even_faces {
            even_faces(
                plans,
                vedges,
                &p.partition.loops,
                p.partition.faces.len(),
                max,
                o.even_doubled,
            );
        }
    };
    match_all(&mut plans);
    even_all(&mut plans);
    // the parity bumps may have touched a side: match again (a matched face is even)
    match_all(&mut plans);
    // but a match flips the parity of the four-sided face across the bumped edge, which may
    // not match in turn (gain limit, an edge it cannot bump): parity once more, a no-op where
    // every face is even (W1000 quad-only at 1×: faces 111 and 150 kept one triangle each)
    even_all(&mut plans);
    if o.match_sides {
        profile_sides(&mut plans, vedges, &four, pos);
    }
    let k = o.samples_per_edge.max(1) as usize;
    if o.stagger_sides {
        stagger_sides(&mut plans, p, &four, pos, k, refine);
    }
    vedges
        .iter()
        .zip(plans)
        .map(|(v, plan)| place(p, &input.view.positions, v, plan, k))
        .collect()
}

/// A junction of two virtual edges along a loop is a corner of the face's sides
/// (`match_sides`) where the loop turns by more than this, in degrees (interior angle below
/// 150°, as [`crate::systems::quad::MAPPED_CORNER_DEG`]).
pub const SIDE_CORNER_TURN_DEG: f64 = 30.0;

/// Rounds of `match_sides` over all faces (a bump on one face's side changes its neighbour's).
pub const MATCH_SIDES_ROUNDS: usize = 4;

/// Most segments `match_sides` adds to a side, as a part of its opposite side's count (more
/// would refine the neighbours far beyond the size field; such a face is no rectangle anyway).
/// Measured on the shared decks at 0.1, 0.2 and 0.35: 0.35 refined wingbox's fold line past
/// the sweep's fold-count bound at 0.5×; 0.2 maps the most faces within it.
pub const MATCH_SIDES_MAX_GAIN: f64 = 0.2;

/// Each four-sided face with its four sides, runs of virtual edges from one corner to the next.
type FourSided = Vec<(u32, Vec<Vec<u32>>, Vec<Vec<bool>>)>;

/// **Side matching** for mapped quads (`four_sided_faces` finds the faces, once; `match_sides`
/// matches their counts, before and after the parity step): a face with one loop, no hard point and
/// no interior constraint, whose virtual edges meet at exactly four corners
/// ([`SIDE_CORNER_TURN_DEG`], judged on the 3D directions of the mesh edges at each junction) and
/// none of whose edges turns by more than that inside it or from end to end, has four sides; where
/// two opposite sides have different segment counts, the smaller takes segments where its integral
/// per segment is largest, up to [`MATCH_SIDES_MAX_GAIN`], until they are equal; when the smaller
/// side has no edge that can take one (it is frozen, or its edges also bound faces that are not
/// four-sided), the larger side's resampled edges give segments back instead, where the integral
/// per segment stays smallest (any resampled edge, whatever its other face: fewer segments keep
/// that face within the size field), within the same limit (wingbox by part at 1×: fold lines
/// graded to 36 segments beside a frozen side of 32, as the size field grades from the flange's
/// 1-segment ends). The limit does not hold for a pair of sides one of which is all frozen and
/// spaced wider than the face is across (`frozen_strips`: area over the pair's mean length): no
/// grading fits between that side and its opposite, whose count the size field took from the fine
/// short ends, so the face can only be the frozen side's row (car6 by part at 1×: box-section rails
/// 85 wide between frozen nodes 470 apart and a fold line at 26 segments were jumbles with 470
/// triangles in all, quad scaled Jacobian 0.172 / 0.872; matched, 78 triangles and 0.292 / 0.895,
/// all-quad mean 0.773 → 0.867). The face across such an edge takes the coarse spacing too (car6's
/// web beside a rail's flange, whose hard nodes pin it at the input's spacing anyway; giving back
/// only on edges whose faces are all four-sided left 128 triangles and 0.213 / 0.882). Only edges
/// whose faces are all such faces take segments, so a face that is not four-sided keeps the
/// boundary the size field gave it (measured: bumping the edges of faces that the mapped mesh then
/// refuses, five corners in UV, lowered their minima, W1000 0.415 → 0.291 at 0.5×). Frozen edges
/// never change. [`MATCH_SIDES_ROUNDS`] rounds in face order: deterministic.
fn four_sided_faces(
    vedges: &[VEdge],
    loops: &[NodeLoop],
    faces: &[VFace],
    pos: &[DVec3],
) -> FourSided {
    let mut per_face: FxHashMap<u32, u32> = FxHashMap::default();
    for l in loops {
        *per_face.entry(l.face).or_default() += 1;
    }
    let dir = |v: &VEdge, at_end: bool| -> Option<DVec3> {
        let n = v.nodes.len();
        if n < 2 {
            return None;
        }
        let (a, b) = if at_end {
            (v.nodes[n - 2], v.nodes[n - 1])
        } else {
            (v.nodes[0], v.nodes[1])
        };
        let d = *pos.get(b.idx())? - *pos.get(a.idx())?;
        (d.length_squared() > 0.0).then(|| d.normalize())
    };
    let limit = SIDE_CORNER_TURN_DEG.to_radians();
    // an edge whose polyline turns by more than the limit at a node inside it has a corner of
    // its own
    let bends = |v: &VEdge| {
        v.nodes.windows(3).any(|w| {
            let (Some(a), Some(b), Some(c)) = (
                pos.get(w[0].idx()),
                pos.get(w[1].idx()),
                pos.get(w[2].idx()),
            ) else {
                return true;
            };
            (*b - *a).angle_between(*c - *b) > limit
        }) || match (dir(v, false), dir(v, true)) {
            // or turns by more than it from end to end (a curved side, or corners spread
            // over several nodes, which the discretized loop shows as one)
            (Some(a), Some(b)) => a.angle_between(b) > limit,
            _ => true,
        }
    };
    // each four-sided face's sides (runs of its edges from one corner to the next)
    let mut four: FourSided = Vec::new();
    for l in loops {
        if per_face.get(&l.face) != Some(&1)
            || l.vedges.len() < 4
            || faces
                .get(l.face as usize)
                .is_none_or(|f| !f.hard_points.is_empty() || !f.interior_edges.is_empty())
        {
            continue;
        }
        let k = l.vedges.len();
        let mut ok = true;
        let mut corner = vec![false; k]; // corner at the start of edge i
        for i in 0..k {
            let (pe, pf) = l.vedges[(i + k - 1) % k];
            let (ce, cf) = l.vedges[i];
            let (Some(pv), Some(cv)) = (vedges.get(pe as usize), vedges.get(ce as usize)) else {
                ok = false;
                break;
            };
            if pv.closed || cv.closed || cv.interior || bends(cv) {
                ok = false;
                break;
            }
            // arriving along the previous edge, leaving along this one
            let arrive = dir(pv, pf).map(|d| if pf { d } else { -d });
            let leave = dir(cv, !cf).map(|d| if cf { d } else { -d });
            let (Some(a), Some(b)) = (arrive, leave) else {
                ok = false;
                break;
            };
            corner[i] = a.angle_between(b) > limit;
        }
        if !ok || corner.iter().filter(|&&c| c).count() != 4 {
            continue;
        }
        let first = corner.iter().position(|&c| c).unwrap_or(0);
        let mut sides: Vec<Vec<u32>> = Vec::with_capacity(4);
        let mut fwd: Vec<Vec<bool>> = Vec::with_capacity(4);
        for j in 0..k {
            let i = (first + j) % k;
            if corner[i] {
                sides.push(Vec::new());
                fwd.push(Vec::new());
            }
            if let (Some(s), Some(d)) = (sides.last_mut(), fwd.last_mut()) {
                s.push(l.vedges[i].0);
                d.push(l.vedges[i].1);
            }
        }
        // an edge on two sides of the face (a seam) makes no rectangle
        let mut all: Vec<u32> = sides.iter().flatten().copied().collect();
        all.sort_unstable();
        if all.windows(2).any(|w| w[0] == w[1]) {
            continue;
        }
        four.push((l.face, sides, fwd));
    }
    four
}

/// Per four-sided face (as in `four`), per pair of opposite sides ((0, 2), (1, 3)): whether one
/// of the two is all frozen and spaced wider than the face is across (`match_sides` matches such
/// a pair whatever the gain).
fn frozen_strips(
    vedges: &[VEdge],
    faces: &[VFace],
    four: &FourSided,
    pos: &[DVec3],
) -> Vec<[bool; 2]> {
    let length = |e: u32| polyline_length(pos, &vedges[e as usize].nodes);
    four.iter()
        .map(|(face, sides, _)| {
            let area = faces.get(*face as usize).map_or(f64::NAN, |f| f.area);
            let len: Vec<f64> = sides
                .iter()
                .map(|s| s.iter().map(|&e| length(e)).sum())
                .collect();
            let frozen_spacing = |s: usize| -> Option<f64> {
                let all = sides[s]
                    .iter()
                    .all(|&e| vedges[e as usize].class == EdgeClass::Frozen);
                let n: usize = sides[s]
                    .iter()
                    .map(|&e| vedges[e as usize].edges.len())
                    .sum();
                (all && n > 0).then(|| len[s] / n as f64)
            };
            [(0, 2), (1, 3)].map(|(a, b)| {
                let width = area / (0.5 * (len[a] + len[b]));
                let spacing = frozen_spacing(a)
                    .into_iter()
                    .chain(frozen_spacing(b))
                    .fold(f64::NAN, f64::max);
                width > 0.0 && width < spacing
            })
        })
        .collect()
}

/// Match the opposite sides' segment counts of the faces `four_sided_faces` found (see its
/// docs): segments are added only on edges whose faces are all four-sided, given back on any
/// resampled edge, within the gain limit unless `strips` says the pair is a frozen strip.
fn match_sides(
    plans: &mut [Plan],
    vedges: &[VEdge],
    four: &FourSided,
    strips: &[[bool; 2]],
    max: u32,
) {
    // only edges whose faces are all four-sided take segments: the other faces' boundaries stay
    // as the size field made them
    let four_faces: rustc_hash::FxHashSet<u32> = four.iter().map(|(f, _, _)| *f).collect();
    let bumpable = |e: u32| {
        vedges[e as usize].class != EdgeClass::Frozen
            && vedges[e as usize]
                .faces
                .iter()
                .all(|f| four_faces.contains(f))
    };
    let count = |plans: &[Plan], s: &[u32]| -> u64 {
        s.iter()
            .map(|&e| plans[e as usize].segments(&vedges[e as usize]))
            .sum()
    };
    for _ in 0..MATCH_SIDES_ROUNDS {
        let mut changed = false;
        for ((_, sides, _), strip) in four.iter().zip(strips) {
            for (pair, (a, b)) in [(0, 2), (1, 3)].into_iter().enumerate() {
                let (na, nb) = (count(plans, &sides[a]), count(plans, &sides[b]));
                if na == nb {
                    continue;
                }
                let lo = if na < nb { a } else { b };
                let (nlo, nhi) = (na.min(nb), na.max(nb));
                // beyond the gain limit only in a frozen strip
                if (nhi - nlo) as f64 > MATCH_SIDES_MAX_GAIN * nhi as f64 && !strip[pair] {
                    continue;
                }
                // the smaller side cannot take segments (frozen, or shared with a face that is
                // not four-sided): the larger gives them back where it can
                let lo_takes = sides[lo].iter().any(|&e| {
                    bumpable(e)
                        && plans[e as usize]
                            .pieces
                            .as_ref()
                            .is_some_and(|ps| ps.iter().any(|x| x.n < max))
                });
                if !lo_takes {
                    let hi = if lo == a { b } else { a };
                    for _ in nlo..nhi {
                        // the resampled edge whose integral per segment stays smallest
                        let best = sides[hi]
                            .iter()
                            .copied()
                            .filter(|&e| vedges[e as usize].class != EdgeClass::Frozen)
                            .filter_map(|e| Some((e, plans[e as usize].unbump_target()?.1)))
                            .min_by(|x, y| x.1.total_cmp(&y.1).then(x.0.cmp(&y.0)))
                            .map(|(e, _)| e);
                        match best {
                            Some(e) if plans[e as usize].unbump() => changed = true,
                            _ => break,
                        }
                    }
                    continue;
                }
                for _ in nlo..nhi {
                    // the side's edge with the largest integral per segment
                    let best = sides[lo]
                        .iter()
                        .copied()
                        .filter(|&e| {
                            plans[e as usize]
                                .pieces
                                .as_ref()
                                .is_some_and(|ps| ps.iter().any(|x| x.n < max))
                                && bumpable(e)
                        })
                        .max_by(|&x, &y| {
                            let r = |e: u32| {
                                plans[e as usize].pieces.as_ref().map_or(0.0, |ps| {
                                    ps.iter().map(Piece::per_segment).fold(0.0, f64::max)
                                })
                            };
                            r(x).total_cmp(&r(y)).then(y.cmp(&x))
                        });
                    match best {
                        Some(e) if plans[e as usize].bump(max) => changed = true,
                        _ => break,
                    }
                }
            }
        }
        if !changed {
            break;
        }
    }
}

/// **Spacing from a frozen side**: in a four-sided face whose side is frozen and whose opposite
/// side is one resampled virtual edge with the same segment count, the resampled points go
/// where the frozen nodes are, side for side (the same fractions of arc length, measured from
/// the corners that face each other), not at equal integrals of 1/size: the frozen spacing is
/// what the face must match, and the grading the size field adds near the side's ends would
/// slant the rows (wingbox by part at 1×: flanges one element wide between a frozen part
/// boundary and a fold line got 36 segments on the fold beside 32 frozen ones, and kept 4
/// triangles each). The edge's own kept nodes (a hard node, a junction) stay: each takes the
/// frozen node nearest it, and each piece between them gets the segments between those frozen
/// nodes (the edge's total is unchanged, so no face's parity changes); when two kept nodes
/// would take the same frozen node the edge keeps its spacing. The first face in order that
/// asks for an edge gives it its spacing. Deterministic.
fn profile_sides(plans: &mut [Plan], vedges: &[VEdge], four: &FourSided, pos: &[DVec3]) {
    for (_, sides, fwd) in four {
        for (a, b) in [(0, 2), (1, 3), (2, 0), (3, 1)] {
            // side `a` frozen, side `b` one resampled vedge
            if !sides[a]
                .iter()
                .all(|&e| vedges[e as usize].class == EdgeClass::Frozen)
            {
                continue;
            }
            let [e] = sides[b][..] else {
                continue;
            };
            let v = &vedges[e as usize];
            let plan = &plans[e as usize];
            let Some(pieces) = plan.pieces.as_deref() else {
                continue;
            };
            if plan.profile.is_some() {
                continue;
            }
            // the frozen side's nodes in loop order
            let mut nodes: Vec<NodeIdx> = Vec::new();
            for (&fe, &f) in sides[a].iter().zip(&fwd[a]) {
                let ns = &vedges[fe as usize].nodes;
                for k in 0..ns.len() {
                    let n = if f { ns[k] } else { ns[ns.len() - 1 - k] };
                    if nodes.last() != Some(&n) {
                        nodes.push(n);
                    }
                }
            }
            let n: u32 = pieces.iter().map(|x| x.n).sum();
            let n = n as usize;
            if nodes.len() != n + 1 {
                continue;
            }
            let Some(t) = arc_fractions(pos, &nodes) else {
                continue;
            };
            let u = facing_fractions(&t, !fwd[b][0]);
            // the vedge's kept nodes (piece ends) at their arc fractions, each taking the
            // frozen node nearest it; every piece then gets the segments between its ends'
            // frozen nodes (the total is unchanged), its inner points those nodes' fractions
            let Some(w) = arc_fractions(pos, &v.nodes) else {
                continue;
            };
            let mut ends: Vec<usize> = vec![0];
            for pc in &pieces[1..] {
                let x = w[pc.a];
                let i = (0..=n)
                    .min_by(|&i, &j| (u[i] - x).abs().total_cmp(&(u[j] - x).abs()))
                    .unwrap_or(0);
                ends.push(i);
            }
            ends.push(n);
            if ends.windows(2).any(|p| p[1] <= p[0]) {
                continue;
            }
            let mut prof = Vec::with_capacity(pieces.len());
            for (k, pc) in pieces.iter().enumerate() {
                let (i0, i1) = (ends[k], ends[k + 1]);
                let (x0, x1) = (
                    w[pc.a],
                    if k + 1 < pieces.len() {
                        w[pieces[k + 1].a]
                    } else {
                        1.0
                    },
                );
                let (u0, u1) = (u[i0], u[i1]);
                // the frozen fractions of this stretch mapped onto the piece, as fractions of it
                let f: Vec<f64> = (i0 + 1..i1).map(|i| (u[i] - u0) / (u1 - u0)).collect();
                if x1 <= x0 || u1 <= u0 || f.iter().any(|&y| !(y > 0.0 && y < 1.0)) {
                    prof.clear();
                    break;
                }
                prof.push(f);
            }
            if prof.len() == pieces.len() {
                let pl = &mut plans[e as usize];
                if let Some(ps) = pl.pieces.as_mut() {
                    for (k, pc) in ps.iter_mut().enumerate() {
                        pc.n = (ends[k + 1] - ends[k]) as u32;
                    }
                }
                pl.profile = Some(prof);
            }
        }
    }
}

/// Where the points of a face's side, at arc fractions `t` (0 to 1 in loop order), fall along
/// the opposite side's virtual edge, as fractions of it from its start: that side runs the other
/// way round the loop, so its point `j` (from its corner in loop order) faces point `n − j`;
/// along the edge from its start, point `i` faces `t_i` when the loop walks the edge backwards
/// (`back`), else `1 − t_(n−i)`. Increasing either way.
fn facing_fractions(t: &[f64], back: bool) -> Vec<f64> {
    let n = t.len().saturating_sub(1);
    (0..t.len())
        .map(|i| if back { t[i] } else { 1.0 - t[n - i] })
        .collect()
}

/// Largest ratio of the two long sides' lengths of a strip that `stagger_sides` staggers.
pub const STAGGER_LENGTH_RATIO: f64 = 1.25;

/// **Staggered strip sides** for triangles: in a four-sided face whose opposite sides `a` and
/// `b` are about as long (within [`STAGGER_LENGTH_RATIO`]), at least twice as long as the face
/// is wide, and spaced wider than that width (one row of triangles across, no interior point),
/// where side `b` is one resampled virtual edge without kept nodes inside, `b`'s points go
/// halfway between the points of `a` as they face it (the same arc-length fractions, measured
/// from the corners that face each other): `n` segments on `a` give `b` `n + 1`, half ones at
/// its ends. Both sides sampled alone fall opposite each other where their lengths and sizes
/// agree, and the strip is a row of right-angled pairs (wingbox by part at 2×: flanges one
/// wide beside a frozen side spaced 3, scaled Jacobian 0.37, where the staggered row holds
/// isosceles triangles of 0.64). The width is the face's area over its sides' mean length. A
/// side used as `a` (its points final) is never staggered later, and an edge is staggered once:
/// so a junction between two strips is staggered against both or is the reference of both. An
/// edge the crossing refinement of [`discretize_faces`] doubled is not staggered (its count
/// would undo the refinement). Faces in order, then the pairs (0, 2), (1, 3), (2, 0), (3, 1): deterministic.
fn stagger_sides(
    plans: &mut [Plan],
    p: &Partitioned,
    four: &FourSided,
    pos: &[DVec3],
    k: usize,
    refine: &[u32],
) {
    let vedges = &p.partition.vedges;
    let mut done = vec![false; vedges.len()];
    for (face, sides, fwd) in four {
        let Some(vf) = p.partition.faces.get(*face as usize) else {
            continue;
        };
        for (a, b) in [(0, 2), (1, 3), (2, 0), (3, 1)] {
            let [e] = sides[b][..] else {
                continue;
            };
            let eu = e as usize;
            let v = &vedges[eu];
            if done[eu] || v.class == EdgeClass::Frozen || plans[eu].profile.is_some() {
                continue;
            }
            // an edge refined because its chords crossed another loop keeps its refinement
            if plans[eu].pieces.is_none() || refine.get(eu).is_some_and(|&r| r != 1) {
                continue;
            }
            // side a's points (as they will be placed) in loop order
            let mut pts: Vec<DVec3> = Vec::new();
            for (&fe, &f) in sides[a].iter().zip(&fwd[a]) {
                // a side's edges are never closed, so this holds both end nodes
                let mut q = place(p, pos, &vedges[fe as usize], plans[fe as usize].clone(), k).pos;
                if !f {
                    q.reverse();
                }
                for x in q {
                    if pts.last() != Some(&x) {
                        pts.push(x);
                    }
                }
            }
            let n = pts.len().saturating_sub(1);
            if n < 2 || pts.iter().any(|x| !x.is_finite()) {
                continue;
            }
            let mut t = vec![0.0f64; n + 1];
            for i in 1..=n {
                t[i] = t[i - 1] + pts[i - 1].distance(pts[i]);
            }
            let la = t[n];
            let lb = polyline_length(pos, &v.nodes);
            let width = vf.area / (0.5 * (la + lb));
            let spacing = la / n as f64;
            let ratio = la.max(lb) / la.min(lb);
            if !(la > 0.0
                && ratio <= STAGGER_LENGTH_RATIO
                && width > 0.0
                && width < spacing
                && la.min(lb) >= 2.0 * width)
            {
                continue;
            }
            t.iter_mut().for_each(|x| *x /= la);
            let u = facing_fractions(&t, !fwd[b][0]);
            // the midpoints between a's points as b's points, piece by piece between b's kept
            // nodes; none nearer a kept node than a quarter of a's mean spacing
            let Some(wb) = arc_fractions(pos, &v.nodes) else {
                continue;
            };
            let Some(pieces) = plans[eu].pieces.as_ref() else {
                continue;
            };
            let margin = 0.25 / n as f64;
            let mids: Vec<f64> = u.windows(2).map(|x| 0.5 * (x[0] + x[1])).collect();
            let mut prof = Vec::with_capacity(pieces.len());
            for (j, pc) in pieces.iter().enumerate() {
                let x0 = wb[pc.a];
                let x1 = pieces.get(j + 1).map_or(1.0, |q| wb[q.a]);
                if x1 <= x0 {
                    prof.clear();
                    break;
                }
                let f: Vec<f64> = mids
                    .iter()
                    .filter(|&&y| y > x0 + margin && y < x1 - margin)
                    .map(|&y| (y - x0) / (x1 - x0))
                    .collect();
                prof.push(f);
            }
            if prof.len() != pieces.len()
                || prof.iter().any(|f| {
                    f.windows(2).any(|x| x[1] <= x[0]) || f.iter().any(|&y| !(y > 0.0 && y < 1.0))
                })
            {
                continue;
            }
            let pl = &mut plans[eu];
            if let Some(ps) = pl.pieces.as_mut() {
                for (pc, f) in ps.iter_mut().zip(&prof) {
                    pc.n = f.len() as u32 + 1;
                }
            }
            pl.profile = Some(prof);
            done[eu] = true;
            for &fe in &sides[a] {
                done[fe as usize] = true;
            }
        }
    }
}

/// 3D length of the polyline through `nodes` (NaN when a position is missing).
fn polyline_length(pos: &[DVec3], nodes: &[NodeIdx]) -> f64 {
    nodes
        .windows(2)
        .map(|x| match (pos.get(x[0].idx()), pos.get(x[1].idx())) {
            (Some(a), Some(b)) => a.distance(*b),
            _ => f64::NAN,
        })
        .sum()
}

/// Cumulative 3D arc length along `nodes` as fractions of the whole (0 first, 1 last); `None`
/// for a missing position or a zero or non-finite length.
fn arc_fractions(pos: &[DVec3], nodes: &[NodeIdx]) -> Option<Vec<f64>> {
    let mut t = vec![0.0f64; nodes.len()];
    for i in 1..nodes.len() {
        t[i] = t[i - 1]
            + pos
                .get(nodes[i - 1].idx())?
                .distance(*pos.get(nodes[i].idx())?);
    }
    let total = *t.last()?;
    if !(total > 0.0 && total.is_finite()) {
        return None;
    }
    t.iter_mut().for_each(|x| *x /= total);
    Some(t)
}

/// **Parity** for quads: a face whose loops have an odd number of segments in all has an odd
/// number of triangles, so one of them cannot pair. Adding a segment to a resampled (not frozen)
/// virtual edge flips the parity of the faces on its two sides, or of its one face for a free
/// edge. Over the graph of faces joined by such edges (a free edge joins its face to a common
/// *ground*), a spanning forest is grown breadth-first from the ground and then from each face
/// still unreached (in face order); leaves first, every odd face takes one more segment on the
/// edge to its parent, which passes the odd parity up. So every face of a tree that reaches the
/// ground ends even, and a tree without ground ends with at most its root odd (its frozen edges
/// fix an odd total: quad mode keeps one triangle there). With `doubled`
/// ([`DiscretizeOptions::even_doubled`]), faces with the same virtual edges (the two copies of a
/// doubled skin, whose shared edges are non-manifold with four faces) have the same parity and
/// are one node, so such an edge joins two nodes like a manifold one. An
/// edge that a face uses twice (a seam) or whose faces fall in three or more nodes is not used.
/// Deterministic.
fn even_faces(
    plans: &mut [Plan],
    vedges: &[VEdge],
    loops: &[NodeLoop],
    nfaces: usize,
    max: u32,
    doubled: bool,
) {
    let ground = nfaces;
    // faces with the same virtual edges (a doubled skin's two copies) always have the same
    // parity: one node of the forest, its first face
    let mut edges_of: Vec<Vec<u32>> = vec![Vec::new(); nfaces];
    for l in loops {
        if let Some(e) = edges_of.get_mut(l.face as usize) {
            e.extend(l.vedges.iter().map(|&(ve, _)| ve));
        }
    }
    let mut class = vec![0u32; nfaces + 1];
    class[ground] = ground as u32;
    let mut first: FxHashMap<Vec<u32>, u32> = FxHashMap::default();
    for (f, e) in edges_of.iter_mut().enumerate() {
        e.sort_unstable();
        class[f] = if doubled {
            *first.entry(std::mem::take(e)).or_insert(f as u32)
        } else {
            f as u32
        };
    }
    let mut odd = vec![false; nfaces + 1];
    // occurrences of each virtual edge per face
    let mut uses: FxHashMap<(u32, u32), u32> = FxHashMap::default();
    for l in loops {
        for &(ve, _) in &l.vedges {
            if let (Some(pl), Some(v)) = (plans.get(ve as usize), vedges.get(ve as usize)) {
                if (l.face as usize) < nfaces
                    && class[l.face as usize] == l.face
                    && pl.segments(v) % 2 == 1
                {
                    odd[l.face as usize] ^= true;
                }
            }
            *uses.entry((ve, l.face)).or_default() += 1;
        }
    }
    // usable edges: (vedge, class a, class b or ground)
    let mut adj: Vec<Vec<(u32, u32)>> = vec![Vec::new(); nfaces + 1];
    for (ve, v) in vedges.iter().enumerate() {
        let resampled = plans[ve]
            .pieces
            .as_ref()
            .is_some_and(|ps| ps.iter().any(|x| x.n < max));
        if !resampled || v.class == EdgeClass::Frozen || v.interior {
            continue;
        }
        if v.faces.is_empty()
            || v.faces
                .iter()
                .any(|&f| f as usize >= nfaces || uses.get(&(ve as u32, f)).copied() != Some(1))
        {
            continue;
        }
        // the classes on it, each once (every face of a class has the edge once)
        let mut cs: SmallVec<[u32; 4]> = v.faces.iter().map(|&f| class[f as usize]).collect();
        cs.sort_unstable();
        cs.dedup();
        let (a, b) = match cs.as_slice() {
            [a] => (*a, ground as u32),
            [a, b] => (*a, *b),
            _ => continue,
        };
        adj[a as usize].push((ve as u32, b));
        adj[b as usize].push((ve as u32, a));
    }
    let mut parent: Vec<Option<(u32, u32)>> = vec![None; nfaces + 1]; // (vedge, parent)
    let mut seen = vec![false; nfaces + 1];
    let mut order: Vec<u32> = Vec::with_capacity(nfaces + 1);
    for root in std::iter::once(ground).chain(0..nfaces) {
        if seen[root] || class[root] as usize != root {
            continue;
        }
        seen[root] = true;
        let start = order.len();
        order.push(root as u32);
        let mut i = start;
        while i < order.len() {
            let x = order[i] as usize;
            i += 1;
            for &(ve, y) in &adj[x] {
                if !seen[y as usize] {
                    seen[y as usize] = true;
                    parent[y as usize] = Some((ve, x as u32));
                    order.push(y);
                }
            }
        }
    }
    for &x in order.iter().rev() {
        let x = x as usize;
        if x == ground || !odd[x] {
            continue;
        }
        let Some((ve, up)) = parent[x] else { continue };
        if plans[ve as usize].bump(max) {
            odd[x] = false;
            odd[up as usize] ^= true;
        }
    }
}

/// The discretization of a patch with every face's 2D boundary ([`discretize_faces`]).
#[derive(Clone, Debug, Default)]
pub struct Discretized {
    /// One per virtual edge, as [`discretize`] gives (after the refinement rounds).
    pub edges: Vec<EdgeDiscretization>,
    /// One per face: its boundary, or why it has none (the face must then be left as it is).
    pub faces: Vec<Result<FaceBoundary2d, DiscretizeError>>,
    /// Segment multiplier per virtual edge (1 = what the size field asks; 2, 4... after the
    /// refinement rounds doubled it; [`KEEP_NODES`] when it keeps its original nodes).
    pub refine: Vec<u32>,
    /// Refinement rounds that changed something (at most `max_refine_rounds + 1`).
    pub rounds: u32,
}

/// Discretize the virtual edges of `p` and build every face's boundary in its domain `uvs[face]`
/// (from [`crate::systems::domains::flatten_patch`]). When segments of a face cross in UV
/// (coarse chords of two close loops, say), the virtual edges involved get twice their segments
/// and everything is built again, at most [`DiscretizeOptions::max_refine_rounds`] times. Edges
/// still involved after that keep their original nodes ([`KEEP_NODES`]) in one last round; the
/// faces still failing keep their error. An edge shared by two faces is refined for both, so
/// they still conform. A face whose flattening is not injective gets
/// [`DiscretizeError::NotInjective`] and refines nothing.
pub fn discretize_faces(
    input: &PartitionInput,
    p: &Partitioned,
    uvs: &[FaceUv],
    size: &dyn Fn(DVec3) -> f64,
    o: &DiscretizeOptions,
) -> Discretized {
    let nv = p.partition.vedges.len();
    let mut refine = vec![1u32; nv];
    let mut rounds = 0;
    loop {
        let edges = discretize_refined(input, p, size, o, &refine);
        let faces: Vec<Result<FaceBoundary2d, DiscretizeError>> = (0..p.partition.faces.len())
            .map(|f| match uvs.get(f) {
                Some(uv) if uv.report.injective => face_boundary(f, p, uv, &edges),
                Some(_) => Err(DiscretizeError::NotInjective { face: f }),
                None => Err(DiscretizeError::UvMismatch {
                    face: f,
                    tris: 0,
                    facets: p.partition.faces[f].facets.len(),
                }),
            })
            .collect();
        let mut changed = false;
        if rounds <= o.max_refine_rounds {
            let mut bump: Vec<u32> = faces
                .iter()
                .filter_map(|r| match r {
                    Err(DiscretizeError::LoopNotSimple { vedges, .. })
                    | Err(DiscretizeError::LoopsCross { vedges, .. })
                    | Err(DiscretizeError::ConstraintCrosses { vedges, .. }) => Some(vedges),
                    _ => None,
                })
                .flatten()
                .copied()
                .filter(|&ve| {
                    p.partition
                        .vedges
                        .get(ve as usize)
                        .is_some_and(|v| v.class != EdgeClass::Frozen)
                })
                .collect();
            bump.sort_unstable();
            bump.dedup();
            let last = rounds == o.max_refine_rounds;
            for ve in bump {
                let r = &mut refine[ve as usize];
                if *r == KEEP_NODES {
                    continue;
                }
                *r = if last || *r >= o.max_segments {
                    KEEP_NODES
                } else {
                    r.saturating_mul(2)
                };
                changed = true;
            }
        }
        if !changed {
            return Discretized {
                edges,
                faces,
                refine,
                rounds,
            };
        }
        rounds += 1;
    }
}

// ---------------------------------------------------------------------------------------------
// Face boundary

/// Dedupe key of a face point: a node by its local vertex, a new point by edge point and facet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
enum Key {
    Local(u32),
    Edge(u32, u32, u32),
}

struct Builder<'a> {
    face: usize,
    p: &'a Partitioned,
    uv: &'a FaceUv,
    out: FaceBoundary2d,
    index: FxHashMap<Key, u32>,
}

impl Builder<'_> {
    /// Local triangle of facet `f` (must be a facet of the face).
    fn local_tri(&self, f: u32, loop_id: u32) -> Result<[u32; 3], DiscretizeError> {
        let vf = &self.p.partition.faces[self.face];
        let li = vf
            .facets
            .binary_search(&f)
            .map_err(|_| DiscretizeError::Inconsistent {
                face: self.face,
                loop_id,
                detail: format!("facet {f} is not a facet of the face"),
            })?;
        self.uv
            .tris
            .get(li)
            .copied()
            .ok_or(DiscretizeError::UvMismatch {
                face: self.face,
                tris: self.uv.tris.len(),
                facets: vf.facets.len(),
            })
    }
    /// The local vertex of node `n` in facet `f`.
    fn local(&self, f: u32, n: NodeIdx, loop_id: u32) -> Result<u32, DiscretizeError> {
        let tri = self.local_tri(f, loop_id)?;
        tri.iter()
            .copied()
            .find(|&c| self.uv.nodes.get(c as usize) == Some(&n))
            .ok_or_else(|| DiscretizeError::Inconsistent {
                face: self.face,
                loop_id,
                detail: format!(
                    "the UV triangle of facet {f} has no vertex of node index {}",
                    n.0
                ),
            })
    }
    fn uv_of(&self, c: u32, loop_id: u32, r: PointRef) -> Result<DVec2, DiscretizeError> {
        match self.uv.uv.get(c as usize) {
            Some(q) if q.is_finite() => Ok(*q),
            _ => Err(DiscretizeError::NonFiniteUv {
                face: self.face,
                loop_id,
                point: r,
            }),
        }
    }
    fn add(&mut self, key: Key, r: PointRef, q: DVec2) -> u32 {
        if let Some(&i) = self.index.get(&key) {
            return i;
        }
        let i = self.out.points.len() as u32;
        self.out.points.push(q);
        self.out.refs.push(r);
        self.index.insert(key, i);
        i
    }
    /// Face points of the discretization `d` of virtual edge `ve`, in the vedge's order, where
    /// `half[j]` is the face's half-edge on `v.edges[j]`.
    fn edge_points(
        &mut self,
        ve: u32,
        v: &VEdge,
        d: &EdgeDiscretization,
        half: &[HalfEdge],
        loop_id: u32,
    ) -> Result<Vec<u32>, DiscretizeError> {
        let mesh = &self.p.mesh;
        let face = self.face;
        let incon = |detail: String| DiscretizeError::Inconsistent {
            face,
            loop_id,
            detail,
        };
        let k = v.edges.len();
        if k == 0 || half.len() != k || v.nodes.len() != k + 1 {
            return Err(incon(format!("virtual edge {ve} has no usable edges")));
        }
        let (mut node_from, mut edge_from) = (0usize, 0usize);
        let mut ids = Vec::with_capacity(d.points.len());
        for (idx, pt) in d.points.iter().enumerate() {
            match *pt {
                EdgePoint::Node(n) => {
                    let i = (node_from..v.nodes.len())
                        .find(|&i| v.nodes[i] == n)
                        .ok_or_else(|| {
                            incon(format!(
                                "point {idx} of virtual edge {ve} is node index {}, not on the edge \
                                 in order",
                                n.0
                            ))
                        })?;
                    node_from = i + 1;
                    edge_from = i;
                    let f = half[i.min(k - 1)] / 3;
                    let c = self.local(f, n, loop_id)?;
                    let r = PointRef::Node(n);
                    let q = self.uv_of(c, loop_id, r)?;
                    ids.push(self.add(Key::Local(c), r, q));
                }
                EdgePoint::OnEdge { edge, t } => {
                    let j = (edge_from..k)
                        .find(|&j| v.edges[j] == edge)
                        .ok_or_else(|| {
                            incon(format!(
                            "point {idx} of virtual edge {ve} is on mesh edge {edge}, not on the \
                             edge in order"
                        ))
                        })?;
                    node_from = j + 1;
                    edge_from = j;
                    let f = half[j] / 3;
                    let Some(&[e0, e1]) = mesh.edges.get(edge as usize) else {
                        return Err(incon(format!("mesh edge {edge} does not exist")));
                    };
                    let r = PointRef::EdgePoint {
                        vedge: ve,
                        index: idx as u32,
                    };
                    let (c0, c1) = (self.local(f, e0, loop_id)?, self.local(f, e1, loop_id)?);
                    let q = self
                        .uv_of(c0, loop_id, r)?
                        .lerp(self.uv_of(c1, loop_id, r)?, t);
                    if !q.is_finite() {
                        return Err(DiscretizeError::NonFiniteUv {
                            face: self.face,
                            loop_id,
                            point: r,
                        });
                    }
                    ids.push(self.add(Key::Edge(ve, idx as u32, f), r, q));
                }
            }
        }
        Ok(ids)
    }
}

#[inline]
fn mesh_edge_of(p: &Partitioned, h: HalfEdge) -> Option<u32> {
    p.mesh
        .facet_edges
        .get(h as usize / 3)
        .map(|fe| fe[h as usize % 3])
}

/// Build the 2D boundary of face `face` of `p` in its UV domain `uv` (from
/// [`crate::systems::domains::flatten_patch`]), from the edge discretizations of [`discretize`].
/// See the module docs for the mapping and the checks.
pub fn face_boundary(
    face: usize,
    p: &Partitioned,
    uv: &FaceUv,
    edges: &[EdgeDiscretization],
) -> Result<FaceBoundary2d, DiscretizeError> {
    let part = &p.partition;
    let Some(vf) = part.faces.get(face) else {
        return Err(DiscretizeError::NoFace {
            face,
            faces: part.faces.len(),
        });
    };
    if uv.tris.len() != vf.facets.len() || uv.tris.is_empty() {
        return Err(DiscretizeError::UvMismatch {
            face,
            tris: uv.tris.len(),
            facets: vf.facets.len(),
        });
    }
    if edges.len() != part.vedges.len() {
        return Err(DiscretizeError::EdgesMismatch {
            given: edges.len(),
            vedges: part.vedges.len(),
        });
    }
    let mut loop_vedges: Vec<Vec<u32>> = Vec::with_capacity(vf.loops.len());
    let mut b = Builder {
        face,
        p,
        uv,
        out: FaceBoundary2d::default(),
        index: FxHashMap::default(),
    };
    for &lid in &vf.loops {
        let incon = |detail: String| DiscretizeError::Inconsistent {
            face,
            loop_id: lid,
            detail,
        };
        let Some(l) = part.loops.get(lid as usize) else {
            return Err(incon(format!(
                "the loop does not exist (the partition has {})",
                part.loops.len()
            )));
        };
        let m = l.half.len();
        let Some(&(ve0, fwd0)) = l.vedges.first() else {
            return Err(incon("the loop has no virtual edge".into()));
        };
        let Some(v0) = part.vedges.get(ve0 as usize) else {
            return Err(incon(format!("virtual edge {ve0} does not exist")));
        };
        let (s0, e0) = if fwd0 {
            (v0.nodes.first(), v0.edges.first())
        } else {
            (v0.nodes.last(), v0.edges.last())
        };
        let start =
            (0..m).find(|&i| l.nodes.get(i) == s0 && mesh_edge_of(p, l.half[i]).as_ref() == e0);
        let Some(mut off) = start else {
            return Err(incon(format!(
                "no half-edge of the loop starts virtual edge {ve0}"
            )));
        };
        let mut ring: Vec<u32> = Vec::new();
        let mut ring_ve: Vec<u32> = Vec::new();
        let mut used = 0usize;
        for &(ve, fwd) in &l.vedges {
            let Some(v) = part.vedges.get(ve as usize) else {
                return Err(incon(format!("virtual edge {ve} does not exist")));
            };
            let k = v.edges.len();
            let mut half = vec![0 as HalfEdge; k];
            for s in 0..k {
                let h = l.half[(off + s) % m.max(1)];
                let j = if fwd { s } else { k - 1 - s };
                if mesh_edge_of(p, h) != Some(v.edges[j]) {
                    return Err(incon(format!(
                        "the loop's half-edges do not follow virtual edge {ve}"
                    )));
                }
                half[j] = h;
            }
            off += k;
            used += k;
            let ids = b.edge_points(ve, v, &edges[ve as usize], &half, lid)?;
            if ids.len() < 2 {
                return Err(incon(format!(
                    "virtual edge {ve} has {} discretization points (at least 2)",
                    ids.len()
                )));
            }
            let closes = v.nodes.first() == v.nodes.last();
            let n = ids.len();
            if fwd {
                let end = if closes { n } else { n.saturating_sub(1) };
                ring.extend_from_slice(&ids[..end]);
            } else if closes {
                ring.extend(ids.first());
                ring.extend(ids[1..].iter().rev());
            } else {
                ring.extend(ids[1..].iter().rev());
            }
            ring_ve.resize(ring.len(), ve);
        }
        if used != m {
            return Err(incon(format!(
                "its virtual edges have {used} mesh edges but the loop has {m}"
            )));
        }
        b.out.loops.push(ring);
        loop_vedges.push(ring_ve);
    }
    // Interior constraint edges.
    let mut inner: Vec<u32> = vf
        .interior_edges
        .iter()
        .filter_map(|&e| part.edge_vedge.get(e as usize).copied())
        .filter(|&ve| (ve as usize) < part.vedges.len())
        .collect();
    inner.sort_unstable();
    inner.dedup();
    let mut constraint_vedges: Vec<u32> = Vec::new();
    for ve in inner {
        let v = &part.vedges[ve as usize];
        let mut half = Vec::with_capacity(v.edges.len());
        for &e in &v.edges {
            let h = (e as usize)
                .lt(&p.mesh.len())
                .then(|| p.mesh.halves(e as usize))
                .and_then(|hs| {
                    hs.iter()
                        .copied()
                        .find(|&h| part.facet_face.get(h as usize / 3) == Some(&(face as u32)))
                });
            let Some(h) = h else {
                return Err(DiscretizeError::Inconsistent {
                    face,
                    loop_id: u32::MAX,
                    detail: format!("interior edge {ve}: mesh edge {e} has no facet in the face"),
                });
            };
            half.push(h);
        }
        let ids = b.edge_points(ve, v, &edges[ve as usize], &half, u32::MAX)?;
        for w in ids.windows(2) {
            b.out.constraints.push([w[0], w[1]]);
            constraint_vedges.push(ve);
        }
        if v.nodes.first() == v.nodes.last() && ids.len() > 2 {
            b.out.constraints.push([ids[ids.len() - 1], ids[0]]);
            constraint_vedges.push(ve);
        }
    }
    // Hard points.
    for &n in &vf.hard_points {
        let f = p.mesh.node_offsets.get(n.idx() + 1).and_then(|_| {
            p.mesh
                .facets_of(n)
                .iter()
                .copied()
                .find(|&f| part.facet_face.get(f as usize) == Some(&(face as u32)))
        });
        let Some(f) = f else {
            return Err(DiscretizeError::Inconsistent {
                face,
                loop_id: u32::MAX,
                detail: format!("hard point node index {} has no facet in the face", n.0),
            });
        };
        let c = b.local(f, n, u32::MAX)?;
        let r = PointRef::Node(n);
        let q = b.uv_of(c, u32::MAX, r)?;
        let i = b.add(Key::Local(c), r, q);
        b.out.hard_points.push(i);
    }
    let out = b.out;
    check_boundary(
        face,
        vf.loops.as_slice(),
        &loop_vedges,
        &constraint_vedges,
        &out,
    )?;
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// Checks (exact predicates)

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Owner {
    Loop(u32),
    Constraint(u32),
    Hard(u32),
}

#[inline]
fn c(p: DVec2) -> robust::Coord<f64> {
    robust::Coord { x: p.x, y: p.y }
}

#[inline]
fn orient(a: DVec2, b: DVec2, q: DVec2) -> f64 {
    robust::orient2d(c(a), c(b), c(q))
}

/// `q` (collinear with segment a–b) lies within its closed bounding box.
#[inline]
fn within(a: DVec2, b: DVec2, q: DVec2) -> bool {
    q.x >= a.x.min(b.x) && q.x <= a.x.max(b.x) && q.y >= a.y.min(b.y) && q.y <= a.y.max(b.y)
}

/// Closed segments a–b and p–q intersect (exact; either may be a point).
fn segments_meet(a: DVec2, b: DVec2, p: DVec2, q: DVec2) -> bool {
    let o1 = orient(a, b, p);
    let o2 = orient(a, b, q);
    let o3 = orient(p, q, a);
    let o4 = orient(p, q, b);
    if ((o1 > 0.0 && o2 < 0.0) || (o1 < 0.0 && o2 > 0.0))
        && ((o3 > 0.0 && o4 < 0.0) || (o3 < 0.0 && o4 > 0.0))
    {
        return true;
    }
    (o1 == 0.0 && within(a, b, p))
        || (o2 == 0.0 && within(a, b, q))
        || (o3 == 0.0 && within(p, q, a))
        || (o4 == 0.0 && within(p, q, b))
}

/// Segments o–x and o–y share the end o: they overlap when x and y are collinear with o on the
/// same side (exact).
fn overlap_at(o: DVec2, x: DVec2, y: DVec2) -> bool {
    if orient(o, x, y) != 0.0 {
        return false;
    }
    let same = |a: f64, b: f64, z: f64| (a > z && b > z) || (a < z && b < z);
    same(x.x, y.x, o.x) || same(x.y, y.y, o.y)
}

fn name(o: Owner) -> String {
    match o {
        Owner::Loop(l) => format!("loop {l}"),
        Owner::Constraint(v) => format!("interior edge {v}"),
        Owner::Hard(n) => format!("hard point node index {n}"),
    }
}

fn check_boundary(
    face: usize,
    loop_ids: &[u32],
    loop_vedges: &[Vec<u32>],
    constraint_vedges: &[u32],
    b: &FaceBoundary2d,
) -> Result<(), DiscretizeError> {
    let pts = &b.points;
    // segment, owner, virtual edge (u32::MAX for a hard point)
    let mut segs: Vec<([u32; 2], Owner, u32)> = Vec::new();
    for (li, ring) in b.loops.iter().enumerate() {
        let lid = loop_ids.get(li).copied().unwrap_or(li as u32);
        let rv = loop_vedges.get(li).map_or(&[][..], |v| v.as_slice());
        let mut all: Vec<u32> = rv.to_vec();
        all.sort_unstable();
        all.dedup();
        let bad = |detail: String| DiscretizeError::LoopNotSimple {
            face,
            loop_id: lid,
            detail,
            vedges: all.clone(),
            at: Vec::new(),
        };
        if ring.len() < MIN_LOOP_SEGMENTS as usize {
            return Err(bad(format!(
                "it has {} points (a closed loop needs at least 3)",
                ring.len()
            )));
        }
        let mut seen: Vec<u32> = ring.clone();
        seen.sort_unstable();
        if let Some(w) = seen.windows(2).find(|w| w[0] == w[1]) {
            return Err(bad(format!(
                "it visits point {} ({:?}) twice",
                w[0], b.refs[w[0] as usize]
            )));
        }
        for i in 0..ring.len() {
            let ve = rv.get(i).copied().unwrap_or(u32::MAX);
            segs.push(([ring[i], ring[(i + 1) % ring.len()]], Owner::Loop(lid), ve));
        }
    }
    for (i, &s) in b.constraints.iter().enumerate() {
        let ve = constraint_vedges.get(i).copied().unwrap_or(u32::MAX);
        segs.push((s, Owner::Constraint(ve), ve));
    }
    for &h in &b.hard_points {
        let n = match b.refs.get(h as usize) {
            Some(PointRef::Node(n)) => n.0,
            _ => h,
        };
        segs.push(([h, h], Owner::Hard(n), u32::MAX));
    }
    let list = |a: u32, b: u32| -> Vec<u32> {
        let mut v: Vec<u32> = [a, b].into_iter().filter(|&x| x != u32::MAX).collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    for (s, o, ve) in &segs {
        if s[0] != s[1] && pts[s[0] as usize] == pts[s[1] as usize] {
            let detail = format!(
                "points {} and {} have the same UV {:?}",
                s[0], s[1], pts[s[0] as usize]
            );
            let at: Vec<PointRef> = s
                .iter()
                .filter_map(|&k| b.refs.get(k as usize).copied())
                .collect();
            return Err(match o {
                Owner::Loop(l) => DiscretizeError::LoopNotSimple {
                    face,
                    loop_id: *l,
                    detail,
                    vedges: list(*ve, *ve),
                    at,
                },
                _ => DiscretizeError::ConstraintCrosses {
                    face,
                    what: name(*o),
                    other: name(*o),
                    detail,
                    vedges: list(*ve, *ve),
                    at,
                },
            });
        }
    }
    // Sweep over x: sort by the segments' smallest x.
    let lo = |s: &[u32; 2]| pts[s[0] as usize].x.min(pts[s[1] as usize].x);
    let hi = |s: &[u32; 2]| pts[s[0] as usize].x.max(pts[s[1] as usize].x);
    let mut order: Vec<u32> = (0..segs.len() as u32).collect();
    order.sort_by(|&i, &j| {
        lo(&segs[i as usize].0)
            .total_cmp(&lo(&segs[j as usize].0))
            .then(i.cmp(&j))
    });
    for oi in 0..order.len() {
        let (s, os, vs) = segs[order[oi] as usize];
        let (a, bb) = (pts[s[0] as usize], pts[s[1] as usize]);
        let (ylo, yhi) = (a.y.min(bb.y), a.y.max(bb.y));
        let xhi = hi(&s);
        for oj in oi + 1..order.len() {
            let (t, ot, vt) = segs[order[oj] as usize];
            if lo(&t) > xhi {
                break;
            }
            let (p, q) = (pts[t[0] as usize], pts[t[1] as usize]);
            if p.y.min(q.y) > yhi || p.y.max(q.y) < ylo {
                continue;
            }
            let shared: Vec<(u32, u32, u32)> = [(0, 0), (0, 1), (1, 0), (1, 1)]
                .iter()
                .filter(|&&(x, y)| s[x] == t[y] && s[0] != s[1] && t[0] != t[1])
                .map(|&(x, y)| (s[x], s[1 - x], t[1 - y]))
                .collect();
            let meet = match shared.len() {
                0 => segments_meet(a, bb, p, q),
                1 => {
                    let (o, x, y) = shared[0];
                    overlap_at(pts[o as usize], pts[x as usize], pts[y as usize])
                }
                _ => true, // the same segment twice
            };
            if !meet {
                continue;
            }
            let detail = format!(
                "segment {}–{} ({:?}–{:?}) meets {}–{} ({:?}–{:?})",
                s[0], s[1], a, bb, t[0], t[1], p, q
            );
            let vedges = list(vs, vt);
            let at: Vec<PointRef> = s
                .iter()
                .chain(&t)
                .filter_map(|&k| b.refs.get(k as usize).copied())
                .collect();
            return Err(match (os, ot) {
                (Owner::Loop(x), Owner::Loop(y)) if x == y => DiscretizeError::LoopNotSimple {
                    face,
                    loop_id: x,
                    detail,
                    vedges,
                    at,
                },
                (Owner::Loop(x), Owner::Loop(y)) => DiscretizeError::LoopsCross {
                    face,
                    a: x.min(y),
                    b: x.max(y),
                    detail,
                    vedges,
                    at,
                },
                (Owner::Loop(_), other) => DiscretizeError::ConstraintCrosses {
                    face,
                    what: name(other),
                    other: name(os),
                    detail,
                    vedges,
                    at,
                },
                (other, with) => DiscretizeError::ConstraintCrosses {
                    face,
                    what: name(other),
                    other: name(with),
                    detail,
                    vedges,
                    at,
                },
            });
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Summary

/// Counts over a patch's discretization (for reports and snapshots).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct DiscretizeSummary {
    /// Virtual edges.
    pub vedges: usize,
    /// Frozen virtual edges (nodes kept).
    pub frozen: usize,
    /// Points over all edges (a corner shared by edges counted once per edge).
    pub points: usize,
    /// Of them, kept nodes.
    pub kept_nodes: usize,
    /// Of them, new points on mesh edges.
    pub new_points: usize,
    /// Segments over all edges.
    pub segments: usize,
    /// Size samples replaced.
    pub invalid_sizes: u64,
    /// Edges capped at the most segments.
    pub capped: usize,
    /// Edges kept as they are because their data was inconsistent.
    pub errors: usize,
}

/// Count the discretization `edges` of `p`'s virtual edges.
pub fn summary(p: &Partitioned, edges: &[EdgeDiscretization]) -> DiscretizeSummary {
    let mut s = DiscretizeSummary {
        vedges: edges.len(),
        ..Default::default()
    };
    for (v, d) in p.partition.vedges.iter().zip(edges) {
        if v.class == EdgeClass::Frozen {
            s.frozen += 1;
        }
        s.points += d.points.len();
        s.kept_nodes += d
            .points
            .iter()
            .filter(|x| matches!(x, EdgePoint::Node(_)))
            .count();
        s.segments += d.segments(v.nodes.first() == v.nodes.last());
        s.invalid_sizes += d.invalid_sizes as u64;
        s.capped += d.capped as usize;
        s.errors += d.error.is_some() as usize;
    }
    s.new_points = s.points - s.kept_nodes;
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fb(points: &[(f64, f64)], loops: Vec<Vec<u32>>) -> FaceBoundary2d {
        FaceBoundary2d {
            points: points.iter().map(|&(x, y)| DVec2::new(x, y)).collect(),
            refs: (0..points.len() as u32)
                .map(|i| PointRef::Node(NodeIdx(i)))
                .collect(),
            loops,
            ..Default::default()
        }
    }

    const SQUARE: [(f64, f64); 4] = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)];

    #[test]
    fn a_square_with_a_hole_passes_the_check() {
        let mut pts = SQUARE.to_vec();
        pts.extend([(0.25, 0.25), (0.25, 0.75), (0.75, 0.75), (0.75, 0.25)]);
        let b = fb(&pts, vec![vec![0, 1, 2, 3], vec![4, 5, 6, 7]]);
        check_boundary(0, &[10, 11], &[], &[], &b).unwrap();
    }

    #[test]
    fn a_bow_tie_loop_is_not_simple() {
        let b = fb(&SQUARE, vec![vec![0, 2, 1, 3]]);
        let e = check_boundary(4, &[7], &[], &[], &b).unwrap_err();
        assert!(
            matches!(
                e,
                DiscretizeError::LoopNotSimple {
                    face: 4,
                    loop_id: 7,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("face 4, loop 7"), "{e}");
    }

    #[test]
    fn a_loop_visiting_a_point_twice_or_with_two_points_is_not_simple() {
        let b = fb(&SQUARE, vec![vec![0, 1, 2, 1, 3]]);
        assert!(matches!(
            check_boundary(0, &[0], &[], &[], &b),
            Err(DiscretizeError::LoopNotSimple { .. })
        ));
        let b = fb(&SQUARE, vec![vec![0, 1]]);
        assert!(matches!(
            check_boundary(0, &[0], &[], &[], &b),
            Err(DiscretizeError::LoopNotSimple { .. })
        ));
    }

    #[test]
    fn a_spike_back_along_the_previous_segment_is_not_simple() {
        // 0 → 1 → 4 (back on segment 0–1) → 2 → 3: consecutive segments overlap at point 1
        let mut pts = SQUARE.to_vec();
        pts.push((0.5, 0.0));
        let b = fb(&pts, vec![vec![0, 1, 4, 2, 3]]);
        assert!(matches!(
            check_boundary(0, &[0], &[], &[], &b),
            Err(DiscretizeError::LoopNotSimple { .. })
        ));
    }

    #[test]
    fn a_hole_crossing_the_outer_loop_is_named_with_both_loops() {
        let mut pts = SQUARE.to_vec();
        pts.extend([(0.5, 0.5), (0.5, 1.5), (0.8, 1.5), (0.8, 0.5)]);
        let b = fb(&pts, vec![vec![0, 1, 2, 3], vec![4, 5, 6, 7]]);
        let e = check_boundary(2, &[5, 9], &[], &[], &b).unwrap_err();
        assert!(
            matches!(
                e,
                DiscretizeError::LoopsCross {
                    face: 2,
                    a: 5,
                    b: 9,
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn loops_may_share_a_point_but_not_touch_elsewhere() {
        // a hole touching the outer loop at its corner point 0 (shared index): allowed
        let mut pts = SQUARE.to_vec();
        pts.extend([(0.5, 0.25), (0.25, 0.5)]);
        let b = fb(&pts, vec![vec![0, 1, 2, 3], vec![0, 5, 4]]);
        check_boundary(0, &[0, 1], &[], &[], &b).unwrap();
        // the same hole with its own point at the corner's UV: touching, refused
        pts.push((0.0, 0.0));
        let b = fb(&pts, vec![vec![0, 1, 2, 3], vec![6, 5, 4]]);
        assert!(matches!(
            check_boundary(0, &[0, 1], &[], &[], &b),
            Err(DiscretizeError::LoopNotSimple { .. } | DiscretizeError::LoopsCross { .. })
        ));
    }

    #[test]
    fn a_hard_point_on_a_loop_or_a_crossing_constraint_is_refused() {
        let mut pts = SQUARE.to_vec();
        pts.push((0.5, 0.0)); // on the bottom side
        let mut b = fb(&pts, vec![vec![0, 1, 2, 3]]);
        b.hard_points = vec![4];
        let e = check_boundary(0, &[0], &[], &[], &b).unwrap_err();
        assert!(
            matches!(e, DiscretizeError::ConstraintCrosses { .. }),
            "{e}"
        );
        assert!(e.to_string().contains("hard point"), "{e}");
        // inside: fine
        b.points[4] = DVec2::new(0.5, 0.5);
        check_boundary(0, &[0], &[], &[], &b).unwrap();
        // a constraint from inside to outside the square crosses the loop
        b.hard_points.clear();
        b.points.push(DVec2::new(2.0, 0.5));
        b.refs.push(PointRef::Node(NodeIdx(5)));
        b.constraints = vec![[4, 5]];
        let e = check_boundary(0, &[0], &[], &[3], &b).unwrap_err();
        assert!(e.to_string().contains("interior edge 3"), "{e}");
        // ending on the loop at a loop point: fine
        b.constraints = vec![[4, 1]];
        check_boundary(0, &[0], &[], &[3], &b).unwrap();
    }

    #[test]
    fn a_uniform_size_on_a_plate_edge_gives_equal_steps() {
        let s = crate::shapes::plate_with_holes(10.0).unwrap();
        let input = PartitionInput::whole(&s.view);
        let p = crate::systems::partition::partition(&input, &Default::default());
        let edges = discretize(&input, &p, &|_| 4.0, &DiscretizeOptions::default());
        let mut checked = 0;
        for (v, d) in p.partition.vedges.iter().zip(&edges) {
            // straight edges only (the plate's sides): equal chords up to rounding
            let (a, b) = (v.nodes[0], v.nodes[v.nodes.len() - 1]);
            let chord = (s.view.positions[b.idx()] - s.view.positions[a.idx()]).length();
            let straight = (v.length - chord).abs() < 1e-9;
            if !straight || d.pos.len() < 3 {
                continue;
            }
            let step = v.length / (d.pos.len() - 1) as f64;
            for w in d.pos.windows(2) {
                assert!(((w[1] - w[0]).length() - step).abs() < 1e-9 * v.length);
            }
            assert!((step - 4.0).abs() <= 4.0 / (d.pos.len() - 1) as f64);
            checked += 1;
        }
        assert!(checked >= 4, "{checked}");
    }
}
