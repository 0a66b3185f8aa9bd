// sim_collision.wgsl: contacts for plane–sphere, plane–capsule, sphere–sphere, sphere–capsule
// and capsule–capsule pairs, with MuJoCo's conventions (engine_collision_primitive.c; MJX
// collision_primitive.py). The twin of `src/sim/collision.rs`. No bindings beyond
// sim_model.wgsl's.
//
//   normal from geom1 to geom2; dist = signed surface distance; the point lies midway between
//   the surfaces; a contact exists while dist ≤ margin. A capsule against a plane touches at
//   both segment ends, its first tangent along the capsule; two capsules at their segments'
//   closest points (both ends of the first when parallel).

fn add_contact(pos: vec3<f32>, normal: vec3<f32>, tangent: vec3<f32>, dist: f32, p: u32) {
    // MuJoCo's mju_makeFrame: the suggested tangent, else +y (+z near ±y), made orthogonal.
    let n = normalize(normal);
    var t = tangent;
    if length(t) < 0.5 {
        t = select(vec3<f32>(0.0, 0.0, 1.0), vec3<f32>(0.0, 1.0, 0.0), abs(n.y) < 0.5);
    }
    t = normalize(t - n * dot(n, t));
    let c = ncon;
    con_pos[c] = pos;
    con_n[c] = n;
    con_t1[c] = t;
    con_t2[c] = cross(n, t);
    con_dist[c] = dist;
    con_pair[c] = p;
    con_row[c] = 0u;
    con_mu[c] = pair_mu(p);
    ncon = c + 1u;
}

fn plane_sphere(n: vec3<f32>, pp: vec3<f32>, c: vec3<f32>, r: f32, margin: f32, tangent: vec3<f32>, p: u32) {
    let cdist = dot(c - pp, n);
    if cdist > margin + r {
        return;
    }
    let dist = cdist - r;
    add_contact(c - n * (dist / 2.0 + r), n, tangent, dist, p);
}

fn sphere_sphere(c1: vec3<f32>, r1: f32, c2: vec3<f32>, r2: f32, margin: f32, p: u32) {
    let dif = c2 - c1;
    let reach = margin + r1 + r2;
    if dot(dif, dif) > reach * reach {
        return;
    }
    let len = length(dif);
    let dist = len - r1 - r2;
    var normal = vec3<f32>(1.0, 0.0, 0.0);
    if len >= 1e-15 {
        normal = dif / len;
    }
    add_contact(c1 + normal * (r1 + dist / 2.0), normal, vec3<f32>(0.0), dist, p);
}

fn capsule_capsule(c1: vec3<f32>, a1: vec3<f32>, r1: f32, c2: vec3<f32>, a2: vec3<f32>, r2: f32, margin: f32, p: u32) {
    let dif = c1 - c2;
    let ma = dot(a1, a1);
    let mb = -dot(a1, a2);
    let mc = dot(a2, a2);
    let u = -dot(a1, dif);
    let v = dot(a2, dif);
    let det = ma * mc - mb * mb;
    if abs(det) >= 1e-15 {
        var x1 = (mc * u - mb * v) / det;
        var x2 = (ma * v - mb * u) / det;
        if x1 > 1.0 {
            x1 = 1.0;
            x2 = (v - mb) / mc;
        } else if x1 < -1.0 {
            x1 = -1.0;
            x2 = (v + mb) / mc;
        }
        if x2 > 1.0 {
            x2 = 1.0;
            x1 = clamp((u - mb) / ma, -1.0, 1.0);
        } else if x2 < -1.0 {
            x2 = -1.0;
            x1 = clamp((u + mb) / ma, -1.0, 1.0);
        }
        sphere_sphere(c1 + a1 * x1, r1, c2 + a2 * x2, r2, margin, p);
    } else {
        for (var e = 0u; e < 2u; e++) {
            let s = select(-1.0, 1.0, e == 0u);
            let x2 = clamp((v - s * mb) / mc, -1.0, 1.0);
            sphere_sphere(c1 + a1 * s, r1, c2 + a2 * x2, r2, margin, p);
        }
    }
}

fn collide() {
    ncon = 0u;
    for (var p = 0u; p < NP; p++) {
        let g1 = pair_geom1(p);
        let g2 = pair_geom2(p);
        let k1 = geom_kind(g1);
        let k2 = geom_kind(g2);
        let s1 = geom_size(g1);
        let s2 = geom_size(g2);
        let pos1 = geom_xpos[g1];
        let pos2 = geom_xpos[g2];
        let margin = pair_margin(p);
        if k1 == GEOM_PLANE && k2 == GEOM_SPHERE {
            plane_sphere(geom_xmat[g1][2], pos1, pos2, s2.x, margin, vec3<f32>(0.0), p);
        } else if k1 == GEOM_PLANE && k2 == GEOM_CAPSULE {
            let normal = geom_xmat[g1][2];
            let axis = geom_xmat[g2][2];
            let seg = axis * s2.y;
            plane_sphere(normal, pos1, pos2 + seg, s2.x, margin, axis, p);
            plane_sphere(normal, pos1, pos2 - seg, s2.x, margin, axis, p);
        } else if k1 == GEOM_SPHERE && k2 == GEOM_SPHERE {
            sphere_sphere(pos1, s1.x, pos2, s2.x, margin, p);
        } else if k1 == GEOM_SPHERE && k2 == GEOM_CAPSULE {
            let axis = geom_xmat[g2][2];
            let x = clamp(dot(axis, pos1 - pos2), -s2.y, s2.y);
            sphere_sphere(pos1, s1.x, pos2 + axis * x, s2.x, margin, p);
        } else if k1 == GEOM_CAPSULE && k2 == GEOM_CAPSULE {
            capsule_capsule(pos1, geom_xmat[g1][2] * s1.y, s1.x, pos2, geom_xmat[g2][2] * s2.y, s2.x, margin, p);
        }
    }
}
