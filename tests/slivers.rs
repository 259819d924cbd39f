//! Sliver strips (virtual topology before the flattening): a face narrower than a fraction of
//! the target size between two feature chains joins a neighbour face, and the remesh of the
//! result has no slivers across it.

mod common;

use std::fmt::Write as _;

use glam::DVec3;
use orphan_remesh::quality::tri_scaled_jacobian;
use orphan_remesh::systems::features::EdgeClass;
use orphan_remesh::systems::partition::{
    check, collapse_slivers, partition, PartitionInput, PartitionOptions,
};
use orphan_remesh::systems::remesh::{assemble, remesh_faces, FaceOutcome, RemeshOptions};
use orphan_remesh::view::SurfaceView;

/// A Z-shaped step extruded along y over 8 unit cells: a wall at x = 0 down from z = 6 to 0,
/// a strip at z = 0 from x = 0 to `w`, a wall at x = `w` down to z = −6, in unit cells (the
/// strip one cell of width `w`). The walls meet the strip at 90°: three faces.
fn z_step(w: f64) -> SurfaceView {
    let profile: Vec<(f64, f64)> = (0..=6)
        .map(|i| (0.0, 6.0 - i as f64))
        .chain((0..=6).map(|i| (w, -(i as f64))))
        .collect();
    common::quad_grid(profile.len(), 9, |i, j| {
        DVec3::new(profile[i].0, j as f64, profile[i].1)
    })
}

#[test]
fn a_strip_narrower_than_the_sliver_width_joins_a_neighbour_face() {
    let view = z_step(0.01);
    let input = PartitionInput::whole(&view);
    let opts = PartitionOptions::default();
    let mut p = partition(&input, &opts);
    assert_eq!(p.partition.faces.len(), 3, "two walls and the strip");
    let r = collapse_slivers(&input, &mut p, 0.05, &opts);
    check(&input, &p).expect("invariants after the collapse");
    assert_eq!(r.strips, 1);
    assert_eq!(r.facets, 16, "the strip's 8 quads, two facets each");
    assert_eq!(r.features_dropped, 8, "one of its two chains, 8 edges long");
    assert!((r.max_height - 0.01).abs() < 1e-9, "{}", r.max_height);
    assert_eq!(
        p.partition.faces.len(),
        2,
        "the strip is part of a wall now"
    );
    // the whole strip went: no end edges, and every strip facet is marked
    assert!(!p.features.class.contains(&EdgeClass::Sliver));
    assert_eq!(p.features.collapsed.iter().filter(|&&c| c).count(), 16);
    // the chain that stays is the other wall's, still a dihedral feature
    let sharp = p
        .features
        .class
        .iter()
        .filter(|c| matches!(c, EdgeClass::UStrong | EdgeClass::LStrong))
        .count();
    assert_eq!(sharp, 8);
}

#[test]
fn a_strip_wider_than_the_sliver_width_is_left_alone() {
    let view = z_step(0.2);
    let input = PartitionInput::whole(&view);
    let opts = PartitionOptions::default();
    let mut p = partition(&input, &opts);
    let before = p.partition.facet_face.clone();
    let r = collapse_slivers(&input, &mut p, 0.05, &opts);
    assert_eq!(r.strips, 0);
    assert_eq!(r.facets, 0);
    assert_eq!(p.partition.facet_face, before);
    assert!(p.features.collapsed.is_empty());
    // width 0 is off
    let r = collapse_slivers(&input, &mut p, 0.0, &opts);
    assert_eq!((r.strips, r.width), (0, 0.0));
}

/// Remesh the step at size 1 with the given sliver ratio: (strips collapsed, triangles, worst
/// and mean scaled Jacobian, faces failed).
fn remesh_step(w: f64, sliver_ratio: f64) -> (usize, usize, f64, f64, usize) {
    let view = z_step(w);
    let input = PartitionInput::whole(&view);
    let mut p = partition(&input, &PartitionOptions::default());
    let o = RemeshOptions {
        size: 1.0,
        sliver_ratio,
        ..Default::default()
    };
    let r = remesh_faces(&input, &mut p, &o);
    let failed = r
        .faces
        .iter()
        .filter(|f| matches!(f, FaceOutcome::Failed(_)))
        .count();
    let pm = assemble(&p, &r.discretized.edges, &r.faces, |_| true);
    let (mut min, mut sum) = (f64::INFINITY, 0.0);
    for e in &pm.elems {
        let s = tri_scaled_jacobian([0, 1, 2].map(|k| pm.position(e[k] as usize, &view.positions)));
        min = min.min(s);
        sum += s;
    }
    (
        r.slivers.strips,
        pm.elems.len(),
        min,
        sum / pm.elems.len().max(1) as f64,
        failed,
    )
}

#[test]
fn the_remesh_of_a_collapsed_strip_has_no_slivers_across_it() {
    let (strips, tris, min, mean, failed) = remesh_step(0.01, 0.05);
    eprintln!("collapsed: {tris} triangles, SJ {min:.3} / {mean:.3}");
    assert_eq!((strips, failed), (1, 0));
    assert!(
        min > 0.5 && mean > 0.9,
        "{tris} triangles, SJ {min:.3} / {mean:.3}"
    );
    // two 6 × 8 walls at size 1: about 2 · 96 triangles, within 30 %
    assert!((134..=250).contains(&tris), "{tris} triangles");
    // with the stage off the strip is meshed at its own width and the walls grade up from it
    let (strips_off, tris_off, min_off, mean_off, failed) = remesh_step(0.01, 0.0);
    eprintln!("off: {tris_off} triangles, SJ {min_off:.3} / {mean_off:.3}");
    assert_eq!((strips_off, failed), (0, 0));
    assert!(
        tris_off > 10 * tris && min_off < min,
        "{tris_off} triangles, SJ min {min_off:.3}"
    );
}

/// What the collapse does to a view at sliver widths `widths`: faces before and after, strips,
/// facets, dropped edges, widest facet (3 significant digits) and the end edges made.
fn summary(view: &SurfaceView, widths: &[(&str, f64)]) -> String {
    let input = PartitionInput::whole(view);
    let opts = PartitionOptions::default();
    let mut out = String::new();
    for &(name, w) in widths {
        let mut p = partition(&input, &opts);
        let before = p.partition.faces.len();
        let r = collapse_slivers(&input, &mut p, w, &opts);
        check(&input, &p).expect("invariants after the collapse");
        let ends = p
            .features
            .class
            .iter()
            .filter(|&&c| c == EdgeClass::Sliver)
            .count();
        let _ = writeln!(
            out,
            "{name}: faces {before} -> {}; strips {}, facets {}, feature edges dropped {}, widest {:.3e}, ends {ends}",
            p.partition.faces.len(),
            r.strips,
            r.facets,
            r.features_dropped,
            r.max_height
        );
    }
    out
}

#[test]
fn sliver_snapshot_of_generated_steps() {
    let mut out = String::new();
    for w in [0.01, 0.03, 0.2] {
        let _ = writeln!(out, "Z step, strip {w} wide, size 1");
        out += &summary(&z_step(w), &[("ratio 0.05", 0.05), ("ratio 0.25", 0.25)]);
    }
    common::snapshot_settings().bind(|| insta::assert_snapshot!("slivers_z_steps", out));
}

/// The collapse on a shared deck at 5 % of 0.5×, 1× and 2× its median edge length (the remesh
/// default at the sweep's sizes).
fn shared(file: &str) {
    let Some(dir) = common::shared_data() else {
        return;
    };
    let deck = orphan_remesh::io::read(&dir.join(file)).unwrap_or_else(|e| panic!("{e}"));
    let view = SurfaceView::of_deck(&deck);
    let mut lengths: Vec<f64> = view
        .elems
        .iter()
        .flat_map(|f| {
            let c = f.corners();
            (0..c.len())
                .map(|k| {
                    (view.positions[c[(k + 1) % c.len()].idx()] - view.positions[c[k].idx()])
                        .length()
                })
                .collect::<Vec<_>>()
        })
        .collect();
    lengths.sort_by(f64::total_cmp);
    let median = lengths[lengths.len() / 2];
    let out = summary(
        &view,
        &[
            ("H 0.5x", 0.05 * 0.5 * median),
            ("H 1x", 0.05 * median),
            ("H 2x", 0.05 * 2.0 * median),
        ],
    );
    common::snapshot_settings()
        .bind(|| insta::assert_snapshot!(format!("slivers__shared_{file}"), out));
}

shared_data_tests!(shared);
