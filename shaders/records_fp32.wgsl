// The storage records under Precision::Fp32 (src/sim/precision.rs): the buffers hold the working
// structs themselves (Particle, Interaction: 48 bytes each), so loading and storing are identities.
// Every pass reads and writes particle and interaction buffers through these four functions, but
// for whole-record copies (copy.wgsl, the merge's pass-through), which move records as they are.

alias ParticleRecord = Particle;
alias InteractionRecord = Interaction;

fn load_particle(r: ParticleRecord) -> Particle {
    return r;
}

fn store_particle(p: Particle) -> ParticleRecord {
    return p;
}

fn load_interaction(r: InteractionRecord) -> Interaction {
    return r;
}

fn store_interaction(x: Interaction) -> InteractionRecord {
    return x;
}
