// Persistent layout: one workgroup per realization loops P.iters iterations inside one dispatch,
// running the same per-element functions as the multi-dispatch kernels, separated by workgroup
// barriers. A finished realization leaves the loop at once (its workgroup exits).

@compute @workgroup_size(WG)
fn persistent(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid3: vec3<u32>) {
    let r = wid.x;
    let lid = lid3.x;
    let rg = ranges[r];
    let fire = P.method == METHOD_FIRE;
    for (var it = 0u; it < P.iters; it += 1u) {
        if lid == 0u {
            wg_flag = ctl[r].mode;
        }
        let mode = workgroupUniformLoad(&wg_flag);
        if mode == MODE_DONE {
            break;
        }
        if mode != MODE_INIT {
            reduce_forces_wg(r, lid);
        }
        if lid == 0u {
            if fire {
                fire_control_at(r);
            } else {
                cg_control_at(r);
            }
        }
        sync();
        if fire {
            for (var q = lid; q < rg.n_nodes; q += WG) {
                fire_velocity_at(rg.node_off + q, r);
            }
            sync();
            if lid == 0u {
                wg_flag = select(0u, 1u, ctl[r].mode == MODE_STEP && ctl[r].eval != 0u);
            }
            if workgroupUniformLoad(&wg_flag) != 0u {
                reduce_velocity_wg(r, lid);
            }
            sync();
            for (var q = lid; q < rg.n_nodes; q += WG) {
                fire_position_at(rg.node_off + q, r);
            }
        } else {
            for (var q = lid; q < rg.n_nodes; q += WG) {
                cg_update_at(rg.node_off + q, r);
            }
        }
        sync();
        if lid == 0u {
            wg_flag = ctl[r].eval;
        }
        if workgroupUniformLoad(&wg_flag) != 0u {
            for (var q = lid; q < rg.n_bonds; q += WG) {
                bond_force_at(rg.bond_off + q, r);
            }
            for (var q = lid; q < rg.n_trips; q += WG) {
                triplet_force_at(rg.trip_off + q);
            }
            sync();
            for (var q = lid; q < rg.n_nodes; q += WG) {
                node_gather_at(rg.node_off + q);
            }
        }
        sync();
    }
}
