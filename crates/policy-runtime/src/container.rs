//! The safetensors container: parsing with a named error for every malformation, and a small
//! writer (used by tests, benches and tools that build weight files without Python).
//!
//! Layout: 8-byte little-endian header length `n`, `n` bytes of UTF-8 JSON, then the data section.
//! The JSON maps tensor names to `{"dtype", "shape", "data_offsets": [begin, end]}` (offsets
//! relative to the data section) and may hold `"__metadata__"`: a map of strings to strings.
//!
//! The dtypes (names and bit sizes) are the `safetensors` crate's [`Dtype`], and serde reads each
//! entry's fields. The framing and the byte-range checks stay here rather than in
//! `SafeTensors::deserialize` for their error detail, measured on the cases of
//! `tests/malformed.rs` (2026-12-20, safetensors 0.8.0): the crate accepts an entry with an
//! unknown field and a header without `__metadata__`; for a tensor whose offsets do not match its
//! shape it names no tensor (`TensorInvalidInfo`); a file cut short and one with trailing bytes
//! both give `MetadataIncompleteBuffer` with no tensor and no byte counts; a gap and an overlap
//! both give `InvalidOffset(name)`; an entry error is a JSON column without the tensor's name.
//! Here each of these is its own [`WeightsError`] variant naming the tensor and the bytes. Both
//! parsers borrow the tensor bytes from the input (no copy either way), so speed is no reason.

use std::collections::BTreeMap;
use std::sync::Arc;

use safetensors::Dtype;
use serde::Deserialize;
use serde::de::DeserializeOwned;

use crate::error::{HeaderJsonProblem, WeightsError};

/// Largest header accepted (the same limit as the reference implementation: 100 MB).
const MAX_HEADER_BYTES: u64 = 100_000_000;

/// One tensor of a parsed container, borrowing its bytes from the input buffer.
#[derive(Debug, Clone)]
pub(crate) struct RawTensor<'a> {
    /// Dtype as written in the header (`F32`, `F16`, ...).
    pub dtype: Dtype,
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

/// A tensor's header entry. The fields stay JSON values here and are read one by one
/// ([`field`]) so that an error names the field as well as the tensor; serde reports missing and
/// unknown fields.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Entry {
    dtype: serde_json::Value,
    shape: serde_json::Value,
    data_offsets: serde_json::Value,
}

/// Reads one field of a tensor entry; the error names the tensor, the field and what serde found.
fn field<T: DeserializeOwned>(
    tensor: &str,
    name: &str,
    value: serde_json::Value,
) -> Result<T, WeightsError> {
    serde_json::from_value(value).map_err(|err| entry_error(tensor, format!("`{name}`: {err}")))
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
    // (begin, end, name, dtype, shape); sorted by range for the coverage check.
    let mut ranges: Vec<(u64, u64, &str, Dtype, Vec<usize>)> = Vec::with_capacity(entries.len());
    for (name, entry) in &entries {
        if name == "__metadata__" {
            metadata = Some(parse_metadata(entry)?);
            continue;
        }
        if !entry.is_object() {
            return Err(entry_error(
                name,
                format!("it is {}, expected an object", json_kind(entry)),
            ));
        }
        let Entry {
            dtype,
            shape,
            data_offsets,
        } = Entry::deserialize(entry).map_err(|err| entry_error(name, err.to_string()))?;
        let dtype: Dtype = field(name, "dtype", dtype)?;
        let shape: Vec<usize> = field(name, "shape", shape)?;
        let (begin, end): (u64, u64) = field(name, "data_offsets", data_offsets)?;
        let bits = shape.iter().try_fold(dtype.bitsize() as u64, |acc, &dim| {
            acc.checked_mul(dim as u64)
        });
        let data_len = data.len();
        let Some(bits) = bits else {
            return Err(entry_error(name, "the shape's byte size overflows"));
        };
        if bits % 8 != 0 {
            return Err(entry_error(
                name,
                format!("{shape:?} elements of {dtype} do not fill whole bytes"),
            ));
        }
        let needed = bits / 8;
        if begin > end || end - begin != needed {
            return Err(WeightsError::DataOffsets {
                tensor: name.clone(),
                begin,
                end,
                needed,
                data_len,
            });
        }
        ranges.push((begin, end, name, dtype, shape));
    }
    let Some(metadata) = metadata else {
        return Err(WeightsError::MetadataNotStringMap {
            found: "absent".to_owned(),
        });
    };

    // Byte ranges: in bounds, non-overlapping and covering the whole data section.
    ranges.sort_unstable_by(|a, b| (a.0, a.1, a.2).cmp(&(b.0, b.1, b.2)));
    let mut covered_to = 0u64;
    let mut previous: Option<&str> = None;
    for &(begin, end, name, ..) in &ranges {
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
    for (begin, end, name, dtype, shape) in ranges {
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
