/* face_normals -- per face: unit normal, area and (optionally) the three
 * corner weights of the chosen weighting.
 *
 * Defines: CLN_WEIGHTING (see clnormals.h); CLN_PACKED_POSITIONS 1 when
 * positions are (V * 3) packed floats, 0 when they are (V,) float4.
 *
 * One work-item per face f (global size may exceed n_faces).
 * inputs   positions       see CLN_PACKED_POSITIONS
 *          faces           (F * 3) int, counter-clockwise, indices in [0, V)
 * outputs  normals         (F * 3) float: c / |c|, c = (p1 - p0) x (p2 - p0);
 *                          (0, 0, 0) for a zero-area face
 *          areas           (F,) float: |c| / 2
 *          corner_weights  (F * 3) float, a parameter of the angle and max
 *                          weightings only (angle theta_k, or sin theta_k /
 *                          (|a| |b|)); 0 at every corner of a zero-area face
 */
#ifndef CLN_WEIGHTING
#error "define CLN_WEIGHTING (0 uniform, 1 area, 2 angle, 3 max)"
#endif
#ifndef CLN_PACKED_POSITIONS
#error "define CLN_PACKED_POSITIONS (1: packed float xyz, 0: float4)"
#endif

__kernel void face_normals(CLN_POSITIONS positions,
                           __global const int *faces,
                           // outputs
                           __global float *normals,
                           __global float *areas,
                           CLN_CORNER_WEIGHTS_PARAMETER(__global float *corner_weights)
                           const int n_faces)
{
    int f = get_global_id(0);
    if (f >= n_faces)
        return;
    float3 p0 = CLN_POSITION(positions, faces[3 * f + 0]);
    float3 p1 = CLN_POSITION(positions, faces[3 * f + 1]);
    float3 p2 = CLN_POSITION(positions, faces[3 * f + 2]);
    float3 a = p1 - p0, b = p2 - p0;
    float cx, cy, cz;
    cln_stable_cross(a.x, a.y, a.z, b.x, b.y, b.z, &cx, &cy, &cz);
    float3 c = (float3)(cx, cy, cz);
    float len_c = length(c);
    bool degenerate = !(len_c > 0.0f);
    /* rescaling normalize: c * (1 / |c|) would overflow for a subnormal |c| */
    cln_store3(degenerate ? (float3)(0.0f) : cln_safe_normalize(c), f, normals);
    areas[f] = 0.5f * len_c;

#if CLN_WEIGHTING == CLN_ANGLE || CLN_WEIGHTING == CLN_MAX
    float3 w = cln_face_corner_weights(p0, p1, p2, len_c);
    cln_store3(degenerate ? (float3)(0.0f) : w, f, corner_weights);
#endif
}
