//! Every random draw of one anatomy (control points, radii, take-offs, coil shapes), made once
//! in a fixed order from the one seeded `ChaCha8Rng`.

use nalgebra::{Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::arch::{
    BOVINE_LCCA_ANGLE_DEG, BOVINE_LCCA_MAX_MM, arch_curve, bct_ctrl, bct_direction,
    bovine_lcca_direction, lumen_exit_arc, outward_normal,
};
use super::curve::{catmull_rom, cumulative, lerp, point_and_tangent, resample};
use super::tortuosity::Coil;
use super::{
    AORTA_SPACING_MM, BRANCH_SPACING_MM, GeneratorError, GeneratorParams, STUDY_LEFT_TORTUOSITY,
    STUDY_RIGHT_TORTUOSITY,
};
use crate::model::ArchType;

/// One side's carotid geometry (before the tortuosity displacement).
#[derive(Debug, Clone)]
pub(super) struct Carotid {
    pub(super) cca_ctrl: Vec<Point3<f64>>,
    pub(super) ica_end: Point3<f64>,
    pub(super) ica_mid: Vector3<f64>,
    pub(super) eca_ctrl_offsets: Vec<Vector3<f64>>,
    pub(super) cca_radius: (f64, f64),
    pub(super) ica_radius: (f64, f64),
    pub(super) eca_radius: (f64, f64),
    pub(super) cca_coil: Coil,
    pub(super) ica_coil: Coil,
    /// Share of the amplitude the CCA gets (the ICA gets 1).
    pub(super) cca_share: f64,
}

/// Every random draw of one anatomy, made once, in a fixed order.
#[derive(Debug, Clone)]
pub(super) struct Shape {
    pub(super) seed: u64,
    pub(super) bovine: bool,
    pub(super) right_target: f64,
    pub(super) left_target: f64,
    pub(super) ascending_ctrl: Vec<Point3<f64>>,
    pub(super) arch_center: Point3<f64>,
    pub(super) arch_u: Vector3<f64>,
    pub(super) arch_half_span: f64,
    pub(super) arch_height: f64,
    pub(super) lower_aorta_ctrl: Vec<Point3<f64>>,
    /// Index of the diaphragm control point in `lower_aorta_ctrl` (descending / abdominal cut).
    pub(super) diaphragm_index: usize,
    pub(super) iliac_right_ctrl: Vec<Point3<f64>>,
    pub(super) iliac_left_ctrl: Vec<Point3<f64>>,
    /// Indices of the CIA/EIA and EIA/CFA cuts in the iliac control lists.
    pub(super) iliac_cuts: (usize, usize),
    /// Radii (start, end) of: ascending, arch, descending, abdominal, CIA, EIA, CFA.
    pub(super) aorta_radii: [(f64, f64); 7],
    pub(super) bct_takeoff_mm: f64,
    pub(super) bct_end: Point3<f64>,
    pub(super) bct_radius: (f64, f64),
    pub(super) rsa_offsets: Vec<Vector3<f64>>,
    pub(super) rsa_radius: (f64, f64),
    pub(super) lcca_takeoff_mm: f64,
    pub(super) lsa_takeoff_mm: f64,
    pub(super) lsa_offsets: Vec<Vector3<f64>>,
    pub(super) lsa_radius: (f64, f64),
    pub(super) right: Carotid,
    pub(super) left: Carotid,
}

pub(super) fn jitter(rng: &mut ChaCha8Rng, mm: f64) -> Vector3<f64> {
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
pub(super) fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

pub(super) fn scaled(rng: &mut ChaCha8Rng, scale: f64, start: f64, end: f64) -> (f64, f64) {
    let f = scale * rng.random_range(0.97..1.03);
    (start * f, end * f)
}

impl Shape {
    pub(super) fn draw(params: &GeneratorParams) -> Result<Shape, GeneratorError> {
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
}

pub(super) fn draw_carotid(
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
