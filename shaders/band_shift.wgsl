// The first stage of a factorisation (solve::band::shift_into): fac = hess + bshift[r] I, one
// invocation per node of the batch (a free node copies its two columns), and every
// realization's factorisation flag set to 1 (band_factor clears it at a pivot that is not
// positive).

@compute @workgroup_size(WG)
fn band_shift(@builtin(global_invocation_id) gid: vec3<u32>) {
    let nd = gid.x;
    if nd < P.n_real {
        bstat[nd] = 1u;
    }
    if nd >= P.nn {
        return;
    }
    let col = dofs[nd];
    if col == NO_DOF {
        return;
    }
    let info = binfo[idx[P.o_nown + nd]];
    let w = info.bw + 1u;
    let at = info.band_off + col * w;
    let mu = bshift[idx[P.o_nown + nd]];
    for (var t = 0u; t < 2u * w; t++) {
        var v = hess[at + t];
        if t == 0u || t == w {
            v = v + mu;
        }
        fac[at + t] = v;
    }
}
