use orphan_remesh::systems::remesh::{remesh_faces, FaceOutcome, FacePoint};
#[test]
fn scratch() {
    let mut deck =
        orphan_remesh::io::read(std::path::Path::new("/work/shared/data/car6_crash.k")).unwrap();
    let defs = orphan_remesh::defs::MeshDefinitions {
        size: Some(129.0683),
        by_part: true,
        element: orphan_remesh::defs::ElementKind::Quad,
        ..Default::default()
    };
    let mut o = orphan_remesh::pipeline::options_from(&defs, 129.0683);
    for sp in [0usize, 4] {
        o.slide_passes = sp;
        let pr = orphan_remesh::systems::partition::run(&mut deck, &defs, &o.partition).unwrap();
        let mut p = pr.result.clone();
        let r = remesh_faces(&pr.input(), &mut p, &o);
        for f in [86usize, 73] {
            let FaceOutcome::Meshed(m) = &r.faces[f] else {
                panic!()
            };
            let q: Vec<f64> = m
                .quads
                .iter()
                .map(|t| orphan_remesh::quality::quad_scaled_jacobian(t.map(|k| m.pos[k as usize])))
                .collect();
            println!(
                "slide {sp} face {f} quads {} min {:.3} report {:?}",
                q.len(),
                q.iter().cloned().fold(9.0, f64::min),
                m.report.quad_scaled_jacobian
            );
            if sp == 4 {
                for (i, pt) in m.points.iter().enumerate() {
                    if let FacePoint::Boundary(b) = pt {
                        println!("face {f} {:?} {:.1?}", b, m.pos[i]);
                    }
                }
            }
            let vf = &p.partition.faces[f];
            for &l in &vf.loops {
                let lp = &p.partition.loops[l as usize];
                let _ = lp;
            }
        }
    }
}
