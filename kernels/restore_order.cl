#ifndef CLN_PREFETCH
#define CLN_PREFETCH 0
#endif

/* restore_order -- bring per-vertex rows from an internal order (the
 * topology's, or a cluster layout's sequence) back to the caller's order
 * (the inverse of gather_positions).
 *
 * One work-item per `span` caller vertices, from span * id (global size
 * may exceed n_vertices / span); reads are scattered, writes sequential
 * (cheaper than the reverse here: writes scattered by the inverse
 * permutation, with prefetchw, took 2.22M shuffled vertices ~5 ms longer).
 * On a CPU (CLN_PREFETCH, span 16) each work-item prefetches the row 32
 * vertices ahead: the scattered reads otherwise wait on memory one by one
 * (shuffled 2.22M vertices: ~13 ms one row a work-item without prefetch,
 * ~9.5 with).  Both ends of the row: one 12-byte row in eight crosses a
 * cache line, and its second line was left to the load (~0.6 ms of a
 * shuffled 2.22M call, paired; docs/performance.md).
 * inputs   internal  (V * 3) float, internal order
 *          rank      (V,) int, internal index of caller vertex v;
 *                    a permutation of [0, V)
 * outputs  caller    (V * 3) float, caller order
 */
__kernel void restore_order(__global const float *internal,
                            __global const int *rank,
                            // outputs
                            __global float *caller,
                            const int span,
                            const int n_vertices)
{
    int first = (int)get_global_id(0) * span;
    int last = cln_span_end(first, span, n_vertices);
    for (int v = first; v < last; ++v) {
#if CLN_PREFETCH
        if (v + 32 < n_vertices) {
            __global const float *ahead = internal + 3 * rank[v + 32];
            __builtin_prefetch(ahead);
            __builtin_prefetch(ahead + 2);
        }
#endif
        int r = 3 * rank[v];
        caller[3 * v] = internal[r];
        caller[3 * v + 1] = internal[r + 1];
        caller[3 * v + 2] = internal[r + 2];
    }
}
