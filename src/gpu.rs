//! Finding a GPU adapter, with a clear error when there is none.
//!
//! The GPU passes (and their tests) need a wgpu device. On machines without a GPU that is Mesa's
//! lavapipe, a software Vulkan driver (Debian packages `mesa-vulkan-drivers` and `libvulkan1`).
//! `WGPU_ADAPTER_NAME=llvmpipe` or `WGPU_FORCE_FALLBACK_ADAPTER=1` select it where a GPU exists too.

use std::fmt;

/// What was found.
#[derive(Clone, Debug, PartialEq)]
pub struct AdapterSummary {
    /// Adapter name, e.g. `llvmpipe (LLVM 15.0.6, 256 bits)` or `NVIDIA H100`.
    pub name: String,
    /// Backend, e.g. `Vulkan`.
    pub backend: String,
    /// Device type, e.g. `Cpu` for lavapipe, `DiscreteGpu`.
    pub device_type: String,
    /// Driver and driver info.
    pub driver: String,
}

impl fmt::Display for AdapterSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({}, {}, {})", self.name, self.backend, self.device_type, self.driver)
    }
}

/// No adapter could be found.
#[derive(Clone, Debug, PartialEq)]
pub struct NoAdapter {
    /// What wgpu said.
    pub reason: String,
}

impl fmt::Display for NoAdapter {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "no GPU adapter found ({}). Install a Vulkan driver: on Debian/Ubuntu `apt-get install mesa-vulkan-drivers libvulkan1` \
             gives the software adapter lavapipe; select it with WGPU_ADAPTER_NAME=llvmpipe",
            self.reason
        )
    }
}

impl std::error::Error for NoAdapter {}

/// Asks wgpu for an adapter (honouring `WGPU_BACKEND`, `WGPU_ADAPTER_NAME`,
/// `WGPU_FORCE_FALLBACK_ADAPTER` and `WGPU_POWER_PREF`).
pub fn probe_adapter() -> Result<AdapterSummary, NoAdapter> {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    Ok(summary(&request_adapter(&instance)?))
}

/// What `adapter` is.
pub(crate) fn summary(adapter: &wgpu::Adapter) -> AdapterSummary {
    let info = adapter.get_info();
    AdapterSummary {
        name: info.name,
        backend: format!("{:?}", info.backend),
        device_type: format!("{:?}", info.device_type),
        driver: format!("{} {}", info.driver, info.driver_info).trim().to_string(),
    }
}

/// The adapter the environment chooses: the first whose name contains `WGPU_ADAPTER_NAME`
/// (case-insensitive) where that is set, else wgpu's default for `WGPU_POWER_PREF` (a software
/// adapter where `WGPU_FORCE_FALLBACK_ADAPTER` is set and not `0` or `false`, as in an app). As
/// `wgpu::util::initialize_adapter_from_env_or_default`, except that a name matching no adapter is
/// a [`NoAdapter`] naming the adapters there are, not a panic inside wgpu.
pub(crate) fn request_adapter(instance: &wgpu::Instance) -> Result<wgpu::Adapter, NoAdapter> {
    if let Some(wanted) = std::env::var("WGPU_ADAPTER_NAME").ok().filter(|n| !n.is_empty()) {
        let adapters = bevy::tasks::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
        let names: Vec<String> = adapters.iter().map(|a| a.get_info().name).collect();
        let chosen = adapter_named(&wanted, &names)?;
        return Ok(adapters.into_iter().nth(chosen).expect("adapter_named returns an index into the names"));
    }
    // As Bevy's renderer reads it (bevy_render::renderer::initialize_renderer).
    let force_fallback_adapter = std::env::var("WGPU_FORCE_FALLBACK_ADAPTER").is_ok_and(|v| !(v.is_empty() || v == "0" || v == "false"));
    let options = wgpu::RequestAdapterOptions {
        power_preference: wgpu::PowerPreference::from_env().unwrap_or_default(),
        force_fallback_adapter,
        ..Default::default()
    };
    bevy::tasks::block_on(instance.request_adapter(&options)).map_err(|e| NoAdapter { reason: e.to_string() })
}

/// The index of the first of `names` that contains `wanted` (case-insensitive, as wgpu matches
/// `WGPU_ADAPTER_NAME`), or why none does.
fn adapter_named(wanted: &str, names: &[String]) -> Result<usize, NoAdapter> {
    let lower = wanted.to_lowercase();
    names.iter().position(|n| n.to_lowercase().contains(&lower)).ok_or_else(|| NoAdapter {
        reason: if names.is_empty() {
            format!("WGPU_ADAPTER_NAME={wanted}, and wgpu sees no adapter at all")
        } else {
            format!("WGPU_ADAPTER_NAME={wanted} matches none of the adapters wgpu sees: {}", names.join(", "))
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The GPU tier needs an adapter: this fails loudly, with the fix, where there is none.
    #[test]
    fn an_adapter_is_available() {
        match probe_adapter() {
            Ok(a) => println!("GPU adapter: {a}"),
            Err(e) => panic!("{e}"),
        }
    }

    /// A `WGPU_ADAPTER_NAME` that matches nothing is an error that names the adapters and the fix
    /// (wgpu's own lookup panics).
    #[test]
    fn an_adapter_name_matching_nothing_is_an_error() {
        let names = vec!["NVIDIA H100".to_string(), "llvmpipe (LLVM 15.0.6, 256 bits)".to_string()];
        assert_eq!(adapter_named("LLVMpipe", &names).unwrap(), 1);
        assert_eq!(adapter_named("h100", &names).unwrap(), 0);
        let msg = adapter_named("radeon", &names).unwrap_err().to_string();
        assert!(msg.contains("WGPU_ADAPTER_NAME=radeon") && msg.contains("NVIDIA H100, llvmpipe") && msg.contains("mesa-vulkan-drivers"), "{msg}");
        let msg = adapter_named("llvmpipe", &[]).unwrap_err().to_string();
        assert!(msg.contains("no adapter at all") && msg.contains("mesa-vulkan-drivers"), "{msg}");
    }

    #[test]
    fn the_error_names_the_fix() {
        let msg = NoAdapter { reason: "none".into() }.to_string();
        assert!(msg.contains("mesa-vulkan-drivers"));
    }
}
