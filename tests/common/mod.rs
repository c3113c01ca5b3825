//! Shared by the integration tests (each includes it with `mod common;`).

use std::path::Path;

use testbed::scenario::Scenario;

/// The shipped scenario `scenarios/<name>.toml`; panics with the loader's
/// message (file, field or line) if it does not load.
pub fn scenario(name: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios")
        .join(format!("{name}.toml"));
    Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"))
}
