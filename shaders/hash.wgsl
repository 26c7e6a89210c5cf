// The integer hashes of the hashed tables (binning, neighbour cells, render cells), shared by
// the compute passes (compiled in front of common.wgsl) and the metaball material; their Rust
// twins are neighbours::hash_u32 and neighbours::row_hash.

// neighbours::hash_u32 (lowbias32).
fn hash_u32(v: u32) -> u32 {
    var x = v;
    x ^= x >> 16u;
    x *= 0x7feb352du;
    x ^= x >> 15u;
    x *= 0x846ca68bu;
    x ^= x >> 16u;
    return x;
}

// neighbours::row_hash: where row (y, z) of table `level` starts (before adding x and wrapping).
fn row_hash(level: u32, y: u32, z: u32) -> u32 {
    return hash_u32((y * 0x9e3779b1u) ^ (z * 0x85ebca77u) ^ (level * 0xc2b2ae3du));
}
