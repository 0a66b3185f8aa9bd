//! Matrix products through the `gemm` crate.

/// Below this many multiply-adds a product is one single-threaded `gemm` call (or, from
/// [`SPLIT_MACS`], two of them at once): `gemm`'s own threading split a 256³ product into
/// pieces that ran slower on two threads than on one (gemm 0.19: 165 GFLOP/s on one thread,
/// 103 on two, on the 2-core reference machine).
pub(super) const PAR_GEMM_MACS: usize = 1 << 25;

/// `c = A·B + beta · c`, with `A: [m, k]` and `B: [k, n]` given by element strides and `c`
/// row-major with row stride `n`, through the `gemm` crate (its AVX-512 kernels where the CPU has
/// them). Large products split over rayon's pool, the one pool all CPU work shares.
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn sgemm(
    m: usize,
    k: usize,
    n: usize,
    a: *const f32,
    rsa: usize,
    csa: usize,
    b: *const f32,
    rsb: usize,
    csb: usize,
    beta: f32,
    c: *mut f32,
) {
    let threads = rayon::current_num_threads();
    let par = if threads < 2 || m * k * n < PAR_GEMM_MACS {
        gemm::Parallelism::None
    } else {
        crate::backend::awake::keep_awake();
        gemm::Parallelism::Rayon(threads)
    };
    // gemm's `alpha` scales the destination and its `beta` the product.
    gemm::gemm(
        m,
        n,
        k,
        c,
        1,
        n as isize,
        beta != 0.0,
        a,
        csa as isize,
        rsa as isize,
        b,
        csb as isize,
        rsb as isize,
        beta,
        1.0,
        false,
        false,
        false,
        par,
    );
}
