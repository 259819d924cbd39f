//! Issue 5 stages 6–10 over a partitioned patch: **size field**, per-face **2D mesh**, **lift**
//! onto the original facets, **surface smoothing**, and the assembly of the patch's new mesh
//! (paper §4 steps VII–IX, §7, §9). The stitch into the deck is [`crate::systems::stitch`]; the
//! whole run on a deck with its report is [`crate::pipeline::remesh`].
//!
//! ```text
//! Partitioned ─flatten_patch─▶ FaceUv per face ─┐
//!      │                                        ├─ discretize_faces (size field at 3D points)
//!      └── SizeField (frozen spacing, graded) ──┘        │ FaceBoundary2d per face
//!                                                        ▼
//!       per face, in parallel: mesh2d::triangulate (size in the face's UV metric)
//!            → lift (boundary points exact, new points through the inverse map)
//!            → 3D-measured edge flips and smoothing in UV → FaceMesh
//!                                                        ▼
//!                 assemble: one node per global point, one element per triangle → PatchMesh
//! ```
//!
//! ## Sliver strips (before the flattening)
//! A strip of a face narrower than [`RemeshOptions::sliver_ratio`] × `H` (default 5 %) between
//! two feature chains that nearly coincide joins a neighbour face first
//! ([`crate::systems::slivers`]; `lever.stl`'s 0.0025–0.05 wide crescent between a boss wall and
//! a bore), so no face is meshed across a width it cannot hold: the size field would otherwise
//! shrink to the strip's width and grade thousands of elements around it, with slivers across
//! it anyway. The partition is rebuilt when a strip was collapsed; [`PatchRemesh::slivers`]
//! says what was.
//!
//! ## Size field ([`SizeField`])
//! The target size `H` holds away from frozen edges. A frozen edge keeps its nodes, so next to it
//! the mesh must start at the frozen spacing `h_b` (the mean length of the frozen edges at node
//! `b`) and grade to `H`, each element layer at most `transition` times its neighbour. After `k`
//! layers growing by `F` the size is `h_b F^k` at distance `h_b (F^k − 1)/(F − 1)`, i.e. the size
//! grows *linearly* with distance, `h_b + (F − 1) d`. So the field at node `v` is
//!
//! `s(v) = min( min_b [h_b + (F − 1) d(b, v)] , max(H, max_b [h_b − (F − 1) d(b, v)]) )`, capped at H
//! from the fine sources (`h_b < H`) and floored at H from the coarse ones (`h_b > H`),
//!
//! **Narrow faces.** A face narrower than `H` cannot hold well-shaped triangles of size `H`
//! (a strip 3 wide meshed at 8 gives 20° slivers). Its width `w` is estimated as `2A/P` (area
//! over the length of all its loops: the width of a strip, the radius of a disk, the width of a
//! ring), and where `1.5w` ([`NARROW_FACE_FACTOR`] × `w / 2`,
//! [`RemeshOptions::narrow_face_factor`]) is below `H` its nodes are fine sources at `1.5w` (a
//! row of isosceles triangles across a strip whose sides the discretizer staggers; `2w` in
//! the quad modes, rectangles of 2:1; `w` for a face with cut edges, half of a tube, whose
//! chords would coincide with the other half's), so the face is meshed at its width and its
//! neighbours grade up from it. A face with frozen edges is capped at no less than their largest
//! spacing (a one-element flange between a frozen edge and a free one meshes best with the free
//! side at the frozen spacing, staggered for triangles, not finer).
//!
//! **Short segments.** A virtual edge shorter than the field between two kept nodes (a corner
//! next to a corner, a hard node near a corner: the input's own short edge) cannot be resampled
//! to the field; a segment that is a whole piece between kept nodes and shorter than
//! [`SHORT_SEGMENT_RATIO`] × the field makes its two nodes fine sources at its length, and the
//! edges are discretized once more in that field, so the edges and faces next to it grade from
//! it instead of meeting a 1-long segment with 4-long neighbours (the triangle on it would be a
//! 10° sliver). Likewise a hard point inside a face (a weld or connector node) nearer to the
//! face's boundary than that fraction of the field is a fine source at that distance.
//!
//! **Refined boundaries.** Where the discretizer had to refine a virtual edge (coarse chords of
//! two loops crossed in UV, so the edge got 2, 4... times its segments, or kept its nodes), that
//! edge's nodes become fine sources at its new spacing and the field is built again, so the
//! faces along it grade from the fine boundary instead of meeting it with slivers. (They are not
//! sources of the second discretization: its edges would be refined again from the finer field,
//! a cascade.)
//!
//! `d` is the shortest path along the patch's mesh edges (a geodesic distance, so a frozen edge
//! on the other side of a thin wall does not shrink the mesh here). Both terms are multi-source
//! Dijkstra runs over the facet mesh: linear-logarithmic in the patch, deterministic (the values
//! do not depend on the visiting order). Between nodes the field is interpolated: at a 3D point
//! (the discretizer's samples along feature polylines) it is the size of the nearest patch node
//! (an `rstar` R*-tree); in a face's UV it is the barycentric interpolation of its nodes' sizes
//! in the UV triangle that contains the point.
//!
//! **UV metric.** The flattening scales the UV area to the 3D area, but locally a facet is
//! stretched by its distortion. The UV size at a local vertex is `s(v) / λ(v)`, with
//! `λ(v) = sqrt(A_3D / A_UV)` over the vertex's incident facets, so a 3D length `s` is asked for.
//! (The conformal part of the distortion, below 1.1 on almost every facet, is not corrected: the
//! metric is isotropic.)
//!
//! ## Per face ([`mesh_face`])
//! 1. **2D mesh**: [`triangulate`] on the face's loops, constraints and hard points at the UV size
//!    (where a face's UV size is uniform, its interior comes from the equilateral lattice,
//!    [`RemeshOptions::lattice`]).
//! 2. **Lift**: boundary points take their exact 3D positions (a kept node's position bit for bit,
//!    a resampled point on its feature polyline); new points are lifted through the face's
//!    [`UvIndex`] (barycentric on the original facet), so every node is on the input surface.
//! 3. **Improve, measured in 3D** ([`RemeshOptions::smoothing_passes`] rounds, on triangles and
//!    stars whose scaled Jacobian is below [`IMPROVE_ABOVE`]): edge flips where
//!    the two triangles' smaller 3D scaled Jacobian grows (never a loop side or a constraint,
//!    never to a side between two boundary points that another face also has, see
//!    [`BoundaryFaces`], and only where the flip is valid in UV, exact `orient2d`), then a
//!    smoothing pass that moves each new point in UV towards the 3D centroid of its neighbours
//!    (the 3D step pulled back through the facet's Jacobian), taken only when every triangle of
//!    its star stays counter-clockwise in UV (exact), the point lifts without clamping, and the
//!    star's worst 3D scaled Jacobian does not drop (full step, then halved twice). Then the
//!    **mean-raising moves** ([`RemeshOptions::raise_mean`], the quads' step 10 in
//!    [`crate::systems::quad`]): each new
//!    point steps along the gradient of its star's sum of 3D scaled Jacobians, its star's worst
//!    kept at least [`crate::systems::quad::MEAN_FLOOR`] or what it was; a face keeps them
//!    only when its worst holds (the smoothing aims at centroids, not at the mean: triangle
//!    means on the shared decks rose by up to +0.012). Kept and boundary points never move.
//! 4. **Quads** ([`RemeshOptions::quad`]): the 2D mesh is made for them
//!    ([`triangulate_for_quads`]: halves of squares along a cross field, the 4-fold symmetric
//!    mean of the nearest loop sides' directions, see [`CROSS_FIELD_SIDES`]), the triangle
//!    flips and smoothing of step 3 are skipped (they pull towards equilateral triangles), the
//!    discretization gives every face an even boundary where it can
//!    ([`DiscretizeOptions::even_faces`]), and after the cross-face steps below each face is
//!    recombined ([`crate::systems::quad`]; a four-sided face with equal counts on opposite
//!    sides also gets its mapped grid, [`crate::systems::quad::mapped`], and keeps the better of
//!    the two); then the boundary sliding runs on the recombined
//!    faces (measured on their quads and triangles, a quad never traded for a triangle nor a
//!    triangle for a quad) and the faces whose points moved get the quad smoothing again.
//! 5. **Template**: each triangle takes the original facet under its UV centroid (its element gives
//!    the part and properties), and is oriented like that element (reversed where the facet is used
//!    flipped in the face).
//!
//! ## Across faces
//! **Layer twins** ([`layer_twins`]): a face made of the same node triples as an earlier one
//! (the second layer of a doubled surface on shared nodes) is not meshed; it takes a copy of the
//! earlier face's mesh ([`FaceMesh::copy_of`]) once the chord splits and merges below are made,
//! and again after the recombination, and the source is smoothed like any face, so both layers
//! come out as the same elements on the same nodes, as the input's were.
//!
//! After every face is meshed: [`split_shared_chords`]; then the merge of **coincident
//! points** (`collapse_coincident`): a new point within [`COINCIDENT_RATIO`] × H of a
//! neighbour (a point pushed onto a boundary point, or a chord split whose midpoint fell on a
//! boundary point of a straight boundary) is merged into it where that keeps every triangle
//! counter-clockwise, since the stitch would refuse the pair as duplicate nodes; then
//! [`smooth_cut_points`]: the points of **cut** edges (no feature: where a tube was opened
//! to flatten it) are smoothed over both sides of the cut and projected onto the input's
//! facets there, since a cut along mesh edges can zigzag through the input's facets and its
//! points are boundary points, fixed, for each face's own smoothing; then, for triangles, the
//! **boundary sliding** ([`crate::systems::slide`]): the new points of free and feature edges
//! slide along their polylines over every face that holds them (the two sides of a narrow face
//! stop facing each other), and the faces whose points moved are flipped and smoothed again.
//!
//! ## Assembly ([`assemble`])
//! One node per global point: kept view nodes ([`MeshNode::Keep`]: corners, frozen, hard,
//! frozen-edge nodes) and new points, a point on a virtual edge shared by the faces on both sides,
//! an interior point of a twin copy its source's node. Faces in order, their points in order: the
//! numbering is deterministic.
//!
//! Failure is data: a face whose flattening, boundary or 2D mesh failed is
//! [`FaceOutcome::Failed`] with the reason; the caller decides what is left as it was
//! (per patch, see [`crate::pipeline::remesh`]).

use std::collections::BinaryHeap;
use std::time::Instant;

use glam::{DVec2, DVec3};
use rayon::prelude::*;
use rustc_hash::FxHashMap;
use serde::Serialize;
use smallvec::SmallVec;

use crate::quality::{quad_scaled_jacobian, tri_scaled_jacobian};
use crate::systems::discretize::{
    discretize_faces, DiscretizeOptions, Discretized, EdgeDiscretization, EdgePoint,
    FaceBoundary2d, PointRef,
};
use crate::systems::domains::{flatten_patch, Domains};
use crate::systems::features::EdgeClass;
use crate::systems::flatten::{FaceUv, FlattenOptions};
use crate::systems::mesh2d::{
    triangulate, triangulate_for_quads, Domain2d, Mesh2dOptions, Mesh2dReport,
};
use crate::systems::partition::{collapse_slivers, PartitionInput, PartitionOptions, Partitioned};
use crate::systems::quad::{
    mapped, point_stars, quad_min_mean, recombine, FaceMap, QuadOptions, QuadReport,
};
use crate::systems::slide::{slide_edge_points, SlidePasses, SlideReport};
use crate::systems::slivers::SliverReport;
use crate::uvmap::{UvIndex, UvIndexOptions};
use crate::view::{ElemIdx, NodeIdx};

/// Default [`RemeshOptions::transition`] (dimensionless growth per element layer).
pub const DEFAULT_TRANSITION: f64 = crate::defs::DEFAULT_TRANSITION;

/// Default [`RemeshOptions::sliver_ratio`] (dimensionless): strips narrower than 5 % of the
/// target size are collapsed (an element across one bends by at most that fraction of its size).
pub const DEFAULT_SLIVER_RATIO: f64 = crate::defs::DEFAULT_SLIVER_RATIO;

/// Default [`RemeshOptions::narrow_face_factor`] (triangles): a face narrower than the target is
/// meshed at `NARROW_FACE_FACTOR · A / P` (its area over its loops' length). 3 gives a strip
/// one and a half times its width along it: with its sides staggered
/// ([`crate::systems::discretize::DiscretizeOptions::stagger_sides`]) the triangles across are
/// isosceles at 0.92. Measured on the shared decks' 28 triangle rows, with the staggering: 4
/// (right-angled pairs at 0.82) lowered wingbox 2× whole from 0.906 to 0.883 and lever 2× from
/// 0.872 to 0.866; 2.31 (equilateral) added 21–33 % elements on W1000, lever and wingbox at 2×
/// for means within ±0.01 and lower minima (W1000 0.489 → 0.472, lever 0.389 → 0.313).
pub const NARROW_FACE_FACTOR: f64 = 3.0;
/// [`RemeshOptions::narrow_face_factor`] in the quad modes: twice a strip's width, so its
/// triangles pair into rectangles of 2:1. Measured against 3 on the shared decks' quad rows:
/// quad-dominant lever 1× mean 0.891 (3: 0.884), W1000 1× 0.924 (0.921), wingbox 0.946 (0.959);
/// all-quad lever 1× min 0.284 (3: 0.361), but W1000 by part kept 1 triangle (3: 3, in two
/// crescent faces) and W1000 1× whole's min was 0.405 (0.369).
pub const NARROW_FACE_FACTOR_QUAD: f64 = 4.0;
/// The 3D flips and smoothing leave alone triangles (and stars) whose scaled Jacobian is at least
/// this: they are good already, and most of the mesh is.
pub const IMPROVE_ABOVE: f64 = 0.8;
/// A face whose UV size varies less than this ratio over its vertices is meshed at its mean size.
pub const UNIFORM_SIZE_RATIO: f64 = 1.02;
/// Default [`RemeshOptions::smoothing_passes`] (rounds of flips + smoothing, measured in 3D).
pub const DEFAULT_SMOOTHING_PASSES: usize = 4;

/// Options of the remesh stages. `Default` gives the documented defaults (target size 1).
#[derive(Clone, Debug, PartialEq)]
pub struct RemeshOptions {
    /// Target element size `H` (edge length), model units. Default 1.
    pub size: f64,
    /// Largest size ratio of neighbouring element layers where the size grades from the frozen
    /// spacing to `size` (`> 1`). Default [`DEFAULT_TRANSITION`].
    pub transition: f64,
    /// Rounds of 3D-measured edge flips and smoothing after the lift. Default
    /// [`DEFAULT_SMOOTHING_PASSES`].
    pub smoothing_passes: usize,
    /// Triangles: after the flips and smoothing, the mean-raising moves
    /// (step 10 of [`crate::systems::quad`]: steps of the new points along the gradient of the
    /// sum of their stars' 3D scaled Jacobians, each star's worst kept at least
    /// [`crate::systems::quad::MEAN_FLOOR`] or what it was; kept per face only when the face's
    /// worst holds). Quads have their own switch, [`QuadOptions::raise_mean`]. Default `true`.
    pub raise_mean: bool,
    /// Triangles: a face whose UV size is uniform (within [`UNIFORM_SIZE_RATIO`]), over the
    /// whole face or over the nodes where the field is the target (the face's interior when it
    /// grades up from frozen edges), gets that part from the equilateral lattice at that size and
    /// the frontal insertion only elsewhere ([`Mesh2dOptions::lattice`]; faces with fewer than
    /// [`crate::systems::mesh2d::LATTICE_MIN_POINTS`] lattice points stay frontal). Default
    /// `true`.
    pub lattice: bool,
    /// Gauss–Seidel passes of the boundary sliding across faces (after the smoothing for
    /// triangles, after the recombination for quads; 0: the points of free and feature edges
    /// stay where the discretizer put them). Default
    /// [`crate::systems::slide::SLIDE_PASSES`].
    pub slide_passes: usize,
    /// Mean-raising passes of the boundary sliding, after those (0: off). Default
    /// [`crate::systems::slide::SLIDE_MEAN_PASSES`].
    pub slide_mean_passes: usize,
    /// Sliver width as a fraction of `size`: strips of a face narrower than this between two
    /// feature chains join a neighbour face before the flattening
    /// ([`crate::systems::slivers`]; 0: off). Default [`DEFAULT_SLIVER_RATIO`].
    pub sliver_ratio: f64,
    /// A face narrower than the target is meshed at this factor times its area over its
    /// perimeter (dimensionless; see the module docs, "Narrow faces"). Default `None`:
    /// [`NARROW_FACE_FACTOR`] (3, one and a half times a strip's width) for triangles,
    /// [`NARROW_FACE_FACTOR_QUAD`] (4) when [`RemeshOptions::quad`] is set.
    pub narrow_face_factor: Option<f64>,
    /// Partitioner options (used again when a face is recut for the flattening).
    pub partition: PartitionOptions,
    /// Flattening options.
    pub flatten: FlattenOptions,
    /// Discretizer options.
    pub discretize: DiscretizeOptions,
    /// 2D mesher options.
    pub mesh2d: Mesh2dOptions,
    /// Recombine each face's triangles into quads ([`crate::systems::quad`]), with these
    /// options. Default `None`: triangles.
    pub quad: Option<QuadOptions>,
}

impl Default for RemeshOptions {
    fn default() -> Self {
        RemeshOptions {
            size: 1.0,
            transition: DEFAULT_TRANSITION,
            smoothing_passes: DEFAULT_SMOOTHING_PASSES,
            raise_mean: true,
            lattice: true,
            slide_passes: crate::systems::slide::SLIDE_PASSES,
            slide_mean_passes: crate::systems::slide::SLIDE_MEAN_PASSES,
            sliver_ratio: DEFAULT_SLIVER_RATIO,
            narrow_face_factor: None,
            partition: PartitionOptions::default(),
            flatten: FlattenOptions::default(),
            discretize: DiscretizeOptions::default(),
            mesh2d: Mesh2dOptions::default(),
            quad: None,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Size field

/// The target size per patch node (see the module docs).
#[derive(Clone, Debug)]
pub struct SizeField {
    /// Target size away from frozen edges.
    pub target: f64,
    /// Growth per layer.
    pub transition: f64,
    /// Size per view node (model units).
    pub node: Vec<f64>,
    /// Nodes whose size differs from the target (0 = uniform field).
    pub graded_nodes: usize,
    tree: Option<rstar::RTree<rstar::primitives::GeomWithData<[f64; 3], u32>>>,
}

/// A non-negative f64 as an ordered heap key (the bits of a non-negative float sort like it).
fn key(x: f64) -> u64 {
    x.max(0.0).to_bits()
}

impl SizeField {
    /// Build the field of a patch: sources are the nodes of `input.frozen_edges`, and the nodes
    /// of faces narrower than the target (see the module docs).
    /// Narrow faces are meshed at [`NARROW_FACE_FACTOR`] times their area over their perimeter.
    pub fn build(input: &PartitionInput, p: &Partitioned, target: f64, transition: f64) -> Self {
        Self::build_with(input, p, target, transition, NARROW_FACE_FACTOR, &[])
    }

    /// [`SizeField::build`] with the narrow faces' factor `narrow`
    /// ([`RemeshOptions::narrow_face_factor`]) and extra fine sources: node and size (a boundary
    /// the discretizer had to refine, whose spacing the face interior must grade from).
    pub fn build_with(
        input: &PartitionInput,
        p: &Partitioned,
        target: f64,
        transition: f64,
        narrow: f64,
        extra: &[(NodeIdx, f64)],
    ) -> Self {
        let mesh = &p.mesh;
        let pos = &input.view.positions;
        let n = pos.len();
        let g = (transition - 1.0).max(0.0);
        let mut sum = vec![0.0f64; n];
        let mut cnt = vec![0u32; n];
        for [a, b] in input.frozen_edges {
            let (a, b) = (a.idx(), b.idx());
            if a >= n || b >= n {
                continue;
            }
            let l = (pos[a] - pos[b]).length();
            if l.is_finite() {
                sum[a] += l;
                sum[b] += l;
                cnt[a] += 1;
                cnt[b] += 1;
            }
        }
        // narrow faces: cap = 2 A / P (the width of a strip, the radius of a disk)
        let mut cap = vec![f64::INFINITY; n];
        for vf in &p.partition.faces {
            let perimeter: f64 = vf
                .loops
                .iter()
                .filter_map(|&l| p.partition.loops.get(l as usize))
                .map(|l| l.length)
                .sum();
            // a face with frozen edges takes at least their spacing: a strip between a frozen
            // side and a free one meshes best with the free side at the frozen spacing
            let frozen_h = vf
                .facets
                .iter()
                .filter_map(|&f| p.facets.tris.get(f as usize))
                .flatten()
                .filter(|v| cnt.get(v.idx()).is_some_and(|&c| c > 0))
                .map(|v| sum[v.idx()] / cnt[v.idx()] as f64)
                .fold(0.0, f64::max);
            // a face cut out of a tube or a closed surface: the other half lies across the cut
            // edges, and a chord across this half would be the same 3D edge as one across that
            // half (the tube pinches): take the width itself, so the cut faces get 2+ segments
            let cut = vf.loops.iter().any(|&l| {
                p.partition.loops.get(l as usize).is_some_and(|l| {
                    l.vedges.iter().any(|&(ve, _)| {
                        p.partition
                            .vedges
                            .get(ve as usize)
                            .is_some_and(|v| v.class == EdgeClass::Cut)
                    })
                })
            });
            let factor = if cut { 2.0 } else { narrow };
            let c = (factor * vf.area / perimeter).max(frozen_h);
            if !(c.is_finite() && c > 0.0 && c < target) {
                continue;
            }
            for &f in &vf.facets {
                if let Some(t) = p.facets.tris.get(f as usize) {
                    for v in t {
                        if let Some(x) = cap.get_mut(v.idx()) {
                            *x = x.min(c);
                        }
                    }
                }
            }
        }
        let nbrs = |v: usize| {
            let lo = mesh.node_edge_offsets.get(v).copied().unwrap_or(0) as usize;
            let hi = mesh.node_edge_offsets.get(v + 1).copied().unwrap_or(0) as usize;
            mesh.node_edges[lo..hi].iter().map(move |&e| {
                let [a, b] = mesh.edges[e as usize];
                if a.idx() == v {
                    b.idx()
                } else {
                    a.idx()
                }
            })
        };
        // fine sources: s = min(h_b + g d), capped at the target
        for &(v, h) in extra {
            if let Some(c) = cap.get_mut(v.idx()) {
                if h.is_finite() && h > 0.0 {
                    *c = c.min(h);
                }
            }
        }
        let mut fine = vec![f64::INFINITY; n];
        let mut heap = BinaryHeap::new();
        for v in 0..n {
            let mut h = cap[v];
            if cnt[v] > 0 {
                h = h.min(sum[v] / cnt[v] as f64);
            }
            if h < target {
                fine[v] = h;
                heap.push(std::cmp::Reverse((key(h), v as u32)));
            }
        }
        while let Some(std::cmp::Reverse((k, v))) = heap.pop() {
            let v = v as usize;
            if k != key(fine[v]) {
                continue;
            }
            for w in nbrs(v) {
                let s = fine[v] + g * (pos[v] - pos[w]).length();
                if s < fine[w] && s < target {
                    fine[w] = s;
                    heap.push(std::cmp::Reverse((key(s), w as u32)));
                }
            }
        }
        // coarse sources: s = max(h_b - g d), floored at the target
        let mut coarse = vec![f64::NEG_INFINITY; n];
        let mut heap = BinaryHeap::new();
        for v in 0..n {
            if cnt[v] > 0 {
                let h = sum[v] / cnt[v] as f64;
                if h > target && h > coarse[v] {
                    coarse[v] = h;
                    heap.push((key(h), v as u32));
                }
            }
        }
        while let Some((k, v)) = heap.pop() {
            let v = v as usize;
            if k != key(coarse[v]) {
                continue;
            }
            for w in nbrs(v) {
                let s = coarse[v] - g * (pos[v] - pos[w]).length();
                if s > coarse[w] && s > target {
                    coarse[w] = s;
                    heap.push((key(s), w as u32));
                }
            }
        }
        let node: Vec<f64> = fine
            .iter()
            .zip(&coarse)
            .map(|(&f, &c)| f.min(c.max(target)))
            .collect();
        let graded_nodes = node.iter().filter(|&&s| s != target).count();
        let tree = (graded_nodes > 0).then(|| {
            rstar::RTree::bulk_load(
                pos.iter()
                    .enumerate()
                    .map(|(i, p)| rstar::primitives::GeomWithData::new([p.x, p.y, p.z], i as u32))
                    .collect(),
            )
        });
        SizeField {
            target,
            transition,
            node,
            graded_nodes,
            tree,
        }
    }

    /// A uniform field of size `target` over `n` nodes.
    pub fn uniform(target: f64, n: usize) -> Self {
        SizeField {
            target,
            transition: DEFAULT_TRANSITION,
            node: vec![target; n],
            graded_nodes: 0,
            tree: None,
        }
    }

    /// The size at 3D point `x`: the size of the nearest patch node.
    pub fn at_point(&self, x: DVec3) -> f64 {
        match &self.tree {
            None => self.target,
            Some(t) => t
                .nearest_neighbor(&[x.x, x.y, x.z])
                .map_or(self.target, |g| self.node[g.data as usize]),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Per face

/// Which global point a face mesh point is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum FacePoint {
    /// A boundary, constraint or hard point (shared with other faces).
    Boundary(PointRef),
    /// A point the mesher added inside this face.
    Interior,
}

/// Counts and quality of one face's mesh.
#[derive(Clone, Debug, Default, Serialize)]
pub struct FaceMeshReport {
    /// The 2D mesher's report (its quality is in UV).
    pub mesh2d: Option<Mesh2dReport>,
    /// 3D scaled Jacobian of the triangles right after the lift.
    pub lifted: Stat,
    /// 3D scaled Jacobian after flips and smoothing.
    pub scaled_jacobian: Stat,
    /// Edge flips and smoothing moves made.
    pub flips: usize,
    /// Smoothing moves made.
    pub moves: usize,
    /// New points that lay outside every UV triangle and were clamped to the nearest one when
    /// lifted (they are still on the surface).
    pub clamped: usize,
    /// Triangles whose 3D normal opposes their template facet's (should be 0).
    pub inverted: usize,
    /// New points merged into a neighbour they nearly coincided with
    /// ([`COINCIDENT_RATIO`]).
    pub collapsed: usize,
    /// The quad recombination, when asked for.
    pub quad: Option<QuadReport>,
    /// 3D scaled Jacobian of the quads (count 0 without recombination).
    pub quad_scaled_jacobian: Stat,
}

/// The new mesh of one face.
#[derive(Clone, Debug, Default)]
pub struct FaceMesh {
    /// What each point is.
    pub points: Vec<FacePoint>,
    /// UV of each point.
    pub uv: Vec<DVec2>,
    /// 3D position of each point (on the original facets).
    pub pos: Vec<DVec3>,
    /// Triangles (indices into `points`), counter-clockwise in UV (the face's orientation).
    pub tris: Vec<[u32; 3]>,
    /// Original facet under each triangle (its template).
    pub facet: Vec<u32>,
    /// Quads (indices into `points`), counter-clockwise in UV; empty unless the face was
    /// recombined ([`RemeshOptions::quad`]).
    pub quads: Vec<[u32; 4]>,
    /// Original facet under each quad's UV centroid (its template).
    pub quad_facet: Vec<u32>,
    /// `Some(g)` when this mesh is a copy of face `g`'s ([`layer_twins`]): its points are `g`'s
    /// (the interior ones become the same nodes), its elements take this face's facets as
    /// templates, their corners ordered for [`assemble`] to orient each like its template (so
    /// not necessarily counter-clockwise in this face's UV).
    pub copy_of: Option<u32>,
    /// Counts and quality.
    pub report: FaceMeshReport,
}

/// What became of a face.
#[derive(Clone, Debug)]
pub enum FaceOutcome {
    /// Meshed.
    Meshed(Box<FaceMesh>),
    /// Not meshed, with the reason (the face must be left as it was).
    Failed(String),
}

impl FaceOutcome {
    /// The mesh, if any.
    pub fn mesh(&self) -> Option<&FaceMesh> {
        match self {
            FaceOutcome::Meshed(m) => Some(m),
            FaceOutcome::Failed(_) => None,
        }
    }
}

/// min / mean / max of a quantity and its sample count (NaN when there is no sample).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Stat {
    /// Smallest value.
    pub min: f64,
    /// Mean value.
    pub mean: f64,
    /// Largest value.
    pub max: f64,
    /// Samples.
    pub count: usize,
}

fn stat(v: impl Iterator<Item = f64>) -> Stat {
    let (mut min, mut max, mut sum, mut n) = (f64::INFINITY, f64::NEG_INFINITY, 0.0, 0usize);
    for x in v {
        min = min.min(x);
        max = max.max(x);
        sum += x;
        n += 1;
    }
    if n == 0 {
        Stat {
            min: f64::NAN,
            mean: f64::NAN,
            max: f64::NAN,
            count: 0,
        }
    } else {
        Stat {
            min,
            mean: sum / n as f64,
            max,
            count: n,
        }
    }
}

pub(crate) fn orient(a: DVec2, b: DVec2, c: DVec2) -> f64 {
    robust::orient2d(
        robust::Coord { x: a.x, y: a.y },
        robust::Coord { x: b.x, y: b.y },
        robust::Coord { x: c.x, y: c.y },
    )
}

/// One face to mesh: its id, flattening and 2D boundary.
#[derive(Clone, Copy, Debug)]
pub struct FaceJob<'a> {
    /// Face id in the partition.
    pub face: usize,
    /// Its flattening.
    pub uv: &'a FaceUv,
    /// Its boundary in that flattening.
    pub boundary: &'a FaceBoundary2d,
    /// The faces of the patch's boundary points (built once per patch).
    pub boundary_faces: &'a BoundaryFaces,
}

/// The faces of every virtual edge and of every node on one (corners, frozen and hard nodes on
/// edges, and the edges' other nodes): the faces that a boundary point of a face's mesh is a
/// boundary point of, so that the 3D quality flips leave a side that another face's mesh may
/// have too. Built once per patch.
#[derive(Debug, Default)]
pub struct BoundaryFaces {
    vedges: Vec<SmallVec<[u32; 2]>>,
    nodes: FxHashMap<u32, SmallVec<[u32; 4]>>,
}

impl BoundaryFaces {
    /// From the partition's virtual edges.
    pub fn build(p: &Partitioned) -> Self {
        let mut nodes: FxHashMap<u32, SmallVec<[u32; 4]>> = FxHashMap::default();
        for v in &p.partition.vedges {
            for n in &v.nodes {
                let e = nodes.entry(n.0).or_default();
                for &f in &v.faces {
                    if !e.contains(&f) {
                        e.push(f);
                    }
                }
            }
        }
        BoundaryFaces {
            vedges: p.partition.vedges.iter().map(|v| v.faces.clone()).collect(),
            nodes,
        }
    }

    /// The faces of a face mesh's point (none for an interior point, or a hard node on no
    /// virtual edge).
    fn of(&self, pt: Option<&FacePoint>) -> &[u32] {
        match pt {
            Some(FacePoint::Boundary(PointRef::Node(n))) => {
                self.nodes.get(&n.0).map_or(&[], |f| f.as_slice())
            }
            Some(FacePoint::Boundary(PointRef::EdgePoint { vedge, .. })) => self
                .vedges
                .get(*vedge as usize)
                .map_or(&[], |f| f.as_slice()),
            _ => &[],
        }
    }
}

/// Mesh one face (see the module docs). `edges` are the patch's discretized virtual edges,
/// `size` the patch's field.
pub fn mesh_face(
    input: &PartitionInput,
    p: &Partitioned,
    job: FaceJob,
    edges: &[EdgeDiscretization],
    size: &SizeField,
    o: &RemeshOptions,
) -> Result<FaceMesh, String> {
    let FaceJob {
        face,
        uv,
        boundary: b,
        boundary_faces,
    } = job;
    let vf = p
        .partition
        .faces
        .get(face)
        .ok_or_else(|| format!("face {face} is not in the partition"))?;
    if uv.tris.len() != vf.facets.len() {
        return Err(format!(
            "face {face}: its flattening has {} triangles for {} facets",
            uv.tris.len(),
            vf.facets.len()
        ));
    }
    let pos3 = &input.view.positions;
    let ix = UvIndex::build(&uv.uv, &uv.tris, &UvIndexOptions::default());
    // UV size per local vertex: s(v) / sqrt(A3/Auv) over its facets
    let nl = uv.uv.len();
    let (mut a3, mut a2) = (vec![0.0f64; nl], vec![0.0f64; nl]);
    for (t, tri) in uv.tris.iter().enumerate() {
        let [i, j, k] = tri.map(|x| x as usize);
        let area2 = 0.5 * (uv.uv[j] - uv.uv[i]).perp_dot(uv.uv[k] - uv.uv[i]).abs();
        let facet = vf.facets[t] as usize;
        let area3 = p.facets.area.get(facet).copied().unwrap_or(0.0);
        for v in [i, j, k] {
            a3[v] += area3;
            a2[v] += area2;
        }
    }
    let vsize: Vec<f64> = (0..nl)
        .map(|v| {
            let s = size.node[uv.nodes[v].idx()];
            let lambda = if a2[v] > 0.0 && a3[v] > 0.0 {
                (a3[v] / a2[v]).sqrt()
            } else {
                1.0
            };
            s / lambda
        })
        .collect();
    // a face whose UV size hardly varies (uniform field, near-isometric flattening: the common
    // case) gets a constant size, so the mesher does not locate every query
    let (vmin, vmax, vsum) = vsize
        .iter()
        .fold((f64::INFINITY, 0.0f64, 0.0), |(a, b, c), &x| {
            (a.min(x), b.max(x), c + x)
        });
    let uniform = (vmax <= vmin * UNIFORM_SIZE_RATIO).then(|| vsum / vsize.len().max(1) as f64);
    let uv_size = |q: DVec2| -> f64 {
        if let Some(s) = uniform {
            return s;
        }
        match ix.locate(q) {
            Some(h) => {
                let t = uv.tris[h.tri as usize];
                h.bary[0] * vsize[t[0] as usize]
                    + h.bary[1] * vsize[t[1] as usize]
                    + h.bary[2] * vsize[t[2] as usize]
            }
            None => size.target,
        }
    };
    let d = Domain2d {
        points: b.points.clone(),
        loops: b.loops.clone(),
        constraints: b.constraints.clone(),
        hard_points: b.hard_points.clone(),
    };
    let m = match &o.quad {
        None => {
            // the lattice size: the face's uniform size, else its interior's, where the field
            // is the target (away from the grading next to frozen edges, short segments...),
            // when it is uniform there
            let interior = uniform.or_else(|| {
                let (mut lo, mut hi, mut sum, mut n) = (f64::INFINITY, 0.0f64, 0.0, 0usize);
                for (v, &x) in vsize.iter().enumerate() {
                    if size.node[uv.nodes[v].idx()] == size.target {
                        (lo, hi, sum, n) = (lo.min(x), hi.max(x), sum + x, n + 1);
                    }
                }
                (n > 0 && hi <= lo * UNIFORM_SIZE_RATIO).then(|| sum / n as f64)
            });
            let mo = Mesh2dOptions {
                lattice: interior.filter(|_| o.lattice),
                ..o.mesh2d.clone()
            };
            triangulate(&d, &uv_size, &mo)
        }
        Some(q) => {
            // for quads: the cross field of the nearest loop side (its direction modulo a right
            // angle), and no smoothing towards equilateral triangles
            let cross = cross_field(&b.points, &b.loops);
            let at = |q: DVec2| cross_at(&cross, q);
            let mo = Mesh2dOptions {
                smoothing_passes: 0,
                valence_rounds: 0,
                improve_rounds: 0,
                angle_limit_deg: q.angle_limit_deg,
                ..o.mesh2d.clone()
            };
            triangulate_for_quads(&d, &uv_size, &at, &mo)
        }
    }
    .map_err(|e| format!("2D mesh: {e}"))?;
    let n_in = b.points.len();
    let mut report = FaceMeshReport {
        mesh2d: Some(m.report.clone()),
        ..Default::default()
    };
    // lift
    let lift3 = |k: u32| pos3[uv.nodes[k as usize].idx()];
    let mut points = Vec::with_capacity(m.points.len());
    let mut pos = Vec::with_capacity(m.points.len());
    let mut hit_tri = Vec::with_capacity(m.points.len());
    for (i, q) in m.points.iter().enumerate() {
        if i < n_in {
            let r = b.refs[i];
            let x = match r {
                PointRef::Node(n) => pos3[n.idx()],
                PointRef::EdgePoint { vedge, index } => edges
                    .get(vedge as usize)
                    .and_then(|e| e.pos.get(index as usize))
                    .copied()
                    .ok_or_else(|| {
                        format!("face {face}: boundary point {i} names a missing edge point")
                    })?,
            };
            points.push(FacePoint::Boundary(r));
            pos.push(x);
            hit_tri.push(ix.locate(*q).map_or(u32::MAX, |h| h.tri));
        } else {
            let (x, h) = ix
                .lift(*q, lift3)
                .ok_or_else(|| format!("face {face}: point {i} could not be lifted"))?;
            if h.clamped {
                report.clamped += 1;
            }
            points.push(FacePoint::Interior);
            pos.push(x);
            hit_tri.push(h.tri);
        }
    }
    let mut fm = FaceMesh {
        points,
        uv: m.points,
        pos,
        tris: m.tris,
        facet: Vec::new(),
        quads: Vec::new(),
        quad_facet: Vec::new(),
        copy_of: None,
        report,
    };
    let sj = |fm: &FaceMesh, t: &[u32; 3]| {
        tri_scaled_jacobian([
            fm.pos[t[0] as usize],
            fm.pos[t[1] as usize],
            fm.pos[t[2] as usize],
        ])
    };
    fm.report.lifted = stat(fm.tris.iter().map(|t| sj(&fm, t)));
    // locked edges: loop sides and constraints
    let locked = locked_sides(b);
    // (for quads the triangles are halves of squares: the recombination smooths them as quads)
    let passes = if o.quad.is_some() {
        0
    } else {
        o.smoothing_passes
    };
    let shared = |m: &FaceMesh, c: u32, d: u32| shared_side(boundary_faces, face, m, c, d);
    let rounds = FlipSmooth {
        passes,
        locked: &locked,
        n_in,
        ix: &ix,
        uv,
        within: None,
    };
    rounds.run(&mut fm, shared, lift3, &mut hit_tri, None);
    if o.quad.is_none() && o.raise_mean {
        let all = vec![true; fm.uv.len()];
        fm.report.moves += raise_mean_face(
            p,
            &vf.facets,
            &ix,
            lift3,
            &mut fm,
            n_in,
            &all,
            f64::INFINITY,
        );
    }
    fm.report.scaled_jacobian = stat(fm.tris.iter().map(|t| sj(&fm, t)));
    set_templates(p, &vf.facets, &ix, &mut fm);
    Ok(fm)
}

/// The mean-raising moves ([`crate::systems::quad::raise_mean_tris`]) of a triangle face's new
/// points (index `>= n_in`, set in `active`), on the face's surface map (`ix`, `lift3`, the
/// oriented normals of its `facets`); `outside_min` is the worst triangle of the face that is
/// not in `fm` (`f64::INFINITY` when `fm` is the whole face). Returns the moves kept.
#[allow(clippy::too_many_arguments)]
fn raise_mean_face(
    p: &Partitioned,
    facets: &[u32],
    ix: &UvIndex,
    lift3: impl Fn(u32) -> DVec3,
    fm: &mut FaceMesh,
    n_in: usize,
    active: &[bool],
    outside_min: f64,
) -> usize {
    let up = facet_up(p, facets);
    let map = crate::systems::quad::FaceMap {
        ix,
        lift3: &lift3,
        up: &up,
    };
    crate::systems::quad::raise_mean_tris(
        &fm.tris,
        &mut fm.uv,
        &mut fm.pos,
        n_in,
        active,
        &map,
        outside_min,
    )
}

/// Each triangle's template (the original facet under its UV centroid; its element gives the
/// part and properties) and the count of triangles whose 3D normal opposes it.
fn set_templates(p: &Partitioned, facets: &[u32], ix: &UvIndex, fm: &mut FaceMesh) {
    let mut facet = Vec::with_capacity(fm.tris.len());
    let mut inverted = 0;
    for t in fm.tris.iter() {
        let c = (fm.uv[t[0] as usize] + fm.uv[t[1] as usize] + fm.uv[t[2] as usize]) / 3.0;
        let lt = ix.locate(c).map_or(0, |h| h.tri) as usize;
        let f = facets[lt];
        let n3 = (fm.pos[t[1] as usize] - fm.pos[t[0] as usize])
            .cross(fm.pos[t[2] as usize] - fm.pos[t[0] as usize]);
        if n3.dot(oriented_normal(p, f)) < 0.0 {
            inverted += 1;
        }
        facet.push(f);
    }
    fm.report.inverted = inverted;
    fm.facet = facet;
}

/// Flip and smooth a face's new points again after its boundary points slid
/// ([`crate::systems::slide`]): step 3 of [`mesh_face`], `o.smoothing_passes` rounds of flips
/// and smoothing of the points within [`RESMOOTH_RINGS`] of the `moved` ones, then the
/// mean-raising moves of the same points when `o.raise_mean`; then set the templates of the
/// triangles that may have changed again. Smoothing only there, as for quads, is faster and
/// keeps the mean-raising moves made away from the sliding: smoothing the whole face again undid
/// some of them (shared decks' 28 triangle rows: means +0 to +0.0024, every minimum the same;
/// 1M-shell deck: the slide stage 1.29-1.54 -> 1.03-1.24 s).
///
/// The rounds run on the part of the face where they can change something, not on the whole
/// face: the triangles with a point in the *inner* set, the points of the triangles that touch
/// a *seed* (a point smoothed, or a point of a triangle below [`IMPROVE_ABOVE`], where a flip
/// may start), with the face's points and triangles in their order, so a flip or a move there
/// is decided as over the whole face. Only triangles of inner points are flipped: every inner
/// point's whole star is in the part, so a flip sees every side it could duplicate. The
/// mean-raising test takes the worst triangle outside the part as well, so it is the whole
/// face's. A large face whose boundary points slid no longer pays for its whole mesh (generated
/// 1M-shell deck: each of its 8 faces has about 290k triangles and 1100 slid points).
#[allow(clippy::too_many_arguments)]
fn resmooth_face(
    input: &PartitionInput,
    p: &Partitioned,
    boundary_faces: &BoundaryFaces,
    face: usize,
    uv: &FaceUv,
    b: &FaceBoundary2d,
    fm: &mut FaceMesh,
    o: &RemeshOptions,
    moved: &[u32],
) {
    let Some(vf) = p.partition.faces.get(face) else {
        return;
    };
    let pos3 = &input.view.positions;
    let ix = UvIndex::build(&uv.uv, &uv.tris, &UvIndexOptions::default());
    let lift3 = |k: u32| pos3[uv.nodes[k as usize].idx()];
    let near = near_points(fm, moved);
    let n = fm.points.len();
    // each triangle's quality, measured once: the triangles outside the part keep theirs
    let sj = |fm: &FaceMesh, t: &[u32; 3]| tri_scaled_jacobian(t.map(|k| fm.pos[k as usize]));
    let mut tq: Vec<f64> = fm.tris.iter().map(|t| sj(fm, t)).collect();
    // the seeds: the points smoothed, and the points of every triangle a flip may start from
    // (below IMPROVE_ABOVE, wherever it is in the face)
    let mut seed = near.clone();
    for (t, &q) in fm.tris.iter().zip(&tq) {
        if q < IMPROVE_ABOVE {
            for &k in t {
                seed[k as usize] = true;
            }
        }
    }
    let mut inner = seed.clone();
    for t in &fm.tris {
        if t.iter().any(|&k| seed[k as usize]) {
            for &k in t {
                inner[k as usize] = true;
            }
        }
    }
    let part: Vec<u32> = (0..fm.tris.len() as u32)
        .filter(|&t| fm.tris[t as usize].iter().any(|&k| inner[k as usize]))
        .collect();
    let mut local = vec![u32::MAX; n];
    for &t in &part {
        for &k in &fm.tris[t as usize] {
            local[k as usize] = 0;
        }
    }
    let mut orig: Vec<u32> = Vec::new();
    for (k, l) in local.iter_mut().enumerate() {
        if *l == 0 {
            *l = orig.len() as u32;
            orig.push(k as u32);
        }
    }
    let templated = fm.facet.len() == fm.tris.len();
    let upside_down = |fm: &FaceMesh, t: usize, f: u32| {
        let t = fm.tris[t];
        let n3 = (fm.pos[t[1] as usize] - fm.pos[t[0] as usize])
            .cross(fm.pos[t[2] as usize] - fm.pos[t[0] as usize]);
        n3.dot(oriented_normal(p, f)) < 0.0
    };
    let inverted_before = if templated {
        part.iter()
            .filter(|&&t| upside_down(fm, t as usize, fm.facet[t as usize]))
            .count()
    } else {
        0
    };
    let mut sub = FaceMesh {
        points: orig.iter().map(|&k| fm.points[k as usize]).collect(),
        uv: orig.iter().map(|&k| fm.uv[k as usize]).collect(),
        pos: orig.iter().map(|&k| fm.pos[k as usize]).collect(),
        tris: part
            .iter()
            .map(|&t| fm.tris[t as usize].map(|k| local[k as usize]))
            .collect(),
        ..Default::default()
    };
    let sub_near: Vec<bool> = orig.iter().map(|&k| near[k as usize]).collect();
    let sub_inner: Vec<bool> = orig.iter().map(|&k| inner[k as usize]).collect();
    // the boundary points come first, in the part as in the face
    let n_in = boundary_points(&sub);
    // only the points near the moved ones are smoothed, so only they are located
    let mut hit_tri: Vec<u32> = sub
        .uv
        .iter()
        .zip(&sub_near)
        .map(|(&q, &nr)| {
            nr.then(|| ix.locate(q))
                .flatten()
                .map_or(u32::MAX, |h| h.tri)
        })
        .collect();
    let locked: rustc_hash::FxHashSet<(u32, u32)> = locked_sides(b)
        .into_iter()
        .filter_map(|(a, c)| {
            let (a, c) = (*local.get(a as usize)?, *local.get(c as usize)?);
            (a != u32::MAX && c != u32::MAX).then_some((a, c))
        })
        .collect();
    let shared = |m: &FaceMesh, c: u32, d: u32| shared_side(boundary_faces, face, m, c, d);
    let rounds = FlipSmooth {
        passes: o.smoothing_passes,
        locked: &locked,
        n_in,
        ix: &ix,
        uv,
        within: Some(&sub_inner),
    };
    rounds.run(&mut sub, shared, lift3, &mut hit_tri, Some(&sub_near));
    if o.raise_mean {
        let mut in_part = vec![false; fm.tris.len()];
        for &t in &part {
            in_part[t as usize] = true;
        }
        let outside_min = tq
            .iter()
            .zip(&in_part)
            .filter(|(_, &i)| !i)
            .fold(f64::INFINITY, |lo, (&q, _)| lo.min(q));
        sub.report.moves += raise_mean_face(
            p,
            &vf.facets,
            &ix,
            lift3,
            &mut sub,
            n_in,
            &sub_near,
            outside_min,
        );
    }
    // back into the face: the part's points, and its triangles in their places (a flip
    // rewrites two triangles in place)
    for (i, &k) in orig.iter().enumerate() {
        fm.uv[k as usize] = sub.uv[i];
        fm.pos[k as usize] = sub.pos[i];
    }
    for (j, &t) in part.iter().enumerate() {
        fm.tris[t as usize] = sub.tris[j].map(|l| orig[l as usize]);
        tq[t as usize] = sj(fm, &fm.tris[t as usize]);
    }
    fm.report.flips += sub.report.flips;
    fm.report.moves += sub.report.moves;
    fm.report.scaled_jacobian = stat(tq.iter().copied());
    if templated {
        set_templates(p, &vf.facets, &ix, &mut sub);
        for (j, &t) in part.iter().enumerate() {
            fm.facet[t as usize] = sub.facet[j];
        }
        fm.report.inverted =
            fm.report.inverted - inverted_before.min(fm.report.inverted) + sub.report.inverted;
    } else {
        set_templates(p, &vf.facets, &ix, fm);
    }
}

type CrossSides =
    rstar::RTree<rstar::primitives::GeomWithData<rstar::primitives::Line<[f64; 2]>, DVec2>>;

/// Loop sides that set the cross field at a point (`cross_at`).
pub const CROSS_FIELD_SIDES: usize = 12;

/// The cross field at `q` (the angle of one of its four directions, radians): the mean of the
/// 4-fold symmetric directions of the [`CROSS_FIELD_SIDES`] nearest loop sides, each weighted
/// by its length over its squared distance (plus a small regularisation), so the field follows
/// the boundary next to it and turns smoothly between boundaries instead of jumping where the
/// nearest side changes.
fn cross_at(sides: &CrossSides, q: DVec2) -> f64 {
    let mut sum = DVec2::ZERO;
    let mut first = None;
    for (s, d2) in sides
        .nearest_neighbor_iter_with_distance_2(&[q.x, q.y])
        .take(CROSS_FIELD_SIDES)
    {
        let len2 = s.data.length();
        let eps2 = 1e-4 * len2 * len2;
        sum += s.data / (d2 + eps2);
        first.get_or_insert(s.data);
    }
    let v = if sum.length_squared() > 0.0 {
        sum
    } else {
        first.unwrap_or(DVec2::X)
    };
    v.y.atan2(v.x) / 4.0
}

/// The loop sides of a face's boundary in UV, each with its direction as a 4-fold symmetric
/// vector times its length, for the cross field of a mesh for quads (`cross_at`).
fn cross_field(pts: &[DVec2], loops: &[Vec<u32>]) -> CrossSides {
    let mut sides = Vec::new();
    for l in loops {
        for k in 0..l.len() {
            let (a, b) = (pts[l[k] as usize], pts[l[(k + 1) % l.len()] as usize]);
            let d = b - a;
            if d.length_squared().is_nan() || d.length_squared() <= 0.0 {
                continue;
            }
            // the side's direction as a 4-fold symmetric vector (cos 4θ, sin 4θ), weighted by
            // its length
            let th = 4.0 * d.y.atan2(d.x);
            sides.push(rstar::primitives::GeomWithData::new(
                rstar::primitives::Line::new([a.x, a.y], [b.x, b.y]),
                DVec2::new(th.cos(), th.sin()) * d.length(),
            ));
        }
    }
    rstar::RTree::bulk_load(sides)
}

/// Recombine face `f`'s triangles into quads ([`recombine`]) in its flattening `uv`, with the
/// loop sides and constraints of its boundary `b` locked and its boundary points fixed; the
/// points the doublet removal drops are removed (later points renumbered), and every element
/// takes the facet under its UV centroid as template.
fn recombine_face(
    input: &PartitionInput,
    p: &Partitioned,
    f: usize,
    uv: &FaceUv,
    b: &FaceBoundary2d,
    m: &mut FaceMesh,
    o: &QuadOptions,
) {
    let Some(vf) = p.partition.faces.get(f) else {
        return;
    };
    let n_fixed = boundary_points(m);
    let locked = locked_sides(b);
    with_face_map(input, p, &vf.facets, uv, |ix, map| {
        let mut r = recombine(&m.tris, &mut m.uv, &mut m.pos, n_fixed, &locked, map, o);
        // a four-sided face: its mapped grid, when it is at least as good
        if let Some(g) =
            mappable(b, m, n_fixed).and_then(|lp| mapped(lp, &m.uv, &m.pos, n_fixed, map, o))
        {
            let (r_min, r_mean) = quad_min_mean(&r.quads, &m.pos);
            r.report.mapped_grid = Some(g.grid);
            if g.quality.0 >= r_min.min(crate::systems::quad::SPLIT_BELOW) && g.quality.1 >= r_mean
            {
                r.report.mapped = true;
                r.report.quads = g.quads.len();
                r.report.triangles = 0;
                r.tris.clear();
                r.quads = g.quads;
                r.keep = vec![true; g.uv.len()];
                m.uv = g.uv;
                m.pos = g.pos;
                m.points.truncate(n_fixed);
            }
        }
        // points the all-quad chords added are the face's own
        m.points.resize(m.uv.len(), FacePoint::Interior);
        // drop the removed points
        let mut new_id = vec![u32::MAX; m.points.len()];
        let mut next = 0u32;
        for (i, &k) in r.keep.iter().enumerate() {
            if k {
                new_id[i] = next;
                next += 1;
            }
        }
        if (next as usize) < m.points.len() {
            retain_kept(&mut m.points, &r.keep);
            retain_kept(&mut m.uv, &r.keep);
            retain_kept(&mut m.pos, &r.keep);
        }
        let renum = |k: u32| new_id[k as usize];
        m.tris = r.tris.iter().map(|t| t.map(renum)).collect();
        m.quads = r.quads.iter().map(|q| q.map(renum)).collect();
        finish_recombined(p, &vf.facets, ix, m);
        m.report.quad = Some(r.report);
    });
}

/// The loop of a face that may be meshed by [`mapped`]: one loop holding every boundary
/// point (no constraint, no hard point inside), each a different global point (not the two
/// sides of a cut), all of them the face's first `n_fixed` points.
fn mappable<'a>(b: &'a FaceBoundary2d, m: &FaceMesh, n_fixed: usize) -> Option<&'a [u32]> {
    let [lp] = b.loops.as_slice() else {
        return None;
    };
    if !b.constraints.is_empty()
        || !b.hard_points.is_empty()
        || lp.len() != b.points.len()
        || n_fixed != b.points.len()
        || m.points.len() < n_fixed
    {
        return None;
    }
    let mut refs: Vec<PointRef> = b.refs.clone();
    refs.sort_unstable();
    refs.dedup();
    (refs.len() == b.refs.len()).then_some(lp.as_slice())
}

/// Run `job` with face `uv`'s UV index and the [`FaceMap`] the quad stages lift and orient
/// through (`facets`: the face's facets, in the order of `uv`'s triangles).
/// The oriented normal of the original facet under a triangle of a face's flattening (`facets`
/// maps its triangles to facets): [`FaceMap::up`].
fn facet_up<'a>(p: &'a Partitioned, facets: &'a [u32]) -> impl Fn(u32) -> DVec3 + 'a {
    move |t: u32| {
        facets
            .get(t as usize)
            .map_or(DVec3::ZERO, |&f| oriented_normal(p, f))
    }
}

fn with_face_map<R>(
    input: &PartitionInput,
    p: &Partitioned,
    facets: &[u32],
    uv: &FaceUv,
    job: impl FnOnce(&UvIndex, &FaceMap) -> R,
) -> R {
    let pos3 = &input.view.positions;
    let ix = UvIndex::build(&uv.uv, &uv.tris, &UvIndexOptions::default());
    let lift3 = |k: u32| pos3[uv.nodes[k as usize].idx()];
    let up = facet_up(p, facets);
    let map = FaceMap {
        ix: &ix,
        lift3: &lift3,
        up: &up,
    };
    job(&ix, &map)
}

/// A recombined face's templates (the original facet under each element's UV centroid), its
/// triangles' and quads' 3D scaled Jacobian and its count of inverted elements.
fn finish_recombined(p: &Partitioned, facets: &[u32], ix: &UvIndex, m: &mut FaceMesh) {
    let facet_at = |c: DVec2| {
        let lt = ix.locate(c).map_or(0, |h| h.tri) as usize;
        facets.get(lt).copied().unwrap_or(0)
    };
    m.facet = m
        .tris
        .iter()
        .map(|t| facet_at(t.iter().map(|&k| m.uv[k as usize]).sum::<DVec2>() / 3.0))
        .collect();
    m.quad_facet = m
        .quads
        .iter()
        .map(|q| facet_at(q.iter().map(|&k| m.uv[k as usize]).sum::<DVec2>() / 4.0))
        .collect();
    m.report.scaled_jacobian = stat(
        m.tris
            .iter()
            .map(|t| tri_scaled_jacobian(t.map(|k| m.pos[k as usize]))),
    );
    m.report.quad_scaled_jacobian = stat(
        m.quads
            .iter()
            .map(|q| quad_scaled_jacobian(q.map(|k| m.pos[k as usize]))),
    );
    // elements whose 3D normal opposes their template facet's
    let facet_normal = |f: u32| oriented_normal(p, f);
    let x = |k: u32| m.pos[k as usize];
    m.report.inverted = m
        .tris
        .iter()
        .zip(&m.facet)
        .filter(|(t, &f)| {
            (x(t[1]) - x(t[0]))
                .cross(x(t[2]) - x(t[0]))
                .dot(facet_normal(f))
                < 0.0
        })
        .count()
        + m.quads
            .iter()
            .zip(&m.quad_facet)
            .filter(|(q, &f)| {
                (x(q[2]) - x(q[0]))
                    .cross(x(q[3]) - x(q[1]))
                    .dot(facet_normal(f))
                    < 0.0
            })
            .count();
}

/// The points of face mesh `m` within [`RESMOOTH_RINGS`] element rings of the points `moved`.
fn near_points(m: &FaceMesh, moved: &[u32]) -> Vec<bool> {
    let mut near = vec![false; m.points.len()];
    for &k in moved {
        if let Some(x) = near.get_mut(k as usize) {
            *x = true;
        }
    }
    for _ in 0..RESMOOTH_RINGS {
        let mut next = near.clone();
        let els = m
            .tris
            .iter()
            .map(|t| &t[..])
            .chain(m.quads.iter().map(|q| &q[..]));
        for e in els {
            if e.iter().any(|&k| near[k as usize]) {
                for &k in e {
                    next[k as usize] = true;
                }
            }
        }
        near = next;
    }
    near
}

/// Smooth a recombined face's new points within [`RESMOOTH_RINGS`] element rings of the
/// `moved` points again ([`crate::systems::quad`]'s smoothing and worst-first moves) after its
/// boundary points slid ([`crate::systems::slide`]), then set its templates and quality again.
fn resmooth_recombined(
    input: &PartitionInput,
    p: &Partitioned,
    face: usize,
    uv: &FaceUv,
    m: &mut FaceMesh,
    moved: &[u32],
    qo: &crate::systems::quad::QuadOptions,
) {
    let Some(vf) = p.partition.faces.get(face) else {
        return;
    };
    let n_fixed = boundary_points(m);
    let near = near_points(m, moved);
    with_face_map(input, p, &vf.facets, uv, |ix, map| {
        let moves = crate::systems::quad::resmooth(
            &m.tris, &m.quads, &mut m.uv, &mut m.pos, n_fixed, &near, map, qo,
        );
        if let Some(q) = m.report.quad.as_mut() {
            q.moves += moves;
        }
        finish_recombined(p, &vf.facets, ix, m);
    });
}

/// The sides of a face's boundary that must stay edges: its loop sides and constraints, as
/// `(min, max)` point pairs.
fn locked_sides(b: &FaceBoundary2d) -> rustc_hash::FxHashSet<(u32, u32)> {
    let mut locked: rustc_hash::FxHashSet<(u32, u32)> = Default::default();
    let lk = |a: u32, b: u32| (a.min(b), a.max(b));
    for l in &b.loops {
        for k in 0..l.len() {
            locked.insert(lk(l[k], l[(k + 1) % l.len()]));
        }
    }
    for c in &b.constraints {
        locked.insert(lk(c[0], c[1]));
    }
    locked
}

/// The unit normal of facet `f` as its face uses it (reversed where the face flips it; zero for
/// a facet the partition does not have).
pub(crate) fn oriented_normal(p: &Partitioned, f: u32) -> DVec3 {
    let n = p
        .facets
        .normal
        .get(f as usize)
        .copied()
        .unwrap_or(DVec3::ZERO);
    if p.partition.flip.get(f as usize).copied().unwrap_or(false) {
        -n
    } else {
        n
    }
}

/// After the boundary sliding, a face (recombined or of triangles) is smoothed again this many
/// element rings around the points that moved.
pub const RESMOOTH_RINGS: usize = 3;

/// The number of a face mesh's boundary points (they come first).
fn boundary_points(m: &FaceMesh) -> usize {
    m.points
        .iter()
        .take_while(|q| matches!(q, FacePoint::Boundary(_)))
        .count()
}

/// Keep the items whose flag is set.
fn retain_kept<T>(v: &mut Vec<T>, keep: &[bool]) {
    let mut i = 0;
    v.retain(|_| {
        i += 1;
        keep.get(i - 1).copied().unwrap_or(true)
    });
}

/// A new point closer than this fraction of the target size to a neighbour it shares an edge
/// with is merged into it (`collapse_coincident`): the stitch would refuse the two as
/// duplicate nodes, and their edge is degenerate.
pub const COINCIDENT_RATIO: f64 = 1e-6;

/// Merge every new point (index `>= n_in`) that lies within `tol` (3D) of a neighbour into that
/// neighbour: the triangles on their edge are dropped (with their templates, when set), the
/// others take the neighbour, and the point is removed (later points renumbered). A merge that
/// would turn a triangle clockwise in UV (exact) is not made. Returns the points merged.
fn collapse_coincident(fm: &mut FaceMesh, n_in: usize, tol: f64) -> usize {
    if tol.is_nan() || tol <= 0.0 {
        return 0;
    }
    let mut gone = vec![false; fm.points.len()];
    let mut refused: Vec<(usize, usize)> = Vec::new();
    let mut merged = 0;
    loop {
        let mut pair = None;
        'find: for t in &fm.tris {
            for k in 0..3 {
                let (a, b) = (t[k] as usize, t[(k + 1) % 3] as usize);
                if fm.pos[a].distance(fm.pos[b]) < tol
                    && !refused.contains(&(a, b))
                    && !refused.contains(&(b, a))
                {
                    if a >= n_in {
                        pair = Some((a, b));
                        break 'find;
                    } else if b >= n_in {
                        pair = Some((b, a));
                        break 'find;
                    }
                }
            }
        }
        let Some((v, w)) = pair else { break };
        let (v32, w32) = (v as u32, w as u32);
        let drop = |t: &[u32; 3]| t.contains(&v32) && t.contains(&w32);
        let new_tris: Vec<[u32; 3]> = fm
            .tris
            .iter()
            .filter(|t| !drop(t))
            .map(|t| t.map(|k| if k == v32 { w32 } else { k }))
            .collect();
        let ok = new_tris.iter().all(|t| {
            !t.contains(&w32)
                || orient(
                    fm.uv[t[0] as usize],
                    fm.uv[t[1] as usize],
                    fm.uv[t[2] as usize],
                ) > 0.0
        });
        if !ok {
            refused.push((v, w));
            continue;
        }
        if fm.facet.len() == fm.tris.len() {
            fm.facet = fm
                .tris
                .iter()
                .zip(&fm.facet)
                .filter(|(t, _)| !drop(t))
                .map(|(_, &f)| f)
                .collect();
        }
        fm.tris = new_tris;
        gone[v] = true;
        merged += 1;
    }
    if merged > 0 {
        let mut map = vec![u32::MAX; fm.points.len()];
        let mut next = 0u32;
        for (i, g) in gone.iter().enumerate() {
            if !g {
                map[i] = next;
                next += 1;
            }
        }
        let keep = |i: &usize| !gone[*i];
        fm.points = (0..fm.points.len())
            .filter(keep)
            .map(|i| fm.points[i])
            .collect();
        fm.uv = (0..fm.uv.len()).filter(keep).map(|i| fm.uv[i]).collect();
        fm.pos = (0..fm.pos.len()).filter(keep).map(|i| fm.pos[i]).collect();
        for t in fm.tris.iter_mut() {
            *t = t.map(|k| map[k as usize]);
        }
    }
    merged
}

/// Whether the mesh of a face other than `face` may join the points `c` and `d` of `fm` by a
/// side too, so that a flip making the side `c`–`d` here could make a non-manifold edge (the
/// stitch would refuse the patch): both are boundary points of some other face.
fn shared_side(bf: &BoundaryFaces, face: usize, fm: &FaceMesh, c: u32, d: u32) -> bool {
    let fd = bf.of(fm.points.get(d as usize));
    bf.of(fm.points.get(c as usize))
        .iter()
        .any(|&g| g as usize != face && fd.contains(&g))
}

/// One pass of 3D-measured edge flips; returns the flips made. `shared(fm, c, d)` tells a new
/// side `c`–`d` that another face's mesh may have too (see [`shared_side`]): such a flip is left.
/// With `within`, only two triangles whose points are all set in it are flipped.
fn flip_pass(
    fm: &mut FaceMesh,
    locked: &rustc_hash::FxHashSet<(u32, u32)>,
    shared: impl Fn(&FaceMesh, u32, u32) -> bool,
    within: Option<&[bool]>,
) -> usize {
    let inside = |t: [u32; 3]| within.is_none_or(|w| t.iter().all(|&k| w[k as usize]));
    let q = |pos: &[DVec3], a: u32, b: u32, c: u32| {
        tri_scaled_jacobian([pos[a as usize], pos[b as usize], pos[c as usize]])
    };
    let tq: Vec<f64> = fm
        .tris
        .iter()
        .map(|t| q(&fm.pos, t[0], t[1], t[2]))
        .collect();
    // a flip needs a triangle below the threshold on one side
    if !tq.iter().any(|&x| x < IMPROVE_ABOVE) {
        return 0;
    }
    // the triangles at the pass's start, and each point's star among them (ascending): the
    // triangle on a directed side and the sides that exist are looked up in these, as of the
    // start of the pass (a flipped triangle is not visited again in it)
    let orig = fm.tris.clone();
    let (off, star) = point_stars(&orig, fm.pos.len(), <[u32; 3]>::as_slice);
    let star_of = |v: u32| &star[off[v as usize] as usize..off[v as usize + 1] as usize];
    // the triangle with directed side x -> y (the last one, as a map filled in order would keep)
    let on_side = |x: u32, y: u32| {
        star_of(x).iter().rev().copied().find(|&t| {
            let t = orig[t as usize];
            (0..3).any(|k| t[k] == x && t[(k + 1) % 3] == y)
        })
    };
    let joined = |x: u32, y: u32| star_of(x).iter().any(|&t| orig[t as usize].contains(&y));
    // the points of a triangle below the threshold: a side whose two ends are not both such
    // points has no such triangle on either side, and is passed without looking up its other
    // triangle (most sides of a large face)
    let mut poor_point = vec![false; fm.pos.len()];
    for (t, &x) in orig.iter().zip(&tq) {
        if x < IMPROVE_ABOVE {
            for &v in t {
                poor_point[v as usize] = true;
            }
        }
    }
    // every locked side joins two boundary points, which come first
    let lock_max = locked.iter().map(|&(_, b)| b).max();
    let mut dirty = vec![false; fm.tris.len()];
    let mut flips = 0;
    for t1 in 0..fm.tris.len() {
        if dirty[t1] || !inside(fm.tris[t1]) {
            continue;
        }
        for k in 0..3 {
            let [a, b, c] = [
                fm.tris[t1][k],
                fm.tris[t1][(k + 1) % 3],
                fm.tris[t1][(k + 2) % 3],
            ];
            if lock_max.is_some_and(|m| a.max(b) <= m) && locked.contains(&(a.min(b), a.max(b))) {
                continue;
            }
            if tq[t1] >= IMPROVE_ABOVE && !(poor_point[a as usize] && poor_point[b as usize]) {
                continue;
            }
            let Some(t2) = on_side(b, a) else { continue };
            let t2 = t2 as usize;
            if t2 == t1 || dirty[t2] {
                continue;
            }
            let tt = fm.tris[t2];
            if !inside(tt) {
                continue;
            }
            let Some(j) = (0..3).find(|&j| tt[j] == b && tt[(j + 1) % 3] == a) else {
                continue;
            };
            let d = tt[(j + 2) % 3];
            if d == c || tq[t1].min(tq[t2]) >= IMPROVE_ABOVE {
                continue;
            }
            // new triangles (a, d, c) and (d, b, c): valid in UV?
            let uv = &fm.uv;
            if orient(uv[a as usize], uv[d as usize], uv[c as usize]) <= 0.0
                || orient(uv[d as usize], uv[b as usize], uv[c as usize]) <= 0.0
            {
                continue;
            }
            // the new edge must not exist already, here nor in another face's mesh
            if joined(c, d) || shared(fm, c, d) {
                continue;
            }
            let old = tq[t1].min(tq[t2]);
            let new = q(&fm.pos, a, d, c).min(q(&fm.pos, d, b, c));
            if new > old + 1e-9 {
                fm.tris[t1] = [a, d, c];
                fm.tris[t2] = [d, b, c];
                dirty[t1] = true;
                dirty[t2] = true;
                flips += 1;
                break;
            }
        }
    }
    flips
}

/// Rounds of a flip pass and a smoothing pass over a face's triangles (step 3 of
/// [`mesh_face`], and again in [`resmooth_face`]), at most `passes`, until a round changes
/// nothing; the flips and moves are counted in the face's report.
struct FlipSmooth<'a> {
    passes: usize,
    /// Sides that are never flipped ([`locked_sides`]).
    locked: &'a rustc_hash::FxHashSet<(u32, u32)>,
    /// The boundary points (they come first) never move.
    n_in: usize,
    ix: &'a UvIndex,
    uv: &'a FaceUv,
    /// Only the triangles whose three points are set here are flipped (`None`: every one).
    within: Option<&'a [bool]>,
}

impl FlipSmooth<'_> {
    /// Run the rounds: `shared` tells a side two faces share (never flipped), `hit_tri` is each
    /// point's facet of the flattening (kept up to date), `only` the points smoothed (`None`:
    /// every new point).
    fn run(
        &self,
        fm: &mut FaceMesh,
        shared: impl Fn(&FaceMesh, u32, u32) -> bool,
        lift3: impl Fn(u32) -> DVec3 + Copy,
        hit_tri: &mut [u32],
        only: Option<&[bool]>,
    ) {
        for _ in 0..self.passes {
            let f = flip_pass(fm, self.locked, &shared, self.within);
            let mv = smooth_pass(
                fm,
                self.n_in,
                self.ix,
                &self.uv.uv,
                &self.uv.tris,
                lift3,
                hit_tri,
                only,
            );
            fm.report.flips += f;
            fm.report.moves += mv;
            if f == 0 && mv == 0 {
                break;
            }
        }
    }
}

/// One Gauss–Seidel pass of smoothing the new points (index `>= n_in`; with `only`, those
/// flagged in it); returns the moves made.
#[allow(clippy::too_many_arguments)]
fn smooth_pass(
    fm: &mut FaceMesh,
    n_in: usize,
    ix: &UvIndex,
    luv: &[DVec2],
    ltris: &[[u32; 3]],
    lift3: impl Fn(u32) -> DVec3 + Copy,
    hit_tri: &mut [u32],
    only: Option<&[bool]>,
) -> usize {
    let n = fm.uv.len();
    if n <= n_in {
        return 0;
    }
    let (off, star) = point_stars(&fm.tris, n, <[u32; 3]>::as_slice);
    let mut moves = 0;
    let mut nb: SmallVec<[u32; 16]> = SmallVec::new();
    for v in n_in..n {
        if only.is_some_and(|m| !m[v]) {
            continue;
        }
        let st = &star[off[v] as usize..off[v + 1] as usize];
        if st.is_empty() {
            continue;
        }
        let qmin = |pos: &[DVec3], pv: DVec3| {
            st.iter()
                .map(|&t| {
                    let t = fm.tris[t as usize];
                    let p = t.map(|k| if k as usize == v { pv } else { pos[k as usize] });
                    tri_scaled_jacobian(p)
                })
                .fold(f64::INFINITY, f64::min)
        };
        let q0 = qmin(&fm.pos, fm.pos[v]);
        if q0 >= IMPROVE_ABOVE {
            continue;
        }
        nb.clear();
        for &t in st {
            for &k in &fm.tris[t as usize] {
                if k as usize != v && !nb.contains(&k) {
                    nb.push(k);
                }
            }
        }
        let target: DVec3 = nb.iter().map(|&k| fm.pos[k as usize]).sum::<DVec3>() / nb.len() as f64;
        let d3 = target - fm.pos[v];
        // pull the 3D step back to UV through the facet's Jacobian J (3×2): dUV = (JᵀJ)⁻¹ Jᵀ d3
        let Some(&lt) = ltris.get(hit_tri[v] as usize) else {
            continue;
        };
        let (u0, u1, u2) = (
            luv[lt[0] as usize],
            luv[lt[1] as usize],
            luv[lt[2] as usize],
        );
        let (p0, p1, p2) = (lift3(lt[0]), lift3(lt[1]), lift3(lt[2]));
        let du = [u1 - u0, u2 - u0];
        let det = du[0].perp_dot(du[1]);
        if det.abs() < 1e-300 {
            continue;
        }
        // J = [p1-p0, p2-p0] · inv([du0 du1])
        let inv = [
            DVec2::new(du[1].y, -du[0].y) / det,
            DVec2::new(-du[1].x, du[0].x) / det,
        ]; // columns of the inverse
        let e = [p1 - p0, p2 - p0];
        let j0 = e[0] * inv[0].x + e[1] * inv[0].y; // J column 0 (d/du)
        let j1 = e[0] * inv[1].x + e[1] * inv[1].y; // J column 1 (d/dv)
        let (g00, g01, g11) = (j0.dot(j0), j0.dot(j1), j1.dot(j1));
        let gd = g00 * g11 - g01 * g01;
        if gd.abs() < 1e-300 {
            continue;
        }
        let (b0, b1) = (j0.dot(d3), j1.dot(d3));
        let duv = DVec2::new(g11 * b0 - g01 * b1, g00 * b1 - g01 * b0) / gd;
        if !duv.is_finite() {
            continue;
        }
        let uv0 = fm.uv[v];
        let mut step = 1.0;
        for _ in 0..3 {
            let cand = uv0 + duv * step;
            step *= 0.5;
            let ok_uv = st.iter().all(|&t| {
                let t = fm.tris[t as usize];
                let q = t.map(|k| {
                    if k as usize == v {
                        cand
                    } else {
                        fm.uv[k as usize]
                    }
                });
                orient(q[0], q[1], q[2]) > 0.0
            });
            if !ok_uv {
                continue;
            }
            let Some((x, h)) = ix.lift(cand, lift3) else {
                continue;
            };
            if h.clamped {
                continue;
            }
            let q1 = qmin(&fm.pos, x);
            if q1 >= q0 {
                fm.uv[v] = cand;
                fm.pos[v] = x;
                hit_tri[v] = h.tri;
                moves += 1;
                break;
            }
        }
    }
    moves
}

// ---------------------------------------------------------------------------------------------
// The patch

/// Time and item count of one stage.
#[derive(Clone, Debug, Serialize)]
pub struct StageTime {
    /// Stage name.
    pub name: String,
    /// Wall time (s).
    pub seconds: f64,
    /// Items processed (facets, edges, faces or elements; see the name).
    pub items: usize,
}

/// Everything the remesh stages made for a patch.
#[derive(Clone, Debug)]
pub struct PatchRemesh {
    /// The size field.
    pub size: SizeField,
    /// The flattening (the partition may have been recut for it).
    pub domains: Domains,
    /// The discretization and the face boundaries.
    pub discretized: Discretized,
    /// One per face of the (recut) partition.
    pub faces: Vec<FaceOutcome>,
    /// Stage timings.
    pub stages: Vec<StageTime>,
    /// Chords split by [`split_shared_chords`].
    pub shared_chords_split: usize,
    /// Moves of points on cut edges made by [`smooth_cut_points`].
    pub cut_moves: usize,
    /// Per face of the (recut) partition: doubled ([`doubled_faces`]).
    pub doubled: Vec<bool>,
    /// The boundary sliding ([`slide_edge_points`]).
    pub slide: SlideReport,
    /// The sliver strips collapsed before the flattening ([`crate::systems::slivers`]).
    pub slivers: SliverReport,
}

/// Run the remesh stages on a partitioned patch (see the module docs). `p` is updated when the
/// flattening recuts faces.
pub fn remesh_faces(input: &PartitionInput, p: &mut Partitioned, o: &RemeshOptions) -> PatchRemesh {
    let mut stages = Vec::new();
    let t = Instant::now();
    let slivers = collapse_slivers(input, p, o.size * o.sliver_ratio, &o.partition);
    stages.push(StageTime {
        name: "sliver strips".into(),
        seconds: t.elapsed().as_secs_f64(),
        items: p.facets.tris.len(),
    });
    let t = Instant::now();
    let domains = flatten_patch(input, p, &o.partition, &o.flatten);
    stages.push(StageTime {
        name: "flatten".into(),
        seconds: t.elapsed().as_secs_f64(),
        items: p.facets.tris.len(),
    });
    let t = Instant::now();
    let narrow = o.narrow_face_factor.unwrap_or(if o.quad.is_some() {
        NARROW_FACE_FACTOR_QUAD
    } else {
        NARROW_FACE_FACTOR
    });
    let size = SizeField::build_with(input, p, o.size, o.transition, narrow, &[]);
    stages.push(StageTime {
        name: "size field".into(),
        seconds: t.elapsed().as_secs_f64(),
        items: input.view.positions.len(),
    });
    let t = Instant::now();
    let discretized = discretize_faces(
        input,
        p,
        &domains.faces,
        &|x| size.at_point(x),
        &o.discretize,
    );
    // the boundary's own spacing where it is finer than the field (virtual edges the
    // discretizer had to refine or keep, and short segments between kept nodes: a corner next to
    // a corner, a hard node on an edge) is a fine source; the edges are discretized once more in
    // that field, so the edges next to a short segment grade from it too, and the field the
    // faces are meshed in includes the sources of both discretizations
    let mut sources = Vec::new();
    short_segment_sources(p, &discretized, &size, &mut sources);
    let mut discretized = if sources.is_empty() {
        discretized
    } else {
        let size = SizeField::build_with(input, p, o.size, o.transition, narrow, &sources);
        discretize_faces(
            input,
            p,
            &domains.faces,
            &|x| size.at_point(x),
            &o.discretize,
        )
    };
    refined_sources(p, &discretized, &mut sources);
    let size = if sources.is_empty() {
        size
    } else {
        SizeField::build_with(input, p, o.size, o.transition, narrow, &sources)
    };
    stages.push(StageTime {
        name: "discretize".into(),
        seconds: t.elapsed().as_secs_f64(),
        items: p.partition.vedges.len(),
    });
    let t = Instant::now();
    let pr: &Partitioned = p;
    let twins = layer_twins(pr);
    let boundary_faces = BoundaryFaces::build(pr);
    let mut is_copy = vec![false; pr.partition.faces.len()];
    let mut is_source = vec![false; pr.partition.faces.len()];
    for &(c, g) in &twins {
        is_copy[c as usize] = true;
        is_source[g as usize] = true;
    }
    let faces: Vec<FaceOutcome> = (0..pr.partition.faces.len())
        .into_par_iter()
        .map(|f| match (&discretized.faces[f], domains.faces.get(f)) {
            _ if is_copy[f] => FaceOutcome::Failed("copy not made".into()),
            (Err(e), _) => FaceOutcome::Failed(format!("boundary: {e}")),
            (Ok(_), None) => FaceOutcome::Failed("no flattening".into()),
            (Ok(b), Some(uv)) => {
                let job = FaceJob {
                    face: f,
                    uv,
                    boundary: b,
                    boundary_faces: &boundary_faces,
                };
                match mesh_face(input, pr, job, &discretized.edges, &size, o) {
                    Ok(m) => FaceOutcome::Meshed(Box::new(m)),
                    Err(e) => FaceOutcome::Failed(e),
                }
            }
        })
        .collect();
    let mut faces = faces;
    let doubled = doubled_faces(input.view, p);
    let chords = split_shared_chords(
        input,
        p,
        &discretized.edges,
        &domains.faces,
        &doubled,
        &mut faces,
    );
    // coincident points (a new point pushed onto a boundary point, or a chord split whose
    // midpoint fell on a boundary point of a straight boundary), merged once all faces are
    // final
    for f in faces.iter_mut() {
        if let FaceOutcome::Meshed(m) = f {
            let n_in = boundary_points(m);
            let c = collapse_coincident(m, n_in, COINCIDENT_RATIO * size.target);
            if c > 0 {
                m.report.collapsed += c;
                m.report.scaled_jacobian = stat(
                    m.tris
                        .iter()
                        .map(|t| tri_scaled_jacobian(t.map(|k| m.pos[k as usize]))),
                );
            }
        }
    }
    // the copies take their sources' final meshes (the chord splits and merges above are made
    // on the sources; a copy's chords are its source's, so it never counts for them)
    copy_twins(p, &twins, &mut faces);
    let cut_moves = smooth_cut_points(
        input,
        p,
        &discretized.edges,
        &doubled,
        &mut faces,
        CUT_SMOOTHING_PASSES,
    );
    let tris: usize = faces
        .iter()
        .filter_map(|f| f.mesh())
        .map(|m| m.tris.len())
        .sum();
    stages.push(StageTime {
        name: "mesh, lift, smooth".into(),
        seconds: t.elapsed().as_secs_f64(),
        items: tris,
    });
    if let Some(qo) = &o.quad {
        let t = Instant::now();
        let pr: &Partitioned = p;
        faces.par_iter_mut().enumerate().for_each(|(f, fo)| {
            let FaceOutcome::Meshed(m) = fo else { return };
            if is_copy[f] {
                return; // copied again below
            }
            let (Some(uv), Ok(b)) = (domains.faces.get(f), &discretized.faces[f]) else {
                return;
            };
            let mut qo = qo.clone();
            if doubled.get(f).copied().unwrap_or(false) && !is_source[f] {
                // the copies on their own nodes must stay coincident: pair alike, move nothing
                qo.smoothing_passes = 0;
            }
            recombine_face(input, pr, f, uv, b, m, &qo);
        });
        let quads: usize = faces
            .iter()
            .filter_map(|f| f.mesh())
            .map(|m| m.quads.len())
            .sum();
        copy_twins(p, &twins, &mut faces);
        stages.push(StageTime {
            name: "recombine, smooth quads".into(),
            seconds: t.elapsed().as_secs_f64(),
            items: quads,
        });
    }
    // the points of free and feature edges slide along their polylines over every face that
    // holds them (after the smoothing for triangles, after the recombination for quads), and
    // the faces whose points moved are smoothed again
    let mut slide = SlideReport::default();
    if o.slide_passes + o.slide_mean_passes > 0 {
        let t = Instant::now();
        slide = slide_edge_points(
            input,
            p,
            &domains.faces,
            &mut discretized.edges,
            &doubled,
            &mut faces,
            SlidePasses {
                worst: o.slide_passes,
                mean: o.slide_mean_passes,
            },
        );
        let pr: &Partitioned = p;
        faces.par_iter_mut().enumerate().for_each(|(f, fo)| {
            let FaceOutcome::Meshed(m) = fo else { return };
            let Some(moved) = slide.moved.get(f).filter(|m| !m.is_empty()) else {
                return;
            };
            let (Some(uv), Ok(b)) = (domains.faces.get(f), &discretized.faces[f]) else {
                return;
            };
            match &o.quad {
                None => resmooth_face(input, pr, &boundary_faces, f, uv, b, m, o, moved),
                Some(qo) => resmooth_recombined(input, pr, f, uv, m, moved, qo),
            }
        });
        stages.push(StageTime {
            name: "slide boundary points".into(),
            seconds: t.elapsed().as_secs_f64(),
            items: slide.points,
        });
    }
    PatchRemesh {
        slivers,
        slide,
        cut_moves,
        shared_chords_split: chords,
        doubled,
        size,
        domains,
        discretized,
        faces,
        stages,
    }
}

/// A segment between two kept nodes of a virtual edge (the whole piece between them) shorter
/// than this fraction of the field at its midpoint is a fine source of the field (see
/// [`remesh_faces`]).
pub const SHORT_SEGMENT_RATIO: f64 = 0.7;

/// Fine sources where the boundary is forced finer than the field (appended to `out`): the two
/// kept nodes of every segment that is a whole piece of its virtual edge (corner to corner, or
/// to a hard or frozen node) and shorter than [`SHORT_SEGMENT_RATIO`] × the field there, at
/// the segment's length; and every hard point inside a face whose nearest other point of the
/// face's boundary (UV distance, an R*-tree per face) is nearer than that, at that distance (a
/// weld point 2 from an edge in a field of 6).
fn short_segment_sources(
    p: &Partitioned,
    d: &Discretized,
    size: &SizeField,
    out: &mut Vec<(NodeIdx, f64)>,
) {
    for (ve, e) in d.edges.iter().enumerate() {
        let Some(v) = p.partition.vedges.get(ve) else {
            continue;
        };
        let m = e.pos.len();
        for k in 0..e.segments(v.closed) {
            let j = (k + 1) % m.max(1);
            let (EdgePoint::Node(a), EdgePoint::Node(b)) = (e.points[k], e.points[j]) else {
                continue;
            };
            let l = (e.pos[j] - e.pos[k]).length();
            let s = size.at_point((e.pos[j] + e.pos[k]) * 0.5);
            if l > 0.0 && l.is_finite() && l < SHORT_SEGMENT_RATIO * s {
                out.push((a, l));
                out.push((b, l));
            }
        }
    }
    for b in d.faces.iter().flatten() {
        if b.hard_points.is_empty() || b.points.len() < 2 {
            continue;
        }
        let tree = rstar::RTree::bulk_load(
            b.points
                .iter()
                .enumerate()
                .map(|(i, q)| rstar::primitives::GeomWithData::new([q.x, q.y], i as u32))
                .collect(),
        );
        for &h in &b.hard_points {
            let (Some(&q), Some(&PointRef::Node(n))) =
                (b.points.get(h as usize), b.refs.get(h as usize))
            else {
                continue;
            };
            let Some(near) = tree
                .nearest_neighbor_iter(&[q.x, q.y])
                .find(|g| g.data != h)
            else {
                continue;
            };
            let l = q.distance(DVec2::new(near.geom()[0], near.geom()[1]));
            let s = size.node.get(n.idx()).copied().unwrap_or(size.target);
            if l > 0.0 && l.is_finite() && l < SHORT_SEGMENT_RATIO * s {
                out.push((n, l));
            }
        }
    }
}

/// Fine sources from the virtual edges the discretizer refined or kept (appended to `out`):
/// their nodes at the edge's new spacing.
fn refined_sources(p: &Partitioned, d: &Discretized, out: &mut Vec<(NodeIdx, f64)>) {
    for (ve, &rf) in d.refine.iter().enumerate() {
        if rf <= 1 {
            continue;
        }
        let (Some(v), Some(e)) = (p.partition.vedges.get(ve), d.edges.get(ve)) else {
            continue;
        };
        let segs = e.segments(v.closed).max(1);
        let h = v.length / segs as f64;
        out.extend(v.nodes.iter().map(|&n| (n, h)));
    }
}

/// The (face, local point) copies of one global point.
type Copies = SmallVec<[(u32, u32); 2]>;

/// Default passes of [`smooth_cut_points`].
pub const CUT_SMOOTHING_PASSES: usize = 3;

/// Closest point to `x` on triangle `(a, b, c)` (Ericson, *Real-Time Collision Detection* 5.1.5).
fn closest_on_triangle(x: DVec3, a: DVec3, b: DVec3, c: DVec3) -> DVec3 {
    let (ab, ac, ax) = (b - a, c - a, x - a);
    let (d1, d2) = (ab.dot(ax), ac.dot(ax));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bx = x - b;
    let (d3, d4) = (ab.dot(bx), ac.dot(bx));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cx = x - c;
    let (d5, d6) = (ab.dot(cx), ac.dot(cx));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

/// Smooth the new points of **cut** edges across the cut: a cut is no feature, only where a
/// tube or a closed surface was opened to flatten it, and along a path of mesh edges it can
/// zigzag through the input's facets (137° turns across a strip of split quads), so its
/// resampled points make slivers on both sides that neither face's smoothing can mend (its
/// boundary points never move). Each such point moves towards the centroid of its neighbours in
/// the meshes of every face that holds it (full step, then halved twice), projected onto the
/// nearest facet of those faces around the point's mesh edge (so it stays on the input surface,
/// off the cut's polyline), and the move is taken when the worst 3D scaled Jacobian of its
/// triangles rises and none of them turns against its template facet. Points of doubled faces
/// ([`doubled_faces`]) stay, so the copies stay coincident. Deterministic: points in
/// (virtual edge, index) order, `passes` Gauss–Seidel passes. Returns the moves made.
pub fn smooth_cut_points(
    input: &PartitionInput,
    p: &Partitioned,
    edges: &[EdgeDiscretization],
    doubled: &[bool],
    faces: &mut [FaceOutcome],
    passes: usize,
) -> usize {
    let pos = &input.view.positions;
    let is_cut = |ve: u32| {
        p.partition
            .vedges
            .get(ve as usize)
            .is_some_and(|v| v.class == EdgeClass::Cut)
    };
    // cut points: (vedge, index) -> [(face, local point)]
    let mut at: std::collections::BTreeMap<(u32, u32), Copies> = Default::default();
    for (f, fo) in faces.iter().enumerate() {
        let FaceOutcome::Meshed(m) = fo else { continue };
        for (i, q) in m.points.iter().enumerate() {
            if let FacePoint::Boundary(PointRef::EdgePoint { vedge, index }) = *q {
                if is_cut(vedge) {
                    at.entry((vedge, index))
                        .or_default()
                        .push((f as u32, i as u32));
                }
            }
        }
    }
    at.retain(|_, copies| {
        copies
            .iter()
            .all(|&(f, _)| !doubled.get(f as usize).copied().unwrap_or(false))
    });
    if at.is_empty() || passes == 0 {
        return 0;
    }
    let node_facets = |n: NodeIdx| {
        let (lo, hi) = (
            p.mesh.node_offsets.get(n.idx()).copied().unwrap_or(0) as usize,
            p.mesh.node_offsets.get(n.idx() + 1).copied().unwrap_or(0) as usize,
        );
        p.mesh.node_facets.get(lo..hi).unwrap_or(&[])
    };
    let normal_of = |t: u32| oriented_normal(p, t);
    // per face with cut points: point -> triangles
    let mut stars: FxHashMap<u32, FxHashMap<u32, SmallVec<[u32; 8]>>> = FxHashMap::default();
    for copies in at.values() {
        for &(f, i) in copies {
            stars.entry(f).or_default().insert(i, SmallVec::new());
        }
    }
    for (&f, st) in stars.iter_mut() {
        let Some(m) = faces[f as usize].mesh() else {
            continue;
        };
        for (t, tri) in m.tris.iter().enumerate() {
            for &k in tri {
                if let Some(list) = st.get_mut(&k) {
                    list.push(t as u32);
                }
            }
        }
    }
    let mut moves = 0;
    for _ in 0..passes {
        let mut moved = 0;
        for (&(ve, idx), copies) in &at {
            let Some(EdgePoint::OnEdge { edge, .. }) = edges
                .get(ve as usize)
                .and_then(|e| e.points.get(idx as usize))
                .copied()
            else {
                continue;
            };
            let Some(&[n0, n1]) = p.mesh.edges.get(edge as usize) else {
                continue;
            };
            let my_faces: SmallVec<[u32; 2]> = copies.iter().map(|c| c.0).collect();
            let mut cand: SmallVec<[u32; 16]> = SmallVec::new();
            for n in [n0, n1] {
                for &t in node_facets(n) {
                    let face = p.partition.facet_face.get(t as usize).copied();
                    if face.is_some_and(|f| my_faces.contains(&f)) && !cand.contains(&t) {
                        cand.push(t);
                    }
                }
            }
            // the star over every copy: (face, triangle)
            let mut tris: SmallVec<[(u32, u32); 16]> = SmallVec::new();
            let mut nbr: SmallVec<[DVec3; 16]> = SmallVec::new();
            let (f0, i0) = copies[0];
            let Some(m0) = faces[f0 as usize].mesh() else {
                continue;
            };
            let x0 = m0.pos[i0 as usize];
            for &(f, i) in copies {
                let Some(m) = faces[f as usize].mesh() else {
                    continue;
                };
                for &t in stars[&f].get(&i).map_or(&[][..], |v| &v[..]) {
                    tris.push((f, t));
                    for &k in &m.tris[t as usize] {
                        let y = m.pos[k as usize];
                        if k != i && !nbr.contains(&y) {
                            nbr.push(y);
                        }
                    }
                }
            }
            if nbr.is_empty() || tris.is_empty() || cand.is_empty() {
                continue;
            }
            let eval = |x: DVec3| -> Option<f64> {
                let mut q = f64::INFINITY;
                for &(f, t) in &tris {
                    let m = faces[f as usize].mesh()?;
                    let tri = m.tris[t as usize];
                    let c = tri.map(|k| {
                        if copies.contains(&(f, k)) {
                            x
                        } else {
                            m.pos[k as usize]
                        }
                    });
                    let n = (c[1] - c[0]).cross(c[2] - c[0]);
                    let tmpl = m.facet.get(t as usize).copied().unwrap_or(0);
                    if n.dot(normal_of(tmpl)) <= 0.0 {
                        return None;
                    }
                    q = q.min(tri_scaled_jacobian(c));
                }
                Some(q)
            };
            let Some(q0) = eval(x0) else { continue };
            if q0 >= IMPROVE_ABOVE {
                continue;
            }
            let target = nbr.iter().sum::<DVec3>() / nbr.len() as f64;
            let mut best: Option<(f64, DVec3)> = None;
            for step in [1.0, 0.5, 0.25] {
                let y = x0 + (target - x0) * step;
                // onto the nearest candidate facet
                let mut proj = None::<(f64, DVec3)>;
                for &t in &cand {
                    let [a, b, c] = p.facets.tris[t as usize].map(|n| pos[n.idx()]);
                    let z = closest_on_triangle(y, a, b, c);
                    let d = z.distance_squared(y);
                    if proj.is_none_or(|(e, _)| d < e) {
                        proj = Some((d, z));
                    }
                }
                let Some((_, z)) = proj else { continue };
                if !z.is_finite() || z == x0 {
                    continue;
                }
                if let Some(q) = eval(z) {
                    if q > q0 + 1e-9 && best.is_none_or(|b| q > b.0) {
                        best = Some((q, z));
                    }
                }
            }
            if let Some((_, z)) = best {
                for &(f, i) in copies {
                    if let FaceOutcome::Meshed(m) = &mut faces[f as usize] {
                        m.pos[i as usize] = z;
                    }
                }
                moved += 1;
            }
        }
        moves += moved;
        if moved == 0 {
            break;
        }
    }
    moves
}

/// The **layer twins** of a partition: faces made of the same node triples as an earlier face
/// (the layers of a doubled surface on shared nodes, paired by [`FacetMesh::pair_layers`]), as
/// `(copy, source)` with the source the lowest such face. A copy is not meshed: it takes its
/// source's mesh ([`FaceMesh::copy_of`]), so the layers keep sharing every node, as the input's did,
/// and the source may be smoothed freely.
///
/// [`FacetMesh::pair_layers`]: crate::systems::features::FacetMesh::pair_layers
pub fn layer_twins(p: &Partitioned) -> Vec<(u32, u32)> {
    let mut first: FxHashMap<Vec<[NodeIdx; 3]>, u32> = FxHashMap::default();
    let mut out = Vec::new();
    // a face with a free side (an edge of one facet side) has no copy on its nodes
    let free = |x: &u32| {
        let e = p.mesh.facet_edges[*x as usize];
        (0..3).any(|s| p.mesh.count(e[s] as usize) < 2)
    };
    for (f, vf) in p.partition.faces.iter().enumerate() {
        if vf.facets.is_empty() || vf.facets.iter().any(free) {
            continue;
        }
        let mut key: Vec<[NodeIdx; 3]> = vf
            .facets
            .iter()
            .map(|&x| {
                let mut t = p.facets.tris[x as usize];
                t.sort_unstable();
                t
            })
            .collect();
        key.sort_unstable();
        match first.entry(key) {
            std::collections::hash_map::Entry::Occupied(g) => out.push((f as u32, *g.get())),
            std::collections::hash_map::Entry::Vacant(v) => {
                v.insert(f as u32);
            }
        }
    }
    out
}

/// Give every twin copy its source's mesh ([`layer_twins`]): the same points, each element with
/// the copy's facet on the same nodes as its template, its corners ordered so that the assembly
/// orients it like that template. A failed source fails its copies.
fn copy_twins(p: &Partitioned, twins: &[(u32, u32)], faces: &mut [FaceOutcome]) {
    let flip = |f: u32| p.partition.flip.get(f as usize).copied().unwrap_or(false);
    for &(c, g) in twins {
        let m = match &faces[g as usize] {
            FaceOutcome::Meshed(m) => m,
            FaceOutcome::Failed(e) => {
                faces[c as usize] =
                    FaceOutcome::Failed(format!("copy of face {g}, which failed: {e}"));
                continue;
            }
        };
        let mut of: FxHashMap<[NodeIdx; 3], u32> = FxHashMap::default();
        for &x in &p.partition.faces[c as usize].facets {
            let mut t = p.facets.tris[x as usize];
            t.sort_unstable();
            of.insert(t, x);
        }
        // the copy's facet on the same nodes as facet `f`, and whether an element templated on
        // `f` must be reversed so the assembly (which reverses where the template is flipped in
        // its face) orients it like that facet
        let map = |f: u32| -> Option<(u32, bool)> {
            let t = p.facets.tris[f as usize];
            let mut k = t;
            k.sort_unstable();
            let x = *of.get(&k)?;
            let u = p.facets.tris[x as usize];
            let same_turn = (0..3).any(|r| (0..3).all(|i| u[i] == t[(i + r) % 3]));
            Some((x, flip(f) ^ !same_turn ^ flip(x)))
        };
        let mut cm = FaceMesh::clone(m);
        cm.copy_of = Some(g);
        let ok = retemplate(&mut cm.tris, &mut cm.facet, &map)
            && retemplate(&mut cm.quads, &mut cm.quad_facet, &map);
        faces[c as usize] = if ok {
            FaceOutcome::Meshed(Box::new(cm))
        } else {
            FaceOutcome::Failed(format!("copy of face {g}: a facet has no copy"))
        };
    }
}

/// Give each element of `els` the facet `map` names for its template `facets[i]`, reversed
/// (`[a, b, c, ...]` → `[a, ..., c, b]`) where `map` says so; false when a template has no
/// image.
fn retemplate<const N: usize>(
    els: &mut [[u32; N]],
    facets: &mut [u32],
    map: &impl Fn(u32) -> Option<(u32, bool)>,
) -> bool {
    for (e, f) in els.iter_mut().zip(facets.iter_mut()) {
        let Some((x, rev)) = map(*f) else {
            return false;
        };
        *f = x;
        if rev {
            e[1..].reverse();
        }
    }
    true
}

/// Per face: is it **doubled**, every one of its elements lying on another element of the patch
/// (the same corner positions, bit for bit: two elements on the same nodes, or on coincident
/// copies of them; or a facet on another facet)? Doubled faces are meshed alike, so their new
/// nodes coincide and their chords are shared, as the input's were.
pub fn doubled_faces(view: &crate::view::SurfaceView, p: &Partitioned) -> Vec<bool> {
    let doubled = doubled_facets(view, p);
    p.partition
        .faces
        .iter()
        .map(|vf| {
            vf.facets
                .iter()
                .all(|&f| doubled.get(f as usize).copied().unwrap_or(false))
        })
        .collect()
}

/// Per facet: does it lie on another element or facet of the patch (see [`doubled_faces`])?
fn doubled_facets(view: &crate::view::SurfaceView, p: &Partitioned) -> Vec<bool> {
    let bits = |v: NodeIdx| {
        let x = view.positions[v.idx()];
        [
            (x.x + 0.0).to_bits(),
            (x.y + 0.0).to_bits(),
            (x.z + 0.0).to_bits(),
        ]
    };
    // an element's corner positions, sorted (a triangle's fourth is past every position)
    let elem_key = |e: usize| {
        let mut k = [[u64::MAX; 3]; 4];
        for (slot, &v) in k.iter_mut().zip(view.elems[e].corners()) {
            *slot = bits(v);
        }
        k.sort_unstable();
        k
    };
    let facet_key = |f: usize| {
        let mut k = p.facets.tris[f].map(bits);
        k.sort_unstable();
        k
    };
    let elem_doubled = has_twin(view.elems.len(), elem_key);
    let facet_doubled = has_twin(p.facets.tris.len(), facet_key);
    (0..p.facets.tris.len())
        .map(|f| {
            facet_doubled[f]
                || p.facets
                    .elem
                    .get(f)
                    .is_some_and(|e| elem_doubled.get(e.0 as usize).copied().unwrap_or(false))
        })
        .collect()
}

/// Per item `0..n`: does another item have the same key? Sorts the items by a hash of their
/// key (in parallel; ties by index, so deterministic) and compares keys only within runs of
/// equal hashes: linear-logarithmic, with no map of all keys.
fn has_twin<K, F>(n: usize, key: F) -> Vec<bool>
where
    K: PartialEq + std::hash::Hash + Send,
    F: Fn(usize) -> K + Sync,
{
    use std::hash::{BuildHasher, BuildHasherDefault};
    let hasher = BuildHasherDefault::<rustc_hash::FxHasher>::default();
    let mut order: Vec<(u64, u32)> = (0..n)
        .into_par_iter()
        .map(|i| (hasher.hash_one(key(i)), i as u32))
        .collect();
    order.par_sort_unstable();
    let mut twin = vec![false; n];
    let mut start = 0;
    while start < order.len() {
        let mut end = start + 1;
        while end < order.len() && order[end].0 == order[start].0 {
            end += 1;
        }
        if end - start > 1 {
            let run: Vec<(u32, K)> = order[start..end]
                .iter()
                .map(|&(_, i)| (i, key(i as usize)))
                .collect();
            for (x, (i, ki)) in run.iter().enumerate() {
                if run
                    .iter()
                    .enumerate()
                    .any(|(y, (_, kj))| y != x && kj == ki)
                {
                    twin[*i as usize] = true;
                }
            }
        }
        start = end;
    }
    twin
}

/// The global point of a face boundary point (as [`assemble`] numbers them).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
enum Key {
    Node(NodeIdx),
    Edge(u32, u32),
}

fn key_of(edges: &[EdgeDiscretization], r: PointRef) -> Key {
    match r {
        PointRef::Node(n) => Key::Node(n),
        PointRef::EdgePoint { vedge, index } => match edges
            .get(vedge as usize)
            .and_then(|e| e.points.get(index as usize))
        {
            Some(EdgePoint::Node(n)) => Key::Node(*n),
            _ => Key::Edge(vedge, index),
        },
    }
}

/// Split the **shared chords**: an interior edge of a face between two boundary points that
/// another face also joins (by an edge of its own). Two faces that share two boundary points
/// (the two halves of a cut tube or of a closed surface, two faces of a narrow band) can each
/// join them by a chord; in 3D both chords are the same straight edge, so the mesh would pinch
/// there (an edge of four triangles). Each such chord is split at its UV midpoint (lifted onto
/// the face), its two triangles becoming four. Returns the chords split.
pub fn split_shared_chords(
    input: &PartitionInput,
    p: &Partitioned,
    edges: &[EdgeDiscretization],
    uvs: &[FaceUv],
    doubled: &[bool],
    faces: &mut [FaceOutcome],
) -> usize {
    // every edge between two boundary points, per face: (pair) -> faces using it
    let mut users: FxHashMap<(Key, Key), SmallVec<[u32; 2]>> = FxHashMap::default();
    for (f, fo) in faces.iter().enumerate() {
        let Some(m) = fo.mesh() else { continue };
        for t in &m.tris {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                let (FacePoint::Boundary(ra), FacePoint::Boundary(rb)) =
                    (m.points[a as usize], m.points[b as usize])
                else {
                    continue;
                };
                let (ka, kb) = (key_of(edges, ra), key_of(edges, rb));
                let pair = (ka.min(kb), ka.max(kb));
                let u = users.entry(pair).or_default();
                if !u.contains(&(f as u32)) {
                    u.push(f as u32);
                }
            }
        }
    }
    let mut split = 0;
    for (f, fo) in faces.iter_mut().enumerate() {
        let FaceOutcome::Meshed(m) = fo else { continue };
        let Some(uv) = uvs.get(f) else { continue };
        // this face's interior chords whose pair another face uses too
        let mut he: FxHashMap<(u32, u32), u32> = FxHashMap::default();
        for (ti, t) in m.tris.iter().enumerate() {
            for k in 0..3 {
                he.insert((t[k], t[(k + 1) % 3]), ti as u32);
            }
        }
        let mut todo: Vec<(u32, u32)> = Vec::new();
        for t in &m.tris {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                if a > b || !he.contains_key(&(b, a)) {
                    continue;
                }
                let (FacePoint::Boundary(ra), FacePoint::Boundary(rb)) =
                    (m.points[a as usize], m.points[b as usize])
                else {
                    continue;
                };
                let (ka, kb) = (key_of(edges, ra), key_of(edges, rb));
                // shared with a face that is not this one's doubled copy (copies share all their
                // chords, as the input's coincident elements shared their edges)
                let shared = users.get(&(ka.min(kb), ka.max(kb))).is_some_and(|u| {
                    u.iter().any(|&g| {
                        g as usize != f
                            && !(doubled.get(f) == Some(&true)
                                && doubled.get(g as usize) == Some(&true))
                    })
                });
                if shared {
                    todo.push((a, b));
                }
            }
        }
        if todo.is_empty() {
            continue;
        }
        todo.sort_unstable();
        let ix = UvIndex::build(&uv.uv, &uv.tris, &UvIndexOptions::default());
        let pos3 = &input.view.positions;
        let vf = &p.partition.faces[f];
        for (a, b) in todo {
            let (Some(&t1), Some(&t2)) = (he.get(&(a, b)), he.get(&(b, a))) else {
                continue;
            };
            let q = (m.uv[a as usize] + m.uv[b as usize]) / 2.0;
            let Some((x, _)) = ix.lift(q, |k| pos3[uv.nodes[k as usize].idx()]) else {
                continue;
            };
            let c = *m.tris[t1 as usize]
                .iter()
                .find(|&&v| v != a && v != b)
                .expect("a triangle has a third corner");
            let d = *m.tris[t2 as usize]
                .iter()
                .find(|&&v| v != a && v != b)
                .expect("a triangle has a third corner");
            let mi = m.points.len() as u32;
            m.points.push(FacePoint::Interior);
            m.uv.push(q);
            m.pos.push(x);
            // t1 = (a, b, c) → (a, m, c), (m, b, c); t2 = (b, a, d) → (b, m, d), (m, a, d)
            m.tris[t1 as usize] = [a, mi, c];
            m.tris[t2 as usize] = [b, mi, d];
            m.tris.push([mi, b, c]);
            m.tris.push([mi, a, d]);
            for t in [t1, t2] {
                let f0 = m.facet[t as usize];
                m.facet.push(f0);
            }
            // the new triangles' templates (the facet under their centroid)
            let n = m.tris.len();
            for ti in [t1 as usize, t2 as usize, n - 2, n - 1] {
                let t = m.tris[ti];
                let c = (m.uv[t[0] as usize] + m.uv[t[1] as usize] + m.uv[t[2] as usize]) / 3.0;
                if let Some(h) = ix.locate(c) {
                    m.facet[ti] = vf.facets[h.tri as usize];
                }
            }
            // keep the edge map current for the next chord of this face
            he.remove(&(a, b));
            he.remove(&(b, a));
            let n = m.tris.len();
            for ti in [t1 as usize, t2 as usize, n - 2, n - 1] {
                let t = m.tris[ti];
                for k in 0..3 {
                    he.insert((t[k], t[(k + 1) % 3]), ti as u32);
                }
            }
            split += 1;
        }
    }
    split
}

/// A node of the assembled patch mesh.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MeshNode {
    /// An existing view node, kept with its label and position.
    Keep(NodeIdx),
    /// A new node.
    New(DVec3),
}

/// The new mesh of a patch: nodes and elements, before the stitch.
#[derive(Clone, Debug, Default)]
pub struct PatchMesh {
    /// The nodes.
    pub nodes: Vec<MeshNode>,
    /// Element corners (indices into `nodes`), oriented like their template.
    pub elems: Vec<SmallVec<[u32; 4]>>,
    /// Template element (view index) per element: its part and properties carry over.
    pub template: Vec<ElemIdx>,
    /// Face per element.
    pub face: Vec<u32>,
    /// Per node: it lies on a virtual edge of three or more faces (a non-manifold feature line).
    pub on_non_manifold_line: Vec<bool>,
    /// Per node: the face it is an interior point of (`u32::MAX` for boundary and kept nodes).
    pub interior_of: Vec<u32>,
}

impl PatchMesh {
    /// The position of node `i` (`view_pos` for kept nodes).
    pub fn position(&self, i: usize, view_pos: &[DVec3]) -> DVec3 {
        match self.nodes[i] {
            MeshNode::Keep(n) => view_pos[n.idx()],
            MeshNode::New(x) => x,
        }
    }
}

/// Assemble the meshes of the faces that `take(face)` accepts into one [`PatchMesh`] (see the
/// module docs).
pub fn assemble(
    p: &Partitioned,
    edges: &[EdgeDiscretization],
    faces: &[FaceOutcome],
    take: impl Fn(usize) -> bool,
) -> PatchMesh {
    let mut out = PatchMesh::default();
    let mut ids: FxHashMap<Key, u32> = FxHashMap::default();
    // view nodes on a virtual edge of three or more faces
    let n_nodes = p.mesh.node_offsets.len().saturating_sub(1);
    let mut nm_node = vec![false; n_nodes];
    for v in p.partition.vedges.iter().filter(|v| v.faces.len() > 2) {
        for n in &v.nodes {
            if let Some(x) = nm_node.get_mut(n.idx()) {
                *x = true;
            }
        }
    }
    let mut local: Vec<u32> = Vec::new();
    // the node ids of the faces that twin copies take their points from
    let sources: rustc_hash::FxHashSet<u32> = faces
        .iter()
        .filter_map(|fo| fo.mesh().and_then(|m| m.copy_of))
        .collect();
    let mut source_ids: FxHashMap<u32, Vec<u32>> = FxHashMap::default();
    for (f, fo) in faces.iter().enumerate() {
        let Some(m) = fo.mesh() else { continue };
        if !take(f) {
            continue;
        }
        let shared = m
            .copy_of
            .and_then(|g| source_ids.get(&g))
            .filter(|ids| ids.len() == m.points.len());
        local.clear();
        for (i, pt) in m.points.iter().enumerate() {
            let key = match *pt {
                FacePoint::Boundary(PointRef::Node(n)) => Some(Key::Node(n)),
                FacePoint::Boundary(PointRef::EdgePoint { vedge, index }) => {
                    match edges
                        .get(vedge as usize)
                        .and_then(|e| e.points.get(index as usize))
                    {
                        Some(EdgePoint::Node(n)) => Some(Key::Node(*n)),
                        _ => Some(Key::Edge(vedge, index)),
                    }
                }
                FacePoint::Interior => None,
            };
            let node = match key {
                Some(Key::Node(n)) => MeshNode::Keep(n),
                _ => MeshNode::New(m.pos[i]),
            };
            let nm = match (*pt, key) {
                (FacePoint::Boundary(PointRef::EdgePoint { vedge, .. }), _) => p
                    .partition
                    .vedges
                    .get(vedge as usize)
                    .is_some_and(|v| v.faces.len() > 2),
                (_, Some(Key::Node(n))) => nm_node.get(n.idx()).copied().unwrap_or(false),
                _ => false,
            };
            let id = match key {
                Some(k) => *ids.entry(k).or_insert_with(|| {
                    out.nodes.push(node);
                    out.on_non_manifold_line.push(false);
                    out.interior_of.push(u32::MAX);
                    (out.nodes.len() - 1) as u32
                }),
                None => match shared {
                    // an interior point of a twin copy is its source's node
                    Some(ids) => ids[i],
                    None => {
                        out.nodes.push(node);
                        out.on_non_manifold_line.push(false);
                        out.interior_of.push(f as u32);
                        (out.nodes.len() - 1) as u32
                    }
                },
            };
            out.on_non_manifold_line[id as usize] |= nm;
            local.push(id);
        }
        if sources.contains(&(f as u32)) {
            source_ids.insert(f as u32, local.clone());
        }
        // triangles then quads, each oriented like its template (reversed where its facet is
        // used flipped in the face)
        let elems = (m.tris.iter().map(|t| &t[..]).zip(&m.facet))
            .chain(m.quads.iter().map(|q| &q[..]).zip(&m.quad_facet));
        for (corners, &facet) in elems {
            let flipped = p
                .partition
                .flip
                .get(facet as usize)
                .copied()
                .unwrap_or(false);
            let mut c: SmallVec<[u32; 4]> = corners.iter().map(|&k| local[k as usize]).collect();
            if flipped {
                c[1..].reverse();
            }
            out.elems.push(c);
            out.template.push(
                p.facets
                    .elem
                    .get(facet as usize)
                    .copied()
                    .unwrap_or(ElemIdx(0)),
            );
            out.face.push(f as u32);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::systems::discretize::PointRef;
    use crate::view::NodeIdx;

    /// A face mesh of the given points and triangles (z = 0, each triangle on a facet of its
    /// own index).
    fn face_mesh(points: Vec<FacePoint>, uv: &[DVec2], tris: Vec<[u32; 3]>) -> FaceMesh {
        FaceMesh {
            points,
            pos: uv.iter().map(|q| q.extend(0.0)).collect(),
            uv: uv.to_vec(),
            facet: (0..tris.len() as u32).collect(),
            tris,
            quads: Vec::new(),
            quad_facet: Vec::new(),
            copy_of: None,
            report: Default::default(),
        }
    }

    fn edge_point(vedge: u32, index: u32) -> FacePoint {
        FacePoint::Boundary(PointRef::EdgePoint { vedge, index })
    }

    #[test]
    fn a_side_is_shared_when_another_face_has_both_its_points() {
        // face 0 meets face 1 along edge 0 and face 2 along edge 1; edge 2 is free; node 7 is a
        // corner of faces 0, 1 and 2
        let bf = BoundaryFaces {
            vedges: vec![
                SmallVec::from_slice(&[0, 1]),
                SmallVec::from_slice(&[0, 2]),
                SmallVec::from_slice(&[0]),
            ],
            nodes: [(7, SmallVec::from_slice(&[0, 1, 2]))]
                .into_iter()
                .collect(),
        };
        let fm = face_mesh(
            vec![
                edge_point(0, 1),
                edge_point(1, 1),
                edge_point(0, 3),
                FacePoint::Boundary(PointRef::Node(NodeIdx(7))),
                FacePoint::Interior,
                edge_point(2, 1),
            ],
            &[DVec2::ZERO; 6],
            Vec::new(),
        );
        let shared = |c, d| shared_side(&bf, 0, &fm, c, d);
        assert!(shared(0, 2), "two points of edge 0: face 1 has both");
        assert!(!shared(0, 1), "edges 0 and 1 have no face but 0 in common");
        assert!(
            shared(3, 0) && shared(1, 3),
            "the corner is on faces 1 and 2"
        );
        assert!(!shared(5, 3) && !shared(5, 0), "edge 2 is free");
        assert!(!shared(4, 0), "an interior point is on no other face");
        // seen from face 1, points of edges 0 and 1 share face 0
        assert!(shared_side(&bf, 1, &fm, 0, 1));
    }

    #[test]
    fn the_quality_flips_leave_a_side_another_face_may_have() {
        // a flat triangle (1, 0, 3) under a good one: flipping to the side 2-3 raises the worst
        let uv = vec![
            DVec2::new(0.0, 0.0),
            DVec2::new(2.0, 0.0),
            DVec2::new(1.0, 1.7),
            DVec2::new(1.0, -0.2),
        ];
        let mesh = |uv: &[DVec2]| {
            let points = (0..4)
                .map(|i| FacePoint::Boundary(PointRef::Node(NodeIdx(i))))
                .collect();
            face_mesh(points, uv, vec![[0, 1, 2], [1, 0, 3]])
        };
        let locked: rustc_hash::FxHashSet<(u32, u32)> =
            [(0, 2), (1, 2), (1, 3), (0, 3)].into_iter().collect();
        let mut fm = mesh(&uv);
        assert_eq!(flip_pass(&mut fm, &locked, |_, _, _| false, None), 1);
        assert_eq!(fm.tris, vec![[0, 3, 2], [3, 1, 2]]);
        // with a mask, only triangles whose points are all in it are flipped
        let mut fm = mesh(&uv);
        let all = [true; 4];
        assert_eq!(flip_pass(&mut fm, &locked, |_, _, _| false, Some(&all)), 1);
        let mut fm = mesh(&uv);
        let not_3 = [true, true, true, false];
        assert_eq!(
            flip_pass(&mut fm, &locked, |_, _, _| false, Some(&not_3)),
            0
        );
        assert_eq!(fm.tris, vec![[0, 1, 2], [1, 0, 3]]);
        let mut fm = mesh(&uv);
        assert_eq!(
            flip_pass(
                &mut fm,
                &locked,
                |_, c, d| c.min(d) == 2 && c.max(d) == 3,
                None
            ),
            0
        );
        assert_eq!(fm.tris, vec![[0, 1, 2], [1, 0, 3]]);
    }

    #[test]
    fn a_new_point_on_a_boundary_point_is_merged_into_it() {
        let uv = vec![
            DVec2::new(0.0, 0.0),
            DVec2::new(1.0, 0.0),
            DVec2::new(1.0, 1.0),
            DVec2::new(0.0, 1.0),
            DVec2::new(1e-9, 1e-9),
            DVec2::new(0.5, 0.5),
        ];
        let mut points: Vec<FacePoint> = (0..4)
            .map(|i| FacePoint::Boundary(PointRef::Node(NodeIdx(i))))
            .collect();
        points.extend([FacePoint::Interior, FacePoint::Interior]);
        let mut fm = FaceMesh {
            points,
            pos: uv.iter().map(|q| q.extend(0.0)).collect(),
            uv,
            // a fan around point 5, with point 4 next to corner 0
            tris: vec![
                [0, 1, 5],
                [1, 2, 5],
                [2, 3, 5],
                [3, 4, 5],
                [3, 0, 4],
                [4, 0, 5],
            ],
            facet: vec![10, 11, 12, 13, 14, 15],
            quads: Vec::new(),
            quad_facet: Vec::new(),
            copy_of: None,
            report: Default::default(),
        };
        assert_eq!(collapse_coincident(&mut fm, 4, 1e-6), 1);
        assert_eq!(fm.points.len(), 5);
        assert_eq!(fm.tris, vec![[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]]);
        assert_eq!(fm.facet, vec![10, 11, 12, 13]);
        assert_eq!(fm.uv[4], DVec2::new(0.5, 0.5));
        // nothing closer than the tolerance: nothing merged
        assert_eq!(collapse_coincident(&mut fm, 4, 1e-6), 0);
    }
}
