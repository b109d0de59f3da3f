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
            "missing field `dtype`",
        ),
        (
            r#""t": {"dtype": "F32", "data_offsets": [0, 4]}"#,
            "missing field `shape`",
        ),
        (
            r#""t": {"dtype": "F32", "shape": [1]}"#,
            "missing field `data_offsets`",
        ),
        (
            r#""t": {"dtype": "Q7", "shape": [1], "data_offsets": [0, 4]}"#,
            "`dtype`: unknown variant `Q7`, expected one of `BOOL`",
        ),
        (
            r#""t": {"dtype": "F32", "shape": [-1], "data_offsets": [0, 4]}"#,
            "`shape`: invalid value: integer `-1`, expected usize",
        ),
        (
            r#""t": {"dtype": "F32", "shape": [1], "data_offsets": [0]}"#,
            "`data_offsets`: invalid length 1, expected a tuple of size 2",
        ),
        (
            r#""t": {"dtype": "F32", "shape": [1], "data_offsets": [0, 4], "x": 1}"#,
            "unknown field `x`",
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
    let file = common::file(&meta, 1);
    let header_len = u64::from_le_bytes(file[..8].try_into().unwrap()) as usize;
    let header = std::str::from_utf8(&file[8..8 + header_len]).unwrap();
    let data = &file[8 + header_len..];
    // `mean.bias` (2 x F32, 8 bytes) relabelled: dtype and shape, then the file is loaded.
    let relabel = |dtype: &str, shape: serde_json::Value| {
        let mut json: serde_json::Value = serde_json::from_str(header).unwrap();
        json["mean.bias"]["dtype"] = dtype.into();
        json["mean.bias"]["shape"] = shape;
        load(&raw(&json.to_string(), data))
    };
    // Same element size, so offsets stay valid.
    assert_eq!(
        relabel("I32", serde_json::json!([2])),
        WeightsError::WrongDtype {
            tensor: "mean.bias".into(),
            dtype: "I32".into()
        }
    );
    // Every dtype of the format is known, also those newer than F8_E4M3: 8 bytes of 8-bit floats.
    assert_eq!(
        relabel("F8_E4M3FNUZ", serde_json::json!([8])),
        WeightsError::WrongDtype {
            tensor: "mean.bias".into(),
            dtype: "F8_E4M3FNUZ".into()
        }
    );
    // F16 needs half the bytes, C64 twice as many: the offsets no longer match the shape.
    assert!(matches!(
        relabel("F16", serde_json::json!([2])),
        WeightsError::DataOffsets { needed: 4, .. }
    ));
    assert!(matches!(
        relabel("C64", serde_json::json!([2])),
        WeightsError::DataOffsets { needed: 16, .. }
    ));
    // 15 four-bit values are 60 bits, not whole bytes.
    match relabel("F4", serde_json::json!([3, 5])) {
        WeightsError::TensorEntry { tensor, problem } => {
            assert_eq!(tensor, "mean.bias");
            assert!(problem.contains("do not fill whole bytes"), "{problem}");
        }
        other => panic!("F4 [3, 5]: {other:?}"),
    }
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

#[test]
fn the_reference_crate_reads_what_encode_writes() {
    let meta = small();
    let tensors = common::tensors(&meta, 2);
    let bytes = encode(&meta.to_map(), &tensors);
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    assert_eq!(st.len(), tensors.len());
    for tensor in &tensors {
        let view = st.tensor(&tensor.name).unwrap();
        assert_eq!(view.dtype(), safetensors::Dtype::F32);
        assert_eq!(view.shape(), tensor.shape.as_slice());
        let values: Vec<u8> = tensor.values.iter().flat_map(|v| v.to_le_bytes()).collect();
        assert_eq!(view.data(), values.as_slice(), "{}", tensor.name);
    }
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let metadata: BTreeMap<String, String> =
        header.metadata().clone().unwrap().into_iter().collect();
    assert_eq!(metadata, meta.to_map());
}

/// Why container.rs checks the framing and the byte ranges itself: the reference parser
/// (`SafeTensors::deserialize`) accepts or reports without names what these tests require to be
/// named. If this test fails, a newer crate gives the detail and the hand checks can go.
#[test]
fn the_reference_crate_lacks_the_detail_of_the_named_errors() {
    use safetensors::SafeTensorError as E;
    let reference = |bytes: &[u8]| safetensors::SafeTensors::deserialize(bytes).map(|_| ());
    let entry = |entries: &str| format!(r#"{{"__metadata__": {}, {entries}}}"#, meta_json());
    let unknown_field =
        entry(r#""t": {"dtype": "F32", "shape": [1], "data_offsets": [0, 4], "x": 1}"#);
    assert!(reference(&raw(&unknown_field, &[0; 4])).is_ok());
    assert!(reference(&raw("{}", &[])).is_ok(), "no __metadata__");
    let short_offsets = entry(r#""t": {"dtype": "F32", "shape": [2], "data_offsets": [0, 4]}"#);
    assert!(matches!(
        reference(&raw(&short_offsets, &[0; 4])),
        Err(E::TensorInvalidInfo)
    ));
    let file = common::file(&small(), 1);
    let mut trailing = file.clone();
    trailing.push(0);
    for bytes in [&file[..file.len() - 4], &trailing[..]] {
        assert!(matches!(reference(bytes), Err(E::MetadataIncompleteBuffer)));
    }
    let gap = entry(r#""t": {"dtype": "F32", "shape": [1], "data_offsets": [4, 8]}"#);
    let overlap = entry(
        r#""a": {"dtype": "F32", "shape": [2], "data_offsets": [0, 8]},
           "b": {"dtype": "F32", "shape": [1], "data_offsets": [4, 8]}"#,
    );
    for header in [gap, overlap] {
        assert!(matches!(
            reference(&raw(&header, &[0; 8])),
            Err(E::InvalidOffset(_))
        ));
    }
    let bad_dtype = entry(r#""t": {"dtype": "Q7", "shape": [1], "data_offsets": [0, 4]}"#);
    match reference(&raw(&bad_dtype, &[0; 4])) {
        Err(E::InvalidHeaderDeserialization(err)) => assert!(!err.to_string().contains("`t`")),
        other => panic!("{other:?}"),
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
