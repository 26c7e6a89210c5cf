//! Rendering without a window: a camera drawing into an image, and frame capture. Used by the
//! headless runner (`--render-every`) and the image tests; usable by any tool that wants pictures
//! of the fluid from a batch job.

use std::sync::{Arc, Mutex};

use bevy::camera::RenderTarget;
use bevy::core_pipeline::tonemapping::Tonemapping;
use bevy::prelude::*;
use bevy::render::pipelined_rendering::PipelinedRenderingPlugin;
use bevy::render::render_resource::TextureFormat;
use bevy::render::settings::{Backends, RenderCreation, WgpuSettings};
use bevy::render::view::screenshot::{Screenshot, ScreenshotCaptured};
use bevy::render::RenderPlugin;
use bevy::window::ExitCondition;

use crate::gpu::{probe_adapter, AdapterSummary, NoAdapter};
use crate::scene::FluidDomain;
use crate::sim::plugin::AdaptiveSphPlugins;

/// A window-less app with `DefaultPlugins` and [`AdaptiveSphPlugins`] on the Vulkan adapter
/// (lavapipe on a machine without a GPU): no window and no exit when there is none, pipelines
/// compiled synchronously (a frame is complete when `update` returns), pipelined rendering off
/// (the render world can be read between frames), no winit when the crate's `window` feature
/// compiled it in (enable that feature when your own bevy features include `bevy_winit`). `log`
/// sets the log level of the first such app in a process: the log is global, so later apps (a
/// bench or a test binary makes several) leave bevy's `LogPlugin` out instead of having it report
/// an error that the logger is already set. Fails with the fix when no adapter exists, instead of
/// a panic deep inside the renderer.
pub fn headless_app(log: bevy::log::Level) -> Result<(App, AdapterSummary), NoAdapter> {
    let adapter = probe_adapter()?;
    let mut app = App::new();
    let plugins = windowless_plugins().set(bevy::log::LogPlugin { level: log, ..default() });
    let logging = bevy::log::tracing::dispatcher::get_default(|d| !d.is::<bevy::log::tracing::subscriber::NoSubscriber>());
    let plugins = if logging { plugins.disable::<bevy::log::LogPlugin>() } else { plugins };
    app.add_plugins(
        plugins
            .set(RenderPlugin {
                render_creation: RenderCreation::Automatic(Box::new(WgpuSettings { backends: Some(Backends::VULKAN), ..default() })),
                synchronous_pipeline_compilation: true,
                ..default()
            })
            .disable::<PipelinedRenderingPlugin>(),
    )
    .add_plugins(AdaptiveSphPlugins);
    Ok((app, adapter))
}

/// `DefaultPlugins` without a window: no primary window, no exit for want of one, and no winit
/// where the crate's `window` feature compiled it in. With `ScheduleRunnerPlugin` an app then runs
/// as a plain loop (the examples' `--frames N` checks); [`headless_app`] builds on it.
pub fn windowless_plugins() -> bevy::app::PluginGroupBuilder {
    let plugins = DefaultPlugins.build().set(WindowPlugin { primary_window: None, exit_condition: ExitCondition::DontExit, ..default() });
    #[cfg(feature = "window")]
    let plugins = plugins.disable::<bevy::winit::WinitPlugin>();
    plugins
}

/// Vertical field of view of [`framing_camera`] (rad).
pub const FRAMING_FOV: f32 = std::f32::consts::FRAC_PI_4;

/// A fixed camera that frames the whole domain: it looks at the domain's centre from the front,
/// a little to the right and above, far enough back that the domain's bounding sphere fits the
/// view at the given aspect ratio (width / height).
pub fn framing_camera(domain: &FluidDomain, aspect: f32) -> Transform {
    let centre = 0.5 * (domain.min + domain.max);
    let radius = 0.5 * (domain.max - domain.min).length();
    let half_fov = 0.5 * FRAMING_FOV;
    // The narrower of the two half-angles has to hold the sphere.
    let half = half_fov.min((half_fov.tan() * aspect.max(1e-3)).atan());
    let distance = 1.02 * radius / half.sin();
    let direction = Vec3::new(0.45, 0.5, 1.0).normalize();
    Transform::from_translation(centre + distance * direction).looking_at(centre, Vec3::Y)
}

/// Spawns a 3-D camera rendering into a new `width x height` image (sRGB RGBA8, no tone mapping,
/// no MSAA, `clear` background) and returns the camera and the image.
pub fn spawn_offscreen_camera(world: &mut World, size: UVec2, transform: Transform, clear: Color) -> (Entity, Handle<Image>) {
    let image = Image::new_target_texture(size.x, size.y, TextureFormat::Rgba8UnormSrgb, None);
    let handle = world.resource_mut::<Assets<Image>>().add(image);
    let camera = world
        .spawn((
            Camera3d::default(),
            Camera { clear_color: ClearColorConfig::Custom(clear), ..default() },
            Projection::Perspective(PerspectiveProjection { fov: FRAMING_FOV, ..default() }),
            RenderTarget::from(handle.clone()),
            Tonemapping::None,
            Msaa::Off,
            transform,
        ))
        .id();
    (camera, handle)
}

/// Where a requested frame arrives (a frame or two after the request).
#[derive(Clone, Default)]
pub struct FrameSlot(Arc<Mutex<Option<Image>>>);

impl FrameSlot {
    /// The captured frame, once it arrived.
    pub fn take(&self) -> Option<Image> {
        self.0.lock().expect("frame slot").take()
    }
}

/// Asks the renderer for the next frame drawn into `image`.
pub fn request_frame(world: &mut World, image: Handle<Image>) -> FrameSlot {
    let slot = FrameSlot::default();
    let target = slot.clone();
    world.spawn(Screenshot::image(image)).observe(move |captured: On<ScreenshotCaptured>| {
        *target.0.lock().expect("frame slot") = Some(captured.image.clone());
    });
    slot
}

/// Runs frames of `app` until the frame requested for `image` arrives (at most `max_frames`).
pub fn capture_frame(app: &mut App, image: Handle<Image>, max_frames: u32) -> Option<Image> {
    let slot = request_frame(app.world_mut(), image);
    for _ in 0..max_frames {
        app.update();
        if let Some(frame) = slot.take() {
            return Some(frame);
        }
    }
    None
}

/// The RGBA8 pixels of a captured frame, row by row from the top: `(width, height, bytes)`.
pub fn rgba8(image: &Image) -> Option<(u32, u32, Vec<u8>)> {
    let size = image.size();
    let data = image.data.as_ref()?;
    (data.len() == (size.x * size.y * 4) as usize).then(|| (size.x, size.y, data.clone()))
}
