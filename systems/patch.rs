//! Stage 1 of the partitioner: **patch selection**. The Orphan Element Patch (OEP, paper §9) is
//! the set of shells being remeshed; everything else in the deck stays as it is and constrains
//! the patch through the nodes and edges they share.
//!
//! Rules (corner nodes only; edges as in [`crate::systems::topology`]):
//!
//! - **frozen edges**: edges of a patch element shared with an element outside the patch; with
//!   [`PatchOptions::by_part`], also edges shared by patch elements of different parts (the patch
//!   is then remeshed part by part). Both nodes of a frozen edge are [`NodeFlags::FROZEN`];
//! - **frozen nodes** also include every patch node used by a shell outside the patch, even one
//!   touching the patch at that vertex only;
//! - **free edges**: edges with exactly one element side in the whole deck (the deck's own
//!   boundary). Their nodes are [`NodeFlags::FREE`]; a free edge is never frozen (its node may
//!   still be frozen through another edge or a vertex contact) — except on a **seam**:
//! - **seam edges**: a free edge whose two nodes each coincide (within [`SEAM_TOLERANCE`] of the
//!   bounding-box diagonal) with another node of the deck is half of an unconnected seam (two
//!   boundaries meshed on top of each other, common where parts were meshed apart and never
//!   merged, or a tied interface). It is frozen, so the seam's two sides keep matching nodes;
//!   remeshing one side alone would leave the other side's nodes unmatched and put new nodes on
//!   top of each other. Counted in [`PatchReport::seam_edges`];
//! - **hard nodes**: patch nodes that something else in the deck references (connectors, rigid
//!   elements, loads, constraints, sets): [`NodeFlags::HARD`]. Later stages keep them in place.
//!
//! Degenerate edges `(a, a)` of elements with a repeated node are ignored by these rules. A
//! non-manifold edge (3+ element sides) whose elements are all in the patch (and, with `by_part`,
//! of one part) is neither frozen nor free; it is counted in [`PatchReport::non_manifold_edges`].
//!
//! [`select`] works on a [`SurfaceView`] alone (hot arrays, one [`EdgeTable`] of the whole view,
//! O(n log n) for the edge sort, linear otherwise, no per-element allocation); [`run`] does it on
//! a [`Deck`] and tags the world with the marker components [`InPatch`], [`FrozenNode`] and
//! [`HardNode`].

use std::fmt;
use std::str::FromStr;

use glam::DVec3;
use serde::Serialize;

use crate::deck::Deck;
use crate::systems::topology::EdgeTable;
use crate::view::{NodeIdx, SurfaceView};

/// Two nodes closer than this fraction of the bounding-box diagonal coincide (seam rule).
pub const SEAM_TOLERANCE: f64 = 1e-9;

/// Per node of `v`: does another node used by a shell coincide with it (within
/// [`SEAM_TOLERANCE`] of the diagonal of the used nodes' bounding box)? Exact ties included;
/// the pairs come from [`crate::nearby::pairs_within`] (parallel, linear).
pub fn coincident_nodes(v: &SurfaceView, used: &[bool]) -> Vec<bool> {
    let pos = &v.positions;
    let mut twin = vec![false; pos.len()];
    let idx: Vec<u32> = (0..pos.len() as u32)
        .filter(|&i| used[i as usize] && pos[i as usize].is_finite())
        .collect();
    if idx.len() < 2 {
        return twin;
    }
    let pts: Vec<DVec3> = idx.iter().map(|&i| pos[i as usize]).collect();
    let (lo, hi) = pts.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(a, b), p| (a.min(*p), b.max(*p)),
    );
    let tol = SEAM_TOLERANCE * (hi - lo).length();
    for (i, j) in crate::nearby::pairs_within(&pts, tol) {
        twin[idx[i as usize] as usize] = true;
        twin[idx[j as usize] as usize] = true;
    }
    twin
}

/// The syntax of a selection text, as shown in error messages.
pub const SELECTION_SYNTAX: &str = "all | pid:ID[,ID...] | elements:FIRST-LAST|LABEL[,...] | \
     box:XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX (for example pid:3,5 or elements:100-250,300)";

/// Which shells form the patch.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum PatchSelection {
    /// Every shell of the deck (text `all`).
    #[default]
    All,
    /// The shells of these part ids (text `pid:3,5`).
    Parts(Vec<u64>),
    /// The shells whose label lies in one of these inclusive ranges `(first, last)` (text
    /// `elements:100-250,300`; a single label is the range `(300, 300)`).
    Elements(Vec<(u64, u64)>),
    /// The shells whose centroid (mean of the corner positions) lies inside the box, bounds
    /// included; model units (mm) (text `box:xmin,ymin,zmin,xmax,ymax,zmax`).
    Box {
        /// Lower corner.
        min: DVec3,
        /// Upper corner.
        max: DVec3,
    },
}

impl fmt::Display for PatchSelection {
    /// The selection as text that [`PatchSelection::from_str`] reads back.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fn list<T>(
            f: &mut fmt::Formatter<'_>,
            items: &[T],
            one: impl Fn(&T) -> String,
        ) -> fmt::Result {
            let texts: Vec<String> = items.iter().map(one).collect();
            write!(f, "{}", texts.join(","))
        }
        match self {
            PatchSelection::All => write!(f, "all"),
            PatchSelection::Parts(ids) => {
                write!(f, "pid:")?;
                list(f, ids, |id| id.to_string())
            }
            PatchSelection::Elements(ranges) => {
                write!(f, "elements:")?;
                list(f, ranges, |&(a, b)| {
                    if a == b {
                        a.to_string()
                    } else {
                        format!("{a}-{b}")
                    }
                })
            }
            PatchSelection::Box { min, max } => write!(
                f,
                "box:{},{},{},{},{},{}",
                min.x, min.y, min.z, max.x, max.y, max.z
            ),
        }
    }
}

/// A selection text that does not follow [`SELECTION_SYNTAX`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("patch selection {input:?}: {problem} (at {token:?}); write one of: {SELECTION_SYNTAX}")]
pub struct SelectionSyntaxError {
    /// The whole selection text.
    pub input: String,
    /// The offending part of it.
    pub token: String,
    /// What is wrong with the token.
    pub problem: String,
}

impl FromStr for PatchSelection {
    type Err = SelectionSyntaxError;

    /// Read `all`, `pid:3,5`, `elements:100-250,300` or `box:xmin,ymin,zmin,xmax,ymax,zmax`.
    /// Keywords are case-insensitive; blanks around keywords and items are ignored.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let err = |token: &str, problem: String| SelectionSyntaxError {
            input: s.to_string(),
            token: token.to_string(),
            problem,
        };
        let text = s.trim();
        if text.is_empty() {
            return Err(err(text, "the selection is empty".into()));
        }
        let (kw, rest) = match text.split_once(':') {
            Some((k, r)) => (k.trim(), Some(r)),
            None => (text, None),
        };
        let kind = kw.to_ascii_lowercase();
        if kind == "all" {
            return match rest {
                Some(r) if !r.trim().is_empty() => {
                    Err(err(r.trim(), "`all` takes no list after it".into()))
                }
                _ => Ok(PatchSelection::All),
            };
        }
        if !matches!(kind.as_str(), "pid" | "elements" | "box") {
            return Err(err(
                kw,
                format!("unknown selection kind {kw:?}; the kinds are all, pid, elements, box"),
            ));
        }
        let Some(rest) = rest.filter(|r| !r.trim().is_empty()) else {
            return Err(err(text, format!("`{kind}:` needs a list after the colon")));
        };
        let items: Vec<&str> = rest.split(',').map(str::trim).collect();
        if let Some(i) = items.iter().position(|t| t.is_empty()) {
            return Err(err(
                rest,
                format!(
                    "item {} is empty (two commas in a row or a trailing comma)",
                    i + 1
                ),
            ));
        }
        let label = |t: &str, what: &str| -> Result<u64, SelectionSyntaxError> {
            t.parse::<u64>().map_err(|_| {
                err(
                    t,
                    format!("{t:?} is not {what} (a whole number, 0 or more)"),
                )
            })
        };
        match kind.as_str() {
            "pid" => {
                let ids = items
                    .iter()
                    .map(|t| label(t, "a part id"))
                    .collect::<Result<Vec<_>, _>>()?;
                Ok(PatchSelection::Parts(ids))
            }
            "elements" => {
                let mut ranges = Vec::with_capacity(items.len());
                for t in &items {
                    let (a, b) = match t.split_once('-') {
                        Some((a, b)) => (
                            label(a.trim(), "an element label").map_err(|e| err(t, e.problem))?,
                            label(b.trim(), "an element label").map_err(|e| err(t, e.problem))?,
                        ),
                        None => {
                            let a = label(t, "an element label or a range FIRST-LAST")?;
                            (a, a)
                        }
                    };
                    if a > b {
                        return Err(err(
                            t,
                            format!("the range starts above its end; write it as {b}-{a}"),
                        ));
                    }
                    ranges.push((a, b));
                }
                Ok(PatchSelection::Elements(ranges))
            }
            _ => {
                if items.len() != 6 {
                    return Err(err(
                        rest,
                        format!(
                            "a box needs 6 numbers (xmin,ymin,zmin,xmax,ymax,zmax), found {}",
                            items.len()
                        ),
                    ));
                }
                let mut v = [0.0f64; 6];
                for (x, t) in v.iter_mut().zip(&items) {
                    *x = t
                        .parse::<f64>()
                        .ok()
                        .filter(|x| x.is_finite())
                        .ok_or_else(|| err(t, format!("{t:?} is not a finite number")))?;
                }
                let (min, max) = (DVec3::new(v[0], v[1], v[2]), DVec3::new(v[3], v[4], v[5]));
                if let Some(problem) = box_problem(min, max) {
                    return Err(err(rest, problem));
                }
                Ok(PatchSelection::Box { min, max })
            }
        }
    }
}

/// What is wrong with a selection box, if anything.
fn box_problem(min: DVec3, max: DVec3) -> Option<String> {
    if !(min.is_finite() && max.is_finite()) {
        return Some(format!(
            "the box bounds must be finite numbers, found min ({min}) max ({max})"
        ));
    }
    for (axis, a, b) in [
        ("x", min.x, max.x),
        ("y", min.y, max.y),
        ("z", min.z, max.z),
    ] {
        if a > b {
            return Some(format!(
                "{axis}min = {a} is above {axis}max = {b}; swap them"
            ));
        }
    }
    None
}

/// Options of [`select`] / [`run`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PatchOptions {
    /// Freeze the edges between patch elements of different parts, so every part is remeshed on
    /// its own and part boundaries keep their nodes. Default `false` (the patch is remeshed as
    /// one surface; only edges shared with elements outside the patch are frozen).
    pub by_part: bool,
}

/// Per-node flags of a [`Patch`] (a small bit set).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize)]
pub struct NodeFlags(pub u8);

impl NodeFlags {
    /// No flag.
    pub const NONE: NodeFlags = NodeFlags(0);
    /// The node must not move: it lies on a frozen edge or is used by a shell outside the patch.
    pub const FROZEN: NodeFlags = NodeFlags(1);
    /// Something other than a shell references the node (connector, rigid element, load,
    /// constraint, set): later stages keep it in place and never delete it.
    pub const HARD: NodeFlags = NodeFlags(2);
    /// The node lies on a free edge (the deck's own boundary).
    pub const FREE: NodeFlags = NodeFlags(4);

    /// True when every flag of `other` is set in `self`.
    #[inline]
    pub fn contains(self, other: NodeFlags) -> bool {
        self.0 & other.0 == other.0
    }
    /// Set the flags of `other`.
    #[inline]
    pub fn insert(&mut self, other: NodeFlags) {
        self.0 |= other.0;
    }
    /// True when no flag is set.
    #[inline]
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }
}

impl std::ops::BitOr for NodeFlags {
    type Output = NodeFlags;
    fn bitor(self, rhs: NodeFlags) -> NodeFlags {
        NodeFlags(self.0 | rhs.0)
    }
}

impl std::ops::BitOrAssign for NodeFlags {
    fn bitor_assign(&mut self, rhs: NodeFlags) {
        self.0 |= rhs.0;
    }
}

/// Counts of a patch, for the CLI and the snapshots.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct PatchReport {
    /// Shells in the patch.
    pub elements: usize,
    /// Nodes used by the patch shells.
    pub nodes: usize,
    /// Part ids of the patch shells, sorted, each once.
    pub parts: Vec<u64>,
    /// Frozen edges (see the module docs).
    pub frozen_edges: usize,
    /// Patch nodes flagged [`NodeFlags::FROZEN`].
    pub frozen_nodes: usize,
    /// Patch nodes flagged [`NodeFlags::HARD`].
    pub hard_nodes: usize,
    /// Free edges of the patch (edges with one element side in the whole deck).
    pub free_edges: usize,
    /// Patch edges with 3 or more element sides in the whole deck (T-junctions).
    pub non_manifold_edges: usize,
    /// Free edges frozen because they are half of an unconnected seam (see the module docs);
    /// included in `frozen_edges`, not in `free_edges`.
    pub seam_edges: usize,
    /// Selected labels not found: part ids no shell carries (`pid:`), labels inside the element
    /// ranges that no shell has (`elements:`); 0 for `all` and `box:`.
    pub missing_labels: u64,
}

/// The selected patch.
#[derive(Clone, Debug, Default)]
pub struct Patch {
    /// The patch shells only, in the order of the full view (label-sorted for a deck's view),
    /// with their nodes; entity columns carried when the full view has them.
    pub view: SurfaceView,
    /// Flags per node of [`Patch::view`].
    pub node_flags: Vec<NodeFlags>,
    /// Frozen edges, as indices of [`Patch::view`], `a < b`, sorted ascending.
    pub frozen_edges: Vec<[NodeIdx; 2]>,
    /// Free edges, as indices of [`Patch::view`], `a < b`, sorted ascending.
    pub free_edges: Vec<[NodeIdx; 2]>,
    /// The counts.
    pub report: PatchReport,
}

/// Why no patch could be selected.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PatchError {
    /// The selection matches no shell.
    #[error("patch selection `{selection}` selects no shell element: {available}; {hint}")]
    EmptySelection {
        /// The selection as text.
        selection: String,
        /// What the deck has: shell count, label range, part ids, centroid extent.
        available: String,
        /// How to fix the selection.
        hint: String,
    },
    /// The selection box is not a box.
    #[error("patch selection box: {problem}; give finite bounds with min <= max on every axis, e.g. box:0,0,0,100,50,20")]
    InvalidBox {
        /// Lower corner as given.
        min: DVec3,
        /// Upper corner as given.
        max: DVec3,
        /// What is wrong.
        problem: String,
    },
    /// An element range starts above its end.
    #[error("patch selection element range {first}-{last} starts above its end; write it as {last}-{first}")]
    InvalidRange {
        /// First label as given.
        first: u64,
        /// Last label as given.
        last: u64,
    },
    /// The view's columns do not fit together (a hand-built view with a bug).
    #[error("surface view is inconsistent: {0}; build it with SurfaceView::of_deck or fill every column for every element and node")]
    InvalidView(String),
}

/// Marker component: the shell element is in the patch (set by [`run`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct InPatch;

/// Marker component: the node is a patch node that must not move ([`NodeFlags::FROZEN`]; set by
/// [`run`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FrozenNode;

/// Marker component: the node is a patch node that another card references
/// ([`NodeFlags::HARD`]; set by [`run`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct HardNode;

/// Check that the columns of `v` fit together and every corner index is in range.
fn check_view(v: &SurfaceView) -> Result<(), String> {
    let (ne, nn) = (v.elems.len(), v.positions.len());
    let cols = [
        ("elem_labels", v.elem_labels.len(), ne, "elements", false),
        ("parts", v.parts.len(), ne, "elements", false),
        ("kinds", v.kinds.len(), ne, "elements", false),
        ("elem_entities", v.elem_entities.len(), ne, "elements", true),
        ("node_labels", v.node_labels.len(), nn, "nodes", false),
        ("node_entities", v.node_entities.len(), nn, "nodes", true),
    ];
    for (name, len, want, of, may_be_empty) in cols {
        if len != want && !(may_be_empty && len == 0) {
            return Err(format!("column {name} has {len} entries for {want} {of}"));
        }
    }
    for (e, f) in v.elems.iter().enumerate() {
        let bad = f.n[..3].iter().any(|c| c.idx() >= nn)
            || (f.n[3] != NodeIdx::INVALID && f.n[3].idx() >= nn);
        if bad {
            return Err(format!(
                "element {} (index {e}) names node index {:?}, but the view has {nn} nodes",
                v.elem_labels[e],
                f.n.iter()
                    .map(|c| if *c == NodeIdx::INVALID {
                        -1
                    } else {
                        c.0 as i64
                    })
                    .collect::<Vec<_>>()
            ));
        }
    }
    Ok(())
}

/// The elements `sel` picks (one flag per element of `all`) and the count of selected labels
/// not found.
fn pick(all: &SurfaceView, sel: &PatchSelection) -> Result<(Vec<bool>, u64), PatchError> {
    let n = all.elems.len();
    match sel {
        PatchSelection::All => Ok((vec![true; n], 0)),
        PatchSelection::Parts(ids) => {
            let mut ids = ids.clone();
            ids.sort_unstable();
            ids.dedup();
            let mut found = vec![false; ids.len()];
            let keep = all
                .parts
                .iter()
                .map(|p| match ids.binary_search(p) {
                    Ok(i) => {
                        found[i] = true;
                        true
                    }
                    Err(_) => false,
                })
                .collect();
            let missing = found.iter().filter(|&&f| !f).count() as u64;
            Ok((keep, missing))
        }
        PatchSelection::Elements(ranges) => {
            if let Some(&(first, last)) = ranges.iter().find(|r| r.0 > r.1) {
                return Err(PatchError::InvalidRange { first, last });
            }
            // Merge into disjoint sorted ranges.
            let mut rs = ranges.clone();
            rs.sort_unstable();
            let mut merged: Vec<(u64, u64)> = Vec::with_capacity(rs.len());
            for (a, b) in rs {
                match merged.last_mut() {
                    Some(m) if a <= m.1.saturating_add(1) => m.1 = m.1.max(b),
                    _ => merged.push((a, b)),
                }
            }
            let mut hits = 0u64;
            let keep = all
                .elem_labels
                .iter()
                .map(|&l| {
                    // Last range starting at or below l.
                    let i = merged.partition_point(|r| r.0 <= l);
                    let inside = i > 0 && l <= merged[i - 1].1;
                    hits += inside as u64;
                    inside
                })
                .collect();
            // Labels are unique in a deck's view; count the asked labels without a shell.
            let asked: u128 = merged.iter().map(|r| (r.1 - r.0) as u128 + 1).sum();
            let missing = asked.saturating_sub(hits as u128).min(u64::MAX as u128) as u64;
            Ok((keep, missing))
        }
        PatchSelection::Box { min, max } => {
            if let Some(problem) = box_problem(*min, *max) {
                return Err(PatchError::InvalidBox {
                    min: *min,
                    max: *max,
                    problem,
                });
            }
            let keep = (0..n)
                .map(|e| {
                    let c = centroid(all, e);
                    c.cmpge(*min).all() && c.cmple(*max).all()
                })
                .collect();
            Ok((keep, 0))
        }
    }
}

/// Mean of the corner positions of element `e` (indices checked by [`check_view`]).
#[inline]
fn centroid(v: &SurfaceView, e: usize) -> DVec3 {
    let c = v.elems[e].corners();
    c.iter().map(|n| v.positions[n.idx()]).sum::<DVec3>() / c.len() as f64
}

/// The "selects nothing" error: what was asked and what the deck has.
fn empty_selection(all: &SurfaceView, sel: &PatchSelection) -> PatchError {
    let selection = sel.to_string();
    if all.elems.is_empty() {
        return PatchError::EmptySelection {
            selection,
            available: "the deck has no shell element".into(),
            hint: "read a deck that has shells (CQUAD4/CTRIA3, *ELEMENT_SHELL, S4/S3...)".into(),
        };
    }
    let mut parts = all.parts.clone();
    parts.sort_unstable();
    parts.dedup();
    const SHOWN: usize = 20;
    let mut part_text: Vec<String> = parts.iter().take(SHOWN).map(u64::to_string).collect();
    if parts.len() > SHOWN {
        part_text.push(format!("... ({} part ids in all)", parts.len()));
    }
    let lo = all.elem_labels.iter().min().copied().unwrap_or(0);
    let hi = all.elem_labels.iter().max().copied().unwrap_or(0);
    let (mut cmin, mut cmax) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for e in 0..all.elems.len() {
        let c = centroid(all, e);
        cmin = cmin.min(c);
        cmax = cmax.max(c);
    }
    let available = format!(
        "the deck has {} shells with labels {lo}..{hi} in part ids {}, element centroids within box:{},{},{},{},{},{}",
        all.elems.len(),
        part_text.join(", "),
        cmin.x,
        cmin.y,
        cmin.z,
        cmax.x,
        cmax.y,
        cmax.z
    );
    let hint = match sel {
        PatchSelection::All => "read a deck that has shells",
        PatchSelection::Parts(_) => "pick part ids from that list",
        PatchSelection::Elements(_) => "pick labels inside that range",
        PatchSelection::Box { .. } => "make the box overlap the element centroids",
    }
    .to_string();
    PatchError::EmptySelection {
        selection,
        available,
        hint,
    }
}

/// Select the patch `sel` of `all` and classify its nodes and edges (see the module docs).
/// `is_referenced(label)` tells whether a node label is referenced by something other than a
/// shell (hard node).
pub fn select(
    all: &SurfaceView,
    is_referenced: impl Fn(u64) -> bool,
    sel: &PatchSelection,
    opts: &PatchOptions,
) -> Result<Patch, PatchError> {
    check_view(all).map_err(PatchError::InvalidView)?;
    let (keep, missing_labels) = pick(all, sel)?;
    if !keep.iter().any(|&k| k) {
        return Err(empty_selection(all, sel));
    }
    let n_nodes = all.positions.len();
    // Which nodes the patch uses, and which a shell outside the patch uses.
    let mut in_patch = vec![false; n_nodes];
    let mut outside = vec![false; n_nodes];
    for (f, &k) in all.elems.iter().zip(&keep) {
        let mark = if k { &mut in_patch } else { &mut outside };
        for c in f.corners() {
            mark[c.idx()] = true;
        }
    }
    // Full-view node index → patch node index (the rule of `SurfaceView::subset`).
    let mut map = vec![NodeIdx::INVALID; n_nodes];
    let mut next = 0u32;
    for (m, &p) in map.iter_mut().zip(&in_patch) {
        if p {
            *m = NodeIdx(next);
            next += 1;
        }
    }
    let view = all.subset(&keep);
    debug_assert_eq!(view.positions.len(), next as usize);
    let mut node_flags = vec![NodeFlags::NONE; view.positions.len()];
    for i in 0..n_nodes {
        if in_patch[i] {
            let f = &mut node_flags[map[i].idx()];
            if outside[i] {
                f.insert(NodeFlags::FROZEN);
            }
            if is_referenced(all.node_labels[i]) {
                f.insert(NodeFlags::HARD);
            }
        }
    }
    // Edge rules on the whole view's edge table.
    let table = EdgeTable::build(all);
    let used: Vec<bool> = in_patch
        .iter()
        .zip(&outside)
        .map(|(a, b)| *a || *b)
        .collect();
    let twin = coincident_nodes(all, &used);
    let mut frozen_edges = Vec::new();
    let mut free_edges = Vec::new();
    let mut non_manifold_edges = 0usize;
    let mut seam_edges = 0usize;
    for (k, &[a, b]) in table.edges.iter().enumerate() {
        if a == b {
            continue;
        }
        let es = table.elements_of(k);
        let mut inside = 0usize;
        let mut first_part = None;
        let mut mixed = false;
        for e in es {
            let e = e.0 as usize;
            if keep[e] {
                inside += 1;
                let p = all.parts[e];
                match first_part {
                    None => first_part = Some(p),
                    Some(q) => mixed |= q != p,
                }
            }
        }
        if inside == 0 {
            continue;
        }
        if es.len() >= 3 {
            non_manifold_edges += 1;
        }
        let edge = [map[a.idx()], map[b.idx()]];
        let seam = es.len() == 1 && twin[a.idx()] && twin[b.idx()];
        seam_edges += seam as usize;
        if inside < es.len() || (opts.by_part && mixed) || seam {
            node_flags[edge[0].idx()].insert(NodeFlags::FROZEN);
            node_flags[edge[1].idx()].insert(NodeFlags::FROZEN);
            frozen_edges.push(edge);
        } else if es.len() == 1 {
            node_flags[edge[0].idx()].insert(NodeFlags::FREE);
            node_flags[edge[1].idx()].insert(NodeFlags::FREE);
            free_edges.push(edge);
        }
    }
    let mut parts = view.parts.clone();
    parts.sort_unstable();
    parts.dedup();
    let count = |flag: NodeFlags| node_flags.iter().filter(|f| f.contains(flag)).count();
    let report = PatchReport {
        elements: view.elems.len(),
        nodes: view.positions.len(),
        parts,
        frozen_edges: frozen_edges.len(),
        frozen_nodes: count(NodeFlags::FROZEN),
        hard_nodes: count(NodeFlags::HARD),
        free_edges: free_edges.len(),
        non_manifold_edges,
        seam_edges,
        missing_labels,
    };
    let patch = Patch {
        view,
        node_flags,
        frozen_edges,
        free_edges,
        report,
    };
    #[cfg(debug_assertions)]
    if let Err(m) = check(&patch) {
        debug_assert!(false, "patch invariant broken: {m}");
    }
    Ok(patch)
}

/// Select the patch of `deck` (hard nodes from [`crate::model::Model::referenced_nodes`]) and tag
/// the world: [`InPatch`] on the patch elements, [`FrozenNode`] / [`HardNode`] on the patch nodes
/// so flagged. Tags of an earlier run are removed first, so the tags always describe the last
/// selection. On error the world is left unchanged.
pub fn run(
    deck: &mut Deck,
    sel: &PatchSelection,
    opts: &PatchOptions,
) -> Result<Patch, PatchError> {
    let all = SurfaceView::of_deck(deck);
    let refs = &deck.model.referenced_nodes;
    let patch = select(&all, |label| refs.contains(&label), sel, opts)?;
    let world = &mut deck.world;
    let old_elems: Vec<hecs::Entity> = world
        .query::<(hecs::Entity, &InPatch)>()
        .iter()
        .map(|(e, _)| e)
        .collect();
    let old_frozen: Vec<hecs::Entity> = world
        .query::<(hecs::Entity, &FrozenNode)>()
        .iter()
        .map(|(e, _)| e)
        .collect();
    let old_hard: Vec<hecs::Entity> = world
        .query::<(hecs::Entity, &HardNode)>()
        .iter()
        .map(|(e, _)| e)
        .collect();
    for e in old_elems {
        let _ = world.remove_one::<InPatch>(e);
    }
    for e in old_frozen {
        let _ = world.remove_one::<FrozenNode>(e);
    }
    for e in old_hard {
        let _ = world.remove_one::<HardNode>(e);
    }
    // The entities come from the view just built, so they are alive; `insert_one` cannot fail.
    for &e in &patch.view.elem_entities {
        let _ = world.insert_one(e, InPatch);
    }
    for (&e, &f) in patch.view.node_entities.iter().zip(&patch.node_flags) {
        if f.contains(NodeFlags::FROZEN) {
            let _ = world.insert_one(e, FrozenNode);
        }
        if f.contains(NodeFlags::HARD) {
            let _ = world.insert_one(e, HardNode);
        }
    }
    Ok(patch)
}

/// Check the invariants of a patch: consistent columns, every index in range, edges `a < b`,
/// strictly sorted, edges of the patch view, frozen and free edges disjoint, free edges on one
/// patch element only, every frozen edge's nodes FROZEN, every free edge's nodes FREE, every FREE
/// node on a free edge, and the report's counts equal to the data.
pub fn check(patch: &Patch) -> Result<(), String> {
    let v = &patch.view;
    check_view(v)?;
    let nn = v.positions.len();
    if patch.node_flags.len() != nn {
        return Err(format!(
            "{} node flags for {nn} nodes",
            patch.node_flags.len()
        ));
    }
    let table = EdgeTable::build(v);
    let mut on_free = vec![false; nn];
    for (name, edges, flag) in [
        ("frozen", &patch.frozen_edges, NodeFlags::FROZEN),
        ("free", &patch.free_edges, NodeFlags::FREE),
    ] {
        for (i, &[a, b]) in edges.iter().enumerate() {
            if !(a < b && b.idx() < nn) {
                return Err(format!(
                    "{name} edge {i} = [{}, {}]: not a < b < {nn}",
                    a.0, b.0
                ));
            }
            if i > 0 && edges[i - 1] >= [a, b] {
                return Err(format!("{name} edges not strictly sorted at {i}"));
            }
            let Ok(k) = table.edges.binary_search(&[a, b]) else {
                return Err(format!(
                    "{name} edge [{}, {}] is not an edge of the patch",
                    a.0, b.0
                ));
            };
            if name == "free" {
                if table.count(k) != 1 {
                    return Err(format!(
                        "free edge [{}, {}] has {} element sides in the patch",
                        a.0,
                        b.0,
                        table.count(k)
                    ));
                }
                on_free[a.idx()] = true;
                on_free[b.idx()] = true;
            }
            for n in [a, b] {
                if !patch.node_flags[n.idx()].contains(flag) {
                    return Err(format!(
                        "node {} (label {}) of {name} edge {i} lacks its flag",
                        n.0,
                        v.node_labels[n.idx()]
                    ));
                }
            }
        }
    }
    // Both lists are sorted: a merge walk finds common edges.
    let (mut i, mut j) = (0, 0);
    while i < patch.frozen_edges.len() && j < patch.free_edges.len() {
        match patch.frozen_edges[i].cmp(&patch.free_edges[j]) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => {
                let [a, b] = patch.frozen_edges[i];
                return Err(format!("edge [{}, {}] is both frozen and free", a.0, b.0));
            }
        }
    }
    if let Some(n) = (0..nn).find(|&n| patch.node_flags[n].contains(NodeFlags::FREE) && !on_free[n])
    {
        return Err(format!("node {n} is FREE but on no free edge"));
    }
    let count = |flag: NodeFlags| patch.node_flags.iter().filter(|f| f.contains(flag)).count();
    let mut parts = v.parts.clone();
    parts.sort_unstable();
    parts.dedup();
    let r = &patch.report;
    let expect = [
        ("elements", r.elements, v.elems.len()),
        ("nodes", r.nodes, nn),
        ("frozen_edges", r.frozen_edges, patch.frozen_edges.len()),
        ("free_edges", r.free_edges, patch.free_edges.len()),
        ("frozen_nodes", r.frozen_nodes, count(NodeFlags::FROZEN)),
        ("hard_nodes", r.hard_nodes, count(NodeFlags::HARD)),
    ];
    for (name, got, want) in expect {
        if got != want {
            return Err(format!("report.{name} = {got}, but the patch has {want}"));
        }
    }
    if r.parts != parts {
        return Err(format!(
            "report.parts = {:?}, but the patch has {parts:?}",
            r.parts
        ));
    }
    if r.non_manifold_edges > table.len() {
        return Err(format!(
            "report.non_manifold_edges = {} exceeds the {} patch edges",
            r.non_manifold_edges,
            table.len()
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn selection_text_round_trips_through_display() {
        for s in [
            "all",
            "pid:3,5",
            "elements:100-250,300",
            "box:0,-1.5,0,10,2,3.25",
        ] {
            let sel: PatchSelection = s.parse().unwrap();
            assert_eq!(sel.to_string(), s);
            assert_eq!(sel.to_string().parse::<PatchSelection>().unwrap(), sel);
        }
    }

    #[test]
    fn node_flags_combine_as_a_bit_set() {
        let mut f = NodeFlags::FROZEN;
        assert!(!f.contains(NodeFlags::HARD));
        f.insert(NodeFlags::HARD);
        assert!(f.contains(NodeFlags::FROZEN | NodeFlags::HARD));
        assert!(!f.contains(NodeFlags::FREE));
        assert!(NodeFlags::NONE.is_empty() && !f.is_empty());
    }
}
