"""What each option's value may be, checked when the command line is parsed, before any work.

A rule is a small object whose `problem(value, args)` says what is wrong with a value (or
None): a number outside its range, a file that does not exist, an output folder inside the
input folder. Every script's parser is a `CheckedParser` holding a table `{dest: rule}`:
the pipeline's in `rdc.options.RULES`, next to `PipelineOptions`, each other script's in
its `rdc.cli` module, beside its `build_parser`. Once argparse has parsed the command line,
every value that is not its option's default is checked against its rule; the first
problem stops the script in argparse's own way, the usage then

    main_pipeline.py: error: option --SOR: K must be >= 1, got -3

and exit status 2, before anything is read or written. Defaults are valid by construction
(the folders left at their default, `.`, are checked against each other when the run
opens, by `rdc.validate`).
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol


class Rule(Protocol):
    """What one option's value may be."""

    def problem(self, value: Any, args: argparse.Namespace) -> str | None:
        """What is wrong with `value` (the other options are in `args`), or None."""
        ...


def _show(value: Any) -> str:
    """`value` as the user typed it: -3 for -3.0, 0.05 for 0.05."""
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return repr(value) if isinstance(value, float) else str(value)


@dataclass(frozen=True)
class Number:
    """A finite number within bounds: `minimum <= value` (or `above < value`), `value <=
    maximum`; a whole number with `whole`."""

    minimum: float | None = None
    above: float | None = None
    maximum: float | None = None
    whole: bool = False

    def range(self) -> str:
        """The bounds in words, e.g. `>= 1`, `> 0 and <= 1` (`""` without bounds)."""
        parts = []
        if self.minimum is not None:
            parts.append(f">= {_show(self.minimum)}")
        if self.above is not None:
            parts.append(f"> {_show(self.above)}")
        if self.maximum is not None:
            parts.append(f"<= {_show(self.maximum)}")
        return " and ".join(parts)

    def problem(self, value: Any, args: argparse.Namespace) -> str | None:
        number = float(value)
        bounds = self.range()
        if not math.isfinite(number):
            return f"must be a finite number {bounds}".rstrip() + f", got {_show(value)}"
        if self.whole and not number.is_integer():
            return f"must be a whole number {bounds}".rstrip() + f", got {_show(value)}"
        if (
            (self.minimum is not None and number < self.minimum)
            or (self.above is not None and number <= self.above)
            or (self.maximum is not None and number > self.maximum)
        ):
            return f"must be {bounds}, got {_show(value)}"
        return None


def count(minimum: int = 1) -> Number:
    """A whole number >= `minimum` (a count, a number of iterations)."""
    return Number(minimum=minimum, whole=True)


def positive() -> Number:
    """A number > 0 (a size, a distance, a duration)."""
    return Number(above=0.0)


def non_negative() -> Number:
    """A number >= 0 (a weight, a least distance)."""
    return Number(minimum=0.0)


def fraction() -> Number:
    """A share, between 0 and 1."""
    return Number(minimum=0.0, maximum=1.0)


ANY_WHOLE_NUMBER = Number(whole=True)
"""For the few whole numbers that may be anything (an index counted from the end)."""


@dataclass(frozen=True)
class Each:
    """The values of an option taking several (`nargs=N`), each named as in its metavar."""

    parts: tuple[tuple[str, Number], ...]

    def problem(self, value: Any, args: argparse.Namespace) -> str | None:
        for (name, rule), item in zip(self.parts, value, strict=False):
            problem = rule.problem(item, args)
            if problem is not None:
                return f"{name} {problem}"
        return None


@dataclass(frozen=True)
class Every:
    """Every value of an option taking a list (`nargs="+"` or `"*"`)."""

    rule: Rule

    def problem(self, value: Any, args: argparse.Namespace) -> str | None:
        for item in value:
            problem = self.rule.problem(item, args)
            if problem is not None:
                return problem
        return None


@dataclass(frozen=True)
class Both:
    """Two rules, the first checked first."""

    first: Rule
    second: Rule

    def problem(self, value: Any, args: argparse.Namespace) -> str | None:
        return self.first.problem(value, args) or self.second.problem(value, args)


@dataclass(frozen=True)
class Below:
    """Less than another option's value (`dest`, shown as `flag`), or as much with
    `or_equal`."""

    dest: str
    flag: str
    or_equal: bool = False

    def problem(self, value: Any, args: argparse.Namespace) -> str | None:
        other = getattr(args, self.dest, None)
        if other is None or float(value) < float(other):
            return None
        if self.or_equal and float(value) == float(other):
            return None
        relation = "<=" if self.or_equal else "<"
        return f"must be {relation} {self.flag} ({_show(other)}), got {_show(value)}"


@dataclass(frozen=True)
class Above:
    """More than another option's value (`dest`, shown as `flag`)."""

    dest: str
    flag: str

    def problem(self, value: Any, args: argparse.Namespace) -> str | None:
        other = getattr(args, self.dest, None)
        if other is None or float(value) > float(other):
            return None
        return f"must be > {self.flag} ({_show(other)}), got {_show(value)}"


@dataclass(frozen=True)
class Needs:
    """A choice that needs another option: the value `when` needs `dest` (shown as `flag`)
    to be given."""

    when: str
    dest: str
    flag: str

    def problem(self, value: Any, args: argparse.Namespace) -> str | None:
        if str(value) != self.when or getattr(args, self.dest, None) is not None:
            return None
        return f"{value} needs {self.flag}"


@dataclass(frozen=True)
class SchedulerAddress:
    """A Dask scheduler's address, `tcp://HOST:PORT` (or `tls://`, `ws://`, ...)."""

    def problem(self, value: Any, args: argparse.Namespace) -> str | None:
        text = str(value)
        scheme, sep, rest = text.partition("://")
        host, colon, port = rest.rpartition(":")
        if not sep or not scheme or not colon or not host or not port.isdigit():
            return f"must be a scheduler address such as tcp://HOST:PORT, got {text}"
        return None


@dataclass(frozen=True)
class ExistingFile:
    """A file that exists."""

    def problem(self, value: Any, args: argparse.Namespace) -> str | None:
        path = Path(value)
        if path.is_file():
            return None
        if path.is_dir():
            return f"is a folder, not a file: {path}"
        return f"no such file: {path}"


@dataclass(frozen=True)
class ExistingFolder:
    """A folder that exists."""

    def problem(self, value: Any, args: argparse.Namespace) -> str | None:
        path = Path(value)
        if path.is_dir():
            return None
        if path.exists():
            return f"is a file, not a folder: {path}"
        return f"no such folder: {path}"


@dataclass(frozen=True)
class Program:
    """An executable file, given by its path or found on the PATH by its name."""

    def problem(self, value: Any, args: argparse.Namespace) -> str | None:
        path = Path(value)
        if path.is_file():
            return None if os.access(path, os.X_OK) else f"is not executable: {path}"
        if path.is_dir():
            return f"is a folder, not a program: {path}"
        if path.name == str(value) and shutil.which(str(value)) is not None:
            return None
        return f"no such program: {path} (neither a file nor a program on the PATH)"


def _inside(path: Path, folder: Path) -> bool:
    path, folder = path.resolve(), folder.resolve()
    return path == folder or folder in path.parents


@dataclass(frozen=True)
class Output:
    """Where a script writes: a folder (`folder`) or a file, not the other kind where it
    exists already, and, with `outside`, not inside the folder of that option (the input
    folder, which rdc never writes to)."""

    folder: bool
    outside: str | None = None

    def problem(self, value: Any, args: argparse.Namespace) -> str | None:
        path = Path(value)
        if self.folder and path.exists() and not path.is_dir():
            return f"is a file, not a folder: {path}"
        if not self.folder and path.is_dir():
            return f"is a folder, not a file: {path}"
        if self.outside is not None:
            root = getattr(args, self.outside, None)
            if root is not None and _inside(path, Path(root)):
                return (
                    f"{path} is inside the input folder {root}, which rdc never writes to: "
                    "give a path outside it"
                )
        return None


def output_folder(*, outside: str | None = None) -> Output:
    """A folder a script writes into."""
    return Output(folder=True, outside=outside)


def output_file(*, outside: str | None = None) -> Output:
    """A file a script writes."""
    return Output(folder=False, outside=outside)


def named_file() -> Output:
    """A file that need not be there yet, only not a folder (a project lists its models by
    name)."""
    return Output(folder=False)


def option_name(action: argparse.Action) -> str:
    """`option --SOR` (its longest flag) or, for a positional argument, `argument INPUT`."""
    if action.option_strings:
        return f"option {max(action.option_strings, key=len)}"
    metavar = action.metavar if isinstance(action.metavar, str) else action.dest
    return f"argument {metavar}"


def check_rules(
    parser: argparse.ArgumentParser, rules: Mapping[str, Rule], args: argparse.Namespace
) -> None:
    """Check every value of `args` that is not its option's default against its rule;
    the first problem is a `parser.error` (exit status 2)."""
    for action in parser._actions:
        rule = rules.get(action.dest)
        if rule is None or not hasattr(args, action.dest):
            continue
        value = getattr(args, action.dest)
        if value is None or value == action.default:
            continue
        problem = rule.problem(value, args)
        if problem is not None:
            parser.error(f"{option_name(action)}: {problem}")


class CheckedParser(argparse.ArgumentParser):
    """An `ArgumentParser` that checks its `rules` (`{dest: rule}`) once it has parsed.

    A sub-command's parser (`add_subparsers().add_parser(..., rules=...)`) is one too.
    """

    def __init__(self, *args: Any, rules: Mapping[str, Rule] | None = None, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.rules: dict[str, Rule] = dict(rules or {})

    def parse_known_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> tuple[argparse.Namespace, list[str]]:
        parsed, extras = super().parse_known_args(args, namespace)
        check_rules(self, self.rules, parsed)
        return parsed, extras
