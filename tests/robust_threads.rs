//! The threaded C tests under ThreadSanitizer (and `tests/c/threads_batch.c`, batch calls from
//! several host threads on one model while fresh threads update single points, also plainly and
//! under ASan/UBSan).
//!
//! Scope of the TSan run: the C programs are instrumented; the Rust library is not (stable Rust
//! has no `-Zsanitizer=thread`, and no nightly toolchain is installed here). TSan therefore
//! checks every access of the C host — its buffers handed to and returned by the library from
//! several threads — and the pthread/futex synchronization it intercepts, but not the accesses
//! made inside the library itself. When the compiler cannot build and run a `-fsanitize=thread`
//! program the TSan part prints a LOUD message and is skipped (fails under `CI`).

use std::path::{Path, PathBuf};
use std::process::Command;

#[path = "support/cdylib.rs"]
mod cdylib;
use cdylib::{lib_dir, root};

fn cc() -> String {
    std::env::var("CC").unwrap_or_else(|_| "cc".to_string())
}

fn build_dir() -> PathBuf {
    let d = lib_dir().join("robust-threads");
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn compile(src: &str, flags: &[&str], tag: &str) -> PathBuf {
    let name = Path::new(src)
        .file_stem()
        .unwrap()
        .to_string_lossy()
        .to_string();
    let exe = build_dir().join(format!("{name}-{tag}"));
    let out = Command::new(cc())
        .args([
            "-std=c11",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
            "-O1",
            "-g",
        ])
        .args(flags)
        .arg("-I")
        .arg(root().join("include"))
        .arg("-I")
        .arg(root().join("tests/c"))
        .arg(root().join(src))
        .arg("-o")
        .arg(&exe)
        .arg("-L")
        .arg(lib_dir())
        .arg(format!("-Wl,-rpath,{}", lib_dir().display()))
        .args(["-lgrainmat", "-lpthread", "-lm"])
        .output()
        .expect("cannot run the C compiler");
    assert!(
        out.status.success(),
        "compiling {src} ({tag}) failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    exe
}

fn run(exe: &Path, env: &[(&str, &str)]) -> String {
    let mut cmd = Command::new(exe);
    cmd.env_remove("LD_LIBRARY_PATH");
    for (k, v) in env {
        cmd.env(k, v);
    }
    let out = cmd.output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(
        out.status.success() && !stderr.contains("WARNING: ThreadSanitizer"),
        "{} failed ({}):\nstdout:\n{stdout}\nstderr:\n{stderr}",
        exe.display(),
        out.status
    );
    stdout
}

const TSAN: [&str; 2] = ["-fsanitize=thread", "-fno-omit-frame-pointer"];

/// TSan options: stop at the first report; `tests/c/tsan.supp` ignores the interceptor calls
/// made from inside the uninstrumented library (see there).
fn tsan_options() -> String {
    format!(
        "halt_on_error=1 second_deadlock_stack=1 suppressions={}",
        root().join("tests/c/tsan.supp").display()
    )
}

fn tsan_works() -> bool {
    let dir = build_dir();
    let src = dir.join("tsan_probe.c");
    std::fs::write(
        &src,
        "#include <pthread.h>\nstatic void *f(void *a) { return a; }\nint main(void) { pthread_t t; pthread_create(&t, 0, f, 0); pthread_join(t, 0); return 0; }\n",
    )
    .unwrap();
    let exe = dir.join("tsan_probe");
    let built = Command::new(cc())
        .args(TSAN)
        .arg(&src)
        .arg("-o")
        .arg(&exe)
        .arg("-lpthread")
        .status()
        .is_ok_and(|s| s.success());
    built
        && Command::new(&exe)
            .env("TSAN_OPTIONS", tsan_options())
            .status()
            .is_ok_and(|s| s.success())
}

#[test]
fn batch_calls_from_several_host_threads_match_the_sequential_run() {
    let out = run(&compile("tests/c/threads_batch.c", &[], "plain"), &[]);
    assert!(out.contains("threads_batch: all checks passed"), "{out}");
    let asan = [
        "-fsanitize=address,undefined",
        "-fno-omit-frame-pointer",
        "-fno-sanitize-recover=all",
    ];
    let out = run(
        &compile("tests/c/threads_batch.c", &asan, "asan"),
        &[("ASAN_OPTIONS", "detect_leaks=1")],
    );
    assert!(out.contains("threads_batch: all checks passed"), "{out}");
}

#[test]
fn threaded_c_tests_are_clean_under_thread_sanitizer() {
    if !tsan_works() {
        let msg = format!(
            "SKIPPED ({} cannot build and run -fsanitize=thread programs here)",
            cc()
        );
        assert!(std::env::var_os("CI").is_none(), "{msg}");
        eprintln!("{msg}");
        return;
    }
    for (src, done) in [
        ("tests/c/threads.c", "threads: all checks passed"),
        (
            "tests/c/threads_batch.c",
            "threads_batch: all checks passed",
        ),
        ("tests/c/batch.c", "batch digest"),
    ] {
        let exe = compile(src, &TSAN, "tsan");
        for threads in ["1", "3"] {
            let out = run(
                &exe,
                &[
                    ("TSAN_OPTIONS", &tsan_options()),
                    ("GM_NUM_THREADS", threads),
                ],
            );
            assert!(out.contains(done), "{src}: {out}");
        }
    }
    // The canary: a real race of the C host on its own buffer around library calls is still
    // reported with these options and suppressions.
    let src = build_dir().join("tsan_canary.c");
    std::fs::write(
        &src,
        r#"#include <pthread.h>
#include "grainmat.h"
static double shared[3];
static void *f(void *a) {
    (void)a;
    double t[9] = {2e8, 1e8, 0, 1e8, 2e8, 0, 0, 0, 5e7}, band[3];
    for (int k = 0; k < 1000; k++) shared[k % 3] += 1.0; /* unsynchronized on purpose */
    (void)gm_critical_band(t, 10.0, band);
    return 0;
}
int main(void) {
    pthread_t a, b;
    pthread_create(&a, 0, f, 0);
    pthread_create(&b, 0, f, 0);
    pthread_join(a, 0);
    pthread_join(b, 0);
    return shared[0] > 0 ? 0 : 1;
}
"#,
    )
    .unwrap();
    let exe = build_dir().join("tsan_canary");
    let ok = Command::new(cc())
        .args(TSAN)
        .arg("-I")
        .arg(root().join("include"))
        .arg(&src)
        .arg("-o")
        .arg(&exe)
        .arg("-L")
        .arg(lib_dir())
        .arg(format!("-Wl,-rpath,{}", lib_dir().display()))
        .args(["-lgrainmat", "-lpthread"])
        .status()
        .unwrap();
    assert!(ok.success());
    let out = Command::new(&exe)
        .env_remove("LD_LIBRARY_PATH")
        .env("TSAN_OPTIONS", tsan_options())
        .output()
        .unwrap();
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("ThreadSanitizer: data race"),
        "TSan missed the canary race: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}
