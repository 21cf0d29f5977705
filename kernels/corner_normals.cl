/* corner_normals -- crease-aware normals, one per corner (docs/algorithms.md).
 * Read the topology's internal vertex order; write rows in the caller's
 * corner order (row f * 3 + k is corner k of caller face f).  Gathers in an
 * order fixed by the topology: no atomics, the same input gives the same bits.
 *
 * Like vertex_normals_fused, every corner's face normal is recomputed from
 * positions as seen from the corner's vertex v: the face (v, j, k), rotated
 * so that v comes first, has c = (p_j - p_v) x (p_k - p_v).  Two faces at
 * v are smooth to each other when n_f . n_g > threshold = cos(crease_angle)
 * (the seed's epsilon).  Corner (f, k) at v sums w n_g (cln_corner_terms)
 * over
 *   cone  the corners at v whose face is smooth to f, and f itself;
 *   fan   the corners at v reached from f across smooth edges: edges whose
 *         two faces are smooth and which are manifold and consistently
 *         wound (Topology.corner_links);
 * and is normalized.  A corner of a zero-area face (n_f == 0) takes the
 * smooth normal of v (all of v's corners).  A zero sum gives (0, 0, 0);
 * every other row is a unit vector.
 *
 * Defines: CLN_WEIGHTING (clnormals.h); CLN_PACKED_POSITIONS (clnormals.h);
 * CLN_SLOTS (vertex_normals.cl's slot layout; 6 here, since the fan
 * adjacency is packed as 15 = 6 * 5 / 2 bits); CLN_FAN 0 (cone) or 1 (fan)
 * for corner_normals_loop; CLN_FACE_ORDER 1 when
 * internal face f is caller face face_order[f], 0 when they coincide;
 * CLN_PREFETCH 1 on CPUs (the scatter, crease and loop kernels prefetch),
 * else 0.
 */
#ifndef CLN_PREFETCH
#error "define CLN_PREFETCH (1: CPU devices, 0: others)"
#endif
#ifndef CLN_WEIGHTING
#error "define CLN_WEIGHTING (0 uniform, 1 area, 2 angle, 3 max)"
#endif
#ifndef CLN_PACKED_POSITIONS
#error "define CLN_PACKED_POSITIONS (1: packed float xyz, 0: float4)"
#endif
#if !defined(CLN_SLOTS) || CLN_SLOTS != 6
#error "define CLN_SLOTS 6 (the fan adjacency packs the 15 slot pairs in an int)"
#endif
#ifndef CLN_FAN
#error "define CLN_FAN (0: cone rule, 1: fan rule; for corner_normals_loop)"
#endif
/* A kernel parameter that only the fan rule has (the cone rule reads no edge
 * adjacency, so the host passes nothing in its place). */
#if CLN_FAN
#define CLN_FAN_PARAMETER(declaration) declaration,
#define CLN_FAN_ARGUMENT(name) name,
#else
#define CLN_FAN_PARAMETER(declaration)
#define CLN_FAN_ARGUMENT(name)
#endif
#ifndef CLN_FACE_ORDER
#error "define CLN_FACE_ORDER (1: output rows through face_order, 0: identity)"
#endif


/* Terms of the face (v, j, k) around p_v: u = w n_f and the unit n_f. */
CLN_INLINE void cln_pair_terms(CLN_POSITIONS positions, int j, int k, float px, float py, float pz,
                           float *ux, float *uy, float *uz, float *nx, float *ny, float *nz)
{
    float jx, jy, jz, kx, ky, kz;
    CLN_LOAD_XYZ(positions, j, jx, jy, jz);
    CLN_LOAD_XYZ(positions, k, kx, ky, kz);
    cln_corner_terms(jx - px, jy - py, jz - pz, kx - px, ky - py, kz - pz, kx - jx, ky - jy, kz - jz, ux, uy, uz, nx, ny,
                     nz);
}

/* Bit of the slot pair (s, t), s < t, in the 15-bit fan adjacency. */
#define CLN_PAIR_BIT(s, t) ((s) * 5 - ((s) * ((s) - 1)) / 2 + (t) - (s) - 1)

/* Stage 1: corner_normals_fused -- every vertex with at most CLN_SLOTS
 * corners, from vertex_normals_fused's slot pairs.  Most vertices of a mesh
 * are not on a crease.  When every face normal at v lies within half the
 * crease angle of the smooth normal m (n_s . m > h = cos(crease_angle / 2
 * - 1e-5 rad); the host passes h^2, or 4 to turn the test off for angles
 * under 2e-5 rad), every two of them are
 * within the crease angle (triangle inequality, with 2e-5 rad to spare for
 * rounding): every corner's set is all of v's corners, for both rules (the
 * fan rule also needs v's links to connect its corners).  Then v stores m,
 * and stage 2 copies it to v's corners.  Other vertices are marked for
 * corner_normals_crease, which applies the exact pairwise rule.  (Six dots
 * with m instead of fifteen pairwise ones, the crease code in a kernel of
 * its own, and code PoCL vectorizes: together ~4x faster here.)
 * One work-item per internal vertex v (global size may exceed n_vertices).
 * inputs   positions         internal order, layout per CLN_PACKED_POSITIONS
 *          slots             (CLN_SLOTS * V * 2) int pairs (j, k), slot s of v
 *                            at 2 (s * V + v); unused slots hold (v, v)
 *          overflow_offsets  (V + 1,) int; a non-empty row marks a vertex with
 *                            more corners, left to corner_normals_loop
 *          slot_links        (V,) int (fan rule only: the cone rule's kernel
 *                            has no such parameter): bit CLN_PAIR_BIT(s, t) set when the
 *                            corners in slots s and t share a manifold,
 *                            consistently wound edge; bit 15 set when those
 *                            links connect all of v's corners; bits 16-18 the
 *                            number of used slots
 * outputs  kinds             (V,) uchar: CLN_ONE_NORMAL, CLN_PER_SLOT or
 *                            CLN_LOOP (more than CLN_SLOTS corners)
 *          vertex_normals    (V * 3) float: m, used for CLN_ONE_NORMAL
 */
#define CLN_ONE_NORMAL 0
#define CLN_PER_SLOT 1
#define CLN_LOOP 2
#define CLN_LOOP_NEAR 3 /* fan rule: more than CLN_SLOTS corners, every face near m */

/* c = (p_j - p_v) x (p_k - p_v) of the face (v, j, k), as cln_add_corner
 * forms it (a x e), and c . c. */
CLN_INLINE void cln_pair_cross(CLN_POSITIONS positions, int j, int k, float px, float py, float pz, float *cx, float *cy,
                               float *cz, float *cc)
{
    float jx, jy, jz, kx, ky, kz;
    CLN_LOAD_XYZ(positions, j, jx, jy, jz);
    CLN_LOAD_XYZ(positions, k, kx, ky, kz);
    cln_cross(jx - px, jy - py, jz - pz, kx - jx, ky - jy, kz - jz, cx, cy, cz);
    *cc = *cx * *cx + *cy * *cy + *cz * *cz;
}

__kernel void corner_normals_fused(CLN_POSITIONS positions,
                                   __global const int *slots,
                                   __global const int *overflow_offsets,
                                   CLN_FAN_PARAMETER(__global const int *slot_links)
                                   // outputs
                                   __global uchar *kinds,
                                   __global float *vertex_normals,
                                   const float half_threshold_squared,
                                   const int n_vertices)
{
    /* no early return and no per-slot arrays: two passes over the slots,
     * the second recomputing each cross product (measured: with the cross
     * products kept from the first pass, PoCL's SLP pass pairs slots and the
     * kernel stays scalar, ~2x slower) */
    int id = get_global_id(0);
    int v = id < n_vertices ? id : n_vertices - 1;
    float px, py, pz;
    CLN_LOAD_XYZ(positions, v, px, py, pz);
    float mx = 0.0f, my = 0.0f, mz = 0.0f;
#pragma unroll
    for (int s = 0; s < CLN_SLOTS; ++s) {
        int slot = 2 * (s * n_vertices + v);
        cln_add_pair(positions, slots[slot], slots[slot + 1], px, py, pz, &mx, &my, &mz);
    }
    cln_normalize(&mx, &my, &mz);
#if CLN_FAN
    int links = slot_links[v];
    int used = (links >> 16) & 7;
#endif
    int far = 0; /* slots whose normal is not within the half angle of m */
#pragma unroll
    for (int s = 0; s < CLN_SLOTS; ++s) {
        int slot = 2 * (s * n_vertices + v);
        float cx, cy, cz, cc;
        cln_pair_cross(positions, slots[slot], slots[slot + 1], px, py, pz, &cx, &cy, &cz, &cc);
        /* n_s . m > h as c . m > 0 and (c . m)^2 > h^2 |c|^2: no square root
         * (h > 0; cc >= FLT_MIN keeps both sides normal floats) */
        float d = cx * mx + cy * my + cz * mz;
        bool near_m = cc >= FLT_MIN && d > 0.0f && d * d > half_threshold_squared * cc;
#if CLN_FAN
        /* a zero-area face may split the fans: only unused slots pass */
        far += !(near_m || s >= used);
#else
        /* a zero normal adds nothing to any cone */
        far += !(near_m || cc < FLT_MIN);
#endif
    }
    bool one = far == 0;
#if CLN_FAN
    one = one && ((links >> 15) & 1);
#endif
    bool loop = overflow_offsets[v + 1] != overflow_offsets[v];
    kinds[v] = loop ? CLN_LOOP : one ? CLN_ONE_NORMAL : CLN_PER_SLOT;
    vertex_normals[3 * v] = mx;
    vertex_normals[3 * v + 1] = my;
    vertex_normals[3 * v + 2] = mz;
}

/* the terms of v's slots for corner_normals_crease: ux..nz[s] (u and the
 * unit normal), and t = the smooth sum */
#define CLN_SLOT_TERMS                                                                   \
    float px, py, pz;                                                                    \
    CLN_LOAD_XYZ(positions, v, px, py, pz);                                              \
    float ux[CLN_SLOTS], uy[CLN_SLOTS], uz[CLN_SLOTS];                                   \
    float nx[CLN_SLOTS], ny[CLN_SLOTS], nz[CLN_SLOTS];                                   \
    float tx = 0.0f, ty = 0.0f, tz = 0.0f;                                               \
    _Pragma("unroll") for (int s = 0; s < CLN_SLOTS; ++s) {                              \
        int slot = 2 * (s * n_vertices + v);                                             \
        cln_pair_terms(positions, slots[slot], slots[slot + 1], px, py, pz,              \
                       &ux[s], &uy[s], &uz[s], &nx[s], &ny[s], &nz[s]);                  \
        tx += ux[s];                                                                     \
        ty += uy[s];                                                                     \
        tz += uz[s];                                                                     \
    }

#define CLN_SMOOTH(s, t) (nx[s] * nx[t] + ny[s] * ny[t] + nz[s] * nz[t] > threshold)
#define CLN_IS_ZERO(s) (!(nx[s] != 0.0f || ny[s] != 0.0f || nz[s] != 0.0f))
#define CLN_HAS(mask, s, t) (((mask) >> CLN_PAIR_BIT((s) < (t) ? (s) : (t), (s) < (t) ? (t) : (s))) & 1)

/* The output row of internal corner c: face_order maps its face. */
CLN_INLINE int cln_output_row(int c, __global const int *face_order)
{
#if CLN_FACE_ORDER
    return face_order[c / 3] * 3 + c % 3;
#else
    return c;
#endif
}

/* Row c (an internal corner) of the output. */
CLN_INLINE void cln_store_row(float *s, int c, __global const int *face_order, __global float *normals)
{
    cln_store_unit(s[0], s[1], s[2], cln_output_row(c, face_order), normals);
}

/* Per-slot sums of v from its pair bits, stored in its corners' output
 * rows: for every used slot s (s < degree, the corner csr_corners[begin +
 * s]), the normalized sum of u over s and the slots t with
 * CLN_HAS(chosen, s, t); the smooth sum for a slot of a zero-area face. */
CLN_INLINE void cln_store_slots(int chosen, int begin, int degree, __global const int *csr_corners,
                                __global const int *face_order, const float *ux, const float *uy, const float *uz,
                                const float *nx, const float *ny, const float *nz, float tx, float ty, float tz,
                                __global float *normals)
{
#pragma unroll
    for (int s = 0; s < CLN_SLOTS; ++s) {
        float sum[3] = {tx, ty, tz};
        if (!CLN_IS_ZERO(s)) {
            sum[0] = ux[s];
            sum[1] = uy[s];
            sum[2] = uz[s];
#pragma unroll
            for (int t = 0; t < CLN_SLOTS; ++t) {
                if (t != s && CLN_HAS(chosen, s, t)) {
                    sum[0] += ux[t];
                    sum[1] += uy[t];
                    sum[2] += uz[t];
                }
            }
        }
        if (s < degree)
            cln_store_row(sum, csr_corners[begin + s], face_order, normals);
    }
}

/* The corners of vertex v, which stage 1 marked CLN_PER_SLOT, by the exact
 * pairwise rule, written to their output rows (corner_normals_crease). */
CLN_INLINE void cln_crease_vertex(int v, CLN_POSITIONS positions, __global const int *slots,
                                  CLN_FAN_PARAMETER(__global const int *slot_links)
                                  __global const int *csr_offsets, __global const int *csr_corners,
                                  __global const int *face_order, __global float *normals, const float threshold,
                                  const int n_slots, const int n_vertices)
{
    CLN_SLOT_TERMS
    int chosen = 0; /* bit (s, t): t is in s's set (and s in t's) */
#if !CLN_FAN
    /* a slot with a zero normal (unused, or a zero-area face) adds nothing
     * to any sum: whether it is chosen does not matter.  The loop bound
     * n_slots (= CLN_SLOTS) comes at run time to keep this kernel scalar:
     * vectorized across work-items, every lane runs the whole body although
     * ~99% of them return at once (measured ~8x slower) */
    for (int s = 0; s < n_slots; ++s) /* (the inner loop's trip count depends on s: not unrolled) */
        for (int t = s + 1; t < CLN_SLOTS; ++t)
            chosen |= CLN_SMOOTH(s, t) ? 1 << CLN_PAIR_BIT(s, t) : 0;
#else
    /* row[s]: bit t set when slot t is in slot s's fan.  Start from the
     * smooth links, then square the relation three times (paths of up to 8
     * links; a fan has at most 5) */
    int links = slot_links[v];
    int row[CLN_SLOTS];
#pragma unroll
    for (int s = 0; s < CLN_SLOTS; ++s) {
        row[s] = 1 << s;
#pragma unroll
        for (int t = 0; t < CLN_SLOTS; ++t)
            row[s] |= t != s && CLN_HAS(links, s, t) && CLN_SMOOTH(s, t) ? 1 << t : 0;
    }
    for (int round = 0; round < 3; ++round) {
        int next[CLN_SLOTS];
#pragma unroll
        for (int s = 0; s < CLN_SLOTS; ++s) {
            next[s] = row[s];
#pragma unroll
            for (int t = 0; t < CLN_SLOTS; ++t)
                next[s] |= (row[s] >> t) & 1 ? row[t] : 0;
        }
#pragma unroll
        for (int s = 0; s < CLN_SLOTS; ++s)
            row[s] = next[s];
    }
#pragma unroll
    for (int s = 0; s < CLN_SLOTS; ++s) {
#pragma unroll
        for (int t = s + 1; t < CLN_SLOTS; ++t)
            chosen |= (row[s] >> t) & 1 ? 1 << CLN_PAIR_BIT(s, t) : 0;
    }
#endif
    int begin = csr_offsets[v];
    cln_store_slots(chosen, begin, csr_offsets[v + 1] - begin, csr_corners, face_order, ux, uy, uz, nx, ny, nz, tx, ty,
                    tz, normals);
}

/* Whether kinds[i .. i + 8) are all CLN_ONE_NORMAL (0), read as one 8-byte
 * word, where i is a multiple of 8 and i + 8 <= last (a span's kinds; the
 * buffer, like every OpenCL buffer, is 8-byte aligned): ~99% of the words
 * at 30 degrees, which a byte-by-byte scan took ~0.6 ms of this kernel's
 * ~3.8 to step through at 2.22M. */
#define CLN_EIGHT_SMOOTH(kinds, i, last)                                                                               \
    (((i) & 7) == 0 && (i) + 8 <= (last) && *(__global const ulong *)((kinds) + (i)) == 0)

/* Stage 1b: corner_normals_crease -- the corners of the vertices that
 * stage 1 marked CLN_PER_SLOT (cln_crease_vertex), each work-item looking
 * through `span` consecutive kinds: ~1% of vertices need
 * it, and a CPU runs one work-item per vertex at a few ns each even when
 * it returns at once (span 1 elsewhere: one work-item per vertex).
 * One work-item per span kinds (global size may exceed that).
 * inputs   positions, slots, slot_links   as for stage 1
 *          csr_offsets  (V + 1,) int, csr_corners (3F,) int: the CSR, whose
 *                       row order is the slot order
 *          face_order   (F,) int, caller face of internal face f (CLN_FACE_ORDER)
 *          kinds        from stage 1: by internal vertex, or by sequence index
 *                       when by_sequence (the cluster kernels), sequence (V,)
 *                       int then giving each index's vertex (else unread)
 *          n_slots      CLN_SLOTS (see the cone rule's loop)
 * outputs  normals      (3F * 3) float, the rows of CLN_PER_SLOT vertices' corners
 */
__kernel void corner_normals_crease(CLN_POSITIONS positions,
                                    __global const int *slots,
                                    CLN_FAN_PARAMETER(__global const int *slot_links)
                                    __global const int *csr_offsets,
                                    __global const int *csr_corners,
                                    __global const int *face_order,
                                    __global const uchar *kinds,
                                    __global const int *sequence,
                                    const int by_sequence,
                                    // outputs
                                    __global float *normals,
                                    const float threshold,
                                    const int n_slots,
                                    const int span,
                                    const int n_vertices)
{
    int first = (int)get_global_id(0) * span;
    int last = cln_span_end(first, span, n_vertices);
#if CLN_PREFETCH
    /* the positions and output rows of the span's crease vertices first,
     * so that their misses overlap: vertex after vertex, each waited on
     * memory at every step (~15% of this kernel at 2.22M) */
    for (int i = first; i < last; ++i)
        if (CLN_EIGHT_SMOOTH(kinds, i, last))
            i += 7;
        else if (kinds[i] == CLN_PER_SLOT) {
            int v = by_sequence ? sequence[i] : i;
            int begin = csr_offsets[v], degree = cln_min(csr_offsets[v + 1] - begin, CLN_SLOTS);
            for (int s = 0; s < CLN_SLOTS; ++s) {
                int slot = 2 * (s * n_vertices + v);
                __builtin_prefetch(CLN_POSITION_ADDRESS(positions, slots[slot]));
                __builtin_prefetch(CLN_POSITION_ADDRESS(positions, slots[slot + 1]));
            }
            for (int s = 0; s < degree; ++s)
                __builtin_prefetch(normals + 3 * cln_output_row(csr_corners[begin + s], face_order), 1);
        }
#endif
    for (int i = first; i < last; ++i)
        if (CLN_EIGHT_SMOOTH(kinds, i, last))
            i += 7;
        else if (kinds[i] == CLN_PER_SLOT)
            cln_crease_vertex(by_sequence ? sequence[i] : i, positions, slots, CLN_FAN_ARGUMENT(slot_links) csr_offsets,
                              csr_corners, face_order, normals, threshold, n_slots, n_vertices);
}

/* corner_normals_scatter's stores on a CPU (CLN_PREFETCH) with clang on
 * x86: streaming, so that a core does not first read each output line it
 * overwrites (2.22M vertices on an Intel Xeon: ~3 ms of ~37 faster, paired;
 * the AMD EPYC host of the earlier sessions measured ~1 ms).  They are
 * weakly ordered: each work-item ends with an sfence, which makes them
 * visible before corner_normals_crease overwrites some of the rows. */
#if CLN_PREFETCH && CLN_CLANG_X86
#define CLN_STREAM_ROWS 1
#define CLN_STORE_ROW4(value, pointer) __builtin_nontemporal_store((value), (pointer))
#else
#define CLN_STREAM_ROWS 0
#define CLN_STORE_ROW4(value, pointer) (*(pointer) = (value))
#endif

/* Stage 2: corner_normals_scatter -- stage 1's m to every corner, in
 * output order (sequential stores).  It runs before corner_normals_crease
 * and corner_normals_loop, which overwrite the rows of the vertices whose
 * corners do not all take m (so no row needs a test here).
 * One work-item per 4 * quads output rows from 4 * quads * id (quads 1 on
 * a GPU, 1,024 on a CPU: corner_normals.scatter_quads; global size may
 * exceed n_rows / (4 * quads)): each four rows' 48 bytes as three float4
 * stores (row by row, three scalar stores each, the kernel took ~1.3x as
 * long here), and the last n_rows % 4 rows one by one.
 * inputs   row_vertex      (3F,) int, the vertex of corner r's m
 *          vertex_normals  (V * 3) float, from stage 1
 *          quads           rows / 4 per work-item, >= 1
 * outputs  normals         (3F * 3) float, every row; 16-byte aligned (as
 *                          every OpenCL buffer is, and buffers.HostOutput
 *                          wraps only aligned arrays)
 */
__kernel void corner_normals_scatter(__global const int *row_vertex,
                                     __global const float *vertex_normals,
                                     // outputs
                                     __global float *normals,
                                     const int n_rows,
                                     const int quads)
{
    const __global float *m = vertex_normals;
    int r = 4 * quads * (int)get_global_id(0);
    int end = cln_span_end(r, 4 * quads, n_rows);
    for (; r + 4 <= end; r += 4) {
#if CLN_PREFETCH
        /* the stage-1 rows of the corners 512 rows ahead: a CPU's gathers
         * by vertex otherwise wait on memory one by one */
        if (r + 516 <= n_rows) {
            __builtin_prefetch(m + 3 * row_vertex[r + 512]);
            __builtin_prefetch(m + 3 * row_vertex[r + 513]);
            __builtin_prefetch(m + 3 * row_vertex[r + 514]);
            __builtin_prefetch(m + 3 * row_vertex[r + 515]);
        }
#endif
        int a = 3 * row_vertex[r], b = 3 * row_vertex[r + 1], c = 3 * row_vertex[r + 2], d = 3 * row_vertex[r + 3];
        __global float4 *out = (__global float4 *)(normals + 3 * r);
        CLN_STORE_ROW4((float4)(m[a], m[a + 1], m[a + 2], m[b]), out);
        CLN_STORE_ROW4((float4)(m[b + 1], m[b + 2], m[c], m[c + 1]), out + 1);
        CLN_STORE_ROW4((float4)(m[c + 2], m[d], m[d + 1], m[d + 2]), out + 2);
    }
    for (; r < end; ++r) {
        int v = 3 * row_vertex[r];
        normals[3 * r] = m[v];
        normals[3 * r + 1] = m[v + 1];
        normals[3 * r + 2] = m[v + 2];
    }
#if CLN_STREAM_ROWS
    __builtin_ia32_sfence();
#endif
}

/* ---- vertices with more than CLN_SLOTS corners: loops over the CSR ---- */

/* Terms of internal corner c, seen from its vertex (bit-identical to the
 * slot computation of the same corner). */
CLN_INLINE void cln_corner_of(CLN_POSITIONS positions, __global const int *faces, int c, float px, float py, float pz,
                          float *u, float *n)
{
    int j, k;
    cln_corner_neighbours(faces, c, &j, &k);
    cln_pair_terms(positions, j, k, px, py, pz, &u[0], &u[1], &u[2], &n[0], &n[1], &n[2]);
}

/* Rows of at most CLN_LOOP_CACHE corners keep each corner's terms in
 * private memory (corner_normals_loop): computed once instead of once per
 * pair of corners. */
#define CLN_LOOP_CACHE 16

/* The terms (u, n) of the corner at row position p of v's row [start,
 * end), as cln_corner_of gives them: from `cache` (6 floats a row position)
 * when `cached`, else computed; p = -1: of corner c, found in the row. */
CLN_INLINE void cln_loop_terms(CLN_POSITIONS positions, __global const int *faces, __global const int *corners,
                               int start, int end, bool cached, const float *cache, int p, int c, float px,
                               float py, float pz, float *u, float *n)
{
    if (p < 0)
        for (p = start; cached && p < end && corners[p] != c;)
            ++p;
    if (cached && p < end) {
        const float *t = cache + 6 * (p - start);
        u[0] = t[0], u[1] = t[1], u[2] = t[2];
        n[0] = t[3], n[1] = t[4], n[2] = t[5];
    } else {
        cln_corner_of(positions, faces, c, px, py, pz, u, n);
    }
}

CLN_INLINE bool cln_is_zero(const float *n)
{
    return !(n[0] != 0.0f || n[1] != 0.0f || n[2] != 0.0f);
}

CLN_INLINE bool cln_smooth(const float *n, const float *m, float threshold)
{
    return n[0] * m[0] + n[1] * m[1] + n[2] * m[2] > threshold;
}

#if CLN_FAN
/* Whether the `degree` corners of a vertex form one fan: the walk from its
 * corner c through the out-edges (corner_links) comes back to c, or stops
 * at a border and the walk through the in-edges covers the rest. */
CLN_INLINE bool cln_one_fan(__global const int *links, int c, int degree)
{
    int reached = 1, cur = links[c];
    for (; cur >= 0 && cur != c && reached <= degree; cur = links[cur])
        ++reached;
    if (cur == c) /* a ring: the in-edges lead round it again */
        return reached == degree;
    for (cur = c; reached < degree;) {
        int across = links[cur - cur % 3 + (cur + 2) % 3];
        if (across < 0)
            break;
        cur = across - across % 3 + (across + 2) % 3;
        if (cur == c)
            break;
        ++reached;
    }
    return reached == degree;
}

/* listed_one_fan -- whether the corners of each listed vertex form one fan
 * (cln_one_fan), for corner_normals_loop: it depends on the topology alone,
 * so it is made once per Topology and context (the walk's chain of
 * dependent reads took ~1.1 ms of each fan call at 2.22M, ~3,400 walks).
 * One work-item per listed vertex i (global size may exceed n_listed).
 * inputs   vertices  (n_listed,) int, internal vertex ids (more than
 *                    CLN_SLOTS corners each)
 *          offsets, corners, links: as corner_normals_loop's
 * outputs  one_fan   (n_listed,) uchar: 1 one fan, else 0
 */
__kernel void listed_one_fan(__global const int *vertices, __global const int *offsets, __global const int *corners,
                             __global const int *links,
                             // outputs
                             __global uchar *one_fan, const int n_listed)
{
    int i = get_global_id(0);
    if (i >= n_listed)
        return;
    int v = vertices[i], start = offsets[v];
    one_fan[i] = cln_one_fan(links, corners[start], offsets[v + 1] - start) ? 1 : 0;
}
#endif

/* corner_normals_loop -- every corner of the listed vertices, by loops over
 * the vertex -> corner CSR (O(valence^2) cross products per vertex).
 * One work-item per listed vertex (global size may exceed n_listed).
 * inputs   positions   internal order, layout per CLN_PACKED_POSITIONS
 *          faces       (F * 3) int, internal faces
 *          offsets     (V + 1,) int, CSR row starts
 *          corners     (3F,) int, internal corners f * 3 + k of each vertex
 *          links       (3F,) int, Topology.corner_links (fan only): the
 *                      corner at v across c's out-edge v -> faces[f, k+1], or -1
 *          one_fan     (n_listed,) uchar, from listed_one_fan (fan only)
 *          face_order  (F,) int, caller face of internal face f (CLN_FACE_ORDER)
 *          vertices    (n_listed,) int, internal vertex ids
 *          kinds       from stage 1 (by vertex, or by sequence index through
 *                      rank (V,) int when by_sequence): a vertex marked
 *                      CLN_ONE_NORMAL is skipped (the scatter gave its rows
 *                      m), and so is a CLN_LOOP_NEAR one that forms one fan
 * outputs  normals     (3F * 3) float, the rows of those vertices' corners
 * CLN_FAN 0: cone rule, 1: fan rule (walk around v from c through the
 * out-edges until a sharp edge or back at c; then, for an open fan,
 * through the in-edges).
 */
__kernel void corner_normals_loop(CLN_POSITIONS positions,
                                  __global const int *faces,
                                  __global const int *offsets,
                                  __global const int *corners,
                                  CLN_FAN_PARAMETER(__global const int *links)
                                  CLN_FAN_PARAMETER(__global const uchar *one_fan)
                                  __global const int *face_order,
                                  __global const int *vertices,
                                  __global const uchar *kinds,
                                  __global const int *rank,
                                  const int by_sequence,
                                  // outputs
                                  __global float *normals,
                                  const float threshold,
                                  const int n_listed)
{
    int i = get_global_id(0);
    if (i >= n_listed)
        return;
    int v = vertices[i];
    int start = offsets[v], end = offsets[v + 1];
    uchar kind = kinds[by_sequence ? rank[v] : v];
    if (kind == CLN_ONE_NORMAL) /* the cone rule's near vertices: m in every row already */
        return;
#if CLN_FAN
    if (kind == CLN_LOOP_NEAR && one_fan[i])
        return; /* every corner's fan is all of v's faces: m, as the scatter left it */
#endif
#if CLN_PREFETCH
    /* each corner's face and (fan rule) the two links its walks read, one
     * after another: the fan rule's kernel 1.1 -> 0.75 ms at 2.22M, the
     * cone rule's ~0.1 ms less */
    for (int e = start; e < end; ++e) {
        int c = corners[e];
        __builtin_prefetch(faces + c - c % 3);
#if CLN_FAN
        __builtin_prefetch(links + c);
        __builtin_prefetch(links + c - c % 3 + (c + 2) % 3);
#endif
    }
#endif
    float px, py, pz;
    CLN_LOAD_XYZ(positions, v, px, py, pz);
    bool cached = end - start <= CLN_LOOP_CACHE;
    float cache[6 * CLN_LOOP_CACHE];
    float total[3] = {0.0f, 0.0f, 0.0f}, u[3], n[3];
    for (int e = start; e < end; ++e) {
        cln_corner_of(positions, faces, corners[e], px, py, pz, u, n);
        total[0] += u[0];
        total[1] += u[1];
        total[2] += u[2];
        if (cached) {
            float *t = cache + 6 * (e - start);
            t[0] = u[0], t[1] = u[1], t[2] = u[2], t[3] = n[0], t[4] = n[1], t[5] = n[2];
        }
    }
#define CLN_TERMS_AT(e, u, n) \
    cln_loop_terms(positions, faces, corners, start, end, cached, cache, e, corners[e], px, py, pz, u, n)
#define CLN_TERMS_OF(c, u, n) cln_loop_terms(positions, faces, corners, start, end, cached, cache, -1, c, px, py, pz, u, n)
    for (int e = start; e < end; ++e) {
        int c = corners[e];
        float own[3], sum[3];
        CLN_TERMS_AT(e, sum, own);
        if (cln_is_zero(own)) {
            cln_store_row(total, c, face_order, normals);
            continue;
        }
#if !CLN_FAN
        for (int e2 = start; e2 < end; ++e2) {
            if (e2 == e)
                continue;
            CLN_TERMS_AT(e2, u, n);
            if (cln_smooth(n, own, threshold)) {
                sum[0] += u[0];
                sum[1] += u[1];
                sum[2] += u[2];
            }
        }
#else
        /* each direction visits every other corner of v at most once */
        bool ring = false;
        float prev_n[3] = {own[0], own[1], own[2]};
        for (int cur = c, step = start; step < end; ++step) {
            int next = links[cur];
            if (next < 0)
                break;
            if (next == c) {
                ring = true;
                break;
            }
            CLN_TERMS_OF(next, u, n);
            if (!cln_smooth(n, prev_n, threshold))
                break;
            sum[0] += u[0];
            sum[1] += u[1];
            sum[2] += u[2];
            prev_n[0] = n[0];
            prev_n[1] = n[1];
            prev_n[2] = n[2];
            cur = next;
        }
        prev_n[0] = own[0];
        prev_n[1] = own[1];
        prev_n[2] = own[2];
        for (int cur = c, step = start; step < end && !ring; ++step) {
            /* across cur's in-edge faces[f, k+2] -> v: the corner at that
             * edge's tail links to the other face's corner at its head,
             * whose predecessor in that face sits at v */
            int across = links[cur - cur % 3 + (cur + 2) % 3];
            if (across < 0)
                break;
            int prev = across - across % 3 + (across + 2) % 3;
            CLN_TERMS_OF(prev, u, n);
            if (!cln_smooth(n, prev_n, threshold))
                break;
            sum[0] += u[0];
            sum[1] += u[1];
            sum[2] += u[2];
            prev_n[0] = n[0];
            prev_n[1] = n[1];
            prev_n[2] = n[2];
            cur = prev;
        }
#endif
        cln_store_row(sum, c, face_order, normals);
    }
#undef CLN_TERMS_AT
#undef CLN_TERMS_OF
}
