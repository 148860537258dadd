//! `autocbct carm-sim`: serves the controller link protocol from the simulator.

use std::io::Write as _;
use std::net::SocketAddr;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

use anyhow::{Context as _, bail};
use autocbct::carm::driver::sim::SimDriver;
use autocbct::carm::driver::{JointLimit, server, wire};
use autocbct::carm::{BuiltinCArm, Suite};

/// Options of `carm-sim`.
#[derive(Debug, clap::Args)]
pub struct CarmSimArgs {
    /// Address to listen on; loopback unless --allow-remote.
    #[arg(long, default_value = "127.0.0.1:7410")]
    listen: SocketAddr,
    /// The shared token clients must send first (or set AUTOCBCT_CARM_TOKEN).
    #[arg(long)]
    token: Option<String>,
    /// Which built-in C-arm to simulate.
    #[arg(long, value_enum, default_value = "floor")]
    carm: CarmChoice,
    /// Run the simulated clock this many times faster than real time.
    #[arg(long, default_value_t = 1.0)]
    time_scale: f64,
    /// Allow listening on a non-loopback address.
    #[arg(long)]
    allow_remote: bool,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum CarmChoice {
    Floor,
    Ceiling,
}

/// Runs the server until killed.
pub fn run(args: CarmSimArgs) -> anyhow::Result<()> {
    if !args.listen.ip().is_loopback() && !args.allow_remote {
        bail!(
            "refusing to listen on {} (not loopback); pass --allow-remote if you mean it",
            args.listen
        );
    }
    let token = args
        .token
        .or_else(|| {
            std::env::var(wire::TOKEN_ENV)
                .ok()
                .filter(|t| !t.is_empty())
        })
        .context(format!(
            "a token is required: pass --token or set {}",
            wire::TOKEN_ENV
        ))?;
    if !(args.time_scale > 0.0 && args.time_scale <= 100.0) {
        bail!("--time-scale must be in (0, 100], got {}", args.time_scale);
    }
    let which = match args.carm {
        CarmChoice::Floor => BuiltinCArm::Floor,
        CarmChoice::Ceiling => BuiltinCArm::Ceiling,
    };
    let suite = Suite::builtin(which).context("loading the C-arm model")?;
    let limits = JointLimit::of_suite(&suite);
    let driver = Arc::new(Mutex::new(SimDriver::threaded(
        limits,
        suite.flatten(&suite.home()),
        args.time_scale,
    )));
    let listener = std::net::TcpListener::bind(args.listen)
        .with_context(|| format!("cannot listen on {}", args.listen))?;
    let addr = listener.local_addr()?;
    println!(
        "carm-sim: {} listening on {addr} (protocol v{})",
        suite.carm.name,
        wire::VERSION
    );
    std::io::stdout().flush().ok();
    server::serve(listener, driver, token, Arc::new(AtomicBool::new(false))).context("serving")?;
    Ok(())
}
