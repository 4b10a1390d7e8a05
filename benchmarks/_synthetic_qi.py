"""A synthetic JPK QI map of any grid size, laid out as the real QI file (benchmarks, tests).

The real ``fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data`` (afmformats' test data, in
``../shared/data/afm``) holds the first four pixels of a 128 x 128 QI map: a zip with the
map's ``header.properties`` (grid 128 x 128 over 10 um), ``shared-data/header.properties``
(the channels' encodings and conversions) and, per pixel, ``index/<i>/header.properties``
(its position), and two segments (extend, retract) of ``segment-header.properties`` plus
big-endian int32 channels ``height``, ``vDeflection``, ``measuredHeight``,
``smoothedMeasuredHeight`` (300 points each; one of the four approaches stopped at 297).

:func:`write_synthetic_qi` writes every pixel of an ``nx`` x ``ny`` grid with the file's
own headers (the grid size in ``header.properties`` set to ``nx`` x ``ny``): pixel ``i``
takes the headers and height words of real pixel ``i % 4`` at its own grid position, and a
synthetic deflection: a flat baseline with Gaussian noise (``noise`` [m]) and a hard-wall
contact (slope 1: deflection = contact height - measured height beyond it; the measured
height, the z sensor, is the one the preprocessing uses) ``depth`` [m] before the turning
point, with the extend setpoint written to match it. The words are decoded and encoded with
the file's own encoder and conversion factors (``shared-data/header.properties``: measured
height absolute = raw x m + o, nominal = absolute x m + o; deflection volts = raw x m + o,
distance = volts x sensitivity). Members are compressed as in the real
file. Nothing of the package's reader is used to write it (afmformats reads the result).
"""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

import numpy as np

TEMPLATE = (
    Path(__file__).resolve().parents[2]
    / "shared"
    / "data"
    / "afm"
    / "fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data"
)


def _set(text: str, key: str, value) -> str:
    """``text`` with the property ``key`` set to ``value`` (the key must be present)."""
    pat = re.compile(rf"^{re.escape(key)}=.*$", re.M)
    if not pat.search(text):
        raise KeyError(f"{key} not in the template header")
    return pat.sub(f"{key}={value}", text)


def _prop(text: str, key: str) -> str:
    m = re.search(rf"^{re.escape(key)}=(.*)$", text, re.M)
    if m is None:
        raise KeyError(f"{key} not in the template header")
    return m.group(1).strip()


def _num(text: str, key: str) -> float:
    return float(_prop(text, key))


def write_synthetic_qi(
    path,
    nx: int = 128,
    ny: int = 128,
    *,
    depth: float = 60e-9,
    noise: float = 0.3e-9,
    seed: int = 0,
    template=TEMPLATE,
):
    """Write an ``nx`` x ``ny`` QI map to ``path`` (see the module docstring); its path."""
    path = Path(path)
    rng = np.random.default_rng(seed)
    with zipfile.ZipFile(template) as zt:
        members = {i.filename: (zt.read(i.filename), i.compress_type) for i in zt.infolist()}
    general = members["header.properties"][0].decode("latin-1")
    shared = members["shared-data/header.properties"][0].decode("latin-1")
    pre = "quantitative-imaging-map.position-pattern.grid."
    size_x, size_y = _num(general, pre + "ulength"), _num(general, pre + "vlength")
    cx, cy = _num(general, pre + "xcenter"), _num(general, pre + "ycenter")
    general = _set(general, pre + "ilength", nx)
    general = _set(general, pre + "jlength", ny)
    # the channels' encodings (lcd-info.N blocks, as the file names them)
    assert _prop(shared, "lcd-info.1.channel.name") == "vDeflection"
    # the contact is placed against the measured height (the z sensor), which the
    # preprocessing uses when a curve has one: lcd-info.2, absolute -> nominal
    assert _prop(shared, "lcd-info.2.channel.name") == "measuredHeight"
    h_enc = (
        _num(shared, "lcd-info.2.encoder.scaling.multiplier"),
        _num(shared, "lcd-info.2.encoder.scaling.offset"),
    )
    conv = "lcd-info.2.conversion-set.conversion."
    h_nom = (
        _num(shared, conv + "nominal.scaling.multiplier"),
        _num(shared, conv + "nominal.scaling.offset"),
    )
    d_enc = (
        _num(shared, "lcd-info.1.encoder.scaling.multiplier"),
        _num(shared, "lcd-info.1.encoder.scaling.offset"),
    )
    sens = _num(shared, "lcd-info.1.conversion-set.conversion.distance.scaling.multiplier")
    setpoint_v = repr(depth / sens)  # the extend setpoint [V] matching the contact depth
    sp = "force-segment-header-info.0.settings.segment-settings.setpoint"
    shared = _set(shared, sp, setpoint_v)
    for key in ("relative-setpoint", "extend.setpoint"):
        general = _set(
            general, f"quantitative-imaging-map.settings.force-settings.{key}", setpoint_v
        )
    members["shared-data/header.properties"] = (
        shared.encode("latin-1"),
        members["shared-data/header.properties"][1],
    )
    pixels = sorted({int(m.group(1)) for n in members if (m := re.match(r"index/(\d+)/", n))})

    def height(p, seg):
        name = f"index/{p}/segments/{seg}/channels/measuredHeight.dat"
        raw = np.frombuffer(members[name][0], ">i4")
        return (raw * h_enc[0] + h_enc[1]) * h_nom[0] + h_nom[1]

    turn = {p: float(np.min(height(p, 0))) for p in pixels}
    pos = "quantitative-imaging-series.header.position."
    tip = (
        "force-segment-header.environment.xy-scanner-position-map.xy-scanner.tip-scanner.position."
    )
    with zipfile.ZipFile(path, "w") as zw:
        for name, (data, ctype) in members.items():
            if name == "index/" or not name.startswith("index/"):
                data = general.encode("latin-1") if name == "header.properties" else data
                zw.writestr(name, data, compress_type=ctype)
        for i in range(nx * ny):
            src = pixels[i % len(pixels)]
            x = cx - size_x / 2 + size_x / nx * (i % nx + 0.5)
            y = cy - size_y / 2 + size_y / ny * (i // nx + 0.5)
            h_c = turn[src] + depth
            for name, (data, ctype) in members.items():
                if not name.startswith(f"index/{src}/"):
                    continue
                out = f"index/{i}/" + name[len(f"index/{src}/") :]
                if name.endswith("/header.properties") and name.count("/") == 2:
                    text = data.decode("latin-1")
                    text = _set(_set(text, pos + "x", repr(x)), pos + "y", repr(y))
                    data = _set(text, pos.replace("position.", "position-index"), i).encode(
                        "latin-1"
                    )
                elif name.endswith("segment-header.properties"):
                    text = data.decode("latin-1")
                    data = _set(_set(text, tip + "x", repr(x)), tip + "y", repr(y)).encode(
                        "latin-1"
                    )
                elif name.endswith("vDeflection.dat"):
                    seg = int(name.split("/segments/")[1].split("/")[0])
                    h = height(src, seg)
                    d = np.maximum(h_c - h, 0.0) + rng.normal(0.0, noise, h.size)
                    raw = np.rint((d / sens - d_enc[1]) / d_enc[0])
                    data = raw.astype(">i4").tobytes()
                zw.writestr(out, data, compress_type=ctype)
    return path
