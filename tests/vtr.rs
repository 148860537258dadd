//! The virtual test run against the simulator's exact collision truth.

use autocbct::carm::plan::apply_protocol_start;
use autocbct::cloud::PointCloud;
use autocbct::cloud::fuse::{FuseOptions, fuse};
use autocbct::sim::scenario::EquipmentKind;
use autocbct::sim::truth::collisions;
use autocbct::sim::world::ObjectKind;
use autocbct::sim::{Scenario, SimulatedSuite};
use autocbct::util::rng::Rng;
use autocbct::vtr::{Verdict, VtrConfig, VtrError, protocol_trajectory, run};
use glam::Vec3;

struct Case {
    sim: SimulatedSuite,
    start: autocbct::carm::SuiteState,
    cloud: PointCloud,
}

fn setup(mut scenario: Scenario, seed: u64) -> (SimulatedSuite, autocbct::carm::SuiteState) {
    scenario.staff.clear();
    let sim = SimulatedSuite::new(scenario, seed).unwrap();
    let mut start = sim.initial_state.clone();
    apply_protocol_start(&sim.suite, &mut start, &sim.protocol).unwrap();
    (sim, start)
}

fn case(scenario: Scenario, seed: u64) -> Case {
    let (sim, start) = setup(scenario, seed);
    render(sim, start)
}

fn render(sim: SimulatedSuite, start: autocbct::carm::SuiteState) -> Case {
    let (fs, _) = sim.frame(0, &start);
    let pairs: Vec<_> = fs.views.iter().zip(&sim.cameras).collect();
    let cloud = fuse(
        &pairs,
        &FuseOptions {
            voxel_m: 0.004,
            ..Default::default()
        },
    );
    Case { sim, start, cloud }
}

/// Moves a piece of equipment to a random place around the C-arm.
fn place_randomly(e: &mut autocbct::sim::scenario::EquipmentSpec, rng: &mut Rng) {
    let a = rng.range(0.0, std::f64::consts::TAU);
    let r = rng.range(0.55, 1.5);
    let (x, y) = (r * a.cos(), 0.3 + r * a.sin() * 0.8);
    // Keep clear of the table itself.
    e.position_m = [
        if x.abs() < 0.45 {
            0.45 * x.signum() + x * 0.5
        } else {
            x
        },
        y,
    ];
    e.jitter_m = 0.0;
}

/// The cluttered scenario with its equipment moved to random places around the C-arm, each
/// piece re-drawn until it is clear of the C-arm where it stands (no real room starts with the
/// C-arm inside a cart).
fn random_cluttered(seed: u64, margin_m: f64) -> (SimulatedSuite, autocbct::carm::SuiteState) {
    let mut s = Scenario::by_name_or_path("cluttered").unwrap();
    let mut rng = Rng::new(seed * 7919 + 1);
    for e in &mut s.equipment {
        if e.kind != EquipmentKind::MonitorBoom {
            place_randomly(e, &mut rng);
        }
    }
    for _ in 0..50 {
        let (sim, start) = setup(s.clone(), seed);
        let at_start = collisions(&sim, &start, &sim.protocol, margin_m + 0.03);
        let touching: Vec<usize> = at_start
            .obstacles
            .iter()
            .filter(|o| o.first_hit_s == Some(0.0))
            .filter_map(|o| match o.kind {
                ObjectKind::Equipment(i) => Some(i),
                _ => None,
            })
            .collect();
        if touching.is_empty() {
            return (sim, start);
        }
        for i in touching {
            place_randomly(&mut s.equipment[i], &mut rng);
        }
    }
    panic!("seed {seed}: no placement clear of the C-arm in 50 draws");
}

fn world_meshes(c: &Case) -> Vec<(String, parry3d::shape::TriMesh, Vec3, Vec3)> {
    c.sim
        .world_at(0.0, &c.start)
        .objects
        .into_iter()
        .filter(|o| o.kind.is_obstacle())
        .filter_map(|o| {
            let (lo, hi) = o.mesh.bounds()?;
            let name = match o.kind {
                autocbct::sim::world::ObjectKind::Equipment(i) => format!("{} {i}", o.name),
                _ => o.name.clone(),
            };
            Some((
                name,
                parry3d::shape::TriMesh::new(o.mesh.positions.clone(), o.mesh.triangles.clone())
                    .ok()?,
                lo,
                hi,
            ))
        })
        .collect()
}

/// One random cluttered scenario's recall and precision.
struct SeedScore {
    /// Obstacles that truly come within the margin.
    truly_hit: usize,
    /// Of those, the ones a region touches.
    found: usize,
    /// The regions the test run reported.
    regions: usize,
    /// Of those, the ones on a real obstacle near the true swept volume.
    precise: usize,
    /// The table row.
    row: String,
}

fn score_cluttered_seed(seed: u64, cfg: &VtrConfig) -> SeedScore {
    let voxel = cfg.voxel_m[0];
    let (sim, start) = random_cluttered(seed, f64::from(cfg.margin_m));
    let c = render(sim, start);
    let traj = protocol_trajectory(&c.sim.suite, &c.start, &c.sim.protocol);
    let r = run(&c.cloud, &c.sim.suite, &traj, cfg).unwrap();
    let truth = collisions(&c.sim, &c.start, &c.sim.protocol, f64::from(cfg.margin_m));
    let meshes = world_meshes(&c);
    // Recall: every obstacle that truly comes within the margin is touched by a region.
    let mut scenario_found = 0;
    let hits: Vec<_> = truth.obstacles.iter().filter(|o| o.hit).collect();
    for o in &hits {
        let near = meshes
            .iter()
            .filter(|(n, ..)| *n == o.name)
            .any(|(_, m, _, _)| {
                r.regions.iter().any(|g| {
                    use parry3d::query::PointQuery as _;
                    let pts = [
                        Vec3::from(g.centroid_m),
                        Vec3::from(g.min_m),
                        Vec3::from(g.max_m),
                    ];
                    r.hit_voxels
                        .iter()
                        .filter(|(p, _)| {
                            let p = Vec3::from(*p);
                            p.cmpge(pts[1] - Vec3::splat(0.001)).all()
                                && p.cmple(pts[2] + Vec3::splat(0.001)).all()
                        })
                        .any(|(p, _)| {
                            m.distance_to_local_point(Vec3::from(*p), true)
                                <= voxel * 2.0 + cfg.margin_m
                        })
                })
            });
        scenario_found += usize::from(near);
        if !near {
            use parry3d::query::PointQuery as _;
            let seen = meshes
                .iter()
                .filter(|(n, ..)| *n == o.name)
                .map(|(_, m, _, _)| {
                    c.cloud
                        .positions_m
                        .iter()
                        .filter(|p| m.distance_to_local_point(Vec3::from(**p), true) < 0.02)
                        .count()
                })
                .sum::<usize>();
            println!(
                "seed {seed}: missed {} (truth min distance {:?}, links {:?}, {seen} cloud points on it)",
                o.name, o.min_distance_m, o.links
            );
        }
    }
    // Precision: every region lies on a real obstacle and near the true swept volume.
    let mut scenario_precise = 0;
    for g in &r.regions {
        use parry3d::query::PointQuery as _;
        let on_obstacle = r
            .hit_voxels
            .iter()
            .filter(|(p, _)| {
                Vec3::from(*p).cmpge(Vec3::from(g.min_m) - 0.001).all()
                    && Vec3::from(*p).cmple(Vec3::from(g.max_m) + 0.001).all()
            })
            .any(|(p, _)| {
                meshes.iter().any(|(_, m, _, _)| {
                    m.distance_to_local_point(Vec3::from(*p), true) <= voxel + cfg.margin_m
                })
            });
        let near_sweep = g.exact_distance_m <= voxel + cfg.margin_m;
        if !(on_obstacle && near_sweep) {
            println!(
                "seed {seed}: region {g:?} (on an obstacle: {on_obstacle}, near the sweep: {near_sweep})"
            );
        }
        scenario_precise += usize::from(on_obstacle && near_sweep);
    }
    let row = format!(
        "| {seed} | {} | {} | {} | {} | {:?} | {:.0} |",
        hits.iter()
            .map(|o| o.name.as_str())
            .collect::<Vec<_>>()
            .join(", "),
        scenario_found,
        r.regions.len(),
        scenario_precise,
        r.verdict,
        r.timings.total_ms
    );
    SeedScore {
        truly_hit: hits.len(),
        found: scenario_found,
        regions: r.regions.len(),
        precise: scenario_precise,
        row,
    }
}

#[test]
fn twenty_random_cluttered_scenarios_recall_and_precision() {
    let cfg = VtrConfig::default();
    let n_seeds: u64 = std::env::var("VTR_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    // The seeds are independent: both cores take them.
    use rayon::prelude::*;
    let per_seed: Vec<SeedScore> = (0..n_seeds)
        .into_par_iter()
        .map(|seed| score_cluttered_seed(seed, &cfg))
        .collect();
    let total = |field: fn(&SeedScore) -> usize| per_seed.iter().map(field).sum::<usize>();
    let (true_hits, found) = (total(|s| s.truly_hit), total(|s| s.found));
    let (regions, precise) = (total(|s| s.regions), total(|s| s.precise));
    println!(
        "| seed | truly hit | found | regions | regions on a real obstacle near the sweep | verdict | time (ms, debug) |"
    );
    println!("|---|---|---|---|---|---|---|");
    for s in &per_seed {
        println!("{}", s.row);
    }
    println!("recall {found}/{true_hits}, precision {precise}/{regions}");
    assert!(
        true_hits >= 10,
        "the random scenarios must produce collisions ({true_hits})"
    );
    assert_eq!(found, true_hits, "recall");
    assert_eq!(precise, regions, "precision");
}

/// An arm on an arm board in the head spin's sweep, and an IV pole the C's arc meets during the
/// spin, are found where they are.
#[test]
fn an_arm_on_an_arm_board_and_an_iv_pole_in_the_sweep_are_flagged() {
    // The arm on a board reaching out under the C, and an IV pole in the C's way.
    let mut s = Scenario::by_name_or_path("lab-radial").unwrap();
    s.carm.protocol = "head-cbct-200".into();
    s.carm.positioned_on = Some("chest".into());
    let c = case(s, 2);
    let traj = protocol_trajectory(&c.sim.suite, &c.start, &c.sim.protocol);
    let r = run(&c.cloud, &c.sim.suite, &traj, &VtrConfig::default()).unwrap();
    let truth = collisions(&c.sim, &c.start, &c.sim.protocol, 0.02);
    let truly: Vec<&str> = truth
        .obstacles
        .iter()
        .filter(|o| o.hit)
        .map(|o| o.name.as_str())
        .collect();
    println!(
        "arm boards: truth {truly:?}, regions {:?}",
        r.regions
            .iter()
            .map(|g| (g.centroid_m, g.links.clone()))
            .collect::<Vec<_>>()
    );
    assert!(
        truly.iter().any(|n| *n == "patient" || *n == "arm board"),
        "the scenario must put the arm in the sweep: {truly:?}"
    );
    assert_eq!(r.verdict, Verdict::Collision);
    let mut s = Scenario::by_name_or_path("cluttered").unwrap();
    s.equipment.retain(|e| e.kind == EquipmentKind::IvPole);
    // Where the scenario puts it, without its jitter: clear of the C-arm at the start (at
    // (-0.6, 0.3) it stood through the detector, and the C-arm "found" it by starting in it),
    // and in the sweep later.
    s.equipment[0].position_m = [-0.70, 0.0];
    s.equipment[0].jitter_m = 0.0;
    let c = case(s, 1);
    let truth = collisions(&c.sim, &c.start, &c.sim.protocol, 0.02);
    assert!(
        truth
            .obstacles
            .iter()
            .any(|o| o.name.starts_with("IV pole") && o.hit && o.first_hit_s > Some(0.0)),
        "the truth must have the spin meet the pole after the start: {:?}",
        truth.obstacles
    );
    let traj = protocol_trajectory(&c.sim.suite, &c.start, &c.sim.protocol);
    let r = run(&c.cloud, &c.sim.suite, &traj, &VtrConfig::default()).unwrap();
    assert_eq!(r.verdict, Verdict::Collision);
    assert!(
        r.regions
            .iter()
            .any(|g| (g.centroid_m[0] + 0.70).abs() < 0.08
                && g.centroid_m[1].abs() < 0.08
                && g.time_range_s[0] > 0.0),
        "{:?}",
        r.regions
    );
    // One region for each stretch of the spin in which the pole (with its bag) is met, however
    // many holes its thin cloud has: before the pieces were joined, 6-9 regions stood one above
    // another on it.
    let pole = truth
        .obstacles
        .iter()
        .find(|o| o.name.starts_with("IV pole"))
        .expect("the pole's truth");
    let on_pole: Vec<_> = r
        .regions
        .iter()
        .filter(|g| (g.centroid_m[0] + 0.70).abs() < 0.15 && g.centroid_m[1].abs() < 0.15)
        .map(|g| (g.time_range_s, g.pieces()))
        .collect();
    println!(
        "IV pole: the truth meets it during {:?} s; regions on it (times, pieces): {on_pole:?}",
        pole.hit_spans_s
    );
    assert!(
        !on_pole.is_empty() && on_pole.len() <= pole.hit_spans_s.len(),
        "regions on the pole {on_pole:?}, the truth's stretches {:?}",
        pole.hit_spans_s
    );
    // Each of them over one of the truth's stretches, first met when the truth first meets the
    // pole there and left when the truth leaves it: on the safe side (not later, not earlier),
    // and by less than 0.1 s (the sweep's own steps, when the pieces' voxels were within its
    // 4.4 cm reach, began 0.11-0.15 s before and ended 0.08-0.16 s after).
    for (t, _) in &on_pole {
        let span = pole
            .hit_spans_s
            .iter()
            .find(|span| t[0] <= span[1] && span[0] <= t[1]);
        let Some(span) = span else {
            panic!(
                "a region on the pole at {t:?} s, the truth's stretches {:?}",
                pole.hit_spans_s
            );
        };
        let lead_s = span[0] - t[0];
        assert!(
            (0.0..0.1).contains(&lead_s),
            "the region on the pole is first met {lead_s:.3} s before the truth meets it ({t:?} against {span:?})"
        );
        let lag_s = t[1] - span[1];
        assert!(
            (0.0..0.1).contains(&lag_s),
            "the region on the pole is last met {lag_s:.3} s after the truth leaves it ({t:?} against {span:?})"
        );
    }
}

#[test]
fn bad_clouds_are_caught() {
    let c = case(Scenario::by_name_or_path("lab-head").unwrap(), 1);
    let traj = protocol_trajectory(&c.sim.suite, &c.start, &c.sim.protocol);
    let cfg = VtrConfig::default();
    assert_eq!(
        run(&PointCloud::default(), &c.sim.suite, &traj, &cfg).unwrap_err(),
        VtrError::EmptyCloud
    );
    let nan = PointCloud {
        positions_m: vec![[f32::NAN; 3]; 1000],
        colors: vec![],
    };
    assert!(matches!(
        run(&nan, &c.sim.suite, &traj, &cfg).unwrap_err(),
        VtrError::NonFinite { .. }
    ));
    let mm = PointCloud {
        positions_m: c
            .cloud
            .positions_m
            .iter()
            .map(|p| [p[0] * 1000.0, p[1] * 1000.0, p[2] * 1000.0])
            .collect(),
        colors: vec![],
    };
    let err = run(&mm, &c.sim.suite, &traj, &cfg).unwrap_err().to_string();
    assert!(err.contains("millimetres"), "{err}");
    // A cloud with nothing near the C-arm (a shifted, miscalibrated cloud).
    let far = PointCloud {
        positions_m: c
            .cloud
            .positions_m
            .iter()
            .map(|p| [p[0] + 6.0, p[1] - 6.0, p[2]])
            .collect(),
        colors: vec![],
    };
    let r = run(&far, &c.sim.suite, &traj, &cfg).unwrap();
    assert!(
        r.warnings
            .iter()
            .any(|w| w.contains("subtraction found no points")),
        "{:?}",
        r.warnings
    );
}

#[test]
fn the_fast_run_finds_every_voxel_the_naive_parry_run_finds() {
    // The same criterion as the naive run: voxel centres within the margin plus half a diagonal
    // (the default confirms on the measured points, which drops some of these regions).
    let cfg = VtrConfig {
        voxel_m: [0.02; 3],
        confirm_on_points: false,
        ..VtrConfig::default()
    };
    let (sim, start) = random_cluttered(4, f64::from(cfg.margin_m));
    let c = render(sim, start);
    let traj = protocol_trajectory(&c.sim.suite, &c.start, &c.sim.protocol);
    let fast = run(&c.cloud, &c.sim.suite, &traj, &cfg).unwrap();
    let naive = autocbct::vtr::baseline::naive(&c.cloud, &c.sim.suite, &traj, &cfg);
    let voxel = Vec3::from(cfg.voxel_m);
    let fast_cells: std::collections::HashSet<glam::IVec3> = fast
        .hit_voxels
        .iter()
        .map(|(p, _)| (Vec3::from(*p) / voxel).floor().as_ivec3())
        .collect();
    let missed: Vec<_> = naive.hit_cells.difference(&fast_cells).collect();
    println!(
        "naive parry run: {} hit voxels of {} obstacle voxels; fast run: {} hit voxels of {}; the fast run misses {}",
        naive.hit_cells.len(),
        naive.obstacle_voxels,
        fast_cells.len(),
        fast.obstacle_voxels,
        missed.len()
    );
    assert!(naive.hit_cells.len() > 20, "the scenario must collide");
    assert!(missed.is_empty(), "missed {missed:?}");
}
