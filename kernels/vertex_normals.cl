/* vertex_normals -- smooth per-vertex normals, two ways (docs/algorithms.md).
 * Both are gathers in an order fixed by the topology: no atomics, the same
 * input always gives the same bits.  Both read and write the topology's
 * internal vertex order (restore_order.cl maps the result back when that
 * order is not the caller's).
 *
 * Defines: CLN_WEIGHTING (clnormals.h); CLN_PACKED_POSITIONS (clnormals.h,
 * used by vertex_normals_fused); CLN_SLOTS, the number of fixed adjacency
 * slots per vertex.
 *
 * A vertex with no contributing face (isolated, or only zero-area faces, or
 * contributions that cancel exactly) gets (0, 0, 0); every other vertex a
 * unit vector.
 */
#ifndef CLN_SLOTS
#error "define CLN_SLOTS (fixed adjacency slots per vertex, e.g. 6)"
#endif
#ifndef CLN_WEIGHTING
#error "define CLN_WEIGHTING (0 uniform, 1 area, 2 angle, 3 max)"
#endif
#ifndef CLN_PACKED_POSITIONS
#error "define CLN_PACKED_POSITIONS (1: packed float xyz, 0: float4)"
#endif


/* vertex_normals_gather -- second stage after face_normals.
 * One work-item per internal vertex v (global size may exceed n_vertices).
 * inputs   face_normals    (F * 3) float, from face_normals
 *          face_areas      (F,) float, from face_normals (area weighting)
 *          corner_weights  (F * 3) float, from face_normals (a parameter of
 *                          the angle and max weightings only)
 *          offsets         (V + 1,) int, CSR row starts, offsets[V] = 3F
 *          corners         (3F,) int, f * 3 + k for each corner at v
 * outputs  normals         (V * 3) float, internal order
 */
__kernel void vertex_normals_gather(__global const float *face_normals,
                                    __global const float *face_areas,
                                    CLN_CORNER_WEIGHTS_PARAMETER(__global const float *corner_weights)
                                    __global const int *offsets,
                                    __global const int *corners,
                                    // outputs
                                    __global float *normals,
                                    const int n_vertices)
{
    int v = get_global_id(0);
    if (v >= n_vertices)
        return;
    float3 sum = (float3)(0.0f);
    int end = offsets[v + 1];
    for (int e = offsets[v]; e < end; ++e) {
        int corner = corners[e];
        int f = corner / 3;
        float3 n = cln_load3(f, face_normals);
#if CLN_WEIGHTING == CLN_UNIFORM
        sum += n;
#elif CLN_WEIGHTING == CLN_AREA
        sum += face_areas[f] * n;
#else
        sum += corner_weights[corner] * n;
#endif
    }
    cln_store3(cln_safe_normalize(sum), v, normals);
}

/* vertex_normals_fused -- one pass, no face buffer: each incidence of v in
 * a face (v, j, k) (rotated so that v comes first, winding kept) is stored
 * as the pair (j, k), and the face's cross product is recomputed as
 * (p_j - p_v) x (p_k - p_v).  This kernel sums the first CLN_SLOTS pairs
 * of every vertex, kept in column-major fixed slots; the slot loop is fully
 * unrolled and the kernel has no other loop, so that PoCL can vectorize the
 * loop over work-items (LLVM vectorizes innermost loops only: with an inner
 * loop left, the code stays scalar, ~2x slower here).  Vertices with more
 * pairs get their raw sum stored, for vertex_normals_overflow to finish.
 * One work-item per internal vertex v (global size may exceed n_vertices;
 * n_vertices >= 1).
 * inputs   positions         internal order, layout per CLN_PACKED_POSITIONS
 *          slots             (CLN_SLOTS * V * 2) int, the pair (j, k) of
 *                            slot s of v at 2 (s * V + v); an unused slot
 *                            holds (v, v), which adds zero
 *          overflow_offsets  (V + 1,) int, CSR row starts into the overflow
 *                            pairs (only whether a row is empty is used here)
 * outputs  normals           (V * 3) float, internal order: the unit normal,
 *                            or for a vertex with overflow pairs its raw sum
 */
__kernel void vertex_normals_fused(CLN_POSITIONS positions,
                                   __global const int *slots,
                                   __global const int *overflow_offsets,
                                   // outputs
                                   __global float *normals,
                                   const int n_vertices)
{
    /* no early return (control flow blocks the vectorizer): ids past the
     * end redo the last vertex and store the same bits there */
    int id = get_global_id(0);
    int v = id < n_vertices ? id : n_vertices - 1;
    float px, py, pz;
    float sx = 0.0f, sy = 0.0f, sz = 0.0f;
    CLN_LOAD_XYZ(positions, v, px, py, pz);
#pragma unroll
    for (int s = 0; s < CLN_SLOTS; ++s) {
        int slot = 2 * (s * n_vertices + v); /* int pairs read as two ints: int2 loads do not vectorize */
        cln_add_pair(positions, slots[slot], slots[slot + 1], px, py, pz, &sx, &sy, &sz);
    }
    float nx = sx, ny = sy, nz = sz;
    cln_normalize(&nx, &ny, &nz);
    bool finished = overflow_offsets[v + 1] == overflow_offsets[v];
    normals[3 * v] = finished ? nx : sx;
    normals[3 * v + 1] = finished ? ny : sy;
    normals[3 * v + 2] = finished ? nz : sz;
}

/* vertex_normals_overflow -- finish the vertices with more than CLN_SLOTS
 * pairs, after vertex_normals_fused: add their overflow pairs to the raw
 * sum it stored, in CSR order, and normalize.
 * One work-item per such vertex (global size may exceed n_overflow_vertices).
 * inputs   positions          as for vertex_normals_fused
 *          overflow_vertices  (n_overflow_vertices,) int, internal ids of the
 *                             vertices whose overflow row is not empty
 *          overflow_offsets   (V + 1,) int, CSR row starts into overflow
 *          overflow           (n_overflow,) int2 pairs (j, k) beyond the slots
 * in/out   normals            (V * 3) float, internal order: raw sums in,
 *                             unit normals (or zero) out, at those vertices
 */
__kernel void vertex_normals_overflow(CLN_POSITIONS positions,
                                      __global const int *overflow_vertices,
                                      __global const int *overflow_offsets,
                                      __global const int2 *overflow,
                                      // outputs
                                      __global float *normals,
                                      const int n_overflow_vertices)
{
    int i = get_global_id(0);
    if (i >= n_overflow_vertices)
        return;
    int v = overflow_vertices[i];
    float px, py, pz;
    float sx = normals[3 * v], sy = normals[3 * v + 1], sz = normals[3 * v + 2];
    CLN_LOAD_XYZ(positions, v, px, py, pz);
    int end = overflow_offsets[v + 1];
    for (int e = overflow_offsets[v]; e < end; ++e) {
        int2 jk = overflow[e];
        cln_add_pair(positions, jk.x, jk.y, px, py, pz, &sx, &sy, &sz);
    }
    cln_store_unit(sx, sy, sz, v, normals);
}
