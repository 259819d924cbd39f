//! Abaqus input (`.inp`) reader, lossless writer and export.
//!
//! Read:
//! - keyword lines in any case and spacing (`*Element, type=S4R`, `*ELEMENT,TYPE = s4r`), keyword
//!   lines continued by a trailing comma, `**` comments, blank lines;
//! - `*NODE [, NSET=name]`: `label, x, y, z` (missing coordinates are 0);
//! - `*ELEMENT, TYPE=t [, ELSET=name]`: shells S3, S3R, S3RS, STRI3, M3D3 (tria), S4, S4R, S4RS,
//!   S4R5, M3D4, M3D4R (quad), STRI65, S6, M3D6 (6-node tria: corners + mid-side), S8R, S8R5,
//!   M3D8, M3D8R (8-node quad: corners + mid-side). Data records continue on the next line after
//!   a trailing comma (up to the type's node count). Any other type (B31, C3D8R, CONN3D2...) is
//!   kept verbatim; each element becomes a node reference (`element_like`; a connector for
//!   `CONN*`, `B31*`, `SPRING*`, `DASHPOT*`) and each such type gets one diagnostic;
//! - `*ELSET` / `*NSET` (with `GENERATE`; members may name other sets; `*NSET, ELSET=` takes the
//!   elset's element nodes). Every `*NSET` card is a node reference (its nodes are kept by later
//!   stages); the `NSET=` of `*NODE` only names the nodes and does not reference them;
//! - `*SHELL SECTION` / `*SHELL GENERAL SECTION` / `*MEMBRANE SECTION, ELSET=..` (thickness =
//!   first field of the next data line) → parts;
//! - `*BOUNDARY`, `*CLOAD`, `*EQUATION` and the connectors `*MPC`, `*KINEMATIC COUPLING`,
//!   `*COUPLING, REF NODE=`: the nodes (labels or node sets) they name are references;
//! - `*RIGID BODY` (`REF NODE=`, `PIN NSET=`, `TIE NSET=`, and the nodes of `ELSET=`) and
//!   `*DISTRIBUTING COUPLING` (first field of its data lines) are connector references;
//!   `*CONNECTOR ...` cards get one Warning (their nodes come from the `CONN*` elements);
//! - coordinate systems are not applied: `*NODE, SYSTEM=C|S`, a `*NODE` under a `*SYSTEM` and
//!   `*TRANSFORM` each get a Warning;
//! - `*INCLUDE, INPUT=file` (relative to the including file), and `INPUT=file` on `*NODE`,
//!   `*ELEMENT`, `*NSET`, `*ELSET` (the data lines come from that file; it is written back
//!   next to the output like an INCLUDE);
//! - `*NGEN`, `*NFILL`, `*NCOPY`, `*NMAP`, `*ELGEN`, `*ELCOPY`, `*NODAL THICKNESS` are kept
//!   verbatim with a Warning (not applied); `*PART` / `*INSTANCE` / `*ASSEMBLY` decks are read
//!   flat with one Warning.
//!
//! Parts: part ids are 1.. in order of first appearance of an elset name in `*ELEMENT, ELSET=` or
//! a section's `ELSET=`. A shell's part is that of the first section whose elset contains it,
//! else that of its element block's `ELSET`, else 0. Part name = the elset name as first written.
//!
//! Write: the original bytes with the spans of modified nodes / shells rewritten, deleted spans
//! removed, new nodes in a new `*NODE` block and new shells in new `*ELEMENT, TYPE=S3|S4,
//! ELSET=<part's elset>` blocks inserted after the last element block of the main file.

// `ReadError` (core, fixed) is large; readers return it by value like the rest of the crate.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::rc::Rc;

use smallvec::SmallVec;

use crate::deck::{Deck, DeckBuilder, DeckStyle, Format, SourceFile};
use crate::error::{ReadError, Severity, WriteError};
use crate::io::lines::lines;
use crate::io::patch::{self, Edit};
use crate::io::stl::{loc, parse_coord, parse_f64, push_f64, shown, FxMap};
use crate::io::WriteReport;
use crate::model::*;
use crate::view::SurfaceView;

/// Maximum INCLUDE nesting.
const MAX_INCLUDE_DEPTH: usize = 32;
/// Most set members all `GENERATE` lines of a deck may expand to.
const MAX_GENERATE: u64 = 50_000_000;
/// Most set members all set expansions of a deck (sets naming sets, cards naming sets) may
/// produce together.
const MAX_SET_MEMBERS: u64 = 50_000_000;

/// Shell class of an Abaqus element type: (kind, total node count).
pub fn shell_type(t: &str) -> Option<(ShellKind, usize)> {
    Some(match t {
        "S3" | "S3R" | "S3RS" | "STRI3" | "M3D3" => (ShellKind::Tria3, 3),
        "S4" | "S4R" | "S4RS" | "S4R5" | "M3D4" | "M3D4R" => (ShellKind::Quad4, 4),
        "STRI65" | "S6" | "M3D6" => (ShellKind::Tria6, 6),
        "S8R" | "S8R5" | "M3D8" | "M3D8R" => (ShellKind::Quad8, 8),
        _ => return None,
    })
}

fn is_connector_type(t: &str) -> bool {
    t.starts_with("CONN")
        || t.starts_with("B31")
        || t.starts_with("SPRING")
        || t.starts_with("DASHPOT")
}

fn is_known_other_type(t: &str) -> bool {
    [
        "C3D", "SC", "CPS", "CPE", "CAX", "B2", "B3", "T2D", "T3D", "CONN", "SPRING", "DASHPOT",
        "MASS", "ROTARYI", "R3D", "R2D", "RB3D", "SFM", "SURFACE", "DCOUP", "JOINT", "GAPUNI",
        "ITSUNI", "CGAP", "COH",
    ]
    .iter()
    .any(|p| t.starts_with(p))
}

/// A parsed keyword line.
#[derive(Debug, Default)]
struct Keyword {
    /// Upper case, inner whitespace collapsed (`SHELL SECTION`).
    name: String,
    /// (KEY upper case without spaces, value trimmed and unquoted).
    params: Vec<(String, String)>,
}

impl Keyword {
    fn parse(text: &[u8]) -> Keyword {
        let s = String::from_utf8_lossy(text);
        let s = s.trim().trim_start_matches('*');
        let mut parts = s.split(',');
        let name = parts
            .next()
            .unwrap_or("")
            .split_whitespace()
            .collect::<Vec<_>>()
            .join(" ")
            .to_ascii_uppercase();
        let params = parts
            .filter(|p| !p.trim().is_empty())
            .map(|p| {
                let (k, v) = p.split_once('=').unwrap_or((p, ""));
                let k: String = k
                    .chars()
                    .filter(|c| !c.is_whitespace())
                    .collect::<String>()
                    .to_ascii_uppercase();
                (k, v.trim().trim_matches('"').to_string())
            })
            .collect();
        Keyword { name, params }
    }
    fn get(&self, key: &str) -> Option<&str> {
        self.params
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
    fn flag(&self, key: &str) -> bool {
        self.params.iter().any(|(k, _)| k == key)
    }
}

/// A set member: a label, or the name of another set (upper case).
#[derive(Clone, Debug)]
enum Member {
    Label(u64),
    Range(u64, u64, u64),
    Set(String),
    /// `*NSET, ELSET=`: the nodes of the elset's elements.
    ElsetNodes(String),
}

/// What data lines belong to.
enum Cur {
    None,
    Node,
    Element {
        ty: String,
        shell: Option<(ShellKind, usize)>,
        pid: u64,
        elset: Option<String>,
    },
    Nset {
        def: usize,
        generate: bool,
    },
    Elset {
        name: String,
        generate: bool,
        /// Index into `Reader::elset_defs`.
        def: usize,
    },
    Section {
        sec: usize,
        got: bool,
    },
    NodeRefCard {
        def: usize,
        mode: RefMode,
    },
    /// `*SYSTEM`: a data line defines a local system.
    System,
}

/// Which fields of a node-referencing card's data lines name nodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RefMode {
    /// The first field (`*BOUNDARY`, `*CLOAD`, `*KINEMATIC COUPLING`).
    First,
    /// Every field after the first (`*MPC`: `type, node, node, ...`).
    AfterFirst,
    /// `*EQUATION`: a line with the term count, then lines of `node, dof, coefficient` triples.
    Equation { terms_left: u64 },
    /// No data field names nodes (`*COUPLING`: the reference node is a parameter).
    Nothing,
}

/// A data field naming a node: a label or a node set (upper case).
fn node_member(f: &[u8]) -> Member {
    match std::str::from_utf8(f)
        .ok()
        .and_then(|s| s.parse::<u64>().ok())
    {
        Some(n) => Member::Label(n),
        None => Member::Set(String::from_utf8_lossy(f).to_ascii_uppercase()),
    }
}

struct RefDef {
    card: String,
    span: CardSpan,
    members: Vec<Member>,
    /// Rigid elements / couplings (`*MPC`, `*KINEMATIC COUPLING`, `*COUPLING`).
    connector: bool,
}

struct Section {
    elset: String,
    pid: u64,
    card: String,
    span: CardSpan,
    thickness: Option<f64>,
}

/// A pending element record (continued by trailing commas).
struct Pending {
    line: u32,
    start: u64,
    end: u64,
    fields: SmallVec<[u64; 12]>,
}

#[derive(Default)]
struct Reader {
    b: DeckBuilder,
    /// Canonical paths of files being read (include cycle check).
    stack: Vec<PathBuf>,
    /// Part elset names: upper → (id, as written).
    part_ids: HashMap<String, u64>,
    part_names: Vec<String>,
    part_span: Vec<CardSpan>,
    elsets: FxMap<String, Vec<Member>>,
    /// Each `*ELSET` block: its card name (`ELSET NAME`), span (keyword line to last data
    /// line), the element labels it lists itself (ranges expanded; set names not), and whether
    /// its data lines come from another file (`INPUT=`).
    elset_defs: Vec<(String, CardSpan, Vec<u64>, bool)>,
    nsets: FxMap<String, Vec<Member>>,
    nset_defs: Vec<RefDef>,
    sections: Vec<Section>,
    warned_types: Vec<String>,
    /// `NSET=` of the current `*NODE` block (upper case).
    node_nset: Option<String>,
    /// Members generated by `GENERATE` lines so far (bounded by [`MAX_GENERATE`]).
    generated: u64,
    /// A `*SYSTEM` (local coordinate system for later `*NODE` lines) is in effect.
    local_system: bool,
}

impl Reader {
    fn part_of(&mut self, name: &str, span: CardSpan) -> u64 {
        let up = name.to_ascii_uppercase();
        if let Some(&id) = self.part_ids.get(&up) {
            return id;
        }
        self.part_names.push(name.to_string());
        self.part_span.push(span);
        let id = self.part_names.len() as u64;
        self.part_ids.insert(up, id);
        id
    }

    fn read_file(
        &mut self,
        path: &Path,
        include: Option<(PathBuf, CardSpan)>,
    ) -> Result<(), ReadError> {
        let canon = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
        if self.stack.contains(&canon) {
            let (_, span) = include.expect("only includes can repeat");
            return Err(ReadError::Card {
                at: self.b.sources.location(span, "*INCLUDE"),
                message: format!(
                    "{} includes itself (directly or through other INCLUDEs); remove the cycle",
                    path.display()
                ),
            });
        }
        if self.stack.len() >= MAX_INCLUDE_DEPTH {
            let (_, span) = include.expect("depth > 0 means include");
            return Err(ReadError::Card {
                at: self.b.sources.location(span, "*INCLUDE"),
                message: format!("INCLUDEs nested deeper than {MAX_INCLUDE_DEPTH} levels"),
            });
        }
        let bytes = match (crate::io::read_bytes(path), &include) {
            (Ok(b), _) => b,
            (Err(e), Some((_, span))) => return Err(self.unreadable(e, *span, "*INCLUDE")),
            (Err(e), None) => return Err(e),
        };
        let (include_name, included_from) = match include {
            Some((n, s)) => (Some(n), Some(s)),
            None => (None, None),
        };
        let file = self.b.add_file(SourceFile {
            path: path.to_path_buf(),
            include_name,
            included_from,
            bytes: Vec::new(),
        });
        self.stack.push(canon);
        let r = self.parse(path, file, &bytes);
        self.b.sources.files[file as usize].bytes = bytes;
        self.stack.pop();
        r
    }

    fn parse(&mut self, path: &Path, file: u32, bytes: &[u8]) -> Result<(), ReadError> {
        let mut cur = Cur::None;
        let mut pending: Option<Pending> = None;
        let mut it = lines(bytes).peekable();
        while let Some(ln) = it.next() {
            let text = ln.text;
            let trimmed = text.trim_ascii_start();
            if trimmed.starts_with(b"**") || (trimmed.is_empty() && pending.is_none()) {
                continue;
            }
            if trimmed.starts_with(b"*") {
                if let Some(p) = pending.take() {
                    self.element_record(path, file, &cur, p)?;
                }
                self.close(&mut cur);
                // Keyword line, possibly continued by a trailing comma.
                let mut kwtext = trimmed.to_vec();
                let mut end = ln.end;
                while kwtext.trim_ascii_end().ends_with(b",") {
                    match it.peek() {
                        Some(n) if !n.text.trim_ascii_start().starts_with(b"*") => {
                            kwtext.extend_from_slice(n.text);
                            end = n.end;
                            it.next();
                        }
                        _ => break,
                    }
                }
                let span = CardSpan {
                    file,
                    line: ln.no,
                    start: ln.start,
                    end,
                };
                cur = self.keyword(path, file, Keyword::parse(&kwtext), span)?;
                continue;
            }
            self.data_line(path, file, &mut cur, &mut pending, ln)?;
        }
        if let Some(p) = pending.take() {
            self.element_record(path, file, &cur, p)?;
        }
        self.close(&mut cur);
        Ok(())
    }

    /// One data line of the current keyword (`pending` holds an element record continued by a
    /// trailing comma).
    fn data_line(
        &mut self,
        path: &Path,
        file: u32,
        cur: &mut Cur,
        pending: &mut Option<Pending>,
        ln: crate::io::lines::Line<'_>,
    ) -> Result<(), ReadError> {
        let text = ln.text;
        let span = CardSpan {
            file,
            line: ln.no,
            start: ln.start,
            end: ln.end,
        };
        match cur {
            Cur::None => {}
            Cur::System => {
                if !text.trim_ascii().is_empty() {
                    self.local_system = true;
                }
            }
            Cur::Node => self.node_line(path, span, text)?,
            Cur::Element { shell, .. } => {
                let need = shell.map(|s| s.1 + 1);
                let continued = text.trim_ascii_end().ends_with(b",");
                let p = pending.get_or_insert(Pending {
                    line: ln.no,
                    start: ln.start,
                    end: ln.end,
                    fields: SmallVec::new(),
                });
                p.end = ln.end;
                for (k, f) in text.split(|&c| c == b',').enumerate() {
                    let f = f.trim_ascii();
                    if f.is_empty() {
                        continue;
                    }
                    let v = std::str::from_utf8(f)
                        .ok()
                        .and_then(|s| s.parse::<u64>().ok())
                        .ok_or_else(|| ReadError::Field {
                            at: loc(path, ln.no, "*ELEMENT"),
                            field: if p.fields.is_empty() {
                                "element label".into()
                            } else {
                                format!("node {} (item {} on the line)", p.fields.len(), k + 1)
                            },
                            expected: "a non-negative integer (element label or node label)".into(),
                            found: shown(f),
                        })?;
                    p.fields.push(v);
                }
                let done = !continued || need.is_some_and(|n| p.fields.len() >= n);
                if done {
                    let p = pending.take().expect("just set");
                    self.element_record(path, file, cur, p)?;
                }
            }
            Cur::Nset { def, generate } => {
                let (d, g) = (*def, *generate);
                let m = set_line(path, ln.no, "*NSET", text, g)?;
                self.budget(path, ln.no, "*NSET", &m)?;
                self.nset_defs[d].members.extend(m);
                self.nset_defs[d].span.end = ln.end;
            }
            Cur::Elset {
                name,
                generate,
                def,
            } => {
                let m = set_line(path, ln.no, "*ELSET", text, *generate)?;
                self.budget(path, ln.no, "*ELSET", &m)?;
                let d = &mut self.elset_defs[*def];
                if d.1.file == file {
                    d.1.end = d.1.end.max(ln.end);
                } else {
                    d.3 = true;
                }
                for x in &m {
                    match *x {
                        Member::Label(l) => d.2.push(l),
                        Member::Range(a, z, st) => d.2.extend((a..=z).step_by(st as usize)),
                        _ => {}
                    }
                }
                match self.elsets.get_mut(name.as_str()) {
                    Some(v) => v.extend(m),
                    None => {
                        self.elsets.insert(name.clone(), m);
                    }
                }
            }
            Cur::Section { sec, got } => {
                let s = &mut self.sections[*sec];
                s.span.end = ln.end;
                if !*got {
                    *got = true;
                    let f = text
                        .split(|&c| c == b',')
                        .next()
                        .unwrap_or_default()
                        .trim_ascii();
                    if !f.is_empty() {
                        let t = parse_f64(f).ok_or_else(|| ReadError::Field {
                            at: loc(path, ln.no, &format!("*{}", s.card)),
                            field: "thickness".into(),
                            expected: "a real number (the shell thickness)".into(),
                            found: shown(f),
                        })?;
                        if !t.is_finite() {
                            return Err(ReadError::NonFinite {
                                at: loc(path, ln.no, &format!("*{}", s.card)),
                                field: "thickness".into(),
                                value: shown(f),
                            });
                        }
                        s.thickness = Some(t);
                    }
                }
            }
            Cur::NodeRefCard { def, mode } => {
                let d = &mut self.nset_defs[*def];
                d.span.end = ln.end;
                let mut fields = text
                    .split(|&c| c == b',')
                    .map(|f| f.trim_ascii())
                    .filter(|f| !f.is_empty());
                match mode {
                    RefMode::First => d.members.extend(fields.next().map(node_member)),
                    RefMode::AfterFirst => d.members.extend(fields.skip(1).map(node_member)),
                    RefMode::Nothing => {}
                    RefMode::Equation { terms_left } => {
                        if *terms_left == 0 {
                            let f = fields.next().unwrap_or_default();
                            let n = std::str::from_utf8(f)
                                .ok()
                                .and_then(|s| s.parse::<u64>().ok());
                            *terms_left = n.filter(|&n| n > 0).ok_or_else(|| ReadError::Field {
                                at: loc(path, ln.no, "*EQUATION"),
                                field: "number of terms".into(),
                                expected: "a positive integer".into(),
                                found: shown(f),
                            })?;
                        } else {
                            let v: Vec<&[u8]> = fields.collect();
                            for t in v.chunks(3) {
                                d.members.push(node_member(t[0]));
                                *terms_left = terms_left.saturating_sub(1);
                            }
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// An INCLUDE / INPUT= file that cannot be read: an error at the including line.
    fn unreadable(&self, e: ReadError, span: CardSpan, card: &str) -> ReadError {
        match e {
            ReadError::Io { path, source } => ReadError::Card {
                at: self.b.sources.location(span, card),
                message: format!(
                    "cannot read the included file {}: {source}; fix the path (relative paths start at the including file's folder)",
                    path.display()
                ),
            },
            other => other,
        }
    }

    /// Data lines read from `*NODE, INPUT=file` (and `*ELEMENT`, `*NSET`, `*ELSET`).
    fn data_file(
        &mut self,
        path: &Path,
        name: &str,
        span: CardSpan,
        mut cur: Cur,
    ) -> Result<Cur, ReadError> {
        let rel = PathBuf::from(name);
        let full = if rel.is_absolute() {
            rel.clone()
        } else {
            path.parent().unwrap_or(Path::new("")).join(&rel)
        };
        let bytes = crate::io::read_bytes(&full).map_err(|e| self.unreadable(e, span, "INPUT="))?;
        let file = self.b.add_file(SourceFile {
            path: full.clone(),
            include_name: Some(rel),
            included_from: Some(span),
            bytes: Vec::new(),
        });
        let mut pending = None;
        let r = (|| {
            for ln in lines(&bytes) {
                let t = ln.text.trim_ascii_start();
                if t.starts_with(b"**") || (t.is_empty() && pending.is_none()) {
                    continue;
                }
                if t.starts_with(b"*") {
                    return Err(ReadError::Card {
                        at: loc(&full, ln.no, "*INPUT"),
                        message: "a file named by INPUT= holds data lines only; move keyword lines to the including deck or use *INCLUDE".into(),
                    });
                }
                self.data_line(&full, file, &mut cur, &mut pending, ln)?;
            }
            if let Some(p) = pending.take() {
                self.element_record(&full, file, &cur, p)?;
            }
            Ok(())
        })();
        self.b.sources.files[file as usize].bytes = bytes;
        r?;
        Ok(cur)
    }

    /// Count `GENERATE` members against [`MAX_GENERATE`] for the whole deck.
    fn budget(
        &mut self,
        path: &Path,
        line: u32,
        card: &str,
        m: &[Member],
    ) -> Result<(), ReadError> {
        for x in m {
            if let Member::Range(a, z, s) = x {
                self.generated += (z - a) / s + 1;
            }
        }
        if self.generated > MAX_GENERATE {
            return Err(ReadError::Card {
                at: loc(path, line, card),
                message: format!("GENERATE lines of this deck expand to more than {MAX_GENERATE} set members; check the ranges"),
            });
        }
        Ok(())
    }

    fn close(&mut self, cur: &mut Cur) {
        *cur = Cur::None;
    }

    fn keyword(
        &mut self,
        path: &Path,
        file: u32,
        kw: Keyword,
        span: CardSpan,
    ) -> Result<Cur, ReadError> {
        self.b.count_card(&kw.name);
        let card = format!("*{}", kw.name);
        let cur = match kw.name.as_str() {
            "NODE" => {
                if let Some(sys) = kw.get("SYSTEM") {
                    if !sys.eq_ignore_ascii_case("R") {
                        self.b.diag(
                            Severity::Warning,
                            span,
                            &card,
                            format!("SYSTEM={sys}: coordinates in a cylindrical or spherical system are read as X, Y, Z (not converted); positions of these nodes are wrong"),
                        );
                    }
                }
                if self.local_system {
                    self.b.diag(
                        Severity::Warning,
                        span,
                        &card,
                        "a *SYSTEM is in effect: coordinates are read as global X, Y, Z (the local system is not applied); positions of these nodes are wrong",
                    );
                }
                if let Some(n) = kw.get("NSET") {
                    self.nsets.entry(n.to_ascii_uppercase()).or_default();
                    // Members are added per node line below (by the current NSET name).
                    self.node_nset = Some(n.to_ascii_uppercase());
                } else {
                    self.node_nset = None;
                }
                Cur::Node
            }
            "ELEMENT" => {
                let Some(ty) = kw.get("TYPE") else {
                    return Err(ReadError::Card {
                        at: loc(path, span.line, &card),
                        message:
                            "*ELEMENT needs TYPE= (for example `*ELEMENT, TYPE=S4R, ELSET=PANEL`)"
                                .into(),
                    });
                };
                let ty = ty.to_ascii_uppercase();
                let shell = shell_type(&ty);
                let elset = kw.get("ELSET").map(|s| s.to_string());
                let pid = match (&elset, shell) {
                    (Some(e), Some(_)) => self.part_of(e, span),
                    _ => 0,
                };
                if shell.is_none() && !self.warned_types.contains(&ty) {
                    self.warned_types.push(ty.clone());
                    let sev = if is_known_other_type(&ty) {
                        Severity::Info
                    } else {
                        Severity::Warning
                    };
                    self.b.diag(sev, span, &card, format!("element type {ty} is not a shell; its elements are kept verbatim and their nodes referenced"));
                }
                Cur::Element {
                    ty,
                    shell,
                    pid,
                    elset: elset.map(|e| e.to_ascii_uppercase()),
                }
            }
            "NSET" => {
                let Some(name) = kw.get("NSET") else {
                    return Err(ReadError::Card {
                        at: loc(path, span.line, &card),
                        message: "*NSET needs NSET=name".into(),
                    });
                };
                let mut members = Vec::new();
                if let Some(e) = kw.get("ELSET") {
                    members.push(Member::ElsetNodes(e.to_ascii_uppercase()));
                }
                self.nset_defs.push(RefDef {
                    card: format!("NSET {}", name.to_ascii_uppercase()),
                    span,
                    members,
                    connector: false,
                });
                Cur::Nset {
                    def: self.nset_defs.len() - 1,
                    generate: kw.flag("GENERATE"),
                }
            }
            "ELSET" => {
                let Some(name) = kw.get("ELSET") else {
                    return Err(ReadError::Card {
                        at: loc(path, span.line, &card),
                        message: "*ELSET needs ELSET=name".into(),
                    });
                };
                self.elset_defs.push((
                    format!("ELSET {}", name.to_ascii_uppercase()),
                    span,
                    Vec::new(),
                    false,
                ));
                Cur::Elset {
                    name: name.to_ascii_uppercase(),
                    generate: kw.flag("GENERATE"),
                    def: self.elset_defs.len() - 1,
                }
            }
            "SHELL SECTION" | "SHELL GENERAL SECTION" | "MEMBRANE SECTION" => {
                let Some(e) = kw.get("ELSET") else {
                    return Err(ReadError::Card {
                        at: loc(path, span.line, &card),
                        message: format!("{card} needs ELSET=name (the elements it applies to)"),
                    });
                };
                let pid = self.part_of(e, span);
                self.sections.push(Section {
                    elset: e.to_ascii_uppercase(),
                    pid,
                    card: kw.name.clone(),
                    span,
                    thickness: None,
                });
                Cur::Section {
                    sec: self.sections.len() - 1,
                    got: false,
                }
            }
            "BOUNDARY" | "CLOAD" | "MPC" | "KINEMATIC COUPLING" | "COUPLING" | "EQUATION" => {
                let mode = match kw.name.as_str() {
                    "MPC" => RefMode::AfterFirst,
                    "EQUATION" => RefMode::Equation { terms_left: 0 },
                    "COUPLING" => RefMode::Nothing,
                    _ => RefMode::First,
                };
                let mut members = Vec::new();
                // `REF NODE=` (parameter keys are read without spaces).
                if let Some(r) = kw.get("REFNODE") {
                    members.push(node_member(r.as_bytes()));
                }
                self.nset_defs.push(RefDef {
                    card: kw.name.clone(),
                    span,
                    members,
                    connector: matches!(
                        kw.name.as_str(),
                        "MPC" | "KINEMATIC COUPLING" | "COUPLING"
                    ),
                });
                Cur::NodeRefCard {
                    def: self.nset_defs.len() - 1,
                    mode,
                }
            }
            "INCLUDE" => {
                let Some(name) = kw.get("INPUT") else {
                    return Err(ReadError::Card {
                        at: loc(path, span.line, &card),
                        message: "*INCLUDE needs INPUT=file".into(),
                    });
                };
                let rel = PathBuf::from(name);
                let full = if rel.is_absolute() {
                    rel.clone()
                } else {
                    path.parent().unwrap_or(Path::new("")).join(&rel)
                };
                let _ = file;
                self.read_file(&full, Some((rel, span)))?;
                Cur::None
            }
            "PART" | "INSTANCE" | "ASSEMBLY" => {
                if !self.warned_types.iter().any(|t| t == "*ASSEMBLY") {
                    self.warned_types.push("*ASSEMBLY".into());
                    self.b.diag(
                        Severity::Warning,
                        span,
                        &card,
                        "parts/instances are read as one flat model: instance positions are not applied and labels must be unique across parts",
                    );
                }
                Cur::None
            }
            "NGEN" | "NFILL" | "NCOPY" | "NMAP" | "ELGEN" | "ELCOPY" | "NODAL THICKNESS" => {
                self.b.diag(
                    Severity::Warning,
                    span,
                    &card,
                    format!("{card} is kept verbatim but not applied (generated or transformed data is not read)"),
                );
                Cur::None
            }
            "SYSTEM" => {
                // A `*SYSTEM` with no data line resets to the global system; one with a data line
                // makes later `*NODE` coordinates local (warned there: not applied).
                self.local_system = false;
                Cur::System
            }
            "TRANSFORM" => {
                self.b.diag(
                    Severity::Warning,
                    span,
                    &card,
                    "*TRANSFORM is kept verbatim but not applied: the local nodal directions it gives its node set are ignored (positions are unaffected)",
                );
                Cur::None
            }
            "RIGID BODY" => {
                // REF NODE=, PIN NSET=, TIE NSET=, ELSET= (parameter keys are read without spaces).
                let mut members = Vec::new();
                if let Some(r) = kw.get("REFNODE") {
                    members.push(node_member(r.as_bytes()));
                }
                for key in ["PINNSET", "TIENSET"] {
                    if let Some(n) = kw.get(key) {
                        members.push(Member::Set(n.to_ascii_uppercase()));
                    }
                }
                if let Some(e) = kw.get("ELSET") {
                    members.push(Member::ElsetNodes(e.to_ascii_uppercase()));
                }
                self.nset_defs.push(RefDef {
                    card: kw.name.clone(),
                    span,
                    members,
                    connector: true,
                });
                Cur::NodeRefCard {
                    def: self.nset_defs.len() - 1,
                    mode: RefMode::Nothing,
                }
            }
            "DISTRIBUTING COUPLING" => {
                // Data lines: `node or node set, weight`.
                self.nset_defs.push(RefDef {
                    card: kw.name.clone(),
                    span,
                    members: Vec::new(),
                    connector: true,
                });
                Cur::NodeRefCard {
                    def: self.nset_defs.len() - 1,
                    mode: RefMode::First,
                }
            }
            n if n.starts_with("CONNECTOR") => {
                if !self.warned_types.iter().any(|t| t == "*CONNECTOR") {
                    self.warned_types.push("*CONNECTOR".into());
                    self.b.diag(
                        Severity::Warning,
                        span,
                        &card,
                        format!("{card} (and other *CONNECTOR cards) is kept verbatim; it names connector elements, whose nodes are referenced through their CONN* element records, not nodes of its own"),
                    );
                }
                Cur::None
            }
            _ => Cur::None,
        };
        if matches!(kw.name.as_str(), "NODE" | "ELEMENT" | "NSET" | "ELSET") {
            if let Some(name) = kw.get("INPUT") {
                return self.data_file(path, name, span, cur);
            }
        }
        Ok(cur)
    }

    fn node_line(&mut self, path: &Path, span: CardSpan, text: &[u8]) -> Result<(), ReadError> {
        let mut f = text.split(|&c| c == b',').map(|s| s.trim_ascii());
        let lt = f.next().unwrap_or_default();
        let label = std::str::from_utf8(lt)
            .ok()
            .and_then(|s| s.parse::<u64>().ok())
            .ok_or_else(|| ReadError::Field {
                at: loc(path, span.line, "*NODE"),
                field: "node label".into(),
                expected: "a non-negative integer".into(),
                found: shown(lt),
            })?;
        let mut v = [0.0f64; 3];
        for (k, name) in ["X", "Y", "Z"].iter().enumerate() {
            let Some(t) = f.next() else { break };
            if t.is_empty() {
                continue;
            }
            v[k] = parse_coord(t, path, span.line, "*NODE", name)?;
        }
        if let Some(n) = &self.node_nset {
            if let Some(m) = self.nsets.get_mut(n) {
                m.push(Member::Label(label));
            }
        }
        self.b.nodes.push(RawNode {
            label,
            pos: glam::DVec3::from_array(v),
            span,
        });
        Ok(())
    }

    fn element_record(
        &mut self,
        path: &Path,
        file: u32,
        cur: &Cur,
        p: Pending,
    ) -> Result<(), ReadError> {
        let Cur::Element {
            ty,
            shell,
            pid,
            elset,
        } = cur
        else {
            return Ok(());
        };
        let span = CardSpan {
            file,
            line: p.line,
            start: p.start,
            end: p.end,
        };
        let card = || format!("*ELEMENT TYPE={ty}");
        if p.fields.is_empty() {
            return Ok(());
        }
        let label = p.fields[0];
        if let Some(e) = elset {
            self.elsets
                .entry(e.clone())
                .or_default()
                .push(Member::Label(label));
        }
        match shell {
            Some((kind, n)) => {
                if p.fields.len() != n + 1 {
                    return Err(ReadError::Card {
                        at: loc(path, p.line, &card()),
                        message: format!(
                            "element {label} has {} node(s); type {ty} needs {n}",
                            p.fields.len() - 1
                        ),
                    });
                }
                let c = kind.corners();
                let nodes: SmallVec<[u64; 4]> = p.fields[1..=c].iter().copied().collect();
                if let Some(k) = nodes.iter().position(|&x| x == 0) {
                    return Err(ReadError::Field {
                        at: loc(path, p.line, &card()),
                        field: format!("node {}", k + 1),
                        expected: "a corner node label (not 0)".into(),
                        found: "0".into(),
                    });
                }
                let mid = p.fields[c + 1..]
                    .iter()
                    .copied()
                    .filter(|&x| x != 0)
                    .collect();
                self.b.shells.push(RawShell {
                    label,
                    kind: *kind,
                    card: card_name(ty),
                    pid: *pid,
                    nodes,
                    mid,
                    thickness: None,
                    span,
                });
            }
            None => {
                let nodes = p.fields[1..].iter().copied().filter(|&x| x != 0).collect();
                self.b.refs.push(RawRef {
                    refs: NodeRefs {
                        card: ty.clone(),
                        id: Some(label),
                        nodes,
                    },
                    connector: is_connector_type(ty),
                    span,
                    element_like: true,
                    elems: None,
                });
            }
        }
        Ok(())
    }

    /// Resolve sets, assign section parts, emit parts and references.
    fn resolve(&mut self) -> Result<(), ReadError> {
        // Elset membership (expanded, with nested sets).
        let mut cache = SetCache::default();
        let mut budget = SetBudget::default();
        let too_many = |sources: &crate::deck::SourceSet, span: CardSpan, card: &str, set: &str| {
            ReadError::Card {
                at: sources.location(span, card),
                message: format!(
                    "set {set} (with the sets it names) expands to more than {MAX_SET_MEMBERS} members in this deck; check sets that name other sets"
                ),
            }
        };
        // Sections: first section containing a shell wins.
        if !self.sections.is_empty() {
            let index: FxMap<u64, usize> = self
                .b
                .shells
                .iter()
                .enumerate()
                .map(|(i, s)| (s.label, i))
                .collect();
            let mut assigned = vec![false; self.b.shells.len()];
            for si in 0..self.sections.len() {
                let name = self.sections[si].elset.clone();
                let pid = self.sections[si].pid;
                let labels =
                    expand(&self.elsets, &name, &mut cache, &mut budget).map_err(|()| {
                        let s = &self.sections[si];
                        too_many(&self.b.sources, s.span, &format!("*{}", s.card), &name)
                    })?;
                for &l in labels.iter() {
                    if let Some(&i) = index.get(&l) {
                        if !assigned[i] {
                            assigned[i] = true;
                            self.b.shells[i].pid = pid;
                        }
                    }
                }
            }
        }
        // Parts.
        for (i, name) in self.part_names.iter().enumerate() {
            let id = i as u64 + 1;
            let sec = self.sections.iter().find(|s| s.pid == id);
            self.b.parts.push(RawPart {
                part: Part {
                    id: PartId(id),
                    name: Some(name.clone()),
                    thickness: sec.and_then(|s| s.thickness),
                    card: sec
                        .map(|s| s.card.clone())
                        .unwrap_or_else(|| "ELSET".into()),
                },
                span: sec.map(|s| s.span).unwrap_or(self.part_span[i]),
            });
        }
        // Element sets that list elements: a remesh rewrites them with the new elements
        // (`INPUT=` data in another file: the set cannot be rewritten, so it pins its elements).
        for (card, span, labels, input) in std::mem::take(&mut self.elset_defs) {
            if labels.is_empty() {
                continue;
            }
            self.b.refs.push(RawRef {
                refs: NodeRefs {
                    card,
                    id: None,
                    nodes: Vec::new(),
                },
                connector: false,
                span,
                element_like: false,
                elems: Some(ElemRefs {
                    elements: labels,
                    rule: if input {
                        ElemRule::Fixed
                    } else {
                        ElemRule::List
                    },
                }),
            });
        }
        // Node references: register every *NSET's members first (sets may name later sets).
        let defs = std::mem::take(&mut self.nset_defs);
        for d in &defs {
            if let Some(name) = d.card.strip_prefix("NSET ") {
                self.nsets
                    .entry(name.to_string())
                    .or_default()
                    .extend(d.members.iter().cloned());
            }
        }
        let mut elem_nodes: Option<FxMap<u64, Vec<u64>>> = None;
        let mut ncache = SetCache::default();
        let (nsets, elsets, b) = (&self.nsets, &self.elsets, &mut self.b);
        for d in defs {
            let mut nodes = Vec::new();
            for m in &d.members {
                match m {
                    Member::Label(l) => nodes.push(*l),
                    Member::Range(a, z, s) => nodes.extend((*a..=*z).step_by(*s as usize)),
                    Member::Set(n) => {
                        let sub = expand(nsets, n, &mut ncache, &mut budget)
                            .and_then(|v| budget.take(v.len()).map(|()| v))
                            .map_err(|()| too_many(&b.sources, d.span, &ref_card(&d.card), n))?;
                        nodes.extend_from_slice(&sub);
                    }
                    Member::ElsetNodes(e) => {
                        let map = elem_nodes.get_or_insert_with(|| {
                            let mut m: FxMap<u64, Vec<u64>> = FxMap::default();
                            for s in &b.shells {
                                m.insert(s.label, s.nodes.iter().chain(&s.mid).copied().collect());
                            }
                            for r in &b.refs {
                                if let Some(id) = r.refs.id {
                                    m.insert(id, r.refs.nodes.clone());
                                }
                            }
                            m
                        });
                        let card = ref_card(&d.card);
                        let labels = expand(elsets, e, &mut cache, &mut budget)
                            .map_err(|()| too_many(&b.sources, d.span, &card, e))?;
                        for l in labels.iter() {
                            if let Some(ns) = map.get(l) {
                                budget
                                    .take(ns.len())
                                    .map_err(|()| too_many(&b.sources, d.span, &card, e))?;
                                nodes.extend_from_slice(ns);
                            }
                        }
                    }
                }
            }
            b.refs.push(RawRef {
                refs: NodeRefs {
                    card: d.card,
                    id: None,
                    nodes,
                },
                connector: d.connector,
                span: d.span,
                element_like: false,
                elems: None,
            });
        }
        Ok(())
    }
}

/// The keyword of a reference definition's card name (`NSET FIXED` → `*NSET`).
fn ref_card(card: &str) -> String {
    match card.strip_prefix("NSET ") {
        Some(_) => "*NSET".into(),
        None => format!("*{card}"),
    }
}

/// Expanded set members: shared, so a set named many times is not copied per lookup.
type SetCache = FxMap<String, Rc<[u64]>>;

/// Set members produced by all set expansions of a deck so far (bounded by [`MAX_SET_MEMBERS`]).
#[derive(Default)]
struct SetBudget {
    used: u64,
}

impl SetBudget {
    /// Count `n` more members; `Err(())` when the deck's total passes [`MAX_SET_MEMBERS`].
    fn take(&mut self, n: usize) -> Result<(), ()> {
        self.used = self.used.saturating_add(n as u64);
        if self.used > MAX_SET_MEMBERS {
            Err(())
        } else {
            Ok(())
        }
    }
}

/// Expand a set name to labels (nested sets followed up to 16 levels; unknown names are empty;
/// a set naming itself, directly or through others, skips the repeated name).
/// Every member produced counts against `budget`; `Err(())` when it runs out.
fn expand(
    sets: &FxMap<String, Vec<Member>>,
    name: &str,
    cache: &mut SetCache,
    budget: &mut SetBudget,
) -> Result<Rc<[u64]>, ()> {
    expand_in(sets, name, cache, &mut Vec::new(), budget)
}

fn expand_in<'a>(
    sets: &'a FxMap<String, Vec<Member>>,
    name: &'a str,
    cache: &mut SetCache,
    open: &mut Vec<&'a str>,
    budget: &mut SetBudget,
) -> Result<Rc<[u64]>, ()> {
    if let Some(v) = cache.get(name) {
        return Ok(v.clone());
    }
    if open.len() > 16 || open.contains(&name) {
        return Ok(Rc::from(Vec::new()));
    }
    open.push(name);
    let mut out = Vec::new();
    if let Some(ms) = sets.get(name) {
        for m in ms {
            match m {
                Member::Label(l) => {
                    budget.take(1)?;
                    out.push(*l);
                }
                Member::Range(a, z, s) => {
                    budget.take(((z - a) / s + 1) as usize)?;
                    out.extend((*a..=*z).step_by(*s as usize));
                }
                Member::Set(n) => {
                    let sub = expand_in(sets, n, cache, open, budget)?;
                    budget.take(sub.len())?;
                    out.extend_from_slice(&sub);
                }
                Member::ElsetNodes(_) => {}
            }
        }
    }
    open.pop();
    let out: Rc<[u64]> = Rc::from(out);
    cache.insert(name.to_string(), out.clone());
    Ok(out)
}

/// Members of one `*NSET` / `*ELSET` data line.
fn set_line(
    path: &Path,
    line: u32,
    card: &str,
    text: &[u8],
    generate: bool,
) -> Result<Vec<Member>, ReadError> {
    let fields: Vec<&[u8]> = text
        .split(|&c| c == b',')
        .map(|s| s.trim_ascii())
        .filter(|s| !s.is_empty())
        .collect();
    if generate {
        let num = |k: usize, name: &str| -> Result<u64, ReadError> {
            let f = fields.get(k).copied().unwrap_or_default();
            std::str::from_utf8(f)
                .ok()
                .and_then(|s| s.parse::<u64>().ok())
                .ok_or_else(|| ReadError::Field {
                    at: loc(path, line, card),
                    field: name.into(),
                    expected: "a non-negative integer (GENERATE lines are `first, last, step`)"
                        .into(),
                    found: shown(f),
                })
        };
        let a = num(0, "first")?;
        let z = num(1, "last")?;
        let s = if fields.len() > 2 { num(2, "step")? } else { 1 };
        if s == 0 || z < a || (z - a) / s > MAX_GENERATE {
            return Err(ReadError::Card {
                at: loc(path, line, card),
                message: format!("GENERATE {a}, {z}, {s}: needs first <= last, step >= 1 and at most {MAX_GENERATE} members"),
            });
        }
        return Ok(vec![Member::Range(a, z, s)]);
    }
    Ok(fields
        .iter()
        .map(|f| {
            match std::str::from_utf8(f)
                .ok()
                .and_then(|s| s.parse::<u64>().ok())
            {
                Some(n) => Member::Label(n),
                None => Member::Set(
                    String::from_utf8_lossy(f)
                        .trim_matches('"')
                        .to_ascii_uppercase(),
                ),
            }
        })
        .collect())
}

/// Read an Abaqus input deck (and its INCLUDEs).
pub fn read(path: &Path) -> Result<Deck, ReadError> {
    let mut r = Reader::default();
    r.read_file(path, None)?;
    r.resolve()?;
    r.b.finish(Format::Abaqus, DeckStyle::Abaqus)
}

// ---------------------------------------------------------------------------------------------
// Writing.
// ---------------------------------------------------------------------------------------------

/// A node's data line (unchecked: export writes what the view holds).
fn push_node_line(out: &mut Vec<u8>, label: u64, p: glam::DVec3, eol: &[u8]) {
    use std::io::Write;
    let _ = write!(out, "{label}, ");
    push_f64(out, p.x);
    out.extend_from_slice(b", ");
    push_f64(out, p.y);
    out.extend_from_slice(b", ");
    push_f64(out, p.z);
    out.extend_from_slice(eol);
}

/// A node's data line; a non-finite position is an error naming the node.
fn node_line(out: &mut Vec<u8>, label: u64, p: glam::DVec3, eol: &[u8]) -> Result<(), WriteError> {
    if !p.is_finite() {
        return Err(WriteError::Unsupported {
            format: "Abaqus".into(),
            message: format!(
                "node {label} has a non-finite position {p}; fix the stage that moved it"
            ),
        });
    }
    push_node_line(out, label, p, eol);
    Ok(())
}

fn elem_line(out: &mut Vec<u8>, label: u64, nodes: impl Iterator<Item = u64>, eol: &[u8]) {
    use std::io::Write;
    let _ = write!(out, "{label}");
    for n in nodes {
        let _ = write!(out, ", {n}");
    }
    out.extend_from_slice(eol);
}

/// The line terminator a span ends with (`\r\n`, `\n`, or none at the end of a file).
fn span_eol(text: &[u8]) -> &'static [u8] {
    if text.ends_with(b"\r\n") {
        b"\r\n"
    } else if text.ends_with(b"\n") {
        b"\n"
    } else {
        b""
    }
}

/// A file's line ending (`\r\n` when its first line has one).
fn eol_of(bytes: &[u8]) -> &'static [u8] {
    match memchr::memchr(b'\n', bytes) {
        Some(i) if i > 0 && bytes[i - 1] == b'\r' => b"\r\n",
        _ => b"\n",
    }
}

/// The label of node `k` (0-based, corners then mid-side nodes) of element `elem`; a deleted
/// node is an error naming both.
fn node_label_of(w: &hecs::World, n: hecs::Entity, elem: u64, k: usize) -> Result<u64, WriteError> {
    w.get::<&NodeLabel>(n)
        .map(|l| l.0)
        .map_err(|_| WriteError::Unsupported {
            format: "Abaqus".into(),
            message: format!(
                "element {elem} uses a node that was deleted (its node {}); delete or reconnect the element first",
                k + 1
            ),
        })
}

/// Where new blocks go in the main file: after the last `*ELEMENT` block, else after the last
/// `*NODE` block, else before the first `*STEP`, else at the end.
fn insertion_point(bytes: &[u8]) -> u64 {
    let (mut last_elem, mut last_node, mut step) = (None, None, None);
    let mut cur = "";
    let mut block_end = 0u64;
    let flush = |cur: &str, end: u64, le: &mut Option<u64>, lnode: &mut Option<u64>| match cur {
        "ELEMENT" => *le = Some(end),
        "NODE" => *lnode = Some(end),
        _ => {}
    };
    for ln in lines(bytes) {
        let t = ln.text.trim_ascii_start();
        if t.starts_with(b"**") {
            continue;
        }
        if t.starts_with(b"*") {
            flush(cur, block_end, &mut last_elem, &mut last_node);
            let kw = Keyword::parse(t);
            cur = match kw.name.as_str() {
                "ELEMENT" => "ELEMENT",
                "NODE" => "NODE",
                _ => "",
            };
            if kw.name == "STEP" && step.is_none() {
                step = Some(ln.start);
            }
            block_end = ln.end;
        } else if !t.is_empty() {
            block_end = ln.end;
        }
    }
    flush(cur, block_end, &mut last_elem, &mut last_node);
    last_elem
        .or(last_node)
        .or(step)
        .unwrap_or(bytes.len() as u64)
}

/// A new shell to write: label, element type, part id, node labels.
type NewShell = (u64, String, u64, Vec<u64>);

/// [`Modified`] `*ELSET` blocks (a remesh replaced elements they list): the keyword line is
/// kept without its `GENERATE` parameter, the set names among the members are kept, and the
/// element labels are written out, 16 a line. Comment lines inside the block are not kept.
fn elset_edits(deck: &Deck, edits: &mut Vec<Edit>) {
    let cards = patch::modified_elem_refs(deck);
    for (span, e) in cards {
        let Ok(r) = deck.world.get::<&ElemRefs>(e) else {
            continue;
        };
        if r.rule != ElemRule::List {
            continue;
        }
        let orig = deck.sources.text(span);
        let eol = eol_of(orig);
        let mut t = Vec::with_capacity(orig.len());
        let mut generate = false;
        let mut names: Vec<Vec<u8>> = Vec::new();
        for (k, l) in crate::io::lines::lines(orig).enumerate() {
            if k == 0 {
                // `*ELSET, ELSET=A, GENERATE` -> `*ELSET, ELSET=A`
                let parts: Vec<&[u8]> = l.text.split(|&c| c == b',').collect();
                for (i, p) in parts.iter().enumerate() {
                    if i > 0 && p.trim_ascii().eq_ignore_ascii_case(b"GENERATE") {
                        generate = true;
                        continue;
                    }
                    if i > 0 {
                        t.push(b',');
                    }
                    t.extend_from_slice(p);
                }
                t.extend_from_slice(eol);
                continue;
            }
            if generate || l.text.starts_with(b"**") {
                continue;
            }
            for f in l.text.split(|&c| c == b',').map(|f| f.trim_ascii()) {
                if !f.is_empty() && !f.iter().all(u8::is_ascii_digit) {
                    names.push(f.to_vec());
                }
            }
        }
        let mut items: Vec<Vec<u8>> = names;
        items.extend(r.elements.iter().map(|l| l.to_string().into_bytes()));
        for row in items.chunks(16) {
            for (i, x) in row.iter().enumerate() {
                if i > 0 {
                    t.extend_from_slice(b", ");
                }
                t.extend_from_slice(x);
            }
            t.extend_from_slice(eol);
        }
        if !orig.ends_with(b"\n") {
            while matches!(t.last(), Some(b'\n' | b'\r')) {
                t.pop();
            }
        }
        edits.push(Edit::replace(span, t));
    }
}

/// Write the deck back, patching the original text.
pub fn write_deck(deck: &Deck, out: &Path) -> Result<WriteReport, WriteError> {
    let w = &deck.world;
    let mut edits = Vec::new();
    let mut deleted = deck.deleted.clone();
    deleted.sort();
    deleted.dedup();
    for s in deleted {
        edits.push(Edit::delete(s));
    }
    // A rewritten span keeps its own line terminator (none on an unterminated last line).
    let file_eol = |span: CardSpan| span_eol(deck.sources.text(span));
    for (l, p, s, _) in w
        .query::<(&NodeLabel, &Position, &Source, &Modified)>()
        .iter()
    {
        let mut t = Vec::new();
        node_line(&mut t, l.0, p.0, file_eol(s.0))?;
        edits.push(Edit::replace(s.0, t));
    }
    for (l, sh, s, _) in w.query::<(&ElemLabel, &Shell, &Source, &Modified)>().iter() {
        let mut t = Vec::new();
        let labels = sh
            .nodes
            .iter()
            .chain(&sh.mid)
            .enumerate()
            .map(|(k, &e)| node_label_of(w, e, l.0, k))
            .collect::<Result<Vec<u64>, _>>()?;
        elem_line(&mut t, l.0, labels.into_iter(), file_eol(s.0));
        edits.push(Edit::replace(s.0, t));
    }
    elset_edits(deck, &mut edits);
    // New nodes and shells.
    let mut new_nodes: Vec<(u64, glam::DVec3)> = w
        .query::<(&NodeLabel, &Position, hecs::Without<(), &Source>)>()
        .iter()
        .map(|(l, p, _)| (l.0, p.0))
        .collect();
    new_nodes.sort_by_key(|n| n.0);
    let new_shells: Result<Vec<NewShell>, WriteError> = w
        .query::<(
            &ElemLabel,
            &Shell,
            Option<&PartId>,
            hecs::Without<(), &Source>,
        )>()
        .iter()
        .map(|(l, s, p, _)| {
            let card = String::from_utf8_lossy(&s.card).into_owned();
            let ty = match shell_type(&card) {
                Some((k, n)) if k.corners() == s.nodes.len() && n == s.nodes.len() => card,
                _ if s.nodes.len() == 3 => "S3".to_string(),
                _ => "S4".to_string(),
            };
            Ok((
                l.0,
                ty,
                p.map(|p| p.0).unwrap_or(0),
                s.nodes
                    .iter()
                    .enumerate()
                    .map(|(k, &e)| node_label_of(w, e, l.0, k))
                    .collect::<Result<_, _>>()?,
            ))
        })
        .collect();
    let mut new_shells = new_shells?;
    new_shells.sort_by_key(|s| s.0);
    if !new_nodes.is_empty() || !new_shells.is_empty() {
        let main = &deck.sources.files[0].bytes;
        let eol = eol_of(main);
        let at = insertion_point(main);
        let mut t = Vec::new();
        if at > 0 && main.get(at as usize - 1) != Some(&b'\n') {
            t.extend_from_slice(eol);
        }
        if !new_nodes.is_empty() {
            t.extend_from_slice(b"*NODE");
            t.extend_from_slice(eol);
            for (l, p) in &new_nodes {
                node_line(&mut t, *l, *p, eol)?;
            }
        }
        let mut groups: BTreeMap<(u64, String), Vec<usize>> = BTreeMap::new();
        for (i, s) in new_shells.iter().enumerate() {
            groups.entry((s.2, s.1.clone())).or_default().push(i);
        }
        for ((pid, ty), idx) in groups {
            let name = deck
                .model
                .parts
                .get(&pid)
                .and_then(|&e| w.get::<&Part>(e).ok().and_then(|p| p.name.clone()))
                .or_else(|| (pid != 0).then(|| format!("PART_{pid}")));
            match name {
                Some(n) => {
                    t.extend_from_slice(format!("*ELEMENT, TYPE={ty}, ELSET={n}").as_bytes())
                }
                None => t.extend_from_slice(format!("*ELEMENT, TYPE={ty}").as_bytes()),
            }
            t.extend_from_slice(eol);
            for i in idx {
                let s = &new_shells[i];
                elem_line(&mut t, s.0, s.3.iter().copied(), eol);
            }
        }
        edits.push(Edit::insert(0, at, t));
    }
    patch::write_tree(deck, patch::apply(&deck.sources, edits), out)
}

/// Export the shells of a view as a new Abaqus file: `*NODE`, then one `*ELEMENT` block per
/// (part, type) with `ELSET=PART_<id>` (types S3 / S4; labels kept).
pub fn export(view: &SurfaceView) -> Vec<u8> {
    let mut out = Vec::with_capacity(64 + view.positions.len() * 48 + view.elems.len() * 32);
    out.extend_from_slice(b"*HEADING\nwritten by orphan-remesh\n*NODE\n");
    for (p, &l) in view.positions.iter().zip(&view.node_labels) {
        push_node_line(&mut out, l, *p, b"\n");
    }
    let mut groups: BTreeMap<(u64, bool), Vec<usize>> = BTreeMap::new();
    for (i, f) in view.elems.iter().enumerate() {
        groups
            .entry((view.parts[i], !f.is_tria()))
            .or_default()
            .push(i);
    }
    for ((pid, quad), idx) in groups {
        let ty = if quad { "S4" } else { "S3" };
        out.extend_from_slice(format!("*ELEMENT, TYPE={ty}, ELSET=PART_{pid}\n").as_bytes());
        for i in idx {
            elem_line(
                &mut out,
                view.elem_labels[i],
                view.elems[i]
                    .corners()
                    .iter()
                    .map(|n| view.node_labels[n.idx()]),
                b"\n",
            );
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keyword_lines_parse_in_any_case_and_spacing() {
        let k = Keyword::parse(b"*Element, type = s4r ,ELSET=Panel");
        assert_eq!(k.name, "ELEMENT");
        assert_eq!(k.get("TYPE"), Some("s4r"));
        assert_eq!(k.get("ELSET"), Some("Panel"));
        let k = Keyword::parse(b"*shell   section, elset=A, material=STEEL");
        assert_eq!(k.name, "SHELL SECTION");
    }

    #[test]
    fn new_blocks_go_after_the_last_element_block() {
        let deck = b"*NODE\n1,0,0,0\n*ELEMENT,TYPE=S3\n1,1,2,3\n** c\n*STEP\n*END STEP\n";
        let at = insertion_point(deck) as usize;
        assert_eq!(&deck[..at], b"*NODE\n1,0,0,0\n*ELEMENT,TYPE=S3\n1,1,2,3\n");
    }
}
