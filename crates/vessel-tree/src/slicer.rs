//! Import of centerlines exported by 3D Slicer's VMTK "Extract Centerline" module as markups
//! curve JSON (`*.mrk.json`, schema `markups-schema-v1.0.0`, also accepting later 1.x schemas).
//!
//! # What is read
//!
//! A markups file holds a `markups` array; each entry of `"type": "Curve"` becomes one centerline
//! curve: the `position` of every control point (mm) and the per-point `Radius` measurement
//! (`measurements[] { "name": "Radius", "controlPointValues": [...] }`, one value per control
//! point). `coordinateSystem` may be `"LPS"` (Slicer's file default, also assumed when the field
//! is absent) or `"RAS"`, which is converted to LPS by negating x and y; `coordinateUnits` must be
//! `"mm"` if present. Other fields (display, orientation, labels) are ignored.
//!
//! # From curves to branches
//!
//! [`curves_to_branches`] takes named curves in order; the first becomes the root and every later
//! curve is attached to the earlier curve whose centerline passes closest to one of its ends:
//! if the curve's last point is the closer end, the curve is reversed (VMTK may write a branch
//! from outlet to inlet), so every branch runs away from its parent. The take-off is the arc
//! length of the closest point on the parent. The curve's first point must lie inside the
//! parent's lumen there (distance <= parent radius); otherwise the import fails with
//! [`SlicerError::Detached`], naming the curve and the distance. Consecutive duplicate points
//! (which VMTK emits at junctions) are dropped. The result is plain branches: standard names are
//! up to the caller (the CLI names each file's curve), and a full tree additionally needs an
//! insertion and regions ([`crate::generator::default_insertion`],
//! [`crate::generator::standard_regions`]).
//!
//! Curves are expected as VMTK's branch-split output (each branch starts at its bifurcation);
//! overlapping inlet-to-outlet centerlines would attach at the inlet and duplicate the trunk.

use std::path::Path;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::model::Branch;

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
    /// A radius that is not a positive finite number.
    #[error(
        "{file}: markup {markup} control point {point}: radius {value} mm is not a positive finite number"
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
    /// A curve does not start (or end) inside any earlier curve's lumen.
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
    #[serde(default)]
    markups: Vec<Markup>,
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
            if !(r.is_finite() && r > 0.0) {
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
/// takes off from the earlier branch closest to one of its ends.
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
        let first = closest_on(&branches, &curve.points_mm[0]);
        let last = closest_on(
            &branches,
            curve.points_mm.last().unwrap_or(&curve.points_mm[0]),
        );
        let hit = if last.distance_mm < first.distance_mm {
            curve.points_mm.reverse();
            curve.radii_mm.reverse();
            last
        } else {
            first
        };
        if hit.distance_mm > hit.radius_mm {
            return Err(SlicerError::Detached {
                file: curve.source,
                branch: name,
                nearest: branches[hit.branch].name.clone(),
                distance_mm: hit.distance_mm,
                radius_mm: hit.radius_mm,
            });
        }
        branches.push(Branch {
            name,
            parent: Some(branches[hit.branch].name.clone()),
            takeoff_mm: hit.arclength_mm,
            points_mm: curve.points_mm,
            radii_mm: curve.radii_mm,
        });
    }
    Ok(branches)
}

struct Hit {
    branch: usize,
    arclength_mm: f64,
    distance_mm: f64,
    radius_mm: f64,
}

/// Closest centerline point over all branches (brute force: imports are small and one-off).
fn closest_on(branches: &[Branch], p: &Point3<f64>) -> Hit {
    let mut best = Hit {
        branch: 0,
        arclength_mm: 0.0,
        distance_mm: f64::INFINITY,
        radius_mm: 0.0,
    };
    for (bi, b) in branches.iter().enumerate() {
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
    }
    best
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
