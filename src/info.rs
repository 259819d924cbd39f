//! `info`: what a deck holds: files, nodes, shells by card and part, connectors and other node
//! references, topology of the shells, bounding box, edge lengths, diagnostics and card counts.
//!
//! Topology counts are those of [`crate::systems::topology`] over the corner nodes of every shell
//! (see its module docs for the definitions).
//!
//! # JSON schema `orphan-remesh.info/1` (stable)
//!
//! ```text
//! {
//!   "schema": "orphan-remesh.info/1",
//!   "file": "path of the main file",
//!   "format": "nastran" | "ls_dyna" | "abaqus" | "stl" | "obj" | "off",
//!   "files": n,                      // main file + INCLUDEs
//!   "bytes": n,                      // over all files
//!   "nodes": n,                      // node entities (all node cards)
//!   "used_nodes": n,                 // nodes that are a corner of some shell
//!   "shells": {"tria": n, "quad": n, "total": n,
//!              "by_card": {"CQUAD4": n, ...},  // card names as written, upper case
//!              "higher_order": n},             // 6/8-node shells (Tria6, Quad8)
//!   "parts": n,                      // distinct part ids (defined or used by a shell)
//!   "per_part": [{"id": pid, "name": str | null, "thickness": t | null, "tria": n, "quad": n}],
//!                                    // ascending id
//!   "connectors": {"total": n, "by_card": {"CBUSH": n, ...}},
//!   "references": {"cards": n,       // every non-shell card naming nodes or elements (connectors included)
//!                  "by_card": {...}, "referenced_nodes": n},  // distinct node labels named
//!   "free_edges": n, "non_manifold_edges": n, "boundary_loops": n, "components": n,
//!   "edges_between_parts": n, "duplicate_nodes": n,
//!   "bbox": {"min": [x, y, z], "max": [x, y, z], "diag": d} | null,
//!                                    // of the used nodes (of all nodes when no shell); null
//!                                    // when the deck has no node
//!   "edge_length": {"min", "mean", "median", "max"} | null,   // unique shell edges
//!   "diagnostics": {"warnings": n, "infos": n, "first": ["message", ... up to 10]},
//!   "cards": {"NAME": count, ...}    // every card / keyword seen
//! }
//! ```
//! Non-finite numbers never appear (such a field is `null`). Maps are sorted by key, lists by id,
//! so the output is deterministic.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use glam::DVec3;
use serde::{Serialize, Serializer};

use crate::deck::{Deck, Format};
use crate::error::Severity;
use crate::model::*;
use crate::quality::finite_or_null;
use crate::systems::topology::EdgeTable;
use crate::view::SurfaceView;

/// Schema name of [`Info`].
pub const SCHEMA: &str = "orphan-remesh.info/1";

/// How many diagnostic messages [`Info::diagnostics`] keeps.
pub const FIRST_DIAGNOSTICS: usize = 10;

/// Shell counts.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ShellCounts {
    pub tria: usize,
    pub quad: usize,
    pub total: usize,
    /// Per card name as written (upper case).
    pub by_card: BTreeMap<String, usize>,
    /// 6- and 8-node shells.
    pub higher_order: usize,
}

/// One part: its definition (when the deck has one) and its shells.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PartInfo {
    pub id: u64,
    pub name: Option<String>,
    #[serde(serialize_with = "opt_finite")]
    pub thickness: Option<f64>,
    pub tria: usize,
    pub quad: usize,
}

/// Connector cards.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ConnectorCounts {
    pub total: usize,
    pub by_card: BTreeMap<String, usize>,
}

/// Non-shell cards naming nodes.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ReferenceCounts {
    /// Number of such cards (connectors included).
    pub cards: usize,
    pub by_card: BTreeMap<String, usize>,
    /// Distinct node labels they name (defined nodes only).
    pub referenced_nodes: usize,
}

/// Axis-aligned bounding box.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BBox {
    #[serde(serialize_with = "vec_finite")]
    pub min: [f64; 3],
    #[serde(serialize_with = "vec_finite")]
    pub max: [f64; 3],
    #[serde(serialize_with = "finite_or_null")]
    pub diag: f64,
}

/// Edge length summary over the unique shell edges.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EdgeLengths {
    #[serde(serialize_with = "finite_or_null")]
    pub min: f64,
    #[serde(serialize_with = "finite_or_null")]
    pub mean: f64,
    #[serde(serialize_with = "finite_or_null")]
    pub median: f64,
    #[serde(serialize_with = "finite_or_null")]
    pub max: f64,
}

/// Diagnostics summary.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct DiagnosticCounts {
    pub warnings: usize,
    pub infos: usize,
    /// The first [`FIRST_DIAGNOSTICS`] diagnostics, formatted (`warning: file:line: CARD: ...`).
    pub first: Vec<String>,
}

/// What a deck holds (see the module docs for the JSON schema).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Info {
    /// Always [`SCHEMA`].
    pub schema: &'static str,
    pub file: String,
    pub format: Format,
    pub files: usize,
    pub bytes: u64,
    pub nodes: usize,
    pub used_nodes: usize,
    pub shells: ShellCounts,
    pub parts: usize,
    pub per_part: Vec<PartInfo>,
    pub connectors: ConnectorCounts,
    pub references: ReferenceCounts,
    pub free_edges: usize,
    pub non_manifold_edges: usize,
    pub boundary_loops: usize,
    pub components: usize,
    pub edges_between_parts: usize,
    pub duplicate_nodes: usize,
    pub bbox: Option<BBox>,
    pub edge_length: Option<EdgeLengths>,
    pub diagnostics: DiagnosticCounts,
    pub cards: BTreeMap<String, u64>,
}

fn opt_finite<S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
    match v {
        Some(x) if x.is_finite() => s.serialize_f64(*x),
        _ => s.serialize_none(),
    }
}

fn vec_finite<S: Serializer>(v: &[f64; 3], s: S) -> Result<S::Ok, S::Error> {
    let o: [Option<f64>; 3] = v.map(|x| x.is_finite().then_some(x));
    o.serialize(s)
}

fn bbox_of(points: impl Iterator<Item = DVec3>) -> Option<BBox> {
    let mut it = points.peekable();
    it.peek()?;
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for p in it {
        lo = lo.min(p);
        hi = hi.max(p);
    }
    Some(BBox {
        min: lo.to_array(),
        max: hi.to_array(),
        diag: (hi - lo).length(),
    })
}

/// Inspect a deck.
pub fn info(deck: &Deck) -> Info {
    let world = &deck.world;
    let view = SurfaceView::of_deck(deck);

    // shells
    let mut shells = ShellCounts::default();
    let mut per_part: BTreeMap<u64, PartInfo> = BTreeMap::new();
    for (s, pid) in world.query::<(&Shell, Option<&PartId>)>().iter() {
        let pid = pid.map_or(0, |p| p.0);
        let part = per_part.entry(pid).or_insert(PartInfo {
            id: pid,
            name: None,
            thickness: None,
            tria: 0,
            quad: 0,
        });
        if s.kind.is_tria() {
            shells.tria += 1;
            part.tria += 1;
        } else {
            shells.quad += 1;
            part.quad += 1;
        }
        if matches!(s.kind, ShellKind::Tria6 | ShellKind::Quad8) || !s.mid.is_empty() {
            shells.higher_order += 1;
        }
        let card = String::from_utf8_lossy(&s.card).into_owned();
        *shells.by_card.entry(card).or_default() += 1;
    }
    shells.total = shells.tria + shells.quad;
    for p in world.query::<&Part>().iter() {
        let e = per_part.entry(p.id.0).or_insert(PartInfo {
            id: p.id.0,
            name: None,
            thickness: None,
            tria: 0,
            quad: 0,
        });
        e.name = p.name.clone();
        e.thickness = p.thickness.filter(|t| t.is_finite());
    }

    // references and connectors
    let mut connectors = ConnectorCounts::default();
    let mut references = ReferenceCounts {
        referenced_nodes: deck.model.referenced_nodes.len(),
        ..Default::default()
    };
    for (r, c) in world.query::<(&NodeRefs, Option<&Connector>)>().iter() {
        references.cards += 1;
        *references.by_card.entry(r.card.clone()).or_default() += 1;
        if c.is_some() {
            connectors.total += 1;
            *connectors.by_card.entry(r.card.clone()).or_default() += 1;
        }
    }

    // topology and geometry of the shells
    let table = EdgeTable::build(&view);
    let topo = table.topology(&view);
    let bbox = if view.elems.is_empty() {
        bbox_of(world.query::<&Position>().iter().map(|p| p.0))
    } else {
        bbox_of(view.positions.iter().copied())
    };
    let edge_length = {
        let mut l = crate::quality::edge_lengths(&view, &table);
        l.retain(|v| v.is_finite());
        crate::quality::Stats::of(l, &[]).map(|s| EdgeLengths {
            min: s.min,
            mean: s.mean,
            median: s.median,
            max: s.max,
        })
    };

    // diagnostics
    let diagnostics = DiagnosticCounts {
        warnings: deck
            .diagnostics
            .iter()
            .filter(|d| d.severity == Severity::Warning)
            .count(),
        infos: deck
            .diagnostics
            .iter()
            .filter(|d| d.severity == Severity::Info)
            .count(),
        first: deck
            .diagnostics
            .iter()
            .take(FIRST_DIAGNOSTICS)
            .map(|d| d.to_string())
            .collect(),
    };

    Info {
        schema: SCHEMA,
        file: deck
            .sources
            .files
            .first()
            .map(|f| f.path.display().to_string())
            .unwrap_or_default(),
        format: deck.format,
        files: deck.sources.files.len(),
        bytes: deck.sources.total_bytes(),
        nodes: deck.node_count(),
        used_nodes: topo.used_nodes,
        shells,
        parts: per_part.len(),
        per_part: per_part.into_values().collect(),
        connectors,
        references,
        free_edges: topo.free_edges,
        non_manifold_edges: topo.non_manifold_edges,
        boundary_loops: topo.boundary_loops,
        components: topo.components,
        edges_between_parts: topo.edges_between_parts,
        duplicate_nodes: topo.duplicate_nodes,
        bbox,
        edge_length,
        diagnostics,
        cards: deck.card_counts.clone(),
    }
}

fn g(v: f64) -> String {
    if !v.is_finite() {
        "-".into()
    } else if v != 0.0 && !(1e-3..1e7).contains(&v.abs()) {
        format!("{v:.4e}")
    } else {
        let s = format!("{v:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        s.to_string()
    }
}

fn counts(m: &BTreeMap<String, usize>) -> String {
    m.iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// A human-readable summary.
pub fn render_text(i: &Info) -> String {
    let mut o = String::new();
    let fmt = serde_json::to_value(i.format)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_default();
    let _ = writeln!(
        o,
        "{} ({fmt}, {} file(s), {} bytes)",
        i.file, i.files, i.bytes
    );
    let _ = writeln!(o, "nodes: {} ({} used by shells)", i.nodes, i.used_nodes);
    let s = &i.shells;
    let _ = writeln!(
        o,
        "shells: {} ({} tria, {} quad, {} higher-order): {}",
        s.total,
        s.tria,
        s.quad,
        s.higher_order,
        counts(&s.by_card)
    );
    let _ = writeln!(o, "parts: {}", i.parts);
    for p in &i.per_part {
        let _ = writeln!(
            o,
            "  {:>10}  {:<24} t={:<10} {:>8} tria {:>8} quad",
            p.id,
            p.name.as_deref().unwrap_or("-"),
            p.thickness.map_or("-".to_string(), g),
            p.tria,
            p.quad
        );
    }
    let _ = writeln!(
        o,
        "connectors: {}{}",
        i.connectors.total,
        if i.connectors.total > 0 {
            format!(" ({})", counts(&i.connectors.by_card))
        } else {
            String::new()
        }
    );
    let _ = writeln!(
        o,
        "references: {} card(s) naming {} node(s){}",
        i.references.cards,
        i.references.referenced_nodes,
        if i.references.cards > 0 {
            format!(" ({})", counts(&i.references.by_card))
        } else {
            String::new()
        }
    );
    let _ = writeln!(
        o,
        "topology: {} free edges in {} boundary loop(s), {} non-manifold edges, {} component(s), {} edges between parts, {} duplicate node(s)",
        i.free_edges, i.boundary_loops, i.non_manifold_edges, i.components, i.edges_between_parts, i.duplicate_nodes
    );
    if let Some(b) = &i.bbox {
        let _ = writeln!(
            o,
            "bbox: [{}, {}, {}] .. [{}, {}, {}], diagonal {}",
            g(b.min[0]),
            g(b.min[1]),
            g(b.min[2]),
            g(b.max[0]),
            g(b.max[1]),
            g(b.max[2]),
            g(b.diag)
        );
    }
    if let Some(e) = &i.edge_length {
        let _ = writeln!(
            o,
            "edge length: min {} mean {} median {} max {}",
            g(e.min),
            g(e.mean),
            g(e.median),
            g(e.max)
        );
    }
    let _ = writeln!(
        o,
        "diagnostics: {} warning(s), {} info(s)",
        i.diagnostics.warnings, i.diagnostics.infos
    );
    for d in &i.diagnostics.first {
        let _ = writeln!(o, "  {d}");
    }
    let _ = writeln!(
        o,
        "cards: {}",
        i.cards
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    o
}
