//! Opens the console window.

use std::path::PathBuf;

use anyhow::Context as _;
use autocbct::app::source::SourceSpec;
use autocbct::app::{ConsoleApp, ConsoleOptions, files::NativePicker};
use autocbct::ml::runtime;

/// The scenario the console opens when nothing else is asked for.
pub const DEFAULT_SCENARIO: &str = "lab-radial";

/// The console's options on the command line (the console opens when no subcommand is given).
#[derive(Debug, clap::Args)]
pub struct ConsoleArgs {
    /// Open the console showing this PLY point cloud (room frame, metres).
    #[arg(long, value_name = "FILE")]
    pub cloud: Option<PathBuf>,

    /// The console's source: a shipped scenario of the simulated suite (the default source,
    /// lab-radial) ...
    #[arg(long, value_name = "NAME")]
    pub scenario: Option<String>,

    /// ... with this seed (the scenario's own when absent) ...
    #[arg(long)]
    pub seed: Option<u64>,

    /// ... or an MCAP recording with calibrated cameras ...
    #[arg(long, value_name = "FILE", conflicts_with = "scenario")]
    pub input: Option<PathBuf>,

    /// ... whose cameras' poses are taken from this calibration (`cameras.toml`, as `autocbct
    /// calibrate` writes it) when the recording lacks them or holds old ones.
    #[arg(long, value_name = "FILE", requires = "input")]
    pub calib: Option<PathBuf>,

    /// Connect the console to the C-arm controller at this address at the start (the link
    /// protocol; its token from the environment variable AUTOCBCT_CARM_TOKEN).
    #[arg(long, value_name = "HOST:PORT")]
    pub controller: Option<String>,

    /// When the room refuses the planned way to a target, "Move to target" checks other ways;
    /// it begins none after the first once this many seconds have passed (default 15).
    #[arg(long, value_name = "SECONDS", value_parser = parse_seconds)]
    pub other_ways_budget_s: Option<std::time::Duration>,

    /// The console's event log: every message of the session appended with its UTC time
    /// (default `$XDG_STATE_HOME/autocbct/events.log`, else `~/.local/state/autocbct/events.log`).
    #[arg(long, value_name = "FILE")]
    pub event_log: Option<PathBuf>,
}

/// Opens the console; a bad `--cloud` file or scenario stops here with an error naming it.
pub fn run(args: ConsoleArgs) -> anyhow::Result<()> {
    let ConsoleArgs {
        cloud,
        scenario,
        seed,
        input,
        calib,
        controller,
        other_ways_budget_s: other_ways_budget,
        event_log,
    } = args;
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
        other_ways_budget,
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

/// Parses a duration in seconds (`--other-ways-budget-s`): a finite number, not negative, at most
/// a minute (the technologist waits that long for the verdict).
pub fn parse_seconds(s: &str) -> Result<std::time::Duration, String> {
    let secs: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a number of seconds"))?;
    if !(0.0..=60.0).contains(&secs) {
        return Err(format!("{s} s: give 0 to 60 seconds"));
    }
    Ok(std::time::Duration::from_secs_f64(secs))
}

#[cfg(test)]
mod tests {
    use super::parse_seconds;

    #[test]
    fn the_search_budget_takes_seconds_and_refuses_what_is_not() {
        assert_eq!(
            parse_seconds("2.5"),
            Ok(std::time::Duration::from_millis(2500))
        );
        assert_eq!(parse_seconds("0"), Ok(std::time::Duration::ZERO));
        for bad in ["-1", "NaN", "inf", "61", "eight", ""] {
            let e = parse_seconds(bad).expect_err(bad);
            assert!(e.contains("seconds"), "{bad}: {e}");
        }
    }
}
