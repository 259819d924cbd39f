//! Mesh definitions: the paper's "secondary data", the settings of a remeshing run that are not
//! in the deck (which shells to remesh, the feature-angle thresholds, edges forced to be
//! features), read from a TOML file.
//!
//! Every field is optional; a missing field takes its default (the `DEFAULT_*` constants).
//! Unknown fields are errors, so a misspelt key never goes unnoticed. Every error names the file
//! and the line (and, for TOML syntax, the column). A commented example with every field is
//! `tests/fixtures/defs/example.toml`.
//!
//! ```toml
//! patch = "pid:3,5"        # which shells to remesh (the --patch syntax)
//! feature_angle = 40.0     # degrees
//! weak_angle = 20.0        # degrees; leave out for feature_angle / 2
//! clue_edges = [[101, 102], [102, 103]]
//! by_part = true
//! element = "tri"          # tri (quad and quad-only come with the quad mesher)
//! size = 5.0               # target element size (mm); or size_factor = 2.0 (× median edge length)
//! transition = 1.25        # size growth per element layer from the frozen boundary spacing
//! sliver_ratio = 0.05      # strips narrower than this × size between two feature chains
//!                          # join a neighbour face first (0: off)
//! node_label_start = 100001     # first label of new nodes; leave out for "above the deck's largest"
//! element_label_start = 100001  # first label of new elements; likewise
//! ```
//!
//! To add a field: add it to [`MeshDefinitions`] with its doc (unit, default), its default in
//! `Default`, and its check in [`MeshDefinitions::validate`] (naming the field, so
//! [`MeshDefinitions::from_toml`] finds its line).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::systems::patch::PatchSelection;

/// Default of [`MeshDefinitions::patch`]: the whole deck.
pub const DEFAULT_PATCH: &str = "all";
/// Default of [`MeshDefinitions::feature_angle`], degrees.
pub const DEFAULT_FEATURE_ANGLE: f64 = 40.0;
/// Default of [`MeshDefinitions::weak_angle`]: none, meaning half the feature angle.
pub const DEFAULT_WEAK_ANGLE: Option<f64> = None;
/// Default of [`MeshDefinitions::by_part`].
pub const DEFAULT_BY_PART: bool = false;
/// Default of [`MeshDefinitions::element`].
pub const DEFAULT_ELEMENT: ElementKind = ElementKind::Tri;
/// Default of [`MeshDefinitions::size_factor`] when neither `size` nor `size_factor` is given:
/// the input's median edge length (factor 1).
pub const DEFAULT_SIZE_FACTOR: f64 = 1.0;
/// Default of [`MeshDefinitions::transition`]: each element layer at most 25 % larger than the
/// one before it.
pub const DEFAULT_TRANSITION: f64 = 1.25;
/// Default of [`MeshDefinitions::sliver_ratio`]: strips narrower than 5 % of the target size
/// are collapsed (an element across one bends by at most that fraction of its size).
pub const DEFAULT_SLIVER_RATIO: f64 = 0.05;

/// The element type of the new mesh.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ElementKind {
    /// Triangles.
    Tri,
    /// Quad-dominant: a triangle only where parity or geometry forces one.
    Quad,
    /// All quads: the quad-dominant mesh with every triangle joined to another by a chord of
    /// split quads ([`crate::systems::quad::QuadOptions::all_quad`]).
    QuadOnly,
}

impl std::fmt::Display for ElementKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ElementKind::Tri => "tri",
            ElementKind::Quad => "quad",
            ElementKind::QuadOnly => "quad-only",
        })
    }
}

impl std::str::FromStr for ElementKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "tri" | "tria" | "triangle" => Ok(ElementKind::Tri),
            "quad" | "quad-dominant" => Ok(ElementKind::Quad),
            "quad-only" | "all-quad" => Ok(ElementKind::QuadOnly),
            _ => Err(format!(
                "unknown element type `{s}`; give tri, quad (quad-dominant) or quad-only"
            )),
        }
    }
}

/// The settings of a remeshing run (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MeshDefinitions {
    /// Which shells to remesh, in the `--patch` syntax
    /// ([`crate::systems::patch::SELECTION_SYNTAX`]): `all`, `pid:3,5`, `elements:100-250,300`
    /// or `box:xmin,ymin,zmin,xmax,ymax,zmax` (mm). Default [`DEFAULT_PATCH`] (`all`).
    pub patch: String,
    /// Strong feature threshold: an edge whose dihedral angle (between the normals of its two
    /// elements) is at least this is a feature edge. Degrees, `0 < feature_angle < 180`.
    /// Default [`DEFAULT_FEATURE_ANGLE`] (40).
    pub feature_angle: f64,
    /// Weak feature threshold: edges at or above it continue a feature line started by strong
    /// edges. Degrees, `0 < weak_angle <= feature_angle`. Default `None` (not written), meaning
    /// `feature_angle / 2`; read it through [`MeshDefinitions::weak_angle`].
    pub weak_angle: Option<f64>,
    /// Edges forced to be feature edges, as pairs of node labels of the deck (the two corner
    /// nodes of an element edge). Default empty.
    pub clue_edges: Vec<[u64; 2]>,
    /// Freeze the edges between parts, so every part of the patch is remeshed on its own.
    /// Default [`DEFAULT_BY_PART`] (false).
    pub by_part: bool,
    /// Element type of the new mesh: `tri`, `quad` (quad-dominant) or `quad-only`. Default
    /// [`DEFAULT_ELEMENT`] (`tri`); the quad types are not built yet and are refused.
    pub element: ElementKind,
    /// Target element size (edge length), model units (mm), `> 0`. Default `None`: use
    /// `size_factor`. Give at most one of `size` and `size_factor`.
    pub size: Option<f64>,
    /// Target element size as a factor of the patch's median element edge length, `> 0`.
    /// Default `None`, meaning [`DEFAULT_SIZE_FACTOR`] (1) when `size` is not given either.
    pub size_factor: Option<f64>,
    /// Size transition: the largest ratio between the sizes of two neighbouring element layers
    /// when the size grades from the frozen boundary spacing to `size`. Dimensionless, `> 1`.
    /// Default [`DEFAULT_TRANSITION`] (1.25).
    pub transition: f64,
    /// Sliver width as a fraction of the target size, dimensionless, `0 ≤ r ≤ 0.5`: a strip of
    /// a face narrower than `r × size` between two feature chains that nearly coincide joins a
    /// neighbour face before the remesh, and the new mesh follows only the strip's other chain
    /// ([`crate::systems::slivers`]; the report counts what was collapsed). 0 turns it off.
    /// Default [`DEFAULT_SLIVER_RATIO`] (0.05).
    pub sliver_ratio: f64,
    /// First label of the new nodes (then consecutive). Default `None`: above the deck's largest
    /// node label. The range must be free in the deck.
    pub node_label_start: Option<u64>,
    /// First label of the new elements (then consecutive). Default `None`: above the deck's
    /// largest element label. The range must be free in the deck.
    pub element_label_start: Option<u64>,
}

impl Default for MeshDefinitions {
    fn default() -> Self {
        MeshDefinitions {
            patch: DEFAULT_PATCH.to_string(),
            feature_angle: DEFAULT_FEATURE_ANGLE,
            weak_angle: DEFAULT_WEAK_ANGLE,
            clue_edges: Vec::new(),
            by_part: DEFAULT_BY_PART,
            element: DEFAULT_ELEMENT,
            size: None,
            size_factor: None,
            transition: DEFAULT_TRANSITION,
            sliver_ratio: DEFAULT_SLIVER_RATIO,
            node_label_start: None,
            element_label_start: None,
        }
    }
}

/// Mesh definitions that cannot be read or make no sense.
#[derive(Debug, thiserror::Error)]
pub enum DefsError {
    /// The file cannot be read.
    #[error("{}: cannot read the mesh definitions: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The text is not TOML, has an unknown field, or a value of the wrong type.
    #[error("{}{}{message}", place_col(path, *line, *column), field.as_ref().map(|f| format!("field `{f}`: ")).unwrap_or_default())]
    Toml {
        /// The file.
        path: PathBuf,
        /// 1-based line (0 when the parser gave no position).
        line: usize,
        /// 1-based column, in characters (0 when unknown).
        column: usize,
        /// The top-level field the error is in, when the text is TOML and the message does not
        /// already name it.
        field: Option<String>,
        /// The parser's message.
        message: String,
    },
    /// A value is out of its range or inconsistent with another one.
    #[error("{}field `{field}`: {problem}", place(path.as_deref(), *line))]
    Invalid {
        /// The file, when the definitions came from one.
        path: Option<PathBuf>,
        /// 1-based line of the field in the file (0 when unknown or the field was not written).
        line: usize,
        /// The field (`weak_angle`, `clue_edges[2]`).
        field: String,
        /// What is wrong and how to fix it.
        problem: String,
    },
}

/// `path:line: `, `path: ` or `mesh definitions: `.
fn place(path: Option<&Path>, line: usize) -> String {
    match (path, line) {
        (Some(p), 0) => format!("{}: ", p.display()),
        (Some(p), l) => format!("{}:{l}: ", p.display()),
        (None, _) => "mesh definitions: ".to_string(),
    }
}

/// `path:line:column: `, or `path: ` when the position is unknown.
fn place_col(path: &Path, line: usize, column: usize) -> String {
    match (line, column) {
        (0, _) => format!("{}: ", path.display()),
        (l, 0) => format!("{}:{l}: ", path.display()),
        (l, c) => format!("{}:{l}:{c}: ", path.display()),
    }
}

/// 1-based line and column (in characters) of byte `offset` of `text`.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text.as_bytes()[..offset];
    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
    let start = before
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |i| i + 1);
    let column = text
        .get(start..offset)
        .map_or(offset - start, |s| s.chars().count())
        + 1;
    (line, column)
}

/// The top-level field whose key or value holds byte `offset` (when `text` is TOML).
fn field_at(text: &str, offset: usize) -> Option<String> {
    let table = toml::de::DeTable::parse(text).ok()?;
    table
        .get_ref()
        .iter()
        .find(|(k, v)| k.span().contains(&offset) || v.span().contains(&offset))
        .map(|(k, _)| k.get_ref().to_string())
}

/// Byte offset where top-level field `field` (optionally its array item `index`) is written.
fn field_offset(text: &str, field: &str, index: Option<usize>) -> Option<usize> {
    let table = toml::de::DeTable::parse(text).ok()?;
    let (key, value) = table
        .get_ref()
        .iter()
        .find(|(k, _)| k.get_ref().as_ref() == field)?;
    let item = index.and_then(|i| value.get_ref().as_array().and_then(|a| a.get(i)));
    Some(item.map_or(key.span().start, |v| v.span().start))
}

impl MeshDefinitions {
    /// Read the definitions from TOML `text` (named `path` in errors) and validate them.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self, DefsError> {
        let defs: MeshDefinitions = toml::from_str(text).map_err(|e| {
            let start = e.span().map(|s| s.start);
            let (line, column) = start.map_or((0, 0), |s| line_col(text, s));
            let message = e.message().trim_end().to_string();
            let field = start
                .and_then(|s| field_at(text, s))
                .filter(|f| !message.contains(&format!("`{f}`")));
            DefsError::Toml {
                path: path.to_path_buf(),
                line,
                column,
                field,
                message,
            }
        })?;
        defs.validate().map_err(|e| match e {
            DefsError::Invalid { field, problem, .. } => {
                let (name, index) = match field.split_once('[') {
                    Some((n, i)) => (n, i.trim_end_matches(']').parse().ok()),
                    None => (field.as_str(), None),
                };
                let line = field_offset(text, name, index).map_or(0, |o| line_col(text, o).0);
                DefsError::Invalid {
                    path: Some(path.to_path_buf()),
                    line,
                    field,
                    problem,
                }
            }
            other => other,
        })?;
        Ok(defs)
    }

    /// Read and validate the definitions file `path`.
    pub fn load(path: &Path) -> Result<Self, DefsError> {
        let text = std::fs::read_to_string(path).map_err(|source| DefsError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text, path)
    }

    /// The weak feature threshold in degrees: [`MeshDefinitions::weak_angle`] when given, else
    /// half of [`MeshDefinitions::feature_angle`].
    pub fn weak_angle(&self) -> f64 {
        self.weak_angle.unwrap_or(self.feature_angle / 2.0)
    }

    /// The patch selection of [`MeshDefinitions::patch`].
    pub fn selection(&self) -> Result<PatchSelection, DefsError> {
        self.patch
            .parse()
            .map_err(
                |e: crate::systems::patch::SelectionSyntaxError| DefsError::Invalid {
                    path: None,
                    line: 0,
                    field: "patch".into(),
                    problem: e.to_string(),
                },
            )
    }

    /// Check the values: `0 < weak_angle <= feature_angle < 180` (degrees, finite), the patch
    /// text follows the selection syntax, every clue edge joins two distinct node labels.
    pub fn validate(&self) -> Result<(), DefsError> {
        let invalid = |field: String, problem: String| DefsError::Invalid {
            path: None,
            line: 0,
            field,
            problem,
        };
        self.selection()?;
        let strong = self.feature_angle;
        if !(strong.is_finite() && strong > 0.0 && strong < 180.0) {
            return Err(invalid(
                "feature_angle".into(),
                format!(
                    "{strong} is not an angle strictly between 0 and 180 degrees; \
                     give the dihedral threshold in degrees (default {DEFAULT_FEATURE_ANGLE})"
                ),
            ));
        }
        if let Some(weak) = self.weak_angle {
            if !(weak.is_finite() && weak > 0.0) {
                return Err(invalid(
                    "weak_angle".into(),
                    format!(
                        "{weak} is not a positive angle in degrees; give 0 < weak_angle <= \
                         feature_angle, or leave it out for feature_angle / 2"
                    ),
                ));
            }
            if weak > strong {
                return Err(invalid(
                    "weak_angle".into(),
                    format!(
                        "{weak} is above feature_angle = {strong}; the weak threshold must be at \
                         most the strong one (lower weak_angle, or leave it out for \
                         feature_angle / 2)"
                    ),
                ));
            }
        }
        if let Some((i, [a, _])) = self
            .clue_edges
            .iter()
            .enumerate()
            .find(|(_, [a, b])| a == b)
        {
            return Err(invalid(
                format!("clue_edges[{i}]"),
                format!(
                    "[{a}, {a}] names node {a} twice; a clue edge is a pair of two distinct \
                     node labels (the corners of an element edge)"
                ),
            ));
        }
        let positive = |field: &str, v: Option<f64>, what: &str| match v {
            Some(x) if !(x.is_finite() && x > 0.0) => Err(invalid(
                field.into(),
                format!("{x} is not a positive number; give {what}"),
            )),
            _ => Ok(()),
        };
        positive(
            "size",
            self.size,
            "the target element size in model units (mm)",
        )?;
        positive(
            "size_factor",
            self.size_factor,
            "the target size as a factor of the median edge length (1 = as now)",
        )?;
        if self.size.is_some() && self.size_factor.is_some() {
            return Err(invalid(
                "size_factor".into(),
                "both size and size_factor are given; keep one of them".into(),
            ));
        }
        let t = self.transition;
        if !(t.is_finite() && t > 1.0 && t <= 10.0) {
            return Err(invalid(
                "transition".into(),
                format!(
                    "{t} is not a growth factor above 1 (and at most 10); give the size ratio of \
                     two neighbouring element layers, e.g. {DEFAULT_TRANSITION}"
                ),
            ));
        }
        let r = self.sliver_ratio;
        if !(r.is_finite() && (0.0..=0.5).contains(&r)) {
            return Err(invalid(
                "sliver_ratio".into(),
                format!(
                    "{r} is not a fraction of the size from 0 (off) to 0.5; give the width, as a \
                     fraction of the target size, below which a strip between two feature chains \
                     joins a neighbour face, e.g. {DEFAULT_SLIVER_RATIO}"
                ),
            ));
        }
        for (field, v) in [
            ("node_label_start", self.node_label_start),
            ("element_label_start", self.element_label_start),
        ] {
            if v == Some(0) {
                return Err(invalid(
                    field.into(),
                    "0 is not a label; labels start at 1 (leave it out for \"above the deck's \
                     largest\")"
                        .into(),
                ));
            }
        }
        Ok(())
    }

    /// The target size for a patch whose median element edge length is `median`.
    pub fn target_size(&self, median: f64) -> f64 {
        self.size
            .unwrap_or(self.size_factor.unwrap_or(DEFAULT_SIZE_FACTOR) * median)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_and_column_count_from_one_in_characters() {
        let t = "a = 1\nbé = 2\n";
        assert_eq!(line_col(t, 0), (1, 1));
        assert_eq!(line_col(t, 6), (2, 1));
        assert_eq!(line_col(t, 10), (2, 4)); // after "bé ", 'é' is two bytes
        assert_eq!(line_col(t, 1000), (3, 1));
    }

    #[test]
    fn empty_text_gives_the_defaults() {
        let d = MeshDefinitions::from_toml("", Path::new("x.toml")).unwrap();
        assert_eq!(d, MeshDefinitions::default());
        assert_eq!(d.weak_angle(), DEFAULT_FEATURE_ANGLE / 2.0);
        assert_eq!(d.selection().unwrap(), PatchSelection::All);
    }
}
