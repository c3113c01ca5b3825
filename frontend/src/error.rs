//! The front end's error type.

/// A front-end failure. Ordinary bad input (a blank image, too few points for a geometric
/// check) is not an error: it yields fewer tracks or no loop match.
#[derive(Debug, thiserror::Error)]
pub enum FrontendError {
    /// An OpenCV call failed.
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
    /// The number or size of the images does not match the configured cameras.
    #[error("camera {camera}: {reason}")]
    BadImage {
        /// Camera index.
        camera: usize,
        /// What was wrong.
        reason: String,
    },
    /// A vocabulary file could not be read or is malformed.
    #[error("vocabulary {path}: {reason}")]
    Vocabulary {
        /// File path (or `<bytes>`).
        path: String,
        /// What was wrong.
        reason: String,
    },
    /// Configuration value out of range.
    #[error("front-end config `{field}`: {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// Why it is invalid.
        reason: String,
    },
}
