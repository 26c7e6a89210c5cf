//! WGSL sources, embedded in the binary (the crate works as a dependency, with no assets folder).
//! Each pass file is compiled together with the shared library `shaders/common.wgsl`.

/// `shaders/common.wgsl`: the `Particle` struct, flags and the bucket-grid functions.
pub const COMMON: &str = include_str!("../../shaders/common.wgsl");

/// A pass's source with the common library in front of it.
pub fn with_common(pass: &str) -> String {
    format!("{COMMON}\n{pass}")
}

/// `shaders/neighbours.wgsl`: the neighbour iteration every gather uses.
pub const NEIGHBOURS: &str = include_str!("../../shaders/neighbours.wgsl");

/// A gather's source with the common library and the neighbour iteration in front of it.
pub fn with_neighbours(pass: &str) -> String {
    format!("{COMMON}\n{NEIGHBOURS}\n{pass}")
}
