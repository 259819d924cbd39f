//! Lossless writing: copy each source file's bytes, replacing the spans of changed cards,
//! dropping the spans of deleted ones and inserting new cards, then write the INCLUDE tree next
//! to the output.

use std::path::{Path, PathBuf};

use crate::deck::{Deck, SourceSet};
use crate::error::WriteError;
use crate::io::WriteReport;

/// Replace `start..end` of file `file` with `text` (an insertion when `start == end`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Edit {
    pub file: u32,
    pub start: u64,
    pub end: u64,
    pub text: Vec<u8>,
}

impl Edit {
    /// Delete a span.
    pub fn delete(span: crate::model::CardSpan) -> Edit {
        Edit {
            file: span.file,
            start: span.start,
            end: span.end,
            text: Vec::new(),
        }
    }
    /// Replace a span.
    pub fn replace(span: crate::model::CardSpan, text: Vec<u8>) -> Edit {
        Edit {
            file: span.file,
            start: span.start,
            end: span.end,
            text,
        }
    }
    /// Insert at a byte offset.
    pub fn insert(file: u32, at: u64, text: Vec<u8>) -> Edit {
        Edit {
            file,
            start: at,
            end: at,
            text,
        }
    }
}

/// Apply edits; returns the new bytes of every file (in [`SourceSet::files`] order) and whether
/// each changed. Edits are applied in (start, end) order; insertions at the same offset keep their
/// order, and an insertion at the start of a replaced span goes before the replacement.
/// Overlapping edits are well defined: the removed ranges are united, and the texts are written
/// in that order at the first offset not yet consumed (so two deletions of overlapping spans
/// delete their union, and nothing is copied twice).
pub fn apply(sources: &SourceSet, mut edits: Vec<Edit>) -> Vec<(Vec<u8>, bool)> {
    edits.sort_by_key(|e| (e.file, e.start, e.end));
    let mut out = Vec::with_capacity(sources.files.len());
    let mut it = edits.into_iter().peekable();
    for (fi, f) in sources.files.iter().enumerate() {
        let mut mine = Vec::new();
        while let Some(e) = it.peek() {
            if e.file as usize == fi {
                mine.push(it.next().expect("peeked"));
            } else {
                break;
            }
        }
        if mine.is_empty() {
            out.push((f.bytes.clone(), false));
            continue;
        }
        let extra: usize = mine.iter().map(|e| e.text.len()).sum();
        let mut b = Vec::with_capacity(f.bytes.len() + extra);
        let mut pos = 0usize;
        for e in mine {
            let (s, t) = (e.start as usize, e.end as usize);
            let s = s.max(pos);
            b.extend_from_slice(&f.bytes[pos..s]);
            b.extend_from_slice(&e.text);
            pos = t.max(s);
        }
        b.extend_from_slice(&f.bytes[pos..]);
        let changed = b != f.bytes;
        out.push((b, changed));
    }
    out
}

/// Where file `i` of the deck goes when the main file goes to `out`: next to `out`, at the same
/// relative place as it had next to the main input. `None`: outside the input tree.
fn out_path(deck: &Deck, i: usize, out: &Path) -> Option<PathBuf> {
    if i == 0 {
        return Some(out.to_path_buf());
    }
    let main_dir = deck.sources.files[0].path.parent().unwrap_or(Path::new(""));
    let out_dir = out.parent().unwrap_or(Path::new(""));
    let f = &deck.sources.files[i];
    if let Ok(rel) = f.path.strip_prefix(main_dir) {
        return Some(out_dir.join(rel));
    }
    match &f.include_name {
        Some(n) if n.is_relative() => {
            // Relative to its including file's output location.
            let parent = f.included_from.map(|s| s.file as usize).unwrap_or(0);
            let pp = out_path(deck, parent, out)?;
            Some(pp.parent().unwrap_or(Path::new("")).join(n))
        }
        _ => None,
    }
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}

/// Write the patched files of `deck`: the main file to `out`, INCLUDEs next to it.
pub fn write_tree(
    deck: &Deck,
    files: Vec<(Vec<u8>, bool)>,
    out: &Path,
) -> Result<WriteReport, WriteError> {
    let mut report = WriteReport::default();
    for (i, (bytes, changed)) in files.into_iter().enumerate() {
        let Some(p) = out_path(deck, i, out) else {
            let f = &deck.sources.files[i];
            if changed {
                return Err(WriteError::Unsupported {
                    format: "include tree".into(),
                    message: format!(
                        "{} is outside the main file's folder and changed; copy it next to the main file first",
                        f.path.display()
                    ),
                });
            }
            report.kept_external.push(f.path.clone());
            continue;
        };
        for src in &deck.sources.files {
            if same_file(&src.path, &p) {
                return Err(WriteError::WouldOverwriteInput { path: p });
            }
        }
        if let Some(d) = p.parent() {
            if !d.as_os_str().is_empty() {
                std::fs::create_dir_all(d).map_err(|source| WriteError::Io {
                    path: d.to_path_buf(),
                    source,
                })?;
            }
        }
        std::fs::write(&p, &bytes).map_err(|source| WriteError::Io {
            path: p.clone(),
            source,
        })?;
        report.bytes += bytes.len() as u64;
        report.files.push(p);
    }
    Ok(report)
}

/// The [`crate::model::Modified`] cards with [`crate::model::ElemRefs`] (a remesh replaced
/// elements they name), in card order: each writer rewrites them in its own format.
pub fn modified_elem_refs(deck: &Deck) -> Vec<(crate::model::CardSpan, hecs::Entity)> {
    use crate::model::{ElemRefs, Modified, Source};
    let mut cards: Vec<_> = deck
        .world
        .query::<(hecs::Entity, &ElemRefs, &Source)>()
        .with::<&Modified>()
        .iter()
        .map(|(e, _, s)| (s.0, e))
        .collect();
    cards.sort_by_key(|c| c.0);
    cards
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::deck::SourceFile;

    fn set(b: &[u8]) -> SourceSet {
        SourceSet {
            files: vec![SourceFile {
                path: "x".into(),
                include_name: None,
                included_from: None,
                bytes: b.to_vec(),
            }],
        }
    }

    #[test]
    fn no_edits_give_the_same_bytes() {
        let s = set(b"GRID 1\nGRID 2\n");
        let r = apply(&s, vec![]);
        assert_eq!(r[0].0, b"GRID 1\nGRID 2\n");
        assert!(!r[0].1);
    }

    #[test]
    fn overlapping_deletions_delete_their_union() {
        let s = set(b"A\nB\nC\nD\n");
        let r = apply(
            &s,
            vec![
                Edit {
                    file: 0,
                    start: 2,
                    end: 6,
                    text: vec![],
                },
                Edit {
                    file: 0,
                    start: 4,
                    end: 8,
                    text: vec![],
                },
                Edit {
                    file: 0,
                    start: 2,
                    end: 4,
                    text: vec![],
                },
            ],
        );
        assert_eq!(r[0].0, b"A\n");
    }

    #[test]
    fn replace_delete_and_insert_compose() {
        let s = set(b"A\nB\nC\n");
        let r = apply(
            &s,
            vec![
                Edit {
                    file: 0,
                    start: 4,
                    end: 6,
                    text: vec![],
                },
                Edit {
                    file: 0,
                    start: 0,
                    end: 2,
                    text: b"AA\n".to_vec(),
                },
                Edit::insert(0, 4, b"N\n".to_vec()),
            ],
        );
        assert_eq!(String::from_utf8(r[0].0.clone()).unwrap(), "AA\nB\nN\n");
        assert!(r[0].1);
    }
}
