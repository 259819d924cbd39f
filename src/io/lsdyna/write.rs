//! Lossless writing of LS-DYNA decks (patching the source text) and export of a view.
//!
//! - Unchanged deck: the files as read, byte for byte.
//! - [`Modified`] nodes: their line is rewritten in its own style (fixed i8 + 3×e16 + tc/rc kept
//!   verbatim; comma: shortest round-trip numbers, the fields after `z` kept; long: 20-character
//!   fields). [`Modified`] shells: their first line is rewritten, option lines kept.
//! - [`Deck::deleted`] spans are dropped.
//! - New nodes / shells (no [`Source`]) go to a new `*NODE` / `*ELEMENT_SHELL` block in the main
//!   file before its `*END` (or at its end), in the deck's style.

use std::collections::HashMap;
use std::path::Path;

use hecs::Entity;

use super::num::{fmt_int, fmt_real_fixed, shortest_real, Cols};
use super::{keyword_default, parse_keyword, strip_bom};
use crate::deck::{Deck, DeckStyle, DynaField, Format, SourceSet};
use crate::error::WriteError;
use crate::io::lines::lines;
use crate::io::patch::{self, Edit};
use crate::io::{append_formatted, WriteReport};
use crate::model::*;
use crate::view::SurfaceView;
use rayon::prelude::*;

/// Write the deck back, patching the original text.
pub fn write_deck(deck: &Deck, out: &Path) -> Result<WriteReport, WriteError> {
    if deck.format != Format::LsDyna {
        return Err(WriteError::Unsupported {
            format: "LS-DYNA".into(),
            message: format!(
                "the deck was read as {:?}; export it instead of patching it",
                deck.format
            ),
        });
    }
    let edits = edits(deck)?;
    patch::write_tree(deck, patch::apply(&deck.sources, edits), out)
}

/// Per file: the columns at its start (those of the including file at its `*INCLUDE`, as the
/// reader does) and the start offset, column layout and `*KEYWORD` default after every keyword
/// line, in order.
struct Layouts {
    files: HashMap<u32, FileLayout>,
    main_global: Cols,
}

struct FileLayout {
    start: Cols,
    kws: Vec<(u64, Cols, Cols)>,
}

impl FileLayout {
    /// The `*KEYWORD` default in effect at `offset`.
    fn global_at(&self, offset: u64) -> Cols {
        match self.kws.partition_point(|&(s, _, _)| s <= offset) {
            0 => self.start,
            k => self.kws[k - 1].2,
        }
    }
}

impl Layouts {
    fn new(src: &SourceSet) -> Layouts {
        let mut l = Layouts {
            files: HashMap::new(),
            main_global: Cols::Std,
        };
        if !src.files.is_empty() {
            let f = l.file(src, 0);
            l.main_global = f.kws.last().map_or(f.start, |k| k.2);
        }
        l
    }
    fn file(&mut self, src: &SourceSet, file: u32) -> &FileLayout {
        if !self.files.contains_key(&file) {
            // Files are numbered in reading order: the including file comes first.
            let start = match src.files.get(file as usize).and_then(|f| f.included_from) {
                Some(sp) if sp.file < file => self.file(src, sp.file).global_at(sp.start),
                _ => Cols::Std,
            };
            let bytes = src
                .files
                .get(file as usize)
                .map(|f| f.bytes.as_slice())
                .unwrap_or(&[]);
            let kws = scan_layouts(bytes, start);
            self.files.insert(file, FileLayout { start, kws });
        }
        &self.files[&file]
    }
    /// Columns in effect at `offset` of file `file`.
    fn at(&mut self, src: &SourceSet, file: u32, offset: u64) -> Cols {
        let f = self.file(src, file);
        match f.kws.partition_point(|&(s, _, _)| s <= offset) {
            0 => f.start,
            k => f.kws[k - 1].1,
        }
    }
}

/// Start offset, columns and the `*KEYWORD` default after it, of every keyword line.
fn scan_layouts(bytes: &[u8], mut global: Cols) -> Vec<(u64, Cols, Cols)> {
    let mut v = Vec::new();
    for mut l in lines(bytes) {
        if l.no == 1 {
            l.text = strip_bom(l.text);
        }
        if l.text.first() == Some(&b'*') {
            let (name, cols, opts) = parse_keyword(l.text, global);
            if name == "KEYWORD" {
                global = keyword_default(&opts, global);
            }
            v.push((l.start, cols, global));
        }
    }
    v
}

/// Split a span's text into its content and its line terminator.
fn body_and_eol(t: &[u8]) -> (&[u8], &[u8]) {
    let mut n = t.len();
    if n > 0 && t[n - 1] == b'\n' {
        n -= 1;
        if n > 0 && t[n - 1] == b'\r' {
            n -= 1;
        }
    }
    t.split_at(n)
}

/// The first line of a span (without terminator) and the rest of the span (from its terminator).
fn first_line(t: &[u8]) -> (&[u8], &[u8]) {
    match memchr::memchr(b'\n', t) {
        Some(i) => {
            let e = if i > 0 && t[i - 1] == b'\r' { i - 1 } else { i };
            (&t[..e], &t[e..])
        }
        None => (t, &[]),
    }
}

/// Integer field width of element lines.
fn int_width(c: Cols) -> usize {
    match c {
        Cols::Std => 8,
        Cols::I10 => 10,
        Cols::Long => 20,
    }
}

/// Byte offset of the `n`-th comma (1-based) in `t`.
fn nth_comma(t: &[u8], n: usize) -> Option<usize> {
    memchr::memchr_iter(b',', t).nth(n - 1)
}

/// A node line in the given style. `orig` is the original line (for tc/rc), empty for new nodes.
fn node_line(label: u64, p: glam::DVec3, comma: bool, cols: Cols, orig: &[u8], out: &mut Vec<u8>) {
    if comma {
        out.extend_from_slice(label.to_string().as_bytes());
        for v in [p.x, p.y, p.z] {
            out.push(b',');
            out.extend_from_slice(shortest_real(v).as_bytes());
        }
        if let Some(i) = nth_comma(orig, 4) {
            out.extend_from_slice(&orig[i..]);
        }
        return;
    }
    let (iw, rw) = match cols {
        Cols::Std => (8, 16),
        Cols::I10 => (10, 16),
        Cols::Long => (20, 20),
    };
    fmt_int(label as i64, iw, out);
    for v in [p.x, p.y, p.z] {
        fmt_real_fixed(v, rw, out);
    }
    let keep = iw + 3 * rw;
    if orig.len() > keep {
        out.extend_from_slice(&orig[keep..]);
    }
}

/// The layout that holds labels up to `max` in fixed columns at least as wide as `want`.
fn cols_for(want: Cols, max: u64) -> Cols {
    let need = if max >= 10_000_000_000 {
        Cols::Long
    } else if max >= 100_000_000 {
        Cols::I10
    } else {
        Cols::Std
    };
    let rank = |c: Cols| match c {
        Cols::Std => 0,
        Cols::I10 => 1,
        Cols::Long => 2,
    };
    if rank(need) > rank(want) {
        need
    } else {
        want
    }
}

fn suffix(c: Cols, global: Cols) -> &'static str {
    if c == global {
        ""
    } else {
        match c {
            Cols::Std => " -",
            Cols::I10 => " %",
            Cols::Long => " +",
        }
    }
}

fn field_cols(f: DynaField) -> (bool, Cols) {
    match f {
        DynaField::Fixed => (false, Cols::Std),
        DynaField::Comma => (true, Cols::Std),
        DynaField::Long => (false, Cols::Long),
    }
}

fn label_of(deck: &Deck, n: Entity, elem: u64) -> Result<u64, WriteError> {
    deck.world.get::<&NodeLabel>(n).map(|l| l.0).map_err(|_| WriteError::Unsupported {
        format: "LS-DYNA".into(),
        message: format!("element {elem} uses a node that was deleted; delete or reconnect the element first"),
    })
}

/// Node labels of a shell in `eid pid n1..n4 [n5..n8]` order (n4 = n3 for triangles).
fn shell_nodes(deck: &Deck, s: &Shell, eid: u64) -> Result<Vec<u64>, WriteError> {
    let mut v = Vec::with_capacity(8);
    for &n in &s.nodes {
        v.push(label_of(deck, n, eid)?);
    }
    if v.len() == 3 {
        v.push(v[2]);
    }
    if !s.mid.is_empty() {
        for &n in &s.mid {
            v.push(label_of(deck, n, eid)?);
        }
    }
    Ok(v)
}

fn shell_line(eid: u64, pid: u64, nodes: &[u64], comma: bool, cols: Cols, out: &mut Vec<u8>) {
    if comma {
        out.extend_from_slice(format!("{eid},{pid}").as_bytes());
        for n in nodes {
            out.extend_from_slice(format!(",{n}").as_bytes());
        }
        return;
    }
    let w = int_width(cols);
    fmt_int(eid as i64, w, out);
    fmt_int(pid as i64, w, out);
    for &n in nodes {
        fmt_int(n as i64, w, out);
    }
}

/// A node position must be finite to be written.
fn finite(label: u64, p: glam::DVec3) -> Result<(), WriteError> {
    if p.is_finite() {
        Ok(())
    } else {
        Err(WriteError::Unsupported {
            format: "LS-DYNA".into(),
            message: format!(
                "node {label} has a non-finite position {p}; fix the stage that moved it"
            ),
        })
    }
}

/// eid, pid, node labels, thicknesses.
type NewShell = (u64, u64, Vec<u64>, Option<Vec<f64>>);

fn edits(deck: &Deck) -> Result<Vec<Edit>, WriteError> {
    let src = &deck.sources;
    let mut lay = Layouts::new(src);
    let mut edits: Vec<Edit> = deck.deleted.iter().map(|&s| Edit::delete(s)).collect();

    // Modified nodes.
    for (l, p, s, _) in deck
        .world
        .query::<(&NodeLabel, &Position, &Source, &Modified)>()
        .iter()
    {
        finite(l.0, p.0)?;
        let (body, eol) = body_and_eol(src.text(s.0));
        let comma = memchr::memchr(b',', body).is_some();
        let cols = lay.at(src, s.0.file, s.0.start);
        let mut t = Vec::with_capacity(body.len() + 8);
        node_line(l.0, p.0, comma, cols, body, &mut t);
        t.extend_from_slice(eol);
        edits.push(Edit::replace(s.0, t));
    }
    // Modified shells: first line rewritten, option lines kept.
    for (l, sh, pid, s, _) in deck
        .world
        .query::<(&ElemLabel, &Shell, &PartId, &Source, &Modified)>()
        .iter()
    {
        let (first, rest) = first_line(src.text(s.0));
        let comma = memchr::memchr(b',', first).is_some();
        let cols = lay.at(src, s.0.file, s.0.start);
        let nodes = shell_nodes(deck, sh, l.0)?;
        let mut t = Vec::with_capacity(first.len() + rest.len() + 8);
        shell_line(l.0, pid.0, &nodes, comma, cols, &mut t);
        t.extend_from_slice(rest);
        edits.push(Edit::replace(s.0, t));
    }

    elem_ref_edits(deck, &mut lay, &mut edits);

    // New cards.
    let main = src.files.first().map(|f| f.bytes.as_slice()).unwrap_or(&[]);
    let eol: &[u8] = match memchr::memchr(b'\n', main) {
        Some(i) if i > 0 && main[i - 1] == b'\r' => b"\r\n",
        _ => b"\n",
    };
    let (nstyle, estyle) = match deck.style {
        DeckStyle::LsDyna { nodes, elements } => (nodes, elements),
        _ => (DynaField::Fixed, DynaField::Fixed),
    };
    let global = lay.main_global;
    let mut text = Vec::new();

    let mut new_nodes: Vec<(u64, glam::DVec3)> = deck
        .world
        .query::<hecs::Without<(&NodeLabel, &Position), &Source>>()
        .iter()
        .map(|(l, p)| (l.0, p.0))
        .collect();
    new_nodes.sort_unstable_by_key(|n| n.0);
    if !new_nodes.is_empty() {
        let (comma, want) = field_cols(nstyle);
        let cols = if comma {
            global
        } else {
            cols_for(want, new_nodes.last().map(|n| n.0).unwrap_or(0))
        };
        text.extend_from_slice(
            format!("*NODE{}", if comma { "" } else { suffix(cols, global) }).as_bytes(),
        );
        text.extend_from_slice(eol);
        append_formatted(&mut text, &new_nodes, |&(l, p), t| {
            finite(l, p)?;
            node_line(l, p, comma, cols, &[], t);
            t.extend_from_slice(eol);
            Ok(())
        })?;
    }

    // (entity, label) in query order; the cards are read in parallel and the first error in
    // that order is returned
    let ents: Vec<(Entity, u64)> = deck
        .world
        .query::<hecs::Without<(Entity, &ElemLabel), &Source>>()
        .with::<&Shell>()
        .iter()
        .map(|(e, l)| (e, l.0))
        .collect();
    let read: Vec<Result<NewShell, WriteError>> =
        ents.par_iter()
            .map(|&(e, l)| {
                let sh = deck
                    .world
                    .get::<&Shell>(e)
                    .map_err(|_| WriteError::Unsupported {
                        format: "LS-DYNA".into(),
                        message: format!("new element {l} has no shell connectivity"),
                    })?;
                let pid = deck.world.get::<&PartId>(e).map(|p| p.0).map_err(|_| {
                    WriteError::Unsupported {
                        format: "LS-DYNA".into(),
                        message: format!("new element {l} has no part id; give it a PartId"),
                    }
                })?;
                if pid == 0 {
                    return Err(WriteError::Unsupported {
                        format: "LS-DYNA".into(),
                        message: format!(
                            "new element {l} has part id 0; LS-DYNA part ids are positive"
                        ),
                    });
                }
                let t = deck.world.get::<&Thickness>(e).ok().map(|t| t.0.to_vec());
                Ok((l, pid, shell_nodes(deck, &sh, l)?, t))
            })
            .collect();
    let mut new_shells = read
        .into_iter()
        .collect::<Result<Vec<NewShell>, WriteError>>()?;
    new_shells.sort_unstable_by_key(|s| s.0);
    if !new_shells.is_empty() {
        let (comma, want) = field_cols(estyle);
        let max = new_shells
            .iter()
            .map(|s| s.0.max(s.1).max(s.2.iter().copied().max().unwrap_or(0)))
            .max()
            .unwrap_or(0);
        let cols = if comma { global } else { cols_for(want, max) };
        for thick in [false, true] {
            let rows: Vec<_> = new_shells
                .iter()
                .filter(|s| s.3.is_some() == thick)
                .collect();
            if rows.is_empty() {
                continue;
            }
            let kw = if thick {
                "*ELEMENT_SHELL_THICKNESS"
            } else {
                "*ELEMENT_SHELL"
            };
            text.extend_from_slice(
                format!("{kw}{}", if comma { "" } else { suffix(cols, global) }).as_bytes(),
            );
            text.extend_from_slice(eol);
            append_formatted(&mut text, &rows, |&(eid, pid, nodes, t), text| {
                shell_line(*eid, *pid, nodes, comma, cols, text);
                text.extend_from_slice(eol);
                let Some(t) = t else {
                    return Ok(());
                };
                let lines_needed = if nodes.len() > 4 { 2 } else { 1 };
                for li in 0..lines_needed {
                    for k in 0..4 {
                        let v = t.get(li * 4 + k).copied().unwrap_or(0.0);
                        if comma {
                            if k > 0 {
                                text.push(b',');
                            }
                            text.extend_from_slice(shortest_real(v).as_bytes());
                        } else {
                            fmt_real_fixed(v, if cols == Cols::Long { 20 } else { 16 }, text);
                        }
                    }
                    text.extend_from_slice(eol);
                }
                Ok(())
            })?;
        }
    }
    if !text.is_empty() {
        let at = end_keyword_offset(main);
        let mut ins = Vec::new();
        if at == main.len() as u64 && !main.is_empty() && main.last() != Some(&b'\n') {
            ins.extend_from_slice(eol);
        }
        ins.extend_from_slice(&text);
        edits.push(Edit::insert(0, at, ins));
    }
    Ok(tidy(edits))
}

/// [`Modified`] cards with [`ElemRefs`] (a remesh replaced elements they name):
/// - a `*LOAD_SHELL_ELEMENT` line ([`ElemRule::Each`]) becomes one copy per element with its
///   `eid` field replaced (none: the line is deleted);
/// - a `*SET_SHELL(_LIST)(_GENERATE(_INCREMENT))(_TITLE)` or `*DATABASE_HISTORY_SHELL` block
///   ([`ElemRule::List`]) keeps its keyword line (`_GENERATE(_INCREMENT)` dropped: the members are written
///   out), its comment lines before the members and its title / `sid` lines, then lists the
///   members 8 a line in the block's own columns (commas when its member lines had them).
///   Comment lines among the old member lines are not kept.
fn elem_ref_edits(deck: &Deck, lay: &mut Layouts, edits: &mut Vec<Edit>) {
    let src = &deck.sources;
    let cards = patch::modified_elem_refs(deck);
    for (span, e) in cards {
        let (Ok(r), Ok(card)) = (
            deck.world.get::<&ElemRefs>(e),
            deck.world.get::<&NodeRefs>(e),
        ) else {
            continue;
        };
        let cols = lay.at(src, span.file, span.start);
        let width = if cols == Cols::Long { 20 } else { 10 };
        let orig = src.text(span);
        let mut t = Vec::with_capacity(orig.len() + 16);
        match r.rule {
            ElemRule::Each => {
                let (body, eol) = body_and_eol(orig);
                let comma = memchr::memchr(b',', body).is_some();
                let rest: &[u8] = if comma {
                    &body[memchr::memchr(b',', body).unwrap_or(body.len())..]
                } else {
                    &body[width.min(body.len())..]
                };
                for &l in &r.elements {
                    if comma {
                        t.extend_from_slice(l.to_string().as_bytes());
                    } else {
                        fmt_int(l as i64, width, &mut t);
                    }
                    t.extend_from_slice(rest);
                    t.extend_from_slice(if eol.is_empty() { b"\n" } else { eol });
                }
                if t.is_empty() {
                    edits.push(Edit::delete(span));
                    continue;
                }
                if eol.is_empty() {
                    while matches!(t.last(), Some(b'\n' | b'\r')) {
                        t.pop();
                    }
                }
            }
            ElemRule::List => {
                // header data lines before the members: title (`_TITLE`) and `sid` of a set
                let name = card.card.as_str();
                let head = if name.starts_with("SET_") {
                    1 + usize::from(name.ends_with("_TITLE"))
                } else {
                    0
                };
                let mut eol: &[u8] = b"\n";
                // the member lines' style: commas when the first of them has one
                let mut comma = None;
                let mut seen = 0usize;
                for (k, l) in lines(orig).enumerate() {
                    let line = &orig[l.start as usize..l.end as usize];
                    if k == 0 {
                        let (_, e) = body_and_eol(line);
                        if !e.is_empty() {
                            eol = if e == b"\r\n" { b"\r\n" } else { b"\n" };
                        }
                        // the keyword line, without `_GENERATE(_INCREMENT)`
                        let find = |p: &[u8]| {
                            l.text
                                .windows(p.len())
                                .position(|w| w.eq_ignore_ascii_case(p))
                                .map(|i| (i, p.len()))
                        };
                        match find(b"_GENERATE_INCREMENT").or_else(|| find(b"_GENERATE")) {
                            Some((i, n)) => {
                                t.extend_from_slice(&l.text[..i]);
                                t.extend_from_slice(&l.text[i + n..]);
                            }
                            None => t.extend_from_slice(l.text),
                        }
                        t.extend_from_slice(eol);
                    } else if comma.is_some() {
                        // an old member line (or a comment among them): replaced
                    } else if l.text.first() == Some(&b'$') || seen < head {
                        seen += usize::from(l.text.first() != Some(&b'$'));
                        t.extend_from_slice(line);
                    } else {
                        comma = Some(memchr::memchr(b',', l.text).is_some());
                    }
                }
                let comma = comma.unwrap_or(false);
                for row in r.elements.chunks(8) {
                    for (k, &l) in row.iter().enumerate() {
                        if comma {
                            if k > 0 {
                                t.push(b',');
                            }
                            t.extend_from_slice(l.to_string().as_bytes());
                        } else {
                            fmt_int(l as i64, width, &mut t);
                        }
                    }
                    t.extend_from_slice(eol);
                }
            }
            ElemRule::Fixed => continue,
        }
        edits.push(Edit::replace(span, t));
    }
}

/// Offset of the main file's `*END` line (where reading stopped), or its length.
fn end_keyword_offset(main: &[u8]) -> u64 {
    for mut l in lines(main) {
        if l.no == 1 {
            l.text = strip_bom(l.text);
        }
        if l.text.first() == Some(&b'*') {
            let (name, _, _) = parse_keyword(l.text, Cols::Std);
            if name == "END" {
                return l.start;
            }
        }
    }
    main.len() as u64
}

/// Sort edits and drop the ones that overlap an earlier one (a replaced card inside deleted
/// text; the same span deleted twice).
fn tidy(mut edits: Vec<Edit>) -> Vec<Edit> {
    edits.sort_by_key(|a| (a.file, a.start, a.end));
    let mut out: Vec<Edit> = Vec::with_capacity(edits.len());
    let mut reach: Option<(u32, u64)> = None;
    for e in edits {
        if let Some((f, end)) = reach {
            if f == e.file && e.start < end && e.start != e.end {
                if e.end > end && e.text.is_empty() {
                    out.push(Edit {
                        start: end,
                        ..e.clone()
                    });
                    reach = Some((f, e.end));
                }
                continue;
            }
        }
        if e.start != e.end {
            let r = reach
                .filter(|r| r.0 == e.file)
                .map(|r| r.1)
                .unwrap_or(0)
                .max(e.end);
            reach = Some((e.file, r));
        }
        out.push(e);
    }
    out
}

/// A fresh keyword file of the view's shells (fixed columns; labels and part ids of the view,
/// part id 0 written as 1). `*PART` cards are not written.
pub fn export(view: &SurfaceView) -> Vec<u8> {
    let mut t = Vec::with_capacity(64 + view.positions.len() * 73 + view.elems.len() * 81);
    t.extend_from_slice(b"*KEYWORD\n$ written by orphan-remesh\n");
    let maxn = view.node_labels.iter().copied().max().unwrap_or(0);
    let nc = cols_for(Cols::Std, maxn);
    t.extend_from_slice(format!("*NODE{}\n", suffix(nc, Cols::Std)).as_bytes());
    for (l, p) in view.node_labels.iter().zip(&view.positions) {
        node_line(*l, *p, false, nc, &[], &mut t);
        t.push(b'\n');
    }
    let maxe = view
        .elem_labels
        .iter()
        .chain(&view.parts)
        .copied()
        .max()
        .unwrap_or(0)
        .max(maxn);
    let ec = cols_for(Cols::Std, maxe);
    t.extend_from_slice(format!("*ELEMENT_SHELL{}\n", suffix(ec, Cols::Std)).as_bytes());
    for (i, f) in view.elems.iter().enumerate() {
        let c = f.corners();
        let mut nodes: Vec<u64> = c.iter().map(|n| view.node_labels[n.idx()]).collect();
        if nodes.len() == 3 {
            nodes.push(nodes[2]);
        }
        let pid = view.parts[i].max(1);
        shell_line(view.elem_labels[i], pid, &nodes, false, ec, &mut t);
        t.push(b'\n');
    }
    t.extend_from_slice(b"*END\n");
    t
}
