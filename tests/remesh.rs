//! Remesh stages 6–10 on hot arrays (size field, per-face 2D mesh, lift, 3D smoothing, assembly)
//! on the ground-truth parts and a real deck.

mod common;

use orphan_remesh::quality::tri_scaled_jacobian;
use orphan_remesh::systems::partition::{partition, PartitionInput, PartitionOptions};
use orphan_remesh::systems::remesh::{assemble, remesh_faces, FaceOutcome, RemeshOptions};
use orphan_remesh::view::SurfaceView;

struct Outcome {
    faces: usize,
    failed: usize,
    tris: usize,
    nodes: usize,
    lifted_min: f64,
    sj_min: f64,
    sj_mean: f64,
    below_half: usize,
    inverted: usize,
    clamped: usize,
    chords: usize,
    cut_moves: usize,
}

fn remesh_whole(view: &SurfaceView, h: f64) -> Outcome {
    let input = PartitionInput::whole(view);
    let mut p = partition(&input, &PartitionOptions::default());
    let o = RemeshOptions {
        size: h,
        ..Default::default()
    };
    let r = remesh_faces(&input, &mut p, &o);
    let mut out = Outcome {
        faces: r.faces.len(),
        failed: 0,
        tris: 0,
        nodes: 0,
        lifted_min: f64::INFINITY,
        sj_min: f64::INFINITY,
        sj_mean: 0.0,
        below_half: 0,
        inverted: 0,
        clamped: 0,
        chords: 0,
        cut_moves: 0,
    };
    for (f, fo) in r.faces.iter().enumerate() {
        match fo {
            FaceOutcome::Failed(e) => {
                eprintln!("face {f} failed: {e}");
                out.failed += 1;
            }
            FaceOutcome::Meshed(m) => {
                if std::env::var_os("REMESH_DEBUG").is_some() {
                    let nb = m
                        .points
                        .iter()
                        .filter(|p| {
                            matches!(p, orphan_remesh::systems::remesh::FacePoint::Boundary(_))
                        })
                        .count();
                    for t in &m.tris {
                        let s = tri_scaled_jacobian(t.map(|k| m.pos[k as usize]));
                        if s < 0.5 {
                            let on_b = t.iter().filter(|&&k| (k as usize) < nb).count();
                            eprintln!("face {f} area {:.0} bpts {nb} pts {} tri sj {s:.2} boundary corners {on_b}", p.partition.faces[f].area, m.points.len());
                        }
                    }
                }
                out.inverted += m.report.inverted;
                out.clamped += m.report.clamped;
                out.lifted_min = out.lifted_min.min(m.report.lifted.min);
            }
        }
    }
    let pm = assemble(&p, &r.discretized.edges, &r.faces, |_| true);
    out.chords = r.shared_chords_split;
    out.cut_moves = r.cut_moves;
    out.nodes = pm.nodes.len();
    out.tris = pm.elems.len();
    let mut sum = 0.0;
    for e in &pm.elems {
        let s = tri_scaled_jacobian([0, 1, 2].map(|k| pm.position(e[k] as usize, &view.positions)));
        out.sj_min = out.sj_min.min(s);
        sum += s;
        if s < 0.5 {
            out.below_half += 1;
        }
    }
    out.sj_mean = sum / out.tris.max(1) as f64;
    out
}

impl std::fmt::Display for Outcome {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(
            f,
            "{} faces ({} failed), {} nodes, {} triangles; SJ lifted min {:.2}, after smoothing min {:.2} mean {:.3}, {} below 0.5; {} inverted, {} clamped lifts, {} shared chords split, {} cut-point moves",
            self.faces, self.failed, self.nodes, self.tris, self.lifted_min, self.sj_min, self.sj_mean,
            self.below_half, self.inverted, self.clamped, self.chords, self.cut_moves
        )
    }
}

#[test]
fn every_face_of_the_ground_truth_parts_and_a_real_deck_is_remeshed_on_the_surface() {
    let mut out = String::new();
    for s in orphan_remesh::shapes::all() {
        let o = remesh_whole(&s.view, 4.0);
        assert!(
            o.failed == 0 && o.inverted == 0 && o.sj_min >= 0.5 && o.sj_mean >= 0.9,
            "{}: {o}",
            s.name
        );
        out += &format!("{} at h = 4: {o}\n", s.name);
    }
    let deck = orphan_remesh::io::read(&common::fixture("real/W1000BOstat.dat")).unwrap();
    let o = remesh_whole(&SurfaceView::of_deck(&deck), 8.0);
    // small faces (narrower than h) force triangles with three boundary corners
    assert!(
        o.failed == 0 && o.inverted == 0 && o.sj_min >= 0.3 && o.sj_mean >= 0.9,
        "W1000: {o}"
    );
    out += &format!("W1000BOstat at h = 8: {o}\n");
    common::snapshot_settings().bind(|| insta::assert_snapshot!("remesh_faces", out));
}

/// An n×n grid of unit quads in the plane z = 0.
fn grid(n: usize) -> SurfaceView {
    use orphan_remesh::model::ShellKind;
    use orphan_remesh::view::{Face, NodeIdx};
    let id = |i: usize, j: usize| NodeIdx((j * (n + 1) + i) as u32);
    let mut v = SurfaceView::default();
    for j in 0..=n {
        for i in 0..=n {
            v.positions.push(glam::DVec3::new(i as f64, j as f64, 0.0));
            v.node_labels.push(v.positions.len() as u64);
        }
    }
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

/// The boundary edges of `grid(n)` (as frozen edges would be, were the grid inside a larger mesh).
fn grid_boundary(n: usize) -> Vec<[orphan_remesh::view::NodeIdx; 2]> {
    use orphan_remesh::view::NodeIdx;
    let id = |i: usize, j: usize| NodeIdx((j * (n + 1) + i) as u32);
    let mut e = Vec::new();
    for k in 0..n {
        for [a, b] in [
            [id(k, 0), id(k + 1, 0)],
            [id(k, n), id(k + 1, n)],
            [id(0, k), id(0, k + 1)],
            [id(n, k), id(n, k + 1)],
        ] {
            e.push([a.min(b), a.max(b)]);
        }
    }
    e.sort();
    e
}

/// `grid(n)` with its boundary frozen, as if it were inside a larger mesh: the view, its frozen
/// edges and the frozen flags per node.
fn framed_grid(
    n: usize,
) -> (
    SurfaceView,
    Vec<[orphan_remesh::view::NodeIdx; 2]>,
    Vec<bool>,
) {
    let v = grid(n);
    let fe = grid_boundary(n);
    let frozen: Vec<bool> = (0..v.positions.len())
        .map(|i| {
            let (x, y) = (i % (n + 1), i / (n + 1));
            x == 0 || y == 0 || x == n || y == n
        })
        .collect();
    (v, fe, frozen)
}

#[test]
fn the_size_field_grows_linearly_from_the_frozen_spacing_to_the_target_and_back_down() {
    use orphan_remesh::systems::remesh::SizeField;
    let n = 30;
    let (v, fe, frozen) = framed_grid(n);
    let input = PartitionInput {
        frozen_edges: &fe,
        frozen: &frozen,
        ..PartitionInput::whole(&v)
    };
    let p = partition(&input, &PartitionOptions::default());
    // fine frozen spacing 1, target 4, growth 1.25 per layer: s = min(4, 1 + 0.25 d)
    let s = SizeField::build(&input, &p, 4.0, 1.25);
    let at = |i: usize, j: usize| s.node[j * (n + 1) + i];
    assert_eq!(at(0, 0), 1.0);
    assert_eq!(at(0, 15), 1.0);
    assert!((at(1, 15) - 1.25).abs() < 1e-12, "{}", at(1, 15));
    assert!((at(4, 15) - 2.0).abs() < 1e-12, "{}", at(4, 15));
    assert_eq!(at(15, 15), 4.0);
    // monotone away from the boundary along a row
    for i in 0..15 {
        assert!(at(i + 1, 15) >= at(i, 15));
    }
    assert!(s.graded_nodes > 0);
    // a point between nodes takes its nearest node's size
    assert!((s.at_point(glam::DVec3::new(1.1, 15.2, 0.0)) - 1.25).abs() < 1e-12);
    // coarse frozen spacing 1, target 0.5: s = max(0.5, 1 - 0.25 d)
    let c = SizeField::build(&input, &p, 0.5, 1.25);
    assert_eq!(c.node[15 * (n + 1)], 1.0);
    assert!((c.node[15 * (n + 1) + 1] - 0.75).abs() < 1e-12);
    assert_eq!(c.node[15 * (n + 1) + 2], 0.5);
    assert_eq!(c.node[15 * (n + 1) + 15], 0.5);
    // nothing frozen: uniform
    let whole = PartitionInput::whole(&v);
    let u = SizeField::build(&whole, &p, 3.0, 1.25);
    assert_eq!(u.graded_nodes, 0);
    assert_eq!(u.at_point(glam::DVec3::new(5.0, 5.0, 0.0)), 3.0);
}

#[test]
fn a_patch_with_a_fine_frozen_boundary_grades_to_the_target_and_keeps_every_frozen_node() {
    use orphan_remesh::systems::remesh::MeshNode;
    let n = 40;
    let (v, fe, frozen) = framed_grid(n);
    let input = PartitionInput {
        frozen_edges: &fe,
        frozen: &frozen,
        ..PartitionInput::whole(&v)
    };
    let mut p = partition(&input, &PartitionOptions::default());
    let o = RemeshOptions {
        size: 4.0,
        ..Default::default()
    };
    let r = remesh_faces(&input, &mut p, &o);
    assert!(r.faces.iter().all(|f| f.mesh().is_some()));
    for f in r.faces.iter().filter_map(|f| f.mesh()) {
        eprintln!(
            "uv {:?}\nlifted {:?}\nafter {:?} flips {} moves {}",
            f.report.mesh2d.as_ref().map(|m| m.scaled_jacobian),
            f.report.lifted,
            f.report.scaled_jacobian,
            f.report.flips,
            f.report.moves
        );
    }
    let pm = assemble(&p, &r.discretized.edges, &r.faces, |_| true);
    let kept: Vec<usize> = pm
        .nodes
        .iter()
        .filter_map(|n| match n {
            MeshNode::Keep(i) => Some(i.idx()),
            MeshNode::New(_) => None,
        })
        .collect();
    // all 160 frozen boundary nodes are kept, and nothing else of the old mesh
    assert_eq!(kept.len(), 4 * n);
    assert!(kept.iter().all(|&i| frozen[i]));
    // quality, and edge length / size near the centre close to 1
    let pos = |i: u32| pm.position(i as usize, &v.positions);
    let (mut min, mut sum) = (f64::INFINITY, 0.0);
    let (mut centre, mut centre_n) = (0.0, 0);
    for e in &pm.elems {
        let q = tri_scaled_jacobian([pos(e[0]), pos(e[1]), pos(e[2])]);
        min = min.min(q);
        sum += q;
        for k in 0..3 {
            let (a, b) = (pos(e[k]), pos(e[(k + 1) % 3]));
            let m = (a + b) / 2.0;
            if (m.x - 20.0).abs() < 6.0 && (m.y - 20.0).abs() < 6.0 {
                centre += (a - b).length() / 4.0;
                centre_n += 1;
            }
        }
    }
    let mean = sum / pm.elems.len() as f64;
    let centre = centre / centre_n as f64;
    eprintln!(
        "graded plate: {} triangles, SJ min {min:.3} mean {mean:.3}, centre edge/H {centre:.3}",
        pm.elems.len()
    );
    // the grading rows pull the mean below the uniform meshes' (0.95+)
    assert!(min >= 0.5 && mean >= 0.88, "SJ min {min} mean {mean}");
    assert!((centre - 1.0).abs() < 0.15, "centre edge / H = {centre}");
}

/// The points of cut edges move off the cut's polyline (smoothed across the cut) but stay on
/// the input's facets: every node of the tube's new mesh is within 1e-9 of the diagonal of some
/// facet, and the tube's cut is smoothed at all.
#[test]
fn cut_points_are_smoothed_across_the_cut_and_stay_on_the_surface() {
    let s = orphan_remesh::shapes::all()
        .into_iter()
        .find(|s| s.name == "tube")
        .expect("the tube shape");
    let view = &s.view;
    let input = PartitionInput::whole(view);
    let mut p = partition(&input, &PartitionOptions::default());
    let r = remesh_faces(
        &input,
        &mut p,
        &RemeshOptions {
            size: 4.0,
            ..Default::default()
        },
    );
    assert!(r.cut_moves > 0, "the tube's cut points were not smoothed");
    let pm = assemble(&p, &r.discretized.edges, &r.faces, |_| true);
    let pos = &view.positions;
    let (lo, hi) = pos.iter().fold(
        (
            glam::DVec3::splat(f64::INFINITY),
            glam::DVec3::splat(f64::NEG_INFINITY),
        ),
        |(a, b), &x| (a.min(x), b.max(x)),
    );
    let tol = 1e-9 * (hi - lo).length();
    for k in 0..pm.nodes.len() {
        let x = pm.position(k, pos);
        let d = p
            .facets
            .tris
            .iter()
            .map(|t| common::point_triangle_distance(x, t.map(|n| pos[n.idx()])))
            .fold(f64::INFINITY, f64::min);
        assert!(d <= tol, "node {k} at {x} is {d:e} off the surface");
    }
}

/// A hard point nearer to its face's boundary than the field is a fine source of the field at
/// that distance: a 30 × 30 plate at H = 8 with a hard node 2 from its edge is graded down to at
/// most the distance to the edge's nearest discretized point there, and the plate's far corner
/// keeps H.
#[test]
fn a_hard_point_near_the_boundary_refines_the_size_field_around_it() {
    let n = 30;
    let v = grid(n);
    let h = 2 * (n + 1) + 15; // node (15, 2)
    let mut hard = vec![false; v.positions.len()];
    hard[h] = true;
    let run = |hard: &[bool]| {
        let input = PartitionInput {
            hard,
            ..PartitionInput::whole(&v)
        };
        let mut p = partition(&input, &PartitionOptions::default());
        remesh_faces(
            &input,
            &mut p,
            &RemeshOptions {
                size: 8.0,
                ..Default::default()
            },
        )
        .size
    };
    let with = run(&hard);
    let without = run(&vec![false; v.positions.len()]);
    assert_eq!(without.node[h], 8.0, "no hard point: the plate is at H");
    // the nearest boundary point is at least 2 away (the edge) and at most half a segment
    // along it plus that: below 0.7 H = 5.6 either way
    assert!(
        with.node[h] >= 2.0 - 1e-9 && with.node[h] < 5.6,
        "{}",
        with.node[h]
    );
    assert_eq!(
        with.node[(n + 1) * (n + 1) - 1],
        8.0,
        "the far corner keeps H"
    );
}

/// The new points of free and feature edges slide along their polylines across the faces on
/// both sides: on the wingbox at twice its size, whose stringer flanges are one element wide,
/// the points of the two sides of a flange stop facing each other (fans of slivers) and
/// stagger. Every point stays on its virtual edge's mesh edge, at its parameter, bit for bit,
/// and every face holding it has it there.
#[test]
fn edge_points_slide_along_their_polylines_and_mend_narrow_faces() {
    use orphan_remesh::systems::discretize::{EdgePoint, PointRef};
    use orphan_remesh::systems::features::EdgeClass;
    use orphan_remesh::systems::remesh::FacePoint;
    let deck = orphan_remesh::io::read(&common::fixture("real/wingbox_stitched_together-000.bdf"))
        .unwrap();
    let view = SurfaceView::of_deck(&deck);
    let input = PartitionInput::whole(&view);
    let run = |slide_passes: usize| {
        let mut p = partition(&input, &PartitionOptions::default());
        let o = RemeshOptions {
            size: 6.0,
            slide_passes,
            slide_mean_passes: 0,
            ..Default::default()
        };
        let r = remesh_faces(&input, &mut p, &o);
        let (min, mean) = tri_min_mean(&p, &r, &view.positions);
        (p, r, min, mean)
    };
    let (_, off, min0, mean0) = run(0);
    let (p, on, min1, mean1) = run(orphan_remesh::systems::slide::SLIDE_PASSES);
    assert_eq!(off.slide.moves, 0);
    assert!(on.slide.moves > 100, "{:?}", on.slide.moves);
    assert!(
        min1 >= min0 + 0.05 && mean1 >= mean0 + 0.02,
        "sliding: SJ min {min0:.3} -> {min1:.3}, mean {mean0:.3} -> {mean1:.3}"
    );
    let pos = &view.positions;
    for (ve, d) in on.discretized.edges.iter().enumerate() {
        let v = &p.partition.vedges[ve];
        for (i, pt) in d.points.iter().enumerate() {
            if let EdgePoint::OnEdge { edge, t } = *pt {
                assert!(
                    v.edges.contains(&edge),
                    "vedge {ve} point {i} left its polyline"
                );
                assert!((0.0..=1.0).contains(&t));
                let [a, b] = p.mesh.edges[edge as usize];
                assert_eq!(d.pos[i], pos[a.idx()].lerp(pos[b.idx()], t));
            }
        }
    }
    for fo in &on.faces {
        let FaceOutcome::Meshed(m) = fo else { continue };
        assert_eq!(m.report.inverted, 0);
        for (k, q) in m.points.iter().enumerate() {
            if let FacePoint::Boundary(PointRef::EdgePoint { vedge, index }) = *q {
                // (the points of cut edges are smoothed off their polyline, across the cut)
                if p.partition.vedges[vedge as usize].class != EdgeClass::Cut {
                    assert_eq!(
                        m.pos[k],
                        on.discretized.edges[vedge as usize].pos[index as usize]
                    );
                }
            }
        }
    }
    eprintln!("sliding: SJ min {min0:.3} -> {min1:.3}, mean {mean0:.3} -> {mean1:.3}");
}

/// The scaled Jacobian min and mean of a triangle remesh's assembled patch.
fn tri_min_mean(
    p: &orphan_remesh::systems::partition::Partitioned,
    r: &orphan_remesh::systems::remesh::PatchRemesh,
    positions: &[glam::DVec3],
) -> (f64, f64) {
    let pm = assemble(p, &r.discretized.edges, &r.faces, |_| true);
    let sj: Vec<f64> = pm
        .elems
        .iter()
        .map(|e| tri_scaled_jacobian([0, 1, 2].map(|k| pm.position(e[k] as usize, positions))))
        .collect();
    let min = sj.iter().copied().fold(f64::INFINITY, f64::min);
    (min, sj.iter().sum::<f64>() / sj.len() as f64)
}

/// The mean-raising passes of the boundary sliding raise the triangles' mean scaled Jacobian
/// of W1000 at twice its size (narrow faces whose sides were sampled apart: 0.880 -> 0.890)
/// and keep its worst; they move points the worst-first passes left.
#[test]
fn the_mean_raising_slide_passes_raise_the_mean_and_keep_the_worst() {
    let deck = orphan_remesh::io::read(&common::fixture("real/W1000BOstat.dat")).unwrap();
    let view = SurfaceView::of_deck(&deck);
    let input = PartitionInput::whole(&view);
    let run = |slide_mean_passes: usize| {
        let mut p = partition(&input, &PartitionOptions::default());
        let o = RemeshOptions {
            size: 20.0,
            slide_mean_passes,
            ..Default::default()
        };
        let r = remesh_faces(&input, &mut p, &o);
        let (min, mean) = tri_min_mean(&p, &r, &view.positions);
        (r.slide.moves, min, mean)
    };
    let (moves0, min0, mean0) = run(0);
    let (moves1, min1, mean1) = run(orphan_remesh::systems::slide::SLIDE_MEAN_PASSES);
    assert!(moves1 > moves0 + 100, "moves {moves0} -> {moves1}");
    assert!(
        mean1 >= mean0 + 0.003 && min1 >= min0,
        "mean passes: SJ min {min0:.3} -> {min1:.3}, mean {mean0:.3} -> {mean1:.3}"
    );
    eprintln!("mean passes: SJ min {min0:.3} -> {min1:.3}, mean {mean0:.3} -> {mean1:.3}");
}

#[test]
fn the_mean_raising_moves_raise_every_faces_quality_sum_and_keep_its_worst() {
    use orphan_remesh::quality::quad_scaled_jacobian;
    use orphan_remesh::systems::discretize::PointRef;
    use orphan_remesh::systems::features::EdgeClass;
    use orphan_remesh::systems::quad::QuadOptions;
    use orphan_remesh::systems::remesh::FacePoint;
    let deck = orphan_remesh::io::read(&common::fixture("real/W1000BOstat.dat")).unwrap();
    let view = SurfaceView::of_deck(&deck);
    let input = PartitionInput::whole(&view);
    // (no boundary sliding: it moves boundary points by where the inner points are, so the two
    // runs would differ by more than the moves)
    let run = |quads: bool, raise_mean: bool| {
        let mut p = partition(&input, &PartitionOptions::default());
        let o = RemeshOptions {
            size: 10.0,
            slide_passes: 0,
            slide_mean_passes: 0,
            raise_mean,
            quad: quads.then(|| QuadOptions {
                raise_mean,
                ..Default::default()
            }),
            ..Default::default()
        };
        let r = remesh_faces(&input, &mut p, &o);
        (p, r)
    };
    for quads in [false, true] {
        let ((p, off), (_, on)) = (run(quads, false), run(quads, true));
        let (mut sum0, mut sum1, mut n, mut raised) = (0.0, 0.0, 0usize, 0usize);
        for (f, (a, b)) in off.faces.iter().zip(&on.faces).enumerate() {
            let (FaceOutcome::Meshed(a), FaceOutcome::Meshed(b)) = (a, b) else {
                panic!("face {f} failed");
            };
            assert_eq!((&a.tris, &a.quads), (&b.tris, &b.quads), "face {f}");
            let sj = |m: &orphan_remesh::systems::remesh::FaceMesh| {
                let t = m
                    .tris
                    .iter()
                    .map(|t| tri_scaled_jacobian(t.map(|k| m.pos[k as usize])));
                let q = m
                    .quads
                    .iter()
                    .map(|q| quad_scaled_jacobian(q.map(|k| m.pos[k as usize])));
                let v: Vec<f64> = t.chain(q).collect();
                (
                    v.iter().copied().fold(f64::INFINITY, f64::min),
                    v.iter().sum::<f64>(),
                    v.len(),
                )
            };
            // (the points of cut edges are smoothed across the cut after the moves, by where
            // the points next to them are: a face with cut edges is compared as a whole only)
            let cut = |pt: &FacePoint| {
                matches!(*pt, FacePoint::Boundary(PointRef::EdgePoint { vedge, .. })
                    if p.partition.vedges[vedge as usize].class == EdgeClass::Cut)
            };
            let ((lo0, s0, k), (lo1, s1, _)) = (sj(a), sj(b));
            if !a.points.iter().any(cut) {
                assert!(lo1 >= lo0 - 1e-9, "face {f}: worst {lo0} -> {lo1}");
                assert!(s1 >= s0 - 1e-9, "face {f}: sum {s0} -> {s1}");
                raised += usize::from(s1 > s0 + 1e-9);
            }
            (sum0, sum1, n) = (sum0 + s0, sum1 + s1, n + k);
            for (k, pt) in a.points.iter().enumerate() {
                if matches!(pt, FacePoint::Boundary(_)) && !cut(pt) {
                    assert_eq!(a.pos[k], b.pos[k], "face {f}: boundary point {k} moved");
                }
            }
            assert_eq!(b.report.inverted, 0);
        }
        let (m0, m1) = (sum0 / n as f64, sum1 / n as f64);
        eprintln!("quads {quads}: SJ mean {m0:.4} -> {m1:.4}, {raised} faces raised");
        // (measured: triangles 0.904 -> 0.910, 21 faces raised; quads 0.916 -> 0.929, 39 faces
        // raised; most of the deck's 168 faces are small, with few or no inner points)
        assert!(
            m1 >= m0 + 0.004,
            "quads {quads}: SJ mean {m0:.4} -> {m1:.4}"
        );
        assert!(raised >= 10, "{raised} of {} faces raised", off.faces.len());
    }
}

#[test]
fn the_sides_of_one_row_strips_are_staggered_so_their_triangles_are_isosceles() {
    // wingbox at H = 6 by part: flanges one wide between a frozen part boundary spaced 3 and a
    // fold line; sampled alone the fold line's points fall opposite the frozen nodes and the
    // row is right-angled pairs (3 x 1, scaled Jacobian 0.37)
    let run = |stagger: bool| {
        let mut deck =
            orphan_remesh::io::read(&common::fixture("real/wingbox_stitched_together-000.bdf"))
                .unwrap();
        let defs = orphan_remesh::defs::MeshDefinitions {
            size: Some(6.0),
            by_part: true,
            ..Default::default()
        };
        let mut o = orphan_remesh::pipeline::options_from(&defs, 3.0);
        o.discretize.stagger_sides = stagger;
        let pr = orphan_remesh::systems::partition::run(&mut deck, &defs, &o.partition).unwrap();
        let mut p = pr.result.clone();
        let r = remesh_faces(&pr.input(), &mut p, &o);
        // per face: min and mean 3D scaled Jacobian, and whether every triangle has its three
        // corners on the boundary (a row)
        r.faces
            .iter()
            .map(|f| {
                let FaceOutcome::Meshed(m) = f else {
                    panic!("a face failed");
                };
                let q: Vec<f64> = m
                    .tris
                    .iter()
                    .map(|t| tri_scaled_jacobian(t.map(|k| m.pos[k as usize])))
                    .collect();
                let row = !m.tris.is_empty()
                    && m.points
                        .iter()
                        .all(|pt| matches!(pt, FacePoint::Boundary(_)));
                let lo = q.iter().copied().fold(f64::INFINITY, f64::min);
                (
                    lo,
                    q.iter().sum::<f64>() / q.len().max(1) as f64,
                    row,
                    q.len(),
                )
            })
            .collect::<Vec<_>>()
    };
    use orphan_remesh::systems::remesh::FacePoint;
    let (off, on) = (run(false), run(true));
    assert_eq!(off.len(), on.len());
    let rows: Vec<usize> = (0..on.len())
        .filter(|&f| on[f].2 && on[f].3 >= 20)
        .collect();
    for &f in &rows {
        eprintln!("face {f}: {:?} -> {:?}", off[f], on[f]);
    }
    assert!(rows.len() >= 8, "{} strip rows", rows.len());
    let worst =
        |v: &[(f64, f64, bool, usize)]| rows.iter().map(|&f| v[f].0).fold(f64::INFINITY, f64::min);
    let (w0, w1) = (worst(&off), worst(&on));
    eprintln!("strip rows' worst {w0:.3} -> {w1:.3}");
    assert!(w1 >= 0.6, "staggered rows' worst {w1}");
    assert!(
        w0 < 0.45,
        "the unstaggered rows were right-angled pairs: {w0}"
    );
}
