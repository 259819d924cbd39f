//! Readers and writers, one file a format.
//!
//! Every reader turns a file (and its INCLUDE tree) into a [`Deck`] through a
//! [`crate::deck::DeckBuilder`], keeping every file's bytes and every card's span. Every deck
//! writer patches the original bytes ([`patch`]), so an unchanged deck is written back byte for
//! byte, and new or changed cards come out in the deck's own field style. Export to another format
//! ([`export`]) writes the shells from a [`SurfaceView`] and lists what it did not carry.

pub mod abaqus;
pub mod lines;
pub mod lsdyna;
pub mod nastran;
pub mod obj;
pub mod off;
pub mod patch;
pub mod stl;
pub mod vtk;

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::deck::{Deck, Format};
use crate::error::{ReadError, WriteError};
use crate::view::SurfaceView;

/// New cards per parallel formatting chunk of [`append_formatted`].
pub const WRITE_CHUNK: usize = 4096;

/// Append the text of `items` to `out`, each item's by `one`, formatted in parallel chunks of
/// [`WRITE_CHUNK`] and joined in item order: the same bytes, and the first error in item
/// order, whatever the thread count. The writers use it for the new cards of a remesh.
pub fn append_formatted<T: Sync>(
    out: &mut Vec<u8>,
    items: &[T],
    one: impl Fn(&T, &mut Vec<u8>) -> Result<(), WriteError> + Sync,
) -> Result<(), WriteError> {
    use rayon::prelude::*;
    let parts: Vec<Result<Vec<u8>, WriteError>> = items
        .par_chunks(WRITE_CHUNK)
        .map(|chunk| {
            let mut text = Vec::with_capacity(chunk.len() * 64);
            for item in chunk {
                one(item, &mut text)?;
            }
            Ok(text)
        })
        .collect();
    for part in parts {
        out.extend_from_slice(&part?);
    }
    Ok(())
}

/// What a write produced.
#[derive(Clone, Debug, Default, Serialize)]
pub struct WriteReport {
    /// Files written, main file first.
    pub files: Vec<PathBuf>,
    /// Bytes written over all files.
    pub bytes: u64,
    /// What the target format could not hold (`"193 CBUSH cards"`, `"part names"`...).
    pub not_carried: Vec<String>,
    /// INCLUDE files not written because they are outside the output tree and unchanged (the
    /// output still names them).
    pub kept_external: Vec<PathBuf>,
}

/// Guess the format from the extension, then from the content for ambiguous cases.
pub fn detect_format(path: &Path) -> Result<Format, ReadError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .unwrap_or_default();
    Ok(match ext.as_str() {
        "bdf" | "nas" | "dat" | "blk" | "bulk" | "fem" | "nastran" => Format::Nastran,
        "k" | "key" | "dyn" | "kw" => Format::LsDyna,
        "inp" => Format::Abaqus,
        "stl" => Format::Stl,
        "obj" => Format::Obj,
        "off" => Format::Off,
        "vtk" => Format::Vtk,
        "vtu" => Format::Vtu,
        _ => {
            return Err(ReadError::Format {
                path: path.to_path_buf(),
                message: format!(
                    "extension {ext:?} is not one of bdf/nas/dat/blk/bulk/fem (Nastran), k/key/dyn (LS-DYNA), inp (Abaqus), stl, obj, off"
                ),
            })
        }
    })
}

/// Read a mesh or deck of any supported format.
pub fn read(path: &Path) -> Result<Deck, ReadError> {
    match detect_format(path)? {
        Format::Nastran => nastran::read(path),
        Format::LsDyna => lsdyna::read(path),
        Format::Abaqus => abaqus::read(path),
        Format::Stl => stl::read(path),
        Format::Obj => obj::read(path),
        Format::Off => off::read(path),
        Format::Vtk | Format::Vtu => Err(ReadError::Format {
            path: path.to_path_buf(),
            message: "VTK files are written for viewing, not read".into(),
        }),
    }
}

/// Read a format without includes: the file's bytes become source file 0, `parse` fills the
/// builder from them, and the deck is finished with `format` and `style`. The bytes are kept
/// whether or not parsing succeeds.
pub(crate) fn read_single_file(
    path: &Path,
    format: Format,
    style: crate::deck::DeckStyle,
    parse: impl FnOnce(&mut crate::deck::DeckBuilder, &Path, &[u8]) -> Result<(), ReadError>,
) -> Result<Deck, ReadError> {
    let bytes = read_bytes(path)?;
    let mut b = crate::deck::DeckBuilder::default();
    b.add_file(crate::deck::SourceFile {
        path: path.to_path_buf(),
        include_name: None,
        included_from: None,
        bytes: Vec::new(),
    });
    let r = parse(&mut b, path, &bytes);
    b.sources.files[0].bytes = bytes;
    r?;
    b.finish(format, style)
}

/// Read the file's bytes, naming the file on failure.
pub fn read_bytes(path: &Path) -> Result<Vec<u8>, ReadError> {
    std::fs::read(path).map_err(|source| ReadError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Optional per-element cell data for exporters (e.g. quality).
#[derive(Clone, Debug, Default)]
pub struct CellData {
    /// (name, one value per element of the view).
    pub fields: Vec<(String, Vec<f64>)>,
}

/// Write `deck` to `out`. With `format` = the deck's own format (or `None`), the deck is patched
/// (lossless, INCLUDE files written next to `out`); otherwise the shells are exported.
pub fn write(
    deck: &Deck,
    out: &Path,
    format: Option<Format>,
    cells: &CellData,
) -> Result<WriteReport, WriteError> {
    write_with(deck, out, format, |_| cells.clone())
}

/// [`write()`], with the cell data of an export computed from the view the export is built on
/// (e.g. quality metrics for VTK), so the view is built once. `cells` is not called when the deck
/// is written in its own format.
pub fn write_with(
    deck: &Deck,
    out: &Path,
    format: Option<Format>,
    cells: impl FnOnce(&SurfaceView) -> CellData,
) -> Result<WriteReport, WriteError> {
    let target = match format {
        Some(f) => f,
        None => detect_format(out).map_err(|e| WriteError::Unsupported {
            format: "?".into(),
            message: e.to_string(),
        })?,
    };
    if target == deck.format && target.is_deck() {
        return match target {
            Format::Nastran => nastran::write_deck(deck, out),
            Format::LsDyna => lsdyna::write_deck(deck, out),
            Format::Abaqus => abaqus::write_deck(deck, out),
            _ => unreachable!(),
        };
    }
    if target == deck.format && deck.is_unchanged() {
        // STL/OBJ/OFF unchanged: the bytes as read.
        return patch::write_tree(deck, patch::apply(&deck.sources, Vec::new()), out);
    }
    let view = SurfaceView::of_deck(deck);
    let cells = cells(&view);
    let mut report = export(&view, target, out, &cells)?;
    report.not_carried.extend(not_carried(deck, target));
    Ok(report)
}

/// Write the shells of a view in `format`. A non-finite node position is an error (never written
/// as a number it is not).
pub fn export(
    view: &SurfaceView,
    format: Format,
    out: &Path,
    cells: &CellData,
) -> Result<WriteReport, WriteError> {
    if let Some(i) = view.positions.iter().position(|p| !p.is_finite()) {
        return Err(WriteError::Unsupported {
            format: format!("{format:?}"),
            message: format!(
                "node {} has a non-finite position {}; fix the stage that produced it",
                view.node_labels.get(i).copied().unwrap_or(i as u64 + 1),
                view.positions[i]
            ),
        });
    }
    let bytes = match format {
        Format::Nastran => nastran::export(view),
        Format::LsDyna => lsdyna::export(view),
        Format::Abaqus => abaqus::export(view),
        Format::Stl => stl::export(view),
        Format::Obj => obj::export(view),
        Format::Off => off::export(view),
        Format::Vtk => vtk::export_legacy(view, cells),
        Format::Vtu => vtk::export_vtu(view, cells),
    };
    std::fs::write(out, &bytes).map_err(|source| WriteError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    Ok(WriteReport {
        files: vec![out.to_path_buf()],
        bytes: bytes.len() as u64,
        ..Default::default()
    })
}

/// What an export from `deck` to `target` leaves behind, as short sentences.
pub fn not_carried(deck: &Deck, target: Format) -> Vec<String> {
    use crate::model::*;
    let mut out = Vec::new();
    let mut by_card: std::collections::BTreeMap<String, usize> = Default::default();
    for r in deck.world.query::<&NodeRefs>().iter() {
        *by_card.entry(r.card.clone()).or_default() += 1;
    }
    for (c, n) in by_card {
        out.push(format!("{n} {c} card(s)"));
    }
    let mids = deck
        .world
        .query::<&Shell>()
        .iter()
        .filter(|s| !s.mid.is_empty())
        .count();
    if mids > 0 {
        out.push(format!(
            "mid-side nodes of {mids} higher-order shell(s) (corners only)"
        ));
    }
    if !target.is_deck() || target == Format::Abaqus {
        let thick = deck.world.query::<&Thickness>().iter().count();
        if thick > 0 {
            out.push(format!("per-element thickness of {thick} shell(s)"));
        }
    }
    if !target.is_deck() {
        if !deck.model.parts.is_empty() {
            out.push(format!(
                "{} part/property definition(s) (part ids kept as cell data in VTK only)",
                deck.model.parts.len()
            ));
        }
        out.push(match target {
            Format::Vtk | Format::Vtu => {
                "node labels (renumbered from 0; element labels kept as ElementId cell data)"
                    .to_string()
            }
            _ => "node and element labels (renumbered from 1)".to_string(),
        });
    }
    out
}
