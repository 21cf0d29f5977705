/* gather_positions -- copy the caller's positions into the topology's
 * internal (locality-preserving) vertex order, padded to float4.
 *
 * One work-item per internal vertex i (global size may exceed n_vertices).
 * inputs   positions  (V * 3) float, caller order, packed xyz
 *          order      (V,) int, caller index of internal vertex i;
 *                     a permutation of [0, V)
 * outputs  internal   (V,) float4, internal order, .w = 0
 */
__kernel void gather_positions(__global const float *positions,
                               __global const int *order,
                               // outputs
                               __global float4 *internal,
                               const int n_vertices)
{
    int i = get_global_id(0);
    if (i >= n_vertices)
        return;
    int o = 3 * order[i];  /* scalar loads: vload3 does not vectorize on PoCL 3.0 */
    internal[i] = (float4)(positions[o], positions[o + 1], positions[o + 2], 0.0f);
}
