//! Writes the default marker set (the one the simulated suite places) to a TOML file:
//! `cargo run --example write_markers -- assets/markers/default.toml`.
fn main() -> std::io::Result<()> {
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "assets/markers/default.toml".into());
    autocbct::calib::rig::write_markers(
        std::path::Path::new(&out),
        &autocbct::sim::markers::default_markers(),
    )
}
