// The render grid (paper section 6.2; driver: src/render/grid.rs): the metaballs of the surface
// list sorted into a uniform grid of cells, each cell listing every metaball whose support sphere
// S_p (radius r_s = c1 h) overlaps it, through a hashed table of buckets (render_cells.wgsl: its
// size follows the particles, not the box). The fragment shader (metaball.wgsl) walks this grid
// along each ray, so a pixel only ever looks at the metaballs near its ray, and the field F at a
// point is the sum over the bucket of the one cell that contains it (items of other cells in that
// bucket lie outside their support there and add nothing; no item is listed twice in a bucket).
//
//   collect_items   items 0..S = vec4(position, r) of the S entries of the surface list, then the
//                   non-surface particles touching a wall of the domain (the water's visible face
//                   against a transparent tank wall: wall neighbours are mirrored in the
//                   simulation, so they are never classified surface); debug view: every particle
//   count_items     counts[b] += 1 for every bucket b of a cell the sphere of item i overlaps
//                   (once per bucket: two cells of the item in one bucket count once); the
//                   items' bounding box into render_state[4..10] (the material casts its rays
//                   only through it: their cost follows the water, not the box)
//   (scan.wgsl)     exclusive prefix sum of counts: counts[b] = first entry of bucket b,
//                   counts[buckets] = total
//   scatter_items   entries[counts[b] + fill[b]++] = i (entries past max_entries are dropped and
//                   counted in render_state[1]); render_state[0] = items
//
// render_state (RENDER_STATE_WORDS words): [items, dropped entries, wall-contact items, 0,
// bounds lo (3, as ~ordered_bits), bounds hi (3, as ordered_bits), 0, 0].

// struct RenderGrid and render_bucket: shaders/render_cells.wgsl (compiled in front of this file).

@group(0) @binding(0) var<uniform> grid: RenderGrid;
@group(0) @binding(1) var<storage, read> state: array<u32>;
@group(0) @binding(2) var<storage, read> surface: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> particles: array<ParticleRecord>;
@group(0) @binding(4) var<storage, read_write> items: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read_write> item_flags: array<u32>;
@group(0) @binding(6) var<storage, read_write> counts: array<atomic<u32>>;
@group(0) @binding(7) var<storage, read_write> fill: array<atomic<u32>>;
@group(0) @binding(8) var<storage, read_write> entries: array<u32>;
@group(0) @binding(9) var<storage, read_write> render_state: array<atomic<u32>>;

// Items this frame: the surface list and the wall-contact particles, or every live particle in
// the debug view. (render_state[2] counts the wall-contact particles; it is final once
// collect_items is done.)
fn item_count() -> u32 {
    if grid.debug != 0u {
        return state[STATE_LIVE];
    }
    return state[STATE_SURFACE] + atomicLoad(&render_state[2]);
}

fn touches_wall(p: Particle) -> bool {
    let band = grid.wall_band * p.h;
    return any(p.position - grid.wall_lo < vec3<f32>(band)) || any(grid.wall_hi - p.position < vec3<f32>(band));
}

@compute @workgroup_size(WORKGROUP)
fn collect_items(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if i >= state[STATE_LIVE] {
        return;
    }
    let p = load_particle(particles[i]);
    if grid.debug != 0u {
        items[i] = vec4<f32>(p.position, grid.radius_scale * p.h);
        item_flags[i] = p.flags;
        return;
    }
    let surface_count = state[STATE_SURFACE];
    if i < surface_count {
        let s = surface[i];
        items[i] = vec4<f32>(s.xyz, grid.radius_scale * s.w);
        item_flags[i] = FLAG_SURFACE;
    }
    if grid.wall_contact != 0u && (p.flags & FLAG_SURFACE) == 0u && touches_wall(p) {
        let slot = surface_count + atomicAdd(&render_state[2], 1u);
        items[slot] = vec4<f32>(p.position, grid.radius_scale * p.h);
        item_flags[slot] = p.flags;
    }
}

// Cells whose box the sphere of `item` overlaps: the range of its bounding box, each cell then
// tested against the sphere.
fn cell_lo(item: vec4<f32>) -> vec3<i32> {
    let lo = floor((item.xyz - vec3<f32>(item.w) - grid.origin) / grid.cell);
    return clamp(vec3<i32>(lo), vec3<i32>(0), vec3<i32>(grid.dims) - vec3<i32>(1));
}

fn cell_hi(item: vec4<f32>) -> vec3<i32> {
    let hi = floor((item.xyz + vec3<f32>(item.w) - grid.origin) / grid.cell);
    return clamp(vec3<i32>(hi), vec3<i32>(0), vec3<i32>(grid.dims) - vec3<i32>(1));
}

fn sphere_meets_cell(item: vec4<f32>, c: vec3<i32>) -> bool {
    let lo = grid.origin + vec3<f32>(c) * grid.cell;
    let nearest = clamp(item.xyz, lo, lo + vec3<f32>(grid.cell));
    let d = item.xyz - nearest;
    return dot(d, d) <= item.w * item.w;
}

// Whether cell c (which the sphere of `item` overlaps) is the first of the item's cells, in the
// order (z, y, x) from `lo`, to fall in bucket b: an item is listed once per bucket, whichever
// of its cells share it (count and scatter visit the cells in the same order, so they agree).
fn first_in_bucket(item: vec4<f32>, lo: vec3<i32>, c: vec3<i32>, b: u32) -> bool {
    let hi = cell_hi(item);
    for (var z = lo.z; z <= hi.z; z++) {
        for (var y = lo.y; y <= hi.y; y++) {
            for (var x = lo.x; x <= hi.x; x++) {
                let e = vec3<i32>(x, y, z);
                if all(e == c) {
                    return true;
                }
                if sphere_meets_cell(item, e) && render_bucket(e) == b {
                    return false;
                }
            }
        }
    }
    return true;
}

// An f32 as a u32 of the same order (negative values reversed), for atomic min/max.
fn ordered_bits(x: f32) -> u32 {
    let b = bitcast<u32>(x);
    return select(b | 0x80000000u, ~b, (b & 0x80000000u) != 0u);
}

// The items' box: render_state[RENDER_BOUNDS_LO + axis] holds ~ordered(lo) (a maximum, so the
// cleared 0 is the empty start), render_state[RENDER_BOUNDS_HI + axis] ordered(hi).
fn grow_bounds(item: vec4<f32>) {
    let lo = item.xyz - vec3<f32>(item.w);
    let hi = item.xyz + vec3<f32>(item.w);
    for (var a = 0u; a < 3u; a++) {
        atomicMax(&render_state[RENDER_BOUNDS_LO + a], ~ordered_bits(lo[a]));
        atomicMax(&render_state[RENDER_BOUNDS_HI + a], ordered_bits(hi[a]));
    }
}

@compute @workgroup_size(WORKGROUP)
fn count_items(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if i >= item_count() {
        return;
    }
    let item = items[i];
    grow_bounds(item);
    let lo = cell_lo(item);
    let hi = cell_hi(item);
    for (var z = lo.z; z <= hi.z; z++) {
        for (var y = lo.y; y <= hi.y; y++) {
            for (var x = lo.x; x <= hi.x; x++) {
                let c = vec3<i32>(x, y, z);
                if sphere_meets_cell(item, c) {
                    let b = render_bucket(c);
                    if first_in_bucket(item, lo, c, b) {
                        atomicAdd(&counts[b], 1u);
                    }
                }
            }
        }
    }
}

@compute @workgroup_size(WORKGROUP)
fn scatter_items(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if i == 0u {
        atomicStore(&render_state[0], item_count());
    }
    if i >= item_count() {
        return;
    }
    let item = items[i];
    let lo = cell_lo(item);
    let hi = cell_hi(item);
    for (var z = lo.z; z <= hi.z; z++) {
        for (var y = lo.y; y <= hi.y; y++) {
            for (var x = lo.x; x <= hi.x; x++) {
                let c = vec3<i32>(x, y, z);
                if sphere_meets_cell(item, c) {
                    let b = render_bucket(c);
                    if first_in_bucket(item, lo, c, b) {
                        let slot = atomicLoad(&counts[b]) + atomicAdd(&fill[b], 1u);
                        if slot < grid.max_entries {
                            entries[slot] = i;
                        } else {
                            atomicAdd(&render_state[1], 1u);
                        }
                    }
                }
            }
        }
    }
}
