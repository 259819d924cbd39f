//! Stage 2, **facets**: the patch shells as triangles (paper §4 step II).
//!
//! Every triangle is one facet; every quad is split into two facets on the diagonal that gives the
//! better pair (the larger minimum of the two triangles' shape quality `q = 4√3·A / Σ l²`, 1 for an
//! equilateral triangle; ties take the diagonal from corner 1 to corner 3). A shell naming one node
//! at two corners is reduced to its distinct corners: three left give one facet, fewer give none.
//!
//! Nothing here is fatal: warped quads (the two facets' normals differ by more than
//! [`FacetOptions::warp_deg`]), zero-area facets and elements with repeated nodes are *reported*
//! by element label in [`FacetReport`]. A zero-area facet keeps a zero normal, so no dihedral angle
//! is measured across it (it merges with its neighbours); a shell with fewer than three distinct
//! corners gives no facet at all.
//!
//! Reads: [`SurfaceView`] (positions and corners). Writes: [`Facets`] (hot arrays, outside the
//! world). Facet order follows element order, so it is deterministic.

// Graph code indexes several parallel arrays by the same edge / node / facet id.
#![allow(clippy::needless_range_loop)]

use glam::DVec3;
use serde::Serialize;

use crate::view::{ElemIdx, NodeIdx, SurfaceView};

/// Default [`FacetOptions::warp_deg`].
pub const DEFAULT_WARP_DEG: f64 = 15.0;

/// Options of the facet stage.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FacetOptions {
    /// A quad whose two facets' normals differ by more than this angle (degrees) is reported as
    /// warped. Default [`DEFAULT_WARP_DEG`] (15°). Reporting only: the quad is split all the same.
    pub warp_deg: f64,
}

impl Default for FacetOptions {
    fn default() -> Self {
        FacetOptions {
            warp_deg: DEFAULT_WARP_DEG,
        }
    }
}

/// What the facet stage found, by element label (sorted).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct FacetReport {
    /// Shells read.
    pub elements: usize,
    /// Facets made.
    pub facets: usize,
    /// Quads split into two facets.
    pub quads_split: usize,
    /// Quads whose two facets differ by more than the warp angle.
    pub warped: Vec<u64>,
    /// Shells with a zero-area facet (collinear or coincident corners).
    pub zero_area: Vec<u64>,
    /// Shells naming one node at two corners (reduced to their distinct corners).
    pub repeated_nodes: Vec<u64>,
    /// Shells with fewer than three distinct corners: no facet.
    pub dropped: Vec<u64>,
}

/// The facets of a view.
#[derive(Clone, Debug, Default)]
pub struct Facets {
    /// Corners of each facet, in the element's orientation.
    pub tris: Vec<[NodeIdx; 3]>,
    /// The element each facet came from.
    pub elem: Vec<ElemIdx>,
    /// Unit normal of each facet (`DVec3::ZERO` for a zero-area facet).
    pub normal: Vec<DVec3>,
    /// Area of each facet.
    pub area: Vec<f64>,
    /// What was found.
    pub report: FacetReport,
}

/// Shape quality of a triangle: `4√3·A / Σ l²` (1 equilateral, 0 degenerate).
#[inline]
pub fn tri_shape(a: DVec3, b: DVec3, c: DVec3) -> f64 {
    let s = (b - a).length_squared() + (c - b).length_squared() + (a - c).length_squared();
    if s <= 0.0 {
        return 0.0;
    }
    let area2 = (b - a).cross(c - a).length();
    2.0 * 3f64.sqrt() * area2 / s
}

impl Facets {
    /// Number of facets.
    pub fn len(&self) -> usize {
        self.tris.len()
    }

    /// True when there is no facet.
    pub fn is_empty(&self) -> bool {
        self.tris.is_empty()
    }

    /// Split the shells of `view` into facets.
    pub fn build(view: &SurfaceView, opts: &FacetOptions) -> Facets {
        let mut f = Facets {
            tris: Vec::with_capacity(view.elems.len() * 2),
            elem: Vec::with_capacity(view.elems.len() * 2),
            normal: Vec::with_capacity(view.elems.len() * 2),
            area: Vec::with_capacity(view.elems.len() * 2),
            report: FacetReport {
                elements: view.elems.len(),
                ..Default::default()
            },
        };
        let cos_warp = opts.warp_deg.to_radians().cos();
        let p = |n: NodeIdx| view.positions[n.idx()];
        for (e, face) in view.elems.iter().enumerate() {
            let label = view.elem_labels.get(e).copied().unwrap_or(e as u64 + 1);
            let c = face.corners();
            // Distinct corners in cyclic order (a node repeated at two corners counted once).
            let mut d: [NodeIdx; 4] = [NodeIdx::INVALID; 4];
            let mut k = 0;
            for (i, &n) in c.iter().enumerate() {
                if !c[..i].contains(&n) {
                    d[k] = n;
                    k += 1;
                }
            }
            if k < c.len() {
                f.report.repeated_nodes.push(label);
            }
            let push = |t: [NodeIdx; 3], f: &mut Facets| {
                let (a, b, c) = (p(t[0]), p(t[1]), p(t[2]));
                let n = (b - a).cross(c - a);
                let len = n.length();
                let unit = if len > 0.0 && len.is_finite() {
                    n / len
                } else {
                    DVec3::ZERO
                };
                f.tris.push(t);
                f.elem.push(ElemIdx(e as u32));
                f.normal.push(unit);
                f.area.push(0.5 * len);
                unit != DVec3::ZERO
            };
            match k {
                3 => {
                    if !push([d[0], d[1], d[2]], &mut f) {
                        f.report.zero_area.push(label);
                    }
                }
                4 => {
                    let [a, b, c, dd] = [p(d[0]), p(d[1]), p(d[2]), p(d[3])];
                    let q13 = tri_shape(a, b, c).min(tri_shape(a, c, dd));
                    let q24 = tri_shape(a, b, dd).min(tri_shape(b, c, dd));
                    let pair = if q24 > q13 {
                        [[d[0], d[1], d[3]], [d[1], d[2], d[3]]]
                    } else {
                        [[d[0], d[1], d[2]], [d[0], d[2], d[3]]]
                    };
                    let ok0 = push(pair[0], &mut f);
                    let ok1 = push(pair[1], &mut f);
                    f.report.quads_split += 1;
                    if !(ok0 && ok1) {
                        f.report.zero_area.push(label);
                    } else {
                        let m = f.normal.len();
                        if f.normal[m - 2].dot(f.normal[m - 1]) < cos_warp {
                            f.report.warped.push(label);
                        }
                    }
                }
                _ => f.report.dropped.push(label),
            }
        }
        f.report.facets = f.tris.len();
        for v in [
            &mut f.report.warped,
            &mut f.report.zero_area,
            &mut f.report.repeated_nodes,
            &mut f.report.dropped,
        ] {
            v.sort_unstable();
        }
        f
    }

    /// Centroid of facet `i` (`pos`: the view's positions).
    #[inline]
    pub fn centroid_of(&self, pos: &[DVec3], i: usize) -> DVec3 {
        let t = self.tris[i];
        (pos[t[0].idx()] + pos[t[1].idx()] + pos[t[2].idx()]) / 3.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ShellKind;
    use crate::view::Face;

    fn quad_view(p: [[f64; 3]; 4]) -> SurfaceView {
        SurfaceView {
            positions: p.iter().map(|q| DVec3::from_array(*q)).collect(),
            node_labels: vec![1, 2, 3, 4],
            elems: vec![Face {
                n: [NodeIdx(0), NodeIdx(1), NodeIdx(2), NodeIdx(3)],
            }],
            elem_labels: vec![7],
            parts: vec![1],
            kinds: vec![ShellKind::Quad4],
            ..Default::default()
        }
    }

    #[test]
    fn a_kite_is_split_on_the_diagonal_that_gives_the_better_pair() {
        // Long along x: splitting 0-2 (the long diagonal) makes two slivers; 1-3 is better.
        let v = quad_view([[0., 0., 0.], [5., -1., 0.], [10., 0., 0.], [5., 1., 0.]]);
        let f = Facets::build(&v, &FacetOptions::default());
        assert_eq!(f.len(), 2);
        assert_eq!(
            f.tris,
            vec![
                [NodeIdx(0), NodeIdx(1), NodeIdx(3)],
                [NodeIdx(1), NodeIdx(2), NodeIdx(3)]
            ]
        );
        assert!((f.area.iter().sum::<f64>() - 10.0).abs() < 1e-12);
        assert!(f.normal.iter().all(|n| (n.z - 1.0).abs() < 1e-12));
        assert_eq!(f.report.quads_split, 1);
        assert!(f.report.warped.is_empty());
    }

    #[test]
    fn a_square_takes_the_first_diagonal_and_a_warped_quad_is_reported() {
        let v = quad_view([[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]]);
        let f = Facets::build(&v, &FacetOptions::default());
        assert_eq!(f.tris[0], [NodeIdx(0), NodeIdx(1), NodeIdx(2)]);
        let w = quad_view([[0., 0., 0.], [1., 0., 0.], [1., 1., 0.6], [0., 1., 0.]]);
        let f = Facets::build(&w, &FacetOptions::default());
        assert_eq!(f.report.warped, vec![7]);
    }

    #[test]
    fn repeated_and_collinear_corners_are_reported_not_fatal() {
        // quad with corner 3 == corner 2: one facet.
        let mut v = quad_view([[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]]);
        v.elems[0].n[3] = NodeIdx(2);
        let f = Facets::build(&v, &FacetOptions::default());
        assert_eq!(f.len(), 1);
        assert_eq!(f.report.repeated_nodes, vec![7]);
        // two distinct corners: dropped.
        v.elems[0].n = [NodeIdx(0), NodeIdx(1), NodeIdx(1), NodeIdx(0)];
        let f = Facets::build(&v, &FacetOptions::default());
        assert_eq!(f.len(), 0);
        assert_eq!(f.report.dropped, vec![7]);
        // collinear triangle: zero area, zero normal.
        let v = SurfaceView {
            positions: vec![DVec3::ZERO, DVec3::X, DVec3::X * 2.0],
            node_labels: vec![1, 2, 3],
            elems: vec![Face {
                n: [NodeIdx(0), NodeIdx(1), NodeIdx(2), NodeIdx::INVALID],
            }],
            elem_labels: vec![9],
            parts: vec![1],
            kinds: vec![ShellKind::Tria3],
            ..Default::default()
        };
        let f = Facets::build(&v, &FacetOptions::default());
        assert_eq!(f.report.zero_area, vec![9]);
        assert_eq!(f.normal[0], DVec3::ZERO);
    }
}
