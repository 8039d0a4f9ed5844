//! Long-run fuzz driver of the C boundary (see `targets.rs` for the targets and invariants).
//!
//! ```text
//! cargo run --release --example fuzz -- TARGET [EXECUTIONS] [SEED]
//! cargo run --release --example fuzz -- all 1000000 1
//! ```
//!
//! TARGET is `scene`, `load`, `sequence` or `all`. Prints the executions, the calls by returned
//! status and the wall time; exits 1 (printing the input as hex) at the first broken invariant.
//! Executions run in chunks of 50 000 (chunk c seeded with `SEED * 1000003 + c`), with a
//! progress line on stderr after each.

mod targets;

use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let target = args.first().map(String::as_str).unwrap_or("all");
    let execs: u64 = args
        .get(1)
        .map(|s| {
            s.replace('_', "")
                .parse()
                .expect("EXECUTIONS must be an integer")
        })
        .unwrap_or(1_000_000);
    let seed: u64 = args
        .get(2)
        .map(|s| s.parse().expect("SEED must be an integer"))
        .unwrap_or(1);
    let names: Vec<&str> = if target == "all" {
        targets::TARGETS.to_vec()
    } else {
        vec![target]
    };
    let fx = targets::Fixture::new();
    let mut failed = false;
    for name in names {
        let t0 = Instant::now();
        let mut stats = targets::Stats::default();
        // Chunks of CHUNK executions, chunk c from seed `seed * 1_000_003 + c`: a progress line
        // per chunk, so that a run stopped early still reports what it did.
        const CHUNK: u64 = 50_000;
        let mut r = Ok(());
        let mut c = 0;
        while stats.execs < execs && r.is_ok() {
            let n = CHUNK.min(execs - stats.execs);
            r = targets::run(
                name,
                seed.wrapping_mul(1_000_003).wrapping_add(c),
                n,
                &fx,
                &mut stats,
            );
            c += 1;
            if stats.execs < execs {
                eprintln!(
                    "  {name}: {} executions, {:.0} s, no broken invariant so far",
                    stats.execs,
                    t0.elapsed().as_secs_f64()
                );
            }
        }
        let dt = t0.elapsed().as_secs_f64();
        let statuses: Vec<String> = stats
            .by_status
            .iter()
            .enumerate()
            .filter(|(_, &c)| c > 0)
            .map(|(k, c)| {
                let name = grainmat::capi::status_info(k as u32)
                    .map(|s| s.name.to_str().unwrap_or("?"))
                    .unwrap_or("?");
                format!("{name}={c}")
            })
            .collect();
        println!(
            "target {name}: {} executions, seed {seed}, {dt:.1} s ({:.0}/s); calls by status: {}{}",
            stats.execs,
            stats.execs as f64 / dt,
            statuses.join(" "),
            if stats.validated_only > 0 {
                format!(
                    "; {} scenes only validated (packing too long)",
                    stats.validated_only
                )
            } else if stats.umat_refused > 0 {
                format!("; {} UMAT calls refused", stats.umat_refused)
            } else {
                String::new()
            }
        );
        if let Err((msg, input)) = r {
            let hex: String = input.iter().map(|b| format!("{b:02x}")).collect();
            println!(
                "INVARIANT BROKEN in {name} at execution {}: {msg}\ninput: {hex}",
                stats.execs
            );
            failed = true;
        }
    }
    if failed {
        std::process::exit(1);
    }
}
