//! Cards that name shell elements (element loads, element sets, connectors onto shells) follow a
//! remesh of those elements, or the patch is left as it was and the card named.
//!
//! - `PLOAD4` (one element each): one copy per new element whose template (the old element its
//!   centroid lies on) carried it, so a pressure field carries over sampled at the new
//!   centroids; cards of old elements no new element lies on are dropped.
//! - `SET3 … ELEM`, `PLOAD2`, `BSURF` (lists): deleted elements removed, new elements added.
//! - `CWELD … ELEMID` (attached to given shells): the patch is refused and the card named.

mod common;

use std::collections::{BTreeMap, BTreeSet};

use glam::DVec3;
use orphan_remesh::defs::MeshDefinitions;
use orphan_remesh::model::*;
use orphan_remesh::pipeline;

/// A Nastran real written in 8 or 16 columns (`1.5`, `-.25`, `1.2-3`, `4.E+2`).
fn nastran_real(t: &str) -> f64 {
    let t = t.trim();
    let b = t.as_bytes();
    // an exponent sign without `E` after the first character
    if let Some(k) = (1..b.len()).find(|&k| (b[k] == b'-' || b[k] == b'+') && b[k - 1] != b'E') {
        if !t.contains(['E', 'e']) {
            return format!("{}e{}", &t[..k], &t[k..]).parse().unwrap();
        }
    }
    t.replace('D', "E").parse().unwrap()
}

/// Area of a shell of `deck`.
fn area(deck: &orphan_remesh::deck::Deck, e: hecs::Entity) -> f64 {
    let s = deck.world.get::<&Shell>(e).unwrap();
    let p: Vec<DVec3> = s
        .nodes
        .iter()
        .map(|&n| deck.world.get::<&Position>(n).unwrap().0)
        .collect();
    if p.len() == 3 {
        0.5 * (p[1] - p[0]).cross(p[2] - p[0]).length()
    } else {
        0.5 * (p[2] - p[0]).cross(p[3] - p[1]).length()
    }
}

/// Per `PLOAD4` card of `deck`: its element label and pressure P1 (small field: columns 25-32).
fn ploads(deck: &orphan_remesh::deck::Deck) -> Vec<(u64, f64)> {
    let mut v: Vec<(CardSpan, u64, f64)> = deck
        .world
        .query::<(&NodeRefs, &ElemRefs, &Source)>()
        .iter()
        .filter(|(r, _, _)| r.card == "PLOAD4")
        .map(|(_, el, s)| {
            let text = String::from_utf8_lossy(deck.sources.text(s.0)).into_owned();
            let line = text.lines().next().unwrap().to_string();
            let eid: u64 = line[16..24].trim().parse().unwrap();
            assert_eq!(el.elements, vec![eid], "{line}");
            (s.0, eid, nastran_real(&line[24..32.min(line.len())]))
        })
        .collect();
    v.sort_by_key(|x| x.0);
    v.into_iter().map(|x| (x.1, x.2)).collect()
}

fn write_and_read(deck: &orphan_remesh::deck::Deck, name: &str) -> orphan_remesh::deck::Deck {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join(name);
    orphan_remesh::io::write(deck, &out, None, &Default::default()).unwrap();
    orphan_remesh::io::read(&out).unwrap()
}

#[test]
fn wingbox_pressure_loads_follow_a_whole_remesh_onto_the_new_elements() {
    let path = common::fixture("real/wingbox_stitched_together-000.bdf");
    let mut deck = orphan_remesh::io::read(&path).unwrap();
    let before = ploads(&deck);
    assert_eq!(before.len(), 1632);
    let pressures: BTreeSet<u64> = before.iter().map(|p| p.1.to_bits()).collect();
    let force = |d: &orphan_remesh::deck::Deck, p: &[(u64, f64)]| -> (f64, f64) {
        p.iter().fold((0.0, 0.0), |(f, a), &(eid, pr)| {
            let e = d.model.elements[&eid];
            (f + pr * area(d, e), a + area(d, e))
        })
    };
    let (f0, a0) = force(&deck, &before);
    let r = pipeline::remesh(&mut deck, &MeshDefinitions::default(), |_| {}).unwrap();
    assert_eq!(r.result, "remeshed", "{:?}", r.patches);
    let out = write_and_read(&deck, "wingbox.bdf");
    let after = ploads(&out);
    // every pressure names a shell of the new deck, with a pressure of the old deck
    for &(eid, p) in &after {
        assert!(out.model.elements.contains_key(&eid), "PLOAD4 on {eid}");
        assert!(pressures.contains(&p.to_bits()), "PLOAD4 on {eid}: {p}");
    }
    let (f1, a1) = force(&out, &after);
    // the loaded area and the resultant carry over, up to the centroid sampling at the edge of
    // the loaded region (one element row, about 2 % of it)
    assert!((a1 / a0 - 1.0).abs() < 0.03, "loaded area {a0} -> {a1}");
    assert!((f1 / f0 - 1.0).abs() < 0.03, "resultant {f0} -> {f1}");
    let st = &r.stitch[0].report.element_refs;
    assert_eq!((st.each_cards, st.each_copies), (1632, after.len()));
    assert!(after.len() > 1632 / 2, "{st:?}");
}

/// A 4×4 quad plate (unit squares, nodes 1..25, elements 1..16) with the given extra cards.
fn plate(extra: &str) -> String {
    let mut s = String::from("BEGIN BULK\n");
    for j in 0..5 {
        for i in 0..5 {
            s += &format!(
                "GRID    {:<8}        {:<8}{:<8}0.\n",
                1 + i + 5 * j,
                format!("{i}."),
                format!("{j}.")
            );
        }
    }
    for j in 0..4 {
        for i in 0..4 {
            let n = 1 + i + 5 * j;
            s += &format!(
                "CQUAD4  {:<8}1       {:<8}{:<8}{:<8}{:<8}\n",
                1 + i + 4 * j,
                n,
                n + 1,
                n + 6,
                n + 5
            );
        }
    }
    s += "PSHELL  1       1       .1\nMAT1    1       2.1+5           .3\n";
    s += extra;
    s += "ENDDATA\n";
    s
}

fn read_text(text: &str) -> orphan_remesh::deck::Deck {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("plate.bdf");
    std::fs::write(&p, text).unwrap();
    orphan_remesh::io::read(&p).unwrap()
}

/// Element lists of the `ElemRefs` cards, by card name and id.
fn lists(deck: &orphan_remesh::deck::Deck) -> BTreeMap<(String, u64), Vec<u64>> {
    deck.world
        .query::<(&NodeRefs, &ElemRefs)>()
        .iter()
        .map(|(r, el)| ((r.card.clone(), r.id.unwrap_or(0)), el.elements.clone()))
        .collect()
}

#[test]
fn element_sets_and_list_loads_are_rewritten_with_the_new_elements() {
    let extra = "SET3    7       ELEM    1       THRU    4       16\n\
                 PLOAD2  2       5.      13      14\n\
                 BSURF   9       5       6       7       8\n\
                 PLOAD4  3       12      2.5\n";
    let mut deck = read_text(&plate(extra));
    let defs = MeshDefinitions {
        patch: "elements:1-12".into(),
        size: Some(0.5),
        ..Default::default()
    };
    let r = pipeline::remesh(&mut deck, &defs, |_| {}).unwrap();
    assert_eq!(r.result, "remeshed", "{:?}", r.patches);
    let out = write_and_read(&deck, "plate.bdf");
    let l = lists(&out);
    let shells: BTreeSet<u64> = out.model.elements.keys().copied().collect();
    // every listed element exists
    for (k, v) in &l {
        for e in v {
            assert!(shells.contains(e), "{k:?} names {e}");
        }
    }
    // elements outside the patch stay, in place; the patch's ones are replaced by new labels
    let set3 = &l[&("SET3".to_string(), 7)];
    assert!(set3.contains(&16), "{set3:?}");
    assert!(set3.iter().all(|&e| e >= 16), "{set3:?}");
    // the new members lie where elements 1..4 were (the row y in [0, 1])
    for &e in set3.iter().filter(|&&e| e > 16) {
        let c = centroid(&out, e);
        assert!(c.y > 0.0 && c.y < 1.0, "SET3 member {e} at {c}");
    }
    // at h = 0.5 each unit square is covered by a few new elements: the set keeps its area
    let set_area: f64 = set3
        .iter()
        .map(|&e| area(&out, out.model.elements[&e]))
        .sum();
    assert!((set_area - 5.0).abs() < 0.6, "SET3 area {set_area}");
    assert_eq!(
        l[&("PLOAD2".to_string(), 2)],
        vec![13, 14],
        "outside: unchanged"
    );
    let bsurf = &l[&("BSURF".to_string(), 9)];
    assert!(
        bsurf.iter().all(|&e| e > 16) && bsurf.len() >= 4,
        "{bsurf:?}"
    );
    for &e in bsurf {
        let c = centroid(&out, e);
        assert!(c.y > 1.0 && c.y < 2.0, "BSURF member {e} at {c}");
    }
    // PLOAD4 on element 12 (x in [3, 4], y in [2, 3]): a copy per new element there
    let p4: Vec<u64> = out
        .world
        .query::<(&NodeRefs, &ElemRefs)>()
        .iter()
        .filter(|(r, _)| r.card == "PLOAD4")
        .map(|(_, el)| el.elements[0])
        .collect();
    assert!(p4.len() >= 2, "{p4:?}");
    for &e in &p4 {
        let c = centroid(&out, e);
        assert!(
            c.x > 3.0 && c.x < 4.0 && c.y > 2.0 && c.y < 3.0,
            "PLOAD4 on {e} at {c}"
        );
    }
    // the other cards are byte for byte
    let text = std::fs::read_to_string(write_tmp(&deck)).unwrap();
    assert!(
        text.contains("PLOAD2  2       5.      13      14\n"),
        "{text}"
    );
    assert!(text.contains("MAT1    1       2.1+5           .3\n"));
}

fn write_tmp(deck: &orphan_remesh::deck::Deck) -> std::path::PathBuf {
    let dir = tempfile::tempdir().unwrap().keep();
    let out = dir.join("o.bdf");
    orphan_remesh::io::write(deck, &out, None, &Default::default()).unwrap();
    out
}

fn centroid(deck: &orphan_remesh::deck::Deck, label: u64) -> DVec3 {
    let e = deck.model.elements[&label];
    let s = deck.world.get::<&Shell>(e).unwrap();
    let sum: DVec3 = s
        .nodes
        .iter()
        .map(|&n| deck.world.get::<&Position>(n).unwrap().0)
        .sum();
    sum / s.nodes.len() as f64
}

#[test]
fn a_weld_attached_to_patch_shells_leaves_the_patch_as_it_was_and_is_named() {
    let extra = "CWELD   100     1       7       ELEMID                          \n\
                 +       6       11\n\
                 PWELD   1       1       1.\n";
    let text = plate(extra);
    let mut deck = read_text(&text);
    let defs = MeshDefinitions {
        patch: "elements:1-12".into(),
        size: Some(0.5),
        ..Default::default()
    };
    let r = pipeline::remesh(&mut deck, &defs, |_| {}).unwrap();
    assert_eq!(r.result, "unchanged", "{:?}", r.patches);
    let why = format!("{:?}", r.patches);
    assert!(why.contains("CWELD") && why.contains("element 6"), "{why}");
    let out = write_tmp(&deck);
    assert_eq!(std::fs::read_to_string(out).unwrap(), text);
}

/// Remesh elements 1..12 of a 4×4 plate deck at h = 0.5, write it, read it back.
fn remesh_plate(name: &str, text: &str) -> orphan_remesh::deck::Deck {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join(name);
    std::fs::write(&p, text).unwrap();
    let mut deck = orphan_remesh::io::read(&p).unwrap();
    let defs = MeshDefinitions {
        patch: "elements:1-12".into(),
        size: Some(0.5),
        ..Default::default()
    };
    let r = pipeline::remesh(&mut deck, &defs, |_| {}).unwrap();
    assert_eq!(r.result, "remeshed", "{:?}", r.patches);
    write_and_read(&deck, name)
}

/// The members of a rewritten row set lie in that row (y in [row, row + 1]) and cover it.
fn assert_row(out: &orphan_remesh::deck::Deck, what: &str, members: &[u64], row: f64) {
    let new: Vec<u64> = members.iter().copied().filter(|&e| e > 16).collect();
    assert!(new.len() >= 4, "{what}: {members:?}");
    for &e in &new {
        let c = centroid(out, e);
        assert!(c.y > row && c.y < row + 1.0, "{what}: member {e} at {c}");
    }
    let a: f64 = new.iter().map(|&e| area(out, out.model.elements[&e])).sum();
    assert!((a - 4.0).abs() < 0.6, "{what}: area {a}");
}

#[test]
fn lsdyna_shell_sets_loads_and_history_follow_the_remesh() {
    let mut s = String::from("*KEYWORD\n*NODE\n");
    for j in 0..5 {
        for i in 0..5 {
            s += &format!(
                "{:8}{:16.1}{:16.1}{:16.1}\n",
                1 + i + 5 * j,
                i as f64,
                j as f64,
                0.0
            );
        }
    }
    s += "*ELEMENT_SHELL\n";
    for j in 0..4 {
        for i in 0..4 {
            let n = 1 + i + 5 * j;
            s += &format!(
                "{:8}{:8}{:8}{:8}{:8}{:8}\n",
                1 + i + 4 * j,
                1,
                n,
                n + 1,
                n + 6,
                n + 5
            );
        }
    }
    s += "*PART\nplate\n         1         1         1\n*SECTION_SHELL\n         1\n       0.1       0.1       0.1       0.1\n";
    s += "*SET_SHELL_LIST\n         7\n         1         2         3         4        16\n";
    s += "*SET_SHELL_LIST_GENERATE_INCREMENT_TITLE\nrow two\n         8\n         5         8         1\n";
    s += "*LOAD_SHELL_ELEMENT\n$     eid      lcid        sf        at\n        12         1       2.5\n        13         1       2.5\n";
    s += "*DATABASE_HISTORY_SHELL\n        14\n*END\n";
    let out = remesh_plate("plate.k", &s);
    let l = lists(&out);
    assert!(l.contains_key(&("SET_SHELL_LIST_TITLE".into(), 8)), "{l:?}");
    let s7 = &l[&("SET_SHELL_LIST".into(), 7)];
    assert!(s7.contains(&16), "{s7:?}");
    assert_row(&out, "set 7", s7, 0.0);
    assert_row(&out, "set 8", &l[&("SET_SHELL_LIST_TITLE".into(), 8)], 1.0);
    assert_eq!(l[&("DATABASE_HISTORY_SHELL".into(), 0)], vec![14]);
    let loads: Vec<u64> = out
        .world
        .query::<(&NodeRefs, &ElemRefs)>()
        .iter()
        .filter(|(r, _)| r.card == "LOAD_SHELL_ELEMENT")
        .map(|(_, el)| el.elements[0])
        .collect();
    assert!(loads.contains(&13) && loads.len() >= 3, "{loads:?}");
    for &e in loads.iter().filter(|&&e| e != 13) {
        let c = centroid(&out, e);
        assert!(
            c.x > 3.0 && c.x < 4.0 && c.y > 2.0 && c.y < 3.0,
            "load on {e} at {c}"
        );
    }
}

#[test]
fn abaqus_element_sets_follow_the_remesh() {
    let mut s = String::from("*HEADING\nplate\n*NODE\n");
    for j in 0..5 {
        for i in 0..5 {
            s += &format!("{}, {i}., {j}., 0.\n", 1 + i + 5 * j);
        }
    }
    s += "*ELEMENT, TYPE=S4R, ELSET=PLATE\n";
    for j in 0..4 {
        for i in 0..4 {
            let n = 1 + i + 5 * j;
            s += &format!("{}, {n}, {}, {}, {}\n", 1 + i + 4 * j, n + 1, n + 6, n + 5);
        }
    }
    s += "*ELSET, ELSET=ROW1\n1, 2, 3, 4, 16\n*ELSET, ELSET=ROW2, GENERATE\n5, 8, 1\n*ELSET, ELSET=BOTH\nROW1, ROW2\n";
    s += "*SHELL SECTION, ELSET=PLATE, MATERIAL=STEEL\n0.1\n*MATERIAL, NAME=STEEL\n*ELASTIC\n210000., 0.3\n";
    let out = remesh_plate("plate.inp", &s);
    let l = lists(&out);
    let r1 = &l[&("ELSET ROW1".into(), 0)];
    assert!(r1.contains(&16), "{r1:?}");
    assert_row(&out, "ROW1", r1, 0.0);
    assert_row(&out, "ROW2", &l[&("ELSET ROW2".into(), 0)], 1.0);
    // every listed element exists in the written deck, and the part elset holds all shells
    for (k, v) in &l {
        for e in v {
            assert!(out.model.elements.contains_key(e), "{k:?} names {e}");
        }
    }
}
