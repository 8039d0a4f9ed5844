//! The `biaxial` command: the paper's multiscale biaxial compression test through the grainmat
//! C ABI (the host is the `biaxial` library of this crate). Usage and definitions:
//! docs/biaxial-host.md.
//!
//! ```text
//! cargo run --release --bin biaxial -- [SCENE.toml] [--preset NAME] [--out DIR] [--lib PATH] [--json] [--quiet] [--resume]
//! ```

use biaxial::{run, scene};
use clap::Parser;
use std::path::PathBuf;

/// Default preset when neither a scene file nor --preset is given.
const DEFAULT_PRESET: &str = "fast-switch";

#[derive(Parser, Debug)]
#[command(
    name = "biaxial",
    about = "Multiscale FEM×DEM biaxial test through the grainmat C ABI"
)]
struct Cli {
    /// Scene TOML file (default: the preset).
    scene: Option<PathBuf>,
    /// Built-in preset: fast-switch (default), fast, fast-seeded, fast-imperfect, fine-imperfect, paper-2013, paper-fast, balanced, accurate, quick, elastic, drucker-prager.
    #[arg(long)]
    preset: Option<String>,
    /// Output folder (default: out/biaxial-<preset or scene name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Path of libgrainmat.so (default: $GRAINMAT_LIB, else the one built with this host, target/capi-cdylib/<profile>/).
    #[arg(long)]
    lib: Option<PathBuf>,
    /// Print summary.json as the last line of standard output.
    #[arg(long)]
    json: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Continue from <out>/checkpoint.bin.
    #[arg(long)]
    resume: bool,
    /// Stop after this many increments in total, as if interrupted (for testing --resume).
    #[arg(long, hide = true)]
    stop_after: Option<usize>,
    /// Print the Newton residuals of every iteration to standard error.
    #[arg(long)]
    verbose: bool,
    /// Use the host's own linear elasticity instead of the plugin (development cross-check).
    #[arg(long)]
    builtin_elastic: bool,
    /// Print the text of a preset and exit.
    #[arg(long)]
    print_preset: Option<String>,
}

fn main() {
    let cli = Cli::parse();
    if let Some(p) = &cli.print_preset {
        match scene::preset(p) {
            Ok(t) => {
                print!("{t}");
                return;
            }
            Err(e) => {
                eprintln!("error: {e}");
                std::process::exit(2);
            }
        }
    }
    let (text, name) = match (&cli.scene, &cli.preset) {
        (Some(_), Some(_)) => {
            eprintln!("error: give either a scene file or --preset, not both");
            std::process::exit(2);
        }
        (Some(path), None) => match std::fs::read_to_string(path) {
            Ok(t) => (
                t,
                path.file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default(),
            ),
            Err(e) => {
                eprintln!("error: {}: {e}", path.display());
                std::process::exit(2);
            }
        },
        (None, p) => {
            let name = p.clone().unwrap_or_else(|| DEFAULT_PRESET.to_string());
            match scene::preset(&name) {
                Ok(t) => (t.to_string(), name),
                Err(e) => {
                    eprintln!("error: {e}");
                    std::process::exit(2);
                }
            }
        }
    };
    let opts = run::Options {
        out: cli
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from(format!("out/biaxial-{name}"))),
        lib: cli.lib.clone(),
        quiet: cli.quiet,
        resume: cli.resume,
        stop_after: cli.stop_after,
        verbose: cli.verbose,
    };
    let result = if cli.builtin_elastic {
        scene::Scene::from_toml(&text)
            .map_err(Into::into)
            .and_then(|s| run::builtin_elastic(&s).and_then(|b| run::run_with(&text, &s, &opts, b)))
    } else {
        run::run(&text, &opts)
    };
    match result {
        Ok(r) => {
            if !cli.quiet {
                eprintln!("{}", serde_json::to_string_pretty(&r.summary).unwrap());
                eprintln!("outputs in {}", opts.out.display());
            }
            if cli.json {
                println!("{}", serde_json::to_string(&r.summary).unwrap());
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
