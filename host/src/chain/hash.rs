//! Provides the 64-bit hash of checkpoints and of the files a render depends on: FNV-1a's
//! xor-then-multiply step applied to little-endian 64-bit words in four interleaved lanes, with a
//! final avalanche mix.
//!
//! Why not plain byte-wise FNV-1a: a 1920x1080 checkpoint is about 90 MB, and one dependent
//! multiply per byte costs some 80 ms there; four lanes of words hash it in a few ms. Why not a
//! crate: the workspace has no hash crate, and this is 60 lines. Each step `h = (h ^ w) * P` is a
//! bijection of `h` for a fixed word (P is odd), so a single changed word always changes the
//! final lane state; the lengths in a checkpoint's header catch truncation separately.

/// The 64-bit FNV prime.
const PRIME: u64 = 0x0000_0100_0000_01b3;
/// The 64-bit FNV offset basis, and three distinct lane seeds derived from it.
const SEEDS: [u64; 4] = [
    0xcbf2_9ce4_8422_2325,
    0xcbf2_9ce4_8422_2325 ^ 0x9e37_79b9_7f4a_7c15,
    0xcbf2_9ce4_8422_2325 ^ 0xbf58_476d_1ce4_e5b9,
    0xcbf2_9ce4_8422_2325 ^ 0x94d0_49bb_1331_11eb,
];

/// An incremental hasher: `update` any number of times, then `finish`. The result depends only
/// on the concatenated bytes, not on how they were split into `update` calls.
#[derive(Debug, Clone)]
pub struct Hasher64 {
    lanes: [u64; 4],
    /// Bytes not yet hashed (less than one 32-byte block).
    pending: [u8; 32],
    pending_len: usize,
    total: u64,
}

impl Default for Hasher64 {
    fn default() -> Self {
        Hasher64 {
            lanes: SEEDS,
            pending: [0; 32],
            pending_len: 0,
            total: 0,
        }
    }
}

impl Hasher64 {
    #[inline(always)]
    fn block(&mut self, b: &[u8]) {
        for (lane, w) in self.lanes.iter_mut().zip(b.chunks_exact(8)) {
            let mut word = [0u8; 8];
            word.copy_from_slice(w);
            *lane = (*lane ^ u64::from_le_bytes(word)).wrapping_mul(PRIME);
        }
    }

    /// Hashes `bytes`.
    pub fn update(&mut self, mut bytes: &[u8]) {
        self.total += bytes.len() as u64;
        if self.pending_len > 0 {
            let take = (32 - self.pending_len).min(bytes.len());
            self.pending[self.pending_len..self.pending_len + take].copy_from_slice(&bytes[..take]);
            self.pending_len += take;
            bytes = &bytes[take..];
            if self.pending_len < 32 {
                return;
            }
            let block = self.pending;
            self.block(&block);
            self.pending_len = 0;
        }
        let mut blocks = bytes.chunks_exact(32);
        for b in &mut blocks {
            self.block(b);
        }
        let rest = blocks.remainder();
        self.pending[..rest.len()].copy_from_slice(rest);
        self.pending_len = rest.len();
    }

    /// The hash of everything passed to `update`.
    #[must_use]
    pub fn finish(&self) -> u64 {
        let mut h = self.total.wrapping_mul(PRIME);
        // The tail, byte-wise FNV-1a.
        for &b in &self.pending[..self.pending_len] {
            h = (h ^ u64::from(b)).wrapping_mul(PRIME);
        }
        for lane in self.lanes {
            h = (h ^ lane).wrapping_mul(PRIME);
            h ^= h >> 29;
        }
        // splitmix64's finaliser, so every input bit reaches every output bit.
        h = (h ^ (h >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        h = (h ^ (h >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        h ^ (h >> 31)
    }
}

/// The hash of one byte string.
#[must_use]
pub fn hash64(bytes: &[u8]) -> u64 {
    let mut h = Hasher64::default();
    h.update(bytes);
    h.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitting_the_input_does_not_change_the_hash() {
        let data: Vec<u8> = (0..1000u32).map(|i| (i * 7 + i / 13) as u8).collect();
        let whole = hash64(&data);
        for split in [0, 1, 7, 31, 32, 33, 500, 999, 1000] {
            let mut h = Hasher64::default();
            h.update(&data[..split]);
            h.update(&data[split..]);
            assert_eq!(h.finish(), whole, "split at {split}");
        }
    }

    #[test]
    fn every_single_bit_flip_and_every_truncation_changes_the_hash() {
        let data: Vec<u8> = (0..200u32).map(|i| (i * 31) as u8).collect();
        let whole = hash64(&data);
        for bit in 0..data.len() * 8 {
            let mut d = data.clone();
            d[bit / 8] ^= 1 << (bit % 8);
            assert_ne!(hash64(&d), whole, "bit {bit}");
        }
        for len in 0..data.len() {
            assert_ne!(hash64(&data[..len]), whole, "length {len}");
        }
        // Appended zeros are not invisible (the length is hashed).
        let mut longer = data.clone();
        longer.push(0);
        assert_ne!(hash64(&longer), whole);
    }
}
