//! The bag-of-words vocabulary: the repository's copy loaded once
//! ([`default_vocabulary`]), and how it was made ([`train_vocabulary`]).

use std::sync::Arc;
use std::time::Instant;

use frontend::{KeyframeDatabase, Vocabulary};
use serde::Serialize;

use super::RenderedOptions;
use super::source::{RenderedSource, gray};
use crate::runner;
use crate::scenario::Scenario;

/// The default vocabulary, loaded once.
///
/// # Errors
/// The file is missing (run `train_vocabulary`) or corrupt.
pub fn default_vocabulary() -> anyhow::Result<Arc<Vocabulary>> {
    static VOCAB: std::sync::OnceLock<Result<Arc<Vocabulary>, String>> = std::sync::OnceLock::new();
    VOCAB
        .get_or_init(|| {
            Vocabulary::builtin()
                .map(Arc::new)
                .map_err(|e| e.to_string())
        })
        .clone()
        .map_err(anyhow::Error::msg)
}

/// Training worlds: the `room` layout with world seeds and sizes that no evaluation
/// scenario uses (quick_loop 1, vicon_loops 11, lookalike_rooms 21), flown with
/// quick_loop's trajectory scaled to the room.
pub const TRAINING_WORLD_SEEDS: [u64; 8] = [101, 102, 103, 104, 105, 106, 107, 108];

/// What [`train_vocabulary`] did.
#[derive(Clone, Debug, Serialize)]
pub struct VocabularyTraining {
    /// Training images.
    pub images: usize,
    /// Descriptors.
    pub descriptors: usize,
    /// Words.
    pub words: usize,
    /// File size (bytes).
    pub bytes: usize,
    /// Wall time (s).
    pub wall_s: f64,
}

/// Trains the k = 10, depth = 4 vocabulary on images rendered in the
/// [`TRAINING_WORLD_SEEDS`] worlds (every 10th frame of 2 laps each, 300 FAST + ORB per
/// image, as a keyframe is described), deterministically (fixed seeds; k-means++ seed
/// 0x5eed), and writes it to `out` (the repository's copy:
/// [`frontend::DEFAULT_VOCABULARY_PATH`]).
///
/// # Errors
/// Renderer, front-end or I/O failures.
pub fn train_vocabulary(out: &std::path::Path) -> anyhow::Result<VocabularyTraining> {
    let start = Instant::now();
    let base = Scenario::builtin();
    let calib = runner::calibration_from_scenario(&base);
    let cfg = frontend::DatabaseConfig::default();
    let mut describer = {
        // A database without a vocabulary is enough to describe images.
        let dummy = Arc::new(Vocabulary::train(
            &[vec![frontend::Descriptor::default(); 2]],
            2,
            1,
            0,
        )?);
        KeyframeDatabase::new(cfg, dummy, &calib.cameras[0])?
    };
    let mut images: Vec<Vec<frontend::Descriptor>> = Vec::new();
    for (i, &seed) in TRAINING_WORLD_SEEDS.iter().enumerate() {
        let mut data = runner::simulate(&training_scenario(&base, i, seed), 0)?;
        data.frames = data.frames.into_iter().step_by(10).collect();
        let options = RenderedOptions::default();
        for f in RenderedSource::start(&data, &options)? {
            let f = f?;
            let img = gray(f.frame.images.into_iter().next().expect("one camera"));
            let (_, d) = describer.describe_image(&img)?;
            images.push(d);
        }
    }
    let vocab = Vocabulary::train(&images, 10, 4, 0x5eed)?;
    vocab.save(out)?;
    Ok(VocabularyTraining {
        images: images.len(),
        descriptors: images.iter().map(|v| v.len()).sum(),
        words: vocab.num_words(),
        bytes: vocab.to_bytes().len(),
        wall_s: start.elapsed().as_secs_f64(),
    })
}

/// The `i`-th training world (world seed `seed`): `base` with more clutter and a room
/// (and trajectory) up to 20 % larger, two laps.
fn training_scenario(base: &Scenario, i: usize, seed: u64) -> Scenario {
    let mut sc = base.clone();
    sc.name = format!("vocab_training_{seed}");
    sc.seeds.world = seed;
    sc.seeds.trajectory = seed + 1000;
    sc.world.clutter_count = 10 + 2 * i;
    let scale = 1.0 + 0.1 * (i % 3) as f64;
    sc.world.size_m = [8.0 * scale, 6.0 * scale, 3.0];
    for w in &mut sc.trajectory.waypoints {
        w[0] *= scale;
        w[1] *= scale;
    }
    sc.trajectory.laps = 2;
    sc.world.landmark_count = 200;
    sc
}
