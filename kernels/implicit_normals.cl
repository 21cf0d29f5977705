/* implicit_normals -- the normalized gradient of a user's implicit surface
 * f(p) = 0 at each vertex (docs/algorithms.md).  The host generates, between the
 * header and this file, the functions
 *   float  cln_implicit_f(float3 p, __constant float *cln_params)
 *   float3 cln_implicit_grad(float3 p, __constant float *cln_params)
 * from the user's expressions (their parameters become local constants
 * read from cln_params); with no gradient expression given, the generated
 * gradient is central differences of f with step `step` (CLN_CENTRAL_DIFFERENCES).
 *
 * One work-item per vertex (global size may exceed n_vertices).
 * inputs   positions  (V * 3) float, packed
 *          params     the parameters' values, in the generated order
 *          step       central-difference step (> 0)
 * outputs  normals    (V * 3) float: unit rows; (0, 0, 0) where the gradient
 *                     is zero or not finite (f undefined there)
 */
__kernel void implicit_normals(__global const float *positions,
                               __constant float *params,
                               // outputs
                               __global float *normals,
                               const float step,
                               const int n_vertices)
{
    int id = get_global_id(0);
    int v = id < n_vertices ? id : n_vertices - 1;
    float3 p = (float3)(positions[3 * v], positions[3 * v + 1], positions[3 * v + 2]);
    float3 g = cln_implicit_grad(p, params, step);
    bool finite = isfinite(g.x) && isfinite(g.y) && isfinite(g.z);
    cln_store_unit(finite ? g.x : 0.0f, finite ? g.y : 0.0f, finite ? g.z : 0.0f, v, normals);
}
