// Step control (driver: src/sim/step.rs; CPU twin: ReferenceSolver::time_step and
// kernel::cfl_time_step in src/reference/mod.rs and src/kernel.rs): the reductions of h and v over
// the live particles, the time step, the step's counters and the simulated time, all in the step
// state. Apart from the neighbour grid, so that another pressure solver can choose its own step.

struct StepBounds {
    // Buckets allocated for the binning table (a power of two, from the capacity); the table in
    // use follows the live count (table_for).
    bin_table: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(0) var<uniform> params: SphParams;
@group(0) @binding(1) var<uniform> bounds: StepBounds;
@group(0) @binding(2) var<storage, read> particles: array<ParticleRecord>;
@group(0) @binding(3) var<storage, read_write> state: array<atomic<u32>>;

// Clears the reductions before `reduce_h`.
@compute @workgroup_size(1)
fn reset_reductions() {
    atomicStore(&state[STATE_H_MAX], 0u);
    atomicStore(&state[STATE_H_MIN], 0x7f800000u); // +inf
    atomicStore(&state[STATE_V_MAX], 0u);
}

// The time step: min(time_step, courant h_min / (c_s + v_max), 0.25 sqrt(h_min / a_max)) with
// a_max from the previous update (at least |g|) (ReferenceSolver::time_step). Clears a_max for the
// coming update.
@compute @workgroup_size(1)
fn choose_dt() {
    let h_min = bitcast<f32>(atomicLoad(&state[STATE_H_MIN]));
    let v_max = bitcast<f32>(atomicLoad(&state[STATE_V_MAX]));
    let a_max = max(bitcast<f32>(atomicLoad(&state[STATE_A_MAX])), length(params.gravity));
    var dt = params.time_step;
    if h_min < 3.0e38 {
        var bound = params.courant * h_min / (params.speed_of_sound + v_max);
        if a_max > 0.0 {
            bound = min(bound, 0.25 * sqrt(h_min / a_max));
        }
        dt = min(dt, bound);
    }
    atomicStore(&state[STATE_DT], bitcast<u32>(dt));
    atomicStore(&state[STATE_A_MAX], 0u);
}

// Remembers the live count before the merge pass.
@compute @workgroup_size(1)
fn mark_step_start() {
    atomicStore(&state[STATE_BEFORE_MERGE], atomicLoad(&state[STATE_LIVE]));
    atomicStore(&state[STATE_MERGED], 0u);
}

// Particles removed by the merge pass.
@compute @workgroup_size(1)
fn count_merges() {
    let merged = atomicLoad(&state[STATE_BEFORE_MERGE]) - atomicLoad(&state[STATE_LIVE]);
    atomicStore(&state[STATE_MERGED], merged);
    atomicAdd(&state[STATE_TOTAL_MERGED], merged);
}

@compute @workgroup_size(WORKGROUP)
fn reduce_h(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
            @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if i >= atomicLoad(&state[STATE_LIVE]) {
        return;
    }
    let p = load_particle(particles[i]);
    atomicMax(&state[STATE_H_MAX], bitcast<u32>(p.h));
    atomicMin(&state[STATE_H_MIN], bitcast<u32>(p.h));
    atomicMax(&state[STATE_V_MAX], bitcast<u32>(length(p.velocity)));
}

// The binning table in use this step (before the bin pass): follows the live count.
@compute @workgroup_size(1)
fn setup_bin_table() {
    atomicStore(&state[STATE_BIN_TABLE], min(table_for(atomicLoad(&state[STATE_LIVE])), bounds.bin_table));
}

// Ends a step: counts it and adds dt to the simulated time (Kahan-compensated f32 sum).
@compute @workgroup_size(1)
fn finish_step() {
    atomicAdd(&state[STATE_STEP], 1u);
    let dt = bitcast<f32>(atomicLoad(&state[STATE_DT]));
    let sum = bitcast<f32>(atomicLoad(&state[STATE_TIME]));
    let c = bitcast<f32>(atomicLoad(&state[STATE_TIME_C]));
    let y = dt - c;
    let t = sum + y;
    atomicStore(&state[STATE_TIME_C], bitcast<u32>((t - sum) - y));
    atomicStore(&state[STATE_TIME], bitcast<u32>(t));
}
