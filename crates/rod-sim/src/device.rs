//! Device parameters (guidewire and guide catheter) and their TOML file format.
//!
//! The format is specified in `assets/devices/README.md`. Parsing is pure: it takes the text and
//! a name for error messages (the caller reads the file), and every error names the file, the
//! line and the field.

use serde::{Deserialize, Serialize};
use toml::Spanned;
use toml::de::{DeString, DeTable, DeValue};

/// Bending stiffness along one device.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stiffness {
    /// Bending stiffness EI of the shaft, N mm^2.
    pub shaft_bending_stiffness_n_mm2: f64,
    /// Bending stiffness EI of the soft distal section, N mm^2.
    pub tip_bending_stiffness_n_mm2: f64,
    /// Length of the soft distal section measured from the tip, mm.
    pub tip_section_length_mm: f64,
    /// Length over which EI blends linearly from tip to shaft value, mm (proximal of the soft
    /// section).
    pub transition_length_mm: f64,
}

/// Shape of the distal tip in its unloaded state: a planar circular bend.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TipShape {
    /// Total bend angle of the tip, degrees (0 for a straight tip; 180 for a J).
    pub bend_angle_deg: f64,
    /// Arc length of the bent section, mm.
    pub bend_length_mm: f64,
    /// Straight length between the distal end of the bend and the tip, mm.
    pub distal_straight_mm: f64,
}

/// Node spacing for this device (the simulator uses the finer of the two devices at every point).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Discretisation {
    /// Node spacing over the refined distal region, mm (at most 2 mm).
    pub tip_spacing_mm: f64,
    /// Length of the refined region measured from the tip, mm (must cover the bent section).
    pub refined_length_mm: f64,
    /// Node spacing along the shaft, mm (reached by a linear grading from the tip spacing).
    pub shaft_spacing_mm: f64,
}

/// One device.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeviceParams {
    /// Human-readable name.
    pub name: String,
    /// Usable length, mm (insertion is clipped at it).
    pub length_mm: f64,
    /// Outer diameter, mm (collision uses the outer device).
    pub outer_diameter_mm: f64,
    /// Inner (lumen) diameter, mm (0 for a wire).
    pub inner_diameter_mm: f64,
    /// Bending stiffness.
    pub stiffness: Stiffness,
    /// Tip shape.
    pub tip_shape: TipShape,
    /// Discretisation.
    pub discretisation: Discretisation,
}

/// The two devices of a set, and the wall they meet.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeviceSet {
    /// Free text describing the set and its sources.
    pub description: String,
    /// The inner device.
    pub guidewire: DeviceParams,
    /// The outer device.
    pub catheter: DeviceParams,
    /// The vessel wall the outer device touches (`[wall]`; absent: rigid,
    /// [`WallModel::RIGID`]; [`WallModel::arterial`] is the compliant arterial wall).
    #[serde(default = "WallModel::rigid")]
    pub wall: WallModel,
}

/// Which part of the vascular tree a lumen piece belongs to, for its wall's mechanics
/// ([`WallModel`]). Standard branch names map as [`WallClass::of_branch`] says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WallClass {
    /// Ascending, arch, descending thoracic and abdominal aorta.
    Aorta,
    /// Common and external iliac and common femoral arteries (the access route).
    Iliac,
    /// Brachiocephalic trunk and subclavian arteries.
    SupraAortic,
    /// Common, internal and external carotid arteries.
    Carotid,
    /// Anything else (non-standard names, analytic test tubes).
    Other,
}

impl WallClass {
    /// The class of a branch by its name: `*aort*` aorta; `*iliac*`, `*femoral*` iliac;
    /// `bct`, `*subclavian*`, `rsa`, `lsa`, `*brachiocephalic*` supra-aortic; `*carotid*` and
    /// `rcca`, `lcca`, `rica`, `lica`, `reca`, `leca` carotid; others `Other`.
    pub fn of_branch(name: &str) -> WallClass {
        let n = name.to_ascii_lowercase();
        if n.contains("aort") {
            WallClass::Aorta
        } else if n.contains("iliac") || n.contains("femoral") {
            WallClass::Iliac
        } else if matches!(n.as_str(), "bct" | "rsa" | "lsa")
            || n.contains("subclavian")
            || n.contains("brachiocephalic")
        {
            WallClass::SupraAortic
        } else if matches!(
            n.as_str(),
            "rcca" | "lcca" | "rica" | "lica" | "reca" | "leca"
        ) || n.contains("carotid")
        {
            WallClass::Carotid
        } else {
            WallClass::Other
        }
    }
}

/// The mechanics of one class of vessel wall: the wall yields radially under the outer device
/// with `stiffness_n_per_mm2` (N of reaction per mm of radial displacement per mm of contact
/// length) up to `max_displacement_fraction` of the local lumen radius, and is hard beyond.
/// Both 0: a rigid wall (the model before compliance).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallParams {
    /// Radial stiffness per mm of contact length, N/mm^2.
    pub stiffness_n_per_mm2: f64,
    /// Largest radial yield as a fraction of the lumen radius (0: rigid).
    pub max_displacement_fraction: f64,
}

impl WallParams {
    /// A rigid wall.
    pub const RIGID: WallParams = WallParams {
        stiffness_n_per_mm2: 0.0,
        max_displacement_fraction: 0.0,
    };

    /// Whether the wall yields at all.
    pub fn is_compliant(&self) -> bool {
        self.stiffness_n_per_mm2 > 0.0 && self.max_displacement_fraction > 0.0
    }
}

/// The vessel wall per [`WallClass`] (the `[wall]` table of a device file; a class left out of
/// the table is rigid). [`WallModel::arterial`] is the compliant arterial wall derived in the
/// crate README ("Compliant wall") from published distensibility, wall thickness and diameters;
/// [`WallModel::RIGID`] (the default) the model before compliance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default = "WallModel::rigid")]
pub struct WallModel {
    /// Aorta.
    pub aorta: WallParams,
    /// Iliac and femoral arteries.
    pub iliac: WallParams,
    /// Brachiocephalic trunk and subclavian arteries.
    pub supra_aortic: WallParams,
    /// Carotid arteries.
    pub carotid: WallParams,
    /// Other vessels.
    pub other: WallParams,
}

impl WallModel {
    /// Every wall rigid ([`WallModel::RIGID`], as a function for serde).
    pub fn rigid() -> Self {
        Self::RIGID
    }

    /// The compliant arterial wall (crate README, "Compliant wall").
    pub fn arterial() -> Self {
        // Line stiffness of a pressurised ring ovalised by a line load, (pi/2) p Ep / (p + Ep),
        // at 100 mmHg with the pressure-strain moduli of each region (README, "Compliant
        // wall"); the yield is capped at 0.3 of the radius (a modelling choice, 2-6x the
        // pulsatile wall motion).
        let wall = |k: f64| WallParams {
            stiffness_n_per_mm2: k,
            max_displacement_fraction: 0.3,
        };
        WallModel {
            aorta: wall(0.020),
            iliac: wall(0.023),
            supra_aortic: wall(0.023),
            carotid: wall(0.025),
            other: wall(0.023),
        }
    }
}

impl WallModel {
    /// Every wall rigid (the model before compliance, for comparisons).
    pub const RIGID: WallModel = WallModel {
        aorta: WallParams::RIGID,
        iliac: WallParams::RIGID,
        supra_aortic: WallParams::RIGID,
        carotid: WallParams::RIGID,
        other: WallParams::RIGID,
    };

    /// The parameters of a class.
    pub fn get(&self, class: WallClass) -> WallParams {
        match class {
            WallClass::Aorta => self.aorta,
            WallClass::Iliac => self.iliac,
            WallClass::SupraAortic => self.supra_aortic,
            WallClass::Carotid => self.carotid,
            WallClass::Other => self.other,
        }
    }

    /// Whether any class yields.
    pub fn is_compliant(&self) -> bool {
        self.classes().iter().any(WallParams::is_compliant)
    }

    /// The largest yield of any compliant class, as a fraction of the lumen radius (0 for a
    /// rigid wall): how far beyond the nominal lumen a device may press the wall.
    pub fn largest_yield_fraction(&self) -> f64 {
        self.classes()
            .iter()
            .filter(|w| w.is_compliant())
            .fold(0.0, |m, w| m.max(w.max_displacement_fraction))
    }

    /// Every class's wall, in [`WallClass`] order.
    fn classes(&self) -> [WallParams; 5] {
        [
            self.aorta,
            self.iliac,
            self.supra_aortic,
            self.carotid,
            self.other,
        ]
    }

    fn validate(&self) -> Result<(), InvalidValue> {
        for (name, w) in [
            ("aorta", self.aorta),
            ("iliac", self.iliac),
            ("supra_aortic", self.supra_aortic),
            ("carotid", self.carotid),
            ("other", self.other),
        ] {
            if !(w.stiffness_n_per_mm2.is_finite() && w.stiffness_n_per_mm2 >= 0.0) {
                return Err(InvalidValue {
                    path: vec![name, "stiffness_n_per_mm2"],
                    message: format!(
                        "`{name}.stiffness_n_per_mm2` must be finite and >= 0, got {}",
                        w.stiffness_n_per_mm2
                    ),
                });
            }
            if !(w.max_displacement_fraction.is_finite()
                && (0.0..=1.0).contains(&w.max_displacement_fraction))
            {
                return Err(InvalidValue {
                    path: vec![name, "max_displacement_fraction"],
                    message: format!(
                        "`{name}.max_displacement_fraction` must be in [0, 1], got {}",
                        w.max_displacement_fraction
                    ),
                });
            }
        }
        Ok(())
    }
}

/// Which device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum DeviceId {
    /// The guidewire (inner device).
    Guidewire = 0,
    /// The guide catheter (outer device).
    Catheter = 1,
}

impl DeviceId {
    /// Both devices in index order.
    pub const ALL: [DeviceId; 2] = [DeviceId::Guidewire, DeviceId::Catheter];

    /// Array index (0 guidewire, 1 catheter).
    pub fn index(self) -> usize {
        self as usize
    }
}

/// A device file that could not be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}:{line}: {message}")]
pub struct DeviceFileError {
    /// File name as given by the caller.
    pub file: String,
    /// 1-based line of the problem (1 when the problem has no better location).
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

/// A value that `validate` rejected. It is found on the typed set, before line numbers are
/// known: the path locates the line in the file's text afterwards ([`DeviceSet::from_toml_str`]).
#[derive(Debug, Clone, PartialEq)]
struct InvalidValue {
    /// The TOML key at fault within the device's or wall's table: a device's key (found in any
    /// of its sub-tables), or a wall class and its key.
    path: Vec<&'static str>,
    /// What is wrong, naming the key.
    message: String,
}

const PRESET_REALISTIC: &str = include_str!("../../../assets/devices/realistic.toml");
const PRESET_PAPER: &str = include_str!("../../../assets/devices/paper.toml");

/// Names of the built-in presets (the files in `assets/devices/`, compiled in).
pub const PRESETS: [&str; 2] = ["realistic", "paper"];

impl DeviceParams {
    /// Outer radius, mm.
    pub fn outer_radius_mm(&self) -> f64 {
        0.5 * self.outer_diameter_mm
    }

    /// Bending stiffness at distance `from_tip_mm` behind the tip, N mm^2.
    pub fn bending_stiffness_at(&self, from_tip_mm: f64) -> f64 {
        let st = &self.stiffness;
        let u = from_tip_mm.max(0.0);
        if u <= st.tip_section_length_mm {
            st.tip_bending_stiffness_n_mm2
        } else if u >= st.tip_section_length_mm + st.transition_length_mm
            || st.transition_length_mm <= 0.0
        {
            st.shaft_bending_stiffness_n_mm2
        } else {
            let t = (u - st.tip_section_length_mm) / st.transition_length_mm;
            st.tip_bending_stiffness_n_mm2
                + (st.shaft_bending_stiffness_n_mm2 - st.tip_bending_stiffness_n_mm2) * t
        }
    }

    /// Rest turning angle (rad) of the material between `from_tip_a_mm <= from_tip_b_mm`
    /// (distances behind the tip): the bend curvature integrated over the overlap with the bent
    /// section.
    pub fn rest_turn_between(&self, from_tip_a_mm: f64, from_tip_b_mm: f64) -> f64 {
        let ts = &self.tip_shape;
        if ts.bend_length_mm <= 0.0 || ts.bend_angle_deg == 0.0 {
            return 0.0;
        }
        let lo = ts.distal_straight_mm;
        let hi = ts.distal_straight_mm + ts.bend_length_mm;
        let overlap = (from_tip_b_mm.min(hi) - from_tip_a_mm.max(lo)).max(0.0);
        ts.bend_angle_deg.to_radians() / ts.bend_length_mm * overlap
    }

    /// Target node spacing at distance `from_tip_mm` (either side) of this device's tip, mm.
    pub fn spacing_at(&self, from_tip_mm: f64) -> f64 {
        let d = &self.discretisation;
        let u = from_tip_mm.abs();
        if u <= d.refined_length_mm {
            d.tip_spacing_mm
        } else {
            (d.tip_spacing_mm + (u - d.refined_length_mm) * 0.5).min(d.shaft_spacing_mm)
        }
    }

    fn validate(&self) -> Result<(), InvalidValue> {
        let pos = |name: &'static str, v: f64| -> Result<(), InvalidValue> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(InvalidValue {
                    path: vec![name],
                    message: format!("`{name}` must be a positive number, got {v}"),
                })
            }
        };
        let nonneg = |name: &'static str, v: f64| -> Result<(), InvalidValue> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(InvalidValue {
                    path: vec![name],
                    message: format!("`{name}` must be >= 0, got {v}"),
                })
            }
        };
        pos("length_mm", self.length_mm)?;
        pos("outer_diameter_mm", self.outer_diameter_mm)?;
        nonneg("inner_diameter_mm", self.inner_diameter_mm)?;
        if self.inner_diameter_mm >= self.outer_diameter_mm {
            return Err(InvalidValue {
                path: vec!["inner_diameter_mm"],
                message: format!(
                    "`inner_diameter_mm` ({}) must be smaller than `outer_diameter_mm` ({})",
                    self.inner_diameter_mm, self.outer_diameter_mm
                ),
            });
        }
        let st = &self.stiffness;
        pos(
            "shaft_bending_stiffness_n_mm2",
            st.shaft_bending_stiffness_n_mm2,
        )?;
        pos(
            "tip_bending_stiffness_n_mm2",
            st.tip_bending_stiffness_n_mm2,
        )?;
        nonneg("tip_section_length_mm", st.tip_section_length_mm)?;
        nonneg("transition_length_mm", st.transition_length_mm)?;
        let ts = &self.tip_shape;
        if !(ts.bend_angle_deg.is_finite() && ts.bend_angle_deg.abs() <= 270.0) {
            return Err(InvalidValue {
                path: vec!["bend_angle_deg"],
                message: format!(
                    "`bend_angle_deg` must be within [-270, 270], got {}",
                    ts.bend_angle_deg
                ),
            });
        }
        nonneg("bend_length_mm", ts.bend_length_mm)?;
        nonneg("distal_straight_mm", ts.distal_straight_mm)?;
        let d = &self.discretisation;
        pos("tip_spacing_mm", d.tip_spacing_mm)?;
        if d.tip_spacing_mm > 2.0 {
            return Err(InvalidValue {
                path: vec!["tip_spacing_mm"],
                message: format!(
                    "`tip_spacing_mm` must be <= 2 mm (the bent tip must be resolved finely), got {}",
                    d.tip_spacing_mm
                ),
            });
        }
        if d.tip_spacing_mm < 0.2 {
            return Err(InvalidValue {
                path: vec!["tip_spacing_mm"],
                message: format!(
                    "`tip_spacing_mm` must be >= 0.2 mm, got {}",
                    d.tip_spacing_mm
                ),
            });
        }
        pos("refined_length_mm", d.refined_length_mm)?;
        if d.refined_length_mm < ts.distal_straight_mm + ts.bend_length_mm {
            return Err(InvalidValue {
                path: vec!["refined_length_mm"],
                message: format!(
                    "`refined_length_mm` ({}) must cover the bent tip (distal_straight_mm + bend_length_mm = {})",
                    d.refined_length_mm,
                    ts.distal_straight_mm + ts.bend_length_mm
                ),
            });
        }
        pos("shaft_spacing_mm", d.shaft_spacing_mm)?;
        if d.shaft_spacing_mm < d.tip_spacing_mm {
            return Err(InvalidValue {
                path: vec!["shaft_spacing_mm"],
                message: format!(
                    "`shaft_spacing_mm` ({}) must be >= `tip_spacing_mm` ({})",
                    d.shaft_spacing_mm, d.tip_spacing_mm
                ),
            });
        }
        Ok(())
    }
}

/// Rewrites serde's expectations, which name the loader's Rust types (`expected struct
/// Stiffness`, `expected f64`), in the terms of the TOML file being edited.
fn in_file_terms(message: &str) -> String {
    let words: Vec<&str> = message.split(' ').collect();
    let mut out: Vec<String> = Vec::with_capacity(words.len());
    let mut i = 0;
    while i < words.len() {
        let w = words[i];
        let core = w.trim_end_matches([',', '.', ';', ')']);
        let tail = &w[core.len()..];
        let term = match core {
            "struct" | "enum" if i + 1 < words.len() => {
                let next = words[i + 1];
                let name = next.trim_end_matches([',', '.', ';', ')']);
                let tail = &next[name.len()..];
                let term = if core == "struct" {
                    "a table"
                } else {
                    "a name in quotes"
                };
                out.push(format!("{term}{tail}"));
                i += 2;
                continue;
            }
            "f32" | "f64" => "a number",
            "u8" | "u16" | "u32" | "u64" | "u128" | "usize" => "a whole number >= 0",
            "i8" | "i16" | "i32" | "i64" | "i128" | "isize" => "a whole number",
            "sequence" => "array",
            "map" => "table",
            _ => w,
        };
        out.push(if term == w {
            w.to_string()
        } else {
            format!("{term}{tail}")
        });
        i += 1;
    }
    out.join(" ")
}

/// 1-based line of byte offset `pos` in `text` (the toml crate gives byte spans, not lines).
fn line_of_offset(text: &str, pos: usize) -> usize {
    1 + text.as_bytes()[..pos.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
}

/// The entry `key` of `table` or, depth first, of a table inside it.
fn find_entry<'t, 'i>(
    table: &'t DeTable<'i>,
    key: &str,
) -> Option<(&'t Spanned<DeString<'i>>, &'t Spanned<DeValue<'i>>)> {
    table.iter().find(|(k, _)| k.get_ref() == key).or_else(|| {
        table.iter().find_map(|(_, v)| match v.get_ref() {
            DeValue::Table(inner) => find_entry(inner, key),
            _ => None,
        })
    })
}

/// Line of the key at fault, located by the toml crate's spans whether the file writes it under
/// a table header, as a dotted key or in an inline table: `path[0]` is searched inside the table
/// `table` (the key names of a device are unique across its sub-tables), the rest of the path
/// below it. The deepest part found gives the line; none found, the table's own, else 1.
fn line_of_key(text: &str, table: &str, path: &[&str]) -> usize {
    let Ok(doc) = DeTable::parse(text) else {
        return 1;
    };
    let Some((table_key, table_value)) = doc.get_ref().iter().find(|(k, _)| k.get_ref() == table)
    else {
        return 1;
    };
    let mut span = table_key.span();
    let mut current = table_value;
    for (i, part) in path.iter().enumerate() {
        let DeValue::Table(inner) = current.get_ref() else {
            break;
        };
        let found = if i == 0 {
            find_entry(inner, part)
        } else {
            inner.iter().find(|(k, _)| k.get_ref() == part)
        };
        let Some((key, value)) = found else {
            break;
        };
        span = key.span();
        current = value;
    }
    line_of_offset(text, span.start)
}

impl DeviceSet {
    /// Parses and validates a device file. `file` is only used in error messages.
    pub fn from_toml_str(text: &str, file: &str) -> Result<DeviceSet, DeviceFileError> {
        let set: DeviceSet = toml::from_str(text).map_err(|e| DeviceFileError {
            file: file.to_string(),
            line: e.span().map(|s| line_of_offset(text, s.start)).unwrap_or(1),
            message: in_file_terms(e.message()),
        })?;
        for (table, dev) in [("guidewire", &set.guidewire), ("catheter", &set.catheter)] {
            if let Err(InvalidValue { path, message }) = dev.validate() {
                return Err(DeviceFileError {
                    file: file.to_string(),
                    line: line_of_key(text, table, &path),
                    message: format!("{table}: {message}"),
                });
            }
        }
        if let Err(InvalidValue { path, message }) = set.wall.validate() {
            return Err(DeviceFileError {
                file: file.to_string(),
                line: line_of_key(text, "wall", &path),
                message: format!("wall: {message}"),
            });
        }
        if set.guidewire.outer_diameter_mm > set.catheter.inner_diameter_mm {
            return Err(DeviceFileError {
                file: file.to_string(),
                line: line_of_key(text, "catheter", &["inner_diameter_mm"]),
                message: format!(
                    "catheter: `inner_diameter_mm` ({}) must fit the guidewire's `outer_diameter_mm` ({})",
                    set.catheter.inner_diameter_mm, set.guidewire.outer_diameter_mm
                ),
            });
        }
        Ok(set)
    }

    /// A built-in preset by name (`realistic` or `paper`).
    pub fn preset(name: &str) -> Option<DeviceSet> {
        let text = match name {
            "realistic" => PRESET_REALISTIC,
            "paper" => PRESET_PAPER,
            _ => return None,
        };
        Some(DeviceSet::from_toml_str(text, name).expect("shipped presets are valid (tested)"))
    }

    /// The device with this id.
    pub fn get(&self, id: DeviceId) -> &DeviceParams {
        match id {
            DeviceId::Guidewire => &self.guidewire,
            DeviceId::Catheter => &self.catheter,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TIP: &str = "[guidewire.tip_shape]\n# Angled tip (assumed geometry of an \"angled\" hydrophilic wire).\nbend_angle_deg = 45.0\nbend_length_mm = 6.0\ndistal_straight_mm = 2.0\n";

    /// The realistic preset with the guidewire's tip shape written as `tip_shape` (after the
    /// guidewire's `inner_diameter_mm`) and the error's line and message.
    fn with_tip_shape(tip_shape: &str) -> (String, DeviceFileError) {
        assert!(PRESET_REALISTIC.contains(TIP));
        let text = PRESET_REALISTIC.replace(TIP, "").replacen(
            "inner_diameter_mm = 0.0\n",
            &format!("inner_diameter_mm = 0.0\n{tip_shape}"),
            1,
        );
        let err = DeviceSet::from_toml_str(&text, "d.toml").unwrap_err();
        (text, err)
    }

    fn line_of(text: &str, needle: &str) -> usize {
        text.lines().position(|l| l.contains(needle)).unwrap() + 1
    }

    #[test]
    fn a_bad_value_is_located_in_a_header_table_a_dotted_key_or_an_inline_table() {
        // Under its table header.
        let text = PRESET_REALISTIC.replace("bend_angle_deg = 45.0", "bend_angle_deg = 300.0");
        let err = DeviceSet::from_toml_str(&text, "d.toml").unwrap_err();
        assert_eq!(err.line, line_of(&text, "bend_angle_deg = 300"), "{err}");
        assert!(
            err.message.starts_with("guidewire: `bend_angle_deg`"),
            "{err}"
        );
        // As dotted keys of [guidewire], one per line.
        let (text, err) = with_tip_shape(
            "tip_shape.bend_length_mm = 6.0\ntip_shape.bend_angle_deg = 300.0\ntip_shape.distal_straight_mm = 2.0\n",
        );
        assert_eq!(err.line, line_of(&text, "bend_angle_deg = 300"), "{err}");
        // In an inline table (on the line after the table's start).
        let (text, err) = with_tip_shape(
            "tip_shape = { bend_length_mm = 6.0, distal_straight_mm = 2.0,\n  bend_angle_deg = 300.0 }\n",
        );
        assert_eq!(err.line, line_of(&text, "bend_angle_deg = 300"), "{err}");
    }

    #[test]
    fn a_bad_wall_value_is_located_at_its_key_and_a_cross_check_at_the_catheter() {
        let text = format!(
            "{PRESET_REALISTIC}\n[wall.carotid]\nmax_displacement_fraction = 0.2\n\
             stiffness_n_per_mm2 = -1.0\n"
        );
        let err = DeviceSet::from_toml_str(&text, "d.toml").unwrap_err();
        assert_eq!(
            err.line,
            line_of(&text, "stiffness_n_per_mm2 = -1"),
            "{err}"
        );
        let text = PRESET_REALISTIC.replace("inner_diameter_mm = 1.473", "inner_diameter_mm = 0.5");
        let err = DeviceSet::from_toml_str(&text, "d.toml").unwrap_err();
        assert_eq!(err.line, line_of(&text, "inner_diameter_mm = 0.5"), "{err}");
        assert!(err.message.contains("must fit the guidewire"), "{err}");
    }

    #[test]
    fn syntax_and_type_errors_give_the_line_of_the_span() {
        let text = PRESET_REALISTIC.replace("bend_angle_deg = 45.0", "bend_angle_deg = \"45\"");
        let err = DeviceSet::from_toml_str(&text, "d.toml").unwrap_err();
        assert_eq!(err.line, line_of(&text, "bend_angle_deg = \"45\""), "{err}");
        assert!(err.message.contains("a number"), "{err}");
        let text = PRESET_REALISTIC.replace("length_mm = 1800.0", "length_mm = = 1800.0");
        let err = DeviceSet::from_toml_str(&text, "d.toml").unwrap_err();
        assert_eq!(err.line, line_of(&text, "length_mm = = 1800"), "{err}");
    }
}
