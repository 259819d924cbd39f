//! Issue 5 system 6: the **transactional stitch** (paper Algorithm II, §11). A remeshed patch is
//! put into the deck in place of the old patch shells.
//!
//! [`stitch`] takes the old patch (its shell entities) and the new mesh ([`NewMesh`]: nodes that
//! either keep an existing deck node or are new positions, and 3/4-node elements that each name
//! the old shell they take their properties from) and:
//!
//! 1. **validates everything first** (options, the old patch, every node and element of the new
//!    mesh, conformity with the rest of the deck, orientation, labels), reading the deck only;
//! 2. on any problem returns a [`StitchError`] that names the offending node / element (deck label
//!    or `NewMesh` index) and says what to do, **with the deck untouched**;
//! 3. only then mutates the deck, in steps that cannot fail: new nodes, new elements, deletion of
//!    the old patch shells, deletion of the old patch nodes nothing uses any more.
//!
//! ## Rules
//!
//! - **Kept nodes** ([`NewNode::Keep`]) keep their label, position and card bit for bit (they are
//!   never moved). A kept node must be a node of an old patch shell, and may be kept once.
//! - **Labels**: new nodes and elements are numbered in `NewMesh` order, from
//!   [`StitchOptions::node_label_start`] / [`StitchOptions::elem_label_start`] or else from one
//!   above the deck's largest label. A range that reaches a used label (for elements: a shell
//!   label or the id of any other card, e.g. an RBE2 or a set, conservatively), exceeds
//!   [`crate::deck::MAX_LABEL`] or does not fit the deck's own card format ([`label_limits`]) is
//!   an error.
//! - **Element cards**: a new element takes its template's part id, its card family with the
//!   right corner count ([`card_for`]: Nastran CTRIA3↔CQUAD4, CTRIAR↔CQUADR; LS-DYNA the
//!   template's keyword; Abaqus S3↔S4, S3R↔S4R, S3RS↔S4RS, STRI3↔S4R5, M3D3↔M3D4/M3D4R; other
//!   formats the template's card) and, when the template has per-corner thicknesses, their mean at
//!   every corner. A 6/8-node template is [`StitchError::QuadraticNotSupported`].
//! - **Deletion**: every old patch shell; then every old patch node that the new mesh does not
//!   keep, that no shell outside the patch uses (corner or mid-side node) and that no other card
//!   references ([`crate::model::Model::referenced_nodes`]: connectors, rigid elements, loads,
//!   constraints, sets). Referenced nodes the new mesh does not use are kept and listed in
//!   [`StitchReport::kept_referenced_nodes`]. Pipeline entities of the partition
//!   (`FeatureEdge`, `VirtualFace`...) are not deck references: they still name the deleted
//!   entities afterwards, so re-run the partition before using them again.
//! - **Cards naming patch elements** ([`ElemRefs`]: element loads, element sets, connectors onto
//!   shells). Each new element's template is the old element its centroid lies on, so the new
//!   elements partition the old ones' area: every old patch label a card names is replaced,
//!   where it stands, by the labels of the new elements that take that old element as template.
//!   An [`ElemRule::Each`] card (`PLOAD4`, a `*LOAD_SHELL_ELEMENT` line) is written once per
//!   such new element, so a pressure field carries over sampled at the new centroids (a card
//!   whose element no new element takes is dropped: its area is covered by new elements that
//!   take a neighbour's card); an [`ElemRule::List`] card (`SET3 ELEM`, `PLOAD2`, `BSURF`,
//!   `*SET_SHELL`, `*DATABASE_HISTORY_SHELL`, `*ELSET`) is rewritten with the new list. An
//!   [`ElemRule::Fixed`] card (a `CWELD`/`CFAST`/`CSEAM`/`RSSCON` onto given shells, a `PLOAD4
//!   THRU` range) or a list that would become empty is [`StitchError::ElementReferenced`]: the
//!   patch is left as it was and the card named. [`StitchReport::element_refs`] counts them.
//!
//! ## Conformity checks (in this order; the first failure is returned)
//!
//! 1. **no duplicate nodes**: no two new nodes, and no new node and surviving old node (kept,
//!    used outside or referenced), closer than the tolerance (a uniform grid, linear);
//! 2. each element has 3 or 4 corners, every corner index is in range, no corner repeats, the
//!    template is a shell of the old patch, and the element is not degenerate: twice its area
//!    (|d1 × d2| for a quad) over the square of its longest edge is above
//!    [`StitchOptions::degenerate_ratio`];
//! 3. every **frozen edge** (an old patch edge shared with a shell outside the patch) is an edge
//!    of as many new elements as old patch elements (one, except at T-junctions), so its two
//!    nodes are kept; every **frozen node** (used by a shell outside the patch, even at a vertex
//!    only) is kept;
//! 4. no new edge is used by more than two new elements unless the old patch had the same edge
//!    between the same kept nodes at least as many times;
//! 5. **no new free edge inside the patch**: a new edge used once that is not frozen must have
//!    both nodes within the tolerance of the same chain or loop of the old patch's free boundary
//!    (edges with one element side in the whole deck; a grid over its segments). An edge from a
//!    hole to the outer boundary is thus a crack; a chord between two points of the same free
//!    loop is not detected;
//! 6. **orientation**: a new element whose normal points against its template's (dot ≤ 0), or a
//!    new element that runs a frozen edge against the old patch element's direction, is counted;
//!    with [`StitchOptions::reject_flipped`] (the default) any such element is an error, since a
//!    flipped shell silently swaps its offset and contact side. A degenerate template normal
//!    counts as unknown and is never an error.
//!
//! ## Building a [`NewMesh`] from the pipeline
//!
//! - `old_patch`: the patch's shell entities, [`crate::systems::patch::Patch::view`]'s
//!   `elem_entities`;
//! - nodes kept by the discretization (frozen edges, corners, hard nodes):
//!   `NewNode::Keep(patch.view.node_entities[i])`; every other node `NewNode::New(lifted)`;
//! - `template`: the old shell under the new element, e.g. the element of the facet its centroid
//!   lifts onto (`Facets::elem[facet]` → `patch.view.elem_entities`);
//! - corners counter-clockwise about the template's normal (the 2D mesher's orientation when the
//!   face's UV map keeps the facets' orientation); [`dry_run`] checks a mesh without stitching.
//!
//! ## Cost
//!
//! One pass over the deck's shells (a table lookup per corner) finds the shells outside the patch
//! that touch it; everything else is linear in the patch and new mesh sizes: entities are found
//! through dense tables over their ids ([`crate::model::EntityIndex`]), old and new edges through
//! compressed row tables over their smaller end (no hashing of millions of edges: it was half the
//! stitch time on a 1M-shell deck), duplicate nodes through [`crate::nearby::pairs_within`]
//! (sorted cells, parallel), and only the free-boundary segment grid is hashed. Every decision
//! and every error is taken in `NewMesh` / old-patch order, so the result does not depend on
//! hash order or on the thread count.

use glam::DVec3;
use hecs::Entity;
use rayon::prelude::*;
use rustc_hash::{FxHashMap, FxHashSet};
use serde::Serialize;
use smallvec::SmallVec;

use crate::deck::{Deck, DeckStyle, DynaField, Format, NastranField, MAX_LABEL};
use crate::model::*;

/// Default of [`StitchOptions::duplicate_tolerance`]: a fraction of the bounding-box diagonal of
/// the old patch nodes and the new nodes.
pub const DEFAULT_DUPLICATE_TOLERANCE: f64 = 1e-9;
/// Default of [`StitchOptions::degenerate_ratio`] (dimensionless).
pub const DEFAULT_DEGENERATE_RATIO: f64 = 1e-12;
/// Default of [`StitchOptions::reject_flipped`].
pub const DEFAULT_REJECT_FLIPPED: bool = true;

/// Nastran identification numbers in small field: 8 digits.
pub const NASTRAN_SMALL_FIELD_MAX: u64 = 99_999_999;
/// Nastran integers in large / free field: 32-bit.
pub const NASTRAN_INTEGER_MAX: u64 = i32::MAX as u64;
/// LS-DYNA standard fixed columns: I8.
pub const DYNA_I8_MAX: u64 = 99_999_999;
/// LS-DYNA `I10=Y` / `%` columns: I10.
pub const DYNA_I10_MAX: u64 = 9_999_999_999;
/// Abaqus labels: 32-bit integers.
pub const ABAQUS_LABEL_MAX: u64 = i32::MAX as u64;

/// A node of the new mesh.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum NewNode {
    /// An existing deck node (a node of an old patch shell), kept with its label, position and
    /// card bit for bit.
    Keep(Entity),
    /// A new node at this position (basic system, model units).
    New(DVec3),
}

/// An element of the new mesh.
#[derive(Clone, Debug, PartialEq)]
pub struct NewElem {
    /// Indices into [`NewMesh::nodes`]: 3 (triangle) or 4 (quad) corners, counter-clockwise
    /// about the template element's normal (the same orientation as the template).
    pub corners: SmallVec<[u32; 4]>,
    /// The old patch shell whose part id, card family and thickness the new element takes
    /// (usually the old shell it lies on).
    pub template: Entity,
}

/// The new mesh of a patch.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NewMesh {
    /// Nodes; new ones get labels in this order.
    pub nodes: Vec<NewNode>,
    /// Elements; they get labels in this order.
    pub elems: Vec<NewElem>,
    /// Per node (empty = all false): the node lies on a doubled surface (two faces of the input
    /// on top of each other), so it may coincide with another node flagged so; the duplicate
    /// check skips such pairs.
    pub may_coincide: Vec<bool>,
    /// Per node (empty = all false): the node lies on a non-manifold feature line of the input
    /// (a T-junction of three or more faces), so an edge between two nodes flagged so may be used
    /// by more than two new elements.
    pub on_non_manifold_line: Vec<bool>,
}

/// Options of [`stitch`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StitchOptions {
    /// First label of the new nodes (then consecutive, in `NewMesh` order). Default `None`: one
    /// above the deck's largest node label.
    pub node_label_start: Option<u64>,
    /// First label of the new elements (then consecutive, in `NewMesh` order). Default `None`:
    /// one above the deck's largest element label (counting every element-like card).
    pub elem_label_start: Option<u64>,
    /// Two nodes closer than this fraction of the bounding-box diagonal (old patch nodes and new
    /// nodes) are duplicates; the same distance is the tolerance of "on the old free boundary".
    /// Dimensionless, default [`DEFAULT_DUPLICATE_TOLERANCE`] (1e-9); 0 = exact positions only.
    pub duplicate_tolerance: f64,
    /// An element is degenerate (zero area) when twice its area (|d1 × d2| for a quad) over the
    /// square of its longest edge is at most this. Dimensionless, default
    /// [`DEFAULT_DEGENERATE_RATIO`] (1e-12).
    pub degenerate_ratio: f64,
    /// Refuse a new mesh with elements flipped against their template or running a frozen edge
    /// backwards (else they are only counted in [`StitchChecks`]). Default
    /// [`DEFAULT_REJECT_FLIPPED`] (`true`).
    pub reject_flipped: bool,
}

impl Default for StitchOptions {
    fn default() -> Self {
        StitchOptions {
            node_label_start: None,
            elem_label_start: None,
            duplicate_tolerance: DEFAULT_DUPLICATE_TOLERANCE,
            degenerate_ratio: DEFAULT_DEGENERATE_RATIO,
            reject_flipped: DEFAULT_REJECT_FLIPPED,
        }
    }
}

/// An inclusive label range.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct LabelRange {
    /// First label used.
    pub first: u64,
    /// Last label used.
    pub last: u64,
}

/// New elements by kind.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct ElemCounts {
    /// 3-node triangles.
    pub tria: usize,
    /// 4-node quads.
    pub quad: usize,
}

/// What the conformity checks saw (all passed, or the stitch would have failed).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StitchChecks {
    /// Old patch edges shared with a shell outside the patch; each is an edge of the new mesh.
    pub frozen_edges: usize,
    /// Old patch nodes used by a shell outside the patch; each is kept.
    pub frozen_nodes: usize,
    /// Old patch edges on the deck's free boundary (one element side in the whole deck).
    pub old_free_edges: usize,
    /// Distinct edges of the new mesh.
    pub new_edges: usize,
    /// New edges used once that lie on the old free boundary.
    pub new_free_edges: usize,
    /// New edges used by 3+ new elements, allowed because the old patch had them.
    pub non_manifold_edges: usize,
    /// New elements whose normal points against their template's.
    pub flipped_elements: usize,
    /// New elements running a frozen edge against the old patch element's direction.
    pub reversed_frozen_edges: usize,
    /// New elements whose template normal is degenerate (orientation not judged).
    pub orientation_unknown: usize,
    /// The absolute tolerance used for duplicates and the free boundary (model units).
    pub tolerance: f64,
}

/// What a stitch did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct StitchReport {
    /// Old patch shells deleted.
    pub old_elements_deleted: usize,
    /// Old patch nodes deleted (nothing uses or references them any more).
    pub old_nodes_deleted: usize,
    /// New-mesh nodes that keep an existing node.
    pub nodes_kept: usize,
    /// Labels of old patch nodes the new mesh does not use, kept because another card references
    /// them (ascending).
    pub kept_referenced_nodes: Vec<u64>,
    /// New nodes created.
    pub new_nodes: usize,
    /// New elements created, by kind.
    pub new_elements: ElemCounts,
    /// Labels of the new nodes (`None` when there are none).
    pub node_labels: Option<LabelRange>,
    /// Labels of the new elements.
    pub elem_labels: Option<LabelRange>,
    /// The conformity checks.
    pub checks: StitchChecks,
    /// Cards naming old patch elements (element loads, element sets), updated.
    pub element_refs: ElemRefCounts,
}

/// What happened to the cards that name old patch elements ([`ElemRefs`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct ElemRefCounts {
    /// [`ElemRule::Each`] cards (one element each) that named an old patch element.
    pub each_cards: usize,
    /// The copies written for them: one per new element whose template is the card's element.
    pub each_copies: usize,
    /// Of those cards, the ones no new element takes as template, so they are dropped (their
    /// element's area is covered by new elements that take a neighbour's card).
    pub each_dropped: usize,
    /// [`ElemRule::List`] cards (sets, loads on lists) rewritten.
    pub list_cards: usize,
    /// Old patch labels removed from those lists.
    pub list_removed: usize,
    /// New element labels added to them.
    pub list_added: usize,
}

/// Why a stitch was refused. The deck is untouched whenever one is returned.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum StitchError {
    /// An option is out of its range.
    #[error("stitch option {name} = {value}: {problem}")]
    InvalidOption {
        /// The option's field name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What is wrong and the valid range.
        problem: String,
    },
    /// No old patch shell given.
    #[error(
        "the old patch is empty; pass the patch's shell entities (e.g. Patch::view.elem_entities)"
    )]
    EmptyPatch,
    /// The new mesh has no element.
    #[error(
        "the new mesh has no element; mesh the patch first (a patch is never replaced by nothing)"
    )]
    EmptyNewMesh,
    /// An old patch entry is not usable.
    #[error("old patch entry {index}: {problem}")]
    BadPatch {
        /// Index into the `old_patch` slice.
        index: usize,
        /// What is wrong and what to do.
        problem: String,
    },
    /// An old patch shell (hence a template) has mid-side nodes.
    #[error("old patch element {element} ({card}) has {nodes} nodes with mid-side nodes; the stitch makes 3/4-node elements only (no mid-side nodes are made yet): leave quadratic shells out of the patch or convert them to linear first")]
    QuadraticNotSupported {
        /// Its label.
        element: u64,
        /// Its card.
        card: String,
        /// Its node count (6 or 8).
        nodes: usize,
    },
    /// A node of the new mesh is not usable.
    #[error("{node}: {problem}")]
    BadNode {
        /// Index into [`NewMesh::nodes`].
        index: usize,
        /// The node described.
        node: String,
        /// What is wrong and what to do.
        problem: String,
    },
    /// An element of the new mesh is not usable.
    #[error("NewMesh element {index}: {problem}")]
    BadElement {
        /// Index into [`NewMesh::elems`].
        index: usize,
        /// What is wrong and what to do.
        problem: String,
    },
    /// Two nodes closer than the tolerance.
    #[error("duplicate nodes: {a} and {b} are {distance:e} apart, within the tolerance {tolerance:e}; use one NewMesh node for both")]
    DuplicateNode {
        /// The first node described.
        a: String,
        /// The second node described.
        b: String,
        /// Their distance.
        distance: f64,
        /// The absolute tolerance.
        tolerance: f64,
    },
    /// A frozen edge is not (or not as often) an edge of the new mesh.
    #[error("frozen edge {a}-{b} (shared with element {outside} outside the patch) is an edge of {found} new element(s), expected {expected}; keep both nodes (NewNode::Keep) and give the new mesh exactly that edge: frozen edges keep their nodes")]
    FrozenEdgeMissing {
        /// Label of one node.
        a: u64,
        /// Label of the other node.
        b: u64,
        /// Smallest label of an outside shell on the edge.
        outside: u64,
        /// New elements using the edge.
        found: u32,
        /// Old patch elements that used it.
        expected: u32,
    },
    /// A node used outside the patch is not in the new mesh.
    #[error("frozen node {label} (used by element {outside} outside the patch) is not in the new mesh; keep it (NewNode::Keep) and connect it, or element {outside} loses its connection to the patch")]
    FrozenNodeNotKept {
        /// Its label.
        label: u64,
        /// Smallest label of an outside shell using it.
        outside: u64,
    },
    /// A new edge is used by more than two new elements.
    #[error("edge {a}-{b} is used by {count} new elements (NewMesh elements {elems:?}); a conforming shell mesh uses an edge at most twice unless the old patch had the same non-manifold edge: fix the mesher's overlap there")]
    NonManifoldEdge {
        /// One node described.
        a: String,
        /// The other node described.
        b: String,
        /// How many new elements use it.
        count: u32,
        /// The first few of them.
        elems: Vec<usize>,
    },
    /// A new free edge that is not on the old free boundary.
    #[error("new free edge inside the patch: edge {a}-{b} of NewMesh element {elem} has no neighbour and is neither a frozen edge nor on the old patch's free boundary (tolerance {tolerance:e}); the new mesh has a hole or crack there: let the neighbouring elements share NewMesh nodes")]
    FreeEdgeInside {
        /// One node described.
        a: String,
        /// The other node described.
        b: String,
        /// Index of the element into [`NewMesh::elems`].
        elem: usize,
        /// The absolute tolerance.
        tolerance: f64,
    },
    /// Elements flipped against their template (with [`StitchOptions::reject_flipped`]).
    #[error("{count} new element(s) are flipped against their template (first: NewMesh element {first}: {detail}); order the corners counter-clockwise as the template, or set StitchOptions::reject_flipped = false to only count them")]
    Flipped {
        /// Flipped elements plus elements running a frozen edge backwards.
        count: usize,
        /// Index of the first into [`NewMesh::elems`].
        first: usize,
        /// What is wrong with it.
        detail: String,
    },
    /// A card names an old patch element and cannot follow a remesh ([`ElemRule::Fixed`]), or
    /// an element list would become empty.
    #[error("{at} names element {element} of the patch: {problem}")]
    ElementReferenced {
        /// The card's file, line and name.
        at: String,
        /// The old patch element it names (the smallest such label).
        element: u64,
        /// Why it cannot follow and what to do.
        problem: String,
    },
    /// The label range cannot be used.
    #[error("new {what} labels {first}..={last}: {problem}")]
    Labels {
        /// "node" or "element".
        what: &'static str,
        /// First label of the range.
        first: u64,
        /// Last label of the range (saturated when it overflows).
        last: u64,
        /// What is wrong and what to do.
        problem: String,
    },
}

/// Largest node and element labels the deck's own format can write without a broken card, with
/// the reason: Nastran small field 8 digits, large / free field 32-bit integers; LS-DYNA fixed
/// columns I8 (I10 when the deck already has a label above I8, so it uses I10 or long columns),
/// long format and comma format [`MAX_LABEL`]; Abaqus 32-bit integers; STL / OBJ / OFF
/// [`MAX_LABEL`] (their labels are implicit indices). Never above [`MAX_LABEL`].
pub fn label_limits(deck: &Deck) -> ([u64; 2], [&'static str; 2]) {
    let nastran = |f: NastranField| match f {
        NastranField::Small => (
            NASTRAN_SMALL_FIELD_MAX,
            "Nastran small-field cards hold 8 digits",
        ),
        NastranField::Large | NastranField::Free => (
            NASTRAN_INTEGER_MAX,
            "Nastran integers are 32-bit (2147483647)",
        ),
    };
    let widest = deck.model.max_node_label.max(deck.model.max_elem_label);
    let dyna = |f: DynaField| match f {
        DynaField::Fixed if widest > DYNA_I8_MAX => {
            (DYNA_I10_MAX, "LS-DYNA I10 columns hold 10 digits")
        }
        DynaField::Fixed => (
            DYNA_I8_MAX,
            "LS-DYNA standard columns (I8) hold 8 digits; use a long-format deck for more",
        ),
        DynaField::Long | DynaField::Comma => (MAX_LABEL, "labels are at most 2^62"),
    };
    let (n, e) = match deck.style {
        DeckStyle::Nastran { nodes, elements } => (nastran(nodes), nastran(elements)),
        DeckStyle::LsDyna { nodes, elements } => (dyna(nodes), dyna(elements)),
        DeckStyle::Abaqus => {
            let a = (ABAQUS_LABEL_MAX, "Abaqus labels are 32-bit (2147483647)");
            (a, a)
        }
        DeckStyle::Stl { .. } | DeckStyle::Obj | DeckStyle::Off => {
            let a = (MAX_LABEL, "labels are at most 2^62");
            (a, a)
        }
    };
    ([n.0.min(MAX_LABEL), e.0.min(MAX_LABEL)], [n.1, e.1])
}

/// The card of a new element with `corners` corners (3 or 4) taking the family of `template`
/// in a deck of `format` (see the module docs).
pub fn card_for(format: Format, template: &[u8], corners: usize) -> CardName {
    let tri = corners == 3;
    let name: &[u8] = match format {
        Format::Nastran => match template {
            b"CTRIAR" | b"CQUADR" => {
                if tri {
                    b"CTRIAR"
                } else {
                    b"CQUADR"
                }
            }
            _ if tri => b"CTRIA3",
            _ => b"CQUAD4",
        },
        Format::Abaqus => {
            let pair: (&[u8], &[u8]) = match template {
                b"S3R" | b"S4R" => (b"S3R", b"S4R"),
                b"S3RS" | b"S4RS" => (b"S3RS", b"S4RS"),
                b"STRI3" | b"S4R5" => (b"STRI3", b"S4R5"),
                b"M3D3" | b"M3D4" => (b"M3D3", b"M3D4"),
                b"M3D4R" => (b"M3D3", b"M3D4R"),
                _ => (b"S3", b"S4"),
            };
            if tri {
                pair.0
            } else {
                pair.1
            }
        }
        _ => template,
    };
    name.iter().copied().collect()
}

/// A new element ready to spawn.
struct PlannedElem {
    kind: ShellKind,
    card: CardName,
    pid: u64,
    /// The thickness at every corner (its template's mean), if the template has them.
    thickness: Option<f64>,
    /// Corner vertex ids: below [`Plan::kept`]'s length a kept node, else a new node.
    vs: SmallVec<[u32; 4]>,
    /// Normal against its template's: `Some(true)` flipped, `None` the template has none.
    flipped: Option<bool>,
    /// Its template, as an old patch index.
    template: u32,
}

/// Everything the mutation needs, computed by the validation.
struct Plan {
    /// The old patch nodes (vertex ids `0..np`).
    kept: Vec<Entity>,
    new_positions: Vec<DVec3>,
    node_start: u64,
    elems: Vec<PlannedElem>,
    elem_start: u64,
    delete_shells: Vec<Entity>,
    delete_nodes: Vec<Entity>,
    /// Cards naming old patch elements and their new element lists.
    elem_refs: Vec<(Entity, Vec<u64>)>,
    report: StitchReport,
}

/// Replace the old patch `old_patch` (its shell entities) by `new` (see the module docs).
///
/// On error the deck is untouched. On success the report says what was done.
pub fn stitch(
    deck: &mut Deck,
    old_patch: &[Entity],
    new: &NewMesh,
    o: &StitchOptions,
) -> Result<StitchReport, StitchError> {
    let plan = validate(deck, old_patch, new, o)?;
    Ok(commit(deck, plan))
}

/// Check a stitch without doing it: the report [`stitch`] would return, or its error.
pub fn dry_run(
    deck: &Deck,
    old_patch: &[Entity],
    new: &NewMesh,
    o: &StitchOptions,
) -> Result<StitchReport, StitchError> {
    validate(deck, old_patch, new, o).map(|p| p.report)
}

/// The mutation: spawns and deletions only, none of which can fail.
fn commit(deck: &mut Deck, plan: Plan) -> StitchReport {
    let new_ents = deck.add_nodes_labelled(plan.node_start, &plan.new_positions);
    let np = plan.kept.len();
    let thickness: Vec<Option<(f64, usize)>> = plan
        .elems
        .iter()
        .map(|el| el.thickness.map(|t| (t, el.vs.len())))
        .collect();
    let shells = plan.elems.into_iter().map(|el| {
        let nodes: SmallVec<[Entity; 4]> = el
            .vs
            .iter()
            .map(|&v| {
                let v = v as usize;
                if v < np {
                    plan.kept[v]
                } else {
                    new_ents[v - np]
                }
            })
            .collect();
        (el.kind, el.card, el.pid, nodes)
    });
    let shell_ents = deck.add_shells_labelled(plan.elem_start, shells);
    for (e, t) in shell_ents.into_iter().zip(thickness) {
        if let Some((t, k)) = t {
            // The entity was just spawned, so the insertion cannot fail.
            let _ = deck
                .world
                .insert_one(e, Thickness(SmallVec::from_elem(t, k)));
        }
    }
    for (e, list) in plan.elem_refs {
        if let Ok(mut r) = deck.world.get::<&mut ElemRefs>(e) {
            r.elements = list;
        }
        let _ = deck.world.insert_one(e, Modified);
    }
    for e in plan.delete_shells {
        deck.delete_element(e);
    }
    for e in plan.delete_nodes {
        deck.delete_node(e);
    }
    plan.report
}

/// An old patch shell, read once.
struct OldShell {
    label: u64,
    /// Corner nodes as local patch node ids.
    ids: SmallVec<[u32; 4]>,
    /// The old-edge slot of side `c` (corners `c`, `c + 1`), `u32::MAX` where they repeat.
    sides: SmallVec<[u32; 4]>,
    card: CardName,
    pid: u64,
    /// Mean of its per-corner thicknesses, if it has them.
    thickness: Option<f64>,
}

/// Per old patch edge (local node ids, `a < b`).
#[derive(Clone, Copy, Default)]
struct OldEdge {
    /// Old patch elements using it.
    patch: u32,
    /// Shells outside the patch using it.
    outside: u32,
    /// Smallest label of such an outside shell.
    outside_label: u64,
    /// Direction in the first old patch element using it: true when it runs a → b.
    forward: bool,
}

#[inline]
fn key(a: u32, b: u32) -> (u32, u32) {
    if a < b {
        (a, b)
    } else {
        (b, a)
    }
}

/// Normal (not normalised) of a 3/4-corner polygon: the cross product of the diagonals for a
/// quad, of two edges for a triangle.
fn normal(p: &[DVec3]) -> DVec3 {
    if p.len() == 4 {
        (p[2] - p[0]).cross(p[3] - p[1])
    } else {
        (p[1] - p[0]).cross(p[2] - p[0])
    }
}

fn fmt_pos(p: DVec3) -> String {
    format!("({}, {}, {})", p.x, p.y, p.z)
}

/// Undirected edges between vertex ids `0..n`, each with a slot `0..len()`: a compressed row
/// table over the smaller end, each row sorted (slots in (smaller, larger) end order, so
/// anything kept per slot does not depend on the insertion order). Linear to build, a short
/// row scan to look up: no hashing over millions of edges. (Not
/// [`crate::systems::topology::EdgeTable`]: that one is of a [`crate::view::SurfaceView`]'s
/// elements; these edges are of old patch ids and new-mesh vertex ids.)
struct EdgeSlots {
    /// Row `a` is `other[start[a]..start[a + 1]]`: the larger ends of the edges at `a`.
    start: Vec<u32>,
    other: Vec<u32>,
}

impl EdgeSlots {
    /// The table of the edges `(a, b)`, `a != b`, given in any order and with repeats.
    fn build(n: usize, edges: impl Iterator<Item = (u32, u32)> + Clone) -> EdgeSlots {
        let mut start = vec![0u32; n + 2];
        for (a, b) in edges.clone() {
            start[a.min(b) as usize + 2] += 1;
        }
        for i in 2..start.len() {
            start[i] += start[i - 1];
        }
        let mut other = vec![0u32; start[n + 1] as usize];
        for (a, b) in edges {
            let (lo, hi) = key(a, b);
            let at = &mut start[lo as usize + 1];
            other[*at as usize] = hi;
            *at += 1;
        }
        // start[a + 1] is now the end of row a; sort and dedup each row in place, compacting
        let mut w = 0usize;
        let mut r = 0usize;
        for a in 0..n {
            let end = start[a + 1] as usize;
            let row = &mut other[r..end];
            row.sort_unstable();
            let from = w;
            for i in r..end {
                if w == from || other[w - 1] != other[i] {
                    other[w] = other[i];
                    w += 1;
                }
            }
            start[a] = from as u32;
            r = end;
        }
        start[n] = w as u32;
        start.truncate(n + 1);
        other.truncate(w);
        EdgeSlots { start, other }
    }

    fn slot(&self, a: u32, b: u32) -> Option<u32> {
        let (lo, hi) = key(a, b);
        let (s, e) = (
            *self.start.get(lo as usize)? as usize,
            *self.start.get(lo as usize + 1)? as usize,
        );
        self.other[s..e]
            .iter()
            .position(|&x| x == hi)
            .map(|i| (s + i) as u32)
    }

    fn len(&self) -> usize {
        self.other.len()
    }
}

/// A uniform grid over 3D points: integer cell coordinates relative to an origin.
struct Grid {
    origin: DVec3,
    inv: f64,
}

impl Grid {
    fn cell(&self, p: DVec3) -> [i64; 3] {
        let q = (p - self.origin) * self.inv;
        [q.x.floor() as i64, q.y.floor() as i64, q.z.floor() as i64]
    }
}

/// Distance from `p` to the segment `ab`.
pub(crate) fn dist_point_segment(p: DVec3, a: DVec3, b: DVec3) -> f64 {
    let d = b - a;
    let l2 = d.length_squared();
    let t = if l2 > 0.0 {
        ((p - a).dot(d) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + d * t - p).length()
}

fn validate(
    deck: &Deck,
    old_patch: &[Entity],
    new: &NewMesh,
    o: &StitchOptions,
) -> Result<Plan, StitchError> {
    let w = &deck.world;
    for (name, value) in [
        ("duplicate_tolerance", o.duplicate_tolerance),
        ("degenerate_ratio", o.degenerate_ratio),
    ] {
        if !(value.is_finite() && value >= 0.0) {
            return Err(StitchError::InvalidOption {
                name,
                value,
                problem: "give a finite number, 0 or more".into(),
            });
        }
    }
    if old_patch.is_empty() {
        return Err(StitchError::EmptyPatch);
    }
    if new.elems.is_empty() {
        return Err(StitchError::EmptyNewMesh);
    }

    // --- The old patch: shells, their nodes (local ids), their edges. ---
    let mut shell_index = EntityIndex::default();
    let mut olds: Vec<OldShell> = Vec::with_capacity(old_patch.len());
    // the old patch nodes, local ids in order of first use
    let mut local = EntityIndex::default();
    let mut ppos: Vec<DVec3> = Vec::new();
    let mut plabel: Vec<u64> = Vec::new();
    // random access through views: each component table is borrowed once, not per lookup
    let shell_view = w.view::<(&Shell, &ElemLabel, Option<&Thickness>, Option<&PartId>)>();
    let node_view = w.view::<(&Position, &NodeLabel)>();
    for (i, &e) in old_patch.iter().enumerate() {
        let Some((shell, label, thick, pid)) = shell_view.get(e) else {
            return Err(StitchError::BadPatch {
                index: i,
                problem: format!(
                    "entity {e:?} is not a shell element of the deck (deleted, or not a shell); pass the patch's shell entities"
                ),
            });
        };
        let label = label.0;
        if let Some(j) = shell_index.get(e) {
            return Err(StitchError::BadPatch {
                index: i,
                problem: format!(
                    "element {label} is listed twice (also entry {j}); list every patch shell once"
                ),
            });
        }
        if !shell.mid.is_empty() || matches!(shell.kind, ShellKind::Tria6 | ShellKind::Quad8) {
            return Err(StitchError::QuadraticNotSupported {
                element: label,
                card: String::from_utf8_lossy(&shell.card).into_owned(),
                nodes: shell.nodes.len() + shell.mid.len(),
            });
        }
        if !(3..=4).contains(&shell.nodes.len()) {
            return Err(StitchError::BadPatch {
                index: i,
                problem: format!(
                    "element {label} has {} corner nodes; only 3/4-node shells can be replaced",
                    shell.nodes.len()
                ),
            });
        }
        shell_index.push(e);
        let mut ids: SmallVec<[u32; 4]> = SmallVec::new();
        for &n in &shell.nodes {
            let id = match local.get(n) {
                Some(id) => id,
                None => {
                    let Some((p, l)) = node_view.get(n) else {
                        return Err(StitchError::BadPatch {
                            index: i,
                            problem: format!(
                                "element {label} names a node that is not in the deck (deleted); repair the deck first"
                            ),
                        });
                    };
                    let id = local.push(n);
                    ppos.push(p.0);
                    plabel.push(l.0);
                    id
                }
            };
            ids.push(id);
        }
        let thickness = thick
            .filter(|t| !t.0.is_empty())
            .map(|t| t.0.iter().sum::<f64>() / t.0.len() as f64);
        olds.push(OldShell {
            label,
            ids,
            sides: SmallVec::new(),
            card: shell.card.clone(),
            pid: pid.map(|p| p.0).unwrap_or(0),
            thickness,
        });
    }
    let np = local.entities().len();
    // Old patch edges: a slot each, its use counted in old patch order (the first use gives
    // the direction).
    let old_table = EdgeSlots::build(
        np,
        olds.iter()
            .flat_map(|o| {
                let k = o.ids.len();
                (0..k).map(move |c| (o.ids[c], o.ids[(c + 1) % k]))
            })
            .filter(|(a, b)| a != b),
    );
    let mut old_edges = vec![
        OldEdge {
            outside_label: u64::MAX,
            ..OldEdge::default()
        };
        old_table.len()
    ];
    for old in &mut olds {
        let k = old.ids.len();
        for c in 0..k {
            let (a, b) = (old.ids[c], old.ids[(c + 1) % k]);
            let slot = if a == b {
                u32::MAX
            } else {
                // every side was put in the table
                let slot = old_table.slot(a, b).unwrap_or(u32::MAX);
                if let Some(x) = old_edges.get_mut(slot as usize) {
                    if x.patch == 0 {
                        x.forward = a < b;
                    }
                    x.patch += 1;
                }
                slot
            };
            old.sides.push(slot);
        }
    }

    // --- One pass over the deck's other shells: which patch nodes and edges they use. ---
    // `outside_label[n]`: smallest label of an outside shell using patch node n (u64::MAX: none).
    let mut outside_label = vec![u64::MAX; np];
    for (e, shell, label) in w.query::<(Entity, &Shell, &ElemLabel)>().iter() {
        if shell_index.get(e).is_some() {
            continue;
        }
        let mut ids: SmallVec<[u32; 4]> = SmallVec::new();
        let mut any = false;
        for (k, n) in shell.nodes.iter().chain(&shell.mid).enumerate() {
            let id = local.get(*n);
            if let Some(id) = id {
                any = true;
                let s = &mut outside_label[id as usize];
                *s = (*s).min(label.0);
            }
            if k < shell.nodes.len() {
                ids.push(id.unwrap_or(u32::MAX));
            }
        }
        if !any {
            continue;
        }
        let k = ids.len();
        for c in 0..k {
            let (a, b) = (ids[c], ids[(c + 1) % k]);
            if a == u32::MAX || b == u32::MAX || a == b {
                continue;
            }
            if let Some(x) = old_table
                .slot(a, b)
                .and_then(|slot| old_edges.get_mut(slot as usize))
            {
                x.outside += 1;
                x.outside_label = x.outside_label.min(label.0);
            }
        }
    }
    let referenced: Vec<bool> = plabel
        .iter()
        .map(|l| deck.model.referenced_nodes.contains(l))
        .collect();

    // --- New nodes: vertex ids (kept = local patch id, new = np + k). ---
    let describe = |i: usize| -> String {
        match new.nodes.get(i) {
            Some(NewNode::Keep(e)) => match local.get(*e) {
                Some(id) => format!("NewMesh node {i} (kept node {})", plabel[id as usize]),
                None => format!("NewMesh node {i} (kept entity {e:?})"),
            },
            Some(NewNode::New(p)) => format!("NewMesh node {i} (new at {})", fmt_pos(*p)),
            None => format!("NewMesh node {i} (out of range)"),
        }
    };
    let mut vid: Vec<u32> = Vec::with_capacity(new.nodes.len());
    let mut kept_by: Vec<u32> = vec![u32::MAX; np];
    let mut new_positions: Vec<DVec3> = Vec::new();
    for (i, n) in new.nodes.iter().enumerate() {
        match *n {
            NewNode::Keep(e) => {
                let Some(id) = local.get(e) else {
                    let what = match w.get::<&NodeLabel>(e) {
                        Ok(l) => format!("node {} is not a node of an old patch shell", l.0),
                        Err(_) => "the entity is not a node of the deck".to_string(),
                    };
                    return Err(StitchError::BadNode {
                        index: i,
                        node: describe(i),
                        problem: format!(
                            "{what}; keep only nodes of the patch, or make a NewNode::New at its position"
                        ),
                    });
                };
                if kept_by[id as usize] != u32::MAX {
                    return Err(StitchError::BadNode {
                        index: i,
                        node: describe(i),
                        problem: format!(
                            "node {} is also kept by NewMesh node {}; keep each node once and use that index in every element",
                            plabel[id as usize], kept_by[id as usize]
                        ),
                    });
                }
                kept_by[id as usize] = i as u32;
                vid.push(id);
            }
            NewNode::New(p) => {
                if !p.is_finite() {
                    return Err(StitchError::BadNode {
                        index: i,
                        node: describe(i),
                        problem: "the position is not finite; fix the stage that made it".into(),
                    });
                }
                vid.push((np + new_positions.len()) as u32);
                new_positions.push(p);
            }
        }
    }
    let pos_of = |v: u32| -> DVec3 {
        let v = v as usize;
        if v < np {
            ppos[v]
        } else {
            new_positions[v - np]
        }
    };
    // Describe a vertex id (for edges) through the NewMesh node that holds it.
    let node_of_vid = |v: u32| -> usize {
        let v = v as usize;
        if v < np {
            kept_by[v] as usize
        } else {
            // New vertex ids follow NewMesh order among the new nodes.
            new_node_index(&new.nodes, v - np)
        }
    };

    // --- Tolerance: the bounding box of old patch nodes and new nodes. ---
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for p in ppos.iter().chain(&new_positions) {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let diag = (hi - lo).length();
    let tol = if diag.is_finite() {
        o.duplicate_tolerance * diag
    } else {
        0.0
    };

    // --- 1. Duplicate nodes: new nodes against each other and against surviving old nodes. ---
    {
        let survives =
            |id: usize| kept_by[id] != u32::MAX || outside_label[id] != u64::MAX || referenced[id];
        // Points in a fixed order: surviving old nodes (patch order), then new nodes.
        let mut pts: Vec<(u32, DVec3)> = Vec::new();
        for (id, &p) in ppos.iter().enumerate() {
            if survives(id) {
                pts.push((id as u32, p));
            }
        }
        let first_new = pts.len();
        for (k, p) in new_positions.iter().enumerate() {
            pts.push(((np + k) as u32, *p));
        }
        // every pair within the tolerance (crate::nearby: parallel, sorted); a pair with a new
        // point conflicts unless both of its points may coincide, and the first conflict by
        // its later point, then its earlier one, is reported
        let xs: Vec<DVec3> = pts.iter().map(|x| x.1).collect();
        let coincide_ok = |x: u32| {
            let i = node_of_vid(x);
            ((x as usize) >= np || kept_by[x as usize] != u32::MAX)
                && new.may_coincide.get(i).copied().unwrap_or(false)
        };
        let conflict = crate::nearby::pairs_within(&xs, tol)
            .into_iter()
            .filter(|&(_, j)| j as usize >= first_new)
            .filter(|&(i, j)| !(coincide_ok(pts[i as usize].0) && coincide_ok(pts[j as usize].0)))
            .min_by_key(|&(i, j)| (j, i))
            .map(|(i, j)| {
                let (i, j) = (i as usize, j as usize);
                (pts[i].0, pts[j].0, (xs[j] - xs[i]).length())
            });
        if let Some((u, v, d)) = conflict {
            let da = |x: u32| {
                if (x as usize) < np && kept_by[x as usize] == u32::MAX {
                    let x = x as usize;
                    if outside_label[x] != u64::MAX {
                        format!(
                            "old node {} (used by element {} outside the patch)",
                            plabel[x], outside_label[x]
                        )
                    } else {
                        format!("old node {} (kept: another card references it)", plabel[x])
                    }
                } else {
                    describe(node_of_vid(x))
                }
            };
            return Err(StitchError::DuplicateNode {
                a: da(u),
                b: da(v),
                distance: d,
                tolerance: tol,
            });
        }
    }

    // --- 2. Elements (checked in parallel; the first error in NewMesh order is returned). ---
    let mut checked: Vec<Result<PlannedElem, StitchError>> = new
        .elems
        .par_iter()
        .enumerate()
        .map(|(j, el)| {
            let bad = |problem: String| StitchError::BadElement { index: j, problem };
            let k = el.corners.len();
            if !(3..=4).contains(&k) {
                return Err(bad(format!(
                    "has {k} corners; give 3 (triangle) or 4 (quad)"
                )));
            }
            for (c, &n) in el.corners.iter().enumerate() {
                if n as usize >= new.nodes.len() {
                    return Err(bad(format!(
                        "corner {c} is node index {n}, but the new mesh has {} nodes (0..{}); fix the index",
                        new.nodes.len(),
                        new.nodes.len().saturating_sub(1)
                    )));
                }
            }
            for c in 0..k {
                for d in c + 1..k {
                    if el.corners[c] == el.corners[d] {
                        return Err(bad(format!(
                            "corners {c} and {d} are the same node ({}); an element needs {k} distinct nodes",
                            describe(el.corners[c] as usize)
                        )));
                    }
                }
            }
            let Some(ti) = shell_index.get(el.template) else {
                return Err(bad(format!(
                    "its template {:?} is not a shell of the old patch; name the old patch shell the element lies on",
                    el.template
                )));
            };
            let vs: SmallVec<[u32; 4]> = el.corners.iter().map(|&n| vid[n as usize]).collect();
            let ps: SmallVec<[DVec3; 4]> = vs.iter().map(|&v| pos_of(v)).collect();
            let nrm = normal(&ps);
            let longest2 = (0..k)
                .map(|c| (ps[(c + 1) % k] - ps[c]).length_squared())
                .fold(0.0f64, f64::max);
            // NaN compares false: a non-finite area is degenerate too.
            let has_area = nrm.length() > o.degenerate_ratio * longest2;
            if !has_area {
                return Err(bad(format!(
                    "is degenerate (zero area relative to its edges: {}); remove it or move its nodes apart",
                    ps.iter().map(|p| fmt_pos(*p)).collect::<Vec<_>>().join(", ")
                )));
            }
            let old = &olds[ti as usize];
            let tp: SmallVec<[DVec3; 4]> = old.ids.iter().map(|&n| ppos[n as usize]).collect();
            let tnrm = normal(&tp);
            let flipped = (tnrm.length_squared() > 0.0 && tnrm.is_finite())
                .then(|| nrm.dot(tnrm) <= 0.0);
            Ok(PlannedElem {
                kind: if k == 3 {
                    ShellKind::Tria3
                } else {
                    ShellKind::Quad4
                },
                card: card_for(deck.format, &old.card, k),
                pid: old.pid,
                thickness: old.thickness,
                vs,
                flipped,
                template: ti,
            })
        })
        .collect();
    if let Some(i) = checked.iter().position(|c| c.is_err()) {
        checked.swap_remove(i)?;
    }
    // (no error: the allocation is reused)
    let elems: Vec<PlannedElem> = checked.into_iter().flatten().collect();
    let mut counts = ElemCounts::default();
    let mut flipped = 0usize;
    let mut unknown = 0usize;
    let mut first_flip: Option<(usize, String)> = None;
    for (j, el) in elems.iter().enumerate() {
        match el.flipped {
            Some(true) => {
                flipped += 1;
                if first_flip.is_none() {
                    first_flip = Some((
                        j,
                        format!(
                            "its normal points against that of template element {}",
                            olds[el.template as usize].label
                        ),
                    ));
                }
            }
            Some(false) => {}
            None => unknown += 1,
        }
        if el.vs.len() == 3 {
            counts.tria += 1;
        } else {
            counts.quad += 1;
        }
    }
    let evids: Vec<&SmallVec<[u32; 4]>> = elems.iter().map(|el| &el.vs).collect();

    // (corners are distinct, so every side is an edge)
    let new_table = EdgeSlots::build(
        np + new_positions.len(),
        evids.iter().flat_map(|vs| {
            let k = vs.len();
            (0..k).map(move |c| (vs[c], vs[(c + 1) % k]))
        }),
    );
    // per element side (in element order) its new-edge slot, and per slot its use count
    let eslots: Vec<SmallVec<[u32; 4]>> = evids
        .par_iter()
        .map(|vs| {
            let k = vs.len();
            (0..k)
                .map(|c| new_table.slot(vs[c], vs[(c + 1) % k]).unwrap_or(u32::MAX))
                .collect()
        })
        .collect();
    let mut new_count = vec![0u32; new_table.len()];
    for &sl in eslots.iter().flatten() {
        if let Some(x) = new_count.get_mut(sl as usize) {
            *x += 1;
        }
    }

    // --- 3. Frozen edges and nodes, in old patch order. ---
    let mut frozen_edges = 0usize;
    let mut reversed = 0usize;
    let mut first_rev: Option<(usize, String)> = None;
    {
        for old in &olds {
            let ids = &old.ids;
            let k = ids.len();
            for c in 0..k {
                let (a, b) = (ids[c], ids[(c + 1) % k]);
                let Some(&oe) = old_edges.get(old.sides[c] as usize) else {
                    continue; // a repeated corner
                };
                // Each edge once: at its first direction's owner.
                if oe.outside == 0 || (a < b) != oe.forward {
                    continue;
                }
                let found = new_table.slot(a, b).map_or(0, |sl| new_count[sl as usize]);
                if found != oe.patch {
                    return Err(StitchError::FrozenEdgeMissing {
                        a: plabel[a as usize],
                        b: plabel[b as usize],
                        outside: oe.outside_label,
                        found,
                        expected: oe.patch,
                    });
                }
            }
        }
        // Count each frozen edge once, and reversed runs (in NewMesh order).
        for oe in &old_edges {
            if oe.outside > 0 {
                frozen_edges += 1;
            }
        }
        for (j, vs) in evids.iter().enumerate() {
            let k = vs.len();
            for c in 0..k {
                let (a, b) = (vs[c], vs[(c + 1) % k]);
                if (a as usize) >= np || (b as usize) >= np {
                    continue;
                }
                if let Some(oe) = old_table.slot(a, b).map(|sl| old_edges[sl as usize]) {
                    if oe.outside > 0 && oe.patch == 1 && (a < b) != oe.forward {
                        reversed += 1;
                        if first_rev.is_none() {
                            first_rev = Some((
                                j,
                                format!(
                                    "it runs frozen edge {}-{} the way outside element {} does (the old patch element ran it the other way)",
                                    plabel[a as usize], plabel[b as usize], oe.outside_label
                                ),
                            ));
                        }
                        break;
                    }
                }
            }
        }
    }
    let mut frozen_nodes = 0usize;
    for id in 0..np {
        if outside_label[id] != u64::MAX {
            frozen_nodes += 1;
            if kept_by[id] == u32::MAX {
                return Err(StitchError::FrozenNodeNotKept {
                    label: plabel[id],
                    outside: outside_label[id],
                });
            }
        }
    }

    // --- 4. Non-manifold edges; 5. free edges (both in NewMesh order). ---
    // Free segments (end positions, and the free-boundary component = connected chain or loop
    // of free edges, by union-find over their nodes), in old patch order.
    let mut comp: Vec<u32> = (0..np as u32).collect();
    fn find(comp: &mut [u32], mut x: u32) -> u32 {
        while comp[x as usize] != x {
            let up = comp[comp[x as usize] as usize];
            comp[x as usize] = up;
            x = up;
        }
        x
    }
    let free_segments: Vec<(DVec3, DVec3, u32)> = {
        let mut segs = Vec::new();
        for old in &olds {
            let ids = &old.ids;
            let k = ids.len();
            for c in 0..k {
                let (a, b) = (ids[c], ids[(c + 1) % k]);
                let Some(&oe) = old_edges.get(old.sides[c] as usize) else {
                    continue; // a repeated corner
                };
                if oe.patch == 1 && oe.outside == 0 {
                    segs.push((ppos[a as usize], ppos[b as usize], a));
                    let (ra, rb) = (find(&mut comp, a), find(&mut comp, b));
                    comp[ra.max(rb) as usize] = ra.min(rb);
                }
            }
        }
        segs.into_iter()
            .map(|(p, q, a)| (p, q, find(&mut comp, a)))
            .collect()
    };
    let seg_len = free_segments
        .iter()
        .map(|(a, b, _)| (*b - *a).length())
        .fold(0.0f64, f64::max);
    let seg_cell = seg_len.max(tol).max(diag * 1e-12);
    let seg_grid = Grid {
        origin: lo,
        inv: if seg_cell > 0.0 && seg_cell.is_finite() {
            1.0 / seg_cell
        } else {
            0.0
        },
    };
    let mut seg_cells: FxHashMap<[i64; 3], Vec<u32>> = FxHashMap::default();
    for (s, (a, b, _)) in free_segments.iter().enumerate() {
        let c0 = seg_grid.cell(a.min(*b) - DVec3::splat(tol));
        let c1 = seg_grid.cell(a.max(*b) + DVec3::splat(tol));
        for x in c0[0]..=c1[0] {
            for y in c0[1]..=c1[1] {
                for z in c0[2]..=c1[2] {
                    seg_cells.entry([x, y, z]).or_default().push(s as u32);
                }
            }
        }
    }
    // The free-boundary components within the tolerance of `p`, ascending.
    let on_free = |p: DVec3| -> SmallVec<[u32; 2]> {
        let mut out: SmallVec<[u32; 2]> = SmallVec::new();
        if let Some(list) = seg_cells.get(&seg_grid.cell(p)) {
            for &s in list {
                let (a, b, c) = free_segments[s as usize];
                if dist_point_segment(p, a, b) <= tol && !out.contains(&c) {
                    out.push(c);
                }
            }
        }
        out
    };
    let mut non_manifold = 0usize;
    let mut new_free = 0usize;
    let mut seen = vec![false; new_table.len()];
    for (j, vs) in evids.iter().enumerate() {
        let k = vs.len();
        for c in 0..k {
            let (a, b) = (vs[c], vs[(c + 1) % k]);
            let kk = key(a, b);
            let slot = eslots[j][c] as usize;
            let count = new_count[slot];
            let old = if (a as usize) < np && (b as usize) < np {
                old_table.slot(a, b).map(|sl| old_edges[sl as usize])
            } else {
                None
            };
            if count > 2 {
                let nm = |x: u32| {
                    new.on_non_manifold_line
                        .get(node_of_vid(x))
                        .copied()
                        .unwrap_or(false)
                };
                let doubled = |x: u32| {
                    new.may_coincide
                        .get(node_of_vid(x))
                        .copied()
                        .unwrap_or(false)
                };
                if old.is_some_and(|x| x.patch >= count)
                    || (nm(a) && nm(b))
                    || (doubled(a) && doubled(b))
                {
                    if !seen[slot] {
                        seen[slot] = true;
                        non_manifold += 1;
                    }
                    continue;
                }
                let elems: Vec<usize> = evids
                    .iter()
                    .enumerate()
                    .filter(|(_, v)| {
                        let m = v.len();
                        (0..m).any(|c| key(v[c], v[(c + 1) % m]) == kk)
                    })
                    .map(|(i, _)| i)
                    .take(8)
                    .collect();
                return Err(StitchError::NonManifoldEdge {
                    a: describe(node_of_vid(a)),
                    b: describe(node_of_vid(b)),
                    count,
                    elems,
                });
            }
            if count == 1 {
                if old.is_some_and(|x| x.outside > 0) {
                    continue; // frozen (checked above)
                }
                // Both ends on the same free chain or loop (an edge from a hole to the outer
                // boundary is a crack, not a boundary edge).
                let ca = on_free(pos_of(a));
                if !ca.is_empty() && on_free(pos_of(b)).iter().any(|c| ca.contains(c)) {
                    new_free += 1;
                    continue;
                }
                return Err(StitchError::FreeEdgeInside {
                    a: describe(node_of_vid(a)),
                    b: describe(node_of_vid(b)),
                    elem: j,
                    tolerance: tol,
                });
            }
        }
    }

    // --- 6. Orientation. ---
    if o.reject_flipped && flipped + reversed > 0 {
        let (first, detail) = match (first_flip, first_rev) {
            (Some(f), Some(r)) => {
                if f.0 <= r.0 {
                    f
                } else {
                    r
                }
            }
            (Some(f), None) => f,
            (None, Some(r)) => r,
            (None, None) => (0, String::new()),
        };
        return Err(StitchError::Flipped {
            count: flipped + reversed,
            first,
            detail,
        });
    }

    // --- Labels. ---
    let (limits, why) = label_limits(deck);
    let node_start = match o.node_label_start {
        Some(s) => s,
        None => deck.model.max_node_label.saturating_add(1),
    };
    let elem_start = match o.elem_label_start {
        Some(s) => s,
        None => deck.model.max_elem_label.saturating_add(1),
    };
    let node_range = check_range(
        "node",
        node_start,
        new_positions.len() as u64,
        limits[0],
        why[0],
        o.node_label_start.is_some(),
        |l| deck.model.nodes.get(&l).map(|_| "a node".to_string()),
    )?;
    let other_ids: FxHashMap<u64, String> = if o.elem_label_start.is_some() {
        let last = elem_start.saturating_add(elems.len() as u64 - 1);
        w.query::<&NodeRefs>()
            .iter()
            .filter_map(|r| {
                r.id.filter(|&id| id >= elem_start && id <= last)
                    .map(|id| (id, format!("a {} card", r.card)))
            })
            .collect()
    } else {
        FxHashMap::default()
    };
    let elem_range = check_range(
        "element",
        elem_start,
        elems.len() as u64,
        limits[1],
        why[1],
        o.elem_label_start.is_some(),
        |l| {
            if deck.model.elements.contains_key(&l) {
                Some("a shell element".to_string())
            } else {
                other_ids.get(&l).cloned()
            }
        },
    )?;

    // --- Deletions. ---
    let mut delete_shells: Vec<(u64, Entity)> = old_patch
        .iter()
        .zip(&olds)
        .map(|(&e, old)| (old.label, e))
        .collect();
    delete_shells.sort_unstable_by_key(|x| x.0);
    let mut delete_nodes: Vec<(u64, Entity)> = Vec::new();
    let mut kept_referenced = Vec::new();
    for id in 0..np {
        if kept_by[id] != u32::MAX || outside_label[id] != u64::MAX {
            continue;
        }
        if referenced[id] {
            kept_referenced.push(plabel[id]);
        } else {
            delete_nodes.push((plabel[id], local.entities()[id]));
        }
    }
    delete_nodes.sort_unstable_by_key(|x| x.0);
    kept_referenced.sort_unstable();

    // --- Cards naming patch elements. ---
    let mut new_of: Vec<SmallVec<[u64; 2]>> = vec![SmallVec::new(); olds.len()];
    for (j, el) in new.elems.iter().enumerate() {
        if let Some(t) = shell_index.get(el.template) {
            new_of[t as usize].push(elem_start + j as u64);
        }
    }
    let (elem_refs, ref_counts) = element_refs(deck, &olds, &new_of)?;

    let report = StitchReport {
        old_elements_deleted: delete_shells.len(),
        old_nodes_deleted: delete_nodes.len(),
        nodes_kept: new.nodes.len() - new_positions.len(),
        kept_referenced_nodes: kept_referenced,
        new_nodes: new_positions.len(),
        new_elements: counts,
        node_labels: node_range,
        elem_labels: elem_range,
        checks: StitchChecks {
            frozen_edges,
            frozen_nodes,
            old_free_edges: free_segments.len(),
            new_edges: new_table.len(),
            new_free_edges: new_free,
            non_manifold_edges: non_manifold,
            flipped_elements: flipped,
            reversed_frozen_edges: reversed,
            orientation_unknown: unknown,
            tolerance: tol,
        },
        element_refs: ref_counts,
    };
    Ok(Plan {
        kept: local.into_entities(),
        new_positions,
        node_start,
        elems,
        elem_start,
        delete_shells: delete_shells.into_iter().map(|x| x.1).collect(),
        delete_nodes: delete_nodes.into_iter().map(|x| x.1).collect(),
        elem_refs,
        report,
    })
}

/// The new element lists of the cards that name old patch elements (in card order), or the
/// error for a card that cannot follow. `new_of[i]`: the new element labels whose template is
/// old patch shell `i`.
///
/// Every named old patch label is replaced, where it stands, by the new labels of its
/// elements (repeats dropped, first kept). An [`ElemRule::Each`] card then has one element per
/// copy to write (none: dropped); an [`ElemRule::List`] card that would become empty, and any
/// [`ElemRule::Fixed`] card, is an error.
#[allow(clippy::type_complexity)]
fn element_refs(
    deck: &Deck,
    olds: &[OldShell],
    new_of: &[SmallVec<[u64; 2]>],
) -> Result<(Vec<(Entity, Vec<u64>)>, ElemRefCounts), StitchError> {
    let w = &deck.world;
    let index: FxHashMap<u64, usize> = olds.iter().enumerate().map(|(i, o)| (o.label, i)).collect();
    let mut cards: Vec<(CardSpan, Entity)> = w
        .query::<(Entity, &ElemRefs, &Source)>()
        .iter()
        .filter(|(_, r, _)| r.elements.iter().any(|l| index.contains_key(l)))
        .map(|(e, _, s)| (s.0, e))
        .collect();
    cards.sort_unstable_by_key(|c| c.0);
    let mut out = Vec::with_capacity(cards.len());
    let mut n = ElemRefCounts::default();
    for (span, e) in cards {
        let (Ok(r), Ok(card)) = (w.get::<&ElemRefs>(e), w.get::<&NodeRefs>(e)) else {
            continue;
        };
        let first = r
            .elements
            .iter()
            .filter(|l| index.contains_key(l))
            .min()
            .copied()
            .unwrap_or(0);
        let at = || deck.sources.location(span, &card.card).to_string();
        if r.rule == ElemRule::Fixed {
            return Err(StitchError::ElementReferenced {
                at: at(),
                element: first,
                problem: "the card is attached to these very elements (a connector onto given shells, or a THRU range that new labels would not fill), so it cannot follow a remesh; leave its elements out of the patch, or attach it by property or grid instead".into(),
            });
        }
        let mut seen: FxHashSet<u64> = FxHashSet::default();
        let mut list = Vec::with_capacity(r.elements.len());
        let (mut removed, mut added) = (0, 0);
        for &l in &r.elements {
            match index.get(&l) {
                Some(&i) => {
                    removed += 1;
                    for &m in &new_of[i] {
                        if seen.insert(m) {
                            list.push(m);
                            added += 1;
                        }
                    }
                }
                None => {
                    if seen.insert(l) {
                        list.push(l);
                    }
                }
            }
        }
        match r.rule {
            ElemRule::Each => {
                n.each_cards += 1;
                n.each_copies += list.len();
                n.each_dropped += usize::from(list.is_empty());
            }
            _ => {
                if list.is_empty() {
                    return Err(StitchError::ElementReferenced {
                        at: at(),
                        element: first,
                        problem: "every element it lists is in the patch and no new element lies on one of them, so the list would be empty; remesh at a smaller size or leave these elements out of the patch".into(),
                    });
                }
                n.list_cards += 1;
                n.list_removed += removed;
                n.list_added += added;
            }
        }
        out.push((e, list));
    }
    Ok((out, n))
}

/// Index into `nodes` of the `k`-th [`NewNode::New`].
fn new_node_index(nodes: &[NewNode], k: usize) -> usize {
    nodes
        .iter()
        .enumerate()
        .filter(|(_, n)| matches!(n, NewNode::New(_)))
        .nth(k)
        .map_or(usize::MAX, |(i, _)| i)
}

/// Check a label range `start .. start + count`: below the limit and, when `explicit`, free.
fn check_range(
    what: &'static str,
    start: u64,
    count: u64,
    limit: u64,
    why: &str,
    explicit: bool,
    used: impl Fn(u64) -> Option<String>,
) -> Result<Option<LabelRange>, StitchError> {
    if count == 0 {
        return Ok(None);
    }
    let option = if what == "node" {
        "node_label_start"
    } else {
        "elem_label_start"
    };
    let last = start.checked_add(count - 1);
    let err = |problem: String| StitchError::Labels {
        what,
        first: start,
        last: last.unwrap_or(u64::MAX),
        problem,
    };
    if start == 0 {
        return Err(err(format!(
            "labels start at 1; set StitchOptions::{option} to 1 or more"
        )));
    }
    let Some(last) = last.filter(|&l| l <= limit) else {
        return Err(err(format!(
            "the range goes above {limit} ({why}); {}",
            if explicit {
                format!("set StitchOptions::{option} lower")
            } else {
                format!("the deck's labels are already near the limit: renumber the deck or set StitchOptions::{option} to a free range")
            }
        )));
    };
    if explicit {
        for l in start..=last {
            if let Some(by) = used(l) {
                return Err(err(format!(
                    "label {l} is already used by {by}; set StitchOptions::{option} to a free range (or leave it None to number above the deck's largest label)"
                )));
            }
        }
    }
    Ok(Some(LabelRange { first: start, last }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nastran_and_abaqus_cards_swap_within_their_family() {
        assert_eq!(&card_for(Format::Nastran, b"CQUAD4", 3)[..], b"CTRIA3");
        assert_eq!(&card_for(Format::Nastran, b"CQUADR", 3)[..], b"CTRIAR");
        assert_eq!(&card_for(Format::Nastran, b"CTRIAR", 4)[..], b"CQUADR");
        assert_eq!(&card_for(Format::Abaqus, b"S4R", 3)[..], b"S3R");
        assert_eq!(&card_for(Format::Abaqus, b"S3", 4)[..], b"S4");
        assert_eq!(&card_for(Format::Abaqus, b"M3D4R", 3)[..], b"M3D3");
        assert_eq!(
            &card_for(Format::LsDyna, b"ELEMENT_SHELL_THICKNESS", 3)[..],
            b"ELEMENT_SHELL_THICKNESS"
        );
    }

    #[test]
    fn a_label_range_above_the_limit_or_on_a_used_label_is_refused() {
        let free = |_| None;
        assert_eq!(
            check_range("node", 10, 5, 100, "x", true, free).unwrap(),
            Some(LabelRange {
                first: 10,
                last: 14
            })
        );
        let e = check_range("node", 98, 5, 100, "8 digits", true, free).unwrap_err();
        assert!(e.to_string().contains("above 100 (8 digits)"), "{e}");
        let e = check_range("element", 10, 5, 100, "x", true, |l| {
            (l == 12).then(|| "a shell element".to_string())
        })
        .unwrap_err();
        assert!(e.to_string().contains("label 12 is already used"), "{e}");
        let e = check_range("node", u64::MAX, 2, MAX_LABEL, "x", false, free).unwrap_err();
        assert!(e.to_string().contains("renumber"), "{e}");
        assert_eq!(
            check_range("node", 0, 0, 100, "x", true, free).unwrap(),
            None
        );
    }

    fn empty_deck(format: Format, style: DeckStyle) -> Deck {
        crate::deck::DeckBuilder::default()
            .finish(format, style)
            .unwrap()
    }

    #[test]
    fn label_limits_follow_the_decks_field_widths() {
        let small = DeckStyle::Nastran {
            nodes: NastranField::Small,
            elements: NastranField::Large,
        };
        let (l, _) = label_limits(&empty_deck(Format::Nastran, small));
        assert_eq!(l, [NASTRAN_SMALL_FIELD_MAX, NASTRAN_INTEGER_MAX]);
        let fixed = DeckStyle::LsDyna {
            nodes: DynaField::Fixed,
            elements: DynaField::Long,
        };
        let mut d = empty_deck(Format::LsDyna, fixed);
        assert_eq!(label_limits(&d).0, [DYNA_I8_MAX, MAX_LABEL]);
        // A deck that already has a 9-digit label uses I10 (or long) columns.
        d.model.max_node_label = 123_456_789;
        assert_eq!(label_limits(&d).0, [DYNA_I10_MAX, MAX_LABEL]);
        let (l, why) = label_limits(&empty_deck(Format::Abaqus, DeckStyle::Abaqus));
        assert_eq!(l, [ABAQUS_LABEL_MAX; 2]);
        assert!(why[0].contains("32-bit"));
    }

    #[test]
    fn point_segment_distance_clamps_to_the_ends() {
        let (a, b) = (DVec3::ZERO, DVec3::X);
        assert_eq!(dist_point_segment(DVec3::new(0.5, 1.0, 0.0), a, b), 1.0);
        assert_eq!(dist_point_segment(DVec3::new(2.0, 0.0, 0.0), a, b), 1.0);
        assert_eq!(dist_point_segment(DVec3::new(-3.0, 0.0, 4.0), a, a), 5.0);
    }

    #[test]
    fn edge_table_gives_each_undirected_edge_one_slot_in_end_order() {
        // repeats and both directions; vertex 3 has no edge; 5 is only a larger end
        let edges = [
            (1, 0),
            (0, 1),
            (2, 1),
            (0, 2),
            (1, 2),
            (4, 5),
            (2, 0),
            (1, 4),
        ];
        let t = EdgeSlots::build(6, edges.iter().copied());
        assert_eq!(t.len(), 5);
        let slots: Vec<_> = [(0, 1), (0, 2), (1, 2), (1, 4), (4, 5)]
            .iter()
            .map(|&(a, b)| (t.slot(a, b), t.slot(b, a)))
            .collect();
        for (i, s) in slots.iter().enumerate() {
            assert_eq!(*s, (Some(i as u32), Some(i as u32)));
        }
        for (a, b) in [(0, 3), (3, 4), (2, 4), (0, 5), (5, 9), (9, 10)] {
            assert_eq!(t.slot(a, b), None, "{a}-{b}");
        }
        let empty = EdgeSlots::build(0, std::iter::empty());
        assert_eq!((empty.len(), empty.slot(0, 1)), (0, None));
    }
}
