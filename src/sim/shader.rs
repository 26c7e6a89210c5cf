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

#[cfg(test)]
mod tests {
    use super::*;
    use wgpu::naga;

    /// Every compute pass as the engine compiles it (the source given to the device).
    fn passes() -> Vec<(&'static str, String)> {
        let common = |name, src: &str| (name, with_common(src));
        vec![
            common("bin", include_str!("../../shaders/bin.wgsl")),
            common("bin_scatter", include_str!("../../shaders/bin_scatter.wgsl")),
            common("bin_sort", include_str!("../../shaders/bin_sort.wgsl")),
            common("copy", include_str!("../../shaders/copy.wgsl")),
            common("emit", include_str!("../../shaders/emit.wgsl")),
            common("grid", include_str!("../../shaders/grid.wgsl")),
            common("merge", include_str!("../../shaders/merge.wgsl")),
            common("split", include_str!("../../shaders/split.wgsl")),
            common("stats", include_str!("../../shaders/stats.wgsl")),
            common("surface", include_str!("../../shaders/surface.wgsl")),
            common("update", include_str!("../../shaders/update.wgsl")),
            ("interact", with_neighbours(include_str!("../../shaders/interact.wgsl"))),
            ("scan", include_str!("../../shaders/scan.wgsl").to_string()),
            ("dispatch", include_str!("../../shaders/dispatch.wgsl").to_string()),
        ]
    }

    fn parse(name: &str, source: &str) -> naga::Module {
        let module = naga::front::wgsl::parse_str(source).unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(source)));
        naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
            .validate(&module)
            .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(source)));
        module
    }

    fn struct_size(module: &naga::Module, name: &str) -> usize {
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).expect("layout");
        let (handle, _) = module.types.iter().find(|(_, t)| t.name.as_deref() == Some(name)).unwrap_or_else(|| panic!("no struct {name}"));
        layouter[handle].size as usize
    }

    /// Every pass parses and validates in naga, and every Rust mirror has the size naga gives
    /// its WGSL struct (the layouts the buffers are written and read with).
    #[test]
    fn every_pass_validates_and_every_mirror_has_the_wgsl_size() {
        use std::mem::size_of;
        let modules: Vec<(&str, naga::Module)> = passes().into_iter().map(|(name, src)| (name, parse(name, &src))).collect();
        let module = |name: &str| &modules.iter().find(|(n, _)| *n == name).expect("pass").1;
        let common = module("grid");
        assert_eq!(struct_size(common, "Particle"), size_of::<crate::particle::Particle>());
        assert_eq!(struct_size(common, "BucketGrid"), size_of::<super::super::bin::GpuBucketGrid>());
        assert_eq!(struct_size(common, "NeighbourLevel"), size_of::<crate::neighbours::NeighbourLevel>());
        assert_eq!(struct_size(common, "SphParams"), size_of::<super::super::params::GpuSphParams>());
        assert_eq!(struct_size(common, "AdaptiveParams"), size_of::<super::super::params::GpuAdaptiveParams>());
        assert_eq!(struct_size(common, "Interaction"), size_of::<crate::particle::Interaction>());
        assert_eq!(struct_size(common, "GridBounds"), size_of::<super::super::grid::GpuGridBounds>());
        assert_eq!(struct_size(module("merge"), "MergeParams"), size_of::<super::super::merge::GpuMergeParams>());
        assert_eq!(struct_size(module("emit"), "Emitter"), size_of::<super::super::emit::GpuEmitter>());
        assert_eq!(struct_size(module("stats"), "Stats"), size_of::<super::super::stats::GpuFluidStats>());
        assert_eq!(struct_size(module("scan"), "ScanParams"), size_of::<super::super::scan::GpuScanParams>());
        // The step state's words and the indices the Rust drivers name.
        let word = |name: &str| -> u32 {
            COMMON
                .split(&format!("const {name}: u32 = "))
                .nth(1)
                .and_then(|rest| rest.split('u').next())
                .and_then(|n| n.trim().parse().ok())
                .unwrap_or_else(|| panic!("{name} in common.wgsl"))
        };
        assert_eq!(word("STATE_WORDS") as usize * 4, size_of::<super::super::engine::GpuStepState>());
        assert_eq!(word("STATE_BIN_TABLE"), super::super::bin::STATE_BIN_TABLE);
        assert_eq!(word("STATE_CELLS"), super::super::grid::STATE_CELLS);
        // The neighbour-search constants of src/neighbours.rs.
        let float = |name: &str| -> f32 {
            COMMON.split(&format!("const {name}: f32 = ")).nth(1).and_then(|r| r.split(';').next()).and_then(|n| n.trim().parse().ok()).unwrap_or_else(|| panic!("{name}"))
        };
        assert_eq!(word("NEIGHBOUR_LEVELS") as usize, crate::neighbours::MAX_LEVELS);
        assert_eq!(float("NEIGHBOUR_LEVEL_RATIO"), crate::neighbours::LEVEL_RATIO);
        assert_eq!(float("NEIGHBOUR_CELLS_PER_RADIUS"), crate::neighbours::CELLS_PER_RADIUS);
        assert_eq!(float("NEIGHBOUR_CELL_SLACK"), crate::neighbours::CELL_SLACK);
        assert_eq!(word("NEIGHBOUR_MAX_CELLS_PER_AXIS"), crate::neighbours::MAX_CELLS_PER_AXIS);
    }
}
