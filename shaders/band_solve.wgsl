// L L^T x = bvec in place with a factor of band_factor (solve::band::solve) for the
// realizations whose op has BAND_OP_SOLVE: one workgroup per realization, `binfo[r].cols` of its 2n column steps per dispatch from bctl[r].prog on (band_arm
// clears the progress, the host dispatches it until every step is done; see band_factor). Steps
// 0..n: forward by columns (x_j /= l_jj by thread 0, then x_i -= l_ij x_j below it in
// parallel); steps n..2n: backward by rows of L, j = 2n - 1 - step (x_j /= l_jj, then
// x_{j-i} -= l_{j, j-i} x_j).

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
    let w = bw + 1u;
    let o = binfo[r].band_off;
    let v = binfo[r].vec_off;
    for (var st = span.x; st < span.y; st++) {
        if st < n {
            let j = st;
            if lid == 0u {
                bvec[v + j] = bvec[v + j] / fac[o + j * w];
            }
            sync();
            let xj = bvec[v + j];
            let m = min(bw, n - 1u - j);
            for (var i = 1u + lid; i <= m; i += WG) {
                bvec[v + j + i] = bvec[v + j + i] - fac[o + j * w + i] * xj;
            }
        } else {
            let j = 2u * n - 1u - st;
            if lid == 0u {
                bvec[v + j] = bvec[v + j] / fac[o + j * w];
            }
            sync();
            let xj = bvec[v + j];
            let m = min(bw, j);
            for (var i = 1u + lid; i <= m; i += WG) {
                bvec[v + j - i] = bvec[v + j - i] - fac[o + (j - i) * w + i] * xj;
            }
        }
        sync();
    }
    if lid == 0u {
        bctl[r].prog = span.y;
    }
}
