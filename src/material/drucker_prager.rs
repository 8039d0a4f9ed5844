//! Plane-strain Drucker–Prager elastoplasticity with linear isotropic cohesion hardening,
//! exact (closed-form) return mapping to the cone or its apex, and the consistent
//! (algorithmic) tangent. A closed-form law for verifying hosts' Newton loops: with
//! `tangent = "consistent"` the global Newton iteration converges quadratically.
//!
//! Yield function (3D invariants of the plane-strain stress state, `σzz` tracked):
//!
//! `Φ(σ, ᾱ) = √J2(s) + η p − ξ c(ᾱ)`, `p = tr σ / 3` (**tension positive** inside this module),
//! `c(ᾱ) = c0 + H ᾱ`, flow potential `√J2 + η̄ p`.
//!
//! `η, ξ` (and `η̄` from the dilation angle) match Mohr–Coulomb in plane strain:
//! `η = 3 tan φ / √(9 + 12 tan² φ)`, `ξ = 3 / √(9 + 12 tan² φ)`.
//!
//! Conventions as everywhere: SI units, tension positive, Voigt (xx, yy, xy) with engineering
//! shear, tangent `D[i][j] = ∂σ_i/∂ε_j`. The reported state variable `p` is compression positive
//! (2D mean stress, as in [`crate::math::mean_stress`]).

use super::{check_increment, MaterialPoint, Model, Response, TangentKind};
use crate::error::{ErrorKind, GmError, GmResult};
use crate::math::{Voigt, Voigt33};
use serde::{Deserialize, Serialize};

/// Parameters (`kind = "drucker_prager"`).
///
/// ```toml
/// [law]
/// kind = "drucker_prager"
/// young = 1e8            # Pa
/// poisson = 0.3
/// friction_angle = 30.0  # degrees, [0, 90)
/// dilation_angle = 30.0  # degrees, (0, friction_angle]; default = friction_angle (associative)
/// cohesion = 1e4         # Pa, >= 0
/// hardening = 0.0        # Pa per unit accumulated plastic strain, >= 0
/// initial_stress = [-1e5, -1e5, 0.0]   # Pa, tension positive, must be inside the cone
/// ```
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DruckerPragerParams {
    /// Young's modulus (Pa), > 0.
    pub young: f64,
    /// Poisson's ratio, in (-1, 0.5).
    pub poisson: f64,
    /// Friction angle φ (degrees), in [0, 90).
    pub friction_angle: f64,
    /// Dilation angle ψ (degrees), in (0, φ] when φ > 0, 0 when φ = 0; default φ.
    #[serde(default)]
    pub dilation_angle: Option<f64>,
    /// Cohesion `c0` (Pa), >= 0 (> 0 when φ = 0).
    pub cohesion: f64,
    /// Linear hardening modulus `H` of the cohesion (Pa), >= 0.
    #[serde(default)]
    pub hardening: f64,
    /// Initial in-plane stress (Pa, tension positive, Voigt xx, yy, xy).
    #[serde(default)]
    pub initial_stress: Voigt,
    /// Initial out-of-plane stress `σzz` (Pa); default `ν (σxx + σyy)`.
    #[serde(default)]
    pub initial_stress_zz: Option<f64>,
}

/// Derived material constants.
#[derive(Clone, Copy, Debug)]
struct Consts {
    bulk: f64,
    shear: f64,
    eta: f64,
    xi: f64,
    eta_bar: f64,
    c0: f64,
    h: f64,
}

fn mc_match(angle_deg: f64) -> (f64, f64) {
    let t = angle_deg.to_radians().tan();
    let den = (9.0 + 12.0 * t * t).sqrt();
    (3.0 * t / den, 3.0 / den)
}

/// Plane-strain stress state: `[xx, yy, zz, xy]` (Pa, tension positive).
type Stress4 = [f64; 4];

fn mean(s: &Stress4) -> f64 {
    (s[0] + s[1] + s[2]) / 3.0
}

fn deviator(s: &Stress4) -> Stress4 {
    let p = mean(s);
    [s[0] - p, s[1] - p, s[2] - p, s[3]]
}

/// `√J2` of a deviator `[xx, yy, zz, xy]`.
fn sqrt_j2(d: &Stress4) -> f64 {
    (0.5 * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2] + 2.0 * d[3] * d[3])).sqrt()
}

impl Consts {
    fn yield_value(&self, s: &Stress4, alpha: f64) -> f64 {
        sqrt_j2(&deviator(s)) + self.eta * mean(s) - self.xi * (self.c0 + self.h * alpha)
    }

    /// Elastic stress increment for a plane-strain strain increment (engineering shear).
    fn elastic_increment(&self, de: &Voigt) -> Stress4 {
        let lambda = self.bulk - 2.0 * self.shear / 3.0;
        let tr = de[0] + de[1];
        [
            lambda * tr + 2.0 * self.shear * de[0],
            lambda * tr + 2.0 * self.shear * de[1],
            lambda * tr,
            self.shear * de[2],
        ]
    }

    fn elastic_matrix(&self) -> Voigt33 {
        let lambda = self.bulk - 2.0 * self.shear / 3.0;
        let g2 = 2.0 * self.shear;
        [
            [lambda + g2, lambda, 0.0],
            [lambda, lambda + g2, 0.0],
            [0.0, 0.0, self.shear],
        ]
    }
}

/// Result of the return mapping from a trial stress.
struct Returned {
    stress: Stress4,
    alpha: f64,
    plastic: bool,
    consistent: Voigt33,
}

/// Exact return mapping of the trial stress `tr` with committed hardening variable `alpha_n`.
fn return_map(k: &Consts, tr: &Stress4, alpha_n: f64) -> Returned {
    let phi = k.yield_value(tr, alpha_n);
    // Tolerance relative to the stress level, so round-off on the surface is not plasticity.
    let scale = k.xi * (k.c0 + k.h * alpha_n) + sqrt_j2(&deviator(tr)) + k.eta * mean(tr).abs();
    if phi <= 1e-12 * scale.max(f64::MIN_POSITIVE) {
        return Returned {
            stress: *tr,
            alpha: alpha_n,
            plastic: false,
            consistent: k.elastic_matrix(),
        };
    }
    let (kb, g) = (k.bulk, k.shear);
    let s_tr = deviator(tr);
    let p_tr = mean(tr);
    let j_tr = sqrt_j2(&s_tr);
    let a = 1.0 / (g + kb * k.eta * k.eta_bar + k.xi * k.xi * k.h);
    let dgamma = phi * a;
    if j_tr - g * dgamma >= 0.0 && j_tr > 0.0 {
        // Return to the smooth part of the cone.
        let r = g * dgamma / j_tr;
        let p = p_tr - kb * k.eta_bar * dgamma;
        let stress = [
            (1.0 - r) * s_tr[0] + p,
            (1.0 - r) * s_tr[1] + p,
            (1.0 - r) * s_tr[2] + p,
            (1.0 - r) * s_tr[3],
        ];
        // Unit flow direction n = s_tr / ‖s_tr‖ (Frobenius norm ‖s‖ = √2 √J2).
        let norm = std::f64::consts::SQRT_2 * j_tr;
        let n = [
            s_tr[0] / norm,
            s_tr[1] / norm,
            s_tr[2] / norm,
            s_tr[3] / norm,
        ];
        // D = 2G(1-r) I_d + 2G(r - G A) n⊗n - √2 G A K (η n⊗I + η̄ I⊗n) + K(1 - K η η̄ A) I⊗I,
        // restricted to stress rows (xx, yy, xy) and strain columns (xx, yy, γxy), εzz = 0.
        let rows = [0usize, 1, 3];
        let delta = [1.0, 1.0, 0.0];
        // n : e_j for the unit strain columns (γ column: εxy = 1/2 counted twice).
        let n_col = [n[0], n[1], n[3]];
        let mut d = [[0.0; 3]; 3];
        for (i, &ri) in rows.iter().enumerate() {
            for j in 0..3 {
                // I_d e_j, component ri.
                let idev = match (ri, j) {
                    (3, 2) => 0.5,
                    (3, _) | (_, 2) => 0.0,
                    (a, b) if a == b => 2.0 / 3.0,
                    _ => -1.0 / 3.0,
                };
                d[i][j] = 2.0 * g * (1.0 - r) * idev + 2.0 * g * (r - g * a) * n[ri] * n_col[j]
                    - std::f64::consts::SQRT_2
                        * g
                        * a
                        * kb
                        * (k.eta * n[ri] * delta[j] + k.eta_bar * delta[i] * n_col[j])
                    + kb * (1.0 - kb * k.eta * k.eta_bar * a) * delta[i] * delta[j];
            }
        }
        Returned {
            stress,
            alpha: alpha_n + k.xi * dgamma,
            plastic: true,
            consistent: d,
        }
    } else {
        // Return to the apex: s = 0, p = (ξ/η) c(ᾱ), ᾱ = ᾱn + (ξ/η̄) Δεv^p.
        let beta = k.xi / k.eta;
        let alpha_r = k.xi / k.eta_bar;
        let c_n = k.c0 + k.h * alpha_n;
        let denom = kb + beta * alpha_r * k.h;
        let depv = (p_tr - beta * c_n) / denom;
        let p = p_tr - kb * depv;
        let kt = kb * (1.0 - kb / denom);
        let mut d = [[0.0; 3]; 3];
        for row in d.iter_mut().take(2) {
            row[0] = kt;
            row[1] = kt;
        }
        Returned {
            stress: [p, p, p, 0.0],
            alpha: alpha_n + alpha_r * depv,
            plastic: true,
            consistent: d,
        }
    }
}

/// The model.
pub struct DruckerPrager {
    consts: Consts,
    initial: Stress4,
    tangent: TangentKind,
    threads: usize,
}

impl DruckerPrager {
    /// Validate the parameters (messages name the key) and derive the constants.
    pub fn new(p: DruckerPragerParams, tangent: TangentKind, threads: usize) -> GmResult<Self> {
        if !(p.young.is_finite() && p.young > 0.0) {
            return Err(GmError::scene(format!(
                "law.young must be a positive finite modulus in Pa, got {}",
                p.young
            )));
        }
        if !(p.poisson > -1.0 && p.poisson < 0.5) {
            return Err(GmError::scene(format!(
                "law.poisson must lie in (-1, 0.5), got {}",
                p.poisson
            )));
        }
        if !(p.friction_angle >= 0.0 && p.friction_angle < 90.0) {
            return Err(GmError::scene(format!(
                "law.friction_angle must lie in [0, 90) degrees, got {}",
                p.friction_angle
            )));
        }
        let psi = p.dilation_angle.unwrap_or(p.friction_angle);
        let psi_ok = if p.friction_angle > 0.0 {
            psi > 0.0 && psi <= p.friction_angle
        } else {
            psi == 0.0
        };
        if !psi_ok {
            return Err(GmError::scene(format!(
                "law.dilation_angle must lie in (0, friction_angle] (0 when friction_angle = 0), got {psi}"
            )));
        }
        if !(p.cohesion.is_finite() && p.cohesion >= 0.0)
            || (p.friction_angle == 0.0 && p.cohesion <= 0.0)
        {
            return Err(GmError::scene(format!(
                "law.cohesion must be finite and >= 0 (> 0 when friction_angle = 0), got {}",
                p.cohesion
            )));
        }
        if !(p.hardening.is_finite() && p.hardening >= 0.0) {
            return Err(GmError::scene(format!(
                "law.hardening must be finite and >= 0, got {}",
                p.hardening
            )));
        }
        let szz = p
            .initial_stress_zz
            .unwrap_or(p.poisson * (p.initial_stress[0] + p.initial_stress[1]));
        if !(crate::math::all_finite(&p.initial_stress) && szz.is_finite()) {
            return Err(GmError::scene("law.initial_stress must be finite"));
        }
        let (eta, xi) = mc_match(p.friction_angle);
        let (eta_bar, _) = mc_match(psi);
        let consts = Consts {
            bulk: p.young / (3.0 * (1.0 - 2.0 * p.poisson)),
            shear: p.young / (2.0 * (1.0 + p.poisson)),
            eta,
            xi,
            eta_bar,
            c0: p.cohesion,
            h: p.hardening,
        };
        let initial = [
            p.initial_stress[0],
            p.initial_stress[1],
            szz,
            p.initial_stress[2],
        ];
        let phi0 = consts.yield_value(&initial, 0.0);
        if phi0 > 0.0 {
            return Err(GmError::scene(format!(
                "law.initial_stress {:?} (σzz = {szz}) lies outside the yield cone (Φ = {phi0:e} Pa)",
                p.initial_stress
            )));
        }
        Ok(Self {
            consts,
            initial,
            tangent,
            threads,
        })
    }
}

#[derive(Clone, Serialize, Deserialize)]
struct DpState {
    strain: Voigt,
    stress: Stress4,
    alpha: f64,
    plastic: bool,
}

struct DpPoint {
    consts: Consts,
    tangent: TangentKind,
    states: super::Staged<DpState>,
}

impl DpPoint {
    fn latest(&self) -> &DpState {
        self.states.latest()
    }
}

impl MaterialPoint for DpPoint {
    fn update(&mut self, dstrain: &Voigt) -> GmResult<Response> {
        self.update_with(dstrain, self.tangent)
    }

    fn update_with(&mut self, dstrain: &Voigt, tangent: TangentKind) -> GmResult<Response> {
        check_increment(dstrain, 1.0)?;
        let k = &self.consts;
        let c = &self.states.committed;
        let ds = k.elastic_increment(dstrain);
        let tr = [
            c.stress[0] + ds[0],
            c.stress[1] + ds[1],
            c.stress[2] + ds[2],
            c.stress[3] + ds[3],
        ];
        let ret = return_map(k, &tr, c.alpha);
        if !crate::math::all_finite(&ret.stress) {
            return Err(GmError::rve(
                "drucker_prager return mapping gave a non-finite stress",
            ));
        }
        let d = match tangent {
            TangentKind::Consistent => ret.consistent,
            // Secant: this law offers no separate secant estimate; the elastic matrix is returned.
            TangentKind::Elastic | TangentKind::Secant => k.elastic_matrix(),
        };
        let trial = DpState {
            strain: [
                c.strain[0] + dstrain[0],
                c.strain[1] + dstrain[1],
                c.strain[2] + dstrain[2],
            ],
            stress: ret.stress,
            alpha: ret.alpha,
            plastic: ret.plastic,
        };
        let out = Response {
            stress: [ret.stress[0], ret.stress[1], ret.stress[3]],
            tangent: d,
            step_ratio: 1.0,
        };
        self.states.trial = Some(trial);
        Ok(out)
    }

    fn commit(&mut self) {
        self.states.commit();
    }

    fn revert(&mut self) {
        self.states.revert();
    }

    fn state(&self) -> Vec<f64> {
        let s = self.latest();
        let v = [s.stress[0], s.stress[1], s.stress[3]];
        vec![
            crate::math::mean_stress(&v),
            crate::math::deviatoric_stress(&v),
            crate::math::volumetric_strain(&s.strain),
            crate::math::deviatoric_strain(&s.strain),
            s.alpha,
            s.stress[2],
            if s.plastic { 1.0 } else { 0.0 },
        ]
    }

    fn stress(&self) -> Voigt {
        let s = self.latest();
        [s.stress[0], s.stress[1], s.stress[3]]
    }

    fn save_payload(&self) -> GmResult<Vec<u8>> {
        super::encode_payload("drucker_prager", &self.states.committed)
    }
}

impl Model for DruckerPrager {
    fn law(&self) -> &'static str {
        "drucker_prager"
    }
    fn state_names(&self) -> Vec<&'static str> {
        vec!["p", "q", "eps_v", "eps_q", "alpha", "sigma_zz", "plastic"]
    }
    fn init_point(&self, _point_id: u64) -> GmResult<Box<dyn MaterialPoint>> {
        Ok(Box::new(DpPoint {
            consts: self.consts,
            tangent: self.tangent,
            states: super::Staged::new(DpState {
                strain: [0.0; 3],
                stress: self.initial,
                alpha: 0.0,
                plastic: false,
            }),
        }))
    }
    fn load_point(&self, payload: &[u8]) -> GmResult<Box<dyn MaterialPoint>> {
        let committed: DpState = super::decode_payload("drucker_prager", payload)?;
        if !(crate::math::all_finite(&committed.stress) && committed.alpha.is_finite()) {
            return Err(GmError::new(
                ErrorKind::CorruptData,
                "drucker_prager point payload holds a non-finite state",
            ));
        }
        Ok(Box::new(DpPoint {
            consts: self.consts,
            tangent: self.tangent,
            states: super::Staged::new(committed),
        }))
    }
    fn threads(&self) -> usize {
        self.threads
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(h: f64, psi: Option<f64>) -> DruckerPrager {
        DruckerPrager::new(
            DruckerPragerParams {
                young: 1e8,
                poisson: 0.3,
                friction_angle: 30.0,
                dilation_angle: psi,
                cohesion: 1e4,
                hardening: h,
                initial_stress: [-1e5, -1e5, 0.0],
                initial_stress_zz: None,
            },
            TangentKind::Consistent,
            1,
        )
        .unwrap()
    }

    fn full_stress(p: &dyn MaterialPoint) -> (Stress4, f64) {
        let st = p.state();
        let s = p.stress();
        ([s[0], s[1], st[5], s[2]], st[4])
    }

    /// Increments that load elastically, plastically on the cone, and to the apex.
    const CASES: [Voigt; 4] = [
        [1e-5, -1e-5, 0.0],
        [-2e-3, 1e-3, 3e-3],
        [1e-3, -4e-3, -2e-3],
        [1e-2, 1e-2, 0.0],
    ];

    #[test]
    fn consistency_condition_holds_after_return() {
        for (h, psi) in [(0.0, None), (2e6, None), (5e5, Some(10.0))] {
            let m = model(h, psi);
            for de in CASES {
                let mut p = m.init_point(0).unwrap();
                p.update(&de).unwrap();
                let (s, alpha) = full_stress(p.as_ref());
                let phi = m.consts.yield_value(&s, alpha);
                assert!(phi <= 1e-9 * 1e5, "Φ = {phi} after {de:?}");
                if p.state()[6] == 1.0 {
                    assert!(
                        phi.abs() < 1e-9 * 1e5,
                        "plastic but off the surface: Φ = {phi}"
                    );
                    assert!(alpha > 0.0);
                }
            }
        }
        // The cases really exercise elastic, cone and apex returns.
        let m = model(0.0, None);
        let mut p = m.init_point(0).unwrap();
        p.update(&CASES[0]).unwrap();
        assert_eq!(p.state()[6], 0.0);
        p.update(&CASES[1]).unwrap();
        assert_eq!(p.state()[6], 1.0);
        assert!(p.state()[1] > 0.0);
        p.update(&CASES[3]).unwrap();
        assert_eq!(p.state()[1], 0.0, "apex return has zero deviator");
    }

    #[test]
    fn consistent_tangent_equals_finite_difference() {
        for (h, psi) in [(0.0, None), (2e6, None), (5e5, Some(10.0))] {
            let m = model(h, psi);
            for de in CASES {
                let mut p = m.init_point(0).unwrap();
                let d = p.update(&de).unwrap().tangent;
                let scale = d
                    .iter()
                    .flatten()
                    .fold(0.0f64, |a, x| a.max(x.abs()))
                    .max(1e6);
                for j in 0..3 {
                    let hstep = 1e-8;
                    let mut ep = de;
                    ep[j] += hstep;
                    let mut em = de;
                    em[j] -= hstep;
                    let sp = p.update(&ep).unwrap().stress;
                    let sm = p.update(&em).unwrap().stress;
                    for i in 0..3 {
                        let fd = (sp[i] - sm[i]) / (2.0 * hstep);
                        assert!(
                            (fd - d[i][j]).abs() < 1e-5 * scale,
                            "D[{i}][{j}] = {} vs FD {fd} for {de:?}, H = {h}",
                            d[i][j]
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn elastic_kind_returns_elastic_matrix_and_initial_stress_is_checked() {
        let m = model(0.0, None);
        let mut p = m.init_point(0).unwrap();
        let r = p.update_with(&CASES[1], TangentKind::Elastic).unwrap();
        let de = crate::material::elastic::plane_strain_matrix(1e8, 0.3);
        for i in 0..3 {
            for j in 0..3 {
                assert!((r.tangent[i][j] - de[i][j]).abs() < 1e-6 * de[0][0]);
            }
        }
        let e = DruckerPrager::new(
            DruckerPragerParams {
                initial_stress: [1e6, 0.0, 0.0],
                ..m_params()
            },
            TangentKind::Elastic,
            0,
        )
        .err()
        .unwrap();
        assert!(e.message.contains("initial_stress"), "{}", e.message);
    }

    /// Mixed control: prescribe Δεxx, find (Δεyy, Δγ) with σyy = σyy0, σxy = 0 by Newton with
    /// the returned tangent. The consistent tangent converges quadratically; the elastic one
    /// only linearly.
    fn newton_iterations(kind: TangentKind) -> (usize, Vec<f64>) {
        let m = model(2e6, None);
        let mut p = m.init_point(0).unwrap();
        let target = [-1e5, 0.0];
        let mut de = [-3e-3, 0.0, 0.0];
        let mut res = Vec::new();
        for it in 0..200 {
            let r = p.update_with(&de, kind).unwrap();
            let f = [r.stress[1] - target[0], r.stress[2] - target[1]];
            let norm = (f[0] * f[0] + f[1] * f[1]).sqrt();
            res.push(norm);
            if norm < 1e-6 {
                return (it, res);
            }
            // Solve the 2×2 block [D11 D12; D21 D22] (rows yy, xy; columns yy, γ).
            let (a, b, c, d) = (
                r.tangent[1][1],
                r.tangent[1][2],
                r.tangent[2][1],
                r.tangent[2][2],
            );
            let det = a * d - b * c;
            de[1] -= (d * f[0] - b * f[1]) / det;
            de[2] -= (-c * f[0] + a * f[1]) / det;
        }
        (200, res)
    }

    #[test]
    fn consistent_tangent_gives_quadratic_newton_convergence() {
        let (n_cons, res) = newton_iterations(TangentKind::Consistent);
        let (n_el, _) = newton_iterations(TangentKind::Elastic);
        eprintln!("Newton: consistent {n_cons} iterations {res:?}; elastic {n_el}");
        assert!(
            n_cons <= 8,
            "consistent tangent took {n_cons} iterations: {res:?}"
        );
        assert!(
            n_el > 2 * n_cons,
            "elastic tangent took {n_el}, consistent {n_cons}"
        );
        // Quadratic: r_{k+1} <= C r_k^2 on the last steps before convergence (relative to 1e5 Pa).
        let rel: Vec<f64> = res.iter().map(|r| r / 1e5).collect();
        let k = rel.len() - 1;
        assert!(k >= 2, "{res:?}");
        let ratio = rel[k - 1] / (rel[k - 2] * rel[k - 2]);
        assert!(ratio < 1e3, "not quadratic: residuals {res:?}");
        assert!(rel[k - 1] < 1e-3 * rel[k - 2], "not superlinear: {res:?}");
    }

    fn m_params() -> DruckerPragerParams {
        DruckerPragerParams {
            young: 1e8,
            poisson: 0.3,
            friction_angle: 30.0,
            dilation_angle: None,
            cohesion: 1e4,
            hardening: 0.0,
            initial_stress: [-1e5, -1e5, 0.0],
            initial_stress_zz: None,
        }
    }
}
