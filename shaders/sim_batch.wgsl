// sim_batch.wgsl: N worlds of one model stepped `substeps` physics steps under their controls,
// one invocation per world: the GPU twin of `sim::Stepper::step` (src/sim/mod.rs), for tests
// and the physics benchmark. Prepended with the model prelude and sim_*.wgsl. The host asks
// for one step per dispatch: lavapipe miscompiles a loop of several (from the second pass on,
// results drift from the CPU's by O(1) for some worlds), while one per dispatch matches.
//
// Bindings (group 0):
//   0 uniform  BatchParams { n, substeps }
//   1 storage  model (r)               (sim_model.wgsl)
//   2 storage  qpos: array<f32>  (rw)  n × NQ, world-major
//   3 storage  qvel: array<f32>  (rw)  n × NV
//   4 storage  ctrl: array<f32>  (r)   n × NU
//   5 storage  params: array<f32> (r)  n × 4: mass scale, friction scale, extra damping, gain
//   6 storage  fault: array<f32> (rw)  n: 0, or the fault code of sim_integrator.wgsl plus 100 × the
//                                      substep it faulted in; a faulted world is skipped

struct BatchParams {
    n: u32,
    substeps: u32,
}

@group(0) @binding(0) var<uniform> bp: BatchParams;
@group(0) @binding(2) var<storage, read_write> b_qpos: array<f32>;
@group(0) @binding(3) var<storage, read_write> b_qvel: array<f32>;
@group(0) @binding(4) var<storage, read> b_ctrl: array<f32>;
@group(0) @binding(5) var<storage, read> b_params: array<f32>;
@group(0) @binding(6) var<storage, read_write> b_fault: array<f32>;

override WG: u32 = 64u;

@compute @workgroup_size(WG)
fn sim_batch(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let w = gid.x + gid.y * nwg.x * WG;
    load_sizes();
    if w >= bp.n || b_fault[w] != 0.0 {
        return;
    }
    for (var i = 0u; i < NQ; i++) {
        qpos[i] = b_qpos[w * NQ + i];
    }
    for (var i = 0u; i < NV; i++) {
        qvel[i] = b_qvel[w * NV + i];
    }
    for (var i = 0u; i < NU; i++) {
        ctrl[i] = b_ctrl[w * NU + i];
    }
    mass_scale = b_params[4u * w];
    friction_scale = b_params[4u * w + 1u];
    extra_damping = b_params[4u * w + 2u];
    gain_scale = b_params[4u * w + 3u];
    var fault = 0u;
    for (var s = 0u; s < bp.substeps; s++) {
        fault = physics_step();
        if fault != 0u {
            // Why, and in which substep (sim_integrator.wgsl's codes).
            b_fault[w] = f32(fault + 100u * s);
            break;
        }
    }
    // A faulted world keeps the state it faulted in, as the CPU step leaves it.
    for (var i = 0u; i < NQ; i++) {
        b_qpos[w * NQ + i] = qpos[i];
    }
    for (var i = 0u; i < NV; i++) {
        b_qvel[w * NV + i] = qvel[i];
    }
}
