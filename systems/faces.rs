//! Stage 4, **virtual faces** (Face-on-Mesh): flood fill, virtual cuts, node loops, scar pruning and
//! virtual edges (paper §4 step III, §5 steps 3–5).
//!
//! 1. **Flood fill.** Facets are joined across every non-feature edge (union-find), each facet to
//!    the facet across on its own sheet (the other side of a two-sided edge, or its mate on a
//!    layered edge of a doubled surface, [`FacetMesh::pair_layers`], the *mate* everywhere
//!    below); each connected set is a virtual face. The two layers of a doubled surface on shared
//!    nodes are two faces made of the same node triples (*layer twins*, meshed once, see
//!    [`crate::systems::remesh::layer_twins`]). Faces are numbered by their smallest facet, so
//!    the numbering does not depend on the thread count. Part-change edges are features, so a
//!    face never spans two parts.
//! 2. **Orientation.** Each face's facets are oriented consistently by a breadth-first walk; the
//!    orientation the larger area already had is kept. A face where no consistent orientation exists
//!    (a Möbius-like strip) is cut.
//! 3. **Node loops.** The boundary half-edges of a face (facet sides on a feature edge whose other
//!    side is another face, or nothing) are chained into closed loops, the face on their left. The
//!    walk from one half-edge to the next turns around the end node through the face's own facets,
//!    so faces touching themselves at a node still give simple loops. The **outer loop** is the one
//!    with the largest enclosed (vector) area; it is listed first.
//! 4. **Virtual cuts** (paper §5 step 5). A face that cannot be flattened well as it is gets a plane
//!    cut: a face with no loop (a closed surface), with handles (Euler characteristic below
//!    `2 − loops`), not orientable, wrapping more than about a half turn (some facet normal more
//!    than [`FaceOptions::wrap_deg`], default 95°, from the face's mean normal, or a mean normal that
//!    vanishes, as on a tube), or a face with holes whose normals turn more than
//!    [`FaceOptions::band_deg`] (default 60°) from the mean (a band around an axis: a drafted wall,
//!    a short tube; its conformal image would be an annulus whose scale changes across it). The plane passes through the face's area centroid, normal to the
//!    direction in which its facet normals spread most (for a tube: a plane through the axis); the
//!    face edges between facets on its two sides become `Cut` features. Faces are flooded again
//!    and re-checked, at most [`FaceOptions::max_cut_rounds`] times (default 8); a face still not a
//!    disk with holes after that is reported (`FaceStatus::Uncut`).
//! 5. **Scar pruning.** Sharp feature edges with the same face on both sides do not bound anything.
//!    A dangling chain of them (from a node where it ends, to the first node where it meets other
//!    features) is a *scar* and is pruned when it is shorter than [`FaceOptions::scar_length`] times
//!    the median facet edge length (default 3) or jagged (mean turning angle along it above
//!    [`FaceOptions::scar_jagged_deg`], default 30°). Clue edges are never pruned. Interior sharp
//!    edges that stay are *interior constraint edges* of their face (a crease that fades out inside
//!    a face must survive the remesh as an edge chain).
//! 6. **Virtual edges.** The edges that bound faces, plus the interior constraint edges, are split
//!    into chains at **corner nodes**: where the number of such edges at the node is not 2, where
//!    the two edges differ in group (frozen / free / non-manifold / part change / cut / sharp) or in
//!    the faces they bound, or where the chain turns by more than [`FaceOptions::corner_deg`]
//!    (default 50°; not on cut chains, which zigzag along facets). A closed chain without a corner
//!    is one closed virtual edge. Each loop is then a sequence of virtual edges, and each loop node
//!    where the boundary turns away from the face by more than the corner angle is a **concave
//!    corner**.
//!
//! Frozen and hard nodes not on any virtual edge are listed as interior hard points of their face.
//!
//! Reads: [`Facets`], [`FacetMesh`], positions and parts of the view, frozen/hard node flags.
//! Reads and writes: [`Features`] (adds `Cut` edges, removes pruned scars). Writes: [`Partition`].

// Graph code indexes several parallel arrays by the same edge / node / facet id.
#![allow(clippy::needless_range_loop)]

use glam::DVec3;
use serde::Serialize;
use smallvec::SmallVec;

use crate::systems::facets::Facets;
use crate::systems::features::{half_nodes, EdgeClass, FacetMesh, Features, HalfEdge};
use crate::systems::topology::UnionFind;
use crate::view::{NodeIdx, SurfaceView};

/// Default [`FaceOptions::corner_deg`].
pub const DEFAULT_CORNER_DEG: f64 = 50.0;
/// Default [`FaceOptions::wrap_deg`].
pub const DEFAULT_WRAP_DEG: f64 = 95.0;
/// Default [`FaceOptions::band_deg`].
pub const DEFAULT_BAND_DEG: f64 = 60.0;
/// Default [`FaceOptions::max_cut_rounds`].
pub const DEFAULT_MAX_CUT_ROUNDS: usize = 8;
/// Default [`FaceOptions::scar_length`].
pub const DEFAULT_SCAR_LENGTH: f64 = 3.0;
/// Default [`FaceOptions::scar_jagged_deg`].
pub const DEFAULT_SCAR_JAGGED_DEG: f64 = 30.0;

/// Options of the face stage. Angles in degrees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaceOptions {
    /// Turning angle above which a node of a chain is a corner. Default 50°.
    pub corner_deg: f64,
    /// A face with a facet normal more than this from its mean normal wraps too far and is cut.
    /// Default 95° (a bit more than a half turn).
    pub wrap_deg: f64,
    /// A face with holes and a facet normal more than this from its mean normal is a band wrapping
    /// around an axis (a drafted wall, a short tube) and is cut. Default 60°.
    pub band_deg: f64,
    /// Most rounds of cut, flood and check. Default 8.
    pub max_cut_rounds: usize,
    /// Scars shorter than this many median facet edge lengths are pruned. Default 3.
    pub scar_length: f64,
    /// Scars whose mean turning angle exceeds this are pruned as jagged. Default 30°.
    pub scar_jagged_deg: f64,
}

impl Default for FaceOptions {
    fn default() -> Self {
        FaceOptions {
            corner_deg: DEFAULT_CORNER_DEG,
            wrap_deg: DEFAULT_WRAP_DEG,
            band_deg: DEFAULT_BAND_DEG,
            max_cut_rounds: DEFAULT_MAX_CUT_ROUNDS,
            scar_length: DEFAULT_SCAR_LENGTH,
            scar_jagged_deg: DEFAULT_SCAR_JAGGED_DEG,
        }
    }
}

/// Whether a face is ready for flattening.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FaceStatus {
    /// A disk with holes, wrapping less than the wrap angle.
    Disk,
    /// Still closed, with handles, non-orientable or wrapping after the last cut round (or the cut
    /// plane did not split it). Flattening may fail on it; it is reported.
    Uncut,
}

/// A virtual face: a set of facets bounded by node loops.
#[derive(Clone, Debug)]
pub struct VFace {
    /// Part id of its facets.
    pub part: u64,
    /// Facet indices, ascending.
    pub facets: Vec<u32>,
    /// Total facet area.
    pub area: f64,
    /// Unit mean normal (area-weighted, oriented), zero when it vanishes.
    pub normal: DVec3,
    /// Its loops (indices into [`Partition::loops`]), outer first.
    pub loops: Vec<u32>,
    /// Interior constraint edges (mesh edge ids): sharp edges inside the face that were kept.
    pub interior_edges: Vec<u32>,
    /// Frozen or hard nodes of the face on no virtual edge.
    pub hard_points: Vec<NodeIdx>,
    /// Disk with holes, or not.
    pub status: FaceStatus,
}

/// A closed, oriented loop of boundary nodes of one face (the face on its left).
#[derive(Clone, Debug)]
pub struct NodeLoop {
    /// The face it bounds.
    pub face: u32,
    /// Nodes in order (not repeated at the end); starts at a corner when it has one.
    pub nodes: Vec<NodeIdx>,
    /// The facet half-edges along it, `half[i]` from `nodes[i]` to `nodes[i + 1]`.
    pub half: Vec<HalfEdge>,
    /// Virtual edges along it, with `true` when traversed from their first node to their last.
    pub vedges: Vec<(u32, bool)>,
    /// Length (sum of edge lengths).
    pub length: f64,
    /// Magnitude of the vector area it encloses.
    pub area: f64,
    /// Corner nodes on it.
    pub corners: u32,
    /// Concave corners on it (the boundary turns away from the face).
    pub concave: u32,
    /// True for the face's outer loop.
    pub outer: bool,
}

/// A virtual edge: a chain of feature edges between corner nodes (or a closed chain).
#[derive(Clone, Debug)]
pub struct VEdge {
    /// Nodes in order; for a closed edge the first node is repeated at the end.
    pub nodes: Vec<NodeIdx>,
    /// Mesh edge ids, `edges[i]` joining `nodes[i]` and `nodes[i + 1]`.
    pub edges: Vec<u32>,
    /// Class of its first edge (all its edges share the group).
    pub class: EdgeClass,
    /// Faces on its sides (ascending; one for a free or interior edge, 3+ at a non-manifold edge).
    pub faces: SmallVec<[u32; 2]>,
    /// True when it closes on itself without a corner.
    pub closed: bool,
    /// Length.
    pub length: f64,
    /// Frozen or hard nodes strictly inside it (not its end nodes).
    pub fixed: Vec<NodeIdx>,
    /// True for an interior constraint edge (the same face on both sides).
    pub interior: bool,
}

/// The faces, loops and virtual edges of a patch.
#[derive(Clone, Debug, Default)]
pub struct Partition {
    /// Face of each facet.
    pub facet_face: Vec<u32>,
    /// True where a facet is used reversed in its face's orientation.
    pub flip: Vec<bool>,
    /// The faces, numbered by their smallest facet.
    pub faces: Vec<VFace>,
    /// All loops, grouped by face.
    pub loops: Vec<NodeLoop>,
    /// All virtual edges.
    pub vedges: Vec<VEdge>,
    /// Virtual edge of each mesh edge (`u32::MAX` for none).
    pub edge_vedge: Vec<u32>,
    /// Corner nodes, ascending.
    pub corners: Vec<NodeIdx>,
    /// Sharp edges pruned as scars.
    pub scars_pruned: usize,
    /// Cut rounds that made at least one cut.
    pub cut_rounds: usize,
}

/// Frozen and hard node flags per view node (empty slices mean none).
#[derive(Clone, Copy, Debug, Default)]
pub struct NodeMarks<'a> {
    /// Frozen nodes.
    pub frozen: &'a [bool],
    /// Hard nodes.
    pub hard: &'a [bool],
}

impl NodeMarks<'_> {
    #[inline]
    fn fixed(&self, n: NodeIdx) -> bool {
        self.frozen.get(n.idx()).copied().unwrap_or(false)
            || self.hard.get(n.idx()).copied().unwrap_or(false)
    }
}

/// Working context: the inputs every step reads.
struct Ctx<'a> {
    pos: &'a [DVec3],
    parts: &'a [u64],
    facets: &'a Facets,
    mesh: &'a FacetMesh,
    opts: &'a FaceOptions,
    /// Facets left out of the wrap test ([`Features::collapsed`]; empty: none).
    collapsed: &'a [bool],
    /// Nodes that are no corner by a turn alone ([`Features::dropped_nodes`]; empty: none).
    dropped_nodes: &'a [bool],
}

impl Ctx<'_> {
    #[inline]
    fn part(&self, f: usize) -> u64 {
        self.parts
            .get(self.facets.elem[f].0 as usize)
            .copied()
            .unwrap_or(0)
    }
    /// Oriented start and end of half-edge `h` under the flips.
    #[inline]
    fn oh(&self, flip: &[bool], h: HalfEdge) -> (NodeIdx, NodeIdx) {
        let (a, b) = half_nodes(self.facets, h);
        if flip[h as usize / 3] {
            (b, a)
        } else {
            (a, b)
        }
    }
    #[inline]
    fn oriented_normal(&self, flip: &[bool], f: usize) -> DVec3 {
        let n = self.facets.normal[f];
        if flip[f] {
            -n
        } else {
            n
        }
    }
}

/// One round's faces.
struct Flood {
    facet_face: Vec<u32>,
    face_facets: Vec<Vec<u32>>,
}

fn flood(ctx: &Ctx, class: &[EdgeClass]) -> Flood {
    let nf = ctx.facets.len();
    let mut uf = UnionFind::new(nf);
    for k in 0..ctx.mesh.len() {
        if class[k] == EdgeClass::None {
            // each side with its mate (a two-sided edge, or each layer of a layered one)
            for &h in ctx.mesh.halves(k) {
                if let Some(m) = ctx.mesh.mate_of(h).filter(|&m| h < m) {
                    uf.union(h / 3, m / 3);
                }
            }
        }
    }
    let mut id = vec![u32::MAX; nf];
    let mut facet_face = vec![0u32; nf];
    let mut face_facets: Vec<Vec<u32>> = Vec::new();
    for f in 0..nf {
        let r = uf.find(f as u32) as usize;
        if id[r] == u32::MAX {
            id[r] = face_facets.len() as u32;
            face_facets.push(Vec::new());
        }
        facet_face[f] = id[r];
        face_facets[id[r] as usize].push(f as u32);
    }
    Flood {
        facet_face,
        face_facets,
    }
}

/// True when half-edge `h` bounds its face.
#[inline]
fn is_boundary(ctx: &Ctx, class: &[EdgeClass], facet_face: &[u32], h: HalfEdge) -> bool {
    let k = ctx.mesh.facet_edges[h as usize / 3][h as usize % 3] as usize;
    if !class[k].is_feature() {
        return false;
    }
    match ctx.mesh.mate_of(h) {
        Some(m) => facet_face[h as usize / 3] != facet_face[m as usize / 3],
        None => true,
    }
}

/// True when edge `k` lies inside faces only: every side has its mate in the same face (a
/// two-sided edge within one face, or a layered edge within each layer's face).
fn inside(mesh: &FacetMesh, facet_face: &[u32], k: usize) -> bool {
    mesh.halves(k).iter().all(|&h| {
        mesh.mate_of(h)
            .is_some_and(|m| facet_face[h as usize / 3] == facet_face[m as usize / 3])
    })
}

/// True when edge `k` separates two faces on some sheet: a side whose mate is in another face.
fn separates(mesh: &FacetMesh, facet_face: &[u32], k: usize) -> bool {
    mesh.halves(k).iter().any(|&h| {
        mesh.mate_of(h)
            .is_some_and(|m| facet_face[h as usize / 3] != facet_face[m as usize / 3])
    })
}

/// Orient each face's facets; returns flips and per-face "orientable" flags.
fn orient(ctx: &Ctx, class: &[EdgeClass], fl: &Flood) -> (Vec<bool>, Vec<bool>) {
    let nf = ctx.facets.len();
    let mut flip = vec![false; nf];
    let mut seen = vec![false; nf];
    let mut ok = vec![true; fl.face_facets.len()];
    let mut stack = Vec::new();
    for (fid, ff) in fl.face_facets.iter().enumerate() {
        let start = ff[0] as usize;
        seen[start] = true;
        stack.push(start);
        while let Some(f) = stack.pop() {
            for s in 0..3 {
                let h = (f * 3 + s) as u32;
                let k = ctx.mesh.facet_edges[f][s] as usize;
                if class[k] != EdgeClass::None {
                    continue;
                }
                let Some(g) = ctx.mesh.mate_of(h) else {
                    continue;
                };
                let gf = g as usize / 3;
                // consistent when the two run the edge in opposite directions
                let (a, _) = ctx.oh(&flip, h);
                let (ga, _) = half_nodes(ctx.facets, g);
                let want_flip = ga == a; // same raw direction as our oriented one → flip g
                if seen[gf] {
                    let (oa, _) = ctx.oh(&flip, g);
                    if oa == a {
                        ok[fid] = false;
                    }
                    continue;
                }
                seen[gf] = true;
                flip[gf] = want_flip;
                stack.push(gf);
            }
        }
        // Keep the orientation the larger area has.
        let flipped: f64 = ff
            .iter()
            .filter(|&&f| flip[f as usize])
            .map(|&f| ctx.facets.area[f as usize])
            .sum();
        let total: f64 = ff.iter().map(|&f| ctx.facets.area[f as usize]).sum();
        if flipped * 2.0 > total {
            for &f in ff {
                flip[f as usize] = !flip[f as usize];
            }
        }
    }
    (flip, ok)
}

/// Chain the boundary half-edges of every face into loops. Returns the loops (not yet sorted or
/// given virtual edges) and per-face "closed properly" flags.
fn build_loops(
    ctx: &Ctx,
    class: &[EdgeClass],
    fl: &Flood,
    flip: &[bool],
) -> (Vec<Vec<NodeLoop>>, Vec<bool>) {
    let nf = ctx.facets.len();
    let mut used = vec![false; nf * 3];
    let mut out: Vec<Vec<NodeLoop>> = Vec::with_capacity(fl.face_facets.len());
    let mut ok = vec![true; fl.face_facets.len()];
    let max_steps = nf * 3 + 3;
    for (fid, ff) in fl.face_facets.iter().enumerate() {
        let mut loops = Vec::new();
        for &f in ff {
            for s in 0..3u32 {
                let h0 = f * 3 + s;
                if used[h0 as usize] || !is_boundary(ctx, class, &fl.facet_face, h0) {
                    continue;
                }
                let mut nodes = Vec::new();
                let mut half = Vec::new();
                let mut h = h0;
                let mut steps = 0;
                let mut closed = false;
                while steps < max_steps {
                    steps += 1;
                    used[h as usize] = true;
                    let (u, v) = ctx.oh(flip, h);
                    nodes.push(u);
                    half.push(h);
                    // next boundary half-edge leaving v, turning through the face's facets
                    match next_boundary(ctx, class, fl, flip, h, v) {
                        Some(n) if n == h0 => {
                            closed = true;
                            break;
                        }
                        Some(n) if !used[n as usize] => h = n,
                        _ => break,
                    }
                }
                if !closed {
                    ok[fid] = false;
                }
                loops.push(NodeLoop {
                    face: fid as u32,
                    nodes,
                    half,
                    vedges: Vec::new(),
                    length: 0.0,
                    area: 0.0,
                    corners: 0,
                    concave: 0,
                    outer: false,
                });
            }
        }
        for l in &mut loops {
            let p0 = ctx.pos[l.nodes[0].idx()];
            let mut va = DVec3::ZERO;
            let mut len = 0.0;
            for i in 0..l.nodes.len() {
                let a = ctx.pos[l.nodes[i].idx()];
                let b = ctx.pos[l.nodes[(i + 1) % l.nodes.len()].idx()];
                va += (a - p0).cross(b - p0);
                len += (b - a).length();
            }
            l.area = 0.5 * va.length();
            l.length = len;
        }
        out.push(loops);
    }
    (out, ok)
}

/// From boundary half-edge `h` ending at `v`, the next boundary half-edge of the same face leaving `v`.
fn next_boundary(
    ctx: &Ctx,
    class: &[EdgeClass],
    fl: &Flood,
    flip: &[bool],
    h: HalfEdge,
    v: NodeIdx,
) -> Option<HalfEdge> {
    let mut f = h as usize / 3;
    let face = fl.facet_face[f];
    let guard = ctx.mesh.facets_of(v).len() + 2;
    for _ in 0..guard {
        // the side of f leaving v (oriented)
        let out = (0..3u32)
            .map(|s| (f * 3) as u32 + s)
            .find(|&x| ctx.oh(flip, x).0 == v)?;
        if is_boundary(ctx, class, &fl.facet_face, out) {
            return Some(out);
        }
        let g = ctx.mesh.mate_of(out)?;
        let gf = g as usize / 3;
        if fl.facet_face[gf] != face || ctx.oh(flip, g).1 != v {
            return None; // inconsistent orientation
        }
        f = gf;
    }
    None
}

/// Why a face needs a cut, if it does.
fn needs_cut(
    ctx: &Ctx,
    ff: &[u32],
    loops: usize,
    flip: &[bool],
    orientable: bool,
    stamp: &mut Stamps,
) -> bool {
    if !orientable || loops == 0 {
        return true;
    }
    // Euler characteristic of the face
    stamp.next();
    let (mut v, mut e) = (0i64, 0i64);
    for &f in ff {
        let t = ctx.facets.tris[f as usize];
        for n in t {
            if stamp.mark_node(n.idx()) {
                v += 1;
            }
        }
        for k in ctx.mesh.facet_edges[f as usize] {
            if stamp.mark_edge(k as usize) {
                e += 1;
            }
        }
    }
    let chi = v - e + ff.len() as i64;
    if chi < 2 - loops as i64 {
        return true;
    }
    // wrap (a collapsed sliver strip, folded onto the face, does not count)
    let counted = |f: usize| !ctx.collapsed.get(f).copied().unwrap_or(false);
    let mut nsum = DVec3::ZERO;
    let mut area = 0.0;
    for &f in ff {
        let f = f as usize;
        if !counted(f) {
            continue;
        }
        nsum += ctx.oriented_normal(flip, f) * ctx.facets.area[f];
        area += ctx.facets.area[f];
    }
    if area <= 0.0 {
        return false;
    }
    if nsum.length() <= 1e-6 * area {
        return true;
    }
    let m = nsum.normalize();
    // A face with holes whose normals turn far from the mean is a band around an axis (a drafted
    // wall, a short tube): its conformal image is an annulus whose scale changes across it.
    let lim = if loops >= 2 {
        ctx.opts.wrap_deg.min(ctx.opts.band_deg)
    } else {
        ctx.opts.wrap_deg
    };
    let c = lim.to_radians().cos();
    ff.iter().any(|&f| {
        let n = ctx.oriented_normal(flip, f as usize);
        counted(f as usize) && n != DVec3::ZERO && n.dot(m) < c
    })
}

/// Generation-stamped marks for nodes and edges (no clearing between faces).
struct Stamps {
    gen: u32,
    node: Vec<u32>,
    edge: Vec<u32>,
}

impl Stamps {
    fn new(nodes: usize, edges: usize) -> Self {
        Stamps {
            gen: 0,
            node: vec![0; nodes],
            edge: vec![0; edges],
        }
    }
    fn next(&mut self) {
        self.gen += 1;
    }
    fn mark_node(&mut self, i: usize) -> bool {
        let fresh = self.node[i] != self.gen;
        self.node[i] = self.gen;
        fresh
    }
    fn mark_edge(&mut self, i: usize) -> bool {
        let fresh = self.edge[i] != self.gen;
        self.edge[i] = self.gen;
        fresh
    }
}

/// Mark the cut of one face; returns the number of cut edges made.
fn cut_face(ctx: &Ctx, class: &mut [EdgeClass], fl: &Flood, flip: &[bool], fid: usize) -> usize {
    let ff = &fl.face_facets[fid];
    let mut area = 0.0;
    let mut c = DVec3::ZERO;
    let mut nsum = DVec3::ZERO;
    for &f in ff {
        let f = f as usize;
        let a = ctx.facets.area[f];
        area += a;
        c += ctx.facets.centroid_of(ctx.pos, f) * a;
        nsum += ctx.oriented_normal(flip, f) * a;
    }
    if area <= 0.0 {
        return 0;
    }
    c /= area;
    let m = nsum / area;
    let mut cov = nalgebra::Matrix3::<f64>::zeros();
    for &f in ff {
        let f = f as usize;
        let n = ctx.oriented_normal(flip, f);
        if n == DVec3::ZERO {
            continue;
        }
        let d = n - m;
        let dv = nalgebra::Vector3::new(d.x, d.y, d.z);
        cov += dv * dv.transpose() * ctx.facets.area[f];
    }
    if cov.iter().any(|x| !x.is_finite()) || !c.is_finite() {
        return 0;
    }
    let Some(eig) = nalgebra::SymmetricEigen::try_new(cov, 1e-12, 200) else {
        return 0;
    };
    let mut best = 0;
    for i in 1..3 {
        if eig.eigenvalues[i] > eig.eigenvalues[best] {
            best = i;
        }
    }
    let ev = eig.eigenvectors.column(best);
    let mut p = DVec3::new(ev[0], ev[1], ev[2]);
    if p.length_squared() < 1e-24 {
        p = DVec3::X;
    }
    let side = |f: usize| p.dot(ctx.facets.centroid_of(ctx.pos, f) - c) >= 0.0;
    let mut made = 0;
    for &f in ff {
        let f = f as usize;
        for s in 0..3 {
            let k = ctx.mesh.facet_edges[f][s] as usize;
            if class[k] != EdgeClass::None {
                continue;
            }
            let Some(g) = ctx.mesh.mate_of((f * 3 + s) as u32) else {
                continue;
            };
            let gf = g as usize / 3;
            if gf > f && side(f) != side(gf) {
                class[k] = EdgeClass::Cut;
                made += 1;
            }
        }
    }
    made
}

#[inline]
fn group(c: EdgeClass) -> u8 {
    match c {
        EdgeClass::Frozen => 0,
        EdgeClass::Free => 1,
        EdgeClass::NonManifold => 2,
        EdgeClass::PartChange => 3,
        EdgeClass::Cut => 4,
        EdgeClass::Sliver => 7,
        EdgeClass::None => 6,
        _ => 5,
    }
}

impl Partition {
    /// Build the faces, loops and virtual edges. `features` gains the cut edges and loses the
    /// pruned scars.
    pub fn build(
        view: &SurfaceView,
        facets: &Facets,
        mesh: &FacetMesh,
        features: &mut Features,
        marks: &NodeMarks,
        opts: &FaceOptions,
    ) -> Partition {
        let ctx = Ctx {
            pos: &view.positions,
            parts: &view.parts,
            facets,
            mesh,
            opts,
            collapsed: &features.collapsed,
            dropped_nodes: &features.dropped_nodes,
        };
        let class = &mut features.class;
        let mut stamps = Stamps::new(view.positions.len(), mesh.len());
        let mut round = 0;
        let mut uncut: Vec<bool>;
        let (fl, flip, mut face_loops) = loop {
            let fl = flood(&ctx, class);
            let (flip, orientable) = orient(&ctx, class, &fl);
            let (face_loops, closed) = build_loops(&ctx, class, &fl, &flip);
            let mut any = false;
            uncut = vec![false; fl.face_facets.len()];
            for fid in 0..fl.face_facets.len() {
                let ok = orientable[fid] && closed[fid];
                if needs_cut(
                    &ctx,
                    &fl.face_facets[fid],
                    face_loops[fid].len(),
                    &flip,
                    ok,
                    &mut stamps,
                ) {
                    uncut[fid] = true;
                    if round < opts.max_cut_rounds && cut_face(&ctx, class, &fl, &flip, fid) > 0 {
                        any = true;
                    }
                }
            }
            if !any {
                break (fl, flip, face_loops);
            }
            round += 1;
        };
        // Cut edges that did not separate faces are dropped again.
        for k in 0..mesh.len() {
            if class[k] == EdgeClass::Cut && !separates(mesh, &fl.facet_face, k) {
                class[k] = EdgeClass::None;
            }
        }
        let median = median_edge_length(&ctx);
        let scars_pruned = prune_scars(&ctx, class, &fl, median * opts.scar_length);

        // Faces.
        let mut faces: Vec<VFace> = fl
            .face_facets
            .iter()
            .enumerate()
            .map(|(fid, ff)| {
                let mut area = 0.0;
                let mut n = DVec3::ZERO;
                for &f in ff {
                    let f = f as usize;
                    area += facets.area[f];
                    n += ctx.oriented_normal(&flip, f) * facets.area[f];
                }
                VFace {
                    part: ctx.part(ff[0] as usize),
                    facets: ff.clone(),
                    area,
                    normal: n.normalize_or_zero(),
                    loops: Vec::new(),
                    interior_edges: Vec::new(),
                    hard_points: Vec::new(),
                    status: if uncut[fid] {
                        FaceStatus::Uncut
                    } else {
                        FaceStatus::Disk
                    },
                }
            })
            .collect();
        // Interior constraint edges.
        let mut in_graph = vec![false; mesh.len()];
        for k in 0..mesh.len() {
            if !class[k].is_feature() {
                continue;
            }
            in_graph[k] = true;
            if inside(mesh, &fl.facet_face, k) {
                // inside its face (each layer's face, for a layered edge)
                for &h in mesh.halves(k) {
                    if mesh.mate_of(h).is_some_and(|m| h < m) {
                        faces[fl.facet_face[h as usize / 3] as usize]
                            .interior_edges
                            .push(k as u32);
                    }
                }
            }
        }
        // Corners.
        let n_nodes = view.positions.len();
        let faces_of_edge = |k: usize| -> SmallVec<[u32; 2]> {
            let mut v: SmallVec<[u32; 2]> = mesh
                .halves(k)
                .iter()
                .map(|&h| fl.facet_face[h as usize / 3])
                .collect();
            v.sort_unstable();
            v.dedup();
            v
        };
        let cos_corner = opts.corner_deg.to_radians().cos();
        let mut is_corner = vec![false; n_nodes];
        let mut valence = vec![0u32; n_nodes];
        for (k, &g) in in_graph.iter().enumerate() {
            if g {
                for n in mesh.edges[k] {
                    valence[n.idx()] += 1;
                }
            }
        }
        for n in 0..n_nodes {
            let nn = NodeIdx(n as u32);
            match valence[n] {
                0 => {}
                2 => {
                    let mut two = mesh
                        .edges_of(nn)
                        .iter()
                        .map(|&k| k as usize)
                        .filter(|&k| in_graph[k]);
                    let (j1, j2) = (two.next().unwrap_or(0), two.next().unwrap_or(0));
                    let (c1, c2) = (class[j1], class[j2]);
                    let far = |j: usize| {
                        let [a, b] = mesh.edges[j];
                        if a == nn {
                            b
                        } else {
                            a
                        }
                    };
                    let p = ctx.pos[n];
                    let d1 = (p - ctx.pos[far(j1).idx()]).normalize_or_zero();
                    let d2 = (ctx.pos[far(j2).idx()] - p).normalize_or_zero();
                    let dropped = ctx.dropped_nodes.get(n).copied().unwrap_or(false);
                    let sharp_turn = c1 != EdgeClass::Cut
                        && c2 != EdgeClass::Cut
                        && !dropped
                        && d1.dot(d2) < cos_corner;
                    is_corner[n] = group(c1) != group(c2)
                        || faces_of_edge(j1) != faces_of_edge(j2)
                        || sharp_turn;
                }
                _ => is_corner[n] = true,
            }
        }
        // Virtual edges.
        let mut edge_vedge = vec![u32::MAX; mesh.len()];
        let mut vedges: Vec<VEdge> = Vec::new();
        let walk =
            |start: NodeIdx, first: usize, edge_vedge: &mut Vec<u32>, vedges: &mut Vec<VEdge>| {
                let id = vedges.len() as u32;
                let mut nodes = vec![start];
                let mut edges = Vec::new();
                let mut cur = start;
                let mut k = first;
                let mut closed = false;
                loop {
                    edge_vedge[k] = id;
                    edges.push(k as u32);
                    let [a, b] = mesh.edges[k];
                    let nxt = if a == cur { b } else { a };
                    nodes.push(nxt);
                    cur = nxt;
                    if is_corner[cur.idx()] {
                        break;
                    }
                    if cur == start {
                        closed = true;
                        break;
                    }
                    match mesh
                        .edges_of(cur)
                        .iter()
                        .map(|&j| j as usize)
                        .find(|&j| in_graph[j] && edge_vedge[j] == u32::MAX)
                    {
                        Some(j) => k = j,
                        None => break,
                    }
                }
                let length = nodes
                    .windows(2)
                    .map(|w| (ctx.pos[w[1].idx()] - ctx.pos[w[0].idx()]).length())
                    .sum();
                let fixed = nodes[1..nodes.len() - 1]
                    .iter()
                    .copied()
                    .filter(|&n| marks.fixed(n))
                    .collect();
                let fcs = faces_of_edge(first);
                let interior = inside(mesh, &fl.facet_face, first);
                vedges.push(VEdge {
                    nodes,
                    edges,
                    class: class[first],
                    faces: fcs,
                    closed,
                    length,
                    fixed,
                    interior,
                });
            };
        for n in 0..n_nodes {
            if !is_corner[n] {
                continue;
            }
            let nn = NodeIdx(n as u32);
            for &k in mesh.edges_of(nn) {
                let k = k as usize;
                if in_graph[k] && edge_vedge[k] == u32::MAX {
                    walk(nn, k, &mut edge_vedge, &mut vedges);
                }
            }
        }
        // Closed chains without a corner: start at their smallest node.
        for n in 0..n_nodes {
            let nn = NodeIdx(n as u32);
            if valence[n] == 0 {
                continue;
            }
            if let Some(&k) = mesh
                .edges_of(nn)
                .iter()
                .find(|&&k| in_graph[k as usize] && edge_vedge[k as usize] == u32::MAX)
            {
                walk(nn, k as usize, &mut edge_vedge, &mut vedges);
            }
        }
        // Loops: start at a corner, sort (outer first), virtual edge runs, concave corners.
        let mut loops: Vec<NodeLoop> = Vec::new();
        for (fid, fls) in face_loops.iter_mut().enumerate() {
            let mut fls = std::mem::take(fls);
            for l in &mut fls {
                let start = l
                    .nodes
                    .iter()
                    .enumerate()
                    .filter(|(_, n)| is_corner[n.idx()])
                    .min_by_key(|(_, n)| **n)
                    .or_else(|| l.nodes.iter().enumerate().min_by_key(|(_, n)| **n))
                    .map_or(0, |(i, _)| i);
                l.nodes.rotate_left(start);
                l.half.rotate_left(start);
                let m = l.nodes.len();
                let mut corners = 0;
                let mut concave = 0;
                for i in 0..m {
                    let n = l.nodes[i];
                    if !is_corner[n.idx()] {
                        continue;
                    }
                    corners += 1;
                    let a = ctx.pos[l.nodes[(i + m - 1) % m].idx()];
                    let b = ctx.pos[l.nodes[(i + 1) % m].idx()];
                    let p = ctx.pos[n.idx()];
                    let fin = l.half[(i + m - 1) % m] as usize / 3;
                    let nrm = ctx.oriented_normal(&flip, fin);
                    let (d1, d2) = ((p - a).normalize_or_zero(), (b - p).normalize_or_zero());
                    if d1.cross(d2).dot(nrm) < 0.0 && d1.dot(d2) < cos_corner {
                        concave += 1;
                    }
                }
                l.corners = corners;
                l.concave = concave;
                // virtual edge runs
                let mut runs: Vec<(u32, bool)> = Vec::new();
                let mut i = 0;
                while i < m {
                    let h = l.half[i];
                    let k = mesh.facet_edges[h as usize / 3][h as usize % 3] as usize;
                    let ve = edge_vedge[k];
                    let Some(v) = vedges.get(ve as usize) else {
                        i += 1;
                        continue;
                    };
                    let pos_in = v.edges.iter().position(|&e| e as usize == k).unwrap_or(0);
                    let forward = v.nodes[pos_in] == l.nodes[i];
                    runs.push((ve, forward));
                    // skip the rest of this virtual edge
                    let mut j = i + 1;
                    while j < m {
                        let hj = l.half[j];
                        let kj = mesh.facet_edges[hj as usize / 3][hj as usize % 3] as usize;
                        if edge_vedge[kj] != ve || is_corner[l.nodes[j].idx()] {
                            break;
                        }
                        j += 1;
                    }
                    i = j;
                }
                l.vedges = runs;
            }
            // outer = largest area, first; others by area descending, then first node.
            fls.sort_by(|a, b| {
                b.area
                    .total_cmp(&a.area)
                    .then_with(|| a.nodes[0].cmp(&b.nodes[0]))
            });
            for (i, mut l) in fls.into_iter().enumerate() {
                l.outer = i == 0;
                faces[fid].loops.push(loops.len() as u32);
                loops.push(l);
            }
        }
        // Hard points: frozen or hard nodes on no virtual edge.
        for n in 0..n_nodes {
            let nn = NodeIdx(n as u32);
            if !marks.fixed(nn) || valence[n] > 0 {
                continue;
            }
            if let Some(&f) = mesh.facets_of(nn).first() {
                faces[fl.facet_face[f as usize] as usize]
                    .hard_points
                    .push(nn);
            }
        }
        let corners = (0..n_nodes as u32)
            .filter(|&n| is_corner[n as usize])
            .map(NodeIdx)
            .collect();
        Partition {
            facet_face: fl.facet_face,
            flip,
            faces,
            loops,
            vedges,
            edge_vedge,
            corners,
            scars_pruned,
            cut_rounds: round,
        }
    }
}

/// Cut the listed faces of a built partition with a plane each (as stage 4 does for faces that
/// cannot be flattened) and build the partition again. For a later stage that finds a face it
/// cannot handle (flattening that is not injective). Returns the number of cut edges made; the
/// partition is rebuilt only when that is positive.
#[allow(clippy::too_many_arguments)] // the stage's explicit inputs and outputs, as in `build`
pub fn recut(
    view: &SurfaceView,
    facets: &Facets,
    mesh: &FacetMesh,
    features: &mut Features,
    partition: &mut Partition,
    faces: &[u32],
    marks: &NodeMarks,
    opts: &FaceOptions,
) -> usize {
    let ctx = Ctx {
        pos: &view.positions,
        parts: &view.parts,
        facets,
        mesh,
        opts,
        collapsed: &features.collapsed,
        dropped_nodes: &features.dropped_nodes,
    };
    let fl = Flood {
        facet_face: partition.facet_face.clone(),
        face_facets: partition.faces.iter().map(|f| f.facets.clone()).collect(),
    };
    let mut made = 0;
    for &f in faces {
        if (f as usize) < fl.face_facets.len() {
            made += cut_face(&ctx, &mut features.class, &fl, &partition.flip, f as usize);
        }
    }
    if made > 0 {
        let rounds = partition.cut_rounds + 1;
        *partition = Partition::build(view, facets, mesh, features, marks, opts);
        partition.cut_rounds += rounds;
    }
    made
}

fn median_edge_length(ctx: &Ctx) -> f64 {
    let mut l: Vec<f64> = ctx
        .mesh
        .edges
        .iter()
        .map(|[a, b]| (ctx.pos[b.idx()] - ctx.pos[a.idx()]).length())
        .collect();
    if l.is_empty() {
        return 0.0;
    }
    let mid = l.len() / 2;
    let (_, m, _) = l.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    *m
}

/// Prune dangling scar chains of sharp interior edges; returns the number of edges pruned.
fn prune_scars(ctx: &Ctx, class: &mut [EdgeClass], fl: &Flood, min_len: f64) -> usize {
    let mesh = ctx.mesh;
    let interior_sharp =
        |class: &[EdgeClass], k: usize| class[k].is_sharp() && inside(mesh, &fl.facet_face, k);
    let cos_jag = ctx.opts.scar_jagged_deg.to_radians();
    let mut pruned = 0;
    for _round in 0..4 {
        let n_nodes = ctx.pos.len();
        let mut deg = vec![0u32; n_nodes];
        for k in 0..mesh.len() {
            if class[k].is_feature() {
                for n in mesh.edges[k] {
                    deg[n.idx()] += 1;
                }
            }
        }
        let mut any = false;
        for t in 0..n_nodes {
            if deg[t] != 1 {
                continue;
            }
            let tn = NodeIdx(t as u32);
            let Some(&k0) = mesh
                .edges_of(tn)
                .iter()
                .find(|&&k| class[k as usize].is_feature())
            else {
                continue;
            };
            if !interior_sharp(class, k0 as usize) {
                continue;
            }
            // walk the chain
            let mut chain = vec![k0 as usize];
            let mut cur = tn;
            let mut k = k0 as usize;
            let mut len = 0.0;
            let mut turn = 0.0;
            let mut clue = class[k] == EdgeClass::Clue;
            let mut prev_dir: Option<DVec3> = None;
            loop {
                let [a, b] = mesh.edges[k];
                let nxt = if a == cur { b } else { a };
                let d = ctx.pos[nxt.idx()] - ctx.pos[cur.idx()];
                len += d.length();
                let du = d.normalize_or_zero();
                if let Some(pd) = prev_dir {
                    turn += pd.dot(du).clamp(-1.0, 1.0).acos();
                }
                prev_dir = Some(du);
                cur = nxt;
                if deg[cur.idx()] != 2 {
                    break;
                }
                match mesh
                    .edges_of(cur)
                    .iter()
                    .map(|&j| j as usize)
                    .find(|&j| j != k && class[j].is_feature() && !chain.contains(&j))
                {
                    Some(j) if interior_sharp(class, j) => {
                        k = j;
                        clue |= class[k] == EdgeClass::Clue;
                        chain.push(k);
                    }
                    _ => break,
                }
            }
            let mean_turn = if chain.len() > 1 {
                turn / (chain.len() - 1) as f64
            } else {
                0.0
            };
            if !clue && (len < min_len || mean_turn > cos_jag) {
                for &j in &chain {
                    class[j] = EdgeClass::None;
                }
                for &j in &chain {
                    for n in mesh.edges[j] {
                        deg[n.idx()] = deg[n.idx()].saturating_sub(1);
                    }
                }
                pruned += chain.len();
                any = true;
            }
        }
        if !any {
            break;
        }
    }
    pruned
}
