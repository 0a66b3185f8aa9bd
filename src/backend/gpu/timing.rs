//! GPU time of a region of recorded work, from per-pass timestamps, for the benchmarks.

use super::GpuBackend;
use crate::backend::Backend;
use crate::error::{Error, Result};

/// Passes that write GPU timestamps into one query set while a timed region is open.
pub(super) const TIMED_PASSES: u32 = 2048;

pub(super) struct Timing {
    pub(super) queries: wgpu::QuerySet,
    /// Passes recorded in the open region.
    pub(super) passes: u32,
}

impl GpuBackend {
    /// Whether GPU timestamps are available for [`Self::time_gpu`].
    pub fn has_timestamps(&self) -> bool {
        self.device.features().contains(wgpu::Features::TIMESTAMP_QUERY)
    }

    /// Runs `work` (which records ops) and returns the GPU time its passes took, in seconds,
    /// summed from per-pass timestamps so that submission and gaps between passes are
    /// excluded. `None` without `TIMESTAMP_QUERY`.
    pub fn time_gpu(&self, work: &mut dyn FnMut() -> Result<()>) -> Result<Option<f64>> {
        if !self.has_timestamps() {
            work()?;
            return Ok(None);
        }
        {
            let mut rec = self.lock();
            self.submit_locked(&mut rec)?;
            let queries = self.device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("timing"),
                ty: wgpu::QueryType::Timestamp,
                count: 2 * TIMED_PASSES,
            });
            rec.timing = Some(Timing { queries, passes: 0 });
        }
        let result = work();
        let mut rec = self.lock();
        let timing = rec.timing.take().expect("the timed region was opened above");
        result?;
        self.submit_locked(&mut rec)?;
        let n = timing.passes;
        if n == 0 {
            return Ok(Some(0.0));
        }
        let bytes = 16 * n as u64;
        let resolve = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("timestamps"),
            size: bytes,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let read = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("timestamps read"),
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("timing") });
        enc.resolve_query_set(&timing.queries, 0..2 * n, &resolve, 0);
        enc.copy_buffer_to_buffer(&resolve, 0, &read, 0, bytes);
        self.queue.submit([enc.finish()]);
        let slice = read.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Gpu(format!("poll failed: {e}")))?;
        rx.recv()
            .map_err(|_| Error::Gpu("buffer map was dropped".into()))?
            .map_err(|e| Error::Gpu(format!("buffer map failed: {e}")))?;
        let ticks: Vec<u64> = {
            let view = slice
                .get_mapped_range()
                .map_err(|e| Error::Gpu(format!("buffer map failed: {e}")))?;
            bytemuck::cast_slice::<u8, u64>(&view).to_vec()
        };
        read.unmap();
        let period = self.queue.get_timestamp_period() as f64 * 1e-9;
        let total: u64 = ticks.chunks(2).map(|p| p[1].saturating_sub(p[0])).sum();
        self.check_error()?;
        Ok(Some(total as f64 * period))
    }

    /// Waits for all submitted work; used by benchmarks to time the device.
    pub fn sync(&self) -> Result<()> {
        self.flush()?;
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Gpu(format!("poll failed: {e}")))?;
        self.check_error()
    }
}
