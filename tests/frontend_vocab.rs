//! The shipped bag-of-words vocabulary (`frontend/vocab/orb_k10_l4.bin`) is present,
//! versioned, compact, and reproducible.
//!
//! Regenerate it (deterministic, about 1 min on 2 cores; renders the training worlds
//! `testbed::rendered::TRAINING_WORLD_SEEDS`, none of which an evaluation scenario uses):
//! `cargo test --release --test frontend_vocab -- --ignored regenerate_vocabulary`.

use frontend::{DEFAULT_VOCABULARY_PATH, Vocabulary};

#[test]
fn shipped_vocabulary_loads() {
    let v = Vocabulary::builtin().expect("frontend/vocab/orb_k10_l4.bin (see this file's header)");
    assert_eq!((v.k(), v.depth()), (10, 4));
    assert!(v.num_words() > 2000, "{} words", v.num_words());
    let bytes = std::fs::metadata(DEFAULT_VOCABULARY_PATH).unwrap().len();
    assert!(bytes < 5 * 1024 * 1024, "{bytes} bytes");
}

#[test]
#[ignore = "renders the training worlds (about 1 min); run to regenerate the shipped file"]
fn regenerate_vocabulary() {
    let path = std::path::Path::new(DEFAULT_VOCABULARY_PATH);
    let report = testbed::rendered::train_vocabulary(path).unwrap();
    eprintln!("{report:?}");
}
