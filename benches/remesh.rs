//! Whole remesh pipeline throughput (output elements/s): read deck → patch + partition →
//! flatten → size field → discretize → 2D mesh → lift → smooth → assemble → stitch → quality, on
//! a generated curved multi-part panel assembly written as a Nastran deck.
//!
//! `cargo bench --bench remesh` (set `ORPHAN_BENCH_SHELLS` to change the size; default
//! 1 000 000 shells). The deck is read again before every sample (outside the timing), since a
//! remesh replaces its shells. The target size is the panel's element size (5 mm), so the output
//! has about as many elements as the input (triangles: about twice the quads' count).

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use orphan_remesh::defs::MeshDefinitions;
use orphan_remesh::generate::{panel_assembly, PanelOptions};
use orphan_remesh::io::{self, CellData};
use orphan_remesh::pipeline;

fn shells_wanted() -> usize {
    std::env::var("ORPHAN_BENCH_SHELLS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1_000_000)
}

fn bench_remesh(c: &mut Criterion) {
    let view = panel_assembly(&PanelOptions {
        shells: shells_wanted(),
        ..Default::default()
    });
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("panel.bdf");
    io::export(
        &view,
        orphan_remesh::deck::Format::Nastran,
        &path,
        &CellData::default(),
    )
    .expect("write the panel");
    let defs = MeshDefinitions {
        size: Some(5.0),
        ..Default::default()
    };
    // one run to count the output
    let mut deck = io::read(&path).expect("read the panel");
    let r = pipeline::remesh(&mut deck, &defs, |_| {}).expect("remesh");
    let out = (r.counts.new_triangles + r.counts.new_quads) as u64;
    eprintln!(
        "remesh bench: {} shells in, {out} elements out; stages (s): {}",
        view.elems.len(),
        r.stages
            .iter()
            .map(|s| format!("{} {:.3}", s.name, s.seconds))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let mut g = c.benchmark_group("remesh");
    g.sample_size(10);
    g.throughput(Throughput::Elements(out));
    g.bench_function("whole_pipeline_output_elements", |b| {
        b.iter_batched(
            || io::read(&path).expect("read the panel"),
            |mut deck| pipeline::remesh(&mut deck, &defs, |_| {}).expect("remesh"),
            BatchSize::PerIteration,
        )
    });
    g.finish();
}

criterion_group!(benches, bench_remesh);
criterion_main!(benches);
