//! **Boundary sliding**: the new points of free and feature edges slide along their virtual
//! edge's polyline, across every face that holds them, to raise the worst 3D quality of their
//! elements (scaled Jacobian; for a quad the quad smoothers' measure,
//! [`crate::systems::quad`]).
//!
//! Each face is meshed with its boundary points fixed, so two sides of a narrow face (a stringer
//! flange one or two elements wide at twice the input's size) are sampled independently: where
//! their points fall opposite each other, the triangles across are fans of right-angled and
//! obtuse slivers (wingbox at H = 6: scaled Jacobian mean 0.67 on its flanges), and no face's
//! own smoothing can mend that, since it never moves a boundary point. A point on an edge is
//! shared by the faces on both sides (two, or more at a non-manifold edge), so it moves once
//! for all of them, here, after every face is meshed.
//!
//! A point moves only along its virtual edge, between its two neighbours on it, so it stays on the
//! input's feature polyline (a mesh edge at a parameter, as the discretizer placed it,
//! [`EdgePoint::OnEdge`]) and on the input surface; kept nodes (corners, frozen, hard) never move.
//! The positions tried are [`SLIDE_SAMPLES`] evenly spaced ones between the neighbours, then the
//! same number around the best of them at a quarter of the spacing; a move is taken when the worst
//! quality over the point's elements in every face rises (and neither that of its quads nor that of
//! its triangles drops, nor the worst plain scaled Jacobian of all), every element stays
//! counter-clockwise (a triangle) or strictly convex (a quad) in its face's UV (exact `orient2d`)
//! and none turns against its template facet. Points of cut edges (their own smoothing, off the
//! polyline) and of doubled faces (whose copies must stay coincident) stay. Points in (virtual
//! edge, index) order, Gauss–Seidel, so the result does not depend on threads.
//!
//! **Mean-raising passes** ([`SLIDE_MEAN_PASSES`]) follow: the same positions are tried for every
//! point with an element below [`MEAN_ABOVE`] (not only those below
//! [`crate::systems::remesh::IMPROVE_ABOVE`]), and a move is taken when the sum of the plain
//! scaled Jacobians of the point's elements rises and none of the four worst values drops. The
//! worst-first passes leave a narrow face's two independently sampled sides at whatever spacing
//! makes its worst element acceptable; its other elements stay at 0.7–0.85 (W1000 at twice the
//! input's size: strips 17 wide between feature chains sampled 10–20 apart). Measured on the
//! shared decks (triangles at 2×): W1000 mean 0.883 → 0.890, by part 0.874 → 0.879, lever
//! 0.872 → 0.875, wheel 0.909 → 0.911, wingbox by part at 0.5× min 0.524 → 0.551; quad-dominant
//! W1000 at 1× 0.924 → 0.932, wingbox at 0.5× 0.947 → 0.965; minima held except hinge all-quad
//! at 1× 0.543 → 0.520 and wingbox quad-dominant at 1× 0.573 → 0.568 (the faces' smoothing after
//! the slide moves other points). Cost on the 1M-element generated deck: 1.7 → 2.5 s.

use std::collections::BTreeMap;

use glam::{DVec2, DVec3};
use smallvec::SmallVec;

use crate::quality::tri_scaled_jacobian;
use crate::systems::discretize::{EdgeDiscretization, EdgePoint, PointRef};
use crate::systems::faces::VEdge;
use crate::systems::features::EdgeClass;
use crate::systems::flatten::FaceUv;
use crate::systems::partition::{PartitionInput, Partitioned};
use crate::systems::remesh::{FaceOutcome, FacePoint, IMPROVE_ABOVE};

/// Positions tried per point and level (evenly spaced between its neighbours on the edge, then
/// around the best at a quarter of that spacing).
pub const SLIDE_SAMPLES: usize = 8;
/// Default Gauss–Seidel passes of [`slide_edge_points`] that raise the worst quality.
pub const SLIDE_PASSES: usize = 4;
/// Default Gauss–Seidel passes of [`slide_edge_points`] that raise the mean, after those.
pub const SLIDE_MEAN_PASSES: usize = 2;
/// A point keeps at least this fraction of the distance to each neighbour on its edge.
const SLIDE_MARGIN: f64 = 0.1;
/// The mean-raising passes skip a point whose elements all have at least this scaled Jacobian.
pub const MEAN_ABOVE: f64 = 0.98;

/// One copy of a slid point: the face that holds it and its index in that face's mesh.
struct Holder {
    face: u32,
    point: u32,
}

/// A position tried: worst quality, mesh edge, parameter, 3D position, UV per copy.
type Trial = (Worst, u32, f64, DVec3, SmallVec<[DVec2; 2]>);

/// The worst quality of a point's elements: of all, of its quads, of its triangles, and the
/// worst plain scaled Jacobian of all (a quad's quality is capped at its side ratio).
#[derive(Clone, Copy, Debug)]
struct Worst {
    all: f64,
    quads: f64,
    tris: f64,
    plain: f64,
    /// The sum of the plain scaled Jacobians.
    sum: f64,
}

impl Default for Worst {
    fn default() -> Self {
        Worst {
            all: f64::INFINITY,
            quads: f64::INFINITY,
            tris: f64::INFINITY,
            plain: f64::INFINITY,
            sum: 0.0,
        }
    }
}

impl Worst {
    /// An element of quality `q` and plain scaled Jacobian `sj`.
    fn add(&mut self, quad: bool, q: f64, sj: f64) {
        self.all = self.all.min(q);
        self.plain = self.plain.min(sj);
        self.sum += sj;
        if quad {
            self.quads = self.quads.min(q);
        } else {
            self.tris = self.tris.min(q);
        }
    }
    /// The worst of all rises, and neither the worst quad nor the worst triangle drops (a
    /// quad is not traded for a triangle, nor a triangle for a quad), nor the worst plain
    /// scaled Jacobian: the quad measure caps a long thin quad at its side ratio, and without
    /// this a row of rectangles a frozen side spaced them into (car6 by part at 1×: 430 × 42,
    /// scaled Jacobian 1) was skewed to 0.33 to shorten its longest quad. (Holding each quad's
    /// own scaled Jacobian instead blocked moves that raised a poor triangle beside good
    /// quads: W1000 quad-dominant by part at 2× min 0.260 → 0.129, where this gives 0.316;
    /// but it met car6 by part at 0.5×, quad min 0.400, where this gives 0.367.)
    fn better_than(&self, o: &Worst) -> bool {
        self.all > o.all + 1e-9 && self.holds(o)
    }
    /// No worst value below `o`'s (of all, quads, triangles, plain).
    fn holds(&self, o: &Worst) -> bool {
        self.all >= o.all && self.quads >= o.quads && self.tris >= o.tris && self.plain >= o.plain
    }
}

/// How many Gauss–Seidel passes [`slide_edge_points`] runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SlidePasses {
    /// Passes that raise the worst quality (stop early when nothing moves).
    pub worst: usize,
    /// Mean-raising passes after those (module docs).
    pub mean: usize,
}

/// What [`slide_edge_points`] did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SlideReport {
    /// Points that could slide (new points of free and feature edges outside doubled faces).
    pub points: usize,
    /// Moves made over all passes.
    pub moves: usize,
    /// Per face: the points that moved (its mesh around them wants smoothing again), ascending.
    pub moved: Vec<Vec<u32>>,
}

/// The UV in face `f` of the point at parameter `t` on mesh edge `e` (from its first node), or
/// `None` where the face does not hold the edge or holds it twice at different UVs (a cut).
fn uv_on_edge(p: &Partitioned, uv: &FaceUv, f: u32, e: u32, t: f64) -> Option<DVec2> {
    let mesh = &p.mesh;
    let lo = *mesh.offsets.get(e as usize)? as usize;
    let hi = *mesh.offsets.get(e as usize + 1)? as usize;
    let [n0, n1] = *mesh.edges.get(e as usize)?;
    let vf = p.partition.faces.get(f as usize)?;
    let mut found: Option<DVec2> = None;
    for &h in mesh.half.get(lo..hi)? {
        let facet = h / 3;
        if p.partition.facet_face.get(facet as usize) != Some(&f) {
            continue;
        }
        let li = vf.facets.binary_search(&facet).ok()?;
        let tri = uv.tris.get(li)?;
        let local = |n| {
            tri.iter()
                .copied()
                .find(|&c| uv.nodes.get(c as usize) == Some(&n))
        };
        let (c0, c1) = (local(n0)?, local(n1)?);
        let q = uv.uv.get(c0 as usize)?.lerp(*uv.uv.get(c1 as usize)?, t);
        match found {
            None => found = Some(q),
            Some(r) if r == q => {}
            Some(_) => return None,
        }
    }
    found.filter(|q| q.is_finite())
}

/// The arc-length parameter along virtual edge `v` (cumulative lengths `c` at its nodes) of
/// the point at parameter `t` (from the mesh edge's first node) on its `j`-th mesh edge.
fn param_on(p: &Partitioned, v: &VEdge, c: &[f64], j: usize, t: f64) -> f64 {
    let [e0, _] = p.mesh.edges[v.edges[j] as usize];
    let f = if e0 == v.nodes[j] { t } else { 1.0 - t };
    c[j] + f * (c[j + 1] - c[j])
}

/// Slide the new points of free and feature edges along their polylines (see the module docs):
/// `edges` are updated with the points' new mesh edge, parameter and position, and so are the
/// points' UV and 3D positions in every face mesh of `faces` that holds them. `uvs` are the
/// faces' flattenings, `doubled` the faces whose points must stay; `passes` says how many
/// worst-raising and mean-raising passes run. Returns what moved.
pub fn slide_edge_points(
    input: &PartitionInput,
    p: &Partitioned,
    uvs: &[FaceUv],
    edges: &mut [EdgeDiscretization],
    doubled: &[bool],
    faces: &mut [FaceOutcome],
    passes: SlidePasses,
) -> SlideReport {
    let SlidePasses {
        worst: passes,
        mean: mean_passes,
    } = passes;
    let pos = &input.view.positions;
    let mut report = SlideReport {
        moved: vec![Vec::new(); faces.len()],
        ..Default::default()
    };
    let slidable = |ve: u32| {
        p.partition
            .vedges
            .get(ve as usize)
            .is_some_and(|v| v.class != EdgeClass::Cut && v.nodes.len() == v.edges.len() + 1)
    };
    // (vedge, index) -> copies
    let mut at: BTreeMap<(u32, u32), SmallVec<[Holder; 2]>> = BTreeMap::new();
    for (f, fo) in faces.iter().enumerate() {
        let FaceOutcome::Meshed(m) = fo else { continue };
        for (i, q) in m.points.iter().enumerate() {
            if let FacePoint::Boundary(PointRef::EdgePoint { vedge, index }) = *q {
                let new_point = matches!(
                    edges
                        .get(vedge as usize)
                        .and_then(|e| e.points.get(index as usize)),
                    Some(EdgePoint::OnEdge { .. })
                );
                if new_point && slidable(vedge) {
                    at.entry((vedge, index)).or_default().push(Holder {
                        face: f as u32,
                        point: i as u32,
                    });
                }
            }
        }
    }
    at.retain(|_, copies| {
        copies
            .iter()
            .all(|c| !doubled.get(c.face as usize).copied().unwrap_or(false))
    });
    report.points = at.len();
    if at.is_empty() || passes + mean_passes == 0 {
        return report;
    }
    // per face: point -> its elements (triangles, then quads, numbered on)
    let mut stars: Vec<rustc_hash::FxHashMap<u32, SmallVec<[u32; 8]>>> =
        (0..faces.len()).map(|_| Default::default()).collect();
    for copies in at.values() {
        for c in copies {
            stars[c.face as usize].insert(c.point, SmallVec::new());
        }
    }
    for (f, st) in stars.iter_mut().enumerate() {
        if st.is_empty() {
            continue;
        }
        let Some(m) = faces[f].mesh() else { continue };
        // elements: the triangles, then the quads
        let els = m
            .tris
            .iter()
            .map(|t| &t[..])
            .chain(m.quads.iter().map(|q| &q[..]));
        for (e, nodes) in els.enumerate() {
            for &k in nodes {
                if let Some(list) = st.get_mut(&k) {
                    list.push(e as u32);
                }
            }
        }
    }
    // per vedge: cumulative arc length along its nodes
    let mut cum: rustc_hash::FxHashMap<u32, Vec<f64>> = Default::default();
    for &(ve, _) in at.keys() {
        cum.entry(ve).or_insert_with(|| {
            let v = &p.partition.vedges[ve as usize];
            let mut c = Vec::with_capacity(v.nodes.len());
            let mut s = 0.0;
            c.push(0.0);
            for w in v.nodes.windows(2) {
                s += pos[w[0].idx()].distance(pos[w[1].idx()]);
                c.push(s);
            }
            c
        });
    }
    // per vedge: the arc-length parameter of each of its points (NaN where a point is not on
    // the edge), computed once and kept up to date as points move; a node or mesh edge the
    // edge passes twice counts at its first pass (a closed edge's start node is 0, its end is
    // the edge's length, taken by the loop below)
    let mut along: rustc_hash::FxHashMap<u32, Vec<f64>> = Default::default();
    for &(ve, _) in at.keys() {
        along.entry(ve).or_insert_with(|| {
            let v = &p.partition.vedges[ve as usize];
            let c = &cum[&ve];
            let mut out = Vec::with_capacity(edges[ve as usize].points.len());
            for pt in &edges[ve as usize].points {
                let s = match *pt {
                    EdgePoint::Node(n) => v.nodes.iter().position(|&x| x == n).map(|i| c[i]),
                    EdgePoint::OnEdge { edge, t } => v
                        .edges
                        .iter()
                        .position(|&x| x == edge)
                        .map(|j| param_on(p, v, c, j, t)),
                };
                out.push(s.unwrap_or(f64::NAN));
            }
            out
        });
    }
    let normal_of = |t: u32| crate::systems::remesh::oriented_normal(p, t);
    // the worst-raising passes, then the mean-raising ones; each phase ends early when a pass
    // moves nothing
    for (mean, n) in [(false, passes), (true, mean_passes)] {
        for _ in 0..n {
            let mut moved = 0;
            for (&(ve, idx), copies) in &at {
                let v = &p.partition.vedges[ve as usize];
                let c = &cum[&ve];
                let total = *c.last().unwrap_or(&0.0);
                let npts = edges[ve as usize].points.len();
                let closes = v.nodes.first() == v.nodes.last() && v.nodes.len() > 1;
                let idx = idx as usize;
                if idx == 0 {
                    continue;
                }
                let sv = &along[&ve];
                let (s_prev, s0) = (sv[idx - 1], sv[idx]);
                let s_next = if idx + 1 < npts {
                    sv[idx + 1]
                } else if closes {
                    total
                } else {
                    continue;
                };
                // (false for a NaN)
                if !(s_prev < s0 && s0 < s_next) {
                    continue;
                }
                // the point at parameter s: (mesh edge, t, 3D position)
                let at_param = |s: f64| -> Option<(u32, f64, DVec3)> {
                    let j = c.partition_point(|&x| x <= s).saturating_sub(1);
                    let j = j.min(v.edges.len().checked_sub(1)?);
                    let len = c[j + 1] - c[j];
                    let along = if len > 0.0 {
                        ((s - c[j]) / len).clamp(0.0, 1.0)
                    } else {
                        0.5
                    };
                    let e = v.edges[j];
                    let [e0, e1] = p.mesh.edges[e as usize];
                    let t = if e0 == v.nodes[j] { along } else { 1.0 - along };
                    Some((e, t, pos[e0.idx()].lerp(pos[e1.idx()], t)))
                };
                // the worst quality of the point's elements at (x, UV per copy), or None where one
                // is invalid
                let eval = |faces: &[FaceOutcome], x: DVec3, uvq: &[DVec2]| -> Option<Worst> {
                    let mut q = Worst::default();
                    for (ci, cp) in copies.iter().enumerate() {
                        let m = faces[cp.face as usize].mesh()?;
                        let nt = m.tris.len();
                        for &e in stars[cp.face as usize].get(&cp.point)? {
                            let e = e as usize;
                            let nodes: &[u32] = if e < nt { &m.tris[e] } else { &m.quads[e - nt] };
                            let x3: SmallVec<[DVec3; 4]> = nodes
                                .iter()
                                .map(|&k| if k == cp.point { x } else { m.pos[k as usize] })
                                .collect();
                            let u2: SmallVec<[DVec2; 4]> = nodes
                                .iter()
                                .map(|&k| {
                                    if k == cp.point {
                                        uvq[ci]
                                    } else {
                                        m.uv[k as usize]
                                    }
                                })
                                .collect();
                            let n = nodes.len();
                            // counter-clockwise (a triangle) or strictly convex (a quad) in UV
                            let convex = (0..n).all(|k| {
                                crate::systems::remesh::orient(
                                    u2[(k + n - 1) % n],
                                    u2[k],
                                    u2[(k + 1) % n],
                                ) > 0.0
                            });
                            if !convex {
                                return None;
                            }
                            let (normal, tmpl, quality, sj) = if e < nt {
                                let c = [x3[0], x3[1], x3[2]];
                                let sj = tri_scaled_jacobian(c);
                                (
                                    (c[1] - c[0]).cross(c[2] - c[0]),
                                    m.facet.get(e).copied().unwrap_or(0),
                                    sj,
                                    sj,
                                )
                            } else {
                                let c = [x3[0], x3[1], x3[2], x3[3]];
                                (
                                    (c[2] - c[0]).cross(c[3] - c[1]),
                                    m.quad_facet.get(e - nt).copied().unwrap_or(0),
                                    crate::systems::quad::quad_quality(c),
                                    crate::quality::quad_scaled_jacobian(c),
                                )
                            };
                            if normal.dot(normal_of(tmpl)) <= 0.0 {
                                return None;
                            }
                            q.add(e >= nt, quality, sj);
                        }
                    }
                    Some(q)
                };
                let Some(m0) = faces[copies[0].face as usize].mesh() else {
                    continue;
                };
                let x0 = m0.pos[copies[0].point as usize];
                let uv0: SmallVec<[DVec2; 2]> = copies
                    .iter()
                    .map(|cp| {
                        faces[cp.face as usize]
                            .mesh()
                            .map_or(DVec2::NAN, |m| m.uv[cp.point as usize])
                    })
                    .collect();
                let Some(q0) = eval(faces, x0, &uv0) else {
                    continue;
                };
                if (!mean && q0.all >= IMPROVE_ABOVE) || (mean && q0.plain >= MEAN_ABOVE) {
                    continue;
                }
                let lo = s_prev + SLIDE_MARGIN * (s_next - s_prev);
                let hi = s_next - SLIDE_MARGIN * (s_next - s_prev);
                if hi <= lo {
                    continue;
                }
                let try_at = |s: f64| -> Option<Trial> {
                    let (e, t, x) = at_param(s)?;
                    let mut uvq: SmallVec<[DVec2; 2]> = SmallVec::new();
                    for cp in copies {
                        uvq.push(uv_on_edge(p, uvs.get(cp.face as usize)?, cp.face, e, t)?);
                    }
                    let q = eval(faces, x, &uvq)?;
                    Some((q, e, t, x, uvq))
                };
                let step = (hi - lo) / (SLIDE_SAMPLES - 1) as f64;
                let mut best: Option<Trial> = None;
                let mut best_s = s0;
                let consider = |s: f64, best: &mut Option<Trial>, best_s: &mut f64| {
                    if let Some(r) = try_at(s) {
                        let better = if mean {
                            let n = copies.len() as f64;
                            let floor = match best {
                                None => q0.sum,
                                Some((bq, ..)) => bq.sum,
                            };
                            r.0.holds(&q0) && r.0.sum > floor + 1e-6 * n
                        } else {
                            match best {
                                None => r.0.better_than(&q0),
                                Some((bq, ..)) => r.0.better_than(bq),
                            }
                        };
                        if better {
                            *best = Some(r);
                            *best_s = s;
                        }
                    }
                };
                for k in 0..SLIDE_SAMPLES {
                    consider(lo + step * k as f64, &mut best, &mut best_s);
                }
                let centre = if best.is_some() { best_s } else { s0 };
                let fine = step / 4.0;
                for k in 0..SLIDE_SAMPLES {
                    let s = centre + fine * (k as f64 - (SLIDE_SAMPLES as f64 - 1.0) / 2.0);
                    if s > lo && s < hi {
                        consider(s, &mut best, &mut best_s);
                    }
                }
                let Some((_, e, t, x, uvq)) = best else {
                    continue;
                };
                // (from the edge and parameter, as the sweep above: the same value whichever way
                // the point got there)
                if let (Some(sv), Some(j)) =
                    (along.get_mut(&ve), v.edges.iter().position(|&x| x == e))
                {
                    sv[idx] = param_on(p, v, c, j, t);
                }
                for (ci, cp) in copies.iter().enumerate() {
                    if let FaceOutcome::Meshed(m) = &mut faces[cp.face as usize] {
                        m.pos[cp.point as usize] = x;
                        m.uv[cp.point as usize] = uvq[ci];
                    }
                    report.moved[cp.face as usize].push(cp.point);
                }
                let d = &mut edges[ve as usize];
                d.points[idx] = EdgePoint::OnEdge { edge: e, t };
                d.pos[idx] = x;
                moved += 1;
            }
            report.moves += moved;
            if moved == 0 {
                break;
            }
        }
    }
    for m in report.moved.iter_mut() {
        m.sort_unstable();
        m.dedup();
    }
    report
}
