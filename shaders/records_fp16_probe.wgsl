// The candidate test's part of a particle record under Precision::Fp16 (neighbours.wgsl): the
// position and h of particle j, read without the rest of the record, exactly as load_particle
// unpacks them. Most slots a gather visits fail the level, cell or distance test, and need no more
// than this. Prepended by sim::shader::with_neighbours after the pass's records; the pass declares
// `particles`.
fn neighbour_probe(j: u32) -> vec4<f32> {
    let r = &particles[j];
    return vec4<f32>((*r).position_x, (*r).position_y, (*r).position_z, unpack2x16float((*r).h_flags & 0xffffu).x);
}
