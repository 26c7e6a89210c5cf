//! The wgpu device the simulation runs on, and small buffer helpers.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};

use wgpu::util::DeviceExt;

use super::pipelines::{PipelineError, SphPipelines};
use super::precision::Precision;
use crate::gpu::{AdapterSummary, NoAdapter};

thread_local! {
    /// Compute dispatches recorded by the engine on this thread since it started (every dispatch
    /// site calls [`count_dispatch`]); [`crate::sim::engine::GpuSimulation::dispatches_per_step`]
    /// reads it around a recording on its own thread. Per thread, so that recordings on other
    /// threads (parallel tests, the render world) do not enter the count: a process-wide counter
    /// made `dispatches_per_step` flaky under parallel tests.
    static DISPATCHES: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// Counts one recorded compute dispatch (on the calling thread).
#[inline]
pub fn count_dispatch() {
    DISPATCHES.with(|d| d.set(d.get() + 1));
}

/// Compute dispatches recorded on the calling thread since it started.
pub fn dispatches_recorded() -> u64 {
    DISPATCHES.with(std::cell::Cell::get)
}


/// A device and its queue. In a Bevy app these come from the render world; tests and the bench
/// create their own with [`GpuContext::new`].
pub struct GpuContext {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// What the adapter is.
    pub adapter: AdapterSummary,
    /// Bytes of the buffers created through this context (see [`GpuContext::bytes_allocated`]).
    allocated: AtomicU64,
    /// Compute pipelines created through this context (see [`GpuContext::pipelines_created`]).
    pipelines_created: AtomicU64,
    /// The pipeline set of this device, compiled once (see [`GpuContext::pipelines`]).
    pipelines: OnceLock<Result<Arc<SphPipelines>, PipelineError>>,
    /// How the particle buffers store their records (see [`GpuContext::with_precision`]).
    precision: Precision,
}

/// How a buffer is bound in a compute shader.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BufferKind {
    /// `var<uniform>`.
    Uniform,
    /// `var<storage, read>`.
    ReadOnly,
    /// `var<storage, read_write>`.
    ReadWrite,
}

/// Why no device could be created.
#[derive(Debug)]
pub enum GpuError {
    /// No adapter.
    NoAdapter(NoAdapter),
    /// The adapter refused the device.
    Device(String),
    /// The adapter lacks a capability the passes need (named).
    Unsupported(String),
}

impl std::fmt::Display for GpuError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            GpuError::NoAdapter(e) => write!(f, "{e}"),
            GpuError::Device(e) => write!(f, "the GPU adapter refused to create a device: {e}"),
            GpuError::Unsupported(e) => write!(f, "the GPU adapter cannot run the simulation: {e}"),
        }
    }
}

impl std::error::Error for GpuError {}

/// What the passes need of an adapter, compute shaders (`flags`) and its limits, with a message
/// naming what is missing: the plugin's `finish` and every [`GpuContext::new`] call it.
pub fn check_adapter(flags: wgpu::DownlevelFlags, limits: &wgpu::Limits) -> Result<(), String> {
    if !flags.contains(wgpu::DownlevelFlags::COMPUTE_SHADERS) {
        return Err("the GPU does not support compute shaders".to_string());
    }
    check_limits(limits)
}

/// The device limits the passes need, with a message naming what is missing (the plugin's
/// [`check_capabilities`](super::plugin::check_capabilities) and [`check_adapter`]).
pub fn check_limits(limits: &wgpu::Limits) -> Result<(), String> {
    use super::plugin::{REQUIRED_STORAGE_BINDING_BYTES, REQUIRED_STORAGE_BUFFERS};
    if limits.max_storage_buffers_per_shader_stage < REQUIRED_STORAGE_BUFFERS {
        return Err(format!(
            "the GPU allows {} storage buffers per shader stage, the simulation needs {REQUIRED_STORAGE_BUFFERS}",
            limits.max_storage_buffers_per_shader_stage
        ));
    }
    if limits.max_storage_buffer_binding_size < REQUIRED_STORAGE_BINDING_BYTES {
        return Err(format!(
            "the GPU allows storage buffers of {} bytes, the simulation needs {REQUIRED_STORAGE_BINDING_BYTES}",
            limits.max_storage_buffer_binding_size
        ));
    }
    let workgroup = super::dispatch::WORKGROUP;
    if limits.max_compute_workgroup_size_x < workgroup || limits.max_compute_invocations_per_workgroup < workgroup {
        return Err(format!("the GPU does not support compute workgroups of {workgroup} invocations"));
    }
    let rows = super::dispatch::MAX_WORKGROUPS_X;
    if limits.max_compute_workgroups_per_dimension < rows {
        return Err(format!(
            "the GPU allows {} compute workgroups per dimension, the simulation needs {rows}",
            limits.max_compute_workgroups_per_dimension
        ));
    }
    // The statistics pass keeps one `Partial` per invocation in workgroup memory.
    let tile = workgroup * super::stats::PARTIAL_BYTES;
    if limits.max_compute_workgroup_storage_size < tile {
        return Err(format!(
            "the GPU offers {} bytes of workgroup memory, the statistics pass needs {tile}",
            limits.max_compute_workgroup_storage_size
        ));
    }
    Ok(())
}

/// The features timestamps inside a command encoder need (the plugin's frame timing, the
/// bench's phase times).
pub const TIMESTAMP_FEATURES: wgpu::Features = wgpu::Features::TIMESTAMP_QUERY.union(wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS);

impl GpuContext {
    /// Creates a device on the adapter chosen by the environment (see [`crate::gpu`]), with the
    /// adapter's own limits.
    pub fn new() -> Result<Self, GpuError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = crate::gpu::request_adapter(&instance).map_err(GpuError::NoAdapter)?;
        let summary = crate::gpu::summary(&adapter);
        // The plugin's check (Plugin::finish), for the bench, the runner and the tests too.
        check_adapter(adapter.get_downlevel_capabilities().flags, &adapter.limits()).map_err(|e| GpuError::Unsupported(format!("{}: {e}", summary.name)))?;
        // Timestamp queries where the adapter has them (the bench times each pass with them).
        let desc = wgpu::DeviceDescriptor {
            label: Some("sph:device"),
            required_limits: adapter.limits(),
            required_features: adapter.features() & TIMESTAMP_FEATURES,
            ..Default::default()
        };
        let (device, queue) = bevy::tasks::block_on(adapter.request_device(&desc)).map_err(|e| GpuError::Device(e.to_string()))?;
        Ok(Self::from_device(device, queue, summary))
    }

    /// A context over an existing device (the render world's).
    pub fn from_device(device: wgpu::Device, queue: wgpu::Queue, adapter: AdapterSummary) -> Self {
        Self {
            device,
            queue,
            adapter,
            allocated: AtomicU64::new(0),
            pipelines_created: AtomicU64::new(0),
            pipelines: OnceLock::new(),
            precision: Precision::Fp32,
        }
    }

    /// This context storing particle records in `precision` ([`Precision::Fp32`] by default):
    /// every simulation, emitter and render grid made on it uses that precision, and its pipeline
    /// set is compiled for it (a set compiled before is dropped).
    pub fn with_precision(self, precision: Precision) -> Self {
        Self { precision, pipelines: OnceLock::new(), ..self }
    }

    /// The precision of the particle records on this context.
    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// The pipeline set of this device: compiled on the first call (or taken from
    /// [`GpuContext::install_pipelines`]), then shared by every simulation, emitter and render grid
    /// made on this context. A failure is kept too: it names the pipeline, and nothing retries.
    pub fn pipelines(&self) -> Result<Arc<SphPipelines>, PipelineError> {
        self.pipelines.get_or_init(|| SphPipelines::new(self).map(Arc::new)).clone()
    }

    /// Hands over a set compiled elsewhere (on a background thread, with a context over the same
    /// device) that created `created` pipelines; ignored when this context has its set already.
    pub fn install_pipelines(&self, set: Result<Arc<SphPipelines>, PipelineError>, created: u64) {
        if self.pipelines.set(set).is_ok() {
            self.pipelines_created.fetch_add(created, Ordering::Relaxed);
        }
    }

    /// Whether the pipeline set is there (compiled or failed).
    pub fn has_pipelines(&self) -> bool {
        self.pipelines.get().is_some()
    }

    /// Compute pipelines created through this context so far (the pipeline set's, and any made
    /// with [`GpuContext::compute_pipeline`]).
    pub fn pipelines_created(&self) -> u64 {
        self.pipelines_created.load(Ordering::Relaxed)
    }

    /// Whether the device is Mesa's llvmpipe (lavapipe), whose shader compiler (gallivm,
    /// `LP_MAX_TGSI_LOOP_ITERATIONS`) ends every loop of a SIMD group once the group has run
    /// 65,535 loop iterations in all: a very long neighbour search comes out short there
    /// ([`super::engine::GpuStepState::loop_limit_warning`]). Hardware GPUs have no such limit.
    pub fn loop_limited(&self) -> bool {
        self.adapter.name.starts_with("llvmpipe")
    }

    /// Bytes of buffers created through [`GpuContext::storage`], [`GpuContext::storage_init`] and
    /// [`GpuContext::uniform`] so far (buffers dropped are not subtracted): the difference around a
    /// construction is what it allocated.
    pub fn bytes_allocated(&self) -> u64 {
        self.allocated.load(Ordering::Relaxed)
    }

    /// A storage buffer initialised with `data`.
    pub fn storage_init<T: bytemuck::Pod>(&self, label: &str, data: &[T]) -> wgpu::Buffer {
        self.allocated.fetch_add(std::mem::size_of_val(data) as u64, Ordering::Relaxed);
        self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: bytemuck::cast_slice(data),
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
        })
    }

    /// A zeroed storage buffer of `size` bytes (at least 16).
    pub fn storage(&self, label: &str, size: u64, extra: wgpu::BufferUsages) -> wgpu::Buffer {
        self.allocated.fetch_add(size.max(16), Ordering::Relaxed);
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: size.max(16),
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST | extra,
            mapped_at_creation: false,
        })
    }

    /// A uniform buffer holding `value`.
    pub fn uniform<T: bytemuck::Pod>(&self, label: &str, value: &T) -> wgpu::Buffer {
        self.allocated.fetch_add(std::mem::size_of::<T>() as u64, Ordering::Relaxed);
        self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: bytemuck::bytes_of(value),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        })
    }

    /// Copies `len` elements of `buffer` back to the CPU (blocking; tests and tools only, never
    /// inside a simulation step).
    pub fn read_back<T: bytemuck::Pod>(&self, buffer: &wgpu::Buffer, len: usize) -> Vec<T> {
        let size = (len * std::mem::size_of::<T>()) as u64;
        if size == 0 {
            return Vec::new();
        }
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("sph:buffer:readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut encoder = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("sph:readback") });
        encoder.copy_buffer_to_buffer(buffer, 0, &staging, 0, size);
        self.queue.submit([encoder.finish()]);
        let slice = staging.slice(..);
        slice.map_async(wgpu::MapMode::Read, |r| r.expect("map readback buffer"));
        self.device.poll(wgpu::PollType::wait_indefinitely()).expect("device poll");
        let data = bytemuck::cast_slice(&slice.get_mapped_range()).to_vec();
        staging.unmap();
        data
    }

    /// Creates a compute pipeline from WGSL source (layout from the shader), turning shader and
    /// pipeline errors into a `Result` instead of a panic.
    pub fn compute_pipeline(&self, label: &str, source: &str, entry: &str) -> Result<wgpu::ComputePipeline, PipelineError> {
        self.compute_pipeline_with_layout(label, source, entry, None)
    }

    /// Records one compute pass with one dispatch: indirect from `args` (at byte 0), or a single
    /// workgroup when `args` is `None`.
    pub fn pass(encoder: &mut wgpu::CommandEncoder, label: &str, pipeline: &wgpu::ComputePipeline, group: &wgpu::BindGroup, args: Option<&wgpu::Buffer>) {
        let mut pass = super::profile::begin_pass(encoder, label);
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, group, &[]);
        count_dispatch();
        match args {
            Some(args) => pass.dispatch_workgroups_indirect(args, 0),
            None => pass.dispatch_workgroups(1, 1, 1),
        }
    }

    /// A bind group of whole buffers at the given bindings.
    pub fn bind_group(&self, label: &str, layout: &wgpu::BindGroupLayout, buffers: &[(u32, &wgpu::Buffer)]) -> wgpu::BindGroup {
        let entries: Vec<wgpu::BindGroupEntry<'_>> =
            buffers.iter().map(|&(binding, buffer)| wgpu::BindGroupEntry { binding, resource: buffer.as_entire_binding() }).collect();
        self.device.create_bind_group(&wgpu::BindGroupDescriptor { label: Some(label), layout, entries: &entries })
    }

    /// A bind group layout of compute-stage buffers, in binding order `0..`.
    pub fn buffer_layout(&self, label: &str, kinds: &[BufferKind]) -> wgpu::BindGroupLayout {
        let entries: Vec<(u32, BufferKind)> = kinds.iter().enumerate().map(|(i, &kind)| (i as u32, kind)).collect();
        self.layout_of(label, &entries)
    }

    /// A bind group layout of compute-stage buffers at the given bindings.
    pub fn layout_of(&self, label: &str, bindings: &[(u32, BufferKind)]) -> wgpu::BindGroupLayout {
        let entries: Vec<wgpu::BindGroupLayoutEntry> = bindings
            .iter()
            .map(|&(binding, kind)| wgpu::BindGroupLayoutEntry {
                binding,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: match kind {
                        BufferKind::Uniform => wgpu::BufferBindingType::Uniform,
                        BufferKind::ReadOnly => wgpu::BufferBindingType::Storage { read_only: true },
                        BufferKind::ReadWrite => wgpu::BufferBindingType::Storage { read_only: false },
                    },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            })
            .collect();
        self.device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some(label), entries: &entries })
    }

    /// Creates a compute pipeline with an explicit bind group layout for group 0 (so that several
    /// pipelines can share bind groups).
    pub fn compute_pipeline_with_layout(
        &self,
        label: &str,
        source: &str,
        entry: &str,
        layout: Option<&wgpu::BindGroupLayout>,
    ) -> Result<wgpu::ComputePipeline, PipelineError> {
        self.compute_pipeline_specialised(label, source, entry, layout, &[])
    }

    /// Creates a compute pipeline with values for the shader's `override` constants.
    pub fn compute_pipeline_specialised(
        &self,
        label: &str,
        source: &str,
        entry: &str,
        layout: Option<&wgpu::BindGroupLayout>,
        constants: &[(&str, f64)],
    ) -> Result<wgpu::ComputePipeline, PipelineError> {
        let module = self.shader_module(label, source)?;
        self.pipeline_from_module(label, &module, entry, layout, constants)
    }

    /// Compiles a WGSL shader module, turning compilation errors into a `Result`.
    pub fn shader_module(&self, label: &str, source: &str) -> Result<wgpu::ShaderModule, PipelineError> {
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = self.device.create_shader_module(wgpu::ShaderModuleDescriptor { label: Some(label), source: wgpu::ShaderSource::Wgsl(source.into()) });
        match bevy::tasks::block_on(scope.pop()) {
            Some(e) => Err(PipelineError { label: label.to_string(), message: e.to_string() }),
            None => Ok(module),
        }
    }

    /// Creates a compute pipeline from a compiled module (layout from the shader unless given),
    /// counted by [`GpuContext::pipelines_created`]; errors are a `Result`, not a panic.
    pub fn pipeline_from_module(
        &self,
        label: &str,
        module: &wgpu::ShaderModule,
        entry: &str,
        layout: Option<&wgpu::BindGroupLayout>,
        constants: &[(&str, f64)],
    ) -> Result<wgpu::ComputePipeline, PipelineError> {
        let pipeline_layout = layout.map(|l| {
            self.device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(label),
                bind_group_layouts: &[Some(l)],
                immediate_size: 0,
            })
        });
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        self.pipelines_created.fetch_add(1, Ordering::Relaxed);
        let pipeline = self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(label),
            layout: pipeline_layout.as_ref(),
            module,
            entry_point: Some(entry),
            compilation_options: wgpu::PipelineCompilationOptions { constants, ..Default::default() },
            cache: None,
        });
        match bevy::tasks::block_on(scope.pop()) {
            Some(e) => Err(PipelineError { label: label.to_string(), message: e.to_string() }),
            None => Ok(pipeline),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_broken_shader_is_an_error_naming_the_pipeline() {
        let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
        let err = ctx
            .compute_pipeline("sph:pipeline:broken", "@compute @workgroup_size(1) fn main() { let x: u32 = 1.5; }", "main")
            .unwrap_err();
        assert_eq!(err.label, "sph:pipeline:broken");
        let err = err.to_string();
        assert!(err.contains("sph:pipeline:broken"), "{err}");
        let err = ctx.compute_pipeline("sph:pipeline:missing-entry", "@compute @workgroup_size(1) fn main() {}", "nope").unwrap_err().to_string();
        assert!(err.contains("sph:pipeline:missing-entry"), "{err}");
    }

    /// The device this runs on passes the capability check (GpuContext::new ran it); WebGPU's
    /// downlevel limits (4 storage buffers per stage) fail it with the limit and the need named,
    /// and each other limit the check reads is named when it alone falls short.
    #[test]
    fn the_capability_check_names_the_limit_that_falls_short() {
        let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
        check_limits(&ctx.device.limits()).unwrap_or_else(|e| panic!("{e}"));
        check_adapter(wgpu::DownlevelFlags::all(), &ctx.device.limits()).unwrap_or_else(|e| panic!("{e}"));
        let err = check_adapter(wgpu::DownlevelFlags::empty(), &ctx.device.limits()).unwrap_err();
        assert!(err.contains("compute shaders"), "{err}");
        let err = check_limits(&wgpu::Limits::downlevel_defaults()).unwrap_err();
        assert!(err.contains("4 storage buffers") && err.contains("needs 11"), "{err}");
        let good = ctx.device.limits();
        let rows = super::super::dispatch::MAX_WORKGROUPS_X - 1;
        let short = [
            ("storage buffers of 1024 bytes".to_string(), wgpu::Limits { max_storage_buffer_binding_size: 1024, ..good.clone() }),
            ("workgroups of".to_string(), wgpu::Limits { max_compute_invocations_per_workgroup: 32, ..good.clone() }),
            (format!("allows {rows} compute workgroups per dimension"), wgpu::Limits { max_compute_workgroups_per_dimension: rows, ..good.clone() }),
            ("1024 bytes of workgroup memory".to_string(), wgpu::Limits { max_compute_workgroup_storage_size: 1024, ..good.clone() }),
        ];
        for (named, limits) in short {
            let err = check_limits(&limits).unwrap_err();
            assert!(err.contains(&named), "'{named}' not in: {err}");
        }
    }
}
