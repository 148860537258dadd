//! Opens the console window.

use std::path::PathBuf;

use anyhow::Context as _;
use autocbct::app::{ConsoleApp, ConsoleOptions, files::NativePicker};
use autocbct::ml::runtime;

/// Opens the console; a bad `--cloud` file stops here with an error naming it.
pub fn run(cloud: Option<PathBuf>) -> anyhow::Result<()> {
    if let Some(path) = &cloud {
        autocbct::cloud::ply::read_ply(path)
            .context("cannot open the point cloud given with --cloud")?;
    }
    let location = runtime::locate_or_provision(&|line| eprintln!("{line}"))
        .context("the console needs ONNX Runtime for its keypoint networks")?;
    log::info!("ONNX Runtime library: {}", location.path.display());

    let options = eframe::NativeOptions {
        renderer: eframe::Renderer::Wgpu,
        viewport: egui::ViewportBuilder::default()
            .with_title("AutoCBCT console")
            .with_inner_size([1400.0, 900.0])
            .with_min_inner_size([900.0, 600.0]),
        ..Default::default()
    };
    let console_options = ConsoleOptions {
        cloud,
        ..Default::default()
    };
    eframe::run_native(
        "AutoCBCT console",
        options,
        Box::new(move |cc| {
            Ok(Box::new(ConsoleApp::new(
                cc,
                console_options,
                Box::new(NativePicker),
            )))
        }),
    )
    .map_err(|e| anyhow::anyhow!("the console window could not be opened: {e}"))
}
