//! Every malformed-file case of the format gives its named `WeightsError` variant, and random or
//! corrupted bytes never panic.

mod common;

use std::collections::BTreeMap;

use policy_runtime::{
    Activation, HeaderJsonProblem, ObsNormalization, Policy, TensorData, WeightsError, encode,
};
use proptest::prelude::*;

fn small() -> policy_runtime::PolicyMetadata {
    common::metadata(5, 2, 4, &[6], Activation::Tanh)
}

fn load(bytes: &[u8]) -> WeightsError {
    match Policy::from_bytes(bytes) {
        Ok(_) => panic!("a malformed file was accepted"),
        Err(err) => err,
    }
}

/// A valid file with `edit` applied to its metadata map.
fn with_metadata(edit: impl FnOnce(&mut BTreeMap<String, String>)) -> WeightsError {
    let meta = small();
    let mut map = meta.to_map();
    edit(&mut map);
    load(&encode(&map, &common::tensors(&meta, 1)))
}

/// A valid file with `edit` applied to its tensor list.
fn with_tensors(edit: impl FnOnce(&mut Vec<TensorData>)) -> WeightsError {
    let meta = small();
    let mut tensors = common::tensors(&meta, 1);
    edit(&mut tensors);
    load(&encode(&meta.to_map(), &tensors))
}

/// Raw file from a header string and data bytes.
fn raw(header: &str, data: &[u8]) -> Vec<u8> {
    let mut out = (header.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

fn meta_json() -> String {
    serde_json::to_string(&small().to_map()).unwrap()
}

#[test]
fn valid_file_loads_and_round_trips_metadata() {
    let meta = small();
    let policy = Policy::from_bytes(&common::file(&meta, 1)).unwrap();
    assert_eq!(policy.metadata(), &meta);
}

#[test]
fn too_short() {
    assert_eq!(load(&[1, 2, 3]), WeightsError::TooShort { len: 3 });
    assert_eq!(load(&[]), WeightsError::TooShort { len: 0 });
}

#[test]
fn header_length_past_the_end() {
    let mut bytes = 1000u64.to_le_bytes().to_vec();
    bytes.extend_from_slice(b"{}");
    assert_eq!(
        load(&bytes),
        WeightsError::HeaderLength {
            header_len: 1000,
            available: 2
        }
    );
    let huge = u64::MAX.to_le_bytes();
    assert!(matches!(load(&huge), WeightsError::HeaderLength { .. }));
}

#[test]
fn header_not_utf8() {
    let mut bytes = 4u64.to_le_bytes().to_vec();
    bytes.extend_from_slice(&[b'{', 0xff, 0xfe, b'}']);
    assert_eq!(load(&bytes), WeightsError::HeaderNotUtf8 { offset: 1 });
}

#[test]
fn header_not_json_or_not_an_object() {
    // The parser's error is the source, with its position: the header is cut after 5 bytes.
    let err = load(&raw("{\"a\":", &[]));
    let WeightsError::HeaderJson {
        problem: HeaderJsonProblem::Syntax(json),
    } = &err
    else {
        panic!("expected a JSON syntax error, got {err:?}");
    };
    assert_eq!((json.line(), json.column()), (1, 5), "{json}");
    let source = std::error::Error::source(&err).expect("the parser's error is the source");
    assert_eq!(source.to_string(), json.to_string());

    let err = load(&raw("[1, 2]", &[]));
    assert_eq!(
        err,
        WeightsError::HeaderJson {
            problem: HeaderJsonProblem::NotAnObject { found: "an array" }
        }
    );
    assert_eq!(
        std::error::Error::source(&err).map(|s| s.to_string()),
        Some("the top level is an array".to_owned())
    );
}

#[test]
fn malformed_tensor_entries() {
    let cases = [
        (r#""t": 3"#, "expected an object"),
        (
            r#""t": {"shape": [1], "data_offsets": [0, 4]}"#,
            "`dtype` is missing",
        ),
        (
            r#""t": {"dtype": "F32", "data_offsets": [0, 4]}"#,
            "`shape` is missing",
        ),
        (
            r#""t": {"dtype": "F32", "shape": [1]}"#,
            "`data_offsets` is missing",
        ),
        (
            r#""t": {"dtype": "Q7", "shape": [1], "data_offsets": [0, 4]}"#,
            "not a safetensors dtype",
        ),
        (
            r#""t": {"dtype": "F32", "shape": [-1], "data_offsets": [0, 4]}"#,
            "not a size",
        ),
        (
            r#""t": {"dtype": "F32", "shape": [1], "data_offsets": [0]}"#,
            "expected 2",
        ),
        (
            r#""t": {"dtype": "F32", "shape": [1], "data_offsets": [0, 4], "x": 1}"#,
            "unknown field",
        ),
    ];
    for (entry, needle) in cases {
        let header = format!(r#"{{"__metadata__": {}, {entry}}}"#, meta_json());
        match load(&raw(&header, &[0; 4])) {
            WeightsError::TensorEntry { tensor, problem } => {
                assert_eq!(tensor, "t");
                assert!(problem.contains(needle), "{problem:?} lacks {needle:?}");
            }
            other => panic!("{entry}: unexpected {other:?}"),
        }
    }
}

#[test]
fn metadata_absent_or_not_strings() {
    assert!(matches!(
        load(&raw("{}", &[])),
        WeightsError::MetadataNotStringMap { found } if found == "absent"
    ));
    assert!(matches!(
        load(&raw(r#"{"__metadata__": {"obs_size": 5}}"#, &[])),
        WeightsError::MetadataNotStringMap { .. }
    ));
}

#[test]
fn wrong_format_and_version() {
    let err = with_metadata(|m| {
        m.insert("format".into(), "pt".into());
    });
    assert_eq!(err, WeightsError::UnsupportedFormat { found: "pt".into() });
    let err = with_metadata(|m| {
        m.insert("format_version".into(), "2".into());
    });
    assert_eq!(
        err,
        WeightsError::UnsupportedVersion {
            found: "2".into(),
            supported: 1
        }
    );
}

#[test]
fn every_metadata_key_is_required() {
    for key in policy_runtime::METADATA_KEYS {
        let err = with_metadata(|m| {
            m.remove(key);
        });
        assert_eq!(err, WeightsError::MissingMetadata { key }, "removing {key}");
    }
}

#[test]
fn unknown_metadata_key() {
    let err = with_metadata(|m| {
        m.insert("learning_rate".into(), "3e-4".into());
    });
    assert_eq!(
        err,
        WeightsError::UnknownMetadata {
            key: "learning_rate".into()
        }
    );
}

#[test]
fn invalid_metadata_values() {
    let cases: [(&'static str, &str); 14] = [
        ("obs_size", "0"),
        ("obs_size", "-5"),
        ("obs_size", "5.0"),
        ("action_size", "two"),
        ("lstm_hidden_size", " 4"),
        ("mlp_layers", "256,256"),
        ("mlp_layers", "[0]"),
        ("activation", "gelu"),
        ("action_squash", "clip"),
        ("action_scale", "[1.0, null]"),
        ("action_offset", "[1e999, 0]"),
        ("obs_normalization", "minmax"),
        ("anatomies", "patient_01"),
        ("exploration_steps", "1e6"),
    ];
    for (key, value) in cases {
        let err = with_metadata(|m| {
            m.insert(key.into(), value.into());
        });
        assert!(
            matches!(&err, WeightsError::InvalidMetadata { key: k, value: v, .. } if *k == key && v == value),
            "{key}={value}: {err:?}"
        );
    }
}

#[test]
fn inconsistent_metadata() {
    let err = with_metadata(|m| {
        m.insert("action_scale".into(), "[1.0, 2.0, 3.0]".into());
    });
    assert!(
        matches!(&err, WeightsError::InconsistentMetadata { message } if message.contains("action_scale")),
        "{err:?}"
    );
    // Metadata that disagrees with the tensors: the shapes name the contradiction.
    let err = with_metadata(|m| {
        m.insert("lstm_hidden_size".into(), "8".into());
    });
    assert!(matches!(err, WeightsError::WrongShape { .. }), "{err:?}");
}

#[test]
fn missing_tensor() {
    let err = with_tensors(|t| t.retain(|t| t.name != "mlp.0.bias"));
    assert_eq!(
        err,
        WeightsError::MissingTensor {
            tensor: "mlp.0.bias".into()
        }
    );
    // The log-std head is validated even though acting does not need it.
    let err = with_tensors(|t| t.retain(|t| t.name != "log_std.weight"));
    assert_eq!(
        err,
        WeightsError::MissingTensor {
            tensor: "log_std.weight".into()
        }
    );
}

#[test]
fn unexpected_tensor() {
    let err = with_tensors(|t| {
        t.push(TensorData {
            name: "mlp.1.weight".into(),
            shape: vec![1],
            values: vec![0.0],
        })
    });
    assert_eq!(
        err,
        WeightsError::UnexpectedTensor {
            tensor: "mlp.1.weight".into()
        }
    );
}

#[test]
fn wrong_shape() {
    let err = with_tensors(|t| {
        let w = t.iter_mut().find(|t| t.name == "mean.weight").unwrap();
        w.shape = vec![6, 2];
    });
    assert_eq!(
        err,
        WeightsError::WrongShape {
            tensor: "mean.weight".into(),
            expected: vec![2, 6],
            actual: vec![6, 2]
        }
    );
}

#[test]
fn wrong_dtype() {
    let meta = small();
    let bytes = common::file(&meta, 1);
    // Re-label one tensor as I32 (same element size, so offsets stay valid).
    let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header = std::str::from_utf8(&bytes[8..8 + header_len]).unwrap();
    let mut json: serde_json::Value = serde_json::from_str(header).unwrap();
    json["mean.bias"]["dtype"] = "I32".into();
    let header = json.to_string();
    let bytes = raw(&header, &bytes[8 + header_len..]);
    assert_eq!(
        load(&bytes),
        WeightsError::WrongDtype {
            tensor: "mean.bias".into(),
            dtype: "I32".into()
        }
    );
    // F16 needs half the bytes: the offsets no longer match the shape.
    json["mean.bias"]["dtype"] = "F16".into();
    let file = common::file(&meta, 1);
    let bytes = raw(&json.to_string(), &file[8 + header_len..]);
    assert!(matches!(load(&bytes), WeightsError::DataOffsets { .. }));
}

#[test]
fn non_finite_weights() {
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let err = with_tensors(|t| {
            let w = t
                .iter_mut()
                .find(|t| t.name == "lstm.weight_hh_l0")
                .unwrap();
            w.values[7] = bad;
        });
        assert!(
            matches!(&err, WeightsError::NonFinite { tensor, index: 7, .. } if tensor == "lstm.weight_hh_l0"),
            "{err:?}"
        );
    }
}

#[test]
fn non_positive_obs_std() {
    let mut meta = small();
    meta.obs_normalization = ObsNormalization::MeanStd;
    let mut tensors = common::tensors(&meta, 1);
    tensors
        .iter_mut()
        .find(|t| t.name == "obs_std")
        .unwrap()
        .values[3] = 0.0;
    let err = load(&encode(&meta.to_map(), &tensors));
    assert_eq!(
        err,
        WeightsError::NonPositiveStd {
            index: 3,
            value: 0.0
        }
    );
    // And the normalisation tensors are required when the metadata asks for them.
    let tensors: Vec<_> = common::tensors(&small(), 1);
    let err = load(&encode(&meta.to_map(), &tensors));
    assert_eq!(
        err,
        WeightsError::MissingTensor {
            tensor: "obs_mean".into()
        }
    );
}

#[test]
fn truncated_data() {
    let bytes = common::file(&small(), 1);
    for cut in [1, 4, 100] {
        let err = load(&bytes[..bytes.len() - cut]);
        assert!(
            matches!(err, WeightsError::Truncated { .. }),
            "cut {cut}: {err:?}"
        );
    }
}

#[test]
fn trailing_bytes_and_gaps() {
    let mut bytes = common::file(&small(), 1);
    let len = bytes.len();
    bytes.extend_from_slice(&[0; 4]);
    let err = load(&bytes);
    let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let data_len = (len - 8 - header_len) as u64;
    assert_eq!(
        err,
        WeightsError::UnusedData {
            begin: data_len,
            end: data_len + 4
        }
    );
    let header = format!(
        r#"{{"__metadata__": {}, "t": {{"dtype": "F32", "shape": [1], "data_offsets": [4, 8]}}}}"#,
        meta_json()
    );
    assert_eq!(
        load(&raw(&header, &[0; 8])),
        WeightsError::UnusedData { begin: 0, end: 4 }
    );
}

#[test]
fn offsets_that_do_not_match_the_shape_or_overlap() {
    let header = format!(
        r#"{{"__metadata__": {}, "t": {{"dtype": "F32", "shape": [2], "data_offsets": [0, 4]}}}}"#,
        meta_json()
    );
    assert!(matches!(
        load(&raw(&header, &[0; 4])),
        WeightsError::DataOffsets { needed: 8, .. }
    ));
    let header = format!(
        r#"{{"__metadata__": {}, "a": {{"dtype": "F32", "shape": [2], "data_offsets": [0, 8]}},
            "b": {{"dtype": "F32", "shape": [1], "data_offsets": [4, 8]}}}}"#,
        meta_json()
    );
    assert_eq!(
        load(&raw(&header, &[0; 8])),
        WeightsError::OverlappingTensors {
            first: "a".into(),
            second: "b".into()
        }
    );
}

#[test]
fn every_error_message_is_one_line() {
    let errors = [
        load(&[0]),
        with_metadata(|m| {
            m.remove("task");
        }),
        with_tensors(|t| t.retain(|t| t.name != "mean.bias")),
        load(&common::file(&small(), 1)[..200]),
    ];
    for err in errors {
        let text = err.to_string();
        assert!(!text.contains('\n') && !text.is_empty(), "{text:?}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// Arbitrary bytes (with a plausible header length in front half of the time) never panic.
    #[test]
    fn random_bytes_never_panic(
        bytes in proptest::collection::vec(any::<u8>(), 0..512),
        plausible in any::<bool>(),
    ) {
        let mut bytes = bytes;
        if plausible && bytes.len() >= 8 {
            let len = (bytes.len() - 8) as u64 / 2;
            bytes[..8].copy_from_slice(&len.to_le_bytes());
        }
        let _ = Policy::from_bytes(&bytes);
    }

    /// A valid file with bytes overwritten, or cut at any length, never panics; cuts always fail.
    #[test]
    fn corrupted_files_never_panic(
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        cut in any::<prop::sample::Index>(),
    ) {
        let valid = common::file(&small(), 3);
        let mut bytes = valid.clone();
        for (index, value) in edits {
            let i = index.index(bytes.len());
            bytes[i] = value;
        }
        let _ = Policy::from_bytes(&bytes);
        let cut = cut.index(valid.len());
        prop_assert!(Policy::from_bytes(&valid[..cut]).is_err());
    }
}
