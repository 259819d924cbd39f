//! The **mesh partitioner** (stages 2–4 in one call): facets → feature edges → virtual faces, the
//! invariant check at the stage boundary, the report (schema `orphan-remesh.partition/1`), the VTK
//! picture and the commit of the result to the ECS world.
//!
//! ```text
//! SurfaceView (patch shells) ──facets──▶ Facets ──FacetMesh──▶ Features ──faces──▶ Partition
//!   + frozen edges / frozen + hard nodes            ▲ clue edges        (cuts, scars, loops, virtual edges)
//! ```
//!
//! The hot arrays ([`Partitioned`]) stay outside the world; [`commit`] spawns the coarse results as
//! entities (feature edges, virtual edges, node loops, virtual faces) for the later stages and for
//! library users who query the world.
//!
//! ## JSON report (`partition --json`, schema `orphan-remesh.partition/1`)
//! - `schema`, `elements`, `nodes`, `facets` ([`FacetReport`]: counts, and the element labels of warped,
//!   zero-area, repeated-node and dropped shells);
//! - `feature_edges`: counts by class (`u_strong`, `l_strong`, `clue`, `free`, `frozen`,
//!   `non_manifold`, `part_change`, `cut`);
//! - `frozen_nodes`, `hard_nodes`, `corners`, `concave_corners`, `virtual_edges`, `interior_edges`,
//!   `scars_pruned`, `cut_rounds`, `cone_nodes`, `clues_not_found` (node-label pairs), `uncut_faces`;
//! - `faces`: one object a face: `id`, `part`, `facets`, `area`, `status` (`disk` / `uncut`),
//!   `loops` (outer first: `nodes`, `length`, `corners`, `concave`), `interior_edges`,
//!   `hard_points`, and with `--members` `elements` (element labels, ascending).
//!
//! Areas and lengths are rounded to 6 significant digits.

// Graph code indexes several parallel arrays by the same edge / node / facet id.
#![allow(clippy::needless_range_loop)]

use std::fmt::Write as _;

use hecs::{Entity, World};
use serde::Serialize;
use smallvec::SmallVec;

use crate::deck::Deck;
use crate::defs::{DefsError, MeshDefinitions};
use crate::io::stl::push_point_line;
use crate::model::PartId;
use crate::systems::faces::{FaceOptions, FaceStatus, NodeMarks, Partition};
use crate::systems::facets::{FacetOptions, FacetReport, Facets};
use crate::systems::features::{
    half_nodes, EdgeClass, FacetMesh, FeatureCounts, FeatureInput, FeatureOptions, Features,
};
use crate::systems::patch::{self, NodeFlags, Patch, PatchError, PatchOptions, PatchReport};
use crate::view::{NodeIdx, SurfaceView};

/// Options of the whole partitioner.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PartitionOptions {
    /// Facet stage.
    pub facets: FacetOptions,
    /// Feature stage (`--feature-angle`).
    pub features: FeatureOptions,
    /// Face stage.
    pub faces: FaceOptions,
}

/// What the partitioner works on: the patch shells and what the patch stage found.
#[derive(Clone, Copy, Debug)]
pub struct PartitionInput<'a> {
    /// The patch shells.
    pub view: &'a SurfaceView,
    /// Frozen patch edges (view indices, `a < b`, sorted).
    pub frozen_edges: &'a [[NodeIdx; 2]],
    /// Frozen node flags per view node (empty = none).
    pub frozen: &'a [bool],
    /// Hard node flags per view node (empty = none).
    pub hard: &'a [bool],
    /// User clue edges (node-label pairs).
    pub clue_edges: &'a [[u64; 2]],
}

impl<'a> PartitionInput<'a> {
    /// A whole view with nothing frozen, hard or clued.
    pub fn whole(view: &'a SurfaceView) -> Self {
        PartitionInput {
            view,
            frozen_edges: &[],
            frozen: &[],
            hard: &[],
            clue_edges: &[],
        }
    }
}

/// Everything the partitioner made (hot arrays).
#[derive(Clone, Debug, Default)]
pub struct Partitioned {
    pub facets: Facets,
    pub mesh: FacetMesh,
    pub features: Features,
    pub partition: Partition,
}

/// Partition `input` into virtual faces. Never fails: what it cannot make a disk is reported
/// ([`FaceStatus::Uncut`]). Debug builds check the stage invariants ([`check`]).
pub fn partition(input: &PartitionInput, opts: &PartitionOptions) -> Partitioned {
    let view = input.view;
    let facets = Facets::build(view, &opts.facets);
    let mut mesh = FacetMesh::build(&facets, view.positions.len());
    mesh.pair_layers(&facets, |f| {
        view.parts
            .get(facets.elem[f].0 as usize)
            .copied()
            .unwrap_or(0)
    });
    let mut features = Features::build(
        view,
        &facets,
        &mesh,
        &FeatureInput {
            frozen_edges: input.frozen_edges,
            clue_edges: input.clue_edges,
        },
        &opts.features,
    );
    let partition = Partition::build(
        view,
        &facets,
        &mesh,
        &mut features,
        &NodeMarks {
            frozen: input.frozen,
            hard: input.hard,
        },
        &opts.faces,
    );
    let p = Partitioned {
        facets,
        mesh,
        features,
        partition,
    };
    #[cfg(debug_assertions)]
    if let Err(e) = check(input, &p) {
        panic!("partition invariant broken (please report this with the input): {e}");
    }
    p
}

/// Cut the listed faces with a plane each and rebuild the faces (for a later stage that cannot
/// handle them, e.g. a flattening that is not injective). Returns the number of cut edges made.
/// Debug builds check the invariants again.
pub fn recut(
    input: &PartitionInput,
    p: &mut Partitioned,
    faces: &[u32],
    opts: &PartitionOptions,
) -> usize {
    let made = crate::systems::faces::recut(
        input.view,
        &p.facets,
        &p.mesh,
        &mut p.features,
        &mut p.partition,
        faces,
        &NodeMarks {
            frozen: input.frozen,
            hard: input.hard,
        },
        &opts.faces,
    );
    #[cfg(debug_assertions)]
    if let Err(e) = check(input, p) {
        panic!("partition invariant broken after a recut (please report this with the input): {e}");
    }
    made
}

/// Collapse the sliver strips narrower than `width` (model units) into their neighbour faces
/// and rebuild the faces ([`crate::systems::slivers`]). Debug builds check the invariants again
/// when the partition changed.
pub fn collapse_slivers(
    input: &PartitionInput,
    p: &mut Partitioned,
    width: f64,
    opts: &PartitionOptions,
) -> crate::systems::slivers::SliverReport {
    let r = crate::systems::slivers::collapse_slivers(
        input.view,
        &p.facets,
        &p.mesh,
        &mut p.features,
        &mut p.partition,
        &NodeMarks {
            frozen: input.frozen,
            hard: input.hard,
        },
        &opts.faces,
        width,
    );
    #[cfg(debug_assertions)]
    if r.strips > 0 {
        if let Err(e) = check(input, p) {
            panic!(
                "partition invariant broken after a sliver collapse (please report this with the input): {e}"
            );
        }
    }
    r
}

/// The stage-boundary invariants: every facet in exactly one face; faces edge-connected; every face
/// boundary edge a feature edge; faces within one part; loops closed and oriented with their
/// facets; frozen and hard nodes on a virtual edge or listed as a hard point of a face.
pub fn check(input: &PartitionInput, p: &Partitioned) -> Result<(), String> {
    let (facets, mesh, part) = (&p.facets, &p.mesh, &p.partition);
    let nf = facets.len();
    if part.facet_face.len() != nf {
        return Err(format!(
            "{} facets but {} face ids",
            nf,
            part.facet_face.len()
        ));
    }
    let mut seen = vec![false; nf];
    for (fid, f) in part.faces.iter().enumerate() {
        for &x in &f.facets {
            let x = x as usize;
            if seen[x] {
                return Err(format!("facet {x} in two faces"));
            }
            seen[x] = true;
            if part.facet_face[x] as usize != fid {
                return Err(format!(
                    "facet {x} listed in face {fid} but mapped elsewhere"
                ));
            }
            let pid = input
                .view
                .parts
                .get(facets.elem[x].0 as usize)
                .copied()
                .unwrap_or(0);
            if pid != f.part {
                return Err(format!("face {fid} mixes part {} and {pid}", f.part));
            }
        }
    }
    if let Some(x) = seen.iter().position(|s| !s) {
        return Err(format!("facet {x} in no face"));
    }
    // edge-connected faces, boundary edges are features
    let mut comp = vec![u32::MAX; nf];
    for (fid, f) in part.faces.iter().enumerate() {
        let mut stack = vec![f.facets[0]];
        comp[f.facets[0] as usize] = fid as u32;
        let mut reached = 1;
        while let Some(x) = stack.pop() {
            for s in 0..3 {
                // across each side to its mate (the same sheet)
                if let Some(h) = mesh.mate_of(x * 3 + s) {
                    let g = h / 3;
                    if part.facet_face[g as usize] as usize == fid && comp[g as usize] == u32::MAX {
                        comp[g as usize] = fid as u32;
                        reached += 1;
                        stack.push(g);
                    }
                }
            }
        }
        if reached != f.facets.len() {
            return Err(format!(
                "face {fid} is not edge-connected ({reached} of {} facets reached)",
                f.facets.len()
            ));
        }
    }
    for k in 0..mesh.len() {
        // a side without a mate, or with its mate in another face, bounds its face
        let bounds = mesh.halves(k).iter().any(|&h| {
            mesh.mate_of(h)
                .is_none_or(|m| part.facet_face[m as usize / 3] != part.facet_face[h as usize / 3])
        });
        if bounds && !p.features.class[k].is_feature() {
            let [a, b] = mesh.edges[k];
            return Err(format!(
                "edge {}-{} bounds a face but is not a feature edge",
                input.view.node_labels[a.idx()],
                input.view.node_labels[b.idx()]
            ));
        }
    }
    // loops closed and oriented
    for (li, l) in part.loops.iter().enumerate() {
        let m = l.nodes.len();
        if m == 0 || l.half.len() != m {
            return Err(format!("loop {li} is empty or malformed"));
        }
        for i in 0..m {
            let h = l.half[i];
            let (a, b) = half_nodes(facets, h);
            let (a, b) = if part.flip[h as usize / 3] {
                (b, a)
            } else {
                (a, b)
            };
            if a != l.nodes[i] || b != l.nodes[(i + 1) % m] {
                return Err(format!(
                    "loop {li} of face {} is not closed or not oriented with its facets at node {}",
                    l.face,
                    input.view.node_labels[l.nodes[i].idx()]
                ));
            }
            if part.facet_face[h as usize / 3] != l.face {
                return Err(format!("loop {li} runs along a facet of another face"));
            }
        }
    }
    // frozen and hard nodes
    let mut on_vedge = vec![false; input.view.positions.len()];
    for v in &part.vedges {
        for n in &v.nodes {
            on_vedge[n.idx()] = true;
        }
    }
    let mut hard_point = vec![false; input.view.positions.len()];
    for f in &part.faces {
        for n in &f.hard_points {
            hard_point[n.idx()] = true;
        }
    }
    for n in 0..input.view.positions.len() {
        let fixed = input.frozen.get(n).copied().unwrap_or(false)
            || input.hard.get(n).copied().unwrap_or(false);
        let used = !mesh.facets_of(NodeIdx(n as u32)).is_empty();
        if fixed && used && !on_vedge[n] && !hard_point[n] {
            return Err(format!(
                "frozen/hard node {} is on no virtual edge and no face lists it",
                input.view.node_labels[n]
            ));
        }
    }
    Ok(())
}

/// Round to 6 significant digits (report values).
fn sig6(x: f64) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    let e = x.abs().log10().floor() as i32;
    let f = 10f64.powi(5 - e);
    (x * f).round() / f
}

/// One loop in the report.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct LoopReport {
    pub nodes: usize,
    pub length: f64,
    pub corners: u32,
    pub concave: u32,
}

/// One face in the report.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct FaceReport {
    pub id: usize,
    pub part: u64,
    pub facets: usize,
    pub area: f64,
    pub status: FaceStatus,
    pub loops: Vec<LoopReport>,
    pub interior_edges: usize,
    pub hard_points: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub elements: Option<Vec<u64>>,
}

/// The partition report (schema `orphan-remesh.partition/1`, see the module docs).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct PartitionReport {
    pub schema: &'static str,
    /// The patch stage's counts (absent when the input was a bare view).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub patch: Option<PatchReport>,
    pub elements: usize,
    pub nodes: usize,
    pub facets: FacetReport,
    pub feature_edges: FeatureCounts,
    pub frozen_nodes: usize,
    pub hard_nodes: usize,
    pub corners: usize,
    pub concave_corners: usize,
    pub virtual_edges: usize,
    pub interior_edges: usize,
    pub scars_pruned: usize,
    pub cut_rounds: usize,
    pub cone_nodes: usize,
    pub clues_not_found: Vec<[u64; 2]>,
    pub uncut_faces: usize,
    pub faces: Vec<FaceReport>,
}

/// The report of a partition; `members` adds each face's element labels.
pub fn report(input: &PartitionInput, p: &Partitioned, members: bool) -> PartitionReport {
    let view = input.view;
    let part = &p.partition;
    let count = |v: &[bool]| {
        (0..view.positions.len())
            .filter(|&n| v.get(n).copied().unwrap_or(false))
            .count()
    };
    let faces: Vec<FaceReport> = part
        .faces
        .iter()
        .enumerate()
        .map(|(id, f)| FaceReport {
            id,
            part: f.part,
            facets: f.facets.len(),
            area: sig6(f.area),
            status: f.status,
            loops: f
                .loops
                .iter()
                .map(|&l| {
                    let l = &part.loops[l as usize];
                    LoopReport {
                        nodes: l.nodes.len(),
                        length: sig6(l.length),
                        corners: l.corners,
                        concave: l.concave,
                    }
                })
                .collect(),
            interior_edges: f.interior_edges.len(),
            hard_points: f.hard_points.len(),
            elements: members.then(|| {
                let mut e: Vec<u64> = f
                    .facets
                    .iter()
                    .map(|&x| view.elem_labels[p.facets.elem[x as usize].0 as usize])
                    .collect();
                e.sort_unstable();
                e.dedup();
                e
            }),
        })
        .collect();
    PartitionReport {
        schema: "orphan-remesh.partition/1",
        patch: None,
        elements: view.elems.len(),
        nodes: view.positions.len(),
        facets: p.facets.report.clone(),
        feature_edges: p.features.counts(),
        frozen_nodes: count(input.frozen),
        hard_nodes: count(input.hard),
        corners: part.corners.len(),
        concave_corners: part.loops.iter().map(|l| l.concave as usize).sum(),
        virtual_edges: part.vedges.len(),
        interior_edges: part.faces.iter().map(|f| f.interior_edges.len()).sum(),
        scars_pruned: part.scars_pruned,
        cut_rounds: part.cut_rounds,
        cone_nodes: p.features.cone_nodes.len(),
        clues_not_found: p.features.clues_not_found.clone(),
        uncut_faces: part
            .faces
            .iter()
            .filter(|f| f.status == FaceStatus::Uncut)
            .count(),
        faces,
    }
}

/// The report as text: totals, then a line a face.
pub fn render_text(r: &PartitionReport) -> String {
    let mut s = String::new();
    let fe = &r.feature_edges;
    let _ = writeln!(
        s,
        "{} shells, {} nodes → {} facets ({} quads split; {} warped, {} zero-area, {} repeated-node, {} dropped)",
        r.elements,
        r.nodes,
        r.facets.facets,
        r.facets.quads_split,
        r.facets.warped.len(),
        r.facets.zero_area.len(),
        r.facets.repeated_nodes.len(),
        r.facets.dropped.len()
    );
    let _ = writeln!(
        s,
        "feature edges: u_strong {} l_strong {} clue {} free {} frozen {} non_manifold {} part_change {} cut {} (total {})",
        fe.u_strong, fe.l_strong, fe.clue, fe.free, fe.frozen, fe.non_manifold, fe.part_change, fe.cut, fe.total()
    );
    let _ = writeln!(
        s,
        "frozen nodes {}, hard nodes {}, corners {} ({} concave), virtual edges {}, interior constraint edges {}, scars pruned {}, cut rounds {}",
        r.frozen_nodes, r.hard_nodes, r.corners, r.concave_corners, r.virtual_edges, r.interior_edges, r.scars_pruned, r.cut_rounds
    );
    if !r.clues_not_found.is_empty() {
        let _ = writeln!(
            s,
            "clue edges not found (not an edge of the patch): {:?}",
            r.clues_not_found
        );
    }
    let _ = writeln!(s, "{} faces ({} not disks):", r.faces.len(), r.uncut_faces);
    for f in &r.faces {
        let _ = write!(
            s,
            "  face {:>4}  part {:>6}  facets {:>7}  area {:>12}  loops",
            f.id, f.part, f.facets, f.area
        );
        for (i, l) in f.loops.iter().enumerate() {
            let _ = write!(
                s,
                "{} {} nodes {} long",
                if i == 0 { " outer" } else { ", hole" },
                l.nodes,
                l.length
            );
        }
        if f.loops.is_empty() {
            s.push_str(" none");
        }
        if f.status == FaceStatus::Uncut {
            s.push_str("  [not a disk: flattening may fail]");
        }
        s.push('\n');
    }
    s
}

/// Legacy VTK of the partition: facets coloured by `FaceId` (cell data; `Part` too) and feature
/// edges as lines with `FeatureClass` (1 u_strong, 2 l_strong, 3 clue, 4 free, 5 frozen,
/// 6 non_manifold, 7 part_change, 8 cut, 9 sliver; -1 on facets, and `FaceId` -1 on lines).
pub fn to_vtk(view: &SurfaceView, p: &Partitioned) -> Vec<u8> {
    use std::io::Write;
    let mut out = Vec::new();
    let nf = p.facets.len();
    let lines: Vec<usize> = (0..p.mesh.len())
        .filter(|&k| p.features.class[k].is_feature())
        .collect();
    let _ = write!(
        out,
        "# vtk DataFile Version 3.0\norphan-remesh partition\nASCII\nDATASET UNSTRUCTURED_GRID\nPOINTS {} double\n",
        view.positions.len()
    );
    for q in &view.positions {
        push_point_line(&mut out, b"", *q);
    }
    let nc = nf + lines.len();
    let _ = writeln!(out, "CELLS {} {}", nc, nf * 4 + lines.len() * 3);
    for t in &p.facets.tris {
        let _ = writeln!(out, "3 {} {} {}", t[0].0, t[1].0, t[2].0);
    }
    for &k in &lines {
        let [a, b] = p.mesh.edges[k];
        let _ = writeln!(out, "2 {} {}", a.0, b.0);
    }
    let _ = writeln!(out, "CELL_TYPES {nc}");
    for _ in 0..nf {
        out.extend_from_slice(b"5\n");
    }
    for _ in &lines {
        out.extend_from_slice(b"3\n");
    }
    let _ = writeln!(
        out,
        "CELL_DATA {nc}\nSCALARS FaceId int 1\nLOOKUP_TABLE default"
    );
    for f in 0..nf {
        let _ = writeln!(out, "{}", p.partition.facet_face[f]);
    }
    for _ in &lines {
        out.extend_from_slice(b"-1\n");
    }
    let _ = writeln!(out, "SCALARS FeatureClass int 1\nLOOKUP_TABLE default");
    for _ in 0..nf {
        out.extend_from_slice(b"-1\n");
    }
    for &k in &lines {
        let _ = writeln!(out, "{}", p.features.class[k] as u8);
    }
    let _ = writeln!(out, "SCALARS Part int 1\nLOOKUP_TABLE default");
    for f in 0..nf {
        let pid = view
            .parts
            .get(p.facets.elem[f].0 as usize)
            .copied()
            .unwrap_or(0);
        let _ = writeln!(out, "{}", pid.min(i32::MAX as u64));
    }
    for _ in &lines {
        out.extend_from_slice(b"-1\n");
    }
    out
}

// ---------------------------------------------------------------------------------------------
// A whole run on a deck

/// Why a partition run on a deck could not start.
#[derive(Debug, thiserror::Error)]
pub enum PartitionError {
    /// The mesh definitions are invalid.
    #[error(transparent)]
    Defs(#[from] DefsError),
    /// The patch selection failed.
    #[error(transparent)]
    Patch(#[from] PatchError),
}

/// The partitioner options a mesh definitions file asks for (the other options at their defaults).
pub fn options_from(defs: &MeshDefinitions) -> PartitionOptions {
    let mut o = PartitionOptions::default();
    o.features.strong_deg = defs.feature_angle;
    o.features.weak_deg = defs.weak_angle;
    o
}

/// Everything a partition run on a deck made.
#[derive(Clone, Debug)]
pub struct PartitionRun {
    /// Stage 1: the patch.
    pub patch: Patch,
    /// Frozen flags per patch-view node.
    pub frozen: Vec<bool>,
    /// Hard flags per patch-view node.
    pub hard: Vec<bool>,
    /// The clue edges used (node labels).
    pub clue_edges: Vec<[u64; 2]>,
    /// Stages 2–4.
    pub result: Partitioned,
    /// What was spawned into the world.
    pub commit: Option<CommitCounts>,
}

impl PartitionRun {
    /// The partitioner input this run used.
    pub fn input(&self) -> PartitionInput<'_> {
        PartitionInput {
            view: &self.patch.view,
            frozen_edges: &self.patch.frozen_edges,
            frozen: &self.frozen,
            hard: &self.hard,
            clue_edges: &self.clue_edges,
        }
    }
    /// The report, with the patch counts.
    pub fn report(&self, members: bool) -> PartitionReport {
        let mut r = report(&self.input(), &self.result, members);
        r.patch = Some(self.patch.report.clone());
        r
    }
}

/// Stages 1–4 on a deck: validate the definitions, select the patch (tags `InPatch`,
/// `FrozenNode`, `HardNode`), partition it and commit the feature edges, virtual edges, node
/// loops and virtual faces to the world. `opts` are the partitioner options (see
/// [`options_from`]).
pub fn run(
    deck: &mut Deck,
    defs: &MeshDefinitions,
    opts: &PartitionOptions,
) -> Result<PartitionRun, PartitionError> {
    defs.validate()?;
    let sel = defs.selection()?;
    let patch = patch::run(
        deck,
        &sel,
        &PatchOptions {
            by_part: defs.by_part,
        },
    )?;
    let frozen: Vec<bool> = patch
        .node_flags
        .iter()
        .map(|f| f.contains(NodeFlags::FROZEN))
        .collect();
    let hard: Vec<bool> = patch
        .node_flags
        .iter()
        .map(|f| f.contains(NodeFlags::HARD))
        .collect();
    let mut run = PartitionRun {
        patch,
        frozen,
        hard,
        clue_edges: defs.clue_edges.clone(),
        result: Partitioned::default(),
        commit: None,
    };
    run.result = partition(&run.input(), opts);
    run.commit = commit(&mut deck.world, &run.patch.view, &run.result);
    Ok(run)
}

// ---------------------------------------------------------------------------------------------
// ECS commit

/// A feature edge entity: two node entities, its class and dihedral angle (degrees).
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureEdge {
    pub nodes: [Entity; 2],
    pub class: EdgeClass,
    pub dihedral_deg: f64,
}

/// A virtual edge entity: a chain of feature edges between corners.
#[derive(Clone, Debug, PartialEq)]
pub struct VirtualEdge {
    /// Node entities in order (closed: first repeated at the end).
    pub nodes: Vec<Entity>,
    pub class: EdgeClass,
    /// Virtual face entities on its sides.
    pub faces: SmallVec<[Entity; 2]>,
    pub closed: bool,
    pub length: f64,
    /// An interior constraint edge (the same face on both sides).
    pub interior: bool,
}

/// A node-loop entity: a closed boundary of one face, the face on its left.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeLoop {
    pub face: Entity,
    pub nodes: Vec<Entity>,
    /// Virtual edge entities along it, `true` when traversed first node → last.
    pub vedges: Vec<(Entity, bool)>,
    pub length: f64,
    pub area: f64,
    pub outer: bool,
}

/// A virtual face entity (Face-on-Mesh).
#[derive(Clone, Debug, PartialEq)]
pub struct VirtualFace {
    pub part: PartId,
    /// Facets as node-entity triples, oriented consistently.
    pub facets: Vec<[Entity; 3]>,
    /// Source shell entities, ascending entity order, no repeats.
    pub elements: Vec<Entity>,
    pub area: f64,
    /// Node-loop entities, outer first.
    pub loops: Vec<Entity>,
    /// Interior constraint virtual edges.
    pub interior: Vec<Entity>,
    /// Frozen or hard nodes on no virtual edge.
    pub hard_points: Vec<Entity>,
    pub status: FaceStatus,
}

/// Counts of what [`commit`] spawned.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct CommitCounts {
    pub feature_edges: usize,
    pub virtual_edges: usize,
    pub node_loops: usize,
    pub virtual_faces: usize,
}

/// Spawn the partition as entities (replacing those of an earlier commit). Needs a view built
/// from the world (`node_entities` / `elem_entities` filled); returns `None` otherwise.
pub fn commit(world: &mut World, view: &SurfaceView, p: &Partitioned) -> Option<CommitCounts> {
    if view.node_entities.len() != view.positions.len()
        || view.elem_entities.len() != view.elems.len()
    {
        return None;
    }
    // Remove an earlier partition.
    let mut old: Vec<Entity> = Vec::new();
    old.extend(
        world
            .query::<(Entity, &FeatureEdge)>()
            .iter()
            .map(|(e, _)| e),
    );
    old.extend(
        world
            .query::<(Entity, &VirtualEdge)>()
            .iter()
            .map(|(e, _)| e),
    );
    old.extend(world.query::<(Entity, &NodeLoop)>().iter().map(|(e, _)| e));
    old.extend(
        world
            .query::<(Entity, &VirtualFace)>()
            .iter()
            .map(|(e, _)| e),
    );
    for e in old {
        let _ = world.despawn(e);
    }
    let ne = |n: NodeIdx| view.node_entities[n.idx()];
    let part = &p.partition;
    let face_e: Vec<Entity> = world.reserve_entities(part.faces.len() as u32).collect();
    let loop_e: Vec<Entity> = world.reserve_entities(part.loops.len() as u32).collect();
    let vedge_e: Vec<Entity> = world.reserve_entities(part.vedges.len() as u32).collect();
    let fe: Vec<FeatureEdge> = (0..p.mesh.len())
        .filter(|&k| p.features.class[k].is_feature())
        .map(|k| {
            let [a, b] = p.mesh.edges[k];
            FeatureEdge {
                nodes: [ne(a), ne(b)],
                class: p.features.class[k],
                dihedral_deg: p.features.dihedral[k],
            }
        })
        .collect();
    let n_fe = fe.len();
    world.spawn_batch(fe.into_iter().map(|f| (f,)));
    for (i, v) in part.vedges.iter().enumerate() {
        let _ = world.insert_one(
            vedge_e[i],
            VirtualEdge {
                nodes: v.nodes.iter().map(|&n| ne(n)).collect(),
                class: v.class,
                faces: v.faces.iter().map(|&f| face_e[f as usize]).collect(),
                closed: v.closed,
                length: v.length,
                interior: v.interior,
            },
        );
    }
    for (i, l) in part.loops.iter().enumerate() {
        let _ = world.insert_one(
            loop_e[i],
            NodeLoop {
                face: face_e[l.face as usize],
                nodes: l.nodes.iter().map(|&n| ne(n)).collect(),
                vedges: l
                    .vedges
                    .iter()
                    .map(|&(v, fwd)| (vedge_e[v as usize], fwd))
                    .collect(),
                length: l.length,
                area: l.area,
                outer: l.outer,
            },
        );
    }
    for (i, f) in part.faces.iter().enumerate() {
        let facets = f
            .facets
            .iter()
            .map(|&x| {
                let t = p.facets.tris[x as usize];
                if part.flip[x as usize] {
                    [ne(t[0]), ne(t[2]), ne(t[1])]
                } else {
                    [ne(t[0]), ne(t[1]), ne(t[2])]
                }
            })
            .collect();
        let mut elements: Vec<Entity> = f
            .facets
            .iter()
            .map(|&x| view.elem_entities[p.facets.elem[x as usize].0 as usize])
            .collect();
        elements.sort_unstable();
        elements.dedup();
        let mut interior: Vec<Entity> = f
            .interior_edges
            .iter()
            .filter_map(|&k| {
                let v = part.edge_vedge[k as usize];
                (v != u32::MAX).then(|| vedge_e[v as usize])
            })
            .collect();
        interior.sort_unstable();
        interior.dedup();
        let _ = world.insert_one(
            face_e[i],
            VirtualFace {
                part: PartId(f.part),
                facets,
                elements,
                area: f.area,
                loops: f.loops.iter().map(|&l| loop_e[l as usize]).collect(),
                interior,
                hard_points: f.hard_points.iter().map(|&n| ne(n)).collect(),
                status: f.status,
            },
        );
    }
    Some(CommitCounts {
        feature_edges: n_fe,
        virtual_edges: part.vedges.len(),
        node_loops: part.loops.len(),
        virtual_faces: part.faces.len(),
    })
}
