//! The shipped anatomies' exact generator parameters.

use super::{GeneratorError, GeneratorParams};
use crate::model::ArchType;

/// One shipped anatomy: a name and the exact parameters that regenerate its file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Preset {
    /// File stem under `assets/vessels/`.
    pub name: &'static str,
    /// Generator seed.
    pub seed: u64,
    /// Arch type.
    pub arch_type: ArchType,
    /// Bovine variant.
    pub bovine: bool,
    /// Right tortuosity target.
    pub right_tortuosity: f64,
    /// Left tortuosity target.
    pub left_tortuosity: f64,
}

impl Preset {
    /// The generator parameters of this preset.
    pub fn params(&self) -> GeneratorParams {
        GeneratorParams {
            name: self.name.to_string(),
            seed: self.seed,
            arch_type: self.arch_type,
            bovine: self.bovine,
            right_tortuosity: Some(self.right_tortuosity),
            left_tortuosity: Some(self.left_tortuosity),
        }
    }
}

/// The shipped anatomies: `patient-01` ... `patient-10` and `phantom`.
///
/// The ten patients' tortuosity targets are ten standard-normal draws (Python's
/// `random.seed(7); random.gauss(0, 1)`), standardised to sample mean 0 and sample sd 1 and
/// mapped to the study's figures, then rounded to 3 decimals: the ten files therefore reproduce
/// the study's mean and sd (right 1.190 +- 0.070, left 1.140 +- 0.050) rather than a sample of it.
/// Patients 03 and 08 have Type-II arches, the other eight Type I, as in the study (8/10). The
/// phantom is one Type-I vasculature of average tortuosity.
pub const PRESETS: [Preset; 11] = [
    preset("patient-01", 101, ArchType::TypeI, 1.147, 1.179),
    preset("patient-02", 102, ArchType::TypeI, 1.230, 1.169),
    preset("patient-03", 103, ArchType::TypeII, 1.150, 1.078),
    preset("patient-04", 104, ArchType::TypeI, 1.141, 1.201),
    preset("patient-05", 105, ArchType::TypeI, 1.074, 1.184),
    preset("patient-06", 106, ArchType::TypeI, 1.152, 1.184),
    preset("patient-07", 107, ArchType::TypeI, 1.296, 1.077),
    preset("patient-08", 108, ArchType::TypeII, 1.221, 1.075),
    preset("patient-09", 109, ArchType::TypeI, 1.287, 1.116),
    preset("patient-10", 110, ArchType::TypeI, 1.202, 1.137),
    preset("phantom", 200, ArchType::TypeI, 1.180, 1.130),
];

pub(super) const fn preset(
    name: &'static str,
    seed: u64,
    arch_type: ArchType,
    right: f64,
    left: f64,
) -> Preset {
    Preset {
        name,
        seed,
        arch_type,
        bovine: false,
        right_tortuosity: right,
        left_tortuosity: left,
    }
}

/// The preset of that name (`patient-01` ... `patient-10`, `phantom`).
pub fn find_preset(name: &str) -> Result<Preset, GeneratorError> {
    PRESETS
        .iter()
        .find(|p| p.name == name)
        .copied()
        .ok_or_else(|| GeneratorError::UnknownPreset(name.to_string()))
}
