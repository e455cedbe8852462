// The Hessian blocks of one bond and one hinge as pure functions of their geometry, shared by
// both device assemblies (band_assemble in the kernel table, sparse_assemble in the sparse
// module; each prelude defines `real`). Twins: solve::newton::bond_hessian, triplet_hessian and
// hinge_blocks. A 2x2 block is a vec4 (h00, h01, h10, h11), h[r][c] at 2r + c.

fn tr4(m: vec4<real>) -> vec4<real> {
    return vec4<real>(m.x, m.z, m.y, m.w);
}

// d2E/dd2 of a bond of stiffness k whose current vector is d, of length len, stretched by s.
fn bond_block_of(d: vec2<real>, len: real, s: real, k: real) -> vec4<real> {
    if !(len > real(0.0)) {
        // Coincident ends: no direction; an isotropic stiffness keeps the block harmless.
        return vec4<real>(k, real(0.0), real(0.0), k);
    }
    let n = vec2<real>(d.x / len, d.y / len);
    let t = s / len;
    var h: vec4<real>;
    for (var p = 0u; p < 2u; p++) {
        for (var q = 0u; q < 2u; q++) {
            let nn = n[p] * n[q];
            let id = select(real(0.0), real(1.0), p == q);
            h[2u * p + q] = k * (nn + t * (id - nn));
        }
    }
    return h;
}

// A hinge's (H_aa, H_ab, H_bb) at arms a and b (bending constant c); zero when an arm has no
// length.
fn hinge_arms(a: vec2<real>, b: vec2<real>, c: real) -> array<vec4<real>, 3> {
    let aa = a.x * a.x + a.y * a.y;
    let bb = b.x * b.x + b.y * b.y;
    var out: array<vec4<real>, 3>;
    if !(aa > real(0.0) && bb > real(0.0)) {
        return out;
    }
    let la = sqrt(aa);
    let lb = sqrt(bb);
    let ah = vec2<real>(a.x / la, a.y / la);
    let bh = vec2<real>(b.x / lb, b.y / lb);
    let g = ah.x * bh.x + ah.y * bh.y;
    for (var p = 0u; p < 2u; p++) {
        for (var q = 0u; q < 2u; q++) {
            let id = select(real(0.0), real(1.0), p == q);
            let mixed = ah[p] * bh[q] + bh[p] * ah[q];
            out[0][2u * p + q] = c * (real(3.0) * g * ah[p] * ah[q] - mixed - g * id) / aa;
            out[2][2u * p + q] = c * (real(3.0) * g * bh[p] * bh[q] - mixed - g * id) / bb;
            out[1][2u * p + q] = c * (id - ah[p] * ah[q] - bh[p] * bh[q] + g * ah[p] * bh[q]) / (la * lb);
        }
    }
    return out;
}

// The 3x3 node blocks over (j, i, k) of a hinge with arm blocks h = (H_aa, H_ab, H_bb), in the
// order blk[q][p] = out[3q + p].
fn hinge_node_blocks(h: array<vec4<real>, 3>) -> array<vec4<real>, 9> {
    let haa = h[0];
    let hab = h[1];
    let hbb = h[2];
    let hba = tr4(hab);
    let ji = -(haa + hab);
    let ki = -(hba + hbb);
    let ii = (haa + hab) + (hba + hbb);
    return array<vec4<real>, 9>(haa, ji, hab, tr4(ji), ii, tr4(ki), hba, ki, hbb);
}
