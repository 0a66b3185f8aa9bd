//! Running observation normalisation, `(x − μ) / √(σ² + ε)` clipped to ±10, as SB3's
//! `VecNormalize` does. The statistics are merged batch by batch with Chan et al.'s parallel
//! update (the same formula as SB3's `RunningMeanStd`), in f64, and saved with the policy: a
//! policy without its normaliser sees different inputs than it was trained on.

#[derive(Clone, Debug, PartialEq)]
pub struct Normalizer {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
    /// Starts at 1e-4 as in SB3, so the first batch dominates without dividing by zero.
    pub count: f64,
    /// False once frozen (evaluation, fine-tuning from a pretrained policy).
    pub update: bool,
    /// |output| bound: [`CLIP`], or ∞ for a policy trained without a normaliser, whose
    /// observations must reach it unchanged.
    pub clip: f32,
}

pub const CLIP: f32 = 10.0;
const EPS: f64 = 1e-8;

impl Normalizer {
    pub fn new(dim: usize) -> Self {
        Normalizer {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 1e-4,
            update: true,
            clip: CLIP,
        }
    }

    /// The identity transform, for runs that do not normalise.
    pub fn identity(dim: usize) -> Self {
        Normalizer {
            mean: vec![0.0; dim],
            var: vec![1.0 - EPS; dim],
            count: 1.0,
            update: false,
            clip: CLIP,
        }
    }

    pub fn save(&self, snap: &mut crate::checkpoint::Snapshot, name: &str) {
        snap.put_f64(format!("{name}.mean"), self.mean.clone());
        snap.put_f64(format!("{name}.var"), self.var.clone());
        snap.put_f64(format!("{name}.count"), vec![self.count, self.update as u8 as f64]);
    }

    pub fn load(
        &mut self,
        snap: &crate::checkpoint::Snapshot,
        name: &str,
    ) -> crate::error::Result<()> {
        let d = self.dim();
        self.mean.copy_from_slice(snap.f64(&format!("{name}.mean"), d)?);
        self.var.copy_from_slice(snap.f64(&format!("{name}.var"), d)?);
        let c = snap.f64(&format!("{name}.count"), 2)?;
        self.count = c[0];
        self.update = c[1] != 0.0;
        Ok(())
    }

    /// No transform at all: the raw observations of a policy saved without a normaliser.
    pub fn none(dim: usize) -> Self {
        Normalizer { clip: f32::INFINITY, ..Self::identity(dim) }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Merges a batch of rows into the statistics.
    pub fn observe(&mut self, rows: &[f32]) {
        let d = self.dim();
        let n = rows.len() / d;
        if !self.update || n == 0 {
            return;
        }
        for j in 0..d {
            let col = rows.iter().skip(j).step_by(d).map(|&v| v as f64);
            let bmean = col.clone().sum::<f64>() / n as f64;
            let bvar = col.map(|v| (v - bmean).powi(2)).sum::<f64>() / n as f64;
            let total = self.count + n as f64;
            let delta = bmean - self.mean[j];
            let m2 = self.var[j] * self.count
                + bvar * n as f64
                + delta * delta * self.count * n as f64 / total;
            self.mean[j] += delta * n as f64 / total;
            self.var[j] = m2 / total;
        }
        self.count += n as f64;
    }

    pub fn normalize(&self, rows: &[f32]) -> Vec<f32> {
        let d = self.dim();
        rows.iter()
            .enumerate()
            .map(|(i, &v)| {
                let j = i % d;
                (((v as f64 - self.mean[j]) / (self.var[j] + EPS).sqrt()) as f32)
                    .clamp(-self.clip, self.clip)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merged_batches_equal_one_pass() {
        let data: Vec<f32> = (0..300).map(|i| ((i * 37) % 101) as f32 * 0.1 - 3.0).collect();
        let mut a = Normalizer::new(3);
        a.count = 0.0;
        a.observe(&data[..90]);
        a.observe(&data[90..]);
        for j in 0..3 {
            let col: Vec<f64> = data.iter().skip(j).step_by(3).map(|&v| v as f64).collect();
            let m = col.iter().sum::<f64>() / col.len() as f64;
            let v = col.iter().map(|x| (x - m).powi(2)).sum::<f64>() / col.len() as f64;
            assert!((a.mean[j] - m).abs() < 1e-9 && (a.var[j] - v).abs() < 1e-9);
        }
        let z = a.normalize(&data);
        let zm: f32 = z.iter().step_by(3).sum::<f32>() / 100.0;
        assert!(zm.abs() < 1e-4);
    }
}
