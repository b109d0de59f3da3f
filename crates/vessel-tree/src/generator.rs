//! Parametric generator of full mechanical-thrombectomy vasculatures: both common femoral
//! arteries up through the iliacs, the abdominal and thoracic aorta, the aortic arch with its
//! great vessels, and both carotid trees up to the distal internal carotid arteries.
//!
//! # Geometry
//!
//! Coordinates are mm in the patient LPS frame (x Left, y Posterior, z Superior). The centre of
//! the aortic arch's half-ellipse sits at the origin, so the arch apex is at z ~ 25-45 mm, the
//! carotid bifurcations at z ~ 150-180 mm and the femoral insertion at z ~ -600 mm. The root
//! branch is the ascending aorta (from the aortic valve); every other branch runs in the direction
//! of blood flow (proximal = towards the heart), so the femoral arteries' last points are their
//! inferior ends and the insertion direction points superiorly, back into the tree.
//!
//! Every branch is a centripetal Catmull-Rom spline through seeded control points, resampled at a
//! uniform spacing of at most 2 mm (aorta) or 1 mm (all other branches), with a lumen radius per
//! point that tapers linearly along the branch. Coordinates and radii are rounded to 1 um so the
//! written files are short and identical on every run.
//!
//! # Arch types
//!
//! The arch is a half-ellipse in a vertical plane turned 25-40 deg from the sagittal plane
//! (ascending aorta right-anterior, descending aorta left-posterior). Type II and Type III arches
//! are elongated (taller ellipse) and the brachiocephalic trunk (BCT) moves down the ascending
//! limb until its origin lies at the depth below the outer curvature line that the clinical
//! height classification prescribes (see [`crate::stats::classify_arch`] for the exact rule,
//! which is also used to check every generated tree). The left common carotid (LCCA) takes off
//! 12-20 mm and the left subclavian (LSA) a further 22-30 mm along the arch (stEVE's offsets), or,
//! in the bovine variant, the LCCA leaves the BCT 0-10 mm past the BCT's origin (where its
//! centerline leaves the arch lumen): a common ostium at 0, the LCCA arising from the trunk
//! beyond, outside the aorta either way, turned 40-60 deg from the trunk's course towards the
//! left and up. The BCT leaves the arch
//! leaning against the flow (an obtuse take-off angle, about 100-115 deg to the arch tangent in
//! the flow direction); the LCCA leans with the flow (about 55-65 deg), the more acute take-off
//! that makes the left side harder to catheterise.
//!
//! # Tortuosity
//!
//! The cervical carotids (CCA and ICA, each between its fixed end points) are displaced by a
//! smoothly windowed elliptical helix (`sin^2` window, so the ends and their tangents stay put):
//! small amplitudes give gentle S-curves, large ones coils and kinks. The amplitude is solved by
//! bisection so that the side's tortuosity (defined in [`crate::stats::side_tortuosity`]) hits a
//! target; the target is either given or drawn from the study's distribution (right 1.19 +- 0.07,
//! left 1.14 +- 0.05; a drawn target below the unperturbed route's own tortuosity is raised to just
//! above it, a given one is an error).
//!
//! # Determinism
//!
//! All randomness comes from one `ChaCha8Rng` seeded with [`GeneratorParams::seed`], drawn in a
//! fixed order; the same parameters give the same bits.

use crate::error::TreeError;
use crate::model::{ArchType, VesselTree};
use crate::stats::{self, Side};

mod arch;
mod branches;
mod curve;
mod presets;
mod regions;
mod shape;
#[cfg(test)]
mod tests;
mod tortuosity;

#[path = "generator_heldout.rs"]
pub mod heldout;

pub use arch::BOVINE_LCCA_MAX_MM;
pub(crate) use curve::{cumulative, point_and_tangent, polyline_length, round_um};
pub use presets::{PRESETS, Preset, find_preset};
pub use regions::{default_insertion, standard_regions};

use shape::Shape;
use tortuosity::solve_amplitude;

/// Centerline point spacing of the aorta branches, mm.
pub const AORTA_SPACING_MM: f64 = 2.0;
/// Centerline point spacing of all other branches, mm.
pub const BRANCH_SPACING_MM: f64 = 1.0;

/// Mean and standard deviation of the right-side tortuosity in the study (ten patients).
pub const STUDY_RIGHT_TORTUOSITY: (f64, f64) = (1.19, 0.07);
/// Mean and standard deviation of the left-side tortuosity in the study (ten patients).
pub const STUDY_LEFT_TORTUOSITY: (f64, f64) = (1.14, 0.05);

/// What to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct GeneratorParams {
    /// Name stored in the tree (e.g. `"patient-01"`).
    pub name: String,
    /// Seed of the one random generator; same parameters and seed give the same bits.
    pub seed: u64,
    /// Aortic arch type by the clinical height classification.
    pub arch_type: ArchType,
    /// Bovine variant: the LCCA takes off from the BCT.
    pub bovine: bool,
    /// Target right tortuosity; `None` draws one from the study's distribution.
    pub right_tortuosity: Option<f64>,
    /// Target left tortuosity; `None` draws one from the study's distribution.
    pub left_tortuosity: Option<f64>,
}

impl GeneratorParams {
    /// A Type-I, non-bovine anatomy with tortuosities drawn from the study's distribution.
    pub fn new(name: impl Into<String>, seed: u64) -> Self {
        GeneratorParams {
            name: name.into(),
            seed,
            arch_type: ArchType::TypeI,
            bovine: false,
            right_tortuosity: None,
            left_tortuosity: None,
        }
    }
}

/// Why a tree could not be generated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GeneratorError {
    /// The requested tortuosity cannot be reached with this seed's base geometry.
    #[error(
        "{side} tortuosity target {target} is outside what seed {seed} can build ({min:.3} to {max:.3})"
    )]
    TortuosityOutOfRange {
        /// `"right"` or `"left"`.
        side: &'static str,
        /// The requested value.
        target: f64,
        /// The seed.
        seed: u64,
        /// Tortuosity of the unperturbed carotids.
        min: f64,
        /// Tortuosity at the largest amplitude tried.
        max: f64,
    },
    /// The tortuosity target is not a finite number.
    #[error("{side} tortuosity target {target} is not a finite number >= 1")]
    TortuosityNotFinite {
        /// `"right"` or `"left"`.
        side: &'static str,
        /// The requested value.
        target: f64,
    },
    /// No preset of that name.
    #[error("unknown preset \"{0}\" (known: patient-01 ... patient-10, phantom)")]
    UnknownPreset(String),
    /// The generated parts failed validation (a generator bug; reported, never hidden).
    #[error("generated tree is invalid: {0}")]
    Invalid(#[from] TreeError),
    /// The generated arch does not classify as the requested type (a generator bug).
    #[error("generated arch classifies as {found:?}, not the requested {requested:?}")]
    ArchMismatch {
        /// Requested type.
        requested: ArchType,
        /// What [`stats::classify_arch`] found.
        found: Option<ArchType>,
    },
}

/// Generates and validates one anatomy.
pub fn generate(params: &GeneratorParams) -> Result<VesselTree, GeneratorError> {
    let shape = Shape::draw(params)?;
    let k_right = solve_amplitude(
        &shape,
        Side::Right,
        shape.right_target,
        params.right_tortuosity.is_some(),
    )?;
    let k_left = solve_amplitude(
        &shape,
        Side::Left,
        shape.left_target,
        params.left_tortuosity.is_some(),
    )?;
    let branches = shape.build(k_right, k_left);
    let insertion = default_insertion(&branches)?;
    let regions = standard_regions(&branches)?;
    let tree = VesselTree::from_parts(
        params.name.clone(),
        Some(params.arch_type),
        params.bovine,
        branches,
        insertion,
        regions,
    )?;
    let found = stats::classify_arch(tree.branches());
    if found != Some(params.arch_type) {
        return Err(GeneratorError::ArchMismatch {
            requested: params.arch_type,
            found,
        });
    }
    Ok(tree)
}

/// Generates one preset.
pub fn generate_preset(preset: &Preset) -> Result<VesselTree, GeneratorError> {
    generate(&preset.params())
}
