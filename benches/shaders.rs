//! The shader microbenchmarks: forward, backward, Adam and Polyak at RL shapes, on the CPU
//! backend and on the GPU backend when an adapter exists. Prints GFLOP/s and GB/s per op, and the
//! per-dispatch overhead.
//!
//! `cargo bench --bench shaders` (all shapes on CPU; on a hardware GPU all shapes there too; on a
//! software adapter only the smallest, since lavapipe runs ~0.6 GFLOP/s).
//! `SWARMRL_BENCH_QUICK=1` limits every backend to batch 256.
//!
//! GPU times come from per-pass timestamp queries where the adapter has `TIMESTAMP_QUERY` (the
//! sum of the passes' GPU time, excluding submission), and otherwise from the wall clock around
//! a submission of `reps` identical dispatches plus a wait. The `timer` column says which.

use std::time::Instant;

use swarmrl::backend::{
    device, Activation, AdamBuffers, AdamStep, Backend, BackendKind, CpuBackend, Linear,
    LinearBackward, View,
};

struct Row {
    backend: String,
    timer: &'static str,
    op: &'static str,
    shape: String,
    ms: f64,
    gflops: f64,
    gbs: f64,
}

/// Milliseconds per call of `f`, by `timer` (wall clock, or GPU timestamps on the GPU).
type Timer<'a> = &'a dyn Fn(usize, &mut dyn FnMut()) -> f64;

fn wall(sync: &dyn Fn(), reps: usize, f: &mut dyn FnMut()) -> f64 {
    f();
    sync();
    let t = Instant::now();
    for _ in 0..reps {
        f();
    }
    sync();
    t.elapsed().as_secs_f64() * 1e3 / reps as f64
}

fn bench_backend<B: Backend>(
    be: &B,
    time: Timer,
    timer: &'static str,
    name: &str,
    shapes: &[(usize, usize)],
    rows: &mut Vec<Row>,
) {
    for &(batch, width) in shapes {
        let work = batch as f64 * width as f64 * width as f64;
        let reps = ((2e10 / work) as usize).clamp(2, 200);
        let reps =
            if be.kind() == BackendKind::Gpu && name.contains("software") { 2 } else { reps };
        let x = be.upload(&vec![0.5; batch * width]).unwrap();
        let y = be.zeros(batch * width).unwrap();
        let dy = be.upload(&vec![0.01; batch * width]).unwrap();
        let dx = be.zeros(batch * width).unwrap();
        let np = width * width + width;
        let p = be.upload(&vec![0.01; np]).unwrap();
        let g = be.upload(&vec![0.001; np]).unwrap();
        let m = be.zeros(np).unwrap();
        let v = be.zeros(np).unwrap();
        let t = be.zeros(np).unwrap();
        let ss = be.zeros(1).unwrap();
        let l = Linear { batch, inp: width, out: width, act: Activation::Relu };
        let shape = format!("{batch}x{width}x{width}");
        let wv = View::new(&p, 0, width * width);
        let bv = View::new(&p, width * width, width);
        let ms = time(reps, &mut || {
            be.linear_forward(
                l,
                View::new(&x, 0, batch * width),
                wv,
                bv,
                View::new(&y, 0, batch * width),
            )
            .unwrap()
        });
        let bytes = 4.0 * (2.0 * (batch * width) as f64 + np as f64);
        rows.push(Row {
            backend: name.into(),
            timer,
            op: "forward",
            shape: shape.clone(),
            ms,
            gflops: 2.0 * work / ms / 1e6,
            gbs: bytes / ms / 1e6,
        });
        let ms = time(reps, &mut || {
            be.linear_backward(
                l,
                LinearBackward {
                    x: View::new(&x, 0, batch * width),
                    w: wv,
                    y: View::new(&y, 0, batch * width),
                    dy: View::new(&dy, 0, batch * width),
                    dx: Some(View::new(&dx, 0, batch * width)),
                    grads: Some((
                        View::new(&g, 0, width * width),
                        View::new(&g, width * width, width),
                    )),
                    accumulate: false,
                },
            )
            .unwrap()
        });
        rows.push(Row {
            backend: name.into(),
            timer,
            op: "backward (dW, db, dx)",
            shape: shape.clone(),
            ms,
            gflops: 4.0 * work / ms / 1e6,
            gbs: 2.0 * bytes / ms / 1e6,
        });
        if batch == shapes[0].0 {
            let reps = 200;
            let ms = time(reps, &mut || {
                let step = AdamStep {
                    lr: 1e-3,
                    beta1: 0.9,
                    beta2: 0.999,
                    eps: 1e-8,
                    weight_decay: 0.0,
                    t: 1,
                    max_grad_norm: Some(1.0),
                    lr_scale: 1.0,
                };
                be.sum_squares(View::new(&g, 0, np), View::new(&ss, 0, 1)).unwrap();
                be.adam(
                    step,
                    AdamBuffers {
                        params: View::new(&p, 0, np),
                        grads: View::new(&g, 0, np),
                        m: View::new(&m, 0, np),
                        v: View::new(&v, 0, np),
                        grad_sumsq: Some(View::new(&ss, 0, 1)),
                        lr: None,
                    },
                )
                .unwrap()
            });
            rows.push(Row {
                backend: name.into(),
                timer,
                op: "adam + clip",
                shape: format!("{np} params"),
                ms,
                gflops: 0.0,
                gbs: 4.0 * 8.0 * np as f64 / ms / 1e6,
            });
            let ms = time(reps, &mut || {
                be.polyak(0.005, View::new(&p, 0, np), View::new(&t, 0, np)).unwrap()
            });
            rows.push(Row {
                backend: name.into(),
                timer,
                op: "polyak",
                shape: format!("{np} params"),
                ms,
                gflops: 0.0,
                gbs: 4.0 * 3.0 * np as f64 / ms / 1e6,
            });
        }
    }
    // Per-dispatch overhead: many dispatches of a one-element op in one submission.
    let one = be.zeros(1).unwrap();
    let one_t = be.zeros(1).unwrap();
    let n = 1000;
    let ms = time(1, &mut || {
        for _ in 0..n {
            be.polyak(0.5, View::new(&one, 0, 1), View::new(&one_t, 0, 1)).unwrap();
        }
    });
    rows.push(Row {
        backend: name.into(),
        timer,
        op: "per-dispatch overhead",
        shape: "1 element".into(),
        ms: ms / n as f64,
        gflops: 0.0,
        gbs: 0.0,
    });
}

fn main() {
    let quick = std::env::var("SWARMRL_BENCH_QUICK").as_deref() == Ok("1");
    let all: Vec<(usize, usize)> = [256, 4096, 32768]
        .iter()
        .flat_map(|&b| [256, 1024].map(|w| (b, w)))
        .filter(|&(b, _)| !quick || b == 256)
        .collect();
    let mut rows = Vec::new();
    let cpu = CpuBackend::new();
    bench_backend(&cpu, &|reps, f| wall(&|| {}, reps, f), "wall", &cpu.describe(), &all, &mut rows);
    match device::open_gpu() {
        Ok(Some(gpu)) => {
            let software = gpu.adapter_info().device_type == wgpu::DeviceType::Cpu;
            let name =
                format!("{}{}", gpu.adapter_info().name, if software { " (software)" } else { "" });
            let shapes: Vec<_> = if software { vec![(256, 256)] } else { all.clone() };
            let sync = || gpu.sync().unwrap();
            if gpu.has_timestamps() {
                let stamps = |reps: usize, f: &mut dyn FnMut()| {
                    f();
                    let s = gpu.time_gpu(&mut || {
                        for _ in 0..reps {
                            f();
                        }
                        Ok(())
                    });
                    s.unwrap().unwrap() * 1e3 / reps as f64
                };
                bench_backend(&gpu, &stamps, "timestamps", &name, &shapes, &mut rows);
            } else {
                bench_backend(
                    &gpu,
                    &|reps, f| wall(&sync, reps, f),
                    "wall",
                    &name,
                    &shapes,
                    &mut rows,
                );
            }
        }
        Ok(None) => println!("(no GPU adapter: GPU rows skipped)"),
        Err(e) => println!("(GPU unavailable: {e})"),
    }
    println!("| backend | timer | op | shape | ms | GFLOP/s | GB/s |");
    println!("|---|---|---|---|---|---|---|");
    for r in rows {
        let f = |v: f64| if v > 0.0 { format!("{v:.1}") } else { "–".into() };
        println!(
            "| {} | {} | {} | {} | {:.4} | {} | {} |",
            r.backend,
            r.timer,
            r.op,
            r.shape,
            r.ms,
            f(r.gflops),
            f(r.gbs)
        );
    }
}
