// Neighbour grid for the interaction (CPU twin: src/reference/neighbors.rs; geometry:
// src/neighbours.rs; driver: src/sim/grid.rs): particles in levels by h, each level's cells hashed
// into one table of STATE_CELLS buckets (neighbour_table_for the live count), built by counting sort like the bucket grid.
// The reductions of h and v it starts from are step control (step.wgsl); `setup_levels` (one
// thread) sets the level thresholds from h_min, `reduce_levels` each level's largest h, `setup_grid` (one thread) each level's cell
// size and dims, `count_cells` counts with ranks, `sort_cells` orders each bucket by index; the
// clear, the scan and the scatter are the shared counting sort (sort.wgsl, scan.wgsl).

struct GridBounds {
    // Buckets allocated for the neighbour table (a power of two, from the capacity); the table in
    // use follows the live count (neighbour_table_for).
    table: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(0) var<uniform> params: SphParams;
@group(0) @binding(1) var<uniform> bounds: GridBounds;
@group(0) @binding(2) var<storage, read> particles: array<ParticleRecord>;
@group(0) @binding(3) var<storage, read_write> state: array<atomic<u32>>;
@group(0) @binding(4) var<storage, read_write> cell_counts: array<atomic<u32>>;
@group(0) @binding(5) var<storage, read_write> particle_cell: array<u32>;
@group(0) @binding(6) var<storage, read_write> particle_rank: array<u32>;
// The levels as words (8 per level, the layout of NeighbourLevel), so h_hi can be reduced.
@group(0) @binding(7) var<storage, read_write> level_words: array<atomic<u32>>;

const LEVEL_WORDS: u32 = 8u;

fn load_level(l: u32) -> NeighbourLevel {
    var lv: NeighbourLevel;
    let w = l * LEVEL_WORDS;
    lv.threshold = bitcast<f32>(atomicLoad(&level_words[w]));
    lv.h_hi = bitcast<f32>(atomicLoad(&level_words[w + 1u]));
    lv.cell = bitcast<f32>(atomicLoad(&level_words[w + 2u]));
    lv.dims = vec3<u32>(atomicLoad(&level_words[w + 4u]), atomicLoad(&level_words[w + 5u]), atomicLoad(&level_words[w + 6u]));
    return lv;
}

// NeighbourLevels::level_of.
fn level_of(h: f32) -> u32 {
    var l = 0u;
    while l + 1u < NEIGHBOUR_LEVELS && h >= bitcast<f32>(atomicLoad(&level_words[(l + 1u) * LEVEL_WORDS])) {
        l++;
    }
    return l;
}

// NeighbourLevels::from_h_min: thresholds h_min r^l (the same multiplications); h_hi cleared.
@compute @workgroup_size(1)
fn setup_levels() {
    var h_min = bitcast<f32>(atomicLoad(&state[STATE_H_MIN]));
    if h_min > 3.0e38 {
        h_min = 1.0;
    }
    var t = h_min;
    for (var l = 0u; l < NEIGHBOUR_LEVELS; l++) {
        let w = l * LEVEL_WORDS;
        atomicStore(&level_words[w], bitcast<u32>(t));
        atomicStore(&level_words[w + 1u], 0u);
        t *= NEIGHBOUR_LEVEL_RATIO;
    }
}

@compute @workgroup_size(WORKGROUP)
fn reduce_levels(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if i >= atomicLoad(&state[STATE_LIVE]) {
        return;
    }
    let h = load_particle(particles[i]).h;
    atomicMax(&level_words[level_of(h) * LEVEL_WORDS + 1u], bitcast<u32>(h));
}

// NeighbourLevels::finish: cell size and dims of each non-empty level.
@compute @workgroup_size(1)
fn setup_grid() {
    let extent = params.domain_max - params.domain_min;
    for (var l = 0u; l < NEIGHBOUR_LEVELS; l++) {
        let w = l * LEVEL_WORDS;
        let h_hi = bitcast<f32>(atomicLoad(&level_words[w + 1u]));
        if h_hi > 0.0 {
            let cell = neighbour_level_cell(h_hi, extent);
            let dims = clamp(vec3<u32>(ceil(extent / neighbour_cell_sizes(cell))), vec3<u32>(1u), vec3<u32>(NEIGHBOUR_MAX_CELLS_PER_AXIS));
            atomicStore(&level_words[w + 2u], bitcast<u32>(cell));
            atomicStore(&level_words[w + 4u], dims.x);
            atomicStore(&level_words[w + 5u], dims.y);
            atomicStore(&level_words[w + 6u], dims.z);
            if l == 0u {
                // The finest level's cell, for the statistics readback.
                atomicStore(&state[STATE_CELL], bitcast<u32>(cell));
                atomicStore(&state[STATE_DIMS], dims.x);
                atomicStore(&state[STATE_DIMS + 1u], dims.y);
                atomicStore(&state[STATE_DIMS + 2u], dims.z);
            }
        }
    }
    atomicStore(&state[STATE_CELLS], min(neighbour_table_for(atomicLoad(&state[STATE_LIVE])), bounds.table));
}

@compute @workgroup_size(WORKGROUP)
fn count_cells(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if i >= atomicLoad(&state[STATE_LIVE]) {
        return;
    }
    let p = load_particle(particles[i]);
    let l = level_of(p.h);
    let c = neighbour_cell(p.position, params.domain_min, load_level(l));
    let b = neighbour_bucket(l, c, atomicLoad(&state[STATE_CELLS]));
    particle_cell[i] = b;
    particle_rank[i] = atomicAdd(&cell_counts[b], 1u);
}

// Sorts each bucket's particle indices ascending (one thread per bucket, insertion sort), so that
// the gathers visit neighbours in the same order as the CPU twin and the GPU result is
// deterministic; then writes each slot's probe (position and h, as load_particle gives them).
// Bound separately: the scanned offsets and the scattered indices.
@group(1) @binding(0) var<storage, read> sort_offsets: array<u32>;
@group(1) @binding(1) var<storage, read_write> sort_indices: array<u32>;
// The position and h of the particle in each slot (the gathers' candidate test reads them in slot
// order, without going through the index: neighbours.wgsl).
@group(1) @binding(2) var<storage, read_write> cell_probes: array<vec4<f32>>;

@compute @workgroup_size(WORKGROUP)
fn sort_cells(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let c = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    let cells = atomicLoad(&state[STATE_CELLS]);
    if c >= cells {
        return;
    }
    let start = sort_offsets[c];
    var end = atomicLoad(&state[STATE_LIVE]);
    if c + 1u < cells {
        end = sort_offsets[c + 1u];
    }
    for (var i = start + 1u; i < end; i++) {
        let v = sort_indices[i];
        var j = i;
        while j > start && sort_indices[j - 1u] > v {
            sort_indices[j] = sort_indices[j - 1u];
            j--;
        }
        sort_indices[j] = v;
    }
    for (var s = start; s < end; s++) {
        let p = load_particle(particles[sort_indices[s]]);
        cell_probes[s] = vec4<f32>(p.position, p.h);
    }
}
