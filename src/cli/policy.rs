//! `hmmarl policy ...` subcommands: look into an exported policy file, time its `act`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Subcommand;
use policy_runtime::{Policy, PolicyMetadata};

use super::latency::Latencies;

/// Arguments of `hmmarl policy`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print the architecture and provenance of a policy file (and validate all of it).
    Inspect {
        /// Policy file (.safetensors, format in crates/policy-runtime/README.md).
        file: PathBuf,
    },
    /// Time `act` on one core: seeded random observations in [-1, 1], one step at a time.
    Bench {
        /// Policy file.
        file: PathBuf,
        /// Timed steps (after 1000 warm-up steps).
        #[arg(long, default_value_t = 20_000)]
        steps: usize,
        /// Seed of the observation generator.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
}

/// Runs `hmmarl policy`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Command::Inspect { file } => inspect(&file),
        Command::Bench {
            file,
            steps,
            seed,
            json,
        } => bench(&file, steps, seed, json),
    }
}

fn load(file: &Path) -> anyhow::Result<Policy> {
    // The error names the file; its source says what is wrong: one sentence with `{:#}`.
    Ok(Policy::from_path(file)?)
}

fn float_list(values: &[f32]) -> String {
    let items: Vec<String> = values.iter().map(|v| format!("{v}")).collect();
    format!("[{}]", items.join(", "))
}

fn inspect(file: &Path) -> anyhow::Result<()> {
    let policy = load(file)?;
    let meta: &PolicyMetadata = policy.metadata();
    let squash = match meta.action_squash {
        policy_runtime::Squash::Tanh => "tanh(mean)",
        policy_runtime::Squash::None => "mean",
    };
    println!("file: {}", file.display());
    println!(
        "format: {} version {}",
        policy_runtime::FORMAT_NAME,
        policy_runtime::FORMAT_VERSION
    );
    println!("architecture: {meta}");
    println!("parameters: {} (f32)", meta.parameter_count());
    println!(
        "observation: {} values, normalisation {}",
        meta.obs_size,
        meta.obs_normalization.name()
    );
    if meta.lstm_hidden_size > 0 {
        println!("lstm: 1 layer, hidden size {}", meta.lstm_hidden_size);
    } else {
        println!("lstm: none");
    }
    println!(
        "mlp: {:?}, activation {}",
        meta.mlp_layers,
        meta.activation.name()
    );
    println!(
        "action: {} values = {squash} * scale + offset",
        meta.action_size
    );
    println!("action scale: {}", float_list(&meta.action_scale));
    println!("action offset: {}", float_list(&meta.action_offset));
    let provenance = &meta.provenance;
    println!("task: {}", provenance.task);
    println!("anatomies: {}", provenance.anatomies.join(", "));
    println!("exploration steps: {}", provenance.exploration_steps);
    println!("commit: {}", provenance.commit);
    Ok(())
}

/// xorshift64*: a tiny seeded generator, enough for benchmark observations.
struct Observations(u64);

impl Observations {
    fn fill(&mut self, obs: &mut [f32]) {
        for value in obs {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            let bits = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 40;
            *value = bits as f32 / (1u64 << 23) as f32 - 1.0;
        }
    }
}

fn bench(file: &Path, steps: usize, seed: u64, json: bool) -> anyhow::Result<()> {
    if steps == 0 {
        bail!("--steps must be at least 1");
    }
    let mut policy = load(file)?;
    let meta = policy.metadata().clone();
    // Pre-generated observations so the timed loop holds nothing but `act`.
    let mut generator = Observations(seed.wrapping_mul(2).wrapping_add(0x9e37_79b9_7f4a_7c15));
    let mut observations = vec![0.0f32; 1024 * meta.obs_size];
    generator.fill(&mut observations);
    let mut action = vec![0.0f32; meta.action_size];
    let mut step = |policy: &mut Policy, t: usize| {
        let obs = observations
            .chunks_exact(meta.obs_size)
            .nth(t % 1024)
            .unwrap_or_default();
        policy.act(obs, &mut action)
    };
    for t in 0..1000 {
        step(&mut policy, t).context("warm-up step")?;
    }
    let mut per_step = Latencies::new();
    let total = Instant::now();
    for t in 0..steps {
        let start = Instant::now();
        step(&mut policy, t).context("timed step")?;
        per_step.record(start.elapsed());
    }
    let total_s = total.elapsed().as_secs_f64();
    let mean_us = total_s / steps as f64 * 1e6;
    let [median_us, p99_us, _] = per_step.summary_us();
    let min_us = per_step.min_us();
    if json {
        let report = serde_json::json!({
            "file": file.display().to_string(),
            "architecture": meta.to_string(),
            "parameters": meta.parameter_count(),
            "steps": steps,
            "seed": seed,
            "mean_us": mean_us,
            "median_us": median_us,
            "p99_us": p99_us,
            "min_us": min_us,
            "acts_per_second": steps as f64 / total_s,
        });
        println!("{report}");
    } else {
        println!("file: {}", file.display());
        println!("architecture: {meta}");
        println!(
            "act: mean {mean_us:.2} us, median {median_us:.2} us, p99 {p99_us:.2} us, \
             min {min_us:.2} us over {steps} steps ({:.0} acts/s, one thread)",
            steps as f64 / total_s
        );
    }
    Ok(())
}
