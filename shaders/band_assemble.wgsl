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

// d2E/dd2 of bond b (solve::newton::bond_hessian).
fn bond_hess(b: u32, rg: u32) -> vec4<real> {
    let k = stat[P.o_k + b];
    let st = bond_stretch_at(b, band_rest(b, rg));
    let d = st.d;
    let len = st.len;
    let s = st.s;
    if !(len > 0.0) {
        return vec4<real>(k, 0.0, 0.0, k);
    }
    let n = vec2<real>(d.x / len, d.y / len);
    let t = s / len;
    let n00 = n.x * n.x;
    let n01 = n.x * n.y;
    let n10 = n.y * n.x;
    let n11 = n.y * n.y;
    return vec4<real>(
        k * (n00 + t * (1.0 - n00)),
        k * (n01 + t * (0.0 - n01)),
        k * (n10 + t * (0.0 - n10)),
        k * (n11 + t * (1.0 - n11)),
    );
}

fn tr4(m: vec4<real>) -> vec4<real> {
    return vec4<real>(m.x, m.z, m.y, m.w);
}

// One entry of a hinge's haa or hbb (solve::newton::triplet_hessian).
fn hinge_self(g: real, x: vec2<real>, y: vec2<real>, c: real, xx: real, p: u32, q: u32) -> real {
    let id = select(real(0.0), real(1.0), p == q);
    let mixed = x[p] * y[q] + y[p] * x[q];
    return c * (3.0 * g * x[p] * x[q] - mixed - g * id) / xx;
}

// The 3x3 blocks of hinge m over (j, i, k), in the order blk[q][p] = out[3q + p]
// (solve::newton::triplet_block).
fn hinge_blocks(m: u32) -> array<vec4<real>, 9> {
    let j = idx[P.o_tj + m];
    let i = idx[P.o_ti + m];
    let k = idx[P.o_tk + m];
    let ui = ld2(i);
    let a = stat2(P.o_e0a + 2u * m) + (ld2(j) - ui);
    let b = stat2(P.o_e0b + 2u * m) + (ld2(k) - ui);
    let c = stat[P.o_c + m];
    let aa = dot2(a, a);
    let bb = dot2(b, b);
    var out: array<vec4<real>, 9>;
    if !(aa > 0.0 && bb > 0.0) {
        return out;
    }
    let la = sqrt(aa);
    let lb = sqrt(bb);
    let ah = vec2<real>(a.x / la, a.y / la);
    let bh = vec2<real>(b.x / lb, b.y / lb);
    let g = ah.x * bh.x + ah.y * bh.y;
    var haa: vec4<real>;
    var hbb: vec4<real>;
    var hab: vec4<real>;
    for (var p = 0u; p < 2u; p++) {
        for (var q = 0u; q < 2u; q++) {
            let id = select(real(0.0), real(1.0), p == q);
            haa[2u * p + q] = hinge_self(g, ah, bh, c, aa, p, q);
            hbb[2u * p + q] = hinge_self(g, bh, ah, c, bb, p, q);
            hab[2u * p + q] =
                c * (id - ah[p] * ah[q] - bh[p] * bh[q] + g * ah[p] * bh[q]) / (la * lb);
        }
    }
    let hba = tr4(hab);
    let ji = -(haa + hab);
    let ki = -(hba + hbb);
    let ii = (haa + hab) + (hba + hbb);
    out[0] = haa;
    out[1] = ji;
    out[2] = hab;
    out[3] = tr4(ji);
    out[4] = ii;
    out[5] = tr4(ki);
    out[6] = hba;
    out[7] = ki;
    out[8] = hbb;
    return out;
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
