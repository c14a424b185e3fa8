//! Helpers of the system tests: where the shipped and the shared data are.

use std::path::PathBuf;

/// The repository root.
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A manifest shipped under `data/`.
pub fn shipped_manifest(name: &str) -> PathBuf {
    repo_root().join("data").join(name).join("scenario.toml")
}

/// The manifest of a shared data set (`scenarios/shared/<name>.toml`), or `None` when
/// `../shared/data` is not beside the repository (a fresh clone): tests that need it then
/// print why they did nothing.
pub fn shared_manifest(name: &str) -> Option<PathBuf> {
    let data = repo_root().join("../shared/data");
    if !data.join(name).is_dir() {
        eprintln!("skipping: {} not present", data.join(name).display());
        return None;
    }
    Some(repo_root().join("scenarios/shared").join(format!("{name}.toml")))
}
