//! The robot model: which firmware axis drives which device, steps per unit, soft limits, the
//! carriage gap, speed and acceleration limits, link settings.
//!
//! The file format (TOML, strict: unknown fields are errors, units are in the field names) is
//! specified in `assets/robot/README.md`. Parsing takes text, not a path, so it can be tested on
//! literal strings; [`RobotModel::load`] is the thin file wrapper.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::Deserialize;

/// One of the robot's four driven degrees of freedom.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Axis {
    /// Guidewire translation (mm): the wire carriage moving along the lead screw.
    WireTranslation,
    /// Guidewire rotation (degrees): the wire carriage's hollow-shaft stepper.
    WireRotation,
    /// Catheter translation (mm): the catheter carriage moving along the lead screw.
    CatheterTranslation,
    /// Catheter rotation (degrees): the catheter carriage's hollow-shaft stepper.
    CatheterRotation,
}

impl Axis {
    /// All four axes in the fixed order used by every `[f64; 4]` in this crate.
    pub const ALL: [Axis; 4] = [
        Axis::WireTranslation,
        Axis::WireRotation,
        Axis::CatheterTranslation,
        Axis::CatheterRotation,
    ];

    /// Index of this axis in `[T; 4]` arrays.
    pub fn index(self) -> usize {
        match self {
            Axis::WireTranslation => 0,
            Axis::WireRotation => 1,
            Axis::CatheterTranslation => 2,
            Axis::CatheterRotation => 3,
        }
    }

    /// True for the translation axes (mm), false for rotation axes (degrees).
    pub fn is_linear(self) -> bool {
        matches!(self, Axis::WireTranslation | Axis::CatheterTranslation)
    }

    /// The unit of positions on this axis ("mm" or "deg").
    pub fn unit(self) -> &'static str {
        if self.is_linear() { "mm" } else { "deg" }
    }

    /// Kebab-case name used on the command line and in messages.
    pub fn name(self) -> &'static str {
        match self {
            Axis::WireTranslation => "wire-translation",
            Axis::WireRotation => "wire-rotation",
            Axis::CatheterTranslation => "catheter-translation",
            Axis::CatheterRotation => "catheter-rotation",
        }
    }
}

impl fmt::Display for Axis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An axis name that is not one of the four.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown axis `{0}` (expected wire-translation, wire-rotation, catheter-translation or catheter-rotation)"
)]
pub struct UnknownAxis(pub String);

impl FromStr for Axis {
    type Err = UnknownAxis;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Axis::ALL
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| UnknownAxis(s.to_string()))
    }
}

/// Firmware dialect spoken on the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DialectKind {
    /// Marlin 2.x: numbered, checksummed lines, one `ok` per line.
    Marlin,
    /// Klipper's virtual serial port (no line numbers). Reserved: not implemented yet.
    Klipper,
}

/// Positioning mode the driver puts the firmware in during the handshake.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DistanceMode {
    /// G91: every G1 carries the displacement (the study's choice).
    Relative,
    /// G90: every G1 carries the absolute target.
    Absolute,
}

/// Limits and scaling of one axis in the axis's own unit (mm or degrees).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisSpec {
    /// Firmware axis letter (X, Y, Z, A, B, C, U, V, W, I, J, K).
    pub letter: char,
    /// Microsteps per unit (M92).
    pub steps_per_unit: f64,
    /// Lower soft limit.
    pub min: f64,
    /// Upper soft limit.
    pub max: f64,
    /// Maximum speed in units per second (M203).
    pub max_speed_per_s: f64,
    /// Maximum acceleration in units per second squared (M201).
    pub max_acceleration_per_s2: f64,
    /// Translation axes only: screw coordinate (mm) of the axis's zero, for the gap check.
    pub screw_origin_mm: f64,
    /// Homing speed (mm/s) used by G28; 0 for axes without an endstop.
    pub homing_speed_per_s: f64,
}

impl AxisSpec {
    /// One microstep in units.
    pub fn microstep(&self) -> f64 {
        1.0 / self.steps_per_unit
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TranslationFile {
    letter: String,
    steps_per_mm: f64,
    min_mm: f64,
    max_mm: f64,
    max_speed_mm_per_s: f64,
    max_acceleration_mm_per_s2: f64,
    screw_origin_mm: f64,
    homing_speed_mm_per_s: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RotationFile {
    letter: String,
    steps_per_deg: f64,
    min_deg: f64,
    max_deg: f64,
    max_speed_deg_per_s: f64,
    max_acceleration_deg_per_s2: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    name: String,
    dialect: DialectKind,
    baud_rate: u32,
    distance_mode: DistanceMode,
    min_carriage_gap_mm: f64,
    travel_acceleration_mm_per_s2: f64,
    wire_translation: TranslationFile,
    wire_rotation: RotationFile,
    catheter_translation: TranslationFile,
    catheter_rotation: RotationFile,
}

/// The validated robot model.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotModel {
    /// Free-form name, printed by `hmmarl robot check`.
    pub name: String,
    /// Firmware dialect.
    pub dialect: DialectKind,
    /// Serial baud rate (ignored by USB CDC boards, used by UART boards).
    pub baud_rate: u32,
    /// G90 or G91.
    pub distance_mode: DistanceMode,
    /// Minimum distance (mm, along the screw) between the wire carriage, which sits behind, and
    /// the catheter carriage in front of it.
    pub min_carriage_gap_mm: f64,
    /// Marlin's travel acceleration (M204 T) that caps every move's path acceleration.
    pub travel_acceleration_mm_per_s2: f64,
    /// Per-axis specification, indexed by [`Axis::index`].
    pub axes: [AxisSpec; 4],
}

/// Why a robot model could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The file could not be read.
    // The OS error is part of the message and deliberately not a `source`: error reporters
    // that print the chain (anyhow's `{:#}`) would print it twice.
    #[error("cannot read robot model {path}: {reason}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        reason: std::io::Error,
    },
    /// TOML syntax error, unknown or missing field, wrong type.
    #[error("robot model {origin}: {message}")]
    Parse {
        /// Where the text came from, as the caller named it (a file name, or
        /// `<built-in study robot>` for the compiled-in model).
        origin: String,
        /// `line L, column C: ` (when the parser knows where) and what is wrong, in the
        /// file's terms (tables, numbers), not the loader's Rust types.
        message: String,
    },
    /// A field has a value that makes no sense.
    #[error("robot model {origin}: field `{field}` {reason}")]
    Invalid {
        /// Where the text came from, as the caller named it (a file name, or
        /// `<built-in study robot>` for the compiled-in model).
        origin: String,
        /// Dotted field path, e.g. `wire_translation.steps_per_mm`.
        field: String,
        /// What is wrong.
        reason: String,
    },
}

const AXIS_LETTERS: &str = "XYZABCUVWIJK";

/// One line for a TOML error: where (line and column, once) and what, without toml's source
/// excerpt (several lines) and in the file's terms.
fn toml_message(text: &str, e: &toml::de::Error) -> String {
    let what = in_file_terms(e.message());
    // A missing field's span is the whole enclosing table, often the whole file: its start
    // (line 1, column 1) would point at something unrelated.
    let located = e
        .span()
        .filter(|s| !(what.starts_with("missing field") && s.start == 0));
    match located {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
            format!("line {line}, column {column}: {what}")
        }
        None => what,
    }
}

/// Rewrites serde's expectations, which name the loader's Rust types (`expected struct
/// TranslationFile`, `expected f64`), in the terms of the TOML file being edited.
pub(crate) fn in_file_terms(message: &str) -> String {
    let words: Vec<&str> = message.split(' ').collect();
    let mut out: Vec<String> = Vec::with_capacity(words.len());
    let mut i = 0;
    while i < words.len() {
        let w = words[i];
        let core = w.trim_end_matches([',', '.', ';', ')']);
        let tail = &w[core.len()..];
        let replaced = match core {
            "struct" | "enum" if i + 1 < words.len() => {
                let next = words[i + 1];
                let name = next.trim_end_matches([',', '.', ';', ')']);
                let tail = &next[name.len()..];
                i += 2;
                let term = if core == "struct" {
                    "a table"
                } else {
                    "a name in quotes"
                };
                out.push(format!("{term}{tail}"));
                continue;
            }
            "f32" | "f64" => "a number",
            "u8" | "u16" | "u32" | "u64" | "u128" | "usize" => "a whole number >= 0",
            "i8" | "i16" | "i32" | "i64" | "i128" | "isize" => "a whole number",
            "sequence" => "array",
            "map" => "table",
            _ => {
                out.push(w.to_string());
                i += 1;
                continue;
            }
        };
        out.push(format!("{replaced}{tail}"));
        i += 1;
    }
    out.join(" ")
}

impl RobotModel {
    /// Reads and validates a model file.
    pub fn load(path: &Path) -> Result<RobotModel, ModelError> {
        let text = std::fs::read_to_string(path).map_err(|reason| ModelError::Io {
            path: path.to_path_buf(),
            reason,
        })?;
        RobotModel::parse(&text, &path.display().to_string())
    }

    /// Parses and validates model text; `origin` names the source in error messages.
    pub fn parse(text: &str, origin: &str) -> Result<RobotModel, ModelError> {
        let file: ModelFile = toml::from_str(text).map_err(|e| ModelError::Parse {
            origin: origin.to_string(),
            message: toml_message(text, &e),
        })?;
        let invalid = |field: &str, reason: String| ModelError::Invalid {
            origin: origin.to_string(),
            field: field.to_string(),
            reason,
        };
        let letter = |field: &str, s: &str| -> Result<char, ModelError> {
            let mut chars = s.chars();
            match (chars.next(), chars.next()) {
                (Some(c), None) if AXIS_LETTERS.contains(c) => Ok(c),
                _ => Err(invalid(
                    field,
                    format!("is `{s}`, expected one Marlin axis letter of {AXIS_LETTERS}"),
                )),
            }
        };
        let translation = |key: &str, t: &TranslationFile| -> Result<AxisSpec, ModelError> {
            Ok(AxisSpec {
                letter: letter(&format!("{key}.letter"), &t.letter)?,
                steps_per_unit: t.steps_per_mm,
                min: t.min_mm,
                max: t.max_mm,
                max_speed_per_s: t.max_speed_mm_per_s,
                max_acceleration_per_s2: t.max_acceleration_mm_per_s2,
                screw_origin_mm: t.screw_origin_mm,
                homing_speed_per_s: t.homing_speed_mm_per_s,
            })
        };
        let rotation = |key: &str, r: &RotationFile| -> Result<AxisSpec, ModelError> {
            Ok(AxisSpec {
                letter: letter(&format!("{key}.letter"), &r.letter)?,
                steps_per_unit: r.steps_per_deg,
                min: r.min_deg,
                max: r.max_deg,
                max_speed_per_s: r.max_speed_deg_per_s,
                max_acceleration_per_s2: r.max_acceleration_deg_per_s2,
                screw_origin_mm: 0.0,
                homing_speed_per_s: 0.0,
            })
        };
        let axes = [
            translation("wire_translation", &file.wire_translation)?,
            rotation("wire_rotation", &file.wire_rotation)?,
            translation("catheter_translation", &file.catheter_translation)?,
            rotation("catheter_rotation", &file.catheter_rotation)?,
        ];
        for axis in Axis::ALL {
            let spec = &axes[axis.index()];
            let key = axis.name().replace('-', "_");
            let u = axis.unit();
            let positive = [
                (format!("steps_per_{u}"), spec.steps_per_unit),
                (format!("max_speed_{u}_per_s"), spec.max_speed_per_s),
                (
                    format!("max_acceleration_{u}_per_s2"),
                    spec.max_acceleration_per_s2,
                ),
            ];
            for (field, value) in positive {
                if !(value.is_finite() && value > 0.0) {
                    return Err(invalid(
                        &format!("{key}.{field}"),
                        format!("is {value}, expected a finite number > 0"),
                    ));
                }
            }
            if !(spec.min.is_finite() && spec.max.is_finite() && spec.min < spec.max) {
                return Err(invalid(
                    &format!("{key}.min_{u}"),
                    format!(
                        "is {} with max_{u} = {}, expected finite min < max",
                        spec.min, spec.max
                    ),
                ));
            }
            if axis.is_linear()
                && !(spec.homing_speed_per_s.is_finite() && spec.homing_speed_per_s > 0.0)
            {
                return Err(invalid(
                    &format!("{key}.homing_speed_mm_per_s"),
                    format!("is {}, expected > 0", spec.homing_speed_per_s),
                ));
            }
            if !spec.screw_origin_mm.is_finite() {
                return Err(invalid(
                    &format!("{key}.screw_origin_mm"),
                    "is not finite".into(),
                ));
            }
            for other in Axis::ALL {
                if other.index() < axis.index() && axes[other.index()].letter == spec.letter {
                    return Err(invalid(
                        &format!("{key}.letter"),
                        format!("`{}` is already used by {other}", spec.letter),
                    ));
                }
            }
        }
        if !(file.min_carriage_gap_mm.is_finite() && file.min_carriage_gap_mm >= 0.0) {
            return Err(invalid(
                "min_carriage_gap_mm",
                format!("is {}, expected >= 0", file.min_carriage_gap_mm),
            ));
        }
        if !(file.travel_acceleration_mm_per_s2.is_finite()
            && file.travel_acceleration_mm_per_s2 > 0.0)
        {
            return Err(invalid(
                "travel_acceleration_mm_per_s2",
                format!("is {}, expected > 0", file.travel_acceleration_mm_per_s2),
            ));
        }
        if file.baud_rate == 0 {
            return Err(invalid("baud_rate", "is 0".into()));
        }
        if file.dialect == DialectKind::Klipper {
            return Err(invalid(
                "dialect",
                "is `klipper`, which is reserved but not implemented; use `marlin`".into(),
            ));
        }
        let model = RobotModel {
            name: file.name,
            dialect: file.dialect,
            baud_rate: file.baud_rate,
            distance_mode: file.distance_mode,
            min_carriage_gap_mm: file.min_carriage_gap_mm,
            travel_acceleration_mm_per_s2: file.travel_acceleration_mm_per_s2,
            axes,
        };
        // Both carriages at their home (minimum) positions must respect the gap, otherwise
        // homing itself would crash them.
        let home = [model.axes[0].min, 0.0, model.axes[2].min, 0.0];
        if model.carriage_gap_mm(&home) < model.min_carriage_gap_mm {
            return Err(invalid(
                "min_carriage_gap_mm",
                format!(
                    "is {} but the carriages at their minimum positions are only {} mm apart",
                    model.min_carriage_gap_mm,
                    model.carriage_gap_mm(&home)
                ),
            ));
        }
        Ok(model)
    }

    /// The spec of one axis.
    pub fn axis(&self, axis: Axis) -> &AxisSpec {
        &self.axes[axis.index()]
    }

    /// Distance (mm, along the screw) from the wire carriage to the catheter carriage for axis
    /// positions `position` (units, indexed by [`Axis::index`]).
    pub fn carriage_gap_mm(&self, position: &[f64; 4]) -> f64 {
        let wire = self.axes[0].screw_origin_mm + position[0];
        let catheter = self.axes[2].screw_origin_mm + position[2];
        catheter - wire
    }

    /// The study's robot, built in (same content as `assets/robot/study-robot.toml`).
    pub fn study_robot() -> RobotModel {
        RobotModel::parse(STUDY_ROBOT_TOML, "<built-in study robot>")
            .expect("the built-in study robot model is valid")
    }
}

/// The text of `assets/robot/study-robot.toml`, compiled in so tests and the CLI have a default.
pub const STUDY_ROBOT_TOML: &str = include_str!("../../../assets/robot/study-robot.toml");

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn study_robot_has_the_papers_scaling() {
        let m = RobotModel::study_robot();
        assert_eq!(m.axis(Axis::WireTranslation).steps_per_unit, 1600.0);
        assert!((m.axis(Axis::WireRotation).steps_per_unit - 200.0 * 16.0 / 360.0).abs() < 1e-5);
        assert_eq!(m.axis(Axis::WireTranslation).letter, 'X');
        assert_eq!(m.axis(Axis::WireRotation).letter, 'A');
        assert_eq!(m.axis(Axis::CatheterTranslation).letter, 'Y');
        assert_eq!(m.axis(Axis::CatheterRotation).letter, 'B');
    }

    #[test]
    fn unknown_field_is_rejected_with_its_name() {
        let text = STUDY_ROBOT_TOML.replace("baud_rate =", "baud_rate_typo = 1\nbaud_rate =");
        let err = RobotModel::parse(&text, "x.toml").unwrap_err().to_string();
        assert!(err.contains("baud_rate_typo"), "{err}");
        assert!(err.contains("x.toml"), "{err}");
    }

    #[test]
    fn duplicate_letter_is_rejected() {
        let text = STUDY_ROBOT_TOML.replacen("letter = \"A\"", "letter = \"X\"", 1);
        let err = RobotModel::parse(&text, "x.toml").unwrap_err().to_string();
        assert!(err.contains("wire_rotation.letter"), "{err}");
    }

    #[test]
    fn negative_steps_are_rejected() {
        let text = STUDY_ROBOT_TOML.replacen("steps_per_mm = 1600.0", "steps_per_mm = -1.0", 1);
        let err = RobotModel::parse(&text, "x.toml").unwrap_err().to_string();
        assert!(err.contains("wire_translation.steps_per_mm"), "{err}");
    }

    #[test]
    fn type_errors_use_file_terms_not_loader_type_names() {
        let text = STUDY_ROBOT_TOML.replace("[wire_translation]", "wire_translation = 5\n[x]");
        let err = RobotModel::parse(&text, "m.toml").unwrap_err().to_string();
        let line = text
            .lines()
            .position(|l| l == "wire_translation = 5")
            .unwrap()
            + 1;
        assert_eq!(
            err,
            format!(
                "robot model m.toml: line {line}, column 20: invalid type: integer `5`, expected a table"
            )
        );
        let text = STUDY_ROBOT_TOML.replacen("steps_per_mm = 1600.0", "steps_per_mm = \"a\"", 1);
        let err = RobotModel::parse(&text, "m.toml").unwrap_err().to_string();
        assert!(err.ends_with("expected a number"), "{err}");
        assert!(!err.contains("f64") && !err.contains("File"), "{err}");
        let text = STUDY_ROBOT_TOML.replacen("baud_rate = 250000", "baud_rate = 1.5", 1);
        let err = RobotModel::parse(&text, "m.toml").unwrap_err().to_string();
        assert!(err.ends_with("expected a whole number >= 0"), "{err}");
        // One line, the location once.
        assert!(
            !err.contains('\n') && err.matches("line ").count() == 1,
            "{err}"
        );
    }

    #[test]
    fn missing_file_error_names_the_os_error_once() {
        let err = RobotModel::load("/nonexistent/robot.toml".as_ref()).unwrap_err();
        let chain = anyhow_like(&err);
        assert_eq!(chain.matches("No such file").count(), 1, "{chain}");
    }

    /// What anyhow's `{:#}` prints: the error and each source after `: `.
    fn anyhow_like(e: &dyn std::error::Error) -> String {
        let mut s = e.to_string();
        let mut cur = e.source();
        while let Some(c) = cur {
            s.push_str(&format!(": {c}"));
            cur = c.source();
        }
        s
    }

    #[test]
    fn axis_names_round_trip() {
        for a in Axis::ALL {
            assert_eq!(a.name().parse::<Axis>().unwrap(), a);
        }
        assert!("wire".parse::<Axis>().is_err());
    }
}
