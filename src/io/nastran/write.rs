//! The Nastran writer.
//!
//! [`write_deck`] patches the deck's own text ([`crate::io::patch`]): an unchanged deck comes
//! out byte for byte; a moved node's GRID is rewritten in the field format its card used (CP
//! blank, since positions are basic; CD, PS, SEID kept); a modified shell is rewritten with its
//! other fields kept; deleted cards are dropped; new nodes and shells are inserted in the main
//! file after its last GRID / last shell card (else before `ENDDATA`, else at the end) in the
//! deck's style (a new node whose coordinates 8 characters would round is written large field,
//! `GRID*`, in a small-field deck; a new shell takes its own card when it is a Nastran 3/4-node
//! shell card, `CTRIA3`/`CTRIAR`/`CQUAD4`/`CQUADR`, else `CTRIA3`/`CQUAD4`, with its per-corner
//! thickness as T1..Tn when it has one). Reals take the most precise text that fits the field (8 or 16 characters, or
//! shortest round trip in free field). A rewritten card keeps its span's own line ending and
//! re-emits the `$` comment lines inside its span after it. A non-finite position or a shell
//! node that was deleted is a [`WriteError`] naming the node / element.
//!
//! [`export`] writes a fresh small-field bulk deck of a view's shells.

use std::path::Path;

use crate::deck::{Deck, DeckStyle, NastranField};
use crate::error::WriteError;
use crate::io::lines::lines;
use crate::io::patch::{self, Edit};
use crate::io::{append_formatted, WriteReport};
use crate::model::*;
use crate::view::SurfaceView;

use super::fields::{
    fits_exactly, format_free, format_real, starts_with_ci, strip_comment, trim, LineStyle,
};
use super::parse_card_text;

/// A field value to write.
#[derive(Clone, Debug, PartialEq)]
pub enum Val {
    Blank,
    Int(u64),
    Real(f64),
    /// Text kept verbatim from the original card.
    Text(Vec<u8>),
}

impl Val {
    fn text(&self, style: LineStyle) -> Vec<u8> {
        match self {
            Val::Blank => Vec::new(),
            Val::Int(v) => v.to_string().into_bytes(),
            Val::Real(v) => match style {
                LineStyle::Small => format_real(*v, 8).into_bytes(),
                LineStyle::Large => format_real(*v, 16).into_bytes(),
                LineStyle::Free => format_free(*v).into_bytes(),
            },
            Val::Text(t) => t.clone(),
        }
    }
    /// Length of the text that cannot be shortened (ints, verbatim text).
    fn fixed_len(&self) -> usize {
        match self {
            Val::Int(v) => v.to_string().len(),
            Val::Text(t) => t.len(),
            _ => 0,
        }
    }
}

fn field_style(f: NastranField) -> LineStyle {
    match f {
        NastranField::Small => LineStyle::Small,
        NastranField::Large => LineStyle::Large,
        NastranField::Free => LineStyle::Free,
    }
}

/// Append one card. A field too long for the style (a label above 8 digits in small field)
/// promotes the card to large, then free field.
pub fn write_card(out: &mut Vec<u8>, name: &str, vals: &[Val], mut style: LineStyle, eol: &[u8]) {
    let longest = vals.iter().map(Val::fixed_len).max().unwrap_or(0);
    if style == LineStyle::Small && longest > 8 {
        style = LineStyle::Large;
    }
    if style == LineStyle::Large && longest > 16 {
        style = LineStyle::Free;
    }
    let n = vals
        .iter()
        .rposition(|v| *v != Val::Blank)
        .map_or(0, |i| i + 1);
    let texts: Vec<Vec<u8>> = vals[..n].iter().map(|v| v.text(style)).collect();
    match style {
        LineStyle::Free => {
            out.extend_from_slice(name.as_bytes());
            for (i, t) in texts.iter().enumerate() {
                if i > 0 && i % 8 == 0 {
                    out.extend_from_slice(eol);
                    out.push(b'+');
                }
                out.push(b',');
                out.extend_from_slice(t);
            }
            out.extend_from_slice(eol);
        }
        LineStyle::Small | LineStyle::Large => {
            let (w, per) = if style == LineStyle::Small {
                (8, 8)
            } else {
                (16, 4)
            };
            let lines = n.div_ceil(per).max(1);
            for l in 0..lines {
                let start = out.len();
                if l == 0 {
                    let head = if style == LineStyle::Large {
                        format!("{name}*")
                    } else {
                        name.to_string()
                    };
                    out.extend_from_slice(format!("{head:<8}").as_bytes());
                } else if style == LineStyle::Large {
                    out.extend_from_slice(b"*       ");
                } else {
                    out.extend_from_slice(b"+       ");
                }
                for t in texts.iter().skip(l * per).take(per) {
                    for _ in t.len()..w {
                        out.push(b' ');
                    }
                    out.extend_from_slice(t);
                }
                while out.len() > start && out.last() == Some(&b' ') {
                    out.pop();
                }
                out.extend_from_slice(eol);
            }
        }
    }
}

/// The main file's line ending (`\r\n` when its first line has one).
fn eol_of(bytes: &[u8]) -> &'static [u8] {
    match memchr::memchr(b'\n', bytes) {
        Some(i) if i > 0 && bytes[i - 1] == b'\r' => b"\r\n",
        _ => b"\n",
    }
}

/// The line ending of a card's span: that of its first line, else (one unterminated line) the
/// ending of the file it is in.
fn span_eol<'a>(text: &[u8], file: &'a [u8]) -> &'a [u8] {
    match memchr::memchr(b'\n', text) {
        Some(i) if i > 0 && text[i - 1] == b'\r' => b"\r\n",
        Some(_) => b"\n",
        None => eol_of(file),
    }
}

/// Replace a card's span by `card` (written with [`span_eol`]), re-emitting the `$` comment
/// lines inside the span after it; an unterminated span (end of file) stays unterminated.
fn respan(orig: &[u8], mut card: Vec<u8>) -> Vec<u8> {
    for ln in lines(orig).skip(1) {
        if trim(ln.text).starts_with(b"$") {
            card.extend_from_slice(&orig[ln.start as usize..ln.end as usize]);
        }
    }
    if !orig.ends_with(b"\n") {
        while matches!(card.last(), Some(b'\n' | b'\r')) {
            card.pop();
        }
    }
    card
}

/// A non-finite position cannot be written (fixed fields would say `0.`).
fn finite(label: u64, p: glam::DVec3) -> Result<(), WriteError> {
    if p.is_finite() {
        Ok(())
    } else {
        Err(WriteError::Unsupported {
            format: "Nastran".into(),
            message: format!(
                "node {label} has a non-finite position {p}; fix the stage that moved it"
            ),
        })
    }
}

/// The label of node `k` (0-based, corners then mid-side nodes) of element `elem`; a deleted
/// node is an error naming both.
fn elem_node(deck: &Deck, n: hecs::Entity, elem: u64, k: usize) -> Result<u64, WriteError> {
    label_of::<NodeLabel>(deck, n, |l| l.0).ok_or_else(|| WriteError::Unsupported {
        format: "Nastran".into(),
        message: format!(
            "element {elem} uses a node that was deleted (its node {}); delete or reconnect the element first",
            k + 1
        ),
    })
}

/// GRID fields with CP = 0 rather than blank when `cp0` (a GRDSET would give blank CP its own
/// system, and positions are basic).
fn grid_vals_cp(label: u64, p: glam::DVec3, keep: [Val; 3], cp0: bool) -> Vec<Val> {
    let mut v = grid_vals(label, p, keep);
    if cp0 {
        v[1] = Val::Int(0);
    }
    v
}

/// GRID fields: ID, CP blank, X1-X3, CD, PS, SEID.
fn grid_vals(label: u64, p: glam::DVec3, keep: [Val; 3]) -> Vec<Val> {
    let [cd, ps, seid] = keep;
    vec![
        Val::Int(label),
        Val::Blank,
        Val::Real(p.x),
        Val::Real(p.y),
        Val::Real(p.z),
        cd,
        ps,
        seid,
    ]
}

/// Field layout of a shell card: (corner fields, mid-side fields).
fn shell_layout(card: &[u8]) -> (std::ops::Range<usize>, &'static [usize]) {
    match card {
        b"CTRIA3" | b"CTRIAR" => (2..5, &[]),
        b"CQUAD8" => (2..6, &[6, 7, 8, 9]),
        b"CTRIA6" => (2..5, &[5, 6, 7]),
        b"CQUAD" => (2..6, &[6, 7, 8, 9, 10]),
        _ => (2..6, &[]),
    }
}

fn label_of<T: hecs::Component + Copy>(
    deck: &Deck,
    e: hecs::Entity,
    f: impl Fn(T) -> u64,
) -> Option<u64> {
    deck.world.get::<&T>(e).ok().map(|v| f(*v))
}

/// Write the deck back, patching the original text (see the module doc).
pub fn write_deck(deck: &Deck, out: &Path) -> Result<WriteReport, WriteError> {
    let (nstyle, estyle) = match deck.style {
        DeckStyle::Nastran { nodes, elements } => (field_style(nodes), field_style(elements)),
        _ => (LineStyle::Small, LineStyle::Small),
    };
    let main = deck
        .sources
        .files
        .first()
        .map(|f| f.bytes.as_slice())
        .unwrap_or(&[]);
    let eol = eol_of(main);
    let cp0 = deck.card_counts.contains_key("GRDSET");
    let mut edits = Vec::new();

    // Moved nodes: their GRID in the card's own format.
    let mut moved: Vec<(CardSpan, u64, glam::DVec3)> = deck
        .world
        .query::<(&NodeLabel, &Position, &Source)>()
        .with::<&Modified>()
        .iter()
        .map(|(l, p, s)| (s.0, l.0, p.0))
        .collect();
    moved.sort_by_key(|m| m.0);
    for (span, label, p) in moved {
        finite(label, p)?;
        let orig = deck.sources.text(span);
        let (style, keep) = match parse_card_text(orig) {
            Some((_, st, f)) => {
                let k = |i: usize| {
                    if f.get(i).is_empty() {
                        Val::Blank
                    } else {
                        Val::Text(f.get(i).to_vec())
                    }
                };
                (st, [k(5), k(6), k(7)])
            }
            None => (nstyle, [Val::Blank, Val::Blank, Val::Blank]),
        };
        let mut text = Vec::new();
        write_card(
            &mut text,
            "GRID",
            &grid_vals_cp(label, p, keep, cp0),
            style,
            span_eol(orig, &deck.sources.files[span.file as usize].bytes),
        );
        edits.push(Edit::replace(span, respan(orig, text)));
    }

    // Modified shells: their card with the connectivity and PID replaced, other fields kept.
    let mut reshaped: Vec<(CardSpan, hecs::Entity)> = deck
        .world
        .query::<(hecs::Entity, &Source)>()
        .with::<(&Modified, &Shell)>()
        .iter()
        .map(|(e, s)| (s.0, e))
        .collect();
    reshaped.sort_by_key(|m| m.0);
    for (span, e) in reshaped {
        let orig = deck.sources.text(span);
        let Some((name, style, f)) = parse_card_text(orig) else {
            continue;
        };
        let Ok(shell) = deck.world.get::<&Shell>(e) else {
            continue;
        };
        let eid = label_of::<ElemLabel>(deck, e, |l| l.0).unwrap_or(0);
        let mut vals: Vec<Val> = (0..f.len())
            .map(|i| {
                if f.get(i).is_empty() {
                    Val::Blank
                } else {
                    Val::Text(f.get(i).to_vec())
                }
            })
            .collect();
        let (corners, mids) = shell_layout(&name);
        let need = corners.end.max(mids.iter().max().map_or(0, |m| m + 1));
        if vals.len() < need {
            vals.resize(need, Val::Blank);
        }
        if let Some(pid) = label_of::<PartId>(deck, e, |p| p.0) {
            vals[1] = Val::Int(pid);
        }
        let ncorners = corners.len();
        for (k, i) in corners.enumerate() {
            vals[i] = match shell.nodes.get(k) {
                Some(&n) => Val::Int(elem_node(deck, n, eid, k)?),
                None => Val::Blank,
            };
        }
        for (k, &i) in mids.iter().enumerate() {
            vals[i] = match shell.mid.get(k) {
                Some(&n) => Val::Int(elem_node(deck, n, eid, ncorners + k)?),
                None => Val::Blank,
            };
        }
        let mut text = Vec::new();
        write_card(
            &mut text,
            &String::from_utf8_lossy(&name),
            &vals,
            style,
            span_eol(orig, &deck.sources.files[span.file as usize].bytes),
        );
        edits.push(Edit::replace(span, respan(orig, text)));
    }

    // Cards naming remeshed elements.
    elem_ref_edits(deck, &mut edits);

    // Deleted cards.
    let mut deleted = deck.deleted.clone();
    deleted.sort();
    deleted.dedup();
    edits.extend(deleted.into_iter().map(Edit::delete));

    // Insertion points in the main file.
    let enddata = lines(main)
        .find(|l| starts_with_ci(trim(strip_comment(l.text)), b"ENDDATA"))
        .map(|l| l.start)
        .unwrap_or(main.len() as u64);
    let needs_eol = enddata == main.len() as u64 && !main.is_empty() && !main.ends_with(b"\n");
    let last_end = |spans: &mut dyn Iterator<Item = CardSpan>| {
        spans.filter(|s| s.file == 0).map(|s| s.end).max()
    };
    let after_grids = last_end(
        &mut deck
            .world
            .query::<(&NodeLabel, &Source)>()
            .iter()
            .map(|(_, s)| s.0),
    )
    .unwrap_or(enddata);
    let after_shells = last_end(
        &mut deck
            .world
            .query::<(&Shell, &Source)>()
            .iter()
            .map(|(_, s)| s.0),
    )
    .unwrap_or(after_grids);

    // New nodes.
    let mut new_nodes: Vec<(u64, glam::DVec3)> = deck
        .world
        .query::<(&NodeLabel, &Position)>()
        .without::<&Source>()
        .iter()
        .map(|(l, p)| (l.0, p.0))
        .collect();
    new_nodes.sort_by_key(|n| n.0);
    let lead = |at: u64| {
        if needs_eol && at == main.len() as u64 {
            eol.to_vec()
        } else {
            Vec::new()
        }
    };
    let mut nodes_at = None;
    if !new_nodes.is_empty() {
        nodes_at = Some(after_grids);
        let mut text = lead(after_grids);
        append_formatted(&mut text, &new_nodes, |&(l, p), text| {
            finite(l, p)?;
            // a new node (a remesh puts it on the original surface) keeps its coordinates: a
            // small-field deck gets a large-field GRID* where 8 characters would round them
            let style = if nstyle == LineStyle::Small
                && [p.x, p.y, p.z].iter().any(|&v| !fits_exactly(v, 8))
            {
                LineStyle::Large
            } else {
                nstyle
            };
            write_card(
                text,
                "GRID",
                &grid_vals_cp(l, p, [Val::Blank, Val::Blank, Val::Blank], cp0),
                style,
                eol,
            );
            Ok(())
        })?;
        edits.push(Edit::insert(0, after_grids, text));
    }

    // New shells.
    let mut new_shells: Vec<(u64, hecs::Entity)> = deck
        .world
        .query::<(hecs::Entity, &ElemLabel)>()
        .with::<&Shell>()
        .without::<&Source>()
        .iter()
        .map(|(e, l)| (l.0, e))
        .collect();
    new_shells.sort_by_key(|n| n.0);
    if !new_shells.is_empty() {
        let mut text = if nodes_at == Some(after_shells) {
            Vec::new()
        } else {
            lead(after_shells)
        };
        append_formatted(&mut text, &new_shells, |&(l, e), text| {
            let Ok(s) = deck.world.get::<&Shell>(e) else {
                return Ok(());
            };
            let pid = label_of::<PartId>(deck, e, |p| p.0).unwrap_or(0);
            let mut vals = vec![Val::Int(l), Val::Int(pid)];
            for &n in &s.nodes {
                let lab = label_of::<NodeLabel>(deck, n, |l| l.0).ok_or_else(|| {
                    WriteError::Unsupported {
                        format: "nastran".into(),
                        message: format!("new element {l} uses a node that has no label"),
                    }
                })?;
                vals.push(Val::Int(lab));
            }
            // the card the shell names when it is a 3/4-node Nastran shell card (a remesh takes
            // its template's: CTRIAR for a CQUADR part), else CTRIA3 / CQUAD4
            let card = std::str::from_utf8(&s.card).unwrap_or("");
            let name = match (s.nodes.len(), card) {
                (3, "CTRIA3" | "CTRIAR") | (4, "CQUAD4" | "CQUADR") => card,
                (3, _) => "CTRIA3",
                _ => "CQUAD4",
            };
            // per-corner thickness where the element carries one (T1..Tn after THETA, ZOFFS,
            // two blanks and TFLAG)
            if let Ok(t) = deck.world.get::<&Thickness>(e) {
                if t.0.len() == s.nodes.len() && t.0.iter().all(|x| x.is_finite()) {
                    vals.resize(10, Val::Blank);
                    vals.push(Val::Blank); // TFLAG
                    vals.extend(t.0.iter().map(|&x| Val::Real(x)));
                }
            }
            write_card(text, name, &vals, estyle, eol);
            Ok(())
        })?;
        edits.push(Edit::insert(0, after_shells, text));
    }

    patch::write_tree(deck, patch::apply(&deck.sources, edits), out)
}

/// The first data field of the element list of a card that names elements, and whether it is
/// one element per card ([`ElemRule::Each`]: `PLOAD4`'s EID) or a list to the end of the card.
fn elem_field(card: &[u8]) -> Option<usize> {
    match card {
        b"PLOAD4" => Some(1),
        b"PLOAD2" | b"SET3" => Some(2),
        b"BSURF" => Some(1),
        _ => None,
    }
}

/// [`Modified`] cards with [`ElemRefs`] (a remesh replaced elements they name): an
/// [`ElemRule::Each`] card becomes one copy per element, only the element id changed (none:
/// the card is deleted); an [`ElemRule::List`] card is rewritten with its fields before the
/// list kept and the list written out in full. Same field format and line ending as the card.
fn elem_ref_edits(deck: &Deck, edits: &mut Vec<Edit>) {
    let cards = patch::modified_elem_refs(deck);
    for (span, e) in cards {
        let Ok(r) = deck.world.get::<&ElemRefs>(e) else {
            continue;
        };
        let orig = deck.sources.text(span);
        let Some((name, style, f)) = parse_card_text(orig) else {
            continue;
        };
        let Some(at) = elem_field(&name) else {
            continue;
        };
        let eol = span_eol(orig, &deck.sources.files[span.file as usize].bytes);
        let keep = |i: usize| {
            if f.get(i).is_empty() {
                Val::Blank
            } else {
                Val::Text(f.get(i).to_vec())
            }
        };
        let name = String::from_utf8_lossy(&name).into_owned();
        let mut text = Vec::new();
        match r.rule {
            ElemRule::Each => {
                let mut vals: Vec<Val> = (0..f.len().max(at + 1)).map(keep).collect();
                for &l in &r.elements {
                    vals[at] = Val::Int(l);
                    write_card(&mut text, &name, &vals, style, eol);
                }
                if text.is_empty() {
                    edits.push(Edit::delete(span));
                    continue;
                }
            }
            ElemRule::List => {
                let mut vals: Vec<Val> = (0..at).map(keep).collect();
                vals.extend(r.elements.iter().map(|&l| Val::Int(l)));
                write_card(&mut text, &name, &vals, style, eol);
            }
            ElemRule::Fixed => continue,
        }
        edits.push(Edit::replace(span, respan(orig, text)));
    }
}

/// Export shells of a view as a new small-field bulk deck (GRID, CTRIA3/CQUAD4; property cards
/// are not written).
pub fn export(view: &SurfaceView) -> Vec<u8> {
    let mut out = Vec::with_capacity(64 + view.positions.len() * 41 + view.elems.len() * 57);
    out.extend_from_slice(b"$ written by orphan-remesh\nBEGIN BULK\n");
    let eol: &[u8] = b"\n";
    for (l, p) in view.node_labels.iter().zip(&view.positions) {
        write_card(
            &mut out,
            "GRID",
            &grid_vals(*l, *p, [Val::Blank, Val::Blank, Val::Blank]),
            LineStyle::Small,
            eol,
        );
    }
    for i in 0..view.elems.len() {
        let f = &view.elems[i];
        let mut vals = vec![Val::Int(view.elem_labels[i]), Val::Int(view.parts[i])];
        for n in f.corners() {
            vals.push(Val::Int(view.node_labels[n.idx()]));
        }
        write_card(
            &mut out,
            if f.is_tria() { "CTRIA3" } else { "CQUAD4" },
            &vals,
            LineStyle::Small,
            eol,
        );
    }
    out.extend_from_slice(b"ENDDATA\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn card(vals: &[Val], style: LineStyle) -> String {
        let mut o = Vec::new();
        write_card(&mut o, "GRID", vals, style, b"\n");
        String::from_utf8(o).unwrap()
    }

    #[test]
    fn small_field_grid_is_right_aligned_in_eight_columns() {
        let v = grid_vals(
            12,
            glam::DVec3::new(1.5, -0.25, 1234.5678),
            [Val::Blank, Val::Blank, Val::Blank],
        );
        assert_eq!(
            card(&v, LineStyle::Small),
            "GRID          12             1.5    -.251234.568\n"
        );
    }

    #[test]
    fn large_field_grid_takes_two_lines() {
        let v = grid_vals(
            12,
            glam::DVec3::new(1.5, 2.0, 3.0),
            [Val::Text(b"3".to_vec()), Val::Blank, Val::Blank],
        );
        let s = card(&v, LineStyle::Large);
        assert_eq!(s.lines().count(), 2);
        assert!(s.starts_with("GRID*                 12"));
        assert!(s
            .lines()
            .nth(1)
            .unwrap()
            .starts_with("*                     3.               3"));
    }

    #[test]
    fn a_label_too_long_for_small_field_promotes_the_card_to_large_field() {
        let v = grid_vals(
            123456789,
            glam::DVec3::ZERO,
            [Val::Blank, Val::Blank, Val::Blank],
        );
        assert!(card(&v, LineStyle::Small).starts_with("GRID*"));
    }

    #[test]
    fn free_field_writes_shortest_round_trip_numbers() {
        let v = grid_vals(
            5,
            glam::DVec3::new(0.1, 1.0 / 3.0, -2.0),
            [Val::Blank, Val::Blank, Val::Blank],
        );
        assert_eq!(
            card(&v, LineStyle::Free),
            "GRID,5,,0.1,0.3333333333333333,-2.0\n"
        );
    }
}
