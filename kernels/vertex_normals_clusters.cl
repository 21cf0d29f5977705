/* vertex_normals_clusters -- smooth per-vertex normals over the cluster
 * layout (cluster_build.cl; docs/algorithms.md, "Clusters"): each
 * triangle's terms computed once per cluster in local memory, then summed
 * per vertex.
 *
 * Every vertex sums its faces' terms in its CSR order (increasing corner
 * id) and every term is computed by cln_triangle_terms from the face's own
 * corners in their order, so the result does not depend on how the
 * vertices were cut into clusters (or which kernel took a vertex): the
 * same input always gives the same bits.
 *
 * vertex_normals_rows computes the same sums with no layout but the CSR
 * (one work-item per vertex, each face's terms recomputed at each corner):
 * the same bits again, for a Topology's first call, before the layout is
 * worth building.
 *
 * Defines: CLN_WEIGHTING (clnormals.h); CLN_TABLE and CLN_TRIANGLES, the
 * limits the layout was built with; CLN_PACKED_POSITIONS (clnormals.h), the
 * layout of vertex_normals_rows' positions.
 *
 * A vertex with no contributing face gets (0, 0, 0); every other vertex a
 * unit vector.
 */
#ifndef CLN_WEIGHTING
#error "define CLN_WEIGHTING (0 uniform, 1 area, 2 angle, 3 max)"
#endif
#ifndef CLN_TABLE
#error "define CLN_TABLE (the most table entries of a cluster, <= 256)"
#endif
#ifndef CLN_TRIANGLES
#error "define CLN_TRIANGLES (the most triangles of a cluster)"
#endif

#ifndef CLN_PACKED_POSITIONS
#error "define CLN_PACKED_POSITIONS (1: packed float xyz, 0: float4)"
#endif

#define CLN_CORNER_WEIGHTED (CLN_WEIGHTING == CLN_ANGLE || CLN_WEIGHTING == CLN_MAX)

/* c = a x b, and on a sliver (sin of the angle between a and b below 0.1)
 * the same from the face's two shortest edges (cln_stable_cross: exact to
 * float32 precision where the plain product loses ~eps / sin of direction).
 * The test costs ~10% of the cluster kernel on PoCL 3.0; the stable product
 * for every face, ~25% (its selects compile to branches in scalar code). */
CLN_INLINE void cln_guarded_cross(float3 a, float3 b, float *cx, float *cy, float *cz)
{
    cln_cross(a.x, a.y, a.z, b.x, b.y, b.z, cx, cy, cz);
    if (*cx * *cx + *cy * *cy + *cz * *cz < 0.01f * dot(a, a) * dot(b, b))
        cln_stable_cross(a.x, a.y, a.z, b.x, b.y, b.z, cx, cy, cz);
}

#if CLN_WEIGHTING == CLN_ANGLE
/* cln_atan2_nonneg on three lanes at once, with vector selects: these
 * kernels run scalar code, where the scalar form's selects became branches
 * (1.4x slower over a whole cluster kernel, measured). */
CLN_INLINE float3 cln_atan2_nonneg3(float3 y, float3 x)
{
    float3 ax = fabs(x);
    int3 steep = isgreater(y, ax);
    float3 hi = select(ax, y, steep), lo = select(y, ax, steep);
    float3 t = select((float3)(0.0f), lo / hi, isgreater(hi, (float3)(0.0f))); /* in [0, 1] */
    int3 above_pi8 = isgreater(t, (float3)(0.41421356f));
    float3 u = select(t, (t - 1.0f) / (t + 1.0f), above_pi8);
    float3 z = u * u;
    float3 r = (((8.05374449538e-2f * z - 1.38776856032e-1f) * z + 1.99777106478e-1f) * z - 3.33329491539e-1f) * z * u
               + u;
    r += select((float3)(0.0f), (float3)(0.78539816f), above_pi8);
    r = select(r, 1.57079633f - r, steep);
    return select(r, 3.14159265f - r, isless(x, (float3)(0.0f)));
}
#endif

/* The terms of triangle (p0, p1, p2): the vector u (c = (p1 - p0) x
 * (p2 - p0) for area, else c / |c|, or 0 for a zero-area face) and, for the
 * angle and max weightings, the weight w_k of each corner, so that corner k
 * adds w_k u (docs/algorithms.md). */
CLN_INLINE void cln_triangle_terms(float3 p0, float3 p1, float3 p2, float *ux, float *uy, float *uz, float3 *w)
{
    float cx, cy, cz;
    cln_guarded_cross(p1 - p0, p2 - p0, &cx, &cy, &cz);
#if CLN_WEIGHTING == CLN_AREA
    *ux = cx;
    *uy = cy;
    *uz = cz;
    *w = (float3)(1.0f);
#else
    float cc = cx * cx + cy * cy + cz * cz;
    float inv_len_c = cln_inv_length(cc);
    *ux = cx * inv_len_c;
    *uy = cy * inv_len_c;
    *uz = cz * inv_len_c;
#if CLN_WEIGHTING == CLN_ANGLE
    float3 e01 = p1 - p0, e12 = p2 - p1, e20 = p0 - p2; /* corner k's edges: a = e[k], b = -e[k+2] */
    float3 dots = -(float3)(dot(e01, e20), dot(e12, e01), dot(e20, e12));
    *w = inv_len_c > 0.0f ? cln_atan2_nonneg3((float3)(cc * inv_len_c), dots) : (float3)(0.0f);
#elif CLN_WEIGHTING == CLN_MAX
    *w = inv_len_c > 0.0f ? cln_face_corner_weights(p0, p1, p2, cc * inv_len_c) : (float3)(0.0f);
#else
    *w = (float3)(1.0f);
#endif
#endif
}

/* s += w u, one corner's term (the only way terms are added) */
CLN_INLINE void cln_add_term(float ux, float uy, float uz, float w, float *sx, float *sy, float *sz)
{
#if CLN_CORNER_WEIGHTED
    *sx += w * ux;
    *sy += w * uy;
    *sz += w * uz;
#else
    *sx += ux;
    *sy += uy;
    *sz += uz;
#endif
}

/* vertex_normals_clusters -- one work-group per cluster, one work-item per
 * owned vertex (local size >= the largest cluster's owned count; the layout
 * is cut to the group size the host runs).
 * inputs   positions         (V * 3) float, caller order, packed
 *          ranges            (n_clusters,) int2, [start, end) of the owned
 *                            vertices in the sequence
 *          table_offsets     (n_clusters + 1,) int
 *          table             caller vertex ids: a cluster's owned vertices,
 *                            then its halo (<= CLN_TABLE per cluster)
 *          triangle_offsets  (n_clusters + 1,) int (<= CLN_TRIANGLES each)
 *          triangles         (uint) three 8-bit local corner ids
 *          entry_offsets     (V + 1,) int, by sequence index
 *          entries           (ushort) t << 2 | k per corner of each owned vertex
 * outputs  normals           (V * 3) float, caller order: every owned vertex
 */
__kernel void vertex_normals_clusters(__global const float *positions, __global const int2 *ranges,
                                      __global const int *table_offsets, __global const int *table,
                                      __global const int *triangle_offsets, __global const uint *triangles,
                                      __global const int *entry_offsets, __global const ushort *entries,
                                      // outputs
                                      __global float *normals)
{
    __local float px[CLN_TABLE], py[CLN_TABLE], pz[CLN_TABLE];
    __local float ux[CLN_TRIANGLES], uy[CLN_TRIANGLES], uz[CLN_TRIANGLES];
#if CLN_CORNER_WEIGHTED
    __local float weights[3 * CLN_TRIANGLES];
#endif
    int c = get_group_id(0), l = get_local_id(0), group = get_local_size(0);
    int table_start = table_offsets[c], n_table = table_offsets[c + 1] - table_start;
    for (int i = l; i < n_table; i += group) {
        int g = table[table_start + i];
        px[i] = positions[3 * g];
        py[i] = positions[3 * g + 1];
        pz[i] = positions[3 * g + 2];
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    int triangle_start = triangle_offsets[c], n_triangles = triangle_offsets[c + 1] - triangle_start;
    for (int t = l; t < n_triangles; t += group) {
        uint packed = triangles[triangle_start + t];
        uint i0 = packed & 255u, i1 = (packed >> 8) & 255u, i2 = (packed >> 16) & 255u;
        float3 p0 = (float3)(px[i0], py[i0], pz[i0]), p1 = (float3)(px[i1], py[i1], pz[i1]),
               p2 = (float3)(px[i2], py[i2], pz[i2]);
        float x, y, z;
        float3 w;
        cln_triangle_terms(p0, p1, p2, &x, &y, &z, &w);
        ux[t] = x;
        uy[t] = y;
        uz[t] = z;
#if CLN_CORNER_WEIGHTED
        weights[3 * t] = w.x;
        weights[3 * t + 1] = w.y;
        weights[3 * t + 2] = w.z;
#endif
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    int2 range = ranges[c];
    if (l < range.y - range.x) {
        int i = range.x + l;
        int end = entry_offsets[i + 1];
        float sx = 0.0f, sy = 0.0f, sz = 0.0f;
        for (int e = entry_offsets[i]; e < end; ++e) {
            uint entry = entries[e];
            uint t = entry >> 2;
#if CLN_CORNER_WEIGHTED
            float w = weights[3 * t + (entry & 3u)];
#else
            float w = 1.0f;
#endif
            cln_add_term(ux[t], uy[t], uz[t], w, &sx, &sy, &sz);
        }
        cln_store_unit(sx, sy, sz, table[table_start + l], normals);
    }
}

/* vertex_normals_listed -- the vertices no cluster takes (a 1-ring past a
 * cluster's limits), with the same terms in the same order.
 * One work-item per listed vertex (global size may exceed n_listed).
 * inputs   positions       (V * 3) float, caller order, packed
 *          listed          (n_listed,) int, caller ids
 *          listed_offsets  (n_listed + 1,) int, row starts into the corners
 *          listed_faces    (n_corners * 3) int, the face of each corner, caller ids
 *          listed_corners  (n_corners,) uchar, which corner of it the vertex is
 * outputs  normals         (V * 3) float, caller order: the listed vertices
 */
__kernel void vertex_normals_listed(__global const float *positions, __global const int *listed,
                                    __global const int *listed_offsets, __global const int *listed_faces,
                                    __global const uchar *listed_corners,
                                    // outputs
                                    __global float *normals, const int n_listed)
{
    int i = get_global_id(0);
    if (i >= n_listed)
        return;
    float sx = 0.0f, sy = 0.0f, sz = 0.0f;
    int end = listed_offsets[i + 1];
    for (int e = listed_offsets[i]; e < end; ++e) {
        int f0 = listed_faces[3 * e], f1 = listed_faces[3 * e + 1], f2 = listed_faces[3 * e + 2];
        float3 p0 = vload3(f0, positions), p1 = vload3(f1, positions), p2 = vload3(f2, positions);
        float ux, uy, uz;
        float3 w;
        cln_triangle_terms(p0, p1, p2, &ux, &uy, &uz, &w);
        uchar k = listed_corners[e];
        cln_add_term(ux, uy, uz, k == 0 ? w.x : (k == 1 ? w.y : w.z), &sx, &sy, &sz);
    }
    cln_store_unit(sx, sy, sz, listed[i], normals);
}

/* The corners of the face of v's e-th corner (its CSR entry e, s = e - the
 * row's start), in the face's own order: the corner k of the entry (from
 * csr_corners) is v, and the fused layout's pair (j, k') of slot s (or of its
 * overflow row past CLN_SLOTS = 6) gives the next two.  Reading the pairs
 * instead of the faces by index measured 1.3x faster for the rows kernels. */
#define CLN_ROW_FACE(positions, pv, v, e, begin, spill, n_vertices, k, p0, p1, p2)                       \
    int k = csr_corners[e] % 3;                                                                       \
    float3 p0, p1, p2;                                                                                \
    {                                                                                                 \
        int s_ = (e) - (begin), j_, l_;                                                               \
        if (s_ < 6) {                                                                                 \
            int slot_ = 2 * (s_ * (n_vertices) + (v));                                                \
            j_ = slots[slot_];                                                                        \
            l_ = slots[slot_ + 1];                                                                    \
        } else {                                                                                      \
            int2 pair_ = overflow[(spill) + (e)];                                                     \
            j_ = pair_.x;                                                                             \
            l_ = pair_.y;                                                                             \
        }                                                                                             \
        float3 pj_ = CLN_POSITION(positions, j_), pl_ = CLN_POSITION(positions, l_);                  \
        p0 = k == 0 ? (pv) : (k == 1 ? pl_ : pj_);                                                    \
        p1 = k == 0 ? pj_ : (k == 1 ? (pv) : pl_);                                                    \
        p2 = k == 0 ? pl_ : (k == 1 ? pj_ : (pv));                                                    \
    }

/* vertex_normals_rows -- every vertex from its CSR row, with the terms and
 * the order of the cluster kernels (so the same bits).
 * One work-item per internal vertex v (global size may exceed n_vertices).
 * inputs   positions         internal order, layout per CLN_PACKED_POSITIONS
 *          csr_offsets       (V + 1,) int, csr_corners (3F,) int: f * 3 + k
 *          slots, overflow_offsets, overflow   the fused layout
 *                            (vertex_normals.cl), pairs in CSR order
 * outputs  normals           (V * 3) float, internal order
 */
__kernel void vertex_normals_rows(CLN_POSITIONS positions, __global const int *csr_offsets,
                                  __global const int *csr_corners, __global const int *slots,
                                  __global const int *overflow_offsets, __global const int2 *overflow,
                                  // outputs
                                  __global float *normals, const int n_vertices)
{
    int v = get_global_id(0);
    if (v >= n_vertices)
        return;
    float sx = 0.0f, sy = 0.0f, sz = 0.0f;
    int begin = csr_offsets[v], end = csr_offsets[v + 1];
    int spill = overflow_offsets[v] - 6 - begin; /* overflow[spill + e]: entry e past the slots */
    float3 pv = CLN_POSITION(positions, v);
    for (int e = begin; e < end; ++e) {
        CLN_ROW_FACE(positions, pv, v, e, begin, spill, n_vertices, k, p0, p1, p2);
        float ux, uy, uz;
        float3 w;
        cln_triangle_terms(p0, p1, p2, &ux, &uy, &uz, &w);
        cln_add_term(ux, uy, uz, k == 0 ? w.x : (k == 1 ? w.y : w.z), &sx, &sy, &sz);
    }
    cln_store_unit(sx, sy, sz, v, normals);
}

#ifdef CLN_FAN /* stage 1 of corner normals (corner_normals.cl) on these terms */
#define CLN_ONE_NORMAL 0 /* the kinds of corner_normals.cl */
#define CLN_PER_SLOT 1
#define CLN_LOOP 2
#if CLN_FAN
#define CLN_LINKS_PARAMETER __global const int *slot_links,
#define CLN_LINKS_CONNECTED(v) ((slot_links[v] >> 15) & 1)
#else
#define CLN_LINKS_PARAMETER
#define CLN_LINKS_CONNECTED(v) 1
#endif

/* Whether the term u of a face at v keeps that face's corner on v's smooth
 * normal m (unit): as corner_normals_fused tests it, n . m > h as u . m > 0
 * and (u . m)^2 > h^2 |u|^2 (u = c for area weighting, else c / |c|); a
 * zero term passes for the cone rule (it adds to no cone) but not for the
 * fan rule (a zero-area face may split the fans). */
CLN_INLINE bool cln_keeps_smooth(float ux, float uy, float uz, float mx, float my, float mz, float half_threshold_squared)
{
    float uu = ux * ux + uy * uy + uz * uz;
    float d = ux * mx + uy * my + uz * mz;
    bool near_m = uu >= FLT_MIN && d > 0.0f && d * d > half_threshold_squared * uu;
#if CLN_FAN
    return near_m;
#else
    return near_m || uu < FLT_MIN;
#endif
}

/* corner_normals_clusters -- corner_normals_fused's outputs from the cluster
 * layout, for a Topology without internal reordering (caller ids are
 * internal ids): m = vertex_normals_clusters' normal (the same bits), and
 * the kind of each vertex: CLN_LOOP past 6 corners, CLN_ONE_NORMAL when
 * every face at v keeps it on m (and, fan rule, v's links connect its
 * corners), else CLN_PER_SLOT.  Launched as vertex_normals_clusters.
 * inputs   as vertex_normals_clusters; slot_links (V,) int, fan rule only
 * outputs  kinds (V,) uchar, vertex_normals (V * 3) float, every owned vertex
 */
__kernel void corner_normals_clusters(__global const float *positions, __global const int2 *ranges,
                                      __global const int *table_offsets, __global const int *table,
                                      __global const int *triangle_offsets, __global const uint *triangles,
                                      __global const int *entry_offsets, __global const ushort *entries,
                                      CLN_LINKS_PARAMETER
                                      // outputs
                                      __global uchar *kinds, __global float *vertex_normals,
                                      const float half_threshold_squared)
{
    __local float px[CLN_TABLE], py[CLN_TABLE], pz[CLN_TABLE];
    __local float ux[CLN_TRIANGLES], uy[CLN_TRIANGLES], uz[CLN_TRIANGLES];
#if CLN_CORNER_WEIGHTED
    __local float weights[3 * CLN_TRIANGLES];
#endif
    int c = get_group_id(0), l = get_local_id(0), group = get_local_size(0);
    int table_start = table_offsets[c], n_table = table_offsets[c + 1] - table_start;
    for (int i = l; i < n_table; i += group) {
        int g = table[table_start + i];
        px[i] = positions[3 * g];
        py[i] = positions[3 * g + 1];
        pz[i] = positions[3 * g + 2];
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    int triangle_start = triangle_offsets[c], n_triangles = triangle_offsets[c + 1] - triangle_start;
    for (int t = l; t < n_triangles; t += group) {
        uint packed = triangles[triangle_start + t];
        uint i0 = packed & 255u, i1 = (packed >> 8) & 255u, i2 = (packed >> 16) & 255u;
        float x, y, z;
        float3 w;
        cln_triangle_terms((float3)(px[i0], py[i0], pz[i0]), (float3)(px[i1], py[i1], pz[i1]),
                           (float3)(px[i2], py[i2], pz[i2]), &x, &y, &z, &w);
        ux[t] = x;
        uy[t] = y;
        uz[t] = z;
#if CLN_CORNER_WEIGHTED
        weights[3 * t] = w.x;
        weights[3 * t + 1] = w.y;
        weights[3 * t + 2] = w.z;
#endif
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    int2 range = ranges[c];
    if (l < range.y - range.x) {
        int i = range.x + l;
        int begin = entry_offsets[i], end = entry_offsets[i + 1];
        float mx = 0.0f, my = 0.0f, mz = 0.0f;
        for (int e = begin; e < end; ++e) {
            uint entry = entries[e];
            uint t = entry >> 2;
#if CLN_CORNER_WEIGHTED
            float w = weights[3 * t + (entry & 3u)];
#else
            float w = 1.0f;
#endif
            cln_add_term(ux[t], uy[t], uz[t], w, &mx, &my, &mz);
        }
        cln_normalize(&mx, &my, &mz);
        bool one = true;
        for (int e = begin; e < end; ++e) {
            uint t = entries[e] >> 2;
            one = one && cln_keeps_smooth(ux[t], uy[t], uz[t], mx, my, mz, half_threshold_squared);
        }
        int v = table[table_start + l];
        kinds[v] = end - begin > 6 ? CLN_LOOP : (one && CLN_LINKS_CONNECTED(v)) ? CLN_ONE_NORMAL : CLN_PER_SLOT;
        vertex_normals[3 * v] = mx;
        vertex_normals[3 * v + 1] = my;
        vertex_normals[3 * v + 2] = mz;
    }
}

/* corner_normals_rows -- the same outputs from the CSR alone (a Topology's
 * first corner call, before the layout is worth building: the same bits).
 * One work-item per vertex v (global size may exceed n_vertices).
 * inputs   positions (V * 3) float, packed; csr_offsets, csr_corners, slots,
 *          overflow_offsets, overflow as vertex_normals_rows; slot_links
 *          (V,) int, fan rule only
 * outputs  kinds (V,) uchar, vertex_normals (V * 3) float
 */
__kernel void corner_normals_rows(__global const float *positions, __global const int *csr_offsets,
                                  __global const int *csr_corners, __global const int *slots,
                                  __global const int *overflow_offsets, __global const int2 *overflow,
                                  CLN_LINKS_PARAMETER
                                  // outputs
                                  __global uchar *kinds, __global float *vertex_normals,
                                  const float half_threshold_squared, const int n_vertices)
{
    int v = get_global_id(0);
    if (v >= n_vertices)
        return;
    int begin = csr_offsets[v], end = csr_offsets[v + 1];
    int spill = overflow_offsets[v] - 6 - begin;
    float3 pv = vload3(v, positions);
    float mx = 0.0f, my = 0.0f, mz = 0.0f;
    for (int e = begin; e < end; ++e) {
        CLN_ROW_FACE(positions, pv, v, e, begin, spill, n_vertices, k, p0, p1, p2);
        float ux, uy, uz;
        float3 w;
        cln_triangle_terms(p0, p1, p2, &ux, &uy, &uz, &w);
        cln_add_term(ux, uy, uz, k == 0 ? w.x : (k == 1 ? w.y : w.z), &mx, &my, &mz);
    }
    cln_normalize(&mx, &my, &mz);
    bool one = true;
    for (int e = begin; e < end; ++e) {
        CLN_ROW_FACE(positions, pv, v, e, begin, spill, n_vertices, k, p0, p1, p2);
        float ux, uy, uz;
        float3 w;
        cln_triangle_terms(p0, p1, p2, &ux, &uy, &uz, &w);
        one = one && cln_keeps_smooth(ux, uy, uz, mx, my, mz, half_threshold_squared);
    }
    kinds[v] = end - begin > 6 ? CLN_LOOP : (one && CLN_LINKS_CONNECTED(v)) ? CLN_ONE_NORMAL : CLN_PER_SLOT;
    vertex_normals[3 * v] = mx;
    vertex_normals[3 * v + 1] = my;
    vertex_normals[3 * v + 2] = mz;
}

/* corner_kinds_listed -- CLN_LOOP for the vertices no cluster takes (every
 * one has more than 6 corners: a 1-ring of at most 6 faces always fits).
 * One work-item per listed vertex (global size may exceed n_listed). */
__kernel void corner_kinds_listed(__global const int *listed, __global uchar *kinds, const int n_listed)
{
    int i = get_global_id(0);
    if (i < n_listed)
        kinds[listed[i]] = CLN_LOOP;
}
#endif /* CLN_FAN */
