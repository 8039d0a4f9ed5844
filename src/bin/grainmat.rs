use grainmat::rve::element::*;
use grainmat::rve::{generate, PackingState, RveScene};
fn main() {
    let mut scene = RveScene::default();
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(400);
    let st: String = std::env::args().nth(2).unwrap_or("dense".into());
    scene.particles.count = n;
    scene.packing.state = match st.as_str() {
        "dense" => PackingState::Dense,
        "medium" => PackingState::Medium,
        _ => PackingState::Loose,
    };
    let t = std::time::Instant::now();
    let (mut a, rep) = generate(&scene, &mut |_, _| {}).unwrap();
    eprintln!(
        "e0={} steps={} pairs={} contacts={} wall={:?} rebuilds={}",
        rep.e0,
        rep.dem_steps,
        a.pair_count(),
        a.contact_count(),
        t.elapsed(),
        a.rebuilds
    );
    let (rows, s) = run_element_test(
        &mut a,
        &ElementTest::Biaxial {
            axial_strain: 0.15,
            confining: 3e5,
        },
        1e-5,
        500,
        &mut |_, _| {},
    )
    .unwrap();
    for r in rows.iter().step_by(3) {
        eprintln!(
            "{:.4} q/p={:.3} ev={:.4} sxx={:.0} e={:.3} Fa={:.3}",
            -r.strain[1],
            r.q / r.p,
            r.eps_v,
            r.stress[0],
            r.void_ratio,
            r.fa
        );
    }
    eprintln!("{:?} rebuilds={}", s, a.rebuilds);
}
