"""Capture folders (``capture.json`` beside the images) and DiLiGenT-layout folders.

Reading validates everything: a folder from outside is untrusted input, and every
problem is a ``BadInput`` that names the file or key at fault. Every number is bounded
(a pitch of 1e300 mm or an LED at 1e-300 mm breaks the solvers, not the reader), the LED
count is checked before any image is read, and ``.npy`` files are never unpickled.
"""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from appliance.calibration.record import CalibrationRecord, read_record, write_record
from appliance.errors import BadInput
from appliance.interchange.fingers import check_subject, finger_position
from appliance.validation import MAX_DOCUMENT_BYTES, PITCH_RANGE_MM, in_range, read_limited, versioned_document
from appliance.pipeline.lights import LightSet

CAPTURE_FORMAT = "fingerprint-capture"
CAPTURE_VERSION = 1

# Bounds on the numbers of a capture: far beyond any real rig, well inside what the
# pipeline's float32 solves survive.
COORDINATE_LIMIT_MM = 10_000.0  # an LED within 10 m of the origin
MIN_LED_HEIGHT_MM = 0.1  # above the reference plane
INTENSITY_RANGE = (1e-6, 1e6)  # relative LED intensity
ANISOTROPY_RANGE = (0.0, 200.0)  # cos^mu emission lobe; mu = 200 is a 5-degree beam
DEFAULT_MAX_LEDS = 64


@dataclasses.dataclass
class CaptureData:
    """A capture ready for the pipeline.

    frames : (K, H, W) raw values; ambient, ambient_after : (H, W) or None;
    lights : K lights; led_numbers : the 1-based LED of each frame.
    """

    frames: np.ndarray
    lights: LightSet
    bit_depth: int
    led_numbers: list[int]
    ambient: np.ndarray | None = None
    ambient_after: np.ndarray | None = None
    pixel_pitch_mm: float | None = None
    mask: np.ndarray | None = None
    truth: dict[str, np.ndarray] | None = None
    calibration: CalibrationRecord | None = None
    metadata: dict[str, Any] = dataclasses.field(default_factory=dict)

    def select_leds(self, led_numbers: list[int]) -> "CaptureData":
        """The capture restricted to the given LEDs (1-based, as people number them)."""
        missing = [n for n in led_numbers if n not in self.led_numbers]
        if missing:
            raise BadInput(f"LED {missing[0]} is not in this capture; it has LEDs {self.led_numbers}")
        if len(set(led_numbers)) < 3:
            raise BadInput(f"at least 3 distinct LEDs are needed, got {sorted(set(led_numbers))}")
        indices = [self.led_numbers.index(n) for n in dict.fromkeys(led_numbers)]
        return dataclasses.replace(
            self,
            frames=self.frames[indices],
            lights=self.lights.subset(indices),
            led_numbers=[self.led_numbers[i] for i in indices],
        )


def read_image(path: Path, *, what: str) -> np.ndarray:
    """A single-channel image at its stored bit depth; colour is averaged to grey (rounded
    to the image's own integer type, so that a colour frame stacks with grey ones). One
    with a side over ``MAX_IMAGE_SIDE_PX`` is refused from its header, before decoding."""
    if not path.is_file():
        raise BadInput(f"{what}: {path.name} is {'not a regular file' if path.exists() else 'missing'}")
    _check_declared_size(path, what=what)
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise BadInput(f"{what}: {path.name} is not a readable image")
    if image.ndim == 3:
        if image.shape[2] == 4:
            image = image[..., :3]
        grey = image.mean(axis=2)
        image = np.rint(grey).astype(image.dtype) if image.dtype.kind in "ui" else grey.astype(np.float32)
    if image.dtype not in (np.uint8, np.uint16, np.float32):
        raise BadInput(f"{what}: {path.name} has unsupported pixel type {image.dtype}")
    return image


# The cameras' configured sizes end here too: a few kilobytes of PNG can declare 16000 x
# 16000 pixels, gigabytes once decoded.
MAX_IMAGE_SIDE_PX = 8192


def _check_declared_size(path: Path, *, what: str) -> None:
    """``BadInput`` if the file's header (read by Pillow, no pixels decoded) declares a
    side over ``MAX_IMAGE_SIDE_PX``; a header Pillow cannot read is left to OpenCV."""
    import PIL.Image  # here: a command that reads no folder does not pay for it

    try:
        with PIL.Image.open(path) as image:
            width, height = image.size
    except PIL.Image.DecompressionBombError:  # Pillow's own limit, far past ours
        width = height = None
    except (OSError, ValueError):
        return
    if width is None or max(width, height) > MAX_IMAGE_SIDE_PX:
        size = "larger than Pillow opens" if width is None else f"{width}x{height} pixels"
        raise BadInput(f"{what}: {path.name} is {size}; a camera frame is at most {MAX_IMAGE_SIDE_PX} on a side")


# Images decoded at once, one a core: OpenCV lets go of the GIL while it inflates a PNG,
# so a 2-core board reads a capture's frames in about half the time.
READ_THREADS = 2


def read_images(files: list[tuple[Path, str]]) -> list[np.ndarray]:
    """``read_image`` of every ``(path, what)``, in order, on ``READ_THREADS`` threads; the
    first file in the list that cannot be read raises its ``BadInput``."""
    from concurrent.futures import ThreadPoolExecutor  # only readers of whole captures need it

    with ThreadPoolExecutor(max_workers=READ_THREADS) as pool:
        return list(pool.map(lambda file: read_image(file[0], what=file[1]), files))


def _vector(value: Any, *, what: str) -> np.ndarray:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise BadInput(f"{what} must be a list of 3 numbers, got {value!r}")
    try:
        vector = np.array([float(v) for v in value])
    except (TypeError, ValueError, OverflowError):
        raise BadInput(f"{what} must be a list of 3 numbers, got {value!r}") from None
    if not np.isfinite(vector).all():
        raise BadInput(f"{what} must be finite, got {value!r}")
    return vector


def unit_direction(vector: np.ndarray, *, what: str) -> np.ndarray:
    """A light direction ``(3,)`` normalised, or ``BadInput`` when it has no length or does
    not point above the reference plane (a light from below cannot light the finger)."""
    largest = np.abs(vector).max()
    if not largest > 0:
        raise BadInput(f"{what} has zero length")
    scaled = vector / largest  # no overflow in the norm of 1e300-sized components
    unit = scaled / np.linalg.norm(scaled)
    if not unit[2] > 0:
        raise BadInput(f"{what} must point above the reference plane (z > 0), got {vector.tolist()}")
    return unit


def led_position(vector: np.ndarray, *, what: str) -> np.ndarray:
    if np.abs(vector).max() > COORDINATE_LIMIT_MM or vector[2] < MIN_LED_HEIGHT_MM:
        raise BadInput(f"{what} must lie within {COORDINATE_LIMIT_MM:g} mm of the origin and at least "
                       f"{MIN_LED_HEIGHT_MM} mm above the reference plane, got {vector.tolist()}")
    return vector


def check_led_count(count: int, max_leds: int, *, what: str) -> None:
    """Refuse a folder with more LED images than the configured limit, before reading them."""
    if count > max_leds:
        raise BadInput(f"{what} lists {count} LED images; at most {max_leds} are accepted "
                       "(pipeline.max_leds)")


def _stack(images: list[np.ndarray], names: list[str]) -> np.ndarray:
    shapes = {image.shape for image in images}
    if len(shapes) > 1:
        first = images[0].shape
        odd = next(n for n, image in zip(names, images) if image.shape != first)
        raise BadInput(f"images differ in size: {names[0]} is {first[1]}x{first[0]}, {odd} is "
                       f"{images[names.index(odd)].shape[1]}x{images[names.index(odd)].shape[0]}")
    dtypes = {image.dtype for image in images}
    if len(dtypes) > 1:
        odd = next(n for n, image in zip(names, images) if image.dtype != images[0].dtype)
        raise BadInput(f"images differ in pixel type: {names[0]} is {images[0].dtype}, {odd} is "
                       f"{images[names.index(odd)].dtype}")
    return np.stack(images)


def _check_bit_depth(images: np.ndarray, bit_depth: int, names: list[str]) -> None:
    limit = 2**bit_depth - 1
    if images.dtype == np.uint8 and bit_depth != 8:
        raise BadInput(f"capture.json says bit_depth {bit_depth} but the images are 8-bit")
    if images.dtype == np.uint16 and bit_depth <= 8:
        raise BadInput(f"capture.json says bit_depth {bit_depth} but the images are 16-bit")
    for name, image in zip(names, images):
        # A float frame counts light as floats: near 0 at most as negative as noise makes a
        # dark-subtracted one, never far below, never infinite.
        if image.dtype == np.float32 and not (np.isfinite(image).all() and image.min() >= -limit):
            raise BadInput(f"{name} holds non-finite values or values below -{limit}; a frame counts light "
                           f"from 0 to {limit}")
        if image.max() > limit:
            raise BadInput(f"{name} has values up to {float(image.max()):g}, above the {bit_depth}-bit maximum {limit}")


def read_capture_folder(folder: Path, *, max_leds: int = DEFAULT_MAX_LEDS) -> CaptureData:
    """Read and validate a capture folder (``capture.json`` and its images)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise BadInput(f"{folder} is not a folder")
    meta = versioned_document(folder, "capture.json", format_name=CAPTURE_FORMAT, version=CAPTURE_VERSION)
    for key in ("bit_depth", "leds"):
        if key not in meta:
            raise BadInput(f"capture.json lacks the required key {key!r}")
    bit_depth = meta["bit_depth"]
    if bit_depth not in (8, 10, 12, 14, 16) or isinstance(bit_depth, bool):
        raise BadInput(f"capture.json bit_depth must be one of 8, 10, 12, 14, 16, got {bit_depth!r}")
    leds = meta["leds"]
    if not isinstance(leds, list) or len(leds) < 3:
        count = len(leds) if isinstance(leds, list) else "no list of"
        raise BadInput(f"capture.json needs at least 3 LEDs, has {count}")
    check_led_count(len(leds), max_leds, what="capture.json")
    pitch = meta.get("pixel_pitch_mm")
    if pitch is not None:
        pitch = in_range(pitch, PITCH_RANGE_MM, what="pixel_pitch_mm")
    if "finger" in meta:
        finger_position(meta["finger"])
    if meta.get("subject") is not None:
        check_subject(meta["subject"])

    vectors, near, intensities, anisotropy, images, names, numbers = [], [], [], [], [], [], []
    for position, led in enumerate(leds, start=1):
        what = f"LED {position}"
        if not isinstance(led, dict) or not isinstance(led.get("image"), str):
            raise BadInput(f"{what} in capture.json needs an 'image' file name")
        has_direction, has_position = "direction" in led, "position_mm" in led
        if has_direction == has_position:
            raise BadInput(f"{what} needs exactly one of 'direction' and 'position_mm'")
        if has_direction:
            vectors.append(unit_direction(_vector(led["direction"], what=f"{what} direction"),
                                          what=f"{what} direction"))
        else:
            vectors.append(led_position(_vector(led["position_mm"], what=f"{what} position_mm"),
                                        what=f"{what} position_mm"))
        near.append(has_position)
        intensities.append(in_range(led.get("intensity", 1.0), INTENSITY_RANGE, what=f"{what} intensity"))
        anisotropy.append(in_range(led.get("anisotropy", 0.0), ANISOTROPY_RANGE, what=f"{what} anisotropy"))
        led_number = led.get("led", position)
        if isinstance(led_number, bool) or not isinstance(led_number, int) or led_number < 1:
            raise BadInput(f"{what}: 'led' must be the LED's number, counted from 1, got {led_number!r}")
        if led_number in numbers:
            raise BadInput(f"{what}: LED {led_number} appears twice in capture.json")
        numbers.append(led_number)
        name = _safe_name(folder, led["image"], what=what)
        if name in names:  # one frame read twice is no second LED's light
            raise BadInput(f"{what}: its image {name} is also LED {names.index(name) + 1}'s; each LED needs its "
                           "own frame")
        names.append(name)
        images.append((folder / name, what))

    extra_names = {key: _safe_name(folder, meta[key], what=key) for key in ("ambient", "ambient_after")
                   if meta.get(key)}
    for key, name in extra_names.items():
        if name in names:
            raise BadInput(f"{key} image {name} is also LED {names.index(name) + 1}'s: the ambient frame is one "
                           "taken with every LED off")
    decoded = read_images(images + [(folder / name, key) for key, name in extra_names.items()])
    frames = _stack(decoded[: len(names)], names)
    extra_images: dict[str, np.ndarray | None] = {}
    for (key, name), image in zip(extra_names.items(), decoded[len(names):]):
        if image.shape != frames.shape[1:] or image.dtype != frames.dtype:
            raise BadInput(f"{key} image {name} does not match the LED images in size or bit depth")
        extra_images[key] = image
    _check_bit_depth(frames, bit_depth, names)
    truth = read_truth(folder / "truth", frames.shape[1:]) if (folder / "truth").is_dir() else None
    calibration = None
    if meta.get("calibration"):
        calibration = read_record(folder / _safe_name(folder, meta["calibration"], what="calibration"))
    return CaptureData(
        frames=frames,
        lights=LightSet(np.array(vectors), np.array(near), np.array(intensities), np.array(anisotropy)),
        bit_depth=bit_depth,
        led_numbers=numbers,
        ambient=extra_images.get("ambient"),
        ambient_after=extra_images.get("ambient_after"),
        pixel_pitch_mm=pitch,
        truth=truth,
        calibration=calibration,
        metadata=meta,
    )


def _safe_name(folder: Path, name: str, *, what: str) -> str:
    """A file name inside ``folder``; names that climb out of it are refused."""
    if not isinstance(name, str) or not name or "\x00" in name:
        raise BadInput(f"{what}: the image name must be a non-empty string without NUL characters")
    try:
        resolved = (folder / name).resolve()
    except (OSError, RuntimeError) as exc:  # a symlink loop (RuntimeError before Python 3.13)
        raise BadInput(f"{what}: image {name!r} cannot be followed: {exc}") from None
    if folder.resolve() not in resolved.parents:
        raise BadInput(f"{what}: image {name!r} lies outside the capture folder")
    return name


def read_npy(path: Path, *, what: str) -> np.ndarray:
    """A numeric ``.npy`` array, never unpickled, or ``BadInput`` naming ``what``."""
    try:
        array = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:  # pickles, bad headers, truncated data
        raise BadInput(f"{what} is not a readable .npy array ({exc})") from None
    if not isinstance(array, np.ndarray) or not (np.issubdtype(array.dtype, np.number)
                                                 or array.dtype == np.bool_):
        raise BadInput(f"{what} must hold numbers, not {getattr(array, 'dtype', type(array).__name__)}")
    return array


TRUTH_FILES = ("normals.npy", "depth.npy", "mask.png")


def read_truth(folder: Path, shape: tuple[int, int]) -> dict[str, np.ndarray]:
    """Ground truth of a simulated capture, each array checked against the frames' ``(H, W)``."""
    truth: dict[str, np.ndarray] = {}
    present = [name for name in TRUTH_FILES if (folder / name).is_file()]
    if present and len(present) < len(TRUTH_FILES):
        missing = ", ".join(name for name in TRUTH_FILES if name not in present)
        raise BadInput(f"truth/ holds {', '.join(present)} without {missing}: ground truth comes whole "
                       f"({', '.join(TRUTH_FILES)}) or not at all")
    expected = {"normals": (*shape, 3), "depth": tuple(shape)}
    for key, want in expected.items():
        path = folder / f"{key}.npy"
        if path.is_file():
            array = read_npy(path, what=f"truth/{key}.npy")
            if array.shape != want:
                raise BadInput(f"truth/{key}.npy is {array.shape}; the frames need {want}")
            truth[key] = array.astype(np.float32)
    if (folder / "mask.png").exists():
        mask = read_image(folder / "mask.png", what="truth") > 0
        if mask.shape != tuple(shape):
            raise BadInput(f"truth/mask.png is {mask.shape[1]}x{mask.shape[0]}, the frames {shape[1]}x{shape[0]}")
        truth["mask"] = mask
    return truth


def write_truth(folder: Path, truth: dict[str, np.ndarray]) -> None:
    """Write ground truth (``normals.npy``, ``depth.npy``, ``mask.png``) into a new ``folder``."""
    folder.mkdir()
    np.save(folder / "normals.npy", truth["normals"].astype(np.float32))
    np.save(folder / "depth.npy", truth["depth"].astype(np.float32))
    if not cv2.imwrite(str(folder / "mask.png"), truth["mask"].astype(np.uint8) * 255):
        raise OSError("could not write truth/mask.png")


def write_capture_folder(folder: Path, data: CaptureData, *, extra: dict[str, Any] | None = None) -> None:
    """Write ``data`` as a capture folder into the existing, empty ``folder``."""
    def save(name: str, image: np.ndarray) -> str:
        if not cv2.imwrite(str(folder / name), image):
            raise OSError(f"could not write {name}")
        return name

    leds = []
    for index, (number, frame) in enumerate(zip(data.led_numbers, data.frames)):
        entry: dict[str, Any] = {"led": number, "image": save(f"led{number}.png", frame)}
        vector = data.lights.vectors[index].tolist()
        entry["position_mm" if data.lights.near[index] else "direction"] = vector
        entry["intensity"] = float(data.lights.intensities[index])
        if data.lights.anisotropy[index]:
            entry["anisotropy"] = float(data.lights.anisotropy[index])
        leds.append(entry)
    meta: dict[str, Any] = {
        "format": CAPTURE_FORMAT,
        "version": CAPTURE_VERSION,
        "bit_depth": data.bit_depth,
        "leds": leds,
    }
    if data.pixel_pitch_mm is not None:
        meta["pixel_pitch_mm"] = data.pixel_pitch_mm
    if data.ambient is not None:
        meta["ambient"] = save("ambient.png", data.ambient)
    if data.ambient_after is not None:
        meta["ambient_after"] = save("ambient_after.png", data.ambient_after)
    meta.update(extra or {})
    if data.calibration is not None:
        # A copy, so the capture folder reconstructs alone, with the gains it was taken with.
        write_record(folder / "calibration", data.calibration)
        meta["calibration"] = "calibration/"
    if data.truth:
        write_truth(folder / "truth", data.truth)
    (folder / "capture.json").write_text(json.dumps(meta, indent=2), encoding="utf-8")


def read_diligent_folder(
    folder: Path, *, pixel_pitch_mm: float | None = None, max_leds: int = DEFAULT_MAX_LEDS
) -> CaptureData:
    """Read a DiLiGenT-layout folder: ``filenames.txt``, ``light_directions.txt``, ...

    Light directions are taken in the design's camera frame as they are. Colour images are
    averaged to grey, with per-channel light intensities averaged the same way.
    """
    folder = Path(folder)
    names_file, directions_file = folder / "filenames.txt", folder / "light_directions.txt"
    for required in (names_file, directions_file):
        if not required.is_file():
            raise BadInput(f"{folder} has no {required.name}")
    try:
        names = [line.strip() for line in _small_text(names_file).splitlines() if line.strip()]
    except UnicodeDecodeError as exc:
        raise BadInput(f"filenames.txt is not UTF-8 text ({exc})") from None
    check_led_count(len(names), max_leds, what="filenames.txt")
    directions = _read_table(directions_file, columns=3)
    if len(directions) != len(names):
        raise BadInput(f"{len(names)} images in filenames.txt but {len(directions)} light directions")
    if len(names) < 3:
        raise BadInput(f"at least 3 images are needed, filenames.txt lists {len(names)}")
    directions = np.array([unit_direction(row, what=f"light_directions.txt line {i}")
                           for i, row in enumerate(directions, start=1)])
    intensities = np.ones(len(names))
    intensity_file = folder / "light_intensities.txt"
    if intensity_file.is_file():
        table = _read_table(intensity_file, columns=None)
        if len(table) != len(names):
            raise BadInput(f"light_intensities.txt has {len(table)} rows for {len(names)} images")
        intensities = np.array([in_range(float(v), INTENSITY_RANGE, what=f"light_intensities.txt line {i}")
                                for i, v in enumerate(table.mean(axis=1), start=1)])
    images = read_images([(folder / _safe_name(folder, name, what=f"image {i}"), f"image {i}")
                          for i, name in enumerate(names, start=1)])
    frames = _stack(images, names)
    mask = None
    if (folder / "mask.png").exists():  # read_image refuses one that is not a file, as any image
        mask = read_image(folder / "mask.png", what="mask") > 0
        if mask.shape != frames.shape[1:]:
            raise BadInput(f"mask.png is {mask.shape[1]}x{mask.shape[0]}, images are {frames.shape[2]}x{frames.shape[1]}")
    bit_depth = 8 if frames.dtype == np.uint8 else 16
    if frames.dtype == np.float32:  # averaged colour: keep the source's depth
        bit_depth = 8 if frames.max() <= 255 else 16
    return CaptureData(
        frames=frames,
        lights=LightSet.distant(directions, intensities),
        bit_depth=bit_depth,
        led_numbers=list(range(1, len(names) + 1)),
        pixel_pitch_mm=pixel_pitch_mm,
        mask=mask,
        metadata={"source": "diligent"},
    )


def _small_text(path: Path) -> str:
    """The text of one of a folder's small text files (``MAX_DOCUMENT_BYTES`` at most)."""
    try:
        return read_limited(path, limit=MAX_DOCUMENT_BYTES).decode("utf-8")
    except OSError as exc:
        raise BadInput(f"cannot read {path.name}: {exc.strerror}") from None


def _read_table(path: Path, *, columns: int | None) -> np.ndarray:
    try:
        table = np.loadtxt(io.StringIO(_small_text(path)), dtype=float, ndmin=2)  # a column stays a column
    except (ValueError, UnicodeDecodeError) as exc:
        raise BadInput(f"{path.name}: not a table of numbers ({exc})") from None
    if columns is not None and table.shape[1] != columns:
        raise BadInput(f"{path.name}: expected {columns} numbers per line, got {table.shape[1]}")
    if not np.isfinite(table).all():
        raise BadInput(f"{path.name}: contains non-finite numbers")
    return table


def read_input_folder(
    folder: Path, *, pixel_pitch_mm: float | None = None, max_leds: int = DEFAULT_MAX_LEDS
) -> CaptureData:
    """A capture folder, or a DiLiGenT-layout folder when there is no ``capture.json``.

    ``pixel_pitch_mm`` overrides the folder's; ``max_leds`` bounds the LED images read.
    """
    folder = Path(folder)
    if (folder / "capture.json").is_file():
        data = read_capture_folder(folder, max_leds=max_leds)
        if pixel_pitch_mm is not None:
            data.pixel_pitch_mm = pixel_pitch_mm
        return data
    if (folder / "filenames.txt").is_file():
        return read_diligent_folder(folder, pixel_pitch_mm=pixel_pitch_mm, max_leds=max_leds)
    if not folder.is_dir():
        raise BadInput(f"{folder} is not a folder")
    raise BadInput(f"{folder} is neither a capture folder (capture.json) nor a DiLiGenT folder (filenames.txt)")
