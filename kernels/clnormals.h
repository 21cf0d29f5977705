/* clnormals.h -- helpers shared by every clnormals kernel (OpenCL C 1.2).
 *
 * The host prepends this file to each kernel source (no -I include path, so
 * the kernel cache key always covers it).  Optional defines, each needed only
 * by the helpers that use it:
 *   CLN_WEIGHTING         0 uniform, 1 area, 2 angle, 3 max (docs/algorithms.md):
 *                         cln_weight_factors, cln_add_corner, cln_corner_terms, cln_add_pair
 *   CLN_PACKED_POSITIONS  1 packed float xyz, 0 float4 rows: CLN_POSITIONS and its loads
 */
#ifndef CLNORMALS_H
#define CLNORMALS_H

/* Helpers are always inlined: a call left in a kernel (clang declines to
 * inline a large helper, e.g. one with cln_atan2_nonneg) stops PoCL 3.0 from
 * vectorizing across work-items. */
#if defined(__clang__)
#define CLN_INLINE inline __attribute__((always_inline))
#else
#define CLN_INLINE inline
#endif

/* fma as the LLVM intrinsic where the compiler is clang (vectorizes on
 * PoCL 3.0, like CLN_SQRT below); OpenCL's fma elsewhere.  Both are exact
 * fused multiply-adds. */
#if defined(__clang__)
#define CLN_FMA(a, b, c) __builtin_fmaf((a), (b), (c))
#else
#define CLN_FMA(a, b, c) fma((a), (b), (c))
#endif

/* The other two vertices of corner c (= f * 3 + k) of the faces ((F * 3)
 * int): its face (v, ahead, behind) seen from its vertex, winding kept. */
CLN_INLINE void cln_corner_neighbours(__global const int *faces, int c, int *ahead, int *behind)
{
    int base = c - c % 3;
    *ahead = faces[base + (c + 1) % 3];
    *behind = faces[base + (c + 2) % 3];
}

/* a * b - c * d with Kahan's algorithm: w = c * d, and its rounding error
 * fma(c, d, -w) taken back out of fma(a, b, -w).  Within ~1.5 ulp, and
 * exactly 0 when (a, b) and (c, d) are the same product (a x a, and a x -a,
 * whatever the compiler contracts elsewhere: the plain a*b - c*d may become
 * fma(a, b, -(c*d)), the rounding error of c*d, not 0).  (Forbidding
 * contraction instead, with #pragma OPENCL FP_CONTRACT OFF, let PoCL 3.0's
 * SLP pass pair the x and y products first, after which no kernel here
 * vectorized across work-items: ~2-4x slower, measured.) */
CLN_INLINE float cln_diff_of_products(float a, float b, float c, float d)
{
    float w = c * d;
    float error = CLN_FMA(c, d, -w);
    return CLN_FMA(a, b, -w) - error;
}

/* c = u x v, exactly 0 when u == v, u == -v, or either is 0; so a face
 * with a repeated point has c = 0 whichever two of its edges are crossed. */
CLN_INLINE void cln_cross(float ux, float uy, float uz, float vx, float vy, float vz, float *cx, float *cy, float *cz)
{
    *cx = cln_diff_of_products(uy, vz, uz, vy);
    *cy = cln_diff_of_products(uz, vx, ux, vz);
    *cz = cln_diff_of_products(ux, vy, uy, vx);
}

/* sqrt as the LLVM intrinsic where the compiler is clang (PoCL, and the AMD
 * and Intel drivers): PoCL 3.0 vectorizes the intrinsic but not its library
 * sqrt.  Both are correctly rounded. */
#if defined(__clang__)
#define CLN_SQRT(x) __builtin_sqrtf(x)
#else
#define CLN_SQRT(x) sqrt(x)
#endif

/* 1 where the compiler is clang targeting x86, whose builtins give the
 * streaming stores (__builtin_nontemporal_store, __builtin_ia32_sfence)
 * that the CPU forms of vertex_normals_clusters and corner_normals_scatter
 * use; else 0. */
#if defined(__clang__) && (defined(__x86_64__) || defined(__i386__))
#define CLN_CLANG_X86 1
#else
#define CLN_CLANG_X86 0
#endif

#define CLN_UNIFORM 0
#define CLN_AREA    1
#define CLN_ANGLE   2
#define CLN_MAX     3

/* (n, 3) float arrays are packed: read them with vload3, never through a
 * float3 pointer (float3 is 16-byte aligned, the array rows are 12 bytes). */
CLN_INLINE float3 cln_load3(size_t row, __global const float *array)
{
    return vload3(row, array);
}

/* The same, by three scalar loads: PoCL 3.0 calls vload3 out of line in
 * kernels it does not vectorize (in the one-shot stream kernel at 2.22M
 * vertices, ~40% of its samples; in the rows kernels ~35%). */
CLN_INLINE float3 cln_load3_scalar(size_t row, __global const float *array)
{
    return (float3)(array[3 * row], array[3 * row + 1], array[3 * row + 2]);
}

CLN_INLINE void cln_store3(float3 value, size_t row, __global float *array)
{
    vstore3(value, row, array);
}

/* Integer min and max written out: PoCL 3.0 calls its builtins out of line
 * in scalar kernels (count_ranks at 2.22M vertices: 35 ms with min(), 22
 * without). */
CLN_INLINE int cln_min(int a, int b)
{
    return a < b ? a : b;
}

CLN_INLINE int cln_max(int a, int b)
{
    return a > b ? a : b;
}

/* The end of a work-item's span of `span` items from `first`, within
 * [0, n): first + span, or n for the last (compared as first < n - span,
 * which does not overflow where first + span would). */
CLN_INLINE int cln_span_end(int first, int span, int n)
{
    return first < n - span ? first + span : n;
}

/* dot(a, b) and length(a) of float3s written out: PoCL 3.0 calls its
 * builtins out of line in scalar kernels (the cluster kernel's). */
CLN_INLINE float cln_dot3(float3 a, float3 b)
{
    return a.x * b.x + a.y * b.y + a.z * b.z;
}

CLN_INLINE float cln_length3(float3 a)
{
    return CLN_SQRT(cln_dot3(a, a));
}

/* select(a, b, c) for float3 with c a vector relational result (each lane
 * -1 for true, 0 for false), as bit masks: PoCL 3.0 calls its vector select
 * out of line in scalar code (those calls and the spills around them were
 * the top of the cluster kernel's angle-weighting profile), and lane-wise
 * ternaries became branches (slower still). */
CLN_INLINE float3 cln_select3(float3 a, float3 b, int3 c)
{
    return as_float3((as_int3(a) & ~c) | (as_int3(b) & c));
}

/* Position arrays come in two layouts, chosen by CLN_PACKED_POSITIONS:
 * 1: (V * 3) packed floats (the caller's array), 0: (V,) float4 (padded
 * internal copy).  CLN_LOAD_XYZ reads one row into three scalars: PoCL 3.0's
 * vectorizer widens scalar code, not float3 maths (2x measured here).  A
 * float4 row is read as floats too: loaded as one float4 (a vector-typed
 * load) it left vertex_normals_fused and vertex_normals_ring unvectorized
 * on a Topology(reorder="rcm"), 38-40 ms at 2.22M against 26-30
 * (tests/test_vectorized.py checks the compiler's remarks). */
#ifdef CLN_PACKED_POSITIONS
#if CLN_PACKED_POSITIONS
#define CLN_POSITIONS __global const float *
#define CLN_POSITION(p, i) cln_load3_scalar((i), (p))
#define CLN_POSITION_ADDRESS(p, i) ((p) + 3 * (i))
/* Each compiler's form: the same loads, but LLVM 14 (PyPI's PoCL 3.0)
 * vectorizes the one-ring and fused kernels best from int offsets (ring
 * 14.6 ms at 2.22M after RCM, 17.1-17.2 from a row pointer), while LLVM 15
 * (Debian 12's PoCL 3.1) pairs the int offsets' loads into 2-lane vectors
 * first, and then left both kernels unvectorized with area weighting, the
 * one-ring one with uniform too ("instruction return type cannot be
 * vectorized"; ring 27.5 ms, 17.3-17.7 from a row pointer). */
#if defined(__clang_major__) && __clang_major__ == 14
#define CLN_LOAD_XYZ(p, i, X, Y, Z) \
    { int o_ = 3 * (i); X = (p)[o_]; Y = (p)[o_ + 1]; Z = (p)[o_ + 2]; }
#else
#define CLN_LOAD_XYZ(p, i, X, Y, Z) \
    { __global const float *r_ = (p) + 3 * (i); X = r_[0]; Y = r_[1]; Z = r_[2]; }
#endif
#else
#define CLN_POSITIONS __global const float4 *
#define CLN_POSITION(p, i) ((p)[(i)].xyz)
#define CLN_POSITION_ADDRESS(p, i) ((p) + (i))
#define CLN_LOAD_XYZ(p, i, X, Y, Z) \
    { __global const float *r_ = (__global const float *)((p) + (i)); X = r_[0]; Y = r_[1]; Z = r_[2]; }
#endif
#endif

/* atan2(y, x) for y >= 0, in [0, pi], branch-free (vectorizes; PoCL's
 * atan2 costs ~20 ns a call here).  Octant reduction to t in [0, 1], then
 * to |t'| <= tan(pi/8), then the odd polynomial of Cephes' atanf (S. L.
 * Moshier, Cephes Math Library 2.2: "relative error 1.9e-7" on IEEE floats).
 * atan2(0, x) = 0 for x >= 0 and pi for x < 0, like atan2; (0, 0) gives 0. */
CLN_INLINE float cln_atan2_nonneg(float y, float x)
{
    float ax = x < 0.0f ? -x : x;                       /* ternaries, not fabs/fmax: */
    float hi = y > ax ? y : ax, lo = y > ax ? ax : y;   /* builtins stop PoCL 3.0's vectorizer */
    float t = hi > 0.0f ? lo / hi : 0.0f;               /* in [0, 1] */
    bool above_pi8 = t > 0.41421356f;                   /* tan(pi/8) */
    float u = above_pi8 ? (t - 1.0f) / (t + 1.0f) : t;
    float z = u * u;
    float r = (((8.05374449538e-2f * z - 1.38776856032e-1f) * z + 1.99777106478e-1f) * z
               - 3.33329491539e-1f) * z * u + u;
    r += above_pi8 ? 0.78539816f : 0.0f;                /* atan(t), t in [0, 1] */
    r = y > ax ? 1.57079633f - r : r;                   /* atan(y / |x|) */
    return x < 0.0f ? 3.14159265f - r : r;
}

/* c = a x b, computed from the face's two shortest edges.  With e = b - a,
 * a x b = a x e = b x e exactly, but in floating point the product of two
 * edges meeting at an acute corner loses ~eps / sin(corner) of direction
 * (a sliver's sharp corner: sin ~ 1e-5 -> ~0.5 degree).  The corner between
 * the two shortest edges has the largest angle (>= 60 degrees), so its
 * error stays ~eps (given exact edges a and b).  Used by face_normals.cl,
 * which computes each face once; in the fused kernel it measured ~1.4x
 * slower on PoCL, so that kernel keeps the plain product. */
CLN_INLINE void cln_stable_cross(float ax, float ay, float az, float bx, float by, float bz,
                             float *cx, float *cy, float *cz)
{
    float ex = bx - ax, ey = by - ay, ez = bz - az;
    float aa = ax * ax + ay * ay + az * az;
    float bb = bx * bx + by * by + bz * bz;
    float ee = ex * ex + ey * ey + ez * ez;
    bool a_longest = aa >= bb && aa >= ee;   /* use b x e */
    bool b_longest = !a_longest && bb >= ee; /* use a x e */
    float ux = a_longest ? bx : ax, uy = a_longest ? by : ay, uz = a_longest ? bz : az;
    bool use_e = a_longest || b_longest;     /* else e is longest: a x b */
    float vx = use_e ? ex : bx, vy = use_e ? ey : by, vz = use_e ? ez : bz;
    cln_cross(ux, uy, uz, vx, vy, vz, cx, cy, cz);
}

#ifdef CLN_WEIGHTING /* the weighting helpers: only kernels that weight corners define it */
/* A kernel parameter that only the weightings with per-corner weights
 * (angle, max) have: the others take no weights buffer at all. */
#if CLN_WEIGHTING == CLN_ANGLE || CLN_WEIGHTING == CLN_MAX
#define CLN_CORNER_WEIGHTS_PARAMETER(declaration) declaration,
#else
#define CLN_CORNER_WEIGHTS_PARAMETER(declaration)
#endif

/* The weight of a corner as two factors, w n_f = (c * first) * second,
 * ordered so that no factor overflows (c * first has magnitude <= 1 for
 * every weighting but area).  c = a x b for the corner's edges
 * a = p[k+1] - p[k], b = p[k+2] - p[k]; cc = c . c; inv_len_c = 1 / |c|,
 * or 0 when the corner does not count (cc < FLT_MIN: zero-area, or |c|
 * below ~1e-19, where 1 / |c| could be Inf once denormals flush).
 *   uniform  n_f
 *   area     c = 2 A_f n_f      (the factor 2 does not change a direction)
 *   angle    theta n_f, theta = atan2(|a x b|, a . b)
 *   max      sin(theta) / (|a| |b|) n_f = c / (|a|^2 |b|^2)
 * A zero-area corner gets first = 0 (area: c itself is 0): it adds exactly
 * zero for every weighting.  The area weighting uses neither cc nor
 * inv_len_c, so a caller that only needs it pays for no square root. */
CLN_INLINE void cln_weight_factors(float ax, float ay, float az, float bx, float by, float bz,
                               float cc, float inv_len_c, float *first, float *second)
{
#if CLN_WEIGHTING == CLN_AREA
    *first = 1.0f;
    *second = 1.0f;
#elif CLN_WEIGHTING == CLN_UNIFORM
    *first = inv_len_c;
    *second = 1.0f;
#elif CLN_WEIGHTING == CLN_ANGLE
    *first = inv_len_c;
    *second = cln_atan2_nonneg(cc * inv_len_c, ax * bx + ay * by + az * bz);
#elif CLN_WEIGHTING == CLN_MAX
    /* c / (|a|^2 |b|^2) = (c / (|a| |b|)) / (|a| |b|), and 1 / (|a| |b|)
     * kept finite (below 1e-30 the corner adds nothing).  |a| |b| as one
     * root of |a|^2 |b|^2, which stays below 2^124 for accepted coordinates
     * (two roots let PoCL's SLP pass pair them and block vectorization);
     * where |a|^2 |b|^2 underflows (|a| |b| < ~1e-19) the corner adds nothing */
    float ab = CLN_SQRT((ax * ax + ay * ay + az * az) * (bx * bx + by * by + bz * bz));
    float inv_ab = ab > 1e-30f ? 1.0f / ab : 0.0f;
    *first = inv_len_c > 0.0f ? inv_ab : 0.0f;
    *second = inv_ab;
#else
#error "CLN_WEIGHTING must be 0 (uniform), 1 (area), 2 (angle) or 3 (max)"
#endif
}

/* 1 / |c| from cc = c . c, or 0 for a corner that does not count (see
 * cln_weight_factors). */
CLN_INLINE float cln_inv_length(float cc)
{
    return cc >= FLT_MIN ? 1.0f / CLN_SQRT(cc) : 0.0f;
}

/* Add w * n_f to (*sx, *sy, *sz) for the corner whose two edges are
 * a = p[k+1] - p[k] and b = p[k+2] - p[k], given also the third edge
 * e = p[k+2] - p[k+1] (weights: cln_weight_factors).  c = a x e (= a x b;
 * e costs three subtractions and keeps the product's error the same for
 * every rotation of the face); exactly 0 for a face with a repeated point
 * (see cln_cross).
 * Scalar, branch-free and call-free on purpose: PoCL 3.0 vectorizes neither
 * float3 maths nor library calls nor branches.  Accuracy: c loses
 * ~eps / sin(theta) of direction when the corner angle theta is tiny (a
 * sliver's sharp corner); face_normals.cl avoids that with
 * cln_stable_cross.  Precondition: |c|^2 fits a float, i.e. edges within
 * ~[1e-9, 1e9] (validate.MAX_COORDINATE); a smaller face counts as zero-area. */
CLN_INLINE void cln_add_corner(float ax, float ay, float az, float bx, float by, float bz, float ex, float ey, float ez,
                           float *sx, float *sy, float *sz)
{
    /* the plain product of this corner's edges: cln_stable_cross would make
     * slivers exact but costs ~1.4x here, on every mesh (see its comment) */
    float cx, cy, cz;
    cln_cross(ax, ay, az, ex, ey, ez, &cx, &cy, &cz);
    float cc = cx * cx + cy * cy + cz * cz;
    float first, second;
    cln_weight_factors(ax, ay, az, bx, by, bz, cc, cln_inv_length(cc), &first, &second);
    *sx += (cx * first) * second;
    *sy += (cy * first) * second;
    *sz += (cz * first) * second;
}

/* The two terms of a corner that crease rules need: its weighted normal
 * u = w n_f (as cln_add_corner adds it) and the unit normal n = n_f (zero
 * for a corner that does not count).  Edges a, b, e as for cln_add_corner. */
CLN_INLINE void cln_corner_terms(float ax, float ay, float az, float bx, float by, float bz, float ex, float ey, float ez,
                             float *ux, float *uy, float *uz, float *nx, float *ny, float *nz)
{
    float cx, cy, cz;
    cln_cross(ax, ay, az, ex, ey, ez, &cx, &cy, &cz);
    float cc = cx * cx + cy * cy + cz * cz;
    float inv_len_c = cln_inv_length(cc);
    float first, second;
    cln_weight_factors(ax, ay, az, bx, by, bz, cc, inv_len_c, &first, &second);
    *ux = (cx * first) * second;
    *uy = (cy * first) * second;
    *uz = (cz * first) * second;
    *nx = cx * inv_len_c;
    *ny = cy * inv_len_c;
    *nz = cz * inv_len_c;
}

#if CLN_WEIGHTING == CLN_ANGLE || CLN_WEIGHTING == CLN_MAX
/* The three corner weights of the face (p0, p1, p2), whose cross product
 * has length len_c: the angle theta_k, or sin(theta_k) / (|a| |b|), at
 * corner k (a = p[k+1] - p[k], b = p[k+2] - p[k]).  The caller zeroes them
 * for a zero-area face. */
CLN_INLINE float3 cln_face_corner_weights(float3 p0, float3 p1, float3 p2, float len_c)
{
    float3 e01 = p1 - p0, e12 = p2 - p1, e20 = p0 - p2;
#if CLN_WEIGHTING == CLN_ANGLE
    /* |a x b| = |c| at every corner */
    return (float3)(cln_atan2_nonneg(len_c, -dot(e01, e20)),
                    cln_atan2_nonneg(len_c, -dot(e12, e01)),
                    cln_atan2_nonneg(len_c, -dot(e20, e12)));
#else
    float l01 = cln_length3(e01), l12 = cln_length3(e12), l20 = cln_length3(e20);
    float3 ab = (float3)(l01 * l20, l12 * l01, l20 * l12);
    /* (|c| / ab) / ab: no overflow; ab under 1e-30 (edges < ~1e-15) adds nothing */
    return cln_select3((float3)(0.0f), ((float3)(len_c) / ab) / ab, ab > 1e-30f);
#endif
}
#endif

#ifdef CLN_PACKED_POSITIONS
/* Add w n_f of the face (v, j, k) around p_v = (px, py, pz) to s: the
 * fused kernels' form of a corner, from the slot pair (j, k). */
CLN_INLINE void cln_add_pair(CLN_POSITIONS positions, int j, int k, float px, float py, float pz, float *sx, float *sy,
                             float *sz)
{
    float jx, jy, jz, kx, ky, kz;
    CLN_LOAD_XYZ(positions, j, jx, jy, jz);
    CLN_LOAD_XYZ(positions, k, kx, ky, kz);
    cln_add_corner(jx - px, jy - py, jz - pz, kx - px, ky - py, kz - pz, kx - jx, ky - jy, kz - jz, sx, sy, sz);
}
#endif
#endif /* CLN_WEIGHTING */

/* Replace s by normalize(s), or (0, 0, 0) when s is zero.  When |s|^2 would
 * leave [1e-30, 1e30], s is first scaled by 2^100 or 2^-100 (exact): any
 * float32 sum, subnormal to FLT_MAX, then has |s|^2 in [3e-30, 2e17]; a sum
 * with a NaN or Inf component gives (0, 0, 0).  Selects only, no
 * branch and no library call, so that PoCL 3.0 can vectorize it. */
CLN_INLINE void cln_normalize(float *sx, float *sy, float *sz)
{
    float x = *sx, y = *sy, z = *sz;
    float d = x * x + y * y + z * z;
    float f = d < 1e-30f ? 0x1p100f : (d > 1e30f ? 0x1p-100f : 1.0f);
    x *= f;
    y *= f;
    z *= f;
    d = x * x + y * y + z * z;
    float r = d > 0.0f ? 1.0f / CLN_SQRT(d) : 0.0f;
    /* a non-finite sum (NaN or Inf in a device frame, which is not checked
     * on the host) gives a zero row: no NaN ever leaves a kernel */
    int finite = d <= FLT_MAX;
    *sx = finite ? x * r : 0.0f;
    *sy = finite ? y * r : 0.0f;
    *sz = finite ? z * r : 0.0f;
}

/* float3 form of cln_normalize. */
CLN_INLINE float3 cln_safe_normalize(float3 s)
{
    float x = s.x, y = s.y, z = s.z;
    cln_normalize(&x, &y, &z);
    return (float3)(x, y, z);
}

/* Store normalize(s) (or zero) as row `row` of a packed (n, 3) array. */
CLN_INLINE void cln_store_unit(float sx, float sy, float sz, size_t row, __global float *array)
{
    cln_normalize(&sx, &sy, &sz);
    array[3 * row] = sx;
    array[3 * row + 1] = sy;
    array[3 * row + 2] = sz;
}

#endif /* CLNORMALS_H */
