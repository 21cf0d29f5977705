/* restore_order -- bring per-vertex rows from the topology's internal order
 * back to the caller's order (the inverse of gather_positions).
 *
 * One work-item per caller vertex v (global size may exceed n_vertices);
 * reads are scattered, writes sequential (cheaper than the reverse here).
 * inputs   internal  (V * 3) float, internal order
 *          rank      (V,) int, internal index of caller vertex v;
 *                    a permutation of [0, V)
 * outputs  caller    (V * 3) float, caller order
 */
__kernel void restore_order(__global const float *internal,
                            __global const int *rank,
                            // outputs
                            __global float *caller,
                            const int n_vertices)
{
    int v = get_global_id(0);
    if (v >= n_vertices)
        return;
    int r = 3 * rank[v];
    caller[3 * v] = internal[r];
    caller[3 * v + 1] = internal[r + 1];
    caller[3 * v + 2] = internal[r + 2];
}
