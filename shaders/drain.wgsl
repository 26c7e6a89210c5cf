// Drains (twin of src/drain.rs; driver: src/sim/split.rs): regions that remove the particles
// entering them, in the split pass. Prepended to split.wgsl.

// Mirror of `GpuDrain` (src/sim/split.rs): 32 bytes.
struct Drain {
    centre: vec3<f32>,
    // DRAIN_CUBOID or DRAIN_SPHERE.
    kind: u32,
    half_extents: vec3<f32>,
    radius: f32,
}

// Mirror of `GpuDrainSet`: the drains of the simulation (a uniform: at most MAX_DRAINS).
struct DrainSet {
    count: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
    items: array<Drain, MAX_DRAINS>,
}

// FluidDrain::contains: the same f32 operations, boundaries included.
fn drain_contains(d: Drain, x: vec3<f32>) -> bool {
    let r = x - d.centre;
    if d.kind == DRAIN_CUBOID {
        return all(abs(r) <= d.half_extents);
    }
    return dot(r, r) <= d.radius * d.radius;
}

fn drained(drains: DrainSet, x: vec3<f32>) -> bool {
    for (var k = 0u; k < drains.count; k++) {
        if drain_contains(drains.items[k], x) {
            return true;
        }
    }
    return false;
}
