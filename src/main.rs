//! `orphan-remesh`: the command-line tool.
//!
//! Exit status: 0 success; 2 the input could not be read (the message names file, line, card and
//! field); 1 any other failure (writing, bad options); 3 `remesh` left some patch as it was (the
//! output deck is still written and valid; the report says which faces failed and why).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::{Parser, Subcommand};
use orphan_remesh::deck::Format;
use orphan_remesh::defs::MeshDefinitions;
use orphan_remesh::generate::{panel_assembly, PanelOptions};
use orphan_remesh::io::{self, CellData};
use orphan_remesh::systems::flatten::FlattenOptions;
use orphan_remesh::systems::{domains, partition};
use orphan_remesh::view::SurfaceView;
use orphan_remesh::{info, pipeline, quality};

#[derive(Parser)]
#[command(
    name = "orphan-remesh",
    version,
    about = "Read, inspect, judge and remesh orphan FE shell meshes"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
    /// Print the time of each stage (read, view, report, write) with elements/s to stderr.
    #[arg(long, global = true)]
    profile: bool,
}

/// Stage timings for `--profile`.
#[derive(Default)]
struct Profile {
    rows: Vec<(String, usize, f64)>,
}

impl Profile {
    fn time<T>(
        &mut self,
        stage: &'static str,
        elements: impl Fn(&T) -> usize,
        f: impl FnOnce() -> T,
    ) -> T {
        let t0 = Instant::now();
        let r = f();
        self.rows
            .push((stage.to_string(), elements(&r), t0.elapsed().as_secs_f64()));
        r
    }
    fn print(&self) {
        eprintln!(
            "{:<22} {:>10} {:>10} {:>14}",
            "stage", "elements", "seconds", "elements/s"
        );
        for (s, n, t) in &self.rows {
            let rate = if *t > 0.0 {
                *n as f64 / t
            } else {
                f64::INFINITY
            };
            eprintln!("{s:<22} {n:>10} {t:>10.4} {rate:>14.0}");
        }
    }
}

/// The patch and partition options shared by `partition` and `flatten`.
#[derive(clap::Args)]
struct PatchArgs {
    /// The shells to work on: all, pid:3,5, elements:100-250,300 or
    /// box:xmin,ymin,zmin,xmax,ymax,zmax (element centroid inside). Default: the definitions
    /// file's `patch`, else all.
    #[arg(long)]
    patch: Option<String>,
    /// Strong feature (dihedral) angle in degrees (default 40); the weak one is half of it
    /// unless the definitions file sets `weak_angle`.
    #[arg(long)]
    feature_angle: Option<f64>,
    /// Mesh definitions file (TOML): patch, feature_angle, weak_angle, clue_edges, by_part.
    /// Command-line options override it.
    #[arg(long)]
    defs: Option<PathBuf>,
    /// Freeze the edges between parts (remesh each part on its own).
    #[arg(long)]
    by_part: bool,
}

#[derive(Subcommand)]
enum Cmd {
    /// What a deck holds: nodes, shells by type and part, connectors and references, free and
    /// non-manifold edges, boundary loops, duplicate nodes, bounding box, edge lengths.
    Info {
        /// Input mesh or deck (.bdf/.nas/.dat, .k/.key, .inp, .stl, .obj, .off).
        file: PathBuf,
        /// Print the JSON report (schema `orphan-remesh.info/1`) instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Verdict quality metrics per element type and per part.
    Quality {
        /// Input mesh or deck.
        file: PathBuf,
        /// Print the JSON report (schema `orphan-remesh.quality/1`) instead of text.
        #[arg(long)]
        json: bool,
        /// Target element size H (model units) for the edge length / H statistics.
        #[arg(long)]
        size: Option<f64>,
    },
    /// Write a deck or mesh. The same format gives the input back byte for byte (INCLUDE files
    /// are written next to OUT); another format carries the shells and says what it did not carry.
    Convert {
        /// Input mesh or deck.
        input: PathBuf,
        /// Output file; its extension picks the format unless --format is given.
        #[arg(short, long)]
        output: PathBuf,
        /// Output format: nastran, lsdyna, abaqus, stl, obj, off, vtk, vtu.
        #[arg(long)]
        format: Option<String>,
    },
    /// Partition the patch into virtual faces (Face-on-Mesh): facets, feature edges by class,
    /// faces with their loops (outer first), frozen and hard nodes.
    Partition {
        /// Input mesh or deck.
        file: PathBuf,
        #[command(flatten)]
        sel: PatchArgs,
        /// Print the JSON report (schema `orphan-remesh.partition/1`) instead of text.
        #[arg(long)]
        json: bool,
        /// List each face's element labels (JSON `elements`).
        #[arg(long)]
        members: bool,
        /// Write a VTK picture: facets coloured by face, feature edges by class.
        #[arg(long)]
        vtk: Option<PathBuf>,
    },
    /// Flatten every virtual face of the patch to 2D (LSCM start, then ARAP; checked injective,
    /// fallbacks and recuts where a map folds): distortion per face, iterations, fallbacks, time.
    Flatten {
        /// Input mesh or deck.
        file: PathBuf,
        #[command(flatten)]
        sel: PatchArgs,
        /// Print the JSON report (schema `orphan-remesh.flatten/1`) instead of text.
        #[arg(long)]
        json: bool,
        /// Write the 2D layouts side by side as VTK, coloured by distortion.
        #[arg(long)]
        vtk: Option<PathBuf>,
    },
    /// Remesh the patch: flatten each virtual face, mesh it anew at the target size, lift the
    /// nodes back onto the original surface, smooth, and stitch the result into the deck (frozen
    /// and hard nodes keep their labels and coordinates). Writes the deck in the input's format,
    /// every untouched card byte for byte, and prints quality before and after.
    Remesh {
        /// Input mesh or deck.
        input: PathBuf,
        /// Output deck, written in the input's format (INCLUDE files next to it); a plain mesh
        /// input (STL, OBJ, OFF) is written in the format of this file's extension (stl, obj,
        /// off, vtk, vtu).
        #[arg(short, long)]
        output: PathBuf,
        /// Target element size (edge length, model units). Default: the definitions file's
        /// `size`, else `--size-factor` × the patch's median edge length.
        #[arg(long)]
        size: Option<f64>,
        /// Target size as a factor of the patch's median element edge length (default 1).
        #[arg(long, conflicts_with = "size")]
        size_factor: Option<f64>,
        /// Size growth per element layer from the frozen boundary spacing to the target size
        /// (> 1, default 1.25).
        #[arg(long)]
        transition: Option<f64>,
        /// Strips of a face narrower than this fraction of the target size, between two feature
        /// chains that nearly coincide, join a neighbour face first (0 to 0.5, 0: off, default
        /// 0.05); the report counts what was collapsed
        #[arg(long)]
        sliver_ratio: Option<f64>,
        /// Element type: tri, quad (quad-dominant: triangles recombined into quads, a triangle
        /// only where the matching leaves one) or quad-only (the triangles left joined by chords
        /// of split quads; an odd frozen boundary keeps one). Default tri.
        #[arg(long)]
        element: Option<orphan_remesh::defs::ElementKind>,
        #[command(flatten)]
        sel: PatchArgs,
        /// Write the report JSON (schema `orphan-remesh.remesh/1`) to this file.
        #[arg(long)]
        report: Option<PathBuf>,
        /// Print the report JSON instead of the text summary.
        #[arg(long)]
        json: bool,
        /// Write the remeshed deck's shells as VTK, with every element metric as cell data.
        #[arg(long)]
        vtk: Option<PathBuf>,
    },
    /// Write a generated curved panel assembly (quads + some triangles, several parts), for
    /// benchmarks and trials.
    Generate {
        /// Output file (its extension picks the format).
        #[arg(short, long)]
        output: PathBuf,
        /// Approximate number of shells.
        #[arg(long, default_value_t = 10_000)]
        shells: usize,
        /// Element size (mm).
        #[arg(long, default_value_t = 5.0)]
        size: f64,
        /// Number of parts.
        #[arg(long, default_value_t = 8)]
        parts: u32,
    },
}

fn parse_format(s: &str) -> Result<Format, String> {
    Ok(match s.to_ascii_lowercase().as_str() {
        "nastran" | "bdf" | "nas" => Format::Nastran,
        "lsdyna" | "ls-dyna" | "dyna" | "k" => Format::LsDyna,
        "abaqus" | "inp" => Format::Abaqus,
        "stl" => Format::Stl,
        "obj" => Format::Obj,
        "off" => Format::Off,
        "vtk" => Format::Vtk,
        "vtu" => Format::Vtu,
        o => {
            return Err(format!(
                "unknown format {o:?}: use nastran, lsdyna, abaqus, stl, obj, off, vtk or vtu"
            ))
        }
    })
}

fn read(path: &std::path::Path) -> Result<orphan_remesh::Deck, ExitCode> {
    match io::read(path) {
        Ok(d) => {
            for w in d.warnings().take(20) {
                eprintln!("{w}");
            }
            let n = d.warnings().count();
            if n > 20 {
                eprintln!("... and {} more warnings (see `info --json`)", n - 20);
            }
            Ok(d)
        }
        Err(e) => {
            eprintln!("error: {e}");
            Err(ExitCode::from(2))
        }
    }
}

/// Read the deck and run stages 1–4 on the patch the options and definitions ask for.
fn read_and_partition(
    file: &std::path::Path,
    sel: PatchArgs,
    prof: &mut Profile,
) -> Result<(partition::PartitionRun, partition::PartitionOptions), ExitCode> {
    let d = definitions(sel)?;
    let mut deck = timed_read(file, prof)?;
    let opts = partition::options_from(&d);
    let n = deck.shell_count();
    match prof.time("partition", |_| n, || partition::run(&mut deck, &d, &opts)) {
        Ok(r) => Ok((r, opts)),
        Err(e) => {
            eprintln!("error: {e}");
            Err(ExitCode::from(1))
        }
    }
}

/// Print a report as pretty JSON (`json`) or as the text `render` makes of it.
fn print_report<T: serde::Serialize>(json: bool, r: &T, render: impl FnOnce(&T) -> String) {
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(r).expect("reports serialize")
        );
    } else {
        print!("{}", render(r));
    }
}

/// Write `bytes` to `out`, saying so on stderr.
fn write_file(out: &std::path::Path, bytes: &[u8]) -> Result<(), ExitCode> {
    if let Err(e) = std::fs::write(out, bytes) {
        eprintln!("error: cannot write {}: {e}", out.display());
        return Err(ExitCode::from(1));
    }
    eprintln!("wrote {}", out.display());
    Ok(())
}

/// Mesh definitions from `--defs` (or the defaults), overridden by the command-line options.
fn definitions(a: PatchArgs) -> Result<MeshDefinitions, ExitCode> {
    let PatchArgs {
        patch,
        feature_angle,
        defs,
        by_part,
    } = a;
    let mut d = match defs {
        Some(p) => match MeshDefinitions::load(&p) {
            Ok(d) => d,
            Err(e) => {
                eprintln!("error: {e}");
                return Err(ExitCode::from(2));
            }
        },
        None => MeshDefinitions::default(),
    };
    if let Some(p) = patch {
        d.patch = p;
    }
    if let Some(a) = feature_angle {
        d.feature_angle = a;
    }
    d.by_part |= by_part;
    Ok(d)
}

fn run() -> Result<(), ExitCode> {
    let cli = Cli::parse();
    let mut prof = Profile::default();
    let result = run_cmd(cli.cmd, &mut prof);
    if cli.profile {
        prof.print();
    }
    result
}

fn timed_read(path: &std::path::Path, prof: &mut Profile) -> Result<orphan_remesh::Deck, ExitCode> {
    prof.time(
        "read",
        |d: &Result<orphan_remesh::Deck, ExitCode>| d.as_ref().map_or(0, |d| d.shell_count()),
        || read(path),
    )
}

fn run_cmd(cmd: Cmd, prof: &mut Profile) -> Result<(), ExitCode> {
    match cmd {
        Cmd::Info { file, json } => {
            let deck = timed_read(&file, prof)?;
            let n = deck.shell_count();
            let r = prof.time("info", |_| n, || info::info(&deck));
            print_report(json, &r, info::render_text);
        }
        Cmd::Quality { file, json, size } => {
            let deck = timed_read(&file, prof)?;
            let view = prof.time(
                "view",
                |v: &SurfaceView| v.elems.len(),
                || SurfaceView::of_deck(&deck),
            );
            let r = prof.time(
                "quality",
                |_| view.elems.len(),
                || quality::evaluate(&view, size),
            );
            print_report(json, &r, quality::render_text);
        }
        Cmd::Convert {
            input,
            output,
            format,
        } => {
            let target = match format.as_deref().map(parse_format).transpose() {
                Ok(f) => f,
                Err(m) => {
                    eprintln!("error: {m}");
                    return Err(ExitCode::from(1));
                }
            };
            let t0 = Instant::now();
            let deck = timed_read(&input, prof)?;
            let target = match target {
                Some(t) => t,
                None => match io::detect_format(&output) {
                    Ok(f) => f,
                    Err(e) => {
                        eprintln!("error: {e}");
                        return Err(ExitCode::from(1));
                    }
                },
            };
            let n = deck.shell_count();
            match prof.time(
                "write",
                |_| n,
                || {
                    io::write_with(&deck, &output, Some(target), |view| {
                        // VTK/VTU carry every element metric as cell data, for ParaView.
                        if matches!(target, Format::Vtk | Format::Vtu) {
                            quality::element_metrics(view).to_cell_data()
                        } else {
                            CellData::default()
                        }
                    })
                },
            ) {
                Ok(rep) => {
                    for f in &rep.files {
                        eprintln!("wrote {}", f.display());
                    }
                    for f in &rep.kept_external {
                        eprintln!(
                            "kept external include {} (unchanged, still referenced)",
                            f.display()
                        );
                    }
                    for n in &rep.not_carried {
                        eprintln!("not carried: {n}");
                    }
                    eprintln!("{} bytes in {:.3} s", rep.bytes, t0.elapsed().as_secs_f64());
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    return Err(ExitCode::from(1));
                }
            }
        }
        Cmd::Partition {
            file,
            sel,
            json,
            members,
            vtk,
        } => {
            let (run, _) = read_and_partition(&file, sel, prof)?;
            let view = &run.patch.view;
            let p = &run.result;
            let r = run.report(members);
            print_report(json, &r, partition::render_text);
            if let Some(out) = vtk {
                write_file(&out, &partition::to_vtk(view, p))?;
            }
        }
        Cmd::Flatten {
            file,
            sel,
            json,
            vtk,
        } => {
            let (mut run, popts) = read_and_partition(&file, sel, prof)?;
            let nf = run.result.facets.len();
            let mut result = std::mem::take(&mut run.result);
            let doms = prof.time(
                "flatten",
                |_| nf,
                || {
                    domains::flatten_patch(
                        &run.input(),
                        &mut result,
                        &popts,
                        &FlattenOptions::default(),
                    )
                },
            );
            let mut s = domains::summary(&result, &doms);
            s.patch = Some(run.patch.report.clone());
            print_report(json, &s, domains::render_text);
            if let Some(out) = vtk {
                write_file(
                    &out,
                    &domains::to_vtk_layout(&run.patch.view.positions, &doms),
                )?;
            }
            if s.totals.not_injective > 0 {
                eprintln!(
                    "warning: {} face(s) could not be flattened injectively (see the report)",
                    s.totals.not_injective
                );
            }
        }
        Cmd::Remesh {
            input,
            output,
            size,
            size_factor,
            transition,
            sliver_ratio,
            element,
            sel,
            report,
            json,
            vtk,
        } => {
            let mut d = definitions(sel)?;
            if let Some(s) = size {
                d.size = Some(s);
                d.size_factor = None;
            }
            if let Some(f) = size_factor {
                d.size_factor = Some(f);
                d.size = None;
            }
            if let Some(t) = transition {
                d.transition = t;
            }
            if let Some(r) = sliver_ratio {
                d.sliver_ratio = r;
            }
            if let Some(e) = element {
                d.element = e;
            }
            if let Err(e) = d.validate() {
                eprintln!("error: {e}");
                return Err(ExitCode::from(1));
            }
            let mut deck = timed_read(&input, prof)?;
            let n = deck.shell_count();
            let t0 = Instant::now();
            let r = match pipeline::remesh(&mut deck, &d, |_| {}) {
                Ok(r) => r,
                Err(e) => {
                    eprintln!("error: {e}");
                    return Err(ExitCode::from(1));
                }
            };
            for st in &r.stages {
                prof.rows
                    .push((format!("  {}", st.name), st.items, st.seconds));
            }
            prof.rows
                .push(("remesh".into(), n, t0.elapsed().as_secs_f64()));
            print_report(json, &r, pipeline::render_text);
            if let Some(out) = report {
                let text = serde_json::to_string_pretty(&r).expect("reports serialize");
                write_file(&out, text.as_bytes())?;
            }
            // a deck is written in its own format (its cards are kept byte for byte); a plain
            // mesh (STL, OBJ, OFF) in the format the output's extension names, so quads from an
            // STL input can be kept in an OBJ / OFF / VTK file
            let mesh_format = |f: Format| {
                matches!(
                    f,
                    Format::Stl | Format::Obj | Format::Off | Format::Vtk | Format::Vtu
                )
            };
            let format = match io::detect_format(&output) {
                Ok(f) if mesh_format(deck.format) && mesh_format(f) => f,
                _ => deck.format,
            };
            if format == Format::Stl && r.counts.new_quads > 0 {
                eprintln!(
                    "note: STL holds triangles only, so the {} new quads are written split in two; \
                     give -o with .obj, .off or .vtk to keep them",
                    r.counts.new_quads
                );
            }
            let n = deck.shell_count();
            match prof.time(
                "write",
                |_| n,
                || io::write_with(&deck, &output, Some(format), |_| CellData::default()),
            ) {
                Ok(rep) => {
                    for f in &rep.files {
                        eprintln!("wrote {}", f.display());
                    }
                    for n in &rep.not_carried {
                        eprintln!("not carried: {n}");
                    }
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    return Err(ExitCode::from(1));
                }
            }
            if let Some(out) = vtk {
                if let Err(e) = io::write_with(&deck, &out, Some(Format::Vtk), |view| {
                    quality::element_metrics(view).to_cell_data()
                }) {
                    eprintln!("error: {e}");
                    return Err(ExitCode::from(1));
                }
                eprintln!("wrote {}", out.display());
            }
            if r.result != "remeshed" {
                eprintln!(
                    "warning: {}: some patch was left as it was (see the faces not remeshed)",
                    r.result
                );
                return Err(ExitCode::from(3));
            }
        }
        Cmd::Generate {
            output,
            shells,
            size,
            parts,
        } => {
            let view = panel_assembly(&PanelOptions {
                shells,
                size,
                parts,
                ..Default::default()
            });
            let f = match io::detect_format(&output) {
                Ok(f) => f,
                Err(e) => {
                    eprintln!("error: {e}");
                    return Err(ExitCode::from(1));
                }
            };
            match io::export(&view, f, &output, &CellData::default()) {
                Ok(rep) => eprintln!(
                    "wrote {} ({} shells, {} bytes)",
                    output.display(),
                    view.elems.len(),
                    rep.bytes
                ),
                Err(e) => {
                    eprintln!("error: {e}");
                    return Err(ExitCode::from(1));
                }
            }
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(c) => c,
    }
}
