//! The `rpg360` command line: the native front end over the same library the web page uses.
//!
//! Subcommands and flags are a public interface (scripts depend on them): keep them stable.

#[cfg(not(target_arch = "wasm32"))]
mod cli;

#[cfg(not(target_arch = "wasm32"))]
fn main() -> std::process::ExitCode {
    cli::main()
}

// The CLI is native only; the wasm build of this target exists so that
// `cargo clippy --all-targets --target wasm32-unknown-unknown` covers the workspace.
#[cfg(target_arch = "wasm32")]
fn main() {}
