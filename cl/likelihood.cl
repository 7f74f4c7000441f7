/* likelihood.cl -- per-particle sums of point costs for the observation model (eq. 7-11).
 *
 * For particle p and point i, cost_i = min(base_i, min over the NPARTS parts q whose area of
 * interest holds M_q(x_p) y_i of d_q^2) (eq. 7, 9; see mdcad/likelihood/reference.py for how
 * eq. 8-11 are read). The host turns the sums into log p(y | x) = -sum / (2 sigma^2).
 *
 * Compile-time constants (-D, see mdcad/likelihood/kernels.py):
 *   NPARTS        number of parts scored, 1..9
 *   PART_CLASSES  4 bits per part slot q at bit 4q: its class (feature bits of shape.h)
 *   VEC           points per vector (16 on CPUs)
 *   BLOCK         vectors held in registers while the parts loop runs, 1..4
 *   CHUNK_VECS    vectors per chunk (one work-item per particle and chunk), a multiple of BLOCK
 *   RSQRT_NEWTON, SKIP_EMPTY  see shape.h
 *
 * NDRange: global (n_chunks, m_pad), local (1, L), m_pad a multiple of L; work-items with
 * p >= m return at once. Any L the device allows works; there are no barriers.
 *
 * Arguments:
 *   pts         (4 * nvec * VEC) float, four planes of nvec vectors: x, y, z of the points
 *               minus the frame origin o (metres), then the base cost of each point,
 *               <= alpha^2 (units of d^2); padding points have base 0 so they add exactly 0
 *   xf          (>= m * NPARTS) float16: M_q(x_p) rows 0-2 row-major (rotation, then the
 *               translation in metres, already moved to the origin o: t' = t + R o; lanes
 *               12-15 unused), part slot q of particle p at p * NPARTS + q
 *   shape       (NPARTS) float16: the part constants of shape.h, slot order
 *   out         (n_chunks * m_pad) float: out[c * m_pad + p] = sum of cost_i over chunk c
 *   m           number of particles; m_pad the row stride of out
 *   nvec        number of point vectors, a multiple of BLOCK
 */
#include "shape.h"

#ifndef NPARTS
#error "NPARTS must be defined"
#endif
#ifndef PART_CLASSES
#define PART_CLASSES 0xfffffffffUL
#endif
#ifndef BLOCK
#define BLOCK 3
#endif
#ifndef CHUNK_VECS
#define CHUNK_VECS 48
#endif

/* The class of part slot q in a set of 4-bit classes; SLOT_CLASS: in PART_CLASSES. */
#define CLASS_OF(classes, q) ((int)(((ulong)(classes) >> (4 * (q))) & 15UL))
#define SLOT_CLASS(q) CLASS_OF(PART_CLASSES, q)

#if BLOCK == 1
#define FOR_BLOCK(F) F(0)
#elif BLOCK == 2
#define FOR_BLOCK(F) F(0) F(1)
#elif BLOCK == 3
#define FOR_BLOCK(F) F(0) F(1) F(2)
#elif BLOCK == 4
#define FOR_BLOCK(F) F(0) F(1) F(2) F(3)
#else
#error "BLOCK must be 1..4"
#endif

#define DECL(b) floatV x##b, y##b, z##b, c##b;
#define LOAD(b) x##b = px[v + b]; y##b = py[v + b]; z##b = pz[v + b]; c##b = base[v + b];
#define SUM(b) acc += c##b;

/* One part slot q against the BLOCK vectors in registers: its 12 transform numbers and
 * 16 shape constants are loaded once per block. UPD_q carries the slot index as a literal
 * so that SLOT_CLASS(q) folds at compile time. */
#define SLOT(q)                                  \
    if ((q) < NPARTS) {                          \
        const float16 T = PART_XF(q);            \
        const float16 S = shape[q];              \
        FOR_BLOCK(UPD_##q)                       \
    }

#define UPD_0(b) c##b = part_update(x##b, y##b, z##b, c##b, T, S, SLOT_CLASS(0));
#define UPD_1(b) c##b = part_update(x##b, y##b, z##b, c##b, T, S, SLOT_CLASS(1));
#define UPD_2(b) c##b = part_update(x##b, y##b, z##b, c##b, T, S, SLOT_CLASS(2));
#define UPD_3(b) c##b = part_update(x##b, y##b, z##b, c##b, T, S, SLOT_CLASS(3));
#define UPD_4(b) c##b = part_update(x##b, y##b, z##b, c##b, T, S, SLOT_CLASS(4));
#define UPD_5(b) c##b = part_update(x##b, y##b, z##b, c##b, T, S, SLOT_CLASS(5));
#define UPD_6(b) c##b = part_update(x##b, y##b, z##b, c##b, T, S, SLOT_CLASS(6));
#define UPD_7(b) c##b = part_update(x##b, y##b, z##b, c##b, T, S, SLOT_CLASS(7));
#define UPD_8(b) c##b = part_update(x##b, y##b, z##b, c##b, T, S, SLOT_CLASS(8));

/* The sum over the VEC lanes of a vector. */
static inline float lane_sum(const floatV acc)
{
#if VEC == 1
    return acc;
#else
#if VEC == 16
    const float8 h8 = acc.lo + acc.hi;
#elif VEC == 8
    const float8 h8 = acc;
#endif
#if VEC >= 8
    const float4 h4 = h8.lo + h8.hi;
#elif VEC == 4
    const float4 h4 = acc;
#endif
#if VEC >= 4
    const float2 h2 = h4.lo + h4.hi;
#else
    const float2 h2 = acc;
#endif
    return h2.x + h2.y;
#endif
}

/* The chunk's points against the NPARTS slots, PART_XF(q) giving slot q's transform. */
#define CHUNK_SUM(out_index)                                                        \
    const int v0 = c * CHUNK_VECS;                                                  \
    const int v1 = (v0 + CHUNK_VECS < nvec) ? v0 + CHUNK_VECS : nvec;               \
    floatV acc = (floatV)(0.0f);                                                    \
    for (int v = v0; v < v1; v += BLOCK) {                                          \
        FOR_BLOCK(DECL)                                                             \
        FOR_BLOCK(LOAD)                                                             \
        /* parts in the outer loop (compile-time count): eq. (9) keeps the smallest d^2 */ \
        SLOT(0) SLOT(1) SLOT(2) SLOT(3) SLOT(4) SLOT(5) SLOT(6) SLOT(7) SLOT(8)     \
        FOR_BLOCK(SUM)                                                              \
    }                                                                               \
    out[out_index] = lane_sum(acc);

/* Every kernel's start: the point planes, this work-item's chunk c and particle p (padding
 * particles p >= m return at once). */
#define WORK_ITEM                                               \
    __global const floatV *restrict px = pts;                   \
    __global const floatV *restrict py = pts + nvec;            \
    __global const floatV *restrict pz = pts + 2 * nvec;        \
    __global const floatV *restrict base = pts + 3 * nvec;      \
    const int c = get_global_id(0);                             \
    const int p = get_global_id(1);                             \
    if (p >= m)                                                 \
        return;

#define PART_XF(q) xf[p * NPARTS + (q)]
__kernel void point_cost_sums(__global const floatV *restrict pts, __global const float16 *restrict xf,
                              __global const float16 *restrict shape, __global float *restrict out,
                              const int m, const int m_pad, const int nvec)
{
    WORK_ITEM
    CHUNK_SUM(c * m_pad + p)
}
#undef PART_XF

#if NPARTS <= 2
/* limb_cost_sums: the same sums for one limb partition (its upper part, and the lower part
 * when NPARTS == 2), with M_q(x_p) built here from the particle's four limb angles instead
 * of read from the host: the torso is fixed while a limb is annealed, so only the angles
 * change from particle to particle. The same chain as mdcad.model.kinematics
 * (limb_world_to_part): upper part -> world U = R_t Ry(-flex) Rx(s abd) R0 Rz(s twist),
 * lower part U Ry(e * bend) at the middle joint root + l_up U e_z; M_q = its inverse.
 *
 * ang: float4s; ang[0..2] = (row i of R_t, root_i - o_i) (the root joint relative to the
 * frame origin o), ang[3] = (s, e, l_up, 0) with s the side (-1 right, +1 left) and e the
 * hinge sign (+1 elbow, -1 knee); ang[4 + 2p], ang[5 + 2p] = the cosines and sines of
 * particle p's angles (flex, abd, twist, bend): the host computes them, so that a work-item
 * does no trigonometry (on a CPU a scalar sin or cos per work-item costs about as much as
 * scoring a limb's few hundred points). */
/* T0 (and T1 when NPARTS == 2): M_q of the limb's parts for the particle's angles (cosines
 * ca, sines sa), from the limb's rows r0..r2 (R_t, root - o) and lc = (s, e, l_up, -). */
#define LIMB_TRANSFORMS(r0, r1, r2, lc, ca, sa)                                              \
    const float s = lc.x;                                                                    \
    const float cb = ca.x, sb = -sa.x;                                                       \
    const float cg = ca.y, sg = s * sa.y;                                                    \
    const float cd = ca.z, sd = s * sa.z;                                                    \
    /* columns of Ry(-flex) Rx(s abd) R0, then of L = that Rz(s twist) */                    \
    const float3 B0 = (float3)(cb, 0.0f, -sb);                                               \
    const float3 B1 = (float3)(-sb * sg, -cg, -cb * sg);                                     \
    const float3 B2 = (float3)(-sb * cg, sg, -cb * cg);                                      \
    const float3 L0 = B0 * cd + B1 * sd, L1 = B1 * cd - B0 * sd, L2 = B2;                    \
    /* columns of U = R_t L */                                                               \
    const float3 U0 = RT_TIMES(r0, r1, r2, L0), U1 = RT_TIMES(r0, r1, r2, L1),               \
                 U2 = RT_TIMES(r0, r1, r2, L2);                                              \
    const float3 root = (float3)(r0.w, r1.w, r2.w);                                          \
    /* M = [U^T, -U^T root]: its rows are U's columns */                                     \
    const float16 T0 = (float16)(U0, -DOT3(U0, root), U1, -DOT3(U1, root), U2, -DOT3(U2, root), \
                                 0.0f, 0.0f, 0.0f, 0.0f);                                    \
    LOWER_TRANSFORM(lc, ca, sa)

#define RT_TIMES(r0, r1, r2, v) (float3)(r0.x * (v).x + r0.y * (v).y + r0.z * (v).z, \
                                         r1.x * (v).x + r1.y * (v).y + r1.z * (v).z, \
                                         r2.x * (v).x + r2.y * (v).y + r2.z * (v).z)
#define DOT3(u, v) ((u).x * (v).x + (u).y * (v).y + (u).z * (v).z)
#if NPARTS == 2
#define LOWER_TRANSFORM(lc, ca, sa)                                                          \
    const float ce = ca.w, se = lc.y * sa.w;                                                 \
    const float3 D0 = U0 * ce - U2 * se, D2 = U0 * se + U2 * ce;                             \
    const float3 mid = root + U2 * lc.z;                                                     \
    const float16 T1 = (float16)(D0, -DOT3(D0, mid), U1, -DOT3(U1, mid), D2, -DOT3(D2, mid), \
                                 0.0f, 0.0f, 0.0f, 0.0f);
#else
#define LOWER_TRANSFORM(lc, ca, sa) const float16 T1 = T0;
#endif

#define PART_XF(q) ((q) == 0 ? T0 : T1)
__kernel void limb_cost_sums(__global const floatV *restrict pts, __global const float4 *restrict ang,
                             __global const float16 *restrict shape, __global float *restrict out,
                             const int m, const int m_pad, const int nvec)
{
    WORK_ITEM
    const float4 r0 = ang[0], r1 = ang[1], r2 = ang[2], lc = ang[3], ca = ang[4 + 2 * p], sa = ang[5 + 2 * p];
    LIMB_TRANSFORMS(r0, r1, r2, lc, ca, sa)
    CHUNK_SUM(c * m_pad + p)
}

/* limbs_cost_sums: limb_cost_sums for several limbs at once (one launch per annealing layer
 * for limbs whose parts have the same classes): global id 2 is the limb l. Each limb has
 * its own points, a range of the shared planes, and its own part constants and angles.
 *
 * pts_all     the four planes of nvec_all vectors; limb l's points are vectors
 *             start_l .. start_l + nvec_l - 1 of each plane (nvec_l a multiple of BLOCK)
 * ang_all     five float4s per limb at 5 l: limb_cost_sums' four rows, then
 *             (start_l, nvec_l, 0, 0); then the cosines and sines of the angles of
 *             particle p of limb l at 5 nl + 2 (l m + p) and the float4 after (nl = global
 *             size 2)
 * shape_all   NPARTS float16s per limb at NPARTS l
 * out         out[(l * n_chunks + c) * m_pad + p], n_chunks = global size 0
 * (the range row's third lane is the limb's kind for limbs2_cost_sums below, 0 here) */
#define LIMBS_ARGS                                                                           \
    __global const floatV *restrict pts_all, __global const float4 *restrict ang_all,        \
        __global const float16 *restrict shape_all, __global float *restrict out, const int m, \
        const int m_pad, const int nvec_all
/* limb l's points, constants and transforms (range: its row (start_l, nvec_l, kind_l, 0)) */
#define LIMBS_ITEM                                                                           \
    const int l = get_global_id(2);                                                          \
    __global const float4 *restrict ang = ang_all + 5 * l;                                   \
    const float4 range = ang[4];                                                             \
    const int start = (int)range.x, nvec = (int)range.y;                                     \
    __global const floatV *restrict px = pts_all + start;                                    \
    __global const floatV *restrict py = pts_all + nvec_all + start;                         \
    __global const floatV *restrict pz = pts_all + 2 * nvec_all + start;                     \
    __global const floatV *restrict base = pts_all + 3 * nvec_all + start;                   \
    __global const float16 *restrict shape = shape_all + NPARTS * l;                         \
    const int c = get_global_id(0);                                                          \
    const int p = get_global_id(1);                                                          \
    if (p >= m)                                                                              \
        return;                                                                              \
    const float4 r0 = ang[0], r1 = ang[1], r2 = ang[2], lc = ang[3];                         \
    const int pa = 5 * (int)get_global_size(2) + 2 * (l * m + p);                            \
    const float4 ca = ang_all[pa], sa = ang_all[pa + 1];                                     \
    LIMB_TRANSFORMS(r0, r1, r2, lc, ca, sa)

__kernel void limbs_cost_sums(LIMBS_ARGS)
{
    LIMBS_ITEM
    CHUNK_SUM((l * (int)get_global_size(0) + c) * m_pad + p)
}

#ifdef PART_CLASSES_B
/* limbs2_cost_sums: limbs_cost_sums for limbs of two kinds in one launch (the arms and the
 * legs, whose parts differ in class): limb l's parts have the classes PART_CLASSES where its
 * range row says kind 0 and PART_CLASSES_B where it says 1. Each branch is compiled for its
 * classes (SLOT_CLASS is redefined between them); a work-item takes one of them throughout. */
__kernel void limbs2_cost_sums(LIMBS_ARGS)
{
    LIMBS_ITEM
    if (range.z == 0.0f) {
        CHUNK_SUM((l * (int)get_global_size(0) + c) * m_pad + p)
    } else {
#undef SLOT_CLASS
#define SLOT_CLASS(q) CLASS_OF(PART_CLASSES_B, q)
        CHUNK_SUM((l * (int)get_global_size(0) + c) * m_pad + p)
#undef SLOT_CLASS
#define SLOT_CLASS(q) CLASS_OF(PART_CLASSES, q)
    }
}
#endif
#undef PART_XF
#undef LOWER_TRANSFORM
#undef DOT3
#undef RT_TIMES
#endif

/* torso_cost_sums: the same sums for the torso partition: slot 0 is the torso, slots 1..NPARTS-1
 * parts that ride rigidly on it (fixed transforms C_q relative to the torso frame, so that
 * M_q = C_q M_torso); M_torso(x_p) built here from the particle's six torso DOF, as
 * mdcad.model.kinematics.torso_world_to_part: R = Rz(yaw) Ry(pitch) Rx(roll), M = [R^T, -R^T p].
 *
 * ang: float4s; ang[3 (q - 1) + i] = row i of C_q (q = 1..NPARTS-1; rotation, translation);
 * then per particle three float4s at 3 (NPARTS - 1) + 3 p: (p - o, cos yaw), (sin yaw, cos pitch,
 * sin pitch, cos roll), (sin roll, 0, 0, 0); p is the pelvis relative to the frame origin o
 * (metres); the host computes the cosines and sines (no trigonometry per work-item). */
#define PART_XF(q) Tq[(q) < NPARTS ? (q) : 0]
__kernel void torso_cost_sums(__global const floatV *restrict pts, __global const float4 *restrict ang,
                              __global const float16 *restrict shape, __global float *restrict out,
                              const int m, const int m_pad, const int nvec)
{
    WORK_ITEM
    const int pa = 3 * (NPARTS - 1) + 3 * p;
    const float4 a = ang[pa], b = ang[pa + 1];
    const float cy = a.w, sy = b.x, cp = b.y, sp = b.z, cr = b.w, sr = ang[pa + 2].x;
    /* rows of R^T = columns of R */
    const float3 W0 = (float3)(cy * cp, sy * cp, -sp);
    const float3 W1 = (float3)(cy * sp * sr - sy * cr, sy * sp * sr + cy * cr, cp * sr);
    const float3 W2 = (float3)(cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr);
    const float3 d = a.xyz;
    const float3 t = (float3)(-(W0.x * d.x + W0.y * d.y + W0.z * d.z), -(W1.x * d.x + W1.y * d.y + W1.z * d.z),
                              -(W2.x * d.x + W2.y * d.y + W2.z * d.z));
    float16 Tq[NPARTS];
    Tq[0] = (float16)(W0, t.x, W1, t.y, W2, t.z, 0.0f, 0.0f, 0.0f, 0.0f);
    for (int q = 1; q < NPARTS; ++q) {
        const float4 c0 = ang[3 * (q - 1)], c1 = ang[3 * (q - 1) + 1], c2 = ang[3 * (q - 1) + 2];
        /* C_q M_torso: rotation rows C_row R^T, translation C_row . t + C_t */
#define CROW(r) (float4)(r.x * W0 + r.y * W1 + r.z * W2, r.x * t.x + r.y * t.y + r.z * t.z + r.w)
        Tq[q] = (float16)(CROW(c0), CROW(c1), CROW(c2), 0.0f, 0.0f, 0.0f, 0.0f);
#undef CROW
    }
    CHUNK_SUM(c * m_pad + p)
}
#undef PART_XF
