//! Whole remesh pipeline throughput (output elements/s): read deck → patch + partition →
//! flatten → size field → discretize → 2D mesh → lift → smooth → assemble → stitch → quality, on
//! a generated curved multi-part panel assembly written as a Nastran deck.
//!
//! `cargo bench --bench remesh` (set `ORPHAN_BENCH_SHELLS` to change the size; default
//! 1 000 000 shells). Two functions: triangles (output elements/s) and quad-dominant
//! (`--element quad`, output quads/s); `cargo bench --bench remesh -- quad` runs only the second. The deck is read again before every sample (outside the timing), since a
//! remesh replaces its shells. The target size is the panel's element size (5 mm), so the output
//! has about as many elements as the input (triangles: about twice the quads' count).

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use orphan_remesh::defs::{ElementKind, MeshDefinitions};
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
    let mut g = c.benchmark_group("remesh");
    g.sample_size(10);
    for (name, element) in [
        ("whole_pipeline_output_elements", ElementKind::Tri),
        ("whole_pipeline_quad_output_quads", ElementKind::Quad),
    ] {
        if !c_filter_matches(name) {
            continue;
        }
        let defs = MeshDefinitions {
            size: Some(5.0),
            element,
            ..Default::default()
        };
        // one run to count the output (the throughput is of output elements, or of quads)
        let mut deck = io::read(&path).expect("read the panel");
        let r = pipeline::remesh(&mut deck, &defs, |_| {}).expect("remesh");
        let out = match element {
            ElementKind::Tri => (r.counts.new_triangles + r.counts.new_quads) as u64,
            _ => r.counts.new_quads as u64,
        };
        eprintln!(
            "remesh bench {name}: {} shells in, {} triangles + {} quads out; stages (s): {}",
            view.elems.len(),
            r.counts.new_triangles,
            r.counts.new_quads,
            r.stages
                .iter()
                .map(|s| format!("{} {:.3}", s.name, s.seconds))
                .collect::<Vec<_>>()
                .join(", ")
        );
        g.throughput(Throughput::Elements(out));
        g.bench_function(name, |b| {
            b.iter_batched(
                || io::read(&path).expect("read the panel"),
                |mut deck| pipeline::remesh(&mut deck, &defs, |_| {}).expect("remesh"),
                BatchSize::PerIteration,
            )
        });
    }
    g.finish();
}

/// Whether criterion's name filter (the first free argument after `--`) would run `name`, so
/// the untimed counting run is skipped for a function that is filtered out.
fn c_filter_matches(name: &str) -> bool {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    args.first().is_none_or(|f| name.contains(f.as_str()))
}

criterion_group!(benches, bench_remesh);
criterion_main!(benches);
