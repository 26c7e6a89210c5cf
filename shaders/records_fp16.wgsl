// The storage records under Precision::Fp16 (src/sim/precision.rs; docs/architecture.md,
// "Precision"). Half precision (pack2x16float, no device feature) for what is recomputed every step
// or written once and read once: the smoothing length (Eq 3 each step), the solver's warm start
// and the interaction record but its density rate. Position, velocity, density and mass stay f32: they accumulate
// step after step (a velocity rounded to f16 each step stalls a free fall at 2-4 m/s), and mass
// must stay exact through split and merge. Mirrors: PackedParticle and PackedInteraction.

// The largest finite f16: values are clamped to it before packing (pack2x16float of a value out
// of the f16 range is indeterminate).
const HALF_MAX: f32 = 65504.0;

fn pack_half2(v: vec2<f32>) -> u32 {
    return pack2x16float(clamp(v, vec2<f32>(-HALF_MAX), vec2<f32>(HALF_MAX)));
}

// 40 bytes (scalars only: no vec3 alignment padding).
struct ParticleRecord {
    position_x: f32,
    position_y: f32,
    position_z: f32,
    mass: f32,
    velocity_x: f32,
    velocity_y: f32,
    velocity_z: f32,
    density: f32,
    // h as f16 in the low half, the flags in the high half.
    h_flags: u32,
    // warm_start as two f16.
    warm_start: u32,
}

fn load_particle(r: ParticleRecord) -> Particle {
    var p: Particle;
    p.position = vec3<f32>(r.position_x, r.position_y, r.position_z);
    p.mass = r.mass;
    p.velocity = vec3<f32>(r.velocity_x, r.velocity_y, r.velocity_z);
    p.density = r.density;
    p.h = unpack2x16float(r.h_flags & 0xffffu).x;
    p.flags = r.h_flags >> 16u;
    p.warm_start = unpack2x16float(r.warm_start);
    return p;
}

fn store_particle(p: Particle) -> ParticleRecord {
    var r: ParticleRecord;
    r.position_x = p.position.x;
    r.position_y = p.position.y;
    r.position_z = p.position.z;
    r.mass = p.mass;
    r.velocity_x = p.velocity.x;
    r.velocity_y = p.velocity.y;
    r.velocity_z = p.velocity.z;
    r.density = p.density;
    r.h_flags = (pack_half2(vec2<f32>(p.h, 0.0)) & 0xffffu) | (p.flags << 16u);
    r.warm_start = pack_half2(p.warm_start);
    return r;
}

// 28 bytes: the acceleration, the Eq 8 offset and the neighbour mass as f16 (the acceleration
// clamped at 65504 m/s^2, 6,700 g); the density rate f32 (it passes 65504 kg/m^3/s at impacts);
// the counts as two u16 (saturated), the slots.
struct InteractionRecord {
    acceleration_xy: u32,
    acceleration_z_neighbour_mass: u32,
    centre_offset_xy: u32,
    // The offset's z in the low half (the high half is zero).
    centre_offset_z: u32,
    density_rate: f32,
    // neighbours in the low half, candidates in the high half.
    counts: u32,
    slots: u32,
}

fn load_interaction(r: InteractionRecord) -> Interaction {
    var x: Interaction;
    let a = unpack2x16float(r.acceleration_z_neighbour_mass);
    x.acceleration = vec3<f32>(unpack2x16float(r.acceleration_xy), a.x);
    x.neighbour_mass = a.y;
    x.density_rate = r.density_rate;
    x.centre_offset = vec3<f32>(unpack2x16float(r.centre_offset_xy), unpack2x16float(r.centre_offset_z).x);
    x.neighbours = r.counts & 0xffffu;
    x.candidates = r.counts >> 16u;
    x.slots = r.slots;
    x.pad0 = 0u;
    return x;
}

fn store_interaction(x: Interaction) -> InteractionRecord {
    var r: InteractionRecord;
    r.acceleration_xy = pack_half2(x.acceleration.xy);
    r.acceleration_z_neighbour_mass = pack_half2(vec2<f32>(x.acceleration.z, x.neighbour_mass));
    r.centre_offset_xy = pack_half2(x.centre_offset.xy);
    r.centre_offset_z = pack_half2(vec2<f32>(x.centre_offset.z, 0.0));
    r.density_rate = x.density_rate;
    r.counts = min(x.neighbours, 0xffffu) | (min(x.candidates, 0xffffu) << 16u);
    r.slots = x.slots;
    return r;
}
