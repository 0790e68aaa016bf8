//! The live demo (not built yet: it arrives with the demo issue). Until then this binary says
//! so and exits with a failure code rather than pretending to show anything.

fn main() -> std::process::ExitCode {
    eprintln!(
        "trj-demo: the live demo is not implemented yet; see the README for what works today"
    );
    std::process::ExitCode::from(2)
}
