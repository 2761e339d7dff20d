"""Exact ray casting of the procedural room (numba): linear radiance, z-depth and material id per pixel.

One primary ray per pixel through its centre (OpenCV pinhole, x right, y down, z forward). The room is an
axis-aligned box seen from inside, with rectangular decals on its faces (windows, ceiling panels, posters);
objects are z-rotated boxes and spheres. Shading (all terms deterministic, no Monte-Carlo noise):

- diffuse: ``albedo(u, v) / π · E`` with E = hemispherical ambient + point lights (I·cos/r², hard shadows) +
  sun through the window aperture (hard shadows) + rectangular area lights (Lambert's exact polygon
  irradiance, clipped to the surface's hemisphere, unshadowed — soft fill);
- glossy (``ks > 0``): normalised Blinn–Phong lobe for point lights and sun, plus the mirror reflection of the
  room's emitters (windows, panels) — view-dependent highlights;
- emitters: their radiance (the window shows a bright sky with clouds).

Procedural textures are functions of surface coordinates in metres, band-limited to the pixel footprint
(octaves and edges finer than ~2 footprints fade out) so that textures do not alias between frames.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

# material table columns
M_KIND, M_A1, M_A2, M_TEX, M_SCALE, M_SEED, M_KS, M_SHINE, M_FLAGS, M_CONTRAST = 0, 1, 4, 7, 8, 9, 10, 11, 12, 13
N_MAT_COLS = 14
KIND_DIFFUSE, KIND_EMITTER, KIND_WINDOW = 0, 1, 2
FLAG_GLASS, FLAG_TEXTURED, FLAG_WALL = 1, 2, 4
TEX_PLAIN, TEX_FBM, TEX_CHECKER, TEX_STRIPES, TEX_PLANKS, TEX_PRINT = 0, 1, 2, 3, 4, 5

EPS = 1e-6
INV_PI = 1.0 / math.pi


@njit(cache=True, fastmath=True, inline="always")
def _hash2(ix, iy, seed):
    h = (ix * 374761393 + iy * 668265263 + seed * 1442695041 + 1013904223) & 0xFFFFFFFF
    h = ((h ^ (h >> 13)) * 1274126177) & 0xFFFFFFFF
    h = h ^ (h >> 16)
    return h * (1.0 / 4294967296.0)


@njit(cache=True, fastmath=True, inline="always")
def _vnoise(x, y, seed):
    """Value noise in [0, 1) with quintic interpolation."""
    fx0 = math.floor(x)
    fy0 = math.floor(y)
    ix = np.int64(fx0)
    iy = np.int64(fy0)
    tx = x - fx0
    ty = y - fy0
    sx = tx * tx * tx * (tx * (tx * 6.0 - 15.0) + 10.0)
    sy = ty * ty * ty * (ty * (ty * 6.0 - 15.0) + 10.0)
    a = _hash2(ix, iy, seed)
    b = _hash2(ix + 1, iy, seed)
    c = _hash2(ix, iy + 1, seed)
    d = _hash2(ix + 1, iy + 1, seed)
    return (a + (b - a) * sx) + ((c + (d - c) * sx) - (a + (b - a) * sx)) * sy


@njit(cache=True, fastmath=True)
def _fbm(u, v, wavelength, fw, seed, n_oct):
    """Band-limited fractal noise, zero mean, roughly unit-free (≈ ±0.5): octaves of halving wavelength
    fade out once the wavelength is below ~3 pixel footprints (fw, metres)."""
    s = 0.0
    norm = 0.0
    amp = 1.0
    wl = wavelength
    for k in range(n_oct):
        w = (wl / (fw + 1e-12) - 3.0) / 3.0
        if w <= 0.0:
            norm += amp  # faded octave contributes its mean (0)
        else:
            if w > 1.0:
                w = 1.0
            s += amp * w * (_vnoise(u / wl + 17.3 * k, v / wl - 9.1 * k, seed + 31 * k) - 0.5)
            norm += amp
        amp *= 0.6
        wl *= 0.49
    return s / norm * 2.2


@njit(cache=True, fastmath=True, inline="always")
def _clamp01(x):
    return 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)


@njit(cache=True, fastmath=True)
def _texture_mix(mat, u, v, fw):
    """Texture coordinate m ∈ [0, 1] mixing albedo1 → albedo2 (log-linearly) for material row ``mat``."""
    tex = int(mat[M_TEX])
    scale = mat[M_SCALE]
    seed = np.int64(mat[M_SEED])
    contrast = mat[M_CONTRAST]
    if tex == TEX_PLAIN:
        return 0.0
    if tex == TEX_FBM:
        return _clamp01(0.5 + contrast * _fbm(u, v, scale, fw, seed, 7))
    if tex == TEX_CHECKER:
        a = math.sin(math.pi * u / scale)
        b = math.sin(math.pi * v / scale)
        edge = max(math.pi * fw / scale * 1.5, 1e-3)
        c = _clamp01(0.5 + 0.5 * (a * b) / edge)
        return _clamp01(0.15 + 0.7 * c + 0.5 * contrast * _fbm(u, v, scale * 0.5, fw, seed, 5))
    if tex == TEX_STRIPES:
        a = math.sin(2.0 * math.pi * u / scale + 2.0 * _fbm(u, v, scale * 4.0, fw, seed + 7, 2))
        edge = max(2.0 * math.pi * fw / scale * 1.5, 1e-3)
        c = _clamp01(0.5 + 0.5 * a / edge)
        # per-stripe tone (books on a shelf, slats) + fine noise
        tone = _hash2(np.int64(math.floor(u / scale)), np.int64(3), seed)
        return _clamp01(0.1 + 0.55 * c + 0.35 * tone + 0.5 * contrast * _fbm(u, v, scale * 0.3, fw, seed, 5))
    if tex == TEX_PLANKS:
        j = math.floor(v / scale)
        tone = _hash2(np.int64(j), np.int64(11), seed)
        off = _hash2(np.int64(j), np.int64(5), seed) * 3.0
        grain = _fbm((u + off) * 0.2, v * 4.0, scale * 0.6, fw * 0.6, seed + 3, 6)
        fv = v / scale - j
        gap = min(fv, 1.0 - fv) * scale / max(fw, 1e-4)  # distance to plank edge in footprints
        g = _clamp01(gap / 2.0)
        return _clamp01((0.25 + 0.45 * tone + contrast * grain) * (0.35 + 0.65 * g))
    if tex == TEX_PRINT:
        f = _fbm(u, v, scale, fw, seed, 6)
        k = min(12.0, max(1.0, 0.25 * scale / max(fw, 1e-6)))
        return _clamp01(0.5 + 0.5 * math.tanh(k * f * contrast) + 0.2 * _fbm(u, v, scale * 0.2, fw, seed + 5, 4))
    return 0.0


@njit(cache=True, fastmath=True)
def _albedo(mat, u, v, fw):
    m = _texture_mix(mat, u, v, fw)
    r = mat[M_A1] * (mat[M_A2] / mat[M_A1]) ** m
    g = mat[M_A1 + 1] * (mat[M_A2 + 1] / mat[M_A1 + 1]) ** m
    b = mat[M_A1 + 2] * (mat[M_A2 + 2] / mat[M_A1 + 2]) ** m
    return r, g, b


@njit(cache=True, fastmath=True)
def _room_exit(ox, oy, oz, dx, dy, dz, lo, hi):
    """Distance along (unnormalised) d to the room wall the ray leaves through, and that face (0…5)."""
    t = 1e30
    face = -1
    o = (ox, oy, oz)
    d = (dx, dy, dz)
    for a in range(3):
        if d[a] > 1e-12:
            ta = (hi[a] - o[a]) / d[a]
            if ta < t:
                t = ta
                face = 2 * a + 1
        elif d[a] < -1e-12:
            ta = (lo[a] - o[a]) / d[a]
            if ta < t:
                t = ta
                face = 2 * a
    return t, face


@njit(cache=True, fastmath=True, inline="always")
def _face_uv(face, px, py, pz):
    a = face // 2
    if a == 0:
        return py, pz
    if a == 1:
        return px, pz
    return px, py


@njit(cache=True, fastmath=True)
def _decal_at(face, u, v, decals):
    for k in range(decals.shape[0]):
        if int(decals[k, 0]) == face and decals[k, 1] <= u <= decals[k, 2] and decals[k, 3] <= v <= decals[k, 4]:
            return k
    return -1


@njit(cache=True, fastmath=True, inline="always")
def _slab(lp, ld, h, tnear, tfar, ax, sg, a):
    """One slab of the box test; returns the updated (ok, tnear, tfar, ax, sg)."""
    if abs(ld) < 1e-12:
        return (-h <= lp <= h), tnear, tfar, ax, sg
    inv = 1.0 / ld
    t1 = (-h - lp) * inv
    t2 = (h - lp) * inv
    sgn = -1.0
    if t1 > t2:
        t1, t2 = t2, t1
        sgn = 1.0
    if t1 > tnear:
        tnear = t1
        ax = a
        sg = sgn
    if t2 < tfar:
        tfar = t2
    return tnear <= tfar and tfar >= EPS, tnear, tfar, ax, sg


@njit(cache=True, fastmath=True)
def _hit_box(ox, oy, oz, dx, dy, dz, bx, tmax):
    """Ray vs z-rotated box → (t, hit axis, sign, local hit x, y, z), t = -1 on a miss.

    A bounding-sphere test rejects most rays first (cheap; most rays miss most boxes).
    """
    px = ox - bx[0]
    py = oy - bx[1]
    pz = oz - bx[2]
    dd = dx * dx + dy * dy + dz * dz
    b = px * dx + py * dy + pz * dz
    r2 = bx[3] * bx[3] + bx[4] * bx[4] + bx[5] * bx[5]
    cc = px * px + py * py + pz * pz - r2
    if b * b - dd * cc < 0.0:
        return -1.0, 0, 0.0, 0.0, 0.0, 0.0
    if cc > 0.0 and b > 0.0:  # outside the sphere and moving away
        return -1.0, 0, 0.0, 0.0, 0.0, 0.0
    c = bx[6]
    s = bx[7]
    lpx = c * px + s * py
    lpy = -s * px + c * py
    ldx = c * dx + s * dy
    ldy = -s * dx + c * dy
    ok, tnear, tfar, ax, sg = _slab(lpx, ldx, bx[3], -1e30, 1e30, -1, 0.0, 0)
    if not ok:
        return -1.0, 0, 0.0, 0.0, 0.0, 0.0
    ok, tnear, tfar, ax, sg = _slab(lpy, ldy, bx[4], tnear, tfar, ax, sg, 1)
    if not ok:
        return -1.0, 0, 0.0, 0.0, 0.0, 0.0
    ok, tnear, tfar, ax, sg = _slab(pz, dz, bx[5], tnear, tfar, ax, sg, 2)
    if not ok or tnear < EPS or tnear > tmax or ax < 0:
        return -1.0, 0, 0.0, 0.0, 0.0, 0.0
    return tnear, ax, sg, lpx + tnear * ldx, lpy + tnear * ldy, pz + tnear * dz


@njit(cache=True, fastmath=True)
def _hit_sphere(ox, oy, oz, dx, dy, dz, sp, tmax):
    px = ox - sp[0]
    py = oy - sp[1]
    pz = oz - sp[2]
    a = dx * dx + dy * dy + dz * dz
    b = px * dx + py * dy + pz * dz
    cc = px * px + py * py + pz * pz - sp[3] * sp[3]
    disc = b * b - a * cc
    if disc < 0.0:
        return -1.0
    sq = math.sqrt(disc)
    t = (-b - sq) / a
    if t < EPS:
        t = (-b + sq) / a
        if t < EPS:
            return -1.0
    if t > tmax:
        return -1.0
    return t


@njit(cache=True, fastmath=True)
def trace(ox, oy, oz, dx, dy, dz, lo, hi, face_mat, decals, boxes, spheres, materials, include_emitters):
    """Nearest hit along o + t·d → (t, material, nx, ny, nz, u, v); the normal faces the open side."""
    t, face = _room_exit(ox, oy, oz, dx, dy, dz, lo, hi)
    px = ox + t * dx
    py = oy + t * dy
    pz = oz + t * dz
    u, v = _face_uv(face, px, py, pz)
    mat = face_mat[face]
    k = _decal_at(face, u, v, decals)
    if k >= 0:
        dm = int(decals[k, 5])
        if include_emitters or int(materials[dm, M_KIND]) == KIND_DIFFUSE:
            mat = dm
            u = u - decals[k, 1]
            v = v - decals[k, 3]
    a = face // 2
    nx = 0.0
    ny = 0.0
    nz = 0.0
    sgn = 1.0 if face % 2 == 0 else -1.0  # inward normal
    if a == 0:
        nx = sgn
    elif a == 1:
        ny = sgn
    else:
        nz = sgn
    for i in range(boxes.shape[0]):
        tb, ax, sg, lx, ly, lz = _hit_box(ox, oy, oz, dx, dy, dz, boxes[i], t)
        if tb > 0.0:
            t = tb
            mat = int(boxes[i, 8])
            c = boxes[i, 6]
            s = boxes[i, 7]
            if ax == 0:
                nx, ny, nz = c * sg, s * sg, 0.0
                u, v = ly + 3.1 * boxes[i, 10], lz
            elif ax == 1:
                nx, ny, nz = -s * sg, c * sg, 0.0
                u, v = lx + 3.1 * boxes[i, 10], lz
            else:
                nx, ny, nz = 0.0, 0.0, sg
                u, v = lx + 3.1 * boxes[i, 10], ly
    for i in range(spheres.shape[0]):
        m = int(spheres[i, 4])
        if not include_emitters and int(materials[m, M_KIND]) != KIND_DIFFUSE:
            continue
        ts = _hit_sphere(ox, oy, oz, dx, dy, dz, spheres[i], t)
        if ts > 0.0:
            t = ts
            mat = m
            r = spheres[i, 3]
            nx = (ox + t * dx - spheres[i, 0]) / r
            ny = (oy + t * dy - spheres[i, 1]) / r
            nz = (oz + t * dz - spheres[i, 2]) / r
            u = math.atan2(ny, nx) * r + 5.0 * i
            v = math.asin(max(-1.0, min(1.0, nz))) * r
    return t, mat, nx, ny, nz, u, v


@njit(cache=True, fastmath=True)
def _occluded(px, py, pz, dx, dy, dz, tmax, boxes, spheres):
    """True when a shadow-casting box or sphere lies on p + t·d for t in (eps, tmax)."""
    for i in range(boxes.shape[0]):
        if boxes[i, 9] > 0.5:
            tb, ax, sg, lx, ly, lz = _hit_box(px, py, pz, dx, dy, dz, boxes[i], tmax)
            if tb > 0.0:
                return True
    for i in range(spheres.shape[0]):
        if spheres[i, 5] > 0.5:
            if _hit_sphere(px, py, pz, dx, dy, dz, spheres[i], tmax) > 0.0:
                return True
    return False


@njit(cache=True, fastmath=True, inline="always")
def _edge_term(ax, ay, az, bx, by, bz, nx, ny, nz):
    """Lambert edge term θ · n·(a×b)/|a×b|, θ = angle(a, b) = atan2(|a×b|, a·b) (scale-free: no normalising)."""
    qx = ay * bz - az * by
    qy = az * bx - ax * bz
    qz = ax * by - ay * bx
    ql = math.sqrt(qx * qx + qy * qy + qz * qz)
    if ql < 1e-15:
        return 0.0
    return math.atan2(ql, ax * bx + ay * by + az * bz) * (nx * qx + ny * qy + nz * qz) / ql


@njit(cache=True, fastmath=True)
def _polygon_irradiance(px, py, pz, nx, ny, nz, quad):
    """Lambert's exact irradiance factor of a uniform quad emitter (unoccluded), clipped to the hemisphere.

    E/L = |Σ_edges acos(û_i·û_j) n·(û_i×û_j)/|û_i×û_j|| / 2 over the polygon clipped to n·x ≥ 0 (streamed
    Sutherland–Hodgman, no allocation).
    """
    x0 = quad[0] - px
    y0 = quad[1] - py
    z0 = quad[2] - pz
    s = 0.0
    have_first = False
    fx = fy = fz = 0.0  # first emitted vertex
    qx = qy = qz = 0.0  # previous emitted vertex
    for i in range(4):
        # corners: c0, c0 + e1, c0 + e1 + e2, c0 + e2
        ai = 1.0 if (i == 1 or i == 2) else 0.0
        bi = 1.0 if (i == 2 or i == 3) else 0.0
        j = (i + 1) % 4
        aj = 1.0 if (j == 1 or j == 2) else 0.0
        bj = 1.0 if (j == 2 or j == 3) else 0.0
        cix = x0 + ai * quad[3] + bi * quad[6]
        ciy = y0 + ai * quad[4] + bi * quad[7]
        ciz = z0 + ai * quad[5] + bi * quad[8]
        cjx = x0 + aj * quad[3] + bj * quad[6]
        cjy = y0 + aj * quad[4] + bj * quad[7]
        cjz = z0 + aj * quad[5] + bj * quad[8]
        di = nx * cix + ny * ciy + nz * ciz
        dj = nx * cjx + ny * cjy + nz * cjz
        for e in range(2):
            emit = False
            if e == 0 and di >= 0.0:
                vx, vy, vz = cix, ciy, ciz
                emit = True
            elif e == 1 and (di >= 0.0) != (dj >= 0.0):
                f = di / (di - dj)
                vx = cix + f * (cjx - cix)
                vy = ciy + f * (cjy - ciy)
                vz = ciz + f * (cjz - ciz)
                emit = True
            if emit:
                if have_first:
                    s += _edge_term(qx, qy, qz, vx, vy, vz, nx, ny, nz)
                else:
                    fx, fy, fz = vx, vy, vz
                    have_first = True
                qx, qy, qz = vx, vy, vz
    if not have_first:
        return 0.0
    s += _edge_term(qx, qy, qz, fx, fy, fz, nx, ny, nz)
    return abs(s) * 0.5


@njit(cache=True, fastmath=True)
def _sun_through_window(px, py, pz, sx, sy, sz, win, lo, hi):
    """Distance scale t at which p + t·s leaves the room through the window decal ``win``, or -1."""
    t, face = _room_exit(px, py, pz, sx, sy, sz, lo, hi)
    if face != int(win[0]):
        return -1.0
    u, v = _face_uv(face, px + t * sx, py + t * sy, pz + t * sz)
    if win[1] <= u <= win[2] and win[3] <= v <= win[4]:
        return t
    return -1.0


@njit(cache=True, fastmath=True)
def shade(ox, oy, oz, dx, dy, dz, t, mat_i, nx, ny, nz, u, v, fw, lo, hi, face_mat, decals, boxes, spheres,
          materials, points, sun, areas, ambient, specular_on):
    """Outgoing linear radiance (r, g, b) towards the camera at the hit found by :func:`trace`."""
    mat = materials[mat_i]
    kind = int(mat[M_KIND])
    if kind == KIND_EMITTER:
        return mat[M_A1], mat[M_A1 + 1], mat[M_A1 + 2]
    if kind == KIND_WINDOW:
        # sky: brighter towards the top, soft clouds (u, v are metres inside the window)
        cl = _fbm(u, v, 0.5, fw, np.int64(mat[M_SEED]), 5)
        f = (0.75 + 0.35 * v / max(mat[M_SCALE], 1e-3)) * (1.0 + 0.6 * cl)
        return mat[M_A1] * f, mat[M_A1 + 1] * f, mat[M_A1 + 2] * f
    dl = math.sqrt(dx * dx + dy * dy + dz * dz)
    vx = -dx / dl
    vy = -dy / dl
    vz = -dz / dl
    if nx * vx + ny * vy + nz * vz < 0.0:  # see the back of a face: flip (thin geometry)
        nx, ny, nz = -nx, -ny, -nz
    ar, ag, ab = _albedo(mat, u, v, fw)
    px = ox + t * dx + nx * 1e-5
    py = oy + t * dy + ny * 1e-5
    pz = oz + t * dz + nz * 1e-5
    amb = 0.75 + 0.25 * nz  # hemispherical ambient: more indirect light from above
    er = ambient[0] * amb
    eg = ambient[1] * amb
    eb = ambient[2] * amb
    ks = mat[M_KS] if specular_on else 0.0
    shine = mat[M_SHINE]
    sr = 0.0
    sg = 0.0
    sb = 0.0
    norm_spec = (shine + 8.0) / (8.0 * math.pi)
    for i in range(points.shape[0]):
        lx = points[i, 0] - px
        ly = points[i, 1] - py
        lz = points[i, 2] - pz
        r2 = lx * lx + ly * ly + lz * lz
        r = math.sqrt(r2)
        cos = (nx * lx + ny * ly + nz * lz) / r
        if cos <= 0.0:
            continue
        if _occluded(px, py, pz, lx, ly, lz, 1.0 - 1e-4, boxes, spheres):
            continue
        w = cos / r2
        er += points[i, 3] * w
        eg += points[i, 4] * w
        eb += points[i, 5] * w
        if ks > 0.0:
            hx = lx / r + vx
            hy = ly / r + vy
            hz = lz / r + vz
            hl = math.sqrt(hx * hx + hy * hy + hz * hz) + 1e-12
            nh = max(0.0, (nx * hx + ny * hy + nz * hz) / hl)
            sp = ks * norm_spec * nh ** shine * w
            sr += points[i, 3] * sp
            sg += points[i, 4] * sp
            sb += points[i, 5] * sp
    for i in range(sun.shape[0]):
        sx = sun[i, 0]
        sy = sun[i, 1]
        sz = sun[i, 2]
        cos = nx * sx + ny * sy + nz * sz
        if cos <= 0.0:
            continue
        win = decals[int(sun[i, 6])]
        tw = _sun_through_window(px, py, pz, sx, sy, sz, win, lo, hi)
        if tw < 0.0:
            continue
        if _occluded(px, py, pz, sx, sy, sz, tw, boxes, spheres):
            continue
        er += sun[i, 3] * cos
        eg += sun[i, 4] * cos
        eb += sun[i, 5] * cos
        if ks > 0.0:
            hx = sx + vx
            hy = sy + vy
            hz = sz + vz
            hl = math.sqrt(hx * hx + hy * hy + hz * hz) + 1e-12
            nh = max(0.0, (nx * hx + ny * hy + nz * hz) / hl)
            sp = ks * norm_spec * nh ** shine * cos
            sr += sun[i, 3] * sp
            sg += sun[i, 4] * sp
            sb += sun[i, 5] * sp
    for i in range(areas.shape[0]):
        f = _polygon_irradiance(px, py, pz, nx, ny, nz, areas[i])
        er += areas[i, 9] * f
        eg += areas[i, 10] * f
        eb += areas[i, 11] * f
    if ks > 0.0:
        # mirror reflection of the room's emitters (windows, panels) — a sharp, view-dependent glint
        dn = dx * nx + dy * ny + dz * nz
        rx = dx - 2.0 * dn * nx
        ry = dy - 2.0 * dn * ny
        rz = dz - 2.0 * dn * nz
        tr, face = _room_exit(px, py, pz, rx, ry, rz, lo, hi)
        qu, qv = _face_uv(face, px + tr * rx, py + tr * ry, pz + tr * rz)
        k = _decal_at(face, qu, qv, decals)
        if k >= 0:
            em = materials[int(decals[k, 5])]
            if int(em[M_KIND]) != KIND_DIFFUSE:
                if not _occluded(px, py, pz, rx, ry, rz, tr, boxes, spheres):
                    sr += ks * em[M_A1]
                    sg += ks * em[M_A1 + 1]
                    sb += ks * em[M_A1 + 2]
    return ar * er * INV_PI + sr, ag * eg * INV_PI + sg, ab * eb * INV_PI + sb


@njit(cache=True, fastmath=True, parallel=True, nogil=True)
def render_frame(R, tvec, fx, fy, cx, cy, width, height, lo, hi, face_mat, decals, boxes_vis, boxes, spheres,
                 materials,
                 points, sun, areas, ambient, specular_on, include_emitters, weight, do_shade, do_geom,
                 out_rad, out_depth, out_mat):
    """Render one pinhole view (camera-to-world R, t) into the outputs.

    ``boxes_vis``: the boxes that can be in view (primary rays); ``boxes``: all of them (shadow rays).

    ``out_rad`` (H, W, 3) float32 is *accumulated* with ``weight`` (motion-blur sub-frames) when ``do_shade``;
    ``out_depth`` (z-depth, m) and ``out_mat`` (material id) are written when ``do_geom``.
    """
    for j in prange(height):
        yc = (j - cy) / fy
        for i in range(width):
            xc = (i - cx) / fx
            # d has camera-z component 1, so the hit parameter t is the z-depth
            dx = R[0, 0] * xc + R[0, 1] * yc + R[0, 2]
            dy = R[1, 0] * xc + R[1, 1] * yc + R[1, 2]
            dz = R[2, 0] * xc + R[2, 1] * yc + R[2, 2]
            t, m, nx, ny, nz, u, v = trace(tvec[0], tvec[1], tvec[2], dx, dy, dz, lo, hi, face_mat, decals,
                                           boxes_vis, spheres, materials, include_emitters)
            if do_geom:
                out_depth[j, i] = t
                out_mat[j, i] = m
            if do_shade:
                dl = math.sqrt(dx * dx + dy * dy + dz * dz)
                cosv = abs(nx * dx + ny * dy + nz * dz) / dl
                fw = t * dl / fx / max(cosv, 0.25)  # pixel footprint on the surface (m)
                r, g, b = shade(tvec[0], tvec[1], tvec[2], dx, dy, dz, t, m, nx, ny, nz, u, v, fw, lo, hi,
                                face_mat, decals, boxes, spheres, materials, points, sun, areas, ambient,
                                specular_on)
                out_rad[j, i, 0] += np.float32(r * weight)
                out_rad[j, i, 1] += np.float32(g * weight)
                out_rad[j, i, 2] += np.float32(b * weight)
