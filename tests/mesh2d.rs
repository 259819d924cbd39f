//! Behaviour tests of the 2D triangle mesher (issue 5, `systems::mesh2d`) on generated domains:
//! validity (every segment an edge, every input point a node, CCW, full coverage of the domain
//! area), quality targets at a matched boundary spacing, grading, coarse boundaries, errors,
//! determinism, and a debug timing for about 100k triangles.

mod common;

use std::f64::consts::TAU;

use glam::DVec2;
use orphan_remesh::systems::mesh2d::{
    triangulate, triangulate_profiled, Domain2d, Mesh2d, Mesh2dError, Mesh2dOptions,
};

// ---------------------------------------------------------------------------------------------
// Domain builders

/// Append a closed polyline through `corners`, each side split into pieces of about `h`
/// (`h(p)` evaluated at the side's start for a graded spacing); returns the loop.
fn poly(d: &mut Domain2d, corners: &[DVec2], h: &dyn Fn(DVec2) -> f64) -> Vec<u32> {
    let mut l = Vec::new();
    for k in 0..corners.len() {
        let a = corners[k];
        let b = corners[(k + 1) % corners.len()];
        for p in split(a, b, h) {
            l.push(d.points.len() as u32);
            d.points.push(p);
        }
    }
    d.loops.push(l.clone());
    l
}

/// Points from `a` (included) to `b` (excluded), spaced by about `h` (graded: the spacing follows
/// `h` along the side, normalised so the last piece ends at `b`).
fn split(a: DVec2, b: DVec2, h: &dyn Fn(DVec2) -> f64) -> Vec<DVec2> {
    let len = a.distance(b);
    // march in the size field, then normalise
    let mut ts = vec![0.0];
    let mut t = 0.0;
    while t < len {
        let p = a + (b - a) * (t / len);
        t += h(p);
        ts.push(t);
    }
    // choose the count whose spacing deviates least
    let n = ((ts.len() - 1) as f64 * len / t).round().max(1.0) as usize;
    let n = n.max(1);
    // graded positions: invert the cumulative "number of sizes" integral numerically
    let steps = 4096;
    let mut cum = vec![0.0; steps + 1];
    for i in 0..steps {
        let p = a + (b - a) * ((i as f64 + 0.5) / steps as f64);
        cum[i + 1] = cum[i] + len / steps as f64 / h(p);
    }
    let total = cum[steps];
    let mut out = Vec::with_capacity(n);
    let mut j = 0;
    for k in 0..n {
        let target = total * k as f64 / n as f64;
        while j < steps && cum[j + 1] < target {
            j += 1;
        }
        let f = if cum[j + 1] > cum[j] {
            (target - cum[j]) / (cum[j + 1] - cum[j])
        } else {
            0.0
        };
        let s = (j as f64 + f) / steps as f64;
        out.push(if k == 0 { a } else { a + (b - a) * s });
    }
    out
}

fn circle(d: &mut Domain2d, c: DVec2, r: f64, h: f64) -> Vec<u32> {
    let n = ((TAU * r / h).round() as usize).max(3);
    let mut l = Vec::new();
    for k in 0..n {
        let a = TAU * k as f64 / n as f64;
        l.push(d.points.len() as u32);
        d.points.push(c + r * DVec2::new(a.cos(), a.sin()));
    }
    d.loops.push(l.clone());
    l
}

fn v(x: f64, y: f64) -> DVec2 {
    DVec2::new(x, y)
}

fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Vec<DVec2> {
    vec![v(x0, y0), v(x1, y0), v(x1, y1), v(x0, y1)]
}

const H: f64 = 0.5;

fn square() -> Domain2d {
    let mut d = Domain2d::default();
    poly(&mut d, &rect(0.0, 0.0, 10.0, 10.0), &|_| H);
    d
}

fn square_two_holes() -> Domain2d {
    let mut d = square();
    circle(&mut d, v(3.0, 5.0), 1.5, H);
    // the second hole runs clockwise: orientation must not matter
    let mut l = circle(&mut d, v(7.0, 5.0), 1.5, H);
    l.reverse();
    *d.loops.last_mut().unwrap() = l;
    d
}

fn l_shape() -> Domain2d {
    let mut d = Domain2d::default();
    let c = vec![
        v(0.0, 0.0),
        v(10.0, 0.0),
        v(10.0, 5.0),
        v(5.0, 5.0),
        v(5.0, 10.0),
        v(0.0, 10.0),
    ];
    poly(&mut d, &c, &|_| H);
    d
}

fn comb() -> Domain2d {
    let mut d = Domain2d::default();
    // base 0..12 x 0..2, four teeth of width 1.5 and height 5 (at x 1.5, 4.5, 7.5, 10.5),
    // gaps of 1.5
    let mut c = vec![v(0.0, 0.0), v(12.0, 0.0), v(12.0, 7.0)];
    let xs = [12.0, 10.5, 9.0, 7.5, 6.0, 4.5, 3.0, 1.5];
    for (k, w) in xs.windows(2).enumerate() {
        if k % 2 == 0 {
            c.push(v(w[1], 7.0));
            c.push(v(w[1], 2.0));
        } else {
            c.push(v(w[1], 2.0));
            c.push(v(w[1], 7.0));
        }
    }
    c.push(v(0.0, 2.0));
    poly(&mut d, &c, &|_| H);
    d
}

fn annulus() -> Domain2d {
    let mut d = Domain2d::default();
    circle(&mut d, v(0.0, 0.0), 5.0, H);
    circle(&mut d, v(0.0, 0.0), 2.0, H);
    d
}

/// A square with an interior crease (a chain of constraint segments at spacing H) and 3 hard points.
fn crease_and_hard_points() -> Domain2d {
    let mut d = square();
    let a = d.points.len() as u32;
    for p in split(v(2.0, 5.0), v(8.0, 5.0), &|_| H) {
        d.points.push(p);
    }
    d.points.push(v(8.0, 5.0));
    let b = d.points.len() as u32;
    for i in a..b - 1 {
        d.constraints.push([i, i + 1]);
    }
    for p in [v(5.0, 2.0), v(5.0, 8.0), v(2.5, 7.5)] {
        d.hard_points.push(d.points.len() as u32);
        d.points.push(p);
    }
    d
}

// ---------------------------------------------------------------------------------------------
// Checks

fn orient(a: DVec2, b: DVec2, c: DVec2) -> f64 {
    let k = |p: DVec2| robust::Coord { x: p.x, y: p.y };
    robust::orient2d(k(a), k(b), k(c))
}

fn signed_area(p: &[DVec2], l: &[u32]) -> f64 {
    let mut s = 0.0;
    for k in 0..l.len() {
        let (a, b) = (p[l[k] as usize], p[l[(k + 1) % l.len()] as usize]);
        s += a.perp_dot(b);
    }
    0.5 * s
}

/// Domain area for one outer loop (the largest) and holes inside it.
fn domain_area(d: &Domain2d) -> f64 {
    let areas: Vec<f64> = d
        .loops
        .iter()
        .map(|l| signed_area(&d.points, l).abs())
        .collect();
    let outer = areas.iter().cloned().fold(0.0, f64::max);
    2.0 * outer - areas.iter().sum::<f64>()
}

/// The rules every mesh must satisfy, whatever its quality.
fn assert_valid(d: &Domain2d, m: &Mesh2d) {
    assert_eq!(
        &m.points[..d.points.len()],
        &d.points[..],
        "input points moved or renumbered"
    );
    let mut area = 0.0;
    let mut edges = std::collections::BTreeSet::new();
    let mut used = vec![false; m.points.len()];
    for t in &m.tris {
        let [a, b, c] = t.map(|i| m.points[i as usize]);
        assert!(
            orient(a, b, c) > 0.0,
            "triangle {t:?} is not strictly counter-clockwise"
        );
        area += 0.5 * (b - a).perp_dot(c - a);
        for k in 0..3 {
            edges.insert((t[k].min(t[(k + 1) % 3]), t[k].max(t[(k + 1) % 3])));
            used[t[k] as usize] = true;
        }
    }
    assert!(used.iter().all(|&u| u), "a point is in no triangle");
    let want = domain_area(d);
    assert!(
        (area - want).abs() <= 1e-9 * want,
        "triangles cover {area}, domain is {want}"
    );
    let mut segs: Vec<[u32; 2]> = d.constraints.clone();
    for l in &d.loops {
        for k in 0..l.len() {
            segs.push([l[k], l[(k + 1) % l.len()]]);
        }
    }
    for s in segs {
        assert!(
            edges.contains(&(s[0].min(s[1]), s[0].max(s[1]))),
            "segment {s:?} is not an edge (split or lost)"
        );
    }
}

fn assert_quality(name: &str, m: &Mesh2d) {
    let r = &m.report;
    eprintln!(
        "{name}: {} new pts, {} tris, sj min {:.3} mean {:.3}, min angle {:.1}, edge/size all {:.3} interior {:.3}",
        r.new_points, r.triangles, r.scaled_jacobian.min, r.scaled_jacobian.mean, r.min_angle_deg,
        r.edge_size.mean, r.interior_edge_size.mean
    );
    assert!(r.complete, "{name}: incomplete: {:?}", r.notes);
    assert!(
        r.scaled_jacobian.min >= 0.5,
        "{name}: scaled Jacobian min {}",
        r.scaled_jacobian.min
    );
    assert!(
        r.scaled_jacobian.mean >= 0.9,
        "{name}: scaled Jacobian mean {}",
        r.scaled_jacobian.mean
    );
    let e = r.interior_edge_size.mean;
    assert!(
        (0.9..=1.1).contains(&e),
        "{name}: interior edge/size mean {e}"
    );
}

fn r3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

fn summary(m: &Mesh2d) -> serde_json::Value {
    let r = &m.report;
    serde_json::json!({
        "input_points": r.input_points,
        "new_points": r.new_points,
        "triangles": r.triangles,
        "min_angle_deg": (r.min_angle_deg * 10.0).round() / 10.0,
        "sj_min": r3(r.scaled_jacobian.min),
        "sj_mean": r3(r.scaled_jacobian.mean),
        "edge_size_mean": r3(r.edge_size.mean),
        "interior_edge_size_mean": r3(r.interior_edge_size.mean),
        "complete": r.complete,
    })
}

fn mesh(d: &Domain2d) -> Mesh2d {
    match triangulate(d, &|_| H, &Mesh2dOptions::default()) {
        Ok(m) => m,
        Err(e) => panic!("mesher failed: {e}"),
    }
}

// ---------------------------------------------------------------------------------------------
// Targets

#[test]
fn matched_boundary_domains_reach_the_quality_and_size_targets() {
    let cases: Vec<(&str, Domain2d)> = vec![
        ("square", square()),
        ("square_two_holes", square_two_holes()),
        ("l_shape", l_shape()),
        ("comb", comb()),
        ("annulus", annulus()),
        ("crease_and_hard_points", crease_and_hard_points()),
    ];
    let mut snaps = serde_json::Map::new();
    for (name, d) in &cases {
        let m = mesh(d);
        assert_valid(d, &m);
        assert_quality(name, &m);
        snaps.insert(name.to_string(), summary(&m));
    }
    common::snapshot_settings()
        .bind(|| insta::assert_yaml_snapshot!("mesh2d_targets", serde_json::Value::Object(snaps)));
}

#[test]
fn hard_points_and_crease_constraints_become_nodes_and_unsplit_edges() {
    let d = crease_and_hard_points();
    let m = mesh(&d);
    assert_valid(&d, &m);
    for &h in &d.hard_points {
        assert!(
            m.tris.iter().any(|t| t.contains(&h)),
            "hard point {h} is not a node"
        );
    }
    // no new point on the crease line y = 5, 2 <= x <= 8
    for p in &m.points[d.points.len()..] {
        assert!(
            !(p.y == 5.0 && (2.0..=8.0).contains(&p.x)),
            "new point {p} on the crease"
        );
    }
}

#[test]
fn graded_size_field_gives_a_smooth_transition_without_angles_below_25_degrees() {
    let size = |p: DVec2| 1.0 + 3.0 * (p.x / 30.0).clamp(0.0, 1.0);
    let mut d = Domain2d::default();
    poly(&mut d, &rect(0.0, 0.0, 30.0, 10.0), &size);
    let m = triangulate(&d, &size, &Mesh2dOptions::default()).expect("graded mesh");
    assert_valid(&d, &m);
    let r = &m.report;
    eprintln!("graded: {:?}", r);
    assert!(r.min_angle_deg >= 25.0, "min angle {}", r.min_angle_deg);
    assert!(
        r.scaled_jacobian.mean >= 0.9,
        "sj mean {}",
        r.scaled_jacobian.mean
    );
    let e = r.interior_edge_size.mean;
    assert!((0.9..=1.1).contains(&e), "interior edge/size mean {e}");
    // smooth: the mean edge length per x band grows monotonically (within noise) from ~1 to ~4
    let mut band = [(0.0, 0usize); 6];
    for t in &m.tris {
        for k in 0..3 {
            let (a, b) = (m.points[t[k] as usize], m.points[t[(k + 1) % 3] as usize]);
            let i = (((a.x + b.x) * 0.5 / 5.0) as usize).min(5);
            band[i].0 += a.distance(b);
            band[i].1 += 1;
        }
    }
    let means: Vec<f64> = band.iter().map(|b| b.0 / b.1 as f64).collect();
    for w in means.windows(2) {
        assert!(
            w[1] > w[0] && w[1] < 1.6 * w[0],
            "edge length per band not graded smoothly: {means:?}"
        );
    }
    common::snapshot_settings().bind(|| insta::assert_yaml_snapshot!("mesh2d_graded", summary(&m)));
}

#[test]
fn coarse_boundary_four_times_the_size_still_gives_a_valid_mesh() {
    let mut d = Domain2d::default();
    poly(&mut d, &rect(0.0, 0.0, 10.0, 10.0), &|_| 4.0 * H);
    circle(&mut d, v(5.0, 5.0), 2.0, 4.0 * H);
    let m = triangulate(&d, &|_| H, &Mesh2dOptions::default()).expect("coarse mesh");
    assert_valid(&d, &m);
    let r = &m.report;
    eprintln!("coarse boundary: {:?}", r);
    assert!(r.complete);
    assert!(r.scaled_jacobian.min > 0.0);
    // the interior still follows the size field
    let e = r.interior_edge_size.mean;
    assert!((0.85..=1.15).contains(&e), "interior edge/size mean {e}");
    common::snapshot_settings().bind(|| insta::assert_yaml_snapshot!("mesh2d_coarse", summary(&m)));
}

#[test]
fn worst_first_improvement_raises_the_worst_triangle_of_a_coarse_boundary_and_keeps_validity() {
    let mut d = Domain2d::default();
    poly(&mut d, &rect(0.0, 0.0, 10.0, 10.0), &|_| 4.0 * H);
    circle(&mut d, v(5.0, 5.0), 2.0, 4.0 * H);
    let off = Mesh2dOptions {
        improve_rounds: 0,
        ..Mesh2dOptions::default()
    };
    let a = triangulate(&d, &|_| H, &off).expect("without improvement");
    let b = triangulate(&d, &|_| H, &Mesh2dOptions::default()).expect("with improvement");
    assert_valid(&d, &b);
    let (sa, sb) = (a.report.scaled_jacobian, b.report.scaled_jacobian);
    eprintln!(
        "improvement: sj min {:.3} -> {:.3}, mean {:.3} -> {:.3}",
        sa.min, sb.min, sa.mean, sb.mean
    );
    assert!(sb.min > sa.min, "worst triangle {} -> {}", sa.min, sb.min);
    assert!(sb.mean >= sa.mean, "mean {} -> {}", sa.mean, sb.mean);
    assert_eq!(a.points.len(), b.points.len(), "improvement adds no point");
    let bad = Mesh2dOptions {
        improve_below: 1.5,
        ..Mesh2dOptions::default()
    };
    assert!(matches!(
        triangulate(&d, &|_| H, &bad),
        Err(Mesh2dError::BadOption {
            name: "improve_below",
            ..
        })
    ));
}

#[test]
fn the_same_domain_gives_the_same_bytes_every_run_and_any_thread_count() {
    let d = square_two_holes();
    let a = mesh(&d);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let b = pool.install(|| mesh(&d));
    assert_eq!(a, b);
}

#[test]
fn the_point_budget_stops_early_with_a_valid_mesh_reported_incomplete() {
    let d = square();
    let o = Mesh2dOptions {
        max_new_points: 50,
        ..Mesh2dOptions::default()
    };
    let m = triangulate(&d, &|_| H, &o).expect("budget mesh");
    assert_valid(&d, &m);
    assert!(!m.report.complete);
    assert_eq!(m.report.new_points, 50);
    assert!(m.report.notes.iter().any(|n| n.contains("max_new_points")));
}

#[test]
fn islands_inside_holes_are_meshed_and_holes_are_not() {
    let mut d = square();
    circle(&mut d, v(5.0, 5.0), 3.0, H);
    circle(&mut d, v(5.0, 5.0), 1.0, H);
    let m = mesh(&d);
    // domain area: square - hole + island
    let want = 100.0 - signed_area(&d.points, &d.loops[1]).abs()
        + signed_area(&d.points, &d.loops[2]).abs();
    let area: f64 = m
        .tris
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| m.points[i as usize]);
            0.5 * (b - a).perp_dot(c - a)
        })
        .sum();
    assert!((area - want).abs() < 1e-9 * want, "area {area} want {want}");
    for t in &m.tris {
        let g = t.iter().map(|&i| m.points[i as usize]).sum::<DVec2>() / 3.0;
        let r = g.distance(v(5.0, 5.0));
        assert!(!(r > 1.05 && r < 2.9), "triangle {t:?} inside the hole");
    }
}

// ---------------------------------------------------------------------------------------------
// Errors

fn err(d: &Domain2d) -> Mesh2dError {
    match triangulate(d, &|_| H, &Mesh2dOptions::default()) {
        Ok(_) => panic!("expected an error"),
        Err(e) => e,
    }
}

#[test]
fn crossing_loops_are_refused_naming_both_segments() {
    let mut d = Domain2d::default();
    poly(&mut d, &rect(0.0, 0.0, 4.0, 4.0), &|_| 4.0);
    poly(&mut d, &rect(2.0, 1.0, 6.0, 3.0), &|_| 4.0);
    let e = err(&d);
    assert!(matches!(e, Mesh2dError::Crossing { .. }), "{e}");
    let msg = e.to_string();
    assert!(msg.contains("crosses") && msg.contains("fix"), "{msg}");
}

#[test]
fn a_self_intersecting_loop_is_refused() {
    let d = Domain2d {
        points: vec![v(0.0, 0.0), v(1.0, 1.0), v(1.0, 0.0), v(0.0, 1.0)],
        loops: vec![vec![0, 1, 2, 3]],
        ..Default::default()
    };
    match err(&d) {
        Mesh2dError::Crossing { a, b } => {
            let mut s = [a, b];
            s.sort();
            assert_eq!(s, [[0, 1], [2, 3]]);
        }
        e => panic!("wrong error {e}"),
    }
}

#[test]
fn a_constraint_crossing_the_boundary_is_refused() {
    let mut d = square();
    d.points.push(v(5.0, 5.0));
    d.points.push(v(12.0, 5.0));
    let n = d.points.len() as u32;
    d.constraints.push([n - 2, n - 1]);
    assert!(matches!(
        err(&d),
        Mesh2dError::Crossing { .. } | Mesh2dError::Outside { .. }
    ));
}

#[test]
fn a_hard_point_outside_the_domain_or_in_a_hole_is_refused() {
    for q in [v(11.0, 5.0), v(3.0, 5.0)] {
        let mut d = square_two_holes();
        d.hard_points.push(d.points.len() as u32);
        d.points.push(q);
        match err(&d) {
            Mesh2dError::Outside { point, .. } => assert_eq!(point as usize, d.points.len() - 1),
            e => panic!("wrong error {e}"),
        }
    }
}

#[test]
fn non_finite_duplicate_and_on_segment_points_are_refused() {
    let mut d = square();
    d.points[3].x = f64::NAN;
    assert!(matches!(err(&d), Mesh2dError::NonFinite { point: 3, .. }));
    let mut d = square();
    d.points.push(v(5.0, 5.0));
    d.points.push(v(5.0, 5.0));
    let n = d.points.len() as u32;
    assert!(matches!(err(&d), Mesh2dError::Duplicate { a, b, .. } if a == n - 2 && b == n - 1));
    let mut d = square();
    d.points.push(v(0.25, 0.0));
    assert!(matches!(err(&d), Mesh2dError::PointOnSegment { .. }));
}

#[test]
fn too_few_points_bad_indices_and_a_bad_size_field_are_refused() {
    let d = Domain2d {
        points: vec![v(0.0, 0.0), v(1.0, 0.0)],
        loops: vec![vec![0, 1]],
        ..Default::default()
    };
    assert!(matches!(err(&d), Mesh2dError::TooFew { .. }));
    let d = Domain2d {
        points: vec![v(0.0, 0.0), v(1.0, 0.0), v(0.0, 1.0)],
        ..Default::default()
    };
    assert!(matches!(err(&d), Mesh2dError::TooFew { .. }));
    let d = Domain2d {
        points: vec![v(0.0, 0.0), v(1.0, 0.0), v(0.0, 1.0)],
        loops: vec![vec![0, 1, 7]],
        ..Default::default()
    };
    assert!(matches!(err(&d), Mesh2dError::BadIndex { point: 7, .. }));
    let d = square();
    let e = triangulate(
        &d,
        &|p| if p.x > 5.0 { f64::NAN } else { H },
        &Mesh2dOptions::default(),
    );
    assert!(matches!(e, Err(Mesh2dError::BadSize { .. })), "{e:?}");
    let e = triangulate(&d, &|_| -1.0, &Mesh2dOptions::default());
    assert!(matches!(e, Err(Mesh2dError::BadSize { .. })), "{e:?}");
}

// ---------------------------------------------------------------------------------------------
// Timing (debug build): about 100k triangles

#[test]
fn a_domain_of_about_100k_triangles_meshes_validly_and_reports_its_debug_time() {
    // 100k equilateral triangles of side 1 cover about 43.3k: a square of side 208
    let mut d = Domain2d::default();
    poly(&mut d, &rect(0.0, 0.0, 208.0, 208.0), &|_| 1.0);
    let t0 = std::time::Instant::now();
    let (m, prof) = triangulate_profiled(&d, &|_| 1.0, &Mesh2dOptions::default());
    let m = m.expect("large mesh");
    let s = t0.elapsed().as_secs_f64();
    eprintln!(
        "100k: {} triangles in {s:.2} s (debug build, deps opt-level 2); phases {:?}",
        m.tris.len(),
        prof.phases()
    );
    assert!(
        m.tris.len() > 90_000 && m.tris.len() < 110_000,
        "{} triangles",
        m.tris.len()
    );
    assert_valid(&d, &m);
    assert!(m.report.scaled_jacobian.min >= 0.5 && m.report.scaled_jacobian.mean >= 0.9);
}

// ---------------------------------------------------------------------------------------------
// Robustness

fn unit(r: &mut common::Rng) -> f64 {
    (r.next() >> 11) as f64 / (1u64 << 53) as f64
}

#[test]
fn random_star_shaped_domains_with_holes_and_hard_points_always_mesh_validly() {
    let mut rng = common::Rng(0x9E37_79B9_7F4A_7C15);
    for case in 0..20u32 {
        let mut d = Domain2d::default();
        let n = 8 + (rng.next() % 40) as usize;
        let mut l = Vec::new();
        for k in 0..n {
            let a = TAU * (k as f64 + 0.3 * unit(&mut rng)) / n as f64;
            let r = 6.0 + 3.0 * unit(&mut rng);
            l.push(d.points.len() as u32);
            d.points.push(r * DVec2::new(a.cos(), a.sin()));
        }
        d.loops.push(l);
        if case.is_multiple_of(2) {
            circle(
                &mut d,
                v(0.0, 0.0),
                1.0 + 2.0 * unit(&mut rng),
                0.4 + unit(&mut rng),
            );
        }
        for _ in 0..(rng.next() % 4) {
            let a = TAU * unit(&mut rng);
            d.hard_points.push(d.points.len() as u32);
            d.points.push(4.5 * DVec2::new(a.cos(), a.sin()));
        }
        let h = 0.3 + unit(&mut rng);
        let m = match triangulate(
            &d,
            &|p| h * (1.0 + 0.05 * p.x.abs()),
            &Mesh2dOptions::default(),
        ) {
            Ok(m) => m,
            Err(e) => panic!("case {case}: {e}"),
        };
        assert_valid(&d, &m);
        assert!(m.report.scaled_jacobian.min > 0.0, "case {case}");
    }
}

#[test]
fn random_garbage_domains_give_an_error_or_a_valid_mesh_never_a_panic() {
    let mut rng = common::Rng(12345);
    for _ in 0..200 {
        let np = (rng.next() % 9) as usize;
        let mut d = Domain2d::default();
        for _ in 0..np {
            let q = v((rng.next() % 5) as f64, (rng.next() % 5) as f64);
            d.points.push(q);
        }
        for _ in 0..(rng.next() % 3) {
            let len = (rng.next() % 6) as usize;
            d.loops.push(
                (0..len)
                    .map(|_| (rng.next() % (np as u64 + 1)) as u32)
                    .collect(),
            );
        }
        if rng.next().is_multiple_of(3) {
            d.constraints
                .push([(rng.next() % 9) as u32, (rng.next() % 9) as u32]);
        }
        if let Ok(m) = triangulate(&d, &|_| 0.7, &Mesh2dOptions::default()) {
            assert_valid(&d, &m);
        }
    }
}

#[test]
fn reversing_every_loop_gives_the_same_mesh() {
    let d = square_two_holes();
    let mut r = d.clone();
    for l in &mut r.loops {
        l.reverse();
    }
    assert_eq!(mesh(&d), mesh(&r));
}

#[test]
fn a_large_face_comes_out_in_spatial_order_with_its_input_points_first() {
    // 10 × 10 at size 0.035: about 190 000 triangles, above SPATIAL_ORDER_FROM
    let h = 0.035;
    let mut d = Domain2d::default();
    poly(&mut d, &rect(0.0, 0.0, 10.0, 10.0), &|_| h);
    let m = triangulate(&d, &|_| h, &Mesh2dOptions::default()).unwrap();
    assert!(m.tris.len() >= orphan_remesh::systems::mesh2d::SPATIAL_ORDER_FROM);
    assert_valid(&d, &m);
    assert_eq!(&m.points[..d.points.len()], &d.points[..]);
    // consecutive triangles (and new points) are neighbours in the plane, not anywhere in it:
    // in insertion order the mean step is a few units, in Z-order a few sizes
    let c = |t: &[u32; 3]| t.iter().map(|&k| m.points[k as usize]).sum::<DVec2>() / 3.0;
    let steps: Vec<f64> = m
        .tris
        .windows(2)
        .map(|w| c(&w[0]).distance(c(&w[1])))
        .collect();
    let mean = steps.iter().sum::<f64>() / steps.len() as f64;
    assert!(
        mean < 3.0 * h,
        "mean step between consecutive triangles {mean}"
    );
    let new = &m.points[d.points.len()..];
    let mean_p = new.windows(2).map(|w| w[0].distance(w[1])).sum::<f64>() / (new.len() - 1) as f64;
    eprintln!(
        "{} triangles; mean step between consecutive triangles {mean:.4}, new points {mean_p:.4}",
        m.tris.len()
    );
    assert!(
        mean_p < 3.0 * h,
        "mean step between consecutive new points {mean_p}"
    );
}

// ---------------------------------------------------------------------------------------------
// Lattice seeding (a uniform size)

fn print_pair(frontal: &Mesh2d, seeded: &Mesh2d) {
    let (f, s) = (&frontal.report, &seeded.report);
    eprintln!(
        "frontal: {} pts, sj {:.4} / {:.4}; lattice: {} pts ({} lattice), sj {:.4} / {:.4}",
        f.new_points,
        f.scaled_jacobian.min,
        f.scaled_jacobian.mean,
        s.new_points,
        s.lattice_points,
        s.scaled_jacobian.min,
        s.scaled_jacobian.mean
    );
}

#[test]
fn a_uniform_size_seeds_the_interior_from_the_lattice_at_the_frontal_quality() {
    // 40 x 30 with two holes (one clockwise) at H: several thousand lattice points
    let mut d = Domain2d::default();
    poly(&mut d, &rect(0.0, 0.0, 40.0, 30.0), &|_| H);
    circle(&mut d, v(12.0, 15.0), 5.0, H);
    let mut l = circle(&mut d, v(28.0, 12.0), 4.0, H);
    l.reverse();
    *d.loops.last_mut().unwrap() = l;
    let frontal = mesh(&d);
    let o = Mesh2dOptions {
        lattice: Some(H),
        ..Default::default()
    };
    let seeded = triangulate(&d, &|_| H, &o).expect("lattice mesh");
    assert_valid(&d, &seeded);
    assert_quality("lattice", &seeded);
    let (f, s) = (&frontal.report, &seeded.report);
    print_pair(&frontal, &seeded);
    assert_eq!(f.lattice_points, 0);
    assert!(
        s.lattice_points > s.new_points / 2 && s.lattice_points < s.new_points,
        "{} lattice points of {} new",
        s.lattice_points,
        s.new_points
    );
    // the mean rises (0.980 -> 0.985 here: equilateral interior); the worst triangle, where the
    // band the front fills meets the lattice at an offset, may be lower than the frontal
    // mesh's (0.676 -> 0.627 here; in the remesh the 3D flips and moves come after, and the
    // 1M-shell deck's minimum rose, see LATTICE_CLEARANCE)
    assert!(
        s.scaled_jacobian.min >= 0.6 && s.scaled_jacobian.mean >= f.scaled_jacobian.mean,
        "lattice {:?} against frontal {:?}",
        s.scaled_jacobian,
        f.scaled_jacobian
    );
    // a domain too small for LATTICE_MIN_POINTS is meshed as without the option, bit for bit
    let small = square_two_holes();
    let (a, b) = (
        mesh(&small),
        triangulate(&small, &|_| H, &o).expect("small"),
    );
    assert_eq!(b.report.lattice_points, 0);
    assert_eq!((a.points, a.tris), (b.points, b.tris));
}

#[test]
fn a_graded_size_gets_the_lattice_only_where_it_has_reached_the_target() {
    // 40 x 30, the size growing from H/4 along the left side to H beyond x = 9: the lattice
    // covers the uniform part only, the front fills the grading
    let size = |p: DVec2| (0.25 * H + (0.75 * H) * (p.x / 9.0)).min(H);
    let mut d = Domain2d::default();
    poly(&mut d, &rect(0.0, 0.0, 40.0, 30.0), &size);
    let frontal = triangulate(&d, &size, &Mesh2dOptions::default()).expect("frontal");
    let o = Mesh2dOptions {
        lattice: Some(H),
        ..Default::default()
    };
    let seeded = triangulate(&d, &size, &o).expect("lattice mesh");
    assert_valid(&d, &seeded);
    let (f, s) = (&frontal.report, &seeded.report);
    print_pair(&frontal, &seeded);
    // the lattice fills most of the uniform part (x >= 9) and nothing of the grading: at most
    // the uniform part's area over a lattice point's (H times the row spacing)
    let row = H * 3f64.sqrt() / 2.0;
    let room = (40.0 - 9.0) * 30.0 / (H * row);
    assert!(
        s.lattice_points as f64 > 0.8 * room && s.lattice_points as f64 <= room,
        "{} lattice points, room for {room:.0} in the uniform part",
        s.lattice_points
    );
    assert!(
        s.scaled_jacobian.min >= 0.55 && s.scaled_jacobian.mean >= f.scaled_jacobian.mean - 0.005,
        "lattice {:?} against frontal {:?}",
        s.scaled_jacobian,
        f.scaled_jacobian
    );
}
