/* vertex_normals_ring -- smooth per-vertex normals over each vertex's
 * one-ring, its neighbours in the order its faces turn around it
 * (docs/algorithms.md, "The one-ring").
 *
 * A vertex v whose faces form one fan, (v, r_0, r_1), (v, r_1, r_2), ...,
 * (v, r_{d-1}, r_d) with r_d = r_0 when the fan closes, is stored as its
 * d + 1 neighbours r_0 ... r_d: one int a face, against the fused layout's
 * pair (two ints a face), and each neighbour's point read once, not twice.
 * Each face's term is that of its corner at v, from the same three points
 * in the same roles as vertex_normals_fused (cln_add_corner), summed in fan
 * order from a start fixed by the topology: the same input always gives
 * the same bits.  Every other vertex (more than CLN_RING - 1 faces, several
 * fans, a face repeating a vertex, two faces on one side of an edge) is
 * listed and summed from the CSR by vertex_normals_ring_listed.
 *
 * Defines: CLN_RING, the slots per vertex (d + 1 <= CLN_RING);
 * CLN_WEIGHTING and CLN_PACKED_POSITIONS (clnormals.h) for the normals'
 * kernels.
 */
#ifndef CLN_RING
#error "define CLN_RING (one-ring slots per vertex, e.g. 8)"
#endif

/* ring_build -- each vertex's one-ring, from its CSR row.
 * One work-item per internal vertex v (global size may exceed n_vertices).
 * inputs   offsets  (V + 1,) int, CSR row starts
 *          corners  (3F,) int, f * 3 + k for each corner at v, increasing
 *          faces    (F * 3) int, internal vertex ids
 * outputs  ring     (CLN_RING * V) int, slot s of v at s * V + v: the fan's
 *                   neighbours r_0 ... r_d, then v itself in every slot
 *                   left (a face (v, r_d, v) adds exactly zero); v in every
 *                   slot of a listed vertex or one with no face
 *          listed   (V,) uchar, 1 where vertex_normals_ring_listed sums v
 * The fan starts at the face no other face precedes (an open fan), else at
 * v's first corner in CSR order (a closed one).
 * Precondition: offsets[V] == 3F (the CSR of every corner).
 */
__kernel void ring_build(__global const int *offsets,
                         __global const int *corners,
                         __global const int *faces,
                         // outputs
                         __global int *ring,
                         __global uchar *listed,
                         const int n_vertices)
{
    /* every loop has a fixed count and is unrolled, private arrays are
     * indexed only by its counters, and min and max are selects (PoCL 3.0
     * calls them out of line), so that PoCL vectorizes across work-items:
     * 45-51 ms at 2.22M vertices, against 112-115 with loops over the
     * degree and a walk by face index.  No early return: ids past the end
     * redo the last vertex and store the same values there. */
    int id = get_global_id(0);
    int v = id < n_vertices ? id : n_vertices - 1;
    int first = offsets[v];
    int degree = offsets[v + 1] - first;
    int last_corner = offsets[n_vertices] - 1;
    last_corner = last_corner > 0 ? last_corner : 0; /* with no face, the 16-byte placeholder's first */
    bool regular = degree <= CLN_RING - 1;
    /* each face (v, ahead, behind), winding kept; past the degree, values
     * that match nothing (negative, each its own) */
    int ahead[CLN_RING - 1], behind[CLN_RING - 1];
#pragma unroll
    for (int i = 0; i < CLN_RING - 1; ++i) {
        bool face = i < degree;
        int corner = face ? corners[first + i < last_corner ? first + i : last_corner] : 0;
        int base = corner - corner % 3;
        int a = faces[base + (corner + 1) % 3], b = faces[base + (corner + 2) % 3];
        regular &= !face || (a != v && b != v && a != b);
        ahead[i] = face ? a : -1 - i;
        behind[i] = face ? b : -CLN_RING - 1 - i;
    }
    /* one fan: no neighbour ahead of two faces or behind two, and at most
     * one face that no face precedes (face j precedes i where behind[j] == ahead[i]) */
    int starts = 0, start_ahead = ahead[0], start_behind = behind[0];
#pragma unroll
    for (int i = CLN_RING - 2; i >= 0; --i) {
        bool preceded = false;
#pragma unroll
        for (int j = 0; j < CLN_RING - 1; ++j) {
            regular &= j == i || (ahead[j] != ahead[i] && behind[j] != behind[i]);
            preceded |= behind[j] == ahead[i];
        }
        bool opens = i < degree && !preceded;
        starts += opens;
        start_ahead = opens ? ahead[i] : start_ahead; /* the lowest such face, by the descending loop */
        start_behind = opens ? behind[i] : start_behind;
    }
    regular &= starts <= 1;
    int slot[CLN_RING];
    slot[0] = degree > 0 ? start_ahead : v;
    int current = start_behind; /* the neighbour behind the face reached */
    int closing = v;            /* the fan's last neighbour, slot[degree] */
#pragma unroll
    for (int t = 1; t < CLN_RING; ++t) {
        slot[t] = t <= degree ? current : v;
        closing = t == degree ? current : closing;
        int next = current;
        bool found = false;
#pragma unroll
        for (int j = 0; j < CLN_RING - 1; ++j) {
            bool follows = ahead[j] == current;
            found |= follows;
            next = follows ? behind[j] : next;
        }
        /* a fan that ends early, or comes back to its start before its last face */
        regular &= t >= degree || (found && current != start_ahead);
        current = next;
    }
    /* a closed fan (no face opens it) then closes on its start by itself:
     * with no neighbour ahead of two faces or behind two, each face has one
     * successor and one predecessor, and a walk that met every face before
     * coming back has its last neighbour, slot[degree], its first.  The test
     * stays all the same: without it LLVM's SLP pass pairs the walk's
     * selects first, and PoCL 3.0 no longer vectorizes the kernel (112-125
     * ms at 2.22M against 45-51). */
    regular &= degree == 0 || starts == 1 || closing == start_ahead;
#pragma unroll
    for (int s = 0; s < CLN_RING; ++s)
        ring[s * n_vertices + v] = regular ? slot[s] : v;
    listed[v] = !regular && degree > 0;
}

#ifdef CLN_WEIGHTING
/* vertex_normals_ring -- the normals of the vertices ring_build did not list.
 * One work-item per internal vertex v (global size may exceed n_vertices;
 * n_vertices >= 1).  The slot loop is unrolled and the kernel has no other
 * loop or branch, so that PoCL vectorizes across work-items (as
 * vertex_normals_fused).
 * inputs   positions  internal order, layout per CLN_PACKED_POSITIONS
 *          ring       (CLN_RING * V) int, from ring_build
 * outputs  normals    (V * 3) float, internal order: unit rows, or zero
 *                     (the listed vertices' rows are rewritten after)
 */
__kernel void vertex_normals_ring(CLN_POSITIONS positions,
                                  __global const int *ring,
                                  // outputs
                                  __global float *normals,
                                  const int n_vertices)
{
    /* no early return (control flow blocks the vectorizer): ids past the
     * end redo the last vertex and store the same bits there */
    int id = get_global_id(0);
    int v = id < n_vertices ? id : n_vertices - 1;
    float px, py, pz, jx, jy, jz;
    CLN_LOAD_XYZ(positions, v, px, py, pz);
    CLN_LOAD_XYZ(positions, ring[v], jx, jy, jz);
    float sx = 0.0f, sy = 0.0f, sz = 0.0f;
#pragma unroll
    for (int s = 1; s < CLN_RING; ++s) {
        float kx, ky, kz;
        CLN_LOAD_XYZ(positions, ring[s * n_vertices + v], kx, ky, kz);
        cln_add_corner(jx - px, jy - py, jz - pz, kx - px, ky - py, kz - pz, kx - jx, ky - jy, kz - jz, &sx, &sy, &sz);
        jx = kx;
        jy = ky;
        jz = kz;
    }
    cln_normalize(&sx, &sy, &sz);
    normals[3 * v] = sx;
    normals[3 * v + 1] = sy;
    normals[3 * v + 2] = sz;
}

/* vertex_normals_ring_listed -- the listed vertices' normals, after
 * vertex_normals_ring: each face (v, j, k) of v's CSR row, in that order.
 * One work-item per listed vertex (global size may exceed n_listed).
 * inputs   positions  as for vertex_normals_ring
 *          listed     (n_listed,) int, internal ids
 *          offsets, corners, faces  as for ring_build
 * outputs  normals    (V * 3) float, internal order: the listed rows
 */
__kernel void vertex_normals_ring_listed(CLN_POSITIONS positions,
                                         __global const int *listed,
                                         __global const int *offsets,
                                         __global const int *corners,
                                         __global const int *faces,
                                         // outputs
                                         __global float *normals,
                                         const int n_listed)
{
    int i = get_global_id(0);
    if (i >= n_listed)
        return;
    int v = listed[i];
    float px, py, pz;
    CLN_LOAD_XYZ(positions, v, px, py, pz);
    float sx = 0.0f, sy = 0.0f, sz = 0.0f;
    int end = offsets[v + 1];
    for (int e = offsets[v]; e < end; ++e) {
        int j, k;
        cln_corner_neighbours(faces, corners[e], &j, &k);
        cln_add_pair(positions, j, k, px, py, pz, &sx, &sy, &sz);
    }
    cln_store_unit(sx, sy, sz, v, normals);
}
#endif
