//! Why the collision hook refuses a move: the regions it finds on the way from the scenario's
//! start to a true target (kind, place, how near the exact check found the C-arm's mesh), set
//! beside the truth of the same way (each obstacle's smallest distance to the C-arm, leg by
//! leg, with the staff where they stood at the frame). A tool for the evaluation's "refused
//! while clear" moves. `OFFSET=dx,dy,dz` (metres) moves the target off the truth, as an
//! estimate would be; `FRAME=k` takes the room cloud of frame k (the evaluation's is 21).
//! `cargo run --release --example move_refusal -- cluttered 1027 radial_artery_right wrist-dsa`.

use std::sync::Arc;

use anyhow::Context as _;
use autocbct::carm::plan::PlanOptions;
use autocbct::carm::protocol::{self, Protocol};
use autocbct::cloud::fuse::{FuseOptions, fuse};
use autocbct::sim::truth::ObstacleTruth;
use autocbct::sim::{Scenario, SimulatedSuite};
use autocbct::vtr::VtrConfig;
use autocbct::vtr::approach::{self, describe_way};
use autocbct::vtr::clearance::TableClearance;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [name, seed, roi, proto] = args.as_slice() else {
        anyhow::bail!("usage: move_refusal SCENARIO SEED ROI_KEY PROTOCOL");
    };
    let sim = SimulatedSuite::new(Scenario::by_name_or_path(name)?, seed.parse()?)?;
    let proto = Protocol::by_name(&protocol::builtin_dir(), proto)?;
    let start = sim.initial_state.clone();
    let frame: u64 = match std::env::var("FRAME") {
        Ok(v) => v.trim().parse().context("FRAME: a frame index")?,
        Err(_) => 0,
    };
    let (fs, truth) = sim.frame(frame, &start);
    let target = truth
        .rois
        .get(roi.as_str())
        .with_context(|| format!("no ROI {roi}"))?;
    let offset: Vec<f64> = match std::env::var("OFFSET") {
        Ok(v) => v
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .context("OFFSET: dx,dy,dz in metres")?,
        Err(_) => vec![0.0; 3],
    };
    anyhow::ensure!(offset.len() == 3, "OFFSET: dx,dy,dz in metres");
    let target = [
        target[0] + offset[0],
        target[1] + offset[1],
        target[2] + offset[2],
    ];
    let pairs: Vec<_> = fs.views.iter().zip(&sim.cameras).collect();
    let cloud = Arc::new(fuse(&pairs, &FuseOptions::for_collision_checks()));
    let clearance = TableClearance::new(&sim.suite);
    let way = approach::plan_clear(
        &sim.suite,
        &clearance,
        &start,
        nalgebra::Point3::new(target[0], target[1], target[2]),
        &proto,
        &PlanOptions::default(),
    )?;
    println!("the way: {}", describe_way(&way));
    let config = VtrConfig::default();
    let seen = autocbct::vtr::hook::check_path(&cloud, &sim.suite, &way.route, &config)?;
    println!("hook: {:?}, {} regions", seen.verdict, seen.regions.len());
    for g in &seen.regions {
        println!(
            "  region {}: {:?}, centroid {:?}, {} cells, exact {:.3} m, confirmed {}, t {:?}, links {:?}",
            g.id,
            g.what,
            g.centroid_m,
            g.voxels,
            g.exact_distance_m,
            g.confirmed,
            g.time_range_s,
            g.links
        );
    }
    // What the cloud has near each region's centre, and which true objects' boxes hold it.
    for g in &seen.regions {
        let c = glam::Vec3::from(g.centroid_m);
        let near: Vec<glam::Vec3> = cloud
            .positions_m
            .iter()
            .map(|p| glam::Vec3::from(*p))
            .filter(|p| p.distance(c) < 0.06)
            .collect();
        let mean = near.iter().copied().sum::<glam::Vec3>() / near.len().max(1) as f32;
        println!(
            "  region {}: {} cloud points as seen within 6 cm of its centre, mean {mean:?}",
            g.id,
            near.len()
        );
        print_boxes("", &near, &truth.obstacles);
    }
    // Where the points near each region came from, with the table carried along the way.
    let last = way.route.last().context("the way has no waypoints")?;
    for k in 0..=10 {
        let f = f64::from(k) / 10.0;
        let mut at = last.clone();
        for (t, (a, b)) in at.table.iter_mut().zip(start.table.iter().zip(&last.table)) {
            *t = a + f * (b - a);
        }
        let ridden = autocbct::vtr::hook::ride_with_table(
            &cloud,
            &sim.suite,
            &start,
            &at,
            config.subtract_margin_m,
        );
        for g in &seen.regions {
            let c = glam::Vec3::from(g.centroid_m);
            let n = cloud.positions_m.len();
            // Moved in place (the first `n`) from where they were seen; copies are added after.
            let from: Vec<glam::Vec3> = ridden.positions_m[..n]
                .iter()
                .zip(&cloud.positions_m)
                .filter(|(p, _)| glam::Vec3::from(**p).distance(c) < 0.1)
                .map(|(_, seen)| glam::Vec3::from(*seen))
                .collect();
            let added = ridden
                .positions_m
                .iter()
                .skip(n)
                .filter(|p| glam::Vec3::from(**p).distance(c) < 0.1)
                .count();
            let mean = from.iter().copied().sum::<glam::Vec3>() / from.len().max(1) as f32;
            print_boxes("seen: ", &from, &truth.obstacles);
            if let (Some(lo), Some(hi)) = (
                from.iter().copied().reduce(|a, b| a.min(b)),
                from.iter().copied().reduce(|a, b| a.max(b)),
            ) {
                println!("    seen between {lo:?} and {hi:?}");
            }
            println!(
                "  region {} with the table {f:.1} of its way: {} carried points within 10 cm, seen at {mean:?}, and {added} carried copies",
                g.id,
                from.len()
            );
        }
    }
    for (k, w) in way.route.windows(2).enumerate() {
        let path = autocbct::sim::truth::path_states(&w[0], &w[1]);
        let t = autocbct::sim::truth::collisions_along_with_staff(
            &sim,
            &path,
            f64::from(config.margin_m),
            sim.time_of(frame),
        );
        for o in t.obstacles.iter().filter(|o| o.min_distance_m.is_some()) {
            println!(
                "  truth leg {k}: {} at {:.3} m (hit {}), links {:?}",
                o.name,
                o.min_distance_m.unwrap_or(f64::NAN),
                o.hit,
                o.links
            );
        }
    }
    Ok(())
}

/// How many of `points` lie in each true obstacle's box (grown by 2 cm), for those that hold any.
fn print_boxes(lead: &str, points: &[glam::Vec3], obstacles: &[ObstacleTruth]) {
    for o in obstacles {
        let inside = points
            .iter()
            .filter(|p| {
                (0..3).all(|i| {
                    let v = f64::from(p[i]);
                    v >= o.min_m[i] - 0.02 && v <= o.max_m[i] + 0.02
                })
            })
            .count();
        if inside > 0 {
            println!(
                "    {lead}{inside} in the box of {} ({:?} to {:?})",
                o.name, o.min_m, o.max_m
            );
        }
    }
}
