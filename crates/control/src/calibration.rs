//! Tracker frame -> C-arm image plane: a planar homography fitted to fiducial correspondences.
//!
//! The tracker publishes points in its own 2-D frame (a camera image: origin at the top-left
//! corner, x to the right, y downwards, in the tracker's units). The agents were trained on the
//! simulator's fluoroscopy projection (origin at the isocentre, u to the right, v upwards, mm).
//! A camera looking at a flat phantom, or a fluoroscope whose detector is not the simulated
//! one, relates the two frames by a projective map of the plane, so a homography is the model:
//! it covers the y flip, the offset, scale, rotation, shear and perspective of a tilted camera.
//!
//! The fit is the normalised direct linear transform (Hartley & Zisserman, *Multiple View
//! Geometry*, algorithm 4.2): both point sets are moved to their centroid and scaled to a mean
//! distance of sqrt(2) before the SVD, which keeps the 9 x 9 problem well conditioned when
//! tracker coordinates are in the hundreds and image coordinates in the tens. The file format is
//! specified in `crates/control/README.md` ("Calibration file").

use std::path::Path;

use nalgebra::{DMatrix, Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// Format tag written into, and required in, every calibration file.
pub const CALIBRATION_FORMAT: &str = "hmmarl-calibration-1";

/// One fiducial seen by the tracker at `tracker` and known to lie at `image_mm` in the image plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correspondence {
    /// Position in the tracker's frame (top-left origin, y down).
    pub tracker: [f64; 2],
    /// Position in the C-arm image plane, mm (isocentre origin, v up).
    pub image_mm: [f64; 2],
}

/// Why a calibration could not be fitted, read or used.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// Fewer than four correspondences: a homography has eight degrees of freedom.
    #[error("{0} correspondences given, a homography needs at least 4")]
    TooFew(usize),
    /// A coordinate is NaN or infinite.
    #[error("correspondence {index}: coordinate is not finite ({value})")]
    NotFinite {
        /// 0-based index of the correspondence.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// The points do not determine one homography (three or more collinear among four, repeated
    /// points, ...).
    #[error(
        "the correspondences do not determine a homography (collinear or repeated points: singular value ratio {ratio:.2e})"
    )]
    Degenerate {
        /// Second-smallest over largest singular value of the normalised DLT matrix.
        ratio: f64,
    },
    /// The homography maps a point to infinity (it lies on the vanishing line).
    #[error("point ({0}, {1}) maps to infinity under the calibration")]
    AtInfinity(f64, f64),
    /// A calibration file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A calibration file is not valid TOML of the documented format.
    #[error("{path}: {message}")]
    Format {
        /// The file (or `<string>`).
        path: String,
        /// What is wrong, naming the field.
        message: String,
    },
    /// A correspondence CSV line is malformed.
    #[error("{path}:{line}: {message}")]
    Csv {
        /// The file (or `<string>`).
        path: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

/// How well a fitted homography reproduces its correspondences, in image-plane mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitReport {
    /// Number of correspondences fitted.
    pub correspondences: usize,
    /// Root-mean-square distance between mapped tracker points and their image points, mm.
    pub rms_mm: f64,
    /// Largest such distance, mm.
    pub max_mm: f64,
}

/// The calibration: tracker frame -> image-plane mm.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// Row-major homography, normalised so that `h[2][2] = 1` when possible.
    h: Matrix3<f64>,
    h_inv: Matrix3<f64>,
    /// The fit that produced it, when known.
    pub fit: Option<FitReport>,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CalibrationFile {
    format: String,
    homography: [[f64; 3]; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    fit: Option<FitReport>,
}

impl Calibration {
    /// The identity map (tracker frame = image plane), for simulated trackers that publish the
    /// simulator's own projection.
    pub fn identity() -> Self {
        Self::from_matrix(Matrix3::identity()).expect("identity is invertible")
    }

    /// A calibration from a homography matrix (row-major); fails when it is singular or not finite.
    pub fn from_matrix(h: Matrix3<f64>) -> Result<Self, CalibrationError> {
        if h.iter().any(|v| !v.is_finite()) {
            return Err(CalibrationError::Format {
                path: "<matrix>".into(),
                message: "homography has a non-finite entry".into(),
            });
        }
        let scale = h.abs().max();
        let h = if h[(2, 2)].abs() > 1e-12 * scale {
            h / h[(2, 2)]
        } else {
            h / scale
        };
        let h_inv = h.try_inverse().filter(|m| m.iter().all(|v| v.is_finite()));
        let Some(h_inv) = h_inv.filter(|_| h.determinant().abs() > 1e-12 * h.abs().max().powi(3))
        else {
            return Err(CalibrationError::Format {
                path: "<matrix>".into(),
                message: "homography is singular (determinant ~ 0)".into(),
            });
        };
        Ok(Self {
            h,
            h_inv,
            fit: None,
        })
    }

    /// Fits the homography to `points` (>= 4) by the normalised DLT and reports the residuals.
    pub fn fit(points: &[Correspondence]) -> Result<Self, CalibrationError> {
        if points.len() < 4 {
            return Err(CalibrationError::TooFew(points.len()));
        }
        for (index, p) in points.iter().enumerate() {
            for value in p.tracker.iter().chain(&p.image_mm) {
                if !value.is_finite() {
                    return Err(CalibrationError::NotFinite {
                        index,
                        value: *value,
                    });
                }
            }
        }
        let t_src = normaliser(points.iter().map(|p| p.tracker))?;
        let t_dst = normaliser(points.iter().map(|p| p.image_mm))?;
        // Two rows per correspondence; padded with zero rows to at least 9 so the SVD yields the
        // full right singular basis (the null vector is the 9th).
        let rows = (2 * points.len()).max(9);
        let mut a = DMatrix::<f64>::zeros(rows, 9);
        for (i, p) in points.iter().enumerate() {
            let s = t_src * Vector3::new(p.tracker[0], p.tracker[1], 1.0);
            let d = t_dst * Vector3::new(p.image_mm[0], p.image_mm[1], 1.0);
            let (u, v) = (s.x, s.y);
            let (x, y) = (d.x, d.y);
            let r = 2 * i;
            a.row_mut(r)
                .copy_from_slice(&[-u, -v, -1.0, 0.0, 0.0, 0.0, x * u, x * v, x]);
            a.row_mut(r + 1)
                .copy_from_slice(&[0.0, 0.0, 0.0, -u, -v, -1.0, y * u, y * v, y]);
        }
        if a.iter().any(|v| !v.is_finite()) {
            return Err(CalibrationError::Degenerate { ratio: 0.0 });
        }
        // Bounded: nalgebra's plain `svd` iterates until convergence, which extreme (but
        // finite) inputs may never reach.
        let svd = a
            .try_svd(false, true, f64::EPSILON, 10_000)
            .ok_or(CalibrationError::Degenerate { ratio: f64::NAN })?;
        let v_t = svd.v_t.expect("requested V^T");
        let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
        order.sort_by(|&i, &j| svd.singular_values[i].total_cmp(&svd.singular_values[j]));
        let largest = svd.singular_values[order[order.len() - 1]];
        let ratio = svd.singular_values[order[1]] / largest;
        // A unique solution has exactly one (near-)zero singular value.
        if ratio.is_nan() || ratio <= 1e-9 {
            return Err(CalibrationError::Degenerate { ratio });
        }
        let h_vec: Vec<f64> = v_t.row(order[0]).iter().copied().collect();
        let hn = Matrix3::from_row_slice(&h_vec);
        let t_dst_inv = t_dst
            .try_inverse()
            .ok_or(CalibrationError::Degenerate { ratio: 0.0 })?;
        let h = t_dst_inv * hn * t_src;
        let mut cal = Self::from_matrix(h).map_err(|_| CalibrationError::Degenerate { ratio })?;
        let mut sum = 0.0;
        let mut max: f64 = 0.0;
        for p in points {
            let m = cal.to_image(p.tracker)?;
            let e = ((m[0] - p.image_mm[0]).powi(2) + (m[1] - p.image_mm[1]).powi(2)).sqrt();
            sum += e * e;
            max = max.max(e);
        }
        cal.fit = Some(FitReport {
            correspondences: points.len(),
            rms_mm: (sum / points.len() as f64).sqrt(),
            max_mm: max,
        });
        Ok(cal)
    }

    /// The homography, row-major, `h[2][2] = 1` unless that entry is ~0.
    pub fn matrix(&self) -> Matrix3<f64> {
        self.h
    }

    /// Maps a tracker point to the image plane (mm).
    pub fn to_image(&self, tracker: [f64; 2]) -> Result<[f64; 2], CalibrationError> {
        apply(&self.h, tracker)
    }

    /// Maps an image-plane point (mm) to the tracker frame (used by the virtual camera).
    pub fn to_tracker(&self, image_mm: [f64; 2]) -> Result<[f64; 2], CalibrationError> {
        apply(&self.h_inv, image_mm)
    }

    /// Parses the TOML text of a calibration file; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, CalibrationError> {
        let file: CalibrationFile = toml::from_str(text).map_err(|e| CalibrationError::Format {
            path: origin.into(),
            message: e.message().to_string(),
        })?;
        if file.format != CALIBRATION_FORMAT {
            return Err(CalibrationError::Format {
                path: origin.into(),
                message: format!(
                    "format is `{}`, expected `{CALIBRATION_FORMAT}`",
                    file.format
                ),
            });
        }
        let rows = file.homography;
        let h = Matrix3::new(
            rows[0][0], rows[0][1], rows[0][2], rows[1][0], rows[1][1], rows[1][2], rows[2][0],
            rows[2][1], rows[2][2],
        );
        let mut cal = Self::from_matrix(h).map_err(|e| CalibrationError::Format {
            path: origin.into(),
            message: match e {
                CalibrationError::Format { message, .. } => format!("homography: {message}"),
                other => other.to_string(),
            },
        })?;
        if let Some(fit) = file.fit {
            let ordered = fit.rms_mm >= 0.0 && fit.max_mm >= fit.rms_mm;
            if fit.correspondences < 4 || !ordered {
                return Err(CalibrationError::Format {
                    path: origin.into(),
                    message: "fit: expected correspondences >= 4 and 0 <= rms_mm <= max_mm".into(),
                });
            }
            cal.fit = Some(fit);
        }
        Ok(cal)
    }

    /// Reads a calibration file.
    pub fn load(path: &Path) -> Result<Self, CalibrationError> {
        let text = std::fs::read_to_string(path).map_err(|source| CalibrationError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The TOML text of this calibration (the format of [`Calibration::from_toml_str`]).
    pub fn to_toml_string(&self) -> String {
        let h = self.h;
        let file = CalibrationFile {
            format: CALIBRATION_FORMAT.into(),
            homography: [
                [h[(0, 0)], h[(0, 1)], h[(0, 2)]],
                [h[(1, 0)], h[(1, 1)], h[(1, 2)]],
                [h[(2, 0)], h[(2, 1)], h[(2, 2)]],
            ],
            fit: self.fit,
        };
        let body = toml::to_string(&file).expect("calibration serialises");
        format!(
            "# hmmarl calibration: tracker frame (top-left origin, y down) -> C-arm image plane\n\
             # (mm, isocentre origin, v up). Format: crates/control/README.md.\n{body}"
        )
    }
}

/// Parses a correspondence CSV: a header `tracker_x,tracker_y,image_x_mm,image_y_mm`, then one
/// fiducial per line; `#` starts a comment line. `origin` names the text in errors.
pub fn parse_correspondences(
    text: &str,
    origin: &str,
) -> Result<Vec<Correspondence>, CalibrationError> {
    const HEADER: [&str; 4] = ["tracker_x", "tracker_y", "image_x_mm", "image_y_mm"];
    let err = |line: usize, message: String| CalibrationError::Csv {
        path: origin.into(),
        line,
        message,
    };
    let mut header_seen = false;
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let s = raw.trim();
        if s.is_empty() || s.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = s.split(',').map(str::trim).collect();
        if !header_seen {
            if fields != HEADER {
                return Err(err(
                    line,
                    format!("header is `{s}`, expected `{}`", HEADER.join(",")),
                ));
            }
            header_seen = true;
            continue;
        }
        if fields.len() != 4 {
            return Err(err(line, format!("{} fields, expected 4", fields.len())));
        }
        let mut v = [0.0; 4];
        for (k, f) in fields.iter().enumerate() {
            v[k] = f
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| err(line, format!("{}: `{f}` is not a finite number", HEADER[k])))?;
        }
        out.push(Correspondence {
            tracker: [v[0], v[1]],
            image_mm: [v[2], v[3]],
        });
    }
    if !header_seen {
        return Err(err(1, "empty file: no header".into()));
    }
    Ok(out)
}

fn apply(h: &Matrix3<f64>, p: [f64; 2]) -> Result<[f64; 2], CalibrationError> {
    let q = h * Vector3::new(p[0], p[1], 1.0);
    let scale = q.x.abs().max(q.y.abs()).max(1.0);
    let finite = p[0].is_finite() && p[1].is_finite() && q.z.is_finite();
    if !finite || q.z.abs() <= 1e-12 * scale {
        return Err(CalibrationError::AtInfinity(p[0], p[1]));
    }
    Ok([q.x / q.z, q.y / q.z])
}

/// Similarity moving the points' centroid to the origin and their mean distance to sqrt(2).
fn normaliser(
    points: impl Iterator<Item = [f64; 2]> + Clone,
) -> Result<Matrix3<f64>, CalibrationError> {
    let n = points.clone().count() as f64;
    let (sx, sy) = points
        .clone()
        .fold((0.0, 0.0), |(a, b), p| (a + p[0], b + p[1]));
    let (cx, cy) = (sx / n, sy / n);
    let mean = points
        .map(|p| ((p[0] - cx).powi(2) + (p[1] - cy).powi(2)).sqrt())
        .sum::<f64>()
        / n;
    // Coordinates near f64::MAX overflow the centroid or the spread: no usable scale.
    if !(mean.is_finite() && mean > 0.0 && cx.is_finite() && cy.is_finite()) {
        return Err(CalibrationError::Degenerate { ratio: 0.0 });
    }
    let s = std::f64::consts::SQRT_2 / mean;
    Ok(Matrix3::new(
        s,
        0.0,
        -s * cx,
        0.0,
        s,
        -s * cy,
        0.0,
        0.0,
        1.0,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Found by the fuzz harness (`correspondence_csv`): coordinates near f64::MAX overflowed
    /// the normalisation into NaN, and the SVD of the NaN matrix never returned (the
    /// `hmmarl tracker calibrate` of such a CSV hung).
    #[test]
    fn coordinates_near_the_largest_float_are_an_error_not_a_hang() {
        // The fuzzer's input: two x coordinates of -1e308 overflow the centroid to -inf.
        let csv = "tracker_x,tracker_y,image_x_mm,image_y_mm\n-0,1e-320,-78.0531,39.5470\n\
                   600,40,60.2541,61.3958\n620,451,55.1,-40.2\n-1e308,460,-80.5,-60.0\n\
                   620,451,55.1,-40.2\n-1e308,40,0.0,0.0\n";
        let points = parse_correspondences(csv, "hang.csv").unwrap();
        assert!(matches!(
            Calibration::fit(&points),
            Err(CalibrationError::Degenerate { .. })
        ));
        // The same overflow on the image side.
        let swapped: Vec<Correspondence> = points
            .iter()
            .map(|p| Correspondence {
                tracker: p.image_mm,
                image_mm: p.tracker,
            })
            .collect();
        assert!(matches!(
            Calibration::fit(&swapped),
            Err(CalibrationError::Degenerate { .. })
        ));
    }

    fn truth() -> Matrix3<f64> {
        // A camera 20 degrees off the phantom's normal: rotation, y flip, offset, perspective.
        Matrix3::new(
            0.21, 0.03, -64.0, //
            0.02, -0.19, 48.0, //
            1.1e-4, -0.6e-4, 1.0,
        )
    }

    fn grid(h: &Matrix3<f64>) -> Vec<Correspondence> {
        let mut out = Vec::new();
        for i in 0..4 {
            for j in 0..3 {
                let t = [80.0 + 150.0 * i as f64, 60.0 + 170.0 * j as f64];
                out.push(Correspondence {
                    tracker: t,
                    image_mm: apply(h, t).unwrap(),
                });
            }
        }
        out
    }

    #[test]
    fn recovers_an_exact_homography_from_four_and_twelve_points() {
        let h = truth();
        let points = grid(&h);
        for set in [
            &points[..],
            &[points[0], points[2], points[9], points[11]][..],
        ] {
            let cal = Calibration::fit(set).unwrap();
            let fit = cal.fit.unwrap();
            assert!(fit.max_mm < 1e-9, "{fit:?}");
            let m = cal.matrix();
            for (a, b) in m.iter().zip(h.iter()) {
                assert!((a - b).abs() < 1e-9 * b.abs().max(1.0), "{m} vs {h}");
            }
            // Off the fiducials, and back again.
            let p = [333.3, 222.2];
            let want = apply(&h, p).unwrap();
            let got = cal.to_image(p).unwrap();
            assert!((got[0] - want[0]).abs() < 1e-9 && (got[1] - want[1]).abs() < 1e-9);
            let back = cal.to_tracker(got).unwrap();
            assert!((back[0] - p[0]).abs() < 1e-7 && (back[1] - p[1]).abs() < 1e-7);
        }
    }

    #[test]
    fn residual_reports_the_noise_it_was_given() {
        let h = truth();
        let mut points = grid(&h);
        // One fiducial's image point 1 mm off: the residual must show it, not hide it.
        points[5].image_mm[0] += 1.0;
        let fit = Calibration::fit(&points).unwrap().fit.unwrap();
        assert!(fit.max_mm > 0.3 && fit.max_mm < 1.0, "{fit:?}");
        assert!(fit.rms_mm > 0.05 && fit.rms_mm < fit.max_mm, "{fit:?}");
    }

    #[test]
    fn refuses_too_few_collinear_repeated_and_non_finite_points() {
        let h = truth();
        let points = grid(&h);
        assert!(matches!(
            Calibration::fit(&points[..3]),
            Err(CalibrationError::TooFew(3))
        ));
        // Four points on one line (one column of the grid plus a point on it).
        let line: Vec<_> = (0..4)
            .map(|k| {
                let t = [100.0, 50.0 + 40.0 * k as f64];
                Correspondence {
                    tracker: t,
                    image_mm: apply(&h, t).unwrap(),
                }
            })
            .collect();
        assert!(matches!(
            Calibration::fit(&line),
            Err(CalibrationError::Degenerate { .. })
        ));
        let same = vec![points[0]; 5];
        assert!(matches!(
            Calibration::fit(&same),
            Err(CalibrationError::Degenerate { .. })
        ));
        let mut bad = points.clone();
        bad[3].image_mm[1] = f64::NAN;
        assert!(matches!(
            Calibration::fit(&bad),
            Err(CalibrationError::NotFinite { index: 3, .. })
        ));
    }

    #[test]
    fn toml_round_trip_and_errors_name_the_field() {
        let cal = Calibration::fit(&grid(&truth())).unwrap();
        let text = cal.to_toml_string();
        let back = Calibration::from_toml_str(&text, "cal.toml").unwrap();
        assert_eq!(back.matrix(), cal.matrix());
        assert_eq!(back.fit, cal.fit);

        let wrong_format = text.replace(CALIBRATION_FORMAT, "hmmarl-calibration-0");
        let e = Calibration::from_toml_str(&wrong_format, "cal.toml").unwrap_err();
        assert!(
            e.to_string().contains("cal.toml") && e.to_string().contains("format"),
            "{e}"
        );

        let unknown = format!("{text}\nextra = 1\n");
        let e = Calibration::from_toml_str(&unknown, "cal.toml").unwrap_err();
        assert!(e.to_string().contains("extra"), "{e}");

        let singular = "format = \"hmmarl-calibration-1\"\nhomography = [[1.0, 2.0, 0.0], [2.0, 4.0, 0.0], [0.0, 0.0, 1.0]]\n";
        let e = Calibration::from_toml_str(singular, "cal.toml").unwrap_err();
        assert!(e.to_string().contains("singular"), "{e}");

        let short = "format = \"hmmarl-calibration-1\"\nhomography = [[1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\n";
        assert!(Calibration::from_toml_str(short, "cal.toml").is_err());
    }

    #[test]
    fn csv_parses_and_names_the_bad_line() {
        let ok = "# fiducials\ntracker_x,tracker_y,image_x_mm,image_y_mm\n1,2,3,4\n5, 6, 7, 8\n";
        let pts = parse_correspondences(ok, "f.csv").unwrap();
        assert_eq!(pts.len(), 2);
        assert_eq!(pts[1].tracker, [5.0, 6.0]);
        assert_eq!(pts[1].image_mm, [7.0, 8.0]);

        let e = parse_correspondences("x,y,u,v\n", "f.csv").unwrap_err();
        assert!(e.to_string().starts_with("f.csv:1: header"), "{e}");
        let e = parse_correspondences(
            "tracker_x,tracker_y,image_x_mm,image_y_mm\n1,2,3,4\n1,2,nan,4\n",
            "f.csv",
        )
        .unwrap_err();
        assert!(e.to_string().starts_with("f.csv:3: image_x_mm"), "{e}");
        let e = parse_correspondences(
            "tracker_x,tracker_y,image_x_mm,image_y_mm\n1,2,3\n",
            "f.csv",
        )
        .unwrap_err();
        assert!(e.to_string().contains("3 fields"), "{e}");
        assert!(parse_correspondences("", "f.csv").is_err());
    }

    #[test]
    fn point_at_infinity_is_an_error_not_a_nan() {
        let h = truth();
        let cal = Calibration::from_matrix(h).unwrap();
        // h[2] . (u, v, 1) = 0 on the vanishing line: v = (1 + 1.1e-4 u) / 0.6e-4.
        let u = 100.0;
        let v = (1.0 + 1.1e-4 * u) / 0.6e-4;
        assert!(matches!(
            cal.to_image([u, v]),
            Err(CalibrationError::AtInfinity(..))
        ));
        assert!(cal.to_image([f64::NAN, 1.0]).is_err());
    }
}
