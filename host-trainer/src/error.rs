//! The one error type of training and export: what failed, and the file when there is one.

use std::fmt;
use std::path::{Path, PathBuf};

/// Why a training run or an export stopped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TrainError {
    /// A file or folder could not be read or written, or does not hold what it should
    /// (configuration, checkpoint, model).
    File {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong, in words.
        problem: String,
    },
    /// The run cannot start or go on as asked: route, data, architecture, a graph without
    /// gradient.
    Setup(String),
    /// The trained model does not make a weights blob (missing parameter, scale out of range).
    Export(String),
    /// A training worker thread panicked.
    Worker,
}

impl TrainError {
    /// A problem with `path`.
    pub fn file(path: &Path, problem: impl fmt::Display) -> Self {
        TrainError::File { path: path.to_path_buf(), problem: problem.to_string() }
    }
}

impl fmt::Display for TrainError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TrainError::File { path, problem } => write!(f, "{}: {problem}", path.display()),
            TrainError::Setup(problem) => f.write_str(problem),
            TrainError::Export(problem) => write!(f, "export: {problem}"),
            TrainError::Worker => f.write_str("a training worker thread panicked"),
        }
    }
}

impl std::error::Error for TrainError {}
