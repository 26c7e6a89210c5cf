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
    let adapter = bevy::tasks::block_on(wgpu::util::initialize_adapter_from_env_or_default(&instance, None))
        .map_err(|e| NoAdapter { reason: e.to_string() })?;
    let info = adapter.get_info();
    Ok(AdapterSummary {
        name: info.name,
        backend: format!("{:?}", info.backend),
        device_type: format!("{:?}", info.device_type),
        driver: format!("{} {}", info.driver, info.driver_info).trim().to_string(),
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

    #[test]
    fn the_error_names_the_fix() {
        let msg = NoAdapter { reason: "none".into() }.to_string();
        assert!(msg.contains("mesa-vulkan-drivers"));
    }
}
