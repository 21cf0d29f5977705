/* vertex_normals_stream -- smooth per-vertex normals straight from the
 * caller's faces, with no adjacency built (docs/algorithms.md, "One-shot
 * calls").  For devices whose work-groups run on CPU threads (PoCL): a few
 * sequential streams over contiguous face ranges, each summing into its own
 * accumulator array with plain adds (no atomics, no races), then one
 * per-vertex pass that adds the streams' sums in stream order.  Every sum is
 * taken in a fixed order, so the same input on the same device always gives
 * the same bits.
 *
 * Defines: CLN_WEIGHTING (clnormals.h); CLN_INDEX_IS_LONG, 1 when the
 * caller's face indices are long, 0 for int (faces are read as given, never
 * converted on the host); CLN_STREAMS, the number of streams (the finish
 * kernel unrolls over them).
 */
#ifndef CLN_WEIGHTING
#error "define CLN_WEIGHTING (0 uniform, 1 area, 2 angle, 3 max)"
#endif
#ifndef CLN_INDEX_IS_LONG
#error "define CLN_INDEX_IS_LONG (1: long face indices, 0: int)"
#endif
#if CLN_INDEX_IS_LONG
#define CLN_INDEX long
#else
#define CLN_INDEX int
#endif
#ifndef CLN_STREAMS
#error "define CLN_STREAMS (number of face streams, >= 1)"
#endif

/* stream_sums -- one work-item per stream s (global size CLN_STREAMS, any
 * local size): faces [s * chunk, min(F, (s + 1) * chunk)) in order, adding
 * each corner's weighted normal w n_f to its vertex's row of the stream's
 * accumulator.
 * inputs   positions   (V * 3) float, packed, caller order
 *          faces       (F * 3) CLN_INDEX, counter-clockwise
 * in/out   sums        (CLN_STREAMS * V * 3) float, zero on entry; stream s
 *                      owns rows [s * V, (s + 1) * V)
 * outputs  first_bad   (CLN_STREAMS,) int: the first face of the stream
 *                      with an index outside [0, V) (that face is skipped),
 *                      or n_faces when there is none
 * Weights (as face_normals.cl): the face's cross product c from its two
 * shortest edges; area adds c itself (= 2 A_f n_f), uniform n_f, angle
 * theta_k n_f, max (sin theta_k / (|a| |b|)) n_f; a zero-area face adds 0.
 */
__kernel void stream_sums(__global const float *positions,
                          __global const CLN_INDEX *faces,
                          // outputs
                          __global float *sums,
                          __global int *first_bad,
                          const int n_faces,
                          const int n_vertices,
                          const int chunk)
{
    int s = get_global_id(0);
    if (s >= CLN_STREAMS)
        return;
    __global float *own = sums + (size_t)s * 3 * (size_t)n_vertices;
    int begin = s * chunk;
    int end = min(n_faces, begin + chunk);
    int bad = n_faces;
    for (int f = begin; f < end; ++f) {
        CLN_INDEX i0 = faces[3 * (size_t)f], i1 = faces[3 * (size_t)f + 1], i2 = faces[3 * (size_t)f + 2];
        /* one unsigned comparison per index also catches negatives */
        if ((ulong)i0 >= (ulong)n_vertices || (ulong)i1 >= (ulong)n_vertices || (ulong)i2 >= (ulong)n_vertices) {
            bad = min(bad, f);
            continue;
        }
        float3 p0 = cln_load3_scalar(i0, positions), p1 = cln_load3_scalar(i1, positions);
        float3 p2 = cln_load3_scalar(i2, positions);
        float3 a = p1 - p0, b = p2 - p0;
        float cx, cy, cz;
        cln_stable_cross(a.x, a.y, a.z, b.x, b.y, b.z, &cx, &cy, &cz);
        float3 c = (float3)(cx, cy, cz);
#if CLN_WEIGHTING == CLN_AREA
        float3 t0 = c, t1 = c, t2 = c;
#else
        float len_c = length(c);
        /* rescaling normalize: c * (1 / |c|) would overflow for a subnormal |c| */
        float3 n = len_c > 0.0f ? cln_safe_normalize(c) : (float3)(0.0f);
#if CLN_WEIGHTING == CLN_UNIFORM
        float3 t0 = n, t1 = n, t2 = n;
#else
        float3 w = cln_face_corner_weights(p0, p1, p2, len_c);
        float3 t0 = w.x * n, t1 = w.y * n, t2 = w.z * n;
#endif
#endif
        /* rows of one stream: no other work-item writes them */
        own[3 * i0] += t0.x;
        own[3 * i0 + 1] += t0.y;
        own[3 * i0 + 2] += t0.z;
        own[3 * i1] += t1.x;
        own[3 * i1 + 1] += t1.y;
        own[3 * i1 + 2] += t1.z;
        own[3 * i2] += t2.x;
        own[3 * i2 + 1] += t2.y;
        own[3 * i2 + 2] += t2.z;
    }
    first_bad[s] = bad;
}

/* stream_finish -- one work-item per vertex v (global size may exceed V):
 * the streams' sums at v, added in stream order, normalized.
 * inputs   sums     (CLN_STREAMS * V * 3) float, from stream_sums
 * outputs  normals  (V * 3) float: unit rows, or (0, 0, 0) where the sum is 0
 */
__kernel void stream_finish(__global const float *sums,
                            // outputs
                            __global float *normals,
                            const int n_vertices)
{
    /* no early return (it blocks PoCL's vectorizer): ids past the end redo
     * the last vertex and store the same bits there */
    int id = get_global_id(0);
    int v = id < n_vertices ? id : n_vertices - 1;
    size_t stride = 3 * (size_t)n_vertices;
    float sx = 0.0f, sy = 0.0f, sz = 0.0f;
#pragma unroll
    for (int s = 0; s < CLN_STREAMS; ++s) {
        sx += sums[s * stride + 3 * v];
        sy += sums[s * stride + 3 * v + 1];
        sz += sums[s * stride + 3 * v + 2];
    }
    cln_store_unit(sx, sy, sz, v, normals);
}
