//! Contact detection for the geom pairs the locomotion models need: plane against sphere and
//! capsule, and capsule against capsule. Conventions are MuJoCo's (`engine_collision_primitive.c`,
//! `engine_collision_driver.c`; MJX `collision_primitive.py`): the normal points from geom1 to
//! geom2, `dist` is the signed surface distance, the contact point lies midway between the
//! surfaces, and a contact exists while `dist <= margin`.

use glam::DVec3;

use super::data::{Contact, Data};
use super::model::{GeomType, Model};

/// Fills `d.contacts[..d.ncon]` from the geom frames of [`super::kinematics::kinematics`].
pub fn collide(m: &Model, d: &mut Data) {
    d.ncon = 0;
    for (p, pair) in m.pairs.iter().enumerate() {
        let (g1, g2) = (pair.geom1, pair.geom2);
        let (k1, k2) = (m.geoms[g1].kind, m.geoms[g2].kind);
        let (s1, s2) = (m.geoms[g1].size, m.geoms[g2].size);
        let (pos1, pos2) = (d.geom_xpos[g1], d.geom_xpos[g2]);
        let margin = pair.margin;
        let mut found = [Found::NONE; 2];
        let n = match (k1, k2) {
            (GeomType::Plane, GeomType::Sphere) => {
                plane_sphere(d.geom_xmat[g1].col(2), pos1, pos2, s2[0], margin, &mut found[0])
            }
            (GeomType::Plane, GeomType::Capsule) => {
                let normal = d.geom_xmat[g1].col(2);
                let axis = d.geom_xmat[g2].col(2);
                let seg = axis * s2[1];
                let mut n = 0;
                for end in [pos2 + seg, pos2 - seg] {
                    if plane_sphere(normal, pos1, end, s2[0], margin, &mut found[n]) == 1 {
                        // MuJoCo aligns a capsule contact's first tangent with the capsule.
                        found[n].tangent = axis;
                        n += 1;
                    }
                }
                n
            }
            (GeomType::Sphere, GeomType::Sphere) => {
                sphere_sphere(pos1, s1[0], pos2, s2[0], margin, &mut found[0])
            }
            (GeomType::Sphere, GeomType::Capsule) => {
                let axis = d.geom_xmat[g2].col(2);
                let x = axis.dot(pos1 - pos2).clamp(-s2[1], s2[1]);
                sphere_sphere(pos1, s1[0], pos2 + axis * x, s2[0], margin, &mut found[0])
            }
            (GeomType::Capsule, GeomType::Capsule) => capsule_capsule(
                pos1,
                d.geom_xmat[g1].col(2) * s1[1],
                s1[0],
                pos2,
                d.geom_xmat[g2].col(2) * s2[1],
                s2[0],
                margin,
                &mut found,
            ),
            _ => 0,
        };
        for f in &found[..n] {
            d.contacts[d.ncon] = Contact {
                pos: f.pos,
                frame: make_frame(f.normal, f.tangent),
                dist: f.dist,
                pair: p,
                row: 0,
                mu: pair.mu,
            };
            d.ncon += 1;
        }
    }
}

#[derive(Clone, Copy)]
struct Found {
    pos: DVec3,
    normal: DVec3,
    tangent: DVec3,
    dist: f64,
}

impl Found {
    const NONE: Found =
        Found { pos: DVec3::ZERO, normal: DVec3::Z, tangent: DVec3::ZERO, dist: 0.0 };
}

/// A plane (normal `n` through `p`) against a sphere at `c` of radius `r`.
fn plane_sphere(n: DVec3, p: DVec3, c: DVec3, r: f64, margin: f64, out: &mut Found) -> usize {
    let cdist = (c - p).dot(n);
    if cdist > margin + r {
        return 0;
    }
    let dist = cdist - r;
    *out = Found { pos: c - n * (dist / 2.0 + r), normal: n, tangent: DVec3::ZERO, dist };
    1
}

fn sphere_sphere(c1: DVec3, r1: f64, c2: DVec3, r2: f64, margin: f64, out: &mut Found) -> usize {
    let dif = c2 - c1;
    let reach = margin + r1 + r2;
    if dif.length_squared() > reach * reach {
        return 0;
    }
    let len = dif.length();
    let dist = len - r1 - r2;
    // Coincident centres: any normal will do; MuJoCo's fallback is +x for parallel axes.
    let normal = if len < 1e-15 { DVec3::X } else { dif / len };
    *out = Found { pos: c1 + normal * (r1 + dist / 2.0), normal, tangent: DVec3::ZERO, dist };
    1
}

/// Two capsules: segments `c ± a` (`a` the scaled axis) with radii `r`. Non-parallel segments
/// touch at their closest points; parallel ones at both ends of the first, as MuJoCo does.
#[allow(clippy::too_many_arguments)]
fn capsule_capsule(
    c1: DVec3,
    a1: DVec3,
    r1: f64,
    c2: DVec3,
    a2: DVec3,
    r2: f64,
    margin: f64,
    out: &mut [Found; 2],
) -> usize {
    let dif = c1 - c2;
    let ma = a1.dot(a1);
    let mb = -a1.dot(a2);
    let mc = a2.dot(a2);
    let u = -a1.dot(dif);
    let v = a2.dot(dif);
    let det = ma * mc - mb * mb;
    if det.abs() >= 1e-15 {
        // Minimise |c1 + x1 a1 - c2 - x2 a2|² over x1, x2 ∈ [-1, 1]: the free optimum, then
        // each coordinate clipped with the other re-optimised.
        let mut x1 = (mc * u - mb * v) / det;
        let mut x2 = (ma * v - mb * u) / det;
        if x1 > 1.0 {
            x1 = 1.0;
            x2 = (v - mb) / mc;
        } else if x1 < -1.0 {
            x1 = -1.0;
            x2 = (v + mb) / mc;
        }
        if x2 > 1.0 {
            x2 = 1.0;
            x1 = ((u - mb) / ma).clamp(-1.0, 1.0);
        } else if x2 < -1.0 {
            x2 = -1.0;
            x1 = ((u + mb) / ma).clamp(-1.0, 1.0);
        }
        sphere_sphere(c1 + a1 * x1, r1, c2 + a2 * x2, r2, margin, &mut out[0])
    } else {
        let mut n = 0;
        for (end, s) in [(c1 + a1, 1.0), (c1 - a1, -1.0)] {
            let x2 = ((v - s * mb) / mc).clamp(-1.0, 1.0);
            n += sphere_sphere(end, r1, c2 + a2 * x2, r2, margin, &mut out[n]);
        }
        n
    }
}

/// The contact frame from its normal and a suggested first tangent, as MuJoCo's
/// `mju_makeFrame`: without a suggestion the tangent starts as +y (or +z when the normal is
/// close to ±y), is made orthogonal to the normal, and the second tangent is normal × first.
pub fn make_frame(normal: DVec3, tangent: DVec3) -> [DVec3; 3] {
    let n = normal.normalize();
    let mut t = tangent;
    if t.length() < 0.5 {
        t = if n.y.abs() < 0.5 { DVec3::Y } else { DVec3::Z };
    }
    t = (t - n * n.dot(t)).normalize();
    [n, t, n.cross(t)]
}
