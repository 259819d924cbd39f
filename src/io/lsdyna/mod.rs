//! LS-DYNA keyword decks: reader, lossless writer and exporter.
//!
//! # What the reader understands
//! - Keywords in any case; `$` comment lines (incl. `$#` headers); blank lines are data lines.
//!   A data line holding a comma is free format, else fixed columns. `*KEYWORD LONG=Y` selects
//!   long 20-character fields, `LONG=S` ("read small keyword, write long structured") and `LONG=N`
//!   the standard ones, `I10=Y` 10-character integer fields; a keyword's `+` suffix selects long
//!   fields, `-` the standard ones and `%` the I10 ones, for that keyword only.
//! - A quad repeating a corner other than `n4 = n3` is read as a triangle of its distinct corners
//!   (Info once); fewer than 3 distinct corners is an error.
//! - `*NODE`; `*ELEMENT_SHELL` with the options `_THICKNESS`, `_BETA`, `_MCID`, `_OFFSET`,
//!   `_DOF`, `_COMPOSITE(_LONG)`, `_SHL4_TO_SHL8` (a quad with `n4 = n3` or `n4 = 0` is a
//!   triangle; nonzero `n5..n8` are mid-side nodes). Element thicknesses that are all zero mean
//!   "use the section" (LS-DYNA's rule) and give no [`crate::model::Thickness`].
//! - `*PART` (options `_INERTIA`, `_CONTACT`, `_PRINT`, `_REPOSITION`, `_ATTACHMENT_NODES`),
//!   `*PART_COMPOSITE`; `*SECTION_SHELL(_TITLE)` gives the part thickness (t1; the ply sum for
//!   composites).
//! - `*PARAMETER` (`R`/`I`/`C` type prefixes) and `*PARAMETER_EXPRESSION`, with `&name` (and
//!   `-&name`) in numeric fields.
//! - Node sets (`*SET_NODE`, `_LIST`, `_LIST_GENERATE(_INCREMENT)`, `_ADD`, `_TITLE`) and the cards that
//!   name nodes (see `refs.rs`). A set's members are referenced once, by the set; a card naming
//!   a set keeps only the nodes it names itself (the set ids are checked at the end). All sets
//!   together may hold at most [`MAX_SET_MEMBERS`] members.
//! - Cards that name shells ([`ElemRefs`]): `*SET_SHELL` (`_LIST`, `_LIST_GENERATE(_INCREMENT)`,
//!   `_TITLE`) and `*DATABASE_HISTORY_SHELL` as lists, `*LOAD_SHELL_ELEMENT` one line per
//!   element; a remesh rewrites them (see the writer). `*SET_SHELL_ADD` / `_GENERAL` /
//!   `_INTERSECT` name no element ids and are kept as written.
//! - `*INCLUDE` (relative to the including file, then the `*INCLUDE_PATH(_RELATIVE)` folders),
//!   `*END` (stops reading that file).
//!
//! Every other keyword is kept verbatim, counted and reported once (Info; Warning for
//! element-like and `*CONSTRAINED_*` keywords, whose nodes are then not known to be referenced).

mod num;
mod refs;
mod write;

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use smallvec::SmallVec;

use crate::deck::{Deck, DeckBuilder, DeckStyle, DynaField, Format, SourceFile};
use crate::error::{Location, ReadError, Severity};
use crate::io::lines::{lines, Line};
use crate::model::*;

pub use num::Cols;
use num::{parse_int, parse_real, split, trim, Param, Rec};
pub use write::{export, write_deck};

const NID: [&str; 8] = [
    "nid1", "nid2", "nid3", "nid4", "nid5", "nid6", "nid7", "nid8",
];
const DSID: [&str; 8] = [
    "dsid1", "dsid2", "dsid3", "dsid4", "dsid5", "dsid6", "dsid7", "dsid8",
];
const EID: [&str; 8] = [
    "eid1", "eid2", "eid3", "eid4", "eid5", "eid6", "eid7", "eid8",
];
const BEG: [&str; 4] = ["b1beg", "b2beg", "b3beg", "b4beg"];
const END: [&str; 4] = ["b1end", "b2end", "b3end", "b4end"];

/// Deepest `*INCLUDE` nesting followed.
pub const MAX_INCLUDE_DEPTH: usize = 64;
/// Largest node range a `*SET_NODE_LIST_GENERATE` card may expand to.
pub const MAX_GENERATED_RANGE: u64 = 20_000_000;
/// Most node set members (listed and generated, all `*SET_NODE` cards together) one deck may hold.
pub const MAX_SET_MEMBERS: u64 = 50_000_000;

/// Read an LS-DYNA keyword deck and its `*INCLUDE` tree.
pub fn read(path: &Path) -> Result<Deck, ReadError> {
    let main_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut r = Reader {
        main_dir,
        global: Cols::Std,
        set_budget: MAX_SET_MEMBERS,
        ..Default::default()
    };
    r.read_file(path, None, None)?;
    r.finish()
}

/// A keyword line, parsed.
#[derive(Clone, Debug)]
pub(crate) struct Kw {
    /// Upper-case name without `*` and without the `+`/`-`/`%` suffix.
    pub name: String,
    /// Column layout of its data lines.
    pub cols: Cols,
    pub line_no: u32,
    pub start: u64,
}

/// A first line without its UTF-8 byte order mark.
pub(crate) fn strip_bom(t: &[u8]) -> &[u8] {
    t.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(t)
}

/// Parse a keyword line (`*NAME[+|-|%] [options]`); `global` is the `*KEYWORD` default.
pub(crate) fn parse_keyword(text: &[u8], global: Cols) -> (String, Cols, Vec<String>) {
    let body = text.get(1..).unwrap_or(&[]);
    let mut toks = body
        .split(|c| *c == b' ' || *c == b'\t' || *c == b',')
        .filter(|t| !t.is_empty());
    let first = toks.next().unwrap_or(&[]);
    let mut name: Vec<u8> = first.iter().map(|c| c.to_ascii_uppercase()).collect();
    let mut cols = global;
    let mut rest = Vec::new();
    let suffix = |c: u8| match c {
        b'+' => Some(Cols::Long),
        b'-' => Some(Cols::Std),
        b'%' => Some(Cols::I10),
        _ => None,
    };
    if let Some(&c) = name.last() {
        if let Some(s) = suffix(c) {
            cols = s;
            name.pop();
        }
    }
    for t in toks {
        if t[0] == b'$' {
            break; // a trailing comment
        }
        if t.len() == 1 {
            if let Some(s) = suffix(t[0]) {
                cols = s;
                continue;
            }
        }
        rest.push(String::from_utf8_lossy(t).to_ascii_uppercase());
    }
    (String::from_utf8_lossy(&name).into_owned(), cols, rest)
}

/// The `*KEYWORD` default columns from its options.
pub(crate) fn keyword_default(opts: &[String], cur: Cols) -> Cols {
    let mut c = cur;
    for o in opts {
        match o.as_str() {
            "LONG=Y" => c = Cols::Long,
            "LONG=S" | "LONG=N" => c = Cols::Std,
            "I10=Y" => c = Cols::I10,
            _ => {}
        }
    }
    c
}

/// The member layout of a `*SET_NODE` / `*SET_SHELL` keyword from its options (`_TITLE`
/// removed): `Some(None)` 8 ids a line (`LIST` or none), `Some(Some(2))` `begin end` ranges
/// (`LIST_GENERATE`), `Some(Some(3))` with an increment (`LIST_GENERATE_INCREMENT`); `None` for
/// other kinds.
fn set_layout(opts: &[&str]) -> Option<Option<usize>> {
    match opts {
        [] | ["LIST"] => Some(None),
        ["LIST", "GENERATE"] => Some(Some(2)),
        ["LIST", "GENERATE", "INCREMENT"] => Some(Some(3)),
        _ => None,
    }
}

/// Where an unresolved node reference comes from.
pub(crate) struct PendingRef {
    pub card: String,
    pub id: Option<u64>,
    pub nodes: Vec<u64>,
    pub sets: Vec<u64>,
    pub connector: bool,
    pub element_like: bool,
    pub span: CardSpan,
    /// Element labels the card names.
    pub elems: Option<crate::model::ElemRefs>,
}

impl PendingRef {
    /// A card that names shells only (a shell set, a load on shells, an output request).
    fn of_elements(
        card: &str,
        id: Option<u64>,
        span: CardSpan,
        elements: Vec<u64>,
        rule: ElemRule,
    ) -> PendingRef {
        PendingRef {
            card: card.to_string(),
            id,
            nodes: Vec::new(),
            sets: Vec::new(),
            connector: false,
            element_like: false,
            span,
            elems: Some(ElemRefs { elements, rule }),
        }
    }
}

struct PendingPart {
    part: RawPart,
    secid: Option<u64>,
}

/// Reading state over the whole include tree.
#[derive(Default)]
pub(crate) struct Reader {
    pub b: DeckBuilder,
    /// `*PARAMETER` values by lower-case name.
    params: HashMap<String, Param>,
    /// Columns from the last `*KEYWORD` (`LONG=`, `I10=`) of the file being read or, before
    /// its first one, of the file including it at the `*INCLUDE`.
    global: Cols,
    /// Node sets by id (the first definition wins). Their members are recorded once, in the
    /// set's own reference; cards naming a set do not copy them.
    /// Value: the set's span and the index of its own reference in `pending`.
    sets: HashMap<u64, (CardSpan, usize)>,
    /// Node set members read so far (all sets) and the most allowed.
    set_members: u64,
    set_budget: u64,
    /// Node references waiting for the sets.
    pub pending: Vec<PendingRef>,
    /// `*SECTION_SHELL` t1 by section id.
    sections: HashMap<u64, f64>,
    /// Parts waiting for their section's thickness.
    parts: Vec<PendingPart>,
    /// Keys of the findings reported once.
    reported: HashSet<String>,
    /// Node / shell line counts per style: fixed, comma, long.
    node_style: [u64; 3],
    elem_style: [u64; 3],
    /// `*INCLUDE_PATH(_RELATIVE)` folders, in order.
    include_dirs: Vec<PathBuf>,
    /// Canonical paths of the files being read (include cycle check).
    stack: Vec<PathBuf>,
    /// Folder of the main file.
    main_dir: PathBuf,
    /// `*SET_NODE_ADD` sets: id, the sets it adds, its span, its reference's index in `pending`.
    set_adds: Vec<(u64, Vec<u64>, CardSpan, usize)>,
    /// Where the first include that is not followed (`*INCLUDE_TRANSFORM`...) is.
    skipped_include: Option<String>,
    /// Path of the file being read (for error locations).
    path: PathBuf,
}

/// One block: a keyword and its data lines (comments dropped).
pub(crate) struct Block<'a, 'k> {
    pub kw: &'k Kw,
    pub file: u32,
    pub data: &'a [Line<'a>],
    /// Offset one past the block's last data line (or its keyword line).
    pub end: u64,
}

impl Block<'_, '_> {
    pub fn span_of(&self, first: &Line, last: &Line) -> CardSpan {
        CardSpan {
            file: self.file,
            line: first.no,
            start: first.start,
            end: last.end,
        }
    }
    /// The whole block, keyword line included.
    pub fn span(&self) -> CardSpan {
        CardSpan {
            file: self.file,
            line: self.kw.line_no,
            start: self.kw.start,
            end: self.end,
        }
    }
}

fn style_index(rec: &Rec, cols: Cols) -> usize {
    if rec.comma {
        1
    } else if cols == Cols::Long {
        2
    } else {
        0
    }
}

/// `R name value R name value ...` or `Rname value ...` split on blanks; the name slice keeps
/// its type letter (`R name` is one slice of the line).
fn blank_separated_pairs(t: &[u8]) -> Option<Vec<(&[u8], &[u8])>> {
    let off = |x: &[u8]| x.as_ptr() as usize - t.as_ptr() as usize;
    let toks: Vec<&[u8]> = t
        .split(|c| *c == b' ' || *c == b'\t')
        .filter(|x| !x.is_empty())
        .collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < toks.len() {
        let letter =
            toks[i].len() == 1 && matches!(toks[i][0].to_ascii_uppercase(), b'R' | b'I' | b'C');
        if letter && i + 2 < toks.len() {
            let (s, e) = (off(toks[i]), off(toks[i + 1]) + toks[i + 1].len());
            out.push((&t[s..e], toks[i + 2]));
            i += 3;
        } else if i + 1 < toks.len() {
            out.push((toks[i], toks[i + 1]));
            i += 2;
        } else {
            return None;
        }
    }
    Some(out)
}

fn found(s: &[u8]) -> String {
    let mut t = String::from_utf8_lossy(s).into_owned();
    if t.len() > 60 {
        let mut cut = 60;
        while !t.is_char_boundary(cut) {
            cut -= 1;
        }
        t.truncate(cut);
        t.push('…');
    }
    t
}

impl Reader {
    fn loc(&self, line: u32, card: &str) -> Location {
        Location {
            file: self.path.clone(),
            line,
            card: format!("*{card}"),
        }
    }

    pub(crate) fn err_field(
        &self,
        line: u32,
        card: &str,
        field: &str,
        expected: &str,
        s: &[u8],
    ) -> ReadError {
        ReadError::Field {
            at: self.loc(line, card),
            field: field.into(),
            expected: expected.into(),
            found: found(s),
        }
    }

    pub(crate) fn err_card(&self, line: u32, card: &str, message: String) -> ReadError {
        ReadError::Card {
            at: self.loc(line, card),
            message,
        }
    }

    fn param(&self, s: &[u8]) -> Option<(f64, bool)> {
        let (neg, name) = match s {
            [b'-', b'&', r @ ..] => (true, r),
            [b'&', r @ ..] => (false, r),
            _ => return None,
        };
        let key = String::from_utf8_lossy(trim(name)).to_ascii_lowercase();
        let v = self.params.get(&key).and_then(Param::num);
        Some(match v {
            Some(v) => (if neg { -v } else { v }, true),
            None => (f64::NAN, false),
        })
    }

    /// A real field (blank = 0).
    pub(crate) fn real(
        &self,
        s: &[u8],
        line: u32,
        card: &str,
        field: &str,
    ) -> Result<f64, ReadError> {
        if s.is_empty() {
            return Ok(0.0);
        }
        let v = if let Some((v, ok)) = self.param(s) {
            if !ok {
                return Err(self.err_field(line, card, field, "a defined numeric *PARAMETER", s));
            }
            v
        } else {
            match parse_real(s) {
                Some(v) => v,
                None => return Err(self.err_field(line, card, field, "a real number", s)),
            }
        };
        if !v.is_finite() {
            return Err(ReadError::NonFinite {
                at: self.loc(line, card),
                field: field.into(),
                value: found(s),
            });
        }
        Ok(v)
    }

    /// An integer field (blank = 0); integral reals (`1.`, `1.0e3`) are accepted.
    pub(crate) fn int(
        &self,
        s: &[u8],
        line: u32,
        card: &str,
        field: &str,
    ) -> Result<i64, ReadError> {
        if s.is_empty() {
            return Ok(0);
        }
        if let Some(v) = parse_int(s) {
            return Ok(v);
        }
        let v = if let Some((v, ok)) = self.param(s) {
            if !ok {
                return Err(self.err_field(line, card, field, "a defined numeric *PARAMETER", s));
            }
            v
        } else {
            parse_real(s).unwrap_or(f64::NAN)
        };
        if v.is_finite() && v.fract() == 0.0 && v.abs() < 9.0e15 {
            return Ok(v as i64);
        }
        Err(self.err_field(line, card, field, "an integer", s))
    }

    /// A positive id field.
    pub(crate) fn id(
        &self,
        s: &[u8],
        line: u32,
        card: &str,
        field: &str,
    ) -> Result<u64, ReadError> {
        let v = self.int(s, line, card, field)?;
        if v <= 0 {
            return Err(self.err_field(line, card, field, "a positive integer id", s));
        }
        Ok(v as u64)
    }

    /// An optional id field: blank or 0 = none; negative is an error.
    pub(crate) fn opt_id(
        &self,
        s: &[u8],
        line: u32,
        card: &str,
        field: &str,
    ) -> Result<Option<u64>, ReadError> {
        let v = self.int(s, line, card, field)?;
        if v < 0 {
            return Err(self.err_field(line, card, field, "a node id (0 or positive)", s));
        }
        Ok(if v == 0 { None } else { Some(v as u64) })
    }

    /// Report a keyword once.
    pub(crate) fn report_once(
        &mut self,
        sev: Severity,
        span: CardSpan,
        name: &str,
        msg: impl Into<String>,
    ) {
        // Look up before allocating: this runs for every block of a repeated keyword.
        if !self.reported.contains(name) {
            self.reported.insert(name.to_string());
            self.b.diag(sev, span, &format!("*{name}"), msg);
        }
    }

    /// Report a finding once per `key` (on keyword `name`); `msg` is built only the first time
    /// (this runs per record).
    fn report_once_as(
        &mut self,
        key: &str,
        sev: Severity,
        span: CardSpan,
        name: &str,
        msg: impl FnOnce() -> String,
    ) {
        if !self.reported.contains(key) {
            self.reported.insert(key.to_string());
            self.b.diag(sev, span, &format!("*{name}"), msg());
        }
    }

    fn read_file(
        &mut self,
        path: &Path,
        include_name: Option<PathBuf>,
        included_from: Option<CardSpan>,
    ) -> Result<(), ReadError> {
        let bytes = crate::io::read_bytes(path)?;
        let canon = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
        let fi = self.b.add_file(SourceFile {
            path: path.to_path_buf(),
            include_name,
            included_from,
            bytes: Vec::new(),
        });
        self.stack.push(canon);
        let saved = std::mem::replace(&mut self.path, path.to_path_buf());
        // An included file starts with the including file's `*KEYWORD` columns; its own
        // `*KEYWORD` lasts to its end (the writer follows the same rule).
        let global = self.global;
        let r = self.scan(fi, &bytes);
        self.global = global;
        self.path = saved;
        self.stack.pop();
        self.b.sources.files[fi as usize].bytes = bytes;
        r
    }

    fn scan(&mut self, fi: u32, bytes: &[u8]) -> Result<(), ReadError> {
        let mut cur: Option<Kw> = None;
        let mut data: Vec<Line> = Vec::new();
        let mut end = 0u64;
        for mut line in lines(bytes) {
            if line.no == 1 {
                line.text = strip_bom(line.text);
            }
            match line.text.first() {
                Some(b'*') => {
                    if let Some(kw) = cur.take() {
                        self.block(&Block {
                            kw: &kw,
                            file: fi,
                            data: &data,
                            end,
                        })?;
                    }
                    data.clear();
                    let (name, cols, opts) = parse_keyword(line.text, self.global);
                    self.b.count_card(&name);
                    end = line.end;
                    match name.as_str() {
                        "END" => return Ok(()),
                        "KEYWORD" => {
                            self.global = keyword_default(&opts, self.global);
                        }
                        _ => {
                            cur = Some(Kw {
                                name,
                                cols,
                                line_no: line.no,
                                start: line.start,
                            })
                        }
                    }
                }
                Some(b'$') => {}
                _ => {
                    if cur.is_some() {
                        end = line.end;
                        data.push(line);
                    }
                }
            }
        }
        if let Some(kw) = cur.take() {
            self.block(&Block {
                kw: &kw,
                file: fi,
                data: &data,
                end,
            })?;
        }
        Ok(())
    }

    fn block(&mut self, bl: &Block) -> Result<(), ReadError> {
        let name = bl.kw.name.as_str();
        match name {
            "NODE" => self.nodes(bl),
            "TITLE" => Ok(()),
            "PARAMETER" | "PARAMETER_LOCAL" | "PARAMETER_GLOBAL" | "PARAMETER_NOECHO" => {
                self.parameters(bl)
            }
            "PARAMETER_EXPRESSION"
            | "PARAMETER_EXPRESSION_LOCAL"
            | "PARAMETER_EXPRESSION_GLOBAL"
            | "PARAMETER_EXPRESSION_NOECHO" => self.parameter_expressions(bl),
            "INCLUDE" => self.include(bl),
            "INCLUDE_PATH" | "INCLUDE_PATH_RELATIVE" => {
                for l in bl.data {
                    let t = trim(l.text);
                    if !t.is_empty() {
                        let d = PathBuf::from(String::from_utf8_lossy(t).into_owned());
                        // Relative folders: from the main file's folder (where LS-DYNA runs),
                        // then from the including file's folder.
                        let mut dirs = vec![if d.is_absolute() {
                            d.clone()
                        } else {
                            self.main_dir.join(&d)
                        }];
                        if d.is_relative() {
                            dirs.push(
                                self.path
                                    .parent()
                                    .map(Path::to_path_buf)
                                    .unwrap_or_default()
                                    .join(&d),
                            );
                        }
                        for d in dirs {
                            if !self.include_dirs.contains(&d) {
                                self.include_dirs.push(d);
                            }
                        }
                    }
                }
                Ok(())
            }
            "NODE_TRANSFORM" => {
                self.report_once(
                    Severity::Warning,
                    bl.span(),
                    name,
                    "transformation not applied: node coordinates are read as written",
                );
                Ok(())
            }
            _ if name.starts_with("INCLUDE_") => {
                let span = bl.span();
                if self.skipped_include.is_none() {
                    let at = self.b.sources.location(span, &format!("*{name}"));
                    self.skipped_include = Some(at.to_string());
                }
                self.report_once(
                    Severity::Warning,
                    span,
                    name,
                    "include kind not followed: the file it names is not read (its nodes and elements are missing)",
                );
                Ok(())
            }
            _ if name.starts_with("ELEMENT_SHELL") => self.shells(bl),
            _ if name == "PART" || name.starts_with("PART_") => self.parts(bl),
            _ if name.starts_with("SECTION_SHELL") => self.sections(bl),
            _ if name.starts_with("SET_PART") => Ok(()),
            _ if name.starts_with("SET_NODE") => self.node_set(bl),
            _ if name.starts_with("SET_SHELL") => self.shell_set(bl),
            "LOAD_SHELL_ELEMENT" => self.shell_loads(bl),
            "DATABASE_HISTORY_SHELL" => self.shell_history(bl),
            _ => {
                if refs::node_refs(self, bl)? {
                    return Ok(());
                }
                if name.starts_with("ELEMENT_") {
                    self.report_once(
                        Severity::Warning,
                        bl.span(),
                        name,
                        "element keyword not read: kept verbatim, but the nodes it uses are not marked as referenced",
                    );
                    self.element_floor(bl);
                } else if name.starts_with("CONSTRAINED_") {
                    self.report_once(
                        Severity::Warning,
                        bl.span(),
                        name,
                        "constraint keyword not read: kept verbatim, but it names nodes that are not protected (they may be moved or deleted)",
                    );
                } else {
                    self.report_once(
                        Severity::Info,
                        bl.span(),
                        name,
                        "keyword not interpreted; kept verbatim",
                    );
                }
                Ok(())
            }
        }
    }

    fn nodes(&mut self, bl: &Block) -> Result<(), ReadError> {
        let w: &[usize] = match bl.kw.cols {
            Cols::Std => &[8, 16, 16, 16, 8, 8],
            Cols::I10 => &[10, 16, 16, 16, 10, 10],
            Cols::Long => &[20],
        };
        self.b.nodes.reserve(bl.data.len());
        for l in bl.data {
            let r = split(l.text, w);
            if r.is_blank() {
                continue;
            }
            let label = self.id(r.get(0), l.no, "NODE", "nid")?;
            let x = self.real(r.get(1), l.no, "NODE", "x")?;
            let y = self.real(r.get(2), l.no, "NODE", "y")?;
            let z = self.real(r.get(3), l.no, "NODE", "z")?;
            self.node_style[style_index(&r, bl.kw.cols)] += 1;
            self.b.nodes.push(RawNode {
                label,
                pos: glam::DVec3::new(x, y, z),
                span: CardSpan {
                    file: bl.file,
                    line: l.no,
                    start: l.start,
                    end: l.end,
                },
            });
        }
        Ok(())
    }

    fn shells(&mut self, bl: &Block) -> Result<(), ReadError> {
        let name = bl.kw.name.as_str();
        let opts = name["ELEMENT_SHELL".len()..].trim_start_matches('_');
        let (mut thick, mut offset, mut dof, mut composite) = (false, false, false, false);
        let mut it = opts.split('_').filter(|o| !o.is_empty()).peekable();
        while let Some(o) = it.next() {
            match o {
                "THICKNESS" | "BETA" | "MCID" => thick = true,
                "OFFSET" => offset = true,
                "DOF" => dof = true,
                "COMPOSITE" => {
                    composite = true;
                    // _COMPOSITE_LONG: one ply a line instead of two; the ply lines are
                    // recognised the same way.
                    if it.peek() == Some(&"LONG") {
                        it.next();
                    }
                }
                "SHL4" if it.peek() == Some(&"TO") => {
                    it.next();
                    if it.next() != Some("SHL8") {
                        return self.unsupported_element(bl);
                    }
                }
                _ => return self.unsupported_element(bl),
            }
        }
        let w = bl.kw.cols.id_fields();
        let tw: &[usize] = match bl.kw.cols {
            Cols::Long => &[20],
            _ => &[16],
        };
        if composite {
            self.report_once(
                Severity::Info,
                bl.span(),
                name,
                "integration-point (ply) lines are recognised by holding a real number (a '.' or an exponent); element lines hold integers only",
            );
        }
        let card = card_name("ELEMENT_SHELL");
        let data = bl.data;
        self.b.shells.reserve(data.len() / (1 + thick as usize));
        let mut i = 0usize;
        while i < data.len() {
            let l = &data[i];
            let r = split(l.text, w);
            if r.is_blank() {
                i += 1;
                continue;
            }
            let eid = self.id(r.get(0), l.no, name, "eid")?;
            let pid = self.id(r.get(1), l.no, name, "pid")?;
            let mut n = [0u64; 8];
            const NAMES: [&str; 8] = ["n1", "n2", "n3", "n4", "n5", "n6", "n7", "n8"];
            for k in 0..8 {
                n[k] = self
                    .opt_id(r.get(2 + k), l.no, name, NAMES[k])?
                    .unwrap_or(0);
            }
            for k in 0..3 {
                if n[k] == 0 {
                    return Err(self.err_field(
                        l.no,
                        name,
                        NAMES[k],
                        "a node id (a shell needs at least 3 nodes)",
                        r.get(2 + k),
                    ));
                }
            }
            let mut tria = n[3] == 0 || n[3] == n[2];
            let mut corners: SmallVec<[u64; 4]> =
                SmallVec::from_slice(&n[..if tria { 3 } else { 4 }]);
            let mut distinct = corners.clone();
            distinct.sort_unstable();
            distinct.dedup();
            if distinct.len() == 3 && corners.len() == 4 {
                // A quad with another repeated corner (n1 = n2, ...): a triangle of its
                // distinct corners, in order.
                let mut c: SmallVec<[u64; 4]> = SmallVec::new();
                for &v in &corners {
                    if !c.contains(&v) {
                        c.push(v);
                    }
                }
                corners = c;
                tria = true;
                self.report_once_as(
                    "degenerate quads",
                    Severity::Info,
                    CardSpan { file: bl.file, line: l.no, start: l.start, end: l.end },
                    name,
                    || format!("element {eid} (and any like it) repeats a corner other than n4 = n3; read as a triangle of its distinct corners"),
                );
            }
            if distinct.len() < 3 {
                return Err(self.err_card(
                    l.no,
                    name,
                    format!("element {eid} has fewer than 3 distinct corner nodes ({corners:?}); remove it or fix its connectivity"),
                ));
            }
            let mid: SmallVec<[u64; 4]> = n[4..].iter().copied().filter(|&m| m != 0).collect();
            let kind = match (tria, mid.is_empty()) {
                (true, true) => ShellKind::Tria3,
                (false, true) => ShellKind::Quad4,
                (true, false) => ShellKind::Tria6,
                (false, false) => ShellKind::Quad8,
            };
            if tria {
                corners.truncate(3);
            }
            self.elem_style[style_index(&r, bl.kw.cols)] += 1;
            let mut last = i;
            let mut thickness = None;
            let need = |k: usize, what: &str, me: &Reader| -> Result<&Line, ReadError> {
                data.get(k).ok_or_else(|| {
                    me.err_card(l.no, name, format!("element {eid}: the {what} line is missing (the keyword ends); each element of *{name} needs it"))
                })
            };
            if thick {
                last += 1;
                let tl = need(last, "thickness", self)?;
                let tr = split(tl.text, tw);
                let mut t: SmallVec<[f64; 4]> = SmallVec::new();
                for (k, f) in ["thic1", "thic2", "thic3", "thic4"]
                    .iter()
                    .enumerate()
                    .take(corners.len())
                {
                    t.push(self.real(tr.get(k), tl.no, name, f)?);
                }
                if !mid.is_empty() {
                    // 8-node shells: a second line with the mid-side thicknesses.
                    last += 1;
                    need(last, "mid-side thickness", self)?;
                }
                if t.iter().any(|&v| v != 0.0) {
                    thickness = Some(t);
                }
            }
            if offset {
                last += 1;
                need(last, "offset", self)?;
            }
            if dof {
                last += 1;
                need(last, "DOF", self)?;
            }
            if composite {
                while let Some(pl) = data.get(last + 1) {
                    if pl.text.iter().any(|&c| c == b'.' || c == b'e' || c == b'E') {
                        last += 1;
                    } else {
                        break;
                    }
                }
            }
            let span = bl.span_of(l, &data[last]);
            self.b.shells.push(RawShell {
                label: eid,
                kind,
                card: card.clone(),
                pid,
                nodes: corners,
                mid,
                thickness,
                span,
            });
            i = last + 1;
        }
        Ok(())
    }

    fn unsupported_element(&mut self, bl: &Block) -> Result<(), ReadError> {
        let name = bl.kw.name.clone();
        self.report_once(
            Severity::Warning,
            bl.span(),
            &name,
            "shell option not supported: its elements are kept verbatim but not read (their nodes are not marked as referenced)",
        );
        self.element_floor(bl);
        Ok(())
    }

    /// An element keyword that is not read still holds element ids (first field of its lines,
    /// best effort): one element-like reference with the largest of them keeps new element
    /// labels above them.
    fn element_floor(&mut self, bl: &Block) {
        let w = bl.kw.cols.id_fields();
        let max = bl
            .data
            .iter()
            .filter_map(|l| parse_int(split(l.text, w).get(0)))
            .filter(|&v| v > 0)
            .max();
        if let Some(m) = max {
            self.pending.push(PendingRef {
                card: bl.kw.name.clone(),
                id: Some(m as u64),
                nodes: Vec::new(),
                sets: Vec::new(),
                connector: false,
                element_like: true,
                elems: None,
                span: bl.span(),
            });
        }
    }

    fn parts(&mut self, bl: &Block) -> Result<(), ReadError> {
        let name = bl.kw.name.as_str();
        let mut extra = 0usize;
        let mut inertia = false;
        let mut composite = false;
        for o in name.split('_').skip(1) {
            match o {
                "INERTIA" => inertia = true,
                "CONTACT" | "PRINT" | "REPOSITION" | "ATTACHMENT" => extra += 1,
                "NODES" => {}
                "COMPOSITE" => composite = true,
                _ => {
                    // *PART_MOVE, *PART_SENSOR, ...: not part definitions.
                    self.report_once(
                        Severity::Info,
                        bl.span(),
                        name,
                        "keyword not interpreted; kept verbatim",
                    );
                    return Ok(());
                }
            }
        }
        if !name.contains("ATTACHMENT_NODES") && name.contains("ATTACHMENT") {
            self.report_once(
                Severity::Info,
                bl.span(),
                name,
                "keyword not interpreted; kept verbatim",
            );
            return Ok(());
        }
        let w = bl.kw.cols.wide_fields();
        let data = bl.data;
        let mut i = 0usize;
        while i < data.len() {
            if data[i..].iter().all(|l| trim(l.text).is_empty()) {
                break; // trailing blank lines
            }
            let title = &data[i];
            let Some(cl) = data.get(i + 1) else {
                return Err(self.err_card(
                    title.no,
                    name,
                    "the part's id line (pid secid mid ...) is missing after its title line".into(),
                ));
            };
            let r = split(cl.text, w);
            let pid = self.id(r.get(0), cl.no, name, "pid")?;
            let mut last = i + 1;
            let mut secid = None;
            let mut thickness = None;
            if composite {
                // pid elform shrf nloc marea hgid adpopt ithelfrm, then ply lines
                // (mid1 thick1 b1 tmid1 mid2 thick2 b2 tmid2) until a non-numeric line.
                let mut sum = 0.0;
                while let Some(pl) = data.get(last + 1) {
                    let pr = split(pl.text, w);
                    let numeric = !pr.is_blank()
                        && (0..pr.len()).all(|k| {
                            pr.get(k).is_empty()
                                || parse_real(pr.get(k)).is_some()
                                || pr.get(k).first() == Some(&b'&')
                        });
                    if !numeric {
                        break;
                    }
                    sum += self.real(pr.get(1), pl.no, name, "thick1")?;
                    sum += self.real(pr.get(5), pl.no, name, "thick2")?;
                    last += 1;
                }
                thickness = Some(sum);
            } else {
                secid = self.opt_id(r.get(1), cl.no, name, "secid")?;
                if inertia {
                    // xc yc zc tm ircs nodeid / ixx... / vtx... [/ xl yl zl xlip ylip zlip cid]
                    let Some(c3) = data.get(last + 1) else {
                        return Err(self.err_card(
                            cl.no,
                            name,
                            format!("part {pid}: the inertia lines are missing"),
                        ));
                    };
                    let ircs = self.int(split(c3.text, w).get(4), c3.no, name, "ircs")?;
                    last += 3 + (ircs == 1) as usize;
                }
                last += extra;
                if last >= data.len() {
                    return Err(self.err_card(
                        cl.no,
                        name,
                        format!(
                            "part {pid}: *{name} needs {} more line(s) (the keyword ends)",
                            last + 1 - data.len()
                        ),
                    ));
                }
            }
            let t = String::from_utf8_lossy(trim(title.text)).into_owned();
            let part = Part {
                id: PartId(pid),
                name: if t.is_empty() { None } else { Some(t) },
                thickness,
                card: name.to_string(),
            };
            self.parts.push(PendingPart {
                part: RawPart {
                    part,
                    span: bl.span_of(title, &data[last]),
                },
                secid,
            });
            i = last + 1;
        }
        Ok(())
    }

    fn sections(&mut self, bl: &Block) -> Result<(), ReadError> {
        let name = bl.kw.name.as_str();
        let opts: Vec<&str> = name.split('_').skip(2).collect();
        let title = opts.contains(&"TITLE");
        let plain = opts.iter().all(|o| *o == "TITLE");
        let w = bl.kw.cols.wide_fields();
        let data = bl.data;
        let mut i = 0usize;
        while i < data.len() {
            if data[i..].iter().all(|l| trim(l.text).is_empty()) {
                break; // trailing blank lines
            }
            let c1i = i + title as usize;
            let (Some(c1), Some(c2)) = (data.get(c1i), data.get(c1i + 1)) else {
                return Err(self.err_card(
                    data[i].no,
                    name,
                    "a section needs its id line and its thickness line (t1 t2 t3 t4 ...)".into(),
                ));
            };
            let r1 = split(c1.text, w);
            let secid = self.id(r1.get(0), c1.no, name, "secid")?;
            let elform = self.int(r1.get(1), c1.no, name, "elform")?;
            let nip = self.int(r1.get(3), c1.no, name, "nip")?;
            let icomp = self.int(r1.get(6), c1.no, name, "icomp")?;
            let t1 = self.real(split(c2.text, w).get(0), c2.no, name, "t1")?;
            self.sections.entry(secid).or_insert(t1);
            let mut next = c1i + 2;
            if icomp == 1 {
                let nip = if nip <= 0 {
                    2
                } else {
                    nip.min(10_000) as usize
                };
                next += nip.div_ceil(8);
            }
            if !plain || (101..=105).contains(&elform) {
                if next < data.len() {
                    self.report_once(
                        Severity::Info,
                        bl.span(),
                        name,
                        "only the first section of this keyword is read (its options add lines)",
                    );
                }
                break;
            }
            i = next;
        }
        Ok(())
    }

    fn node_set(&mut self, bl: &Block) -> Result<(), ReadError> {
        let name = bl.kw.name.as_str();
        let opts: Vec<&str> = name.split('_').skip(2).filter(|o| *o != "TITLE").collect();
        let title = name.ends_with("_TITLE");
        if opts.as_slice() == ["ADD"] {
            return self.node_set_add(bl, title);
        }
        let Some(generate) = set_layout(&opts) else {
            self.report_once(
                Severity::Warning,
                bl.span(),
                name,
                "node set kind not read: cards naming this set get no nodes from it",
            );
            return Ok(());
        };
        let w = bl.kw.cols.wide_fields();
        let (sid, members) = self.set_head(bl, title, "sid da1 da2 ...")?;
        let nodes = self.set_members_of(members, w, generate, sid, name, &NID, "nodes")?;
        self.set_members += nodes.len() as u64;
        let span = bl.span();
        if let std::collections::hash_map::Entry::Vacant(v) = self.sets.entry(sid) {
            v.insert((span, self.pending.len()));
        } else {
            self.b.diag(
                Severity::Warning,
                span,
                &format!("*{name}"),
                format!("node set {sid} defined again; the first definition is used"),
            );
        }
        self.pending.push(PendingRef {
            card: name.to_string(),
            id: Some(sid),
            nodes,
            sets: Vec::new(),
            connector: false,
            element_like: false,
            elems: None,
            span,
        });
        Ok(())
    }

    /// `*SET_SHELL`, `*SET_SHELL_LIST` (`_TITLE`): `sid da1..da4`, then 8 element ids a line;
    /// `*SET_SHELL_LIST_GENERATE` (`_TITLE`): ranges `b1beg b1end ...`. A reference with the
    /// members as [`ElemRule::List`] (a remesh rewrites it as an explicit `*SET_SHELL_LIST`).
    /// `_ADD`, `_GENERAL`, `_INTERSECT` sets name no element ids and are kept as written.
    fn shell_set(&mut self, bl: &Block) -> Result<(), ReadError> {
        let name = bl.kw.name.as_str();
        let opts: Vec<&str> = name.split('_').skip(2).filter(|o| *o != "TITLE").collect();
        let title = name.ends_with("_TITLE");
        let Some(generate) = set_layout(&opts) else {
            self.report_once(
                Severity::Info,
                bl.span(),
                name,
                "shell set kind kept as written: it names no element ids, so a remesh leaves it as it is",
            );
            return Ok(());
        };
        let w = bl.kw.cols.wide_fields();
        let (sid, members) = self.set_head(bl, title, "sid da1 da2 ...")?;
        let elements = self.set_members_of(members, w, generate, sid, name, &EID, "elements")?;
        self.set_members += elements.len() as u64;
        self.pending.push(PendingRef::of_elements(
            name,
            Some(sid),
            bl.span(),
            elements,
            ElemRule::List,
        ));
        Ok(())
    }

    /// `*LOAD_SHELL_ELEMENT`: one `eid lcid sf at` line per loaded shell, each a reference of
    /// its own ([`ElemRule::Each`]: a remesh copies the line for every new element on it).
    fn shell_loads(&mut self, bl: &Block) -> Result<(), ReadError> {
        let name = bl.kw.name.as_str();
        let w = bl.kw.cols.wide_fields();
        for l in bl.data {
            let r = split(l.text, w);
            if r.is_blank() {
                continue;
            }
            let eid = self.id(r.get(0), l.no, name, "eid")?;
            self.pending.push(PendingRef::of_elements(
                name,
                None,
                bl.span_of(l, l),
                vec![eid],
                ElemRule::Each,
            ));
        }
        Ok(())
    }

    /// `*DATABASE_HISTORY_SHELL`: 8 shell ids a line, one reference ([`ElemRule::List`]).
    fn shell_history(&mut self, bl: &Block) -> Result<(), ReadError> {
        let name = bl.kw.name.as_str();
        let w = bl.kw.cols.wide_fields();
        let mut elements = Vec::new();
        for l in bl.data {
            let r = split(l.text, w);
            for (k, field) in EID.iter().enumerate().take(r.len()) {
                if let Some(n) = self.opt_id(r.get(k), l.no, name, field)? {
                    elements.push(n);
                }
            }
        }
        self.pending.push(PendingRef::of_elements(
            name,
            None,
            bl.span(),
            elements,
            ElemRule::List,
        ));
        Ok(())
    }

    /// The members of a `*SET_NODE` / `*SET_SHELL` block's member lines: 8 ids a line
    /// (`fields` names them for errors), or with `generate` = `Some(2)` `begin end` ranges,
    /// `Some(3)` `begin end increment` ranges; within the deck's member budget.
    #[allow(clippy::too_many_arguments)]
    fn set_members_of(
        &self,
        members: &[Line],
        w: &[usize],
        generate: Option<usize>,
        sid: u64,
        name: &str,
        fields: &[&str; 8],
        what: &str,
    ) -> Result<Vec<u64>, ReadError> {
        let mut nodes = Vec::new();
        for l in members {
            let r = split(l.text, w);
            match generate {
                None => {
                    for (k, field) in fields.iter().enumerate().take(r.len()) {
                        if let Some(n) = self.opt_id(r.get(k), l.no, name, field)? {
                            nodes.push(n);
                        }
                    }
                    self.count_members(nodes.len() as u64, l.no, name, sid)?;
                }
                Some(step) => {
                    let mut k = 0;
                    while k < r.len().min(8) {
                        let b = self.int(r.get(k), l.no, name, BEG[(k / step).min(3)])?;
                        let e = self.int(r.get(k + 1), l.no, name, END[(k / step).min(3)])?;
                        let inc = if step == 3 {
                            self.int(r.get(k + 2), l.no, name, "incr")?
                        } else {
                            1
                        };
                        k += step;
                        if b == 0 && e == 0 {
                            continue;
                        }
                        if b <= 0 || e < b || inc <= 0 {
                            return Err(self.err_field(
                                l.no,
                                name,
                                "range",
                                "a range 0 < begin <= end (with a positive increment)",
                                r.get(k - step),
                            ));
                        }
                        let (b, e, inc) = (b as u64, e as u64, inc as u64);
                        let count = (e - b) / inc + 1;
                        if count - 1 + nodes.len() as u64 > MAX_GENERATED_RANGE {
                            return Err(self.err_card(l.no, name, format!("set {sid}: the range {b}..{e} expands to more than {MAX_GENERATED_RANGE} {what}")));
                        }
                        self.count_members(count + nodes.len() as u64, l.no, name, sid)?;
                        let mut v = b;
                        while v <= e {
                            nodes.push(v);
                            v += inc;
                        }
                    }
                }
            }
        }
        Ok(nodes)
    }

    /// Error when `more` members on top of those of the sets read before exceed the deck budget.
    fn count_members(&self, more: u64, line: u32, card: &str, sid: u64) -> Result<(), ReadError> {
        if self.set_members.saturating_add(more) > self.set_budget {
            return Err(self.err_card(
                line,
                card,
                format!(
                    "set {sid}: node sets hold more than {} members in all (the deck's budget); split the deck or use fewer, smaller sets",
                    self.set_budget
                ),
            ));
        }
        Ok(())
    }

    /// The set id of a `*SET_...` block (after its title line when `title`), and its member
    /// lines. `layout` names the id line's fields for the error when it is missing.
    fn set_head<'b>(
        &mut self,
        bl: &Block<'b, '_>,
        title: bool,
        layout: &str,
    ) -> Result<(u64, &'b [Line<'b>]), ReadError> {
        let name = bl.kw.name.as_str();
        let data = &bl.data[(title as usize).min(bl.data.len())..];
        let Some(c1) = data.first() else {
            return Err(self.err_card(
                bl.kw.line_no,
                name,
                format!("the set id line ({layout}) is missing"),
            ));
        };
        let sid = self.id(
            split(c1.text, bl.kw.cols.wide_fields()).get(0),
            c1.no,
            name,
            "sid",
        )?;
        Ok((sid, &data[1..]))
    }

    /// `*SET_NODE_ADD(_TITLE)`: `sid` then up to 8 node set ids a line. Its members are those of
    /// the sets it adds, which reference their nodes themselves: nothing is copied.
    fn node_set_add(&mut self, bl: &Block, title: bool) -> Result<(), ReadError> {
        let name = bl.kw.name.as_str();
        let w = bl.kw.cols.wide_fields();
        let (sid, members) = self.set_head(bl, title, "sid ...")?;
        let mut parts = Vec::new();
        for l in members {
            let r = split(l.text, w);
            for (k, field) in DSID.iter().enumerate().take(r.len()) {
                if let Some(s) = self.opt_id(r.get(k), l.no, name, field)? {
                    parts.push(s);
                }
            }
        }
        let span = bl.span();
        self.set_adds
            .push((sid, parts.clone(), span, self.pending.len()));
        self.pending.push(PendingRef {
            card: name.to_string(),
            id: Some(sid),
            nodes: Vec::new(),
            sets: parts,
            connector: false,
            element_like: false,
            elems: None,
            span,
        });
        Ok(())
    }

    /// Register the `*SET_NODE_ADD` sets (after every plain set, which wins over an add set of
    /// the same id) and report the ones that add themselves through other sets.
    fn resolve_set_adds(&mut self) {
        let adds = std::mem::take(&mut self.set_adds);
        for (sid, _, span, at) in &adds {
            if let std::collections::hash_map::Entry::Vacant(v) = self.sets.entry(*sid) {
                v.insert((*span, *at));
            } else {
                self.b.diag(
                    Severity::Warning,
                    *span,
                    "*SET_NODE_ADD",
                    format!("node set {sid} defined again; the first definition is used"),
                );
            }
        }
        // Kahn's algorithm over "add set -> add sets it adds": what is left is on or behind a cycle.
        let ids: HashSet<u64> = adds.iter().map(|a| a.0).collect();
        let mut waiting: Vec<usize> = Vec::with_capacity(adds.len());
        let mut users: HashMap<u64, Vec<usize>> = HashMap::new();
        for (i, (_, parts, _, _)) in adds.iter().enumerate() {
            let mut deps: Vec<u64> = parts.iter().copied().filter(|p| ids.contains(p)).collect();
            deps.sort_unstable();
            deps.dedup();
            for &d in &deps {
                users.entry(d).or_default().push(i);
            }
            waiting.push(deps.len());
        }
        let mut ready: Vec<usize> = (0..adds.len()).filter(|&i| waiting[i] == 0).collect();
        let mut done: HashSet<u64> = HashSet::new();
        while let Some(i) = ready.pop() {
            if done.insert(adds[i].0) {
                for &u in users.get(&adds[i].0).map(Vec::as_slice).unwrap_or(&[]) {
                    waiting[u] -= 1;
                    if waiting[u] == 0 {
                        ready.push(u);
                    }
                }
            }
        }
        for (i, (sid, _, span, _)) in adds.iter().enumerate() {
            if waiting[i] > 0 {
                self.b.diag(
                    Severity::Warning,
                    *span,
                    "*SET_NODE_ADD",
                    format!("node set {sid} adds itself through other sets (a cycle); LS-DYNA rejects this"),
                );
            }
        }
    }

    fn parameters(&mut self, bl: &Block) -> Result<(), ReadError> {
        let name = bl.kw.name.as_str();
        let w = bl.kw.cols.wide_fields();
        for l in bl.data {
            let r = split(l.text, w);
            let pairs: Vec<(&[u8], &[u8])> = (0..r.len())
                .step_by(2)
                .map(|k| (r.get(k), r.get(k + 1)))
                .collect();
            let got = self.parameter_pairs(&pairs, l.no, name);
            if got.is_err() && !r.comma {
                // Not in columns: try blank-separated `R name value` / `Rname value`.
                if let Some(p) = blank_separated_pairs(l.text) {
                    if self.parameter_pairs(&p, l.no, name).is_ok() {
                        continue;
                    }
                }
            }
            got?;
        }
        Ok(())
    }

    fn parameter_pairs(
        &mut self,
        pairs: &[(&[u8], &[u8])],
        line: u32,
        card: &str,
    ) -> Result<(), ReadError> {
        let mut got = Vec::new();
        for &(nm, val) in pairs {
            if nm.is_empty() {
                continue;
            }
            let (typ, pname) = self.param_name(nm, line, card)?;
            let v = match typ {
                b'R' => Param::Real(self.real(val, line, card, &pname)?),
                b'I' => Param::Int(self.int(val, line, card, &pname)?),
                _ => Param::Char(String::from_utf8_lossy(val).into_owned()),
            };
            got.push((pname, v));
        }
        self.params.extend(got);
        Ok(())
    }

    fn param_name(&self, nm: &[u8], line: u32, card: &str) -> Result<(u8, String), ReadError> {
        let typ = nm[0].to_ascii_uppercase();
        if !matches!(typ, b'R' | b'I' | b'C') || trim(&nm[1..]).is_empty() {
            return Err(self.err_field(
                line,
                card,
                "prmr",
                "a parameter name starting with its type R, I or C (rthick)",
                nm,
            ));
        }
        Ok((
            typ,
            String::from_utf8_lossy(trim(&nm[1..])).to_ascii_lowercase(),
        ))
    }

    fn parameter_expressions(&mut self, bl: &Block) -> Result<(), ReadError> {
        let name = bl.kw.name.as_str();
        for l in bl.data {
            let t = l.text;
            let (nm, expr) = match memchr::memchr(b',', t) {
                Some(i) => (trim(&t[..i]), trim(&t[i + 1..])),
                None => {
                    let w = if bl.kw.cols == Cols::Long { 20 } else { 10 };
                    let c = w.min(t.len());
                    (trim(&t[..c]), trim(&t[c..]))
                }
            };
            if nm.is_empty() {
                continue;
            }
            let (typ, pname) = self.param_name(nm, l.no, name)?;
            let ex = String::from_utf8_lossy(expr).into_owned();
            let params = &self.params;
            let look = |n: &str| params.get(n).and_then(Param::num);
            match num::eval_expr(&ex, &look) {
                Ok(v) if v.is_finite() => {
                    let p = match typ {
                        b'I' => Param::Int(v.trunc() as i64),
                        b'C' => Param::Char(ex.clone()),
                        _ => Param::Real(v),
                    };
                    self.params.insert(pname, p);
                }
                Ok(_) | Err(_) => {
                    let why = num::eval_expr(&ex, &look)
                        .err()
                        .unwrap_or_else(|| "the value is not finite".into());
                    let span = CardSpan {
                        file: bl.file,
                        line: l.no,
                        start: l.start,
                        end: l.end,
                    };
                    self.b.diag(
                        Severity::Warning,
                        span,
                        &format!("*{name}"),
                        format!("parameter {pname} = {ex:?} not evaluated ({why}); fields using &{pname} cannot be read"),
                    );
                }
            }
        }
        Ok(())
    }

    fn include(&mut self, bl: &Block) -> Result<(), ReadError> {
        let mut i = 0;
        let data = bl.data;
        while i < data.len() {
            let first = &data[i];
            let mut name: Vec<u8> = Vec::new();
            let mut last = i;
            loop {
                let t = trim(data[last].text);
                if let Some(stem) = t.strip_suffix(b" +") {
                    name.extend_from_slice(stem);
                    if last + 1 < data.len() {
                        last += 1;
                        continue;
                    }
                } else {
                    name.extend_from_slice(t);
                }
                break;
            }
            i = last + 1;
            if name.is_empty() {
                continue;
            }
            let text = String::from_utf8_lossy(&name).into_owned();
            let rel = PathBuf::from(&text);
            let here = self
                .path
                .parent()
                .map(Path::to_path_buf)
                .unwrap_or_default();
            let mut tried = Vec::new();
            let mut cands = vec![if rel.is_absolute() {
                rel.clone()
            } else {
                here.join(&rel)
            }];
            if !rel.is_absolute() {
                for d in &self.include_dirs {
                    cands.push(d.join(&rel));
                }
                cands.push(self.main_dir.join(&rel));
            }
            let mut found_path = None;
            for c in cands {
                if c.is_file() {
                    found_path = Some(c);
                    break;
                }
                tried.push(c.display().to_string());
            }
            let Some(p) = found_path else {
                return Err(self.err_card(
                    first.no,
                    "INCLUDE",
                    format!("included file {text:?} not found (looked at: {}); put it there or add an *INCLUDE_PATH", tried.join(", ")),
                ));
            };
            let canon = p.canonicalize().unwrap_or_else(|_| p.clone());
            if self.stack.contains(&canon) {
                return Err(self.err_card(
                    first.no,
                    "INCLUDE",
                    format!("{} includes itself (an *INCLUDE cycle)", p.display()),
                ));
            }
            if self.stack.len() >= MAX_INCLUDE_DEPTH {
                return Err(self.err_card(
                    first.no,
                    "INCLUDE",
                    format!("*INCLUDE nesting deeper than {MAX_INCLUDE_DEPTH} files"),
                ));
            }
            let span = CardSpan {
                file: bl.file,
                line: bl.kw.line_no,
                start: bl.kw.start,
                end: data[last].end,
            };
            self.read_file(&p, Some(rel), Some(span))?;
        }
        Ok(())
    }

    fn finish(mut self) -> Result<Deck, ReadError> {
        self.resolve_set_adds();
        // Part thicknesses from their sections.
        for p in std::mem::take(&mut self.parts) {
            let mut part = p.part;
            if let Some(s) = p.secid {
                part.part.thickness = self.sections.get(&s).copied();
            }
            self.b.parts.push(part);
        }
        // Shell part ids without a *PART (only when the deck defines parts at all).
        if !self.b.parts.is_empty() {
            let defined: HashSet<u64> = self.b.parts.iter().map(|p| p.part.id.0).collect();
            let mut missing: Vec<(u64, CardSpan)> = Vec::new();
            let mut seen = HashSet::new();
            for sh in &self.b.shells {
                if !defined.contains(&sh.pid) && seen.insert(sh.pid) {
                    missing.push((sh.pid, sh.span));
                }
            }
            if let Some(&(_, span)) = missing.first() {
                missing.sort_unstable_by_key(|m| m.0);
                let ids: Vec<String> = missing.iter().take(10).map(|m| m.0.to_string()).collect();
                let more = if missing.len() > 10 {
                    format!(" and {} more", missing.len() - 10)
                } else {
                    String::new()
                };
                self.b.diag(
                    Severity::Warning,
                    span,
                    "*ELEMENT_SHELL",
                    format!("shells use part id(s) {}{more} that no *PART defines (LS-DYNA rejects this); add the parts or fix the pids", ids.join(", ")),
                );
            }
        }
        // Node references through sets.
        // A card naming a set keeps only the nodes it names itself: the set's members are
        // referenced once, by the set. Connectors (welds, rigid bodies) also list their sets'
        // members, within the deck's member budget.
        let pending = std::mem::take(&mut self.pending);
        let mut copies: Vec<(usize, Vec<u64>)> = Vec::new();
        let mut copied = 0u64;
        for (i, r) in pending.iter().enumerate() {
            if !r.connector || r.sets.is_empty() {
                continue;
            }
            let mut nodes = Vec::new();
            let mut seen: HashSet<u64> = HashSet::new();
            let mut stack: Vec<u64> = r.sets.iter().rev().copied().collect();
            while let Some(s) = stack.pop() {
                if !seen.insert(s) {
                    continue;
                }
                let Some(&(_, at)) = self.sets.get(&s) else {
                    continue;
                };
                let def = &pending[at];
                copied += def.nodes.len() as u64;
                if self.set_members.saturating_add(copied) > self.set_budget {
                    return Err(ReadError::Card {
                        at: self.b.sources.location(r.span, &format!("*{}", r.card)),
                        message: format!(
                            "node sets and the connectors naming them hold more than {} members in all (the deck's budget); use fewer, smaller sets",
                            self.set_budget
                        ),
                    });
                }
                nodes.extend_from_slice(&def.nodes);
                stack.extend(def.sets.iter().rev());
            }
            copies.push((i, nodes));
        }
        let mut copies = copies.into_iter().peekable();
        for (i, r) in pending.into_iter().enumerate() {
            let mut nodes = r.nodes;
            if let Some((_, extra)) = copies.next_if(|c| c.0 == i) {
                nodes.extend(extra);
            }
            for s in &r.sets {
                if !self.sets.contains_key(s) {
                    self.b.diag(
                        Severity::Warning,
                        r.span,
                        &format!("*{}", r.card),
                        format!("names node set {s}, which no *SET_NODE card defines (or one of a kind not read)"),
                    );
                }
            }
            self.b.refs.push(RawRef {
                refs: NodeRefs {
                    card: r.card,
                    id: r.id,
                    nodes,
                },
                connector: r.connector,
                span: r.span,
                element_like: r.element_like,
                elems: r.elems,
            });
        }
        let pick = |c: [u64; 3]| {
            let i = (0..3)
                .max_by_key(|&i| (c[i], std::cmp::Reverse(i)))
                .unwrap_or(0);
            [DynaField::Fixed, DynaField::Comma, DynaField::Long][i]
        };
        let default = if self.global == Cols::Long {
            [0, 0, 1]
        } else {
            [0u64; 3]
        };
        let ns = if self.node_style == [0; 3] {
            default
        } else {
            self.node_style
        };
        let es = if self.elem_style == [0; 3] {
            ns
        } else {
            self.elem_style
        };
        let style = DeckStyle::LsDyna {
            nodes: pick(ns),
            elements: pick(es),
        };
        let skipped = self.skipped_include.take();
        self.b.finish(Format::LsDyna, style).map_err(|e| match (e, skipped) {
            (ReadError::MissingNode { at, element, node }, Some(inc)) => ReadError::Card {
                at,
                message: format!(
                    "element {element} references node {node}, which no node card read defines; {inc} names a file that was not read (its kind is not followed) and may define it"
                ),
            },
            (e, _) => e,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keywords_are_upper_cased_and_suffixes_select_columns() {
        let (n, c, o) = parse_keyword(b"*set_node_list_title", Cols::Std);
        assert_eq!(
            (n.as_str(), c, o.len()),
            ("SET_NODE_LIST_TITLE", Cols::Std, 0)
        );
        assert_eq!(parse_keyword(b"*NODE +", Cols::Std).1, Cols::Long);
        assert_eq!(parse_keyword(b"*NODE+", Cols::Std).1, Cols::Long);
        assert_eq!(parse_keyword(b"*NODE %", Cols::Std).1, Cols::I10);
        assert_eq!(parse_keyword(b"*NODE -", Cols::Long).1, Cols::Std);
        assert_eq!(parse_keyword(b"*NODE", Cols::Long).1, Cols::Long);
        assert_eq!(parse_keyword(b"*", Cols::Std).0, "");
        assert_eq!(
            parse_keyword(b"*NODE $ - not a suffix", Cols::Long).1,
            Cols::Long
        );
    }

    #[test]
    fn keyword_options_set_the_default_columns() {
        let (_, _, o) = parse_keyword(b"*KEYWORD 100000000 long=y", Cols::Std);
        assert_eq!(keyword_default(&o, Cols::Std), Cols::Long);
        let (_, _, o) = parse_keyword(b"*KEYWORD LONG=S", Cols::Long);
        assert_eq!(keyword_default(&o, Cols::Long), Cols::Std);
        let (_, _, o) = parse_keyword(b"*KEYWORD I10=Y", Cols::Std);
        assert_eq!(keyword_default(&o, Cols::Std), Cols::I10);
    }

    #[test]
    fn node_sets_beyond_the_deck_member_budget_are_an_error_naming_the_card() {
        let t = tempfile::tempdir().unwrap();
        let p = t.path().join("budget.k");
        let text = "*NODE\n1,0,0,0\n*SET_NODE_LIST\n1\n1,2,3,4\n*SET_NODE_LIST_GENERATE\n2\n1,4\n\
                    *SET_NODE_LIST\n3\n1,2\n3\n";
        std::fs::write(&p, text).unwrap();
        let read = |budget: u64| {
            let mut r = Reader {
                set_budget: budget,
                ..Default::default()
            };
            r.read_file(&p, None, None).and_then(|_| r.finish())
        };
        assert!(read(11).is_ok());
        let Err(ReadError::Card { at, message }) = read(10) else {
            panic!("expected a card error")
        };
        assert_eq!((at.card.as_str(), at.line), ("*SET_NODE_LIST", 12));
        assert!(
            message.contains("set 3") && message.contains("10 members"),
            "{message}"
        );
        let Err(ReadError::Card { at, message }) = read(7) else {
            panic!("expected a card error")
        };
        assert_eq!((at.card.as_str(), at.line), ("*SET_NODE_LIST_GENERATE", 8));
        assert!(message.contains("set 2"), "{message}");
    }

    #[test]
    fn a_finding_reported_before_does_not_build_its_message_again() {
        let mut r = Reader::default();
        let span = CardSpan {
            file: 0,
            line: 1,
            start: 0,
            end: 0,
        };
        r.report_once_as("k", Severity::Info, span, "NODE", || "first".into());
        r.report_once_as("k", Severity::Info, span, "NODE", || {
            panic!("the message of a finding already reported was built")
        });
        r.report_once(Severity::Info, span, "NODE", "once");
        r.report_once(Severity::Info, span, "NODE", "twice");
        let msgs: Vec<&str> = r.b.diagnostics.iter().map(|d| d.message.as_str()).collect();
        assert_eq!(msgs, ["first", "once"]);
    }

    #[test]
    fn connectors_copying_set_members_beyond_the_deck_budget_are_an_error_naming_the_card() {
        let t = tempfile::tempdir().unwrap();
        let p = t.path().join("welds.k");
        let text = "*NODE\n1,0,0,0\n2,1,0,0\n*SET_NODE_LIST\n1\n1,2\n*SET_NODE_ADD\n2\n1,1\n\
                    *CONSTRAINED_GENERALIZED_WELD_SPOT\n2\n\n1\n\n1\n\n";
        std::fs::write(&p, text).unwrap();
        let read = |budget: u64| {
            let mut r = Reader {
                set_budget: budget,
                ..Default::default()
            };
            r.read_file(&p, None, None).and_then(|_| r.finish())
        };
        // 2 members + 2 copies for each of the three welds (set 1 is added twice, copied once).
        assert!(read(8).is_ok());
        let Err(ReadError::Card { at, message }) = read(7) else {
            panic!("expected a card error")
        };
        assert_eq!(
            (at.card.as_str(), at.line),
            ("*CONSTRAINED_GENERALIZED_WELD_SPOT", 15)
        );
        assert!(message.contains("7 members"), "{message}");
    }
}
