//! Renders one frameset of a scenario and writes the colour and colour-mapped depth images as PNG:
//! `cargo run --example render_views -- cluttered /tmp/out`.

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let name = args.next().unwrap_or_else(|| "cluttered".into());
    let out = std::path::PathBuf::from(args.next().unwrap_or_else(|| "/tmp/views".into()));
    let frame: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(0);
    std::fs::create_dir_all(&out)?;
    let scenario = autocbct::sim::Scenario::by_name_or_path(&name)?;
    let seed = scenario.seed;
    let sim = autocbct::sim::SimulatedSuite::new(scenario, seed)?;
    let t = std::time::Instant::now();
    let (fs, _) = sim.frame(frame, &sim.initial_state);
    eprintln!("rendered {} views in {:?}", fs.views.len(), t.elapsed());
    for v in &fs.views {
        image::save_buffer(
            out.join(format!("{}-rgb.png", v.camera)),
            &v.rgb.data,
            v.rgb.width,
            v.rgb.height,
            image::ColorType::Rgb8,
        )?;
        let depth = autocbct::sensors::colormap::depth_to_rgb(&v.depth, 500, 5000);
        image::save_buffer(
            out.join(format!("{}-depth.png", v.camera)),
            &depth,
            v.depth.width,
            v.depth.height,
            image::ColorType::Rgb8,
        )?;
    }
    Ok(())
}
