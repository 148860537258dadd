//! Opens the console window.

use std::path::PathBuf;

use anyhow::Context as _;
use autocbct::app::source::SourceSpec;
use autocbct::app::{ConsoleApp, ConsoleOptions, files::NativePicker};
use autocbct::ml::runtime;

/// The scenario the console opens when nothing else is asked for.
pub const DEFAULT_SCENARIO: &str = "lab-radial";

/// Opens the console; a bad `--cloud` file or scenario stops here with an error naming it.
pub fn run(
    cloud: Option<PathBuf>,
    scenario: Option<String>,
    seed: Option<u64>,
    input: Option<PathBuf>,
    calib: Option<PathBuf>,
    event_log: Option<PathBuf>,
    controller: Option<String>,
) -> anyhow::Result<()> {
    let controller = match controller {
        Some(addr) => {
            let token = std::env::var("AUTOCBCT_CARM_TOKEN")
                .ok()
                .filter(|t| !t.is_empty())
                .with_context(|| {
                    format!(
                        "--controller {addr}: set the controller's token in the environment variable AUTOCBCT_CARM_TOKEN"
                    )
                })?;
            Some((addr, token))
        }
        None => None,
    };
    let source = match (&input, &scenario, &cloud) {
        (Some(path), _, _) => Some(SourceSpec::Recording {
            path: path.clone(),
            calibration: calib,
        }),
        (None, None, Some(_)) => None,
        (None, name, _) => {
            let name = name.as_deref().unwrap_or(DEFAULT_SCENARIO);
            let s = autocbct::sim::Scenario::by_name_or_path(name)
                .with_context(|| format!("--scenario {name}"))?;
            Some(SourceSpec::Sim {
                scenario: name.to_owned(),
                seed: seed.unwrap_or(s.seed),
            })
        }
    };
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
    let event_log = event_log.or_else(autocbct::app::event_log::default_path);
    match &event_log {
        Some(p) => log::info!("event log: {}", p.display()),
        None => log::warn!("no event log: neither XDG_STATE_HOME nor HOME is set"),
    }
    let console_options = ConsoleOptions {
        cloud,
        source,
        event_log,
        controller,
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
