//! The AVX2 building blocks of the four-at-a-time builds of the per-term kernels
//! (`model/energy/avx2.rs`, `solve/newton/hessian/avx2.rs`): loads and stores of four f64, the
//! arithmetic that each lane does as its scalar twin does (one correctly rounded operation each,
//! no fused multiply-add), and the gather of a chunk's relative displacements. Every function
//! needs AVX2 and is called only from functions compiled for it, which run only where the CPU
//! has it.

use std::arch::x86_64::{
    __m256d, _mm256_add_pd, _mm256_div_pd, _mm256_loadu_pd, _mm256_mul_pd, _mm256_permute4x64_pd,
    _mm256_storeu_pd, _mm256_sub_pd, _mm256_unpackhi_pd, _mm256_unpacklo_pd,
};

pub(crate) type V = __m256d;

#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn add(a: V, b: V) -> V {
    _mm256_add_pd(a, b)
}

#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn sub(a: V, b: V) -> V {
    _mm256_sub_pd(a, b)
}

#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn mul(a: V, b: V) -> V {
    _mm256_mul_pd(a, b)
}

#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn div(a: V, b: V) -> V {
    _mm256_div_pd(a, b)
}

/// a0 b0 + a1 b1 (`model::energy`'s `dot`).
#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn dot(a: [V; 2], b: [V; 2]) -> V {
    add(mul(a[0], b[0]), mul(a[1], b[1]))
}

/// a0 b1 - a1 b0 (`model::energy`'s `cross`).
#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn cross(a: [V; 2], b: [V; 2]) -> V {
    sub(mul(a[0], b[1]), mul(a[1], b[0]))
}

/// Four f64 from the start of `a`.
#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn load(a: &[f64]) -> V {
    let a = &a[..4];
    // SAFETY: four f64; an unaligned load.
    unsafe { _mm256_loadu_pd(a.as_ptr()) }
}

/// `v` into the start of `a`.
#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn store(a: &mut [f64], v: V) {
    let a = &mut a[..4];
    // SAFETY: four f64; an unaligned store.
    unsafe { _mm256_storeu_pd(a.as_mut_ptr(), v) }
}

/// The first four 2-vectors of `v`, by component: [x0 x1 x2 x3], [y0 y1 y2 y3].
#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn load2(v: &[[f64; 2]]) -> [V; 2] {
    let v = &v[..4];
    // SAFETY: four [f64; 2] are eight consecutive f64; unaligned loads.
    let (p, q) = unsafe {
        let a = v.as_ptr() as *const f64;
        (_mm256_loadu_pd(a), _mm256_loadu_pd(a.add(4)))
    };
    // [x0 x2 x1 x3] and [y0 y2 y1 y3], then lanes 1 and 2 swapped.
    [
        _mm256_permute4x64_pd::<0b11_01_10_00>(_mm256_unpacklo_pd(p, q)),
        _mm256_permute4x64_pd::<0b11_01_10_00>(_mm256_unpackhi_pd(p, q)),
    ]
}

/// u_j - u_i of the first CHUNK node pairs `i`, `j` (as `model::energy`'s `du_of`), by
/// component.
#[inline(always)]
pub(crate) fn du_chunk(u: &[f64], i: &[u32], j: &[u32]) -> [[f64; CHUNK]; 2] {
    let mut d = [[0.0; CHUNK]; 2];
    for (l, (&i, &j)) in i[..CHUNK].iter().zip(&j[..CHUNK]).enumerate() {
        let (i, j) = (2 * i as usize, 2 * j as usize);
        d[0][l] = u[j] - u[i];
        d[1][l] = u[j + 1] - u[i + 1];
    }
    d
}

/// Terms per chunk: their relative displacements are gathered first, then four groups of four
/// are computed with nothing but vector arithmetic between them, so that one group's square
/// root and divisions overlap the next group's (one group at a time, their latency was the
/// loop's cost).
pub(crate) const CHUNK: usize = 16;
