//! Partitioner throughput (facets/s) on a generated assembly of about 1M facets: each stage
//! (patch selection in shells/s; facets, facet topology, feature edges, faces and the whole
//! partition in facets/s).
//!
//! `cargo bench --bench partition` (set `ORPHAN_BENCH_FACETS` to change the size; default
//! 1 000 000 facets, i.e. about 500 000 quads of the curved multi-part panel).

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use orphan_remesh::generate::{panel_assembly, PanelOptions};
use orphan_remesh::systems::faces::{NodeMarks, Partition};
use orphan_remesh::systems::facets::Facets;
use orphan_remesh::systems::features::{FacetMesh, FeatureInput, Features};
use orphan_remesh::systems::partition::{partition, PartitionInput, PartitionOptions};
use orphan_remesh::systems::patch::{self, PatchOptions, PatchSelection};

fn facets_wanted() -> usize {
    std::env::var("ORPHAN_BENCH_FACETS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1_000_000)
}

fn bench_partition(c: &mut Criterion) {
    let view = panel_assembly(&PanelOptions {
        shells: facets_wanted() / 2,
        ..Default::default()
    });
    let o = PartitionOptions::default();
    let facets = Facets::build(&view, &o.facets);
    let nf = facets.len() as u64;
    let mesh = FacetMesh::build(&facets, view.positions.len());
    let features = Features::build(&view, &facets, &mesh, &FeatureInput::default(), &o.features);

    let mut g = c.benchmark_group("partition");
    g.sample_size(10);
    g.throughput(Throughput::Elements(view.elems.len() as u64));
    // stage 1 on half the panel (a box): frozen edges where it meets the other half
    let half = PatchSelection::Box {
        min: glam::DVec3::splat(-1e9),
        max: glam::DVec3::new(
            view.positions.iter().map(|p| p.x).fold(0.0, f64::max) / 2.0,
            1e9,
            1e9,
        ),
    };
    g.bench_function("patch_half_shells", |b| {
        b.iter(|| {
            black_box(patch::select(&view, |_| false, &half, &PatchOptions::default()).unwrap())
        })
    });
    g.throughput(Throughput::Elements(nf));
    g.bench_function("facets", |b| {
        b.iter(|| black_box(Facets::build(&view, &o.facets)))
    });
    g.bench_function("facet_mesh", |b| {
        b.iter(|| black_box(FacetMesh::build(&facets, view.positions.len())))
    });
    g.bench_function("features", |b| {
        b.iter(|| {
            black_box(Features::build(
                &view,
                &facets,
                &mesh,
                &FeatureInput::default(),
                &o.features,
            ))
        })
    });
    g.bench_function("faces", |b| {
        b.iter(|| {
            let mut f = features.clone();
            black_box(Partition::build(
                &view,
                &facets,
                &mesh,
                &mut f,
                &NodeMarks::default(),
                &o.faces,
            ))
        })
    });
    g.bench_function("whole", |b| {
        b.iter(|| black_box(partition(&PartitionInput::whole(&view), &o)))
    });
    g.finish();
}

criterion_group!(benches, bench_partition);
criterion_main!(benches);
