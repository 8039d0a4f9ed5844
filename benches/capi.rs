//! C ABI benchmarks:
//! - `batch_2threads/<law>`: `gm_update_batch` throughput on a 2-thread pool (points/s) for the
//!   linear-elastic and Drucker–Prager laws, and for the DEM RVE (RVE updates/s) when a
//!   `dem_rve` scene can be built (scene file from env `GM_BENCH_DEM_SCENE`, else the law's
//!   defaults — the paper's 2000-disc RVE); skipped with a note otherwise.
//! - `single_update/<law>/{c_abi,rust}`: one `gm_update` through the exported C function vs
//!   `MaterialPoint::update` directly — the difference is the ABI overhead.
//!
//! Run: `cargo bench --bench capi` (criterion reports in target/criterion).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use grainmat::capi::safe::{CBatch, CModel, CPoint};
use std::hint::black_box;
use std::time::Duration;

const ELASTIC: &str =
    "threads = 2\n[law]\nkind = \"linear_elastic\"\nyoung = 1e8\npoisson = 0.3\ninitial_stress = [-1e5, -1e5, 0.0]\n";
const DP: &str = "threads = 2\ntangent = \"consistent\"\n[law]\nkind = \"drucker_prager\"\nyoung = 1e8\n\
poisson = 0.3\nfriction_angle = 30\ncohesion = 1e4\nhardening = 1e6\ninitial_stress = [-1e5, -1e5, 0.0]\n";

fn increments(n: usize, scale: f64) -> Vec<f64> {
    (0..3 * n)
        .map(|i| scale * (((i * 7919) % 201) as f64 / 100.0 - 1.0))
        .collect()
}

fn batch(c: &mut Criterion, law: &str, scene: &str, n: usize, scale: f64, slow: bool) {
    let model = match CModel::new(scene) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("batch_2threads/{law}: skipped ({e})");
            return;
        }
    };
    let mut pts: Vec<CPoint> = (0..n as u64).map(|k| model.point(k).unwrap()).collect();
    let mut b = CBatch::new(&mut pts);
    b.dstrain = increments(n, scale);
    let mut g = c.benchmark_group("batch_2threads");
    g.throughput(Throughput::Elements(n as u64));
    if slow {
        g.sample_size(10).measurement_time(Duration::from_secs(20));
    }
    g.bench_function(BenchmarkId::new(law, n), |bench| {
        bench.iter(|| {
            b.run(&mut pts).unwrap();
            black_box(&b.stress);
        })
    });
    g.finish();
}

fn single(c: &mut Criterion, law: &str, scene: &str) {
    let cm = CModel::new(scene).unwrap();
    let mut cp = cm.point(0).unwrap();
    let rm = grainmat::material::model_from_text(scene).unwrap();
    let mut rp = rm.init_point(0).unwrap();
    let de = [1e-4, -2e-4, 3e-4];
    let mut g = c.benchmark_group("single_update");
    g.bench_function(BenchmarkId::new(law, "c_abi"), |b| {
        b.iter(|| black_box(cp.update(black_box(&de)).unwrap()))
    });
    g.bench_function(BenchmarkId::new(law, "rust"), |b| {
        b.iter(|| black_box(rp.update(black_box(&de)).unwrap()))
    });
    g.finish();
}

fn benches(c: &mut Criterion) {
    batch(c, "linear_elastic", ELASTIC, 100_000, 1e-4, false);
    batch(c, "drucker_prager", DP, 100_000, 2e-3, false);
    single(c, "linear_elastic", ELASTIC);
    single(c, "drucker_prager", DP);
    let dem = match std::env::var("GM_BENCH_DEM_SCENE") {
        Ok(path) => std::fs::read_to_string(path).expect("GM_BENCH_DEM_SCENE unreadable"),
        Err(_) => "threads = 2\n[law]\nkind = \"dem_rve\"\n".to_string(),
    };
    // A representative FEM increment (strain components up to 1e-4) from the committed state.
    batch(c, "dem_rve", &dem, 4, 1e-4, true);
}

criterion_group!(capi, benches);
criterion_main!(capi);
