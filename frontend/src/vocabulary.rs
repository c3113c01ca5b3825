//! A bag-of-binary-words vocabulary in the style of DBoW2 (Gálvez-López & Tardós 2012),
//! written here from the paper's description.
//!
//! * **Tree.** Hierarchical k-medians over 256-bit descriptors: the training set is
//!   split into `k` clusters (k-means++ seeding on Hamming distance, then alternating
//!   assignment and a per-bit majority vote, which is the median under the Hamming
//!   metric), each cluster again, `depth` levels deep. The leaves are the words
//!   (≤ `k^depth`). A node with ≤ `k` descriptors gets one leaf per descriptor.
//! * **Weights.** tf-idf: `idf_i = ln(N / n_i)` with `N` training images and `n_i` of
//!   them containing word `i`; an image's vector is `v_i = (count_i / n) · idf_i`,
//!   L1-normalized.
//! * **Score.** DBoW2's L1 score `s(v, w) = 1 − ½‖v − w‖₁ = Σ_i min(v_i, w_i)` for
//!   L1-normalized non-negative vectors, in `[0, 1]`; computed over an inverted index in
//!   [`crate::database`].
//!
//! # File format (version 1, little-endian)
//! `b"SMVOCAB\0"`, `u32` version, `u32 k`, `u32 depth`, `u32` node count, `u32` word
//! count, then per node (breadth-first, root first): 32 descriptor bytes, `u32` first
//! child (0 = leaf), `u8` child count, `u32` word id (`u32::MAX` for inner nodes), `f32`
//! idf; then a `u64` FNV-1a hash of everything before it.

use std::path::Path;

use seeded::SplitMix64;

use crate::error::FrontendError;
use crate::features::Descriptor;

const MAGIC: &[u8; 8] = b"SMVOCAB\0";
/// Version of the file format written by [`Vocabulary::to_bytes`].
pub const VOCAB_FORMAT_VERSION: u32 = 1;
const NODE_BYTES: usize = 32 + 4 + 1 + 4 + 4;

#[derive(Clone, Debug, PartialEq)]
struct Node {
    descriptor: Descriptor,
    first_child: u32,
    children: u8,
    word: u32,
    idf: f32,
}

/// A sparse bag-of-words vector: `(word, weight)` sorted by word, weights L1-normalized.
pub type BowVector = Vec<(u32, f32)>;

/// The vocabulary tree (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct Vocabulary {
    k: u32,
    depth: u32,
    nodes: Vec<Node>,
    num_words: u32,
}

/// Per-bit majority of a set of descriptors (the Hamming median).
fn majority(descs: &[Descriptor], members: &[usize]) -> Descriptor {
    let mut counts = [0u32; 256];
    for &m in members {
        let d = &descs[m];
        for (w, word) in d.0.iter().enumerate() {
            let mut x = *word;
            while x != 0 {
                let b = x.trailing_zeros() as usize;
                counts[w * 64 + b] += 1;
                x &= x - 1;
            }
        }
    }
    let half = members.len() as u32;
    let mut out = [0u64; 4];
    for (i, &c) in counts.iter().enumerate() {
        if 2 * c > half {
            out[i / 64] |= 1 << (i % 64);
        }
    }
    Descriptor(out)
}

/// k-medians of `members` into at most `k` clusters; returns (centre, members) pairs.
fn k_medians(
    descs: &[Descriptor],
    members: &[usize],
    k: usize,
    rng: &mut SplitMix64,
    iterations: usize,
) -> Vec<(Descriptor, Vec<usize>)> {
    // k-means++ seeding on squared Hamming distance.
    let mut centres: Vec<Descriptor> = vec![descs[members[rng.below(members.len())]]];
    let mut d2: Vec<u64> = members
        .iter()
        .map(|&m| (descs[m].distance(&centres[0]) as u64).pow(2))
        .collect();
    while centres.len() < k {
        let total: u64 = d2.iter().sum();
        if total == 0 {
            break;
        }
        let mut r = rng.next_u64() % total;
        let mut pick = 0;
        for (i, &d) in d2.iter().enumerate() {
            if r < d {
                pick = i;
                break;
            }
            r -= d;
        }
        let c = descs[members[pick]];
        centres.push(c);
        for (i, &m) in members.iter().enumerate() {
            d2[i] = d2[i].min((descs[m].distance(&c) as u64).pow(2));
        }
    }
    let mut assign = vec![usize::MAX; members.len()];
    for _ in 0..iterations {
        let mut changed = false;
        for (i, &m) in members.iter().enumerate() {
            let best = (0..centres.len())
                .min_by_key(|&c| (descs[m].distance(&centres[c]), c))
                .expect("at least one centre");
            if assign[i] != best {
                assign[i] = best;
                changed = true;
            }
        }
        if !changed {
            break;
        }
        for (c, centre) in centres.iter_mut().enumerate() {
            let ms: Vec<usize> = members
                .iter()
                .zip(&assign)
                .filter(|(_, a)| **a == c)
                .map(|(m, _)| *m)
                .collect();
            if !ms.is_empty() {
                *centre = majority(descs, &ms);
            }
        }
    }
    let mut groups: Vec<(Descriptor, Vec<usize>)> =
        centres.iter().map(|c| (*c, Vec::new())).collect();
    for (i, &m) in members.iter().enumerate() {
        groups[assign[i]].1.push(m);
    }
    groups.retain(|g| !g.1.is_empty());
    groups
}

fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

impl Vocabulary {
    /// Train on the descriptors of `images` (one `Vec` per training image), branching
    /// factor `k`, `depth` levels, seeded k-means++ (deterministic).
    ///
    /// # Errors
    /// `k < 2`, `depth == 0`, or no descriptors.
    pub fn train(
        images: &[Vec<Descriptor>],
        k: u32,
        depth: u32,
        seed: u64,
    ) -> Result<Self, FrontendError> {
        if !(2..=255).contains(&k) || depth == 0 {
            return Err(FrontendError::Config {
                field: "vocabulary",
                reason: format!("k = {k} (2..=255), depth = {depth} (≥ 1)"),
            });
        }
        let descs: Vec<Descriptor> = images.iter().flatten().copied().collect();
        let image_of: Vec<usize> = images
            .iter()
            .enumerate()
            .flat_map(|(i, v)| std::iter::repeat_n(i, v.len()))
            .collect();
        if descs.is_empty() {
            return Err(FrontendError::Config {
                field: "vocabulary",
                reason: "no training descriptors".into(),
            });
        }
        let mut rng = SplitMix64::new(seed);
        let mut nodes = vec![Node {
            descriptor: Descriptor::default(),
            first_child: 0,
            children: 0,
            word: u32::MAX,
            idf: 0.0,
        }];
        // Breadth-first: (node index, members, level).
        let mut queue = std::collections::VecDeque::new();
        queue.push_back((0usize, (0..descs.len()).collect::<Vec<usize>>(), 0u32));
        let mut leaf_members: Vec<Vec<usize>> = Vec::new();
        while let Some((node, members, level)) = queue.pop_front() {
            if level == depth || members.len() <= 1 {
                nodes[node].word = leaf_members.len() as u32;
                leaf_members.push(members);
                continue;
            }
            let groups: Vec<(Descriptor, Vec<usize>)> = if members.len() <= k as usize {
                members.iter().map(|&m| (descs[m], vec![m])).collect()
            } else {
                k_medians(&descs, &members, k as usize, &mut rng, 15)
            };
            if groups.len() <= 1 {
                nodes[node].word = leaf_members.len() as u32;
                leaf_members.push(members);
                continue;
            }
            nodes[node].first_child = nodes.len() as u32;
            nodes[node].children = groups.len() as u8;
            for (c, ms) in groups {
                nodes.push(Node {
                    descriptor: c,
                    first_child: 0,
                    children: 0,
                    word: u32::MAX,
                    idf: 0.0,
                });
                queue.push_back((nodes.len() - 1, ms, level + 1));
            }
        }
        let n_images = images.len().max(1) as f64;
        let word_node: Vec<usize> = {
            let mut v = vec![0; leaf_members.len()];
            for (i, n) in nodes.iter().enumerate() {
                if n.word != u32::MAX {
                    v[n.word as usize] = i;
                }
            }
            v
        };
        for (w, ms) in leaf_members.iter().enumerate() {
            let mut imgs: Vec<usize> = ms.iter().map(|&m| image_of[m]).collect();
            imgs.sort_unstable();
            imgs.dedup();
            nodes[word_node[w]].idf = (n_images / imgs.len().max(1) as f64).ln() as f32;
        }
        Ok(Self {
            k,
            depth,
            num_words: leaf_members.len() as u32,
            nodes,
        })
    }

    /// Branching factor.
    pub fn k(&self) -> u32 {
        self.k
    }

    /// Depth (levels below the root).
    pub fn depth(&self) -> u32 {
        self.depth
    }

    /// Number of words (leaves).
    pub fn num_words(&self) -> usize {
        self.num_words as usize
    }

    /// The word of one descriptor and its idf weight.
    pub fn word(&self, d: &Descriptor) -> (u32, f32) {
        let mut n = 0usize;
        loop {
            let node = &self.nodes[n];
            if node.children == 0 {
                return (node.word, node.idf);
            }
            let first = node.first_child as usize;
            let mut best = (u32::MAX, first);
            for c in first..first + node.children as usize {
                let dist = d.distance(&self.nodes[c].descriptor);
                if dist < best.0 {
                    best = (dist, c);
                }
            }
            n = best.1;
        }
    }

    /// The L1-normalized tf-idf vector of an image's descriptors.
    pub fn transform(&self, descriptors: &[Descriptor]) -> BowVector {
        let mut words: Vec<(u32, f32)> = descriptors.iter().map(|d| self.word(d)).collect();
        words.sort_unstable_by_key(|w| w.0);
        let n = descriptors.len().max(1) as f32;
        let mut v: BowVector = Vec::new();
        for (w, idf) in words {
            match v.last_mut() {
                Some(last) if last.0 == w => last.1 += idf / n,
                _ => v.push((w, idf / n)),
            }
        }
        let sum: f32 = v.iter().map(|x| x.1.abs()).sum();
        if sum > 0.0 {
            for x in &mut v {
                x.1 /= sum;
            }
        }
        v.retain(|x| x.1 > 0.0);
        v
    }

    /// DBoW2's L1 score of two normalized vectors, `Σ min(v_i, w_i)` ∈ `[0, 1]`.
    pub fn score(a: &BowVector, b: &BowVector) -> f32 {
        let (mut i, mut j, mut s) = (0, 0, 0.0f32);
        while i < a.len() && j < b.len() {
            match a[i].0.cmp(&b[j].0) {
                std::cmp::Ordering::Less => i += 1,
                std::cmp::Ordering::Greater => j += 1,
                std::cmp::Ordering::Equal => {
                    s += a[i].1.min(b[j].1);
                    i += 1;
                    j += 1;
                }
            }
        }
        s
    }

    /// Serialize (see the module docs for the format).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(32 + self.nodes.len() * NODE_BYTES);
        out.extend_from_slice(MAGIC);
        for x in [
            VOCAB_FORMAT_VERSION,
            self.k,
            self.depth,
            self.nodes.len() as u32,
            self.num_words,
        ] {
            out.extend_from_slice(&x.to_le_bytes());
        }
        for n in &self.nodes {
            out.extend_from_slice(&n.descriptor.to_bytes());
            out.extend_from_slice(&n.first_child.to_le_bytes());
            out.push(n.children);
            out.extend_from_slice(&n.word.to_le_bytes());
            out.extend_from_slice(&n.idf.to_le_bytes());
        }
        let h = fnv1a(&out);
        out.extend_from_slice(&h.to_le_bytes());
        out
    }

    /// Parse a vocabulary file's bytes; `name` is used in errors.
    ///
    /// # Errors
    /// Wrong magic or version, truncated data, a bad checksum or an inconsistent tree.
    pub fn from_bytes(bytes: &[u8], name: &str) -> Result<Self, FrontendError> {
        let bad = |reason: String| FrontendError::Vocabulary {
            path: name.to_string(),
            reason,
        };
        if bytes.len() < 28 + 8 || &bytes[..8] != MAGIC {
            return Err(bad("not a vocabulary file (magic)".into()));
        }
        let (body, tail) = bytes.split_at(bytes.len() - 8);
        let h = u64::from_le_bytes(tail.try_into().expect("8 bytes"));
        if fnv1a(body) != h {
            return Err(bad("checksum mismatch (corrupt or truncated)".into()));
        }
        let u32_at = |o: usize| u32::from_le_bytes(body[o..o + 4].try_into().expect("4 bytes"));
        let version = u32_at(8);
        if version != VOCAB_FORMAT_VERSION {
            return Err(bad(format!(
                "format version {version}, this build reads {VOCAB_FORMAT_VERSION}"
            )));
        }
        let (k, depth, n_nodes, num_words) =
            (u32_at(12), u32_at(16), u32_at(20) as usize, u32_at(24));
        if body.len() != 28 + n_nodes * NODE_BYTES || n_nodes == 0 {
            return Err(bad(format!("{} bytes for {n_nodes} nodes", body.len())));
        }
        let mut nodes = Vec::with_capacity(n_nodes);
        for i in 0..n_nodes {
            let o = 28 + i * NODE_BYTES;
            let node = Node {
                descriptor: Descriptor::from_bytes(&body[o..o + 32]),
                first_child: u32_at(o + 32),
                children: body[o + 36],
                word: u32_at(o + 37),
                idf: f32::from_le_bytes(body[o + 41..o + 45].try_into().expect("4 bytes")),
            };
            let end = node.first_child as usize + node.children as usize;
            if (node.children > 0 && (node.first_child as usize <= i || end > n_nodes))
                || (node.children == 0 && node.word >= num_words)
            {
                return Err(bad(format!("node {i} is inconsistent")));
            }
            nodes.push(node);
        }
        Ok(Self {
            k,
            depth,
            nodes,
            num_words,
        })
    }

    /// Read a vocabulary file.
    ///
    /// # Errors
    /// I/O errors and those of [`Vocabulary::from_bytes`].
    pub fn load(path: &Path) -> Result<Self, FrontendError> {
        let bytes = std::fs::read(path).map_err(|e| FrontendError::Vocabulary {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::from_bytes(&bytes, &path.display().to_string())
    }

    /// Write atomically (temporary file + rename).
    ///
    /// # Errors
    /// I/O errors.
    pub fn save(&self, path: &Path) -> Result<(), FrontendError> {
        let err = |e: std::io::Error| FrontendError::Vocabulary {
            path: path.display().to_string(),
            reason: e.to_string(),
        };
        let tmp = path.with_extension("bin.tmp");
        std::fs::write(&tmp, self.to_bytes()).map_err(err)?;
        std::fs::rename(&tmp, path).map_err(err)
    }

    /// The vocabulary shipped in the repository, [`DEFAULT_VOCABULARY_PATH`].
    ///
    /// # Errors
    /// As [`Vocabulary::load`] (the file is made by the test bed's `train_vocabulary`).
    pub fn builtin() -> Result<Self, FrontendError> {
        Self::load(Path::new(DEFAULT_VOCABULARY_PATH))
    }
}

/// Path of the vocabulary shipped in the repository (k = 10, depth = 4, trained on
/// rendered training worlds; see `frontend/vocab/README.md`).
pub const DEFAULT_VOCABULARY_PATH: &str =
    concat!(env!("CARGO_MANIFEST_DIR"), "/vocab/orb_k10_l4.bin");

#[cfg(test)]
mod tests {
    use super::*;

    fn random_descs(n: usize, seed: u64) -> Vec<Descriptor> {
        let mut r = SplitMix64::new(seed);
        (0..n)
            .map(|_| Descriptor([r.next_u64(), r.next_u64(), r.next_u64(), r.next_u64()]))
            .collect()
    }

    #[test]
    fn train_roundtrip_and_self_score() {
        let imgs: Vec<Vec<Descriptor>> = (0..20).map(|i| random_descs(100, i)).collect();
        let v = Vocabulary::train(&imgs, 5, 3, 7).unwrap();
        assert!(v.num_words() > 50 && v.num_words() <= 125);
        let w = Vocabulary::from_bytes(&v.to_bytes(), "mem").unwrap();
        assert_eq!(v, w);
        let a = v.transform(&imgs[3]);
        assert!((Vocabulary::score(&a, &a) - 1.0).abs() < 1e-5);
        let b = v.transform(&imgs[4]);
        assert!(Vocabulary::score(&a, &b) < 0.9);
        // Same seed, same tree.
        assert_eq!(v, Vocabulary::train(&imgs, 5, 3, 7).unwrap());
        let mut bytes = v.to_bytes();
        bytes[40] ^= 1;
        assert!(Vocabulary::from_bytes(&bytes, "mem").is_err());
    }
}
