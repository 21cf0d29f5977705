/* approximate -- per-vertex normals without adjacency (docs/algorithms.md): the
 * sphere approximation and the transform of normals by a matrix.
 * Defines: none.
 */

/* sphere_normals -- n = sign * normalize(p - center).
 * One work-item per vertex (global size may exceed n_vertices).
 * inputs   positions  (V * 3) float, packed
 *          center     the sphere's center
 *          signs      (V,) char, +1 or -1 per vertex (use_signs != 0), or
 *                     ignored
 * outputs  normals    (V * 3) float, packed: unit rows; (0, 0, 0) for a
 *                     vertex at the center
 */
__kernel void sphere_normals(__global const float *positions,
                             __global const char *signs,
                             // outputs
                             __global float *normals,
                             const float cx,
                             const float cy,
                             const float cz,
                             const int use_signs,
                             const int n_vertices)
{
    int id = get_global_id(0);
    int v = id < n_vertices ? id : n_vertices - 1;
    float sign = use_signs ? (float)signs[v] : 1.0f;
    float x = sign * (positions[3 * v] - cx);
    float y = sign * (positions[3 * v + 1] - cy);
    float z = sign * (positions[3 * v + 2] - cz);
    cln_store_unit(x, y, z, v, normals);
}

/* transform_normals -- n' = normalize(C_k n), with C_k = det(M_k) M_k^-T the
 * cofactor matrix of instance k's 3x3 part (computed on the host, float64
 * then rounded): the normals the transformed mesh itself would have.
 * Work-items: (vertex, instance) over (>= n_vertices, n_instances).
 * inputs   normals    (V * 3) float, packed, shared by every instance when
 *                     normals_per_instance == 0, else (K * V * 3)
 *          cofactors  (K * 9) float, row-major 3x3 per instance
 * outputs  result     (K * V * 3) float, packed: unit rows, or (0, 0, 0)
 *                     where C_k n = 0 (a zero normal, a singular matrix)
 */
__kernel void transform_normals(__global const float *normals,
                                __global const float *cofactors,
                                // outputs
                                __global float *result,
                                const int normals_per_instance,
                                const int n_vertices)
{
    int id = get_global_id(0), k = get_global_id(1);
    size_t v = id < n_vertices ? id : n_vertices - 1;
    size_t row = (size_t)k * n_vertices + v;
    size_t source = normals_per_instance ? row : v;
    float x = normals[3 * source], y = normals[3 * source + 1], z = normals[3 * source + 2];
    __global const float *c = cofactors + 9 * k;
    float tx = c[0] * x + c[1] * y + c[2] * z;
    float ty = c[3] * x + c[4] * y + c[5] * z;
    float tz = c[6] * x + c[7] * y + c[8] * z;
    cln_store_unit(tx, ty, tz, row, result);
}
