//! The one error type of ingestion: which file, which line, what is wrong.

use std::fmt;
use std::path::{Path, PathBuf};

/// A problem with an input file. `line` is 1-based; `None` for whole-file problems.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IngestError {
    /// The file.
    pub path: PathBuf,
    /// The 1-based line, when the problem has one.
    pub line: Option<usize>,
    /// What is wrong, in words.
    pub problem: String,
}

impl IngestError {
    /// An error at `line` (1-based) of `path`.
    pub fn at(path: &Path, line: usize, problem: impl Into<String>) -> Self {
        IngestError { path: path.to_path_buf(), line: Some(line), problem: problem.into() }
    }

    /// An error about the whole of `path`.
    pub fn file(path: &Path, problem: impl Into<String>) -> Self {
        IngestError { path: path.to_path_buf(), line: None, problem: problem.into() }
    }
}

impl fmt::Display for IngestError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(line) => write!(f, "{}:{}: {}", self.path.display(), line, self.problem),
            None => write!(f, "{}: {}", self.path.display(), self.problem),
        }
    }
}

impl std::error::Error for IngestError {}

/// The records a reader's `next` gives (`Ok(None)` at the end of its input) as an iterator
/// that ends after the first error, which is its last item.
pub fn until_error<T>(mut next: impl FnMut() -> Result<Option<T>, IngestError>) -> impl Iterator<Item = Result<T, IngestError>> {
    let mut failed = false;
    std::iter::from_fn(move || {
        if failed {
            return None;
        }
        let record = next();
        failed = record.is_err();
        record.transpose()
    })
}

/// What is wrong with one field, record or byte range, in words: what the crate's inner
/// parsers return. The reader that knows the file and line turns it into an [`IngestError`];
/// nothing public returns it.
pub(crate) type Problem = String;
