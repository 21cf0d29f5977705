/* grid_normals -- smooth vertex normals of a regular H x W grid (docs/algorithms.md),
 * with no index or adjacency buffer: vertex (i, j) reads only its 6 grid
 * neighbours n_0..n_5 (counter-clockwise; clnormals/grid.py, NEIGHBOURS)
 * and sums the corner terms of its triangles (v, n_k, n_k+1) with the same
 * cln_add_corner as vertex_normals_fused uses for the same triangles of
 * grid_to_mesh (the third edge is formed as a_k+1 - a_k rather than from
 * positions, and the order of the sum differs: equal to float32 rounding).
 * A neighbour outside the grid gets the edge a_k = 0, which makes both of
 * its triangles add exactly zero (cln_cross of a zero or a negated edge is
 * exactly 0): that is the boundary rule, since a triangle exists exactly
 * when both its neighbours do.
 * A gather with a fixed order: the same input always gives the same bits.
 *
 * Defines: CLN_WEIGHTING (clnormals.h); CLN_DIAGONAL, 0 "main" (quads split
 * along (i, j)-(i+1, j+1)) or 1 "anti" (along (i, j+1)-(i+1, j));
 * CLN_WRAP_ROWS, CLN_WRAP_COLUMNS, 1 to join the last row (column) to the
 * first (then that axis has >= 3 vertices, checked by the host).
 *
 * Work-items: 2-D ranges (see each kernel); no early return, which would
 * stop PoCL from vectorizing: ids past the grid redo its last row and store
 * the same bits there.  Preconditions: height, width >= 1; coordinates within
 * validate.MAX_COORDINATE.  Degenerate result: (0, 0, 0) for a vertex none
 * of whose triangles has non-zero area (a 1 x 1 or 1 x N grid, collapsed
 * quads); every other vertex gets a unit vector.
 */
#ifndef CLN_WEIGHTING
#error "define CLN_WEIGHTING (0 uniform, 1 area, 2 angle, 3 max)"
#endif
#ifndef CLN_DIAGONAL
#error "define CLN_DIAGONAL (0 main, 1 anti)"
#endif
#ifndef CLN_WRAP_ROWS
#error "define CLN_WRAP_ROWS (0 or 1)"
#endif
#ifndef CLN_WRAP_COLUMNS
#error "define CLN_WRAP_COLUMNS (0 or 1)"
#endif

/* (di, dj) of neighbour k, counter-clockwise seen from +z when x grows with
 * j and y with i; the row offsets are the same for both diagonals */
#define CLN_DI(k) ((k) == 1 || (k) == 2 ? 1 : ((k) == 4 || (k) == 5 ? -1 : 0))
#if CLN_DIAGONAL == 0
#define CLN_DJ(k) ((k) == 0 || (k) == 1 ? 1 : ((k) == 3 || (k) == 4 ? -1 : 0))
#else
#define CLN_DJ(k) ((k) == 0 || (k) == 5 ? 1 : ((k) == 2 || (k) == 3 ? -1 : 0))
#endif

/* The grid index of neighbour k of (i, j), or v where it is outside the grid. */
CLN_INLINE int cln_grid_neighbour(int k, int i, int j, int v, int height, int width)
{
    int ni = i + CLN_DI(k), nj = j + CLN_DJ(k);
#if CLN_WRAP_ROWS
    ni = ni < 0 ? ni + height : (ni >= height ? ni - height : ni);
    bool row_inside = true;
#else
    bool row_inside = ni >= 0 && ni < height;
#endif
#if CLN_WRAP_COLUMNS
    nj = nj < 0 ? nj + width : (nj >= width ? nj - width : nj);
    bool column_inside = true;
#else
    bool column_inside = nj >= 0 && nj < width;
#endif
    return row_inside && column_inside ? ni * width + nj : v;
}

/* Sum the corner terms of the triangles (v, n_k, n_k+1), k = 0..5, given
 * the edges a_k = p(n_k) - p(v) (zero for a neighbour outside the grid) and
 * store normalize(sum) as row v. */
CLN_INLINE void cln_grid_store(const float *ax, const float *ay, const float *az, size_t v, __global float *normals)
{
    float sx = 0.0f, sy = 0.0f, sz = 0.0f;
#pragma unroll
    for (int k = 0; k < 6; ++k) {
        int l = k == 5 ? 0 : k + 1;
#if CLN_WEIGHTING == CLN_AREA
        /* area: the sum of the triangles' c = a_k x a_k+1 (= a_k x e); no
         * third edge needed, ~20% fewer operations here (measured) */
        float cx, cy, cz;
        cln_cross(ax[k], ay[k], az[k], ax[l], ay[l], az[l], &cx, &cy, &cz);
        sx += cx;
        sy += cy;
        sz += cz;
#else
        cln_add_corner(ax[k], ay[k], az[k], ax[l], ay[l], az[l], ax[l] - ax[k], ay[l] - ay[k], az[l] - az[k],
                       &sx, &sy, &sz);
#endif
    }
    cln_store_unit(sx, sy, sz, v, normals);
}

/* The rows above and below row i of the interior kernels, which only see
 * rows whose neighbours exist (a wrapped axis: every row). */
#define CLN_NEIGHBOUR_ROWS(i, height, up, down)                                      \
    size_t up = (i) + 1 < (size_t)(height) ? (i) + 1 : 0;                           \
    size_t down = (i) > 0 ? (i) - 1 : (size_t)(height) - 1;

/* Each input kind has two kernels.  The interior kernel takes the vertices
 * all of whose 6 neighbours exist and are found without wrapping columns:
 * columns 1 .. n_interior of rows row_start .. row_start + n_rows - 1
 * (1 .. H - 2, or every row when rows wrap), in launches whose column
 * counts are multiples of their group width, so that no id needs clamping
 * (the host takes groups of 64 columns, then of 8).  It addresses memory as 64-bit affine
 * functions of the work-item id and has no per-neighbour select: PoCL 3.0
 * then loads packed rows with vector loads and shuffles (a select or 32-bit
 * index arithmetic in an address made it emit gathers, 2x slower; selects
 * on a row-wide condition let LLVM's SLP pass pack x and y into
 * <2 x float>, after which the work-item loop is not vectorized at all:
 * both measured).  The edge kernel takes every other vertex, with the
 * general neighbour rules (wrap included), in one launch: the columns 0
 * and n_interior + 1 .. W - 1 of every row, then (when the interior kernel
 * left them) the interior columns of rows 0 and H - 1.  Both kernels sum the same terms in the same
 * order: a vertex gets the same bits whichever kernel computes it. */

/* grid_normals_interior -- grids of points, interior vertices.
 * Work-items: (column - column_start, row - row_start) over (n_columns,
 * n_rows), within the interior columns 1 .. n_interior.
 * inputs   points   (H * W * 3) float, packed, row-major: vertex (i, j) at
 *                   row i * W + j
 * outputs  normals  (H * W * 3) float, same layout (interior vertices)
 */
__kernel void grid_normals_interior(__global const float *points,
                                    // outputs
                                    __global float *normals,
                                    const int height,
                                    const int width,
                                    const int column_start,
                                    const int row_start)
{
    size_t j = get_global_id(0) + (size_t)column_start, i = get_global_id(1) + (size_t)row_start;
    size_t row_length = (size_t)width;
    size_t v = i * row_length + j;
    CLN_NEIGHBOUR_ROWS(i, height, up, down)
    float px = points[3 * v], py = points[3 * v + 1], pz = points[3 * v + 2];
    float ax[6], ay[6], az[6];
#pragma unroll
    for (int k = 0; k < 6; ++k) {
        size_t row = CLN_DI(k) > 0 ? up : (CLN_DI(k) < 0 ? down : i);
        size_t n = row * row_length + j + CLN_DJ(k);
        ax[k] = points[3 * n] - px;
        ay[k] = points[3 * n + 1] - py;
        az[k] = points[3 * n + 2] - pz;
    }
    cln_grid_store(ax, ay, az, v, normals);
}

/* The vertex of edge work-item g, of n_edge = H * (W - n_interior)
 * + (edge_rows ? 2 n_interior : 0) (ids past the end redo the last): first
 * the edge columns, column-major (edge column c is column 0 for c = 0, else
 * n_interior + c), then the interior columns of row 0 and of row H - 1. */
CLN_INLINE void cln_edge_vertex(int g, int n_edge, int height, int width, int n_interior, int *i, int *j)
{
    g = g < n_edge ? g : n_edge - 1;
    int in_columns = height * (width - n_interior);
    int c = g / height, h = g - in_columns;
    bool on_rows = g >= in_columns;
    *i = on_rows ? (h < n_interior ? 0 : height - 1) : g - c * height;
    *j = on_rows ? 1 + (h < n_interior ? h : h - n_interior) : (c == 0 ? 0 : n_interior + c);
}

/* grid_normals_edges -- grids of points, the vertices the interior kernel
 * leaves.  Work-items: one per edge vertex, g over >= n_edge (see
 * cln_edge_vertex).
 * inputs, outputs as for grid_normals_interior
 */
__kernel void grid_normals_edges(__global const float *points,
                                 // outputs
                                 __global float *normals,
                                 const int height,
                                 const int width,
                                 const int n_interior,
                                 const int n_edge)
{
    int i, j;
    cln_edge_vertex(get_global_id(0), n_edge, height, width, n_interior, &i, &j);
    int v = i * width + j;
    float px = points[3 * v], py = points[3 * v + 1], pz = points[3 * v + 2];
    float ax[6], ay[6], az[6];
#pragma unroll
    for (int k = 0; k < 6; ++k) {
        int n = cln_grid_neighbour(k, i, j, v, height, width);
        ax[k] = points[3 * n] - px; /* n == v outside the grid: exactly 0 */
        ay[k] = points[3 * n + 1] - py;
        az[k] = points[3 * n + 2] - pz;
    }
    cln_grid_store(ax, ay, az, v, normals);
}

/* Heightfields: vertex (i, j) at (j dx, i dy, h[i, j]).  Edges are formed
 * from the offsets and height differences directly, (dj dx, di dy,
 * h_n - h_v), so precision does not fall with the distance from the origin.
 * A wrapped axis is periodic: the neighbour across it is one step away (a
 * tileable terrain).  Same split into interior and edge kernels.
 * inputs   heights  (H * W) float, row-major
 *          dx, dy   > 0, the spacing of columns and rows
 * outputs  normals  (H * W * 3) float, packed, row-major
 */
__kernel void grid_normals_heightfield_interior(__global const float *heights,
                                                // outputs
                                                __global float *normals,
                                                const int height,
                                                const int width,
                                                const int column_start,
                                                const int row_start,
                                                const float dx,
                                                const float dy)
{
    size_t j = get_global_id(0) + (size_t)column_start, i = get_global_id(1) + (size_t)row_start;
    size_t row_length = (size_t)width;
    size_t v = i * row_length + j;
    CLN_NEIGHBOUR_ROWS(i, height, up, down)
    float hv = heights[v];
    float ax[6], ay[6], az[6];
#pragma unroll
    for (int k = 0; k < 6; ++k) {
        size_t row = CLN_DI(k) > 0 ? up : (CLN_DI(k) < 0 ? down : i);
        float h = heights[row * row_length + j + CLN_DJ(k)];
        ax[k] = (float)CLN_DJ(k) * dx;
        ay[k] = (float)CLN_DI(k) * dy;
        /* neighbours k and k + 1 of one row are adjacent in memory; with
         * the same operation on both, LLVM's SLP pass packs the two loads
         * and differences into <2 x float>, after which PoCL 3.0 leaves the
         * work-item loop scalar (2x slower, measured).  -(hv - h) is
         * exactly h - hv, but a different operation for odd k. */
        az[k] = k % 2 ? -(hv - h) : h - hv;
    }
    cln_grid_store(ax, ay, az, v, normals);
}

__kernel void grid_normals_heightfield_edges(__global const float *heights,
                                             // outputs
                                             __global float *normals,
                                             const int height,
                                             const int width,
                                             const int n_interior,
                                             const int n_edge,
                                             const float dx,
                                             const float dy)
{
    int i, j;
    cln_edge_vertex(get_global_id(0), n_edge, height, width, n_interior, &i, &j);
    int v = i * width + j;
    float hv = heights[v];
    float ax[6], ay[6], az[6];
#pragma unroll
    for (int k = 0; k < 6; ++k) {
        int n = cln_grid_neighbour(k, i, j, v, height, width);
        bool inside = n != v; /* a wrapped axis has >= 3 vertices: only a missing neighbour is v */
        ax[k] = inside ? (float)CLN_DJ(k) * dx : 0.0f;
        ay[k] = inside ? (float)CLN_DI(k) * dy : 0.0f;
        az[k] = heights[n] - hv;
    }
    cln_grid_store(ax, ay, az, v, normals);
}
