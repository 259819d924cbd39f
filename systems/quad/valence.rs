//! **Valence clean-up** of a recombined face (module docs of [`super`], step 9): the
//! topological clean-up of quad-mesh post-processing (Canann, Muthukrishnan and Phillips 1996,
//! "Topological improvement procedures for quadrilateral finite element meshes"; Verma and
//! Tautges 2015), two local operations that lower the number of irregular points, each taken
//! only when it pays in quality too.
//!
//! * **Diagonal collapse** of a quad `[a, b, c, d]` whose opposite new points `a` and `c`
//!   both have three elements (the "3-3 diamond" a matching leaves where fronts meet): `c`
//!   merges into `a` at their UV midpoint and the quad goes; `a` then has four elements and
//!   `b`, `d` one fewer each.
//! * **Edge rotation** of the side `u–v` shared by two quads: their hexagon is split on one of
//!   its two other diagonals instead, so `u` and `v` lose an element and the diagonal's ends
//!   gain one.
//!
//! The *valence energy* of a point is `(elements − ideal)²`, the ideal being 4 for a new
//! point and, for a fixed one, its interior angle in the face over 90° (rounded, at least 1):
//! an operation is tried only when it lowers the energy of the points it changes. It is
//! then applied to a copy of the elements around it, its points (new ones only) get
//! [`LOCAL_SMOOTHING`] passes of the isoparametric smoothing in those elements, and it is kept
//! only when every element there stays valid (convex in UV and upright on the surface), their
//! worst quality does not drop (or stays at least [`super::GOOD_QUALITY`]) and their mean
//! rises. Operations in one
//! pass touch disjoint neighbourhoods; [`CLEAN_PASSES`] passes at most. Index order throughout,
//! so the same face gives the same bytes.
//!
//! **Measured** (the shared decks at 1× and 0.5× their median edge, whole and by part, against
//! the recombination without it): every quad mean rose or stayed, quad-dominant by 0–0.004
//! (W1000 by part at 1×: 0.899 → 0.902, over the bar), all-quad by 0.003–0.006, no deck's
//! minimum lower, and 0.1–0.7 % fewer quads (the collapses). The face-level guard of
//! [`super`], step 9, holds at the recombination; the boundary sliding after it moves points
//! again, so a face's final worst quad can still differ (W1000 by part, face 0: 0.437 →
//! 0.428). Rotations are seldom kept: a rotated pair of quads is measured after only a local
//! smoothing of its six points, and most come out worse (smoothing the ring of points around
//! them too gave lower quad means on 13 of the 14 whole quad-dominant runs, the same on the
//! other); they add about 0.001 to the means. Cost: wheel at 0.5× (52 000 quads), the
//! recombination stage 2.30 → 2.68 s.

use glam::{DVec2, DVec3};
use rustc_hash::FxHashSet;
use smallvec::SmallVec;

use super::{drop_gone, el_ok, el_quality, equilateral_apex, stars, El, FaceMap, GOOD_QUALITY};

/// Passes of the valence clean-up over a face (each after the first visits the whole face
/// again with the elements the pass before left).
pub const CLEAN_PASSES: usize = 4;
/// Isoparametric smoothing passes over an operation's points, in its neighbourhood, before it
/// is measured.
pub const LOCAL_SMOOTHING: usize = 4;

/// What [`clean_valence`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct CleanCounts {
    /// Diagonal collapses kept.
    pub collapses: usize,
    /// Edge rotations kept.
    pub rotations: usize,
}

/// One candidate operation: the elements it replaces (indices into `els`), what replaces them,
/// and the point merged away (collapse).
struct Op {
    old: SmallVec<[u32; 2]>,
    new: SmallVec<[El; 2]>,
    merge: Option<(usize, usize)>,
}

fn angle_at(uv: &[DVec2], e: &El, v: usize) -> f64 {
    let n = e.nodes();
    let m = n.len();
    let Some(r) = (0..m).find(|&k| n[k] as usize == v) else {
        return 0.0;
    };
    let p = uv[v];
    let a = uv[n[(r + 1) % m] as usize] - p;
    let b = uv[n[(r + m - 1) % m] as usize] - p;
    a.perp_dot(b).atan2(a.dot(b)).abs()
}

/// The valence clean-up (module docs). `n_fixed` points never move and are never merged;
/// `locked` sides are never rotated; `keep[c] = false` for a point merged away.
#[allow(clippy::too_many_arguments)]
pub(super) fn clean_valence(
    els: &mut Vec<El>,
    uv: &mut [DVec2],
    pos: &mut [DVec3],
    n_fixed: usize,
    keep: &mut [bool],
    locked: &FxHashSet<(u32, u32)>,
    map: &FaceMap,
) -> CleanCounts {
    let mut counts = CleanCounts::default();
    let n = uv.len();
    for _ in 0..CLEAN_PASSES {
        let (off, star) = stars(els, n);
        let st = |v: usize| &star[off[v] as usize..off[v + 1] as usize];
        // ideal element count of every point (fixed ones by their angle in the face)
        let ideal: Vec<i32> = (0..n)
            .map(|v| {
                if v >= n_fixed {
                    4
                } else {
                    let a: f64 = st(v)
                        .iter()
                        .map(|&e| angle_at(uv, &els[e as usize], v))
                        .sum();
                    ((a / std::f64::consts::FRAC_PI_2).round() as i32).max(1)
                }
            })
            .collect();
        let val = |v: usize| st(v).len() as i32;
        let energy = |v: usize, d: i32| {
            let x = val(v) + d - ideal[v];
            x * x
        };
        let alive = keep.to_vec();
        let movable = |v: usize| v >= n_fixed && alive[v];
        let mut busy = vec![false; n];
        let mut gone = vec![false; els.len()];
        let mut added: Vec<El> = Vec::new();
        let before = counts;
        for ei in 0..els.len() {
            let El::Q(q) = els[ei] else { continue };
            if gone[ei] {
                continue;
            }
            if q.iter().any(|&k| busy[k as usize]) {
                continue;
            }
            let mut ops: SmallVec<[Op; 3]> = SmallVec::new();
            // diagonal collapse: opposite corners both new with three quads each
            for r in 0..2 {
                let (a, b, c, d) = (
                    q[r] as usize,
                    q[r + 1] as usize,
                    q[(r + 2) % 4] as usize,
                    q[(r + 3) % 4] as usize,
                );
                if !movable(a) || !movable(c) || val(a) != 3 || val(c) != 3 {
                    continue;
                }
                if st(a)
                    .iter()
                    .chain(st(c))
                    .any(|&e| !matches!(els[e as usize], El::Q(_)))
                {
                    continue;
                }
                let de = energy(a, 0) + energy(c, 0) + energy(b, 0) + energy(d, 0);
                let merged = {
                    let x = val(a) + val(c) - 2 - ideal[a];
                    x * x
                };
                if merged + energy(b, -1) + energy(d, -1) >= de {
                    continue;
                }
                // a and c share no neighbour but b and d
                let nb = |v: usize| -> SmallVec<[u32; 8]> {
                    let mut s: SmallVec<[u32; 8]> = SmallVec::new();
                    for &e in st(v) {
                        for &k in els[e as usize].nodes() {
                            if k as usize != v && !s.contains(&k) {
                                s.push(k);
                            }
                        }
                    }
                    s
                };
                let (na, nc) = (nb(a), nb(c));
                if na
                    .iter()
                    .any(|k| nc.contains(k) && *k as usize != b && *k as usize != d)
                {
                    continue;
                }
                let mut old: SmallVec<[u32; 2]> = SmallVec::new();
                old.push(ei as u32);
                ops.push(Op {
                    old,
                    new: SmallVec::new(),
                    merge: Some((c, a)),
                });
            }
            // edge rotations of the quad's sides shared with another quad (from the lower
            // element index, once per side)
            for k in 0..4 {
                let (u, v) = (q[k], q[(k + 1) % 4]);
                if locked.contains(&(u.min(v), u.max(v))) {
                    continue;
                }
                let Some(&other) = st(u as usize)
                    .iter()
                    .find(|&&e| e as usize != ei && els[e as usize].nodes().contains(&v))
                else {
                    continue;
                };
                if (other as usize) < ei || gone[other as usize] {
                    continue;
                }
                let El::Q(q2) = els[other as usize] else {
                    continue;
                };
                if q2.iter().any(|&k| busy[k as usize]) {
                    continue;
                }
                // q = u v a b (rotated), q2 = v u c d
                let (a, b) = (q[(k + 2) % 4], q[(k + 3) % 4]);
                let Some(r2) = (0..4).find(|&j| q2[j] == v && q2[(j + 1) % 4] == u) else {
                    continue;
                };
                let (c, d) = (q2[(r2 + 2) % 4], q2[(r2 + 3) % 4]);
                let h = [u, c, d, v, a, b];
                if h.iter().collect::<FxHashSet<_>>().len() != 6 {
                    continue;
                }
                let e0 = [u, v, a, b, c, d]
                    .iter()
                    .map(|&x| energy(x as usize, 0))
                    .sum::<i32>();
                for s in [1usize, 2] {
                    // diagonal h[s] – h[s + 3]
                    let (p, w) = (h[s] as usize, h[s + 3] as usize);
                    let de = |x: u32| -> i32 {
                        let x = x as usize;
                        if x == u as usize || x == v as usize {
                            -1
                        } else if x == p || x == w {
                            1
                        } else {
                            0
                        }
                    };
                    let e1 = [u, v, a, b, c, d]
                        .iter()
                        .map(|&x| energy(x as usize, de(x)))
                        .sum::<i32>();
                    if e1 >= e0 {
                        continue;
                    }
                    // the diagonal must not be a side already
                    if st(p)
                        .iter()
                        .any(|&e| els[e as usize].nodes().contains(&(w as u32)))
                    {
                        continue;
                    }
                    let qa = [h[s], h[s + 1], h[s + 2], h[s + 3]];
                    let qb = [h[s + 3], h[(s + 4) % 6], h[(s + 5) % 6], h[s]];
                    let mut old: SmallVec<[u32; 2]> = SmallVec::new();
                    old.push(ei as u32);
                    old.push(other);
                    let mut new: SmallVec<[El; 2]> = SmallVec::new();
                    new.push(El::Q(qa));
                    new.push(El::Q(qb));
                    ops.push(Op {
                        old,
                        new,
                        merge: None,
                    });
                }
            }
            for op in ops {
                if try_op(
                    &op, els, &st, uv, pos, n_fixed, keep, map, &mut busy, &mut gone, &mut added,
                ) {
                    if op.merge.is_some() {
                        counts.collapses += 1;
                    } else {
                        counts.rotations += 1;
                    }
                    break;
                }
            }
        }
        if counts == before {
            break;
        }
        drop_gone(els, &gone, added);
    }
    counts
}

/// Apply `op` to a copy of the elements around it, smooth its points there and measure; keep
/// it (mark its points busy, its old elements gone, add its new ones) when it pays.
#[allow(clippy::too_many_arguments)]
fn try_op<'s>(
    op: &Op,
    els: &[El],
    st: &impl Fn(usize) -> &'s [u32],
    uv: &mut [DVec2],
    pos: &mut [DVec3],
    n_fixed: usize,
    keep: &mut [bool],
    map: &FaceMap,
    busy: &mut [bool],
    gone: &mut [bool],
    added: &mut Vec<El>,
) -> bool {
    // the points of the old elements, and every element around them
    let mut pts: SmallVec<[usize; 8]> = SmallVec::new();
    for &e in &op.old {
        for &k in els[e as usize].nodes() {
            if !pts.contains(&(k as usize)) {
                pts.push(k as usize);
            }
        }
    }
    let mut region: SmallVec<[u32; 24]> = SmallVec::new();
    for &p in &pts {
        for &e in st(p) {
            if !region.contains(&e) {
                region.push(e);
            }
        }
    }
    if region.iter().any(|&e| gone[e as usize])
        || region
            .iter()
            .any(|&e| els[e as usize].nodes().iter().any(|&k| busy[k as usize]))
    {
        return false;
    }
    let measure = |local: &[El], pos: &[DVec3]| {
        local
            .iter()
            .map(|e| el_quality(pos, e, usize::MAX, DVec3::ZERO))
            .fold((f64::INFINITY, 0.0), |(lo, s), q| (lo.min(q), s + q))
    };
    let old_local: Vec<El> = region.iter().map(|&e| els[e as usize]).collect();
    let (lo0, sum0) = measure(&old_local, pos);
    let mean0 = sum0 / old_local.len() as f64;
    // the new local elements
    let mut local: Vec<El> = region
        .iter()
        .filter(|e| !op.old.contains(e))
        .map(|&e| els[e as usize])
        .collect();
    local.extend(op.new.iter().copied());
    let saved: SmallVec<[(usize, DVec2, DVec3); 8]> =
        pts.iter().map(|&p| (p, uv[p], pos[p])).collect();
    if let Some((c, a)) = op.merge {
        let rename = |k: u32| if k as usize == c { a as u32 } else { k };
        local = local
            .into_iter()
            .map(|e| match e {
                El::Q(q) => El::Q(q.map(rename)),
                El::T(t) => El::T(t.map(rename)),
            })
            .collect();
        let m = (uv[a] + uv[c]) * 0.5;
        let Some((x, h)) = map.lift(m) else {
            return false;
        };
        if h.clamped {
            return false;
        }
        uv[a] = m;
        pos[a] = x;
    }
    let restore = |uv: &mut [DVec2], pos: &mut [DVec3]| {
        for &(p, u, x) in &saved {
            uv[p] = u;
            pos[p] = x;
        }
    };
    let merged_away = op.merge.map(|(c, _)| c);
    let movers: SmallVec<[usize; 8]> = pts
        .iter()
        .copied()
        .filter(|&p| p >= n_fixed && keep[p] && Some(p) != merged_away)
        .collect();
    // local isoparametric smoothing of the op's points, in the local elements
    for _ in 0..LOCAL_SMOOTHING {
        for &v in &movers {
            let lst: SmallVec<[usize; 8]> = (0..local.len())
                .filter(|&i| local[i].nodes().contains(&(v as u32)))
                .collect();
            let mut target = DVec2::ZERO;
            for &i in &lst {
                let nodes = local[i].nodes();
                let m = nodes.len();
                let r = (0..m).find(|&k| nodes[k] as usize == v).unwrap_or(0);
                let next = uv[nodes[(r + 1) % m] as usize];
                let prev = uv[nodes[(r + m - 1) % m] as usize];
                target += match local[i] {
                    El::Q(_) => next + prev - uv[nodes[(r + 2) % 4] as usize],
                    El::T(_) => equilateral_apex(next, prev),
                };
            }
            target /= lst.len().max(1) as f64;
            let p0 = uv[v];
            for step in [1.0, 0.5, 0.25] {
                let cand = p0 + (target - p0) * step;
                if !cand.is_finite() {
                    break;
                }
                let Some((x, h)) = map.lift(cand) else {
                    continue;
                };
                if h.clamped {
                    continue;
                }
                let ok = lst.iter().all(|&i| {
                    let p2 = |k: u32| {
                        if k as usize == v {
                            cand
                        } else {
                            uv[k as usize]
                        }
                    };
                    let p3 = |k: u32| if k as usize == v { x } else { pos[k as usize] };
                    el_ok(local[i].nodes(), p2, p3, map)
                });
                if ok {
                    uv[v] = cand;
                    pos[v] = x;
                    break;
                }
            }
        }
    }
    let valid = local
        .iter()
        .all(|e| el_ok(e.nodes(), |k| uv[k as usize], |k| pos[k as usize], map));
    let (lo1, sum1) = measure(&local, pos);
    let mean1 = sum1 / local.len() as f64;
    if !valid || !(lo1 >= lo0 - 1e-12 || lo1 >= GOOD_QUALITY) || mean1 <= mean0 + 1e-9 {
        restore(uv, pos);
        return false;
    }
    for &e in &op.old {
        gone[e as usize] = true;
    }
    for &e in &region {
        if !op.old.contains(&e) {
            // renamed or not, the region's other elements are replaced by their local copies
            gone[e as usize] = true;
        }
    }
    added.extend(local);
    for e in &old_local {
        for &k in e.nodes() {
            busy[k as usize] = true;
        }
    }
    if let Some((c, _)) = op.merge {
        keep[c] = false;
    }
    true
}

#[cfg(test)]
mod tests {
    use super::super::{recombine, QuadOptions};
    use super::*;
    use crate::systems::mesh2d::{triangulate_for_quads, Domain2d, Mesh2dOptions};
    use crate::uvmap::UvIndex;

    fn up(_: u32) -> DVec3 {
        DVec3::Z
    }

    /// Interior points of `quads` (not in `n_fixed`) whose element count is not 4.
    fn irregular(quads: &[[u32; 4]], tris: &[[u32; 3]], n: usize, n_fixed: usize) -> usize {
        let mut val = vec![0usize; n];
        for q in quads {
            for &k in q {
                val[k as usize] += 1;
            }
        }
        for t in tris {
            for &k in t {
                val[k as usize] += 1;
            }
        }
        (n_fixed..n).filter(|&v| val[v] != 0 && val[v] != 4).count()
    }

    /// A 30 × 20 plate with three rectangular holes, its boundary spaced unevenly, meshed for
    /// quads at size 1 along a cross field that turns over the plate, so the fronts of the
    /// sides and of the holes meet in a jumble: the recombination with the clean-up has
    /// fewer irregular points, a higher quad mean and no lower worst quad than without.
    #[test]
    fn the_clean_up_lowers_irregular_points_and_raises_the_quad_mean() {
        let mut pts = Vec::new();
        let mut outer = Vec::new();
        let side = |pts: &mut Vec<DVec2>, lp: &mut Vec<u32>, a: DVec2, b: DVec2, n: usize| {
            for i in 0..n {
                let t = i as f64 / n as f64;
                let wobble = 0.3 * (t * n as f64 * 2.1).sin() / n as f64;
                lp.push(pts.len() as u32);
                pts.push(a.lerp(b, t + if i == 0 { 0.0 } else { wobble }));
            }
        };
        let c = [(0.0, 0.0), (30.0, 0.0), (30.0, 20.0), (0.0, 20.0)].map(|(x, y)| DVec2::new(x, y));
        for k in 0..4 {
            let n = if k % 2 == 0 { 30 } else { 20 };
            side(&mut pts, &mut outer, c[k], c[(k + 1) % 4], n);
        }
        let mut loops = vec![outer];
        for (x0, y0) in [(4.0, 4.0), (14.0, 11.0), (22.0, 4.0)] {
            let mut hole = Vec::new();
            let h = [(0.0, 0.0), (0.0, 4.0), (5.0, 4.0), (5.0, 0.0)]
                .map(|(x, y)| DVec2::new(x0 + x, y0 + y));
            for k in 0..4 {
                let n = if k % 2 == 0 { 4 } else { 5 };
                side(&mut pts, &mut hole, h[k], h[(k + 1) % 4], n);
            }
            loops.push(hole);
        }
        let n_fixed = pts.len();
        let d = Domain2d {
            points: pts,
            loops,
            ..Default::default()
        };
        let mo = Mesh2dOptions {
            smoothing_passes: 0,
            ..Default::default()
        };
        let m = triangulate_for_quads(
            &d,
            &|_| 1.0,
            &|q: DVec2| 0.4 * (q.x / 7.0).sin() + 0.2 * (q.y / 5.0).cos(),
            &mo,
        )
        .unwrap();
        let locked: FxHashSet<(u32, u32)> = d
            .loops
            .iter()
            .flat_map(|l| {
                (0..l.len()).map(move |k| {
                    let (a, b) = (l[k], l[(k + 1) % l.len()]);
                    (a.min(b), a.max(b))
                })
            })
            .collect();
        let ix = UvIndex::build(&m.points, &m.tris, &Default::default());
        let pts3: Vec<DVec3> = m.points.iter().map(|p| p.extend(0.0)).collect();
        let lift = |k: u32| pts3[k as usize];
        let map = FaceMap {
            ix: &ix,
            lift3: &lift,
            up: &up,
        };
        let run = |clean: bool| {
            let (mut uv, mut pos) = (m.points.clone(), pts3.clone());
            let o = QuadOptions {
                clean_valence: clean,
                ..Default::default()
            };
            let r = recombine(&m.tris, &mut uv, &mut pos, n_fixed, &locked, &map, &o);
            let (lo, mean) = super::super::quad_min_mean(&r.quads, &pos);
            let irr = irregular(&r.quads, &r.tris, uv.len(), n_fixed);
            (r, lo, mean, irr)
        };
        let (r0, lo0, mean0, irr0) = run(false);
        let (r1, lo1, mean1, irr1) = run(true);
        let ops = r1.report.collapses + r1.report.rotations;
        assert!(
            ops > 0,
            "no clean-up operation on the jumble: {:?}",
            r1.report
        );
        assert_eq!(r0.report.collapses + r0.report.rotations, 0);
        assert!(irr1 < irr0, "irregular points {irr0} -> {irr1}");
        assert!(mean1 > mean0, "quad mean {mean0:.4} -> {mean1:.4}");
        assert!(lo1 >= lo0, "worst quad {lo0:.4} -> {lo1:.4}");
        assert_eq!(
            r1.tris.len(),
            r0.tris.len(),
            "no triangle is made or removed"
        );
        // a collapse removes a quad and its merged point
        assert_eq!(r0.quads.len() - r1.quads.len(), r1.report.collapses);
        let gone = r0.keep.iter().filter(|k| **k).count() - r1.keep.iter().filter(|k| **k).count();
        assert_eq!(gone, r1.report.collapses);
        eprintln!(
            "clean-up: {} collapses, {} rotations; irregular {irr0} -> {irr1}, quad SJ {lo0:.3}/{mean0:.3} -> {lo1:.3}/{mean1:.3}",
            r1.report.collapses, r1.report.rotations
        );
    }
}
