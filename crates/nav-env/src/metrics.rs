//! Per-episode records and the study's per-task summary: success rate (SR, with a Wilson
//! interval), procedure time (PT, successful episodes), path ratio (PR, failed episodes), maximum
//! wall force; and the paired comparison of two evaluations.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::stats::{MeanSd, Proportion, TTest, paired_t_test, wilson};
use crate::{EpisodeEnd, NavError};

/// The outcome of one evaluation episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeRecord {
    /// Task name.
    pub task: String,
    /// Anatomy name.
    pub anatomy: String,
    /// Episode seed (pairs episodes across evaluations).
    pub seed: u64,
    /// How it ended.
    pub end: EpisodeEnd,
    /// Steps taken.
    pub steps: u32,
    /// steps x control period, s.
    pub procedure_time_s: f64,
    /// Centerline distance tip -> final target at the start, mm.
    pub initial_path_mm: f64,
    /// Centerline distance tip -> final target at the end, mm.
    pub remaining_path_mm: f64,
    /// Largest wall contact force seen, N.
    pub max_wall_force_n: f64,
    /// TSM switches (advances and regressions).
    pub switches: u32,
    /// Fraction of steps on which the 2-D localisation agreed with the 3-D truth.
    pub localisation_agreement: f64,
    /// The episode's last observation (18 values; absent in reports written before it was
    /// recorded). Pins an episode bit for bit, e.g. against the Python environment.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_observation: Option<Vec<f32>>,
}

impl EpisodeRecord {
    /// Whether the target was reached.
    pub fn success(&self) -> bool {
        matches!(self.end, EpisodeEnd::Success)
    }

    /// remaining / initial path length (0 when the initial path is 0).
    pub fn path_ratio(&self) -> f64 {
        if self.initial_path_mm > 0.0 {
            self.remaining_path_mm / self.initial_path_mm
        } else {
            0.0
        }
    }
}

/// The study's table row for one task (over one or several anatomies).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskSummary {
    /// Task name.
    pub task: String,
    /// Anatomies included (sorted).
    pub anatomies: Vec<String>,
    /// Episodes.
    pub episodes: usize,
    /// Success rate and its 95 % Wilson interval.
    pub success: Proportion,
    /// SR as the study reports it: mean +- sd of the per-episode 0/100 outcomes, %.
    pub success_pct: MeanSd,
    /// Procedure time of successful episodes, s.
    pub procedure_time_s: MeanSd,
    /// Path ratio of failed episodes, %.
    pub path_ratio_pct: MeanSd,
    /// Maximum wall force per episode, N.
    pub max_wall_force_n: MeanSd,
    /// Localisation agreement with the 3-D truth over all steps of all episodes.
    pub localisation_agreement: f64,
}

/// Summaries per task, in the order tasks first appear in `records`.
pub fn summarise(records: &[EpisodeRecord]) -> Vec<TaskSummary> {
    let mut order: Vec<&str> = Vec::new();
    for r in records {
        if !order.contains(&r.task.as_str()) {
            order.push(&r.task);
        }
    }
    order
        .into_iter()
        .map(|task| {
            let rs: Vec<&EpisodeRecord> = records.iter().filter(|r| r.task == task).collect();
            let mut anatomies: Vec<String> = rs.iter().map(|r| r.anatomy.clone()).collect();
            anatomies.sort();
            anatomies.dedup();
            let successes = rs.iter().filter(|r| r.success()).count();
            let outcome: Vec<f64> = rs
                .iter()
                .map(|r| if r.success() { 100.0 } else { 0.0 })
                .collect();
            let pt: Vec<f64> = rs
                .iter()
                .filter(|r| r.success())
                .map(|r| r.procedure_time_s)
                .collect();
            let pr: Vec<f64> = rs
                .iter()
                .filter(|r| !r.success())
                .map(|r| 100.0 * r.path_ratio())
                .collect();
            let force: Vec<f64> = rs.iter().map(|r| r.max_wall_force_n).collect();
            let total_steps: f64 = rs.iter().map(|r| r.steps as f64).sum();
            let agreeing: f64 = rs
                .iter()
                .map(|r| r.localisation_agreement * r.steps as f64)
                .sum();
            TaskSummary {
                task: task.to_owned(),
                anatomies,
                episodes: rs.len(),
                success: wilson(successes, rs.len()),
                success_pct: MeanSd::of(&outcome),
                procedure_time_s: MeanSd::of(&pt),
                path_ratio_pct: MeanSd::of(&pr),
                max_wall_force_n: MeanSd::of(&force),
                localisation_agreement: if total_steps > 0.0 {
                    agreeing / total_steps
                } else {
                    1.0
                },
            }
        })
        .collect()
}

/// A Markdown table (GitHub pipe table, columns padded to line up in a terminal too), ending
/// in a newline.
fn markdown(header: &[&str], rows: impl IntoIterator<Item = Vec<String>>) -> String {
    let mut table = comfy_table::Table::new();
    table
        .load_style(comfy_table::presets::ASCII_MARKDOWN)
        .set_header(header.to_vec());
    for row in rows {
        table.add_row(row);
    }
    format!("{table}\n")
}

/// The study's table as Markdown.
pub fn markdown_table(summaries: &[TaskSummary]) -> String {
    markdown(
        &[
            "Task",
            "Anatomies",
            "Episodes",
            "SR (%)",
            "SR 95 % CI (%)",
            "PT (s)",
            "PR (%)",
            "Max force (N)",
            "Loc. agreement (%)",
        ],
        summaries.iter().map(|t| {
            let anatomies = if t.anatomies.len() > 3 {
                format!("{} anatomies", t.anatomies.len())
            } else {
                t.anatomies.join(", ")
            };
            vec![
                t.task.clone(),
                anatomies,
                t.episodes.to_string(),
                t.success_pct.display(0, 1.0),
                format!("{:.0}-{:.0}", 100.0 * t.success.low, 100.0 * t.success.high),
                t.procedure_time_s.display(1, 1.0),
                t.path_ratio_pct.display(0, 1.0),
                t.max_wall_force_n.display(3, 1.0),
                format!("{:.1}", 100.0 * t.localisation_agreement),
            ]
        }),
    )
}

/// Paired t-tests of one task between two evaluations (a - b).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskComparison {
    /// Task name.
    pub task: String,
    /// Episodes paired (same task, anatomy and seed in both).
    pub pairs: usize,
    /// Success (0/100) over all pairs.
    pub success: Option<TTest>,
    /// Procedure time over pairs successful in both.
    pub procedure_time: Option<TTest>,
    /// Path ratio over pairs failed in both.
    pub path_ratio: Option<TTest>,
    /// Max wall force over all pairs.
    pub max_wall_force: Option<TTest>,
}

/// Pairs the episodes of `a` and `b` by (task, anatomy, seed) and runs the two-tailed paired
/// t-tests per task. A test with fewer than two pairs is `None`. Fails if a task of `a` has an
/// episode without a partner in `b` or the other way round.
pub fn compare(a: &[EpisodeRecord], b: &[EpisodeRecord]) -> Result<Vec<TaskComparison>, NavError> {
    let key = |r: &EpisodeRecord| (r.task.clone(), r.anatomy.clone(), r.seed);
    let bmap: BTreeMap<_, &EpisodeRecord> = b.iter().map(|r| (key(r), r)).collect();
    let amap: BTreeMap<_, &EpisodeRecord> = a.iter().map(|r| (key(r), r)).collect();
    if let Some(k) = amap.keys().find(|k| !bmap.contains_key(*k)) {
        return Err(NavError::Unpaired {
            what: "episodes".into(),
            left: format!("{} {} seed {}", k.0, k.1, k.2),
            right: "no episode with that task, anatomy and seed".into(),
        });
    }
    if let Some(k) = bmap.keys().find(|k| !amap.contains_key(*k)) {
        return Err(NavError::Unpaired {
            what: "episodes".into(),
            left: "no episode with that task, anatomy and seed".into(),
            right: format!("{} {} seed {}", k.0, k.1, k.2),
        });
    }
    let mut out = Vec::new();
    for summary in summarise(a) {
        let pairs: Vec<(&EpisodeRecord, &EpisodeRecord)> = amap
            .iter()
            .filter(|(k, _)| k.0 == summary.task)
            .map(|(k, ra)| (*ra, bmap[k]))
            .collect();
        let test = |f: &dyn Fn(&EpisodeRecord) -> f64,
                    keep: &dyn Fn(&EpisodeRecord, &EpisodeRecord) -> bool| {
            let (xa, xb): (Vec<f64>, Vec<f64>) = pairs
                .iter()
                .filter(|(x, y)| keep(x, y))
                .map(|(x, y)| (f(x), f(y)))
                .unzip();
            paired_t_test(&xa, &xb).ok()
        };
        let pct = |r: &EpisodeRecord| if r.success() { 100.0 } else { 0.0 };
        out.push(TaskComparison {
            task: summary.task.clone(),
            pairs: pairs.len(),
            success: test(&pct, &|_, _| true),
            procedure_time: test(&|r| r.procedure_time_s, &|x, y| x.success() && y.success()),
            path_ratio: test(&|r| 100.0 * r.path_ratio(), &|x, y| {
                !x.success() && !y.success()
            }),
            max_wall_force: test(&|r| r.max_wall_force_n, &|_, _| true),
        });
    }
    Ok(out)
}

/// The comparison as Markdown (p values; `-` where a test does not apply).
pub fn comparison_table(comparisons: &[TaskComparison]) -> String {
    let p = |t: &Option<TTest>| t.map_or("-".to_owned(), |t| format!("{:.3}", t.p));
    markdown(
        &[
            "Task",
            "Pairs",
            "SR diff (pp)",
            "p (SR)",
            "p (PT)",
            "p (PR)",
            "p (force)",
        ],
        comparisons.iter().map(|c| {
            vec![
                c.task.clone(),
                c.pairs.to_string(),
                c.success
                    .map_or("-".to_owned(), |t| format!("{:+.0}", t.mean_difference)),
                p(&c.success),
                p(&c.procedure_time),
                p(&c.path_ratio),
                p(&c.max_wall_force),
            ]
        }),
    )
}
