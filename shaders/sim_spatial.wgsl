// sim_spatial.wgsl: quaternions and spatial (6D) algebra in MuJoCo's com-based convention, the
// twin of `src/sim/spatial.rs` and the quaternion half of `src/sim/kinematics.rs`. No bindings.
//
// Quaternions are vec4 (x, y, z, w) with the Hamilton product; motions are [angular; linear]
// and forces [torque; force] (Featherstone, Rigid Body Dynamics Algorithms, 2008, ch. 2):
//   v ×ₘ m = (ω × ω_m, ω × v_m + v × ω_m),   v ×* f = (ω × τ + v × f, ω × f),
//   I v    = (rot ω + h × v, m v − h × ω)     for the inertia (rot, h = m c, m).

fn qmul(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(a.w * b.xyz + b.w * a.xyz + cross(a.xyz, b.xyz), a.w * b.w - dot(a.xyz, b.xyz));
}

fn qrot(q: vec4<f32>, v: vec3<f32>) -> vec3<f32> {
    let t = 2.0 * cross(q.xyz, v);
    return v + q.w * t + cross(q.xyz, t);
}

fn qmat(q: vec4<f32>) -> mat3x3<f32> {
    let x2 = q.x + q.x;
    let y2 = q.y + q.y;
    let z2 = q.z + q.z;
    let xx = q.x * x2;
    let xy = q.x * y2;
    let xz = q.x * z2;
    let yy = q.y * y2;
    let yz = q.y * z2;
    let zz = q.z * z2;
    let wx = q.w * x2;
    let wy = q.w * y2;
    let wz = q.w * z2;
    return mat3x3<f32>(
        vec3<f32>(1.0 - (yy + zz), xy + wz, xz - wy),
        vec3<f32>(xy - wz, 1.0 - (xx + zz), yz + wx),
        vec3<f32>(xz + wy, yz - wx, 1.0 - (xx + yy)),
    );
}

fn axis_angle(axis: vec3<f32>, angle: f32) -> vec4<f32> {
    let h = 0.5 * angle;
    return vec4<f32>(axis * sin(h), cos(h));
}

// The normalised quaternion stored (w, x, y, z) at qpos[a..a+4]; zero reads as the identity.
fn quat_wxyz(a: u32) -> vec4<f32> {
    let q = vec4<f32>(qpos[a + 1u], qpos[a + 2u], qpos[a + 3u], qpos[a]);
    let n = length(q);
    if n < 1e-15 || !finite(n) {
        return vec4<f32>(0.0, 0.0, 0.0, 1.0);
    }
    return q / n;
}

fn outer(c: vec3<f32>) -> mat3x3<f32> {
    return mat3x3<f32>(c * c.x, c * c.y, c * c.z);
}
