// Emission (driver: src/sim/emit.rs): a FluidEmitter pours one disc-shaped layer of particles
// whenever the simulated time passes its next emission time (one layer per spacing / |v|, so
// layers sit one spacing apart). The layer is appended at the live count when the capacity allows;
// otherwise it is counted in STATE_EMIT_SUPPRESSED (which the split pass adds to the suppressed
// count, so the plugin grows the buffers). Runs at the very start of a step, before the step
// records its live count. One workgroup.

// Mirror of `GpuEmitter` (src/sim/emit.rs): 80 bytes.
struct Emitter {
    position: vec3<f32>,
    spacing: f32,
    velocity: vec3<f32>,
    mass: f32,
    axis_u: vec3<f32>,
    h: f32,
    axis_w: vec3<f32>,
    density: f32,
    // Time between layers (s).
    period: f32,
    // Particles per layer (entries of `offsets`).
    layer: u32,
    // Most particles this emitter emits (0: no limit).
    limit: u32,
    // 1 for the first emitter of the step (it clears STATE_EMIT_SUPPRESSED).
    first: u32,
}

@group(0) @binding(0) var<uniform> emitter: Emitter;
@group(0) @binding(1) var<storage, read_write> state: array<u32>;
@group(0) @binding(2) var<storage, read_write> particles: array<ParticleRecord>;
// [next emission time (f32 bits), particles emitted so far]
@group(0) @binding(3) var<storage, read_write> emit_state: array<u32>;
// Layer offsets in the (axis_u, axis_w) plane (m).
@group(0) @binding(4) var<storage, read> offsets: array<vec2<f32>>;

var<workgroup> emit_base: u32;
var<workgroup> emit_go: u32;

@compute @workgroup_size(WORKGROUP)
fn emit_layer(@builtin(local_invocation_index) lid: u32) {
    if lid == 0u {
        emit_go = 0u;
        if emitter.first != 0u {
            state[STATE_EMIT_SUPPRESSED] = 0u;
        }
        let time = bitcast<f32>(state[STATE_TIME]);
        let next = bitcast<f32>(emit_state[0]);
        let emitted = emit_state[1];
        let more = emitter.limit == 0u || emitted + emitter.layer <= emitter.limit;
        if time >= next && more {
            emit_state[0] = bitcast<u32>(next + emitter.period);
            let live = state[STATE_LIVE];
            if live + emitter.layer <= arrayLength(&particles) {
                emit_go = 1u;
                emit_base = live;
                state[STATE_LIVE] = live + emitter.layer;
                emit_state[1] = emitted + emitter.layer;
            } else {
                state[STATE_EMIT_SUPPRESSED] += emitter.layer;
            }
        }
    }
    workgroupBarrier();
    let go = workgroupUniformLoad(&emit_go);
    if go == 0u {
        return;
    }
    let base = workgroupUniformLoad(&emit_base);
    for (var k = lid; k < emitter.layer; k += WORKGROUP) {
        let o = offsets[k];
        var p: Particle;
        p.position = emitter.position + emitter.axis_u * o.x + emitter.axis_w * o.y;
        p.mass = emitter.mass;
        p.velocity = emitter.velocity;
        p.density = emitter.density;
        p.h = emitter.h;
        p.flags = 0u;
        p.warm_start = vec2<f32>(0.0);
        particles[base + k] = store_particle(p);
    }
}
