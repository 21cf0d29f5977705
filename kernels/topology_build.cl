/* topology_build -- a Topology's vertex -> corner layouts, built by a
 * counting sort of the corners by vertex (clnormals/topology.py defines
 * every array; these kernels produce exactly the same ones).
 *
 * For devices whose work-groups run on CPU threads (PoCL), like
 * vertex_normals_stream.cl: CLN_STREAMS sequential streams over contiguous
 * face ranges, each with its own counters (plain increments, no atomics).
 * Stream s's corners of vertex v come after those of streams s' < s, and in
 * face order within s: the rank of a corner in its vertex's row is its rank
 * in increasing corner order, as the host build's stable sort gives.
 *
 * Defines: CLN_STREAMS (>= 1); CLN_SLOTS (fixed slots per vertex).
 * Every kernel: faces are (F * 3) int, indices in [0, V) (validated);
 * stream s covers faces [s * chunk, min(F, (s + 1) * chunk)).
 */
#ifndef CLN_STREAMS
#error "define CLN_STREAMS (number of face streams, >= 1)"
#endif
#ifndef CLN_SLOTS
#error "define CLN_SLOTS (fixed adjacency slots per vertex, e.g. 6)"
#endif

/* count_corners -- one work-item per stream (global size CLN_STREAMS).
 * inputs   faces   (F * 3) int
 * in/out   counts  (CLN_STREAMS * V) int, zero on entry: stream s's number
 *                  of corners at v at s * V + v
 */
__kernel void count_corners(__global const int *faces, __global int *counts, const int n_faces, const int n_vertices,
                            const int chunk)
{
    int s = get_global_id(0);
    if (s >= CLN_STREAMS)
        return;
    __global int *own = counts + (size_t)s * n_vertices;
    int end = min(3 * n_faces, 3 * (s * chunk + chunk));
    for (int c = 3 * s * chunk; c < end; ++c)
        own[faces[c]] += 1;
}

/* count_ranks -- count_corners that also ranks each corner among its
 * vertex's corners in its own stream: with its stream's base at the vertex
 * (stream_bases, then stream_slots), its slot in the vertex's CSR row, for
 * the cluster layout built without the CSR.  One work-item per stream
 * (global size CLN_STREAMS).
 * inputs   faces   (F * 3) int
 * in/out   counts  (CLN_STREAMS * V) int, zero on entry: as count_corners
 * outputs  slots   (3F,) uchar, min(rank in its stream, 255) at c
 */
__kernel void count_ranks(__global const int *faces, __global int *counts,
                          // outputs
                          __global uchar *slots, const int n_faces, const int n_vertices, const int chunk)
{
    int s = get_global_id(0);
    if (s >= CLN_STREAMS)
        return;
    __global int *own = counts + (size_t)s * n_vertices;
    int end = min(3 * n_faces, 3 * (s * chunk + chunk));
    for (int c = 3 * s * chunk; c < end; ++c) {
        int rank = own[faces[c]]++;
        slots[c] = (uchar)cln_min(rank, 255);
    }
}

/* stream_slots -- count_ranks' ranks of the corners past stream 0 made
 * slots in their rows: the stream's base at the vertex added (stream 0's
 * base is 0).  One work-item per such corner c = first + id (global size
 * may exceed 3F - first).
 * inputs   faces   (F * 3) int
 *          bases   (CLN_STREAMS * V) int, from stream_bases
 * in/out   slots   (3F,) uchar: ranks in, min(slot, 255) out
 */
__kernel void stream_slots(__global const int *faces, __global const int *bases, __global uchar *slots,
                           const int first, const int n_faces, const int n_vertices, const int chunk)
{
    int c = first + get_global_id(0);
    if (c >= 3 * n_faces)
        return;
    int rank = slots[c];
    if (rank == 255)
        return;
    int s = c / (3 * chunk);
    int slot = rank + bases[(size_t)s * n_vertices + faces[c]];
    slots[c] = (uchar)cln_min(slot, 255);
}

/* stream_bases -- one work-item per vertex v (global size may exceed V):
 * replace each stream's count at v by the number of v's corners in earlier
 * streams, and store v's degree.
 * in/out   counts   (CLN_STREAMS * V) int: counts in, bases out
 * outputs  degrees  (V,) int, corners at v
 */
__kernel void stream_bases(__global int *counts, __global int *degrees, const int n_vertices)
{
    int v = get_global_id(0);
    if (v >= n_vertices)
        return;
    int total = 0;
    for (int s = 0; s < CLN_STREAMS; ++s) {
        size_t at = (size_t)s * n_vertices + v;
        int count = counts[at];
        counts[at] = total;
        total += count;
    }
    degrees[v] = total;
}

/* scatter_corners -- one work-item per stream (global size CLN_STREAMS):
 * every corner c = 3 f + k at v, of rank r in v's row, goes to its place.
 * inputs   faces             (F * 3) int
 *          offsets           (V + 1,) int, CSR row starts (exclusive scan
 *                            of the degrees)
 * in/out   bases             (CLN_STREAMS * V) int, from stream_bases
 *                            (advanced past this stream's corners)
 * outputs  corners           (3F,) int, c at offsets[v] + r
 *          corner_slots      (3F,) uchar, min(r, 255) at c
 */
__kernel void scatter_corners(__global const int *faces, __global const int *offsets, __global int *bases,
                              // outputs
                              __global int *corners, __global uchar *corner_slots, const int n_faces,
                              const int n_vertices, const int chunk)
{
    int s = get_global_id(0);
    if (s >= CLN_STREAMS)
        return;
    __global int *own = bases + (size_t)s * n_vertices;
    int end = min(3 * n_faces, 3 * (s * chunk + chunk));
    for (int c = 3 * s * chunk; c < end; ++c) {
        int v = faces[c];
        int r = own[v]++;
        corners[offsets[v] + r] = c;
        corner_slots[c] = (uchar)cln_min(r, 255);
    }
}

/* fused_slots -- the fused layout from the CSR: one work-item per vertex v
 * (global size may exceed V).  Corner r of v's row, c = 3 f + k, gives the
 * pair (j, l) of face f rotated to (v, j, l).
 * inputs   faces             (F * 3) int
 *          offsets, corners  the CSR: (V + 1,) int, (3F,) int
 *          overflow_offsets  (V + 1,) int, row starts of the pairs beyond
 *                            CLN_SLOTS (scan of max(degree - CLN_SLOTS, 0))
 * outputs  slots             (CLN_SLOTS * V * 2) int, the pair of corner r
 *                            at row r * V + v for r < CLN_SLOTS, (v, v) at
 *                            the rows past v's degree
 *          overflow          (n_overflow * 2) int, the pair of corner r at
 *                            overflow_offsets[v] + r - CLN_SLOTS otherwise
 */
__kernel void fused_slots(__global const int *faces, __global const int *offsets, __global const int *corners,
                          __global const int *overflow_offsets,
                          // outputs
                          __global int *slots, __global int *overflow, const int n_vertices)
{
    int v = get_global_id(0);
    if (v >= n_vertices)
        return;
    int row = offsets[v], degree = offsets[v + 1] - row;
    for (int r = 0; r < cln_max(degree, CLN_SLOTS); ++r) {
        int j = v, l = v;
        if (r < degree) {
            int c = corners[row + r];
            int k = c % 3, base = c - k;
            j = faces[base + (k == 2 ? 0 : k + 1)];
            l = faces[base + (k == 0 ? 2 : k - 1)];
        }
        __global int *pair = r < CLN_SLOTS ? slots + 2 * ((size_t)r * n_vertices + v)
                                           : overflow + 2 * (overflow_offsets[v] + r - CLN_SLOTS);
        pair[0] = j;
        pair[1] = l;
    }
}

/* link_corners -- the fan rule's edge adjacency (Topology.corner_links and
 * Topology.slot_links) at any vertex; link_slots below is its fast form for
 * the vertices with at most CLN_SLOTS corners.  One work-item per listed
 * vertex v (global size may exceed n_listed).  Corner c at v is the tail of the half-edge v -> w (w the
 * face's next vertex); every half-edge u -> v ends at exactly one corner at
 * v, the one whose face's previous vertex is u.  So v's own row tells both
 * directions of each edge {v, w}: when it has exactly two half-edges,
 * v -> w and w -> v, and v != w, c links to the corner at v of the face of
 * w -> v; otherwise to -1.  The (next, previous) vertices of v's corners
 * are its pairs (j, k) in the fused layout: slots, then overflow, read in
 * rank order (work-item v reads row s * V + v: neighbours read neighbours).
 * inputs   vertices          (n_listed,) int, the vertices to link
 *          offsets           (V + 1,) int and corners (3F,) int, the CSR
 *          slots             (CLN_SLOTS * V * 2) int, overflow_offsets
 *                            (V + 1,) int, overflow (n * 2) int: the pairs
 *          reach             (2^CLN_PAIR_BITS,) uchar: the slots that the
 *                            slot pairs of each mask connect to slot 0
 * outputs  links             (3F,) int, at each corner of v
 *          slot_links        (V,) int: bit pair(s, t) (s < t < CLN_SLOTS)
 *                            set when the corners of ranks s and t link;
 *                            bit CLN_PAIR_BITS when those links connect all
 *                            of the vertex's min(degree, CLN_SLOTS) slots
 *                            (or there is at most one); that count above it
 */
#define CLN_ROW_CACHE 16
#define CLN_PAIR_BITS (CLN_SLOTS * (CLN_SLOTS - 1) / 2)
#define CLN_PAIR_BIT(s, t) ((s) * (CLN_SLOTS - 1) - (s) * ((s) - 1) / 2 + (t) - (s) - 1)

__kernel void link_corners(__global const int *vertices, __global const int *offsets, __global const int *corners,
                           __global const int *slots, __global const int *overflow_offsets,
                           __global const int *overflow, __global const uchar *reach,
                           // outputs
                           __global int *links, __global int *slot_links, const int n_listed, const int n_vertices)
{
    int i = get_global_id(0);
    if (i >= n_listed)
        return;
    int v = vertices[i];
    int begin = offsets[v], degree = offsets[v + 1] - begin;
    int spill = overflow_offsets[v] - CLN_SLOTS; /* pair of rank r >= CLN_SLOTS at spill + r */
    /* the pairs of v's first CLN_ROW_CACHE corners, read once (the pairwise
     * loop below reads each degree times) */
    int nexts[CLN_ROW_CACHE], previous[CLN_ROW_CACHE];
    for (int q = 0; q < cln_min(degree, CLN_ROW_CACHE); ++q) {
        size_t at = q < CLN_SLOTS ? 2 * ((size_t)q * n_vertices + v) : (size_t)2 * (spill + q);
        __global const int *pair = q < CLN_SLOTS ? slots : overflow;
        nexts[q] = pair[at];
        previous[q] = pair[at + 1];
    }
#define CLN_NEXT_AT(q) ((q) < CLN_ROW_CACHE ? nexts[q] : overflow[2 * (spill + (q))])
#define CLN_PREVIOUS_AT(q) ((q) < CLN_ROW_CACHE ? previous[q] : overflow[2 * (spill + (q)) + 1])
    int mask = 0;
    for (int r = 0; r < degree; ++r) {
        int w = CLN_NEXT_AT(r);
        int forward = 0, backward = 0, partner = -1;
        for (int q = 0; q < degree; ++q) {
            forward += CLN_NEXT_AT(q) == w;
            if (CLN_PREVIOUS_AT(q) == w) {
                backward += 1;
                partner = q;
            }
        }
        bool linked = forward == 1 && backward == 1 && v != w;
        links[corners[begin + r]] = linked ? corners[begin + partner] : -1;
        if (linked && r < CLN_SLOTS && partner < CLN_SLOTS && partner != r) {
            int s = cln_min(r, partner), t = cln_max(r, partner);
            mask |= 1 << CLN_PAIR_BIT(s, t);
        }
    }
    int used = cln_min(degree, CLN_SLOTS);
    int all_used = (1 << used) - 1;
    bool connected = used <= 1 || (reach[mask] & all_used) == all_used;
    slot_links[v] = mask | (connected ? 1 << CLN_PAIR_BITS : 0) | (used << (CLN_PAIR_BITS + 1));
}

/* link_slots -- link_corners for the vertices with at most CLN_SLOTS
 * corners (others are left for it): the same rule, on the slot pairs alone,
 * in fully unrolled loops and with no early return, so that PoCL can
 * vectorize across work-items (see vertex_normals_fused); PoCL 3.0's LLVM 14
 * declines to ("the cost-model indicates that vectorization is not
 * beneficial", its remarks), so it runs a work-item at a time.  One work-item
 * per vertex (global size may exceed V; ids past the end redo the last).
 * Inputs and outputs as link_corners, but no overflow and no list.
 */
__kernel void link_slots(__global const int *offsets, __global const int *corners, __global const int *slots,
                         __global const uchar *reach,
                         // outputs
                         __global int *links, __global int *slot_links, const int n_vertices)
{
    int id = get_global_id(0);
    int v = id < n_vertices ? id : n_vertices - 1;
    int begin = offsets[v], degree = offsets[v + 1] - begin;
    bool fits = degree <= CLN_SLOTS;
    int nexts[CLN_SLOTS], previous[CLN_SLOTS];
#pragma unroll
    for (int q = 0; q < CLN_SLOTS; ++q) {
        int at = 2 * (q * n_vertices + v);
        nexts[q] = slots[at];
        previous[q] = slots[at + 1];
    }
    int mask = 0;
#pragma unroll
    for (int r = 0; r < CLN_SLOTS; ++r) {
        int w = nexts[r];
        int forward = 0, backward = 0, partner = 0;
#pragma unroll
        for (int q = 0; q < CLN_SLOTS; ++q) {
            bool used = q < degree;
            forward += used && nexts[q] == w;
            bool back = used && previous[q] == w;
            backward += back;
            partner = back ? q : partner;
        }
        bool linked = r < degree && forward == 1 && backward == 1 && v != w;
        int s = cln_min(r, partner), t = cln_max(r, partner);
        mask |= linked && partner != r ? 1 << CLN_PAIR_BIT(s, t) : 0;
        if (fits && r < degree)
            links[corners[begin + r]] = linked ? corners[begin + partner] : -1;
    }
    int used = cln_min(degree, CLN_SLOTS);
    int all_used = (1 << used) - 1;
    bool connected = used <= 1 || (reach[mask] & all_used) == all_used;
    if (fits)
        slot_links[v] = mask | (connected ? 1 << CLN_PAIR_BITS : 0) | (used << (CLN_PAIR_BITS + 1));
}
