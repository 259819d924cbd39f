//! Flattening throughput (facets/s) on one large face (about 200k facets: a curved one-part
//! panel) and on many small faces (the same panel cut into 400 parts), and the inverse map
//! (points/s: UV point → facet → 3D point) on the large face.
//!
//! `cargo bench --bench flatten` (`ORPHAN_BENCH_FACETS=N` changes the size; default 200 000).

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use glam::DVec2;
use orphan_remesh::generate::{panel_assembly, PanelOptions};
use orphan_remesh::systems::flatten::{flatten_all, FlattenOptions};
use orphan_remesh::systems::partition::{partition, PartitionInput, PartitionOptions};
use orphan_remesh::uvmap::{UvIndex, UvIndexOptions};

fn facets_wanted() -> usize {
    std::env::var("ORPHAN_BENCH_FACETS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(200_000)
}

fn bench_flatten(c: &mut Criterion) {
    let fo = FlattenOptions::default();
    let mut g = c.benchmark_group("flatten");
    g.sample_size(10);
    for (name, parts) in [("one_large_face", 1u32), ("many_small_faces", 400)] {
        let view = panel_assembly(&PanelOptions {
            shells: facets_wanted() / 2,
            parts,
            tria_every: 0,
            ..Default::default()
        });
        let p = partition(&PartitionInput::whole(&view), &PartitionOptions::default());
        eprintln!(
            "{name}: {} facets in {} faces",
            p.facets.len(),
            p.partition.faces.len()
        );
        g.throughput(Throughput::Elements(p.facets.len() as u64));
        g.bench_function(name, |b| b.iter(|| black_box(flatten_all(&view, &p, &fo))));
        if parts == 1 {
            let faces = flatten_all(&view, &p, &fo);
            let f = faces.iter().max_by_key(|f| f.tris.len()).expect("a face");
            let ix = UvIndex::build(&f.uv, &f.tris, &UvIndexOptions::default());
            let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
            for q in &f.uv {
                lo = lo.min(*q);
                hi = hi.max(*q);
            }
            // the lift's workload: points inside the domain (random triangle, random barycentric),
            // plus 1% anywhere in the bounding box (some outside: clamped to the boundary)
            let n = 200_000usize;
            let mut s = 0x9E37_79B9_7F4A_7C15u64;
            let mut r = || {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 11) as f64 / (1u64 << 53) as f64
            };
            let pts: Vec<DVec2> = (0..n)
                .map(|i| {
                    if i % 100 == 0 {
                        return lo + (hi - lo) * DVec2::new(r(), r());
                    }
                    let t = f.tris[(r() * f.tris.len() as f64) as usize % f.tris.len()];
                    let (mut a, mut b) = (r(), r());
                    if a + b > 1.0 {
                        (a, b) = (1.0 - a, 1.0 - b);
                    }
                    f.uv[t[0] as usize] * (1.0 - a - b)
                        + f.uv[t[1] as usize] * a
                        + f.uv[t[2] as usize] * b
                })
                .collect();
            g.throughput(Throughput::Elements(n as u64));
            g.bench_function("inverse_map_build", |b| {
                b.iter(|| black_box(UvIndex::build(&f.uv, &f.tris, &UvIndexOptions::default())))
            });
            g.bench_function("inverse_map_points", |b| {
                b.iter(|| {
                    let mut acc = 0.0;
                    for q in &pts {
                        if let Some((x, _)) =
                            ix.lift(*q, |k| view.positions[f.nodes[k as usize].idx()])
                        {
                            acc += x.z;
                        }
                    }
                    black_box(acc)
                })
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench_flatten);
criterion_main!(benches);
