"""Shader sources and programs: ``#include`` loader, ``#define`` variants, driver-log parsing.

The loader expands ``#include "name"`` recursively, each file once (a second include of the same
file is dropped, an include of a file still being expanded is a cycle and an error), and emits
``#line`` after every include so that the driver's line numbers point into the real files.
Variants are ``#define``s injected right after ``#version``, never text replacement.

Mesa reports every error in source string 0, whatever ``#line`` said (seen on Mesa 22.3), so the
line number carries the file as well: line ``n`` of file ``k`` is numbered ``k * LINE_BASE + n``
and :func:`parse_log` decodes it, whichever of the two a driver reports.

:class:`Program` wraps a linked ``moderngl.Program``: setting a uniform the source does not declare
raises :class:`UniformError` naming program and variable; one the source declares but the driver
optimised away (unused in this variant) is ignored.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

import moderngl
import numpy as np

#: line numbers of file k start at k * LINE_BASE (see the module docstring)
LINE_BASE = 100_000

_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"\s*(//.*)?$')
_VERSION = re.compile(r"^\s*#\s*version\b")
_COMMENTS = re.compile(r"//[^\n]*|/\*.*?\*/", re.S)
_UNIFORM = re.compile(r"\buniform\s+(?:(?:lowp|mediump|highp)\s+)?(\w+)\s+(\w+)\s*(?:\[[^\]]*\])?\s*(?:=[^;]*)?;")
_BLOCK = re.compile(r"\buniform\s+(\w+)\s*\{")
#: driver log formats: Mesa ``0:12(5): error: ...``, NVIDIA ``0(12) : error C1008: ...``,
#: AMD/Intel/Apple ``ERROR: 0:12: ...``
_LOG_FORMATS = (
    re.compile(r"^(?P<file>\d+):(?P<line>\d+)\((?P<col>\d+)\):\s*(?P<kind>error|warning)\s*:\s*(?P<msg>.*)$", re.I),
    re.compile(
        r"^(?P<file>\d+)\((?P<line>\d+)\)\s*:\s*(?P<kind>error|warning)\s+(?P<code>\w+)\s*:\s*(?P<msg>.*)$", re.I
    ),
    re.compile(r"^(?P<kind>error|warning)\s*:\s*(?P<file>\d+):(?P<line>\d+):\s*(?P<msg>.*)$", re.I),
)


class ShaderError(RuntimeError):
    """A shader failed to load, compile or link; the message holds ``file:line: message`` lines."""


class UniformError(LookupError):
    """A program was asked for a uniform its source does not declare."""


def package_root() -> Traversable:
    """The shipped ``shaders`` package folder (found through importlib, not the working directory)."""
    return resources.files("cbm.shaders")


@dataclass(frozen=True)
class ShaderSource:
    """One expanded shader stage.

    text  : the source handed to the driver
    files : file index -> name (index 0 is the main file)
    lines : file index -> that file's own lines, to show the offending one
    """

    text: str
    files: tuple[str, ...]
    lines: tuple[tuple[str, ...], ...]

    def locate(self, file: int, line: int) -> tuple[str, int, str]:
        """Decode a driver's (source string, line) into (file name, line in that file, its text)."""
        if line >= LINE_BASE:
            file, line = divmod(line, LINE_BASE)
        if not 0 <= file < len(self.files):
            return f"<source {file}>", line, ""
        text = self.lines[file][line - 1] if 0 < line <= len(self.lines[file]) else ""
        return self.files[file], line, text


def _line_directive(file: int, line: int) -> str:
    return f"#line {file * LINE_BASE + line} {file}"


def _define_value(value: object) -> str:
    """GLSL text of a #define's value: none, 1/0 for bools, a float literal (repr has '.' or 'e')."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    return repr(value) if isinstance(value, float) else str(value)


@dataclass
class _Expansion:
    """State of one :meth:`ShaderLoader.load`: files seen, include stack, output lines."""

    files: list[str] = field(default_factory=list)
    lines: list[tuple[str, ...]] = field(default_factory=list)
    done: set[str] = field(default_factory=set)
    stack: list[str] = field(default_factory=list)
    out: list[str] = field(default_factory=list)

    def add_file(self, name: str, lines: tuple[str, ...]) -> int:
        self.files.append(name)
        self.lines.append(lines)
        return len(self.files) - 1


#: the GLSL each target reads: its version line (None: the file's own, ``#version 330 core``) and
#: what follows it; GLSL ES has no default float precision in fragment shaders, and highp is what
#: the desktop's float is
TARGETS = {
    "gl330": (None,),
    "webgl2": (
        "#version 300 es",
        "precision highp float;",
        "precision highp int;",
        "precision highp sampler2D;",
    ),
}


class ShaderLoader:
    """Loads shader files from ``roots`` (label -> folder; each searched itself, then its ``include/``).

    roots     : folders (importlib Traversables or Paths) by the label diagnostics name them with,
                searched in order after the including file's own folder; by default the shipped
                ``shaders`` package
    generated : name -> source of files made in code (e.g. sampler declarations from a table),
                found before any folder
    """

    def __init__(
        self, roots: Mapping[str, Traversable | Path] | None = None, generated: Mapping[str, str] | None = None
    ) -> None:
        self.roots: dict[str, Traversable | Path] = dict(roots) if roots else {"shaders": package_root()}
        self.generated = generated if generated is not None else {}

    def load(self, name: str, defines: Mapping[str, object] | None = None, target: str = "gl330") -> ShaderSource:
        """Expand ``name``; ``defines`` (name -> value or None) go right after its ``#version``.
        ``target``: the desktop GLSL 3.30 the files are written in (``gl330``), or WebGL2's GLSL ES
        3.00 (``webgl2``: its version line and the precision statements, :data:`TARGETS`)."""
        if target not in TARGETS:
            raise ValueError(f"shader target {target!r}: one of {', '.join(TARGETS)}")
        state = _Expansion()
        found = self._find(name, None)
        if found is None:
            raise ShaderError(f"shader {name!r} not found in {', '.join(self.roots)}")
        key, lines = found
        main = state.add_file(key, lines)
        if not lines or not _VERSION.match(lines[0]):
            raise ShaderError(f"{key}:1: the first line of a main shader file must be #version")
        version, *preamble = TARGETS[target]
        state.out.append(lines[0] if version is None else version)
        if preamble:
            index = state.add_file("<precision>", tuple(preamble))
            state.out.append(_line_directive(index, 1))
            state.out.extend(preamble)
        if defines:
            block = tuple(f"#define {k} {_define_value(v)}".rstrip() for k, v in defines.items())
            index = state.add_file("<defines>", block)
            state.out.append(_line_directive(index, 1))
            state.out.extend(block)
        state.out.append(_line_directive(main, 2))
        state.done.add(key)
        state.stack.append(key)
        self._expand(state, main, key, lines, start=1)
        return ShaderSource("\n".join(state.out) + "\n", tuple(state.files), tuple(state.lines))

    # ----------------------------------------------------------------------------------------------

    def _expand(self, state: _Expansion, index: int, key: str, lines: tuple[str, ...], start: int = 0) -> None:
        for number, line in enumerate(lines[start:], start=start + 1):
            match = _INCLUDE.match(line)
            if match is None:
                if _VERSION.match(line):
                    raise ShaderError(f"{key}:{number}: #version in an included file")
                state.out.append(line)
                continue
            found = self._find(match.group(1), key)
            if found is None:
                raise ShaderError(f"{key}:{number}: cannot find include {match.group(1)!r}")
            inc_key, inc_lines = found
            if inc_key in state.stack:
                chain = " -> ".join(state.stack[state.stack.index(inc_key) :] + [inc_key])
                raise ShaderError(f"{key}:{number}: include cycle: {chain}")
            if inc_key in state.done:
                state.out.append("")  # included once already: keep the line count
                continue
            state.done.add(inc_key)
            inc_index = state.add_file(inc_key, inc_lines)
            state.out.append(_line_directive(inc_index, 1))
            state.stack.append(inc_key)
            self._expand(state, inc_index, inc_key, inc_lines)
            state.stack.pop()
            state.out.append(_line_directive(index, number + 1))

    def _find(self, name: str, including: str | None) -> tuple[str, tuple[str, ...]] | None:
        """(key, lines) of ``name``: generated, beside the including file, then in the roots."""
        made = self.generated.get(name)  # one lookup: a generated file may be made when asked for
        if made is not None:
            return f"<generated>/{name}", tuple(made.splitlines())
        candidates: list[tuple[str, Traversable | Path]] = []
        if including is not None:
            for label, root in self.roots.items():
                if including.startswith(label + "/"):
                    folder = Path(including[len(label) + 1 :]).parent
                    candidates.append((f"{label}/{(folder / name).as_posix()}", root.joinpath(*folder.parts, name)))
        for label, root in self.roots.items():
            candidates.append((f"{label}/{name}", root.joinpath(name)))
            candidates.append((f"{label}/include/{name}", root.joinpath("include", name)))
        for key, path in candidates:
            if path.is_file():
                return key, tuple(path.read_text().splitlines())
        return None


# --------------------------------------------------------------------------------------------------
# driver logs


@dataclass(frozen=True)
class Diagnostic:
    """One parsed driver message: where (real file and line), what, and the offending line."""

    file: str
    line: int
    kind: str
    message: str
    source_line: str

    def __str__(self) -> str:
        text = f"{self.file}:{self.line}: {self.kind}: {self.message}"
        return text + (f"\n    {self.line} | {self.source_line.strip()}" if self.source_line else "")


def parse_log(log: str, source: ShaderSource) -> list[Diagnostic | str]:
    """Parse a compiler log into :class:`Diagnostic`s; lines no format matches are kept as text."""
    out: list[Diagnostic | str] = []
    for raw in log.splitlines():
        line = raw.strip()
        if not line:
            continue
        for pattern in _LOG_FORMATS:
            m = pattern.match(line)
            if m:
                name, number, text = source.locate(int(m["file"]), int(m["line"]))
                out.append(Diagnostic(name, number, m["kind"].lower(), m["msg"].strip(), text))
                break
        else:
            out.append(line)
    return out


def _stage_logs(message: str) -> dict[str, str]:
    """Split moderngl's "GLSL Compiler failed" text into {stage title: log}."""
    parts = re.split(r"^(\w+_shader)\n=+\n", message, flags=re.M)
    return {parts[i]: parts[i + 1] for i in range(1, len(parts) - 1, 2)}


# --------------------------------------------------------------------------------------------------
# programs


def declared_uniforms(source: ShaderSource) -> dict[str, str]:
    """name -> GLSL type of every uniform (and uniform block, type "block") the source declares."""
    text = _COMMENTS.sub("", source.text)
    names = {m.group(2): m.group(1) for m in _UNIFORM.finditer(text)}
    names.update({m.group(1): "block" for m in _BLOCK.finditer(text)})
    return names


class Program:
    """A linked program with its label and declared uniforms; see the module docstring."""

    def __init__(self, program: moderngl.Program, label: str, declared: Mapping[str, str]) -> None:
        self.gl = program
        self.label = label
        self.declared = dict(declared)

    def _member(self, name: str):
        if name not in self.declared:
            raise UniformError(
                f"program {self.label}: no uniform {name!r} (it declares {', '.join(sorted(self.declared)) or 'none'})"
            )
        return self.gl.get(name, None)

    def __setitem__(self, name: str, value: object) -> None:
        """Set a uniform; ``value`` may be a number, tuple, bool or (4, 4)/(3, 3) numpy matrix."""
        member = self._member(name)
        if member is None:
            return  # declared but unused in this variant: the driver removed it
        if isinstance(value, np.ndarray):
            member.write(np.ascontiguousarray(value.T, dtype=np.float32).tobytes())  # GL is column-major
        else:
            member.value = value

    def block(self, name: str) -> moderngl.UniformBlock | None:
        """The uniform block ``name`` (None when this variant does not use it)."""
        return self._member(name)

    @property
    def samplers(self) -> list[str]:
        """Declared sampler uniforms the driver kept (the textures this variant reads)."""
        return [n for n, t in self.declared.items() if t.startswith("sampler") and self.gl.get(n, None) is not None]

    @property
    def attributes(self) -> set[str]:
        """Vertex attributes the driver kept."""
        return {name for name in self.gl if isinstance(self.gl[name], moderngl.Attribute)}

    def release(self) -> None:
        self.gl.release()


def build_program(ctx: moderngl.Context, vertex: ShaderSource, fragment: ShaderSource, label: str) -> Program:
    """Compile and link; on failure raise :class:`ShaderError` with ``file:line: message`` lines."""
    try:
        program = ctx.program(vertex_shader=vertex.text, fragment_shader=fragment.text)
    except moderngl.Error as exc:
        message = str(exc)
        stages = {"vertex_shader": vertex, "fragment_shader": fragment}
        logs = _stage_logs(message)
        if not logs:  # a link error: no stage sections, no line numbers to decode
            raise ShaderError(f"program {label}: {message.strip()}") from None
        lines = [f"program {label}: compile failed"]
        for stage, log in logs.items():
            lines.extend(str(d) for d in parse_log(log, stages.get(stage, fragment)))
        raise ShaderError("\n".join(lines)) from None
    return Program(program, label, {**declared_uniforms(vertex), **declared_uniforms(fragment)})
