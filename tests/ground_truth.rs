//! Ground truth: generated parts whose CAD faces are known (`orphan_remesh::shapes`) are
//! partitioned exactly into their faces where the CAD edges are sharp; fillets are merged or kept
//! according to the thresholds, and these tests say which.

mod common;

use std::collections::BTreeSet;
use std::fmt::Write as _;

use orphan_remesh::shapes::{self, LBracketOptions, Shape};
use orphan_remesh::systems::faces::FaceStatus;
use orphan_remesh::systems::features::FeatureOptions;
use orphan_remesh::systems::partition::{
    check, partition, PartitionInput, PartitionOptions, Partitioned,
};

fn run(s: &Shape, opts: &PartitionOptions) -> Partitioned {
    let input = PartitionInput::whole(&s.view);
    let p = partition(&input, opts);
    check(&input, &p).unwrap_or_else(|e| panic!("{}: {e}", s.name));
    p
}

/// The CAD faces each partition face covers.
fn cad_sets(s: &Shape, p: &Partitioned) -> Vec<BTreeSet<u32>> {
    p.partition
        .faces
        .iter()
        .map(|f| {
            f.facets
                .iter()
                .map(|&x| s.cad_face[p.facets.elem[x as usize].0 as usize])
                .collect()
        })
        .collect()
}

/// Every partition face is exactly one CAD face (all its elements), and every CAD face is one
/// partition face, with the CAD face's number of loops.
fn assert_exact(s: &Shape, p: &Partitioned) {
    let sets = cad_sets(s, p);
    assert_eq!(
        sets.len(),
        s.cad_faces.len(),
        "{}: {} faces for {} CAD faces: {:?}",
        s.name,
        sets.len(),
        s.cad_faces.len(),
        sets
    );
    let mut seen = BTreeSet::new();
    for (fid, set) in sets.iter().enumerate() {
        assert_eq!(
            set.len(),
            1,
            "{}: face {fid} spans CAD faces {set:?}",
            s.name
        );
        let c = *set.iter().next().unwrap();
        assert!(seen.insert(c), "{}: CAD face {c} split", s.name);
        let f = &p.partition.faces[fid];
        assert_eq!(
            f.loops.len(),
            s.cad_faces[c as usize].loops,
            "{}: loops of CAD face {}",
            s.name,
            s.cad_faces[c as usize].name
        );
        assert_eq!(f.status, FaceStatus::Disk, "{}: face {fid}", s.name);
        // every element of the CAD face is in this face
        let n_cad = s.cad_face.iter().filter(|&&x| x == c).count();
        let mut elems: Vec<u32> = f
            .facets
            .iter()
            .map(|&x| p.facets.elem[x as usize].0)
            .collect();
        elems.sort_unstable();
        elems.dedup();
        assert_eq!(elems.len(), n_cad, "{}: CAD face {c}", s.name);
    }
    assert_eq!(p.features.counts().cut, 0, "{}: no cut needed", s.name);
}

fn shape(name: &str) -> Shape {
    shapes::all()
        .into_iter()
        .find(|s| s.name == name)
        .unwrap_or_else(|| panic!("no shape {name}"))
}

#[test]
fn shapes_with_sharp_edges_are_partitioned_exactly_into_their_cad_faces() {
    for s in shapes::all() {
        if s.cad_edges.iter().all(|e| e.sharp) && s.name != "tube" {
            let p = run(&s, &PartitionOptions::default());
            assert_exact(&s, &p);
        }
    }
}

#[test]
fn the_plate_with_holes_is_one_face_with_four_loops_outer_first() {
    let s = shape("plate_with_holes");
    let p = run(&s, &PartitionOptions::default());
    assert_exact(&s, &p);
    let f = &p.partition.faces[0];
    let outer = &p.partition.loops[f.loops[0] as usize];
    assert!(outer.outer);
    // the outer rectangle: 600 mm long, 4 corners
    assert!((outer.length - 600.0).abs() < 1.0, "{}", outer.length);
    assert_eq!(outer.corners, 4);
    for &l in &f.loops[1..] {
        let l = &p.partition.loops[l as usize];
        assert!(l.area < outer.area && !l.outer);
    }
}

#[test]
fn the_box_with_a_rib_splits_its_walls_at_the_t_junctions() {
    let s = shape("box_with_rib");
    let p = run(&s, &PartitionOptions::default());
    assert_exact(&s, &p);
    let c = p.features.counts();
    // the rib meets the walls at non-manifold edges (that class takes priority over part change)
    assert!(c.non_manifold > 0);
    let rib: Vec<u64> = p
        .partition
        .faces
        .iter()
        .map(|f| f.part)
        .filter(|&x| x == 2)
        .collect();
    assert_eq!(rib.len(), 1, "the rib (part 2) is one face");
    // a T-junction end node has three virtual edges: the box corners and rib ends are corners
    assert!(p.partition.corners.len() >= 8 + 4);
}

#[test]
fn the_door_panel_keeps_both_bead_outlines_and_its_holes() {
    let s = shape("door_panel");
    let p = run(&s, &PartitionOptions::default());
    assert_exact(&s, &p);
    // rounded bead corners do not make corners: each bead outline is one closed virtual edge
    let closed = p.partition.vedges.iter().filter(|v| v.closed).count();
    assert!(closed >= 4, "closed virtual edges {closed}");
}

#[test]
fn a_tube_is_cut_into_disks() {
    let s = shape("tube");
    let p = run(&s, &PartitionOptions::default());
    assert!(p.features.counts().cut > 0);
    assert!(p.partition.faces.len() >= 2);
    for f in &p.partition.faces {
        assert_eq!(f.status, FaceStatus::Disk);
        assert_eq!(f.loops.len(), 1);
    }
}

#[test]
fn a_fillet_of_fifteen_degree_rows_is_merged_at_the_default_angle_and_kept_at_fourteen() {
    // default fillet: radius 10, 6 rows of 15° each (tangent lines 7.5°)
    let s = shape("l_bracket_fillet");
    let p = run(&s, &PartitionOptions::default());
    assert_eq!(
        p.partition.faces.len(),
        1,
        "merged: 15° rows are below the weak 20°"
    );
    assert_eq!(cad_sets(&s, &p)[0].len(), 3);
    // feature angle 25° (weak 12.5°): the rows are candidates but all equal, no ridge: merged
    let o = PartitionOptions {
        features: FeatureOptions::with_feature_angle(25.0),
        ..Default::default()
    };
    assert_eq!(run(&s, &o).partition.faces.len(), 1);
    // feature angle 14°: the five inner fillet lines are strong: leg+row, 4 strips, row+leg
    let o = PartitionOptions {
        features: FeatureOptions::with_feature_angle(14.0),
        ..Default::default()
    };
    let p = run(&s, &o);
    assert_eq!(p.partition.faces.len(), 6);
    let legs: Vec<usize> = cad_sets(&s, &p)
        .iter()
        .filter(|set| set.len() == 2)
        .map(|set| set.len())
        .collect();
    assert_eq!(legs.len(), 2, "each leg with its neighbouring fillet row");
}

#[test]
fn a_two_row_fillet_keeps_its_sharp_middle_line() {
    // radius 10, 2 rows: 45° in the middle (strong), 22.5° tangent lines (weak, parallel to a
    // sharper line: not ridges, not continuations): two faces meeting at the middle line
    let s = shapes::l_bracket(LBracketOptions {
        rows: 2,
        ..Default::default()
    })
    .unwrap();
    let p = run(&s, &PartitionOptions::default());
    assert_eq!(p.partition.faces.len(), 2);
    assert_eq!(p.features.counts().l_strong, 0);
    for set in cad_sets(&s, &p) {
        assert_eq!(set.len(), 2, "a leg and half the fillet: {set:?}");
    }
}

#[test]
fn a_shallow_sharp_bend_is_kept_as_a_locally_strong_line() {
    // a sharp 30° bend: between weak and strong, a straight ridge: l_strong, two faces
    let s = shapes::l_bracket(LBracketOptions {
        radius: 0.0,
        angle_deg: 30.0,
        ..Default::default()
    })
    .unwrap();
    let p = run(&s, &PartitionOptions::default());
    assert_exact(&s, &p);
    assert!(p.features.counts().l_strong > 0);
    assert_eq!(p.features.counts().u_strong, 0);
}

#[test]
fn ground_truth_summary_snapshot() {
    let mut out = String::new();
    for s in shapes::all() {
        let p = run(&s, &PartitionOptions::default());
        let c = p.features.counts();
        let mut loops: Vec<usize> = p.partition.faces.iter().map(|f| f.loops.len()).collect();
        loops.sort_unstable();
        let _ = writeln!(
            out,
            "{}: cad_faces {} faces {} loops/face {:?} u_strong {} l_strong {} free {} non_manifold {} part_change {} cut {} corners {} virtual_edges {}",
            s.name,
            s.cad_faces.len(),
            p.partition.faces.len(),
            loops,
            c.u_strong,
            c.l_strong,
            c.free,
            c.non_manifold,
            c.part_change,
            c.cut,
            p.partition.corners.len(),
            p.partition.vedges.len()
        );
    }
    common::snapshot_settings().bind(|| insta::assert_snapshot!("ground_truth_partition", out));
}
