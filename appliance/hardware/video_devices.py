"""Find the V4L2 video devices this machine exposes, without opening any of them.

Opening a device could disturb a service that is streaming from it, so discovery only
looks at names: ``/dev/video*`` nodes, the stable ``/dev/v4l/by-id`` links udev makes for
USB cameras, and the driver's device name in sysfs.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path


@dataclasses.dataclass(frozen=True)
class VideoDevice:
    """A ``/dev/videoN`` node and what is known about it without opening it."""

    path: Path
    name: str | None
    by_id: tuple[Path, ...]


def _sysfs_name(node: Path, sys_root: Path) -> str | None:
    try:
        return (sys_root / "class" / "video4linux" / node.name / "name").read_text(encoding="utf-8").strip()
    except OSError:
        return None


def _video_number(node: Path) -> tuple[int, str]:
    suffix = node.name.removeprefix("video")
    return (int(suffix), "") if suffix.isdigit() else (1 << 30, node.name)


def list_video_devices(dev_root: Path = Path("/dev"), sys_root: Path = Path("/sys")) -> list[VideoDevice]:
    """Every ``video*`` node under ``dev_root``, in number order, with its by-id links."""
    nodes = sorted(dev_root.glob("video*"), key=_video_number)
    links: dict[str, list[Path]] = {}
    for link in sorted((dev_root / "v4l" / "by-id").glob("*")):
        # Resolve by name, not through the filesystem root, so a test tree works like /dev.
        target = (link.parent / os.readlink(link)).name if link.is_symlink() else link.name
        links.setdefault(target, []).append(link)
    return [VideoDevice(node, _sysfs_name(node, sys_root), tuple(links.get(node.name, ()))) for node in nodes]


def dangling_by_id_links(dev_root: Path = Path("/dev")) -> list[Path]:
    """by-id links whose device node is gone (a camera unplugged mid-session)."""
    return [link for link in sorted((dev_root / "v4l" / "by-id").glob("*")) if not link.exists()]
