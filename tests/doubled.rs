//! Doubled surfaces on shared nodes (a doubler: a second part's shells on the first part's
//! nodes, as car6's parts 1 and 6 are): the partition pairs the two layers' facets across each
//! edge of the doubled region ([`FacetMesh::pair_layers`]), so the region is one face per layer
//! instead of one face per facet, and the remesh gives both layers the same new elements on the
//! same nodes.
//!
//! [`FacetMesh::pair_layers`]: orphan_remesh::systems::features::FacetMesh::pair_layers

use std::collections::{HashMap, HashSet};
use std::fmt::Write as _;

use orphan_remesh::defs::{ElementKind, MeshDefinitions};
use orphan_remesh::pipeline;
use orphan_remesh::view::SurfaceView;

/// An LS-DYNA deck: a gently curved panel of `n` × `n` quads of side 10 (part 1) and, on the same
/// nodes, copies of the quads with both indices in `lo..hi` (part 2).
fn doubler_deck(n: usize, lo: usize, hi: usize) -> String {
    let mut s = String::from("*KEYWORD\n*NODE\n");
    let id = |i: usize, j: usize| 1 + i + j * (n + 1);
    for j in 0..=n {
        for i in 0..=n {
            let (x, y) = (10.0 * i as f64, 10.0 * j as f64);
            let z = 0.002 * (x - 40.0) * (x - 40.0);
            writeln!(s, "{},{x},{y},{z}", id(i, j)).unwrap();
        }
    }
    s.push_str("*ELEMENT_SHELL\n");
    let mut e = 1;
    let mut quad = |s: &mut String, pid: u32, i: usize, j: usize| {
        writeln!(
            s,
            "{e},{pid},{},{},{},{}",
            id(i, j),
            id(i + 1, j),
            id(i + 1, j + 1),
            id(i, j + 1)
        )
        .unwrap();
        e += 1;
    };
    for j in 0..n {
        for i in 0..n {
            quad(&mut s, 1, i, j);
        }
    }
    for j in lo..hi {
        for i in lo..hi {
            quad(&mut s, 2, i, j);
        }
    }
    s.push_str("*PART\npanel\n1,1,1\n*PART\ndoubler\n2,1,1\n*END\n");
    s
}

#[test]
fn a_doubler_on_shared_nodes_is_one_face_per_layer_and_keeps_sharing_its_nodes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("doubler.k");
    std::fs::write(&path, doubler_deck(8, 2, 6)).unwrap();
    let mut deck = orphan_remesh::io::read(&path).unwrap();
    let defs = MeshDefinitions {
        element: ElementKind::Quad,
        size: Some(5.0),
        ..Default::default()
    };
    let report = pipeline::remesh(&mut deck, &defs, |_| {}).unwrap();
    assert_eq!(report.result, "remeshed");
    // part 1 around the doubler (a face with a hole), part 1 under it, part 2 on it; before the
    // layers were paired, each of the 32 doubled facets of each part was a face of its own
    let mut faces: Vec<(u64, usize)> = report.faces.iter().map(|f| (f.part, f.facets)).collect();
    faces.sort_unstable();
    assert_eq!(faces, vec![(1, 32), (1, 96), (2, 32)], "{faces:?}");
    assert!(report.faces.iter().all(|f| f.status == "ok"));
    let after = SurfaceView::build(&deck, |_| true);
    let sets = |pid: u64| -> Vec<Vec<u32>> {
        after
            .elems
            .iter()
            .zip(&after.parts)
            .filter(|(_, &p)| p == pid)
            .map(|(e, _)| {
                let mut c: Vec<u32> = e.corners().iter().map(|n| n.0).collect();
                c.sort_unstable();
                c
            })
            .collect()
    };
    let (one, two) = (sets(1), sets(2));
    assert!(!two.is_empty());
    // every element of the doubler lies on the nodes of a panel element
    let under: HashSet<&Vec<u32>> = one.iter().collect();
    assert!(two.iter().all(|c| under.contains(c)));
    // the doubler is all quads, as its region is; the whole deck has no coincident nodes
    assert!(two.iter().all(|c| c.len() == 4), "{two:?}");
    let mut at: HashMap<[u64; 3], usize> = HashMap::new();
    for x in &after.positions {
        *at.entry(x.to_array().map(f64::to_bits)).or_default() += 1;
    }
    assert!(at.values().all(|&k| k == 1));
}
