// The render grid (paper section 6.2; driver: src/render/grid.rs): the metaballs of the surface
// list sorted into a uniform grid of cells, each cell listing every metaball whose support sphere
// S_p (radius r_s = c1 h) overlaps it. The fragment shader (metaball.wgsl) walks this grid along
// each ray, so a pixel only ever looks at the metaballs near its ray, and the field F at a point is
// the sum over the one cell that contains it.
//
//   collect_items   items 0..S = vec4(position, r) of the S entries of the surface list, then the
//                   non-surface particles touching a wall of the domain (the water's visible face
//                   against a transparent tank wall: wall neighbours are mirrored in the
//                   simulation, so they are never classified surface); debug view: every particle
//   count_items     counts[c] += 1 for every cell c the sphere of item i overlaps
//   (scan.wgsl)     exclusive prefix sum of counts: counts[c] = first entry of cell c,
//                   counts[cells] = total
//   scatter_items   entries[counts[c] + fill[c]++] = i (entries past max_entries are dropped and
//                   counted in render_state[1]); render_state[0] = items

// Mirror of `GpuRenderGrid` (src/render/grid.rs): 80 bytes.
struct RenderGrid {
    // Lower corner of the grid (m).
    origin: vec3<f32>,
    // Edge of a cell (m).
    cell: f32,
    dims: vec3<u32>,
    // dims.x * dims.y * dims.z
    cells: u32,
    // Item radius = radius_scale * h: c1 for metaballs (r_s = c1 h), the debug sphere size otherwise.
    radius_scale: f32,
    // 0: surface metaballs; 1: every particle (debug view, paper Fig. 9).
    debug: u32,
    // Capacity of `entries`.
    max_entries: u32,
    // 1: add the particles within wall_band h of a wall (MetaballParams::draw_wall_contact).
    wall_contact: u32,
    // The domain box (m) and the band (in units of h).
    wall_lo: vec3<f32>,
    wall_band: f32,
    wall_hi: vec3<f32>,
    pad: u32,
}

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

@compute @workgroup_size(256)
fn collect_items(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * 256u + lid;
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

fn cell_index(c: vec3<i32>) -> u32 {
    let u = vec3<u32>(c);
    return u.x + grid.dims.x * (u.y + grid.dims.y * u.z);
}

@compute @workgroup_size(256)
fn count_items(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * 256u + lid;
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
                    atomicAdd(&counts[cell_index(c)], 1u);
                }
            }
        }
    }
}

@compute @workgroup_size(256)
fn scatter_items(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * 256u + lid;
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
                    let k = cell_index(c);
                    let slot = atomicLoad(&counts[k]) + atomicAdd(&fill[k], 1u);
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
