/* cluster_build -- the cluster layout of vertex_normals_clusters.cl,
 * built from a Topology's vertex -> corner CSR (docs/algorithms.md,
 * "Clusters").
 *
 * A cluster owns a contiguous range [start, end) of `sequence`, the
 * vertices in a locality order (clusters.caller_order_within_blocks: the
 * Morton order, each first-round candidate in caller order).  Its
 * triangles are the faces with a corner at an owned vertex, each listed
 * once, where the walk below first meets it; its table is its owned
 * vertices, in sequence order, then the other vertices its triangles touch
 * (the halo), in order of first use.  Vertex ids here are the Topology's
 * internal ids.
 *
 * Three passes, so that the per-cluster walk reads memory in order:
 * walk_entries lays out, for each vertex in sequence order, its CSR row
 * with each corner's face as sequence positions and row slots (the random
 * reads and writes, in one parallel pass over the faces); build_clusters
 * then walks a cluster's rows in order, with arithmetic and a private hash
 * table alone; pack_clusters compacts the slots of the clusters that fit.
 *
 * Defines: CLN_TABLE, the most table entries (<= 1024: local ids are 10-bit);
 * CLN_TRIANGLES, the most triangles of a cluster (<= 16384: entries keep a
 * triangle id in 14 bits); CLN_HASH, the hash table's size, a power of two
 * >= 2 * CLN_TABLE.
 */
#ifndef CLN_TABLE
#error "define CLN_TABLE (the most table entries, <= 1024)"
#endif
#ifndef CLN_TRIANGLES
#error "define CLN_TRIANGLES (the most triangles of a cluster)"
#endif
#if CLN_TABLE > 1024
#error "CLN_TABLE must be <= 1024 (10-bit local ids)"
#endif
#ifndef CLN_HASH
#error "define CLN_HASH (hash table size, a power of two >= 2 * CLN_TABLE)"
#endif

/* sequence_arrays -- the vertex order of sorted Morton keys and each
 * sequence index's row length.
 * One work-item per sequence index (global size may exceed n).
 * inputs   keys         (V,) ulong, sorted: code << 32 | internal vertex id
 *          degrees      (V,) int, each vertex's number of corners
 * outputs  sequence     (V,) int, the vertex at each sequence index
 *          by_sequence  (V,) int, the degree of sequence[i]
 */
__kernel void sequence_arrays(__global const ulong *keys, __global const int *degrees,
                              // outputs
                              __global int *sequence, __global int *by_sequence, const int n)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    int v = (int)(uint)keys[i];
    sequence[i] = v;
    by_sequence[i] = degrees[v];
}

/* vertex_rows -- for each vertex, its sequence index and where its row
 * starts in sequence order (one read for walk_entries instead of two).
 * One work-item per sequence index (global size may exceed n).
 * inputs   sequence       (V,) int, entry_offsets (V + 1,) int
 * outputs  rows           (V,) int2, rows[sequence[i]] = (i, entry_offsets[i])
 */
__kernel void vertex_rows(__global const int *sequence, __global const int *entry_offsets,
                          // outputs
                          __global int2 *rows, const int n)
{
    int i = get_global_id(0);
    if (i < n)
        rows[sequence[i]] = (int2)(i, entry_offsets[i]);
}

/* walk_entries -- the CSR rows in sequence order, each corner with its
 * face: walk[entry_offsets[i] + s] for the corner k of face f in slot s of
 * the row of the vertex at sequence index i is (p0, p1, p2, k | s0 << 8 |
 * s1 << 16 | s2 << 24), with p_j the sequence index of corner j's vertex
 * and s_j corner j's slot in that vertex's row.  Rows of 255 corners or
 * more are left unwritten (slots are clipped at 255): build_clusters lists
 * those vertices, and reads no such row.
 * One work-item per face (global size may exceed n_faces).
 * inputs   faces          (3F,) int, internal faces, packed
 *          rows           (V,) int2, from vertex_rows
 *          corner_slots   (3F,) uchar, each corner's slot in its CSR row, clipped at 255
 * outputs  walk           (3F,) int4
 */
__kernel void walk_entries(__global const int *faces, __global const int2 *rows,
                           __global const uchar *corner_slots,
                           // outputs
                           __global int4 *walk, const int n_faces)
{
    int f = get_global_id(0);
    if (f >= n_faces)
        return;
    int2 r0 = rows[faces[3 * f]], r1 = rows[faces[3 * f + 1]], r2 = rows[faces[3 * f + 2]];
    int s0 = corner_slots[3 * f], s1 = corner_slots[3 * f + 1], s2 = corner_slots[3 * f + 2];
    int slots = s0 << 8 | s1 << 16 | s2 << 24;
    if (s0 != 255)
        walk[r0.y + s0] = (int4)(r0.x, r1.x, r2.x, slots);
    if (s1 != 255)
        walk[r1.y + s1] = (int4)(r0.x, r1.x, r2.x, slots | 1);
    if (s2 != 255)
        walk[r2.y + s2] = (int4)(r0.x, r1.x, r2.x, slots | 2);
}

/* The local id of halo vertex p (a sequence index): found in the hash
 * table, or given the next id (*n_table, incremented), and the vertex
 * stored at table[id].  Returns -1 when the table is full. */
CLN_INLINE int cln_halo_id(int p, int *keys, ushort *ids, int *n_table, __global int *table,
                           __global const int *sequence)
{
    uint slot = ((uint)p * 2654435761u) & (CLN_HASH - 1);
    while (keys[slot] != -1) {
        if (keys[slot] == p)
            return ids[slot];
        slot = (slot + 1) & (CLN_HASH - 1);
    }
    if (*n_table >= CLN_TABLE)
        return -1;
    int id = (*n_table)++;
    keys[slot] = p;
    ids[slot] = (ushort)id;
    table[id] = sequence[p];
    return id;
}

/* The walk order of corner j at sequence index p: p * 4 + j when a cluster
 * [start, end) owns p, else past every owned one. */
CLN_INLINE long cln_walk_key(int p, int j, int start, int end)
{
    return (uint)(p - start) < (uint)(end - start) ? (long)p * 4 + j : LONG_MAX;
}

/* build_clusters -- the layout of candidate clusters, each written into
 * its own fixed-size slot (the host packs the slots of the clusters that
 * fit, and cuts the others in two for another round).
 *
 * The walk visits the owned vertices in sequence order, each one's corners
 * in CSR order.  A face is listed at its first corner in that walk: the
 * corner at its owned vertex of smallest sequence index (of two corners at
 * that vertex, the first).  Every later corner of the face finds the
 * triangle in the listing corner's entry, written before (its place is the
 * row's start and the corner's slot).  A vertex of 255 corners or more
 * fails its cluster, so that it is listed.  So everything a work-item
 * writes is a function of its cluster's range alone.
 * One work-item per candidate (global size may exceed n_clusters).
 * inputs   ranges         (n_clusters,) int2, each cluster's [start, end) in sequence
 *          sequence       (V,) int, entry_offsets (V + 1,) int, walk (3F,) int4:
 *                         as walk_entries has them
 * outputs  sizes          (n_clusters,) int2: (table entries, triangles),
 *                         or (-1, -1) for a cluster past CLN_TABLE or
 *                         CLN_TRIANGLES (its slots then partly written)
 *          table          (n_clusters * CLN_TABLE) int, slot c: internal
 *                         vertex ids, owned then halo
 *          triangles      (n_clusters * CLN_TRIANGLES) uint, slot c: local
 *                         ids of corners 0, 1, 2 in bits 0-9, 10-19, 20-29
 *          entries        (3F,) ushort, by walk index: t << 2 | k, the
 *                         local triangle t and the corner k of that triangle
 *                         at the vertex (final only for a cluster that fits)
 */
__kernel void build_clusters(__global const int2 *ranges, __global const int *sequence,
                             __global const int *entry_offsets, __global const int4 *walk,
                             // outputs
                             __global int2 *sizes, __global int *table, __global uint *triangles,
                             __global ushort *entries, const int n_clusters)
{
    int c = get_global_id(0);
    if (c >= n_clusters)
        return;
    int start = ranges[c].x, end = ranges[c].y;
    __global int *own_table = table + (size_t)c * CLN_TABLE;
    __global uint *own_triangles = triangles + (size_t)c * CLN_TRIANGLES;
    int keys[CLN_HASH];
    ushort ids[CLN_HASH];
    for (int s = 0; s < CLN_HASH; ++s)
        keys[s] = -1;
    int n_table = end - start, n_triangles = 0;
    bool fits = n_table <= CLN_TABLE;
    for (int i = start; i < end && fits; ++i) {
        int row_end = entry_offsets[i + 1];
        fits = row_end - entry_offsets[i] < 255; /* a longer row is not in the walk */
        for (int e = entry_offsets[i]; e < row_end && fits; ++e) {
            int4 w = walk[e];
            int p[3] = {w.x, w.y, w.z};
            int k = w.w & 3;
            /* the listing corner: least (p[j], j) among owned corners (without branches) */
            long key0 = cln_walk_key(w.x, 0, start, end), key1 = cln_walk_key(w.y, 1, start, end);
            long key2 = cln_walk_key(w.z, 2, start, end), least = key0 < key1 ? key0 : key1;
            int first = key1 < key0 ? 1 : 0;
            first = key2 < least ? 2 : first;
            if (first != k) { /* listed earlier in the walk: that corner's entry has the triangle */
                int listing = entry_offsets[p[first]] + ((w.w >> (8 + 8 * first)) & 255);
                entries[e] = (ushort)((entries[listing] & ~3) | k);
                continue;
            }
            if (n_triangles == CLN_TRIANGLES) {
                fits = false;
                break;
            }
            uint packed = 0;
            for (int j = 0; j < 3 && fits; ++j) {
                int id = p[j] >= start && p[j] < end
                             ? p[j] - start
                             : cln_halo_id(p[j], keys, ids, &n_table, own_table, sequence);
                fits = id >= 0;
                packed |= (uint)id << (10 * j);
            }
            own_triangles[n_triangles] = packed;
            entries[e] = (ushort)((n_triangles << 2) | k);
            ++n_triangles;
        }
    }
    sizes[c] = fits ? (int2)(n_table, n_triangles) : (int2)(-1, -1);
    if (fits)
        for (int i = start; i < end; ++i)
            own_table[i - start] = sequence[i];
}

/* pack_clusters -- the slots of the clusters that fit, one after the
 * other, their vertices in caller ids.
 * One work-item per move (global size may exceed n_moves).
 * inputs   moves      (n_moves * 5) int: slot, entries in its table, its
 *                     triangles, where the table goes, where the triangles go
 *                     (plain ints: a host array need not be vector-aligned)
 *          table, triangles: build_clusters' slots
 *          order      (V,) int, the caller id of each internal vertex (read
 *                     only when reordered != 0)
 * outputs  packed_table, packed_triangles
 */
__kernel void pack_clusters(__global const int *moves, __global const int *table, __global const uint *triangles,
                            __global const int *order, const int reordered,
                            // outputs
                            __global int *packed_table, __global uint *packed_triangles, const int n_moves)
{
    int m = get_global_id(0);
    if (m >= n_moves)
        return;
    __global const int *move = moves + 5 * m;
    int slot = move[0], n_table = move[1], n_triangles = move[2], to_table = move[3], to_triangles = move[4];
    __global const int *from_table = table + (size_t)slot * CLN_TABLE;
    __global const uint *from_triangles = triangles + (size_t)slot * CLN_TRIANGLES;
    for (int s = 0; s < n_table; ++s) {
        int v = from_table[s];
        packed_table[to_table + s] = reordered ? order[v] : v;
    }
    for (int s = 0; s < n_triangles; ++s)
        packed_triangles[to_triangles + s] = from_triangles[s];
}

/* Bits 0-9 of x spread to bits 0, 3, 6, ..., 27 (two zeros after each). */
CLN_INLINE uint cln_spread_bits(uint x)
{
    x &= 1023u;
    x = (x | (x << 16)) & 0x030000FFu;
    x = (x | (x << 8)) & 0x0300F00Fu;
    x = (x | (x << 4)) & 0x030C30C3u;
    return (x | (x << 2)) & 0x09249249u;
}

/* The cell of coordinate p along one axis: (p - low) * scale in [0, 1023]. */
CLN_INLINE uint cln_morton_cell(float p, float low, float scale)
{
    float cell = (p - low) * scale;
    cell = cell > 0.0f ? cell : 0.0f; /* also a NaN: the checks refuse those before */
    return (uint)(cell < 1023.0f ? cell : 1023.0f);
}

/* morton_keys -- each vertex's Morton (Z-curve) code in a 1024^3 grid over
 * the box from (low_x, low_y, low_z), 1023 / scale wide, with its index:
 * key = code << 32 | i, so that sorting the keys gives the Morton order,
 * ties by index.  Any box gives a valid order (points outside it are
 * clamped to its faces); the bounding box gives a good one.
 * One work-item per vertex (global size may exceed n).
 * inputs   positions  (n * 3) float, packed
 * outputs  keys       (n,) ulong
 */
__kernel void morton_keys(__global const float *positions, const float low_x, const float low_y, const float low_z,
                          const float scale,
                          // outputs
                          __global ulong *keys, const int n)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    uint x = cln_morton_cell(positions[3 * i], low_x, scale);
    uint y = cln_morton_cell(positions[3 * i + 1], low_y, scale);
    uint z = cln_morton_cell(positions[3 * i + 2], low_z, scale);
    uint code = cln_spread_bits(x) | (cln_spread_bits(y) << 1) | (cln_spread_bits(z) << 2);
    keys[i] = ((ulong)code << 32) | (uint)i;
}
