//! Nastran reader and writer: field-format fixtures, coordinate systems, INCLUDE trees,
//! errors, lossless round trips, edits, export, and the shared real decks.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use glam::DVec3;
use orphan_remesh::deck::{Deck, DeckStyle, NastranField};
use orphan_remesh::error::{ReadError, Severity};
use orphan_remesh::io::nastran;
use orphan_remesh::model::*;
use orphan_remesh::view::SurfaceView;

fn read(p: &Path) -> Deck {
    nastran::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn pos(d: &Deck, label: u64) -> DVec3 {
    d.world.get::<&Position>(d.model.nodes[&label]).unwrap().0
}

fn shell(d: &Deck, label: u64) -> (Shell, u64, Option<Vec<f64>>) {
    let e = d.model.elements[&label];
    let s = (*d.world.get::<&Shell>(e).unwrap()).clone();
    let pid = d.world.get::<&PartId>(e).unwrap().0;
    let t = d.world.get::<&Thickness>(e).ok().map(|t| t.0.to_vec());
    (s, pid, t)
}

fn labels(d: &Deck, ents: &[hecs::Entity]) -> Vec<u64> {
    ents.iter()
        .map(|&e| d.world.get::<&NodeLabel>(e).unwrap().0)
        .collect()
}

fn refs(d: &Deck) -> BTreeMap<String, (Vec<u64>, bool)> {
    let mut m = BTreeMap::new();
    for (e, r) in d.world.query::<(hecs::Entity, &NodeRefs)>().iter() {
        let conn = d.world.get::<&Connector>(e).is_ok();
        m.insert(
            format!("{}:{}", r.card, r.id.unwrap_or(0)),
            (r.nodes.clone(), conn),
        );
    }
    m
}

fn close(a: DVec3, b: DVec3, tol: f64) -> bool {
    (a - b).abs().max_element() <= tol
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn write_text(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn read_err(text: &str) -> ReadError {
    read_text(text).err().expect("an error")
}

fn read_text(text: &str) -> Result<Deck, ReadError> {
    let d = tmp();
    let p = write_text(d.path(), "t.bdf", text);
    nastran::read(&p)
}

// ---------------------------------------------------------------- mixed-format fixture

#[test]
fn mixed_fixture_reads_small_large_free_and_tab_fields() {
    let d = read(&common::fixture("nastran/mixed.bdf"));
    assert_eq!(
        d.node_count(),
        20,
        "GRID 999 in case control must not be read"
    );
    assert_eq!(pos(&d, 2), DVec3::new(1.0, 0.0, 0.0));
    assert_eq!(pos(&d, 3), DVec3::new(1.0, 1.0, 0.0), "free field");
    assert_eq!(
        pos(&d, 4),
        DVec3::new(0.0, 1.0, 0.0),
        "large field with * continuation"
    );
    assert_eq!(pos(&d, 5), DVec3::new(2.0, 0.5, 1e-3), "tabs");
    assert_eq!(
        pos(&d, 6),
        DVec3::new(3.0, 1.5e-3, -2.19e-15),
        "touching fields"
    );
    assert_eq!(
        pos(&d, 7),
        DVec3::new(10.0, 2.0, 3.0),
        "E, D and integer reals; columns past 80 ignored"
    );
    assert_eq!(
        d.style,
        DeckStyle::Nastran {
            nodes: NastranField::Small,
            elements: NastranField::Small
        }
    );
}

#[test]
fn mixed_fixture_reads_every_shell_kind_with_pid_mid_nodes_and_thickness() {
    let d = read(&common::fixture("nastran/mixed.bdf"));
    assert_eq!(d.shell_count(), 8);
    let (s, pid, t) = shell(&d, 1);
    assert_eq!(
        (s.kind, &s.card[..], pid),
        (ShellKind::Quad4, &b"CQUAD4"[..], 10)
    );
    assert_eq!(labels(&d, &s.nodes), [1, 2, 3, 4]);
    assert_eq!(
        t,
        Some(vec![0.1, 0.2, 0.3, 0.4]),
        "T1..T4 after a comment inside the card"
    );
    let (s, pid, t) = shell(&d, 2);
    assert_eq!(
        (s.kind, pid, t),
        (ShellKind::Tria3, 2, None),
        "blank PID means PID = EID"
    );
    let (s, _, _) = shell(&d, 3);
    assert_eq!(s.kind, ShellKind::Quad8);
    assert_eq!(
        (labels(&d, &s.nodes), labels(&d, &s.mid)),
        (vec![8, 10, 11, 9], vec![12, 13, 14])
    );
    let (s, _, _) = shell(&d, 4);
    assert_eq!(
        (s.kind, labels(&d, &s.mid)),
        (ShellKind::Tria6, vec![18]),
        "blank and 0 mid-side nodes dropped"
    );
    let (s, _, _) = shell(&d, 5);
    assert_eq!(
        (&s.card[..], labels(&d, &s.nodes)),
        (&b"CQUADR"[..], vec![15, 17, 19, 16])
    );
    let (s, _, _) = shell(&d, 6);
    assert_eq!(
        (&s.card[..], labels(&d, &s.nodes)),
        (&b"CTRIAR"[..], vec![17, 20, 19])
    );
    let (s, _, _) = shell(&d, 7);
    assert_eq!((&s.card[..], s.kind), (&b"CQUAD"[..], ShellKind::Quad4));
    let (_, _, t) = shell(&d, 8);
    let t = t.expect("relative thickness");
    assert!(
        t.iter().all(|v| (v - 0.02).abs() < 1e-15),
        "TFLAG=1: 0.5 x PSHELL T 0.04 -> {t:?}"
    );
}

#[test]
fn mixed_fixture_reads_properties() {
    let d = read(&common::fixture("nastran/mixed.bdf"));
    let part = |id: u64| (*d.world.get::<&Part>(d.model.parts[&id]).unwrap()).clone();
    let p = part(10);
    assert_eq!(
        (p.thickness, p.name.as_deref(), p.card.as_str()),
        (Some(0.04), Some("skin"), "PSHELL")
    );
    let p = part(20);
    assert!(
        (p.thickness.unwrap() - 0.4).abs() < 1e-15,
        "PCOMP SYM, blank T repeats: {p:?}"
    );
    let p = part(30);
    assert!((p.thickness.unwrap() - 0.75).abs() < 1e-15, "PCOMPG: {p:?}");
}

#[test]
fn mixed_fixture_records_node_references_from_the_table() {
    let d = read(&common::fixture("nastran/mixed.bdf"));
    let r = refs(&d);
    let get = |k: &str| {
        r.get(k)
            .unwrap_or_else(|| panic!("{k} missing in {r:?}"))
            .clone()
    };
    assert_eq!(
        get("RBE2:100"),
        (vec![1, 2, 3, 4, 5, 6, 7, 8], true),
        "ALPHA stops the list"
    );
    assert_eq!(
        get("CBUSH:101"),
        (vec![9, 10], true),
        "touching orientation reals are not nodes"
    );
    assert_eq!(get("RBE3:102"), (vec![1, 2, 3, 4, 5, 6], true));
    assert_eq!(
        get("SPC1:1"),
        (vec![1, 2, 3, 4, 12], false),
        "THRU expanded"
    );
    assert_eq!(get("CELAS2:103"), (vec![11, 12], true));
    assert_eq!(get("CONM2:104"), (vec![13], false));
    assert_eq!(get("SET1:5"), (vec![14, 15, 16], false));
    assert_eq!(get("PLOAD4:1"), (vec![1, 3], false));
    assert_eq!(get("MPC:1"), (vec![17, 18, 19], false));
    assert_eq!(get("SPCADD:9"), (vec![], false));
    assert_eq!(
        d.model.max_elem_label, 104,
        "connector ids count as element labels"
    );
    assert!(d.model.referenced_nodes.contains(&13));
}

#[test]
fn cseam_references_its_continuation_grids_gs_ge_not_the_shell_ids() {
    let mut text: String = (1..=12).map(|i| format!("GRID,{i}\n")).collect();
    // IDAS/IDBS/IDAE/IDBE name shell elements 3, 4, 5, 6; GS = 11, GE = 12.
    text += "CSEAM,301,1,,ELEM,3,4,5,6\n+,11,12\n";
    let d = read_text(&text).unwrap();
    let r = refs(&d);
    assert_eq!(r["CSEAM:301"], (vec![11, 12], true));
}

#[test]
fn cquad_nine_node_mid_side_and_centre_nodes_are_recorded() {
    let mut text: String = (1..=9).map(|i| format!("GRID,{i},,{i}.\n")).collect();
    text += "CQUAD,7,1,1,2,3,4,5,6\n+,7,8,9\n";
    let d = read_text(&text).unwrap();
    let (s, _, _) = shell(&d, 7);
    assert_eq!(labels(&d, &s.nodes), vec![1, 2, 3, 4]);
    assert_eq!(labels(&d, &s.mid), vec![5, 6, 7, 8, 9]);
}

#[test]
fn plotel_rjoint_and_rsscon_grid_reference_their_grids() {
    let mut text: String = (1..=12).map(|i| format!("GRID,{i}\n")).collect();
    text += "PLOTEL,401,1,2\nRJOINT,402,3,4\n";
    text += "RSSCON,403,GRID,5,6,7,8,9,10\nRSSCON,404,ELEM,11,12\n";
    let d = read_text(&text).unwrap();
    let r = refs(&d);
    assert_eq!(r["PLOTEL:401"], (vec![1, 2], false));
    assert_eq!(r["RJOINT:402"], (vec![3, 4], true));
    assert_eq!(r["RSSCON:403"], (vec![5, 6, 7, 8, 9, 10], true));
    assert_eq!(r["RSSCON:404"].0, Vec::<u64>::new(), "ELEM names elements");
    assert!(d
        .diagnostics
        .iter()
        .all(|x| !x.message.contains("not interpreted")));
}

#[test]
fn pload_darea_rforce_reference_grids_and_unknown_rigid_cards_warn() {
    let mut text: String = (1..=8).map(|i| format!("GRID,{i}\n")).collect();
    text += "PLOAD,1,10.,1,2,3,4\nDAREA,2,5,1,1.,6,2,1.\nRFORCE,3,7,,1.,0.,0.,1.\n";
    text += "RBE2GS,9,8,123,1.\nGENEL,10,,1,1\nFOOBAR,1,2\n";
    let d = read_text(&text).unwrap();
    let r = refs(&d);
    assert_eq!(r["PLOAD:1"].0, vec![1, 2, 3, 4]);
    assert_eq!(r["DAREA:2"].0, vec![5, 6]);
    assert_eq!(r["RFORCE:3"].0, vec![7]);
    let sev = |card: &str| {
        d.diagnostics
            .iter()
            .find(|x| x.at.card == card)
            .map(|x| x.severity)
    };
    assert_eq!(sev("RBE2GS"), Some(Severity::Warning));
    assert_eq!(sev("GENEL"), Some(Severity::Warning));
    assert_eq!(sev("FOOBAR"), Some(Severity::Info));
}

#[test]
fn the_reference_table_reads_each_card_family() {
    let mut text: String = (1..=30).map(|i| format!("GRID,{i}\n")).collect();
    text += "CWELD,201,1,3,GRIDID,4,5\n+,6,7,8\n+,9,10\n";
    text += "CFAST,202,1,PROP,11,12,13,14,15\n";
    text += "TEMP,1,16,20.,17,21.\n";
    text += "ASET,18,123,19,456\n";
    text += "ASET1,123,20,THRU,22\n";
    text += "CBAR,203,1,23,24,25\n";
    text += "CBEAM,204,1,23,24,0.,1.,0.\n";
    text += "RBE1,205,26,123,27,456\n+,UM,28,123\n";
    text += "RSPLINE,206,.1,29,30,123,1\n";
    text += "SET3,7,GRID,1,THRU,3\nSET3,8,ELEM,1,2\n";
    text += "CONROD,207,1,2,1\nSPCD,3,4,1,.5\nFORCE,1,5,0,1.\nMOMENT1,1,6,1.,7,8\n";
    let d = read_text(&text).unwrap();
    let r = refs(&d);
    let get = |k: &str| {
        r.get(k)
            .unwrap_or_else(|| panic!("{k} missing in {r:?}"))
            .0
            .clone()
    };
    assert_eq!(get("CWELD:201"), [3, 4, 5, 6, 7, 8, 9, 10]);
    assert_eq!(get("CFAST:202"), [13, 14, 15]);
    assert_eq!(get("TEMP:1"), [16, 17]);
    assert_eq!(get("ASET:0"), [18, 19]);
    assert_eq!(get("ASET1:0"), [20, 21, 22]);
    assert_eq!(
        get("CBAR:203"),
        [23, 24, 25],
        "integer X1 with blank X2, X3 is the orientation node"
    );
    assert_eq!(get("CBEAM:204"), [23, 24]);
    assert_eq!(get("RBE1:205"), [26, 27, 28]);
    assert_eq!(get("RSPLINE:206"), [29, 30, 1]);
    assert_eq!(get("SET3:7"), [1, 2, 3]);
    assert_eq!(
        get("SET3:8"),
        Vec::<u64>::new(),
        "element sets name no nodes"
    );
    assert_eq!(get("CONROD:207"), [1, 2]);
    assert_eq!(get("SPCD:3"), [4]);
    assert_eq!(get("FORCE:1"), [5]);
    assert_eq!(get("MOMENT1:1"), [6, 7, 8]);
    assert!(
        r["CWELD:201"].1 && r["CFAST:202"].1 && r["RBE1:205"].1,
        "connectors"
    );
    assert!(
        !r["CBAR:203"].1 && !r["SET3:7"].1,
        "beams and sets are not connectors"
    );
}

#[test]
fn unknown_cards_are_counted_and_reported_once_per_name() {
    let d = read(&common::fixture("nastran/mixed.bdf"));
    assert_eq!(d.card_counts["FOOBAR"], 2);
    assert_eq!(d.card_counts["GRID"], 20);
    let foo: Vec<_> = d
        .diagnostics
        .iter()
        .filter(|x| x.at.card == "FOOBAR")
        .collect();
    assert_eq!(foo.len(), 1);
    assert_eq!(foo[0].severity, Severity::Info);
    let cfoo: Vec<_> = d
        .diagnostics
        .iter()
        .filter(|x| x.at.card == "CFOO")
        .collect();
    assert_eq!(cfoo.len(), 1);
    assert_eq!(
        cfoo[0].severity,
        Severity::Warning,
        "element-like unknown cards warn"
    );
    assert!(d
        .diagnostics
        .iter()
        .all(|x| x.at.card != "PARAM" && x.at.card != "PSHELL"));
}

#[test]
fn mixed_fixture_card_summary_snapshot() {
    let d = read(&common::fixture("nastran/mixed.bdf"));
    let mut s = String::new();
    for (k, v) in &d.card_counts {
        s += &format!("{k}: {v}\n");
    }
    s += &format!("style: {:?}\n", d.style);
    for x in &d.diagnostics {
        s += &format!(
            "{:?} line {} {}: {}\n",
            x.severity, x.at.line, x.at.card, x.message
        );
    }
    common::snapshot_settings().bind(|| insta::assert_snapshot!("nastran_mixed_summary", s));
}

#[test]
fn a_card_span_covers_its_continuations_and_comments_between() {
    let d = read(&common::fixture("nastran/mixed.bdf"));
    let e = d.model.elements[&1];
    let span = d.world.get::<&Source>(e).unwrap().0;
    let text = String::from_utf8(d.sources.text(span).to_vec()).unwrap();
    assert!(text.starts_with("CQUAD4"));
    assert!(text.contains("$ a comment inside the card\n"));
    assert!(text.ends_with(".4\n"), "{text:?}");
    let span = d.world.get::<&Source>(d.model.elements[&8]).unwrap().0;
    assert_eq!(
        String::from_utf8_lossy(d.sources.text(span))
            .lines()
            .count(),
        2,
        "unmarked continuation"
    );
}

// ---------------------------------------------------------------- coordinate systems

#[test]
fn grids_in_local_systems_are_transformed_to_basic() {
    let d = read(&common::fixture("nastran/coords.bdf"));
    // Worked by hand: CORD2R 1 has origin (10,0,0), local x = basic y, local y = basic -x.
    let want = [
        (101, DVec3::new(8.0, 1.0, 3.0)),  // CORD2R 1: (1,2,3)
        (102, DVec3::new(8.0, 0.0, 5.0)),  // CORD2C 2 (RID 1): r=2, θ=90°, z=5; CD ignored
        (103, DVec3::new(2.0, 0.0, 5.0)), // CORD2S 3 (large field, origin (0,0,5)): r=2, θ=90°, φ=0
        (104, DVec3::new(0.0, 0.0, 9.0)), // CORD2S 3: r=4 on the z axis
        (105, DVec3::new(0.0, 1.0, 0.0)), // CORD1R 4 on GRIDs 1,2,3: local x = basic y
        (106, DVec3::new(-1.0, 1.0, 2.0)), // free-field CORD2R 5, RID 4 (chained through CORD1R)
        (107, DVec3::new(10.0, 1.0, 0.0)), // CP blank: GRDSET CP 1
        (108, DVec3::new(10.0, 1.0, 0.0)), // CORD2C 2: r=1, θ=0
        (1, DVec3::ZERO),
    ];
    for (g, p) in want {
        assert!(
            close(pos(&d, g), p, 1e-12),
            "GRID {g}: {} != {p}",
            pos(&d, g)
        );
    }
}

#[test]
fn an_undefined_cp_system_is_an_error_naming_the_grid_and_the_cid() {
    let e = read_err("GRID           1       7      0.      0.      0.\n");
    let m = e.to_string();
    assert!(matches!(e, ReadError::Card { .. }), "{m}");
    assert!(
        m.contains("GRID 1") && m.contains("coordinate system 7"),
        "{m}"
    );
}

#[test]
fn a_coordinate_system_cycle_is_an_error() {
    let text = "CORD2R         1       2      0.      0.      0.      0.      0.      1.\n+             1.      0.      0.\n\
                CORD2R         2       1      0.      0.      0.      0.      0.      1.\n+             1.      0.      0.\n\
                GRID           5       1      0.      0.      0.\n";
    let m = read_err(text).to_string();
    assert!(
        m.contains("GRID 5") && m.contains("cycle") && m.contains("1 -> 2 -> 1"),
        "{m}"
    );
}

#[test]
fn a_cord1_system_on_a_grid_in_itself_is_a_cycle() {
    let text = "CORD1R         1       1       2       3\nGRID           1       1      0.      0.      0.\n\
                GRID           2              0.      0.      1.\nGRID           3              1.      0.      0.\n";
    let m = read_err(text).to_string();
    assert!(m.contains("cycle"), "{m}");
}

#[test]
fn a_very_long_chain_of_systems_is_an_error_not_a_stack_overflow() {
    let mut text = String::new();
    for cid in 1..=400 {
        text += &format!("CORD2R,{cid},{},0.,0.,1.,0.,0.,2.\n+,1.,0.,1.\n", cid - 1);
    }
    text += "GRID,1,400,0.,0.,0.\n";
    let m = read_err(&text).to_string();
    assert!(m.contains("256 deep"), "{m}");
    // A chain of 200 is fine: each level moves the origin up by 1.
    let text: String =
        text.lines().take(400).collect::<Vec<_>>().join("\n") + "\nGRID,1,200,0.,0.,0.\n";
    let d = read_text(&text).unwrap();
    assert!(
        close(pos(&d, 1), DVec3::new(0.0, 0.0, 200.0), 1e-9),
        "{}",
        pos(&d, 1)
    );
}

// ---------------------------------------------------------------- INCLUDE

#[test]
fn include_tree_is_read_with_quoted_split_relative_paths() {
    let main = common::fixture("nastran/include/main.bdf");
    let d = read(&main);
    assert_eq!(d.sources.files.len(), 3);
    let f1 = &d.sources.files[1];
    assert_eq!(f1.include_name.as_deref(), Some(Path::new("sub/part.bdf")));
    assert_eq!(f1.included_from.unwrap().file, 0);
    assert_eq!(f1.included_from.unwrap().line, 7);
    let f2 = &d.sources.files[2];
    assert_eq!(f2.include_name.as_deref(), Some(Path::new("props.inc")));
    assert_eq!(f2.included_from.unwrap().file, 1);
    assert_eq!(d.node_count(), 5);
    assert_eq!(d.shell_count(), 2);
    let p = (*d.world.get::<&Part>(d.model.parts[&1]).unwrap()).clone();
    assert_eq!(p.thickness, Some(1.5));
    let span = d.world.get::<&Source>(d.model.nodes[&5]).unwrap().0;
    assert_eq!((span.file, span.line), (1, 6));
    assert_eq!(d.card_counts["INCLUDE"], 2);
}

#[test]
fn an_include_with_windows_separators_is_found() {
    let d = tmp();
    std::fs::create_dir(d.path().join("sub")).unwrap();
    write_text(d.path(), "sub/n.bdf", "GRID,7,,1.,2.,3.\n");
    let p = write_text(d.path(), "m.bdf", "INCLUDE 'sub\\n.bdf'\n");
    let deck = read(&p);
    assert_eq!(pos(&deck, 7), DVec3::new(1.0, 2.0, 3.0));
    assert_eq!(
        deck.sources.files[1].include_name.as_deref(),
        Some(Path::new("sub\\n.bdf"))
    );
}

#[test]
fn a_missing_include_is_an_error_naming_the_include_card_and_the_file() {
    let e = read_err("BEGIN BULK\nINCLUDE 'nope/missing.bdf'\nENDDATA\n");
    assert!(
        matches!(&e, ReadError::Card { at, message } if at.line == 2 && at.card == "INCLUDE" && message.contains("nope/missing.bdf")),
        "{e}"
    );
}

#[test]
fn an_unterminated_include_quote_is_an_error() {
    let m = read_err("INCLUDE 'abc\nGRID 1\n").to_string();
    assert!(m.contains("closing quote"), "{m}");
}

#[test]
fn an_include_of_itself_is_refused() {
    let d = tmp();
    let p = write_text(d.path(), "self.bdf", "INCLUDE 'self.bdf'\n");
    let m = nastran::read(&p).err().unwrap().to_string();
    assert!(m.contains("include itself"), "{m}");
}

// ---------------------------------------------------------------- errors

fn field_error(text: &str) -> (String, String, String, u32) {
    match read_text(text) {
        Err(ReadError::Field {
            at,
            field,
            expected,
            found,
        }) => (field, expected, found, at.line),
        other => panic!("expected a field error, got {:?}", other.map(|_| ())),
    }
}

#[test]
fn a_grid_with_a_malformed_coordinate_names_the_field() {
    let (field, expected, found, line) =
        field_error("$ c\nGRID           1       0   1.2.3      0.      0.\n");
    assert!(field.starts_with("X1"), "{field}");
    assert!(expected.contains("real"));
    assert_eq!((found.as_str(), line), ("1.2.3", 2));
}

#[test]
fn a_truncated_shell_names_the_missing_corner() {
    let (field, _, found, _) =
        field_error("GRID 1\nCQUAD4         1       1       1       2       3\n");
    assert!(field.starts_with("G4"), "{field}");
    assert_eq!(found, "");
}

#[test]
fn a_non_integer_id_is_a_field_error() {
    let (field, expected, found, _) =
        field_error("GRID         1.5              0.      0.      0.\n");
    assert!(
        field.starts_with("ID") && expected.contains("integer"),
        "{field} {expected}"
    );
    assert_eq!(found, "1.5");
}

#[test]
fn an_overflowing_coordinate_is_non_finite() {
    let e = read_err("GRID,1,,1.+999,0.,0.\n");
    assert!(
        matches!(&e, ReadError::NonFinite { field, .. } if field.starts_with("X1")),
        "{e}"
    );
    let e = read_err("GRID,1,,0.,NaN,0.\n");
    assert!(
        matches!(&e, ReadError::NonFinite { field, .. } if field.starts_with("X2")),
        "{e}"
    );
    let e = read_err("GRID,1,,0.,0.,-inf\n");
    assert!(
        matches!(&e, ReadError::NonFinite { field, .. } if field.starts_with("X3")),
        "{e}"
    );
}

#[test]
fn a_shell_on_an_undefined_node_is_an_error() {
    let e = read_err("GRID,1\nGRID,2\nGRID,3\nCTRIA3,1,1,1,2,4\n");
    assert!(
        matches!(
            e,
            ReadError::MissingNode {
                element: 1,
                node: 4,
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn a_huge_thru_range_is_refused() {
    let m = read_err("SET1           1       1    THRU999999999\n").to_string();
    assert!(m.contains("THRU"), "{m}");
}

#[test]
fn a_duplicate_grid_is_an_error() {
    let e = read_err("GRID,1\nGRID,1\n");
    assert!(
        matches!(e, ReadError::DuplicateLabel { label: 1, .. }),
        "{e}"
    );
}

#[test]
fn an_orphan_continuation_line_is_a_warning() {
    let d = read_text("+       1       2\nGRID,1\n").unwrap();
    assert!(d.warnings().any(|w| w.message.contains("continuation")));
    assert_eq!(d.node_count(), 1);
}

#[test]
fn a_file_without_begin_bulk_is_all_bulk_and_case_control_is_skipped_with_it() {
    let d = read_text("GRID,1,,1.,2.,3.\n").unwrap();
    assert_eq!(pos(&d, 1), DVec3::new(1.0, 2.0, 3.0));
    let d =
        read_text("SOL 101\nCEND\nGRID,1 is text\nBEGIN BULK\nGRID,2\nENDDATA\nGRID,3\n").unwrap();
    assert_eq!(d.node_count(), 1);
    assert!(d.model.nodes.contains_key(&2));
}

// ---------------------------------------------------------------- writing

fn nastran_files_of_shared() -> Vec<PathBuf> {
    match common::shared_data() {
        Some(d) => ["wingbox_stitched_together-000.bdf", "W1000BOstat.dat"]
            .iter()
            .map(|f| d.join(f))
            .collect(),
        None => Vec::new(),
    }
}

fn assert_same_bytes(a: &Path, b: &Path) {
    let (x, y) = (std::fs::read(a).unwrap(), std::fs::read(b).unwrap());
    assert!(x == y, "{} and {} differ", a.display(), b.display());
}

#[test]
fn an_unchanged_deck_is_written_back_byte_for_byte() {
    let mut inputs = vec![
        common::fixture("nastran/mixed.bdf"),
        common::fixture("nastran/coords.bdf"),
    ];
    inputs.extend(nastran_files_of_shared());
    for p in inputs {
        let d = read(&p);
        let t = tmp();
        let out = t.path().join(p.file_name().unwrap());
        let rep = nastran::write_deck(&d, &out).unwrap();
        assert_eq!(rep.files, vec![out.clone()]);
        assert_same_bytes(&p, &out);
    }
}

#[test]
fn an_unchanged_include_tree_is_written_back_byte_for_byte() {
    let main = common::fixture("nastran/include/main.bdf");
    let d = read(&main);
    let t = tmp();
    let out = t.path().join("main.bdf");
    let rep = nastran::write_deck(&d, &out).unwrap();
    assert_eq!(rep.files.len(), 3);
    for (src, dst) in [
        ("main.bdf", "main.bdf"),
        ("sub/part.bdf", "sub/part.bdf"),
        ("sub/props.inc", "sub/props.inc"),
    ] {
        assert_same_bytes(
            &common::fixture("nastran/include").join(src),
            &t.path().join(dst),
        );
    }
}

#[test]
fn an_edit_in_an_included_file_rewrites_only_that_file() {
    let main = common::fixture("nastran/include/main.bdf");
    let mut d = read(&main);
    let e = d.model.nodes[&5];
    d.move_node(e, DVec3::new(2.5, 0.75, -1.0));
    let t = tmp();
    let out = t.path().join("main.bdf");
    nastran::write_deck(&d, &out).unwrap();
    assert_same_bytes(&main, &out);
    assert_same_bytes(
        &common::fixture("nastran/include/sub/props.inc"),
        &t.path().join("sub/props.inc"),
    );
    let back = read(&out);
    assert_eq!(pos(&back, 5), DVec3::new(2.5, 0.75, -1.0));
    assert_eq!(back.sources.files.len(), 3);
}

const SMALL: &str = "BEGIN BULK\nGRID           1       0      0.      0.      0.\nGRID           2       0      1.      0.      0.       3\n\
GRID           3       0      1.      1.      0.\nGRID           4       0      0.      1.      0.\nGRID           9       0      5.      5.      5.\n\
CQUAD4         1       1       1       2       3       4\nCTRIA3         2       1       1       2       3\nPSHELL         1       1     .01\nENDDATA\n";
const LARGE: &str = "BEGIN BULK\nGRID*                  1               0              0.              0.\n*                     0.\n\
GRID*                  2               0              1.              0.\n*                     0.               3\n\
GRID*                  3               0              1.              1.\n*                     0.\n\
GRID*                  4               0              0.              1.\n*                     0.\n\
GRID*                  9               0              5.              5.\n*                     5.\n\
CQUAD4*                1               1               1               2\n*                      3               4\n\
CTRIA3*                2               1               1               2\n*                      3\nENDDATA\n";
const FREE: &str = "BEGIN BULK\nGRID,1,0,0.,0.,0.\nGRID,2,0,1.,0.,0.,3\nGRID,3,0,1.,1.,0.\nGRID,4,0,0.,1.,0.\nGRID,9,0,5.,5.,5.\n\
CQUAD4,1,1,1,2,3,4\nCTRIA3,2,1,1,2,3\nENDDATA\n";

/// Move node 2, delete node 9 and element 2, add a node and a triangle; write; read back.
fn edit_round_trip(text: &str, style: NastranField, tol: f64) {
    let t = tmp();
    let p = write_text(t.path(), "in.bdf", text);
    let mut d = read(&p);
    assert_eq!(
        d.style,
        DeckStyle::Nastran {
            nodes: style,
            elements: style
        }
    );
    let moved = DVec3::new(1.0 / 3.0, -1234.56789, 2.0e-7);
    let added = DVec3::new(std::f64::consts::PI, 1e5 / 7.0, -0.1);
    let n2 = d.model.nodes[&2];
    d.move_node(n2, moved);
    let n9 = d.model.nodes[&9];
    d.delete_node(n9);
    let e2 = d.model.elements[&2];
    d.delete_element(e2);
    let n_new = d.add_node(added);
    let corners = [d.model.nodes[&1], d.model.nodes[&3], n_new];
    d.add_shell(ShellKind::Tria3, card_name("CTRIA3"), 1, &corners);
    let out = t.path().join("out.bdf");
    nastran::write_deck(&d, &out).unwrap();
    let back = read(&out);
    let written = std::fs::read_to_string(&out).unwrap();
    assert_eq!(back.node_count(), 5, "{written}");
    assert!(!back.model.nodes.contains_key(&9), "{written}");
    assert!(
        close(pos(&back, 2), moved, tol * moved.abs().max_element()),
        "{} vs {moved}\n{written}",
        pos(&back, 2)
    );
    assert!(
        close(pos(&back, 10), added, tol * added.abs().max_element()),
        "{}\n{written}",
        pos(&back, 10)
    );
    assert_eq!(pos(&back, 1), DVec3::ZERO);
    assert_eq!(back.shell_count(), 2, "{written}");
    let (s, pid, _) = shell(&back, 3);
    assert_eq!(
        (s.kind, pid, labels(&back, &s.nodes)),
        (ShellKind::Tria3, 1, vec![1, 3, 10])
    );
    // The moved GRID keeps its CD (3) and its card's field format.
    let g2 = back.world.get::<&Source>(back.model.nodes[&2]).unwrap().0;
    let g2_text = String::from_utf8_lossy(back.sources.text(g2)).into_owned();
    assert!(g2_text.trim_end().ends_with('3'), "CD kept: {g2_text:?}");
    match style {
        NastranField::Small => assert!(!g2_text.contains(',') && !g2_text.starts_with("GRID*")),
        NastranField::Large => assert!(g2_text.starts_with("GRID*")),
        NastranField::Free => assert!(g2_text.starts_with("GRID,")),
    }
    assert!(written.trim_end().ends_with("ENDDATA"), "{written}");
    // Unedited cards are untouched.
    assert!(written.contains(text.lines().nth(1).unwrap()));
    // The new node (pi, 1e5/7, -0.1) does not fit 8 characters: it is written large field in
    // every style, so it reads back to within 16-character precision (a remesh's new nodes stay
    // on the surface).
    assert!(
        close(pos(&back, 10), added, 1e-14 * added.abs().max_element()),
        "{}\n{written}",
        pos(&back, 10)
    );
}

#[test]
fn small_field_edits_round_trip_within_eight_character_precision() {
    // 8 characters keep 6 significant digits of -1234.56789: a relative error below 5e-6.
    edit_round_trip(SMALL, NastranField::Small, 5e-6);
}

#[test]
fn large_field_edits_round_trip_within_sixteen_character_precision() {
    edit_round_trip(LARGE, NastranField::Large, 1e-14);
}

#[test]
fn free_field_edits_round_trip_exactly() {
    edit_round_trip(FREE, NastranField::Free, 0.0);
}

#[test]
fn a_moved_grid_in_a_deck_with_grdset_gets_an_explicit_basic_cp() {
    let t = tmp();
    let p = write_text(
        t.path(),
        "in.bdf",
        &std::fs::read_to_string(common::fixture("nastran/coords.bdf")).unwrap(),
    );
    let mut d = read(&p);
    let want = DVec3::new(1.25, -2.5, 3.75);
    let e = d.model.nodes[&107];
    d.move_node(e, want);
    let added = d.add_node(DVec3::new(0.5, 0.5, 0.5));
    let out = t.path().join("out.bdf");
    nastran::write_deck(&d, &out).unwrap();
    let back = read(&out);
    assert_eq!(pos(&back, 107), want);
    let label = d.world.get::<&NodeLabel>(added).unwrap().0;
    assert_eq!(pos(&back, label), DVec3::splat(0.5));
    assert_eq!(pos(&back, 101), pos(&d, 101), "other GRIDs untouched");
}

#[test]
fn a_modified_shell_is_rewritten_with_its_other_fields_kept() {
    let t = tmp();
    let p = write_text(
        t.path(),
        "in.bdf",
        "GRID,1\nGRID,2,,1.\nGRID,3,,1.,1.\nGRID,4,,0.,1.\nCQUAD4         7       1       1       2       3       4     45.\n+                                     .1      .2      .3      .4\n",
    );
    let mut d = read(&p);
    let e = d.model.elements[&7];
    {
        let mut s = d.world.get::<&mut Shell>(e).unwrap();
        s.nodes.reverse();
    }
    d.world.insert_one(e, Modified).unwrap();
    let out = t.path().join("out.bdf");
    nastran::write_deck(&d, &out).unwrap();
    let back = read(&out);
    let (s, pid, th) = shell(&back, 7);
    assert_eq!((labels(&back, &s.nodes), pid), (vec![4, 3, 2, 1], 1));
    assert_eq!(th, Some(vec![0.1, 0.2, 0.3, 0.4]));
    assert!(std::fs::read_to_string(&out).unwrap().contains("45."));
}

#[test]
fn writer_refuses_a_non_finite_grid_position_naming_the_node() {
    let t = tmp();
    let p = write_text(t.path(), "in.bdf", "GRID,1\nGRID,2,,1.\nGRID,3,,1.,1.\n");
    let mut d = read(&p);
    let e = d.model.nodes[&2];
    d.move_node(e, DVec3::new(f64::NAN, 0.0, 0.0));
    let err = nastran::write_deck(&d, &t.path().join("out.bdf")).unwrap_err();
    assert!(err.to_string().contains("node 2"), "{err}");
    let mut d = read(&p);
    let n = d.add_node(DVec3::new(0.0, 0.0, f64::NEG_INFINITY));
    let label = d.world.get::<&NodeLabel>(n).unwrap().0;
    let err = nastran::write_deck(&d, &t.path().join("out.bdf")).unwrap_err();
    assert!(err.to_string().contains(&format!("node {label}")), "{err}");
}

#[test]
fn a_modified_shell_whose_node_was_deleted_is_a_write_error_naming_the_element() {
    let t = tmp();
    let p = write_text(
        t.path(),
        "in.bdf",
        "GRID,1\nGRID,2,,1.\nGRID,3,,1.,1.\nGRID,4,,0.,1.\nCQUAD4,7,1,1,2,3,4\n",
    );
    let mut d = read(&p);
    let e = d.model.elements[&7];
    d.world.insert_one(e, Modified).unwrap();
    let n = d.model.nodes[&3];
    d.delete_node(n);
    let err = nastran::write_deck(&d, &t.path().join("out.bdf")).unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("element 7") && msg.contains("node 3"), "{msg}");
}

#[test]
fn a_rewritten_card_keeps_its_interior_comments_and_its_include_files_line_ending() {
    let t = tmp();
    let main = write_text(
        t.path(),
        "main.bdf",
        "BEGIN BULK\nINCLUDE 'sub.bdf'\nENDDATA\n",
    );
    write_text(
        t.path(),
        "sub.bdf",
        "GRID,1\r\nGRID,2,,1.\r\nGRID,3,,1.,1.\r\nGRID,4,,0.,1.\r\n\
         CQUAD4         7       1       1       2       3       4     45.\r\n\
         $ keep me\r\n\
         +                                     .1      .2      .3      .4\r\n",
    );
    let mut d = read(&main);
    let e = d.model.elements[&7];
    {
        let mut s = d.world.get::<&mut Shell>(e).unwrap();
        s.nodes.reverse();
    }
    d.world.insert_one(e, Modified).unwrap();
    let n1 = d.model.nodes[&1];
    d.move_node(n1, DVec3::new(0.0, 0.0, 0.5));
    let out_dir = t.path().join("out");
    std::fs::create_dir(&out_dir).unwrap();
    nastran::write_deck(&d, &out_dir.join("main.bdf")).unwrap();
    let sub = std::fs::read(out_dir.join("sub.bdf")).unwrap();
    let text = String::from_utf8_lossy(&sub);
    assert!(text.contains("$ keep me\r\n"), "{text}");
    let bare_lf = sub
        .iter()
        .enumerate()
        .filter(|&(i, &c)| c == b'\n' && (i == 0 || sub[i - 1] != b'\r'))
        .count();
    assert_eq!(bare_lf, 0, "{text}");
    let back = read(&out_dir.join("main.bdf"));
    let (s, _, th) = shell(&back, 7);
    assert_eq!(labels(&back, &s.nodes), vec![4, 3, 2, 1]);
    assert_eq!(th, Some(vec![0.1, 0.2, 0.3, 0.4]));
    assert_eq!(pos(&back, 1), DVec3::new(0.0, 0.0, 0.5));
}

#[test]
fn export_writes_a_deck_that_reads_back_to_the_same_mesh() {
    let d = read(&common::fixture("nastran/mixed.bdf"));
    let v = SurfaceView::of_deck(&d);
    let bytes = nastran::export(&v);
    let t = tmp();
    let p = t.path().join("export.bdf");
    std::fs::write(&p, &bytes).unwrap();
    let back = read(&p);
    let w = SurfaceView::of_deck(&back);
    assert_eq!(w.node_labels, v.node_labels);
    assert_eq!(w.elem_labels, v.elem_labels);
    assert_eq!(w.elems, v.elems);
    assert_eq!(w.parts, v.parts);
    for (a, b) in w.positions.iter().zip(&v.positions) {
        assert!(
            close(*a, *b, 1e-6 * b.abs().max_element().max(1.0)),
            "{a} vs {b}"
        );
    }
    assert!(
        back.model.parts.is_empty(),
        "property cards are not written"
    );
}

// ---------------------------------------------------------------- shared real decks

#[test]
fn shared_decks_have_the_documented_card_counts() {
    let Some(dir) = common::shared_data() else {
        return;
    };
    type Case<'a> = (&'a str, &'a [(&'a str, u64)], usize, usize);
    let cases: [Case; 2] = [
        (
            "wingbox_stitched_together-000.bdf",
            &[
                ("GRID", 2675),
                ("CQUAD4", 2464),
                ("PSHELL", 3),
                ("CBUSH", 193),
                ("RBE2", 1),
                ("PLOAD4", 1632),
                ("CORD2C", 1),
                ("CORD2S", 1),
            ],
            2675,
            2464,
        ),
        (
            "W1000BOstat.dat",
            &[
                ("GRID", 6375),
                ("CQUAD4", 5641),
                ("CTRIA3", 99),
                ("PSHELL", 14),
                ("CELAS2", 508),
                ("RBE2", 11),
                ("RBE3", 4),
                ("CBAR", 12),
                ("CONM2", 5),
                ("CONROD", 1),
                ("CORD2R", 4),
            ],
            6375,
            5740,
        ),
    ];
    for (file, counts, nodes, shells) in cases {
        let p = dir.join(file);
        let t0 = std::time::Instant::now();
        let d = read(&p);
        let dt = t0.elapsed();
        let mb = d.sources.total_bytes() as f64 / 1e6;
        eprintln!(
            "{file}: read in {:.1} ms (debug build), {:.1} MB/s",
            dt.as_secs_f64() * 1e3,
            mb / dt.as_secs_f64()
        );
        for (card, n) in counts {
            assert_eq!(d.card_counts.get(*card).copied(), Some(*n), "{file} {card}");
        }
        assert_eq!((d.node_count(), d.shell_count()), (nodes, shells), "{file}");
        assert_eq!(
            d.style,
            DeckStyle::Nastran {
                nodes: NastranField::Small,
                elements: NastranField::Small
            }
        );
        assert!(
            d.warnings().next().is_none(),
            "{file}: {:?}",
            d.warnings().collect::<Vec<_>>()
        );
        let conn = d.world.query::<&Connector>().iter().count();
        eprintln!(
            "{file}: {} parts, {} refs ({} connectors), {} diagnostics",
            d.model.parts.len(),
            d.world.query::<&NodeRefs>().iter().count(),
            conn,
            d.diagnostics.len()
        );
    }
}

#[test]
fn wingbox_cbush_touching_fields_give_the_right_end_nodes() {
    let Some(dir) = common::shared_data() else {
        return;
    };
    let d = read(&dir.join("wingbox_stitched_together-000.bdf"));
    let r = refs(&d);
    assert_eq!(r["CBUSH:2465"], (vec![1685, 1490], true));
    assert_eq!(r["CBUSH:2658"], (vec![2674, 2675], true));
    let rbe2 = &r["RBE2:2657"].0;
    assert_eq!(rbe2.len(), 15);
    assert_eq!((rbe2[0], rbe2[14]), (2674, 2468));
    assert_eq!(d.model.parts.len(), 3);
    let n1 = pos(&d, 1);
    assert!(
        close(n1, DVec3::new(109.9495, -6.22e-15, 28.01168), 1e-12),
        "{n1}"
    );
}

#[test]
fn w1000_reads_short_exponents_and_nonzero_cd() {
    let Some(dir) = common::shared_data() else {
        return;
    };
    let d = read(&dir.join("W1000BOstat.dat"));
    assert_eq!(d.model.parts.len(), 14);
    let r = refs(&d);
    assert_eq!(r["CELAS2:60006"], (vec![27046, 70000], true));
    assert_eq!(r["RBE3:27000"].0, vec![3009, 70000, 70001, 70002, 70003]);
    assert_eq!(r["CONM2:4"], (vec![594], false));
    assert_eq!(pos(&d, 1), DVec3::new(2964.19, -1072.75, -1226.6));
    let p1 = (*d.world.get::<&Part>(d.model.parts[&1]).unwrap()).clone();
    assert_eq!(
        (p1.name.as_deref(), p1.thickness),
        (Some("pshell.1"), Some(1.2)),
        "name from the Patran comment"
    );
}

#[test]
fn synthetic_decks_in_each_field_format_read_at_speed() {
    let n = 150; // 22 500 quads, 22 801 nodes
    let t = tmp();
    for style in ["small", "large", "free"] {
        let mut s = String::from("BEGIN BULK\n");
        for j in 0..=n {
            for i in 0..=n {
                let (id, x, y) = (j * (n + 1) + i + 1, i as f64 * 0.5, j as f64 * 0.25 - 7.0);
                match style {
                    "small" => s += &format!("GRID    {id:>8}        {x:>8.3}{y:>8.3}      0.\n"),
                    "large" => {
                        s += &format!(
                        "GRID*   {id:>16}                {x:>16.9}{y:>16.9}\n*             0.\n"
                    )
                    }
                    _ => s += &format!("GRID,{id},,{x},{y},0.\n"),
                }
            }
        }
        for j in 0..n {
            for i in 0..n {
                let e = j * n + i + 1;
                let a = j * (n + 1) + i + 1;
                let (b, c, d) = (a + 1, a + n + 2, a + n + 1);
                match style {
                    "small" => s += &format!("CQUAD4  {e:>8}       1{a:>8}{b:>8}{c:>8}{d:>8}\n"),
                    "large" => {
                        s += &format!(
                        "CQUAD4* {e:>16}               1{a:>16}{b:>16}\n*       {c:>16}{d:>16}\n"
                    )
                    }
                    _ => s += &format!("CQUAD4,{e},1,{a},{b},{c},{d}\n"),
                }
            }
        }
        s += "ENDDATA\n";
        let p = write_text(t.path(), &format!("{style}.bdf"), &s);
        let t0 = std::time::Instant::now();
        let d = read(&p);
        let dt = t0.elapsed().as_secs_f64();
        eprintln!(
            "synthetic {style}: {:.1} MB in {:.0} ms (debug build), {:.1} MB/s",
            s.len() as f64 / 1e6,
            dt * 1e3,
            s.len() as f64 / 1e6 / dt
        );
        assert_eq!(
            (d.node_count(), d.shell_count()),
            ((n + 1) * (n + 1), n * n)
        );
        assert!(close(
            pos(&d, (n + 1) as u64 * (n + 1) as u64),
            DVec3::new(n as f64 * 0.5, n as f64 * 0.25 - 7.0, 0.0),
            1e-9
        ));
    }
}

#[test]
fn a_moved_w1000_grid_keeps_its_cd_and_nothing_else_changes() {
    let Some(dir) = common::shared_data() else {
        return;
    };
    let src = dir.join("W1000BOstat.dat");
    let mut d = read(&src);
    let e = d.model.nodes[&3001];
    let want = DVec3::new(2919.375, -1141.5, -1123.25);
    d.move_node(e, want);
    let t = tmp();
    let out = t.path().join("W1000BOstat.dat");
    nastran::write_deck(&d, &out).unwrap();
    let (a, b) = (
        std::fs::read_to_string(&src).unwrap(),
        std::fs::read_to_string(&out).unwrap(),
    );
    let changed: Vec<(&str, &str)> = a.lines().zip(b.lines()).filter(|(x, y)| x != y).collect();
    assert_eq!(a.lines().count(), b.lines().count());
    assert_eq!(changed.len(), 1, "{changed:?}");
    assert_eq!(
        changed[0].1,
        "GRID        3001        2919.375 -1141.5-1123.25      36"
    );
    let back = read(&out);
    assert_eq!(pos(&back, 3001), want);
}

#[test]
fn exported_shared_decks_read_back_to_the_same_mesh() {
    for p in nastran_files_of_shared() {
        let d = read(&p);
        let v = SurfaceView::of_deck(&d);
        let t = tmp();
        let out = t.path().join("x.bdf");
        std::fs::write(&out, nastran::export(&v)).unwrap();
        let w = SurfaceView::of_deck(&read(&out));
        assert_eq!(
            (&w.node_labels, &w.elem_labels, &w.elems, &w.parts),
            (&v.node_labels, &v.elem_labels, &v.elems, &v.parts)
        );
        for (a, b) in w.positions.iter().zip(&v.positions) {
            assert!(
                close(*a, *b, 5e-6 * b.abs().max_element().max(1.0)),
                "{a} vs {b}"
            );
        }
    }
}

#[test]
fn wingbox_positions_match_the_python_reader() {
    let Some(dir) = common::shared_data() else {
        return;
    };
    let d = read(&dir.join("wingbox_stitched_together-000.bdf"));
    let csv = std::fs::read_to_string(common::fixture("nastran/wingbox_basic_xyz.csv")).unwrap();
    let mut n = 0;
    for line in csv.lines().filter(|l| !l.starts_with('#')) {
        let v: Vec<&str> = line.split(',').collect();
        let id: u64 = v[0].parse().unwrap();
        let want = DVec3::new(
            v[1].parse().unwrap(),
            v[2].parse().unwrap(),
            v[3].parse().unwrap(),
        );
        assert!(
            close(pos(&d, id), want, 1.5e-6),
            "GRID {id}: {} vs {want}",
            pos(&d, id)
        );
        n += 1;
    }
    assert_eq!(n, d.node_count());
}

#[test]
fn shared_deck_card_counts_snapshot() {
    let Some(dir) = common::shared_data() else {
        return;
    };
    let mut s = String::new();
    for f in ["wingbox_stitched_together-000.bdf", "W1000BOstat.dat"] {
        let d = read(&dir.join(f));
        s += &format!("{f}:\n");
        for (k, v) in &d.card_counts {
            s += &format!("  {k}: {v}\n");
        }
        let mut diags: Vec<String> = d
            .diagnostics
            .iter()
            .map(|x| format!("  {:?} {}: {}", x.severity, x.at.card, x.message))
            .collect();
        diags.sort();
        diags.dedup();
        for x in diags {
            s += &format!("{x}\n");
        }
    }
    common::snapshot_settings().bind(|| insta::assert_snapshot!("nastran_shared_card_counts", s));
}

#[test]
fn truncated_and_corrupted_decks_never_panic() {
    let mut inputs: Vec<PathBuf> = vec![
        common::fixture("nastran/mixed.bdf"),
        common::fixture("nastran/coords.bdf"),
    ];
    inputs.extend(nastran_files_of_shared());
    let t = tmp();
    let p = t.path().join("fuzz.bdf");
    let (mut ok, mut err) = (0, 0);
    let mut rng = common::Rng(0x9E37_79B9_7F4A_7C15);
    for src in &inputs {
        let bytes = std::fs::read(src).unwrap();
        let stride = (bytes.len() / 60).max(1);
        let mut cut = 0;
        while cut <= bytes.len() {
            std::fs::write(&p, &bytes[..cut]).unwrap();
            match nastran::read(&p) {
                Ok(_) => ok += 1,
                Err(_) => err += 1,
            }
            cut += stride + (rng.next() % 7) as usize;
        }
        for _ in 0..40 {
            let mut b = bytes.clone();
            for _ in 0..1 + rng.next() % 8 {
                let i = (rng.next() % b.len() as u64) as usize;
                b[i] = match rng.next() % 4 {
                    0 => (rng.next() & 0xff) as u8,
                    1 => b'.',
                    2 => b'\n',
                    _ => b"0123456789+-*,$\t E"[(rng.next() % 17) as usize],
                };
            }
            std::fs::write(&p, &b).unwrap();
            match nastran::read(&p) {
                Ok(_) => ok += 1,
                Err(_) => err += 1,
            }
        }
    }
    eprintln!("fuzz: {ok} ok, {err} errors");
    assert!(
        ok > 0 && err > 0,
        "both outcomes expected: {ok} ok, {err} err"
    );
}

#[test]
fn a_new_shell_is_written_with_its_card_and_per_corner_thickness() {
    let t = tmp();
    let text = "BEGIN BULK\nGRID,1,,0.,0.,0.\nGRID,2,,1.,0.,0.\nGRID,3,,1.,1.,0.\nGRID,4,,0.,1.,0.\nCQUADR,1,7,1,2,3,4\nENDDATA\n";
    let p = write_text(t.path(), "in.bdf", text);
    let mut d = read(&p);
    let c = [1, 2, 3, 4].map(|l| d.model.nodes[&l]);
    let e = d.add_shell(
        ShellKind::Tria3,
        card_name("CTRIAR"),
        7,
        &[c[0], c[1], c[2]],
    );
    d.world
        .insert_one(
            e,
            orphan_remesh::model::Thickness(smallvec::smallvec![1.5, 1.5, 1.5]),
        )
        .unwrap();
    d.add_shell(ShellKind::Quad4, card_name("S4R"), 7, &c);
    let out = t.path().join("out.bdf");
    nastran::write_deck(&d, &out).unwrap();
    let written = std::fs::read_to_string(&out).unwrap();
    let back = read(&out);
    let (s, pid, _) = shell(&back, 2);
    assert_eq!((s.card.as_slice(), pid), (&b"CTRIAR"[..], 7), "{written}");
    let th = back
        .world
        .get::<&orphan_remesh::model::Thickness>(back.model.elements[&2])
        .unwrap()
        .0
        .to_vec();
    assert_eq!(th, vec![1.5, 1.5, 1.5], "{written}");
    // a card name from another format falls back to the Nastran card of its node count
    let (s3, _, _) = shell(&back, 3);
    assert_eq!(s3.card.as_slice(), &b"CQUAD4"[..], "{written}");
}
