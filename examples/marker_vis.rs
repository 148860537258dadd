fn main() {
    let s = autocbct::sim::Scenario::by_name_or_path("lab-head").unwrap();
    let sim = autocbct::sim::SimulatedSuite::new(s, 21).unwrap();
    let (_, gt) = sim.frame(0, &sim.initial_state);
    for v in &gt.views {
        let ids: Vec<u32> = v
            .markers
            .iter()
            .filter(|m| m.visible)
            .map(|m| m.id)
            .collect();
        println!("{}: {:?}", v.camera, ids);
    }
}
