//! The mesh as an ECS world (hecs): component tables for nodes, shell elements, parts,
//! connectors and other node references.
//!
//! Entities:
//! - **node**: [`NodeLabel`], [`Position`] (in the basic system), [`Source`] (its card), optional
//!   [`Modified`];
//! - **shell element**: [`ElemLabel`], [`Shell`] (kind + corner node entities), [`PartId`],
//!   optional [`Thickness`], [`Source`];
//! - **part**: [`Part`] (label, name, thickness, property card kind), [`Source`];
//! - **reference** (connectors, rigid elements, loads, constraints, sets, any card that names nodes
//!   or elements): [`NodeRefs`], [`Source`]; connectors also carry [`Connector`]; cards that name
//!   elements (element loads, element sets) also carry [`ElemRefs`].
//!
//! Labels from the deck are components, never entity handles; [`Model`] maps labels to entities.
//! Later stages add their own tables (feature edges, virtual faces, node loops, UVs) to the same
//! world. Hot per-stage arrays (CSR adjacency, indexed positions) are built outside the world from a
//! [`crate::view::SurfaceView`].

use std::collections::{BTreeMap, BTreeSet};

use glam::DVec3;
use hecs::Entity;
use serde::Serialize;
use smallvec::SmallVec;

/// Where a card's text sits in the source files of the deck (see [`crate::deck::SourceSet`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct CardSpan {
    /// Index of the file in [`crate::deck::SourceSet::files`].
    pub file: u32,
    /// 1-based line number of the card's first line.
    pub line: u32,
    /// Byte offset of the card's first byte in the file.
    pub start: u64,
    /// Byte offset one past the card's last byte (its last line terminator included).
    pub end: u64,
}

/// Node label from the deck (Nastran GRID id, LS-DYNA NID, Abaqus node number; 1-based index for
/// STL/OBJ/OFF).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
pub struct NodeLabel(pub u64);

/// Element label from the deck.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
pub struct ElemLabel(pub u64);

/// Part / property id (Nastran PID, LS-DYNA PID, Abaqus elset index). 0 when the format has none.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
pub struct PartId(pub u64);

/// Node position in the basic (global) coordinate system.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Position(pub DVec3);

/// The card a node, element, part or reference was read from. Entities without it are new.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Source(pub CardSpan);

/// Tag: the entity's data changed since it was read; the writer re-emits its card.
#[derive(Clone, Copy, Debug, Default)]
pub struct Modified;

/// Shell element topology class.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ShellKind {
    /// 3-node triangle.
    Tria3,
    /// 4-node quadrilateral.
    Quad4,
    /// 6-node triangle; corners first, mid-side nodes kept in [`Shell::mid`].
    Tria6,
    /// 8-node quadrilateral; corners first, mid-side nodes kept in [`Shell::mid`].
    Quad8,
}

impl ShellKind {
    /// Number of corner nodes (3 or 4).
    pub fn corners(self) -> usize {
        match self {
            ShellKind::Tria3 | ShellKind::Tria6 => 3,
            ShellKind::Quad4 | ShellKind::Quad8 => 4,
        }
    }
    /// True for the triangle family.
    pub fn is_tria(self) -> bool {
        self.corners() == 3
    }
}

/// Shell element connectivity: corner nodes (3 or 4) and mid-side nodes (0, 3 or 4).
#[derive(Clone, Debug, PartialEq)]
pub struct Shell {
    /// Topology class.
    pub kind: ShellKind,
    /// Card name as written in the deck, upper case (`CQUAD4`, `CTRIAR`, `ELEMENT_SHELL`, `S4R`...).
    pub card: CardName,
    /// Corner node entities, in the deck's order.
    pub nodes: SmallVec<[Entity; 4]>,
    /// Mid-side node entities of 6/8-node elements (absent ones are skipped).
    pub mid: SmallVec<[Entity; 4]>,
}

/// A short card or element-type name (upper case), stored inline.
pub type CardName = smallvec::SmallVec<[u8; 16]>;

/// Make a [`CardName`] from text (upper-cased).
pub fn card_name(s: &str) -> CardName {
    s.bytes().map(|b| b.to_ascii_uppercase()).collect()
}

/// Per-corner shell thickness where the element card gives it (LS-DYNA `_THICKNESS`, Nastran
/// T1..T4). The part's thickness applies otherwise.
#[derive(Clone, Debug, PartialEq)]
pub struct Thickness(pub SmallVec<[f64; 4]>);

/// A part / property definition.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Part {
    /// Part id.
    pub id: PartId,
    /// Title or name where the deck gives one.
    pub name: Option<String>,
    /// Shell thickness where the property gives a number.
    pub thickness: Option<f64>,
    /// The defining card (`PSHELL`, `PART`, `SHELL SECTION`...).
    pub card: String,
}

/// Nodes named by a card other than a shell element: connectors, rigid elements, loads,
/// constraints, sets, beams, masses. Such nodes are *referenced*: later stages never delete them.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NodeRefs {
    /// Card name, upper case (`RBE2`, `CBUSH`, `SPC1`, `SET_NODE_LIST`...).
    pub card: String,
    /// The card's own id where it has one (element id, set id).
    pub id: Option<u64>,
    /// Node labels named by the card, in order (ranges expanded).
    pub nodes: Vec<u64>,
}

/// How a card that names shell elements follows a remesh of those elements (see [`ElemRefs`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ElemRule {
    /// The card applies to the one element it names (a pressure on it: Nastran `PLOAD4`,
    /// LS-DYNA `*LOAD_SHELL_ELEMENT` line). A remesh writes one copy of the card for each new
    /// element whose template is the old element (the old element its centroid lies on), with
    /// only the element id changed, and drops the card when there is none.
    Each,
    /// The card lists elements (an element set, a load on a list of elements). A remesh removes
    /// the deleted elements from the list and adds the new elements whose template is in it;
    /// the card is rewritten with an explicit list.
    List,
    /// The card cannot follow a remesh (a connector attached to given shells, a `THRU` range
    /// form that new labels would not fill): a patch holding one of its elements is left
    /// unchanged and reported.
    Fixed,
}

/// Shell element labels named by a card other than a shell element (on the same reference
/// entity as its [`NodeRefs`], which gives the card name). The labels may name elements that are
/// not shells (beams, solids); only shells are ever remeshed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ElemRefs {
    /// Element labels, in the card's order (ranges expanded).
    pub elements: Vec<u64>,
    /// How the card follows a remesh.
    pub rule: ElemRule,
}

/// Marks a reference entity as a connector (spot weld, bolt, spring, bush, rigid element).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Connector;

/// A list of entities and the position of each in it, found through a dense table over hecs
/// entity ids (the world reuses freed ids, so they stay about as many as the live entities;
/// no hashing). A hit is checked against the list, so a later entity that reuses the id of a
/// listed one is not found.
#[derive(Clone, Debug, Default)]
pub struct EntityIndex {
    slot: Vec<u32>,
    ents: Vec<Entity>,
}

impl EntityIndex {
    /// Append `e` to the list (the caller lists each entity once); returns its position.
    pub fn push(&mut self, e: Entity) -> u32 {
        let i = self.ents.len() as u32;
        let k = e.id() as usize;
        if k >= self.slot.len() {
            self.slot.resize((k + 1).max(2 * self.slot.len()), u32::MAX);
        }
        self.slot[k] = i;
        self.ents.push(e);
        i
    }

    /// The position of `e` in the list.
    #[inline]
    pub fn get(&self, e: Entity) -> Option<u32> {
        let i = *self.slot.get(e.id() as usize)?;
        (self.ents.get(i as usize) == Some(&e)).then_some(i)
    }

    /// The listed entities, in order.
    pub fn entities(&self) -> &[Entity] {
        &self.ents
    }

    /// The list, given up.
    pub fn into_entities(self) -> Vec<Entity> {
        self.ents
    }
}

/// Label → entity map (FxHash: labels are integers; no DoS concern in a mesh reader).
pub type LabelMap = rustc_hash::FxHashMap<u64, Entity>;

/// Label → entity maps and deck-wide facts. It is the "resource" next to the world.
#[derive(Debug, Default, Clone)]
pub struct Model {
    /// Node label → node entity.
    pub nodes: LabelMap,
    /// Element label → shell element entity.
    pub elements: LabelMap,
    /// Part id → part entity.
    pub parts: BTreeMap<u64, Entity>,
    /// Labels of nodes named by any non-shell card (see [`NodeRefs`]).
    pub referenced_nodes: BTreeSet<u64>,
    /// Largest node label in the deck (new nodes are numbered above it).
    pub max_node_label: u64,
    /// Largest element label in the deck, counting every element-like card.
    pub max_elem_label: u64,
}

/// Plain data a reader hands to [`crate::deck::DeckBuilder`] for a node.
#[derive(Clone, Debug)]
pub struct RawNode {
    pub label: u64,
    /// Position in the basic system (readers transform local systems first).
    pub pos: DVec3,
    pub span: CardSpan,
}

/// Plain data for a shell element; node references by label.
#[derive(Clone, Debug)]
pub struct RawShell {
    pub label: u64,
    pub kind: ShellKind,
    pub card: CardName,
    pub pid: u64,
    /// Corner node labels (3 or 4).
    pub nodes: SmallVec<[u64; 4]>,
    /// Mid-side node labels (0 = absent ones already dropped).
    pub mid: SmallVec<[u64; 4]>,
    pub thickness: Option<SmallVec<[f64; 4]>>,
    pub span: CardSpan,
}

/// Plain data for a part.
#[derive(Clone, Debug)]
pub struct RawPart {
    pub part: Part,
    pub span: CardSpan,
}

/// Plain data for a node reference card.
#[derive(Clone, Debug)]
pub struct RawRef {
    pub refs: NodeRefs,
    pub connector: bool,
    pub span: CardSpan,
    /// Element-like cards with their own id count toward [`Model::max_elem_label`].
    pub element_like: bool,
    /// Element labels the card names, if it names any.
    pub elems: Option<ElemRefs>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entity_index_finds_listed_entities_only() {
        let mut w = hecs::World::new();
        let a = w.spawn((1u8,));
        let b = w.spawn((2u8,));
        let mut ix = EntityIndex::default();
        assert_eq!((ix.push(b), ix.push(a)), (0, 1));
        assert_eq!((ix.get(a), ix.get(b)), (Some(1), Some(0)));
        assert_eq!(ix.entities(), &[b, a]);
        // a new entity that reuses a's id is not a
        w.despawn(a).unwrap();
        let c = w.spawn((3u8,));
        assert_eq!(c.id(), a.id());
        assert_eq!(ix.get(c), None);
        let d = w.spawn((4u8,));
        assert_eq!(ix.get(d), None);
    }
}
