"""The ``probelit`` command line (CONVENTIONS.md, "Command line").

Each sub-command lives in its own module under :mod:`probelit.apps` and registers its arguments
here; a :class:`~probelit.core.errors.ProbelitError` is shown as one line with exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from probelit.core.errors import ProbelitError

# sub-command -> module defining ``add_arguments(parser)`` and ``run(args) -> int``
COMMANDS = {
    "demo": ("probelit.apps.cmd_demo", "run the whole pipeline on a capture made here; needs no input"),
    "run": ("probelit.apps.cmd_run", "composite a model into a video, a folder of frames or a camera"),
    "live": ("probelit.apps.cmd_live", "composite live from a camera into a window"),
    "composite": ("probelit.apps.cmd_composite", "composite a model into one frame"),
    "lighting": ("probelit.apps.cmd_lighting", "recover the lighting from one frame"),
    "unwrap": ("probelit.apps.cmd_unwrap", "unwrap a mirror-ball photo to an environment map"),
    "calibrate": ("probelit.apps.cmd_calibrate", "camera intrinsics from chessboard or ChArUco photos"),
    "track": ("probelit.apps.cmd_track", "print marker poses for a frame, folder or video"),
}


def add_render_options(p: argparse.ArgumentParser) -> None:
    """Options shared by the rendering commands (CONVENTIONS.md)."""
    p.add_argument("--shading", choices=["pbr", "seed"], default="pbr")
    p.add_argument("--offset", nargs=3, type=float, default=[0.0, 0.0, 0.0], metavar=("X", "Y", "Z"),
                   help="model origin in the marker frame, metres")
    p.add_argument("--scale", type=float, default=1.0)
    p.add_argument("--yaw", type=float, default=0.0, help="turn about +Z, degrees")
    p.add_argument("--up", choices=["y", "z"], default=None, help="model up axis (default y)")
    add_bracket_option(p)


def add_bracket_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--brackets", nargs="+", default=None, metavar="F",
                   help="extra exposures of the same view (merged to HDR)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="probelit", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        importlib.import_module(module).add_arguments(p)
        p.set_defaults(_module=module)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(importlib.import_module(args._module).run(args) or 0)
    except ProbelitError as err:
        print(f"probelit {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
