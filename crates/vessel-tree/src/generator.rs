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

use nalgebra::{Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::TreeError;
use crate::model::{ArchType, Branch, Insertion, Region, VesselTree, names, regions};
use crate::stats::{self, Side};

#[path = "generator_heldout.rs"]
pub mod heldout;

/// Centerline point spacing of the aorta branches, mm.
pub const AORTA_SPACING_MM: f64 = 2.0;
/// Centerline point spacing of all other branches, mm.
pub const BRANCH_SPACING_MM: f64 = 1.0;

/// Mean and standard deviation of the right-side tortuosity in the study (ten patients).
pub const STUDY_RIGHT_TORTUOSITY: (f64, f64) = (1.19, 0.07);
/// Mean and standard deviation of the left-side tortuosity in the study (ten patients).
pub const STUDY_LEFT_TORTUOSITY: (f64, f64) = (1.14, 0.05);

/// Largest tortuosity amplitude scale tried by the bisection, mm of ICA displacement.
const MAX_AMPLITUDE_MM: f64 = 22.0;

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

const fn preset(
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

/// The default insertion: 60 % along the right common femoral artery, pointing back up the
/// vessel (against its point order, i.e. into the tree).
pub fn default_insertion(branches: &[Branch]) -> Result<Insertion, TreeError> {
    let cfa = find_branch(branches, names::RIGHT_COMMON_FEMORAL, "insertion")?;
    let cum = cumulative(&cfa.points_mm);
    let length = *cum.last().unwrap_or(&0.0);
    let s = 0.6 * length;
    let (point, tangent) = point_and_tangent(&cfa.points_mm, &cum, s);
    Ok(Insertion {
        branch: names::RIGHT_COMMON_FEMORAL.to_string(),
        point_mm: point,
        direction: -tangent,
    })
}

/// Arc-length position of the default insertion on the right common femoral (fraction of its
/// length), shared by [`default_insertion`] and the `insertion` region.
const INSERTION_FRACTION: f64 = 0.6;

/// The standard task regions (branch + arc-length interval, mm from the branch's first point):
///
/// | region | branch | interval |
/// |---|---|---|
/// | `insertion` | right common femoral | the 15 mm (at most 40 % of the branch) just distal of the insertion point |
/// | `descending_aorta` | descending thoracic aorta | 20 to 80 mm (clipped to 10-60 % of the branch) |
/// | `rcca` | RCCA | 20 to 70 mm (clipped to 15-70 %) |
/// | `lcca` | LCCA | 30 to 90 mm (clipped to 20-70 %), past its curve out of the arch |
/// | `rica`, `lica` | RICA, LICA | 40 % to 85 % of the branch |
pub fn standard_regions(branches: &[Branch]) -> Result<Vec<Region>, TreeError> {
    let len = |name: &str, region: &str| -> Result<f64, TreeError> {
        let b = find_branch(branches, name, region)?;
        Ok(polyline_length(&b.points_mm))
    };
    let clip = |length: f64, start: f64, end: f64, lo: f64, hi: f64| -> (f64, f64) {
        (
            start.clamp(lo * length, hi * length),
            end.clamp(lo * length, hi * length),
        )
    };
    let mut out = Vec::new();
    let cfa = len(names::RIGHT_COMMON_FEMORAL, regions::INSERTION)?;
    let ins = INSERTION_FRACTION * cfa;
    let extent = 15.0f64.min(0.4 * cfa);
    out.push(region(
        regions::INSERTION,
        names::RIGHT_COMMON_FEMORAL,
        ins,
        (ins + extent).min(cfa),
    ));
    let desc = len(names::DESCENDING_AORTA, regions::DESCENDING_AORTA)?;
    let (a, b) = clip(desc, 20.0, 80.0, 0.1, 0.6);
    out.push(region(
        regions::DESCENDING_AORTA,
        names::DESCENDING_AORTA,
        a,
        b,
    ));
    let rcca = len(names::RCCA, regions::RCCA)?;
    let (a, b) = clip(rcca, 20.0, 70.0, 0.15, 0.7);
    out.push(region(regions::RCCA, names::RCCA, a, b));
    let lcca = len(names::LCCA, regions::LCCA)?;
    let (a, b) = clip(lcca, 30.0, 90.0, 0.2, 0.7);
    out.push(region(regions::LCCA, names::LCCA, a, b));
    let rica = len(names::RICA, regions::RICA)?;
    out.push(region(regions::RICA, names::RICA, 0.4 * rica, 0.85 * rica));
    let lica = len(names::LICA, regions::LICA)?;
    out.push(region(regions::LICA, names::LICA, 0.4 * lica, 0.85 * lica));
    Ok(out)
}

fn region(name: &str, branch: &str, start_mm: f64, end_mm: f64) -> Region {
    Region {
        name: name.to_string(),
        branch: branch.to_string(),
        start_mm: round_um(start_mm),
        end_mm: round_um(end_mm),
    }
}

fn find_branch<'a>(
    branches: &'a [Branch],
    name: &str,
    region: &str,
) -> Result<&'a Branch, TreeError> {
    branches
        .iter()
        .find(|b| b.name == name)
        .ok_or_else(|| TreeError::RegionUnknownBranch {
            region: region.to_string(),
            branch: name.to_string(),
        })
}

/// Bisection on the tortuosity amplitude of one side. A drawn (not `given`) target below what the
/// base geometry already has (elongated Type II/III arches and bovine routes are more tortuous
/// to begin with) is raised to just above that minimum instead of failing.
fn solve_amplitude(
    shape: &Shape,
    side: Side,
    target: f64,
    given: bool,
) -> Result<f64, GeneratorError> {
    let label = match side {
        Side::Right => "right",
        Side::Left => "left",
    };
    if !target.is_finite() || target < 1.0 {
        return Err(GeneratorError::TortuosityNotFinite {
            side: label,
            target,
        });
    }
    let tort = |k: f64| -> f64 {
        let (kr, kl) = match side {
            Side::Right => (k, 0.0),
            Side::Left => (0.0, k),
        };
        stats::side_tortuosity(&shape.build(kr, kl), side).unwrap_or(f64::NAN)
    };
    let min = tort(0.0);
    let max = tort(MAX_AMPLITUDE_MM);
    let target = if given {
        target
    } else {
        target.clamp(min + 0.002, max)
    };
    if !(target >= min && target <= max) {
        return Err(GeneratorError::TortuosityOutOfRange {
            side: label,
            target,
            seed: shape.seed,
            min,
            max,
        });
    }
    let (mut lo, mut hi) = (0.0, MAX_AMPLITUDE_MM);
    // 40 halvings: 22 mm / 2^40 ~ 2e-11 mm, far below the 1 um rounding of the output.
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if tort(mid) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(0.5 * (lo + hi))
}

/// Seeded shape of the helix that makes one cervical carotid tortuous.
#[derive(Debug, Clone, Copy)]
struct Coil {
    /// Wavelength, mm.
    wavelength_mm: f64,
    /// Ratio of the second to the first displacement axis (0 = planar S-curves, 1 = circular coils).
    ellipticity: f64,
    /// Phase at the proximal end, rad.
    phase: f64,
    /// Azimuth of the first displacement axis about z, rad.
    azimuth: f64,
}

impl Coil {
    fn draw(rng: &mut ChaCha8Rng, wavelength: (f64, f64)) -> Coil {
        Coil {
            wavelength_mm: rng.random_range(wavelength.0..wavelength.1),
            ellipticity: rng.random_range(0.3..1.0),
            phase: rng.random_range(0.0..std::f64::consts::TAU),
            azimuth: rng.random_range(0.0..std::f64::consts::TAU),
        }
    }
}

/// One side's carotid geometry (before the tortuosity displacement).
#[derive(Debug, Clone)]
struct Carotid {
    cca_ctrl: Vec<Point3<f64>>,
    ica_end: Point3<f64>,
    ica_mid: Vector3<f64>,
    eca_ctrl_offsets: Vec<Vector3<f64>>,
    cca_radius: (f64, f64),
    ica_radius: (f64, f64),
    eca_radius: (f64, f64),
    cca_coil: Coil,
    ica_coil: Coil,
    /// Share of the amplitude the CCA gets (the ICA gets 1).
    cca_share: f64,
}

/// Every random draw of one anatomy, made once, in a fixed order.
#[derive(Debug, Clone)]
struct Shape {
    seed: u64,
    bovine: bool,
    right_target: f64,
    left_target: f64,
    ascending_ctrl: Vec<Point3<f64>>,
    arch_center: Point3<f64>,
    arch_u: Vector3<f64>,
    arch_half_span: f64,
    arch_height: f64,
    lower_aorta_ctrl: Vec<Point3<f64>>,
    /// Index of the diaphragm control point in `lower_aorta_ctrl` (descending / abdominal cut).
    diaphragm_index: usize,
    iliac_right_ctrl: Vec<Point3<f64>>,
    iliac_left_ctrl: Vec<Point3<f64>>,
    /// Indices of the CIA/EIA and EIA/CFA cuts in the iliac control lists.
    iliac_cuts: (usize, usize),
    /// Radii (start, end) of: ascending, arch, descending, abdominal, CIA, EIA, CFA.
    aorta_radii: [(f64, f64); 7],
    bct_takeoff_mm: f64,
    bct_end: Point3<f64>,
    bct_radius: (f64, f64),
    rsa_offsets: Vec<Vector3<f64>>,
    rsa_radius: (f64, f64),
    lcca_takeoff_mm: f64,
    lsa_takeoff_mm: f64,
    lsa_offsets: Vec<Vector3<f64>>,
    lsa_radius: (f64, f64),
    right: Carotid,
    left: Carotid,
}

fn jitter(rng: &mut ChaCha8Rng, mm: f64) -> Vector3<f64> {
    Vector3::new(
        rng.random_range(-mm..mm),
        rng.random_range(-mm..mm),
        rng.random_range(-mm..mm),
    )
}

/// A standard normal draw (Box-Muller, two uniforms per draw).
///
/// Kept hand-written on purpose, not `rand_distr::StandardNormal`: the ziggurat consumes a
/// different number of words from the stream, so every later draw of the generator moves and
/// every preset changes. Tried (issue 15): `shipped_files_regenerate_byte_for_byte` fails at
/// patient-01, i.e. all eleven shipped anatomies, and with them every figure and results table
/// measured on them, would have to be regenerated.
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn scaled(rng: &mut ChaCha8Rng, scale: f64, start: f64, end: f64) -> (f64, f64) {
    let f = scale * rng.random_range(0.97..1.03);
    (start * f, end * f)
}

impl Shape {
    fn draw(params: &GeneratorParams) -> Result<Shape, GeneratorError> {
        let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
        let rng = &mut rng;
        // Tortuosity targets: drawn first so that giving them explicitly does not change the rest.
        let right_draw =
            STUDY_RIGHT_TORTUOSITY.0 + STUDY_RIGHT_TORTUOSITY.1 * normal(rng).clamp(-2.0, 2.0);
        let left_draw =
            STUDY_LEFT_TORTUOSITY.0 + STUDY_LEFT_TORTUOSITY.1 * normal(rng).clamp(-2.0, 2.0);
        let right_target = params.right_tortuosity.unwrap_or(right_draw);
        let left_target = params.left_tortuosity.unwrap_or(left_draw);

        let radius_scale = rng.random_range(0.95..1.05);
        // Arch: half-ellipse in a vertical plane; Type II / III are elongated.
        let elongation = match params.arch_type {
            ArchType::TypeI => 1.0,
            ArchType::TypeII => rng.random_range(1.3..1.45),
            ArchType::TypeIII => rng.random_range(1.6..1.8),
        };
        let arch_half_span = rng.random_range(30.0..35.0);
        let arch_height = rng.random_range(24.0..29.0) * elongation;
        let plane_angle = rng.random_range(25.0f64..40.0).to_radians();
        let arch_u = Vector3::new(plane_angle.sin(), plane_angle.cos(), 0.0);
        let arch_center = Point3::origin();
        let a_top = arch_center - arch_u * arch_half_span;
        let d_top = arch_center + arch_u * arch_half_span;

        // Ascending aorta: from the valve, up and to the right, ends vertical at the arch start.
        let asc_len = rng.random_range(45.0..55.0);
        let valve = a_top
            + Vector3::new(
                rng.random_range(6.0..10.0),
                rng.random_range(3.0..7.0),
                -asc_len,
            );
        let ascending_ctrl = vec![
            valve,
            a_top + Vector3::new(4.0, 2.5, -0.55 * asc_len) + jitter(rng, 1.0),
            a_top + Vector3::new(0.5, 0.3, -12.0),
            a_top,
        ];

        // Descending thoracic + abdominal aorta: down the spine, drifting medially and anteriorly.
        let desc_len = rng.random_range(170.0..188.0);
        let abd_len = rng.random_range(105.0..115.0);
        let lower_aorta_ctrl = vec![
            d_top,
            d_top + Vector3::new(0.0, 0.5, -22.0),
            d_top + Vector3::new(-2.0, 3.0, -0.4 * desc_len) + jitter(rng, 2.0),
            d_top + Vector3::new(-6.0, 2.0, -desc_len) + jitter(rng, 1.5),
            d_top + Vector3::new(-11.0, -9.0, -(desc_len + 0.5 * abd_len)) + jitter(rng, 2.0),
            d_top + Vector3::new(-15.0 - d_top.x * 0.5, -20.0, -(desc_len + abd_len)),
        ];
        let bifurcation = lower_aorta_ctrl[5];

        // Iliacs and femorals (right = -x, left = +x).
        let cia_len = rng.random_range(45.0..58.0);
        let eia_len = rng.random_range(88.0..100.0);
        let cfa_len = rng.random_range(38.0..45.0);
        let mut iliac = |sign: f64| -> Vec<Point3<f64>> {
            let lateral = |v: f64| sign * v;
            vec![
                bifurcation,
                bifurcation + Vector3::new(lateral(13.0), 3.0, -0.5 * cia_len),
                bifurcation + Vector3::new(lateral(27.0), 5.0, -0.9 * cia_len) + jitter(rng, 1.5),
                bifurcation
                    + Vector3::new(lateral(42.0), -2.0, -(0.9 * cia_len + 0.45 * eia_len))
                    + jitter(rng, 2.0),
                bifurcation
                    + Vector3::new(lateral(50.0), -22.0, -(0.9 * cia_len + 0.85 * eia_len))
                    + jitter(rng, 1.5),
                bifurcation
                    + Vector3::new(
                        lateral(52.0),
                        -27.0,
                        -(0.9 * cia_len + 0.85 * eia_len + cfa_len),
                    ),
            ]
        };
        let iliac_right_ctrl = iliac(-1.0);
        let iliac_left_ctrl = iliac(1.0);

        let aorta_radii = [
            scaled(rng, radius_scale, 14.2, 13.9),
            scaled(rng, radius_scale, 14.0, 12.2),
            scaled(rng, radius_scale, 12.0, 10.6),
            scaled(rng, radius_scale, 10.2, 8.8),
            scaled(rng, radius_scale, 5.0, 4.4),
            scaled(rng, radius_scale, 4.1, 3.8),
            scaled(rng, radius_scale, 3.8, 3.5),
        ];

        // Great vessels. Depth of the BCT origin below the outer curvature line, by arch type.
        let bct_radius = scaled(
            rng,
            radius_scale,
            if params.bovine { 6.6 } else { 6.0 },
            5.0,
        );
        let band = 2.0 * aorta_radii[1].0; // outer-to-inner curvature line distance, roughly
        let depth_target = match params.arch_type {
            ArchType::TypeI => rng.random_range(0.1..0.45) * bct_radius.0,
            ArchType::TypeII => bct_radius.0 + rng.random_range(0.35..0.6) * (band - bct_radius.0),
            ArchType::TypeIII => band + rng.random_range(6.0..10.0),
        };
        let arch_dense = arch_curve(arch_center, arch_u, arch_half_span, arch_height);
        let arch_pts = resample(&arch_dense, AORTA_SPACING_MM);
        let arch_cum = cumulative(&arch_pts);
        let arch_radius_at = |s: f64| {
            lerp(
                aorta_radii[1].0,
                aorta_radii[1].1,
                s / arch_cum[arch_cum.len() - 1],
            )
        };
        let outer_line = arch_pts
            .iter()
            .zip(&arch_cum)
            .map(|(p, &s)| p.z + arch_radius_at(s))
            .fold(f64::NEG_INFINITY, f64::max);
        let apex_s = arch_pts
            .iter()
            .zip(&arch_cum)
            .fold((f64::NEG_INFINITY, 0.0), |acc, (p, &s)| {
                if p.z > acc.0 { (p.z, s) } else { acc }
            })
            .1;
        // Walk from the apex down the ascending limb until the origin is deep enough.
        let mut bct_takeoff_mm = apex_s;
        let mut s = apex_s;
        while s > 4.0 {
            let (p, _) = point_and_tangent(&arch_pts, &arch_cum, s);
            let dir = bct_direction(&arch_pts, &arch_cum, arch_center, s);
            let origin_z = p.z + arch_radius_at(s) * dir.z;
            bct_takeoff_mm = s;
            if outer_line - origin_z >= depth_target {
                break;
            }
            s -= 0.25;
        }
        let lcca_takeoff_mm = bct_takeoff_mm + rng.random_range(12.0..20.0);
        let lsa_takeoff_mm = (lcca_takeoff_mm + rng.random_range(22.0..30.0))
            .min(arch_cum[arch_cum.len() - 1] - 6.0);

        let (bct_origin, _) = point_and_tangent(&arch_pts, &arch_cum, bct_takeoff_mm);
        let bct_len = rng.random_range(36.0..46.0);
        let bct_end = bct_origin
            + Vector3::new(-0.55, -0.12, 0.83).normalize() * bct_len
            + Vector3::new(0.0, 0.0, rng.random_range(-2.0..2.0));
        let rsa_radius = scaled(rng, radius_scale, 4.6, 3.8);
        let rsa_offsets = vec![
            Vector3::new(-14.0, 2.0, 9.0) + jitter(rng, 1.5),
            Vector3::new(-34.0, 6.0, 11.0) + jitter(rng, 2.0),
            Vector3::new(-58.0, 11.0, 1.0) + jitter(rng, 2.0),
        ];
        let lsa_radius = scaled(rng, radius_scale, 4.8, 4.0);
        let lsa_offsets = vec![
            Vector3::new(3.0, 2.0, 14.0) + jitter(rng, 1.5),
            Vector3::new(12.0, 4.0, 30.0) + jitter(rng, 2.0),
            Vector3::new(32.0, 6.0, 38.0) + jitter(rng, 2.0),
            Vector3::new(56.0, 8.0, 30.0) + jitter(rng, 2.0),
        ];

        // Carotid bifurcations at about the same height on both sides (C4).
        let arch_top = arch_center.z + arch_height;
        let bif_z = arch_top + rng.random_range(120.0..135.0);
        let right_bif = Point3::new(
            -rng.random_range(26.0..31.0),
            rng.random_range(-4.0..4.0),
            bif_z,
        );
        let left_bif = Point3::new(
            rng.random_range(26.0..31.0),
            rng.random_range(-4.0..4.0),
            bif_z + rng.random_range(-6.0..6.0),
        );
        let right = draw_carotid(rng, radius_scale, bct_end, right_bif, None);
        let (lcca_origin, lcca_dir) = if params.bovine {
            // LCCA from the BCT, leaning left (acute angle to the BCT's course).
            let bct_pts = resample(
                &catmull_rom(&bct_ctrl(
                    &arch_pts,
                    &arch_cum,
                    arch_center,
                    bct_takeoff_mm,
                    bct_end,
                )),
                BRANCH_SPACING_MM,
            );
            let bct_cum = cumulative(&bct_pts);
            // The LCCA leaves the trunk outside the aorta: 0-10 mm past the BCT's origin (where
            // its centerline leaves the arch lumen, `stats::classify_arch`'s definition). Near
            // 0 it is the common ostium of the BCT and the LCCA, further up the LCCA arising
            // from the trunk itself, "within 1 cm of its origin" (the two variants called
            // bovine: Layton et al., AJNR 2006). Until issue 19 the distance was counted from
            // the BCT's first centerline point, on the arch's centerline, so the LCCA started
            // inside the aortic lumen and ran 5-16 mm along it: an ostium on the arch wall
            // pointing back against a catheter coming round the arch, which neither variant
            // has.
            let exit = lumen_exit_arc(&bct_pts, &bct_cum, arch_radius_at(bct_takeoff_mm));
            let s = exit + rng.random_range(0.0..BOVINE_LCCA_MAX_MM);
            let (p, t) = point_and_tangent(&bct_pts, &bct_cum, s);
            let angle = rng.random_range(BOVINE_LCCA_ANGLE_DEG.0..BOVINE_LCCA_ANGLE_DEG.1);
            (p, bovine_lcca_direction(t, angle.to_radians()))
        } else {
            let (p, t) = point_and_tangent(&arch_pts, &arch_cum, lcca_takeoff_mm);
            let n = outward_normal(p, t, arch_center);
            (p, (n + t * rng.random_range(0.5..0.65)).normalize())
        };
        let left = draw_carotid(rng, radius_scale, lcca_origin, left_bif, Some(lcca_dir));

        Ok(Shape {
            seed: params.seed,
            bovine: params.bovine,
            right_target,
            left_target,
            ascending_ctrl,
            arch_center,
            arch_u,
            arch_half_span,
            arch_height,
            lower_aorta_ctrl,
            diaphragm_index: 3,
            iliac_right_ctrl,
            iliac_left_ctrl,
            iliac_cuts: (2, 4),
            aorta_radii,
            bct_takeoff_mm,
            bct_end,
            bct_radius,
            rsa_offsets,
            rsa_radius,
            lcca_takeoff_mm,
            lsa_takeoff_mm,
            lsa_offsets,
            lsa_radius,
            right,
            left,
        })
    }

    /// Builds all branches with tortuosity amplitude scales `k_right`, `k_left` (mm of ICA
    /// displacement at the window's peak).
    fn build(&self, k_right: f64, k_left: f64) -> Vec<Branch> {
        let mut out: Vec<Branch> = Vec::with_capacity(19);
        let r = &self.aorta_radii;
        // Aorta.
        let ascending = make_branch(
            names::ASCENDING_AORTA,
            None,
            &catmull_rom(&self.ascending_ctrl),
            AORTA_SPACING_MM,
            r[0],
        );
        let arch_dense = arch_curve(
            self.arch_center,
            self.arch_u,
            self.arch_half_span,
            self.arch_height,
        );
        let arch = make_branch(
            names::AORTIC_ARCH,
            Some(&ascending),
            &arch_dense,
            AORTA_SPACING_MM,
            r[1],
        );
        let lower = catmull_rom_indexed(&self.lower_aorta_ctrl);
        let (desc_dense, abd_dense) = split_at_ctrl(&lower, self.diaphragm_index);
        let desc = make_branch(
            names::DESCENDING_AORTA,
            Some(&arch),
            &desc_dense,
            AORTA_SPACING_MM,
            r[2],
        );
        let abd = make_branch(
            names::ABDOMINAL_AORTA,
            Some(&desc),
            &abd_dense,
            AORTA_SPACING_MM,
            r[3],
        );
        // Iliacs: common iliac, external iliac, common femoral per side.
        let mut iliac_branches = Vec::new();
        for (ctrl, cia, eia, cfa) in [
            (
                &self.iliac_right_ctrl,
                names::RIGHT_COMMON_ILIAC,
                names::RIGHT_EXTERNAL_ILIAC,
                names::RIGHT_COMMON_FEMORAL,
            ),
            (
                &self.iliac_left_ctrl,
                names::LEFT_COMMON_ILIAC,
                names::LEFT_EXTERNAL_ILIAC,
                names::LEFT_COMMON_FEMORAL,
            ),
        ] {
            let dense = catmull_rom_indexed(ctrl);
            let (cia_dense, rest) = split_at_ctrl(&dense, self.iliac_cuts.0);
            let rest = Indexed {
                points: rest,
                spp: dense.spp,
                offset: self.iliac_cuts.0,
            };
            let (eia_dense, cfa_dense) = split_at_ctrl(&rest, self.iliac_cuts.1);
            let b_cia = make_branch(cia, Some(&abd), &cia_dense, BRANCH_SPACING_MM, r[4]);
            let b_eia = make_branch(eia, Some(&b_cia), &eia_dense, BRANCH_SPACING_MM, r[5]);
            let b_cfa = make_branch(cfa, Some(&b_eia), &cfa_dense, BRANCH_SPACING_MM, r[6]);
            iliac_branches.push([b_cia, b_eia, b_cfa]);
        }
        // Great vessels.
        let arch_cum = cumulative(&arch.points_mm);
        let bct_dense = catmull_rom(&bct_ctrl(
            &arch.points_mm,
            &arch_cum,
            self.arch_center,
            self.bct_takeoff_mm,
            self.bct_end,
        ));
        let bct = make_child_at(
            names::BCT,
            &arch,
            self.bct_takeoff_mm,
            &bct_dense,
            self.bct_radius,
        );
        let rsa_ctrl: Vec<_> = std::iter::once(self.bct_end)
            .chain(self.rsa_offsets.iter().map(|o| self.bct_end + o))
            .collect();
        let rsa = make_branch(
            names::RSA,
            Some(&bct),
            &catmull_rom(&rsa_ctrl),
            BRANCH_SPACING_MM,
            self.rsa_radius,
        );
        let (rcca, rica, reca) = self.carotid_branches(
            &self.right,
            &bct,
            None,
            k_right,
            [names::RCCA, names::RICA, names::RECA],
        );
        let lcca_parent = if self.bovine { &bct } else { &arch };
        let lcca_takeoff = if self.bovine {
            // Recover the take-off arc length on the BCT from the control point.
            nearest_arc(&bct.points_mm, &self.left.cca_ctrl[0])
        } else {
            self.lcca_takeoff_mm
        };
        let (lcca, lica, leca) = self.carotid_branches(
            &self.left,
            lcca_parent,
            Some(lcca_takeoff),
            k_left,
            [names::LCCA, names::LICA, names::LECA],
        );
        let (lsa_origin, _) = point_and_tangent(&arch.points_mm, &arch_cum, self.lsa_takeoff_mm);
        let lsa_ctrl: Vec<_> = std::iter::once(lsa_origin)
            .chain(self.lsa_offsets.iter().map(|o| lsa_origin + o))
            .collect();
        let lsa = make_child_at(
            names::LSA,
            &arch,
            self.lsa_takeoff_mm,
            &catmull_rom(&lsa_ctrl),
            self.lsa_radius,
        );

        out.push(ascending);
        out.push(arch);
        out.push(desc);
        out.push(abd);
        for group in iliac_branches {
            out.extend(group);
        }
        out.push(bct);
        out.push(rsa);
        out.push(rcca);
        out.push(rica);
        out.push(reca);
        out.push(lcca);
        out.push(lica);
        out.push(leca);
        out.push(lsa);
        out
    }

    /// CCA, ICA and ECA of one side; the CCA takes off at `takeoff` on `parent` (its end if `None`).
    fn carotid_branches(
        &self,
        side: &Carotid,
        parent: &Branch,
        takeoff: Option<f64>,
        k: f64,
        names: [&str; 3],
    ) -> (Branch, Branch, Branch) {
        let mut ctrl = side.cca_ctrl.clone();
        let parent_cum = cumulative(&parent.points_mm);
        let takeoff = takeoff.unwrap_or(parent_cum[parent_cum.len() - 1]);
        let (start, _) = point_and_tangent(&parent.points_mm, &parent_cum, takeoff);
        ctrl[0] = start;
        let base = catmull_rom(&ctrl);
        let cca_dense = coil(&base, k * side.cca_share, side.cca_coil);
        let cca = make_child_at(names[0], parent, takeoff, &cca_dense, side.cca_radius);
        let bif = *cca.points_mm.last().unwrap_or(&start);
        let ica_ctrl = vec![
            bif,
            bif + (side.ica_end - bif) * 0.35 + side.ica_mid,
            bif + (side.ica_end - bif) * 0.7 + side.ica_mid * 0.5,
            side.ica_end,
        ];
        let ica_dense = coil(&catmull_rom(&ica_ctrl), k, side.ica_coil);
        let ica = make_branch(
            names[1],
            Some(&cca),
            &ica_dense,
            BRANCH_SPACING_MM,
            side.ica_radius,
        );
        let eca_ctrl: Vec<_> = std::iter::once(bif)
            .chain(side.eca_ctrl_offsets.iter().map(|o| bif + o))
            .collect();
        let eca = make_branch(
            names[2],
            Some(&cca),
            &catmull_rom(&eca_ctrl),
            BRANCH_SPACING_MM,
            side.eca_radius,
        );
        (cca, ica, eca)
    }
}

fn draw_carotid(
    rng: &mut ChaCha8Rng,
    radius_scale: f64,
    start: Point3<f64>,
    bif: Point3<f64>,
    first_dir: Option<Vector3<f64>>,
) -> Carotid {
    let mut ctrl = vec![start];
    if let Some(dir) = first_dir {
        // Leave the arch along `dir` (clear of its lumen), then bend up towards the neck.
        let r_arch = 14.0;
        let p1 = start + dir * (r_arch + 4.0);
        let p2 = p1 + (dir + Vector3::new(0.0, 0.0, 1.5)).normalize() * 22.0;
        ctrl.push(p1);
        ctrl.push(p2);
    }
    let last = *ctrl.last().unwrap_or(&start);
    ctrl.push(last + (bif - last) * 0.5 + jitter(rng, 2.0));
    ctrl.push(bif);
    let ica_len = rng.random_range(72.0..84.0);
    let ica_end = bif + Vector3::new(-bif.x.signum() * 4.0, 9.0, ica_len) + jitter(rng, 2.0);
    let ica_mid = Vector3::new(rng.random_range(-2.0..2.0), 6.0, 0.0);
    let eca_len = rng.random_range(45.0..58.0);
    let eca_ctrl_offsets = vec![
        Vector3::new(-bif.x.signum() * 3.0, -6.0, 0.3 * eca_len),
        Vector3::new(-bif.x.signum() * 5.0, -9.0, 0.65 * eca_len) + jitter(rng, 1.5),
        Vector3::new(-bif.x.signum() * 4.0, -10.0, eca_len),
    ];
    Carotid {
        cca_ctrl: ctrl,
        ica_end,
        ica_mid,
        eca_ctrl_offsets,
        cca_radius: scaled(rng, radius_scale, 3.8, 3.4),
        ica_radius: scaled(rng, radius_scale, 2.55, 2.35),
        eca_radius: scaled(rng, radius_scale, 2.15, 1.8),
        cca_coil: Coil::draw(rng, (50.0, 70.0)),
        ica_coil: Coil::draw(rng, (30.0, 42.0)),
        cca_share: rng.random_range(0.3..0.5),
    }
}

/// Largest distance of a bovine LCCA's take-off from the BCT's origin (where the BCT leaves the
/// arch lumen), mm: "within 1 cm" (Radiopaedia, "bovine arch"; Layton et al., AJNR 27:1541, 2006).
pub const BOVINE_LCCA_MAX_MM: f64 = 10.0;

/// Range of the angle between the BCT's course and a bovine LCCA's first direction, degrees.
const BOVINE_LCCA_ANGLE_DEG: (f64, f64) = (40.0, 60.0);

/// Arc length at which a branch's centerline leaves the lumen of radius `parent_radius` around
/// its first point (linearly interpolated; the branch's length if it never does).
fn lumen_exit_arc(points: &[Point3<f64>], cum: &[f64], parent_radius: f64) -> f64 {
    let start = points[0];
    for i in 1..points.len() {
        let (d0, d1) = ((points[i - 1] - start).norm(), (points[i] - start).norm());
        if d1 >= parent_radius {
            let f = if d1 > d0 {
                ((parent_radius - d0) / (d1 - d0)).clamp(0.0, 1.0)
            } else {
                1.0
            };
            return cum[i - 1] + (cum[i] - cum[i - 1]) * f;
        }
    }
    cum[cum.len() - 1]
}

/// First direction of a bovine LCCA: the BCT's tangent `t` turned by `angle` towards the
/// patient's left and up, so the LCCA climbs away from the arch (below it, for a Type III
/// arch's low trunk) before crossing to the left side of the neck.
fn bovine_lcca_direction(t: Vector3<f64>, angle: f64) -> Vector3<f64> {
    let left_up = Vector3::new(1.0, 0.0, 1.0).normalize();
    let across = (left_up - t * left_up.dot(&t)).normalize();
    (t * angle.cos() + across * angle.sin()).normalize()
}

/// Outward unit normal of the arch at a point with tangent `t`: away from the arch centre,
/// perpendicular to the tangent.
fn outward_normal(p: Point3<f64>, t: Vector3<f64>, center: Point3<f64>) -> Vector3<f64> {
    let d = p - center;
    (d - t * d.dot(&t)).normalize()
}

/// Initial direction of the BCT at arc length `s` of the arch: outward, leaning to the right
/// (against the flow), so its take-off angle is obtuse.
fn bct_direction(arch: &[Point3<f64>], cum: &[f64], center: Point3<f64>, s: f64) -> Vector3<f64> {
    let (p, t) = point_and_tangent(arch, cum, s);
    let n = outward_normal(p, t, center);
    (n - t * 0.3 + Vector3::new(-0.2, 0.0, 0.0)).normalize()
}

fn bct_ctrl(
    arch: &[Point3<f64>],
    cum: &[f64],
    center: Point3<f64>,
    s: f64,
    end: Point3<f64>,
) -> Vec<Point3<f64>> {
    let (p, _) = point_and_tangent(arch, cum, s);
    let dir = bct_direction(arch, cum, center, s);
    // Leave the arch along `dir` for about one arch radius, then turn gradually (along the
    // bisector of the initial and final directions) so the bend radius stays well above the
    // BCT's own radius even when a Type II/III take-off points sideways.
    let p1 = p + dir * 14.0;
    let to_end = end - p1;
    let bisector = (dir + to_end.normalize()).normalize();
    let p2 = p1 + bisector * (0.45 * to_end.norm());
    vec![p, p1, p2, end]
}

/// Dense samples of the arch half-ellipse from the ascending top (phi = -90 deg) over the apex to
/// the descending top (+90 deg).
fn arch_curve(
    center: Point3<f64>,
    u: Vector3<f64>,
    half_span: f64,
    height: f64,
) -> Vec<Point3<f64>> {
    (0..=360)
        .map(|i| {
            let phi = (-90.0 + 0.5 * i as f64).to_radians();
            center + u * (half_span * phi.sin()) + Vector3::z() * (height * phi.cos())
        })
        .collect()
}

/// Displaces a curve by a windowed elliptical helix of peak amplitude `amplitude_mm`.
fn coil(curve: &[Point3<f64>], amplitude_mm: f64, c: Coil) -> Vec<Point3<f64>> {
    if amplitude_mm <= 0.0 {
        return curve.to_vec();
    }
    let cum = cumulative(curve);
    let length = cum[cum.len() - 1];
    let reference = Vector3::new(c.azimuth.cos(), c.azimuth.sin(), 0.0);
    let n = curve.len();
    (0..n)
        .map(|i| {
            let prev = curve[i.saturating_sub(1)];
            let next = curve[(i + 1).min(n - 1)];
            let t = (next - prev).normalize();
            let e1 = (reference - t * reference.dot(&t)).normalize();
            let e2 = t.cross(&e1);
            let s = cum[i];
            let w = (std::f64::consts::PI * s / length).sin().powi(2);
            let theta = std::f64::consts::TAU * s / c.wavelength_mm + c.phase;
            curve[i] + (e1 * theta.cos() + e2 * (c.ellipticity * theta.sin())) * (amplitude_mm * w)
        })
        .collect()
}

/// A dense curve plus where its control points are (`spp` samples per segment, control point
/// `i` at index `(i - offset) * spp`).
struct Indexed {
    points: Vec<Point3<f64>>,
    spp: usize,
    offset: usize,
}

fn catmull_rom_indexed(ctrl: &[Point3<f64>]) -> Indexed {
    Indexed {
        points: catmull_rom(ctrl),
        spp: SAMPLES_PER_SEGMENT,
        offset: 0,
    }
}

/// Splits a dense curve at control point `ctrl_index`; the point is in both halves.
fn split_at_ctrl(dense: &Indexed, ctrl_index: usize) -> (Vec<Point3<f64>>, Vec<Point3<f64>>) {
    let at = (ctrl_index - dense.offset) * dense.spp;
    (dense.points[..=at].to_vec(), dense.points[at..].to_vec())
}

const SAMPLES_PER_SEGMENT: usize = 32;

/// Centripetal Catmull-Rom spline through `ctrl` (Barry-Goldman evaluation), with mirrored
/// end points, sampled `SAMPLES_PER_SEGMENT` times per segment. Passes exactly through every
/// control point; centripetal parametrisation never forms cusps or self-intersections inside a
/// segment.
fn catmull_rom(ctrl: &[Point3<f64>]) -> Vec<Point3<f64>> {
    let n = ctrl.len();
    if n < 2 {
        return ctrl.to_vec();
    }
    let get = |i: isize| -> Point3<f64> {
        if i < 0 {
            ctrl[0] + (ctrl[0] - ctrl[1])
        } else if i as usize >= n {
            ctrl[n - 1] + (ctrl[n - 1] - ctrl[n - 2])
        } else {
            ctrl[i as usize]
        }
    };
    let mut out = Vec::with_capacity((n - 1) * SAMPLES_PER_SEGMENT + 1);
    for seg in 0..n - 1 {
        let i = seg as isize;
        let (p0, p1, p2, p3) = (get(i - 1), get(i), get(i + 1), get(i + 2));
        let knot = |a: &Point3<f64>, b: &Point3<f64>| (b - a).norm().sqrt().max(1e-9);
        let t0 = 0.0;
        let t1 = t0 + knot(&p0, &p1);
        let t2 = t1 + knot(&p1, &p2);
        let t3 = t2 + knot(&p2, &p3);
        for k in 0..SAMPLES_PER_SEGMENT {
            let t = t1 + (t2 - t1) * (k as f64 / SAMPLES_PER_SEGMENT as f64);
            let a1 = p0.coords * ((t1 - t) / (t1 - t0)) + p1.coords * ((t - t0) / (t1 - t0));
            let a2 = p1.coords * ((t2 - t) / (t2 - t1)) + p2.coords * ((t - t1) / (t2 - t1));
            let a3 = p2.coords * ((t3 - t) / (t3 - t2)) + p3.coords * ((t - t2) / (t3 - t2));
            let b1 = a1 * ((t2 - t) / (t2 - t0)) + a2 * ((t - t0) / (t2 - t0));
            let b2 = a2 * ((t3 - t) / (t3 - t1)) + a3 * ((t - t1) / (t3 - t1));
            let c = b1 * ((t2 - t) / (t2 - t1)) + b2 * ((t - t1) / (t2 - t1));
            out.push(Point3::from(c));
        }
    }
    out.push(ctrl[n - 1]);
    out
}

/// Resamples a dense polyline at uniform arc-length spacing of at most `spacing_mm`, keeping both
/// end points.
pub(crate) fn resample(dense: &[Point3<f64>], spacing_mm: f64) -> Vec<Point3<f64>> {
    let cum = cumulative(dense);
    let length = cum[cum.len() - 1];
    let segments = ((length / spacing_mm).ceil() as usize).max(1);
    let mut out = Vec::with_capacity(segments + 1);
    let mut j = 0;
    for i in 0..=segments {
        let s = length * (i as f64 / segments as f64);
        while j + 2 < cum.len() && cum[j + 1] < s {
            j += 1;
        }
        let ds = cum[j + 1] - cum[j];
        let f = if ds > 0.0 {
            ((s - cum[j]) / ds).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push(dense[j] + (dense[j + 1] - dense[j]) * f);
    }
    out[0] = dense[0];
    out[segments] = dense[dense.len() - 1];
    out
}

/// Cumulative arc length at each point (mm), starting at 0.
pub(crate) fn cumulative(points: &[Point3<f64>]) -> Vec<f64> {
    let mut out = Vec::with_capacity(points.len());
    let mut s = 0.0;
    out.push(0.0);
    for w in points.windows(2) {
        s += (w[1] - w[0]).norm();
        out.push(s);
    }
    out
}

/// Length of a polyline, mm.
pub(crate) fn polyline_length(points: &[Point3<f64>]) -> f64 {
    points.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// Point and unit tangent (towards increasing arc length) at arc length `s` (clamped).
pub(crate) fn point_and_tangent(
    points: &[Point3<f64>],
    cum: &[f64],
    s: f64,
) -> (Point3<f64>, Vector3<f64>) {
    let n = points.len();
    let s = s.clamp(0.0, cum[n - 1]);
    let mut j = 0;
    while j + 2 < n && cum[j + 1] < s {
        j += 1;
    }
    let ds = cum[j + 1] - cum[j];
    let f = if ds > 0.0 {
        ((s - cum[j]) / ds).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let seg = points[j + 1] - points[j];
    (points[j] + seg * f, seg.normalize())
}

/// Arc length of the polyline point nearest to `p` (vertex or segment interior).
fn nearest_arc(points: &[Point3<f64>], p: &Point3<f64>) -> f64 {
    let cum = cumulative(points);
    let mut best = (f64::INFINITY, 0.0);
    for (j, w) in points.windows(2).enumerate() {
        let ab = w[1] - w[0];
        let t = ((p - w[0]).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
        let d = (w[0] + ab * t - p).norm();
        if d < best.0 {
            best = (d, cum[j] + t * ab.norm());
        }
    }
    best.1
}

fn lerp(a: f64, b: f64, f: f64) -> f64 {
    a + (b - a) * f.clamp(0.0, 1.0)
}

/// Rounds to 1 um; `+ 0.0` turns `-0.0` into `0.0` so files never show `-0.0`.
pub(crate) fn round_um(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0 + 0.0
}

/// Resamples, rounds and tapers one branch that starts at its parent's last point.
fn make_branch(
    name: &str,
    parent: Option<&Branch>,
    dense: &[Point3<f64>],
    spacing_mm: f64,
    radius: (f64, f64),
) -> Branch {
    let takeoff = parent.map(|p| polyline_length(&p.points_mm)).unwrap_or(0.0);
    finish_branch(name, parent, takeoff, dense, spacing_mm, radius)
}

/// Like [`make_branch`] for a branch taking off at arc length `takeoff` of `parent`.
fn make_child_at(
    name: &str,
    parent: &Branch,
    takeoff: f64,
    dense: &[Point3<f64>],
    radius: (f64, f64),
) -> Branch {
    finish_branch(
        name,
        Some(parent),
        takeoff,
        dense,
        BRANCH_SPACING_MM,
        radius,
    )
}

fn finish_branch(
    name: &str,
    parent: Option<&Branch>,
    takeoff: f64,
    dense: &[Point3<f64>],
    spacing_mm: f64,
    radius: (f64, f64),
) -> Branch {
    let mut points: Vec<Point3<f64>> = resample(dense, spacing_mm)
        .into_iter()
        .map(|p| Point3::new(round_um(p.x), round_um(p.y), round_um(p.z)))
        .collect();
    // Rounded down so an end take-off never exceeds the parent length by a rounding step.
    let takeoff = ((takeoff * 1000.0).floor() / 1000.0).max(0.0) + 0.0;
    if let Some(parent) = parent {
        // The first point is exactly the parent's centerline point at the take-off.
        let cum = cumulative(&parent.points_mm);
        let (p, _) = point_and_tangent(&parent.points_mm, &cum, takeoff);
        points[0] = Point3::new(round_um(p.x), round_um(p.y), round_um(p.z));
    }
    let cum = cumulative(&points);
    let length = cum[cum.len() - 1];
    let radii_mm = cum
        .iter()
        .map(|&s| round_um(lerp(radius.0, radius.1, s / length)))
        .collect();
    Branch {
        name: name.to_string(),
        parent: parent.map(|p| p.name.clone()),
        takeoff_mm: takeoff,
        points_mm: points,
        radii_mm,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Largest clearance of `p` in the tapered tubes of one branch (> 0 inside).
    fn branch_clearance(b: &Branch, p: &Point3<f64>) -> f64 {
        let mut best = f64::NEG_INFINITY;
        for (i, w) in b.points_mm.windows(2).enumerate() {
            let ab = w[1] - w[0];
            let t = ((p - w[0]).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
            let r = lerp(b.radii_mm[i], b.radii_mm[i + 1], t);
            best = best.max(r - (w[0] + ab * t - p).norm());
        }
        best
    }

    /// Every bovine LCCA leaves the BCT outside the aortic lumen (at most on its wall, the common
    /// ostium), and past the BCT's own lumen its tube stays clear of the aorta's: the anatomy of
    /// both bovine variants. Before issue 19 the take-off lay 1-6 mm inside the arch's lumen on
    /// every one of 12 anatomies measured, and the LCCA's tube first cleared the aorta 11-22 mm
    /// along it.
    #[test]
    fn bovine_lcca_leaves_the_trunk_outside_the_aorta() {
        for arch in [ArchType::TypeI, ArchType::TypeII, ArchType::TypeIII] {
            for seed in 1001..1013 {
                let params = GeneratorParams {
                    arch_type: arch,
                    bovine: true,
                    ..GeneratorParams::new("t", seed)
                };
                let tree = generate(&params).unwrap();
                let by = |n: &str| &tree.branches()[tree.branch_id(n).unwrap()];
                let aorta = [
                    by(names::ASCENDING_AORTA),
                    by(names::AORTIC_ARCH),
                    by(names::DESCENDING_AORTA),
                ];
                let aorta_clearance = |p: &Point3<f64>| {
                    aorta
                        .iter()
                        .map(|b| branch_clearance(b, p))
                        .fold(f64::NEG_INFINITY, f64::max)
                };
                let (bct, lcca) = (by(names::BCT), by(names::LCCA));
                assert_eq!(lcca.parent.as_deref(), Some(names::BCT));
                let origin = aorta_clearance(&lcca.points_mm[0]);
                assert!(
                    origin <= 0.0,
                    "{arch:?} seed {seed}: LCCA take-off {origin:.2} mm inside the aorta"
                );
                for (i, (p, r)) in lcca.points_mm.iter().zip(&lcca.radii_mm).enumerate() {
                    if branch_clearance(bct, p) < 0.0 {
                        let overlap = aorta_clearance(p) + r;
                        assert!(
                            overlap < 0.0,
                            "{arch:?} seed {seed}: LCCA point {i} reaches {overlap:.2} mm into the aorta"
                        );
                    }
                }
                // Within 10 mm of the BCT's origin (where its centerline leaves the arch).
                let bct_cum = cumulative(&bct.points_mm);
                let arch = by(names::AORTIC_ARCH);
                let arch_cum = cumulative(&arch.points_mm);
                let j = arch_cum
                    .partition_point(|&s| s < bct.takeoff_mm)
                    .min(arch.radii_mm.len() - 1);
                let exit = lumen_exit_arc(&bct.points_mm, &bct_cum, arch.radii_mm[j]);
                let d = lcca.takeoff_mm - exit;
                assert!(
                    (-0.5..=BOVINE_LCCA_MAX_MM + 0.5).contains(&d),
                    "{arch:?} seed {seed}: LCCA {d:.1} mm past the BCT origin"
                );
            }
        }
    }
}
