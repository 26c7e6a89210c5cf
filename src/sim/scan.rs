//! GPU exclusive prefix sum (`shaders/scan.wgsl`): the twin of [`crate::reference::scan`].
//!
//! A multi-level scan in blocks of 1,024 (256 invocations, four elements each): level `k` scans `A_k` in place and writes block totals to
//! `A_(k+1)`; the totals are scanned in turn and added back. The last level holds the grand total,
//! readable on the GPU by later passes ([`GpuScan::total_buffer`]). The length may be a
//! GPU-resident value (the live particle count); the dispatch sizes then come from indirect
//! arguments that a one-thread pass writes, so nothing is read back.

use bytemuck::{Pod, Zeroable};

use super::context::GpuContext;
use super::error::{BindingError, GpuSimError};
use super::pipelines::ScanKernels;

/// Elements each invocation of a block scans on its own (WGSL `SCAN_ITEMS`, from the prelude).
pub(crate) const SCAN_ITEMS: u32 = 4;
/// The scan's block: one workgroup of `WORKGROUP` invocations, [`SCAN_ITEMS`] elements each
/// (`BLOCK` in scan.wgsl).
const BLOCK: u32 = super::dispatch::WORKGROUP * SCAN_ITEMS;

/// Mirror of the WGSL `ScanParams`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub(crate) struct GpuScanParams {
    level: u32,
    static_len: u32,
    dynamic_len: u32,
    length_index: u32,
}

/// Where the scan's length comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScanLength {
    /// A fixed length (e.g. the number of voxels).
    Static(u32),
    /// The `u32` at this index of the length buffer given to [`GpuScan::bind`].
    Dynamic(u32),
}

/// The pipelines and scratch buffers of a scan of at most `max_len` elements.
#[derive(Clone)]
pub struct GpuScan {
    kernels: ScanKernels,
    params: Vec<wgpu::Buffer>,
    args_params: wgpu::Buffer,
    sums: Vec<wgpu::Buffer>,
    args: wgpu::Buffer,
    dummy_length: wgpu::Buffer,
}

/// Bind groups of a [`GpuScan`] over one data buffer.
#[derive(Clone)]
pub struct ScanBindings {
    args: wgpu::BindGroup,
    levels: Vec<wgpu::BindGroup>,
}

impl GpuScan {
    /// Pipelines and scratch space for scanning up to `max_len` `u32`s.
    pub fn new(ctx: &GpuContext, label: &str, max_len: u32, length: ScanLength) -> Result<Self, GpuSimError> {
        let kernels = ctx.pipelines()?.scan.clone();
        // Sizes of A_1 .. A_L; the last has one element (the total).
        let mut sizes = Vec::new();
        let mut n = max_len.max(1);
        loop {
            n = n.div_ceil(BLOCK);
            sizes.push(n);
            if n == 1 {
                break;
            }
        }
        let levels = sizes.len() as u32;
        let (static_len, dynamic_len, length_index) = match length {
            ScanLength::Static(n) => (n, 0, 0),
            ScanLength::Dynamic(i) => (0, 1, i),
        };
        let params = (0..levels)
            .map(|level| {
                ctx.uniform(&format!("sph:buffer:{label}:scan-params"), &GpuScanParams { level, static_len, dynamic_len, length_index })
            })
            .collect();
        let args_params = ctx.uniform(
            &format!("sph:buffer:{label}:scan-args-params"),
            &GpuScanParams { level: levels, static_len, dynamic_len, length_index },
        );
        let sums = sizes.iter().map(|&s| ctx.storage(&format!("sph:buffer:{label}:scan-sums"), s as u64 * 4, wgpu::BufferUsages::empty())).collect();
        let args = ctx.storage(&format!("sph:buffer:{label}:scan-args"), levels as u64 * 12, wgpu::BufferUsages::INDIRECT);
        let dummy_length = ctx.storage(&format!("sph:buffer:{label}:scan-length"), 16, wgpu::BufferUsages::empty());
        Ok(Self { kernels, params, args_params, sums, args, dummy_length })
    }

    /// Number of scan levels.
    pub fn levels(&self) -> usize {
        self.sums.len()
    }

    /// The buffer whose first `u32` is the grand total after [`GpuScan::encode`].
    pub fn total_buffer(&self) -> &wgpu::Buffer {
        self.sums.last().expect("at least one level")
    }

    /// Bind groups scanning `data` in place; `length` holds the dynamic length (ignored for a
    /// static length).
    pub fn bind(&self, ctx: &GpuContext, data: &wgpu::Buffer, length: Option<&wgpu::Buffer>) -> Result<ScanBindings, BindingError> {
        let length = length.unwrap_or(&self.dummy_length);
        let args = self.kernels.args.bind(ctx, 0, &[("params", &self.args_params), ("length", length), ("args", &self.args)])?;
        let levels = (0..self.levels())
            .map(|k| {
                let src = if k == 0 { data } else { &self.sums[k - 1] };
                // The block scan and the add share this layout (scan.wgsl's bindings 0-3).
                self.kernels.scan.bind(ctx, 0, &[("params", &self.params[k]), ("data", src), ("sums", &self.sums[k]), ("length", length)])
            })
            .collect::<Result<_, BindingError>>()?;
        Ok(ScanBindings { args, levels })
    }

    /// Records the scan into `encoder`.
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder, bindings: &ScanBindings) {
        {
            let mut pass = super::profile::begin_pass(encoder, "sph:pass:scan-args");
            pass.set_pipeline(self.kernels.args.pipeline());
            pass.set_bind_group(0, &bindings.args, &[]);
            super::context::count_dispatch();
            pass.dispatch_workgroups(1, 1, 1);
        }
        let mut pass = super::profile::begin_pass(encoder, "sph:pass:scan");
        pass.set_pipeline(self.kernels.scan.pipeline());
        for (k, bg) in bindings.levels.iter().enumerate() {
            pass.set_bind_group(0, bg, &[]);
            super::context::count_dispatch();
            pass.dispatch_workgroups_indirect(&self.args, 12 * k as u64);
        }
        // The add pass shares the scan's bind group layout (same bindings 0-3).
        pass.set_pipeline(self.kernels.add.pipeline());
        for k in (0..self.levels().saturating_sub(1)).rev() {
            pass.set_bind_group(0, &bindings.levels[k], &[]);
            super::context::count_dispatch();
            pass.dispatch_workgroups_indirect(&self.args, 12 * k as u64);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::scan::exclusive_scan;

    fn run(ctx: &GpuContext, input: &[u32], length: ScanLength, max_len: u32) -> (Vec<u32>, u32) {
        let scan = GpuScan::new(ctx, "test", max_len, length).unwrap();
        let data = ctx.storage_init("sph:buffer:test-data", input);
        let len_buf = ctx.storage_init("sph:buffer:test-length", &[0u32, input.len() as u32, 0, 0]);
        let bindings = scan.bind(ctx, &data, Some(&len_buf)).unwrap();
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        scan.encode(&mut encoder, &bindings);
        ctx.queue.submit([encoder.finish()]);
        let out = ctx.read_back::<u32>(&data, input.len());
        let total = ctx.read_back::<u32>(scan.total_buffer(), 1)[0];
        (out, total)
    }

    #[test]
    fn gpu_scan_matches_cpu_on_odd_lengths() {
        let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
        for n in [1usize, 255, 256, 257, 1_023, 1_024, 1_025, 15_071, 65_537, 1_048_577, 1_000_003] {
            let input: Vec<u32> = (0..n as u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 28) & 7).collect();
            let (expect, expect_total) = exclusive_scan(&input);
            let (out, total) = run(&ctx, &input, ScanLength::Static(n as u32), n as u32);
            assert_eq!(total, expect_total, "n = {n}");
            assert!(out == expect, "n = {n}: first mismatch at {:?}", out.iter().zip(&expect).position(|(a, b)| a != b));
        }
    }

    #[test]
    fn gpu_scan_in_more_than_one_dispatch_row() {
        // 16.8M elements need 16,399 workgroups of 1,024 in the first level, more than a row of
        // 16,384 (dispatch::MAX_WORKGROUPS_X): the 2-D grid of `workgroup_grid` (two rows of 8,200),
        // the same function that lays out every per-particle pass beyond 4.2M particles.
        let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
        let n = 16_384usize * BLOCK as usize + 15_071;
        let input: Vec<u32> = (0..n as u32).map(|i| i & 1).collect();
        let (expect, expect_total) = exclusive_scan(&input);
        let (out, total) = run(&ctx, &input, ScanLength::Static(n as u32), n as u32);
        assert_eq!(total, expect_total);
        assert!(out == expect, "first mismatch at {:?}", out.iter().zip(&expect).position(|(a, b)| a != b));
    }

    #[test]
    fn gpu_scan_takes_its_length_from_the_gpu() {
        let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
        // Capacity for 100,000 but the GPU-resident length says 15,071: the tail is untouched.
        let input: Vec<u32> = (0..100_000u32).map(|i| i % 5).collect();
        let (expect, expect_total) = exclusive_scan(&input[..15_071]);
        let scan = GpuScan::new(&ctx, "test", 100_000, ScanLength::Dynamic(1)).unwrap();
        let data = ctx.storage_init("sph:buffer:test-data", &input);
        let len_buf = ctx.storage_init("sph:buffer:test-length", &[0u32, 15_071, 0, 0]);
        let bindings = scan.bind(&ctx, &data, Some(&len_buf)).unwrap();
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        scan.encode(&mut encoder, &bindings);
        ctx.queue.submit([encoder.finish()]);
        let out = ctx.read_back::<u32>(&data, input.len());
        assert_eq!(&out[..15_071], &expect[..]);
        assert_eq!(&out[15_071..], &input[15_071..]);
        assert_eq!(ctx.read_back::<u32>(scan.total_buffer(), 1)[0], expect_total);
    }
}
