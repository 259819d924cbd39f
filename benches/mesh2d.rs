//! 2D triangle mesher throughput (triangles/s): a square of side 208 at size 1 (about 100k
//! triangles, boundary spacing 1).
//!
//! `cargo bench --bench mesh2d`

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use glam::DVec2;
use orphan_remesh::systems::mesh2d::{triangulate, triangulate_profiled, Domain2d, Mesh2dOptions};

fn square(side: f64) -> Domain2d {
    let n = side as usize;
    let mut points = Vec::new();
    for k in 0..n {
        points.push(DVec2::new(k as f64, 0.0));
    }
    for k in 0..n {
        points.push(DVec2::new(side, k as f64));
    }
    for k in 0..n {
        points.push(DVec2::new(side - k as f64, side));
    }
    for k in 0..n {
        points.push(DVec2::new(0.0, side - k as f64));
    }
    let lp: Vec<u32> = (0..points.len() as u32).collect();
    Domain2d {
        points,
        loops: vec![lp],
        ..Default::default()
    }
}

fn bench_mesh2d(c: &mut Criterion) {
    let d = square(208.0);
    let o = Mesh2dOptions::default();
    // one profiled run first: the phase split (seconds) goes to stderr
    let (m, prof) = triangulate_profiled(&d, &|_| 1.0, &o);
    let m = m.expect("mesh");
    eprintln!("mesh2d phases (s): {:?}", prof.phases());
    let mut g = c.benchmark_group("mesh2d");
    g.sample_size(10);
    g.throughput(Throughput::Elements(m.tris.len() as u64));
    g.bench_function("square_100k_triangles", |b| {
        b.iter(|| black_box(triangulate(&d, &|_| 1.0, &o).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, bench_mesh2d);
criterion_main!(benches);
