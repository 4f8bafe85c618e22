"""Reads the scene's ParaView particle files and draws one frame with matplotlib.

Read the ParaView particle files the scene writes (``vtk_interval``: YADE's ``VTKRecorder``)
and render one frame with matplotlib, for machines without ParaView (plain Python, no VTK).

The recorder writes XML unstructured grids (``.vtu``) with *appended*, base64-encoded,
zlib-compressed arrays (``header_type="UInt32"``): each array starts at its ``offset`` in the
text after the ``_`` marker with a base64 header [n_blocks, block_size, last_block_size,
compressed sizes ...] (UInt32), followed by the base64 of the concatenated compressed blocks.

    python3 -m postproc.vtu RUN/vtk/spheres-spheres.<step>.vtu --out frame.png
"""
from __future__ import annotations

import argparse
import base64
import math
import re
import sys
import zlib
from typing import Dict

import numpy as np

_DTYPES = {"Float32": "<f4", "Float64": "<f8", "Int32": "<i4", "Int64": "<i8", "UInt8": "u1", "UInt32": "<u4",
           "UInt64": "<u8"}


def _b64len(n_bytes: int) -> int:
    return 4 * int(math.ceil(n_bytes / 3.0))


def read_vtu(path: str) -> Dict[str, np.ndarray]:
    """Every point array of a VTKRecorder ``.vtu`` file (``Points`` as (n, 3); vectors (n, 3)).
    Raises ValueError (naming the file) on a layout it does not read."""
    raw = open(path, "rb").read()
    head_end = raw.find(b"<AppendedData")
    if head_end < 0:
        raise ValueError(f"{path}: no <AppendedData> block (not a VTKRecorder file?)")
    head = raw[:head_end].decode("latin-1")
    if 'header_type="UInt32"' not in head or "vtkZLibDataCompressor" not in head:
        raise ValueError(f"{path}: only UInt32 headers with zlib compression are read")
    m = re.search(rb'<AppendedData encoding="base64">\s*_', raw)
    if m is None:
        raise ValueError(f"{path}: the appended data is not base64-encoded")
    text = raw[m.end():]
    n_points = int(re.search(r'NumberOfPoints="\s*(\d+)', head).group(1))
    out: Dict[str, np.ndarray] = {}
    for tag in re.findall(r"<DataArray[^>]*>", head):
        name = re.search(r'Name="([^"]+)"', tag).group(1)
        dtype = _DTYPES[re.search(r'type="([^"]+)"', tag).group(1)]
        ncomp = int((re.search(r'NumberOfComponents="(\d+)"', tag) or [None, "1"])[1])
        off = int(re.search(r'offset="\s*(\d+)', tag).group(1))
        first = np.frombuffer(base64.b64decode(text[off:off + 16]), "<u4")
        n_blocks = int(first[0])
        hlen = _b64len(4 * (3 + n_blocks))
        header = np.frombuffer(base64.b64decode(text[off:off + hlen]), "<u4")
        csizes = header[3:3 + n_blocks].astype(int)
        data = base64.b64decode(text[off + hlen:off + hlen + _b64len(int(csizes.sum()))])
        pos, parts = 0, []
        for c in csizes:
            parts.append(zlib.decompress(data[pos:pos + c]))
            pos += c
        arr = np.frombuffer(b"".join(parts), dtype)
        out[name] = arr.reshape(-1, ncomp) if ncomp > 1 else arr
    if "Points" in out and out["Points"].shape[0] != n_points:
        raise ValueError(f"{path}: {out['Points'].shape[0]} points read, the header says {n_points}")
    return out


def render_frame(path: str, out_png: str, tube_radius: float = None) -> str:
    """Side view (x–z) and top view (x–y) of one sphere frame, discs of the true radius,
    coloured by the speed |v| (m/s)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import EllipseCollection

    d = read_vtu(path)
    p, r = d["Points"].astype(float), d["radii"]
    speed = np.linalg.norm(d["linVelVec"], axis=1) if "linVelVec" in d else np.zeros(len(r))
    fig, axes = plt.subplots(1, 2, figsize=(8, 5), gridspec_kw=dict(width_ratios=[1, 1]))
    order = np.argsort(p[:, 1])                       # far particles first in the side view
    for ax, (i, j), title in ((axes[0], (0, 2), "side (x-z)"), (axes[1], (0, 1), "top (x-y)")):
        idx = order if j == 2 else np.argsort(p[:, 2])
        col = EllipseCollection(2 * r[idx], 2 * r[idx], 0.0, units="xy", offsets=p[idx][:, [i, j]],
                                offset_transform=ax.transData, array=speed[idx], cmap="viridis",
                                edgecolors="k", linewidths=0.2)
        ax.add_collection(col)
        ax.set_xlim(p[:, i].min() - r.max(), p[:, i].max() + r.max())
        ax.set_ylim(p[:, j].min() - r.max(), p[:, j].max() + r.max())
        ax.set_aspect("equal")
        ax.set_title(title)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("z [m]" if j == 2 else "y [m]")
    fig.colorbar(col, ax=axes, label="speed |v| [m/s]", shrink=0.8)
    fig.suptitle(f"{len(r)} particles: {path.split('/')[-1]}")
    fig.savefig(out_png, dpi=120)
    plt.close(fig)
    return out_png


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m postproc.vtu", description=__doc__.splitlines()[0])
    ap.add_argument("vtu")
    ap.add_argument("--out", required=True, help="PNG to write")
    a = ap.parse_args(argv)
    try:
        print(render_frame(a.vtu, a.out))
    except (OSError, ValueError) as exc:
        print(f"postproc.vtu: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
