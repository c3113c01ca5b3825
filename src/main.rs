//! `testbed` command line (in progress).
fn main() {}
