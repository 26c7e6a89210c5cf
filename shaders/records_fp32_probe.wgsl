// The candidate test's part of a particle record under Precision::Fp32 (neighbours.wgsl): the
// position and h of particle j, read without the rest of the record. Most slots a gather visits
// fail the level, cell or distance test, and need no more than this. Prepended by
// sim::shader::with_neighbours after the pass's records; the pass declares `particles`.
fn neighbour_probe(j: u32) -> vec4<f32> {
    return vec4<f32>(particles[j].position, particles[j].h);
}
