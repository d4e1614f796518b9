"""Pictures for people: overlays on footage, stage images (paper Fig. 2-5), contact sheets."""

from __future__ import annotations

import cv2
import numpy as np

from ..analysis.kmeans import BACKGROUND, FACE, LIPS
from ..analysis.tracker import FrameResult, Stages
from ..atomic import atomic_path

# BGR colours, one per thing drawn, so every picture reads the same way.
BOX_COLOUR = (255, 160, 0)
OUTER_COLOUR = (0, 255, 0)
INNER_COLOUR = (0, 220, 255)
POINT_COLOUR = (0, 0, 255)
CORRECTED_COLOUR = (255, 0, 255)
OCCLUDED_COLOUR = (170, 170, 170)  # points the loop holds: the lips are hidden there
MODEL_COLOUR = (0, 150, 255)  # the loop's model, where it puts each point
FACE_COLOUR = (200, 200, 200)
LANDMARK_COLOUR = (255, 255, 0)  # the face detector's eyes, nose tip and mouth corners
CLASS_COLOURS = {LIPS: (60, 40, 200), FACE: (140, 190, 230), BACKGROUND: (90, 60, 30)}

_SHIFT = 4  # sub-pixel drawing: coordinates in 1/16 pixel


def _pts(xy: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(xy) * (1 << _SHIFT)).astype(np.int32).reshape(-1, 1, 2)


def _viewed(xy, origin=(0.0, 0.0), scale: float = 1.0) -> np.ndarray:
    """Pixels of a picture's part from ``origin`` enlarged ``scale`` times, to the enlarged
    picture's (pixel centres kept on pixel centres), in OpenCV's sub-pixel units."""
    return _pts((np.asarray(xy, np.float64) + 0.5 - origin) * scale - 0.5)


def draw_result(
    image: np.ndarray,
    result: FrameResult,
    corrected: set[str] | None = None,
    view: tuple[float, float, float] | None = None,
    model: bool = False,
) -> np.ndarray:
    """A copy of ``image`` with the face box, lip box, contours and control points drawn;
    points the feedback loop corrected (``corrected``) in magenta, with a ring where the
    tracker had them; points it holds as occluded as grey rings; with ``model``, the loop's
    model points as orange diamonds. ``view`` (x0, y0, scale): ``image`` is the frame's part from (x0, y0)
    enlarged by ``scale`` (see mouth_closeup), and everything is drawn at its place there."""
    out = image.copy()
    thick = max(1, round(min(out.shape[:2]) / 300))
    ox, oy, scale = view or (0.0, 0.0, 1.0)

    def at(xy) -> np.ndarray:
        return _viewed(xy, (ox, oy), scale)

    if result.face:
        x, y, w, h = result.face
        corner_a, corner_b = at([x, y])[0, 0], at([x + w, y + h])[0, 0]
        cv2.rectangle(out, corner_a, corner_b, FACE_COLOUR, thick, cv2.LINE_AA, _SHIFT)
    if result.landmarks is not None:
        for xy in result.landmarks:
            cv2.circle(out, at(xy)[0, 0], thick << _SHIFT, LANDMARK_COLOUR, -1, cv2.LINE_AA, _SHIFT)
    if not result.tracked:
        cv2.putText(
            out,
            f"lost: {result.reason}",
            (4, out.shape[0] - 6),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.35 * thick,
            (0, 0, 255),
            thick,
            cv2.LINE_AA,
        )
        return out
    x0, y0, x1, y1 = result.bbox
    cv2.rectangle(out, at([x0, y0])[0, 0], at([x1, y1])[0, 0], BOX_COLOUR, thick, cv2.LINE_AA, _SHIFT)
    cv2.polylines(out, [at(result.outer)], True, OUTER_COLOUR, thick, cv2.LINE_AA, _SHIFT)
    cv2.polylines(out, [at(result.inner)], True, INNER_COLOUR, thick, cv2.LINE_AA, _SHIFT)
    corrected = corrected or set()
    for check in result.feedback or ():
        if check.tracked is not None:
            # Where the tracker had a corrected point: a ring, joined to the correction.
            a, b = at(check.tracked)[0, 0], at(result.points[check.point])[0, 0]
            cv2.line(out, a, b, CORRECTED_COLOUR, 1, cv2.LINE_AA, _SHIFT)
            cv2.circle(out, a, (thick + 1) << _SHIFT, CORRECTED_COLOUR, 1, cv2.LINE_AA, _SHIFT)
    if model:
        for check in result.feedback or ():
            x, y = at(check.model)[0, 0] >> _SHIFT
            cv2.drawMarker(
                out, (int(x), int(y)), MODEL_COLOUR, cv2.MARKER_DIAMOND, 4 * thick + 4, 1, cv2.LINE_AA
            )
    hidden = set(result.occluded)
    for name, xy in result.points.items():
        if name in hidden:
            cv2.circle(out, at(xy)[0, 0], (thick + 2) << _SHIFT, OCCLUDED_COLOUR, thick, cv2.LINE_AA, _SHIFT)
            continue
        colour = CORRECTED_COLOUR if name in corrected else POINT_COLOUR
        cv2.circle(out, at(xy)[0, 0], (thick + 1) << _SHIFT, colour, -1, cv2.LINE_AA, _SHIFT)
    return out


def mouth_closeup(
    image: np.ndarray,
    result: FrameResult,
    truth: dict[str, tuple[float, float]] | None = None,
    corrected: set[str] | None = None,
    height: int = 200,
    model: bool = False,
) -> np.ndarray:
    """The mouth enlarged to ``height`` pixels with the result drawn on it (thin lines on the
    enlarged picture, not an enlarged drawing), and ``truth`` points (name -> (x, y), frame
    pixels) as white crosses: for the worst-frame and correction sheets. Centred on the lip
    box, or on the truth when the frame is lost; a frame with neither is shown whole."""
    if result.tracked:
        x0, y0, x1, y1 = result.bbox
    elif truth:
        xs, ys = zip(*truth.values(), strict=True)
        x0, y0, x1, y1 = min(xs), min(ys), max(xs), max(ys)
    else:
        return draw_result(image, result, corrected)
    # Four by three, the mouth's width and as much again around it.
    half_w = max(12.0, x1 - x0)
    half_h = 0.75 * half_w
    ox, oy = 0.5 * (x0 + x1) - half_w, 0.5 * (y0 + y1) - half_h
    scale = height / (2 * half_h)
    to_picture = np.array([[scale, 0.0, (0.5 - ox) * scale - 0.5], [0.0, scale, (0.5 - oy) * scale - 0.5]])
    size = (round(2 * half_w * scale), height)
    pic = cv2.warpAffine(image, to_picture, size, flags=cv2.INTER_CUBIC, borderValue=(40, 40, 40))
    out = draw_result(pic, result, corrected, view=(ox, oy, scale), model=model)
    for x, y in (truth or {}).values():
        u, v = to_picture @ (x, y, 1.0)
        cv2.drawMarker(out, (round(u), round(v)), (255, 255, 255), cv2.MARKER_TILTED_CROSS, 12, 1)
    return out


def _to_bgr(gray: np.ndarray) -> np.ndarray:
    g = np.clip(gray, 0, 255).astype(np.uint8)
    return cv2.cvtColor(g, cv2.COLOR_GRAY2BGR)


def enlargement(stages: Stages, height: int) -> int:
    """The least whole scale that shows the stages at least ``height`` pixels tall."""
    return -(-height // stages.image.shape[0])  # the ceiling


def stage_images(stages: Stages, scale: int = 1) -> dict[str, np.ndarray]:
    """The chain's stages as BGR pictures, named after the paper's figures: working pixels
    enlarged ``scale`` times (each pixel a block, so the maps read as the chain saw them),
    with the marks drawn at that size, thin on the enlarged picture."""
    k = max(1, int(scale))

    def big(pic: np.ndarray) -> np.ndarray:  # a new picture, drawn on without touching the stage's
        return pic.copy() if k == 1 else cv2.resize(pic, None, fx=k, fy=k, interpolation=cv2.INTER_NEAREST)

    # U spans a few tens of levels below 255 on a face: stretched from its 1st percentile
    # to 255, the lips stand out as they do in the paper's figure 2.
    low = float(np.percentile(stages.hue, 1))
    hue = (stages.hue - low) * (255.0 / max(1.0, 255.0 - low))
    pics: dict[str, np.ndarray] = {"image": big(stages.image), "hue_U": big(_to_bgr(hue))}
    if stages.classes is not None:
        cmap = np.zeros((*stages.classes.shape, 3), np.uint8)
        for c, colour in CLASS_COLOURS.items():
            cmap[stages.classes == c] = colour
        pics["classes"] = big(cmap)
    if stages.m is not None:
        m = stages.m
        mm = big(_to_bgr(255.0 * m / max(1e-6, float(m.max()))))
        if stages.region is not None and stages.region.peak is not None:
            px, py = stages.region.peak
            centre = (px * k + (k - 1) // 2, py * k + (k - 1) // 2)  # the pixel's block's middle
            cv2.drawMarker(mm, centre, (0, 0, 255), cv2.MARKER_CROSS, 6 * k + 1, 1)
        pics["M_filter"] = mm
    if stages.region is not None:
        box = stages.image.copy()
        x0, y0, x1, y1 = stages.region.box
        box[stages.region.mask] = (0.5 * box[stages.region.mask] + (0, 0, 127)).astype(np.uint8)
        box = big(box)
        cv2.rectangle(box, (x0 * k, y0 * k), ((x1 + 1) * k - 1, (y1 + 1) * k - 1), BOX_COLOUR, 1)
        pics["lip_box"] = box
    if stages.outer is not None:
        snakes = big(stages.image)
        for contour, colour in (
            (stages.initial_outer, BOX_COLOUR),
            (stages.outer, OUTER_COLOUR),
            (stages.inner, INNER_COLOUR),
        ):
            if contour is not None:
                cv2.polylines(
                    snakes, [_viewed(contour.polygon(), scale=k)], True, colour, 1, cv2.LINE_AA, _SHIFT
                )
        pics["snakes"] = snakes
    return pics


def _label(image: np.ndarray, text: str) -> np.ndarray:
    out = image.copy()
    cv2.putText(out, text, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 0), 2, cv2.LINE_AA)
    cv2.putText(out, text, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def contact_sheet(rows: list[list[tuple[str, np.ndarray]]], cell_height: int = 120) -> np.ndarray:
    """Labelled pictures in a grid: one row per list, each scaled to ``cell_height``."""
    rendered = []
    for row in rows:
        cells = []
        for label, pic in row:
            w = max(1, round(pic.shape[1] * cell_height / pic.shape[0]))
            cell = cv2.resize(
                pic,
                (w, cell_height),
                interpolation=cv2.INTER_NEAREST if pic.shape[0] < cell_height else cv2.INTER_AREA,
            )
            cells.append(
                cv2.copyMakeBorder(_label(cell, label), 2, 2, 2, 2, cv2.BORDER_CONSTANT, value=(40, 40, 40))
            )
        rendered.append(np.hstack(cells) if cells else np.zeros((cell_height + 4, 4, 3), np.uint8))
    width = max(r.shape[1] for r in rendered)
    rendered = [
        cv2.copyMakeBorder(r, 0, 0, 0, width - r.shape[1], cv2.BORDER_CONSTANT, value=(40, 40, 40))
        for r in rendered
    ]
    return np.vstack(rendered)


def stages_sheet(frames: list[tuple[int, Stages]], cell_height: int = 120) -> np.ndarray:
    """One row per frame: the chain's stages left to right."""
    order = ("image", "hue_U", "classes", "M_filter", "lip_box", "snakes")
    rows = []
    for index, stages in frames:
        pics = stage_images(stages, enlargement(stages, cell_height))
        rows.append(
            [(f"{name} #{index}" if name == "image" else name, pics[name]) for name in order if name in pics]
        )
    return contact_sheet(rows, cell_height)


def rig_sheet(
    frames: list[tuple[int, np.ndarray, FrameResult | None, dict]], rig, height: int = 240
) -> np.ndarray:
    """Footage next to the rig posed with that frame's weights: one row per
    (frame number, BGR image, result or None, weights)."""
    from ..model.camera import front_camera
    from .render import render

    camera = front_camera(rig.points, width=round(height * 0.85), height=height, distance=0.55)
    triangles = rig.triangles()
    colours = rig.colours if rig.colours is not None else np.full(rig.points.shape, 0.7)
    rows = []
    for index, image, result, weights in frames:
        shown = draw_result(image, result) if result is not None else image
        posed = render(
            rig.pose({k: v for k, v in weights.items() if k in rig.shape_names}), triangles, colours, camera
        )
        rows.append([(f"footage #{index}", shown), (f"rig {rig.name}", posed)])
    return contact_sheet(rows, cell_height=height)


def off_on_plot(rows: list[tuple[str, int, int]], path, ylabel: str, size=(7, 3.2)) -> None:
    """A bar plot of counts with the feedback loop off (grey) and on (magenta), per row
    (label, off, on), written to ``path`` (PNG): the loop benchmarks' picture."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=size)
    x = np.arange(len(rows))
    ax.bar(x - 0.2, [r[1] for r in rows], 0.4, label="loop off", color="#999999")
    ax.bar(x + 0.2, [r[2] for r in rows], 0.4, label="loop on", color="#cc33cc")
    ax.set_xticks(x, [r[0] for r in rows], rotation=20 if len(rows) > 4 else 0)
    ax.set_ylabel(ylabel)
    ax.legend()
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
