//! Shared helpers for the UI and screenshot tests (the one place that knows how a harness is
//! built, like rerun's blessed snapshot helpers).
//!
//! Screenshot tests need a wgpu adapter. Without one they are skipped with a message, unless
//! `AUTOCBCT_REQUIRE_GPU` is set (CI sets it), in which case they fail: CI must never pass having
//! rendered nothing.

#![allow(dead_code)]

pub mod carm_sim;
pub mod flow;
pub mod hooks;
pub mod proxy;

use autocbct::app::{ConsoleApp, ConsoleOptions, files::ScriptedPicker};
use eframe::egui_wgpu;
use egui_kittest::Harness;

/// True when wgpu finds at least one adapter. Panics when none is found and CI requires one.
pub fn gpu_available(test: &str) -> bool {
    let setup = egui_kittest::wgpu::default_wgpu_setup();
    let found = match &setup {
        egui_wgpu::WgpuSetup::CreateNew(c) => {
            let instance = pollster::block_on(setup.new_instance());
            !pollster::block_on(instance.enumerate_adapters(c.instance_descriptor.backends))
                .is_empty()
        }
        _ => true,
    };
    if !found {
        assert!(
            std::env::var_os("AUTOCBCT_REQUIRE_GPU").is_none(),
            "{test}: no wgpu adapter, and AUTOCBCT_REQUIRE_GPU is set (install mesa-vulkan-drivers)"
        );
        eprintln!("SKIPPED {test}: no wgpu adapter (install mesa-vulkan-drivers to run it)");
    }
    found
}

/// ONNX Runtime for the tests that run networks: `None` (with a message) when it is not
/// installed, unless `AUTOCBCT_REQUIRE_ORT` is set (CI sets it), which makes it a failure.
pub fn ort_backend() -> Option<autocbct::ml::ort_backend::OrtBackend> {
    let required = std::env::var_os("AUTOCBCT_REQUIRE_ORT").is_some();
    match autocbct::ml::runtime::runtime(&|l| eprintln!("{l}")) {
        Ok(rt) => Some(autocbct::ml::ort_backend::OrtBackend::new(rt, 1)),
        Err(e) if !required => {
            eprintln!(
                "SKIPPED: ONNX Runtime is not available here ({e}); set AUTOCBCT_REQUIRE_ORT to fail instead"
            );
            None
        }
        Err(e) => panic!("ONNX Runtime is required: {e}"),
    }
}

/// A harness around the real console, rendered by wgpu, at `size` logical pixels.
pub fn console_harness(
    size: [f32; 2],
    options: ConsoleOptions,
    picker: ScriptedPicker,
) -> Harness<'static, ConsoleApp> {
    Harness::builder()
        .with_size(egui::vec2(size[0], size[1]))
        .wgpu()
        .build_eframe(move |cc| ConsoleApp::new(cc, options, Box::new(picker)))
}
