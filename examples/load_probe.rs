//! What one storage-buffer load costs in a compute shader on the GPU device, against the same
//! loop on the CPU: the figures behind "where the time goes" in the README (the gathers are loops
//! of loads at indices that differ per invocation).
//!
//! ```text
//! cargo run --release --example load_probe
//! ```
//!
//! Each invocation runs the same loop of `ITERATIONS` iterations; the variants differ only in the
//! load of each iteration: none (the index arithmetic alone), a `vec4<f32>` at an index that differs
//! per invocation (random, or consecutive across neighbouring invocations), one `f32` of it, and
//! a `vec4<f32>` at an index shared by the whole workgroup. The cost of a load is the variant's time
//! less the time without loads, per invocation and iteration. The CPU runs the same loops on every
//! core (one thread per core).

use std::time::Instant;

use bevy_adaptive_sph::sim::context::GpuContext;

/// Invocations per dispatch.
const INVOCATIONS: u32 = 1 << 16;
/// Loop iterations per invocation.
const ITERATIONS: u32 = 256;
/// `vec4<f32>` elements of the data buffer (1 MiB: the size of a 20,000-particle record buffer).
const ELEMENTS: u32 = 1 << 16;
/// Timed repetitions (the fastest counts).
const REPEATS: usize = 5;

const SHADER: &str = r#"
override MODE: u32 = 0u;
const ITERATIONS: u32 = ITERATIONS_VALUE;
const MASK: u32 = MASK_VALUE;

@group(0) @binding(0) var<storage, read> data: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> sums: array<f32>;

fn mix_index(i: u32, k: u32) -> u32 {
    var h = (i * 0x9E3779B1u) ^ (k * 0x85EBCA6Bu);
    h ^= h >> 15u;
    return h;
}

@compute @workgroup_size(64)
fn probe(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wg: vec3<u32>) {
    let i = gid.x;
    var acc = 0.0;
    for (var k = 0u; k < ITERATIONS; k++) {
        switch MODE {
            case 0u: { acc += f32(mix_index(i, k) & MASK) * 1e-9; }
            case 1u: { acc += dot(data[mix_index(i, k) & MASK], vec4<f32>(1.0)); }
            case 2u: { acc += data[mix_index(i, k) & MASK].x; }
            case 3u: { acc += dot(data[(i + k * 64u) & MASK], vec4<f32>(1.0)); }
            default: { acc += dot(data[mix_index(wg.x, k) & MASK], vec4<f32>(1.0)); }
        }
    }
    sums[i] = acc;
}
"#;

const VARIANTS: [&str; 5] = [
    "no load (index arithmetic only)",
    "vec4<f32> at a random index per invocation",
    "f32 at a random index per invocation",
    "vec4<f32>, consecutive invocations at consecutive indices",
    "vec4<f32> at one index for the whole workgroup",
];

fn mix_index(i: u32, k: u32) -> u32 {
    let mut h = i.wrapping_mul(0x9E37_79B1) ^ k.wrapping_mul(0x85EB_CA6B);
    h ^= h >> 15;
    h
}

/// Seconds of the fastest of `REPEATS` runs of `f`.
fn fastest(mut f: impl FnMut()) -> f64 {
    f();
    (0..REPEATS)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

/// The CPU twin of a variant, on `threads` threads; returns a checksum so nothing is optimised away.
fn cpu_variant(mode: u32, data: &[[f32; 4]], threads: u32) -> f32 {
    let mask = ELEMENTS - 1;
    let per = INVOCATIONS / threads;
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                s.spawn(move || {
                    let mut sum = 0.0f32;
                    for i in t * per..(t + 1) * per {
                        let mut acc = 0.0f32;
                        for k in 0..ITERATIONS {
                            acc += match mode {
                                0 => (mix_index(i, k) & mask) as f32 * 1e-9,
                                1 => data[(mix_index(i, k) & mask) as usize].iter().sum::<f32>(),
                                2 => data[(mix_index(i, k) & mask) as usize][0],
                                3 => data[((i + k * 64) & mask) as usize].iter().sum::<f32>(),
                                _ => data[(mix_index(i / 64, k) & mask) as usize].iter().sum::<f32>(),
                            };
                        }
                        sum += acc;
                    }
                    sum
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("cpu thread")).sum()
    })
}

fn main() {
    let ctx = GpuContext::new().unwrap_or_else(|e| {
        eprintln!("error: {e}");
        std::process::exit(1);
    });
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get() as u32);
    println!("device: {}; CPU: {threads} threads", ctx.adapter.name);
    let data: Vec<[f32; 4]> = (0..ELEMENTS).map(|i| [i as f32, 1.0, 2.0, 3.0]).collect();
    let data_buffer = ctx.storage_init("sph:probe:data", &data);
    let out = ctx.storage("sph:probe:out", u64::from(INVOCATIONS) * 4, wgpu::BufferUsages::empty());
    let source = SHADER.replace("ITERATIONS_VALUE", &format!("{ITERATIONS}u")).replace("MASK_VALUE", &format!("{}u", ELEMENTS - 1));
    let loads = f64::from(INVOCATIONS) * f64::from(ITERATIONS);
    let mut base = (0.0, 0.0);
    println!("| variant | GPU ns per invocation and iteration | GPU ns per load | CPU ns per iteration (all threads) | CPU ns per load |");
    println!("|---|---|---|---|---|");
    for (mode, name) in VARIANTS.iter().enumerate() {
        let pipeline = ctx
            .compute_pipeline_specialised("sph:probe", &source, "probe", None, &[("MODE", mode as f64)])
            .unwrap_or_else(|e| {
                eprintln!("error: {e}");
                std::process::exit(1);
            });
        let group = ctx.bind_group("sph:probe", &pipeline.get_bind_group_layout(0), &[(0, &data_buffer), (1, &out)]);
        let gpu = fastest(|| {
            let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("sph:probe") });
            {
                let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("sph:probe"), timestamp_writes: None });
                pass.set_pipeline(&pipeline);
                pass.set_bind_group(0, &group, &[]);
                pass.dispatch_workgroups(INVOCATIONS / 64, 1, 1);
            }
            ctx.queue.submit([encoder.finish()]);
            ctx.device.poll(wgpu::PollType::wait_indefinitely()).expect("device poll");
        }) * 1e9
            / loads;
        let mut checksum = 0.0;
        let cpu = fastest(|| checksum += cpu_variant(mode as u32, &data, threads)) * 1e9 / loads;
        std::hint::black_box(checksum);
        if mode == 0 {
            base = (gpu, cpu);
            println!("| {name} | {gpu:.3} | - | {cpu:.3} | - |");
        } else {
            println!("| {name} | {gpu:.3} | {:.3} | {cpu:.3} | {:.3} |", gpu - base.0, cpu - base.1);
        }
    }
}
