//! Behaviour tests of the flattening (issue 4) on generated faces: developable faces flatten
//! isometrically, doubly curved and awkward outlines flatten injectively, results do not depend on
//! the thread count, and degenerate input does not break anything.

use std::f64::consts::{PI, TAU};

use glam::DVec3;
use orphan_remesh::model::ShellKind;
use orphan_remesh::shapes::{self, LBracketOptions};
use orphan_remesh::systems::faces::FaceStatus;
use orphan_remesh::systems::flatten::{
    check_injective, flatten_all, flatten_face, FaceUv, FlattenOptions, Method,
};
use orphan_remesh::systems::partition::{partition, PartitionInput, PartitionOptions, Partitioned};
use orphan_remesh::view::{Face, NodeIdx, SurfaceView};

// ---------------------------------------------------------------------------------------------
// Generators

/// A triangle view from positions and CCW triangles (unused positions dropped).
fn view_of(pos: &[DVec3], tris: &[[u32; 3]]) -> SurfaceView {
    let mut remap = vec![u32::MAX; pos.len()];
    let mut v = SurfaceView::default();
    for t in tris {
        for &n in t {
            if remap[n as usize] == u32::MAX {
                remap[n as usize] = 0;
            }
        }
    }
    for (i, r) in remap.iter_mut().enumerate() {
        if *r == 0 {
            *r = v.positions.len() as u32;
            v.positions.push(pos[i]);
            v.node_labels.push(v.positions.len() as u64);
        }
    }
    for (e, t) in tris.iter().enumerate() {
        v.elems.push(Face {
            n: [
                NodeIdx(remap[t[0] as usize]),
                NodeIdx(remap[t[1] as usize]),
                NodeIdx(remap[t[2] as usize]),
                NodeIdx::INVALID,
            ],
        });
        v.elem_labels.push(e as u64 + 1);
        v.parts.push(1);
        v.kinds.push(ShellKind::Tria3);
    }
    v
}

/// An `nx × ny` grid of cells over (u, v) ∈ [0, 1]², cells kept by `keep(i, j)`, each split into two
/// CCW triangles, mapped to 3D by `map(u, v)`.
fn grid(
    nx: usize,
    ny: usize,
    keep: impl Fn(usize, usize) -> bool,
    map: impl Fn(f64, f64) -> DVec3,
) -> SurfaceView {
    let mut pos = Vec::new();
    for j in 0..=ny {
        for i in 0..=nx {
            pos.push(map(i as f64 / nx as f64, j as f64 / ny as f64));
        }
    }
    let id = |i: usize, j: usize| (j * (nx + 1) + i) as u32;
    let mut tris = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            if !keep(i, j) {
                continue;
            }
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            if (i + j) % 2 == 0 {
                tris.push([a, b, c]);
                tris.push([a, c, d]);
            } else {
                tris.push([a, b, d]);
                tris.push([b, c, d]);
            }
        }
    }
    view_of(&pos, &tris)
}

/// A disk of `n` rings (ring k has 6k vertices), mapped from polar (ρ ∈ [0, 1], φ) by `map`.
fn ring_disk(n: usize, map: impl Fn(f64, f64) -> DVec3) -> SurfaceView {
    let mut pos = vec![map(0.0, 0.0)];
    let mut start = vec![0u32];
    for k in 1..=n {
        start.push(pos.len() as u32);
        let m = 6 * k;
        for i in 0..m {
            pos.push(map(k as f64 / n as f64, TAU * i as f64 / m as f64));
        }
    }
    let mut tris = Vec::new();
    for k in 0..n {
        let (m, mm) = (if k == 0 { 1 } else { 6 * k }, 6 * (k + 1));
        let a = |i: usize| start[k] + (i % m) as u32;
        let b = |j: usize| start[k + 1] + (j % mm) as u32;
        let (mut i, mut j) = (0, 0);
        while i < m || j < mm {
            let next_a = TAU * (i + 1) as f64 / m as f64;
            let next_b = TAU * (j + 1) as f64 / mm as f64;
            if j < mm && (i == m || next_b <= next_a) {
                tris.push([a(i), b(j), b(j + 1)]);
                j += 1;
            } else {
                if m > 1 {
                    tris.push([a(i), b(j), a(i + 1)]);
                }
                i += 1;
            }
        }
    }
    view_of(&pos, &tris)
}

fn part(view: &SurfaceView) -> Partitioned {
    partition(&PartitionInput::whole(view), &PartitionOptions::default())
}

/// Partition `view`, expect one face, flatten it.
fn flatten_single(view: &SurfaceView) -> FaceUv {
    let p = part(view);
    assert_eq!(
        p.partition.faces.len(),
        1,
        "expected one face, got {}",
        p.partition.faces.len()
    );
    flatten_face(&view.positions, &p, 0, &FlattenOptions::default())
}

fn assert_isometric(name: &str, f: &FaceUv) {
    let r = &f.report;
    eprintln!("{name}: {r:?}");
    assert!(r.injective, "{name}: not injective: {r:?}");
    assert_eq!(check_injective(f).is_injective(), r.injective, "{name}");
    assert!(
        r.conformal.max - 1.0 <= 1e-3,
        "{name}: conformal {:?}",
        r.conformal
    );
    assert!(
        r.area.max - 1.0 <= 1e-3 && 1.0 - r.area.min <= 1e-3,
        "{name}: area {:?}",
        r.area
    );
    assert_eq!(r.worse_than_1_1, 0.0, "{name}");
}

fn assert_injective(name: &str, f: &FaceUv) {
    let r = &f.report;
    eprintln!(
        "{name}: facets {} loops {} method {:?} fallback {:?} iterations {} conformal max {:.4} mean {:.4} area min {:.4} max {:.4} mean {:.4} worse>1.1 {:.4} ({:.3} s)",
        r.facets,
        r.loops,
        r.method,
        r.fallback,
        r.iterations,
        r.conformal.max,
        r.conformal.mean,
        r.area.min,
        r.area.max,
        r.area.mean,
        r.worse_than_1_1,
        r.seconds
    );
    assert!(r.injective, "{name}: not injective: {r:?}");
    let c = check_injective(f);
    assert!(c.is_injective(), "{name}: {c:?}");
    assert_eq!(f.tris.len(), r.facets);
    assert_eq!(f.uv.len(), f.nodes.len());
    // UV area equals 3D area (global scale)
    let a_uv: f64 = f
        .tris
        .iter()
        .map(|t| {
            let (a, b, c) = (
                f.uv[t[0] as usize],
                f.uv[t[1] as usize],
                f.uv[t[2] as usize],
            );
            0.5 * (b - a).perp_dot(c - a)
        })
        .sum();
    assert!(a_uv > 0.0, "{name}: UV area {a_uv}");
}

fn uv_area(f: &FaceUv) -> f64 {
    f.tris
        .iter()
        .map(|t| {
            let (a, b, c) = (
                f.uv[t[0] as usize],
                f.uv[t[1] as usize],
                f.uv[t[2] as usize],
            );
            0.5 * (b - a).perp_dot(c - a)
        })
        .sum()
}

// ---------------------------------------------------------------------------------------------
// Developable faces

#[test]
fn a_plate_with_holes_flattens_isometrically() {
    let s = shapes::plate_with_holes(shapes::DEFAULT_H).unwrap();
    let f = flatten_single(&s.view);
    assert_eq!(f.report.loops, 4);
    assert_isometric("plate_with_holes", &f);
    // CAD area: plate − two circles − the slot (a 12 × 40 rectangle and two half circles of r 6);
    // the holes are polygons, so the mesh is slightly larger
    let a3: f64 = 200.0 * 100.0 - PI * 100.0 - PI * 225.0 - (12.0 * 40.0 + PI * 36.0);
    assert!(
        (uv_area(&f) - a3).abs() / a3 < 0.01,
        "{} vs {a3}",
        uv_area(&f)
    );
}

#[test]
fn a_half_cylinder_flattens_isometrically() {
    let (r, len) = (40.0, 120.0);
    let v = grid(
        36,
        24,
        |_, _| true,
        |u, w| {
            let th = PI * u;
            DVec3::new(r * th.cos(), r * th.sin(), len * w)
        },
    );
    let f = flatten_single(&v);
    assert_isometric("half_cylinder", &f);
    // the flat domain is the unrolled rectangle: π r × len (chords: a bit less)
    let a = uv_area(&f);
    assert!(a > 0.99 * PI * r * len && a < PI * r * len, "{a}");
}

#[test]
fn a_cone_piece_flattens_isometrically() {
    // a frustum piece of a cone with 30° half-angle, 120° around
    let half = 30f64.to_radians();
    let v = grid(
        30,
        16,
        |_, _| true,
        |u, w| {
            let s = 40.0 + 60.0 * w; // slant distance from the apex
            let th = 120f64.to_radians() * u;
            let rho = s * half.sin();
            DVec3::new(rho * th.cos(), rho * th.sin(), s * half.cos())
        },
    );
    let f = flatten_single(&v);
    assert_isometric("cone_piece", &f);
}

#[test]
fn a_bent_sheet_with_its_fillet_flattens_isometrically() {
    let s = shapes::l_bracket(LBracketOptions::default()).unwrap();
    let f = flatten_single(&s.view);
    assert_isometric("l_bracket_fillet", &f);
    // unrolled length: 100 + r·π/2 + 80 (mid-surface), width 60
    let a = uv_area(&f);
    let exact = (180.0 + 10.0 * PI / 2.0) * 60.0;
    assert!((a - exact).abs() / exact < 0.01, "{a} vs {exact}");
}

// ---------------------------------------------------------------------------------------------
// Doubly curved faces

#[test]
fn a_sphere_cap_of_60_degrees_flattens_injectively() {
    let (r, alpha) = (100.0, 60f64.to_radians());
    let v = ring_disk(20, |rho, phi| {
        let a = alpha * rho;
        r * DVec3::new(a.sin() * phi.cos(), a.sin() * phi.sin(), a.cos())
    });
    let f = flatten_single(&v);
    assert_injective("sphere_cap_60", &f);
    // a cap cannot be flattened without distortion, but ARAP keeps it moderate
    let r = &f.report;
    assert!(r.conformal.max > 1.001, "{r:?}");
    assert!(
        r.conformal.max < 1.5 && r.area.max < 1.5 && r.area.min > 0.6,
        "{r:?}"
    );
}

#[test]
fn a_saddle_flattens_injectively() {
    let (l, rr) = (60.0, 100.0);
    let v = grid(
        40,
        40,
        |_, _| true,
        |u, w| {
            let (x, y) = (l * (2.0 * u - 1.0), l * (2.0 * w - 1.0));
            DVec3::new(x, y, (x * x - y * y) / rr)
        },
    );
    let f = flatten_single(&v);
    assert_injective("saddle", &f);
    let r = &f.report;
    assert!(
        r.conformal.max < 1.5 && r.area.max < 1.5 && r.area.min > 0.6,
        "{r:?}"
    );
}

// ---------------------------------------------------------------------------------------------
// Outlines

#[test]
fn the_door_panel_face_with_five_loops_flattens_injectively() {
    let s = shapes::door_panel(shapes::DEFAULT_DOOR_H).unwrap();
    let p = part(&s.view);
    let fi = (0..p.partition.faces.len())
        .max_by_key(|&i| p.partition.faces[i].loops.len())
        .unwrap();
    assert_eq!(p.partition.faces[fi].loops.len(), 5);
    let f = flatten_face(&s.view.positions, &p, fi, &FlattenOptions::default());
    assert_eq!(f.report.loops, 5);
    assert_injective("door_panel.panel", &f);
    // the panel is a shallow paraboloid: nearly isometric
    assert!(f.report.conformal.max < 1.01, "{:?}", f.report);
    // every other face of the door flattens too
    for (i, g) in flatten_all(&s.view, &p, &FlattenOptions::default())
        .iter()
        .enumerate()
    {
        assert_injective(&format!("door_panel face {i}"), g);
    }
}

/// A gently doubly curved surface over (u, v) ∈ [0, 1]² (200 × 200 mm).
fn dome(u: f64, w: f64) -> DVec3 {
    let (x, y) = (200.0 * u, 200.0 * w);
    DVec3::new(
        x,
        y,
        2e-3 * ((x - 100.0).powi(2) + 0.5 * (y - 100.0).powi(2)),
    )
}

#[test]
fn an_l_shaped_plate_flattens_injectively() {
    let v = grid(40, 40, |i, j| i < 14 || j < 14, dome);
    let f = flatten_single(&v);
    assert_eq!(f.report.loops, 1);
    assert_injective("l_plate", &f);
}

#[test]
fn a_comb_flattens_injectively() {
    // a spine along the bottom and 6 teeth, each 3 cells wide, 3 apart, 30 cells long
    let v = grid(
        34,
        36,
        |i, j| j < 6 || (i % 6 >= 1 && i % 6 <= 3 && i < 34),
        dome,
    );
    let f = flatten_single(&v);
    assert_eq!(f.report.loops, 1);
    assert_injective("comb", &f);
}

#[test]
fn a_curved_plate_with_several_holes_flattens_injectively() {
    // 5 × 5 square holes of 3 × 3 cells, and one L-shaped hole
    let v = grid(
        48,
        40,
        |i, j| {
            let square = (i % 8 >= 3 && i % 8 <= 5) && (j % 8 >= 3 && j % 8 <= 5) && i < 40;
            let ell = ((41..=45).contains(&i) && (3..=20).contains(&j))
                || (i >= 41 && (3..=5).contains(&j));
            !(square || ell) || i >= 47
        },
        dome,
    );
    let f = flatten_single(&v);
    assert_eq!(f.report.loops, 1 + 25 + 1);
    assert_injective("holes", &f);
}

// ---------------------------------------------------------------------------------------------
// Determinism

#[test]
fn results_are_the_same_with_one_and_two_threads() {
    let s = shapes::door_panel(shapes::DEFAULT_DOOR_H).unwrap();
    let p = part(&s.view);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| flatten_all(&s.view, &p, &FlattenOptions::default()))
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a.len(), p.partition.faces.len());
    assert!(a.len() > 1);
    for (fa, fb) in a.iter().zip(&b) {
        let bits = |f: &FaceUv| -> Vec<u64> {
            f.uv.iter()
                .flat_map(|q| [q.x.to_bits(), q.y.to_bits()])
                .collect()
        };
        assert_eq!(bits(fa), bits(fb));
        assert_eq!(fa.nodes, fb.nodes);
        assert_eq!(fa.tris, fb.tris);
        let (mut ra, mut rb) = (fa.report.clone(), fb.report.clone());
        ra.seconds = 0.0;
        rb.seconds = 0.0;
        assert_eq!(
            serde_json::to_string(&ra).unwrap(),
            serde_json::to_string(&rb).unwrap()
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Degenerate input

#[test]
fn a_face_with_a_zero_area_facet_flattens_without_panic() {
    // a 6 × 6 grid; the diagonal of one cell gets a midpoint m, the cell's upper triangle is split
    // at m, and a zero-area sliver (a, c, m) closes the gap along the diagonal
    let n = 6;
    let mut pos = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            pos.push(DVec3::new(10.0 * i as f64, 10.0 * j as f64, 0.0));
        }
    }
    let id = |i: usize, j: usize| (j * (n + 1) + i) as u32;
    let mut tris = Vec::new();
    let (si, sj) = (2, 3);
    let m = pos.len() as u32;
    pos.push(DVec3::new(
        10.0 * si as f64 + 5.0,
        10.0 * sj as f64 + 5.0,
        0.0,
    ));
    for j in 0..n {
        for i in 0..n {
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            tris.push([a, b, c]);
            if (i, j) == (si, sj) {
                tris.push([a, m, d]);
                tris.push([m, c, d]);
                tris.push([a, c, m]); // zero area
            } else {
                tris.push([a, c, d]);
            }
        }
    }
    let v = view_of(&pos, &tris);
    let p = part(&v);
    assert_eq!(p.facets.report.zero_area.len(), 1);
    assert_eq!(p.partition.faces.len(), 1);
    let f = flatten_face(&v.positions, &p, 0, &FlattenOptions::default());
    eprintln!("zero-area: {:?}", f.report);
    assert_eq!(f.zero_area.len(), 1);
    assert_eq!(f.report.facets, 2 * n * n + 2);
    assert_eq!(check_injective(&f).is_injective(), f.report.injective);
    assert!(f.uv.iter().all(|q| q.is_finite()));
    // a flat face: the other facets keep their shape exactly
    assert!(f.report.injective, "{:?}", f.report);
    assert!(f.report.conformal.max < 1.0 + 1e-6, "{:?}", f.report);
}

#[test]
fn a_face_touching_itself_at_a_vertex_flattens_without_panic() {
    // cells around a missing cell (1, 1), with cell (0, 2) missing too: cells (0, 1) and (1, 2)
    // meet only at the node (1, 2), where the hole and the outer boundary touch. The partitioner
    // cuts such a face; here all facets are put into one face by hand so the flattening sees the
    // pinch.
    let keep = [(0, 1), (0, 0), (1, 0), (2, 0), (2, 1), (2, 2), (1, 2)];
    let v = grid(
        3,
        3,
        |i, j| keep.contains(&(i, j)),
        |u, w| DVec3::new(30.0 * u, 30.0 * w, 0.0),
    );
    let mut p = part(&v);
    let nf = p.facets.len();
    assert_eq!(nf, 14);
    let mut one = p.partition.faces[0].clone();
    one.facets = (0..nf as u32).collect();
    one.area = p.facets.area.iter().sum();
    one.loops.clear();
    one.status = FaceStatus::Disk;
    p.partition.faces = vec![one];
    p.partition.facet_face = vec![0; nf];
    p.partition.flip = vec![false; nf];
    let f = flatten_face(&v.positions, &p, 0, &FlattenOptions::default());
    eprintln!("pinched face: {:?}", f.report);
    // the pinch node is two local vertices
    let mut n = f.nodes.clone();
    n.sort_unstable();
    let before = n.len();
    n.dedup();
    assert_eq!(before, n.len() + 1, "one node appears twice");
    // split at the pinch, the pinched annulus is a disk: one loop through both copies
    assert_eq!(f.report.loops, 1);
    assert_eq!(f.report.components, 1);
    assert!(f.uv.iter().all(|q| q.is_finite()));
    assert_ne!(f.report.method, Method::None);
    // the check agrees with the report
    let c = check_injective(&f);
    assert_eq!(c.is_injective(), f.report.injective);
    // the isometric map puts both copies on one point, where the boundary touches itself; the
    // flip-free fallback opens the pinch instead, so the domain is injective
    assert!(f.report.injective, "{:?}", f.report);
    assert_eq!(c.inverted, 0, "{c:?}");
    let copies: Vec<usize> = (0..f.nodes.len())
        .filter(|&i| f.nodes.iter().filter(|&&m| m == f.nodes[i]).count() == 2)
        .collect();
    assert_eq!(copies.len(), 2);
    assert!((f.uv[copies[0]] - f.uv[copies[1]]).length() > 1e-3);
}

#[test]
fn an_out_of_range_face_is_reported_not_a_panic() {
    let s = shapes::plate_with_holes(shapes::DEFAULT_H).unwrap();
    let p = part(&s.view);
    let f = flatten_face(&s.view.positions, &p, 99, &FlattenOptions::default());
    assert!(!f.report.injective);
    assert_eq!(f.report.method, Method::None);
    assert!(f.report.fallback.as_deref().unwrap().contains("no face 99"));
    // positions of another view
    let f = flatten_face(&[DVec3::ZERO], &p, 0, &FlattenOptions::default());
    assert!(!f.report.injective);
    assert!(f.report.fallback.as_deref().unwrap().contains("positions"));
    // a non-finite position
    let mut pos = s.view.positions.clone();
    pos[7] = DVec3::new(f64::NAN, 0.0, 0.0);
    let f = flatten_face(&pos, &p, 0, &FlattenOptions::default());
    assert!(!f.report.injective);
    assert!(f.report.fallback.as_deref().unwrap().contains("non-finite"));
}

#[test]
fn without_arap_iterations_the_lscm_map_is_kept_and_arap_improves_on_it() {
    let v = grid(30, 30, |_, _| true, dome);
    let p = part(&v);
    let lscm_only = FlattenOptions {
        arap_iterations: 0,
        ..Default::default()
    };
    let l = flatten_face(&v.positions, &p, 0, &lscm_only);
    assert_eq!(l.report.method, Method::Lscm);
    assert_eq!(l.report.iterations, 0);
    assert!(l.report.injective);
    let a = flatten_face(&v.positions, &p, 0, &FlattenOptions::default());
    assert_eq!(a.report.method, Method::Arap);
    assert!(a.report.iterations > 0);
    // LSCM is nearly conformal but lets the area drift; ARAP trades a little angle for area
    eprintln!("lscm {:?}\narap {:?}", l.report, a.report);
    let spread = |f: &FaceUv| f.report.area.max / f.report.area.min;
    assert!(spread(&a) < spread(&l), "{} vs {}", spread(&a), spread(&l));
}

// ---------------------------------------------------------------------------------------------
// Size

#[test]
fn a_20k_facet_face_flattens_injectively_and_reports_its_time() {
    let v = grid(100, 100, |_, _| true, dome);
    let f = flatten_single(&v);
    assert_eq!(f.report.facets, 20_000);
    assert_injective("grid_20k", &f);
    eprintln!(
        "20k facets: {:.3} s (debug build), {:.2} µs/facet",
        f.report.seconds,
        f.report.seconds * 1e6 / 20_000.0
    );
}

// ---------------------------------------------------------------------------------------------
// Fallbacks

#[test]
fn a_ruffled_c_shape_whose_isometric_image_overlaps_itself_gets_an_injective_fallback() {
    // an annular sector (radius 20..40, 2π − 0.3 around) on the saddle z = r² cos 2θ / 40: the
    // circles are longer than 2πr, so unrolled the sector turns more than once and its two ends
    // overlap
    let gap = 0.3;
    let v = grid(
        80,
        8,
        |_, _| true,
        |u, w| {
            let (r, th) = (20.0 + 20.0 * w, (TAU - gap) * u);
            DVec3::new(r * th.cos(), r * th.sin(), r * r * (2.0 * th).cos() / 40.0)
        },
    );
    let f = flatten_single(&v);
    eprintln!("ruffled C: {:?}", f.report);
    assert!(f.report.fallback.is_some(), "{:?}", f.report);
    assert_ne!(f.report.method, Method::Arap);
    assert_injective("ruffled_c", &f);
}

#[test]
fn a_face_with_a_hole_that_cannot_be_flattened_is_reported_not_injective() {
    // the ruffled C of the test above, a little flatter (so the partitioner does not cut it as a
    // band), with a hole in it: no Tutte fallback (two loops); the overlap must be reported, not
    // hidden
    let gap = 0.3;
    let v = grid(
        80,
        8,
        |i, j| !((38..42).contains(&i) && (3..5).contains(&j)),
        |u, w| {
            let (r, th) = (20.0 + 20.0 * w, (TAU - gap) * u);
            DVec3::new(r * th.cos(), r * th.sin(), r * r * (2.0 * th).cos() / 60.0)
        },
    );
    let f = flatten_single(&v);
    eprintln!("ruffled C with a hole: {:?}", f.report);
    assert_eq!(f.report.loops, 2);
    assert!(!f.report.injective, "{:?}", f.report);
    let c = check_injective(&f);
    assert!(!c.is_injective());
    assert_eq!(c.boundary_overlaps, f.report.boundary_overlaps);
    assert_eq!(c.inverted, f.report.inverted);
    let why = f.report.fallback.as_deref().unwrap();
    assert!(
        why.contains("not a disk") && why.contains("cut the face"),
        "{why}"
    );
}

#[test]
fn a_closed_surface_put_into_one_face_is_reported_not_injective() {
    // the closed box's six faces merged by hand: no boundary, no flat image
    let s = shapes::closed_box(shapes::DEFAULT_H).unwrap();
    let mut p = part(&s.view);
    let nf = p.facets.len();
    let flip: Vec<bool> = (0..nf).map(|f| p.partition.flip[f]).collect();
    let mut one = p.partition.faces[0].clone();
    one.facets = (0..nf as u32).collect();
    one.loops.clear();
    one.status = FaceStatus::Uncut;
    p.partition.faces = vec![one];
    p.partition.facet_face = vec![0; nf];
    p.partition.flip = flip;
    let f = flatten_face(&s.view.positions, &p, 0, &FlattenOptions::default());
    eprintln!("closed: {:?}", f.report);
    assert_eq!(f.report.loops, 0);
    assert!(!f.report.injective);
    assert!(!check_injective(&f).is_injective());
    assert!(f.uv.iter().all(|q| q.is_finite()));
    assert!(f.report.fallback.as_deref().unwrap().contains("not a disk"));
}

#[test]
fn an_orientation_seam_splits_the_local_mesh_and_its_parts_are_laid_out_apart() {
    // a flat grid with one facet marked reversed: it shares no consistently oriented edge with
    // its neighbours, so it is a component of its own
    let v = grid(
        6,
        6,
        |_, _| true,
        |u, w| DVec3::new(60.0 * u, 60.0 * w, 0.0),
    );
    let mut p = part(&v);
    p.partition.flip[20] = !p.partition.flip[20];
    let f = flatten_face(&v.positions, &p, 0, &FlattenOptions::default());
    eprintln!("seam: {:?}", f.report);
    assert_eq!(f.report.components, 2);
    assert_eq!(f.nodes.len(), 49 + 3);
    assert!(f
        .report
        .fallback
        .as_deref()
        .unwrap()
        .contains("2 components"));
    assert!(f.report.injective, "{:?}", f.report);
    assert!(f.report.conformal.max < 1.0 + 1e-6);
}

#[test]
fn a_nearly_developable_face_keeps_its_settled_lscm_map_and_a_curved_one_runs_arap() {
    // a shallow cylinder (radius 2000 over a 200 x 200 panel) is developable: its LSCM map is
    // isometric up to the facets' chords, settled, and kept without an ARAP step
    let cyl = |u: f64, w: f64| {
        let (r, a) = (2000.0, 200.0 * u / 2000.0);
        DVec3::new(r * a.sin(), 200.0 * w, r * (1.0 - a.cos()))
    };
    let v = grid(30, 30, |_, _| true, cyl);
    let p = part(&v);
    assert_eq!(p.partition.faces.len(), 1);
    let f = flatten_face(&v.positions, &p, 0, &FlattenOptions::default());
    assert_eq!(f.report.method, Method::Arap);
    assert_eq!(f.report.iterations, 0, "{:?}", f.report);
    assert!(f.report.injective);
    // without the settled level ARAP iterates, and gains nothing that matters
    let never = FlattenOptions {
        settled: 0.0,
        ..Default::default()
    };
    let g = flatten_face(&v.positions, &p, 0, &never);
    assert!(g.report.iterations > 0, "{:?}", g.report);
    assert!(
        (f.report.area.max - g.report.area.max).abs() < 1e-4
            && (f.report.conformal.max - g.report.conformal.max).abs() < 1e-4,
        "{:?} {:?}",
        f.report,
        g.report
    );
    // the dome is doubly curved: not settled, ARAP runs and lowers the area distortion
    let v = grid(30, 30, |_, _| true, dome);
    let p = part(&v);
    let a = flatten_face(&v.positions, &p, 0, &FlattenOptions::default());
    assert!(a.report.iterations > 0, "{:?}", a.report);
}
