//! The remesh pieces fit together (issue 5, not yet a command): partition → flatten → discretize
//! → 2D mesh → lift through the inverse map, on a real deck and on the ground-truth parts. Each
//! face must come out as a valid triangle mesh on the original surface; the quality reached is
//! printed (the remesh command and its quality bars come with issue 5).

mod common;

use glam::DVec3;
use orphan_remesh::quality::tri_scaled_jacobian;
use orphan_remesh::systems::discretize::{discretize_faces, DiscretizeOptions};
use orphan_remesh::systems::domains::flatten_patch;
use orphan_remesh::systems::flatten::FlattenOptions;
use orphan_remesh::systems::mesh2d::{triangulate, Domain2d, Mesh2dOptions};
use orphan_remesh::systems::partition::{partition, PartitionInput, PartitionOptions};
use orphan_remesh::uvmap::{UvIndex, UvIndexOptions};
use orphan_remesh::view::SurfaceView;

/// Remesh every face of `view` at size `h` (each face must give a boundary and a 2D mesh).
fn remesh_faces(view: &SurfaceView, h: f64) -> Outcome {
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
    let (mut tris, mut sj_min, mut sj_sum, mut slivers) = (0usize, f64::INFINITY, 0.0, 0usize);
    for (f, b) in disc.faces.iter().enumerate() {
        let b = b.as_ref().unwrap_or_else(|e| panic!("face {f}: {e}"));
        let d = Domain2d {
            points: b.points.clone(),
            loops: b.loops.clone(),
            constraints: b.constraints.clone(),
            hard_points: b.hard_points.clone(),
        };
        // the flattening keeps areas, so the UV size is the 3D size
        let m = triangulate(&d, &|_| h, &Mesh2dOptions::default())
            .unwrap_or_else(|e| panic!("face {f}: {e}"));
        let uv = &doms.faces[f];
        let ix = UvIndex::build(&uv.uv, &uv.tris, &UvIndexOptions::default());
        let pos3 = |k: u32| view.positions[uv.nodes[k as usize].idx()];
        let lifted: Vec<DVec3> = m
            .points
            .iter()
            .map(|q| ix.lift(*q, pos3).expect("lift").0)
            .collect();
        for t in &m.tris {
            let s = tri_scaled_jacobian([
                lifted[t[0] as usize],
                lifted[t[1] as usize],
                lifted[t[2] as usize],
            ]);
            assert!(s.is_finite(), "face {f}: non-finite lifted triangle");
            if s <= 1e-6 {
                // a sliver that is degenerate once lifted (three nodes on one straight 3D line):
                // counted, and the snapshot says how many remain
                slivers += 1;
                if std::env::var_os("SMOKE_DEBUG").is_some() {
                    eprintln!(
                        "face {f}: sliver {t:?} uv {:?} (input points {}); notes {:?}",
                        t.map(|k| m.points[k as usize]),
                        d.points.len(),
                        m.report.notes
                    );
                }
                continue;
            }
            sj_min = sj_min.min(s);
            sj_sum += s;
        }
        tris += m.tris.len();
    }
    let good = (tris - slivers).max(1) as f64;
    Outcome {
        faces: disc.faces.len(),
        tris,
        slivers,
        sj_min,
        sj_mean: sj_sum / good,
    }
}

struct Outcome {
    faces: usize,
    tris: usize,
    slivers: usize,
    sj_min: f64,
    sj_mean: f64,
}

impl std::fmt::Display for Outcome {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(
            f,
            "{} faces, {} triangles, {} degenerate slivers, SJ of the others min {:.2} mean {:.2}",
            self.faces, self.tris, self.slivers, self.sj_min, self.sj_mean
        )
    }
}

#[test]
fn the_remesh_pieces_fit_together_on_the_ground_truth_parts_and_a_real_deck() {
    let mut out = String::new();
    for s in orphan_remesh::shapes::all() {
        let o = remesh_faces(&s.view, 4.0);
        assert!(o.tris > 0 && o.slivers * 100 < o.tris, "{}: {o}", s.name);
        out += &format!("{} at h = 4: {o}\n", s.name);
    }
    let deck = orphan_remesh::io::read(&common::fixture("real/W1000BOstat.dat")).unwrap();
    let o = remesh_faces(&SurfaceView::of_deck(&deck), 8.0);
    assert!(o.tris > 0 && o.slivers * 100 < o.tris, "W1000BOstat: {o}");
    out += &format!("W1000BOstat at h = 8: {o}\n");
    common::snapshot_settings().bind(|| insta::assert_snapshot!("pipeline_smoke", out));
}
