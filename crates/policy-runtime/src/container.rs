//! The safetensors container: parsing with a named error for every malformation, and a small
//! writer (used by tests, benches and tools that build weight files without Python).
//!
//! Layout: 8-byte little-endian header length `n`, `n` bytes of UTF-8 JSON, then the data section.
//! The JSON maps tensor names to `{"dtype", "shape", "data_offsets": [begin, end]}` (offsets
//! relative to the data section) and may hold `"__metadata__"`: a map of strings to strings.
//! Parsed by hand (not with the `safetensors` crate) so that each failure maps to its own
//! [`WeightsError`] variant and no input can panic.

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::error::{HeaderJsonProblem, WeightsError};

/// Largest header accepted (the same limit as the reference implementation: 100 MB).
const MAX_HEADER_BYTES: u64 = 100_000_000;

/// One tensor of a parsed container, borrowing its bytes from the input buffer.
#[derive(Debug, Clone)]
pub(crate) struct RawTensor<'a> {
    /// Dtype name as written in the header (`F32`, `F16`, ...).
    pub dtype: String,
    /// Shape (empty for a scalar).
    pub shape: Vec<usize>,
    /// The tensor's bytes (little-endian, row-major).
    pub bytes: &'a [u8],
}

/// A parsed container: metadata strings and tensors, both in name order.
#[derive(Debug, Clone)]
pub(crate) struct Container<'a> {
    /// The `__metadata__` map.
    pub metadata: BTreeMap<String, String>,
    /// Tensors by name.
    pub tensors: BTreeMap<String, RawTensor<'a>>,
}

/// Size in bytes of one element of a safetensors dtype, `None` for names the format lacks.
fn dtype_size(dtype: &str) -> Option<u64> {
    Some(match dtype {
        "BOOL" | "U8" | "I8" | "F8_E5M2" | "F8_E4M3" => 1,
        "I16" | "U16" | "F16" | "BF16" => 2,
        "I32" | "U32" | "F32" => 4,
        "I64" | "U64" | "F64" => 8,
        _ => return None,
    })
}

fn entry_error(tensor: &str, problem: impl Into<String>) -> WeightsError {
    WeightsError::TensorEntry {
        tensor: tensor.to_owned(),
        problem: problem.into(),
    }
}

/// Describes a JSON value's kind for error messages.
fn json_kind(value: &serde_json::Value) -> &'static str {
    match value {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Array(_) => "an array",
        serde_json::Value::Object(_) => "an object",
    }
}

/// Parses a safetensors buffer. Checks the header, every entry, that byte ranges match shapes,
/// lie inside the data section, do not overlap and cover it completely.
pub(crate) fn parse(bytes: &[u8]) -> Result<Container<'_>, WeightsError> {
    let Some((len_bytes, rest)) = bytes.split_first_chunk::<8>() else {
        return Err(WeightsError::TooShort { len: bytes.len() });
    };
    let header_len = u64::from_le_bytes(*len_bytes);
    if header_len > MAX_HEADER_BYTES || header_len > rest.len() as u64 {
        return Err(WeightsError::HeaderLength {
            header_len,
            available: rest.len(),
        });
    }
    // Fits in usize: it is at most rest.len().
    let (header, data) = rest.split_at(header_len as usize);
    let header = std::str::from_utf8(header).map_err(|err| WeightsError::HeaderNotUtf8 {
        offset: err.valid_up_to(),
    })?;
    let json: serde_json::Value =
        serde_json::from_str(header).map_err(|err| WeightsError::HeaderJson {
            problem: HeaderJsonProblem::Syntax(Arc::new(err)),
        })?;
    let serde_json::Value::Object(entries) = json else {
        return Err(WeightsError::HeaderJson {
            problem: HeaderJsonProblem::NotAnObject {
                found: json_kind(&json),
            },
        });
    };

    let mut metadata = None;
    // (begin, end, name) for the coverage check.
    let mut ranges: Vec<(u64, u64, &str)> = Vec::with_capacity(entries.len());
    let mut shapes: BTreeMap<&str, (String, Vec<usize>)> = BTreeMap::new();
    for (name, entry) in &entries {
        if name == "__metadata__" {
            metadata = Some(parse_metadata(entry)?);
            continue;
        }
        let serde_json::Value::Object(fields) = entry else {
            return Err(entry_error(
                name,
                format!("it is {}, expected an object", json_kind(entry)),
            ));
        };
        for key in fields.keys() {
            if !matches!(key.as_str(), "dtype" | "shape" | "data_offsets") {
                return Err(entry_error(name, format!("unknown field `{key}`")));
            }
        }
        let dtype = match fields.get("dtype") {
            Some(serde_json::Value::String(dtype)) => dtype.clone(),
            Some(other) => {
                return Err(entry_error(
                    name,
                    format!("`dtype` is {}, expected a string", json_kind(other)),
                ));
            }
            None => return Err(entry_error(name, "field `dtype` is missing")),
        };
        let Some(element_size) = dtype_size(&dtype) else {
            return Err(entry_error(
                name,
                format!("`{dtype}` is not a safetensors dtype"),
            ));
        };
        let shape = match fields.get("shape") {
            Some(serde_json::Value::Array(dims)) => dims
                .iter()
                .map(|dim| {
                    dim.as_u64()
                        .and_then(|dim| usize::try_from(dim).ok())
                        .ok_or_else(|| {
                            entry_error(name, format!("shape entry {dim} is not a size"))
                        })
                })
                .collect::<Result<Vec<usize>, _>>()?,
            Some(other) => {
                return Err(entry_error(
                    name,
                    format!("`shape` is {}, expected an array", json_kind(other)),
                ));
            }
            None => return Err(entry_error(name, "field `shape` is missing")),
        };
        let (begin, end) = match fields.get("data_offsets") {
            Some(serde_json::Value::Array(offsets)) => match offsets.as_slice() {
                [begin, end] => match (begin.as_u64(), end.as_u64()) {
                    (Some(begin), Some(end)) => (begin, end),
                    _ => {
                        return Err(entry_error(
                            name,
                            "`data_offsets` must hold two non-negative integers",
                        ));
                    }
                },
                _ => {
                    return Err(entry_error(
                        name,
                        format!("`data_offsets` has {} entries, expected 2", offsets.len()),
                    ));
                }
            },
            Some(other) => {
                return Err(entry_error(
                    name,
                    format!("`data_offsets` is {}, expected an array", json_kind(other)),
                ));
            }
            None => return Err(entry_error(name, "field `data_offsets` is missing")),
        };
        let needed = shape
            .iter()
            .try_fold(element_size, |acc, &dim| acc.checked_mul(dim as u64));
        let data_len = data.len();
        let Some(needed) = needed else {
            return Err(entry_error(name, "the shape's byte size overflows"));
        };
        if begin > end || end - begin != needed {
            return Err(WeightsError::DataOffsets {
                tensor: name.clone(),
                begin,
                end,
                needed,
                data_len,
            });
        }
        ranges.push((begin, end, name));
        shapes.insert(name, (dtype, shape));
    }
    let Some(metadata) = metadata else {
        return Err(WeightsError::MetadataNotStringMap {
            found: "absent".to_owned(),
        });
    };

    // Byte ranges: in bounds, non-overlapping and covering the whole data section.
    ranges.sort_unstable();
    let mut covered_to = 0u64;
    let mut previous: Option<&str> = None;
    for &(begin, end, name) in &ranges {
        if begin < covered_to {
            return Err(WeightsError::OverlappingTensors {
                first: previous.unwrap_or_default().to_owned(),
                second: name.to_owned(),
            });
        }
        if begin > covered_to && begin <= data.len() as u64 {
            return Err(WeightsError::UnusedData {
                begin: covered_to,
                end: begin,
            });
        }
        if end > data.len() as u64 {
            return Err(WeightsError::Truncated {
                tensor: name.to_owned(),
                end,
                data_len: data.len(),
            });
        }
        // An empty tensor at the current end does not advance coverage and overlaps nothing.
        covered_to = end;
        if end > begin {
            previous = Some(name);
        }
    }
    if covered_to != data.len() as u64 {
        return Err(WeightsError::UnusedData {
            begin: covered_to,
            end: data.len() as u64,
        });
    }

    let mut tensors = BTreeMap::new();
    for (begin, end, name) in ranges {
        let (dtype, shape) = shapes.remove(name).unwrap_or_default();
        // In bounds: checked above, and end <= data.len() <= usize::MAX.
        let bytes = &data[begin as usize..end as usize];
        tensors.insert(
            name.to_owned(),
            RawTensor {
                dtype,
                shape,
                bytes,
            },
        );
    }
    Ok(Container { metadata, tensors })
}

fn parse_metadata(value: &serde_json::Value) -> Result<BTreeMap<String, String>, WeightsError> {
    let serde_json::Value::Object(map) = value else {
        return Err(WeightsError::MetadataNotStringMap {
            found: json_kind(value).to_owned(),
        });
    };
    map.iter()
        .map(|(key, value)| match value {
            serde_json::Value::String(text) => Ok((key.clone(), text.clone())),
            other => Err(WeightsError::MetadataNotStringMap {
                found: format!("a map whose `{key}` is {}", json_kind(other)),
            }),
        })
        .collect()
}

/// One tensor to write: name, shape and row-major values.
#[derive(Debug, Clone, PartialEq)]
pub struct TensorData {
    /// State-dict name, e.g. `mlp.0.weight`.
    pub name: String,
    /// Shape; the product must equal `values.len()`.
    pub shape: Vec<usize>,
    /// Row-major values.
    pub values: Vec<f32>,
}

/// Writes an F32 safetensors buffer (tensors in the given order, header padded with spaces to a
/// multiple of 8 bytes as the reference writer does). Shapes are written as given, unchecked,
/// so tests can build malformed files; [`crate::Policy::from_bytes`] is the validator.
pub fn encode(metadata: &BTreeMap<String, String>, tensors: &[TensorData]) -> Vec<u8> {
    let mut header = serde_json::Map::new();
    header.insert(
        "__metadata__".to_owned(),
        serde_json::Value::Object(
            metadata
                .iter()
                .map(|(k, v)| (k.clone(), serde_json::Value::String(v.clone())))
                .collect(),
        ),
    );
    let mut offset = 0usize;
    for tensor in tensors {
        let end = offset + tensor.values.len() * 4;
        header.insert(
            tensor.name.clone(),
            serde_json::json!({
                "dtype": "F32",
                "shape": tensor.shape,
                "data_offsets": [offset, end],
            }),
        );
        offset = end;
    }
    let mut header = serde_json::Value::Object(header).to_string().into_bytes();
    while !header.len().is_multiple_of(8) {
        header.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + header.len() + offset);
    out.extend_from_slice(&(header.len() as u64).to_le_bytes());
    out.extend_from_slice(&header);
    for tensor in tensors {
        for value in &tensor.values {
            out.extend_from_slice(&value.to_le_bytes());
        }
    }
    out
}
