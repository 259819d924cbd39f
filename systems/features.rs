//! Stage 3, **feature edges**: which facet edges separate virtual faces (paper §5, after Jiao).
//!
//! Every facet edge gets one [`EdgeClass`]; `None` edges are crossed by the flood fill of stage 4.
//! The classes, by priority (an edge takes the first that applies):
//!
//! | class | rule |
//! |---|---|
//! | `Frozen` | the edge is a frozen patch edge (shared with a shell outside the patch, or between parts when remeshing by part) |
//! | `Free` | one facet only, not frozen |
//! | `NonManifold` | three or more facets, unless the edge is *layered* (below) |
//! | `PartChange` | two facets (or mates, on a layered edge) of different parts |
//! | `Clue` | a user clue edge (node pair of the definitions file) |
//! | `UStrong` | dihedral angle ≥ the strong threshold ([`FeatureOptions::strong_deg`], default 40°) |
//! | `LStrong` | dihedral angle in [weak, strong) and kept by one of the rules below |
//! | `Cut` | a virtual plane cut made by stage 4 for a face that cannot be flattened as it is |
//!
//! **Layered edges** ([`FacetMesh::pair_layers`]): inside a doubled surface (a second part's
//! shells on the first part's nodes: a doubler, a reinforcement), each edge has its facets on just
//! two node triples, the same number on each side. Each copy is paired with the copy of the same
//! part across the edge (its *mate*), and the edge is classified as a two-sided edge of each layer
//! (by the dihedral angle of the first pair), so the doubled region floods into one face per layer
//! instead of a non-manifold line around every facet. The rim of the region stays non-manifold.
//!
//! **Dihedral angle** of an edge with two facets: the angle between their unit normals, the second
//! normal reversed when the two facets run along the edge in the same direction (inconsistently
//! oriented shells are common in decks; the angle must not depend on it). A zero-area facet has no
//! normal: its edges measure 0°.
//!
//! **Locally strong edges** (weak ≤ angle < strong, default weak = strong / 2 = 20°) are kept when:
//! 1. *hysteresis*: they continue a strong chain. From each end node of a strong or clue chain (a
//!    node with exactly one such edge), the candidate edge that turns least from the chain's
//!    direction, by at most [`FeatureOptions::max_turn_deg`] (default 30°), is added, and the walk goes
//!    on from its far node until no candidate continues or another feature is reached;
//! 2. *ridge-like chains*: a candidate is ridge-like when its angle is larger, by at least
//!    [`FeatureOptions::ridge_margin_deg`] (default 2°), than that of every *parallel neighbour*: the edges opposite its end nodes in their facet fans that do not
//!    touch the edge and run within [`FeatureOptions::parallel_deg`] (default 30°) of it. Connected
//!    ridge-like candidates forming a chain of at least [`FeatureOptions::min_ridge_edges`] edges
//!    (default 3) are kept, then grown by rule 1;
//! 3. *cone corners*: at a node whose angle defect (2π − Σ corner angles, interior nodes only) is at
//!    least the weak angle, its ridge-like candidates are kept and grown by rule 1.
//!
//! So a bend whose sharpest edge row stands out is kept at that row; a fillet spread evenly over
//! several rows of the same angle (no row sharper than its neighbours) below the strong angle is
//! merged. Raising
//! or lowering `--feature-angle` moves both thresholds.
//!
//! Scar pruning (dangling chains inside one face) needs the faces and is done by stage 4
//! ([`crate::systems::faces`]).
//!
//! Reads: [`Facets`], [`FacetMesh`], the view's positions and parts, the frozen edges and clue edges.
//! Writes: [`Features`] (per edge class and angle; outside the world).

// Graph code indexes several parallel arrays by the same edge / node / facet id.
#![allow(clippy::needless_range_loop)]

use glam::DVec3;
use rayon::prelude::*;
use serde::Serialize;
use smallvec::SmallVec;

use crate::systems::facets::Facets;
use crate::view::{NodeIdx, SurfaceView};

/// Default [`FeatureOptions::strong_deg`] (as Gmsh's and common pre-processors' feature angles).
pub const DEFAULT_STRONG_DEG: f64 = 40.0;
/// Default [`FeatureOptions::max_turn_deg`].
pub const DEFAULT_MAX_TURN_DEG: f64 = 30.0;
/// Default [`FeatureOptions::parallel_deg`].
pub const DEFAULT_PARALLEL_DEG: f64 = 30.0;
/// Default [`FeatureOptions::min_ridge_edges`].
pub const DEFAULT_MIN_RIDGE_EDGES: usize = 3;

/// Default [`FeatureOptions::ridge_margin_deg`].
pub const DEFAULT_RIDGE_MARGIN_DEG: f64 = 2.0;

/// Thresholds of the feature-edge stage. Angles in degrees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeatureOptions {
    /// Strong dihedral threshold: an edge at or above it is unconditionally strong. Default
    /// [`DEFAULT_STRONG_DEG`] (40°); `--feature-angle`.
    pub strong_deg: f64,
    /// Weak dihedral threshold: below it an edge is never a dihedral feature. `None` (default) means
    /// half the strong threshold.
    pub weak_deg: Option<f64>,
    /// Largest turn from a chain's direction for a hysteresis continuation. Default 30°.
    pub max_turn_deg: f64,
    /// Largest angle between an edge and a parallel neighbour in the ridge test. Default 30°.
    pub parallel_deg: f64,
    /// Fewest edges of a chain of ridge-like candidates kept without a strong seed. Default 3.
    pub min_ridge_edges: usize,
    /// A ridge-like edge must be sharper than each parallel neighbour by at least this many
    /// degrees (so rows of equal angle, up to rounding, are not ridges). Default 2°.
    pub ridge_margin_deg: f64,
}

impl Default for FeatureOptions {
    fn default() -> Self {
        FeatureOptions {
            strong_deg: DEFAULT_STRONG_DEG,
            weak_deg: None,
            max_turn_deg: DEFAULT_MAX_TURN_DEG,
            parallel_deg: DEFAULT_PARALLEL_DEG,
            min_ridge_edges: DEFAULT_MIN_RIDGE_EDGES,
            ridge_margin_deg: DEFAULT_RIDGE_MARGIN_DEG,
        }
    }
}

impl FeatureOptions {
    /// Options with the strong threshold `deg` (weak = half) and the other defaults.
    pub fn with_feature_angle(deg: f64) -> Self {
        FeatureOptions {
            strong_deg: deg,
            ..Default::default()
        }
    }
    /// The weak threshold in degrees.
    pub fn weak(&self) -> f64 {
        self.weak_deg.unwrap_or(self.strong_deg / 2.0)
    }
}

/// Class of a facet edge (see the module docs for the rules and their priority).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum EdgeClass {
    /// Not a feature: the flood fill crosses it.
    None = 0,
    /// Unconditionally strong (dihedral ≥ strong).
    UStrong,
    /// Locally strong (weak ≤ dihedral < strong, kept by hysteresis or as a ridge).
    LStrong,
    /// User clue edge.
    Clue,
    /// Free boundary (one facet, not frozen).
    Free,
    /// Frozen patch boundary.
    Frozen,
    /// Three or more facets.
    NonManifold,
    /// Between two parts.
    PartChange,
    /// Virtual plane cut.
    Cut,
    /// End of a sliver strip that joined a neighbour face ([`crate::systems::slivers`]): a
    /// virtual boundary across the strip's old face, on no feature. Unlike a cut, its two sides
    /// are not one smooth surface (a strip folded onto its new face on one side).
    Sliver,
}

impl EdgeClass {
    /// All feature classes, in report order.
    pub const FEATURES: [EdgeClass; 9] = [
        EdgeClass::UStrong,
        EdgeClass::LStrong,
        EdgeClass::Clue,
        EdgeClass::Free,
        EdgeClass::Frozen,
        EdgeClass::NonManifold,
        EdgeClass::PartChange,
        EdgeClass::Cut,
        EdgeClass::Sliver,
    ];
    /// Snake-case name as in the JSON report.
    pub fn name(self) -> &'static str {
        match self {
            EdgeClass::None => "none",
            EdgeClass::UStrong => "u_strong",
            EdgeClass::LStrong => "l_strong",
            EdgeClass::Clue => "clue",
            EdgeClass::Free => "free",
            EdgeClass::Frozen => "frozen",
            EdgeClass::NonManifold => "non_manifold",
            EdgeClass::PartChange => "part_change",
            EdgeClass::Cut => "cut",
            EdgeClass::Sliver => "sliver",
        }
    }
    /// True for a feature edge (anything but `None`).
    #[inline]
    pub fn is_feature(self) -> bool {
        self != EdgeClass::None
    }
    /// True for the dihedral classes and clues (the "sharp" group of a virtual edge).
    #[inline]
    pub fn is_sharp(self) -> bool {
        matches!(
            self,
            EdgeClass::UStrong | EdgeClass::LStrong | EdgeClass::Clue
        )
    }
}

/// A facet side: `facet * 3 + side`, side `i` running from corner `i` to corner `i + 1`.
pub type HalfEdge = u32;

/// Edge topology of the facets: unique edges, their half-edges (CSR), each facet's edges, and the
/// facets around each node (CSR). Topology only, no positions.
#[derive(Clone, Debug, Default)]
pub struct FacetMesh {
    /// Unique edges `[a, b]`, `a < b`, ascending.
    pub edges: Vec<[NodeIdx; 2]>,
    /// CSR offsets into [`FacetMesh::half`], length `edges.len() + 1`.
    pub offsets: Vec<u32>,
    /// Half-edges grouped by edge, ascending.
    pub half: Vec<HalfEdge>,
    /// Edge of each facet side.
    pub facet_edges: Vec<[u32; 3]>,
    /// CSR offsets into [`FacetMesh::node_facets`], length `nodes + 1`.
    pub node_offsets: Vec<u32>,
    /// Facets around each node, ascending.
    pub node_facets: Vec<u32>,
    /// CSR offsets into [`FacetMesh::node_edges`], length `nodes + 1`.
    pub node_edge_offsets: Vec<u32>,
    /// Edges at each node, ascending.
    pub node_edges: Vec<u32>,
    /// Per half-edge: its **mate**, the half-edge across the edge on the same sheet of facets, or
    /// [`NO_MATE`]. The two halves of a two-sided edge are mates; so are the halves of a
    /// **layered** edge ([`FacetMesh::pair_layers`]); the halves of a free or non-manifold edge
    /// have none.
    pub mate: Vec<HalfEdge>,
}

/// No mate ([`FacetMesh::mate`]).
pub const NO_MATE: HalfEdge = u32::MAX;

impl FacetMesh {
    /// Build the topology of `facets` over `n_nodes` nodes.
    pub fn build(facets: &Facets, n_nodes: usize) -> FacetMesh {
        let nf = facets.len();
        let mut keys: Vec<(u64, u32)> = Vec::with_capacity(nf * 3);
        for (f, t) in facets.tris.iter().enumerate() {
            for s in 0..3 {
                let (a, b) = (t[s].0, t[(s + 1) % 3].0);
                let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                keys.push((((lo as u64) << 32) | hi as u64, (f * 3 + s) as u32));
            }
        }
        if keys.len() > 1 << 16 {
            keys.par_sort_unstable();
        } else {
            keys.sort_unstable();
        }
        let mut m = FacetMesh {
            edges: Vec::with_capacity(keys.len() / 2 + 1),
            offsets: Vec::with_capacity(keys.len() / 2 + 2),
            half: Vec::with_capacity(keys.len()),
            facet_edges: vec![[u32::MAX; 3]; nf],
            ..Default::default()
        };
        let mut prev = u64::MAX;
        for (i, &(k, h)) in keys.iter().enumerate() {
            if k != prev {
                m.edges.push([NodeIdx((k >> 32) as u32), NodeIdx(k as u32)]);
                m.offsets.push(i as u32);
                prev = k;
            }
            m.half.push(h);
            m.facet_edges[h as usize / 3][h as usize % 3] = (m.edges.len() - 1) as u32;
        }
        m.offsets.push(keys.len() as u32);
        m.mate = vec![NO_MATE; nf * 3];
        for k in 0..m.edges.len() {
            if let &[a, b] = m.halves(k) {
                m.mate[a as usize] = b;
                m.mate[b as usize] = a;
            }
        }
        // node → facets
        let mut cnt = vec![0u32; n_nodes + 1];
        for t in &facets.tris {
            for n in t {
                cnt[n.idx() + 1] += 1;
            }
        }
        for i in 0..n_nodes {
            cnt[i + 1] += cnt[i];
        }
        let mut fill = cnt.clone();
        m.node_facets = vec![0; cnt[n_nodes] as usize];
        for (f, t) in facets.tris.iter().enumerate() {
            for n in t {
                let s = &mut fill[n.idx()];
                m.node_facets[*s as usize] = f as u32;
                *s += 1;
            }
        }
        m.node_offsets = cnt;
        // node → edges
        let mut cnt = vec![0u32; n_nodes + 1];
        for e in &m.edges {
            cnt[e[0].idx() + 1] += 1;
            cnt[e[1].idx() + 1] += 1;
        }
        for i in 0..n_nodes {
            cnt[i + 1] += cnt[i];
        }
        let mut fill = cnt.clone();
        m.node_edges = vec![0; cnt[n_nodes] as usize];
        for (k, e) in m.edges.iter().enumerate() {
            for n in e {
                let s = &mut fill[n.idx()];
                m.node_edges[*s as usize] = k as u32;
                *s += 1;
            }
        }
        m.node_edge_offsets = cnt;
        m
    }

    /// Number of unique edges.
    pub fn len(&self) -> usize {
        self.edges.len()
    }
    /// True when there is no edge.
    pub fn is_empty(&self) -> bool {
        self.edges.is_empty()
    }
    /// Half-edges on edge `k`.
    #[inline]
    pub fn halves(&self, k: usize) -> &[HalfEdge] {
        &self.half[self.offsets[k] as usize..self.offsets[k + 1] as usize]
    }
    /// Number of facet sides on edge `k`.
    #[inline]
    pub fn count(&self, k: usize) -> usize {
        (self.offsets[k + 1] - self.offsets[k]) as usize
    }
    /// Facets around node `n`.
    #[inline]
    pub fn facets_of(&self, n: NodeIdx) -> &[u32] {
        &self.node_facets
            [self.node_offsets[n.idx()] as usize..self.node_offsets[n.idx() + 1] as usize]
    }
    /// Edges at node `n`.
    #[inline]
    pub fn edges_of(&self, n: NodeIdx) -> &[u32] {
        &self.node_edges
            [self.node_edge_offsets[n.idx()] as usize..self.node_edge_offsets[n.idx() + 1] as usize]
    }
    /// The mate of half-edge `h` ([`FacetMesh::mate`]), if it has one.
    #[inline]
    pub fn mate_of(&self, h: HalfEdge) -> Option<HalfEdge> {
        self.mate.get(h as usize).copied().filter(|&m| m != NO_MATE)
    }

    /// True when edge `k` is a **layered** edge: more than two facet sides, all paired into
    /// mates ([`FacetMesh::pair_layers`]).
    #[inline]
    pub fn layered(&self, k: usize) -> bool {
        self.count(k) > 2 && self.mate_of(self.halves(k)[0]).is_some()
    }

    /// Pair the sides of the edges of **doubled surfaces** into mates: where two or more
    /// elements lie on the same nodes (a doubler, a reinforcement modelled as a second part on the
    /// first part's nodes), each edge inside the doubled region has its sides on just two node
    /// triples, the same number on each (the copies of the facet on either side). Such an edge is
    /// *layered*: each copy on one side is paired with the copy of the same part on the other
    /// (in the order of part, then element), so each layer is a sheet of its own, and later
    /// stages see two-sided edges within each layer instead of a non-manifold line around every
    /// facet. An edge whose sides do not pair so (a T-junction, the rim of a doubled region, two
    /// sides whose parts differ) keeps no mates: it is non-manifold. `part[f]` is facet `f`'s
    /// part.
    pub fn pair_layers(&mut self, facets: &Facets, part: impl Fn(usize) -> u64) {
        let sorted = |f: usize| {
            let mut t = facets.tris[f];
            t.sort_unstable();
            t
        };
        type Side = SmallVec<[(u64, u32, HalfEdge); 4]>;
        for k in 0..self.edges.len() {
            let hs = self.halves(k);
            let c = hs.len();
            if c < 4 || !c.is_multiple_of(2) {
                continue;
            }
            let t0 = sorted(hs[0] as usize / 3);
            let Some(t1) = hs
                .iter()
                .map(|&h| sorted(h as usize / 3))
                .find(|t| *t != t0)
            else {
                continue;
            };
            let (mut a, mut b) = (Side::new(), Side::new());
            let mut ok = true;
            for &h in hs {
                let f = h as usize / 3;
                let t = sorted(f);
                let item = (part(f), facets.elem[f].0, h);
                if t == t0 {
                    a.push(item);
                } else if t == t1 {
                    b.push(item);
                } else {
                    ok = false;
                    break;
                }
            }
            if !ok || a.len() != b.len() {
                continue;
            }
            a.sort_unstable();
            b.sort_unstable();
            if a.iter().zip(&b).any(|(x, y)| x.0 != y.0) {
                continue;
            }
            for (x, y) in a.iter().zip(&b) {
                self.mate[x.2 as usize] = y.2;
                self.mate[y.2 as usize] = x.2;
            }
        }
    }

    /// The edge joining `a` and `b`, if any.
    pub fn find(&self, a: NodeIdx, b: NodeIdx) -> Option<u32> {
        let key = if a < b { [a, b] } else { [b, a] };
        self.edges_of(a)
            .iter()
            .copied()
            .find(|&k| self.edges[k as usize] == key)
    }
}

/// Start and end node of half-edge `h` in its facet's own orientation.
#[inline]
pub fn half_nodes(facets: &Facets, h: HalfEdge) -> (NodeIdx, NodeIdx) {
    let t = facets.tris[h as usize / 3];
    let s = h as usize % 3;
    (t[s], t[(s + 1) % 3])
}

/// Counts of feature edges by class.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct FeatureCounts {
    pub u_strong: usize,
    pub l_strong: usize,
    pub clue: usize,
    pub free: usize,
    pub frozen: usize,
    pub non_manifold: usize,
    pub part_change: usize,
    pub cut: usize,
    /// Ends of collapsed sliver strips (left out of the JSON when 0).
    #[serde(skip_serializing_if = "is_zero")]
    pub sliver: usize,
}

fn is_zero(x: &usize) -> bool {
    *x == 0
}

impl FeatureCounts {
    /// Count the classes of `class`.
    pub fn of(class: &[EdgeClass]) -> FeatureCounts {
        let mut c = FeatureCounts::default();
        for k in class {
            match k {
                EdgeClass::None => {}
                EdgeClass::UStrong => c.u_strong += 1,
                EdgeClass::LStrong => c.l_strong += 1,
                EdgeClass::Clue => c.clue += 1,
                EdgeClass::Free => c.free += 1,
                EdgeClass::Frozen => c.frozen += 1,
                EdgeClass::NonManifold => c.non_manifold += 1,
                EdgeClass::PartChange => c.part_change += 1,
                EdgeClass::Cut => c.cut += 1,
                EdgeClass::Sliver => c.sliver += 1,
            }
        }
        c
    }
    /// Sum over all classes.
    pub fn total(&self) -> usize {
        self.u_strong
            + self.l_strong
            + self.clue
            + self.free
            + self.frozen
            + self.non_manifold
            + self.part_change
            + self.cut
            + self.sliver
    }
}

/// Per-edge feature data.
#[derive(Clone, Debug, Default)]
pub struct Features {
    /// Class of each edge of the [`FacetMesh`].
    pub class: Vec<EdgeClass>,
    /// Dihedral angle of each edge in degrees (0 for edges without exactly two facets).
    pub dihedral: Vec<f64>,
    /// Clue pairs (node labels) that are not an edge of the patch facets.
    pub clues_not_found: Vec<[u64; 2]>,
    /// Nodes with an angle defect at or above the weak angle (cone-like corners), ascending.
    pub cone_nodes: Vec<NodeIdx>,
    /// Per facet: part of a sliver strip collapsed into a neighbour face
    /// ([`crate::systems::slivers`]); empty when none was. Such facets do not count in the
    /// faces' wrap test (a strip folded at 90° onto its new face is no wrap).
    pub collapsed: Vec<bool>,
    /// Per node: an end of a dihedral feature edge dropped by the sliver collapse; empty when
    /// none was. Such a node is no corner by the turn of its chain alone (the turn is the
    /// strip's fold, which the new face no longer has).
    pub dropped_nodes: Vec<bool>,
}

/// Inputs of the feature stage beside the facets.
#[derive(Clone, Copy, Debug, Default)]
pub struct FeatureInput<'a> {
    /// Frozen patch edges (view indices, `a < b`, sorted).
    pub frozen_edges: &'a [[NodeIdx; 2]],
    /// User clue edges as node-label pairs.
    pub clue_edges: &'a [[u64; 2]],
}

#[inline]
fn angle(a: DVec3, b: DVec3) -> f64 {
    a.cross(b).length().atan2(a.dot(b))
}

/// Dihedral angle (degrees) of edge `k` with two facets (or a layered edge: between the first
/// side and its mate), independent of the facets' orientation.
fn dihedral(facets: &Facets, mesh: &FacetMesh, k: usize) -> f64 {
    let h = mesh.halves(k);
    let h0 = h[0];
    let Some(h1) = mesh.mate_of(h0) else {
        return 0.0;
    };
    let n0 = facets.normal[h0 as usize / 3];
    let mut n1 = facets.normal[h1 as usize / 3];
    if n0 == DVec3::ZERO || n1 == DVec3::ZERO {
        return 0.0;
    }
    let (a0, _) = half_nodes(facets, h0);
    let (a1, _) = half_nodes(facets, h1);
    if a0 == a1 {
        // both facets run a → b: inconsistent orientation
        n1 = -n1;
    }
    angle(n0, n1).to_degrees()
}

impl Features {
    /// Classify every edge of `mesh`.
    pub fn build(
        view: &SurfaceView,
        facets: &Facets,
        mesh: &FacetMesh,
        input: &FeatureInput,
        opts: &FeatureOptions,
    ) -> Features {
        let ne = mesh.len();
        let strong = opts.strong_deg;
        let weak = opts.weak().min(strong);
        let dihedral: Vec<f64> = (0..ne)
            .into_par_iter()
            .map(|k| {
                if mesh.count(k) == 2 || mesh.layered(k) {
                    dihedral(facets, mesh, k)
                } else {
                    0.0
                }
            })
            .collect();
        let part = |h: HalfEdge| {
            let e = facets.elem[h as usize / 3].0 as usize;
            view.parts.get(e).copied().unwrap_or(0)
        };
        // both facets of the edge (of each layer) come from the same shell: a quad's split
        // diagonal
        let diagonal = |h: &[HalfEdge]| {
            h.len() >= 2
                && mesh
                    .mate_of(h[0])
                    .is_some_and(|m| facets.elem[h[0] as usize / 3] == facets.elem[m as usize / 3])
        };
        let mut is_clue = vec![false; ne];
        let mut clues_not_found = Vec::new();
        let node_of = |label: u64| {
            view.node_labels
                .binary_search(&label)
                .ok()
                .or_else(|| view.node_labels.iter().position(|&l| l == label))
                .map(|i| NodeIdx(i as u32))
        };
        for &[a, b] in input.clue_edges {
            match (node_of(a), node_of(b)) {
                (Some(x), Some(y)) if x != y => match mesh.find(x, y) {
                    Some(k) => is_clue[k as usize] = true,
                    None => clues_not_found.push([a, b]),
                },
                _ => clues_not_found.push([a, b]),
            }
        }
        let mut class: Vec<EdgeClass> = (0..ne)
            .map(|k| {
                let e = mesh.edges[k];
                let h = mesh.halves(k);
                if input.frozen_edges.binary_search(&e).is_ok() {
                    EdgeClass::Frozen
                } else if h.len() == 1 {
                    EdgeClass::Free
                } else if h.len() > 2 && !mesh.layered(k) {
                    EdgeClass::NonManifold
                } else if h
                    .iter()
                    .any(|&x| mesh.mate_of(x).is_some_and(|m| part(x) != part(m)))
                {
                    EdgeClass::PartChange
                } else if is_clue[k] {
                    EdgeClass::Clue
                } else if diagonal(h) {
                    // the split diagonal of one input quad is no edge of the input: a warped quad
                    // is one bilinear element, not a crease
                    EdgeClass::None
                } else if dihedral[k] >= strong {
                    EdgeClass::UStrong
                } else {
                    EdgeClass::None
                }
            })
            .collect();
        let candidate: Vec<bool> = (0..ne)
            .map(|k| {
                class[k] == EdgeClass::None
                    && mesh.count(k) == 2
                    && dihedral[k] >= weak
                    && !diagonal(mesh.halves(k))
            })
            .collect();
        let pos = &view.positions;
        let dir = |k: usize| {
            let [a, b] = mesh.edges[k];
            (pos[b.idx()] - pos[a.idx()]).normalize_or_zero()
        };
        // Ridge test on candidates.
        let cos_par = opts.parallel_deg.to_radians().cos();
        let ridge: Vec<bool> = (0..ne)
            .into_par_iter()
            .map(|k| {
                if !candidate[k] {
                    return false;
                }
                let [a, b] = mesh.edges[k];
                let d = dir(k);
                for n in [a, b] {
                    for &f in mesh.facets_of(n) {
                        let t = facets.tris[f as usize];
                        let s = t.iter().position(|&x| x == n).unwrap_or(0);
                        // side opposite n: from corner s+1 to s+2
                        let j = mesh.facet_edges[f as usize][(s + 1) % 3] as usize;
                        let [x, y] = mesh.edges[j];
                        if x == a || x == b || y == a || y == b {
                            continue;
                        }
                        if dir(j).dot(d).abs() >= cos_par
                            && dihedral[j] + opts.ridge_margin_deg > dihedral[k]
                        {
                            return false;
                        }
                    }
                }
                true
            })
            .collect();
        // Angle defect at interior nodes.
        let n_nodes = pos.len();
        let mut on_boundary = vec![false; n_nodes];
        for k in 0..ne {
            if mesh.count(k) != 2 {
                for n in mesh.edges[k] {
                    on_boundary[n.idx()] = true;
                }
            }
        }
        let weak_rad = weak.to_radians();
        let cone_nodes: Vec<NodeIdx> = (0..n_nodes as u32)
            .into_par_iter()
            .map(NodeIdx)
            .filter(|&n| {
                if on_boundary[n.idx()] || mesh.facets_of(n).is_empty() {
                    return false;
                }
                let mut sum = 0.0;
                for &f in mesh.facets_of(n) {
                    let t = facets.tris[f as usize];
                    let s = t.iter().position(|&x| x == n).unwrap_or(0);
                    let p = pos[n.idx()];
                    let u = pos[t[(s + 1) % 3].idx()] - p;
                    let v = pos[t[(s + 2) % 3].idx()] - p;
                    sum += angle(u, v);
                }
                (std::f64::consts::TAU - sum).abs() >= weak_rad
            })
            .collect();

        let mut grow = Grower {
            mesh,
            pos,
            class: &mut class,
            candidate: &candidate,
            dihedral: &dihedral,
            cos_turn: opts.max_turn_deg.to_radians().cos(),
            deg: vec![0u32; n_nodes],
        };
        grow.count_degrees();
        grow.grow_all();
        // Ridge-like chains without a strong seed.
        let mut uf = crate::systems::topology::UnionFind::new(n_nodes);
        for k in 0..ne {
            if ridge[k] && grow.class[k] == EdgeClass::None {
                let [a, b] = mesh.edges[k];
                uf.union(a.0, b.0);
            }
        }
        let mut comp_edges = vec![0u32; n_nodes];
        for k in 0..ne {
            if ridge[k] && grow.class[k] == EdgeClass::None {
                let r = uf.find(mesh.edges[k][0].0);
                comp_edges[r as usize] += 1;
            }
        }
        let mut added = false;
        for k in 0..ne {
            if ridge[k] && grow.class[k] == EdgeClass::None {
                let r = uf.find(mesh.edges[k][0].0);
                if comp_edges[r as usize] as usize >= opts.min_ridge_edges {
                    grow.class[k] = EdgeClass::LStrong;
                    added = true;
                }
            }
        }
        // Cone corners: their ridge-like candidates.
        for &n in &cone_nodes {
            for &k in mesh.edges_of(n) {
                let k = k as usize;
                if ridge[k] && grow.class[k] == EdgeClass::None {
                    grow.class[k] = EdgeClass::LStrong;
                    added = true;
                }
            }
        }
        if added {
            grow.count_degrees();
            grow.grow_all();
        }
        Features {
            class,
            dihedral,
            clues_not_found,
            cone_nodes,
            collapsed: Vec::new(),
            dropped_nodes: Vec::new(),
        }
    }

    /// Counts by class.
    pub fn counts(&self) -> FeatureCounts {
        FeatureCounts::of(&self.class)
    }
}

/// Hysteresis growth of strong chains along candidate edges.
struct Grower<'a> {
    mesh: &'a FacetMesh,
    pos: &'a [DVec3],
    class: &'a mut Vec<EdgeClass>,
    candidate: &'a [bool],
    dihedral: &'a [f64],
    cos_turn: f64,
    /// Number of strong/l-strong/clue edges at each node.
    deg: Vec<u32>,
}

impl Grower<'_> {
    fn seed(c: EdgeClass) -> bool {
        c.is_sharp()
    }

    fn count_degrees(&mut self) {
        self.deg.iter_mut().for_each(|d| *d = 0);
        for (k, c) in self.class.iter().enumerate() {
            if Self::seed(*c) {
                for n in self.mesh.edges[k] {
                    self.deg[n.idx()] += 1;
                }
            }
        }
    }

    /// The sharp edge at a node with exactly one.
    fn only_edge(&self, n: NodeIdx) -> Option<usize> {
        self.mesh
            .edges_of(n)
            .iter()
            .map(|&k| k as usize)
            .find(|&k| Self::seed(self.class[k]))
    }

    fn grow_all(&mut self) {
        for n in 0..self.deg.len() as u32 {
            if self.deg[n as usize] == 1 {
                self.grow_from(NodeIdx(n));
            }
        }
    }

    fn grow_from(&mut self, mut t: NodeIdx) {
        let mut guard = self.mesh.len() + 1;
        while self.deg[t.idx()] == 1 && guard > 0 {
            guard -= 1;
            let Some(k) = self.only_edge(t) else { return };
            let [a, b] = self.mesh.edges[k];
            let other = if a == t { b } else { a };
            let d = (self.pos[t.idx()] - self.pos[other.idx()]).normalize_or_zero();
            let mut best: Option<(f64, f64, usize, NodeIdx)> = None;
            for &j in self.mesh.edges_of(t) {
                let j = j as usize;
                if !self.candidate[j] || self.class[j] != EdgeClass::None {
                    continue;
                }
                let [x, y] = self.mesh.edges[j];
                let far = if x == t { y } else { x };
                let e = (self.pos[far.idx()] - self.pos[t.idx()]).normalize_or_zero();
                let c = d.dot(e);
                if c < self.cos_turn {
                    continue;
                }
                let better = match best {
                    None => true,
                    Some((bc, bd, bj, _)) => {
                        c > bc
                            || (c == bc
                                && (self.dihedral[j] > bd || (self.dihedral[j] == bd && j < bj)))
                    }
                };
                if better {
                    best = Some((c, self.dihedral[j], j, far));
                }
            }
            let Some((_, _, j, far)) = best else { return };
            self.class[j] = EdgeClass::LStrong;
            self.deg[t.idx()] += 1;
            self.deg[far.idx()] += 1;
            if self.deg[far.idx()] != 1 {
                return;
            }
            t = far;
        }
    }
}
