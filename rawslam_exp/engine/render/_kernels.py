"""numba kernels of the fast CPU rasterizer (forward and hand-written backward).

All kernels are dtype-generic (float32 / float64). Constants come in as arrays of the data dtype so that
float32 arithmetic stays float32 (a Python float literal would promote it to float64 in numba).
Conventions are those of ``reference.py``; the step names follow it.

Layout of the per-Gaussian projection record ``p2d`` (N, 7): u, v, conic a, b, c, camera z, radius;
``ext`` (N, 2): half-widths of the alpha ≥ threshold ellipse (−1: the Gaussian never reaches it).

What makes the compositing loops fast (checked in numba's asm output and timed on a 2-core AVX2 AMD EPYC):
each (tile, Gaussian) pair visits only the pixel centres inside its alpha ≥ threshold ellipse's bounding box
(:func:`_span_box`), in fixed-width lane windows (one or two of 8 per row; in the forward one of 16 on a `znver5`
target); the lane loop has a fixed trip count, compares only at the float width (the lane mask too:
:func:`_lane_limit`), reads nothing but one flat per-pixel state array (indexed with unsigned integers, so
numba emits no negative-index wraparound), uses a range-reduced polynomial exp in the data dtype (nothing in
a float32 lane loop may promote to float64: numba turns float32 ∘ int into float64, which halves the vector
width), selects instead of branches, stores unconditionally (a select between a new
and the just-loaded value becomes a masked store, slow on AMD), keeps gradient sums in per-lane accumulators
(one horizontal reduction per pair, not per window), and the kernels use ``error_model="numpy"`` (the default
Python error model puts a zero-divisor branch before every division, which alone stopped the backward loop
vectorising).

The per-Gaussian projection maths (``project_fwd`` and the pose rows of ``project_bwd_pose``) runs 32 Gaussians
at a time (:func:`_project_block`, :func:`_pose_rows_block`): gathered into one small scratch array, every
expression in a lane loop of fixed trip count, read and written at constant offsets. One Gaussian at a time,
LLVM left the ~300 operations scalar (its remarks: array bounds it could not identify, or, with the map in
structure-of-arrays form, too many runtime alias checks between the arrays); in blocks it runs them 8 lanes
wide, with no ``fastmath``, so each lane computes what the scalar code computed, bit for bit, in about half the
time (``bench kernels``: 0.54× and 0.52×, 2026-12-25).
"""
from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, prange, types
from numba.extending import intrinsic

TILE = 16
TILE_PIX = TILE * TILE
# error_model="numpy" everywhere: numba's default inserts a zero-divisor check (to raise
# ZeroDivisionError) before every division, and that branch stops LLVM vectorising the lane loops.
# Value-safe fast-math: reassociation and contraction (needed to vectorise the reductions), but no
# 'nnan'/'ninf', so the threshold and stop comparisons keep their IEEE meaning.
FM = {"nsz", "arcp", "contract", "afn", "reassoc"}

# indices into the constants array `cst`
C_HALF, C_EPS2D, C_NEAR, C_THREE, C_RCLAMP, C_ONE, C_TWO, C_AMAX, C_TSTOP, C_THR, C_ZERO, C_TILE, \
    C_TILEM1, C_MARGIN_REL, C_MARGIN_ABS, C_EXPMIN, C_LOG2E, C_LN2, C_E3, C_E4, C_E5, C_E6, C_E7, C_E8, \
    C_LN2LO, C_ILIM = range(26)
N_CONST = 26


def make_consts(alpha_threshold: float, dtype) -> np.ndarray:
    c = np.zeros(N_CONST, dtype=dtype)
    c[C_HALF], c[C_EPS2D], c[C_NEAR], c[C_THREE], c[C_RCLAMP] = 0.5, 0.3, 0.01, 3.0, 0.01
    c[C_ONE], c[C_TWO], c[C_AMAX], c[C_TSTOP], c[C_THR] = 1.0, 2.0, 0.99, 1e-4, alpha_threshold
    c[C_ZERO], c[C_TILE], c[C_TILEM1] = 0.0, TILE, TILE - 1
    # the alpha >= threshold ellipse is enlarged by this much before it picks the pixels to visit; the exact
    # test runs per pixel, so the margin only has to cover rounding of the span computation
    c[C_MARGIN_REL], c[C_MARGIN_ABS] = 1e-3, 1e-2
    c[C_EXPMIN] = -30.0
    # ln 2 split in two (Cody–Waite): 0.693359375 has 8 significant bits, so k·ln2_hi is exact for |k| < 2^15
    c[C_LOG2E], c[C_LN2], c[C_LN2LO] = 1.0 / math.log(2.0), 0.693359375, math.log(2.0) - 0.693359375
    for k, idx in zip(range(3, 9), (C_E3, C_E4, C_E5, C_E6, C_E7, C_E8)):
        c[idx] = 1.0 / math.factorial(k)                # Taylor coefficients of exp in the data dtype
    c[C_ILIM] = 2.0 ** 30                               # |x| bound of _floor_int / _ceil_int (int32, exact)
    return c


@intrinsic
def _to_i32(typingctx, x):
    """Float → int32, truncating (LLVM ``fptosi``; vectorises, unlike numba's int(), which goes to int64)."""
    if not isinstance(x, types.Float):
        return None

    def codegen(context, builder, signature, args):
        return builder.fptosi(args[0], ir.IntType(32))
    return types.int32(x), codegen


@intrinsic
def _i32_to_float(typingctx, k, like):
    """int32 → the float type of ``like`` (numba would promote int32 with float32 to float64)."""
    if not (k == types.int32 and isinstance(like, types.Float)):
        return None

    def codegen(context, builder, signature, args):
        return builder.sitofp(args[0], context.get_value_type(like))
    return like(k, like), codegen


@intrinsic
def _pow2_i32(typingctx, k, like):
    """2**k in the float type of ``like`` by writing the exponent bits (k within the normal range)."""
    if not (k == types.int32 and isinstance(like, types.Float)):
        return None
    bits, mant, bias = (32, 23, 127) if like == types.float32 else (64, 52, 1023)

    def codegen(context, builder, signature, args):
        it = ir.IntType(bits)
        e = builder.add(builder.sext(args[0], it) if bits > 32 else args[0], ir.Constant(it, bias))
        return builder.bitcast(builder.shl(e, ir.Constant(it, mant)), context.get_value_type(like))
    return like(k, like), codegen


@njit(inline="always", fastmath=FM, error_model="numpy")
def _exp(x, lo, cst):
    """exp for x ≤ 0 in the data dtype, vectorisable: exp(x) = 2^k·p(r), k = round(x/ln 2), r = x − k·ln 2,
    p the degree-8 Taylor polynomial (|r| ≤ ln2/2: truncation error < 3e-10, so float32 results are
    within a few ulp of exp and float64 within 3e-10 relative).

    x is clamped to ≥ lo (−30; exp(−30) ≈ 1e-13 is far below any alpha threshold). All arithmetic stays in
    the data dtype: an earlier version's ``one / 64`` (float32 / int) promoted the whole float32 lane loop
    to float64, which halved its vector width.
    """
    x = max(x, lo)
    k = _to_i32(x * cst[C_LOG2E] - cst[C_HALF])      # round to nearest for x ≤ 0 (truncation of y − ½)
    kf = _i32_to_float(k, x)
    r = (x - kf * cst[C_LN2]) - kf * cst[C_LN2LO]     # Cody–Waite: kf·ln2_hi is exact (8-bit ln2_hi)
    p = cst[C_E8]
    p = cst[C_E7] + r * p
    p = cst[C_E6] + r * p
    p = cst[C_E5] + r * p
    p = cst[C_E4] + r * p
    p = cst[C_E3] + r * p
    p = cst[C_HALF] + r * p
    p = cst[C_ONE] + r * p
    p = cst[C_ONE] + r * p
    return p * _pow2_i32(k, x)


@njit(inline="always", fastmath=FM, error_model="numpy")
def _floor_int(x, cst):
    """floor(x) as an integer, for x clamped to ±2^30 (callers clamp the result into a tile, so the clamp
    changes nothing). ``math.floor`` on a float32 is a call to libm's ``floorf``; in the compositing loops a
    call makes every vector register caller-saved, so the loop constants were spilled and reloaded around the
    four calls of each (tile, Gaussian) pair. Truncation, then one step down where it rounded up: exact."""
    lim = cst[C_ILIM]
    x = min(max(x, -lim), lim)
    k = _to_i32(x)
    return k - 1 if _i32_to_float(k, x) > x else k


@njit(inline="always", fastmath=FM, error_model="numpy")
def _ceil_int(x, cst):
    """ceil(x) as an integer, for x clamped to ±2^30 (as :func:`_floor_int`)."""
    lim = cst[C_ILIM]
    x = min(max(x, -lim), lim)
    k = _to_i32(x)
    return k + 1 if _i32_to_float(k, x) < x else k


@njit(inline="always", error_model="numpy")
def _unit_quat(quats, i):
    """Gaussian i's quaternion norm and the normalised (w, x, y, z): the quaternions are stored unnormalised."""
    qw, qx, qy, qz = quats[i, 0], quats[i, 1], quats[i, 2], quats[i, 3]
    qn = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    return qn, qw / qn, qx / qn, qy / qn, qz / qn


@njit(inline="always", error_model="numpy")
def _quat_rotation(qw, qx, qy, qz, one, two):
    """The rotation matrix of a unit quaternion, row-major (r00, r01, …, r22)."""
    return (one - two * (qy * qy + qz * qz), two * (qx * qy - qw * qz), two * (qx * qz + qw * qy),
            two * (qx * qy + qw * qz), one - two * (qx * qx + qz * qz), two * (qy * qz - qw * qx),
            two * (qx * qz - qw * qy), two * (qy * qz + qw * qx), one - two * (qx * qx + qy * qy))


# the block kernels' input rows (each GAUSSIAN_BLOCK long): mean 3, raw quaternion 4, scale 3
_G_M, _G_Q, _G_S = 0, 3, 7
# project_fwd's rows after them: what the scalar pass takes: u, v, conic a, b, c, z, 3·sqrt(λ_max), near (1/0),
# det > 0 (1/0)
_P_U, _P_V, _P_CA, _P_CB, _P_CC, _P_Z, _P_R3, _P_NEAR, _P_DET = 10, 11, 12, 13, 14, 15, 16, 17, 18
_P_ROWS = 19
#: Gaussians per block of the projection kernels' lane loops (:func:`_project_block`, :func:`_pose_rows_block`)
GAUSSIAN_BLOCK = 32


@njit(inline="always")
def _at(lane, r):
    """Index of ``lane`` in row ``r`` of a block scratch array (a constant offset: GAUSSIAN_BLOCK is compiled in)."""
    return np.uint64(r * GAUSSIAN_BLOCK) + lane


@njit(inline="always", error_model="numpy")
def _unit_rotation(qw, qx, qy, qz, one, two):
    """The rotation matrix (row-major) of an unnormalised quaternion: :func:`_unit_quat`'s normalisation, then
    :func:`_quat_rotation` (the block kernels' lanes)."""
    qn = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    return _quat_rotation(qw / qn, qx / qn, qy / qn, qz / qn, one, two)


@njit(inline="always", error_model="numpy")
def _lane_inputs(sc, li, W, one, two):
    """Lane ``li`` of a block (input rows _G_M, _G_Q, _G_S): its mean, the camera-frame point W·m + t (``W`` the
    rows of w2c[:3] as a 12-tuple, each sum left to right), the rotation of its quaternion and its scale."""
    m0, m1, m2 = sc[_at(li, _G_M)], sc[_at(li, _G_M + 1)], sc[_at(li, _G_M + 2)]
    px = W[0] * m0 + W[1] * m1 + W[2] * m2 + W[3]
    py = W[4] * m0 + W[5] * m1 + W[6] * m2 + W[7]
    pz = W[8] * m0 + W[9] * m1 + W[10] * m2 + W[11]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = _unit_rotation(
        sc[_at(li, _G_Q)], sc[_at(li, _G_Q + 1)], sc[_at(li, _G_Q + 2)], sc[_at(li, _G_Q + 3)], one, two)
    # one flat tuple: a nested one broke numba's parfor array analysis (an assertion) inside the prange
    return (m0, m1, m2, px, py, pz, r00, r01, r02, r10, r11, r12, r20, r21, r22,
            sc[_at(li, _G_S)], sc[_at(li, _G_S + 1)], sc[_at(li, _G_S + 2)])


@njit(inline="always")
def _gather_inputs(sc, li, g, means, quats, scales):
    """Gaussian g's mean, quaternion and scale into lane ``li`` of a block's input rows."""
    for k in range(3):
        sc[_at(li, _G_M + k)] = means[g, k]
        sc[_at(li, _G_S + k)] = scales[g, k]
    for k in range(4):
        sc[_at(li, _G_Q + k)] = quats[g, k]


@njit(inline="always")
def _w2c_rows(w2c):
    """w2c[:3] as a 12-tuple, row-major (what :func:`_lane_inputs` takes)."""
    return (w2c[0, 0], w2c[0, 1], w2c[0, 2], w2c[0, 3], w2c[1, 0], w2c[1, 1], w2c[1, 2], w2c[1, 3],
            w2c[2, 0], w2c[2, 1], w2c[2, 2], w2c[2, 3])


@njit(parallel=True, cache=True, error_model="numpy")
def project_fwd(means, quats, scales, opac, w2c, cam, width, height, cst, p2d, rect, visible, ext):
    """quat_scale_to_covar + world_to_cam + persp_proj + conic/radius + visibility + tile rectangle, and
    the alpha ≥ threshold extent (``ellipse_extent``) in the same pass.

    GAUSSIAN_BLOCK Gaussians at a time: their floating-point part for all lanes at once (:func:`_project_block`,
    vectorised by LLVM as :func:`_pose_rows_block` is), then per Gaussian the tests, the integer rounding and the
    stores (:func:`_project_store`), and the extent (its ``log`` is a libm call, which would stop the lane loop
    vectorising). The outputs are those of the one-Gaussian-at-a-time loop it replaced bit for bit (``bench
    kernels --against 2812a77``); that loop returned early behind the near plane and for det ≤ 0, and its
    scalar code ran about twice as long."""
    n = means.shape[0]
    tw = (width + TILE - 1) // TILE
    th = (height + TILE - 1) // TILE
    n_chunks = min(n, 64)
    for ch in prange(n_chunks):
        sc = np.empty(_P_ROWS * GAUSSIAN_BLOCK, means.dtype)
        lo, hi = ch * n // n_chunks, (ch + 1) * n // n_chunks
        for b0 in range(lo, hi, GAUSSIAN_BLOCK):
            nb = min(GAUSSIAN_BLOCK, hi - b0)
            for lane in range(GAUSSIAN_BLOCK):
                li = np.uint64(lane)
                g = b0 + lane if lane < nb else b0
                _gather_inputs(sc, li, g, means, quats, scales)
            _project_block(sc, w2c, cam, cst)
            for lane in range(nb):
                i = b0 + lane
                _project_store(i, sc, np.uint64(lane), cam, cst, p2d, rect, visible, tw, th)
                _extent_one(i, p2d, opac, visible, cst, ext)


@njit(inline="always", error_model="numpy")
def _project_block(sc, w2c, cam, cst):
    """The floating-point part of the projection for the GAUSSIAN_BLOCK Gaussians in ``sc``: world to camera, the
    rotation of the normalised quaternion, M = R_wc·Rq·S, the perspective Jacobian with persp_proj's clamp,
    cov2d = (J M)(J M)ᵀ + ε, its conic and 3·sqrt of its larger eigenvalue, every lane through the same
    expressions (no ``fastmath``: nothing contracted or reordered). A lane behind the near plane or with det ≤ 0
    may compute NaN or inf; its flag (near, det) drops it in :func:`_project_store`."""
    fx, fy, cx, cy = cam[0], cam[1], cam[2], cam[3]
    lxp, lxn, lyp, lyn = cam[4], cam[5], cam[6], cam[7]
    one, two, zero = cst[C_ONE], cst[C_TWO], cst[C_ZERO]
    near, eps2d, half, rclamp, three = cst[C_NEAR], cst[C_EPS2D], cst[C_HALF], cst[C_RCLAMP], cst[C_THREE]
    W = _w2c_rows(w2c)
    W00, W01, W02, _, W10, W11, W12, _, W20, W21, W22, _ = W
    for lane in range(GAUSSIAN_BLOCK):
        li = np.uint64(lane)
        (_, _, _, px, py, pz, r00, r01, r02, r10, r11, r12, r20, r21, r22,
         s0, s1, s2) = _lane_inputs(sc, li, W, one, two)
        # M = R_wc Rq S  (camera-frame factor of Σ_c = M Mᵀ)
        M00 = (W00 * r00 + W01 * r10 + W02 * r20) * s0
        M01 = (W00 * r01 + W01 * r11 + W02 * r21) * s1
        M02 = (W00 * r02 + W01 * r12 + W02 * r22) * s2
        M10 = (W10 * r00 + W11 * r10 + W12 * r20) * s0
        M11 = (W10 * r01 + W11 * r11 + W12 * r21) * s1
        M12 = (W10 * r02 + W11 * r12 + W12 * r22) * s2
        M20 = (W20 * r00 + W21 * r10 + W22 * r20) * s0
        M21 = (W20 * r01 + W21 * r11 + W22 * r21) * s1
        M22 = (W20 * r02 + W21 * r12 + W22 * r22) * s2
        rz = one / pz
        rz2 = rz * rz
        tx = pz * min(max(px * rz, -lxn), lxp)
        ty = pz * min(max(py * rz, -lyn), lyp)
        j00, j02 = fx * rz, -fx * tx * rz2
        j11, j12 = fy * rz, -fy * ty * rz2
        # rows of J M (2×3), then cov2d = (J M)(J M)ᵀ
        a0 = j00 * M00 + j02 * M20
        a1 = j00 * M01 + j02 * M21
        a2 = j00 * M02 + j02 * M22
        b0 = j11 * M10 + j12 * M20
        b1 = j11 * M11 + j12 * M21
        b2 = j11 * M12 + j12 * M22
        A = a0 * a0 + a1 * a1 + a2 * a2 + eps2d
        B = a0 * b0 + a1 * b1 + a2 * b2
        C = b0 * b0 + b1 * b1 + b2 * b2 + eps2d
        det = A * C - B * B
        m = half * (A + C)
        v1 = m + math.sqrt(max(m * m - det, rclamp))
        sc[_at(li, _P_R3)] = three * math.sqrt(v1)
        sc[_at(li, _P_U)] = fx * px * rz + cx
        sc[_at(li, _P_V)] = fy * py * rz + cy
        sc[_at(li, _P_CA)] = C / det
        sc[_at(li, _P_CB)] = -B / det
        sc[_at(li, _P_CC)] = A / det
        sc[_at(li, _P_Z)] = pz
        sc[_at(li, _P_NEAR)] = one if pz > near else zero
        sc[_at(li, _P_DET)] = one if det > zero else zero


@njit(inline="always", error_model="numpy")
def _project_store(i, sc, li, cam, cst, p2d, rect, visible, tw, th):
    """Gaussian i's record from lane ``li`` of a :func:`_project_block`: not visible with zero rows unless it is
    in front of the near plane, its cov2d has det > 0, its integer radius is positive and its square reaches the
    image; then the record and its tile rectangle."""
    wf, hf = cam[8], cam[9]
    zero = cst[C_ZERO]
    visible[i] = False
    rect[i, 0] = 0
    rect[i, 1] = 0
    rect[i, 2] = 0
    rect[i, 3] = 0
    for k in range(7):
        p2d[i, k] = zero
    if not (sc[_at(li, _P_NEAR)] != zero):
        return
    if not (sc[_at(li, _P_DET)] != zero):
        return
    r3 = sc[_at(li, _P_R3)]
    # _ceil_int, not math.ceil (a libm call), within its bound; math.ceil beyond it and for NaN
    p2d[i, 6] = _ceil_int(r3, cst) if r3 < cst[C_ILIM] else math.ceil(r3)
    r = p2d[i, 6]
    u = sc[_at(li, _P_U)]
    v = sc[_at(li, _P_V)]
    if not (r > zero and u + r > zero and u - r < wf and v + r > zero and v - r < hf):
        p2d[i, 6] = zero
        return
    visible[i] = True
    p2d[i, 0] = u
    p2d[i, 1] = v
    p2d[i, 2] = sc[_at(li, _P_CA)]
    p2d[i, 3] = sc[_at(li, _P_CB)]
    p2d[i, 4] = sc[_at(li, _P_CC)]
    p2d[i, 5] = sc[_at(li, _P_Z)]
    # _floor_int, not math.floor (a libm call per use): the results are clamped to the tile grid
    rect[i, 0] = min(max(_floor_int((u - r) / cst[C_TILE], cst), 0), tw)
    rect[i, 1] = min(max(_floor_int((u + r + cst[C_TILEM1]) / cst[C_TILE], cst), 0), tw)
    rect[i, 2] = min(max(_floor_int((v - r) / cst[C_TILE], cst), 0), th)
    rect[i, 3] = min(max(_floor_int((v + r + cst[C_TILEM1]) / cst[C_TILE], cst), 0), th)


@njit(cache=True, error_model="numpy")
def radix_argsort(keys, n_passes):
    """Stable LSD radix argsort of unsigned integer keys, 11 bits per pass (ties keep index order, as a
    stable comparison sort would). ~8× faster than numba's mergesort argsort at 10k keys."""
    n = keys.shape[0]
    idx = np.arange(n)
    tmp = np.empty(n, np.int64)
    mask = np.uint64(2047)
    for p in range(n_passes):
        shift = np.uint64(11 * p)
        cnt = np.zeros(2049, np.int64)
        for j in range(n):
            cnt[((keys[idx[j]] >> shift) & mask) + 1] += 1
        for d in range(2048):
            cnt[d + 1] += cnt[d]
        for j in range(n):
            d = (keys[idx[j]] >> shift) & mask
            tmp[cnt[d]] = idx[j]
            cnt[d] += 1
        idx, tmp = tmp, idx
    return idx


@njit(cache=True, error_model="numpy")
def isect_tiles(p2d, rect, visible, zbits, n_passes, n_tiles, tw):
    """Depth sort (stable radix sort of the camera-z bit patterns, which order like the positive
    floats they encode) and counting sort by tile.

    Returns tile_offsets (n_tiles+1), tile_gids (pairs; each tile's ids front to back), and the
    Gaussian-major map g_offsets (N+1), g_pairs (pairs) used to reduce per-pair gradients without atomics.
    """
    n = p2d.shape[0]
    nvis = 0
    for i in range(n):
        if visible[i]:
            nvis += 1
    ids = np.empty(nvis, np.int64)
    keys = np.empty(nvis, np.uint64)
    k = 0
    for i in range(n):
        if visible[i]:
            ids[k] = i
            keys[k] = zbits[i]
            k += 1
    order = ids[radix_argsort(keys, n_passes)]
    counts = np.zeros(n_tiles + 1, np.int64)
    g_offsets = np.zeros(n + 1, np.int64)
    for i in range(n):
        c = (rect[i, 1] - rect[i, 0]) * (rect[i, 3] - rect[i, 2]) if visible[i] else 0
        g_offsets[i + 1] = g_offsets[i] + c
        for ty in range(rect[i, 2], rect[i, 3]):
            for tx in range(rect[i, 0], rect[i, 1]):
                counts[ty * tw + tx + 1] += 1
    tile_offsets = np.cumsum(counts)
    n_pairs = tile_offsets[n_tiles]
    cursor = tile_offsets[:n_tiles].copy()
    tile_gids = np.empty(n_pairs, np.int64)
    g_pairs = np.empty(n_pairs, np.int64)
    for j in range(nvis):
        g = order[j]
        q = g_offsets[g]
        for ty in range(rect[g, 2], rect[g, 3]):
            for tx in range(rect[g, 0], rect[g, 1]):
                t = ty * tw + tx
                p = cursor[t]
                cursor[t] = p + 1
                tile_gids[p] = g
                g_pairs[q] = p
                q += 1
    return tile_offsets, tile_gids, g_offsets, g_pairs


@njit(inline="always", error_model="numpy")
def _extent_one(g, p2d, opac, visible, cst, ext):
    """Half-widths (x, y) of Gaussian g's alpha ≥ threshold ellipse, aΔx² + 2bΔxΔy + cΔy² ≤ r2 with
    r2 = 2·ln(o/threshold), slightly enlarged to cover rounding; (−1, −1) when it never reaches the
    threshold. Computed once per Gaussian, not per (tile, Gaussian) pair."""
    one, thr = cst[C_ONE], cst[C_THR]
    o = opac[g]
    if not (visible[g] and o >= thr):
        ext[g, 0] = -one
        ext[g, 1] = -one
        return
    a, b, c = p2d[g, 2], p2d[g, 3], p2d[g, 4]
    r2 = cst[C_TWO] * math.log(o / thr) * (one + cst[C_MARGIN_REL]) + cst[C_MARGIN_ABS]
    det = a * c - b * b
    ext[g, 0] = math.sqrt(r2 * c / det)
    ext[g, 1] = math.sqrt(r2 * a / det)


@njit(parallel=True, cache=True, error_model="numpy")
def ellipse_extent(p2d, opac, visible, cst, ext):
    """``_extent_one`` for every Gaussian (project_fwd does this itself; kept for callers of the steps)."""
    for g in prange(p2d.shape[0]):
        _extent_one(g, p2d, opac, visible, cst, ext)


@njit(inline="always", fastmath=FM, error_model="numpy")
def _span_box(mx, my, hx, hy, x0, x1, y0, y1, cst):
    """The pixels of the tile whose centres lie in the (margin-enlarged) bounding box of the alpha ≥ threshold
    ellipse, [mx ± hx] × [my ± hy] (:func:`_extent_one`): rows [ya, yb], columns [xa, xb] (empty when ya > yb
    or xa > xb).

    The compositing loops cover each row's [xa, xb] with lane windows starting at xa (one or two of 8 lanes;
    in the forward on a `znver5` target one of 16, :func:`forward_lanes`): a fixed trip count vectorises with no
    remainder loop, lanes past xb are masked, and the exact per-pixel alpha test does the rest. One box per
    (tile, Gaussian) instead of a span per row: the per-row square root and divisions cost more than they save.

    Pixel centres are the integer coordinates (``coords``), so the rows are ceil(my − hy) … floor(my + hy) and
    the last column floor(mx + hx): a pixel outside fails the alpha test (the margin of ``ext`` is far above the
    rounding of the test), so the outputs are what the wider floor/ceil box gave, bit for bit, with 22–24 %
    fewer windows on ``bench slam``'s tracking renders. The first column stays floor(mx − hx): the
    windows start there, and a pixel's dx (a float induction from the window's start) is only known to round
    the same way from the same start.
    """
    ya = max(_ceil_int(my - hy, cst), y0)
    yb = min(_floor_int(my + hy, cst), y1 - 1)
    xa = max(_floor_int(mx - hx, cst), x0)
    xb = min(_floor_int(mx + hx, cst), x1 - 1)
    if xb < xa:
        return 1, 0, 1, 0
    return ya, yb, xa, xb


# row offsets of the flat per-pixel state arrays; unsigned so that indexing never takes numba's
# negative-index wraparound path (which blocks vectorisation). Rows are padded by 8 so that a window
# starting near the end of a tile row stays inside its own state row.
SROW = TILE_PIX + 8
_U = np.uint64(SROW)
_U2, _U3, _U4, _U5, _U6 = (np.uint64(k * SROW) for k in range(2, 7))
_M255 = np.uint64(TILE_PIX - 1)


#: numba CPU names where raster_fwd's 16-lane window was measured faster (`docs/benchmarks.md`, "The forward's
#: lane width"). Not on other AVX-512 targets: LLVM's Intel tunings prefer 256-bit vectors, so 16 lanes would be
#: two registers per window, the shape that took 1.32× as long with AVX2 code; `znver4`'s 512-bit units are
#: double-pumped and unmeasured.
FWD_16_LANE_CPUS = ("znver5",)


def forward_lanes(cpu_name: str | None = None, cpu_features: str | None = None) -> int:
    """Lanes of raster_fwd's float32 window: 16 on a compile target in :data:`FWD_16_LANE_CPUS` with AVX-512F (one
    512-bit register), else 8 (one AVX2 register). The target is numba's (``NUMBA_CPU_NAME`` /
    ``NUMBA_CPU_FEATURES`` if set, else the host's, as numba reads them), so the width matches the code it is
    compiled into; numba's on-disk cache keys kernels by CPU name and features, so a cache compiled with one
    width is not loaded for the other.

    Why a width per target: on this project's `znver5` VM the 16-lane window took raster_fwd 0.76× as long, and
    with AVX2-only code for the same host 1.32× as long (two registers per window, and most rows need only one
    8-pixel window). The outputs are the same bit for bit either way (see raster_fwd)."""
    from llvmlite import binding as ll
    from numba.core import codegen, config

    if cpu_name is None:
        cpu_name = config.CPU_NAME or ll.get_host_cpu_name()     # CPUCodegen._get_host_cpu_name
    if cpu_features is None:                                      # CPUCodegen._get_host_cpu_features
        cpu_features = config.CPU_FEATURES if config.CPU_FEATURES is not None else codegen.get_host_cpu_features()
    flags = {tok[1:]: tok[0] == "+" for tok in cpu_features.split(",") if tok[:1] in "+-" and len(tok) > 1}
    return 16 if cpu_name in FWD_16_LANE_CPUS and flags.get("avx512f", False) else 8


def forward_layout(lanes: int) -> tuple:
    """raster_fwd's state row length (the tile's pixels padded by one window) and its row offsets 1–6."""
    row = TILE_PIX + lanes
    return (row, *(np.uint64(k * row) for k in range(1, 7)))


FWD_LANES = forward_lanes()
FROW, _F, _F2, _F3, _F4, _F5, _F6 = forward_layout(FWD_LANES)


@njit(inline="always", error_model="numpy")
def _lane_limit(lim, like):
    """The last lane of a window inside the box, as a float of ``like``'s type, for the lane mask
    ``lane <= limit`` (lanes and limits are small integers, exact in either float type).

    Why a float compare: the int64 compare of the lane index made LLVM pack every mask of the window loop to
    16-bit lanes and back (raster_fwd's float32 window loop: 124 instructions, 108 with this); with all compares
    at the float width the masks stay as the compares produce them. The mask is the same either way."""
    return _i32_to_float(np.int32(lim), like)


@njit(inline="always", fastmath=FM, error_model="numpy")
def _fwd_window(st, base, dx, limf, lanes, o, a, b, cyy, dy, c0, c1, c2, z, kf, cst):
    """One window of raster_fwd's compositing: ``lanes`` pixels of a row from state index ``base``, the first
    at ``dx − 1`` from the Gaussian's centre; lanes past ``limf`` (the last lane in the box, as a float) are masked
    (their stores leave the state as it was). ``lanes`` is a constant at each call site, so the loop has a fixed
    trip count."""
    one, zero, nhalf = cst[C_ONE], cst[C_ZERO], -cst[C_HALF]
    thr, amax, tstop, emin = cst[C_THR], cst[C_AMAX], cst[C_TSTOP], cst[C_EXPMIN]
    lf = -one
    for l in range(lanes):
        li = np.uint64(l)
        i = base + li
        dx -= one
        lf += one                           # the lane index as a float (exact: small integers)
        inwin = lf <= limf                  # lane pixel x <= xb (see _lane_limit)
        power = nhalf * (a * dx * dx + cyy) - b * dx * dy
        al = min(amax, o * _exp(power, emin, cst))
        T = st[i]
        ncv = st[i + _F6]
        tT = T * (one - al)
        ok = inwin & (power <= zero) & (al >= thr) & (T > zero)
        stop = ok & (tT < tstop)
        add = ok & (tT >= tstop)
        w = al * T if add else zero
        st[i + _F] += w * c0
        st[i + _F2] += w * c1
        st[i + _F3] += w * c2
        st[i + _F4] += w * z
        # an unconditional store of a value equal to the select (T·1 = T, T·−1 marks the
        # stop): a select between the new and the loaded value becomes a masked store,
        # which is slow on AMD cores; the contributor count likewise as an add
        st[i] = T * ((one - al) if add else (-one if stop else one))
        st[i + _F6] = ncv + ((kf - ncv) if add else zero)   # exact: small integers
        # stops counted per lane and summed once per pair: a sum across the lanes in every
        # window was a serial chain of horizontal adds through the whole pair
        st[_F5 + li] += one if stop else zero


@njit(parallel=True, cache=True, fastmath=FM, error_model="numpy")
def raster_fwd(p2d, ext, opac, colors, tile_offsets, tile_gids, width, height, cst, coords, bg,
               out_color, out_depth, out_alpha, out_T, out_nc):
    """rasterize_to_pixels, forward: front-to-back compositing per tile, visiting only the rows of each
    Gaussian's alpha ≥ threshold ellipse's bounding box, from its first column, in one or two 8-lane windows per
    row, or one 16-lane window where :func:`forward_lanes` says so (the per-pixel test stays exact).

    The two widths give the same outputs bit for bit: each pixel's lane does the same arithmetic in the same
    order, and the 16-lane window is taken only where its dx are exact (below). Masked lanes (past the box, up to
    a window into the next tile row) store what they loaded and add w·c = 0, so inputs must be finite: an
    infinite colour or depth would make that 0·∞ a NaN (in the 8-lane windows as well)."""
    tw = (width + TILE - 1) // TILE
    th = (height + TILE - 1) // TILE
    n_tiles = tw * th
    one, zero = cst[C_ONE], cst[C_ZERO]
    for t in prange(n_tiles):
        tyi = t // tw
        txi = t - tyi * tw
        x0 = txi * TILE
        y0 = tyi * TILE
        x1 = min(x0 + TILE, width)
        y1 = min(y0 + TILE, height)
        # all per-pixel state in one flat array, rows of FROW: T, C0, C1, C2, D, per-lane stop counts (FWD_LANES),
        # n_contrib. A pixel that has stopped keeps its T with the sign flipped (T > 0 is "still
        # compositing"), so the done flag costs no store of its own.
        st = np.zeros(7 * FROW, p2d.dtype)
        ndone = zero
        for i in range(FROW):
            st[i] = one
        for i in range(TILE_PIX):
            if (i % TILE) >= x1 - x0 or (i // TILE) >= y1 - y0:
                ndone += one                      # outside the image: never visited (inwin, row range)
        kf = zero
        for k in range(tile_offsets[t], tile_offsets[t + 1]):
            kf += one
            g = tile_gids[k]
            if not (ext[g, 0] >= zero):
                continue
            o = opac[g]
            mx, my = p2d[g, 0], p2d[g, 1]
            a, b, c, z = p2d[g, 2], p2d[g, 3], p2d[g, 4], p2d[g, 5]
            c0, c1, c2 = colors[g, 0], colors[g, 1], colors[g, 2]
            ya, yb, xa, xb = _span_box(mx, my, ext[g, 0], ext[g, 1], x0, x1, y0, y1, cst)
            # the 16-lane window (float32 only) where every dx it forms, mx − n for the integers n in [xa − 1,
            # xa + 16], is exact (|mx − n| ≤ mx): there each pixel's dx is the 8-lane windows' to the bit, whichever
            # way LLVM evaluates the float induction variable. Near the image's left edge it can round differently.
            wide = (FWD_LANES == 16 and p2d.itemsize == 4 and xa >= 1
                    and _i32_to_float(np.int32(xa + 16), mx) <= mx + mx)
            for py in range(ya, yb + 1):
                dy = my - coords[py]
                cyy = c * dy * dy
                if wide:
                    # one window per row: the mask is a no-op (base < 256) that tells LLVM so, so that the state
                    # rows cannot overlap the stop counts in row 5 and the lane loop still vectorises; dx as a
                    # float induction variable, so the lane loop loads nothing but the state
                    base = np.uint64((py - y0) * TILE + (xa - x0)) & _M255
                    _fwd_window(st, base, mx - coords[xa] + one, _lane_limit(xb - xa, mx), 16, o, a, b, cyy, dy,
                                c0, c1, c2, z, kf, cst)
                else:
                    # one or two windows (a loop over them, as the 8-lane kernel always had: with 16 lanes such
                    # a loop took raster_fwd 1.46× as long, with 8 an `if` for the second window 1.03×)
                    for ch in range((xb - xa + 8) >> 3):
                        xs = xa + ch * 8
                        base = np.uint64((py - y0) * TILE + (xs - x0)) & _M255
                        _fwd_window(st, base, mx - coords[xs] + one, _lane_limit(xb - xs, mx), 8, o, a, b, cyy, dy,
                                    c0, c1, c2, z, kf, cst)
            stopped = zero
            for l in range(FWD_LANES):
                stopped += st[_F5 + np.uint64(l)]      # exact: small integers
            if ndone + stopped >= TILE_PIX:
                break
        for py in range(y0, y1):
            for px in range(x0, x1):
                i = (py - y0) * TILE + (px - x0)
                T = abs(st[i])                    # stopped pixels carry −T
                out_color[0, py, px] = st[FROW + i] + T * bg[0]
                out_color[1, py, px] = st[2 * FROW + i] + T * bg[1]
                out_color[2, py, px] = st[3 * FROW + i] + T * bg[2]
                out_depth[py, px] = st[4 * FROW + i]
                out_alpha[py, px] = one - T
                out_T[py, px] = T
                out_nc[py, px] = int(st[6 * FROW + i])


# lane accumulators of raster_bwd, after the 7 state rows: one 8-lane row per gradient component. Summing
# per lane over the pair's windows and across the 8 lanes once per pair, instead of once per window, saves
# ten horizontal vector reductions per 8-pixel window (they were ~1/3 of the backward's instructions).
ACC = 7 * SROW
N_ACC = 10
_UA = np.uint64(ACC)
_A1, _A2, _A3, _A4, _A5, _A6, _A7, _A8, _A9 = (np.uint64(ACC + 8 * k) for k in range(1, 10))


@njit(inline="always", fastmath=FM, error_model="numpy")
def _raster_bwd_tile(t, p2d, ext, opac, colors, tile_offsets, tile_gids, width, height, cst, coords, bg,
                     out_T, out_nc, g_color, g_depth, g_alpha, pair_grads, full):
    """Reverse traversal of one tile. ``full`` (a constant at each call site, so the branches fold away):
    also the opacity and colour columns (5–8); without it only u, v, a, b, c and z (what the pose needs)
    are accumulated and columns 5–8 are left unwritten."""
    tw = (width + TILE - 1) // TILE
    one, zero, nhalf = cst[C_ONE], cst[C_ZERO], -cst[C_HALF]
    thr, amax, emin = cst[C_THR], cst[C_AMAX], cst[C_EXPMIN]
    tyi = t // tw
    txi = t - tyi * tw
    x0 = txi * TILE
    y0 = tyi * TILE
    x1 = min(x0 + TILE, width)
    y1 = min(y0 + TILE, height)
    start = tile_offsets[t]
    # flat state, rows of SROW: T, Q, gC0..2, gD, n_contrib (0 outside the image, so those lanes
    # never contribute). Q = gC·S_C + gD·S_D − gA·T_N folds everything behind the current Gaussian
    # (S_C: colour behind incl. background, S_D: depth behind) into one number per pixel, since it
    # only ever enters dL/dα through that dot product. Then the lane accumulators (ACC).
    st = np.zeros(ACC + 8 * N_ACC, p2d.dtype)
    maxnc = 0
    for py in range(y0, y1):
        for px in range(x0, x1):
            i = (py - y0) * TILE + (px - x0)
            T = out_T[py, px]
            gc0, gc1, gc2 = g_color[0, py, px], g_color[1, py, px], g_color[2, py, px]
            st[i] = T
            st[SROW + i] = T * (gc0 * bg[0] + gc1 * bg[1] + gc2 * bg[2]) - g_alpha[py, px] * T
            st[2 * SROW + i] = gc0
            st[3 * SROW + i] = gc1
            st[4 * SROW + i] = gc2
            st[5 * SROW + i] = g_depth[py, px]
            nc = out_nc[py, px]
            st[6 * SROW + i] = nc
            maxnc = max(maxnc, nc)
    for k in range(start + maxnc, tile_offsets[t + 1]):
        for j in range(10):
            pair_grads[k, j] = zero   # behind every pixel's last contributor
    kf = zero
    for j in range(maxnc):
        kf += one
    for kl in range(maxnc - 1, -1, -1):
        k = start + kl
        kf -= one                     # kf = kl as a float; a pixel takes part iff kl < n_contrib
        g = tile_gids[k]
        if not (ext[g, 0] >= zero):
            for j in range(10):
                pair_grads[k, j] = zero
            continue
        o = opac[g]
        mx, my = p2d[g, 0], p2d[g, 1]
        a, b, c, z = p2d[g, 2], p2d[g, 3], p2d[g, 4], p2d[g, 5]
        c0, c1, c2 = colors[g, 0], colors[g, 1], colors[g, 2]
        ya, yb, xa, xb = _span_box(mx, my, ext[g, 0], ext[g, 1], x0, x1, y0, y1, cst)
        nwin = (xb - xa + 8) >> 3
        if full:
            for j in range(8 * N_ACC):
                st[ACC + j] = zero
        else:
            # only the six accumulators the pose variant uses (the flat loop is 80 scalar stores per pair:
            # numba runs no SLP vectoriser); the full variant keeps the flat loop, as another code shape there lets LLVM reorder the
            # fast-math lane sums below differently (float32 results 1 ulp apart)
            for l in range(8):
                li = np.uint64(l)
                st[_UA + li] = zero
                st[_A1 + li] = zero
                st[_A2 + li] = zero
                st[_A3 + li] = zero
                st[_A4 + li] = zero
                st[_A9 + li] = zero
        for py in range(ya, yb + 1):
            dy = my - coords[py]
            cyy = c * dy * dy
            for ch in range(nwin):
                xs = xa + ch * 8
                # the mask is a no-op (base < 256) that tells LLVM so: then the state rows cannot overlap
                # the lane accumulators behind them and the lane loop still vectorises
                base = np.uint64((py - y0) * TILE + (xs - x0)) & _M255
                # dx as a float induction variable: no array loads in the lane loop besides the
                # state, so LLVM can prove the lanes independent and vectorise them
                dx = mx - coords[xs] + one
                limf = _lane_limit(xb - xs, mx)
                lf = -one
                for l in range(8):
                    li = np.uint64(l)
                    i = base + li
                    dx -= one
                    lf += one                           # the lane index as a float (exact)
                    inwin = lf <= limf                  # lane pixel x <= xb (see _lane_limit)
                    power = nhalf * (a * dx * dx + cyy) - b * dx * dy
                    G = _exp(power, emin, cst)
                    ar = o * G
                    al = min(amax, ar)
                    ok = inwin & (kf < st[i + _U6]) & (power <= zero) & (al >= thr)
                    iom = one / (one - al)
                    T0 = st[i]
                    T = T0 * iom
                    w = al * T
                    q = st[i + _U]
                    gc0, gc1, gc2, gd = st[i + _U2], st[i + _U3], st[i + _U4], st[i + _U5]
                    dotc = gc0 * c0 + gc1 * c1 + gc2 * c2 + gd * z
                    # dL/dα = gC·(c T − S_C/(1−α)) + gD (z T − S_D/(1−α)) + gA T_N/(1−α)
                    ga = dotc * T - q * iom
                    unc = ok & (ar <= amax)
                    gp = ga * al if unc else zero
                    ws = w if ok else zero
                    if full:
                        st[_A5 + li] += ga * G if unc else zero
                        st[_A6 + li] += gc0 * ws
                        st[_A7 + li] += gc1 * ws
                        st[_A8 + li] += gc2 * ws
                    st[_A9 + li] += gd * ws
                    st[_UA + li] -= gp * (a * dx + b * dy)
                    st[_A1 + li] -= gp * (c * dy + b * dx)
                    st[_A2 + li] += gp * (nhalf * dx * dx)
                    st[_A3 + li] -= gp * (dx * dy)
                    st[_A4 + li] += gp * (nhalf * dy * dy)
                    st[i + _U] = q + dotc * ws
                    st[i] = T0 * (iom if ok else one)     # = T if ok else T0, as an unmasked store
        for j in range(N_ACC):
            if full or j < 5 or j == 9:
                acc = zero
                for l in range(8):
                    acc += st[ACC + 8 * j + l]
                pair_grads[k, j] = acc


@njit(parallel=True, cache=True, fastmath=FM, error_model="numpy")
def raster_bwd(p2d, ext, opac, colors, tile_offsets, tile_gids, width, height, cst, coords, bg,
               out_T, out_nc, g_color, g_depth, g_alpha, pair_grads):
    """rasterize_to_pixels, backward (3DGS reverse traversal from the final transmittance).

    Writes one gradient row per (tile, Gaussian) pair: d/d(u, v, a, b, c, opacity, c0, c1, c2, z).
    """
    n_tiles = ((width + TILE - 1) // TILE) * ((height + TILE - 1) // TILE)
    for t in prange(n_tiles):
        _raster_bwd_tile(t, p2d, ext, opac, colors, tile_offsets, tile_gids, width, height, cst, coords, bg,
                         out_T, out_nc, g_color, g_depth, g_alpha, pair_grads, True)


@njit(parallel=True, cache=True, fastmath=FM, error_model="numpy")
def raster_bwd_pose(p2d, ext, opac, colors, tile_offsets, tile_gids, width, height, cst, coords, bg,
                    out_T, out_nc, g_color, g_depth, g_alpha, pair_grads):
    """raster_bwd for a frozen map (tracking): only the columns the pose gradient needs, u, v, a, b, c
    (0–4) and z (9), each computed exactly as raster_bwd computes it; columns 5–8 are not written."""
    n_tiles = ((width + TILE - 1) // TILE) * ((height + TILE - 1) // TILE)
    for t in prange(n_tiles):
        _raster_bwd_tile(t, p2d, ext, opac, colors, tile_offsets, tile_gids, width, height, cst, coords, bg,
                         out_T, out_nc, g_color, g_depth, g_alpha, pair_grads, False)


@njit(inline="always", error_model="numpy")
def _reduce_pair_rows(g, pair_grads, g_offsets, g_pairs, out, full):
    """out[g] = Σ of Gaussian g's pair rows, in pair order; ``full`` (constant at each call site): all ten
    columns, else the ones raster_bwd_pose writes (u, v, a, b, c: 0–4; z: 9) with 5–8 zeroed."""
    for k in range(10):
        out[g, k] = 0
    for q in range(g_offsets[g], g_offsets[g + 1]):
        p = g_pairs[q]
        for k in range(10 if full else 5):
            out[g, k] += pair_grads[p, k]
        if not full:
            out[g, 9] += pair_grads[p, 9]


@njit(parallel=True, cache=True, error_model="numpy")
def reduce_pairs(pair_grads, g_offsets, g_pairs, out):
    """Sum each Gaussian's per-pair gradient rows (Gaussian-major map, so no atomics)."""
    for g in prange(out.shape[0]):
        _reduce_pair_rows(g, pair_grads, g_offsets, g_pairs, out, True)


@njit(inline="always", error_model="numpy")
def _mm(A, B, out):
    """out = A @ B for small dense matrices (BLAS calls per Gaussian would cost more than the maths)."""
    for r in range(A.shape[0]):
        for c in range(B.shape[1]):
            acc = A[r, 0] * B[0, c]
            for k in range(1, A.shape[1]):
                acc += A[r, k] * B[k, c]
            out[r, c] = acc


@njit(inline="always", error_model="numpy")
def _mmT(A, B, out):
    """out = A @ Bᵀ."""
    for r in range(A.shape[0]):
        for c in range(B.shape[0]):
            acc = A[r, 0] * B[c, 0]
            for k in range(1, A.shape[1]):
                acc += A[r, k] * B[c, k]
            out[r, c] = acc


@njit(inline="always", error_model="numpy")
def _mTm(A, B, out):
    """out = Aᵀ @ B."""
    for r in range(A.shape[1]):
        for c in range(B.shape[1]):
            acc = A[0, r] * B[0, c]
            for k in range(1, A.shape[0]):
                acc += A[k, r] * B[k, c]
            out[r, c] = acc


@njit(inline="always", error_model="numpy")
def _cov2d_grad(A, B, C, g_a, g_b, g_c, half):
    """dL/dΣ2 (2×2: G00, G01, G10, G11) from the conic's gradients (g_a, g_b, g_c) for Σ2 = [[A, B], [B, C]]:
    the conic P = Σ2⁻¹, dL/dΣ2 = −P Gp P with Gp the symmetric gradient of P (b sits twice in P)."""
    det = A * C - B * B
    pa, pb, pc = C / det, -B / det, A / det
    ga, gb, gc = g_a, g_b * half, g_c
    t00 = pa * ga + pb * gb
    t01 = pa * gb + pb * gc
    t10 = pb * ga + pc * gb
    t11 = pb * gb + pc * gc
    return -(t00 * pa + t01 * pb), -(t00 * pb + t01 * pc), -(t10 * pa + t11 * pb), -(t10 * pb + t11 * pc)


@njit(inline="always", error_model="numpy")
def _clamped_point(px, py, pz, cam, one):
    """1/z, 1/z², persp_proj's clamped tx, ty (x/z and y/z held to the frustum's limits, times z) and whether
    x/z, y/z lie within them: what the projection backward's chain rule takes."""
    lxp, lxn, lyp, lyn = cam[4], cam[5], cam[6], cam[7]
    rz = one / pz
    rz2 = rz * rz
    xr, yr = px * rz, py * rz
    x_in = (xr >= -lxn) and (xr <= lxp)
    y_in = (yr >= -lyn) and (yr <= lyp)
    tx = pz * min(max(xr, -lxn), lxp)
    ty = pz * min(max(yr, -lyn), lyp)
    return rz, rz2, tx, ty, x_in, y_in


@njit(inline="always", error_model="numpy")
def _camera_point_grad(gu, gv, gd, gJ00, gJ11, gJ02, gJ12, fx, fy, px, py, tx, ty, rz, rz2, x_in, y_in, two):
    """dL/d(camera-frame mean) from the pixel-position and depth gradients (gu, gv, gd) and the used entries of
    dL/dJ: the projection's and the Jacobian's chain rule, with persp_proj's clamp (tx, ty; x_in, y_in: not
    clamped). Shared by project_bwd and project_bwd_pose."""
    gx = gu * fx * rz
    gy = gv * fy * rz
    gz = -(gu * fx * px + gv * fy * py) * rz2 + gd
    gz += two * (-fx * rz2 * gJ00 - fy * rz2 * gJ11 + two * fx * tx * rz2 * rz * gJ02
                 + two * fy * ty * rz2 * rz * gJ12)
    gtx = -two * fx * rz2 * gJ02
    gty = -two * fy * rz2 * gJ12
    if x_in:
        gx += gtx
    else:
        gz += gtx * (tx * rz)
    if y_in:
        gy += gty
    else:
        gz += gty * (ty * rz)
    return gx, gy, gz


@njit(inline="always", error_model="numpy")
def _project_bwd_chunk(ch, n_chunks, means, quats, scales, w2c, R, cam, visible, cst, g2d,
                       g_means, g_quats, g_scales, g_pose, full):
    """project_bwd for Gaussians [ch·n/n_chunks, (ch+1)·n/n_chunks). ``full`` (constant at each call site):
    also means, quats and scales; without it only the per-Gaussian pose rows."""
    n = means.shape[0]
    dt = means.dtype
    fx, fy = cam[0], cam[1]
    one, two, zero, half = cst[C_ONE], cst[C_TWO], cst[C_ZERO], cst[C_HALF]
    # scratch matrices once per chunk, not per Gaussian
    Rq = np.empty((3, 3), dt)
    M = np.empty((3, 3), dt)
    Sig = np.empty((3, 3), dt)
    RS = np.empty((3, 3), dt)
    Sc = np.empty((3, 3), dt)
    J = np.zeros((2, 3), dt)
    JS = np.empty((2, 3), dt)
    G2 = np.empty((2, 2), dt)
    G2J = np.empty((2, 3), dt)
    gSc = np.empty((3, 3), dt)
    gJ = np.empty((2, 3), dt)
    gR = np.empty((3, 3), dt)
    tmp = np.empty((3, 3), dt)
    gSig = np.empty((3, 3), dt)
    gM = np.empty((3, 3), dt)
    G = np.empty((3, 3), dt)
    lo = ch * n // n_chunks
    hi = (ch + 1) * n // n_chunks
    for i in range(lo, hi):
        if full:
            for k in range(3):
                g_means[i, k] = zero
                g_scales[i, k] = zero
            for k in range(4):
                g_quats[i, k] = zero
        for k in range(12):
            g_pose[i, k] = zero
        if not visible[i]:
            continue
        m0, m1, m2 = means[i, 0], means[i, 1], means[i, 2]
        px = R[0, 0] * m0 + R[0, 1] * m1 + R[0, 2] * m2 + w2c[0, 3]
        py = R[1, 0] * m0 + R[1, 1] * m1 + R[1, 2] * m2 + w2c[1, 3]
        pz = R[2, 0] * m0 + R[2, 1] * m1 + R[2, 2] * m2 + w2c[2, 3]
        qn, qw, qx, qy, qz = _unit_quat(quats, i)
        Rq[0, 0], Rq[0, 1], Rq[0, 2], Rq[1, 0], Rq[1, 1], Rq[1, 2], Rq[2, 0], Rq[2, 1], Rq[2, 2] = \
            _quat_rotation(qw, qx, qy, qz, one, two)
        for r in range(3):
            for c in range(3):
                M[r, c] = Rq[r, c] * scales[i, c]     # M = Rq S, Σ = M Mᵀ
        _mmT(M, M, Sig)
        _mm(R, Sig, RS)                              # R Σ
        _mmT(RS, R, Sc)                              # Σ_c = R Σ Rᵀ
        rz, rz2, tx, ty, x_in, y_in = _clamped_point(px, py, pz, cam, one)
        J[0, 0] = fx * rz
        J[0, 2] = -fx * tx * rz2
        J[1, 1] = fy * rz
        J[1, 2] = -fy * ty * rz2
        _mm(J, Sc, JS)
        A = JS[0, 0] * J[0, 0] + JS[0, 1] * J[0, 1] + JS[0, 2] * J[0, 2] + cst[C_EPS2D]
        B = JS[0, 0] * J[1, 0] + JS[0, 1] * J[1, 1] + JS[0, 2] * J[1, 2]
        C = JS[1, 0] * J[1, 0] + JS[1, 1] * J[1, 1] + JS[1, 2] * J[1, 2] + cst[C_EPS2D]
        G2[0, 0], G2[0, 1], G2[1, 0], G2[1, 1] = _cov2d_grad(A, B, C, g2d[i, 2], g2d[i, 3], g2d[i, 4], half)
        _mm(G2, J, G2J)
        _mTm(J, G2J, gSc)                            # dL/dΣ_c = Jᵀ G2 J
        _mm(G2J, Sc, gJ)                             # dL/dJ = 2 G2 J Σ_c
        gx, gy, gz = _camera_point_grad(g2d[i, 0], g2d[i, 1], g2d[i, 9], gJ[0, 0], gJ[1, 1], gJ[0, 2], gJ[1, 2],
                                        fx, fy, px, py, tx, ty, rz, rz2, x_in, y_in, two)
        if full:
            for k in range(3):                       # p_c = R m + t
                g_means[i, k] = R[0, k] * gx + R[1, k] * gy + R[2, k] * gz
        _mm(gSc, RS, gR)                             # dL/dR from Σ_c = R Σ Rᵀ: 2 gΣc R Σ
        for c in range(3):
            g_pose[i, c] = two * gR[0, c] + gx * means[i, c]
            g_pose[i, 3 + c] = two * gR[1, c] + gy * means[i, c]
            g_pose[i, 6 + c] = two * gR[2, c] + gz * means[i, c]
        g_pose[i, 9] = gx
        g_pose[i, 10] = gy
        g_pose[i, 11] = gz
        if not full:
            continue                                 # the pose needs nothing below
        _mTm(R, gSc, tmp)
        _mm(tmp, R, gSig)                            # dL/dΣ = Rᵀ gΣc R
        _mm(gSig, M, gM)                             # dL/dM = 2 gΣ M (factor 2 below)
        for r in range(3):
            for c in range(3):
                G[r, c] = two * gM[r, c] * scales[i, c]
        for c in range(3):
            g_scales[i, c] = two * (gM[0, c] * Rq[0, c] + gM[1, c] * Rq[1, c] + gM[2, c] * Rq[2, c])
        dw = two * (-qz * G[0, 1] + qy * G[0, 2] + qz * G[1, 0] - qx * G[1, 2] - qy * G[2, 0]
                    + qx * G[2, 1])
        dx = two * (qy * G[0, 1] + qz * G[0, 2] + qy * G[1, 0] - two * qx * G[1, 1] - qw * G[1, 2]
                    + qz * G[2, 0] + qw * G[2, 1] - two * qx * G[2, 2])
        dy = two * (-two * qy * G[0, 0] + qx * G[0, 1] + qw * G[0, 2] + qx * G[1, 0] + qz * G[1, 2]
                    - qw * G[2, 0] + qz * G[2, 1] - two * qy * G[2, 2])
        dz = two * (-two * qz * G[0, 0] - qw * G[0, 1] + qx * G[0, 2] + qw * G[1, 0] - two * qz * G[1, 1]
                    + qy * G[1, 2] + qx * G[2, 0] + qy * G[2, 1])
        dot = qw * dw + qx * dx + qy * dy + qz * dz
        g_quats[i, 0] = (dw - qw * dot) / qn
        g_quats[i, 1] = (dx - qx * dot) / qn
        g_quats[i, 2] = (dy - qy * dot) / qn
        g_quats[i, 3] = (dz - qz * dot) / qn


# project_bwd_pose's rows after the inputs: the summed pair columns u, v, a, b, c, z, visible (1/0), the 12 pose rows
_B_G, _B_VIS, _B_OUT = 10, 16, 17
_B_ROWS = 29


@njit(inline="always", error_model="numpy")
def _pose_rows_block(sc, w2c, cam, cst):
    """The pose rows of _project_bwd_chunk (``full`` false) for a block of GAUSSIAN_BLOCK Gaussians held in the
    scratch rows of ``sc``: mean (3 rows from _G_M), raw quaternion (4, _G_Q), scale (3, _G_S), the summed pair
    columns u, v, a, b, c, z (6, _B_G), visible as 1 / 0 (_B_VIS); writes the 12 pose rows from _B_OUT (0 where
    not visible). Every entry is the expression the matrix helpers form, in their order (``_mm``: Σ_k A[r,k]·B[k,c]
    left to right; the zero entries of J multiplied as there), with every matrix entry a scalar, so the rows are
    bit for bit the same.

    Why blocks: one Gaussian at a time this is ~300 scalar operations, and across the map's arrays LLVM could not
    vectorise the loop (its runtime alias checks between the (N, ·) arrays were too many). Here every load and
    store is at a constant offset in one small array, the lane loop has a fixed trip count, and LLVM runs it
    8 lanes wide (float32). Without ``fastmath`` nothing is contracted or reordered, so a lane's arithmetic is the
    scalar code's. Lanes not visible may compute NaN (z ≤ 0); the select drops it (``error_model="numpy"``)."""
    fx, fy = cam[0], cam[1]
    lxp, lxn, lyp, lyn = cam[4], cam[5], cam[6], cam[7]
    one, two, zero, half, eps2d = cst[C_ONE], cst[C_TWO], cst[C_ZERO], cst[C_HALF], cst[C_EPS2D]
    W = _w2c_rows(w2c)
    R00, R01, R02, _, R10, R11, R12, _, R20, R21, R22, _ = W
    for lane in range(GAUSSIAN_BLOCK):
        li = np.uint64(lane)
        (m0, m1, m2, px, py, pz, r00, r01, r02, r10, r11, r12, r20, r21, r22,
         s0, s1, s2) = _lane_inputs(sc, li, W, one, two)
        # M = Rq S
        M00, M01, M02 = r00 * s0, r01 * s1, r02 * s2
        M10, M11, M12 = r10 * s0, r11 * s1, r12 * s2
        M20, M21, M22 = r20 * s0, r21 * s1, r22 * s2
        # Σ = M Mᵀ (symmetric bit for bit: the same products in the same order)
        S00 = M00 * M00 + M01 * M01 + M02 * M02
        S01 = M00 * M10 + M01 * M11 + M02 * M12
        S02 = M00 * M20 + M01 * M21 + M02 * M22
        S11 = M10 * M10 + M11 * M11 + M12 * M12
        S12 = M10 * M20 + M11 * M21 + M12 * M22
        S22 = M20 * M20 + M21 * M21 + M22 * M22
        # RS = R Σ
        RS00 = R00 * S00 + R01 * S01 + R02 * S02
        RS01 = R00 * S01 + R01 * S11 + R02 * S12
        RS02 = R00 * S02 + R01 * S12 + R02 * S22
        RS10 = R10 * S00 + R11 * S01 + R12 * S02
        RS11 = R10 * S01 + R11 * S11 + R12 * S12
        RS12 = R10 * S02 + R11 * S12 + R12 * S22
        RS20 = R20 * S00 + R21 * S01 + R22 * S02
        RS21 = R20 * S01 + R21 * S11 + R22 * S12
        RS22 = R20 * S02 + R21 * S12 + R22 * S22
        # Σ_c = RS Rᵀ
        C00 = RS00 * R00 + RS01 * R01 + RS02 * R02
        C01 = RS00 * R10 + RS01 * R11 + RS02 * R12
        C02 = RS00 * R20 + RS01 * R21 + RS02 * R22
        C10 = RS10 * R00 + RS11 * R01 + RS12 * R02
        C11 = RS10 * R10 + RS11 * R11 + RS12 * R12
        C12 = RS10 * R20 + RS11 * R21 + RS12 * R22
        C20 = RS20 * R00 + RS21 * R01 + RS22 * R02
        C21 = RS20 * R10 + RS21 * R11 + RS22 * R12
        C22 = RS20 * R20 + RS21 * R21 + RS22 * R22
        rz = one / pz                                                       # _clamped_point
        rz2 = rz * rz
        xr, yr = px * rz, py * rz
        x_in = (xr >= -lxn) & (xr <= lxp)
        y_in = (yr >= -lyn) & (yr <= lyp)
        tx = pz * min(max(xr, -lxn), lxp)
        ty = pz * min(max(yr, -lyn), lyp)
        J00, J01, J02 = fx * rz, zero, -fx * tx * rz2
        J10, J11, J12 = zero, fy * rz, -fy * ty * rz2
        # JS = J Σ_c
        JS00 = J00 * C00 + J01 * C10 + J02 * C20
        JS01 = J00 * C01 + J01 * C11 + J02 * C21
        JS02 = J00 * C02 + J01 * C12 + J02 * C22
        JS10 = J10 * C00 + J11 * C10 + J12 * C20
        JS11 = J10 * C01 + J11 * C11 + J12 * C21
        JS12 = J10 * C02 + J11 * C12 + J12 * C22
        A = JS00 * J00 + JS01 * J01 + JS02 * J02 + eps2d
        Bc = JS00 * J10 + JS01 * J11 + JS02 * J12
        C = JS10 * J10 + JS11 * J11 + JS12 * J12 + eps2d
        G00, G01, G10, G11 = _cov2d_grad(A, Bc, C, sc[_at(li, _B_G + 2)], sc[_at(li, _B_G + 3)],
                                         sc[_at(li, _B_G + 4)], half)
        # G2J = G2 J
        H00 = G00 * J00 + G01 * J10
        H01 = G00 * J01 + G01 * J11
        H02 = G00 * J02 + G01 * J12
        H10 = G10 * J00 + G11 * J10
        H11 = G10 * J01 + G11 * J11
        H12 = G10 * J02 + G11 * J12
        # dL/dΣ_c = Jᵀ G2J
        K00 = J00 * H00 + J10 * H10
        K01 = J00 * H01 + J10 * H11
        K02 = J00 * H02 + J10 * H12
        K10 = J01 * H00 + J11 * H10
        K11 = J01 * H01 + J11 * H11
        K12 = J01 * H02 + J11 * H12
        K20 = J02 * H00 + J12 * H10
        K21 = J02 * H01 + J12 * H11
        K22 = J02 * H02 + J12 * H12
        # dL/dJ = G2J Σ_c: the entries used below
        gJ00 = H00 * C00 + H01 * C10 + H02 * C20
        gJ02 = H00 * C02 + H01 * C12 + H02 * C22
        gJ11 = H10 * C01 + H11 * C11 + H12 * C21
        gJ12 = H10 * C02 + H11 * C12 + H12 * C22
        gx, gy, gz = _camera_point_grad(sc[_at(li, _B_G)], sc[_at(li, _B_G + 1)], sc[_at(li, _B_G + 5)],
                                        gJ00, gJ11, gJ02, gJ12, fx, fy, px, py, tx, ty, rz, rz2, x_in, y_in, two)
        vis = sc[_at(li, _B_VIS)] != zero
        # dL/dR = 2 gΣc R Σ: gR = K RS
        sc[_at(li, _B_OUT)] = (two * (K00 * RS00 + K01 * RS10 + K02 * RS20) + gx * m0) if vis else zero
        sc[_at(li, _B_OUT + 1)] = (two * (K00 * RS01 + K01 * RS11 + K02 * RS21) + gx * m1) if vis else zero
        sc[_at(li, _B_OUT + 2)] = (two * (K00 * RS02 + K01 * RS12 + K02 * RS22) + gx * m2) if vis else zero
        sc[_at(li, _B_OUT + 3)] = (two * (K10 * RS00 + K11 * RS10 + K12 * RS20) + gy * m0) if vis else zero
        sc[_at(li, _B_OUT + 4)] = (two * (K10 * RS01 + K11 * RS11 + K12 * RS21) + gy * m1) if vis else zero
        sc[_at(li, _B_OUT + 5)] = (two * (K10 * RS02 + K11 * RS12 + K12 * RS22) + gy * m2) if vis else zero
        sc[_at(li, _B_OUT + 6)] = (two * (K20 * RS00 + K21 * RS10 + K22 * RS20) + gz * m0) if vis else zero
        sc[_at(li, _B_OUT + 7)] = (two * (K20 * RS01 + K21 * RS11 + K22 * RS21) + gz * m1) if vis else zero
        sc[_at(li, _B_OUT + 8)] = (two * (K20 * RS02 + K21 * RS12 + K22 * RS22) + gz * m2) if vis else zero
        sc[_at(li, _B_OUT + 9)] = gx if vis else zero
        sc[_at(li, _B_OUT + 10)] = gy if vis else zero
        sc[_at(li, _B_OUT + 11)] = gz if vis else zero


N_POSE_CHUNKS = 64


@njit(cache=True)
def pose_chunks(n):
    """Rows of the per-chunk pose sums project_bwd and project_bwd_pose write for n Gaussians (also their chunk
    count; compiled, so the kernels and the caller share this one definition)."""
    return min(n, N_POSE_CHUNKS)


@njit(inline="always", error_model="numpy")
def _sum_pose_rows(ch, n_chunks, g_pose, pose_sums):
    """pose_sums[ch] = Σ of the chunk's per-Gaussian pose rows, accumulated in float64 (as the torch sum with
    dtype=float64 it replaces: one pass over the rows while they are in cache, and no (N, 12) reduction after)."""
    n = g_pose.shape[0]
    for k in range(12):
        pose_sums[ch, k] = 0.0
    for i in range(ch * n // n_chunks, (ch + 1) * n // n_chunks):
        for k in range(12):
            pose_sums[ch, k] += g_pose[i, k]


@njit(parallel=True, cache=True, error_model="numpy")
def project_bwd(means, quats, scales, w2c, cam, visible, cst, g2d,
                g_means, g_quats, g_scales, g_pose, pose_sums):
    """Backward of project_fwd: g2d (N, 10) per-Gaussian sums of the pair rows (du, dv, da, db, dc in
    columns 0–4, dz in column 9) → means, quats, scales, and per-Gaussian w2c rows.

    g_pose (N, 12): per-Gaussian dL/dR (row-major 3×3) and dL/dt; pose_sums (pose_chunks(N), 12) float64:
    their sums per chunk of Gaussians (the caller adds the chunks).
    """
    n = means.shape[0]
    R = np.empty((3, 3), means.dtype)
    for r in range(3):
        for c in range(3):
            R[r, c] = w2c[r, c]
    n_chunks = pose_chunks(n)
    for ch in prange(n_chunks):
        _project_bwd_chunk(ch, n_chunks, means, quats, scales, w2c, R, cam, visible, cst, g2d,
                           g_means, g_quats, g_scales, g_pose, True)
        _sum_pose_rows(ch, n_chunks, g_pose, pose_sums)


@njit(parallel=True, cache=True, error_model="numpy")
def project_bwd_pose(means, quats, scales, w2c, cam, visible, cst, pair_grads, g_offsets, g_pairs, g2d, g_pose,
                     pose_sums):
    """project_bwd for a frozen map (tracking), from the per-pair rows of raster_bwd_pose: each chunk of
    Gaussians sums its pairs' u, v, a, b, c and z columns into g2d (as reduce_pairs does, in the same order;
    columns 5–8 are zeroed), then forms the per-Gaussian pose rows as project_bwd does (the means, quats and
    scales gradients are skipped) and their float64 chunk sums. One pass instead of a reduction kernel, the
    projection backward and an (N, 12) sum. The pose rows by :func:`_pose_rows_block`, GAUSSIAN_BLOCK Gaussians at
    a time (the chunk's last block padded with its first Gaussian, marked not visible, not stored)."""
    n = means.shape[0]
    n_chunks = pose_chunks(n)
    zero, one = cst[C_ZERO], cst[C_ONE]
    for ch in prange(n_chunks):
        sc = np.empty(_B_ROWS * GAUSSIAN_BLOCK, means.dtype)
        lo, hi = ch * n // n_chunks, (ch + 1) * n // n_chunks
        for b0 in range(lo, hi, GAUSSIAN_BLOCK):
            nb = min(GAUSSIAN_BLOCK, hi - b0)
            for lane in range(GAUSSIAN_BLOCK):
                li = np.uint64(lane)
                g = b0 + lane if lane < nb else b0
                if lane < nb:
                    _reduce_pair_rows(g, pair_grads, g_offsets, g_pairs, g2d, False)
                _gather_inputs(sc, li, g, means, quats, scales)
                for k in range(5):
                    sc[_at(li, _B_G + k)] = g2d[g, k]
                sc[_at(li, _B_G + 5)] = g2d[g, 9]
                sc[_at(li, _B_VIS)] = one if (lane < nb and visible[g]) else zero
            _pose_rows_block(sc, w2c, cam, cst)
            for lane in range(nb):
                for k in range(12):
                    g_pose[b0 + lane, k] = sc[_at(np.uint64(lane), _B_OUT + k)]
        _sum_pose_rows(ch, n_chunks, g_pose, pose_sums)
