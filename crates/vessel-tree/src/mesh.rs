//! Watertight lumen surface meshes (for viewing, and for 3D printing the phantom).
//!
//! # Method
//!
//! The lumen is the union of tapered tubes: every centerline segment with its two end radii is a
//! *round cone* (the convex hull of the two end spheres), whose exact signed distance is evaluated
//! on a regular voxel grid (only in each segment's padded bounding box; everything else is
//! outside). The zero level set is extracted with **marching tetrahedra** on the Kuhn
//! (Freudenthal) subdivision of every voxel into six tetrahedra around its main diagonal. That
//! subdivision is consistent across neighbouring voxels and has no ambiguous cases, so the
//! surface is a closed 2-manifold: every edge is shared by exactly two triangles (grid values
//! exactly zero count as outside, which keeps the rule strict). Vertices on grid edges are shared
//! between tetrahedra (indexed mesh), triangles are oriented with outward normals, and the
//! enclosed volume follows from the divergence theorem.
//!
//! The grid is padded by two voxels, so the mesh is closed at the branch ends too (round caps).
//! Resolution is `voxel_mm`; the error in the surface position is about `voxel_mm^2 / r` for a
//! tube of radius `r` (a 3 mm tube at 0.5 mm voxels has its volume within ~1-2 %).

use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

use nalgebra::{Point3, Vector3};

use crate::model::Branch;

/// Largest grid the mesher will allocate (voxels), ~400 MB of f32.
pub const MAX_VOXELS: usize = 100_000_000;

/// Why a mesh could not be made or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MeshError {
    /// The voxel size is not a positive finite number.
    #[error("voxel size {0} mm is not a positive number")]
    VoxelSize(f64),
    /// The grid would be too large.
    #[error(
        "voxel size {voxel_mm} mm needs {voxels} voxels, more than the limit {MAX_VOXELS}; use a larger --voxel-mm"
    )]
    TooManyVoxels {
        /// Requested voxel size.
        voxel_mm: f64,
        /// Voxels needed.
        voxels: usize,
    },
    /// Nothing to mesh.
    #[error("no centerline segments to mesh")]
    Empty,
    /// The lumen lies so far from the origin that grid points one voxel apart would round to
    /// the same coordinate.
    #[error(
        "coordinates up to {coordinate_mm:?} mm are too far from the origin to be meshed at {voxel_mm} mm voxels"
    )]
    FarFromOrigin {
        /// Largest |coordinate| of the lumen's bounding box.
        coordinate_mm: f64,
        /// Requested voxel size.
        voxel_mm: f64,
    },
    /// A branch the mesher cannot use (branches that passed the tree validation never give it).
    #[error("branch \"{branch}\" point {point}: {problem}")]
    BadBranch {
        /// Branch name.
        branch: String,
        /// Point index (0-based).
        point: usize,
        /// What is wrong.
        problem: String,
    },
    /// The output extension is not `.stl` or `.obj`.
    #[error("{file}: unknown mesh format (use a .stl or .obj file name)")]
    Format {
        /// File name.
        file: String,
    },
    /// Writing failed.
    #[error("{file}: cannot write: {message}")]
    Io {
        /// File name.
        file: String,
        /// Operating system message.
        message: String,
    },
}

/// An indexed triangle mesh, mm, triangles counter-clockwise seen from outside.
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    /// Vertex positions.
    pub vertices: Vec<Point3<f64>>,
    /// Vertex indices of each triangle.
    pub triangles: Vec<[u32; 3]>,
}

/// Edge-sharing counts of a mesh (see [`Mesh::edge_report`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EdgeReport {
    /// Distinct undirected edges.
    pub edges: usize,
    /// Edges used by exactly one triangle (holes).
    pub boundary: usize,
    /// Edges used by three or more triangles.
    pub non_manifold: usize,
    /// Edges used twice in the same direction (inconsistent orientation).
    pub misoriented: usize,
}

impl Mesh {
    /// Counts how the triangles share their edges.
    pub fn edge_report(&self) -> EdgeReport {
        // (min, max) -> (uses, uses in min->max direction); BTreeMap-free: only counts are read.
        let mut map: HashMap<(u32, u32), (u32, u32)> =
            HashMap::with_capacity(self.triangles.len() * 2);
        for t in &self.triangles {
            for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
                let e = map.entry((a.min(b), a.max(b))).or_insert((0, 0));
                e.0 += 1;
                if a < b {
                    e.1 += 1;
                }
            }
        }
        let mut r = EdgeReport {
            edges: map.len(),
            boundary: 0,
            non_manifold: 0,
            misoriented: 0,
        };
        for (uses, forward) in map.values() {
            match uses {
                1 => r.boundary += 1,
                2 if *forward != 1 => r.misoriented += 1,
                2 => {}
                _ => r.non_manifold += 1,
            }
        }
        r
    }

    /// True when every edge is shared by exactly two consistently oriented triangles.
    pub fn is_watertight(&self) -> bool {
        let r = self.edge_report();
        r.boundary == 0 && r.non_manifold == 0 && r.misoriented == 0 && !self.triangles.is_empty()
    }

    /// Enclosed volume, mm^3 (divergence theorem; positive for outward orientation).
    pub fn volume_mm3(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.vertices[i as usize].coords);
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    }

    /// Binary STL (80-byte header, little-endian f32, one facet normal per triangle).
    pub fn write_stl<W: Write>(&self, mut w: W) -> std::io::Result<()> {
        let mut header = [0u8; 80];
        let text = b"hmmarl vessel-tree lumen surface, mm, LPS";
        header[..text.len()].copy_from_slice(text);
        w.write_all(&header)?;
        w.write_all(&(self.triangles.len() as u32).to_le_bytes())?;
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.vertices[i as usize]);
            let n = (b - a).cross(&(c - a));
            let n = if n.norm() > 0.0 {
                n.normalize()
            } else {
                Vector3::zeros()
            };
            for v in [n, a.coords, b.coords, c.coords] {
                for x in v.iter() {
                    w.write_all(&(*x as f32).to_le_bytes())?;
                }
            }
            w.write_all(&[0, 0])?;
        }
        Ok(())
    }

    /// Wavefront OBJ (`v` and 1-based `f` lines).
    pub fn write_obj<W: Write>(&self, mut w: W) -> std::io::Result<()> {
        writeln!(w, "# hmmarl vessel-tree lumen surface, mm, LPS")?;
        for v in &self.vertices {
            writeln!(w, "v {:.4} {:.4} {:.4}", v.x, v.y, v.z)?;
        }
        for t in &self.triangles {
            writeln!(w, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1)?;
        }
        Ok(())
    }

    /// Writes `.stl` (binary) or `.obj` by the file's extension.
    pub fn write_file(&self, path: impl AsRef<Path>) -> Result<(), MeshError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        let io = |e: std::io::Error| MeshError::Io {
            file: file.clone(),
            message: e.to_string(),
        };
        let stl = match ext.as_deref() {
            Some("stl") => true,
            Some("obj") => false,
            _ => return Err(MeshError::Format { file: file.clone() }),
        };
        let out = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
        if stl {
            self.write_stl(out)
        } else {
            self.write_obj(out)
        }
        .map_err(io)
    }
}

/// One tapered tube piece.
#[derive(Debug, Clone, Copy)]
struct RoundCone {
    a: Point3<f64>,
    b: Point3<f64>,
    ra: f64,
    rb: f64,
}

impl RoundCone {
    /// Exact signed distance to the convex hull of the two end spheres (Quilez's formula).
    fn distance(&self, p: &Point3<f64>) -> f64 {
        let ba = self.b - self.a;
        let l2 = ba.norm_squared();
        let rr = self.ra - self.rb;
        let a2 = l2 - rr * rr;
        if a2 <= 1e-12 {
            // One sphere contains the other.
            let (c, r) = if self.ra >= self.rb {
                (self.a, self.ra)
            } else {
                (self.b, self.rb)
            };
            return (p - c).norm() - r;
        }
        let il2 = 1.0 / l2;
        let pa = p - self.a;
        let y = pa.dot(&ba);
        let z = y - l2;
        let x2 = (pa * l2 - ba * y).norm_squared();
        let y2 = y * y * l2;
        let z2 = z * z * l2;
        let k = rr.signum() * rr * rr * x2;
        if z.signum() * a2 * z2 > k {
            return (x2 + z2).sqrt() * il2 - self.rb;
        }
        if y.signum() * a2 * y2 < k {
            return (x2 + y2).sqrt() * il2 - self.ra;
        }
        ((x2 * a2 * il2).sqrt() + y * rr) * il2 - self.ra
    }
}

/// The mesher's own checks, for branches that did not come from a validated tree: the lengths
/// agree, coordinates are finite and radii positive and finite.
fn check_branch(b: &Branch) -> Result<(), MeshError> {
    let bad = |point: usize, problem: String| MeshError::BadBranch {
        branch: b.name.clone(),
        point,
        problem,
    };
    if b.points_mm.len() != b.radii_mm.len() {
        return Err(bad(
            0,
            format!(
                "{} points but {} radii",
                b.points_mm.len(),
                b.radii_mm.len()
            ),
        ));
    }
    for (i, (p, &r)) in b.points_mm.iter().zip(&b.radii_mm).enumerate() {
        if let Some(v) = p.iter().find(|v| !v.is_finite()) {
            return Err(bad(i, format!("coordinate {v:?} is not finite")));
        }
        if !(r.is_finite() && r > 0.0) {
            return Err(bad(i, format!("radius {r:?} mm is not a positive number")));
        }
    }
    Ok(())
}

/// Meshes the lumen of the given branches at voxel size `voxel_mm`.
pub fn lumen_mesh(branches: &[Branch], voxel_mm: f64) -> Result<Mesh, MeshError> {
    if !(voxel_mm.is_finite() && voxel_mm > 0.0) {
        return Err(MeshError::VoxelSize(voxel_mm));
    }
    let mut cones = Vec::new();
    for b in branches {
        check_branch(b)?;
        for i in 0..b.points_mm.len().saturating_sub(1) {
            cones.push(RoundCone {
                a: b.points_mm[i],
                b: b.points_mm[i + 1],
                ra: b.radii_mm[i],
                rb: b.radii_mm[i + 1],
            });
        }
    }
    if cones.is_empty() {
        return Err(MeshError::Empty);
    }
    let mut lo = Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
    let mut hi = Point3::new(f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for c in &cones {
        let r = c.ra.max(c.rb);
        for p in [c.a, c.b] {
            lo = lo.inf(&(p - Vector3::repeat(r)));
            hi = hi.sup(&(p + Vector3::repeat(r)));
        }
    }
    let pad = 2.0 * voxel_mm;
    let origin = lo - Vector3::repeat(pad);
    // Counted in f64 first: an extent of 1e300 mm (or a voxel of 1e-300 mm) would overflow the
    // integer conversion and leave a zero-sized grid that the loops below index out of bounds.
    let dims_f: [f64; 3] =
        std::array::from_fn(|i| ((hi[i] - lo[i] + 2.0 * pad) / voxel_mm).ceil() + 1.0);
    let voxels_f = dims_f[0] * dims_f[1] * dims_f[2];
    if voxels_f.is_nan() || voxels_f > MAX_VOXELS as f64 {
        return Err(MeshError::TooManyVoxels {
            voxel_mm,
            voxels: if voxels_f.is_finite() && voxels_f < usize::MAX as f64 {
                voxels_f as usize
            } else {
                usize::MAX
            },
        });
    }
    // Grid points are `origin + i * voxel_mm`: far from the origin relative to the voxel the sum
    // rounds to the same value for neighbouring i, and the field would be sampled on a
    // collapsed grid. Below 2^40 voxels from the origin a grid coordinate is off by at most
    // 2^-12 of a voxel (53-bit mantissa); validated trees (|coordinate| <= 5000 mm) stay below
    // 2^40 voxels down to 5 nm voxels.
    let far = lo.coords.amax().max(hi.coords.amax());
    if far.is_nan() || far / voxel_mm >= (1u64 << 40) as f64 {
        return Err(MeshError::FarFromOrigin {
            coordinate_mm: far,
            voxel_mm,
        });
    }
    let dims: [usize; 3] = dims_f.map(|d| d as usize);
    let voxels = dims[0] * dims[1] * dims[2];
    let index = |i: usize, j: usize, k: usize| (k * dims[1] + j) * dims[0] + i;
    let grid_point = |i: usize, j: usize, k: usize| {
        origin
            + Vector3::new(
                i as f64 * voxel_mm,
                j as f64 * voxel_mm,
                k as f64 * voxel_mm,
            )
    };
    // Signed distance field, narrow-banded per cone (+inf = far outside).
    let mut field = vec![f32::INFINITY; voxels];
    for c in &cones {
        let r = c.ra.max(c.rb) + 2.0 * voxel_mm;
        let cmin = c.a.inf(&c.b) - Vector3::repeat(r);
        let cmax = c.a.sup(&c.b) + Vector3::repeat(r);
        let range = |axis: usize| {
            let a = (((cmin[axis] - origin[axis]) / voxel_mm).floor().max(0.0)) as usize;
            let b =
                ((((cmax[axis] - origin[axis]) / voxel_mm).ceil()) as usize).min(dims[axis] - 1);
            a..=b
        };
        for k in range(2) {
            for j in range(1) {
                for i in range(0) {
                    let d = c.distance(&grid_point(i, j, k)) as f32;
                    let slot = &mut field[index(i, j, k)];
                    if d < *slot {
                        *slot = d;
                    }
                }
            }
        }
    }
    // Marching tetrahedra over the Kuhn subdivision.
    const CORNERS: [[usize; 3]; 8] = [
        [0, 0, 0],
        [1, 0, 0],
        [0, 1, 0],
        [1, 1, 0],
        [0, 0, 1],
        [1, 0, 1],
        [0, 1, 1],
        [1, 1, 1],
    ];
    // Six tetrahedra 0 -> e_a -> e_a + e_b -> 7 for each axis order (a, b, c); corner ids are
    // bit masks x=1, y=2, z=4.
    const TETS: [[usize; 4]; 6] = [
        [0, 1, 3, 7],
        [0, 1, 5, 7],
        [0, 2, 3, 7],
        [0, 2, 6, 7],
        [0, 4, 5, 7],
        [0, 4, 6, 7],
    ];
    let mut vertices: Vec<Point3<f64>> = Vec::new();
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    let mut edge_vertex: HashMap<(usize, usize), u32> = HashMap::new();
    for k in 0..dims[2] - 1 {
        for j in 0..dims[1] - 1 {
            for i in 0..dims[0] - 1 {
                let ids: [usize; 8] = CORNERS.map(|c| index(i + c[0], j + c[1], k + c[2]));
                let vals: [f32; 8] = ids.map(|id| field[id]);
                let inside = vals.iter().filter(|v| **v < 0.0).count();
                if inside == 0 || inside == 8 {
                    continue;
                }
                let pos =
                    |c: usize| grid_point(i + CORNERS[c][0], j + CORNERS[c][1], k + CORNERS[c][2]);
                for tet in TETS {
                    let (ins, outs): (Vec<usize>, Vec<usize>) =
                        tet.iter().partition(|&&c| vals[c] < 0.0);
                    if ins.is_empty() || outs.is_empty() {
                        continue;
                    }
                    let mut vert = |a: usize, b: usize| -> u32 {
                        let key = (ids[a].min(ids[b]), ids[a].max(ids[b]));
                        *edge_vertex.entry(key).or_insert_with(|| {
                            let (va, vb) = (vals[a] as f64, vals[b] as f64);
                            let t = (va / (va - vb)).clamp(0.0, 1.0);
                            let (pa, pb) = (pos(a), pos(b));
                            vertices.push(pa + (pb - pa) * t);
                            (vertices.len() - 1) as u32
                        })
                    };
                    let centroid = |cs: &[usize]| -> Vector3<f64> {
                        cs.iter().map(|&c| pos(c).coords).sum::<Vector3<f64>>() / cs.len() as f64
                    };
                    let outward = centroid(&outs) - centroid(&ins);
                    // Each triangle as its three cut edges (inside corner, outside corner).
                    let tris: Vec<[(usize, usize); 3]> = match (ins.len(), outs.len()) {
                        (1, 3) => vec![[(ins[0], outs[0]), (ins[0], outs[1]), (ins[0], outs[2])]],
                        (3, 1) => vec![[(ins[0], outs[0]), (ins[1], outs[0]), (ins[2], outs[0])]],
                        _ => {
                            let (a, b, c, d) = (ins[0], ins[1], outs[0], outs[1]);
                            vec![[(a, c), (a, d), (b, d)], [(a, c), (b, d), (b, c)]]
                        }
                    };
                    for edges in tris {
                        // Orientation from the edge midpoints, not the interpolated vertices:
                        // a grid value of exactly 0 (an axis-aligned tube at whole-voxel radius)
                        // puts several vertices on one grid point, and the degenerate triangle
                        // has no normal to compare; the midpoint triangle never degenerates.
                        let [m0, m1, m2] =
                            edges.map(|(a, b)| (pos(a).coords + pos(b).coords) / 2.0);
                        let mut t = edges.map(|(a, b)| vert(a, b));
                        if (m1 - m0).cross(&(m2 - m0)).dot(&outward) < 0.0 {
                            t.swap(1, 2);
                        }
                        triangles.push(t);
                    }
                }
            }
        }
    }
    Ok(Mesh {
        vertices,
        triangles,
    })
}
