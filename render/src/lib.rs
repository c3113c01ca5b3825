//! render crate (in progress).
