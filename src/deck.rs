//! A deck: the ECS world read from one input (and its INCLUDE tree), the untouched source text of
//! every file, and what the readers noticed.
//!
//! Losslessness works by keeping each file's bytes and, for every node, element, part and
//! reference, the byte span of the card it came from ([`Source`]). A writer in the deck's own
//! format copies the original bytes and only replaces the spans of modified entities, drops the
//! spans of deleted ones and inserts cards for new ones (see [`crate::io::patch`]). Nothing changed
//! means the output is the input, byte for byte.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use hecs::{Entity, World};
use serde::Serialize;
use smallvec::SmallVec;

use crate::error::{Diagnostic, Location, ReadError, Severity};
use crate::model::*;

/// Input/output file formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Format {
    /// Nastran bulk data (`.bdf`, `.nas`, `.dat`, `.blk`, `.bulk`, `.fem`).
    Nastran,
    /// LS-DYNA keyword (`.k`, `.key`, `.dyn`).
    LsDyna,
    /// Abaqus input (`.inp`).
    Abaqus,
    /// STL, ASCII or binary.
    Stl,
    /// Wavefront OBJ.
    Obj,
    /// OFF.
    Off,
    /// Legacy VTK unstructured grid (write only).
    Vtk,
    /// VTK XML unstructured grid (write only).
    Vtu,
}

impl Format {
    /// Formats that carry deck cards (labels, parts, connectors).
    pub fn is_deck(self) -> bool {
        matches!(self, Format::Nastran | Format::LsDyna | Format::Abaqus)
    }
}

/// Nastran field format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum NastranField {
    /// 8-character fields.
    #[default]
    Small,
    /// 16-character fields (`GRID*`).
    Large,
    /// Comma-separated.
    Free,
}

/// LS-DYNA keyword data format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum DynaField {
    /// Standard fixed columns (`*NODE` i8 + 3×e16 + 2×i8, `*ELEMENT_SHELL` 10×i8).
    #[default]
    Fixed,
    /// Comma-separated free format.
    Comma,
    /// Long format (`*KEYWORD LONG=Y` or `+` suffix): 20-character fields.
    Long,
}

/// How the deck writes its cards, so new cards are written the same way.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case", tag = "format")]
pub enum DeckStyle {
    Nastran {
        nodes: NastranField,
        elements: NastranField,
    },
    LsDyna {
        nodes: DynaField,
        elements: DynaField,
    },
    Abaqus,
    Stl {
        binary: bool,
    },
    Obj,
    Off,
}

/// One file of the deck.
#[derive(Clone, Debug)]
pub struct SourceFile {
    /// The path as opened.
    pub path: PathBuf,
    /// For an INCLUDE: the path exactly as the including card wrote it (relative to the including
    /// file's folder unless absolute), so `convert` writes it next to the output. `None` for the main file.
    pub include_name: Option<PathBuf>,
    /// For an INCLUDE: the including file and the card's span.
    pub included_from: Option<CardSpan>,
    /// The file's bytes, untouched.
    pub bytes: Vec<u8>,
}

/// All files of a deck; `files[0]` is the main file.
#[derive(Clone, Debug, Default)]
pub struct SourceSet {
    pub files: Vec<SourceFile>,
}

impl SourceSet {
    /// Path of file `i`.
    pub fn path(&self, i: u32) -> &Path {
        &self.files[i as usize].path
    }
    /// Location of a span, with the card name given.
    pub fn location(&self, span: CardSpan, card: &str) -> Location {
        Location {
            file: self
                .files
                .get(span.file as usize)
                .map(|f| f.path.clone())
                .unwrap_or_default(),
            line: span.line,
            card: card.to_string(),
        }
    }
    /// The bytes of a span.
    pub fn text(&self, span: CardSpan) -> &[u8] {
        &self.files[span.file as usize].bytes[span.start as usize..span.end as usize]
    }
    /// Total bytes over all files.
    pub fn total_bytes(&self) -> u64 {
        self.files.iter().map(|f| f.bytes.len() as u64).sum()
    }
}

/// A read deck.
pub struct Deck {
    pub format: Format,
    pub style: DeckStyle,
    pub world: World,
    pub model: Model,
    pub sources: SourceSet,
    /// Non-fatal findings (unknown cards kept verbatim, unknown element types, ...).
    pub diagnostics: Vec<Diagnostic>,
    /// Count of every card / keyword seen, upper case.
    pub card_counts: BTreeMap<String, u64>,
    /// Spans of cards whose entities were deleted since reading.
    pub deleted: Vec<CardSpan>,
}

impl Deck {
    /// Number of node entities.
    pub fn node_count(&self) -> usize {
        self.model.nodes.len()
    }
    /// Number of shell element entities.
    pub fn shell_count(&self) -> usize {
        self.model.elements.len()
    }
    /// Delete a shell element: its card is dropped on write.
    pub fn delete_element(&mut self, e: Entity) {
        if let Ok(lab) = self.world.get::<&ElemLabel>(e).map(|l| l.0) {
            self.model.elements.remove(&lab);
        }
        if let Ok(src) = self.world.get::<&Source>(e).map(|s| s.0) {
            self.deleted.push(src);
        }
        let _ = self.world.despawn(e);
    }
    /// Delete a node (the caller makes sure nothing uses it).
    pub fn delete_node(&mut self, e: Entity) {
        if let Ok(lab) = self.world.get::<&NodeLabel>(e).map(|l| l.0) {
            self.model.nodes.remove(&lab);
        }
        if let Ok(src) = self.world.get::<&Source>(e).map(|s| s.0) {
            self.deleted.push(src);
        }
        let _ = self.world.despawn(e);
    }
    /// Add a new node above the deck's labels; returns its entity. (Labels are at most
    /// [`MAX_LABEL`], so this cannot overflow for any deck that was read.)
    pub fn add_node(&mut self, pos: glam::DVec3) -> Entity {
        self.add_node_labelled(self.model.max_node_label + 1, pos)
    }
    /// Add a new shell element above the deck's labels; returns its entity.
    pub fn add_shell(
        &mut self,
        kind: ShellKind,
        card: CardName,
        pid: u64,
        nodes: &[Entity],
    ) -> Entity {
        self.add_shell_labelled(self.model.max_elem_label + 1, kind, card, pid, nodes)
    }
    /// Add a new node with a given label (the caller checked that the label is free and at
    /// most [`MAX_LABEL`]); the deck's largest node label is raised to it when above.
    pub fn add_node_labelled(&mut self, label: u64, pos: glam::DVec3) -> Entity {
        self.model.max_node_label = self.model.max_node_label.max(label);
        let e = self.world.spawn((NodeLabel(label), Position(pos)));
        self.model.nodes.insert(label, e);
        e
    }
    /// Add a new shell element with a given label (the caller checked that the label is free
    /// and at most [`MAX_LABEL`]); the deck's largest element label is raised to it when above.
    pub fn add_shell_labelled(
        &mut self,
        label: u64,
        kind: ShellKind,
        card: CardName,
        pid: u64,
        nodes: &[Entity],
    ) -> Entity {
        self.model.max_elem_label = self.model.max_elem_label.max(label);
        let e = self.world.spawn((
            ElemLabel(label),
            Shell {
                kind,
                card,
                nodes: nodes.iter().copied().collect(),
                mid: Default::default(),
            },
            PartId(pid),
        ));
        self.model.elements.insert(label, e);
        e
    }
    /// [`Deck::add_node_labelled`] for many: new nodes labelled `start`, `start + 1`, ... at
    /// `pos`, in order (one batch spawn); returns their entities.
    pub fn add_nodes_labelled(&mut self, start: u64, pos: &[glam::DVec3]) -> Vec<Entity> {
        let ents: Vec<Entity> = self
            .world
            .spawn_batch(
                pos.iter()
                    .enumerate()
                    .map(|(k, &p)| (NodeLabel(start + k as u64), Position(p))),
            )
            .collect();
        index_labels(
            &mut self.model.nodes,
            &mut self.model.max_node_label,
            start,
            &ents,
        );
        ents
    }
    /// [`Deck::add_shell_labelled`] for many: new shells labelled `start`, `start + 1`, ...
    /// (kind, card, part id, corner nodes), in order (one batch spawn); returns their entities.
    pub fn add_shells_labelled(
        &mut self,
        start: u64,
        shells: impl ExactSizeIterator<Item = (ShellKind, CardName, u64, SmallVec<[Entity; 4]>)>,
    ) -> Vec<Entity> {
        let ents: Vec<Entity> = self
            .world
            .spawn_batch(shells.enumerate().map(|(k, (kind, card, pid, nodes))| {
                (
                    ElemLabel(start + k as u64),
                    Shell {
                        kind,
                        card,
                        nodes,
                        mid: Default::default(),
                    },
                    PartId(pid),
                )
            }))
            .collect();
        index_labels(
            &mut self.model.elements,
            &mut self.model.max_elem_label,
            start,
            &ents,
        );
        ents
    }
    /// Move a node: it is marked modified and its card re-emitted on write.
    pub fn move_node(&mut self, e: Entity, pos: glam::DVec3) {
        if let Ok(mut p) = self.world.get::<&mut Position>(e) {
            p.0 = pos;
        }
        let _ = self.world.insert_one(e, Modified);
    }
    /// True when nothing was changed since reading.
    pub fn is_unchanged(&self) -> bool {
        self.deleted.is_empty()
            && self.world.query::<&Modified>().iter().next().is_none()
            && self
                .world
                .query::<(&NodeLabel, hecs::Without<(), &Source>)>()
                .iter()
                .next()
                .is_none()
            && self
                .world
                .query::<(&ElemLabel, hecs::Without<(), &Source>)>()
                .iter()
                .next()
                .is_none()
    }
    /// Info/warning lines for the user.
    pub fn warnings(&self) -> impl Iterator<Item = &Diagnostic> {
        self.diagnostics
            .iter()
            .filter(|d| d.severity >= Severity::Warning)
    }
}

/// The largest node or element label a deck may use (2^62): new labels are numbered above the
/// deck's largest, and must not overflow.
pub const MAX_LABEL: u64 = 1 << 62;

/// Label → position in a reader's array, built once: a direct table when the labels are dense
/// (the usual case: a deck numbers its nodes 1..n with few gaps), a sorted array otherwise.
struct LabelIndex {
    min: u64,
    /// `label - min` → index, `u32::MAX` for none (dense case).
    dense: Vec<u32>,
    /// (label, index) sorted by label (sparse case).
    sorted: Vec<(u64, u32)>,
}

impl LabelIndex {
    /// Build the index; `Err((first, second))` gives the positions of the first duplicate label
    /// found (second = the later definition with the lowest position).
    fn build(labels: impl Iterator<Item = u64> + Clone) -> Result<LabelIndex, (usize, usize)> {
        let n = labels.clone().count();
        let (min, max) = labels
            .clone()
            .fold((u64::MAX, 0u64), |(a, b), l| (a.min(l), b.max(l)));
        if n == 0 {
            return Ok(LabelIndex {
                min: 0,
                dense: Vec::new(),
                sorted: Vec::new(),
            });
        }
        let span = max - min;
        if span <= 4 * n as u64 + 1024 {
            let mut dense = vec![u32::MAX; span as usize + 1];
            for (i, l) in labels.enumerate() {
                let slot = &mut dense[(l - min) as usize];
                if *slot != u32::MAX {
                    return Err((*slot as usize, i));
                }
                *slot = i as u32;
            }
            Ok(LabelIndex {
                min,
                dense,
                sorted: Vec::new(),
            })
        } else {
            let mut sorted: Vec<(u64, u32)> =
                labels.enumerate().map(|(i, l)| (l, i as u32)).collect();
            sorted.sort_unstable();
            let dup = sorted
                .windows(2)
                .filter(|w| w[0].0 == w[1].0)
                .map(|w| (w[0].1 as usize, w[1].1 as usize))
                .min_by_key(|p| p.1);
            match dup {
                Some(d) => Err(d),
                None => Ok(LabelIndex {
                    min,
                    dense: Vec::new(),
                    sorted,
                }),
            }
        }
    }

    /// Position of `label`, if defined.
    #[inline]
    fn get(&self, label: u64) -> Option<u32> {
        if !self.dense.is_empty() {
            let k = label.checked_sub(self.min)? as usize;
            self.dense.get(k).copied().filter(|&i| i != u32::MAX)
        } else {
            self.sorted
                .binary_search_by_key(&label, |p| p.0)
                .ok()
                .map(|k| self.sorted[k].1)
        }
    }
}

/// What readers fill; [`DeckBuilder::finish`] checks it and builds the world.
#[derive(Default)]
pub struct DeckBuilder {
    pub sources: SourceSet,
    pub nodes: Vec<RawNode>,
    pub shells: Vec<RawShell>,
    pub parts: Vec<RawPart>,
    pub refs: Vec<RawRef>,
    pub diagnostics: Vec<Diagnostic>,
    pub card_counts: BTreeMap<String, u64>,
}

impl DeckBuilder {
    /// Add a file; returns its index for [`CardSpan::file`].
    pub fn add_file(&mut self, f: SourceFile) -> u32 {
        self.sources.files.push(f);
        (self.sources.files.len() - 1) as u32
    }
    /// Count a card by name (upper-cased by the caller).
    pub fn count_card(&mut self, name: &str) {
        if let Some(c) = self.card_counts.get_mut(name) {
            *c += 1;
        } else {
            self.card_counts.insert(name.to_string(), 1);
        }
    }
    /// Record a diagnostic.
    pub fn diag(
        &mut self,
        severity: Severity,
        span: CardSpan,
        card: &str,
        message: impl Into<String>,
    ) {
        let at = self.sources.location(span, card);
        self.diagnostics.push(Diagnostic {
            severity,
            at,
            message: message.into(),
        });
    }

    /// Check labels and references, then build the world.
    ///
    /// Errors: duplicate node / element labels, non-finite coordinates, shells naming undefined
    /// nodes. A non-shell card naming an undefined node is a warning.
    pub fn finish(self, format: Format, style: DeckStyle) -> Result<Deck, ReadError> {
        let DeckBuilder {
            sources,
            nodes,
            shells,
            parts,
            refs,
            mut diagnostics,
            card_counts,
        } = self;
        let mut world = World::new();
        let mut model = Model::default();

        // Nodes.
        for n in &nodes {
            if !n.pos.is_finite() {
                let axis = ["X", "Y", "Z"][[n.pos.x, n.pos.y, n.pos.z]
                    .iter()
                    .position(|v| !v.is_finite())
                    .unwrap_or(0)];
                return Err(ReadError::NonFinite {
                    at: sources.location(n.span, "node"),
                    field: axis.to_string(),
                    value: format!("{}", n.pos),
                });
            }
        }
        if let Some(n) = nodes.iter().find(|n| n.label > MAX_LABEL) {
            return Err(ReadError::Card {
                at: sources.location(n.span, "node"),
                message: format!("node label {} is above the largest supported label {MAX_LABEL}; renumber the deck", n.label),
            });
        }
        if let Some(s) = shells.iter().find(|s| s.label > MAX_LABEL) {
            return Err(ReadError::Card {
                at: sources.location(s.span, std::str::from_utf8(&s.card).unwrap_or("element")),
                message: format!("element label {} is above the largest supported label {MAX_LABEL}; renumber the deck", s.label),
            });
        }
        let node_index = LabelIndex::build(nodes.iter().map(|n| n.label)).map_err(|(a, b)| {
            let (n, prev) = (&nodes[b], &nodes[a]);
            ReadError::DuplicateLabel {
                at: sources.location(n.span, "node"),
                what: "node",
                label: n.label,
                first_file: sources.path(prev.span.file).to_path_buf(),
                first_line: prev.span.line,
            }
        })?;
        let node_ents: Vec<Entity> = world
            .spawn_batch(
                nodes
                    .iter()
                    .map(|n| (NodeLabel(n.label), Position(n.pos), Source(n.span))),
            )
            .collect();
        model.nodes.reserve(nodes.len());
        for (n, e) in nodes.iter().zip(&node_ents) {
            model.nodes.insert(n.label, *e);
        }
        model.max_node_label = nodes.iter().map(|n| n.label).max().unwrap_or(0);

        // Shells.
        let elem_index = LabelIndex::build(shells.iter().map(|s| s.label)).map_err(|(a, b)| {
            let (s, prev) = (&shells[b], &shells[a]);
            ReadError::DuplicateLabel {
                at: sources.location(s.span, std::str::from_utf8(&s.card).unwrap_or("element")),
                what: "element",
                label: s.label,
                first_file: sources.path(prev.span.file).to_path_buf(),
                first_line: prev.span.line,
            }
        })?;
        drop(elem_index);
        let mut batch = Vec::with_capacity(shells.len());
        let mut with_thick = Vec::new();
        for (k, s) in shells.into_iter().enumerate() {
            let resolve = |lab: u64| -> Result<Entity, ReadError> {
                match node_index.get(lab) {
                    Some(i) => Ok(node_ents[i as usize]),
                    None => Err(ReadError::MissingNode {
                        at: sources
                            .location(s.span, std::str::from_utf8(&s.card).unwrap_or("element")),
                        element: s.label,
                        node: lab,
                    }),
                }
            };
            let nodes = s
                .nodes
                .iter()
                .map(|&l| resolve(l))
                .collect::<Result<_, _>>()?;
            let mid = s
                .mid
                .iter()
                .map(|&l| resolve(l))
                .collect::<Result<_, _>>()?;
            model.max_elem_label = model.max_elem_label.max(s.label);
            let shell = Shell {
                kind: s.kind,
                card: s.card,
                nodes,
                mid,
            };
            if let Some(t) = s.thickness {
                with_thick.push((k, t));
            }
            batch.push((ElemLabel(s.label), shell, PartId(s.pid), Source(s.span)));
        }
        let labels: Vec<u64> = batch.iter().map(|b| b.0 .0).collect();
        let ents: Vec<Entity> = world.spawn_batch(batch).collect();
        model.elements.reserve(labels.len());
        for (l, e) in labels.iter().zip(&ents) {
            model.elements.insert(*l, *e);
        }
        for (k, t) in with_thick {
            world
                .insert_one(ents[k], Thickness(t))
                .expect("entity just spawned");
        }

        // Parts: a later definition of the same id is reported and ignored.
        for p in parts {
            if model.parts.contains_key(&p.part.id.0) {
                diagnostics.push(Diagnostic {
                    severity: Severity::Warning,
                    at: sources.location(p.span, &p.part.card),
                    message: format!(
                        "part/property {} defined again; the first definition is used",
                        p.part.id.0
                    ),
                });
                continue;
            }
            let id = p.part.id.0;
            let e = world.spawn((p.part, Source(p.span)));
            model.parts.insert(id, e);
        }

        // References.
        for r in refs {
            for &n in &r.refs.nodes {
                if model.nodes.contains_key(&n) {
                    model.referenced_nodes.insert(n);
                } else {
                    diagnostics.push(Diagnostic {
                        severity: Severity::Warning,
                        at: sources.location(r.span, &r.refs.card),
                        message: format!("references node {n}, which no node card defines"),
                    });
                }
            }
            if r.element_like {
                if let Some(id) = r.refs.id {
                    if id <= MAX_LABEL {
                        model.max_elem_label = model.max_elem_label.max(id);
                    } else {
                        diagnostics.push(Diagnostic {
                            severity: Severity::Warning,
                            at: sources.location(r.span, &r.refs.card),
                            message: format!("element id {id} is above {MAX_LABEL}; new elements may not be numbered above it"),
                        });
                    }
                }
            }
            let e = if r.connector {
                world.spawn((r.refs, Connector, Source(r.span)))
            } else {
                world.spawn((r.refs, Source(r.span)))
            };
            if let Some(el) = r.elems {
                // just spawned: the insertion cannot fail
                let _ = world.insert_one(e, el);
            }
        }

        Ok(Deck {
            format,
            style,
            world,
            model,
            sources,
            diagnostics,
            card_counts,
            deleted: Vec::new(),
        })
    }
}

/// Enter `ents`, labelled `start`, `start + 1`, ..., in a label map, raising `max` to the last.
fn index_labels(map: &mut LabelMap, max: &mut u64, start: u64, ents: &[Entity]) {
    map.reserve(ents.len());
    for (k, &e) in ents.iter().enumerate() {
        map.insert(start + k as u64, e);
    }
    if !ents.is_empty() {
        *max = (*max).max(start + ents.len() as u64 - 1);
    }
}
