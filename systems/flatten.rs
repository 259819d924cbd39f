//! Stage 5, **flattening** (paper §6, issue 4): a valid, low-distortion 2D domain (UV) for every
//! virtual face.
//!
//! ```text
//! Partitioned (faces, flips) ──local mesh──▶ LSCM (2 pins) ──▶ ARAP local/global ──▶ scale, check
//!                                                                   │ folded?
//!                         keep LSCM ◀── more ARAP ◀── Tutte + flip-guarded ARAP ◀──┘ (single loop)
//! ```
//!
//! 1. **Local mesh.** A face's facets (oriented by [`crate::systems::faces::Partition::flip`]) become local triangles. Facet
//!    corners are merged into one local vertex across every edge shared by two facets of the face
//!    that run it in opposite directions; so a node where the face touches itself (two facet fans)
//!    gives two local vertices, and an orientation seam opens. Local vertices are numbered by first
//!    appearance in facet order, so the result does not depend on anything but the face.
//! 2. **LSCM** (Lévy et al. 2002): `E = Σ_T |Σ_j W_j U_j|² / (4 A_T)` with `W_j` the edge opposite
//!    corner `j` in the facet's own isometric 2D frame, two pins a component (the farthest pair of
//!    boundary vertices, by a repeated double sweep), normal equations solved with faer's sparse
//!    Cholesky (single-threaded), eliminated in the face's vertex order (below), each vertex's
//!    `(u, v)` together.
//! 3. **ARAP** (Liu et al. 2008): local step = the closest rotation per facet (closed form in 2D),
//!    global step = the cotangent Laplacian with one pin a component, factored **once**, solved with
//!    two right-hand sides per iteration; stop when the energy's relative change is below
//!    [`FlattenOptions::tolerance`], when the energy is *settled* (at most
//!    [`FlattenOptions::settled`] of `Σ w·l²`: lengths right to about 0.01 %), or after
//!    [`FlattenOptions::arap_iterations`]; optionally Anderson accelerated
//!    ([`FlattenOptions::anderson`], off by default). A face whose LSCM map is injective and
//!    already settled (a planar or nearly developable face) keeps it as its ARAP result and is
//!    not factored.
//! 4. **Scale** so the UV area equals the 3D area, **check** (exact `orient2d` for every UV triangle;
//!    exact segment tests between boundary edges through a uniform grid, and a near-touch test at
//!    [`NEAR_TOUCH`] for a pinch the map closes up to roundoff; see [`check_injective`])
//!    and measure the **distortion** per facet: singular values `σ1 ≥ σ2` of the facet's 3D → 2D
//!    linear map; conformal `σ1/σ2`, area `σ1·σ2`.
//! 5. **Fallbacks**, in order, recorded in [`FlattenReport::fallback`]: ARAP folded → keep LSCM when
//!    LSCM is injective, improved by [`FlattenOptions::guarded_steps`] *flip-guarded* ARAP steps
//!    (a step that would fold is halved, up to [`MAX_LINE_SEARCH`] times, toward the previous
//!    injective state); else more ARAP iterations ([`FlattenOptions::fallback_iterations`]); else,
//!    for a face with one boundary loop (a disk), a Tutte embedding (boundary on a circle by arc
//!    length, uniform weights: flip-free by Tutte/Floater) followed by flip-guarded ARAP steps. A
//!    face that still fails is returned with `injective = false` (the caller cuts it); its UV is
//!    the least folded candidate, never silently.
//!
//! **Degenerate input.** Zero-area facets (kept by the facet stage with a zero normal) get their
//! area floored at [`AREA_FLOOR`] times the face's mean facet area in every weight, which keeps each
//! facet's cotangent block positive semi-definite, so the matrices stay SPD. A zero-area facet whose
//! UV triangle is degenerate too (its signed UV area at most [`ZERO_AREA_UV_TOL`] of its squared
//! longest UV edge) is *excused*: it cannot fold anything ([`Injectivity::excused`]); it is left
//! out of the distortion figures.
//!
//! **Cost.** Per face: a few arrays of the face's size, one AMD ordering of the face's vertices
//! (shared by every system of the face, restricted to its free vertices: ordering each system
//! on its own, mostly LSCM's `2n` unknowns, was about a tenth of the flattening's perf samples
//! on the 1M-shell generated deck), one symbolic + numeric factorization for LSCM and, unless
//! the face is settled, one for ARAP (reused by every iteration and by the guarded steps), no
//! per-facet allocation. Faces are flattened in parallel ([`flatten_all`]); the sparse work
//! inside a face is sequential ([`Par::Seq`]), so the result is the same whatever the thread
//! count.

// Numeric code indexes several parallel arrays by the same vertex / facet id.
#![allow(clippy::needless_range_loop)]

use std::time::Instant;

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::perm::PermRef;
use faer::sparse::linalg::amd;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, LltRef, SymbolicCholesky, SymmetricOrdering,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{Conj, MatMut, Par, Side};
use glam::{DVec2, DVec3};
use rayon::prelude::*;
use serde::Serialize;

use crate::systems::partition::Partitioned;
use crate::systems::stitch::dist_point_segment;
use crate::systems::topology::UnionFind;
use crate::view::{NodeIdx, SurfaceView};

/// Default [`FlattenOptions::arap_iterations`].
pub const DEFAULT_ARAP_ITERATIONS: usize = 30;
/// Default [`FlattenOptions::tolerance`].
pub const DEFAULT_TOLERANCE: f64 = 1e-6;
/// Default [`FlattenOptions::fallback_iterations`].
pub const DEFAULT_FALLBACK_ITERATIONS: usize = 200;
/// Default [`FlattenOptions::guarded_steps`].
pub const DEFAULT_GUARDED_STEPS: usize = 30;
/// Default [`FlattenOptions::settled`].
pub const DEFAULT_SETTLED: f64 = 1e-8;
/// Default [`FlattenOptions::anderson`]: off (see there).
pub const DEFAULT_ANDERSON: usize = 0;
/// The Anderson depth that was measured ([`FlattenOptions::anderson`]).
pub const ANDERSON_DEPTH: usize = 5;
/// A facet is counted in [`FlattenReport::worse_than_1_1`] when its conformal distortion or its
/// area distortion (or its inverse) exceeds this.
pub const DISTORTION_LIMIT: f64 = 1.1;
/// Areas in the weights are floored at this fraction of the face's mean facet area.
pub const AREA_FLOOR: f64 = 1e-6;
/// A facet is of zero area when `2·A ≤ ZERO_AREA_REL · Σ l²` (its shape quality is about zero).
pub const ZERO_AREA_REL: f64 = 1e-12;
/// A zero-area facet is excused when `|2·A_uv| ≤ ZERO_AREA_UV_TOL · l_max²` in UV.
pub const ZERO_AREA_UV_TOL: f64 = 1e-9;
/// Two boundary segments (sharing no vertex) nearer than this times the mean boundary segment
/// count as touching ([`Injectivity::boundary_overlaps`]): where a face touches itself at a node
/// (two local vertices of it) the isometric map closes the pinch up to roundoff, which the exact
/// test alone sees only when the two copies round to the same point.
pub const NEAR_TOUCH: f64 = 1e-9;
/// Most halvings of a flip-guarded ARAP step.
pub const MAX_LINE_SEARCH: usize = 12;
/// During the extra ARAP iterations the result is checked every this many iterations.
const CHECK_EVERY: usize = 10;

/// Options of the flattening.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlattenOptions {
    /// Most ARAP local/global iterations after the LSCM start. Default
    /// [`DEFAULT_ARAP_ITERATIONS`] (30). 0 keeps the LSCM map (scaled).
    pub arap_iterations: usize,
    /// Stop ARAP when the relative change of its energy between two iterations is below this
    /// (dimensionless). Default [`DEFAULT_TOLERANCE`] (1e-6).
    pub tolerance: f64,
    /// Most extra ARAP iterations when both ARAP and LSCM fold (checked every 10). Default
    /// [`DEFAULT_FALLBACK_ITERATIONS`] (200).
    pub fallback_iterations: usize,
    /// Flip-guarded ARAP steps after a Tutte embedding. Default [`DEFAULT_GUARDED_STEPS`] (30).
    pub guarded_steps: usize,
    /// ARAP takes no step from a map whose energy is at most this times `Σ w·l²` over the facet
    /// edges (dimensionless; about the mean squared relative error of the UV edge lengths, so
    /// 1e-8 is lengths right to about 0.01 %). Default [`DEFAULT_SETTLED`] (1e-8). A face whose
    /// LSCM map is settled and injective is not factored for ARAP at all (planar and nearly
    /// developable faces: most faces of a sheet-metal deck).
    pub settled: f64,
    /// Depth of the Anderson acceleration of the ARAP iterations (how many past steps each
    /// step combines: Walker & Ni's type II, with Peng et al.'s energy safeguard); 0: plain
    /// local/global iterations. Default [`DEFAULT_ANDERSON`] (0, off). At [`ANDERSON_DEPTH`]
    /// (5) the flattening of the generated 250k-shell deck (two curved 250k-facet faces) took
    /// 4.1 instead of 6.3 s
    /// (ARAP 10 instead of 30 iterations a face, to a lower energy); on the shared decks the
    /// triangle and quad-dominant sweeps kept every cell (triangle means up to +0.003), but the
    /// all-quad pipeline, which still reacts strongly to small changes of the UVs, lost both
    /// wheel cells at 0.5x (a cluster of short edges inside one face, worst quad 0.335 ->
    /// 0.217), so it is not on by default yet.
    pub anderson: usize,
}

impl Default for FlattenOptions {
    fn default() -> Self {
        FlattenOptions {
            arap_iterations: DEFAULT_ARAP_ITERATIONS,
            tolerance: DEFAULT_TOLERANCE,
            fallback_iterations: DEFAULT_FALLBACK_ITERATIONS,
            guarded_steps: DEFAULT_GUARDED_STEPS,
            settled: DEFAULT_SETTLED,
            anderson: DEFAULT_ANDERSON,
        }
    }
}

/// The map a face's UV came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Least-squares conformal map (ARAP folded or was not asked for).
    Lscm,
    /// ARAP from the LSCM start.
    Arap,
    /// LSCM improved by flip-guarded ARAP steps (plain ARAP folded; LSCM did not).
    LscmArap,
    /// Tutte embedding (boundary on a circle), no ARAP step kept.
    Tutte,
    /// Tutte embedding improved by flip-guarded ARAP steps.
    TutteArap,
    /// Nothing could be computed (empty or invalid face, failed factorization); UV is zero.
    None,
}

/// Max, mean and min of a per-facet distortion over a face's facets (zero-area facets left out;
/// the mean is the plain mean over facets).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Dist {
    pub max: f64,
    pub mean: f64,
    pub min: f64,
}

/// What the flattening of one face did and how good the result is.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FlattenReport {
    /// Facets of the face.
    pub facets: usize,
    /// Local vertices (a node in two fans of the face counts twice).
    pub vertices: usize,
    /// Boundary loops of the local mesh.
    pub loops: usize,
    /// Connected components of the local mesh (1 for a proper face; more when orientation seams
    /// split it).
    pub components: usize,
    /// No inverted or degenerate UV triangle (zero-area facets excused) and no boundary crossing.
    pub injective: bool,
    /// The map kept.
    pub method: Method,
    /// The fallbacks taken and why, `None` when ARAP succeeded at once.
    pub fallback: Option<String>,
    /// ARAP iterations done in all (main, extra and guarded).
    pub iterations: usize,
    /// Conformal distortion `σ1/σ2` per facet (≥ 1).
    pub conformal: Dist,
    /// Area distortion `σ1·σ2` per facet (1 = area kept; after the global scale).
    pub area: Dist,
    /// Fraction of facets whose conformal distortion, or area distortion or its inverse, exceeds
    /// [`DISTORTION_LIMIT`] (1.1).
    pub worse_than_1_1: f64,
    /// Wall time of the face in seconds (not deterministic: redact it in snapshots).
    pub seconds: f64,
    /// UV triangles with negative orientation (zero-area facets excused).
    pub inverted: usize,
    /// UV triangles with zero orientation (zero-area facets excused).
    pub degenerate: usize,
    /// Pairs of boundary edges (sharing no vertex) that cross or touch.
    pub boundary_overlaps: usize,
    /// Zero-area facets excused from the check.
    pub zero_area: usize,
}

impl Default for FlattenReport {
    fn default() -> Self {
        FlattenReport {
            facets: 0,
            vertices: 0,
            loops: 0,
            components: 0,
            injective: false,
            method: Method::None,
            fallback: None,
            iterations: 0,
            conformal: Dist::default(),
            area: Dist::default(),
            worse_than_1_1: 0.0,
            seconds: 0.0,
            inverted: 0,
            degenerate: 0,
            boundary_overlaps: 0,
            zero_area: 0,
        }
    }
}

/// The 2D domain of one face.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FaceUv {
    /// Local vertex → view node (a node in two fans of the face appears twice).
    pub nodes: Vec<NodeIdx>,
    /// Local triangles, one per face facet in the order of `VFace::facets`, counter-clockwise in
    /// UV when the face is oriented by its flips.
    pub tris: Vec<[u32; 3]>,
    /// UV of each local vertex, scaled so the UV area equals the 3D area.
    pub uv: Vec<DVec2>,
    /// Local triangles whose 3D facet has zero area (ascending).
    pub zero_area: Vec<u32>,
    /// What happened.
    pub report: FlattenReport,
}

/// The result of [`check_injective`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Injectivity {
    /// UV triangles with negative orientation (exact).
    pub inverted: usize,
    /// UV triangles with zero orientation (exact), or with a non-finite corner.
    pub degenerate: usize,
    /// Pairs of boundary edges sharing no vertex that cross or touch (exact) or come nearer than
    /// [`NEAR_TOUCH`] times the mean boundary edge, plus boundary edges with a non-finite end.
    pub boundary_overlaps: usize,
    /// Zero-area facets with a degenerate UV triangle, not counted above.
    pub excused: usize,
}

impl Injectivity {
    /// True when nothing is inverted, degenerate or overlapping.
    pub fn is_injective(&self) -> bool {
        self.inverted == 0 && self.degenerate == 0 && self.boundary_overlaps == 0
    }
    fn badness(&self) -> usize {
        self.inverted + self.degenerate + self.boundary_overlaps
    }
}

// ---------------------------------------------------------------------------------------------
// Public entry points

/// Flatten face `face` of `p`; `pos` are the positions of the view `p` was built from. Never
/// panics: an index out of range, a non-finite position or a failed factorization gives a report
/// with `injective = false`, [`Method::None`] and the reason in `fallback`.
pub fn flatten_face(pos: &[DVec3], p: &Partitioned, face: usize, opts: &FlattenOptions) -> FaceUv {
    let t0 = Instant::now();
    let mut out = match Local::build(pos, p, face) {
        Ok(local) => flatten_local(&local, opts),
        Err(why) => FaceUv {
            report: FlattenReport {
                facets: p.partition.faces.get(face).map_or(0, |f| f.facets.len()),
                fallback: Some(why),
                ..Default::default()
            },
            ..Default::default()
        },
    };
    out.report.seconds = t0.elapsed().as_secs_f64();
    out
}

/// Flatten every face of `p` (in face order), in parallel across faces. The result does not
/// depend on the number of threads.
pub fn flatten_all(view: &SurfaceView, p: &Partitioned, opts: &FlattenOptions) -> Vec<FaceUv> {
    (0..p.partition.faces.len())
        .into_par_iter()
        .map(|f| flatten_face(&view.positions, p, f, opts))
        .collect()
}

/// Check a face's UV: every triangle must be strictly counter-clockwise (exact `orient2d`), and
/// no two boundary edges (directed local edges whose reverse is no edge) sharing no vertex may
/// cross or touch (exact predicates, through a uniform grid) or come nearer than [`NEAR_TOUCH`]
/// times the mean boundary edge. Triangles listed in
/// [`FaceUv::zero_area`] with a degenerate UV triangle are excused.
pub fn check_injective(f: &FaceUv) -> Injectivity {
    let boundary = boundary_edges(&f.tris);
    check(&f.uv, &f.tris, &boundary, &f.zero_area)
}

/// Singular values `(σ1, σ2)`, `σ1 ≥ |σ2|`, of the 2×2 matrix `[[a, b], [c, d]]` (rows). `σ2` carries
/// the sign of the determinant (negative for a reflection).
pub fn singular_values(m: [[f64; 2]; 2]) -> (f64, f64) {
    let [[a, b], [c, d]] = m;
    let e = 0.5 * (a + d);
    let f = 0.5 * (a - d);
    let g = 0.5 * (c + b);
    let h = 0.5 * (c - b);
    let q = e.hypot(h);
    let r = f.hypot(g);
    (q + r, q - r)
}

/// The singular values of the linear map taking 3D triangle `x` to UV triangle `u`, measured in the
/// triangle's own 2D frame. `None` for a zero-area 3D triangle.
pub fn facet_distortion(x: [DVec3; 3], u: [DVec2; 3]) -> Option<(f64, f64)> {
    let f = frame(x[0], x[1], x[2]);
    map_singular_values(&f, &u)
}

// ---------------------------------------------------------------------------------------------
// Local mesh

/// A face as a standalone triangle mesh.
struct Local {
    nodes: Vec<NodeIdx>,
    p3: Vec<DVec3>,
    tris: Vec<[u32; 3]>,
    /// Isometric 2D coordinates of each facet's corners (corner 0 at the origin).
    x: Vec<[DVec2; 3]>,
    /// 3D area of each facet.
    area: Vec<f64>,
    /// Local triangles of zero area (ascending).
    zero: Vec<u32>,
    /// Directed boundary edges.
    boundary: Vec<[u32; 2]>,
    /// Component of each vertex, and their number.
    comp: Vec<u32>,
    ncomp: usize,
    /// Floored area used in the weights.
    floor: f64,
    /// A fill-reducing elimination order of the vertices (AMD on their adjacency; empty when it
    /// could not be computed, and each factorization orders itself): one ordering a face, which
    /// every system of the face (LSCM, ARAP, Tutte) takes restricted to its free vertices.
    order: Vec<u32>,
}

/// Isometric 2D frame of a 3D triangle: corner 0 at the origin, corner 1 on +x, corner 2 above.
#[inline]
fn frame(a: DVec3, b: DVec3, c: DVec3) -> [DVec2; 3] {
    let e1 = b - a;
    let e2 = c - a;
    let l1 = e1.length();
    if l1 > 0.0 && l1.is_finite() {
        let x2 = e1.dot(e2) / l1;
        let y2 = e1.cross(e2).length() / l1;
        [DVec2::ZERO, DVec2::new(l1, 0.0), DVec2::new(x2, y2)]
    } else {
        [DVec2::ZERO, DVec2::ZERO, DVec2::new(e2.length(), 0.0)]
    }
}

#[inline]
fn cross2(a: DVec2, b: DVec2) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Singular values of the map from frame `x` to UV `u`; `None` when `x` is degenerate.
#[inline]
fn map_singular_values(x: &[DVec2; 3], u: &[DVec2; 3]) -> Option<(f64, f64)> {
    let (dx1, dx2) = (x[1] - x[0], x[2] - x[0]);
    let det = cross2(dx1, dx2);
    if det.abs() <= 0.0 || !det.is_finite() {
        return None;
    }
    let (du1, du2) = (u[1] - u[0], u[2] - u[0]);
    // J = [du1 du2] · [dx1 dx2]^-1
    let inv = [[dx2.y / det, -dx2.x / det], [-dx1.y / det, dx1.x / det]];
    let j = [
        [
            du1.x * inv[0][0] + du2.x * inv[1][0],
            du1.x * inv[0][1] + du2.x * inv[1][1],
        ],
        [
            du1.y * inv[0][0] + du2.y * inv[1][0],
            du1.y * inv[0][1] + du2.y * inv[1][1],
        ],
    ];
    Some(singular_values(j))
}

impl Local {
    fn build(pos: &[DVec3], p: &Partitioned, face: usize) -> Result<Local, String> {
        let part = &p.partition;
        let Some(vf) = part.faces.get(face) else {
            return Err(format!(
                "no face {face}: the partition has {} faces",
                part.faces.len()
            ));
        };
        let ff = &vf.facets;
        let nf = ff.len();
        if nf == 0 {
            return Err(format!("face {face} has no facet"));
        }
        let facets = &p.facets;
        let mesh = &p.mesh;
        // oriented corners of every face facet, checked
        let mut corners: Vec<[NodeIdx; 3]> = Vec::with_capacity(nf);
        for &f in ff {
            let f = f as usize;
            let (Some(t), true) = (facets.tris.get(f), f < mesh.facet_edges.len()) else {
                return Err(format!(
                    "face {face} names facet {f}, but there are {} facets: the partition does not \
                     belong to these facets",
                    facets.len()
                ));
            };
            for n in t {
                match pos.get(n.idx()) {
                    Some(q) if q.is_finite() => {}
                    Some(_) => {
                        return Err(format!(
                            "face {face}: node index {} has a non-finite position; fix the node \
                             coordinates",
                            n.0
                        ))
                    }
                    None => {
                        return Err(format!(
                            "face {face}: facet {f} names node index {} but the view has {} \
                             positions: pass the positions of the view that was partitioned",
                            n.0,
                            pos.len()
                        ))
                    }
                }
            }
            let flip = part.flip.get(f).copied().unwrap_or(false);
            corners.push(if flip {
                [t[0], t[2], t[1]]
            } else {
                [t[0], t[1], t[2]]
            });
        }
        // merge corners across consistently oriented shared edges of the face
        let mut uf = UnionFind::new(3 * nf);
        for (lf, &f) in ff.iter().enumerate() {
            let f = f as usize;
            for s in 0..3 {
                let h = (3 * f + s) as u32;
                let Some(o) = mesh.mate_of(h) else {
                    continue;
                };
                if o < h {
                    continue; // each pair once
                }
                let g = o as usize / 3;
                if part.facet_face.get(g).copied() != Some(face as u32) {
                    continue;
                }
                let Ok(lg) = ff.binary_search(&(g as u32)) else {
                    continue;
                };
                let (ca, cb) = (corners[lf], corners[lg]);
                // oriented start node of the shared edge in each facet
                let ends = |c: [NodeIdx; 3], a: NodeIdx, b: NodeIdx| -> Option<(usize, usize)> {
                    let ia = c.iter().position(|&x| x == a)?;
                    let ib = c.iter().position(|&x| x == b)?;
                    Some((ia, ib))
                };
                let t = facets.tris[f];
                let (a, b) = (t[s], t[(s + 1) % 3]);
                let (Some((fa, fb)), Some((ga, gb))) = (ends(ca, a, b), ends(cb, a, b)) else {
                    continue;
                };
                // f runs a→b when b follows a in its oriented corners
                let f_ab = (fa + 1) % 3 == fb;
                let g_ab = (ga + 1) % 3 == gb;
                if f_ab == g_ab {
                    continue; // inconsistent: an orientation seam
                }
                uf.union((3 * lf + fa) as u32, (3 * lg + ga) as u32);
                uf.union((3 * lf + fb) as u32, (3 * lg + gb) as u32);
            }
        }
        let mut id = vec![u32::MAX; 3 * nf];
        let mut nodes = Vec::new();
        let mut tris = Vec::with_capacity(nf);
        for lf in 0..nf {
            let mut t = [0u32; 3];
            for k in 0..3 {
                let r = uf.find((3 * lf + k) as u32) as usize;
                if id[r] == u32::MAX {
                    id[r] = nodes.len() as u32;
                    nodes.push(corners[lf][k]);
                }
                t[k] = id[r];
            }
            tris.push(t);
        }
        let p3: Vec<DVec3> = nodes.iter().map(|n| pos[n.idx()]).collect();
        let mut x = Vec::with_capacity(nf);
        let mut area = Vec::with_capacity(nf);
        let mut zero = Vec::new();
        for (lf, t) in tris.iter().enumerate() {
            let (a, b, c) = (p3[t[0] as usize], p3[t[1] as usize], p3[t[2] as usize]);
            x.push(frame(a, b, c));
            let n2 = (b - a).cross(c - a).length();
            let s = (b - a).length_squared() + (c - b).length_squared() + (a - c).length_squared();
            area.push(0.5 * n2);
            if n2 <= ZERO_AREA_REL * s || !n2.is_finite() {
                zero.push(lf as u32);
            }
        }
        let total: f64 = area.iter().sum();
        if !(total > 0.0 && total.is_finite()) {
            return Err(format!(
                "face {face} has zero (or non-finite) area: all its {nf} facets are degenerate"
            ));
        }
        let floor = AREA_FLOOR * total / nf as f64;
        let boundary = boundary_edges(&tris);
        let nv = nodes.len();
        let mut cuf = UnionFind::new(nv);
        for t in &tris {
            cuf.union(t[0], t[1]);
            cuf.union(t[0], t[2]);
        }
        let mut comp = vec![u32::MAX; nv];
        let mut root_comp = vec![u32::MAX; nv];
        let mut ncomp = 0;
        for v in 0..nv {
            let r = cuf.find(v as u32) as usize;
            if root_comp[r] == u32::MAX {
                root_comp[r] = ncomp as u32;
                ncomp += 1;
            }
            comp[v] = root_comp[r];
        }
        let order = vertex_order(&tris, nodes.len());
        Ok(Local {
            nodes,
            p3,
            tris,
            x,
            area,
            zero,
            boundary,
            comp,
            ncomp,
            floor,
            order,
        })
    }

    fn nv(&self) -> usize {
        self.nodes.len()
    }

    /// Cotangent weights of facet `t`: `w[i]` for edge `(i, i+1)`, the cotangent of the angle at
    /// corner `i + 2`, with the area floored.
    #[inline]
    fn cot(&self, t: usize) -> [f64; 3] {
        let x = &self.x[t];
        let a2 = 2.0 * self.area[t].max(self.floor);
        let mut w = [0.0; 3];
        for i in 0..3 {
            let k = (i + 2) % 3;
            let e1 = x[i] - x[k];
            let e2 = x[(i + 1) % 3] - x[k];
            w[i] = e1.dot(e2) / a2;
        }
        w
    }
}

/// Directed boundary edges of a triangle soup: sides `(a, b)` such that no side runs `(b, a)`.
/// Sorted by `(a, b)`. The sides are bucketed by their start (a counting sort), so each side's
/// reverse is looked for in the few sides that start at its end: linear, where sorting all the
/// sides and searching each reverse took 0.05 s for a face of 500k facets.
fn boundary_edges(tris: &[[u32; 3]]) -> Vec<[u32; 2]> {
    let n = tris
        .iter()
        .flat_map(|t| t.iter())
        .max()
        .map_or(0, |&m| m as usize + 1);
    let mut start = vec![0u32; n + 1];
    for t in tris {
        for &a in t {
            start[a as usize + 1] += 1;
        }
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut to = vec![0u32; start[n] as usize];
    for t in tris {
        for i in 0..3 {
            let a = t[i] as usize;
            to[fill[a] as usize] = t[(i + 1) % 3];
            fill[a] += 1;
        }
    }
    let row = |a: u32| &to[start[a as usize] as usize..start[a as usize + 1] as usize];
    let mut out = Vec::new();
    let mut ends: Vec<u32> = Vec::new();
    for a in 0..n as u32 {
        ends.clear();
        ends.extend(row(a).iter().copied().filter(|&b| !row(b).contains(&a)));
        ends.sort_unstable();
        out.extend(ends.iter().map(|&b| [a, b]));
    }
    out
}

/// Boundary loops when every boundary vertex has one edge in and one out: the loops as vertex
/// lists (each starting at its smallest vertex, loops ordered by it). `None` otherwise.
fn boundary_loops(nv: usize, boundary: &[[u32; 2]]) -> Option<Vec<Vec<u32>>> {
    let mut next = vec![u32::MAX; nv];
    let mut indeg = vec![0u32; nv];
    for &[a, b] in boundary {
        if next[a as usize] != u32::MAX {
            return None;
        }
        next[a as usize] = b;
        indeg[b as usize] += 1;
    }
    if boundary.iter().any(|&[a, _]| indeg[a as usize] != 1) {
        return None;
    }
    let mut seen = vec![false; nv];
    let mut loops = Vec::new();
    for v in 0..nv {
        if next[v] == u32::MAX || seen[v] {
            continue;
        }
        let mut l = Vec::new();
        let mut c = v as u32;
        while !seen[c as usize] {
            seen[c as usize] = true;
            l.push(c);
            c = next[c as usize];
            if c == u32::MAX {
                return None;
            }
        }
        if c != v as u32 {
            return None;
        }
        loops.push(l);
    }
    Some(loops)
}

// ---------------------------------------------------------------------------------------------
// Sparse Cholesky (faer, sequential)

/// The lower triangle of a symmetric sparse matrix over the free unknowns of a local mesh, in CSC
/// form with the pattern of the mesh's vertex adjacency: `block` unknowns a free vertex (1 for a
/// Laplacian, 2 for LSCM's interleaved `(u, v)`), column-major, rows ascending. Values are summed
/// in place ([`Lower::add`]), so assembly needs no triplet list.
struct Lower {
    n: usize,
    col_ptr: Vec<usize>,
    row: Vec<usize>,
    val: Vec<f64>,
}

impl Lower {
    /// The pattern of `tris` over the free vertices (`free[v]` its index, `u32::MAX` for none).
    fn new(tris: &[[u32; 3]], free: &[u32], nfree: usize, block: usize) -> Lower {
        let mut keys: Vec<u64> = Vec::with_capacity(3 * tris.len() + nfree);
        for k in 0..nfree as u64 {
            keys.push((k << 32) | k);
        }
        for t in tris {
            for i in 0..3 {
                let (a, b) = (free[t[i] as usize], free[t[(i + 1) % 3] as usize]);
                if a != u32::MAX && b != u32::MAX {
                    let (c, r) = if a < b { (a, b) } else { (b, a) };
                    keys.push(((c as u64) << 32) | r as u64);
                }
            }
        }
        keys.sort_unstable();
        keys.dedup();
        let n = block * nfree;
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row = Vec::with_capacity(keys.len() * block * block);
        col_ptr.push(0);
        let mut s = 0;
        for k in 0..nfree {
            let mut e = s;
            while e < keys.len() && (keys[e] >> 32) as usize == k {
                e += 1;
            }
            for d in 0..block {
                // rows of column block·k + d: the lower part of the diagonal block, then the blocks
                // of the neighbours m > k (keys[s] is the diagonal)
                for dd in d..block {
                    row.push(block * k + dd);
                }
                for &key in &keys[s + 1..e] {
                    let m = (key & 0xffff_ffff) as usize;
                    for dd in 0..block {
                        row.push(block * m + dd);
                    }
                }
                col_ptr.push(row.len());
            }
            s = e;
        }
        let val = vec![0.0; row.len()];
        Lower {
            n,
            col_ptr,
            row,
            val,
        }
    }

    /// Add `v` at `(r, c)` (either triangle; the lower one is stored). An entry outside the pattern
    /// is ignored (it cannot happen for the mesh the pattern was built from).
    #[inline]
    fn add(&mut self, r: usize, c: usize, v: f64) {
        let (r, c) = if r >= c { (r, c) } else { (c, r) };
        let (s, e) = (self.col_ptr[c], self.col_ptr[c + 1]);
        if let Ok(i) = self.row[s..e].binary_search(&r) {
            self.val[s + i] += v;
        }
    }

    fn into_parts(self) -> (SymbolicSparseColMat<usize>, Vec<f64>) {
        // valid by construction (rows ascending and in range in every column)
        let sym = SymbolicSparseColMat::new_checked(self.n, self.n, self.col_ptr, None, self.row);
        (sym, self.val)
    }
}

/// AMD elimination order of the `nv` vertices of `tris` (empty if faer refuses).
fn vertex_order(tris: &[[u32; 3]], nv: usize) -> Vec<u32> {
    if nv == 0 {
        return Vec::new();
    }
    let all: Vec<u32> = (0..nv as u32).collect();
    let (sym, _) = Lower::new(tris, &all, nv, 1).into_parts();
    let (mut fwd, mut inv) = (vec![0usize; nv], vec![0usize; nv]);
    let Ok(mut buf) = MemBuffer::try_new(amd::order_scratch::<usize>(nv, sym.compute_nnz())) else {
        return Vec::new();
    };
    match amd::order(
        &mut fwd,
        &mut inv,
        sym.as_ref(),
        amd::Control::default(),
        MemStack::new(&mut buf),
    ) {
        Ok(_) => fwd.into_iter().map(|v| v as u32).collect(),
        Err(_) => Vec::new(),
    }
}

/// The elimination order of a system over the free vertices (`free[v]`, `u32::MAX` for a pinned
/// vertex; `block` unknowns a vertex, numbered `block·free + d`) that follows the vertex order:
/// `(forward, inverse)` as faer's permutations, or `None` without a vertex order.
fn system_order(order: &[u32], free: &[u32], block: usize, n: usize) -> Option<Perm> {
    if order.len() != free.len() {
        return None;
    }
    let mut fwd = Vec::with_capacity(n);
    for &v in order {
        let f = free[v as usize];
        if f != u32::MAX {
            for d in 0..block {
                fwd.push(block * f as usize + d);
            }
        }
    }
    if fwd.len() != n {
        return None;
    }
    let mut inv = vec![0usize; n];
    for (i, &o) in fwd.iter().enumerate() {
        inv[o] = i;
    }
    Some((fwd, inv))
}

/// A permutation as faer takes it: `forward[new] = old` and its inverse.
type Perm = (Vec<usize>, Vec<usize>);

struct Chol {
    sym: SymbolicCholesky<usize>,
    vals: Vec<f64>,
    buf: MemBuffer,
    n: usize,
}

impl Chol {
    /// Factor the SPD matrix whose lower triangle `a` holds, eliminated in the order `perm`
    /// (see [`system_order`]; AMD on `a` itself without one).
    fn factor(a: Lower, perm: Option<Perm>) -> Result<Chol, String> {
        let n = a.n;
        let (sym_a, val) = a.into_parts();
        let a = SparseColMatRef::new(sym_a.as_ref(), &val);
        let ordering = match &perm {
            Some((f, i)) => SymmetricOrdering::Custom(PermRef::new_checked(f, i, n)),
            None => SymmetricOrdering::Amd,
        };
        let sym =
            factorize_symbolic_cholesky(a.symbolic(), Side::Lower, ordering, Default::default())
                .map_err(|e| format!("symbolic factorization failed ({e:?})"))?;
        let req = StackReq::any_of(&[
            sym.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
            sym.solve_in_place_scratch::<f64>(2, Par::Seq),
        ]);
        let mut buf = MemBuffer::try_new(req).map_err(|_| "out of memory".to_string())?;
        let mut vals = vec![0.0; sym.len_val()];
        sym.factorize_numeric_llt::<f64>(
            &mut vals,
            a,
            Side::Lower,
            Default::default(),
            Par::Seq,
            MemStack::new(&mut buf),
            Default::default(),
        )
        .map_err(|e| {
            format!("the matrix is not positive definite ({e:?}): the face is degenerate")
        })?;
        Ok(Chol { sym, vals, buf, n })
    }

    /// Solve in place; `rhs` is `n × k` column-major, `k ≤ 2`.
    fn solve(&mut self, rhs: &mut [f64], k: usize) {
        if self.n == 0 {
            return;
        }
        let m = MatMut::from_column_major_slice_mut(rhs, self.n, k);
        LltRef::new(&self.sym, &self.vals).solve_in_place_with_conj(
            Conj::No,
            m,
            Par::Seq,
            MemStack::new(&mut self.buf),
        );
    }
}

// ---------------------------------------------------------------------------------------------
// LSCM

/// Farthest pair among `cand` (repeated double sweep; ties to the first).
fn far_pair(p3: &[DVec3], cand: &[u32]) -> (u32, u32) {
    let far = |from: u32| -> u32 {
        let o = p3[from as usize];
        let mut best = (from, -1.0);
        for &c in cand {
            let d = (p3[c as usize] - o).length_squared();
            if d > best.1 {
                best = (c, d);
            }
        }
        best.0
    };
    let mut a = far(cand[0]);
    let mut b = far(a);
    let mut d = (p3[a as usize] - p3[b as usize]).length_squared();
    for _ in 0..3 {
        let c = far(b);
        let dc = (p3[c as usize] - p3[b as usize]).length_squared();
        if dc <= d {
            break;
        }
        (a, b, d) = (b, c, dc);
    }
    if a > b {
        (b, a)
    } else {
        (a, b)
    }
}

/// Two pins per component: vertex and UV. Components are laid out along +x, 3D-distance apart.
fn lscm_pins(l: &Local) -> Vec<(u32, DVec2)> {
    let mut cand: Vec<Vec<u32>> = vec![Vec::new(); l.ncomp];
    let mut on_b = vec![false; l.nv()];
    for &[a, _] in &l.boundary {
        on_b[a as usize] = true;
    }
    for v in 0..l.nv() {
        if on_b[v] {
            cand[l.comp[v] as usize].push(v as u32);
        }
    }
    // components without boundary (closed): all their vertices
    for v in 0..l.nv() {
        let c = l.comp[v] as usize;
        if !on_b[v] && cand[c].first().is_none_or(|&f| !on_b[f as usize]) {
            cand[c].push(v as u32);
        }
    }
    let mut pins = Vec::with_capacity(2 * l.ncomp);
    let mut x0 = 0.0;
    for c in cand {
        if c.is_empty() {
            continue;
        }
        let (a, b) = far_pair(&l.p3, &c);
        let mut d = (l.p3[a as usize] - l.p3[b as usize]).length();
        if !(d > 0.0 && d.is_finite()) {
            d = 1.0;
        }
        pins.push((a, DVec2::new(x0, 0.0)));
        if b != a {
            pins.push((b, DVec2::new(x0 + d, 0.0)));
        }
        x0 += 2.0 * d;
    }
    pins
}

/// LSCM with the given pins. Fills `uv`.
fn lscm(l: &Local, pins: &[(u32, DVec2)], uv: &mut [DVec2]) -> Result<(), String> {
    let nv = l.nv();
    let mut free = vec![0u32; nv];
    let mut pinned = vec![false; nv];
    for &(v, q) in pins {
        pinned[v as usize] = true;
        uv[v as usize] = q;
    }
    let mut m = 0u32;
    for v in 0..nv {
        if !pinned[v] {
            free[v] = m;
            m += 1;
        }
    }
    let n = 2 * m as usize;
    let coded: Vec<u32> = (0..nv)
        .map(|v| if pinned[v] { u32::MAX } else { free[v] })
        .collect();
    let mut mat = Lower::new(&l.tris, &coded, m as usize, 2);
    let mut rhs = vec![0.0; n];
    for (t, tri) in l.tris.iter().enumerate() {
        let x = &l.x[t];
        let c = 1.0 / (4.0 * l.area[t].max(l.floor));
        let mut a = [0.0; 3];
        let mut b = [0.0; 3];
        for j in 0..3 {
            let e = x[(j + 2) % 3] - x[(j + 1) % 3];
            a[j] = e.x;
            b[j] = e.y;
        }
        // variables: (vertex, 0 = u / 1 = v)
        for j in 0..3 {
            for k in 0..3 {
                let uu = c * (a[j] * a[k] + b[j] * b[k]);
                let uv_ = c * (b[j] * a[k] - a[j] * b[k]); // H[u_j, v_k]
                let vu = -uv_; // H[v_j, u_k] = c (a_j b_k − b_j a_k)
                let (vj, vk) = (tri[j] as usize, tri[k] as usize);
                for (dj, dk, val) in [(0, 0, uu), (1, 1, uu), (0, 1, uv_), (1, 0, vu)] {
                    if pinned[vj] {
                        continue;
                    }
                    let row = 2 * free[vj] as usize + dj;
                    if pinned[vk] {
                        let q = uv[vk];
                        rhs[row] -= val * if dk == 0 { q.x } else { q.y };
                    } else {
                        let col = 2 * free[vk] as usize + dk;
                        if row >= col {
                            mat.add(row, col, val);
                        }
                    }
                }
            }
        }
    }
    if n > 0 {
        let mut ch = Chol::factor(mat, system_order(&l.order, &coded, 2, n))?;
        ch.solve(&mut rhs, 1);
    }
    for v in 0..nv {
        if !pinned[v] {
            let i = 2 * free[v] as usize;
            uv[v] = DVec2::new(rhs[i], rhs[i + 1]);
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// ARAP

struct Arap {
    /// The Laplacian's lower triangle and its elimination order until [`Arap::factor`], then its
    /// factor.
    mat: Option<(Lower, Option<Perm>)>,
    chol: Option<Chol>,
    /// Free index of each vertex (`u32::MAX` for a pin).
    free: Vec<u32>,
    w: Vec<[f64; 3]>,
    /// Rotation (cos, sin) of each facet from the last local step.
    rot: Vec<DVec2>,
    rhs: Vec<f64>,
    m: usize,
    /// [`FlattenOptions::settled`] times Σ w·l² over all facet edges (the energy scale): no
    /// global step from a map at or below this energy.
    settled: f64,
    /// [`FlattenOptions::anderson`].
    anderson: usize,
}

impl Arap {
    /// Cotangent Laplacian with one pin a component (its first vertex), assembled; it is factored
    /// by [`Arap::factor`], which a map that is already settled never needs.
    fn new(l: &Local, settled: f64, anderson: usize) -> Arap {
        let nv = l.nv();
        let mut free = vec![u32::MAX; nv];
        let mut has_pin = vec![false; l.ncomp];
        let mut m = 0u32;
        for v in 0..nv {
            let c = l.comp[v] as usize;
            if !has_pin[c] {
                has_pin[c] = true;
            } else {
                free[v] = m;
                m += 1;
            }
        }
        let m = m as usize;
        let w: Vec<[f64; 3]> = (0..l.tris.len()).map(|t| l.cot(t)).collect();
        let mut mat = Lower::new(&l.tris, &free, m, 1);
        let mut scale = 0.0;
        for (t, tri) in l.tris.iter().enumerate() {
            for i in 0..3 {
                let (a, b) = (tri[i] as usize, tri[(i + 1) % 3] as usize);
                let wi = w[t][i];
                scale += wi.abs() * (l.x[t][i] - l.x[t][(i + 1) % 3]).length_squared();
                let (fa, fb) = (free[a], free[b]);
                if fa != u32::MAX {
                    mat.add(fa as usize, fa as usize, wi);
                }
                if fb != u32::MAX {
                    mat.add(fb as usize, fb as usize, wi);
                }
                if fa != u32::MAX && fb != u32::MAX {
                    mat.add(fa as usize, fb as usize, -wi);
                }
            }
        }
        let perm = system_order(&l.order, &free, 1, m);
        Arap {
            mat: Some((mat, perm)),
            chol: None,
            free,
            w,
            rot: vec![DVec2::X; l.tris.len()],
            rhs: vec![0.0; 2 * m],
            m,
            settled: settled * scale,
            anderson,
        }
    }

    /// Factor the Laplacian (once; later calls return the first call's result).
    fn factor(&mut self) -> Result<(), String> {
        if let Some((mat, perm)) = self.mat.take() {
            self.chol = Some(Chol::factor(mat, perm)?);
        }
        if self.chol.is_some() {
            Ok(())
        } else {
            Err("the factorization failed earlier".to_string())
        }
    }

    /// The energy of `uv` (a local step) is at most the settled level: no ARAP step is needed.
    fn is_settled(&mut self, l: &Local, uv: &[DVec2]) -> bool {
        self.local(l, uv) <= self.settled
    }

    /// Local step on `uv`: rotations and the energy.
    fn local(&mut self, l: &Local, uv: &[DVec2]) -> f64 {
        let mut e = 0.0;
        for (t, tri) in l.tris.iter().enumerate() {
            let x = &l.x[t];
            let w = &self.w[t];
            // S = Σ w (Δu)(Δx)ᵀ
            let (mut s00, mut s01, mut s10, mut s11) = (0.0, 0.0, 0.0, 0.0);
            for i in 0..3 {
                let j = (i + 1) % 3;
                let du = uv[tri[i] as usize] - uv[tri[j] as usize];
                let dx = x[i] - x[j];
                s00 += w[i] * du.x * dx.x;
                s01 += w[i] * du.x * dx.y;
                s10 += w[i] * du.y * dx.x;
                s11 += w[i] * du.y * dx.y;
            }
            // closest rotation to S in 2D: the direction of (s00 + s11, s10 − s01)
            let r = DVec2::new(s00 + s11, s10 - s01)
                .try_normalize()
                .unwrap_or(DVec2::X);
            self.rot[t] = r;
            for i in 0..3 {
                let j = (i + 1) % 3;
                let du = uv[tri[i] as usize] - uv[tri[j] as usize];
                let rx = r.rotate(x[i] - x[j]);
                e += w[i] * (du - rx).length_squared();
            }
        }
        e
    }

    /// Global step: solve for the free vertices with the current rotations; pins keep their UV.
    /// `false` (and `uv` unchanged) when the Laplacian could not be factored.
    fn global(&mut self, l: &Local, uv: &mut [DVec2]) -> bool {
        if self.factor().is_err() {
            return false;
        }
        let m = self.m;
        self.rhs.iter_mut().for_each(|x| *x = 0.0);
        for (t, tri) in l.tris.iter().enumerate() {
            let x = &l.x[t];
            let r = self.rot[t];
            for i in 0..3 {
                let j = (i + 1) % 3;
                let (a, b) = (tri[i] as usize, tri[j] as usize);
                let wi = self.w[t][i];
                let d = wi * r.rotate(x[i] - x[j]);
                let (fa, fb) = (self.free[a], self.free[b]);
                if fa != u32::MAX {
                    self.rhs[fa as usize] += d.x;
                    self.rhs[m + fa as usize] += d.y;
                    if fb == u32::MAX {
                        self.rhs[fa as usize] += wi * uv[b].x;
                        self.rhs[m + fa as usize] += wi * uv[b].y;
                    }
                }
                if fb != u32::MAX {
                    self.rhs[fb as usize] -= d.x;
                    self.rhs[m + fb as usize] -= d.y;
                    if fa == u32::MAX {
                        self.rhs[fb as usize] += wi * uv[a].x;
                        self.rhs[m + fb as usize] += wi * uv[a].y;
                    }
                }
            }
        }
        let mut rhs = std::mem::take(&mut self.rhs);
        if let Some(ch) = self.chol.as_mut() {
            ch.solve(&mut rhs, 2);
        }
        for v in 0..uv.len() {
            let f = self.free[v];
            if f != u32::MAX {
                uv[v] = DVec2::new(rhs[f as usize], rhs[m + f as usize]);
            }
        }
        self.rhs = rhs;
        true
    }

    /// Up to `max` iterations (global solves) from `uv`, stopping at the tolerance, Anderson
    /// accelerated unless [`FlattenOptions::anderson`] is 0. Returns iterations done.
    fn run(&mut self, l: &Local, uv: &mut [DVec2], max: usize, tol: f64) -> usize {
        if self.anderson > 0 {
            return self.run_anderson(l, uv, max, tol);
        }
        let mut prev = f64::INFINITY;
        for it in 0..max {
            let e = self.local(l, uv);
            if !e.is_finite() {
                return it;
            }
            if e <= self.settled || converged(prev, e, tol) {
                return it;
            }
            prev = e;
            if !self.global(l, uv) {
                return it;
            }
        }
        max
    }

    /// [`Arap::run`] with Anderson acceleration (see [`Anderson`]).
    fn run_anderson(&mut self, l: &Local, uv: &mut [DVec2], max: usize, tol: f64) -> usize {
        let n = uv.len();
        let mut e = self.local(l, uv);
        if !e.is_finite() || e <= self.settled || max == 0 {
            return 0;
        }
        // g = G(x) and f = g − x for the current iterate x = uv; `gn` the next G
        let mut g = uv.to_vec();
        if !self.global(l, &mut g) {
            return 0;
        }
        let mut it = 1;
        let mut f: Vec<DVec2> = (0..n).map(|v| g[v] - uv[v]).collect();
        let mut gn = vec![DVec2::ZERO; n];
        let mut acc = Anderson::new(self.anderson);
        loop {
            let accelerated = acc.extrapolate(&g, &f, uv);
            let mut e_new = self.local(l, uv);
            if accelerated && e_new.partial_cmp(&e) != Some(std::cmp::Ordering::Less) {
                // not a descent: the plain step (its energy is at most e)
                uv.copy_from_slice(&g);
                e_new = self.local(l, uv);
            }
            if !e_new.is_finite() || e_new <= self.settled || converged(e, e_new, tol) || it >= max
            {
                return it;
            }
            e = e_new;
            gn.copy_from_slice(uv);
            if !self.global(l, &mut gn) {
                return it;
            }
            it += 1;
            acc.push(&gn, &g, uv, &mut f);
            std::mem::swap(&mut g, &mut gn);
        }
    }
}

/// Anderson acceleration (type II, Walker & Ni 2011) of the ARAP fixed-point map `x → G(x)` (a
/// local step, then the global solve), as Peng et al. 2018 use it for local/global solvers:
/// with `f = G(x) − x`, the next iterate is `G(x_k) − Σ_j θ_j ΔG_j`, `θ` the least-squares fit of
/// `f_k` by the last `depth` differences `Δf_j` (their Gram matrix, regularized by 1e-10 of its
/// trace, updated one column a step). [`Arap::run_anderson`] takes the plain step `G(x_k)`
/// instead wherever the combination does not lower the energy, so the energy falls at every
/// step as in the plain iterations. The plain iterations converge slowly on curved faces (the
/// smooth, long-wave part of the error shrinks little per step); on the 1M-shell generated
/// deck's 250k-facet faces the energy the plain iterations reach after 28 steps is reached
/// after 7, and the tolerance stops them at 10 instead of the 30-step cap, below the energy of
/// those 30. Memory: `2 · depth` vectors of the face's vertices.
struct Anderson {
    depth: usize,
    /// `ΔG_j` (ring buffer, slot `next` is the oldest once full).
    dg: Vec<Vec<DVec2>>,
    /// `Δf_j`, same slots.
    df: Vec<Vec<DVec2>>,
    /// `Δf_i · Δf_j`.
    gram: nalgebra::DMatrix<f64>,
    next: usize,
}

fn dot2(a: &[DVec2], b: &[DVec2]) -> f64 {
    a.iter().zip(b).map(|(p, q)| p.dot(*q)).sum()
}

impl Anderson {
    fn new(depth: usize) -> Anderson {
        Anderson {
            depth,
            dg: Vec::new(),
            df: Vec::new(),
            gram: nalgebra::DMatrix::zeros(depth, depth),
            next: 0,
        }
    }

    /// The next iterate into `x`: the combination when there is history and its system solves
    /// (returns `true`), else `g`.
    fn extrapolate(&self, g: &[DVec2], f: &[DVec2], x: &mut [DVec2]) -> bool {
        x.copy_from_slice(g);
        let k = self.df.len();
        if k == 0 {
            return false;
        }
        let mut a = self.gram.view((0, 0), (k, k)).into_owned();
        let tr: f64 = (0..k).map(|i| a[(i, i)]).sum();
        if !(tr.is_finite() && tr > 0.0) {
            return false;
        }
        for i in 0..k {
            a[(i, i)] += 1e-10 * tr;
        }
        let b = nalgebra::DVector::from_iterator(k, self.df.iter().map(|d| dot2(d, f)));
        let Some(th) = a.cholesky().map(|c| c.solve(&b)) else {
            return false;
        };
        if !th.iter().all(|t| t.is_finite()) {
            return false;
        }
        for (j, d) in self.dg.iter().enumerate() {
            let t = th[j];
            for (xv, dv) in x.iter_mut().zip(d) {
                *xv -= t * *dv;
            }
        }
        true
    }

    /// Record the step from the iterate with `G = g` and residual `f` to the iterate `x` with
    /// `G = gn`; `f` becomes the new residual `gn − x`.
    fn push(&mut self, gn: &[DVec2], g: &[DVec2], x: &[DVec2], f: &mut [DVec2]) {
        let n = x.len();
        let s = if self.df.len() < self.depth {
            self.df.push(vec![DVec2::ZERO; n]);
            self.dg.push(vec![DVec2::ZERO; n]);
            self.df.len() - 1
        } else {
            let s = self.next;
            self.next = (s + 1) % self.depth;
            s
        };
        let (df, dg) = (&mut self.df[s], &mut self.dg[s]);
        for v in 0..n {
            let fv = gn[v] - x[v];
            df[v] = fv - f[v];
            dg[v] = gn[v] - g[v];
            f[v] = fv;
        }
        for j in 0..self.df.len() {
            let d = dot2(&self.df[s], &self.df[j]);
            self.gram[(s, j)] = d;
            self.gram[(j, s)] = d;
        }
    }
}

/// Relative change of the energy from `prev` to `e` at most `tol` (never on the first iteration).
#[inline]
fn converged(prev: f64, e: f64, tol: f64) -> bool {
    prev.is_finite() && (prev - e).abs() <= tol * prev.abs().max(f64::MIN_POSITIVE)
}

// ---------------------------------------------------------------------------------------------
// Tutte

/// Tutte embedding of a disk: the loop on a circle by 3D arc length (circumference = loop length),
/// interior vertices at the mean of their neighbours (uniform weights).
fn tutte(l: &Local, lp: &[u32], uv: &mut [DVec2]) -> Result<(), String> {
    let nv = l.nv();
    let mut on = vec![false; nv];
    let mut s = Vec::with_capacity(lp.len());
    let mut acc = 0.0;
    for i in 0..lp.len() {
        s.push(acc);
        on[lp[i] as usize] = true;
        acc += (l.p3[lp[(i + 1) % lp.len()] as usize] - l.p3[lp[i] as usize]).length();
    }
    let total = acc;
    let r = total / std::f64::consts::TAU;
    for i in 0..lp.len() {
        // equal spacing when the loop has no length
        let th = if total > 0.0 {
            std::f64::consts::TAU * s[i] / total
        } else {
            std::f64::consts::TAU * i as f64 / lp.len() as f64
        };
        let rr = if r > 0.0 { r } else { 1.0 };
        uv[lp[i] as usize] = DVec2::new(rr * th.cos(), rr * th.sin());
    }
    let mut free = vec![u32::MAX; nv];
    let mut m = 0usize;
    for v in 0..nv {
        if !on[v] {
            free[v] = m as u32;
            m += 1;
        }
    }
    let mut mat = Lower::new(&l.tris, &free, m, 1);
    let mut rhs = vec![0.0; 2 * m];
    for tri in &l.tris {
        for i in 0..3 {
            let (a, b) = (tri[i] as usize, tri[(i + 1) % 3] as usize);
            for (p, q) in [(a, b), (b, a)] {
                let fp = free[p];
                if fp == u32::MAX {
                    continue;
                }
                mat.add(fp as usize, fp as usize, 1.0);
                let fq = free[q];
                if fq == u32::MAX {
                    rhs[fp as usize] += uv[q].x;
                    rhs[m + fp as usize] += uv[q].y;
                } else if fp > fq {
                    mat.add(fp as usize, fq as usize, -1.0);
                }
            }
        }
    }
    if m > 0 {
        let mut ch = Chol::factor(mat, system_order(&l.order, &free, 1, m))?;
        ch.solve(&mut rhs, 2);
    }
    for v in 0..nv {
        if free[v] != u32::MAX {
            uv[v] = DVec2::new(rhs[free[v] as usize], rhs[m + free[v] as usize]);
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Checks and distortion

#[inline]
fn c(p: DVec2) -> robust::Coord<f64> {
    robust::Coord { x: p.x, y: p.y }
}

fn check(uv: &[DVec2], tris: &[[u32; 3]], boundary: &[[u32; 2]], zero: &[u32]) -> Injectivity {
    let mut r = Injectivity::default();
    let get = |v: u32| uv.get(v as usize).copied().unwrap_or(DVec2::NAN);
    for (t, tri) in tris.iter().enumerate() {
        let (a, b, cc) = (get(tri[0]), get(tri[1]), get(tri[2]));
        let finite = a.is_finite() && b.is_finite() && cc.is_finite();
        let o = if finite {
            robust::orient2d(c(a), c(b), c(cc))
        } else {
            0.0
        };
        if o > 0.0 {
            continue;
        }
        if finite && zero.binary_search(&(t as u32)).is_ok() {
            let lmax = (b - a)
                .length_squared()
                .max((cc - b).length_squared())
                .max((a - cc).length_squared());
            if o.abs() <= ZERO_AREA_UV_TOL * lmax {
                r.excused += 1;
                continue;
            }
        }
        if o < 0.0 {
            r.inverted += 1;
        } else {
            r.degenerate += 1;
        }
    }
    r.boundary_overlaps = boundary_overlaps(uv, boundary);
    r
}

/// Pairs of boundary segments sharing no vertex that cross or touch, exactly, or come nearer
/// than [`NEAR_TOUCH`] times the mean boundary segment, through a grid.
fn boundary_overlaps(uv: &[DVec2], seg: &[[u32; 2]]) -> usize {
    let n = seg.len();
    if n < 2 {
        return 0;
    }
    let get = |v: u32| uv.get(v as usize).copied().unwrap_or(DVec2::NAN);
    let mut bad = 0;
    let mut lo = DVec2::splat(f64::INFINITY);
    let mut hi = DVec2::splat(f64::NEG_INFINITY);
    let mut len = 0.0;
    for &[a, b] in seg {
        let (p, q) = (get(a), get(b));
        if !(p.is_finite() && q.is_finite()) {
            bad += 1;
            continue;
        }
        lo = lo.min(p).min(q);
        hi = hi.max(p).max(q);
        len += (q - p).length();
    }
    if bad > 0 || !(lo.x <= hi.x && lo.y <= hi.y) {
        return bad;
    }
    let mean = len / n as f64;
    let near = NEAR_TOUCH * mean;
    lo -= DVec2::splat(near);
    hi += DVec2::splat(near);
    let ext = hi - lo;
    let cell = mean.max((ext.x * ext.y / n as f64).sqrt()).max(1e-300);
    let max_cells = 4 * n + 16;
    let mut nx = ((ext.x / cell).floor() as usize + 1).max(1);
    let mut ny = ((ext.y / cell).floor() as usize + 1).max(1);
    while nx * ny > max_cells {
        nx = nx.div_ceil(2);
        ny = ny.div_ceil(2);
    }
    // Cell ranges of the segments' boxes; coarsen while long segments (a badly folded map) would
    // fill too many cells, so memory stays linear.
    let max_entries = 32 * n + 1024;
    let ranges = loop {
        let sx = if ext.x > 0.0 { nx as f64 / ext.x } else { 0.0 };
        let sy = if ext.y > 0.0 { ny as f64 / ext.y } else { 0.0 };
        let cell_of = |p: DVec2| -> (usize, usize) {
            let i = (((p.x - lo.x) * sx) as usize).min(nx - 1);
            let j = (((p.y - lo.y) * sy) as usize).min(ny - 1);
            (i, j)
        };
        let ranges: Vec<[usize; 4]> = seg
            .iter()
            .map(|&[a, b]| {
                let (p, q) = (get(a), get(b));
                let (i0, j0) = cell_of(p.min(q) - DVec2::splat(near));
                let (i1, j1) = cell_of(p.max(q) + DVec2::splat(near));
                [i0, j0, i1, j1]
            })
            .collect();
        let entries: usize = ranges
            .iter()
            .map(|r| (r[2] - r[0] + 1) * (r[3] - r[1] + 1))
            .sum();
        if entries <= max_entries || nx * ny == 1 {
            break ranges;
        }
        nx = nx.div_ceil(2);
        ny = ny.div_ceil(2);
    };
    // CSR of segments per cell
    let mut cnt = vec![0u32; nx * ny + 1];
    for r in &ranges {
        for j in r[1]..=r[3] {
            for i in r[0]..=r[2] {
                cnt[j * nx + i + 1] += 1;
            }
        }
    }
    for k in 0..nx * ny {
        cnt[k + 1] += cnt[k];
    }
    let mut fill = cnt.clone();
    let mut items = vec![0u32; cnt[nx * ny] as usize];
    for (s, r) in ranges.iter().enumerate() {
        for j in r[1]..=r[3] {
            for i in r[0]..=r[2] {
                let k = j * nx + i;
                items[fill[k] as usize] = s as u32;
                fill[k] += 1;
            }
        }
    }
    let mut count = 0;
    for j in 0..ny {
        for i in 0..nx {
            let k = j * nx + i;
            let cell_items = &items[cnt[k] as usize..cnt[k + 1] as usize];
            for (x, &s) in cell_items.iter().enumerate() {
                for &t in &cell_items[x + 1..] {
                    let (rs, rt) = (ranges[s as usize], ranges[t as usize]);
                    // count the pair only in the first cell both cover
                    if rs[0].max(rt[0]) != i || rs[1].max(rt[1]) != j {
                        continue;
                    }
                    let [a, b] = seg[s as usize];
                    let [p, q] = seg[t as usize];
                    if a == p || a == q || b == p || b == q {
                        continue;
                    }
                    let (a, b, p, q) = (get(a), get(b), get(p), get(q));
                    if segments_meet(a, b, p, q) || segments_near(a, b, p, q, near) {
                        count += 1;
                    }
                }
            }
        }
    }
    count
}

/// Is an end of one of the segments `ab` and `pq` within `d` of the other segment (for segments
/// that do not meet, the distance between them is at one end)?
fn segments_near(a: DVec2, b: DVec2, p: DVec2, q: DVec2, d: f64) -> bool {
    let to = |x: DVec2, u: DVec2, v: DVec2| {
        dist_point_segment(x.extend(0.0), u.extend(0.0), v.extend(0.0))
    };
    to(a, p, q) <= d || to(b, p, q) <= d || to(p, a, b) <= d || to(q, a, b) <= d
}

/// Exact: do closed segments `ab` and `pq` share a point?
fn segments_meet(a: DVec2, b: DVec2, p: DVec2, q: DVec2) -> bool {
    let o1 = robust::orient2d(c(a), c(b), c(p));
    let o2 = robust::orient2d(c(a), c(b), c(q));
    let o3 = robust::orient2d(c(p), c(q), c(a));
    let o4 = robust::orient2d(c(p), c(q), c(b));
    let on = |u: DVec2, v: DVec2, w: DVec2| {
        w.x >= u.x.min(v.x) && w.x <= u.x.max(v.x) && w.y >= u.y.min(v.y) && w.y <= u.y.max(v.y)
    };
    if ((o1 > 0.0 && o2 < 0.0) || (o1 < 0.0 && o2 > 0.0))
        && ((o3 > 0.0 && o4 < 0.0) || (o3 < 0.0 && o4 > 0.0))
    {
        return true;
    }
    (o1 == 0.0 && on(a, b, p))
        || (o2 == 0.0 && on(a, b, q))
        || (o3 == 0.0 && on(p, q, a))
        || (o4 == 0.0 && on(p, q, b))
}

/// Distortion figures of `uv` (already scaled).
fn distortion(l: &Local, uv: &[DVec2]) -> (Dist, Dist, f64) {
    let mut conf = (f64::NEG_INFINITY, 0.0, f64::INFINITY);
    let mut area = (f64::NEG_INFINITY, 0.0, f64::INFINITY);
    let mut worse = 0usize;
    let mut n = 0usize;
    let mut zi = 0;
    for (t, tri) in l.tris.iter().enumerate() {
        if l.zero.get(zi) == Some(&(t as u32)) {
            zi += 1;
            continue;
        }
        let u = [
            uv[tri[0] as usize],
            uv[tri[1] as usize],
            uv[tri[2] as usize],
        ];
        let Some((s1, s2)) = map_singular_values(&l.x[t], &u) else {
            continue;
        };
        let cd = if s2 > 0.0 { s1 / s2 } else { f64::INFINITY };
        let ad = s1 * s2;
        n += 1;
        conf = (conf.0.max(cd), conf.1 + cd, conf.2.min(cd));
        area = (area.0.max(ad), area.1 + ad, area.2.min(ad));
        if !(cd <= DISTORTION_LIMIT && ad <= DISTORTION_LIMIT && ad * DISTORTION_LIMIT >= 1.0) {
            worse += 1;
        }
    }
    if n == 0 {
        return (Dist::default(), Dist::default(), 0.0);
    }
    let d = |x: (f64, f64, f64)| Dist {
        max: x.0,
        mean: x.1 / n as f64,
        min: x.2,
    };
    (d(conf), d(area), worse as f64 / n as f64)
}

/// Scale `uv` so its signed area equals the 3D area (about the pin-free centroid, i.e. the
/// origin); a non-positive UV area leaves it unscaled.
fn scale_to_area(l: &Local, uv: &mut [DVec2]) {
    let mut a_uv = 0.0;
    for tri in &l.tris {
        let (a, b, c) = (
            uv[tri[0] as usize],
            uv[tri[1] as usize],
            uv[tri[2] as usize],
        );
        a_uv += 0.5 * cross2(b - a, c - a);
    }
    let a3: f64 = l.area.iter().sum();
    if a_uv > 0.0 && a_uv.is_finite() {
        let s = (a3 / a_uv).sqrt();
        for p in uv.iter_mut() {
            *p *= s;
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The driver

struct Candidate {
    uv: Vec<DVec2>,
    check: Injectivity,
    method: Method,
}

fn evaluate(l: &Local, mut uv: Vec<DVec2>, method: Method) -> Candidate {
    scale_to_area(l, &mut uv);
    let check = check(&uv, &l.tris, &l.boundary, &l.zero);
    Candidate { uv, check, method }
}

fn flatten_local(l: &Local, opts: &FlattenOptions) -> FaceUv {
    let nv = l.nv();
    let loops = boundary_loops(nv, &l.boundary);
    let mut notes: Vec<String> = Vec::new();
    let mut iterations = 0;
    let mut cands: Vec<Candidate> = Vec::new();
    let tol = if opts.tolerance.is_finite() && opts.tolerance >= 0.0 {
        opts.tolerance
    } else {
        DEFAULT_TOLERANCE
    };
    // 1. LSCM
    let mut uv0 = vec![DVec2::ZERO; nv];
    let pins = lscm_pins(l);
    let lscm_ok = match lscm(l, &pins, &mut uv0) {
        Ok(()) => true,
        Err(e) => {
            notes.push(format!("lscm failed: {e}"));
            false
        }
    };
    let lscm_c = lscm_ok.then(|| evaluate(l, uv0.clone(), Method::Lscm));
    let settled = if opts.settled.is_finite() && opts.settled >= 0.0 {
        opts.settled
    } else {
        DEFAULT_SETTLED
    };
    let mut arap =
        if opts.arap_iterations > 0 || opts.fallback_iterations > 0 || opts.guarded_steps > 0 {
            let mut a = Arap::new(l, settled, opts.anderson);
            // an injective LSCM map that is already settled is the ARAP result (no step is
            // taken from it, no fallback is needed): the factorization is skipped
            let skip = lscm_c
                .as_ref()
                .is_some_and(|c| c.check.is_injective() && a.is_settled(l, &c.uv));
            match if skip { Ok(()) } else { a.factor() } {
                Ok(()) => Some(a),
                Err(e) => {
                    notes.push(format!("arap failed: {e}"));
                    None
                }
            }
        } else {
            None
        };
    let mut done: Option<Candidate> = None;
    if let Some(lscm_c) = lscm_c {
        match (&mut arap, opts.arap_iterations) {
            (Some(a), k) if k > 0 => {
                // 2. ARAP from the (scaled) LSCM map
                let mut uv = lscm_c.uv.clone();
                iterations += a.run(l, &mut uv, k, tol);
                let c = evaluate(l, uv, Method::Arap);
                if c.check.is_injective() {
                    done = Some(c);
                } else if lscm_c.check.is_injective() {
                    // keep LSCM, improved by ARAP steps that never fold it
                    let mut uv = lscm_c.uv.clone();
                    let (steps, kept) = guarded(l, a, &mut uv, opts.guarded_steps, tol);
                    iterations += steps;
                    let g = evaluate(l, uv, Method::LscmArap);
                    if kept > 0 && g.check.is_injective() {
                        notes.push(format!(
                            "arap folded ({}); lscm + {kept} flip-guarded arap steps",
                            describe(&c.check)
                        ));
                        done = Some(g);
                    } else {
                        notes.push(format!("arap folded ({}); kept lscm", describe(&c.check)));
                        done = Some(lscm_c);
                    }
                } else {
                    notes.push(format!(
                        "arap folded ({}), lscm folded ({})",
                        describe(&c.check),
                        describe(&lscm_c.check)
                    ));
                    // 3. more ARAP iterations
                    let mut uv = c.uv.clone();
                    cands.push(lscm_c);
                    cands.push(c);
                    let mut extra = 0;
                    while extra < opts.fallback_iterations {
                        let step = CHECK_EVERY.min(opts.fallback_iterations - extra);
                        let did = a.run(l, &mut uv, step, 0.0);
                        extra += step;
                        iterations += did;
                        let c = evaluate(l, uv.clone(), Method::Arap);
                        if c.check.is_injective() {
                            notes.push(format!("{extra} more arap iterations"));
                            done = Some(c);
                            break;
                        }
                        if did < step {
                            cands.push(c);
                            break; // converged or stuck
                        }
                        if extra >= opts.fallback_iterations {
                            cands.push(c);
                        }
                    }
                    if done.is_none() && opts.fallback_iterations > 0 {
                        notes.push(format!("{extra} more arap iterations folded"));
                    }
                }
            }
            _ => {
                if lscm_c.check.is_injective() {
                    done = Some(lscm_c);
                } else {
                    notes.push(format!("lscm folded ({})", describe(&lscm_c.check)));
                    cands.push(lscm_c);
                }
            }
        }
    }
    // 4. Tutte + guarded ARAP for a disk
    if done.is_none() {
        let disk = loops.as_ref().is_some_and(|ls| ls.len() == 1) && l.ncomp == 1 && {
            let e = (3 * l.tris.len() + l.boundary.len()) / 2;
            nv as i64 - e as i64 + l.tris.len() as i64 == 1
        };
        if !disk {
            notes.push(format!(
                "no tutte fallback: the face is not a disk ({} loops, {} components)",
                loops.as_ref().map_or(0, |l| l.len()),
                l.ncomp
            ));
        } else if let Some(ls) = &loops {
            let mut uv = vec![DVec2::ZERO; nv];
            match tutte(l, &ls[0], &mut uv) {
                Err(e) => notes.push(format!("tutte failed: {e}")),
                Ok(()) => {
                    let start = check(&uv, &l.tris, &l.boundary, &l.zero);
                    if !start.is_injective() {
                        notes.push(format!("tutte folded ({})", describe(&start)));
                        cands.push(evaluate(l, uv, Method::Tutte));
                    } else {
                        let mut method = Method::Tutte;
                        if let Some(a) = &mut arap {
                            let (steps, kept) = guarded(l, a, &mut uv, opts.guarded_steps, tol);
                            iterations += steps;
                            if kept > 0 {
                                method = Method::TutteArap;
                            }
                            notes.push(format!("tutte + {kept} flip-guarded arap steps"));
                        } else {
                            notes.push("tutte".to_string());
                        }
                        let c = evaluate(l, uv, method);
                        if c.check.is_injective() {
                            done = Some(c);
                        } else {
                            cands.push(c);
                        }
                    }
                }
            }
        }
    }
    let best = done.or_else(|| {
        let mut best: Option<Candidate> = None;
        for c in cands {
            if best
                .as_ref()
                .is_none_or(|b| c.check.badness() < b.check.badness())
            {
                best = Some(c);
            }
        }
        best
    });
    let mut out = FaceUv {
        nodes: l.nodes.clone(),
        tris: l.tris.clone(),
        uv: vec![DVec2::ZERO; nv],
        zero_area: l.zero.clone(),
        report: FlattenReport {
            facets: l.tris.len(),
            vertices: nv,
            loops: loops
                .as_ref()
                .map_or_else(|| count_loops(nv, &l.boundary), |ls| ls.len()),
            components: l.ncomp,
            iterations,
            ..Default::default()
        },
    };
    match best {
        Some(c) => {
            let (conf, area, worse) = distortion(l, &c.uv);
            let r = &mut out.report;
            r.injective = c.check.is_injective();
            r.method = c.method;
            r.conformal = conf;
            r.area = area;
            r.worse_than_1_1 = worse;
            r.inverted = c.check.inverted;
            r.degenerate = c.check.degenerate;
            r.boundary_overlaps = c.check.boundary_overlaps;
            r.zero_area = c.check.excused;
            if !r.injective {
                notes.push("not injective: cut the face".to_string());
            }
            out.uv = c.uv;
        }
        None => {
            notes.push("no map: not injective".to_string());
            out.report.degenerate = l.tris.len();
        }
    }
    if l.ncomp > 1 {
        notes.insert(
            0,
            format!(
                "{} components (orientation seams opened): laid out apart",
                l.ncomp
            ),
        );
    }
    out.report.fallback = (!notes.is_empty()).then(|| notes.join("; "));
    out
}

/// Flip-guarded ARAP steps from an injective `uv`; returns (steps tried, steps kept).
fn guarded(l: &Local, a: &mut Arap, uv: &mut [DVec2], steps: usize, tol: f64) -> (usize, usize) {
    let mut kept = 0;
    let mut prev = f64::INFINITY;
    let mut next = uv.to_vec();
    let mut trial = uv.to_vec();
    for it in 0..steps {
        let e = a.local(l, uv);
        if !e.is_finite() || e <= a.settled || converged(prev, e, tol) {
            return (it, kept);
        }
        prev = e;
        next.copy_from_slice(uv);
        if !a.global(l, &mut next) {
            return (it, kept);
        }
        let mut t = 1.0;
        let mut ok = false;
        for _ in 0..=MAX_LINE_SEARCH {
            for v in 0..uv.len() {
                trial[v] = uv[v] + t * (next[v] - uv[v]);
            }
            if check(&trial, &l.tris, &l.boundary, &l.zero).is_injective() {
                ok = true;
                break;
            }
            t *= 0.5;
        }
        if !ok {
            return (it + 1, kept);
        }
        uv.copy_from_slice(&trial);
        kept += 1;
    }
    (steps, kept)
}

fn describe(c: &Injectivity) -> String {
    format!(
        "{} inverted, {} degenerate, {} boundary overlaps",
        c.inverted, c.degenerate, c.boundary_overlaps
    )
}

/// Number of boundary cycles of a directed edge set (connected components of the boundary graph).
fn count_loops(nv: usize, boundary: &[[u32; 2]]) -> usize {
    let mut uf = UnionFind::new(nv);
    let mut on = vec![false; nv];
    for &[a, b] in boundary {
        uf.union(a, b);
        on[a as usize] = true;
        on[b as usize] = true;
    }
    (0..nv)
        .filter(|&v| on[v] && uf.find(v as u32) == v as u32)
        .count()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn singular_values_of_a_known_linear_map() {
        // diag(3, 2) rotated by 30° on both sides keeps its singular values
        let (s1, s2) = singular_values([[3.0, 0.0], [0.0, 2.0]]);
        assert!((s1 - 3.0).abs() < 1e-12 && (s2 - 2.0).abs() < 1e-12);
        let r = |a: f64| [[a.cos(), -a.sin()], [a.sin(), a.cos()]];
        let mul = |a: [[f64; 2]; 2], b: [[f64; 2]; 2]| {
            let mut c = [[0.0; 2]; 2];
            for i in 0..2 {
                for j in 0..2 {
                    c[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j];
                }
            }
            c
        };
        let m = mul(mul(r(0.5), [[3.0, 0.0], [0.0, 2.0]]), r(-1.1));
        let (s1, s2) = singular_values(m);
        assert!((s1 - 3.0).abs() < 1e-12, "{s1}");
        assert!((s2 - 2.0).abs() < 1e-12, "{s2}");
        // a reflection gives a negative second value
        let (s1, s2) = singular_values([[0.0, 1.0], [1.0, 0.0]]);
        assert!((s1 - 1.0).abs() < 1e-12 && (s2 + 1.0).abs() < 1e-12);
        // a shear [[1, 1], [0, 1]]: σ = (√5 ± 1) / 2
        let (s1, s2) = singular_values([[1.0, 1.0], [0.0, 1.0]]);
        assert!((s1 - (5f64.sqrt() + 1.0) / 2.0).abs() < 1e-12);
        assert!((s2 - (5f64.sqrt() - 1.0) / 2.0).abs() < 1e-12);
    }

    #[test]
    fn facet_distortion_measures_the_map_in_the_facets_own_frame() {
        // a triangle in a tilted plane, mapped to UV stretched 2× along its first edge
        let x = [
            DVec3::new(1.0, 1.0, 1.0),
            DVec3::new(1.0, 1.0, 1.0) + DVec3::new(1.0, 1.0, 0.0).normalize() * 2.0,
            DVec3::new(1.0, 1.0, 1.0) + DVec3::Z * 3.0,
        ];
        let u = [DVec2::ZERO, DVec2::new(4.0, 0.0), DVec2::new(0.0, 3.0)];
        let (s1, s2) = facet_distortion(x, u).unwrap();
        assert!(
            (s1 - 2.0).abs() < 1e-12 && (s2 - 1.0).abs() < 1e-12,
            "{s1} {s2}"
        );
        // isometric image: both 1
        let u = [DVec2::ZERO, DVec2::new(0.0, 2.0), DVec2::new(-3.0, 0.0)];
        let (s1, s2) = facet_distortion(x, u).unwrap();
        assert!(
            (s1 - 1.0).abs() < 1e-12 && (s2 - 1.0).abs() < 1e-12,
            "{s1} {s2}"
        );
        // zero-area 3D triangle: no value
        assert!(facet_distortion([DVec3::ZERO, DVec3::X, DVec3::X * 2.0], u).is_none());
    }

    fn square() -> FaceUv {
        // 0 1 2 / 3 4 5 / 6 7 8 grid, 8 triangles, CCW
        let mut uv = Vec::new();
        for j in 0..3 {
            for i in 0..3 {
                uv.push(DVec2::new(i as f64, j as f64));
            }
        }
        let mut tris = Vec::new();
        for j in 0..2u32 {
            for i in 0..2u32 {
                let a = j * 3 + i;
                tris.push([a, a + 1, a + 4]);
                tris.push([a, a + 4, a + 3]);
            }
        }
        FaceUv {
            nodes: (0..9).map(NodeIdx).collect(),
            tris,
            uv,
            ..Default::default()
        }
    }

    #[test]
    fn check_injective_accepts_a_valid_grid() {
        let f = square();
        let c = check_injective(&f);
        assert_eq!(c, Injectivity::default());
        assert!(c.is_injective());
        assert_eq!(boundary_edges(&f.tris).len(), 8);
    }

    #[test]
    fn boundary_edges_are_the_sides_without_a_reverse_in_order() {
        // a soup with a repeated facet, a reversed one, a degenerate side and unused labels
        let mut tris: Vec<[u32; 3]> = vec![[0, 1, 2], [2, 1, 3], [0, 1, 2], [5, 5, 6], [3, 1, 2]];
        let mut x = 7u32;
        for _ in 0..200 {
            x = x.wrapping_mul(1_103_515_245).wrapping_add(12_345);
            let a = (x >> 8) % 40;
            x = x.wrapping_mul(1_103_515_245).wrapping_add(12_345);
            let b = (x >> 8) % 40;
            tris.push([a, b, (a + b + 1) % 41]);
        }
        let sides: Vec<[u32; 2]> = tris
            .iter()
            .flat_map(|t| (0..3).map(move |i| [t[i], t[(i + 1) % 3]]))
            .collect();
        let mut want: Vec<[u32; 2]> = sides
            .iter()
            .copied()
            .filter(|&[a, b]| !sides.contains(&[b, a]))
            .collect();
        want.sort_unstable();
        assert!(!want.is_empty());
        assert_eq!(boundary_edges(&tris), want);
        assert!(boundary_edges(&[]).is_empty());
    }

    #[test]
    fn check_injective_catches_a_flipped_triangle() {
        let mut f = square();
        // centre vertex pushed past the corner: folds triangles around it
        f.uv[4] = DVec2::new(2.5, 2.5);
        let c = check_injective(&f);
        assert!(c.inverted > 0, "{c:?}");
        assert!(!c.is_injective());
        // a degenerate (collinear) triangle
        let mut f = square();
        f.uv[3] = f.uv[0];
        let c = check_injective(&f);
        assert!(c.degenerate + c.inverted > 0, "{c:?}");
    }

    #[test]
    fn check_injective_catches_overlapping_boundaries() {
        // a strip of triangles bent round so its far end lies over its start: every triangle is
        // CCW, but the boundary crosses itself
        let n = 12;
        let mut uv = Vec::new();
        for i in 0..=n {
            let th = 1.9 * std::f64::consts::PI * i as f64 / n as f64 * 1.3;
            let d = DVec2::new(th.cos(), th.sin());
            uv.push(d * 2.0);
            uv.push(d * 3.0);
        }
        let mut tris = Vec::new();
        for i in 0..n as u32 {
            let (a, b, c, d) = (2 * i, 2 * i + 2, 2 * i + 3, 2 * i + 1);
            tris.push([a, d, c]);
            tris.push([a, c, b]);
        }
        let f = FaceUv {
            nodes: (0..uv.len() as u32).map(NodeIdx).collect(),
            tris,
            uv,
            ..Default::default()
        };
        let c = check_injective(&f);
        assert_eq!(c.inverted, 0, "{c:?}");
        assert!(c.boundary_overlaps > 0, "{c:?}");
        assert!(!c.is_injective());
        // the same strip turned less than a full turn is fine
        let mut g = f.clone();
        for (k, p) in g.uv.iter_mut().enumerate() {
            let i = k / 2;
            let th = 1.5 * std::f64::consts::PI * i as f64 / n as f64;
            *p = DVec2::new(th.cos(), th.sin()) * if k % 2 == 0 { 2.0 } else { 3.0 };
        }
        assert!(check_injective(&g).is_injective());
    }

    #[test]
    fn segments_meet_is_exact_on_touching_and_collinear_cases() {
        let p = |x: f64, y: f64| DVec2::new(x, y);
        assert!(segments_meet(p(0., 0.), p(2., 0.), p(1., -1.), p(1., 1.)));
        assert!(segments_meet(p(0., 0.), p(2., 0.), p(1., 0.), p(1., 1.)));
        assert!(segments_meet(p(0., 0.), p(2., 0.), p(1., 0.), p(3., 0.)));
        assert!(!segments_meet(p(0., 0.), p(2., 0.), p(2.5, 0.), p(3., 0.)));
        assert!(!segments_meet(
            p(0., 0.),
            p(2., 0.),
            p(1., 1e-300),
            p(1., 1.)
        ));
    }

    /// A one-face partition of a polar cap of a sphere of radius 100 and half-angle `deg`:
    /// `n` rings of 6k vertices (a flat disk for `deg = 0`).
    fn cap(deg: f64, n: usize) -> (SurfaceView, Partitioned) {
        use crate::model::ShellKind;
        use crate::systems::partition::{partition, PartitionInput, PartitionOptions};
        use crate::view::Face;
        let alpha = deg.to_radians();
        let at = |rho: f64, phi: f64| {
            if alpha == 0.0 {
                DVec3::new(100.0 * rho * phi.cos(), 100.0 * rho * phi.sin(), 0.0)
            } else {
                let a = alpha * rho;
                100.0 * DVec3::new(a.sin() * phi.cos(), a.sin() * phi.sin(), a.cos())
            }
        };
        let mut v = SurfaceView::default();
        v.positions.push(at(0.0, 0.0));
        let mut start = vec![0u32];
        for k in 1..=n {
            start.push(v.positions.len() as u32);
            for i in 0..6 * k {
                let phi = std::f64::consts::TAU * i as f64 / (6 * k) as f64;
                v.positions.push(at(k as f64 / n as f64, phi));
            }
        }
        v.node_labels = (1..=v.positions.len() as u64).collect();
        let mut tris = Vec::new();
        for k in 0..n {
            let (m, mm) = (if k == 0 { 1 } else { 6 * k }, 6 * (k + 1));
            let a = |i: usize| start[k] + (i % m) as u32;
            let b = |j: usize| start[k + 1] + (j % mm) as u32;
            let (mut i, mut j) = (0, 0);
            while i < m || j < mm {
                let na = (i + 1) as f64 / m as f64;
                let nb = (j + 1) as f64 / mm as f64;
                if j < mm && (i == m || nb <= na) {
                    tris.push([a(i), b(j), b(j + 1)]);
                    j += 1;
                } else {
                    if m > 1 {
                        tris.push([a(i), b(j), a(i + 1)]);
                    }
                    i += 1;
                }
            }
        }
        for (e, t) in tris.iter().enumerate() {
            v.elems.push(Face {
                n: [
                    NodeIdx(t[0]),
                    NodeIdx(t[1]),
                    NodeIdx(t[2]),
                    NodeIdx::INVALID,
                ],
            });
            v.elem_labels.push(e as u64 + 1);
            v.parts.push(1);
            v.kinds.push(ShellKind::Tria3);
        }
        let p = partition(&PartitionInput::whole(&v), &PartitionOptions::default());
        (v, p)
    }

    #[test]
    fn tutte_embeds_a_strongly_curved_disk_without_flips_and_guarded_arap_keeps_it_valid() {
        let (v, p) = cap(85.0, 12);
        assert_eq!(p.partition.faces.len(), 1);
        let l = Local::build(&v.positions, &p, 0).unwrap();
        let loops = boundary_loops(l.nv(), &l.boundary).unwrap();
        assert_eq!(loops.len(), 1);
        let mut uv = vec![DVec2::ZERO; l.nv()];
        tutte(&l, &loops[0], &mut uv).unwrap();
        let start = check(&uv, &l.tris, &l.boundary, &l.zero);
        assert!(start.is_injective(), "{start:?}");
        // boundary on the circle
        let r = uv[loops[0][0] as usize].length();
        assert!(loops[0]
            .iter()
            .all(|&b| (uv[b as usize].length() - r).abs() < 1e-9 * r));
        let before = {
            let mut s = uv.clone();
            scale_to_area(&l, &mut s);
            distortion(&l, &s).0.max
        };
        let mut a = Arap::new(&l, 1e-24, 0);
        let (steps, kept) = guarded(&l, &mut a, &mut uv, 20, 0.0);
        assert!(steps > 0 && kept > 0, "{steps} {kept}");
        assert!(check(&uv, &l.tris, &l.boundary, &l.zero).is_injective());
        scale_to_area(&l, &mut uv);
        let after = distortion(&l, &uv).0.max;
        assert!(
            after < before,
            "guarded ARAP lowered the conformal distortion: {before} → {after}"
        );
    }

    #[test]
    fn the_shared_vertex_order_gives_the_same_lscm_map_as_ordering_the_system_itself() {
        let (v, p) = cap(60.0, 10);
        let mut l = Local::build(&v.positions, &p, 0).unwrap();
        assert_eq!(l.order.len(), l.nv());
        let mut seen = vec![false; l.nv()];
        for &o in &l.order {
            assert!(
                !std::mem::replace(&mut seen[o as usize], true),
                "a permutation"
            );
        }
        // the LSCM system's order: both unknowns of a vertex together, pins left out
        let pins = lscm_pins(&l);
        let mut free = vec![0u32; l.nv()];
        let mut m = 0;
        for v in 0..l.nv() {
            if pins.iter().any(|p| p.0 as usize == v) {
                free[v] = u32::MAX;
            } else {
                free[v] = m;
                m += 1;
            }
        }
        let (fwd, inv) = system_order(&l.order, &free, 2, 2 * m as usize).unwrap();
        for i in (0..fwd.len()).step_by(2) {
            assert_eq!(fwd[i + 1], fwd[i] + 1);
            assert_eq!(fwd[i] % 2, 0);
        }
        for (i, &o) in fwd.iter().enumerate() {
            assert_eq!(inv[o], i);
        }
        assert!(system_order(&l.order, &free, 2, 2 * m as usize + 1).is_none());
        let mut shared = vec![DVec2::ZERO; l.nv()];
        lscm(&l, &pins, &mut shared).unwrap();
        l.order.clear();
        let mut own = vec![DVec2::ZERO; l.nv()];
        lscm(&l, &pins, &mut own).unwrap();
        let size = shared.iter().map(|q| q.length()).fold(0.0, f64::max);
        for (a, b) in shared.iter().zip(&own) {
            assert!((*a - *b).length() < 1e-9 * size, "{a} {b}");
        }
    }

    #[test]
    fn lscm_maps_a_flat_disk_exactly_and_keeps_the_pins() {
        let (v, p) = cap(0.0, 6);
        let l = Local::build(&v.positions, &p, 0).unwrap();
        let pins = lscm_pins(&l);
        assert_eq!(pins.len(), 2);
        // the farthest boundary pair of a hexagon-ish disk of radius 100 is a diameter
        let d = (l.p3[pins[0].0 as usize] - l.p3[pins[1].0 as usize]).length();
        assert!((d - 200.0).abs() < 1e-9, "{d}");
        let mut uv = vec![DVec2::ZERO; l.nv()];
        lscm(&l, &pins, &mut uv).unwrap();
        assert_eq!(uv[pins[0].0 as usize], pins[0].1);
        assert_eq!(uv[pins[1].0 as usize], pins[1].1);
        let (conf, area, worse) = distortion(&l, &uv);
        assert!(
            conf.max < 1.0 + 1e-9 && (area.max - 1.0).abs() < 1e-9,
            "{conf:?} {area:?}"
        );
        assert_eq!(worse, 0.0);
    }

    #[test]
    fn arap_converges_on_a_flat_disk_in_few_iterations() {
        let (v, p) = cap(0.0, 6);
        let l = Local::build(&v.positions, &p, 0).unwrap();
        // a start squashed to half height and twisted (turned by up to 30° with the radius):
        // ARAP restores the shape, plain and accelerated
        let start: Vec<DVec2> =
            l.p3.iter()
                .map(|q| {
                    let t = DVec2::from_angle(0.5 * q.length() / 100.0);
                    t.rotate(DVec2::new(q.x, 0.5 * q.y))
                })
                .collect();
        let (c0, _, _) = distortion(&l, &start);
        assert!(c0.max > 1.5, "{c0:?}");
        let mut its = Vec::new();
        for depth in [0, ANDERSON_DEPTH] {
            let mut a = Arap::new(&l, 1e-24, depth);
            let mut uv = start.clone();
            let it = a.run(&l, &mut uv, 200, 1e-12);
            assert!(it > 1 && it < 200, "depth {depth}: {it}");
            let (conf, area, _) = distortion(&l, &uv);
            assert!(
                conf.max < 1.0 + 1e-6 && (area.max - 1.0).abs() < 1e-6,
                "depth {depth}: {conf:?} {area:?}"
            );
            its.push(it);
        }
        assert!(its[1] < its[0], "iterations plain, accelerated: {its:?}");
    }

    #[test]
    fn anderson_lowers_the_energy_faster_on_a_curved_cap() {
        // a 60° spherical cap (not developable: the ARAP optimum keeps some energy) from its
        // LSCM map: after the same number of steps the accelerated energy is lower, and every
        // accelerated step lowers it
        let (v, p) = cap(60.0, 8);
        let l = Local::build(&v.positions, &p, 0).unwrap();
        let mut uv0 = vec![DVec2::ZERO; l.nv()];
        lscm(&l, &lscm_pins(&l), &mut uv0).unwrap();
        let energy_after = |depth: usize, steps: usize| {
            let mut a = Arap::new(&l, 0.0, depth);
            let mut uv = uv0.clone();
            let it = a.run(&l, &mut uv, steps, 0.0);
            assert_eq!(it, steps);
            a.local(&l, &uv)
        };
        let (plain, fast) = (energy_after(0, 8), energy_after(ANDERSON_DEPTH, 8));
        assert!(
            fast < plain,
            "energy after 8 steps: plain {plain}, accelerated {fast}"
        );
        let mut last = f64::INFINITY;
        for k in 1..8 {
            let e = energy_after(ANDERSON_DEPTH, k);
            assert!(e <= last, "step {k}: {last} -> {e}");
            last = e;
        }
    }

    #[test]
    fn the_grid_counts_the_same_boundary_crossings_as_all_pairs() {
        // random segments (short and long) in the unit square; compare with the O(n²) count
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        let mut rnd = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        for (n, long) in [(50, 0.5), (400, 0.05), (3000, 1.0)] {
            let mut uv = Vec::new();
            let mut seg = Vec::new();
            for k in 0..n {
                let p = DVec2::new(rnd(), rnd());
                let q = p + long * DVec2::new(rnd() - 0.5, rnd() - 0.5);
                uv.push(p);
                uv.push(q);
                seg.push([2 * k as u32, 2 * k as u32 + 1]);
            }
            // a few segments sharing a vertex (skipped as adjacent)
            seg.push([0, 3]);
            let mut brute = 0;
            for i in 0..seg.len() {
                for j in i + 1..seg.len() {
                    let ([a, b], [p, q]) = (seg[i], seg[j]);
                    if a == p || a == q || b == p || b == q {
                        continue;
                    }
                    let g = |v: u32| uv[v as usize];
                    brute += segments_meet(g(a), g(b), g(p), g(q)) as usize;
                }
            }
            assert!(brute > 0);
            assert_eq!(boundary_overlaps(&uv, &seg), brute, "n = {n}");
        }
    }

    #[test]
    fn zero_area_facets_with_a_degenerate_uv_are_excused() {
        let mut f = square();
        // a sliver (0, 1, 2) on the bottom edge: zero area in UV
        f.tris.push([0, 2, 1]);
        // no longer a valid boundary either way, but the orientation test is what we look at
        let c = check_injective(&f);
        assert_eq!(c.degenerate, 1, "{c:?}");
        f.zero_area = vec![8];
        let c = check_injective(&f);
        assert_eq!(c.degenerate, 0, "{c:?}");
        assert_eq!(c.excused, 1);
    }
}
