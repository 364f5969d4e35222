"""How a command is declared: name, help, examples, arguments, and the function that runs it.

Every group module (:mod:`.capture`, :mod:`.render`, :mod:`.rtifiles`, :mod:`.text`) lists its
commands as :class:`Command` values; :func:`cbm.cli.build_parser` turns them into argparse
subparsers.  Arguments that several commands take are defined here once.  Building the parser
imports nothing heavy: a command's ``run`` imports what it needs when it runs, so library commands
never load GL.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cbm.fitting.models.views import DEFAULT_PAIR, Component, Mode, check_pair, models, own_model, values


class UsageError(Exception):
    """A bad combination of command-line arguments, reported like a CbmError."""


@dataclass(frozen=True)
class Arg:
    """One ``add_argument`` call: its flags (or positional name) and keyword options."""

    flags: tuple[str, ...]
    options: dict[str, Any] = field(default_factory=dict)

    def add_to(self, parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
        parser.add_argument(*self.flags, **self.options)


def arg(*flags: str, **options: Any) -> Arg:
    return Arg(flags, options)


@dataclass(frozen=True)
class Group:
    """Arguments shown under their own heading in ``--help``."""

    title: str
    args: tuple[Arg, ...]


@dataclass(frozen=True)
class Command:
    """A subcommand: ``cbm NAME``."""

    name: str
    help: str
    description: str
    examples: tuple[str, ...]
    args: tuple[Arg | Group, ...]
    run: Callable[[argparse.Namespace], int]
    #: the arguments (by dest) naming what the command makes for the user to keep (models, exports,
    #: light files): an existing one is replaced only when --force says so or the user says yes
    keeps: tuple[str, ...] = ()
    #: fills in the arguments whose default follows from the others (a fit's model file from its
    #: capture), before the outputs are checked and the command runs
    defaults: Callable[[argparse.Namespace], None] | None = None

    def add_to(self, sub: argparse._SubParsersAction) -> None:
        p = sub.add_parser(
            self.name,
            help=self.help,
            description=self.description,
            epilog="example:\n" + "\n".join(f"  {e}" for e in self.examples),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        for a in self.args:
            if isinstance(a, Group):
                g = p.add_argument_group(a.title)
                for x in a.args:
                    x.add_to(g)
            else:
                a.add_to(p)
        if self.keeps:
            FORCE.add_to(p)

    def check_outputs(self, a: argparse.Namespace, answer: Callable[[str], str] | None = None) -> None:
        """Refuse to replace an existing output of :attr:`keeps` unless ``a.force``: ask the user
        (``answer``, given a question, returns the reply: a terminal's input), or, with no one to
        ask, a UsageError that says how to replace it."""
        if self.defaults is not None:
            self.defaults(a)
        if getattr(a, "force", False):
            return
        for dest in self.keeps:
            path = getattr(a, dest, None)
            # an empty folder holds nothing to lose (a file's writer says it cannot replace a folder)
            if path is None or not Path(path).exists() or (Path(path).is_dir() and not any(Path(path).iterdir())):
                continue
            question = f"{path} exists: replace it? [y/N] "
            if answer is None or answer(question).strip().lower() not in ("y", "yes"):
                raise UsageError(f"{path} exists; give --force to replace it, or another name")


# --------------------------------------------------------------------------------------------------
# value types


def positive_scale(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not (0.0 < v <= 1.0):
        raise argparse.ArgumentTypeError("must be in (0, 1]; 0.5 halves width and height")
    return v


class Choices:
    """An option's choices read when the parser checks or lists them: the registry's models and modes
    as they are when the command runs, a model declared after this module was imported included."""

    def __init__(self, values: Callable[[], Iterable[str]]) -> None:
        self._values = values

    def __iter__(self) -> Iterator[str]:
        return iter(self._values())

    def __contains__(self, value: object) -> bool:
        return value in self._values()

    def __len__(self) -> int:
        return len(list(self._values()))


#: the models a model file can hold, as --model's choices
MODEL_CHOICES = Choices(models)


def model_list(text: str) -> tuple[str, ...]:
    return tuple(m.strip().lower() for m in text.split(",") if m.strip())


def frame_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not WxH, e.g. 800x600") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"'{text}': width and height must be positive")
    return w, h


def crop_box(text: str) -> tuple[int, int, int, int]:
    """``X,Y,W,H`` in full-resolution pixels of the model (from its top-left corner)."""
    try:
        x, y, w, h = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not X,Y,W,H in pixels, e.g. 2000,1500,800,600") from None
    if x < 0 or y < 0 or w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"'{text}': X and Y at least 0, W and H above 0")
    return x, y, w, h


def read_region(a: argparse.Namespace, wanted: tuple[int, int] | None = None):
    """The part of the model file ``a.model_file`` that ``--crop`` and ``--level`` ask for; without
    ``--level``, the smallest MIP level still at least ``wanted`` (w, h) pixels across the crop."""
    from cbm.fitting.formats.exr.modelfile import Region, level_for
    from cbm.fitting.formats.loader import sniff

    level = a.level
    if level is None:
        level = 0
        if wanted is not None and sniff(a.model_file) == "exr":
            from cbm.fitting.formats.exr.tiled import TiledReader

            with TiledReader(a.model_file) as r:
                full = (a.crop[2], a.crop[3]) if a.crop else (r.width, r.height)
                level = level_for(full, wanted, r.levels)
    return Region(a.crop, level)


def model_pair(text: str) -> tuple[str, str]:
    """``hsh,cbm`` -> ("hsh", "cbm"): the two models split and diff compare (left, right)."""
    try:
        return check_pair(m.strip().lower() for m in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def default_view(model, enhance: str | None = None) -> str:
    """The view of a file when none is asked for: its PTM for the PTM-only diffuse gain, else the
    file's own model (:func:`own_model`)."""
    if enhance == "diffuse-gain" and "ptm" in model.models:
        return "ptm"
    return own_model(model)


def default_pair(models: list[str], pair: tuple[str, str] | None) -> tuple[str, str]:
    """The pair split and diff compare: ``pair`` if given, PTM | CBM if the file has both, else its
    first two models (a file of one model has no pair: that error comes where it is drawn)."""
    if pair is not None:
        return pair
    if all(m in models for m in DEFAULT_PAIR) or len(models) < 2:
        return DEFAULT_PAIR
    return models[0], models[1]


def require_suffix(path: Path, flag: str, suffixes: tuple[str, ...], what: str) -> None:
    """A usage error unless ``path`` (given as ``flag``) ends in one of ``suffixes``."""
    if path.suffix.lower() not in suffixes:
        raise UsageError(f"{flag} {path}: {what}")


# --------------------------------------------------------------------------------------------------
# arguments several commands take

CAPTURE = arg("capture", type=Path, help="capture.json, an .lp file, or a folder holding one")
MODEL_FILE = arg("model_file", type=Path, help="model file (.exr) or RTI .ptm file")
IMAGE = arg("image", type=Path, help="colour image (PNG, JPEG, TIFF)")
JSON = arg("--json", action="store_true", help="print machine-readable JSON instead of a table")
EXPOSURE = arg("--exposure", type=float, default=1.0, help="multiplies the radiance before display (default 1)")
CROP = arg(
    "--crop",
    type=crop_box,
    default=None,
    metavar="X,Y,W,H",
    help="only this part of the model, in its full-resolution pixels from the top-left (reads only its tiles)",
)
LEVEL = arg(
    "--level",
    type=int,
    default=None,
    help="MIP level of the model file to use: 0 full resolution, each level half the size (default: the "
    "smallest one at least --size across, else 0)",
)
MESH = arg("--mesh", default="plane", help="plane (default), teapot, sphere, or an OBJ/PLY/glTF file with UVs")
SCALE = arg("--scale", type=positive_scale, default=1.0, help="downsample photos on load, e.g. 0.25 for a quick look")
COMPONENTS_DIR = arg(
    "--components",
    type=Path,
    default=None,
    metavar="DIR",
    help="also write the independent components to DIR (ic_0.png, ic_1.png, ...)",
)


FORCE = arg(
    "--force", action="store_true", help="replace an output file or folder that exists (default: ask, or refuse)"
)


def out(help: str, required: bool = True) -> Arg:
    return arg("-o", "--out", required=required, type=Path, default=None, help=help)


def lights(help_default: str = "", required: bool = False) -> Arg:
    """``--light X,Y,Z[,I[,R,G,B]]``, repeatable (:func:`cbm.fitting.core.lights.parse_light`)."""
    return arg(
        "--light",
        action="append",
        required=required,
        default=None,
        metavar="X,Y,Z[,I[,R,G,B]]",
        help="light toward direction x,y,z with intensity I and colour; repeat to add lights" + help_default,
    )


def mode(flag: str, help: str) -> Arg:
    return arg(flag, default=None, choices=Choices(lambda: values(Mode)), help=help)


def component(help: str) -> Arg:
    return arg("--component", default=None, choices=values(Component), help=help)


COMPARE = arg(
    "--compare",
    type=model_pair,
    default=None,
    metavar="LEFT,RIGHT",
    help="the two models split and diff compare, e.g. hsh,cbm (default ptm,cbm, or the file's first two)",
)
