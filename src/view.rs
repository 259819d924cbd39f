//! A flat, indexed snapshot of the shells of a deck: the hot arrays that metrics, topology and
//! exporters work on. Built from the world once; `u32` index newtypes; sorted by label so every
//! consumer sees the same order whatever the entity allocation order was.

use glam::DVec3;
use hecs::Entity;
use rayon::prelude::*;

use crate::deck::Deck;
use crate::model::*;

/// Index of a node in [`SurfaceView::positions`]. Stable for the life of the view.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, bytemuck::Pod, bytemuck::Zeroable,
)]
#[repr(transparent)]
pub struct NodeIdx(pub u32);

impl NodeIdx {
    /// Sentinel for "no node" (the 4th corner of a triangle).
    pub const INVALID: NodeIdx = NodeIdx(u32::MAX);
    #[inline]
    pub fn idx(self) -> usize {
        self.0 as usize
    }
}

/// Index of an element in [`SurfaceView::elems`].
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, bytemuck::Pod, bytemuck::Zeroable,
)]
#[repr(transparent)]
pub struct ElemIdx(pub u32);

/// A shell element's corners; `n[3] == NodeIdx::INVALID` for triangles.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Face {
    pub n: [NodeIdx; 4],
}

impl Face {
    /// Number of corners (3 or 4).
    #[inline]
    pub fn len(&self) -> usize {
        if self.n[3] == NodeIdx::INVALID {
            3
        } else {
            4
        }
    }
    /// Always false (a face has at least 3 corners); for clippy's `len` rule.
    #[inline]
    pub fn is_empty(&self) -> bool {
        false
    }
    /// The corners as a slice.
    #[inline]
    pub fn corners(&self) -> &[NodeIdx] {
        &self.n[..self.len()]
    }
    /// True for a triangle.
    #[inline]
    pub fn is_tria(&self) -> bool {
        self.len() == 3
    }
}

/// Shells of a deck as arrays.
#[derive(Clone, Debug, Default)]
pub struct SurfaceView {
    /// Node positions, sorted by node label; only nodes used by shells.
    pub positions: Vec<DVec3>,
    /// Node label per position.
    pub node_labels: Vec<u64>,
    /// Node entity per position (empty for views not built from a deck, e.g. generated ones).
    pub node_entities: Vec<Entity>,
    /// Element corners, sorted by element label.
    pub elems: Vec<Face>,
    /// Element label per element.
    pub elem_labels: Vec<u64>,
    /// Element entity per element (empty for views not built from a deck).
    pub elem_entities: Vec<Entity>,
    /// Part id per element.
    pub parts: Vec<u64>,
    /// Element kind per element.
    pub kinds: Vec<ShellKind>,
}

impl SurfaceView {
    /// Build the view of every shell of the deck.
    pub fn of_deck(deck: &Deck) -> SurfaceView {
        Self::build(deck, |_| true)
    }

    /// Build the view of the shells that `keep` accepts.
    ///
    /// One pass over the node table and one over the shell table; node entities are mapped to
    /// view indices through a table indexed by `Entity::id()` (no per-node component lookups).
    /// A shell naming a node entity that is no longer in the world (a broken invariant: a node
    /// deleted under a shell) is left out of the view; debug builds assert instead.
    pub fn build(deck: &Deck, mut keep: impl FnMut(Entity) -> bool) -> SurfaceView {
        let world = &deck.world;
        // All nodes, sorted by label.
        let mut nodes: Vec<(u64, Entity, DVec3)> = world
            .query::<(Entity, &NodeLabel, &Position)>()
            .iter()
            .map(|(e, l, p)| (l.0, e, p.0))
            .collect();
        nodes.par_sort_unstable_by_key(|r| r.0);
        // Entity → position in `nodes`.
        let mut slot = EntityIndex::default();
        for r in &nodes {
            slot.push(r.1);
        }
        // Shells, sorted by label.
        let mut rows: Vec<(u64, Entity, [u32; 4], u64, ShellKind)> = world
            .query::<(Entity, &ElemLabel, &Shell, Option<&PartId>)>()
            .iter()
            .filter(|(e, _, _, _)| keep(*e))
            .filter_map(|(e, l, s, p)| {
                let mut n = [u32::MAX; 4];
                for (k, ne) in s.nodes.iter().take(4).enumerate() {
                    let Some(i) = slot.get(*ne) else {
                        debug_assert!(
                            false,
                            "shell {} names a node entity that is not in the world",
                            l.0
                        );
                        return None;
                    };
                    n[k] = i;
                }
                Some((l.0, e, n, p.map_or(0, |p| p.0), s.kind))
            })
            .collect();
        rows.par_sort_unstable_by_key(|r| r.0);
        // Used nodes only, renumbered in label order.
        let mut remap = vec![u32::MAX; nodes.len()];
        for r in &rows {
            for &k in r.2.iter().filter(|&&k| k != u32::MAX) {
                remap[k as usize] = 0;
            }
        }
        let mut v = SurfaceView::default();
        for (i, r) in nodes.iter().enumerate() {
            if remap[i] == 0 {
                remap[i] = v.positions.len() as u32;
                v.positions.push(r.2);
                v.node_labels.push(r.0);
                v.node_entities.push(r.1);
            }
        }
        v.elems.reserve(rows.len());
        v.elem_labels.reserve(rows.len());
        v.elem_entities.reserve(rows.len());
        v.parts.reserve(rows.len());
        v.kinds.reserve(rows.len());
        for (l, e, n, pid, kind) in rows {
            let n = n.map(|k| {
                if k == u32::MAX {
                    NodeIdx::INVALID
                } else {
                    NodeIdx(remap[k as usize])
                }
            });
            v.elems.push(Face { n });
            v.elem_labels.push(l);
            v.elem_entities.push(e);
            v.parts.push(pid);
            v.kinds.push(kind);
        }
        v
    }

    /// The view of the elements whose `keep` entry is true: elements kept in their order, nodes
    /// used by no kept element dropped, the other nodes kept in their order (so a label-sorted
    /// view stays label-sorted), corner indices renumbered. Entity columns are carried when the
    /// view has them (an empty column stays empty). A missing `keep` entry (a short slice) counts
    /// as false; corner indices out of range are left out of the node count and become
    /// [`NodeIdx::INVALID`].
    pub fn subset(&self, keep: &[bool]) -> SurfaceView {
        let n_nodes = self.positions.len();
        let kept = |e: usize| keep.get(e).copied().unwrap_or(false);
        let mut remap = vec![u32::MAX; n_nodes];
        for (e, f) in self.elems.iter().enumerate() {
            if kept(e) {
                for c in f.corners() {
                    if let Some(r) = remap.get_mut(c.idx()) {
                        *r = 0;
                    }
                }
            }
        }
        let mut v = SurfaceView::default();
        let has_node_entities = self.node_entities.len() == n_nodes;
        for (i, r) in remap.iter_mut().enumerate() {
            if *r == 0 {
                *r = v.positions.len() as u32;
                v.positions.push(self.positions[i]);
                v.node_labels
                    .push(self.node_labels.get(i).copied().unwrap_or(0));
                if has_node_entities {
                    v.node_entities.push(self.node_entities[i]);
                }
            }
        }
        let n_elems = self.elems.len();
        let has_elem_entities = self.elem_entities.len() == n_elems;
        for (e, f) in self.elems.iter().enumerate() {
            if !kept(e) {
                continue;
            }
            let n = f.n.map(|c| match remap.get(c.idx()) {
                Some(&r) if c != NodeIdx::INVALID => NodeIdx(r),
                _ => NodeIdx::INVALID,
            });
            v.elems.push(Face { n });
            v.elem_labels
                .push(self.elem_labels.get(e).copied().unwrap_or(0));
            if has_elem_entities {
                v.elem_entities.push(self.elem_entities[e]);
            }
            v.parts.push(self.parts.get(e).copied().unwrap_or(0));
            v.kinds
                .push(self.kinds.get(e).copied().unwrap_or(if f.is_tria() {
                    ShellKind::Tria3
                } else {
                    ShellKind::Quad4
                }));
        }
        v
    }

    /// Corner positions of element `i` (4th repeated for triangles).
    #[inline]
    pub fn corner_positions(&self, i: usize) -> ([DVec3; 4], usize) {
        let f = &self.elems[i];
        let k = f.len();
        let mut p = [DVec3::ZERO; 4];
        for (pj, nj) in p.iter_mut().zip(f.corners()) {
            *pj = self.positions[nj.idx()];
        }
        if k == 3 {
            p[3] = p[2];
        }
        (p, k)
    }
}
