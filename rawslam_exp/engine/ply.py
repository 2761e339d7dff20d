"""Standard 3DGS ``.ply`` export of a :class:`GaussianMap` (the layout of 3DGS / MonoGS ``save_ply``).

One ``vertex`` element, binary little-endian float32 properties in this order::

    x y z nx ny nz f_dc_0 f_dc_1 f_dc_2 f_rest_0 … f_rest_{n_rest-1} opacity scale_0 scale_1 scale_2
    rot_0 rot_1 rot_2 rot_3

``opacity`` is the logit, ``scale_*`` the log scales (an isotropic map's one scale written to all three),
``rot_*`` the raw w x y z quaternion, normals zero, ``f_rest`` zeros (45 by default, the degree-3 layout
every 3DGS viewer reads; 0 is MonoGS's own degree-0 layout).

Colour: viewers decode ``c = 0.5 + C0·f_dc``. ``linear`` maps write their SH-DC features as they are;
``log`` and ``mlp`` maps write ``f_dc = (c − 0.5)/C0`` of the activated linear colour ``c`` (for ``mlp``
without a view direction), so a viewer shows the linear radiance (dark and unclipped above 1 for HDR,
as the map holds it); the log features themselves are not stored.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from rawslam_exp.hdr.color import rgb_to_sh

from .gaussians import GaussianMap


def ply_attribute_names(n_rest: int = 45) -> list[str]:
    """Property names of the standard 3DGS layout, in file order."""
    names = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
    names += [f"f_rest_{i}" for i in range(n_rest)]
    names += ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    return names


def export_ply(gmap: GaussianMap, path: str | Path, n_rest: int = 45) -> Path:
    """Write ``gmap`` to ``path`` as a standard 3DGS binary little-endian ``.ply``; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with torch.no_grad():
        n = len(gmap)
        if gmap.color_param.name == "linear":
            f_dc = gmap.features.detach()[:, :3]
        else:
            f_dc = rgb_to_sh(gmap.color_param.colors(gmap.features.detach()))
        log_s = gmap.log_scales.detach()
        if log_s.shape[1] == 1:
            log_s = log_s.expand(-1, 3)
        cols = {
            "x": gmap.means[:, 0], "y": gmap.means[:, 1], "z": gmap.means[:, 2],
            "f_dc_0": f_dc[:, 0], "f_dc_1": f_dc[:, 1], "f_dc_2": f_dc[:, 2],
            "opacity": gmap.opacity_logits,
            "scale_0": log_s[:, 0], "scale_1": log_s[:, 1], "scale_2": log_s[:, 2],
            "rot_0": gmap.quats[:, 0], "rot_1": gmap.quats[:, 1], "rot_2": gmap.quats[:, 2], "rot_3": gmap.quats[:, 3],
        }
        names = ply_attribute_names(n_rest)
        data = np.zeros(n, dtype=[(k, "<f4") for k in names])
        for k, v in cols.items():
            data[k] = v.detach().cpu().to(torch.float64).numpy()
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {n}"]
    header += [f"property float {k}" for k in names]
    header += ["end_header"]
    with open(path, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        fh.write(data.tobytes())
    return path


_PLY_TYPES = {"float": "f4", "float32": "f4", "double": "f8", "float64": "f8", "uchar": "u1", "uint8": "u1",
              "char": "i1", "int8": "i1", "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
              "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4"}


def read_ply(path: str | Path) -> dict[str, np.ndarray]:
    """Read the ``vertex`` element of a binary (little- or big-endian) ``.ply`` with scalar properties →
    ``{property name: (N,) array}``, in file order. Enough for 3DGS files and the round-trip test."""
    path = Path(path)
    raw = path.read_bytes()
    end = raw.find(b"end_header")
    if not raw.startswith(b"ply") or end < 0:
        raise ValueError(f"{path}: not a PLY file (no 'ply' magic or 'end_header')")
    body_start = raw.index(b"\n", end) + 1
    lines = raw[:end].decode("ascii").splitlines()
    fmt, n, props, in_vertex = None, 0, [], False
    for line in lines:
        tok = line.split()
        if not tok:
            continue
        if tok[0] == "format":
            fmt = tok[1]
        elif tok[0] == "element":
            in_vertex = tok[1] == "vertex"
            if in_vertex:
                n = int(tok[2])
            elif not props:
                raise ValueError(f"{path}: element {tok[1]!r} before 'vertex' is not supported")
        elif tok[0] == "property" and in_vertex:
            if tok[1] == "list":
                raise ValueError(f"{path}: list property {tok[-1]!r} in 'vertex' is not supported")
            props.append((tok[2], _PLY_TYPES[tok[1]]))
    order = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(fmt)
    if order is None:
        raise ValueError(f"{path}: format {fmt!r} not supported (expected binary_little_endian or binary_big_endian)")
    dtype = np.dtype([(k, order + t) for k, t in props])
    arr = np.frombuffer(raw, dtype=dtype, count=n, offset=body_start)
    return {k: np.array(arr[k]) for k, _ in props}
