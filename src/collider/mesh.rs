//! **Mesh colliders** ([`ColliderShape::Mesh`](super::ColliderShape::Mesh)): a closed triangle
//! mesh for level geometry, from raw triangles (scene files) or a Bevy `Mesh`
//! ([`ColliderMesh::from_mesh`]), sampled once into a signed distance grid
//! ([`crate::sdf::SdfGrid`]) that both engines read: the CPU reference through
//! [`ColliderMesh::sample`], the GPU from the `sdf` words of `ColliderSet`
//! (`shaders/collider.wgsl`, `mesh_distance`), the same trilinear reads in the same `f32` order.
//! `docs/architecture.md`, "Triangle meshes", says why a grid and how the volume boundary reads it.
//!
//! The mesh is shared ([`Arc`]): cloning a collider (every frame, every pose) copies a pointer, and
//! the GPU uploads a mesh's grid only when the set of meshes changes.

use std::cell::RefCell;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use bevy::math::Vec3;
use bevy::reflect::{Reflect, ReflectDeserialize, ReflectSerialize};
use serde::{Deserialize, Serialize};

use crate::sdf::{MeshError, SdfGrid, TriangleMesh};

/// How far the distance grid reaches beyond the mesh's bounds, in cells (at a cell of the
/// particle spacing `dx`, 4 `dx`: beyond the kernel support `2h ~ 2.6 dx` of a base particle,
/// not that of a merged one, nor at a finer cell; past the grid the distance is an upper bound
/// that grows with the gap, exact straight out from a face of the grid's box, so near the mesh's
/// corners such a particle counts a little less solid than there is, see [`SdfGrid::sample`]).
pub const MESH_BAND_CELLS: f32 = 4.0;

/// Words before a mesh's grid values in `ColliderSet::sdf` (WGSL): the origin (3), the cell, the
/// node counts (3, as `u32` bits) and one word of padding.
pub const MESH_HEADER_WORDS: usize = 8;

/// A closed triangle mesh as a collider shape, with its signed distance grid (shared: clones are
/// cheap). Made by [`ColliderMesh::new`], [`ColliderMesh::from_mesh`] or
/// [`ColliderMesh::from_obj`]. In a scene file written as its triangles and cell,
/// `Mesh((vertices: [(x, y, z), ...], triangles: [(0, 1, 2), ...], cell: 0.01))`, or as a
/// Wavefront OBJ file, `Mesh((obj: Some("ramp.obj"), cell: 0.01))` (a relative path is taken from the
/// scene file's folder, `SceneDescription::load`, else from the working directory, and recorded
/// resolved); the grid is built as the file is read.
#[derive(Clone, Reflect, Serialize, Deserialize)]
#[reflect(opaque)]
#[reflect(Debug, PartialEq, Clone, Serialize, Deserialize)]
#[serde(try_from = "MeshSource", into = "MeshSource")]
pub struct ColliderMesh(Arc<MeshData>);

struct MeshData {
    mesh: TriangleMesh,
    cell: f32,
    grid: SdfGrid,
    radius: f32,
    /// The OBJ file it was read from (a scene file records the path, not the triangles).
    source: Option<PathBuf>,
}

/// What a scene file holds of a [`ColliderMesh`]: the triangles, or an OBJ file's path.
#[derive(Serialize, Deserialize)]
struct MeshSource {
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    vertices: Vec<Vec3>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    triangles: Vec<[u32; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    obj: Option<PathBuf>,
    cell: f32,
}

thread_local! {
    /// The folder relative OBJ paths are read from while a scene file is parsed.
    static MESH_DIR: RefCell<Option<PathBuf>> = const { RefCell::new(None) };
}

/// Runs `f` (a scene file's parse) with relative OBJ paths taken from `dir`.
pub(crate) fn with_mesh_dir<T>(dir: &Path, f: impl FnOnce() -> T) -> T {
    let previous = MESH_DIR.with(|d| d.replace(Some(dir.to_path_buf())));
    let out = f();
    MESH_DIR.with(|d| *d.borrow_mut() = previous);
    out
}

impl TryFrom<MeshSource> for ColliderMesh {
    type Error = MeshError;
    fn try_from(s: MeshSource) -> Result<Self, MeshError> {
        match s.obj {
            // A scene file is text: a path that is not UTF-8 could not be written back.
            Some(path) if path.to_str().is_none() => Err(MeshError::Obj(format!("{}: the path is not UTF-8", path.display()))),
            Some(path) => {
                if !s.vertices.is_empty() || !s.triangles.is_empty() {
                    return Err(MeshError::Obj(format!("{}: a mesh is given by its triangles or an OBJ file, not both", path.display())));
                }
                let path = match MESH_DIR.with(|d| d.borrow().clone()) {
                    Some(dir) if path.is_relative() => dir.join(path),
                    _ => path,
                };
                ColliderMesh::from_obj(&std::path::absolute(&path).unwrap_or(path), s.cell)
            }
            None => ColliderMesh::new(TriangleMesh { vertices: s.vertices, triangles: s.triangles }, s.cell),
        }
    }
}

impl From<ColliderMesh> for MeshSource {
    fn from(m: ColliderMesh) -> Self {
        match &m.0.source {
            Some(path) => Self { vertices: Vec::new(), triangles: Vec::new(), obj: Some(path.clone()), cell: m.0.cell },
            None => Self { vertices: m.0.mesh.vertices.clone(), triangles: m.0.mesh.triangles.clone(), obj: None, cell: m.0.cell },
        }
    }
}

impl std::fmt::Debug for ColliderMesh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let d = self.0.grid.dims;
        write!(f, "ColliderMesh({} triangles, cell {} m, grid {}x{}x{})", self.0.mesh.triangles.len(), self.0.cell, d.x, d.y, d.z)
    }
}

impl PartialEq for ColliderMesh {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.0, &other.0) || (self.0.cell == other.0.cell && self.0.mesh == other.0.mesh)
    }
}

impl ColliderMesh {
    /// Checks `mesh` (closed, finite, no zero-area triangle: [`MeshError`]) and samples its signed
    /// distance on a grid of spacing `cell` (m; at most the particle spacing: the interpolation
    /// rounds edges and corners by about a quarter cell) reaching [`MESH_BAND_CELLS`] cells beyond
    /// it. Costs nodes x triangles distance measurements (rayon; at most
    /// [`crate::sdf::MAX_BUILD_WORK`]).
    pub fn new(mesh: TriangleMesh, cell: f32) -> Result<Self, MeshError> {
        Self::build(mesh, cell, None)
    }

    fn build(mesh: TriangleMesh, cell: f32, source: Option<PathBuf>) -> Result<Self, MeshError> {
        let grid = SdfGrid::build(&mesh, cell, MESH_BAND_CELLS * cell)?;
        let radius = mesh.vertices.iter().map(|v| v.length()).fold(0.0, f32::max);
        Ok(Self(Arc::new(MeshData { mesh, cell, grid, radius, source })))
    }

    /// A Wavefront OBJ file's mesh (its `v` and `f` lines; polygons split into fans; texture and
    /// normal indices ignored; negative indices count back from the last vertex), coincident
    /// vertices welded as in [`ColliderMesh::from_mesh`]. Errors name the file and the line.
    pub fn from_obj(path: &Path, cell: f32) -> Result<Self, MeshError> {
        let text = std::fs::read_to_string(path).map_err(|e| MeshError::Obj(format!("cannot read {}: {e}", path.display())))?;
        let (points, indices) = parse_obj(&text).map_err(|e| MeshError::Obj(format!("{}: {e}", path.display())))?;
        Self::build(weld(&points, &indices), cell, Some(path.to_path_buf()))
    }

    /// The OBJ file the mesh was read from, if any.
    pub fn source(&self) -> Option<&Path> {
        self.0.source.as_deref()
    }

    /// A Bevy `Mesh` (a triangle list with `Float32x3` positions, indexed or not) as a collider:
    /// vertices at the same position (to a millionth of the mesh's size) are welded, since Bevy's
    /// meshes repeat a corner for each face's normal, and triangles that the weld collapses are
    /// dropped; the result must be closed. A mesh whose data went to the render world only
    /// (`RenderAssetUsages::RENDER_WORLD`) is refused ([`MeshError::NoMainWorldData`]).
    pub fn from_mesh(mesh: &bevy::mesh::Mesh, cell: f32) -> Result<Self, MeshError> {
        Self::from_scaled_mesh(mesh, Vec3::ONE, cell)
    }

    /// [`ColliderMesh::from_mesh`] with the positions multiplied by `scale` (an entity's scale; every
    /// component finite and non-zero, else [`MeshError::BadScale`]).
    pub fn from_scaled_mesh(mesh: &bevy::mesh::Mesh, scale: Vec3, cell: f32) -> Result<Self, MeshError> {
        use bevy::mesh::{Indices, MeshAccessError, PrimitiveTopology, VertexAttributeValues};
        if !(scale.is_finite() && scale.cmpne(Vec3::ZERO).all()) {
            return Err(MeshError::BadScale(scale));
        }
        if mesh.primitive_topology() != PrimitiveTopology::TriangleList {
            return Err(MeshError::NotATriangleList);
        }
        let extracted = |_: MeshAccessError| MeshError::NoMainWorldData;
        let Some(VertexAttributeValues::Float32x3(positions)) = mesh.try_attribute_option(bevy::mesh::Mesh::ATTRIBUTE_POSITION).map_err(extracted)? else {
            return Err(MeshError::NoPositions);
        };
        let indices: Vec<u32> = match mesh.try_indices_option().map_err(extracted)? {
            Some(Indices::U16(i)) => i.iter().map(|&k| k as u32).collect(),
            Some(Indices::U32(i)) => i.clone(),
            None => (0..positions.len() as u32).collect(),
        };
        let points: Vec<Vec3> = positions.iter().map(|&p| scale * Vec3::from(p)).collect();
        Self::new(weld(&points, &indices), cell)
    }

    /// The triangles as a flat-shaded Bevy `Mesh` (to draw the collider).
    pub fn to_mesh(&self) -> bevy::mesh::Mesh {
        use bevy::mesh::{Indices, Mesh, PrimitiveTopology};
        let m = &self.0.mesh;
        Mesh::new(PrimitiveTopology::TriangleList, bevy::asset::RenderAssetUsages::default())
            .with_inserted_attribute(Mesh::ATTRIBUTE_POSITION, m.vertices.iter().map(|v| v.to_array()).collect::<Vec<_>>())
            .with_inserted_indices(Indices::U32(m.triangles.iter().flatten().copied().collect()))
            .with_duplicated_vertices()
            .with_computed_flat_normals()
    }

    /// The signed distance (m, negative inside) of `p` in the mesh's frame and the outward normal,
    /// read from the grid ([`SdfGrid::sample`]).
    pub fn sample(&self, p: Vec3) -> (f32, Vec3) {
        self.0.grid.sample(p)
    }

    /// Whether `p` (mesh frame) is inside the mesh itself, by its winding number (exact, slow: for
    /// tests and checks, not for the steps).
    pub fn contains_exactly(&self, p: Vec3) -> bool {
        self.0.mesh.winding_number(p).abs() > 0.5
    }

    /// The triangles.
    pub fn mesh(&self) -> &TriangleMesh {
        &self.0.mesh
    }

    /// The distance grid.
    pub fn grid(&self) -> &SdfGrid {
        &self.0.grid
    }

    /// The grid's cell (m).
    pub fn cell(&self) -> f32 {
        self.0.cell
    }

    /// The radius about the frame's origin of a ball holding every vertex (m).
    pub fn bounding_radius(&self) -> f32 {
        self.0.radius
    }

    /// Whether `self` and `other` share one grid (the GPU uploads each shared grid once).
    pub fn same_grid(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }

    /// The words this mesh takes in `ColliderSet::sdf`: [`MESH_HEADER_WORDS`] then the values.
    pub fn gpu_words(&self) -> Vec<u32> {
        let g = &self.0.grid;
        let mut words = Vec::with_capacity(MESH_HEADER_WORDS + g.values.len());
        words.extend(g.origin.to_array().map(f32::to_bits));
        words.push(g.cell.to_bits());
        words.extend(g.dims.to_array());
        words.push(0);
        words.extend(g.values.iter().map(|v| v.to_bits()));
        words
    }
}

/// The vertices and the triangles' 0-based indices of an OBJ text.
fn parse_obj(text: &str) -> Result<(Vec<Vec3>, Vec<u32>), String> {
    let (mut points, mut indices) = (Vec::new(), Vec::new());
    for (n, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        match words.next() {
            Some("v") => {
                let xyz: Vec<f32> = words.take(3).map(str::parse).collect::<Result<_, _>>().map_err(|e| format!("line {}: {e}", n + 1))?;
                if xyz.len() != 3 {
                    return Err(format!("line {}: a vertex needs three coordinates", n + 1));
                }
                points.push(Vec3::new(xyz[0], xyz[1], xyz[2]));
            }
            Some("f") => {
                let mut face = Vec::new();
                for w in words {
                    let first = w.split('/').next().unwrap_or("");
                    let k: i64 = first.parse().map_err(|e| format!("line {}: {e}", n + 1))?;
                    let index = if k < 0 { points.len() as i64 + k } else { k - 1 };
                    if index < 0 || index >= points.len() as i64 {
                        return Err(format!("line {}: vertex {k} does not exist", n + 1));
                    }
                    face.push(index as u32);
                }
                if face.len() < 3 {
                    return Err(format!("line {}: a face needs three vertices", n + 1));
                }
                for k in 1..face.len() - 1 {
                    indices.extend([face[0], face[k], face[k + 1]]);
                }
            }
            _ => {}
        }
    }
    Ok((points, indices))
}

/// The mesh of `points` and the index triples in `indices` with coincident points welded and the
/// triangles the weld collapses dropped.
fn weld(points: &[Vec3], indices: &[u32]) -> TriangleMesh {
    // The bounds of the finite points (a NaN or infinite one is left for validate() to name).
    let (lo, hi) = points.iter().filter(|v| v.is_finite()).fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (Vec3::ZERO, Vec3::ONE) };
    let quantum = ((hi - lo).max_element() * 1e-6).max(f32::MIN_POSITIVE);
    let mut ids: HashMap<[i64; 3], u32> = HashMap::new();
    let mut vertices = Vec::new();
    let remap: Vec<u32> = points
        .iter()
        .map(|p| {
            // A non-finite point keeps its own vertex: validate() names it.
            let key = if p.is_finite() { ((*p - lo) / quantum).round().as_i64vec3().to_array() } else { [i64::MIN, vertices.len() as i64, 0] };
            *ids.entry(key).or_insert_with(|| {
                vertices.push(*p);
                vertices.len() as u32 - 1
            })
        })
        .collect();
    let triangles = indices
        .chunks_exact(3)
        .map(|t| t.iter().map(|&i| remap.get(i as usize).copied().unwrap_or(u32::MAX)).collect::<Vec<_>>())
        .filter(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2])
        .map(|t| [t[0], t[1], t[2]])
        .collect();
    TriangleMesh { vertices, triangles }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bevy_cuboid_mesh_is_welded_closed_and_matches_the_box() {
        use bevy::math::primitives::{Cuboid, Sphere};
        use bevy::mesh::{MeshBuilder, Meshable};
        let half = Vec3::new(0.1, 0.05, 0.08);
        let mesh = Cuboid::from_size(2.0 * half).mesh().build();
        let collider = ColliderMesh::from_mesh(&mesh, 0.01).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!((collider.mesh().vertices.len(), collider.mesh().triangles.len()), (8, 12));
        // Drawn back as a Bevy mesh, it welds to the same collider.
        assert_eq!(ColliderMesh::from_mesh(&collider.to_mesh(), 0.01).unwrap().mesh().triangles.len(), 12);
        let (d, n) = collider.sample(Vec3::new(0.0, 0.07, 0.0));
        assert!((d - 0.02).abs() < 1e-5 && (n - Vec3::Y).length() < 1e-4, "{d} {n}");
        assert!(collider.contains_exactly(Vec3::new(0.09, 0.0, 0.0)) && !collider.contains_exactly(Vec3::new(0.11, 0.0, 0.0)));
        assert!((collider.bounding_radius() - half.length()).abs() < 1e-6);
        // An ico sphere: its grid reads the ball's distance to a fraction of a cell.
        let ball = ColliderMesh::from_mesh(&Sphere::new(0.1).mesh().ico(3).unwrap(), 0.01).unwrap_or_else(|e| panic!("{e}"));
        for p in [Vec3::new(0.13, 0.0, 0.0), Vec3::new(0.0, -0.05, 0.02), Vec3::new(0.05, 0.05, 0.05)] {
            let (d, _) = ball.sample(p);
            assert!((d - (p.length() - 0.1)).abs() < 0.003, "{p}: {d}");
        }
        // Not a triangle list, no positions, an open mesh: refused with the reason.
        // Scaled (an entity's scale), and a degenerate scale refused.
        let scaled = ColliderMesh::from_scaled_mesh(&Cuboid::new(1.0, 1.0, 1.0).mesh().build(), Vec3::new(0.2, 0.1, 0.16), 0.01).unwrap();
        assert!((scaled.sample(Vec3::new(0.0, 0.07, 0.0)).0 - 0.02).abs() < 1e-5);
        assert!(matches!(ColliderMesh::from_scaled_mesh(&mesh, Vec3::new(1.0, 0.0, 1.0), 0.01), Err(MeshError::BadScale(_))));
        // A mesh whose data went to the render world only: refused, not a panic.
        let mut gone = mesh.clone();
        gone.take_gpu_data().unwrap();
        assert_eq!(ColliderMesh::from_mesh(&gone, 0.01).unwrap_err(), MeshError::NoMainWorldData);
        let lines = bevy::mesh::Mesh::new(bevy::mesh::PrimitiveTopology::LineList, Default::default());
        assert_eq!(ColliderMesh::from_mesh(&lines, 0.01).unwrap_err(), MeshError::NotATriangleList);
        let empty = bevy::mesh::Mesh::new(bevy::mesh::PrimitiveTopology::TriangleList, Default::default());
        assert_eq!(ColliderMesh::from_mesh(&empty, 0.01).unwrap_err(), MeshError::NoPositions);
        // An infinite vertex is named as such (not lost in the weld).
        let mut infinite = TriangleMesh::cuboid(half);
        infinite.vertices[2].x = f32::INFINITY;
        let indices: Vec<u32> = infinite.triangles.iter().flatten().copied().collect();
        assert_eq!(ColliderMesh::new(weld(&infinite.vertices, &indices), 0.01).unwrap_err(), MeshError::NotFinite { index: 2 });
        let mut open = TriangleMesh::cuboid(half);
        open.triangles.truncate(10);
        assert!(matches!(ColliderMesh::new(open, 0.01), Err(MeshError::OpenEdge { .. })));
    }

    #[test]
    fn a_mesh_round_trips_through_ron_and_bad_ones_are_refused() {
        let m = ColliderMesh::new(TriangleMesh::cuboid(Vec3::splat(0.1)), 0.02).unwrap();
        let text = ron::to_string(&m).unwrap();
        let back: ColliderMesh = ron::from_str(&text).unwrap();
        assert_eq!(back, m);
        assert!(!back.same_grid(&m) && m.clone().same_grid(&m));
        let words = m.gpu_words();
        let d = m.grid().dims;
        assert_eq!(words.len(), MESH_HEADER_WORDS + (d.x * d.y * d.z) as usize);
        assert_eq!(f32::from_bits(words[3]), 0.02);
        let bad = "(vertices: [(0, 0, 0), (1, 0, 0), (0, 1, 0)], triangles: [(0, 1, 2)], cell: 0.1)";
        let e = ron::from_str::<ColliderMesh>(bad).unwrap_err().to_string();
        assert!(e.contains("not closed"), "{e}");
        let e = ron::from_str::<ColliderMesh>("(vertices: [], triangles: [], cell: 0.1)").unwrap_err().to_string();
        assert!(e.contains("no triangles"), "{e}");
    }

    #[test]
    fn an_obj_file_becomes_a_mesh_and_scene_files_record_its_path() {
        let dir = std::env::temp_dir().join(format!("sph-obj-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // A unit-ish box as quads with texture/normal indices, one face with negative indices.
        let obj = "# a box\nv -0.1 -0.1 -0.1\nv 0.1 -0.1 -0.1\nv -0.1 0.1 -0.1\nv 0.1 0.1 -0.1\nv -0.1 -0.1 0.1\nv 0.1 -0.1 0.1\nv -0.1 0.1 0.1\nv 0.1 0.1 0.1\n\
                   f 1/1/1 3/1/1 4/1/1 2/1/1\nf 5 6 8 7\nf 1 2 6 5\nf 3 7 8 4\nf 1 5 7 3\nf -7 -5 -1 -3\n";
        std::fs::write(dir.join("box.obj"), obj).unwrap();
        let m = ColliderMesh::from_obj(&dir.join("box.obj"), 0.02).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(m.mesh().triangles.len(), 12);
        let (d, _) = m.sample(Vec3::new(0.0, 0.15, 0.0));
        assert!((d - 0.05).abs() < 1e-5, "{d}");
        // In RON, relative to the folder given (a scene file's), recorded resolved.
        let parsed: ColliderMesh = with_mesh_dir(&dir, || ron::from_str("(obj: Some(\"box.obj\"), cell: 0.02)")).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(parsed, m);
        assert_eq!(parsed.source(), Some(dir.join("box.obj").as_path()));
        let text = ron::to_string(&parsed).unwrap();
        assert!(text.contains("box.obj") && !text.contains("triangles"), "{text}");
        // Bad files: named, with the line.
        std::fs::write(dir.join("bad.obj"), "v 0 0 0\nv 1 0 0\nf 1 2 9\n").unwrap();
        let e = ColliderMesh::from_obj(&dir.join("bad.obj"), 0.02).unwrap_err().to_string();
        assert!(e.contains("bad.obj") && e.contains("line 3"), "{e}");
        let e = ColliderMesh::from_obj(&dir.join("missing.obj"), 0.02).unwrap_err().to_string();
        assert!(e.contains("cannot read") && e.contains("missing.obj"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
