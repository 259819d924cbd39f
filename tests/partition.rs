//! The mesh partitioner (stages 2–4): behaviour on small built meshes, invariants, determinism,
//! and per-stage snapshots (facets, features, faces) on the fixtures and the shared real meshes.

mod common;

use std::collections::BTreeMap;
use std::fmt::Write as _;

use glam::DVec3;
use orphan_remesh::model::ShellKind;
use orphan_remesh::systems::faces::FaceStatus;
use orphan_remesh::systems::features::{EdgeClass, FeatureOptions};
use orphan_remesh::systems::partition::{
    check, partition, report, PartitionInput, PartitionOptions, Partitioned,
};
use orphan_remesh::view::{Face, NodeIdx, SurfaceView};

/// A structured quad grid `nx × ny` cells; `pos(i, j)` places node (i, j); `part(i, j)` gives the
/// part of cell (i, j); `closed_x` joins column nx back to column 0 (a tube).
fn grid(
    nx: usize,
    ny: usize,
    closed_x: bool,
    pos: impl Fn(usize, usize) -> DVec3,
    part: impl Fn(usize, usize) -> u64,
) -> SurfaceView {
    let cols = if closed_x { nx } else { nx + 1 };
    let mut v = SurfaceView::default();
    for j in 0..=ny {
        for i in 0..cols {
            v.positions.push(pos(i, j));
            v.node_labels.push((j * cols + i) as u64 + 1);
        }
    }
    let id = |i: usize, j: usize| NodeIdx((j * cols + i % cols) as u32);
    for j in 0..ny {
        for i in 0..nx {
            v.elems.push(Face {
                n: [id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)],
            });
            v.elem_labels.push(v.elems.len() as u64);
            v.parts.push(part(i, j));
            v.kinds.push(ShellKind::Quad4);
        }
    }
    v
}

/// A 10 × 6 grid of unit cells folded about the line x = 5 by `fold_deg` (0 = flat).
fn folded(fold_deg: f64) -> SurfaceView {
    let a = fold_deg.to_radians();
    grid(
        10,
        6,
        false,
        |i, j| {
            let x = i as f64 - 5.0;
            if x <= 0.0 {
                DVec3::new(x, j as f64, 0.0)
            } else {
                DVec3::new(x * a.cos(), j as f64, x * a.sin())
            }
        },
        |_, _| 1,
    )
}

fn run(view: &SurfaceView, opts: &PartitionOptions) -> Partitioned {
    let input = PartitionInput::whole(view);
    let p = partition(&input, opts);
    check(&input, &p).expect("invariants");
    p
}

fn faces(p: &Partitioned) -> usize {
    p.partition.faces.len()
}

#[test]
fn a_flat_grid_is_one_face_with_one_free_loop() {
    let v = folded(0.0);
    let p = run(&v, &PartitionOptions::default());
    assert_eq!(faces(&p), 1);
    let c = p.features.counts();
    assert_eq!(c.free, 2 * (10 + 6));
    assert_eq!(c.total(), c.free);
    let f = &p.partition.faces[0];
    assert_eq!(f.loops.len(), 1);
    assert_eq!(f.status, FaceStatus::Disk);
    let l = &p.partition.loops[f.loops[0] as usize];
    assert_eq!(l.nodes.len(), 32);
    assert!((l.length - 32.0).abs() < 1e-9);
    // four corners of the rectangle, one virtual edge between each pair
    assert_eq!(l.corners, 4);
    assert_eq!(l.vedges.len(), 4);
    assert!((f.area - 60.0).abs() < 1e-9);
}

#[test]
fn a_sharp_fold_splits_the_grid_and_a_shallow_one_does_not() {
    // 90°: unconditionally strong
    let p = run(&folded(90.0), &PartitionOptions::default());
    assert_eq!(faces(&p), 2);
    assert_eq!(p.features.counts().u_strong, 6);
    // 30°: between weak (20°) and strong (40°); a straight row, each edge a strict ridge: l_strong
    let p = run(&folded(30.0), &PartitionOptions::default());
    assert_eq!(faces(&p), 2);
    assert_eq!(p.features.counts().l_strong, 6);
    assert_eq!(p.features.counts().u_strong, 0);
    // 15°: below weak: merged
    let p = run(&folded(15.0), &PartitionOptions::default());
    assert_eq!(faces(&p), 1);
    // --feature-angle 25 makes the 30° fold unconditionally strong
    let o = PartitionOptions {
        features: FeatureOptions::with_feature_angle(25.0),
        ..Default::default()
    };
    let p = run(&folded(30.0), &o);
    assert_eq!(p.features.counts().u_strong, 6);
    // --feature-angle 80 makes the 30° fold merge (weak 40°)
    let o = PartitionOptions {
        features: FeatureOptions::with_feature_angle(80.0),
        ..Default::default()
    };
    assert_eq!(faces(&run(&folded(30.0), &o)), 1);
}

#[test]
fn flipped_elements_do_not_change_the_dihedral_angle() {
    let mut v = folded(60.0);
    for (k, e) in v.elems.iter_mut().enumerate() {
        if k % 3 == 0 {
            e.n.swap(1, 3);
        }
    }
    let p = run(&v, &PartitionOptions::default());
    assert_eq!(faces(&p), 2);
    assert_eq!(p.features.counts().u_strong, 6);
    let max = p.features.dihedral.iter().cloned().fold(0.0f64, f64::max);
    assert!((max - 60.0).abs() < 1e-6, "{max}");
}

#[test]
fn a_part_change_is_a_face_boundary_even_when_flat() {
    let v = grid(
        8,
        4,
        false,
        |i, j| DVec3::new(i as f64, j as f64, 0.0),
        |i, _| if i < 3 { 1 } else { 2 },
    );
    let p = run(&v, &PartitionOptions::default());
    assert_eq!(faces(&p), 2);
    assert_eq!(p.features.counts().part_change, 4);
    let mut parts: Vec<u64> = p.partition.faces.iter().map(|f| f.part).collect();
    parts.sort_unstable();
    assert_eq!(parts, vec![1, 2]);
}

#[test]
fn clue_edges_split_a_flat_face_or_stay_inside_it() {
    let v = folded(0.0);
    let label = |i: usize, j: usize| (j * 11 + i) as u64 + 1;
    // a full line of clues at x = 3: two faces
    let line: Vec<[u64; 2]> = (0..6).map(|j| [label(3, j), label(3, j + 1)]).collect();
    let input = PartitionInput {
        clue_edges: &line,
        ..PartitionInput::whole(&v)
    };
    let p = partition(&input, &PartitionOptions::default());
    check(&input, &p).unwrap();
    assert_eq!(faces(&p), 2);
    assert_eq!(p.features.counts().clue, 6);
    // a dangling clue of two edges: kept inside the one face as an interior constraint edge
    let short = vec![
        [label(3, 2), label(3, 3)],
        [label(3, 3), label(3, 4)],
        [1, 999],
    ];
    let input = PartitionInput {
        clue_edges: &short,
        ..PartitionInput::whole(&v)
    };
    let p = partition(&input, &PartitionOptions::default());
    check(&input, &p).unwrap();
    assert_eq!(faces(&p), 1);
    assert_eq!(p.partition.faces[0].interior_edges.len(), 2);
    assert_eq!(p.partition.scars_pruned, 0);
    assert_eq!(p.features.clues_not_found, vec![[1, 999]]);
}

/// A 12 × 12 grid with a V crease along x = 6 from the free edge y = 0 up to y = `len`, where it
/// ends in a cone (tangent-continuous with the V), so the crease fades out inside the face.
fn fading_crease(len: usize) -> SurfaceView {
    let k = 0.5; // crease dihedral 2·atan(0.5) ≈ 53°
    grid(
        12,
        12,
        false,
        |i, j| {
            let (x, y) = (i as f64 - 6.0, j as f64 - len as f64);
            let r = if y <= 0.0 {
                x.abs()
            } else {
                (x * x + y * y).sqrt()
            };
            DVec3::new(i as f64, j as f64, -k * r)
        },
        |_, _| 1,
    )
}

fn interior_edges(p: &Partitioned) -> usize {
    p.partition
        .faces
        .iter()
        .map(|f| f.interior_edges.len())
        .sum()
}

#[test]
fn a_long_fading_crease_is_kept_inside_its_face_and_a_short_scar_is_pruned() {
    // Crease 6 edges long from the free boundary: one face, the crease kept inside it.
    let p = run(&fading_crease(6), &PartitionOptions::default());
    assert_eq!(faces(&p), 1, "{:?}", p.features.counts());
    assert!(interior_edges(&p) >= 6, "interior {}", interior_edges(&p));
    // Crease 1 edge long: shorter than 3 median edge lengths, pruned as a scar.
    let p = run(&fading_crease(1), &PartitionOptions::default());
    assert_eq!(faces(&p), 1);
    assert!(p.partition.scars_pruned >= 1, "{:?}", p.features.counts());
    assert_eq!(interior_edges(&p), 0);
}

fn tube(nx: usize, ny: usize, r: f64, len: f64) -> SurfaceView {
    grid(
        nx,
        ny,
        true,
        |i, j| {
            let t = i as f64 / nx as f64 * std::f64::consts::TAU;
            DVec3::new(r * t.cos(), r * t.sin(), j as f64 * len / ny as f64)
        },
        |_, _| 1,
    )
}

#[test]
fn a_tube_without_sharp_edges_is_cut_into_disks() {
    let v = tube(24, 20, 25.0, 150.0);
    let p = run(&v, &PartitionOptions::default());
    assert!(p.features.counts().cut > 0);
    assert!(faces(&p) >= 2);
    for f in &p.partition.faces {
        assert_eq!(f.status, FaceStatus::Disk);
        assert_eq!(f.loops.len(), 1, "each piece is a disk");
    }
}

#[test]
fn a_closed_cube_gives_six_faces_without_cuts() {
    // six 4×4 grids glued at shared nodes: build by welding coincident nodes.
    let mut v = SurfaceView::default();
    let mut index: BTreeMap<[i64; 3], u32> = BTreeMap::new();
    let n = 4;
    let mut node = |p: DVec3, v: &mut SurfaceView| {
        let k = [
            (p.x * 1e6).round() as i64,
            (p.y * 1e6).round() as i64,
            (p.z * 1e6).round() as i64,
        ];
        *index.entry(k).or_insert_with(|| {
            v.positions.push(p);
            v.node_labels.push(v.positions.len() as u64);
            (v.positions.len() - 1) as u32
        })
    };
    // each cube face: origin o, axes u, w with u × w pointing outwards
    let sides = [
        (DVec3::ZERO, DVec3::Y, DVec3::X),
        (DVec3::Z, DVec3::X, DVec3::Y),
        (DVec3::ZERO, DVec3::X, DVec3::Z),
        (DVec3::Y, DVec3::Z, DVec3::X),
        (DVec3::ZERO, DVec3::Z, DVec3::Y),
        (DVec3::X, DVec3::Y, DVec3::Z),
    ];
    for (o, u, w) in sides {
        for j in 0..n {
            for i in 0..n {
                let p =
                    |a: usize, b: usize| o + u * (a as f64 / n as f64) + w * (b as f64 / n as f64);
                let c = [
                    node(p(i, j), &mut v),
                    node(p(i + 1, j), &mut v),
                    node(p(i + 1, j + 1), &mut v),
                    node(p(i, j + 1), &mut v),
                ];
                v.elems.push(Face { n: c.map(NodeIdx) });
                v.elem_labels.push(v.elems.len() as u64);
                v.parts.push(1);
                v.kinds.push(ShellKind::Quad4);
            }
        }
    }
    let p = run(&v, &PartitionOptions::default());
    assert_eq!(faces(&p), 6);
    assert_eq!(p.features.counts().cut, 0);
    assert_eq!(p.features.counts().u_strong, 12 * n);
    assert_eq!(p.partition.corners.len(), 8);
    assert_eq!(p.partition.vedges.len(), 12);
    assert!(p.partition.faces.iter().all(|f| f.loops.len() == 1));
}

#[test]
fn frozen_edges_are_features_and_their_ends_are_corners() {
    // flat 10×6; the left side's lower half frozen (as if shared with elements outside the patch)
    let v = folded(0.0);
    let label = |i: usize, j: usize| (j * 11 + i) as u32;
    let mut frozen_edges: Vec<[NodeIdx; 2]> = (0..3)
        .map(|j| {
            let (a, b) = (label(0, j), label(0, j + 1));
            [NodeIdx(a.min(b)), NodeIdx(a.max(b))]
        })
        .collect();
    frozen_edges.sort_unstable();
    let mut frozen = vec![false; v.positions.len()];
    for e in &frozen_edges {
        for n in e {
            frozen[n.idx()] = true;
        }
    }
    let mut hard = vec![false; v.positions.len()];
    hard[label(5, 3) as usize] = true; // an interior node referenced by a connector
    let input = PartitionInput {
        view: &v,
        frozen_edges: &frozen_edges,
        frozen: &frozen,
        hard: &hard,
        clue_edges: &[],
    };
    let p = partition(&input, &PartitionOptions::default());
    check(&input, &p).unwrap();
    assert_eq!(p.features.counts().frozen, 3);
    // the frozen/free change at (0,3) is a corner
    assert!(p.partition.corners.contains(&NodeIdx(label(0, 3))));
    assert_eq!(p.partition.faces[0].hard_points, vec![NodeIdx(label(5, 3))]);
    let r = report(&input, &p, false);
    assert_eq!(r.frozen_nodes, 4);
    assert_eq!(r.hard_nodes, 1);
}

#[test]
fn the_result_does_not_depend_on_the_thread_count() {
    let v = orphan_remesh::generate::panel_assembly(&orphan_remesh::generate::PanelOptions {
        shells: 60_000,
        ..Default::default()
    });
    let go = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let input = PartitionInput::whole(&v);
            let p = partition(&input, &PartitionOptions::default());
            serde_json::to_string(&report(&input, &p, true)).unwrap()
        })
    };
    assert_eq!(go(1), go(2));
}

// ---------------------------------------------------------------------------------------------
// Stage snapshots

fn hist(values: impl Iterator<Item = f64>, edges: &[f64]) -> String {
    let mut c = vec![0usize; edges.len() + 1];
    for v in values {
        let k = edges.iter().position(|&e| v < e).unwrap_or(edges.len());
        c[k] += 1;
    }
    let mut s = String::new();
    for (k, n) in c.iter().enumerate() {
        let lo = if k == 0 { 0.0 } else { edges[k - 1] };
        match edges.get(k) {
            Some(hi) => {
                let _ = write!(s, "[{lo},{hi}):{n} ");
            }
            None => {
                let _ = write!(s, "[{lo},):{n}");
            }
        }
    }
    s
}

fn sig(x: f64) -> String {
    format!("{:.4e}", x)
}

fn stage_summaries(view: &SurfaceView) -> (String, String, String) {
    let input = PartitionInput::whole(view);
    let p = partition(&input, &PartitionOptions::default());
    check(&input, &p).expect("partition invariants");
    let r = &p.facets.report;
    let facets = format!(
        "elements: {}\nfacets: {}\nquads_split: {}\nwarped: {}\nzero_area: {}\nrepeated_nodes: {}\ndropped: {}\narea: {}\nshape (4√3A/Σl²): {}\n",
        r.elements,
        r.facets,
        r.quads_split,
        r.warped.len(),
        r.zero_area.len(),
        r.repeated_nodes.len(),
        r.dropped.len(),
        sig(p.facets.area.iter().sum()),
        hist(
            p.facets.tris.iter().map(|t| {
                let q = |n: NodeIdx| view.positions[n.idx()];
                orphan_remesh::systems::facets::tri_shape(q(t[0]), q(t[1]), q(t[2]))
            }),
            &[0.2, 0.5, 0.8, 0.95]
        )
    );
    let c = p.features.counts();
    let two: Vec<f64> = (0..p.mesh.len())
        .filter(|&k| p.mesh.count(k) == 2)
        .map(|k| p.features.dihedral[k])
        .collect();
    let features = format!(
        "edges: {}\nu_strong: {}\nl_strong: {}\nclue: {}\nfree: {}\nfrozen: {}\nnon_manifold: {}\npart_change: {}\ncut: {}\ncone_nodes: {}\ndihedral (deg, two-facet edges): {}\n",
        p.mesh.len(),
        c.u_strong,
        c.l_strong,
        c.clue,
        c.free,
        c.frozen,
        c.non_manifold,
        c.part_change,
        c.cut,
        p.features.cone_nodes.len(),
        hist(two.into_iter(), &[1.0, 5.0, 20.0, 40.0, 90.0])
    );
    let part = &p.partition;
    let mut loops: BTreeMap<usize, usize> = BTreeMap::new();
    for f in &part.faces {
        *loops.entry(f.loops.len()).or_default() += 1;
    }
    let mut sizes: Vec<usize> = part.faces.iter().map(|f| f.facets.len()).collect();
    sizes.sort_unstable_by(|a, b| b.cmp(a));
    sizes.truncate(8);
    let faces = format!(
        "faces: {}\nnot_disks: {}\nfaces_by_loop_count: {:?}\nlargest_faces_facets: {:?}\nloops: {}\nvirtual_edges: {} (closed {}, interior {})\ncorners: {}\nconcave_corners: {}\ninterior_edges: {}\nscars_pruned: {}\ncut_rounds: {}\ntotal_area: {}\n",
        part.faces.len(),
        part.faces.iter().filter(|f| f.status != FaceStatus::Disk).count(),
        loops,
        sizes,
        part.loops.len(),
        part.vedges.len(),
        part.vedges.iter().filter(|v| v.closed).count(),
        part.vedges.iter().filter(|v| v.interior).count(),
        part.corners.len(),
        part.loops.iter().map(|l| l.concave as usize).sum::<usize>(),
        part.faces.iter().map(|f| f.interior_edges.len()).sum::<usize>(),
        part.scars_pruned,
        part.cut_rounds,
        sig(part.faces.iter().map(|f| f.area).sum()),
    );
    (facets, features, faces)
}

fn snapshot_stages(name: &str, path: &std::path::Path) {
    let deck = orphan_remesh::io::read(path).unwrap_or_else(|e| panic!("{e}"));
    let view = SurfaceView::of_deck(&deck);
    let (facets, features, faces) = stage_summaries(&view);
    common::snapshot_settings().bind(|| {
        insta::assert_snapshot!(format!("partition_facets__{name}"), facets);
        insta::assert_snapshot!(format!("partition_features__{name}"), features);
        insta::assert_snapshot!(format!("partition_faces__{name}"), faces);
    });
}

#[test]
fn stage_snapshots_of_the_fixtures() {
    for rel in [
        "real/W1000BOstat.dat",
        "real/wingbox_stitched_together-000.bdf",
        "quality/mixed_plate.bdf",
        "quality/warped_patch.bdf",
        "quality/collapsed.bdf",
        "lsdyna/sets_welds.k",
        "meshfiles/two_solids.stl",
    ] {
        let name = rel.replace('/', "_");
        snapshot_stages(&name, &common::fixture(rel));
    }
}

fn shared(file: &str) {
    let Some(dir) = common::shared_data() else {
        return;
    };
    snapshot_stages(&format!("shared_{file}"), &dir.join(file));
}

shared_data_tests!(shared);

#[test]
fn every_class_has_a_distinct_name() {
    let mut names: Vec<&str> = EdgeClass::FEATURES.iter().map(|c| c.name()).collect();
    names.sort_unstable();
    names.dedup();
    assert_eq!(names.len(), 9);
}

// ---------------------------------------------------------------------------------------------
// The command line

fn bin() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_orphan-remesh"))
}

#[test]
fn the_partition_command_prints_faces_loops_and_feature_classes_as_json() {
    let deck = common::fixture("real/W1000BOstat.dat");
    let dir = tempfile::tempdir().unwrap();
    let vtk = dir.path().join("p.vtk");
    let out = bin()
        .args([
            "partition",
            "--json",
            "--members",
            "--patch",
            "pid:1,2",
            "--vtk",
        ])
        .arg(&vtk)
        .arg(&deck)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["schema"], "orphan-remesh.partition/1");
    for k in [
        "u_strong",
        "l_strong",
        "clue",
        "free",
        "frozen",
        "non_manifold",
        "part_change",
        "cut",
    ] {
        assert!(j["feature_edges"][k].is_u64(), "{k}");
    }
    // a patch of two parts inside the deck: frozen edges where it meets the rest
    assert!(j["feature_edges"]["frozen"].as_u64().unwrap() > 0);
    assert!(j["frozen_nodes"].as_u64().unwrap() > 0);
    assert!(j["hard_nodes"].is_u64());
    let faces = j["faces"].as_array().unwrap();
    assert!(!faces.is_empty());
    let mut members: Vec<u64> = Vec::new();
    let mut facets = 0;
    for f in faces {
        let part = f["part"].as_u64().unwrap();
        assert!(part == 1 || part == 2);
        facets += f["facets"].as_u64().unwrap();
        let loops = f["loops"].as_array().unwrap();
        assert!(!loops.is_empty());
        for l in loops {
            assert!(l["nodes"].as_u64().unwrap() >= 3 && l["length"].as_f64().unwrap() > 0.0);
        }
        members.extend(
            f["elements"]
                .as_array()
                .unwrap()
                .iter()
                .map(|e| e.as_u64().unwrap()),
        );
    }
    assert_eq!(facets, j["facets"]["facets"].as_u64().unwrap());
    members.sort_unstable();
    members.dedup();
    assert_eq!(
        members.len() as u64,
        j["patch"]["elements"].as_u64().unwrap()
    );
    let text = std::fs::read_to_string(&vtk).unwrap();
    assert!(text.contains("SCALARS FaceId int 1") && text.contains("SCALARS FeatureClass int 1"));
}

#[test]
fn the_partition_command_reads_definitions_and_options_override_them() {
    let deck = common::fixture("real/W1000BOstat.dat");
    let dir = tempfile::tempdir().unwrap();
    let defs = dir.path().join("d.toml");
    std::fs::write(&defs, "patch = \"pid:3\"\nfeature_angle = 60.0\n").unwrap();
    let run = |extra: &[&str]| -> serde_json::Value {
        let out = bin()
            .args(["partition", "--json", "--defs"])
            .arg(&defs)
            .args(extra)
            .arg(&deck)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let a = run(&[]);
    assert_eq!(a["patch"]["parts"], serde_json::json!([3]));
    let b = run(&["--feature-angle", "20"]);
    assert!(
        b["feature_edges"]["u_strong"].as_u64() > a["feature_edges"]["u_strong"].as_u64(),
        "a lower feature angle finds more strong edges"
    );
    let c = run(&["--patch", "all"]);
    assert!(c["patch"]["parts"].as_array().unwrap().len() > 1);
}

#[test]
fn bad_partition_input_is_an_error_that_names_the_problem() {
    let deck = common::fixture("real/W1000BOstat.dat");
    let out = bin()
        .args(["partition", "--patch", "pid:999"])
        .arg(&deck)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("pid:999") && e.contains("part ids"), "{e}");
    let out = bin()
        .args(["partition", "--patch", "box:1,2"])
        .arg(&deck)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let dir = tempfile::tempdir().unwrap();
    let defs = dir.path().join("d.toml");
    std::fs::write(&defs, "feature_angel = 30\n").unwrap();
    let out = bin()
        .args(["partition", "--defs"])
        .arg(&defs)
        .arg(&deck)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("d.toml") && e.contains("feature_angel"), "{e}");
}

#[test]
fn a_run_on_a_deck_commits_faces_loops_and_edges_as_entities() {
    use orphan_remesh::systems::partition::{
        options_from, run as run_deck, FeatureEdge, NodeLoop, VirtualEdge, VirtualFace,
    };
    let mut deck = orphan_remesh::io::read(&common::fixture("real/W1000BOstat.dat")).unwrap();
    let defs = orphan_remesh::defs::MeshDefinitions {
        patch: "pid:1,2".into(),
        ..Default::default()
    };
    let r = run_deck(&mut deck, &defs, &options_from(&defs)).unwrap();
    let counts = r.commit.expect("committed");
    let w = &deck.world;
    assert_eq!(
        w.query::<&VirtualFace>().iter().count(),
        r.result.partition.faces.len()
    );
    assert_eq!(
        w.query::<&NodeLoop>().iter().count(),
        r.result.partition.loops.len()
    );
    assert_eq!(
        w.query::<&VirtualEdge>().iter().count(),
        counts.virtual_edges
    );
    assert_eq!(
        w.query::<&FeatureEdge>().iter().count(),
        r.result.features.counts().total()
    );
    for (e, f) in w.query::<(hecs::Entity, &VirtualFace)>().iter() {
        assert!(!f.loops.is_empty());
        for &l in &f.loops {
            let lp = w.get::<&NodeLoop>(l).unwrap();
            assert_eq!(lp.face, e);
        }
        let outer = w.get::<&NodeLoop>(f.loops[0]).unwrap();
        assert!(outer.outer);
    }
    // a second run replaces the entities
    let r2 = run_deck(&mut deck, &defs, &options_from(&defs)).unwrap();
    assert_eq!(
        deck.world.query::<&VirtualFace>().iter().count(),
        r2.result.partition.faces.len()
    );
}

// ---------------------------------------------------------------------------------------------
// Robustness

/// Random soups: arbitrary connectivity (non-manifold fans, repeated corners, bow-ties, flipped
/// elements), coincident and collinear nodes, a few NaN or huge coordinates. The partitioner must
/// not panic, and its invariants must hold whenever the coordinates are finite.
#[test]
fn random_soups_never_panic_and_keep_the_invariants() {
    let mut rng = common::Rng(0x5EED_1234_ABCD_0001);
    let mut nonfinite_runs = 0;
    for round in 0..300 {
        let n_nodes = 3 + (rng.next() % 40) as usize;
        let n_elems = 1 + (rng.next() % 60) as usize;
        let grid = 1 + rng.next() % 6;
        let mut v = SurfaceView::default();
        let mut finite = true;
        for i in 0..n_nodes {
            let mut c = || ((rng.next() % (grid * 4)) as f64) * 0.5;
            let mut p = DVec3::new(c(), c(), c());
            if round % 7 == 0 && rng.next().is_multiple_of(15) {
                p.x = if rng.next().is_multiple_of(2) {
                    f64::NAN
                } else {
                    1e300
                };
                finite &= p.x.is_finite();
            }
            v.positions.push(p);
            v.node_labels.push(i as u64 + 1);
        }
        for e in 0..n_elems {
            let k = if rng.next().is_multiple_of(3) { 3 } else { 4 };
            let mut n = [NodeIdx::INVALID; 4];
            for c in n.iter_mut().take(k) {
                *c = NodeIdx((rng.next() % n_nodes as u64) as u32);
            }
            v.elems.push(Face { n });
            v.elem_labels.push(e as u64 + 1);
            v.parts.push(1 + rng.next() % 2);
            v.kinds.push(if k == 3 {
                ShellKind::Tria3
            } else {
                ShellKind::Quad4
            });
        }
        let input = PartitionInput::whole(&v);
        let p = std::panic::catch_unwind(|| {
            let o = PartitionOptions::default();
            // the debug-build check inside `partition` panics on a broken invariant
            partition(&input, &o)
        })
        .unwrap_or_else(|_| panic!("round {round} panicked"));
        if finite {
            check(&input, &p).unwrap_or_else(|e| panic!("round {round}: {e}"));
        } else {
            nonfinite_runs += 1;
        }
        let _ = report(&input, &p, true);
    }
    assert!(nonfinite_runs > 0, "the corpus has non-finite coordinates");
}

#[test]
fn a_face_a_later_stage_cannot_use_can_be_cut_again() {
    use orphan_remesh::systems::partition::recut;
    let v = folded(0.0);
    let input = PartitionInput::whole(&v);
    let mut p = partition(&input, &PartitionOptions::default());
    assert_eq!(faces(&p), 1);
    let made = recut(&input, &mut p, &[0], &PartitionOptions::default());
    assert!(made > 0);
    assert_eq!(faces(&p), 2);
    assert_eq!(p.features.counts().cut, made);
    check(&input, &p).unwrap();
    assert!(p.partition.faces.iter().all(|f| f.loops.len() == 1));
}
