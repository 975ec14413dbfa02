"""``appliance match A B``: Bozorth3 score of two prints or templates and the decision.

A and B are each a PNG or WSQ print at 500 ppi, an ISO/IEC 19794-2 template, or a results
folder (its ``fingerprint.png``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from appliance.errors import BadInput
from appliance.validation import read_limited


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("a", type=Path, help="print (PNG/WSQ, 500 ppi), ISO/IEC 19794-2 template or results folder")
    parser.add_argument("b", type=Path, help="the same kinds as A")
    parser.set_defaults(handler=run)


def _read(path: Path, *, limit: int) -> bytes:
    """The print or template at ``path`` (a results folder's print), at most ``limit`` bytes
    (the API's upload limit, ``api.max_body_bytes``)."""
    file = path / "fingerprint.png" if path.is_dir() else path
    try:
        return read_limited(file, limit=limit)
    except OSError as exc:
        raise BadInput(f"cannot read {file}: {exc.strerror}") from None


def run(args: argparse.Namespace, config_loader) -> int:
    from appliance.interchange.matching import minutiae_of, verify

    config = config_loader()
    limit = config.api.max_body_bytes
    probe, probe_kind = minutiae_of(_read(args.a, limit=limit), what=str(args.a))
    reference, reference_kind = minutiae_of(_read(args.b, limit=limit), what=str(args.b))
    result = verify(probe, reference, threshold=config.quality.match_threshold)
    print(json.dumps({"a": probe_kind, "b": reference_kind, **result}))
    return 0
