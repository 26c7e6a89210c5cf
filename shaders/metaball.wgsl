// The metaball ray-cast material (paper section 6; Rust: src/render/material.rs). Drawn on the proxy
// box of the render grid; every fragment casts its pixel's ray through the grid of surface
// metaballs (render_grid.wgsl) and writes the colour and the depth of the isosurface, or discards.
//
// Metaball p (Eq 10): f_p(x) = H exp(-(d / r_s)^2 / (2 sigma_m^2)) for d = |x - x_p| < r_s = c1 h_p.
// Isosurface (Eq 11): F(x) = sum_p f_p(x) = C = f(c2). sigma_m from Eq 12, H from Eq 13.
// Ray x(t) = E + R t (Eq 14): t_low = first entry into a sphere S_p (radius r_s), where F first
// becomes non-zero; t_high = first entry into an inner sphere S'_p (radius c2 r_s), where F >= C is
// guaranteed. Only metaballs with t_p <= t_high take part (they are the ones whose support holds
// points of [t_low, t_high]); F(t) = C is solved by bisection on [t_low, t_high]. When no S'_p is
// hit, the ray steps from t_low by Delta a few times (march_steps) looking for F >= C.

#import bevy_pbr::forward_io::VertexOutput
#import bevy_pbr::mesh_view_bindings::{view, lights}
#import bevy_pbr::view_transformations::{frag_coord_to_ndc, position_ndc_to_world, position_world_to_clip}

// Mirror of `GpuMetaballParams` (src/render/material.rs): 80 bytes.
struct MetaballParams {
    water_color: vec3<f32>,
    sigma: f32,
    absorption: vec3<f32>,
    height: f32,
    sky_color: vec3<f32>,
    iso: f32,
    fresnel_f0: f32,
    shininess: f32,
    march_step: f32,
    c2: f32,
    bisection_iterations: u32,
    march_steps: u32,
    pad0: u32,
    pad1: u32,
}

// struct RenderGrid, render_bucket: shaders/render_cells.wgsl, and the hashes of shaders/hash.wgsl,
// appended to this file by render::material::metaball_source().

@group(#{MATERIAL_BIND_GROUP}) @binding(0) var<uniform> metaball: MetaballParams;
@group(#{MATERIAL_BIND_GROUP}) @binding(1) var<uniform> grid: RenderGrid;
@group(#{MATERIAL_BIND_GROUP}) @binding(2) var<storage, read> starts: array<u32>;
@group(#{MATERIAL_BIND_GROUP}) @binding(3) var<storage, read> entries: array<u32>;
@group(#{MATERIAL_BIND_GROUP}) @binding(4) var<storage, read> items: array<vec4<f32>>;
@group(#{MATERIAL_BIND_GROUP}) @binding(5) var<storage, read> item_flags: array<u32>;
// The build's counters and the items' bounding box (render_grid.wgsl).
@group(#{MATERIAL_BIND_GROUP}) @binding(6) var<storage, read> render_state: array<u32>;

// Particle flags (src/particle.rs).
const FLAG_SURFACE: u32 = 1u;
const FLAG_INNER: u32 = 2u;
const FLAG_SPLIT: u32 = 4u;
const FLAG_MERGED: u32 = 8u;

const FAR: f32 = 3.4e38;

struct FragmentOutput {
    @location(0) color: vec4<f32>,
    @builtin(frag_depth) depth: f32,
}

fn grid_max() -> vec3<f32> {
    return grid.origin + vec3<f32>(grid.dims) * grid.cell;
}

// Entry and exit distances of the ray o + d t through the box [box_lo, box_hi] (slab method).
fn ray_through(o: vec3<f32>, d: vec3<f32>, box_lo: vec3<f32>, box_hi: vec3<f32>) -> vec2<f32> {
    let inv = 1.0 / d;
    let a = (box_lo - o) * inv;
    let b = (box_hi - o) * inv;
    let lo = min(a, b);
    let hi = max(a, b);
    return vec2<f32>(max(max(lo.x, lo.y), lo.z), min(min(hi.x, hi.y), hi.z));
}

// Through the grid box (the proxy mesh).
fn ray_box(o: vec3<f32>, d: vec3<f32>) -> vec2<f32> {
    return ray_through(o, d, grid.origin, grid_max());
}

// Through the bounding box of this frame's metaballs, or an empty span when there are none:
// nothing outside it can be hit, so rays through empty parts of a large box cost nothing.
fn ray_water(o: vec3<f32>, d: vec3<f32>) -> vec2<f32> {
    var lo: vec3<f32>;
    var hi: vec3<f32>;
    for (var a = 0u; a < 3u; a++) {
        lo[a] = from_ordered_bits(~render_state[RENDER_BOUNDS_LO + a]);
        hi[a] = from_ordered_bits(render_state[RENDER_BOUNDS_HI + a]);
    }
    if render_state[0] == 0u || !all(lo <= hi) {
        return vec2<f32>(1.0, 0.0);
    }
    return ray_through(o, d, lo, hi);
}

fn cell_coord(x: vec3<f32>) -> vec3<i32> {
    let c = vec3<i32>(floor((x - grid.origin) / grid.cell));
    return clamp(c, vec3<i32>(0), vec3<i32>(grid.dims) - vec3<i32>(1));
}

// The entries of bucket k (clamped to the entry capacity): those of the cells hashed to it.
fn cell_entries(k: u32) -> vec2<u32> {
    let end = min(starts[k + 1u], grid.max_entries);
    return vec2<u32>(min(starts[k], end), end);
}

// Eq 10 on the normalised distance x = d / r_s.
fn metaball_f(x2: f32) -> f32 {
    return metaball.height * exp(-x2 / (2.0 * metaball.sigma * metaball.sigma));
}

// F(x) of Eq 11: every metaball whose support holds x is listed, once, in the bucket of x's cell
// (the bucket's other items lie farther than their radius from x and add nothing).
fn field(x: vec3<f32>) -> f32 {
    let range = cell_entries(render_bucket(cell_coord(x)));
    var f = 0.0;
    for (var e = range.x; e < range.y; e++) {
        let it = items[entries[e]];
        let q = x - it.xyz;
        let d2 = dot(q, q);
        if d2 < it.w * it.w {
            f += metaball_f(d2 / (it.w * it.w));
        }
    }
    return f;
}

// grad F(x): sum of f'(x_n) (x - x_p) / (d r_s) = -f (x - x_p) / (sigma^2 r_s^2).
fn field_gradient(x: vec3<f32>) -> vec3<f32> {
    let range = cell_entries(render_bucket(cell_coord(x)));
    var g = vec3<f32>(0.0);
    for (var e = range.x; e < range.y; e++) {
        let it = items[entries[e]];
        let q = x - it.xyz;
        let r2 = it.w * it.w;
        let d2 = dot(q, q);
        if d2 < r2 {
            g -= metaball_f(d2 / r2) / (metaball.sigma * metaball.sigma * r2) * q;
        }
    }
    return g;
}

struct Bracket {
    // First entry into a sphere S_p, its radius and item.
    t_low: f32,
    r_low: f32,
    i_low: u32,
    // First entry into an inner sphere S'_p.
    t_high: f32,
}

// Walks the grid cells along o + d t from t_start to t_end (3-D DDA) and brackets the ray. The walk
// stops at the first cell entered after t_high (after t_low when `nearest` asks only for the first
// sphere): a sphere not yet seen lies in later cells only, so its entry cannot come earlier.
// A bucket also holds the spheres of the other cells hashed to it: their entries are real
// entries of the ray into real spheres, so the minima stay those of the spheres along the ray.
fn bracket(o: vec3<f32>, d: vec3<f32>, t_start: f32, t_end: f32, nearest: bool) -> Bracket {
    var b = Bracket(FAR, 0.0, 0u, FAR);
    let dir_step = vec3<i32>(sign(d));
    let inv = 1.0 / abs(d);
    var c = cell_coord(o + d * t_start);
    let cell_lo = grid.origin + vec3<f32>(c) * grid.cell;
    let next_face = cell_lo + select(vec3<f32>(0.0), vec3<f32>(grid.cell), dir_step > vec3<i32>(0));
    var t_next = select(vec3<f32>(FAR), (next_face - o) / d, d != vec3<f32>(0.0));
    let t_delta = grid.cell * inv;
    let c2 = metaball.c2 * metaball.c2;
    var t_cell = t_start;
    let max_cells = grid.dims.x + grid.dims.y + grid.dims.z + 3u;
    for (var n = 0u; n < max_cells; n++) {
        let limit = select(b.t_high, b.t_low, nearest);
        if t_cell > t_end || t_cell > limit {
            break;
        }
        let range = cell_entries(render_bucket(c));
        for (var e = range.x; e < range.y; e++) {
            let index = entries[e];
            let it = items[index];
            let oc = o - it.xyz;
            let half_b = dot(oc, d);
            let oc2 = dot(oc, oc);
            let r2 = it.w * it.w;
            let disc = half_b * half_b - (oc2 - r2);
            if disc < 0.0 {
                continue;
            }
            let s = sqrt(disc);
            if -half_b + s < t_start {
                continue; // behind
            }
            let entry = max(-half_b - s, t_start);
            if entry < b.t_low {
                b.t_low = entry;
                b.r_low = it.w;
                b.i_low = index;
            }
            let disc_inner = half_b * half_b - (oc2 - c2 * r2);
            if disc_inner >= 0.0 {
                let s_inner = sqrt(disc_inner);
                if -half_b + s_inner >= t_start {
                    b.t_high = min(b.t_high, max(-half_b - s_inner, t_start));
                }
            }
        }
        // Into the neighbouring cell across the nearest face.
        if t_next.x <= t_next.y && t_next.x <= t_next.z {
            t_cell = t_next.x;
            t_next.x += t_delta.x;
            c.x += dir_step.x;
        } else if t_next.y <= t_next.z {
            t_cell = t_next.y;
            t_next.y += t_delta.y;
            c.y += dir_step.y;
        } else {
            t_cell = t_next.z;
            t_next.z += t_delta.z;
            c.z += dir_step.z;
        }
        if any(c < vec3<i32>(0)) || any(c >= vec3<i32>(grid.dims)) {
            break;
        }
    }
    return b;
}

// The first t in [t_start, t_end] with F = C (Eq 14), or -1 when the ray misses the surface.
fn cast_ray(o: vec3<f32>, d: vec3<f32>, t_start: f32, t_end: f32) -> f32 {
    let b = bracket(o, d, t_start, t_end, false);
    if b.t_low > t_end {
        return -1.0;
    }
    if field(o + d * b.t_low) >= metaball.iso {
        return b.t_low; // the ray starts inside the fluid
    }
    var lo = b.t_low;
    var hi = b.t_high;
    if b.t_high > t_end {
        // No S'_p on the ray: step from t_low by Delta (section 6.2).
        let delta = metaball.march_step * b.r_low;
        var found = false;
        var t = b.t_low;
        for (var k = 0u; k < metaball.march_steps; k++) {
            t += delta;
            if t > t_end {
                break;
            }
            if field(o + d * t) >= metaball.iso {
                hi = t;
                lo = t - delta;
                found = true;
                break;
            }
        }
        if !found {
            return -1.0;
        }
    }
    for (var k = 0u; k < metaball.bisection_iterations; k++) {
        let mid = 0.5 * (lo + hi);
        if field(o + d * mid) >= metaball.iso {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    return hi;
}

// Specular from the scene's directional lights: Blinn-Phong with the light's hue (its brightness
// normalised, so the highlight does not depend on the camera's exposure settings).
fn specular(n: vec3<f32>, v: vec3<f32>) -> vec3<f32> {
    var s = vec3<f32>(0.0);
    for (var i = 0u; i < lights.n_directional_lights; i++) {
        let light = lights.directional_lights[i];
        let l = light.direction_to_light;
        let hv = normalize(l + v);
        let hue = light.color.rgb / max(max(light.color.r, light.color.g), max(light.color.b, 1e-6));
        s += hue * pow(max(dot(n, hv), 0.0), metaball.shininess) * step(0.0, dot(n, l));
    }
    return s;
}

fn debug_color(flags: u32) -> vec3<f32> {
    var c = vec3<f32>(0.55, 0.55, 0.6);
    if (flags & FLAG_SURFACE) != 0u {
        c = vec3<f32>(0.85, 0.08, 0.06);
    } else if (flags & FLAG_INNER) != 0u {
        c = vec3<f32>(0.08, 0.7, 0.12);
    }
    if (flags & FLAG_SPLIT) != 0u {
        c = mix(c, vec3<f32>(1.0, 0.95, 0.4), 0.45);
    }
    if (flags & FLAG_MERGED) != 0u {
        c = c * 0.45;
    }
    return c;
}

@fragment
fn fragment(in: VertexOutput) -> FragmentOutput {
    // The pixel's ray, from the near plane (perspective and orthographic alike).
    let ndc = frag_coord_to_ndc(in.position);
    let o = position_ndc_to_world(vec3<f32>(ndc.xy, 1.0));
    let d = normalize(position_ndc_to_world(vec3<f32>(ndc.xy, 0.5)) - o);
    let span = ray_box(o, d);
    let water = ray_water(o, d);
    let t_start = max(max(span.x, water.x), 0.0);
    let t_end = min(span.y, water.y);
    if t_start >= t_end {
        discard;
    }
    // Both faces of the box are drawn (a camera inside sees only back faces). When the ray enters
    // the box from outside, only the fragment on the entry face casts it: the one on the exit face
    // is dropped, so each pixel is cast once.
    let p = in.world_position.xyz;
    if span.x > 0.0 && distance(p, o + d * span.x) > distance(p, o + d * span.y) {
        discard;
    }

    var out: FragmentOutput;
    let v = -d;
    // The grid's flag, not a material parameter: it changes in the same frame as the grid's items.
    if grid.debug != 0u {
        // Paper Fig. 9: every particle as a small sphere, coloured by its flags.
        let b = bracket(o, d, t_start, t_end, true);
        if b.t_low > t_end {
            discard;
        }
        let x = o + d * b.t_low;
        let n = normalize(x - items[b.i_low].xyz);
        let lit = 0.35 + 0.65 * max(dot(n, v), 0.0);
        out.color = vec4<f32>(debug_color(item_flags[b.i_low]) * lit, 1.0);
        let clip = position_world_to_clip(x);
        out.depth = clip.z / clip.w;
        return out;
    }

    let t = cast_ray(o, d, t_start, t_end);
    if t < 0.0 {
        discard;
    }
    let x = o + d * t;
    var n = -field_gradient(x);
    n = select(v, normalize(n), dot(n, n) > 0.0);
    if dot(n, v) < 0.0 {
        n = -n; // seen from inside the water
    }
    // Thickness along the ray: the back surface, found by casting from the far end towards x.
    let far = o + d * t_end;
    let back = cast_ray(far, -d, 0.0, t_end - t);
    let thickness = select(0.5 * grid.cell, t_end - back - t, back >= 0.0);
    let transmittance = exp(-metaball.absorption * max(thickness, 0.0));
    // Body colour: the water's colour, lighter where thin (Beer-Lambert through the thickness).
    let body = mix(metaball.water_color, metaball.sky_color * 0.6, transmittance);
    // Schlick's Fresnel term mixes in the reflected sky (brighter towards the zenith).
    let cos_v = clamp(dot(n, v), 0.0, 1.0);
    let fresnel = metaball.fresnel_f0 + (1.0 - metaball.fresnel_f0) * pow(1.0 - cos_v, 5.0);
    let r = reflect(d, n);
    let sky = metaball.sky_color * (0.75 + 0.25 * clamp(r.y, 0.0, 1.0));
    let color = mix(body, sky, fresnel) + specular(n, v);
    out.color = vec4<f32>(color, 1.0);
    let clip = position_world_to_clip(x);
    out.depth = clip.z / clip.w;
    return out;
}
