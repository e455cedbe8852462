// The largest |diagonal entry| of each assembled Hessian (Pattern::diag_scale: the shift scale of
// the Levenberg-Marquardt ladder) into bscal.diag, for the realizations whose op has
// BAND_OP_ASSEMBLE: one workgroup per realization, each thread over a stride of the diagonal,
// then the workgroup tree (max is exact, so the order does not matter).

@compute @workgroup_size(WG)
fn band_diag(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let r = wid.x;
    if r >= P.n_real {
        return;
    }
    let info = binfo[r];
    var m = real(0.0);
    if (bctl[r].op & BAND_OP_ASSEMBLE) != 0u {
        let w = info.bw + 1u;
        for (var j = lid; j < info.n; j += WG) {
            m = max(m, abs(hess[info.band_off + j * w]));
        }
    }
    red_a[lid] = m;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s = s / 2u) {
        if lid < s {
            red_a[lid] = max(red_a[lid], red_a[lid + s]);
        }
        workgroupBarrier();
    }
    if lid == 0u && (bctl[r].op & BAND_OP_ASSEMBLE) != 0u {
        bscal[r].diag = max(red_a[0], REAL_MIN_POSITIVE);
    }
}
