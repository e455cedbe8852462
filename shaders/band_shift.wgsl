// The first stage of a factorisation (solve::band::shift_into) for the realizations whose op has
// BAND_OP_FACTOR: fac = hess + mu I (mu = bscal.shift, or shift x diag with BAND_OP_RELATIVE),
// one invocation per node of the batch (a free node copies its two columns), and each such
// realization's flag set to 1 (band_factor clears it at a pivot that is not positive).

@compute @workgroup_size(WG)
fn band_shift(@builtin(global_invocation_id) gid: vec3<u32>) {
    let nd = gid.x;
    if nd < P.n_real && (bctl[nd].op & BAND_OP_FACTOR) != 0u {
        bctl[nd].stat = 1u;
    }
    if nd >= P.nn {
        return;
    }
    let col = dofs[nd];
    if col == NO_DOF {
        return;
    }
    let r = idx[P.o_nown + nd];
    if (bctl[r].op & BAND_OP_FACTOR) == 0u {
        return;
    }
    let info = binfo[r];
    let w = info.bw + 1u;
    let at = info.band_off + col * w;
    var mu = bscal[r].shift;
    if (bctl[r].op & BAND_OP_RELATIVE) != 0u {
        mu = mu * bscal[r].diag;
    }
    for (var t = 0u; t < 2u * w; t++) {
        var v = hess[at + t];
        if t == 0u || t == w {
            v = v + mu;
        }
        fac[at + t] = v;
    }
}
