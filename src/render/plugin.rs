//! [`FluidRenderPlugin`]: draws the simulated fluid with [`FluidMaterial`]. Part of
//! [`AdaptiveSphPlugins`](crate::sim::plugin::AdaptiveSphPlugins), after
//! [`AdaptiveSphPlugin`](crate::sim::plugin::AdaptiveSphPlugin); it draws wherever the app renders
//! 3-D (bevy's `PbrPlugin` is present) and stands aside otherwise; nothing to spawn by hand.
//!
//! Main world: [`MetaballParams`] changes are validated (refused ones reverted, logged and shown in
//! [`ParamRejection`]); each new scene gets a [`RenderGridPlan`] and a proxy entity
//! ([`FluidSurface`]: the grid's box as a mesh with the material). Render world: the
//! [`RenderGrid`] is (re)built when the simulation's buffers change and recorded every frame after
//! the simulation steps, before the cameras.

use bevy::prelude::*;
use bevy::render::extract_resource::{ExtractResource, ExtractResourcePlugin};
use bevy::render::render_resource::Buffer;
use bevy::render::renderer::{RenderContext, RenderDevice, RenderGraph};
use bevy::render::{Render, RenderApp};
use bevy::shader::Shader;

use super::grid::{RenderGrid, RenderGridPlan};
use super::material::{FluidMaterial, FluidRenderBuffers, GpuMetaballParams, METABALL_SHADER};
use crate::control::ParamRejection;
use crate::params::MetaballParams;
use crate::sim::plugin::{SphFeedback, SphRenderSystems, SphSystems, SphUpload};
use crate::sim::render::RenderSph;

/// Storage buffers per fragment stage the material needs: its four plus the view's.
pub const REQUIRED_FRAGMENT_STORAGE_BUFFERS: u32 = 8;

/// Draws the fluid surface (see the [module docs](crate::render)).
#[derive(Default)]
pub struct FluidRenderPlugin;

/// Marks the proxy entity that carries the [`FluidMaterial`]: its mesh is the box of the render
/// grid. Hide it with [`Visibility::Hidden`] to stop drawing the fluid.
#[derive(Component, Debug, Default, Clone, Copy)]
pub struct FluidSurface;

/// What the render world needs to build the render grid, extracted when `generation` changes.
#[derive(Resource, Clone, Default, ExtractResource)]
pub struct FluidRenderSettings {
    /// Incremented on every change.
    pub generation: u64,
    /// The grid of the current scene.
    pub plan: Option<RenderGridPlan>,
    /// The last valid metaball parameters.
    pub params: MetaballParams,
}

impl FluidRenderPlugin {
    /// Whether the app can draw the fluid: the simulation plugin and bevy's 3-D renderer.
    fn applies(app: &App) -> bool {
        app.is_plugin_added::<crate::sim::plugin::AdaptiveSphPlugin>() && app.is_plugin_added::<bevy::pbr::PbrPlugin>()
    }
}

impl Plugin for FluidRenderPlugin {
    fn build(&self, app: &mut App) {
        if !app.is_plugin_added::<crate::sim::plugin::AdaptiveSphPlugin>() {
            warn!("FluidRenderPlugin: add it after AdaptiveSphPlugin (or add AdaptiveSphPlugins); the fluid is not drawn");
            return;
        }
        if !app.is_plugin_added::<bevy::pbr::PbrPlugin>() {
            info!("FluidRenderPlugin: no PbrPlugin, the fluid is simulated but not drawn (add AdaptiveSphPlugins after PbrPlugin to draw it)");
            return;
        }
        match app.world_mut().get_resource_mut::<Assets<Shader>>() {
            Some(mut shaders) => {
                let shader = Shader::from_wgsl(super::material::metaball_source(), "bevy_adaptive_sph/shaders/metaball.wgsl");
                let _ = shaders.insert(&METABALL_SHADER, shader);
            }
            None => warn!("FluidRenderPlugin: no shader assets (add DefaultPlugins first); the fluid is not drawn"),
        }
        app.add_plugins((MaterialPlugin::<FluidMaterial>::default(), ExtractResourcePlugin::<FluidRenderSettings>::default()))
            .register_type::<MetaballParams>()
            .init_resource::<MetaballParams>()
            .init_resource::<FluidRenderSettings>()
            .init_resource::<ParamRejection>()
            .configure_sets(
                PostUpdate,
                // The proxy box is sized from the scene the scene system just uploaded.
                SphSystems::Render.after(SphSystems::Scene),
            )
            .add_systems(
                PostUpdate,
                (
                    validate_metaball_params.in_set(SphSystems::Render),
                    // The material takes the parameters accepted this frame.
                    sync_fluid_surface.in_set(SphSystems::Render).after(validate_metaball_params),
                ),
            );
    }

    fn finish(&self, app: &mut App) {
        if !Self::applies(app) {
            return;
        }
        let Some(render_app) = app.get_sub_app_mut(RenderApp) else { return };
        if let Some(device) = render_app.world().get_resource::<RenderDevice>() {
            let available = device.limits().max_storage_buffers_per_shader_stage;
            if available < REQUIRED_FRAGMENT_STORAGE_BUFFERS {
                error!(
                    "FluidRenderPlugin: the GPU allows {available} storage buffers per shader stage, the metaball material needs \
                     {REQUIRED_FRAGMENT_STORAGE_BUFFERS}; the fluid is simulated but not drawn"
                );
                return;
            }
        }
        render_app
            .init_resource::<RenderFluid>()
            // The grid binds the simulation's buffers, which the simulation's prepare may replace
            // (the set runs after it).
            .add_systems(Render, prepare_render_grid.in_set(SphRenderSystems::PrepareRenderGrid))
            // Built from the surface list of this frame's last step, before any camera draws it
            // (the set runs after the steps, before the cameras).
            .add_systems(RenderGraph, encode_render_grid.in_set(SphRenderSystems::RenderGrid));
    }
}

/// Accepts valid [`MetaballParams`] changes; reverts and logs invalid ones.
fn validate_metaball_params(mut params: ResMut<MetaballParams>, mut settings: ResMut<FluidRenderSettings>, mut rejection: ResMut<ParamRejection>) {
    if settings.generation > 0 && (!params.is_changed() || *params == settings.params) {
        return;
    }
    match params.validate() {
        Ok(()) => {
            settings.params = params.clone();
            settings.generation += 1;
            rejection.metaball = None;
        }
        Err(e) => {
            warn!("FluidRenderPlugin: parameter change refused, previous value kept: {e}");
            rejection.metaball = Some(e.to_string());
            if settings.generation == 0 {
                settings.params = MetaballParams::default();
                settings.generation = 1;
            }
            *params.bypass_change_detection() = settings.params.clone();
        }
    }
}

/// Spawns or resizes the proxy entity for each new scene, and keeps the material in step with the
/// parameters and the render world's buffers.
#[allow(clippy::too_many_arguments)]
fn sync_fluid_surface(
    mut commands: Commands,
    upload: Res<SphUpload>,
    mut settings: ResMut<FluidRenderSettings>,
    feedback: Res<SphFeedback>,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<FluidMaterial>>,
    surfaces: Query<(Entity, &MeshMaterial3d<FluidMaterial>), With<FluidSurface>>,
    mut last_upload: Local<u64>,
) {
    if upload.generation != *last_upload && upload.domain.is_none() {
        // The scene was removed: so is its surface.
        *last_upload = upload.generation;
        for (entity, _) in &surfaces {
            commands.entity(entity).despawn();
        }
        if settings.plan.take().is_some() {
            settings.generation += 1;
        }
    }
    if upload.generation != *last_upload
        && let Some(domain) = upload.domain
    {
        *last_upload = upload.generation;
        let h_max = upload.particles.iter().map(|p| p.h).fold(0.0f32, f32::max).max(1e-6);
        let plan = RenderGridPlan::new(&domain, h_max, settings.params.c1);
        if settings.plan != Some(plan) {
            settings.plan = Some(plan);
            settings.generation += 1;
            let size = plan.max() - plan.origin;
            let mesh = Mesh3d(meshes.add(Cuboid::from_size(size)));
            let transform = Transform::from_translation(plan.origin + 0.5 * size);
            match surfaces.iter().next() {
                Some((entity, _)) => {
                    commands.entity(entity).insert((mesh, transform));
                }
                None => {
                    let material = materials.add(FluidMaterial { params: GpuMetaballParams::from(&settings.params), buffers_generation: 0 });
                    commands.spawn((Name::new("sph:fluid-surface"), FluidSurface, mesh, MeshMaterial3d(material), transform));
                }
            }
        }
    }
    let buffers_generation = feedback.0.lock().expect("feedback lock").render_generation;
    let params = GpuMetaballParams::from(&settings.params);
    for (_, handle) in &surfaces {
        let stale = materials.get(&handle.0).is_some_and(|m| m.params != params || m.buffers_generation != buffers_generation);
        if stale && let Some(mut material) = materials.get_mut(&handle.0) {
            material.params = params;
            material.buffers_generation = buffers_generation;
        }
    }
}

/// The render grid in the render world.
#[derive(Resource, Default)]
pub struct RenderFluid {
    grid: Option<RenderGrid>,
    sim_generation: u64,
    settings_generation: u64,
    plan: Option<RenderGridPlan>,
    buffers_generation: u64,
}

impl RenderFluid {
    /// The render grid, once a scene runs.
    pub fn grid(&self) -> Option<&RenderGrid> {
        self.grid.as_ref()
    }
}

/// Rebuilds the render grid when the simulation or the plan changed; applies parameter changes.
fn prepare_render_grid(mut commands: Commands, mut fluid: ResMut<RenderFluid>, sph: Option<Res<RenderSph>>, settings: Option<Res<FluidRenderSettings>>) {
    let (Some(sph), Some(settings)) = (sph, settings) else { return };
    let Some(ctx) = sph.context() else { return };
    let fluid = &mut *fluid;
    if sph.generation() != fluid.sim_generation || settings.plan != fluid.plan {
        fluid.sim_generation = sph.generation();
        fluid.plan = settings.plan;
        fluid.settings_generation = settings.generation;
        fluid.grid = None;
        let (Some(sim), Some(plan)) = (sph.simulation(), settings.plan) else { return };
        match RenderGrid::new(ctx, sim, &plan, &settings.params) {
            Ok(grid) => {
                fluid.buffers_generation += 1;
                commands.insert_resource(FluidRenderBuffers {
                    generation: fluid.buffers_generation,
                    grid: Buffer::from(grid.uniform_buffer.clone()),
                    starts: Buffer::from(grid.starts.clone()),
                    entries: Buffer::from(grid.entries.clone()),
                    items: Buffer::from(grid.items.clone()),
                    item_flags: Buffer::from(grid.item_flags.clone()),
                    render_state: Buffer::from(grid.render_state.clone()),
                });
                sph.feedback().0.lock().expect("feedback lock").render_generation = fluid.buffers_generation;
                fluid.grid = Some(grid);
            }
            Err(e) => error!("FluidRenderPlugin: cannot build the render grid: {e}"),
        }
    } else if settings.generation != fluid.settings_generation {
        fluid.settings_generation = settings.generation;
        if let Some(grid) = &mut fluid.grid {
            grid.set_params(ctx, &settings.params);
        }
    }
}

/// Records the render-grid build into the frame's command encoder.
fn encode_render_grid(mut render_context: RenderContext, fluid: Res<RenderFluid>) {
    if let Some(grid) = &fluid.grid {
        grid.encode(render_context.command_encoder());
    }
}
