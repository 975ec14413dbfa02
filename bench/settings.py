"""Settings given to a benchmark on its command line: ``KEY=VALUE`` pairs of one section of
the appliance's configuration (``--scene`` for the simulator, ``--pipeline``), checked
against it as the configuration file's are."""

from __future__ import annotations

import argparse

import pydantic
import yaml

from appliance.config import AppConfig, describe_problem
from appliance.pipeline.reconstruct import ReconstructionSettings
from appliance.reconstruction.inputs import reconstruction_settings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scene", action="append", default=[], metavar="KEY=VALUE",
                        help="a simulator setting over every scene's or finger's (repeatable), e.g. subsurface_blur_mm=0")
    parser.add_argument("--pipeline", action="append", default=[], metavar="KEY=VALUE",
                        help="a pipeline setting (repeatable), e.g. register_frames=false")


def overrides(option: str, settings: list[str], section: str) -> dict:
    """``KEY=VALUE`` settings of a configuration ``section`` (values read as YAML scalars),
    checked against it; ``ValueError`` names what is wrong."""
    values = {}
    for setting in settings:
        key, equals, value = setting.partition("=")
        key = key.strip()
        if not equals or not key:
            raise ValueError(f"{option} {setting!r}: expected KEY=VALUE")
        values[key] = yaml.safe_load(value)
    try:
        AppConfig(**{section: values})
    except pydantic.ValidationError as error:
        raise ValueError(f"{option}: " + "; ".join(map(describe_problem, error.errors()))) from None
    return values


def pipeline_settings(settings: list[str]) -> ReconstructionSettings:
    """The pipeline's settings: its defaults with ``--pipeline``'s ``settings`` over them."""
    return reconstruction_settings(AppConfig(pipeline=overrides("--pipeline", settings, "pipeline")).pipeline)
