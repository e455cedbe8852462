// L L^T x = bvec in place with a factor of band_factor (solve::band::solve) for the
// realizations whose op has BAND_OP_SOLVE: one workgroup per realization, `binfo[r].cols` of its
// 2n column steps per dispatch from bctl[r].prog on (band_arm clears the progress, the host
// dispatches it until every step is done; see band_factor). Steps 0..n go forward by columns
// (x_j /= l_jj, then x_i -= l_ij x_j below it), steps n..2n backward by rows of L,
// j = 2n - 1 - step (x_j /= l_jj, then x_{j-i} -= l_{j, j-i} x_j), in blocks of
// max(binfo[r].panel, 1) steps: thread 0 solves the block's triangle alone, then the threads
// update the bw rows beyond the block in parallel, each with the block's terms in the twin's
// order. Two barriers per block instead of two per column.

@compute @workgroup_size(WG)
fn band_solve(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let r = wid.x;
    if r >= P.n_real {
        return;
    }
    let span = band_span(r, lid, 2u, BAND_OP_SOLVE);
    let n = workgroupUniformLoad(&band_n);
    let bw = workgroupUniformLoad(&band_bw);
    let nb = max(workgroupUniformLoad(&band_pw), 1u);
    let w = bw + 1u;
    let o = binfo[r].band_off;
    let v = binfo[r].vec_off;
    var st = span.x;
    while st < span.y {
        if st < n {
            // Forward, columns j0 .. j0 + b.
            let j0 = st;
            let b = min(min(nb, span.y - st), n - st);
            if lid == 0u {
                for (var j = j0; j < j0 + b; j++) {
                    let xj = bvec[v + j] / fac[o + j * w];
                    bvec[v + j] = xj;
                    for (var i = j + 1u; i < j0 + b && i <= j + bw; i++) {
                        bvec[v + i] = bvec[v + i] - fac[o + j * w + (i - j)] * xj;
                    }
                }
            }
            sync();
            // Rows i of j0 + b ..= min(j0 + b - 1 + bw, n - 1) lose l_ij x_j, j ascending.
            let end = min(j0 + b - 1u + bw, n - 1u);
            for (var i = j0 + b + lid; i <= end; i += WG) {
                var acc = bvec[v + i];
                var j = j0;
                if i > j0 + bw {
                    j = i - bw;
                }
                for (; j < j0 + b; j++) {
                    acc = acc - fac[o + j * w + (i - j)] * bvec[v + j];
                }
                bvec[v + i] = acc;
            }
            st += b;
        } else {
            // Backward, rows j1 down to j1 + 1 - b.
            let j1 = 2u * n - 1u - st;
            let b = min(min(nb, span.y - st), j1 + 1u);
            let lo = j1 + 1u - b;
            if lid == 0u {
                for (var j = j1 + 1u; j > lo; j--) {
                    let jr = j - 1u;
                    let xj = bvec[v + jr] / fac[o + jr * w];
                    bvec[v + jr] = xj;
                    for (var k = jr; k > lo && jr - (k - 1u) <= bw; k--) {
                        let kr = k - 1u;
                        bvec[v + kr] = bvec[v + kr] - fac[o + kr * w + (jr - kr)] * xj;
                    }
                }
            }
            sync();
            // Rows k of max(lo, bw) - bw .. lo lose l_jk x_j, j descending.
            var first = 0u;
            if lo > bw {
                first = lo - bw;
            }
            for (var k = first + lid; k < lo; k += WG) {
                var acc = bvec[v + k];
                let top = min(j1, k + bw);
                for (var j = top + 1u; j > lo; j--) {
                    let jr = j - 1u;
                    acc = acc - fac[o + k * w + (jr - k)] * bvec[v + jr];
                }
                bvec[v + k] = acc;
            }
            st += b;
        }
        sync();
    }
    if lid == 0u {
        bctl[r].prog = span.y;
    }
}
