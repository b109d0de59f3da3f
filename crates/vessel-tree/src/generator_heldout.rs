//! The held-out anatomy set: anatomies that no training run may touch, for measuring how agents
//! and the expert do on vasculatures they have never seen.
//!
//! Two parts, all made from code (so the set is reproducible) and shipped under
//! `assets/vessels/heldout/` (so it cannot drift silently: a test regenerates every file and
//! compares bytes):
//!
//! - **Generated**: [`GENERATED`] anatomies from generator seeds `90_001, 90_002, ...`, inside
//!   [`RESERVED_SEEDS`] (`90_000..=99_999`), which are reserved for evaluation: the training code
//!   (`hmmarl.train`) refuses them and every held-out anatomy. The arch types cycle through Type
//!   I, II, III and the bovine variant of each (four anatomies of each of the six), and the
//!   tortuosities are drawn by the generator from the study's distribution (right 1.19 +- 0.07,
//!   left 1.14 +- 0.05).
//! - **Augmented**: one variant of each of the ten shipped patients with the study's augmentation
//!   (`augment::augment`: +-10 deg about each axis, 0.7-1.3 width and height), augmentation seed
//!   [`AUGMENT_SEED_BASE`] + patient number. Training with `augment_anatomy` draws its own
//!   augmentations from the episode seed (`seed ^ 0xA116`): a training episode would reproduce one
//!   of these only with an episode seed of about `2^62 + k`, which the trainer's 32-bit seeds
//!   never give. These variants are near the training distribution on purpose: they measure
//!   robustness to the study's augmentation, the generated ones generalisation.

use std::ops::RangeInclusive;

use crate::augment;
use crate::generator::{self, GeneratorError, GeneratorParams, PRESETS};
use crate::model::{ArchType, VesselTree};

/// Generator seeds reserved for evaluation; no training run may generate an anatomy from them.
pub const RESERVED_SEEDS: RangeInclusive<u64> = 90_000..=99_999;

/// Number of generated held-out anatomies.
pub const GENERATED: usize = 24;

/// First generator seed of the generated part (member `k` = 1.. has seed `SEED_BASE + k`).
pub const SEED_BASE: u64 = 90_000;

/// Augmentation seed of patient `n`'s held-out variant: `AUGMENT_SEED_BASE + n`.
pub const AUGMENT_SEED_BASE: u64 = 0x4845_4c44_0000_0000;

/// Name of the whole set (`hmmarl eval --anatomy heldout`).
pub const SET_NAME: &str = "heldout";

/// Directory of the shipped files, relative to the repository root.
pub const ASSET_DIR: &str = "assets/vessels/heldout";

/// Whether `seed` is reserved for the held-out set.
pub fn is_reserved_seed(seed: u64) -> bool {
    RESERVED_SEEDS.contains(&seed)
}

/// How a held-out anatomy is made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Source {
    /// Generated from a reserved seed, tortuosities drawn from the study's distribution.
    Generated {
        /// Generator seed (in [`RESERVED_SEEDS`]).
        seed: u64,
        /// Arch type.
        arch_type: ArchType,
        /// Bovine variant.
        bovine: bool,
    },
    /// One of the shipped patients, augmented.
    Augmented {
        /// The patient's preset name (`patient-01` ...).
        patient: &'static str,
        /// Augmentation seed.
        seed: u64,
    },
}

/// One member of the held-out set.
#[derive(Debug, Clone, PartialEq)]
pub struct Member {
    /// Name stored in the file and its file stem (`heldout-01` ..., `heldout-patient-01-aug`).
    pub name: String,
    /// How it is made.
    pub source: Source,
}

/// Arch types of the generated part, cycled in this order.
const CYCLE: [(ArchType, bool); 6] = [
    (ArchType::TypeI, false),
    (ArchType::TypeII, false),
    (ArchType::TypeIII, false),
    (ArchType::TypeI, true),
    (ArchType::TypeII, true),
    (ArchType::TypeIII, true),
];

/// Every member, generated ones first, in a fixed order.
pub fn members() -> Vec<Member> {
    let mut out: Vec<Member> = (1..=GENERATED)
        .map(|k| {
            let (arch_type, bovine) = CYCLE[(k - 1) % CYCLE.len()];
            Member {
                name: format!("{SET_NAME}-{k:02}"),
                source: Source::Generated {
                    seed: SEED_BASE + k as u64,
                    arch_type,
                    bovine,
                },
            }
        })
        .collect();
    for (n, p) in PRESETS
        .iter()
        .filter(|p| p.name.starts_with("patient-"))
        .enumerate()
    {
        out.push(Member {
            name: format!("{SET_NAME}-{}-aug", p.name),
            source: Source::Augmented {
                patient: p.name,
                seed: AUGMENT_SEED_BASE + n as u64 + 1,
            },
        });
    }
    out
}

/// Why a held-out anatomy could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum HeldoutError {
    /// The generator failed on a member.
    #[error("held-out anatomy {name}: {source}")]
    Generate {
        /// The member.
        name: String,
        /// The generator's error.
        source: GeneratorError,
    },
    /// The augmented tree failed validation.
    #[error("held-out anatomy {name}: augmented tree is invalid: {source}")]
    Augment {
        /// The member.
        name: String,
        /// The validation error.
        source: crate::error::TreeError,
    },
}

/// Makes one member from code (the shipped patients are their presets, identical to the files).
pub fn build(member: &Member) -> Result<VesselTree, HeldoutError> {
    match member.source {
        Source::Generated {
            seed,
            arch_type,
            bovine,
        } => {
            let params = GeneratorParams {
                arch_type,
                bovine,
                ..GeneratorParams::new(member.name.clone(), seed)
            };
            generator::generate(&params).map_err(|source| HeldoutError::Generate {
                name: member.name.clone(),
                source,
            })
        }
        Source::Augmented { patient, seed } => {
            let preset =
                generator::find_preset(patient).map_err(|source| HeldoutError::Generate {
                    name: member.name.clone(),
                    source,
                })?;
            let tree =
                generator::generate_preset(&preset).map_err(|source| HeldoutError::Generate {
                    name: member.name.clone(),
                    source,
                })?;
            augment::augment(&tree, seed, member.name.clone())
                .map(|(t, _)| t)
                .map_err(|source| HeldoutError::Augment {
                    name: member.name.clone(),
                    source,
                })
        }
    }
}

/// The manifest written beside the files: the seed range, and per member its name and source.
pub fn manifest_json() -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(out, "{{");
    let _ = writeln!(out, "  \"format\": \"hmmarl-heldout-set\",");
    let _ = writeln!(out, "  \"version\": 1,");
    let _ = writeln!(
        out,
        "  \"reserved_generator_seeds\": [{}, {}],",
        RESERVED_SEEDS.start(),
        RESERVED_SEEDS.end()
    );
    let _ = writeln!(out, "  \"members\": [");
    let all = members();
    for (i, m) in all.iter().enumerate() {
        let comma = if i + 1 < all.len() { "," } else { "" };
        let body = match m.source {
            Source::Generated {
                seed,
                arch_type,
                bovine,
            } => format!(
                "\"generator_seed\": {seed}, \"arch_type\": \"{}\", \"bovine\": {bovine}",
                arch_type_name(arch_type)
            ),
            Source::Augmented { patient, seed } => {
                format!("\"patient\": \"{patient}\", \"augment_seed\": {seed}")
            }
        };
        let _ = writeln!(out, "    {{\"name\": \"{}\", {body}}}{comma}", m.name);
    }
    let _ = writeln!(out, "  ]");
    let _ = writeln!(out, "}}");
    out
}

fn arch_type_name(t: ArchType) -> &'static str {
    match t {
        ArchType::TypeI => "type_i",
        ArchType::TypeII => "type_ii",
        ArchType::TypeIII => "type_iii",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn asset_dir() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../..")
            .join(ASSET_DIR)
    }

    #[test]
    fn members_cover_every_arch_type_with_reserved_seeds() {
        let all = members();
        assert_eq!(all.len(), GENERATED + 10);
        let mut names: Vec<&str> = all.iter().map(|m| m.name.as_str()).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), all.len(), "duplicate names");
        for (arch, bovine) in CYCLE {
            let n = all
                .iter()
                .filter(|m| {
                    matches!(m.source, Source::Generated { arch_type, bovine: b, .. }
                        if arch_type == arch && b == bovine)
                })
                .count();
            assert_eq!(n, 4, "{arch:?} bovine={bovine}");
        }
        for m in &all {
            assert!(m.name.starts_with("heldout-"), "{}", m.name);
            if let Source::Generated { seed, .. } = m.source {
                assert!(is_reserved_seed(seed), "{}: seed {seed}", m.name);
            }
        }
        // No shipped preset draws from the reserved range.
        assert!(PRESETS.iter().all(|p| !is_reserved_seed(p.seed)));
        assert!(!is_reserved_seed(89_999) && !is_reserved_seed(100_000));
    }

    #[test]
    fn shipped_files_regenerate_byte_for_byte() {
        let dir = asset_dir();
        for m in members() {
            let path = dir.join(format!("{}.json", m.name));
            let shipped = std::fs::read_to_string(&path)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            let tree = build(&m).unwrap();
            assert_eq!(tree.name(), m.name);
            assert!(
                tree.to_json_string() == shipped,
                "{} differs from `hmmarl vessel heldout` output",
                path.display()
            );
            if let Source::Generated {
                arch_type, bovine, ..
            } = m.source
            {
                assert_eq!(tree.arch_type(), Some(arch_type));
                assert_eq!(tree.bovine(), bovine);
            }
        }
        let manifest = std::fs::read_to_string(dir.join("manifest.json")).unwrap();
        assert_eq!(manifest, manifest_json());
    }
}
