// The free-DOF Hessian into band storage (solve::band::assemble) of the realizations whose op
// has BAND_OP_ASSEMBLE, at their ramp fraction bscal.frac: one invocation per node of the batch; a free node owns its two columns, zeroes them and adds, for each incident term in
// incidence order, the term's 2x2 blocks d2E/(du_q du_p) against every free node q of the term
// (p the node itself), on and below the diagonal. No atomics: each value has one writer.
// A 2x2 block is a vec4 (h00, h01, h10, h11), h[r][c] at 2r + c.

fn band_add(o: u32, w: u32, q: u32, col: u32, h: vec4<real>) {
    let row = dofs[q];
    if row == NO_DOF {
        return;
    }
    for (var c = 0u; c < 2u; c++) {
        for (var r = 0u; r < 2u; r++) {
            let i = row + r;
            let j = col + c;
            if i >= j {
                let s = o + j * w + (i - j);
                hess[s] = hess[s] + h[2u * r + c];
            }
        }
    }
}

// d2E/dd2 of bond b (solve::newton::bond_hessian; lib/hessian.wgsl).
fn bond_hess(b: u32, rg: u32) -> vec4<real> {
    let st = bond_stretch_at(b, band_rest(b, rg));
    return bond_block_of(st.d, st.len, st.s, stat[P.o_k + b]);
}

// The 3x3 blocks of hinge m over (j, i, k), in the order blk[q][p] = out[3q + p]
// (solve::newton::triplet_block; lib/hessian.wgsl).
fn hinge_blocks(m: u32) -> array<vec4<real>, 9> {
    let ui = ld2(idx[P.o_ti + m]);
    let a = stat2(P.o_e0a + 2u * m) + (ld2(idx[P.o_tj + m]) - ui);
    let b = stat2(P.o_e0b + 2u * m) + (ld2(idx[P.o_tk + m]) - ui);
    return hinge_node_blocks(hinge_arms(a, b, stat[P.o_c + m]));
}

@compute @workgroup_size(WG)
fn band_assemble(@builtin(global_invocation_id) gid: vec3<u32>) {
    let nd = gid.x;
    if nd >= P.nn {
        return;
    }
    let col = dofs[nd];
    if col == NO_DOF {
        return;
    }
    let rg = idx[P.o_nown + nd];
    if (bctl[rg].op & BAND_OP_ASSEMBLE) == 0u {
        return;
    }
    let info = binfo[rg];
    let w = info.bw + 1u;
    let o = info.band_off;
    for (var t = 0u; t < 2u * w; t++) {
        hess[o + col * w + t] = 0.0;
    }
    for (var e = idx[P.o_csr + nd]; e < idx[P.o_csr + nd + 1u]; e++) {
        let ent = idx[P.o_inc + e];
        let id = ent >> 3u;
        let role = ent & 7u;
        if role == ROLE_BOND_J || role == ROLE_BOND_I {
            let h = bond_hess(id, rg);
            let on_i = role == ROLE_BOND_I;
            band_add(o, w, idx[P.o_bi + id], col, select(-h, h, on_i));
            band_add(o, w, idx[P.o_bj + id], col, select(h, -h, on_i));
        } else {
            let blk = hinge_blocks(id);
            var p = 1u;
            if role == ROLE_TRIP_J {
                p = 0u;
            } else if role == ROLE_TRIP_K {
                p = 2u;
            }
            band_add(o, w, idx[P.o_tj + id], col, blk[p]);
            band_add(o, w, idx[P.o_ti + id], col, blk[3u + p]);
            band_add(o, w, idx[P.o_tk + id], col, blk[6u + p]);
        }
    }
}
