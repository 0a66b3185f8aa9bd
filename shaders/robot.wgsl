// robot.wgsl: HalfCheetah-v5, Hopper-v5 and Ant-v5 resident on the GPU, one invocation per
// world. An env step is FRAME_SKIP × STAGES dispatches, (`phase`, `stage`) = (0, 0), (0, 1), ...,
// each one integrator stage of a physics step of sim_*.wgsl from the state buffer and back
// (the first dispatch also takes the actions); the last one then computes the observation,
// reward, termination, time limit and auto-reset on the device. One stage per dispatch, not a
// loop of them: each dispatch stays within lavapipe's loop limit (src/sim/gpu.rs, `stages`),
// and a dispatch per stage costs a GPU nothing. The twin of `src/env/locomotion.rs`
// under `env::Vectorized`, with its domain randomisation, observation noise and action latency.
// Prepended with rng.wgsl, the model prelude, sim_*.wgsl, and the task's constants (TASK, OD,
// EXCL, CTRL_COST, RESET_NOISE, DT, FRAME_SKIP, LAT_CAP, HIST, OW; src/env/robot_gpu.rs).
//
//   a'      = clamp(a, −1, 1), then through the world's delay line of k = latency actions:
//             the line's slot `head` is applied and a' takes its place, head = (head + 1) mod k
//             (k = 0 applies a'; a new episode's line holds zeros)
//   u       = clamp(lo + ½(a' + 1)(hi − lo), lo, hi)            [lo, hi] = ctrlrange
//   ẋ       = (x_after − x_before)/DT,  x the root's qpos[0]; for the ant the torso's xpos.x,
//             which after an RK4 step is the last stage's (kept in `torso_x` between steps)
//   reward  = cheetah: ẋ − 0.1‖u‖²;  hopper: ẋ + healthy − 0.001‖u‖²;
//             ant: ẋ + healthy − 0.5‖u‖² − 5·10⁻⁴ ‖clip(cfrc_ext, ±1)‖²
//   obs     = qpos[EXCL:], qvel (the hopper's clipped to ±10), then the last HIST clipped
//             actions a' as sent (before the delay line), newest first, zero at an episode's
//             start (`env::LastActions`); a row is OW = OD + HIST × NU wide
//   healthy = hopper: |qpos[2:], qvel| < 100, z > 0.7, |angle| < 0.2; ant: finite, z ∈ [0.2, 1]
//   noise   = every observation written (final_obs, then a reset's first obs) gets
//             + σ·N(0, 1) per component from the stream (seed, noise_base + world), σ the
//             episode's noise level; nothing is drawn where σ = 0
// A step that faults (a non-finite state) terminates with reward 0 and the last observation.
// terminated wins over truncated (steps ≥ max_steps) on the same step. An env that ends writes
// (return, length) to episode_end, then resets in place from its stream (seed, stream_base +
// world): first the randomised parameters (latency, mass, friction, damping, gain, noise level,
// each drawn only where its range is not a point), then qpos₀ + U(±noise) and q̇ = noise·N(0, 1)
// (the hopper's U(±noise)), in the order and with the counters `Vectorized`, `Randomization::
// sample` and `Robot::reset` use on the CPU.
//
// Bindings (group 0):
//   0 uniform  RobotParams
//   1 storage  model (r)                 sim_model.wgsl
//   2 storage  state: array<f32>   (rw)  n × STATE_W: qpos, qvel, mass, friction, damping, gain,
//                                        torso_x, return, steps, the reset counter and the
//                                        episode's first counter (each as two exact 16-bit
//                                        halves), then within a step a fault flag, the controls
//                                        and RK_W words of RK4's stages; then the noise level,
//                                        latency, delay head, the noise counter (two halves) and
//                                        the delay line, LAT_CAP × NU; then the last HIST
//                                        actions sent, HIST × NU, newest first
//   3 storage  actions: array<f32> (r)   n × NU from act_off
//   4 storage  obs: array<f32>     (rw)  [obs n × OW | final_obs n × OW]
//   5 storage  out: array<f32>     (rw)  [reward n | terminated n | truncated n | episode_end 2n]

struct RobotParams {
    n: u32,
    seed_lo: u32,
    seed_hi: u32,
    stream_base: u32,
    max_steps: u32,
    act_off: u32,
    phase: u32,
    stage: u32,
    mass: vec2<f32>,
    friction: vec2<f32>,
    damping: vec2<f32>,
    gain: vec2<f32>,
    noise: vec2<f32>,
    noise_base: u32,
    lat_min: u32,
    lat_max: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(0) var<uniform> rp: RobotParams;
@group(0) @binding(2) var<storage, read_write> r_state: array<f32>;
@group(0) @binding(3) var<storage, read> r_actions: array<f32>;
@group(0) @binding(4) var<storage, read_write> r_obs: array<f32>;
@group(0) @binding(5) var<storage, read_write> r_out: array<f32>;

override WG: u32 = 64u;

const STATE_W: u32 = CAP_NQ + CAP_NV + 12u + CAP_NU + RK_W + 5u + LAT_CAP * CAP_NU + HIST * CAP_NU;
const S_PARAMS: u32 = CAP_NQ + CAP_NV;
const S_TORSO_X: u32 = S_PARAMS + 4u;
const S_RET: u32 = S_PARAMS + 5u;
const S_STEPS: u32 = S_PARAMS + 6u;
const S_COUNTER: u32 = S_PARAMS + 7u;
const S_EPISODE: u32 = S_PARAMS + 9u;
const S_FAULT: u32 = S_PARAMS + 11u;
const S_CTRL: u32 = S_PARAMS + 12u;
const S_RK: u32 = S_CTRL + CAP_NU;
const S_NOISE: u32 = S_RK + RK_W;
const S_LATENCY: u32 = S_NOISE + 1u;
const S_HEAD: u32 = S_NOISE + 2u;
const S_NOISE_COUNTER: u32 = S_NOISE + 3u;
const S_DELAY: u32 = S_NOISE + 5u;
const S_HIST: u32 = S_DELAY + LAT_CAP * CAP_NU;
const CHEETAH: u32 = 0u;
const HOPPER: u32 = 1u;
const ANT: u32 = 2u;

// A u32 kept in two f32 words, each an exact 16-bit half.
fn load_u32(i: u32) -> u32 {
    return u32(r_state[i]) | (u32(r_state[i + 1u]) << 16u);
}
fn store_u32(i: u32, v: u32) {
    r_state[i] = f32(v & 0xffffu);
    r_state[i + 1u] = f32(v >> 16u);
}

var<private> world: u32;
var<private> counter: u32;
var<private> noise_counter: u32;
var<private> noise_std: f32;
var<private> latency: u32;

fn next4() -> vec4<u32> {
    let h = rng_hash(rp.seed_lo, rp.seed_hi, rp.stream_base + world, counter);
    counter += 1u;
    return h;
}

fn uniform_draw(lo: f32, hi: f32) -> f32 {
    return lo + (hi - lo) * rng_unit(next4().x);
}

fn range_draw(r: vec2<f32>) -> f32 {
    if r.x == r.y {
        return r.x;
    }
    return uniform_draw(r.x, r.y);
}

// Uniform in [0, k): the high word of the 64-bit product x·k, as `Stream::below` takes it,
// from 16-bit halves (exact for k < 2¹⁶).
fn below(k: u32) -> u32 {
    let x = next4().x;
    return ((x >> 16u) * k + (((x & 0xffffu) * k) >> 16u)) >> 16u;
}

// A new episode: its parameters, an empty delay line and action history, then its state.
fn reset_world(s: u32) {
    latency = rp.lat_min;
    if rp.lat_min != rp.lat_max {
        latency += below(rp.lat_max - rp.lat_min + 1u);
    }
    mass_scale = range_draw(rp.mass);
    friction_scale = range_draw(rp.friction);
    extra_damping = range_draw(rp.damping);
    gain_scale = range_draw(rp.gain);
    noise_std = range_draw(rp.noise);
    for (var i = 0u; i < LAT_CAP * NU; i++) {
        r_state[s + S_DELAY + i] = 0.0;
    }
    for (var i = 0u; i < HIST * NU; i++) {
        r_state[s + S_HIST + i] = 0.0;
    }
    for (var i = 0u; i < NQ; i++) {
        qpos[i] = qpos0(i) + uniform_draw(-RESET_NOISE, RESET_NOISE);
    }
    for (var i = 0u; i < NV; i++) {
        if TASK == HOPPER {
            qvel[i] = uniform_draw(-RESET_NOISE, RESET_NOISE);
        } else {
            let h = next4();
            qvel[i] = RESET_NOISE * rng_box_muller(h.x, h.y).x;
        }
    }
}

// Adds the episode's observation noise to the observation at `base`.
fn add_noise(base: u32) {
    if noise_std > 0.0 {
        for (var i = 0u; i < OD; i++) {
            let h = rng_hash(rp.seed_lo, rp.seed_hi, rp.noise_base + world, noise_counter);
            noise_counter += 1u;
            r_obs[base + i] += noise_std * rng_box_muller(h.x, h.y).x;
        }
    }
}

fn observe(base: u32) {
    for (var i = EXCL; i < NQ; i++) {
        r_obs[base + i - EXCL] = qpos[i];
    }
    for (var i = 0u; i < NV; i++) {
        var v = qvel[i];
        if TASK == HOPPER {
            v = clamp(v, -10.0, 10.0);
        }
        r_obs[base + NQ - EXCL + i] = v;
    }
}

fn healthy() -> bool {
    if TASK == HOPPER {
        var ok = qpos[1] > 0.7 && qpos[2] > -0.2 && qpos[2] < 0.2;
        for (var i = 2u; i < NQ; i++) {
            ok = ok && qpos[i] > -100.0 && qpos[i] < 100.0;
        }
        for (var i = 0u; i < NV; i++) {
            ok = ok && qvel[i] > -100.0 && qvel[i] < 100.0;
        }
        return ok;
    }
    if TASK == ANT {
        var ok = qpos[2] >= 0.2 && qpos[2] <= 1.0;
        for (var i = 0u; i < NQ; i++) {
            ok = ok && finite(qpos[i]);
        }
        for (var i = 0u; i < NV; i++) {
            ok = ok && finite(qvel[i]);
        }
        return ok;
    }
    return true;
}

@compute @workgroup_size(WG)
fn robot_step(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let w = gid.x + gid.y * nwg.x * WG;
    load_sizes();
    if w >= rp.n {
        return;
    }
    world = w;
    let s = w * STATE_W;
    for (var i = 0u; i < NQ; i++) {
        qpos[i] = r_state[s + i];
    }
    for (var i = 0u; i < NV; i++) {
        qvel[i] = r_state[s + NQ + i];
    }
    mass_scale = r_state[s + S_PARAMS];
    friction_scale = r_state[s + S_PARAMS + 1u];
    extra_damping = r_state[s + S_PARAMS + 2u];
    gain_scale = r_state[s + S_PARAMS + 3u];
    var torso_x = r_state[s + S_TORSO_X];
    var faulted = r_state[s + S_FAULT] != 0.0;

    // The first dispatch takes the actions, and keeps the x the forward reward measures from in
    // torso_x (the ant's already is: the last RK stage's torso x).
    let first = rp.phase == 0u && rp.stage == 0u;
    if first {
        faulted = false;
        let lat = u32(r_state[s + S_LATENCY]);
        let head = u32(r_state[s + S_HEAD]);
        // The history moves back one action; the one sent now goes in front below.
        for (var j = HIST; j > 1u; j--) {
            for (var a = 0u; a < NU; a++) {
                r_state[s + S_HIST + (j - 1u) * NU + a] = r_state[s + S_HIST + (j - 2u) * NU + a];
            }
        }
        for (var a = 0u; a < NU; a++) {
            let r = act(a);
            var lo = -1.0;
            var hi = 1.0;
            if mi(r + 3u) == 1u {
                lo = mf(r + 4u);
                hi = mf(r + 5u);
            }
            var x = clamp(r_actions[rp.act_off + w * NU + a], -1.0, 1.0);
            if HIST > 0u {
                r_state[s + S_HIST + a] = x;
            }
            if lat > 0u {
                let d = s + S_DELAY + head * NU + a;
                let held = r_state[d];
                r_state[d] = x;
                x = held;
            }
            r_state[s + S_CTRL + a] = clamp(lo + 0.5 * (x + 1.0) * (hi - lo), lo, hi);
        }
        if lat > 0u {
            r_state[s + S_HEAD] = f32((head + 1u) % lat);
        }
        if TASK != ANT {
            torso_x = qpos[0];
        }
    }
    var ctrl_sq = 0.0;
    for (var a = 0u; a < NU; a++) {
        ctrl[a] = r_state[s + S_CTRL + a];
        ctrl_sq += ctrl[a] * ctrl[a];
    }
    if !faulted {
        let r = s + S_RK;
        if STAGES > 1u {
            for (var i = 0u; i < 4u * NV; i++) {
                rk_qvel[i] = r_state[r + i];
                rk_qacc[i] = r_state[r + 4u * NV + i];
            }
            for (var k = 0u; k < 4u; k++) {
                let t = r + 8u * NV + 3u * k;
                rk_theta[k] = vec3<f32>(r_state[t], r_state[t + 1u], r_state[t + 2u]);
            }
        }
        faulted = physics_stage(rp.stage) != 0u;
        if STAGES > 1u {
            for (var i = 0u; i < 4u * NV; i++) {
                r_state[r + i] = rk_qvel[i];
                r_state[r + 4u * NV + i] = rk_qacc[i];
            }
            for (var k = 0u; k < 4u; k++) {
                let t = r + 8u * NV + 3u * k;
                let v = rk_theta[k];
                r_state[t] = v.x;
                r_state[t + 1u] = v.y;
                r_state[t + 2u] = v.z;
            }
        }
    }
    if rp.phase + 1u < FRAME_SKIP || rp.stage + 1u < STAGES {
        for (var i = 0u; i < NQ; i++) {
            r_state[s + i] = qpos[i];
        }
        for (var i = 0u; i < NV; i++) {
            r_state[s + NQ + i] = qvel[i];
        }
        r_state[s + S_TORSO_X] = torso_x;
        r_state[s + S_FAULT] = select(0.0, 1.0, faulted);
        return;
    }

    // The last phase: the env step's results, and the reset of an episode that ended.
    let ok = !faulted;
    let x_before = torso_x;
    var ret = r_state[s + S_RET];
    var steps = u32(r_state[s + S_STEPS]);
    counter = load_u32(s + S_COUNTER);
    var episode = load_u32(s + S_EPISODE);
    noise_counter = load_u32(s + S_NOISE_COUNTER);
    noise_std = r_state[s + S_NOISE];
    let obs_base = w * OW;
    let final_base = rp.n * OW + w * OW;
    var reward = 0.0;
    var terminated = true;
    if ok {
        let x_after = select(qpos[0], xpos[1].x, TASK == ANT);
        torso_x = x_after;
        let fwd = (x_after - x_before) / DT;
        let is_healthy = healthy();
        reward = fwd - CTRL_COST * ctrl_sq;
        if TASK != CHEETAH && is_healthy {
            reward += 1.0;
        }
        if TASK == ANT {
            contact_wrenches();
            var contact = 0.0;
            for (var b = 0u; b < NB; b++) {
                let t = clamp(cfrc_ext_torque[b], vec3<f32>(-1.0), vec3<f32>(1.0));
                let f = clamp(cfrc_ext_force[b], vec3<f32>(-1.0), vec3<f32>(1.0));
                contact += dot(t, t) + dot(f, f);
            }
            reward -= 5e-4 * contact;
        }
        terminated = !is_healthy;
        observe(final_base);
    } else {
        for (var i = 0u; i < OD; i++) {
            r_obs[final_base + i] = r_obs[obs_base + i];
        }
    }
    add_noise(final_base);
    for (var i = 0u; i < HIST * NU; i++) {
        r_obs[final_base + OD + i] = r_state[s + S_HIST + i];
    }
    ret += reward;
    steps += 1u;
    let truncated = !terminated && steps >= rp.max_steps;
    r_out[w] = reward;
    r_out[rp.n + w] = select(0.0, 1.0, terminated);
    r_out[2u * rp.n + w] = select(0.0, 1.0, truncated);
    if terminated || truncated {
        r_out[3u * rp.n + 2u * w] = ret;
        r_out[3u * rp.n + 2u * w + 1u] = f32(steps);
        episode = counter;
        reset_world(s);
        torso_x = qpos[0];
        ret = 0.0;
        steps = 0u;
        observe(obs_base);
        add_noise(obs_base);
        for (var i = 0u; i < HIST * NU; i++) {
            r_obs[obs_base + OD + i] = 0.0;
        }
        r_state[s + S_NOISE] = noise_std;
        r_state[s + S_LATENCY] = f32(latency);
        r_state[s + S_HEAD] = 0.0;
    } else {
        r_out[3u * rp.n + 2u * w] = 0.0;
        r_out[3u * rp.n + 2u * w + 1u] = 0.0;
        for (var i = 0u; i < OW; i++) {
            r_obs[obs_base + i] = r_obs[final_base + i];
        }
    }
    for (var i = 0u; i < NQ; i++) {
        r_state[s + i] = qpos[i];
    }
    for (var i = 0u; i < NV; i++) {
        r_state[s + NQ + i] = qvel[i];
    }
    r_state[s + S_PARAMS] = mass_scale;
    r_state[s + S_PARAMS + 1u] = friction_scale;
    r_state[s + S_PARAMS + 2u] = extra_damping;
    r_state[s + S_PARAMS + 3u] = gain_scale;
    r_state[s + S_TORSO_X] = torso_x;
    r_state[s + S_FAULT] = 0.0;
    r_state[s + S_RET] = ret;
    r_state[s + S_STEPS] = f32(steps);
    store_u32(s + S_COUNTER, counter);
    store_u32(s + S_EPISODE, episode);
    store_u32(s + S_NOISE_COUNTER, noise_counter);
}
