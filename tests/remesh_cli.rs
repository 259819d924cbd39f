//! The remesh as a user runs it, on the bundled real deck: the `remesh` command's report and
//! output deck (untouched cards byte for byte, frozen and hard nodes kept, new labels above the
//! old ones), determinism across thread counts, and the per-patch failure rule through the
//! library (a patch whose faces cannot be meshed is left exactly as it was).

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use orphan_remesh::defs::MeshDefinitions;
use orphan_remesh::pipeline;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_orphan-remesh"))
}

fn w1000() -> std::path::PathBuf {
    common::fixture("real/W1000BOstat.dat")
}

/// Run `remesh` with `args` into `dir`; returns (exit code, output bytes, report JSON).
fn remesh(dir: &Path, args: &[&str], threads: &str) -> (i32, Vec<u8>, serde_json::Value) {
    let out = dir.join("out.dat");
    let rep = dir.join("report.json");
    let o = bin()
        .env("RAYON_NUM_THREADS", threads)
        .arg("remesh")
        .arg(w1000())
        .arg("-o")
        .arg(&out)
        .arg("--report")
        .arg(&rep)
        .args(args)
        .output()
        .unwrap();
    let code = o.status.code().unwrap_or(-1);
    assert!(
        code == 0 || code == 3,
        "remesh {args:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let report = serde_json::from_slice(&std::fs::read(&rep).unwrap()).unwrap();
    (code, std::fs::read(&out).unwrap(), report)
}

/// Lines of `text` as a multiset.
fn lines(text: &[u8]) -> BTreeMap<&[u8], i64> {
    let mut m = BTreeMap::new();
    for l in text.split(|&b| b == b'\n') {
        *m.entry(l).or_default() += 1;
    }
    m
}

/// A rounded summary of a report, for the snapshot.
fn summary(r: &serde_json::Value) -> String {
    let q = |side: &str, k: &str| {
        r[side]["scaled_jacobian_all"][k]
            .as_f64()
            .map_or("-".into(), |x| format!("{x:.2}"))
    };
    let mut s = format!(
        "result {}\nsize {:.3} ({})\nelements {} -> {} triangles, deck {} -> {}\nfrozen {}/{} hard {}/{}\nSJ before min {} mean {}; after min {} mean {}\n",
        r["result"],
        r["size"].as_f64().unwrap(),
        r["size_from"].as_str().unwrap(),
        r["counts"]["patch_elements"],
        r["counts"]["new_triangles"],
        r["counts"]["deck_shells_before"],
        r["counts"]["deck_shells_after"],
        r["frozen_nodes"]["kept"],
        r["frozen_nodes"]["total"],
        r["hard_nodes"]["kept"],
        r["hard_nodes"]["total"],
        q("before", "min"),
        q("before", "mean"),
        q("after", "min"),
        q("after", "mean"),
    );
    for p in r["patches"].as_array().unwrap() {
        s += &format!(
            "patch {} faces {} elements {} -> {}: {}\n",
            p["name"], p["faces"], p["elements_before"], p["elements_after"], p["status"]
        );
    }
    let failed = r["faces"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["status"] != "ok")
        .count();
    s += &format!("faces not ok {failed}\n");
    let stages: Vec<&str> = r["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    s += &format!("stages {}\n", stages.join(", "));
    s
}

#[test]
fn remeshing_two_parts_of_the_real_deck_keeps_every_other_card_and_every_frozen_and_hard_node() {
    let dir = tempfile::tempdir().unwrap();
    let (code, out, r) = remesh(dir.path(), &["--patch", "pid:1,2", "--size", "6"], "2");
    assert_eq!(code, 0, "{r}");
    assert_eq!(r["schema"], "orphan-remesh.remesh/1");
    assert_eq!(r["result"], "remeshed");
    let (fk, ft) = (
        r["frozen_nodes"]["kept"].clone(),
        r["frozen_nodes"]["total"].clone(),
    );
    assert!(ft.as_u64().unwrap() > 0 && fk == ft, "frozen {fk}/{ft}");
    assert_eq!(r["hard_nodes"]["kept"], r["hard_nodes"]["total"]);
    // the output reads back, with the counts the report gives
    let back = orphan_remesh::io::read(&dir.path().join("out.dat")).unwrap();
    assert_eq!(
        back.shell_count() as u64,
        r["counts"]["deck_shells_after"].as_u64().unwrap()
    );
    // every input line missing from the output is a patch shell card or the GRID of a node that
    // is gone; every other input line is still there, byte for byte
    let input = std::fs::read(w1000()).unwrap();
    let deck = orphan_remesh::io::read(&w1000()).unwrap();
    let (li, lo) = (lines(&input), lines(&out));
    let mut missing = 0;
    for (l, n) in &li {
        let have = lo.get(l).copied().unwrap_or(0);
        if have >= *n {
            continue;
        }
        missing += 1;
        let text = String::from_utf8_lossy(l);
        let card = text
            .split([' ', ','])
            .next()
            .unwrap_or("")
            .to_ascii_uppercase();
        let label: u64 = text
            .get(8..16)
            .or_else(|| text.split(',').nth(1))
            .and_then(|s| s.trim().parse().ok())
            .unwrap_or(0);
        match card.trim_end_matches('*') {
            "CQUAD4" | "CTRIA3" => {
                let e = deck.model.elements[&label];
                let pid = deck
                    .world
                    .get::<&orphan_remesh::model::PartId>(e)
                    .unwrap()
                    .0;
                assert!(
                    pid == 1 || pid == 2,
                    "element {label} of part {pid} was changed"
                );
            }
            "GRID" => assert!(
                !back.model.nodes.contains_key(&label),
                "node {label}'s card changed but the node is still there"
            ),
            _ => panic!("an untouched card changed: {text:?}"),
        }
    }
    assert!(missing > 0);
    // new labels are above the old ones
    let max_elem = deck.model.max_elem_label;
    let new_elems = back
        .model
        .elements
        .keys()
        .filter(|&&l| l > max_elem)
        .count() as u64;
    assert_eq!(new_elems, r["counts"]["new_triangles"].as_u64().unwrap());
    common::snapshot_settings()
        .bind(|| insta::assert_snapshot!("remesh_cli_w1000_pid12", summary(&r)));
}

#[test]
fn the_remeshed_deck_is_the_same_bytes_with_one_and_two_threads() {
    let (d1, d2) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let args = ["--by-part", "--size", "12"];
    let (_, a, ra) = remesh(d1.path(), &args, "1");
    let (_, b, rb) = remesh(d2.path(), &args, "2");
    assert!(a == b, "the output differs between 1 and 2 threads");
    assert_eq!(ra["faces"], rb["faces"]);
    assert_eq!(ra["frozen_nodes"]["kept"], ra["frozen_nodes"]["total"]);
    common::snapshot_settings()
        .bind(|| insta::assert_snapshot!("remesh_cli_w1000_by_part", summary(&ra)));
}

#[test]
fn an_unknown_element_type_is_refused_with_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let o = bin()
        .arg("remesh")
        .arg(w1000())
        .arg("-o")
        .arg(dir.path().join("o.dat"))
        .args(["--element", "hex", "--size", "5"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("unknown element type `hex`; give tri, quad (quad-dominant) or quad-only"),
        "{e}"
    );
    assert!(!dir.path().join("o.dat").exists());
}

#[test]
fn a_patch_whose_faces_cannot_be_meshed_is_left_exactly_as_it_was_and_reported() {
    let mut deck = orphan_remesh::io::read(&w1000()).unwrap();
    let defs = MeshDefinitions {
        patch: "pid:1,2".into(),
        by_part: true,
        size: Some(6.0),
        ..Default::default()
    };
    // a 2D mesher option no face can be meshed with: every face of every patch fails
    let r = pipeline::remesh(&mut deck, &defs, |o| o.mesh2d.accept_ratio = -1.0).unwrap();
    assert_eq!(r.result, "unchanged");
    assert!(r
        .patches
        .iter()
        .all(|p| p.status.starts_with("left as it was")));
    assert!(
        r.faces.iter().all(|f| f.status.starts_with("2D mesh:")),
        "{:?}",
        r.faces[0]
    );
    assert_eq!(r.counts.deck_shells_after, r.counts.deck_shells_before);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("same.dat");
    orphan_remesh::io::write(&deck, &out, None, &Default::default()).unwrap();
    assert!(
        std::fs::read(&out).unwrap() == std::fs::read(w1000()).unwrap(),
        "the deck changed"
    );
}
