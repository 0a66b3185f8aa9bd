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
//   u       = clip(a, -2, 2), then through the env's delay line of k = latency torques: slot
//             `head` is applied and u takes its place, head = (head + 1) mod k (k = 0 applies u)
//   reward  = -(norm(θ)² + 0.1·θ̇² + 0.001·u²)         norm(θ) = θ - 2π·floor((θ + π)/2π)
//   θ̇'      = clip(θ̇ + (3g/(2l)·sin θ + c·u)·dt, -8, 8)  c = 3/(m l²)·gain/mass_scale, per env
//   θ'      = θ + θ̇'·dt
//   obs     = [cos θ', sin θ', θ̇'] + σ·N(0, 1) each, from the stream (seed, noise_base + env),
//             σ the episode's noise level (nothing drawn where σ = 0), then the last `hist`
//             clipped torques u as sent (before the delay line), newest first, zero at an
//             episode's start (`env::LastActions`); a row is 3 + hist wide, and the history
//             is kept in the rows of obs themselves, not in the state
//
// Truncated at `max_steps` (200), never terminated. final_obs always holds the observation the
// step reached; an env that truncates writes (return, length) to episode_end, then resets in
// place and writes its first observation to obs:
// first the episode's parameters as `Randomization::sample` draws them (latency, mass,
// friction, damping, gain, noise level, each only where its range is not a point; the pendulum
// uses all but friction and damping), then θ ~ U(-π, π), θ̇ ~ U(-1, 1), drawn as
// `rng::Stream::uniform` draws them, lane 0 of rng_hash(seed, stream_base + env, counter) with
// the env's own counter, so a GPU reset and a CPU reset of the same env with the same counter
// give the same state; the delay line starts empty (zero torques). terminated and truncated
// are f32 0/1 so that on-device algorithms use them as masks directly. At nominal parameters
// every output is the CPU's bit for bit; c = 3·gain/mass (a division) and the noise's
// Box–Muller (log, cos) are within the driver's ulps of the CPU's.
//
// Bindings (group 0):
//   0 uniform  PendulumParams { n, seed_lo, seed_hi, stream_base, max_steps, zero (always 0),
//              noise_base, the latency range, hist and the parameters' ranges }
//   1 storage  state: array<PendulumState>  (rw)  θ, θ̇, steps, return, reset counter, c, noise
//                                                 level, latency, delay head, noise counter,
//                                                 the delay line (MAX_LATENCY torques)
//   2 storage  actions: array<f32>          (r)   n
//   3 storage  obs: array<f32>              (rw)  (3 + hist)·n, env-major
//   4 storage  final_obs: array<f32>        (rw)  (3 + hist)·n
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
const MAX_LATENCY: u32 = 8u;

struct PendulumParams {
    n: u32,
    seed_lo: u32,
    seed_hi: u32,
    stream_base: u32,
    max_steps: u32,
    // Always 0, but unknown to the compiler: see `rounded`.
    zero: u32,
    noise_base: u32,
    lat_min: u32,
    lat_max: u32,
    hist: u32,
    mass: vec2<f32>,
    friction: vec2<f32>,
    damping: vec2<f32>,
    gain: vec2<f32>,
    noise: vec2<f32>,
}

struct PendulumState {
    theta: f32,
    theta_dot: f32,
    steps: u32,
    ret: f32,
    counter: u32,
    torque_coef: f32,
    noise_std: f32,
    latency: u32,
    head: u32,
    noise_counter: u32,
    _pad0: u32,
    _pad1: u32,
    delay: array<f32, 8>,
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

// `Range::sample`: the point itself, or one uniform draw.
fn draw_range(env: u32, counter: ptr<function, u32>, r: vec2<f32>) -> f32 {
    if r.x == r.y {
        return r.x;
    }
    return draw_uniform(env, counter, r.x, r.y);
}

// `Stream::below(k)`: the high word of the 64-bit product x·k, from 16-bit halves (k < 2¹⁶).
fn draw_below(env: u32, counter: ptr<function, u32>, k: u32) -> u32 {
    let x = rng_hash(pp.seed_lo, pp.seed_hi, pp.stream_base + env, *counter).x;
    *counter = *counter + 1u;
    return ((x >> 16u) * k + (((x & 0xffffu) * k) >> 16u)) >> 16u;
}

// `o` plus the env's observation noise, advancing its noise counter.
fn add_noise(env: u32, s: ptr<function, PendulumState>, o: vec3<f32>) -> vec3<f32> {
    if (*s).noise_std <= 0.0 {
        return o;
    }
    var out = o;
    for (var k = 0u; k < 3u; k++) {
        let h = rng_hash(pp.seed_lo, pp.seed_hi, pp.noise_base + env, (*s).noise_counter);
        (*s).noise_counter = (*s).noise_counter + 1u;
        out[k] = out[k] + (*s).noise_std * rng_box_muller(h.x, h.y).x;
    }
    return out;
}

@compute @workgroup_size(WG)
fn pendulum_step(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if i >= pp.n { return; }
    var s = state[i];

    var u = clamp(actions[i], -MAX_TORQUE, MAX_TORQUE);
    // The history lives in the observation rows themselves: obs holds the torques sent before
    // this step, and final_obs gets them shifted by one with u in front.
    let row = (3u + pp.hist) * i;
    for (var j = pp.hist; j > 1u; j--) {
        final_obs[row + 2u + j] = obs[row + 1u + j];
    }
    if pp.hist > 0u {
        final_obs[row + 3u] = u;
    }
    if s.latency > 0u {
        let held = s.delay[s.head];
        s.delay[s.head] = u;
        u = held;
        s.head = (s.head + 1u) % s.latency;
    }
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
    let o = add_noise(i, &s, vec3<f32>(sc.y, sc.x, next_thd));
    final_obs[row] = o.x;
    final_obs[row + 1u] = o.y;
    final_obs[row + 2u] = o.z;

    let trunc = s.steps >= pp.max_steps;
    if trunc {
        episode_end[i] = vec2<f32>(s.ret, f32(s.steps));
        var counter = s.counter;
        var latency = pp.lat_min;
        if pp.lat_min != pp.lat_max {
            latency += draw_below(i, &counter, pp.lat_max - pp.lat_min + 1u);
        }
        let mass = draw_range(i, &counter, pp.mass);
        _ = draw_range(i, &counter, pp.friction);
        _ = draw_range(i, &counter, pp.damping);
        let gain = draw_range(i, &counter, pp.gain);
        s.noise_std = draw_range(i, &counter, pp.noise);
        s.torque_coef = rounded(3.0 * gain) / mass;
        s.latency = latency;
        s.head = 0u;
        for (var k = 0u; k < MAX_LATENCY; k++) {
            s.delay[k] = 0.0;
        }
        s.theta = draw_uniform(i, &counter, -PI, PI);
        s.theta_dot = draw_uniform(i, &counter, -1.0, 1.0);
        s.counter = counter;
        s.steps = 0u;
        s.ret = 0.0;
        let sc0 = sin_cos_pi(s.theta);
        let o0 = add_noise(i, &s, vec3<f32>(sc0.y, sc0.x, s.theta_dot));
        obs[row] = o0.x;
        obs[row + 1u] = o0.y;
        obs[row + 2u] = o0.z;
        for (var j = 0u; j < pp.hist; j++) {
            obs[row + 3u + j] = 0.0;
        }
    } else {
        episode_end[i] = vec2<f32>(0.0, 0.0);
        obs[row] = o.x;
        obs[row + 1u] = o.y;
        obs[row + 2u] = o.z;
        for (var j = 0u; j < pp.hist; j++) {
            obs[row + 3u + j] = final_obs[row + 3u + j];
        }
    }
    terminated[i] = 0.0;
    truncated[i] = select(0.0, 1.0, trunc);
    state[i] = s;
}
