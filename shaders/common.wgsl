// Types and functions shared by every pass: the mirror of src/particle.rs and src/kernel.rs.
// Prepended to each pass's source by src/sim/shader.rs.

// Mirror of `Particle` (src/particle.rs): 48 bytes.
struct Particle {
    position: vec3<f32>,
    mass: f32,
    velocity: vec3<f32>,
    density: f32,
    h: f32,
    flags: u32,
    pad0: u32,
    pad1: u32,
}

// Bits of Particle.flags (ParticleFlags).
const FLAG_SURFACE: u32 = 1u;
const FLAG_INNER: u32 = 2u;
const FLAG_SPLIT: u32 = 4u;
const FLAG_MERGED: u32 = 8u;

// Mirror of `GpuBucketGrid` (src/sim/bin.rs): the bucket grid of the domain.
struct BucketGrid {
    origin: vec3<f32>,
    // 1 / s
    inv_cell: f32,
    dims: vec3<u32>,
    // Particles at or above this mass keep their closest voxel (AdaptiveParams.max_mass).
    merge_cap: f32,
}

// Closest voxel: floor((x - origin) / s + 0.5), clamped into the grid (BucketGrid::closest).
fn closest_voxel(grid: BucketGrid, x: vec3<f32>) -> vec3<u32> {
    let v = floor((x - grid.origin) * grid.inv_cell + vec3<f32>(0.5));
    return vec3<u32>(clamp(v, vec3<f32>(0.0), vec3<f32>(grid.dims - vec3<u32>(1u))));
}

// Closest voxel with even coordinates (BucketGrid::closest_even).
fn closest_even_voxel(grid: BucketGrid, x: vec3<f32>) -> vec3<u32> {
    let v = floor((x - grid.origin) * (0.5 * grid.inv_cell) + vec3<f32>(0.5)) * 2.0;
    let max_even = (grid.dims - vec3<u32>(1u)) / 2u * 2u;
    return vec3<u32>(clamp(v, vec3<f32>(0.0), vec3<f32>(max_even)));
}

fn voxel_linear(grid: BucketGrid, v: vec3<u32>) -> u32 {
    return v.x + grid.dims.x * (v.y + grid.dims.y * v.z);
}

// The voxel a particle is binned to (reference::bin::voxel_of).
fn voxel_of(grid: BucketGrid, p: Particle) -> u32 {
    if (p.flags & FLAG_INNER) != 0u && p.mass < grid.merge_cap {
        return voxel_linear(grid, closest_even_voxel(grid, p.position));
    }
    return voxel_linear(grid, closest_voxel(grid, p.position));
}

// Linear workgroup index of a 2-D dispatch.
fn linear_workgroup(wg: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wg.x + wg.y * nwg.x;
}
