//! GIF rendering: every registered env renders, the file decodes, has one frame per step plus
//! the reset frame, the frames are not blank and the robot moves; failures leave no file.

use swarmrl::env::render::{render_gif, FRAME_DELAY_CS, HEIGHT, WIDTH};
use swarmrl::env::{make, Randomization, ENV_NAMES};
use swarmrl::rng::{stream, Stream};

/// A fresh directory, removed when the returned guard drops.
fn scratch_dir(test: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("swarmrl-render-{test}-"))
        .tempdir()
        .expect("the temp dir is writable")
}

/// Decodes `path` into RGBA frames, checking each frame's size and delay.
fn decode(path: &std::path::Path) -> Vec<Vec<u8>> {
    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::RGBA);
    let mut decoder = options.read_info(std::fs::File::open(path).unwrap()).expect("a valid GIF");
    assert_eq!((decoder.width() as u32, decoder.height() as u32), (WIDTH, HEIGHT));
    let mut frames = Vec::new();
    while let Some(frame) = decoder.read_next_frame().expect("every frame decodes") {
        assert_eq!(
            (frame.width as u32, frame.height as u32, frame.left, frame.top),
            (WIDTH, HEIGHT, 0, 0)
        );
        assert_eq!(frame.delay, FRAME_DELAY_CS);
        frames.push(frame.buffer.to_vec());
    }
    frames
}

fn differing_pixels(a: &[u8], b: &[u8]) -> usize {
    a.chunks_exact(4).zip(b.chunks_exact(4)).filter(|(p, q)| p != q).count()
}

#[test]
fn every_env_renders_a_moving_gif() {
    let tmp = scratch_dir("envs");
    let dir = tmp.path();
    let steps = 10;
    for &name in ENV_NAMES {
        let mut env = make(name, 2, 0, &Randomization::none()).unwrap();
        let (obs_dim, act_dim) = (env.observation_space().dim(), env.action_space().dim());
        let mut rng = Stream::new(2, stream::TEST);
        // Full-scale random torques, so that every robot visibly moves within a few steps.
        let mut policy = |obs: &[f32]| -> Vec<f32> {
            let n = obs.len() / obs_dim;
            (0..n * act_dim).map(|_| if rng.uniform(0.0, 1.0) < 0.5 { -2.0 } else { 2.0 }).collect()
        };
        let path = dir.join(format!("{name}.gif"));
        render_gif(env.as_mut(), steps, &mut policy, &path).unwrap();

        let frames = decode(&path);
        assert_eq!(frames.len(), steps + 1, "{name}: the reset frame and one per step");
        for (t, f) in frames.iter().enumerate() {
            // Not blank: a drawing has sky, ground, outline and body colours.
            let mut colours: Vec<&[u8]> = f.chunks_exact(4).collect();
            colours.sort();
            colours.dedup();
            assert!(colours.len() >= 4, "{name} frame {t}: only {} colours", colours.len());
            assert_ne!(
                f,
                &frames[0].iter().map(|_| f[0]).collect::<Vec<_>>(),
                "{name} frame {t}: uniform"
            );
        }
        let moved = differing_pixels(&frames[0], &frames[steps]);
        assert!(moved > 100, "{name}: first and last frames differ in only {moved} pixels");
        let still = frames.windows(2).filter(|w| w[0] == w[1]).count();
        assert!(still < steps / 2, "{name}: {still} of {steps} steps changed nothing");
        let leftovers: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| {
                let name = e.ok()?.file_name().to_string_lossy().into_owned();
                name.ends_with(".tmp").then_some(name)
            })
            .collect();
        assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
    }
}

/// A policy that returns the wrong number of actions fails the render with the env's error,
/// and neither the GIF nor a temporary file is left behind.
#[test]
fn a_failed_render_leaves_no_file() {
    let tmp = scratch_dir("fail");
    let dir = tmp.path();
    let path = dir.join("pendulum.gif");
    let mut env = make("pendulum", 3, 0, &Randomization::none()).unwrap();
    let mut short = |_: &[f32]| vec![0.0f32; 2];
    let err = render_gif(env.as_mut(), 5, &mut short, &path).unwrap_err();
    assert!(matches!(err, swarmrl::Error::Env(_)), "{err}");
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0, "nothing is left in {}", dir.display());
}
