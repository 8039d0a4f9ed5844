//! Contact geometry and the linear–Coulomb contact law over the Verlet list (paper Eqs. 3–4).
//!
//! Geometry: branch `d = x_j + H·S − x_i` (m), normal `n = d/|d|` (from `i` to `j`),
//! tangent `t = ẑ × n`, overlap `δ = r_i + r_j − |d|`.
//! Law: `fn = kn·δ` (no tension), tangential history `ft += kt·Δu_t` with the relative
//! tangential displacement of the contact points over the step, capped at `|ft| ≤ fn·tan φ`.
//! Force on `i` is `−fn·n + ft·t`, on `j` the opposite; the torque on both is `r·ft`.
//!
//! The kernel is generic over what it accumulates (`WITH_STRESS`), so an output that is not
//! asked for costs nothing; the optional physics (rolling resistance, viscous damping,
//! cohesion) is another kernel ([`super::physics`]) chosen once per step, with its own
//! per-pair state, not a per-contact branch.

use super::cell::PeriodicCell;
use super::particles::Particles;
use crate::math::Mat2;

/// Per-pair result of the last force evaluation: force on `i` (N), tangential force `ft`
/// (N, along `t`) and normal force `fn ≥ 0` (N; 0 when the pair does not touch).
/// `#[repr(C)]`: the contact loop treats it as four lanes `[fx, fy, ft, fn]`.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[repr(C)]
pub struct PairForce {
    pub fx: f64,
    pub fy: f64,
    pub ft: f64,
    pub fn_: f64,
}

impl PairForce {
    #[inline(always)]
    fn from_lanes(v: [f64; 4]) -> Self {
        PairForce {
            fx: v[0],
            fy: v[1],
            ft: v[2],
            fn_: v[3],
        }
    }
}

/// Position and fluctuating velocity `[x, y, vx, vy]` (m, m/s) of one disc, packed in 32 bytes
/// for the contact loop, which reads discs by index and subtracts two of them as one vector.
/// Rebuilt from the structure-of-arrays storage before each force evaluation, together with
/// `ω·r` (m/s) in a separate array.
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(32))]
pub struct HotDisc(pub [f64; 4]);

/// Fill `hot` and `wr` (`ω·r`, m/s) from the disc arrays, padded to [`padded_len`].
pub fn pack_hot(p: &Particles, hot: &mut Vec<HotDisc>, wr: &mut Vec<f64>) {
    let len = padded_len(p.len());
    hot.clear();
    hot.extend((0..p.len()).map(|k| HotDisc([p.x[k], p.y[k], p.vx[k], p.vy[k]])));
    hot.resize(len, HotDisc::default());
    wr.clear();
    wr.extend((0..p.len()).map(|k| p.omega[k] * p.r[k]));
    wr.resize(len, 0.0);
}

/// Per-disc sums of the pair forces `(Σfx, Σfy, Σft, Σfn)` (N), 32-byte aligned so that the
/// contact loop's vector read-modify-write of a disc's sums never straddles two cache lines
/// (with the 8-byte alignment of a plain `[f64; 4]` half of them did, and a split access costs
/// several percent of the step).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C, align(32))]
pub struct DiscSum(pub [f64; 4]);
const _: () =
    assert!(std::mem::align_of::<DiscSum>() == 32 && std::mem::size_of::<DiscSum>() == 32);

/// Inputs of one force evaluation that are the same for every pair.
pub struct Kinematics<'a> {
    /// Packed disc state, [`padded_len`] long.
    pub hot: &'a [HotDisc],
    /// `ω·r` of every disc (m/s), as long as `hot`.
    pub wr: &'a [f64],
    pub cell: &'a PeriodicCell,
    /// Affine velocity gradient of the last step, `(M − I)/dt` (1/s).
    pub lvel: &'a Mat2,
    /// Time over which the tangential history advances (s); 0 re-evaluates without history.
    pub dt: f64,
    /// `νc = kt/kn`.
    pub nu_c: f64,
    /// `tan φ`.
    pub mu: f64,
}

/// Pairs per group: the contact law runs over a group as one short loop of straight-line
/// vector code (one AVX-512 vector, two AVX2 vectors).
pub(crate) const LANES: usize = 8;
/// Groups held in the ring of gathered geometry (a power of two).
const RING: usize = 8;
/// How many groups ahead of the contact law the geometry is gathered. The law's vector loads
/// then read stores that have long retired (no failed store forwarding), and the gather of
/// later pairs (loads, integer work) overlaps the square root and division of the law.
const AHEAD: usize = 4;
// Group `g + AHEAD` is gathered while group `g - 1` (stored or scattered after the law of
// group `g`) still needs its slot.
const _: () = assert!(AHEAD + 1 < RING && RING.is_power_of_two());
/// Distance floor (m) that keeps `1/d` finite for coincident centres.
const D_MIN: f64 = 1e-300;

/// `v` where `keep`, else `+0.0` (bit mask, no branch).
#[inline(always)]
pub(crate) fn masked(v: f64, keep: bool) -> f64 {
    f64::from_bits(v.to_bits() & (keep as u64).wrapping_neg())
}

/// Index of the image shift `(sx, sy) ∈ {−1, 0, 1}²` in [`shift_table`]: the low two bits of
/// each component (always below 16, so the lookup needs no bounds check).
#[inline(always)]
fn shift_index(sx: i32, sy: i32) -> usize {
    (((sy & 3) << 2) | (sx & 3)) as usize
}

/// The image shifts `[H·S, 0, 0]` (m) of the cell by [`shift_index`], as lanes added to
/// `[x, y, vx, vy]` (codes that no shift in `{−1, 0, 1}²` produces hold zeros).
pub(crate) fn shift_table(cell: &PeriodicCell) -> Aligned<[[f64; 4]; 16]> {
    let comp = |c: usize| [0, 1, 0, -1][c & 3];
    Aligned(std::array::from_fn(|k| {
        let (sx, sy) = cell.shift(comp(k), comp(k >> 2));
        [sx, sy, 0.0, 0.0]
    }))
}

/// A value on a 64-byte boundary. The contact loop's tables and buffers live on the stack, which
/// the ABI aligns to 16 bytes only: at 16 mod 32 half of their 32-byte vector loads and stores
/// would straddle two cache lines, depending on the caller's stack depth.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
pub(crate) struct Aligned<T>(pub(crate) T);

/// Length of the per-disc scratch arrays for `n` discs: a power of two, so that the contact
/// loop can index them with `k & (len − 1)` and no bounds check. Entries past `n` are unused.
pub fn padded_len(n: usize) -> usize {
    n.max(1).next_power_of_two()
}

/// Relative state of a pair `[(x_j + H·S) − x_i, (y_j + …) − y_i, (vx_j + 0) − vx_i, …]`
/// (m, m/s): its branch vector and relative fluctuating velocity (the branch vector is the
/// same expression as in `Assembly::for_each_contact`).
#[inline(always)]
pub(crate) fn relative(a: &HotDisc, b: &HotDisc, shift: &[f64; 4]) -> [f64; 4] {
    std::array::from_fn(|k| (b.0[k] + shift[k]) - a.0[k])
}

/// Unit normal `(nx, ny)` of a branch vector (m) and `|d|` floored at `D_MIN` (m).
#[inline(always)]
pub(crate) fn normal(dx: f64, dy: f64) -> (f64, f64, f64) {
    let s = (dx * dx + dy * dy).sqrt();
    let d = if s > D_MIN { s } else { D_MIN };
    let inv_d = 1.0 / d;
    (dx * inv_d, dy * inv_d, d)
}

/// Force on `i` `(fx, fy)` (N) from the normal force, tangential force (N) and unit normal.
#[inline(always)]
pub(crate) fn force_on_i(fnrm: f64, ft: f64, nx: f64, ny: f64) -> (f64, f64) {
    (-fnrm * nx - ft * ny, -fnrm * ny + ft * nx)
}

/// Branch vector and unit normal `[dx, dy, nx, ny]` (m, –) and forces of one pair from the
/// centres of its discs `xi`, `xj` (m), the image shift `H·S` (m), `kn` (N/m), `rsum` (m) and
/// the tangential force `ft` (N) its last evaluation stored: the operations of the contact
/// loop, so bitwise the force that evaluation produced when the positions are those it saw.
pub fn pair_state(
    xi: [f64; 2],
    xj: [f64; 2],
    shift: (f64, f64),
    kn: f64,
    rsum: f64,
    ft: f64,
) -> ([f64; 4], PairForce) {
    let a = HotDisc([xi[0], xi[1], 0.0, 0.0]);
    let b = HotDisc([xj[0], xj[1], 0.0, 0.0]);
    let [dx, dy, _, _] = relative(&a, &b, &[shift.0, shift.1, 0.0, 0.0]);
    let touch = dx * dx + dy * dy < rsum * rsum;
    let (nx, ny, d) = normal(dx, dy);
    let fnrm = masked(kn * (rsum - d), touch);
    let ft = masked(ft, touch);
    let (fx, fy) = force_on_i(fnrm, ft, nx, ny);
    (
        [dx, dy, nx, ny],
        PairForce {
            fx,
            fy,
            ft,
            fn_: fnrm,
        },
    )
}

/// Code (below 16) of the image shift `(sx, sy) ∈ {−1, 0, 1}²` of a pair, for the contact loop.
#[inline]
pub fn shift_code(sx: i32, sy: i32) -> u8 {
    shift_index(sx, sy) as u8
}

/// The constants of [`LANES`] working pairs as the contact loop reads them, one record per
/// group (so that one pointer reaches all of them): `kn` (N/m), `rsum = r_i + r_j` (m), discs
/// `i` and `j`, image shift `code` (see [`shift_code`]). An all-zero lane is padding: it never
/// touches (`rsum = 0`), so its force and history are zero, and its zero force added to disc 0
/// changes no sum (a sum that starts at `+0` is never `−0`, and `x + (±0) = x` for every other
/// `x`).
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(64))]
pub struct PairGroup {
    pub kn: [f64; LANES],
    pub rsum: [f64; LANES],
    pub i: [u32; LANES],
    pub j: [u32; LANES],
    pub code: [u8; LANES],
}

/// A chunk of the working pair list: whole groups of pairs.
#[derive(Clone, Copy)]
pub struct PairChunk<'a> {
    pub grp: &'a [PairGroup],
}

/// Gathered relative geometry and motion of one group of pairs (64-byte aligned, see
/// [`Aligned`]).
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Group {
    /// `relative()` of each pair.
    rel: [[f64; 4]; LANES],
    /// `ω_i r_i + ω_j r_j` of each pair (m/s).
    wsum: [f64; LANES],
}

/// Step constants of the contact law.
#[derive(Clone, Copy)]
struct LawCoeffs {
    l: [f64; 4],
    kt_dt: f64,
    mu: f64,
}

/// The contact law over one group, lane by lane, branch-free: pairs that do not touch get
/// zero force and history. Reads the group's geometry, `kn`, `rsum` and the history `ft`
/// (updated in place), returns `[fx, fy, ft, fn]` of each pair.
#[inline(always)]
fn law_group(
    c: LawCoeffs,
    g: &Group,
    kn: &[f64; LANES],
    rsum: &[f64; LANES],
    hist: &mut [f64; LANES],
) -> [[f64; 4]; LANES] {
    let [l00, l01, l10, l11] = c.l;
    let mut f = [[0.0; 4]; LANES];
    for l in 0..LANES {
        let [dx, dy, dvx, dvy] = g.rel[l];
        let (kn, rsum) = (kn[l], rsum[l]);
        let touch = dx * dx + dy * dy < rsum * rsum;
        let (nx, ny, d) = normal(dx, dy);
        let fnrm = masked(kn * (rsum - d), touch);
        // Relative velocity of the contact points, tangential component.
        let rvx = dvx + l00 * dx + l01 * dy;
        let rvy = dvy + l10 * dx + l11 * dy;
        let vt = -rvx * ny + rvy * nx - g.wsum[l];
        let trial = hist[l] + c.kt_dt * kn * vt;
        let cap = c.mu * fnrm;
        let t = if trial < -cap { -cap } else { trial };
        let t = if t > cap { cap } else { t };
        let ft = masked(t, touch);
        let (fx, fy) = force_on_i(fnrm, ft, nx, ny);
        hist[l] = ft;
        f[l] = [fx, fy, ft, fnrm];
    }
    f
}

/// Gather the relative geometry and motion (j minus i) of group `g` of the pairs `q` into its
/// place in the ring.
#[inline(always)]
fn gather_group(
    ring: &mut [Group; RING],
    g: usize,
    hot: &[HotDisc],
    wr: &[f64],
    shifts: &[[f64; 4]; 16],
    q: PairChunk<'_>,
) {
    let slot = &mut ring[g % RING];
    let p = &q.grp[g];
    for l in 0..LANES {
        gather_pair(slot, l, hot, wr, shifts, p.i[l], p.j[l], p.code[l]);
    }
}

/// Gather one pair into lane `l` of `slot`.
#[inline(always)]
fn gather_pair(
    slot: &mut Group,
    l: usize,
    hot: &[HotDisc],
    wr: &[f64],
    shifts: &[[f64; 4]; 16],
    i: u32,
    j: u32,
    code: u8,
) {
    // `hot` and `wr` are `mask + 1` long (a power of two): `index & mask` needs no bounds check.
    let mask = hot.len() - 1;
    let (i, j) = (i as usize & mask, j as usize & mask);
    slot.rel[l] = relative(&hot[i], &hot[j], &shifts[code as usize & 15]);
    slot.wsum[l] = wr[i] + wr[j];
}

/// Store (without `SCATTER`, or with `STORE`) and/or scatter the forces `f` of group `g` in
/// pair order, and add its terms to the stress sum `acc` (with `WITH_STRESS`).
#[inline(always)]
fn emit<const WITH_STRESS: bool, const SCATTER: bool, const STORE: bool>(
    g: usize,
    f: &Aligned<[[f64; 4]; LANES]>,
    ring: &[Group; RING],
    q: PairChunk<'_>,
    out: &mut [PairForce],
    disc: &mut [DiscSum],
    mask: usize,
    neg_xy: [u64; 4],
    acc: &mut [f64; 4],
) {
    let f = &f.0;
    let base = g * LANES;
    let p = &q.grp[g];
    if !SCATTER || STORE {
        let out: &mut [PairForce; LANES] = (&mut out[base..base + LANES]).try_into().unwrap();
        for (o, f) in out.iter_mut().zip(f) {
            *o = PairForce::from_lanes(*f);
        }
    }
    if SCATTER {
        for ((&i, &j), f) in p.i.iter().zip(&p.j).zip(f) {
            let a = &mut disc[i as usize & mask].0;
            *a = std::array::from_fn(|m| a[m] + f[m]);
            let fj: [f64; 4] = std::array::from_fn(|m| f64::from_bits(f[m].to_bits() ^ neg_xy[m]));
            let c = &mut disc[j as usize & mask].0;
            *c = std::array::from_fn(|m| c[m] + fj[m]);
        }
    }
    if WITH_STRESS {
        let grp = &ring[g % RING];
        for l in 0..LANES {
            let [dx, dy, _, _] = grp.rel[l];
            let [fx, fy, _, _] = f[l];
            *acc = [
                acc[0] + fx * dx,
                acc[1] + fx * dy,
                acc[2] + fy * dx,
                acc[3] + fy * dy,
            ];
        }
    }
}

/// Sign bits of the lanes `fx`, `fy`: XOR-ing them negates the force, keeps `ft` and `fn`.
const NEG_XY: [u64; 4] = [1 << 63, 1 << 63, 0, 0];

/// Evaluate forces of the pairs `q` (a chunk of the working list), updating their tangential
/// history `hist` (one entry per lane) in place and (without `SCATTER`, or with `STORE`)
/// writing every lane's forces to `out` (what a read-out of the new state visits instead of
/// recomputing the geometry: `Assembly::step_and_read`).
/// Returns `Σ f_i ⊗ d` (N·m; xx, xy, yx, yy) when `WITH_STRESS`, else zeros.
///
/// Pairs go in groups of `LANES` from the start of the chunk; each pair gets the same IEEE
/// operations whatever its place (no fused multiply–add), so a pair's force never depends on
/// the chunking. The stress is summed in pair order from zero, so pairs with zero force (not
/// touching, or padding lanes of [`PairGroup`]) can be left out of the chunk or added to it
/// without changing a bit of it. With `SCATTER` the
/// per-disc sums `(Σfx, Σfy, Σft, Σfn)` are accumulated into `disc` as well, in pair order:
/// `+f` into disc `i`, `(−fx, −fy, ft, fn)` into disc `j` (as `c + (−f)`, which IEEE defines
/// to be `c − f`). A gather over the sorted adjacency reproduces exactly this order (see
/// `Assembly`), so both are bitwise equal. `k.hot`, `k.wr` and (with `SCATTER`) `disc` must
/// have the same power-of-two length above every disc index of the pairs (see
/// [`padded_len`]). Compiled for several instruction sets and picked at run time; every
/// version runs the same IEEE operations.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512vl+avx512dq+avx512bw+avx512cd+avx2+bmi1+bmi2+lzcnt+popcnt",
    "x86_64+avx2"
))]
pub fn evaluate_chunk<const WITH_STRESS: bool, const SCATTER: bool, const STORE: bool>(
    k: &Kinematics<'_>,
    q: PairChunk<'_>,
    hist: &mut [f64],
    out: &mut [PairForce],
    disc: &mut [DiscSum],
) -> [f64; 4] {
    let len = k.hot.len();
    assert!(len.is_power_of_two() && k.wr.len() == len && (!SCATTER || disc.len() == len));
    // Slices of exactly `mask + 1` entries: `index & mask` needs no bounds check.
    let mask = len - 1;
    let (hot, wr) = (&k.hot[..=mask], &k.wr[..=mask]);
    let disc = if SCATTER { &mut disc[..=mask] } else { disc };
    let shifts = &shift_table(k.cell).0;
    let lv = k.lvel;
    let c = LawCoeffs {
        l: [lv[(0, 0)], lv[(0, 1)], lv[(1, 0)], lv[(1, 1)]],
        kt_dt: k.nu_c * k.dt,
        mu: k.mu,
    };
    // Opaque to the optimizer, so that the sign flip of the `j` side stays one vector XOR of
    // all four lanes (with known zeros in two lanes the compiler splits the vector).
    let neg_xy = std::hint::black_box(NEG_XY);
    let mut acc = [0.0f64; 4];
    let groups = q.grp.len();
    assert!(hist.len() == groups * LANES && ((SCATTER && !STORE) || out.len() == hist.len()));
    // Ring of gathered groups: group `g` sits in `ring[g % RING]`.
    let mut ring = [Group {
        rel: [[0.0; 4]; LANES],
        wsum: [0.0; LANES],
    }; RING];
    for g in 0..AHEAD.min(groups) {
        gather_group(&mut ring, g, hot, wr, shifts, q);
    }
    // Each group's forces are stored or scattered one group after its law, so the next
    // group's law (square root, division) overlaps the scatter.
    let mut prev = Aligned([[0.0; 4]; LANES]);
    for (g, h) in hist.chunks_exact_mut(LANES).enumerate() {
        let p = &q.grp[g];
        let h: &mut [f64; LANES] = h.try_into().unwrap();
        let f = law_group(c, &ring[g % RING], &p.kn, &p.rsum, h);
        if g + AHEAD < groups {
            gather_group(&mut ring, g + AHEAD, hot, wr, shifts, q);
        }
        if g > 0 {
            emit::<WITH_STRESS, SCATTER, STORE>(
                g - 1,
                &prev,
                &ring,
                q,
                out,
                disc,
                mask,
                neg_xy,
                &mut acc,
            );
        }
        prev = Aligned(f);
    }
    if groups > 0 {
        emit::<WITH_STRESS, SCATTER, STORE>(
            groups - 1,
            &prev,
            &ring,
            q,
            out,
            disc,
            mask,
            neg_xy,
            &mut acc,
        );
    }
    acc
}
