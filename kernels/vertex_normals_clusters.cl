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
 * layout of vertex_normals_rows' positions; CLN_LANES, the cluster kernels'
 * form: 1 (GPUs) one triangle and one vertex per work-item at a time, 8
 * (CPUs) eight of each in float8, the table gathered by one work-item,
 * which prefetches the positions of the cluster two ahead, and the vertex
 * normals written by caller id with streaming stores (CLN_STORE_ONCE);
 * optionally CLN_PORTABLE, the CPU form's code: 0 (the default with clang)
 * with clang's vector shuffles and, on x86, its streaming stores and one
 * instruction of inline assembly (cln_any8); 1 (the default elsewhere)
 * plain OpenCL C.  The same bits either way.
 * A CPU device runs a work-group's work-items one after another, so its
 * SIMD lanes and its memory parallelism come from within a work-item: at
 * 2.22M vertices on PoCL 3.0 the float8 triangle terms took ~17% off the
 * kernel, the prefetch ~15% more, the float8 vertex sums ~7%, the
 * streaming stores ~4% (~13% with the vertices shuffled), the terms as
 * float4s in local memory ~8% and the points as float4s read by corner ids
 * unpacked in scalar registers ~10%, the gather and the prefetch in one
 * work-item's loop ~7% (~5% shuffled; docs/performance.md).  Both forms
 * give the same bits.
 *
 * A vertex with no contributing face gets (0, 0, 0); every other vertex a
 * unit vector.
 */
#ifndef CLN_WEIGHTING
#error "define CLN_WEIGHTING (0 uniform, 1 area, 2 angle, 3 max)"
#endif
#ifndef CLN_TABLE
#error "define CLN_TABLE (the most table entries of a cluster, <= 1024)"
#endif
#if CLN_TABLE > 1024
#error "CLN_TABLE must be <= 1024 (10-bit local ids)"
#endif
#ifndef CLN_TRIANGLES
#error "define CLN_TRIANGLES (the most triangles of a cluster)"
#endif
#ifndef CLN_PORTABLE
#ifdef __clang__
#define CLN_PORTABLE 0
#else
#define CLN_PORTABLE 1
#endif
#endif
#define CLN_X86 (!CLN_PORTABLE && CLN_CLANG_X86) /* clang on x86, its builtins allowed */

/* vertex_normals_clusters' output rows, written once and read only after
 * the kernel: in the CPU form (clang, x86) streaming stores, so that a core
 * need not first read the cache line it overwrites; elsewhere plain stores.
 * Streaming stores are weakly ordered, so the kernel ends with
 * CLN_END_STORES(), reached by every work-item (it holds a barrier): once
 * the group's stores are done, one sfence makes them visible before the
 * kernel completes.  (Corner normals' stage 1, whose rows the scatter
 * reads next, measured slower with them; the scatter uses its own,
 * corner_normals.cl.)  A float is stored as its bits, a uint:
 * x86 has a streaming store of a 32-bit integer (movnti, SSE2) on every
 * CPU, but of a scalar float only with AMD's SSE4a (movntss), and LLVM 14
 * emits a plain store for a float where that is missing (an Intel Xeon:
 * 2.22M vertices 3.7 ms faster with the uint; docs/performance.md).  The
 * kernel's `streaming` argument turns them on: on a small mesh, whose rows
 * stay in cache, plain stores were faster (clusters.STREAMING_MIN_VERTICES). */
#if CLN_LANES == 8 && CLN_X86
#define CLN_STORE_ONCE(value, pointer) __builtin_nontemporal_store(as_uint(value), (__global uint *)(pointer))
#define CLN_END_STORES()                                                                                               \
    do {                                                                                                               \
        barrier(CLK_GLOBAL_MEM_FENCE);                                                                                 \
        if (get_local_id(0) == 0)                                                                                      \
            __builtin_ia32_sfence();                                                                                   \
    } while (0)
#else
#define CLN_STORE_ONCE(value, pointer) (*(pointer) = (value))
#define CLN_END_STORES() ((void)0)
#endif

#ifndef CLN_PACKED_POSITIONS
#error "define CLN_PACKED_POSITIONS (1: packed float xyz, 0: float4)"
#endif
#if !defined(CLN_LANES) || (CLN_LANES != 1 && CLN_LANES != 8)
#error "define CLN_LANES (1: one triangle and vertex per work-item at a time, 8: eight, CPUs)"
#endif
#if CLN_TRIANGLES % 8 != 0
#error "CLN_TRIANGLES must be a multiple of 8 (the float8 terms are stored 8 at a time)"
#endif

#define CLN_CORNER_WEIGHTED (CLN_WEIGHTING == CLN_ANGLE || CLN_WEIGHTING == CLN_MAX)

/* Corner normals' stage 1 (CLN_FAN defined) also takes the lengths of each
 * vertex's terms, their sum and the least (cln_lengths_keep_smooth): each
 * triangle's |u| (cln_term_length) beside u in local memory. */
#ifdef CLN_FAN
#define CLN_TERM_LENGTHS 1
#else
#define CLN_TERM_LENGTHS 0
#endif

/* Below, float3 comparisons by operator, |x| by mask and dot products by
 * cln_dot3: PoCL 3.0 calls isgreater, isless, fabs and dot on vectors out
 * of line in these (scalar) kernels, spilling around each call (with them,
 * the angle weighting took 2x as long). */
/* c = a x b, and on a sliver (sin of the angle between a and b below 0.1)
 * the same from the face's two shortest edges (cln_stable_cross: exact to
 * float32 precision where the plain product loses ~eps / sin of direction).
 * The test costs ~10% of the cluster kernel on PoCL 3.0; the stable product
 * for every face, ~25% (its selects compile to branches in scalar code). */
CLN_INLINE void cln_guarded_cross(float3 a, float3 b, float *cx, float *cy, float *cz)
{
    cln_cross(a.x, a.y, a.z, b.x, b.y, b.z, cx, cy, cz);
    if (*cx * *cx + *cy * *cy + *cz * *cz < 0.01f * cln_dot3(a, a) * cln_dot3(b, b))
        cln_stable_cross(a.x, a.y, a.z, b.x, b.y, b.z, cx, cy, cz);
}

#if CLN_WEIGHTING == CLN_ANGLE
/* cln_atan2_nonneg on three lanes at once, with lane selects
 * (cln_select3): these kernels run scalar code, where the scalar form's
 * selects became branches (1.4x slower over a whole cluster kernel,
 * measured).  Its reduced argument is rounded differently from the scalar
 * form's (every kernel of this file uses this one, so they agree). */
CLN_INLINE float3 cln_atan2_nonneg3(float3 y, float3 x)
{
    float3 ax = as_float3(as_int3(x) & 0x7FFFFFFF); /* |x| */
    int3 steep = y > ax;
    float3 hi = cln_select3(ax, y, steep), lo = cln_select3(y, ax, steep);
    float3 t = cln_select3((float3)(0.0f), lo / hi, hi > 0.0f); /* in [0, 1] */
    int3 above_pi8 = t > 0.41421356f;
    /* (t - 1) / (t + 1) from lo and hi: a division beside t's, not after it
     * (the two in a row were the kernel's longest stall) */
    float3 u = cln_select3(t, (lo - hi) / (lo + hi), above_pi8);
    float3 z = u * u;
    float3 r = (((8.05374449538e-2f * z - 1.38776856032e-1f) * z + 1.99777106478e-1f) * z - 3.33329491539e-1f) * z * u
               + u;
    r += cln_select3((float3)(0.0f), (float3)(0.78539816f), above_pi8);
    r = cln_select3(r, 1.57079633f - r, steep);
    return cln_select3(r, 3.14159265f - r, x < 0.0f);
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
    float3 dots = -(float3)(cln_dot3(e01, e20), cln_dot3(e12, e01), cln_dot3(e20, e12));
    *w = inv_len_c > 0.0f ? cln_atan2_nonneg3((float3)(cc * inv_len_c), dots) : (float3)(0.0f);
#elif CLN_WEIGHTING == CLN_MAX
    *w = inv_len_c > 0.0f ? cln_face_corner_weights(p0, p1, p2, cc * inv_len_c) : (float3)(0.0f);
#else
    *w = (float3)(1.0f);
#endif
#endif
}

/* |u| of a triangle's term as every kernel takes it: sqrt(u . u) for area
 * weighting, else 1, or 0 for a zero-area face (u = c / |c| or 0). */
CLN_INLINE float cln_term_length(float ux, float uy, float uz)
{
#if CLN_WEIGHTING == CLN_AREA
    return CLN_SQRT(ux * ux + uy * uy + uz * uz);
#else
    return ux != 0.0f || uy != 0.0f || uz != 0.0f ? 1.0f : 0.0f;
#endif
}

/* s += w u, one corner's term (cln_cluster_sum adds its float4 terms with
 * the same expression, lane by lane) */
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

/* The length of a corner's term w u (u's length `length`, cln_term_length)
 * added to *total as cln_add_term adds the term (the fourth lane of
 * cln_cluster_sum's sums), and *least the smaller of it and w length. */
CLN_INLINE void cln_add_length(float length, float w, float *total, float *least)
{
#if CLN_CORNER_WEIGHTED
    *total += w * length;
    length = w * length;
#else
    *total += length;
#endif
    *least = length < *least ? length : *least;
}

#if CLN_LANES == 8
/* The float8 forms, lane for lane the scalar operations above (the same
 * expressions, so the same contractions and the same bits).  Each lane's
 * fma and sqrt are the scalar builtins, which LLVM joins into one vector
 * instruction: PoCL 3.0 calls its vector fma and sqrt out of line, and
 * any() too. */
CLN_INLINE float8 cln_fma8(float8 a, float8 b, float8 c)
{
    return (float8)(CLN_FMA(a.s0, b.s0, c.s0), CLN_FMA(a.s1, b.s1, c.s1), CLN_FMA(a.s2, b.s2, c.s2),
                    CLN_FMA(a.s3, b.s3, c.s3), CLN_FMA(a.s4, b.s4, c.s4), CLN_FMA(a.s5, b.s5, c.s5),
                    CLN_FMA(a.s6, b.s6, c.s6), CLN_FMA(a.s7, b.s7, c.s7));
}

CLN_INLINE float8 cln_sqrt8(float8 a)
{
    return (float8)(CLN_SQRT(a.s0), CLN_SQRT(a.s1), CLN_SQRT(a.s2), CLN_SQRT(a.s3), CLN_SQRT(a.s4), CLN_SQRT(a.s5),
                    CLN_SQRT(a.s6), CLN_SQRT(a.s7));
}

/* A private array's 8 floats as a float8 and back: PoCL 3.0 calls vload8
 * and vstore8 on private memory out of line. */
CLN_INLINE float8 cln_pack8(const float *a)
{
    return (float8)(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]);
}

CLN_INLINE void cln_unpack8(float8 v, float *a)
{
    a[0] = v.s0, a[1] = v.s1, a[2] = v.s2, a[3] = v.s3, a[4] = v.s4, a[5] = v.s5, a[6] = v.s6, a[7] = v.s7;
}

/* vstore8 to global memory, lane by lane (joined into one vector store):
 * PoCL 3.0 calls vstore8 out of line. */
CLN_INLINE void cln_store8_global(float8 v, __global float *p)
{
    p[0] = v.s0, p[1] = v.s1, p[2] = v.s2, p[3] = v.s3, p[4] = v.s4, p[5] = v.s5, p[6] = v.s6, p[7] = v.s7;
}

/* Eight float4 rows and four float8 columns, one into the other (pure
 * data movement, so the same bits either way).  Unless CLN_PORTABLE, as
 * clang's shuffles: two unpacks and a 128-bit permute per result pair,
 * which LLVM does not find from the lane-by-lane form (that one inserted
 * and extracted every lane: ~2% of the area kernel at 2.22M and ~5% of the
 * angle kernel, measured on PoCL 3.0); else lane by lane. */
#if !CLN_PORTABLE
#define CLN_SHUFFLE __builtin_shufflevector
/* rows[k] = (x.sk, y.sk, z.sk, w.sk) for k < 8; rows 32-byte aligned */
CLN_INLINE void cln_columns_to_rows8(float8 x, float8 y, float8 z, float8 w, __local float4 *rows)
{
    float8 xy_low = CLN_SHUFFLE(x, y, 0, 8, 1, 9, 4, 12, 5, 13), xy_high = CLN_SHUFFLE(x, y, 2, 10, 3, 11, 6, 14, 7, 15);
    float8 zw_low = CLN_SHUFFLE(z, w, 0, 8, 1, 9, 4, 12, 5, 13), zw_high = CLN_SHUFFLE(z, w, 2, 10, 3, 11, 6, 14, 7, 15);
    float8 rows04 = CLN_SHUFFLE(xy_low, zw_low, 0, 1, 8, 9, 4, 5, 12, 13); /* rows 0 and 4 */
    float8 rows15 = CLN_SHUFFLE(xy_low, zw_low, 2, 3, 10, 11, 6, 7, 14, 15);
    float8 rows26 = CLN_SHUFFLE(xy_high, zw_high, 0, 1, 8, 9, 4, 5, 12, 13);
    float8 rows37 = CLN_SHUFFLE(xy_high, zw_high, 2, 3, 10, 11, 6, 7, 14, 15);
    __local float8 *pairs = (__local float8 *)rows;
    pairs[0] = CLN_SHUFFLE(rows04, rows15, 0, 1, 2, 3, 8, 9, 10, 11);
    pairs[1] = CLN_SHUFFLE(rows26, rows37, 0, 1, 2, 3, 8, 9, 10, 11);
    pairs[2] = CLN_SHUFFLE(rows04, rows15, 4, 5, 6, 7, 12, 13, 14, 15);
    pairs[3] = CLN_SHUFFLE(rows26, rows37, 4, 5, 6, 7, 12, 13, 14, 15);
}

/* (x, y, z, w).sk = rows sk, for k < 8 */
CLN_INLINE void cln_rows_to_columns8(float4 s0, float4 s1, float4 s2, float4 s3, float4 s4, float4 s5, float4 s6,
                                     float4 s7, float8 *x, float8 *y, float8 *z, float8 *w)
{
    float8 rows04 = CLN_SHUFFLE(s0, s4, 0, 1, 2, 3, 4, 5, 6, 7), rows15 = CLN_SHUFFLE(s1, s5, 0, 1, 2, 3, 4, 5, 6, 7);
    float8 rows26 = CLN_SHUFFLE(s2, s6, 0, 1, 2, 3, 4, 5, 6, 7), rows37 = CLN_SHUFFLE(s3, s7, 0, 1, 2, 3, 4, 5, 6, 7);
    float8 xy01 = CLN_SHUFFLE(rows04, rows15, 0, 8, 1, 9, 4, 12, 5, 13);
    float8 zw01 = CLN_SHUFFLE(rows04, rows15, 2, 10, 3, 11, 6, 14, 7, 15);
    float8 xy23 = CLN_SHUFFLE(rows26, rows37, 0, 8, 1, 9, 4, 12, 5, 13);
    float8 zw23 = CLN_SHUFFLE(rows26, rows37, 2, 10, 3, 11, 6, 14, 7, 15);
    *x = CLN_SHUFFLE(xy01, xy23, 0, 1, 8, 9, 4, 5, 12, 13);
    *y = CLN_SHUFFLE(xy01, xy23, 2, 3, 10, 11, 6, 7, 14, 15);
    *z = CLN_SHUFFLE(zw01, zw23, 0, 1, 8, 9, 4, 5, 12, 13);
    *w = CLN_SHUFFLE(zw01, zw23, 2, 3, 10, 11, 6, 7, 14, 15);
}

/* rows[3k .. 3k + 3) = (x.sk, y.sk, z.sk) for k < 8: three 32-byte stores,
 * rows 4-byte aligned (each store lane by lane, which LLVM joins) */
CLN_INLINE void cln_columns_to_xyz8(float8 x, float8 y, float8 z, __global float *rows)
{
    float8 xy0 = CLN_SHUFFLE(x, y, 0, 8, -1, 1, 9, -1, 2, 10); /* x0 y0 _ x1 y1 _ x2 y2 */
    float8 xy1 = CLN_SHUFFLE(x, y, -1, 3, 11, -1, 4, 12, -1, 5); /* _ x3 y3 _ x4 y4 _ x5 */
    float8 xy2 = CLN_SHUFFLE(x, y, 13, -1, 6, 14, -1, 7, 15, -1); /* y5 _ x6 y6 _ x7 y7 _ */
    cln_store8_global(CLN_SHUFFLE(xy0, z, 0, 1, 8, 3, 4, 9, 6, 7), rows);
    cln_store8_global(CLN_SHUFFLE(xy1, z, 10, 1, 2, 11, 4, 5, 12, 7), rows + 8);
    cln_store8_global(CLN_SHUFFLE(xy2, z, 0, 13, 2, 3, 14, 5, 6, 15), rows + 16);
}
#undef CLN_SHUFFLE
#else
CLN_INLINE void cln_columns_to_rows8(float8 x, float8 y, float8 z, float8 w, __local float4 *rows)
{
    rows[0] = (float4)(x.s0, y.s0, z.s0, w.s0), rows[1] = (float4)(x.s1, y.s1, z.s1, w.s1);
    rows[2] = (float4)(x.s2, y.s2, z.s2, w.s2), rows[3] = (float4)(x.s3, y.s3, z.s3, w.s3);
    rows[4] = (float4)(x.s4, y.s4, z.s4, w.s4), rows[5] = (float4)(x.s5, y.s5, z.s5, w.s5);
    rows[6] = (float4)(x.s6, y.s6, z.s6, w.s6), rows[7] = (float4)(x.s7, y.s7, z.s7, w.s7);
}

CLN_INLINE void cln_rows_to_columns8(float4 s0, float4 s1, float4 s2, float4 s3, float4 s4, float4 s5, float4 s6,
                                     float4 s7, float8 *x, float8 *y, float8 *z, float8 *w)
{
    *x = (float8)(s0.x, s1.x, s2.x, s3.x, s4.x, s5.x, s6.x, s7.x);
    *y = (float8)(s0.y, s1.y, s2.y, s3.y, s4.y, s5.y, s6.y, s7.y);
    *z = (float8)(s0.z, s1.z, s2.z, s3.z, s4.z, s5.z, s6.z, s7.z);
    *w = (float8)(s0.w, s1.w, s2.w, s3.w, s4.w, s5.w, s6.w, s7.w);
}

CLN_INLINE void cln_columns_to_xyz8(float8 x, float8 y, float8 z, __global float *rows)
{
    float a[3][8];
    cln_unpack8(x, a[0]), cln_unpack8(y, a[1]), cln_unpack8(z, a[2]);
    for (int k = 0; k < 8; ++k)
        rows[3 * k] = a[0][k], rows[3 * k + 1] = a[1][k], rows[3 * k + 2] = a[2][k];
}
#endif

/* Eight consecutive values from global memory, built from scalar loads,
 * which LLVM joins into one vector load: PoCL 3.0 calls vload8 on global
 * memory out of line too (and spills the float8s live around the call;
 * ~1% of the vertex kernel). */
CLN_INLINE uint8 cln_load8_uint(__global const uint *p)
{
    return (uint8)(p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]);
}

/* vstore8 to local memory, lane by lane (joined into one vector store):
 * PoCL 3.0 calls vstore8 out of line there as well. */
CLN_INLINE void cln_store8_local(float8 v, __local float *p)
{
    p[0] = v.s0, p[1] = v.s1, p[2] = v.s2, p[3] = v.s3, p[4] = v.s4, p[5] = v.s5, p[6] = v.s6, p[7] = v.s7;
}

/* Whether any lane of a (a comparison's result: -1 or 0) is set.  With
 * clang on x86 with AVX, one vmovmskps (inline assembly: PoCL 3.0's clang
 * does not offer OpenCL C the AVX builtins, and LLVM made seven
 * instructions of the OR of the four 64-bit halves; ~2% of the area
 * kernel at 2.22M); elsewhere that OR. */
CLN_INLINE bool cln_any8(int8 a)
{
#if CLN_X86 && defined(__AVX__)
    int lanes;
    __asm__("vmovmskps %1, %0" : "=r"(lanes) : "x"(as_float8(a)));
    return lanes != 0;
#else
    ulong4 bits = as_ulong4(a);
    return (bits.s0 | bits.s1 | bits.s2 | bits.s3) != 0;
#endif
}

/* cln_diff_of_products, 8 lanes */
CLN_INLINE float8 cln_diff_of_products8(float8 a, float8 b, float8 c, float8 d)
{
    float8 w = c * d;
    float8 error = cln_fma8(c, d, -w);
    return cln_fma8(a, b, -w) - error;
}

/* cln_cross, 8 lanes */
CLN_INLINE void cln_cross8(float8 ux, float8 uy, float8 uz, float8 vx, float8 vy, float8 vz, float8 *cx, float8 *cy,
                           float8 *cz)
{
    *cx = cln_diff_of_products8(uy, vz, uz, vy);
    *cy = cln_diff_of_products8(uz, vx, ux, vz);
    *cz = cln_diff_of_products8(ux, vy, uy, vx);
}

/* cln_guarded_cross of a = (ax, ay, az) and b, 8 lanes: the plain product,
 * and where a lane is a sliver (rare) cln_stable_cross's, lane by lane the
 * scalar forms' expressions (so the same test and the same bits).  In
 * vectors, not through the scalar form lane by lane: that one's private
 * arrays made LLVM pass every eight's product through memory, sliver or
 * not (~2.5% of the vertex kernel at 2.22M, measured on PoCL 3.0). */
CLN_INLINE void cln_guarded_cross8(float8 ax, float8 ay, float8 az, float8 bx, float8 by, float8 bz, float8 *cx,
                                   float8 *cy, float8 *cz)
{
    cln_cross8(ax, ay, az, bx, by, bz, cx, cy, cz);
    float8 aa = ax * ax + ay * ay + az * az, bb = bx * bx + by * by + bz * bz;
    int8 sliver = *cx * *cx + *cy * *cy + *cz * *cz < 0.01f * aa * bb;
    if (cln_any8(sliver)) { /* cln_stable_cross */
        float8 ex = bx - ax, ey = by - ay, ez = bz - az;
        float8 ee = ex * ex + ey * ey + ez * ez;
        int8 a_longest = (aa >= bb) & (aa >= ee); /* use b x e */
        int8 b_longest = ~a_longest & (bb >= ee); /* use a x e */
        int8 use_e = a_longest | b_longest;     /* else e is longest: a x b */
        float8 ux = a_longest ? bx : ax, uy = a_longest ? by : ay, uz = a_longest ? bz : az;
        float8 vx = use_e ? ex : bx, vy = use_e ? ey : by, vz = use_e ? ez : bz;
        float8 sx, sy, sz;
        cln_cross8(ux, uy, uz, vx, vy, vz, &sx, &sy, &sz);
        *cx = sliver ? sx : *cx;
        *cy = sliver ? sy : *cy;
        *cz = sliver ? sz : *cz;
    }
}

/* cln_normalize, 8 lanes.  The rescaling only where a lane needs it: for
 * the others it multiplies by 1 and recomputes the same d, so the same
 * bits (~2.5% off the area and angle kernels at 2.22M, paired rounds). */
CLN_INLINE void cln_normalize8(float8 *sx, float8 *sy, float8 *sz)
{
    float8 x = *sx, y = *sy, z = *sz;
    float8 d = x * x + y * y + z * z;
    if (cln_any8((d < 1e-30f) | (d > 1e30f))) {
        float8 f = d < 1e-30f ? (float8)(0x1p100f) : (d > 1e30f ? (float8)(0x1p-100f) : (float8)(1.0f));
        x *= f;
        y *= f;
        z *= f;
        d = x * x + y * y + z * z;
    }
    float8 r = d > 0.0f ? 1.0f / cln_sqrt8(d) : (float8)(0.0f);
    int8 finite = d <= FLT_MAX;
    *sx = finite ? x * r : (float8)(0.0f);
    *sy = finite ? y * r : (float8)(0.0f);
    *sz = finite ? z * r : (float8)(0.0f);
}

#if CLN_WEIGHTING == CLN_ANGLE
/* cln_atan2_nonneg3, 8 lanes (the same operations, so the same bits) */
CLN_INLINE float8 cln_atan2_nonneg8(float8 y, float8 x)
{
    float8 ax = as_float8(as_int8(x) & 0x7FFFFFFF); /* |x| */
    int8 steep = y > ax;
    float8 hi = steep ? y : ax, lo = steep ? ax : y;
    float8 t = hi > 0.0f ? lo / hi : (float8)(0.0f);
    int8 above_pi8 = t > 0.41421356f;
    float8 u = above_pi8 ? (lo - hi) / (lo + hi) : t;
    float8 z = u * u;
    float8 r = (((8.05374449538e-2f * z - 1.38776856032e-1f) * z + 1.99777106478e-1f) * z - 3.33329491539e-1f) * z * u
               + u;
    r += above_pi8 ? (float8)(0.78539816f) : (float8)(0.0f);
    r = steep ? 1.57079633f - r : r;
    return x < 0.0f ? 3.14159265f - r : r;
}
#endif

/* The terms of triangles [t8, t8 + 8) of a cluster's n_triangles (those
 * past it get garbage, never read): cln_triangle_terms, 8 lanes, each
 * triangle's (u, |u|) into terms (|u| = cln_term_length with
 * CLN_TERM_LENGTHS, else 0) and (angle, max) the corner weights into
 * weights. */
CLN_INLINE void cln_triangle_terms8(int t8, int n_triangles, __global const uint *triangles,
                                    __local const float4 *points, __local float4 *terms, __local float *weights)
{
    /* Each triangle's corner ids unpacked in scalar registers and each
     * corner's point read as one float4, then transposed to columns: taken
     * from a uint8, the 24 ids left the vector registers one by one
     * (vpextrd) and each of the 72 floats took a vinsertps (~10% of the
     * area kernel at 2.22M on PoCL 3.0).  Not unrolled, the loop kept the
     * ids in memory and the kernel ran ~20% slower. */
    uint packed[8];
#pragma unroll
    for (int j = 0; j < 8; ++j)
        packed[j] = t8 + j < n_triangles ? triangles[t8 + j] : 0u; /* local id 0 past the end */
#define CLN_CORNER(j, k) points[(packed[j] >> (10 * (k))) & 1023u]
#define CLN_GATHER8(k, x, y, z)                                                                                        \
    cln_rows_to_columns8(CLN_CORNER(0, k), CLN_CORNER(1, k), CLN_CORNER(2, k), CLN_CORNER(3, k), CLN_CORNER(4, k),     \
                         CLN_CORNER(5, k), CLN_CORNER(6, k), CLN_CORNER(7, k), x, y, z, &unused)
    float8 x0, y0, z0, x1, y1, z1, x2, y2, z2, unused;
    CLN_GATHER8(0, &x0, &y0, &z0);
    CLN_GATHER8(1, &x1, &y1, &z1);
    CLN_GATHER8(2, &x2, &y2, &z2);
#undef CLN_GATHER8
#undef CLN_CORNER
    float8 ax = x1 - x0, ay = y1 - y0, az = z1 - z0; /* p1 - p0 */
    float8 bx = x2 - x0, by = y2 - y0, bz = z2 - z0; /* p2 - p0 */
    float8 cx, cy, cz;
    cln_guarded_cross8(ax, ay, az, bx, by, bz, &cx, &cy, &cz);
#if CLN_WEIGHTING != CLN_AREA
    float8 cc = cx * cx + cy * cy + cz * cz;
    float8 inv_len_c = cc >= FLT_MIN ? 1.0f / cln_sqrt8(cc) : (float8)(0.0f);
    cx *= inv_len_c;
    cy *= inv_len_c;
    cz *= inv_len_c;
#endif
#if CLN_CORNER_WEIGHTED
    float8 len_c = cc * inv_len_c;
    /* corner k's edges: e01 = a, e12, e20 (each from the points, as the
     * scalar form takes them) */
    float8 e12x = x2 - x1, e12y = y2 - y1, e12z = z2 - z1, e20x = x0 - x2, e20y = y0 - y2, e20z = z0 - z2;
    float8 w0, w1, w2;
#if CLN_WEIGHTING == CLN_ANGLE
    w0 = cln_atan2_nonneg8(len_c, -(ax * e20x + ay * e20y + az * e20z));
    w1 = cln_atan2_nonneg8(len_c, -(e12x * ax + e12y * ay + e12z * az));
    w2 = cln_atan2_nonneg8(len_c, -(e20x * e12x + e20y * e12y + e20z * e12z));
#else /* CLN_MAX: cln_face_corner_weights */
    float8 l01 = cln_sqrt8(ax * ax + ay * ay + az * az), l12 = cln_sqrt8(e12x * e12x + e12y * e12y + e12z * e12z),
           l20 = cln_sqrt8(e20x * e20x + e20y * e20y + e20z * e20z);
    float8 ab0 = l01 * l20, ab1 = l12 * l01, ab2 = l20 * l12;
    w0 = ab0 > 1e-30f ? (len_c / ab0) / ab0 : (float8)(0.0f);
    w1 = ab1 > 1e-30f ? (len_c / ab1) / ab1 : (float8)(0.0f);
    w2 = ab2 > 1e-30f ? (len_c / ab2) / ab2 : (float8)(0.0f);
#endif
    int8 counts = inv_len_c > 0.0f; /* a zero-area face's corners weigh 0 */
    cln_store8_local(counts ? w0 : (float8)(0.0f), weights + t8);
    cln_store8_local(counts ? w1 : (float8)(0.0f), weights + CLN_TRIANGLES + t8);
    cln_store8_local(counts ? w2 : (float8)(0.0f), weights + 2 * CLN_TRIANGLES + t8);
#endif
#if !CLN_TERM_LENGTHS
    float8 length = (float8)(0.0f);
#elif CLN_WEIGHTING == CLN_AREA /* cln_term_length, 8 lanes */
    float8 length = cln_sqrt8(cx * cx + cy * cy + cz * cz);
#else
    float8 length = inv_len_c > 0.0f ? (float8)(1.0f) : (float8)(0.0f);
#endif
    /* as float4s, so that a sum reads a term with one load (~8% off the
     * vertex kernel against three float arrays) */
    cln_columns_to_rows8(cx, cy, cz, length, terms + t8);
}

#endif /* CLN_LANES == 8 */

/* The local arrays of a cluster's work-group: its table's points (w 0), each
 * triangle's term u with its length (terms[t] = (u, |u|), the length 0
 * without CLN_TERM_LENGTHS) and (angle, max) its three corner weights,
 * corner k's at weights[k * CLN_TRIANGLES + t]. */
#define CLN_CLUSTER_LOCALS                                                               \
    __local float4 points[CLN_TABLE];                                                    \
    __local float4 terms[CLN_TRIANGLES] __attribute__((aligned(32))); /* float8 pairs */ \
    __local float weights[CLN_CORNER_WEIGHTED ? 3 * CLN_TRIANGLES : 1]

/* The table's points (n_table entries from table_start) into local memory.
 * The CPU form (CLN_LANES 8) in one loop of work-item 0, which also
 * prefetches the positions of the cluster two ahead (two measured as fast
 * as four, and faster than one), entry i beside entry i: against a loop
 * per work-item, each of some 8 entries, and a second such loop for the
 * prefetch, ~7% off the vertex kernel in file order at 2.22M and ~5%
 * shuffled.  (The output rows are not prefetched: with the streaming
 * stores, prefetching them for writing measured ~15% slower.)  The GPU
 * form: each work-item its share. */
CLN_INLINE void cln_gather_points(int table_start, int n_table, __global const float *positions,
                                  __global const int *table_offsets, __global const int *table,
                                  __local float4 *points)
{
    int l = get_local_id(0);
#define CLN_GATHER_POINT(i)                                                                                            \
    do {                                                                                                               \
        int g = table[table_start + (i)];                                                                              \
        points[i] = (float4)(positions[3 * g], positions[3 * g + 1], positions[3 * g + 2], 0.0f);                      \
    } while (0)
#if CLN_LANES == 8
    if (l == 0) {
        int ahead = cln_min((int)get_group_id(0) + 2, (int)get_num_groups(0) - 1);
        int ahead_start = table_offsets[ahead], n_ahead = table_offsets[ahead + 1] - ahead_start;
        for (int i = 0; i < n_table; ++i) {
            if (i < n_ahead)
                __builtin_prefetch(positions + 3 * table[ahead_start + i]);
            CLN_GATHER_POINT(i);
        }
        for (int i = n_table; i < n_ahead; ++i)
            __builtin_prefetch(positions + 3 * table[ahead_start + i]);
    }
#else
    for (int i = l; i < n_table; i += get_local_size(0))
        CLN_GATHER_POINT(i);
#endif
#undef CLN_GATHER_POINT
}

/* The first two phases of a cluster's work-group: gather the table's
 * points into local memory (cln_gather_points), then each triangle's terms
 * (once).  Every work-item of the group calls it (it holds the barriers).
 * Returns the cluster's table start. */
CLN_INLINE int cln_cluster_terms(__global const float *positions, __global const int2 *ranges,
                                 __global const int *table_offsets, __global const int *table,
                                 __global const int *triangle_offsets,
                                 __global const uint *triangles, __local float4 *points, __local float4 *terms,
                                 __local float *weights)
{
    int c = get_group_id(0), l = get_local_id(0), group = get_local_size(0);
    int table_start = table_offsets[c], n_table = table_offsets[c + 1] - table_start;
    cln_gather_points(table_start, n_table, positions, table_offsets, table, points);
    barrier(CLK_LOCAL_MEM_FENCE);
    int triangle_start = triangle_offsets[c], n_triangles = triangle_offsets[c + 1] - triangle_start;
#if CLN_LANES == 8
    /* one pass: the local size is >= CLN_TRIANGLES / 8 (a loop here measured
     * ~6% slower over the kernel) */
    if (8 * l < n_triangles)
        cln_triangle_terms8(8 * l, n_triangles, triangles + triangle_start, points, terms, weights);
#else
    for (int t = l; t < n_triangles; t += group) {
        uint packed = triangles[triangle_start + t];
        uint i0 = packed & 1023u, i1 = (packed >> 10) & 1023u, i2 = (packed >> 20) & 1023u;
        float3 p0 = points[i0].xyz, p1 = points[i1].xyz, p2 = points[i2].xyz;
        float x, y, z;
        float3 w;
        cln_triangle_terms(p0, p1, p2, &x, &y, &z, &w);
        terms[t] = (float4)(x, y, z, CLN_TERM_LENGTHS ? cln_term_length(x, y, z) : 0.0f);
#if CLN_CORNER_WEIGHTED
        weights[t] = w.x;
        weights[CLN_TRIANGLES + t] = w.y;
        weights[2 * CLN_TRIANGLES + t] = w.z;
#endif
    }
#endif
    barrier(CLK_LOCAL_MEM_FENCE);
    return table_start;
}

/* One entry's term added to *sum (and its length's minimum into *lowest),
 * as cln_cluster_sum adds each. */
CLN_INLINE void cln_add_entry(uint entry, __local const float4 *terms, __local const float *weights, float4 *sum,
                              float *lowest)
{
    uint t = entry >> 2;
    float4 term = terms[t];
#if CLN_CORNER_WEIGHTED
    float w = weights[(entry & 3u) * CLN_TRIANGLES + t];
    *sum += w * term;
    float length = w * term.w;
#else
    *sum += term;
    float length = term.w;
#endif
    *lowest = length < *lowest ? length : *lowest;
}

/* cln_add_entry for entries [begin, end), in order. */
CLN_INLINE void cln_add_entries(int begin, int end, __global const ushort *entries, __local const float4 *terms,
                                __local const float *weights, float4 *sum, float *lowest)
{
    for (int e = begin; e < end; ++e)
        cln_add_entry(entries[e], terms, weights, sum, lowest);
}

/* The raw sum of an owned vertex's terms, entries [begin, end) in order,
 * in x, y, z, and (CLN_TERM_LENGTHS) the sum of their lengths in w, each
 * lane as cln_add_term and cln_add_length take it; with CLN_TERM_LENGTHS
 * also the least length into *least. */
CLN_INLINE float4 cln_cluster_sum(int begin, int end, __global const ushort *entries, __local const float4 *terms,
                                  __local const float *weights, float *least)
{
    float4 sum = (float4)(0.0f);
    float lowest = FLT_MAX;
    cln_add_entries(begin, end, entries, terms, weights, &sum, &lowest);
    *least = lowest;
    return sum;
}

/* cln_cluster_sum of owned vertex i (sequence index i). */
CLN_INLINE float4 cln_vertex_sum(int i, __global const int *entry_offsets, __global const ushort *entries,
                                 __local const float4 *terms, __local const float *weights, float *least)
{
    return cln_cluster_sum(entry_offsets[i], entry_offsets[i + 1], entries, terms, weights, least);
}

#if CLN_LANES == 8
/* The smooth normals of owned vertices [first, first + count) (count <= 8)
 * into x, y, z[0 .. 8) (lane j: vertex first + j; past count: 0): their
 * eight sums side by side, then one float8 normalization.  The sums are
 * written out lane by lane: as a loop LLVM kept the lanes in memory and
 * they ran ~20% slower.  A full eight steps through the entries its eight
 * rows all have in one loop (~5% off the area kernel at 2.22M; a step
 * past a row's end with a select instead measured slower), and then each
 * row's rest.  With CLN_TERM_LENGTHS also each lane's sum of its
 * terms' lengths, the least and its raw sum's squared length into total,
 * least and squared[0 .. 8). */
CLN_INLINE void cln_eight_normals(int first, int count, __global const int *entry_offsets,
                                  __global const ushort *entries, __local const float4 *terms,
                                  __local const float *weights, float *x, float *y, float *z, float *total,
                                  float *least, float *squared)
{
    float4 s0, s1, s2, s3, s4, s5, s6, s7;
    if (count == 8) {
        /* the entries all eight have, stepped side by side (eight
         * independent chains of adds), then each row's rest on its own;
         * each row's terms still in its order, so the same sums.  With
         * CLN_TERM_LENGTHS (corner normals' stage 1, which keeps eight
         * least lengths beside the sums) four rows at a time, each four
         * through the entries they all have: ~5% off that stage at 2.22M,
         * where eight at a time had gained nothing. */
        __global const int *o = entry_offsets + first;
        int b0 = o[0], b1 = o[1], b2 = o[2], b3 = o[3], b4 = o[4], b5 = o[5], b6 = o[6], b7 = o[7], b8 = o[8];
        int common_low = cln_min(cln_min(b1 - b0, b2 - b1), cln_min(b3 - b2, b4 - b3));
        int common_high = cln_min(cln_min(b5 - b4, b6 - b5), cln_min(b7 - b6, b8 - b7));
        float l0 = FLT_MAX, l1 = FLT_MAX, l2 = FLT_MAX, l3 = FLT_MAX, l4 = FLT_MAX, l5 = FLT_MAX, l6 = FLT_MAX,
              l7 = FLT_MAX;
        s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = (float4)(0.0f);
#define CLN_ADD4(e, i, j, k, m)                                                                                        \
    cln_add_entry(entries[b##i + (e)], terms, weights, &s##i, &l##i);                                                  \
    cln_add_entry(entries[b##j + (e)], terms, weights, &s##j, &l##j);                                                  \
    cln_add_entry(entries[b##k + (e)], terms, weights, &s##k, &l##k);                                                  \
    cln_add_entry(entries[b##m + (e)], terms, weights, &s##m, &l##m)
#if CLN_TERM_LENGTHS
        for (int e = 0; e < common_low; ++e) {
            CLN_ADD4(e, 0, 1, 2, 3);
        }
        for (int e = 0; e < common_high; ++e) {
            CLN_ADD4(e, 4, 5, 6, 7);
        }
#define CLN_COMMON(j) ((j) < 4 ? common_low : common_high)
#else
        int common = cln_min(common_low, common_high);
        for (int e = 0; e < common; ++e) {
            CLN_ADD4(e, 0, 1, 2, 3);
            CLN_ADD4(e, 4, 5, 6, 7);
        }
#define CLN_COMMON(j) common
#endif
#undef CLN_ADD4
#define CLN_ROW_REST(j, begin, end)                                                                                    \
    cln_add_entries((begin) + CLN_COMMON(j), (end), entries, terms, weights, &s##j, &l##j);                            \
    least[j] = l##j
        CLN_ROW_REST(0, b0, b1);
        CLN_ROW_REST(1, b1, b2);
        CLN_ROW_REST(2, b2, b3);
        CLN_ROW_REST(3, b3, b4);
        CLN_ROW_REST(4, b4, b5);
        CLN_ROW_REST(5, b5, b6);
        CLN_ROW_REST(6, b6, b7);
        CLN_ROW_REST(7, b7, b8);
#undef CLN_ROW_REST
#undef CLN_COMMON
    }
    else {
#define CLN_LANE_SUM(j) \
    ((j) < count ? cln_vertex_sum(first + (j), entry_offsets, entries, terms, weights, &least[j]) : (float4)(0.0f))
        s0 = CLN_LANE_SUM(0), s1 = CLN_LANE_SUM(1), s2 = CLN_LANE_SUM(2), s3 = CLN_LANE_SUM(3);
        s4 = CLN_LANE_SUM(4), s5 = CLN_LANE_SUM(5), s6 = CLN_LANE_SUM(6), s7 = CLN_LANE_SUM(7);
#undef CLN_LANE_SUM
    }
    float8 nx, ny, nz, lengths;
    cln_rows_to_columns8(s0, s1, s2, s3, s4, s5, s6, s7, &nx, &ny, &nz, &lengths);
#if CLN_TERM_LENGTHS
    cln_unpack8(nx * nx + ny * ny + nz * nz, squared);
    cln_unpack8(lengths, total);
#endif
    cln_normalize8(&nx, &ny, &nz);
    cln_unpack8(nx, x), cln_unpack8(ny, y), cln_unpack8(nz, z);
}
#endif

/* |x| as its float bits, a non-negative int: ordered as |x| for finite x,
 * +inf above every finite value and a NaN above +inf, so that one max over
 * a set of coordinates tells its largest magnitude and whether all are
 * finite. */
CLN_INLINE int cln_magnitude_bits(float x)
{
    return as_int(x) & 0x7FFFFFFF;
}

CLN_INLINE int cln_point_magnitude(float4 p)
{
    return cln_max(cln_magnitude_bits(p.x), cln_max(cln_magnitude_bits(p.y), cln_magnitude_bits(p.z)));
}

/* magnitudes[group] = the largest cln_point_magnitude of the cluster's
 * n_owned owned vertices (the first table entries), once its positions
 * are in local memory, unless magnitudes is NULL (a caller that checked the
 * range on the host): in the CPU form one work-item's loop (LLVM
 * vectorizes it; ~1% of the vertex kernel), in the GPU form an atomic_max
 * per work-item into *largest, zeroed by work-item 0 before the group's
 * first barrier.  Every work-item calls it (the GPU form holds a barrier). */
CLN_INLINE void cln_store_magnitude(int n_owned, __local const float4 *points, __local int *largest,
                                    __global uint *magnitudes)
{
    int l = get_local_id(0);
    bool wanted = magnitudes != 0;
#if CLN_LANES == 8
    if (wanted && l == 0) {
        /* over the floats of the points, w (0) among them: a loop LLVM
         * vectorizes, where by point it did not */
        __local const float *coordinates = (__local const float *)points;
        int most = 0;
        for (int i = 0; i < 4 * n_owned; ++i)
            most = cln_max(most, cln_magnitude_bits(coordinates[i]));
        magnitudes[get_group_id(0)] = (uint)most;
    }
#else
    if (wanted && l < n_owned)
        atomic_max(largest, cln_point_magnitude(points[l]));
    barrier(CLK_LOCAL_MEM_FENCE); /* reached always: behind an early return (uniform) PoCL 3.0 gave wrong bits */
    if (wanted && l == 0)
        magnitudes[get_group_id(0)] = (uint)*largest;
#endif
}

/* The local int cln_store_magnitude's GPU form gathers into, zeroed: at
 * the top of a cluster kernel (cln_cluster_terms' barriers order it before
 * the atomics). */
#define CLN_MAGNITUDE_LOCAL                                                                                            \
    __local int largest;                                                                                               \
    if (CLN_LANES == 1 && get_local_id(0) == 0)                                                                        \
    largest = 0

/* vertex_normals_clusters -- one work-group per cluster, one work-item per
 * owned vertex, or per 8 of them and per 8 triangles with CLN_LANES 8
 * (local size: CLN_LANES 1, >= the largest cluster's owned count, the
 * group size the layout was cut to; CLN_LANES 8, >= CLN_TRIANGLES / 8 and
 * >= an eighth of that count: clusters._group_shape).
 * inputs   positions         (V * 3) float, caller order, packed (or in
 *                            sequence order, with in_sequence)
 *          ranges            (n_clusters,) int2, [start, end) of the owned
 *                            vertices in the sequence
 *          table_offsets     (n_clusters + 1,) int
 *          table             caller vertex ids (or, with in_sequence, their
 *                            sequence indices: clusters.sequence_table): a
 *                            cluster's owned vertices, then its halo
 *                            (<= CLN_TABLE per cluster)
 *          triangle_offsets  (n_clusters + 1,) int (<= CLN_TRIANGLES each)
 *          triangles         (uint) three 10-bit local corner ids, and 8
 *                            more past the last cluster's (CLN_LANES 8
 *                            reads up to 7 past a cluster's end)
 *          entry_offsets     (V + 1,) int, by sequence index
 *          entries           (ushort) t << 2 | k per corner of each owned vertex
 *          in_sequence       0: normals by caller id; else by sequence index
 *                            (restore_order then brings them to caller order:
 *                            clusters.in_sequence_pays), and positions and
 *                            table as above
 *          streaming         nonzero: the rows by caller id (and the partial
 *                            eights by sequence index) as streaming stores
 *                            where the form has them (CLN_STORE_ONCE)
 * outputs  normals           (V * 3) float, caller order (or by sequence
 *                            index): every owned vertex
 *          magnitudes        (n_clusters,) uint, or NULL (not written): the
 *                            largest |coordinate| of the cluster's owned
 *                            vertices, as cln_magnitude_bits (the range
 *                            check of float32 positions, range_check.py)
 */
__kernel void vertex_normals_clusters(__global const float *positions, __global const int2 *ranges,
                                      __global const int *table_offsets, __global const int *table,
                                      __global const int *triangle_offsets, __global const uint *triangles,
                                      __global const int *entry_offsets, __global const ushort *entries,
                                      const int in_sequence, const int streaming,
                                      // outputs
                                      __global float *normals, __global uint *magnitudes)
{
    CLN_CLUSTER_LOCALS;
    CLN_MAGNITUDE_LOCAL;
    int table_start = cln_cluster_terms(positions, ranges, table_offsets, table, triangle_offsets, triangles,
                                        points, terms, weights);
    int2 range = ranges[get_group_id(0)];
    int l = get_local_id(0), n_owned = range.y - range.x;
    cln_store_magnitude(n_owned, points, &largest, magnitudes);
#if CLN_LANES == 8
    /* owned vertices [v8, v8 + 8): eight independent sums in flight, one
     * float8 normalization, then the stores: by caller id, streaming; by
     * sequence index, a full eight's 96 bytes as three plain 32-byte stores
     * (2.22M vertices shuffled: 1.0-1.6 ms faster host to host than the
     * streaming stores, paired).  In file order only ~27% of the eights
     * have consecutive caller ids, and plain vector stores for those beside
     * streaming ones for the rest (on shared lines) took +8 ms. */
    int v8 = 8 * l;
    if (v8 < n_owned) {
        int count = cln_min(8, n_owned - v8), first = range.x + v8;
        float x[8], y[8], z[8], total[8], least[8], squared[8]; /* the last three unused here */
        cln_eight_normals(first, count, entry_offsets, entries, terms, weights, x, y, z, total, least, squared);
        bool whole = in_sequence && count == 8;
        if (whole)
            cln_columns_to_xyz8(cln_pack8(x), cln_pack8(y), cln_pack8(z), normals + 3 * first);
        for (int j = 0; j < count && !whole; ++j) {
            int v = in_sequence ? first + j : table[table_start + v8 + j];
            if (streaming) {
                CLN_STORE_ONCE(x[j], normals + 3 * v);
                CLN_STORE_ONCE(y[j], normals + 3 * v + 1);
                CLN_STORE_ONCE(z[j], normals + 3 * v + 2);
            } else {
                normals[3 * v] = x[j];
                normals[3 * v + 1] = y[j];
                normals[3 * v + 2] = z[j];
            }
        }
    }
#else
    if (l < n_owned) {
        int i = range.x + l;
        float least; /* unused here */
        float4 sum = cln_cluster_sum(entry_offsets[i], entry_offsets[i + 1], entries, terms, weights, &least);
        cln_store_unit(sum.x, sum.y, sum.z, in_sequence ? i : table[table_start + l], normals);
    }
#endif
    CLN_END_STORES();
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

#define CLN_SLOTS 6 /* the fused layout's slots per vertex (topology.SLOTS) */

/* The term of v's CSR entry e (s = e - begin): u, and the weight of v's
 * corner (returned).  The corner k of the entry (from csr_corners) is v,
 * and the fused layout's pair (j, k') of slot s (or of its overflow row
 * past CLN_SLOTS = 6: overflow[spill + e]) gives the face's next two
 * corners, so the face is rebuilt in its own order.  Reading the pairs
 * instead of the faces by index measured 1.3x faster for the rows kernels. */
CLN_INLINE float cln_row_term(CLN_POSITIONS positions, __global const int *csr_corners, __global const int *slots,
                              __global const int2 *overflow, int v, float3 pv, int e, int begin, int spill,
                              int n_vertices, float *ux, float *uy, float *uz)
{
    int k = csr_corners[e] % 3, s = e - begin, j, l;
    if (s < CLN_SLOTS) {
        j = slots[2 * (s * n_vertices + v)];
        l = slots[2 * (s * n_vertices + v) + 1];
    } else {
        int2 pair = overflow[spill + e];
        j = pair.x;
        l = pair.y;
    }
    float3 pj = CLN_POSITION(positions, j), pl = CLN_POSITION(positions, l);
    float3 p0 = k == 0 ? pv : (k == 1 ? pl : pj);
    float3 p1 = k == 0 ? pj : (k == 1 ? pv : pl);
    float3 p2 = k == 0 ? pl : (k == 1 ? pj : pv);
    float3 w;
    cln_triangle_terms(p0, p1, p2, ux, uy, uz, &w);
    return k == 0 ? w.x : (k == 1 ? w.y : w.z);
}

/* The raw sum of v's terms in its CSR order, each face's corners read from
 * the faces: the same points, so the same terms as cln_row_term's. */
CLN_INLINE void cln_row_sum(CLN_POSITIONS positions, __global const int *csr_offsets, __global const int *csr_corners,
                            __global const int *faces, int v, float *sx, float *sy, float *sz)
{
    int end = csr_offsets[v + 1];
    for (int e = csr_offsets[v]; e < end; ++e) {
        int corner = csr_corners[e];
        int k = corner % 3, base = corner - k;
        float3 p0 = CLN_POSITION(positions, faces[base]), p1 = CLN_POSITION(positions, faces[base + 1]);
        float3 p2 = CLN_POSITION(positions, faces[base + 2]);
        float ux, uy, uz;
        float3 w;
        cln_triangle_terms(p0, p1, p2, &ux, &uy, &uz, &w);
        cln_add_term(ux, uy, uz, k == 0 ? w.x : (k == 1 ? w.y : w.z), sx, sy, sz);
    }
}

/* vertex_normals_rows -- every vertex from its CSR row, with the terms and
 * the order of the cluster kernels (so the same bits); it needs no layout
 * but the CSR.
 * One work-item per internal vertex v (global size may exceed n_vertices).
 * inputs   positions         internal order, layout per CLN_PACKED_POSITIONS
 *          csr_offsets       (V + 1,) int, csr_corners (3F,) int: f * 3 + k
 *          faces             (3F,) int, internal faces, packed
 * outputs  normals           (V * 3) float, internal order
 */
__kernel void vertex_normals_rows(CLN_POSITIONS positions, __global const int *csr_offsets,
                                  __global const int *csr_corners, __global const int *faces,
                                  // outputs
                                  __global float *normals, const int n_vertices)
{
    int v = get_global_id(0);
    if (v >= n_vertices)
        return;
    float sx = 0.0f, sy = 0.0f, sz = 0.0f;
    cln_row_sum(positions, csr_offsets, csr_corners, faces, v, &sx, &sy, &sz);
    cln_store_unit(sx, sy, sz, v, normals);
}

#ifdef CLN_FAN /* stage 1 of corner normals (corner_normals.cl) on these terms */
#define CLN_ONE_NORMAL 0 /* the kinds of corner_normals.cl */
#define CLN_PER_SLOT 1
#define CLN_LOOP 2
#define CLN_LOOP_NEAR 3
/* The fan rule's one bit per vertex: whether v's links connect its corners
 * (bit 15 of Topology.slot_links), read by vertex id in the rows kernel
 * and by sequence index in the cluster kernels (sequence_connected): a
 * cluster's owned vertices are consecutive there, while their caller ids
 * are scattered (measured ~4 ms of the fan's stage 1 at 2.22M). */
#if CLN_FAN
#define CLN_LINKS_PARAMETER __global const int *slot_links,
#define CLN_LINKS_CONNECTED(v) ((slot_links[v] >> 15) & 1)
#define CLN_CONNECTED_PARAMETER __global const uchar *connected,
#define CLN_CONNECTED_ARGUMENT connected,
#define CLN_CONNECTED(i) connected[i]
#else
#define CLN_LINKS_PARAMETER
#define CLN_LINKS_CONNECTED(v) 1
#define CLN_CONNECTED_PARAMETER
#define CLN_CONNECTED_ARGUMENT
#define CLN_CONNECTED(i) 1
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

/* Whether the lengths of a vertex's terms alone show that each of its faces
 * keeps it on its smooth normal m (no second look at the terms).  For terms
 * u_t of lengths l_t (sum L, least l_min) and raw sum S (m = S / |S|),
 * l_t - u_t . m >= 0 for every t and these add up to L - |S|: so each
 * face's cos(angle to m) >= 1 - (L - |S|) / l_min, which passes the test
 * of cln_keeps_smooth (> h, h^2 = half_threshold_squared) when
 * L - |S| < (1 - h) l_min; 1e-5 L is added for the rounding of L and |S|
 * (~1e-6 L).  A zero term (l_min = 0) never passes here, nor a sum out of
 * float range.  Every kernel computes L, l_min and |S|^2 the same way
 * (cln_add_length, in CSR order), so they decide alike. */
CLN_INLINE bool cln_lengths_keep_smooth(float squared, float total, float least, float half_threshold_squared)
{
    float h = CLN_SQRT(half_threshold_squared); /* 2 turns the test off: (1 - h) l_min <= 0 */
    return squared >= FLT_MIN && squared <= 1e30f && total <= 1e15f &&
           (total - CLN_SQRT(squared)) + 1e-5f * total < (1.0f - h) * least;
}

#if CLN_LANES == 8
/* cln_lengths_keep_smooth, 8 lanes (the same expressions, so the same
 * decisions) */
CLN_INLINE int8 cln_lengths_keep_smooth8(float8 squared, float8 total, float8 least, float half_threshold_squared)
{
    float h = CLN_SQRT(half_threshold_squared);
    return squared >= FLT_MIN & squared <= 1e30f & total <= 1e15f &
           (total - cln_sqrt8(squared)) + 1e-5f * total < (1.0f - h) * least;
}
#endif

/* A vertex's kind from its degree, whether each of its faces is within half
 * the crease angle of m (`near`) and, fan rule, whether its slot links
 * connect its corners (`linked`, for at most CLN_SLOTS corners).  A vertex of more
 * than CLN_SLOTS corners that is near takes m at every corner under the
 * cone rule (every pair of its faces is within the angle, so each corner's
 * cone is all of them): corner_normals_loop skips it.  Under the fan rule
 * it does too if its corners form one fan, which corner_normals_loop finds
 * by one walk around it (CLN_LOOP_NEAR). */
CLN_INLINE uchar cln_corner_kind(int degree, bool near, bool linked)
{
    if (degree > CLN_SLOTS)
        return !near ? CLN_LOOP : CLN_FAN ? CLN_LOOP_NEAR : CLN_ONE_NORMAL;
    return near && linked ? CLN_ONE_NORMAL : CLN_PER_SLOT;
}

/* Stage 1's outputs for a vertex: its kind at kinds[at] and m at row `at`
 * of vertex_normals, `at` its id in the rows kernel and its sequence index
 * in the cluster kernels, so that a cluster's stores are consecutive (~4 ms
 * of stage 1 at 2.22M for m, as much again for the kinds, against stores
 * by caller id). */
CLN_INLINE void cln_store_corner_stage(int at, uchar kind, __global uchar *kinds, __global float *vertex_normals,
                                       float mx, float my, float mz)
{
    kinds[at] = kind;
    vertex_normals[3 * at] = mx;
    vertex_normals[3 * at + 1] = my;
    vertex_normals[3 * at + 2] = mz;
}

/* Stage 1's outputs for owned vertex i (its sequence index) with
 * smooth normal m: its kind (cln_corner_kind; whether each of its faces
 * keeps it on m shown by its terms' lengths, or else tested face by face)
 * and m.  total, least, squared: from cln_cluster_sum and S
 * (cln_lengths_keep_smooth). */
CLN_INLINE void cln_corner_stage(int i, __global const int *entry_offsets, __global const ushort *entries,
                                 __local const float4 *terms, CLN_CONNECTED_PARAMETER __global uchar *kinds,
                                 __global float *vertex_normals, float mx,
                                 float my, float mz, float total, float least, float squared,
                                 float half_threshold_squared)
{
    int begin = entry_offsets[i], end = entry_offsets[i + 1], degree = end - begin;
    bool near = cln_lengths_keep_smooth(squared, total, least, half_threshold_squared);
    if (!near && degree <= CLN_SLOTS) {
        near = true;
#pragma unroll
        for (int s = 0; s < CLN_SLOTS; ++s) {
            if (s < degree) {
                float4 term = terms[entries[begin + s] >> 2];
                near = near && cln_keeps_smooth(term.x, term.y, term.z, mx, my, mz, half_threshold_squared);
            }
        }
    }
    else if (!near) { /* more than CLN_SLOTS corners: the same test over the whole row */
        near = true;
        for (int e = begin; near && e < end; ++e) {
            float4 term = terms[entries[e] >> 2];
            near = cln_keeps_smooth(term.x, term.y, term.z, mx, my, mz, half_threshold_squared);
        }
    }
    bool linked = degree > CLN_SLOTS || CLN_CONNECTED(i);
    cln_store_corner_stage(i, cln_corner_kind(degree, near, linked), kinds, vertex_normals, mx, my, mz);
}

/* corner_normals_clusters -- corner_normals_fused's outputs from the cluster
 * layout, for a Topology without internal reordering (caller ids are
 * internal ids): m = vertex_normals_clusters' normal (the same bits), and
 * the kind of each vertex: CLN_LOOP past CLN_SLOTS corners, CLN_ONE_NORMAL when
 * every face at v keeps it on m (and, fan rule, v's links connect its
 * corners), else CLN_PER_SLOT.  Launched as vertex_normals_clusters.
 * inputs   as vertex_normals_clusters; connected (V,) uchar by sequence
 *          index (sequence_connected), fan rule only
 * outputs  kinds (V,) uchar and vertex_normals (V * 3) float, by sequence
 *          index (corner_maps: rows_in_sequence maps the corners to them);
 *          every owned vertex; magnitudes as vertex_normals_clusters'
 */
__kernel void corner_normals_clusters(__global const float *positions, __global const int2 *ranges,
                                      __global const int *table_offsets, __global const int *table,
                                      __global const int *triangle_offsets, __global const uint *triangles,
                                      __global const int *entry_offsets, __global const ushort *entries,
                                      CLN_CONNECTED_PARAMETER
                                      // outputs
                                      __global uchar *kinds, __global float *vertex_normals,
                                      __global uint *magnitudes, const float half_threshold_squared)
{
    CLN_CLUSTER_LOCALS;
    CLN_MAGNITUDE_LOCAL;
    cln_cluster_terms(positions, ranges, table_offsets, table, triangle_offsets, triangles, points, terms, weights); /* stage 1 stores by sequence index: the table start unused */
    int2 range = ranges[get_group_id(0)];
    int l = get_local_id(0), n_owned = range.y - range.x;
    cln_store_magnitude(n_owned, points, &largest, magnitudes);
#if CLN_LANES == 8
    /* vertex_normals_clusters' m, eight at a time, then their test */
    int v8 = 8 * l;
    if (v8 < n_owned) {
        int count = cln_min(8, n_owned - v8), first = range.x + v8;
        float x[8], y[8], z[8], total[8], least[8], squared[8];
        cln_eight_normals(first, count, entry_offsets, entries, terms, weights, x, y, z, total, least, squared);
        /* the vertices of at most CLN_SLOTS corners (and, fan rule,
         * connected) that the lengths show near m are CLN_ONE_NORMAL, by
         * one float8 test; the others (~4% at 30 degrees), and all of a
         * last short eight, go through cln_corner_stage one at a time
         * (every vertex that way took ~3-7 ms more of ~40 at 2.22M) */
        int near[8] = {0, 0, 0, 0, 0, 0, 0, 0};
        if (count == 8) {
            __global const uint *offsets = (__global const uint *)entry_offsets + first;
            int8 degrees = as_int8(cln_load8_uint(offsets + 1) - cln_load8_uint(offsets));
            int8 keeps = cln_lengths_keep_smooth8(cln_pack8(squared), cln_pack8(total), cln_pack8(least),
                                                  half_threshold_squared) & (degrees <= CLN_SLOTS);
#if CLN_FAN
            __global const uchar *c = connected + first;
            keeps &= convert_int8((uchar8)(c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7])) != 0;
#endif
            near[0] = keeps.s0, near[1] = keeps.s1, near[2] = keeps.s2, near[3] = keeps.s3, near[4] = keeps.s4,
            near[5] = keeps.s5, near[6] = keeps.s6, near[7] = keeps.s7;
        }
        bool all_near = count == 8 && near[0] && near[1] && near[2] && near[3] && near[4] && near[5] && near[6] &&
                        near[7];
        if (all_near) { /* (~75% of eights at 30 degrees) */
            cln_columns_to_xyz8(cln_pack8(x), cln_pack8(y), cln_pack8(z), vertex_normals + 3 * first);
            for (int j = 0; j < 8; ++j)
                kinds[first + j] = CLN_ONE_NORMAL;
        }
        for (int j = 0; j < count && !all_near; ++j) {
            if (near[j])
                cln_store_corner_stage(first + j, CLN_ONE_NORMAL, kinds, vertex_normals, x[j], y[j], z[j]);
            else
                cln_corner_stage(first + j, entry_offsets, entries, terms, CLN_CONNECTED_ARGUMENT kinds,
                                 vertex_normals, x[j], y[j], z[j], total[j], least[j], squared[j],
                                 half_threshold_squared);
        }
    }
#else
    if (l < n_owned) {
        int i = range.x + l;
        float least;
        float4 sum = cln_cluster_sum(entry_offsets[i], entry_offsets[i + 1], entries, terms, weights, &least);
        float mx = sum.x, my = sum.y, mz = sum.z, total = sum.w;
        float squared = mx * mx + my * my + mz * mz;
        cln_normalize(&mx, &my, &mz);
        cln_corner_stage(i, entry_offsets, entries, terms, CLN_CONNECTED_ARGUMENT kinds, vertex_normals, mx, my, mz,
                         total, least, squared, half_threshold_squared);
    }
#endif
}

/* corner_normals_rows -- the same outputs from the CSR alone (a Topology's
 * first corner call, before the layout is worth building: the same bits).
 * Each term is computed once: the first CLN_SLOTS are kept in registers for
 * the test, which only a vertex of at most CLN_SLOTS corners needs (the
 * others take the loop kernel whatever it says).  Recomputing them for the
 * test took ~40% of this kernel.
 * One work-item per vertex v (global size may exceed n_vertices).
 * inputs   positions (V * 3) float, packed; csr_offsets (V + 1,) int,
 *          csr_corners (3F,) int: the CSR; slots, overflow_offsets, overflow:
 *          the fused layout (vertex_normals.cl), pairs in CSR order;
 *          slot_links (V,) int, fan rule only
 * outputs  kinds (V,) uchar, vertex_normals (V * 3) float
 */
__kernel void corner_normals_rows(CLN_POSITIONS positions, __global const int *csr_offsets,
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
    int spill = overflow_offsets[v] - CLN_SLOTS - begin;
    float3 pv = CLN_POSITION(positions, v);
    float mx = 0.0f, my = 0.0f, mz = 0.0f, total = 0.0f, least = FLT_MAX;
    float kept_x[CLN_SLOTS], kept_y[CLN_SLOTS], kept_z[CLN_SLOTS];
    for (int e = begin; e < end; ++e) {
        float ux, uy, uz;
        float w = cln_row_term(positions, csr_corners, slots, overflow, v, pv, e, begin, spill, n_vertices, &ux, &uy,
                               &uz);
        cln_add_term(ux, uy, uz, w, &mx, &my, &mz);
        cln_add_length(cln_term_length(ux, uy, uz), w, &total, &least);
        int s = e - begin;
        if (s < CLN_SLOTS) {
            kept_x[s] = ux;
            kept_y[s] = uy;
            kept_z[s] = uz;
        }
    }
    float squared = mx * mx + my * my + mz * mz;
    cln_normalize(&mx, &my, &mz);
    int degree = end - begin;
    bool near = cln_lengths_keep_smooth(squared, total, least, half_threshold_squared);
    if (!near && degree <= CLN_SLOTS) {
        near = true;
        for (int s = 0; near && s < degree; ++s)
            near = cln_keeps_smooth(kept_x[s], kept_y[s], kept_z[s], mx, my, mz, half_threshold_squared);
    }
    else if (!near) { /* more than CLN_SLOTS corners: each term again (the first call only) */
        near = true;
        for (int e = begin; near && e < end; ++e) {
            float ux, uy, uz;
            cln_row_term(positions, csr_corners, slots, overflow, v, pv, e, begin, spill, n_vertices, &ux, &uy, &uz);
            near = cln_keeps_smooth(ux, uy, uz, mx, my, mz, half_threshold_squared);
        }
    }
    bool linked = degree > CLN_SLOTS || CLN_LINKS_CONNECTED(v);
    cln_store_corner_stage(v, cln_corner_kind(degree, near, linked), kinds, vertex_normals, mx, my, mz);
}

#if CLN_FAN
/* sequence_connected -- the fan rule's connected bit of each vertex by
 * sequence index, for corner_normals_clusters (once per layout).
 * One work-item per sequence index i (global size may exceed n_vertices).
 * inputs   sequence    (V,) int, the internal vertex at sequence index i
 *          slot_links  (V,) int, Topology.slot_links
 * outputs  connected   (V,) uchar: bit 15 of the vertex's links
 */
__kernel void sequence_connected(__global const int *sequence, __global const int *slot_links,
                                 // outputs
                                 __global uchar *connected, const int n_vertices)
{
    int i = get_global_id(0);
    if (i < n_vertices)
        connected[i] = (uchar)CLN_LINKS_CONNECTED(sequence[i]);
}
#endif

/* sequence_rank -- rank[sequence[i]] = i: each vertex's sequence index.
 * One work-item per sequence index (global size may exceed n_vertices). */
__kernel void sequence_rank(__global const int *sequence,
                            // outputs
                            __global int *rank, const int n_vertices)
{
    int i = get_global_id(0);
    if (i < n_vertices)
        rank[sequence[i]] = i;
}

/* rows_in_sequence -- the sequence index of each output row's vertex, for
 * corner_normals_scatter after corner_normals_clusters (which leaves m by
 * sequence index); also of each table entry's (clusters.sequence_table).
 * One work-item per output row (global size may exceed n_rows).
 * inputs   row_vertex    (3F,) int, internal vertex of row r
 *          rank          (V,) int, from sequence_rank
 * outputs  row_sequence  (3F,) int */
__kernel void rows_in_sequence(__global const int *row_vertex, __global const int *rank,
                               // outputs
                               __global int *row_sequence, const int n_rows)
{
    int r = get_global_id(0);
    if (r < n_rows)
        row_sequence[r] = rank[row_vertex[r]];
}

/* corner_kinds_listed -- CLN_LOOP for the vertices no cluster takes (every
 * one has more than 6 corners: a 1-ring of at most 6 faces always fits),
 * at their sequence index (rank, from sequence_rank).
 * One work-item per listed vertex (global size may exceed n_listed). */
__kernel void corner_kinds_listed(__global const int *listed, __global const int *rank, __global uchar *kinds,
                                  const int n_listed)
{
    int i = get_global_id(0);
    if (i < n_listed)
        kinds[rank[listed[i]]] = CLN_LOOP;
}
#endif /* CLN_FAN */
