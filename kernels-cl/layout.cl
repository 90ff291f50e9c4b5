// Layout probe: writes sizeof(Params) and each field's offset, so the host
// can check that crates/pss-core/src/params.rs matches common/types.h.
__kernel void layout(__global int* out) {
    if (get_global_id(0) != 0) return;
    Params s;
    char* base = (char*)&s;
    out[0] = (int)sizeof(Params);
    out[1] = (int)((char*)&s.dims - base);
    out[2] = (int)((char*)&s.spacing - base);
    out[3] = (int)((char*)&s.h - base);
    out[4] = (int)((char*)&s.rho - base);
    out[5] = (int)((char*)&s.a1 - base);
    out[6] = (int)((char*)&s.b - base);
    out[7] = (int)((char*)&s.eps_t - base);
    out[8] = (int)((char*)&s.pred_iters - base);
    out[9] = (int)((char*)&s.corr_iters - base);
    out[10] = (int)((char*)&s.min_neighbours - base);
}

__kernel void layout_cloud(__global int* out) {
    if (get_global_id(0) != 0) return;
    CloudParams s;
    char* base = (char*)&s;
    out[0] = (int)sizeof(CloudParams);
    out[1] = (int)((char*)&s.origin - base);
    out[2] = (int)((char*)&s.dims - base);
    out[3] = (int)((char*)&s.h - base);
    out[4] = (int)((char*)&s.rho - base);
    out[5] = (int)((char*)&s.iterations - base);
    out[6] = (int)((char*)&s.min_neighbours - base);
    out[7] = (int)((char*)&s.levels - base);
}

__kernel void layout_render(__global int* out) {
    if (get_global_id(0) != 0) return;
    RenderParams s;
    char* base = (char*)&s;
    out[0] = (int)sizeof(RenderParams);
    out[1] = (int)((char*)&s.eye - base);
    out[2] = (int)((char*)&s.u - base);
    out[3] = (int)((char*)&s.v - base);
    out[4] = (int)((char*)&s.w - base);
    out[5] = (int)((char*)&s.light - base);
    out[6] = (int)((char*)&s.size - base);
    out[7] = (int)((char*)&s.b - base);
    out[8] = (int)((char*)&s.eps_hit - base);
    out[9] = (int)((char*)&s.reflectivity - base);
    out[10] = (int)((char*)&s.pad - base);
}
