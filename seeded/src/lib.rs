//! Tiny seeded generators and integer hashes, with no dependencies.
//!
//! Where a crate needs a few reproducible random numbers without a full RNG
//! (test inputs, k-means++ seeding, RANSAC samples) or a well-mixed integer hash
//! (seed derivation, texture lattices), it takes them from here, so each
//! algorithm is written once:
//!
//! * [`SplitMix64`] (Steele, Lea & Flood 2014): a seeded stream of 64-bit values
//!   and the draws built on it ([`unit`](SplitMix64::unit),
//!   [`uniform`](SplitMix64::uniform), [`below`](SplitMix64::below),
//!   [`normal`](SplitMix64::normal), ...).
//! * [`XorShift64Star`] (Vigna 2016): the estimator's RANSAC sampler.
//! * [`mix64`], the SplitMix64 finalizer, and [`splitmix64`] = `mix64(x + γ)`,
//!   the first output of a stream seeded with `x`: stateless hashes.
//!
//! The simulator's noise comes from `rand_chacha` streams, not from here. The
//! numbers are part of the workspace's reproducibility: changing any formula
//! here changes results elsewhere (the tests below pin the first outputs).
#![deny(missing_docs)]

/// SplitMix64's increment `γ = 2⁶⁴/φ` (the golden ratio), odd.
pub const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// `2⁵³`: a 53-bit integer over this is a double in `[0, 1)` with every bit used.
const TWO_POW_53: f64 = (1u64 << 53) as f64;

/// The SplitMix64 finalizer (Stafford's "Mix13"): a bijective, well-mixed
/// 64-bit integer hash. `mix64(0) = 0`.
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// `mix64(x + γ)`: the first output of [`SplitMix64::new(x)`](SplitMix64::new),
/// used as a stateless hash to derive seeds and stable per-id orderings.
pub fn splitmix64(x: u64) -> u64 {
    mix64(x.wrapping_add(GOLDEN_GAMMA))
}

/// A SplitMix64 stream: the state advances by [`GOLDEN_GAMMA`] and each
/// output is [`mix64`] of the state. Every seed, zero included, is valid.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// The stream seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(GOLDEN_GAMMA);
        mix64(self.0)
    }

    /// Uniform in `[0, 1)`: the top 53 bits over `2⁵³`.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / TWO_POW_53
    }

    /// Uniform in the open `(0, 1)`: the top 53 bits plus one half, over `2⁵³`
    /// (never 0, so its logarithm is finite).
    pub fn unit_open(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / TWO_POW_53
    }

    /// Uniform in `[lo, hi)`: `lo + (hi − lo)·u`, `u` from [`unit`](Self::unit).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// An integer in `0..n` (`n > 0`), as `next_u64() mod n` (a bias of order
    /// `n/2⁶⁴`, negligible here).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }

    /// `true` with probability `p`: [`unit`](Self::unit) `< p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }

    /// A standard normal by Box–Muller: `√(−2 ln u₁) · cos(2π u₂)`, `u₁, u₂`
    /// from [`unit_open`](Self::unit_open) (two draws per normal; the sine
    /// half of the pair is not kept).
    pub fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.unit_open(), self.unit_open());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// A xorshift64* stream (Vigna 2016): shifts 12, 25, 27 on the state, output
/// the state times `0x2545_F491_4F6C_DD1D`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct XorShift64Star(u64);

impl XorShift64Star {
    /// The stream seeded with `seed`.
    ///
    /// # Panics
    /// On `seed == 0`, the one state xorshift never leaves.
    pub fn new(seed: u64) -> Self {
        assert!(seed != 0, "xorshift64* needs a non-zero seed");
        Self(seed)
    }

    /// Next 64 random bits (the low bits are the weaker ones: prefer the high ones).
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
}

#[cfg(test)]
mod tests {
    //! The expected values were printed by the implementations these replace
    //! (`metrics::testutil::Rng`, `estimator/tests/support/inputs.rs`'s
    //! `SplitMix64`, `frontend::vocabulary`'s `Rng`, `FeatureIdRetrieval::next_index`,
    //! `sim::config::splitmix64`, `render::texture::mix64`), copied verbatim into
    //! a scratch program before they were deleted.
    use super::*;

    #[test]
    fn splitmix64_stream_matches_the_old_generators() {
        let mut r = SplitMix64::new(7);
        assert_eq!(
            [r.next_u64(), r.next_u64(), r.next_u64()],
            [
                0x63CB_E1E4_5932_0DD7,
                0x044C_3CD7_F43C_661C,
                0xE698_4080_BAB1_2A02
            ]
        );
        let mut r = SplitMix64::new(42);
        assert_eq!(
            [r.next_u64(), r.next_u64()],
            [0xBDD7_3226_2FEB_6E95, 0x28EF_E333_B266_F103]
        );
        assert_eq!([r.below(1000), r.below(7)], [858, 2]);
    }

    #[test]
    fn splitmix64_draws_match_the_old_generators() {
        // metrics::testutil::Rng::uniform (open) and ::normal, seed 7.
        let mut r = SplitMix64::new(7);
        let open = [r.unit_open(), r.unit_open(), r.unit_open()];
        assert_eq!(
            open,
            [
                0.38982974839127155,
                0.016788294528156167,
                0.9007606806068835
            ]
        );
        let mut r = SplitMix64::new(7);
        let normal = [r.normal(), r.normal(), r.normal()];
        assert_eq!(
            normal,
            [
                1.3649922974572282,
                -0.3965239752538177,
                0.004498526159831532
            ]
        );
        // estimator tests' SplitMix64::uniform(lo, hi), below, chance, seed 7.
        let mut r = SplitMix64::new(7);
        let u = [
            r.uniform(-1.0, 1.0),
            r.uniform(0.05, 1.0),
            r.uniform(0.0, 1.0),
        ];
        assert_eq!(
            u,
            [
                -0.22034050321745702,
                0.06594887980174831,
                0.9007606806068834
            ]
        );
        let mut r = SplitMix64::new(7);
        assert_eq!([r.below(10), r.below(10), r.below(3)], [7, 4, 0]);
        assert_eq!(
            [r.chance(0.3), r.chance(0.6), r.chance(0.6)],
            [false, true, true]
        );
    }

    #[test]
    fn unit_and_unit_open_bounds() {
        let mut r = SplitMix64::new(0);
        for _ in 0..10_000 {
            let (u, v) = (r.unit(), r.unit_open());
            assert!((0.0..1.0).contains(&u));
            assert!(v > 0.0 && v < 1.0);
        }
    }

    #[test]
    fn xorshift64star_matches_the_retrieval_sampler() {
        // FeatureIdRetrieval::next_index(n) = (next_u64() >> 11) as usize % n,
        // seeded with GOLDEN_GAMMA.
        let mut r = XorShift64Star::new(GOLDEN_GAMMA);
        let idx: Vec<usize> = (0..8)
            .map(|_| (r.next_u64() >> 11) as usize % 1000)
            .collect();
        assert_eq!(idx, [881, 523, 897, 848, 90, 67, 165, 273]);
        let mut r = XorShift64Star::new(GOLDEN_GAMMA);
        let top: Vec<u64> = (0..4).map(|_| r.next_u64() >> 11).collect();
        assert_eq!(
            top,
            [
                0x1_B076_7C53_4429,
                0xA_9889_8F3E_3FD3,
                0x15_08BE_6840_0F41,
                0xF_ADC1_70F1_4F28
            ]
        );
    }

    #[test]
    fn hashes_match_the_old_finalizers() {
        assert_eq!(
            [splitmix64(0), splitmix64(1), splitmix64(0xDEAD_BEEF)],
            [
                0xE220_A839_7B1D_CDAF,
                0x910A_2DEC_8902_5CC1,
                0x4ADF_B90F_68C9_EB9B
            ]
        );
        assert_eq!(
            [mix64(0), mix64(1), mix64(0xDEAD_BEEF)],
            [0, 0x5692_161D_100B_05E5, 0x4E06_2702_EC92_9EEA]
        );
        // splitmix64 is the first output of the stream.
        assert_eq!(
            SplitMix64::new(0xDEAD_BEEF).next_u64(),
            splitmix64(0xDEAD_BEEF)
        );
    }
}
