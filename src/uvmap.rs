//! The inverse of a face's flattening: given a UV point, the UV triangle it falls in, its
//! barycentric coordinates, and the 3D point on the original facets (barycentric interpolation).
//!
//! A uniform grid over the UV bounding box holds, per cell, the triangles whose bounding box
//! overlaps it (CSR arrays, built once per face in O(n)). A query tests the triangles of its cell;
//! a point outside every triangle (just off the boundary, from rounding, or outside the domain)
//! gets the closest point of the nearest triangle (searched ring by ring around its cell until no
//! closer cell can remain, or, when the first rings are empty, among the boundary triangles; ties
//! go to the smaller triangle index), and is flagged as clamped. Queries are read-only, so many threads can share one index.
//!
//! Cell size: about the root of the mean triangle area times [`UvIndexOptions::cell_factor`]
//! (default 1.5), so a cell holds a handful of triangles.

use glam::{DVec2, DVec3};

/// Default [`UvIndexOptions::cell_factor`].
pub const DEFAULT_CELL_FACTOR: f64 = 1.5;
/// Default [`UvIndexOptions::inside_tol`].
pub const DEFAULT_INSIDE_TOL: f64 = 1e-12;

/// Options of the UV index.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UvIndexOptions {
    /// Cell edge as a multiple of √(mean triangle area). Default 1.5.
    pub cell_factor: f64,
    /// A barycentric coordinate down to `-inside_tol` still counts as inside. Default 1e-12.
    pub inside_tol: f64,
}

impl Default for UvIndexOptions {
    fn default() -> Self {
        UvIndexOptions {
            cell_factor: DEFAULT_CELL_FACTOR,
            inside_tol: DEFAULT_INSIDE_TOL,
        }
    }
}

/// Where a UV point lies.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UvHit {
    /// Triangle index.
    pub tri: u32,
    /// Barycentric coordinates in the triangle (sum 1, each ≥ 0 up to the tolerance).
    pub bary: [f64; 3],
    /// True when the point was outside every triangle and was moved to the nearest one.
    pub clamped: bool,
}

/// A point-location index over the UV triangles of one face.
#[derive(Clone, Debug, Default)]
pub struct UvIndex {
    uv: Vec<DVec2>,
    tris: Vec<[u32; 3]>,
    lo: DVec2,
    inv_cell: f64,
    nx: usize,
    ny: usize,
    offsets: Vec<u32>,
    items: Vec<u32>,
    /// Triangles with an edge no other triangle has (the domain's boundary), for points far
    /// outside.
    boundary: Vec<u32>,
    tol: f64,
}

/// Rings searched around a point's cell before the nearest triangle is looked for among the
/// boundary triangles only (a point that far out is nearest to the boundary).
const RING_LIMIT: usize = 3;

#[inline]
fn cross(a: DVec2, b: DVec2) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Barycentric coordinates of `p` in triangle `(a, b, c)`; `None` for a degenerate triangle.
#[inline]
pub fn barycentric(p: DVec2, a: DVec2, b: DVec2, c: DVec2) -> Option<[f64; 3]> {
    let d = cross(b - a, c - a);
    if d == 0.0 || !d.is_finite() {
        return None;
    }
    let l1 = cross(c - b, p - b) / d;
    let l2 = cross(a - c, p - c) / d;
    Some([l1, l2, 1.0 - l1 - l2])
}

/// Closest point of segment `ab` to `p`, as the parameter t in [0, 1].
#[inline]
fn seg_t(p: DVec2, a: DVec2, b: DVec2) -> f64 {
    let d = b - a;
    let l = d.length_squared();
    if l == 0.0 {
        0.0
    } else {
        ((p - a).dot(d) / l).clamp(0.0, 1.0)
    }
}

impl UvIndex {
    /// Build the index of triangles `tris` over points `uv`.
    pub fn build(uv: &[DVec2], tris: &[[u32; 3]], opts: &UvIndexOptions) -> UvIndex {
        let mut lo = DVec2::splat(f64::INFINITY);
        let mut hi = DVec2::splat(f64::NEG_INFINITY);
        let mut area = 0.0;
        for t in tris {
            let (a, b, c) = (uv[t[0] as usize], uv[t[1] as usize], uv[t[2] as usize]);
            if !(a.is_finite() && b.is_finite() && c.is_finite()) {
                continue;
            }
            lo = lo.min(a).min(b).min(c);
            hi = hi.max(a).max(b).max(c);
            area += 0.5 * cross(b - a, c - a).abs();
        }
        let mut ix = UvIndex {
            uv: uv.to_vec(),
            tris: tris.to_vec(),
            tol: opts.inside_tol,
            ..Default::default()
        };
        if tris.is_empty() || !lo.is_finite() {
            ix.offsets = vec![0];
            return ix;
        }
        let span = (hi - lo).max(DVec2::splat(1e-300));
        let mean = (area / tris.len() as f64).max(span.x * span.y * 1e-12);
        let mut cell = opts.cell_factor * mean.sqrt();
        // at most ~4 cells a triangle, at least one cell
        let max_cells = (4 * tris.len()).max(1) as f64;
        if (span.x / cell) * (span.y / cell) > max_cells {
            cell = (span.x * span.y / max_cells).sqrt();
        }
        let nx = ((span.x / cell).ceil() as usize).clamp(1, 1 << 15);
        let ny = ((span.y / cell).ceil() as usize).clamp(1, 1 << 15);
        ix.lo = lo;
        ix.inv_cell = 1.0 / cell;
        ix.nx = nx;
        ix.ny = ny;
        // count, prefix, fill (CSR)
        let mut counts = vec![0u32; nx * ny + 1];
        let cells_of = |t: &[u32; 3], ix: &UvIndex| {
            let (a, b, c) = (uv[t[0] as usize], uv[t[1] as usize], uv[t[2] as usize]);
            let (l, h) = (a.min(b).min(c), a.max(b).max(c));
            let (i0, j0) = ix.cell_of(l);
            let (i1, j1) = ix.cell_of(h);
            (i0, j0, i1, j1)
        };
        for t in tris {
            if !(uv[t[0] as usize].is_finite()
                && uv[t[1] as usize].is_finite()
                && uv[t[2] as usize].is_finite())
            {
                continue;
            }
            let (i0, j0, i1, j1) = cells_of(t, &ix);
            for j in j0..=j1 {
                for i in i0..=i1 {
                    counts[j * nx + i + 1] += 1;
                }
            }
        }
        for k in 0..nx * ny {
            counts[k + 1] += counts[k];
        }
        let mut fill = counts.clone();
        let mut items = vec![0u32; counts[nx * ny] as usize];
        for (ti, t) in tris.iter().enumerate() {
            if !(uv[t[0] as usize].is_finite()
                && uv[t[1] as usize].is_finite()
                && uv[t[2] as usize].is_finite())
            {
                continue;
            }
            let (i0, j0, i1, j1) = cells_of(t, &ix);
            for j in j0..=j1 {
                for i in i0..=i1 {
                    let s = &mut fill[j * nx + i];
                    items[*s as usize] = ti as u32;
                    *s += 1;
                }
            }
        }
        ix.offsets = counts;
        ix.items = items;
        // boundary triangles: an edge (sorted pair) used once
        let mut edges: Vec<(u64, u32)> = Vec::with_capacity(tris.len() * 3);
        for (ti, t) in tris.iter().enumerate() {
            for s in 0..3 {
                let (a, b) = (t[s], t[(s + 1) % 3]);
                let (a, b) = if a < b { (a, b) } else { (b, a) };
                edges.push((((a as u64) << 32) | b as u64, ti as u32));
            }
        }
        edges.sort_unstable();
        let mut bt = Vec::new();
        for g in edges.chunk_by(|x, y| x.0 == y.0) {
            if g.len() == 1 {
                bt.push(g[0].1);
            }
        }
        bt.sort_unstable();
        bt.dedup();
        ix.boundary = bt;
        ix
    }

    #[inline]
    fn cell_of(&self, p: DVec2) -> (usize, usize) {
        let q = (p - self.lo) * self.inv_cell;
        let i = (q.x.max(0.0) as usize).min(self.nx.saturating_sub(1));
        let j = (q.y.max(0.0) as usize).min(self.ny.saturating_sub(1));
        (i, j)
    }

    #[inline]
    fn cell(&self, i: usize, j: usize) -> &[u32] {
        let k = j * self.nx + i;
        &self.items[self.offsets[k] as usize..self.offsets[k + 1] as usize]
    }

    #[inline]
    fn corners(&self, t: u32) -> (DVec2, DVec2, DVec2) {
        let t = self.tris[t as usize];
        (
            self.uv[t[0] as usize],
            self.uv[t[1] as usize],
            self.uv[t[2] as usize],
        )
    }

    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.tris.len()
    }

    /// True when the index has no triangle.
    pub fn is_empty(&self) -> bool {
        self.tris.is_empty()
    }

    /// The triangle `p` lies in, or the nearest one (clamped); `None` only for an empty index or a
    /// non-finite point.
    pub fn locate(&self, p: DVec2) -> Option<UvHit> {
        if self.nx == 0 || !p.is_finite() {
            return None;
        }
        let (ci, cj) = self.cell_of(p);
        let tol = -self.tol;
        for &t in self.cell(ci, cj) {
            let (a, b, c) = self.corners(t);
            if let Some(l) = barycentric(p, a, b, c) {
                if l[0] >= tol && l[1] >= tol && l[2] >= tol {
                    return Some(UvHit {
                        tri: t,
                        bary: l,
                        clamped: false,
                    });
                }
            }
        }
        // nearest triangle, ring by ring: cells of ring r + 1 are at least r cell sizes from p,
        // so the search stops once the best distance is below that
        let mut best: Option<(f64, u32, DVec2)> = None;
        let max_r = self.nx.max(self.ny);
        let cell = 1.0 / self.inv_cell;
        for r in 0..=max_r {
            if r > RING_LIMIT && best.is_none() {
                // far outside: the nearest triangle is a boundary one
                for &t in &self.boundary {
                    let q = self.closest_on(t, p);
                    let d = (q - p).length_squared();
                    if best.is_none_or(|(bd, bt, _)| d < bd || (d == bd && t < bt)) {
                        best = Some((d, t, q));
                    }
                }
                break;
            }
            let (i0, i1) = (ci.saturating_sub(r), (ci + r).min(self.nx - 1));
            let (j0, j1) = (cj.saturating_sub(r), (cj + r).min(self.ny - 1));
            for j in j0..=j1 {
                for i in i0..=i1 {
                    if r > 0 && i != i0 && i != i1 && j != j0 && j != j1 {
                        continue; // interior of the ring: seen already
                    }
                    for &t in self.cell(i, j) {
                        let q = self.closest_on(t, p);
                        let d = (q - p).length_squared();
                        if best.is_none_or(|(bd, bt, _)| d < bd || (d == bd && t < bt)) {
                            best = Some((d, t, q));
                        }
                    }
                }
            }
            if let Some((bd, _, _)) = best {
                if r as f64 * cell >= bd.sqrt() {
                    break;
                }
            }
        }
        let (_, t, q) = best?;
        let (a, b, c) = self.corners(t);
        let bary = barycentric(q, a, b, c)
            .map(|l| {
                let l = [l[0].max(0.0), l[1].max(0.0), l[2].max(0.0)];
                let s = l[0] + l[1] + l[2];
                if s > 0.0 {
                    [l[0] / s, l[1] / s, l[2] / s]
                } else {
                    [1.0, 0.0, 0.0]
                }
            })
            .unwrap_or([1.0, 0.0, 0.0]);
        Some(UvHit {
            tri: t,
            bary,
            clamped: true,
        })
    }

    /// Closest point of triangle `t` to `p` (inside: `p` itself).
    fn closest_on(&self, t: u32, p: DVec2) -> DVec2 {
        let (a, b, c) = self.corners(t);
        if let Some(l) = barycentric(p, a, b, c) {
            if l[0] >= 0.0 && l[1] >= 0.0 && l[2] >= 0.0 {
                return p;
            }
        }
        let mut best = a;
        let mut bd = f64::INFINITY;
        for (u, v) in [(a, b), (b, c), (c, a)] {
            let q = u + (v - u) * seg_t(p, u, v);
            let d = (q - p).length_squared();
            if d < bd {
                bd = d;
                best = q;
            }
        }
        best
    }

    /// The 3D point of UV point `p`: barycentric interpolation of `pos3d` (per UV vertex) in the
    /// triangle found by [`UvIndex::locate`].
    pub fn lift(&self, p: DVec2, pos3d: impl Fn(u32) -> DVec3) -> Option<(DVec3, UvHit)> {
        let h = self.locate(p)?;
        let t = self.tris[h.tri as usize];
        let q = pos3d(t[0]) * h.bary[0] + pos3d(t[1]) * h.bary[1] + pos3d(t[2]) * h.bary[2];
        Some((q, h))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An n × n grid of unit squares split into triangles, with z = x + 2y lifted positions.
    fn grid(n: usize) -> (Vec<DVec2>, Vec<[u32; 3]>) {
        let mut uv = Vec::new();
        for j in 0..=n {
            for i in 0..=n {
                uv.push(DVec2::new(i as f64, j as f64));
            }
        }
        let id = |i: usize, j: usize| (j * (n + 1) + i) as u32;
        let mut t = Vec::new();
        for j in 0..n {
            for i in 0..n {
                t.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                t.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
            }
        }
        (uv, t)
    }

    #[test]
    fn points_inside_are_found_with_exact_barycentric_lift() {
        let (uv, t) = grid(20);
        let ix = UvIndex::build(&uv, &t, &UvIndexOptions::default());
        let pos = |k: u32| {
            let p = uv[k as usize];
            DVec3::new(p.x, p.y, p.x + 2.0 * p.y)
        };
        for p in [
            DVec2::new(0.3, 0.7),
            DVec2::new(19.99, 0.01),
            DVec2::new(7.5, 12.25),
            DVec2::new(20.0, 20.0),
        ] {
            let (q, h) = ix.lift(p, pos).unwrap();
            assert!(!h.clamped, "{p}");
            assert!((q - DVec3::new(p.x, p.y, p.x + 2.0 * p.y)).length() < 1e-12);
            let s: f64 = h.bary.iter().sum();
            assert!((s - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn points_outside_are_clamped_to_the_nearest_triangle() {
        let (uv, t) = grid(4);
        let ix = UvIndex::build(&uv, &t, &UvIndexOptions::default());
        let h = ix.locate(DVec2::new(-0.5, 2.25)).unwrap();
        assert!(h.clamped);
        let tt = t[h.tri as usize];
        let q = uv[tt[0] as usize] * h.bary[0]
            + uv[tt[1] as usize] * h.bary[1]
            + uv[tt[2] as usize] * h.bary[2];
        assert!((q - DVec2::new(0.0, 2.25)).length() < 1e-12, "{q}");
        let far = ix.locate(DVec2::new(100.0, 100.0)).unwrap();
        let tt = t[far.tri as usize];
        let q = uv[tt[0] as usize] * far.bary[0]
            + uv[tt[1] as usize] * far.bary[1]
            + uv[tt[2] as usize] * far.bary[2];
        assert!((q - DVec2::new(4.0, 4.0)).length() < 1e-12, "{q}");
    }

    #[test]
    fn empty_and_non_finite_inputs_are_none_not_panics() {
        let ix = UvIndex::build(&[], &[], &UvIndexOptions::default());
        assert!(ix.locate(DVec2::ZERO).is_none());
        let (uv, t) = grid(2);
        let ix = UvIndex::build(&uv, &t, &UvIndexOptions::default());
        assert!(ix.locate(DVec2::new(f64::NAN, 0.0)).is_none());
        let mut bad = uv.clone();
        bad[0] = DVec2::new(f64::NAN, 0.0);
        let ix = UvIndex::build(&bad, &t, &UvIndexOptions::default());
        assert!(ix.locate(DVec2::new(1.5, 1.5)).is_some());
    }

    #[test]
    fn a_sliver_heavy_mesh_still_finds_every_vertex() {
        // a fan of thin triangles around the origin
        let n = 200;
        let mut uv = vec![DVec2::ZERO];
        for k in 0..=n {
            let a = k as f64 / n as f64 * 0.5;
            uv.push(DVec2::new(a.cos(), a.sin()) * 10.0);
        }
        let t: Vec<[u32; 3]> = (0..n as u32).map(|k| [0, k + 1, k + 2]).collect();
        let ix = UvIndex::build(&uv, &t, &UvIndexOptions::default());
        for k in 1..=n {
            let p = (uv[k] + uv[k + 1] + uv[0]) / 3.0;
            let h = ix.locate(p).unwrap();
            assert!(!h.clamped);
            assert_eq!(h.tri as usize, k - 1);
        }
    }
}
