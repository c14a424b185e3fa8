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
    shared_data_present(name).then(|| repo_root().join("scenarios/shared").join(format!("{name}.toml")))
}

/// The manifest `scenarios/pool/<name>.toml` (real sets added to the training pool) whose
/// data lie in `../shared/data/<folder>`, or `None` as for [`shared_manifest`].
pub fn pool_manifest(folder: &str, name: &str) -> Option<PathBuf> {
    shared_data_present(folder).then(|| repo_root().join("scenarios/pool").join(format!("{name}.toml")))
}

fn shared_data_present(folder: &str) -> bool {
    let data = repo_root().join("../shared/data").join(folder);
    if !data.is_dir() {
        eprintln!("skipping: {} not present", data.display());
    }
    data.is_dir()
}

/// embedded-io writer into a Vec (the host side of a stream run).
pub struct Sink(pub Vec<u8>);

impl embedded_io::ErrorType for Sink {
    type Error = core::convert::Infallible;
}

impl embedded_io::Write for Sink {
    fn write(&mut self, buf: &[u8]) -> Result<usize, Self::Error> {
        self.0.extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// The firmware's weights blob.
pub fn firmware_blob() -> Vec<u8> {
    std::fs::read(repo_root().join("firmware/model.dleb")).expect("firmware/model.dleb")
}

/// Runs the host's stream engine with the firmware's blob and integer network over `rover`
/// and `base` bytes: what the firmware writes to out.bin, and the counters.
pub fn host_stream_run(rover: &[u8], base: &[u8]) -> (Vec<u8>, shared_model::engine::stream::StreamSummary) {
    use shared_model::engine::{Engine, EngineConfig, IntegerNetwork, Workspace};
    let bytes = firmware_blob();
    let blob = shared_model::learned::inference::blob::Blob::parse(&bytes).expect("firmware blob");
    let mut work = Box::new(Workspace::new(IntegerNetwork::new()));
    let mut engine = Engine::new(blob, &mut work, EngineConfig::device());
    let mut out = Sink(Vec::new());
    let (mut r, mut b) = (rover, base);
    let mut streams = Box::<shared_model::engine::stream::StreamState>::default();
    let summary = shared_model::engine::stream::run(&mut streams, &mut r, Some(&mut b), &mut engine, &mut out).expect("host stream run");
    (out.0, summary)
}

/// The result frames of a stream engine's output (NMEA lines skipped).
pub fn result_frames(out: &[u8]) -> Vec<Vec<u8>> {
    use shared_model::wire::ubx::{Frame, FrameDecoder};
    let mut decoder = FrameDecoder::<4096>::new();
    let mut frames = Vec::new();
    let mut rest = out;
    while !rest.is_empty() {
        rest = &rest[decoder.push(rest)..];
        while let Some(f) = decoder.next_frame() {
            if Frame::of(f).class == shared_model::engine::frames::RESULT_CLASS {
                frames.push(f.to_vec());
            }
        }
    }
    frames
}
