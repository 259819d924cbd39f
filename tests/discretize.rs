//! Issue 5 system 1: virtual edges discretized at a size field (frozen edges kept bit for bit,
//! shared edges once, corners and hard nodes kept, new points on the polyline, graded spacing)
//! and each face's 2D boundary (loops simple in UV, shared points across faces), on the
//! generated shapes and a real fixture, with snapshots.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;

use glam::DVec3;
use orphan_remesh::systems::discretize::{
    discretize, discretize_faces, face_boundary, summary, DiscretizeError, DiscretizeOptions,
    EdgeDiscretization, EdgePoint, FaceBoundary2d, PointRef, KEEP_NODES,
};
use orphan_remesh::systems::domains::{flatten_patch, Domains};
use orphan_remesh::systems::features::EdgeClass;
use orphan_remesh::systems::flatten::{FaceUv, FlattenOptions};
use orphan_remesh::systems::partition::{partition, PartitionInput, PartitionOptions, Partitioned};
use orphan_remesh::systems::patch::{select, NodeFlags, PatchOptions, PatchSelection};
use orphan_remesh::view::{NodeIdx, SurfaceView};

/// A patch with its flags, partition and domains.
struct Case {
    view: SurfaceView,
    frozen_edges: Vec<[NodeIdx; 2]>,
    frozen: Vec<bool>,
    hard: Vec<bool>,
    p: Partitioned,
    d: Domains,
}

impl Case {
    fn input(&self) -> PartitionInput<'_> {
        PartitionInput {
            view: &self.view,
            frozen_edges: &self.frozen_edges,
            frozen: &self.frozen,
            hard: &self.hard,
            clue_edges: &[],
        }
    }
    fn new(
        view: SurfaceView,
        frozen_edges: Vec<[NodeIdx; 2]>,
        frozen: Vec<bool>,
        hard: Vec<bool>,
    ) -> Case {
        let mut c = Case {
            view,
            frozen_edges,
            frozen,
            hard,
            p: Partitioned::default(),
            d: Domains::default(),
        };
        let po = PartitionOptions::default();
        let input = PartitionInput {
            view: &c.view,
            frozen_edges: &c.frozen_edges,
            frozen: &c.frozen,
            hard: &c.hard,
            clue_edges: &[],
        };
        let mut p = partition(&input, &po);
        let d = flatten_patch(&input, &mut p, &po, &FlattenOptions::default());
        c.p = p;
        c.d = d;
        c
    }
    fn whole(view: SurfaceView) -> Case {
        Case::new(view, Vec::new(), Vec::new(), Vec::new())
    }
    fn edges(&self, size: &dyn Fn(DVec3) -> f64) -> Vec<EdgeDiscretization> {
        discretize(&self.input(), &self.p, size, &DiscretizeOptions::default())
    }
    /// Boundaries of every face whose flattening is injective.
    fn boundaries(&self, edges: &[EdgeDiscretization]) -> Vec<Option<FaceBoundary2d>> {
        (0..self.p.partition.faces.len())
            .map(|f| {
                let uv = &self.d.faces[f];
                uv.report.injective.then(|| {
                    face_boundary(f, &self.p, uv, edges).unwrap_or_else(|e| panic!("face {f}: {e}"))
                })
            })
            .collect()
    }
}

/// The real fixture with a `pid:` patch (frozen edges where it meets the other parts, hard nodes
/// from the deck's references).
fn fixture_patch(sel: &str) -> Case {
    let deck = orphan_remesh::io::read(&common::fixture("real/W1000BOstat.dat"))
        .unwrap_or_else(|e| panic!("{e}"));
    let all = SurfaceView::of_deck(&deck);
    let refs = &deck.model.referenced_nodes;
    let sel: PatchSelection = sel.parse().unwrap();
    let patch = select(&all, |l| refs.contains(&l), &sel, &PatchOptions::default())
        .unwrap_or_else(|e| panic!("{e}"));
    let frozen = patch
        .node_flags
        .iter()
        .map(|f| f.contains(NodeFlags::FROZEN))
        .collect();
    let hard = patch
        .node_flags
        .iter()
        .map(|f| f.contains(NodeFlags::HARD))
        .collect();
    Case::new(patch.view, patch.frozen_edges, frozen, hard)
}

fn fixture_whole() -> Case {
    let deck = orphan_remesh::io::read(&common::fixture("real/W1000BOstat.dat"))
        .unwrap_or_else(|e| panic!("{e}"));
    Case::whole(SurfaceView::of_deck(&deck))
}

fn shape(name: &str) -> Case {
    let s = orphan_remesh::shapes::all()
        .into_iter()
        .find(|s| s.name == name)
        .unwrap_or_else(|| panic!("no shape {name}"));
    Case::whole(s.view)
}

fn diag(view: &SurfaceView) -> f64 {
    let (mut lo, mut hi) = (DVec3::splat(f64::MAX), DVec3::splat(f64::MIN));
    for p in &view.positions {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    (hi - lo).length()
}

fn closes(c: &Case, ve: usize) -> bool {
    let v = &c.p.partition.vedges[ve];
    v.nodes.first() == v.nodes.last()
}

#[test]
fn frozen_edges_keep_exactly_their_original_nodes_bit_for_bit() {
    let c = fixture_patch("pid:12");
    let edges = c.edges(&|_| 3.0);
    let frozen: Vec<usize> = (0..c.p.partition.vedges.len())
        .filter(|&i| c.p.partition.vedges[i].class == EdgeClass::Frozen)
        .collect();
    assert!(!frozen.is_empty(), "pid:12 has frozen virtual edges");
    for &i in &frozen {
        let v = &c.p.partition.vedges[i];
        let d = &edges[i];
        let m = if closes(&c, i) {
            v.nodes.len() - 1
        } else {
            v.nodes.len()
        };
        let want: Vec<EdgePoint> = v.nodes[..m].iter().map(|&n| EdgePoint::Node(n)).collect();
        assert_eq!(d.points, want, "frozen vedge {i}");
        for (n, q) in v.nodes[..m].iter().zip(&d.pos) {
            assert_eq!(
                c.view.positions[n.idx()].to_array().map(f64::to_bits),
                q.to_array().map(f64::to_bits),
                "frozen vedge {i}, node {n:?}"
            );
            assert!(c.frozen[n.idx()]);
        }
    }
    // and the size field asks for other spacings: the free edges were resampled
    let s = summary(&c.p, &edges);
    assert!(s.new_points > 0, "{s:?}");
    // every hard node of the deck stays: a node of an edge, or a hard point of its face
    let mut kept: BTreeSet<NodeIdx> = BTreeSet::new();
    for d in &edges {
        for p in &d.points {
            if let EdgePoint::Node(n) = p {
                kept.insert(*n);
            }
        }
    }
    for b in c.boundaries(&edges).iter().flatten() {
        for &h in &b.hard_points {
            if let PointRef::Node(n) = b.refs[h as usize] {
                kept.insert(n);
            }
        }
    }
    let hard: Vec<NodeIdx> = (0..c.hard.len() as u32)
        .map(NodeIdx)
        .filter(|n| c.hard[n.idx()])
        .collect();
    assert!(!hard.is_empty());
    for n in &hard {
        assert!(kept.contains(n), "hard node {n:?} lost");
    }
}

#[test]
fn an_edge_shared_by_two_faces_gives_both_faces_the_same_points() {
    for c in [shape("box_with_rib"), shape("hat_section"), fixture_whole()] {
        let edges = c.edges(&|_| 4.0);
        let bs = c.boundaries(&edges);
        let mut shared = 0;
        for (ve, v) in c.p.partition.vedges.iter().enumerate() {
            if v.faces.len() != 2 || v.interior {
                continue;
            }
            let (Some(a), Some(b)) = (&bs[v.faces[0] as usize], &bs[v.faces[1] as usize]) else {
                continue;
            };
            let of = |fb: &FaceBoundary2d| -> BTreeSet<PointRef> {
                fb.refs
                    .iter()
                    .copied()
                    .filter(
                        |r| matches!(r, PointRef::EdgePoint { vedge, .. } if *vedge == ve as u32),
                    )
                    .collect()
            };
            let want: BTreeSet<PointRef> = edges[ve]
                .points
                .iter()
                .enumerate()
                .filter(|(_, p)| matches!(p, EdgePoint::OnEdge { .. }))
                .map(|(i, _)| PointRef::EdgePoint {
                    vedge: ve as u32,
                    index: i as u32,
                })
                .collect();
            assert_eq!(of(a), want, "vedge {ve} in face {}", v.faces[0]);
            assert_eq!(of(b), want, "vedge {ve} in face {}", v.faces[1]);
            // and the kept nodes of the edge are in both
            for p in &edges[ve].points {
                if let EdgePoint::Node(n) = p {
                    assert!(a.refs.contains(&PointRef::Node(*n)));
                    assert!(b.refs.contains(&PointRef::Node(*n)));
                }
            }
            shared += 1;
        }
        assert!(shared > 3, "only {shared} shared edges checked");
    }
}

#[test]
fn the_point_count_is_the_length_over_the_size() {
    for (name, h) in [
        ("plate_with_holes", 7.0),
        ("box_with_rib", 3.0),
        ("tube", 9.0),
    ] {
        let c = shape(name);
        let edges = c.edges(&|_| h);
        let mut checked = 0;
        for (i, v) in c.p.partition.vedges.iter().enumerate() {
            if v.class == EdgeClass::Frozen || !v.fixed.is_empty() {
                continue;
            }
            let n = edges[i].segments(closes(&c, i)) as f64;
            let want = (v.length / h).round().max(1.0);
            let min = if closes(&c, i) { 3.0 } else { 1.0 };
            assert!(
                n == want.max(min) || (n - v.length / h).abs() <= 1.0,
                "{name} vedge {i}: {n} segments for length {} at size {h}",
                v.length
            );
            checked += 1;
        }
        assert!(checked > 0, "{name}");
        // the whole: total segments ≈ total length / h
        let total: f64 = (0..edges.len())
            .map(|i| edges[i].segments(closes(&c, i)) as f64)
            .sum();
        let len: f64 = c.p.partition.vedges.iter().map(|v| v.length).sum();
        assert!(
            (total - len / h).abs() <= 0.1 * len / h + edges.len() as f64,
            "{name}: {total} segments for {len} / {h}"
        );
    }
}

#[test]
fn every_new_point_lies_on_the_original_polyline() {
    for c in [
        shape("door_panel"),
        shape("l_bracket_fillet"),
        fixture_whole(),
    ] {
        let edges = c.edges(&|x| 2.0 + 0.01 * x.x.abs());
        let tol = 1e-12 * diag(&c.view);
        let mut new = 0;
        for (i, d) in edges.iter().enumerate() {
            let v = &c.p.partition.vedges[i];
            assert_eq!(d.points.len(), d.pos.len());
            assert!(d.error.is_none(), "{:?}", d.error);
            for (pt, q) in d.points.iter().zip(&d.pos) {
                match *pt {
                    EdgePoint::Node(n) => {
                        assert_eq!(*q, c.view.positions[n.idx()]);
                        assert!(v.nodes.contains(&n));
                    }
                    EdgePoint::OnEdge { edge, t } => {
                        assert!(
                            v.edges.contains(&edge),
                            "vedge {i}: edge {edge} not its own"
                        );
                        assert!((0.0..=1.0).contains(&t), "t = {t}");
                        let [a, b] = c.p.mesh.edges[edge as usize];
                        let (a, b) = (c.view.positions[a.idx()], c.view.positions[b.idx()]);
                        let ab = b - a;
                        let s = ((*q - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
                        let dist = (a + ab * s - *q).length();
                        assert!(dist <= tol, "vedge {i}: {dist} off its mesh edge");
                        new += 1;
                    }
                }
            }
        }
        assert!(new > 0);
    }
}

#[test]
fn corners_and_hard_nodes_inside_edges_stay_nodes() {
    let s = orphan_remesh::shapes::all()
        .into_iter()
        .find(|s| s.name == "hat_section")
        .unwrap();
    // first a run to find nodes inside virtual edges, then mark every third of them hard
    let probe = Case::whole(s.view.clone());
    let mut hard = vec![false; s.view.positions.len()];
    let mut marked = 0;
    for v in &probe.p.partition.vedges {
        for n in v.nodes[1..v.nodes.len() - 1].iter().step_by(3) {
            hard[n.idx()] = true;
            marked += 1;
        }
    }
    assert!(marked > 5);
    let c = Case::new(s.view, Vec::new(), Vec::new(), hard.clone());
    // a coarse size: without the hard nodes the edges would keep only their corners
    let edges = c.edges(&|_| 1000.0);
    let mut kept_inside = 0;
    for (i, v) in c.p.partition.vedges.iter().enumerate() {
        let d = &edges[i];
        assert_eq!(
            d.points.first(),
            Some(&EdgePoint::Node(v.nodes[0])),
            "corner of {i}"
        );
        if !closes(&c, i) {
            assert_eq!(
                d.points.last(),
                Some(&EdgePoint::Node(*v.nodes.last().unwrap())),
                "end corner of {i}"
            );
        }
        for n in &v.fixed {
            assert!(d.points.contains(&EdgePoint::Node(*n)), "hard {n:?} on {i}");
            kept_inside += 1;
        }
        for n in &v.nodes[1..v.nodes.len() - 1] {
            if hard[n.idx()] {
                assert!(d.points.contains(&EdgePoint::Node(*n)));
            }
        }
    }
    assert!(kept_inside > 5, "{kept_inside}");
    // every corner of the partition is a node of some edge's points
    let nodes: BTreeSet<NodeIdx> = edges
        .iter()
        .flat_map(|d| d.points.iter())
        .filter_map(|p| match p {
            EdgePoint::Node(n) => Some(*n),
            _ => None,
        })
        .collect();
    for k in &c.p.partition.corners {
        assert!(nodes.contains(k), "corner {k:?}");
    }
}

#[test]
fn a_graded_size_field_gives_graded_spacing() {
    let c = shape("plate_with_holes");
    // size ∝ x (plus a floor): the plate runs x 0..200
    let size = |x: DVec3| 1.0 + 0.05 * x.x;
    let edges = c.edges(&size);
    // the straight bottom edge y = 0 from x = 0 to 200 (or its pieces)
    let mut checked = 0;
    for (i, d) in edges.iter().enumerate() {
        let on_bottom = d.pos.iter().all(|p| p.y.abs() < 1e-9);
        if !on_bottom || d.pos.len() < 6 {
            continue;
        }
        let mut pts = d.pos.clone();
        pts.sort_by(|a, b| a.x.total_cmp(&b.x));
        let gaps: Vec<(f64, f64)> = pts
            .windows(2)
            .map(|w| ((w[1] - w[0]).length(), size((w[0] + w[1]) / 2.0)))
            .collect();
        // spacing grows with x, and follows the size within 20%
        for w in gaps.windows(2) {
            assert!(w[1].0 > w[0].0 * 0.98, "vedge {i}: spacing {:?}", gaps);
        }
        for (g, s) in &gaps[..gaps.len() - 1] {
            assert!((g / s - 1.0).abs() < 0.2, "vedge {i}: gap {g} at size {s}");
        }
        assert!(gaps.last().unwrap().0 > 3.0 * gaps[0].0);
        checked += 1;
    }
    assert!(checked >= 1);
}

#[test]
fn the_loops_of_every_face_are_simple_in_uv_and_the_outer_runs_counterclockwise() {
    let mut cases: Vec<(String, Case)> = orphan_remesh::shapes::all()
        .into_iter()
        .map(|s| (s.name.to_string(), Case::whole(s.view)))
        .collect();
    cases.push(("W1000BOstat".into(), fixture_whole()));
    cases.push(("W1000BOstat pid:12".into(), fixture_patch("pid:12")));
    for (name, c) in &cases {
        for h in [2.0, 6.0, 25.0] {
            let edges = c.edges(&|_| h);
            let bs = c.boundaries(&edges);
            let mut faces = 0;
            for (f, b) in bs.iter().enumerate() {
                let Some(b) = b else { continue };
                faces += 1;
                assert_eq!(b.loops.len(), c.p.partition.faces[f].loops.len());
                let area = |ring: &[u32]| -> f64 {
                    (0..ring.len())
                        .map(|i| {
                            let (p, q) = (
                                b.points[ring[i] as usize],
                                b.points[ring[(i + 1) % ring.len()] as usize],
                            );
                            p.perp_dot(q)
                        })
                        .sum::<f64>()
                        / 2.0
                };
                assert!(
                    area(&b.loops[0]) > 0.0,
                    "{name} face {f}: outer loop clockwise"
                );
                for ring in &b.loops[1..] {
                    assert!(
                        area(ring) < 0.0,
                        "{name} face {f}: a hole counter-clockwise"
                    );
                }
            }
            assert!(faces > 0, "{name}");
        }
    }
}

#[test]
fn a_folded_loop_is_an_error_naming_the_face_and_the_loop() {
    let c = shape("plate_with_holes");
    let edges = c.edges(&|_| 5.0);
    let f = 0;
    let mut uv: FaceUv = c.d.faces[f].clone();
    // swap the UV of two nodes far apart on the outer loop: the loop becomes a bow tie
    let l = &c.p.partition.loops[c.p.partition.faces[f].loops[0] as usize];
    let (a, b) = (l.nodes[1], l.nodes[l.nodes.len() / 2]);
    let ia: Vec<usize> = (0..uv.nodes.len()).filter(|&i| uv.nodes[i] == a).collect();
    let ib: Vec<usize> = (0..uv.nodes.len()).filter(|&i| uv.nodes[i] == b).collect();
    let (ua, ub) = (uv.uv[ia[0]], uv.uv[ib[0]]);
    for i in ia {
        uv.uv[i] = ub;
    }
    for i in ib {
        uv.uv[i] = ua;
    }
    match face_boundary(f, &c.p, &uv, &edges) {
        Err(DiscretizeError::LoopNotSimple { face, loop_id, .. })
        | Err(DiscretizeError::LoopsCross {
            face, a: loop_id, ..
        }) => {
            assert_eq!(face, f);
            assert!(c.p.partition.faces[f].loops.contains(&loop_id));
        }
        other => panic!("expected a loop error, got {other:?}"),
    }
}

#[test]
fn bad_arguments_are_errors_that_name_the_problem() {
    let c = shape("hat_section");
    let edges = c.edges(&|_| 5.0);
    let nf = c.p.partition.faces.len();
    let e = face_boundary(nf, &c.p, &c.d.faces[0], &edges).unwrap_err();
    assert!(matches!(e, DiscretizeError::NoFace { .. }), "{e}");
    assert!(e.to_string().contains(&format!("face {nf}")));
    // another face's domain
    let other = (1..nf)
        .find(|&g| c.d.faces[g].tris.len() != c.d.faces[0].tris.len())
        .unwrap();
    let e = face_boundary(0, &c.p, &c.d.faces[other], &edges).unwrap_err();
    assert!(
        matches!(e, DiscretizeError::UvMismatch { face: 0, .. }),
        "{e}"
    );
    // a failed flattening has no triangles
    let e = face_boundary(0, &c.p, &FaceUv::default(), &edges).unwrap_err();
    assert!(matches!(e, DiscretizeError::UvMismatch { .. }), "{e}");
    let e = face_boundary(0, &c.p, &c.d.faces[0], &edges[1..]).unwrap_err();
    assert!(matches!(e, DiscretizeError::EdgesMismatch { .. }), "{e}");
    // discretizations that are not this partition's: empty, or another size's shuffled
    let empty = vec![EdgeDiscretization::default(); edges.len()];
    let mut shuffled = c.edges(&|_| 2.0);
    shuffled.reverse();
    for bad in [empty, shuffled] {
        for f in 0..nf {
            let e = face_boundary(f, &c.p, &c.d.faces[f], &bad).unwrap_err();
            assert!(
                matches!(e, DiscretizeError::Inconsistent { face, .. } if face == f),
                "{e}"
            );
        }
    }
}

#[test]
fn invalid_or_tiny_sizes_are_reported_not_panics() {
    let c = shape("plate_with_holes");
    for bad in [f64::NAN, 0.0, -1.0, f64::INFINITY] {
        let edges = c.edges(&move |_| bad);
        let s = summary(&c.p, &edges);
        assert!(s.invalid_sizes > 0 || bad == f64::INFINITY, "{bad}: {s:?}");
        for (i, d) in edges.iter().enumerate() {
            assert!(d.pos.iter().all(|p| p.is_finite()), "{bad}: vedge {i}");
            assert!(d.segments(closes(&c, i)) >= 1);
        }
        for b in c.boundaries(&edges).iter().flatten() {
            assert!(b.loops.iter().all(|l| l.len() >= 3));
        }
    }
    let o = DiscretizeOptions {
        max_segments: 50,
        ..Default::default()
    };
    let edges = discretize(&c.input(), &c.p, &|_| 1e-9, &o);
    assert!(edges.iter().any(|d| d.capped));
    assert!(edges
        .iter()
        .enumerate()
        .all(|(i, d)| d.segments(closes(&c, i)) <= 50));
}

fn r3(x: f64) -> String {
    format!("{x:.3}")
}

/// Rounded summary of a discretization and its face boundaries.
fn digest(c: &Case, h: f64) -> String {
    let edges = c.edges(&|_| h);
    let s = summary(&c.p, &edges);
    let bs = c.boundaries(&edges);
    let mut o = String::new();
    let _ = writeln!(o, "size: {h}");
    let _ = writeln!(o, "{s:#?}");
    let mut by_class = BTreeMap::<&str, (usize, usize)>::new();
    for (v, d) in c.p.partition.vedges.iter().zip(&edges) {
        let e = by_class.entry(v.class.name()).or_default();
        e.0 += 1;
        e.1 += d.points.len();
    }
    let _ = writeln!(o, "edges, points by class: {by_class:?}");
    // spacing / size over the resampled edges
    let mut ratios: Vec<f64> = Vec::new();
    for (v, d) in c.p.partition.vedges.iter().zip(&edges) {
        if v.class == EdgeClass::Frozen {
            continue;
        }
        for w in d.pos.windows(2) {
            ratios.push((w[1] - w[0]).length() / h);
        }
    }
    ratios.sort_by(f64::total_cmp);
    if !ratios.is_empty() {
        let q = |f: f64| r3(ratios[((ratios.len() - 1) as f64 * f) as usize]);
        let _ = writeln!(
            o,
            "chord/size p5 {} p50 {} p95 {}",
            q(0.05),
            q(0.5),
            q(0.95)
        );
    }
    let built = bs.iter().flatten().count();
    let pts: usize = bs.iter().flatten().map(|b| b.points.len()).sum();
    let loops: usize = bs.iter().flatten().map(|b| b.loops.len()).sum();
    let cons: usize = bs.iter().flatten().map(|b| b.constraints.len()).sum();
    let hard: usize = bs.iter().flatten().map(|b| b.hard_points.len()).sum();
    let _ = writeln!(
        o,
        "faces: {} boundaries: {built} points: {pts} loops: {loops} constraints: {cons} hard: {hard}",
        bs.len()
    );
    o
}

#[test]
fn discretize_summaries_of_the_fixtures_match_their_snapshots() {
    let cases = [
        ("W1000BOstat_whole", fixture_whole(), 4.0),
        ("W1000BOstat_pid12", fixture_patch("pid:12"), 3.0),
        ("plate_with_holes", shape("plate_with_holes"), 5.0),
        ("box_with_rib", shape("box_with_rib"), 4.0),
    ];
    for (name, c, h) in &cases {
        common::snapshot_settings().bind(|| {
            insta::assert_snapshot!(format!("discretize__{name}"), digest(c, *h));
        });
    }
}

#[test]
fn the_result_does_not_depend_on_the_thread_count_or_the_run() {
    let go = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let c = fixture_patch("pid:12");
            let edges = c.edges(&|x| 2.0 + 0.02 * x.y.abs());
            let bs = c.boundaries(&edges);
            serde_json::to_string(&(edges, bs)).unwrap()
        })
    };
    let one = go(1);
    assert_eq!(one, go(2));
    assert_eq!(one, go(2));
}

/// A 12 × 12 grid of unit quads with a V crease along x = 6 from the free edge y = 0 up to
/// y = `len`, ending in a cone, so the crease fades out inside the face (an interior edge).
fn fading_crease(len: usize) -> SurfaceView {
    use orphan_remesh::model::ShellKind;
    use orphan_remesh::view::Face;
    let (n, k) = (12usize, 0.5);
    let mut v = SurfaceView::default();
    for j in 0..=n {
        for i in 0..=n {
            let (x, y) = (i as f64 - 6.0, j as f64 - len as f64);
            let r = if y <= 0.0 { x.abs() } else { x.hypot(y) };
            v.positions.push(DVec3::new(i as f64, j as f64, -k * r));
            v.node_labels.push((j * (n + 1) + i) as u64 + 1);
        }
    }
    let id = |i: usize, j: usize| NodeIdx((j * (n + 1) + i) as u32);
    for j in 0..n {
        for i in 0..n {
            v.elems.push(Face {
                n: [id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)],
            });
            v.elem_labels.push(v.elems.len() as u64);
            v.parts.push(1);
            v.kinds.push(ShellKind::Quad4);
        }
    }
    v
}

#[test]
fn an_interior_crease_becomes_constraints_on_its_own_points() {
    let c = Case::whole(fading_crease(6));
    assert_eq!(c.p.partition.faces.len(), 1);
    let inner: Vec<usize> = (0..c.p.partition.vedges.len())
        .filter(|&i| c.p.partition.vedges[i].interior)
        .collect();
    assert!(!inner.is_empty());
    let edges = c.edges(&|_| 0.45);
    let b = c.boundaries(&edges)[0].clone().expect("the face flattens");
    let segs: usize = inner
        .iter()
        .map(|&i| edges[i].segments(closes(&c, i)))
        .sum();
    assert_eq!(b.constraints.len(), segs);
    assert!(
        segs > 6,
        "the crease (6+ long) at size 0.45 has {segs} segments"
    );
    // each constraint joins consecutive points of its edge, and one end is on the free loop
    let loop_pts: BTreeSet<u32> = b.loops.iter().flatten().copied().collect();
    let mut touching = 0;
    for s in &b.constraints {
        for &i in s {
            assert!((i as usize) < b.points.len());
            if loop_pts.contains(&i) {
                touching += 1;
                assert!(matches!(b.refs[i as usize], PointRef::Node(_)));
            }
        }
        let len = (b.points[s[0] as usize] - b.points[s[1] as usize]).length();
        assert!(
            len > 0.2 && len < 0.8,
            "constraint segment {len} long in UV"
        );
    }
    assert_eq!(
        touching, 1,
        "the crease starts on the free edge at one point"
    );
}

/// A shared real mesh: at 2× and 0.5× its median edge length, every face that flattens gets a
/// boundary whose loops are simple (after the refinement rounds of `discretize_faces`), and every
/// new point lies on its mesh edge.
fn shared(file: &str) {
    let Some(dir) = common::shared_data() else {
        return;
    };
    let deck = orphan_remesh::io::read(&dir.join(file)).unwrap_or_else(|e| panic!("{e}"));
    let c = Case::whole(SurfaceView::of_deck(&deck));
    let mut lens: Vec<f64> =
        c.p.mesh
            .edges
            .iter()
            .map(|[a, b]| (c.view.positions[a.idx()] - c.view.positions[b.idx()]).length())
            .collect();
    lens.sort_by(f64::total_cmp);
    let median = lens[lens.len() / 2];
    let tol = 1e-12 * diag(&c.view);
    for h in [2.0 * median, 0.5 * median] {
        let r = discretize_faces(
            &c.input(),
            &c.p,
            &c.d.faces,
            &|_| h,
            &DiscretizeOptions::default(),
        );
        let edges = &r.edges;
        for (f, b) in r.faces.iter().enumerate() {
            if c.d.faces[f].report.injective {
                assert!(b.is_ok(), "{file} at {h}, face {f}: {:?}", b.as_ref().err());
            } else {
                assert!(matches!(b, Err(DiscretizeError::NotInjective { .. })));
            }
        }
        eprintln!("{file} at {h:.3}: {} refinement rounds", r.rounds);
        for d in edges {
            for (pt, q) in d.points.iter().zip(&d.pos) {
                if let EdgePoint::OnEdge { edge, t } = *pt {
                    let [a, b] = c.p.mesh.edges[edge as usize];
                    let want = c.view.positions[a.idx()].lerp(c.view.positions[b.idx()], t);
                    assert!((want - *q).length() <= tol, "{file}: point off its edge");
                }
            }
        }
    }
}

shared_data_tests!(shared);

#[test]
fn coarse_chords_that_cross_another_loop_are_refined_until_the_face_is_valid() {
    let Some(dir) = common::shared_data() else {
        return;
    };
    // lever.stl at twice its median edge length: a hole's chords cut the outer loop's in face 4
    let deck = orphan_remesh::io::read(&dir.join("lever.stl")).unwrap();
    let c = Case::whole(SurfaceView::of_deck(&deck));
    let mut lens: Vec<f64> =
        c.p.mesh
            .edges
            .iter()
            .map(|[a, b]| (c.view.positions[a.idx()] - c.view.positions[b.idx()]).length())
            .collect();
    lens.sort_by(f64::total_cmp);
    let h = 2.0 * lens[lens.len() / 2];
    let plain = c.edges(&|_| h);
    let failing: Vec<usize> = (0..c.p.partition.faces.len())
        .filter(|&f| c.d.faces[f].report.injective)
        .filter(|&f| face_boundary(f, &c.p, &c.d.faces[f], &plain).is_err())
        .collect();
    assert!(
        !failing.is_empty(),
        "the plain discretization already passes"
    );
    let none = DiscretizeOptions {
        max_refine_rounds: 0,
        ..Default::default()
    };
    // without doubling rounds, the edges involved keep their original nodes at once
    let r0 = discretize_faces(&c.input(), &c.p, &c.d.faces, &|_| h, &none);
    assert_eq!(r0.rounds, 1);
    assert!(r0.refine.iter().all(|&k| k == 1 || k == KEEP_NODES));
    for f in &failing {
        assert!(
            r0.faces[*f].is_ok(),
            "face {f}: {:?}",
            r0.faces[*f].as_ref().err()
        );
    }
    let r = discretize_faces(
        &c.input(),
        &c.p,
        &c.d.faces,
        &|_| h,
        &DiscretizeOptions::default(),
    );
    assert!(r.rounds >= 1);
    for f in failing {
        assert!(
            r.faces[f].is_ok(),
            "face {f}: {:?}",
            r.faces[f].as_ref().err()
        );
    }
    // only the edges involved were refined, and each is still shared by its faces
    assert!(r.refine.iter().any(|&k| k > 1));
    assert!(r.refine.iter().filter(|&&k| k == 1).count() > r.refine.len() / 2);
}

#[test]
fn jittered_and_holed_meshes_with_wild_sizes_never_panic() {
    let base = orphan_remesh::shapes::box_with_rib(8.0).unwrap().view;
    let (mut ok, mut all) = (0, 0);
    for seed in 1..=6u64 {
        let mut rng = common::Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
        let mut unit = || (rng.next() >> 11) as f64 / (1u64 << 53) as f64;
        let mut v = base.clone();
        for p in &mut v.positions {
            *p += DVec3::new(unit() - 0.5, unit() - 0.5, unit() - 0.5) * 3.0;
        }
        // drop about 5% of the shells
        let keep: Vec<bool> = (0..v.elems.len()).map(|_| unit() > 0.05).collect();
        let v = v.subset(&keep);
        let c = Case::whole(v);
        let (a, b) = (unit() * 10.0 + 0.5, unit());
        let size = move |x: DVec3| {
            if (x.x * 7.0).sin() > 0.999 {
                f64::NAN
            } else {
                a + b * x.y.abs()
            }
        };
        let r = discretize_faces(
            &c.input(),
            &c.p,
            &c.d.faces,
            &size,
            &DiscretizeOptions::default(),
        );
        assert_eq!(r.faces.len(), c.p.partition.faces.len());
        all += r.faces.len();
        for f in r.faces.iter().flatten() {
            assert!(f.loops.iter().all(|l| l.len() >= 3));
            assert!(f.points.iter().all(|p| p.is_finite()));
            ok += 1;
        }
    }
    eprintln!("{ok} of {all} faces built");
    assert!(2 * ok > all, "{ok} of {all} faces built");
}

/// Faces of `b` with one loop and four corners (interior angle below 150° in UV), and how many
/// of them have equal segment counts on opposite sides.
fn four_sided(boundaries: &[Option<FaceBoundary2d>]) -> (usize, usize) {
    let (mut four, mut equal) = (0, 0);
    for b in boundaries.iter().flatten() {
        let [lp] = b.loops.as_slice() else { continue };
        let n = lp.len();
        let p = |k: usize| b.points[lp[k % n] as usize];
        let corners: Vec<usize> = (0..n)
            .filter(|&k| {
                let (a, c) = (p(k + 1) - p(k), p(k + n - 1) - p(k));
                let ang = a
                    .perp_dot(c)
                    .atan2(a.dot(c))
                    .rem_euclid(std::f64::consts::TAU);
                ang < 150f64.to_radians()
            })
            .collect();
        if corners.len() != 4 {
            continue;
        }
        four += 1;
        let seg = |i: usize| (corners[(i + 1) % 4] + n - corners[i]) % n;
        if seg(0) == seg(2) && seg(1) == seg(3) {
            equal += 1;
        }
    }
    (four, equal)
}

#[test]
fn match_sides_gives_the_opposite_sides_of_four_sided_faces_equal_counts() {
    // the hat section's faces are strips along z; a size growing along z gives the ends of
    // each strip different counts
    let c = shape("hat_section");
    let zmax = c
        .view
        .positions
        .iter()
        .map(|p| p.z)
        .fold(f64::MIN, f64::max);
    let size = |p: DVec3| 8.0 * (1.0 + 0.15 * p.z / zmax);
    let run = |on: bool| {
        let o = DiscretizeOptions {
            match_sides: on,
            ..Default::default()
        };
        four_sided(&c.boundaries(&discretize(&c.input(), &c.p, &size, &o)))
    };
    let (four_off, equal_off) = run(false);
    let (four_on, equal_on) = run(true);
    assert!(four_off >= 3, "{four_off} four-sided faces");
    assert!(
        equal_off < four_off,
        "{equal_off} of {four_off} already equal"
    );
    assert_eq!((four_on, equal_on), (four_off, four_off));
}
