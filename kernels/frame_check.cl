/* frame_check -- rows of a device frame that the kernels cannot take as
 * given (docs/algorithms.md, "Scale and offset"): device frames are not
 * checked or scaled on the host, and such a row makes its neighbours' sums
 * non-finite, which the kernels write as zero rows (cln_normalize).
 * Defines: none.
 */

/* count_unsafe_rows -- count the rows with a non-finite value or one beyond
 * 2^29 in magnitude (validate.SAFE_MAGNITUDE).
 * One work-item per row (global size may exceed n_rows).
 * inputs   values   (n_rows * columns) float, packed
 * outputs  count    one int, incremented once per such row; the caller
 *                   zeroes it first.  Integer atomics: the count does not
 *                   depend on the order, and no atomic runs for a good row.
 */
__kernel void count_unsafe_rows(__global const float *values,
                                // outputs
                                __global int *count,
                                const int columns,
                                const int n_rows)
{
    int row = get_global_id(0);
    if (row >= n_rows)
        return;
    int unsafe = 0;
    for (int c = 0; c < columns; ++c)
        unsafe |= !(fabs(values[(size_t)row * columns + c]) <= 0x1p29f); /* NaN fails too */
    if (unsafe)
        atomic_inc(count);
}
