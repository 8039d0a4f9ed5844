//! Optional contact physics: rolling resistance, viscous contact damping, cohesion (bonds).
//!
//! Each part is off unless the scene's `[rve.physics]` asks for it (see [`PhysicsParams`]).
//! With all of them off the step runs the plain linear–Coulomb kernel of [`super::contact`]
//! unchanged; otherwise it runs [`evaluate_physics`], which is generic over the active
//! combination (`ROLL`, `VISC`, `BOND`, and the stress sum): the combination is matched once
//! per force evaluation, never per contact, and each monomorphized loop contains only the
//! terms it models.
//!
//! Per-pair state beside the tangential spring ([`PhysLane`], one per lane of the working
//! list): the rolling moment (the rolling spring's history), the bond flag, and the normal and
//! tangential forces of the last evaluation (with dashpots and bonds they are no longer a
//! function of the geometry and the spring alone, so they are kept, and saved, instead of
//! being derived).
//!
//! Law of one pair (geometry as in [`super::contact`]: `d`, `n`, `t = ẑ×n`, overlap
//! `δ = ri + rj − |d|`, relative velocity of the contact points `v`, `vn = v·n`, `vt`):
//! - normal: `fn = kn·δ − cn·vn`, `cn = 2ζn √(m* kn)` (dashpot with `VISC`);
//! - tangential spring `s += kt·vt·dt`, force `ft = s + ct·vt`, `ct = 2ζt √(m* kt)`;
//! - bonded (`BOND`): no cap, tension allowed; the bond breaks for good when
//!   `−fn > σn·r*·t` or `|ft| > σs·r*·t`, and the pair goes on as an unbonded one in the same
//!   evaluation;
//! - unbonded: only while touching; `fn ≥ 0`, and `|ft| ≤ μ fn` (at the cap the spring is set
//!   to `±μ fn − ct·vt`, so spring plus dashpot equal the cap);
//! - rolling (`ROLL`): `M += −kr (ωi − ωj) dt` on `i` (`−M` on `j`), `kr = β kt r̄²`,
//!   `r̄ = ri rj/(ri + rj) = kn/(2 Ec)`, `|M| ≤ η r̄ max(fn, 0)`.
//!
//! The moment enters the per-disc sums as `M/r` added to the `ft` lane (the integrator
//! multiplies that lane by `r`), so the disc update is the same code with physics on or off.
//! The physics kernel runs on the calling thread (pair order, scatter into the disc sums), so
//! its results do not depend on the thread count either.

use super::contact::{
    force_on_i, masked, normal, relative, shift_table, DiscSum, Kinematics, PairChunk, LANES,
};
use super::params::{ContactParams, PhysicsParams};
use super::particles::Particles;
use crate::math::Mat2;

/// Per-pair state of the optional physics (one per lane of the working list; all zero for
/// padding and for pairs that neither touch nor are bonded).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PhysLane {
    /// Normal force of the last evaluation (N, compression positive; < 0 only when bonded).
    pub fn_: f64,
    /// Tangential force of the last evaluation, dashpot included (N, along `t`).
    pub ft: f64,
    /// Rolling moment on `i` (N·m), the rolling spring's history.
    pub m: f64,
    /// 1 while bonded, 0 otherwise.
    pub bond: f64,
}

impl PhysLane {
    /// Whether the pair has state that must stay in the working list.
    #[inline]
    pub fn keeps(&self) -> bool {
        self.m != 0.0 || self.bond != 0.0
    }
}

/// Which parts are on, as bits: 1 rolling, 2 viscous, 4 cohesion.
pub fn mode_of(p: &PhysicsParams) -> u8 {
    (p.rolling.is_some() as u8)
        | ((p.viscous.is_some() as u8) << 1)
        | ((p.cohesion.is_some() as u8) << 2)
}

/// Step constants of the physics law.
#[derive(Clone, Copy, Debug)]
pub struct PhysCoeffs {
    l: [f64; 4],
    dt: f64,
    kt_dt: f64,
    mu: f64,
    /// `β·νc` (kr = β·νc·kn·r̄²).
    roll_k: f64,
    eta: f64,
    /// `1/(2 Ec)` (r̄ = kn/(2 Ec)).
    inv_2ec: f64,
    /// `2ζn` and `2ζt·√νc`.
    zn2: f64,
    zt2: f64,
    /// `σn·t/Ec`, `σs·t/Ec`: bond strengths per unit `kn` (m).
    bn: f64,
    bs: f64,
}

impl PhysCoeffs {
    pub fn new(p: &PhysicsParams, c: &ContactParams, thickness: f64, lvel: &Mat2, dt: f64) -> Self {
        let [beta, eta, zn, zt, sn, ss] = p.coefficients();
        PhysCoeffs {
            l: [lvel[(0, 0)], lvel[(0, 1)], lvel[(1, 0)], lvel[(1, 1)]],
            dt,
            kt_dt: c.nu_c * dt,
            mu: c.mu(),
            roll_k: beta * c.nu_c,
            eta,
            inv_2ec: 0.5 / c.ec,
            zn2: 2.0 * zn,
            zt2: 2.0 * zt * c.nu_c.sqrt(),
            bn: sn * thickness / c.ec,
            bs: ss * thickness / c.ec,
        }
    }

    /// Rolling stiffness `kr` (N·m/rad) of a pair of normal stiffness `kn`.
    pub fn roll_stiffness(&self, kn: f64) -> f64 {
        let rbar = kn * self.inv_2ec;
        self.roll_k * kn * rbar * rbar
    }
}

/// The disc arrays the physics law reads beside the packed kinematics.
pub struct PhysDiscs<'a> {
    pub omega: &'a [f64],
    pub r: &'a [f64],
    pub inv_m: &'a [f64],
}

impl<'a> PhysDiscs<'a> {
    pub fn of(p: &'a Particles) -> Self {
        PhysDiscs {
            omega: &p.omega,
            r: &p.r,
            inv_m: &p.inv_m,
        }
    }
}

/// The lanes `(disc i, disc j)` of a pair's contribution to the per-disc sums: force on `i`,
/// on `j` the opposite, `ft` (plus `±M/r` with a rolling moment) and `fn`.
#[inline(always)]
fn lanes<const ROLL: bool>(
    f: [f64; 2],
    ft: f64,
    fnrm: f64,
    m: f64,
    ri: f64,
    rj: f64,
) -> ([f64; 4], [f64; 4]) {
    let (ti, tj) = if ROLL {
        (ft + m / ri, ft - m / rj)
    } else {
        (ft, ft)
    };
    ([f[0], f[1], ti, fnrm], [-f[0], -f[1], tj, fnrm])
}

/// The law of one pair (see the module docs). `touch` from the geometry; updates the spring
/// `hist` and the lane `ph` in place and returns the force on `i`.
#[inline(always)]
fn law_pair<const ROLL: bool, const VISC: bool, const BOND: bool>(
    c: &PhysCoeffs,
    rel: [f64; 4],
    touch: bool,
    kn: f64,
    rsum: f64,
    wsum: f64,
    dom: f64,
    ms: f64,
    hist: &mut f64,
    ph: &mut PhysLane,
) -> [f64; 2] {
    // Branch-free except for the bond's state (a pair's bond flag rarely changes, so that
    // branch is predictable): every lane runs the law, and the lanes that neither touch nor
    // are bonded get zero force and state by masks, as in the plain kernel.
    let [dx, dy, dvx, dvy] = rel;
    let mut bonded = BOND && ph.bond != 0.0;
    let [l00, l01, l10, l11] = c.l;
    let (nx, ny, d) = normal(dx, dy);
    let mut fnrm = kn * (rsum - d);
    let rvx = dvx + l00 * dx + l01 * dy;
    let rvy = dvy + l10 * dx + l11 * dy;
    let vt = -rvx * ny + rvy * nx - wsum;
    let mut spring = *hist + c.kt_dt * kn * vt;
    let mut ft = spring;
    let mut ct = 0.0;
    if VISC {
        let root = (ms * kn).sqrt();
        let vn = rvx * nx + rvy * ny;
        fnrm -= c.zn2 * root * vn;
        ct = c.zt2 * root;
        ft += ct * vt;
    }
    if BOND && bonded && (-fnrm > c.bn * kn || ft.abs() > c.bs * kn) {
        bonded = false;
        ph.bond = 0.0;
    }
    if !bonded {
        if VISC {
            fnrm = if fnrm < 0.0 { 0.0 } else { fnrm };
        }
        let cap = c.mu * fnrm;
        let t = if ft < -cap { -cap } else { ft };
        let t = if t > cap { cap } else { t };
        if VISC {
            spring = if t != ft { t - ct * vt } else { spring };
        } else {
            spring = t;
        }
        ft = t;
    }
    let active = touch || bonded;
    if ROLL {
        let rbar = kn * c.inv_2ec;
        let kr = c.roll_k * kn * rbar * rbar;
        let m = ph.m - kr * dom * c.dt;
        let cap = c.eta * rbar * if fnrm > 0.0 { fnrm } else { 0.0 };
        let m = if m < -cap { -cap } else { m };
        let m = if m > cap { cap } else { m };
        ph.m = masked(m, active);
    }
    let fnrm = masked(fnrm, active);
    let ft = masked(ft, active);
    *hist = masked(spring, active);
    ph.fn_ = fnrm;
    ph.ft = ft;
    let (fx, fy) = force_on_i(fnrm, ft, nx, ny);
    [fx, fy]
}

/// Evaluate the pairs `q` (a chunk of the working list) with the physics law, updating the
/// springs `hist` and the lanes `ph` (one per lane of `q`) in place and scattering into `disc`
/// in pair order (`disc` [`super::contact::padded_len`] long). Returns `Σ f_i ⊗ d` (N·m; xx,
/// xy, yx, yy) with `WITH_STRESS`, else zeros.
fn physics_chunk<const ROLL: bool, const VISC: bool, const BOND: bool, const WITH_STRESS: bool>(
    k: &Kinematics<'_>,
    c: &PhysCoeffs,
    dsc: &PhysDiscs<'_>,
    q: PairChunk<'_>,
    hist: &mut [f64],
    ph: &mut [PhysLane],
    disc: &mut [DiscSum],
) -> [f64; 4] {
    let shifts = &shift_table(k.cell).0;
    let mut acc = [0.0f64; 4];
    assert!(hist.len() == q.grp.len() * LANES && ph.len() == hist.len());
    for (g, p) in q.grp.iter().enumerate() {
        for l in 0..LANES {
            let (i, j) = (p.i[l] as usize, p.j[l] as usize);
            let rel = relative(&k.hot[i], &k.hot[j], &shifts[p.code[l] as usize & 15]);
            let (kn, rsum) = (p.kn[l], p.rsum[l]);
            let [dx, dy, _, _] = rel;
            let touch = dx * dx + dy * dy < rsum * rsum;
            let lane = g * LANES + l;
            let dom = if ROLL {
                dsc.omega[i] - dsc.omega[j]
            } else {
                0.0
            };
            let ms = if VISC {
                1.0 / (dsc.inv_m[i] + dsc.inv_m[j])
            } else {
                0.0
            };
            let f = law_pair::<ROLL, VISC, BOND>(
                c,
                rel,
                touch,
                kn,
                rsum,
                k.wr[i] + k.wr[j],
                dom,
                ms,
                &mut hist[lane],
                &mut ph[lane],
            );
            let s = &ph[lane];
            let (a, b) = lanes::<ROLL>(f, s.ft, s.fn_, s.m, dsc.r[i], dsc.r[j]);
            let di = &mut disc[i].0;
            *di = std::array::from_fn(|m| di[m] + a[m]);
            let dj = &mut disc[j].0;
            *dj = std::array::from_fn(|m| dj[m] + b[m]);
            if WITH_STRESS {
                acc = [
                    acc[0] + f[0] * dx,
                    acc[1] + f[0] * dy,
                    acc[2] + f[1] * dx,
                    acc[3] + f[1] * dy,
                ];
            }
        }
    }
    acc
}

/// One force evaluation with the physics law over the work chunks ending at `ends` (in
/// lanes), for the combination `mode` (see [`mode_of`]): matched here once, each arm a loop
/// specialised for its parts. Returns the stress sum (chunk sums added in chunk order) with
/// `WITH_STRESS`.
pub fn evaluate_physics<const WITH_STRESS: bool>(
    mode: u8,
    k: &Kinematics<'_>,
    c: &PhysCoeffs,
    dsc: &PhysDiscs<'_>,
    grp: &[super::contact::PairGroup],
    ends: &[usize],
    hist: &mut [f64],
    ph: &mut [PhysLane],
    disc: &mut [DiscSum],
) -> [f64; 4] {
    macro_rules! run {
        ($r:literal, $v:literal, $b:literal) => {{
            let mut acc = [0.0f64; 4];
            let mut start = 0;
            for &end in ends {
                let q = PairChunk {
                    grp: &grp[start / LANES..end / LANES],
                };
                let s = physics_chunk::<$r, $v, $b, WITH_STRESS>(
                    k,
                    c,
                    dsc,
                    q,
                    &mut hist[start..end],
                    &mut ph[start..end],
                    disc,
                );
                for m in 0..4 {
                    acc[m] += s[m];
                }
                start = end;
            }
            acc
        }};
    }
    match mode {
        1 => run!(true, false, false),
        2 => run!(false, true, false),
        3 => run!(true, true, false),
        4 => run!(false, false, true),
        5 => run!(true, false, true),
        6 => run!(false, true, true),
        7 => run!(true, true, true),
        // Off: callers run the plain kernel; the general loop is still right.
        _ => run!(false, false, false),
    }
}

/// The force on `i` of a lane from its stored state, at the branch `(dx, dy)`: bitwise what
/// the evaluation that stored it produced (zero when the pair neither touches nor is bonded).
#[inline]
pub fn stored_force(dx: f64, dy: f64, touch: bool, ph: &PhysLane) -> [f64; 2] {
    if !(touch || ph.bond != 0.0) {
        return [0.0, 0.0];
    }
    let (nx, ny, _) = normal(dx, dy);
    let (fx, fy) = force_on_i(ph.fn_, ph.ft, nx, ny);
    [fx, fy]
}

/// Add the stored contribution of one lane to the disc sums as the kernel scatters it.
#[inline]
pub fn scatter_stored(
    disc: &mut [DiscSum],
    i: usize,
    j: usize,
    f: [f64; 2],
    ph: &PhysLane,
    roll: bool,
    ri: f64,
    rj: f64,
) {
    let (a, b) = if roll {
        lanes::<true>(f, ph.ft, ph.fn_, ph.m, ri, rj)
    } else {
        lanes::<false>(f, ph.ft, ph.fn_, ph.m, ri, rj)
    };
    let di = &mut disc[i].0;
    *di = std::array::from_fn(|m| di[m] + a[m]);
    let dj = &mut disc[j].0;
    *dj = std::array::from_fn(|m| dj[m] + b[m]);
}

/// Packed copy helper for tests: the relative state of two packed discs.
#[cfg(test)]
fn rel_of(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    use super::contact::HotDisc;
    relative(&HotDisc(a), &HotDisc(b), &[0.0; 4])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::params::{CohesionParams, RollingParams, ViscousParams};

    fn coeffs(p: &PhysicsParams, dt: f64) -> PhysCoeffs {
        PhysCoeffs::new(p, &ContactParams::default(), 2e-3, &Mat2::zeros(), dt)
    }

    #[test]
    fn rolling_spring_is_linear_in_the_relative_rotation_then_capped() {
        let p = PhysicsParams {
            rolling: Some(RollingParams {
                beta: 1.0,
                eta: 0.2,
            }),
            ..Default::default()
        };
        let dt = 1e-6;
        let c = coeffs(&p, dt);
        let (r, kn) = (1e-3, 100e6 * 1e-3);
        // Two equal discs, overlap 1e-6 m, rolling on each other without slip (ωi = −ωj).
        let rel = rel_of([0.0; 4], [2.0 * r - 1e-6, 0.0, 0.0, 0.0]);
        let (w, fnrm) = (3.0, kn * 1e-6);
        let (rbar, kr) = (0.5 * r, c.roll_stiffness(kn));
        assert!((kr - 0.7 * kn * rbar * rbar).abs() < 1e-12 * kr);
        let cap = 0.2 * rbar * fnrm;
        let (mut hist, mut ph) = (0.0, PhysLane::default());
        for step in 1..=200 {
            law_pair::<true, false, false>(
                &c,
                rel,
                true,
                kn,
                2.0 * r,
                0.0,
                2.0 * w,
                0.0,
                &mut hist,
                &mut ph,
            );
            let theta = 2.0 * w * dt * step as f64;
            let expect = (-kr * theta).max(-cap);
            assert!(
                (ph.m - expect).abs() <= 1e-9 * cap,
                "step {step}: M = {}, expected {expect}",
                ph.m
            );
            assert_eq!(hist, 0.0, "no slip: no tangential spring");
        }
        assert!(
            (ph.m + cap).abs() <= 1e-9 * cap,
            "reached the cap: {}",
            ph.m
        );
    }

    #[test]
    fn bond_carries_tension_to_its_strength_then_breaks_for_good() {
        let p = PhysicsParams {
            cohesion: Some(CohesionParams {
                normal_strength: 1e5,
                shear_strength: 1e5,
            }),
            ..Default::default()
        };
        let c = coeffs(&p, 0.0);
        let (r, kn) = (1e-3, 100e6 * 1e-3);
        let strength = 1e5 * 2e-3 * (kn / 100e6);
        let mut ph = PhysLane {
            bond: 1.0,
            ..Default::default()
        };
        let mut hist = 0.0;
        for gap in [0.0, 0.5e-6, 1.0e-6, 1.9e-6, 2.1e-6, 1.0e-6, -1e-6] {
            let rel = rel_of([0.0; 4], [2.0 * r + gap, 0.0, 0.0, 0.0]);
            let touch = gap < 0.0;
            law_pair::<false, false, true>(
                &c,
                rel,
                touch,
                kn,
                2.0 * r,
                0.0,
                0.0,
                0.0,
                &mut hist,
                &mut ph,
            );
            let intact = gap <= 1.9e-6 && ph.bond != 0.0;
            if intact {
                assert!((ph.fn_ + kn * gap).abs() <= 1e-9 * strength, "gap {gap}");
                assert!(kn * gap < strength);
            } else if gap >= 0.0 {
                assert_eq!((ph.fn_, ph.bond), (0.0, 0.0), "gap {gap}: broken");
            } else {
                assert!(ph.fn_ > 0.0 && ph.bond == 0.0, "compression after breaking");
            }
        }
    }

    #[test]
    fn dashpot_force_is_c_times_the_normal_velocity() {
        let p = PhysicsParams {
            viscous: Some(ViscousParams {
                normal: 0.3,
                shear: 0.0,
            }),
            ..Default::default()
        };
        let c = coeffs(&p, 1e-6);
        let (r, kn, ms): (f64, f64, f64) = (1e-3, 1e5, 2e-5);
        let cn = 2.0 * 0.3 * (ms * kn).sqrt();
        for vn in [-0.01, 0.002] {
            let rel = rel_of([0.0; 4], [2.0 * r - 1e-6, 0.0, vn, 0.0]);
            let (mut hist, mut ph) = (0.0, PhysLane::default());
            law_pair::<false, true, false>(
                &c,
                rel,
                true,
                kn,
                2.0 * r,
                0.0,
                0.0,
                ms,
                &mut hist,
                &mut ph,
            );
            let expect = (kn * 1e-6 - cn * vn).max(0.0);
            assert!((ph.fn_ - expect).abs() < 1e-12 * kn * 1e-6, "vn {vn}");
        }
    }
}
