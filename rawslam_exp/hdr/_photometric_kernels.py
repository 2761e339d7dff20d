"""numba kernels of the photometric term's value and gradient in one pass (``hdr.fused``, ``backward="kernel"``).

Why by hand: a tracking iteration evaluates the exposure-corrected photometric term (affine → T → residual →
opacity, mask, weight → normalisation, plus SSIM on the tonemapped render) 50–100 times per frame on a
14,400-pixel image; as torch ops that is ~60 autograd nodes, each a small pass over the image with its own
dispatch and allocation, and together they cost more than the rasterizer. No library fuses this term (kornia's
SSIM is a chain of the same ops). Here the value and every gradient are formed in a few passes and returned to
autograd as one node (``hdr.fused.PhotometricKernel``).

The definitions stay the readable functions in ``hdr/loss.py`` and ``hdr/tonemap.py``:
``tests/test_fused_loss.py`` checks this path's value and gradients against them in float64 (masks, both bit
depths, both loss types, both normalisations, SSIM on and off, clamp on and off).

Arithmetic is in the images' dtype (float32 in runs, as the torch path), sums in float64. Images come flat:
(C·H·W,) channel-major, planes (H·W,). What makes the loops vectorise (checked in numba's asm): unsigned
indices (no negative-index wraparound code), ``fastmath`` contraction and reassociation (FMAs, vector
reductions; no ``nnan``/``ninf``, so comparisons keep their IEEE meaning), ``error_model="numpy"`` (no
zero-divisor branch), selects instead of branches, and no transcendental in a pixel loop (the 16-bit SSIM
tonemap's power is torch's vectorised ``pow``, in place between the kernels). The SSIM window is ``loss.ssim_map``'s:
reflect pad, an 11-tap Gaussian along rows, then along columns. :func:`window_filter` and its adjoint are tap-outer,
pixel-inner row updates for any window; ``window_filter_11`` and ``window_filter_adjoint_11`` form the same sums
in the same order for the 11-tap window as one fused multiply-add chain per output, vectorised across the row,
and equal them bit for bit (``tests/test_fused_loss.py``); they run the maps in parallel (each map's sums as
the serial loop's), and ``ssim_window_11`` forms the moments as it reads the rows.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

# no "arcp": T(x) = x / (1 + x) must round as torch's division does, or a pixel whose render equals its GT
# (residual exactly 0, |·|'s subgradient 0) gets a residual of one ulp and a full-size gradient
FM = {"nsz", "contract", "reassoc"}

C1, C2 = 0.01 ** 2, 0.03 ** 2  # SSIM constants, as loss.ssim_map
SSIM_DEN_EPS = 1e-12           # as loss.ssim_map: num / (den + 1e-12)


@njit(inline="always")
def _reflect(j, n):
    if j < 0:
        j = -j
    if j > n - 1:
        j = 2 * (n - 1) - j
    return j


@njit(inline="always")
def _padded_row(src, r0, W, p, row):
    """row = src[r0 : r0 + W] with p reflected columns on each side (``loss.ssim_map``'s reflect pad)."""
    for u in range(W + 2 * p):
        row[u] = src[r0 + _reflect(u - p, W)]


@njit(inline="always", fastmath=FM, error_model="numpy")
def _axpy(a, src, s0, dst, d0, n):
    """dst[d0 + x] += a·src[s0 + x], x < n (a vector loop)."""
    for x in range(n):
        u = np.uint64(x)
        dst[np.uint64(d0) + u] += a * src[np.uint64(s0) + u]


@njit(parallel=True, cache=True, fastmath=FM, error_model="numpy")
def window_filter(src, k, H, W, out):
    """out[c] = V(H(src[c])) for each (H, W) map c of the flat stack ``src``: the SSIM window along rows then
    columns, reflect border, as ``loss.ssim_map``'s two grouped convolutions. ``k`` in the data dtype."""
    K = k.shape[0]
    p = K // 2
    n_maps = src.shape[0] // (H * W)
    for c in prange(n_maps):
        base = c * H * W
        row = np.empty(W + 2 * p, src.dtype)
        tmp = np.empty(H * W, src.dtype)
        for i in range(H):
            r0 = base + i * W
            _padded_row(src, r0, W, p, row)
            for x in range(W):
                tmp[i * W + x] = 0.0
            for t in range(K):
                _axpy(k[t], row, t, tmp, i * W, W)
        for i in range(H):
            o0 = base + i * W
            for x in range(W):
                out[o0 + x] = 0.0
            for t in range(K):
                _axpy(k[t], tmp, _reflect(i + t - p, H) * W, out, o0, W)


@njit(parallel=True, cache=True, fastmath=FM, error_model="numpy")
def window_filter_adjoint(g, k, H, W, out):
    """The transpose of :func:`window_filter` as a linear map, applied to each map of the flat stack ``g``."""
    K = k.shape[0]
    p = K // 2
    n_maps = g.shape[0] // (H * W)
    for c in prange(n_maps):
        base = c * H * W
        tmp = np.zeros(H * W, g.dtype)
        for i in range(H):            # Vᵀ: scatter row i into the rows its window read
            for t in range(K):
                _axpy(k[t], g, base + i * W, tmp, _reflect(i + t - p, H) * W, W)
        row = np.empty(W + 2 * p, g.dtype)
        for i in range(H):            # Hᵀ: scatter into the padded row, then fold the reflect border back
            for u in range(W + 2 * p):
                row[u] = 0.0
            for t in range(K):
                _axpy(k[t], tmp, i * W, row, t, W)
            o0 = base + i * W
            for x in range(W):
                out[o0 + x] = row[p + x]
            for u in range(p):        # padded u < p read column p − u; padded W + 2p − 1 − u read W − 1 − p + u
                out[o0 + p - u] += row[u]
                out[o0 + W - 1 - p + u] += row[W + 2 * p - 1 - u]


@njit(inline="always", fastmath=FM, error_model="numpy")
def _row_11(src, r0, W, moment, ys, row):
    """row = the moment map's row at ``src[r0 : r0 + W]`` with 5 reflected columns each side: moment 0 the value
    itself, 1 its square, 2 its product with ``ys`` (:func:`ssim_moments`' three maps, the same products). The
    middle is a straight copy loop (vectorised), the border ten reads are scalar."""
    p = 5
    b = np.uint64(r0)
    for x in range(W):
        u = b + np.uint64(x)
        v = src[u]
        row[np.uint64(x + p)] = v if moment == 0 else (v * v if moment == 1 else v * ys[u])
    for u in range(p):
        row[u] = row[2 * p - u]                       # padded u reads column p − u
        row[W + p + u] = row[W + p - 2 - u]           # padded W + p + u reads column W − 2 − u


@njit(inline="always", fastmath=FM, error_model="numpy")
def _filter_11(src, ys, moments, k, H, W, out):
    """The 11-tap window along rows then columns of each map (see :func:`window_filter_11`); with ``moments``
    the maps are :func:`ssim_moments`' stack of ``src`` and ``ys`` formed while the rows are read."""
    p = 5
    k0, k1, k2, k3, k4, k5, k6, k7, k8, k9, k10 = k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8], k[9], k[10]
    n_maps = out.shape[0] // (H * W)
    n_src = src.shape[0]
    for c in prange(n_maps):
        row = np.empty(W + 2 * p, src.dtype)
        tmp = np.empty(H * W, src.dtype)
        base = c * H * W
        moment = 0
        src0 = base
        if moments:                                   # map c: moment c // C of the (C·H·W,) image, channel c % C
            moment = base // n_src
            src0 = base - moment * n_src
        for i in range(H):
            _row_11(src, src0 + i * W, W, moment, ys, row)
            t0 = np.uint64(i * W)
            for x in range(W):
                v = np.uint64(x)
                acc = k0 * row[v]
                acc += k1 * row[v + np.uint64(1)]
                acc += k2 * row[v + np.uint64(2)]
                acc += k3 * row[v + np.uint64(3)]
                acc += k4 * row[v + np.uint64(4)]
                acc += k5 * row[v + np.uint64(5)]
                acc += k6 * row[v + np.uint64(6)]
                acc += k7 * row[v + np.uint64(7)]
                acc += k8 * row[v + np.uint64(8)]
                acc += k9 * row[v + np.uint64(9)]
                acc += k10 * row[v + np.uint64(10)]
                tmp[t0 + v] = acc
        for i in range(H):
            q0 = np.uint64(_reflect(i - 5, H) * W)
            q1 = np.uint64(_reflect(i - 4, H) * W)
            q2 = np.uint64(_reflect(i - 3, H) * W)
            q3 = np.uint64(_reflect(i - 2, H) * W)
            q4 = np.uint64(_reflect(i - 1, H) * W)
            q5 = np.uint64(_reflect(i, H) * W)
            q6 = np.uint64(_reflect(i + 1, H) * W)
            q7 = np.uint64(_reflect(i + 2, H) * W)
            q8 = np.uint64(_reflect(i + 3, H) * W)
            q9 = np.uint64(_reflect(i + 4, H) * W)
            q10 = np.uint64(_reflect(i + 5, H) * W)
            o0 = np.uint64(base + i * W)
            for x in range(W):
                v = np.uint64(x)
                acc = k0 * tmp[q0 + v]
                acc += k1 * tmp[q1 + v]
                acc += k2 * tmp[q2 + v]
                acc += k3 * tmp[q3 + v]
                acc += k4 * tmp[q4 + v]
                acc += k5 * tmp[q5 + v]
                acc += k6 * tmp[q6 + v]
                acc += k7 * tmp[q7 + v]
                acc += k8 * tmp[q8 + v]
                acc += k9 * tmp[q9 + v]
                acc += k10 * tmp[q10 + v]
                out[o0 + v] = acc


@njit(parallel=True, cache=True, fastmath=FM, error_model="numpy")
def window_filter_11(src, k, H, W, out):
    """:func:`window_filter` for the 11-tap SSIM window, the same sums in the same order (bit for bit): each
    output is one chain of 11 fused multiply-adds over the taps, vectorised across the row, instead of 11 passes
    that load and store the partial sums. The maps in parallel (the ``prange`` of the inlined
    :func:`_filter_11`; each map's sums are the serial loop's, so the bits do not depend on the threads): with
    libgomp's spinning wait (the default since 2026-12-25, ``rawslam_exp/threads.py``) 0.081 ms against 0.130 ms
    serial for ``ssim_window_11``'s 9 maps at 160×90 on 2 threads (``znver3`` VM, 2026-12-25, medians of 6
    alternating rounds). Under the passive wait the package forced before, waking the second worker (~40 µs)
    had cost more than it saved (0.071 against 0.064 ms, 2026-12-24), so these ran serially until then."""
    _filter_11(src, src, False, k, H, W, out)


@njit(parallel=True, cache=True, fastmath=FM, error_model="numpy")
def ssim_window_11(xs, ys, k, H, W, out):
    """out = :func:`window_filter_11` of :func:`ssim_moments`' stack [xs, xs², xs·ys] (3·len(xs),), the stack
    formed row by row as the filter reads it (bit for bit the two kernels, without the stack's pass)."""
    _filter_11(xs, ys, True, k, H, W, out)


@njit(cache=True, fastmath={"contract"}, error_model="numpy")
def _border_columns_11(tl, tr, k, W, H, lb, rb):
    """The padded row where the border outputs read it, for every row at once: ``lb[u, i]`` (u ≤ 10) and
    ``rb[u − lo2, i]`` (u ≥ lo2 = max(W − 1, 11)) = Σ k[t]·tmp[i, u − t] over the t with 0 ≤ u − t ≤ W − 1, tap
    ascending as the scatter accumulates them, each sum a chain that starts from 0 (contraction only, no
    reassociation), vectorised across the rows. ``tl[j]`` = column j of tmp, ``tr[r]`` = column W − 11 + r."""
    p = 5
    lo2 = max(W - 1, 2 * p + 1)
    zero = tl.dtype.type(0.0)
    for u in range(2 * p + 1):
        for i in range(H):
            lb[u, i] = zero
        for t in range(11):
            j = u - t
            if j >= 0 and j <= W - 1:
                kt = k[t]
                for i in range(H):
                    lb[u, i] += kt * tl[j, i]
    for u in range(lo2, W + 2 * p):
        for i in range(H):
            rb[u - lo2, i] = zero
        for t in range(11):
            j = u - t
            if j >= 0 and j <= W - 1:
                kt = k[t]
                r = j - (W - 11)
                for i in range(H):
                    rb[u - lo2, i] += kt * tr[r, i]


@njit(parallel=True, cache=True, fastmath=FM, error_model="numpy")
def window_filter_adjoint_11(g, k, H, W, out):
    """:func:`window_filter_adjoint` for the 11-tap window, bit for bit: rows and columns whose sum is the plain
    11-tap chain (no reflected or missing tap, no border fold) are that chain in the scatter's order (source row
    ascending for Vᵀ, tap ascending for Hᵀ); the border rows go through the scatter itself, the border columns
    through the scatter's sums for all rows at once (:func:`_border_columns_11`), then the fold. The maps in
    parallel, as :func:`window_filter_11` (0.126 ms against 0.214 ms serial, 9 maps at 160×90, the same
    microbenchmark; 0.114 against 0.102 ms under the passive wait)."""
    p = 5
    K = 11
    k0, k1, k2, k3, k4, k5, k6, k7, k8, k9, k10 = k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8], k[9], k[10]
    n_maps = g.shape[0] // (H * W)
    lo2 = max(W - 1, 2 * p + 1)
    for c in prange(n_maps):
        tmp = np.empty(H * W, g.dtype)
        tl = np.empty((2 * p + 1, H), g.dtype)
        tr = np.empty((2 * p + 1, H), g.dtype)
        lb = np.empty((2 * p + 1, H), g.dtype)
        rb = np.empty((2 * p + 1, H), g.dtype)
        base = c * H * W
        # Vᵀ, rows whose sum has the 11 direct terms only: in the scatter's order (source row ascending)
        for j in range(p + 1, H - 1 - p):
            s0 = np.uint64(base + (j - p) * W)
            t0 = np.uint64(j * W)
            w_ = np.uint64(W)
            for x in range(W):
                v = s0 + np.uint64(x)
                acc = k10 * g[v]
                acc += k9 * g[v + w_]
                acc += k8 * g[v + np.uint64(2) * w_]
                acc += k7 * g[v + np.uint64(3) * w_]
                acc += k6 * g[v + np.uint64(4) * w_]
                acc += k5 * g[v + np.uint64(5) * w_]
                acc += k4 * g[v + np.uint64(6) * w_]
                acc += k3 * g[v + np.uint64(7) * w_]
                acc += k2 * g[v + np.uint64(8) * w_]
                acc += k1 * g[v + np.uint64(9) * w_]
                acc += k0 * g[v + np.uint64(10) * w_]
                tmp[t0 + np.uint64(x)] = acc
        # the border rows (reflected or missing terms): the scatter itself, restricted to them
        for j in range(H):
            if j < p + 1 or j >= H - 1 - p:
                for x in range(W):
                    tmp[j * W + x] = 0.0
        for i in range(H):
            for t in range(K):
                j = _reflect(i + t - p, H)
                if j < p + 1 or j >= H - 1 - p:
                    _axpy(k[t], g, base + i * W, tmp, j * W, W)
        # Hᵀ's border columns: the columns they read, transposed, then their sums across all rows
        for i in range(H):
            for j in range(min(2 * p, W - 1) + 1):
                tl[j, i] = tmp[i * W + j]
            for r in range(2 * p + 1):
                col = W - 11 + r
                if col >= 0:
                    tr[r, i] = tmp[i * W + col]
        _border_columns_11(tl, tr, k, W, H, lb, rb)
        for i in range(H):
            r0 = np.uint64(i * W)
            o0 = np.uint64(base + i * W)
            # Hᵀ, columns with the 11 terms and no border fold, in the scatter's order (tap ascending)
            for x in range(p + 1, W - 1 - p):
                v = r0 + np.uint64(x)
                acc = k0 * tmp[v + np.uint64(5)]
                acc += k1 * tmp[v + np.uint64(4)]
                acc += k2 * tmp[v + np.uint64(3)]
                acc += k3 * tmp[v + np.uint64(2)]
                acc += k4 * tmp[v + np.uint64(1)]
                acc += k5 * tmp[v]
                acc += k6 * tmp[v - np.uint64(1)]
                acc += k7 * tmp[v - np.uint64(2)]
                acc += k8 * tmp[v - np.uint64(3)]
                acc += k9 * tmp[v - np.uint64(4)]
                acc += k10 * tmp[v - np.uint64(5)]
                out[o0 + np.uint64(x)] = acc
            # the border columns from the padded row's sums, then the reflect border's fold
            for x in range(min(p + 1, W)):                # x < p + 1 or x ≥ W − 1 − p, ascending
                out[o0 + np.uint64(x)] = lb[p + x, i]
            for x in range(max(p + 1, W - 1 - p), W):
                u = p + x
                out[o0 + np.uint64(x)] = lb[u, i] if u <= 2 * p else rb[u - lo2, i]
            for u in range(p):
                out[o0 + np.uint64(p - u)] += lb[u, i]
                out[o0 + np.uint64(W - 1 - p + u)] += rb[W + 2 * p - 1 - u - lo2, i]


@njit(cache=True, fastmath=FM, error_model="numpy")
def photometric_pixels(render, ea, b, opac, t_gt, mw, inv_den, reinhard, clamp, xc_add, xc_eps, x_out, xc_out,
                       gx_out, go_out):
    """The L1 / L1-Reinhard part. x = ea·render + b (per channel), clamped to [0, 1] with ``clamp``;
    r = o·(w·m)·|T(x) − T_gt| (``mw`` = w·m per pixel). Writes x, xc = clamp(x, 0, 1) (what the SSIM tonemap
    starts from; with ``xc_add``, plus ``xc_eps``: the 16-bit tonemap's ε, the float add torch's ``add_``
    makes), gx = ∂(Σ r / den)/∂x (x after the clamp: :func:`exposure_grads` applies the clamp's gradient)
    and go = ∂(Σ r / den)/∂o. Returns Σ r / den."""
    P = opac.shape[0]
    C = render.shape[0] // P
    one = render.dtype.type(1.0)
    zero = render.dtype.type(0.0)
    eps = render.dtype.type(xc_eps)
    total = 0.0
    for q in range(P):
        go_out[np.uint64(q)] = zero
    for c in range(C):
        ec, bc = ea[c], b[c]
        acc = 0.0
        for q in range(P):
            u = np.uint64(q)
            j = np.uint64(c * P) + u
            xv = ec * render[j] + bc
            if clamp:
                xv = min(max(xv, zero), one)
            x_out[j] = xv
            xc = min(max(xv, zero), one)
            xc_out[j] = xc + eps if xc_add else xc
            tx = xv / (one + xv) if reinhard else xv
            dt = one / ((one + xv) * (one + xv)) if reinhard else one
            d = tx - t_gt[j]
            ad = abs(d)
            wm = mw[u] * inv_den
            acc += ad * (opac[u] * wm)
            sg = one if d > zero else (-one if d < zero else zero)
            gx_out[j] = sg * (opac[u] * wm) * dt
            go_out[u] += ad * wm
        total += acc
    return total


@njit(cache=True, fastmath=FM, error_model="numpy")
def ssim_moments(xs, ys, stack):
    """stack = [xs, xs², xs·ys] (three flat (C·H·W,) blocks): the maps the SSIM window filters."""
    n = xs.shape[0]
    for q in range(n):
        u = np.uint64(q)
        v = xs[u]
        stack[u] = v
        stack[np.uint64(n) + u] = v * v
        stack[np.uint64(2 * n) + u] = v * ys[u]


@njit(cache=True, fastmath=FM, error_model="numpy")
def ssim_map_grads(filt, mu_y, mu_y2, sigma_y2, ms, inv_den_s, gstack):
    """From the filtered maps (mx, mxx, mxy blocks of ``filt``): Σ ms·clamp((1 − S)/2, 0, 1) / den_s, and into
    ``gstack`` its gradient with respect to mx, mxx and mxy (before the window's adjoint)."""
    n = mu_y.shape[0]
    P = ms.shape[0]
    C = n // P
    dt = mu_y.dtype.type
    zero, one, two, half_, c1, c2, eps = dt(0.0), dt(1.0), dt(2.0), dt(0.5), dt(C1), dt(C2), dt(SSIM_DEN_EPS)
    total = 0.0
    for c in range(C):
        acc = 0.0
        for q in range(P):
            p_ = np.uint64(q)
            u = np.uint64(c * P) + p_
            mx = filt[u]
            mxx = filt[np.uint64(n) + u]
            mxy = filt[np.uint64(2 * n) + u]
            my = mu_y[u]
            mx2 = mx * mx
            mxmy = mx * my
            a1 = two * mxmy + c1
            a2 = two * (mxy - mxmy) + c2
            b1 = mx2 + mu_y2[u] + c1
            b2 = (mxx - mx2) + sigma_y2[u] + c2
            dd = b1 * b2 + eps
            s = (a1 * a2) / dd
            half = (one - s) / two
            inside = half >= zero and half <= one
            acc += min(max(half, zero), one) * ms[p_]
            gs = (-half_ * ms[p_] * inv_den_s / dd) if inside else zero
            gstack[u] = gs * (two * my * (a2 - a1) - two * mx * s * (b2 - b1))
            gstack[np.uint64(n) + u] = gs * (-s * b1)
            gstack[np.uint64(2 * n) + u] = gs * (two * a1)
        total += acc
    return total * inv_den_s


@njit(cache=True, fastmath=FM, error_model="numpy")
def ssim_chain(back, xs, ys, x, lam, bit16, inv_gamma, eps, gx):
    """gx ← (1 − λ)·gx + λ·∂L_SSIM/∂x: the adjoint-filtered gradients (``back``) through xs², xs·ys and the
    tonemap (16-bit: d/dx (x + ε)^(1/γ) = xs / (γ·(x + ε))), zero where x was clipped (torch.clamp passes the
    gradient at the bounds themselves)."""
    n = xs.shape[0]
    dt = xs.dtype.type
    zero, one, two = dt(0.0), dt(1.0), dt(2.0)
    lam_, ig, ep = dt(lam), dt(inv_gamma), dt(eps)
    for q in range(n):
        u = np.uint64(q)
        v = xs[u]
        g = back[u] + two * v * back[np.uint64(n) + u] + ys[u] * back[np.uint64(2 * n) + u]
        xv = x[u]
        if bit16:
            g = g * (v * ig / (xv + ep))
        g = g if (xv >= zero and xv <= one) else zero
        gx[u] = (one - lam_) * gx[u] + lam_ * g


@njit(cache=True, fastmath=FM, error_model="numpy")
def exposure_grads(render, ea, b, clamp, gx, g_render, g_a, g_b):
    """Through x = ea·render + b (and the clamp to [0, 1] with ``clamp``, whose gradient torch.clamp passes at
    the bounds themselves): g_render = gx·ea; per channel g_a = Σ gx·ea·render, g_b = Σ gx."""
    n = render.shape[0]
    C = ea.shape[0]
    P = n // C
    zero, one = render.dtype.type(0.0), render.dtype.type(1.0)
    for c in range(C):
        ec, bc = ea[c], b[c]
        sa = 0.0
        sb = 0.0
        for q in range(P):
            j = np.uint64(c * P + q)
            g = gx[j]
            if clamp:
                xv = ec * render[j] + bc
                g = g if (xv >= zero and xv <= one) else zero
            g_render[j] = g * ec
            sa += g * ec * render[j]
            sb += g
        g_a[c] = sa
        g_b[c] = sb


@njit(cache=True, error_model="numpy")
def depth_l1_pixels(rd, gt_d, alpha, op_thr, masked_abs):
    """MonoGS's tracking depth term per pixel (``loss.depth_l1`` with the ``opacity > 0.95`` mask of
    ``loss.tracking_loss``): v = (gt > 0) ∧ (alpha > op_thr), masked_abs = |rd − gt|·v (what ``depth_l1`` sums).
    Returns Σ v as a float (the kept-pixel count). No fast-math: the same IEEE operations as the torch ops, so
    the gradient :func:`depth_l1_grad` forms from it is theirs bit for bit."""
    one, zero = rd.dtype.type(1.0), rd.dtype.type(0.0)
    kept = 0.0
    for q in range(rd.shape[0]):
        u = np.uint64(q)
        v = one if (gt_d[u] > zero and alpha[u] > op_thr) else zero
        masked_abs[u] = abs(rd[u] - gt_d[u]) * v
        kept += v
    return kept


@njit(cache=True, error_model="numpy")
def depth_l1_grad(rd, gt_d, alpha, op_thr, scale, g_out):
    """∂(c·depth_l1)/∂rd = (s·v)·sgn(rd − gt), s = c / divisor, in autograd's order for
    ``(|rd − gt|·v).sum() / n`` (the division's backward, the mask's product, then |·|'s sign): autograd's values."""
    one, zero = rd.dtype.type(1.0), rd.dtype.type(0.0)
    for q in range(rd.shape[0]):
        u = np.uint64(q)
        v = one if (gt_d[u] > zero and alpha[u] > op_thr) else zero
        d = rd[u] - gt_d[u]
        sg = one if d > zero else (-one if d < zero else zero)
        g_out[u] = (scale * v) * sg
