//! The one error type of the metrics module.

use std::path::PathBuf;

use super::nees::CovBlock;

/// Everything that can go wrong while reading, associating, aligning or scoring
/// trajectories. Every variant names the file/line, the parameter or the
/// timestamp involved; no function of this module panics on bad input.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    /// Opening, reading, writing, syncing or renaming a file failed.
    #[error("{path}: I/O error: {source}", path = path.display())]
    Io {
        /// The file involved.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A data line has the wrong number of whitespace-separated fields.
    #[error("{path}:{line}: expected {expected} fields, found {found}", path = path.display())]
    FieldCount {
        /// The file involved.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What was expected, e.g. `"8"` or `"8 or 20"`.
        expected: &'static str,
        /// How many fields the line has.
        found: usize,
    },
    /// A field is not a (finite) number.
    #[error(
        "{path}:{line}: field {field} ({name}) `{text}` is not a finite number",
        path = path.display()
    )]
    ParseField {
        /// The file involved.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// 1-based field index within the line.
        field: usize,
        /// Column name, e.g. `"qw"`.
        name: &'static str,
        /// The offending text.
        text: String,
    },
    /// The quaternion of a line is far from unit norm.
    #[error(
        "{path}:{line}: quaternion norm {norm} is not within {tolerance} of 1",
        path = path.display()
    )]
    BadQuaternion {
        /// The file involved.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// Norm of `(qx, qy, qz, qw)` as read.
        norm: f64,
        /// Accepted deviation from 1.
        tolerance: f64,
    },
    /// Timestamps in a file are not strictly increasing.
    #[error(
        "{path}:{line}: timestamp {t_ns} ns is not after the previous one ({prev_ns} ns)",
        path = path.display()
    )]
    FileTimeOrder {
        /// The file involved.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// Timestamp on this line.
        t_ns: i64,
        /// Timestamp on the previous data line.
        prev_ns: i64,
    },
    /// A file has no data lines.
    #[error("{path}: no poses in file", path = path.display())]
    EmptyFile {
        /// The file involved.
        path: PathBuf,
    },
    /// An in-memory trajectory is not strictly increasing in time.
    #[error("{which} trajectory: timestamp at index {index} is not after the previous one")]
    UnsortedTimestamps {
        /// Which input (`"estimate"`, `"ground truth"`, `"run 3"`…).
        which: String,
        /// Index of the first offending sample.
        index: usize,
    },
    /// A value handed in is NaN or infinite.
    #[error("non-finite {what} at t = {t_ns} ns")]
    NonFinite {
        /// What was non-finite.
        what: &'static str,
        /// Timestamp of the sample.
        t_ns: i64,
    },
    /// Too few samples for the requested computation.
    #[error("{what}: {found} samples, need at least {min}")]
    TooFewSamples {
        /// The computation.
        what: &'static str,
        /// How many samples were available.
        found: usize,
        /// How many are needed.
        min: usize,
    },
    /// Two slices that must be parallel have different lengths.
    #[error("length mismatch: {what} ({left} vs {right})")]
    LengthMismatch {
        /// Which slices.
        what: &'static str,
        /// Length of the first.
        left: usize,
        /// Length of the second.
        right: usize,
    },
    /// The points do not constrain the requested alignment.
    #[error("degenerate alignment ({method}): {reason}")]
    DegenerateAlignment {
        /// Alignment method name.
        method: &'static str,
        /// Why it is degenerate.
        reason: &'static str,
    },
    /// A 3×3 covariance block is not symmetric positive definite.
    #[error("{block:?} covariance block at t = {t_ns} ns is not positive definite")]
    NotPositiveDefinite {
        /// Timestamp of the sample.
        t_ns: i64,
        /// Which block.
        block: CovBlock,
    },
    /// A parameter is out of its domain.
    #[error("invalid parameter {name} = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name, as in the config struct.
        name: &'static str,
        /// Its value, formatted.
        value: String,
        /// What is required.
        reason: &'static str,
    },
    /// Monte-Carlo runs share no timestamp.
    #[error("the {runs} Monte-Carlo runs have no timestamp in common")]
    NoCommonTimestamps {
        /// Number of runs.
        runs: usize,
    },
    /// An external tool (evo) failed or printed something unexpected.
    #[error("external command `{command}` failed: {detail}")]
    External {
        /// The command line.
        command: String,
        /// Exit status / stderr / parse failure.
        detail: String,
    },
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, MetricsError>;
