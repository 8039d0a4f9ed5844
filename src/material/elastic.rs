//! Linear isotropic elasticity in plane strain: the exact reference law for host verification.

use super::{check_increment, MaterialPoint, Model, Response, TangentKind};
use crate::error::{GmError, GmResult};
use crate::math::{mat_vec, Voigt, Voigt33};
use serde::{Deserialize, Serialize};

/// Parameters (`kind = "linear_elastic"`).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinearElasticParams {
    /// Young's modulus (Pa), > 0.
    pub young: f64,
    /// Poisson's ratio, in (-1, 0.5).
    pub poisson: f64,
    /// Initial in-plane stress (Pa, tension positive, Voigt xx, yy, xy).
    #[serde(default)]
    pub initial_stress: Voigt,
}

/// Plane-strain elasticity matrix `D[i][j] = ∂σ_i/∂ε_j`, engineering shear.
pub fn plane_strain_matrix(young: f64, poisson: f64) -> Voigt33 {
    let c = young / ((1.0 + poisson) * (1.0 - 2.0 * poisson));
    [
        [c * (1.0 - poisson), c * poisson, 0.0],
        [c * poisson, c * (1.0 - poisson), 0.0],
        [0.0, 0.0, young / (2.0 * (1.0 + poisson))],
    ]
}

/// The model.
pub struct LinearElastic {
    params: LinearElasticParams,
    d: Voigt33,
    threads: usize,
}

impl LinearElastic {
    pub fn new(
        params: LinearElasticParams,
        _tangent: TangentKind,
        threads: usize,
    ) -> GmResult<Self> {
        if !(params.young.is_finite() && params.young > 0.0) {
            return Err(GmError::scene(format!(
                "law.young must be a positive finite modulus in Pa, got {}",
                params.young
            )));
        }
        if !(params.poisson > -1.0 && params.poisson < 0.5) {
            return Err(GmError::scene(format!(
                "law.poisson must lie in (-1, 0.5), got {}",
                params.poisson
            )));
        }
        if !crate::math::all_finite(&params.initial_stress) {
            return Err(GmError::scene("law.initial_stress must be finite"));
        }
        let d = plane_strain_matrix(params.young, params.poisson);
        Ok(Self { params, d, threads })
    }
}

#[derive(Clone, Serialize, Deserialize)]
struct ElasticState {
    strain: Voigt,
    stress: Voigt,
}

struct ElasticPoint {
    d: Voigt33,
    poisson: f64,
    states: super::Staged<ElasticState>,
}

impl ElasticPoint {
    fn latest(&self) -> &ElasticState {
        self.states.latest()
    }
}

impl MaterialPoint for ElasticPoint {
    fn update(&mut self, dstrain: &Voigt) -> GmResult<Response> {
        check_increment(dstrain, 1.0)?;
        let ds = mat_vec(&self.d, dstrain);
        let c = &self.states.committed;
        let trial = ElasticState {
            strain: [
                c.strain[0] + dstrain[0],
                c.strain[1] + dstrain[1],
                c.strain[2] + dstrain[2],
            ],
            stress: [
                c.stress[0] + ds[0],
                c.stress[1] + ds[1],
                c.stress[2] + ds[2],
            ],
        };
        let out = Response {
            stress: trial.stress,
            tangent: self.d,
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
        let p = crate::math::mean_stress(&s.stress);
        let q = crate::math::deviatoric_stress(&s.stress);
        vec![
            p,
            q,
            crate::math::volumetric_strain(&s.strain),
            crate::math::deviatoric_strain(&s.strain),
            self.poisson * (s.stress[0] + s.stress[1]),
        ]
    }
    fn stress(&self) -> Voigt {
        self.latest().stress
    }
    fn save_payload(&self) -> GmResult<Vec<u8>> {
        super::encode_payload("linear_elastic", &self.states.committed)
    }
}

impl Model for LinearElastic {
    fn law(&self) -> &'static str {
        "linear_elastic"
    }
    fn state_names(&self) -> Vec<&'static str> {
        vec!["p", "q", "eps_v", "eps_q", "sigma_zz"]
    }
    fn init_point(&self, _point_id: u64) -> GmResult<Box<dyn MaterialPoint>> {
        Ok(Box::new(ElasticPoint {
            d: self.d,
            poisson: self.params.poisson,
            states: super::Staged::new(ElasticState {
                strain: [0.0; 3],
                stress: self.params.initial_stress,
            }),
        }))
    }
    fn load_point(&self, payload: &[u8]) -> GmResult<Box<dyn MaterialPoint>> {
        let committed: ElasticState = super::decode_payload("linear_elastic", payload)?;
        Ok(Box::new(ElasticPoint {
            d: self.d,
            poisson: self.params.poisson,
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

    #[test]
    fn plane_strain_uniaxial_strain_matches_formula() {
        let m = LinearElastic::new(
            LinearElasticParams {
                young: 2.0e8,
                poisson: 0.25,
                initial_stress: [0.0; 3],
            },
            TangentKind::Elastic,
            1,
        )
        .unwrap();
        let mut p = m.init_point(0).unwrap();
        let r = p.update(&[1e-3, 0.0, 0.0]).unwrap();
        // λ + 2μ with λ = Eν/((1+ν)(1-2ν)) = 8e7, μ = 8e7.
        assert!((r.stress[0] - 2.4e5).abs() < 1e-6);
        assert!((r.stress[1] - 0.8e5).abs() < 1e-6);
        p.revert();
        assert_eq!(p.stress(), [0.0; 3]);
    }
}
