"""``appliance export FOLDER --format wsq|iso19794-4|iso19794-2|an2 --out FILE``: a print in an interchange format.

FOLDER is a results folder (from ``appliance reconstruct``) or a stored capture (a folder
of the store, holding ``results/`` and ``job.json``; decrypted with the configured key).
"""

from __future__ import annotations

import argparse
import datetime as dt
from pathlib import Path

from appliance.errors import BadInput, NotFound

EXPORT_FORMATS = ("wsq", "iso19794-4", "iso19794-2", "an2")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("folder", type=Path, help="results folder, or a stored capture's folder")
    parser.add_argument("--format", required=True, choices=EXPORT_FORMATS, help="interchange format")
    parser.add_argument("--out", required=True, type=Path, help="file to create (must not exist)")
    parser.add_argument("--source-file", default="capture.zip",
                        help="for a results folder: the file the transaction names for the raw frames and "
                        "capture.json (a stored capture names its own <id>.zip)")
    parser.set_defaults(handler=run)


def _reader(folder: Path, prefix: str, cipher):
    def read(name: str) -> bytes:
        relative = f"{prefix}{name}"
        try:
            data = (folder / relative).read_bytes()
        except FileNotFoundError:
            raise NotFound(f"{folder} has no {relative}") from None
        except OSError as exc:  # a folder where a file should be, no permission, ...
            raise BadInput(f"{folder / relative} cannot be read: {exc.strerror or exc}") from None
        return cipher.decrypt(data, relative) if cipher else data
    return read


def run(args: argparse.Namespace, config_loader) -> int:
    from appliance.storage.atomic import write_file_atomically
    from appliance.storage.encryption import FileCipher, read_key
    from appliance.storage.interchange_files import fingerprint_bytes, read_print, template_bytes, transaction_bytes
    from appliance.storage.store import CAPTURE_ID, RECORD_FILE, capture_time

    if args.out.exists():
        raise BadInput(f"{args.out} exists already; choose a new file")
    if not args.out.parent.is_dir():
        raise BadInput(f"{args.out.parent} is not a folder; --out must name a file in an existing folder")
    folder: Path = args.folder
    config = config_loader()
    if (folder / RECORD_FILE).is_file() and (folder / "results").is_dir():
        if not CAPTURE_ID.fullmatch(folder.name):
            raise BadInput(f"{folder} looks like a stored capture but its name is not a capture id")
        key_file = config.store.encryption_key_file
        read = _reader(folder, "results/", FileCipher(read_key(key_file)) if key_file else None)
        control_number, source_file, captured = folder.name, f"{folder.name}.zip", capture_time(folder.name)
    elif (folder / "result.json").is_file():
        read = _reader(folder, "", None)
        captured = dt.datetime.fromtimestamp((folder / "result.json").stat().st_mtime, dt.timezone.utc)
        control_number, source_file = folder.name, args.source_file
    else:
        raise BadInput(f"{folder} is neither a results folder (result.json) nor a stored capture (results/, job.json)")
    try:
        stored = read_print(read, source_file=source_file, captured_utc=captured)
    except BadInput as exc:
        raise BadInput(f"{folder}: {exc.detail}") from None
    except (ValueError, KeyError) as exc:
        raise BadInput(f"{folder}: unreadable result ({exc})") from None
    if args.format == "iso19794-2":
        data = template_bytes(stored, config.interchange)
    elif args.format == "an2":
        data = transaction_bytes([stored], config.interchange, control_number=control_number)
    else:
        data = fingerprint_bytes(stored, args.format, config.interchange)
    write_file_atomically(args.out, data)
    print(f"wrote {args.out} ({args.format}, {len(data)} bytes, finger {stored.finger}, quality {stored.quality})")
    return 0
