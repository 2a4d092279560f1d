"""`probelit composite` (not built yet)."""

from __future__ import annotations

import argparse

from probelit.core.errors import ProbelitError


def add_arguments(p: argparse.ArgumentParser) -> None:
    pass


def run(args: argparse.Namespace) -> int:
    raise ProbelitError("'composite' is not built yet")
