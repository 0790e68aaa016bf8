//! The `trj` command-line tool: inspect meshes, import motions, build data, train, evaluate.

mod bake;
mod eval;
mod inspect;
mod motion;
mod peer;
mod plot;
mod proxy;
mod scaling;
mod sequence;
mod simplify;
mod synth;
mod train;
mod weights;

use clap::{Parser, Subcommand};

/// The command line as typed, for the records a command writes: the tool named `trj`
/// wherever it was run from (no machine's path in a committed table), an argument with
/// spaces quoted.
pub fn command_line() -> String {
    std::iter::once("trj".to_string())
        .chain(std::env::args().skip(1).map(|a| match a.contains(' ') {
            true => format!("{a:?}"),
            false => a,
        }))
        .collect::<Vec<_>>()
        .join(" ")
}

// candle allocates every intermediate tensor; glibc hands large blocks back to the system and
// faults them in again on every window, which mimalloc avoids (about 1.3x per window, see
// BENCHMARKS.md).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Temporal Residual Jacobians: rig-free motion transfer.
#[derive(Debug, Parser)]
#[command(name = "trj", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Report what a mesh looks like to the method: welding, components, Poisson error, timings.
    Inspect(inspect::Args),
    /// Import a BVH clip onto the 22-joint stick figure and report the mapping.
    Motion(motion::Args),
    /// Build the synthetic ground-truth dataset (bodies x clips) or preview it.
    Synth(synth::Args),
    /// Train the networks on a synthetic dataset.
    Train(train::Args),
    /// Measure trained models against ground truth on held-out bodies and clips.
    Eval(eval::Args),
    /// Turn a mesh sequence made elsewhere (OBJ frames and their BVH) into a ground-truth
    /// sequence file for `trj eval --sequences`.
    Sequence(sequence::Args),
    /// Animate any mesh with a clip into a glTF with morph-target animation and a PNG strip.
    Bake(bake::Args),
    /// Decimate an OBJ to a face budget, keeping its texture coordinates.
    Simplify(simplify::Args),
    /// Measure the error and cost of animating a dense body through a decimated proxy.
    Proxy(proxy::Args),
    /// Measure a window's cost against faces and against characters, with charts.
    Scaling(scaling::Args),
    /// Write one window of the networks (inputs, outputs, time) for a peer implementation.
    Peer(peer::Args),
}

fn main() -> std::process::ExitCode {
    // SAFETY: no other thread exists yet.
    unsafe { trj::runtime::threads::prefer_rayon_threads() };
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Inspect(args) => inspect::run(args),
        Command::Motion(args) => motion::run(args),
        Command::Synth(args) => synth::run(args),
        Command::Train(args) => train::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Sequence(args) => sequence::run(args),
        Command::Bake(args) => bake::run(args),
        Command::Simplify(args) => simplify::run(args),
        Command::Proxy(args) => proxy::run(args),
        Command::Peer(args) => peer::run(args),
        Command::Scaling(args) => scaling::run(args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
