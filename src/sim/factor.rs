//! A small dense Cholesky factorisation and solve, for the joint-space mass matrix and the
//! Newton solver's Hessian (MuJoCo factors M as sparse LDLᵀ along the tree, `mj_factorM`;
//! with at most a few dozen dofs a dense factor is as fast and simpler).

/// Factors the symmetric positive-definite `a` (n × n, row-major) in place into its lower
/// Cholesky factor `L` (`a = L Lᵀ`; the upper triangle is left as it was). Returns false if a
/// pivot is not positive or not finite, which a broken state (NaN, exploding inertia) produces.
pub fn cholesky(a: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let mut s = a[j * n + j];
        for k in 0..j {
            s -= a[j * n + k] * a[j * n + k];
        }
        if !(s > 0.0) || !s.is_finite() {
            return false;
        }
        let l = s.sqrt();
        a[j * n + j] = l;
        let inv = 1.0 / l;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s * inv;
        }
    }
    true
}

/// Solves `L Lᵀ x = x` in place with the factor from [`cholesky`].
pub fn solve(l: &[f64], n: usize, x: &mut [f64]) {
    for i in 0..n {
        let mut s = x[i];
        for k in 0..i {
            s -= l[i * n + k] * x[k];
        }
        x[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = x[i];
        for k in i + 1..n {
            s -= l[k * n + i] * x[k];
        }
        x[i] = s / l[i * n + i];
    }
}

/// `y = A x` for a dense row-major n × n matrix.
pub fn mul_mat_vec(a: &[f64], n: usize, x: &[f64], y: &mut [f64]) {
    for i in 0..n {
        let row = &a[i * n..(i + 1) * n];
        y[i] = row.iter().zip(x).map(|(a, b)| a * b).sum();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_solves_a_random_spd_system() {
        let n = 7;
        let mut rng = crate::rng::Stream::new(11, 0);
        let b: Vec<f64> = (0..n * n).map(|_| rng.normal() as f64).collect();
        let mut a = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                a[i * n + j] = (0..n).map(|k| b[i * n + k] * b[j * n + k]).sum::<f64>();
            }
            a[i * n + i] += 0.5;
        }
        let x: Vec<f64> = (0..n).map(|i| i as f64 - 2.5).collect();
        let mut rhs = vec![0.0; n];
        mul_mat_vec(&a, n, &x, &mut rhs);
        let mut l = a.clone();
        assert!(cholesky(&mut l, n));
        solve(&l, n, &mut rhs);
        for i in 0..n {
            assert!((rhs[i] - x[i]).abs() < 1e-10, "{i}: {} vs {}", rhs[i], x[i]);
        }
        let mut not_spd = a.clone();
        not_spd[0] = -1.0;
        assert!(!cholesky(&mut not_spd, n));
    }
}
