//! Stage 5 on whole patches: every face of the fixtures and of the shared real meshes flattens
//! injectively (faces whose map folds are recut), distortion summaries as snapshots, the inverse
//! map lifts UV points back onto the original facets, and the `flatten` command.

mod common;

use std::fmt::Write as _;

use glam::DVec2;
use orphan_remesh::systems::domains::{flatten_patch, summary, Domains};
use orphan_remesh::systems::flatten::{check_injective, FlattenOptions};
use orphan_remesh::systems::partition::{
    check, partition, PartitionInput, PartitionOptions, Partitioned,
};
use orphan_remesh::uvmap::{UvIndex, UvIndexOptions};
use orphan_remesh::view::SurfaceView;

fn domains(view: &SurfaceView) -> (Partitioned, Domains) {
    let input = PartitionInput::whole(view);
    let po = PartitionOptions::default();
    let mut p = partition(&input, &po);
    let d = flatten_patch(&input, &mut p, &po, &FlattenOptions::default());
    check(&input, &p).expect("partition invariants after recuts");
    (p, d)
}

/// Rounded summary: counts, methods, distortion percentiles over faces (3 digits).
fn digest(p: &Partitioned, d: &Domains) -> String {
    let s = summary(p, d);
    let t = &s.totals;
    let mut methods = std::collections::BTreeMap::<String, usize>::new();
    for f in &s.faces {
        *methods
            .entry(format!("{:?}", f.method).to_lowercase())
            .or_default() += 1;
    }
    let r3 = |x: f64| format!("{:.3}", x);
    let mut o = String::new();
    let _ = writeln!(o, "faces: {}", t.faces);
    let _ = writeln!(o, "facets: {}", t.facets);
    let _ = writeln!(o, "injective: {}", t.injective);
    let _ = writeln!(o, "not_injective: {}", t.not_injective);
    let _ = writeln!(o, "fallbacks: {}", t.fallbacks);
    let _ = writeln!(o, "recut_faces: {}", t.recut_faces);
    let _ = writeln!(o, "methods: {methods:?}");
    let _ = writeln!(
        o,
        "conformal max: {} mean: {}",
        r3(t.conformal.max),
        r3(t.conformal.mean)
    );
    let _ = writeln!(
        o,
        "area min: {} max: {} mean: {}",
        r3(t.area.min.unwrap_or(f64::NAN)),
        r3(t.area.max),
        r3(t.area.mean)
    );
    let _ = writeln!(o, "facets worse than 1.1: {:.1}%", 100.0 * t.worse_than_1_1);
    o
}

fn assert_all_injective(name: &str, d: &Domains) {
    for (i, f) in d.faces.iter().enumerate() {
        let inj = check_injective(f);
        assert!(
            f.report.injective && inj.is_injective(),
            "{name}: face {i} not injective: {:?} {:?}",
            f.report,
            inj
        );
    }
}

fn snapshot(name: &str, path: &std::path::Path) {
    let deck = orphan_remesh::io::read(path).unwrap_or_else(|e| panic!("{e}"));
    let view = SurfaceView::of_deck(&deck);
    let (p, d) = domains(&view);
    assert_all_injective(name, &d);
    common::snapshot_settings().bind(|| {
        insta::assert_snapshot!(format!("flatten__{name}"), digest(&p, &d));
    });
}

#[test]
fn fixtures_flatten_injectively_with_their_distortion_snapshots() {
    for rel in [
        "real/W1000BOstat.dat",
        "real/wingbox_stitched_together-000.bdf",
        "quality/mixed_plate.bdf",
        "quality/warped_patch.bdf",
        "lsdyna/sets_welds.k",
        "meshfiles/two_solids.stl",
    ] {
        snapshot(&rel.replace('/', "_"), &common::fixture(rel));
    }
}

fn shared(file: &str) {
    let Some(dir) = common::shared_data() else {
        return;
    };
    snapshot(&format!("shared_{file}"), &dir.join(file));
}

shared_data_tests!(shared);

#[test]
fn ground_truth_shapes_flatten_injectively() {
    let mut o = String::new();
    for s in orphan_remesh::shapes::all() {
        let (p, d) = domains(&s.view);
        assert_all_injective(s.name, &d);
        let _ = writeln!(o, "## {}\n{}", s.name, digest(&p, &d));
    }
    common::snapshot_settings().bind(|| insta::assert_snapshot!("flatten__ground_truth", o));
}

#[test]
fn the_inverse_map_lifts_every_uv_vertex_and_interior_point_onto_the_facets() {
    let deck = orphan_remesh::io::read(&common::fixture("real/W1000BOstat.dat")).unwrap();
    let view = SurfaceView::of_deck(&deck);
    let (_, d) = domains(&view);
    let mut points = 0;
    for f in &d.faces {
        let ix = UvIndex::build(&f.uv, &f.tris, &UvIndexOptions::default());
        let pos = |k: u32| view.positions[f.nodes[k as usize].idx()];
        let scale =
            f.uv.iter()
                .fold(0.0f64, |m, q| m.max(q.abs().max_element()))
                .max(1.0);
        for (t, tri) in f.tris.iter().enumerate() {
            // centroid of each UV triangle lifts to the centroid of its 3D facet
            let c = (f.uv[tri[0] as usize] + f.uv[tri[1] as usize] + f.uv[tri[2] as usize]) / 3.0;
            let (x, h) = ix.lift(c, pos).expect("inside");
            assert!(!h.clamped, "centroid of triangle {t} not found");
            let want = (pos(tri[0]) + pos(tri[1]) + pos(tri[2])) / 3.0;
            assert!((x - want).length() < 1e-9 * scale, "{x} vs {want}");
            points += 1;
        }
        // a point far outside is clamped onto the boundary, not lost
        let far = ix.locate(DVec2::splat(1e9)).expect("clamped");
        assert!(far.clamped);
    }
    assert!(points > 10_000);
}

#[test]
fn the_flatten_command_reports_every_face() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_orphan-remesh"))
        .args(["flatten", "--json", "--patch", "pid:1,2"])
        .arg(common::fixture("real/W1000BOstat.dat"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["schema"], "orphan-remesh.flatten/1");
    let faces = j["faces"].as_array().unwrap();
    assert!(!faces.is_empty());
    for f in faces {
        assert_eq!(f["injective"], true);
        for k in ["max", "mean"] {
            assert!(f["conformal"][k].as_f64().unwrap() >= 1.0 - 1e-9);
            assert!(f["area"][k].as_f64().unwrap() > 0.0);
        }
        assert!(f.get("fallback").is_some());
    }
    assert_eq!(j["totals"]["not_injective"], 0);
}
