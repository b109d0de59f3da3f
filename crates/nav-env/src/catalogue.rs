//! The study's task catalogue as data: sub-tasks with their start and target regions, long tasks
//! as sequences of sub-tasks, 20 points per region and the fixed 50/50 train/eval split of target
//! points. Specified in the crate README ("Task catalogue").

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

use nalgebra::Point3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use vessel_tree::{VesselTree, model::regions};

use crate::NavError;

/// Points sampled per region (start and target alike).
pub const POINTS_PER_REGION: usize = 20;

/// Seed of the region sampling: fixed, so every model sees the same points of an anatomy.
pub const REGION_SEED: u64 = 2026;

/// Indices (into a region's 20 points) of the target points used for training. Drawn once at
/// random and fixed for every model and anatomy, as in the study.
pub const TRAIN_TARGETS: [usize; 10] = [0, 3, 4, 6, 7, 10, 11, 13, 16, 19];
/// Indices of the target points kept for evaluation (the complement of [`TRAIN_TARGETS`]).
pub const EVAL_TARGETS: [usize; 10] = [1, 2, 5, 8, 9, 12, 14, 15, 17, 18];

/// The five sub-tasks, each trained as its own agent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum SubTask {
    /// Insertion (femoral/iliac) to the descending aorta.
    A1,
    /// Descending aorta to the right common carotid (through the brachiocephalic trunk).
    A2R,
    /// Descending aorta to the left common carotid.
    A2L,
    /// Right common carotid to the right internal carotid.
    A3R,
    /// Left common carotid to the left internal carotid.
    A3L,
}

impl SubTask {
    /// All sub-tasks in catalogue order (also the agent index order of an agents directory).
    pub const ALL: [SubTask; 5] = [Self::A1, Self::A2R, Self::A2L, Self::A3R, Self::A3L];

    /// Name as in the study (`"A2R"`).
    pub fn name(self) -> &'static str {
        match self {
            Self::A1 => "A1",
            Self::A2R => "A2R",
            Self::A2L => "A2L",
            Self::A3R => "A3R",
            Self::A3L => "A3L",
        }
    }

    /// Region the devices start in; `None` for A1, which starts at the insertion with nothing
    /// inserted.
    pub fn start_region(self) -> Option<&'static str> {
        match self {
            Self::A1 => None,
            Self::A2R | Self::A2L => Some(regions::DESCENDING_AORTA),
            Self::A3R => Some(regions::RCCA),
            Self::A3L => Some(regions::LCCA),
        }
    }

    /// Region the target is sampled from.
    pub fn target_region(self) -> &'static str {
        match self {
            Self::A1 => regions::DESCENDING_AORTA,
            Self::A2R => regions::RCCA,
            Self::A2L => regions::LCCA,
            Self::A3R => regions::RICA,
            Self::A3L => regions::LICA,
        }
    }

    /// Index in [`Self::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}

/// A navigation task: one sub-task or a long task chaining several.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Task {
    /// A single sub-task.
    Sub(SubTask),
    /// A1,2 (R): femoral to right CCA.
    A12R,
    /// A1,2 (L): femoral to left CCA.
    A12L,
    /// A2,3 (R): descending aorta to right ICA.
    A23R,
    /// A2,3 (L): descending aorta to left ICA.
    A23L,
    /// A1,2,3 (R): femoral to right ICA.
    A123R,
    /// A1,2,3 (L): femoral to left ICA.
    A123L,
}

impl Task {
    /// The six long tasks of the study, in its table order.
    pub const LONG: [Task; 6] = [
        Self::A12R,
        Self::A23R,
        Self::A123R,
        Self::A12L,
        Self::A23L,
        Self::A123L,
    ];

    /// All eleven tasks: the sub-tasks, then the long tasks.
    pub fn all() -> Vec<Task> {
        SubTask::ALL
            .iter()
            .map(|&s| Task::Sub(s))
            .chain(Self::LONG)
            .collect()
    }

    /// The sub-tasks in order.
    pub fn stages(self) -> &'static [SubTask] {
        use SubTask::*;
        match self {
            Self::Sub(A1) => &[A1],
            Self::Sub(A2R) => &[A2R],
            Self::Sub(A2L) => &[A2L],
            Self::Sub(A3R) => &[A3R],
            Self::Sub(A3L) => &[A3L],
            Self::A12R => &[A1, A2R],
            Self::A12L => &[A1, A2L],
            Self::A23R => &[A2R, A3R],
            Self::A23L => &[A2L, A3L],
            Self::A123R => &[A1, A2R, A3R],
            Self::A123L => &[A1, A2L, A3L],
        }
    }

    /// Name (`"A123R"`, `"A2L"`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Sub(s) => s.name(),
            Self::A12R => "A12R",
            Self::A12L => "A12L",
            Self::A23R => "A23R",
            Self::A23L => "A23L",
            Self::A123R => "A123R",
            Self::A123L => "A123L",
        }
    }
}

impl fmt::Display for Task {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Task {
    type Err = NavError;
    fn from_str(s: &str) -> Result<Self, NavError> {
        Task::all()
            .into_iter()
            .find(|t| t.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| NavError::UnknownTask { name: s.to_owned() })
    }
}

/// Which half of the target points to draw from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// [`TRAIN_TARGETS`].
    Train,
    /// [`EVAL_TARGETS`].
    Eval,
}

impl Split {
    /// The target indices of this half.
    pub fn indices(self) -> &'static [usize; 10] {
        match self {
            Self::Train => &TRAIN_TARGETS,
            Self::Eval => &EVAL_TARGETS,
        }
    }
}

/// A point on a region's centerline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegionPoint {
    /// Index in the region (0..20).
    pub index: usize,
    /// Branch name.
    pub branch: String,
    /// Arc length along the branch, mm.
    pub arc_mm: f64,
    /// Position, mm.
    pub point_mm: Point3<f64>,
    /// Lumen radius there (the target sphere radius), mm.
    pub radius_mm: f64,
}

/// The 20 points of every task region of one anatomy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Catalogue {
    /// Anatomy name.
    pub anatomy: String,
    /// Region name -> its points, in arc order.
    pub regions: BTreeMap<String, Vec<RegionPoint>>,
}

/// The concrete start and targets of one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSpec {
    /// Task.
    pub task: Task,
    /// Start point (`None`: at the insertion, nothing inserted).
    pub start: Option<RegionPoint>,
    /// One target per stage: intermediate targets, then the final target.
    pub targets: Vec<RegionPoint>,
}

impl Catalogue {
    /// Samples the points of every region the tasks use with vessel-tree's seeded sampling
    /// (`VesselTree::sample_region(region, 20, REGION_SEED)`: uniform in arc length over the
    /// region's interval, in draw order), so the points are a pure function of the anatomy.
    pub fn new(tree: &VesselTree) -> Result<Self, NavError> {
        let mut out = BTreeMap::new();
        for sub in SubTask::ALL {
            let needed = sub.start_region().into_iter().chain([sub.target_region()]);
            for name in needed {
                if out.contains_key(name) {
                    continue;
                }
                let locations = tree
                    .sample_region(name, POINTS_PER_REGION, REGION_SEED)
                    .map_err(|_| NavError::MissingRegion {
                        anatomy: tree.name().to_owned(),
                        region: name.to_owned(),
                        task: sub.name().to_owned(),
                    })?;
                let points = locations
                    .iter()
                    .enumerate()
                    .map(|(index, l)| {
                        let (point_mm, radius_mm) = tree.location_point(l);
                        RegionPoint {
                            index,
                            branch: tree.branch(l.branch).name.clone(),
                            arc_mm: l.arclength_mm,
                            point_mm,
                            radius_mm,
                        }
                    })
                    .collect();
                out.insert(name.to_owned(), points);
            }
        }
        Ok(Self {
            anatomy: tree.name().to_owned(),
            regions: out,
        })
    }

    /// The points of a region.
    pub fn region(&self, name: &str) -> Option<&[RegionPoint]> {
        self.regions.get(name).map(Vec::as_slice)
    }

    /// Draws an episode: the start among the 20 start points of the first sub-task's start
    /// region, and per stage a target among the `split` half of its target region's points.
    /// Same `seed`, same episode.
    pub fn episode(&self, task: Task, split: Split, seed: u64) -> EpisodeSpec {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let stages = task.stages();
        let start = stages[0].start_region().map(|r| {
            let points = &self.regions[r];
            points[rng.random_range(0..points.len())].clone()
        });
        let targets = stages
            .iter()
            .map(|s| {
                let points = &self.regions[s.target_region()];
                let idx = split.indices();
                points[idx[rng.random_range(0..idx.len())]].clone()
            })
            .collect();
        EpisodeSpec {
            task,
            start,
            targets,
        }
    }
}
