//! Times the parts of a simulated frame: `cargo run --release --example profile_render`.
use std::time::Instant;
fn main() {
    let s = autocbct::sim::Scenario::by_name_or_path("cluttered").unwrap();
    let sim = autocbct::sim::SimulatedSuite::new(s, 3).unwrap();
    for _ in 0..3 {
        let t = Instant::now();
        let w = sim.world_at(0.5, &sim.initial_state);
        let tw = t.elapsed();
        let t = Instant::now();
        let views: Vec<_> = sim
            .cameras
            .iter()
            .map(|c| autocbct::sim::render::render_view(&w, c, &sim.scenario.sensor, 1))
            .collect();
        let tr = t.elapsed();
        let t = Instant::now();
        let _gt = autocbct::sim::truth::frame_truth(&sim, 0, &sim.initial_state, &views, &w);
        let tt = t.elapsed();
        let t = Instant::now();
        let _ = sim.frame(0, &sim.initial_state);
        println!(
            "world {:?} ({} tris), 3 views sequential {:?}, truth {:?}, frame() {:?}",
            tw,
            w.triangle_count(),
            tr,
            tt,
            t.elapsed()
        );
    }
}
