//! The `__metadata__` of a policy file: architecture, action post-processing, observation
//! normalisation and provenance, all as strings (the safetensors metadata is a string map).
//!
//! Integers are decimal strings; lists are JSON arrays inside the string (`"[256, 256]"`).
//! Every key of format version 1 is required and no other key is accepted, so a typo in an
//! exporter is an error instead of a silently ignored setting.

use std::collections::BTreeMap;
use std::fmt;

use crate::error::WeightsError;

/// Value of the `format` key.
pub const FORMAT_NAME: &str = "hmmarl-policy";
/// The format version this runtime reads and writes.
pub const FORMAT_VERSION: u32 = 1;

/// Every metadata key of format version 1, in the order the README lists them.
pub const METADATA_KEYS: [&str; 15] = [
    "format",
    "format_version",
    "obs_size",
    "action_size",
    "lstm_hidden_size",
    "mlp_layers",
    "activation",
    "action_squash",
    "action_scale",
    "action_offset",
    "obs_normalization",
    "task",
    "anatomies",
    "exploration_steps",
    "commit",
];

/// Hidden-layer activation of the MLP (PyTorch `nn.ReLU`, `nn.Tanh`, `nn.ELU(alpha=1)`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// `max(x, 0)`.
    Relu,
    /// `tanh(x)`.
    Tanh,
    /// `x` for `x > 0`, else `exp(x) - 1` (alpha = 1).
    Elu,
}

impl Activation {
    /// The metadata spelling.
    pub fn name(self) -> &'static str {
        match self {
            Activation::Relu => "relu",
            Activation::Tanh => "tanh",
            Activation::Elu => "elu",
        }
    }
}

/// How the mean head's output becomes an action before scaling.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Squash {
    /// `tanh(mean)`: the squashed Gaussian of SAC; actions in `offset ± scale`.
    Tanh,
    /// The mean itself.
    None,
}

impl Squash {
    /// The metadata spelling.
    pub fn name(self) -> &'static str {
        match self {
            Squash::Tanh => "tanh",
            Squash::None => "none",
        }
    }
}

/// Observation normalisation applied before the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObsNormalization {
    /// The observation goes in as it is.
    None,
    /// `(obs - obs_mean) / obs_std` with the tensors `obs_mean` and `obs_std`.
    MeanStd,
}

impl ObsNormalization {
    /// The metadata spelling.
    pub fn name(self) -> &'static str {
        match self {
            ObsNormalization::None => "none",
            ObsNormalization::MeanStd => "mean_std",
        }
    }
}

/// Where the weights came from (not used for acting; shown by `hmmarl policy inspect`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Provenance {
    /// Training task, e.g. `A2R`.
    pub task: String,
    /// Names of the training anatomies.
    pub anatomies: Vec<String>,
    /// Exploration (environment) steps the agent was trained for.
    pub exploration_steps: u64,
    /// Source commit of the trainer (free text, e.g. a git hash or `unknown`).
    pub commit: String,
}

/// Everything the metadata says about a policy.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyMetadata {
    /// Observation length.
    pub obs_size: usize,
    /// Action length.
    pub action_size: usize,
    /// LSTM hidden size; 0 means no LSTM.
    pub lstm_hidden_size: usize,
    /// Output sizes of the MLP's hidden layers, in order (may be empty).
    pub mlp_layers: Vec<usize>,
    /// MLP activation.
    pub activation: Activation,
    /// Squashing of the mean.
    pub action_squash: Squash,
    /// `action = squash(mean) * action_scale + action_offset`, per action dimension.
    pub action_scale: Vec<f32>,
    /// See [`PolicyMetadata::action_scale`].
    pub action_offset: Vec<f32>,
    /// Observation normalisation.
    pub obs_normalization: ObsNormalization,
    /// Training provenance.
    pub provenance: Provenance,
}

/// Shortens a value for an error message.
fn shorten(value: &str) -> String {
    const MAX: usize = 80;
    if value.chars().count() <= MAX {
        value.to_owned()
    } else {
        let head: String = value.chars().take(MAX).collect();
        format!("{head}...")
    }
}

struct Reader<'a> {
    map: &'a BTreeMap<String, String>,
}

impl<'a> Reader<'a> {
    fn get(&self, key: &'static str) -> Result<&'a str, WeightsError> {
        self.map
            .get(key)
            .map(String::as_str)
            .ok_or(WeightsError::MissingMetadata { key })
    }

    fn invalid(&self, key: &'static str, expected: &'static str) -> WeightsError {
        WeightsError::InvalidMetadata {
            key,
            value: shorten(self.map.get(key).map(String::as_str).unwrap_or_default()),
            expected,
        }
    }

    /// A decimal integer (no sign, no spaces) of at most `max`.
    fn integer(
        &self,
        key: &'static str,
        max: u64,
        expected: &'static str,
    ) -> Result<u64, WeightsError> {
        let text = self.get(key)?;
        if text.is_empty() || !text.bytes().all(|b| b.is_ascii_digit()) {
            return Err(self.invalid(key, expected));
        }
        match text.parse::<u64>() {
            Ok(value) if value <= max => Ok(value),
            _ => Err(self.invalid(key, expected)),
        }
    }

    fn json<T: serde::de::DeserializeOwned>(
        &self,
        key: &'static str,
        expected: &'static str,
    ) -> Result<T, WeightsError> {
        serde_json::from_str(self.get(key)?).map_err(|_| self.invalid(key, expected))
    }
}

/// Largest layer size accepted (keeps every product of sizes far from overflow).
const MAX_SIZE: u64 = 1 << 20;

impl PolicyMetadata {
    /// Parses and checks the metadata map.
    pub fn from_map(map: &BTreeMap<String, String>) -> Result<Self, WeightsError> {
        let reader = Reader { map };
        let format = reader.get("format")?;
        if format != FORMAT_NAME {
            return Err(WeightsError::UnsupportedFormat {
                found: shorten(format),
            });
        }
        let version = reader.get("format_version")?;
        if version != FORMAT_VERSION.to_string() {
            return Err(WeightsError::UnsupportedVersion {
                found: shorten(version),
                supported: FORMAT_VERSION,
            });
        }
        if let Some(key) = map
            .keys()
            .find(|key| !METADATA_KEYS.contains(&key.as_str()))
        {
            return Err(WeightsError::UnknownMetadata { key: shorten(key) });
        }
        const SIZE: &str = "a positive decimal integer up to 1048576";
        let obs_size = reader.integer("obs_size", MAX_SIZE, SIZE)? as usize;
        if obs_size == 0 {
            return Err(reader.invalid("obs_size", SIZE));
        }
        let action_size = reader.integer("action_size", MAX_SIZE, SIZE)? as usize;
        if action_size == 0 {
            return Err(reader.invalid("action_size", SIZE));
        }
        let lstm_hidden_size = reader.integer(
            "lstm_hidden_size",
            MAX_SIZE,
            "a decimal integer up to 1048576 (0 = no LSTM)",
        )? as usize;
        const LAYERS: &str = "a JSON array of positive layer sizes up to 1048576, e.g. [256, 256]";
        let mlp_layers: Vec<u64> = reader.json("mlp_layers", LAYERS)?;
        if mlp_layers.len() > 64 || mlp_layers.iter().any(|&n| n == 0 || n > MAX_SIZE) {
            return Err(reader.invalid("mlp_layers", LAYERS));
        }
        let mlp_layers = mlp_layers.into_iter().map(|n| n as usize).collect();
        let activation = match reader.get("activation")? {
            "relu" => Activation::Relu,
            "tanh" => Activation::Tanh,
            "elu" => Activation::Elu,
            _ => return Err(reader.invalid("activation", "one of relu, tanh, elu")),
        };
        let action_squash = match reader.get("action_squash")? {
            "tanh" => Squash::Tanh,
            "none" => Squash::None,
            _ => return Err(reader.invalid("action_squash", "one of tanh, none")),
        };
        const FLOATS: &str = "a JSON array of finite numbers, one per action dimension";
        let action_scale = float_list(&reader, "action_scale", FLOATS)?;
        let action_offset = float_list(&reader, "action_offset", FLOATS)?;
        for (key, list) in [
            ("action_scale", &action_scale),
            ("action_offset", &action_offset),
        ] {
            if list.len() != action_size {
                return Err(WeightsError::InconsistentMetadata {
                    message: format!(
                        "`{key}` has {} values but `action_size` is {action_size}",
                        list.len()
                    ),
                });
            }
        }
        let obs_normalization = match reader.get("obs_normalization")? {
            "none" => ObsNormalization::None,
            "mean_std" => ObsNormalization::MeanStd,
            _ => return Err(reader.invalid("obs_normalization", "one of none, mean_std")),
        };
        let task = reader.get("task")?.to_owned();
        let anatomies: Vec<String> = reader.json(
            "anatomies",
            "a JSON array of strings, e.g. [\"patient_01\"]",
        )?;
        let exploration_steps = reader.integer(
            "exploration_steps",
            u64::MAX,
            "a non-negative decimal integer",
        )?;
        let commit = reader.get("commit")?.to_owned();
        Ok(PolicyMetadata {
            obs_size,
            action_size,
            lstm_hidden_size,
            mlp_layers,
            activation,
            action_squash,
            action_scale,
            action_offset,
            obs_normalization,
            provenance: Provenance {
                task,
                anatomies,
                exploration_steps,
                commit,
            },
        })
    }

    /// The metadata map that [`PolicyMetadata::from_map`] reads back to `self` (f32 values are
    /// written with the shortest decimal that round-trips).
    pub fn to_map(&self) -> BTreeMap<String, String> {
        let list = |values: &[f32]| {
            let items: Vec<String> = values.iter().map(|v| format!("{v:?}")).collect();
            format!("[{}]", items.join(", "))
        };
        let entries: [(&str, String); 15] = [
            ("format", FORMAT_NAME.to_owned()),
            ("format_version", FORMAT_VERSION.to_string()),
            ("obs_size", self.obs_size.to_string()),
            ("action_size", self.action_size.to_string()),
            ("lstm_hidden_size", self.lstm_hidden_size.to_string()),
            ("mlp_layers", serde_json::json!(self.mlp_layers).to_string()),
            ("activation", self.activation.name().to_owned()),
            ("action_squash", self.action_squash.name().to_owned()),
            ("action_scale", list(&self.action_scale)),
            ("action_offset", list(&self.action_offset)),
            (
                "obs_normalization",
                self.obs_normalization.name().to_owned(),
            ),
            ("task", self.provenance.task.clone()),
            (
                "anatomies",
                serde_json::json!(self.provenance.anatomies).to_string(),
            ),
            (
                "exploration_steps",
                self.provenance.exploration_steps.to_string(),
            ),
            ("commit", self.provenance.commit.clone()),
        ];
        entries
            .into_iter()
            .map(|(key, value)| (key.to_owned(), value))
            .collect()
    }

    /// Input size of the MLP (the LSTM's hidden size, or the observation size without LSTM).
    pub fn features_size(&self) -> usize {
        if self.lstm_hidden_size > 0 {
            self.lstm_hidden_size
        } else {
            self.obs_size
        }
    }

    /// Number of f32 parameters the file must hold (all heads included).
    pub fn parameter_count(&self) -> usize {
        let h = self.lstm_hidden_size;
        let mut count = if h > 0 {
            4 * h * (self.obs_size + h + 2)
        } else {
            0
        };
        let mut width = self.features_size();
        for &n in &self.mlp_layers {
            count += n * (width + 1);
            width = n;
        }
        count += 2 * self.action_size * (width + 1);
        if self.obs_normalization == ObsNormalization::MeanStd {
            count += 2 * self.obs_size;
        }
        count
    }
}

fn float_list(
    reader: &Reader<'_>,
    key: &'static str,
    expected: &'static str,
) -> Result<Vec<f32>, WeightsError> {
    let values: Vec<f64> = reader.json(key, expected)?;
    values
        .into_iter()
        .map(|value| {
            let value = value as f32;
            if value.is_finite() {
                Ok(value)
            } else {
                Err(reader.invalid(key, expected))
            }
        })
        .collect()
}

impl fmt::Display for PolicyMetadata {
    /// A one-line architecture summary, e.g. `obs 18 -> LSTM 128 -> MLP [256, 256] relu -> 4 (tanh)`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "obs {}", self.obs_size)?;
        if self.obs_normalization == ObsNormalization::MeanStd {
            write!(f, " (normalised)")?;
        }
        if self.lstm_hidden_size > 0 {
            write!(f, " -> LSTM {}", self.lstm_hidden_size)?;
        }
        if !self.mlp_layers.is_empty() {
            write!(
                f,
                " -> MLP {:?} {}",
                self.mlp_layers,
                self.activation.name()
            )?;
        }
        write!(
            f,
            " -> action {} ({})",
            self.action_size,
            self.action_squash.name()
        )
    }
}
