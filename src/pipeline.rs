//! The remesh of a deck, end to end (issue 5): the schedule that runs every stage on the patch
//! the mesh definitions select, stitches the result into the deck and reports before/after.
//!
//! ```text
//! deck ─patch, partition (stages 1–4)─▶ remesh_faces (flatten, size field, discretize,
//!      mesh 2D, lift, smooth: systems::remesh) ─▶ per-patch verdict ─▶ assemble ─▶ stitch
//!      ─▶ quality before/after, frozen/hard nodes checked, report (schema orphan-remesh.remesh/1)
//! ```
//!
//! **Failure is per patch.** The selection is one patch, or one patch per part with `by_part`
//! (part boundaries are then frozen, so each part is remeshed on its own). A patch with any face
//! that could not be meshed is left exactly as it was (its elements and nodes untouched) and
//! reported with the faces' reasons; the other patches are remeshed. Each patch is stitched on its
//! own, transactionally: if the stitch refuses a patch's new mesh (a conformity check fails), that
//! patch is left exactly as it was and its status says why, and the other patches are still
//! stitched (patches share only frozen nodes, which every patch keeps). The only thing a run adds
//! to a deck it leaves unchanged is the partition entities (feature edges, faces...: never
//! written).
//!
//! **Guarantees checked after the stitch** (and reported as `frozen_nodes` / `hard_nodes`): every
//! frozen and hard node of a remeshed patch still exists with its label and its coordinates bit
//! for bit.

use std::collections::BTreeMap;
use std::time::Instant;

use glam::DVec3;
use serde::Serialize;

use crate::deck::Deck;
use crate::defs::{ElementKind, MeshDefinitions};
use crate::model::{EntityIndex, NodeLabel, Position};
use crate::quality::{self, QualityReport};
use crate::systems::partition::{self, PartitionRun};
use crate::systems::patch::{NodeFlags, PatchReport};
use crate::systems::quad::QuadOptions;
use crate::systems::remesh::{
    assemble, remesh_faces, FaceOutcome, MeshNode, PatchMesh, RemeshOptions, StageTime,
};
use crate::systems::stitch::{self, NewElem, NewMesh, NewNode, StitchOptions, StitchReport};

use crate::systems::topology::EdgeTable;
use crate::view::SurfaceView;

/// Schema name of [`RemeshReport`].
pub const SCHEMA: &str = "orphan-remesh.remesh/1";

/// Why a remesh could not run at all (per-patch failures are data in the report instead).
#[derive(Debug, thiserror::Error)]
pub enum RemeshError {
    /// The definitions or the selection are wrong.
    #[error(transparent)]
    Partition(#[from] partition::PartitionError),
    /// The patch has no element edges to measure a size from.
    #[error("the patch has no element edges, so no size can be derived from it; give --size")]
    NoSize,
}

/// Kept-node check.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct KeptNodes {
    /// Nodes of the class in the patch.
    pub total: usize,
    /// Of them, still in the deck with label and coordinates bit for bit.
    pub kept: usize,
}

/// One face's outcome.
#[derive(Clone, Debug, Serialize)]
pub struct FaceOutcomeReport {
    /// Face id (in the partition after any recut).
    pub id: usize,
    /// Part id.
    pub part: u64,
    /// Patch (see [`PatchOutcome::name`]).
    pub patch: String,
    /// Original facets.
    pub facets: usize,
    /// `ok`, or why it was not meshed.
    pub status: String,
    /// New triangles.
    pub triangles: usize,
    /// 3D scaled Jacobian min / mean of its new triangles.
    pub sj_min: Option<f64>,
    pub sj_mean: Option<f64>,
    /// New quads (quad modes).
    pub quads: usize,
    /// 3D scaled Jacobian min / mean of its new quads.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub quad_sj_min: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub quad_sj_mean: Option<f64>,
    /// The recombination's counts (quad modes).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recombine: Option<crate::systems::quad::QuadReport>,
}

/// One patch's outcome.
#[derive(Clone, Debug, Serialize)]
pub struct PatchOutcome {
    /// `all` (one patch), or `pid:N` (by part).
    pub name: String,
    /// `remeshed`, or `left as it was: N faces failed`.
    pub status: String,
    /// Faces.
    pub faces: usize,
    /// Faces that failed.
    pub failed_faces: usize,
    /// Old elements.
    pub elements_before: usize,
    /// New elements (0 when left as it was).
    pub elements_after: usize,
}

/// Element and node counts.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Counts {
    /// Shells of the deck before.
    pub deck_shells_before: usize,
    /// Shells of the deck after.
    pub deck_shells_after: usize,
    /// Patch shells before.
    pub patch_elements: usize,
    /// Patch shells replaced.
    pub replaced_elements: usize,
    /// New triangles.
    pub new_triangles: usize,
    /// New quads.
    pub new_quads: usize,
}

/// The stitch of one patch.
#[derive(Clone, Debug, Serialize)]
pub struct PatchStitch {
    /// The patch (see [`PatchOutcome::name`]).
    pub patch: String,
    /// What the stitch did.
    pub report: StitchReport,
}

/// The part of `new` whose elements belong to patch `name` (`elem_group` per element), with its
/// nodes renumbered in first-use order.
fn sub_mesh(new: &NewMesh, elem_group: &[String], name: &str) -> NewMesh {
    let mut map = vec![u32::MAX; new.nodes.len()];
    let mut out = NewMesh::default();
    for (e, g) in new.elems.iter().zip(elem_group) {
        if g != name {
            continue;
        }
        let corners = e
            .corners
            .iter()
            .map(|&k| {
                let k = k as usize;
                if map[k] == u32::MAX {
                    map[k] = out.nodes.len() as u32;
                    out.nodes.push(new.nodes[k]);
                    out.may_coincide
                        .push(new.may_coincide.get(k).copied().unwrap_or(false));
                    out.on_non_manifold_line
                        .push(new.on_non_manifold_line.get(k).copied().unwrap_or(false));
                }
                map[k]
            })
            .collect();
        out.elems.push(NewElem {
            corners,
            template: e.template,
        });
    }
    out
}

/// The report of a remesh run (schema [`SCHEMA`]).
#[derive(Clone, Debug, Serialize)]
pub struct RemeshReport {
    pub schema: &'static str,
    /// `tri`, ...
    pub element: ElementKind,
    /// Target size (model units) and how it was set.
    pub size: f64,
    pub size_from: String,
    /// Median element edge length of the patch before.
    pub median_edge_before: f64,
    /// Size transition factor.
    pub transition: f64,
    /// `remeshed`, `partly remeshed` (some patches left as they were) or `unchanged`.
    pub result: String,
    /// The patch stage's counts.
    pub patch: PatchReport,
    /// Quality of the patch elements before (schema `orphan-remesh.quality/1`).
    pub before: QualityReport,
    /// Quality of the patch after: the new elements and the patches left as they were.
    pub after: QualityReport,
    pub counts: Counts,
    pub frozen_nodes: KeptNodes,
    pub hard_nodes: KeptNodes,
    pub patches: Vec<PatchOutcome>,
    pub faces: Vec<FaceOutcomeReport>,
    /// The stitch's counts, one per patch stitched.
    pub stitch: Vec<PatchStitch>,
    /// Sliver strips (narrower than `sliver_ratio` × size between two feature chains) collapsed
    /// into a neighbour face before the flattening ([`crate::systems::slivers`]): the dihedral
    /// feature edges dropped there are not followed by the new mesh.
    pub slivers: crate::systems::slivers::SliverReport,
    /// Per stage: name, seconds, items.
    pub stages: Vec<StageTime>,
}

/// Remesh options from the definitions and the patch's median edge length.
pub fn options_from(defs: &MeshDefinitions, median: f64) -> RemeshOptions {
    RemeshOptions {
        size: defs.target_size(median),
        transition: defs.transition,
        sliver_ratio: defs.sliver_ratio,
        partition: partition::options_from(defs),
        quad: (defs.element != ElementKind::Tri).then(|| QuadOptions {
            all_quad: defs.element == ElementKind::QuadOnly,
            ..Default::default()
        }),
        discretize: crate::systems::discretize::DiscretizeOptions {
            even_faces: defs.element != ElementKind::Tri,
            match_sides: defs.element != ElementKind::Tri,
            stagger_sides: defs.element == ElementKind::Tri,
            even_doubled: defs.element == ElementKind::QuadOnly,
            ..Default::default()
        },
        ..Default::default()
    }
}

fn median_edge(view: &SurfaceView) -> f64 {
    let t = EdgeTable::build(view);
    let mut l = quality::edge_lengths(view, &t);
    l.retain(|x| x.is_finite() && *x > 0.0);
    if l.is_empty() {
        return f64::NAN;
    }
    // the element a sort would put in the middle, found in linear time
    let mid = l.len() / 2;
    *l.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// Flag the interior points of two different faces that coincide (within 1e-8 of the new
/// nodes' bounding-box diagonal): the two faces lie on each other there (two flanges on their own
/// nodes, meshed alike from a shared edge), as the input's elements did; a seam between faces
/// is made of boundary points, which are never flagged here.
fn overlapping_interior_points(pm: &PatchMesh, may_coincide: &mut [bool]) {
    let pts: Vec<(u32, DVec3)> = pm
        .nodes
        .iter()
        .enumerate()
        .filter(|(i, _)| pm.interior_of.get(*i).is_some_and(|&f| f != u32::MAX))
        .filter_map(|(i, n)| match n {
            MeshNode::New(x) => Some((i as u32, *x)),
            MeshNode::Keep(_) => None,
        })
        .collect();
    let (lo, hi) = pts.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(a, b), (_, x)| (a.min(*x), b.max(*x)),
    );
    let tol = 1e-8 * (hi - lo).length();
    if !(tol > 0.0 && tol.is_finite()) {
        return;
    }
    let xs: Vec<DVec3> = pts.iter().map(|p| p.1).collect();
    for (k, l) in crate::nearby::pairs_within(&xs, tol) {
        let (a, b) = (pts[k as usize].0 as usize, pts[l as usize].0 as usize);
        if pm.interior_of[a] != pm.interior_of[b] {
            may_coincide[a] = true;
            may_coincide[b] = true;
        }
    }
}

/// Remesh the patch of `deck` that `defs` selects (see the module docs). `tune` may adjust the
/// stage options after they are derived from the definitions.
pub fn remesh(
    deck: &mut Deck,
    defs: &MeshDefinitions,
    tune: impl FnOnce(&mut RemeshOptions),
) -> Result<RemeshReport, RemeshError> {
    let mut stages = Vec::new();
    let t = Instant::now();
    let popts = partition::options_from(defs);
    let mut run: PartitionRun = partition::run(deck, defs, &popts)?;
    stages.push(StageTime {
        name: "patch + partition".into(),
        seconds: t.elapsed().as_secs_f64(),
        items: run.patch.view.elems.len(),
    });
    let t = Instant::now();
    let view = run.patch.view.clone();
    let median = median_edge(&view);
    if defs.size.is_none() && !median.is_finite() {
        return Err(RemeshError::NoSize);
    }
    let mut o = options_from(defs, median);
    tune(&mut o);
    let before = quality::evaluate(&view, Some(o.size));
    stages.push(StageTime {
        name: "quality before".into(),
        seconds: t.elapsed().as_secs_f64(),
        items: view.elems.len(),
    });
    let mut p = std::mem::take(&mut run.result);
    let input = run.input();
    let r = remesh_faces(&input, &mut p, &o);
    stages.extend(r.stages.iter().cloned());

    // per-patch verdict
    let t = Instant::now();
    let group = |part: u64| -> String {
        if defs.by_part {
            format!("pid:{part}")
        } else {
            "all".to_string()
        }
    };
    let mut groups: BTreeMap<String, (usize, usize, usize)> = BTreeMap::new(); // faces, failed, elems
    for (f, vf) in p.partition.faces.iter().enumerate() {
        let g = groups.entry(group(vf.part)).or_default();
        g.0 += 1;
        if matches!(r.faces[f], FaceOutcome::Failed(_)) {
            g.1 += 1;
        }
    }
    for &part in &view.parts {
        groups.entry(group(part)).or_default().2 += 1;
    }
    let ok = |name: &str| groups.get(name).is_some_and(|g| g.1 == 0);
    let mut pm = assemble(&p, &r.discretized.edges, &r.faces, |f| {
        ok(&group(p.partition.faces[f].part))
    });
    let doubled = &r.doubled;
    let mut may_coincide = vec![false; pm.nodes.len()];
    for (c, &f) in pm.elems.iter().zip(&pm.face) {
        if doubled[f as usize] {
            for &k in c {
                may_coincide[k as usize] = true;
            }
        }
    }
    overlapping_interior_points(&pm, &mut may_coincide);
    // elements along a frozen edge run it the way the old patch element there did (the outside
    // neighbour's orientation is kept consistent, even where the input's elements are not
    // consistently oriented) and take that element as their template
    {
        let frozen: rustc_hash::FxHashSet<[crate::view::NodeIdx; 2]> =
            run.patch.frozen_edges.iter().copied().collect();
        let mut old_dir: rustc_hash::FxHashMap<
            (crate::view::NodeIdx, crate::view::NodeIdx),
            smallvec::SmallVec<[u32; 2]>,
        > = Default::default();
        for (e, f) in view.elems.iter().enumerate() {
            let c = f.corners();
            for k in 0..c.len() {
                let (u, v) = (c[k], c[(k + 1) % c.len()]);
                if frozen.contains(&[u.min(v), u.max(v)]) {
                    old_dir.entry((u, v)).or_default().push(e as u32);
                }
            }
        }
        for (corners, tmpl) in pm.elems.iter_mut().zip(pm.template.iter_mut()) {
            let part = view.parts[tmpl.0 as usize];
            let keep = |k: u32| match pm.nodes[k as usize] {
                MeshNode::Keep(n) => Some(n),
                MeshNode::New(_) => None,
            };
            let m = corners.len();
            let mut found = None;
            for k in 0..m {
                let (Some(u), Some(v)) = (keep(corners[k]), keep(corners[(k + 1) % m])) else {
                    continue;
                };
                let pick = |list: Option<&smallvec::SmallVec<[u32; 2]>>| {
                    list.and_then(|l| l.iter().copied().find(|&e| view.parts[e as usize] == part))
                };
                if let Some(e) = pick(old_dir.get(&(u, v))) {
                    found = Some((e, false));
                } else if let Some(e) = pick(old_dir.get(&(v, u))) {
                    found = Some((e, true));
                }
                if found.is_some() {
                    break;
                }
            }
            if let Some((e, reverse)) = found {
                *tmpl = crate::view::ElemIdx(e);
                if reverse {
                    corners.reverse();
                }
            }
        }
    }
    let new = NewMesh {
        may_coincide,
        on_non_manifold_line: pm.on_non_manifold_line.clone(),
        nodes: pm
            .nodes
            .iter()
            .map(|n| match *n {
                MeshNode::Keep(i) => NewNode::Keep(view.node_entities[i.idx()]),
                MeshNode::New(x) => NewNode::New(x),
            })
            .collect(),
        elems: pm
            .elems
            .iter()
            .zip(&pm.template)
            .map(|(c, t)| NewElem {
                corners: c.clone(),
                template: view.elem_entities[t.0 as usize],
            })
            .collect(),
    };
    stages.push(StageTime {
        name: "assemble".into(),
        seconds: t.elapsed().as_secs_f64(),
        items: new.elems.len(),
    });
    // one transactional stitch per patch, so a patch the stitch refuses is left as it was and
    // the others are still remeshed (patches share only frozen, kept nodes)
    let elem_group: Vec<String> = pm
        .face
        .iter()
        .map(|&f| group(p.partition.faces[f as usize].part))
        .collect();
    let shells_before = deck.shell_count();
    let t = Instant::now();
    let mut stitch_failed: BTreeMap<String, String> = BTreeMap::new();
    let mut stitched: Vec<PatchStitch> = Vec::new();
    // frozen / hard nodes of each remeshed patch, before: (patch, entity, label, position)
    let mut watch_frozen: Vec<(String, hecs::Entity, u64, DVec3)> = Vec::new();
    let mut watch_hard: Vec<(String, hecs::Entity, u64, DVec3)> = Vec::new();
    for (name, g) in &groups {
        if g.1 > 0 {
            continue;
        }
        let sub = sub_mesh(&new, &elem_group, name);
        if sub.elems.is_empty() {
            continue;
        }
        let old: Vec<hecs::Entity> = (0..view.elems.len())
            .filter(|&e| group(view.parts[e]) == *name)
            .filter_map(|e| view.elem_entities.get(e).copied())
            .collect();
        let mut in_group = vec![false; view.positions.len()];
        for (e, f) in view.elems.iter().enumerate() {
            if group(view.parts[e]) == *name {
                for c in f.corners() {
                    in_group[c.idx()] = true;
                }
            }
        }
        let watch = |flag: NodeFlags| -> Vec<(String, hecs::Entity, u64, DVec3)> {
            run.patch
                .node_flags
                .iter()
                .enumerate()
                .filter(|(i, f)| f.contains(flag) && in_group[*i])
                .map(|(i, _)| {
                    (
                        name.clone(),
                        view.node_entities[i],
                        view.node_labels[i],
                        view.positions[i],
                    )
                })
                .collect()
        };
        let (wf, wh) = (watch(NodeFlags::FROZEN), watch(NodeFlags::HARD));
        match stitch::stitch(
            deck,
            &old,
            &sub,
            &StitchOptions {
                node_label_start: defs.node_label_start,
                elem_label_start: defs.element_label_start,
                // inputs whose elements are not consistently oriented leave a few elements whose
                // two orientation clues (template normal, frozen-edge direction) disagree:
                // counted in the report (`stitch.checks`), not refused
                reject_flipped: false,
                ..Default::default()
            },
        ) {
            Ok(rep) => {
                stitched.push(PatchStitch {
                    patch: name.clone(),
                    report: rep,
                });
                watch_frozen.extend(wf);
                watch_hard.extend(wh);
            }
            Err(e) => {
                stitch_failed.insert(name.clone(), e.to_string());
            }
        }
    }
    stages.push(StageTime {
        name: "stitch".into(),
        seconds: t.elapsed().as_secs_f64(),
        items: new.elems.len(),
    });
    let done = |name: &str| ok(name) && !stitch_failed.contains_key(name);
    let still = |w: &[(String, hecs::Entity, u64, DVec3)]| KeptNodes {
        total: w.len(),
        kept: w
            .iter()
            .filter(|(_, e, l, x)| {
                deck.world.get::<&NodeLabel>(*e).is_ok_and(|n| n.0 == *l)
                    && deck.world.get::<&Position>(*e).is_ok_and(|p| {
                        p.0.x.to_bits() == x.x.to_bits()
                            && p.0.y.to_bits() == x.y.to_bits()
                            && p.0.z.to_bits() == x.z.to_bits()
                    })
            })
            .count(),
    };
    // a node on the boundary of two patches is watched by both: count it once
    for w in [&mut watch_frozen, &mut watch_hard] {
        w.sort_by_key(|x| x.2);
        w.dedup_by_key(|x| x.2);
    }
    let frozen_nodes = still(&watch_frozen);
    let hard_nodes = still(&watch_hard);

    // quality after: the new elements and the patches left as they were
    let t = Instant::now();
    let mut keep = EntityIndex::default();
    (0..view.elems.len())
        .filter(|&e| !done(&group(view.parts[e])))
        .filter_map(|e| view.elem_entities.get(e).copied())
        .chain(
            stitched
                .iter()
                .filter_map(|s| s.report.elem_labels.as_ref())
                .flat_map(|r| {
                    (r.first..=r.last).filter_map(|l| deck.model.elements.get(&l).copied())
                }),
        )
        .for_each(|e| {
            keep.push(e);
        });
    let after_view = SurfaceView::build(deck, |e| keep.get(e).is_some());
    let after = quality::evaluate(&after_view, Some(o.size));
    stages.push(StageTime {
        name: "quality after".into(),
        seconds: t.elapsed().as_secs_f64(),
        items: after_view.elems.len(),
    });

    let faces: Vec<FaceOutcomeReport> = p
        .partition
        .faces
        .iter()
        .enumerate()
        .map(|(f, vf)| {
            let g = group(vf.part);
            let (status, tris, sj) = match &r.faces[f] {
                FaceOutcome::Failed(e) => (e.clone(), 0, None),
                FaceOutcome::Meshed(m) if done(&g) => (
                    "ok".to_string(),
                    m.tris.len(),
                    Some((m.report.scaled_jacobian.min, m.report.scaled_jacobian.mean)),
                ),
                FaceOutcome::Meshed(_) => match stitch_failed.get(&g) {
                    Some(e) => (
                        format!("meshed, but the stitch refused its patch: {e}"),
                        0,
                        None,
                    ),
                    None => (
                        "meshed, but left as it was: another face of its patch failed".to_string(),
                        0,
                        None,
                    ),
                },
            };
            // quads and their counts only for a face whose new mesh is in the deck
            let quads = r.faces[f].mesh().filter(|_| status == "ok");
            let qs = quads
                .filter(|m| !m.quads.is_empty())
                .map(|m| m.report.quad_scaled_jacobian);
            FaceOutcomeReport {
                id: f,
                part: vf.part,
                patch: g,
                facets: vf.facets.len(),
                status,
                triangles: tris,
                sj_min: sj.map(|s| s.0),
                sj_mean: sj.map(|s| s.1),
                quads: quads.map_or(0, |m| m.quads.len()),
                quad_sj_min: qs.map(|s| s.min),
                quad_sj_mean: qs.map(|s| s.mean),
                recombine: quads.and_then(|m| m.report.quad.clone()),
            }
        })
        .collect();
    let mut new_per_group: BTreeMap<String, usize> = BTreeMap::new();
    for &f in &pm.face {
        *new_per_group
            .entry(group(p.partition.faces[f as usize].part))
            .or_default() += 1;
    }
    let patches: Vec<PatchOutcome> = groups
        .iter()
        .map(|(name, &(nf, failed, elems))| PatchOutcome {
            name: name.clone(),
            status: if failed > 0 {
                format!("left as it was: {failed} of {nf} faces failed")
            } else if let Some(e) = stitch_failed.get(name) {
                format!("left as it was: the stitch refused it: {e}")
            } else {
                "remeshed".into()
            },
            faces: nf,
            failed_faces: failed,
            elements_before: elems,
            elements_after: if done(name) {
                new_per_group.get(name).copied().unwrap_or(0)
            } else {
                elems
            },
        })
        .collect();
    let n_ok = patches.iter().filter(|p| p.status == "remeshed").count();
    let result = if n_ok == patches.len() {
        "remeshed"
    } else if n_ok == 0 {
        "unchanged"
    } else {
        "partly remeshed"
    };
    let counts = Counts {
        deck_shells_before: shells_before,
        deck_shells_after: deck.shell_count(),
        patch_elements: view.elems.len(),
        replaced_elements: stitched.iter().map(|s| s.report.old_elements_deleted).sum(),
        new_triangles: stitched.iter().map(|s| s.report.new_elements.tria).sum(),
        new_quads: stitched.iter().map(|s| s.report.new_elements.quad).sum(),
    };
    Ok(RemeshReport {
        schema: SCHEMA,
        element: defs.element,
        size: o.size,
        size_from: match (defs.size, defs.size_factor) {
            (Some(_), _) => "size".into(),
            (None, f) => format!(
                "size_factor {} × median edge length",
                f.unwrap_or(crate::defs::DEFAULT_SIZE_FACTOR)
            ),
        },
        median_edge_before: median,
        transition: o.transition,
        result: result.into(),
        patch: run.patch.report.clone(),
        before,
        after,
        counts,
        frozen_nodes,
        hard_nodes,
        patches,
        faces,
        stitch: stitched,
        slivers: r.slivers.clone(),
        stages,
    })
}

/// The text the `remesh` command prints: before/after quality side by side, counts, kept nodes,
/// patches, failed faces.
pub fn render_text(r: &RemeshReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "remesh: {} at size {:.4} ({}; median edge before {:.4}), transition {}",
        r.element, r.size, r.size_from, r.median_edge_before, r.transition
    );
    let _ = writeln!(s, "result: {}", r.result);
    let c = &r.counts;
    let _ = writeln!(
        s,
        "elements: patch {} → {} new ({} triangles, {} quads); deck {} → {}",
        c.patch_elements,
        c.new_triangles + c.new_quads,
        c.new_triangles,
        c.new_quads,
        c.deck_shells_before,
        c.deck_shells_after
    );
    let _ = writeln!(
        s,
        "frozen nodes kept: {} / {}; hard nodes kept: {} / {}",
        r.frozen_nodes.kept, r.frozen_nodes.total, r.hard_nodes.kept, r.hard_nodes.total
    );
    let _ = writeln!(s, "\nquality            before        after");
    let row = |s: &mut String, name: &str, a: Option<f64>, b: Option<f64>| {
        let f = |x: Option<f64>| {
            x.map_or("-".to_string(), |x| {
                if name == "elements" || name == "triangles" || name == "quads" {
                    format!("{x:.0}")
                } else {
                    format!("{x:.3}")
                }
            })
        };
        let _ = writeln!(s, "{name:<16} {:>10} {:>12}", f(a), f(b));
    };
    type Get = fn(&QualityReport) -> Option<f64>;
    let rows: [(&str, Get); 12] = [
        ("elements", |q| Some(q.elements as f64)),
        ("triangles", |q| {
            Some(q.tria.as_ref().map_or(0, |t| t.count) as f64)
        }),
        ("quads", |q| {
            Some(q.quad.as_ref().map_or(0, |t| t.count) as f64)
        }),
        ("SJ min", |q| q.scaled_jacobian_all.as_ref().map(|x| x.min)),
        ("SJ mean", |q| {
            q.scaled_jacobian_all.as_ref().map(|x| x.mean)
        }),
        ("SJ < 0.3 (frac)", |q| {
            q.scaled_jacobian_all
                .as_ref()
                .and_then(|x| x.get("frac_below_0.3"))
        }),
        ("tri min angle", |q| {
            q.tria.as_ref()?.min_angle_deg.as_ref().map(|x| x.min)
        }),
        ("tri max angle", |q| {
            q.tria.as_ref()?.max_angle_deg.as_ref().map(|x| x.max)
        }),
        ("tri aspect max", |q| {
            q.tria.as_ref()?.aspect_ratio.as_ref().map(|x| x.max)
        }),
        ("edge min", |q| q.edge_length.as_ref().map(|e| e.stats.min)),
        ("edge mean / H", |q| {
            q.edge_length.as_ref()?.rel.as_ref().map(|r| r.mean)
        }),
        ("edge max", |q| q.edge_length.as_ref().map(|e| e.stats.max)),
    ];
    for (name, get) in rows {
        row(&mut s, name, get(&r.before), get(&r.after));
    }
    let sl = &r.slivers;
    if sl.strips > 0 {
        let _ = writeln!(
            s,
            "sliver strips collapsed: {} ({} facets, up to {:.3e} wide, under {:.3e}); {} feature edges dropped there",
            sl.strips, sl.facets, sl.max_height, sl.width, sl.features_dropped
        );
    }
    let _ = writeln!(s, "\npatches:");
    for p in &r.patches {
        let _ = writeln!(
            s,
            "  {:<12} {:>5} faces  {:>7} → {:>7} elements  {}",
            p.name, p.faces, p.elements_before, p.elements_after, p.status
        );
    }
    let failed: Vec<&FaceOutcomeReport> = r.faces.iter().filter(|f| f.status != "ok").collect();
    if !failed.is_empty() {
        let _ = writeln!(s, "\nfaces not remeshed:");
        for f in failed.iter().take(50) {
            let _ = writeln!(
                s,
                "  face {} (part {}, {} facets): {}",
                f.id, f.part, f.facets, f.status
            );
        }
        if failed.len() > 50 {
            let _ = writeln!(s, "  ... and {} more (see --report)", failed.len() - 50);
        }
    }
    s
}
