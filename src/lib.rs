//! # orphan-remesh
//!
//! Remeshing of *orphan* finite-element shell meshes (triangles and quads whose CAD geometry is
//! lost), for automotive body-in-white work. See `README.md` and the design reference.
//!
//! ```text
//!  deck file(s) ──read──▶ Deck { World (nodes, shells, parts, refs), Model (label maps), sources }
//!        ▲                                   │
//!        └──────── write (patch spans) ◀─────┘──▶ SurfaceView (hot arrays) ──▶ quality / info / export
//! ```
//!
//! Modules:
//! - [`model`]: ECS components and the label → entity [`model::Model`];
//! - [`deck`]: [`deck::Deck`] (world + source text + diagnostics) and the readers' [`deck::DeckBuilder`];
//! - [`io`]: one reader/writer a format; lossless patch writing;
//! - [`view`]: indexed arrays of the shells for the hot loops;
//! - [`quality`]: Verdict metrics; [`info`]: deck inspection;
//! - [`defs`]: mesh definitions (the run's settings file, TOML);
//! - [`shapes`]: ground-truth parts with known CAD faces (partitioner tests);
//! - [`nearby`]: pairs of points closer than a tolerance (seam and overlap rules);
//! - [`uvmap`]: the inverse map of a flattened face (UV point → facet, barycentric, 3D point);
//! - [`systems`]: the pipeline stages (compiled from `systems/`);
//! - [`pipeline`]: the remesh of a deck end to end (the schedule of the stages, the per-patch
//!   failure rule, the stitch, the report).
//!
//! ## Design notes (where this departs from, or adds to, the design reference)
//!
//! - **Readers never touch the world.** Each reader fills a [`deck::DeckBuilder`] with plain
//!   records; [`deck::DeckBuilder::finish`] is the one place that checks labels (duplicates,
//!   missing nodes, non-finite coordinates, the 2^62 label limit) and spawns entities in batches.
//!   Every format gets the same checks and the same error texts.
//! - **Losslessness by byte spans, not by re-serialising.** Every entity read from a card keeps
//!   the card's [`model::CardSpan`]; writers only produce edits (replace, delete, insert) on the
//!   original bytes ([`io::patch`]). Cards nothing changed are never re-formatted, so a round trip
//!   is byte-identical by construction, including comments, unknown cards and odd spacing.
//! - **Positions are in the basic system.** Readers transform local coordinate systems on read;
//!   a moved node is written back in basic coordinates (Nastran CP blank), while untouched cards
//!   keep their own CP text.
//! - **Hot arrays live outside the world.** [`view::SurfaceView`] snapshots the shells into
//!   label-sorted `u32`-indexed arrays once; metrics, topology and exporters run on it, so their
//!   results do not depend on entity allocation order or on the thread count.

//! - **Stages compute on arrays, then commit entities.** The partitioner (stages 1–4) works on a
//!   patch [`view::SurfaceView`] and its facet arrays ([`systems::partition::Partitioned`]); the
//!   result is then spawned as `FeatureEdge`, `VirtualEdge`, `NodeLoop` and `VirtualFace`
//!   entities ([`systems::partition::commit`]) that refer to the node and shell entities. The design
//!   reference has the systems query the world directly; building the arrays once is what makes
//!   a 1M-facet partition take about 0.6 s, and the entities stay the hand-over to users.
//! - **A later stage can send a face back.** A face whose flattening still folds after its
//!   fallbacks is cut by a plane and re-flattened ([`systems::domains::flatten_patch`],
//!   [`systems::partition::recut`]), so no folded domain reaches the mesher and the partition
//!   records the cut.
//! - **One class per feature edge, by priority** (frozen > free > non-manifold > part change >
//!   clue > strong): a T-junction between two parts is a non-manifold edge. The class decides the
//!   virtual edge's treatment later (a frozen edge keeps its nodes).
//! - **The schedule is a function, its report is data.** [`pipeline::remesh`] runs the stages in
//!   order on hot arrays and returns one serde report (per-stage `StageTime`s, per-face and
//!   per-patch outcomes) instead of each system writing a `StageReport` into the world; the CLI's
//!   `--profile` and `--report` print it.
//! - **Inputs as they are.** Real decks hold doubled surfaces (two parts' elements on the same
//!   nodes), unconnected seams (coincident free boundaries) and T-junctions. A seam edge is frozen
//!   (both sides keep matching nodes); the layers of a doubled surface on shared nodes are paired
//!   edge by edge into one face each ([`systems::features::FacetMesh::pair_layers`]) and the
//!   copy layer takes its source's mesh, so they keep sharing every node
//!   ([`systems::remesh::layer_twins`]); doubled faces on their own nodes are meshed alike and
//!   the stitch is told their coincident nodes are meant ([`systems::remesh::doubled_faces`]);
//!   edges along a non-manifold feature line may have more than two elements. Everything else
//!   that would not conform is refused by the stitch, per patch.
//! - **Cards that name elements follow them.** Loads on shells and element sets are read as
//!   [`model::ElemRefs`] beside the node references, each with a rule: copied per new element
//!   (`PLOAD4`, `*LOAD_SHELL_ELEMENT`), rewritten as a list (sets, `PLOAD2`, `BSURF`), or fixed
//!   (connectors onto given shells: the patch is refused and the card named). The design
//!   reference only protects referenced *nodes*; without this a remesh left pressure loads
//!   naming deleted elements (wingbox: 1632 `PLOAD4`).

pub mod deck;
pub mod defs;
pub mod error;
pub mod generate;
pub mod info;
pub mod io;
pub mod model;
pub mod nearby;
pub mod pipeline;
pub mod quality;
pub mod shapes;
pub mod uvmap;
pub mod view;

#[path = "../systems/mod.rs"]
pub mod systems;

pub use deck::{Deck, Format};
pub use error::{ReadError, WriteError};
