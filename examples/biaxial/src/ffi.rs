//! The dlopen layer: the host sees grainmat only through its C ABI (include/grainmat.h), loaded
//! at run time with `dlopen`/`dlsym` (through `libloading`) exactly as a C FEM code would. This module and nothing else
//! in the host contains `unsafe` code.
//!
//! Ownership: [`Plugin`] owns one `gm_model` and `n` `gm_point`s and frees them on drop (points
//! first). The shared library itself is never `dlclose`d: the plugin's worker threads (rayon) may
//! outlive the last call, and unmapping their code would crash them. Thread safety: a [`Plugin`]
//! is used from one host thread; parallelism is inside `gm_update_batch`.

use crate::backend::{BatchOut, MatError, MaterialBackend};
use std::ffi::{c_char, CStr, CString};
use std::path::{Path, PathBuf};

/// Opaque `gm_model`.
#[repr(C)]
pub struct GmModel {
    _private: [u8; 0],
}
/// Opaque `gm_point`.
#[repr(C)]
pub struct GmPoint {
    _private: [u8; 0],
}

type Status = u32;
pub const GM_OK: Status = 0;
pub const GM_ERR_BUFFER_TOO_SMALL: Status = 5;

/// The `gm_status` values of include/grainmat.h, as a C host copies them from the header: code,
/// name, and whether a smaller strain increment can make the failed call succeed (the solver
/// cuts back on those and gives up on the others: retrying a host bug never helps).
pub const STATUS_TABLE: [(Status, &str, bool); 12] = [
    (0, "GM_OK", false),
    (1, "GM_ERR_NULL_ARGUMENT", false),
    (2, "GM_ERR_INVALID_SCENE", false),
    (3, "GM_ERR_INVALID_INPUT", false),
    (4, "GM_ERR_RVE_FAILURE", true),
    (5, "GM_ERR_BUFFER_TOO_SMALL", false),
    (6, "GM_ERR_VERSION_MISMATCH", false),
    (7, "GM_ERR_CORRUPT_DATA", false),
    (8, "GM_ERR_INVALID_STATE", false),
    (9, "GM_ERR_IO", false),
    (10, "GM_ERR_INTERNAL", false),
    (11, "GM_ERR_INCREMENT_TOO_LARGE", true),
];

/// Name of a status ("GM_UNKNOWN_STATUS" for a value not in the table).
pub fn status_name(status: Status) -> &'static str {
    STATUS_TABLE
        .iter()
        .find(|s| s.0 == status)
        .map_or("GM_UNKNOWN_STATUS", |s| s.1)
}

/// Can a smaller strain increment make a call that failed with `status` succeed?
pub fn status_retryable(status: Status) -> bool {
    STATUS_TABLE.iter().any(|s| s.0 == status && s.2)
}

/// The resolved `gm_*` entry points.
#[derive(Clone, Copy)]
#[allow(clippy::type_complexity)]
struct Api {
    abi_version: unsafe extern "C" fn() -> u32,
    version_string: unsafe extern "C" fn() -> *const c_char,
    model_new: unsafe extern "C" fn(*const c_char, *mut *mut GmModel) -> Status,
    model_free: unsafe extern "C" fn(*mut GmModel),
    model_state_count: unsafe extern "C" fn(*const GmModel, *mut usize) -> Status,
    state_names: unsafe extern "C" fn(*const GmModel, *mut c_char, usize, *mut usize) -> Status,
    init_point: unsafe extern "C" fn(*const GmModel, u64, *mut *mut GmPoint) -> Status,
    point_free: unsafe extern "C" fn(*mut GmPoint),
    update_batch: unsafe extern "C" fn(
        *const *mut GmPoint,
        usize,
        *const f64,
        *mut f64,
        *mut f64,
        *mut f64,
        *mut Status,
    ) -> Status,
    update_tangent:
        unsafe extern "C" fn(*mut GmPoint, *const f64, u32, *mut f64, *mut f64, *mut f64) -> Status,
    commit_batch: unsafe extern "C" fn(*const *mut GmPoint, usize) -> Status,
    revert_batch: unsafe extern "C" fn(*const *mut GmPoint, usize) -> Status,
    state: unsafe extern "C" fn(*const GmPoint, *mut f64, usize, *mut usize) -> Status,
    point_save: unsafe extern "C" fn(*const GmPoint, *mut u8, usize, *mut usize) -> Status,
    point_load: unsafe extern "C" fn(*const GmModel, *const u8, usize, *mut *mut GmPoint) -> Status,
    point_particles: unsafe extern "C" fn(*const GmPoint, *mut f64, usize, *mut usize) -> Status,
    point_contacts: unsafe extern "C" fn(*const GmPoint, *mut f64, usize, *mut usize) -> Status,
    last_error: unsafe extern "C" fn(*mut c_char, usize) -> usize,
    /// Optional (a newer entry point): `None` if the library does not export it.
    critical_band: Option<unsafe extern "C" fn(*const f64, f64, *mut f64) -> Status>,
    /// Optional (a newer entry point): one state variable of a point.
    state_value: Option<unsafe extern "C" fn(*const GmPoint, usize, *mut f64) -> Status>,
    /// Optional (a newer entry point): the scene's warnings.
    model_warnings:
        Option<unsafe extern "C" fn(*const GmModel, *mut c_char, usize, *mut usize) -> Status>,
}

/// ABI version this host was written against: the package version, encoded as the header's
/// `GM_ABI_VERSION` (major·10000 + minor·100 + patch).
pub fn expected_abi() -> u32 {
    let mut it = env!("CARGO_PKG_VERSION")
        .split(['.', '-', '+'])
        .map(|s| s.parse::<u32>().unwrap_or(0));
    let (ma, mi, pa) = (
        it.next().unwrap_or(0),
        it.next().unwrap_or(0),
        it.next().unwrap_or(0),
    );
    ma * 10000 + mi * 100 + pa
}

/// Semver compatibility of a library ABI with what the host expects: same major, and for
/// major 0 the same minor; the library's patch level may be newer.
pub fn abi_compatible(lib: u32, expected: u32) -> bool {
    let (lm, ln, lp) = (lib / 10000, (lib / 100) % 100, lib % 100);
    let (em, en, ep) = (expected / 10000, (expected / 100) % 100, expected % 100);
    if lm != em {
        return false;
    }
    if em == 0 {
        ln == en && lp >= ep
    } else {
        (ln, lp) >= (en, ep)
    }
}

/// Where the library is looked for: `--lib PATH`, else `$GRAINMAT_LIB`, else the
/// `libgrainmat.so` that this crate's build script built with the same profile
/// (`target/capi-cdylib/<profile>/libgrainmat.so`, see build.rs).
pub fn resolve_library(cli: Option<&Path>) -> PathBuf {
    if let Some(p) = cli {
        return p.to_path_buf();
    }
    if let Ok(p) = std::env::var("GRAINMAT_LIB") {
        if !p.is_empty() {
            return PathBuf::from(p);
        }
    }
    built_library()
}

/// The `libgrainmat.so` built together with this host (by build.rs).
pub fn built_library() -> PathBuf {
    PathBuf::from(env!("GM_BUILT_LIB"))
}

/// The loaded library with its symbols (never unloaded).
pub struct Library {
    api: Api,
    pub path: PathBuf,
    pub abi: u32,
    pub version: String,
}

/// Why a library could not be used.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("cannot load the grainmat library {}: {source} (building this host builds it: `cargo build --release -p grainmat-biaxial`; or pass --lib PATH / set GRAINMAT_LIB)", path.display())]
    Open {
        path: PathBuf,
        source: libloading::Error,
    },
    #[error("symbol {name} not found: {source}")]
    Symbol {
        name: &'static str,
        source: libloading::Error,
    },
    #[error("{}: gm_abi_version() = {abi}, this host expects {want} (semver-compatible)", path.display())]
    Abi { path: PathBuf, abi: u32, want: u32 },
}

/// The function pointer `F` of the symbol `name` (`None` if the library does not export it).
///
/// # Safety
/// `name` must be a function of include/grainmat.h whose C signature `F` transcribes.
unsafe fn symbol<F: Copy>(
    lib: &libloading::os::unix::Library,
    name: &'static str,
) -> Result<F, LoadError> {
    // SAFETY: the caller guarantees that `F` is the symbol's signature.
    unsafe { lib.get::<F>(name.as_bytes()) }
        .map(|s| *s)
        .map_err(|source| LoadError::Symbol { name, source })
}

impl Library {
    /// `dlopen` the library at `path`, resolve all `gm_*` symbols and check the ABI version.
    pub fn open(path: &Path) -> Result<Library, LoadError> {
        use libloading::os::unix::{Library as Dl, RTLD_LOCAL, RTLD_NOW};
        // SAFETY: loading runs the library's initializers (none in a Rust cdylib beyond the
        // standard runtime).
        let h = unsafe { Dl::open(Some(path), RTLD_NOW | RTLD_LOCAL) }.map_err(|source| {
            LoadError::Open {
                path: path.to_path_buf(),
                source,
            }
        })?;
        // SAFETY (every `symbol` call): the name is the C function of include/grainmat.h whose
        // signature the field type of `Api` transcribes.
        let api = unsafe {
            Api {
                abi_version: symbol(&h, "gm_abi_version")?,
                version_string: symbol(&h, "gm_version_string")?,
                model_new: symbol(&h, "gm_model_new")?,
                model_free: symbol(&h, "gm_model_free")?,
                model_state_count: symbol(&h, "gm_model_state_count")?,
                state_names: symbol(&h, "gm_state_names")?,
                init_point: symbol(&h, "gm_init_point")?,
                point_free: symbol(&h, "gm_point_free")?,
                update_batch: symbol(&h, "gm_update_batch")?,
                update_tangent: symbol(&h, "gm_update_tangent")?,
                commit_batch: symbol(&h, "gm_commit_batch")?,
                revert_batch: symbol(&h, "gm_revert_batch")?,
                state: symbol(&h, "gm_state")?,
                point_save: symbol(&h, "gm_point_save")?,
                point_load: symbol(&h, "gm_point_load")?,
                point_particles: symbol(&h, "gm_point_particles")?,
                point_contacts: symbol(&h, "gm_point_contacts")?,
                last_error: symbol(&h, "gm_last_error")?,
                critical_band: symbol(&h, "gm_critical_band").ok(),
                model_warnings: symbol(&h, "gm_model_warnings").ok(),
                state_value: symbol(&h, "gm_state_value").ok(),
            }
        };
        // Never dlclose (see the module comment): give up the handle without closing it.
        let _ = h.into_raw();
        // SAFETY: plain C calls without arguments; the version string is static per the ABI.
        let (abi, version) = unsafe {
            let v = (api.version_string)();
            let s = if v.is_null() {
                String::new()
            } else {
                CStr::from_ptr(v).to_string_lossy().into_owned()
            };
            ((api.abi_version)(), s)
        };
        let want = expected_abi();
        if !abi_compatible(abi, want) {
            return Err(LoadError::Abi {
                path: path.to_path_buf(),
                abi,
                want,
            });
        }
        Ok(Library {
            api,
            path: path.to_path_buf(),
            abi,
            version,
        })
    }

    /// This thread's last error message from the library.
    fn last_error(&self) -> String {
        let mut buf = vec![0u8; 1024];
        // SAFETY: buf is writable for buf.len() bytes; the library NUL-terminates.
        let need = unsafe { (self.api.last_error)(buf.as_mut_ptr() as *mut c_char, buf.len()) };
        if need > buf.len() {
            buf = vec![0u8; need];
            // SAFETY: as above with the size the library asked for.
            unsafe { (self.api.last_error)(buf.as_mut_ptr() as *mut c_char, buf.len()) };
        }
        let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
        String::from_utf8_lossy(&buf[..end]).into_owned()
    }

    fn check(&self, status: Status, what: &str) -> Result<(), MatError> {
        if status == GM_OK {
            Ok(())
        } else {
            Err(MatError {
                status,
                message: format!("{what}: {}", self.last_error()),
            })
        }
    }
}

/// A grainmat model with `n` points, used through the C ABI.
pub struct Plugin {
    lib: Library,
    model: *mut GmModel,
    points: Vec<*mut GmPoint>,
    names: Vec<String>,
    law_scene: String,
}

impl Plugin {
    /// Build the model from `scene` (TOML/JSON text of grainmat's MaterialScene) and `n` points
    /// with ids `0..n` in the model's initial state.
    pub fn new(lib: Library, scene: &str, n: usize) -> Result<Plugin, MatError> {
        let cs = CString::new(scene).map_err(|_| MatError {
            status: 3,
            message: "material scene contains NUL".into(),
        })?;
        let mut model: *mut GmModel = std::ptr::null_mut();
        // SAFETY: cs is NUL-terminated, `model` a valid out pointer.
        let st = unsafe { (lib.api.model_new)(cs.as_ptr(), &mut model) };
        lib.check(st, "gm_model_new")?;
        let mut me = Plugin {
            lib,
            model,
            points: Vec::with_capacity(n),
            names: Vec::new(),
            law_scene: scene.to_string(),
        };
        me.names = me.query_names()?;
        for id in 0..n {
            let mut p: *mut GmPoint = std::ptr::null_mut();
            // SAFETY: model is live; p a valid out pointer.
            let st = unsafe { (me.lib.api.init_point)(me.model, id as u64, &mut p) };
            me.lib.check(st, "gm_init_point")?;
            me.points.push(p);
        }
        Ok(me)
    }

    /// The scene's warnings (`gm_model_warnings`; none from a library without it).
    pub fn warnings(&self) -> Result<Vec<String>, MatError> {
        let Some(f) = self.lib.api.model_warnings else {
            return Ok(Vec::new());
        };
        let text = self.model_text(f, "gm_model_warnings")?;
        Ok(text.lines().map(str::to_owned).collect())
    }

    /// Query-then-fill for the model's `(buf, len, written)` text calls.
    fn model_text(
        &self,
        f: unsafe extern "C" fn(*const GmModel, *mut c_char, usize, *mut usize) -> Status,
        what: &str,
    ) -> Result<String, MatError> {
        let mut need = 0usize;
        // SAFETY: model live; NULL/0 is a size query as the ABI allows.
        let st = unsafe { f(self.model, std::ptr::null_mut(), 0, &mut need) };
        if st != GM_OK && st != GM_ERR_BUFFER_TOO_SMALL {
            self.lib.check(st, what)?;
        }
        let mut buf = vec![0u8; need.max(1)];
        let mut written = 0usize;
        // SAFETY: buf writable for buf.len() bytes.
        let st = unsafe {
            f(
                self.model,
                buf.as_mut_ptr() as *mut c_char,
                buf.len(),
                &mut written,
            )
        };
        self.lib.check(st, what)?;
        let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
        Ok(String::from_utf8_lossy(&buf[..end]).into_owned())
    }

    fn query_names(&self) -> Result<Vec<String>, MatError> {
        let mut count = 0usize;
        // SAFETY: model live, count a valid out pointer.
        let st = unsafe { (self.lib.api.model_state_count)(self.model, &mut count) };
        self.lib.check(st, "gm_model_state_count")?;
        let text = self.model_text(self.lib.api.state_names, "gm_state_names")?;
        let names: Vec<String> = if text.is_empty() {
            Vec::new()
        } else {
            text.split('\n').map(|s| s.to_string()).collect()
        };
        if names.len() != count {
            return Err(MatError {
                status: 0,
                message: format!(
                    "gm_state_names gave {} names but gm_model_state_count {count}",
                    names.len()
                ),
            });
        }
        Ok(names)
    }

    /// Query-then-fill helper for the `(buf, len, written)` calls that count doubles.
    fn fill_f64(
        &self,
        f: unsafe extern "C" fn(*const GmPoint, *mut f64, usize, *mut usize) -> Status,
        p: *const GmPoint,
        what: &str,
    ) -> Result<Vec<f64>, MatError> {
        let mut need = 0usize;
        // SAFETY: size query with NULL/0.
        let st = unsafe { f(p, std::ptr::null_mut(), 0, &mut need) };
        if st != GM_OK && st != GM_ERR_BUFFER_TOO_SMALL {
            self.lib.check(st, what)?;
        }
        let mut v = vec![0.0f64; need];
        if need == 0 {
            return Ok(v);
        }
        let mut written = 0usize;
        // SAFETY: v writable for `need` doubles.
        let st = unsafe { f(p, v.as_mut_ptr(), v.len(), &mut written) };
        self.lib.check(st, what)?;
        v.truncate(written);
        Ok(v)
    }

    /// Update one point with an explicit tangent kind (`gm_update_tangent`).
    pub fn update_one(
        &mut self,
        i: usize,
        dstrain: &[f64; 3],
        kind: u32,
    ) -> Result<([f64; 3], [f64; 9], f64), MatError> {
        let mut s = [0.0; 3];
        let mut d = [0.0; 9];
        let mut r = 0.0;
        // SAFETY: point live; buffers of the sizes the ABI specifies.
        let st = unsafe {
            (self.lib.api.update_tangent)(
                self.points[i],
                dstrain.as_ptr(),
                kind,
                s.as_mut_ptr(),
                d.as_mut_ptr(),
                &mut r,
            )
        };
        self.lib.check(st, "gm_update_tangent")?;
        Ok((s, d, r))
    }
}

impl Drop for Plugin {
    fn drop(&mut self) {
        // SAFETY: each pointer came from gm_init_point/gm_point_load and is freed once; the
        // model outlives its points.
        unsafe {
            for p in self.points.drain(..) {
                (self.lib.api.point_free)(p);
            }
            (self.lib.api.model_free)(self.model);
        }
    }
}

impl MaterialBackend for Plugin {
    fn describe(&self) -> String {
        format!(
            "grainmat {} (ABI {}) from {}",
            self.lib.version,
            self.lib.abi,
            self.lib.path.display()
        )
    }
    fn n_points(&self) -> usize {
        self.points.len()
    }
    fn state_names(&self) -> Vec<String> {
        self.names.clone()
    }
    fn critical_band(&self, tangent: &[f64; 9]) -> Result<[f64; 3], MatError> {
        let f = self.lib.api.critical_band.ok_or_else(|| MatError {
            status: 0,
            message: format!(
                "{} does not export gm_critical_band (an older grainmat)",
                self.lib.path.display()
            ),
        })?;
        let mut band = [0.0; 3];
        // SAFETY: 9 doubles in, room for 3 out, as the ABI specifies; a pure function.
        let st = unsafe { f(tangent.as_ptr(), 0.5, band.as_mut_ptr()) };
        self.lib.check(st, "gm_critical_band")?;
        Ok(band)
    }
    fn update_batch(&mut self, dstrain: &[[f64; 3]], out: &mut BatchOut) -> Result<(), MatError> {
        let n = self.points.len();
        assert_eq!(dstrain.len(), n);
        let mut each = vec![GM_OK; n];
        // SAFETY: `points` holds n distinct live points; dstrain/stress/tangent/step_ratio/each
        // are contiguous arrays of n×3, n×3, n×9, n, n values (`[f64; k]` has no padding).
        let st = unsafe {
            (self.lib.api.update_batch)(
                self.points.as_ptr(),
                n,
                dstrain.as_ptr() as *const f64,
                out.stress.as_mut_ptr() as *mut f64,
                out.tangent.as_mut_ptr() as *mut f64,
                out.step_ratio.as_mut_ptr(),
                each.as_mut_ptr(),
            )
        };
        if st != GM_OK {
            let bad: Vec<usize> = (0..n).filter(|&k| each[k] != GM_OK).take(5).collect();
            return Err(MatError {
                status: st,
                message: format!(
                    "gm_update_batch failed at points {bad:?}: {}",
                    self.lib.last_error()
                ),
            });
        }
        Ok(())
    }
    fn commit(&mut self) -> Result<(), MatError> {
        // SAFETY: distinct live points.
        let st = unsafe { (self.lib.api.commit_batch)(self.points.as_ptr(), self.points.len()) };
        self.lib.check(st, "gm_commit_batch")
    }
    fn revert(&mut self) -> Result<(), MatError> {
        // SAFETY: distinct live points.
        let st = unsafe { (self.lib.api.revert_batch)(self.points.as_ptr(), self.points.len()) };
        self.lib.check(st, "gm_revert_batch")
    }
    fn states(&self) -> Result<Vec<Vec<f64>>, MatError> {
        let m = self.names.len();
        let mut all = Vec::with_capacity(self.points.len());
        for &p in &self.points {
            let mut v = vec![0.0; m];
            let mut written = 0usize;
            // SAFETY: v writable for m doubles.
            let st = unsafe { (self.lib.api.state)(p, v.as_mut_ptr(), m, &mut written) };
            self.lib.check(st, "gm_state")?;
            v.truncate(written);
            all.push(v);
        }
        Ok(all)
    }
    fn state_values(&self, index: usize) -> Result<Vec<f64>, MatError> {
        let Some(f) = self.lib.api.state_value else {
            return Ok(self.states()?.iter().map(|s| s[index]).collect());
        };
        let mut all = Vec::with_capacity(self.points.len());
        for &p in &self.points {
            let mut v = 0.0;
            // SAFETY: live point; v a valid out pointer.
            let st = unsafe { f(p, index, &mut v) };
            self.lib.check(st, "gm_state_value")?;
            all.push(v);
        }
        Ok(all)
    }
    fn save(&self) -> Result<Vec<Vec<u8>>, MatError> {
        let mut all = Vec::with_capacity(self.points.len());
        for &p in &self.points {
            let mut need = 0usize;
            // SAFETY: size query with NULL/0.
            let st = unsafe { (self.lib.api.point_save)(p, std::ptr::null_mut(), 0, &mut need) };
            if st != GM_OK && st != GM_ERR_BUFFER_TOO_SMALL {
                self.lib.check(st, "gm_point_save")?;
            }
            let mut buf = vec![0u8; need];
            let mut written = 0usize;
            // SAFETY: buf writable for `need` bytes.
            let st = unsafe { (self.lib.api.point_save)(p, buf.as_mut_ptr(), need, &mut written) };
            self.lib.check(st, "gm_point_save")?;
            buf.truncate(written);
            all.push(buf);
        }
        Ok(all)
    }
    fn load(&mut self, bufs: &[Vec<u8>]) -> Result<(), MatError> {
        if bufs.len() != self.points.len() {
            return Err(MatError {
                status: 3,
                message: format!(
                    "checkpoint has {} points, the mesh {}",
                    bufs.len(),
                    self.points.len()
                ),
            });
        }
        for (k, b) in bufs.iter().enumerate() {
            let mut p: *mut GmPoint = std::ptr::null_mut();
            // SAFETY: b readable for b.len() bytes; model live; p a valid out pointer.
            let st = unsafe { (self.lib.api.point_load)(self.model, b.as_ptr(), b.len(), &mut p) };
            self.lib.check(st, "gm_point_load")?;
            // SAFETY: the old point is live and replaced exactly once.
            unsafe { (self.lib.api.point_free)(self.points[k]) };
            self.points[k] = p;
        }
        Ok(())
    }
    fn particles(&self, i: usize) -> Result<Vec<[f64; 3]>, MatError> {
        let v = self.fill_f64(
            self.lib.api.point_particles,
            self.points[i],
            "gm_point_particles",
        )?;
        Ok(v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
    }
    fn contacts(&self, i: usize) -> Result<Vec<[f64; 5]>, MatError> {
        let v = self.fill_f64(
            self.lib.api.point_contacts,
            self.points[i],
            "gm_point_contacts",
        )?;
        Ok(v.chunks_exact(5)
            .map(|c| [c[0], c[1], c[2], c[3], c[4]])
            .collect())
    }
}

impl Plugin {
    /// The material scene text this model was built from.
    pub fn scene_text(&self) -> &str {
        &self.law_scene
    }
}
