//! Loss of ellipticity of a dense RVE along the drained biaxial path (what
//! `examples/bifurcation.rs` studies at 2000 discs): the measured incremental stiffness admits a
//! shear band well before the peak of q/p, at an inclination of about 50° from the minor
//! principal stress direction, while the Eq. 9 estimate (contact springs) stays elliptic.

use grainmat::material::probe::{central_difference_tangent, drained_step};
use grainmat::material::{model_from_text, TangentKind};
use grainmat::rve::{band_mode, critical_band};

#[test]
fn dense_rve_loses_ellipticity_before_its_peak_and_eq9_does_not() {
    let scene = "[law]\nkind = \"dem_rve\"\n[law.rve.particles]\ncount = 400\n[law.rve.packing]\nseed = 1\nstate = \"dense\"\n";
    let model = model_from_text(scene).unwrap();
    let mut p = model.init_point(0).unwrap();
    let s0 = p.stress();
    let p0 = -0.5 * (s0[0] + s0[1]);
    let step = 2.5e-4;
    let mut de = [0.3 * step, -step, 0.0];
    let mut axial = 0.0;
    let mut det0 = None;
    let mut lost_at = None;
    let mut q_over_p = Vec::new();
    while axial < 0.012 {
        let d = central_difference_tangent(p.as_mut(), &de, 1e-4).unwrap();
        let d9 = p.update_with(&de, TangentKind::Elastic).unwrap().tangent;
        let c = critical_band(&d, 0.5);
        let c9 = critical_band(&d9, 0.5);
        let first = *det0.get_or_insert(c.min_det);
        assert!(first > 0.0, "the isotropic packing is elliptic");
        assert!(c9.min_det > 0.0, "Eq. 9 lost ellipticity at {axial}");
        if lost_at.is_none() && c.min_det <= 0.0 {
            lost_at = Some((axial, c.inclination_deg));
            // The band mode at finite amplitude: the linearized response releases energy along
            // it (g·A g < 0), the RVE itself resists small band modes of either sign (positive
            // second-order work η g·Δt): its response is incrementally non-linear.
            let m = band_mode(&d, 0.25);
            let lin = m.jump[0] * m.traction[0] + m.jump[1] * m.traction[1];
            assert!(lin < 0.0, "linearized work along the band mode {lin}");
            let s_ref = p.update(&de).unwrap().stress;
            for f in [-1.0, -0.25, 0.25] {
                let eta = f * step;
                let t: Vec<f64> = (0..3).map(|i| de[i] + eta * m.strain[i]).collect();
                let s = p.update(&[t[0], t[1], t[2]]).unwrap().stress;
                let ds = [s[0] - s_ref[0], s[1] - s_ref[1], s[2] - s_ref[2]];
                let (n, g) = (m.normal, m.jump);
                let tr = [ds[0] * n[0] + ds[2] * n[1], ds[2] * n[0] + ds[1] * n[1]];
                let work = eta * (g[0] * tr[0] + g[1] * tr[1]);
                assert!(work > 0.0, "band mode {f} steps: work {work} Pa");
            }
        }
        let r = drained_step(p.as_mut(), &mut de, -p0, 4).unwrap();
        p.commit();
        axial += step;
        let (pp, q) = (
            -0.5 * (r.stress[0] + r.stress[1]),
            0.5 * (r.stress[0] - r.stress[1]).abs(),
        );
        q_over_p.push(q / pp);
        // Drained: the confinement is held.
        assert!((r.stress[0] + p0).abs() < 0.05 * p0, "σxx {}", r.stress[0]);
    }
    let (at, inclination) = lost_at.expect("the RVE response stays elliptic to 1.2 %");
    assert!((0.002..0.012).contains(&at), "loss of ellipticity at {at}");
    assert!(
        (40.0..65.0).contains(&inclination),
        "band at {inclination}°"
    );
    // Before the peak: q/p is still clearly rising after the loss of ellipticity.
    let k = (at / step) as usize;
    let later = q_over_p[q_over_p.len() - 4..].iter().sum::<f64>() / 4.0;
    assert!(
        later > q_over_p[k.min(q_over_p.len() - 1)] + 0.02,
        "q/p {q_over_p:?}"
    );
}
