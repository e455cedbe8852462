// Batched CG node update, per node, as chosen by cg_control (ctl.op): START saves the base point
// (ub = u, fo = f; d = f on a restart) and moves to the first trial point; TRIAL moves to
// u = ub + a d; RESTORE goes back to the base point; DIR sets d = f + beta d.

fn cg_update_at(n: u32, r: u32) {
    let op = ctl[r].op;
    if op == OP_NONE {
        return;
    }
    let x = 2u * n;
    let y = x + 1u;
    let a = scal[r].a;
    if op == OP_START {
        if ctl[r].restart_d != 0u {
            v[x] = f[x];
            v[y] = f[y];
        }
        work[P.o_ub + x] = u[x];
        work[P.o_ub + y] = u[y];
        work[P.o_fo + x] = f[x];
        work[P.o_fo + y] = f[y];
        u[x] = work[P.o_ub + x] + a * v[x];
        u[y] = work[P.o_ub + y] + a * v[y];
    } else if op == OP_TRIAL {
        u[x] = work[P.o_ub + x] + a * v[x];
        u[y] = work[P.o_ub + y] + a * v[y];
    } else if op == OP_RESTORE {
        u[x] = work[P.o_ub + x];
        u[y] = work[P.o_ub + y];
        f[x] = work[P.o_fo + x];
        f[y] = work[P.o_fo + y];
    } else if op == OP_DIR {
        let b = scal[r].beta;
        v[x] = f[x] + b * v[x];
        v[y] = f[y] + b * v[y];
    }
}

@compute @workgroup_size(WG)
fn cg_update(@builtin(global_invocation_id) g: vec3<u32>) {
    let n = g.x;
    if n >= P.nn {
        return;
    }
    cg_update_at(n, idx[P.o_nown + n]);
}
