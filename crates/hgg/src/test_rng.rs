//! What the tests share: SplitMix64 randomness (no dependency) and the
//! brute-force assignment the solver is checked against.

/// A SplitMix64 stream.
pub struct Rng(pub u64);

impl Rng {
    /// The next 64 random bits.
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n`.
    pub fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [0, 1), single precision.
    pub fn unit_f32(&mut self) -> f32 {
        (self.next() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Three uniform coordinates in [0, 1).
    pub fn point(&mut self) -> [f32; 3] {
        [self.unit_f32(), self.unit_f32(), self.unit_f32()]
    }
}

/// Minimum over all injections rows -> cols, by exhaustive search.
pub fn brute_force(costs: &[f64], rows: usize, cols: usize) -> f64 {
    fn go(r: usize, rows: usize, cols: usize, costs: &[f64], used: &mut [bool]) -> f64 {
        if r == rows {
            return 0.0;
        }
        let mut best = f64::INFINITY;
        for c in 0..cols {
            if !used[c] {
                used[c] = true;
                let total = costs[r * cols + c] + go(r + 1, rows, cols, costs, used);
                best = best.min(total);
                used[c] = false;
            }
        }
        best
    }
    go(0, rows, cols, costs, &mut vec![false; cols])
}
