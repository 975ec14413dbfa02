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
from typing import TYPE_CHECKING

from appliance import __version__
from appliance.commands import COMMANDS, module_name
from appliance.errors import ApplianceError, BadInput
from appliance.permanent import own_process, permanent

if TYPE_CHECKING:
    from appliance.config import AppConfig

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT = 0, 1, 2


class ArgumentParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse exits 2 on its own errors too
        self.print_usage(sys.stderr)
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


class CommandParsers(argparse._SubParsersAction):
    """Sub-command parsers that get their arguments only once their command is chosen.

    argparse calls this action with the command's name and the rest of the line; the
    command's module is imported and configures its parser just before that parser reads
    the rest. Listing the commands needs only their help lines.
    """

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        command = self._name_parser_map.get(values[0])
        if command is not None and command.get_default("handler") is None:
            importlib.import_module(module_name(values[0])).configure(command)
        super().__call__(parser, namespace, values, option_string)


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(prog="appliance", description="Contactless 3D fingerprint capture appliance.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--config", help="configuration file (default: $APPLIANCE_CONFIG, ./config.yaml, "
                        "/etc/appliance/config.yaml, then the packaged default)")
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    parser.register("action", "commands", CommandParsers)
    subparsers = parser.add_subparsers(dest="command", required=True, parser_class=ArgumentParser, action="commands")
    for name, help_line in COMMANDS.items():
        subparsers.add_parser(name, help=help_line)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv``; without it, the process's own (``sys.argv``), whose
    start-up objects then live as long as the process (``appliance.permanent``)."""
    if argv is None:
        own_process()
    with permanent():  # the command's modules, imported as its arguments are parsed
        args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )

    def config_loader() -> AppConfig:
        from appliance.config import load_config  # pydantic: only for commands that read the configuration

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
