// Clears every realization's progress (bctl.prog) before a kernel that runs over several
// dispatches (band_factor, band_solve): one invocation per realization.

@compute @workgroup_size(WG)
fn band_arm(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x < P.n_real {
        bctl[gid.x].prog = 0u;
    }
}
