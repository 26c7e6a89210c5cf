//! [`SphEguiPlugin`] (feature `egui`): a panel to tune the fluid while it runs. Every field of
//! [`SphParams`], [`AdaptiveParams`] and [`MetaballParams`] with its unit, its documentation as a
//! tooltip and a reset to default; pause / step / reset; scene presets; the debug view switch;
//! live statistics and plots like the paper's Fig. 8. Edits go to a [`ParamDraft`] first and are
//! applied only when the whole draft validates; otherwise the panel shows the validation message.

use std::path::PathBuf;

use bevy::prelude::*;
use bevy::reflect::{PartialReflect, TypeInfo, Typed};
use bevy_egui::{egui, EguiContexts, EguiPrimaryContextPass};

use crate::collider::{ColliderShape, PosedCollider};
use crate::drain::{DrainShape, FluidDrain};
use crate::control::{ParamRejection, SimulationControl, SimulationStatus, StepPacing};
use crate::sim::collider_sync::{FluidCollider, FluidFloatingBody, FluidForces};
use crate::body::FloatingBody;
use crate::panel::{list_presets, save_preset, FieldSpec, FluidHistory, Group, ParamDraft, Widget, FIELDS};
use crate::params::{AdaptiveParams, MetaballParams, PressureSolver, SphParams};
use crate::scene::{FluidBlock, FluidDomain, FluidEmitter, SceneDescription};
use crate::stats::FluidStats;

/// Adds the egui panel. Needs `bevy_egui::EguiPlugin` and [`AdaptiveSphPlugins`](crate::prelude::AdaptiveSphPlugins).
pub struct SphEguiPlugin {
    /// Folder of scene presets (`*.ron`) offered for loading, and where presets are saved.
    pub presets: PathBuf,
}

impl Default for SphEguiPlugin {
    fn default() -> Self {
        Self { presets: PathBuf::from("assets") }
    }
}

/// The panel's state.
#[derive(Resource)]
pub struct PanelState {
    /// Preset folder.
    pub presets: PathBuf,
    /// The file name typed for "save".
    pub save_name: String,
    /// The last preset action's outcome.
    pub message: Option<String>,
}

impl Plugin for SphEguiPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<FluidHistory>()
            .insert_resource(PanelState { presets: self.presets.clone(), save_name: "my_scene.ron".into(), message: None })
            // The history records what the plugin's statistics readback delivered this frame.
            .add_systems(PostUpdate, record_history.after(crate::sim::plugin::SphSystems::Control))
            .add_systems(EguiPrimaryContextPass, panel);
    }
}

fn record_history(stats: Res<FluidStats>, mut history: ResMut<FluidHistory>) {
    if stats.is_changed() {
        history.record(&stats);
    }
}

/// The doc comment of a field, from reflection.
fn field_doc<T: Typed>(field: &str) -> String {
    match T::type_info() {
        TypeInfo::Struct(info) => info.field(field).and_then(|f| f.docs()).unwrap_or("").trim().to_string(),
        _ => String::new(),
    }
}

fn doc_for(spec: &FieldSpec) -> String {
    match spec.group {
        Group::Sph => field_doc::<SphParams>(spec.field),
        Group::Adaptive => field_doc::<AdaptiveParams>(spec.field),
        Group::Metaball => field_doc::<MetaballParams>(spec.field),
    }
}

/// One field's widget; returns whether the value changed.
fn field_widget(ui: &mut egui::Ui, spec: &FieldSpec, value: &mut dyn PartialReflect) -> bool {
    match spec.widget {
        Widget::Slider { min, max, log } => {
            if let Some(v) = value.try_downcast_mut::<f32>() {
                ui.add(egui::Slider::new(v, min as f32..=max as f32).logarithmic(log)).changed()
            } else if let Some(v) = value.try_downcast_mut::<u32>() {
                ui.add(egui::Slider::new(v, min as u32..=max as u32)).changed()
            } else {
                false
            }
        }
        Widget::Drag(speed) => match value.try_downcast_mut::<u32>() {
            Some(v) => ui.add(egui::DragValue::new(v).speed(speed)).changed(),
            None => value.try_downcast_mut::<f32>().is_some_and(|v| ui.add(egui::DragValue::new(v).speed(speed)).changed()),
        },
        Widget::Toggle => value.try_downcast_mut::<bool>().is_some_and(|v| ui.checkbox(v, "").changed()),
        Widget::Solver => match value.try_downcast_mut::<PressureSolver>() {
            Some(v) => {
                let before = *v;
                egui::ComboBox::from_id_salt("sph:solver").selected_text(v.name()).show_ui(ui, |ui| {
                    for s in [PressureSolver::Wcsph, PressureSolver::Dfsph] {
                        ui.selectable_value(v, s, s.name());
                    }
                });
                *v != before
            }
            None => false,
        },
        Widget::Vector(speed) => match value.try_downcast_mut::<Vec3>() {
            Some(v) => {
                let mut changed = false;
                for c in [&mut v.x, &mut v.y, &mut v.z] {
                    changed |= ui.add(egui::DragValue::new(c).speed(speed)).changed();
                }
                changed
            }
            None => false,
        },
        Widget::Color => match value.try_downcast_mut::<Vec3>() {
            Some(v) => {
                let mut rgb = [v.x, v.y, v.z];
                let changed = ui.color_edit_button_rgb(&mut rgb).changed();
                *v = Vec3::from(rgb);
                changed
            }
            None => false,
        },
        Widget::Optional(speed) => match value.try_downcast_mut::<Option<f32>>() {
            Some(v) => {
                let mut automatic = v.is_none();
                let mut changed = ui.checkbox(&mut automatic, "auto").changed();
                if changed {
                    *v = if automatic { None } else { Some(0.0) };
                }
                if let Some(x) = v.as_mut() {
                    changed |= ui.add(egui::DragValue::new(x).speed(speed)).changed();
                }
                changed
            }
            None => false,
        },
    }
}

/// The colliders, emitters and drains the panel lists, and the entities a preset spawned (one
/// system parameter: the panel has many).
type ColliderQueries<'w, 's> = (
    Query<'w, 's, (Entity, &'static FluidCollider, &'static GlobalTransform, &'static FluidForces, Option<&'static FluidFloatingBody>)>,
    Query<'w, 's, Entity, With<PresetEntity>>,
    Query<'w, 's, (Entity, &'static FluidEmitter)>,
    Query<'w, 's, (Entity, &'static FluidDrain)>,
);

#[allow(clippy::too_many_arguments)]
fn panel(
    mut contexts: EguiContexts,
    mut sph: ResMut<SphParams>,
    mut adaptive: ResMut<AdaptiveParams>,
    mut metaball: ResMut<MetaballParams>,
    mut control: ResMut<SimulationControl>,
    mut draft: Local<Option<ParamDraft>>,
    mut state: ResMut<PanelState>,
    stats: Res<FluidStats>,
    history: Res<FluidHistory>,
    status: Res<SimulationStatus>,
    rejection: Res<ParamRejection>,
    mut domains: Query<&mut FluidDomain>,
    mut blocks: Query<(Entity, &mut FluidBlock)>,
    colliders: ColliderQueries,
    mut commands: Commands,
) -> Result {
    let (colliders, preset_colliders, emitters, drains) = colliders;
    let ctx = contexts.ctx_mut()?;
    // The draft follows the resources whenever they change elsewhere (code, presets, reverts).
    let fresh = ParamDraft::new(&sph, &adaptive, &metaball);
    let draft = draft.get_or_insert_with(|| fresh.clone());
    if draft.error.is_none() && (draft.sph != fresh.sph || draft.adaptive != fresh.adaptive || draft.metaball != fresh.metaball) {
        *draft = fresh;
    }
    let cell = domains.iter().next().map_or(0.01, |d| d.cell_size);
    let rho0 = sph.rest_density as f64;
    let mut edited = false;
    egui::Window::new("Adaptive SPH").default_width(340.0).default_height(700.0).anchor(egui::Align2::RIGHT_TOP, [-8.0, 8.0]).show(ctx, |ui| {
      egui::ScrollArea::vertical().max_height(660.0).show(ui, |ui| {
        ui.horizontal(|ui| {
            let label = if control.paused { "Run" } else { "Pause" };
            if ui.button(label).clicked() {
                control.paused = !control.paused;
            }
            if ui.button("Step").on_hover_text("one simulation step (while paused)").clicked() {
                control.single_step = true;
            }
            if ui.button("Reset").on_hover_text("restart the scene from its blocks").clicked() {
                control.reset = true;
            }
            ui.label(format!("{:?}", *status));
        });
        pacing(ui, &mut control, &stats);
        ui.horizontal(|ui| {
            edited |= ui.checkbox(&mut draft.adaptive.enabled, "adaptive sampling").changed();
            edited |= ui.checkbox(&mut draft.metaball.debug_view, "debug view (Fig. 9)").changed();
        });
        if let Some(error) = &draft.error {
            ui.colored_label(egui::Color32::from_rgb(230, 80, 60), format!("not applied: {error}"));
        } else if let Some(refused) = rejection.message() {
            ui.colored_label(egui::Color32::from_rgb(230, 160, 60), format!("refused: {refused}"));
        }
        egui::CollapsingHeader::new("Statistics").default_open(true).show(ui, |ui| statistics(ui, &stats, &history, rho0));
        for group in [Group::Sph, Group::Adaptive, Group::Metaball] {
            egui::CollapsingHeader::new(group.name()).default_open(group == Group::Sph).show(ui, |ui| {
                egui::Grid::new(group.name()).num_columns(3).striped(true).show(ui, |ui| {
                    for spec in FIELDS.iter().filter(|s| s.group == group) {
                        let doc = doc_for(spec);
                        ui.label(format!("{} [{}]", spec.field, spec.unit)).on_hover_text(&doc);
                        if let Some(value) = draft.field_mut(spec) {
                            edited |= field_widget(ui, spec, value);
                        }
                        if ui.small_button("reset").on_hover_text("back to the default").clicked() {
                            draft.reset_field(spec);
                            edited = true;
                        }
                        ui.end_row();
                    }
                    if group == Group::Sph {
                        // The weakly compressible solver's stiffness, by the name users look for:
                        // editing it sets the speed of sound (Eq 5, B = rho0 c_s^2 / gamma).
                        let mut b = draft.sph.stiffness();
                        ui.label("stiffness B [Pa]").on_hover_text(
                            "Tait constant B = rho0 c_s^2 / gamma of Eq 5: the weakly compressible solver's stiffness. \
                             Editing it sets speed_of_sound = sqrt(gamma B / rho0).",
                        );
                        let speed = b as f64 * 0.005;
                        if b.is_finite() && ui.add(egui::DragValue::new(&mut b).speed(speed).range(1.0..=1.0e9)).changed() {
                            draft.sph.set_stiffness(b);
                            edited = true;
                        }
                        ui.label("");
                        ui.end_row();
                    }
                });
            });
        }
        egui::CollapsingHeader::new(format!("Colliders ({})", colliders.iter().len())).show(ui, |ui| {
            egui::Grid::new("colliders").num_columns(3).striped(true).show(ui, |ui| {
                for (entity, collider, transform, forces, body) in &colliders {
                    let shape = match collider.shape {
                        ColliderShape::Cuboid { .. } => "cuboid",
                        ColliderShape::Sphere { .. } => "sphere",
                        ColliderShape::Capsule { .. } => "capsule",
                        ColliderShape::Cylinder { .. } => "cylinder",
                        ColliderShape::HalfSpace => "half-space",
                        ColliderShape::Mesh(_) => "mesh",
                    };
                    let at = transform.translation();
                    let kind = if body.is_some() { " (floating)" } else { "" };
                    ui.label(format!("{entity} {shape}{kind}")).on_hover_text(format!("{:?}", collider.shape));
                    ui.label(format!("at ({:.2}, {:.2}, {:.2}) m", at.x, at.y, at.z));
                    let f = forces.force;
                    ui.label(format!("F ({:.2}, {:.2}, {:.2}) N", f.x, f.y, f.z)).on_hover_text(format!("torque {:.3} N m", forces.torque));
                    ui.end_row();
                }
            });
        });
        egui::CollapsingHeader::new(format!("Emitters ({}) and drains ({})", emitters.iter().len(), drains.iter().len())).show(ui, |ui| {
            ui.label(format!("removed by drains: {} particles, {:.3} kg", stats.total_drained, stats.removed_mass));
            egui::Grid::new("sources").num_columns(3).striped(true).show(ui, |ui| {
                for (entity, e) in &emitters {
                    let rate = std::f32::consts::PI * e.radius * e.radius * e.velocity.length() / e.spacing.powi(3);
                    ui.label(format!("{entity} emitter"));
                    ui.label(format!("at ({:.2}, {:.2}, {:.2}) m", e.position.x, e.position.y, e.position.z));
                    ui.label(format!("~{rate:.0} particles/s")).on_hover_text(format!("{e:?}"));
                    ui.end_row();
                }
                for (entity, d) in &drains {
                    let shape = match d.shape {
                        DrainShape::Cuboid { .. } => "box",
                        DrainShape::Sphere { .. } => "sphere",
                    };
                    ui.label(format!("{entity} drain ({shape})"));
                    ui.label(format!("at ({:.2}, {:.2}, {:.2}) m", d.centre.x, d.centre.y, d.centre.z));
                    ui.label("").on_hover_text(format!("{:?}", d.shape));
                    ui.end_row();
                }
            });
        });
        egui::CollapsingHeader::new("Presets").show(ui, |ui| {
            for path in list_presets(&state.presets) {
                let name = path.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
                if ui.button(format!("load {name}")).clicked() {
                    state.message = Some(match SceneDescription::load(&path).and_then(|s| s.validate().map(|_| s)) {
                        Ok(scene) => {
                            apply_scene(&scene, &mut sph, &mut adaptive, &mut domains, &mut blocks, &preset_colliders, &mut commands);
                            format!("loaded {name}")
                        }
                        Err(e) => format!("cannot load {name}: {e}"),
                    });
                }
            }
            ui.horizontal(|ui| {
                ui.text_edit_singleline(&mut state.save_name);
                if ui.button("save").clicked() {
                    let path = state.presets.join(&state.save_name);
                    state.message = Some(match domains.iter().next().copied() {
                        Some(domain) => {
                            let scene = SceneDescription {
                                name: state.save_name.trim_end_matches(".ron").to_string(),
                                domain,
                                blocks: blocks.iter().map(|(_, b)| *b).collect(),
                                sph: sph.clone(),
                                adaptive: adaptive.clone(),
                                // The colliders the presets spawned (the app's own stay the app's:
                                // loading the preset again would double them).
                                colliders: colliders.iter().filter(|(e, .., b)| preset_colliders.contains(*e) && b.is_none()).map(|(_, c, t, ..)| posed(c, t)).collect(),
                                // Floating bodies where they are now, at rest.
                                bodies: colliders
                                    .iter()
                                    .filter(|(e, ..)| preset_colliders.contains(*e))
                                    .filter_map(|(_, c, t, _, b)| b.map(|b| FloatingBody { collider: posed(c, t), density: b.density }))
                                    .collect(),
                                emitters: emitters.iter().filter(|(e, _)| preset_colliders.contains(*e)).map(|(_, e)| *e).collect(),
                                drains: drains.iter().filter(|(e, _)| preset_colliders.contains(*e)).map(|(_, d)| *d).collect(),
                            };
                            match save_preset(&scene, draft, &path) {
                                Ok(()) => format!("saved {}", path.display()),
                                Err(e) => e.to_string(),
                            }
                        }
                        None => "nothing to save: no FluidDomain".to_string(),
                    });
                }
            });
            if let Some(m) = &state.message {
                ui.label(m);
            }
        });
      });
    });
    if edited || draft.error.is_some() {
        draft.commit(cell, &mut sph, &mut adaptive, &mut metaball);
    }
    Ok(())
}

/// Marks the entities a preset spawned: its `FluidCollider`s, `FluidEmitter`s and `FluidDrain`s
/// (the next preset replaces them; the app's own are left alone).
#[derive(Component)]
pub struct PresetEntity;

/// A collider entity as a scene file records it (its pose; a static collider).
fn posed(c: &FluidCollider, t: &GlobalTransform) -> PosedCollider {
    let (_, rotation, translation) = t.to_scale_rotation_translation();
    PosedCollider { friction: c.friction, restitution: c.restitution, rotation, ..PosedCollider::fixed(c.shape.clone(), translation) }
}

/// Replaces the scene entities and parameters with a preset's (its colliders as static
/// `FluidCollider` entities, its emitters and drains as entities, replacing the last preset's).
fn apply_scene(
    scene: &SceneDescription,
    sph: &mut SphParams,
    adaptive: &mut AdaptiveParams,
    domains: &mut Query<&mut FluidDomain>,
    blocks: &mut Query<(Entity, &mut FluidBlock)>,
    preset_colliders: &Query<Entity, With<PresetEntity>>,
    commands: &mut Commands,
) {
    for entity in preset_colliders.iter() {
        commands.entity(entity).despawn();
    }
    for c in &scene.colliders {
        commands.spawn((
            FluidCollider { shape: c.shape.clone(), friction: c.friction, restitution: c.restitution },
            Transform::from_translation(c.translation).with_rotation(c.rotation),
            PresetEntity,
        ));
    }
    for b in &scene.bodies {
        let c = &b.collider;
        commands.spawn((
            FluidCollider { shape: c.shape.clone(), friction: c.friction, restitution: c.restitution },
            FluidFloatingBody { density: b.density },
            crate::sim::collider_sync::FluidColliderVelocity { linear: c.linear_velocity, angular: c.angular_velocity },
            Transform::from_translation(c.translation).with_rotation(c.rotation),
            PresetEntity,
        ));
    }
    for e in &scene.emitters {
        commands.spawn((*e, PresetEntity));
    }
    for d in &scene.drains {
        commands.spawn((*d, PresetEntity));
    }
    *sph = scene.sph.clone();
    *adaptive = scene.adaptive.clone();
    for mut d in domains.iter_mut() {
        *d = scene.domain;
    }
    for (entity, _) in blocks.iter() {
        commands.entity(entity).despawn();
    }
    for block in &scene.blocks {
        commands.spawn(*block);
    }
}

/// The step pacing: real time within a GPU budget, or a fixed count per frame.
fn pacing(ui: &mut egui::Ui, control: &mut SimulationControl, stats: &FluidStats) {
    ui.horizontal(|ui| {
        ui.radio_value(&mut control.pacing, StepPacing::RealTime, "real time")
            .on_hover_text("as many steps as keep simulated time level with the wall clock, within the GPU budget");
        ui.radio_value(&mut control.pacing, StepPacing::Fixed, "fixed").on_hover_text("the same steps every frame, whatever they cost");
        match control.pacing {
            StepPacing::RealTime => {
                ui.label("budget");
                ui.add(egui::DragValue::new(&mut control.frame_budget_ms).speed(0.1).range(0.1..=1000.0).suffix(" ms"))
                    .on_hover_text("GPU time per frame the simulation may take");
            }
            StepPacing::Fixed => {
                ui.label("steps/frame");
                ui.add(egui::DragValue::new(&mut control.steps_per_frame).range(1..=1000));
            }
        }
    });
    if stats.gpu_ms_per_step > 0.0 {
        ui.label(format!("GPU {:.3} ms/step (timestamp queries)", stats.gpu_ms_per_step));
        let p = stats.gpu_phase_ms;
        ui.label(format!("merge {:.1}, interact {:.1}, update {:.1}, split {:.1} ms; surface {:.1} ms/frame", p.merge, p.interact, p.update, p.split, p.surface))
            .on_hover_text("GPU time of each phase of the first step of a timed frame, and of the frame's surface list");
    }
}

fn statistics(ui: &mut egui::Ui, stats: &FluidStats, history: &FluidHistory, rho0: f64) {
    egui::Grid::new("sph-stats").num_columns(4).show(ui, |ui| {
        ui.label("particles");
        ui.label(stats.particles.to_string());
        ui.label("steps/s");
        ui.label(format!("{:.1}", stats.steps_per_second));
        ui.end_row();
        ui.label("");
        ui.label("");
        ui.label("real time x").on_hover_text("simulated seconds per wall-clock second (1 = real speed)");
        ui.label(format!("{:.4}", stats.real_time_factor));
        ui.end_row();
        ui.label("surface / inner");
        ui.label(format!("{} / {}", stats.surface, stats.inner));
        ui.label("time");
        ui.label(format!("{:.3} s", stats.time));
        ui.end_row();
        ui.label("splits / merges");
        ui.label(format!("{} / {}", stats.splits, stats.merges));
        ui.label("dt");
        ui.label(format!("{:.3} ms", stats.dt * 1e3));
        ui.end_row();
        ui.label("density");
        ui.label(format!("{:.0} / {:.0} / {:.0}", stats.rho_min, stats.rho_avg, stats.rho_max));
        ui.label("mass");
        ui.label(format!("{:.4} kg", stats.mass));
        ui.end_row();
        if stats.solver_iterations > 0 || stats.divergence_iterations > 0 {
            // DFSPH: the last step's solves.
            ui.label("iterations").on_hover_text("DFSPH, last step: constant-density / divergence solve iterations");
            ui.label(format!("{} / {}", stats.solver_iterations, stats.divergence_iterations));
            ui.label("error").on_hover_text(
                "DFSPH: the constant-density solve's mean density error; solves unconverged at the cap / cut short by the recording, since the start",
            );
            ui.label(format!("{:.2e} ({} / {})", stats.density_error, stats.unconverged_solves, stats.truncated_solves));
            ui.end_row();
        }
    });
    use egui_plot::{Legend, Line, Plot, PlotPoints};
    let line = |name: &str, value: &dyn Fn(&crate::panel::Sample) -> f64| Line::new(name.to_string(), PlotPoints::from(history.series(value)));
    ui.label("particles (Fig. 8)");
    Plot::new("sph-plot-particles").height(110.0).legend(Legend::default()).show(ui, |p| {
        p.line(line("total", &|s| s.particles as f64));
        p.line(line("surface", &|s| s.surface as f64));
        p.line(line("inner", &|s| s.inner as f64));
    });
    ui.label("splits and merges per step");
    Plot::new("sph-plot-adapt").height(90.0).legend(Legend::default()).show(ui, |p| {
        p.line(line("splits", &|s| s.splits as f64));
        p.line(line("merges", &|s| s.merges as f64));
    });
    ui.label("density (kg/m^3)");
    Plot::new("sph-plot-density").height(90.0).legend(Legend::default()).show(ui, |p| {
        p.line(line("min", &|s| s.rho[0] as f64));
        p.line(line("avg", &|s| s.rho[1] as f64));
        p.line(line("max", &|s| s.rho[2] as f64));
        p.line(line("rho0", &|_| rho0));
    });
    ui.label("steps per second");
    Plot::new("sph-plot-speed").height(70.0).show(ui, |p| p.line(line("steps/s", &|s| s.steps_per_second)));
    ui.label("real-time factor (simulated s per wall s)");
    Plot::new("sph-plot-real-time").height(70.0).show(ui, |p| p.line(line("real time x", &|s| s.real_time_factor)));
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevy::ecs::system::RunSystemOnce;

    /// A preset's colliders become `FluidCollider` entities (replacing the last preset's, not the
    /// app's own), and saving records the colliders' poses.
    #[test]
    fn presets_spawn_their_colliders_and_replace_only_their_own() {
        let mut world = World::new();
        world.insert_resource(SphParams::default());
        world.insert_resource(AdaptiveParams::default());
        let mut scene = SceneDescription::obstacle(Some(2000));
        world.spawn(scene.domain);
        let own = world.spawn((FluidCollider::new(ColliderShape::Sphere { radius: 0.1 }), Transform::from_xyz(1.0, 0.5, 0.5))).id();
        let load = |scene: SceneDescription| {
            move |mut sph: ResMut<SphParams>, mut adaptive: ResMut<AdaptiveParams>, mut domains: Query<&mut FluidDomain>, mut blocks: Query<(Entity, &mut FluidBlock)>, presets: Query<Entity, With<PresetEntity>>, mut commands: Commands| {
                apply_scene(&scene, &mut sph, &mut adaptive, &mut domains, &mut blocks, &presets, &mut commands);
            }
        };
        world.run_system_once(load(scene.clone())).unwrap();
        world.run_system_once(load(scene.clone())).unwrap();
        let mut q = world.query::<(Entity, &FluidCollider, &Transform)>();
        let found: Vec<(Entity, FluidCollider, Transform)> = q.iter(&world).map(|(e, c, t)| (e, c.clone(), *t)).collect();
        assert_eq!(found.len(), 2, "the app's collider and one copy of the preset's: {found:?}");
        assert!(found.iter().any(|(e, _, _)| *e == own));
        let (_, c, t) = found.iter().find(|(e, _, _)| *e != own).unwrap();
        assert_eq!((&c.shape, t.translation), (&scene.colliders[0].shape, scene.colliders[0].translation));
        // Saving records a collider's pose.
        let g = GlobalTransform::from(*t);
        assert_eq!(posed(c, &g), scene.colliders[0]);
        scene.colliders.clear();
        world.run_system_once(load(scene)).unwrap();
        assert_eq!(world.query::<&FluidCollider>().iter(&world).count(), 1, "a preset without colliders leaves the app's own");
    }
}
