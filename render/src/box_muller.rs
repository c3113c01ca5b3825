//! The photometric noise's standard normals ([`crate::Photometric`]), a batch
//! at a time, with `logf` and `cosf` computed here rather than by the
//! platform's libm.
//!
//! # Why not `f32::ln` and `f32::cos`
//! They are calls into libm, one pixel at a time. With the pixel loop around
//! them they were most of the rendering CPU of a noisy camera (issue #17:
//! in a `bench pipeline` profile the loop took 16.7 % of all CPU, `cosf`
//! 6.1 %, `logf` 3.2 %; `reports/speed/README.md`). Computed here, a batch
//! of them vectorizes.
//!
//! # Why these exact operations
//! The images are quantized to 8 bits, so a one-ULP change in a noise value
//! flips some pixels of every frame and moves every rendered figure. The two
//! functions below therefore repeat, operation for operation, what glibc
//! 2.28 and later computes for `logf` and `cosf` on an x86-64 CPU with FMA
//! (its `__logf_fma` and `__cosf_fma`, which is what every rendered figure of
//! this project was produced with): the algorithms of Szabolcs Nagy's
//! `logf` and `sincosf` in ARM's optimized-routines, evaluated in `f64` with
//! the fused multiply-adds where glibc's FMA build has them, and rounded to
//! `f32` once. The constants are those tables' values. The tests check both
//! functions against `f32::ln` and `f32::cos` over every input the noise can
//! draw (2²⁴ each), and against a digest that holds on any machine.
//!
//! They are exact replicas on the inputs the noise draws, not general libm
//! functions: [`ln`] takes positive normal numbers, [`cos`] numbers in
//! `[0, 120)`.
//!
//! A side effect: the rendered noise is now the same on every machine. libm's
//! is not (glibc picks another `logf` on a CPU without FMA, and other
//! platforms have other libms).

/// `ln 2`.
const LN2: f64 = f64::from_bits(0x3fe6_2e42_fefa_39ef);
/// `logf`'s polynomial: `ln(1 + r) ≈ r + A2 r² + A1 r³ + A0 r⁴`.
const LOG_A: [f64; 3] = [
    f64::from_bits(0xbfd0_0ea3_48b8_8334),
    f64::from_bits(0x3fd5_575b_0be0_0b6a),
    f64::from_bits(0xbfdf_fffe_f20a_4123),
];
/// `logf`'s table: for each of 16 subintervals of `[0.7, 1.4)`, `1/c` and
/// `ln c` at a point `c` of it.
const LOG_TABLE: [(u64, u64); 16] = [
    (0x3ff6_61ec_79f8_f3be, 0xbfd5_7bf7_808c_aade),
    (0x3ff5_71ed_4aaf_883d, 0xbfd2_bef0_a7c0_6ddb),
    (0x3ff4_9539_f0f0_10b0, 0xbfd0_1eae_7f51_3a67),
    (0x3ff3_c995_b0b8_0385, 0xbfcb_31d8_a682_24e9),
    (0x3ff3_0d19_0c88_64a5, 0xbfc6_574f_0ac0_7758),
    (0x3ff2_5e22_7b0b_8ea0, 0xbfc1_aa2b_c79c_8100),
    (0x3ff1_bb4a_4a1a_343f, 0xbfba_4e76_ce8c_0e5e),
    (0x3ff1_2358_f08a_e5ba, 0xbfb1_973c_5a61_1ccc),
    (0x3ff0_953f_4199_00a7, 0xbfa2_52f4_38e1_0c1e),
    (0x3ff0_0000_0000_0000, 0x0000_0000_0000_0000),
    (0x3fee_608c_fd9a_47ac, 0x3faa_a5aa_5df2_5984),
    (0x3fec_a4b3_1f02_6aa0, 0x3fbc_5e53_aa36_2eb4),
    (0x3feb_2036_576a_fce6, 0x3fc5_26e5_7720_db08),
    (0x3fe9_c2d1_63a1_aa2d, 0x3fcb_c286_0d22_4770),
    (0x3fe8_86e6_0378_41ed, 0x3fd1_058b_c8a0_7ee1),
    (0x3fe7_67dc_f553_4862, 0x3fd4_0430_57b6_ee09),
];
/// The exponent offset that centres `logf`'s subintervals on 1.
const LOG_OFF: u32 = 0x3f33_0000;

/// `2²⁴ · 2/π`: `cosf`'s range reduction counts quadrants in units of 2⁻²⁴.
const HALF_PI_INV_2P24: f64 = f64::from_bits(0x4164_5f30_6dc9_c883);
/// `π/2`, rounded to `f64`.
const HALF_PI: f64 = f64::from_bits(0x3ff9_21fb_5444_2d18);
/// `cosf`'s even polynomial `C0 + C1 x² + … + C4 x⁸` for `cos x` on `[-π/4, π/4]`.
const COS_C: [f64; 5] = [
    f64::from_bits(0x3ff0_0000_0000_0000),
    f64::from_bits(0xbfdf_ffff_fd0c_621c),
    f64::from_bits(0x3fa5_5553_e106_8f19),
    f64::from_bits(0xbf56_c087_e89a_359d),
    f64::from_bits(0x3ef9_9343_027b_f8c3),
];
/// `cosf`'s odd polynomial `x + S1 x³ + S2 x⁵ + S3 x⁷` for `sin x` on `[-π/4, π/4]`.
const SIN_S: [f64; 3] = [
    f64::from_bits(0xbfc5_5554_5995_a603),
    f64::from_bits(0x3f81_1076_0523_0bc4),
    f64::from_bits(0xbf29_94eb_3774_cf24),
];

/// `x.ln()` bit for bit as glibc's `logf` computes it, for positive normal
/// `x` (the noise draws `x ∈ [2⁻²⁴, 1]`).
#[inline(always)]
pub(crate) fn ln(x: f32) -> f32 {
    let ix = x.to_bits();
    // x = 2^k · z with z in [0.7, 1.4): k and the subinterval of z from the
    // bits.
    let tmp = ix.wrapping_sub(LOG_OFF);
    let i = ((tmp >> 19) & 15) as usize;
    let k = (tmp as i32) >> 23;
    let z = f64::from(f32::from_bits(ix.wrapping_sub(tmp & 0xff80_0000)));
    let (inv_c, ln_c) = LOG_TABLE[i];
    // ln x = ln1p(z/c − 1) + ln c + k ln 2, with r = z/c − 1 exact.
    let r = z.mul_add(f64::from_bits(inv_c), -1.0);
    let y0 = f64::from(k).mul_add(LN2, f64::from_bits(ln_c));
    let r2 = r * r;
    let y = r.mul_add(LOG_A[1], LOG_A[2]);
    let y = r2.mul_add(LOG_A[0], y);
    let y = r2.mul_add(y, r + y0) as f32;
    // glibc returns an exact 0 for 1 before any of this.
    if ix == 0x3f80_0000 { 0.0 } else { y }
}

/// `y.cos()` bit for bit as glibc's `cosf` computes it, for `y ∈ [0, 120)`
/// (the noise draws `y ∈ [0, 2π)`).
#[inline(always)]
pub(crate) fn cos(y: f32) -> f32 {
    let x = f64::from(y);
    // The nearest quadrant n and the remainder x − n π/2, fused. Below 0.75
    // (where glibc skips the reduction) this gives n = 0 and x itself.
    // glibc: t = (int) (x · 2²⁴ · 2/π), n = (t + 2²³) >> 24. The same in
    // f64, where every step is exact (|t| < 2³¹) and which vectorizes.
    let t = (x * HALF_PI_INV_2P24).trunc();
    let n = ((t + f64::from(1u32 << 23)) * (1.0 / f64::from(1u32 << 24))).floor();
    let xr = (-n).mul_add(HALF_PI, x);
    // n mod 4, exactly.
    let quadrant = n - 4.0 * (n * 0.25).floor();
    let x2 = xr * xr;
    // cos(xr + n π/2) is ±cos xr for even n, ±sin xr for odd n.
    let x4 = x2 * x2;
    let c = x2.mul_add(COS_C[4], COS_C[3]).mul_add(
        x2 * x4,
        x4.mul_add(COS_C[2], x2.mul_add(COS_C[1], COS_C[0])),
    );
    let x3 = x2 * xr;
    let s = x2
        .mul_add(SIN_S[2], SIN_S[1])
        .mul_add(x2 * x3, x3.mul_add(SIN_S[0], xr));
    // glibc negates through its sign table and a second coefficient table;
    // either is an exact negation of the same result.
    let v = if quadrant == 0.0 || quadrant == 2.0 {
        c
    } else {
        s
    };
    let v = if quadrant == 1.0 || quadrant == 2.0 {
        -v
    } else {
        v
    };
    // glibc returns 1 for |y| < 2⁻¹² before any of this.
    if y.to_bits() >> 20 <= 0x397 {
        1.0
    } else {
        v as f32
    }
}

/// Words of the noise stream one standard normal takes.
pub(crate) const WORDS_PER_NORMAL: usize = 2;

/// `rand`'s `f32` from one word: its 24 high bits times 2⁻²⁴, in `[0, 1)`.
#[inline(always)]
fn unit(word: u32) -> f32 {
    // Through i32, which vectorizes and is exact below 2²⁴ as u32 is.
    ((word >> 8) as i32) as f32 * (1.0 / (1u32 << 24) as f32)
}

/// Box-Muller with `u1 ∈ (0, 1]`, `u2 ∈ [0, 1)` from two words, as
/// `Photometric` always drew its normals: `√(−2 ln u1) · cos(2π u2)`.
#[inline(always)]
fn normal(w1: u32, w2: u32) -> f32 {
    let u1 = 1.0 - unit(w1);
    let u2 = unit(w2);
    (-2.0 * ln(u1)).sqrt() * cos(std::f32::consts::TAU * u2)
}

/// `out[k]` = the standard normal of `words[2k]` and `words[2k + 1]`.
///
/// Inlined into its caller, so that it vectorizes with the caller's target
/// features (`effects::shade_row` has an AVX2 and FMA copy; without FMA each
/// `mul_add` is a call to libm's `fma`, the same value, slower).
///
/// # Panics
/// If `words.len() != 2 * out.len()`.
#[inline(always)]
pub(crate) fn normals(words: &[u32], out: &mut [f32]) {
    assert_eq!(words.len(), WORDS_PER_NORMAL * out.len());
    for (o, w) in out.iter_mut().zip(words.chunks_exact(WORDS_PER_NORMAL)) {
        *o = normal(w[0], w[1]);
    }
}

/// The normal of two words as `Photometric` drew it before this module:
/// the same Box-Muller through libm's `f32::ln` and `f32::cos` (the
/// reference of the tests here and in `effects`).
#[cfg(test)]
pub(crate) fn libm_normal(w1: u32, w2: u32) -> f32 {
    let u1 = 1.0 - unit(w1);
    let u2 = unit(w2);
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every `u1` the noise can draw: `(2²⁴ − m) 2⁻²⁴`, `m ∈ [0, 2²⁴)`.
    fn all_u1() -> impl Iterator<Item = f32> {
        (0u32..1 << 24).map(|m| 1.0 - unit(m << 8))
    }

    /// Every argument of `cos` the noise can give: `2π u2`.
    fn all_cos_args() -> impl Iterator<Item = f32> {
        (0u32..1 << 24).map(|m| std::f32::consts::TAU * unit(m << 8))
    }

    /// FNV-1a over the outputs' bits: a digest that holds on any machine.
    fn digest(values: impl Iterator<Item = f32>) -> u64 {
        values.fold(0xcbf2_9ce4_8422_2325u64, |h, v| {
            (h ^ u64::from(v.to_bits())).wrapping_mul(0x0000_0100_0000_01b3)
        })
    }

    /// Whether `f32::ln` and `f32::cos` are glibc's FMA build here (the
    /// libm every rendered figure was produced with).
    fn libm_is_glibc_fma() -> bool {
        #[cfg(all(target_arch = "x86_64", target_os = "linux", target_env = "gnu"))]
        return std::arch::is_x86_feature_detected!("fma");
        #[allow(unreachable_code)]
        false
    }

    #[test]
    fn ln_and_cos_digests_hold_on_any_machine() {
        assert_eq!(
            digest(all_u1().map(ln)),
            2_707_015_346_076_929_617,
            "ln digest"
        );
        assert_eq!(
            digest(all_cos_args().map(cos)),
            9_962_995_599_300_147_841,
            "cos digest"
        );
    }

    #[test]
    fn ln_is_glibc_logf_on_every_input_the_noise_draws() {
        if !libm_is_glibc_fma() {
            eprintln!("skipped: f32::ln is not glibc's FMA logf here (the digest test still runs)");
            return;
        }
        for u1 in all_u1() {
            assert_eq!(ln(u1).to_bits(), u1.ln().to_bits(), "ln({u1:e})");
        }
    }

    #[test]
    fn cos_is_glibc_cosf_on_every_input_the_noise_draws() {
        if !libm_is_glibc_fma() {
            eprintln!(
                "skipped: f32::cos is not glibc's FMA cosf here (the digest test still runs)"
            );
            return;
        }
        for y in all_cos_args() {
            assert_eq!(cos(y).to_bits(), y.cos().to_bits(), "cos({y:e})");
        }
        // And off the noise's grid, where the reduction's other branches are.
        for y in [
            0.0f32, 1e-30, 2.4e-4, 2.5e-4, 0.5, 0.74, 0.75, 0.785, 1.0, 3.0, 6.2, 50.0, 119.9,
        ] {
            assert_eq!(cos(y).to_bits(), y.cos().to_bits(), "cos({y:e})");
        }
    }

    #[test]
    fn normals_equal_one_normal_at_a_time_with_libm() {
        let words: Vec<u32> = (0..20_000u32)
            .map(|i| i.wrapping_mul(0x9e37_79b9) ^ (i >> 3))
            .chain([0, u32::MAX, 0xff, 0x100])
            .collect();
        if !libm_is_glibc_fma() {
            eprintln!("skipped: libm is not glibc's FMA build here (the digest test still runs)");
            return;
        }
        let mut out = vec![0.0; words.len() / 2];
        normals(&words, &mut out);
        for (k, w) in words.chunks_exact(2).enumerate() {
            assert_eq!(
                out[k].to_bits(),
                libm_normal(w[0], w[1]).to_bits(),
                "pair {k}"
            );
        }
    }
}
