//! Pairs of points closer than a tolerance, for the seam and overlap rules (coincident nodes
//! of the input, coincident interior points of two faces).
//!
//! [`pairs_within`] sorts the points by a cell key (cells [`CELL_TOLERANCES`] tolerances wide,
//! so a point's tolerance box meets one cell, rarely two to eight) and looks each box's cells up
//! by binary search in the sorted keys. Sort and look-ups run in parallel, and the pairs come
//! out sorted, so the answer does not depend on the thread count. Unlike a sweep along x, a
//! flat panel at constant x costs no more than any other (a sweep compares all its nodes with
//! each other), and unlike a hash grid of tolerance-wide cells it needs no 27 look-ups a point.

use glam::DVec3;
use rayon::prelude::*;

/// Cell width in tolerances. Points closer than that share a cell; real meshes have nodes an
/// element apart, far more than 64 tolerances (1e-9 to 1e-8 of the diagonal), so a cell holds
/// one point, or the few that coincide.
pub const CELL_TOLERANCES: f64 = 64.0;

/// Points per parallel look-up task.
const CHUNK: usize = 1 << 14;

/// Every pair `(i, j)`, `i < j`, of `points` at distance `<= tol` (non-finite points are never
/// paired), sorted. `tol` is in model units; `tol = 0` pairs exact ties only.
pub fn pairs_within(points: &[DVec3], tol: f64) -> Vec<(u32, u32)> {
    let finite: Vec<u32> = (0..points.len() as u32)
        .filter(|&i| points[i as usize].is_finite())
        .collect();
    if finite.len() < 2 || tol.is_nan() || tol < 0.0 {
        return Vec::new();
    }
    let lo = finite.iter().fold(DVec3::splat(f64::INFINITY), |a, &i| {
        a.min(points[i as usize])
    });
    let hi = finite
        .iter()
        .fold(DVec3::splat(f64::NEG_INFINITY), |a, &i| {
            a.max(points[i as usize])
        });
    // tol = 0: exact ties share a cell of any width; a millionth of the extent keeps the
    // other points apart
    let width = if tol > 0.0 {
        CELL_TOLERANCES * tol
    } else {
        let w = (hi - lo).max_element() * 1e-6;
        if w > 0.0 && w.is_finite() {
            w
        } else {
            1.0
        }
    };
    let cell = |p: DVec3| -> [i64; 3] {
        let q = ((p - lo) / width).floor();
        [q.x as i64, q.y as i64, q.z as i64]
    };
    let mut keys: Vec<([i64; 3], u32)> = finite
        .par_iter()
        .map(|&i| (cell(points[i as usize]), i))
        .collect();
    keys.par_sort_unstable();
    let chunks: Vec<Vec<(u32, u32)>> = keys
        .par_chunks(CHUNK)
        .map(|chunk| {
            let mut out = Vec::new();
            for &(_, i) in chunk {
                let p = points[i as usize];
                let (a, b) = (cell(p - DVec3::splat(tol)), cell(p + DVec3::splat(tol)));
                for x in a[0]..=b[0] {
                    for y in a[1]..=b[1] {
                        for z in a[2]..=b[2] {
                            let c = [x, y, z];
                            let from = keys.partition_point(|k| k.0 < c);
                            for &(kc, j) in &keys[from..] {
                                if kc != c {
                                    break;
                                }
                                if j > i && (points[j as usize] - p).length() <= tol {
                                    out.push((i, j));
                                }
                            }
                        }
                    }
                }
            }
            out
        })
        .collect();
    let mut pairs: Vec<(u32, u32)> = chunks.into_iter().flatten().collect();
    pairs.par_sort_unstable();
    pairs
}

#[cfg(test)]
mod tests {
    use super::*;

    /// All pairs by brute force.
    fn brute(points: &[DVec3], tol: f64) -> Vec<(u32, u32)> {
        let mut out = Vec::new();
        for i in 0..points.len() {
            for j in i + 1..points.len() {
                let (p, q) = (points[i], points[j]);
                if p.is_finite() && q.is_finite() && (q - p).length() <= tol {
                    out.push((i as u32, j as u32));
                }
            }
        }
        out
    }

    #[test]
    fn pairs_match_brute_force_on_a_grid_with_near_and_exact_twins() {
        // a 30 x 30 grid at spacing 1 in the plane x = 5 (a sweep along x would compare all
        // of them), with twins at 0, 0.5 tol, 0.99 tol and 1.5 tol, and a NaN
        let tol = 1e-6;
        let mut pts: Vec<DVec3> = (0..900)
            .map(|k| DVec3::new(5.0, (k % 30) as f64, (k / 30) as f64))
            .collect();
        for (k, d) in [
            (0usize, 0.0),
            (31, 0.5),
            (400, 0.99),
            (899, 1.5),
            (77, -0.7),
        ] {
            let p = pts[k];
            pts.push(p + DVec3::new(0.0, d * tol, 0.0));
            pts.push(p + DVec3::new(d * tol * 0.6, 0.0, d * tol * 0.8));
        }
        pts.push(DVec3::NAN);
        let fast = pairs_within(&pts, tol);
        assert_eq!(fast, brute(&pts, tol));
        // the twins of 0, 31 and 77 pair with their node and with each other, those of 400
        // with their node only (1.4 tol apart), those of 899 with nothing
        assert_eq!(fast.len(), 3 * 3 + 2, "{fast:?}");
    }

    #[test]
    fn zero_tolerance_pairs_exact_ties_and_few_points_pair_nothing() {
        let p = DVec3::new(1.0, 2.0, 3.0);
        let pts = [p, p + DVec3::X * 1e-12, p, DVec3::new(-1.0, 0.0, 0.0)];
        assert_eq!(pairs_within(&pts, 0.0), vec![(0, 2)]);
        assert_eq!(pairs_within(&[p], 1.0), vec![]);
        assert_eq!(pairs_within(&[p, p], f64::NAN), vec![]);
        // every point on one spot
        assert_eq!(pairs_within(&[p, p, p], 0.0), vec![(0, 1), (0, 2), (1, 2)]);
    }
}
