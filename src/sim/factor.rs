//! A small dense Cholesky factorisation and solve, for the joint-space mass matrix and the
//! Newton solver's Hessian (MuJoCo factors M as sparse LDLᵀ along the tree, `mj_factorM`;
//! with at most a few dozen dofs a dense factor is as fast and simpler).

/// Factors the symmetric positive-definite `a` (n × n, row-major) in place into its lower
/// Cholesky factor `L` (`a = L Lᵀ`; the upper triangle is left as it was). Returns false if a
/// pivot is not positive or not finite, which a broken state (NaN, exploding inertia) produces.
pub fn cholesky(a: &mut [f64], n: usize) -> bool {
    let a = &mut a[..n * n];
    for j in 0..n {
        let row_j = &mut a[j * n..(j + 1) * n];
        let s = row_j[j] - dot(&row_j[..j], &row_j[..j]);
        if !(s.is_finite() && s > 0.0) {
            return false;
        }
        let l = s.sqrt();
        row_j[j] = l;
        let inv = 1.0 / l;
        let (upto, below) = a.split_at_mut((j + 1) * n);
        let row_j = &upto[j * n..j * n + j];
        for row_i in below.chunks_exact_mut(n) {
            row_i[j] = (row_i[j] - dot(&row_i[..j], row_j)) * inv;
        }
    }
    true
}

/// `Σ aᵢ bᵢ` over equal-length slices (the compiler drops the bounds checks).
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Solves `L Lᵀ x = x` in place with the factor from [`cholesky`].
pub fn solve(l: &[f64], n: usize, x: &mut [f64]) {
    let l = &l[..n * n];
    let x = &mut x[..n];
    for i in 0..n {
        let row = &l[i * n..i * n + i];
        let s = x[i] - dot(row, &x[..i]);
        x[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let xi = x[i] / l[i * n + i];
        x[i] = xi;
        // Column i of L below the diagonal is row i of Lᵀ: subtract it from the rows above.
        let row = &l[i * n..i * n + i];
        for (xk, lik) in x[..i].iter_mut().zip(row) {
            *xk -= lik * xi;
        }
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
