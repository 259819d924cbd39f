//! Quality metrics and topology against the independent `mesh_quality.py` (fixtures and expected
//! JSON in `tests/fixtures/quality/`, see its README), plus determinism and speed checks.

mod common;

use std::path::Path;

use glam::DVec3;
use orphan_remesh::model::ShellKind;
use orphan_remesh::quality::{self, element_metrics, evaluate};
use orphan_remesh::systems::topology::EdgeTable;
use orphan_remesh::view::{Face, NodeIdx, SurfaceView};
use serde_json::Value;

/// A minimal free-field Nastran parser for the fixtures (GRID, CTRIA3, CQUAD4 only), so these tests
/// do not depend on the crate's reader. Nodes are sorted by label, like `SurfaceView::of_deck`.
fn parse_free_field(path: &Path) -> SurfaceView {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut grids: Vec<(u64, DVec3)> = Vec::new();
    let mut shells: Vec<(u64, u64, Vec<u64>)> = Vec::new();
    for (no, line) in text.lines().enumerate() {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let int = |i: usize| -> u64 {
            f[i].parse()
                .unwrap_or_else(|_| panic!("line {}: field {i}: {:?}", no + 1, f[i]))
        };
        let real = |i: usize| -> f64 {
            f[i].parse()
                .unwrap_or_else(|_| panic!("line {}: field {i}: {:?}", no + 1, f[i]))
        };
        match f[0] {
            "GRID" => grids.push((int(1), DVec3::new(real(3), real(4), real(5)))),
            "CTRIA3" => shells.push((int(1), int(2), (3..6).map(int).collect())),
            "CQUAD4" => shells.push((int(1), int(2), (3..7).map(int).collect())),
            _ => {}
        }
    }
    grids.sort_by_key(|g| g.0);
    shells.sort_by_key(|s| s.0);
    let mut v = SurfaceView {
        positions: grids.iter().map(|g| g.1).collect(),
        node_labels: grids.iter().map(|g| g.0).collect(),
        ..Default::default()
    };
    for (label, pid, nodes) in shells {
        let mut n = [NodeIdx::INVALID; 4];
        for (k, l) in nodes.iter().enumerate() {
            n[k] = NodeIdx(v.node_labels.binary_search(l).expect("defined GRID") as u32);
        }
        v.elems.push(Face { n });
        v.elem_labels.push(label);
        v.parts.push(pid);
        v.kinds.push(if nodes.len() == 3 {
            ShellKind::Tria3
        } else {
            ShellKind::Quad4
        });
    }
    v
}

fn expected(name: &str) -> Value {
    let p = common::fixture(&format!("quality/{name}"));
    serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap()
}

fn close(a: f64, b: f64) -> bool {
    a == b || (a - b).abs() <= 1e-6 * a.abs().max(b.abs()) + 1e-12
}

/// Compare one stats object of mesh_quality (`want`) with ours (`got`): every key of `want`
/// must be in `got` and agree; `null` must match `null`.
fn cmp_stats(ctx: &str, want: &Value, got: &Value, errors: &mut Vec<String>) {
    match (want, got) {
        (Value::Null, Value::Null) => {}
        (Value::Object(w), Value::Object(g)) => {
            for (k, wv) in w {
                let Some(gv) = g.get(k) else {
                    errors.push(format!("{ctx}.{k}: missing (want {wv})"));
                    continue;
                };
                match (wv.as_f64(), gv.as_f64()) {
                    (Some(a), Some(b)) if k == "n" => {
                        if a != b {
                            errors.push(format!("{ctx}.{k}: want {a}, got {b}"));
                        }
                    }
                    (Some(a), Some(b)) => {
                        if !close(a, b) {
                            errors.push(format!("{ctx}.{k}: want {a:e}, got {b:e}"));
                        }
                    }
                    _ => errors.push(format!("{ctx}.{k}: want {wv}, got {gv}")),
                }
            }
        }
        _ => errors.push(format!("{ctx}: want {want}, got {got}")),
    }
}

fn check_against_mesh_quality(bdf: &str, json: &str, size: Option<f64>) {
    let view = parse_free_field(&common::fixture(&format!("quality/{bdf}")));
    check_view(bdf, &view, &expected(json), size);
}

/// Compare `evaluate(view, size)` with mesh_quality's JSON `want`.
fn check_view(bdf: &str, view: &SurfaceView, want: &Value, size: Option<f64>) {
    let report = evaluate(view, size);
    let got = serde_json::to_value(&report).unwrap();
    assert_eq!(got["schema"], "orphan-remesh.quality/1");
    let mut errors = Vec::new();
    let counts = &want["counts"];
    assert_eq!(got["elements"], counts["elements"], "{bdf}: elements");
    for (theirs, ours, metrics) in [
        (
            "triangles",
            "tria",
            &[
                "scaled_jacobian",
                "min_angle_deg",
                "max_angle_deg",
                "aspect_ratio",
                "edge_ratio",
            ][..],
        ),
        (
            "quads",
            "quad",
            &[
                "scaled_jacobian",
                "min_angle_deg",
                "max_angle_deg",
                "aspect_ratio",
                "edge_ratio",
                "warpage_deg",
            ][..],
        ),
    ] {
        let n = counts[theirs].as_u64().unwrap();
        if n == 0 {
            assert!(
                want.get(theirs).is_none() && got[ours].is_null(),
                "{bdf}: no {theirs}"
            );
            continue;
        }
        assert_eq!(got[ours]["count"].as_u64(), Some(n), "{bdf}: {ours}.count");
        for m in metrics {
            cmp_stats(
                &format!("{bdf}: {ours}.{m}"),
                &want[theirs][m],
                &got[ours][m],
                &mut errors,
            );
        }
    }
    cmp_stats(
        &format!("{bdf}: scaled_jacobian_all"),
        &want["scaled_jacobian_all"],
        &got["scaled_jacobian_all"],
        &mut errors,
    );
    // edge lengths ("target_h" is our top-level "size")
    let mut wel = want["edge_length"].clone();
    if let Some(h) = wel.as_object_mut().and_then(|o| o.remove("target_h")) {
        assert_eq!(got["size"], h, "{bdf}: size");
    } else {
        assert!(got["size"].is_null() && got["edge_length"]["rel"].is_null());
    }
    let wrel = wel.as_object_mut().and_then(|o| o.remove("rel"));
    cmp_stats(
        &format!("{bdf}: edge_length"),
        &wel,
        &got["edge_length"],
        &mut errors,
    );
    if let Some(r) = wrel {
        cmp_stats(
            &format!("{bdf}: edge_length.rel"),
            &r,
            &got["edge_length"]["rel"],
            &mut errors,
        );
    }
    // topology, exactly
    let wt = &want["topology"];
    let gt = &got["topology"];
    for (theirs, ours) in [
        ("n_edges", "edges"),
        ("free_edges", "free_edges"),
        ("manifold_interior_edges", "manifold_edges"),
        ("non_manifold_edges", "non_manifold_edges"),
        ("boundary_loops", "boundary_loops"),
        ("used_nodes", "used_nodes"),
        ("unused_nodes", "unused_nodes"),
        ("components", "components"),
        ("euler_characteristic", "euler_characteristic"),
        ("duplicate_nodes_exact", "duplicate_nodes"),
        (
            "elements_with_repeated_nodes",
            "elements_with_repeated_nodes",
        ),
        ("edges_between_parts", "edges_between_parts"),
    ] {
        if wt[theirs] != gt[ours] {
            errors.push(format!(
                "{bdf}: topology.{ours}: want {}, got {}",
                wt[theirs], gt[ours]
            ));
        }
    }
    // per-part element counts
    let wp = want["parts"]["per_part"].as_object().unwrap();
    let gp = got["parts"].as_array().unwrap();
    assert_eq!(wp.len(), gp.len(), "{bdf}: number of parts");
    for p in gp {
        let w = &wp[&p["id"].to_string()];
        let count = |k: &str| p[k]["count"].as_u64().unwrap_or(0);
        assert_eq!(
            Some(count("tria")),
            w["triangles"].as_u64(),
            "{bdf}: part {} trias",
            p["id"]
        );
        assert_eq!(
            Some(count("quad")),
            w["quads"].as_u64(),
            "{bdf}: part {} quads",
            p["id"]
        );
        assert_eq!(p["elements"], w["elements"]);
    }
    assert!(
        errors.is_empty(),
        "{} disagreements with mesh_quality.py:\n{}",
        errors.len(),
        errors.join("\n")
    );
    // the text table renders every type present
    let text = quality::render_text(&report);
    assert!(text.contains(&format!("{} elements", report.elements)));
}

#[test]
fn warped_patch_matches_mesh_quality() {
    check_against_mesh_quality("warped_patch.bdf", "warped_patch.bdf.expected.json", None);
}

#[test]
fn mixed_plate_matches_mesh_quality() {
    check_against_mesh_quality("mixed_plate.bdf", "mixed_plate.bdf.expected.json", None);
}

#[test]
fn collapsed_quads_match_mesh_quality() {
    check_against_mesh_quality("collapsed.bdf", "collapsed.bdf.expected.json", None);
}

#[test]
fn reflex_quads_match_mesh_quality() {
    check_against_mesh_quality("reflex.bdf", "reflex.bdf.expected.json", None);
}

#[test]
fn random_mesh_matches_mesh_quality() {
    check_against_mesh_quality("random.bdf", "random.bdf.expected.json", None);
}

#[test]
fn random_mesh_with_size_matches_mesh_quality() {
    check_against_mesh_quality("random.bdf", "random.bdf.h0.25.expected.json", Some(0.25));
}

#[test]
fn per_part_statistics_partition_the_elements() {
    let view = parse_free_field(&common::fixture("quality/random.bdf"));
    let r = evaluate(&view, None);
    let m = element_metrics(&view);
    for p in &r.parts {
        let q = p.quad.as_ref().unwrap();
        // the min scaled Jacobian of a part is the min over its quads, computed independently
        let want = (0..view.elems.len())
            .filter(|&i| view.parts[i] == p.id && !view.elems[i].is_tria())
            .map(|i| m.scaled_jacobian[i])
            .fold(f64::INFINITY, f64::min);
        assert_eq!(q.scaled_jacobian.as_ref().unwrap().min, want);
    }
    let total: usize = r.parts.iter().map(|p| p.elements).sum();
    assert_eq!(total, view.elems.len());
    let json = serde_json::to_value(&r).unwrap();
    for key in ["min", "mean"] {
        assert!(json["quad"]["scaled_jacobian"][key].is_f64());
        assert!(json["tria"]["scaled_jacobian"][key].is_f64());
    }
    assert!(json["quad"]["warpage_deg"]["max"].is_f64());
    assert!(json["quad"]["warpage_verdict"]["min"].is_f64());
    assert!(json["tria"]["min_angle_deg"]["min"].is_f64());
    assert!(json["tria"].get("warpage_deg").is_none());
}

/// A structured wavy quad/tria mesh of about `n` elements.
fn synthetic(nx: usize, ny: usize) -> SurfaceView {
    let mut v = SurfaceView::default();
    for j in 0..=ny {
        for i in 0..=nx {
            let (x, y) = (i as f64, j as f64);
            v.positions.push(DVec3::new(
                x + 0.1 * (y * 0.3).sin(),
                y,
                0.2 * (x * 0.1).sin() * (y * 0.07).cos(),
            ));
            v.node_labels.push((j * (nx + 1) + i + 1) as u64);
        }
    }
    let id = |i: usize, j: usize| NodeIdx((j * (nx + 1) + i) as u32);
    for j in 0..ny {
        for i in 0..nx {
            let q = [id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)];
            let pid = (i * 4 / nx) as u64 + 1;
            if (i + j) % 7 == 0 {
                for t in [[q[0], q[1], q[2]], [q[0], q[2], q[3]]] {
                    v.elems.push(Face {
                        n: [t[0], t[1], t[2], NodeIdx::INVALID],
                    });
                    v.parts.push(pid);
                    v.kinds.push(ShellKind::Tria3);
                }
            } else {
                v.elems.push(Face { n: q });
                v.parts.push(pid);
                v.kinds.push(ShellKind::Quad4);
            }
        }
    }
    v.elem_labels = (1..=v.elems.len() as u64).collect();
    v
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let view = synthetic(300, 250);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            (
                element_metrics(&view),
                EdgeTable::build(&view),
                serde_json::to_string(&evaluate(&view, Some(1.0))).unwrap(),
            )
        })
    };
    let (m1, t1, j1) = run(1);
    let (m3, t3, j3) = run(3);
    for ((name, a), (_, b)) in m1.fields().iter().zip(m3.fields().iter()) {
        let same = a
            .iter()
            .zip(b.iter())
            .all(|(x, y)| x.to_bits() == y.to_bits());
        assert!(same, "{name} differs between 1 and 3 threads");
    }
    assert_eq!(t1, t3);
    assert_eq!(j1, j3);
}

#[test]
fn structured_mesh_topology_and_timing() {
    // 1000 x 500 cells: about 570k elements. Timings are printed (debug build: the crate itself is
    // unoptimised, dependencies are at opt-level 2).
    let (nx, ny) = (1000, 500);
    let view = synthetic(nx, ny);
    let t0 = std::time::Instant::now();
    let table = EdgeTable::build(&view);
    let t_edges = t0.elapsed();
    let topo = table.topology(&view);
    let t_topo = t0.elapsed() - t_edges;
    let t1 = std::time::Instant::now();
    let m = element_metrics(&view);
    let t_metrics = t1.elapsed();
    let t2 = std::time::Instant::now();
    let r = quality::evaluate_with(&view, &m, &table, None);
    let t_stats = t2.elapsed();
    eprintln!(
        "{} elements: edge table {:?}, topology {:?}, metrics {:?}, statistics {:?} (debug)",
        view.elems.len(),
        t_edges,
        t_topo,
        t_metrics,
        t_stats
    );
    let split = (0..ny)
        .map(|j| (0..nx).filter(|i| (i + j) % 7 == 0).count())
        .sum::<usize>();
    let edges = nx * (ny + 1) + ny * (nx + 1) + split;
    assert_eq!(topo.edges, edges);
    assert_eq!(topo.free_edges, 2 * (nx + ny));
    assert_eq!(topo.non_manifold_edges, 0);
    assert_eq!(topo.boundary_loops, 1);
    assert_eq!(topo.components, 1);
    assert_eq!(topo.euler_characteristic, 1);
    // four part columns: 3 borders of ny edges each
    assert_eq!(topo.edges_between_parts, 3 * ny);
    assert_eq!(r.elements, nx * ny + split);
    assert!(
        r.quad
            .as_ref()
            .unwrap()
            .scaled_jacobian
            .as_ref()
            .unwrap()
            .min
            > 0.9
    );
}

// ------------------------------------------------------------------------------ info

use orphan_remesh::deck::{DeckBuilder, DeckStyle, NastranField, SourceFile};
use orphan_remesh::error::Severity;
use orphan_remesh::model::{
    card_name, CardSpan, NodeRefs, Part, PartId, RawNode, RawPart, RawRef, RawShell,
};
use orphan_remesh::{info, Deck, Format};

fn span(line: u32) -> CardSpan {
    CardSpan {
        file: 0,
        line,
        start: line as u64 * 10,
        end: line as u64 * 10 + 10,
    }
}

/// A small deck built directly: a 2 x 1 quad strip in part 1 (PSHELL t = 1.2), two trias in
/// part 2 (no property card), a CQUAD8, a duplicate node, a CBUSH and an SPC1.
fn small_deck() -> Deck {
    let mut b = DeckBuilder::default();
    b.add_file(SourceFile {
        path: "model/small.bdf".into(),
        include_name: None,
        included_from: None,
        bytes: vec![b' '; 400],
    });
    let pts = [
        (1, [0.0, 0.0, 0.0]),
        (2, [1.0, 0.0, 0.0]),
        (3, [2.0, 0.0, 0.0]),
        (4, [0.0, 1.0, 0.0]),
        (5, [1.0, 1.0, 0.0]),
        (6, [2.0, 1.0, 0.25]),
        (7, [3.0, 0.5, 0.0]),
        (8, [2.0, 1.0, 0.25]), // same place as 6
        (9, [5.0, 5.0, 5.0]),  // unused by shells
        (10, [4.0, 0.0, 0.0]),
        (11, [4.0, 1.0, 0.0]),
        (12, [5.0, 1.0, 0.0]),
        (13, [5.0, 0.0, 0.0]),
        (14, [4.5, 0.0, 0.0]),
    ];
    for (i, (l, p)) in pts.iter().enumerate() {
        b.nodes.push(RawNode {
            label: *l,
            pos: DVec3::from_array(*p),
            span: span(i as u32 + 1),
        });
        b.count_card("GRID");
    }
    let shell = |label, kind, card: &str, pid, nodes: &[u64], mid: &[u64], line| RawShell {
        label,
        kind,
        card: card_name(card),
        pid,
        nodes: nodes.iter().copied().collect(),
        mid: mid.iter().copied().collect(),
        thickness: None,
        span: span(line),
    };
    b.shells.push(shell(
        101,
        ShellKind::Quad4,
        "CQUAD4",
        1,
        &[1, 2, 5, 4],
        &[],
        20,
    ));
    b.shells.push(shell(
        102,
        ShellKind::Quad4,
        "CQUAD4",
        1,
        &[2, 3, 6, 5],
        &[],
        21,
    ));
    b.shells.push(shell(
        103,
        ShellKind::Tria3,
        "CTRIA3",
        2,
        &[3, 7, 8],
        &[],
        22,
    ));
    b.shells.push(shell(
        104,
        ShellKind::Tria3,
        "CTRIA3",
        2,
        &[3, 8, 6],
        &[],
        23,
    ));
    b.shells.push(shell(
        105,
        ShellKind::Quad8,
        "CQUAD8",
        1,
        &[10, 13, 12, 11],
        &[14],
        24,
    ));
    for c in ["CQUAD4", "CQUAD4", "CTRIA3", "CTRIA3", "CQUAD8"] {
        b.count_card(c);
    }
    b.parts.push(RawPart {
        part: Part {
            id: PartId(1),
            name: Some("skin".into()),
            thickness: Some(1.2),
            card: "PSHELL".into(),
        },
        span: span(30),
    });
    b.count_card("PSHELL");
    b.refs.push(RawRef {
        refs: NodeRefs {
            card: "CBUSH".into(),
            id: Some(900),
            nodes: vec![7, 9],
        },
        connector: true,
        span: span(31),
        element_like: true,
        elems: None,
    });
    b.refs.push(RawRef {
        refs: NodeRefs {
            card: "SPC1".into(),
            id: Some(1),
            nodes: vec![1, 4, 99],
        },
        connector: false,
        span: span(32),
        element_like: false,
        elems: None,
    });
    b.count_card("CBUSH");
    b.count_card("SPC1");
    b.count_card("PLOTEL");
    b.diag(
        Severity::Info,
        span(33),
        "PLOTEL",
        "unknown card kept verbatim",
    );
    b.finish(
        Format::Nastran,
        DeckStyle::Nastran {
            nodes: NastranField::Free,
            elements: NastranField::Free,
        },
    )
    .expect("valid deck")
}

/// Round every float of a JSON value to 6 significant digits (snapshots hold no raw floats).
fn rounded(v: Value) -> Value {
    match v {
        Value::Number(n) if n.is_f64() => {
            let x = n.as_f64().unwrap();
            if x == 0.0 {
                return serde_json::json!(0.0);
            }
            let s = format!("{x:.5e}").parse::<f64>().unwrap();
            serde_json::json!(s)
        }
        Value::Array(a) => Value::Array(a.into_iter().map(rounded).collect()),
        Value::Object(o) => Value::Object(o.into_iter().map(|(k, v)| (k, rounded(v))).collect()),
        v => v,
    }
}

#[test]
fn info_of_a_built_deck() {
    let deck = small_deck();
    let i = info::info(&deck);
    assert_eq!(i.nodes, 14);
    assert_eq!(i.used_nodes, 12); // 9 is unused, 14 is a mid-side node only
    assert_eq!(
        (
            i.shells.tria,
            i.shells.quad,
            i.shells.total,
            i.shells.higher_order
        ),
        (2, 3, 5, 1)
    );
    assert_eq!(i.shells.by_card["CQUAD4"], 2);
    assert_eq!(i.parts, 2);
    assert_eq!(i.per_part[0].name.as_deref(), Some("skin"));
    assert_eq!(i.per_part[1].name, None);
    assert_eq!((i.connectors.total, i.references.cards), (1, 2));
    assert_eq!(i.references.referenced_nodes, 4); // 99 is not defined: a warning
    assert_eq!(i.diagnostics.warnings, 1);
    assert_eq!(i.diagnostics.infos, 1);
    assert_eq!(i.duplicate_nodes, 1);
    assert_eq!(i.components, 2); // the strip with the trias (they share nodes 3 and 6), the CQUAD8
    assert_eq!(i.edges_between_parts, 1); // 3-6
    assert_eq!(i.non_manifold_edges, 0);
    let b = i.bbox.as_ref().unwrap();
    assert_eq!(b.max, [5.0, 1.0, 0.25]); // used nodes only: node 9 at (5,5,5) is not a shell node
    let json = serde_json::to_value(&i).unwrap();
    assert_eq!(json["schema"], "orphan-remesh.info/1");
    let text = serde_json::to_string(&json).unwrap();
    assert!(!text.contains("NaN"));
    let rendered = info::render_text(&i);
    assert!(
        rendered.contains("skin") && rendered.contains("CBUSH 1"),
        "{rendered}"
    );
    common::snapshot_settings()
        .bind(|| insta::assert_json_snapshot!("info_small_deck", rounded(json)));
}

#[test]
fn info_of_an_empty_deck_has_nulls() {
    let deck = DeckBuilder::default()
        .finish(Format::Stl, DeckStyle::Stl { binary: false })
        .unwrap();
    let i = info::info(&deck);
    let json = serde_json::to_value(&i).unwrap();
    assert!(json["bbox"].is_null() && json["edge_length"].is_null());
    assert_eq!(json["file"], "");
    assert_eq!(json["shells"]["total"], 0);
    let _ = info::render_text(&i);
}

#[test]
fn quality_snapshot_of_the_warped_patch() {
    let view = parse_free_field(&common::fixture("quality/warped_patch.bdf"));
    let r = evaluate(&view, Some(0.5));
    let json = rounded(serde_json::to_value(&r).unwrap());
    common::snapshot_settings().bind(|| insta::assert_json_snapshot!("quality_warped_patch", json));
}

#[test]
fn verdict_warpage_matches_the_reference_script() {
    for name in ["warped_patch", "reflex", "collapsed", "random"] {
        let view = parse_free_field(&common::fixture(&format!("quality/{name}.bdf")));
        let m = element_metrics(&view);
        let want = expected(&format!("{name}.bdf.verdict_warpage.json"));
        let want = want.as_array().unwrap();
        let quads: Vec<usize> = (0..view.elems.len())
            .filter(|&i| !view.elems[i].is_tria())
            .collect();
        assert_eq!(quads.len(), want.len(), "{name}");
        for (&i, w) in quads.iter().zip(want) {
            assert_eq!(view.elem_labels[i], w[0].as_u64().unwrap());
            let (a, b) = (m.warpage_verdict[i], w[1].as_f64().unwrap());
            assert!(
                close(a, b),
                "{name}: element {}: verdict warpage {a}, want {b}",
                view.elem_labels[i]
            );
        }
        for i in (0..view.elems.len()).filter(|&i| view.elems[i].is_tria()) {
            assert!(m.warpage_verdict[i].is_nan() && m.warpage_deg[i].is_nan());
        }
    }
}

/// Triangles of an OFF file (test-local parser: header, counts, vertices, `3 a b c` faces).
fn parse_off(path: &Path) -> SurfaceView {
    let text = std::fs::read_to_string(path).unwrap();
    let mut tok = text.split_ascii_whitespace();
    assert_eq!(tok.next(), Some("OFF"));
    let mut num = || tok.next().unwrap().parse::<f64>().unwrap();
    let (nv, nf) = (num() as usize, num() as usize);
    num();
    let mut v = SurfaceView::default();
    for i in 0..nv {
        v.positions.push(DVec3::new(num(), num(), num()));
        v.node_labels.push(i as u64 + 1);
    }
    for i in 0..nf {
        assert_eq!(num(), 3.0);
        let n = [
            NodeIdx(num() as u32),
            NodeIdx(num() as u32),
            NodeIdx(num() as u32),
            NodeIdx::INVALID,
        ];
        v.elems.push(Face { n });
        v.elem_labels.push(i as u64 + 1);
        v.parts.push(0);
        v.kinds.push(ShellKind::Tria3);
    }
    v
}

/// Triangles of an ASCII STL with vertices welded at exactly equal coordinates (as
/// mesh_quality.py does for STL).
fn parse_ascii_stl(path: &Path) -> SurfaceView {
    let text = std::fs::read_to_string(path).unwrap();
    let mut v = SurfaceView::default();
    let mut index: std::collections::HashMap<[u64; 3], u32> = Default::default();
    let mut corners = Vec::new();
    for line in text.lines() {
        let mut t = line.split_ascii_whitespace();
        if t.next() != Some("vertex") {
            continue;
        }
        let p: Vec<f64> = t.map(|x| x.parse().unwrap()).collect();
        let key = [
            (p[0] + 0.0).to_bits(),
            (p[1] + 0.0).to_bits(),
            (p[2] + 0.0).to_bits(),
        ];
        let next = v.positions.len() as u32;
        let k = *index.entry(key).or_insert_with(|| {
            v.positions.push(DVec3::new(p[0], p[1], p[2]));
            next
        });
        corners.push(NodeIdx(k));
    }
    v.node_labels = (1..=v.positions.len() as u64).collect();
    for (i, c) in corners.chunks(3).enumerate() {
        v.elems.push(Face {
            n: [c[0], c[1], c[2], NodeIdx::INVALID],
        });
        v.elem_labels.push(i as u64 + 1);
        v.parts.push(0);
        v.kinds.push(ShellKind::Tria3);
    }
    v
}

#[test]
fn shared_meshes_match_mesh_quality() {
    let Some(data) = common::shared_data() else {
        return;
    };
    for (file, view) in [
        ("fandisk.off", parse_off(&data.join("fandisk.off"))),
        ("hinge.stl", parse_ascii_stl(&data.join("hinge.stl"))),
        ("car6_crash.k", parse_car6(&data.join("car6_crash.k"))),
        (
            "W1000BOstat.dat",
            parse_small_field(&data.join("W1000BOstat.dat")),
        ),
    ] {
        let mut want = expected(&format!("shared_{file}.expected.json"));
        if want.get("parts").is_none() {
            // mesh_quality has no part ids for OFF/STL: all elements are our part 0
            let n = want["counts"]["elements"].clone();
            want["parts"] =
                serde_json::json!({"per_part": {"0": {"triangles": n, "quads": 0, "elements": n}}});
            want["topology"]["edges_between_parts"] = 0.into();
        }
        // the counts SOURCES.md gives: free edges, boundary loops, non-manifold edges, edges
        // between parts, components
        let sources: [(&str, [usize; 5]); 4] = [
            ("fandisk.off", [0, 0, 0, 0, 1]),
            ("hinge.stl", [0, 0, 0, 0, 1]),
            ("car6_crash.k", [204, 7, 120, 174, 3]),
            ("W1000BOstat.dat", [1307, 28, 99, 263, 12]),
        ];
        let t = orphan_remesh::systems::topology::topology(&view);
        let got = [
            t.free_edges,
            t.boundary_loops,
            t.non_manifold_edges,
            t.edges_between_parts,
            t.components,
        ];
        assert_eq!(
            got,
            sources.iter().find(|s| s.0 == file).unwrap().1,
            "{file}: SOURCES.md topology"
        );
        let t0 = std::time::Instant::now();
        check_view(file, &view, &want, None);
        eprintln!(
            "{file}: {} elements evaluated in {:?} (debug)",
            view.elems.len(),
            t0.elapsed()
        );
    }
}

/// `*NODE` and `*ELEMENT_SHELL_THICKNESS` of car6_crash.k (comma format; each element takes a
/// connectivity line and a thickness line). Test-local, for this one file.
fn parse_car6(path: &Path) -> SurfaceView {
    let text = std::fs::read_to_string(path).unwrap();
    let mut grids: Vec<(u64, DVec3)> = Vec::new();
    let mut shells: Vec<(u64, u64, Vec<u64>)> = Vec::new();
    let mut block = String::new();
    let mut second_line = false;
    for line in text.lines() {
        if let Some(k) = line.strip_prefix('*') {
            block = k.trim().to_ascii_uppercase();
            second_line = false;
            continue;
        }
        if line.starts_with('$') {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        match block.as_str() {
            "NODE" => grids.push((
                f[0].parse().unwrap(),
                DVec3::new(
                    f[1].parse().unwrap(),
                    f[2].parse().unwrap(),
                    f[3].parse().unwrap(),
                ),
            )),
            "ELEMENT_SHELL_THICKNESS" => {
                if !second_line {
                    let n: Vec<u64> = f[2..6].iter().map(|x| x.parse().unwrap()).collect();
                    shells.push((f[0].parse().unwrap(), f[1].parse().unwrap(), n));
                }
                second_line = !second_line;
            }
            _ => {}
        }
    }
    grids.sort_by_key(|g| g.0);
    shells.sort_by_key(|s| s.0);
    let mut v = SurfaceView {
        positions: grids.iter().map(|g| g.1).collect(),
        node_labels: grids.iter().map(|g| g.0).collect(),
        ..Default::default()
    };
    for (label, pid, nodes) in shells {
        let mut n = [NodeIdx::INVALID; 4];
        let k = if nodes[2] == nodes[3] { 3 } else { 4 }; // LS-DYNA: n3 = n4 is a triangle
        for i in 0..k {
            n[i] = NodeIdx(v.node_labels.binary_search(&nodes[i]).unwrap() as u32);
        }
        v.elems.push(Face { n });
        v.elem_labels.push(label);
        v.parts.push(pid);
        v.kinds.push(if k == 3 {
            ShellKind::Tria3
        } else {
            ShellKind::Quad4
        });
    }
    v
}

#[test]
fn text_renderers_show_the_numbers() {
    let view = parse_free_field(&common::fixture("quality/mixed_plate.bdf"));
    let r = evaluate(&view, Some(1.0));
    let t = quality::render_text(&r);
    eprintln!("{t}");
    assert!(t.contains("tria (") && t.contains("quad (") && t.contains("relative to H = 1"));
    assert!(t.contains(&format!("{} boundary loops", r.topology.boundary_loops)));
    let i = info::info(&small_deck());
    let t = info::render_text(&i);
    eprintln!("{t}");
    assert!(t.contains("nodes: 14 (12 used by shells)"), "{t}");
    assert!(t.contains("unknown card kept verbatim"));
}

#[test]
fn junk_views_never_panic_and_json_stays_finite() {
    // xorshift: deterministic junk without a dev-dependency
    let mut s = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    };
    let specials = [
        0.0,
        -0.0,
        1e308,
        -1e308,
        1e-310,
        f64::NAN,
        f64::INFINITY,
        1.0,
        0.5,
    ];
    for round in 0..200 {
        let n_nodes = 1 + (next() % 8) as usize;
        let mut v = SurfaceView::default();
        for _ in 0..n_nodes {
            let mut c = || {
                let r = next();
                if r % 3 == 0 {
                    specials[(r / 3 % specials.len() as u64) as usize]
                } else {
                    (r % 1000) as f64 / 100.0 - 5.0
                }
            };
            v.positions.push(DVec3::new(c(), c(), c()));
        }
        for _ in 0..(next() % 10) {
            let k = if next() % 2 == 0 { 3 } else { 4 };
            let mut n = [NodeIdx::INVALID; 4];
            for slot in n.iter_mut().take(k) {
                *slot = NodeIdx((next() % n_nodes as u64) as u32);
            }
            v.elems.push(Face { n });
            if round % 2 == 0 {
                v.parts.push(next() % 3); // odd rounds: no part ids at all
            }
        }
        let r = evaluate(
            &v,
            if round % 3 == 0 {
                Some(f64::NAN)
            } else {
                Some(1.0)
            },
        );
        let json = serde_json::to_string(&r).unwrap();
        assert!(!json.contains("NaN") && !json.contains("inf"), "{json}");
        let _ = quality::render_text(&r);
    }
}

/// A Nastran real: `1.5`, `-1226.6`, `1.5E-3`, or the short form `1.5-3` / `1.+8`.
fn nas_real(f: &str) -> f64 {
    let f = f.trim();
    if let Ok(v) = f.parse() {
        return v;
    }
    let b = f.as_bytes();
    let k = (1..b.len())
        .rev()
        .find(|&i| (b[i] == b'+' || b[i] == b'-') && !matches!(b[i - 1], b'e' | b'E'))
        .unwrap();
    format!("{}e{}", &f[..k], &f[k..]).parse().unwrap()
}

/// GRID / CTRIA3 / CQUAD4 of a small-field (8-column) Nastran deck whose GRIDs are all in the
/// basic system (W1000BOstat.dat). Test-local, for this one file.
fn parse_small_field(path: &Path) -> SurfaceView {
    let bytes = std::fs::read(path).unwrap();
    let text = String::from_utf8_lossy(&bytes);
    let field = |line: &str, i: usize| -> String {
        let b = line.as_bytes();
        let (s, e) = ((8 * i).min(b.len()), (8 * i + 8).min(b.len()));
        String::from_utf8_lossy(&b[s..e]).trim().to_string()
    };
    let mut grids: Vec<(u64, DVec3)> = Vec::new();
    let mut shells: Vec<(u64, u64, Vec<u64>)> = Vec::new();
    for line in text.lines() {
        let name = field(line, 0);
        let int = |i: usize| field(line, i).parse::<u64>().unwrap();
        match name.as_str() {
            "GRID" => {
                assert!(field(line, 2).is_empty(), "CP must be basic");
                grids.push((
                    int(1),
                    DVec3::new(
                        nas_real(&field(line, 3)),
                        nas_real(&field(line, 4)),
                        nas_real(&field(line, 5)),
                    ),
                ));
            }
            "CTRIA3" => shells.push((int(1), int(2), (3..6).map(int).collect())),
            "CQUAD4" => shells.push((int(1), int(2), (3..7).map(int).collect())),
            _ => {}
        }
    }
    grids.sort_by_key(|g| g.0);
    shells.sort_by_key(|s| s.0);
    let mut v = SurfaceView {
        positions: grids.iter().map(|g| g.1).collect(),
        node_labels: grids.iter().map(|g| g.0).collect(),
        ..Default::default()
    };
    for (label, pid, nodes) in shells {
        let mut n = [NodeIdx::INVALID; 4];
        for (k, l) in nodes.iter().enumerate() {
            n[k] = NodeIdx(v.node_labels.binary_search(l).unwrap() as u32);
        }
        v.elems.push(Face { n });
        v.elem_labels.push(label);
        v.parts.push(pid);
        v.kinds.push(if nodes.len() == 3 {
            ShellKind::Tria3
        } else {
            ShellKind::Quad4
        });
    }
    v
}
