/* cluster_build -- the cluster layout of vertex_normals_clusters.cl,
 * built from a Topology's vertex -> corner CSR (docs/algorithms.md,
 * "Clusters").
 *
 * A cluster owns a contiguous range [start, end) of `sequence`, the
 * vertices in a locality order.  Its triangles are the faces with a corner
 * at an owned vertex, each listed once (at its first corner whose vertex
 * is owned); its table is its owned vertices, in sequence order, then the
 * other vertices its triangles touch (the halo), in order of first use.
 * Every vertex id here is the Topology's internal id.
 *
 * One work-item per cluster walks its owned vertices' CSR rows in order,
 * so everything it writes is a function of the cluster's range alone.
 * The halo is deduplicated in a private open-addressing hash table.
 *
 * Defines: CLN_TABLE, the most table entries (<= 256: local ids are 8-bit);
 * CLN_TRIANGLES, the most triangles of a cluster (<= 16384: entries keep a
 * triangle id in 14 bits); CLN_HASH, the hash table's size, a power of two
 * >= 2 * CLN_TABLE.
 *
 * Inputs:
 *   ranges       (n_clusters,) int2, each cluster's [start, end) in sequence
 *   sequence     (V,) int, the internal vertices in the locality order
 *   position_in  (V,) int, the index of each vertex in sequence
 *   csr_offsets  (V + 1,) int, csr_corners (3F,) int: the Topology's CSR
 *   faces        (3F,) int, internal faces, packed
 */
#ifndef CLN_TABLE
#error "define CLN_TABLE (the most table entries, <= 256)"
#endif
#ifndef CLN_TRIANGLES
#error "define CLN_TRIANGLES (the most triangles of a cluster)"
#endif
#ifndef CLN_HASH
#error "define CLN_HASH (hash table size, a power of two >= 2 * CLN_TABLE)"
#endif

/* the local id of vertex u if the cluster [start, end) owns it, else -1 */
CLN_INLINE int cln_owned_id(int u, int start, int end, __global const int *position_in)
{
    int p = position_in[u];
    return p >= start && p < end ? p - start : -1;
}

/* The local id of halo vertex u: found in the hash table, or given the
 * next id (*n_table, incremented) and stored at table[id].  Returns -1 when the table is full. */
CLN_INLINE int cln_halo_id(int u, int *keys, uchar *ids, int *n_table, __global int *table)
{
    uint slot = ((uint)u * 2654435761u) & (CLN_HASH - 1);
    while (keys[slot] != -1) {
        if (keys[slot] == u)
            return ids[slot];
        slot = (slot + 1) & (CLN_HASH - 1);
    }
    if (*n_table >= CLN_TABLE)
        return -1;
    int id = (*n_table)++;
    keys[slot] = u;
    ids[slot] = (uchar)id;
    table[id] = u;
    return id;
}

/* Walk the triangles of cluster [start, end) in order: count them and the
 * table entries, store the halo at table[n_owned...], each triangle's
 * packed local corner ids at triangles[t] and its id t at
 * corner_triangle[3f + j] of its listing corner j.  Returns false (counts then partial) when the table or the
 * triangle list would pass its limit. */
CLN_INLINE bool cln_walk_cluster(int start, int end, __global const int *sequence, __global const int *position_in,
                                 __global const int *csr_offsets, __global const int *csr_corners,
                                 __global const int *faces, __global int *table, __global uint *triangles,
                                 __global ushort *corner_triangle, int *n_table_out, int *n_triangles_out)
{
    int keys[CLN_HASH];
    uchar ids[CLN_HASH];
    for (int i = 0; i < CLN_HASH; ++i)
        keys[i] = -1;
    int n_table = end - start, n_triangles = 0;
    bool fits = n_table <= CLN_TABLE;
    for (int i = start; i < end && fits; ++i) {
        int v = sequence[i];
        int row_end = csr_offsets[v + 1];
        for (int e = csr_offsets[v]; e < row_end && fits; ++e) {
            int corner = csr_corners[e];
            int f = corner / 3, k = corner - 3 * f;
            bool listing = true; /* no earlier corner of f at an owned vertex */
            for (int j = 0; j < k; ++j)
                listing = listing && cln_owned_id(faces[3 * f + j], start, end, position_in) < 0;
            if (!listing)
                continue;
            if (n_triangles == CLN_TRIANGLES) {
                fits = false;
                break;
            }
            uint packed = 0;
            for (int j = 0; j < 3; ++j) {
                int u = faces[3 * f + j];
                int id = cln_owned_id(u, start, end, position_in);
                if (id < 0)
                    id = cln_halo_id(u, keys, ids, &n_table, table);
                if (id < 0) {
                    fits = false;
                    break;
                }
                packed |= (uint)id << (8 * j);
            }
            triangles[n_triangles] = packed;
            corner_triangle[corner] = (ushort)n_triangles;
            ++n_triangles;
        }
    }
    *n_table_out = n_table;
    *n_triangles_out = n_triangles;
    return fits;
}

/* build_clusters -- the layout of candidate clusters, each written into
 * its own fixed-size slot (the host compacts the slots of the clusters that
 * fit, and cuts the others in two for another round).
 * One work-item per candidate (global size may exceed n_clusters).
 * inputs   entry_offsets  (V + 1,) int, the start of the entries of the
 *                         vertex at each sequence index (its degree apart)
 * outputs  sizes          (n_clusters,) int2: (table entries, triangles),
 *                         or (-1, -1) for a cluster past CLN_TABLE or
 *                         CLN_TRIANGLES (its slots then partly written)
 *          table          (n_clusters * CLN_TABLE) int, slot c: internal
 *                         vertex ids, owned then halo
 *          triangles      (n_clusters * CLN_TRIANGLES) uint, slot c: local
 *                         ids of corners 0, 1, 2 in bits 0-7, 8-15, 16-23
 *          entries        (ushort) for each owned vertex, its CSR row in
 *                         order: t << 2 | k, the local triangle t and the
 *                         corner k of that triangle at the vertex (only for
 *                         a cluster that fits)
 * scratch  corner_triangle  (3F,) ushort, the local triangle of listing corners
 */
__kernel void build_clusters(__global const int2 *ranges, __global const int *sequence,
                             __global const int *position_in, __global const int *csr_offsets,
                             __global const int *csr_corners, __global const int *faces,
                             __global const int *entry_offsets,
                             // outputs
                             __global int2 *sizes, __global int *table, __global uint *triangles,
                             __global ushort *entries, __global ushort *corner_triangle, const int n_clusters)
{
    int c = get_global_id(0);
    if (c >= n_clusters)
        return;
    int start = ranges[c].x, end = ranges[c].y;
    __global int *own_table = table + (size_t)c * CLN_TABLE;
    int n_table, n_triangles;
    bool fits = cln_walk_cluster(start, end, sequence, position_in, csr_offsets, csr_corners, faces, own_table,
                                 triangles + (size_t)c * CLN_TRIANGLES, corner_triangle, &n_table, &n_triangles);
    sizes[c] = fits ? (int2)(n_table, n_triangles) : (int2)(-1, -1);
    if (!fits)
        return;
    for (int i = start; i < end; ++i)
        own_table[i - start] = sequence[i];
    for (int i = start; i < end; ++i) {
        int v = sequence[i];
        int row = csr_offsets[v], row_end = csr_offsets[v + 1];
        __global ushort *own_entries = entries + entry_offsets[i] - row;
        for (int e = row; e < row_end; ++e) {
            int corner = csr_corners[e];
            int f = corner / 3, k = corner - 3 * f;
            int j = 0; /* the listing corner: the first at an owned vertex (k at the latest) */
            while (cln_owned_id(faces[3 * f + j], start, end, position_in) < 0)
                ++j;
            own_entries[e] = (ushort)((corner_triangle[3 * f + j] << 2) | k);
        }
    }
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
