//! [`FluidMaterial`]: the metaball ray-cast material (`shaders/metaball.wgsl`) on the proxy box of
//! the render grid. Its bind group holds the metaball uniform ([`GpuMetaballParams`]) and the
//! render grid's buffers, which the compute passes rewrite every frame; the material asset only
//! changes when the parameters or the buffers themselves change.

use bevy::asset::{uuid_handle, Asset};
use bevy::ecs::system::lifetimeless::SRes;
use bevy::ecs::system::SystemParamItem;
use bevy::math::Vec3;
use bevy::mesh::MeshVertexBufferLayoutRef;
use bevy::pbr::{Material, MaterialPipeline, MaterialPipelineKey};
use bevy::prelude::*;
use bevy::render::render_resource::{
    AsBindGroup, AsBindGroupError, BindGroupLayout, BindGroupLayoutEntry, BindingResources, BindingType, Buffer, BufferBindingType,
    OwnedBindingResource, RenderPipelineDescriptor, ShaderStages, SpecializedMeshPipelineError, UnpreparedBindGroup,
};
use bevy::render::renderer::RenderDevice;
use bevy::shader::{Shader, ShaderRef};
use bytemuck::{Pod, Zeroable};

use crate::params::MetaballParams;

/// The fragment shader, embedded (the crate works as a dependency without an assets folder).
pub const METABALL_SHADER: Handle<Shader> = uuid_handle!("6c1f5b2e-3f7a-4d0e-9b6d-0a8e5f4c2d71");

/// The fragment shader's source: `shaders/metaball.wgsl` with the render grid's layout
/// (`shaders/render_cells.wgsl`), the hashes and the row seed appended (a material shader gets no
/// generated prelude; WGSL declarations may follow their use).
pub fn metaball_source() -> String {
    use crate::sim::shader::{HASH, RENDER_CELLS};
    format!(
        "{}\nconst RENDER_ROW_SEED: u32 = {}u;\n{HASH}\n{RENDER_CELLS}",
        include_str!("../../shaders/metaball.wgsl"),
        super::grid::RENDER_ROW_SEED
    )
}

/// Mirror of the WGSL `struct MetaballParams` (metaball.wgsl): the fields of [`MetaballParams`]
/// the fragment shader reads, with `sigma_m`, `H` and `C` (Eq 11-13) computed once here. 80 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuMetaballParams {
    /// [`MetaballParams::water_color`].
    pub water_color: Vec3,
    /// `sigma_m` (Eq 12).
    pub sigma: f32,
    /// [`MetaballParams::absorption`] (1/m).
    pub absorption: Vec3,
    /// `H` (Eq 13).
    pub height: f32,
    /// [`MetaballParams::sky_color`].
    pub sky_color: Vec3,
    /// The iso-value `C = f(c2)` (Eq 11).
    pub iso: f32,
    /// [`MetaballParams::fresnel_f0`].
    pub fresnel_f0: f32,
    /// [`MetaballParams::shininess`].
    pub shininess: f32,
    /// [`MetaballParams::march_step`] (units of the entered sphere's radius).
    pub march_step: f32,
    /// [`MetaballParams::c2`]: the radius of the inner spheres `S'_p` over `r_s`.
    pub c2: f32,
    /// [`MetaballParams::bisection_iterations`].
    pub bisection_iterations: u32,
    /// [`MetaballParams::march_steps`].
    pub march_steps: u32,
    /// Padding (the debug view is the render grid's flag, so it switches in the same frame as
    /// the grid's items).
    pub _pad: [u32; 2],
}

impl From<&MetaballParams> for GpuMetaballParams {
    fn from(p: &MetaballParams) -> Self {
        Self {
            water_color: p.water_color,
            sigma: p.sigma(),
            absorption: p.absorption,
            height: p.height(),
            sky_color: p.sky_color,
            iso: p.iso_value(),
            fresnel_f0: p.fresnel_f0,
            shininess: p.shininess,
            march_step: p.march_step,
            c2: p.c2,
            bisection_iterations: p.bisection_iterations,
            march_steps: p.march_steps,
            _pad: [0; 2],
        }
    }
}

/// The render world's current render-grid buffers, which the material binds.
#[derive(Resource, Clone)]
pub struct FluidRenderBuffers {
    /// Incremented whenever the buffers are replaced (new scene, grown capacity).
    pub generation: u64,
    /// The `GpuRenderGrid` uniform.
    pub grid: Buffer,
    /// Bucket starts.
    pub starts: Buffer,
    /// Entries (item indices by bucket).
    pub entries: Buffer,
    /// Items `vec4(position, radius)`.
    pub items: Buffer,
    /// Item flags.
    pub item_flags: Buffer,
    /// The build's counters and the items' bounding box.
    pub render_state: Buffer,
}

/// The metaball ray-cast material. The plugin creates one and keeps it in step with
/// [`MetaballParams`]; there is nothing to set on it by hand.
#[derive(Asset, TypePath, Clone, Debug)]
pub struct FluidMaterial {
    /// The shader's parameters.
    pub params: GpuMetaballParams,
    /// The [`FluidRenderBuffers::generation`] last bound: changing it re-creates the bind group.
    pub buffers_generation: u64,
}

impl AsBindGroup for FluidMaterial {
    type Data = ();
    type Param = Option<SRes<FluidRenderBuffers>>;

    fn label() -> &'static str {
        "sph:bind-group:fluid-material"
    }

    fn bind_group_data(&self) -> Self::Data {}

    fn unprepared_bind_group(
        &self,
        _layout: &BindGroupLayout,
        render_device: &RenderDevice,
        buffers: &mut SystemParamItem<'_, '_, Self::Param>,
        _force_no_bindless: bool,
    ) -> Result<UnpreparedBindGroup, AsBindGroupError> {
        // The render grid exists once the first scene reached the GPU; until then, wait.
        let Some(buffers) = buffers.as_ref() else { return Err(AsBindGroupError::RetryNextUpdate) };
        let params = render_device.create_buffer_with_data(&bevy::render::render_resource::BufferInitDescriptor {
            label: Some("sph:buffer:metaball-params"),
            contents: bytemuck::bytes_of(&self.params),
            usage: bevy::render::render_resource::BufferUsages::UNIFORM,
        });
        let bindings = vec![
            (0, OwnedBindingResource::Buffer(params)),
            (1, OwnedBindingResource::Buffer(buffers.grid.clone())),
            (2, OwnedBindingResource::Buffer(buffers.starts.clone())),
            (3, OwnedBindingResource::Buffer(buffers.entries.clone())),
            (4, OwnedBindingResource::Buffer(buffers.items.clone())),
            (5, OwnedBindingResource::Buffer(buffers.item_flags.clone())),
            (6, OwnedBindingResource::Buffer(buffers.render_state.clone())),
        ];
        Ok(UnpreparedBindGroup { bindings: BindingResources(bindings) })
    }

    fn bind_group_layout_entries(_render_device: &RenderDevice, _force_no_bindless: bool) -> Vec<BindGroupLayoutEntry> {
        let entry = |binding: u32, ty: BufferBindingType| BindGroupLayoutEntry {
            binding,
            visibility: ShaderStages::FRAGMENT,
            ty: BindingType::Buffer { ty, has_dynamic_offset: false, min_binding_size: None },
            count: None,
        };
        let storage = BufferBindingType::Storage { read_only: true };
        vec![
            entry(0, BufferBindingType::Uniform),
            entry(1, BufferBindingType::Uniform),
            entry(2, storage),
            entry(3, storage),
            entry(4, storage),
            entry(5, storage),
            entry(6, storage),
        ]
    }
}

impl Material for FluidMaterial {
    fn fragment_shader() -> ShaderRef {
        ShaderRef::Handle(METABALL_SHADER)
    }

    // The ray-cast surface lies inside the proxy box: a depth prepass would write the box's depth
    // and hide the fluid behind it, and a shadow map would cast a box-shaped shadow.
    fn enable_prepass() -> bool {
        false
    }

    fn enable_shadows() -> bool {
        false
    }

    fn specialize(
        _pipeline: &MaterialPipeline,
        descriptor: &mut RenderPipelineDescriptor,
        _layout: &MeshVertexBufferLayoutRef,
        _key: MaterialPipelineKey<Self>,
    ) -> Result<(), SpecializedMeshPipelineError> {
        // Both faces: from inside the box (a camera in the water) only back faces are seen; the
        // shader drops back faces when the camera is outside, so each pixel is cast once.
        descriptor.primitive.cull_mode = None;
        descriptor.label = Some("sph:pipeline:metaball".into());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::grid::GpuRenderGrid;

    /// Size of `struct name` in `source`, as naga lays it out (the struct is parsed alone: the
    /// material shader imports bevy's libraries, which plain naga cannot resolve).
    fn wgsl_struct_size(source: &str, name: &str) -> u32 {
        let start = source.find(&format!("struct {name} {{")).unwrap_or_else(|| panic!("no struct {name}"));
        let end = start + source[start..].find("\n}").expect("end of struct") + 2;
        let module = wgpu::naga::front::wgsl::parse_str(&source[start..end]).expect("valid WGSL struct");
        let mut layouter = wgpu::naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).expect("layout");
        let (handle, _) = module.types.iter().find(|(_, t)| t.name.as_deref() == Some(name)).expect("the struct type");
        layouter[handle].size
    }

    #[test]
    fn gpu_mirrors_have_the_wgsl_sizes() {
        let metaball = metaball_source();
        assert_eq!(wgsl_struct_size(&metaball, "MetaballParams") as usize, std::mem::size_of::<GpuMetaballParams>());
        // The build's layout is the material's (one file, render_cells.wgsl, in both).
        assert_eq!(wgsl_struct_size(&metaball, "RenderGrid") as usize, std::mem::size_of::<GpuRenderGrid>());
        assert!(crate::sim::shader::render_grid_source().contains(crate::sim::shader::RENDER_CELLS));
    }
}
