// The last good state (Rust: src/sim/checkpoint.rs; the plugin records it, the runner and the
// tests need not). Recorded after the statistics reduction on the frames that read statistics
// back: where the statistics found nothing wrong, `checkpoint_particles` copies the live particles
// into the checkpoint and `checkpoint_state` the step state; where they found a fault
// (FluidStats::fault: a particle with a non-finite field or one faster than SphParams::max_speed),
// or the plugin asks for it (`restore`), both put the checkpoint back instead. A fault is thus
// undone on the GPU in the frame whose statistics find it, before the CPU has read anything.

struct CheckpointControl {
    // SphParams::max_speed (m/s).
    max_speed: f32,
    // 1: put the checkpoint back whatever the statistics say.
    restore: u32,
    pad0: u32,
    pad1: u32,
}

@group(0) @binding(0) var<uniform> control: CheckpointControl;
@group(0) @binding(1) var<storage, read> stats: array<u32>;
@group(0) @binding(2) var<storage, read_write> state: array<u32>;
@group(0) @binding(3) var<storage, read_write> particles: array<ParticleRecord>;
@group(0) @binding(4) var<storage, read_write> saved: array<ParticleRecord>;
@group(0) @binding(5) var<storage, read_write> saved_state: array<u32>;

// Whether the checkpoint is put back. The speed is compared on its bits (a non-negative float
// orders as its bits; an infinite or NaN v_max is above any limit).
fn restoring() -> bool {
    return control.restore != 0u || stats[STATS_FAULTS] != 0u || stats[STATS_V_MAX] > bitcast<u32>(control.max_speed);
}

@compute @workgroup_size(WORKGROUP)
fn checkpoint_particles(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                        @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if restoring() {
        if i < saved_state[STATE_LIVE] {
            particles[i] = saved[i];
        }
    } else if i < state[STATE_LIVE] {
        saved[i] = particles[i];
    }
}

// After checkpoint_particles (which reads both live counts).
@compute @workgroup_size(1)
fn checkpoint_state() {
    let restore = restoring();
    for (var k = 0u; k < STATE_WORDS; k++) {
        if restore {
            state[k] = saved_state[k];
        } else {
            saved_state[k] = state[k];
        }
    }
}
