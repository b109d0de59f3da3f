//! The JSON file format (`hmmarl-vessel-tree`, version 1), specified in `assets/vessels/README.md`.
//!
//! Reading is strict (unknown fields, formats, versions and conventions are errors). Writing is
//! deterministic: a fixed field order and layout, and every number in its shortest form that
//! reads back to the same `f64` bits, so `load(save(t)) == t` exactly and regenerating a file from
//! the same tree gives the same bytes.

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Point3, Vector3};
use serde::Deserialize;

#[cfg(feature = "tools")]
use crate::error::ResolveError;
use crate::error::{FileError, FileErrorKind, path_name};
use crate::model::{ArchType, Branch, Insertion, Region, VesselTree};

/// Value of the top-level `format` field.
pub const FORMAT_NAME: &str = "hmmarl-vessel-tree";
/// The version this library reads and writes.
pub const FORMAT_VERSION: u64 = 1;
/// The only coordinate system allowed in version 1.
pub const COORDINATE_SYSTEM: &str = "LPS";
/// The only length unit allowed in version 1.
pub const UNITS: &str = "mm";

/// Just enough to dispatch on format and version before the strict parse, so that a file of a
/// future version gets "version 2 is not supported" rather than a field error. Any other
/// top-level fields are skipped here and checked by the strict parse.
struct Header {
    format: Option<serde_json::Value>,
    version: Option<serde_json::Value>,
}

/// Accepts only a JSON object at the top level (a derived struct would also take an array).
fn header(text: &str) -> Result<Header, serde_json::Error> {
    use serde::de::{Deserializer, Error as _, MapAccess, Visitor};
    struct V;
    impl<'de> Visitor<'de> for V {
        type Value = Header;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a JSON object (a vessel tree)")
        }
        fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Header, A::Error> {
            let mut h = Header {
                format: None,
                version: None,
            };
            while let Some(key) = map.next_key::<String>()? {
                match key.as_str() {
                    "format" if h.format.is_none() => h.format = Some(map.next_value()?),
                    "version" if h.version.is_none() => h.version = Some(map.next_value()?),
                    "format" | "version" => {
                        return Err(A::Error::custom(format!("duplicate field `{key}`")));
                    }
                    _ => {
                        map.next_value::<serde::de::IgnoredAny>()?;
                    }
                }
            }
            Ok(h)
        }
    }
    let mut de = serde_json::Deserializer::from_str(text);
    let h = (&mut de).deserialize_map(V)?;
    de.end()?;
    Ok(h)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileV1 {
    #[allow(dead_code)]
    format: String,
    #[allow(dead_code)]
    version: u64,
    name: String,
    arch_type: Option<ArchType>,
    bovine: bool,
    coordinate_system: String,
    units: String,
    insertion: Insertion,
    branches: Vec<Branch>,
    regions: Vec<Region>,
}

fn json_error(e: &serde_json::Error) -> FileErrorKind {
    // serde_json appends " at line L column C" to its message; we report those separately.
    let full = e.to_string();
    let message = match full.rfind(" at line ") {
        Some(i) => full[..i].to_owned(),
        None => full,
    };
    FileErrorKind::Json {
        line: e.line(),
        column: e.column(),
        message,
    }
}

impl VesselTree {
    /// Parses and validates a tree from JSON text. `source_name` (a file name, usually) prefixes
    /// every error message.
    pub fn from_json_str(text: &str, source_name: &str) -> Result<VesselTree, FileError> {
        let err = |kind: FileErrorKind| FileError::new(source_name, kind);
        let header = header(text).map_err(|e| err(json_error(&e)))?;
        match header.format {
            Some(serde_json::Value::String(s)) if s == FORMAT_NAME => {}
            Some(v) => {
                let found = match v {
                    serde_json::Value::String(s) => s,
                    other => other.to_string(),
                };
                return Err(err(FileErrorKind::Format { found }));
            }
            None => {
                return Err(err(FileErrorKind::Json {
                    line: 0,
                    column: 0,
                    message: "missing field `format`".to_owned(),
                }));
            }
        }
        match header.version {
            Some(serde_json::Value::Number(n)) if n.as_u64() == Some(FORMAT_VERSION) => {}
            Some(serde_json::Value::Number(n)) if n.as_u64().is_some() => {
                return Err(err(FileErrorKind::Version {
                    found: n.as_u64().unwrap_or_default(),
                    supported: FORMAT_VERSION,
                }));
            }
            Some(_) => {
                return Err(err(FileErrorKind::Json {
                    line: 0,
                    column: 0,
                    message: "field `version` must be a non-negative integer".to_owned(),
                }));
            }
            None => {
                return Err(err(FileErrorKind::Json {
                    line: 0,
                    column: 0,
                    message: "missing field `version`".to_owned(),
                }));
            }
        }
        let file: FileV1 = serde_json::from_str(text).map_err(|e| err(json_error(&e)))?;
        if file.coordinate_system != COORDINATE_SYSTEM {
            return Err(err(FileErrorKind::Convention {
                field: "coordinate_system",
                found: file.coordinate_system,
                expected: COORDINATE_SYSTEM,
            }));
        }
        if file.units != UNITS {
            return Err(err(FileErrorKind::Convention {
                field: "units",
                found: file.units,
                expected: UNITS,
            }));
        }
        VesselTree::from_parts(
            file.name,
            file.arch_type,
            file.bovine,
            file.branches,
            file.insertion,
            file.regions,
        )
        .map_err(|e| err(FileErrorKind::Tree(e)))
    }

    /// Reads and validates a tree file. Errors name the path as given.
    pub fn load(path: impl AsRef<Path>) -> Result<VesselTree, FileError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| FileError::new(path_name(path), e))?;
        VesselTree::from_json_str(&text, &path_name(path))
    }

    /// An anatomy named by `spec`: a JSON tree file (a path ending in `.json`, or any existing
    /// file), or otherwise a generator preset (`patient-01` .. `patient-10`, `phantom`), generated
    /// (identical, bit for bit, to the file of that name shipped in `assets/vessels/`, which is
    /// regenerated from the preset; see its README). How the CLI, the Python environments and the
    /// tools turn an `--anatomy` argument into a tree. Feature `tools` (presets need the
    /// generator).
    #[cfg(feature = "tools")]
    pub fn resolve(spec: &str) -> Result<VesselTree, ResolveError> {
        let path = Path::new(spec);
        if spec.ends_with(".json") || path.is_file() {
            return Ok(VesselTree::load(path)?);
        }
        match crate::generator::find_preset(spec) {
            Ok(preset) => crate::generator::generate_preset(&preset).map_err(|source| {
                ResolveError::Generate {
                    name: spec.to_owned(),
                    source,
                }
            }),
            Err(_) => Err(ResolveError::Unknown {
                spec: spec.to_owned(),
                known: crate::generator::PRESETS
                    .iter()
                    .map(|p| p.name)
                    .collect::<Vec<_>>()
                    .join(", "),
            }),
        }
    }

    /// Writes the tree as JSON (see [`VesselTree::to_json_string`]).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), FileError> {
        let path = path.as_ref();
        std::fs::write(path, self.to_json_string()).map_err(|e| FileError::new(path_name(path), e))
    }

    /// The tree as pretty, deterministic JSON: fixed field order, two-space indentation, one
    /// centerline point per line, ten radii per line, numbers in shortest round-trip form,
    /// trailing newline.
    pub fn to_json_string(&self) -> String {
        let mut out = String::with_capacity(64 * self.segment_count() + 1024);
        let o = &mut out;
        o.push_str("{\n");
        field(o, 1, "format", &string(FORMAT_NAME), true);
        field(o, 1, "version", &FORMAT_VERSION.to_string(), true);
        field(o, 1, "name", &string(&self.name), true);
        let arch = self
            .arch_type
            .map_or("null".to_owned(), |a| string(&a.to_string()));
        field(o, 1, "arch_type", &arch, true);
        field(
            o,
            1,
            "bovine",
            if self.bovine { "true" } else { "false" },
            true,
        );
        field(o, 1, "coordinate_system", &string(COORDINATE_SYSTEM), true);
        field(o, 1, "units", &string(UNITS), true);
        o.push_str("  \"insertion\": {\n");
        field(o, 2, "branch", &string(&self.insertion.branch), true);
        field(o, 2, "point_mm", &point(&self.insertion.point_mm), true);
        field(o, 2, "direction", &vector(&self.insertion.direction), false);
        o.push_str("  },\n");
        o.push_str("  \"branches\": [");
        for (i, b) in self.branches.iter().enumerate() {
            o.push_str(if i == 0 { "\n" } else { ",\n" });
            o.push_str("    {\n");
            field(o, 3, "name", &string(&b.name), true);
            let parent = b.parent.as_deref().map_or("null".to_owned(), string);
            field(o, 3, "parent", &parent, true);
            field(o, 3, "takeoff_mm", &number(b.takeoff_mm), true);
            o.push_str("      \"points_mm\": [\n");
            for (k, p) in b.points_mm.iter().enumerate() {
                let sep = if k + 1 < b.points_mm.len() { "," } else { "" };
                let _ = writeln!(o, "        {}{}", point(p), sep);
            }
            o.push_str("      ],\n");
            o.push_str("      \"radii_mm\": [\n");
            for (k, chunk) in b.radii_mm.chunks(10).enumerate() {
                let line: Vec<String> = chunk.iter().map(|&r| number(r)).collect();
                let last = (k + 1) * 10 >= b.radii_mm.len();
                let _ = writeln!(
                    o,
                    "        {}{}",
                    line.join(", "),
                    if last { "" } else { "," }
                );
            }
            o.push_str("      ]\n");
            o.push_str("    }");
        }
        o.push_str(if self.branches.is_empty() {
            "],\n"
        } else {
            "\n  ],\n"
        });
        o.push_str("  \"regions\": [");
        for (i, r) in self.regions.iter().enumerate() {
            o.push_str(if i == 0 { "\n" } else { ",\n" });
            let _ = write!(
                o,
                "    {{\"name\": {}, \"branch\": {}, \"start_mm\": {}, \"end_mm\": {}}}",
                string(&r.name),
                string(&r.branch),
                number(r.start_mm),
                number(r.end_mm)
            );
        }
        o.push_str(if self.regions.is_empty() {
            "]\n"
        } else {
            "\n  ]\n"
        });
        o.push_str("}\n");
        out
    }
}

fn field(out: &mut String, indent: usize, key: &str, value: &str, comma: bool) {
    for _ in 0..indent {
        out.push_str("  ");
    }
    let _ = writeln!(
        out,
        "{}: {}{}",
        string(key),
        value,
        if comma { "," } else { "" }
    );
}

/// A JSON string literal with serde_json's escaping.
fn string(s: &str) -> String {
    serde_json::to_string(s).expect("strings always serialise")
}

/// A finite `f64` in the shortest form that parses back to the same bits (serde_json's ryu
/// formatting, e.g. `1.0`, `0.1`, `-3.5e-7`). Validated trees hold finite numbers only.
fn number(x: f64) -> String {
    debug_assert!(x.is_finite());
    // -0.0 is written as 0.0: both read back equal (`==`) and the file stays sign-neutral.
    let x = if x == 0.0 { 0.0 } else { x };
    serde_json::to_string(&x).expect("finite numbers always serialise")
}

fn point(p: &Point3<f64>) -> String {
    format!("[{}, {}, {}]", number(p.x), number(p.y), number(p.z))
}

fn vector(v: &Vector3<f64>) -> String {
    format!("[{}, {}, {}]", number(v.x), number(v.y), number(v.z))
}
