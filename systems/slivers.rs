//! Virtual topology: **sliver strips** of a face collapsed into a neighbour face, before the
//! flattening (remesh stage 5a).
//!
//! Two feature chains can run within a hair of each other. On `lever.stl` a plate face
//! (face 27) lies between a boss wall on one side and a bore wall on the other whose arcs
//! nearly coincide: along 25 mm of the arc the plate is a crescent 0.0025–0.05 wide, made of
//! 121 input facets. Meshed as it is, the crescent forces its boundary spacing down until the
//! chords of its two sides stop crossing, and the triangles across it are still slivers:
//! scaled Jacobian 0.01–0.02, thousands of graded elements on the faces around it, and no
//! quad mesh that meets its bars. An analyst's pre-processor suppresses such a face; this stage
//! does it on the facets.
//!
//! **Sliver facet.** A facet with a side `s` on a dihedral feature edge (`u_strong` or
//! `l_strong`), its other two sides on none (a free side at the end of a strip is allowed),
//! whose opposite corner `v` lies on another dihedral feature edge at a height over `s` below
//! the sliver width `w`: the facet spans two feature chains less than `w` apart (a facet with
//! two dihedral sides is the tip of a corner between them, not a strip). The remesh sets `w`
//! to [`RemeshOptions::sliver_ratio`] × `H` (default [`DEFAULT_SLIVER_RATIO`], 5 %): an element
//! of size `H` across a strip that narrow bends by at most 5 % of its size.
//!
//! **Strip.** Sliver facets joined across non-feature edges are a strip. Its dihedral sides are
//! grouped by the face across them; the face with the longest shared length (of the strip's own
//! part; ties to the lower face id) is the one it joins. Those shared feature edges are dropped
//! (class `None`: the flood fill crosses them), and the strip's non-feature sides to the rest of
//! its own face become `Sliver` edges (a virtual boundary with no feature on it; not `Cut`,
//! whose points are smoothed across both sides as on one smooth surface, which a plate and a
//! strip folded onto a wall are not), so the strip leaves its face and joins the neighbour.
//! What is left of a face once its strips are out: the largest piece stays the face, smaller
//! thin pieces (2A/P below `w`: a facet between two strips) go with the strips, and a face
//! whose strips would cut off a thick piece keeps them. The partition is then built again:
//! loops, corners, virtual edges and cuts follow from the new classes. Frozen, free,
//! non-manifold, part-change, cut and clue edges are never dropped.
//!
//! **What it costs.** The dropped chain is a sharp input feature that the output no longer
//! follows: the new mesh follows the strip's other chain, within `w` of it, and every node is
//! still on the input surface (the strip's facets belong to the joined face and are lifted onto
//! like any other). The report counts strips, facets, dropped feature edges and the widest
//! facet collapsed, so an analyst sees what was suppressed. On the seven shared decks only
//! `lever.stl` has sliver facets (the `slivers__shared_*` snapshots: 5 % of 0.5×, 1× and 2× the
//! median edge).
//!
//! Linear in the facets; deterministic (facets in index order, faces by id).
//!
//! [`RemeshOptions::sliver_ratio`]: crate::systems::remesh::RemeshOptions::sliver_ratio
//! [`DEFAULT_SLIVER_RATIO`]: crate::systems::remesh::DEFAULT_SLIVER_RATIO

// Graph code indexes several parallel arrays by the same edge / facet id.
#![allow(clippy::needless_range_loop)]

use serde::Serialize;

use crate::systems::faces::{NodeMarks, Partition};
use crate::systems::facets::Facets;
use crate::systems::features::{EdgeClass, FacetMesh, Features, HalfEdge};
use crate::view::SurfaceView;

/// What [`collapse_slivers`] did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SliverReport {
    /// The sliver width used (model units; 0: the stage was off).
    pub width: f64,
    /// Strips collapsed into a neighbour face.
    pub strips: usize,
    /// Facets moved with them.
    pub facets: usize,
    /// Dihedral feature edges dropped (the strips' sides along the faces they joined).
    pub features_dropped: usize,
    /// The largest height of a collapsed facet over its feature side (model units).
    pub max_height: f64,
}

#[inline]
fn dihedral(c: EdgeClass) -> bool {
    matches!(c, EdgeClass::UStrong | EdgeClass::LStrong)
}

/// Per facet: its smallest height over a dihedral feature side whose opposite corner lies on
/// another dihedral feature edge, where that height is below `width` (see the module docs);
/// `None` for a facet that is not a sliver.
pub fn sliver_heights(
    facets: &Facets,
    mesh: &FacetMesh,
    features: &Features,
    positions: &[glam::DVec3],
    width: f64,
) -> Vec<Option<f64>> {
    let class = &features.class;
    let on = width.is_finite() && width > 0.0;
    (0..facets.len())
        .map(|f| {
            if !on {
                return None;
            }
            let t = facets.tris[f];
            let sides = mesh.facet_edges[f];
            let mut best: Option<f64> = None;
            for s in 0..3 {
                let k = sides[s] as usize;
                // one dihedral side: a facet with two (the tip of a corner between two chains)
                // is no strip across them
                if !dihedral(class[k])
                    || (1..3).any(|d| dihedral(class[sides[(s + d) % 3] as usize]))
                {
                    continue;
                }
                let (a, b, v) = (t[s], t[(s + 1) % 3], t[(s + 2) % 3]);
                let len = (positions[b.idx()] - positions[a.idx()]).length();
                if len.is_nan() || len <= 0.0 {
                    continue;
                }
                let h = 2.0 * facets.area[f] / len;
                if h.is_nan() || h >= width {
                    continue;
                }
                // (the facet's own sides at `v` are not dihedral: any dihedral edge there is
                // another chain's)
                let on_other = mesh
                    .edges_of(v)
                    .iter()
                    .any(|&e| dihedral(class[e as usize]));
                if on_other && best.is_none_or(|x| h < x) {
                    best = Some(h);
                }
            }
            best
        })
        .collect()
}

/// Collapse the sliver strips of `partition` narrower than `width` into their neighbour faces
/// and build the partition again (see the module docs). `features` loses the dropped edges and
/// gains the strips' `Sliver` ends. The partition is rebuilt only when a strip was collapsed.
#[allow(clippy::too_many_arguments)] // the stage's explicit inputs and outputs, as in `recut`
pub fn collapse_slivers(
    view: &SurfaceView,
    facets: &Facets,
    mesh: &FacetMesh,
    features: &mut Features,
    partition: &mut Partition,
    marks: &NodeMarks,
    opts: &crate::systems::faces::FaceOptions,
    width: f64,
) -> SliverReport {
    let mut report = SliverReport {
        width: width.max(0.0),
        ..Default::default()
    };
    if width.is_nan() || width <= 0.0 {
        return report;
    }
    let pos = &view.positions;
    let heights = sliver_heights(facets, mesh, features, pos, width);
    if heights.iter().all(Option::is_none) {
        return report;
    }
    let part = |f: usize| {
        view.parts
            .get(facets.elem[f].0 as usize)
            .copied()
            .unwrap_or(0)
    };
    let face = &partition.facet_face;
    let nf = facets.len();
    // a face keeps the largest piece (by area) of what is left of it once its slivers are out;
    // smaller pieces that are thin themselves (2A/P below the width: a facet between two strips)
    // go with the strips
    let mut in_strip: Vec<bool> = heights.iter().map(Option::is_some).collect();
    let mut has_sliver = vec![false; partition.faces.len()];
    for f in 0..nf {
        if in_strip[f] {
            has_sliver[face[f] as usize] = true;
        }
    }
    let mut piece = vec![u32::MAX; nf];
    let mut stack: Vec<u32> = Vec::new();
    let mut pieces: Vec<(u32, f64, Vec<u32>, bool)> = Vec::new(); // face, area, facets, thin
    for seed in 0..nf {
        if in_strip[seed] || piece[seed] != u32::MAX {
            continue;
        }
        let fid = face[seed] as usize;
        if !has_sliver[fid] {
            continue;
        }
        piece[seed] = seed as u32;
        stack.push(seed as u32);
        let mut members = Vec::new();
        let mut area = 0.0;
        while let Some(f) = stack.pop() {
            let f = f as usize;
            members.push(f as u32);
            area += facets.area[f];
            for s in 0..3 {
                if features.class[mesh.facet_edges[f][s] as usize].is_feature() {
                    continue;
                }
                if let Some(m) = mesh.mate_of((f * 3 + s) as HalfEdge) {
                    let g = m as usize / 3;
                    if !in_strip[g] && piece[g] == u32::MAX {
                        piece[g] = seed as u32;
                        stack.push(g as u32);
                    }
                }
            }
        }
        // its width 2A/P over its outline (sides to anything but itself)
        let mut perimeter = 0.0;
        for &f in &members {
            let f = f as usize;
            for s in 0..3 {
                let inner = mesh
                    .mate_of((f * 3 + s) as HalfEdge)
                    .is_some_and(|m| piece[m as usize / 3] == seed as u32)
                    && !features.class[mesh.facet_edges[f][s] as usize].is_feature();
                if !inner {
                    let t = facets.tris[f];
                    perimeter += (pos[t[(s + 1) % 3].idx()] - pos[t[s].idx()]).length();
                }
            }
        }
        let thin = perimeter > 0.0 && 2.0 * area / perimeter < width;
        pieces.push((fid as u32, area, members, thin));
    }
    let mut split = vec![false; partition.faces.len()];
    for (i, (fid, area, members, thin)) in pieces.iter().enumerate() {
        let largest = pieces
            .iter()
            .enumerate()
            .filter(|(_, p)| p.0 == *fid)
            .all(|(j, p)| p.1 < *area || (p.1 == *area && j >= i));
        if largest {
            continue;
        }
        if *thin {
            for &f in members {
                in_strip[f as usize] = true;
            }
        } else {
            split[*fid as usize] = true;
        }
    }
    // a face its strips would split into two thick pieces keeps them (the small piece would
    // be a face of its own, a few facets between the strips, meshed with slivers)
    for f in 0..nf {
        if in_strip[f] && split[face[f] as usize] {
            in_strip[f] = false;
        }
    }
    let class = &mut features.class;
    let mut comp = vec![u32::MAX; nf];
    let mut strip: Vec<u32> = Vec::new();
    for seed in 0..nf {
        if !in_strip[seed] || comp[seed] != u32::MAX {
            continue;
        }
        // the strip: sliver facets joined across non-feature sides
        strip.clear();
        comp[seed] = seed as u32;
        strip.push(seed as u32);
        let mut i = 0;
        while i < strip.len() {
            let f = strip[i] as usize;
            i += 1;
            for s in 0..3 {
                let k = mesh.facet_edges[f][s] as usize;
                if class[k].is_feature() {
                    continue;
                }
                if let Some(m) = mesh.mate_of((f * 3 + s) as HalfEdge) {
                    let g = m as usize / 3;
                    if in_strip[g] && comp[g] == u32::MAX {
                        comp[g] = seed as u32;
                        strip.push(g as u32);
                    }
                }
            }
        }
        // the face it joins: the longest dihedral boundary shared with one face
        let own = face[seed];
        let mut shared: Vec<(u32, f64)> = Vec::new();
        for &f in &strip {
            let f = f as usize;
            for s in 0..3 {
                let k = mesh.facet_edges[f][s] as usize;
                if !dihedral(class[k]) {
                    continue;
                }
                let Some(m) = mesh.mate_of((f * 3 + s) as HalfEdge) else {
                    continue;
                };
                let g = m as usize / 3;
                if comp[g] == seed as u32 || part(g) != part(f) || face[g] == own {
                    continue;
                }
                let [a, b] = mesh.edges[k];
                let len = (pos[b.idx()] - pos[a.idx()]).length();
                match shared.iter_mut().find(|(n, _)| *n == face[g]) {
                    Some(x) => x.1 += len,
                    None => shared.push((face[g], len)),
                }
            }
        }
        let Some(&(join, _)) = shared
            .iter()
            .max_by(|x, y| x.1.total_cmp(&y.1).then(y.0.cmp(&x.0)))
        else {
            continue;
        };
        for &f in &strip {
            let f = f as usize;
            for s in 0..3 {
                let k = mesh.facet_edges[f][s] as usize;
                let Some(m) = mesh.mate_of((f * 3 + s) as HalfEdge) else {
                    continue;
                };
                let g = m as usize / 3;
                if comp[g] == seed as u32 {
                    continue;
                }
                if dihedral(class[k]) && face[g] == join {
                    class[k] = EdgeClass::None;
                    report.features_dropped += 1;
                    if features.dropped_nodes.is_empty() {
                        features.dropped_nodes = vec![false; pos.len()];
                    }
                    for n in mesh.edges[k] {
                        features.dropped_nodes[n.idx()] = true;
                    }
                } else if class[k] == EdgeClass::None {
                    class[k] = EdgeClass::Sliver;
                }
            }
            report.max_height = report.max_height.max(heights[f].unwrap_or(0.0));
            if features.collapsed.is_empty() {
                features.collapsed = vec![false; nf];
            }
            features.collapsed[f] = true;
        }
        report.strips += 1;
        report.facets += strip.len();
    }
    if report.strips > 0 {
        let (rounds, scars) = (partition.cut_rounds, partition.scars_pruned);
        *partition = Partition::build(view, facets, mesh, features, marks, opts);
        partition.cut_rounds += rounds;
        partition.scars_pruned += scars;
    }
    report
}
