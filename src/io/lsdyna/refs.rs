//! Keywords that name nodes (connectors, constraints, loads, output requests, non-shell
//! elements): each record becomes a node reference, resolved through the node sets at the end.

use super::num::{split, Cols};
use super::{Block, PendingRef, Reader};
use crate::error::{ReadError, Severity};
use crate::model::CardSpan;

/// How to read one keyword's records.
struct Spec {
    /// Lines per record, the title/id line included.
    lines: usize,
    /// A title / id line (`_ID`, `_TITLE`) comes first in each record.
    title: bool,
    /// Field of the record's own id (in its first data line, or in the title line when
    /// `title_id`).
    id: Option<usize>,
    /// The id sits on the title / id line (`*CONSTRAINED_SPOTWELD_ID`: `WID` alone on it).
    title_id: bool,
    /// Fields holding node ids.
    nodes: &'static [usize],
    /// Fields holding node set ids.
    sets: &'static [usize],
    /// Every field of every line is a node id (`*DATABASE_HISTORY_NODE`).
    all_nodes: bool,
    /// Every field is a node set id (`*DATABASE_HISTORY_NODE_SET`).
    all_sets: bool,
    connector: bool,
    element_like: bool,
    /// Standard fixed column width (8 for elements, 10 for most other cards).
    width: usize,
    /// Standard fixed column widths when they differ field by field (else `width` for all).
    widths: &'static [usize],
}

const fn spec(
    lines: usize,
    id: Option<usize>,
    nodes: &'static [usize],
    sets: &'static [usize],
) -> Spec {
    Spec {
        lines,
        title: false,
        id,
        title_id: false,
        nodes,
        sets,
        all_nodes: false,
        all_sets: false,
        connector: false,
        element_like: false,
        width: 10,
        widths: &[],
    }
}

fn element(lines: usize, nodes: &'static [usize], sets: &'static [usize], connector: bool) -> Spec {
    Spec {
        connector,
        element_like: true,
        width: 8,
        ..spec(lines, Some(0), nodes, sets)
    }
}

/// The spec of a keyword, `None` when it is not a node-referencing keyword this reader knows.
fn spec_of(name: &str) -> Option<Spec> {
    let opts = |base: &str| -> Option<Vec<&str>> {
        let rest = name.strip_prefix(base)?;
        if !rest.is_empty() && !rest.starts_with('_') {
            return None;
        }
        Some(rest.split('_').filter(|s| !s.is_empty()).collect())
    };
    // `_ID` options of the constraint cards: the id (`WID`, `CNSID`) is alone on a line of its
    // own before each record's data lines.
    let with_id = |mut s: Spec, id: bool| -> Spec {
        if id {
            s.lines += 1;
            s.title = true;
            s.title_id = true;
            s.id = Some(0);
        }
        s
    };
    if let Some(o) = opts("CONSTRAINED_SPOTWELD") {
        // [WID /] N1 N2 SN SS N M TF EP [/ NF TW (FILTERED_FORCE)]
        let lines = 1 + (o.contains(&"FILTERED") as usize);
        if !o.iter().all(|x| matches!(*x, "ID" | "FILTERED" | "FORCE")) {
            return None;
        }
        let mut s = with_id(spec(lines, None, &[0, 1], &[]), o.contains(&"ID"));
        s.connector = true;
        return Some(s);
    }
    if let Some(o) = opts("CONSTRAINED_GENERALIZED_WELD") {
        // [WID /] NSID CID FILTER WINDOW NPRT / TFAIL EPSF ... (one line for SPOT, FILLET, BUTT)
        if !o
            .iter()
            .all(|x| matches!(*x, "ID" | "SPOT" | "FILLET" | "BUTT"))
        {
            return None;
        }
        let mut s = with_id(spec(2, None, &[], &[0]), o.contains(&"ID"));
        s.connector = true;
        return Some(s);
    }
    if let Some(rest) = name.strip_prefix("CONSTRAINED_JOINT_") {
        // [JID HEADING /] N1 N2 N3 N4 N5 N6 RPS DAMP. Joint kinds with more cards (motors,
        // gears, ...) and the FAILURE / LOCAL options are not read (a warning).
        let o: Vec<&str> = rest.split('_').collect();
        let (kind, more) = o.split_first()?;
        if !matches!(
            *kind,
            "SPHERICAL"
                | "REVOLUTE"
                | "CYLINDRICAL"
                | "PLANAR"
                | "UNIVERSAL"
                | "TRANSLATIONAL"
                | "LOCKING"
        ) {
            return None;
        }
        let id = match more {
            [] => false,
            ["ID"] => true,
            _ => return None,
        };
        let mut s = with_id(spec(1, None, &[0, 1, 2, 3, 4, 5], &[]), id);
        s.connector = true;
        return Some(s);
    }
    if let Some(o) = opts("CONSTRAINED_NODAL_RIGID_BODY") {
        let mut lines = 1;
        let mut title = false;
        for x in &o {
            match *x {
                "SPC" => lines += 1,
                "INERTIA" => lines += 3,
                "TITLE" => title = true,
                _ => return None,
            }
        }
        let mut s = spec(lines + title as usize, Some(0), &[3], &[2]);
        s.title = title;
        s.connector = true;
        return Some(s);
    }
    let simple = |o: Vec<&str>, set_kw: bool, id_opt: bool| -> Option<Spec> {
        let title = id_opt && o.contains(&"ID");
        if !o.iter().all(|x| *x == "ID" && id_opt) {
            return None;
        }
        let mut s = if set_kw {
            spec(1 + title as usize, None, &[], &[0])
        } else {
            spec(1 + title as usize, None, &[0], &[])
        };
        s.title = title;
        Some(s)
    };
    let strip = |base: &str| -> Option<(bool, Vec<&str>)> {
        if let Some(o) = opts(&format!("{base}_NODE")) {
            return Some((false, o));
        }
        opts(&format!("{base}_SET")).map(|o| (true, o))
    };
    if let Some(o) = opts("CONSTRAINED_EXTRA_NODES_NODE") {
        return if o.is_empty() {
            Some(spec(1, Some(0), &[1], &[]))
        } else {
            None
        };
    }
    if let Some(o) = opts("CONSTRAINED_EXTRA_NODES_SET") {
        return if o.is_empty() {
            Some(spec(1, Some(0), &[], &[1]))
        } else {
            None
        };
    }
    if let Some(o) = opts("CONSTRAINED_NODE_SET") {
        return match o.as_slice() {
            [] => Some(spec(1, None, &[], &[0])),
            // CNSID / NSID DOF TF
            ["ID"] => Some(with_id(spec(1, None, &[], &[0]), true)),
            _ => None,
        };
    }
    for base in ["BOUNDARY_SPC", "BOUNDARY_PRESCRIBED_MOTION", "LOAD_NODE"] {
        if let Some((set, o)) = strip(base) {
            return simple(o, set, true);
        }
    }
    if let Some(o) = opts("LOAD_NODE_POINT") {
        return simple(o, false, true);
    }
    if name == "LOAD_NODE" {
        return Some(spec(1, None, &[0], &[]));
    }
    if let Some(o) = opts("INITIAL_VELOCITY_NODE") {
        return if o.is_empty() {
            Some(spec(1, None, &[0], &[]))
        } else {
            None
        };
    }
    if let Some(o) = opts("DATABASE_HISTORY_NODE") {
        return match o.as_slice() {
            [] => Some(Spec {
                all_nodes: true,
                ..spec(1, None, &[], &[])
            }),
            ["ID"] => Some(spec(1, None, &[0], &[])),
            ["SET"] => Some(Spec {
                all_sets: true,
                ..spec(1, None, &[], &[])
            }),
            ["SET", "ID"] => Some(spec(1, None, &[], &[0])),
            _ => None,
        };
    }
    if let Some(o) = opts("ELEMENT_BEAM") {
        let mut lines = 1;
        for x in &o {
            match *x {
                "THICKNESS" | "SCALAR" | "SCALR" | "SECTION" | "PID" | "OFFSET" | "ORIENTATION"
                | "WARPAGE" | "ELBOW" => lines += 1,
                _ => return None,
            }
        }
        return Some(element(lines, &[2, 3, 4], &[], true));
    }
    if let Some(o) = opts("ELEMENT_DISCRETE") {
        return match o.as_slice() {
            [] => Some(element(1, &[2, 3], &[], true)),
            ["LCO"] => Some(element(2, &[2, 3], &[], true)),
            _ => None,
        };
    }
    if let Some(o) = opts("ELEMENT_MASS") {
        return match o.as_slice() {
            [] => Some(element(1, &[1], &[], false)),
            ["NODE", "SET"] => Some(element(1, &[], &[1], false)),
            _ => None,
        };
    }
    if let Some(o) = opts("ELEMENT_SEATBELT") {
        return match o.as_slice() {
            // eid pid n1 n2 sbrid slen(e16) n3 n4
            [] => Some(Spec {
                widths: &[8, 8, 8, 8, 8, 16, 8, 8],
                ..element(1, &[2, 3, 6, 7], &[], false)
            }),
            ["ACCELEROMETER"] => Some(Spec {
                width: 10,
                ..element(1, &[1, 2, 3], &[], false)
            }),
            _ => None,
        };
    }
    None
}

/// Read `bl` if it is a node-referencing keyword; `Ok(false)` when it is not one.
pub(crate) fn node_refs(r: &mut Reader, bl: &Block) -> Result<bool, ReadError> {
    let name = bl.kw.name.as_str();
    if let Some(o) = name.strip_prefix("ELEMENT_SOLID") {
        if o.is_empty() || o == "_ORTHO" || o == "_DOF" {
            solids(r, bl, o)?;
            return Ok(true);
        }
        return Ok(false);
    }
    match name {
        "CONSTRAINED_INTERPOLATION" | "CONSTRAINED_LINEAR_GLOBAL" | "CONSTRAINED_LINEAR_LOCAL" => {
            headed(r, bl)?;
            return Ok(true);
        }
        _ => {}
    }
    let Some(s) = spec_of(name) else {
        return Ok(false);
    };
    let uniform = [match bl.kw.cols {
        Cols::Std => s.width,
        Cols::I10 => 10,
        Cols::Long => 20,
    }];
    let w: &[usize] = if bl.kw.cols == Cols::Std && !s.widths.is_empty() {
        s.widths
    } else {
        &uniform
    };
    let data = bl.data;
    let mut i = 0;
    while i < data.len() {
        let first = &data[i];
        let d = i + s.title as usize;
        let Some(l) = data.get(d) else { break };
        let rec = split(l.text, w);
        if rec.is_blank() && !s.title {
            i += 1; // a blank line where a record starts: skip just it
            continue;
        }
        let last = (i + s.lines - 1).min(data.len() - 1);
        i += s.lines;
        let mut p = PendingRef {
            card: name.to_string(),
            id: None,
            nodes: Vec::new(),
            sets: Vec::new(),
            connector: s.connector,
            element_like: s.element_like,
            elems: None,
            span: bl.span_of(first, &data[last]),
        };
        if let Some(k) = s.id {
            let field = if s.element_like { "eid" } else { "id" };
            p.id = if s.title_id {
                r.opt_id(split(first.text, w).get(k), first.no, name, field)?
            } else {
                r.opt_id(rec.get(k), l.no, name, field)?
            };
        }
        for &k in s.nodes {
            if let Some(n) = node_field(r, rec.get(k), l.no, name, k)? {
                p.nodes.push(n);
            }
        }
        for &k in s.sets {
            if let Some(n) = node_field(r, rec.get(k), l.no, name, k)? {
                p.sets.push(n);
            }
        }
        if s.all_nodes || s.all_sets {
            for k in 0..rec.len().min(8) {
                if let Some(n) = node_field(r, rec.get(k), l.no, name, k)? {
                    if s.all_nodes {
                        p.nodes.push(n);
                    } else {
                        p.sets.push(n);
                    }
                }
            }
        }
        r.pending.push(p);
    }
    Ok(true)
}

/// Records of a header line and the lines up to the next header:
/// - `*CONSTRAINED_INTERPOLATION`: `ICID DNID DDOF CIDD ITYP ...`, then one line per independent
///   node `INID IDOF ...` up to the keyword's end (INID a node set when ITYP = 1).
/// - `*CONSTRAINED_LINEAR_GLOBAL` / `_LOCAL`: `LCID` alone on its line, then `NID DOF ...` lines.
fn headed(r: &mut Reader, bl: &Block) -> Result<(), ReadError> {
    let name = bl.kw.name.as_str();
    let interp = name == "CONSTRAINED_INTERPOLATION";
    let w: &[usize] = &[match bl.kw.cols {
        Cols::Long => 20,
        _ => 10,
    }];
    let mut cur: Option<(PendingRef, bool)> = None;
    for l in bl.data {
        let rec = split(l.text, w);
        if rec.is_blank() {
            continue;
        }
        let header = if interp {
            cur.is_none()
        } else {
            (1..rec.len()).all(|k| rec.get(k).is_empty())
        };
        let span = CardSpan {
            file: bl.file,
            line: l.no,
            start: l.start,
            end: l.end,
        };
        if header {
            if let Some((p, _)) = cur.take() {
                r.pending.push(p);
            }
            let id = r.opt_id(rec.get(0), l.no, name, if interp { "icid" } else { "lcid" })?;
            let mut p = PendingRef {
                card: name.to_string(),
                id,
                nodes: Vec::new(),
                sets: Vec::new(),
                connector: interp,
                element_like: false,
                elems: None,
                span,
            };
            let mut set = false;
            if interp {
                if let Some(n) = node_field(r, rec.get(1), l.no, name, 1)? {
                    p.nodes.push(n);
                }
                set = r.int(rec.get(4), l.no, name, "ityp")? == 1;
            }
            cur = Some((p, set));
            continue;
        }
        let Some((p, set)) = cur.as_mut() else {
            continue;
        };
        p.span.end = l.end;
        if let Some(n) = node_field(r, rec.get(0), l.no, name, 0)? {
            if *set {
                p.sets.push(n);
            } else {
                p.nodes.push(n);
            }
        }
    }
    if let Some((p, _)) = cur {
        r.pending.push(p);
    }
    Ok(())
}

/// A node or set id field: 0/blank = none; negative values (special meanings on some cards)
/// are skipped.
fn node_field(
    r: &Reader,
    s: &[u8],
    line: u32,
    card: &str,
    k: usize,
) -> Result<Option<u64>, ReadError> {
    const FIELD: [&str; 16] = [
        "field 1", "field 2", "field 3", "field 4", "field 5", "field 6", "field 7", "field 8",
        "field 9", "field 10", "field 11", "field 12", "field 13", "field 14", "field 15",
        "field 16",
    ];
    let v = r.int(s, line, card, FIELD[k.min(15)])?;
    Ok(if v > 0 { Some(v as u64) } else { None })
}

/// `*ELEMENT_SOLID`: one line `eid pid n1..n8`, or the two-line form `eid pid` / `n1..n10`.
fn solids(r: &mut Reader, bl: &Block, opt: &str) -> Result<(), ReadError> {
    let name = bl.kw.name.as_str();
    let w: &[usize] = &[match bl.kw.cols {
        Cols::Std => 8,
        Cols::I10 => 10,
        Cols::Long => 20,
    }];
    let extra = match opt {
        "_ORTHO" => 2,
        "_DOF" => 1,
        _ => 0,
    };
    let data = bl.data;
    let mut i = 0;
    let mut warned = false;
    while i < data.len() {
        let l = &data[i];
        let rec = split(l.text, w);
        if rec.is_blank() {
            i += 1;
            continue;
        }
        let eid = r.id(rec.get(0), l.no, name, "eid")?;
        let mut nodes = Vec::new();
        let two_line = (2..10).all(|k| rec.get(k).is_empty());
        let mut last = i;
        let node_rec = if two_line {
            last += 1;
            data.get(last).map(|nl| (split(nl.text, w), nl.no))
        } else {
            Some((split(l.text, w), l.no))
        };
        if let Some((nr, no)) = node_rec {
            let (from, to) = if two_line { (0, 10) } else { (2, 10) };
            for k in from..to {
                if let Some(n) = node_field(r, nr.get(k), no, name, k)? {
                    if !nodes.contains(&n) {
                        nodes.push(n);
                    }
                }
            }
        } else if !warned {
            warned = true;
            r.b.diag(
                Severity::Warning,
                bl.span(),
                &format!("*{name}"),
                format!("element {eid}: its node line is missing"),
            );
        }
        last = (last + extra).min(data.len() - 1);
        r.pending.push(PendingRef {
            card: name.to_string(),
            id: Some(eid),
            nodes,
            sets: Vec::new(),
            connector: false,
            element_like: true,
            elems: None,
            span: bl.span_of(l, &data[last]),
        });
        i = last + 1;
    }
    Ok(())
}
