//! Where the worst triangles of the 2D mesher come from, on the faces the pipeline hands it
//! (partition → flatten → discretize, as in `tests/pipeline_smoke.rs`): the real deck W1000 at
//! h = 8 and the ground-truth shapes at h = 4. Every triangle with a 2D scaled Jacobian below 0.5
//! is put in one cause class (acute input corner, three input points, boundary segment much
//! shorter or longer than the size, next to the boundary, interior); the table is printed
//! (`cargo test --test mesh2d_quality -- --nocapture`, with the debug phase timings;
//! `MESH2D_DEBUG=1` lists every bad triangle) and snapshotted, and the avoidable classes must be
//! empty.

mod common;

use glam::{DVec2, DVec3};
use orphan_remesh::quality::tri_scaled_jacobian;
use orphan_remesh::systems::discretize::{discretize_faces, DiscretizeOptions};
use orphan_remesh::systems::domains::flatten_patch;
use orphan_remesh::systems::flatten::FlattenOptions;
use orphan_remesh::systems::mesh2d::{triangulate_profiled, Domain2d, Mesh2d, Mesh2dOptions};
use orphan_remesh::systems::partition::{partition, PartitionInput, PartitionOptions};
use orphan_remesh::uvmap::{UvIndex, UvIndexOptions};
use orphan_remesh::view::SurfaceView;

/// Cause classes of a bad triangle, in the order they are tested.
const CAUSES: [&str; 6] = [
    "corner < 25.7 deg (unavoidable)",
    "corner 25.7-51.3 deg",
    "three input points (strip narrower than the size)",
    "segment length off size",
    "next to the boundary",
    "interior",
];

/// SJ of a planar triangle.
fn sj2(t: [DVec2; 3]) -> f64 {
    tri_scaled_jacobian(t.map(|q| q.extend(0.0)))
}

fn angle_at(t: [DVec2; 3], k: usize) -> f64 {
    let u = t[(k + 1) % 3] - t[k];
    let v = t[(k + 2) % 3] - t[k];
    (u.dot(v) / (u.length() * v.length()))
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

#[derive(Default)]
struct Tally {
    faces: usize,
    tris: usize,
    bad2d: [usize; 6],
    sj2_min: f64,
    sj2_sum: f64,
    sj3_min: f64,
    sj3_sum: f64,
    bad3d: usize,
    seconds: f64,
    phases: Vec<(&'static str, f64)>,
}

/// Classify the triangles of `m` with 2D SJ < 0.5 into `CAUSES`.
fn classify(d: &Domain2d, m: &Mesh2d, h: f64, out: &mut [usize; 6], verbose: bool) {
    let n0 = d.points.len();
    // interior angle at every input point: the sum of its triangles' angles
    let mut corner = vec![0.0f64; n0];
    for t in &m.tris {
        let p = t.map(|i| m.points[i as usize]);
        for k in 0..3 {
            if (t[k] as usize) < n0 {
                corner[t[k] as usize] += angle_at(p, k);
            }
        }
    }
    let mut segs = std::collections::HashSet::new();
    for l in &d.loops {
        for k in 0..l.len() {
            let (a, b) = (l[k], l[(k + 1) % l.len()]);
            segs.insert((a.min(b), a.max(b)));
        }
    }
    for c in &d.constraints {
        segs.insert((c[0].min(c[1]), c[0].max(c[1])));
    }
    for t in &m.tris {
        let p = t.map(|i| m.points[i as usize]);
        let s = sj2(p);
        if s >= 0.5 {
            continue;
        }
        let kmin = (0..3)
            .min_by(|&a, &b| angle_at(p, a).total_cmp(&angle_at(p, b)))
            .unwrap_or(0);
        let input = |k: usize| (t[k] as usize) < n0;
        let cause = if input(kmin) && corner[t[kmin] as usize] < 25.66 {
            0
        } else if input(kmin) && corner[t[kmin] as usize] < 51.3 {
            1
        } else if (0..3).all(input) {
            2
        } else if (0..3).any(|k| {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            segs.contains(&(a.min(b), a.max(b))) && {
                let r = p[k].distance(p[(k + 1) % 3]) / h;
                !(0.6..=1.5).contains(&r)
            }
        }) {
            3
        } else if (0..3).any(input) {
            4
        } else {
            5
        };
        if verbose {
            eprintln!(
                "  sj {s:.3} cause {:?} tri {t:?} at {:?} corner {:.1}",
                CAUSES[cause],
                p,
                if input(kmin) {
                    corner[t[kmin] as usize]
                } else {
                    f64::NAN
                }
            );
        }
        out[cause] += 1;
    }
}

fn run(view: &SurfaceView, h: f64, verbose: bool) -> Tally {
    let input = PartitionInput::whole(view);
    let po = PartitionOptions::default();
    let mut p = partition(&input, &po);
    let doms = flatten_patch(&input, &mut p, &po, &FlattenOptions::default());
    let disc = discretize_faces(
        &input,
        &p,
        &doms.faces,
        &|_| h,
        &DiscretizeOptions::default(),
    );
    let mut t = Tally {
        sj2_min: f64::INFINITY,
        sj3_min: f64::INFINITY,
        ..Default::default()
    };
    for (f, b) in disc.faces.iter().enumerate() {
        let b = b.as_ref().unwrap_or_else(|e| panic!("face {f}: {e}"));
        let d = Domain2d {
            points: b.points.clone(),
            loops: b.loops.clone(),
            constraints: b.constraints.clone(),
            hard_points: b.hard_points.clone(),
        };
        let t0 = std::time::Instant::now();
        let (m, prof) = triangulate_profiled(&d, &|_| h, &Mesh2dOptions::default());
        t.seconds += t0.elapsed().as_secs_f64();
        let m = m.unwrap_or_else(|e| panic!("face {f}: {e}"));
        for (k, (name, s)) in prof.phases().into_iter().enumerate() {
            if t.phases.len() <= k {
                t.phases.push((name, 0.0));
            }
            t.phases[k].1 += s;
        }
        if verbose {
            eprintln!("face {f}: {} tris", m.tris.len());
        }
        classify(&d, &m, h, &mut t.bad2d, verbose);
        let uv = &doms.faces[f];
        let ix = UvIndex::build(&uv.uv, &uv.tris, &UvIndexOptions::default());
        let pos3 = |k: u32| view.positions[uv.nodes[k as usize].idx()];
        let lifted: Vec<DVec3> = m
            .points
            .iter()
            .map(|q| ix.lift(*q, pos3).expect("lift").0)
            .collect();
        for tr in &m.tris {
            let s2 = sj2(tr.map(|i| m.points[i as usize]));
            let s3 = tri_scaled_jacobian(tr.map(|i| lifted[i as usize]));
            t.sj2_min = t.sj2_min.min(s2);
            t.sj2_sum += s2;
            t.sj3_min = t.sj3_min.min(s3);
            t.sj3_sum += s3;
            if s3 < 0.5 {
                t.bad3d += 1;
            }
        }
        t.tris += m.tris.len();
        t.faces += 1;
    }
    t
}

fn line(name: &str, t: &Tally) -> String {
    let n = t.tris.max(1) as f64;
    let mut s = format!(
        "{name}: {} faces, {} tris; 2D SJ min {:.3} mean {:.3}; 3D SJ min {:.3} mean {:.3}, {} < 0.5\n  2D SJ < 0.5 by cause:",
        t.faces,
        t.tris,
        t.sj2_min,
        t.sj2_sum / n,
        t.sj3_min,
        t.sj3_sum / n,
        t.bad3d
    );
    for (k, c) in CAUSES.iter().enumerate() {
        s += &format!(" {c} {},", t.bad2d[k]);
    }
    s + "\n"
}

fn timing(name: &str, t: &Tally) -> String {
    let mut s = format!(
        "{name}: mesher {:.3} s (debug), {:.2} us/tri;",
        t.seconds,
        1e6 * t.seconds / t.tris.max(1) as f64
    );
    for (p, x) in &t.phases {
        s += &format!(" {p} {x:.3}");
    }
    s + "\n"
}

#[test]
fn on_real_faces_only_acute_corners_and_narrow_strips_leave_triangles_below_half_scaled_jacobian() {
    let verbose = std::env::var_os("MESH2D_DEBUG").is_some();
    let (mut out, mut times) = (String::new(), String::new());
    let mut avoidable = 0;
    let mut shapes_min = f64::INFINITY;
    for s in orphan_remesh::shapes::all() {
        let t = run(&s.view, 4.0, verbose);
        let name = format!("{} h=4", s.name);
        out += &line(&name, &t);
        times += &timing(&name, &t);
        avoidable += t.bad2d[3..].iter().sum::<usize>();
        shapes_min = shapes_min.min(t.sj2_min);
    }
    let deck = orphan_remesh::io::read(&common::fixture("real/W1000BOstat.dat")).unwrap();
    let t = run(&SurfaceView::of_deck(&deck), 8.0, verbose);
    out += &line("W1000BOstat h=8", &t);
    times += &timing("W1000BOstat h=8", &t);
    avoidable += t.bad2d[3..].iter().sum::<usize>();
    eprintln!("{out}{times}");
    // the mesher can move and flip only around new points: every triangle below 0.5 must be one
    // the boundary fixes (acute input corner, or three input points across a narrow strip)
    assert_eq!(avoidable, 0, "avoidable bad triangles:\n{out}");
    assert!(
        shapes_min >= 0.6,
        "ground-truth shapes 2D SJ min {shapes_min}:\n{out}"
    );
    common::snapshot_settings().bind(|| insta::assert_snapshot!("mesh2d_quality", out));
}
