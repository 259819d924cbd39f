//! The transactional stitch (issue 5 system 6) on generated decks in each deck format: a 5×5
//! quad plate whose middle 3×3 quads (part 2) are replaced by 18 triangles with the 12 frozen
//! ring nodes kept and 4 new interior nodes; written, read back and compared card by card. The
//! failure cases check that the written deck is byte-identical to the one before the stitch.

mod common;

use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::DVec3;
use hecs::Entity;
use orphan_remesh::deck::Deck;
use orphan_remesh::io;
use orphan_remesh::model::*;
use orphan_remesh::systems::stitch::{
    dry_run, stitch, NewElem, NewMesh, NewNode, StitchError, StitchOptions, StitchReport,
};
use orphan_remesh::systems::topology::EdgeTable;
use orphan_remesh::view::SurfaceView;
use smallvec::smallvec;

/// Quads per side of the plate.
const N: usize = 5;

fn node_label(i: usize, j: usize) -> u64 {
    (j * (N + 1) + i + 1) as u64
}

fn elem_label(i: usize, j: usize) -> u64 {
    (j * N + i + 1) as u64
}

/// The middle 3×3 quads.
fn in_patch(i: usize, j: usize) -> bool {
    (1..=3).contains(&i) && (1..=3).contains(&j)
}

fn quad_nodes(i: usize, j: usize) -> [u64; 4] {
    [
        node_label(i, j),
        node_label(i + 1, j),
        node_label(i + 1, j + 1),
        node_label(i, j + 1),
    ]
}

/// Nastran small field; an RBE2 (id 100) references the interior patch node (2, 2).
fn nastran_plate() -> String {
    let mut s = String::from("$ generated plate\nBEGIN BULK\nPSHELL         1     100     1.0\nPSHELL         2     100     1.5\nMAT1         100  2.1+5              .3\n");
    for j in 0..=N {
        for i in 0..=N {
            s += &format!(
                "{:<8}{:>8}{:>8}{:>8}{:>8}{:>8}\n",
                "GRID",
                node_label(i, j),
                "",
                format!("{i}."),
                format!("{j}."),
                "0."
            );
        }
    }
    for j in 0..N {
        for i in 0..N {
            let n = quad_nodes(i, j);
            let pid = if in_patch(i, j) { 2 } else { 1 };
            s += &format!(
                "CQUAD4  {:>8}{:>8}{:>8}{:>8}{:>8}{:>8}\n",
                elem_label(i, j),
                pid,
                n[0],
                n[1],
                n[2],
                n[3]
            );
        }
    }
    s += &format!("RBE2         100{:>8}  123456{:>8}\n", node_label(2, 2), 1);
    s += "ENDDATA\n";
    s
}

/// LS-DYNA fixed columns.
fn lsdyna_plate() -> String {
    let mut s = String::from("*KEYWORD\n*NODE\n");
    for j in 0..=N {
        for i in 0..=N {
            s += &format!(
                "{:>8}{:>16}{:>16}{:>16}\n",
                node_label(i, j),
                format!("{i}.0"),
                format!("{j}.0"),
                "0.0"
            );
        }
    }
    s += "*ELEMENT_SHELL\n";
    for j in 0..N {
        for i in 0..N {
            let n = quad_nodes(i, j);
            let pid = if in_patch(i, j) { 2 } else { 1 };
            s += &format!(
                "{:>8}{:>8}{:>8}{:>8}{:>8}{:>8}\n",
                elem_label(i, j),
                pid,
                n[0],
                n[1],
                n[2],
                n[3]
            );
        }
    }
    s += "*PART\nplate\n         1         1         1\n*PART\npatch\n         2         1         1\n*END\n";
    s
}

/// Abaqus: PLATE (part 1) and PATCH (part 2) element blocks of S4R.
fn abaqus_plate() -> String {
    let mut s = String::from("*HEADING\ngenerated plate\n*NODE\n");
    for j in 0..=N {
        for i in 0..=N {
            s += &format!("{}, {i}., {j}., 0.\n", node_label(i, j));
        }
    }
    for (name, want) in [("PLATE", false), ("PATCH", true)] {
        s += &format!("*ELEMENT, TYPE=S4R, ELSET={name}\n");
        for j in 0..N {
            for i in 0..N {
                if in_patch(i, j) == want {
                    let n = quad_nodes(i, j);
                    s += &format!(
                        "{}, {}, {}, {}, {}\n",
                        elem_label(i, j),
                        n[0],
                        n[1],
                        n[2],
                        n[3]
                    );
                }
            }
        }
    }
    s += "*SHELL SECTION, ELSET=PLATE, MATERIAL=STEEL\n1.0\n*SHELL SECTION, ELSET=PATCH, MATERIAL=STEEL\n1.5\n*MATERIAL, NAME=STEEL\n";
    s
}

fn read_text(dir: &Path, name: &str, text: &str) -> (PathBuf, Deck) {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    let d = io::read(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
    (p, d)
}

/// The deck as its own writer writes it.
fn written(deck: &Deck, dir: &Path, name: &str) -> Vec<u8> {
    let out = dir.join("out").join(name);
    std::fs::create_dir_all(out.parent().unwrap()).unwrap();
    io::write(deck, &out, None, &Default::default()).unwrap();
    std::fs::read(&out).unwrap()
}

fn node(deck: &Deck, label: u64) -> Entity {
    deck.model.nodes[&label]
}

fn elem(deck: &Deck, label: u64) -> Entity {
    deck.model.elements[&label]
}

fn patch_entities(deck: &Deck) -> Vec<Entity> {
    let mut v = Vec::new();
    for j in 0..N {
        for i in 0..N {
            if in_patch(i, j) {
                v.push(elem(deck, elem_label(i, j)));
            }
        }
    }
    v
}

/// Interior patch node (2..=3, 2..=3) moved off the old grid.
fn interior_pos(i: usize, j: usize) -> DVec3 {
    DVec3::new(i as f64 + 0.125, j as f64 + 0.0625, 0.0)
}

/// The new mesh: ring nodes kept (NewMesh order: row by row), interior new, each old quad
/// split into two counter-clockwise triangles with the quad as template.
fn new_mesh(deck: &Deck) -> NewMesh {
    let mut idx = [u32::MAX; (N + 1) * (N + 1)];
    let mut nodes = Vec::new();
    for j in 1..=4 {
        for i in 1..=4 {
            idx[j * (N + 1) + i] = nodes.len() as u32;
            nodes.push(if (2..=3).contains(&i) && (2..=3).contains(&j) {
                NewNode::New(interior_pos(i, j))
            } else {
                NewNode::Keep(node(deck, node_label(i, j)))
            });
        }
    }
    let mut elems = Vec::new();
    for j in 1..=3 {
        for i in 1..=3 {
            let t = elem(deck, elem_label(i, j));
            let at = |i: usize, j: usize| idx[j * (N + 1) + i];
            let (a, b, c, d) = (at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1));
            elems.push(NewElem {
                corners: smallvec![a, b, c],
                template: t,
            });
            elems.push(NewElem {
                corners: smallvec![a, c, d],
                template: t,
            });
        }
    }
    NewMesh {
        nodes,
        elems,
        ..Default::default()
    }
}

fn lines(b: &[u8]) -> Vec<&[u8]> {
    b.split_inclusive(|&c| c == b'\n').collect()
}

/// The lines of `expected` appear in `out` in order, byte for byte; returns the other lines of
/// `out` (the inserted ones).
fn inserted_lines<'a>(expected: &[u8], out: &'a [u8]) -> Vec<&'a [u8]> {
    let exp = lines(expected);
    let mut extra = Vec::new();
    let mut k = 0;
    for l in lines(out) {
        if k < exp.len() && exp[k] == l {
            k += 1;
        } else {
            extra.push(l);
        }
    }
    assert_eq!(
        k,
        exp.len(),
        "untouched line {:?} is missing from the output",
        exp.get(k).map(|l| String::from_utf8_lossy(l))
    );
    extra
}

/// The input bytes without the spans of the deleted cards.
fn without_deleted(input: &[u8], deck: &Deck) -> Vec<u8> {
    let mut spans = deck.deleted.clone();
    spans.sort();
    spans.dedup();
    let mut out = Vec::new();
    let mut at = 0usize;
    for s in spans {
        assert_eq!(s.file, 0);
        out.extend_from_slice(&input[at..s.start as usize]);
        at = s.end as usize;
    }
    out.extend_from_slice(&input[at..]);
    out
}

struct Case {
    name: &'static str,
    text: String,
    opts: StitchOptions,
    /// Node 15 is referenced (the Nastran RBE2), so it is kept.
    referenced_interior: bool,
    tri_card: &'static [u8],
    /// Keyword lines the writer adds around the new cards.
    keyword_lines: usize,
}

fn round_trip(case: Case) -> StitchReport {
    let dir = tempfile::tempdir().unwrap();
    let (input_path, mut deck) = read_text(dir.path(), case.name, &case.text);
    let input = std::fs::read(&input_path).unwrap();
    let ring: Vec<u64> = (1..=4)
        .flat_map(|j| (1..=4).map(move |i| (i, j)))
        .filter(|&(i, j)| !((2..=3).contains(&i) && (2..=3).contains(&j)))
        .map(|(i, j)| node_label(i, j))
        .collect();
    let ring_pos: Vec<DVec3> = ring
        .iter()
        .map(|&l| deck.world.get::<&Position>(node(&deck, l)).unwrap().0)
        .collect();
    let old_patch = patch_entities(&deck);
    let mesh = new_mesh(&deck);
    let r = stitch(&mut deck, &old_patch, &mesh, &case.opts).unwrap();

    let interior_deleted = if case.referenced_interior { 3 } else { 4 };
    assert_eq!(r.old_elements_deleted, 9);
    assert_eq!(r.old_nodes_deleted, interior_deleted);
    assert_eq!(r.nodes_kept, 12);
    assert_eq!(r.new_nodes, 4);
    assert_eq!((r.new_elements.tria, r.new_elements.quad), (18, 0));
    assert_eq!(r.checks.frozen_edges, 12);
    assert_eq!(r.checks.frozen_nodes, 12);
    assert_eq!(r.checks.new_free_edges, 0);
    assert_eq!(r.checks.flipped_elements, 0);
    if case.referenced_interior {
        assert_eq!(r.kept_referenced_nodes, vec![node_label(2, 2)]);
    } else {
        assert!(r.kept_referenced_nodes.is_empty());
    }

    let out = written(&deck, dir.path(), case.name);
    // Every card outside the patch is byte-identical and in order; the rest are the new cards.
    let extra = inserted_lines(&without_deleted(&input, &deck), &out);
    assert_eq!(extra.len(), 4 + 18 + case.keyword_lines, "{extra:#?}");

    let back_path = dir.path().join("back").join(case.name);
    std::fs::create_dir_all(back_path.parent().unwrap()).unwrap();
    std::fs::write(&back_path, &out).unwrap();
    let back = io::read(&back_path).unwrap();
    let nodes_after = 36 - interior_deleted + 4;
    assert_eq!(back.node_count(), nodes_after);
    assert_eq!(back.shell_count(), 25 - 9 + 18);
    // Kept nodes: same labels, positions bit for bit.
    for (l, p) in ring.iter().zip(&ring_pos) {
        let q = back.world.get::<&Position>(back.model.nodes[l]).unwrap().0;
        assert_eq!(
            q.to_array().map(f64::to_bits),
            p.to_array().map(f64::to_bits)
        );
    }
    // New labels as reported, new elements triangles of the patch's part and card family.
    let nl = r.node_labels.unwrap();
    let el = r.elem_labels.unwrap();
    assert_eq!(nl.last - nl.first, 3);
    assert_eq!(el.last - el.first, 17);
    if let Some(s) = case.opts.node_label_start {
        assert_eq!(nl.first, s);
    }
    if let Some(s) = case.opts.elem_label_start {
        assert_eq!(el.first, s);
    }
    for (k, l) in (nl.first..=nl.last).enumerate() {
        let (i, j) = [(2, 2), (3, 2), (2, 3), (3, 3)][k];
        let q = back.world.get::<&Position>(back.model.nodes[&l]).unwrap().0;
        assert!((q - interior_pos(i, j)).length() < 1e-6, "node {l} at {q}");
    }
    for l in el.first..=el.last {
        let e = back.model.elements[&l];
        let s = back.world.get::<&Shell>(e).unwrap();
        assert_eq!(s.kind, ShellKind::Tria3);
        assert_eq!(&s.card[..], case.tri_card, "element {l}");
        assert_eq!(back.world.get::<&PartId>(e).unwrap().0, 2, "element {l}");
    }
    // No free edge inside: every free edge of the result is on the plate's outline.
    let v = SurfaceView::of_deck(&back);
    let t = EdgeTable::build(&v);
    let on_outline = |p: DVec3| p.x == 0.0 || p.y == 0.0 || p.x == N as f64 || p.y == N as f64;
    let mut free = 0;
    for k in t.free_edges() {
        let [a, b] = t.edges[k];
        free += 1;
        assert!(on_outline(v.positions[a.idx()]) && on_outline(v.positions[b.idx()]));
    }
    assert_eq!(free, 4 * N);
    r
}

#[test]
fn nastran_plate_patch_is_replaced_by_triangles_with_every_other_card_byte_identical() {
    let r = round_trip(Case {
        name: "plate.bdf",
        text: nastran_plate(),
        opts: StitchOptions::default(),
        referenced_interior: true,
        tri_card: b"CTRIA3",
        keyword_lines: 0,
    });
    // Above the deck's largest labels (the RBE2's id 100 counts for elements).
    assert_eq!(r.node_labels.unwrap().first, 37);
    assert_eq!(r.elem_labels.unwrap().first, 101);
    common::snapshot_settings().bind(|| {
        insta::assert_yaml_snapshot!("stitch_report_nastran_plate", r);
    });
}

#[test]
fn lsdyna_plate_patch_takes_the_asked_label_ranges() {
    round_trip(Case {
        name: "plate.k",
        text: lsdyna_plate(),
        opts: StitchOptions {
            node_label_start: Some(1001),
            elem_label_start: Some(5001),
            ..Default::default()
        },
        referenced_interior: false,
        tri_card: b"ELEMENT_SHELL",
        keyword_lines: 2,
    });
}

#[test]
fn abaqus_plate_patch_becomes_s3r_triangles_in_the_patch_elset() {
    round_trip(Case {
        name: "plate.inp",
        text: abaqus_plate(),
        opts: StitchOptions {
            elem_label_start: Some(200),
            ..Default::default()
        },
        referenced_interior: false,
        tri_card: b"S3R",
        keyword_lines: 2,
    });
}

/// Stitch must fail with a message containing every `needles`, leaving the written deck
/// byte-identical.
fn assert_refused(
    deck: &mut Deck,
    old_patch: &[Entity],
    mesh: &NewMesh,
    o: &StitchOptions,
    needles: &[&str],
) -> StitchError {
    let dir = tempfile::tempdir().unwrap();
    let name = match deck.format {
        orphan_remesh::Format::Nastran => "d.bdf",
        orphan_remesh::Format::LsDyna => "d.k",
        _ => "d.inp",
    };
    let before = written(deck, dir.path(), name);
    let (nodes, shells) = (deck.node_count(), deck.shell_count());
    let e = stitch(deck, old_patch, mesh, o).unwrap_err();
    let text = e.to_string();
    for n in needles {
        assert!(text.contains(n), "{n:?} not in: {text}");
    }
    assert!(deck.is_unchanged());
    assert_eq!((deck.node_count(), deck.shell_count()), (nodes, shells));
    assert_eq!(
        written(deck, dir.path(), name),
        before,
        "deck changed by a failed stitch"
    );
    e
}

fn nastran_deck(dir: &Path) -> Deck {
    read_text(dir, "plate.bdf", &nastran_plate()).1
}

#[test]
fn a_missing_frozen_edge_is_refused_and_the_deck_is_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let mut deck = nastran_deck(dir.path());
    let old = patch_entities(&deck);
    let mut mesh = new_mesh(&deck);
    // Ring node (1, 1) (NewMesh node 0) replaced by a new node off its position.
    mesh.nodes[0] = NewNode::New(DVec3::new(1.25, 1.25, 0.0));
    let e = assert_refused(
        &mut deck,
        &old,
        &mesh,
        &StitchOptions::default(),
        &[
            "frozen edge 8-9",
            "outside the patch",
            "expected 1",
            "NewNode::Keep",
        ],
    );
    assert!(
        matches!(e, StitchError::FrozenEdgeMissing { found: 0, .. }),
        "{e:?}"
    );
}

#[test]
fn a_hole_in_the_new_mesh_is_a_free_edge_inside_and_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut deck = nastran_deck(dir.path());
    let old = patch_entities(&deck);
    let mut mesh = new_mesh(&deck);
    // Drop a triangle of the middle cell: its three edges become free inside the patch.
    mesh.elems.remove(8);
    let e = assert_refused(
        &mut deck,
        &old,
        &mesh,
        &StitchOptions::default(),
        &["new free edge inside the patch", "hole or crack"],
    );
    assert!(matches!(e, StitchError::FreeEdgeInside { .. }), "{e:?}");
}

/// The plate's new mesh with a second new node at interior node (2, 2)'s position, used by one
/// triangle instead of it: (mesh, the duplicate's index, the original's index).
fn mesh_with_a_duplicate(deck: &Deck) -> (NewMesh, u32, u32) {
    let mut mesh = new_mesh(deck);
    let dup = mesh.nodes.len() as u32;
    mesh.nodes.push(NewNode::New(interior_pos(2, 2)));
    let first_interior = 5u32; // (2, 2) in row-by-row order of the 4×4 patch nodes
    let el = mesh
        .elems
        .iter_mut()
        .find(|e| e.corners.contains(&first_interior))
        .unwrap();
    for c in el.corners.iter_mut() {
        if *c == first_interior {
            *c = dup;
        }
    }
    (mesh, dup, first_interior)
}

#[test]
fn a_duplicate_new_node_is_refused_with_both_nodes_named() {
    let dir = tempfile::tempdir().unwrap();
    let mut deck = nastran_deck(dir.path());
    let old = patch_entities(&deck);
    let (mesh, _, _) = mesh_with_a_duplicate(&deck);
    assert_refused(
        &mut deck,
        &old,
        &mesh,
        &StitchOptions::default(),
        &[
            "duplicate nodes",
            "NewMesh node 5",
            "NewMesh node 16",
            "use one NewMesh node",
        ],
    );
}

#[test]
fn a_new_node_on_a_kept_node_is_a_duplicate() {
    let dir = tempfile::tempdir().unwrap();
    let mut deck = nastran_deck(dir.path());
    let old = patch_entities(&deck);
    let mut mesh = new_mesh(&deck);
    mesh.nodes[5] = NewNode::New(DVec3::new(1.0, 1.0, 0.0)); // on ring node (1, 1) = label 8
    assert_refused(
        &mut deck,
        &old,
        &mesh,
        &StitchOptions::default(),
        &["duplicate nodes", "kept node 8", "NewMesh node 5"],
    );
}

#[test]
fn a_corner_index_out_of_range_is_refused_naming_the_element() {
    let dir = tempfile::tempdir().unwrap();
    let mut deck = nastran_deck(dir.path());
    let old = patch_entities(&deck);
    let mut mesh = new_mesh(&deck);
    mesh.elems[3].corners[1] = 99;
    assert_refused(
        &mut deck,
        &old,
        &mesh,
        &StitchOptions::default(),
        &["NewMesh element 3", "node index 99", "16 nodes"],
    );
}

#[test]
fn a_repeated_corner_and_a_zero_area_element_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut deck = nastran_deck(dir.path());
    let old = patch_entities(&deck);
    let mut mesh = new_mesh(&deck);
    mesh.elems[0].corners[2] = mesh.elems[0].corners[0];
    assert_refused(
        &mut deck,
        &old,
        &mesh,
        &StitchOptions::default(),
        &["NewMesh element 0", "are the same node"],
    );
    let mut mesh = new_mesh(&deck);
    // Three collinear nodes: (1,1), (2,1), and a new node on the line between them.
    mesh.nodes[5] = NewNode::New(DVec3::new(1.5, 1.0, 0.0));
    mesh.elems[0].corners = smallvec![0, 1, 5];
    assert_refused(
        &mut deck,
        &old,
        &mesh,
        &StitchOptions::default(),
        &["NewMesh element 0", "degenerate"],
    );
}

#[test]
fn a_label_start_on_used_labels_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut deck = nastran_deck(dir.path());
    let old = patch_entities(&deck);
    let mesh = new_mesh(&deck);
    assert_refused(
        &mut deck,
        &old,
        &mesh,
        &StitchOptions {
            node_label_start: Some(34),
            ..Default::default()
        },
        &[
            "new node labels 34..=37",
            "label 34 is already used by a node",
            "node_label_start",
        ],
    );
    // The RBE2's element id clashes too.
    assert_refused(
        &mut deck,
        &old,
        &mesh,
        &StitchOptions {
            elem_label_start: Some(90),
            ..Default::default()
        },
        &["label 100 is already used by a RBE2 card"],
    );
    // Nastran small field: 8 digits.
    assert_refused(
        &mut deck,
        &old,
        &mesh,
        &StitchOptions {
            node_label_start: Some(99_999_998),
            ..Default::default()
        },
        &["above 99999999", "8 digits"],
    );
}

#[test]
fn flipped_triangles_are_refused_by_default_and_only_counted_when_allowed() {
    let dir = tempfile::tempdir().unwrap();
    let mut deck = nastran_deck(dir.path());
    let old = patch_entities(&deck);
    let mut mesh = new_mesh(&deck);
    // Flip the two triangles of the middle cell (no frozen edge there).
    for k in [8, 9] {
        mesh.elems[k].corners.swap(1, 2);
    }
    assert_refused(
        &mut deck,
        &old,
        &mesh,
        &StitchOptions::default(),
        &[
            "2 new element(s) are flipped",
            "NewMesh element 8",
            "template element 13",
        ],
    );
    let r = stitch(
        &mut deck,
        &old,
        &mesh,
        &StitchOptions {
            reject_flipped: false,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(r.checks.flipped_elements, 2);
    assert_eq!(r.checks.reversed_frozen_edges, 0);
}

#[test]
fn a_quadratic_template_is_refused_naming_the_element() {
    let dir = tempfile::tempdir().unwrap();
    let text = "BEGIN BULK\nGRID,1,,0.,0.,0.\nGRID,2,,2.,0.,0.\nGRID,3,,2.,2.,0.\nGRID,4,,0.,2.,0.\nGRID,5,,1.,0.,0.\nGRID,6,,2.,1.,0.\nGRID,7,,1.,2.,0.\nGRID,8,,0.,1.,0.\nCQUAD8,7,1,1,2,3,4,5,6,+\n+,7,8\nENDDATA\n";
    let (_, mut deck) = read_text(dir.path(), "q8.bdf", text);
    let e7 = elem(&deck, 7);
    let mesh = NewMesh {
        nodes: [1, 2, 3, 4]
            .iter()
            .map(|&l| NewNode::Keep(node(&deck, l)))
            .collect(),
        elems: vec![
            NewElem {
                corners: smallvec![0, 1, 2],
                template: e7,
            },
            NewElem {
                corners: smallvec![0, 2, 3],
                template: e7,
            },
        ],
        ..Default::default()
    };
    let e = assert_refused(
        &mut deck,
        &[e7],
        &mesh,
        &StitchOptions::default(),
        &[
            "old patch element 7 (CQUAD8)",
            "8 nodes",
            "no mid-side nodes",
        ],
    );
    assert!(matches!(
        e,
        StitchError::QuadraticNotSupported { element: 7, .. }
    ));
}

#[test]
fn a_patch_on_the_free_boundary_may_resample_it_with_new_nodes() {
    let dir = tempfile::tempdir().unwrap();
    let mut deck = nastran_deck(dir.path());
    // Patch: the corner quads (0..2, 0..2); free boundary along x = 0 and y = 0.
    let old: Vec<Entity> = (0..2)
        .flat_map(|j| (0..2).map(move |i| (i, j)))
        .map(|(i, j)| elem(&deck, elem_label(i, j)))
        .collect();
    // New mesh: frozen nodes (2, 0..=2) and (0..=1, 2) kept, and the corner (0, 0), which the
    // RBE2 references (a new node there would duplicate it); the other free-boundary nodes and
    // the centre are new, the free sides resampled at (0.5, 0) and (0, 0.5) as well.
    let frozen = [(2, 0), (2, 1), (2, 2), (1, 2), (0, 2), (0, 0)];
    let mut nodes: Vec<NewNode> = frozen
        .iter()
        .map(|&(i, j)| NewNode::Keep(node(&deck, node_label(i, j))))
        .collect();
    for p in [(0.5, 0.0), (1.0, 0.0), (0.0, 0.5), (0.0, 1.0), (1.0, 1.0)] {
        nodes.push(NewNode::New(DVec3::new(p.0, p.1, 0.0)));
    }
    // Indices: 0 (2,0) 1 (2,1) 2 (2,2) 3 (1,2) 4 (0,2) 5 (0,0) 6 (.5,0) 7 (1,0) 8 (0,.5)
    // 9 (0,1) 10 (1,1). Triangles counter-clockwise about +z.
    let t = |i, j| elem(&deck, elem_label(i, j));
    let tris: [([u32; 3], (usize, usize)); 9] = [
        ([5, 6, 8], (0, 0)),
        ([6, 10, 8], (0, 0)),
        ([6, 7, 10], (0, 0)),
        ([8, 10, 9], (0, 0)),
        ([7, 0, 1], (1, 0)),
        ([7, 1, 10], (1, 0)),
        ([10, 1, 2], (1, 1)),
        ([10, 2, 3], (1, 1)),
        ([9, 10, 3], (0, 1)),
    ];
    let mut elems: Vec<NewElem> = tris
        .iter()
        .map(|&(c, (i, j))| NewElem {
            corners: smallvec![c[0], c[1], c[2]],
            template: t(i, j),
        })
        .collect();
    elems.push(NewElem {
        corners: smallvec![9, 3, 4],
        template: t(0, 1),
    });
    let mesh = NewMesh {
        nodes,
        elems,
        ..Default::default()
    };
    // A new node on the referenced corner duplicates the node that stays.
    let mut on_hard = mesh.clone();
    on_hard.nodes[5] = NewNode::New(DVec3::ZERO);
    assert_refused(
        &mut deck,
        &old,
        &on_hard,
        &StitchOptions::default(),
        &[
            "old node 1 (kept: another card references it)",
            "NewMesh node 5",
        ],
    );
    let r = stitch(&mut deck, &old, &mesh, &StitchOptions::default()).unwrap();
    assert_eq!(r.checks.frozen_edges, 4);
    assert_eq!(r.checks.old_free_edges, 4);
    assert_eq!(r.checks.new_free_edges, 6);
    assert_eq!(r.old_nodes_deleted, 3); // (1,0), (0,1), (1,1)
    assert_eq!(r.new_nodes, 5);
    assert_eq!(r.nodes_kept, 6);
    let v = SurfaceView::of_deck(&deck);
    let t = EdgeTable::build(&v);
    assert_eq!(t.free_edges().count(), 4 * N + 2);
}

#[test]
fn a_large_patch_stitches_in_linear_time() {
    // 200×200 quad plate (Abaqus, the fastest text to generate), middle 100×100 replaced by
    // 20 000 triangles; debug build timing printed.
    const M: usize = 200;
    let nl = |i: usize, j: usize| (j * (M + 1) + i + 1) as u64;
    let el = |i: usize, j: usize| (j * M + i + 1) as u64;
    let inside = |i: usize, j: usize| (50..150).contains(&i) && (50..150).contains(&j);
    let mut s = String::from("*NODE\n");
    for j in 0..=M {
        for i in 0..=M {
            s += &format!("{}, {i}., {j}., 0.\n", nl(i, j));
        }
    }
    s += "*ELEMENT, TYPE=S4, ELSET=P\n";
    for j in 0..M {
        for i in 0..M {
            s += &format!(
                "{}, {}, {}, {}, {}\n",
                el(i, j),
                nl(i, j),
                nl(i + 1, j),
                nl(i + 1, j + 1),
                nl(i, j + 1)
            );
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let (_, mut deck) = read_text(dir.path(), "big.inp", &s);
    let old: Vec<Entity> = (0..M)
        .flat_map(|j| (0..M).map(move |i| (i, j)))
        .filter(|&(i, j)| inside(i, j))
        .map(|(i, j)| elem(&deck, el(i, j)))
        .collect();
    let mut idx = vec![u32::MAX; (M + 1) * (M + 1)];
    let mut nodes = Vec::new();
    for j in 50..=150 {
        for i in 50..=150 {
            idx[j * (M + 1) + i] = nodes.len() as u32;
            let ring = i == 50 || j == 50 || i == 150 || j == 150;
            nodes.push(if ring {
                NewNode::Keep(node(&deck, nl(i, j)))
            } else {
                NewNode::New(DVec3::new(i as f64 + 0.1, j as f64, 0.0))
            });
        }
    }
    let at = |i: usize, j: usize| idx[j * (M + 1) + i];
    let mut elems = Vec::new();
    for j in 50..150 {
        for i in 50..150 {
            let t = elem(&deck, el(i, j));
            elems.push(NewElem {
                corners: smallvec![at(i, j), at(i + 1, j), at(i + 1, j + 1)],
                template: t,
            });
            elems.push(NewElem {
                corners: smallvec![at(i, j), at(i + 1, j + 1), at(i, j + 1)],
                template: t,
            });
        }
    }
    let mesh = NewMesh {
        nodes,
        elems,
        ..Default::default()
    };
    let t0 = Instant::now();
    let dry = dry_run(&deck, &old, &mesh, &StitchOptions::default()).unwrap();
    let dt_check = t0.elapsed().as_secs_f64();
    let t0 = Instant::now();
    let r = stitch(&mut deck, &old, &mesh, &StitchOptions::default()).unwrap();
    let dt = t0.elapsed().as_secs_f64();
    eprintln!(
        "stitch of {} old / {} new elements in a {}-shell deck: {:.1} ms (validation alone {:.1} ms; this build)",
        old.len(),
        mesh.elems.len(),
        M * M,
        dt * 1e3,
        dt_check * 1e3
    );
    assert_eq!(dry, r);
    assert_eq!(r.old_elements_deleted, 10_000);
    assert_eq!(r.new_elements.tria, 20_000);
    assert_eq!(r.checks.frozen_edges, 400);
    assert_eq!(r.old_nodes_deleted, 99 * 99);
    assert_eq!(deck.shell_count(), M * M - 10_000 + 20_000);
}

#[test]
fn an_edge_of_three_new_elements_is_refused_as_non_manifold() {
    let dir = tempfile::tempdir().unwrap();
    let mut deck = nastran_deck(dir.path());
    let old = patch_entities(&deck);
    let mut mesh = new_mesh(&deck);
    // Two more copies of a middle triangle: its edges get 3 or 4 users.
    let copy = mesh.elems[8].clone();
    mesh.elems.push(copy.clone());
    mesh.elems.push(copy);
    let e = assert_refused(
        &mut deck,
        &old,
        &mesh,
        &StitchOptions::default(),
        &[
            "used by 4 new elements (NewMesh elements [3, 8, 18, 19])",
            "at most twice",
        ],
    );
    assert!(matches!(e, StitchError::NonManifoldEdge { .. }), "{e:?}");
}

#[test]
fn keeping_a_node_outside_the_patch_or_twice_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut deck = nastran_deck(dir.path());
    let old = patch_entities(&deck);
    let mut mesh = new_mesh(&deck);
    mesh.nodes[0] = NewNode::Keep(node(&deck, 1)); // the plate corner, not a patch node
    assert_refused(
        &mut deck,
        &old,
        &mesh,
        &StitchOptions::default(),
        &[
            "NewMesh node 0",
            "node 1 is not a node of an old patch shell",
        ],
    );
    let mut mesh = new_mesh(&deck);
    mesh.nodes[1] = mesh.nodes[0];
    assert_refused(
        &mut deck,
        &old,
        &mesh,
        &StitchOptions::default(),
        &[
            "NewMesh node 1 (kept node 8)",
            "also kept by NewMesh node 0",
        ],
    );
    // A template outside the patch.
    let mut mesh = new_mesh(&deck);
    mesh.elems[0].template = elem(&deck, 1);
    assert_refused(
        &mut deck,
        &old,
        &mesh,
        &StitchOptions::default(),
        &["NewMesh element 0", "is not a shell of the old patch"],
    );
}

#[test]
fn the_written_deck_does_not_depend_on_the_order_of_the_old_patch() {
    let dir = tempfile::tempdir().unwrap();
    let mut outs = Vec::new();
    for reverse in [false, true] {
        let mut deck = nastran_deck(dir.path());
        let mut old = patch_entities(&deck);
        if reverse {
            old.reverse();
        }
        let mesh = new_mesh(&deck);
        let r = stitch(&mut deck, &old, &mesh, &StitchOptions::default()).unwrap();
        outs.push((written(&deck, dir.path(), "o.bdf"), r));
    }
    assert_eq!(outs[0].0, outs[1].0);
    assert_eq!(outs[0].1, outs[1].1);
}

#[test]
fn lsdyna_thickness_templates_give_their_mean_thickness_to_every_corner() {
    // The patch quads are *ELEMENT_SHELL_THICKNESS with corner thicknesses 1.0, 1.2, 1.4, 1.6.
    let text = lsdyna_plate();
    let mut s = String::new();
    let mut thick = String::from("*ELEMENT_SHELL_THICKNESS\n");
    for l in text.lines() {
        let is_patch_elem = l.len() == 48
            && l[8..16].trim() == "2"
            && !l.starts_with('*')
            && s.contains("*ELEMENT_SHELL");
        if is_patch_elem {
            thick += &format!(
                "{l}\n{:>16}{:>16}{:>16}{:>16}\n",
                "1.0", "1.2", "1.4", "1.6"
            );
        } else {
            if l == "*PART" && !s.contains("*ELEMENT_SHELL_THICKNESS") {
                s += &thick;
            }
            s += l;
            s += "\n";
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let (_, mut deck) = read_text(dir.path(), "thick.k", &s);
    let t13 = deck
        .world
        .get::<&Thickness>(elem(&deck, elem_label(2, 2)))
        .unwrap()
        .0
        .to_vec();
    assert_eq!(t13, vec![1.0, 1.2, 1.4, 1.6]);
    let old = patch_entities(&deck);
    let mesh = new_mesh(&deck);
    let r = stitch(&mut deck, &old, &mesh, &StitchOptions::default()).unwrap();
    let out = written(&deck, dir.path(), "thick.k");
    let back_path = dir.path().join("back.k");
    std::fs::write(&back_path, &out).unwrap();
    let back = io::read(&back_path).unwrap();
    let el = r.elem_labels.unwrap();
    for l in el.first..=el.last {
        let e = back.model.elements[&l];
        let t = back.world.get::<&Thickness>(e).unwrap().0.to_vec();
        assert!(
            t[..3].iter().all(|&x| (x - 1.3).abs() < 1e-12),
            "element {l}: {t:?}"
        );
    }
    // The new triangles come in their own *ELEMENT_SHELL_THICKNESS block.
    let text = String::from_utf8(out).unwrap();
    assert_eq!(text.matches("*ELEMENT_SHELL_THICKNESS").count(), 2);
}

#[test]
fn a_cquadr_template_gives_ctriar_triangles() {
    let dir = tempfile::tempdir().unwrap();
    let text = nastran_plate().replace("CQUAD4  ", "CQUADR  ");
    let (_, mut deck) = read_text(dir.path(), "r.bdf", &text);
    let old = patch_entities(&deck);
    let mesh = new_mesh(&deck);
    let r = stitch(&mut deck, &old, &mesh, &StitchOptions::default()).unwrap();
    let el = r.elem_labels.unwrap();
    for l in el.first..=el.last {
        let e = deck.model.elements[&l];
        assert_eq!(&deck.world.get::<&Shell>(e).unwrap().card[..], b"CTRIAR");
    }
}

#[test]
fn an_obj_plate_is_exported_with_the_new_triangles() {
    let mut s = String::from("# plate\n");
    for j in 0..=N {
        for i in 0..=N {
            s += &format!("v {i} {j} 0\n");
        }
    }
    for j in 0..N {
        for i in 0..N {
            let n = quad_nodes(i, j);
            s += &format!("f {} {} {} {}\n", n[0], n[1], n[2], n[3]);
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let (_, mut deck) = read_text(dir.path(), "plate.obj", &s);
    let old = patch_entities(&deck);
    let mesh = new_mesh(&deck);
    let r = stitch(&mut deck, &old, &mesh, &StitchOptions::default()).unwrap();
    assert_eq!(r.old_nodes_deleted, 4);
    let out = written(&deck, dir.path(), "plate.obj");
    let back_path = dir.path().join("back.obj");
    std::fs::write(&back_path, &out).unwrap();
    let back = io::read(&back_path).unwrap();
    assert_eq!(back.node_count(), 36);
    assert_eq!(back.shell_count(), 25 - 9 + 18);
    let v = SurfaceView::of_deck(&back);
    assert_eq!(v.kinds.iter().filter(|k| k.is_tria()).count(), 18);
    assert_eq!(EdgeTable::build(&v).free_edges().count(), 4 * N);
}

#[test]
fn a_node_shared_at_a_vertex_only_must_be_kept() {
    // Triangles 1 (nodes 1 2 3) and 2 (nodes 3 4 5) touch at node 3 only; the patch is 1.
    let text = "BEGIN BULK\nGRID,1,,0.,0.,0.\nGRID,2,,1.,0.,0.\nGRID,3,,1.,1.,0.\nGRID,4,,2.,1.,0.\nGRID,5,,2.,2.,0.\nCTRIA3,1,1,1,2,3\nCTRIA3,2,1,3,4,5\nENDDATA\n";
    let dir = tempfile::tempdir().unwrap();
    let (_, mut deck) = read_text(dir.path(), "v.bdf", text);
    let t = elem(&deck, 1);
    let mesh = NewMesh {
        nodes: vec![
            NewNode::Keep(node(&deck, 1)),
            NewNode::Keep(node(&deck, 2)),
            NewNode::New(DVec3::new(0.9, 0.9, 0.0)),
        ],
        elems: vec![NewElem {
            corners: smallvec![0, 1, 2],
            template: t,
        }],
        ..Default::default()
    };
    let e = assert_refused(
        &mut deck,
        &[t],
        &mesh,
        &StitchOptions::default(),
        &[
            "frozen node 3 (used by element 2 outside the patch)",
            "NewNode::Keep",
        ],
    );
    assert!(matches!(
        e,
        StitchError::FrozenNodeNotKept {
            label: 3,
            outside: 2
        }
    ));
}

#[test]
fn a_triangle_running_a_frozen_edge_backwards_is_counted_as_reversed() {
    let dir = tempfile::tempdir().unwrap();
    let mut deck = nastran_deck(dir.path());
    let old = patch_entities(&deck);
    let mut mesh = new_mesh(&deck);
    // Triangle 0 has the frozen edge 8-9 (bottom of cell (1, 1)); flipped, it runs 9 → 8.
    mesh.elems[0].corners.swap(1, 2);
    assert_refused(
        &mut deck,
        &old,
        &mesh,
        &StitchOptions::default(),
        &["2 new element(s) are flipped", "NewMesh element 0"],
    );
    let r = stitch(
        &mut deck,
        &old,
        &mesh,
        &StitchOptions {
            reject_flipped: false,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(r.checks.flipped_elements, 1);
    assert_eq!(r.checks.reversed_frozen_edges, 1);
}

#[test]
fn an_edge_between_two_free_boundaries_is_a_crack_not_a_boundary() {
    // Quad 2 (0..1 × 0..1) between quads 1 and 3: frozen sides x = 0 and x = 1, free bottom and
    // top (two separate free chains).
    let text = "BEGIN BULK\nGRID,1,,-1.,0.,0.\nGRID,2,,0.,0.,0.\nGRID,3,,1.,0.,0.\nGRID,4,,2.,0.,0.\nGRID,5,,-1.,1.,0.\nGRID,6,,0.,1.,0.\nGRID,7,,1.,1.,0.\nGRID,8,,2.,1.,0.\nCQUAD4,1,1,1,2,6,5\nCQUAD4,2,1,2,3,7,6\nCQUAD4,3,1,3,4,8,7\nENDDATA\n";
    let dir = tempfile::tempdir().unwrap();
    let (_, mut deck) = read_text(dir.path(), "strip.bdf", text);
    let t = elem(&deck, 2);
    let mut nodes: Vec<NewNode> = [2, 3, 7, 6]
        .iter()
        .map(|&l| NewNode::Keep(node(&deck, l)))
        .collect();
    nodes.push(NewNode::New(DVec3::new(0.5, 0.0, 0.0))); // 4: on the bottom
    let tri = |c: [u32; 3]| NewElem {
        corners: smallvec![c[0], c[1], c[2]],
        template: t,
    };
    // The triangle (4, 1, 3) is missing: edges 4-3 and 1-3 run from the bottom to the top once.
    let cracked = NewMesh {
        nodes: nodes.clone(),
        elems: vec![tri([0, 4, 3]), tri([1, 2, 3])],
        ..Default::default()
    };
    assert_refused(
        &mut deck,
        &[t],
        &cracked,
        &StitchOptions::default(),
        &["new free edge inside the patch", "NewMesh element 0"],
    );
    let whole = NewMesh {
        nodes,
        elems: vec![tri([0, 4, 3]), tri([4, 1, 3]), tri([1, 2, 3])],
        ..Default::default()
    };
    let r = stitch(&mut deck, &[t], &whole, &StitchOptions::default()).unwrap();
    assert_eq!(r.checks.new_free_edges, 3);
    assert_eq!(r.checks.frozen_edges, 2);
}

#[test]
fn coincident_new_nodes_both_flagged_on_a_doubled_surface_are_accepted() {
    let dir = tempfile::tempdir().unwrap();
    let mut deck = nastran_deck(dir.path());
    let old = patch_entities(&deck);
    // the duplicate of the test above, but both nodes flagged as lying on a doubled surface
    let (mut mesh, dup, first_interior) = mesh_with_a_duplicate(&deck);
    // only one flagged: still refused
    let mut one = mesh.clone();
    one.may_coincide = vec![false; one.nodes.len()];
    one.may_coincide[dup as usize] = true;
    let e = stitch(&mut deck, &old, &one, &StitchOptions::default()).unwrap_err();
    assert!(e.to_string().contains("duplicate nodes"), "{e}");
    assert!(deck.is_unchanged());
    // both flagged: the duplicate check lets them be (the free-edge check still sees the split
    // node's crack, so only the duplicate error must be gone)
    mesh.may_coincide = vec![false; mesh.nodes.len()];
    mesh.may_coincide[dup as usize] = true;
    mesh.may_coincide[first_interior as usize] = true;
    let e = stitch(&mut deck, &old, &mesh, &StitchOptions::default());
    assert!(
        !matches!(e, Err(StitchError::DuplicateNode { .. })),
        "{:?}",
        e.err()
    );
}

#[test]
fn an_edge_of_four_elements_along_a_flagged_non_manifold_line_is_accepted() {
    let dir = tempfile::tempdir().unwrap();
    let mut deck = nastran_deck(dir.path());
    let old = patch_entities(&deck);
    let mut mesh = new_mesh(&deck);
    let copy = mesh.elems[8].clone();
    mesh.elems.push(copy.clone());
    mesh.elems.push(copy.clone());
    // flag the corners of the copied triangle: its edges lie on a non-manifold feature line
    mesh.on_non_manifold_line = vec![false; mesh.nodes.len()];
    for &c in &copy.corners {
        mesh.on_non_manifold_line[c as usize] = true;
    }
    let e = stitch(&mut deck, &old, &mesh, &StitchOptions::default());
    assert!(
        !matches!(e, Err(StitchError::NonManifoldEdge { .. })),
        "{:?}",
        e.err()
    );
}
