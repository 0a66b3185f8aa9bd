//! Buffer upload, read-back, copy and fill on the GPU, and the random fills the generator's tests
//! use.

use std::sync::atomic::Ordering;

use super::kernels::{Kernel, MapParams};
use super::{off, u32_of, GpuBackend, GpuBuffer};
use crate::backend::{check, Backend, View};
use crate::error::{Error, Result};

pub(super) fn write(gpu: &GpuBackend, dst: View<GpuBuffer>, data: &[f32]) -> Result<()> {
    check::write(dst, data.len())?;
    if data.is_empty() {
        return Ok(());
    }
    // queue.write_buffer lands before the *next* submission, so work recorded so far must
    // be submitted first or it would see the new data.
    let mut rec = gpu.lock();
    gpu.submit_locked(&mut rec)?;
    gpu.queue.write_buffer(&dst.buf.buf, (dst.off * 4) as u64, bytemuck::cast_slice(data));
    Ok(())
}

pub(super) fn read(gpu: &GpuBackend, src: View<GpuBuffer>) -> Result<Vec<f32>> {
    check::read(src)?;
    if src.len == 0 {
        return Ok(Vec::new());
    }
    gpu.reads.fetch_add(1, Ordering::Relaxed);
    let bytes = (src.len * 4) as u64;
    let mut rec = gpu.lock();
    gpu.submit_locked(&mut rec)?;
    let too_small = rec.staging.as_ref().is_none_or(|s| s.size() < bytes);
    if too_small {
        rec.staging = Some(gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("staging"),
            size: bytes.next_power_of_two(),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        }));
    }
    let staging = rec.staging.as_ref().expect("staging was just ensured");
    let mut enc =
        gpu.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("read") });
    enc.copy_buffer_to_buffer(&src.buf.buf, (src.off * 4) as u64, staging, 0, bytes);
    gpu.queue.submit([enc.finish()]);
    let slice = staging.slice(0..bytes);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    gpu.device
        .poll(wgpu::PollType::wait_indefinitely())
        .map_err(|e| Error::Gpu(format!("poll failed: {e}")))?;
    rx.recv()
        .map_err(|_| Error::Gpu("buffer map was dropped".into()))?
        .map_err(|e| Error::Gpu(format!("buffer map failed: {e}")))?;
    let out = {
        let view =
            slice.get_mapped_range().map_err(|e| Error::Gpu(format!("buffer map failed: {e}")))?;
        bytemuck::cast_slice::<u8, f32>(&view).to_vec()
    };
    staging.unmap();
    gpu.check_error()?;
    Ok(out)
}

pub(super) fn copy(gpu: &GpuBackend, src: View<GpuBuffer>, dst: View<GpuBuffer>) -> Result<()> {
    check::copy(src, dst)?;
    let s_off = off("copy", src)?;
    let d_off = off("copy", dst)?;
    let p = MapParams {
        n: u32_of("copy", src.len)?,
        off: s_off,
        a: f32::from_bits(d_off),
        b: 0.0,
        seed_lo: 0,
        seed_hi: 0,
        stream: 0,
        counter: 0,
    };
    gpu.linear1d(Kernel::Copy, src.len, &p, &[src.buf, dst.buf])
}

pub(super) fn fill(gpu: &GpuBackend, dst: View<GpuBuffer>, value: f32) -> Result<()> {
    check::fill(dst)?;
    let off = off("fill", dst)?;
    let p = MapParams {
        n: u32_of("fill", dst.len)?,
        off,
        a: value,
        b: 0.0,
        seed_lo: 0,
        seed_hi: 0,
        stream: 0,
        counter: 0,
    };
    gpu.linear1d(Kernel::Fill, dst.len, &p, &[dst.buf])
}

impl GpuBackend {
    /// Fills `x` with `scale · N(0, 1)` from the key (seed, stream, counter + i).
    pub fn normal_fill(
        &self,
        x: View<GpuBuffer>,
        scale: f32,
        seed: u64,
        stream: u32,
        counter: u32,
    ) -> Result<()> {
        check::sized("normal_fill", "output", x, x.len)?;
        let p = MapParams {
            n: u32_of("normal_fill", x.len)?,
            off: u32_of("normal_fill", x.off)?,
            a: scale,
            b: 0.0,
            seed_lo: seed as u32,
            seed_hi: (seed >> 32) as u32,
            stream,
            counter,
        };
        self.linear1d(Kernel::NormalFill, x.len, &p, &[x.buf])
    }

    /// Writes the raw hash bits for keys (seed, stream, counter + i/4), lane i % 4, as f32 bits.
    pub fn hash_fill(
        &self,
        x: View<GpuBuffer>,
        seed: u64,
        stream: u32,
        counter: u32,
    ) -> Result<()> {
        check::sized("hash_fill", "output", x, x.len)?;
        let p = MapParams {
            n: u32_of("hash_fill", x.len)?,
            off: u32_of("hash_fill", x.off)?,
            a: 0.0,
            b: 0.0,
            seed_lo: seed as u32,
            seed_hi: (seed >> 32) as u32,
            stream,
            counter,
        };
        self.linear1d(Kernel::HashFill, x.len, &p, &[x.buf])
    }

    /// Reads raw bits back (for the generator's bit-exact test).
    pub fn read_bits(&self, src: View<GpuBuffer>) -> Result<Vec<u32>> {
        Ok(self.read(src)?.into_iter().map(f32::to_bits).collect())
    }
}
