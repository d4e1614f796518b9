"""Generate the default rig: a human head with MPEG-4 FAP shape keys, as rigs/default_head.usdc.

    python rigs/generate_head.py [OUT.usdc]

Also writes the default rig's mapping table (FAPs to its keys) beside it.

Deterministic, from code only. The head is an ellipsoid shell shaped by smooth
fields (jaw taper, chin, cheeks, nose, brow, eye sockets, lips) on a latitude /
longitude grid that is dense around the mouth. The mouth is a slit along one
latitude row: inside it the upper lip's edge vertices are duplicates of the lower
lip's, so the neutral mouth is closed and any key that moves one side opens it.
Behind the lips: a dark mouth cavity and upper and lower teeth; eyeballs with
iris and pupil sit in the sockets. Skin, lips, teeth, cavity, eye white and iris
get vertex colours and UsdPreviewSurface materials.

Every FAP key is built at its reference magnitude R (FAPU per unit weight, see
REFERENCE) so that weight = FAP / R, and moves its own feature point by exactly
R FAPU along the FAP's direction, with smooth falloff around it. Axes: +X is the
face's own left, -Y forward (the face looks toward -Y), +Z up; metres.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from liptrack.model.retarget import default_rig_mapping, write_mapping  # noqa: E402
from liptrack.model.rig import Material, Rig, write_rig  # noqa: E402

OUT = ROOT / "rigs" / "default_head.usdc"
MAP_OUT = ROOT / "rigs" / "default_head.map.json"

# Proportions (metres), after adult anthropometric means.
A, B, C = 0.076, 0.098, 0.118  # half width, half depth, half height of the skull ellipsoid
Z_MOUTH = -0.042  # the line where the lips meet (stomion)
W_OUT = 0.026  # half mouth width: MW = 52 mm (cheilion to cheilion)
W_SLIT = 0.0255  # half length of the slit between the lips: its ends are the corners
H_UPPER, H_LOWER = 0.0090, 0.0105  # vermilion heights at the middle
Z_NOSE_BASE = Z_MOUTH + 0.40 * 2 * W_OUT  # refined below from the grid's real mouth width
EYE_X, EYE_Z, EYE_R = 0.031, 0.030, 0.0118

#: Reference magnitude of each FAP's keys, in FAPU: weight 1 = this FAP value.
#: Half an MNS (or MW) for the lips, a whole MNS for the jaw (its range is 0..1080).
REFERENCE = {3: 1024.0}
LIP_REFERENCE = 512.0

SKIN = (0.80, 0.56, 0.44)
LIPS = (0.62, 0.25, 0.25)
TEETH = (0.90, 0.88, 0.80)
CAVITY = (0.06, 0.015, 0.02)
EYE_WHITE = (0.92, 0.92, 0.90)
IRIS = (0.20, 0.28, 0.42)
PUPIL = (0.02, 0.02, 0.02)


def smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def bump(d):
    """1 at 0, 0 from 1 on, smooth (cos^2)."""
    d = np.clip(np.abs(d), 0.0, 1.0)
    return np.cos(0.5 * np.pi * d) ** 2


def upper_boundary(x):
    """Height of the upper lip's outer edge (vermilion border) above the stomion, with a cupid's bow."""
    t = np.clip(np.abs(x) / W_OUT, 0, 1)
    bow = 1.0 - 0.16 * np.exp(-((x / 0.0045) ** 2)) + 0.06 * np.exp(-(((np.abs(x) - 0.006) / 0.004) ** 2))
    return H_UPPER * (1 - t**2) ** 0.55 * bow


def lower_boundary(x):
    t = np.clip(np.abs(x) / W_OUT, 0, 1)
    return H_LOWER * (1 - t**2) ** 0.7


# -- the skin shell ---------------------------------------------------------------------


def _columns():
    """Longitudes (radians, 0 = front), dense on the face."""
    u = -1 + 2 * np.arange(128) / 128.0  # includes 0 (the face's midline) and -1 (the back)
    return np.pi * (0.28 * u + 0.72 * u**3)


def _corner_columns(theta):
    """Columns of the corners: where the slit closes. The inner (2.4, 2.5) and outer (8.3, 8.4)
    corners are the same commissure, as on a real mouth, so both sets of FAP keys and the
    tracker's corners agree on one point."""
    x = _shape(theta, np.full_like(theta, Z_MOUTH))[:, 0]
    front = np.cos(theta) > 0
    slit = np.flatnonzero((np.abs(x) < W_SLIT) & front)
    left_in = slit[np.argmax(x[slit])] + 1
    right_in = slit[np.argmin(x[slit])] - 1
    return slit, (left_in, right_in), (left_in, right_in), x


def _grid():
    """Longitudes (radians, 0 = front) and heights (metres) of the shell's grid."""
    theta = _columns()
    base = C * np.sin(np.linspace(-np.pi / 2, np.pi / 2, 70))[1:-1]
    fine = np.arange(Z_MOUTH - 0.030, Z_NOSE_BASE + 0.012, 0.0011)
    special = [Z_MOUTH, Z_MOUTH + upper_boundary(0.0), Z_MOUTH - lower_boundary(0.0), Z_NOSE_BASE]
    z = np.concatenate([base, fine])
    z = z[np.min(np.abs(z[:, None] - np.array(special)[None, :]), axis=1) > 0.0004]
    z = np.sort(np.concatenate([z, special]))
    keep = np.concatenate([[True], np.diff(z) > 0.0004])
    return theta, z[keep]


def _shape(theta, z):
    """Shell points (…, 3) for grid longitudes and heights, with the face's features."""
    phi = np.arcsin(np.clip(z / C, -1, 1))
    # A superellipsoid: squarer than an ellipsoid, so the face is flatter and the chin
    # and forehead stand forward.
    x = A * np.cos(phi) ** 0.7 * np.sin(theta)
    y = -B * np.cos(phi) ** 0.55 * np.cos(theta)
    front = np.clip(np.cos(theta), 0, 1) ** 2  # 1 on the face, 0 toward the ears
    # Jaw and chin: narrower below the cheekbones.
    taper = 1 - 0.20 * smoothstep((-z - 0.015) / 0.095)
    x = x * taper
    y = y * (1 - 0.06 * smoothstep((-z - 0.05) / 0.06))
    # Flatter face, forehead and chin forward.
    y = y - front * (0.006 * bump((z - 0.07) / 0.05) + 0.007 * bump((z + 0.092) / 0.022))
    # Brow ridge and eye sockets.
    y = y - front * 0.004 * bump((z - 0.05) / 0.012) * bump(x / 0.06)
    for ex in (-EYE_X, EYE_X):
        y = y + 0.010 * bump(np.hypot((x - ex) / 0.019, (z - EYE_Z) / 0.014))
    # Cheeks.
    for cx in (-0.035, 0.035):
        y = y - 0.004 * bump(np.hypot((x - cx) / 0.025, (z + 0.01) / 0.025))
    # Nose: bridge to tip, with alae at the base.
    nose_h = np.where(
        z < Z_NOSE_BASE,
        0.0,
        0.024 * bump((z - (Z_NOSE_BASE + 0.011)) / 0.011) + 0.010 * bump((z - 0.02) / 0.03),
    )
    nose_h = nose_h * smoothstep((z - Z_NOSE_BASE) / 0.0035)
    width = 0.0075 + 0.006 * smoothstep((Z_NOSE_BASE + 0.02 - z) / 0.02)
    y = y - nose_h * bump(x / width)
    alae = 0.008 * bump(np.hypot((np.abs(x) - 0.013) / 0.007, (z - Z_NOSE_BASE - 0.004) / 0.006))
    y = y - alae
    # Lips: the philtrum rises toward the upper lip, both lips protrude.
    ub, lb = Z_MOUTH + upper_boundary(x), Z_MOUTH - lower_boundary(x)
    lat = bump(x / (W_OUT * 1.35))
    s_up = np.clip((z - Z_MOUTH) / np.maximum(ub - Z_MOUTH, 1e-4), 0, None)
    s_lo = np.clip((Z_MOUTH - z) / np.maximum(Z_MOUTH - lb, 1e-4), 0, None)
    upper_lip = np.where(z >= Z_MOUTH, 0.0045 + 0.0025 * np.sin(np.pi * np.clip(s_up, 0, 1) * 0.8), 0.0)
    upper_lip = upper_lip * np.where(s_up > 1, bump((s_up - 1) / 2.2), 1.0)
    lower_lip = np.where(z < Z_MOUTH, 0.0045 + 0.0035 * np.sin(np.pi * np.clip(s_lo, 0, 1) * 0.7), 0.0)
    lower_lip = lower_lip * np.where(s_lo > 1, bump((s_lo - 1) / 1.4), 1.0)
    y = y - lat * front * (upper_lip + lower_lip)
    # Where the lips meet: a shallow groove along the line, and a dimple at each commissure,
    # so the closed mouth shows its line and its corners in shadow, as real mouths do.
    groove = bump((z - Z_MOUTH) / 0.0016) * bump(np.maximum(0.0, np.abs(x) - 0.7 * W_SLIT) / (0.35 * W_SLIT))
    y = y + 0.0012 * groove * front
    for cx in (-W_SLIT, W_SLIT):
        y = y + 0.0022 * bump(np.hypot((x - cx) / 0.0035, (z - Z_MOUTH) / 0.0030)) * front
    # The mentolabial fold under the lower lip.
    y = y + 0.003 * bump(x / 0.02) * bump((z - (Z_MOUTH - 0.021)) / 0.006)
    return np.stack([x, y, np.broadcast_to(z, x.shape)], axis=-1)


def _shell():
    theta, zs = _grid()
    nc, nr = len(theta), len(zs)
    T, Z = np.meshgrid(theta, zs)  # rows = heights, columns = longitudes
    pts = _shape(T, Z).reshape(-1, 3)
    row_m = int(np.argmin(np.abs(zs - Z_MOUTH)))
    mid = nc // 2  # theta == 0
    slit_cols, _, _, _ = _corner_columns(theta)
    # Duplicate the slit's vertices: the copies are the upper lip's edge.
    upper_copy = {}
    extra = []
    for c in slit_cols:
        upper_copy[c] = nr * nc + len(extra)
        extra.append(pts[row_m * nc + c])
    pts = np.concatenate([pts, np.array(extra)])
    south, north = len(pts), len(pts) + 1
    pts = np.concatenate([pts, [[0.0, 0.0, -C], [0.0, 0.0, C]]])

    def vid(r, c):
        return r * nc + (c % nc)

    faces = []
    for r in range(nr - 1):
        for c in range(nc):
            a, b, cc, d = vid(r, c), vid(r, c + 1), vid(r + 1, c + 1), vid(r + 1, c)
            if r == row_m:  # the quads above the slit use the upper lip's copies
                a = upper_copy.get(c, a)
                b = upper_copy.get((c + 1) % nc, b)
            faces.append((a, b, cc, d))
    for c in range(nc):
        faces.append((vid(0, c + 1), vid(0, c), south))
        faces.append((vid(nr - 1, c), vid(nr - 1, c + 1), north))
    side = np.zeros(len(pts), np.int8)  # +1 upper lip edge copies, -1 lower lip edge
    side[list(upper_copy.values())] = 1
    side[[vid(row_m, c) for c in slit_cols]] = -1
    info = dict(
        theta=theta,
        zs=zs,
        nc=nc,
        nr=nr,
        row_m=row_m,
        mid=mid,
        slit_cols=slit_cols,
        upper_copy=upper_copy,
        vid=vid,
    )
    return pts, faces, side, info


def _measured_mouth_width() -> float:
    _, _, (left, right), x = _corner_columns(_columns())
    return float(x[left] - x[right])


# The nose base is placed from the mouth width the grid really has, so that the rig's
# MNS / MW is exactly the ratio the tracker's calibration assumes.
MW = _measured_mouth_width()
Z_NOSE_BASE = Z_MOUTH + 0.40 * MW


# -- inside the mouth, and the eyes -------------------------------------------------------


def _sphere(centre, radii, n_lon=20, n_lat=12, axis_forward=False):
    """A UV sphere; with ``axis_forward`` its poles are on the Y axis (front pole = -Y)."""
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    lat = np.linspace(-np.pi / 2, np.pi / 2, n_lat + 1)[1:-1]
    L, P = np.meshgrid(lon, lat)
    u = np.stack([np.cos(P) * np.cos(L), np.cos(P) * np.sin(L), np.sin(P)], -1).reshape(-1, 3)
    poles = np.array([[0, 0, -1.0], [0, 0, 1.0]])
    unit = np.concatenate([u, poles])
    if axis_forward:  # z -> -y: the "south" pole looks forward
        unit = np.stack([unit[:, 0], unit[:, 2], -unit[:, 1]], -1)
    pts = np.asarray(centre) + unit * np.asarray(radii)
    nr, nc = len(lat), n_lon
    faces = []
    for r in range(nr - 1):
        for c in range(nc):
            faces.append((r * nc + c, r * nc + (c + 1) % nc, (r + 1) * nc + (c + 1) % nc, (r + 1) * nc + c))
    s, n = nr * nc, nr * nc + 1
    for c in range(nc):
        faces.append((s, (c + 1) % nc, c))
        faces.append(((nr - 1) * nc + c, (nr - 1) * nc + (c + 1) % nc, n))
    return pts, faces, unit


def _teeth(z0, z1, y_front, radius=0.030, span=0.85, n=28):
    """A curved band of teeth between heights z0 and z1, its front at ``y_front``."""
    cy = y_front + radius
    ang = np.linspace(-span, span, n)
    outer = np.stack([radius * np.sin(ang), cy - radius * np.cos(ang)], -1)
    inner = np.stack([(radius - 0.004) * np.sin(ang), cy - (radius - 0.004) * np.cos(ang)], -1)
    # Small ridges between teeth so the band reads as teeth.
    notch = 0.0006 * (np.cos(ang * 9) ** 2)
    outer = outer + notch[:, None] * np.stack([np.sin(ang), -np.cos(ang)], -1)
    rings = [np.column_stack([outer, np.full(n, z)]) for z in (z0, z1)]
    rings += [np.column_stack([inner, np.full(n, z)]) for z in (z1, z0)]
    pts = np.concatenate(rings)[:, [0, 1, 2]]
    faces = []
    for k in range(4):
        a, b = k * n, ((k + 1) % 4) * n
        for i in range(n - 1):
            faces.append((a + i, a + i + 1, b + i + 1, b + i))
    faces.append((0, 3 * n, 2 * n, n))  # end caps
    faces.append((n - 1, 2 * n - 1, 3 * n - 1, 4 * n - 1))
    return pts, faces


# -- shape keys ---------------------------------------------------------------------------

# Feature point -> (x, vertical role) on the lips: role "outer_up", "inner_up", ...
_LIP_FEATURES = {
    "8.1": (0.0, "outer_up"),
    "8.2": (0.0, "outer_lo"),
    "8.5": (W_OUT / 2, "outer_up"),
    "8.6": (-W_OUT / 2, "outer_up"),
    "8.7": (W_OUT / 2, "outer_lo"),
    "8.8": (-W_OUT / 2, "outer_lo"),
    "2.2": (0.0, "inner_up"),
    "2.3": (0.0, "inner_lo"),
    "2.6": (W_OUT / 2, "inner_up"),
    "2.7": (-W_OUT / 2, "inner_up"),
    "2.8": (W_OUT / 2, "inner_lo"),
    "2.9": (-W_OUT / 2, "inner_lo"),
}
# FAP -> (name, feature point, world direction of +, unidirectional?)
_UP, _DOWN, _LEFT, _RIGHT, _FWD = (0, 0, 1.0), (0, 0, -1.0), (1.0, 0, 0), (-1.0, 0, 0), (0, -1.0, 0)
KEYS = {
    3: ("open_jaw", "2.1", _DOWN, True),
    4: ("lower_t_midlip", "2.2", _DOWN, False),
    5: ("raise_b_midlip", "2.3", _UP, False),
    6: ("stretch_l_cornerlip", "2.4", _LEFT, False),
    7: ("stretch_r_cornerlip", "2.5", _RIGHT, False),
    8: ("lower_t_lip_lm", "2.6", _DOWN, False),
    9: ("lower_t_lip_rm", "2.7", _DOWN, False),
    10: ("raise_b_lip_lm", "2.8", _UP, False),
    11: ("raise_b_lip_rm", "2.9", _UP, False),
    12: ("raise_l_cornerlip", "2.4", _UP, False),
    13: ("raise_r_cornerlip", "2.5", _UP, False),
    16: ("push_b_lip", "2.3", _FWD, False),
    17: ("push_t_lip", "2.2", _FWD, False),
    51: ("lower_t_midlip_o", "8.1", _DOWN, False),
    52: ("raise_b_midlip_o", "8.2", _UP, False),
    53: ("stretch_l_cornerlip_o", "8.3", _LEFT, False),
    54: ("stretch_r_cornerlip_o", "8.4", _RIGHT, False),
    55: ("lower_t_lip_lm_o", "8.5", _DOWN, False),
    56: ("lower_t_lip_rm_o", "8.6", _DOWN, False),
    57: ("raise_b_lip_lm_o", "8.7", _UP, False),
    58: ("raise_b_lip_rm_o", "8.8", _UP, False),
    59: ("raise_l_cornerlip_o", "8.3", _UP, False),
    60: ("raise_r_cornerlip_o", "8.4", _UP, False),
}
FAPU_OF = {6: "MW", 7: "MW", 53: "MW", 54: "MW"}


def key_name(fap: int, sign: int = 0) -> str:
    name = f"fap{fap:02d}_{KEYS[fap][0]}"
    return name if sign == 0 else f"{name}_{'pos' if sign > 0 else 'neg'}"


def _lip_fields(pts, side, on_face):
    """Per vertex: across-lip coordinates of the upper and lower lip (0 at the slit, 1 at the
    vermilion border) and which lip the vertex belongs to."""
    x, z = pts[:, 0], pts[:, 2]
    above = ((z > Z_MOUTH + 1e-6) | (side > 0)) & on_face
    below = ((z < Z_MOUTH - 1e-6) | (side < 0)) & on_face
    s_up = np.where(above, (z - Z_MOUTH) / np.maximum(upper_boundary(x), 1e-4), np.inf)
    s_lo = np.where(below, (Z_MOUTH - z) / np.maximum(lower_boundary(x), 1e-4), np.inf)
    return s_up, s_lo, above, below


def _across(s, role):
    """Weight across a lip: inner keys 1 at the slit to 0 at the border; outer keys 0 at the
    slit to 1 at the border, then fading into the skin beyond."""
    if role == "inner":
        return np.where(s <= 1, 1 - s, 0.0)
    return np.where(s <= 1, s, bump((s - 1) / 1.6))


def build_head() -> Rig:
    shell, shell_faces, side, info = _shell()
    vid, row_m, mid = info["vid"], info["row_m"], info["mid"]
    # Feature points on the shell.
    zs, upper_copy = info["zs"], info["upper_copy"]

    def row_of(z):
        return int(np.argmin(np.abs(zs - z)))

    def column_near(row, x):
        xs = shell[[vid(row, c) for c in range(info["nc"])], 0]
        front = np.cos(info["theta"]) > 0
        return int(np.argmin(np.where(front, np.abs(xs - x), np.inf)))

    fp = {}
    r_up, r_lo = row_of(Z_MOUTH + upper_boundary(0.0)), row_of(Z_MOUTH - lower_boundary(0.0))
    for name, (x, role) in _LIP_FEATURES.items():
        if role == "inner_lo":
            fp[name] = vid(row_m, column_near(row_m, x))
        elif role == "inner_up":
            fp[name] = upper_copy[column_near(row_m, x)]
        else:
            target_z = Z_MOUTH + (upper_boundary(x) if role == "outer_up" else -lower_boundary(x))
            row = row_of(target_z) if x else (r_up if role == "outer_up" else r_lo)
            fp[name] = vid(row, column_near(row, x))
    _, (left_in, right_in), (left_out, right_out), _ = _corner_columns(info["theta"])
    fp["2.4"], fp["2.5"] = vid(row_m, left_in), vid(row_m, right_in)
    fp["8.3"], fp["8.4"] = vid(row_m, left_out), vid(row_m, right_out)
    fp["9.15"] = vid(row_of(Z_NOSE_BASE), mid)
    chin_rows = [r for r in range(info["nr"]) if zs[r] < Z_MOUTH - 0.03]
    chin = min(chin_rows, key=lambda r: abs(shell[vid(r, mid), 2] - (-0.105)))
    fp["2.1"] = vid(chin, mid)

    # Everything in one mesh: shell, cavity, teeth, eyes.
    parts = [("skin", shell, shell_faces)]
    y_mouth = float(shell[fp["2.2"], 1])
    cavity, cav_faces, _ = _sphere((0.0, y_mouth + 0.024, Z_MOUTH), (0.024, 0.018, 0.017), 24, 14)
    parts.append(("cavity", cavity, cav_faces))
    # The upper incisors reach a little below the lip line (hidden by the closed lips), so
    # they show as soon as the mouth opens; the lower ones sit behind them.
    up_teeth, ut_faces = _teeth(Z_MOUTH - 0.0025, Z_MOUTH + 0.0080, y_mouth + 0.0040)
    lo_teeth, lt_faces = _teeth(Z_MOUTH - 0.0100, Z_MOUTH - 0.0030, y_mouth + 0.0062, radius=0.0285)
    parts += [("teeth_upper", up_teeth, ut_faces), ("teeth_lower", lo_teeth, lt_faces)]
    eye_units = []
    for ex, tag in ((EYE_X, "3.5"), (-EYE_X, "3.6")):
        zc = EYE_Z
        surface_y = float(_shape(np.array([np.arcsin(ex / A)]), np.array([zc]))[0, 1])
        eye, eye_faces, unit = _sphere((ex, surface_y + EYE_R * 0.55, zc), EYE_R, 20, 14, axis_forward=True)
        parts.append((f"eye_{tag}", eye, eye_faces))
        eye_units.append(unit)

    points, faces, owner, offsets = [], [], [], {}
    base = 0
    for name, p, f in parts:
        offsets[name] = base
        points.append(p)
        faces += [tuple(v + base for v in face) for face in f]
        owner += [name] * len(f)
        base += len(p)
    points = np.concatenate(points).astype(np.float64)
    n_shell = len(shell)
    side_all = np.concatenate([side, np.zeros(len(points) - n_shell, np.int8)])
    for tag, unit in zip(("3.5", "3.6"), eye_units, strict=True):
        fp[tag] = offsets[f"eye_{tag}"] + int(np.argmin(unit[:, 1]))  # the front pole: the pupil

    # Colours.
    x, z = points[:, 0], points[:, 2]
    colours = np.tile(np.array(SKIN), (len(points), 1))
    lip = (z <= Z_MOUTH + upper_boundary(x)) & (z >= Z_MOUTH - lower_boundary(x)) & (np.abs(x) <= W_OUT)
    lip[n_shell:] = False
    lip &= points[:, 1] < 0
    colours[lip] = LIPS
    cav = slice(offsets["cavity"], offsets["teeth_upper"])
    colours[cav] = CAVITY
    colours[offsets["teeth_upper"] : offsets["eye_3.5"]] = TEETH
    for tag, unit in zip(("3.5", "3.6"), eye_units, strict=True):
        o = offsets[f"eye_{tag}"]
        fwd = -unit[:, 1]
        c = np.tile(np.array(EYE_WHITE), (len(unit), 1))
        c[fwd > np.cos(0.42)] = IRIS
        c[fwd > np.cos(0.17)] = PUPIL
        colours[o : o + len(unit)] = c

    # Shape keys.
    on_face = np.zeros(len(points), bool)
    on_face[:n_shell] = shell[:, 1] < -0.02
    s_up, s_lo, above, below = _lip_fields(points, side_all, on_face)
    mw = 2 * W_OUT
    mns = float(points[fp["9.15"], 2] - points[fp["2.2"], 2])
    fapu = {"MNS": mns, "MW": float(points[fp["8.3"], 0] - points[fp["8.4"], 0])}
    lower_teeth = np.zeros(len(points), bool)
    lower_teeth[offsets["teeth_lower"] : offsets["eye_3.5"]] = True

    def lateral(x0):
        return bump((x - x0) / (mw / 4))

    def lip_weight(fp_name):
        x0, role = _LIP_FEATURES[fp_name]
        which, layer = role.split("_")[1], role.split("_")[0]
        s, mask = (s_up, above) if which == "up" else (s_lo, below)
        return np.where(mask, _across(s, layer), 0.0) * lateral(x0)

    def corner_weight(fp_name, radius=0.012, flat=0.003):
        c = points[fp[fp_name]]
        d = np.hypot(points[:, 0] - c[0], points[:, 2] - c[2])
        w = np.where(d <= flat, 1.0, bump((d - flat) / (radius - flat)))
        return w * on_face

    shapes: dict[str, np.ndarray] = {}
    references: dict[str, float] = {}
    for fap, (_, point, direction, unidirectional) in KEYS.items():
        ref = REFERENCE.get(fap, LIP_REFERENCE)
        magnitude = ref * fapu[FAPU_OF.get(fap, "MNS")] / 1024.0  # metres at weight 1
        if fap == 3:
            offset = _jaw(points, fp, side_all, on_face, lower_teeth, offsets, magnitude)
        elif fap in (16, 17):
            lipw = (
                np.where(below if fap == 16 else above, 1.0, 0.0)
                * (
                    np.where(
                        (s_lo if fap == 16 else s_up) <= 1,
                        1.0,
                        bump(((s_lo if fap == 16 else s_up) - 1) / 1.2),
                    )
                )
                * bump(x / (mw * 0.6))
            )
            offset = lipw[:, None] * np.array(direction) * magnitude
        elif point in ("2.4", "2.5"):
            w = corner_weight(point, radius=0.008, flat=0.0012)
            offset = w[:, None] * np.array(direction) * magnitude
        elif point in ("8.3", "8.4"):
            w = corner_weight(point)
            offset = w[:, None] * np.array(direction) * magnitude
        else:
            w = lip_weight(point)
            offset = w[:, None] * np.array(direction) * magnitude
        if fap != 3:
            # Exactly R FAPU at the key's own feature point: its weight there is 1.
            own = float(np.linalg.norm(offset[fp[point]]))
            offset = offset * (magnitude / own)
        if unidirectional:
            shapes[key_name(fap)] = offset
            references[key_name(fap)] = ref
        else:
            shapes[key_name(fap, +1)] = offset
            shapes[key_name(fap, -1)] = -offset
            references[key_name(fap, +1)] = ref
            references[key_name(fap, -1)] = -ref

    names = list(shapes)
    idx, offs = [], []
    for n in names:
        moved = np.flatnonzero(np.abs(shapes[n]).max(axis=1) > 1e-7)
        idx.append(moved.astype(np.int32))
        offs.append(shapes[n][moved].astype(np.float32))
    face_arr = [np.asarray(f, np.int32) for f in faces]
    materials = []
    by_material = {"skin": [], "lips": [], "teeth": [], "cavity": [], "eye_white": [], "iris": []}
    for i, (face, who) in enumerate(zip(face_arr, owner, strict=True)):
        if who == "skin":
            by_material["lips" if lip[face].mean() > 0.5 else "skin"].append(i)
        elif who.startswith("teeth"):
            by_material["teeth"].append(i)
        elif who == "cavity":
            by_material["cavity"].append(i)
        else:
            fwd = colours[face].mean(axis=0)
            by_material["eye_white" if fwd[0] > 0.5 else "iris"].append(i)
    tones = {
        "skin": (SKIN, 0.55),
        "lips": (LIPS, 0.4),
        "teeth": (TEETH, 0.3),
        "cavity": (CAVITY, 0.9),
        "eye_white": (EYE_WHITE, 0.2),
        "iris": (IRIS, 0.2),
    }
    for mname, fidx in by_material.items():
        colour, rough = tones[mname]
        materials.append(Material(mname, colour, np.array(fidx, np.int32), rough))
    return Rig(
        points=points.astype(np.float32),
        face_counts=np.array([len(f) for f in face_arr], np.int32),
        face_indices=np.concatenate(face_arr).astype(np.int32),
        shape_names=names,
        shape_indices=idx,
        shape_offsets=offs,
        feature_points=fp,
        references=references,
        colours=colours.astype(np.float32),
        materials=materials,
    )


def _jaw(points, fp, side, on_face, lower_teeth, offsets, magnitude):
    """open_jaw: the lower face, lower lip and lower teeth rotate about the jaw hinge so that
    the chin and the lower lip drop by ``magnitude``; the cavity's floor stretches with them."""
    hinge = np.array([0.0, 0.012, -0.008])  # in front of the ears
    x, y, z = points.T
    # The lower lip drops with the jaw in its middle and not at the corners, which stay
    # where the lips meet; below the lip line the whole lower face follows the jaw.
    lateral = bump(np.maximum(0.0, np.abs(x) - 0.3 * W_SLIT) / (0.7 * W_SLIT))
    below = lateral + (1 - lateral) * smoothstep((Z_MOUTH - z) / 0.012)
    lower = np.where(side > 0, 0.0, np.where((z <= Z_MOUTH) | (side < 0), below, 0.0))
    # The jaw's reach fades toward the ears.
    reach = smoothstep((-y - 0.03) / 0.05)
    weight = lower * reach * on_face
    weight[lower_teeth] = 1.0
    cav = slice(offsets["cavity"], offsets["teeth_upper"])
    weight[cav] = smoothstep((Z_MOUTH - z[cav]) / 0.012)
    # Angle for which the lower lip's middle (8.2) drops by `magnitude`; negative about +X
    # turns the front of the face (y < hinge) downward.
    p = points[fp["8.2"]] - hinge
    angle = -np.arcsin(np.clip(magnitude / np.hypot(p[1], p[2]), -1, 1))
    d = points - hinge
    ca, sa = np.cos(angle), np.sin(angle)
    rotated = np.stack([d[:, 0], ca * d[:, 1] + sa * d[:, 2], -sa * d[:, 1] + ca * d[:, 2]], -1)
    disp = rotated - d
    # Scale so that 8.2 drops by exactly `magnitude` (the rotation also moves it back a little).
    disp *= magnitude / -disp[fp["8.2"], 2]
    return weight[:, None] * disp


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else OUT
    rig = build_head()
    write_rig(out, rig)
    write_mapping(
        out.with_suffix("").with_suffix(".map.json") if argv else MAP_OUT, default_rig_mapping(rig.references)
    )
    # Beside the USD for importers that drop the mesh's custom data (Blender's): the feature
    # points and reference magnitudes the Blender extension puts back on the imported mesh.
    out.with_suffix("").with_suffix(".rig.json").write_text(
        json.dumps(
            {
                "featurePoints": {k: int(v) for k, v in rig.feature_points.items()},
                "references": {k: float(v) for k, v in rig.references.items()},
            },
            indent=1,
        )
        + "\n"
    )
    fapu = rig.fapu
    print(
        f"{out}: {len(rig.points)} vertices, {len(rig.face_counts)} faces, "
        f"{len(rig.shape_names)} shape keys; "
        f"MW {fapu['MW'] * 1000:.1f} mm, MNS {fapu['MNS'] * 1000:.1f} mm, ES {fapu['ES'] * 1000:.1f} mm, "
        f"ENS {fapu['ENS'] * 1000:.1f} mm"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
