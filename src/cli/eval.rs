//! `hmmarl eval ...`: evaluation of agents (HM-MARL or single agent) or of the privileged
//! expert on the study's tasks, the paired comparison of two evaluations, and the environment
//! throughput benchmark.
//!
//! `hmmarl eval [--agents DIR|expert] [--mode hm|sa] [--task T ...] [--anatomy A ...]
//! [--episodes N] [--seed S] [--json] [--out FILE]` prints the study's table (Markdown) or, with
//! `--json`, the full JSON report (summaries and every episode). Episode `i` of every task and
//! anatomy uses seed `S + i`, so two evaluations with the same seed pair up episode by episode.
//! At a terminal, evaluation and bench draw a progress bar on stderr (`super::progress`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use clap::{Subcommand, ValueEnum};
use nav_env::eval::{Evaluation, Report};
use nav_env::metrics::{self, TaskComparison};
use nav_env::{EnvOptions, Expert, Mode, NavEnv, SubTask, Task};
use serde::{Deserialize, Serialize};
use vessel_tree::VesselTree;
use vessel_tree::generator::heldout;

/// Arguments of `hmmarl eval`.
#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Two-tailed paired t-tests per task between two JSON reports of `hmmarl eval --json`.
    Compare {
        /// First report (A).
        a: PathBuf,
        /// Second report (B); differences are A - B.
        b: PathBuf,
        /// Print JSON instead of the Markdown table.
        #[arg(long)]
        json: bool,
    },
    /// Environment steps per second (expert-driven, one core) next to the bare simulator's.
    Bench {
        /// Task to drive.
        #[arg(long, default_value = "A123R")]
        task: String,
        /// Anatomy (preset name or JSON file).
        #[arg(long, default_value = "patient-01")]
        anatomy: String,
        /// Environment steps to time.
        #[arg(long, default_value_t = 1000)]
        steps: u32,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum ModeArg {
    /// HM-MARL: one agent per sub-task, chained by the TSM.
    Hm,
    /// Single agent for the whole task.
    Sa,
}

#[derive(Debug, clap::Args)]
struct RunArgs {
    /// `expert`, or a directory of exported policies: `<SUBTASK>.safetensors` (A1, A2R, A2L,
    /// A3R, A3L) for `--mode hm`, `<TASK>.safetensors` for `--mode sa`.
    #[arg(long, default_value = "expert")]
    agents: String,
    /// How agents are organised.
    #[arg(long, value_enum, default_value = "hm")]
    mode: ModeArg,
    /// Tasks (repeatable; default: the six long tasks).
    #[arg(long = "task")]
    tasks: Vec<String>,
    /// Anatomies: preset names (`patient-01`..`patient-10`, `phantom`; loaded from
    /// `assets/vessels/<name>.json` when that file exists, generated otherwise), JSON files, or
    /// `heldout`: the 34 anatomies of the held-out set (assets/vessels/heldout), or one of them.
    #[arg(long = "anatomy")]
    anatomies: Vec<String>,
    /// Episodes per task and anatomy.
    #[arg(long, default_value_t = 50)]
    episodes: u32,
    /// Seed of the first episode.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Step limit per episode (default: the study's 1500).
    #[arg(long)]
    max_steps: Option<u32>,
    /// Device preset name (realistic, paper) or a device TOML file.
    #[arg(long, default_value = "realistic")]
    devices: String,
    /// Turn off rod-sim's mouth-wide lumen search (on by default; off, slow pushes do not enter
    /// side branches: rod-sim README, known limits iv). For reproducing older results.
    #[arg(long)]
    no_mouth_search: bool,
    /// The compliant arterial wall (rod-sim README, "Compliant wall") instead of the device
    /// set's wall (rigid unless its file has a `[wall]` table).
    #[arg(long)]
    compliant_walls: bool,
    /// Model the study robot's drives: a device pushed or pulled harder than its drive's grip
    /// (2 N for the wire, 4 N for the catheter) slips instead of moving (rod-sim README, "Drive
    /// slip"; off by default).
    #[arg(long)]
    drive_slip: bool,
    /// Print the JSON report instead of the Markdown table.
    #[arg(long)]
    json: bool,
    /// Also write the JSON report to this file.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Runs `hmmarl eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Some(Command::Compare { a, b, json }) => compare(&a, &b, json),
        Some(Command::Bench {
            task,
            anatomy,
            steps,
            json,
        }) => bench(&task, &anatomy, steps, json),
        None => evaluate(args.run),
    }
}

fn evaluate(args: RunArgs) -> anyhow::Result<()> {
    let tasks: Vec<Task> = if args.tasks.is_empty() {
        Task::LONG.to_vec()
    } else {
        args.tasks
            .iter()
            .map(|t| t.parse::<Task>())
            .collect::<Result<_, _>>()?
    };
    let anatomies = if args.anatomies.is_empty() {
        vec!["patient-01".to_owned()]
    } else {
        args.anatomies.clone()
    };
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let mut options = EnvOptions::evaluation();
    options.devices = super::sim::load_devices(&args.devices)?;
    options.mouth_search = !args.no_mouth_search;
    let mut options = options.with_walls_and_slip(args.compliant_walls, args.drive_slip);
    options.mode = match args.mode {
        ModeArg::Hm => Mode::Hm,
        ModeArg::Sa => Mode::Sa,
    };
    if let Some(m) = args.max_steps {
        if m == 0 {
            bail!("--max-steps must be at least 1");
        }
        options.limits.max_steps = m;
    }
    let evaluation = Evaluation {
        agents: args.agents.clone(),
        devices: args.devices.clone(),
        options,
        tasks,
        anatomies: expand_sets(&anatomies)
            .iter()
            .map(|a| Ok((a.clone(), load_anatomy(a)?)))
            .collect::<anyhow::Result<_>>()?,
        episodes: args.episodes,
        seed: args.seed,
    };
    let total = evaluation.tasks.len() * evaluation.anatomies.len() * evaluation.episodes as usize;
    let progress = super::progress::bar(total as u64, "episodes", args.json);
    let report = evaluation.run(|anatomy, record| {
        // With RUST_LOG=info the log lines go to stderr too: printed above the bar, not through.
        progress.suspend(|| {
            tracing::info!(task = record.task.as_str(), anatomy, seed = record.seed, end = ?record.end, steps = record.steps, "episode");
        });
        progress.inc(1);
    })?;
    progress.finish_and_clear();
    let json = serde_json::to_string_pretty(&report)?;
    if let Some(path) = &args.out {
        std::fs::write(path, format!("{json}\n"))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if args.json {
        println!("{json}");
    } else {
        print!("{}", metrics::markdown_table(&report.summaries));
    }
    Ok(())
}

/// `--anatomy` values with the set name `heldout` replaced by its members' names, in the set's
/// order (`vessel_tree::generator::heldout`).
fn expand_sets(specs: &[String]) -> Vec<String> {
    specs
        .iter()
        .flat_map(|s| {
            if s == heldout::SET_NAME {
                heldout::members().into_iter().map(|m| m.name).collect()
            } else {
                vec![s.clone()]
            }
        })
        .collect()
}

/// Loads an anatomy: a JSON file path, `assets/vessels/<name>.json`, a held-out member
/// (`assets/vessels/heldout/<name>.json`, built from code where the file is missing), or a
/// generator preset (`VesselTree::resolve`; the shipped files are the presets, so both give the
/// same tree).
pub(crate) fn load_anatomy(spec: &str) -> anyhow::Result<VesselTree> {
    let plain = !spec.ends_with(".json") && !Path::new(spec).is_file();
    let asset = Path::new("assets/vessels").join(format!("{spec}.json"));
    if plain && asset.is_file() {
        return VesselTree::load(&asset).with_context(|| format!("loading {}", asset.display()));
    }
    if plain && let Some(member) = heldout::members().into_iter().find(|m| m.name == spec) {
        let file = Path::new(heldout::ASSET_DIR).join(format!("{spec}.json"));
        if file.is_file() {
            return VesselTree::load(&file).with_context(|| format!("loading {}", file.display()));
        }
        return Ok(heldout::build(&member)?);
    }
    Ok(VesselTree::resolve(spec)?)
}

fn read_report(path: &Path) -> anyhow::Result<Report> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(Report::from_json(&text, &path.display().to_string())?)
}

fn compare(a: &Path, b: &Path, json: bool) -> anyhow::Result<()> {
    let (ra, rb) = (read_report(a)?, read_report(b)?);
    let comparisons: Vec<TaskComparison> = metrics::compare(&ra.episodes, &rb.episodes)
        .with_context(|| format!("pairing {} with {}", a.display(), b.display()))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&comparisons)?);
    } else {
        print!("{}", metrics::comparison_table(&comparisons));
    }
    Ok(())
}

#[derive(Debug, Serialize)]
struct BenchReport {
    task: String,
    anatomy: String,
    steps: u32,
    env_steps_per_s: f64,
    bare_sim_steps_per_s: f64,
    machine_note: &'static str,
}

/// Times `steps` expert-driven environment steps (reset when an episode ends), then replays
/// the same actions on a bare simulator from the same start (the insertion for tasks that start
/// there) to give the simulator's own figure.
fn bench(task: &str, anatomy: &str, steps: u32, json: bool) -> anyhow::Result<()> {
    let task: Task = task.parse()?;
    if task.stages()[0] != SubTask::A1 {
        bail!("the benchmark needs a task starting at the insertion (A1, A12R/L, A123R/L)");
    }
    let tree = load_anatomy(anatomy)?;
    let options = EnvOptions::evaluation();
    let mut env = NavEnv::new(tree, options.clone())?;
    let mut expert = Expert::new(options.expert);
    let mut actions = Vec::with_capacity(steps as usize);
    let mut env_time = 0.0;
    let mut seed = 0;
    env.reset(task, seed)?;
    let mut segments = vec![Vec::new()];
    // Ticked outside the timed calls only, so the bar costs the figures nothing.
    let progress = super::progress::bar(2 * u64::from(steps), "env, then bare simulator", json);
    while actions.len() < steps as usize {
        let a = env.act_expert(&mut expert)?;
        let t0 = Instant::now();
        let out = env.step(&a)?;
        env_time += t0.elapsed().as_secs_f64();
        actions.push(a);
        segments.last_mut().expect("non-empty").push(a);
        if out.terminated || out.truncated {
            seed += 1;
            expert.reset();
            env.reset(task, seed)?;
            segments.push(Vec::new());
        }
        progress.inc(1);
    }
    // Bare simulator: same actions, same starts (fresh simulator per episode segment).
    let sim0 = env.simulator().context("no simulator")?;
    let (lumen, devices, params) = (sim0.lumen().clone(), sim0.devices().clone(), *sim0.params());
    let mut sim_time = 0.0;
    for seg in &segments {
        let mut sim = rod_sim::Simulator::new(lumen.clone(), devices.clone(), params);
        for a in seg {
            // The same clamp and scale the environment applied to these actions.
            let action = nav_env::simulator_action(&params, a).context("non-finite action")?;
            let t0 = Instant::now();
            sim.step(&action);
            sim_time += t0.elapsed().as_secs_f64();
            progress.inc(1);
        }
    }
    progress.finish_and_clear();
    let report = BenchReport {
        task: task.name().to_owned(),
        anatomy: anatomy.to_owned(),
        steps,
        env_steps_per_s: f64::from(steps) / env_time.max(1e-12),
        bare_sim_steps_per_s: f64::from(steps) / sim_time.max(1e-12),
        machine_note: "one thread; build profile as invoked",
    };
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{} on {}: {} env steps, {:.1} env steps/s, bare simulator {:.1} steps/s",
            report.task, report.anatomy, steps, report.env_steps_per_s, report.bare_sim_steps_per_s
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heldout_names_the_whole_set_in_order() {
        let names = expand_sets(&["patient-01".to_owned(), "heldout".to_owned()]);
        let members: Vec<String> = heldout::members().into_iter().map(|m| m.name).collect();
        assert_eq!(names.len(), 1 + members.len());
        assert_eq!(names[0], "patient-01");
        assert_eq!(names[1..], members[..]);
        assert!(members.len() >= 20 + 10);
    }

    #[test]
    fn a_member_loads_from_its_shipped_file() {
        let tree = load_anatomy("heldout-05").unwrap();
        let file = VesselTree::load(Path::new(heldout::ASSET_DIR).join("heldout-05.json")).unwrap();
        assert_eq!(tree, file);
        assert_eq!(tree.name(), "heldout-05");
        assert!(load_anatomy("heldout-99").is_err());
    }
}
