//! The **pipeline set**: every compute pipeline of the engine and of the render grid, compiled once
//! per device and shared by every simulation, emitter and render grid built on that device.
//!
//! A scene change, a reset, buffer growth or a new emitter allocates buffers and bind groups only;
//! nothing is compiled after [`SphPipelines::new`] (the test `nothing_compiles_after_the_set`
//! counts pipeline creations through [`GpuContext::pipelines_created`]). In an app the set is
//! compiled on a background thread as soon as the plugin is finished (see
//! [`crate::sim::render`]), so a game's frames go on while lavapipe or the driver compiles.
//!
//! Each [`Kernel`] keeps the WGSL names of the bindings its entry point uses (naga reflection of
//! its module), and bind groups are made **by name** ([`Kernel::bind`]): a pass hands over its
//! buffers as `("particles", &buffer)` pairs, so binding numbers live in the WGSL alone, and a
//! missing buffer or a buffer without the usage the shader declares is an error naming the kernel
//! and the binding, not a wgpu validation panic.

use wgpu::naga;

use super::context::{BufferKind, GpuContext};
use super::error::{BindingError, BindingProblem};
use super::shader::{with_colliders, with_common, with_neighbours};

/// Why the pipeline set could not be built: the pipeline's label and what went wrong.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PipelineError {
    /// The pipeline (`sph:pipeline:...`) or shader module (`sph:shader:...`) that failed.
    pub label: String,
    /// The compiler's or the device's message.
    pub message: String,
}

impl PipelineError {
    fn new(label: &str, message: impl Into<String>) -> Self {
        Self { label: label.to_string(), message: message.into() }
    }
}

impl std::fmt::Display for PipelineError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.label, self.message)
    }
}

impl std::error::Error for PipelineError {}

/// One binding an entry point uses: the WGSL variable `name` at `@group(group) @binding(binding)`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct KernelBinding {
    /// Bind group index.
    pub group: u32,
    /// Binding index.
    pub binding: u32,
    /// The WGSL variable's name.
    pub name: String,
    /// How the variable is declared.
    pub kind: BufferKind,
}

/// A compute pipeline with the names of its bindings.
#[derive(Clone, Debug)]
pub struct Kernel {
    label: &'static str,
    pipeline: wgpu::ComputePipeline,
    /// The explicit layout of group 0 when several kernels share bind groups (the scan levels).
    layout: Option<wgpu::BindGroupLayout>,
    bindings: Vec<KernelBinding>,
}

impl Kernel {
    /// The pipeline.
    pub fn pipeline(&self) -> &wgpu::ComputePipeline {
        &self.pipeline
    }

    /// Its label (`sph:pipeline:...`).
    pub fn label(&self) -> &'static str {
        self.label
    }

    /// The bindings the entry point uses (for kernels sharing a layout, those any of them uses).
    pub fn bindings(&self) -> &[KernelBinding] {
        &self.bindings
    }

    /// A bind group for `group` from named buffers: every binding of the group that the entry
    /// point uses must be among `buffers` (by WGSL name) with the usage its declaration needs;
    /// names the entry point does not use are ignored, so a pass may offer one list to all its
    /// kernels.
    pub fn bind(&self, ctx: &GpuContext, group: u32, buffers: &[(&str, &wgpu::Buffer)]) -> Result<wgpu::BindGroup, BindingError> {
        let mut entries = Vec::new();
        for b in self.bindings.iter().filter(|b| b.group == group) {
            let error = |problem| BindingError { kernel: self.label, name: b.name.clone(), group, binding: b.binding, problem };
            let Some(&(_, buffer)) = buffers.iter().find(|(name, _)| *name == b.name) else {
                return Err(error(BindingProblem::Missing));
            };
            let needed = if b.kind == BufferKind::Uniform { wgpu::BufferUsages::UNIFORM } else { wgpu::BufferUsages::STORAGE };
            if !buffer.usage().contains(needed) {
                return Err(error(BindingProblem::Usage { declared: b.kind, usages: buffer.usage() }));
            }
            entries.push(wgpu::BindGroupEntry { binding: b.binding, resource: buffer.as_entire_binding() });
        }
        let layout = match (&self.layout, group) {
            (Some(layout), 0) => layout.clone(),
            _ => self.pipeline.get_bind_group_layout(group),
        };
        let label = self.label.replacen("sph:pipeline:", "sph:bind-group:", 1);
        Ok(ctx.device.create_bind_group(&wgpu::BindGroupDescriptor { label: Some(&label), layout: &layout, entries: &entries }))
    }

    /// Records one compute pass with one dispatch of this kernel: indirect from `args` (at byte
    /// 0), or a single workgroup when `args` is `None`.
    pub fn pass(&self, encoder: &mut wgpu::CommandEncoder, label: &str, groups: &[&wgpu::BindGroup], args: Option<&wgpu::Buffer>) {
        let mut pass = super::profile::begin_pass(encoder, label);
        self.dispatch(&mut pass, groups, args);
    }

    /// Records one dispatch of this kernel into an open compute pass (several kernels can share
    /// one pass: wgpu orders each dispatch's storage writes before the next dispatch reads them,
    /// a barrier per dispatch, as between passes, without a pass's recording cost).
    pub fn dispatch(&self, pass: &mut wgpu::ComputePass<'_>, groups: &[&wgpu::BindGroup], args: Option<&wgpu::Buffer>) {
        pass.set_pipeline(&self.pipeline);
        for (i, group) in groups.iter().enumerate() {
            pass.set_bind_group(i as u32, *group, &[]);
        }
        super::context::count_dispatch();
        match args {
            Some(args) => pass.dispatch_workgroups_indirect(args, 0),
            None => pass.dispatch_workgroups(1, 1, 1),
        }
    }
}

/// A WGSL module: its naga reflection and the device's shader module.
struct Module {
    label: &'static str,
    naga: naga::Module,
    info: naga::valid::ModuleInfo,
    shader: wgpu::ShaderModule,
}

fn module(ctx: &GpuContext, label: &'static str, source: &str) -> Result<Module, PipelineError> {
    let parsed = naga::front::wgsl::parse_str(source).map_err(|e| PipelineError::new(label, e.emit_to_string(source)))?;
    let info = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
        .validate(&parsed)
        .map_err(|e| PipelineError::new(label, e.emit_to_string(source)))?;
    let shader = ctx.shader_module(label, source)?;
    Ok(Module { label, naga: parsed, info, shader })
}

/// The bindings of `entry` in `module` (every one of the module's when `all`).
fn reflect(module: &Module, label: &str, entry: &str, all: bool) -> Result<Vec<KernelBinding>, PipelineError> {
    let index = module
        .naga
        .entry_points
        .iter()
        .position(|e| e.name == entry)
        .ok_or_else(|| PipelineError::new(label, format!("no entry point `{entry}` in {}", module.label)))?;
    let uses = module.info.get_entry_point(index);
    let mut bindings = Vec::new();
    for (handle, var) in module.naga.global_variables.iter() {
        let Some(rb) = &var.binding else { continue };
        if !all && uses[handle].is_empty() {
            continue;
        }
        let kind = match var.space {
            naga::AddressSpace::Uniform => BufferKind::Uniform,
            naga::AddressSpace::Storage { access } if access.contains(naga::StorageAccess::STORE) => BufferKind::ReadWrite,
            naga::AddressSpace::Storage { .. } => BufferKind::ReadOnly,
            _ => continue,
        };
        let name = var.name.clone().ok_or_else(|| PipelineError::new(label, "a binding without a name"))?;
        bindings.push(KernelBinding { group: rb.group, binding: rb.binding, name, kind });
    }
    bindings.sort_by_key(|b| (b.group, b.binding));
    Ok(bindings)
}

fn kernel(ctx: &GpuContext, module: &Module, label: &'static str, entry: &str) -> Result<Kernel, PipelineError> {
    specialised(ctx, module, label, entry, &[])
}

fn specialised(ctx: &GpuContext, module: &Module, label: &'static str, entry: &str, constants: &[(&str, f64)]) -> Result<Kernel, PipelineError> {
    let bindings = reflect(module, label, entry, false)?;
    let pipeline = ctx.pipeline_from_module(label, &module.shader, entry, None, constants)?;
    Ok(Kernel { label, pipeline, layout: None, bindings })
}

/// Kernels of `module` sharing one explicit group-0 layout: the union of the bindings their entry
/// points use, with the access each declares (so that one bind group serves them all).
fn sharing_layout(ctx: &GpuContext, module: &Module, kernels: &[(&'static str, &str)]) -> Result<Vec<Kernel>, PipelineError> {
    let mut shared: Vec<KernelBinding> = Vec::new();
    for &(label, entry) in kernels {
        for b in reflect(module, label, entry, false)? {
            if b.group != 0 {
                return Err(PipelineError::new(label, "a shared layout covers group 0 only"));
            }
            if !shared.contains(&b) {
                shared.push(b);
            }
        }
    }
    shared.sort_by_key(|b| b.binding);
    let entries: Vec<(u32, BufferKind)> = shared.iter().map(|b| (b.binding, b.kind)).collect();
    let layout = ctx.layout_of(module.label, &entries);
    kernels
        .iter()
        .map(|&(label, entry)| {
            let pipeline = ctx.pipeline_from_module(label, &module.shader, entry, Some(&layout), &[])?;
            Ok(Kernel { label, pipeline, layout: Some(layout.clone()), bindings: shared.clone() })
        })
        .collect()
}

/// The prefix sum's kernels (`scan.wgsl`): block scan and add share one layout.
#[derive(Clone, Debug)]
pub struct ScanKernels {
    /// Scans one level in blocks of `WORKGROUP` (256).
    pub scan: Kernel,
    /// Adds the scanned block sums back.
    pub add: Kernel,
    /// Writes the indirect arguments of every level from the (GPU-resident) length.
    pub args: Kernel,
}

/// Every compute pipeline of the crate, compiled once per device (see the module docs).
#[derive(Clone, Debug)]
pub struct SphPipelines {
    /// `dispatch.wgsl`: indirect arguments from the live count.
    pub particle_args: Kernel,
    /// `scan.wgsl`.
    pub scan: ScanKernels,
    /// `bin.wgsl`: bucket and key of each particle.
    pub bin_count: Kernel,
    /// `bin_sort.wgsl`: each bucket ordered by (key, index).
    pub bin_sort: Kernel,
    /// `sort.wgsl`: the counting sort the binning and the neighbour grid share.
    pub sort: SortKernels,
    /// `merge.wgsl`: run heads.
    pub merge_heads: Kernel,
    /// `merge.wgsl`: one particle per run.
    pub merge_runs: Kernel,
    /// `copy.wgsl`: the fixed-sampling copy in place of the merge.
    pub copy: Kernel,
    /// `copy.wgsl`: the fixed-sampling copy into the binning's order (`AdaptiveParams::reorder_fixed`).
    pub copy_sorted: Kernel,
    /// `step.wgsl`: step control.
    pub step: StepKernels,
    /// `grid.wgsl`, in build order.
    pub grid: GridKernels,
    /// `interact.wgsl` with `FORCES = 0`: the density gather.
    pub interact_density: Kernel,
    /// `interact.wgsl` with `FORCES = 1`: the force gather.
    pub interact_forces: Kernel,
    /// `update.wgsl`: density update and Eq 3.
    pub advance_density: Kernel,
    /// `update.wgsl`: integration, walls, classification.
    pub integrate: Kernel,
    /// `split.wgsl`.
    pub split_mark: Kernel,
    /// `split.wgsl`.
    pub split_write: Kernel,
    /// `split.wgsl`.
    pub split_finish: Kernel,
    /// `split.wgsl`: the drained mass.
    pub split_drained: Kernel,
    /// `stats.wgsl`.
    pub stats_partial: Kernel,
    /// `stats.wgsl`.
    pub stats_final: Kernel,
    /// `checkpoint.wgsl`: the particles kept or put back.
    pub checkpoint_particles: Kernel,
    /// `checkpoint.wgsl`: the step state kept or put back.
    pub checkpoint_state: Kernel,
    /// `surface.wgsl`.
    pub surface_mark: Kernel,
    /// `surface.wgsl`.
    pub surface_write: Kernel,
    /// `surface.wgsl`.
    pub surface_finish: Kernel,
    /// `emit.wgsl`: one emitter's layer.
    pub emit: Kernel,
    /// `render_grid.wgsl`: surface items.
    pub render_collect: Kernel,
    /// `render_grid.wgsl`: entries per render cell.
    pub render_count: Kernel,
    /// `render_grid.wgsl`: entries into their cells.
    pub render_scatter: Kernel,
    /// `dfsph.wgsl` and `dfsph_control.wgsl`: the divergence-free solver.
    pub dfsph: DfsphKernels,
}

/// The kernels of the DFSPH solver: the gathers of `dfsph.wgsl` (one entry point specialised by
/// `MODE` and `DENSITY_SOLVE`) and the control kernels of `dfsph_control.wgsl`.
#[derive(Clone, Debug)]
pub struct DfsphKernels {
    /// Summed density, alpha, viscosity, classification measures.
    pub gather: Kernel,
    /// The divergence solve's rates and increments.
    pub divergence_rates: Kernel,
    /// The divergence solve's velocity update.
    pub divergence_apply: Kernel,
    /// The constant-density solve's rates and increments.
    pub density_rates: Kernel,
    /// The constant-density solve's velocity update.
    pub density_apply: Kernel,
    /// Starts the divergence solve.
    pub begin_divergence: Kernel,
    /// Starts the constant-density solve.
    pub begin_density: Kernel,
    /// Convergence of the divergence solve.
    pub check_divergence: Kernel,
    /// Convergence of the constant-density solve.
    pub check_density: Kernel,
    /// v_max and a_max of the flow.
    pub reduce_flow: Kernel,
    /// The CFL time step.
    pub choose_dt: Kernel,
    /// Non-pressure accelerations and the warm start.
    pub predict: Kernel,
    /// Positions, walls, classification, h, warm start.
    pub finish: Kernel,
    /// The density solve's report.
    pub report: Kernel,
    /// The switch to the weakly compressible solver.
    pub leave: Kernel,
}

impl DfsphKernels {
    fn all(&self) -> [&Kernel; 15] {
        [
            &self.gather,
            &self.divergence_rates,
            &self.divergence_apply,
            &self.density_rates,
            &self.density_apply,
            &self.begin_divergence,
            &self.begin_density,
            &self.check_divergence,
            &self.check_density,
            &self.reduce_flow,
            &self.choose_dt,
            &self.predict,
            &self.finish,
            &self.report,
            &self.leave,
        ]
    }
}

/// The kernels of `sort.wgsl`: the counting sort's shared steps.
#[derive(Clone, Debug)]
pub struct SortKernels {
    /// One thread per bucket in use: indirect arguments.
    pub bucket_args: Kernel,
    /// Zeroes the counts of the buckets in use.
    pub clear: Kernel,
    /// Indices into their buckets.
    pub scatter: Kernel,
}

/// The kernels of `step.wgsl`: reductions, time step, step counters.
#[derive(Clone, Debug)]
pub struct StepKernels {
    /// Clears the reduction words.
    pub reset_reductions: Kernel,
    /// `h_min`, `h_max`, `v_max`.
    pub reduce_h: Kernel,
    /// The time step (CFL).
    pub choose_dt: Kernel,
    /// Remembers the live count before the merge.
    pub mark_step_start: Kernel,
    /// Counts the merged particles.
    pub count_merges: Kernel,
    /// Counts the step, advances the time.
    pub finish_step: Kernel,
    /// The binning table in use for the live count.
    pub setup_bin_table: Kernel,
}

/// The kernels of `grid.wgsl`: the neighbour levels and table.
#[derive(Clone, Debug)]
pub struct GridKernels {
    /// Neighbour levels from `h_min`.
    pub setup_levels: Kernel,
    /// Each level's largest `h`.
    pub reduce_levels: Kernel,
    /// Cell sizes and the table in use.
    pub setup_grid: Kernel,
    /// Particles per bucket.
    pub count_cells: Kernel,
    /// Each bucket ordered by particle index.
    pub sort_cells: Kernel,
}

impl SphPipelines {
    /// Compiles the whole set on `ctx`'s device (every WGSL module once, then its entry points).
    pub fn new(ctx: &GpuContext) -> Result<Self, PipelineError> {
        let precision = ctx.precision();
        let common = |label, src: &str| module(ctx, label, &with_common(src, precision));
        let dispatch = module(ctx, "sph:shader:dispatch", &super::shader::with_prelude(include_str!("../../shaders/dispatch.wgsl")))?;
        let scan = module(ctx, "sph:shader:scan", &super::shader::with_prelude(include_str!("../../shaders/scan.wgsl")))?;
        let bin = common("sph:shader:bin", include_str!("../../shaders/bin.wgsl"))?;
        let bin_sort = common("sph:shader:bin-sort", include_str!("../../shaders/bin_sort.wgsl"))?;
        let sort = common("sph:shader:sort", include_str!("../../shaders/sort.wgsl"))?;
        let merge = common("sph:shader:merge", include_str!("../../shaders/merge.wgsl"))?;
        let copy = common("sph:shader:copy", include_str!("../../shaders/copy.wgsl"))?;
        let step = common("sph:shader:step", include_str!("../../shaders/step.wgsl"))?;
        let grid = common("sph:shader:grid", include_str!("../../shaders/grid.wgsl"))?;
        let interact = module(ctx, "sph:shader:interact", &with_neighbours(include_str!("../../shaders/interact.wgsl"), false, precision))?;
        let update = common("sph:shader:update", include_str!("../../shaders/update.wgsl"))?;
        let split = module(ctx, "sph:shader:split", &with_colliders(&super::shader::split_source(), precision))?;
        let stats = common("sph:shader:stats", include_str!("../../shaders/stats.wgsl"))?;
        let checkpoint = common("sph:shader:checkpoint", include_str!("../../shaders/checkpoint.wgsl"))?;
        let surface = common("sph:shader:surface", include_str!("../../shaders/surface.wgsl"))?;
        let emit = common("sph:shader:emit", include_str!("../../shaders/emit.wgsl"))?;
        let render = common("sph:shader:render-grid", &super::shader::render_grid_source())?;
        let dfsph = module(ctx, "sph:shader:dfsph", &with_neighbours(include_str!("../../shaders/dfsph.wgsl"), true, precision))?;
        let dfsph_control = module(ctx, "sph:shader:dfsph-control", &with_colliders(include_str!("../../shaders/dfsph_control.wgsl"), precision))?;

        let [scan_blocks, scan_add]: [Kernel; 2] =
            sharing_layout(ctx, &scan, &[("sph:pipeline:scan-blocks", "scan_blocks"), ("sph:pipeline:scan-add", "add_block_sums")])?
                .try_into()
                .expect("two kernels");
        let g = |label, entry| kernel(ctx, &grid, label, entry);
        let st = |label, entry| kernel(ctx, &step, label, entry);
        Ok(Self {
            particle_args: kernel(ctx, &dispatch, "sph:pipeline:particle-args", "write_particle_args")?,
            scan: ScanKernels {
                scan: scan_blocks,
                add: scan_add,
                args: kernel(ctx, &scan, "sph:pipeline:scan-args", "write_args")?,
            },
            bin_count: kernel(ctx, &bin, "sph:pipeline:bin-count", "count_voxels")?,
            bin_sort: kernel(ctx, &bin_sort, "sph:pipeline:bin-sort", "sort_buckets")?,
            sort: SortKernels {
                bucket_args: kernel(ctx, &sort, "sph:pipeline:sort-bucket-args", "write_bucket_args")?,
                clear: kernel(ctx, &sort, "sph:pipeline:sort-clear", "clear_buckets")?,
                scatter: kernel(ctx, &sort, "sph:pipeline:sort-scatter", "scatter")?,
            },
            merge_heads: kernel(ctx, &merge, "sph:pipeline:merge-heads", "mark_heads")?,
            merge_runs: kernel(ctx, &merge, "sph:pipeline:merge-runs", "merge_runs")?,
            copy: kernel(ctx, &copy, "sph:pipeline:copy", "copy_particles")?,
            copy_sorted: kernel(ctx, &copy, "sph:pipeline:copy-sorted", "copy_sorted")?,
            step: StepKernels {
                reset_reductions: st("sph:pipeline:step-reset-reductions", "reset_reductions")?,
                reduce_h: st("sph:pipeline:step-reduce-h", "reduce_h")?,
                choose_dt: st("sph:pipeline:step-choose-dt", "choose_dt")?,
                mark_step_start: st("sph:pipeline:step-start", "mark_step_start")?,
                count_merges: st("sph:pipeline:step-count-merges", "count_merges")?,
                finish_step: st("sph:pipeline:step-finish", "finish_step")?,
                setup_bin_table: st("sph:pipeline:step-bin-table", "setup_bin_table")?,
            },
            grid: GridKernels {
                setup_levels: g("sph:pipeline:grid-setup-levels", "setup_levels")?,
                reduce_levels: g("sph:pipeline:grid-reduce-levels", "reduce_levels")?,
                setup_grid: g("sph:pipeline:grid-setup", "setup_grid")?,
                count_cells: g("sph:pipeline:grid-count", "count_cells")?,
                sort_cells: g("sph:pipeline:grid-sort-cells", "sort_cells")?,
            },
            // One shader, specialised into the two gathers by the `FORCES` override.
            interact_density: specialised(ctx, &interact, "sph:pipeline:interact-density", "gather", &[("FORCES", 0.0)])?,
            interact_forces: specialised(ctx, &interact, "sph:pipeline:interact-forces", "gather", &[("FORCES", 1.0)])?,
            advance_density: kernel(ctx, &update, "sph:pipeline:advance-density", "advance_density")?,
            integrate: kernel(ctx, &update, "sph:pipeline:integrate", "integrate")?,
            split_mark: kernel(ctx, &split, "sph:pipeline:split-mark", "mark_splits")?,
            split_write: kernel(ctx, &split, "sph:pipeline:split-write", "write_split")?,
            split_finish: kernel(ctx, &split, "sph:pipeline:split-finish", "finish_split")?,
            split_drained: kernel(ctx, &split, "sph:pipeline:split-drained", "sum_drained")?,
            stats_partial: kernel(ctx, &stats, "sph:pipeline:stats-partial", "partial_stats")?,
            stats_final: kernel(ctx, &stats, "sph:pipeline:stats-final", "final_stats")?,
            checkpoint_particles: kernel(ctx, &checkpoint, "sph:pipeline:checkpoint-particles", "checkpoint_particles")?,
            checkpoint_state: kernel(ctx, &checkpoint, "sph:pipeline:checkpoint-state", "checkpoint_state")?,
            surface_mark: kernel(ctx, &surface, "sph:pipeline:surface-mark", "mark_surface")?,
            surface_write: kernel(ctx, &surface, "sph:pipeline:surface-write", "write_surface")?,
            surface_finish: kernel(ctx, &surface, "sph:pipeline:surface-finish", "finish_surface")?,
            emit: kernel(ctx, &emit, "sph:pipeline:emit", "emit_layer")?,
            render_collect: kernel(ctx, &render, "sph:pipeline:render-collect", "collect_items")?,
            render_count: kernel(ctx, &render, "sph:pipeline:render-count", "count_items")?,
            render_scatter: kernel(ctx, &render, "sph:pipeline:render-scatter", "scatter_items")?,
            dfsph: {
                // MODE: 0 gather, 1 rates, 2 apply (dfsph.wgsl).
                let gather = |label, mode: f64, density: f64| specialised(ctx, &dfsph, label, "dfsph_gather", &[("MODE", mode), ("DENSITY_SOLVE", density)]);
                let control = |label, entry| kernel(ctx, &dfsph_control, label, entry);
                let solve = |label, entry, density: f64| specialised(ctx, &dfsph_control, label, entry, &[("DENSITY_SOLVE", density)]);
                DfsphKernels {
                    gather: gather("sph:pipeline:dfsph-gather", 0.0, 0.0)?,
                    divergence_rates: gather("sph:pipeline:dfsph-divergence-rates", 1.0, 0.0)?,
                    divergence_apply: gather("sph:pipeline:dfsph-divergence-apply", 2.0, 0.0)?,
                    density_rates: gather("sph:pipeline:dfsph-density-rates", 1.0, 1.0)?,
                    density_apply: gather("sph:pipeline:dfsph-density-apply", 2.0, 1.0)?,
                    begin_divergence: solve("sph:pipeline:dfsph-begin-divergence", "dfsph_begin", 0.0)?,
                    begin_density: solve("sph:pipeline:dfsph-begin-density", "dfsph_begin", 1.0)?,
                    check_divergence: solve("sph:pipeline:dfsph-check-divergence", "dfsph_check", 0.0)?,
                    check_density: solve("sph:pipeline:dfsph-check-density", "dfsph_check", 1.0)?,
                    reduce_flow: control("sph:pipeline:dfsph-reduce-flow", "dfsph_reduce_flow")?,
                    choose_dt: control("sph:pipeline:dfsph-choose-dt", "dfsph_choose_dt")?,
                    predict: control("sph:pipeline:dfsph-predict", "dfsph_predict")?,
                    finish: control("sph:pipeline:dfsph-finish", "dfsph_finish")?,
                    report: control("sph:pipeline:dfsph-report", "dfsph_report")?,
                    leave: control("sph:pipeline:dfsph-leave", "dfsph_leave")?,
                }
            },
        })
    }

    /// Every kernel of the set.
    pub fn kernels(&self) -> Vec<&Kernel> {
        let (st, g) = (&self.step, &self.grid);
        let mut all = vec![
            &self.particle_args,
            &self.scan.scan,
            &self.scan.add,
            &self.scan.args,
            &self.bin_count,
            &self.bin_sort,
            &self.sort.bucket_args,
            &self.sort.clear,
            &self.sort.scatter,
            &self.merge_heads,
            &self.merge_runs,
            &self.copy,
            &self.copy_sorted,
            &st.reset_reductions,
            &st.reduce_h,
            &st.choose_dt,
            &st.mark_step_start,
            &st.count_merges,
            &st.finish_step,
            &st.setup_bin_table,
            &g.setup_levels,
            &g.reduce_levels,
            &g.setup_grid,
            &g.count_cells,
            &g.sort_cells,
            &self.interact_density,
            &self.interact_forces,
            &self.advance_density,
            &self.integrate,
            &self.split_mark,
            &self.split_write,
            &self.split_finish,
            &self.split_drained,
            &self.stats_partial,
            &self.stats_final,
            &self.checkpoint_particles,
            &self.checkpoint_state,
            &self.surface_mark,
            &self.surface_write,
            &self.surface_finish,
            &self.emit,
            &self.render_collect,
            &self.render_count,
            &self.render_scatter,
        ];
        all.extend(self.dfsph.all());
        all
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use bevy::math::Vec3;

    use super::*;
    use crate::params::MetaballParams;
    use crate::render::grid::{RenderGrid, RenderGridPlan};
    use crate::scene::{FluidEmitter, SceneDescription};
    use crate::sim::engine::GpuSimulation;

    /// `plugin::REQUIRED_STORAGE_BUFFERS`, the capability the plugin checks, is what the widest
    /// kernel binds (storage buffers in one compute stage).
    #[test]
    fn the_required_storage_buffers_are_the_widest_kernels() {
        let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
        let set = ctx.pipelines().unwrap_or_else(|e| panic!("{e}"));
        let widest = set
            .kernels()
            .iter()
            .map(|k| (k.bindings().iter().filter(|b| b.kind != BufferKind::Uniform).count() as u32, k.label))
            .max()
            .expect("kernels");
        assert_eq!(widest.0, crate::sim::plugin::REQUIRED_STORAGE_BUFFERS, "widest kernel {}", widest.1);
    }

    /// The set is compiled once, one pipeline per kernel; new scenes (adaptive and fixed), emitters,
    /// steps, buffer growth and a render grid then create no pipeline at all.
    #[test]
    fn nothing_compiles_after_the_set() {
        let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(ctx.pipelines_created(), 0);
        let set = ctx.pipelines().unwrap_or_else(|e| panic!("{e}"));
        let compiled = ctx.pipelines_created();
        assert_eq!(compiled as usize, set.kernels().len(), "one pipeline per kernel");

        let scene = SceneDescription::dam_break(Some(1000));
        let particles = scene.spawn_particles().unwrap();
        let mut sim = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, 4096).unwrap();
        let dx = scene.blocks[0].spacing();
        let a = SceneDescription::DAM_BREAK_A;
        let emitter = FluidEmitter { position: Vec3::new(4.0 * a, 2.0 * a, 0.25 * a), velocity: Vec3::new(0.0, -2.0, 0.0), radius: 1.6 * dx, spacing: dx, limit: 0 };
        sim.set_emitters(&ctx, &[emitter, emitter], &scene.sph).unwrap();
        sim.step(&ctx, 2);
        let grown = sim.grow(&ctx, &scene.domain, &scene.sph, &scene.adaptive, 8192).unwrap();
        grown.step(&ctx, 1);
        let plan = RenderGridPlan::new(&scene.domain, 0.02, MetaballParams::default().c1);
        let grid = RenderGrid::new(&ctx, &grown, &plan, &MetaballParams::default()).unwrap();
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        grid.encode(&mut encoder);
        ctx.queue.submit([encoder.finish()]);

        let mut still = SceneDescription::hydrostatic(Some(800));
        still.adaptive.enabled = false;
        let particles = still.spawn_particles().unwrap();
        let fixed = GpuSimulation::new(&ctx, &still.domain, &still.sph, &still.adaptive, &particles, 2048).unwrap();
        fixed.step(&ctx, 2);
        assert!(fixed.read_state(&ctx).step == 2 && grown.read_state(&ctx).step == 3, "the simulations stepped");
        assert_eq!(ctx.pipelines_created(), compiled, "pipelines were created after the set");
        assert!(Arc::ptr_eq(&set, &ctx.pipelines().unwrap()), "one shared set");
    }

    /// Bind groups are made by WGSL name: the reflected bindings are the shader's, and a missing
    /// buffer or one without the declared usage is refused with the kernel and binding named.
    #[test]
    fn bindings_are_found_by_name_or_refused_naming_them() {
        let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
        let set = ctx.pipelines().unwrap_or_else(|e| panic!("{e}"));
        let kernel = &set.particle_args;
        let names: Vec<(&str, u32, BufferKind)> = kernel.bindings().iter().map(|b| (b.name.as_str(), b.binding, b.kind)).collect();
        assert_eq!(names, [("live", 0, BufferKind::ReadOnly), ("args", 1, BufferKind::ReadWrite)]);
        // The scan's block and add kernels share a layout: the bindings either uses.
        let scan: Vec<&str> = set.scan.scan.bindings().iter().map(|b| b.name.as_str()).collect();
        assert_eq!(scan, ["params", "data", "sums", "length"]);
        // The gathers bind the neighbour table of neighbours.wgsl, prepended to interact.wgsl.
        for gather in [&set.interact_density, &set.interact_forces] {
            assert!(gather.bindings().iter().any(|b| b.name == "neighbour_levels" && b.binding == 7), "{}", gather.label());
        }

        let live = ctx.storage("sph:buffer:test-live", 16, wgpu::BufferUsages::empty());
        let args = ctx.storage("sph:buffer:test-args", 12, wgpu::BufferUsages::INDIRECT);
        assert!(kernel.bind(&ctx, 0, &[("live", &live), ("args", &args), ("unused", &live)]).is_ok());
        let err = kernel.bind(&ctx, 0, &[("live", &live)]).unwrap_err().to_string();
        assert!(err.contains("sph:pipeline:particle-args") && err.contains("`args`") && err.contains("@binding(1)"), "{err}");
        let uniform = ctx.uniform("sph:buffer:test-uniform", &[0u32; 4]);
        let err = kernel.bind(&ctx, 0, &[("live", &uniform), ("args", &args)]).unwrap_err().to_string();
        assert!(err.contains("`live`") && err.contains("ReadOnly"), "{err}");
    }
}
