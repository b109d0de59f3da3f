//! Import of centerlines exported by 3D Slicer's VMTK "Extract Centerline" module as markups
//! curve JSON (`*.mrk.json`, markups schema v1.0.x).
//!
//! # What is read
//!
//! The file's `@schema` must be the 3D Slicer markups schema v1.0.x: Slicer writes
//! [`MARKUPS_SCHEMA`]; its v1.0.0-v1.0.2 siblings, any later v1.0 patch, the `main` instead of
//! the `master` branch, another letter case and any number of trailing `#` are accepted too
//! (Slicer's own reader also ignores case and the `#`). A missing or other `@schema` (another
//! format, a v1.1 or v2 schema) is an error ([`SlicerError::Schema`]) rather than a guess at
//! fields whose meaning may have changed.
//!
//! A markups file holds a `markups` array; each entry of `"type": "Curve"` becomes one centerline
//! curve: the `position` of every control point (mm) and the per-point `Radius` measurement
//! (`measurements[] { "name": "Radius", "controlPointValues": [...] }`, one value per control
//! point). `coordinateSystem` may be `"LPS"` (Slicer's file default, also assumed when the field
//! is absent) or `"RAS"`, which is converted to LPS by negating x and y; `coordinateUnits` must be
//! `"mm"` if present. Other fields (display, orientation, labels) are ignored. Coordinates must
//! lie within +-[`crate::MAX_COORDINATE_MM`] and radii in (0, [`crate::MAX_RADIUS_MM`]] mm, the
//! tree validation's anatomical bounds, so that a unit or export error is reported here, naming
//! the control point.
//!
//! # From curves to branches
//!
//! [`curves_to_branches`] takes named curves in order; the first becomes the root and every later
//! curve is attached to one earlier curve, its parent:
//!
//! - **Candidates.** If the curve has a standard branch name and one of its standard parents
//!   ([`names::standard_parents`]: e.g. the abdominal aorta for both common iliacs, the arch or
//!   the BCT for the LCCA) is among the earlier curves, only those standard parents are
//!   candidates: at a bifurcation the siblings start at the same point, and which of them is
//!   nearest is floating-point noise. Otherwise every earlier curve is a candidate.
//! - **Direction.** The end of the curve nearer to a candidate's centerline is its start: if it
//!   is the last point, the curve is reversed (VMTK may write a branch from outlet to inlet), so
//!   every branch runs away from its parent.
//! - **Choice.** The start must lie inside a candidate's lumen (distance to its centerline <= its
//!   radius there); otherwise the import fails with [`SlicerError::Detached`] (naming the nearest
//!   candidate and the distance). With standard parents the nearest containing one wins (ties:
//!   the order of [`names::standard_parents`]). Without, a candidate whose closest point is *not
//!   its own start* (arc length on it greater than its first radius) is preferred, since a curve
//!   that leaves from another curve's first point is that curve's sibling, not its child; then
//!   the nearest; exact ties go to the alphabetically first name.
//!
//! The take-off is the arc length of the closest point on the parent. Consecutive duplicate
//! points (which VMTK emits at junctions) are dropped.
//!
//! [`import_warnings`] then checks what an import cannot reject outright: branch names that are
//! not standard (with the closest standard name), standard branches that are missing, and
//! right/left pairs on the wrong sides (RAS coordinates labelled LPS). The result is plain branches: standard names are
//! up to the caller (the CLI names each file's curve), and a full tree additionally needs an
//! insertion and regions ([`crate::generator::default_insertion`],
//! [`crate::generator::standard_regions`]).
//!
//! Curves are expected as VMTK's branch-split output (each branch starts at its bifurcation);
//! overlapping inlet-to-outlet centerlines would attach at the inlet and duplicate the trunk.

use std::path::Path;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::model::{Branch, names};
use crate::{MAX_COORDINATE_MM, MAX_RADIUS_MM};

/// The `@schema` that 3D Slicer writes into markups files (still naming the old `master`
/// branch, for compatibility with Slicer < 5.1).
pub const MARKUPS_SCHEMA: &str = "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/markups-schema-v1.0.3.json#";

/// Why a markups file could not be imported. Every variant names the file (as given) and,
/// where it applies, the markup (by index and name) and the control point (from 0).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SlicerError {
    /// The file could not be read.
    #[error("{file}: cannot read: {message}")]
    Io {
        /// File name.
        file: String,
        /// The operating system's message.
        message: String,
    },
    /// Not JSON, or a field has the wrong type.
    #[error("{file}: line {line} column {column}: {message}")]
    Json {
        /// File name.
        file: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// serde_json's description.
        message: String,
    },
    /// The file has no markup of type `Curve`.
    #[error("{file}: no markup of type \"Curve\" (found {found})")]
    NoCurve {
        /// File name.
        file: String,
        /// The markup types found, comma-separated (or `none`).
        found: String,
    },
    /// The `@schema` is missing or not the 3D Slicer markups schema v1.0.x.
    #[error(
        "{file}: {problem}; supported: the 3D Slicer markups schema v1.0.x (\"{MARKUPS_SCHEMA}\" \
         or its v1.0.0-v1.0.2 siblings)"
    )]
    Schema {
        /// File name.
        file: String,
        /// What was found (`no "@schema" field`, `"@schema" ... is version 2.0.0`, ...).
        problem: String,
    },
    /// Unsupported `coordinateSystem`.
    #[error("{file}: markup {markup}: coordinateSystem \"{found}\" is not \"LPS\" or \"RAS\"")]
    CoordinateSystem {
        /// File name.
        file: String,
        /// Markup index and name.
        markup: String,
        /// The value found.
        found: String,
    },
    /// Unsupported `coordinateUnits`.
    #[error("{file}: markup {markup}: coordinateUnits \"{found}\" is not \"mm\"")]
    Units {
        /// File name.
        file: String,
        /// Markup index and name.
        markup: String,
        /// The value found.
        found: String,
    },
    /// A curve with fewer than two distinct points.
    #[error("{file}: markup {markup}: {count} distinct control point(s), at least 2 are needed")]
    TooFewPoints {
        /// File name.
        file: String,
        /// Markup index and name.
        markup: String,
        /// Number of distinct points.
        count: usize,
    },
    /// A control point without a 3-component finite position.
    #[error("{file}: markup {markup} control point {point}: {problem}")]
    BadPoint {
        /// File name.
        file: String,
        /// Markup index and name.
        markup: String,
        /// Control point index.
        point: usize,
        /// What is wrong.
        problem: String,
    },
    /// The curve has no `Radius` measurement with per-point values.
    #[error(
        "{file}: markup {markup}: no \"Radius\" measurement with controlPointValues (export the centerline with radius from VMTK Extract Centerline)"
    )]
    MissingRadius {
        /// File name.
        file: String,
        /// Markup index and name.
        markup: String,
    },
    /// The number of radius values differs from the number of control points.
    #[error("{file}: markup {markup}: {values} Radius values for {points} control points")]
    RadiusCount {
        /// File name.
        file: String,
        /// Markup index and name.
        markup: String,
        /// Control points.
        points: usize,
        /// Radius values.
        values: usize,
    },
    /// A radius that is not in (0, [`MAX_RADIUS_MM`]] mm (NaN and infinity included).
    #[error(
        "{file}: markup {markup} control point {point}: radius {value:?} mm is outside the \
         anatomical range 0 < radius <= {MAX_RADIUS_MM:?} mm"
    )]
    BadRadius {
        /// File name.
        file: String,
        /// Markup index and name.
        markup: String,
        /// Control point index.
        point: usize,
        /// The value found.
        value: f64,
    },
    /// A curve does not start (or end) inside any candidate parent's lumen (see the module
    /// docs: with a standard name, only its standard parents are candidates).
    #[error(
        "curve \"{branch}\" ({file}): its nearest end is {distance_mm:.2} mm from the centerline of \
         \"{nearest}\", outside that lumen (radius {radius_mm:.2} mm); list the parent curve first or fix the export"
    )]
    Detached {
        /// File the curve came from.
        file: String,
        /// The curve's branch name.
        branch: String,
        /// Closest earlier branch.
        nearest: String,
        /// Distance from the curve's nearer end to that centerline.
        distance_mm: f64,
        /// Radius of that branch at the closest point.
        radius_mm: f64,
    },
    /// Two curves got the same branch name.
    #[error("curve \"{branch}\" ({file}): branch name already used")]
    DuplicateName {
        /// File of the second curve.
        file: String,
        /// The repeated name.
        branch: String,
    },
    /// No curves at all.
    #[error("no centerline curves given")]
    Empty,
}

/// One centerline curve read from a markups file, in LPS mm.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    /// The markup's `name` (empty if absent).
    pub name: String,
    /// File (or source name) it came from, for error messages.
    pub source: String,
    /// Control point positions, LPS mm.
    pub points_mm: Vec<Point3<f64>>,
    /// Lumen radius at each point, mm.
    pub radii_mm: Vec<f64>,
}

#[derive(Deserialize)]
struct MarkupsFile {
    #[serde(rename = "@schema", default)]
    schema: Option<serde_json::Value>,
    #[serde(default)]
    markups: Vec<Markup>,
}

/// Why an `@schema` value is not the markups schema v1.0.x, or `None` if it is.
fn schema_problem(schema: Option<&serde_json::Value>) -> Option<String> {
    let Some(value) = schema else {
        return Some("no \"@schema\" field".to_string());
    };
    let Some(text) = value.as_str() else {
        return Some(format!("\"@schema\" {value} is not a string"));
    };
    let lower = text.to_ascii_lowercase();
    let url = lower.trim_end_matches('#');
    let tail = "/modules/loadable/markups/resources/schema/markups-schema-v";
    let version = url
        .rsplit_once("markups-schema-v")
        .and_then(|(_, v)| v.strip_suffix(".json"))
        .map(str::to_string);
    let from_slicer = ["master", "main"].iter().any(|branch| {
        url.starts_with(&format!(
            "https://raw.githubusercontent.com/slicer/slicer/{branch}{tail}"
        ))
    });
    let patch = version
        .as_deref()
        .and_then(|v| v.strip_prefix("1.0."))
        .is_some_and(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit()));
    match (from_slicer, version) {
        (true, Some(_)) if patch => None,
        (true, Some(v)) => Some(format!("\"@schema\" is markups schema version {v}")),
        _ => Some(format!(
            "\"@schema\" \"{text}\" is not a 3D Slicer markups schema"
        )),
    }
}

#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct Markup {
    #[serde(rename = "type", default)]
    kind: String,
    #[serde(default)]
    name: Option<String>,
    #[serde(default)]
    coordinate_system: Option<String>,
    #[serde(default)]
    coordinate_units: Option<serde_json::Value>,
    #[serde(default)]
    control_points: Vec<ControlPoint>,
    #[serde(default)]
    measurements: Vec<Measurement>,
}

#[derive(Deserialize)]
struct ControlPoint {
    #[serde(default)]
    position: Option<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct Measurement {
    #[serde(default)]
    name: String,
    #[serde(default)]
    control_point_values: Option<Vec<f64>>,
}

/// Parses the curves of one markups file (`source_name` is used in errors).
pub fn parse_markups(text: &str, source_name: &str) -> Result<Vec<Curve>, SlicerError> {
    let file: MarkupsFile = serde_json::from_str(text).map_err(|e| SlicerError::Json {
        file: source_name.to_string(),
        line: e.line(),
        column: e.column(),
        message: e.to_string(),
    })?;
    if let Some(problem) = schema_problem(file.schema.as_ref()) {
        return Err(SlicerError::Schema {
            file: source_name.to_string(),
            problem,
        });
    }
    let mut curves = Vec::new();
    for (index, m) in file.markups.iter().enumerate() {
        if m.kind != "Curve" {
            continue;
        }
        let label = format!("#{index} \"{}\"", m.name.as_deref().unwrap_or(""));
        let err_file = || source_name.to_string();
        let ras = match m.coordinate_system.as_deref() {
            None | Some("LPS") => false,
            Some("RAS") => true,
            Some(other) => {
                return Err(SlicerError::CoordinateSystem {
                    file: err_file(),
                    markup: label,
                    found: other.to_string(),
                });
            }
        };
        if let Some(units) = &m.coordinate_units {
            // Slicer writes either "mm" or a {"unit": "mm", ...} object in later schema versions.
            let unit = units
                .as_str()
                .map(str::to_string)
                .or_else(|| {
                    units
                        .get("unit")
                        .and_then(|u| u.as_str())
                        .map(str::to_string)
                })
                .unwrap_or_else(|| units.to_string());
            if unit != "mm" {
                return Err(SlicerError::Units {
                    file: err_file(),
                    markup: label,
                    found: unit,
                });
            }
        }
        let radius = m
            .measurements
            .iter()
            .find(|x| x.name.eq_ignore_ascii_case("radius"))
            .and_then(|x| x.control_point_values.as_ref())
            .ok_or_else(|| SlicerError::MissingRadius {
                file: err_file(),
                markup: label.clone(),
            })?;
        if radius.len() != m.control_points.len() {
            return Err(SlicerError::RadiusCount {
                file: err_file(),
                markup: label,
                points: m.control_points.len(),
                values: radius.len(),
            });
        }
        let mut points_mm: Vec<Point3<f64>> = Vec::with_capacity(radius.len());
        let mut radii_mm = Vec::with_capacity(radius.len());
        for (i, (cp, &r)) in m.control_points.iter().zip(radius).enumerate() {
            let bad = |problem: String| SlicerError::BadPoint {
                file: source_name.to_string(),
                markup: label.clone(),
                point: i,
                problem,
            };
            let pos = cp
                .position
                .as_ref()
                .ok_or_else(|| bad("no position".to_string()))?;
            if pos.len() != 3 {
                return Err(bad(format!(
                    "position has {} components, expected 3",
                    pos.len()
                )));
            }
            if let Some(v) = pos.iter().find(|v| !v.is_finite()) {
                return Err(bad(format!("position component {v} is not finite")));
            }
            if let Some(v) = pos.iter().find(|v| v.abs() > MAX_COORDINATE_MM) {
                return Err(bad(format!(
                    "position component {v:?} mm is outside the anatomical bounds (|coordinate| <= {MAX_COORDINATE_MM:?} mm)"
                )));
            }
            if !(r.is_finite() && r > 0.0 && r <= MAX_RADIUS_MM) {
                return Err(SlicerError::BadRadius {
                    file: err_file(),
                    markup: label,
                    point: i,
                    value: r,
                });
            }
            let p = if ras {
                Point3::new(-pos[0], -pos[1], pos[2])
            } else {
                Point3::new(pos[0], pos[1], pos[2])
            };
            // Drop exact duplicates of the previous point (zero-length segments).
            if points_mm.last().is_some_and(|q| (q - p).norm() < 1e-9) {
                continue;
            }
            points_mm.push(p);
            radii_mm.push(r);
        }
        if points_mm.len() < 2 {
            return Err(SlicerError::TooFewPoints {
                file: err_file(),
                markup: label,
                count: points_mm.len(),
            });
        }
        curves.push(Curve {
            name: m.name.clone().unwrap_or_default(),
            source: source_name.to_string(),
            points_mm,
            radii_mm,
        });
    }
    if curves.is_empty() {
        let found: Vec<&str> = file.markups.iter().map(|m| m.kind.as_str()).collect();
        return Err(SlicerError::NoCurve {
            file: source_name.to_string(),
            found: if found.is_empty() {
                "none".to_string()
            } else {
                found.join(", ")
            },
        });
    }
    Ok(curves)
}

/// Reads and parses one markups file.
pub fn read_markups(path: impl AsRef<Path>) -> Result<Vec<Curve>, SlicerError> {
    let path = path.as_ref();
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| SlicerError::Io {
        file: name.clone(),
        message: e.to_string(),
    })?;
    parse_markups(&text, &name)
}

/// A branch name from a markup name or file stem: lower case, non-alphanumerics as `_`.
pub fn branch_name_from(text: &str) -> String {
    let stem = text
        .strip_suffix(".mrk.json")
        .or_else(|| text.strip_suffix(".json"))
        .unwrap_or(text);
    let stem = Path::new(stem)
        .file_name()
        .and_then(|s| s.to_str())
        .unwrap_or(stem);
    let mut out: String = stem
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect();
    while out.contains("__") {
        out = out.replace("__", "_");
    }
    out.trim_matches('_').to_string()
}

/// Links named curves into branches (see the module docs): the first is the root, every later one
/// takes off from an earlier one, chosen by the standard topology where the names are standard
/// and by the sibling-aware nearest rule otherwise.
pub fn curves_to_branches(curves: Vec<(String, Curve)>) -> Result<Vec<Branch>, SlicerError> {
    if curves.is_empty() {
        return Err(SlicerError::Empty);
    }
    let mut branches: Vec<Branch> = Vec::with_capacity(curves.len());
    for (name, mut curve) in curves {
        if branches.iter().any(|b| b.name == name) {
            return Err(SlicerError::DuplicateName {
                file: curve.source,
                branch: name,
            });
        }
        if branches.is_empty() {
            branches.push(Branch {
                name,
                parent: None,
                takeoff_mm: 0.0,
                points_mm: curve.points_mm,
                radii_mm: curve.radii_mm,
            });
            continue;
        }
        let standard: Vec<usize> = names::standard_parents(&name)
            .unwrap_or(&[])
            .iter()
            .filter_map(|p| branches.iter().position(|b| b.name == *p))
            .collect();
        let by_standard = !standard.is_empty();
        let candidates: Vec<usize> = if by_standard {
            standard
        } else {
            (0..branches.len()).collect()
        };
        let first = hits_on(&branches, &candidates, &curve.points_mm[0]);
        let last = hits_on(
            &branches,
            &candidates,
            curve.points_mm.last().unwrap_or(&curve.points_mm[0]),
        );
        let nearest = |hits: &[Hit]| {
            hits.iter()
                .map(|h| h.distance_mm)
                .fold(f64::INFINITY, f64::min)
        };
        let hits = if nearest(&last) < nearest(&first) {
            curve.points_mm.reverse();
            curve.radii_mm.reverse();
            last
        } else {
            first
        };
        let inside: Vec<&Hit> = hits
            .iter()
            .filter(|h| h.distance_mm <= h.radius_mm)
            .collect();
        let chosen = if by_standard {
            // Candidates are in the order of `standard_parents`; `min_by` keeps the first of equals.
            inside
                .iter()
                .min_by(|a, b| a.distance_mm.total_cmp(&b.distance_mm))
                .copied()
        } else {
            inside
                .iter()
                .min_by(|a, b| {
                    let own_start = |h: &Hit| h.arclength_mm <= branches[h.branch].radii_mm[0];
                    own_start(a)
                        .cmp(&own_start(b))
                        .then(a.distance_mm.total_cmp(&b.distance_mm))
                        .then_with(|| branches[a.branch].name.cmp(&branches[b.branch].name))
                })
                .copied()
        };
        let Some(hit) = chosen else {
            let near = hits
                .iter()
                .min_by(|a, b| a.distance_mm.total_cmp(&b.distance_mm))
                .expect("at least one candidate");
            return Err(SlicerError::Detached {
                file: curve.source,
                branch: name,
                nearest: branches[near.branch].name.clone(),
                distance_mm: near.distance_mm,
                radius_mm: near.radius_mm,
            });
        };
        let (parent, takeoff_mm) = (branches[hit.branch].name.clone(), hit.arclength_mm);
        branches.push(Branch {
            name,
            parent: Some(parent),
            takeoff_mm,
            points_mm: curve.points_mm,
            radii_mm: curve.radii_mm,
        });
    }
    Ok(branches)
}

#[derive(Debug, Clone, Copy)]
struct Hit {
    branch: usize,
    arclength_mm: f64,
    distance_mm: f64,
    radius_mm: f64,
}

/// The closest centerline point of each candidate branch (brute force: imports are small and
/// one-off), in the candidates' order.
fn hits_on(branches: &[Branch], candidates: &[usize], p: &Point3<f64>) -> Vec<Hit> {
    candidates
        .iter()
        .map(|&bi| {
            let b = &branches[bi];
            let mut best = Hit {
                branch: bi,
                arclength_mm: 0.0,
                distance_mm: f64::INFINITY,
                radius_mm: 0.0,
            };
            let mut s = 0.0;
            for (j, w) in b.points_mm.windows(2).enumerate() {
                let ab = w[1] - w[0];
                let len = ab.norm();
                let t = if len > 0.0 {
                    ((p - w[0]).dot(&ab) / (len * len)).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let d = (w[0] + ab * t - p).norm();
                if d < best.distance_mm {
                    best = Hit {
                        branch: bi,
                        arclength_mm: s + t * len,
                        distance_mm: d,
                        radius_mm: b.radii_mm[j] + (b.radii_mm[j + 1] - b.radii_mm[j]) * t,
                    };
                }
                s += len;
            }
            best
        })
        .collect()
}

/// Something an import accepted that is probably not what was meant ([`import_warnings`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ImportWarning {
    /// A branch name that is not one of [`names::ALL`].
    #[error(
        "branch \"{branch}\" is not a standard branch name{}",
        match suggestion {
            Some(s) => format!(" (did you mean \"{s}\"?)"),
            None => String::new(),
        }
    )]
    UnknownName {
        /// The name as imported.
        branch: String,
        /// The closest standard name, if one is close: the same letters up to case and
        /// separators, a spelled-out or common abbreviated name (`right_common_carotid`,
        /// `lcia`), or a name of 6 or more letters at most two edits from a standard one.
        suggestion: Option<&'static str>,
    },
    /// Standard branches that no curve is named after.
    #[error(
        "standard branches missing: {} (a vessel tree needs at least right_common_femoral, \
         descending_thoracic_aorta, rcca, rica, lcca and lica; otherwise a centerline set is written)",
        missing.join(", ")
    )]
    MissingStandard {
        /// The missing names, in the order of [`names::ALL`].
        missing: Vec<&'static str>,
    },
    /// A right/left pair on the wrong sides: in LPS the left branch lies at larger x.
    #[error(
        "\"{left}\" (mean x {left_x_mm:.1} mm) lies to the right of \"{right}\" (mean x \
         {right_x_mm:.1} mm), but in LPS x grows towards the patient's left: the anatomy looks \
         mirrored; check the files' coordinateSystem (RAS coordinates labelled LPS?)"
    )]
    Mirrored {
        /// The right branch's name.
        right: &'static str,
        /// The left branch's name.
        left: &'static str,
        /// Mean x of the right branch's points, LPS mm.
        right_x_mm: f64,
        /// Mean x of the left branch's points, LPS mm.
        left_x_mm: f64,
    },
}

/// Checks imported branches for what is accepted but probably wrong: non-standard names (with a
/// suggestion), missing standard branches, and right/left pairs ([`names::RIGHT_LEFT_PAIRS`])
/// whose left branch does not lie at larger x than the right one (mean x of the points). The
/// warnings come in that order, names in branch order, pairs in the order of the table.
pub fn import_warnings(branches: &[Branch]) -> Vec<ImportWarning> {
    let mut out = Vec::new();
    for b in branches {
        if !names::ALL.contains(&b.name.as_str()) {
            out.push(ImportWarning::UnknownName {
                branch: b.name.clone(),
                suggestion: closest_standard_name(&b.name),
            });
        }
    }
    let missing: Vec<&'static str> = names::ALL
        .iter()
        .copied()
        .filter(|n| !branches.iter().any(|b| b.name == *n))
        .collect();
    if !missing.is_empty() {
        out.push(ImportWarning::MissingStandard { missing });
    }
    let mean_x = |name: &str| {
        branches
            .iter()
            .find(|b| b.name == name)
            .map(|b| b.points_mm.iter().map(|p| p.x).sum::<f64>() / b.points_mm.len().max(1) as f64)
    };
    for (right, left) in names::RIGHT_LEFT_PAIRS {
        if let (Some(right_x_mm), Some(left_x_mm)) = (mean_x(right), mean_x(left))
            && left_x_mm <= right_x_mm
        {
            out.push(ImportWarning::Mirrored {
                right,
                left,
                right_x_mm,
                left_x_mm,
            });
        }
    }
    out
}

/// Spelled-out names of the abbreviated standard branches (after [`normalize_name`], without a
/// trailing `_artery`).
const ALIASES: [(&str, &str); 18] = [
    ("rcia", names::RIGHT_COMMON_ILIAC),
    ("reia", names::RIGHT_EXTERNAL_ILIAC),
    ("rcfa", names::RIGHT_COMMON_FEMORAL),
    ("lcia", names::LEFT_COMMON_ILIAC),
    ("leia", names::LEFT_EXTERNAL_ILIAC),
    ("lcfa", names::LEFT_COMMON_FEMORAL),
    ("brachiocephalic", names::BCT),
    ("brachiocephalic_trunk", names::BCT),
    ("right_subclavian", names::RSA),
    ("right_common_carotid", names::RCCA),
    ("right_internal_carotid", names::RICA),
    ("right_external_carotid", names::RECA),
    ("left_subclavian", names::LSA),
    ("left_common_carotid", names::LCCA),
    ("left_internal_carotid", names::LICA),
    ("left_external_carotid", names::LECA),
    ("descending_aorta", names::DESCENDING_AORTA),
    ("thoracic_aorta", names::DESCENDING_AORTA),
];

/// Lower case, runs of non-alphanumerics as one `_`, no leading or trailing `_`.
fn normalize_name(name: &str) -> String {
    let mut out = String::with_capacity(name.len());
    for c in name.chars() {
        if c.is_ascii_alphanumeric() {
            out.push(c.to_ascii_lowercase());
        } else if !out.ends_with('_') {
            out.push('_');
        }
    }
    out.trim_matches('_').to_string()
}

/// The standard name `name` was probably meant to be (see [`ImportWarning::UnknownName`]).
pub fn closest_standard_name(name: &str) -> Option<&'static str> {
    let n = normalize_name(name);
    let n = n.strip_suffix("_artery").unwrap_or(&n);
    if let Some(s) = names::ALL.iter().find(|s| **s == n) {
        return Some(s);
    }
    if let Some((_, s)) = ALIASES.iter().find(|(alias, _)| *alias == n) {
        return Some(s);
    }
    // Two edits catch a typo in a spelled-out name. Not in the 3-4 letter abbreviations: there
    // one letter is another vessel (`lcia` is the left common iliac, one edit from `lcca`).
    if n.len() < 6 {
        return None;
    }
    names::ALL
        .iter()
        .filter(|s| s.len() >= 6)
        .map(|s| (edit_distance(n, s), *s))
        .filter(|(d, _)| *d <= 2)
        .min_by_key(|(d, _)| *d)
        .map(|(_, s)| s)
}

/// Levenshtein distance (bytes; names are ASCII after [`normalize_name`]).
fn edit_distance(a: &str, b: &str) -> usize {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.iter().enumerate() {
        let mut diag = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let next = (row[j + 1] + 1)
                .min(row[j] + 1)
                .min(diag + usize::from(ca != cb));
            diag = row[j + 1];
            row[j + 1] = next;
        }
    }
    row[b.len()]
}

/// A set of centerline branches that is not (yet) a whole tree: the output of `hmmarl vessel
/// import` when the curves do not make up a full femoral-to-ICA vasculature (e.g. a neck or a
/// body scan), and an input of `hmmarl vessel fuse`. JSON:
/// `{"format": "hmmarl-centerlines", "version": 1, "coordinate_system": "LPS", "units": "mm",
/// "name": "...", "branches": [<branch objects as in the vessel-tree format>]}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CenterlineSet {
    /// Always `"hmmarl-centerlines"`.
    pub format: String,
    /// Format version, 1.
    pub version: u64,
    /// Always `"LPS"`.
    pub coordinate_system: String,
    /// Always `"mm"`.
    pub units: String,
    /// Name of the scan.
    pub name: String,
    /// Branches, parents before children; the first is the root.
    pub branches: Vec<Branch>,
}

/// `format` value of a [`CenterlineSet`] file.
pub const CENTERLINES_FORMAT: &str = "hmmarl-centerlines";

impl CenterlineSet {
    /// Wraps branches.
    pub fn new(name: impl Into<String>, branches: Vec<Branch>) -> Self {
        CenterlineSet {
            format: CENTERLINES_FORMAT.to_string(),
            version: 1,
            coordinate_system: "LPS".to_string(),
            units: "mm".to_string(),
            name: name.into(),
            branches,
        }
    }

    /// Pretty JSON with a trailing newline.
    pub fn to_json_string(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).unwrap_or_default();
        s.push('\n');
        s
    }

    /// Parses a centerline-set file, checking its header fields.
    pub fn from_json_str(text: &str, source_name: &str) -> Result<CenterlineSet, SlicerError> {
        let json_err = |line: usize, column: usize, message: String| SlicerError::Json {
            file: source_name.to_string(),
            line,
            column,
            message,
        };
        let set: CenterlineSet = serde_json::from_str(text)
            .map_err(|e| json_err(e.line(), e.column(), e.to_string()))?;
        if set.format != CENTERLINES_FORMAT
            || set.version != 1
            || set.coordinate_system != "LPS"
            || set.units != "mm"
        {
            return Err(json_err(
                0,
                0,
                format!(
                    "header is format \"{}\" version {} {} {}, expected \"{CENTERLINES_FORMAT}\" version 1 LPS mm",
                    set.format, set.version, set.coordinate_system, set.units
                ),
            ));
        }
        Ok(set)
    }
}
