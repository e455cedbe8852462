// Per-node gather: sums the node's incident bond and triplet forces through the CSR incidence
// list (bonds in index order, then triplets in index order: the accumulation order of
// energy::forces), then zeroes clamped nodes (solve::Problem::eval). No atomics.

fn node_gather_at(n: u32) {
    var fx: real = 0.0;
    var fy: real = 0.0;
    let q0 = idx[P.o_csr + n];
    let q1 = idx[P.o_csr + n + 1u];
    for (var q = q0; q < q1; q += 1u) {
        let ent = idx[P.o_inc + q];
        let id = ent >> 3u;
        let role = ent & 7u;
        switch role {
            case 0u: {
                fx += work[P.o_fb + 2u * id];
                fy += work[P.o_fb + 2u * id + 1u];
            }
            case 1u: {
                fx -= work[P.o_fb + 2u * id];
                fy -= work[P.o_fb + 2u * id + 1u];
            }
            case 2u: {
                fx += work[P.o_ft + 4u * id];
                fy += work[P.o_ft + 4u * id + 1u];
            }
            case 3u: {
                fx += work[P.o_ft + 4u * id + 2u];
                fy += work[P.o_ft + 4u * id + 3u];
            }
            default: {
                let o = P.o_ft + 4u * id;
                fx -= work[o] + work[o + 2u];
                fy -= work[o + 1u] + work[o + 3u];
            }
        }
    }
    if idx[P.o_free + n] == 0u {
        fx = 0.0;
        fy = 0.0;
    }
    f[2u * n] = fx;
    f[2u * n + 1u] = fy;
}

@compute @workgroup_size(WG)
fn node_gather(@builtin(global_invocation_id) g: vec3<u32>) {
    let n = g.x;
    if n >= P.nn {
        return;
    }
    if ctl[idx[P.o_nown + n]].eval == 0u {
        return;
    }
    node_gather_at(n);
}
