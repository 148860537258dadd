//! `autocbct vtr`: the virtual test run of a protocol against a room cloud (a PLY, or the fused
//! views of a recording), written as JSON.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use autocbct::carm::protocol::{self, Protocol};
use autocbct::carm::system::{BuiltinCArm, Suite, builtin_table_path};
use autocbct::cloud::PointCloud;
use autocbct::cloud::fuse::{FuseOptions, fuse};
use autocbct::vtr::{VtrConfig, VtrResult, protocol_trajectory};

/// Options of `vtr`.
#[derive(Debug, clap::Args)]
pub struct VtrArgs {
    /// The room cloud: a PLY in the room frame, metres.
    #[arg(long, conflicts_with = "input", required_unless_present = "input")]
    cloud: Option<PathBuf>,
    /// A recording (MCAP): its views are fused into the room cloud, and the C-arm model and joint
    /// state come from it unless given.
    #[arg(long)]
    input: Option<PathBuf>,
    /// Which frameset of the recording (0 = the first).
    #[arg(long, default_value_t = 0)]
    frame: usize,
    /// The C-arm: `floor` or `ceiling` (the shipped models), a system.toml, or a URDF with its
    /// system.toml in the same folder.
    #[arg(long)]
    carm: Option<String>,
    /// Joint values, `name=value,...`: degrees for rotations, metres for lengths (a `deg`, `rad`,
    /// `m` or `mm` suffix overrides). Unnamed joints are at home (or as recorded).
    #[arg(long, default_value = "")]
    joints: String,
    /// The protocol: a shipped protocol's name or a protocol file.
    #[arg(long)]
    protocol: Option<String>,
    /// Voxel size, metres: one value, or three (`0.03,0.02,0.02`).
    #[arg(long, default_value = "0.01")]
    voxel: String,
    /// Safety margin, metres.
    #[arg(long, default_value_t = 0.02)]
    margin: f32,
    /// The output JSON.
    #[arg(long)]
    out: PathBuf,
}

/// The file written: the inputs that produced the result, and the result.
#[derive(serde::Serialize)]
struct VtrOut<'a> {
    source: String,
    carm_system: String,
    protocol: String,
    joints: BTreeMap<String, f64>,
    config: &'a VtrConfig,
    result: &'a VtrResult,
}

/// Runs the virtual test run.
pub fn run(args: VtrArgs) -> anyhow::Result<()> {
    let voxel_m = parse_voxel(&args.voxel)?;
    let (cloud, recorded, source) = match (&args.cloud, &args.input) {
        (Some(path), _) => {
            let (cloud, report) = autocbct::cloud::ply::read_ply(path)?;
            let source = format!(
                "{} ({} points{})",
                path.display(),
                cloud.len(),
                if report.non_finite_dropped > 0 {
                    format!(", {} non-finite dropped", report.non_finite_dropped)
                } else {
                    String::new()
                }
            );
            (cloud, None, source)
        }
        (None, Some(path)) => {
            let (cloud, rec) = from_recording(path, args.frame)?;
            (
                cloud,
                Some(rec),
                format!("{} frame {}", path.display(), args.frame),
            )
        }
        (None, None) => {
            bail!("give the room cloud with --cloud room.ply or --input recording.mcap")
        }
    };
    let carm_arg = args
        .carm
        .clone()
        .or_else(|| recorded.as_ref().and_then(|r| r.carm_system.clone()));
    let Some(carm_arg) = carm_arg else {
        bail!(
            "which C-arm? Give --carm (floor, ceiling, a system.toml or a URDF); the input does not name one"
        );
    };
    let carm_path = resolve_carm(&carm_arg)?;
    let suite = Suite::load(&carm_path, &builtin_table_path())?;
    let protocol_arg = args
        .protocol
        .clone()
        .or_else(|| recorded.as_ref().and_then(|r| r.protocol.clone()))
        .unwrap_or_else(|| "head-cbct-200".to_owned());
    let protocol = if protocol_arg.ends_with(".toml") {
        Protocol::load(Path::new(&protocol_arg))?
    } else {
        Protocol::by_name(&protocol::builtin_dir(), &protocol_arg)?
    };
    let mut start = suite.home();
    if let Some(joints) = recorded.as_ref().and_then(|r| r.joints.as_ref()) {
        for (name, v) in joints {
            // Recordings may carry joints of other devices; only ours count.
            suite.set(&mut start, name, *v);
        }
    }
    for (name, v) in parse_joints(&suite, &args.joints)? {
        suite.set(&mut start, &name, v);
    }
    if let Some((name, by)) = suite.limit_violation(&start) {
        bail!("joint '{name}' is {by:+.4} past its limit: the C-arm cannot be there");
    }
    let trajectory = protocol_trajectory(&suite, &start, &protocol);
    let config = VtrConfig {
        voxel_m,
        margin_m: args.margin,
        ..VtrConfig::default()
    };
    let result = autocbct::vtr::run(&cloud, &suite, &trajectory, &config)
        .with_context(|| format!("the virtual test run on {source}"))?;
    let out = VtrOut {
        source,
        carm_system: suite.carm.name.clone(),
        protocol: protocol.name.clone(),
        joints: suite
            .joint_names()
            .into_iter()
            .zip(suite.flatten(&start))
            .collect(),
        config: &config,
        result: &result,
    };
    let json = serde_json::to_string_pretty(&out)?;
    std::fs::write(&args.out, json).with_context(|| format!("writing {}", args.out.display()))?;
    print_summary(&result, &protocol.name);
    println!("wrote {}", args.out.display());
    Ok(())
}

fn print_summary(r: &VtrResult, protocol: &str) {
    for w in &r.warnings {
        println!("warning: {w}");
    }
    match r.first_collision {
        None => println!(
            "{protocol}: clear (minimum clearance {:.0} mm)",
            r.steps
                .iter()
                .map(|s| s.clearance_m)
                .fold(f32::INFINITY, f32::min)
                * 1e3
        ),
        Some((t, angle)) => println!(
            "{protocol}: COLLISION, {}, the first at {t:.2} s{}",
            autocbct::util::count(r.regions.len(), "region"),
            angle.map_or(String::new(), |a| format!(" ({a:.0}°)"))
        ),
    }
    for g in &r.regions {
        println!(
            "  region {}: {} voxels{} at ({:.2}, {:.2}, {:.2}) m, {:.2}–{:.2} s, hit by {}: {}",
            g.id,
            g.voxels,
            match g.pieces() {
                1 => String::new(),
                n => format!(" in {n} pieces"),
            },
            g.centroid_m[0],
            g.centroid_m[1],
            g.centroid_m[2],
            g.time_range_s[0],
            g.time_range_s[1],
            g.links.join(", "),
            g.suggestion
        );
    }
    let t = &r.timings;
    println!(
        "time {:.1} ms (crop and subtract {:.1}, voxelize {:.1}, sweep {:.1}, regions {:.1})",
        t.total_ms, t.crop_subtract_ms, t.voxelize_ms, t.sweep_ms, t.regions_ms
    );
}

/// What a recording says about the suite.
struct Recorded {
    carm_system: Option<String>,
    protocol: Option<String>,
    joints: Option<BTreeMap<String, f64>>,
}

fn from_recording(path: &Path, frame: usize) -> anyhow::Result<(PointCloud, Recorded)> {
    let rec = autocbct::sensors::recording::read(path, 20_000_000)?;
    if let Some(e) = &rec.report.error {
        eprintln!(
            "warning: {}: the reading stopped early: {e}",
            path.display()
        );
    }
    let cameras: Vec<_> = rec.cameras.iter().filter_map(|c| c.camera()).collect();
    if cameras.len() != rec.cameras.len() || cameras.is_empty() {
        bail!(
            "{}: {} of {} cameras have no intrinsics or pose in the recording; calibrate them first (autocbct calibrate)",
            path.display(),
            rec.cameras.len() - cameras.len(),
            rec.cameras.len()
        );
    }
    let Some(fs) = rec.framesets.get(frame) else {
        bail!(
            "{}: frame {frame} asked for, the recording has {} complete framesets",
            path.display(),
            rec.framesets.len()
        );
    };
    let mut pairs = Vec::new();
    for v in &fs.views {
        let Some(c) = cameras.iter().find(|c| c.name == v.camera) else {
            bail!(
                "{}: view of camera '{}' has no calibration",
                path.display(),
                v.camera
            );
        };
        pairs.push((v, c));
    }
    let cloud = fuse(&pairs, &FuseOptions::for_collision_checks());
    let sim = rec.metadata.get("autocbct.simulation");
    Ok((
        cloud,
        Recorded {
            carm_system: sim.and_then(|m| m.get("carm_system").cloned()),
            protocol: sim.and_then(|m| m.get("protocol").cloned()),
            joints: fs.joints.clone(),
        },
    ))
}

/// A C-arm argument as a system file.
pub(super) fn resolve_carm(arg: &str) -> anyhow::Result<PathBuf> {
    match arg {
        "floor" => return Ok(BuiltinCArm::Floor.path()),
        "ceiling" => return Ok(BuiltinCArm::Ceiling.path()),
        _ => {}
    }
    let path = PathBuf::from(arg);
    if !path.is_file() {
        bail!("--carm {arg}: no such file (give floor, ceiling, a system.toml or a URDF)");
    }
    if path.extension().is_some_and(|e| e == "urdf") {
        let system = path.with_file_name("system.toml");
        if !system.is_file() {
            bail!(
                "--carm {arg}: a URDF needs its system.toml (home pose, positioning joints) in the same folder; {} is missing (see cad/floor_carm/system.toml)",
                system.display()
            );
        }
        return Ok(system);
    }
    Ok(path)
}

/// `0.01` or `0.03,0.02,0.02`.
fn parse_voxel(s: &str) -> anyhow::Result<[f32; 3]> {
    let v: Vec<f32> = s
        .split(',')
        .map(|p| p.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--voxel {s}: not a number or three numbers"))?;
    let v = match v.as_slice() {
        [a] => [*a; 3],
        [a, b, c] => [*a, *b, *c],
        _ => bail!("--voxel {s}: give one size or three"),
    };
    if v.iter().any(|x| !(0.002..=0.2).contains(x)) {
        bail!("--voxel {s}: sizes are in metres, between 0.002 and 0.2");
    }
    Ok(v)
}

/// `name=value,...` in the joints' display units.
fn parse_joints(suite: &Suite, s: &str) -> anyhow::Result<Vec<(String, f64)>> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let Some((name, value)) = part.split_once('=') else {
            bail!("--joints: '{part}' is not name=value");
        };
        let name = name.trim();
        let Some(joint) = suite.joint(name) else {
            bail!(
                "--joints: no joint '{name}' (the joints are: {})",
                suite.joint_names().join(", ")
            );
        };
        let value = value.trim();
        let (number, scale) = if let Some(v) = value.strip_suffix("deg") {
            (v, std::f64::consts::PI / 180.0)
        } else if let Some(v) = value.strip_suffix("rad") {
            (v, 1.0)
        } else if let Some(v) = value.strip_suffix("mm") {
            (v, 1e-3)
        } else if let Some(v) = value.strip_suffix('m') {
            (v, 1.0)
        } else if joint.is_angular() {
            (value, std::f64::consts::PI / 180.0)
        } else {
            (value, 1.0)
        };
        let v: f64 = number
            .trim()
            .parse()
            .with_context(|| format!("--joints: '{part}': '{number}' is not a number"))?;
        if !v.is_finite() {
            bail!("--joints: '{part}' is not finite");
        }
        out.push((name.to_owned(), v * scale));
    }
    Ok(out)
}
