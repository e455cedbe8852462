// Band Cholesky of fac (= hess + shift I from band_shift; solve::band::factor) for the
// realizations whose op has BAND_OP_FACTOR: one workgroup per realization, in global memory, `binfo[r].cols` columns per dispatch from column
// bctl[r].prog on (band_arm clears the progress, the host and dispatches it until every column is done: software drivers cap the loop
// iterations of one invocation, and a display GPU's watchdog caps a dispatch's time). Column by
// column: every thread reads the pivot and takes its square root (thread 0 flags a pivot that is
// not positive and finite, clearing bctl[r].stat, and stores the root), the threads scale the column
// below it, and each thread updates whole trailing columns of the window (column j + k loses
// l(j + i, j) l(j + k, j) for i >= k), in the twin's order.

@compute @workgroup_size(WG)
fn band_factor(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let r = wid.x;
    if r >= P.n_real {
        return;
    }
    let span = band_span(r, lid, 1u, BAND_OP_FACTOR);
    if span.x >= span.y {
        return;
    }
    let n = workgroupUniformLoad(&band_n);
    let bw = workgroupUniformLoad(&band_bw);
    let w = bw + 1u;
    let o = binfo[r].band_off;
    if lid == 0u {
        band_bad = 0u;
    }
    workgroupBarrier();
    for (var j = span.x; j < span.y; j++) {
        let cj = o + j * w;
        let d = fac[cj];
        if lid == 0u && !(d > 0.0 && finite(d)) {
            band_bad = 1u;
        }
        if workgroupUniformLoad(&band_bad) == 1u {
            break;
        }
        let m = min(bw, n - 1u - j);
        let ljj = sqrt(d);
        let inv = 1.0 / ljj;
        for (var i = 1u + lid; i <= m; i += WG) {
            fac[cj + i] = fac[cj + i] * inv;
        }
        if lid == 0u {
            fac[cj] = ljj;
        }
        sync();
        for (var k = 1u + lid; k <= m; k += WG) {
            let lk = fac[cj + k];
            let c = o + (j + k) * w;
            for (var i = k; i <= m; i++) {
                fac[c + (i - k)] = fac[c + (i - k)] - fac[cj + i] * lk;
            }
        }
        sync();
    }
    if lid == 0u {
        if band_bad == 1u {
            bctl[r].stat = 0u;
        }
        bctl[r].prog = span.y;
    }
}
