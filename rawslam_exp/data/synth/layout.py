"""The procedural room: geometry, materials and lights as flat arrays for the numba renderer.

World frame: x, y horizontal, z up (metres); the room spans [-X/2, X/2] × [-Y/2, Y/2] × [0, Z]. A table with
objects stands at the centre, crates stand around it and along the walls, a shelf and a cabinet stand against
two walls, posters hang on the walls, the window is in the +x wall. The camera walks an ellipse between the
central content and the walls (``trajectory.py``), so object placement keeps that band free.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .params import SynthParams
from .render import (FLAG_GLASS, FLAG_TEXTURED, FLAG_WALL, KIND_DIFFUSE, KIND_EMITTER, KIND_WINDOW, N_MAT_COLS,
                     TEX_CHECKER, TEX_FBM, TEX_PLAIN, TEX_PLANKS, TEX_PRINT, TEX_STRIPES)


@dataclass
class Scene:
    """Flat arrays the renderer takes, plus the material legend (``materials.json`` in the scene folder)."""

    lo: np.ndarray
    hi: np.ndarray
    face_mat: np.ndarray  # (6,) int64: -x, +x, -y, +y, floor, ceiling
    decals: np.ndarray  # (K, 6): face, u0, u1, v0, v1, material
    boxes: np.ndarray  # (B, 11): cx cy cz hx hy hz cos sin material casts_shadow index
    spheres: np.ndarray  # (S, 6): cx cy cz r material casts_shadow
    materials: np.ndarray  # (M, N_MAT_COLS)
    points: np.ndarray  # (P, 6): x y z I_r I_g I_b
    sun: np.ndarray  # (0|1, 7): direction to the sun, E_rgb, window decal index
    areas: np.ndarray  # (A, 13): corner, edge1, edge2, L_rgb, decal index
    ambient: np.ndarray  # (3,)
    legend: list[dict] = field(default_factory=list)
    table_center: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def boxes_in_view(self, c2w: np.ndarray, fx: float, fy: float, width: int, height: int) -> np.ndarray:
        """Boxes whose bounding sphere meets the view frustum (primary rays need only these)."""
        b = self.boxes
        c = (b[:, :3] - c2w[:3, 3]) @ c2w[:3, :3]  # centres in camera coordinates
        r = np.linalg.norm(b[:, 3:6], axis=1)
        tx, ty = (width / 2 + 1) / fx, (height / 2 + 1) / fy
        ok = (c[:, 2] > -r)
        ok &= (np.abs(c[:, 0]) - c[:, 2] * tx) / np.hypot(1, tx) < r
        ok &= (np.abs(c[:, 1]) - c[:, 2] * ty) / np.hypot(1, ty) < r
        return np.ascontiguousarray(b[ok])

    def textured_ids(self) -> np.ndarray:
        return np.array([i for i, m in enumerate(self.legend) if m["textured"]], dtype=np.int64)

    def hole_ids(self, dark_albedo: float) -> np.ndarray:
        """Materials that return no depth: windows, emitters, glass-like and very dark surfaces."""
        return np.array([i for i, m in enumerate(self.legend)
                         if m["kind"] != "diffuse" or m["glass"] or m["albedo_max"] < dark_albedo], dtype=np.int64)


class _Materials:
    def __init__(self, rng: np.random.Generator):
        self.rows: list[np.ndarray] = []
        self.legend: list[dict] = []
        self.rng = rng

    def add(self, name, kind=KIND_DIFFUSE, a1=(0.5, 0.5, 0.5), a2=None, tex=TEX_PLAIN, scale=0.2, ks=0.0,
            shine=50.0, flags=0, contrast=1.0) -> int:
        a1 = np.maximum(np.asarray(a1, float), 1e-4)
        a2 = a1 if a2 is None else np.maximum(np.asarray(a2, float), 1e-4)
        row = np.zeros(N_MAT_COLS)
        row[0] = kind
        row[1:4] = a1
        row[4:7] = a2
        row[7] = tex
        row[8] = scale
        row[9] = int(self.rng.integers(1, 2**20))
        row[10] = ks
        row[11] = shine
        if tex != TEX_PLAIN and kind == KIND_DIFFUSE:
            flags |= FLAG_TEXTURED
        row[12] = flags
        row[13] = contrast
        self.rows.append(row)
        kinds = {KIND_DIFFUSE: "diffuse", KIND_EMITTER: "emitter", KIND_WINDOW: "window"}
        self.legend.append({"id": len(self.legend), "name": name, "kind": kinds[kind],
                            "textured": bool(flags & FLAG_TEXTURED), "glass": bool(flags & FLAG_GLASS),
                            "wall": bool(flags & FLAG_WALL),
                            "albedo_max": float(max(a1.max(), a2.max())) if kind == KIND_DIFFUSE else 1.0,
                            "specular": float(ks)})
        return len(self.rows) - 1


#: table-local (u, v) places of bare bulbs and candles (metres from the table centre)
TABLE_LAMP_SPOTS = [(-0.45, 0.18), (0.5, -0.16)]
CANDLE_SPOTS = [(-0.5, -0.2), (0.1, 0.24), (0.55, -0.12), (-0.05, -0.27), (0.62, 0.3)]


def _rand_color(rng, lo=0.25, hi=0.8):
    """A saturated-ish albedo colour."""
    base = rng.uniform(lo, hi)
    tint = rng.dirichlet([2.0, 2.0, 2.0]) * 3.0  # mean 1 per channel
    return np.clip(base * (0.6 + 0.4 * tint), 0.03, 0.9)


def _textured_object_material(mats: _Materials, rng, name: str, p: SynthParams, *, glossy_prob=0.35) -> int:
    """A textured object: a bright colour log-mixed with a dark one (≈10–25× darker), a pattern, maybe gloss."""
    tex = int(rng.choice([TEX_PRINT, TEX_CHECKER, TEX_STRIPES, TEX_FBM, TEX_PRINT]))
    a1 = _rand_color(rng, 0.3, 0.85)
    a2 = _rand_color(rng, 0.3, 0.85) * rng.uniform(0.04, 0.1)
    scale = {TEX_PRINT: rng.uniform(0.06, 0.15), TEX_CHECKER: rng.uniform(0.025, 0.07),
             TEX_STRIPES: rng.uniform(0.02, 0.06), TEX_FBM: rng.uniform(0.08, 0.2)}[tex]
    glossy = rng.uniform() < glossy_prob
    return mats.add(name, a1=a1, a2=a2, tex=tex, scale=scale, ks=rng.uniform(0.04, 0.15) if glossy else 0.0,
                    shine=rng.uniform(40, 200), contrast=rng.uniform(1.0, 1.6))


def _yaw_box(c, h, yaw, mat, shadow=1.0):
    return [c[0], c[1], c[2], h[0], h[1], h[2], math.cos(yaw), math.sin(yaw), mat, shadow]


def _ellipse_rho(x, y, p: SynthParams) -> float:
    return math.hypot(x / p.path_radius_x_m, y / p.path_radius_y_m)


def build_scene(p: SynthParams, rng: np.random.Generator) -> Scene:
    """Lay out the room for ``p`` (layout drawn from ``rng``; lights set by the preset's lighting fields)."""
    X, Y, Z = p.room_size_m
    lo = np.array([-X / 2, -Y / 2, 0.0])
    hi = np.array([X / 2, Y / 2, Z])
    mats = _Materials(rng)
    ls = p.light_scale

    # --- room faces ----------------------------------------------------------------------------------------
    wall_rgb = np.array([0.62, 0.6, 0.56])
    if p.textureless_walls:
        wall = mats.add("wall", a1=wall_rgb, flags=FLAG_WALL)
        ceiling = mats.add("ceiling", a1=(0.78, 0.78, 0.76), flags=FLAG_WALL)
    else:
        wall = mats.add("wall", a1=wall_rgb, a2=wall_rgb * 0.55, tex=TEX_FBM, scale=0.4, contrast=0.8,
                        flags=FLAG_WALL)
        ceiling = mats.add("ceiling", a1=(0.78, 0.78, 0.76), a2=(0.5, 0.5, 0.48), tex=TEX_FBM, scale=0.5,
                           contrast=0.6, flags=FLAG_WALL)
    floor = mats.add("floor", a1=(0.42, 0.27, 0.15), a2=(0.05, 0.03, 0.02), tex=TEX_PLANKS, scale=0.16,
                     ks=0.03, shine=30, contrast=0.9)
    face_mat = np.array([wall, wall, wall, wall, floor, ceiling], dtype=np.int64)

    decals: list[list[float]] = []
    areas: list[list[float]] = []

    # --- window in the +x wall (face 1; u = y, v = z) -------------------------------------------------------
    win_u = (-0.9, 0.9)
    win_v = (0.85, 2.2)
    win_idx = -1
    if p.window_radiance > 0 or p.sun_irradiance > 0:
        L = p.window_radiance * ls * np.asarray(p.window_rgb)
        wm = mats.add("window", kind=KIND_WINDOW, a1=L, scale=win_v[1] - win_v[0], flags=FLAG_GLASS)
        win_idx = len(decals)
        decals.append([1, win_u[0], win_u[1], win_v[0], win_v[1], wm])
        if p.window_radiance > 0:
            mean_sky = 0.75 + 0.35 * 0.5  # mean of the sky gradient in render.shade
            areas.append([hi[0], win_u[0], win_v[0], 0, win_u[1] - win_u[0], 0, 0, 0, win_v[1] - win_v[0],
                          *(L * mean_sky), win_idx])
    else:
        # a closed window (shutters): a plain dark-grey decal, no light
        wm = mats.add("shutter", a1=(0.25, 0.25, 0.27), flags=FLAG_WALL)
        decals.append([1, win_u[0], win_u[1], win_v[0], win_v[1], wm])

    # --- ceiling panels (face 5; u = x, v = y) ---------------------------------------------------------------
    if p.ceiling_panels > 0 and p.panel_radiance > 0:
        L = p.panel_radiance * ls * np.array([1.0, 0.98, 0.95])
        pm = mats.add("ceiling_panel", kind=KIND_EMITTER, a1=L)
        xs = np.linspace(-X / 4, X / 4, p.ceiling_panels) if p.ceiling_panels > 1 else [0.0]
        for x in xs:
            u0, u1, v0, v1 = x - 0.6, x + 0.6, -0.3, 0.3
            decals.append([5, u0, u1, v0, v1, pm])
            areas.append([u0, v0, hi[2], u1 - u0, 0, 0, 0, v1 - v0, 0, *L, len(decals) - 1])

    # --- posters --------------------------------------------------------------------------------------------
    if p.posters:
        for face, umax in ((0, Y / 2), (2, X / 2), (3, X / 2)):
            w, h = rng.uniform(0.6, 1.0), rng.uniform(0.5, 0.8)
            uc = rng.uniform(-umax + w, umax - w)
            vc = rng.uniform(1.1, 1.7)
            pm = mats.add(f"poster_{face}", a1=_rand_color(rng, 0.4, 0.85), a2=_rand_color(rng, 0.3, 0.8) * 0.06,
                          tex=TEX_PRINT, scale=rng.uniform(0.08, 0.2), contrast=1.4)
            decals.append([face, uc - w / 2, uc + w / 2, vc - h / 2, vc + h / 2, pm])

    boxes: list[list[float]] = []
    spheres: list[list[float]] = []
    points: list[list[float]] = []

    # --- table ----------------------------------------------------------------------------------------------
    tyaw = rng.uniform(-0.15, 0.15)
    t_top = 0.76
    thx, thy, thz = 0.8, 0.45, 0.025
    top = mats.add("table_top", a1=(0.5, 0.33, 0.2), a2=(0.06, 0.035, 0.02), tex=TEX_FBM, scale=0.25,
                   ks=0.06, shine=60, contrast=1.3)
    boxes.append(_yaw_box((0.0, 0.0, t_top - thz), (thx, thy, thz), tyaw, top))
    leg = mats.add("table_leg", a1=(0.08, 0.08, 0.09), ks=0.1, shine=80)
    c, s = math.cos(tyaw), math.sin(tyaw)
    for sx in (-1, 1):
        for sy in (-1, 1):
            lx, ly = sx * (thx - 0.06), sy * (thy - 0.06)
            boxes.append(_yaw_box((c * lx - s * ly, s * lx + c * ly, (t_top - 2 * thz) / 2),
                                  (0.025, 0.025, (t_top - 2 * thz) / 2), tyaw, leg))
    surface_z = t_top

    def table_xy(u, v):
        return c * u - s * v, s * u + c * v

    taken: list[tuple[float, float, float]] = []  # (u, v, radius) on the table, table-local

    def free_spot(rad, tries=60):
        for _ in range(tries):
            u = rng.uniform(-thx + rad + 0.03, thx - rad - 0.03)
            v = rng.uniform(-thy + rad + 0.03, thy - rad - 0.03)
            if all(math.hypot(u - a, v - b) > rad + r + 0.03 for a, b, r in taken):
                taken.append((u, v, rad))
                return u, v
        return None

    # lamp on the table (first of n_lamps): reserved first so that objects stand around it
    # Lights stand at fixed places on the table (their placement, not the seed, sets how the light is
    # distributed, and nothing sits next to a wall: no bright inverse-square blobs on walls); objects keep
    # clear of them (no near field either).
    lamp_spots = []
    for (u, v) in TABLE_LAMP_SPOTS[:min(p.n_lamps, len(TABLE_LAMP_SPOTS))]:
        taken.append((u, v, 0.2))
        lamp_spots.append((*table_xy(u, v), surface_z, 1.12))
    candle_spots = []
    for (u, v) in CANDLE_SPOTS[:min(p.n_candles, len(CANDLE_SPOTS))]:
        taken.append((u, v, 0.16))
        candle_spots.append((*table_xy(u, v), surface_z))

    for k in range(p.n_table_objects):
        hx, hy, hz = rng.uniform(0.04, 0.14), rng.uniform(0.04, 0.12), rng.uniform(0.04, 0.17)
        spot = free_spot(math.hypot(hx, hy))
        if spot is None:
            continue
        x, y = table_xy(*spot)
        m = _textured_object_material(mats, rng, f"table_obj_{k}", p)
        boxes.append(_yaw_box((x, y, surface_z + hz), (hx, hy, hz), tyaw + rng.uniform(-0.8, 0.8), m))
    if p.glass_objects:
        spot = free_spot(0.06)
        if spot is not None:
            x, y = table_xy(*spot)
            gm = mats.add("glass", a1=(0.05, 0.06, 0.06), ks=0.5, shine=400, flags=FLAG_GLASS)
            boxes.append(_yaw_box((x, y, surface_z + 0.14), (0.05, 0.05, 0.14), rng.uniform(0, 1), gm, 0.0))
    if p.dark_objects:
        spot = free_spot(0.09)
        if spot is not None:
            x, y = table_xy(*spot)
            dm = mats.add("black_object", a1=(0.018, 0.018, 0.02), ks=0.03, shine=20)
            boxes.append(_yaw_box((x, y, surface_z + 0.06), (0.09, 0.06, 0.06), rng.uniform(0, 1), dm))
    spot = free_spot(0.08)
    if spot is not None:
        x, y = table_xy(*spot)
        bm = mats.add("ball", a1=_rand_color(rng, 0.4, 0.8), a2=_rand_color(rng, 0.3, 0.8) * 0.07,
                      tex=TEX_CHECKER, scale=0.04, ks=0.2, shine=120, contrast=1.0)
        spheres.append([x, y, surface_z + 0.08, 0.08, bm, 1.0])

    # --- furniture against walls ----------------------------------------------------------------------------
    shelf = mats.add("shelf_books", a1=_rand_color(rng, 0.4, 0.8), a2=_rand_color(rng, 0.3, 0.7) * 0.06,
                     tex=TEX_STRIPES, scale=0.035, contrast=1.2)
    boxes.append(_yaw_box((rng.uniform(-1.6, -0.4), Y / 2 - 0.19, 0.9), (0.6, 0.18, 0.9), 0.0, shelf))
    cab = mats.add("cabinet", a1=(0.55, 0.4, 0.28), a2=(0.07, 0.05, 0.035), tex=TEX_PLANKS, scale=0.12,
                   ks=0.05, shine=40, contrast=1.1)
    cab_x = rng.uniform(0.4, 1.6)
    boxes.append(_yaw_box((cab_x, -Y / 2 + 0.26, 0.45), (0.5, 0.25, 0.45), 0.0, cab))

    # --- crates on the floor: near the table (ρ < 0.6) or along the walls (ρ > 1.3) --------------------------
    placed = 0
    for _ in range(400):
        if placed >= p.n_floor_boxes:
            break
        hx, hy, hz = rng.uniform(0.12, 0.28), rng.uniform(0.12, 0.28), rng.uniform(0.1, 0.32)
        x, y = rng.uniform(lo[0] + 0.35, hi[0] - 0.35), rng.uniform(lo[1] + 0.35, hi[1] - 0.35)
        r = math.hypot(hx, hy)
        rho = _ellipse_rho(x, y, p)
        margin = r / min(p.path_radius_x_m, p.path_radius_y_m)
        if not (rho + margin < 0.72 or rho - margin > 1.3):
            continue
        if abs(x) < thx + r + 0.05 and abs(y) < thy + r + 0.05:
            continue  # under / against the table
        if x + r > hi[0] - 0.02 or x - r < lo[0] + 0.02 or y + r > hi[1] - 0.4 or y - r < lo[1] + 0.55:
            continue  # keep clear of the shelf and cabinet walls
        if any(math.hypot(x - b[0], y - b[1]) < r + math.hypot(b[3], b[4]) + 0.05 for b in boxes[5:]):
            continue
        m = _textured_object_material(mats, rng, f"crate_{placed}", p, glossy_prob=0.15)
        boxes.append(_yaw_box((x, y, hz), (hx, hy, hz), rng.uniform(0, math.pi), m))
        placed += 1
    # a matte ball on the floor, near the table
    fm = mats.add("floor_ball", a1=_rand_color(rng, 0.4, 0.8), a2=_rand_color(rng, 0.3, 0.8) * 0.08,
                  tex=TEX_FBM, scale=0.1, contrast=1.4)
    ang = rng.uniform(0, 2 * math.pi)
    spheres.append([1.05 * math.cos(ang), 0.8 * math.sin(ang), 0.16, 0.16, fm, 1.0])

    # --- lights ---------------------------------------------------------------------------------------------
    lamp_rgb = np.asarray(p.lamp_rgb)
    stand = mats.add("lamp_stand", a1=(0.1, 0.1, 0.1), ks=0.2, shine=100)
    r_bulb = 0.035
    for k, (x, y, zb, zl) in enumerate(lamp_spots):
        I = p.lamp_intensity * ls * lamp_rgb
        bm = mats.add(f"bulb_{k}", kind=KIND_EMITTER, a1=I / (math.pi * r_bulb**2))
        spheres.append([x, y, zl, r_bulb, bm, 0.0])
        h = (zl - r_bulb - 0.01 - zb) / 2
        boxes.append(_yaw_box((x, y, zb + h), (0.008, 0.008, h), 0.0, stand))
        points.append([x, y, zl, *I])
    wax = mats.add("candle_wax", a1=(0.8, 0.74, 0.6))
    r_flame = 0.008
    for k, (x, y, zb) in enumerate(candle_spots):
        hz = rng.uniform(0.04, 0.08)
        boxes.append(_yaw_box((x, y, zb + hz), (0.018, 0.018, hz), rng.uniform(0, 1), wax))
        I = p.candle_intensity * ls * np.asarray(p.candle_rgb)
        fm_ = mats.add(f"flame_{k}", kind=KIND_EMITTER, a1=I / (math.pi * r_flame**2))
        zf = zb + 2 * hz + 0.018
        spheres.append([x, y, zf, r_flame, fm_, 0.0])
        points.append([x, y, zf, *I])

    sun = np.zeros((0, 7))
    if p.sun_irradiance > 0 and win_idx >= 0:
        el, az = math.radians(p.sun_elevation_deg), math.radians(p.sun_azimuth_deg)
        d = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        sun = np.array([[*d, *(p.sun_irradiance * ls * np.asarray(p.sun_rgb)), win_idx]])

    def arr(rows, ncol):
        return np.asarray(rows, dtype=np.float64).reshape(-1, ncol)

    boxes_arr = arr(boxes, 10)
    boxes_arr = np.hstack([boxes_arr, np.arange(len(boxes_arr), dtype=np.float64)[:, None]])
    return Scene(lo=lo, hi=hi, face_mat=face_mat, decals=arr(decals, 6), boxes=boxes_arr,
                 spheres=arr(spheres, 6), materials=np.asarray(mats.rows, dtype=np.float64), points=arr(points, 6),
                 sun=sun, areas=arr(areas, 13),
                 ambient=p.ambient * ls * np.asarray(p.ambient_rgb, dtype=np.float64),
                 legend=mats.legend, table_center=np.array([0.0, 0.0, surface_z]))
