/* concavity_signs -- per vertex, the parity of the mesh crossings of the
 * open segment from the vertex to a center (docs/algorithms.md), decided exactly.
 *
 * Points are quantized by the host to integers (clnormals/concavity.py:
 * a grid of 2^19 steps, |differences| < 2^19), so every predicate below is
 * an exact int64 determinant (|value| < 2^62).  Ties are broken by symbolic perturbation:
 * the segment's end B is moved by (e, e^2, e^3) for an infinitesimal e, its
 * start A an infinitesimal step towards B.  A test that is exactly 0 takes
 * the sign of the first non-zero perturbation term; an edge collinear with
 * A falls back to the order of its two vertex indices.  Every edge test is
 * antisymmetric in the edge's direction, so on a consistently wound mesh a
 * segment through an edge or a vertex is counted exactly once, for the
 * same input always the same way: no randomness.
 * Defines: none.
 */

CLN_INLINE int cln_sign(long x)
{
    return (x > 0) - (x < 0);
}

/* sign of (x, y, z) . (e, e^2, e^3): the first non-zero component's sign */
CLN_INLINE int cln_perturbed_sign(long x, long y, long z)
{
    return x != 0 ? cln_sign(x) : (y != 0 ? cln_sign(y) : cln_sign(z));
}

/* Whether the open segment a -> b crosses the triangle (p, q, r) with vertex
 * indices (ip, iq, ir); coordinates are exact integers. */
CLN_INLINE int cln_segment_crosses(long ax, long ay, long az, long bx, long by, long bz,
                                   long px, long py, long pz, long qx, long qy, long qz,
                                   long rx, long ry, long rz, int ip, int iq, int ir)
{
    /* triangle normal N = (q - p) x (r - p) */
    long ux = qx - px, uy = qy - py, uz = qz - pz, vx = rx - px, vy = ry - py, vz = rz - pz;
    long nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
    int side_b = cln_sign((bx - px) * nx + (by - py) * ny + (bz - pz) * nz);
    side_b = side_b != 0 ? side_b : cln_perturbed_sign(nx, ny, nz);
    int side_a = cln_sign((ax - px) * nx + (ay - py) * ny + (az - pz) * nz);
    side_a = side_a != 0 ? side_a : side_b; /* a nudged towards b */
    /* a zero-area triangle (N = 0) gives side_b = 0: never crossed */
    bool across = side_b != 0 && side_a != side_b;
    /* the line a -> b against each directed edge: (b - a) . ((i - a) x (j - a)) */
    long dx = bx - ax, dy = by - ay, dz = bz - az;
    long ex[3] = {px - ax, qx - ax, rx - ax};
    long ey[3] = {py - ay, qy - ay, ry - ay};
    long ez[3] = {pz - az, qz - az, rz - az};
    int index[3] = {ip, iq, ir};
    int signs[3];
#pragma unroll
    for (int k = 0; k < 3; ++k) {
        int l = k == 2 ? 0 : k + 1;
        long cx = ey[k] * ez[l] - ez[k] * ey[l];
        long cy = ez[k] * ex[l] - ex[k] * ez[l];
        long cz = ex[k] * ey[l] - ey[k] * ex[l];
        int s = cln_sign(dx * cx + dy * cy + dz * cz);
        s = s != 0 ? s : cln_perturbed_sign(cx, cy, cz);
        signs[k] = s != 0 ? s : (index[k] < index[l] ? 1 : -1);
    }
    return across && signs[0] == signs[1] && signs[1] == signs[2];
}

/* concavity_signs -- one work-item per vertex v (global size may exceed
 * n_vertices); every face is tested (brute force, V x F tests).
 * inputs   points    (V * 3) int, quantized vertex positions
 *          corners   (F * 9) int, quantized positions of each face's corners
 *          faces     (F * 3) int, vertex indices (faces at v are skipped:
 *                    the segment is open at v)
 *          center    quantized (cx, cy, cz)
 *          inside    1 if the center is inside the solid (host: the parity
 *                    of a ray from it), else 0
 * outputs  signs     (V,) char: +1 where the segment's start enters the
 *                    solid (inside XOR odd crossings), else -1
 */
__kernel void concavity_signs(__global const int *points,
                              __global const int *corners,
                              __global const int *faces,
                              // outputs
                              __global char *signs,
                              const int cx,
                              const int cy,
                              const int cz,
                              const int inside,
                              const int n_faces,
                              const int n_vertices)
{
    int id = get_global_id(0);
    int v = id < n_vertices ? id : n_vertices - 1;
    long ax = points[3 * v], ay = points[3 * v + 1], az = points[3 * v + 2];
    int crossings = 0;
    for (int f = 0; f < n_faces; ++f) {
        __global const int *c = corners + 9 * f;
        int ip = faces[3 * f], iq = faces[3 * f + 1], ir = faces[3 * f + 2];
        bool at_v = ip == v || iq == v || ir == v;
        int hit = cln_segment_crosses(ax, ay, az, cx, cy, cz, c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8],
                                      ip, iq, ir);
        crossings += at_v ? 0 : hit;
    }
    signs[v] = ((crossings & 1) != 0) != (inside != 0) ? 1 : -1;
}
