//! The one random-number generator of swarmrl: a counter-based hash keyed by
//! (seed, stream, counter), implemented bit-for-bit identically here and in `shaders/rng.wgsl`.
//!
//! The hash is `pcg4d` from Jarzynski & Olano, "Hash Functions for GPU Rendering", JCGT 9(3),
//! 2020: four 32-bit lanes, two rounds of LCG + lane mixing, which passes the authors' statistical
//! tests and needs only 32-bit wrapping multiplies (WGSL has no 64-bit integers). A key
//! `(seed_lo, seed_hi, stream, counter)` yields four independent u32s, so there is no state to
//! carry: a GPU thread and a CPU loop that ask for the same key get the same numbers, which is
//! what lets a GPU run be checked against the same run on the CPU.

/// Streams keep the uses of one seed apart. Every consumer takes its own stream, and indexes
/// within it by a counter it owns.
pub mod stream {
    pub const INIT: u32 = 0x0100_0000;
    pub const EXPLORE: u32 = 0x0200_0000;
    pub const REPLAY: u32 = 0x0300_0000;
    pub const POLICY_NOISE: u32 = 0x0400_0000;
    pub const TARGET_NOISE: u32 = 0x0500_0000;
    pub const ENV_RESET: u32 = 0x0600_0000;
    pub const ENV_NOISE: u32 = 0x0700_0000;
    pub const MINIBATCH: u32 = 0x0800_0000;
    /// gSDE's exploration matrices during collection (PPO's and SAC's `use_sde`).
    pub const SDE: u32 = 0x0900_0000;
    /// Draws from a learner's prior data (the fine-tune's sim transitions).
    pub const PRIOR: u32 = 0x0A00_0000;
    /// The pair of target critics of each REDQ update.
    pub const ENSEMBLE: u32 = 0x0B00_0000;
    /// gSDE's exploration matrix of each SAC gradient step (`sac.use_sde`).
    pub const SDE_UPDATE: u32 = 0x0C00_0000;
    /// How far into its first episode each env starts (`env::staggered_steps`).
    pub const ENV_STAGGER: u32 = 0x0D00_0000;
    pub const TEST: u32 = 0x0F00_0000;
}

#[inline(always)]
pub fn pcg4d(mut v: [u32; 4]) -> [u32; 4] {
    for x in v.iter_mut() {
        *x = x.wrapping_mul(1664525).wrapping_add(1013904223);
    }
    mix(&mut v);
    for x in v.iter_mut() {
        *x ^= *x >> 16;
    }
    mix(&mut v);
    v
}

#[inline(always)]
fn mix(v: &mut [u32; 4]) {
    v[0] = v[0].wrapping_add(v[1].wrapping_mul(v[3]));
    v[1] = v[1].wrapping_add(v[2].wrapping_mul(v[0]));
    v[2] = v[2].wrapping_add(v[0].wrapping_mul(v[1]));
    v[3] = v[3].wrapping_add(v[1].wrapping_mul(v[2]));
}

/// Four u32s for one key.
#[inline(always)]
pub fn hash(seed: u64, stream: u32, counter: u32) -> [u32; 4] {
    pcg4d([seed as u32, (seed >> 32) as u32, stream, counter])
}

/// u32 → [0, 1) with 24 bits, exactly representable in f32 (same formula in WGSL).
#[inline(always)]
pub fn to_unit(x: u32) -> f32 {
    (x >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// u32 → (0, 1], for logarithms.
#[inline(always)]
pub fn to_unit_open(x: u32) -> f32 {
    ((x >> 8) + 1) as f32 * (1.0 / 16_777_216.0)
}

/// Two standard normals from one key, by Box–Muller on lanes 0 and 1.
#[inline(always)]
pub fn normal2(seed: u64, stream: u32, counter: u32) -> [f32; 2] {
    let h = hash(seed, stream, counter);
    box_muller(h[0], h[1])
}

#[inline(always)]
pub fn box_muller(a: u32, b: u32) -> [f32; 2] {
    let r = (-2.0 * to_unit_open(a).ln()).sqrt();
    let t = std::f32::consts::TAU * to_unit(b);
    [r * t.cos(), r * t.sin()]
}

/// A sequential view of one stream, for CPU code that draws numbers one after another
/// (env resets, replay indices). Its state is two integers, so checkpoints store it exactly.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Stream {
    pub seed: u64,
    pub stream: u32,
    pub counter: u32,
}

impl Stream {
    pub fn new(seed: u64, stream: u32) -> Self {
        Stream { seed, stream, counter: 0 }
    }
    /// The state as two u64 words, for checkpoints.
    pub fn to_words(&self) -> [u64; 2] {
        [self.seed, ((self.stream as u64) << 32) | self.counter as u64]
    }
    /// The inverse of [`Stream::to_words`].
    pub fn from_words(w: [u64; 2]) -> Self {
        Stream { seed: w[0], stream: (w[1] >> 32) as u32, counter: w[1] as u32 }
    }
    #[inline]
    pub fn next4(&mut self) -> [u32; 4] {
        let h = hash(self.seed, self.stream, self.counter);
        self.counter = self.counter.wrapping_add(1);
        h
    }
    /// Uniform in [lo, hi).
    #[inline]
    pub fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * to_unit(self.next4()[0])
    }
    #[inline]
    pub fn normal(&mut self) -> f32 {
        let h = self.next4();
        box_muller(h[0], h[1])[0]
    }
    /// Fills `out` with the next `out.len()` draws of [`Stream::normal`], the same values in
    /// the same order, computed in parallel: each draw's key is its own counter, so a chunk needs
    /// no state from the chunks before it.
    pub fn fill_normal(&mut self, out: &mut [f32]) {
        use rayon::prelude::*;
        const CHUNK: usize = 4096;
        let start = *self;
        out.par_chunks_mut(CHUNK).enumerate().for_each(|(k, chunk)| {
            let mut s = start;
            s.counter = s.counter.wrapping_add((k * CHUNK) as u32);
            chunk.iter_mut().for_each(|v| *v = s.normal());
        });
        self.counter = self.counter.wrapping_add(out.len() as u32);
    }
    /// Uniform integer in [0, n), by multiply-shift (bias below 2^-32 · n).
    #[inline]
    pub fn below(&mut self, n: u32) -> u32 {
        ((self.next4()[0] as u64 * n as u64) >> 32) as u32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The parallel fill is the sequential draws, across chunk boundaries and a counter that
    /// wraps, and leaves the stream where they would.
    #[test]
    fn fill_normal_is_the_sequential_draws() {
        let mut seq = Stream::new(11, stream::SDE);
        seq.counter = u32::MAX - 5000;
        let mut par = seq;
        let want: Vec<f32> = (0..10_007).map(|_| seq.normal()).collect();
        let mut got = vec![0.0; 10_007];
        par.fill_normal(&mut got);
        assert_eq!(got, want);
        assert_eq!(par, seq);
        assert_eq!(par.normal(), seq.normal());
    }

    #[test]
    fn uniform_moments_and_range() {
        let mut s = Stream::new(7, stream::TEST);
        let n = 200_000;
        let (mut sum, mut sq) = (0f64, 0f64);
        for _ in 0..n {
            let u = s.uniform(0.0, 1.0) as f64;
            assert!((0.0..1.0).contains(&u));
            sum += u;
            sq += u * u;
        }
        let mean = sum / n as f64;
        let var = sq / n as f64 - mean * mean;
        assert!((mean - 0.5).abs() < 0.005, "mean {mean}");
        assert!((var - 1.0 / 12.0).abs() < 0.002, "var {var}");
    }

    #[test]
    fn normal_moments() {
        let n = 100_000;
        let (mut sum, mut sq) = (0f64, 0f64);
        for i in 0..n {
            for z in normal2(3, stream::TEST, i) {
                sum += z as f64;
                sq += (z * z) as f64;
            }
        }
        let mean = sum / (2 * n) as f64;
        let var = sq / (2 * n) as f64 - mean * mean;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.02, "var {var}");
    }

    #[test]
    fn keys_are_independent() {
        assert_ne!(hash(1, 0, 0), hash(2, 0, 0));
        assert_ne!(hash(1, 0, 0), hash(1, 1, 0));
        assert_ne!(hash(1, 0, 0), hash(1, 0, 1));
        assert_ne!(hash(1, 0, 0), hash(1 << 32, 0, 0));
    }
}
