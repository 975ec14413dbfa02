"""The ``appliance`` command line.

Exit codes: 0 done, 2 bad input (configuration, files, arguments), 1 anything else.
User mistakes print one clear message, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Callable, Sequence

from appliance import __version__
from appliance.commands import COMMAND_MODULES
from appliance.config import AppConfig, load_config
from appliance.errors import ApplianceError, BadInput

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT = 0, 1, 2


class ArgumentParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse exits 2 on its own errors too
        self.print_usage(sys.stderr)
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(prog="appliance", description="Contactless 3D fingerprint capture appliance.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--config", help="configuration file (default: $APPLIANCE_CONFIG, ./config.yaml, "
                        "/etc/appliance/config.yaml, then the packaged default)")
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    subparsers = parser.add_subparsers(dest="command", required=True, parser_class=ArgumentParser)
    for name in COMMAND_MODULES:
        importlib.import_module(f"appliance.commands.{name}").register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )

    def config_loader() -> AppConfig:
        return load_config(args.config)[0]

    handler: Callable[[argparse.Namespace, Callable[[], AppConfig]], int] = args.handler
    try:
        return handler(args, config_loader)
    except BadInput as exc:
        print(f"appliance: {exc.detail}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ApplianceError as exc:
        print(f"appliance: {exc.title}: {exc.detail}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        return EXIT_FAILURE
