// Band Cholesky of fac (= hess + shift I from band_shift; solve::band::factor) for the
// realizations whose op has BAND_OP_FACTOR: one workgroup per realization, `binfo[r].cols`
// columns per dispatch from column bctl[r].prog on (band_arm clears the progress, the host
// dispatches it until every column is done: software drivers cap the loop iterations of one
// invocation, and a display GPU's watchdog caps a dispatch's time).
//
// Both paths do the twin's operations in the twin's order on every entry (its pivot's square
// root, its scaling, and the terms l(i, j) l(c, j) it loses in ascending j), so they differ from
// it and from each other only where the driver fuses a multiply-add:
//
// * blocked (binfo[r].panel = pw > 0): panels of pw columns. A panel is loaded into workgroup
//   memory (band_pan) and factorised there column by column (thread 0 checks the pivot, the
//   threads scale the column below it, then update the panel's later columns); it is stored,
//   and every entry of the trailing window it reaches (columns j0 + pw ... j0 + pw - 1 + bw) is
//   read once, loses the panel's terms (4 x 4 tiles per thread, from registers), and is written
//   once: one pass of the window through global memory per panel instead of one per column.
// * column by column in global memory (panel = 0, a band wider than the panel array): every
//   thread reads the pivot and takes its square root (thread 0 flags a pivot that is not
//   positive and finite, clearing bctl[r].stat, and stores the root), the threads scale the
//   column below it, and each thread updates whole trailing columns of the window.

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
    let pmax = workgroupUniformLoad(&band_pw);
    let w = bw + 1u;
    let o = binfo[r].band_off;
    if lid == 0u {
        band_bad = 0u;
    }
    workgroupBarrier();
    if pmax > 0u {
        factor_panels(span, n, bw, pmax, o, lid);
    } else {
        factor_columns(span, n, bw, o, lid);
    }
    if lid == 0u {
        if band_bad == 1u {
            bctl[r].stat = 0u;
        }
        bctl[r].prog = span.y;
    }
}

// The blocked path over columns span.x .. span.y of the band at offset o.
fn factor_panels(span: vec2<u32>, n: u32, bw: u32, pmax: u32, o: u32, lid: u32) {
    let w = bw + 1u;
    for (var j0 = span.x; j0 < span.y; j0 += pmax) {
        let pw = min(pmax, span.y - j0);
        let base = o + j0 * w;
        for (var t = lid; t < pw * w; t += WG) {
            band_pan[t] = fac[base + t];
        }
        workgroupBarrier();
        for (var jj = 0u; jj < pw; jj++) {
            let j = j0 + jj;
            let pj = jj * w;
            if lid == 0u && !(band_pan[pj] > 0.0 && finite(band_pan[pj])) {
                band_bad = 1u;
            }
            if workgroupUniformLoad(&band_bad) == 1u {
                break;
            }
            let m = min(bw, n - 1u - j);
            let ljj = sqrt(band_pan[pj]);
            let inv = 1.0 / ljj;
            for (var i = 1u + lid; i <= m; i += WG) {
                band_pan[pj + i] = band_pan[pj + i] * inv;
            }
            workgroupBarrier();
            if lid == 0u {
                band_pan[pj] = ljj;
            }
            // Panel column jj + k loses l(j + k + off, j) l(j + k, j), off = 0 ..= m - k.
            for (var k = 1u; k < pw - jj && k <= m; k++) {
                let lk = band_pan[pj + k];
                let pc = (jj + k) * w;
                for (var off = lid; off <= m - k; off += WG) {
                    band_pan[pc + off] = band_pan[pc + off] - band_pan[pj + k + off] * lk;
                }
            }
            workgroupBarrier();
        }
        if workgroupUniformLoad(&band_bad) == 1u {
            break;
        }
        for (var t = lid; t < pw * w; t += WG) {
            fac[base + t] = band_pan[t];
        }
        trailing_update(j0, pw, n, bw, o, lid);
        sync();
    }
}

// Every entry (i, c) of the trailing window of the panel j0 .. j0 + pw (c in c0 = j0 + pw ..
// j0 + pw - 1 + bw, c <= i <= min(j0 + pw - 1 + bw, n - 1)) loses l(i, j) l(c, j) for the panel
// columns j that reach row i, in ascending j. In coordinates relative to c0 the window is the
// lower triangle 0 <= cc <= ri < bw; each thread takes tiles of 4 x 4 of it (one load of four
// column values and four row values of the panel feeds 16 multiply-adds, held in registers),
// the tile rows ti and nt - 1 - ti folded into one row of nt + 1 tiles so the threads run over
// ceil(nt / 2) (nt + 1) tiles without idling. A term outside the band is multiplied by zero
// (a - 0 b = a exactly), so every stored entry is the twin's.
fn trailing_update(j0: u32, pw: u32, n: u32, bw: u32, o: u32, lid: u32) {
    let w = bw + 1u;
    let c0 = j0 + pw;
    let last = min(j0 + pw - 1u + bw, n - 1u);
    if c0 > last {
        return;
    }
    let nt = (bw + 3u) / 4u;
    let total = ((nt + 1u) / 2u) * (nt + 1u);
    for (var t = lid; t < total; t += WG) {
        let p = t / (nt + 1u);
        let q = t % (nt + 1u);
        var ti = p;
        var tj = q;
        if q > p {
            ti = nt - 1u - p;
            tj = q - (p + 1u);
            if ti == p {
                continue;
            }
        }
        let r0 = 4u * ti;
        let k0 = 4u * tj;
        var a0 = tile_load(o, w, c0, bw, last, r0, k0);
        var a1 = tile_load(o, w, c0, bw, last, r0, k0 + 1u);
        var a2 = tile_load(o, w, c0, bw, last, r0, k0 + 2u);
        var a3 = tile_load(o, w, c0, bw, last, r0, k0 + 3u);
        var j = j0;
        if c0 + r0 > j0 + bw {
            j = c0 + r0 - bw;
        }
        for (; j < c0; j++) {
            let pj = (j - j0) * w;
            let d = c0 + r0 - j;
            let lr = vec4<real>(pan_at(pj, d, bw), pan_at(pj, d + 1u, bw),
                                pan_at(pj, d + 2u, bw), pan_at(pj, d + 3u, bw));
            let e = c0 + k0 - j;
            a0 = a0 - lr * pan_at(pj, e, bw);
            a1 = a1 - lr * pan_at(pj, e + 1u, bw);
            a2 = a2 - lr * pan_at(pj, e + 2u, bw);
            a3 = a3 - lr * pan_at(pj, e + 3u, bw);
        }
        tile_store(o, w, c0, bw, last, r0, k0, a0);
        tile_store(o, w, c0, bw, last, r0, k0 + 1u, a1);
        tile_store(o, w, c0, bw, last, r0, k0 + 2u, a2);
        tile_store(o, w, c0, bw, last, r0, k0 + 3u, a3);
    }
}

// l(j + d, j) of the panel column at pj: zero outside the band (d > bw).
fn pan_at(pj: u32, d: u32, bw: u32) -> real {
    return select(0.0, band_pan[pj + min(d, bw)], d <= bw);
}

// Whether window entry (row ri, column cc), relative to c0, is in the window.
fn in_window(ri: u32, cc: u32, c0: u32, bw: u32, last: u32) -> bool {
    return cc <= ri && ri < bw && c0 + ri <= last;
}

// Window column cc, rows r0 .. r0 + 4 (zero where not in the window).
fn tile_load(o: u32, w: u32, c0: u32, bw: u32, last: u32, r0: u32, cc: u32) -> vec4<real> {
    var v = vec4<real>(0.0);
    for (var a = 0u; a < 4u; a++) {
        if in_window(r0 + a, cc, c0, bw, last) {
            v[a] = fac[o + (c0 + cc) * w + (r0 + a - cc)];
        }
    }
    return v;
}

// Stores the entries of window column cc, rows r0 .. r0 + 4, that are in the window.
fn tile_store(o: u32, w: u32, c0: u32, bw: u32, last: u32, r0: u32, cc: u32, v: vec4<real>) {
    for (var a = 0u; a < 4u; a++) {
        if in_window(r0 + a, cc, c0, bw, last) {
            fac[o + (c0 + cc) * w + (r0 + a - cc)] = v[a];
        }
    }
}

// The column path over columns span.x .. span.y of the band at offset o.
fn factor_columns(span: vec2<u32>, n: u32, bw: u32, o: u32, lid: u32) {
    let w = bw + 1u;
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
}
