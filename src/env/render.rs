//! Animated GIFs of env 0 of a [`VecEnv`], drawn from [`VecEnv::bodies`] with tiny-skia and
//! encoded with the `gif` crate.
//!
//! Views (world y is up in every env): the pendulum from the front, pivot fixed at the centre;
//! planar robots (`cheetah`, `hopper`, and anything not listed) from the side, x to the right,
//! the camera following the robot along x over a ground line ticked every 0.5 m so that
//! progress shows; `ant` in an oblique orthographic view (35° yaw, 30° down) over a 1 m ground
//! grid, following the robot in x and z. Orthographic projections keep the primitives simple: a
//! capsule projects to a round-capped stroke, a ball to a disc, a box to the hull of its corners;
//! nearer primitives are painted last.
//!
//! Frames are 320×240 at 20 fps (5 cs a frame), which is real time for envs with a 0.05 s
//! control step (all of ours).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use glam::{Mat3, Vec2, Vec3};
use tiny_skia::{Color, FillRule, LineCap, Paint, PathBuilder, Pixmap, Rect, Stroke, Transform};

use super::{BodyShape, Shape, VecEnv};
use crate::error::{Error, Result};

pub const WIDTH: u32 = 320;
pub const HEIGHT: u32 = 240;
/// Centiseconds each frame shows: 20 fps.
pub const FRAME_DELAY_CS: u16 = 5;
/// The seed `render_gif` resets the env with, so that a render is reproducible.
pub const RENDER_SEED: u64 = 0;
/// NeuQuant sampling factor for each frame's palette: 1 is best, 30 fastest; 10 is the gif
/// crate's recommended trade-off.
const QUANTIZE_SPEED: i32 = 10;

const SKY: [u8; 3] = [236, 241, 246];
const GROUND: [u8; 3] = [196, 186, 166];
const GROUND_LINE: [u8; 3] = [90, 80, 65];
const OUTLINE: [u8; 3] = [35, 35, 40];
/// Body colours, cycled by primitive index: torso first.
const BODY: [[u8; 3]; 4] = [[214, 110, 52], [70, 120, 190], [90, 160, 90], [190, 160, 60]];

/// One RGBA frame, rows top to bottom, not premultiplied (every pixel is opaque).
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgba: Vec<u8>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum View {
    /// The pendulum: x right, y up, pivot at the frame's centre.
    Front,
    /// x right, y up, following x.
    Side,
    /// Orthographic from above and to the side, following x and z.
    Oblique,
}

/// Draws frames of one env; keeps the camera between frames.
pub struct Renderer {
    view: View,
    /// Pixels per metre.
    scale: f32,
    /// The world point at the frame's horizontal centre (and, for `Front`, vertical centre).
    center: Vec3,
    /// World to view rotation; view x right, y up, z towards the viewer.
    rotation: Mat3,
}

/// One primitive in screen space, ready to paint.
enum Mark {
    Stroke { a: Vec2, b: Vec2, width: f32 },
    Disc { c: Vec2, r: f32 },
    Polygon(Vec<Vec2>),
}

impl Renderer {
    /// The view for the env registered as `name` (see the module doc).
    pub fn for_env(name: &str) -> Self {
        let (view, scale, rotation) = match name {
            "pendulum" => (View::Front, 80.0, Mat3::IDENTITY),
            "ant" | "ant-rapier" => (
                View::Oblique,
                70.0,
                Mat3::from_rotation_x(30f32.to_radians())
                    * Mat3::from_rotation_y(-35f32.to_radians()),
            ),
            _ => (View::Side, 80.0, Mat3::IDENTITY),
        };
        Renderer { view, scale, center: Vec3::ZERO, rotation }
    }

    /// World point → (screen x, screen y, depth); larger depth is nearer the viewer.
    fn project(&self, p: Vec3) -> (Vec2, f32) {
        let v = self.rotation * (p - self.center);
        let (w, h) = (WIDTH as f32, HEIGHT as f32);
        let origin_y = match self.view {
            View::Front => 0.5 * h,
            // The ground sits at three quarters of the height (the oblique view tilts it up).
            View::Side => 0.78 * h,
            View::Oblique => 0.7 * h,
        };
        (Vec2::new(0.5 * w + v.x * self.scale, origin_y - v.y * self.scale), v.z)
    }

    /// Moves the camera to follow `bodies` (the mean body position, on the ground plane).
    fn follow(&mut self, bodies: &[BodyShape]) {
        if self.view == View::Front || bodies.is_empty() {
            return;
        }
        let mean = bodies.iter().map(|b| b.pos).sum::<Vec3>() / bodies.len() as f32;
        self.center = match self.view {
            View::Side => Vec3::new(mean.x, 0.0, 0.0),
            _ => Vec3::new(mean.x, 0.0, mean.z),
        };
    }

    /// Draws one frame of `bodies`.
    pub fn draw(&mut self, bodies: &[BodyShape]) -> Result<Image> {
        self.follow(bodies);
        let mut pixmap = Pixmap::new(WIDTH, HEIGHT).ok_or_else(|| {
            Error::Other(format!("render: cannot allocate a {WIDTH}×{HEIGHT} frame"))
        })?;
        pixmap.fill(Color::from_rgba8(SKY[0], SKY[1], SKY[2], 255));
        self.draw_ground(&mut pixmap);

        let mut marks: Vec<(f32, usize, Mark)> = bodies
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let (mark, depth) = self.mark(b);
                (depth, i, mark)
            })
            .collect();
        marks.sort_by(|x, y| x.0.total_cmp(&y.0));
        for (_, i, mark) in &marks {
            paint_mark(&mut pixmap, mark, BODY[i % BODY.len()]);
        }
        if self.view == View::Front {
            // The pivot.
            let (c, _) = self.project(Vec3::ZERO);
            paint_mark(&mut pixmap, &Mark::Disc { c, r: 4.0 }, OUTLINE);
        }
        Ok(Image { width: WIDTH, height: HEIGHT, rgba: pixmap.take() })
    }

    fn mark(&self, body: &BodyShape) -> (Mark, f32) {
        let (c, depth) = self.project(body.pos);
        let mark = match body.shape {
            Shape::Capsule { half_height, radius, axis } => {
                let local = match axis {
                    0 => Vec3::X,
                    1 => Vec3::Y,
                    _ => Vec3::Z,
                };
                let half = body.rot * local * half_height;
                let (a, _) = self.project(body.pos - half);
                let (b, _) = self.project(body.pos + half);
                Mark::Stroke { a, b, width: 2.0 * radius * self.scale }
            }
            Shape::Ball { radius } => Mark::Disc { c, r: radius * self.scale },
            Shape::Cuboid { half_extents: e } => {
                let corners: Vec<Vec2> = (0..8)
                    .map(|k| {
                        let s = Vec3::new(
                            if k & 1 == 0 { -1.0 } else { 1.0 },
                            if k & 2 == 0 { -1.0 } else { 1.0 },
                            if k & 4 == 0 { -1.0 } else { 1.0 },
                        );
                        self.project(body.pos + body.rot * (s * e)).0
                    })
                    .collect();
                Mark::Polygon(convex_hull(corners))
            }
        };
        (mark, depth)
    }

    fn draw_ground(&self, pixmap: &mut Pixmap) {
        let line = |pixmap: &mut Pixmap, a: Vec3, b: Vec3, width: f32| {
            let (a, _) = self.project(a);
            let (b, _) = self.project(b);
            stroke_line(pixmap, a, b, width, GROUND_LINE, LineCap::Butt);
        };
        match self.view {
            View::Front => {
                // The pendulum hangs from a fixed pivot: its ground is a floor below the arm.
                let y = -1.3;
                let (p, _) = self.project(Vec3::new(0.0, y, 0.0));
                fill_rect(pixmap, p.y, GROUND);
                line(pixmap, Vec3::new(-3.0, y, 0.0), Vec3::new(3.0, y, 0.0), 2.0);
            }
            View::Side => {
                let (p, _) = self.project(self.center);
                fill_rect(pixmap, p.y, GROUND);
                let half_span = 0.5 * WIDTH as f32 / self.scale + 1.0;
                let (lo, hi) = (self.center.x - half_span, self.center.x + half_span);
                line(pixmap, Vec3::new(lo, 0.0, 0.0), Vec3::new(hi, 0.0, 0.0), 2.0);
                // Ticks every 0.5 m, fixed to the world, so that motion shows under a following
                // camera.
                let mut x = (lo / 0.5).floor() * 0.5;
                while x <= hi {
                    line(pixmap, Vec3::new(x, 0.0, 0.0), Vec3::new(x, -0.12, 0.0), 1.5);
                    x += 0.5;
                }
            }
            View::Oblique => {
                let r = 6.0;
                let (cx, cz) = (self.center.x.floor(), self.center.z.floor());
                let ground: Vec<Vec2> = [(-r, -r), (r, -r), (r, r), (-r, r)]
                    .iter()
                    .map(|&(dx, dz)| self.project(Vec3::new(cx + dx, 0.0, cz + dz)).0)
                    .collect();
                paint_mark(pixmap, &Mark::Polygon(ground), GROUND);
                for k in -6..=6 {
                    let k = k as f32;
                    line(
                        pixmap,
                        Vec3::new(cx + k, 0.0, cz - r),
                        Vec3::new(cx + k, 0.0, cz + r),
                        1.0,
                    );
                    line(
                        pixmap,
                        Vec3::new(cx - r, 0.0, cz + k),
                        Vec3::new(cx + r, 0.0, cz + k),
                        1.0,
                    );
                }
            }
        }
    }
}

fn paint(rgb: [u8; 3]) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color_rgba8(rgb[0], rgb[1], rgb[2], 255);
    p.anti_alias = true;
    p
}

/// Fills everything below screen row `top`.
fn fill_rect(pixmap: &mut Pixmap, top: f32, rgb: [u8; 3]) {
    let top = top.clamp(0.0, HEIGHT as f32);
    if let Some(rect) = Rect::from_xywh(0.0, top, WIDTH as f32, HEIGHT as f32 - top) {
        pixmap.fill_rect(rect, &paint(rgb), Transform::identity(), None);
    }
}

fn stroke_line(pixmap: &mut Pixmap, a: Vec2, b: Vec2, width: f32, rgb: [u8; 3], cap: LineCap) {
    let mut pb = PathBuilder::new();
    pb.move_to(a.x, a.y);
    // A zero-length round-capped stroke still draws its dot.
    pb.line_to(b.x + 1e-3, b.y);
    if let Some(path) = pb.finish() {
        let stroke = Stroke { width: width.max(1.0), line_cap: cap, ..Stroke::default() };
        pixmap.stroke_path(&path, &paint(rgb), &stroke, Transform::identity(), None);
    }
}

/// Paints `mark` in `rgb` with a dark outline.
fn paint_mark(pixmap: &mut Pixmap, mark: &Mark, rgb: [u8; 3]) {
    match *mark {
        Mark::Stroke { a, b, width } => {
            stroke_line(pixmap, a, b, width + 2.0, OUTLINE, LineCap::Round);
            stroke_line(pixmap, a, b, width, rgb, LineCap::Round);
        }
        Mark::Disc { c, r } => {
            for (radius, colour) in [(r + 1.0, OUTLINE), (r, rgb)] {
                if let Some(path) = PathBuilder::from_circle(c.x, c.y, radius.max(0.5)) {
                    pixmap.fill_path(
                        &path,
                        &paint(colour),
                        FillRule::Winding,
                        Transform::identity(),
                        None,
                    );
                }
            }
        }
        Mark::Polygon(ref points) => {
            let mut pb = PathBuilder::new();
            for (k, p) in points.iter().enumerate() {
                if k == 0 {
                    pb.move_to(p.x, p.y);
                } else {
                    pb.line_to(p.x, p.y);
                }
            }
            pb.close();
            if let Some(path) = pb.finish() {
                pixmap.fill_path(
                    &path,
                    &paint(rgb),
                    FillRule::Winding,
                    Transform::identity(),
                    None,
                );
                let stroke = Stroke { width: 1.0, ..Stroke::default() };
                pixmap.stroke_path(&path, &paint(OUTLINE), &stroke, Transform::identity(), None);
            }
        }
    }
}

/// The convex hull of `points`, counter-clockwise (Andrew's monotone chain).
fn convex_hull(mut points: Vec<Vec2>) -> Vec<Vec2> {
    points.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    if points.len() < 3 {
        return points;
    }
    let cross = |o: Vec2, a: Vec2, b: Vec2| (a - o).perp_dot(b - o);
    let mut hull: Vec<Vec2> = Vec::with_capacity(2 * points.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Vec2>> =
            if pass == 0 { Box::new(points.iter()) } else { Box::new(points.iter().rev()) };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop(); // the last point of each chain starts the other
    }
    hull
}

/// A sibling of `path` to write into before renaming over it.
fn tmp_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

/// Resets `env` with [`RENDER_SEED`], runs `policy` for `steps` steps and writes env 0 as an
/// animated GIF to `path`: `steps + 1` frames, the reset state first. `policy` gets every env's
/// observation (`num_envs × obs_dim`) and returns every env's action. The file appears whole
/// or not at all (written beside `path`, then renamed). An env with nothing to draw is
/// `Error::Env`; a policy's wrong-length or NaN action is the env's `Error::Env`.
pub fn render_gif(
    env: &mut dyn VecEnv,
    steps: usize,
    policy: &mut dyn FnMut(&[f32]) -> Vec<f32>,
    path: &Path,
) -> Result<()> {
    if env.bodies(0).is_empty() {
        return Err(Error::Env(format!("{}: the env reports no bodies to draw", env.name())));
    }
    let tmp = tmp_path(path);
    let written = write_gif(env, steps, policy, &tmp);
    if let Err(e) = written {
        // Best effort: the temporary file is ours and half-written.
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

fn write_gif(
    env: &mut dyn VecEnv,
    steps: usize,
    policy: &mut dyn FnMut(&[f32]) -> Vec<f32>,
    tmp: &Path,
) -> Result<()> {
    let gif_err = |e: gif::EncodingError| match e {
        gif::EncodingError::Io(io) => Error::io(tmp, io),
        other => Error::Other(format!("{}: GIF encoding failed: {other}", tmp.display())),
    };
    let file = File::create(tmp).map_err(|e| Error::io(tmp, e))?;
    let mut encoder = gif::Encoder::new(BufWriter::new(file), WIDTH as u16, HEIGHT as u16, &[])
        .map_err(gif_err)?;
    encoder.set_repeat(gif::Repeat::Infinite).map_err(gif_err)?;
    let mut renderer = Renderer::for_env(env.name());
    let mut obs = env.reset(RENDER_SEED).to_vec();
    for t in 0..=steps {
        if t > 0 {
            let actions = policy(&obs);
            obs = env.step(&actions)?.obs.to_vec();
        }
        let mut image = renderer.draw(&env.bodies(0))?;
        let mut frame = gif::Frame::from_rgba_speed(
            WIDTH as u16,
            HEIGHT as u16,
            &mut image.rgba,
            QUANTIZE_SPEED,
        );
        frame.delay = FRAME_DELAY_CS;
        encoder.write_frame(&frame).map_err(gif_err)?;
    }
    let mut out = encoder.into_inner().map_err(|e| Error::io(tmp, e))?;
    out.flush().map_err(|e| Error::io(tmp, e))?;
    out.get_ref().sync_all().map_err(|e| Error::io(tmp, e))
}
