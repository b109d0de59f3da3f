//! `hmmarl vessel ...` subcommands: generate, heldout, stats, augment, import, fuse, mesh, plot.
//!
//! Thin wrappers over `vessel_tree`'s tools; every error becomes one line naming the file.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Subcommand;
use vessel_tree::generator::{self, GeneratorParams, PRESETS, heldout};
use vessel_tree::slicer::{self, CenterlineSet};
use vessel_tree::stats::{self, MeanSd, TreeStats};
use vessel_tree::{ArchType, Branch, VesselTree, augment, fuse, mesh, plot};

/// Arguments of `hmmarl vessel`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Generate a vasculature (from a seed, or one of the shipped presets).
    Generate {
        /// A shipped preset (patient-01 ... patient-10, phantom); fixes all other parameters.
        #[arg(long, conflicts_with_all = ["seed", "arch_type", "bovine", "all_presets"])]
        preset: Option<String>,
        /// Write every preset as DIR/<name>.json (regenerates assets/vessels).
        #[arg(long, value_name = "DIR", conflicts_with_all = ["seed", "output"])]
        all_presets: Option<PathBuf>,
        /// Generator seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Arch type: 1, 2, 3 (or type-i, type-ii, type-iii).
        #[arg(long, default_value = "1")]
        arch_type: String,
        /// Bovine variant (LCCA from the BCT).
        #[arg(long)]
        bovine: bool,
        /// Target right tortuosity (default: drawn from the study's 1.19 +- 0.07).
        #[arg(long)]
        right_tortuosity: Option<f64>,
        /// Target left tortuosity (default: drawn from the study's 1.14 +- 0.05).
        #[arg(long)]
        left_tortuosity: Option<f64>,
        /// Name stored in the file (default: the output file stem).
        #[arg(long)]
        name: Option<String>,
        /// Output file.
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
    /// Write the held-out evaluation set (generated from the reserved seeds 90000-99999 and
    /// augmented variants of the ten patients) as DIR/<name>.json plus DIR/manifest.json;
    /// regenerates assets/vessels/heldout (assets/vessels/README.md, "Held-out set").
    Heldout {
        /// Output directory.
        #[arg(short, long, default_value = "assets/vessels/heldout")]
        output: PathBuf,
    },
    /// Statistics of one or more anatomies (table, or JSON with --json).
    Stats {
        /// Vessel tree files.
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Machine-readable output: one object per file plus a summary.
        #[arg(long)]
        json: bool,
    },
    /// Random rotation (+-10 deg per axis) and height/width scaling (0.7-1.3), seeded.
    Augment {
        /// Input tree.
        file: PathBuf,
        /// Seed of the augmentation.
        #[arg(long)]
        seed: u64,
        /// Name of the result (default: <input name>-aug<seed>).
        #[arg(long)]
        name: Option<String>,
        /// Output file.
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Import 3D Slicer VMTK centerline curves (.mrk.json). Each argument is FILE or NAME=FILE;
    /// the first curve is the root. A full vasculature (standard names) is written as a vessel
    /// tree, anything else as a centerline set for `fuse`.
    Import {
        /// Markups files, optionally prefixed with the branch name (`rcca=rcca.mrk.json`).
        #[arg(required = true)]
        curves: Vec<String>,
        /// Write a centerline set even if the curves make a full tree.
        #[arg(long)]
        centerlines: bool,
        /// Name of the result (default: the output file stem).
        #[arg(long)]
        name: Option<String>,
        /// Output file.
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Fuse a neck scan (arch to ICAs) with a body scan (femorals to descending aorta).
    Fuse {
        /// Neck scan: centerline set or vessel tree.
        #[arg(long)]
        neck: PathBuf,
        /// Body scan: centerline set or vessel tree.
        #[arg(long)]
        body: PathBuf,
        /// Name of the result (default: the output file stem).
        #[arg(long)]
        name: Option<String>,
        /// Output vessel tree.
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Watertight lumen surface (.stl binary or .obj).
    Mesh {
        /// Input tree.
        file: PathBuf,
        /// Output .stl or .obj.
        #[arg(short, long)]
        output: PathBuf,
        /// Voxel size of the signed-distance grid, mm.
        #[arg(long, default_value_t = 1.0)]
        voxel_mm: f64,
    },
    /// PNG picture of the tree projected on a plane, with region labels.
    Plot {
        /// Input tree.
        file: PathBuf,
        /// Output .png.
        #[arg(short, long)]
        output: PathBuf,
        /// frontal, sagittal or axial.
        #[arg(long, default_value = "frontal")]
        plane: String,
        /// Scale, pixels per mm.
        #[arg(long, default_value_t = 1.5)]
        pixels_per_mm: f64,
    },
}

/// Runs `hmmarl vessel`.
pub fn run(args: Args) -> Result<()> {
    match args.command {
        Command::Generate {
            preset,
            all_presets,
            seed,
            arch_type,
            bovine,
            right_tortuosity,
            left_tortuosity,
            name,
            output,
        } => {
            if let Some(dir) = all_presets {
                std::fs::create_dir_all(&dir)
                    .with_context(|| format!("{}: cannot create", dir.display()))?;
                let progress = super::progress::bar(PRESETS.len() as u64, "presets", false);
                for p in &PRESETS {
                    progress.set_message(p.name);
                    let tree = generator::generate_preset(p)?;
                    let path = dir.join(format!("{}.json", p.name));
                    tree.save(&path)?;
                    progress.suspend(|| println!("wrote {}", path.display()));
                    progress.inc(1);
                }
                progress.finish_and_clear();
                return Ok(());
            }
            let Some(output) = output else {
                bail!("generate needs -o FILE (or --all-presets DIR)");
            };
            let tree = if let Some(preset) = preset {
                let p = generator::find_preset(&preset)?;
                let mut params = p.params();
                if let Some(name) = name {
                    params.name = name;
                }
                generator::generate(&params)?
            } else {
                let Some(seed) = seed else {
                    bail!("generate needs --seed N or --preset NAME");
                };
                let params = GeneratorParams {
                    name: name.unwrap_or_else(|| file_stem(&output)),
                    seed,
                    arch_type: parse_arch_type(&arch_type)?,
                    bovine,
                    right_tortuosity,
                    left_tortuosity,
                };
                generator::generate(&params)?
            };
            tree.save(&output)?;
            let s = stats::tree_stats(&tree);
            println!(
                "wrote {}: {} {}{}, tortuosity right {:.3} left {:.3}",
                output.display(),
                tree.name(),
                stats::arch_type_name(tree.arch_type()),
                if tree.bovine() { " bovine" } else { "" },
                s.right_tortuosity.unwrap_or(f64::NAN),
                s.left_tortuosity.unwrap_or(f64::NAN)
            );
            Ok(())
        }
        Command::Heldout { output } => {
            std::fs::create_dir_all(&output)
                .with_context(|| format!("{}: cannot create", output.display()))?;
            let members = heldout::members();
            let progress = super::progress::bar(members.len() as u64, "held-out anatomies", false);
            for m in &members {
                progress.set_message(m.name.clone());
                let tree = heldout::build(m)?;
                let path = output.join(format!("{}.json", m.name));
                tree.save(&path)?;
                progress.inc(1);
            }
            progress.finish_and_clear();
            let manifest = output.join("manifest.json");
            write_text(&manifest, &heldout::manifest_json())?;
            println!(
                "wrote {} held-out anatomies and {}",
                members.len(),
                manifest.display()
            );
            Ok(())
        }
        Command::Stats { files, json } => {
            let mut all = Vec::with_capacity(files.len());
            for f in &files {
                let tree = VesselTree::load(f)?;
                all.push(stats::tree_stats(&tree));
            }
            let summary = stats::summarize(&all);
            if json {
                let mut objects = Vec::with_capacity(all.len());
                for (f, s) in files.iter().zip(&all) {
                    let mut v = serde_json::to_value(s)?;
                    if let Some(obj) = v.as_object_mut() {
                        obj.insert(
                            "file".to_string(),
                            serde_json::Value::String(f.display().to_string()),
                        );
                    }
                    objects.push(v);
                }
                let out = serde_json::json!({ "files": objects, "summary": summary });
                println!("{}", serde_json::to_string_pretty(&out)?);
            } else {
                print!("{}", stats_table(&all, &summary));
            }
            Ok(())
        }
        Command::Augment {
            file,
            seed,
            name,
            output,
        } => {
            let tree = VesselTree::load(&file)?;
            let name = name.unwrap_or_else(|| format!("{}-aug{seed}", tree.name()));
            let (out, aug) = augment::augment(&tree, seed, name)
                .with_context(|| format!("{}: augmented tree is invalid", file.display()))?;
            out.save(&output)?;
            println!(
                "wrote {}: rotation x {:.2} y {:.2} z {:.2} deg, width x{:.3}, height x{:.3}",
                output.display(),
                aug.rotation_deg[0],
                aug.rotation_deg[1],
                aug.rotation_deg[2],
                aug.width_scale,
                aug.height_scale
            );
            Ok(())
        }
        Command::Import {
            curves,
            centerlines,
            name,
            output,
        } => {
            let mut named = Vec::new();
            for arg in &curves {
                let (branch, path) = match arg.split_once('=') {
                    Some((n, p)) if !n.is_empty() && !n.contains('/') => {
                        (Some(n.to_string()), p.to_string())
                    }
                    _ => (None, arg.clone()),
                };
                let parsed = slicer::read_markups(&path)?;
                let several = parsed.len() > 1;
                for (i, c) in parsed.into_iter().enumerate() {
                    let base = match &branch {
                        Some(n) => n.clone(),
                        None if !c.name.is_empty() => slicer::branch_name_from(&c.name),
                        None => slicer::branch_name_from(&path),
                    };
                    let n = if several && branch.is_some() {
                        format!("{base}_{i}")
                    } else {
                        base
                    };
                    named.push((n, c));
                }
            }
            let branches = slicer::curves_to_branches(named)?;
            // Accepted but probably wrong (a misspelt name, a mirrored scan): the user must
            // hear of it before the file is used, but a partial scan is a legitimate input.
            for w in slicer::import_warnings(&branches) {
                eprintln!("warning: {w}");
            }
            let name = name.unwrap_or_else(|| file_stem(&output));
            let full = !centerlines && generator::standard_regions(&branches).is_ok();
            if full {
                let insertion = generator::default_insertion(&branches)?;
                let regions = generator::standard_regions(&branches)?;
                let arch = stats::classify_arch(&branches);
                let bovine = is_bovine(&branches);
                let tree = VesselTree::from_parts(name, arch, bovine, branches, insertion, regions)
                    .context("imported curves do not form a valid tree")?;
                tree.save(&output)?;
                println!(
                    "wrote {}: vessel tree with {} branches",
                    output.display(),
                    tree.branches().len()
                );
            } else {
                let n = branches.len();
                let set = CenterlineSet::new(name, branches);
                write_text(&output, &set.to_json_string())?;
                println!(
                    "wrote {}: centerline set with {n} branches",
                    output.display()
                );
            }
            Ok(())
        }
        Command::Fuse {
            neck,
            body,
            name,
            output,
        } => {
            let neck_branches = load_branches(&neck)?;
            let body_branches = load_branches(&body)?;
            let name = name.unwrap_or_else(|| file_stem(&output));
            let (tree, report) =
                fuse::fuse(name, &neck_branches, &body_branches).with_context(|| {
                    format!("cannot fuse {} with {}", neck.display(), body.display())
                })?;
            tree.save(&output)?;
            println!(
                "wrote {}: body scaled x{:.4} (neck arch radius {:.2} mm / body descending-aorta top radius {:.2} mm)",
                output.display(),
                report.scale,
                report.neck_arch_radius_mm,
                report.body_top_radius_mm
            );
            Ok(())
        }
        Command::Mesh {
            file,
            output,
            voxel_mm,
        } => {
            let tree = VesselTree::load(&file)?;
            let m = mesh::lumen_mesh(tree.branches(), voxel_mm)?;
            m.write_file(&output)?;
            println!(
                "wrote {}: {} triangles, {} vertices, volume {:.0} mm^3, watertight: {}",
                output.display(),
                m.triangles.len(),
                m.vertices.len(),
                m.volume_mm3(),
                m.is_watertight()
            );
            Ok(())
        }
        Command::Plot {
            file,
            output,
            plane,
            pixels_per_mm,
        } => {
            let tree = VesselTree::load(&file)?;
            let Some(plane) = plot::Plane::parse(&plane) else {
                bail!("unknown plane \"{plane}\" (use frontal, sagittal or axial)");
            };
            let opts = plot::PlotOptions {
                plane,
                pixels_per_mm,
                labels: true,
            };
            plot::write_png(&tree, &opts, &output)?;
            println!("wrote {}", output.display());
            Ok(())
        }
    }
}

fn parse_arch_type(text: &str) -> Result<ArchType> {
    Ok(match text.to_ascii_lowercase().replace('_', "-").as_str() {
        "1" | "i" | "type-i" | "typei" => ArchType::TypeI,
        "2" | "ii" | "type-ii" | "typeii" => ArchType::TypeII,
        "3" | "iii" | "type-iii" | "typeiii" => ArchType::TypeIII,
        _ => bail!("unknown arch type \"{text}\" (use 1, 2 or 3)"),
    })
}

fn file_stem(path: &Path) -> String {
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("vessel-tree");
    name.strip_suffix(".json").unwrap_or(name).to_string()
}

fn write_text(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).with_context(|| format!("{}: cannot write", path.display()))
}

fn is_bovine(branches: &[Branch]) -> bool {
    branches.iter().any(|b| {
        b.name == vessel_tree::model::names::LCCA
            && b.parent.as_deref() == Some(vessel_tree::model::names::BCT)
    })
}

/// Branches of a centerline set or of a vessel tree file.
fn load_branches(path: &Path) -> Result<Vec<Branch>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let name = path.display().to_string();
    let format = serde_json::from_str::<serde_json::Value>(&text)
        .ok()
        .and_then(|v| v.get("format").and_then(|f| f.as_str()).map(str::to_string));
    if format.as_deref() == Some(slicer::CENTERLINES_FORMAT) {
        Ok(CenterlineSet::from_json_str(&text, &name)?.branches)
    } else {
        Ok(VesselTree::from_json_str(&text, &name)?
            .into_parts()
            .branches)
    }
}

fn fmt_opt(v: Option<f64>, decimals: usize) -> String {
    match v {
        Some(v) => format!("{v:.decimals$}"),
        None => "-".to_string(),
    }
}

fn range_of(s: &TreeStats, branches: &[&str]) -> String {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for b in branches {
        if let Some((a, z)) = s.radius_range(b) {
            lo = lo.min(a);
            hi = hi.max(z);
        }
    }
    if lo.is_finite() {
        format!("{lo:.1}-{hi:.1}")
    } else {
        "-".to_string()
    }
}

const TASKS: [&str; 7] = [
    "A1",
    "A2R",
    "A2L",
    "A3R",
    "A3L",
    "insertion-rica",
    "insertion-lica",
];

/// The human-readable table (Markdown, so that it pastes into the docs): one row per anatomy,
/// then mean and sd rows, then the arch type counts and the definitions.
fn stats_table(all: &[TreeStats], summary: &stats::Summary) -> String {
    use comfy_table::{CellAlignment, Table, presets::ASCII_MARKDOWN};
    use std::fmt::Write as _;
    use vessel_tree::model::names as n;
    let mut table = Table::new();
    table.load_style(ASCII_MARKDOWN).set_header(vec![
        "anatomy",
        "arch",
        "bov",
        "tortR",
        "tortL",
        "A1 (mm)",
        "A2R (mm)",
        "A2L (mm)",
        "A3R (mm)",
        "A3L (mm)",
        "ins-RICA (mm)",
        "ins-LICA (mm)",
        "aorta r (mm)",
        "CCA r (mm)",
        "ICA r (mm)",
    ]);
    for s in all {
        let arch = stats::arch_type_name(s.arch_type.or(s.arch_type_measured));
        let mut row = vec![
            s.name.clone(),
            arch.to_owned(),
            if s.bovine { "yes" } else { "no" }.to_owned(),
            fmt_opt(s.right_tortuosity, 3),
            fmt_opt(s.left_tortuosity, 3),
        ];
        row.extend(TASKS.iter().map(|t| fmt_opt(s.path_length(t), 0)));
        row.extend([
            range_of(
                s,
                &[
                    n::ASCENDING_AORTA,
                    n::AORTIC_ARCH,
                    n::DESCENDING_AORTA,
                    n::ABDOMINAL_AORTA,
                ],
            ),
            range_of(s, &[n::RCCA, n::LCCA]),
            range_of(s, &[n::RICA, n::LICA]),
        ]);
        table.add_row(row);
    }
    if all.len() > 1 {
        for (label, pick) in [("mean", 0), ("sd", 1)] {
            let f = |m: Option<&MeanSd>, d: usize| {
                fmt_opt(m.and_then(|m| if pick == 0 { m.mean } else { m.sd }), d)
            };
            let mut row = vec![
                label.to_owned(),
                String::new(),
                String::new(),
                f(Some(&summary.right_tortuosity), 3),
                f(Some(&summary.left_tortuosity), 3),
            ];
            row.extend(TASKS.iter().map(|t| f(summary.path_lengths_mm.get(*t), 0)));
            row.extend([String::new(), String::new(), String::new()]);
            table.add_row(row);
        }
    }
    // Figures right-aligned, so that a column of numbers reads in a terminal.
    for i in 3..15 {
        if let Some(column) = table.column_mut(i) {
            column.set_cell_alignment(CellAlignment::Right);
        }
    }
    // A blank line ends the table: GitHub would take the next line of text for another row.
    let mut out = format!("{table}\n\n");
    let types: Vec<String> = summary
        .arch_types
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    let _ = writeln!(
        out,
        "{} anatomies; arch types: {}; bovine: {}",
        summary.count,
        types.join(", "),
        summary.bovine
    );
    let _ = writeln!(
        out,
        "tortuosity = centerline length / straight distance from the vessel's take-off at the aorta to the distal ICA end (right via the BCT);"
    );
    let _ = writeln!(
        out,
        "A1..A3L = path length between region midpoints (A1 from the insertion point); ins-RICA/LICA = insertion to the distal ICA end"
    );
    out
}
