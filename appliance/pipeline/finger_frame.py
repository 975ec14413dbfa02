"""The finger's own frame: its pose found from the surface, and the depth cut into sections
across its axis.

A rolled print lays the skin flat section by section: each cut across the finger's axis
is unrolled by its arc length from the pad's centre line, and the sections are laid along
that line by its own arc length. The camera's rows are such cuts only while the finger
lies flat. Pitched (tip raised by ``pitch``), its axis leaves the image plane and a row
cuts the finger obliquely: the side of a section lies ``sin(pitch)`` times its drop in
depth further along the finger than its middle (a shear of v across the print of up to 3 %
at 2-5 degrees). Rolled (pad turned by ``roll`` about the axis), the pad's centre line
leaves the section's highest point and, over the tip, where the sections shrink, drifts
across the image (a shear of u of up to 10 % at 5-8 degrees if u is counted from a fixed
column).

Here the pitch comes from the line along the top of the finger's shaft (the part below
the tip, where the finger is close to a cylinder: its top line runs parallel to the axis),
the depth is resampled onto planes across that axis (``Sections``), and the roll comes
from the sections' symmetry: the shaft's sections, fitted by conics, have their long axis
across the pad, turned by the roll.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from appliance.pipeline import parallel
from appliance.pipeline.integrate import bounding_box
from appliance.pipeline.lines import RowInterpolator

# The shaft (where the finger is close to a cylinder) starts this many half-widths of the
# finger below its tip: a fingertip's cap is about a half-width long.
SHAFT_BELOW_TIP_HALF_WIDTHS = 1.2
# Below this much shaft the pose is not estimated (taken as level).
MIN_SHAFT_MM = 1.0
# Sections rounder than this (long over short axis of their fitted conic) have no
# direction to tell a roll by: the roll is taken as none. A section 5-7 % longer than high
# still tells it (bench.print_match's fingers 4 and 6, rolled 5 and 8 degrees: within 0.4
# degrees on the true surface, 2-5 on the reconstruction), and taken as level, its print's
# tip was sheared by the roll times its sections' radius (a floor of 8 %: 5-8 % off in period).
MIN_SECTION_ELONGATION = 1.02
# How many shaft sections the roll is told from, and about how many points of each.
ROLL_SECTIONS = 24
ROLL_SECTION_POINTS = 96


@dataclasses.dataclass(frozen=True)
class Sections:
    """The depth resampled onto planes across the finger's axis.

    The frame is the camera's turned about x by the finger's pitch: ``eta`` along the
    axis (towards the tip), ``zeta`` towards the camera and perpendicular to the axis, x
    unchanged. Row ``i`` is the plane ``eta = eta_mm(i)``, column ``j`` the image's
    column ``left + j``; at a pitch of 0 the sections are the image's rows.

    Attributes
    ----------
    depth : (h, w) float64
        ``zeta`` (mm) of the surface at each sample, NaN off the finger.
    mask : (h, w) bool
    image_rows : (h, w) float32
        Image row of each sample (continued off the finger).
    first_row : int
        Row 0 of the sections is the plane through image row ``first_row`` at a pitch of 0.
    left : int
        Image column of the sections' column 0 (the finger's box's first).
    pitch_rad : float
    image_shape : (H, W)
    pixel_pitch_mm : float
    """

    depth: np.ndarray
    mask: np.ndarray
    image_rows: np.ndarray
    first_row: int
    left: int
    pitch_rad: float
    image_shape: tuple[int, int]
    pixel_pitch_mm: float

    def eta_mm(self, rows: np.ndarray) -> np.ndarray:
        """``eta`` (mm) of (fractional) section rows."""
        return ((self.image_shape[0] - 1) / 2.0 - self.first_row - np.asarray(rows)) * self.pixel_pitch_mm

    def camera_yz(self, rows: np.ndarray, zeta_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame ``y`` and ``z`` (mm) of points at section ``rows`` and height ``zeta_mm``."""
        eta, cos, sin = self.eta_mm(rows), np.cos(self.pitch_rad), np.sin(self.pitch_rad)
        return cos * eta - sin * zeta_mm, sin * eta + cos * zeta_mm

    def rows_of_image(self, depth: np.ndarray, *, top: int = 0) -> np.ndarray:
        """``(h, w)`` float32: the (fractional) section row through every pixel of ``depth``
        (mm; NaN gives NaN), a part of the image from row ``top``."""
        rows = top + np.arange(depth.shape[0], dtype=np.float32)[:, None]
        return _section_coordinate(rows, depth.astype(np.float32, copy=False), self.pitch_rad, self.image_shape[0],
                                   self.pixel_pitch_mm, less=self.first_row)


def _section_coordinate(rows: np.ndarray, depth: np.ndarray, pitch_rad: float, image_height: int,
                        pixel_pitch_mm: float, *, less: float = 0.0) -> np.ndarray:
    """The image row (fractional) whose plane across the finger's axis, at a pitch of 0,
    is the plane through the points at image ``rows`` and ``depth`` (mm): their ``eta``
    counted in rows like the image's, less ``less``; in the dtype of ``rows`` and ``depth``."""
    kind = np.result_type(rows, depth).type
    cos, sin = kind(np.cos(pitch_rad)), kind(np.sin(pitch_rad))
    along = rows * cos + ((image_height - 1) / 2.0 * (1 - cos) - less)
    return along - sin * depth / pixel_pitch_mm


def _continued_down_columns(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``values`` (n, m) float32 continued off ``valid`` down each column (axis 0): above
    its first valid entry by that entry, below its last by that one (a finger's column is
    one run of skin; within a gap the last value serves); 0 in columns without one."""
    first = np.argmax(valid, axis=0)
    last = valid.shape[0] - 1 - np.argmax(valid[::-1], axis=0)
    columns = np.arange(valid.shape[1])
    places = np.arange(valid.shape[0])[:, None]
    ends = np.where(places < first, values[first, columns], values[last, columns])
    return np.where(valid, values, np.where(valid.any(axis=0), ends, np.float32(0.0)))


def sections(depth: np.ndarray, mask: np.ndarray, *, pitch_rad: float, pixel_pitch_mm: float) -> Sections:
    """``depth`` (H, W) mm, NaN off ``mask`` (H, W) bool (not empty), resampled onto planes
    across an axis pitched by ``pitch_rad``, one a pixel pitch apart, over the columns of
    the finger's box (``Sections``).

    Every column is cut on its own: bands of columns run on the pipeline's threads, each
    giving what it would as part of the whole (``_ColumnPlanes``)."""
    height = mask.shape[0]
    rows, columns = bounding_box(mask)
    top, bottom, left, right = rows.start, rows.stop, columns.start, columns.stop
    width = right - left

    def band(span: slice) -> _ColumnPlanes:
        columns = np.s_[top:bottom, left + span.start : left + min(span.stop, width)]
        return _ColumnPlanes(depth[columns], mask[columns], top=top, first_column=span.start, pitch_rad=pitch_rad,
                             image_height=height, pixel_pitch_mm=pixel_pitch_mm)

    pieces = parallel.map_pieces(band, parallel.spans(width, least=64))
    first_row = int(np.floor(min(piece.lowest for piece in pieces)))
    planes = np.arange(first_row, int(np.ceil(max(piece.highest for piece in pieces))) + 1, dtype=float)
    # The columns laid end to end, a unit apart (the same places for every band of them).
    spacing = max(piece.longest for piece in pieces) + 1.0
    zeta = np.empty((planes.size, width))
    on_finger = np.empty((planes.size, width), bool)
    image_rows = np.empty((planes.size, width), np.float32)

    def cut(piece: _ColumnPlanes) -> None:
        columns = np.s_[:, piece.first_column : piece.first_column + piece.inside.shape[1]]
        zeta[columns], on_finger[columns], image_rows[columns] = piece.cut(planes, spacing)

    parallel.map_pieces(cut, pieces)
    return Sections(
        depth=np.where(on_finger, zeta, np.float32(np.nan)),
        mask=on_finger,
        image_rows=image_rows,
        first_row=first_row,
        left=left,
        pitch_rad=float(pitch_rad),
        image_shape=mask.shape,
        pixel_pitch_mm=pixel_pitch_mm,
    )


class _ColumnPlanes:
    """A band of the finger box's columns (its depth (mm, NaN off the finger) and mask,
    from image row ``top``), each to be cut by the planes across the finger's axis.

    ``coordinate`` is the planes' coordinate at each of the band's pixels; ``lowest``,
    ``highest`` its range on the finger and ``longest`` the widest any column spans.
    """

    def __init__(self, depth: np.ndarray, mask: np.ndarray, *, top: int, first_column: int, pitch_rad: float,
                 image_height: int, pixel_pitch_mm: float):
        self.inside = np.ascontiguousarray(mask)
        self.filled = _continued_down_columns(depth.astype(np.float32), self.inside)
        self.top, self.first_column = top, first_column
        self.pitch_rad, self.image_height, self.pixel_pitch_mm = pitch_rad, image_height, pixel_pitch_mm
        rows = np.arange(top, top + mask.shape[0], dtype=float)
        coordinate = _section_coordinate(rows[:, None], self.filled, pitch_rad, image_height, pixel_pitch_mm)
        # Down a column the planes' coordinate rises with the row (it falls back only beyond
        # the silhouette, where the skin turns away by more than 90 degrees less the pitch).
        self.coordinate = np.maximum.accumulate(coordinate, axis=0)
        on = self.coordinate[self.inside]
        self.lowest, self.highest = (float(on.min()), float(on.max())) if on.size else (np.inf, -np.inf)
        self.longest = float(np.max(self.coordinate[-1] - self.coordinate[0]))

    def cut(self, planes: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``zeta`` (mm), on the finger, and image row, each ``(planes, columns)``, of the
        band's columns cut by ``planes`` (their coordinates), the whole box's columns laid
        ``spacing`` apart."""
        length, width = self.inside.shape
        # Each column's planes found along it (a column to a line), as image rows, rounded to
        # float32.
        rows = np.broadcast_to(np.arange(self.top, self.top + length, dtype=float), (width, length))
        planes_through = RowInterpolator(np.broadcast_to(planes, (width, planes.size)), self.coordinate.T,
                                         first_line=self.first_column, spacing=spacing)
        through = planes_through(rows, outside=None).T.astype(np.float32, order="C")
        # Planes beyond a column's box are off the finger, and continued as at its edge.
        on_finger = ~np.ascontiguousarray(planes_through.outside.T)
        through = np.where(on_finger, through - np.float32(self.top),
                           np.where(planes[:, None] < self.coordinate[0], np.float32(0.0), np.float32(length - 1)))
        at = through.astype(np.int32)
        np.minimum(at, max(length - 2, 0), out=at)
        fraction = through - at  # float64: so is the depth on the planes
        at *= np.int32(width)
        at += np.arange(width, dtype=np.int32)
        lower = np.take(self.filled, at)
        z = lower + fraction * (np.take(self.filled.ravel()[width:], at) - lower)  # the row below
        nearest = np.where(fraction >= 0.5, np.int32(width), np.int32(0))
        nearest += at
        on_finger &= np.take(self.inside, nearest)
        # zeta = cos * z - sin * y, y = ((height - 1) / 2 - row) * pitch
        zeta = np.float32(np.cos(self.pitch_rad)) * z + np.float32(np.sin(self.pitch_rad) * self.pixel_pitch_mm) * (
            through + np.float32(self.top - (self.image_height - 1) / 2.0))
        through += np.float32(self.top)
        return zeta, on_finger, through


def shaft_lines(valid: np.ndarray, *, line_mm: float, pixel_pitch_mm: float) -> np.ndarray:
    """``(h,)`` bool: which lines (rows of ``valid`` (h, w), ``line_mm`` apart, tip at the
    top) cross the finger's shaft, at least ``SHAFT_BELOW_TIP_HALF_WIDTHS`` half-widths
    below its tip; none if that leaves under ``MIN_SHAFT_MM``."""
    on = np.flatnonzero(valid.any(axis=1))
    shaft = np.zeros(valid.shape[0], bool)
    if on.size == 0:
        return shaft
    widths = valid[on].sum(axis=1) * pixel_pitch_mm
    half_width = 0.5 * float(np.median(widths[on.size // 2 :]))
    start = on[0] + int(np.ceil(SHAFT_BELOW_TIP_HALF_WIDTHS * half_width / line_mm))
    shaft[start : on[-1] + 1] = True
    shaft &= valid.any(axis=1)
    if shaft.sum() * line_mm < MIN_SHAFT_MM:
        shaft[:] = False
    return shaft


def pitch_of_shaft(top_mm: np.ndarray, y_mm: np.ndarray, shaft: np.ndarray) -> float:
    """The pitch (radians, + tip towards the camera) from the height of each line's
    highest point ``top_mm`` (h,) at camera ``y_mm`` (h,) over the ``shaft`` (h,) bool
    lines: along a cylinder, that line runs parallel to its axis. 0 without a shaft."""
    if shaft.sum() < 2:
        return 0.0
    slope = np.polyfit(y_mm[shaft], top_mm[shaft], 1)[0]
    return float(np.arctan(slope))


def roll_of_sections(heights: np.ndarray, valid: np.ndarray, across_mm: np.ndarray, shaft: np.ndarray) -> float:
    """The roll (radians, + pad turned towards +x) from the shape of the shaft's sections.

    Each shaft section ``(across_mm[j], heights[k, j])`` on ``valid`` (h, w) is fitted
    with a conic (algebraic least squares): the section is symmetric about the pad's
    direction, so the conic's axes, level on a finger lying flat, are turned by the roll
    (read from the one nearer the image's x, within 45 degrees).
    The median over the sections; 0 where they are too round to tell
    (``MIN_SECTION_ELONGATION``) or there is no shaft.
    """
    rolls = []
    lines = np.flatnonzero(shaft)
    # A few dozen sections of about a hundred points each tell the roll to a few
    # hundredths of a degree on a true surface.
    for k in lines[:: max(1, lines.size // ROLL_SECTIONS)]:
        on = np.flatnonzero(valid[k])
        if on.size < 8:
            continue
        on = on[:: max(1, on.size // ROLL_SECTION_POINTS)]
        x, z = across_mm[on], heights[k, on]
        scale = max(float(np.ptp(x)) / 2.0, 1e-9)
        x, z = (x - x.mean()) / scale, (z - z.mean()) / scale
        design = np.stack([x * x, x * z, z * z, x, z, np.ones_like(x)], axis=1)
        conic = np.linalg.svd(design, full_matrices=False)[2][-1]
        form = np.array([[conic[0], conic[1] / 2], [conic[1] / 2, conic[2]]])
        if np.trace(form) < 0:
            form = -form
        eigenvalues, eigenvectors = np.linalg.eigh(form)
        if eigenvalues[0] <= 0 or np.sqrt(eigenvalues[1] / eigenvalues[0]) < MIN_SECTION_ELONGATION:
            continue
        # The finger's across direction is the principal axis nearer the image's x: the
        # longer one on a finger wider than it is high. (1, 0) turned by the roll about
        # the finger's axis is (cos, -sin).
        across = eigenvectors[:, int(np.argmax(np.abs(eigenvectors[0])))]
        rolls.append(np.arctan(-across[1] / across[0]))
    return float(np.median(rolls)) if len(rolls) >= 3 else 0.0
