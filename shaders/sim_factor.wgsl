// sim_factor.wgsl: dense Cholesky factorisation and solve for the mass matrix and the Newton
// Hessian (NV × NV, row-major). The twin of `src/sim/factor.rs`. No bindings.
//
//   L[j][j] = sqrt(A[j][j] − Σ_{k<j} L[j][k]²),  L[i][j] = (A[i][j] − Σ_{k<j} L[i][k] L[j][k]) / L[j][j]
//   L Lᵀ x = b: forward substitution, then back substitution.

// Factors `a` in place into its lower factor; false if a pivot is not positive and finite.
fn cholesky(a: ptr<private, array<f32, CAP_NVV>>) -> bool {
    for (var j = 0u; j < NV; j++) {
        var s = (*a)[j * NV + j];
        for (var k = 0u; k < j; k++) {
            s -= (*a)[j * NV + k] * (*a)[j * NV + k];
        }
        if !(finite(s) && s > 0.0) {
            return false;
        }
        let l = sqrt(s);
        (*a)[j * NV + j] = l;
        let inv = 1.0 / l;
        for (var i = j + 1u; i < NV; i++) {
            var t = (*a)[i * NV + j];
            for (var k = 0u; k < j; k++) {
                t -= (*a)[i * NV + k] * (*a)[j * NV + k];
            }
            (*a)[i * NV + j] = t * inv;
        }
    }
    return true;
}

// Solves L Lᵀ x = x in place.
fn chol_solve(l: ptr<private, array<f32, CAP_NVV>>, x: ptr<private, array<f32, CAP_NV>>) {
    for (var i = 0u; i < NV; i++) {
        var s = (*x)[i];
        for (var k = 0u; k < i; k++) {
            s -= (*l)[i * NV + k] * (*x)[k];
        }
        (*x)[i] = s / (*l)[i * NV + i];
    }
    for (var ii = 0u; ii < NV; ii++) {
        let i = NV - 1u - ii;
        let xi = (*x)[i] / (*l)[i * NV + i];
        (*x)[i] = xi;
        for (var k = 0u; k < i; k++) {
            (*x)[k] -= (*l)[i * NV + k] * xi;
        }
    }
}
