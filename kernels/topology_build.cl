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

/* stream_bases -- one work-item per vertex v (global size may exceed V):
 * replace each stream's count at v by the number of v's corners in earlier
 * streams, store v's degree, and set v's unused slots to (v, v).
 * in/out   counts   (CLN_STREAMS * V) int: counts in, bases out
 * outputs  degrees  (V,) int, corners at v
 *          slots    (CLN_SLOTS * V * 2) int: the pair (v, v) at the slots
 *                   [degree, CLN_SLOTS) of v (row s * V + v); the others
 *                   are left for scatter_corners
 */
__kernel void stream_bases(__global int *counts, __global int *degrees, __global int *slots, const int n_vertices)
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
    for (int r = total; r < CLN_SLOTS; ++r) {
        size_t row = (size_t)r * n_vertices + v;
        slots[2 * row] = v;
        slots[2 * row + 1] = v;
    }
}

/* scatter_corners -- one work-item per stream (global size CLN_STREAMS):
 * every corner c = 3 f + k at v, of rank r in v's row, goes to its place.
 * inputs   faces             (F * 3) int
 *          offsets           (V + 1,) int, CSR row starts (exclusive scan
 *                            of the degrees)
 *          overflow_offsets  (V + 1,) int, row starts of the pairs beyond
 *                            CLN_SLOTS (scan of max(degree - CLN_SLOTS, 0))
 * in/out   bases             (CLN_STREAMS * V) int, from stream_bases
 *                            (advanced past this stream's corners)
 * outputs  corners           (3F,) int, c at offsets[v] + r
 *          ranks             (3F,) int, r at c
 *          slots             (CLN_SLOTS * V * 2) int, the pair (j, k) of
 *                            the face rotated to (v, j, k), at row r * V + v
 *                            when r < CLN_SLOTS
 *          overflow          (n_overflow * 2) int, that pair at
 *                            overflow_offsets[v] + r - CLN_SLOTS otherwise
 */
__kernel void scatter_corners(__global const int *faces, __global const int *offsets,
                              __global const int *overflow_offsets, __global int *bases,
                              // outputs
                              __global int *corners, __global int *ranks, __global int *slots,
                              __global int *overflow, const int n_faces, const int n_vertices, const int chunk)
{
    int s = get_global_id(0);
    if (s >= CLN_STREAMS)
        return;
    __global int *own = bases + (size_t)s * n_vertices;
    int end = min(n_faces, s * chunk + chunk);
    for (int f = s * chunk; f < end; ++f) {
        int corner_vertex[3] = {faces[3 * f], faces[3 * f + 1], faces[3 * f + 2]};
        for (int k = 0; k < 3; ++k) {
            int v = corner_vertex[k];
            int j = corner_vertex[k == 2 ? 0 : k + 1], l = corner_vertex[k == 0 ? 2 : k - 1];
            int c = 3 * f + k;
            int r = own[v]++;
            corners[offsets[v] + r] = c;
            ranks[c] = r;
            if (r < CLN_SLOTS) {
                size_t row = (size_t)r * n_vertices + v;
                slots[2 * row] = j;
                slots[2 * row + 1] = l;
            } else {
                int at = overflow_offsets[v] + r - CLN_SLOTS;
                overflow[2 * at] = j;
                overflow[2 * at + 1] = l;
            }
        }
    }
}

/* link_corners -- the fan rule's edge adjacency (Topology.corner_links and
 * Topology.slot_links).  One work-item per vertex v (global size may
 * exceed V).  Corner c at v is the tail of the half-edge v -> w (w the
 * face's next vertex); every half-edge u -> v ends at exactly one corner at
 * v, the one whose face's previous vertex is u.  So v's own row tells both
 * directions of each edge {v, w}: when it has exactly two half-edges,
 * v -> w and w -> v, and v != w, c links to the corner at v of the face of
 * w -> v; otherwise to -1.
 * inputs   faces       (F * 3) int
 *          offsets     (V + 1,) int and corners (3F,) int, the CSR
 * outputs  links       (3F,) int, at each corner of v
 *          slot_links  (V,) int: bit pair(s, t) (s < t < CLN_SLOTS) set
 *                      when the corners of ranks s and t link; bit
 *                      CLN_PAIR_BITS when those links connect all of the
 *                      vertex's min(degree, CLN_SLOTS) slots (or there is at
 *                      most one); min(degree, CLN_SLOTS) above it
 */
#define CLN_ROW_CACHE 16
#define CLN_PAIR_BITS (CLN_SLOTS * (CLN_SLOTS - 1) / 2)
#define CLN_PAIR_BIT(s, t) ((s) * (CLN_SLOTS - 1) - (s) * ((s) - 1) / 2 + (t) - (s) - 1)
#define CLN_NEXT(corner) ((corner) % 3 == 2 ? (corner) - 2 : (corner) + 1)
#define CLN_PREVIOUS(corner) ((corner) % 3 == 0 ? (corner) + 2 : (corner) - 1)

__kernel void link_corners(__global const int *faces, __global const int *offsets, __global const int *corners,
                           // outputs
                           __global int *links, __global int *slot_links, const int n_vertices)
{
    int v = get_global_id(0);
    if (v >= n_vertices)
        return;
    int begin = offsets[v], degree = offsets[v + 1] - begin;
    /* the next and previous vertex of v's first CLN_ROW_CACHE corners, read
     * once (the pairwise loop below reads each degree times) */
    int nexts[CLN_ROW_CACHE], previous[CLN_ROW_CACHE];
    for (int q = 0; q < min(degree, CLN_ROW_CACHE); ++q) {
        int d = corners[begin + q];
        nexts[q] = faces[CLN_NEXT(d)];
        previous[q] = faces[CLN_PREVIOUS(d)];
    }
#define CLN_NEXT_AT(q) ((q) < CLN_ROW_CACHE ? nexts[q] : faces[CLN_NEXT(corners[begin + (q)])])
#define CLN_PREVIOUS_AT(q) ((q) < CLN_ROW_CACHE ? previous[q] : faces[CLN_PREVIOUS(corners[begin + (q)])])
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
            int s = min(r, partner), t = max(r, partner);
            mask |= 1 << CLN_PAIR_BIT(s, t);
        }
    }
    /* which slots the links reach from slot 0, in at most CLN_SLOTS steps */
    int used = min(degree, CLN_SLOTS);
    int reach = 1;
    for (int step = 0; step < CLN_SLOTS; ++step) {
        for (int s = 0; s < CLN_SLOTS; ++s) {
            for (int t = s + 1; t < CLN_SLOTS; ++t) {
                bool joined = (mask >> CLN_PAIR_BIT(s, t)) & 1;
                bool either = ((reach >> s) | (reach >> t)) & 1;
                reach |= joined && either ? (1 << s) | (1 << t) : 0;
            }
        }
    }
    int all_used = (1 << used) - 1;
    bool connected = used <= 1 || (reach & all_used) == all_used;
    slot_links[v] = mask | (connected ? 1 << CLN_PAIR_BITS : 0) | (used << (CLN_PAIR_BITS + 1));
}
