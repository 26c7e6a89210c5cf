//! **Triangle meshes as signed distance grids**: the geometry step towards level colliders from
//! a `Mesh` asset or raw triangles (issue 11 item 1; `docs/architecture.md`, "Triangle meshes").
//! A closed [`TriangleMesh`] is checked ([`MeshError`]: no triangles, an index out of range, a
//! non-finite vertex, a triangle of zero area, an open edge) and sampled into an [`SdfGrid`]: the
//! signed distance at the nodes of a regular grid around it (exact point-triangle distances; the
//! sign from the generalized winding number, `w = sum of solid angles / 4 pi`, inside where
//! `|w| > 1/2`, which holds for either orientation of a closed mesh). [`SdfGrid::sample`] reads it
//! trilinearly, with the gradient of the trilinear field as the outward normal; beyond the grid the
//! distance grows with the distance to the grid's box.
//!
//! The colliders use them through [`crate::collider::ColliderMesh`] (`ColliderShape::Mesh`).

use std::collections::HashMap;

use bevy::math::{UVec3, Vec3};
use rayon::prelude::*;

/// Most grid nodes times triangles one build may take (brute force: each node measures every
/// triangle).
pub const MAX_BUILD_WORK: u64 = 4_000_000_000;

/// Most nodes one grid may have (2^25: 128 MiB of `f32`, the default storage binding limit).
pub const MAX_GRID_NODES: u64 = 1 << 25;

/// A triangle mesh: vertices and counter-clockwise (or consistently clockwise) index triples.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriangleMesh {
    /// Vertex positions (m).
    pub vertices: Vec<Vec3>,
    /// Triangles as indices into `vertices`.
    pub triangles: Vec<[u32; 3]>,
}

/// Why a mesh or a grid was refused.
#[derive(Clone, Debug, PartialEq)]
pub enum MeshError {
    /// The mesh has no triangle.
    NoTriangles,
    /// Vertex `index` is NaN or infinite.
    NotFinite {
        /// The vertex.
        index: usize,
    },
    /// Triangle `triangle` names a vertex that does not exist.
    BadIndex {
        /// The triangle.
        triangle: usize,
        /// The index it names.
        index: u32,
    },
    /// Triangle `triangle` has zero area.
    Degenerate {
        /// The triangle.
        triangle: usize,
    },
    /// The edge between vertices `a` and `b` belongs to `count` triangles, not two: the mesh is
    /// not closed (or not a manifold), so inside and outside are undefined.
    OpenEdge {
        /// One end.
        a: u32,
        /// The other end.
        b: u32,
        /// The triangles that share it.
        count: usize,
    },
    /// The grid's cell size is not a positive finite number.
    BadCell(f32),
    /// A Bevy `Mesh` that is not a triangle list.
    NotATriangleList,
    /// A Bevy `Mesh` without `Float32x3` positions.
    NoPositions,
    /// An OBJ file that cannot be read or parsed (the message names the file and the line).
    Obj(String),
    /// A Bevy `Mesh` whose vertex data went to the render world only (its `asset_usage` lacks
    /// `MAIN_WORLD`).
    NoMainWorldData,
    /// A scale with a zero or non-finite component.
    BadScale(Vec3),
    /// The grid would have more than [`MAX_GRID_NODES`] nodes.
    TooManyNodes {
        /// Nodes it would have.
        nodes: u64,
    },
    /// The grid would take more than [`MAX_BUILD_WORK`] node-triangle measurements.
    TooLarge {
        /// Grid nodes.
        nodes: u64,
        /// Triangles.
        triangles: u64,
    },
}

impl std::fmt::Display for MeshError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NoTriangles => write!(f, "mesh has no triangles"),
            Self::NotFinite { index } => write!(f, "mesh vertex {index} is not a finite point"),
            Self::BadIndex { triangle, index } => write!(f, "mesh triangle {triangle} names vertex {index}, which does not exist"),
            Self::Degenerate { triangle } => write!(f, "mesh triangle {triangle} has zero area"),
            Self::OpenEdge { a, b, count } => write!(f, "mesh edge {a}-{b} belongs to {count} triangles, not 2: the mesh is not closed"),
            Self::BadCell(c) => write!(f, "grid cell size must be positive, got {c}"),
            Self::NotATriangleList => write!(f, "mesh is not a triangle list"),
            Self::NoPositions => write!(f, "mesh has no Float32x3 positions"),
            Self::Obj(message) => write!(f, "OBJ mesh {message}"),
            Self::NoMainWorldData => write!(f, "mesh data is in the render world only: give the Mesh asset RenderAssetUsages::MAIN_WORLD"),
            Self::BadScale(s) => write!(f, "mesh scale {s} has a zero or non-finite component"),
            Self::TooManyNodes { nodes } => write!(f, "the distance grid would have {nodes} nodes, more than {MAX_GRID_NODES}: use a coarser cell"),
            Self::TooLarge { nodes, triangles } => {
                write!(f, "{nodes} grid nodes x {triangles} triangles exceed {MAX_BUILD_WORK} measurements: use a coarser cell or fewer triangles")
            }
        }
    }
}

impl std::error::Error for MeshError {}

impl TriangleMesh {
    /// The mesh of an axis-aligned box of half extents `half` about the origin (12 triangles,
    /// outward facing).
    pub fn cuboid(half: Vec3) -> Self {
        let vertices = (0..8).map(|k| Vec3::new([-half.x, half.x][k & 1], [-half.y, half.y][(k >> 1) & 1], [-half.z, half.z][k >> 2])).collect();
        let quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
        let triangles = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
        Self { vertices, triangles }
    }

    /// A prism: the convex polygon `profile` (in x-y, counter-clockwise) extruded from
    /// `z = -half_depth` to `half_depth` (a ramp, a wedge, a step; outward facing). A profile of
    /// fewer than three points gives no triangles ([`MeshError::NoTriangles`]).
    pub fn prism(profile: &[bevy::math::Vec2], half_depth: f32) -> Self {
        let n = profile.len() as u32;
        if n < 3 {
            return Self::default();
        }
        let vertices = [-half_depth, half_depth].iter().flat_map(|&z| profile.iter().map(move |p| Vec3::new(p.x, p.y, z))).collect();
        let mut triangles = Vec::new();
        // The caps as fans (the back one reversed), then two triangles per side.
        for k in 1..n.saturating_sub(1) {
            triangles.push([0, k + 1, k]);
            triangles.push([n, n + k, n + k + 1]);
        }
        for a in 0..n {
            let b = (a + 1) % n;
            triangles.push([a, b, b + n]);
            triangles.push([a, b + n, a + n]);
        }
        Self { vertices, triangles }
    }

    /// Checks the mesh (see [`MeshError`]).
    pub fn validate(&self) -> Result<(), MeshError> {
        if self.triangles.is_empty() {
            return Err(MeshError::NoTriangles);
        }
        if let Some(index) = self.vertices.iter().position(|v| !v.is_finite()) {
            return Err(MeshError::NotFinite { index });
        }
        let mut edges: HashMap<(u32, u32), usize> = HashMap::new();
        for (triangle, t) in self.triangles.iter().enumerate() {
            if let Some(&index) = t.iter().find(|&&i| i as usize >= self.vertices.len()) {
                return Err(MeshError::BadIndex { triangle, index });
            }
            let [a, b, c] = t.map(|i| self.vertices[i as usize]);
            if (b - a).cross(c - a).length_squared() == 0.0 {
                return Err(MeshError::Degenerate { triangle });
            }
            for (p, q) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
                *edges.entry((p.min(q), p.max(q))).or_default() += 1;
            }
        }
        let mut open: Vec<((u32, u32), usize)> = edges.into_iter().filter(|&(_, n)| n != 2).collect();
        open.sort();
        if let Some(&((a, b), count)) = open.first() {
            return Err(MeshError::OpenEdge { a, b, count });
        }
        Ok(())
    }

    /// The axis-aligned bounds of the vertices.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        self.vertices.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)))
    }

    /// The exact distance from `p` to the surface (unsigned).
    pub fn distance(&self, p: Vec3) -> f32 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.vertices[i as usize]);
                (closest_on_triangle(p, a, b, c) - p).length()
            })
            .fold(f32::INFINITY, f32::min)
    }

    /// The generalized winding number of the surface about `p` (about +-1 inside a closed mesh,
    /// 0 outside).
    pub fn winding_number(&self, p: Vec3) -> f32 {
        let sum: f64 = self
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| (self.vertices[i as usize] - p).as_dvec3());
                let (la, lb, lc) = (a.length(), b.length(), c.length());
                let det = a.dot(b.cross(c));
                let div = la * lb * lc + a.dot(b) * lc + a.dot(c) * lb + b.dot(c) * la;
                2.0 * det.atan2(div)
            })
            .sum();
        (sum / (4.0 * std::f64::consts::PI)) as f32
    }
}

/// The closest point to `p` on the triangle `abc` (Ericson, *Real-Time Collision Detection* 5.1.5).
pub fn closest_on_triangle(p: Vec3, a: Vec3, b: Vec3, c: Vec3) -> Vec3 {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

/// A signed distance field sampled at the nodes of a regular grid (negative inside).
#[derive(Clone, Debug, PartialEq)]
pub struct SdfGrid {
    /// The first node (m).
    pub origin: Vec3,
    /// Node spacing (m).
    pub cell: f32,
    /// Nodes along each axis (at least 2).
    pub dims: UVec3,
    /// Signed distances, x fastest, then y, then z.
    pub values: Vec<f32>,
}

impl SdfGrid {
    /// Samples `mesh` (validated) on a grid of spacing `cell` over its bounds grown by `pad` on
    /// every side (the band the water can reach: at least the kernel support and the contact
    /// margin beyond the surface).
    pub fn build(mesh: &TriangleMesh, cell: f32, pad: f32) -> Result<Self, MeshError> {
        mesh.validate()?;
        if !(cell.is_finite() && cell > 0.0) {
            return Err(MeshError::BadCell(cell));
        }
        let pad = if pad.is_finite() { pad.max(0.0) } else { 0.0 };
        let (lo, hi) = mesh.bounds();
        let origin = lo - Vec3::splat(pad);
        let nodes_per_axis = ((hi - lo + Vec3::splat(2.0 * pad)) / cell).ceil() + Vec3::ONE;
        let dims = nodes_per_axis.max(Vec3::splat(2.0)).as_uvec3();
        let nodes = dims.x as u64 * dims.y as u64 * dims.z as u64;
        let triangles = mesh.triangles.len() as u64;
        if nodes > MAX_GRID_NODES {
            return Err(MeshError::TooManyNodes { nodes });
        }
        if nodes.saturating_mul(triangles) > MAX_BUILD_WORK {
            return Err(MeshError::TooLarge { nodes, triangles });
        }
        let values = (0..nodes as usize)
            .into_par_iter()
            .map(|k| {
                let (i, j, l) = (k as u32 % dims.x, (k as u32 / dims.x) % dims.y, k as u32 / (dims.x * dims.y));
                let p = origin + Vec3::new(i as f32, j as f32, l as f32) * cell;
                let d = mesh.distance(p);
                if mesh.winding_number(p).abs() > 0.5 { -d } else { d }
            })
            .collect();
        Ok(Self { origin, cell, dims, values })
    }

    fn at(&self, i: u32, j: u32, l: u32) -> f32 {
        self.values[(i + self.dims.x * (j + self.dims.y * l)) as usize]
    }

    /// The far corner of the grid (m).
    pub fn max(&self) -> Vec3 {
        self.origin + (self.dims - UVec3::ONE).as_vec3() * self.cell
    }

    /// The signed distance at `p` and the outward unit normal: trilinear inside the grid, the
    /// normal the gradient of that field; beyond the grid the distance at the nearest point of its
    /// box plus the distance to it, the normal pointing away from the box.
    pub fn sample(&self, p: Vec3) -> (f32, Vec3) {
        let q = p.clamp(self.origin, self.max());
        let local = (q - self.origin) / self.cell;
        let base = local.floor().as_uvec3().min(self.dims - UVec3::splat(2));
        let t = local - base.as_vec3();
        let (i, j, l) = (base.x, base.y, base.z);
        let c = |di: u32, dj: u32, dl: u32| self.at(i + di, j + dj, l + dl);
        let lerp = |a: f32, b: f32, s: f32| a + (b - a) * s;
        // Along x on the four edges, then y, then z.
        let (x00, x10, x01, x11) = (lerp(c(0, 0, 0), c(1, 0, 0), t.x), lerp(c(0, 1, 0), c(1, 1, 0), t.x), lerp(c(0, 0, 1), c(1, 0, 1), t.x), lerp(c(0, 1, 1), c(1, 1, 1), t.x));
        let (y0, y1) = (lerp(x00, x10, t.y), lerp(x01, x11, t.y));
        let d = lerp(y0, y1, t.z);
        let gx = lerp(lerp(c(1, 0, 0) - c(0, 0, 0), c(1, 1, 0) - c(0, 1, 0), t.y), lerp(c(1, 0, 1) - c(0, 0, 1), c(1, 1, 1) - c(0, 1, 1), t.y), t.z);
        let gy = lerp(x10 - x00, x11 - x01, t.z);
        let gz = y1 - y0;
        let gradient = Vec3::new(gx, gy, gz) / self.cell;
        let outside = p - q;
        let gap = outside.length();
        if gap > 0.0 {
            return (d + gap, outside / gap);
        }
        (d, gradient.try_normalize().unwrap_or(Vec3::Y))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn meshes_are_checked() {
        let cube = TriangleMesh::cuboid(Vec3::new(0.1, 0.2, 0.3));
        assert_eq!(cube.validate(), Ok(()));
        assert_eq!(TriangleMesh::default().validate(), Err(MeshError::NoTriangles));
        let mut open = cube.clone();
        open.triangles.pop();
        let e = open.validate().unwrap_err();
        assert!(matches!(e, MeshError::OpenEdge { count: 1, .. }) && e.to_string().contains("not closed"), "{e}");
        let mut bad = cube.clone();
        bad.triangles[3][1] = 99;
        assert_eq!(bad.validate(), Err(MeshError::BadIndex { triangle: 3, index: 99 }));
        let mut nan = cube.clone();
        nan.vertices[5].y = f32::NAN;
        assert_eq!(nan.validate(), Err(MeshError::NotFinite { index: 5 }));
        let mut flat = cube.clone();
        flat.vertices[1] = flat.vertices[0];
        assert!(matches!(flat.validate(), Err(MeshError::Degenerate { .. })));
        assert_eq!(SdfGrid::build(&cube, 0.0, 0.1), Err(MeshError::BadCell(0.0)));
        assert!(matches!(SdfGrid::build(&cube, 1e-4, 0.1), Err(MeshError::TooManyNodes { .. })));
        // 796 triangles (a 200-sided prism) at 8e6 nodes: too much work, though the grid would fit.
        let round: Vec<bevy::math::Vec2> = (0..200).map(|k| 0.1 * bevy::math::Vec2::from_angle(k as f32 * std::f32::consts::TAU / 200.0)).collect();
        assert!(matches!(SdfGrid::build(&TriangleMesh::prism(&round, 0.1), 2e-3, 0.1), Err(MeshError::TooLarge { .. })));
    }

    #[test]
    fn winding_number_and_distance_of_a_closed_box() {
        let half = Vec3::new(0.1, 0.2, 0.3);
        let cube = TriangleMesh::cuboid(half);
        assert!((cube.winding_number(Vec3::new(0.02, -0.1, 0.2)).abs() - 1.0).abs() < 1e-4);
        assert!(cube.winding_number(Vec3::new(0.15, 0.0, 0.0)).abs() < 1e-4);
        // Reversed triangles: the opposite sign, the same inside.
        let mut flipped = cube.clone();
        flipped.triangles.iter_mut().for_each(|t| t.swap(1, 2));
        assert!((flipped.winding_number(Vec3::ZERO) + cube.winding_number(Vec3::ZERO)).abs() < 1e-5);
        assert!((cube.distance(Vec3::new(0.0, 0.0, 0.5)) - 0.2).abs() < 1e-6);
        assert!((cube.distance(Vec3::new(0.2, 0.3, 0.0)) - 2f32.sqrt() * 0.1).abs() < 1e-6);
        assert!((cube.distance(Vec3::new(0.05, 0.0, 0.0)) - 0.05).abs() < 1e-6);
        // A ramp (a right-triangle prism): closed, outward facing (winding +1 inside), and its
        // slope where it should be.
        let ramp = TriangleMesh::prism(&[bevy::math::Vec2::new(-0.1, 0.0), bevy::math::Vec2::new(0.1, 0.0), bevy::math::Vec2::new(0.1, 0.1)], 0.05);
        assert_eq!((ramp.validate(), ramp.triangles.len()), (Ok(()), 8));
        assert!((ramp.winding_number(Vec3::new(0.05, 0.02, 0.0)) - 1.0).abs() < 1e-4);
        assert!(ramp.winding_number(Vec3::new(-0.05, 0.04, 0.0)).abs() < 1e-4, "above the slope");
        assert!((ramp.distance(Vec3::new(0.0, 0.1, 0.0)) - 0.1 / 5f32.sqrt()).abs() < 1e-5);
        assert_eq!(TriangleMesh::prism(&[bevy::math::Vec2::ZERO, bevy::math::Vec2::X], 0.1).validate(), Err(MeshError::NoTriangles));
    }

    /// The grid of a box reads back the box's exact signed distance: to the cell's interpolation
    /// error near edges, exactly (to round-off) on the faces' flat parts, with the face normals.
    #[test]
    fn a_box_grid_reads_back_the_box_distance() {
        let half = Vec3::new(0.1, 0.2, 0.3);
        let cell = 0.02;
        let grid = SdfGrid::build(&TriangleMesh::cuboid(half), cell, 0.05).unwrap();
        let exact = |p: Vec3| {
            let q = p.abs() - half;
            let outside = q.max(Vec3::ZERO).length();
            outside + q.max_element().min(0.0)
        };
        let mut worst = 0.0f32;
        for k in 0..400 {
            let f = k as f32;
            let p = Vec3::new((f * 0.37).sin() * 0.14, (f * 0.61).cos() * 0.24, (f * 0.13).sin() * 0.34);
            let (d, n) = grid.sample(p);
            worst = worst.max((d - exact(p)).abs());
            assert!((n.length() - 1.0).abs() < 1e-4);
        }
        println!("box grid: worst distance error {worst:e} m over 400 points, cell {cell} m");
        assert!(worst < 0.5 * cell, "worst error {worst} m at cell {cell}");
        // On a face, away from the edges: exact, the normal the face's.
        let (d, n) = grid.sample(Vec3::new(0.0, 0.0, 0.31));
        assert!((d - 0.01).abs() < 1e-5 && (n - Vec3::Z).length() < 1e-4, "{d} {n}");
        let (d, n) = grid.sample(Vec3::new(0.0, -0.19, 0.0));
        assert!((d + 0.01).abs() < 1e-5 && (n + Vec3::Y).length() < 1e-4, "{d} {n}");
        // Beyond the grid: the distance grows with the gap, pointing away.
        let (d, n) = grid.sample(Vec3::new(1.0, 0.0, 0.0));
        assert!((d - 0.9).abs() < 1e-4 && (n - Vec3::X).length() < 1e-4, "{d} {n}");
    }
}
