//! The CLI tests' helpers (tests/run_cli.rs, tests/views.rs): the binary, a fresh temporary
//! folder per test process, a path as &str.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// The `rpg360` binary of this build.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_rpg360"))
}

/// An empty temporary folder `rpg360-{group}-{pid}-{name}` (removed first if left over).
pub fn tmp(group: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rpg360-{group}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}
