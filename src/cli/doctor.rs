//! `autocbct doctor`.

use autocbct::doctor;

/// Prints the report; fails when ONNX Runtime cannot be loaded or its self-check fails.
pub fn run() -> anyhow::Result<()> {
    println!("autocbct {} doctor", env!("CARGO_PKG_VERSION"));
    println!();
    let adapters = doctor::wgpu_adapters();
    if adapters.is_empty() {
        println!("wgpu: no adapter found (install mesa-vulkan-drivers for a CPU renderer)");
    }
    for a in &adapters {
        println!(
            "wgpu adapter: {} ({}, {})",
            a.name, a.backend, a.device_type
        );
    }
    println!();
    print!("{}", doctor::assets_report());
    println!();
    let lines = doctor::check_onnx_runtime(&|l| eprintln!("{l}"))?;
    for l in &lines {
        println!("{l}");
    }
    if lines.iter().any(|l| l.contains("FAILED")) {
        anyhow::bail!("the ONNX Runtime self-check failed");
    }
    Ok(())
}
