// pendulum.wgsl: Gymnasium Pendulum-v1, one thread per env, state resident on the GPU.
// Prepended with rng.wgsl (rng_hash, rng_unit).
//
// Source: gymnasium/envs/classic_control/pendulum.py (Gymnasium 1.x), g = 10, m = 1, l = 1,
// dt = 0.05, max speed 8, max torque 2. The same step as `src/env/pendulum.rs` (`PendulumVec`),
// operation for operation, including its branch-free polynomial sin/cos, so that the two agree
// bit for bit. WGSL lets a driver fuse `a * b + c` into an FMA (one rounding where the CPU
// rounds twice) and reassociate `k * (r * y)`; lavapipe does both, and one ulp a step grows to
// 1e-2 in θ̇ over an episode (the upright equilibrium is unstable). So every product that feeds
// an add, and every value a constant multiplies, goes through `rounded`, which no compiler can
// see through (see there). What is left is IEEE adds, multiplies, floor, clamp and select, which
// Vulkan, Metal and D3D12 round as the CPU does; constants are the CPU's f32 ones.
//
//   u       = clip(a, -2, 2)
//   reward  = -(norm(θ)² + 0.1·θ̇² + 0.001·u²)         norm(θ) = θ - 2π·floor((θ + π)/2π)
//   θ̇'      = clip(θ̇ + (3g/(2l)·sin θ + c·u)·dt, -8, 8)  c = 3/(m l²)·gain/mass_scale, per env
//   θ'      = θ + θ̇'·dt
//   obs     = [cos θ', sin θ', θ̇']
//
// Truncated at `max_steps` (200), never terminated. final_obs always holds the observation the
// step reached; an env that truncates writes (return, length) to episode_end, then resets in
// place and writes its first observation to obs:
// θ ~ U(-π, π), θ̇ ~ U(-1, 1), drawn as `rng::Stream::uniform` draws them, lane 0 of
// rng_hash(seed, stream_base + env, counter) with the env's own counter, so a GPU reset and a
// CPU reset of the same env with the same counter give the same state. Randomised parameters
// are not resampled here: the host writes each env's torque coefficient `c`; observation noise
// and latency are CPU-only. terminated and truncated are f32 0/1 so that on-device algorithms
// use them as masks directly.
//
// Bindings (group 0):
//   0 uniform  PendulumParams { n, seed_lo, seed_hi, stream_base, max_steps, zero (always 0) }
//   1 storage  state: array<PendulumState>  (rw)  θ, θ̇, steps, return, reset counter, c
//   2 storage  actions: array<f32>          (r)   n
//   3 storage  obs: array<f32>              (rw)  3n, env-major
//   4 storage  final_obs: array<f32>        (rw)  3n
//   5 storage  reward: array<f32>           (rw)  n
//   6 storage  terminated: array<f32>       (rw)  n: always 0 (Pendulum-v1 never terminates)
//   7 storage  truncated: array<f32>        (rw)  n: 1 where the episode hit max_steps, else 0
//   8 storage  episode_end: array<vec2<f32>> (rw) n: (return, length) where truncated, else (0, 0)

override WG: u32 = 256u;

const PI: f32 = 3.14159265358979;
const TAU: f32 = 6.28318530717959;
const FRAC_PI_2: f32 = 1.57079632679490;
const DT: f32 = 0.05;
const GRAVITY_COEF: f32 = 15.0; // 3g/(2l)
const MAX_SPEED: f32 = 8.0;
const MAX_TORQUE: f32 = 2.0;

struct PendulumParams {
    n: u32,
    seed_lo: u32,
    seed_hi: u32,
    stream_base: u32,
    max_steps: u32,
    // Always 0, but unknown to the compiler: see `rounded`.
    zero: u32,
    _pad1: u32,
    _pad2: u32,
}

struct PendulumState {
    theta: f32,
    theta_dot: f32,
    steps: u32,
    ret: f32,
    counter: u32,
    torque_coef: f32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> pp: PendulumParams;
@group(0) @binding(1) var<storage, read_write> state: array<PendulumState>;
@group(0) @binding(2) var<storage, read> actions: array<f32>;
@group(0) @binding(3) var<storage, read_write> obs: array<f32>;
@group(0) @binding(4) var<storage, read_write> final_obs: array<f32>;
@group(0) @binding(5) var<storage, read_write> reward: array<f32>;
@group(0) @binding(6) var<storage, read_write> terminated: array<f32>;
@group(0) @binding(7) var<storage, read_write> truncated: array<f32>;
@group(0) @binding(8) var<storage, read_write> episode_end: array<vec2<f32>>;

// `x`, rounded to f32 here. XOR with a uniform the compiler cannot know is 0 makes the value
// opaque: it cannot be fused into an FMA with the add that consumes it, nor reassociated with the
// multiply that consumes it. One integer op each, on a memory-bound kernel.
fn rounded(x: f32) -> f32 {
    return bitcast<f32>(bitcast<u32>(x) ^ pp.zero);
}

fn angle_normalize(x: f32) -> f32 {
    return x - rounded(TAU * floor((x + PI) * (1.0 / TAU)));
}

// (sin x, cos x) for x in [-π, π]: reflect into [-π/2, π/2], then Taylor to x¹¹ / x¹², as
// `sin_cos_pi` in src/env/pendulum.rs.
fn sin_cos_pi(x: f32) -> vec2<f32> {
    let reflect = abs(x) > FRAC_PI_2;
    let r = select(x, sign(x) * (PI - abs(x)), reflect);
    let r2 = r * r;
    // Horner, innermost first, as in the CPU's one-expression form.
    var s = -1.0 / 6.0 + rounded(r2 * (1.0 / 120.0 + rounded(r2 * (-1.0 / 5040.0
        + rounded(r2 * (1.0 / 362880.0 + rounded(r2 * (-1.0 / 39916800.0))))))));
    s = r * (1.0 + rounded(r2 * s));
    var c = -1.0 / 720.0 + rounded(r2 * (1.0 / 40320.0
        + rounded(r2 * (-1.0 / 3628800.0 + rounded(r2 * (1.0 / 479001600.0))))));
    c = 1.0 + rounded(r2 * (-0.5 + rounded(r2 * (1.0 / 24.0 + rounded(r2 * c)))));
    // Rounded on the way out too, so that a caller's `k * sin` is not reassociated into the polynomial.
    return vec2<f32>(rounded(s), rounded(select(c, -c, reflect)));
}

// `rng::Stream::uniform(lo, hi)` on the env's stream, advancing its counter.
fn draw_uniform(env: u32, counter: ptr<function, u32>, lo: f32, hi: f32) -> f32 {
    let h = rng_hash(pp.seed_lo, pp.seed_hi, pp.stream_base + env, *counter);
    *counter = *counter + 1u;
    return lo + rounded((hi - lo) * rng_unit(h.x));
}

@compute @workgroup_size(WG)
fn pendulum_step(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if i >= pp.n { return; }
    var s = state[i];

    let u = clamp(actions[i], -MAX_TORQUE, MAX_TORQUE);
    let wrapped = angle_normalize(s.theta);
    let r = -(rounded(wrapped * wrapped) + rounded(rounded(0.1 * s.theta_dot) * s.theta_dot)
        + rounded(rounded(0.001 * u) * u));
    let sin_th = sin_cos_pi(wrapped).x;
    let accel = rounded(GRAVITY_COEF * sin_th) + rounded(s.torque_coef * u);
    let next_thd = clamp(s.theta_dot + rounded(accel * DT), -MAX_SPEED, MAX_SPEED);
    let next_th = s.theta + rounded(next_thd * DT);
    let sc = sin_cos_pi(angle_normalize(next_th));

    s.theta = next_th;
    s.theta_dot = next_thd;
    s.steps = s.steps + 1u;
    s.ret = s.ret + r;
    reward[i] = r;
    final_obs[3u * i] = sc.y;
    final_obs[3u * i + 1u] = sc.x;
    final_obs[3u * i + 2u] = next_thd;

    let trunc = s.steps >= pp.max_steps;
    if trunc {
        episode_end[i] = vec2<f32>(s.ret, f32(s.steps));
        var counter = s.counter;
        s.theta = draw_uniform(i, &counter, -PI, PI);
        s.theta_dot = draw_uniform(i, &counter, -1.0, 1.0);
        s.counter = counter;
        s.steps = 0u;
        s.ret = 0.0;
        let sc0 = sin_cos_pi(s.theta);
        obs[3u * i] = sc0.y;
        obs[3u * i + 1u] = sc0.x;
        obs[3u * i + 2u] = s.theta_dot;
    } else {
        episode_end[i] = vec2<f32>(0.0, 0.0);
        obs[3u * i] = sc.y;
        obs[3u * i + 1u] = sc.x;
        obs[3u * i + 2u] = next_thd;
    }
    terminated[i] = 0.0;
    truncated[i] = select(0.0, 1.0, trunc);
    state[i] = s;
}
