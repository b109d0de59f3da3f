//! Pictures of a tree: the lumen projected on a frontal, sagittal or axial plane, shaded like a
//! tube, with the centerlines, the task regions (coloured and labelled), the insertion point, a
//! title and a 50 mm scale bar, written as an 8-bit RGB PNG.
//!
//! # Projections (radiological conventions)
//!
//! | plane | image right | image up | viewer at | nearer = |
//! |---|---|---|---|---|
//! | frontal (AP) | +x (patient left) | +z (superior) | anterior | smaller y |
//! | sagittal | +y (posterior) | +z | patient's left | larger x |
//! | axial | +x (patient left) | -y (anterior) | feet | smaller z |
//!
//! Lumens are drawn with a depth buffer (the nearer surface wins) and brightness falling off
//! towards the tube's silhouette; text uses the public-domain 8x8 bitmap font (`font8x8`) scaled 2x.
//! Rendering is deterministic: the same tree and options give the same bytes.
//!
//! Drawn here rather than with `plotters` or `tiny-skia`: neither draws the depth-buffered tube
//! shading, which stays hand-written either way. plotters 0.3.7's bitmap backend (tried on
//! patient-01, frontal, 2026-12-20) would take over only the lines and the text; its lines
//! are not anti-aliased (the same stair steps as `line`'s here), and its text needs a TrueType font
//! shipped in the repository (`ab_glyph`) or the machine's fonts (`ttf`: font-kit and
//! fontconfig, so another machine's fonts give another picture). Its anti-aliased 18 px DejaVu
//! Sans labels looked smoother but were thinner, so the light region colours (`rica` in sky blue)
//! read worse on white than the 2x bitmap font. tiny-skia (not tried) anti-aliases lines but has
//! no text rendering, by its own README, so font8x8 would stay. Neither gives a clearer picture.

use std::io::Write;
use std::path::Path;

use nalgebra::Point3;

use crate::generator::cumulative;
use crate::model::VesselTree;

/// Projection plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Plane {
    /// Anterior-posterior view (x right, z up).
    Frontal,
    /// Lateral view from the patient's left (y right, z up).
    Sagittal,
    /// View from the feet (x right, anterior up).
    Axial,
}

impl Plane {
    /// Parses `frontal`, `sagittal` or `axial` (also `coronal`, `lateral`, `transverse`).
    pub fn parse(text: &str) -> Option<Plane> {
        match text.to_ascii_lowercase().as_str() {
            "frontal" | "coronal" | "ap" => Some(Plane::Frontal),
            "sagittal" | "lateral" => Some(Plane::Sagittal),
            "axial" | "transverse" => Some(Plane::Axial),
            _ => None,
        }
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Plane::Frontal => "frontal",
            Plane::Sagittal => "sagittal",
            Plane::Axial => "axial",
        }
    }

    /// (image right, image up, towards the viewer) coordinates of a point.
    fn project(self, p: &Point3<f64>) -> (f64, f64, f64) {
        match self {
            Plane::Frontal => (p.x, p.z, -p.y),
            Plane::Sagittal => (p.y, p.z, p.x),
            Plane::Axial => (p.x, -p.y, -p.z),
        }
    }
}

/// Rendering options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlotOptions {
    /// Projection plane.
    pub plane: Plane,
    /// Image scale, pixels per mm.
    pub pixels_per_mm: f64,
    /// Draw region labels and the title.
    pub labels: bool,
}

impl Default for PlotOptions {
    fn default() -> Self {
        PlotOptions {
            plane: Plane::Frontal,
            pixels_per_mm: 1.5,
            labels: true,
        }
    }
}

/// Why a picture could not be made or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// The scale is not a positive finite number.
    #[error("pixels_per_mm {0} is not a positive number")]
    Scale(f64),
    /// The image would be larger than [`MAX_IMAGE_PIXELS`] on a side: the tree's extent on the
    /// plane times the scale, plus the margins, the label column and the title.
    #[error(
        "the tree spans {extent_u_mm:.0} x {extent_v_mm:.0} mm on the {plane} plane, which at \
         pixels_per_mm {pixels_per_mm} gives a {width:.0} x {height:.0} pixel image, larger than \
         {MAX_IMAGE_PIXELS} x {MAX_IMAGE_PIXELS}; {advice}"
    )]
    TooLarge {
        /// The plane's name.
        plane: &'static str,
        /// Extent of the lumen along the image's horizontal axis, mm.
        extent_u_mm: f64,
        /// Extent along the vertical axis, mm.
        extent_v_mm: f64,
        /// The requested scale.
        pixels_per_mm: f64,
        /// Width the image would have, pixels.
        width: f64,
        /// Height, pixels.
        height: f64,
        /// What would fit (the largest scale, or why none does).
        advice: String,
    },
    /// Writing the file failed.
    #[error("{file}: cannot write: {message}")]
    Io {
        /// File name.
        file: String,
        /// Operating system / encoder message.
        message: String,
    },
}

/// An 8-bit RGB raster.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Row-major RGB bytes, top row first.
    pub rgb: Vec<u8>,
}

impl Image {
    fn new(width: u32, height: u32, color: [u8; 3]) -> Image {
        let mut rgb = Vec::with_capacity((width * height * 3) as usize);
        for _ in 0..width * height {
            rgb.extend_from_slice(&color);
        }
        Image { width, height, rgb }
    }

    fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as u32) < self.width && (y as u32) < self.height {
            let i = ((y as u32 * self.width + x as u32) * 3) as usize;
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    /// The pixel at (x, y) (for tests).
    pub fn get(&self, x: u32, y: u32) -> [u8; 3] {
        let i = ((y * self.width + x) * 3) as usize;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// Encodes as PNG.
    pub fn write_png<W: Write>(&self, w: W) -> Result<(), png::EncodingError> {
        let mut enc = png::Encoder::new(w, self.width, self.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header()?;
        writer.write_image_data(&self.rgb)?;
        writer.finish()
    }
}

const BACKGROUND: [u8; 3] = [250, 250, 247];
const CENTERLINE: [u8; 3] = [90, 20, 20];
const TEXT: [u8; 3] = [20, 20, 20];
const REGION_COLORS: [[u8; 3]; 6] = [
    [0, 114, 178],
    [230, 159, 0],
    [0, 158, 115],
    [204, 121, 167],
    [86, 180, 233],
    [213, 94, 0],
];
const MARGIN_MM: f64 = 20.0;

/// Largest image side, pixels (an 8000 x 8000 RGB image is 192 MB).
pub const MAX_IMAGE_PIXELS: u32 = 8000;

/// Renders the tree.
pub fn render(tree: &VesselTree, opts: &PlotOptions) -> Result<Image, PlotError> {
    let ppm = opts.pixels_per_mm;
    let plane = opts.plane;
    let mut lo = (f64::INFINITY, f64::INFINITY);
    let mut hi = (f64::NEG_INFINITY, f64::NEG_INFINITY);
    let mut depth_range = (f64::INFINITY, f64::NEG_INFINITY);
    for b in tree.branches() {
        for (p, r) in b.points_mm.iter().zip(&b.radii_mm) {
            let (u, v, w) = plane.project(p);
            lo = (lo.0.min(u - r), lo.1.min(v - r));
            hi = (hi.0.max(u + r), hi.1.max(v + r));
            depth_range = (depth_range.0.min(w), depth_range.1.max(w));
        }
    }
    // Room on the right for the label column (16 px per character) and for the title.
    let title = format!(
        "{}  {}{}  {}",
        tree.name(),
        crate::stats::arch_type_name(tree.arch_type()),
        if tree.bovine() { " bovine" } else { "" },
        plane.name()
    );
    let longest = tree
        .regions()
        .iter()
        .map(|r| r.name.chars().count())
        .max()
        .unwrap_or(0);
    let label_room = if opts.labels {
        longest as f64 * 16.0 + 30.0
    } else {
        0.0
    };
    let title_room = if opts.labels { 40.0 } else { 0.0 };
    let mut width_f = (hi.0 - lo.0 + 2.0 * MARGIN_MM) * ppm + label_room;
    if opts.labels {
        width_f = width_f.max(title.chars().count() as f64 * 16.0 + 20.0);
    }
    let height_f = (hi.1 - lo.1 + 2.0 * MARGIN_MM) * ppm + title_room;
    if !(ppm.is_finite() && ppm > 0.0) {
        return Err(PlotError::Scale(ppm));
    }
    let max = MAX_IMAGE_PIXELS as f64;
    if !(width_f <= max && height_f <= max) {
        // The scale that would fit, so that the message says whether the scale or the tree (or
        // a label too long for any image) is to blame.
        let title_w = if opts.labels {
            title.chars().count() as f64 * 16.0 + 20.0
        } else {
            0.0
        };
        let fit = ((max - label_room) / (hi.0 - lo.0 + 2.0 * MARGIN_MM))
            .min((max - title_room) / (hi.1 - lo.1 + 2.0 * MARGIN_MM));
        let advice = if title_w > max || label_room >= max {
            "the title or a region label is too long for any image".to_string()
        } else {
            format!(
                "use pixels_per_mm <= {:.3}",
                (fit * 1000.0).floor() / 1000.0
            )
        };
        return Err(PlotError::TooLarge {
            plane: plane.name(),
            extent_u_mm: hi.0 - lo.0,
            extent_v_mm: hi.1 - lo.1,
            pixels_per_mm: ppm,
            width: width_f,
            height: height_f,
            advice,
        });
    }
    let (width, height) = (width_f.ceil() as u32, height_f.ceil() as u32);
    let mut img = Image::new(width, height, BACKGROUND);
    let mut zbuf = vec![f64::NEG_INFINITY; (width * height) as usize];
    let to_px = |p: &Point3<f64>| -> (f64, f64, f64) {
        let (u, v, w) = plane.project(p);
        (
            (u - lo.0 + MARGIN_MM) * ppm,
            title_room + (hi.1 - v + MARGIN_MM) * ppm,
            w,
        )
    };
    let depth_span = (depth_range.1 - depth_range.0).max(1.0);

    // Lumens: discs stamped every half pixel along each segment, depth-buffered.
    for b in tree.branches() {
        for i in 0..b.points_mm.len().saturating_sub(1) {
            let (x0, y0, w0) = to_px(&b.points_mm[i]);
            let (x1, y1, w1) = to_px(&b.points_mm[i + 1]);
            let (r0, r1) = (b.radii_mm[i] * ppm, b.radii_mm[i + 1] * ppm);
            let steps = (((x1 - x0).hypot(y1 - y0)) * 2.0).ceil().max(1.0) as usize;
            for k in 0..=steps {
                let f = k as f64 / steps as f64;
                let (cx, cy) = (x0 + (x1 - x0) * f, y0 + (y1 - y0) * f);
                let r = (r0 + (r1 - r0) * f).max(0.7);
                let w = w0 + (w1 - w0) * f;
                let rr = r.ceil() as i64;
                for dy in -rr..=rr {
                    for dx in -rr..=rr {
                        let (px, py) = (cx.round() as i64 + dx, cy.round() as i64 + dy);
                        if px < 0 || py < 0 || px >= width as i64 || py >= height as i64 {
                            continue;
                        }
                        let d = ((px as f64 - cx).powi(2) + (py as f64 - cy).powi(2)).sqrt() / r;
                        if d > 1.0 {
                            continue;
                        }
                        let bulge = (1.0 - d * d).sqrt();
                        let depth = w + bulge * r / ppm;
                        let idx = (py as u32 * width + px as u32) as usize;
                        if depth <= zbuf[idx] {
                            continue;
                        }
                        zbuf[idx] = depth;
                        let near = ((w - depth_range.0) / depth_span).clamp(0.0, 1.0);
                        let light = 0.35 + 0.45 * bulge + 0.2 * near;
                        let c = [
                            (120.0 + 130.0 * light).min(255.0) as u8,
                            (40.0 + 120.0 * light).min(255.0) as u8,
                            (40.0 + 110.0 * light).min(255.0) as u8,
                        ];
                        img.set(px, py, c);
                    }
                }
            }
        }
    }
    // Centerlines.
    for b in tree.branches() {
        for w in b.points_mm.windows(2) {
            let (x0, y0, _) = to_px(&w[0]);
            let (x1, y1, _) = to_px(&w[1]);
            line(&mut img, (x0, y0), (x1, y1), 0.0, CENTERLINE);
        }
    }
    // Regions: thick coloured centerline over the interval, then a label.
    let mut labels: Vec<(f64, f64, String, [u8; 3])> = Vec::new();
    for (ri, region) in tree.regions().iter().enumerate() {
        let Some(id) = tree.branch_id(&region.branch) else {
            continue;
        };
        let b = tree.branch(id);
        let cum = cumulative(&b.points_mm);
        let color = REGION_COLORS[ri % REGION_COLORS.len()];
        let n = 40;
        let mut prev: Option<(f64, f64)> = None;
        for k in 0..=n {
            let s = region.start_mm + (region.end_mm - region.start_mm) * (k as f64 / n as f64);
            let (p, _) = crate::generator::point_and_tangent(&b.points_mm, &cum, s);
            let (x, y, _) = to_px(&p);
            if let Some(q) = prev {
                line(&mut img, q, (x, y), 2.0, color);
            }
            prev = Some((x, y));
        }
        let (mid, _) = crate::generator::point_and_tangent(
            &b.points_mm,
            &cum,
            0.5 * (region.start_mm + region.end_mm),
        );
        let (x, y, _) = to_px(&mid);
        labels.push((x, y, region.name.clone(), color));
    }
    // Insertion marker: a cross.
    let (ix, iy, _) = to_px(&tree.insertion().point_mm);
    line(
        &mut img,
        (ix - 8.0, iy - 8.0),
        (ix + 8.0, iy + 8.0),
        1.0,
        TEXT,
    );
    line(
        &mut img,
        (ix - 8.0, iy + 8.0),
        (ix + 8.0, iy - 8.0),
        1.0,
        TEXT,
    );
    if opts.labels {
        // Labels in the right-hand column, sorted top to bottom, never overlapping.
        labels.sort_by(|a, b| a.1.total_cmp(&b.1));
        let column_x = width as f64 - label_room + 14.0;
        let mut next_free = title_room;
        for (x, y, text, color) in &labels {
            let ty = y.max(next_free + 9.0);
            next_free = ty + 18.0;
            line(&mut img, (*x, *y), (column_x - 4.0, ty), 0.0, *color);
            text_at(&mut img, column_x, ty - 8.0, text, *color);
        }
        let arch = crate::stats::arch_type_name(tree.arch_type());
        let title = format!(
            "{}  {}{}  {}",
            tree.name(),
            arch,
            if tree.bovine() { " bovine" } else { "" },
            plane.name()
        );
        text_at(&mut img, 10.0, 10.0, &title, TEXT);
        // 50 mm scale bar, bottom left.
        let y = height as f64 - 12.0;
        line(&mut img, (10.0, y), (10.0 + 50.0 * ppm, y), 1.0, TEXT);
        text_at(&mut img, 14.0 + 50.0 * ppm, y - 8.0, "50 mm", TEXT);
    }
    Ok(img)
}

/// Renders and writes a PNG file.
pub fn write_png(
    tree: &VesselTree,
    opts: &PlotOptions,
    path: impl AsRef<Path>,
) -> Result<(), PlotError> {
    let path = path.as_ref();
    let img = render(tree, opts)?;
    let io = |message: String| PlotError::Io {
        file: path.display().to_string(),
        message,
    };
    let file = std::fs::File::create(path).map_err(|e| io(e.to_string()))?;
    img.write_png(std::io::BufWriter::new(file))
        .map_err(|e| io(e.to_string()))
}

/// A line of half-width `half_px` (0 = one pixel).
fn line(img: &mut Image, a: (f64, f64), b: (f64, f64), half_px: f64, c: [u8; 3]) {
    let steps = ((b.0 - a.0).hypot(b.1 - a.1) * 2.0).ceil().max(1.0) as usize;
    let h = half_px.round() as i64;
    for k in 0..=steps {
        let f = k as f64 / steps as f64;
        let (x, y) = (
            (a.0 + (b.0 - a.0) * f).round() as i64,
            (a.1 + (b.1 - a.1) * f).round() as i64,
        );
        for dy in -h..=h {
            for dx in -h..=h {
                img.set(x + dx, y + dy, c);
            }
        }
    }
}

/// Text with the 8x8 font at 2x, on a white box, top-left corner at (x, y).
fn text_at(img: &mut Image, x: f64, y: f64, text: &str, c: [u8; 3]) {
    let (x0, y0) = (x.round() as i64, y.round() as i64);
    let n = text.chars().count() as i64;
    for dy in -2..18 {
        for dx in -2..(n * 16 + 2) {
            img.set(x0 + dx, y0 + dy, [255, 255, 255]);
        }
    }
    for (ci, ch) in text.chars().enumerate() {
        let glyph = font8x8::legacy::BASIC_LEGACY[(ch as usize).min(127)];
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits >> col & 1 == 1 {
                    for (sx, sy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        img.set(
                            x0 + ci as i64 * 16 + col * 2 + sx,
                            y0 + row as i64 * 2 + sy,
                            c,
                        );
                    }
                }
            }
        }
    }
}
