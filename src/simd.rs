//! The AVX2 building blocks of the four-at-a-time builds of the per-term kernels
//! (`model/energy/avx2.rs`, `solve/newton/hessian/avx2.rs`): loads and stores of four f64, the
//! arithmetic that each lane does as its scalar twin does (one correctly rounded operation each,
//! no fused multiply-add), and the gather of a chunk's relative displacements. Every function
//! needs AVX2 and is called only from functions compiled for it, which run only where the CPU
//! has it.

use crate::model::energy::Terms;
use std::arch::x86_64::{
    __m256d, _mm256_add_pd, _mm256_and_pd, _mm256_cmp_pd, _mm256_div_pd, _mm256_loadu_pd,
    _mm256_mul_pd, _mm256_permute4x64_pd, _mm256_set1_pd, _mm256_setzero_pd, _mm256_sqrt_pd,
    _mm256_storeu_pd, _mm256_sub_pd, _mm256_unpackhi_pd, _mm256_unpacklo_pd, _CMP_GT_OQ,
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

/// One group of four bonds: the bond vector d = e0 + du, its length, the stretch |d| - rest
/// (`model::energy`'s `bond_stretch`, lane by lane) and the stiffness.
pub(crate) struct Bonds4 {
    pub d: [V; 2],
    pub len: V,
    pub s: V,
    pub k: V,
}

/// [`Bonds4`] of lanes `o..o + 4` of the chunk of bonds from `b`, whose relative displacements
/// are `dus` ([`du_chunk`]).
#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn bonds4(
    t: &Terms<f64>,
    rest: &[f64],
    dus: &[[f64; CHUNK]; 2],
    b: usize,
    o: usize,
) -> Bonds4 {
    let du = [load(&dus[0][o..]), load(&dus[1][o..])];
    let e0 = load2(&t.e0[b + o..]);
    let (len0, r, k) = (
        load(&t.len0[b + o..]),
        load(&rest[b + o..]),
        load(&t.k[b + o..]),
    );
    let d = [add(e0[0], du[0]), add(e0[1], du[1])];
    let len = _mm256_sqrt_pd(dot(d, d));
    let ext = div(
        add(mul(_mm256_set1_pd(2.0), dot(e0, du)), dot(du, du)),
        add(len, len0),
    );
    let s = add(ext, sub(len0, r));
    Bonds4 { d, len, s, k }
}

/// One group of four hinges: the relative displacements and reference vectors of both arms,
/// the arms a = e0a + da and b = e0b + db, their squared lengths, the stiffness, and the lanes
/// where both arms have a length (`model::energy`'s `triplet_term` is zero elsewhere).
pub(crate) struct Hinges4 {
    pub da: [V; 2],
    pub db: [V; 2],
    pub e0a: [V; 2],
    pub e0b: [V; 2],
    pub a: [V; 2],
    pub b: [V; 2],
    pub aa: V,
    pub bb: V,
    pub c: V,
    pub on: V,
}

/// [`Hinges4`] of lanes `o..o + 4` of the chunk of hinges from `m`, whose arms' relative
/// displacements are `das` and `dbs` ([`du_chunk`]).
#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn hinges4(
    t: &Terms<f64>,
    (das, dbs): (&[[f64; CHUNK]; 2], &[[f64; CHUNK]; 2]),
    m: usize,
    o: usize,
) -> Hinges4 {
    let da = [load(&das[0][o..]), load(&das[1][o..])];
    let db = [load(&dbs[0][o..]), load(&dbs[1][o..])];
    let (e0a, e0b, c) = (
        load2(&t.e0a[m + o..]),
        load2(&t.e0b[m + o..]),
        load(&t.c[m + o..]),
    );
    let a = [add(e0a[0], da[0]), add(e0a[1], da[1])];
    let b = [add(e0b[0], db[0]), add(e0b[1], db[1])];
    let (aa, bb) = (dot(a, a), dot(b, b));
    let zero = _mm256_setzero_pd();
    let on = _mm256_and_pd(
        _mm256_cmp_pd::<_CMP_GT_OQ>(aa, zero),
        _mm256_cmp_pd::<_CMP_GT_OQ>(bb, zero),
    );
    Hinges4 {
        da,
        db,
        e0a,
        e0b,
        a,
        b,
        aa,
        bb,
        c,
        on,
    }
}
