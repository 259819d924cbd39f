//! Patch selection (stage 1) and the mesh definitions file: behaviour on small hand-built views,
//! the selection syntax, snapshots of the patch report on real decks, and the definitions' errors.

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use glam::DVec3;
use orphan_remesh::defs::{DefsError, MeshDefinitions};
use orphan_remesh::model::ShellKind;
use orphan_remesh::systems::patch::{
    self, check, select, FrozenNode, HardNode, InPatch, NodeFlags, Patch, PatchError, PatchOptions,
    PatchReport, PatchSelection,
};
use orphan_remesh::systems::topology::EdgeTable;
use orphan_remesh::view::{Face, NodeIdx, SurfaceView};

/// A view from positions and corner lists; node labels 1.., element labels 1.., `parts` per
/// element.
fn view(pos: &[[f64; 3]], elems: &[&[u32]], parts: &[u64]) -> SurfaceView {
    let mut v = SurfaceView {
        positions: pos.iter().map(|p| DVec3::from_array(*p)).collect(),
        node_labels: (1..=pos.len() as u64).collect(),
        ..Default::default()
    };
    for (i, e) in elems.iter().enumerate() {
        let mut n = [NodeIdx::INVALID; 4];
        for (k, &x) in e.iter().enumerate() {
            n[k] = NodeIdx(x);
        }
        v.elems.push(Face { n });
        v.elem_labels.push(i as u64 + 1);
        v.parts.push(parts[i]);
        v.kinds.push(if e.len() == 3 {
            ShellKind::Tria3
        } else {
            ShellKind::Quad4
        });
    }
    v
}

/// An `n × n` grid of unit quads in z = 0: node (i, j) has label `j·(n+1) + i + 1`, element
/// (i, j) label `j·n + i + 1` and part `part(i, j)`.
fn grid(n: u32, part: impl Fn(u32, u32) -> u64) -> SurfaceView {
    let mut pos = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            pos.push([i as f64, j as f64, 0.0]);
        }
    }
    let id = |i: u32, j: u32| j * (n + 1) + i;
    let mut corners = Vec::new();
    let mut parts = Vec::new();
    for j in 0..n {
        for i in 0..n {
            corners.push(vec![id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)]);
            parts.push(part(i, j));
        }
    }
    let refs: Vec<&[u32]> = corners.iter().map(|c| c.as_slice()).collect();
    view(&pos, &refs, &parts)
}

fn none(_: u64) -> bool {
    false
}

fn sel(text: &str) -> PatchSelection {
    text.parse()
        .unwrap_or_else(|e| panic!("{text:?} does not parse: {e}"))
}

fn pick(v: &SurfaceView, text: &str, by_part: bool) -> Patch {
    let p = select(v, none, &sel(text), &PatchOptions { by_part })
        .unwrap_or_else(|e| panic!("{text}: {e}"));
    check(&p).unwrap_or_else(|e| panic!("{text}: invariant: {e}"));
    p
}

/// Node labels of the patch nodes carrying `flag`.
fn labels_with(p: &Patch, flag: NodeFlags) -> Vec<u64> {
    p.node_flags
        .iter()
        .zip(&p.view.node_labels)
        .filter(|(f, _)| f.contains(flag))
        .map(|(_, &l)| l)
        .collect()
}

/// Edges as node-label pairs.
fn edge_labels(p: &Patch, edges: &[[NodeIdx; 2]]) -> Vec<[u64; 2]> {
    edges
        .iter()
        .map(|e| e.map(|n| p.view.node_labels[n.idx()]))
        .collect()
}

#[test]
fn the_middle_quad_of_a_3x3_grid_has_four_frozen_edges_and_four_frozen_nodes() {
    let v = grid(3, |_, _| 1);
    let p = pick(&v, "elements:5", false);
    assert_eq!(p.report.elements, 1);
    assert_eq!(p.report.nodes, 4);
    assert_eq!(p.report.frozen_edges, 4);
    assert_eq!(p.report.frozen_nodes, 4);
    assert_eq!(p.report.free_edges, 0);
    assert_eq!(p.view.elem_labels, vec![5]);
    // Nodes (1,1) (2,1) (1,2) (2,2) have labels 6, 7, 10, 11.
    assert_eq!(p.view.node_labels, vec![6, 7, 10, 11]);
    assert_eq!(
        edge_labels(&p, &p.frozen_edges),
        vec![[6, 7], [6, 10], [7, 11], [10, 11]]
    );
    assert_eq!(labels_with(&p, NodeFlags::FROZEN), vec![6, 7, 10, 11]);
}

#[test]
fn a_shell_touching_the_patch_at_one_vertex_freezes_that_node() {
    // Two unit quads sharing node 3 (label 3) only.
    let pos = [
        [0., 0., 0.],
        [1., 0., 0.],
        [1., 1., 0.],
        [0., 1., 0.],
        [2., 1., 0.],
        [2., 2., 0.],
        [1., 2., 0.],
    ];
    let v = view(&pos, &[&[0, 1, 2, 3], &[2, 4, 5, 6]], &[1, 1]);
    let p = pick(&v, "elements:1", false);
    assert_eq!(p.report.frozen_edges, 0);
    assert_eq!(labels_with(&p, NodeFlags::FROZEN), vec![3]);
    assert_eq!(p.report.frozen_nodes, 1);
    // All four sides of the patch quad are the deck's boundary.
    assert_eq!(p.report.free_edges, 4);
    assert_eq!(labels_with(&p, NodeFlags::FREE), vec![1, 2, 3, 4]);
}

#[test]
fn free_edges_of_the_deck_are_free_and_never_frozen() {
    let v = grid(3, |_, _| 1);
    let all = pick(&v, "all", false);
    assert_eq!(all.report.free_edges, 12);
    assert_eq!(all.report.frozen_edges, 0);
    assert_eq!(all.report.frozen_nodes, 0);
    assert_eq!(labels_with(&all, NodeFlags::FREE).len(), 12);
    // The corner quad: two sides on the deck's boundary, two shared with the rest.
    let corner = pick(&v, "elements:1", false);
    assert_eq!(
        edge_labels(&corner, &corner.free_edges),
        vec![[1, 2], [1, 5]]
    );
    assert_eq!(
        edge_labels(&corner, &corner.frozen_edges),
        vec![[2, 6], [5, 6]]
    );
    assert_eq!(labels_with(&corner, NodeFlags::FROZEN), vec![2, 5, 6]);
    // Node 1 is only on free edges: free, not frozen.
    assert_eq!(labels_with(&corner, NodeFlags::FREE), vec![1, 2, 5]);
}

#[test]
fn by_part_freezes_the_edges_between_parts_of_the_patch() {
    // Column 0 is part 1, columns 1 and 2 are part 2: the line x = 1 separates them.
    let v = grid(3, |i, _| if i == 0 { 1 } else { 2 });
    let one = pick(&v, "all", false);
    assert_eq!(one.report.frozen_edges, 0);
    assert_eq!(one.report.parts, vec![1, 2]);
    let by_part = pick(&v, "all", true);
    assert_eq!(
        edge_labels(&by_part, &by_part.frozen_edges),
        vec![[2, 6], [6, 10], [10, 14]]
    );
    assert_eq!(labels_with(&by_part, NodeFlags::FROZEN), vec![2, 6, 10, 14]);
    // The part boundary ends on the deck's boundary: free edges stay as they were.
    assert_eq!(by_part.report.free_edges, one.report.free_edges);
}

#[test]
fn a_box_selects_elements_by_centroid_with_bounds_included() {
    let v = grid(3, |_, _| 1);
    // Centroids are at (i + 0.5, j + 0.5, 0); this box has four of them exactly on its bounds.
    let p = pick(&v, "box:0.5,0.5,0,1.5,1.5,0", false);
    assert_eq!(p.view.elem_labels, vec![1, 2, 4, 5]);
    assert_eq!(p.report.missing_labels, 0);
    // A hair smaller on x: the second column drops out.
    let q = pick(&v, "box:0.5,0.5,0,1.4999,1.5,0", false);
    assert_eq!(q.view.elem_labels, vec![1, 4]);
}

#[test]
fn element_ranges_select_inclusive_label_ranges_and_count_missing_labels() {
    let v = grid(3, |_, _| 1);
    let p = pick(&v, "elements:2-3,8,20-21,3-2000000000", false);
    assert_eq!(p.view.elem_labels, vec![2, 3, 4, 5, 6, 7, 8, 9]);
    // Asked: 2..=2000000000 (ranges merged), found 8.
    assert_eq!(p.report.missing_labels, 2_000_000_000 - 1 - 8);
    let q = pick(&v, "elements:7-8", false);
    assert_eq!(q.view.elem_labels, vec![7, 8]);
    assert_eq!(q.report.missing_labels, 0);
}

#[test]
fn part_selection_keeps_the_parts_and_counts_part_ids_no_shell_carries() {
    let v = grid(3, |i, j| (i + 3 * j) as u64 % 3 + 1);
    let p = pick(&v, "pid:2,7,2", false);
    assert_eq!(p.report.parts, vec![2]);
    assert_eq!(p.view.elem_labels, vec![2, 5, 8]);
    assert_eq!(p.report.missing_labels, 1);
}

#[test]
fn referenced_patch_nodes_become_hard_and_others_do_not_count() {
    let v = grid(3, |_, _| 1);
    let refs = |l: u64| l == 6 || l == 1;
    let p = select(&v, refs, &sel("elements:5"), &PatchOptions::default()).unwrap();
    check(&p).unwrap();
    assert_eq!(labels_with(&p, NodeFlags::HARD), vec![6]);
    assert_eq!(p.report.hard_nodes, 1);
    assert!(p.node_flags[0].contains(NodeFlags::HARD | NodeFlags::FROZEN));
}

#[test]
fn non_manifold_edges_of_the_patch_are_counted_and_frozen_when_shared_outside() {
    // Three triangles on edge 1-2 (a T-junction); the patch is the first two.
    let pos = [
        [0., 0., 0.],
        [1., 0., 0.],
        [0., 1., 0.],
        [0., -1., 0.],
        [0., 0., 1.],
    ];
    let v = view(&pos, &[&[0, 1, 2], &[1, 0, 3], &[0, 1, 4]], &[1, 1, 2]);
    let p = pick(&v, "elements:1-2", false);
    assert_eq!(p.report.non_manifold_edges, 1);
    assert_eq!(edge_labels(&p, &p.frozen_edges), vec![[1, 2]]);
    assert_eq!(p.report.free_edges, 4);
}

#[test]
fn selecting_nothing_is_an_error_that_says_what_exists() {
    let v = grid(3, |i, _| i as u64 + 1);
    let mut texts = Vec::new();
    for s in ["pid:99", "elements:100-250", "box:10,10,10,20,20,20"] {
        let e = select(&v, none, &sel(s), &PatchOptions::default()).unwrap_err();
        assert!(matches!(e, PatchError::EmptySelection { .. }), "{s}: {e:?}");
        texts.push(format!("{s}\n  {e}"));
    }
    let e = select(
        &SurfaceView::default(),
        none,
        &sel("all"),
        &PatchOptions::default(),
    )
    .unwrap_err();
    texts.push(format!("all on an empty view\n  {e}"));
    let text = texts.join("\n");
    assert!(text.contains("part ids 1, 2, 3"), "{text}");
    assert!(text.contains("labels 1..9"), "{text}");
    common::snapshot_settings().bind(|| insta::assert_snapshot!("patch_empty_selection", text));
}

#[test]
fn a_box_with_min_above_max_or_nan_is_an_error() {
    let v = grid(3, |_, _| 1);
    let opts = PatchOptions::default();
    for (min, max) in [
        (DVec3::new(0., 2., 0.), DVec3::new(1., 1., 1.)),
        (DVec3::new(0., f64::NAN, 0.), DVec3::new(1., 1., 1.)),
    ] {
        let e = select(&v, none, &PatchSelection::Box { min, max }, &opts).unwrap_err();
        assert!(matches!(e, PatchError::InvalidBox { .. }), "{e:?}");
    }
    let e = select(&v, none, &PatchSelection::Elements(vec![(9, 3)]), &opts).unwrap_err();
    assert_eq!(
        e.to_string(),
        "patch selection element range 9-3 starts above its end; write it as 3-9"
    );
}

#[test]
fn an_inconsistent_view_is_an_error_not_a_panic() {
    let mut v = grid(2, |_, _| 1);
    v.parts.pop();
    let e = select(&v, none, &PatchSelection::All, &PatchOptions::default()).unwrap_err();
    assert!(
        e.to_string()
            .contains("column parts has 3 entries for 4 elements"),
        "{e}"
    );
    let mut w = grid(2, |_, _| 1);
    w.elems[1].n[2] = NodeIdx(99);
    let e = select(&w, none, &PatchSelection::All, &PatchOptions::default()).unwrap_err();
    assert!(
        e.to_string()
            .contains("element 2 (index 1) names node index"),
        "{e}"
    );
}

#[test]
fn check_finds_broken_patches() {
    let v = grid(3, |_, _| 1);
    let good = pick(&v, "elements:1", false);
    let mut p = good.clone();
    let n = p.frozen_edges[0][0].idx();
    p.node_flags[n] = NodeFlags::NONE;
    assert!(check(&p).unwrap_err().contains("lacks its flag"));
    let mut p = good.clone();
    p.frozen_edges.reverse();
    assert!(check(&p).unwrap_err().contains("not strictly sorted"));
    let mut p = good.clone();
    p.free_edges.push(p.frozen_edges[1]);
    p.report.free_edges += 1;
    assert!(check(&p).is_err());
    let mut p = good.clone();
    p.report.hard_nodes = 3;
    assert!(check(&p).unwrap_err().contains("report.hard_nodes"));
    let mut p = good;
    p.frozen_edges[0] = [NodeIdx(0), NodeIdx(3)]; // a diagonal, not an edge
    assert!(check(&p).unwrap_err().contains("not an edge of the patch"));
}

#[test]
fn subset_keeps_element_order_drops_unused_nodes_and_keeps_node_order() {
    let v = grid(2, |i, j| (10 * j + i) as u64);
    let s = v.subset(&[false, true, false, true]);
    assert_eq!(s.elem_labels, vec![2, 4]);
    assert_eq!(s.parts, vec![1, 11]);
    // Element 2 uses labels 2 3 6 5, element 4 uses 5 6 9 8.
    assert_eq!(s.node_labels, vec![2, 3, 5, 6, 8, 9]);
    let corners: Vec<Vec<u64>> = s
        .elems
        .iter()
        .map(|f| f.corners().iter().map(|c| s.node_labels[c.idx()]).collect())
        .collect();
    assert_eq!(corners, vec![vec![2, 3, 6, 5], vec![5, 6, 9, 8]]);
    assert!(s.node_entities.is_empty() && s.elem_entities.is_empty());
    assert_eq!(s.positions[0], v.positions[1]);
}

// ---------------------------------------------------------------------------------------------
// Selection syntax

#[test]
fn selection_texts_parse_to_their_selection() {
    let cases: Vec<(&str, PatchSelection)> = vec![
        ("all", PatchSelection::All),
        ("  ALL ", PatchSelection::All),
        ("pid:3,5", PatchSelection::Parts(vec![3, 5])),
        ("pid: 3 , 5", PatchSelection::Parts(vec![3, 5])),
        (
            "elements:100-250,300",
            PatchSelection::Elements(vec![(100, 250), (300, 300)]),
        ),
        (
            "Elements:100 - 250",
            PatchSelection::Elements(vec![(100, 250)]),
        ),
        (
            "box:-1,0,0.5,2,3e1,4",
            PatchSelection::Box {
                min: DVec3::new(-1.0, 0.0, 0.5),
                max: DVec3::new(2.0, 30.0, 4.0),
            },
        ),
    ];
    for (text, want) in cases {
        assert_eq!(sel(text), want, "{text}");
    }
}

#[test]
fn bad_selection_texts_name_the_bad_token_and_show_the_syntax() {
    let bad = [
        "",
        "everything",
        "all:3",
        "pid:",
        "pid:3,x",
        "pid:3,,5",
        "pid:-2",
        "elements:250-100",
        "elements:1-a",
        "elements:5,",
        "box:1,2,3",
        "box:0,0,0,1,1,nan",
        "box:0,5,0,1,1,1",
    ];
    let mut out = String::new();
    for text in bad {
        let e = text.parse::<PatchSelection>().expect_err(text);
        assert!(e.to_string().contains(patch::SELECTION_SYNTAX), "{e}");
        out.push_str(&format!("{text:?}\n  {e}\n"));
    }
    common::snapshot_settings().bind(|| insta::assert_snapshot!("patch_selection_errors", out));
}

// ---------------------------------------------------------------------------------------------
// Real decks

fn read(path: &Path) -> orphan_remesh::Deck {
    orphan_remesh::io::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn report(deck: &orphan_remesh::Deck, text: &str, by_part: bool) -> PatchReport {
    let v = SurfaceView::of_deck(deck);
    let refs = &deck.model.referenced_nodes;
    let p = select(
        &v,
        |l| refs.contains(&l),
        &sel(text),
        &PatchOptions { by_part },
    )
    .unwrap_or_else(|e| panic!("{text}: {e}"));
    check(&p).unwrap_or_else(|e| panic!("{text}: {e}"));
    p.report
}

/// The whole deck as the patch agrees with the topology inspection: free and non-manifold
/// edges are the deck's, and with `by_part` the frozen edges are the edges between parts.
fn assert_whole_deck_matches_topology(
    deck: &orphan_remesh::Deck,
    all: &PatchReport,
    by_part: &PatchReport,
) {
    let v = SurfaceView::of_deck(deck);
    let topo = EdgeTable::build(&v).topology(&v);
    assert_eq!(all.elements, v.elems.len());
    assert_eq!(all.free_edges, topo.free_edges);
    assert_eq!(all.non_manifold_edges, topo.non_manifold_edges);
    assert_eq!(all.frozen_edges, 0);
    assert_eq!(by_part.frozen_edges, topo.edges_between_parts);
    let refs = &deck.model.referenced_nodes;
    let hard = v.node_labels.iter().filter(|l| refs.contains(l)).count();
    assert_eq!(all.hard_nodes, hard);
}

const W1000_SELECTIONS: [&str; 3] = ["all", "pid:1,2", "box:3000,-1400,-1710,3300,-990,-1180"];

#[test]
fn w1000_patch_reports_match_their_snapshots() {
    let deck = read(&common::fixture("real/W1000BOstat.dat"));
    let mut reports = BTreeMap::new();
    for text in W1000_SELECTIONS {
        reports.insert(text, report(&deck, text, false));
    }
    reports.insert("all (by part)", report(&deck, "all", true));
    assert_whole_deck_matches_topology(&deck, &reports["all"], &reports["all (by part)"]);
    let all = &reports["all"];
    assert_eq!(all.elements, 5740);
    assert_eq!(all.frozen_edges, 0);
    assert!(all.hard_nodes > 0, "RBE2/CELAS2 nodes are hard");
    assert!(reports["pid:1,2"].frozen_edges > 0);
    assert!(
        reports["all (by part)"].frozen_edges > 0,
        "W1000 has edges between parts"
    );
    common::snapshot_settings().bind(|| insta::assert_yaml_snapshot!("patch_w1000", reports));
}

#[test]
fn run_tags_the_patch_in_the_world_and_retags_on_a_new_selection() {
    let mut deck = read(&common::fixture("real/W1000BOstat.dat"));
    let count = |deck: &orphan_remesh::Deck| {
        (
            deck.world.query::<&InPatch>().iter().count(),
            deck.world.query::<&FrozenNode>().iter().count(),
            deck.world.query::<&HardNode>().iter().count(),
        )
    };
    let p = patch::run(&mut deck, &sel("pid:1,2"), &PatchOptions::default()).unwrap();
    assert_eq!(
        count(&deck),
        (
            p.report.elements,
            p.report.frozen_nodes,
            p.report.hard_nodes
        )
    );
    assert!(p.report.frozen_nodes > 0);
    // Every tagged element is a patch element.
    for &e in &p.view.elem_entities {
        assert!(deck.world.get::<&InPatch>(e).is_ok());
    }
    let q = patch::run(&mut deck, &sel("all"), &PatchOptions::default()).unwrap();
    assert_eq!(count(&deck), (5740, 0, q.report.hard_nodes));
    // A failed run leaves the tags as they were.
    assert!(patch::run(&mut deck, &sel("pid:999"), &PatchOptions::default()).is_err());
    assert_eq!(count(&deck), (5740, 0, q.report.hard_nodes));
}

#[test]
fn selection_is_deterministic_on_a_generated_panel() {
    use orphan_remesh::generate::{panel_assembly, PanelOptions};
    let v = panel_assembly(&PanelOptions {
        shells: 20_000,
        ..Default::default()
    });
    let a = select(
        &v,
        |l| l % 97 == 0,
        &sel("pid:3,4"),
        &PatchOptions { by_part: true },
    )
    .unwrap();
    let b = select(
        &v,
        |l| l % 97 == 0,
        &sel("pid:3,4"),
        &PatchOptions { by_part: true },
    )
    .unwrap();
    check(&a).unwrap();
    assert_eq!(a.report, b.report);
    assert_eq!(a.frozen_edges, b.frozen_edges);
    assert_eq!(a.node_flags, b.node_flags);
    // Two strips of a panel: frozen on both strip ends, by_part adds the line between them.
    let ny = ((20_000f64 / 2.0).sqrt().round()) as usize;
    assert_eq!(a.report.frozen_edges, 3 * ny);
}

/// The frozen and free edges and the frozen nodes by brute force: every element side into a
/// map from node-label pair to the elements on it.
fn naive(
    v: &SurfaceView,
    keep: &[bool],
    by_part: bool,
) -> (Vec<[u64; 2]>, Vec<[u64; 2]>, Vec<u64>) {
    let mut sides: BTreeMap<[u64; 2], Vec<usize>> = BTreeMap::new();
    let mut outside_nodes = std::collections::BTreeSet::new();
    for (e, f) in v.elems.iter().enumerate() {
        let c = f.corners();
        for i in 0..c.len() {
            let (a, b) = (
                v.node_labels[c[i].idx()],
                v.node_labels[c[(i + 1) % c.len()].idx()],
            );
            sides.entry([a.min(b), a.max(b)]).or_default().push(e);
            if !keep[e] {
                outside_nodes.insert(a);
            }
        }
    }
    let (mut frozen, mut free) = (Vec::new(), Vec::new());
    let mut frozen_nodes = std::collections::BTreeSet::new();
    for (edge, es) in &sides {
        let ins: Vec<usize> = es.iter().copied().filter(|&e| keep[e]).collect();
        if ins.is_empty() || edge[0] == edge[1] {
            continue;
        }
        let mixed = ins.iter().any(|&e| v.parts[e] != v.parts[ins[0]]);
        if ins.len() < es.len() || (by_part && mixed) {
            frozen.push(*edge);
            frozen_nodes.extend(edge.iter().copied());
        } else if es.len() == 1 {
            free.push(*edge);
        }
    }
    let patch_nodes: std::collections::BTreeSet<u64> = v
        .elems
        .iter()
        .zip(keep)
        .filter(|(_, &k)| k)
        .flat_map(|(f, _)| f.corners().iter().map(|c| v.node_labels[c.idx()]))
        .collect();
    frozen_nodes.extend(patch_nodes.intersection(&outside_nodes).copied());
    (frozen, free, frozen_nodes.into_iter().collect())
}

#[test]
fn random_label_ranges_give_the_frozen_and_free_edges_of_a_brute_force_count() {
    use orphan_remesh::generate::{panel_assembly, PanelOptions};
    let v = panel_assembly(&PanelOptions {
        shells: 2_000,
        parts: 5,
        tria_every: 7,
        ..Default::default()
    });
    let n = v.elems.len() as u64;
    let mut rng = common::Rng(0x9E37_79B9_7F4A_7C15);
    let (mut seen_frozen, mut seen_free) = (0, 0);
    for round in 0..24 {
        let ranges: Vec<(u64, u64)> = (0..1 + rng.next() % 6)
            .map(|_| {
                let a = 1 + rng.next() % n;
                (a, (a + rng.next() % (n / 4)).min(n + 50))
            })
            .collect();
        let sel = PatchSelection::Elements(ranges.clone());
        let keep: Vec<bool> = v
            .elem_labels
            .iter()
            .map(|l| ranges.iter().any(|r| (r.0..=r.1).contains(l)))
            .collect();
        let by_part = round % 2 == 1;
        let p = select(&v, none, &sel, &PatchOptions { by_part }).unwrap();
        check(&p).unwrap();
        let (frozen, free, frozen_nodes) = naive(&v, &keep, by_part);
        assert_eq!(edge_labels(&p, &p.frozen_edges), frozen, "{sel}");
        assert_eq!(edge_labels(&p, &p.free_edges), free, "{sel}");
        assert_eq!(labels_with(&p, NodeFlags::FROZEN), frozen_nodes, "{sel}");
        assert_eq!(p.report.elements, keep.iter().filter(|&&k| k).count());
        seen_frozen += frozen.len();
        seen_free += free.len();
    }
    assert!(
        seen_frozen > 0 && seen_free > 0,
        "the rounds exercise both rules"
    );
}

#[test]
fn shared_data_patch_reports_match_their_snapshots() {
    let Some(dir) = common::shared_data() else {
        return;
    };
    let files = [
        "car6_crash.k",
        "wheel.k",
        "wingbox_stitched_together-000.bdf",
        "W1000BOstat.dat",
        "hinge.stl",
        "lever.stl",
        "fandisk.off",
    ];
    for name in files {
        let path = dir.join(name);
        if !path.is_file() {
            continue;
        }
        let deck = read(&path);
        let mut reports = BTreeMap::new();
        reports.insert("all", report(&deck, "all", false));
        reports.insert("all (by part)", report(&deck, "all", true));
        assert_whole_deck_matches_topology(&deck, &reports["all"], &reports["all (by part)"]);
        let snap = format!("patch_shared_{}", name.replace(['.', '-'], "_"));
        common::snapshot_settings().bind(|| insta::assert_yaml_snapshot!(snap, reports));
    }
}

// ---------------------------------------------------------------------------------------------
// Mesh definitions

#[test]
fn the_example_definitions_file_loads_with_every_field() {
    let d = MeshDefinitions::load(&common::fixture("defs/example.toml")).unwrap();
    assert_eq!(d.patch, "pid:1,2");
    assert_eq!(d.selection().unwrap(), PatchSelection::Parts(vec![1, 2]));
    assert_eq!(d.feature_angle, 35.0);
    assert_eq!(d.weak_angle, Some(15.0));
    assert_eq!(d.weak_angle(), 15.0);
    assert_eq!(d.clue_edges, vec![[1001, 1002], [1002, 1003]]);
    assert!(d.by_part);
    assert_eq!(d.element, orphan_remesh::defs::ElementKind::Tri);
    assert_eq!(d.size, Some(12.0));
    assert_eq!(d.size_factor, None);
    assert_eq!(d.target_size(3.0), 12.0);
    assert_eq!(d.transition, 1.3);
    assert_eq!(d.sliver_ratio, 0.04);
    assert_eq!(d.node_label_start, Some(500001));
    assert_eq!(d.element_label_start, Some(500001));
}

#[test]
fn a_missing_weak_angle_is_half_the_feature_angle() {
    let d = MeshDefinitions::from_toml("feature_angle = 50\n", Path::new("d.toml")).unwrap();
    assert_eq!(d.weak_angle, None);
    assert_eq!(d.weak_angle(), 25.0);
}

#[test]
fn bad_definitions_give_errors_naming_the_file_and_line() {
    let cases = [
        ("unknown field", "feature_angle = 40\nfeture_angle = 30\n"),
        (
            "angle out of range",
            "patch = \"all\"\n\nfeature_angle = 200.0\n",
        ),
        ("weak above strong", "feature_angle = 30\nweak_angle = 45\n"),
        ("negative weak angle", "weak_angle = -1\n"),
        ("malformed TOML", "feature_angle = 40\nby_part = \n"),
        ("wrong type", "by_part = \"yes\"\n"),
        ("bad patch text", "# a comment\npatch = \"pid:3,x\"\n"),
        (
            "clue edge with one node twice",
            "clue_edges = [\n  [1, 2],\n  [7, 7],\n]\n",
        ),
        ("negative node label", "clue_edges = [[1, -2]]\n"),
        ("size and size factor", "size = 5.0\nsize_factor = 2.0\n"),
        ("zero size", "# size\nsize = 0.0\n"),
        ("transition not above 1", "transition = 0.9\n"),
        ("sliver ratio above 0.5", "sliver_ratio = 0.8\n"),
        ("unknown element type", "element = \"hex\"\n"),
        ("label start 0", "node_label_start = 0\n"),
    ];
    let path = Path::new("defs/run.toml");
    let mut out = String::new();
    for (what, text) in cases {
        let e = MeshDefinitions::from_toml(text, path).expect_err(what);
        let msg = e.to_string();
        assert!(msg.starts_with("defs/run.toml:"), "{what}: {msg}");
        let line = match &e {
            DefsError::Toml { line, .. } | DefsError::Invalid { line, .. } => *line,
            DefsError::Io { .. } => 0,
        };
        assert!(line > 0, "{what}: no line in {msg}");
        out.push_str(&format!("{what}\n  {msg}\n"));
    }
    let msg = out.clone();
    assert!(msg.contains("defs/run.toml:2:"), "{msg}");
    assert!(
        msg.contains("defs/run.toml:3: field `clue_edges[1]`"),
        "{msg}"
    );
    common::snapshot_settings().bind(|| insta::assert_snapshot!("defs_errors", out));
}

#[test]
fn a_missing_definitions_file_is_an_error_naming_it() {
    let p = common::fixture("defs/no_such_file.toml");
    let e = MeshDefinitions::load(&p).unwrap_err();
    assert!(matches!(e, DefsError::Io { .. }));
    assert!(
        e.to_string().contains("no_such_file.toml: cannot read"),
        "{e}"
    );
}

#[test]
fn validate_without_a_file_names_the_field() {
    let d = MeshDefinitions {
        feature_angle: f64::NAN,
        ..Default::default()
    };
    let e = d.validate().unwrap_err().to_string();
    assert!(
        e.starts_with("mesh definitions: field `feature_angle`: NaN"),
        "{e}"
    );
}
