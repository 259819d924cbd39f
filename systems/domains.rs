//! Stage 5 for a whole patch: the 2D **domains** of all its virtual faces.
//!
//! [`flatten_patch`] flattens every face ([`crate::systems::flatten`]); a face whose map is
//! still not injective after the flattening's own fallbacks is cut by a plane
//! ([`crate::systems::partition::recut`]) and the faces are flattened again, at most
//! [`MAX_RECUT_ROUNDS`] times. So no folded domain reaches the mesher: a face that stays folded
//! is reported (`injective: false`) and a later stage must leave it as it was.
//!
//! ## JSON report (`flatten --json`, schema `orphan-remesh.flatten/1`)
//! - `schema`; `patch` (the patch stage's counts, when run on a deck); `totals`: `faces`,
//!   `injective`, `not_injective`, `fallbacks` (faces whose first map was not kept), `recut_faces`
//!   (faces cut because their map folded), `facets`, `conformal.{max,mean}`, `area.{min,max,mean}`
//!   (facet-weighted over all faces), `worse_than_1_1` (fraction of facets), `seconds`;
//! - `faces`: one object a face: `id`, `part`, `facets`, `injective`, `method`
//!   (`lscm`/`arap`/`tutte`/`tutte_arap`/`none`), `fallback` (text or null), `iterations`,
//!   `conformal.{max,mean}`, `area.{min,max,mean}`, `worse_than_1_1`, `seconds`.
//!
//! Distortion: per facet the singular values σ1 ≥ σ2 of its 3D → 2D linear map; conformal =
//! σ1/σ2, area = σ1·σ2 after the global scale that makes the UV area equal the 3D area.

use std::fmt::Write as _;

use rayon::prelude::*;
use serde::Serialize;

use crate::io::stl::push_point_line;
use crate::systems::flatten::{facet_distortion, flatten_all, FaceUv, FlattenOptions, Method};
use crate::systems::partition::{recut, PartitionInput, PartitionOptions, Partitioned};
use crate::systems::patch::PatchReport;

/// Most rounds of "cut the folded faces, flatten again".
pub const MAX_RECUT_ROUNDS: usize = 3;

/// The domains of a patch.
#[derive(Clone, Debug, Default)]
pub struct Domains {
    /// One domain a face of the (possibly recut) partition, in face order.
    pub faces: Vec<FaceUv>,
    /// Faces (ids at the time) cut because their map folded, per round.
    pub recut: Vec<Vec<u32>>,
}

/// Flatten every face of `p`, cutting faces whose map folds (see the module docs). `p` is updated
/// when faces are cut.
pub fn flatten_patch(
    input: &PartitionInput,
    p: &mut Partitioned,
    popts: &PartitionOptions,
    fopts: &FlattenOptions,
) -> Domains {
    let mut d = Domains::default();
    for round in 0..=MAX_RECUT_ROUNDS {
        d.faces = flatten_all(input.view, p, fopts);
        let bad: Vec<u32> = d
            .faces
            .iter()
            .enumerate()
            .filter(|(_, f)| !f.report.injective)
            .map(|(i, _)| i as u32)
            .collect();
        if bad.is_empty() || round == MAX_RECUT_ROUNDS {
            break;
        }
        if recut(input, p, &bad, popts) == 0 {
            break;
        }
        d.recut.push(bad);
    }
    d
}

/// Max / mean (and min) of a distortion.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct MaxMean {
    pub max: f64,
    pub mean: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min: Option<f64>,
}

/// One face in the report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FaceFlat {
    pub id: usize,
    pub part: u64,
    pub facets: usize,
    pub injective: bool,
    pub method: Method,
    pub fallback: Option<String>,
    pub iterations: usize,
    pub conformal: MaxMean,
    pub area: MaxMean,
    pub worse_than_1_1: f64,
    pub seconds: f64,
}

/// Totals over the patch.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FlattenTotals {
    pub faces: usize,
    pub injective: usize,
    pub not_injective: usize,
    pub fallbacks: usize,
    pub recut_faces: usize,
    pub facets: usize,
    pub conformal: MaxMean,
    pub area: MaxMean,
    pub worse_than_1_1: f64,
    pub seconds: f64,
}

/// The flatten report (schema `orphan-remesh.flatten/1`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FlattenSummary {
    pub schema: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub patch: Option<PatchReport>,
    pub totals: FlattenTotals,
    pub faces: Vec<FaceFlat>,
}

/// The report of a patch's domains.
pub fn summary(p: &Partitioned, d: &Domains) -> FlattenSummary {
    let mut t = FlattenTotals {
        faces: d.faces.len(),
        recut_faces: d.recut.iter().map(|r| r.len()).sum(),
        area: MaxMean {
            min: Some(f64::INFINITY),
            ..Default::default()
        },
        ..Default::default()
    };
    let (mut cm, mut am, mut worse) = (0.0, 0.0, 0.0);
    let faces: Vec<FaceFlat> = d
        .faces
        .iter()
        .enumerate()
        .map(|(id, f)| {
            let r = &f.report;
            t.injective += r.injective as usize;
            t.fallbacks += r.fallback.is_some() as usize;
            t.facets += r.facets;
            t.seconds += r.seconds;
            if r.facets > 0 {
                t.conformal.max = t.conformal.max.max(r.conformal.max);
                t.area.max = t.area.max.max(r.area.max);
                t.area.min = Some(t.area.min.unwrap_or(f64::INFINITY).min(r.area.min));
                cm += r.conformal.mean * r.facets as f64;
                am += r.area.mean * r.facets as f64;
                worse += r.worse_than_1_1 * r.facets as f64;
            }
            FaceFlat {
                id,
                part: p.partition.faces.get(id).map_or(0, |f| f.part),
                facets: r.facets,
                injective: r.injective,
                method: r.method,
                fallback: r.fallback.clone(),
                iterations: r.iterations,
                conformal: MaxMean {
                    max: r.conformal.max,
                    mean: r.conformal.mean,
                    min: None,
                },
                area: MaxMean {
                    max: r.area.max,
                    mean: r.area.mean,
                    min: Some(r.area.min),
                },
                worse_than_1_1: r.worse_than_1_1,
                seconds: r.seconds,
            }
        })
        .collect();
    t.not_injective = t.faces - t.injective;
    if t.facets > 0 {
        t.conformal.mean = cm / t.facets as f64;
        t.area.mean = am / t.facets as f64;
        t.worse_than_1_1 = worse / t.facets as f64;
    }
    if t.area.min == Some(f64::INFINITY) {
        t.area.min = None;
    }
    FlattenSummary {
        schema: "orphan-remesh.flatten/1",
        patch: None,
        totals: t,
        faces,
    }
}

/// The report as text: totals, then a line a face.
pub fn render_text(s: &FlattenSummary) -> String {
    let t = &s.totals;
    let mut o = String::new();
    let _ = writeln!(
        o,
        "{} faces, {} facets: {} injective, {} NOT injective; {} fallbacks, {} faces recut; {:.3} s",
        t.faces, t.facets, t.injective, t.not_injective, t.fallbacks, t.recut_faces, t.seconds
    );
    let _ = writeln!(
        o,
        "conformal distortion σ1/σ2: max {:.4} mean {:.4}; area distortion σ1·σ2: min {:.4} max {:.4} mean {:.4}; facets worse than 1.1: {:.2}%",
        t.conformal.max,
        t.conformal.mean,
        t.area.min.unwrap_or(f64::NAN),
        t.area.max,
        t.area.mean,
        100.0 * t.worse_than_1_1
    );
    for f in &s.faces {
        let _ = writeln!(
            o,
            "  face {:>4}  part {:>6}  facets {:>7}  {:<10} {:>3} it  conformal max {:>8.4} mean {:>7.4}  area {:>7.4}..{:<8.4}  >1.1 {:>5.1}%{}{}",
            f.id,
            f.part,
            f.facets,
            format!("{:?}", f.method).to_lowercase(),
            f.iterations,
            f.conformal.max,
            f.conformal.mean,
            f.area.min.unwrap_or(f64::NAN),
            f.area.max,
            100.0 * f.worse_than_1_1,
            if f.injective { "" } else { "  NOT INJECTIVE" },
            f.fallback
                .as_ref()
                .map(|x| format!("  fallback: {x}"))
                .unwrap_or_default()
        );
    }
    o
}

/// Legacy VTK of the 2D layouts side by side (z = 0), face after face in rows, with cell data
/// `FaceId`, `Conformal` (σ1/σ2) and `Area` (σ1·σ2) per triangle.
pub fn to_vtk_layout(pos: &[glam::DVec3], d: &Domains) -> Vec<u8> {
    use std::io::Write;
    // bounding boxes
    let boxes: Vec<(glam::DVec2, glam::DVec2)> = d
        .faces
        .iter()
        .map(|f| {
            let mut lo = glam::DVec2::splat(f64::INFINITY);
            let mut hi = glam::DVec2::splat(f64::NEG_INFINITY);
            for q in f.uv.iter().filter(|q| q.is_finite()) {
                lo = lo.min(*q);
                hi = hi.max(*q);
            }
            if !lo.is_finite() {
                (glam::DVec2::ZERO, glam::DVec2::ZERO)
            } else {
                (lo, hi)
            }
        })
        .collect();
    let total: f64 = boxes
        .iter()
        .map(|(l, h)| (h.x - l.x).max(0.0) * (h.y - l.y).max(0.0))
        .sum();
    let maxdim = boxes
        .iter()
        .map(|(l, h)| (h.x - l.x).max(h.y - l.y))
        .fold(0.0, f64::max);
    let row_w = (total.sqrt() * 1.6).max(maxdim);
    let gap = 0.05 * maxdim.max(1e-9);
    let (mut x, mut y, mut row_h) = (0.0, 0.0, 0.0f64);
    let mut offsets = Vec::with_capacity(boxes.len());
    for (l, h) in &boxes {
        let (w, hh) = (h.x - l.x, h.y - l.y);
        if x > 0.0 && x + w > row_w {
            x = 0.0;
            y += row_h + gap;
            row_h = 0.0;
        }
        offsets.push(glam::DVec2::new(x, y) - *l);
        x += w + gap;
        row_h = row_h.max(hh);
    }
    let npts: usize = d.faces.iter().map(|f| f.uv.len()).sum();
    let ntri: usize = d.faces.iter().map(|f| f.tris.len()).sum();
    let mut out = Vec::new();
    let _ = write!(
        out,
        "# vtk DataFile Version 3.0\norphan-remesh flatten layouts\nASCII\nDATASET UNSTRUCTURED_GRID\nPOINTS {npts} double\n"
    );
    for (f, off) in d.faces.iter().zip(&offsets) {
        for q in &f.uv {
            let p = if q.is_finite() {
                *q + *off
            } else {
                glam::DVec2::ZERO
            };
            push_point_line(&mut out, b"", p.extend(0.0));
        }
    }
    let _ = writeln!(out, "CELLS {ntri} {}", ntri * 4);
    let mut base = 0usize;
    for f in &d.faces {
        for t in &f.tris {
            let _ = writeln!(
                out,
                "3 {} {} {}",
                base + t[0] as usize,
                base + t[1] as usize,
                base + t[2] as usize
            );
        }
        base += f.uv.len();
    }
    let _ = writeln!(out, "CELL_TYPES {ntri}");
    for _ in 0..ntri {
        out.extend_from_slice(b"5\n");
    }
    let _ = writeln!(
        out,
        "CELL_DATA {ntri}\nSCALARS FaceId int 1\nLOOKUP_TABLE default"
    );
    for (i, f) in d.faces.iter().enumerate() {
        for _ in &f.tris {
            let _ = writeln!(out, "{i}");
        }
    }
    let dist: Vec<Vec<(f64, f64)>> = d
        .faces
        .par_iter()
        .map(|f| {
            f.tris
                .iter()
                .map(|t| {
                    let x = t.map(|k| pos[f.nodes[k as usize].idx()]);
                    let u = t.map(|k| f.uv[k as usize]);
                    facet_distortion(x, u).unwrap_or((f64::NAN, f64::NAN))
                })
                .collect()
        })
        .collect();
    for (name, pick) in [("Conformal", 0usize), ("Area", 1)] {
        let _ = writeln!(out, "SCALARS {name} double 1\nLOOKUP_TABLE default");
        for v in dist.iter().flatten() {
            let x = if pick == 0 { v.0 } else { v.1 };
            if x.is_finite() {
                let _ = writeln!(out, "{x}");
            } else {
                out.extend_from_slice(b"nan\n");
            }
        }
    }
    out
}
